"""The dough_detector node as a real process over DDS, fed rendered camera images.

A test-side node plays the camera driver (image, camera info, latched camera pose) with
images of known doughs, and checks ``/dough/pose``, ``/dough/size`` and ``/dough/status``:
accuracy, that a pose is published only while the dough is seen, that a lost dough (no dough
in the image, camera stopped, broken camera model, bad encoding) is reported and never
answered with a stale pose, and that SIGINT and SIGTERM end the node with exit code 0.
"""
from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tp_gmm_core.frames import quaternion_to_rotation
from tp_gmm_core.tasks import Dough
from tp_gmm_nodes.dough_vision import PinholeCamera, angle_difference
from tp_gmm_nodes.launching import node_command

from dough_scenes import look_at_camera, render_synthetic

# 320x240 rgb8 (230 kB) fits Fast DDS's default 512 KiB shared-memory segment; a best-effort
# 640x480 image (920 kB) from a publisher without the simulator's large-segment profile is often
# dropped whole. 640x480 runs in the simulator integration test (the simulator has the profile).
CAMERA = look_at_camera(width=320, height=240)
DOUGH_A = Dough(0.55, 0.12, 0.5)
DOUGH_B = Dough(0.7, -0.2, -1.3, 0.18, 0.27)


class CameraDriver:
    """Test-side node: publishes the current image at 10 Hz, records the detector's output."""

    def __init__(self, context, camera: PinholeCamera = CAMERA) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped, Vector3Stamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CameraInfo, Image
        from std_msgs.msg import String

        from tp_gmm_core.frames import rotation_to_quaternion
        from tp_gmm_runtime.qos import LATCHED as LATCHED_QOS
        from tp_gmm_runtime.qos import LATCHED as STATUS_QOS
        from tp_gmm_runtime.qos import RELIABLE as POSE_QOS
        from tp_gmm_runtime.qos import SENSOR as SENSOR_QOS

        self.node = rclpy.create_node('camera_driver_test', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.image_pub = self.node.create_publisher(Image, '/camera/image_raw', SENSOR_QOS)
        self.info_pub = self.node.create_publisher(CameraInfo, '/camera/camera_info', SENSOR_QOS)
        self.pose_pub = self.node.create_publisher(PoseStamped, '/camera/pose', LATCHED_QOS)
        self.poses: list = []
        self.sizes: list = []
        self.statuses: list[str] = []
        self.node.create_subscription(PoseStamped, '/dough/pose', self.poses.append, POSE_QOS)
        self.node.create_subscription(Vector3Stamped, '/dough/size', self.sizes.append, POSE_QOS)
        self.node.create_subscription(String, '/dough/status',
                                      lambda m: self.statuses.append(m.data), STATUS_QOS)
        self._Image, self._CameraInfo, self._PoseStamped = Image, CameraInfo, PoseStamped
        self.camera = camera
        self.image: np.ndarray | None = None
        self.encoding = 'rgb8'
        self.sent: list[tuple[float, str]] = []        # (stamp, label) of every image sent
        self.label = ''
        q = rotation_to_quaternion(camera.rotation)
        self.publish_camera_pose(camera.position, q)
        self.node.create_timer(0.1, self._tick)

    def publish_camera_pose(self, position, quaternion, frame_id: str = 'wam_base') -> None:
        msg = self._PoseStamped()
        msg.header.frame_id = frame_id
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (
            float(v) for v in position
        )
        (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
         msg.pose.orientation.w) = (float(v) for v in quaternion)
        self.pose_pub.publish(msg)

    def show(self, image: np.ndarray | None, label: str, encoding: str = 'rgb8') -> None:
        self.image, self.label, self.encoding = image, label, encoding

    def _tick(self) -> None:
        if self.image is None:
            return
        stamp = self.node.get_clock().now().to_msg()
        img = self._Image()
        img.header.stamp, img.header.frame_id = stamp, 'camera_optical'
        img.height, img.width = self.image.shape[:2]
        img.encoding = self.encoding
        if self.encoding == 'bgr8':
            data = np.ascontiguousarray(self.image[:, :, ::-1])
        elif self.encoding == 'mono8':
            data = np.ascontiguousarray(self.image[:, :, 0])
        else:
            data = self.image
        img.step = data.shape[1] * (1 if data.ndim == 2 else 3)
        img.data = data.tobytes()
        info = self._CameraInfo()
        info.header = img.header
        info.height, info.width = self.camera.height, self.camera.width
        info.distortion_model = 'plumb_bob'
        info.d = [0.0] * 5
        info.k = self.camera.K.reshape(-1).tolist()
        info.p = np.c_[self.camera.K, np.zeros(3)].reshape(-1).tolist()
        self.info_pub.publish(info)
        self.image_pub.publish(img)
        self.sent.append((stamp.sec + 1e-9 * stamp.nanosec, self.label))

    def spin_until(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            if predicate():
                return
        raise AssertionError(f'timed out after {timeout} s waiting for {what}; '
                             f'statuses {self.statuses}, {len(self.poses)} poses')

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def labels_of_poses(self, poses) -> list[str]:
        by_stamp = {round(s, 6): label for s, label in self.sent}
        return [by_stamp.get(round(p.header.stamp.sec + 1e-9 * p.header.stamp.nanosec, 6),
                             '?') for p in poses]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def assert_pose_matches(driver: CameraDriver, pose_msg, dough: Dough) -> None:
    """Check a /dough/pose and the /dough/size of the same stamp against the true dough."""
    driver.spin_until(lambda: any(m.header.stamp == pose_msg.header.stamp for m in driver.sizes),
                      60,
                      'the size message of the pose')
    size_msg = next(m for m in driver.sizes if m.header.stamp == pose_msg.header.stamp)
    p = pose_msg.pose.position
    q = pose_msg.pose.orientation
    assert pose_msg.header.frame_id == 'wam_base'
    err = math.dist((p.x, p.y, p.z), dough.position)
    R = quaternion_to_rotation([q.x, q.y, q.z, q.w])
    assert np.allclose(R[:, 2], [0, 0, 1], atol=1e-9)                     # z up
    yaw = math.atan2(R[1, 0], R[0, 0])
    assert -math.pi / 2 < yaw <= math.pi / 2 + 1e-9 and R[0, 0] >= -1e-9  # x away from the robot
    assert err < 0.005, f'position error {err * 1000:.2f} mm'
    assert angle_difference(yaw, dough.yaw) < math.radians(3)
    v = size_msg.vector
    assert (
        abs(v.x - dough.minor) < 0.005
        and abs(v.y - dough.major) < 0.005
        and v.z == pytest.approx(dough.thickness)
    )
    assert size_msg.header.frame_id == 'wam_base'


@pytest.fixture
def driver(ros_context):
    d = CameraDriver(ros_context)
    yield d
    d.close()


@pytest.mark.ros
def test_node_tracks_the_dough_and_reports_it_lost(processes, driver):
    node = processes.start('dough_detector', node_command('tp_gmm_nodes.dough_detector',
                                                          params={'image_timeout': 1.5}))
    # the latched status reaches a late subscriber: the initial one, or the timeout that follows it
    driver.spin_until(lambda: driver.statuses[-1:] in (['lost: waiting for camera images'],
                                                       ['lost: no camera image for 1.5 s']), 60,
                      'the initial (latched) status')

    # the dough seen: poses of the right dough, status tracking
    driver.show(render_synthetic(CAMERA, DOUGH_A), 'A')
    driver.spin_until(lambda: len(driver.poses) >= 5 and len(driver.sizes) >= 5, 60,
                      'poses of dough A')
    driver.spin_until(lambda: driver.statuses[-1] == 'tracking', 60, 'tracking')
    assert set(driver.labels_of_poses(driver.poses)) == {'A'}
    assert_pose_matches(driver, driver.poses[-1], DOUGH_A)

    # the dough moved (and the camera driver sends bgr8): the new pose, no blend of both
    n = len(driver.poses)
    driver.show(render_synthetic(CAMERA, DOUGH_B), 'B', encoding='bgr8')
    driver.spin_until(lambda: len(driver.poses) >= n + 3, 60, 'poses of dough B')
    new = driver.poses[n:]
    labels = driver.labels_of_poses(new)
    assert set(labels) <= {'A', 'B'} and labels[-1] == 'B'
    for msg, _label in zip(new, labels):
        p = msg.pose.position
        near = min(math.dist((p.x, p.y), (d.x, d.y)) for d in (DOUGH_A, DOUGH_B))
        assert near < 0.005, 'a pose between the old and the new dough was published'
    assert_pose_matches(driver, driver.poses[-1], DOUGH_B)

    # the dough gone: lost after a few frames, and no pose for any empty image
    driver.show(render_synthetic(CAMERA, []), 'empty')
    driver.spin_until(lambda: driver.statuses[-1] == 'lost: no dough in view', 60,
                      'lost: no dough in view')
    driver.spin_for(0.5)
    assert 'empty' not in driver.labels_of_poses(driver.poses)

    # a second dough in view: never a pose
    driver.show(render_synthetic(CAMERA, [DOUGH_A, Dough(0.35, -0.3, 1.0)]), 'two')
    driver.spin_until(lambda: driver.statuses[-1] == 'lost: several doughs in view', 60,
                      'several doughs')

    # back, then the camera stops: lost on the timeout, nothing published afterwards
    driver.show(render_synthetic(CAMERA, DOUGH_A), 'A again')
    driver.spin_until(lambda: driver.statuses[-1] == 'tracking', 60, 'tracking again')
    driver.show(None, '')
    driver.spin_until(lambda: driver.statuses[-1] == 'lost: no camera image for 1.5 s', 60,
                      'the image timeout')
    n = len(driver.poses)
    driver.spin_for(1.0)
    assert len(driver.poses) == n
    labels = driver.labels_of_poses(driver.poses)
    assert set(labels) <= {'A', 'B', 'A again'}
    assert 'dough status: lost: no dough in view' in node.output()
    assert processes.stop('dough_detector') == 0


@pytest.mark.ros
def test_node_survives_bad_camera_inputs_and_parameters(processes, driver, ros_context):
    processes.start('dough_detector', node_command('tp_gmm_nodes.dough_detector',
                                                   params={'lost_frames': 1}))
    image = render_synthetic(CAMERA, DOUGH_A)

    # a broken camera pose (non-unit quaternion), then one in the wrong frame: no camera model
    driver.publish_camera_pose(CAMERA.position, [0.0, 0.0, 0.0, 3.0])
    driver.show(image, 'bad pose')
    driver.spin_until(
        lambda: driver.statuses[-1:] == ['lost: no camera model'], 60, 'lost: no camera model'
    )
    driver.publish_camera_pose(CAMERA.position, [1.0, 0.0, 0.0, 0.0], frame_id='camera_link')
    driver.spin_for(0.5)
    assert driver.poses == []

    # a good pose: tracking
    from tp_gmm_core.frames import rotation_to_quaternion
    driver.publish_camera_pose(CAMERA.position, rotation_to_quaternion(CAMERA.rotation))
    driver.spin_until(lambda: driver.statuses[-1] == 'tracking', 60, 'tracking')
    assert set(driver.labels_of_poses(driver.poses)) == {
        'bad pose'
    }  # the same image, now understood
    assert_pose_matches(driver, driver.poses[-1], DOUGH_A)

    # an encoding without colour: lost, the node keeps running
    driver.show(image, 'mono', encoding='mono8')
    driver.spin_until(lambda: driver.statuses[-1] == 'lost: bad image', 60, 'lost: bad image')
    driver.spin_for(0.3)
    assert 'mono' not in driver.labels_of_poses(driver.poses)

    # parameters are validated when set at run time
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    client = AsyncParameterClient(driver.node, 'dough_detector')
    assert client.wait_for_services(timeout_sec=60.0)
    future = client.set_parameters([Parameter('median_kernel', value=4),
                                    Parameter('max_fit_residual', value=0.004)])
    driver.spin_until(future.done, 60, 'set_parameters')
    results = future.result().results
    assert results[0].successful is False and 'odd' in results[0].reason
    assert results[1].successful is True
    future = client.set_parameters([Parameter('jump_distance', value=-1.0)])
    driver.spin_until(future.done, 60, 'set_parameters')
    assert future.result().results[0].successful is False

    # the node still works after all that
    driver.show(image, 'A bgr', encoding='bgr8')
    driver.spin_until(lambda: driver.statuses[-1] == 'tracking', 60,
                      'tracking after the bad inputs')


CONFIG = (
    Path(__file__).resolve().parents[2]
    / 'ros_ws'
    / 'src'
    / 'tp_gmm_nodes'
    / 'config'
    / 'dough_detector.yaml'
)


def test_config_file_holds_every_parameter_with_its_default():
    import yaml

    from tp_gmm_nodes.dough_vision import DoughDetectorConfig
    values = yaml.safe_load(CONFIG.read_text())['dough_detector']['ros__parameters']
    assert values == DoughDetectorConfig().as_mapping()


@pytest.mark.ros
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_node_exits_cleanly_on_signals(processes, sig):
    """Started with the config file (every parameter given, so their types must match)."""
    cmd = node_command('tp_gmm_nodes.dough_detector') + ['--ros-args', '--params-file',
                                                         str(CONFIG)]
    node = processes.start('dough_detector', cmd)
    assert node.wait_for_output('waiting for /camera/image_raw', timeout=120), node.output()
    node.signal(sig)
    assert node.popen.wait(10) == 0, node.output()
    assert 'Traceback' not in node.output()


def test_help_lists_the_parameters():
    out = subprocess.run([sys.executable, '-m', 'tp_gmm_nodes.dough_detector', '--help'],
                         capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0
    for name in ('dough_hsv_low', 'image_timeout', 'dough_thickness', 'smoothing_time_constant',
                 'base_frame'):
        assert name in out.stdout
