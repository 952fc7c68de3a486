"""Bad input: camera images the detector must not turn into a pose.

A real ``dough_detector`` process (real OpenCV) gets rendered camera images from the test,
alternating a good scene (the dough tracked, so a stale or guessed pose would be easy to
emit) with a bad one: a dough partly outside the image at three borders, heavy pixel noise
(sigma 110), pure noise, two doughs touching, two doughs far apart, a dough hidden under a
box, an empty worktop. Checked: no pose carries the stamp of a bad image; each bad scene ends in
``lost: <reason>`` (the expected reason where it is deterministic); every good
scene is tracked again with an accurate pose; the node stays up. ``no dough`` and
``two doughs`` alone are also in ``tests/tp_gmm_nodes/test_dough_detector_node.py``; here
they come right after a tracked dough.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from tp_gmm_core.frames import rotation_to_quaternion
from tp_gmm_core.tasks import Dough
from tp_gmm_nodes.launching import node_command
from tp_gmm_runtime.messages import arrays_to_pose
from tp_gmm_runtime.qos import SENSOR as SENSOR_QOS

from dough_scenes import Box, look_at_camera, render_synthetic
from ros_helpers import LATCHED, RosClient, wait_for

pytestmark = [pytest.mark.faults, pytest.mark.ros]

# 320x240: fits Fast DDS's default 512 KiB shared-memory segment (the tests' transport).
CAMERA = look_at_camera(width=320, height=240)
GOOD = Dough(0.6, 0.05, 0.4)


def _scenes(rng):
    """(label, image, expected reason or None for any) of every bad scene."""
    return [
        ('partly out, side', render_synthetic(CAMERA, Dough(0.6, 0.62, 0.3)),
         'dough partly out of view'),
        ('partly out, top', render_synthetic(CAMERA, Dough(1.05, 0.0, 1.2)),
         'dough partly out of view'),
        ('partly out, corner', render_synthetic(CAMERA, Dough(0.12, -0.62, 0.7)),
         'dough partly out of view'),
        ('heavy noise', render_synthetic(CAMERA, GOOD, rng=rng, noise_std=110), None),
        ('pure noise', rng.integers(0, 256, (CAMERA.height, CAMERA.width, 3), dtype=np.uint8),
         None),
        ('two doughs touching', render_synthetic(CAMERA, [GOOD, Dough(0.6, -0.2, 1.0)]),
         'irregular outline'),
        ('two doughs apart', render_synthetic(CAMERA, [GOOD, Dough(0.35, -0.3, 1.0)]),
         'several doughs in view'),
        ('hidden under a box', render_synthetic(CAMERA, GOOD, boxes=[Box(0.62, 0.05, 0.25, 0.4,
                                                                         (0.18, 0.26, 0.2))]),
                                                                         None),
        ('empty worktop', render_synthetic(CAMERA, []), 'no dough in view'),
    ]


class Camera:
    """Plays the camera driver at 10 Hz: the current image, its camera info, the latched pose."""

    def __init__(self, client):
        self.image_pub = client.publisher('/camera/image_raw', Image, SENSOR_QOS)
        self.info_pub = client.publisher('/camera/camera_info', CameraInfo, SENSOR_QOS)
        self.pose_pub = client.publisher('/camera/pose', PoseStamped, LATCHED)
        self.pose_pub.publish(arrays_to_pose(CAMERA.position,
                                             rotation_to_quaternion(CAMERA.rotation), 'wam_base'))
        self.clock = client.node.get_clock()
        self.image, self.label = None, ''
        self.sent: dict[int, str] = {}           # stamp (ns) -> label of every image sent
        self._running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def show(self, image, label):
        self.image, self.label = image, label

    def _run(self):
        while self._running:
            image, label = self.image, self.label
            if image is not None:
                stamp = self.clock.now().to_msg()
                img = Image()
                img.header.stamp, img.header.frame_id = stamp, 'camera_optical'
                img.height, img.width = image.shape[:2]
                img.encoding, img.step = 'rgb8', 3 * image.shape[1]
                img.data = image.tobytes()
                info = CameraInfo()
                info.header = img.header
                info.height, info.width = CAMERA.height, CAMERA.width
                info.distortion_model, info.d = 'plumb_bob', [0.0] * 5
                info.k = CAMERA.K.reshape(-1).tolist()
                self.sent[stamp.sec * 10**9 + stamp.nanosec] = label
                self.info_pub.publish(info)
                self.image_pub.publish(img)
            time.sleep(0.1)

    def stop(self):
        self._running = False
        self.thread.join(2.0)


def test_the_detector_never_publishes_a_pose_it_is_not_sure_of(processes, ros_context, rng):
    proc = processes.start('dough_detector', node_command('tp_gmm_nodes.dough_detector'))
    client = RosClient(ros_context, 'bad_images_test')
    camera = Camera(client)
    poses = client.collect('/dough/pose', PoseStamped)
    status = client.collect('/dough/status', String, LATCHED)
    good = render_synthetic(CAMERA, GOOD)
    results = []
    try:
        for label, image, reason in _scenes(rng):
            camera.show(good, 'good')
            n = len(poses)
            assert wait_for(
                lambda: (
                    status.last is not None
                    and status.last.data == 'tracking'
                    and len(poses) > n + 2
                ),
                60,
            ), (
                f'not tracking before {label}: '
                f'{[m.data for m in status.messages][-5:]}\n{proc.output()[-2000:]}'
            )
            camera.show(image, label)
            expected = 'lost: ' + (reason or '')
            assert wait_for(lambda: status.last.data.startswith(expected),
                            60), f'{label}: {status.last.data}'
            got = status.last.data
            results.append((label, got))
            if reason is not None:
                assert got == f'lost: {reason}', f'{label}: {got}'
        time.sleep(0.3)
    finally:
        camera.stop()
        client.close()
    labels = [camera.sent.get(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                              '?') for m in list(poses.messages)]
    assert set(labels) == {'good'}, f'poses published for {sorted(set(labels) - {"good"})}'
    for m in list(poses.messages):
        p = m.pose.position
        assert math.dist((p.x, p.y, p.z), GOOD.position) < 0.005
    assert proc.running
    print(f'{len(results)} bad scenes, {len(labels)} poses, all of the good scene:',
          '; '.join(f'{label} -> {got}' for label, got in results))
    assert processes.stop('dough_detector') == 0
