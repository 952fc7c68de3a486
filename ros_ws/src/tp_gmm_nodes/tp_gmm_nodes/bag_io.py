"""rosbag2 bags for demonstrations: a crash-tolerant writer and a reader with clear errors.

Writing (:class:`DemoBagWriter`)
    mcap storage through ``rosbags`` (metadata.yaml version 9, typestore ``ROS2_JAZZY``),
    readable by a stock ``ros2 bag``. ``rosbags`` keeps the current mcap chunk (up to 1 MiB)
    in memory and writes the summary, the footer and ``metadata.yaml`` only on close, so a
    process killed with SIGKILL would lose everything not yet in a chunk and leave a file no
    standard reader opens. The writer therefore closes the pending chunk and flushes it to
    the operating system every ``flush_interval`` seconds: after a crash the mcap holds every
    message up to the last flush (at most ``flush_interval`` before the crash) in complete
    chunks, which :func:`read_bag` recovers. A flush is a ``write(2)``, not an ``fsync``: it
    survives the death of the process, not a power cut (``close`` fsyncs).

    While a bag is open, a lock file ``<bag_dir>/.<bag name>.recording`` is held
    (``flock``): readers tell "being recorded now" (lock held) from "interrupted by a
    crash" (lock file left, lock free, or no lock and no ``metadata.yaml``). ``close``
    removes it. A bag is never overwritten: the writer refuses an existing path.

Reading (:func:`inspect_bag`, :func:`read_bag`)
    Any rosbag2 bag folder (mcap or sqlite3, as written by ``ros2 bag record`` or by this
    suite) or a bare ``.mcap``/``.db3`` file, via ``rosbags.highlevel.AnyReader``. Bags that
    are not complete get a :class:`BagSummary` ``state``:

    ``'complete'``     metadata.yaml and the storage read normally;
    ``'interrupted'``  no metadata.yaml (the recorder died): the complete chunks of the mcap
                       are recovered (``note`` says how many messages, up to when);
    ``'damaged'``      metadata.yaml present but the storage is truncated or corrupt: what
                       can be recovered is, and ``note`` says so;
    ``'recording'``    a live recorder holds the bag's lock.

    Anything that cannot be read at all raises :class:`BagError`, whose message names the
    bag and the problem.

Command line::

    python -m tp_gmm_nodes.bag_io info <bag> [<bag> ...]
    python -m tp_gmm_nodes.bag_io recover <interrupted bag> [<new bag>]
"""
from __future__ import annotations

import datetime as _dt
import fcntl
import os
import re
import struct
import sys
import time
from binascii import crc32
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

__all__ = [
    'BAG_STATES',
    'BagError',
    'BagMessage',
    'BagRead',
    'BagSummary',
    'DemoBagWriter',
    'TopicSummary',
    'default_typestore',
    'find_bags',
    'inspect_bag',
    'is_recording',
    'lock_path_for',
    'make_qos',
    'next_bag_path',
    'read_bag',
    'recover_bag',
    'resolve_under_root',
]

BAG_STATES = ('complete', 'interrupted', 'damaged', 'recording')

_MCAP_MAGIC = b'\x89MCAP0\r\n'
_BAG_SUFFIXES = ('.mcap', '.db3')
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
        What is wrong, without the bag's name (callers prefix their own display name).
    """

    def __init__(self, path: str | os.PathLike[str], reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f'{os.fspath(path)}: {reason}')


# --------------------------------------------------------------------------- paths
def resolve_under_root(path: str | os.PathLike[str], root: str | os.PathLike[str], *,
                       what: str = 'path') -> Path:
    """``path`` resolved (symlinks followed, relative to ``root``), refused outside ``root``.

    Parameters
    ----------
    path : path
        Absolute, or relative to ``root``.
    root : path
        The data root (relative to the working directory if relative).
    what : str
        Name used in the error message (e.g. ``'bag_dir'``).

    Raises
    ------
    ValueError
        If ``path`` is empty or resolves outside ``root`` (``..``, an absolute path
        elsewhere, or a symlink pointing out).
    """
    if not os.fspath(path):
        raise ValueError(f'{what} is empty; give a folder under data_root {os.fspath(root)!r}')
    root_res = Path(root).expanduser().resolve()
    candidate = Path(path).expanduser()
    if not candidate.is_absolute():
        candidate = root_res / candidate
    resolved = candidate.resolve()
    if resolved != root_res and not resolved.is_relative_to(root_res):
        raise ValueError(f'{what} {os.fspath(path)!r} resolves to {resolved}, outside data_root '
                         f'{root_res}; refused (set data_root to allow it)')
    return resolved


def lock_path_for(bag: str | os.PathLike[str]) -> Path:
    """The lock file held while ``bag`` is being recorded: ``<parent>/.<name>.recording``."""
    bag = Path(bag)
    return bag.parent / f'.{bag.name}.recording'


def is_recording(bag: str | os.PathLike[str]) -> bool:
    """True if a live process holds the recording lock of ``bag``."""
    lock = lock_path_for(bag)
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


_NAME_RE_CACHE: dict[str, re.Pattern[str]] = {}


def next_bag_path(bag_dir: str | os.PathLike[str], prefix: str = 'demo', *,
                  now: _dt.datetime | None = None) -> Path:
    """A new bag path ``<bag_dir>/<prefix>_YYYYmmdd_HHMMSS_NNN`` that does not exist yet.

    ``NNN`` (three digits or more) is one more than the largest number of any existing
    ``<prefix>_*_NNN`` entry (bags, lock files), so names sort in recording order and two
    bags started in the same second differ. Local time. Existence is checked again when the
    bag is created (:meth:`DemoBagWriter.open` refuses an existing path).
    """
    if not re.fullmatch(r'[A-Za-z0-9][A-Za-z0-9_.-]*', prefix):
        raise ValueError(f'bag prefix {prefix!r} must be letters, digits, _ . - (no slash)')
    pattern = _NAME_RE_CACHE.setdefault(
        prefix, re.compile(rf'^\.?{re.escape(prefix)}_\d{{8}}_\d{{6}}_(\d{{3,}})(?:\.recording)?$'))
    bag_dir = Path(bag_dir)
    highest = 0
    if bag_dir.is_dir():
        for entry in os.listdir(bag_dir):
            m = pattern.match(entry)
            if m:
                highest = max(highest, int(m.group(1)))
    stamp = (now or _dt.datetime.now()).strftime('%Y%m%d_%H%M%S')
    number = highest + 1
    while True:
        path = bag_dir / f'{prefix}_{stamp}_{number:03d}'
        if not path.exists() and not lock_path_for(path).exists():
            return path
        number += 1


def make_qos(*, reliability: int = 1, durability: int = 2, history: int = 1, depth: int = 10,
             deadline_ns: int = 0, lifespan_ns: int = 0, liveliness: int = 1,
             liveliness_lease_ns: int = 0, avoid_ros_namespace_conventions: bool = False) -> Any:
    """A rosbags ``Qos`` from rmw enum values (the numbering of ``rclpy.qos`` policies).

    Used for the ``offered_qos_profiles`` stored with each topic (what ``ros2 bag play``
    offers again). Unknown enum values become ``UNKNOWN``.
    """
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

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


# -------------------------------------------------------------------------- writer
class DemoBagWriter:
    """One bag (mcap, rosbag2 version 9) written so that a crash loses at most a flush interval.

    Parameters
    ----------
    path : path
        The bag folder to create (must not exist).
    flush_interval : float
        Seconds between flushes of the pending chunk to the file (> 0). Shorter loses less
        on a crash and costs a little more index space.
    typestore : rosbags Typestore, optional
        Source of message definitions (default ``ROS2_JAZZY``).
    custom_data : mapping of str to str, optional
        Stored in metadata.yaml ``custom_data``.

    Examples
    --------
    >>> w = DemoBagWriter('bags/demo_x').open()                       # doctest: +SKIP
    >>> w.add_topic('/wam/tool_pose', 'geometry_msgs/msg/PoseStamped')  # doctest: +SKIP
    >>> w.write('/wam/tool_pose', stamp_ns, cdr_bytes)                # doctest: +SKIP
    >>> w.close()                                                     # doctest: +SKIP
    """

    def __init__(self, path: str | os.PathLike[str], *, flush_interval: float = 0.5,
                 typestore: Any = None, custom_data: Mapping[str, str] | None = None) -> None:
        if not (isinstance(flush_interval, (int, float)) and flush_interval > 0):
            raise ValueError(f'flush_interval must be a positive number of seconds, got {flush_interval!r}')
        self.path = Path(path)
        self.flush_interval = float(flush_interval)
        self.typestore = typestore if typestore is not None else default_typestore()
        self.custom_data = dict(custom_data or {})
        self.counts: dict[str, int] = {}
        self.msgtypes: dict[str, str] = {}
        self.first_ns: dict[str, int] = {}
        self.last_ns: dict[str, int] = {}
        self._connections: dict[str, Any] = {}
        self._writer: Any = None
        self._lock_fd: int | None = None
        self._last_flush = 0.0
        self.closed = False

    # ------------------------------------------------------------ lifecycle
    @property
    def is_open(self) -> bool:
        return self._writer is not None

    def open(self) -> 'DemoBagWriter':
        """Take the recording lock, create the bag folder and the mcap file."""
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.errors import WriterError
        if self._writer is not None:
            raise ValueError(f'{self.path}: already open')
        if self.path.exists():
            raise BagError(self.path, 'exists already; bags are never overwritten')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        lock = lock_path_for(self.path)
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise BagError(self.path, f'lock file {lock.name} exists (another recording of this '
                                      'name, or a crashed one); choose a new name') from None
        fcntl.flock(fd, fcntl.LOCK_EX)
        os.write(fd, f'{os.getpid()}\n'.encode())
        self._lock_fd = fd
        try:
            writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            for key, value in self.custom_data.items():
                writer.set_custom_data(str(key), str(value))
            writer.open()
        except (WriterError, OSError) as exc:
            self._release_lock()
            raise BagError(self.path, f'cannot create the bag: {exc}') from None
        self._writer = writer
        self._last_flush = time.monotonic()
        return self

    def __enter__(self) -> 'DemoBagWriter':
        return self.open() if self._writer is None else self

    def __exit__(self, *exc: object) -> None:
        if self._writer is not None:
            self.close()

    def add_topic(self, topic: str, msgtype: str, *, offered_qos: Sequence[Any] = ()) -> None:
        """Declare a topic (a rosbag2 connection); idempotent for the same topic and type.

        Raises
        ------
        ValueError
            If the type is unknown to the typestore or the topic was added with another type.
        """
        self._check_open()
        if topic in self._connections:
            if self.msgtypes[topic] != msgtype:
                raise ValueError(f'{topic} is recorded as {self.msgtypes[topic]}, not {msgtype}')
            return
        if msgtype not in self.typestore.fielddefs:
            raise ValueError(f'message type {msgtype!r} of {topic} is not in the ROS2_JAZZY '
                             'typestore; it cannot be recorded')
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(offered_qos))
        self.msgtypes[topic] = msgtype
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message; flushes if ``flush_interval`` has passed."""
        self._check_open()
        conn = self._connections.get(topic)
        if conn is None:
            raise ValueError(f'{topic} was not added to {self.path} (call add_topic first)')
        ts = int(timestamp_ns)
        self._writer.write(conn, ts, data)
        self.counts[topic] += 1
        if topic not in self.first_ns:
            self.first_ns[topic] = ts
        self.last_ns[topic] = ts
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Close the pending mcap chunk and hand it to the operating system (no fsync)."""
        if self._writer is None:
            return
        storage = self._writer.storage
        chunk = getattr(storage, 'chunk', None)
        # rosbags' McapWriter (pinned version) keeps the pending chunk in chunk.bio.
        if chunk is not None and chunk.bio.tell() and hasattr(storage, 'close_chunk'):
            storage.close_chunk()
        bio = getattr(storage, 'bio', None)
        if bio is not None:
            bio.flush()
        self._last_flush = time.monotonic()

    def close(self) -> 'BagSummary':
        """Write the index, footer and metadata.yaml, fsync, release the lock; returns the summary."""
        self._check_open()
        writer, self._writer = self._writer, None
        try:
            writer.close()
            for f in (self.path / f'{self.path.name}.mcap', self.path / 'metadata.yaml'):
                _fsync_path(f)
            _fsync_path(self.path, directory=True)
        finally:
            self._release_lock(remove=True)
            self.closed = True
        return self.summary(state='complete')

    def abort(self) -> None:
        """Stop writing without finishing the file (what a crash leaves, minus the lost chunk)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                self.flush_storage(writer)
            finally:
                writer.abort()
        self._release_lock(remove=False)

    @staticmethod
    def flush_storage(writer: Any) -> None:
        storage = writer.storage
        if storage is not None and getattr(storage, 'chunk', None) is not None \
                and storage.chunk.bio.tell() and hasattr(storage, 'close_chunk'):
            storage.close_chunk()

    def summary(self, state: str = 'complete') -> 'BagSummary':
        """Counts and times written so far."""
        topics = {t: TopicSummary(t, self.msgtypes[t], self.counts[t],
                                  self.first_ns.get(t), self.last_ns.get(t)) for t in self.msgtypes}
        starts = [v for v in self.first_ns.values()]
        ends = [v for v in self.last_ns.values()]
        return BagSummary(self.path, 'mcap', state, topics, sum(self.counts.values()),
                          min(starts) if starts else None, max(ends) if ends else None)

    # -------------------------------------------------------------- helpers
    def _check_open(self) -> None:
        if self._writer is None:
            raise ValueError(f'{self.path}: not open')

    def _release_lock(self, remove: bool = False) -> None:
        fd, self._lock_fd = self._lock_fd, None
        if fd is None:
            return
        if remove:
            try:
                os.unlink(lock_path_for(self.path))
            except FileNotFoundError:
                pass
        os.close(fd)


def _fsync_path(path: Path, directory: bool = False) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - not supported on every file system
        pass
    finally:
        os.close(fd)


# ------------------------------------------------------------------ summaries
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
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class BagSummary:
    """What a bag holds and in which state it is (see the module docstring for ``state``).

    ``start_ns``/``end_ns`` are the first and last message timestamps (bag time, ns), or
    None for an empty bag. ``note`` explains a state other than ``'complete'``.
    """

    path: Path
    storage: str
    state: str
    topics: dict[str, TopicSummary]
    message_count: int
    start_ns: int | None = None
    end_ns: int | None = None
    note: str = ''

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
        """One line: state, counts per topic."""
        parts = [f'{t.name} ({t.msgtype}): {t.count}' + (f' at {t.rate:.1f} Hz' if t.rate else '')
                 for t in self.topics.values()]
        head = f'{self.path}: {self.state}, {self.storage}, {self.message_count} messages in {self.duration:.2f} s'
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


# ------------------------------------------------------------------ discovery
def find_bags(bag_dir: str | os.PathLike[str]) -> tuple[list[Path], list[tuple[Path, str]]]:
    """Bags directly inside ``bag_dir`` (sorted by name) and the entries that are not bags.

    A bag is a folder holding ``metadata.yaml`` or a ``.mcap``/``.db3`` file, or a bare
    ``.mcap``/``.db3`` file. Hidden entries (``.name``, e.g. recording locks) are skipped
    silently; anything else is returned in the second list with the reason.

    Raises
    ------
    ValueError
        If ``bag_dir`` does not exist or is not a folder.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.exists():
        raise ValueError(f'bag folder {bag_dir} does not exist')
    if not bag_dir.is_dir():
        raise ValueError(f'bag folder {bag_dir} is not a folder')
    bags: list[Path] = []
    ignored: list[tuple[Path, str]] = []
    for entry in sorted(bag_dir.iterdir()):
        if entry.name.startswith('.'):
            continue
        if entry.is_dir():
            try:
                names = os.listdir(entry)
            except OSError as exc:
                ignored.append((entry, f'unreadable folder ({exc.strerror})'))
                continue
            if 'metadata.yaml' in names or any(n.endswith(_BAG_SUFFIXES) for n in names):
                bags.append(entry)
            else:
                ignored.append((entry, 'not a bag (a folder without metadata.yaml, .mcap or .db3)'))
        elif entry.suffix in _BAG_SUFFIXES:
            bags.append(entry)
        else:
            ignored.append((entry, 'not a bag (a file that is not .mcap or .db3)'))
    return bags, ignored


# -------------------------------------------------------------------- reading
def inspect_bag(path: str | os.PathLike[str]) -> BagSummary:
    """The :class:`BagSummary` of a bag without reading its messages (complete bags).

    Raises
    ------
    BagError
        If it is not a bag or nothing in it can be read.
    """
    return _read(Path(path), topics=None, keep=False).summary


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None, *,
             allow_incomplete: bool = True) -> BagRead:
    """Read and deserialize the messages of ``topics`` (all topics if None), in time order.

    Parameters
    ----------
    path : path
        A bag folder or a bare ``.mcap``/``.db3`` file.
    topics : iterable of str, optional
        Topics to read; absent ones are simply missing from the result.
    allow_incomplete : bool
        Return what is recoverable from an ``'interrupted'`` or ``'damaged'`` bag
        (``summary.state`` and ``summary.note`` say so); False raises :class:`BagError`.

    Raises
    ------
    BagError
        Not a bag, unreadable, being recorded, or incomplete and ``allow_incomplete`` is False.
    """
    wanted = None if topics is None else set(topics)
    result = _read(Path(path), topics=wanted, keep=True)
    if result.summary.state == 'recording':
        raise BagError(path, 'is being recorded now (a running demo_recorder holds its lock); '
                             'stop the recording first')
    if not allow_incomplete and result.summary.state != 'complete':
        raise BagError(path, result.summary.note or f'bag is {result.summary.state}')
    return result


def _read(path: Path, topics: set[str] | None, keep: bool) -> BagRead:
    if not path.exists():
        raise BagError(path, 'does not exist')
    recording = is_recording(path)
    if path.is_dir():
        try:
            names = sorted(os.listdir(path))
        except OSError as exc:
            raise BagError(path, f'unreadable folder ({exc.strerror})') from None
        mcaps = [path / n for n in names if n.endswith('.mcap')]
        db3s = [path / n for n in names if n.endswith('.db3')]
        has_meta = 'metadata.yaml' in names
        if not (has_meta or mcaps or db3s):
            raise BagError(path, 'not a bag (no metadata.yaml, .mcap or .db3 file)')
    else:
        if path.suffix not in _BAG_SUFFIXES:
            raise BagError(path, 'not a bag (a file that is not .mcap or .db3)')
        has_meta, mcaps, db3s = False, [path] if path.suffix == '.mcap' else [], \
            [path] if path.suffix == '.db3' else []

    if has_meta or (not path.is_dir()) or (db3s and not mcaps):
        target = path if has_meta or not path.is_dir() else db3s[0]
        try:
            result = _read_any(path, target, topics, keep)
            if not has_meta and path.is_dir():
                result.summary.state = 'interrupted'
                result.summary.note = (f'no metadata.yaml (recording interrupted?); read '
                                       f'{target.name} directly: {result.summary.message_count} messages')
            if recording:
                result.summary.state = 'recording'
            return result
        except BagError as exc:
            if not mcaps:
                raise
            primary = exc.reason
    else:
        primary = ''
    # Unfinished or damaged mcap: recover the complete chunks.
    if len(mcaps) > 1:
        raise BagError(path, f'{len(mcaps)} mcap files and no readable metadata.yaml; '
                             'split bags cannot be recovered automatically')
    scan = _scan_mcap(mcaps[0], topics, keep)
    if recording:
        state = 'recording'
        note = f'being recorded now: {scan.count} messages so far'
    elif has_meta:
        state = 'damaged'
        note = (f'damaged ({primary}); {scan.count} messages recovered'
                + (f' up to {scan.span:.2f} s' if scan.count else '') + f' ({scan.stop_reason})')
    else:
        state = 'interrupted'
        note = (f'recording interrupted (no metadata.yaml, mcap not finalised): {scan.count} '
                'messages recovered' + (f' up to {scan.span:.2f} s' if scan.count else '')
                + f' ({scan.stop_reason})')
    if scan.count == 0 and not recording and not scan.channels:
        raise BagError(path, f'{state}: nothing readable in {mcaps[0].name} ({scan.stop_reason})'
                       + (f'; {primary}' if primary else ''))
    summary = BagSummary(path, 'mcap', state, scan.topic_summaries(), scan.count,
                         scan.start_ns, scan.end_ns, note)
    result = BagRead(summary)
    if keep:
        result.messages = scan.deserialize(path)
    return result


def _read_any(bag: Path, target: Path, topics: set[str] | None, keep: bool) -> BagRead:
    """Read through rosbags' AnyReader; every failure becomes a BagError naming ``bag``."""
    from rosbags.highlevel import AnyReader
    try:
        with AnyReader([target], default_typestore=default_typestore()) as reader:
            storage = _storage_of(reader, target)
            infos = reader.topics
            topic_summaries: dict[str, TopicSummary] = {}
            for name, info in infos.items():
                topic_summaries[name] = TopicSummary(name, info.msgtype or '?', int(info.msgcount))
            count = int(reader.message_count)
            start = int(reader.start_time) if count else None
            end = int(reader.end_time) - 1 if count else None
            result = BagRead(BagSummary(bag, storage, 'complete', topic_summaries, count, start, end))
            if not keep:
                return result
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            out: dict[str, list[BagMessage]] = {}
            first: dict[str, int] = {}
            last: dict[str, int] = {}
            if conns:
                for conn, ts, raw in reader.messages(connections=conns):
                    try:
                        msg = reader.deserialize(raw, conn.msgtype)
                    except Exception as exc:  # noqa: BLE001 - any decoding failure is a bad message
                        raise BagError(bag, f'a message on {conn.topic} ({conn.msgtype}) at '
                                            f'{ts * 1e-9:.3f} s cannot be decoded ({exc})') from None
                    out.setdefault(conn.topic, []).append(BagMessage(conn.topic, conn.msgtype, ts, msg))
                    first.setdefault(conn.topic, ts)
                    last[conn.topic] = ts
            for name, msgs in out.items():
                s = topic_summaries[name]
                topic_summaries[name] = TopicSummary(name, s.msgtype, s.count, first[name], last[name])
            result.messages = out
            return result
    except BagError:
        raise
    except FileNotFoundError as exc:
        raise BagError(bag, f'unreadable: {exc}') from None
    except Exception as exc:  # noqa: BLE001 - rosbags raises many types for damaged files
        raise BagError(bag, f'unreadable or damaged ({type(exc).__name__}: {exc})') from None


def _storage_of(reader: Any, target: Path) -> str:
    if target.suffix == '.mcap':
        return 'mcap'
    if target.suffix == '.db3':
        return 'sqlite3'
    try:
        meta = (target / 'metadata.yaml').read_text()
        m = re.search(r'storage_identifier:\s*(\S+)', meta)
        if m:
            return m.group(1).strip('\'"')
    except OSError:
        pass
    return '?'


# ------------------------------------------------------------- mcap recovery
@dataclass
class _McapScan:
    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int, str, dict[str, str]]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    first: dict[int, int] = field(default_factory=dict)
    last: dict[int, int] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    complete: bool = False
    stop_reason: str = ''

    @property
    def count(self) -> int:
        return sum(self.counts.values())

    @property
    def start_ns(self) -> int | None:
        return min(self.first.values()) if self.first else None

    @property
    def end_ns(self) -> int | None:
        return max(self.last.values()) if self.last else None

    @property
    def span(self) -> float:
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) * 1e-9  # type: ignore[operator]

    def msgtype(self, cid: int) -> str:
        sid = self.channels[cid][1]
        return self.schemas[sid][0] if sid in self.schemas else '?'

    def topic_summaries(self) -> dict[str, TopicSummary]:
        out: dict[str, TopicSummary] = {}
        for cid, (topic, _, _, _) in sorted(self.channels.items()):
            out[topic] = TopicSummary(topic, self.msgtype(cid), self.counts.get(cid, 0),
                                      self.first.get(cid), self.last.get(cid))
        return out

    def typestore(self) -> Any:
        """ROS2_JAZZY plus any type whose definition is only in the file's schemas."""
        base = default_typestore()
        missing = {name: (enc, data) for name, enc, data in self.schemas.values()
                   if name not in base.fielddefs and data}
        if not missing:
            return base
        from rosbags.typesys import Stores, get_typestore, get_types_from_idl, get_types_from_msg
        store = get_typestore(Stores.ROS2_JAZZY)
        types: dict[str, Any] = {}
        for name, (enc, data) in missing.items():
            try:
                types.update(get_types_from_msg(data, name) if enc == 'ros2msg' else get_types_from_idl(data))
            except Exception:  # noqa: BLE001 - an unparsable schema only makes its topic undecodable
                continue
        store.register(types)
        return store

    def deserialize(self, path: Path) -> dict[str, list[BagMessage]]:
        store = self.typestore()
        out: dict[str, list[BagMessage]] = {}
        for cid, ts, raw in sorted(self.messages, key=lambda m: m[1]):
            topic = self.channels[cid][0]
            msgtype = self.msgtype(cid)
            try:
                msg = store.deserialize_cdr(raw, msgtype)
            except Exception as exc:  # noqa: BLE001
                raise BagError(path, f'a recovered message on {topic} ({msgtype}) cannot be '
                                     f'decoded ({exc})') from None
            out.setdefault(topic, []).append(BagMessage(topic, msgtype, ts, msg))
        return out


_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_MSG_HEAD = struct.Struct('<HIQQ')


def _str_at(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise ValueError('string runs past its record')
    return bytes(buf[pos + 4:end]).decode('utf-8'), end


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        if sys.version_info >= (3, 14):  # pragma: no cover
            from compression import zstd
        else:
            from backports import zstd
        return zstd.decompress(data)
    if compression == 'lz4':
        from lz4.frame import decompress
        return decompress(data)
    raise ValueError(f'unsupported chunk compression {compression!r}')


def _scan_mcap(path: Path, topics: set[str] | None, keep: bool) -> _McapScan:
    """Read every complete record of an mcap file, stopping at the first truncated one.

    Handles files without summary or footer (a writer that died) and chunked or unchunked
    data. Corrupt chunks (bad CRC, bad compression) are skipped and noted.
    """
    scan = _McapScan()
    skipped_chunks = 0
    try:
        f = open(path, 'rb')
    except OSError as exc:
        raise BagError(path, f'cannot open {path.name} ({exc.strerror})') from None
    with f:
        size = os.fstat(f.fileno()).st_size
        if f.read(8) != _MCAP_MAGIC:
            raise BagError(path, f'{path.name} is not an mcap file (bad magic)' if size else f'{path.name} is empty')
        pos = 8

        def handle(op: int, rec: bytes | memoryview) -> None:
            if op == 0x03:
                (sid,) = _U16.unpack_from(rec, 0)
                name, p = _str_at(rec, 2)
                enc, p = _str_at(rec, p)
                (n,) = _U32.unpack_from(rec, p)
                scan.schemas[sid] = (name, enc, bytes(rec[p + 4:p + 4 + n]).decode('utf-8', 'replace'))
            elif op == 0x04:
                cid, sid = struct.unpack_from('<HH', rec, 0)
                topic, p = _str_at(rec, 4)
                enc, p = _str_at(rec, p)
                scan.channels[cid] = (topic, sid, enc, {})
            elif op == 0x05:
                cid, _, log_time, _ = _MSG_HEAD.unpack_from(rec, 0)
                if cid not in scan.channels:
                    return
                scan.counts[cid] = scan.counts.get(cid, 0) + 1
                scan.first.setdefault(cid, log_time)
                scan.last[cid] = log_time
                if keep and (topics is None or scan.channels[cid][0] in topics):
                    scan.messages.append((cid, log_time, bytes(rec[_MSG_HEAD.size:])))

        while True:
            head = f.read(9)
            if len(head) == 0:
                scan.stop_reason = 'file ends without footer'
                break
            if len(head) < 9:
                scan.stop_reason = f'truncated record header at byte {pos}'
                break
            op = head[0]
            (length,) = _U64.unpack_from(head, 1)
            if pos + 9 + length > size:
                scan.stop_reason = f'truncated record at byte {pos} (the last, unfinished write)'
                break
            if op == 0x0F:  # data end: what follows is the summary, which we do not need
                scan.complete = True
                scan.stop_reason = 'data section complete'
                break
            if op == 0x02:
                scan.complete = True
                scan.stop_reason = 'footer found'
                break
            if op in (0x03, 0x04, 0x05, 0x06):
                rec = f.read(length)
                try:
                    if op == 0x06:
                        _, _, usize, crc = struct.unpack_from('<QQQI', rec, 0)
                        compression, p = _str_at(rec, 28)
                        (clen,) = _U64.unpack_from(rec, p)
                        data = _decompress(bytes(rec[p + 8:p + 8 + clen]), compression, usize)
                        if len(data) != usize or (crc and crc32(data) != crc):
                            raise ValueError('chunk size or CRC mismatch')
                        view = memoryview(data)
                        q = 0
                        while q + 9 <= len(view):
                            iop = view[q]
                            (ilen,) = _U64.unpack_from(view, q + 1)
                            if q + 9 + ilen > len(view):
                                raise ValueError('record runs past its chunk')
                            handle(iop, view[q + 9:q + 9 + ilen])
                            q += 9 + ilen
                    else:
                        handle(op, rec)
                except (ValueError, struct.error, UnicodeDecodeError, RuntimeError, OSError) as exc:
                    skipped_chunks += 1
                    if skipped_chunks == 1:
                        scan.stop_reason = f'corrupt record at byte {pos} skipped ({exc})'
            else:
                f.seek(length, os.SEEK_CUR)
            pos += 9 + length
    if skipped_chunks > 1:
        scan.stop_reason += f'; {skipped_chunks} corrupt records skipped in all'
    return scan


# ---------------------------------------------------------------- recovery
def recover_bag(src: str | os.PathLike[str], dst: str | os.PathLike[str] | None = None) -> BagSummary:
    """Write the recoverable messages of an interrupted or damaged bag into a new complete bag.

    Parameters
    ----------
    src : path
        The interrupted bag (left untouched).
    dst : path, optional
        The new bag (default ``<src>_recovered``); never overwritten.

    Returns
    -------
    BagSummary of the new bag.
    """
    src = Path(src)
    dst = Path(dst) if dst is not None else src.with_name(src.name + '_recovered')
    summary = inspect_bag(src)
    if summary.state == 'complete':
        raise BagError(src, 'is complete; nothing to recover')
    if summary.state == 'recording':
        raise BagError(src, 'is being recorded now; stop the recording first')
    mcaps = sorted(src.glob('*.mcap')) if src.is_dir() else [src]
    if summary.storage != 'mcap' or len(mcaps) != 1:
        raise BagError(src, 'only a single-file mcap bag can be recovered here; for sqlite3 '
                            'use `ros2 bag reindex`')
    scan = _scan_mcap(mcaps[0], None, keep=True)
    store = default_typestore()
    writer = DemoBagWriter(dst, typestore=store,
                           custom_data={'tp_gmm_nodes.recovered_from': str(src),
                                        'tp_gmm_nodes.recovery_note': summary.note})
    writer.open()
    try:
        for cid, (topic, _, _, _) in sorted(scan.channels.items()):
            writer.add_topic(topic, scan.msgtype(cid))
        for cid, ts, raw in sorted(scan.messages, key=lambda m: m[1]):
            writer.write(scan.channels[cid][0], ts, raw)
    except BaseException:
        writer.abort()
        raise
    return writer.close()


# ---------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    """``info <bag>...`` or ``recover <bag> [<dst>]``; returns the exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in ('info', 'recover'):
        print(__doc__.split('Command line::')[1].strip() if __doc__ else '', file=sys.stderr)
        return 2
    status = 0
    if args[0] == 'info':
        for bag in args[1:]:
            try:
                print(inspect_bag(bag).describe())
            except BagError as exc:
                print(exc, file=sys.stderr)
                status = 1
        return status
    if len(args) not in (2, 3):
        print('usage: recover <bag> [<dst>]', file=sys.stderr)
        return 2
    try:
        print(recover_bag(args[1], args[2] if len(args) == 3 else None).describe())
    except BagError as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
