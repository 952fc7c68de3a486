"""The live view as a real process beside a real reproducer: what a Foxglove client receives
over the WebSocket is what the core computes, and the mcap it writes holds the same scene."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
from tp_gmm_core.tasks import Dough, task_frames
from tp_gmm_nodes import foxglove_client
from tp_gmm_nodes.launching import node_command
from tp_gmm_nodes.live_scene import LiveViewConfig, parse_serving_url
from tp_gmm_nodes.scene import CHANNELS
from tp_gmm_runtime.messages import arrays_to_pose, decode_impedance

from fault_helpers import served_products, small_model
from ros_helpers import LATCHED, Repeater, RosClient, start_reproducer, wait_for

pytestmark = pytest.mark.ros

TOPIC = {key: spec.topic for key, spec in CHANNELS.items()}
DOUGH = Dough(0.6, 0.05, 0.4)


def _principal(covariance):
    values, vectors = np.linalg.eigh(covariance)
    return values, vectors


def _axes_of(pose):
    """Rotation matrix (columns: the ellipsoid's axes) of a decoded protobuf Pose."""
    from tp_gmm_core.frames import quaternion_to_rotation
    q = pose.orientation
    return quaternion_to_rotation([q.x, q.y, q.z, q.w])


def _start(processes, tmp_path):
    path = tmp_path / 'model.npz'
    model = small_model(path, seed=3, n_components=6, duration=4.0)
    processes.start('reproducer', node_command('tp_gmm_nodes.reproducer', params={
        'model_path': str(path), 'control_rate': 100.0, 'duration': 4.0}))
    view = processes.start('live_view', node_command('tp_gmm_nodes.live_view', params={
        'port': 0, 'data_root': str(tmp_path), 'mcap_path': 'scene.mcap', 'rate': 20.0,
        'niceness': 0}))
    assert view.wait_for_output('live view: serving on ', 60), view.output()
    return model, view, parse_serving_url(view.output())


def _has_all(received, keys):
    return all(TOPIC[k] in received for k in keys)


def test_a_client_receives_the_products_frames_attractor_and_arm_as_computed(
        processes, ros_context, tmp_path):
    model, view, url = _start(processes, tmp_path)
    client = RosClient(ros_context)
    commands = client.collect('/wam/impedance_command', Float64MultiArray)
    status = client.collect('/reproducer/status', String, LATCHED)
    products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
    dough = client.publisher('/dough/pose', PoseStamped)
    q_dough = rotation_to_quaternion(yaw_rotation(DOUGH.yaw))
    joints_pub = client.publisher('/wam/joint_states', JointState)
    q_arm = [0.1, 0.5, -0.2, 1.2, 0.3, -0.4, 0.2]

    def joints():
        msg = JointState(name=[f'wam_j{i + 1}' for i in range(7)], position=q_arm)
        msg.header.frame_id = 'wam_base'
        return msg

    repeaters = [
        Repeater(dough, lambda: arrays_to_pose([DOUGH.x, DOUGH.y, 0.02], q_dough, 'wam_base'),
                 0.1),
        Repeater(client.publisher('/wam/tool_pose', PoseStamped),
                 lambda: arrays_to_pose([0.45, 0.0, 0.35], [1, 0, 0, 0], 'wam_base',
                                        client.node.get_clock().now().to_msg()), 0.01),
        Repeater(joints_pub, joints, 0.05)]
    try:
        assert wait_for(lambda: status.last is not None and 'model loaded' in status.last.data,
                        60)
        # a start needs the dough: wait for the products of its first pose
        assert wait_for(lambda: len(products) > 0, 60)
        res = start_reproducer(client)
        assert res.success, res.message
        wanted = ['gaussians', 'frames', 'transforms', 'attractor', 'robot', 'tracking', 'path',
                  'tool_path']
        received = foxglove_client.collect(url, seconds=90,
                                           until=lambda r: _has_all(r, wanted))
        assert _has_all(received, wanted), sorted(received)
        A, b = task_frames(DOUGH, 1)
        expected = served_products(model, A[0], b[0])
        _check_gaussians(received[TOPIC['gaussians']][-1].message, expected)
        _check_frames(received[TOPIC['transforms']][-1].message)
        _check_attractor(received[TOPIC['attractor']], [decode_impedance(m)
                                                          for m in list(commands.messages)])
        robot = received[TOPIC['robot']][-1].message.entities[0]
        assert len(robot.cylinders) + len(robot.spheres) == 13      # every visual of the URDF
        track = [m.message for m in received[TOPIC['tracking']]]
        assert any('position_error_m' in t and t['movement'] == 1 for t in track)
        assert all(300 - 1e-6 <= t['stiffness_min_n_per_m'] <= t['stiffness_max_n_per_m']
                   <= 2000 + 1e-6 for t in track)
    finally:
        for r in repeaters:
            r.stop()
        client.close()
    assert processes.stop('live_view') == 0, view.output()
    assert 'inputs dropped before being drawn' in view.output()
    _check_mcap(tmp_path / 'scene.mcap')


def _check_gaussians(update, expected):
    """Ellipsoid centres are the products' means, their axes the covariances' eigenvectors and
    their diameters two standard deviations (n_std 1)."""
    spheres = update.entities[0].spheres
    assert len(spheres) == len(expected.weights)
    for s, mean, cov in zip(spheres, expected.means, expected.covariances):
        centre = [s.pose.position.x, s.pose.position.y, s.pose.position.z]
        np.testing.assert_allclose(centre, mean[1:4], atol=1e-9)
        values, vectors = _principal(cov[1:4, 1:4])
        axes = _axes_of(s.pose)
        # each drawn axis is an eigenvector (up to its sign)
        np.testing.assert_allclose(np.abs(np.sum(axes * vectors, axis=0)), 1.0, atol=1e-6)
        np.testing.assert_allclose([s.size.x, s.size.y, s.size.z], 2 * np.sqrt(values),
                                   rtol=1e-6)


def _check_frames(transforms):
    by_child = {t.child_frame_id: t for t in transforms.transforms}
    assert set(by_child) == {'tp_gmm/robot', 'tp_gmm/dough'}
    d = by_child['tp_gmm/dough']
    np.testing.assert_allclose([d.translation.x, d.translation.y, d.translation.z],
                               [DOUGH.x, DOUGH.y, 0.02], atol=1e-9)
    yaw = 2 * math.atan2(d.rotation.z, d.rotation.w)
    assert abs(math.remainder(yaw - DOUGH.yaw, 2 * math.pi)) < 1e-6


def _check_attractor(updates, commands):
    """The attractor is at a commanded position; its ellipsoid's axes are the eigenvectors of
    that command's stiffness, diameters proportional to its eigenvalues."""
    assert commands
    entity = updates[-1].message.entities[0]
    centre, ellipsoid = entity.spheres
    at = np.array([centre.pose.position.x, centre.pose.position.y, centre.pose.position.z])
    match = min(commands, key=lambda c: np.linalg.norm(c.position - at))
    assert np.linalg.norm(match.position - at) < 1e-9
    values, vectors = np.linalg.eigh(match.stiffness)
    np.testing.assert_allclose(np.abs(np.sum(_axes_of(ellipsoid.pose) * vectors, axis=0)), 1.0,
                               atol=1e-6)
    np.testing.assert_allclose([ellipsoid.size.x, ellipsoid.size.y, ellipsoid.size.z],
                               LiveViewConfig().stiffness_scale * values, rtol=1e-6)


def _check_mcap(path):
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts
        by_topic = {summary.channels[cid].topic: n for cid, n in counts.items()}
    for key in ('gaussians', 'attractor', 'robot', 'path', 'frames'):
        schema = channels[TOPIC[key]]
        assert schema.name == 'foxglove.SceneUpdate' and schema.encoding == 'protobuf'
        assert by_topic[TOPIC[key]] > 0, key
    assert channels[TOPIC['transforms']].name == 'foxglove.FrameTransforms'
    assert channels[TOPIC['tracking']].encoding == 'jsonschema'


def test_an_mcap_path_outside_the_data_root_is_refused_at_start_up(processes, tmp_path):
    view = processes.start('live_view', node_command('tp_gmm_nodes.live_view', params={
        'port': 0, 'data_root': str(tmp_path / 'root'), 'mcap_path': str(tmp_path / 'x.mcap'),
        'niceness': 0}))
    assert view.popen.wait(60) == 2, view.output()
    assert 'invalid parameters: mcap_path' in view.output()
    assert 'Traceback' not in view.output()
