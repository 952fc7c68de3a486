"""demo_recorder as a real process over DDS: lossless bags at 500 Hz, SIGTERM, SIGKILL, restart."""
from __future__ import annotations

import re
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from tp_gmm_nodes.bag_io import find_bags, inspect_bag, read_bag
from tp_gmm_nodes.launching import node_command

from ros_helpers import BEST_EFFORT, LATCHED, RosClient, wait_for

pytestmark = pytest.mark.ros

TOPICS = ['/wam/tool_pose', '/wam/joint_states', '/dough/pose', '/camera/image_raw',
          '/wam/mode_state']
RATE = 500.0
T0_NS = 1_700_000_000_000_000_000


def _stamp(msg, n, rate):
    ns = T0_NS + int(round(n * 1e9 / rate))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return msg


class FakeRobot:
    """Publishes like the driver and the detector: tool pose and joint states at 500 Hz, dough
    pose and a small best-effort image at 15 Hz; header stamps on a synthetic clock (n / rate)."""

    def __init__(self, client):
        self.tool = client.publisher('/wam/tool_pose', PoseStamped)
        self.joints = client.publisher('/wam/joint_states', JointState)
        self.dough = client.publisher('/dough/pose', PoseStamped)
        self.image = client.publisher('/camera/image_raw', Image, BEST_EFFORT)
        self.mode = client.publisher('/wam/mode_state', String, LATCHED)
        self.n = 0            # 500 Hz messages published so far (over every burst)
        self.n_slow = 0

    @property
    def reliable(self):
        return [self.tool, self.joints, self.dough]

    def connected(self):
        return all(p.get_subscription_count() > 0 for p in (*self.reliable, self.image, self.mode))

    def publish_for(self, seconds):
        """Publish at 500 Hz for ``seconds`` of wall time (catching up if late: counts matter)."""
        start = time.monotonic()
        first = self.n
        while True:
            k = self.n - first
            if k >= seconds * RATE:
                break
            pose = _stamp(PoseStamped(), self.n, RATE)
            pose.header.frame_id = 'wam_base'
            pose.pose.position.x = float(self.n)
            pose.pose.orientation.w = 1.0
            self.tool.publish(pose)
            js = _stamp(JointState(), self.n, RATE)
            js.name = [f'wam_j{i}' for i in range(1, 8)]
            js.position = [float(self.n)] * 7
            self.joints.publish(js)
            if self.n % 33 == 0:   # ~15 Hz
                d = _stamp(PoseStamped(), self.n, RATE)
                d.pose.position.x, d.pose.position.z, d.pose.orientation.w = 0.6, 0.02, 1.0
                self.dough.publish(d)
                img = _stamp(Image(), self.n, RATE)
                img.height, img.width, img.encoding, img.step = 48, 64, 'rgb8', 192
                img.data = bytes(48 * 192)
                self.image.publish(img)
                self.n_slow += 1
            self.n += 1
            delay = start + (k + 1) / RATE - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def all_acked(self):
        return all(p.wait_for_all_acked(Duration(seconds=60)) for p in self.reliable)

    def publish_acked(self, seconds):
        """:meth:`publish_for` ``seconds``, then wait until the recorder acknowledged every
        reliable message; the number of the first one published."""
        first = self.n
        self.publish_for(seconds)
        assert self.all_acked()
        return first


def _call(client, name):
    return client.call(Trigger, name, timeout=60.0)


def _start_demo(client, root):
    """Start a demonstration; the bag the recorder writes it into (below ``root``)."""
    res = _call(client, '/demo_recorder/start')
    assert res.success, res.message
    return root / re.search(r'recording (bags/\S+):', res.message).group(1)


def _start_retrying(client, attempts=12):
    """``start`` until answered; a late-processed earlier request shows as 'already recording'."""
    for _ in range(attempts):
        try:
            res = client.call(Trigger, '/demo_recorder/start', timeout=10.0)
        except TimeoutError:
            continue
        assert res.success or res.message.startswith('already recording'), res.message
        return re.search(r'recording (bags/\S+?):? ', res.message + ' ').group(1).rstrip(';')
    raise TimeoutError('/demo_recorder/start never answered')


def _tool_x(bag):
    return np.array([m.msg.pose.position.x for m in read_bag(bag,
                                                             ['/wam/tool_pose']).topic('/wam/tool_pose')])


def _start_recorder(processes, root, name='demo_recorder'):
    return processes.start(name, node_command('tp_gmm_nodes.demo_recorder', params={
        'data_root': str(root), 'bag_dir': 'bags', 'topics': TOPICS, 'flush_interval': 0.2}),
        cwd=root)


def test_recorder_bags_hold_every_message_and_survive_sigterm_and_sigkill(processes, ros_context,
                                                                          tmp_path):
    proc = _start_recorder(processes, tmp_path)
    client = RosClient(ros_context)
    robot = FakeRobot(client)
    try:
        mode = String(data='hold')
        robot.mode.publish(mode)
        assert wait_for(robot.connected, 120), proc.output()
        assert wait_for(lambda: proc.output().count('subscribed to') == len(TOPICS),
                        60), proc.output()

        # ---- 1. a demonstration: every published message is in the bag, at the expected rates.
        first = _start_demo(client, tmp_path)
        slow0 = robot.n_slow
        n0 = robot.publish_acked(2.0)
        res = _call(client, '/demo_recorder/stop')
        assert res.success and res.message.startswith(f'closed bags/{first.name}:'), res.message
        published, slow = robot.n - n0, robot.n_slow - slow0
        summary = inspect_bag(first)
        assert summary.state == 'complete' and summary.storage == 'mcap'
        counts = {t: s.count for t, s in summary.topics.items()}
        assert set(counts) == set(TOPICS)
        assert counts['/wam/tool_pose'] == published and counts['/wam/joint_states'] == published
        assert counts['/dough/pose'] == slow
        assert 0 < counts['/camera/image_raw'] <= slow  # best effort: matched, not guaranteed
        assert counts['/wam/mode_state'] == 1                  # latched value written at the start
        read = read_bag(first, ['/wam/tool_pose', '/wam/joint_states', '/dough/pose',
                                '/wam/mode_state'])
        xs = np.array([m.msg.pose.position.x for m in read.topic('/wam/tool_pose')])
        np.testing.assert_array_equal(xs, np.arange(n0, n0 + published))   # in order, none missing
        for topic, nominal in (('/wam/tool_pose', RATE), ('/wam/joint_states', RATE),
                               ('/dough/pose', RATE / 33)):
            stamps = np.array(
                [
                    m.msg.header.stamp.sec * 10**9 + m.msg.header.stamp.nanosec
                    for m in read.topic(topic)
                ]
            )
            assert (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9) == pytest.approx(nominal,
                                                                                          rel=1e-3)
            received = np.array([m.timestamp for m in read.topic(topic)])
            assert np.all(np.diff(received) >= 0)
            print(f'{topic}: {len(stamps)} messages, receive rate '
                  f'{(len(received) - 1) / ((received[-1] - received[0]) * 1e-9):.1f} Hz')
        assert read.topic('/wam/mode_state')[0].msg.data == 'hold'
        assert f'/wam/tool_pose: {published} at' in res.message

        # ---- 2. SIGTERM in the middle of a demonstration: the bag is closed properly, exit 0.
        second = _start_demo(client, tmp_path)
        n1 = robot.publish_acked(0.5)
        proc.signal(signal.SIGTERM)
        assert wait_for(lambda: not proc.running, 60)
        assert proc.popen.returncode == 0, proc.output()
        assert inspect_bag(second).state == 'complete'
        np.testing.assert_array_equal(_tool_x(second), np.arange(n1, robot.n))

        # ---- 3. SIGKILL in the middle of a demonstration (after the peers forgot the first
        # recorder: it left cleanly, so no acknowledgement waits on a dead reader).
        proc = _start_recorder(processes, tmp_path, name='demo_recorder_2')
        assert wait_for(lambda: proc.output().count('subscribed to') == len(TOPICS),
                        120), proc.output()
        third = _start_demo(client, tmp_path)
        n2 = robot.publish_acked(1.0)
        assert wait_for(lambda: third.joinpath(f'{third.name}.mcap').stat().st_size > 20_000, 60)
        proc.signal(signal.SIGKILL)
        assert wait_for(lambda: not proc.running, 60)
        for bag, n in ((first, published), (second, n2 - n1)):
            assert (
                inspect_bag(bag).state == 'complete'
                and inspect_bag(bag).topics['/wam/tool_pose'].count == n
            )
        interrupted = inspect_bag(third)
        assert interrupted.state == 'interrupted' and 'messages recovered' in interrupted.note
        xs = _tool_x(third)
        assert 0 < len(xs) <= robot.n - n2
        np.testing.assert_array_equal(xs, np.arange(n2,
                                                    n2 + len(xs)))    # a prefix, up to the crash

        # ---- 4. restart: the interrupted bag is reported and kept, the next bag gets a new name.
        proc = _start_recorder(processes, tmp_path, name='demo_recorder_3')
        assert proc.wait_for_output(f'bags/{third.name}: recording interrupted', 120), \
            proc.output()
        # The killed recorder's services stay in discovery until its lease expires (~20 s), so a
        # request may reach only the dead server: wait for the new one, and retry if unanswered.
        wait_for(lambda: client.node.count_services('/demo_recorder/start') >= 2
                 and client.node.count_services('/demo_recorder/stop') >= 2, 60)
        fourth = tmp_path / _start_retrying(client)
        assert fourth.name.endswith('_004')
        res = _call(client, '/demo_recorder/stop')
        assert res.success, res.message
        assert [b.name for b in find_bags(tmp_path / 'bags')[0]] == [p.name for p in (first,
                                                                                      second,
                                                                                      third,
                                                                                      fourth)]
        assert (
            inspect_bag(third).state == 'interrupted' and inspect_bag(fourth).state == 'complete'
        )
    finally:
        client.close()


def test_recorder_refuses_a_bag_dir_outside_the_data_root(processes, tmp_path):
    """A bad parameter ends the recorder at start-up: exit code 2 and one line naming it."""
    proc = processes.start('demo_recorder', node_command('tp_gmm_nodes.demo_recorder', params={
        'data_root': str(tmp_path / 'root'), 'bag_dir': '../escape'}))
    assert proc.popen.wait(60) == 2, proc.output()
    assert "invalid parameters: bag_dir '../escape' resolves to" in proc.output()
    assert 'outside data_root' in proc.output() and 'Traceback' not in proc.output()
    assert not (tmp_path / 'escape').exists()
