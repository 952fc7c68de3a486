"""Record demonstrations with demo_recorder, train with trainer: two real node processes over
DDS."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import UInt8MultiArray
from std_srvs.srv import Trigger

from tp_gmm_core import model_from_bytes
from tp_gmm_core.frames import robot_frame, rotation_to_quaternion
from tp_gmm_nodes.bag_io import inspect_bag
from tp_gmm_nodes.launching import node_command

from ros_helpers import LATCHED, RosClient, wait_for
from synthetic_bags import DEFAULT_START_NS, make_demos

pytestmark = pytest.mark.ros


def _pose(ns, p, q):
    msg = PoseStamped()
    msg.header.frame_id = 'wam_base'
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
    (
        msg.pose.orientation.x,
        msg.pose.orientation.y,
        msg.pose.orientation.z,
        msg.pose.orientation.w,
    ) = (float(v) for v in q)
    return msg


def _replay(client, tool, dough, demo, *, with_dough=True):
    """One demonstration as the driver and the detector publish it (stamps on the demo's clock)."""
    res = client.call(Trigger, '/demo_recorder/start')
    assert res.success, res.message
    bag = re.search(r'recording (bags/\S+):', res.message).group(1)
    q = rotation_to_quaternion(demo.dough.rotation)
    next_dough = 0.0
    for t, x in zip(demo.t, demo.x):
        ns = DEFAULT_START_NS + int(round(t * 1e9))
        if with_dough and t >= next_dough:
            dough.publish(_pose(ns, demo.dough.position, q))
            next_dough += 1 / 15
        tool.publish(_pose(ns, x, (1.0, 0.0, 0.0, 0.0)))
    assert tool.wait_for_all_acked(Duration(seconds=60)) and dough.wait_for_all_acked(
        Duration(seconds=60)
    )
    res = client.call(Trigger, '/demo_recorder/stop')
    assert res.success, res.message
    assert f'/wam/tool_pose: {len(demo.t)} at' in res.message
    return bag


def test_record_demonstrations_then_train_on_them(processes, ros_context, tmp_path):
    demos = make_demos(4, seed=21, duration=3.0, rate=100.0)
    recorder = processes.start('demo_recorder', node_command('tp_gmm_nodes.demo_recorder', params={
        'data_root': str(tmp_path), 'topics': ['/wam/tool_pose', '/dough/pose']}))
    trainer = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'n_components': 5, 'resample_rate': 50.0}))
    client = RosClient(ros_context)
    models = client.collect('/tp_gmm/model', UInt8MultiArray, LATCHED)
    tool = client.publisher('/wam/tool_pose', PoseStamped)
    dough = client.publisher('/dough/pose', PoseStamped)
    try:
        assert wait_for(lambda: recorder.output().count('subscribed to') == 2,
                        120), recorder.output()
        bags = [_replay(client, tool, dough, d) for d in demos[:3]]
        no_dough = _replay(client, tool, dough, demos[3], with_dough=False)
        assert all(inspect_bag(tmp_path / b).state == 'complete' for b in bags + [no_dough])

        res = client.call(Trigger, '/trainer/train', timeout=120)
        assert res.success, res.message
        assert res.message.startswith('trained TPGMM: K=5, log-likelihood ')
        assert (
            '3 demonstrations, 453 datapoints; model written to models/tp_gmm_model.npz'
            in res.message
        )
        assert f'skipped 1 bag:\n  {no_dough}: no messages on /dough/pose' in res.message
        assert wait_for(lambda: len(models) == 1, 60)
        data = bytes(models.last.data)
        assert data == (tmp_path / 'models' / 'tp_gmm_model.npz').read_bytes()
        model = model_from_bytes(data)
        A1, b1 = robot_frame(4)
        for demo in demos[:3]:
            A2, b2 = demo.dough.frame()
            mean, _ = model.reproduce(demo.t, np.stack([A1, A2]), np.stack([b1, b2]))
            assert np.sqrt(np.mean(np.sum((mean - demo.x) ** 2, axis=1))) < 0.03
        assert 'EM K=5 iteration 0' in trainer.output()

        # Bad bags only: a clean failure naming each bag; the node stays up.
        bad = tmp_path / 'bad'
        bad.mkdir()
        shutil.move(tmp_path / no_dough, bad / 'no_dough')
        shutil.copytree(tmp_path / bags[0], bad / 'cut')
        mcap = next((bad / 'cut').glob('*.mcap'))
        mcap.write_bytes(mcap.read_bytes()[:200])
        pc = AsyncParameterClient(client.node, 'trainer')
        assert pc.wait_for_services(timeout_sec=60)
        future = pc.set_parameters([Parameter('bag_dir', value='bad')])
        assert wait_for(future.done, 60) and future.result().results[0].successful
        res = client.call(Trigger, '/trainer/train', timeout=120)
        assert not res.success
        assert res.message.startswith('no usable demonstration in bad (2 bags):\n  ')
        assert 'bad/cut: ' in res.message and 'damaged' in res.message
        assert 'bad/no_dough: no messages on /dough/pose' in res.message
        assert trainer.running and recorder.running and len(models) == 1
    finally:
        client.close()
    assert processes.stop('trainer') == 0 and processes.stop('demo_recorder') == 0
