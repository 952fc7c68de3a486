"""Ctrl-C on the demo operator: it says so, stops its nodes and exits 1, without a traceback."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from ros_helpers import wait_for

pytestmark = [pytest.mark.ros]

REPO = Path(__file__).resolve().parents[2]


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_sigint_during_training_stops_the_nodes_without_a_traceback(tmp_path, ros_domain):
    # The sample's 4 bags three times over: the training takes several times the ~4 s of the
    # sample alone, so that the signal lands inside it (with the 4 bags, an idle host once
    # finished the training before the signal, and the demo rightly exited 0).
    for bag in sorted((REPO / 'bags' / 'sample').iterdir()):
        for copy in range(3):
            shutil.copytree(bag, tmp_path / 'bags' / 'sample' / f'{bag.name}_{copy}')
    proc = subprocess.Popen(
        [sys.executable, '-u', '-m', 'tp_gmm_examples.demo_pipeline', 'train', '--data-root',
         str(tmp_path), '--bag-dir', 'bags/sample', '--domain', str(ros_domain)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=os.environ.copy(),
        # As a terminal starts it: a suite started in the background (`make test &`, nohup)
        # has SIGINT ignored, the child would inherit that and Python then installs no
        # KeyboardInterrupt for it (the demo ran to its end and exited 0).
        preexec_fn=_default_sigint)
    lines: list[str] = []
    started = threading.Event()

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)
            if '] started trainer' in line:
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert started.wait(120), ''.join(lines)
        # Signalled once the trainer has begun the training the demo asked for (signalled
        # earlier, while Python still imports it, a node ends by that signal: nothing is
        # open yet, but it is no clean stop to test here; signalled at 'ready', the ~5 s
        # training could be over before the signal on a loaded host).
        log = tmp_path / 'results' / 'demo_logs' / 'trainer.log'
        assert wait_for(lambda: log.exists() and '[trainer]: training ' in log.read_text(),
                        120), ''.join(lines)
        proc.send_signal(signal.SIGINT)
        code = proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(10)
    out = ''.join(lines)
    assert code == 1, out
    assert 'interrupted' in out and 'Traceback' not in out, out
    assert 'every process stopped cleanly' in out, out
