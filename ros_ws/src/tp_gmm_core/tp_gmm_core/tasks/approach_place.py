"""A three-frame task with a learned tool orientation: approach an object, pick it, place it.

The tool (a gripper, z axis along its fingers) starts above the worktop in the robot frame,
approaches an object lying on the worktop, grasps it from above with the gripper aligned
with the object's yaw, lifts it, carries it to a target while turning to the target's yaw
and tilting on the way (the carried object leans back, as a teacher carries a full cup),
places it aligned with the target's yaw, and retreats upwards. Frames (P = 3): the robot
base, the object and the target. The tool orientation thus depends on every frame: the
robot's at the start, the object's at the grasp, the target's at the placement, a blend of
both in between.

Datapoints are ``[t, x, y, z, qx, qy, qz, qw]`` (tool point in metres in the base frame,
orientation as a unit quaternion, ROS order), as :class:`tp_gmm_core.PoseTPGMM` takes them.

Phases (fractions of the duration)::

    0.00-0.25  move to 10 cm above the object, turning from the start orientation to the grasp
    0.25-0.35  descend onto the object          0.35-0.42  grasp (still)
    0.42-0.52  lift by 12 cm                    0.52-0.78  carry to 12 cm above the target,
                                                           turning to its yaw, tilted midway
    0.78-0.88  descend onto the target          0.88-1.00  release and retreat 10 cm up

Demonstrations get human-like variability from a seeded generator: start pose, timing (a
smooth monotonic time warp), grasp and placement offsets of a few millimetres and degrees,
the tilt's amplitude, and a smooth tremor of position and orientation.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from ..frames import object_frame, robot_frame
from ._worktop import WorktopFrame
from .dough import _min_jerk, _smooth_noise, _teacher_clock
from .dough_situations import _check_count, _check_ranges, _spread_positions, _spread_yaws

__all__ = [
    'PLACE_AREA',
    'PLACE_START',
    'PlaceArea',
    'PlaceDemonstration',
    'PlaceSituation',
    'TablePose',
    'approach_place_demo',
    'demonstration_place_situations',
    'new_place_situations',
    'place_dataset_from_demos',
    'place_task_frames',
]

PLACE_START = (0.35, 0.0, 0.45)
"""Nominal start of the tool point in the robot frame (m)."""
GRIPPER_DOWN = np.array([1.0, 0.0, 0.0, 0.0])
"""Tool orientation relative to an object it grasps: rotated by pi about x (tool z down)."""
START_TILT = np.deg2rad(20.0)
"""The start orientation: gripper down, tilted by this about the base y axis (rad)."""
CARRY_TILT = np.deg2rad(25.0)
"""Nominal tilt about the tool's y axis midway through the carry (rad)."""
HOVER = 0.10          # height of the approach point above the object (m)
LIFT = 0.12           # lift and carry height above the grasp / placement (m)
RETREAT = 0.10        # retreat height after the release (m)


@dataclass(frozen=True)
class TablePose(WorktopFrame):
    """A pose on the worktop, the object or the target: ``TablePose(x, y, yaw, height)``.

    ``yaw`` takes any value (the task has no symmetry).
    """

    height: float = 0.03
    """Height of the frame origin above the worktop (m): the object's grasp point, or the top
    of the target where the object's bottom goes."""

    def __post_init__(self) -> None:
        for name in ('x', 'y', 'yaw', 'height'):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f'{name} must be finite, got {v!r}')

    @property
    def origin_height(self) -> float:
        """``height`` (m)."""
        return self.height

    @property
    def quaternion(self) -> NDArray[np.float64]:
        """Frame orientation ``(x, y, z, w)``, shape (4,)."""
        return np.array([0.0, 0.0, np.sin(self.yaw / 2), np.cos(self.yaw / 2)])

    def frame(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Task parameters ``A = blkdiag(1, R)`` (4, 4), ``b = [0, p]`` (4,)."""
        return object_frame(self.position, self.rotation)


@dataclass(frozen=True)
class PlaceSituation:
    """One situation of the task: the object to pick (``obj``) and the target to place it on."""

    obj: TablePose
    target: TablePose

    def frames(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The P = 3 frames (robot, object, target): A (3, 4, 4), b (3, 4)."""
        A0, b0 = robot_frame(4)
        A1, b1 = self.obj.frame()
        A2, b2 = self.target.frame()
        return np.stack([A0, A1, A2]), np.stack([b0, b1, b2])


@dataclass
class PlaceDemonstration:
    """Times (T,), tool positions (T, 3), orientations (T, 4) in the base frame; its situation."""

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    q: NDArray[np.float64]
    situation: PlaceSituation

    @property
    def data(self) -> NDArray[np.float64]:
        """Datapoints ``[t, x, y, z, qx, qy, qz, qw]``, shape (T, 8)."""
        return np.c_[self.t, self.x, self.q]


def _slerp(q0: NDArray[np.float64], q1: NDArray[np.float64],
           s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Geodesic from ``q0`` to ``q1`` (each (4,) or (T, 4)) at fractions ``s`` (T,)."""
    return quat.exp_map(q0, quat.log_map(q0, q1) * s[:, None])


def _phase(s: NDArray[np.float64], lo: float, hi: float) -> NDArray[np.float64]:
    """Min-jerk progress 0 -> 1 over the phase ``[lo, hi]`` of the normalised time ``s``."""
    return _min_jerk((s - lo) / (hi - lo))


def approach_place_demo(situation: PlaceSituation, *, rng: np.random.Generator | None = None,
                        duration: float = 10.0, rate: float = 20.0,
                        start: Sequence[float] = PLACE_START, variability: float = 1.0,
                        ) -> PlaceDemonstration:
    """A human-like demonstration: pick ``situation.obj``, place it on ``situation.target``.

    Parameters
    ----------
    situation : PlaceSituation
    rng, duration, rate, start, variability
        The teacher, as for :func:`~tp_gmm_core.tasks.dough_rolling_demo` (``start``: the
        nominal start of the tool point, default :data:`PLACE_START`).

    Returns
    -------
    PlaceDemonstration
    """
    rng, v, t, s, start_pt = _teacher_clock(duration, rate, rng, variability, start)
    n = t.shape[0]
    obj, target = situation.obj, situation.target
    q_start = quat.multiply(quat.exp(np.array([0.0, START_TILT + v * rng.normal(0, 0.05), 0.0])),
                            GRIPPER_DOWN)
    # Where the teacher grasps and places: a few mm and a couple of degrees off nominal.
    grasp_off = v * rng.normal(0, [0.003, 0.003, 0.001])
    place_off = v * rng.normal(0, [0.003, 0.003, 0.001])
    grasp_pt = obj.position + obj.rotation @ grasp_off
    place_pt = target.position + np.array([0.0, 0.0, obj.height]) + target.rotation @ place_off
    yaw_off = quat.exp(np.c_[np.zeros((2, 2)), v * rng.normal(0, 0.03, 2)])   # ~2 deg
    q_grasp = quat.multiply(quat.multiply(obj.quaternion, yaw_off[0]), GRIPPER_DOWN)
    q_place = quat.multiply(quat.multiply(target.quaternion, yaw_off[1]), GRIPPER_DOWN)
    up = np.array([0.0, 0.0, 1.0])

    # Position: a chain of min-jerk segments between waypoints.
    waypoints = [(0.00, 0.25, start_pt, grasp_pt + HOVER * up),
                 (0.25, 0.35, grasp_pt + HOVER * up, grasp_pt),
                 (0.42, 0.52, grasp_pt, grasp_pt + LIFT * up),
                 (0.52, 0.78, grasp_pt + LIFT * up, place_pt + LIFT * up),
                 (0.78, 0.88, place_pt + LIFT * up, place_pt),
                 (0.88, 1.00, place_pt, place_pt + RETREAT * up)]
    x = np.repeat(start_pt[None], n, axis=0)
    for lo, hi, p0, p1 in waypoints:
        x = x + (p1 - p0) * _phase(s, lo, hi)[:, None]
    # The carry arcs up a little midway, as a hand does.
    carry = _phase(s, 0.52, 0.78)
    x[:, 2] += 0.04 * np.sin(np.pi * carry)

    # Orientation: start -> grasp while approaching, grasp -> place while carrying, with a tilt
    # about the tool's y axis that peaks midway through the carry.
    q = _slerp(q_start, q_grasp, _phase(s, 0.0, 0.25))
    turned = _slerp(q_grasp, q_place, carry)
    tilt = (CARRY_TILT + v * rng.normal(0, 0.05)) * np.sin(np.pi * carry)
    turned = quat.multiply(turned, quat.exp(np.c_[np.zeros(n), tilt, np.zeros(n)]))
    q = np.where((s >= 0.52)[:, None], turned, q)

    # Tremor of the teacher's hand: position (m) and orientation (rad), smaller while grasping.
    still = ((s > 0.33) & (s < 0.44)) | ((s > 0.86) & (s < 0.90))
    x = x + _smooth_noise(t, rng, v * 0.002, 3) * np.where(still, 0.2, 1.0)[:, None]
    q = quat.multiply(q, quat.exp(_smooth_noise(t, rng, v * 0.01, 3)))
    return PlaceDemonstration(t=t, x=x, q=quat.canonical(q), situation=situation)


def place_task_frames(situation: PlaceSituation,
                      n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The P = 3 frames for ``n`` datapoints: A (n, 3, 4, 4), b (n, 3, 4)."""
    A, b = situation.frames()
    return np.broadcast_to(A, (n, 3, 4, 4)).copy(), np.broadcast_to(b, (n, 3, 4)).copy()


def place_dataset_from_demos(demos: Sequence[PlaceDemonstration]) -> tuple[
        NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Stack demonstrations: ``X`` (N, 8), ``A`` (N, 3, 4, 4), ``b`` (N, 3, 4), lengths (M,)."""
    if not demos:
        raise ValueError('at least one demonstration is needed')
    frames = [place_task_frames(d.situation, len(d.t)) for d in demos]
    lengths = np.array([len(d.t) for d in demos], dtype=np.int64)
    return (np.concatenate([d.data for d in demos]), np.concatenate([f[0] for f in frames]),
            np.concatenate([f[1] for f in frames]), lengths)


# ---------------------------------------------------------------------------- situations
@dataclass(frozen=True)
class PlaceArea:
    """Where demonstrated objects and targets lie.

    Parameters
    ----------
    object_x, object_y, target_x, target_y : tuple of 2 floats
        Ranges of the object's and the target's positions in the robot frame (m).
    yaw : tuple of 2 floats
        Range of both yaws (rad).
    """

    object_x: tuple[float, float] = (0.40, 0.60)
    object_y: tuple[float, float] = (0.15, 0.35)
    target_x: tuple[float, float] = (0.40, 0.60)
    target_y: tuple[float, float] = (-0.35, -0.15)
    yaw: tuple[float, float] = (-np.pi / 4, np.pi / 4)

    def __post_init__(self) -> None:
        _check_ranges(self, ('object_x', 'object_y', 'target_x', 'target_y', 'yaw'))


PLACE_AREA = PlaceArea()
"""The demonstrated area: objects on the robot's left (y 0.15-0.35 m), targets on its right
(y -0.35 to -0.15 m), both 0.40-0.60 m in front, yaws within +-45 deg."""


def demonstration_place_situations(rng: np.random.Generator, n: int = 6, *,
                                   area: PlaceArea = PLACE_AREA) -> list[PlaceSituation]:
    """``n`` situations spread over ``area``: objects and targets around their boxes, yaws
    evenly spread over the yaw range (independent random orders for objects and targets)."""
    n = _check_count(n)
    objs = _spread_positions(rng, n, area.object_x, area.object_y)
    targets = _spread_positions(rng, n, area.target_x, area.target_y)
    yo, yt = _spread_yaws(rng, n, area.yaw), _spread_yaws(rng, n, area.yaw)
    return [PlaceSituation(TablePose(float(o[0]), float(o[1]), float(a)),
                           TablePose(float(g[0]), float(g[1]), float(c)))
            for o, g, a, c in zip(objs, targets, yo, yt)]


def _outside(rng: np.random.Generator, points: NDArray[np.float64],
             distance: tuple[float, float]) -> NDArray[np.float64]:
    """A position ``distance`` (m) outside the bounding box of ``points`` (M, 2), on their side
    of the robot (the sign of y) and in front of it."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    side = np.sign(points[:, 1].mean()) or 1.0
    for _ in range(1000):
        p = rng.uniform(lo - distance[1], hi + distance[1])
        gap = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0))
        if distance[0] <= gap <= distance[1] and p[1] * side > 0.05 and p[0] > 0.25:
            return p
    raise ValueError(f'no position within {distance} m of the box {lo} - {hi}; lower distance')


def _wrap(angle: float) -> float:
    return float(np.mod(angle + np.pi, 2 * np.pi) - np.pi)


def _new_yaws(rng: np.random.Generator, yaws: NDArray[np.float64], beyond: tuple[float, float],
              max_relative: float | None) -> tuple[float, float]:
    """Object and target yaws ``beyond`` (rad) outside the interval of ``yaws``, each on a
    random side, with a relative yaw of at most ``max_relative``."""
    lo, hi = float(yaws.min()), float(yaws.max())
    for _ in range(1000):
        gaps, upper = rng.uniform(*beyond, 2), rng.random(2) < 0.5
        out = [hi + g if up else lo - g for g, up in zip(gaps, upper)]
        if max_relative is None or abs(_wrap(out[1] - out[0])) <= max_relative:
            return out[0], out[1]
    raise ValueError(f'no pair of new yaws within max_relative_yaw = {max_relative}; raise it')


def new_place_situations(demonstrated: Sequence[PlaceSituation], n: int,
                         rng: np.random.Generator, *, distance: tuple[float, float] = (0.08, 0.20),
                         yaw_beyond: tuple[float, float] = (0.25, 1.0),
                         max_relative_yaw: float | None = np.pi / 2) -> list[PlaceSituation]:
    """``n`` situations never demonstrated: positions and yaws outside the demonstrated ones.

    Each object (target) lies ``distance`` (m) outside the bounding box of the demonstrated
    objects (targets), on the same side of the robot; each yaw lies ``yaw_beyond`` (rad)
    beyond the interval of the demonstrated yaws, on a random side. ``max_relative_yaw``
    (rad) bounds the yaw of the target relative to the object (the turn made while carrying):
    by default 90 deg, the largest relative yaw of the default demonstrated area; ``None``
    lets it reach 180 deg, turns never demonstrated (the nominal motion then turns the
    short way, whichever it is).
    """
    n = _check_count(n)
    if not demonstrated:
        raise ValueError('at least one demonstrated situation is needed')
    if not (0 <= distance[0] < distance[1]) or not (0 <= yaw_beyond[0] < yaw_beyond[1]):
        raise ValueError(f'distance and yaw_beyond must be (lo, hi) with 0 <= lo < hi, got '
                         f'{distance}, {yaw_beyond}')
    objects = np.array([[d.obj.x, d.obj.y] for d in demonstrated])
    targets = np.array([[d.target.x, d.target.y] for d in demonstrated])
    yaws = np.array([[d.obj.yaw, d.target.yaw] for d in demonstrated])
    out = []
    for _ in range(n):
        o, g = _outside(rng, objects, distance), _outside(rng, targets, distance)
        yo, yt = _new_yaws(rng, yaws, yaw_beyond, max_relative_yaw)
        out.append(PlaceSituation(TablePose(float(o[0]), float(o[1]), yo),
                                  TablePose(float(g[0]), float(g[1]), yt)))
    return out
