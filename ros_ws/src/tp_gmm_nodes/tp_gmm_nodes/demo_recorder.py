"""demo_recorder: records one rosbag2 bag (mcap) per demonstration, started and stopped by
services.

Services (std_srvs/Trigger): ``~/start`` opens a new bag
``<bag_dir>/<prefix>_YYYYmmdd_HHMMSS_NNN``,
``~/stop`` takes every message already received, closes the bag and answers with the message
count and rate of every topic.
Subscribes (raw CDR, no deserialization) to every topic of ``topics`` once a publisher
appears, with the publishers' reliability and durability and a deep history (``qos_depth``)
so no message is lost at 500 Hz. SIGINT and SIGTERM close the open bag properly; after a
SIGKILL the bag is readable up to the last flush (see ``tp_gmm_nodes.bag_io``).
The logic lives in :mod:`tp_gmm_nodes.recording`; this node only wires ROS to it.
"""
from __future__ import annotations

import importlib
import sys
import time
from typing import Any

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from std_srvs.srv import Trigger

from tp_gmm_runtime.node_runtime import ConfiguredNode, run_node
from tp_gmm_runtime.queued import take_queued

from .bag_io import make_qos
from .recording import Recorder, RecorderConfig, StopBarrier, find_interrupted_bags

__all__ = ['DemoRecorder', 'main']


_POLL_S = 0.01
"""Seconds between two looks while a stop waits for late messages."""


def _message_class(msgtype: str) -> Any:
    """``'pkg/msg/Name'`` -> the rclpy message class (None if not importable)."""
    try:
        pkg, kind, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        return None


def _qos_of_publishers(infos: list[Any], depth: int) -> tuple[QoSProfile, list[Any], bool]:
    """Subscription QoS compatible with every publisher, their offered profiles (rosbags),
    latched."""
    profiles = [i.qos_profile for i in infos]
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
    offered = [make_qos(reliability=int(p.reliability), durability=int(p.durability),
                        history=int(p.history), depth=int(p.depth),
                        deadline_ns=p.deadline.nanoseconds, lifespan_ns=p.lifespan.nanoseconds,
                        liveliness=int(p.liveliness),
                        liveliness_lease_ns=p.liveliness_lease_duration.nanoseconds)
               for p in profiles]
    return qos, offered, latched


class DemoRecorder(ConfiguredNode, name='demo_recorder', config=RecorderConfig):
    """Wires parameters, raw subscriptions, the start/stop services and timers to a Recorder."""

    def wire(self, c: RecorderConfig) -> None:
        self.topic_names = [self.resolve_topic_name(t) for t in c.topics]
        self._raw_subs: dict[str, Any] = {}
        self._refused: set[str] = set()
        self._take_failed = False       # the private take's fallback, logged once
        self._delivered: set[str] = set()  # topics that delivered a message into this bag
        self._barrier: StopBarrier | None = None  # set while a stop waits for late messages
        self.recorder = Recorder(c.bag_dir, data_root=c.data_root, prefix=c.bag_prefix,
                                 flush_interval=c.flush_interval, topics=self.topic_names,
                                 log=self._log)
        self.create_service(Trigger, '~/start', self._on_start)
        # Its own group: the stop is a coroutine that waits while the subscriptions and the
        # timer of the default group deliver the late messages.
        self.create_service(Trigger, '~/stop', self._on_stop,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.create_timer(c.discovery_period, self._discover)
        self.create_timer(c.flush_interval, self.recorder.flush)
        for bag in find_interrupted_bags(self.recorder.bag_dir):
            self.get_logger().warning(
                f'{self.recorder.display(bag.path)}: {bag.note}; the trainer skips it '
                f'(python -m tp_gmm_nodes.bag_io recover {bag.path} writes a complete copy)')
        self._discover()
        self.get_logger().info(f'ready: bags go to {self.recorder.bag_dir}; topics '
                               f'{", ".join(self.topic_names)}')

    def _log(self, level: str, text: str) -> None:
        # rclpy ties a severity to each call site: one call per severity.
        logger = self.get_logger()
        if level == 'error':
            logger.error(text)
        elif level == 'warn':
            logger.warning(text)
        else:
            logger.info(text)

    def _report(self, response: Trigger.Response) -> Trigger.Response:
        if response.success:
            self.get_logger().info(response.message)
        else:
            self.get_logger().warning(response.message)
        return response

    # ---------------------------------------------------------------- topics
    def _discover(self) -> None:
        """Subscribe to configured topics that have a publisher now."""
        for topic in self.topic_names:
            try:
                self._discover_topic(topic)
            except Exception as exc:
                self._refused.add(topic)
                self.get_logger().error(f'{topic}: cannot subscribe ({type(exc).__name__}: '
                                        f'{exc}); not recorded')

    def _discover_topic(self, topic: str) -> None:
        if topic in self._raw_subs or topic in self._refused:
            return
        infos = self.get_publishers_info_by_topic(topic)
        if not infos:
            return
        types = sorted({i.topic_type for i in infos})
        msgtype = types[0]
        if len(types) > 1:
            self.get_logger().warning(f'{topic} is published with several types {types}; '
                                      f'recording {msgtype}')
            infos = [i for i in infos if i.topic_type == msgtype]
        cls = _message_class(msgtype)
        if cls is None or not self.recorder.can_record(msgtype):
            self._refused.add(topic)
            self.get_logger().error(f'{topic}: type {msgtype} cannot be recorded here (no Python '
                                    'message class or not in the ROS2_JAZZY typestore)')
            return
        qos, offered, latched = _qos_of_publishers(infos, self.config.qos_depth)
        latched = latched and self.config.record_latched
        self.recorder.add_topic(topic, msgtype, offered_qos=offered, latched=latched)
        self._raw_subs[topic] = self.create_subscription(
            cls, topic, lambda data, info, t=topic: self._on_raw(t, data, info), qos, raw=True)
        self.get_logger().info(f'subscribed to {topic} ({msgtype}, '
                               f'{qos.reliability.name.lower()}, '
                               f'{qos.durability.name.lower()}, depth {qos.depth})')

    def _on_raw(self, topic: str, data: bytes, info: Any) -> None:
        if self.recorder.recording:
            self._delivered.add(topic)
        if self._barrier is not None and not self._barrier.admit(
                topic, int(info['source_timestamp'])):
            return                      # published after the stop request: not this bag's
        self.recorder.on_message(topic, data, self.get_clock().now().nanoseconds)

    def _drain(self) -> int:
        """Take every message already queued on the subscriptions (before start and stop):
        on stop they belong in the bag, on start they are from before the demonstration
        (dropped, latched ones cached). See :mod:`tp_gmm_runtime.queued`."""
        taken = 0
        for topic, sub in self._raw_subs.items():
            result = take_queued(sub)
            for data, info in result.messages:
                self._on_raw(topic, data, info)
            taken += len(result.messages)
            if result.fallback is not None and not self._take_failed:
                self._take_failed = True
                self.get_logger().warning(f'{topic}: {result.fallback}')
        return taken

    # -------------------------------------------------------------- services
    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._discover()
        self._drain()
        response.success, response.message = self.recorder.start(
            self.get_clock().now().nanoseconds
        )
        self._delivered = set()
        return self._report(response)

    async def _on_stop(self, request: Trigger.Request,
                       response: Trigger.Response) -> Trigger.Response:
        """Close the bag once the messages published before the request are in it
        (:class:`~tp_gmm_nodes.recording.StopBarrier`, at most ``stop_grace``): a coroutine, so
        the executor delivers them meanwhile."""
        self._drain()
        late = ''
        if self.recorder.recording:
            late = await self._wait_for_late_messages()
        response.success, response.message = self.recorder.stop()
        if response.success and late:
            response.message += late
        return self._report(response)

    async def _wait_for_late_messages(self) -> str:
        """Let the streaming topics deliver what was published before now; '' or a note."""
        streaming = [t for t in self._delivered
                     if t in self._raw_subs and not self.recorder.topics[t].latched
                     and self.count_publishers(t) > 0]
        self._barrier = barrier = StopBarrier(time.time_ns(), streaming)
        began = time.monotonic()
        try:
            self._drain()
            while not barrier.done and time.monotonic() < began + self.config.stop_grace:
                await self._tick()
                self._drain()
        finally:
            self._barrier = None
        waited = time.monotonic() - began
        if barrier.done:
            return (f'; waited {1e3 * waited:.0f} ms for messages in flight'
                    if waited > 0.05 else '')
        return (f'; no message of {", ".join(sorted(barrier.pending))} published after the stop '
                f'arrived within stop_grace ({self.config.stop_grace:g} s): if still publishing, '
                'the bag may end early')

    async def _tick(self) -> None:
        """Yield to the executor for one short period (a timer completes the future)."""
        done = Future()
        timer = self.create_timer(_POLL_S, lambda: done.done() or done.set_result(True))
        try:
            await done
        finally:
            self.destroy_timer(timer)

    def close(self) -> None:
        """Take what is queued and close the open bag (run_node calls it when the node stops)."""
        if self.recorder.recording:
            self._drain()
        msg = self.recorder.shutdown()
        if msg:
            print(f'[demo_recorder] shutdown: {msg}', file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    """Run the node; SIGINT and SIGTERM close the open bag and exit 0."""
    return run_node(DemoRecorder, args=args, summary=__doc__)


if __name__ == '__main__':
    sys.exit(main())
