"""What every retrieval returns (:class:`Trajectory`) and where a movement starts
(:class:`RobotState`)."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import quaternion as quat
from .._validation import as_float_array

__all__ = ['RobotState', 'Trajectory']


@dataclass(frozen=True)
class RobotState:
    """The robot's (or the commanded attractor's) state where a retrieval starts.

    Parameters
    ----------
    position : array_like, shape (d,)
        Position in the base frame (m), the model's non-time Euclidean outputs.
    velocity : array_like, shape (d,), optional
        Linear velocity (m/s, default 0).
    orientation : array_like, shape (4,), optional
        Unit quaternion ``(x, y, z, w)`` of the tool (pose models).
    angular_velocity : array_like, shape (3,), optional
        Body-frame angular velocity (rad/s, default 0).
    """

    position: NDArray[np.float64]
    velocity: NDArray[np.float64] | None = None
    orientation: NDArray[np.float64] | None = None
    angular_velocity: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        p = as_float_array(self.position, 'start position', ndim=1)
        object.__setattr__(self, 'position', p)
        v = np.zeros_like(p) if self.velocity is None else self.velocity
        object.__setattr__(self, 'velocity', as_float_array(v, 'start velocity', shape=p.shape))
        if self.orientation is not None:
            q = quat.check_quaternions(self.orientation, 'start orientation')
            if q.shape != (4,):
                raise ValueError(f'start orientation must be one quaternion, got {q.shape}')
            object.__setattr__(self, 'orientation', q)
        w = np.zeros(3) if self.angular_velocity is None else self.angular_velocity
        object.__setattr__(self, 'angular_velocity',
                           as_float_array(w, 'start angular velocity', shape=(3,)))


@dataclass(frozen=True)
class Trajectory:
    """A retrieved movement at times ``t``: positions, orientations or none, covariances.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Movement times (s).
    positions : ndarray, shape (T, d)
        Retrieved (or planned) positions in the base frame.
    covariances : ndarray, shape (T, m, m)
        The model's covariance at each time, over the tangent coordinates: the positions
        (``m = d``), then for pose models the body-frame rotation vector (``m = d + 3``,
        rad^2). What the stiffness is computed from.
    velocities : ndarray, shape (T, d)
        Linear velocities (m/s): the planned ones, or the finite differences of the retrieved
        positions.
    orientations : ndarray, shape (T, 4) or None
        Unit quaternions ``(x, y, z, w)`` (``w >= 0``), for models that retrieve them.
    angular_velocities : ndarray, shape (T, 3) or None
        Body-frame angular velocities (rad/s), with ``orientations``.
    """

    t: NDArray[np.float64]
    positions: NDArray[np.float64]
    covariances: NDArray[np.float64]
    velocities: NDArray[np.float64]
    orientations: NDArray[np.float64] | None = None
    angular_velocities: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        arrays = (self.t, self.positions, self.covariances, self.velocities,
                  self.orientations, self.angular_velocities)
        if not all(a is None or np.isfinite(a).all() for a in arrays):
            raise ValueError('the retrieved trajectory is not finite (NaN or infinite values): '
                             'the frames or the model are out of range')

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def means(self) -> NDArray[np.float64]:
        """``[positions, orientations]`` (T, d [+ 4]): what ``reproduce`` returns."""
        if self.orientations is None:
            return self.positions
        return np.concatenate([self.positions, self.orientations], axis=1)

    @property
    def position_covariances(self) -> NDArray[np.float64]:
        """The position block (T, d, d) of the covariances."""
        d = self.positions.shape[1]
        return self.covariances[:, :d, :d]

    @property
    def rotation_covariances(self) -> NDArray[np.float64] | None:
        """The rotation block (T, 3, 3, body-frame rotation vectors, rad^2), or None."""
        if self.orientations is None:
            return None
        d = self.positions.shape[1]
        return self.covariances[:, d:, d:]

    def row(self, i: int) -> Trajectory:
        """The trajectory at its ``i``-th time only (a length-1 trajectory)."""
        pick = slice(i, i + 1 if i != -1 else None)
        return Trajectory(self.t[pick], self.positions[pick], self.covariances[pick],
                          self.velocities[pick],
                          None if self.orientations is None else self.orientations[pick],
                          None if self.angular_velocities is None
                          else self.angular_velocities[pick])

    def with_times(self, t: ArrayLike) -> Trajectory:
        """The same trajectory with its time axis replaced (same length)."""
        t_arr = as_float_array(t, 't', shape=self.t.shape)
        return replace(self, t=t_arr)

    @classmethod
    def from_samples(cls, t: NDArray[np.float64], positions: NDArray[np.float64],
                     covariances: NDArray[np.float64],
                     orientations: NDArray[np.float64] | None = None) -> Trajectory:
        """A trajectory whose velocities are the finite differences of its samples
        (central inside, one-sided at the ends; zero for a single time)."""
        vel = _derivative(t, positions)
        ang = None
        if orientations is not None:
            ang = _angular_derivative(t, orientations)
        return cls(t, positions, covariances, vel, orientations, ang)


def _derivative(t: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    if t.shape[0] < 2:
        return np.zeros_like(x)
    return np.gradient(x, t, axis=0)


def _angular_derivative(t: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Body-frame angular velocities (T, 3) of quaternions ``q`` (T, 4) at times ``t``."""
    if t.shape[0] < 2:
        return np.zeros((t.shape[0], 3))
    steps = quat.log(quat.relative(q[:-1], q[1:])) / np.diff(t)[:, None]   # (T-1, 3)
    out = np.empty((t.shape[0], 3))
    out[0], out[-1] = steps[0], steps[-1]
    out[1:-1] = 0.5 * (steps[:-1] + steps[1:])
    return out
