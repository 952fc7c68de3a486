"""The reproducer's parameters (:class:`ReproducerConfig`, declared once) and its choices."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from tp_gmm_core.retrieval import METHODS, SERVED_METHOD
from tp_gmm_core.retrieval.lqt import (
    DEFAULT_CONTROL_WEIGHT,
    DEFAULT_RATE,
    DEFAULT_ROTATION_CONTROL_WEIGHT,
)
from tp_gmm_core.start import DEFAULT_START_DURATION
from tp_gmm_runtime.config import parameter

from ..task_layout import (
    task_frame_config,
)

__all__ = ['ORIENTATIONS', 'PLAN_SPEED_FRACTION', 'ReproducerConfig']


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
