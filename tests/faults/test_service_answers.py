"""Service answers on a busy host: every node waits for a caller's reply reader matched late.

rmw_fastrtps sends a service response only once the node's response writer has matched the
caller's reply reader, waiting for that at most the writer's ``max_blocking_time``: 100 ms by
default, less than discovery takes on a starved host, and the answer was lost (``failed to
send response (timeout)``; ``tests/faults/test_recorder_killed.py`` failed so in two of four
loaded ``make test`` runs). Every node now loads the suite's Fast DDS profile
(``tp_gmm_nodes.dds_profile``), which raises it to ``SERVICE_MAX_BLOCKING_S``.

The test makes that late match certain instead of waiting for a starved host to produce it:
its caller's reply reader asks for a deadline no node's response writer offers, so it never
matches (its request writer does, and the request arrives). Each node of the suite, as a real
process, takes the request and waits for that reader: it gives up (the warning) only
``SERVICE_MAX_BLOCKING_S`` after the call, not 100 ms. ``elapsed >= MIN_WAIT`` is a lower
bound the profile guarantees however loaded the host (the node cannot give up before its
limit), so it cannot fail spuriously; without the profile it failed here (0.13 s).
"""
from __future__ import annotations

import time

import pytest
from rcl_interfaces.srv import GetParameters
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy

from tp_gmm_nodes.dds_profile import SERVICE_MAX_BLOCKING_S
from tp_gmm_nodes.launching import node_command

from ros_helpers import RosClient, wait_for

pytestmark = [pytest.mark.faults, pytest.mark.ros]

GAVE_UP = 'failed to send response (timeout)'
MIN_WAIT = 2.0
"""Seconds a node must have waited for the reply reader (20x the 100 ms default)."""
NEVER_MATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           deadline=Duration(seconds=100))
"""A caller whose reply reader requests a deadline: no response writer offers one."""


def _nodes(tmp_path):
    """Every node of the suite that answers services, with parameters that start it alone."""
    return {
        'trainer': ('tp_gmm_nodes.trainer', {'data_root': str(tmp_path)}),
        'demo_recorder': ('tp_gmm_nodes.demo_recorder', {'data_root': str(tmp_path)}),
        'reproducer': ('tp_gmm_nodes.reproducer', {}),
        'dough_detector': ('tp_gmm_nodes.dough_detector', {}),
        'wam_sim': ('wam_sim_bridge.wam_sim', {'camera_enabled': False}),
    }


@pytest.mark.sim
@pytest.mark.slow
def test_every_node_waits_for_a_reply_reader_matched_late(processes, ros_context, tmp_path):
    procs = {name: processes.start(name, node_command(module, params=params), cwd=tmp_path)
             for name, (module, params) in _nodes(tmp_path).items()}
    client = RosClient(ros_context, 'late_reader_test')
    try:
        # Made first: once a node has answered the normal callers below, whose request writers
        # were announced after these, it has matched these callers' request writers too.
        late = {name: client.node.create_client(GetParameters, f'/{name}/get_parameters',
                                                qos_profile=NEVER_MATCHED) for name in procs}
        for name in procs:     # up and answering a normal caller
            answer = client.call(GetParameters, f'/{name}/get_parameters',
                                 GetParameters.Request(names=['use_sim_time']), timeout=180)
            assert answer.values, name
        sent = time.monotonic()
        for c in late.values():
            c.call_async(GetParameters.Request(names=['use_sim_time']))
        gave_up = {}
        assert wait_for(lambda: all(_gave_up(p, gave_up, name, sent) for name, p in procs.items()),
                        180), {n: p.output()[-2000:] for n, p in procs.items() if n not in gave_up}
    finally:
        client.close()
    print('waited for the reply reader: ' + ', '.join(f'{n} {s:.2f} s' for n, s in
                                                      gave_up.items()))
    for name, elapsed in gave_up.items():
        assert elapsed >= MIN_WAIT, f'{name} gave up after {elapsed:.2f} s'
    assert MIN_WAIT < SERVICE_MAX_BLOCKING_S
    for name in procs:
        assert processes.stop(name) == 0, procs[name].output()[-3000:]


def _gave_up(proc, seen: dict, name: str, sent: float) -> bool:
    if name not in seen and GAVE_UP in proc.output():
        seen[name] = time.monotonic() - sent
    return name in seen
