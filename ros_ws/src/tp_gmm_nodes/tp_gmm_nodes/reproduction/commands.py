"""What a control tick is made of: the movement's clock, the command's safety bounds, the
command and events a tick returns."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['Command', 'Event', 'Movement', 'safe_attractor', 'Tick']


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

    def advance(self, now: float, *, driver_alive: bool) -> float:
        """Advance to clock time ``now`` (s) and return the movement time.

        While the driver is not alive the movement time stands still (the robot is not
        commanded, so it must not be made to jump ahead when it comes back).
        """
        if self._last_now is not None and driver_alive:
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
    """Bound the commanded attractor: at most ``max_speed`` from the previous one, never below
    ``z_floor``.

    The speed bound keeps a moved dough or a late start from yanking the robot; the floor
    keeps the pin from being pulled into the dough or the worktop (GMR far outside the
    demonstrations can dip below the rolling height). The floor applies to the target, the
    bound to the step: from a previous attractor below the floor the attractor rises at
    most at ``max_speed``.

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
    clamped = bool(x[2] < z_floor)
    if clamped:        # the floor first, so that no step exceeds the speed bound
        x[2] = z_floor
        v[2] = max(v[2], 0.0)
    if previous is not None:
        prev = np.asarray(previous, dtype=np.float64)
        step = x - prev
        norm = float(np.linalg.norm(step))
        limit = max_speed * dt
        if norm > limit:
            x = prev + step * (limit / norm)
            v = step * (max_speed / norm)
    return x, v, clamped


@dataclass(frozen=True)
class Command:
    """An impedance command (``impedance_v2``): attractor position (3,), tool quaternion (4,),
    stiffness (3, 3, N/m), velocity (3,), rotational stiffness (3, 3, N m/rad) and angular
    velocity (3,, rad/s), all in ``wam_base``, and the damping ratio;
    ``planned_angular_velocity`` (3,, body frame, not sent) is the plan's where a plan gives
    one: a re-plan starts from it."""

    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    velocity: NDArray[np.float64]
    rotational_stiffness: NDArray[np.float64] = field(default_factory=lambda: 40.0 * np.eye(3))
    angular_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    damping_ratio: float = 1.0
    planned_angular_velocity: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class Event:
    """Something the node logs: ``level`` ('info', 'warning', 'error'), the text, a new status."""

    level: str
    text: str
    status: str | None = None


@dataclass(frozen=True)
class Tick:
    """What one control tick produced.

    ``command`` is sent when not None; ``events`` are logged in order; ``finished`` is the
    final status (``'done'``, ``'error: ...'``) when the movement ended with this tick: the
    node then tells the robot to hold.
    """

    command: Command | None = None
    events: tuple[Event, ...] = ()
    finished: str | None = None
