"""Load: the reproducer under 1 kHz dough poses for 30 s, the recorder under 500 Hz + 15 Hz images
for 60 s.

Functional properties are asserted, with generous bounds; the figures (latency distribution,
counts, rates, CPU) are printed for the README's reliability section.

Transport (measured here, see test_recorder_records_every_message_under_load): the tests set
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and with it rmw_fastrtps configures the
participant's transports itself (shared memory + UDP on localhost) and ignores
``FASTDDS_BUILTIN_TRANSPORTS`` (a node maps Fast DDS shared-memory segments in
``/proc/<pid>/maps`` even with ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``; with
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` and that variable it maps none). The default segment is
512 KiB: a
publisher of 640x480 rgb8 images (900 kB) needs the large one of the wam_sim profile
(``config/fastdds_wam_sim.xml``, 8 MiB), which a profile file does apply. Measured without it
(10 s runs): best-effort images arrived at 7-9 of 15 Hz, and 1 to 18 of 5000 *reliable*
joint states were lost (repairs came after the publisher's 100-deep history had moved on:
with depth 3000 none were lost; the simulator's history is now 5000 deep). With it: every image
and every joint state arrived, both
with best-effort and reliable images (60 s runs). The test publishes like the simulated
driver (one process, the large segment, joint states reliable) with reliable images
so that the count comparison tests the recorder only: any message missing from the bag was
dropped by the recorder, not by the transport.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from std_srvs.srv import Trigger

from tp_gmm_nodes.bag_io import inspect_bag, read_bag
from tp_gmm_nodes.launching import node_command

from ros_helpers import RosClient, wait_for

pytestmark = [pytest.mark.faults, pytest.mark.ros, pytest.mark.slow]

LOAD_PUBLISHER = Path(__file__).resolve().parents[1] / 'support' / 'load_publisher.py'


def test_reproducer_keeps_up_with_1khz_frames_for_30_s(ros_domain, tmp_path):
    from bench_reproducer import run
    result = run(rate=1000.0, seconds=30.0, domain=ros_domain, work=tmp_path)
    print('\n'.join(result.lines()))
    assert result.alive, result.output[-3000:]
    lat = result.latency_ms
    assert lat.size > 0.1 * result.n_poses, f'only {lat.size} products for {result.n_poses} poses'
    # Products come in frame order: never those of an older pose after a newer one.
    assert np.all(np.diff(result.frames_seq) > 0)
    # No growing backlog: the end of the run is served as promptly as its start (generous bound).
    head, tail = np.percentile(result.window(True), 50), np.percentile(result.window(False), 50)
    assert tail < 10 * head + 50.0, f'latency grew from p50 {head:.2f} ms to {tail:.2f} ms'
    # Products for the latest frames: the last products are exactly those of the last pose.
    assert result.final_is_last_pose
    assert result.final_error is not None and result.final_error < 1e-9


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _shm_segments(pid: int) -> dict[str, int]:
    """Fast DDS shared-memory segments mapped by ``pid`` and their sizes (bytes)."""
    names = {line.split()[-1] for line in Path(f'/proc/{pid}/maps').read_text().splitlines()
             if '/dev/shm/fastrtps_' in line and '_port' not in line and not line.endswith('_el')}
    out = {}
    for name in names:
        try:
            out[name] = os.stat(name).st_size
        except OSError:
            pass
    return out


def test_recorder_records_every_message_under_load(processes, ros_context, tmp_path):
    from wam_sim_bridge.wam_sim import use_large_data_profile

    seconds = 60.0
    profile_env: dict[str, str] = {}
    assert use_large_data_profile(profile_env), 'the wam_sim Fast DDS profile was not found'
    recorder = processes.start('demo_recorder', node_command('tp_gmm_nodes.demo_recorder', params={
        'data_root': str(tmp_path), 'topics': ['/wam/joint_states', '/camera/image_raw']}))
    go, counts_file = tmp_path / 'go', tmp_path / 'counts.json'
    publisher = processes.start('load_publisher', [
        sys.executable, str(LOAD_PUBLISHER), '--seconds', str(seconds), '--joint-rate', '500',
        '--image-rate', '15',
        '--width', '640', '--height', '480', '--image-qos', 'reliable', '--go', str(go), '--out',
        str(counts_file)],
        env=profile_env)
    client = RosClient(ros_context, 'recorder_load_test')
    bag = None
    try:
        assert wait_for(lambda: recorder.output().count('subscribed to') == 2,
                        120), recorder.output()
        assert publisher.wait_for_output('subscribers matched', 120), publisher.output()
        segments = _shm_segments(publisher.popen.pid)
        assert max(segments.values(), default=0) >= 8 * 1024 * 1024, \
            f'the publisher does not use the 8 MiB shared-memory segment: {segments}'
        res = client.call(Trigger, '/demo_recorder/start')
        assert res.success, res.message
        bag = tmp_path / re.search(r'recording (bags/\S+?):', res.message).group(1)
        cpu0, t0 = _cpu_seconds(recorder.popen.pid), time.monotonic()
        go.touch()
        assert wait_for(counts_file.exists, seconds + 60), publisher.output()
        cpu = (_cpu_seconds(recorder.popen.pid) - cpu0) / (time.monotonic() - t0)
        res = client.call(Trigger, '/demo_recorder/stop', timeout=120)
        assert res.success, res.message
    finally:
        client.close()
    sent = json.loads(counts_file.read_text())
    assert sent['acked'], sent
    summary = inspect_bag(bag)
    recorded = {t: s.count for t, s in summary.topics.items()}
    size_mb = sum(p.stat().st_size for p in bag.rglob('*') if p.is_file()) / 1e6
    print(f"published {sent['joint_states']} joint states + {sent['images']} images "
          f"(640x480 rgb8, reliable) in {sent['seconds']:.1f} s ({sent['late_steps']} publishing "
          f"steps late by > 10 ms); recorded {recorded.get('/wam/joint_states', 0)} + "
          f"{recorded.get('/camera/image_raw', 0)}; bag {size_mb:.0f} MB; "
          f"recorder CPU {100 * cpu:.0f} % of a core; publisher shared-memory segments "
          f"{sorted(segments.values())} bytes")
    print(res.message)
    assert summary.state == 'complete'
    assert recorded['/wam/joint_states'] == sent['joint_states'] == int(seconds * 500)
    assert recorded['/camera/image_raw'] == sent['images'] == int(seconds * 15)
    read = read_bag(bag, ['/wam/joint_states', '/camera/image_raw'])
    seq = np.array([m.msg.position[0] for m in read.topic('/wam/joint_states')])
    np.testing.assert_array_equal(seq, np.arange(sent['joint_states']))     # every one, in order
    frames = [m.msg.header.frame_id for m in read.topic('/camera/image_raw')]
    assert frames == [f'seq {i}' for i in range(sent['images'])]
    assert all(
        m.msg.width == 640 and len(m.msg.data) == sent['image_bytes']
        for m in read.topic('/camera/image_raw')[:3]
    )
    shutil.rmtree(bag)           # ~830 MB: do not keep it in pytest's temporary folders
    assert recorder.running
    assert processes.stop('demo_recorder') == 0
