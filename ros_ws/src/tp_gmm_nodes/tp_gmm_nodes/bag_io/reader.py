"""Reading bags: discovery in a folder, a summary, the messages, with a state and clear errors.

The storage is read by :mod:`.storage` (every topic, the raw messages of the topics asked
for), the types come from the bag's own definitions (:mod:`.definitions`): only the topics
asked for are decoded, and a topic whose definition gives no type (service events of
``ros2 bag record -a``) is listed in ``BagSummary.ignored``, never a reason to refuse a bag.
"""
from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .definitions import resolve_types
from .names import is_recording
from .records import BagError, BagMessage, BagRead, BagSummary, TopicSummary
from .storage import (
    SUFFIX_STORAGE,
    BagMetadata,
    StorageRead,
    StoredTopic,
    read_metadata,
    read_storage,
)

__all__ = ['BAG_SUFFIXES', 'find_bags', 'inspect_bag', 'read_bag']

BAG_SUFFIXES = tuple(SUFFIX_STORAGE)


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
            if 'metadata.yaml' in names or any(n.endswith(BAG_SUFFIXES) for n in names):
                bags.append(entry)
            else:
                ignored.append((entry,
                                'not a bag (a folder without metadata.yaml, .mcap or .db3)'))
        elif entry.suffix in BAG_SUFFIXES:
            bags.append(entry)
        else:
            ignored.append((entry, 'not a bag (a file that is not .mcap or .db3)'))
    return bags, ignored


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


@dataclass
class _Layout:
    """Which files a bag path holds."""

    has_meta: bool
    mcaps: list[Path]
    db3s: list[Path]


def _layout(path: Path) -> _Layout:
    if not path.exists():
        raise BagError(path, 'does not exist')
    if not path.is_dir():
        if path.suffix not in BAG_SUFFIXES:
            raise BagError(path, 'not a bag (a file that is not .mcap or .db3)')
        return _Layout(False, [path] if path.suffix == '.mcap' else [],
                       [path] if path.suffix == '.db3' else [])
    try:
        names = sorted(os.listdir(path))
    except OSError as exc:
        raise BagError(path, f'unreadable folder ({exc.strerror})') from None
    layout = _Layout('metadata.yaml' in names, [path / n for n in names if n.endswith('.mcap')],
                     [path / n for n in names if n.endswith('.db3')])
    if not (layout.has_meta or layout.mcaps or layout.db3s):
        raise BagError(path, 'not a bag (no metadata.yaml, .mcap or .db3 file)')
    return layout


def _read(path: Path, topics: set[str] | None, keep: bool) -> BagRead:
    layout = _layout(path)
    recording = is_recording(path)
    meta, meta_error = None, None
    if layout.has_meta:
        try:
            meta = read_metadata(path)
        except BagError as exc:
            meta_error = exc
    if meta is not None:
        reads = [read_storage(f, meta.storage, topics, keep, bag=path,
                              compression_mode=meta.compression_mode) for f in meta.files]
        storage, serialization = meta.storage, meta.serialization
    else:
        target = _direct_target(path, layout, meta_error)
        reads = [read_storage(target, SUFFIX_STORAGE[target.suffix], topics, keep, bag=path)]
        storage, serialization = SUFFIX_STORAGE[target.suffix], {}
    merged = _merge(reads)
    state, note = _state(path, layout, meta, meta_error, reads, merged, recording)
    summary = BagSummary(path, storage, state, _topic_summaries(merged), merged.message_count,
                         min((t.first_ns for t in merged.topics.values()
                              if t.first_ns is not None), default=None),
                         max((t.last_ns for t in merged.topics.values()
                              if t.last_ns is not None), default=None), note,
                         detail='; '.join(filter(None, (meta_error.detail if meta_error else '',
                                                        merged.problem))))
    resolution = resolve_types({t.name: (t.msgtype, t.definition)
                                for t in merged.topics.values()}, topics)
    summary.ignored = dict(resolution.ignored)
    for t in merged.topics.values():
        fmt = serialization.get(t.name, t.serialization)
        if fmt != 'cdr':
            summary.ignored[t.name] = f'serialization format {fmt!r}, not cdr'
    result = BagRead(summary)
    if keep:
        result.messages = _decode(path, merged, resolution.typestore, summary.ignored,
                                  summary.start_ns)
    return result


def _direct_target(path: Path, layout: _Layout, meta_error: BagError | None) -> Path:
    """The storage file read without (usable) metadata.yaml."""
    if len(layout.mcaps) > 1 or (not layout.mcaps and len(layout.db3s) > 1):
        files = layout.mcaps if len(layout.mcaps) > 1 else layout.db3s
        why = meta_error.reason if meta_error else 'no metadata.yaml'
        raise BagError(path, f'{len(files)} storage files and {why}; a split bag needs its '
                             'metadata.yaml', detail=meta_error.detail if meta_error else '')
    if not (layout.mcaps or layout.db3s):
        assert meta_error is not None
        raise meta_error
    return (layout.mcaps or layout.db3s)[0]


def _merge(reads: list[StorageRead]) -> StorageRead:
    """One StorageRead of a bag split over several files."""
    if len(reads) == 1:
        return reads[0]
    out = StorageRead(reads[0].storage, complete=all(r.complete for r in reads),
                      problem='; '.join(r.problem for r in reads if r.problem))
    for r in reads:
        for name, t in r.topics.items():
            have = out.topics.get(name)
            if have is None:
                out.topics[name] = StoredTopic(t.name, t.msgtype, t.definition, t.count,
                                               t.first_ns, t.last_ns, t.serialization)
                continue
            have.count += t.count
            firsts = [v for v in (have.first_ns, t.first_ns) if v is not None]
            lasts = [v for v in (have.last_ns, t.last_ns) if v is not None]
            have.first_ns = min(firsts) if firsts else None
            have.last_ns = max(lasts) if lasts else None
        for name, msgs in r.raw.items():
            out.raw.setdefault(name, []).extend(msgs)
    for msgs in out.raw.values():
        msgs.sort(key=lambda m: m[0])
    return out


def _span(read: StorageRead) -> str:
    firsts = [t.first_ns for t in read.topics.values() if t.first_ns is not None]
    lasts = [t.last_ns for t in read.topics.values() if t.last_ns is not None]
    return f' up to {(max(lasts) - min(firsts)) * 1e-9:.2f} s' if firsts else ''


def _state(path: Path, layout: _Layout, meta: BagMetadata | None, meta_error: BagError | None,
           reads: list[StorageRead], merged: StorageRead, recording: bool) -> tuple[str, str]:
    """The bag's state and the note that explains it; BagError if nothing is readable."""
    n = merged.message_count
    if recording:
        return 'recording', f'being recorded now: {n} messages so far'
    if meta is not None and merged.complete:
        return 'complete', ''
    bad = next((r for r in reads if not r.complete), None)
    name = (meta.files[reads.index(bad)] if meta is not None and bad is not None
            else (layout.mcaps or layout.db3s or [path])[0]).name
    if meta is not None:
        state, note = 'damaged', f'damaged ({name}: {merged.problem})'
    elif meta_error is not None:
        state, note = 'damaged', f'damaged ({meta_error.reason}); read the {merged.storage} ' \
                                 'file directly'
    elif not path.is_dir() and merged.complete:
        return 'complete', ''
    elif merged.complete:
        state, note = 'interrupted', 'no metadata.yaml (recording interrupted?); read the ' \
                                     f'{merged.storage} file directly'
    else:
        state, note = 'interrupted', 'recording interrupted (no metadata.yaml, mcap not finalised)'
    if not merged.complete and n == 0 and not merged.topics:
        raise BagError(path, f'{state}: nothing readable in {name} ({merged.problem})'
                       + (f'; {meta_error.reason}' if meta_error else ''),
                       detail=meta_error.detail if meta_error else '')
    if merged.complete:
        return state, f'{note}: {n} messages'
    where = f' ({merged.problem})' if meta is None else ''   # else the note says it
    return state, f'{note}: {n} messages recovered{_span(merged)}{where}'


def _topic_summaries(read: StorageRead) -> dict[str, TopicSummary]:
    return {name: TopicSummary(name, t.msgtype, t.count, t.first_ns, t.last_ns)
            for name, t in read.topics.items()}


def _decode(path: Path, read: StorageRead, typestore: Any, ignored: dict[str, str],
            start_ns: int | None) -> dict[str, list[BagMessage]]:
    """The messages of the read topics, deserialized; BagError naming the first bad one."""
    out: dict[str, list[BagMessage]] = {}
    for topic, msgs in read.raw.items():
        if topic in ignored:
            continue
        msgtype = read.topics[topic].msgtype
        decoded = out.setdefault(topic, [])
        for ts, raw in msgs:
            try:
                decoded.append(BagMessage(topic, msgtype, ts,
                                          typestore.deserialize_cdr(raw, msgtype)))
            except Exception as exc:
                lines = str(exc).strip().splitlines()
                cause = lines[0].rsplit(': ', 1)[-1] if lines else type(exc).__name__
                cause = cause if len(cause) <= 60 else cause[:57] + '...'
                at = (ts - start_ns) * 1e-9 if start_ns is not None else 0.0
                raise BagError(path, f'a message on {topic} ({msgtype}) {at:.3f} s into the '
                                     f'bag cannot be decoded ({cause})',
                               detail=f'{type(exc).__name__}: {exc}') from None
    return out
