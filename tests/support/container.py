"""A command run the way Docker runs a container's, as far as stopping it goes (no engine here).

``docker run`` starts the image's entrypoint as PID 1 of a new PID namespace, with default
signal dispositions. ``docker stop`` sends the stop signal (``STOPSIGNAL`` of the Dockerfile,
``stop_signal`` in compose, SIGTERM otherwise) to that PID 1 from outside the namespace,
waits the grace period (10 s unless told) and then SIGKILLs it, which kills every process of
the namespace. The kernel drops signals that PID 1 has no handler for, so a PID 1 that does
not handle the stop signal (a shell that did not ``exec``, ``ros2 run``) is killed after the
grace period whatever its children would have done. ``unshare --pid --fork --mount-proc``
(root only) gives the same PID 1; this module sends the signals the same way.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from tp_gmm_nodes.launching import log_text

__all__ = ['DOCKER_STOP_GRACE', 'Container', 'Stopped']

DOCKER_STOP_GRACE = 10.0
"""s: ``docker stop`` / ``docker compose stop`` wait this long by default before SIGKILL."""


@dataclass
class Stopped:
    """How ``docker stop`` ended: the exit code, and whether the grace period ran out."""

    returncode: int | None
    seconds: float
    killed: bool


def _default_signals() -> None:
    # Docker starts PID 1 with default dispositions; a test run in the background of a
    # non-interactive shell would pass SIGINT on as ignored.
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGQUIT):
        signal.signal(sig, signal.SIG_DFL)


class Container:
    """``cmd`` as PID 1 of a new PID namespace, output to ``log_path``."""

    def __init__(self, cmd: Sequence[str], *, env: Mapping[str, str], log_path: Path,
                 cwd: Path) -> None:
        self.log_path = Path(log_path)
        with open(self.log_path, 'ab') as log:
            self.popen = subprocess.Popen(
                ['unshare', '--pid', '--fork', '--mount-proc', *cmd], stdout=log,
                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=dict(env), cwd=cwd,
                start_new_session=True, preexec_fn=_default_signals)
        self.init_pid = self._wait_for_init()

    def _wait_for_init(self, timeout: float = 10.0) -> int:
        """Host PID of the namespace's PID 1 (``unshare``'s only child)."""
        children = Path(f'/proc/{self.popen.pid}/task/{self.popen.pid}/children')
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                pids = children.read_text().split()
            except OSError:
                pids = []
            if pids:
                return int(pids[0])
            if self.popen.poll() is not None:
                raise RuntimeError(f'unshare exited with {self.popen.returncode}: {self.output()}')
            time.sleep(0.01)
        raise RuntimeError('unshare started no child')

    @property
    def running(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        return log_text(self.log_path)

    def pid1_command(self) -> str:
        """The command line of PID 1 now (after any ``exec``)."""
        try:
            raw = Path(f'/proc/{self.init_pid}/cmdline').read_bytes()
        except OSError:
            return ''
        return ' '.join(raw.decode(errors='replace').split('\0')).strip()

    def docker_stop(self, sig: int = signal.SIGTERM,
                    grace: float = DOCKER_STOP_GRACE) -> Stopped:
        """Send ``sig`` to PID 1, wait ``grace`` s, then SIGKILL it, as ``docker stop`` does."""
        start = time.monotonic()
        try:
            os.kill(self.init_pid, sig)
        except ProcessLookupError:
            pass
        try:
            code = self.popen.wait(grace)
            return Stopped(code, time.monotonic() - start, killed=False)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.kill(self.init_pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        code = self.popen.wait(10)
        return Stopped(code, time.monotonic() - start, killed=True)

    def kill(self) -> None:
        """Clean-up: SIGKILL PID 1 (and so the namespace) if it still runs."""
        if self.running:
            try:
                os.kill(self.init_pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.popen.wait(10)
