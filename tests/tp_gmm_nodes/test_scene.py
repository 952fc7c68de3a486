"""The live view's scene without ROS: the builders' messages decoded (protobuf, with the schema
each message type carries) equal what the core computes; the inbox, the movement clock, the
URDF's kinematics and the layout file."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tp_gmm_core.tasks import Dough, task_frames
from tp_gmm_nodes import scene
from tp_gmm_nodes.foxglove_client import protobuf_class
from tp_gmm_nodes.live_scene import (
    Inbox,
    LiveViewConfig,
    SceneState,
    app_url,
    parse_serving_url,
    serving_line,
)
from tp_gmm_nodes.urdf_model import RobotModel, find_wam_urdf
from tp_gmm_runtime.messages import encode_impedance, encode_products

from fault_helpers import small_model

REPO = Path(__file__).resolve().parents[2]


def decoded(message):
    """A Foxglove SDK message as a client decodes it: its bytes with its own schema."""
    schema = type(message).get_schema()
    assert schema.encoding == 'protobuf'
    return protobuf_class(schema.name, schema.data).FromString(message.encode())


def rotation_of(q):
    from tp_gmm_core.frames import quaternion_to_rotation
    return quaternion_to_rotation([q.x, q.y, q.z, q.w])


@pytest.fixture(scope='module')
def products(tmp_path_factory):
    model = small_model(tmp_path_factory.mktemp('m') / 'model.npz', n_components=6,
                        duration=4.0)
    A, b = task_frames(Dough(0.6, 0.05, 0.4), 1)
    return model, model.product(A[0], b[0])


def test_ellipsoids_are_the_products_means_and_covariance_axes(products):
    _, mix = products
    h = scene.activations(mix.weights, mix.means, mix.covariances, 1.5)
    entity = decoded(scene.gaussian_ellipsoids(mix.means[:, 1:4], mix.covariances[:, 1:4, 1:4],
                                               h, frame_id='wam_base', stamp=12.5, n_std=1.0))
    assert entity.frame_id == 'wam_base' and entity.id == 'gaussians'
    assert entity.timestamp.seconds == 12 and entity.timestamp.nanos == 500_000_000
    assert len(entity.spheres) == len(mix.weights)
    for s, mean, cov in zip(entity.spheres, mix.means, mix.covariances):
        centre = [s.pose.position.x, s.pose.position.y, s.pose.position.z]
        np.testing.assert_allclose(centre, mean[1:4], atol=1e-12)
        values, vectors = np.linalg.eigh(cov[1:4, 1:4])
        R = rotation_of(s.pose.orientation)
        np.testing.assert_allclose(np.abs(np.sum(R * vectors, axis=0)), 1.0, atol=1e-9)
        np.testing.assert_allclose([s.size.x, s.size.y, s.size.z], 2 * np.sqrt(values),
                                   rtol=1e-9)
        # R diag(sigma^2) R^T gives the covariance back: one sigma, right-handed axes
        np.testing.assert_allclose(R @ np.diag(values) @ R.T, cov[1:4, 1:4], atol=1e-12)
    # the most active component is drawn the most opaque
    alphas = [s.color.a for s in entity.spheres]
    assert int(np.argmax(alphas)) == int(np.argmax(h))


def test_activations_are_the_gmr_responsibilities(products):
    _, mix = products
    t = 2.0
    mu, var = mix.means[:, 0], mix.covariances[:, 0, 0]
    dens = mix.weights * np.exp(-0.5 * (t - mu) ** 2 / var) / np.sqrt(2 * np.pi * var)
    np.testing.assert_allclose(scene.activations(mix.weights, mix.means, mix.covariances, t),
                               dens / dens.sum(), rtol=1e-9)
    np.testing.assert_array_equal(scene.activations(mix.weights, mix.means, mix.covariances,
                                                    None), mix.weights)


def test_stiffness_ellipsoid_path_and_tracking():
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    K = Q @ np.diag([300.0, 800.0, 2000.0]) @ Q.T
    entity = decoded(scene.attractor_entity([0.5, 0.1, 0.2], K, frame_id='wam_base', stamp=1.0,
                                            scale=1e-4))
    centre, ellipsoid = entity.spheres
    assert [centre.pose.position.x, centre.pose.position.y] == [0.5, 0.1]
    np.testing.assert_allclose([ellipsoid.size.x, ellipsoid.size.y, ellipsoid.size.z],
                               [0.03, 0.08, 0.2], rtol=1e-9)
    R = rotation_of(ellipsoid.pose.orientation)
    np.testing.assert_allclose(R @ np.diag([300.0, 800.0, 2000.0]) @ R.T, K, atol=1e-8)

    pts = np.column_stack([np.linspace(0, 1, 11), np.zeros(11), np.zeros(11)])
    lines = decoded(scene.path_lines(pts, 4, frame_id='wam_base', stamp=0.0)).lines
    behind, ahead = lines
    assert len(behind.points) == 5 and len(ahead.points) == 7       # they share point 4
    assert ahead.points[0].x == pytest.approx(0.4) and behind.color.a < ahead.color.a
    assert len(decoded(scene.path_lines(pts, None, frame_id='b', stamp=0.0)).lines) == 1

    half = [0.0, 0.0, math.sin(math.radians(5)), math.cos(math.radians(5))]   # 10 deg about z
    rec = scene.tracking_record([0.5, 0.1, 0.2], [0, 0, 0, 1], K, [0.5, 0.13, 0.16], half,
                                t=1.25, movement=3)
    assert rec['position_error_m'] == pytest.approx(0.05)
    assert rec['orientation_error_deg'] == pytest.approx(10.0)
    assert (rec['stiffness_min_n_per_m'], rec['stiffness_max_n_per_m']) == \
        (pytest.approx(300.0), pytest.approx(2000.0))
    assert set(rec) <= set(scene.TRACKING_SCHEMA['properties'])


def test_the_inbox_keeps_the_newest_bounded_and_counts_what_it_dropped():
    inbox = Inbox(samples=3, sample_period=0.5)
    for i in range(5):
        inbox.put('tool', i)
    for i in range(10):
        inbox.put_sample(0.25 * i, (float(i), 0.0, 0.0))    # kept: every other one
    slots, status, samples = inbox.take()
    assert slots == {'tool': 4}
    assert inbox.counts()['dropped'] == {'tool': 4, 'tool_samples': 2}
    np.testing.assert_allclose(samples[:, 1], [4.0, 6.0, 8.0])
    assert inbox.take()[0] == {}


def _state(tmp_path, products):
    model, mix = products
    state = SceneState(LiveViewConfig(duration=4.0), demonstrations=lambda m, r: ([], 'none'))
    msg = encode_products(mix.weights, mix.means, mix.covariances, frames_stamp=1.0,
                          frames_seq=1, n_frames=2)
    return state, msg


def test_the_scene_sends_what_changed_and_follows_the_movement_clock(tmp_path, products):
    state, msg = _state(tmp_path, products)
    out, events = state.update({'products': msg}, [], np.zeros((0, 4)), 100.0)
    assert 'gaussians' in {k for k, _ in out} and events
    out, _ = state.update({}, [], np.zeros((0, 4)), 100.5)
    assert out == []                               # nothing new, no movement: nothing sent
    out, _ = state.update({}, [], np.zeros((0, 4)), 102.6)
    assert 'gaussians' in {k for k, _ in out}      # the periodic refresh (late clients)
    state.update({}, ['moving'], np.zeros((0, 4)), 110.0)
    assert state.movement_time(111.0) == pytest.approx(1.0) and state.movement.count == 1
    state.update({}, ['paused: robot driver silent'], np.zeros((0, 4)), 111.5)
    assert state.movement_time(130.0) == pytest.approx(1.5)          # time stands
    state.update({}, ['moving'], np.zeros((0, 4)), 130.0)
    assert state.movement_time(131.0) == pytest.approx(2.5) and state.movement.count == 1
    state.update({}, ['done', 'moving'], np.zeros((0, 4)), 140.0)
    assert state.movement.count == 2 and state.movement_time(140.5) == pytest.approx(0.5)
    cmd = encode_impedance([0.5, 0.0, 0.2], [0, 0, 0, 1], np.eye(3) * 500.0)
    rows = np.array([[140.0, 0.5, 0.0, 0.2], [140.1, 0.51, 0.0, 0.2]])
    out, _ = state.update({'command': cmd}, [], rows, 141.0)
    sent = dict(out)
    assert set(sent) == {'attractor', 'tracking', 'tool_path', 'gaussians'}   # no path yet
    assert sent['tracking']['movement'] == 2 and sent['tracking']['t'] == pytest.approx(1.0)


def test_a_bad_message_is_said_and_the_scene_keeps_the_last(tmp_path, products):
    state, msg = _state(tmp_path, products)
    state.update({'products': msg}, [], np.zeros((0, 4)), 1.0)
    broken = encode_products(*[np.asarray(v) for v in (products[1].weights, products[1].means,
                                                        products[1].covariances)],
                             frames_stamp=2.0, frames_seq=2, n_frames=2)
    broken.data = list(broken.data)[:-3]
    _, events = state.update({'products': broken}, [], np.zeros((0, 4)), 2.0)
    assert any(level == 'warning' and 'products' in text for level, text in events)
    assert state.products.frames_stamp == 1.0


def test_the_urdf_places_the_tool_where_the_wam_kinematics_does():
    from wam_sim_bridge.kinematics import forward_kinematics
    robot = RobotModel.from_urdf(find_wam_urdf().read_text())
    assert robot.root == 'wam_base' and robot.movable == [f'wam_j{i}' for i in range(1, 8)]
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, 7)
        poses = robot.link_poses({f'wam_j{i + 1}': v for i, v in enumerate(q)})
        np.testing.assert_allclose(poses['wam_tool'], forward_kinematics(q), atol=1e-8)
    assert len(robot.primitives({})) == 13
    with pytest.raises(ValueError, match='not well-formed'):
        RobotModel.from_urdf('<robot>')
    with pytest.raises(ValueError, match='type'):
        RobotModel.from_urdf('<robot><link name="a"/><link name="b"/><joint name="j" '
                             'type="floating"><parent link="a"/><child link="b"/></joint></robot>')


def test_the_serving_line_names_the_address_and_the_app_url():
    line = serving_line('0.0.0.0', 8766)
    assert parse_serving_url(f'[INFO] [live_view]: {line}') == 'ws://127.0.0.1:8766'
    assert app_url('127.0.0.1', 8765) == ('https://app.foxglove.dev/?ds=foxglove-websocket&'
                                          'ds.url=ws%3A%2F%2F127.0.0.1%3A8765')


def _layout_paths(layout):
    for panel, config in layout['configById'].items():
        for series in config.get('paths', []):
            yield panel, series['value']


def test_the_layout_shows_the_view_and_the_recorded_bags():
    """Every topic the layout draws or plots is a channel of the view or a topic of the
    recorded demonstration bags (the shipped ones, and the place task's), and every plotted
    field exists in that topic's message."""
    from tp_gmm_nodes.bag_io import find_bags, read_bag
    layout = json.loads((REPO / 'docs' / 'foxglove_layout.json').read_text())
    bags, _ = find_bags(REPO / 'bags' / 'sample')
    recorded = set()
    for bag in bags:
        recorded |= set(read_bag(bag).summary.topics)
    place = {'/arm/tool_pose', '/fixture/pose', '/target/pose'}    # config/place/place_task.yaml
    view = {spec.topic for spec in scene.CHANNELS.values()}
    shown = set(layout['configById']['3D!tp_gmm']['topics'])
    assert shown <= view | recorded | place
    assert {'/tp_gmm_view/gaussians', '/tp_gmm_view/robot', '/wam/tool_pose',
            '/dough/pose'} <= shown
    poses = {scene.CHANNELS['tool_pose'].topic, '/wam/tool_pose', '/arm/tool_pose'}
    plotted = set()
    for panel, value in _layout_paths(layout):
        topic, _, fields = value.partition('.')
        plotted.add(topic)
        if topic == scene.CHANNELS['tracking'].topic:
            assert fields in scene.TRACKING_SCHEMA['properties'], (panel, value)
        else:
            assert topic in poses and fields.startswith('pose.position.'), (panel, value)
    assert scene.CHANNELS['tracking'].topic in plotted and '/wam/tool_pose' in plotted
    tree = json.dumps(layout['layout'])
    assert all(f'"{panel}"' in tree for panel in layout['configById'])
