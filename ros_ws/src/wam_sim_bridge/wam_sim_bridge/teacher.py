"""The simulated teacher of kinesthetic teaching.

A human demonstrates by pushing the gravity-compensated arm. Here the teacher's hands are a
spring-damper wrench on the tool point, pulling it along a reference from
``tp_gmm_core.tasks.dough_rolling_demo`` for the current dough (the task definition shared
with the synthetic benchmark), while keeping the pin horizontal and across the rolling
direction, and pressing lightly on the dough while rolling. The motion that is recorded is
the robot's own measured motion: it lags and deviates from the reference through the arm's
inertia, joint friction and the contact with the dough, on top of the reference's own
variability (start, amplitude, timing, tremor).

The reference starts where the tool point is when teaching begins and blends into the
generated demonstration over its approach phase, so there is no jump.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.tasks import PIN_RADIUS, Demonstration, Dough, dough_rolling_demo

from ._checks import CheckedNumbers
from .kinematics import pin_down_rotation, rotation_error, wrap_pin_yaw

__all__ = ['SimulatedTeacher', 'TeacherGains']

_APPROACH = 0.3  # fraction of the duration spent approaching in dough_rolling_demo


def _min_jerk(s: NDArray[np.float64]) -> NDArray[np.float64]:
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s * s)


@dataclass(frozen=True)
class TeacherGains(CheckedNumbers, positive=False, what='teacher '):
    """Impedance of the teacher's hands.

    Parameters
    ----------
    stiffness : float
        Translational stiffness of the hands (N/m), isotropic.
    damping : float
        Translational damping (N s/m).
    orientation_stiffness : float
        Rotational stiffness keeping the pin horizontal and oriented (N m/rad).
    orientation_damping : float
        Rotational damping (N m s/rad).
    press_force : float
        Extra downward force while rolling over the dough (N).
    max_force : float
        Saturation of the hands' force (N).
    """

    stiffness: float = 500.0
    damping: float = 60.0
    orientation_stiffness: float = 20.0
    orientation_damping: float = 1.5
    press_force: float = 4.0
    max_force: float = 60.0


class SimulatedTeacher:
    """One demonstration of rolling out ``dough``, as a wrench on the tool point.

    Parameters
    ----------
    dough : tp_gmm_core.tasks.Dough
    start : array_like, shape (3,)
        Tool point when the demonstration starts (``wam_base``, m).
    start_yaw : float
        Tool yaw then (rad).
    rng : numpy Generator
        Variability of the reference.
    duration : float
        Length of the demonstration (s).
    rate : float
        Sampling rate of the reference (Hz); the control rate.
    gains : TeacherGains, optional
    pin_radius : float
        Height of the tool point above the dough surface while rolling (m).
    variability : float
        Scale of the reference's random variations (0: nominal motion).
    """

    def __init__(self, dough: Dough, start: ArrayLike, start_yaw: float, rng: np.random.Generator,
                 *,
                 duration: float = 8.0, rate: float = 500.0, gains: TeacherGains | None = None,
                 pin_radius: float = PIN_RADIUS, variability: float = 1.0) -> None:
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f'duration must be a positive number of seconds, got {duration!r}')
        start = np.asarray(start, dtype=np.float64).reshape(3)
        self.dough = dough
        self.gains = TeacherGains() if gains is None else gains
        self.duration = float(duration)
        demo = dough_rolling_demo(dough, rng=rng, duration=duration, rate=rate, start=start,
                                  pin_radius=pin_radius, variability=variability)
        self.demo: Demonstration = demo
        t = demo.t
        blend = 1.0 - _min_jerk(t / (_APPROACH * duration))
        x = demo.x + (start - demo.x[0]) * blend[:, None]
        self.t = t
        self.x = x
        self.v = np.gradient(x, t, axis=0)
        yaw_goal = wrap_pin_yaw(dough.yaw, start_yaw)
        self.yaw = start_yaw + (yaw_goal - start_yaw) * _min_jerk(t / (_APPROACH * duration))
        roll_height = dough.thickness + pin_radius
        over = dough.contains_xy(x) & (np.abs(x[:, 2] - roll_height) < 0.01)
        self.pressing = over & (t > _APPROACH * duration)

    def reference(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64], float, bool]:
        """Reference at time ``t`` (s since the start): position (3,), velocity (3,), yaw,
        pressing."""
        i = int(np.clip(np.searchsorted(self.t, t), 0, len(self.t) - 1))
        return self.x[i], self.v[i], float(self.yaw[i]), bool(self.pressing[i])

    def wrench(self, t: float, position: ArrayLike, velocity: ArrayLike, rotation: ArrayLike,
               angular_velocity: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Force (3,) and torque (3,) of the hands on the tool point (``wam_base``)."""
        g = self.gains
        x_ref, v_ref, yaw, pressing = self.reference(t)
        force = g.stiffness * (x_ref - np.asarray(position)) + g.damping * (
            v_ref - np.asarray(velocity)
        )
        if pressing:
            force[2] -= g.press_force
        n = float(np.linalg.norm(force))
        if n > g.max_force:
            force *= g.max_force / n
        torque = (g.orientation_stiffness * rotation_error(rotation, pin_down_rotation(yaw))
                  - g.orientation_damping * np.asarray(angular_velocity))
        return force, torque

    def done(self, t: float) -> bool:
        """Whether the demonstration is over at ``t``."""
        return t >= self.duration
