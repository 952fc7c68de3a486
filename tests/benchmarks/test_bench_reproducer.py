"""The reproducer benchmark: its command line, and a measuring side that waits on the products
it expects, not on a clock (its runs over DDS are the fault suite's)."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from bench_reproducer import parse_params


def test_param_values_are_typed_as_ros_reads_them_from_the_command_line():
    # '-p visualisation_rate:=0.5' is a double for ROS: --param must pass the same type
    # (a quoted '0.5' string made the reproducer refuse to start).
    params = parse_params(['visualisation_rate=0.5', 'path_steps=20', 'orientation=model',
                           'frame_topics=["", /a, /b]', 'use_clock=wall'])
    assert params == {'visualisation_rate': 0.5, 'path_steps': 20, 'orientation': 'model',
                      'frame_topics': ['', '/a', '/b'], 'use_clock': 'wall'}


def test_a_param_without_a_value_is_refused_with_the_form_to_use():
    with pytest.raises(ValueError, match='NAME=VALUE'):
        parse_params(['visualisation_rate'])


def _products_message(stamp: float):
    from tp_gmm_runtime.messages import encode_products
    return encode_products(np.ones(1), np.zeros((1, 3)), np.eye(3)[None], frames_stamp=stamp,
                           frames_seq=1, n_frames=2)


def test_the_probe_waits_for_the_products_of_a_given_pose(ros_context):
    """Products that come 2 s late (a busy machine) are waited for, up to the deadline."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from tp_gmm_runtime import qos

    from bench_reproducer import _Probe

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


@pytest.mark.ros
@pytest.mark.slow
def test_the_benchmark_runs_beside_a_live_view_with_a_subscribed_client(ros_domain, tmp_path):
    """``--live-view``: the view and a Foxglove client run beside the reproducer, the client
    receives the scene, and the tick is measured (the figures themselves are only printed)."""
    from bench_reproducer import run
    result = run(rate=50.0, seconds=4.0, moving=True, live_view=True, domain=ros_domain,
                 work=tmp_path)
    print('\n'.join(result.lines()))
    assert result.alive and result.latency_ms.size > 0
    assert result.tick_ms is not None and result.tick_ms.size > 100   # 200 Hz for 4 s
    assert 'channels subscribed' in result.live_view
    received = int(result.live_view.split(' messages')[0].rsplit(' ', 1)[1])
    assert received > 0, result.live_view


def test_the_benchmark_steers_a_running_movement_and_times_the_answers(ros_domain, tmp_path):
    """``--steer``: steering messages during a movement are answered by the re-planned
    reproducer, and their latency is measured (the figures themselves are only printed)."""
    from bench_reproducer import run
    result = run(rate=20.0, seconds=2.0, task='place', steer=True, domain=ros_domain,
                 work=tmp_path)
    print('\n'.join(result.lines()))
    assert result.alive and result.n_steer == 40
    assert result.steer_ms is not None and 0 < result.steer_ms.size <= result.n_steer
    assert np.all(result.steer_ms > 0)
    assert any('via-point to re-planned movement' in line for line in result.lines())
