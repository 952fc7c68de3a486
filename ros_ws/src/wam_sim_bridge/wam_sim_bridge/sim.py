"""The simulated WAM driver without ROS: modes, commands, teaching, one control step at a time.

:class:`WamSimulation` owns a :class:`~.scene.WamScene` and runs the torque controller at
the control rate. Modes (``/wam/mode``):

* ``hold``: spring-damper to the pose where the hold started (``hold_stiffness``, the
  controller's ``orientation_stiffness``).
* ``impedance``: spring-damper to the last valid impedance command (``impedance_v2``: the
  commanded pose, stiffnesses and damping ratio; ``impedance_v1``: the pin kept horizontal at
  the commanded yaw, the driver's rotational stiffness); if none arrived within
  ``command_timeout`` (simulated seconds), or the last one was rejected, it holds the current
  position until the next valid command.
* ``teach``: gravity compensation only. :meth:`start_teaching` adds the simulated teacher,
  which pushes the tool along a dough-rolling demonstration; when it is over the robot holds.

Whatever the mode, the stiffness the controller applies follows the target's at most at
``max_stiffness_rate`` (N/m/s) and ``max_rotational_stiffness_rate`` (N m/rad/s), the
largest eigenvalue of the change per second: a command that jumps from soft to stiff (or
a hold after a soft command) ramps instead of kicking the arm (:attr:`applied_stiffness`).

Every public method is thread-safe (one lock): a ROS node calls them from its callbacks
while a simulation thread calls :meth:`step`.
"""
from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.frames import rotation_to_quaternion
from tp_gmm_core.tasks import Dough

from .command import IMPEDANCE_V2_LABEL, CommandLimits, ImpedanceCommand
from .controller import ControllerGains, ImpedanceController, ImpedanceTarget
from .kinematics import tool_yaw, wrap_pin_yaw
from .scene import DOUGH_COLOR, CameraModel, RobotState, WamScene
from .teacher import SimulatedTeacher, TeacherGains
from .wam_model import HOME_JOINTS, JOINT_FRICTION, ToolGeometry

__all__ = ['Mode', 'SimConfig', 'StepResult', 'Teacher', 'TeachingRun', 'WamSimulation']


class Mode(str, Enum):
    """Driver modes, as sent on ``/wam/mode`` and reported on ``/wam/mode_state``."""

    IMPEDANCE = 'impedance'
    HOLD = 'hold'
    TEACH = 'teach'

    @classmethod
    def parse(cls, text: str) -> Mode:
        """Mode from its name (case and surrounding blanks ignored); ValueError otherwise."""
        try:
            return cls(str(text).strip().lower())
        except ValueError:
            raise ValueError(
                f'unknown mode {text!r}; use one of {[m.value for m in cls]}'
            ) from None


@dataclass(frozen=True)
class SimConfig:
    """Everything fixed at start-up (see the node's parameters for the meaning of each)."""

    control_rate: float = 500.0
    gui: bool = False
    tool: ToolGeometry = field(default_factory=ToolGeometry)
    dough: Dough = field(default_factory=lambda: Dough(0.60, 0.0, 0.0))
    dough_color: tuple[int, int, int] = DOUGH_COLOR
    camera: CameraModel = field(default_factory=CameraModel)
    camera_rate: float = 15.0
    home: tuple[float, ...] = tuple(HOME_JOINTS.tolist())
    friction: tuple[float, ...] = tuple(JOINT_FRICTION.tolist())
    gains: ControllerGains = field(default_factory=ControllerGains)
    hold_stiffness: float = 600.0
    command_timeout: float = 0.2
    max_stiffness_rate: float = 2.0e4
    max_rotational_stiffness_rate: float = 1.0e3
    limits: CommandLimits = field(default_factory=CommandLimits)
    teacher: TeacherGains = field(default_factory=TeacherGains)
    teach_duration: float = 8.0
    teach_seed: int = 0
    teach_variability: float = 1.0

    def __post_init__(self) -> None:
        if not (10.0 <= self.control_rate <= 5000.0):
            raise ValueError(f'control_rate must be in [10, 5000] Hz, got {self.control_rate}')
        if not (0.1 <= self.camera_rate <= 120.0):
            raise ValueError(f'camera_rate must be in [0.1, 120] Hz, got {self.camera_rate}')
        if not (self.hold_stiffness > 0 and np.isfinite(self.hold_stiffness)):
            raise ValueError(f'hold_stiffness must be positive, got {self.hold_stiffness}')
        for name in ('command_timeout', 'max_stiffness_rate', 'max_rotational_stiffness_rate'):
            value = getattr(self, name)
            if not (value > 0 and np.isfinite(value)):
                raise ValueError(f'{name} must be positive, got {value}')
        if not (self.teach_duration > 0 and np.isfinite(self.teach_duration)):
            raise ValueError(f'teach_duration must be positive, got {self.teach_duration}')
        if not (self.teach_variability >= 0 and np.isfinite(self.teach_variability)):
            raise ValueError(f'teach_variability must be >= 0, got {self.teach_variability}')


@dataclass
class StepResult:
    """What one control step produced (for publishing).

    Attributes
    ----------
    time : float
        Simulated time after the step (s since start).
    q, qd, effort : ndarray, shape (7,)
        Joint positions, velocities and the commanded motor torques.
    position : ndarray, shape (3,)
        Tool point (``wam_base``).
    quaternion : ndarray, shape (4,)
        Tool orientation ``(x, y, z, w)``.
    frame_due : bool
        A camera frame (and dough ground truth) is due at this step.
    mode : Mode
    """

    time: float
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    effort: NDArray[np.float64]
    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    frame_due: bool
    mode: Mode


class Teacher(Protocol):
    """What a teaching run needs of a simulated teacher (:class:`~.teacher.SimulatedTeacher`,
    :class:`~.place_teacher.PlaceTeacher`): its wrench on the tool point and its end."""

    def wrench(self, t: float, position: ArrayLike, velocity: ArrayLike, rotation: ArrayLike,
               angular_velocity: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        ...

    def done(self, t: float) -> bool:
        ...


class TeachingRun:
    """A running demonstration of the simulated teacher; :meth:`wait` blocks until it ends."""

    def __init__(self, teacher: Teacher, start_time: float) -> None:
        self.teacher = teacher
        self.start_time = start_time
        self.event = threading.Event()
        self.success = False
        self.message = ''
        self.path_length = 0.0
        self.samples = 0
        self.positions: list[NDArray[np.float64]] = []
        self._last: NDArray[np.float64] | None = None

    def _record(self, position: NDArray[np.float64]) -> None:
        if self._last is not None:
            self.path_length += float(np.linalg.norm(position - self._last))
        self._last = position.copy()
        self.samples += 1
        if self.samples % 10 == 1:  # a light trace for callers (50 Hz at 500 Hz control)
            self.positions.append(position.copy())

    def _finish(self, success: bool, message: str) -> None:
        self.success, self.message = success, message
        self.event.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until the demonstration ends; True if it ended (successfully or not)."""
        return self.event.wait(timeout)


class WamSimulation:
    """Simulated WAM driver core (see the module doc).

    Parameters
    ----------
    config : SimConfig, optional
    log : callable, optional
        Receives ``(level, message)`` for events worth logging (``'info'``, ``'warn'``).
    """

    def __init__(self, config: SimConfig | None = None,
                 log: Callable[[str, str], None] | None = None) -> None:
        self.config = cfg = SimConfig() if config is None else config
        self.dt = 1.0 / cfg.control_rate
        self._log = log or (lambda level, msg: None)
        self._lock = threading.RLock()
        self.scene = WamScene(time_step=self.dt, gui=cfg.gui, tool=cfg.tool, dough=cfg.dough,
                              dough_color=cfg.dough_color, camera=cfg.camera,
                              friction=cfg.friction,
                              home=cfg.home)
        self.controller = ImpedanceController(cfg.gains)
        self._rng = np.random.default_rng(None if cfg.teach_seed < 0 else cfg.teach_seed)
        self.steps = 0
        self.time = 0.0
        self._frame_period = 1.0 / cfg.camera_rate
        self._next_frame = 0.0
        self.mode = Mode.HOLD
        self._mode_changes: deque[Mode] = deque([Mode.HOLD])
        self._command: ImpedanceCommand | None = None
        self._command_time = -np.inf
        self._holding_reason: str | None = None
        self._hold_target: ImpedanceTarget | None = None
        self._teaching: TeachingRun | None = None
        self._last_effort = np.zeros(len(cfg.home))
        self._applied: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._closed = False

    # --- inputs (thread-safe) ------------------------------------------------------------
    def set_mode(self, mode: Mode | str) -> Mode:
        """Switch mode; switching away from ``teach`` aborts a running demonstration."""
        mode = Mode.parse(mode) if not isinstance(mode, Mode) else mode
        with self._lock:
            self._set_mode(mode)
            return self.mode

    def command(self, cmd: ImpedanceCommand) -> None:
        """Take a validated impedance command (used in ``impedance`` mode)."""
        with self._lock:
            self._command = cmd
            self._command_time = self.time
            if self._holding_reason is not None and self.mode is Mode.IMPEDANCE:
                self._log('info', 'impedance command received: tracking the attractor again')
            self._holding_reason = None
            self._hold_target = None if self.mode is Mode.IMPEDANCE else self._hold_target

    def reject(self, reason: str) -> None:
        """A command was rejected: drop the last one and hold the current position."""
        with self._lock:
            self._command = None
            self._command_time = -np.inf
            if self.mode is Mode.IMPEDANCE:
                self._start_hold(f'rejected command ({reason})')

    def set_dough(self, dough: Dough) -> None:
        """Place, move or resize the dough (takes effect before the next step)."""
        with self._lock:
            self.scene.set_dough(dough)

    @property
    def dough(self) -> Dough:
        return self.scene.dough

    def reset(self) -> None:
        """Robot back to its home configuration at rest, mode ``hold``; aborts teaching."""
        with self._lock:
            self._abort_teaching('interrupted by a reset')
            self.scene.reset_robot(self.config.home)
            self._command = None
            self._command_time = -np.inf
            self._set_mode(Mode.HOLD)
            self._hold_target = None
            self._start_hold(None)

    def start_teaching(self, duration: float | None = None) -> TeachingRun:
        """Start a demonstration of the simulated teacher for the current dough.

        Switches to ``teach``; the returned run ends (``wait()``) after ``duration``
        simulated seconds, and the robot then holds. A run already in progress is aborted.
        """
        with self._lock:
            self._abort_teaching('replaced by a new demonstration')
            cfg = self.config
            teacher = self._new_teacher(self.scene.robot_state(dynamics=False),
                                        cfg.teach_duration if duration is None else duration)
            self._set_mode(Mode.TEACH)
            run = TeachingRun(teacher, self.time)
            self._teaching = run
            return run

    def _new_teacher(self, state: RobotState, duration: float) -> Teacher:
        """The teacher of a demonstration starting at ``state`` (the scene's task: a
        subclass with another task overrides it)."""
        cfg = self.config
        return SimulatedTeacher(self.dough, state.position, tool_yaw(state.rotation), self._rng,
                                duration=duration, rate=cfg.control_rate, gains=cfg.teacher,
                                pin_radius=cfg.tool.pin_radius,
                                variability=cfg.teach_variability)

    def pop_mode_changes(self) -> list[Mode]:
        """Modes entered since the last call (for ``/wam/mode_state``)."""
        with self._lock:
            out = list(self._mode_changes)
            self._mode_changes.clear()
            return out

    # --- the control step ----------------------------------------------------------------
    def step(self) -> StepResult:
        """Advance one control period: measure the state, compute torques, step the physics.

        The result holds the state *measured* at the start of the step, stamped with its
        time, and the torques applied during the step.
        """
        with self._lock:
            state = self.scene.robot_state()
            t_meas = self.time
            wrench = None
            if self.mode is Mode.TEACH:
                tau = self.controller.gravity_compensation(state)
                self._applied = None
                run = self._teaching
                if run is not None:
                    t_run = t_meas - run.start_time
                    run._record(state.position)
                    if run.teacher.done(t_run):
                        self._teaching = None
                        self._set_mode(Mode.HOLD)
                        run._finish(True, f'demonstration over: {t_run:.2f} s, path length '
                                          f'{run.path_length:.3f} m, {run.samples} control steps')
                        tau = self.controller.torques(state,
                                                      self._ramped(self._current_target(state)))
                    else:
                        wrench = run.teacher.wrench(t_run, state.position, state.velocity,
                                                    state.rotation,
                                                    state.angular_velocity)
            else:
                tau = self.controller.torques(state, self._ramped(self._current_target(state)))
            self.scene.step(tau, state.qd, wrench)
            self._last_effort = tau
            self.steps += 1
            self.time = self.steps * self.dt
            frame_due = t_meas + 1e-9 >= self._next_frame
            if frame_due:
                self._next_frame += self._frame_period
                if self._next_frame <= t_meas:  # never queue a backlog of frames
                    self._next_frame = t_meas + self._frame_period
            return StepResult(time=t_meas, q=state.q, qd=state.qd, effort=tau,
                              position=state.position,
                              quaternion=rotation_to_quaternion(state.rotation, validate=False),
                              frame_due=frame_due, mode=self.mode)

    def render(self) -> NDArray[np.uint8]:
        """A camera image (height, width, 3) of the current scene."""
        with self._lock:
            return self.scene.render()

    @property
    def applied_stiffness(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The translational (3, 3, N/m) and rotational (3, 3, N m/rad) stiffness of the last
        control step in ``wam_base`` (None before the first step, and in teach mode)."""
        with self._lock:
            return self._applied

    def state(self) -> RobotState:
        """The robot's current state (with dynamics)."""
        with self._lock:
            return self.scene.robot_state()

    def close(self) -> None:
        """Abort teaching and disconnect PyBullet (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._abort_teaching('the simulator is shutting down')
            self.scene.close()
            self._closed = True

    # --- internals (lock held) -----------------------------------------------------------
    def _set_mode(self, mode: Mode) -> None:
        if mode is not Mode.TEACH:
            self._abort_teaching(f'mode switched to {mode.value}')
        if mode is self.mode:
            return
        self.mode = mode
        self._mode_changes.append(mode)
        self._hold_target = None
        self._holding_reason = None
        if mode is Mode.HOLD:
            self._start_hold(None)

    def _abort_teaching(self, reason: str) -> None:
        run, self._teaching = self._teaching, None
        if run is not None:
            run._finish(False, f'demonstration aborted after {self.time - run.start_time:.2f} s: '
                               f'{reason}')
            self._log('warn', f'teacher demonstration aborted: {reason}')

    def _start_hold(self, reason: str | None) -> None:
        """Hold the current pose from now on (``reason`` None for the hold mode itself)."""
        state = self.scene.robot_state(dynamics=False)
        self._hold_target = ImpedanceTarget(
            position=state.position.copy(), rotation=state.rotation.copy(),
            stiffness=self.config.hold_stiffness * np.eye(3),
            rotational_stiffness=self.config.gains.orientation_stiffness * np.eye(3))
        if reason is not None and self._holding_reason != reason:
            self._log('warn', f'holding position: {reason}')
        self._holding_reason = reason

    def _ramped(self, target: ImpedanceTarget) -> ImpedanceTarget:
        """``target`` with the stiffness that may be applied now (see the module doc)."""
        cfg = self.config
        wanted = (np.asarray(target.stiffness), np.asarray(target.rotational_stiffness))
        if self._applied is None:
            self._applied = wanted
            return target
        out = []
        for old, new, rate in zip(self._applied, wanted,
                                  (cfg.max_stiffness_rate, cfg.max_rotational_stiffness_rate)):
            change = float(np.linalg.norm(new - old, 2))
            limit = rate * self.dt
            # a convex combination of two SPD matrices stays SPD
            out.append(new if change <= limit else old + (new - old) * (limit / change))
        self._applied = (out[0], out[1])
        if out[0] is wanted[0] and out[1] is wanted[1]:
            return target
        return replace(target, stiffness=out[0], rotational_stiffness=out[1])

    @staticmethod
    def _target_of(cmd: ImpedanceCommand, state: RobotState,
                   orientation_stiffness: float) -> ImpedanceTarget:
        """The controller's target for a command: the commanded pose (``impedance_v2``), or
        the pin horizontal at the commanded yaw the closest way round (``impedance_v1``)."""
        if cmd.label == IMPEDANCE_V2_LABEL and cmd.rotational_stiffness is not None:
            return ImpedanceTarget(cmd.position, cmd.rotation, cmd.stiffness,
                                   cmd.rotational_stiffness, cmd.velocity, cmd.angular_velocity,
                                   cmd.damping_ratio)
        yaw = wrap_pin_yaw(cmd.yaw, tool_yaw(state.rotation))
        return ImpedanceTarget.pin_down(cmd.position, yaw, cmd.stiffness, orientation_stiffness,
                                        cmd.velocity)

    def _current_target(self, state: RobotState) -> ImpedanceTarget:
        if self.mode is Mode.IMPEDANCE:
            cmd = self._command
            if cmd is not None and self.time - self._command_time <= self.config.command_timeout:
                return self._target_of(cmd, state, self.config.gains.orientation_stiffness)
            if self._holding_reason is None or self._hold_target is None:
                why = (
                    f'no impedance command for {self.config.command_timeout:g} s'
                    if cmd is not None
                    else 'no impedance command yet'
                )
                self._start_hold(why)
        if self._hold_target is None:
            self._start_hold(None)
        assert self._hold_target is not None
        return self._hold_target
