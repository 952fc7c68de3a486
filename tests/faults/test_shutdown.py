"""Every node stops with exit code 0 on SIGINT/SIGTERM, whatever it is doing and however often.

``ros2 launch`` with stdin not a tty forwards SIGINT while the terminal's process group gets
one too: every node receives two, and Ctrl-C pressed twice does the same (issue 15). The
second signal must not break the cleanup: a bag being recorded must be closed completely.
And a signal that lands while the executor is taking a message must not turn into a crash
(issue 13: ``take_message`` raising while the context shuts down).

* ``test_a_burst_of_signals_during_work``: the five nodes at work together (the simulator
  with its camera, the detector tracking, the recorder recording, the reproducer moving, the
  trainer in EM), then SIGINT every 10 ms to each until it exits: exit 0, no traceback,
  and the bag complete (metadata.yaml, finalised mcap) with every tool pose up to the end.
* ``test_an_executor_failure_while_stopping_is_part_of_stopping``: each node's real ``main``
  with the executor made to raise rclpy's ``take_message`` error once the context is shut
  down (what a message taken during shutdown does): SIGINT or SIGTERM still gives exit 0.
"""
from __future__ import annotations

import signal
import sys
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from tp_gmm_nodes.bag_io import inspect_bag, read_bag
from tp_gmm_nodes.launching import node_command

from fault_helpers import small_model
from ros_helpers import LATCHED, RosClient, sim_time, start_reproducer, wait_for, wait_sim_time
from synthetic_bags import make_demos, write_demo_bag

pytestmark = [pytest.mark.ros, pytest.mark.faults]

READY = {
    'wam_sim_bridge.wam_sim': 'wam_sim ready',
    'tp_gmm_nodes.dough_detector': 'waiting for /camera/image_raw',
    'tp_gmm_nodes.demo_recorder': 'ready: bags go to',
    'tp_gmm_nodes.trainer': 'ready: call ~/train',
    'tp_gmm_nodes.reproducer': 'ready: idle',
}


def _signal_until_exit(procs, sig=signal.SIGINT, every=0.01, timeout=60.0):
    """Send ``sig`` to every running process every ``every`` s until all have exited."""
    deadline = time.monotonic() + timeout
    while any(p.running for p in procs) and time.monotonic() < deadline:
        for p in procs:
            p.signal(sig)
        time.sleep(every)
    return {p.name: p.popen.poll() for p in procs}


def _train_in_background(client):
    """Call /trainer/train; stopped by the signals, the trainer never answers: that is expected."""
    try:
        client.call(Trigger, '/trainer/train', timeout=120)
    except Exception:
        pass


@pytest.mark.sim
@pytest.mark.slow
def test_a_burst_of_signals_during_work(processes, ros_context, tmp_path):
    model = tmp_path / 'model.npz'
    small_model(model)
    for i, demo in enumerate(make_demos(4, seed=2, duration=3.0, rate=100.0)):
        write_demo_bag(tmp_path / 'demos' / f'demo_{i + 1:03d}', demo)
    procs = [
        processes.start('wam_sim', node_command('wam_sim_bridge.wam_sim',
                                                params={'dough_x': 0.6})),
        processes.start('dough_detector', node_command('tp_gmm_nodes.dough_detector')),
        processes.start('demo_recorder', node_command('tp_gmm_nodes.demo_recorder', params={
            'data_root': str(tmp_path), 'bag_dir': 'bags', 'flush_interval': 0.2})),
        processes.start('reproducer', node_command('tp_gmm_nodes.reproducer', params={
            'model_path': str(model), 'use_sim_time': True})),
        processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
            'data_root': str(tmp_path), 'bag_dir': 'demos', 'n_components': 8, 'tol': 0.0,
            'max_iter': 10_000_000, 'log_every': 20})),
    ]
    client = RosClient(ros_context)
    status = client.collect('/dough/status', String, LATCHED)
    moving = client.collect('/reproducer/status', String, LATCHED)
    tool = client.collect('/wam/tool_pose', PoseStamped)
    products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
    try:
        assert wait_for(lambda: status.last.data == 'tracking', 180), procs[1].output()
        assert wait_for(lambda: procs[2].output().count('subscribed to') == 3,
                        120), procs[2].output()
        res = client.call(Trigger, '/demo_recorder/start', timeout=60)
        assert res.success, res.message
        bag = tmp_path / res.message.split()[1].rstrip(':')
        assert wait_for(lambda: len(tool) > 0, 60)
        recording_from = sim_time(tool.last)
        # a start needs the dough: wait until the reproducer has its products (a loaded host
        # delivers the detector's first pose to it later than to this client)
        assert wait_for(lambda: len(products) > 0, 120), procs[3].output()
        res = start_reproducer(client, timeout=120)
        assert res.success, res.message
        threading.Thread(target=_train_in_background, args=(client,), daemon=True).start()
        assert procs[4].wait_for_output('EM K=8 iteration 20', 120), procs[4].output()
        assert wait_for(lambda: moving.last.data == 'moving', 60)
        wait_sim_time(tool, 1.5, since=recording_from)      # over 1 s of poses in the bag
    finally:
        client.close()
    codes = _signal_until_exit(procs)
    for p in procs:
        assert codes[p.name] == 0, f'{p.name} exited {codes[p.name]}:\n{p.output()[-3000:]}'
        assert 'Traceback' not in p.output(), p.output()[-3000:]
    summary = inspect_bag(bag)
    assert summary.state == 'complete' and (bag / 'metadata.yaml').is_file(), summary.note
    stamps = np.array([m.msg.header.stamp.sec + 1e-9 * m.msg.header.stamp.nanosec
                       for m in read_bag(bag, ['/wam/tool_pose']).topic('/wam/tool_pose')])
    assert len(stamps) > 500                                   # > 1 s at 500 Hz
    np.testing.assert_allclose(np.diff(stamps), 0.002, atol=2e-4)   # not one tool pose missing


FAULT = '''
import runpy, sys
import rclpy.executors as ex

def inject(cls, name):
    original = getattr(cls, name)
    def spin(self, *args, **kwargs):
        try:
            original(self, *args, **kwargs)
        finally:
            if not self._context.ok():   # what take_message does when the context shuts down
                raise RuntimeError("Unable to convert call argument '0' to Python object")
    setattr(cls, name, spin)

for cls in (ex.SingleThreadedExecutor, ex.MultiThreadedExecutor):
    for name in ('spin_once', 'spin_once_until_future_complete'):   # run_node spins with either
        inject(cls, name)
sys.argv = [sys.argv[1]] + sys.argv[2:]
runpy.run_module(sys.argv[0], run_name='__main__', alter_sys=True)
'''


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('module', list(READY))
def test_an_executor_failure_while_stopping_is_part_of_stopping(processes, tmp_path, module, sig):
    params = {'camera_enabled': False} if module.endswith('wam_sim') else {}
    if module.endswith(('trainer', 'demo_recorder')):
        params['data_root'] = str(tmp_path)
    cmd = node_command(module, params=params)
    cmd[1:3] = ['-c', FAULT, module]            # python -c FAULT <module> [--ros-args ...]
    proc = processes.start(module.rsplit('.', 1)[1], cmd, cwd=tmp_path)
    assert proc.wait_for_output(READY[module], 120), proc.output()
    proc.signal(sig)
    assert proc.popen.wait(60) == 0, proc.output()[-3000:]
    assert 'Traceback' not in proc.output(), proc.output()[-3000:]
    assert sys.executable == cmd[0]
