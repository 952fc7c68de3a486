"""The reproducer steered at run time over DDS: via-points and keep-out regions on
/reproducer/steer, answers on /reproducer/steering, refusals that leave the movement as it was."""
from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64MultiArray, String
from visualization_msgs.msg import Marker, MarkerArray

from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
from tp_gmm_core.tasks import Dough, task_frames
from tp_gmm_nodes.launching import node_command
from tp_gmm_runtime.messages import arrays_to_pose, decode_impedance, encode_steering

from fault_helpers import small_model
from ros_helpers import LATCHED, Repeater, RosClient, collect_sent, start_reproducer, wait_for

pytestmark = pytest.mark.ros

TOOL = [0.4, 0.0, 0.4]


def _dough_pose(dough):
    return arrays_to_pose([dough.x, dough.y, 0.02], rotation_to_quaternion(yaw_rotation(
        dough.yaw)), 'wam_base')


def _answer(answers, n_before, timeout=60):
    assert wait_for(lambda: len(answers) > n_before, timeout)
    text = answers.last.data
    assert '\n' not in text
    return text


def test_via_points_and_regions_steer_the_movement_or_are_refused(processes, ros_context,
                                                                   tmp_path):
    path = tmp_path / 'model.npz'
    model = small_model(path, seed=3, n_components=6, duration=8.0)
    proc = processes.start('reproducer', node_command('tp_gmm_nodes.reproducer', params={
        'model_path': str(path), 'control_rate': 100.0, 'driver_timeout': 1.0}))
    client = RosClient(ros_context)
    commands = collect_sent(client, '/wam/impedance_command', Float64MultiArray)
    status = collect_sent(client, '/reproducer/status', String, LATCHED)
    answers = collect_sent(client, '/reproducer/steering', String, LATCHED)
    markers = client.collect('/tp_gmm/markers', MarkerArray, LATCHED)
    steer = client.publisher('/reproducer/steer', String)
    dough = Dough(0.7, 0.1, 0.4)
    dough_pub = client.publisher('/dough/pose', PoseStamped)
    driver = Repeater(client.publisher('/wam/tool_pose', PoseStamped),
                      lambda: arrays_to_pose(TOOL, [1, 0, 0, 0], 'wam_base'), 0.01)
    frames = Repeater(dough_pub, lambda: _dough_pose(dough), 0.1)
    A, b = task_frames(dough, 1)
    A, b = A[0], b[0]
    try:
        assert wait_for(lambda: 'model loaded' in status.last.data, 120), proc.output()
        assert wait_for(lambda: steer.get_subscription_count() > 0, 60)

        def send(**kwargs):
            n = len(answers)
            steer.publish(String(data=encode_steering(**kwargs)))
            return _answer(answers, n)

        # Bad ones: one line each, nothing taken.
        text = send(via_points=[{'name': 'v', 'frame': 'table', 'position': [0, 0, 0.1],
                                 'time': 1.0}])
        assert text.startswith("steering refused: 'v': unknown frame 'table'"), text
        text = send(keep_out=[{'name': 'k', 'centre': [float('nan'), 0, 0.3], 'radius': 0.05}])
        assert text.startswith("steering refused: keep-out region 'k'") and 'NaN' in text, text
        text = send(remove=['nothing'])
        assert "nothing named 'nothing' to remove" in text
        n = len(answers)
        steer.publish(String(data='{"via_points": 3'))
        assert _answer(answers, n).startswith('steering refused: not JSON')
        # A region around the tool: taken while idle, then the start is refused with why.
        text = send(keep_out=[{'name': 'around', 'frame': 'wam_base', 'centre': TOOL,
                               'radius': 0.05}])
        assert text == "steering: keep-out 'around' in wam_base", text
        res = start_reproducer(client)
        assert not res.success and "keep-out region 'around'" in res.message, res.message
        assert 'contains the tool' in res.message
        assert send(remove=['around']).endswith('no via-points, no keep-out regions')

        res = start_reproducer(client)
        assert res.success, res.message
        assert wait_for(lambda: len(commands) > 20, 60)
        # During the movement: a region containing the tool now is refused, the movement goes on.
        here = decode_impedance(commands.last).position
        text = send(keep_out=[{'name': 'on me', 'centre': here.tolist(), 'radius': 0.2}])
        assert text.startswith("steering refused: keep-out region 'on me'") and \
            'contains the tool' in text, text
        n = len(commands)
        assert wait_for(lambda: len(commands) > n + 20, 60) and status.last.data == 'moving'
        # A via-point in the dough frame, 6 cm beside the learned path at 5 s: passed.
        reference = model.retriever('lqt').reference
        via = reference.path([5.0], A, b).positions[0] + [0.0, 0.06, 0.0]
        learned = reference.path(np.linspace(0.0, 8.0, 400), A, b).positions
        R, o = A[1, 1:, 1:], b[1, 1:]             # the dough frame
        local = R.T @ (via - o)
        text = send(via_points=[{'name': 'up', 'frame': 'dough', 'position': local.tolist(),
                                 'time': 5.0, 'tolerance': 0.004}])
        assert text == "steering: via-point 'up' in dough", text
        assert wait_for(lambda: any(m.ns == 'tp_gmm_steering' and m.action == Marker.ADD
                                    for m in markers.last.markers), 60)
        assert wait_for(lambda: status.last.data == 'done', 60), status.last.data
        positions = np.array([decode_impedance(m).position for m in list(commands.messages)])
        assert np.linalg.norm(positions - via, axis=1).min() < 0.01
        assert np.linalg.norm(learned - via, axis=1).min() > 0.04     # not on the way anyway
        assert proc.running
    finally:
        driver.stop()
        frames.stop()
        client.close()
    assert processes.stop('reproducer') == 0, proc.output()
