"""The wam_sim node in the place scene, a real process over DDS: the frames published as
trackers would (remappable), the fixture and target commands, the teacher grasping and
placing the object, reset, and the dough parameters refused."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_msgs.msg import String
from std_srvs.srv import Trigger

from tp_gmm_core import quaternion as quat
from tp_gmm_nodes.launching import node_command
from tp_gmm_runtime.messages import arrays_to_pose, pose_to_arrays

from ros_helpers import LATCHED, RELIABLE, RosClient, sim_time, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.sim]

FIXTURE = (0.45, 0.28, 0.5)
TARGET = (0.55, -0.22, -0.6)


def yaw_pose(x, y, yaw):
    return arrays_to_pose([x, y, 0.0], [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)],
                          'arm_base')


def planar(msg):
    p, q = pose_to_arrays(msg)
    return np.array([p[0], p[1], p[2], 2 * math.atan2(q[2], q[3])])


def test_place_scene_frames_teach_and_reset(processes, ros_context):
    client = RosClient(ros_context, 'wam_sim_place_test')
    try:
        _frames_teach_and_reset(processes, client)
    finally:
        client.close()


def _frames_teach_and_reset(processes, client):
    # Topics remapped as the worked example's configuration names them.
    proc = processes.start('wam_sim', node_command('wam_sim_bridge.wam_sim', params={
        'scene': 'place', 'camera_enabled': False, 'real_time': False, 'frame_id': 'arm_base',
        'fixture_pose': list(FIXTURE), 'target_pose': list(TARGET), 'teach_duration': 10.0,
        'teach_seed': 2}, remaps={'/fixture/pose': '/arm_test/fixture', '/wam/tool_pose':
                                  '/arm_test/tool_pose'}))
    assert proc.wait_for_output('wam_sim ready', timeout=120.0), proc.output()
    assert 'place scene: fixture at (0.450, 0.280)' in proc.output()
    fixture, target, truth, tool = (client.collect(topic, PoseStamped, RELIABLE) for topic in (
        '/arm_test/fixture', '/target/pose', '/object/ground_truth', '/arm_test/tool_pose'))
    gripper = client.collect('/wam_sim/gripper', String, LATCHED)
    assert wait_for(lambda: len(fixture) > 20 and len(target) > 20 and len(tool) > 10, 60.0)
    assert gripper.last.data == 'open'

    # The frames as trackers would publish them: stamped like the tool, at the camera rate.
    msg = fixture.last
    assert msg.header.frame_id == 'arm_base'
    assert planar(msg) == pytest.approx([*FIXTURE[:2], 0.03, FIXTURE[2]], abs=1e-6)
    assert planar(target.last) == pytest.approx([*TARGET[:2], 0.03, TARGET[2]], abs=1e-6)
    with fixture.lock:
        stamps = np.array([sim_time(m) for m in fixture.messages])
    assert 1.0 / np.median(np.diff(stamps)) == pytest.approx(15.0, rel=0.02)
    assert planar(truth.last)[:2] == pytest.approx(FIXTURE[:2], abs=1e-3)

    # The fixture command moves the fixture and the object standing in it.
    pub = client.publisher('/wam_sim/fixture_command', PoseStamped)
    assert wait_for(lambda: pub.get_subscription_count() > 0, 60.0)
    pub.publish(yaw_pose(0.47, 0.24, 0.2))
    assert wait_for(lambda: planar(fixture.last)[0] == pytest.approx(0.47, abs=1e-6), 60.0)
    assert wait_for(lambda: planar(truth.last)[:2] == pytest.approx([0.47, 0.24], abs=1e-3), 60)

    # The teacher demonstrates: the gripper holds the object, then sets it on the target.
    n_gripper = len(gripper)
    answer = client.call(Trigger, '/wam_sim/teach', timeout=180.0)
    assert answer.success, answer.message
    assert wait_for(lambda: [m.data for m in gripper.messages[n_gripper:]] == ['holding', 'open'],
                    60.0), [m.data for m in gripper.messages]
    end = sim_time(truth.last)
    assert wait_for(lambda: sim_time(truth.last) > end + 0.5, 60.0)     # the object settled
    placed = planar(truth.last)
    nominal = [TARGET[0], TARGET[1], 0.03 + 0.03]
    print(f'teach: {answer.message}; object at {np.round(placed, 4).tolist()}, '
          f'{1e3 * np.linalg.norm(placed[:3] - nominal):.1f} mm from the nominal placement')
    assert np.linalg.norm(placed[:3] - nominal) < 0.02
    q = pose_to_arrays(truth.last)[1]
    target_q = [0.0, 0.0, math.sin(TARGET[2] / 2), math.cos(TARGET[2] / 2)]
    assert np.degrees(quat.angle_between(q, target_q)) < 6.0
    assert 'grasped the object' in proc.output() and 'released the object' in proc.output()

    # Reset: robot home, the object back in the fixture.
    answer = client.call(Trigger, '/wam_sim/reset', timeout=60.0)
    assert answer.success and 'object in the fixture' in answer.message
    assert wait_for(lambda: planar(truth.last)[:2] == pytest.approx([0.47, 0.24], abs=1e-3), 60)

    # No dough here: its parameters are refused with the reason.
    request = SetParameters.Request(parameters=[Parameter(name='dough_x', value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=0.5))])
    result = client.call(SetParameters, '/wam_sim/set_parameters', request, timeout=60.0)
    assert not result.results[0].successful
    assert 'no dough' in result.results[0].reason
