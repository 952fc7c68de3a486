"""Re-planning a movement off the control loop: :class:`BackgroundPlanner`.

A retrieval that plans (``'lqt'``) re-plans when a frame moves: GMR of the new products over
the rest of the movement, then the tracking problem. For a pose model that costs
milliseconds to tens of milliseconds; in the control tick it would delay the commands and,
in the node's executor thread, the products of the frames that keep arriving. The planner
solves in a thread of its own instead: the tick asks for a plan (:meth:`request` returns at
once; a request not yet started is replaced by a newer one), keeps sampling the current
plan, and the planner adopts the new one when it is ready (one assignment: the tick always
samples a whole plan). The new plan starts at the state the tick asked from, so the command
goes on from where it was.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

from tp_gmm_core.retrieval import RobotState

__all__ = ['BackgroundPlanner', 'PlanRequest']


@dataclass(frozen=True)
class PlanRequest:
    """What one re-plan needs: the retriever (``'lqt'``), the movement time ``t`` it starts
    at, the frames ``A``, ``b`` and their ``products``, and the ``state`` it starts from."""

    retriever: Any
    t: float
    A: Any
    b: Any
    state: RobotState | None
    products: Any


class BackgroundPlanner:
    """A thread that solves and adopts the plans the control tick asks for.

    Attributes
    ----------
    plans : int
        Plans adopted.
    replaced : int
        Requests replaced by a newer one before they started.
    last_seconds : float
        Wall time of the last plan (s).
    error : str or None
        Why the last plan failed (the current plan is kept), until the next success.
    """

    def __init__(self, name: str = 'planner') -> None:
        self._cv = threading.Condition()
        self._pending: PlanRequest | None = None
        self._closing = False
        self.plans = self.replaced = 0
        self._solving = False
        self.last_seconds = 0.0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def request(self, request: PlanRequest) -> None:
        """Ask for a plan (returns at once; replaces a request that has not started)."""
        with self._cv:
            if self._pending is not None:
                self.replaced += 1
            self._pending = request
            self._cv.notify()

    @property
    def busy(self) -> bool:
        """Whether a request waits (a plan may be being solved besides)."""
        return self._pending is not None

    def wait_idle(self, timeout: float) -> bool:
        """Wait until no request waits and none is being solved (tests); False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while self._pending is not None or self._solving:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not self._cv.wait(remaining):
                    return self._pending is None and not self._solving
            return True

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._closing:
                    self._cv.wait()
                if self._closing:
                    return
                request, self._pending = self._pending, None
                self._solving = True
            self._solve(request)
            with self._cv:
                self._solving = False
                self._cv.notify_all()

    def _solve(self, r: PlanRequest) -> None:
        start = time.perf_counter()
        try:
            plan = r.retriever.plan_for(r.t, r.A, r.b, state=r.state, products=r.products)
        except ValueError as exc:         # the current plan goes on; the tick reports it
            self.error = str(exc)
            return
        r.retriever.adopt(plan, r.retriever.frames_key(r.A, r.b, r.products), r.t)
        self.error = None
        self.plans += 1
        self.last_seconds = time.perf_counter() - start

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread (a plan being solved finishes first, within ``timeout``)."""
        with self._cv:
            self._closing = True
            self._cv.notify_all()
        self._thread.join(timeout)
