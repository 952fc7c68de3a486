"""mcap files record by record: complete, unfinished or damaged ones alike.

A writer that died leaves no summary and no footer, so standard readers refuse the file;
this scanner reads record by record (chunked or not, compressed or not) up to the data
section's end, or stops at the first truncated record. Corrupt chunks (bad CRC, bad
compression) are skipped and counted. Schemas are kept as stored (name, encoding, text),
whatever their encoding: what they mean is for :mod:`.definitions`.
"""
from __future__ import annotations

import os
import struct
from binascii import crc32
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .bounded import MAX_CHUNK_BYTES, decompress, open_file
from .records import BagError, TopicSummary

__all__ = ['McapScan', 'MCAP_MAGIC', 'scan_mcap']

MCAP_MAGIC = b'\x89MCAP0\r\n'


@dataclass
class McapScan:
    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int, str, dict[str, str]]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    first: dict[int, int] = field(default_factory=dict)
    last: dict[int, int] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    complete: bool = False
    corrupt: int = 0
    stop_reason: str = ''
    corrupt_reason: str = ''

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


_DATA_END, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x0F, 0x02, 0x03, 0x04, 0x05, 0x06
_DECODE_ERRORS = (ValueError, struct.error, UnicodeDecodeError, RuntimeError, OSError, EOFError)


def scan_mcap(path: Path, topics: set[str] | None, keep: bool) -> McapScan:
    """Read every complete record of an mcap file, stopping at the first truncated one.

    Handles files without summary or footer (a writer that died) and chunked or unchunked
    data. Corrupt chunks (bad CRC, bad compression) are skipped and noted.
    """
    scan = McapScan()
    skipped = 0
    with _open_mcap(path) as f:
        size = os.fstat(f.fileno()).st_size
        pos = 8
        while (record := _next_record(f, scan, pos, size)) is not None:
            op, length = record
            if op == _CHUNK and length > MAX_CHUNK_BYTES + 1024:    # not read into memory
                skipped += 1
                if skipped == 1:
                    scan.corrupt_reason = (f'corrupt record at byte {pos} skipped (a chunk '
                                           f'record of {length} bytes, more than the '
                                           f'{MAX_CHUNK_BYTES} accepted)')
                f.seek(length, os.SEEK_CUR)
            elif op in (_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK):
                rec = f.read(length)
                try:
                    _take(scan, op, rec, topics, keep)
                except _DECODE_ERRORS as exc:
                    skipped += 1
                    if skipped == 1:
                        scan.corrupt_reason = f'corrupt record at byte {pos} skipped ({exc})'
            else:
                f.seek(length, os.SEEK_CUR)
            pos += 9 + length
    if skipped > 1:
        scan.corrupt_reason += f'; {skipped} corrupt records skipped in all'
    scan.corrupt = skipped
    return scan


def _open_mcap(path: Path) -> Any:
    """The file, positioned after its magic; BagError if it cannot be opened (not a regular
    file: never opened blocking) or is no mcap."""
    f = open_file(path, path)
    size = os.fstat(f.fileno()).st_size
    if f.read(8) != MCAP_MAGIC:
        f.close()
        raise BagError(path, f'{path.name} is not an mcap file (bad magic)' if size
                       else f'{path.name} is empty')
    return f


def _next_record(f: Any, scan: McapScan, pos: int, size: int) -> tuple[int, int] | None:
    """The next record's opcode and length; None at the end (``scan.stop_reason`` says why)."""
    head = f.read(9)
    if len(head) < 9:
        scan.stop_reason = ('file ends without footer' if not head
                            else f'truncated record header at byte {pos}')
        return None
    op = head[0]
    (length,) = _U64.unpack_from(head, 1)
    if pos + 9 + length > size:
        scan.stop_reason = f'truncated record at byte {pos} (the last, unfinished write)'
        return None
    if op in (_DATA_END, _FOOTER):   # after the data end comes the summary: not needed
        scan.complete = True
        scan.stop_reason = 'data section complete' if op == _DATA_END else 'footer found'
        return None
    return op, length


def _take(scan: McapScan, op: int, rec: bytes, topics: set[str] | None, keep: bool) -> None:
    """One record; a chunk is checked (size, CRC), decompressed and its records taken in order."""
    if op != _CHUNK:
        _take_record(scan, op, rec, topics, keep)
        return
    _, _, usize, crc = struct.unpack_from('<QQQI', rec, 0)
    if usize > MAX_CHUNK_BYTES:
        raise ValueError(f'a chunk that declares {usize} bytes uncompressed, more than the '
                         f'{MAX_CHUNK_BYTES} accepted')
    compression, p = _str_at(rec, 28)
    (clen,) = _U64.unpack_from(rec, p)
    data = decompress(bytes(rec[p + 8:p + 8 + clen]), compression, usize, 'its data',
                      'its chunk declares')
    if len(data) != usize or (crc and crc32(data) != crc):
        raise ValueError('chunk size or CRC mismatch')
    view = memoryview(data)
    q = 0
    while q + 9 <= len(view):
        (ilen,) = _U64.unpack_from(view, q + 1)
        if q + 9 + ilen > len(view):
            raise ValueError('record runs past its chunk')
        _take_record(scan, view[q], view[q + 9:q + 9 + ilen], topics, keep)
        q += 9 + ilen


def _take_record(scan: McapScan, op: int, rec: bytes | memoryview, topics: set[str] | None,
                 keep: bool) -> None:
    """A schema, channel or message record into ``scan`` (others are ignored)."""
    if op == _SCHEMA:
        (sid,) = _U16.unpack_from(rec, 0)
        name, p = _str_at(rec, 2)
        enc, p = _str_at(rec, p)
        (n,) = _U32.unpack_from(rec, p)
        scan.schemas[sid] = (name, enc, bytes(rec[p + 4:p + 4 + n]).decode('utf-8', 'replace'))
    elif op == _CHANNEL:
        cid, sid = struct.unpack_from('<HH', rec, 0)
        topic, p = _str_at(rec, 4)
        enc, p = _str_at(rec, p)
        scan.channels[cid] = (topic, sid, enc, {})
    elif op == _MESSAGE:
        cid, _, log_time, _ = _MSG_HEAD.unpack_from(rec, 0)
        if cid not in scan.channels:
            return
        scan.counts[cid] = scan.counts.get(cid, 0) + 1
        scan.first.setdefault(cid, log_time)
        scan.last[cid] = log_time
        if keep and (topics is None or scan.channels[cid][0] in topics):
            scan.messages.append((cid, log_time, bytes(rec[_MSG_HEAD.size:])))
