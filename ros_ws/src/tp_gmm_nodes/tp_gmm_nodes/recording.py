"""The demo recorder's logic without ROS: one bag per demonstration, started and stopped on
request.

:class:`Recorder` receives serialized messages (CDR bytes, as a raw rclpy subscription
delivers them) with a timestamp, and writes them into the current bag while a recording
runs (:class:`tp_gmm_nodes.bag_io.DemoBagWriter`: mcap, flushed every ``flush_interval``
so a crash loses at most that much). Messages outside a recording are dropped, except the
last one of each *latched* topic (all publishers transient local, e.g. ``/camera/pose``),
which is written at the start of every bag so each bag holds it.

Bags go to ``<bag_dir>/<prefix>_YYYYmmdd_HHMMSS_NNN`` (:func:`~tp_gmm_nodes.bag_io.next_bag_path`);
``bag_dir`` must resolve inside ``data_root``; nothing is ever overwritten.
:class:`RecorderConfig` holds the ``demo_recorder`` node's parameters.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tp_gmm_runtime.config import NodeConfig, parameter

from .bag_io import (
    BagError,
    BagSummary,
    DemoBagWriter,
    default_typestore,
    find_bags,
    inspect_bag,
    is_recording,
    next_bag_path,
)
from .bag_io.names import check_prefix
from .paths import data_root_path, display_path, resolve_under_root

__all__ = ['DEFAULT_TOPICS', 'Recorder', 'RecorderConfig', 'StopBarrier', 'TopicRegistration',
           'find_interrupted_bags']

DEFAULT_TOPICS = ('/wam/tool_pose', '/wam/joint_states', '/dough/pose')


def _topics(value: list[str]) -> str | None:
    if not value:
        return 'be a non-empty list of topic names'
    return None if all(t.strip() for t in value) else 'be topic names, none empty'


@dataclass(frozen=True)
class RecorderConfig(NodeConfig):
    """The ``demo_recorder`` node's parameters (all read at start-up)."""

    bag_dir: str = parameter('bags', 'Folder of the bags, absolute or relative to data_root '
                                     '(created if missing); must resolve inside data_root.')
    data_root: str = parameter('.', 'Root folder for paths (relative to the working directory); '
                                    'a bag_dir outside it is refused.')
    topics: list[str] = parameter(list(DEFAULT_TOPICS), 'Topics to record; each is subscribed '
                                                        'once a publisher appears, with its type.',
                                  check=_topics)
    bag_prefix: str = parameter('demo', 'Bag names are <bag_prefix>_YYYYmmdd_HHMMSS_NNN '
                                        '(local time, NNN increasing).', check=check_prefix)
    qos_depth: int = parameter(10000, 'History depth of every subscription (KEEP_LAST): 20 s of '
                                      'a 500 Hz topic (all that is kept while the recorder gets '
                                      'no CPU).',
                               ge=1)
    stop_grace: float = parameter(3.0, 'Seconds a stop waits at most for messages published '
                                       'before it but not delivered yet (a recorder that lagged): '
                                       'until every streaming topic delivers one published after '
                                       'the stop request (a recorder starved for 4 s caught up in '
                                       '1-2 s; a publisher that fell silent costs this wait).',
                              ge=0)
    flush_interval: float = parameter(0.5, 'Seconds between flushes of the open bag to the file: '
                                           'a crash loses at most this much.', gt=0)
    discovery_period: float = parameter(0.5, 'Seconds between looks for publishers of topics '
                                             'not yet subscribed.', gt=0)
    record_latched: bool = parameter(True, 'Write the last message of latched topics '
                                           '(all publishers transient local) at the '
                                           'start of every bag.')

    def _check(self) -> None:
        super()._check()
        try:
            resolve_under_root(self.bag_dir, self.data_root, what='bag_dir')
        except ValueError as exc:
            raise self.error_type('bag_dir', str(exc).removeprefix('bag_dir ')) from None


@dataclass
class TopicRegistration:
    """A topic the recorder is subscribed to."""

    name: str
    msgtype: str
    offered_qos: tuple[Any, ...] = ()
    latched: bool = False
    last_latched: bytes | None = None


def find_interrupted_bags(bag_dir: str | os.PathLike[str]) -> list[BagSummary]:
    """Bags of ``bag_dir`` left unfinished by a crash (not being recorded now)."""
    try:
        bags, _ = find_bags(bag_dir)
    except ValueError:
        return []
    out = []
    for bag in bags:
        if bag.is_dir() and not (bag / 'metadata.yaml').exists() and not is_recording(bag):
            try:
                out.append(inspect_bag(bag))
            except BagError:
                continue
    return out


class StopBarrier:
    """Which messages still belong in a bag whose stop was requested at ``request_ns``.

    DDS delivers a reliable writer's samples in order, so once a topic delivers a message
    published (``source_timestamp``, the publisher's clock) at or after the request, every
    message it published before has arrived. A stop therefore records the messages published
    before the request that arrive after it (a recorder that lagged: retransmissions, queued
    samples) and ends when every ``streaming`` topic has delivered one published after it.
    Clocks of other machines may be offset: the node bounds the wait (``stop_grace``).
    """

    def __init__(self, request_ns: int, streaming: Iterable[str]) -> None:
        self.request_ns = int(request_ns)
        self.pending = set(streaming)

    def admit(self, topic: str, source_ns: int) -> bool:
        """Whether a message of ``topic`` published at ``source_ns`` goes into the bag."""
        if source_ns < self.request_ns:
            return True
        self.pending.discard(topic)
        return False

    @property
    def done(self) -> bool:
        """Every streaming topic has delivered a message published after the request."""
        return not self.pending


class Recorder:
    """Start/stop bag recording of registered topics.

    Parameters
    ----------
    bag_dir : path
        Folder of the bags, absolute or relative to ``data_root``.
    data_root : path
        Root every path must stay inside (relative to the working directory).
    prefix : str
        Bag name prefix.
    flush_interval : float
        Seconds between flushes of the open bag (crash loss bound).
    topics : sequence of str
        The configured topics (for reporting those not subscribed yet).
    log : callable, optional
        ``log(level, text)`` with level ``'info'``, ``'warn'`` or ``'error'``.

    Raises
    ------
    ValueError
        If ``bag_dir`` resolves outside ``data_root`` or the prefix is invalid.
    """

    def __init__(self, bag_dir: str | os.PathLike[str] = 'bags', *,
                 data_root: str | os.PathLike[str] = '.',
                 prefix: str = 'demo', flush_interval: float = 0.5,
                 topics: Sequence[str] = DEFAULT_TOPICS,
                 custom_data: Mapping[str, str] | None = None,
                 log: Callable[[str, str], None] | None = None) -> None:
        self.root = data_root_path(data_root)
        self.bag_dir = resolve_under_root(bag_dir, self.root, what='bag_dir')
        next_bag_path(self.bag_dir, prefix)  # validates the prefix
        if not (isinstance(flush_interval, (int, float)) and flush_interval > 0):
            raise ValueError(f'flush_interval must be > 0 s, got {flush_interval!r}')
        self.prefix = prefix
        self.flush_interval = float(flush_interval)
        self.configured = list(topics)
        self.custom_data = dict(custom_data or {})
        self.topics: dict[str, TopicRegistration] = {}
        self.writer: DemoBagWriter | None = None
        self.failure: str | None = None
        self.dropped_outside = 0
        self._log = log or (lambda level, text: None)
        self._typestore = default_typestore()

    # ------------------------------------------------------------------ state
    @property
    def recording(self) -> bool:
        return self.writer is not None

    @property
    def current(self) -> Path | None:
        return self.writer.path if self.writer is not None else None

    def display(self, path: Path) -> str:
        return display_path(path, self.root)

    def waiting(self) -> list[str]:
        """Configured topics not subscribed yet (no publisher seen)."""
        return [t for t in self.configured if t not in self.topics]

    # ----------------------------------------------------------------- topics
    def can_record(self, msgtype: str) -> bool:
        return msgtype in self._typestore.fielddefs

    def add_topic(self, topic: str, msgtype: str, *, offered_qos: Sequence[Any] = (),
                  latched: bool = False) -> None:
        """Register a subscribed topic; added to the open bag at once if recording.

        Raises
        ------
        ValueError
            If the type cannot be recorded (not in the ROS2_JAZZY typestore) or the topic
            is registered with another type.
        """
        if topic in self.topics:
            if self.topics[topic].msgtype != msgtype:
                raise ValueError(f'{topic} is registered as {self.topics[topic].msgtype}, '
                                 f'not {msgtype}')
            return
        if not self.can_record(msgtype):
            raise ValueError(f'{topic}: type {msgtype} is not in the ROS2_JAZZY typestore; '
                             'cannot record it')
        self.topics[topic] = TopicRegistration(topic, msgtype, tuple(offered_qos), bool(latched))
        if self.writer is not None:
            self._guarded(lambda: self.writer.add_topic(topic, msgtype,
                                                        offered_qos=offered_qos))  # type: ignore[union-attr]

    # --------------------------------------------------------------- messages
    def on_message(self, topic: str, data: bytes, timestamp_ns: int) -> None:
        """A serialized message received on ``topic`` at ``timestamp_ns`` (recorder clock)."""
        reg = self.topics.get(topic)
        if reg is None:
            return
        if self.writer is None:
            if reg.latched:
                reg.last_latched = bytes(data)
            else:
                self.dropped_outside += 1
            return
        if reg.latched:
            reg.last_latched = bytes(data)
        self._guarded(lambda: self.writer.write(topic, timestamp_ns,
                                                data))  # type: ignore[union-attr]

    def flush(self) -> None:
        """Flush the open bag (called periodically so quiet topics are flushed too)."""
        if self.writer is not None:
            self._guarded(self.writer.flush)

    def _guarded(self, action: Callable[[], Any]) -> None:
        """Run a write; on a disk error, give the bag up (it stays readable up to the last
        flush)."""
        try:
            action()
        except OSError as exc:
            writer, self.writer = self.writer, None
            name = self.display(writer.path) if writer else '?'
            self.failure = (f'recording {name} failed ({exc.strerror or exc}); the bag is '
                            'readable up to the last flush')
            self._log('error', self.failure)
            if writer is not None:
                try:
                    writer.abort()
                except OSError:
                    pass

    # ------------------------------------------------------------- start/stop
    def start(self, timestamp_ns: int) -> tuple[bool, str]:
        """Open a new bag; returns ``(success, message)``."""
        if self.writer is not None:
            return False, f'already recording {self.display(self.writer.path)}; call stop first'
        self.failure = None
        try:
            self.bag_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return (
                False,
                f'cannot create bag folder {self.display(self.bag_dir)}: {exc.strerror or exc}',
            )
        writer = None
        for _ in range(5):  # a concurrent recorder may take the same name: try the next one
            path = next_bag_path(self.bag_dir, self.prefix)
            writer = DemoBagWriter(path, flush_interval=self.flush_interval,
                                   typestore=self._typestore,
                                   custom_data={'tp_gmm_nodes.recorder': 'demo_recorder',
                                                **self.custom_data})
            try:
                writer.open()
                break
            except BagError as exc:
                if 'exists' not in exc.reason:
                    return False, f'cannot start: {exc}'
                writer = None
        if writer is None:
            return False, f'cannot start: no free bag name in {self.display(self.bag_dir)}'
        try:
            for reg in self.topics.values():
                writer.add_topic(reg.name, reg.msgtype, offered_qos=reg.offered_qos)
            for reg in self.topics.values():
                if reg.latched and reg.last_latched is not None:
                    writer.write(reg.name, timestamp_ns, reg.last_latched)
            writer.flush()
        except (OSError, ValueError) as exc:
            writer.abort()
            return False, f'cannot start {self.display(writer.path)}: {exc}'
        self.writer = writer
        subscribed = ', '.join(self.topics) or 'none yet'
        msg = f'recording {self.display(writer.path)}: topics {subscribed}'
        if self.waiting():
            msg += (
                f'; no publisher yet for {", ".join(self.waiting())} (recorded once one appears)'
            )
        return True, msg

    def stop(self) -> tuple[bool, str]:
        """Close the current bag properly; returns ``(success, message)`` with the counts."""
        if self.writer is None:
            if self.failure:
                failure, self.failure = self.failure, None
                return False, failure
            return False, 'not recording; call start first'
        writer, self.writer = self.writer, None
        try:
            summary = writer.close()
        except OSError as exc:
            return False, f'closing {self.display(writer.path)} failed: {exc.strerror or exc}'
        return True, self.describe(summary)

    def shutdown(self) -> str | None:
        """Close the bag if one is open (node shutdown); returns the stop message or None."""
        if self.writer is None:
            return None
        ok, msg = self.stop()
        return msg

    def describe(self, summary: BagSummary) -> str:
        """``closed <bag>: N messages over D s (topic: count at rate Hz, ...)``."""
        parts = []
        empty = []
        for t in summary.topics.values():
            if t.count == 0:
                empty.append(t.name)
                continue
            rate = t.rate
            parts.append(f'{t.name}: {t.count}' + (f' at {rate:.1f} Hz' if rate else ''))
        msg = (f'closed {self.display(summary.path)}: {summary.message_count} messages over '
               f'{summary.duration:.2f} s ({", ".join(parts) or "none"})')
        if empty:
            msg += f'; no messages on {", ".join(empty)}'
        if self.waiting():
            msg += f'; never published: {", ".join(self.waiting())}'
        return msg
