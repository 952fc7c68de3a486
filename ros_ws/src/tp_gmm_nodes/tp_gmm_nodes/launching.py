"""Start and stop ROS 2 node processes without ``ros2 launch``.

PyPI's ROS 2 has no ``launch`` package, so the demo and the integration tests start each
node as its own process with this module. On a full ROS 2 install the launch files in
``launch/`` do the same job.

Each process gets its own process group (a background process in a non-interactive shell
ignores SIGINT otherwise), its own log file, and is stopped with SIGINT, then SIGTERM, then
SIGKILL, so bags and model files are closed on the normal path.
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ['NODE_ENVIRONMENT', 'NodeProcess', 'ProcessGroup', 'acquire_domain', 'log_text',
           'node_command', 'ros_environment']

NODE_ENVIRONMENT = {'OPENBLAS_NUM_THREADS': '1'}
"""Environment every node process runs with (unless set otherwise): one BLAS thread. The
nodes' matrices are small, and OpenBLAS's own threads on a host whose cores are busy with other
work made one 'lqt' plan of the place task's pose model (a banded solve of bandwidth 17,
``scipy.linalg.solveh_banded``) take 50 ms to 10 s instead of 1.5-2 ms with one thread (2
cores, load average 20), which stalled the control loop for that long. The launch files give
it to every node of this package too."""


def acquire_domain(first: int = 1, last: int = 100) -> tuple[int, object]:
    """A ``ROS_DOMAIN_ID`` no other user of this function on this machine holds.

    Returns the id and a handle holding a file lock on it; the id is free again when the
    handle is closed (or the process ends). Parallel test runs and demos never share a
    domain, so their nodes cannot cross-talk.
    """
    lock_dir = Path(tempfile.gettempdir()) / 'tp_gmm_ros_domains'
    lock_dir.mkdir(exist_ok=True)
    for domain in range(first, last + 1):
        handle = open(lock_dir / f'{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain, handle
    raise RuntimeError(f'no free ROS_DOMAIN_ID between {first} and {last}')


def ros_environment(domain_id: int, log_dir: str | os.PathLike[str] | None = None,
                    base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a node isolated on one DDS domain, discovery kept on this host.

    Parameters
    ----------
    domain_id : int
        ``ROS_DOMAIN_ID`` (0-101 is safe on Linux).
    log_dir : path, optional
        ``ROS_LOG_DIR``; ROS logs go to ``~/.ros/log`` otherwise.
    base : mapping, optional
        Environment to start from (default: ``os.environ``).
    """
    env = dict(os.environ if base is None else base)
    for name, value in NODE_ENVIRONMENT.items():
        env.setdefault(name, value)
    env['ROS_DOMAIN_ID'] = str(int(domain_id))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    if log_dir is not None:
        env['ROS_LOG_DIR'] = str(log_dir)
    return env


def _yaml_value(value: object) -> str:
    """A parameter value as rcl parses it (YAML): strings quoted, so '' and '1.0' stay strings."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_yaml_value(v) for v in value) + ']'
    return str(value)


def node_command(module: str, *, params: Mapping[str, object] | None = None,
                 node_name: str | None = None,
                 remaps: Mapping[str, str] | None = None,
                 extra_args: Sequence[str] = ()) -> list[str]:
    """Command line running ``python -m <module> --ros-args ...`` with this interpreter.

    ``python -m`` works the same for an editable install and a colcon install, unlike
    console scripts whose location depends on the installer.
    """
    cmd = [sys.executable, '-m', module, *extra_args]
    ros_args: list[str] = []
    for name, value in (params or {}).items():
        text = _yaml_value(value)
        ros_args += ['-p', f'{name}:={text}']
    if node_name:
        ros_args += ['-r', f'__node:={node_name}']
    for src, dst in (remaps or {}).items():
        ros_args += ['-r', f'{src}:={dst}']
    if ros_args:
        cmd += ['--ros-args', *ros_args]
    return cmd


def log_text(path: Path) -> str:
    """What a process wrote to its log file so far ('' before the file exists)."""
    try:
        return path.read_text(errors='replace')
    except OSError:
        return ''


@dataclass
class NodeProcess:
    """One running node: its ``Popen`` and the file its output goes to."""

    name: str
    cmd: list[str]
    log_path: Path
    popen: subprocess.Popen[bytes] = field(repr=False)

    @property
    def running(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        """Everything the process printed so far (stdout and stderr)."""
        return log_text(self.log_path)

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the process group (the node and anything it started)."""
        if self.running:
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL; returns the exit code."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if not self.running:
                break
            self.signal(sig)
            try:
                self.popen.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        return self.popen.poll()

    def wait_for_output(self, text: str, timeout: float = 20.0) -> bool:
        """Wait until ``text`` appears in the output; False on timeout or exit."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return True
            if not self.running:
                return text in self.output()
            time.sleep(0.05)
        return False


class ProcessGroup:
    """Nodes started together and stopped together (a context manager).

    Parameters
    ----------
    env : mapping
        Environment of every node (see :func:`ros_environment`).
    log_dir : path
        Folder for one ``<name>.log`` per node.
    """

    def __init__(self, env: Mapping[str, str], log_dir: str | os.PathLike[str]) -> None:
        self.env = dict(env)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.nodes: dict[str, NodeProcess] = {}

    def start(self, name: str, cmd: Sequence[str], *, cwd: str | os.PathLike[str] | None = None,
              env: Mapping[str, str] | None = None) -> NodeProcess:
        """Start ``cmd`` as node ``name`` in its own session; output to
        ``<log_dir>/<name>.log``."""
        if name in self.nodes and self.nodes[name].running:
            raise ValueError(f'a process named {name!r} is already running')
        log_path = self.log_dir / f'{name}.log'
        full_env = dict(self.env)
        full_env.update(env or {})
        with open(log_path, 'ab') as log:
            popen = subprocess.Popen(list(cmd), stdout=log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=full_env, cwd=cwd,
                                     start_new_session=True)
        proc = NodeProcess(name, list(cmd), log_path, popen)
        self.nodes[name] = proc
        return proc

    def stop(self, name: str, timeout: float = 10.0) -> int | None:
        return self.nodes[name].stop(timeout)

    def stop_all(self, timeout: float = 10.0) -> dict[str, int | None]:
        """Stop every node, most recently started first."""
        codes = {}
        for name in reversed(list(self.nodes)):
            codes[name] = self.nodes[name].stop(timeout)
        return codes

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()
