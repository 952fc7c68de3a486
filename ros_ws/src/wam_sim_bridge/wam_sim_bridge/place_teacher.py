"""The simulated teacher of the place task: kinesthetic teaching with the tool's orientation.

As for the dough (:mod:`.teacher`), the teacher's hands are a wrench on the tool point of
the gravity-compensated, otherwise free arm: a spring-damper force pulling the tool point
along a reference, and a spring-damper **torque** turning the tool along the reference's
orientation (the gripper down at the object's yaw for the grasp, turning to the target's
yaw and tilting while carrying, as :func:`tp_gmm_core.tasks.approach_place_demo` says). The
recorded motion is the arm's own: it lags the reference through the arm's inertia and joint
friction, and carries the grasped object, whose weight the teacher's hand holds (a force
up of the payload's weight while the gripper holds it, as a person feels the load).

The reference is ``approach_place_demo(situation, rng, duration, rate, start=tool point)``
for the current fixture and target (the task definition shared with ``make bench-place``),
blended from the tool's actual pose, position and orientation, over the approach phase
(the first quarter), so there is no jump.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core import quaternion as quat
from tp_gmm_core.tasks.approach_place import PlaceSituation, approach_place_demo

from .kinematics import rotation_error
from .scene import GRAVITY
from .teacher import TeacherGains, _min_jerk

__all__ = ['APPROACH', 'PlaceTeacher']

APPROACH = 0.25
"""Fraction of the duration spent approaching the object in ``approach_place_demo``: the
blend from the tool's actual start pose lasts that long."""
HAND_SMOOTHING = 0.03
"""Standard deviation (s) of the Gaussian the reference positions are smoothed with: the
generated tremor is damped by a step while grasping and placing, a jump of about a
millimetre in one sample at the control rate that would be a 0.5 m/s velocity spike in the
hands' damping."""


def _smooth(x: NDArray[np.float64], rate: float, sigma: float = HAND_SMOOTHING,
            ) -> NDArray[np.float64]:
    """``x`` (T, d) sampled at ``rate`` (Hz) low-passed by a Gaussian of ``sigma`` seconds
    (the ends held): a hand does not jump."""
    half = int(np.ceil(3 * sigma * rate))
    if half < 1 or len(x) < 2:
        return x
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / (sigma * rate)) ** 2)
    padded = np.concatenate([np.repeat(x[:1], half, 0), x, np.repeat(x[-1:], half, 0)])
    return np.stack([np.convolve(padded[:, j], k / k.sum(), mode='valid')
                     for j in range(x.shape[1])], axis=1)


def _angular_velocity(q: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """World-frame angular velocity (T, 3) of orientations ``q`` (T, 4) sampled at ``t`` (T,)."""
    step = quat.log(quat.multiply(q[1:], quat.conjugate(q[:-1])))       # world-frame rotations
    w = step / np.diff(t)[:, None]
    return np.r_[w[:1], 0.5 * (w[1:] + w[:-1]), w[-1:]]


class PlaceTeacher:
    """One demonstration of the place task for ``situation``, as a wrench on the tool point.

    Parameters
    ----------
    situation : PlaceSituation
        The fixture's frame (where the object is) and the target's.
    start : array_like, shape (3,)
        Tool point when the demonstration starts (``wam_base``, m).
    start_quaternion : array_like, shape (4,)
        Tool orientation then ``(x, y, z, w)``.
    rng : numpy Generator
        Variability of the reference.
    duration, rate : float
        Length of the demonstration (s); sampling rate of the reference (Hz, the control rate).
    gains : TeacherGains, optional
        The hands' impedance (``press_force`` is not used: nothing is pressed).
    variability : float
        Scale of the reference's random variations (0: nominal motion).
    payload : callable, optional
        The mass the tool carries now (kg); its weight is held by the teacher.
    """

    def __init__(self, situation: PlaceSituation, start: ArrayLike, start_quaternion: ArrayLike,
                 rng: np.random.Generator, *, duration: float = 10.0, rate: float = 500.0,
                 gains: TeacherGains | None = None, variability: float = 1.0,
                 payload: Callable[[], float] | None = None) -> None:
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f'duration must be a positive number of seconds, got {duration!r}')
        start = np.asarray(start, dtype=np.float64).reshape(3)
        q0 = quat.check_quaternions(np.asarray(start_quaternion, dtype=np.float64).reshape(4),
                                    'the start orientation')
        self.situation = situation
        self.gains = TeacherGains() if gains is None else gains
        self.duration = float(duration)
        self.payload = payload if payload is not None else (lambda: 0.0)
        demo = approach_place_demo(situation, rng=rng, duration=duration, rate=rate, start=start,
                                   variability=variability)
        self.demo = demo
        self.t = demo.t
        blend = 1.0 - _min_jerk(demo.t / (APPROACH * duration))
        smooth = _smooth(demo.x, rate)
        self.x = smooth + (start - smooth[0]) * blend[:, None]
        self.v = np.gradient(self.x, self.t, axis=0)
        offset = quat.log_map(demo.q[0], q0)            # body-frame, blended out like the position
        self.q = quat.exp_map(demo.q, offset[None, :] * blend[:, None])
        self.R = quat.to_rotation_matrix(self.q)
        self.omega = _angular_velocity(self.q, self.t)

    def _index(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.t, t), 0, len(self.t) - 1))

    def reference(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                           NDArray[np.float64], NDArray[np.float64]]:
        """Reference at time ``t`` (s since the start): position (3,), velocity (3,),
        quaternion (4,), world-frame angular velocity (3,)."""
        i = self._index(t)
        return self.x[i], self.v[i], self.q[i], self.omega[i]

    def wrench(self, t: float, position: ArrayLike, velocity: ArrayLike, rotation: ArrayLike,
               angular_velocity: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Force (3,) and torque (3,) of the hands on the tool point (``wam_base``)."""
        g, i = self.gains, self._index(t)
        force = g.stiffness * (self.x[i] - np.asarray(position)) + g.damping * (
            self.v[i] - np.asarray(velocity))
        n = float(np.linalg.norm(force))
        if n > g.max_force:
            force *= g.max_force / n
        force[2] += self.payload() * GRAVITY
        torque = (g.orientation_stiffness * rotation_error(rotation, self.R[i])
                  + g.orientation_damping * (self.omega[i] - np.asarray(angular_velocity)))
        return force, torque

    def done(self, t: float) -> bool:
        """Whether the demonstration is over at ``t``."""
        return t >= self.duration
