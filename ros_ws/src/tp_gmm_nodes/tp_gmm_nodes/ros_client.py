"""A client node spinning in a background thread: collect topics, publish, call services.

Used by the demo pipeline and by the tests to drive real node processes over DDS.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile

from tp_gmm_runtime import qos

__all__ = ['BEST_EFFORT', 'LATCHED', 'RELIABLE', 'Collected', 'RosClient', 'wait_for']

LATCHED = qos.LATCHED
RELIABLE = qos.COLLECT           # every message of a reliable topic
BEST_EFFORT = qos.COLLECT_BEST_EFFORT


class Collected:
    """Messages received on one topic, with their arrival times (time.monotonic)."""

    def __init__(self) -> None:
        self.messages: list[Any] = []
        self.times: list[float] = []
        self.lock = threading.Lock()

    def add(self, msg: Any) -> None:
        with self.lock:
            self.messages.append(msg)
            self.times.append(time.monotonic())

    def __len__(self) -> int:
        return len(self.messages)

    @property
    def last(self) -> Any:
        with self.lock:
            return self.messages[-1] if self.messages else None

    def clear(self) -> None:
        with self.lock:
            self.messages.clear()
            self.times.clear()


class RosClient:
    """A node in its own executor thread, for driving real node processes."""

    def __init__(self, context: Any = None, name: str = 'ros_client') -> None:
        self.node = Node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop and rclpy.ok(context=self.node.context):
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us at the end of a test
                break

    def collect(self, topic: str, msg_type: type, qos: QoSProfile = RELIABLE,
                raw: bool = False) -> Collected:
        box = Collected()
        self.node.create_subscription(msg_type, topic, box.add, qos, raw=raw)
        return box

    def publisher(self, topic: str, msg_type: type, qos: QoSProfile = RELIABLE):
        return self.node.create_publisher(msg_type, topic, qos)

    def call(self, srv_type: type, name: str, request: Any = None, timeout: float = 30.0) -> Any:
        """Call a service (waiting for it to appear); returns the response or raises
        TimeoutError."""
        client = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {name} did not appear within {timeout} s')
        future = client.call_async(request if request is not None else srv_type.Request())
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise TimeoutError(f'service {name} did not answer within {timeout} s')
            time.sleep(0.01)
        return future.result()

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=2.0)
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def wait_for(predicate: Callable[[], bool], timeout: float, interval: float = 0.02) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` (s) passes; returns its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())
