"""Service answers on a busy host: every node waits for a caller's reply reader matched late.

rmw_fastrtps sends a service response only once the node's response writer has matched the
caller's reply reader, waiting for that at most the writer's ``max_blocking_time``: 100 ms by
default, less than discovery takes on a starved host, and the answer was lost (``failed to
send response (timeout)``; ``tests/faults/test_recorder_killed.py`` failed so in two of four
loaded ``make test`` runs). Every node now loads the suite's Fast DDS profile
(``tp_gmm_runtime.dds_profile``), which raises it to ``SERVICE_MAX_BLOCKING_S``.

The test makes that late match certain instead of waiting for a starved host to produce it:
its caller's reply reader asks for a deadline no node's response writer offers, so it never
matches (its request writer does, and the request arrives). Each node of the suite, as a real
process, takes the request and waits for that reader: it gives up (the warning) only
``SERVICE_MAX_BLOCKING_S`` after the call, not 100 ms. ``elapsed >= MIN_WAIT`` is a lower
bound the profile guarantees however loaded the host (the node cannot give up before its
limit), so it cannot fail spuriously; without the profile it failed here (0.12 s).

Then the loss itself, on a starved trainer (see the second test).
"""
from __future__ import annotations

import signal
import time

import pytest
from rcl_interfaces.srv import GetParameters
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy

from tp_gmm_nodes.launching import node_command
from tp_gmm_runtime.dds_profile import SERVICE_MAX_BLOCKING_S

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


FLOOD = 600
"""Subscriptions the caller announces (in one burst) with each new client."""
CALLS = 5


@pytest.mark.slow
def test_a_starved_trainer_answers_every_call(processes, ros_context, tmp_path):
    """The trainer gets no CPU (SIGSTOP) while its caller announces a burst of endpoints and a
    new client, then runs again and is called: the node discovers the caller's reply reader
    late (its announcement repaired after the request's). Measured on 2 cores at load 20-24:
    without the profile 3 of 8 such answers were lost (each with the warning), with it 0 of 8;
    this test failed so without it (1 of 5 lost), but an unfixed trainer may pass it (with
    3 of 8 lost, (5/8)^5 = 10 % of runs)."""
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    (tmp_path / 'empty').mkdir()
    proc = processes.start('trainer', node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(tmp_path), 'bag_dir': 'empty'}))
    client = RosClient(ros_context, 'starved_caller')
    kept, answers = [], []
    try:
        assert proc.wait_for_output('ready', 120), proc.output()
        for i in range(CALLS):
            proc.signal(signal.SIGSTOP)
            try:
                kept += [client.node.create_subscription(String, f'/burst_{i}_{k}', print, 10)
                         for k in range(FLOOD)]
                caller = client.node.create_client(Trigger, '/trainer/train')
                kept.append(caller)
            finally:
                proc.signal(signal.SIGCONT)
            assert caller.wait_for_service(timeout_sec=120)
            future = caller.call_async(Trigger.Request())
            answers.append(wait_for(future.done, 60) and future.result().message)
    finally:
        proc.signal(signal.SIGCONT)
        client.close()
    print(f'{sum(map(bool, answers))} of {CALLS} calls answered: {answers}')
    assert all(a == 'no bags in empty (empty folder)' for a in answers), answers
    assert GAVE_UP not in proc.output(), proc.output()[-3000:]
    assert processes.stop('trainer') == 0
