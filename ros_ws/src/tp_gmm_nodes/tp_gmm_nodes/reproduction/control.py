"""One movement, one control tick at a time (:class:`MovementController`)."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core import quaternion as quat
from tp_gmm_core.retrieval import Retriever, RobotState
from tp_gmm_core.start import StartBlend

from ..impedance import ImpedancePolicy, angular_velocity
from ..planning import BackgroundPlanner, PlanRequest
from .commands import Command, Event, Movement, Tick, safe_attractor
from .config import ReproducerConfig
from .frames import FrameSet, TaskFrames
from .orientation import ToolOrientation
from .retrieval import frame_products
from .start import StartPlan

__all__ = ['MovementController']


@dataclass
class MovementController:
    """One movement: at every tick, time, GMR, a bounded impedance command, or a pause.

    Parameters
    ----------
    config : ReproducerConfig
        Bounds and timeouts (``control_rate``, ``max_attractor_speed``, ``pin_radius``,
        ``max_penetration``, ``floor_frame``, ``z_min``, ``driver_timeout``,
        ``frame_timeout``, stiffness bounds).
    duration : float
        Length of the movement (s).
    start : float
        Clock time (s) of the start.
    retrieval : Retriever
        The configured retrieval (:func:`make_retriever`; the controller's own: a plan keeps
        state).
    plan : StartPlan, optional
        Where the robot is and the start blend (:func:`plan_start`); without it the
        movement starts at the retrieved start, as the paper's reproduction does.
    tool : ToolOrientation, optional
        Where the commanded orientation comes from (default: from ``config`` for a
        position-only model, the ``orientation_frame``'s axes).
    planner : BackgroundPlanner, optional
        Re-plan a planning retrieval off the tick (:mod:`tp_gmm_nodes.planning`): the tick
        asks for a plan when the products changed and samples the current plan meanwhile.
        Without it the tick re-plans itself.

    Each :meth:`tick` gets the clock time, the frames and when the driver and each frame
    were last heard of, and returns a :class:`Tick`. The command is the retrieved mean plus
    the start blend's correction, ``mu(t) + w(t) (start - mu_0(0))``, with feed-forward
    velocity ``mu'(t)`` plus the blend's: frames that move during the movement change
    ``mu`` but not the offset. A retrieval that plans (``'lqt'``) starts at the measured
    pose and is re-planned from the last command's state whenever the frames' products
    change: its speed bound is part of the plan (the attractor's speed bound below then
    only guards, and a clip is reported). The tool orientation starts at the measured one
    the same way (:meth:`StartPlan.orientation`). The driver silent for ``driver_timeout``
    pauses the movement
    (no command, the time stands still) until it is back; a frame silent for
    ``frame_timeout`` is reported once, by name (its last valid pose is kept), and again when
    its poses come back. The attractor moves at most ``max_attractor_speed`` (from the
    measured start position, then over the real time since the last command, at most 10
    periods), never below ``z_min`` and, with a ``floor_frame``, at least
    ``pin_radius - max_penetration`` above that frame's origin (the dough's top).
    """

    config: ReproducerConfig
    duration: float
    start: float
    retrieval: Retriever
    plan: StartPlan | None = None
    tool: ToolOrientation | None = None
    planner: BackgroundPlanner | None = None
    movement: Movement = field(init=False)
    policy: ImpedancePolicy = field(init=False)
    last_attractor: NDArray[np.float64] | None = field(default=None, init=False)
    last_quaternion: tuple[int, NDArray[np.float64]] | None = field(default=None, init=False)
    last_command_time: float = field(init=False)
    first_command: NDArray[np.float64] | None = field(default=None, init=False)
    peak_speed: float = field(default=0.0, init=False)
    driver_silent: bool = field(default=False, init=False)
    stale_frames: set[str] = field(default_factory=set, init=False)
    clamp_warned: bool = field(default=False, init=False)
    speed_clips: int = field(default=0, init=False)
    last_command: Command | None = field(default=None, init=False)
    _last_command_t: float = field(default=0.0, init=False)
    _planner_error: str | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        c = self.config
        # The first tick is at movement time 0: the first command is the start itself.
        self.movement = Movement(self.duration, max_step=10 * c.period)
        self.policy = ImpedancePolicy.from_config(c)
        self.last_command_time = self.start
        if self.tool is None:
            self.tool = ToolOrientation.of(c)
        self._floor = c.frame_index(c.floor_frame)
        if self.plan is not None and self.plan.position is not None:
            self.last_attractor = self.plan.position     # the speed bound starts at the robot

    @property
    def blend(self) -> StartBlend | None:
        return None if self.plan is None else self.plan.blend

    def prepare(self, frames: FrameSet) -> None:
        """Plan the movement for ``frames`` from the start state before the first tick (a
        retrieval that plans; nothing otherwise), so that the first tick only samples it.

        Raises
        ------
        ValueError
            If no plan can be made (the node then refuses the start with the reason).
        """
        if self.retrieval.plans:
            self.retrieval.step(0.0, self.config.period, frames.A, frames.b,
                                state=self._state(0.0),
                                products=frame_products(self.retrieval, frames))
            report = getattr(self.retrieval.plan, 'steering', None)
            refusal = None if report is None else report.refusal()
            if refusal:                 # e.g. a keep-out region around the tool's start
                raise ValueError(refusal)

    def steer(self, frames: FrameSet, via_points: Sequence[Any], keep_out: Sequence[Any]
              ) -> Any:
        """Re-plan now, at the movement's time, from the last command's state, with these
        via-points and keep-out regions (:meth:`~tp_gmm_core.retrieval.LQTRetriever.try_steer`);
        returns the plan.

        Raises
        ------
        ValueError
            One line, the movement unchanged: a retrieval that does not plan, a region
            containing the tool, an unreachable via-point, a bad item.
        """
        if not hasattr(self.retrieval, 'try_steer'):
            raise ValueError(f'retrieval {self.config.retrieval} cannot be steered (set '
                             'retrieval:=lqt)')
        t = self.movement.elapsed
        return self.retrieval.try_steer(t, frames.A, frames.b, via_points=via_points,
                                        keep_out=keep_out, state=self._state(t),
                                        products=frame_products(self.retrieval, frames))

    def planned_path(self, t: NDArray[np.float64], frames: FrameSet, *,
                     retrieved: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The attractor path (T, 3) at movement times ``t`` for ``frames``, blend included.

        A retrieval that plans gives its current plan (``frames`` are those it was planned
        for). ``retrieved`` (T, 3): this movement's model's positions at ``t`` for
        ``frames`` when the caller has them already (the visualisation also shows the
        orientations), so that GMR over the path runs once.
        """
        planned = self.retrieval.planned(t)
        if planned is not None:
            return planned.positions
        if retrieved is None:
            retrieved = self.retrieval.path(t, frames.A, frames.b,
                                            products=frame_products(self.retrieval, frames)
                                            ).positions
        if self.blend is None:
            return retrieved
        return self.blend.apply(t, retrieved)

    def tick(self, now: float, *, frames: TaskFrames, last_tool_pose: float,
             last_frame_poses: Mapping[str, float]) -> Tick:
        """One control step at clock time ``now`` (s); ``last_frame_poses`` maps the name of
        each frame read from a topic to the clock time of its last valid pose (see the class
        docstring)."""
        c = self.config
        if now - last_tool_pose >= c.driver_timeout:
            self.movement.advance(now, driver_alive=False)
            if self.driver_silent:
                return Tick()
            self.driver_silent = True
            return Tick(events=(Event('error', f'robot driver silent (no {c.tool_pose_topic} for '
                                               f'{c.driver_timeout} s): commands stopped, '
                                               'movement paused', 'paused: robot driver silent'),))
        events = self._liveness_events(now, frames, last_frame_poses) + self._planner_events()
        t = self.movement.advance(now, driver_alive=True)
        snapshot = frames.current
        assert snapshot is not None, 'a movement starts only with frames'
        try:
            command, clamped = self._command(t, now, snapshot)
        except ValueError as exc:
            events.append(Event('error', f'no valid command at t={t:.3f} s ({exc}): '
                                         'robot told to hold'))
            return Tick(events=tuple(events), finished=f'error: {exc}')
        if clamped and not self.clamp_warned:
            self.clamp_warned = True
            events.append(Event('warning', self._clamp_text(t, snapshot)))
        self._record(command.position, now)
        if not self.movement.done:
            return Tick(command, tuple(events))
        events.append(Event('info', self._done_text()))
        return Tick(command, tuple(events), finished='done')

    def _planner_events(self) -> list[Event]:
        """A background re-plan that failed (once per reason; the current plan goes on)."""
        error = None if self.planner is None else self.planner.error
        if error == self._planner_error:
            return []
        self._planner_error = error
        if error is None:
            return [Event('info', 're-planning works again')]
        return [Event('warning', f're-plan failed ({error}): following the current plan')]

    def _liveness_events(self, now: float, frames: TaskFrames,
                         last_frame_poses: Mapping[str, float]) -> list[Event]:
        """The driver back after a silence, a frame silent or back (each by name)."""
        c = self.config
        events: list[Event] = []
        if self.driver_silent:
            self.driver_silent = False
            events.append(Event('info', 'robot driver is back: resuming the movement', 'moving'))
        for spec in frames.pose_frames:
            name = spec.name
            stale = now - last_frame_poses.get(name, -math.inf) > c.frame_timeout
            if stale and name not in self.stale_frames:
                self.stale_frames.add(name)
                events.append(Event('warning', f'no {name} pose for {c.frame_timeout} s: '
                                               'holding the last valid frames (nothing on '
                                               f'{spec.topic})'))
            elif not stale and name in self.stale_frames:
                self.stale_frames.discard(name)
                events.append(Event('info', f'{name} frames are updated again'))
        return events

    def _record(self, position: NDArray[np.float64], now: float) -> None:
        if self.last_attractor is not None:
            dt = max(now - self.last_command_time, 1e-9)
            self.peak_speed = max(self.peak_speed,
                                  float(np.linalg.norm(position - self.last_attractor)) / dt)
        if self.first_command is None:
            self.first_command = position
        self.last_attractor = position
        self.last_command_time = now

    def _done_text(self) -> str:
        text = f'movement done ({self.movement.duration:.2f} s'
        if self.plan is not None and self.plan.position is not None and \
                self.first_command is not None:
            start_error = float(np.linalg.norm(self.first_command - self.plan.position))
            text += f'; first attractor {1000 * start_error:.1f} mm from the measured start'
        text += f'; fastest attractor step {self.peak_speed:.3f} m/s'
        if self.speed_clips:
            text += (f'; the plan exceeded max_attractor_speed at {self.speed_clips} ticks '
                     '(clipped)')
        return text + ')'

    def _z_floor(self, frames: FrameSet) -> float:
        c = self.config
        if self._floor is None:
            return c.z_min
        return max(c.z_min, float(frames.positions[self._floor][2]) + c.pin_radius
                   - c.max_penetration)

    def _clamp_text(self, t: float, frames: FrameSet) -> str:
        floor = self._z_floor(frames)
        if self._floor is None or floor == self.config.z_min:
            return (f'retrieved path below z_min at t={t:.2f} s: attractor held at z >= '
                    f'{floor:.3f} m')
        return (f'retrieved path below the rolling height at t={t:.2f} s: attractor held at '
                f'z >= {floor:.3f} m (pin_radius - max_penetration above the '
                f'{frames.names[self._floor]})')

    def _command(self, t: float, now: float, frames: FrameSet) -> tuple[Command, bool]:
        c, h = self.config, self.config.period
        products = frame_products(self.retrieval, frames)
        background = self.planner is not None and self.retrieval.plans
        if background and self.retrieval.needs_plan(t, frames.A, frames.b, products):
            assert self.planner is not None
            self.planner.request(PlanRequest(self.retrieval, t, frames.A, frames.b,
                                             self._state(t), products))
        step = self.retrieval.step(t, h, frames.A, frames.b, state=self._state(t),
                                   products=products, replan=not background)
        mean, velocity = step.positions[0], step.velocities[0]
        if self.blend is not None and not self.retrieval.plans:
            correction, correction_velocity = self.blend.at(t)
            mean, velocity = mean + correction[0], velocity + correction_velocity[0]
        stiffness = self.policy.stiffness(step.position_covariances[0])
        # The speed bound uses the clock time since the last command (a late tick may move
        # further, up to 10 periods; an early one less): no step is faster than the bound.
        dt = min(max(now - self.last_command_time, 0.0), 10 * h)
        z_floor = self._z_floor(frames)
        target, velocity, clamped = safe_attractor(mean, velocity, self.last_attractor, dt=dt,
                                                   max_speed=c.max_attractor_speed,
                                                   z_floor=z_floor)
        if self.retrieval.plans:    # the plan's own bound should make a clip never happen
            floored = safe_attractor(mean, velocity, None, dt=dt, max_speed=c.max_attractor_speed,
                                     z_floor=z_floor)[0]
            self.speed_clips += int(not np.array_equal(target, floored))
        assert self.tool is not None
        retrieved = None if step.orientations is None else step.orientations[0]
        quaternion = self.tool.quaternion(frames, retrieved)
        if self.plan is not None:
            quaternion = self.plan.orientation(t, quaternion)
        # The rotation covariance is tangent at the retrieved mean: it says nothing about an
        # orientation taken from a frame's axes (then the constant rotational stiffness).
        rotation_cov = None if retrieved is None else step.rotation_covariances[0]
        rotational = self.policy.rotational(
            rotation_cov if self.tool.source == 'model' else None, retrieved)
        # Feed-forward only within one frame set: a new detection of the frames turns the
        # commanded orientation at once (detector noise), which is no velocity to follow.
        previous = self.last_quaternion
        omega = angular_velocity(
            previous[1] if previous is not None and previous[0] == frames.seq else None,
            quaternion, dt, c.max_angular_speed)
        self.last_quaternion = (frames.seq, quaternion)
        values = np.concatenate([target, quaternion, stiffness.ravel(), velocity,
                                 rotational.ravel(), omega])
        if not np.all(np.isfinite(values)):
            raise ValueError('refusing to send an impedance command with NaN or infinite values')
        planned = None if step.angular_velocities is None else step.angular_velocities[0]
        command = Command(target, quaternion, stiffness, velocity, rotational, omega,
                          c.damping_ratio, planned)
        self.last_command, self._last_command_t = command, t
        return command, clamped

    def _state(self, t: float) -> RobotState | None:
        """Where a plan starts at movement time ``t``: the measured pose before the first
        command, then the last command carried on at its velocities to ``t``."""
        last = self.last_command
        if last is None:
            return None if self.plan is None else self.plan.state()
        dt = t - self._last_command_t
        orientation = last.quaternion
        if last.planned_angular_velocity is not None:
            orientation = quat.exp_map(orientation, last.planned_angular_velocity * dt)
        return RobotState(last.position + last.velocity * dt, last.velocity, orientation,
                          last.planned_angular_velocity)
