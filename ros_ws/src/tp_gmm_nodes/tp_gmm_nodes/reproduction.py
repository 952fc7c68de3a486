"""Real-time reproduction logic of the ``reproducer`` node, without ROS.

* :class:`ReproducerConfig`: the node's parameters (declared once, see :mod:`tp_gmm_nodes.config`).
* :func:`check_model` says whether a model can be served with the configured task frames
  (:class:`~tp_gmm_nodes.task_layout.TaskLayout` of its header) and how
  (:class:`ServedModel`: position-only or pose model, where the orientation comes from).
* :class:`TaskFrames` turns validated poses of the configured frames (any P >= 1, the fixed
  base frame anywhere) into the paper's task parameters and tells when they moved enough
  to recompute products.
* :class:`Retrieval` is GMR for the current frames in the configured retrieval order, with
  the control loop's fast path (the TP-GMM stepper for product-then-GMR; cached products on
  R^4 x S^3 for a :class:`~tp_gmm_core.PoseTPGMM`).
* :class:`ToolOrientation`: the commanded orientation, retrieved (pose models) or from a
  frame's axes (the dough's).
* :class:`~tp_gmm_nodes.impedance.ImpedancePolicy` (re-exported here) turns a GMR output
  into the translational and rotational stiffness of the 6-D command (``impedance_v2``).
* :class:`Movement` advances the movement's time and pauses it while the driver is silent.
* :class:`MovementController` is one movement: it starts where the robot is (the offset to
  the retrieved start blended out, :class:`~tp_gmm_core.start.StartBlend`), and each
  control tick gives movement time, GMR, the impedance command with its safety bounds
  (speed, z floor), driver silence and stale frames, all returned as a :class:`Tick` (the
  command to send and the events to log); the node only publishes and logs.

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

from tp_gmm_core import TPGMM, PoseTPGMM
from tp_gmm_core import quaternion as quat
from tp_gmm_core.frames import (
    quaternion_to_rotation,
    rotation_to_quaternion,
    task_frames_from_poses,
)
from tp_gmm_core.retrieval import RECOMMENDED_ORDER, RETRIEVAL_ORDERS
from tp_gmm_core.start import DEFAULT_START_DURATION, StartBlend, blend_weight

from .config import parameter
from .impedance import ImpedancePolicy, angular_velocity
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
    'ReproducerConfig',
    'Retrieval',
    'ServedModel',
    'StartPlan',
    'Step',
    'TaskFrames',
    'Tick',
    'ToolOrientation',
    'check_model',
    'frame_products',
    'model_duration',
    'order_mismatch',
    'plan_start',
    'safe_attractor',
    'tool_orientation',
]


ORIENTATIONS = ('auto', 'model', 'frame_axis')
"""Where the commanded tool orientation comes from (the ``orientation`` parameter)."""


@dataclass(frozen=True)
class ReproducerConfig(task_frame_config(runtime=False)):          # type: ignore[misc]
    """The ``reproducer`` node's parameters (all read at start-up)."""

    # Parameters of the dough-only reproducer -> what replaced them (refused with that hint).
    renamed: ClassVar[Mapping[str, str]] = {'dough_pose_topic': 'frame_topics',
                                            'dough_status_topic': 'frame_status_topic',
                                            'dough_timeout': 'frame_timeout'}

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
        200.0, 'rate of GMR steps and impedance commands while moving (Hz)', gt=0)
    duration: float = parameter(
        0.0, 'movement duration (s); 0 = from the model (longest demonstration)', ge=0)
    retrieval_order: str = parameter(
        RECOMMENDED_ORDER, "how TP-GMM models retrieve the movement: 'gmr-product' (GMR in "
        "each frame, then the product) or 'product-gmr' (the paper's Eq. 5 products, then "
        'GMR); the baselines and pose models have one way', choices=RETRIEVAL_ORDERS)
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
        DEFAULT_START_DURATION, 'a movement starts at the measured tool pose; the offset '
        'to the retrieved start is blended out over this many seconds (lengthened so that '
        'the blend adds at most half of max_attractor_speed); 0 = no blend, start at the '
        'retrieved start', ge=0)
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
    max_angular_speed: float = parameter(
        2.0, 'the feed-forward angular velocity of the commanded orientation is at most this '
        '(rad/s)', gt=0)
    max_attractor_speed: float = parameter(
        0.5, 'the commanded attractor moves at most this fast (m/s)', gt=0)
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
    except (AttributeError, ValueError) as exc:
        raise ValueError(f'not a fitted task-parameterized model ({exc})') from None
    pose = isinstance(model, PoseTPGMM)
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
    """Movement duration (s): the longest demonstration's, else from the components.

    The trainer stores the longest demonstration's duration as
    ``training_metadata_['t_max']``. Without it the end of the time span the components
    cover is used (centre + 1.5 sd), which falls short of the demonstrations by a few
    percent.
    """
    meta = getattr(model, 'training_metadata_', {}) or {}
    t_max = meta.get('t_max')
    if (isinstance(t_max, (int, float)) and not isinstance(t_max, bool)
            and math.isfinite(t_max) and t_max > 0):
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


def frame_products(model: Any, frames: FrameSet) -> Any:
    """``model.product(frames.A, frames.b)`` (frames validated on arrival), once per frame set.

    The node publishes the products of every new frame set, and the control tick and the
    visualisation retrieve from the same frames: for a pose model each product is a
    Gauss-Newton solve (~0.3 ms at K = 12, P = 3), so the first caller computes it and keeps
    it in ``frames.products`` for the others (any thread: two callers racing both compute
    the same result). The products are exactly those of ``model.product``.
    """
    memo = frames.products
    if memo is None:
        return model.product(frames.A, frames.b, validate=False)
    kept = memo.get(id(model))      # the model is kept with its products: its id stays its own
    if kept is not None:
        return kept[1]
    mix = model.product(frames.A, frames.b, validate=False)
    memo[id(model)] = (model, mix)
    return mix


class Step(NamedTuple):
    """One control tick's retrieval: mean at ``t`` (3,), mean at ``t + h`` (3,), position
    covariance at ``t`` (3, 3); for pose models also the retrieved quaternion (4,) and the
    rotation covariance (3, 3, body-frame rotation vectors, rad^2), else None."""

    mean: NDArray[np.float64]
    ahead: NDArray[np.float64]
    covariance: NDArray[np.float64]
    quaternion: NDArray[np.float64] | None = None
    rotation_covariance: NDArray[np.float64] | None = None


class Retrieval:
    """GMR of a model for given frames, in the configured retrieval order.

    Parameters
    ----------
    model : fitted task-parameterized model
        TP-GMM, a baseline or a :class:`~tp_gmm_core.PoseTPGMM` (see :func:`check_model`).
    order : {'gmr-product', 'product-gmr'}
        The retrieval order of a TP-GMM; the baselines and pose models retrieve their own
        way (``order`` is then None; a pose model: the products on R^4 x S^3, then GMR).

    :meth:`path` retrieves any times (the planned path, the start offset), :meth:`poses`
    the orientations too; :meth:`step` is the control loop's fast path, one tick: for
    product-then-GMR the TP-GMM stepper (products only when the frames changed, then GMR at
    ``t`` and ``t + h``), for GMR-then-product ``reproduce`` at those two times (the
    per-frame mixtures are cached by the model), for a pose model GMR on the products of
    the frame set (:func:`frame_products`: computed once per frame set, whoever asks first).
    Use one instance per thread (the stepper's buffers are its own).
    """

    def __init__(self, model: Any, order: str = RECOMMENDED_ORDER) -> None:
        if order not in RETRIEVAL_ORDERS:
            raise ValueError(f'retrieval order must be one of {RETRIEVAL_ORDERS}, got {order!r}')
        self.model = model
        self.pose = isinstance(model, PoseTPGMM)
        self.order: str | None = order if isinstance(model, TPGMM) else None
        self._stepper: Any = None                  # made at the first step (product-gmr)
        self._stepper_seq: int | None = None

    @property
    def description(self) -> str:
        """How the movement is retrieved, for the log and the start answer."""
        if self.pose:
            return 'retrieval product-gmr on R^3 x S^3 (orientation learned)'
        return f'retrieval {self.order}' if self.order else 'the model\'s own retrieval'

    def poses(self, t: ArrayLike, frames: FrameSet) -> tuple[NDArray[np.float64],
                                                             NDArray[np.float64] | None,
                                                             NDArray[np.float64]]:
        """Positions (T, 3), quaternions (T, 4) (None: a position model) and position
        covariances (T, 3, 3) at times ``t`` (T,) for ``frames``."""
        t_arr = np.atleast_1d(np.asarray(t, dtype=np.float64))
        if self.pose:
            means, covs = frame_products(self.model, frames).condition([0], t_arr)
            return means[:, :3], means[:, 3:], covs[:, :3, :3]
        if self.order is None:
            means, covs = self.model.reproduce(t_arr, frames.A, frames.b)
        else:
            means, covs = self.model.reproduce(t_arr, frames.A, frames.b, order=self.order)
        return means, None, covs

    def path(self, t: ArrayLike, frames: FrameSet) -> tuple[NDArray[np.float64],
                                                            NDArray[np.float64]]:
        """Means (T, 3) and covariances (T, 3, 3) at times ``t`` (T,) for ``frames``."""
        positions, _, covs = self.poses(t, frames)
        return positions, covs

    def step(self, t: float, h: float, frames: FrameSet) -> Step:
        """One tick at movement time ``t`` with control period ``h`` (see :class:`Step`)."""
        if self.pose:
            return self._pose_step(t, h, frames)
        if self.order != 'product-gmr':
            means, covs = self.path(np.array([t, t + h]), frames)
            return Step(means[0], means[1], covs[0])
        if self._stepper is None:
            self._stepper = self.model.stepper(validate=False)   # frames validated on arrival
        st = self._stepper
        if frames.seq != self._stepper_seq:
            mean, cov = st(t, frames.A, frames.b)
            self._stepper_seq = frames.seq
        else:
            mean, cov = st(t)
        mean, cov = mean.copy(), cov.copy()        # the stepper's buffers: the next call reuses
        ahead, _ = st(t + h)
        return Step(mean, ahead.copy(), cov)

    def _pose_step(self, t: float, h: float, frames: FrameSet) -> Step:
        means, covs = frame_products(self.model, frames).condition([0], np.array([t, t + h]))
        return Step(means[0, :3], means[1, :3], covs[0, :3, :3], means[0, 3:], covs[0, 3:, 3:])


def order_mismatch(model: Any, order: str) -> str | None:
    """Why serving ``model`` with ``order`` is not what its K was chosen for, or None.

    The trainer records the order its cross-validation reproduced with
    (``training.retrieval_order``) next to the selection (``fit.selection``) in the header.
    """
    if not isinstance(model, TPGMM):
        return None
    selection = getattr(model, 'selection_', None)
    criterion = (selection.get('criterion') if isinstance(selection, dict)
                 else getattr(selection, 'criterion', None))
    trained = (getattr(model, 'training_metadata_', {}) or {}).get('retrieval_order')
    if criterion != 'cv' or not isinstance(trained, str) or trained == order:
        return None
    return (f'its K was cross-validated for retrieval {trained}, it is served with {order}: '
            f'set retrieval_order:={trained}, or train again with retrieval_order:={order}')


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
    velocity (3,, rad/s), all in ``wam_base``, and the damping ratio."""

    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    velocity: NDArray[np.float64]
    rotational_stiffness: NDArray[np.float64] = field(default_factory=lambda: 40.0 * np.eye(3))
    angular_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    damping_ratio: float = 1.0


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
    """

    position: NDArray[np.float64] | None
    retrieved: NDArray[np.float64]
    blend: StartBlend | None = None
    rotation_offset: NDArray[np.float64] | None = None
    events: tuple[Event, ...] = ()

    @property
    def distance(self) -> float | None:
        """How far (m) the robot was from the retrieved start."""
        if self.position is None:
            return None
        return float(np.linalg.norm(self.position - self.retrieved))

    @property
    def angle(self) -> float | None:
        """How far (rad) the tool orientation was from the commanded one at the start."""
        if self.rotation_offset is None:
            return None
        return float(np.linalg.norm(self.rotation_offset))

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
        if self.blend is None:
            return text + ', no start blend'
        return text + f', blended out over {self.blend.duration:.2f} s'


def plan_start(retrieval: Retrieval, frames: FrameSet, position: ArrayLike | None,
               config: ReproducerConfig, duration: float, *,
               orientation: ArrayLike | None = None,
               tool: ToolOrientation | None = None) -> StartPlan:
    """The start of a movement from the measured tool pose for ``frames``.

    The offset from the retrieved first point to ``position`` (3,) is blended out over
    ``start_blend_duration`` seconds, lengthened when needed so that the blend alone adds at
    most half of ``max_attractor_speed`` (the other half is left to the learned motion).
    The offset from the commanded tool orientation to the measured ``orientation``
    (quaternion x, y, z, w), when given, is blended out with the same weight: a dough turned
    far from the demonstrated ones would otherwise make the wrist turn at once and swing
    the tool point. The commanded orientation is ``tool``'s (default from ``config``: the
    ``orientation_frame``'s axes): for a pose model the retrieved one at ``t = 0``.

    Raises
    ------
    ValueError
        If ``position`` is not 3 finite numbers or ``orientation`` not a unit quaternion.
    """
    positions, quaternions, _ = retrieval.poses([0.0], frames)
    retrieved = np.array(positions[0], dtype=np.float64)
    if position is None:
        return StartPlan(None, retrieved)
    p = np.asarray(position, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f'the measured tool position {p.tolist()} is not 3 finite numbers')
    rotation = None
    if orientation is not None:
        q = quat.check_quaternions(orientation, 'the measured tool orientation')
        tool = tool if tool is not None else ToolOrientation.of(config)
        commanded = tool.quaternion(frames, None if quaternions is None else quaternions[0])
        rotation = quat.log_map(commanded, q)
    offset = p - retrieved
    seconds = config.start_blend_duration
    if seconds == 0 or not (np.any(offset) or (rotation is not None and np.any(rotation))):
        return StartPlan(p, retrieved, rotation_offset=rotation)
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
    return StartPlan(p, retrieved, StartBlend(offset, 0.0, seconds), rotation, tuple(events))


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
    retrieval : Retrieval
        GMR for the current frames (the controller's own: its fast path keeps state).
    plan : StartPlan, optional
        Where the robot is and the start blend (:func:`plan_start`); without it the
        movement starts at the retrieved start, as the paper's reproduction does.
    tool : ToolOrientation, optional
        Where the commanded orientation comes from (default: from ``config`` for a
        position-only model, the ``orientation_frame``'s axes).

    Each :meth:`tick` gets the clock time, the frames and when the driver and each frame
    were last heard of, and returns a :class:`Tick`. The command is the retrieved mean plus
    the start blend's correction, ``mu(t) + w(t) (start - mu_0(0))``, with feed-forward
    velocity ``mu'(t)`` plus the blend's: frames that move during the movement change
    ``mu`` but not the offset. The tool orientation starts at the measured one the same way
    (:meth:`StartPlan.orientation`). The driver silent for ``driver_timeout`` pauses the movement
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
    retrieval: Retrieval
    plan: StartPlan | None = None
    tool: ToolOrientation | None = None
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

    def planned_path(self, t: NDArray[np.float64], frames: FrameSet, *,
                     retrieved: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The attractor path (T, 3) at movement times ``t`` for ``frames``, blend included.

        ``retrieved`` (T, 3): this movement's model's positions at ``t`` for ``frames``
        when the caller has them already (the visualisation also shows the orientations),
        so that GMR over the path runs once.
        """
        means = self.retrieval.path(t, frames)[0] if retrieved is None else retrieved
        if self.blend is None:
            return means
        return self.blend.apply(t, means)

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
        events = self._liveness_events(now, frames, last_frame_poses)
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
        return text + f'; fastest attractor step {self.peak_speed:.3f} m/s)'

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
        step = self.retrieval.step(t, h, frames)
        mean, ahead, cov = step[0], step[1], step[2]
        velocity = (ahead - mean) / h
        if self.blend is not None:
            correction, correction_velocity = self.blend.at(t)
            mean, velocity = mean + correction[0], velocity + correction_velocity[0]
        stiffness = self.policy.stiffness(cov)
        # The speed bound uses the clock time since the last command (a late tick may move
        # further, up to 10 periods; an early one less): no step is faster than the bound.
        dt = min(max(now - self.last_command_time, 0.0), 10 * h)
        target, velocity, clamped = safe_attractor(mean, velocity, self.last_attractor, dt=dt,
                                                   max_speed=c.max_attractor_speed,
                                                   z_floor=self._z_floor(frames))
        assert self.tool is not None
        retrieved = getattr(step, 'quaternion', None)
        quaternion = self.tool.quaternion(frames, retrieved)
        if self.plan is not None:
            quaternion = self.plan.orientation(t, quaternion)
        # The rotation covariance is tangent at the retrieved mean: it says nothing about an
        # orientation taken from a frame's axes (then the constant rotational stiffness).
        rotation_cov = getattr(step, 'rotation_covariance', None)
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
        return Command(target, quaternion, stiffness, velocity, rotational, omega,
                       c.damping_ratio), clamped
