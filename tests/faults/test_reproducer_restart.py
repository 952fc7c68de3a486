"""Fault: the reproducer dies (SIGKILL) and is restarted while the rest of the system runs.

Real ``trainer`` and ``reproducer`` processes over DDS; the test plays the detector (dough
pose at 15 Hz) and the driver (tool pose at 100 Hz). The trainer trains once; the reproducer
gets the model from the transient-local ``/tp_gmm/model`` topic. After a SIGKILL a new
reproducer process (same node name, no ``model_path``) must get the current model from the
topic again, serve products for the current dough (checked against ``model.product`` for a
dough pose the dead process never saw) and run a movement, while the trainer is never asked
to train again (its log holds exactly one training).
"""
from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray
from std_srvs.srv import Trigger

from tp_gmm_core import model_from_bytes
from tp_gmm_core.tasks import Dough, task_frames
from tp_gmm_nodes.launching import node_command
from tp_gmm_runtime.messages import decode_impedance, decode_products

from fault_helpers import FakeToolPoses, dough_pose, served_products
from ros_helpers import LATCHED, Repeater, RosClient, wait_for
from synthetic_bags import make_demos, write_demo_bag

pytestmark = [pytest.mark.faults, pytest.mark.ros]


class DoughPoses(Repeater):
    """Publishes the current dough pose at 15 Hz (a detector that keeps tracking)."""

    def __init__(self, client, dough: Dough) -> None:
        self.dough = dough
        super().__init__(client.publisher('/dough/pose', type(dough_pose(0, 0, 0))),
                         lambda: dough_pose(self.dough.x, self.dough.y, self.dough.yaw), 1 / 15)


def _products_for(products, model, dough):
    A, b = task_frames(dough, 1)
    ref = served_products(model, A[0], b[0])

    def ok():
        last = products.last
        return last is not None and np.allclose(decode_products(last).means, ref.means, atol=1e-9)
    return ok


def test_restarted_reproducer_gets_the_model_again_without_retraining(processes, ros_context,
                                                                      tmp_path):
    for i, demo in enumerate(make_demos(4, seed=5, duration=3.0, rate=100.0)):
        write_demo_bag(tmp_path / 'bags' / f'demo_{i + 1:03d}', demo)
    trainer = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'n_components': 5}))
    reproducer_params = {'control_rate': 100.0, 'duration': 1.0}
    first = processes.start('reproducer', node_command('tp_gmm_nodes.reproducer',
                                                       params=reproducer_params))
    client = RosClient(ros_context, 'restart_test')
    models = client.collect('/tp_gmm/model', UInt8MultiArray, LATCHED)
    dough = DoughPoses(client, Dough(0.6, 0.05, 0.4))
    driver = FakeToolPoses(client)
    try:
        res = client.call(Trigger, '/trainer/train', timeout=120)
        assert res.success, res.message
        assert wait_for(lambda: len(models) == 1, 60)
        model = model_from_bytes(bytes(models.last.data))
        products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
        assert wait_for(_products_for(products, model, dough.dough), 120), first.output()

        first.signal(signal.SIGKILL)
        assert wait_for(lambda: not first.running, 60)
        # The system keeps running: the dough moves while no reproducer is up.
        dough.dough = Dough(0.7, -0.1, -0.6)
        time.sleep(0.5)

        second = processes.start('reproducer_restarted',
                                 node_command('tp_gmm_nodes.reproducer', params=reproducer_params))
        # Its own readiness signal (the dead one's endpoints linger in discovery): its log.
        assert second.wait_for_output('model from /tp_gmm/model: TPGMM, K=5', 120), \
            second.output()
        fresh = RosClient(ros_context, 'restart_test_fresh')
        try:
            products = fresh.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
            status = fresh.collect('/reproducer/status', String, LATCHED)
            commands = fresh.collect('/wam/impedance_command', Float64MultiArray)
            assert wait_for(_products_for(products, model, dough.dough), 60), second.output()
            assert decode_products(products.last).frames_seq == 1  # computed by the new process
            # It serves a movement as before.
            res, deadline = None, time.monotonic() + 120
            while time.monotonic() < deadline:
                try:   # the dead server may get the first request (it lingers in discovery)
                    res = fresh.call(Trigger, '/reproducer/start', timeout=10.0)
                except TimeoutError:
                    continue
                if res.success or 'driver is silent' not in res.message:
                    break
                time.sleep(0.3)   # the new process has not matched the driver's publisher yet
            assert res is not None and res.success, res
            assert wait_for(lambda: status.last.data == 'done', 60), \
                [m.data for m in status.messages]
            assert wait_for(lambda: len(commands) > 20, 60), len(commands)
            cmds = [decode_impedance(m) for m in list(commands.messages)]
            assert all(np.all(np.isfinite(c.position)) for c in cmds)
        finally:
            fresh.close()
        assert second.running and trainer.running
        assert trainer.output().count('training TPGMM from') == 1, trainer.output()
    finally:
        driver.stop()
        dough.stop()
        client.close()
