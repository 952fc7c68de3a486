"""Fault: the robot driver (the PyBullet bridge) stops publishing, and commands stop arriving.

Real ``wam_sim`` (PyBullet WAM, real time, camera off) and ``reproducer`` processes; the test
plays the detector (a fixed dough pose on the simulator's dough). A cable drop is played by
freezing a process with SIGSTOP (it stays alive but sends and takes nothing) and SIGCONT.

1. The bridge goes silent during a movement: the reproducer reports it (log and status
   ``paused: robot driver silent``) and sends no command while it lasts; when the bridge is
   back, it says so and commands resume.
2. The reproducer goes silent during a movement (commands stop arriving): the bridge reports
   ``holding position: no impedance command for 0.2 s`` and the robot stops moving, although
   it was moving just before.
"""
from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64MultiArray, String

from tp_gmm_nodes.launching import node_command
from tp_gmm_runtime.messages import decode_impedance

from fault_helpers import dough_pose, start_small_model_reproducer
from ros_helpers import (
    LATCHED,
    RosClient,
    collect_sent,
    sim_time,
    start_reproducer,
    wait_for,
    wait_sim_time,
)

pytestmark = [pytest.mark.faults, pytest.mark.ros, pytest.mark.sim, pytest.mark.slow]


def _positions(box, since: float, until: float = float('inf')) -> np.ndarray:
    """Tool positions stamped (simulated time) from ``since`` to ``until``."""
    with box.lock:
        msgs = list(box.messages)
    return np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                     for m in msgs if since <= sim_time(m) <= until]).reshape(-1, 3)



def test_reproducer_pauses_while_the_bridge_is_silent_and_the_bridge_holds_without_commands(
        processes, ros_context, tmp_path):
    sim = processes.start('wam_sim', node_command('wam_sim_bridge.wam_sim', params={
        'real_time': True, 'camera_enabled': False}))
    rep = start_small_model_reproducer(processes, tmp_path, 12.0, driver_timeout=0.3)
    client = RosClient(ros_context, 'bridge_fault_test')
    try:
        tool = client.collect('/wam/tool_pose', PoseStamped)
        commands = collect_sent(client, '/wam/impedance_command', Float64MultiArray)
        status = collect_sent(client, '/reproducer/status', String, LATCHED)
        dough = client.publisher('/dough/pose', PoseStamped)
        assert sim.wait_for_output('wam_sim ready', 120), sim.output()
        assert wait_for(lambda: 'model loaded' in status.last.data, 120), rep.output()
        assert wait_for(lambda: len(tool) > 100, 60), sim.output()
        # the simulator's default dough: (0.6, 0.0), yaw 0, top surface at z = 0.02
        products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
        assert wait_for(lambda: (dough.publish(dough_pose(0.6, 0.0, 0.0)), len(products) > 0)[1],
                        60)
        res = start_reproducer(client)
        assert res.success, res.message
        assert wait_for(lambda: len(commands) > 50, 60)

        # ---- 1. the bridge goes silent: no command while it is, resumed when it is back.
        sim.signal(signal.SIGSTOP)
        try:
            assert rep.wait_for_output('robot driver silent', 60), rep.output()
            assert wait_for(lambda: status.last.data == 'paused: robot driver silent',
                            60), status.last.data
            paused = status.sent[-1]
            time.sleep(2.0)     # the driver stays silent; the reproducer must send nothing
            resumed = time.time()
        finally:
            sim.signal(signal.SIGCONT)
        # By the time they were sent (commands may land late on a loaded host): none while the
        # driver was silent.
        n_silent = len(commands)
        assert commands.sent[0] < paused < resumed < commands.sent[0] + 600   # one clock
        late = [t for t in list(commands.sent) if paused < t < resumed]
        assert not late, f'{len(late)} commands were sent to a silent driver'
        assert rep.wait_for_output('robot driver is back: resuming the movement', 60), \
            rep.output()
        assert wait_for(lambda: len(commands) > n_silent + 50, 60)
        assert wait_for(lambda: status.last.data == 'moving', 60), status.last.data

        # ---- 2. commands stop arriving: the bridge holds and the robot stops.
        end = wait_sim_time(tool, 0.5) + 0.5               # 0.5 s of movement, simulated time
        moving = _positions(tool, end - 0.5, end)
        travelled = float(np.linalg.norm(np.diff(moving, axis=0), axis=1).sum())
        rep.signal(signal.SIGSTOP)
        try:
            assert sim.wait_for_output('holding position: no impedance command for 0.2 s',
                                       60), sim.output()
            # from the newest pose at the log line (the client may lag a little behind it)
            held_at = wait_sim_time(tool, 2.0)             # 1 s to settle, then 1 s held
            still = _positions(tool, held_at + 1.0, held_at + 2.0)
            spread = float(np.linalg.norm(still - still.mean(axis=0), axis=1).max())
            assert len(still) > 200, 'the bridge stopped publishing'
            print(f'tool travelled {travelled * 1000:.1f} mm in the 0.5 s before the commands '
                  f'stopped; {spread * 1000:.3f} mm spread while holding')
            assert travelled > 0.005, 'the robot was not moving before the commands stopped'
            assert spread < 0.001, (
                f'the robot kept moving without commands ({spread * 1000:.2f} mm)'
            )
        finally:
            rep.signal(signal.SIGCONT)
        assert all(
            np.all(np.isfinite(decode_impedance(m).position)) for m in list(commands.messages)
        )
        assert sim.running and rep.running
    finally:
        client.close()
    assert processes.stop('reproducer') == 0, rep.output()
    assert processes.stop('wam_sim') == 0, sim.output()
