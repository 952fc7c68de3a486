"""Limits on what reading a bag may cost, enforced while reading: files, decompression, YAML.

A bag comes from another machine and may be damaged or hostile. Here:

* :func:`open_file`: only regular files are opened (a FIFO would block the reader for ever,
  ``/dev/zero`` never ends), without blocking (:mod:`tp_gmm_core.bounded_files`);
* :func:`decompress`: zstd or lz4 data inflated at most to a stated size (an mcap chunk's
  declared uncompressed size, a message's declared frame size): a stream that expands
  beyond it is refused when it gets there, never inflated whole;
* :func:`load_yaml`: ``metadata.yaml`` parsed event by event, at most :data:`MAX_YAML_DEPTH`
  levels deep, :data:`MAX_YAML_NODES` nodes, no aliases (rosbag2 writes none; they would
  let a small file stand for an exponentially large document), after the file was read at
  most :data:`MAX_METADATA_BYTES` long.

Every refusal is a ``ValueError`` (or :class:`~.records.BagError`) with one line saying which
limit.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from tp_gmm_core.bounded_files import FileRefusedError, open_regular, read_at_most

from .records import BagError

__all__ = ['MAX_CHUNK_BYTES', 'MAX_DECOMPRESSED_FILE_BYTES', 'MAX_MESSAGE_BYTES',
           'MAX_METADATA_BYTES', 'MAX_YAML_DEPTH', 'MAX_YAML_NODES', 'YamlLimitError',
           'declared_frame_size', 'decompress', 'load_yaml', 'open_file', 'read_small_file',
           'zstd']

MAX_METADATA_BYTES = 1024 * 1024
"""Largest ``metadata.yaml`` read (rosbag2's is ~0.4 kB a topic: 2,500 topics in 1 MiB)."""
MAX_YAML_DEPTH = 32
"""Deepest nesting of ``metadata.yaml`` accepted (rosbag2 writes 6 levels)."""
MAX_YAML_NODES = 50_000
"""Most scalars, lists and mappings in ``metadata.yaml`` (rosbag2 writes ~10 a topic; the
parser, pure Python, takes about a second for that many)."""
MAX_CHUNK_BYTES = 256 * 1024 * 1024
"""Largest uncompressed size an mcap chunk may declare (writers chunk at about 1 MiB; a
larger message gets a chunk of its own size)."""
MAX_MESSAGE_BYTES = 256 * 1024 * 1024
"""Largest message a per-message compressed bag may declare."""
MAX_DECOMPRESSED_FILE_BYTES = 16 * 1024 * 1024 * 1024
"""Largest decompressed copy of a file-compressed storage file (written to a temporary
folder, never held in memory)."""


def zstd() -> Any:
    """The zstd module (``compression.zstd`` from Python 3.14, else ``backports.zstd``)."""
    if sys.version_info >= (3, 14):  # pragma: no cover
        from compression import zstd as module
    else:
        from backports import zstd as module
    return module


def open_file(path: Path, bag: Path) -> BinaryIO:
    """``path`` (a file of ``bag``) opened for reading if it is a regular file.

    Raises
    ------
    BagError
        ``'<name> is not a regular file (a FIFO); refused'`` or ``'cannot open <name> (...)'``.
    """
    try:
        return open_regular(path, path.name)
    except FileRefusedError as exc:
        raise BagError(bag, f'{path.name} is not a regular file ({exc.kind}); refused'
                       if exc.kind else f'cannot open {path.name} ({exc.cause})') from None


def read_small_file(path: Path, bag: Path, limit: int) -> bytes:
    """The bytes of ``path``, a regular file of at most ``limit`` bytes (checked while read)."""
    with open_file(path, bag) as f:
        try:
            return read_at_most(f, limit, path.name)
        except FileRefusedError as exc:
            raise BagError(bag, f'cannot read {path.name} ({exc.cause})') from None
        except ValueError:
            raise BagError(bag, f'{path.name} is too large (more than {limit} bytes)') from None


# ---------------------------------------------------------------------- decompression
def _inflate(make: Any, data: bytes, limit: int, what: str, by: str) -> bytes:
    """Every frame of ``data`` (zstd or lz4: ``make()`` a decompressor), concatenated, at
    most ``limit`` bytes: refused as soon as the output would pass it."""
    out = bytearray()
    while data:
        inflater = make()
        try:
            out += inflater.decompress(data, max_length=limit + 1 - len(out))
        except Exception as exc:
            raise ValueError(f'{what} does not decompress ({exc})') from None
        if len(out) > limit:
            raise ValueError(f'{what} expands beyond the {limit} bytes {by}')
        if not inflater.eof:
            raise ValueError(f'{what} ends inside a compressed frame')
        data = inflater.unused_data
    return bytes(out)


def decompress(data: bytes, compression: str, limit: int, what: str,
               by: str = 'declared') -> bytes:
    """``data`` decompressed (``''``: as it is), refused as soon as it passes ``limit`` bytes.

    Raises
    ------
    ValueError
        ``'<what> expands beyond the <limit> bytes <by>'``, a damaged stream, or an
        unsupported compression.
    """
    if compression == '':
        return data
    if compression == 'zstd':
        return _inflate(zstd().ZstdDecompressor, data, limit, what, by)
    if compression == 'lz4':
        from lz4.frame import LZ4FrameDecompressor
        return _inflate(LZ4FrameDecompressor, data, limit, what, by)
    raise ValueError(f'unsupported compression {compression!r}')


def declared_frame_size(data: bytes, what: str) -> int:
    """The content size a zstd frame declares (rosbag2 declares it for every message)."""
    try:
        size = zstd().get_frame_info(data).decompressed_size
    except Exception as exc:
        raise ValueError(f'{what} is not zstd data ({exc})') from None
    if size is None:
        raise ValueError(f'{what} declares no size (rosbag2 always does)')
    if size > MAX_MESSAGE_BYTES:
        raise ValueError(f'{what} declares {size} bytes, more than the {MAX_MESSAGE_BYTES} '
                         'accepted')
    return int(size)


# ----------------------------------------------------------------------------- YAML
class YamlLimitError(ValueError):
    """``metadata.yaml`` is beyond a limit (``str()``: which, for a reason)."""


_INT = re.compile(r'[-+]?[0-9]+')
_NULL = ('', '~', 'null', 'Null', 'NULL')
_BOOL = {'true': True, 'True': True, 'TRUE': True, 'false': False, 'False': False,
         'FALSE': False}


def _scalar(event: Any) -> Any:
    """A YAML 1.2 core-schema value of a plain scalar; any other scalar is its text."""
    text = event.value
    if event.style:                      # quoted or block: a string whatever it says
        return text
    if text in _NULL:
        return None
    if text in _BOOL:
        return _BOOL[text]
    return int(text) if _INT.fullmatch(text) else text


class _Builder:
    """Builds the document from parser events; refuses depth, size and aliases."""

    def __init__(self) -> None:
        self.stack: list[Any] = []
        self.keys: list[Any] = []            # per open mapping: the pending key, or _KEY
        self.root: Any = None
        self.documents = 0
        self.nodes = 0

    def add(self, value: Any, opens: bool = False) -> None:
        self.nodes += 1
        if self.nodes > MAX_YAML_NODES:
            raise YamlLimitError(f'more than {MAX_YAML_NODES} YAML nodes')
        if not self.stack:
            self.root = value
        elif isinstance(self.stack[-1], list):
            self.stack[-1].append(value)
        elif self.keys[-1] is _KEY:
            if opens:
                raise YamlLimitError('a mapping key that is not a scalar')
            self.keys[-1] = value
        else:
            self.stack[-1][self.keys[-1]] = value
            self.keys[-1] = _KEY
        if opens:
            if len(self.stack) >= MAX_YAML_DEPTH:
                raise YamlLimitError(f'nested deeper than {MAX_YAML_DEPTH} levels')
            self.stack.append(value)
            self.keys.append(_KEY if isinstance(value, dict) else None)

    def close(self) -> None:
        self.stack.pop()
        self.keys.pop()


_KEY = object()


def _flow_depth(text: str) -> int:
    """The deepest nesting of ``[``/``{`` in ``text`` (quotes not considered: an upper
    bound of the flow collections' depth)."""
    codes = np.frombuffer(text.encode('utf-8', 'replace'), dtype=np.uint8)
    deepest, level = 0, 0
    for start in range(0, len(codes), 1 << 20):        # int32 steps of 1 MiB at a time
        block = codes[start:start + (1 << 20)]
        steps = ((block == 0x5B) | (block == 0x7B)).astype(np.int32)     # [ {
        steps -= (block == 0x5D) | (block == 0x7D)                         # ] }
        levels = level + np.cumsum(steps)
        deepest, level = max(deepest, int(levels.max(initial=level))), int(levels[-1])
    return deepest


def load_yaml(text: str) -> Any:
    """The single document of ``text`` (plain Python values), parsed within the limits.

    Flow collections (``[[[...``) are counted before parsing: the scanner looks up to 1024
    characters ahead for a simple key at each of them, seconds for a deep one.

    Raises
    ------
    YamlLimitError
        Deeper than :data:`MAX_YAML_DEPTH`, more than :data:`MAX_YAML_NODES` nodes, aliases,
        a non-scalar mapping key or more than one document.
    ruamel.yaml.error.YAMLError
        Not YAML.
    """
    from ruamel.yaml import YAML, events
    if _flow_depth(text) > MAX_YAML_DEPTH:
        raise YamlLimitError(f'nested deeper than {MAX_YAML_DEPTH} levels')
    builder = _Builder()
    for event in YAML(typ='safe', pure=True).parse(text):
        if isinstance(event, events.AliasEvent):
            raise YamlLimitError('YAML aliases, which rosbag2 never writes')
        if isinstance(event, events.DocumentStartEvent):
            builder.documents += 1
            if builder.documents > 1:
                raise YamlLimitError('more than one YAML document')
        elif isinstance(event, events.ScalarEvent):
            builder.add(_scalar(event))
        elif isinstance(event, (events.MappingStartEvent, events.SequenceStartEvent)):
            builder.add({} if isinstance(event, events.MappingStartEvent) else [], opens=True)
        elif isinstance(event, (events.MappingEndEvent, events.SequenceEndEvent)):
            builder.close()
    return builder.root
