"""Run test operations under a time bound and a memory bound, each in its own forked child.

A hostile input may make a reader hang or ask for gigabytes: the bad-input suite must see
that as a failure of that case, not as a hung or killed test run. :class:`BoundedRunner`
starts one worker process (``python bounded_run.py``) that imports the libraries once; for
every request it forks a child that lowers its ``RLIMIT_AS`` to its address space at the
fork plus the request's ``memory`` budget, runs ``module:function(**args)`` and sends back
what it returned (a JSON value) or what it raised. The worker kills a child still running
after ``timeout`` seconds. Forking a worker of one thread (``OPENBLAS_NUM_THREADS=1``) costs
milliseconds, so a case costs its own work, not an interpreter start.

A result (dict): ``outcome`` (``'returned'``, ``'raised'``, ``'timeout'`` or ``'died'``),
``value`` (what the function returned), ``error`` / ``message`` / ``traceback`` (what it
raised), ``signal`` (what ended a child that died), ``seconds`` and ``rss_growth_mib`` (the
child's peak resident memory above the worker's own peak). :class:`BoundedPool` runs
requests on several workers at once (the suite's cases, two at a time on two cores).
"""
from __future__ import annotations

import importlib
import json
import os
import resource
import select
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import Any

__all__ = ['BoundedPool', 'BoundedRunner']

_SUPPORT = Path(__file__).resolve().parent


class BoundedRunner:
    """The worker process; :meth:`run` one operation at a time, :meth:`close` at the end."""

    def __init__(self, preload: tuple[str, ...] = ()) -> None:
        """``preload``: modules the worker imports (``'module'``) or functions it calls
        (``'module:function'``) before the first request."""
        env = dict(os.environ, OPENBLAS_NUM_THREADS='1', OMP_NUM_THREADS='1',
                   PYTHONPATH=os.pathsep.join(filter(None, [str(_SUPPORT),
                                                            os.environ.get('PYTHONPATH')])))
        self.proc = subprocess.Popen([sys.executable, __file__, *preload], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env, text=True, bufsize=1)

    def run(self, op: str, *, timeout: float, memory_mib: int, **args: Any) -> dict[str, Any]:
        """``op`` (``'module:function'``) called with ``args`` in a bounded child."""
        request = {'op': op, 'args': args, 'timeout': timeout, 'memory_mib': memory_mib}
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(request) + '\n')
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f'the bounded-run worker died (exit {self.proc.wait()})')
        return json.loads(line)

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class BoundedPool:
    """``n`` workers running requests side by side (:meth:`map`); a context manager."""

    def __init__(self, n: int, preload: tuple[str, ...] = ()) -> None:
        self.workers = [BoundedRunner(preload) for _ in range(n)]

    def map(self, requests: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """The result of every request (``{'op': ..., 'timeout': ..., 'memory_mib': ...,
        **args}``), in order."""
        from concurrent.futures import ThreadPoolExecutor
        from queue import Queue
        free: Queue[BoundedRunner] = Queue()
        for worker in self.workers:
            free.put(worker)

        def one(request: dict[str, Any]) -> dict[str, Any]:
            worker = free.get()
            try:
                return worker.run(**request)
            finally:
                free.put(worker)

        with ThreadPoolExecutor(len(self.workers)) as threads:
            return list(threads.map(one, requests))

    def __enter__(self) -> BoundedPool:
        return self

    def __exit__(self, *exc: object) -> None:
        for worker in self.workers:
            worker.close()


# ------------------------------------------------------------------ the worker's side
def _vm_bytes() -> int:
    """This process's address space (``VmSize``), in bytes."""
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith('VmSize:'):
            return int(line.split()[1]) * 1024
    raise RuntimeError('no VmSize in /proc/self/status')


def _call(op: str, args: dict[str, Any]) -> dict[str, Any]:
    module, _, name = op.partition(':')
    try:
        value = getattr(importlib.import_module(module), name)(**args)
        return {'outcome': 'returned', 'value': value}
    except BaseException as exc:     # whatever it is, the case reports it
        return {'outcome': 'raised', 'error': type(exc).__name__, 'message': str(exc),
                'traceback': traceback.format_exc()[-4000:]}


def _child(request: dict[str, Any], write_fd: int) -> None:
    limit = _vm_bytes() + int(request['memory_mib']) * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))
    result = _call(request['op'], request['args'])
    try:
        data = json.dumps(result).encode()
    except (TypeError, ValueError) as exc:
        data = json.dumps({'outcome': 'raised', 'error': 'TypeError',
                           'message': f'result is not JSON: {exc}', 'traceback': ''}).encode()
    view = memoryview(data)
    while view:
        view = view[os.write(write_fd, view):]
    os.close(write_fd)


def _wait(pid: int, read_fd: int, timeout: float) -> tuple[bytes, bool]:
    """What the child wrote, and whether it ran past ``timeout`` (then it is killed)."""
    chunks: list[bytes] = []
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            os.kill(pid, signal.SIGKILL)
            return b''.join(chunks), True
        ready, _, _ = select.select([read_fd], [], [], left)
        if ready:
            block = os.read(read_fd, 1 << 16)
            if not block:
                return b''.join(chunks), False
            chunks.append(block)


def _serve_one(request: dict[str, Any]) -> dict[str, Any]:
    base_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    read_fd, write_fd = os.pipe()
    started = time.monotonic()
    pid = os.fork()
    if pid == 0:                                   # the child: never returns
        os.close(read_fd)
        try:
            _child(request, write_fd)
        finally:
            os._exit(0)
    os.close(write_fd)
    data, timed_out = _wait(pid, read_fd, float(request['timeout']))
    os.close(read_fd)
    _, status, usage = os.wait4(pid, 0)
    if timed_out:
        result: dict[str, Any] = {'outcome': 'timeout'}
    elif data:
        result = json.loads(data)
    else:
        result = {'outcome': 'died', 'signal': os.WTERMSIG(status) if os.WIFSIGNALED(status)
                  else None, 'exit': os.WEXITSTATUS(status) if os.WIFEXITED(status) else None}
    result['seconds'] = time.monotonic() - started
    result['rss_growth_mib'] = max(0, usage.ru_maxrss - base_rss) / 1024
    return result


def _serve() -> None:
    for entry in sys.argv[1:]:        # imported (or called) once, inherited by every child
        module, _, function = entry.partition(':')
        imported = importlib.import_module(module)
        if function:
            getattr(imported, function)()
    for line in sys.stdin:
        if line.strip():
            print(json.dumps(_serve_one(json.loads(line))), flush=True)


if __name__ == '__main__':
    _serve()
