"""The start of a movement where the robot is: planned from there, or the offset blended out."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core import quaternion as quat
from tp_gmm_core.retrieval import Retriever, RobotState
from tp_gmm_core.start import StartBlend, blend_weight

from .commands import Event
from .config import ReproducerConfig
from .frames import FrameSet
from .orientation import ToolOrientation
from .retrieval import frame_products

__all__ = ['plan_start', 'StartPlan']


@dataclass(frozen=True)
class StartPlan:
    """How a movement starts: where the robot is, and the blend from there to the learned motion.

    Attributes
    ----------
    position : ndarray, shape (3,), or None
        The measured tool position at the start (None: unknown).
    retrieved : ndarray, shape (3,)
        The retrieved first point for the frames and the retrieval order at the start.
    blend : StartBlend or None
        The offset ``position - retrieved`` blended out over the movement's first seconds
        (None: no blend, the movement starts at the retrieved start).
    rotation_offset : ndarray, shape (3,), or None
        The measured tool orientation seen from the commanded one at the start (a
        body-frame rotation vector, rad: ``measured = commanded ⊗ exp(offset)``), blended out
        with the same weight as the position (None: the orientation is not blended).
    events : tuple of Event
        What to log about it (a lengthened blend).
    measured_orientation : ndarray, shape (4,), or None
        The measured tool orientation at the start.
    planned : bool
        The retrieval plans from the robot's state (``'lqt'``): the position needs no blend,
        nor a retrieved orientation.
    """

    position: NDArray[np.float64] | None
    retrieved: NDArray[np.float64]
    blend: StartBlend | None = None
    rotation_offset: NDArray[np.float64] | None = None
    events: tuple[Event, ...] = ()
    measured_orientation: NDArray[np.float64] | None = None
    planned: bool = False
    angle_from_retrieved: float | None = None

    @property
    def distance(self) -> float | None:
        """How far (m) the robot was from the retrieved start."""
        if self.position is None:
            return None
        return float(np.linalg.norm(self.position - self.retrieved))

    @property
    def angle(self) -> float | None:
        """How far (rad) the tool orientation was from the commanded one at the start."""
        if self.angle_from_retrieved is not None:
            return self.angle_from_retrieved
        if self.rotation_offset is None:
            return None
        return float(np.linalg.norm(self.rotation_offset))

    def state(self) -> RobotState | None:
        """Where the movement starts (the measured pose, at rest), or None if unknown."""
        if self.position is None:
            return None
        return RobotState(self.position, orientation=self.measured_orientation)

    def orientation(self, t: float, commanded: NDArray[np.float64]) -> NDArray[np.float64]:
        """The quaternion (4,) to command at movement time ``t`` for the ``commanded`` one."""
        if self.blend is None or self.rotation_offset is None:
            return commanded
        w, _ = blend_weight((t - self.blend.t0) / self.blend.duration)
        return quat.exp_map(commanded, float(w) * self.rotation_offset)

    def summary(self) -> str:
        """One phrase for the start answer."""
        if self.position is None:
            return 'robot position unknown: starting at the retrieved start'
        text = f'robot {self.distance:.3f} m'
        if self.angle is not None:
            text += f' and {math.degrees(self.angle):.0f} deg'
        text += ' from the retrieved start'
        if self.planned:
            text += ', planned from there'
            if self.blend is not None:
                text += f' (the orientation blended out over {self.blend.duration:.2f} s)'
            return text
        if self.blend is None:
            return text + ', no start blend'
        return text + f', blended out over {self.blend.duration:.2f} s'


def plan_start(retriever: Retriever, frames: FrameSet, position: ArrayLike | None,
               config: ReproducerConfig, duration: float, *,
               orientation: ArrayLike | None = None,
               tool: ToolOrientation | None = None) -> StartPlan:
    """The start of a movement from the measured tool pose for ``frames``.

    A retrieval that plans (``'lqt'``) starts from the measured pose itself. For a GMR
    retrieval the offset from the retrieved first point to ``position`` (3,) is blended out
    over ``start_blend_duration`` seconds, lengthened when needed so that the blend alone
    adds at most half of ``max_attractor_speed`` (the other half is left to the learned
    motion). The offset from the commanded tool orientation to the measured
    ``orientation`` (quaternion x, y, z, w), when given, is blended out with the same weight
    (a dough turned far from the demonstrated ones would otherwise make the wrist turn at
    once and swing the tool point), unless the plan starts there (a pose model's
    orientation with ``'lqt'``). The commanded orientation is ``tool``'s (default from
    ``config``: the ``orientation_frame``'s axes): for a pose model the retrieved one at
    ``t = 0``.

    Raises
    ------
    ValueError
        If ``position`` is not 3 finite numbers or ``orientation`` not a unit quaternion.
    """
    first = retriever.reference.path([0.0], frames.A, frames.b,
                                     products=frame_products(retriever, frames))
    retrieved = np.array(first.positions[0], dtype=np.float64)
    if position is None:
        return StartPlan(None, retrieved, planned=retriever.plans)
    p = np.asarray(position, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f'the measured tool position {p.tolist()} is not 3 finite numbers')
    tool = tool if tool is not None else ToolOrientation.of(config)
    q = rotation = None
    if orientation is not None:
        q = quat.check_quaternions(orientation, 'the measured tool orientation')
        retrieved_q = None if first.orientations is None else first.orientations[0]
        rotation = quat.log_map(tool.quaternion(frames, retrieved_q), q)
    if retriever.plans:
        return _planned_start(p, retrieved, q, rotation, tool, config)
    offset = p - retrieved
    seconds = config.start_blend_duration
    if seconds == 0 or not (np.any(offset) or (rotation is not None and np.any(rotation))):
        return StartPlan(p, retrieved, rotation_offset=rotation, measured_orientation=q)
    events = []
    limit = 0.5 * config.max_attractor_speed
    needed = StartBlend.min_duration(offset, limit)
    if needed > seconds:
        events.append(Event('info', f'start blend lengthened from {seconds:.2f} s to '
                                    f'{needed:.2f} s: the robot is '
                                    f'{np.linalg.norm(offset):.3f} m from the retrieved start '
                                    'and the blend adds at most half of max_attractor_speed '
                                    f'({limit:.2f} m/s)'))
        seconds = needed
    if seconds > duration:
        events.append(Event('warning', f'the start blend ({seconds:.2f} s) outlasts the '
                                       f'{duration:.2f} s movement: it ends before the offset '
                                       'to the learned motion is gone'))
    return StartPlan(p, retrieved, StartBlend(offset, 0.0, seconds), rotation, tuple(events),
                     measured_orientation=q)


def _planned_start(position: NDArray[np.float64], retrieved: NDArray[np.float64],
                   orientation: NDArray[np.float64] | None,
                   rotation: NDArray[np.float64] | None, tool: ToolOrientation,
                   config: ReproducerConfig) -> StartPlan:
    """The start of a planned movement: the plan starts at the robot; an orientation taken
    from a frame's axes (not planned) is still blended from the measured one."""
    angle = None if rotation is None else float(np.linalg.norm(rotation))
    seconds = config.start_blend_duration
    if tool.source == 'model' or rotation is None or seconds == 0 or not np.any(rotation):
        return StartPlan(position, retrieved, measured_orientation=orientation, planned=True,
                         angle_from_retrieved=angle)
    blend = StartBlend(np.zeros(3), 0.0, seconds)       # the orientation's weight only
    return StartPlan(position, retrieved, blend, rotation, measured_orientation=orientation,
                     planned=True, angle_from_retrieved=angle)
