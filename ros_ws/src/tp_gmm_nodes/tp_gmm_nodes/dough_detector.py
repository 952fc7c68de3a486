"""dough_detector: the dough's frame from the camera, as the task parameter of TP-GMM.

Subscribes to ``/camera/image_raw`` (sensor_msgs/Image, rgb8 or bgr8) and
``/camera/camera_info`` (sensor_msgs/CameraInfo), both best effort, and ``/camera/pose``
(geometry_msgs/PoseStamped of ``camera_optical`` in ``wam_base``, reliable, transient
local). For every image it finds the dough by colour (:func:`dough_vision.detect_dough`),
smooths the pose and publishes, only when the dough is seen with confidence,
``/dough/pose`` (PoseStamped in ``wam_base``, the image's stamp: origin at the centre of the
dough's top surface, x along the minor axis, z up, yaw in (-pi/2, pi/2]) and ``/dough/size``
(Vector3Stamped: minor, major, thickness), both reliable, volatile, depth 10.
``/dough/status`` (std_msgs/String, reliable, transient local, depth 1) says ``tracking``
or ``lost: <reason>`` on change, with a log line; no image for ``image_timeout`` seconds
(wall clock) also reports lost. The logic lives in :mod:`tp_gmm_nodes.dough_vision`.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import fields
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from .dough_vision import (CONFIG_DESCRIPTIONS, DetectorConfig, DoughDetection, DoughTracker, PinholeCamera,
                           PoseFilter, TrackerOutput, image_from_buffer)
from .node_params import Param, declare_parameters, handle_help

__all__ = ['PARAMETERS', 'DoughDetector', 'SENSOR_QOS', 'STATUS_QOS', 'main']

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATUS_QOS = LATCHED_QOS
POSE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

_DEFAULTS = DetectorConfig()
PARAMETERS = [
    Param('base_frame', 'wam_base', 'Frame of the published pose; /camera/pose must be given in it.'),
    Param('image_timeout', 1.0, 'No image for this long (s, wall clock) reports the dough lost.'),
    Param('lost_frames', 3, 'Consecutive frames without a confident detection before a tracked dough is '
                            'reported lost (no pose is published for any of them).'),
    Param('confirm_frames', 2, 'Consecutive consistent detections before a newly seen (or moved) dough is '
                               'published.'),
    Param('smoothing_time_constant', 0.15, 'Exponential smoothing time constant (s) of position, axes and '
                                           'doubled yaw; 0 = no smoothing.'),
    Param('jump_distance', 0.03, 'A detection farther (m) than this from the estimate restarts the filter '
                                 '(dough moved).'),
    Param('jump_angle_deg', 10.0, 'Same for the minor axis direction (degrees).'),
] + [Param(f.name, list(v) if isinstance(v := getattr(_DEFAULTS, f.name), tuple) else v,
           CONFIG_DESCRIPTIONS[f.name]) for f in fields(DetectorConfig)]


def _stamp_seconds(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def build_tracker(values: dict[str, Any], status: str | None = None) -> DoughTracker:
    """The tracker of a full set of parameter values (raises ValueError on a bad value)."""
    for name in ('image_timeout', 'smoothing_time_constant', 'jump_distance', 'jump_angle_deg'):
        v = values[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f'{name} must be a finite number >= 0, got {v!r}')
    if not values['image_timeout'] > 0:
        raise ValueError(f'image_timeout must be > 0, got {values["image_timeout"]}')
    if not isinstance(values['base_frame'], str) or not values['base_frame']:
        raise ValueError(f'base_frame must be a non-empty frame id, got {values["base_frame"]!r}')
    config = DetectorConfig.from_mapping(values)
    pose_filter = PoseFilter(time_constant=values['smoothing_time_constant'],
                             jump_distance=values['jump_distance'],
                             jump_angle=math.radians(values['jump_angle_deg']),
                             confirm_frames=values['confirm_frames'])
    tracker = DoughTracker(config, pose_filter, lost_frames=values['lost_frames'])
    if status is not None:
        tracker.status = status
    return tracker


class DoughDetector(Node):
    """Wires the camera topics, parameters and dough topics to :class:`dough_vision.DoughTracker`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('dough_detector', **kwargs)
        self._values = declare_parameters(self, PARAMETERS)
        self.tracker = build_tracker(self._values)       # bad parameters at start-up: raise, exit
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.pose_pub = self.create_publisher(PoseStamped, '/dough/pose', POSE_QOS)
        self.size_pub = self.create_publisher(Vector3Stamped, '/dough/size', POSE_QOS)
        self.status_pub = self.create_publisher(String, '/dough/status', STATUS_QOS)
        self.create_subscription(Image, '/camera/image_raw', self._on_image, SENSOR_QOS)
        self.create_subscription(CameraInfo, '/camera/camera_info', self._on_info, SENSOR_QOS)
        self.create_subscription(PoseStamped, '/camera/pose', self._on_camera_pose, LATCHED_QOS)
        self._info: CameraInfo | None = None
        self._camera_pose: PoseStamped | None = None
        self._camera: PinholeCamera | None = None
        self._camera_problem = 'no camera info and no camera pose yet'
        self._last_image = time.monotonic()
        self.create_timer(0.1, self._check_timeout, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._publish_status(self.tracker.status)
        self.get_logger().info('waiting for /camera/image_raw, /camera/camera_info and /camera/pose')

    # ----------------------------------------------------------- parameters
    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        values = dict(self._values)
        values.update({p.name: p.value for p in params})
        try:
            tracker = build_tracker(values, status=self.tracker.status)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._values, self.tracker = values, tracker
        return SetParametersResult(successful=True)

    # ----------------------------------------------------------- camera model
    def _on_info(self, msg: CameraInfo) -> None:
        old = self._info
        self._info = msg
        if old is None or (tuple(old.k), old.width, old.height, tuple(old.d), old.distortion_model) != \
                (tuple(msg.k), msg.width, msg.height, tuple(msg.d), msg.distortion_model):
            self._update_camera()

    def _on_camera_pose(self, msg: PoseStamped) -> None:
        self._camera_pose = msg
        self._update_camera()

    def _update_camera(self) -> None:
        problem = ''
        camera = None
        info, pose = self._info, self._camera_pose
        if info is None or pose is None:
            problem = 'no camera info yet' if info is None else 'no camera pose yet'
        elif pose.header.frame_id not in ('', self._values['base_frame']):
            problem = (f'/camera/pose is in frame {pose.header.frame_id!r}, expected '
                       f'{self._values["base_frame"]!r} (no tf lookup here)')
        else:
            p, q = pose.pose.position, pose.pose.orientation
            try:
                camera = PinholeCamera.from_ros(info.k, info.width, info.height, [p.x, p.y, p.z],
                                                [q.x, q.y, q.z, q.w], info.d, info.distortion_model)
            except ValueError as exc:
                problem = f'invalid camera model: {exc}'
        if problem and problem != self._camera_problem:
            if problem.endswith('yet'):
                self.get_logger().info(problem)
            else:
                self.get_logger().warning(problem)
        elif not problem and camera is not None and self._camera is None:
            self.get_logger().info(f'camera model ready: {camera.width}x{camera.height}, '
                                   f'fx {camera.K[0, 0]:.1f}, at {np.round(camera.position, 3).tolist()}')
        self._camera, self._camera_problem = camera, problem

    # ----------------------------------------------------------- frames
    def _on_image(self, msg: Image) -> None:
        self._last_image = time.monotonic()
        if self._camera is None:
            self._apply(self.tracker.miss('no camera model', self._camera_problem), msg)
            return
        try:
            rgb = image_from_buffer(msg.data, msg.height, msg.width, msg.encoding, msg.step)
        except ValueError as exc:
            self._apply(self.tracker.miss('bad image', str(exc)), msg)
            return
        self._apply(self.tracker.process(rgb, self._camera, _stamp_seconds(msg.header.stamp)), msg)

    def _apply(self, out: TrackerOutput, image: Image | None) -> None:
        pose = out.pose
        if pose is not None and image is not None:
            if self._finite(pose):
                self._publish_pose(pose, image)
            else:   # cannot happen by construction; never send a NaN downstream
                out = self.tracker.miss('internal error', 'non-finite pose')
        if out.status_changed:
            self._publish_status(out.status, out.detail)

    @staticmethod
    def _finite(pose: DoughDetection) -> bool:
        return bool(np.all(np.isfinite(pose.position)) and np.isfinite(pose.yaw)
                    and np.isfinite(pose.minor) and np.isfinite(pose.major))

    def _publish_pose(self, det: DoughDetection, image: Image) -> None:
        msg = PoseStamped()
        msg.header.stamp = image.header.stamp
        msg.header.frame_id = self._values['base_frame']
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in det.position)
        q = det.quaternion
        msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = \
            (float(v) for v in q)
        size = Vector3Stamped()
        size.header = msg.header
        size.vector.x, size.vector.y, size.vector.z = float(det.minor), float(det.major), float(det.thickness)
        self.pose_pub.publish(msg)
        self.size_pub.publish(size)

    def _publish_status(self, status: str, detail: str = '') -> None:
        self.status_pub.publish(String(data=status))
        if status == 'tracking':
            self.get_logger().info('dough status: tracking')
        else:
            self.get_logger().warning(f'dough status: {status}' + (f' ({detail})' if detail and detail not in status
                                                                   else ''))

    def _check_timeout(self) -> None:
        timeout = float(self._values['image_timeout'])
        if time.monotonic() - self._last_image > timeout:
            self._apply(self.tracker.timeout(f'no camera image for {timeout:g} s'), None)


def main(args: list[str] | None = None) -> int:
    """Run the node; SIGINT and SIGTERM stop it cleanly (exit code 0)."""
    argv = sys.argv if args is None else args
    if handle_help(argv, 'dough_detector', __doc__.split('\n\n')[0], PARAMETERS):
        return 0
    rclpy.init(args=argv)     # installs SIGINT and SIGTERM handlers that shut the context down
    node = None
    try:
        node = DoughDetector()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
