"""A bag's files: ``metadata.yaml``, mcap and sqlite3 storage, read without rosbags' readers.

rosbags' readers open a bag only if every topic's stored definition is one they accept: an
mcap or sqlite3 bag of Jazzy's ``ros2 bag record -a`` (service events with encoding
``unknown``, types without a definition) is refused as a whole. Here the storage gives, per
topic, its type, stored definition (:class:`~.definitions.Definition`), count and time span,
and the raw messages of the topics asked for; what to decode is decided later
(:mod:`.definitions`). mcap files are read record by record (:mod:`.mcap_scan`, which also
recovers unfinished files); sqlite3 files with the standard library, read-only.

Every problem is a :class:`~.records.BagError` with a one-line ``reason`` (for an answer)
and, where there is more, a ``detail`` (for the log).
"""
from __future__ import annotations

import os
import sqlite3
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

from .bounded import (
    MAX_DECOMPRESSED_FILE_BYTES,
    MAX_METADATA_BYTES,
    YamlLimitError,
    declared_frame_size,
    decompress,
    load_yaml,
    open_file,
    read_small_file,
    zstd,
)
from .definitions import Definition
from .mcap_scan import scan_mcap
from .records import BagError

__all__ = ['BagMetadata', 'StorageRead', 'StoredTopic', 'read_metadata', 'read_storage']

STORAGES = ('mcap', 'sqlite3')
SUFFIX_STORAGE = {'.mcap': 'mcap', '.db3': 'sqlite3'}


@dataclass
class StoredTopic:
    """One topic of a storage file: type, stored definition, count, first and last time (ns)."""

    name: str
    msgtype: str
    definition: Definition = field(default_factory=Definition)
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    serialization: str = 'cdr'


@dataclass
class StorageRead:
    """What a storage file holds: its topics and the raw messages of the topics asked for.

    ``complete`` is False for an mcap whose data section ends early or holds corrupt
    chunks; ``problem`` then says where and why.
    """

    storage: str
    topics: dict[str, StoredTopic] = field(default_factory=dict)
    raw: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    complete: bool = True
    problem: str = ''

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())


@dataclass(frozen=True)
class BagMetadata:
    """The parts of ``metadata.yaml`` the reader uses."""

    storage: str
    files: tuple[Path, ...]
    compression_mode: str = ''
    topics: dict[str, str] = field(default_factory=dict)
    serialization: dict[str, str] = field(default_factory=dict)


def _garbage(bag: Path, why: str, detail: str = '') -> BagError:
    return BagError(bag, f'metadata.yaml is garbage ({why})', detail=detail)


def read_metadata(bag: Path) -> BagMetadata:
    """Parse ``<bag>/metadata.yaml``.

    Raises
    ------
    BagError
        If it is not text, not YAML, not rosbag2 metadata, lacks what is needed, names an
        unsupported storage or compression, or lists files that are missing.
    """
    from ruamel.yaml.error import YAMLError
    try:
        data = read_small_file(bag / 'metadata.yaml', bag, MAX_METADATA_BYTES)
        text = data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise _garbage(bag, 'binary data, not text', str(exc)) from None
    try:
        doc = load_yaml(text)
    except YamlLimitError as exc:
        raise _garbage(bag, str(exc)) from None
    except YAMLError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else 'syntax error'
        raise _garbage(bag, f'not YAML: {first[:80]}', str(exc)) from None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise _garbage(bag, 'no rosbag2_bagfile_information mapping')
    try:
        storage = str(info['storage_identifier'])
        names = [str(p) for p in info['relative_file_paths']]
        topic_list = info.get('topics_with_message_count') or []
        topics = {str(t['topic_metadata']['name']): str(t['topic_metadata']['type'])
                  for t in topic_list}
        serialization = {str(t['topic_metadata']['name']):
                         str(t['topic_metadata'].get('serialization_format', 'cdr'))
                         for t in topic_list}
        mode = str(info.get('compression_mode') or '').lower()
        fmt = str(info.get('compression_format') or '').lower()
    except (KeyError, TypeError, AttributeError) as exc:
        raise _garbage(bag, f'no valid {exc} entry' if isinstance(exc, KeyError)
                       else 'entries of the wrong kind', repr(exc)) from None
    if storage not in STORAGES:
        raise BagError(bag, f'storage {storage!r} of metadata.yaml is not supported '
                            '(mcap or sqlite3)')
    mode = '' if mode == 'none' else mode
    if mode not in ('', 'file', 'message') or (mode and fmt != 'zstd'):
        raise BagError(bag, f'compression {mode} {fmt!r} of metadata.yaml is not supported '
                            '(none, or zstd per file or per message)')
    files = tuple(bag / Path(n).name for n in names)
    for f in files:
        if f.exists() and not f.is_file():
            open_file(f, bag).close()          # BagError: not a regular file (what it is)
    missing = [f.name for f in files if not f.is_file()]
    if missing or not files:
        raise BagError(bag, f'metadata.yaml lists {", ".join(missing) or "no file"}, '
                            'not in the bag folder' if missing else 'metadata.yaml lists no file')
    return BagMetadata(storage, files, mode, topics, serialization)


def read_storage(path: Path, storage: str, topics: set[str] | None, keep: bool, *,
                 compression_mode: str = '', bag: Path | None = None) -> StorageRead:
    """Topics and (if ``keep``) raw messages of ``topics`` (all if None) of one storage file.

    ``compression_mode`` is metadata.yaml's: ``'file'`` (the file is zstd-compressed) or
    ``'message'`` (every message is). ``bag`` names the bag in errors (default ``path``).
    """
    bag = bag or path
    with _decompressed(path, bag, compression_mode == 'file') as plain:
        if storage == 'mcap':
            read = _read_mcap(plain, topics, keep)
        else:
            read = _read_sqlite(plain, bag, topics, keep)
    if compression_mode == 'message':
        for topic, msgs in read.raw.items():
            read.raw[topic] = [(ts, _zstd_decompress(data, bag, topic)) for ts, data in msgs]
    return read


def _zstd_decompress(data: bytes, bag: Path, what: str) -> bytes:
    """A message of a per-message compressed bag, inflated to the size its frame declares."""
    try:
        return decompress(data, 'zstd', declared_frame_size(data, 'it'), 'it')
    except ValueError as exc:
        raise BagError(bag, f'a zstd-compressed message of {what} is refused: {exc}',
                       detail=str(exc)) from None


@contextmanager
def _decompressed(path: Path, bag: Path, compressed: bool) -> Iterator[Path]:
    """``path`` itself, or a decompressed copy of a zstd file in a temporary folder."""
    if not compressed:
        yield path
        return
    name = path.name[:-len('.zstd')] if path.name.endswith('.zstd') else path.name
    with tempfile.TemporaryDirectory(prefix='tp_gmm_bag_') as tmp:
        out = Path(tmp) / name
        try:
            with open_file(path, bag) as src, open(out, 'wb') as dst:
                _inflate_file(src, dst)
        except BagError:
            raise
        except ValueError as exc:
            raise BagError(bag, f'{path.name} does not decompress (zstd: {exc})',
                           detail=str(exc)) from None
        yield out


def _inflate_file(src: Any, dst: Any) -> None:
    """Stream the zstd file ``src`` into ``dst``: at most the size its first frame declares
    (if it does) and :data:`MAX_DECOMPRESSED_FILE_BYTES`, checked at every block."""
    head = src.read(18)
    try:
        declared = zstd().get_frame_info(head).decompressed_size
    except Exception:
        declared = None
    src.seek(0)
    limit = MAX_DECOMPRESSED_FILE_BYTES if declared is None else min(
        declared, MAX_DECOMPRESSED_FILE_BYTES)
    written = 0
    try:
        with zstd().open(src, 'rb') as z:
            while block := z.read(1 << 20):
                written += len(block)
                if written > limit:
                    raise ValueError(f'expands beyond the {limit} bytes '
                                     + ('its frame declares' if declared is not None
                                        else 'accepted'))
                dst.write(block)
    except ValueError:
        raise
    except Exception as exc:
        raise ValueError(str(exc) or type(exc).__name__) from None


def _read_mcap(path: Path, topics: set[str] | None, keep: bool) -> StorageRead:
    scan = scan_mcap(path, topics, keep)
    problems = (scan.corrupt_reason if scan.corrupt else '',
                '' if scan.complete else scan.stop_reason)
    read = StorageRead('mcap', complete=scan.complete and not scan.corrupt,
                       problem='; '.join(filter(None, problems)))
    for cid, (topic, sid, encoding, _) in sorted(scan.channels.items()):
        name, def_encoding, text = scan.schemas.get(sid, ('?', '', ''))
        read.topics[topic] = StoredTopic(topic, name, Definition(def_encoding, text),
                                         scan.counts.get(cid, 0), scan.first.get(cid),
                                         scan.last.get(cid), encoding or 'cdr')
    names = {cid: ch[0] for cid, ch in scan.channels.items()}
    for cid, ts, data in sorted(scan.messages, key=lambda m: m[1]):
        read.raw.setdefault(names[cid], []).append((ts, data))
    return read


def _definition_for(msgtype: str, rows: dict[str, Definition]) -> Definition:
    """The stored definition of a type; a service event's is keyed by the service's type."""
    if msgtype in rows:
        return rows[msgtype]
    if '/srv/' in msgtype and msgtype.endswith('_Event'):
        return rows.get(msgtype[:-len('_Event')], Definition())
    return Definition()


def _read_sqlite(path: Path, bag: Path, topics: set[str] | None, keep: bool) -> StorageRead:
    open_file(path, bag).close()      # a FIFO or a device is refused, never handed to sqlite
    uri = 'file:' + quote(os.fspath(path.resolve())) + '?mode=ro&immutable=1'
    try:
        con = sqlite3.connect(uri, uri=True)
    except sqlite3.Error as exc:
        raise BagError(bag, f'{path.name} cannot be opened (sqlite3: {exc})') from None
    try:
        return _query_sqlite(con, topics, keep)
    except sqlite3.DatabaseError as exc:
        cause = ' '.join(str(exc).split())[:80]
        raise BagError(bag, f'damaged: {path.name} is not a readable sqlite3 database ({cause})',
                       detail=repr(exc)) from None
    finally:
        con.close()


_GOOD_ROW = "typeof(topic_id) = 'integer' AND typeof(timestamp) = 'integer' " \
            "AND typeof(data) = 'blob'"
"""A usable row of ``messages`` (sqlite3 stores any type in any column; rosbag2 writes these)."""


def _sqlite_topics(con: sqlite3.Connection, read: StorageRead) -> dict[int, str]:
    """The topics table into ``read.topics``; ids -> names. Rows without an integer id or a
    name are left out (``read.problem`` says so)."""
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if not {'topics', 'messages'} <= tables:
        raise sqlite3.DatabaseError('no topics or messages table')
    rows: dict[str, Definition] = {}
    if 'message_definitions' in tables:
        for type_name, encoding, text in con.execute(
                'SELECT topic_type, encoding, encoded_message_definition FROM '
                'message_definitions ORDER BY id'):
            rows.setdefault(str(type_name), Definition(str(encoding or ''), str(text or '')))
    columns = {r[1] for r in con.execute('PRAGMA table_info(topics)')}
    fmt = 'serialization_format' if 'serialization_format' in columns else "'cdr'"
    ids: dict[int, str] = {}
    bad = 0
    for tid, name, msgtype, serialization in con.execute(
            f'SELECT id, name, type, {fmt} FROM topics ORDER BY id'):
        if not isinstance(tid, int) or not isinstance(name, str) or not name:
            bad += 1
            continue
        ids[tid] = name
        read.topics[name] = StoredTopic(name, str(msgtype), _definition_for(str(msgtype), rows),
                                        serialization=str(serialization or 'cdr'))
    if bad:
        _damaged(read, f'{bad} {"row" if bad == 1 else "rows"} of the topics table without an '
                       'integer id or a name, left out')
    return ids


def _damaged(read: StorageRead, problem: str) -> None:
    read.complete = False
    read.problem = '; '.join(filter(None, (read.problem, problem)))


def _query_sqlite(con: sqlite3.Connection, topics: set[str] | None, keep: bool) -> StorageRead:
    read = StorageRead('sqlite3')
    ids = _sqlite_topics(con, read)
    for tid, count, first, last in con.execute(
            'SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages '
            f'WHERE {_GOOD_ROW} GROUP BY topic_id'):
        if tid in ids:
            t = read.topics[ids[tid]]
            t.count, t.first_ns, t.last_ns = int(count), int(first), int(last)
    bad = con.execute(f'SELECT COUNT(*) FROM messages WHERE NOT ({_GOOD_ROW})').fetchone()[0]
    total = con.execute('SELECT COUNT(*) FROM messages').fetchone()[0]
    if bad:
        _damaged(read, f'{bad} of {total} messages with a NULL or non-integer timestamp or '
                       'no data, left out')
    wanted = [tid for tid, name in ids.items() if topics is None or name in topics]
    if keep and wanted:
        marks = ','.join('?' * len(wanted))
        for tid, ts, data in con.execute(
                f'SELECT topic_id, timestamp, data FROM messages WHERE {_GOOD_ROW} AND '
                f'topic_id IN ({marks}) ORDER BY timestamp, id', wanted):
            read.raw.setdefault(ids[tid], []).append((ts, bytes(data)))
    return read
