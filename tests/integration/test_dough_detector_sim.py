"""wam_sim + dough_detector as real processes: the detected dough frame against the simulator's
truth.

The simulator renders the scene (robot, pin, dough on the worktop) with PyBullet's tiny
renderer and publishes the camera and ``/dough/ground_truth``; the dough is placed at
several poses over the worktop through ``/wam_sim/dough_command`` and every ``/dough/pose``
is compared with the ground truth of the same stamp (the same camera frame). Then the
simulator is stopped: the detector reports the dough lost and publishes nothing more.
"""
from __future__ import annotations

import importlib.util
import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String

from tp_gmm_core.frames import quaternion_to_rotation, rotation_to_quaternion, yaw_rotation
from tp_gmm_nodes.dough_vision import angle_difference
from tp_gmm_nodes.launching import node_command

from ros_helpers import LATCHED, RosClient, wait_for

pytestmark = [
    pytest.mark.ros, pytest.mark.sim,
    pytest.mark.skipif(importlib.util.find_spec('wam_sim_bridge.wam_sim') is None,
                       reason='the wam_sim node (wam_sim_bridge.wam_sim) is not there yet'),
]

# (x, y, yaw): over the worktop part the simulator's camera sees whole, all kinds of yaw,
# one next to the +-pi/2 fold
POSES = [(0.6, 0.0, 0.0), (0.45, 0.25, 0.6), (0.75, -0.3, -1.2), (0.85, 0.35, math.pi / 2 - 0.03),
         (0.5, -0.4, 1.3), (0.7, 0.1, -0.5)]


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _yaw(msg) -> float:
    q = msg.pose.orientation
    R = quaternion_to_rotation([q.x, q.y, q.z, q.w])
    return math.atan2(R[1, 0], R[0, 0])


def _xyz(msg) -> np.ndarray:
    p = msg.pose.position
    return np.array([p.x, p.y, p.z])


def test_detected_dough_matches_the_simulator(processes, ros_context):
    processes.start('wam_sim', node_command('wam_sim_bridge.wam_sim', params={'real_time': True}))
    processes.start('dough_detector', node_command('tp_gmm_nodes.dough_detector'))
    client = RosClient(ros_context, 'dough_sim_test')
    try:
        detected = client.collect('/dough/pose', PoseStamped)
        truth = client.collect('/dough/ground_truth', PoseStamped)
        status = client.collect('/dough/status', String, LATCHED)
        command = client.publisher('/wam_sim/dough_command', PoseStamped)
        assert wait_for(lambda: len(detected) > 3, 90), (
            f'no /dough/pose from the simulated camera; statuses '
            f'{[m.data for m in status.messages]}'
        )

        errors = []
        for x, y, yaw in POSES:
            msg = PoseStamped()
            msg.header.frame_id = 'wam_base'
            msg.pose.position.x, msg.pose.position.y = x, y
            (
                msg.pose.orientation.x,
                msg.pose.orientation.y,
                msg.pose.orientation.z,
                msg.pose.orientation.w,
            ) = (float(v) for v in rotation_to_quaternion(yaw_rotation(yaw)))
            command.publish(msg)
            # wait for the simulator's truth to move there, then for detections of it
            assert wait_for(
                lambda: truth.last is not None and math.dist(_xyz(truth.last)[:2], (x, y)) < 1e-6,
                60,
            )
            moved_at = _stamp(truth.last)

            def matched():
                by_stamp = {_stamp(m): m for m in list(truth.messages) if _stamp(m) >= moved_at}
                return [(d, by_stamp[_stamp(d)]) for d in list(detected.messages)
                        if _stamp(d) in by_stamp]
            assert wait_for(lambda: len(matched()) >= 5, 60), (
                f'no detection of the dough at {(x, y, yaw)}; statuses '
                f'{[m.data for m in status.messages]}'
            )
            for det, gt in matched():
                assert det.header.frame_id == 'wam_base'
                e_pos = float(np.linalg.norm(_xyz(det) - _xyz(gt)))
                e_ang = angle_difference(_yaw(det), _yaw(gt))
                assert -math.pi / 2 < _yaw(det) <= math.pi / 2 + 1e-9
                errors.append((e_pos, e_ang))
                assert e_pos < 0.005, f'position error {e_pos * 1000:.2f} mm at {(x, y, yaw)}'
                assert e_ang < math.radians(3), (
                    f'angle error {math.degrees(e_ang):.2f} deg at {(x, y, yaw)}'
                )
        assert status.last.data == 'tracking'
        e = np.array(errors)
        print(f'{len(e)} detections at {len(POSES)} poses: position error mean '
              f'{e[:, 0].mean() * 1000:.2f} max {e[:, 0].max() * 1000:.2f} mm, angle error mean '
              f'{math.degrees(e[:, 1].mean()):.2f} max {math.degrees(e[:, 1].max()):.2f} deg')

        # the camera stops (the simulator dies): lost, and no pose afterwards
        assert processes.stop('wam_sim') == 0
        assert wait_for(lambda: status.last.data == 'lost: no camera image for 1 s',
                        60), status.last.data
        n = len(detected)
        time.sleep(1.0)
        assert len(detected) == n
    finally:
        client.close()
    assert processes.stop('dough_detector') == 0
