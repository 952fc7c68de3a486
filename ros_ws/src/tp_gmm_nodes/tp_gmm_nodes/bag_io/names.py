"""Bag names that never repeat, and the lock file held while a bag is recorded."""
from __future__ import annotations

import datetime as _dt
import fcntl
import os
import re
from pathlib import Path

__all__ = ['check_prefix', 'is_recording', 'lock_path_for', 'next_bag_path']

_PREFIX = re.compile(r'[A-Za-z0-9][A-Za-z0-9_.-]*')


def check_prefix(prefix: str) -> str | None:
    """None if ``prefix`` can start bag names, else what it must be."""
    return None if _PREFIX.fullmatch(prefix) else 'be letters, digits, _ . - (no slash)'


def lock_path_for(bag: str | os.PathLike[str]) -> Path:
    """The lock file held while ``bag`` is being recorded: ``<parent>/.<name>.recording``."""
    bag = Path(bag)
    return bag.parent / f'.{bag.name}.recording'


def is_recording(bag: str | os.PathLike[str]) -> bool:
    """True if a live process holds the recording lock of ``bag``."""
    lock = lock_path_for(bag)
    try:    # O_NONBLOCK: a FIFO of that name must not block the reader
        fd = os.open(lock, os.O_RDONLY | os.O_NONBLOCK)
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
    problem = check_prefix(prefix)
    if problem:
        raise ValueError(f'bag prefix {prefix!r} must {problem.removeprefix("be ")}')
    pattern = _NAME_RE_CACHE.setdefault(
        prefix,
        re.compile(rf'^\.?{re.escape(prefix)}_\d{{8}}_\d{{6}}_(\d{{3,}})(?:\.recording)?$'))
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
