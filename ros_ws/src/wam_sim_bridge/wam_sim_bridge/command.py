"""The 19-value impedance command of ``/wam/impedance_command``: packing, parsing, validation.

Layout (``std_msgs/Float64MultiArray``, ``layout.dim = [('impedance_v1', 19, 19)]``, see
``docs/interfaces.md``):

======  ==================================================================  =====
index   content                                                             unit
======  ==================================================================  =====
0-2     attractor position ``x*`` of the tool point in ``wam_base``         m
3-6     attractor orientation quaternion ``(x, y, z, w)`` of the tool       -
7-15    translational stiffness ``K`` (3x3 row-major, symmetric pos. def.)  N/m
16-18   attractor velocity ``v*`` (feed-forward, may be zero)               m/s
======  ==================================================================  =====

A command is *rejected* (:class:`CommandError`, with the reason) when it has the wrong
size or layout label, a NaN or infinity, a zero quaternion, a non-symmetric or
non-positive-definite ``K``, a ``K`` eigenvalue above the hard bound ``stiffness_reject``,
a target outside the workspace box or beyond the arm's reach, or a feed-forward speed above
``max_speed``. An acceptable ``K`` has its eigenvalues *clipped* into
``[stiffness_min, stiffness_max]`` (same eigenvectors). Only the yaw of the quaternion is
used: the driver keeps the pin horizontal (tool z down).

Plain numpy; the node converts the ROS message.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.frames import normalize_quaternion

from ._checks import CheckedNumbers
from .kinematics import yaw_of_quaternion
from .wam_model import SHOULDER_HEIGHT, ToolGeometry

__all__ = [
    'IMPEDANCE_LABEL',
    'IMPEDANCE_SIZE',
    'CommandError',
    'CommandLimits',
    'ImpedanceCommand',
    'clip_stiffness',
    'pack_impedance_command',
    'parse_impedance_command',
]

IMPEDANCE_LABEL = 'impedance_v1'
"""Label of the single ``MultiArrayDimension`` of the command."""
IMPEDANCE_SIZE = 19
"""Number of values of the command."""


class CommandError(ValueError):
    """An impedance command that must not reach the robot; the message says why."""


@dataclass(frozen=True)
class CommandLimits(CheckedNumbers):
    """Safety bounds of the driver.

    Parameters
    ----------
    workspace_min, workspace_max : sequence of 3 floats
        Axis-aligned box the attractor must lie in (``wam_base``, m).
    max_reach : float
        Largest distance from the shoulder centre to the wrist centre (m); the wrist centre
        of a pin-down tool is ``wrist_height`` above the tool point.
    wrist_height : float
        Flange-to-pin offset plus the 0.06 m wrist-to-flange distance (m); by default the
        default tool's (:attr:`~wam_sim_bridge.wam_model.ToolGeometry.wrist_height`).
    stiffness_min, stiffness_max : float
        Eigenvalues of ``K`` are clipped into this range (N/m).
    stiffness_reject : float
        A ``K`` with an eigenvalue above this is rejected rather than clipped (N/m): such a
        command is a unit or scaling error upstream.
    max_speed : float
        Largest accepted feed-forward speed ``|v*|`` (m/s).
    symmetry_tol : float
        Largest accepted ``|K - K^T|`` relative to ``|K|`` (max norms).
    """

    workspace_min: tuple[float, float, float] = (0.20, -0.60, 0.02)
    workspace_max: tuple[float, float, float] = (0.85, 0.60, 0.80)
    max_reach: float = 0.84
    wrist_height: float = ToolGeometry().wrist_height
    stiffness_min: float = 10.0
    stiffness_max: float = 2000.0
    stiffness_reject: float = 1.0e5
    max_speed: float = 1.5
    symmetry_tol: float = 1e-6

    def __post_init__(self) -> None:
        lo = np.asarray(self.workspace_min, dtype=np.float64)
        hi = np.asarray(self.workspace_max, dtype=np.float64)
        if (
            lo.shape != (3,)
            or hi.shape != (3,)
            or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)))
        ):
            raise ValueError(f'workspace_min and workspace_max must be 3 finite numbers each, '
                             f'got {self.workspace_min!r}, {self.workspace_max!r}')
        if np.any(lo >= hi):
            raise ValueError('workspace_min must be below workspace_max on every axis, '
                             f'got {lo} and {hi}')
        object.__setattr__(self, 'workspace_min', tuple(lo.tolist()))
        object.__setattr__(self, 'workspace_max', tuple(hi.tolist()))
        super().__post_init__()
        if not (self.stiffness_min <= self.stiffness_max <= self.stiffness_reject):
            raise ValueError(
                'stiffness bounds need stiffness_min <= stiffness_max <= stiffness_reject, '
                f'got {self.stiffness_min}, {self.stiffness_max}, {self.stiffness_reject}'
            )

    def check_target(self, position: ArrayLike) -> None:
        """Raise :class:`CommandError` if ``position`` (3,) is outside the workspace."""
        p = np.asarray(position, dtype=np.float64)
        lo, hi = np.asarray(self.workspace_min), np.asarray(self.workspace_max)
        out = (p < lo) | (p > hi)
        if np.any(out):
            axes = ', '.join(
                f'{"xyz"[i]}={p[i]:.3f} not in [{lo[i]:.3f}, {hi[i]:.3f}]'
                for i in np.nonzero(out)[0]
            )
            raise CommandError(f'target outside the workspace box: {axes} m')
        wrist = p + np.array([0.0, 0.0, self.wrist_height])
        reach = float(np.linalg.norm(wrist - np.array([0.0, 0.0, SHOULDER_HEIGHT])))
        if reach > self.max_reach:
            raise CommandError(f'target out of reach: wrist centre would be {reach:.3f} m from '
                               f'the shoulder (max {self.max_reach:.3f} m)')


@dataclass(frozen=True)
class ImpedanceCommand:
    """A validated command.

    Attributes
    ----------
    position : ndarray, shape (3,)
    quaternion : ndarray, shape (4,)
        Normalised ``(x, y, z, w)``.
    stiffness : ndarray, shape (3, 3)
        Symmetrised and clipped ``K`` (N/m).
    velocity : ndarray, shape (3,)
    clipped : bool
        Whether ``K``'s eigenvalues were clipped.
    """

    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    velocity: NDArray[np.float64]
    clipped: bool = False

    @property
    def yaw(self) -> float:
        """Yaw of the commanded tool x axis (rad)."""
        return yaw_of_quaternion(self.quaternion)


def pack_impedance_command(position: ArrayLike, quaternion: ArrayLike, stiffness: ArrayLike,
                           velocity: ArrayLike | None = None) -> NDArray[np.float64]:
    """The 19 values of a command (for ``Float64MultiArray.data``).

    Parameters
    ----------
    position : array_like, shape (3,)
    quaternion : array_like, shape (4,)
        ``(x, y, z, w)``.
    stiffness : array_like, shape (3, 3)
    velocity : array_like, shape (3,), optional
        Zero by default.

    Returns
    -------
    ndarray, shape (19,)
    """
    v = np.zeros(3) if velocity is None else velocity
    parts = [np.asarray(position, dtype=np.float64).reshape(3), np.asarray(quaternion,
                                                                           dtype=np.float64).reshape(4),
             np.asarray(stiffness, dtype=np.float64).reshape(9), np.asarray(v,
                                                                            dtype=np.float64).reshape(3)]
    return np.concatenate(parts)


def clip_stiffness(K: ArrayLike, k_min: float, k_max: float) -> tuple[NDArray[np.float64], bool]:
    """Clip the eigenvalues of a symmetric ``K`` (3, 3) into ``[k_min, k_max]``.

    Returns
    -------
    K_clipped : ndarray, shape (3, 3)
    clipped : bool
        Whether any eigenvalue changed.
    """
    K = np.asarray(K, dtype=np.float64)
    w, U = np.linalg.eigh(0.5 * (K + K.T))
    wc = np.clip(w, k_min, k_max)
    Kc = (U * wc) @ U.T
    return 0.5 * (Kc + Kc.T), bool(np.any(wc != w))


def parse_impedance_command(data: ArrayLike, limits: CommandLimits | None = None, *,
                            dims: Sequence[tuple[str, int,
                                                 int]] | None = None) -> ImpedanceCommand:
    """Validate the values (and optionally the layout) of an impedance command.

    Parameters
    ----------
    data : array_like, shape (19,)
        ``Float64MultiArray.data``.
    limits : CommandLimits, optional
    dims : sequence of (label, size, stride), optional
        ``layout.dim``; if given and not empty it must be ``[('impedance_v1', 19, 19)]``.

    Returns
    -------
    ImpedanceCommand

    Raises
    ------
    CommandError
        With the reason (see the module doc).
    """
    limits = CommandLimits() if limits is None else limits
    if dims:
        if len(dims) != 1 or tuple(dims[0]) != (IMPEDANCE_LABEL, IMPEDANCE_SIZE, IMPEDANCE_SIZE):
            raise CommandError(f'layout.dim must be [("{IMPEDANCE_LABEL}", {IMPEDANCE_SIZE}, '
                               f'{IMPEDANCE_SIZE})], got {[tuple(d) for d in dims]}')
    try:
        x = np.asarray(data, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CommandError(f'command values are not numbers: {exc}') from None
    if x.shape != (IMPEDANCE_SIZE,):
        raise CommandError(f'command needs {IMPEDANCE_SIZE} values (position 3, quaternion '
                           f'4, stiffness 9, velocity 3), got {x.size}')
    bad = np.nonzero(~np.isfinite(x))[0]
    if bad.size:
        raise CommandError(f'command has non-finite values (NaN/inf) at indices {bad.tolist()}')
    position, quat, K, vel = x[0:3], x[3:7], x[7:16].reshape(3, 3), x[16:19]
    try:
        quat = normalize_quaternion(
            quat
        )  # a driver takes any non-zero scale (stated in the module doc)
    except ValueError:
        raise CommandError(
            'orientation quaternion (indices 3-6) is zero; send a unit quaternion (x, y, z, w)'
        ) from None
    asym = float(np.abs(K - K.T).max())
    scale = max(float(np.abs(K).max()), 1e-12)
    if asym > limits.symmetry_tol * scale:
        raise CommandError(f'stiffness K is not symmetric (max |K - K^T| = {asym:.3g} N/m)')
    Ks = 0.5 * (K + K.T)
    w = np.linalg.eigvalsh(Ks)
    if w[0] <= 0:
        raise CommandError(f'stiffness K is not positive definite (eigenvalues '
                           f'{np.round(w, 6).tolist()} N/m)')
    if w[-1] > limits.stiffness_reject:
        raise CommandError(f'stiffness K has eigenvalue {w[-1]:.4g} N/m above the safe bound '
                           f'{limits.stiffness_reject:.4g} N/m')
    speed = float(np.linalg.norm(vel))
    if speed > limits.max_speed:
        raise CommandError(f'feed-forward velocity {speed:.3f} m/s above the limit '
                           f'{limits.max_speed:.3f} m/s')
    limits.check_target(position)
    Kc, clipped = clip_stiffness(Ks, limits.stiffness_min, limits.stiffness_max)
    return ImpedanceCommand(position=position.copy(), quaternion=quat, stiffness=Kc,
                            velocity=vel.copy(),
                            clipped=clipped)
