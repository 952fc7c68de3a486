"""The whole path trainer -> model file -> reproducer, as real processes over DDS.

Demonstrations of 5.00 s give a 5.00 s movement with ``duration: 0`` (the default): the
trainer writes the demonstrations' durations and ``t_max`` into the model's training
record, the reproducer reads them. Before, the trainer wrote neither and the reproducer
fell back to an estimate from the components (4.77 to 4.97 s).
"""
from __future__ import annotations

import pytest
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray
from std_srvs.srv import Trigger

from tp_gmm_core import model_from_bytes, read_header
from tp_gmm_nodes.launching import node_command

from fault_helpers import FakeToolPoses, dough_pose
from ros_helpers import LATCHED, RosClient, start_reproducer, wait_for
from synthetic_bags import make_demos, write_demo_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_demonstrations_of_5_s_give_a_5_s_movement(processes, ros_context, tmp_path):
    for i, demo in enumerate(make_demos(4, seed=13, duration=5.0, rate=100.0)):
        write_demo_bag(tmp_path / 'bags' / f'demo_{i + 1:03d}', demo)
    trainer = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'output_path': 'models/m.npz'}))
    reproducer = processes.start('reproducer', node_command('tp_gmm_nodes.reproducer'))
    client = RosClient(ros_context)
    models = client.collect('/tp_gmm/model', UInt8MultiArray, LATCHED)
    products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
    status = client.collect('/reproducer/status', String, LATCHED)
    dough_pub = client.publisher('/dough/pose', PoseStamped)
    driver = FakeToolPoses(client)
    try:
        res = client.call(Trigger, '/trainer/train', timeout=300)
        assert res.success, res.message + trainer.output()[-3000:]
        assert ' chosen by cv among 2..20 (leave-one-out RMSE ' in res.message   # the default
        assert 'cv: K=2: leave-one-out RMSE' in trainer.output()                # progress, logged
        assert wait_for(lambda: len(models) == 1, 10)
        training = read_header(bytes(models.last.data))['training']
        assert training['durations'] == pytest.approx([5.0] * 4) and training['t_max'] == 5.0
        k = model_from_bytes(bytes(models.last.data)).n_components

        assert wait_for(lambda: status.last is not None
                        and status.last.data == 'idle: model loaded', 30), reproducer.output()
        assert reproducer.wait_for_output(f'TPGMM, K={k}, duration 5.00 s, retrieval lqt '
                                          '(double integrator tracking product-gmr', 10)
        assert wait_for(lambda: (dough_pub.publish(dough_pose(0.62, 0.05, 0.4)),
                                 len(products) > 0)[1], 10)
        assert driver.wait_matched()
        res = start_reproducer(client)
        assert res.success, res.message
        assert res.message.startswith(f'started: 5.00 s movement, TPGMM K={k}, '
                                      'retrieval lqt (double integrator'), res.message
        assert client.call(Trigger, '/reproducer/stop').success
    finally:
        driver.stop()
        client.close()
    assert processes.stop('reproducer') == 0, reproducer.output()
    assert processes.stop('trainer') == 0, trainer.output()
