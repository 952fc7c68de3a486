"""The latency benchmark's measuring side waits on the products it expects, not on a clock."""
from __future__ import annotations

import threading
import time

import numpy as np


def _products_message(stamp: float):
    from tp_gmm_nodes.messages import encode_products
    return encode_products(np.ones(1), np.zeros((1, 3)), np.eye(3)[None], frames_stamp=stamp,
                           frames_seq=1, n_frames=2)


def test_the_probe_waits_for_the_products_of_a_given_pose(ros_context):
    """Products that come 2 s late (a busy machine) are waited for, up to the deadline."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from tp_gmm_nodes import qos
    from tp_gmm_nodes.bench_reproducer import _Probe

    probe = _Probe(ros_context, [])
    node = rclpy.create_node('late_products', context=ros_context)
    pub = node.create_publisher(Float64MultiArray, '/tp_gmm/products', qos.LATCHED)
    try:
        stamp = time.time()
        assert not probe.wait_for_products(stamp, timeout=0.5)        # nothing yet
        timer = threading.Timer(2.0, lambda: pub.publish(_products_message(stamp)))
        timer.start()
        start = time.monotonic()
        assert probe.wait_for_products(stamp, timeout=120.0)
        assert time.monotonic() - start >= 1.0     # it really waited for the late message
        assert not probe.wait_for_products(stamp + 1.0, timeout=0.2)  # another pose's
    finally:
        probe.close()
        node.destroy_node()
