"""Test-side access to the shared ROS client (``tp_gmm_nodes.ros_client``), and waits fit for a
busy machine.

Every wait of the ROS tests is on an event with a deadline far above what an idle machine
needs (the deadline only costs time when the test fails anyway): ``wait_for`` polls a
predicate; ``sim_time`` and ``wait_sim_time`` measure time as the simulator does (stamps),
not as the test's wall clock runs on a loaded host.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

from tp_gmm_nodes.ros_client import BEST_EFFORT, LATCHED, RELIABLE, Collected, RosClient  # noqa: F401
from tp_gmm_nodes.ros_client import wait_for as _wait_for


def wait_for(predicate: Callable[[], object], timeout: float, interval: float = 0.02) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` (s) passes; returns its last value.

    While polling, a predicate that raises counts as not true yet: ``box.last.pose`` before any
    message arrived (``box.last`` is None) waits for one instead of failing at once. The last
    evaluation, at the deadline, is not guarded, so a predicate that is wrong still shows its
    error.
    """
    def guarded() -> bool:
        try:
            return bool(predicate())
        except Exception:
            return False

    if _wait_for(guarded, timeout, interval):
        return True
    return bool(predicate())


def sim_time(msg) -> float:
    """The header stamp of ``msg`` in seconds."""
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def wait_sim_time(box: Collected, seconds: float, timeout: float = 120.0,
                  since: float | None = None) -> float:
    """Wait until ``box`` holds a stamped message ``seconds`` after ``since`` (default: its
    newest stamp now); returns the stamp waited from. Raises AssertionError at the deadline."""
    start = sim_time(box.last) if since is None else since
    assert wait_for(lambda: sim_time(box.last) >= start + seconds, timeout), (
        f'the stamps did not advance by {seconds} s within {timeout} s')
    return start


class Sent(Collected):
    """Messages with the time their publisher sent each (``sent``: the DDS source timestamp,
    system clock, s): what a node did when, however late its messages arrive here."""

    def __init__(self) -> None:
        super().__init__()
        self.sent: list[float] = []

    def add_with_info(self, msg, info) -> None:
        with self.lock:
            self.messages.append(msg)
            self.times.append(time.monotonic())
            self.sent.append(info['source_timestamp'] * 1e-9)


def collect_sent(client: RosClient, topic: str, msg_type: type, qos=RELIABLE) -> Sent:
    """Like ``client.collect``, keeping the time each message was sent."""
    box = Sent()
    client.node.create_subscription(msg_type, topic, box.add_with_info, qos)
    return box


def quiet(box: Collected, seconds: float) -> bool:
    """Nothing arrived on ``box`` for ``seconds`` of wall clock: the messages already sent have
    landed (a topic that should now stay silent is then checked from there)."""
    with box.lock:
        last = box.times[-1] if box.times else 0.0
    return time.monotonic() - last > seconds


def start_reproducer(client, timeout: float = 60.0):
    """Call /reproducer/start until it stops refusing for a not-yet-discovered driver.

    Right after the processes start, the reproducer may not have matched the driver's
    /wam/tool_pose yet although the test client has: it then (rightly) answers 'driver is
    silent'. Any other answer is returned at once.
    """
    from std_srvs.srv import Trigger
    deadline = time.monotonic() + timeout
    while True:
        res = client.call(Trigger, '/reproducer/start')
        if res.success or 'driver is silent' not in res.message or time.monotonic() > deadline:
            return res
        time.sleep(0.2)


class Repeater:
    """Publishes ``message()`` with ``pub`` every ``period`` s from a thread until :meth:`stop`:
    a driver, detector or clock the test plays. ``alive = False`` pauses it (a silent driver).
    """

    def __init__(self, pub, message: Callable[[], object], period: float) -> None:
        self.pub, self.message, self.period = pub, message, period
        self.alive = True
        self._running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while self._running:
            if self.alive:
                self.pub.publish(self.message())
            time.sleep(self.period)

    def stop(self) -> None:
        self._running = False
        self.thread.join(2.0)
