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

import sys
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from tp_gmm_runtime import qos
from tp_gmm_runtime.messages import stamp_to_seconds
from tp_gmm_runtime.node_runtime import ConfiguredNode, run_node

from .dough_vision import (
    DoughDetection,
    DoughDetectorConfig,
    DoughTracker,
    PinholeCamera,
    TrackerOutput,
    image_from_buffer,
)

__all__ = ['DoughDetector', 'main']


class DoughDetector(ConfiguredNode, name='dough_detector', config=DoughDetectorConfig):
    """Wires the camera topics, parameters and dough topics to
    :class:`dough_vision.DoughTracker`."""

    def wire(self, config: DoughDetectorConfig) -> None:
        self.tracker = DoughTracker.from_config(config)
        self.pose_pub = self.create_publisher(PoseStamped, '/dough/pose', qos.RELIABLE)
        self.size_pub = self.create_publisher(Vector3Stamped, '/dough/size', qos.RELIABLE)
        self.status_pub = self.create_publisher(String, '/dough/status', qos.LATCHED)
        self.create_subscription(Image, '/camera/image_raw', self._on_image, qos.SENSOR)
        self.create_subscription(CameraInfo, '/camera/camera_info', self._on_info, qos.SENSOR)
        self.create_subscription(PoseStamped, '/camera/pose', self._on_camera_pose, qos.LATCHED)
        self._info: CameraInfo | None = None
        self._camera_pose: PoseStamped | None = None
        self._camera: PinholeCamera | None = None
        self._camera_problem = 'no camera info and no camera pose yet'
        self._last_image = time.monotonic()
        self.create_timer(0.1, self._check_timeout, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._publish_status(self.tracker.status)
        self.get_logger().info('waiting for /camera/image_raw, /camera/camera_info and '
                               '/camera/pose')

    def apply(self, config: DoughDetectorConfig, changed: frozenset[str]) -> None:
        """A run-time parameter change: a new tracker (the status carries over)."""
        self.tracker = DoughTracker.from_config(config, status=self.tracker.status)

    # ----------------------------------------------------------- camera model
    def _on_info(self, msg: CameraInfo) -> None:
        old = self._info
        self._info = msg
        if old is None or (tuple(old.k), old.width, old.height, tuple(old.d),
                           old.distortion_model) != \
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
        elif pose.header.frame_id not in ('', self.config.base_frame):
            problem = (f'/camera/pose is in frame {pose.header.frame_id!r}, expected '
                       f'{self.config.base_frame!r} (no tf lookup here)')
        else:
            p, q = pose.pose.position, pose.pose.orientation
            try:
                camera = PinholeCamera.from_ros(info.k, info.width, info.height, [p.x, p.y, p.z],
                                                [q.x, q.y, q.z, q.w], info.d,
                                                info.distortion_model)
            except ValueError as exc:
                problem = f'invalid camera model: {exc}'
        if problem and problem != self._camera_problem:
            if problem.endswith('yet'):
                self.get_logger().info(problem)
            else:
                self.get_logger().warning(problem)
        elif not problem and camera is not None and self._camera is None:
            self.get_logger().info(f'camera model ready: {camera.width}x{camera.height}, '
                                   f'fx {camera.K[0, 0]:.1f}, at '
                                   f'{np.round(camera.position, 3).tolist()}')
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
        self._apply(self.tracker.process(rgb, self._camera, stamp_to_seconds(msg.header.stamp)),
                    msg)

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
        msg.header.frame_id = self.config.base_frame
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (
            float(v) for v in det.position
        )
        q = det.quaternion
        (
            msg.pose.orientation.x,
            msg.pose.orientation.y,
            msg.pose.orientation.z,
            msg.pose.orientation.w,
        ) = (float(v) for v in q)
        size = Vector3Stamped()
        size.header = msg.header
        size.vector.x, size.vector.y, size.vector.z = (
            float(det.minor),
            float(det.major),
            float(det.thickness),
        )
        self.pose_pub.publish(msg)
        self.size_pub.publish(size)

    def _publish_status(self, status: str, detail: str = '') -> None:
        self.status_pub.publish(String(data=status))
        if status == 'tracking':
            self.get_logger().info('dough status: tracking')
        else:
            self.get_logger().warning(
                f'dough status: {status}'
                + (f' ({detail})' if detail and detail not in status else '')
            )

    def _check_timeout(self) -> None:
        timeout = self.config.image_timeout
        if time.monotonic() - self._last_image > timeout:
            self._apply(self.tracker.timeout(f'no camera image for {timeout:g} s'), None)


def main(args: list[str] | None = None) -> int:
    """Run the node; SIGINT and SIGTERM stop it cleanly (exit code 0)."""
    return run_node(DoughDetector, args=args, summary=__doc__)


if __name__ == '__main__':
    sys.exit(main())
