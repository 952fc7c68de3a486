"""Real-time reproduction logic of the ``reproducer`` node, without ROS.

* :class:`ReproducerConfig`: the node's parameters (declared once, see
  :mod:`tp_gmm_runtime.config`).
* :func:`check_model` says whether a model can be served with the configured task frames
  (:class:`~tp_gmm_nodes.task_layout.TaskLayout` of its header) and how
  (:class:`ServedModel`: position-only or pose model, where the orientation comes from).
* :class:`TaskFrames` turns validated poses of the configured frames (any P >= 1, the fixed
  base frame anywhere) into the paper's task parameters and tells when they moved enough
  to recompute products.
* :func:`make_retriever` is the configured retrieval of the served model (the core's
  :class:`~tp_gmm_core.retrieval.Retriever`: optimal-control tracking of the products by
  default, re-planned from the command's state when a frame moves; or GMR), and
  :func:`frame_products` the Eq. 5 products of a frame set, computed once and shared by the
  publication, the control tick and the visualisation.
* :class:`ToolOrientation`: the commanded orientation, retrieved (pose models) or from a
  frame's axes (the dough's).
* :class:`~tp_gmm_nodes.impedance.ImpedancePolicy` (re-exported here) turns a GMR output
  into the translational and rotational stiffness of the 6-D command (``impedance_v2``).
* :class:`Movement` advances the movement's time and pauses it while the driver is silent.
* :class:`MovementController` is one movement: it starts where the robot is (``'lqt'``:
  planned from there; a GMR retrieval: the offset to the retrieved start blended out,
  :class:`~tp_gmm_core.start.StartBlend`), and each control tick gives movement time, the
  retrieval's step, the impedance command with its safety bounds (speed, z floor), driver
  silence and stale frames, all returned as a :class:`Tick` (the command to send and the
  events to log); the node only publishes and logs.

Everything raises :class:`ValueError` with a reason on bad input; the node logs the reason
and tells the robot to hold.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core import quaternion as quat
from tp_gmm_core.frames import (
    quaternion_to_rotation,
    rotation_to_quaternion,
    task_frames_from_poses,
)
from tp_gmm_core.retrieval import METHODS, SERVED_METHOD, Retriever, RobotState
from tp_gmm_core.retrieval.lqt import (
    DEFAULT_CONTROL_WEIGHT,
    DEFAULT_RATE,
    DEFAULT_ROTATION_CONTROL_WEIGHT,
)
from tp_gmm_core.start import DEFAULT_START_DURATION, StartBlend, blend_weight
from tp_gmm_runtime.config import parameter

from .impedance import ImpedancePolicy, angular_velocity
from .planning import BackgroundPlanner, PlanRequest
from .task_layout import (
    DOUGH_FRAMES,
    POSE_DIMS,
    POSITION_DIMS,
    FrameSpec,
    TaskLayout,
    task_frame_config,
)

__all__ = [
    'Command',
    'Event',
    'FrameSet',
    'ImpedancePolicy',
    'Movement',
    'MovementController',
    'ORIENTATIONS',
    'PLAN_SPEED_FRACTION',
    'ReproducerConfig',
    'ServedModel',
    'StartPlan',
    'TaskFrames',
    'Tick',
    'ToolOrientation',
    'check_model',
    'frame_products',
    'make_retriever',
    'model_duration',
    'plan_start',
    'retrieval_mismatch',
    'safe_attractor',
    'tool_orientation',
]


ORIENTATIONS = ('auto', 'model', 'frame_axis')
"""Where the commanded tool orientation comes from (the ``orientation`` parameter)."""


PLAN_SPEED_FRACTION = 0.95
"""An ``lqt`` plan keeps within this fraction of ``max_attractor_speed`` and
``max_angular_speed``: the control loop bounds each step by the clock time since the last
command, and a tick a little early against the plan's knots (a loaded host) would otherwise
clip a plan that runs at the bound."""


@dataclass(frozen=True)
class ReproducerConfig(task_frame_config(runtime=False)):          # type: ignore[misc]
    """The ``reproducer`` node's parameters (all read at start-up)."""

    # Parameters of the dough-only reproducer -> what replaced them (refused with that hint).
    renamed: ClassVar[Mapping[str, str]] = {'dough_pose_topic': 'frame_topics',
                                            'dough_status_topic': 'frame_status_topic',
                                            'dough_timeout': 'frame_timeout',
                                            'retrieval_order': 'retrieval'}

    model_path: str = parameter(
        '', 'model file to load at start-up (empty: wait for the model topic)')
    model_topic: str = parameter(
        '/tp_gmm/model', 'topic carrying model files (std_msgs/UInt8MultiArray, transient local)')
    frame_status_topic: str = parameter(
        '/dough/status', "status of the detector giving the frames (std_msgs/String, "
        "'tracking' / 'lost: ...'): a lost report is logged; '' = none")
    tool_pose_topic: str = parameter(
        '/wam/tool_pose', 'measured tool pose from the robot driver (where a movement starts; '
        'liveness of the driver)')
    command_topic: str = parameter(
        '/wam/impedance_command', 'impedance command to the driver (impedance_v2, 33 values)')
    mode_topic: str = parameter('/wam/mode', "driver mode switch ('impedance' / 'hold')")
    base_frame: str = parameter('wam_base', 'frame of every published pose, path and marker')
    control_rate: float = parameter(
        200.0, 'rate of retrieval steps and impedance commands while moving (Hz)', gt=0)
    duration: float = parameter(
        0.0, 'movement duration (s); 0 = from the model (longest demonstration)', ge=0)
    retrieval: str = parameter(
        SERVED_METHOD, "how the movement is retrieved: 'lqt' (optimal control: the products' "
        'Gaussians tracked with a double or triple integrator and max_attractor_speed inside '
        "the optimisation, re-planned when a frame moves; every model), 'product-gmr' (the "
        "paper's Eq. 5 products, then GMR), 'gmr-product' (GMR in each frame, then the "
        "product; TP-GMM) or 'model' (a baseline's own GMR)", choices=tuple(METHODS))
    lqt_order: int = parameter(
        2, "'lqt': 2 (double integrator, acceleration cost) or 3 (triple, jerk cost)",
        ge=2, le=3)
    lqt_control_weight: float = parameter(
        DEFAULT_CONTROL_WEIGHT, "'lqt': weight of the control cost of the position against "
        'the tracking of the retrieved precision (s^4 per 1/m^2 for order 2): larger is '
        'smoother and follows imprecise phases less; 3 keeps fast precise strokes (the '
        'dough), 3000 smooths slow hand-overs (the place task; docs/retrieval.md)', gt=0)
    lqt_rotation_control_weight: float = parameter(
        DEFAULT_ROTATION_CONTROL_WEIGHT, "'lqt': the same for the orientation of pose models "
        '(s^4 per 1/rad^2)', gt=0)
    lqt_rate: float = parameter(
        DEFAULT_RATE, "'lqt': knots per second of the plan (the control loop interpolates)",
        gt=0)
    max_angular_speed: float = parameter(
        2.0, "the commanded tool orientation turns at most this fast (rad/s): 'lqt' plans a "
        "pose model's orientation within 95 % of it, and it bounds the feed-forward angular "
        'velocity',
        gt=0)
    orientation: str = parameter(
        'auto', "commanded tool orientation: 'model' (the retrieved one: pose models only), "
        "'frame_axis' (orientation_frame turned by pi about its x axis: tool z down, tool y "
        "along the frame's y, the rolling pin along the dough's major axis) or 'auto' "
        "('model' for pose models, 'frame_axis' for position-only ones)", choices=ORIENTATIONS)
    orientation_frame: str = parameter(
        'dough', "task frame the 'frame_axis' orientation follows ('' = none: then only pose "
        'models are served)')
    floor_frame: str = parameter(
        'dough', "task frame whose origin height sets a floor: the attractor stays "
        "pin_radius - max_penetration above it (the dough's top); '' = no floor but z_min")
    z_min: float = parameter(
        0.0, 'the attractor never goes below this height in base_frame (m): the worktop')
    start_blend_duration: float = parameter(
        DEFAULT_START_DURATION, 'a movement starts at the measured tool pose: with a GMR '
        'retrieval the offset to the retrieved start is blended out over this many seconds '
        '(lengthened so that the blend adds at most half of max_attractor_speed; 0 = no '
        "blend, start at the retrieved start); 'lqt' plans from the measured position, and "
        'blends only an orientation taken from a frame\'s axes over this time (0 = none)', ge=0)
    stiffness_scale: float = parameter(
        0.01, 'stiffness per unit of retrieved precision (N/m per 1/m^2)', gt=0)
    stiffness_min: float = parameter(
        300.0, 'lower bound of the stiffness eigenvalues (N/m): keeps the pin tracking along '
        'directions the demonstrations varied in (friction on the dough)', gt=0)
    stiffness_max: float = parameter(
        2000.0, 'upper bound of the stiffness eigenvalues (N/m)', gt=0)
    rotational_stiffness_scale: float = parameter(
        0.1, 'rotational stiffness per unit of retrieved rotational precision, pose models '
        '(N m/rad per 1/rad^2; body-frame rotation vectors)', gt=0)
    rotational_stiffness_min: float = parameter(
        5.0, 'lower bound of the rotational stiffness eigenvalues (N m/rad)', gt=0)
    rotational_stiffness_max: float = parameter(
        60.0, 'upper bound of the rotational stiffness eigenvalues (N m/rad)', gt=0)
    rotational_stiffness: float = parameter(
        40.0, "isotropic rotational stiffness when the orientation is not retrieved "
        "(position-only models, orientation 'frame_axis') (N m/rad)", gt=0)
    damping_ratio: float = parameter(
        1.0, 'damping ratio commanded to the driver (1 = critical on every mode)', gt=0)
    max_attractor_speed: float = parameter(
        0.5, "the commanded attractor moves at most this fast (m/s): 'lqt' plans within 95 % "
        'of it, a GMR retrieval is clipped to it', gt=0)
    pin_radius: float = parameter(
        0.03, 'rolling-pin radius (m): with a floor_frame, the tool point rolls this high '
        'above its origin (the dough surface)', gt=0)
    max_penetration: float = parameter(
        0.005, 'the attractor never goes more than this (m) below the floor_frame height',
        ge=0)
    driver_timeout: float = parameter(
        0.3, 'no tool pose for this long (s): stop commanding, pause the movement', gt=0)
    frame_timeout: float = parameter(
        1.0, 'no pose of a task frame for this long (s) while moving: warn naming the frame, '
        'keep its last valid pose', gt=0)
    position_threshold: float = parameter(
        0.001, 'a frame moving less than this (m) keeps the current products', ge=0)
    angle_threshold_deg: float = parameter(
        0.5, 'a frame rotating less than this (deg) keeps the current products', ge=0)
    path_steps: int = parameter(100, 'points of the published planned path', ge=2)
    visualisation_rate: float = parameter(
        10.0, 'highest rate of marker and path updates (Hz); they run on their own thread and '
        'never delay the products', gt=0)
    use_clock: str = parameter(
        'ros', "time base of the movement: 'ros' (node clock, follows use_sim_time) or 'wall'",
        choices=('ros', 'wall'))
    realtime_priority: int = parameter(
        0, 'SCHED_FIFO priority (1-99) of every thread of the node, so that on a loaded '
        'machine products and commands never wait for other processes (needs root, '
        'CAP_SYS_NICE or an rtprio limit); 0 = ordinary scheduling', ge=0, le=99)

    def _check(self) -> None:
        super()._check()
        if self.stiffness_min > self.stiffness_max:
            self._fail('stiffness_min', f'not exceed stiffness_max ({self.stiffness_max})')
        if self.rotational_stiffness_min > self.rotational_stiffness_max:
            self._fail('rotational_stiffness_min',
                       f'not exceed rotational_stiffness_max ({self.rotational_stiffness_max})')
        names = list(self.frame_names)
        for name in ('orientation_frame', 'floor_frame'):
            value = getattr(self, name)
            if value and value not in names:
                self._fail(name, f"be one of frame_names {names} or '', got {value!r}")
        if self.orientation == 'frame_axis' and not self.orientation_frame:
            self._fail('orientation_frame', "name a task frame when orientation is 'frame_axis'")

    def retriever_options(self, method: str, duration: float | None = None) -> dict[str, Any]:
        """Keywords of the core retriever of ``method`` from these parameters; ``duration``
        (s) is the movement's, the end a plan is made to (default: the model's)."""
        if method != 'lqt':
            return {}
        options = {'order': self.lqt_order, 'control_weight': self.lqt_control_weight,
                   'rotation_control_weight': self.lqt_rotation_control_weight,
                   'rate': self.lqt_rate,
                   'max_speed': PLAN_SPEED_FRACTION * self.max_attractor_speed,
                   'max_angular_speed': PLAN_SPEED_FRACTION * self.max_angular_speed}
        return options if duration is None else {**options, 'duration': float(duration)}

    @property
    def period(self) -> float:
        """Control period (s)."""
        return 1.0 / self.control_rate

    def frame_index(self, name: str) -> int | None:
        """Index of the task frame ``name`` in the configured order ('' -> None)."""
        return list(self.frame_names).index(name) if name else None


@dataclass(frozen=True)
class ServedModel:
    """How the reproducer serves an accepted model (:func:`check_model`).

    ``layout`` is the model's task (frames, dims); ``pose`` whether it learned the tool
    orientation (:class:`~tp_gmm_core.PoseTPGMM`, D = 8); ``orientation`` the resolved
    source of the commanded orientation, ``'model'`` or ``'frame_axis'``.
    """

    layout: TaskLayout
    pose: bool
    orientation: str

    @property
    def kind(self) -> str:
        return 'pose' if self.pose else 'position'


def check_model(model: Any, config: ReproducerConfig | None = None) -> ServedModel:
    """Whether the reproducer configured by ``config`` (default: the dough task) serves ``model``.

    Served: position-only models (D = 4, ``[t, x, y, z]``: TP-GMM and the baselines) and pose
    models (:class:`~tp_gmm_core.PoseTPGMM`, D = 8) whose frames (the header's
    ``training['task']``, else the dough task) match the configured frames in number, order,
    names and fixed base frame.

    Raises
    ------
    ValueError
        One line saying why not: not fitted, a D it cannot serve, other frames, or an
        orientation setting the model cannot give.
    """
    config = config if config is not None else ReproducerConfig()
    try:
        k, p, d = model.dims
        capabilities, retrievals = model.capabilities, model.retrievals
    except (AttributeError, ValueError) as exc:
        raise ValueError(f'not a fitted task-parameterized model ({exc})') from None
    pose = 'poses' in capabilities
    if config.retrieval not in retrievals:
        raise ValueError(f'retrieval is {config.retrieval!r} but a {model.model_type} serves '
                         f"{', '.join(retrievals)}: set retrieval to one of them")
    if d != (len(POSE_DIMS) if pose else len(POSITION_DIMS)):
        raise ValueError(f'the model has D = {d}; the reproducer needs D = 4 ([t, x, y, z]) '
                         'or, for a PoseTPGMM, D = 8 ([t, x, y, z, qx, qy, qz, qw])')
    layout = TaskLayout.from_header(getattr(model, 'training_metadata_', None), d)
    if layout.n_frames != p:
        raise ValueError(f'the model has P = {p} frames but its header lists '
                         f'{layout.n_frames} ({[f.name for f in layout.frames]})')
    mismatch = layout.mismatch(TaskLayout(config.frames, layout.dims))
    if mismatch:
        raise ValueError(mismatch)
    orientation = config.orientation
    if orientation == 'auto':
        orientation = 'model' if pose else 'frame_axis'
    if orientation == 'model' and not pose:
        raise ValueError("orientation is 'model' but the model does not learn the tool "
                         'orientation (D = 4); serve a PoseTPGMM or set orientation:=frame_axis')
    if orientation == 'frame_axis' and not config.orientation_frame:
        raise ValueError('the model does not learn the tool orientation and no '
                         'orientation_frame is configured to take it from')
    return ServedModel(layout, pose, orientation)


def model_duration(model: Any) -> float:
    """Movement duration (s) of a fitted model (:attr:`movement_duration` of the core: the
    longest demonstration's, else from the components); ValueError if it cannot tell."""
    return float(model.movement_duration)


def tool_orientation(dough_rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tool quaternion (x, y, z, w): z axis down, pin axis along the dough's major axis.

    The pin rolls along the dough's x axis (minor axis), so its axis (the tool's y axis)
    lies along the dough's y axis: tool = dough frame rotated by pi about x.
    """
    flip = np.diag([1.0, -1.0, -1.0])
    return rotation_to_quaternion(dough_rotation @ flip)


@dataclass(frozen=True)
class ToolOrientation:
    """The commanded tool orientation: the retrieved one, or from a task frame's axes.

    ``source`` is ``'model'`` (the retrieved quaternion) or ``'frame_axis'``
    (:func:`tool_orientation` of frame ``frame``'s rotation).
    """

    source: str = 'frame_axis'
    frame: int | None = 1

    @classmethod
    def of(cls, config: ReproducerConfig, served: ServedModel | None = None) -> ToolOrientation:
        """For ``config`` and an accepted model (None: a position-only model)."""
        source = served.orientation if served is not None else (
            'frame_axis' if config.orientation == 'auto' else config.orientation)
        return cls(source, config.frame_index(config.orientation_frame))

    def quaternion(self, frames: FrameSet,
                   retrieved: NDArray[np.float64] | None) -> NDArray[np.float64]:
        """The quaternion (4,) for ``frames`` and the retrieved one (None: position model)."""
        if self.source == 'model':
            if retrieved is None:
                raise ValueError("orientation 'model' needs a model that retrieves one")
            return retrieved
        if self.frame is None:
            raise ValueError('no orientation_frame to take the tool orientation from')
        return tool_orientation(frames.rotations[self.frame])


class FrameSet(NamedTuple):
    """One consistent set of task parameters (what a control tick or a product uses).

    ``A`` (P, 4, 4) and ``b`` (P, 4) are the frames in the configured order; ``positions``
    (P, 3) and ``rotations`` (P, 3, 3) their poses (a fixed frame: zero and identity);
    ``seq`` counts the frame updates (1 for the first set); ``names`` the frames' names and
    ``fixed`` which of them are the fixed base frame.
    """

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    positions: NDArray[np.float64]
    rotations: NDArray[np.float64]
    seq: int
    names: tuple[str, ...] = ()
    fixed: tuple[bool, ...] = ()
    products: dict[int, Any] | None = None
    """The Eq. 5 products computed for these frames, by model (see :func:`frame_products`);
    :class:`TaskFrames` gives every set a dict of its own, None: nothing is kept."""

    def describe(self) -> str:
        """The origins of the frames read from topics, for the start answer."""
        parts = [f'{n} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})'
                 for n, p, fixed in zip(self.names, self.positions, self.fixed) if not fixed]
        return ', '.join(parts) if parts else 'fixed frames only'


class TaskFrames:
    """The current task parameters: one frame per configured :class:`FrameSpec`, in order.

    A fixed frame (no topic) is the identity (``A = I``, ``b = 0``) wherever it stands; every
    other frame takes the poses of its topic through :meth:`update`. Written by one thread
    (the pose callbacks), read by others: :attr:`current` is replaced by one assignment, so a
    reader always gets a consistent :class:`FrameSet`.

    Parameters
    ----------
    position_threshold : float
        A frame moving less than this (m) keeps the current products.
    angle_threshold : float
        Same for rotation (rad).
    workspace_min, workspace_max : array_like, shape (3,)
        A frame pose outside this box is rejected.
    frames : sequence of FrameSpec
        The task frames (default: the dough task, robot then dough).

    Attributes
    ----------
    current : FrameSet or None
        The frames, once every frame read from a topic has given a valid pose.
    """

    def __init__(self, position_threshold: float = 0.001,
                 angle_threshold: float = math.radians(0.5), *,
                 workspace_min: ArrayLike = (-1.5, -1.5, -0.5),
                 workspace_max: ArrayLike = (1.5, 1.5, 1.5),
                 frames: Sequence[FrameSpec] = DOUGH_FRAMES) -> None:
        if not frames:
            raise ValueError('at least one task frame is needed')
        self.position_threshold = float(position_threshold)
        self.angle_threshold = float(angle_threshold)
        self.workspace_min = np.asarray(workspace_min, dtype=np.float64)
        self.workspace_max = np.asarray(workspace_max, dtype=np.float64)
        self.specs = tuple(frames)
        self.names = tuple(f.name for f in self.specs)
        n = len(self.specs)
        self._positions = np.zeros((n, 3))
        self._rotations = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        self._known = np.array([f.fixed for f in self.specs])
        self.current: FrameSet | None = None
        if self._known.all():                 # fixed frames only: ready from the start
            self._publish()

    @property
    def pose_frames(self) -> tuple[FrameSpec, ...]:
        """The frames read from topics, in order."""
        return tuple(f for f in self.specs if not f.fixed)

    def index(self, frame: int | str | None) -> int:
        """Index of a frame by name, by index, or None (the first frame read from a topic)."""
        if frame is None:
            moving = [i for i, f in enumerate(self.specs) if not f.fixed]
            if not moving:
                raise ValueError('every task frame is fixed: there is no pose to update')
            return moving[0]
        if isinstance(frame, str):
            if frame not in self.names:
                raise ValueError(f'no task frame {frame!r} (frames: {list(self.names)})')
            return self.names.index(frame)
        return int(frame)

    def validate_pose(self, position: ArrayLike, quaternion: ArrayLike, name: str = 'dough',
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position (3,) and rotation (3, 3) of a pose, or ValueError saying what is wrong."""
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f'{name} position {p.tolist()} is not 3 finite numbers')
        R = quaternion_to_rotation(quaternion)   # rejects NaN and non-unit quaternions
        lo, hi = self.workspace_min, self.workspace_max
        if np.any(p < lo) or np.any(p > hi):
            raise ValueError(f'{name} position {np.round(p, 3).tolist()} is outside the '
                             f'workspace {lo.tolist()} .. {hi.tolist()}')
        return p, R

    def update(self, position: ArrayLike, quaternion: ArrayLike,
               frame: int | str | None = None) -> bool:
        """Take a new pose of ``frame`` (name or index; default the first frame read from a
        topic); True when the frames moved beyond the thresholds.

        Raises
        ------
        ValueError
            On NaN, a non-unit quaternion, a pose outside the workspace, or a fixed frame
            (the frames keep their last valid value).
        """
        i = self.index(frame)
        spec = self.specs[i]
        if spec.fixed:
            raise ValueError(f'task frame {spec.name!r} is the fixed base frame; it takes no pose')
        p, R = self.validate_pose(position, quaternion, spec.name)
        if self._known[i]:
            old_R = self._rotations[i]
            cos_angle = np.clip((np.trace(old_R.T @ R) - 1.0) / 2.0, -1.0, 1.0)
            if (np.linalg.norm(p - self._positions[i]) < self.position_threshold
                    and math.acos(cos_angle) < self.angle_threshold):
                return False
        positions, rotations = self._positions.copy(), self._rotations.copy()
        positions[i], rotations[i] = p, R
        self._positions, self._rotations = positions, rotations
        self._known[i] = True
        if not self._known.all():
            return False
        self._publish()
        return True

    def _publish(self) -> None:
        A, b = task_frames_from_poses(self._positions, self._rotations, robot=False)
        self.current = FrameSet(A, b, self._positions, self._rotations, self.updates + 1,
                                self.names, tuple(f.fixed for f in self.specs), {})

    def missing(self) -> list[FrameSpec]:
        """Frames read from topics that have not given a valid pose yet."""
        return [f for f, known in zip(self.specs, self._known) if not known]

    @property
    def ready(self) -> bool:
        return self.current is not None

    @property
    def updates(self) -> int:
        """How many times the frames changed."""
        return 0 if self.current is None else self.current.seq

    @property
    def A(self) -> NDArray[np.float64] | None:
        return None if self.current is None else self.current.A

    @property
    def b(self) -> NDArray[np.float64] | None:
        return None if self.current is None else self.current.b

    @property
    def position(self) -> NDArray[np.float64] | None:
        """Origin of the first frame read from a topic (the dough)."""
        return None if self.current is None else self.current.positions[self.index(None)]

    @property
    def rotation(self) -> NDArray[np.float64] | None:
        """Rotation of the first frame read from a topic (the dough)."""
        return None if self.current is None else self.current.rotations[self.index(None)]


def frame_products(retriever: Retriever, frames: FrameSet) -> Any:
    """``retriever.products(frames.A, frames.b)`` (frames validated on arrival), once per set.

    The node publishes the products of every new frame set, and the control tick and the
    visualisation retrieve from the same products (so that what is commanded is computed
    from what is published): for a pose model each product is a Gauss-Newton solve, so the
    first caller computes it and keeps it in ``frames.products`` for the others (any thread:
    two callers racing both compute the same result). None for a model without products.
    """
    memo = frames.products
    model = retriever.model
    if memo is None:
        return retriever.products(frames.A, frames.b, validate=False)
    kept = memo.get(id(model))      # the model is kept with its products: its id stays its own
    if kept is not None:
        return kept[1]
    mix = retriever.products(frames.A, frames.b, validate=False)
    memo[id(model)] = (model, mix)
    return mix


def make_retriever(model: Any, config: ReproducerConfig, *,
                   duration: float | None = None) -> Retriever:
    """The configured retrieval of ``model`` (:meth:`~ReproducerConfig.retriever_options`;
    ``duration``: the movement's, in s); one per movement and thread (a plan keeps state).

    Raises
    ------
    ValueError
        If the model does not serve the configured retrieval.
    """
    return model.retriever(config.retrieval,
                           **config.retriever_options(config.retrieval, duration))


def retrieval_mismatch(model: Any, method: str) -> str | None:
    """Why serving ``model`` with retrieval ``method`` is not what its K was chosen for, or None.

    The trainer records the retrieval its cross-validation reproduced with
    (``training.retrieval``) next to the selection (``fit.selection``) in the header.
    """
    selection = getattr(model, 'selection_', None)
    criterion = (selection.get('criterion') if isinstance(selection, dict)
                 else getattr(selection, 'criterion', None))
    trained = (getattr(model, 'training_metadata_', {}) or {}).get('retrieval')
    if criterion != 'cv' or not isinstance(trained, str) or trained == method:
        return None
    return (f'its K was cross-validated for retrieval {trained}, it is served with {method}: '
            f'set retrieval:={trained}, or train again with retrieval:={method}')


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
