"""Any task, not only dough: task frames from configured topics, the tool orientation learned
(tp_gmm_nodes.demonstrations and training on bags of the three-frame approach-and-place task)."""

from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import TPGMM, PoseTPGMM, load_model, read_header
from tp_gmm_core import quaternion as quat
from tp_gmm_core.tasks import (
    TablePose,
    approach_place_demo,
    demonstration_place_situations,
    place_dataset_from_demos,
)
from tp_gmm_nodes.bag_io import BagError
from tp_gmm_nodes.demonstrations import DemoOptions, build_dataset, load_demonstration
from tp_gmm_nodes.task_layout import POSE_DIMS, POSITION_DIMS, TaskLayout
from tp_gmm_nodes.training import TrainingConfig, TrainingError, train
from tp_gmm_runtime.config import ParameterError

from place_bags import PLACE_TOPICS, record_place_bag

FRAMES = {'frame_names': ['robot', 'object', 'target'],
          'frame_topics': ['', PLACE_TOPICS['object'], PLACE_TOPICS['target']],
          'frame_modes': ['start', 'start', 'start'], 'tool_pose_topic': PLACE_TOPICS['tool']}
"""The three-frame task as a user configures it."""


@pytest.fixture(scope='module')
def place_demos():
    rng = np.random.default_rng(3)
    return [approach_place_demo(s, rng=rng, duration=6.0, rate=20.0)
            for s in demonstration_place_situations(rng, 6)]


@pytest.fixture(scope='module')
def place_root(tmp_path_factory, place_demos):
    """data_root with bags/ holding the six demonstrations, recorded with their own topics."""
    root = tmp_path_factory.mktemp('place')
    for d in place_demos:
        record_place_bag(root, d)
    return root


def _bags(root):
    return sorted((root / 'bags').iterdir())


def test_three_frames_from_their_own_topics_equal_the_core_dataset(place_root, place_demos):
    opts = DemoOptions(**FRAMES, learn_orientation=True, resample_rate=0)
    demos = [load_demonstration(bag, opts) for bag in _bags(place_root)]
    X, A, b, lengths = build_dataset(demos)
    Xr, Ar, br, lr = place_dataset_from_demos(place_demos)
    assert X.shape == Xr.shape == (6 * 121, 8) and A.shape == (6 * 121, 3, 4, 4)
    np.testing.assert_allclose(X[:, :4], Xr[:, :4], atol=1e-9)
    assert quat.angle_between(X[:, 4:], Xr[:, 4:]).max() < 1e-6
    np.testing.assert_allclose(A, Ar, atol=1e-12)
    np.testing.assert_allclose(b, br, atol=1e-12)
    np.testing.assert_array_equal(lengths, lr)
    # Positions only: the same frames, [t, x, y, z].
    position = load_demonstration(_bags(place_root)[0], opts.replace(learn_orientation=False))
    assert position.q is None and position.data.shape == (121, 4)


def test_orientation_is_continuous_and_resampled_along_the_geodesic(tmp_path, place_demos):
    demo = place_demos[0]
    bag = record_place_bag(tmp_path, demo, flip_every_other=True)
    rec = load_demonstration(bag, DemoOptions(**FRAMES, learn_orientation=True,
                                              resample_rate=0))
    assert np.all(np.einsum('ij,ij->i', rec.q[1:], rec.q[:-1]) > 0)   # no sign alternation
    assert quat.angle_between(rec.q, demo.q).max() < 1e-6
    # 50 Hz from 20 Hz: every 0.1 s both grids meet; in between, on the geodesic.
    fine = load_demonstration(bag, DemoOptions(**FRAMES, learn_orientation=True,
                                               resample_rate=50.0))
    assert quat.angle_between(fine.q[::5], demo.q[::2]).max() < 1e-6
    np.testing.assert_allclose(np.linalg.norm(fine.q, axis=1), 1.0, atol=1e-12)
    between = quat.angle_between(fine.q[1::5], demo.q[0:-1:2]) \
        + quat.angle_between(fine.q[1::5], demo.q[1::2])
    np.testing.assert_allclose(between, quat.angle_between(demo.q[0:-1:2], demo.q[1::2]),
                               atol=1e-9)


def test_a_fixed_frame_need_not_be_first_and_latest_follows_a_moving_frame(tmp_path,
                                                                           place_demos):
    demo = place_demos[1]
    target = demo.situation.target

    def sliding(t):        # the target slides 1 cm per second along x and turns
        return TablePose(target.x + 0.01 * t, target.y, target.yaw + 0.05 * t, target.height)

    bag = record_place_bag(tmp_path, demo, motions={'target': sliding})
    opts = DemoOptions(frame_names=['target', 'robot', 'object'],
                       frame_topics=[PLACE_TOPICS['target'], '', PLACE_TOPICS['object']],
                       frame_modes=['latest', 'start', 'start'],
                       tool_pose_topic=PLACE_TOPICS['tool'], resample_rate=0)
    rec = load_demonstration(bag, opts)
    A, b = rec.frames()
    np.testing.assert_array_equal(A[:, 1], np.broadcast_to(np.eye(4), A[:, 1].shape))
    assert np.all(b[:, 1] == 0)
    np.testing.assert_allclose(A[:, 2], np.broadcast_to(demo.situation.obj.frame()[0],
                                                        A[:, 2].shape), atol=1e-12)
    # 'latest': datapoint i uses the target pose published at or before it (10 Hz).
    latest = np.floor(rec.t * 10.0 + 1e-6) / 10.0
    for i in (0, 37, 64, len(rec.t) - 1):
        A_ref, b_ref = sliding(latest[i]).frame()
        np.testing.assert_allclose(A[i, 0], A_ref, atol=1e-9)
        np.testing.assert_allclose(b[i, 0], b_ref, atol=1e-9)
    assert rec.frame_poses[0].position.shape[0] == 61
    # 'start': one pose, the first.
    start = load_demonstration(bag, opts.replace(frame_modes=['start'] * 3))
    np.testing.assert_allclose(start.frames()[0][:, 0],
                               np.broadcast_to(sliding(0.0).frame()[0], A[:, 0].shape),
                               atol=1e-12)
    assert rec.frame_pose('target', 64)[0] == pytest.approx(sliding(latest[64]).position)
    with pytest.raises(KeyError, match="no task frame 'dough'; frames: target, robot, object"):
        rec.frame_pose('dough')


def test_one_frame_only_the_robot_base(place_root):
    rec = load_demonstration(_bags(place_root)[0], DemoOptions(
        frame_names=['robot'], frame_topics=[''], frame_modes=['start'],
        tool_pose_topic=PLACE_TOPICS['tool']))
    A, b = rec.frames()
    assert A.shape == (rec.n, 1, 4, 4) and np.all(A == np.eye(4)) and np.all(b == 0)


def test_a_bag_missing_a_frame_topic_is_skipped_with_its_reason(tmp_path, place_demos):
    for d in place_demos[:3]:
        record_place_bag(tmp_path, d)
    lacking = record_place_bag(tmp_path, place_demos[3], leave_out=['target'])
    with pytest.raises(BagError, match=r'no topic /target/pose in the bag \(frame target; '
                                       r'topics: /arm/tool_pose, /fixture/pose\)'):
        load_demonstration(lacking, DemoOptions(**FRAMES))
    result = train(TrainingConfig(data_root=str(tmp_path), **FRAMES, n_components=4,
                                  resample_rate=10.0))
    assert result.n_demonstrations == 3 and len(result.skipped) == 1
    line = f'  bags/{lacking.name}: no topic /target/pose in the bag (frame target; topics: '
    assert f'\nskipped 1 bag:\n{line}/arm/tool_pose, /fixture/pose)' in result.message


def test_learn_orientation_trains_a_pose_model_whose_header_has_the_task(place_root,
                                                                         place_demos):
    result = train(TrainingConfig(data_root=str(place_root), **FRAMES, learn_orientation=True,
                                  n_components=6, resample_rate=10.0))
    model = load_model(result.path)
    assert isinstance(model, PoseTPGMM) and model.covariance_type == 'time_coupled'
    assert model.dims == (6, 3, 8) and result.model_type == 'PoseTPGMM'
    header = read_header(result.path)
    assert header['dim_names'] == list(POSE_DIMS)
    training = header['training']
    assert training['task'] == {
        'frames': [{'name': 'robot', 'topic': '', 'mode': 'start'},
                   {'name': 'object', 'topic': '/fixture/pose', 'mode': 'start'},
                   {'name': 'target', 'topic': '/target/pose', 'mode': 'start'}],
        'dims': list(POSE_DIMS)}
    layout = TaskLayout.from_header(training, 8)
    assert layout.learns_orientation and [f.name for f in layout.frames] == FRAMES['frame_names']
    assert training['t_max'] == pytest.approx(6.0) and len(training['durations']) == 6
    lines = result.message.splitlines()
    assert lines[0].startswith('trained PoseTPGMM: K=6, log-likelihood ')
    assert lines[1] == ('frames robot (fixed base), object (/fixture/pose, start), target '
                        '(/target/pose, start); orientation learned ([t, x, y, z, qx, qy, qz, '
                        'qw])')
    # It reproduces a demonstrated situation's nominal motion, orientation included.
    nominal = approach_place_demo(place_demos[2].situation, duration=6.0, rate=20.0,
                                  variability=0.0)
    mean, _ = model.reproduce(nominal.t, *nominal.situation.frames())
    # (K = 6 at 10 Hz here: 31 mm and 1.3 deg; the robot frame alone is off by ~20 deg)
    assert np.linalg.norm(mean[:, :3] - nominal.x, axis=1).mean() < 0.05
    assert np.rad2deg(quat.angle_between(mean[:, 3:], nominal.q)).mean() < 3.0
    # 'full' covariances when asked.
    full = train(TrainingConfig(data_root=str(place_root), **FRAMES, learn_orientation=True,
                                covariance_type='full', n_components=3, resample_rate=5.0,
                                output_path='models/full.npz'))
    assert load_model(full.path).covariance_type == 'full'


def test_a_pose_model_chooses_k_by_cross_validation_of_poses(place_root):
    """Issue 21: no longer BIC (which depends on the resampling rate): each held-out
    demonstration is reproduced from its start pose and scored on positions and
    orientations; both parts are in the log, the answer and the header."""
    lines = []
    result = train(TrainingConfig(data_root=str(place_root), **FRAMES, learn_orientation=True,
                                  k_candidates=[2, 3], resample_rate=5.0), log=lines.append)
    sel = result.selection
    k = result.n_components
    assert sel.criterion == 'cv' and k in (2, 3) and set(sel.orientation_scores) == {2, 3}
    assert sel.cv_scheme == 'leave-one-out' and sel.n_folds == 6
    assert (f'\nK={k} chosen by cv among 2, 3 (leave-one-out pose RMSE {sel.scores[k]:.3f} +- '
            f'{sel.standard_errors[k]:.3f} m: position {sel.position_scores[k]:.3f} m, '
            f'orientation {np.degrees(sel.orientation_scores[k]):.1f} deg x 0.1 m/rad'
            ) in result.message
    assert 'bic' not in result.message
    assert 'choosing K by cv among 2, 3 (reproducing with retrieval lqt)' in lines
    assert sum(line.startswith('cv: K=') and 'pose RMSE' in line and 'orientation' in line
               for line in lines) == 2
    header = read_header(result.path)['fit']['selection']
    assert header['criterion'] == 'cv' and header['orientation_scale'] == 0.1
    assert header['orientation_scores'] == {str(kk): v for kk, v in
                                            sel.orientation_scores.items()}
    # BIC stays available for a pose model.
    bic = train(TrainingConfig(data_root=str(place_root), **FRAMES, learn_orientation=True,
                               k_candidates=[2, 3], resample_rate=5.0, selection_criterion='bic',
                               output_path='models/bic.npz'))
    assert bic.selection.criterion == 'bic' and set(bic.selection.scores) == {2, 3}


def test_a_position_model_header_has_the_task_too(place_root):
    result = train(TrainingConfig(data_root=str(place_root), **FRAMES, n_components=4,
                                  resample_rate=10.0))
    assert isinstance(load_model(result.path), TPGMM)
    task = read_header(result.path)['training']['task']
    assert task['dims'] == list(POSITION_DIMS) and len(task['frames']) == 3
    assert result.message.splitlines()[1].endswith('orientation not learned ([t, x, y, z])')


@pytest.mark.parametrize('model_type', ['GPRTrajectoryModels', 'MultiStreamGMR', 'ParametricGMM'])
def test_the_baselines_refuse_learn_orientation_at_once(tmp_path, model_type):
    with pytest.raises(TrainingError) as info:    # before the (missing) bag folder is looked at
        train(TrainingConfig(data_root=str(tmp_path), bag_dir='missing', model_type=model_type,
                             learn_orientation=True))
    assert str(info.value) == (f'learn_orientation works with model_type TPGMM only (a '
                               f'PoseTPGMM); {model_type} learns positions only: set '
                               'learn_orientation:=false or model_type:=TPGMM')


@pytest.mark.parametrize('values, match', [
    ({'frame_names': ['robot'], 'frame_topics': ['', '/a/pose']},
     r'frame_names \(1\), frame_topics \(2\) and frame_modes \(2\) must have one entry per'),
    ({'frame_names': [], 'frame_topics': [], 'frame_modes': []},
     'frame_names must name at least one task frame'),
    ({'frame_names': ['robot', 'robot'], 'frame_topics': ['', '/a/pose']},
     'frame_names must not repeat robot'),
    ({'frame_names': ['a', 'b'], 'frame_topics': ['/a/pose', '/a/pose']},
     'frame_topics must not repeat /a/pose'),
    ({'frame_topics': ['', 'dough/pose']}, "frame_topics entry 1 'dough/pose' must be an "
                                           'absolute topic name'),
    ({'frame_modes': ['start', 'median']}, "frame_modes entry 1 'median' must be one of"),
    ({'frame_names': ['robot', '2nd']}, "frame_names entry 1 '2nd' must be an identifier"),
    ({'frame_topics': ['', '/wam/tool_pose']}, 'frame_topics must not include tool_pose_topic '
                                               '/wam/tool_pose'),
    ({'frame_pose_type': 'Odometry'}, 'frame_pose_type pose type .* is not supported'),
    ({'covariance_type': 'diag'}, "covariance_type must be 'time_coupled' or 'full'"),
])
def test_bad_frame_lists_are_refused_in_one_line(values, match):
    with pytest.raises(ParameterError, match=match) as info:
        TrainingConfig.from_mapping(values)
    assert '\n' not in str(info.value) and isinstance(info.value, TrainingError)
    assert info.value.name in values


@pytest.mark.parametrize('old, new', [('dough_pose_topic', 'frame_topics'),
                                      ('dough_frame', 'frame_modes'),
                                      ('dough_pose_type', 'frame_pose_type')])
def test_former_parameter_names_are_refused_with_the_new_ones(old, new):
    with pytest.raises(ParameterError) as info:
        TrainingConfig.from_mapping({old: 'x', 'n_components': 3})
    assert str(info.value) == f'{old} was renamed: {old} -> {new} (see --help)'
    assert info.value.name == old


def test_the_defaults_are_the_dough_task():
    config = TrainingConfig()
    assert [f.describe() for f in config.frames] == ['robot (fixed base)',
                                                     'dough (/dough/pose, start)']
    assert config.layout == TaskLayout(config.frames, POSITION_DIMS)
    assert config.frame_pose_type == config.pose_type and not config.learn_orientation
