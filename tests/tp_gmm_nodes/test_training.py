"""Offline training (tp_gmm_nodes.training) from real bags: success, the four model types, bad
input."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from ruamel.yaml import YAML

from tp_gmm_core import load_model, read_header
from tp_gmm_nodes.training import (
    MODEL_TYPES,
    TrainingCancelled,
    TrainingConfig,
    TrainingError,
    train,
)

from rosbag2_record import cell_share, record_all_extras
from synthetic_bags import make_demos, write_demo_bag

CONFIG_DIR = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src' / 'tp_gmm_nodes' / 'config'


@pytest.fixture(scope='module')
def demos():
    return make_demos(4, seed=5, duration=4.0, rate=100.0)


@pytest.fixture
def root(tmp_path, demos):
    """data_root with bags/ holding 4 good demonstrations (mcap and sqlite3)."""
    for i, d in enumerate(demos):
        write_demo_bag(tmp_path / 'bags' / f'demo_{i + 1:03d}', d, storage=('mcap',
                                                                            'sqlite3')[i % 2],
                       joint_states=i == 0)
    return tmp_path


def _cfg(root, **kw):
    return TrainingConfig(data_root=str(root), **kw)


def test_training_writes_a_loadable_model_and_says_what_it_did(root, demos):
    progress = []
    lines = []
    result = train(_cfg(root, n_components=6, resample_rate=25.0),
                   progress=lambda k, it, ll: progress.append((k, it, ll)), log=lines.append)
    assert result.path == root / 'models' / 'tp_gmm_model.npz' and result.path.exists()
    assert (
        result.n_components == 6
        and result.n_demonstrations == 4
        and result.n_datapoints == 4 * 101
    )
    msg = result.message
    assert msg.startswith('trained TPGMM: K=6, log-likelihood ')
    assert '4 demonstrations, 404 datapoints; model written to models/tp_gmm_model.npz' in msg
    assert f'{result.log_likelihood:.4f} per datapoint' in msg
    assert 'skipped' not in msg
    # EM progress reported from iteration 0, log-likelihood non-decreasing (EM).
    its = [it for _, it, _ in progress]
    assert its[0] == 0 and its == list(range(len(its)))
    lls = np.array([ll for _, _, ll in progress])
    assert np.all(np.diff(lls) > -1e-9)
    # The file is what was published, and it reproduces the demonstrations.
    assert result.model_bytes == result.path.read_bytes()
    model = load_model(result.path)
    training = read_header(result.path)['training']
    assert training['bags'] == [f'bags/demo_{i:03d}' for i in range(1, 5)]
    assert training['lengths'] == [101] * 4 and training['tool_pose_topic'] == '/wam/tool_pose'
    # The movement's duration for the reproducer: the demonstrations' (4.00 s each).
    assert training['durations'] == pytest.approx([4.0] * 4) and training['t_max'] == 4.0
    assert training['retrieval'] == 'lqt'          # what it is meant to be served with
    assert 'selection' not in read_header(result.path)['fit']          # K was given
    demo = demos[2]
    A, b = demo.dough.frame()
    from tp_gmm_core.frames import robot_frame
    A1, b1 = robot_frame(4)
    mean, _ = model.reproduce(demo.t, np.stack([A1, A]), np.stack([b1, b]))
    assert np.sqrt(np.mean(np.sum((mean - demo.x) ** 2, axis=1))) < 0.03


def test_by_default_k_is_cross_validated_and_the_answer_says_how(root):
    lines = []
    result = train(_cfg(root, resample_rate=20.0), log=lines.append)
    sel = result.selection
    assert sel.criterion == 'cv' and result.n_components == sel.n_components
    k = sel.n_components
    # One line: which K, by what, among which, its score (and the best K when not the same).
    assert re.search(rf'\nK={k} chosen by cv among 2\.\.20 \(leave-one-out RMSE '
                     rf'{sel.scores[k]:.3f} \+- {sel.standard_errors[k]:.3f} m', result.message)
    assert f'trained TPGMM: K={k},' in result.message
    # Progress went to the log, one line per K, for the retrieval it will be served with.
    assert 'choosing K by cv among 2..20 (reproducing with retrieval lqt)' in lines
    assert sum(line.startswith('cv: K=') for line in lines) == len(sel.scores)
    header = read_header(result.path)
    assert header['fit']['selection']['criterion'] == 'cv'
    assert header['fit']['selection']['n_components'] == k
    assert header['training']['retrieval'] == 'lqt'


def test_cross_validation_follows_the_retrieval(root):
    from tp_gmm_core import TPGMM, select_n_components
    from tp_gmm_nodes.bag_io import find_bags
    from tp_gmm_nodes.demonstrations import build_dataset, load_demonstrations
    from tp_gmm_nodes.training import fit_model
    config = _cfg(root, resample_rate=20.0, k_candidates=[3, 5, 7],
                  retrieval='product-gmr')
    demos = load_demonstrations(find_bags(root / 'bags')[0], config).demos
    X, A, b, lengths = build_dataset(demos)
    _, sel = fit_model(X, A, b, lengths, config)
    scores = {}
    for method in ('product-gmr', 'gmr-product'):
        _, scores[method] = select_n_components(
            X, A, b, lengths=lengths, candidates=[3, 5, 7],
            estimator=lambda k: TPGMM(k, **config.model_options()), retrieval=method)
    assert sel.scores == pytest.approx(scores['product-gmr'])
    assert sel.scores != pytest.approx(scores['gmr-product'])


def test_bic_selection_reports_the_candidates(root):
    result = train(_cfg(root, selection_criterion='bic', k_candidates=[2, 4, 6],
                        resample_rate=20.0))
    scores = result.selection.scores
    assert result.n_components in (2, 4, 6) and set(scores) == {2, 4, 6}
    assert scores[result.n_components] == min(scores.values())
    assert (f'K={result.n_components} chosen by bic among 2, 4, 6 '
            f'(BIC {scores[result.n_components]:.1f}; next best K=') in result.message
    assert f'K={result.n_components},' in result.message


def test_the_baselines_choose_k_by_cross_validation_not_by_bic(root):
    result = train(_cfg(root, model_type='MultiStreamGMR', k_candidates=[2, 3, 4],
                        resample_rate=10.0, output_path='models/ms.npz'))
    assert result.selection.criterion == 'cv' and set(result.selection.scores) <= {2, 3, 4}
    assert f'K={result.n_components} chosen by cv among 2..4' in result.message
    assert read_header(result.path)['training']['retrieval'] == 'lqt'     # served with it
    with pytest.raises(TrainingError, match="selection_criterion='bic' needs a model with a "
                                            'likelihood; MultiStreamGMR has none to compare'):
        train(_cfg(root, model_type='MultiStreamGMR', selection_criterion='bic'))
    # A retrieval it does not serve is refused before any work, naming those it serves.
    with pytest.raises(TrainingError, match=r"retrieval 'product-gmr' is not served by a "
                                            r'MultiStreamGMR \(it serves lqt, model\)'):
        train(_cfg(root, model_type='MultiStreamGMR', retrieval='product-gmr'))


def test_a_stop_request_cancels_the_selection_inside_em(root):
    polls = []

    def stop():                 # a stop request during the first fit of the first K
        polls.append(1)
        return len(polls) > 3

    lines = []
    with pytest.raises(TrainingCancelled):
        train(_cfg(root, resample_rate=20.0), should_stop=stop, log=lines.append)
    assert not any(line.startswith('cv: K=') for line in lines)     # before the first K ended
    assert not (root / 'models' / 'tp_gmm_model.npz').exists()


@pytest.mark.parametrize('model_type', MODEL_TYPES)
def test_each_model_type_trains(root, model_type):
    result = train(_cfg(root, model_type=model_type, n_components=4, resample_rate=10.0,
                        output_path=f'models/{model_type}.npz'))
    assert result.message.startswith(f'trained {model_type}: K=')
    assert type(load_model(result.path)).__name__ == model_type


def test_bad_bags_are_skipped_with_their_reasons(root, demos):
    bags = root / 'bags'
    write_demo_bag(bags / 'demo_005', demos[0], dough_pose_topic=None)
    write_demo_bag(bags / 'demo_006', demos[1], nan_tool_indices=[3])
    write_demo_bag(bags / 'demo_007', demos[1])
    (bags / 'demo_007' / 'metadata.yaml').unlink()           # interrupted recording
    (bags / 'README.txt').write_text('not a bag')
    result = train(_cfg(root, resample_rate=10.0))
    assert result.n_demonstrations == 4
    msg = result.message
    assert '\nskipped 3 bags:\n  bags/demo_005: no topic /dough/pose in the bag' in msg
    assert '\n  bags/demo_006: 1 of 401 poses on /wam/tool_pose hold NaN' in msg
    assert '\n  bags/demo_007: no metadata.yaml (recording interrupted?)' in msg
    assert 'ignored 1 non-bag entry: bags/README.txt' in msg
    # Strict mode fails on them, naming each.
    with pytest.raises(TrainingError, match=r'3 of 7 bags cannot be used \(skip_bad_bags is '
                                            r'false\):\n  bags/demo_005'):
        train(_cfg(root, skip_bad_bags=False))
    # Recovered messages may be used on request.
    result = train(_cfg(root, resample_rate=10.0, use_incomplete_bags=True))
    assert (
        result.n_demonstrations == 5
        and 'used recovered messages of bags/demo_007' in result.message
    )


def _answer_lines(message):
    lines = message.splitlines()
    assert all(len(line) <= 200 for line in lines), message
    return lines


def test_bags_of_ros2_bag_record_all_train_and_the_answer_names_the_ignored_topics(tmp_path,
                                                                                     demos):
    extras = record_all_extras(cell_share(tmp_path / 'prefix'))
    for i, d in enumerate(demos):
        storage = ('mcap', 'sqlite3')[i % 2]
        write_demo_bag(tmp_path / 'bags' / f'demo_{i + 1:03d}', d, storage=storage,
                       extra_topics=[e for e in extras if storage in e.storages])
    log = []
    result = train(_cfg(tmp_path, resample_rate=10.0), log=log.append)
    assert result.n_demonstrations == 4 and not result.skipped
    lines = _answer_lines(result.message)
    head = lines.index('ignored 5 topics whose messages cannot be decoded (not needed):')
    listed = lines[head + 1:]
    assert listed[0].startswith('  /demo_recorder/start/_service_event '
                                '(std_srvs/srv/Trigger_Event) in 4 bags: service events')
    assert any(ln.startswith('  /vendor/status (vendor_msgs/msg/Status) in 2 bags: no '
                             'definition stored') for ln in listed), listed
    assert len(listed) == 5 and 'skipped' not in result.message
    assert ('bags/demo_002: ignored /vendor/status (vendor_msgs/msg/Status): no definition '
            'stored (no text)') in log


def _write_undecodable_tool_poses(path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    from tp_gmm_nodes.bag_io import default_typestore
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/wam/tool_pose', 'geometry_msgs/msg/PoseStamped',
                                     typestore=default_typestore())
        for i in range(20):
            writer.write(conn, 10**18 + i * 10**7, b'\x00\x01\x00\x00\x07')


def test_each_bad_bag_gets_one_short_line_in_the_answer_and_its_detail_in_the_log(root, demos):
    bags = root / 'bags'
    binary = write_demo_bag(bags / 'demo_005', demos[0])
    (binary / 'metadata.yaml').write_bytes(bytes(range(128, 256)) * 4)
    not_yaml = write_demo_bag(bags / 'demo_006', demos[1])
    (not_yaml / 'metadata.yaml').write_text('rosbag2_bagfile_information: [not: a: mapping')
    other_yaml = write_demo_bag(bags / 'demo_007', demos[1])
    (other_yaml / 'metadata.yaml').write_text('hello: world\n')
    _write_undecodable_tool_poses(bags / 'demo_008')
    cut = write_demo_bag(bags / 'demo_009_with_a_rather_long_name_as_real_recorders_write',
                         demos[2])
    (cut / 'metadata.yaml').unlink()
    log = []
    result = train(_cfg(root, resample_rate=10.0), log=log.append)
    assert result.n_demonstrations == 4 and len(result.skipped) == 5
    lines = _answer_lines(result.message)
    skipped = lines[lines.index('skipped 5 bags:') + 1:][:5]
    by_bag = {ln.split(': ', 1)[0].strip(): ln for ln in skipped}
    assert sorted(by_bag) == [f'bags/{p.name}' for p in (binary, not_yaml, other_yaml,
                                                          bags / 'demo_008', cut)]
    assert ('bags/demo_005: damaged (metadata.yaml is garbage (binary data, not text)); read '
            'the mcap file directly: 462 messages; skipped (set use_incomplete_bags:=true to '
            'use it)') in by_bag['bags/demo_005']
    assert 'metadata.yaml is garbage (not YAML: ' in by_bag['bags/demo_006']
    assert 'metadata.yaml is garbage (no rosbag2_bagfile_information mapping)' in \
        by_bag['bags/demo_007']
    assert ('bags/demo_008: a message on /wam/tool_pose (geometry_msgs/msg/PoseStamped) 0.000 s '
            'into the bag cannot be decoded (unpack_from requires') in by_bag['bags/demo_008']
    assert by_bag[f'bags/{cut.name}'].endswith('skipped (set use_incomplete_bags:=true to use '
                                               'it)')
    assert 'Error' not in result.message
    # The log has every reason whole, and the detail the answer leaves out.
    text = '\n'.join(log)
    assert "'utf-8' codec can't decode byte 0x80" in text
    assert "'utf-8' codec" not in result.message
    assert "SerdeError: Could not deserialize 'geometry_msgs/msg/PoseStamped'" in text
    assert f'python -m tp_gmm_nodes.bag_io recover {cut}' in text


def test_a_bag_linked_from_outside_the_data_root_is_refused(root, demos, tmp_path_factory):
    outside = tmp_path_factory.mktemp('outside')
    write_demo_bag(outside / 'demo_x', demos[0])
    (root / 'bags' / 'demo_000').symlink_to(outside / 'demo_x')
    result = train(_cfg(root, resample_rate=10.0))
    assert result.n_demonstrations == 4 and 'bags/demo_000' not in result.bags
    assert (
        f'skipped 1 bag:\n  bags/demo_000: a link to {outside / "demo_x"}, outside data_root'
        in result.message
    )
    with pytest.raises(TrainingError, match=r'1 of 5 bags cannot be used .*:\n  '
                                            r'bags/demo_000: a link to'):
        train(_cfg(root, skip_bad_bags=False))


def test_existing_model_survives_a_failed_training(root):
    good = train(_cfg(root, resample_rate=10.0))
    before = good.path.read_bytes()
    with pytest.raises(TrainingError):
        train(_cfg(root, n_components=10_000))
    assert good.path.read_bytes() == before


def test_cancellation_stops_em_and_writes_nothing(root):
    calls = []

    def stop():
        return len(calls) > 0

    with pytest.raises(TrainingCancelled):
        train(_cfg(root, n_components=6, tol=0.0, max_iter=1000),
              progress=lambda k, it, ll: calls.append(it), should_stop=stop)
    assert calls == [0]
    assert not (root / 'models' / 'tp_gmm_model.npz').exists()


def _fails(root, match, **kw):
    with pytest.raises(TrainingError, match=match):
        train(_cfg(root, **kw))


def test_bad_input_gets_a_reason(root, demos, tmp_path_factory):
    (root / 'empty').mkdir()
    _fails(root, r'no bags in empty \(empty folder\)', bag_dir='empty')
    _fails(root, 'bag_dir missing does not exist', bag_dir='missing')
    junk = root / 'junk'
    junk.mkdir()
    (junk / 'a.txt').write_text('x')
    (junk / 'b.bin').write_bytes(b'\0')
    _fails(root, r'no bags in junk: 2 entries, none a bag \(junk/a.txt: not a bag', bag_dir='junk')
    _fails(root, "bag_dir '../..' resolves to .*outside data_root", bag_dir='../..')
    _fails(root, "bag_dir '/etc' resolves to /etc, outside data_root", bag_dir='/etc')
    _fails(root, 'output_path .* outside data_root', output_path='/tmp/elsewhere.npz')
    _fails(root, r'n_components=100000 is larger than the 804 datapoints; refused',
           n_components=100_000)
    _fails(root, r'every K in k_candidates=\[5000\] is larger than the 804 datapoints',
           n_components=0, k_candidates=[5000])
    _fails(root, r'too few datapoints: 804 from 4 demonstrations \(min_datapoints=5000\)',
           min_datapoints=5000)
    _fails(root, "model_type must be one of 'TPGMM', .*, got 'Foo'", model_type='Foo')
    _fails(root, 'n_components must be an integer >= 0, got -1', n_components=-1)
    _fails(root, r'resample_rate must be a number >= 0, got -1.0', resample_rate=-1.0)
    _fails(root, "time_source must be 'header' or 'bag', got 'wall'", time_source='wall')
    single = root / 'single'
    write_demo_bag(single / 'demo_001', demos[0])
    _fails(root,
           r'only 1 usable demonstration \(single/demo_001\) in single; min_demonstrations=2',
           bag_dir='single')
    write_demo_bag(single / 'demo_002', demos[1], nan_dough=True)
    _fails(root, r'only 1 usable .*\(2 bags\):\n  single/demo_002: frames with NaN',
           bag_dir='single')
    bad = root / 'bad'
    write_demo_bag(bad / 'demo_001', demos[0], dough_pose_topic=None)
    write_demo_bag(bad / 'demo_002', demos[1], nan_dough=True)
    _fails(root, r'no usable demonstration in bad \(2 bags\):\n  bad/demo_001: no topic '
                 r'/dough/pose.*\n  bad/demo_002: frames with NaN', bag_dir='bad')
    (root / 'models').mkdir(exist_ok=True)
    _fails(root, 'is a folder', output_path='models')


def test_parameters_say_what_to_change():
    from tp_gmm_runtime.config import ParameterError
    for bad, match in (
        ({'model_type': 'GMM'}, 'must be one of'),
        ({'k_candidates': []}, 'non-empty'),
        ({'selection_criterion': 'aic'}, "selection_criterion must be 'cv' or 'bic'"),
        ({'retrieval': 'gmr'}, "retrieval must be one of 'lqt', "),
        ({'retrieval_order': 'gmr-product'}, 'retrieval_order was renamed: retrieval_order -> '
                                             'retrieval'),
        ({'n_components': True}, 'integer'),
        ({'pose_type': 'Odometry'}, 'not supported'),
        ({'max_duration_ratio': 0.5}, '0 \\(off\\) or a factor'),
        ({'bogus': 1}, 'not a parameter'),
    ):
        with pytest.raises(TrainingError, match=match) as info:
            TrainingConfig.from_mapping(bad)
        assert isinstance(info.value, ParameterError) and info.value.name == next(iter(bad))
    assert (
        TrainingConfig(pose_type='TransformStamped').pose_type
        == 'geometry_msgs/msg/TransformStamped'
    )
    assert TrainingConfig(n_components=0, k_candidates=[2, 3]).k_candidates == [2, 3]
    assert TrainingConfig().n_components == 0
    assert TrainingConfig().selection_criterion == 'cv'


def _yaml_params(name):
    data = YAML(typ='safe').load((CONFIG_DIR / f'{name}.yaml').read_text())
    return data[name]['ros__parameters']


def test_config_files_hold_the_defaults():
    defaults = {s.name: s.ros_default for s in TrainingConfig.parameters()}
    assert _yaml_params('trainer') == defaults
    for name, value in defaults.items():
        assert type(_yaml_params('trainer')[name]) is type(value), name
    assert re.search(r'bag_dir', (CONFIG_DIR / 'trainer.yaml').read_text())


def test_the_cv_summary_names_the_runner_up_or_the_rule_that_kept_a_smaller_k():
    from tp_gmm_core.selection import Selection
    from tp_gmm_nodes.training import selection_summary
    scores, ses = {4: 0.050, 6: 0.031, 8: 0.033}, {4: 0.004, 6: 0.002, 8: 0.003}
    best = selection_summary(Selection('cv', 6, scores, ses), [4, 6, 8])
    assert best == ('K=6 chosen by cv among 4, 6, 8 (leave-one-out RMSE 0.031 +- 0.002 m; '
                    'next best K=8: 0.033 +- 0.003 m)')
    one_se = selection_summary(Selection('cv', 4, {**scores, 4: 0.032}, ses), [4, 6, 8])
    assert 'best K=6: 0.031 +- 0.002 m, within one standard error' in one_se
