"""A complete copy of what an interrupted or damaged bag still holds."""
from __future__ import annotations

import os
from pathlib import Path

from .definitions import resolve_types
from .reader import inspect_bag
from .records import BagError, BagSummary
from .storage import read_storage
from .writer import DemoBagWriter

__all__ = ['recover_bag']


def recover_bag(src: str | os.PathLike[str],
                dst: str | os.PathLike[str] | None = None) -> BagSummary:
    """Write the recoverable messages of an interrupted or damaged bag into a new complete bag.

    Every topic whose messages can be decoded is copied (with the bag's own definition of
    its type); the others (see :mod:`.definitions`, e.g. service events) are left out, and
    the new bag's ``metadata.yaml`` ``custom_data`` and the returned summary's ``ignored``
    name them.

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
    read = read_storage(mcaps[0], 'mcap', None, keep=True, bag=src)
    types = resolve_types({t.name: (t.msgtype, t.definition) for t in read.topics.values()})
    left_out = dict(types.ignored)
    custom = {'tp_gmm_nodes.recovered_from': str(src),
              'tp_gmm_nodes.recovery_note': summary.note}
    if left_out:
        custom['tp_gmm_nodes.left_out'] = '; '.join(f'{t}: {w}' for t, w in left_out.items())
    writer = DemoBagWriter(dst, typestore=types.typestore, custom_data=custom)
    writer.open()
    try:
        for topic, stored in read.topics.items():
            if topic not in left_out:
                writer.add_topic(topic, stored.msgtype)
        for topic, ts, raw in sorted(((topic, ts, raw) for topic, msgs in read.raw.items()
                                      if topic not in left_out for ts, raw in msgs),
                                     key=lambda m: m[1]):
            writer.write(topic, ts, raw)
    except BaseException:
        writer.abort()
        raise
    result = writer.close()
    result.ignored = left_out
    return result
