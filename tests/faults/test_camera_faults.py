"""Fault: the camera sees no dough, then stops altogether.

Real ``wam_sim`` (PyBullet scene and camera, 640x480 at 15 Hz, real time), ``dough_detector``
and ``reproducer`` processes. The dough is moved out of the camera's view
(``/wam_sim/dough_command``), then back; later the camera is switched off
(``camera_enabled:=false``, the bridge keeps running), a movement is started, and the camera
comes back. Checked: the detector reports the dough lost with the reason and publishes no pose
stamped after the dough left (no stale pose); the reproducer says it holds the last valid
frames, its products do not change while the dough is lost, and a movement started meanwhile
runs on the last valid frames (every command with the same orientation, that of the last
detected dough) and warns that no dough pose comes.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_msgs.msg import Float64MultiArray, String

from tp_gmm_core.frames import quaternion_to_rotation
from tp_gmm_nodes.launching import node_command
from tp_gmm_nodes.reproduction import tool_orientation
from tp_gmm_runtime.messages import decode_impedance, decode_products

from fault_helpers import dough_pose, start_small_model_reproducer
from ros_helpers import LATCHED, RosClient, start_reproducer, wait_for, wait_sim_time

pytestmark = [pytest.mark.faults, pytest.mark.ros, pytest.mark.sim, pytest.mark.slow]


def _ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _camera(client, enabled: bool) -> None:
    value = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=enabled)
    res = client.call(SetParameters, '/wam_sim/set_parameters',
                      SetParameters.Request(parameters=[Parameter(name='camera_enabled',
                                                                  value=value)]))
    assert res.results[0].successful, res.results[0].reason


def test_dough_lost_gives_no_stale_pose_and_the_reproducer_holds_the_last_frames(processes,
                                                                                 ros_context,
                                                                                 tmp_path):
    sim = processes.start('wam_sim', node_command('wam_sim_bridge.wam_sim',
                                                  params={'real_time': True}))
    detector = processes.start('dough_detector', node_command('tp_gmm_nodes.dough_detector'))
    # Without a start blend every command has the orientation of the last dough frames (with
    # one, the first seconds turn from the measured tool orientation to it).
    rep = start_small_model_reproducer(processes, tmp_path, 3.0, start_blend_duration=0.0)
    client = RosClient(ros_context, 'camera_fault_test')
    try:
        poses = client.collect('/dough/pose', PoseStamped)
        truth = client.collect('/dough/ground_truth', PoseStamped)
        status = client.collect('/dough/status', String, LATCHED)
        products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
        rep_status = client.collect('/reproducer/status', String, LATCHED)
        commands = client.collect('/wam/impedance_command', Float64MultiArray)
        move = client.publisher('/wam_sim/dough_command', PoseStamped)
        assert wait_for(lambda: len(poses) > 3 and len(products) > 0, 90), \
            f'no detection: {[m.data for m in status.messages]}\n{detector.output()}'

        # ---- the dough leaves the camera's view
        seq = decode_products(products.last).frames_seq
        n_poses = len(poses)
        # a command published before wam_sim has matched this new publisher is lost
        assert wait_for(lambda: move.get_subscription_count() > 0, 10)
        move.publish(dough_pose(0.6, 1.3, 0.0))
        # (truth.last is None until the first ground-truth message has arrived)
        assert wait_for(lambda: truth.last is not None
                        and abs(truth.last.pose.position.y - 1.3) < 1e-9, 60)
        left_at = min(_ns(m) for m in list(truth.messages) if abs(m.pose.position.y - 1.3) < 1e-9)
        assert wait_for(lambda: status.last.data == 'lost: no dough in view',
                        60), [m.data for m in status.messages]
        assert rep.wait_for_output("detector reports 'lost: no dough in view': holding the last "
                                   "valid frames", 60), \
            rep.output()
        # 15 more camera frames (1 s of sim time) rendered without the dough: none gives a pose.
        wait_sim_time(truth, 1.0, since=left_at * 1e-9)
        stale = [m for m in list(poses.messages)[n_poses:] if _ns(m) >= left_at]
        assert not stale, f'{len(stale)} poses published for images without the dough'
        assert decode_products(products.last).frames_seq == seq       # the frames were held

        # ---- it comes back elsewhere: tracked again, new products
        move.publish(dough_pose(0.65, 0.1, 0.3))
        assert wait_for(lambda: status.last.data == 'tracking',
                        60), [m.data for m in status.messages]
        assert wait_for(lambda: decode_products(products.last).frames_seq > seq, 60)
        p = poses.last.pose.position
        assert math.dist((p.x, p.y), (0.65, 0.1)) < 0.005

        # ---- the camera stops; a movement started meanwhile runs on the last valid frames
        _camera(client, False)
        assert sim.wait_for_output('camera off', 60), sim.output()
        assert wait_for(lambda: status.last.data == 'lost: no camera image for 1 s',
                        60), [m.data for m in status.messages]
        last_seen = poses.last        # from the last image taken before the camera stopped
        n_poses = len(poses)
        assert rep.wait_for_output("detector reports 'lost: no camera image for 1 s': holding the "
                                   "last valid frames", 60)
        res = start_reproducer(client)
        assert res.success, res.message
        assert rep.wait_for_output('no dough pose for 1.0 s: holding the last valid frames',
                                   60), rep.output()
        assert wait_for(lambda: len(commands) > 50, 60), len(commands)
        assert len(poses) == n_poses, 'a pose was published while the camera was off'
        q = last_seen.pose.orientation
        expected = tool_orientation(quaternion_to_rotation([q.x, q.y, q.z, q.w]))
        cmds = [decode_impedance(m) for m in list(commands.messages)]
        orientations = np.array([c.quaternion for c in cmds])
        # Every command oriented on the last dough detected before the camera stopped. Within
        # 1 deg, not exactly: on a loaded host the detector may still be working through images
        # taken before the camera stopped, and a pose from one of them (the same dough, a
        # slightly different estimate) may land after this test's client last looked.
        angles = 2 * np.arccos(np.minimum(1.0, np.abs(orientations @ expected)))
        assert angles.max() < math.radians(1.0), (
            f'commands not oriented on the last detected dough ({np.degrees(angles.max()):.2f}°)'
        )

        # ---- the camera comes back: tracked again, the reproducer follows again
        _camera(client, True)
        assert wait_for(lambda: status.last.data == 'tracking' and len(poses) > n_poses, 60), \
            [m.data for m in status.messages]
        assert wait_for(lambda: rep_status.last.data == 'done', 60)
        assert sim.running and detector.running and rep.running
    finally:
        client.close()
    for name in ('reproducer', 'dough_detector', 'wam_sim'):
        assert processes.stop(name) == 0, processes.nodes[name].output()
