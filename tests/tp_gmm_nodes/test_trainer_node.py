"""trainer as a real process over DDS: bad bags fail cleanly, busy, parameters, cancel,
re-publish."""

from __future__ import annotations

import signal
import threading

import pytest
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import UInt8MultiArray
from std_srvs.srv import Trigger

from tp_gmm_core import model_from_bytes
from tp_gmm_nodes.launching import node_command

from ros_helpers import LATCHED, RosClient, wait_for
from synthetic_bags import make_demos, write_demo_bag

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def demos():
    return make_demos(4, seed=8, duration=3.0, rate=100.0)


def _set(client, params, timeout=60.0):
    pc = AsyncParameterClient(client.node, 'trainer')
    assert pc.wait_for_services(timeout_sec=timeout)
    future = pc.set_parameters([Parameter(k, value=v) for k, v in params.items()])
    assert wait_for(future.done, timeout)
    return future.result().results


def _train(client, timeout=120.0):
    return client.call(Trigger, '/trainer/train', timeout=timeout)


def test_bad_bags_fail_cleanly_and_the_node_stays_up(processes, ros_context, tmp_path, demos):
    bad = tmp_path / 'bad'
    write_demo_bag(bad / 'demo_001', demos[0], dough_pose_topic=None)
    write_demo_bag(bad / 'demo_002', demos[1], nan_dough=True)
    write_demo_bag(bad / 'demo_003', demos[2])
    (bad / 'demo_003' / 'demo_003.mcap').write_bytes(b'\x89MCAP0\r\n garbage')
    (bad / 'notes.txt').write_text('not a bag')
    for i, d in enumerate(demos):
        write_demo_bag(tmp_path / 'good' / f'demo_{i + 1:03d}', d, storage=('sqlite3',
                                                                            'mcap')[i % 2])
    proc = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'bag_dir': 'bad', 'n_components': 4,
        'output_path': 'models/m.npz'}))
    client = RosClient(ros_context)
    models = client.collect('/tp_gmm/model', UInt8MultiArray, LATCHED)
    try:
        res = _train(client)
        assert not res.success
        msg = res.message
        assert msg.startswith('no usable demonstration in bad (3 bags):\n  ')
        assert 'bad/demo_001: no topic /dough/pose in the bag' in msg
        assert 'bad/demo_002: frames with NaN' in msg
        assert 'bad/demo_003: damaged: nothing readable in demo_003.mcap' in msg
        assert proc.running and not (tmp_path / 'models' / 'm.npz').exists()

        for bag_dir, expected in (('empty_missing', 'bag_dir empty_missing does not exist'),
                                  ('../..', "bag_dir '../..' resolves to")):
            assert _set(client, {'bag_dir': bag_dir})[0].successful
            res = _train(client)
            assert not res.success and expected in res.message, res.message
        # Bad values are refused when set, with the reason.
        result = _set(client, {'model_type': 'Foo'})[0]
        assert not result.successful and "model_type must be one of 'TPGMM'" in result.reason
        assert _set(client, {'bag_dir': 'good', 'n_components': 100_000})[0].successful
        res = _train(client)
        assert (
            not res.success
            and 'n_components=100000 is larger than the 604 datapoints; refused' in res.message
        )

        # Then a good training on the same node.
        assert _set(client, {'n_components': 4})[0].successful
        res = _train(client)
        assert res.success, res.message
        assert res.message.startswith('trained TPGMM: K=4, log-likelihood ')
        assert '4 demonstrations, 604 datapoints; model written to models/m.npz' in res.message
        assert wait_for(lambda: len(models) == 1, 60)
        assert bytes(models.last.data) == (tmp_path / 'models' / 'm.npz').read_bytes()
        assert model_from_bytes(bytes(models.last.data)).n_components == 4
        assert 'EM K=4 iteration 0: mean log-likelihood' in proc.output()
    finally:
        client.close()
    assert processes.stop('trainer') == 0

    # A new trainer re-publishes the existing model file (transient local: late subscribers get
    # it).
    processes.start('trainer_2', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'output_path': 'models/m.npz'}))
    client = RosClient(ros_context, 'late_client')
    try:
        late = client.collect('/tp_gmm/model', UInt8MultiArray, LATCHED)
        assert wait_for(lambda: len(late) == 1, 60)
        assert bytes(late.last.data) == (tmp_path / 'models' / 'm.npz').read_bytes()
    finally:
        client.close()


def test_long_training_keeps_the_node_responsive_and_is_cancelled_on_sigint(processes, ros_context,
                                                                            tmp_path, demos):
    for i, d in enumerate(demos):
        write_demo_bag(tmp_path / 'bags' / f'demo_{i + 1:03d}', d)
    proc = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'n_components': 8, 'tol': 0.0, 'max_iter': 10_000_000,
        'resample_rate': 100.0, 'log_every': 50}))
    client = RosClient(ros_context)
    try:
        first: dict = {}
        thread = threading.Thread(target=lambda: first.setdefault('res', _train(client,
                                                                                timeout=300)),
                                                                                daemon=True)
        thread.start()
        assert proc.wait_for_output('EM K=8 iteration 50', 120), proc.output()
        res = _train(client)
        assert not res.success and res.message.startswith('busy: a training is running')
        # Parameter services answer while EM runs.
        got = client.call(GetParameters, '/trainer/get_parameters',
                          GetParameters.Request(names=['n_components', 'bag_dir']))
        assert [v.integer_value for v in got.values[:1]] == [8] and got.values[
            1
        ].string_value == 'bags'
        assert _set(client, {'log_every': 100})[0].successful
        assert proc.running and 'res' not in first
        proc.signal(signal.SIGINT)
        assert wait_for(lambda: not proc.running, 60), proc.output()
        assert proc.popen.returncode == 0, proc.output()
        assert not (tmp_path / 'models' / 'tp_gmm_model.npz').exists()
    finally:
        client.close()


def test_a_three_frame_task_with_orientation_trains_over_dds(processes, ros_context, tmp_path):
    """Bags of the approach-and-place task with its own topics; frames set as -p lists."""
    import numpy as np

    from tp_gmm_core import PoseTPGMM, read_header
    from tp_gmm_core.tasks import approach_place_demo, demonstration_place_situations

    from place_bags import PLACE_TOPICS, record_place_bag
    rng = np.random.default_rng(4)
    for s in demonstration_place_situations(rng, 4):
        record_place_bag(tmp_path, approach_place_demo(s, rng=rng, duration=6.0, rate=20.0))
    # A former parameter name stops the node at start-up with the new one named.
    old = processes.start('trainer_old', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'dough_pose_topic': '/fixture/pose'}))
    assert wait_for(lambda: not old.running, 60), old.output()
    assert old.popen.returncode == 2
    assert ('invalid parameters: dough_pose_topic was renamed: dough_pose_topic -> '
            'frame_topics') in old.output()
    proc = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'n_components': 5, 'resample_rate': 5.0,
        'learn_orientation': True, 'tool_pose_topic': PLACE_TOPICS['tool'],
        'frame_names': ['robot', 'object', 'target'],
        'frame_topics': ['', PLACE_TOPICS['object'], PLACE_TOPICS['target']],
        'frame_modes': ['start', 'start', 'start']}))
    client = RosClient(ros_context)
    models = client.collect('/tp_gmm/model', UInt8MultiArray, LATCHED)
    try:
        res = _train(client)
        assert res.success, res.message
        assert res.message.startswith('trained PoseTPGMM: K=5, log-likelihood ')
        assert ('\nframes robot (fixed base), object (/fixture/pose, start), target '
                '(/target/pose, start); orientation learned') in res.message
        assert wait_for(lambda: len(models) == 1, 60)
        model = model_from_bytes(bytes(models.last.data))
        assert isinstance(model, PoseTPGMM) and model.dims == (5, 3, 8)
        task = read_header(bytes(models.last.data))['training']['task']
        assert [f['topic'] for f in task['frames']] == ['', '/fixture/pose', '/target/pose']
        assert task['dims'] == ['t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw']
        # Frames changed at run time apply to the next training: a bad list is refused.
        result = _set(client, {'frame_modes': ['start']})[0]
        assert not result.successful and 'must have one entry per frame' in result.reason
        # ... and the three lists changed in one atomic request are taken together.
        pc = AsyncParameterClient(client.node, 'trainer')
        future = pc.set_parameters_atomically([
            Parameter('frame_names', value=['robot', 'object']),
            Parameter('frame_topics', value=['', PLACE_TOPICS['object']]),
            Parameter('frame_modes', value=['start', 'latest'])])
        assert wait_for(future.done, 60) and future.result().result.successful
        res = _train(client)
        assert res.success and ('\nframes robot (fixed base), object (/fixture/pose, latest); '
                                'orientation learned') in res.message, res.message
        assert proc.running
    finally:
        client.close()
    assert processes.stop('trainer') == 0


def test_a_data_root_under_home_is_where_the_start_up_re_publish_looks(processes, ros_context,
                                                                        tmp_path):
    """``data_root:=~/data``: the model the training writes there is the one re-published."""
    from fault_helpers import small_model
    home = tmp_path / 'home'
    model = home / 'data' / 'models' / 'm.npz'
    model.parent.mkdir(parents=True)
    small_model(model)
    proc = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': '~/data', 'output_path': 'models/m.npz'}), env={'HOME': str(home)},
        cwd=tmp_path)
    client = RosClient(ros_context)
    models = client.collect('/tp_gmm/model', UInt8MultiArray, LATCHED)
    try:
        assert wait_for(lambda: 'published existing model' in proc.output()
                        or 'nothing published' in proc.output(), 120), proc.output()
        assert f'published existing model {model}' in proc.output(), proc.output()
        assert wait_for(lambda: len(models) > 0, 60)
        assert bytes(models.last.data) == model.read_bytes()
    finally:
        client.close()
    assert processes.stop('trainer') == 0


def test_fold_in_adds_a_bag_to_the_published_model(processes, ros_context, tmp_path):
    demos = make_demos(5, seed=9, duration=3.0, rate=100.0)
    for i, d in enumerate(demos[:4]):
        write_demo_bag(tmp_path / 'bags' / f'demo_{i + 1:03d}', d)
    write_demo_bag(tmp_path / 'new' / 'demo_005', demos[4])
    proc = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'n_components': 4, 'resample_rate': 25.0}))
    client = RosClient(ros_context)
    models = client.collect('/tp_gmm/model', UInt8MultiArray, LATCHED)
    try:
        res = client.call(Trigger, '/trainer/fold_in', timeout=120.0)
        assert not res.success and res.message.startswith('no model at'), res.message
        assert _train(client).success
        assert wait_for(lambda: len(models) >= 1, 60)
        assert _set(client, {'fold_in_bag': 'new/demo_005'})[0].successful
        res = client.call(Trigger, '/trainer/fold_in', timeout=120.0)
        assert res.success, res.message
        assert res.message.startswith('folded new/demo_005 into TPGMM K=4: log-likelihood ')
        assert wait_for(lambda: len(models) >= 2, 60)
        model = model_from_bytes(bytes(models.last.data))
        assert model.n_demonstrations_ == 5
        res = client.call(Trigger, '/trainer/fold_in', timeout=120.0)
        assert not res.success and 'already one of the model' in res.message
        assert proc.running
    finally:
        client.close()
    assert processes.stop('trainer') == 0, proc.output()
