"""The impedance command of ``/wam/impedance_command``: packing, parsing, validation.

Two layouts (``std_msgs/Float64MultiArray``, named by the label of ``layout.dim``, see
``docs/interfaces.md``, the one definition):

* ``impedance_v1`` (19 values): position, quaternion, translational stiffness ``K`` (3x3),
  velocity. The driver keeps the pin horizontal and follows the quaternion's **yaw** only,
  with its own rotational stiffness (``orientation_stiffness``) and damping ratio.
* ``impedance_v2`` (33 values): the full 6-D command: attractor position and orientation,
  translational ``K`` (3x3, N/m) and rotational ``K_r`` (3x3, N m/rad) stiffness, linear and
  angular feed-forward velocity, the damping ratio, and the frame the stiffness matrices are
  expressed in (0: ``wam_base``, 1: the attractor's own axes, those of the quaternion). The
  orientation is followed as commanded, tilts included.

A command is *refused* (:class:`CommandError`, with the reason; the driver holds) when it has
the wrong size or layout label, a NaN or infinity, a zero quaternion, a non-symmetric or
non-positive-definite stiffness, a stiffness eigenvalue outside the driver's bounds
(``[stiffness_min, stiffness_max]`` N/m, ``[rotational_stiffness_min,
rotational_stiffness_max]`` N m/rad: a stiffness the driver cannot apply is never clipped
silently), a damping ratio outside ``[damping_ratio_min, damping_ratio_max]``, an unknown
stiffness frame, a target outside the workspace box or beyond the arm's reach, or a
feed-forward speed above ``max_speed`` / ``max_angular_speed``.

Plain numpy; the node converts the ROS message.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.frames import normalize_quaternion, quaternion_to_rotation

from ._checks import CheckedNumbers
from .kinematics import yaw_of_quaternion
from .wam_model import SHOULDER_HEIGHT, ToolGeometry

__all__ = [
    'IMPEDANCE_LABEL',
    'IMPEDANCE_LAYOUTS',
    'IMPEDANCE_SIZE',
    'IMPEDANCE_V2_LABEL',
    'IMPEDANCE_V2_SIZE',
    'STIFFNESS_FRAMES',
    'CommandError',
    'CommandLimits',
    'ImpedanceCommand',
    'pack_impedance_command',
    'pack_impedance_command_v2',
    'parse_impedance_command',
]

IMPEDANCE_LABEL = 'impedance_v1'
"""Label of the single ``MultiArrayDimension`` of a first-version command."""
IMPEDANCE_SIZE = 19
"""Number of values of an ``impedance_v1`` command."""
IMPEDANCE_V2_LABEL = 'impedance_v2'
"""Label of a 6-D command."""
IMPEDANCE_V2_SIZE = 33
"""Number of values of an ``impedance_v2`` command."""
IMPEDANCE_LAYOUTS = {IMPEDANCE_LABEL: IMPEDANCE_SIZE, IMPEDANCE_V2_LABEL: IMPEDANCE_V2_SIZE}
"""Every layout the driver accepts: label -> number of values."""
STIFFNESS_FRAMES = ('wam_base', 'attractor')
"""Frames of the ``stiffness_frame`` field of ``impedance_v2``, by code (0, 1)."""

_BOUND_TOL = 1e-9
"""Relative tolerance of the stiffness bounds (rounding errors of an eigendecomposition)."""
_CONTENT = {IMPEDANCE_LABEL: 'position 3, quaternion 4, stiffness 9, velocity 3',
            IMPEDANCE_V2_LABEL: 'position 3, quaternion 4, stiffness 9, rotational stiffness 9, '
                                'velocity 3, angular velocity 3, damping ratio 1, '
                                'stiffness frame 1'}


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
        Accepted range of the eigenvalues of ``K`` (N/m); a command outside is refused.
    rotational_stiffness_min, rotational_stiffness_max : float
        Accepted range of the eigenvalues of ``K_r`` (N m/rad); a command outside is refused.
    damping_ratio_min, damping_ratio_max : float
        Accepted range of the commanded damping ratio.
    max_speed : float
        Largest accepted feed-forward speed ``|v*|`` (m/s).
    max_angular_speed : float
        Largest accepted feed-forward angular speed ``|w*|`` (rad/s).
    symmetry_tol : float
        Largest accepted ``|K - K^T|`` relative to ``|K|`` (max norms).
    """

    workspace_min: tuple[float, float, float] = (0.20, -0.60, 0.02)
    workspace_max: tuple[float, float, float] = (0.85, 0.60, 0.80)
    max_reach: float = 0.84
    wrist_height: float = ToolGeometry().wrist_height
    stiffness_min: float = 10.0
    stiffness_max: float = 2000.0
    rotational_stiffness_min: float = 0.5
    rotational_stiffness_max: float = 100.0
    damping_ratio_min: float = 0.1
    damping_ratio_max: float = 2.0
    max_speed: float = 1.5
    max_angular_speed: float = 3.0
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
        for name in ('stiffness', 'rotational_stiffness', 'damping_ratio'):
            low, high = getattr(self, f'{name}_min'), getattr(self, f'{name}_max')
            if low > high:
                raise ValueError(f'{name} bounds need {name}_min <= {name}_max, got {low}, '
                                 f'{high}')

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
        Symmetrised ``K`` in ``wam_base`` (N/m).
    velocity : ndarray, shape (3,)
    rotational_stiffness : ndarray, shape (3, 3), or None
        Symmetrised ``K_r`` in ``wam_base`` (N m/rad); None for ``impedance_v1`` (the driver's
        own, and the pin kept horizontal at the commanded yaw).
    angular_velocity : ndarray, shape (3,)
        Feed-forward angular velocity in ``wam_base`` (rad/s; zero for ``impedance_v1``).
    damping_ratio : float or None
        Commanded damping ratio (None: the driver's own, ``impedance_v1``).
    stiffness_frame : int
        The frame the command expressed its stiffnesses in (0: ``wam_base``, 1: the
        attractor's axes); the two matrices above are in ``wam_base`` whatever it was.
    label : str
        The layout it came in.
    """

    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    velocity: NDArray[np.float64]
    rotational_stiffness: NDArray[np.float64] | None = None
    angular_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    damping_ratio: float | None = None
    stiffness_frame: int = 0
    label: str = IMPEDANCE_LABEL

    @property
    def yaw(self) -> float:
        """Yaw of the commanded tool x axis (rad)."""
        return yaw_of_quaternion(self.quaternion)

    @property
    def rotation(self) -> NDArray[np.float64]:
        """The commanded tool orientation as a rotation matrix (3, 3)."""
        return quaternion_to_rotation(self.quaternion)


def _values(*parts: tuple[ArrayLike, int]) -> NDArray[np.float64]:
    return np.concatenate([np.asarray(v, dtype=np.float64).reshape(n) for v, n in parts])


def pack_impedance_command(position: ArrayLike, quaternion: ArrayLike, stiffness: ArrayLike,
                           velocity: ArrayLike | None = None) -> NDArray[np.float64]:
    """The 19 values of an ``impedance_v1`` command (for ``Float64MultiArray.data``).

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
    return _values((position, 3), (quaternion, 4), (stiffness, 9), (v, 3))


def pack_impedance_command_v2(position: ArrayLike, quaternion: ArrayLike, stiffness: ArrayLike,
                              rotational_stiffness: ArrayLike,
                              velocity: ArrayLike | None = None,
                              angular_velocity: ArrayLike | None = None,
                              damping_ratio: float = 1.0,
                              stiffness_frame: int = 0) -> NDArray[np.float64]:
    """The 33 values of an ``impedance_v2`` command (layout in ``docs/interfaces.md``).

    Parameters
    ----------
    position : array_like, shape (3,)
    quaternion : array_like, shape (4,)
    stiffness, rotational_stiffness : array_like, shape (3, 3)
        N/m and N m/rad, in the frame ``stiffness_frame``.
    velocity, angular_velocity : array_like, shape (3,), optional
        Feed-forward (m/s, rad/s in ``wam_base``); zero by default.
    damping_ratio : float
    stiffness_frame : int
        0: ``wam_base``, 1: the attractor's axes.

    Returns
    -------
    ndarray, shape (33,)
    """
    v = np.zeros(3) if velocity is None else velocity
    w = np.zeros(3) if angular_velocity is None else angular_velocity
    return _values((position, 3), (quaternion, 4), (stiffness, 9), (rotational_stiffness, 9),
                   (v, 3), (w, 3), (damping_ratio, 1), (stiffness_frame, 1))


def _layout(x: NDArray[np.float64], dims: Sequence[tuple[str, int, int]] | None) -> str:
    """The label of the command's layout, from ``dims`` or (empty layout) from its size."""
    if dims:
        known = [(label, n, n) for label, n in IMPEDANCE_LAYOUTS.items()]
        if len(dims) != 1 or tuple(dims[0]) not in known:
            raise CommandError(f'layout.dim must be one of {[[k] for k in known]}, got '
                               f'{[tuple(d) for d in dims]}')
        label = str(dims[0][0])
        if x.size != IMPEDANCE_LAYOUTS[label]:
            raise CommandError(f'command needs {IMPEDANCE_LAYOUTS[label]} values ({label}: '
                               f'{_CONTENT[label]}), got {x.size}')
        return label
    for label, n in IMPEDANCE_LAYOUTS.items():
        if x.size == n:
            return label
    raise CommandError(f'command needs {IMPEDANCE_SIZE} values ({IMPEDANCE_LABEL}: '
                       f'{_CONTENT[IMPEDANCE_LABEL]}) or {IMPEDANCE_V2_SIZE} '
                       f'({IMPEDANCE_V2_LABEL}: {_CONTENT[IMPEDANCE_V2_LABEL]}), got {x.size}')


def _stiffness(K: NDArray[np.float64], name: str, unit: str, low: float, high: float,
               tol: float) -> NDArray[np.float64]:
    """Symmetrised ``K`` (3, 3) if symmetric, positive definite and within ``[low, high]``."""
    asym = float(np.abs(K - K.T).max())
    scale = max(float(np.abs(K).max()), 1e-12)
    if asym > tol * scale:
        raise CommandError(f'{name} is not symmetric (max |K - K^T| = {asym:.3g} {unit})')
    Ks = 0.5 * (K + K.T)
    w = np.linalg.eigvalsh(Ks)
    if w[0] <= 0:
        raise CommandError(f'{name} is not positive definite (eigenvalues '
                           f'{np.round(w, 6).tolist()} {unit})')
    # a bound itself is accepted: the eigenvalues of a matrix clipped to it upstream come back
    # with rounding errors (2000.0000000002 for 2000)
    if w[0] < low * (1 - _BOUND_TOL) or w[-1] > high * (1 + _BOUND_TOL):
        raise CommandError(f'{name} eigenvalues {np.round(w, 3).tolist()} {unit} outside the '
                           f'range the driver applies, [{low:.4g}, {high:.4g}] {unit}: '
                           'refused, not clipped')
    return Ks


def _speed(v: NDArray[np.float64], name: str, unit: str, limit: float) -> None:
    speed = float(np.linalg.norm(v))
    if speed > limit:
        raise CommandError(f'feed-forward {name} {speed:.3f} {unit} above the limit '
                           f'{limit:.3f} {unit}')


def _quaternion(q: NDArray[np.float64]) -> NDArray[np.float64]:
    try:   # a driver takes any non-zero scale (stated in the module doc)
        return normalize_quaternion(q)
    except ValueError:
        raise CommandError(
            'orientation quaternion (indices 3-6) is zero; send a unit quaternion (x, y, z, w)'
        ) from None


def _parse_v2(x: NDArray[np.float64], limits: CommandLimits, translational: dict) -> dict:
    """The ``impedance_v2`` fields beyond the first version's (see :func:`_parse`)."""
    frame_code, ratio = x[32], float(x[31])
    if frame_code not in (0.0, 1.0):
        raise CommandError(f'stiffness_frame (index 32) must be 0 (wam_base) or 1 (attractor), '
                           f'got {frame_code:g}')
    if not (limits.damping_ratio_min <= ratio <= limits.damping_ratio_max):
        raise CommandError(f'damping ratio {ratio:g} outside [{limits.damping_ratio_min:g}, '
                           f'{limits.damping_ratio_max:g}]')
    Kr = _stiffness(x[16:25].reshape(3, 3), 'rotational stiffness K_r', 'N m/rad',
                    limits.rotational_stiffness_min, limits.rotational_stiffness_max,
                    limits.symmetry_tol)
    _speed(x[28:31], 'angular velocity', 'rad/s', limits.max_angular_speed)
    K = translational['stiffness']
    if frame_code == 1.0:   # the attractor's axes: K_base = R K R^T (same eigenvalues)
        R = quaternion_to_rotation(translational['quaternion'])
        K, Kr = R @ K @ R.T, R @ Kr @ R.T
    return {'stiffness': 0.5 * (K + K.T), 'rotational_stiffness': 0.5 * (Kr + Kr.T),
            'velocity': x[25:28].copy(), 'angular_velocity': x[28:31].copy(),
            'damping_ratio': ratio, 'stiffness_frame': int(frame_code),
            'label': IMPEDANCE_V2_LABEL}


def parse_impedance_command(data: ArrayLike, limits: CommandLimits | None = None, *,
                            dims: Sequence[tuple[str, int,
                                                 int]] | None = None) -> ImpedanceCommand:
    """Validate the values (and optionally the layout) of an impedance command.

    Parameters
    ----------
    data : array_like, shape (19,) or (33,)
        ``Float64MultiArray.data``.
    limits : CommandLimits, optional
    dims : sequence of (label, size, stride), optional
        ``layout.dim``; if given and not empty it must be ``[('impedance_v1', 19, 19)]`` or
        ``[('impedance_v2', 33, 33)]``; empty: the layout is told by the size.

    Returns
    -------
    ImpedanceCommand

    Raises
    ------
    CommandError
        With the reason (see the module doc).
    """
    limits = CommandLimits() if limits is None else limits
    try:
        x = np.asarray(data, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CommandError(f'command values are not numbers: {exc}') from None
    label = _layout(x, dims)
    bad = np.nonzero(~np.isfinite(x))[0]
    if bad.size:
        raise CommandError(f'command has non-finite values (NaN/inf) at indices {bad.tolist()}')
    fields = {'position': x[0:3].copy(), 'quaternion': _quaternion(x[3:7]),
              'stiffness': _stiffness(x[7:16].reshape(3, 3), 'stiffness K', 'N/m',
                                      limits.stiffness_min, limits.stiffness_max,
                                      limits.symmetry_tol)}
    if label == IMPEDANCE_V2_LABEL:
        fields.update(_parse_v2(x, limits, fields))
    else:
        fields['velocity'] = x[16:19].copy()
    _speed(fields['velocity'], 'velocity', 'm/s', limits.max_speed)
    limits.check_target(fields['position'])
    return ImpedanceCommand(**fields)
