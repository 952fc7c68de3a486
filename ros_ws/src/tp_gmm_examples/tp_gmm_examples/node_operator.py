"""What an operator of node processes shares (the demo's and the worked example's).

:class:`NodeOperator` holds a :class:`~tp_gmm_nodes.launching.ProcessGroup`, a client node
and the domain lock, and gives the steps their common tools: wait for a condition while
checking that every node still runs, call a ``Trigger`` service, run a step whose failure
is recorded while the run goes on, stop everything. A step that does not succeed raises
:class:`StepFailed` saying which and why.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TypeVar

from tp_gmm_nodes.launching import acquire_domain

__all__ = ['NodeOperator', 'StepFailed']


_Result = TypeVar('_Result')


class StepFailed(RuntimeError):
    """A step did not succeed; the message says which and why."""


class NodeOperator:
    """Base of an operator; subclasses set ``group`` (after :meth:`take_domain`), open the
    client with :meth:`open_client` and may override :meth:`log`."""

    call_timeout: float = 30.0
    """Seconds :meth:`call` waits for an answer unless told otherwise."""
    group: Any
    domain: int
    client: Any = None
    context: Any = None
    _domain_lock: Any = None

    def take_domain(self, domain: int | None) -> None:
        """``domain`` as the ``ROS_DOMAIN_ID`` of the run, or, if None, a free one in 101-200
        held until :meth:`stop_nodes`."""
        if domain is None:
            self.domain, self._domain_lock = acquire_domain(101, 200)
        else:
            self.domain, self._domain_lock = domain, None

    def open_client(self, name: str) -> None:
        """An rclpy context on :attr:`domain` and a client node ``name`` in it (both closed by
        :meth:`stop_nodes`)."""
        import rclpy

        from tp_gmm_nodes.ros_client import RosClient
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain)
        self.client = RosClient(self.context, name=name)

    def log(self, text: str) -> None:
        print(text, flush=True)

    def died(self, name: str, proc: Any) -> str:
        """What :meth:`check_alive` says of a node that exited (its last line, its log)."""
        tail = proc.output().strip().splitlines()[-1:] or ['(no output)']
        return f'{name} died (exit {proc.popen.poll()}): {tail[0]}; its log: {proc.log_path}'

    def check_alive(self) -> None:
        for name, proc in self.group.nodes.items():
            if not proc.running:
                raise StepFailed(self.died(name, proc))

    def wait(self, what: str, predicate: Callable[[], bool], timeout: float) -> None:
        """Until ``predicate()``; StepFailed when a node died or after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not predicate():
            self.check_alive()
            if time.monotonic() > deadline:
                raise StepFailed(f'timed out after {timeout:.0f} s waiting for {what}')
            time.sleep(0.02)

    def call(self, service: str, timeout: float | None = None) -> str:
        """Call a Trigger service; its answer, or StepFailed naming the service and why."""
        from std_srvs.srv import Trigger
        try:
            res = self.client.call(Trigger, service,
                                   timeout=self.call_timeout if timeout is None else timeout)
        except TimeoutError as exc:
            self.check_alive()
            raise StepFailed(str(exc)) from None
        if not res.success:
            raise StepFailed(f'{service} refused: {res.message}')
        return res.message

    def attempt(self, step: Callable[..., _Result], *args: Any, failed: list[str],
                label: str = '', log_label: bool = True) -> _Result | None:
        """``step(*args)``, or None if it raised :class:`StepFailed` (the run goes on).

        The failure is appended to ``failed`` as ``'<label>: <why>'`` (``'<why>'`` without a
        label) and logged as ``'  FAILED <label>: <why>'`` (``'  FAILED <why>'`` unless
        ``log_label``).
        """
        try:
            return step(*args)
        except StepFailed as exc:
            failure = f'{label}: {exc}' if label else str(exc)
            failed.append(failure)
            self.log(f'  FAILED {failure if log_label else exc}')
            return None

    def stop_nodes(self) -> bool:
        """Close the client, stop every node (SIGINT), release the domain; False if a node
        did not exit 0 (each such node logged with its log file)."""
        if self.client is not None:
            import rclpy
            self.client.close()
            rclpy.try_shutdown(context=self.context)
        ok = True
        for name, code in self.group.stop_all().items():
            if code not in (0, None):
                ok = False
                self.log(f'{name} exited with code {code}; its log: '
                         f'{self.group.nodes[name].log_path}')
        if self._domain_lock is not None:
            self._domain_lock.close()
        return ok
