"""Fault: the trainer is SIGKILLed while it writes a model file.

The trainer writes models with :func:`tp_gmm_core.model_io.save_model`: a temporary file
``.<name>.<random>.tmp`` next to the model, write, fsync, then a rename over the model. The
kill is made to land inside that window deterministically: an inotify watch on the model
folder wakes the test the moment the temporary file is created, the test freezes the trainer
at once (SIGSTOP to its process group), checks that the write really is in progress (the
temporary file exists and the model file still holds the previous model), then SIGKILLs it.
This is repeated with fresh trainer processes; an attempt whose SIGSTOP came after the rename
(never seen here: the fsync alone keeps the window open for milliseconds) must have left a
complete new model, and at least two attempts must have landed inside the write.

Checked after every kill: the model file is byte-for-byte the previous one and loads. Then a
restarted trainer re-publishes that previous model, removes the partial temporary files of the
interrupted writes, and trains normally again.
"""
from __future__ import annotations

import signal
import threading

import pytest
from std_msgs.msg import UInt8MultiArray
from std_srvs.srv import Trigger

from tp_gmm_core import TPGMM, load_model
from tp_gmm_nodes.launching import node_command

from fault_helpers import InotifyWatch, file_digest
from ros_helpers import LATCHED, RosClient, wait_for
from synthetic_bags import make_demos, write_demo_bag

pytestmark = [pytest.mark.faults, pytest.mark.ros]

MODEL = 'm.npz'


def _is_temporary(name: str) -> bool:
    return name.startswith(f'.{MODEL}.') and name.endswith('.tmp')


def _start_trainer(processes, root, label, **params):
    return processes.start(label, node_command('tp_gmm_nodes.trainer', params={
        'data_root': str(root), 'output_path': f'models/{MODEL}', 'n_components': 4, **params}))


def _request_training(client, proc, timeout=120.0):
    """Send ``/trainer/train`` until ``proc`` logs that it trains (a restarted trainer's
    predecessor lingers in discovery, so a request may be sent before the new server is
    matched)."""
    for _ in range(int(timeout / 3)):
        client.node.create_client(Trigger, '/trainer/train').call_async(Trigger.Request())
        if proc.wait_for_output('fitting TPGMM', 3):
            return
    raise AssertionError(f'the trainer never started training:\n{proc.output()}')


def test_sigkill_while_writing_the_model_leaves_the_previous_model_intact(processes, ros_context,
                                                                          tmp_path):
    for i, demo in enumerate(make_demos(4, seed=12, duration=3.0, rate=100.0)):
        write_demo_bag(tmp_path / 'bags' / f'demo_{i + 1:03d}', demo)
    models = tmp_path / 'models'
    target = models / MODEL

    # A first model, written normally.
    proc = _start_trainer(processes, tmp_path, 'trainer_0')
    client = RosClient(ros_context, 'trainer_kill_0')
    try:
        res = client.call(Trigger, '/trainer/train', timeout=120)
        assert res.success, res.message
    finally:
        client.close()
    assert processes.stop('trainer_0') == 0
    previous = target.read_bytes()
    previous_digest = file_digest(target)
    assert TPGMM.load(target).n_components == 4

    landed = 0
    attempts = 0
    leftover = None
    while landed < 2 and attempts < 5:
        attempts += 1
        # Another K, so a completed write would be told from the previous model.
        proc = _start_trainer(processes, tmp_path, f'trainer_{attempts}', n_components=5)
        assert proc.wait_for_output('ready: call ~/train', 120), proc.output()
        if leftover is not None:  # the partial file of the previous kill is cleaned up at start-up
            assert f'interrupted write of {MODEL} ({leftover})' in proc.output(), proc.output()
            assert not (models / leftover).exists()
            leftover = None
        client = RosClient(ros_context, f'trainer_kill_{attempts}')
        try:
            with InotifyWatch(models) as watch:
                requester = threading.Thread(target=_request_training, args=(client, proc),
                                             daemon=True)
                requester.start()
                name = watch.wait(_is_temporary, 120)
                proc.signal(signal.SIGSTOP)            # frozen where it is, inside save_model
            assert name is not None, f'no temporary model file appeared:\n{proc.output()}'
            in_progress = (models / name).exists() and file_digest(target) == previous_digest
            proc.signal(signal.SIGKILL)
            assert wait_for(lambda: not proc.running, 60)
            requester.join(60)
        finally:
            client.close()
        if in_progress:
            landed += 1
            assert target.read_bytes() == previous, (
                'the model file changed although the write was interrupted'
            )
            assert (models / name).exists()  # the partial temporary file, left by the kill
            leftover = name
        else:   # the rename had happened: a complete new model
            assert load_model(target).n_components == 5
            previous, previous_digest = target.read_bytes(), file_digest(target)
        assert load_model(target) is not None
    assert landed >= 2, f'only {landed} of {attempts} kills landed inside the write'
    assert sorted(p.name for p in models.iterdir() if _is_temporary(p.name)) == [leftover]
    print(f'{landed} of {attempts} SIGKILLs landed inside save_model; the model file was '
          'intact every time')

    # A restarted trainer re-publishes the intact model, removes the partial files, trains again.
    proc = _start_trainer(processes, tmp_path, 'trainer_restarted', n_components=3)
    client = RosClient(ros_context, 'trainer_kill_after')
    try:
        latched = client.collect('/tp_gmm/model', UInt8MultiArray, LATCHED)
        assert wait_for(lambda: any(bytes(m.data) == previous for m in list(latched.messages)),
                        120), proc.output()
        assert proc.wait_for_output(f'interrupted write of {MODEL} ({leftover})',
                                    60), proc.output()
        assert not [p for p in models.iterdir() if _is_temporary(p.name)]
        _request_training(client, proc)
        assert proc.wait_for_output('EM finished', 120), proc.output()
        assert wait_for(lambda: load_model(target).n_components == 3, 60)
        assert proc.running
    finally:
        client.close()
    assert processes.stop('trainer_restarted') == 0, proc.output()
