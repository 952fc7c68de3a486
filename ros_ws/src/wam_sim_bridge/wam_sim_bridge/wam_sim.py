"""ROS 2 node ``wam_sim``: the PyBullet WAM behind the interface of a real WAM driver.

Run: ``python -m wam_sim_bridge.wam_sim --ros-args -p real_time:=true -p camera_rate:=15.0``.

The node only wires ROS to :class:`~wam_sim_bridge.sim.WamSimulation`: a simulation thread
steps it at ``control_rate`` (paced to the wall clock when ``real_time``, as fast as possible
otherwise) and publishes the driver's topics; callbacks of an executor feed it commands,
modes, dough poses and service requests. Topics, QoS and layouts follow
``docs/interfaces.md``; the package README documents the whole interface.
"""
from __future__ import annotations

import os
import sys
import threading
import time
import traceback
from collections.abc import Mapping, MutableMapping
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from tp_gmm_core.frames import normalize_quaternion, quaternion_to_rotation
from tp_gmm_core.tasks import Dough
from tp_gmm_runtime.dds_profile import use_node_profile
from tp_gmm_runtime.node_runtime import ConfiguredNode, run_node

from .command import CommandError, parse_impedance_command
from .config import WamSimConfig
from .kinematics import tool_yaw
from .place_node import PlaceTopics
from .place_sim import PlaceSimulation
from .pybullet_support import log_numpy_support
from .sim import Mode, StepResult, WamSimulation
from .wam_model import JOINT_NAMES, package_file

__all__ = ['WamSimNode', 'main', 'use_large_data_profile']

# The driver side's QoS (a real driver chooses its own; tests/integration/test_interfaces.py
# checks that these match what the suite's nodes use).
# State: 10 s at 500 Hz, a whole demonstration. A reliable writer keeps only this many samples
# for a reader that has not acknowledged them: with 100 (0.2 s) a recorder briefly starved of
# CPU lost up to 18 of 5000 joint states, with 1000 (2 s) a recorder beside two busy processes
# lost 93 of 5189 tool poses (tests/faults/test_recorder_starved.py stops it for 4 s).
RELIABLE, BEST_EFFORT = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
VOLATILE, LATCHED = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL


def _qos(depth: int, reliability: ReliabilityPolicy,
         durability: DurabilityPolicy = VOLATILE) -> QoSProfile:
    return QoSProfile(depth=depth, reliability=reliability, durability=durability,
                      history=HistoryPolicy.KEEP_LAST)


QOS_STATE = _qos(5000, RELIABLE)
QOS_COMMAND = _qos(10, RELIABLE)
QOS_LATCHED = _qos(1, RELIABLE, LATCHED)
QOS_SENSOR = _qos(5, BEST_EFFORT)
QOS_CLOCK = _qos(10, BEST_EFFORT)


MAX_CATCH_UP_S = 1.0
"""Real-time mode: a backlog up to this long (s) is caught up, the steps running back to back
(5-6x real time, 1.5x for the place scene on a loaded host); a longer one is dropped and counted
as an overrun. With 0.25 s every stall of a busy host cost the movement that time for good (the
worked example's real-time factor 0.979); a longer backlog would replay seconds on commands
that are as old (the command timeout then holds the arm)."""


_DOUGH_PARAMETERS = frozenset({'dough_x', 'dough_y', 'dough_yaw', 'dough_minor', 'dough_major',
                               'dough_thickness'})


def _stamp(t: float) -> Time:
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


class WamSimNode(ConfiguredNode, name='wam_sim', config=WamSimConfig):
    """Node ``wam_sim`` (see the module doc and the package README)."""

    def wire(self, c: WamSimConfig) -> None:
        self.frame_id = c.frame_id
        self.camera_frame_id = c.camera_frame_id
        self.real_time = c.real_time
        self.publish_clock = c.publish_clock
        self.camera_enabled = c.camera_enabled
        self.limits = c.limits()
        self.camera = c.camera()
        self.place: PlaceTopics | None = None
        if c.scene == 'place':
            self.sim: WamSimulation = PlaceSimulation(c.sim_config(), c.place_config(),
                                                      log=self._log)
        else:
            self.sim = WamSimulation(c.sim_config(), log=self._log)
        initial = Mode.parse(c.initial_mode)
        if initial is not Mode.HOLD:
            self.sim.set_mode(initial)
        self.epoch = time.time()  # simulated time 0 = wall time at start-up
        self._create_publishers()
        self._create_inputs()
        self._last_reject: tuple[str, float] = ('', -np.inf)
        self._command_status = ''
        self._dough_dirty = True
        self._running = True
        self.stats = {'steps': 0, 'frames': 0, 'overruns': 0, 'frame_ms': 0.0}
        self._prepare_messages()
        self._publish_camera_pose()
        self._thread = threading.Thread(target=self._run, name='wam_sim_loop', daemon=True)
        self._thread.start()
        cam = self.camera
        cam_text = (f'{cam.width}x{cam.height} at {c.camera_rate:g} Hz' if self.camera_enabled
                    else 'off')
        dough = self.sim.dough
        world = (f'place scene: {self.place.describe()}' if self.place is not None else
                 f'dough at ({dough.x:.3f}, {dough.y:.3f}) yaw {dough.yaw:.3f}')
        self.get_logger().info(
            f'wam_sim ready: {c.control_rate:g} Hz torque control, '
            f'{"real time" if self.real_time else "as fast as possible"}, camera {cam_text}, mode '
            f'{self.sim.mode.value}, {world}')
        log_numpy_support(self.get_logger())   # without numpy, camera frames cost ~4x

    def _create_publishers(self) -> None:
        self.pub_joints = self.create_publisher(JointState, '/wam/joint_states', QOS_STATE)
        self.pub_tool = self.create_publisher(PoseStamped, '/wam/tool_pose', QOS_STATE)
        self.pub_mode = self.create_publisher(String, '/wam/mode_state', QOS_LATCHED)
        self.pub_command_status = self.create_publisher(String, '/wam/command_status',
                                                        QOS_LATCHED)
        self.pub_image = self.create_publisher(Image, '/camera/image_raw', QOS_SENSOR)
        self.pub_info = self.create_publisher(CameraInfo, '/camera/camera_info', QOS_SENSOR)
        self.pub_cam_pose = self.create_publisher(PoseStamped, '/camera/pose', QOS_LATCHED)
        self.pub_dough = self.create_publisher(PoseStamped, '/dough/ground_truth', QOS_COMMAND)
        self.pub_dough_size = self.create_publisher(Vector3Stamped, '/dough/ground_truth_size',
                                                    QOS_LATCHED)
        self.pub_clock = self.create_publisher(Clock, '/clock', QOS_CLOCK)

    def _create_inputs(self) -> None:
        """Commands in one callback group, services in another (teach lasts seconds)."""
        inputs = MutuallyExclusiveCallbackGroup()
        services = ReentrantCallbackGroup()
        self.create_subscription(Float64MultiArray, '/wam/impedance_command', self._on_command,
                                 QOS_COMMAND, callback_group=inputs)
        self.create_subscription(String, '/wam/mode', self._on_mode, QOS_COMMAND,
                                 callback_group=inputs)
        if isinstance(self.sim, PlaceSimulation):     # the place scene has no dough
            self.place = PlaceTopics(self, self.sim, {'frames': QOS_COMMAND,
                                                      'latched': QOS_LATCHED,
                                                      'command': QOS_COMMAND}, inputs)
        else:
            self.create_subscription(PoseStamped, '/wam_sim/dough_command', self._on_dough,
                                     QOS_COMMAND, callback_group=inputs)
        self.create_service(Trigger, '/wam_sim/teach', self._on_teach, callback_group=services)
        self.create_service(Trigger, '/wam_sim/hold', self._on_hold, callback_group=services)
        self.create_service(Trigger, '/wam_sim/reset', self._on_reset, callback_group=services)

    # --- helpers -------------------------------------------------------------------------
    def _log(self, level: str, message: str) -> None:
        # one call site per severity: rclpy refuses a call site whose severity changes
        if level == 'warn':
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    def _prepare_messages(self) -> None:
        self._js = JointState()
        self._js.header.frame_id = self.frame_id
        self._js.name = list(JOINT_NAMES)
        self._tool = PoseStamped()
        self._tool.header.frame_id = self.frame_id
        self._clock_msg = Clock()
        cam = self.camera
        info = CameraInfo()
        info.header.frame_id = self.camera_frame_id
        info.width, info.height = cam.width, cam.height
        info.distortion_model = 'plumb_bob'
        info.d = [0.0] * 5
        info.k = cam.intrinsics.reshape(-1).tolist()
        info.r = np.eye(3).reshape(-1).tolist()
        info.p = cam.projection_matrix().reshape(-1).tolist()
        self._info = info

    def _publish_camera_pose(self) -> None:
        msg = PoseStamped()
        msg.header.frame_id = self.frame_id
        msg.header.stamp = _stamp(self.epoch)
        pos, quat = self.camera.position, self.camera.quaternion
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, pos)
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = map(float, quat)
        self.pub_cam_pose.publish(msg)

    # --- simulation thread ---------------------------------------------------------------
    def _run(self) -> None:
        dt = self.sim.dt
        wall0 = time.monotonic()
        k0 = 0
        try:
            while self._running and rclpy.ok(context=self.context):
                res = self.sim.step()
                self._publish_step(res)
                if res.frame_due:
                    self._publish_frame(res.time)
                self.stats['steps'] += 1
                if self.real_time:
                    k = self.sim.steps - k0
                    lag = time.monotonic() - (wall0 + k * dt)
                    if lag < 0:
                        time.sleep(-lag)
                    elif lag > MAX_CATCH_UP_S:  # far behind: drop the backlog, keep going
                        self.stats['overruns'] += 1
                        wall0, k0 = time.monotonic(), self.sim.steps
        except Exception as exc:
            if self._running and rclpy.ok(context=self.context):
                self.get_logger().error(
                    f'simulation loop stopped: {type(exc).__name__}: {exc}\n'
                    f'{traceback.format_exc()}'
                )
                self.exit_code = 1
                self._running = False  # ends waiting service calls
                rclpy.try_shutdown(
                    context=self.context
                )  # ends spin(): the process exits with code 1

    def _publish_step(self, res: StepResult) -> None:
        stamp = _stamp(self.epoch + res.time)
        js = self._js
        js.header.stamp = stamp
        js.position = res.q.tolist()
        js.velocity = res.qd.tolist()
        js.effort = res.effort.tolist()
        self.pub_joints.publish(js)
        tool = self._tool
        tool.header.stamp = stamp
        pp, o = tool.pose.position, tool.pose.orientation
        pp.x, pp.y, pp.z = float(res.position[0]), float(res.position[1]), float(res.position[2])
        o.x, o.y, o.z, o.w = (float(v) for v in res.quaternion)
        self.pub_tool.publish(tool)
        if self.publish_clock:
            self._clock_msg.clock = stamp
            self.pub_clock.publish(self._clock_msg)
        changes = self.sim.pop_mode_changes()
        if changes:
            self.pub_mode.publish(String(data=changes[-1].value))

    def _publish_frame(self, t: float) -> None:
        stamp = _stamp(self.epoch + t)
        if self.place is not None:
            self.place.publish(stamp)
        else:
            self._publish_dough(stamp)
        if self.camera_enabled:
            self._publish_image(stamp)

    def _publish_dough(self, stamp: Time) -> None:
        dough = self.sim.dough
        pose = PoseStamped()
        pose.header.frame_id = self.frame_id
        pose.header.stamp = stamp
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
            dough.x,
            dough.y,
            dough.thickness,
        )
        pose.pose.orientation.z, pose.pose.orientation.w = (
            float(np.sin(dough.yaw / 2)),
            float(np.cos(dough.yaw / 2)),
        )
        self.pub_dough.publish(pose)
        if self._dough_dirty:
            self._dough_dirty = False
            size = Vector3Stamped()
            size.header = pose.header
            size.vector.x, size.vector.y, size.vector.z = dough.minor, dough.major, dough.thickness
            self.pub_dough_size.publish(size)

    def _publish_image(self, stamp: Time) -> None:
        t0 = time.perf_counter()
        rgb = self.sim.render()
        img = Image()
        img.header.stamp = stamp
        img.header.frame_id = self.camera_frame_id
        img.height, img.width = rgb.shape[:2]
        img.encoding = 'rgb8'
        img.is_bigendian = 0
        img.step = rgb.shape[1] * 3
        img.data = (
            rgb.tobytes()
        )  # bytes: ~2 ms to publish (a numpy array is converted element-wise, ~60 ms)
        self.pub_image.publish(img)
        self._info.header.stamp = stamp
        self.pub_info.publish(self._info)
        self.stats['frames'] += 1
        self.stats['frame_ms'] += (time.perf_counter() - t0) * 1e3

    # --- callbacks -----------------------------------------------------------------------
    def _on_command(self, msg: Float64MultiArray) -> None:
        """Validate a command; a refused one is logged, reported on ``/wam/command_status``
        (``rejected: <reason>``, as ``accepted: <layout>`` when commands are taken again) and
        makes the robot hold."""
        dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
        try:
            cmd = parse_impedance_command(msg.data, self.limits, dims=dims)
        except CommandError as exc:
            reason = str(exc)
            now = time.monotonic()
            if reason != self._last_reject[0] or now - self._last_reject[1] > 1.0:
                self.get_logger().warning(
                    f'impedance command rejected: {reason}; holding position'
                )
                self._last_reject = (reason, now)
                self._report(f'rejected: {reason}')
            self.sim.reject(reason)
            return
        self._report(f'accepted: {cmd.label}')
        self.sim.command(cmd)

    def _report(self, status: str) -> None:
        """Publish the command status when it changed (latched, for late subscribers)."""
        if status != self._command_status:
            self._command_status = status
            self.pub_command_status.publish(String(data=status))

    def _on_mode(self, msg: String) -> None:
        try:
            mode = Mode.parse(msg.data)
        except ValueError as exc:
            self.get_logger().warning(f'/wam/mode ignored: {exc}')
            return
        before = self.sim.mode
        self.sim.set_mode(mode)
        if mode is not before:
            self.get_logger().info(f'mode {before.value} -> {mode.value}')

    def _on_dough(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id
        if frame not in ('', self.frame_id):
            self.get_logger().warning(f'/wam_sim/dough_command ignored: frame_id {frame!r}, '
                                      f'expected {self.frame_id!r} (no tf here)')
            return
        pp, o = msg.pose.position, msg.pose.orientation
        try:   # any non-zero scale of the quaternion is accepted, as for commands
            yaw = tool_yaw(quaternion_to_rotation(normalize_quaternion([o.x, o.y, o.z, o.w])))
            old = self.sim.dough
            dough = Dough(x=pp.x, y=pp.y, yaw=yaw, minor=old.minor, major=old.major,
                          thickness=old.thickness)
        except ValueError as exc:
            self.get_logger().warning(f'/wam_sim/dough_command ignored: {exc}')
            return
        self.sim.set_dough(dough)
        self._dough_dirty = True
        self.get_logger().info(f'dough moved to ({dough.x:.3f}, {dough.y:.3f}) yaw '
                               f'{dough.yaw:.3f} rad')

    def apply(self, config: WamSimConfig, changed: frozenset[str]) -> None:
        """A run-time change (the dough, the camera and clock switches), already validated.

        Dough parameters change only those properties of the current dough (which
        ``/wam_sim/dough_command`` may have moved since); a dough they make impossible is refused.
        """
        if changed & _DOUGH_PARAMETERS and self.place is not None:
            raise ValueError('the place scene has no dough: dough parameters do not apply')
        if changed & _DOUGH_PARAMETERS:
            d = self.sim.dough
            now = {'dough_x': d.x, 'dough_y': d.y, 'dough_yaw': d.yaw, 'dough_minor': d.minor,
                   'dough_major': d.major, 'dough_thickness': d.thickness}
            now.update({name: getattr(config, name) for name in changed & _DOUGH_PARAMETERS})
            dough = Dough(now['dough_x'], now['dough_y'], now['dough_yaw'],
                          minor=now['dough_minor'],
                          major=now['dough_major'], thickness=now['dough_thickness'])
            self.sim.set_dough(dough)
            self._dough_dirty = True
            self.get_logger().info(f'dough set to ({dough.x:.3f}, {dough.y:.3f}) yaw '
                                   f'{dough.yaw:.3f}, {dough.minor:.3f} x {dough.major:.3f} x '
                                   f'{dough.thickness:.3f} m')
        if config.camera_enabled != self.camera_enabled:
            self.camera_enabled = config.camera_enabled
            self.get_logger().info(
                'camera '
                + (
                    'on: publishing images again'
                    if self.camera_enabled
                    else 'off: no images until camera_enabled is true'
                )
            )
        self.publish_clock = config.publish_clock

    async def _on_teach(self, request: Trigger.Request,
                        response: Trigger.Response) -> Trigger.Response:
        """Answers when the demonstration is over, without blocking the executor meanwhile.

        A coroutine: it waits on a future that a 20 Hz timer completes, so the single-threaded
        executor keeps serving commands, modes and the other services during the seconds of
        a demonstration.
        """
        d = self.sim.dough
        self.get_logger().info('teacher demonstration started for the '
                               + (self.place.describe() if self.place is not None else
                                  f'dough at ({d.x:.3f}, {d.y:.3f}) yaw {d.yaw:.3f}'))
        run = self.sim.start_teaching()
        finished = Future()

        def check() -> None:
            if (run.event.is_set() or not self._running) and not finished.done():
                finished.set_result(True)
        timer = self.create_timer(0.05, check)
        try:
            await finished
        finally:
            self.destroy_timer(timer)
        if not run.event.is_set():
            response.success, response.message = False, 'the simulator is shutting down'
            return response
        response.success, response.message = run.success, run.message
        self.get_logger().info(f'teacher: {run.message}')
        return response

    def _on_hold(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.sim.set_mode(Mode.HOLD)
        p = self.sim.state().position
        response.success, response.message = (
            True,
            f'holding at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m',
        )
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.sim.reset()
        text = 'robot at its home configuration, mode hold' + (
            '; gripper open, the object in the fixture' if self.place is not None else '')
        response.success, response.message = True, text
        self.get_logger().info(f'reset: {text}')
        return response

    # --- shutdown ------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the simulation thread and disconnect PyBullet (run_node calls it when stopping)."""
        self._running = False
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)
            if self._thread.is_alive():   # sim.close() waits for its step (the sim's lock)
                print('wam_sim: the simulation thread is still in a step 5 s after the stop; '
                      'disconnecting PyBullet after it', file=sys.stderr, flush=True)
        self.sim.close()
        print(f'wam_sim: stopped after {self.stats["steps"]} control steps, '
              f'{self.stats["frames"]} camera '
              f'frames, {self.stats["overruns"]} real-time overruns', flush=True)


FASTDDS_PROFILE = 'config/fastdds_wam_sim.xml'


def large_data_profile(environ: Mapping[str, str] | None = None) -> Path | None:
    """The node's own Fast DDS profile (an 8 MiB shared-memory segment: full-rate 640x480
    images), merged by :func:`tp_gmm_runtime.node_runtime.run_node` with the suite's; None with
    ``WAM_SIM_FASTDDS_PROFILE=0`` or if the file is not found."""
    env = os.environ if environ is None else environ
    if env.get('WAM_SIM_FASTDDS_PROFILE', '1') == '0':
        return None
    return package_file(FASTDDS_PROFILE)


def use_large_data_profile(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Point Fast DDS at the suite's profile with the node's own for this process (what the
    node loads; for a process that publishes images as it does). Only when the RMW is Fast
    DDS and no profile file is set already, and not with ``WAM_SIM_FASTDDS_PROFILE=0``. Must
    run before ``rclpy.init``. Returns the profile path it set, or None.
    """
    env = os.environ if environ is None else environ
    extra = large_data_profile(env)
    return None if extra is None else use_node_profile(extra, env)


def main(args: list[str] | None = None) -> int:
    """Entry point (console script ``wam_sim``); ``--help`` lists the parameters.

    One executor thread: rclpy's MultiThreadedExecutor rebuilds its wait set thousands of
    times a second and holds the GIL the simulation thread needs (measured: the simulation
    ran at 0.3x real time with it during a reproduction on 2 cores, 1.0x with this one).
    The teach service is a coroutine, so it does not block the other callbacks.
    """
    # Full-rate 640x480 images with Fast DDS (see the README), loaded before rclpy.init.
    return run_node(WamSimNode, args=args, summary=__doc__, dds_profile=large_data_profile())


if __name__ == '__main__':
    sys.exit(main())
