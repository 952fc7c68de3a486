"""Fault: the simulated WAM gets no CPU for a moment, as on a busy host.

``wam_sim`` in real-time mode paces each control step to the wall clock. After a stall it used
to drop the backlog as soon as it was 0.25 s behind, so every such stall during a movement cost
the simulation that time for good: the worked example measured real-time factors of 0.979 (one
or two stalls in a 10 s movement) and the simulator counted 1-15 overruns per demo. Here the
process is stopped (SIGSTOP) for ``STALL_S`` and resumed: its simulated time (the stamps of its
tool poses, simulated 0 = wall time at start-up) must catch up with the wall clock again.
"""
from __future__ import annotations

import signal
import time

import pytest
from geometry_msgs.msg import PoseStamped

from tp_gmm_nodes.launching import node_command

from ros_helpers import RosClient, sim_time, wait_for

pytestmark = [pytest.mark.faults, pytest.mark.ros, pytest.mark.sim]

STALL_S = 0.6
"""Longer than the old catch-up bound (0.25 s), shorter than the new one."""


def _behind(box) -> float:
    """Wall time of arrival minus simulated stamp of the last tool pose (s)."""
    with box.lock:
        msg, arrived = box.messages[-1], box.wall[-1]
    return arrived - sim_time(msg)


class _Arrivals:
    """Tool poses with their wall-clock arrival times (time.time, the simulator's epoch)."""

    def __init__(self) -> None:
        import threading
        self.messages: list = []
        self.wall: list[float] = []
        self.lock = threading.Lock()

    def add(self, msg) -> None:
        with self.lock:
            self.messages.append(msg)
            self.wall.append(time.time())

    def __len__(self) -> int:
        return len(self.messages)


def test_the_simulator_catches_up_with_the_wall_clock_after_a_stall(processes, ros_context):
    sim = processes.start('wam_sim', node_command('wam_sim_bridge.wam_sim', params={
        'camera_enabled': False}))
    client = RosClient(ros_context, 'sim_stall_test')
    try:
        assert sim.wait_for_output('wam_sim ready', 180), sim.output()
        box = _Arrivals()
        client.node.create_subscription(PoseStamped, '/wam/tool_pose', box.add, 100)
        assert wait_for(lambda: len(box) > 500, 120)
        # Behind by transport latency and scheduling only: the least over a second of arrivals.
        start = len(box)
        assert wait_for(lambda: len(box) > start + 500, 60)
        before = min(_behind_at(box, i) for i in range(start, len(box)))
        sim.signal(signal.SIGSTOP)
        try:
            time.sleep(STALL_S)    # the stall itself: a duration, not a wait on an event
        finally:
            sim.signal(signal.SIGCONT)
        resumed = len(box)
        assert wait_for(lambda: len(box) > resumed + 500, 60)
        caught_up = wait_for(lambda: _behind(box) < before + 0.1, 30)
        behind = _behind(box)
    finally:
        client.close()
    print(f'behind the wall clock: {before * 1e3:.1f} ms before the {STALL_S} s stall, '
          f'{behind * 1e3:.1f} ms after it')
    assert caught_up, f'still {behind - before:.3f} s behind the wall clock after the stall'
    assert processes.stop('wam_sim') == 0


def _behind_at(box, i: int) -> float:
    with box.lock:
        return box.wall[i] - sim_time(box.messages[i])
