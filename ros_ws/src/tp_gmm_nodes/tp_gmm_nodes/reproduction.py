"""Real-time reproduction logic of the ``reproducer`` node, without ROS.

* :class:`TaskFrames` turns validated dough poses into the paper's task parameters
  (robot frame and dough frame) and tells when they moved enough to recompute products.
* :class:`ImpedancePolicy` turns a GMR output (mean, covariance) into an impedance command:
  attractor = mean, stiffness = scaled precision with its eigenvalues clipped.
* :class:`Movement` advances the movement's time, pauses it while the robot driver is
  silent, and reports when it is over.

Everything raises :class:`ValueError` with a reason on bad input; the node logs the reason
and tells the robot to hold.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.frames import object_frame, quaternion_to_rotation, robot_frame, rotation_to_quaternion

__all__ = [
    'ImpedancePolicy',
    'Movement',
    'TaskFrames',
    'check_model',
    'model_duration',
    'safe_attractor',
    'tool_orientation',
]


def check_model(model: Any) -> None:
    """The reproducer serves models of the paper's task: D = 4 ([t, x, y, z]) and P = 2 frames.

    Raises
    ------
    ValueError
        If the model is not fitted or its dimensions differ.
    """
    try:
        k, p, d = model._dims()
    except (AttributeError, ValueError) as exc:
        raise ValueError(f'not a fitted task-parameterized model ({exc})') from None
    if d != 4 or p != 2:
        raise ValueError(f'the model has D = {d}, P = {p}; the reproducer needs D = 4 ([t, x, y, z]) '
                         'and P = 2 frames (robot, dough)')


def model_duration(model: Any) -> float:
    """Duration of the movement (s): from the training data when recorded, else from the components.

    The trainer stores the longest demonstration time as ``training_metadata_['t_max']``.
    Otherwise the end of the time span the components cover is used (centre + 1.5 sd).
    """
    meta = getattr(model, 'training_metadata_', {}) or {}
    t_max = meta.get('t_max')
    if isinstance(t_max, (int, float)) and math.isfinite(t_max) and t_max > 0:
        return float(t_max)
    means = getattr(model, 'means_', None)
    covs = getattr(model, 'covariances_', None)
    if means is not None and covs is not None and np.ndim(means) == 3 and np.ndim(covs) == 4:
        return float(np.max(means[:, 0, 0] + 1.5 * np.sqrt(covs[:, 0, 0, 0])))
    raise ValueError('cannot tell the movement duration of this model; set the duration parameter')


def tool_orientation(dough_rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tool quaternion (x, y, z, w): z axis down, pin axis along the dough's major axis.

    The pin rolls along the dough's x axis (minor axis), so its axis (the tool's y axis)
    lies along the dough's y axis: tool = dough frame rotated by pi about x.
    """
    flip = np.diag([1.0, -1.0, -1.0])
    return rotation_to_quaternion(dough_rotation @ flip)


@dataclass
class TaskFrames:
    """The current task parameters built from dough poses.

    Parameters
    ----------
    position_threshold : float
        A dough moving less than this (m) keeps the current products.
    angle_threshold : float
        Same for rotation (rad).
    workspace_min, workspace_max : array_like, shape (3,)
        A dough pose outside this box is rejected.
    """

    position_threshold: float = 0.001
    angle_threshold: float = math.radians(0.5)
    workspace_min: ArrayLike = (-1.5, -1.5, -0.5)
    workspace_max: ArrayLike = (1.5, 1.5, 1.5)
    position: NDArray[np.float64] | None = field(default=None, init=False)
    rotation: NDArray[np.float64] | None = field(default=None, init=False)
    A: NDArray[np.float64] | None = field(default=None, init=False)
    b: NDArray[np.float64] | None = field(default=None, init=False)
    updates: int = field(default=0, init=False)

    @staticmethod
    def validate_pose(position: ArrayLike, quaternion: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position (3,) and rotation (3, 3) of a dough pose, or ValueError saying what is wrong."""
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f'dough position {p.tolist()} is not 3 finite numbers')
        R = quaternion_to_rotation(quaternion)   # rejects NaN and non-unit quaternions
        return p, R

    def update(self, position: ArrayLike, quaternion: ArrayLike) -> bool:
        """Take a new dough pose; True when the frames moved beyond the thresholds (or are new).

        Raises
        ------
        ValueError
            On NaN, a non-unit quaternion, or a pose outside the workspace (the frames keep
            their last valid value).
        """
        p, R = self.validate_pose(position, quaternion)
        lo, hi = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
        if np.any(p < lo) or np.any(p > hi):
            raise ValueError(f'dough position {np.round(p, 3).tolist()} is outside the workspace '
                             f'{lo.tolist()} .. {hi.tolist()}')
        if self.position is not None and self.rotation is not None:
            moved = np.linalg.norm(p - self.position)
            cos_angle = np.clip((np.trace(self.rotation.T @ R) - 1.0) / 2.0, -1.0, 1.0)
            if moved < self.position_threshold and math.acos(cos_angle) < self.angle_threshold:
                return False
        A1, b1 = robot_frame(4)
        A2, b2 = object_frame(p, R)
        self.position, self.rotation = p, R
        self.A, self.b = np.stack([A1, A2]), np.stack([b1, b2])
        self.updates += 1
        return True

    @property
    def ready(self) -> bool:
        return self.A is not None


@dataclass
class ImpedancePolicy:
    """Stiffness from the retrieved precision: ``K = clip(scale * Sigma^-1)``.

    Parameters
    ----------
    stiffness_scale : float
        N/m per unit of precision (1/m^2): a 3 mm standard deviation (precision 1.1e5) gives
        1100 N/m with the default 0.01.
    stiffness_min, stiffness_max : float
        Bounds of the stiffness eigenvalues (N/m); the principal directions are kept.
    """

    stiffness_scale: float = 0.01
    stiffness_min: float = 300.0
    stiffness_max: float = 2000.0

    def __post_init__(self) -> None:
        if not (0 < self.stiffness_min <= self.stiffness_max) or not self.stiffness_scale > 0:
            raise ValueError('need 0 < stiffness_min <= stiffness_max and stiffness_scale > 0')

    def stiffness(self, covariance: ArrayLike) -> NDArray[np.float64]:
        """Clipped stiffness (3, 3) of a covariance (3, 3); ValueError if it is not SPD or not finite."""
        cov = np.asarray(covariance, dtype=np.float64)
        if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
            raise ValueError('the retrieved covariance is not a finite 3x3 matrix')
        eigvals, eigvecs = np.linalg.eigh(0.5 * (cov + cov.T))
        if eigvals[0] <= 0:
            raise ValueError('the retrieved covariance is not positive definite')
        k = np.clip(self.stiffness_scale / eigvals, self.stiffness_min, self.stiffness_max)
        K = (eigvecs * k) @ eigvecs.T
        return 0.5 * (K + K.T)


class Movement:
    """Time of a running movement, paused while the robot driver is silent.

    Parameters
    ----------
    duration : float
        Length of the movement (s).
    max_step : float
        Largest advance of the movement time in one call (s).
    """

    def __init__(self, duration: float, *, max_step: float = math.inf) -> None:
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f'movement duration must be positive, got {duration}')
        self.duration = float(duration)
        self.max_step = float(max_step)
        self.elapsed = 0.0
        self._last_now: float | None = None
        self.paused = False

    def advance(self, now: float, *, driver_alive: bool) -> float:
        """Advance to clock time ``now`` (s) and return the movement time.

        While the driver is not alive the movement time stands still (the robot is not
        commanded, so it must not be made to jump ahead when it comes back).
        """
        if self._last_now is not None and driver_alive and not self.paused:
            # A late tick (the process was descheduled or frozen) advances at most max_step:
            # the movement slows down instead of jumping ahead of the robot.
            self.elapsed += min(max(0.0, now - self._last_now), self.max_step)
        self._last_now = now
        self.elapsed = min(self.elapsed, self.duration)
        return self.elapsed

    @property
    def done(self) -> bool:
        return self.elapsed >= self.duration


def safe_attractor(target: ArrayLike, velocity: ArrayLike, previous: ArrayLike | None, *,
                   dt: float, max_speed: float, z_floor: float,
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """Bound the commanded attractor: at most ``max_speed`` from the previous one, never below ``z_floor``.

    The speed bound keeps a moved dough or a late start from yanking the robot; the floor
    keeps the pin from being pulled into the dough or the worktop (GMR far outside the
    demonstrations can dip below the rolling height).

    Returns
    -------
    target : ndarray, shape (3,)
    velocity : ndarray, shape (3,)
        Feed-forward velocity, consistent with a speed-limited step.
    clamped : bool
        Whether the floor was applied.
    """
    x = np.asarray(target, dtype=np.float64).copy()
    v = np.asarray(velocity, dtype=np.float64).copy()
    if previous is not None:
        prev = np.asarray(previous, dtype=np.float64)
        step = x - prev
        norm = float(np.linalg.norm(step))
        limit = max_speed * dt
        if norm > limit:
            x = prev + step * (limit / norm)
            v = step * (max_speed / norm)
    clamped = bool(x[2] < z_floor)
    if clamped:
        x[2] = z_floor
        v[2] = max(v[2], 0.0)
    return x, v, clamped
