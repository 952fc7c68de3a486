"""Fault: the recorder is SIGKILLed in the middle of a demonstration.

Real processes over DDS: ``demo_recorder`` records demonstrations replayed by the test (tool
pose at 100 Hz and dough pose at 15 Hz, stamped on the demonstration's clock), and is killed
with SIGKILL while a demonstration streams. Then a ``trainer`` process trains on the bag
folder. Checked: every earlier bag is byte-for-byte what it was; the interrupted bag holds
exactly the first N published tool poses (a prefix, nothing invented, nothing reordered); the
trainer trains on the complete bags, says which bag it skipped and why, and on request trains
on the recovered messages too.
"""
from __future__ import annotations

import re
import signal
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger

from tp_gmm_core import load_model
from tp_gmm_core.frames import rotation_to_quaternion
from tp_gmm_nodes.bag_io import inspect_bag, read_bag
from tp_gmm_nodes.launching import node_command

from fault_helpers import tree_digest
from ros_helpers import RosClient, wait_for
from synthetic_bags import DEFAULT_START_NS, make_demos

pytestmark = [pytest.mark.faults, pytest.mark.ros]


def _pose(ns, p, q):
    msg = PoseStamped()
    msg.header.frame_id = 'wam_base'
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = (float(v) for v in q)
    return msg


class Replayer:
    """Publishes a demonstration as the driver and the detector would, paced at its own rate."""

    def __init__(self, client):
        self.tool = client.publisher('/wam/tool_pose', PoseStamped)
        self.dough = client.publisher('/dough/pose', PoseStamped)
        self.sent = 0

    def play(self, demo, *, pace: bool, stop: threading.Event | None = None) -> None:
        q = rotation_to_quaternion(demo.dough.rotation)
        next_dough = 0.0
        start = time.monotonic()
        for i, (t, x) in enumerate(zip(demo.t, demo.x)):
            if stop is not None and stop.is_set():
                return
            ns = DEFAULT_START_NS + int(round(t * 1e9))
            if t >= next_dough:
                self.dough.publish(_pose(ns, demo.dough.position, q))
                next_dough += 1 / 15
            self.tool.publish(_pose(ns, x, (1.0, 0.0, 0.0, 0.0)))
            self.sent = i + 1
            if pace:
                delay = start + (i + 1) * (demo.t[1] - demo.t[0]) - time.monotonic()
                if delay > 0:
                    time.sleep(delay)

    def acked(self) -> bool:
        return self.tool.wait_for_all_acked(
            Duration(seconds=60)
        ) and self.dough.wait_for_all_acked(Duration(seconds=60))


def _bag_of(message: str) -> str:
    return re.search(r'recording (bags/\S+?):', message).group(1)


def test_sigkill_mid_demonstration_keeps_earlier_bags_and_the_trainer_uses_the_rest(processes,
                                                                                    ros_context,
                                                                                    tmp_path):
    demos = make_demos(4, seed=31, duration=3.0, rate=100.0)
    recorder = processes.start('demo_recorder', node_command('tp_gmm_nodes.demo_recorder', params={
        'data_root': str(tmp_path), 'topics': ['/wam/tool_pose', '/dough/pose'],
        'flush_interval': 0.2}))
    client = RosClient(ros_context, 'recorder_fault_test')
    replay = Replayer(client)
    try:
        assert wait_for(lambda: recorder.output().count('subscribed to') == 2,
                        120), recorder.output()
        complete = []
        for demo in demos[:3]:
            res = client.call(Trigger, '/demo_recorder/start')
            assert res.success, res.message
            bag = _bag_of(res.message)
            replay.sent = 0
            replay.play(demo, pace=False)
            assert replay.acked()
            res = client.call(Trigger, '/demo_recorder/stop')
            assert res.success and f'/wam/tool_pose: {len(demo.t)} at' in res.message, res.message
            complete.append(bag)
        before = {bag: tree_digest(tmp_path / bag) for bag in complete}

        # The fourth demonstration streams in real time; the recorder dies half-way through it.
        res = client.call(Trigger, '/demo_recorder/start')
        assert res.success, res.message
        interrupted = _bag_of(res.message)
        stop = threading.Event()
        replay.sent = 0
        player = threading.Thread(target=replay.play, args=(demos[3],), kwargs={'pace': True,
                                                                                'stop': stop})
        player.start()
        assert wait_for(lambda: replay.sent >= 150, 60)          # 1.5 s of the 3 s demonstration
        recorder.signal(signal.SIGKILL)
        sent_at_kill = replay.sent
        assert wait_for(lambda: not recorder.running, 60)
        assert recorder.popen.returncode == -signal.SIGKILL
        stop.set()
        player.join(5)
    finally:
        client.close()

    # Earlier bags: untouched, complete, every message.
    for bag, demo in zip(complete, demos):
        assert tree_digest(tmp_path / bag) == before[bag]
        summary = inspect_bag(tmp_path / bag)
        assert summary.state == 'complete' and summary.topics['/wam/tool_pose'].count == len(
            demo.t
        )
    # The interrupted bag: readable up to the crash, the first N poses exactly.
    summary = inspect_bag(tmp_path / interrupted)
    assert summary.state == 'interrupted' and 'messages recovered' in summary.note, summary.note
    xs = np.array([[m.msg.pose.position.x, m.msg.pose.position.y, m.msg.pose.position.z]
                   for m in read_bag(tmp_path / interrupted,
                                     ['/wam/tool_pose']).topic('/wam/tool_pose')])
    assert 0 < len(xs) <= sent_at_kill, summary.note
    np.testing.assert_array_equal(xs, demos[3].x[:len(xs)])
    print(f'interrupted bag: {len(xs)} of the {sent_at_kill} tool poses sent before the SIGKILL '
          f'recovered ({summary.note})')

    # The trainer trains on the three complete bags and says which one it skipped and why.
    trainer = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'n_components': 4, 'output_path': 'models/m.npz'}))
    client = RosClient(ros_context, 'trainer_fault_test')
    try:
        res = client.call(Trigger, '/trainer/train', timeout=120)
        assert res.success, res.message
        assert '3 demonstrations' in res.message, res.message
        assert (f'skipped 1 bag:\n  {interrupted}: recording interrupted '
                f'(no metadata.yaml, mcap not finalised): {summary.message_count} messages '
                'recovered') in res.message, res.message
        assert 'set use_incomplete_bags:=true' in res.message
        assert load_model(tmp_path / 'models' / 'm.npz').training_metadata_['bags'] == complete

        # Asked to, it trains on what was recovered as well, and says so.
        params = AsyncParameterClient(client.node, 'trainer')
        assert params.wait_for_services(timeout_sec=60)
        future = params.set_parameters([Parameter('use_incomplete_bags', value=True)])
        assert wait_for(future.done, 60) and future.result().results[0].successful
        res = client.call(Trigger, '/trainer/train', timeout=120)
        assert res.success, res.message
        assert (
            '4 demonstrations' in res.message
            and f'used recovered messages of {interrupted}' in res.message
        )
        assert trainer.running
    finally:
        client.close()
    assert processes.stop('trainer') == 0, trainer.output()
