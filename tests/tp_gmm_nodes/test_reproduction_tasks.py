"""The reproducer's logic for any task (issue 14): configured frames, pose models, refusals.

Plain modules, no DDS: :class:`TaskFrames` for P = 1 and 3 with the fixed frame anywhere,
:func:`check_model` against the model header's task layout, the retrievals
(:func:`make_retriever`) and the controller serving a :class:`~tp_gmm_core.PoseTPGMM` (the
commanded orientation is the retrieved one, or planned from the measured one with 'lqt'),
and the generic products layout.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from tp_gmm_core import TPGMM, PoseTPGMM
from tp_gmm_core import quaternion as quat
from tp_gmm_core.frames import quaternion_to_rotation, rotation_to_quaternion, yaw_rotation
from tp_gmm_core.tasks import (
    Dough,
    PlaceSituation,
    TablePose,
    approach_place_demo,
    dataset_from_demos,
    demonstration_place_situations,
    dough_rolling_demo,
    place_dataset_from_demos,
)
from tp_gmm_nodes.reproduction import (
    MovementController,
    ReproducerConfig,
    TaskFrames,
    ToolOrientation,
    check_model,
    frame_products,
    make_retriever,
    plan_start,
)
from tp_gmm_nodes.task_layout import POSE_DIMS, POSITION_DIMS, FrameSpec, TaskLayout
from tp_gmm_runtime.messages import decode_products, encode_products

PLACE = dict(frame_names=['robot', 'object', 'target'],
             frame_topics=['', '/object/pose', '/target/pose'],
             frame_modes=['start', 'start', 'start'], orientation_frame='', floor_frame='')
"""The three-frame approach-and-place task as the reproducer's parameters."""


def _q(yaw):
    return rotation_to_quaternion(yaw_rotation(yaw))


@pytest.fixture(scope='module')
def place_model():
    rng = np.random.default_rng(3)
    demos = [approach_place_demo(s, rng=rng, rate=10)
             for s in demonstration_place_situations(rng, 5)]
    X, A, b, lengths = place_dataset_from_demos(demos)
    model = PoseTPGMM(8, covariance_type='time_coupled').fit(X, A, b, lengths=lengths)
    layout = TaskLayout(ReproducerConfig(**PLACE).frames, POSE_DIMS)
    model.training_metadata_ = {'task': layout.to_header(), 't_max': 10.0}
    return model


def _place_frames(situation):
    frames = TaskFrames(frames=ReproducerConfig(**PLACE).frames)
    for name, pose in (('object', situation.obj), ('target', situation.target)):
        frames.update(pose.position, pose.quaternion, name)
    return frames


SITUATION = PlaceSituation(TablePose(0.5, 0.25, 0.3), TablePose(0.55, -0.25, -0.4))


# ---------------------------------------------------------------------------- TaskFrames
def test_three_frames_with_the_fixed_frame_not_first_give_the_frames_in_the_configured_order():
    specs = (FrameSpec('cup', '/cup/pose'), FrameSpec('robot', ''), FrameSpec('saucer', '/s'))
    frames = TaskFrames(frames=specs)
    assert not frames.update([0.5, 0.1, 0.05], _q(0.4), 'cup')       # the saucer is missing
    assert not frames.ready and [f.name for f in frames.missing()] == ['saucer']
    assert frames.update([0.6, -0.2, 0.03], _q(-1.0), 'saucer')
    cur = frames.current
    assert cur.A.shape == (3, 4, 4) and cur.names == ('cup', 'robot', 'saucer')
    np.testing.assert_array_equal(cur.A[1], np.eye(4))                   # the fixed frame
    np.testing.assert_array_equal(cur.b[1], np.zeros(4))
    np.testing.assert_allclose(cur.A[0][1:, 1:], yaw_rotation(0.4), atol=1e-12)
    np.testing.assert_allclose(cur.b[2], [0.0, 0.6, -0.2, 0.03])
    assert cur.describe() == 'cup at (0.500, 0.100, 0.050), saucer at (0.600, -0.200, 0.030)'
    # Thresholds per frame: jitter of one frame keeps the products, a move of another not.
    assert not frames.update([0.5004, 0.1, 0.05], _q(0.4), 'cup')
    assert frames.update([0.6, -0.19, 0.03], _q(-1.0), 'saucer') and frames.updates == 2
    with pytest.raises(ValueError, match="'robot' is the fixed base frame"):
        frames.update([0.0, 0.0, 0.0], _q(0.0), 'robot')
    with pytest.raises(ValueError, match='saucer position .* outside the workspace'):
        frames.update([5.0, 0.0, 0.0], _q(0.0), 'saucer')
    np.testing.assert_allclose(frames.current.b[2], [0.0, 0.6, -0.19, 0.03])   # kept


def test_one_frame_fixed_is_ready_at_once_and_one_frame_from_a_topic_after_its_pose():
    fixed = TaskFrames(frames=(FrameSpec('robot', ''),))
    assert fixed.ready and fixed.current.A.shape == (1, 4, 4) and fixed.updates == 1
    with pytest.raises(ValueError, match='every task frame is fixed'):
        fixed.update([0.5, 0, 0], _q(0.0))
    single = TaskFrames(frames=(FrameSpec('fixture', '/fixture/pose'),))
    assert not single.ready
    assert single.update([0.5, 0.0, 0.1], _q(0.2))
    np.testing.assert_allclose(single.current.b, [[0.0, 0.5, 0.0, 0.1]])


# ------------------------------------------------------------------------------ refusals
def _dough_model(frames_header=None, n_frames=2):
    rng = np.random.default_rng(0)
    demos = [dough_rolling_demo(Dough(0.6, y, yaw), rng=rng, duration=3.0, rate=10)
             for y, yaw in [(-0.1, 0.2), (0.1, -0.4), (0.0, 0.9)]]
    X, A, b, lengths = dataset_from_demos(demos)
    model = TPGMM(3).fit(X, A[:, :n_frames], b[:, :n_frames], lengths=lengths)
    if frames_header is not None:
        model.training_metadata_ = {'task': TaskLayout(frames_header, POSITION_DIMS).to_header()}
    return model


def test_a_model_of_other_frames_is_refused_with_the_reason(place_model):
    served = check_model(_dough_model())                       # no task header: the dough task
    assert (served.kind, served.orientation) == ('position', 'frame_axis')
    other = _dough_model((FrameSpec('robot', ''), FrameSpec('bowl', '/bowl/pose')))
    with pytest.raises(ValueError, match=r"trained with frames \['robot', 'bowl'\] but the node "
                                         r"is configured for \['robot', 'dough'\]"):
        check_model(other)
    with pytest.raises(ValueError, match=r"frames \['robot', 'object', 'target'\]"):
        check_model(place_model)                               # the dough configuration
    served = check_model(place_model, ReproducerConfig(**PLACE))
    assert (served.kind, served.orientation, served.layout.n_frames) == ('pose', 'model', 3)
    # A position-only model cannot give the orientation 'model' asks for, nor one from no frame.
    with pytest.raises(ValueError, match="orientation is 'model' but the model does not learn"):
        check_model(_dough_model(), ReproducerConfig(orientation='model'))
    with pytest.raises(ValueError, match='no orientation_frame'):
        check_model(_dough_model(), ReproducerConfig(orientation_frame=''))


@pytest.mark.parametrize('change, match', [
    ({'orientation_frame': 'bowl'}, "orientation_frame must be one of frame_names"),
    ({'floor_frame': 'bowl'}, "floor_frame must be one of frame_names"),
    ({'orientation': 'frame_axis', 'orientation_frame': ''}, 'orientation_frame must name'),
    ({'frame_names': ['robot'], 'frame_topics': ['', '/x'], 'frame_modes': ['start']},
     'one entry per frame'),
])
def test_reproducer_refuses_frame_settings_it_cannot_run_with(change, match):
    with pytest.raises(ValueError, match=match):
        ReproducerConfig(**change)


# ------------------------------------------------------------------------- pose models
def _ticks(ctl, frames, n, dt):
    """``n`` ticks ``dt`` apart from clock time 0, the driver and both frames alive."""
    return [ctl.tick(dt * i, frames=frames, last_tool_pose=dt * i,
                     last_frame_poses={'object': dt * i, 'target': dt * i}) for i in range(n)]


def test_a_pose_model_is_retrieved_per_tick_as_its_reproduce(place_model):
    retrieval = make_retriever(place_model, ReproducerConfig(**PLACE, retrieval='product-gmr'))
    frames = _place_frames(SITUATION)
    assert retrieval.pose and retrieval.method == 'product-gmr'
    assert 'R^3 x S^3' in retrieval.description
    h = 0.005
    # After a move the tick computes the products of the new frame set (frame_products).
    for t0 in (0.5, 0.505, 6.0):              # frames fixed, then moved (products again)
        step = retrieval.step(t0, h, frames.A, frames.b,
                              products=frame_products(retrieval, frames.current))
        ref, ref_cov = place_model.reproduce([t0, t0 + h], frames.A, frames.b)
        np.testing.assert_allclose(step.positions, ref[:, :3], atol=1e-9)
        np.testing.assert_allclose(step.position_covariances[0], ref_cov[0, :3, :3], atol=1e-9)
        assert np.all(quat.angle_between(step.orientations, ref[:, 3:]) < 1e-6)
        np.testing.assert_allclose(step.rotation_covariances[0], ref_cov[0, 3:, 3:], rtol=1e-5,
                                   atol=1e-9)
        turn = quat.log(quat.relative(ref[0, 3:], ref[1, 3:])) / h
        np.testing.assert_allclose(step.angular_velocities[0], turn, atol=1e-6)
        frames.update([0.52, 0.27, 0.03], _q(0.1 + t0), 'object')
    path = retrieval.path([0.0, 5.0], frames.A, frames.b)
    assert path.positions.shape == (2, 3) and path.orientations.shape == (2, 4)


def test_the_commanded_orientation_is_the_retrieved_one_after_the_start_blend(place_model):
    config = ReproducerConfig(**PLACE, control_rate=100.0, start_blend_duration=1.0,
                              retrieval='product-gmr')
    served = check_model(place_model, config)
    tool = ToolOrientation.of(config, served)
    retrieval, frames = make_retriever(place_model, config), _place_frames(SITUATION)
    start_q = quat.multiply(_q(0.5), np.array([1.0, 0.0, 0.0, 0.0]))   # 30 deg off, tool down
    start_p = retrieval.path([0.0], frames.A, frames.b).positions[0] + [0.02, 0.0, 0.0]
    plan = plan_start(retrieval, frames.current, start_p, config, 10.0, orientation=start_q,
                      tool=tool)
    retrieved0 = retrieval.path([0.0], frames.A, frames.b).orientations[0]
    assert plan.angle == pytest.approx(quat.angle_between(retrieved0, start_q), abs=1e-9)
    ctl = MovementController(config, 10.0, 0.0, retrieval, plan, tool)
    ticks = _ticks(ctl, frames, 201, 0.01)
    assert quat.angle_between(ticks[0].command.quaternion, start_q) < 1e-9    # where it is
    expected = retrieval.path([ctl.movement.elapsed], frames.A,
                              frames.b).orientations[0]                       # after the blend
    assert quat.angle_between(ticks[-1].command.quaternion, expected) < 1e-6
    # Two seconds in, the tool approaches the object: the target's axes are far from it.
    axis = ToolOrientation('frame_axis', 2).quaternion(frames.current, None)
    assert quat.angle_between(axis, expected) > math.radians(5)
    assert not any(e.level == 'warning' for tick in ticks for e in tick.events)


def test_lqt_plans_the_pose_from_the_measured_one_within_both_speed_bounds(place_model):
    config = ReproducerConfig(**PLACE, control_rate=100.0, max_angular_speed=1.0)   # binding
    served = check_model(place_model, config)
    tool = ToolOrientation.of(config, served)
    retrieval, frames = make_retriever(place_model, config, duration=10.0), \
        _place_frames(SITUATION)
    reference = retrieval.reference.path(np.linspace(0.0, 10.0, 1001), frames.A, frames.b)
    start_q = quat.multiply(_q(0.5), np.array([1.0, 0.0, 0.0, 0.0]))   # 36 deg off, tool down
    start_p = reference.positions[0] + [0.02, 0.0, 0.0]
    plan = plan_start(retrieval, frames.current, start_p, config, 10.0, orientation=start_q,
                      tool=tool)
    assert plan.planned and plan.blend is None          # planned from there: nothing to blend
    assert plan.angle == pytest.approx(quat.angle_between(reference.orientations[0], start_q))
    assert plan.summary() == 'robot 0.020 m and 36 deg from the retrieved start, planned ' \
                             'from there'
    ctl = MovementController(config, 10.0, 0.0, retrieval, plan, tool)
    ticks = _ticks(ctl, frames, 1001, 0.01)
    q = np.array([tick.command.quaternion for tick in ticks])
    p = np.array([tick.command.position for tick in ticks])
    np.testing.assert_array_equal(p[0], start_p)                       # where the tool is,
    assert quat.angle_between(q[0], start_q) < 1e-9                    # as it is turned
    assert np.max(quat.angle_between(q[1:], q[:-1])) / 0.01 <= 1.0 * (1 + 1e-6)
    assert np.max(np.linalg.norm(np.diff(p, axis=0), axis=1)) / 0.01 <= 0.5 * (1 + 1e-9)
    assert ctl.speed_clips == 0 and ticks[-1].finished == 'done'
    # Then it follows the retrieved pose (measured here: after the first two seconds at most
    # 5.1 deg and 34 mm off), and ends there (0.015 deg, 0.6 mm).
    off = np.degrees(quat.angle_between(q, reference.orientations))
    assert off[200:].max() < 8.0 and off[-1] < 0.1
    away = np.linalg.norm(p - reference.positions, axis=1)
    assert away[200:].max() < 0.05 and away[-1] < 0.002
    assert not any(e.level == 'warning' for tick in ticks for e in tick.events)


def test_each_stale_frame_is_named_and_its_return_reported(place_model):
    config = ReproducerConfig(**PLACE, frame_timeout=1.0)
    retrieval, frames = make_retriever(place_model, config, duration=10.0), \
        _place_frames(SITUATION)
    ctl = MovementController(config, 10.0, 0.0, retrieval, None,
                             ToolOrientation.of(config, check_model(place_model, config)))
    tick = ctl.tick(2.0, frames=frames, last_tool_pose=2.0,
                    last_frame_poses={'object': 1.9, 'target': 0.5})
    assert [e.text for e in tick.events] == ['no target pose for 1.0 s: holding the last '
                                             'valid frames (nothing on /target/pose)']
    back = ctl.tick(2.01, frames=frames, last_tool_pose=2.01,
                    last_frame_poses={'object': 1.9, 'target': 2.0})
    assert [e.text for e in back.events] == ['target frames are updated again']


@pytest.mark.parametrize('method', ['lqt', 'product-gmr'])
def test_no_floor_frame_keeps_the_attractor_above_z_min_only(place_model, method):
    config = ReproducerConfig(**PLACE, z_min=0.2, retrieval=method)
    retrieval, frames = make_retriever(place_model, config, duration=10.0), \
        _place_frames(SITUATION)
    ctl = MovementController(config, 10.0, 0.0, retrieval, None,
                             ToolOrientation.of(config, check_model(place_model, config)))
    ticks = _ticks(ctl, frames, 800, 0.005)
    assert min(t.command.position[2] for t in ticks) == pytest.approx(0.2)   # grasp is lower
    texts = [e.text for t in ticks for e in t.events]
    assert sum('below z_min' in text for text in texts) == 1


# ------------------------------------------------------------------------------ products
def test_pose_products_round_trip_with_their_dims_in_the_header(place_model):
    frames = _place_frames(SITUATION)
    mix = place_model.product(frames.A, frames.b)
    msg = encode_products(mix.weights, mix.means, mix.covariances, frames_stamp=3.5,
                          frames_seq=4, n_frames=3, kind='pose')
    assert [d.label for d in msg.layout.dim] == ['component', 'weight_pose_tangent_cov']
    assert list(msg.data[2:6]) == [8.0, 3.0, 8.0, 1.0]            # K, P, D, kind
    back = decode_products(msg)
    assert (back.n_frames, back.kind, back.frames_seq) == (3, 'pose', 4)
    np.testing.assert_array_equal(back.means, mix.means)
    np.testing.assert_array_equal(back.covariances, mix.covariances)
    np.testing.assert_array_equal(back.weights, mix.weights)
    R = quaternion_to_rotation(back.means[0, 4:])                  # a unit quaternion
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    wrong = encode_products(mix.weights, mix.means, mix.covariances, frames_stamp=3.5,
                            frames_seq=4, n_frames=3, kind='pose')
    wrong.data = list(wrong.data[:5]) + [0.0] + list(wrong.data[6:])   # kind says position
    with pytest.raises(ValueError, match='model_kind 0'):
        decode_products(wrong)
    with pytest.raises(ValueError, match=r'covariances \(8, 8, 8\), got'):
        encode_products(mix.weights, mix.means, mix.covariances, frames_stamp=0.0,
                        frames_seq=1, n_frames=3)                  # pose data as position


@pytest.mark.parametrize('old, new', [('dough_pose_topic', 'frame_topics'),
                                      ('dough_status_topic', 'frame_status_topic'),
                                      ('dough_timeout', 'frame_timeout')])
def test_former_dough_parameter_names_are_refused_with_the_new_one(old, new):
    # rcl ignores an override of an undeclared name: without this, the dough topic a user
    # set by its former name would silently stay /dough/pose.
    from tp_gmm_runtime.config import ParameterError
    with pytest.raises(ParameterError, match=f'^{old} was renamed: {old} -> {new} '):
        ReproducerConfig.from_mapping({old: '/x' if 'topic' in old else 1.0})


@pytest.mark.parametrize('method', ['lqt', 'product-gmr'])
def test_the_products_of_a_frame_set_are_computed_once_for_publishing_ticks_and_paths(
        place_model, monkeypatch, method):
    # The node publishes the products of each new frame set; the control tick and the planned
    # path retrieve from the same frames. A Gauss-Newton product costs ~0.3 ms (K = 12,
    # P = 3): it must run once per frame set, not once per caller.
    frames = _place_frames(SITUATION)
    calls = []
    product = place_model.product
    monkeypatch.setattr(place_model, 'product',
                        lambda *a, **k: calls.append(1) or product(*a, **k))
    config = ReproducerConfig(**PLACE, retrieval=method)
    tick = make_retriever(place_model, config, duration=10.0)       # the controller's
    path = make_retriever(place_model, config)                      # the visualisation's
    ctl = MovementController(config, 10.0, 0.0, tick, None,
                             ToolOrientation.of(config, check_model(place_model, config)))
    published = frame_products(path, frames.current)                # the node publishes them
    commands = [t.command for t in _ticks(ctl, frames, 2, 0.005)]
    shown = path.reference.path([0.0, 0.5], frames.A, frames.b,
                                products=frame_products(path, frames.current))
    ctl.planned_path(np.array([0.0, 0.5]), frames.current)
    assert len(calls) == 1
    # the products of the served retrieval: Eq. 5 with its frame relevance ('lqt': 0.5)
    relevance = getattr(path, 'source', path).frame_relevance
    ref = product(frames.A, frames.b, frame_relevance=relevance)
    np.testing.assert_array_equal(published.means, ref.means)
    if method == 'product-gmr':       # the command is the retrieval of the published products
        np.testing.assert_allclose(commands[0].position, shown.positions[0], atol=1e-12)
    frames.update([0.52, 0.27, 0.03], _q(0.2), 'object')      # a new frame set: new products
    ctl.tick(0.51, frames=frames, last_tool_pose=0.51,
             last_frame_poses={'object': 0.51, 'target': 0.51})
    assert len(calls) == 2


@pytest.mark.parametrize('method', ['lqt', 'product-gmr'])
def test_a_pose_model_commands_the_rotational_stiffness_of_its_rotation_covariance(
        place_model, method):
    config = ReproducerConfig(**PLACE, control_rate=100.0, start_blend_duration=0.0,
                              damping_ratio=0.8, retrieval=method)
    served = check_model(place_model, config)
    frames = _place_frames(SITUATION)
    ctl = MovementController(config, 10.0, 0.0, make_retriever(place_model, config), None,
                             ToolOrientation.of(config, served))
    ticks = [ctl.tick(0.01 * i, frames=frames, last_tool_pose=0.01 * i,
                      last_frame_poses={'object': 0.01 * i, 'target': 0.01 * i})
             for i in range(300)]
    commands = [t.command for t in ticks]
    # the covariance of the model at the commanded time, whatever the path's own shape
    step = make_retriever(place_model, config.replace(retrieval='product-gmr')).step(
        ctl.movement.elapsed, 0.01, frames.A, frames.b)
    R = quaternion_to_rotation(commands[-1].quaternion if method == 'lqt'
                               else step.orientations[0])
    body = config.rotational_stiffness_scale * np.linalg.inv(step.rotation_covariances[0])
    w, U = np.linalg.eigh(body)
    expected = R @ (U * np.clip(w, config.rotational_stiffness_min,
                                config.rotational_stiffness_max)) @ U.T @ R.T
    np.testing.assert_allclose(commands[-1].rotational_stiffness, expected, rtol=1e-6, atol=1e-9)
    assert commands[-1].damping_ratio == 0.8
    # it varies along the movement, unlike the constant of a position-only model
    spread = np.ptp([np.linalg.eigvalsh(c.rotational_stiffness) for c in commands], axis=0)
    assert spread.max() > 1.0
    # the feed-forward angular velocity turns one commanded orientation into the next
    q0, q1 = commands[-2].quaternion, commands[-1].quaternion
    predicted = quat.multiply(quat.exp(commands[-1].angular_velocity * 0.01), q0)
    assert quat.angle_between(predicted, q1) < 1e-6


def test_a_new_frame_set_gives_no_angular_velocity_spike(place_model):
    # Detector noise turns the frames a little at every new pose: the commanded orientation
    # jumps, and a finite difference over it would be a spike of feed-forward angular velocity.
    config = ReproducerConfig(**dict(PLACE, orientation_frame='target'), control_rate=100.0,
                              start_blend_duration=0.0, orientation='frame_axis')
    served = check_model(place_model, config)
    frames = _place_frames(SITUATION)
    tool = ToolOrientation.of(config, served)
    assert tool.source == 'frame_axis'               # the orientation follows the target
    ctl = MovementController(config, 10.0, 0.0, make_retriever(place_model, config), None, tool)
    omegas = []
    for i in range(60):
        if i % 10 == 5:     # the target re-detected 2 degrees turned
            t = SITUATION.target
            frames.update(t.position, _q(t.yaw + math.radians(2.0) * (i // 10 % 2)), 'target')
        tick = ctl.tick(0.01 * i, frames=frames, last_tool_pose=0.01 * i,
                        last_frame_poses={'object': 0.01 * i, 'target': 0.01 * i})
        omegas.append(np.linalg.norm(tick.command.angular_velocity))
    assert max(omegas) < 0.5, max(omegas)        # 2 deg in 10 ms would be 3.5 rad/s


def test_the_place_configuration_sets_the_hand_over_control_weight():
    # One value: the place task's file serves what bench-place, bench-steering and
    # bench-reproducer measure as the place task (HANDOVER_CONTROL_WEIGHT).
    from pathlib import Path

    import yaml

    from tp_gmm_core.retrieval.lqt import DEFAULT_CONTROL_WEIGHT, HANDOVER_CONTROL_WEIGHT
    path = (Path(__file__).resolve().parents[2]
            / 'ros_ws/src/tp_gmm_nodes/config/place/place_task.yaml')
    section = yaml.safe_load(path.read_text())['reproducer']['ros__parameters']
    assert section['lqt_control_weight'] == HANDOVER_CONTROL_WEIGHT != DEFAULT_CONTROL_WEIGHT
    assert ReproducerConfig().lqt_control_weight == DEFAULT_CONTROL_WEIGHT
