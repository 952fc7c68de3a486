"""Fault: the recorder gets no CPU for seconds while the simulated WAM demonstrates.

On a loaded host the worked example's bag of a demonstration held 5096 of the 5189 tool poses
the simulator published (``make test`` beside two busy processes): a reliable writer keeps only
its history depth of samples for a reader that has not acknowledged them, and the simulator's
was 1000 (2 s at 500 Hz). Here the ``demo_recorder`` process is stopped (SIGSTOP) while the
simulated teacher's demonstration streams, for as many tool poses as the test's own subscriber
counts (``FROZEN_POSES``, more than that old depth and well within the new one), then resumed.
Checked on the bag: every tool pose of the demonstration, without a gap in the simulated
stamps, up to the last one published before the teach service answered. Without the deeper
history this failed (1500 of 5000 missing after the freeze); with it the recorder catches up
from the simulator's retransmissions.

The second test stops the recorder for the demonstration's end instead and calls its stop the
moment it runs again, as an operator does once the teach service answers: messages published
before the stop request but not yet delivered (the retransmissions) still belong in the bag.
The stop waits for them (until every streaming topic delivers a message published after the
request, at most ``stop_grace``); without that wait the bag ended early.
"""
from __future__ import annotations

import signal
import threading

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from std_srvs.srv import Trigger

from tp_gmm_nodes.bag_io import read_bag
from tp_gmm_nodes.launching import node_command

from ros_helpers import RosClient, sim_time, wait_for

pytestmark = [pytest.mark.faults, pytest.mark.ros, pytest.mark.sim, pytest.mark.slow]

TEACH_S = 8.0
RATE = 500.0
FROZEN_POSES = 2000
"""Tool poses the simulator publishes while the recorder is stopped (4 s at 500 Hz)."""


def _start(processes, tmp_path):
    sim = processes.start('wam_sim', node_command('wam_sim_bridge.wam_sim', params={
        'camera_enabled': False, 'teach_duration': TEACH_S, 'control_rate': RATE}))
    recorder = processes.start('demo_recorder', node_command('tp_gmm_nodes.demo_recorder', params={
        'data_root': str(tmp_path), 'topics': ['/wam/tool_pose']}))
    assert sim.wait_for_output('wam_sim ready', 180), sim.output()
    assert wait_for(lambda: 'subscribed to /wam/tool_pose' in recorder.output(),
                    120), recorder.output()
    return sim, recorder


def _record(client):
    """The test's own collector of the tool poses, streaming; the recorder started."""
    seen = client.collect('/wam/tool_pose', PoseStamped)
    assert wait_for(lambda: len(seen) > 0, 60)
    started = client.call(Trigger, '/demo_recorder/start')
    assert started.success, started.message
    return seen


def _freeze(recorder, seen) -> None:
    """The recorder stopped (SIGSTOP) while the simulator publishes FROZEN_POSES tool poses."""
    recorder.signal(signal.SIGSTOP)
    try:
        frozen_from = len(seen)
        assert wait_for(lambda: len(seen) - frozen_from >= FROZEN_POSES, 300), len(seen)
    finally:
        recorder.signal(signal.SIGCONT)


def _bag_stamps(tmp_path, stopped):
    bags = sorted((tmp_path / 'bags').iterdir())
    assert len(bags) == 1, (bags, stopped.message)
    return np.array([m.msg.header.stamp.sec + 1e-9 * m.msg.header.stamp.nanosec
                     for m in read_bag(bags[0], ['/wam/tool_pose']).topic('/wam/tool_pose')])


def test_a_recorder_starved_mid_demonstration_keeps_every_tool_pose(processes, ros_context,
                                                                     tmp_path):
    sim, recorder = _start(processes, tmp_path)
    client = RosClient(ros_context, 'starved_recorder_test')
    try:
        seen = _record(client)
        answers: list = []
        teach = threading.Thread(target=lambda: answers.append(
            client.call(Trigger, '/wam_sim/teach', timeout=TEACH_S * 30 + 60)))
        teach.start()
        assert wait_for(lambda: 'teacher demonstration started' in sim.output(), 60)
        _freeze(recorder, seen)
        teach.join(timeout=TEACH_S * 30 + 90)
        assert answers and answers[0].success, answers
        last_published = sim_time(seen.last)
        stopped = client.call(Trigger, '/demo_recorder/stop', timeout=120)
        assert stopped.success, stopped.message
    finally:
        client.close()
    stamps = _bag_stamps(tmp_path, stopped)
    steps = np.diff(stamps)
    print(f'{len(stamps)} tool poses in the bag over {stamps[-1] - stamps[0]:.2f} s simulated; '
          f'largest gap {steps.max() * 1e3:.1f} ms; {stopped.message}')
    assert steps.max() < 1.5 / RATE, f'a gap of {steps.max():.3f} s in the recorded tool poses'
    assert stamps[-1] >= last_published - 1.5 / RATE, (stamps[-1], last_published)
    assert len(stamps) > TEACH_S * RATE


def test_a_stop_right_after_a_starved_end_keeps_the_messages_still_in_flight(processes,
                                                                            ros_context,
                                                                            tmp_path):
    sim, recorder = _start(processes, tmp_path)
    client = RosClient(ros_context, 'starved_stop_test')
    try:
        seen = _record(client)
        first = len(seen)
        assert wait_for(lambda: len(seen) - first >= 1000, 120)       # 2 s recorded normally
        _freeze(recorder, seen)
        last_published = sim_time(seen.last)       # before the stop request
        stopped = client.call(Trigger, '/demo_recorder/stop', timeout=120)
        assert stopped.success, stopped.message
    finally:
        client.close()
    stamps = _bag_stamps(tmp_path, stopped)
    steps = np.diff(stamps)
    behind = 1e3 * (last_published - stamps[-1])
    print(f'{len(stamps)} tool poses in the bag, the last {behind:.1f} ms before the last one '
          f'published before the stop; {stopped.message}')
    assert steps.max() < 1.5 / RATE, f'a gap of {steps.max():.3f} s in the recorded tool poses'
    assert stamps[-1] >= last_published - 1.5 / RATE, (stamps[-1], last_published)
