"""What a bag is and holds: its state, topics, messages, and the error that names it.

Also the message definitions every part shares (rosbags' ``ROS2_JAZZY`` typestore) and the
QoS records stored with each topic. No ROS import; the first module of :mod:`.bag_io`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ['BAG_STATES', 'BagError', 'BagMessage', 'BagRead', 'BagSummary', 'TopicSummary',
           'default_typestore', 'make_qos']

BAG_STATES = ('complete', 'interrupted', 'damaged', 'recording')

_TYPESTORE: Any = None


def default_typestore() -> Any:
    """The ``ROS2_JAZZY`` typestore of rosbags (built once, shared)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class BagError(ValueError):
    """A bag that cannot be used; ``str()`` is ``'<bag>: <reason>'``.

    Attributes
    ----------
    path : Path
        The bag.
    reason : str
        What is wrong, one line for people, without the bag's name (callers prefix their own
        display name).
    detail : str
        More for the log when there is more (a library's full error text), else ``''``.
    """

    def __init__(self, path: str | os.PathLike[str], reason: str, *, detail: str = '') -> None:
        self.path = Path(path)
        self.reason = reason
        self.detail = detail
        super().__init__(f'{os.fspath(path)}: {reason}')


def make_qos(*, reliability: int = 1, durability: int = 2, history: int = 1, depth: int = 10,
             deadline_ns: int = 0, lifespan_ns: int = 0, liveliness: int = 1,
             liveliness_lease_ns: int = 0, avoid_ros_namespace_conventions: bool = False) -> Any:
    """A rosbags ``Qos`` from rmw enum values (the numbering of ``rclpy.qos`` policies).

    Used for the ``offered_qos_profiles`` stored with each topic (what ``ros2 bag play``
    offers again). Unknown enum values become ``UNKNOWN``.
    """
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    def enum(cls: Any, value: int) -> Any:
        try:
            return cls(int(value))
        except ValueError:
            return cls.UNKNOWN

    def qtime(ns: int) -> Any:
        sec, nsec = divmod(max(0, int(ns)), 1_000_000_000)
        return QosTime(sec, nsec)

    return Qos(enum(QosHistory, history), int(depth), enum(QosReliability, reliability),
               enum(QosDurability, durability), qtime(deadline_ns), qtime(lifespan_ns),
               enum(QosLiveliness, liveliness), qtime(liveliness_lease_ns),
               bool(avoid_ros_namespace_conventions))


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag: type, message count, first and last timestamps (ns, bag time)."""

    name: str
    msgtype: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def rate(self) -> float | None:
        """Mean rate (Hz) from the first to the last message; None below two messages."""
        if (
            self.count < 2
            or self.first_ns is None
            or self.last_ns is None
            or self.last_ns <= self.first_ns
        ):
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class BagSummary:
    """What a bag holds and in which state it is (see the module docstring for ``state``).

    ``start_ns``/``end_ns`` are the first and last message timestamps (bag time, ns), or
    None for an empty bag. ``note`` explains a state other than ``'complete'`` in a line,
    ``detail`` adds what a log should have (a library's error text). ``ignored``
    maps each topic whose messages cannot be decoded (a definition that gives no type, e.g.
    service events) to the short reason; such topics never make a bag unusable.
    """

    path: Path
    storage: str
    state: str
    topics: dict[str, TopicSummary]
    message_count: int
    start_ns: int | None = None
    end_ns: int | None = None
    note: str = ''
    ignored: dict[str, str] = field(default_factory=dict)
    detail: str = ''

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def duration(self) -> float:
        """Seconds from the first to the last message (0 for fewer than two)."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    def describe(self) -> str:
        """A line with the state, then a line per topic (ignored ones marked, with why)."""
        parts = [f'{t.name} ({t.msgtype}): {t.count}' + (f' at {t.rate:.1f} Hz' if t.rate else '')
                 + (f' [ignored: {self.ignored[t.name]}]' if t.name in self.ignored else '')
                 for t in self.topics.values()]
        head = (f'{self.path}: {self.state}, {self.storage}, {self.message_count} messages in '
                f'{self.duration:.2f} s')
        tail = f'; {self.note}' if self.note else ''
        return head + tail + ('\n  ' + '\n  '.join(parts) if parts else '')


@dataclass
class BagMessage:
    """One message read from a bag: bag timestamp (ns) and the deserialized message."""

    topic: str
    msgtype: str
    timestamp: int
    msg: Any


@dataclass
class BagRead:
    """The result of :func:`read_bag`: the summary and the messages of the requested topics."""

    summary: BagSummary
    messages: dict[str, list[BagMessage]] = field(default_factory=dict)

    def topic(self, name: str) -> list[BagMessage]:
        return self.messages.get(name, [])
