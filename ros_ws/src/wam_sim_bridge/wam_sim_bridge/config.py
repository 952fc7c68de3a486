"""The ``wam_sim`` node's parameters, declared once, and what they make (no ROS import).

:class:`WamSimConfig` declares every parameter (type, default, description, constraints,
whether it can be set at run time, see :mod:`tp_gmm_runtime.config`) and builds the plain
objects of the simulator from them: :meth:`~WamSimConfig.sim_config` (the driver core's
:class:`~wam_sim_bridge.sim.SimConfig`), :meth:`~WamSimConfig.limits`,
:meth:`~WamSimConfig.camera`, :meth:`~WamSimConfig.dough`, :meth:`~WamSimConfig.place_config`.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from tp_gmm_core.tasks import Dough
from tp_gmm_runtime.config import NodeConfig, parameter

from .command import CommandLimits
from .controller import ControllerGains
from .place_scene import PLACE_HOME, PlaceConfig, PlaceGeometry
from .scene import CameraModel
from .sim import Mode, SimConfig
from .teacher import TeacherGains
from .wam_model import JOINT_FRICTION, ToolGeometry

__all__ = ['SCENES', 'WamSimConfig']


def _frame_id(value: str) -> str | None:
    return None if value else 'be a non-empty frame id'


_MODES = tuple(m.value for m in Mode)
_DEFAULT = SimConfig()
_PLACE = PlaceConfig()
SCENES = ('dough', 'place')
"""The worlds of the simulator: the dough-rolling worktop, the place task's fixture, object and
target (:mod:`.place_scene`)."""
"""The simulator's own defaults, which are the parameters' defaults (one definition)."""


@dataclass(frozen=True)
class WamSimConfig(NodeConfig):
    """Every parameter of the ``wam_sim`` node (the dough and two switches can change at run
    time)."""

    control_rate: float = parameter(_DEFAULT.control_rate,
                                    'Torque control and joint-state publishing rate (Hz); also '
                                    'the physics step.', ge=10, le=5000)
    real_time: bool = parameter(True,
                                'Pace the simulation to the wall clock; false runs as fast as '
                                'possible (use /clock).')
    scene: str = parameter('dough',
                           "The world: 'dough' (the dough-rolling worktop) or 'place' (the place "
                           'task: fixture, object and target, no dough).', choices=SCENES)
    gui: bool = parameter(_DEFAULT.gui,
                          'Open the PyBullet GUI (needs a display) instead of headless DIRECT.')
    publish_clock: bool = parameter(True,
                                    'Publish /clock (simulated time) every control step, for '
                                    'use_sim_time.', runtime=True)
    frame_id: str = parameter('wam_base',
                              'Frame of the robot base: tool, camera and dough poses are '
                              'expressed in it.', check=_frame_id)
    camera_frame_id: str = parameter('camera_optical',
                                     'Frame id of the image and camera info (z forward, x right, '
                                     'y down).', check=_frame_id)
    camera_enabled: bool = parameter(True,
                                     'Render and publish /camera/image_raw and '
                                     '/camera/camera_info (false: the camera stops, as when its '
                                     'cable drops).', runtime=True)
    camera_rate: float = parameter(_DEFAULT.camera_rate,
                                   'Camera (and /dough/ground_truth) rate, in simulated time '
                                   '(Hz).', ge=0.1, le=120)
    camera_width: int = parameter(_DEFAULT.camera.width, 'Image width (pixels).', ge=8, le=4096)
    camera_height: int = parameter(_DEFAULT.camera.height, 'Image height (pixels).', ge=8, le=4096)
    camera_fov_y: float = parameter(_DEFAULT.camera.fov_y,
                                    'Vertical field of view (degrees), square pixels.',
                                    ge=1, le=170)
    camera_eye: list[float] = parameter(list(_DEFAULT.camera.eye),
                                        'Camera optical centre in wam_base (m).', length=3)
    camera_target: list[float] = parameter(list(_DEFAULT.camera.target),
                                           'A point on the optical axis in wam_base (m).',
                                           length=3)
    camera_up: list[float] = parameter(list(_DEFAULT.camera.up),
                                       'Direction in wam_base that appears at the top of the '
                                       'image.', length=3)
    dough_x: float = parameter(_DEFAULT.dough.x, 'Dough centre x in wam_base (m).', runtime=True)
    dough_y: float = parameter(_DEFAULT.dough.y, 'Dough centre y in wam_base (m).', runtime=True)
    dough_yaw: float = parameter(_DEFAULT.dough.yaw,
                                 'Yaw of the dough minor axis (rolling direction) (rad), folded '
                                 'into (-pi/2, pi/2].', runtime=True)
    dough_minor: float = parameter(_DEFAULT.dough.minor,
                                   'Full length of the dough minor axis (m).', gt=0, runtime=True)
    dough_major: float = parameter(_DEFAULT.dough.major,
                                   'Full length of the dough major axis (m), >= dough_minor.',
                                   gt=0, runtime=True)
    dough_thickness: float = parameter(_DEFAULT.dough.thickness,
                                       'Dough thickness: height of its top surface above the '
                                       'worktop (m).', ge=0, runtime=True)
    dough_color: list[int] = parameter(list(_DEFAULT.dough_color),
                                       'Dough colour, RGB 0-255.', ge=0, le=255, length=3)
    pin_radius: float = parameter(_DEFAULT.tool.pin_radius,
                                  'Rolling pin radius (m); the tool point rolls this high above '
                                  'the dough.', gt=0)
    pin_length: float = parameter(_DEFAULT.tool.pin_length, 'Rolling pin body length (m).', gt=0)
    home_joints: list[float] = parameter(list(_DEFAULT.home),
                                         'Home configuration wam_j1..wam_j7 (rad), used at start '
                                         'and by /wam_sim/reset; also the null-space rest '
                                         'posture (dough scene).', length=7)
    place_home_joints: list[float] = parameter(list(PLACE_HOME),
                                               'Home configuration of the place scene (rad): '
                                               "the task's start pose, tool point (0.35, 0, "
                                               '0.45) m tilted 20 deg; also its null-space rest '
                                               'posture.', length=7)
    fixture_pose: list[float] = parameter(list(_PLACE.fixture),
                                          'Place scene: the fixture holding the object, x, y '
                                          '(m) and yaw (rad) in frame_id at start-up.', length=3)
    target_pose: list[float] = parameter(list(_PLACE.target),
                                         'Place scene: the target to place the object on, x, y '
                                         '(m) and yaw (rad) in frame_id at start-up.', length=3)
    object_mass: float = parameter(_PLACE.geometry.object_mass,
                                   'Place scene: mass of the object (kg).', gt=0)
    initial_mode: str = parameter('hold', 'Mode at start-up.', choices=_MODES)
    command_timeout: float = parameter(_DEFAULT.command_timeout,
                                       'In impedance mode, hold the current position when no '
                                       'valid command arrived for this long (s, simulated time).',
                                       gt=0)
    hold_stiffness: float = parameter(_DEFAULT.hold_stiffness,
                                      'Isotropic stiffness of hold mode and of holding after a '
                                      'timeout or a rejected command (N/m).', gt=0)
    orientation_stiffness: float = parameter(_DEFAULT.gains.orientation_stiffness,
                                             'Isotropic rotational stiffness of hold mode and of '
                                             'impedance_v1 commands, which carry none (N m/rad).',
                                             ge=0)
    damping_ratio: float = parameter(_DEFAULT.gains.damping_ratio,
                                     'Damping ratio of hold mode and of impedance_v1 commands '
                                     '(impedance_v2 commands their own; 1 = critical on every '
                                     'mode of the 6-D apparent inertia).', ge=0)
    null_stiffness: float = parameter(_DEFAULT.gains.null_stiffness,
                                      'Null-space pull towards home_joints, an acceleration gain '
                                      'scaled by the mass matrix (1/s^2).', ge=0)
    null_damping: float = parameter(_DEFAULT.gains.null_damping,
                                    'Null-space joint damping for the redundancy, scaled by the '
                                    'mass matrix (1/s).', ge=0)
    max_force: float = parameter(_DEFAULT.gains.max_force,
                                 'Saturation of the spring force K (x* - x) of a far attractor '
                                 '(N); the damping is added unsaturated.', ge=0)
    max_moment: float = parameter(_DEFAULT.gains.max_moment,
                                  'Saturation of the spring moment K_r e of a far attractor '
                                  'orientation (N m); the damping is added unsaturated.', ge=0)
    friction_compensation: float = parameter(1.0,
                                             "Fraction of the plant's viscous joint friction the "
                                             'controller cancels in hold and impedance modes (not '
                                             'in teach mode).', ge=0, le=1)
    stiffness_min: float = parameter(_DEFAULT.limits.stiffness_min,
                                     'A command with an eigenvalue of K below this is refused '
                                     '(N/m).', gt=0)
    stiffness_max: float = parameter(_DEFAULT.limits.stiffness_max,
                                     'A command with an eigenvalue of K above this is refused, '
                                     'never clipped (N/m).', gt=0)
    rotational_stiffness_min: float = parameter(_DEFAULT.limits.rotational_stiffness_min,
                                                'An impedance_v2 command with an eigenvalue of '
                                                'K_r below this is refused (N m/rad).', gt=0)
    rotational_stiffness_max: float = parameter(_DEFAULT.limits.rotational_stiffness_max,
                                                'An impedance_v2 command with an eigenvalue of '
                                                'K_r above this is refused (N m/rad).', gt=0)
    damping_ratio_min: float = parameter(_DEFAULT.limits.damping_ratio_min,
                                         'Smallest accepted commanded damping ratio.', gt=0)
    damping_ratio_max: float = parameter(_DEFAULT.limits.damping_ratio_max,
                                         'Largest accepted commanded damping ratio.', gt=0)
    max_stiffness_rate: float = parameter(_DEFAULT.max_stiffness_rate,
                                          'The applied K follows the commanded one at most this '
                                          'fast (largest eigenvalue of the change, N/m per s).',
                                          gt=0)
    max_rotational_stiffness_rate: float = parameter(_DEFAULT.max_rotational_stiffness_rate,
                                                     'The applied K_r follows the commanded one '
                                                     'at most this fast (N m/rad per s).', gt=0)
    max_command_speed: float = parameter(_DEFAULT.limits.max_speed,
                                         'Largest accepted feed-forward speed |v*| (m/s).', gt=0)
    max_command_angular_speed: float = parameter(_DEFAULT.limits.max_angular_speed,
                                                 'Largest accepted feed-forward angular speed '
                                                 '|w*| (rad/s).', gt=0)
    workspace_min: list[float] = parameter(list(_DEFAULT.limits.workspace_min),
                                           'Lower corner of the accepted attractor box in '
                                           'wam_base (m).', length=3)
    workspace_max: list[float] = parameter(list(_DEFAULT.limits.workspace_max),
                                           'Upper corner of the accepted attractor box in '
                                           'wam_base (m).', length=3)
    workspace_max_reach: float = parameter(_DEFAULT.limits.max_reach,
                                           'Largest shoulder-to-wrist-centre distance of an '
                                           'accepted attractor (m).', gt=0)
    teach_duration: float = parameter(_DEFAULT.teach_duration,
                                      'Length of a simulated teacher demonstration (s, simulated '
                                      'time).', gt=0)
    teach_seed: int = parameter(_DEFAULT.teach_seed,
                                'Seed of the teacher demonstrations (each demonstration draws '
                                'from one generator); -1: random.', ge=-1)
    teach_variability: float = parameter(_DEFAULT.teach_variability,
                                         "Scale of the demonstrations' random variations (0: "
                                         'nominal motion).', ge=0)
    teacher_stiffness: float = parameter(_DEFAULT.teacher.stiffness,
                                         "Stiffness of the simulated teacher's hands (N/m).", ge=0)
    teacher_damping: float = parameter(_DEFAULT.teacher.damping,
                                       "Damping of the simulated teacher's hands (N s/m).", ge=0)
    teacher_press_force: float = parameter(_DEFAULT.teacher.press_force,
                                           'Downward force of the teacher while rolling over the '
                                           'dough (N).', ge=0)

    def _check(self) -> None:
        """Rules between parameters: those of the objects they make (e.g. dough_minor <=
        dough_major)."""
        super()._check()
        builders: tuple[tuple[tuple[str, ...], Callable[[], Any]], ...] = (
            (('dough_minor', 'dough_major'), self.dough),
            (('camera_eye', 'camera_target', 'camera_up'), self.camera),
            (('pin_radius', 'pin_length'), self.tool),
            (('workspace_min', 'workspace_max', 'stiffness_min', 'stiffness_max',
              'rotational_stiffness_min', 'rotational_stiffness_max', 'damping_ratio_min',
              'damping_ratio_max'),
             self.limits),
        )
        for names, build in builders:
            try:
                build()
            except ValueError as exc:
                raise self.error_type(', '.join(names), f'do not fit together: {exc}') from None

    # ------------------------------------------------------- what they make
    def dough(self) -> Dough:
        return Dough(self.dough_x, self.dough_y, self.dough_yaw, minor=self.dough_minor,
                     major=self.dough_major,
                     thickness=self.dough_thickness)

    def camera(self) -> CameraModel:
        return CameraModel(width=self.camera_width, height=self.camera_height,
                           fov_y=self.camera_fov_y,
                           eye=tuple(self.camera_eye), target=tuple(self.camera_target),
                           up=tuple(self.camera_up))

    def tool(self) -> ToolGeometry:
        return ToolGeometry(pin_radius=self.pin_radius, pin_length=self.pin_length)

    def limits(self) -> CommandLimits:
        return CommandLimits(workspace_min=tuple(self.workspace_min),
                             workspace_max=tuple(self.workspace_max),
                             max_reach=self.workspace_max_reach,
                             wrist_height=self.tool().wrist_height,
                             stiffness_min=self.stiffness_min, stiffness_max=self.stiffness_max,
                             rotational_stiffness_min=self.rotational_stiffness_min,
                             rotational_stiffness_max=self.rotational_stiffness_max,
                             damping_ratio_min=self.damping_ratio_min,
                             damping_ratio_max=self.damping_ratio_max,
                             max_speed=self.max_command_speed,
                             max_angular_speed=self.max_command_angular_speed)

    def place_config(self) -> PlaceConfig:
        """The place scene's configuration (used with ``scene: place``)."""
        return PlaceConfig(PlaceGeometry(object_mass=self.object_mass),
                           tuple(self.fixture_pose), tuple(self.target_pose))

    def sim_config(self) -> SimConfig:
        """The driver core's configuration (everything fixed at start-up)."""
        home = tuple(self.place_home_joints if self.scene == 'place' else self.home_joints)
        return SimConfig(
            control_rate=self.control_rate, gui=self.gui, tool=self.tool(), dough=self.dough(),
            dough_color=tuple(self.dough_color), camera=self.camera(),
            camera_rate=self.camera_rate, home=home,
            gains=ControllerGains(orientation_stiffness=self.orientation_stiffness,
                                  damping_ratio=self.damping_ratio,
                                  null_stiffness=self.null_stiffness,
                                  null_damping=self.null_damping,
                                  rest_posture=home, max_force=self.max_force,
                                  max_moment=self.max_moment,
                                  friction=tuple(self.friction_compensation * JOINT_FRICTION)),
            hold_stiffness=self.hold_stiffness, command_timeout=self.command_timeout,
            max_stiffness_rate=self.max_stiffness_rate,
            max_rotational_stiffness_rate=self.max_rotational_stiffness_rate,
            limits=self.limits(),
            teacher=TeacherGains(stiffness=self.teacher_stiffness, damping=self.teacher_damping,
                                 press_force=self.teacher_press_force),
            teach_duration=self.teach_duration, teach_seed=self.teach_seed,
            teach_variability=self.teach_variability)
