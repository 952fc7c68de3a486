"""Fault: a process collecting a 500 Hz topic has its executor thread starved for seconds.

The worked example's operator collects the simulator's tool poses in the process that also
computes its metrics and draws its figures; on a loaded host (``make test`` beside two busy
processes) it measured 3150 tool poses of a movement that published about 5000, and the test
of the worked example failed. The DDS threads keep receiving while the executor thread waits
for the GIL, so what is kept is the reader's history: with ``qos.COLLECT`` 1000 deep (2 s at
500 Hz) everything older was dropped. Here the main thread holds the GIL for ``HELD_S``
(switch interval raised, a busy loop) while a publisher process sends joint states at
500 Hz: every one of them must arrive, in order.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest
from sensor_msgs.msg import Image, JointState

from ros_helpers import RosClient, wait_for

pytestmark = [pytest.mark.faults, pytest.mark.ros]

LOAD_PUBLISHER = Path(__file__).resolve().parents[1] / 'support' / 'load_publisher.py'
HELD_S = 4.0
"""Seconds the executor thread gets no GIL: 2000 joint states, twice the old depth."""


def _hold_the_gil(seconds: float) -> None:
    """Keep the GIL in this thread for ``seconds`` (a pure-Python loop under a long switch
    interval never lets another Python thread run)."""
    interval = sys.getswitchinterval()
    sys.setswitchinterval(seconds + 5.0)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pass
    finally:
        sys.setswitchinterval(interval)


def test_a_collector_starved_of_the_gil_keeps_every_message(processes, ros_context, tmp_path):
    go, counts = tmp_path / 'go', tmp_path / 'counts.json'
    publisher = processes.start('load_publisher', [
        sys.executable, str(LOAD_PUBLISHER), '--seconds', str(HELD_S + 2.0), '--joint-rate',
        '500', '--image-rate', '1', '--width', '8', '--height', '8', '--joint-depth', '6000',
        '--go', str(go), '--out', str(counts)])
    client = RosClient(ros_context, 'starved_collector')
    try:
        joints = client.collect('/wam/joint_states', JointState)
        client.collect('/camera/image_raw', Image)      # the publisher waits for both
        assert publisher.wait_for_output('subscribers matched', 120), publisher.output()
        go.touch()
        assert wait_for(lambda: len(joints) > 100, 60)      # streaming
        _hold_the_gil(HELD_S)
        assert wait_for(counts.exists, 120), publisher.output()
        sent = json.loads(counts.read_text())
        assert wait_for(lambda: len(joints) >= sent['joint_states'], 60), (len(joints), sent)
    finally:
        client.close()
    seq = [int(m.position[0]) for m in joints.messages]
    print(f"{len(seq)} of {sent['joint_states']} joint states collected with the executor "
          f"starved for {HELD_S} s")
    assert seq == list(range(sent['joint_states']))
