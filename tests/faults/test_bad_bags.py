"""Bad input: bag folders and service parameters the trainer must refuse, with the bag and the
reason.

One real ``trainer`` process; the test points ``bag_dir`` (and other parameters) at one bad
case after another and calls ``/trainer/train``. Already proven end to end in
``tests/tp_gmm_nodes/test_trainer_node.py`` and not repeated here: a bag without the dough
topic, NaN dough frames, a damaged mcap, a missing folder, ``bag_dir: '../..'`` and
``n_components`` above the number of datapoints. Here: an empty folder, only non-bag files,
a bag without the tool pose topic, NaN tool poses, a demonstration far longer than the
others, a single demonstration, ``bag_dir`` escaping ``data_root`` by an absolute path or a
symlink, a bag inside ``bag_dir`` that is a symlink to a bag outside ``data_root``,
``output_path`` outside ``data_root``, and every candidate K above the number of
datapoints. Every answer names the bag (or the parameter) and what is wrong, nothing is
written outside ``data_root``, and the node stays up and trains when given good bags.
"""
from __future__ import annotations

import os

import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger

from tp_gmm_nodes.launching import node_command

from ros_helpers import RosClient, wait_for
from synthetic_bags import make_demos, write_demo_bag

pytestmark = [pytest.mark.faults, pytest.mark.ros]


def _set(client, **params):
    pc = AsyncParameterClient(client.node, 'trainer')
    assert pc.wait_for_services(timeout_sec=60)
    future = pc.set_parameters([Parameter(k, value=v) for k, v in params.items()])
    assert wait_for(future.done, 60)
    for r in future.result().results:
        assert r.successful, r.reason


def _train(client):
    return client.call(Trigger, '/trainer/train', timeout=120)


def test_the_trainer_says_which_bag_is_bad_and_why(processes, ros_context, tmp_path):
    root = tmp_path / 'root'
    outside = tmp_path / 'outside'
    demos = make_demos(4, seed=17, duration=3.0, rate=100.0)
    long_demo = make_demos(1, seed=18, duration=12.0, rate=100.0)[0]
    (root / 'empty').mkdir(parents=True)
    (root / 'junk').mkdir()
    (root / 'junk' / 'notes.txt').write_text('not a bag')
    (root / 'junk' / 'camera.bin').write_bytes(os.urandom(100))
    mixed = root / 'mixed'
    for i, d in enumerate(demos[:3]):
        write_demo_bag(mixed / f'demo_{i + 1:03d}', d)
    write_demo_bag(mixed / 'demo_004', demos[3],
                   tool_pose_topic='/arm/pose')        # no tool pose topic
    write_demo_bag(mixed / 'demo_005', demos[3], nan_tool_indices=[40, 41])         # NaN poses
    write_demo_bag(mixed / 'demo_006', long_demo)                                     # 4x longer
    write_demo_bag(outside / 'bags' / 'demo_001', demos[0])
    write_demo_bag(outside / 'bags' / 'demo_002', demos[1])
    os.symlink(outside / 'bags' / 'demo_001',
               mixed / 'demo_007')                     # a bag from outside
    write_demo_bag(root / 'single' / 'demo_001', demos[0])
    os.symlink(outside / 'bags', root / 'linked')

    proc = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(root), 'bag_dir': 'empty', 'n_components': 4,
        'output_path': 'models/m.npz'}))
    client = RosClient(ros_context, 'bad_bags_test')
    answers = {}
    try:
        res = _train(client)
        answers['empty folder'] = res
        assert not res.success and res.message == 'no bags in empty (empty folder)', res.message

        _set(client, bag_dir='junk')
        res = answers['only non-bag files'] = _train(client)
        assert not res.success and res.message.startswith(
            'no bags in junk: 2 entries, none a bag ('), res.message
        assert (
            'junk/notes.txt: not a bag' in res.message
            and 'junk/camera.bin: not a bag' in res.message
        )

        _set(client, bag_dir='single')
        res = answers['a single demonstration'] = _train(client)
        assert not res.success, res.message
        assert res.message.startswith('only 1 usable demonstration (single/demo_001) in single; '
                                      'min_demonstrations=2 are needed'), res.message

        for name, value, where in (('absolute path outside data_root', str(outside / 'bags'),
                                    'bag_dir'),
                                   ('symlink out of data_root', 'linked', 'bag_dir'),
                                   ('relative escape', '../outside/bags', 'bag_dir')):
            _set(client, bag_dir=value)
            res = answers[f'bag_dir: {name}'] = _train(client)
            assert not res.success and res.message.startswith(f'{where} {value!r} resolves to ') \
                and f'outside data_root {root}; refused' in res.message, res.message

        _set(client, bag_dir='mixed', output_path='../outside/evil.npz')
        res = answers['output_path outside data_root'] = _train(client)
        assert (
            not res.success and "output_path '../outside/evil.npz' resolves to" in res.message
        ), res.message
        _set(client, output_path='models/m.npz', n_components=0, k_candidates=[5000, 9000])
        res = answers['every candidate K above the datapoints'] = _train(client)
        assert (
            not res.success
            and 'every K in k_candidates=[5000, 9000] is larger than the' in res.message
        )

        # The mixed folder: trained on the three good bags, each bad one named with its reason.
        _set(client, n_components=4)
        res = answers['mixed folder'] = _train(client)
        assert res.success, res.message
        msg = res.message
        assert '3 demonstrations' in msg and '\nskipped 4 bags:\n  ' in msg, msg
        assert (
            'mixed/demo_004: no topic /wam/tool_pose in the bag (topics: /arm/pose, /dough/pose)'
            in msg
        )
        assert (
            'mixed/demo_005: 2 of 301 poses on /wam/tool_pose hold NaN or infinite positions '
            '(first at'
            in msg
        )
        assert 'mixed/demo_006: duration 12.00 s is 4.0x longer than the median 3.00 s' in msg
        assert 'mixed/demo_007: ' in msg and 'outside data_root' in msg, msg
        assert proc.running
    finally:
        client.close()
        for case, res in answers.items():
            print(f'{case}: {res.message}')
    assert not (outside / 'evil.npz').exists()
    assert sorted(p.name for p in outside.iterdir()) == ['bags']
    assert processes.stop('trainer') == 0
