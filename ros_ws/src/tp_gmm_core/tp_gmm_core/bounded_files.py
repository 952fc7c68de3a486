"""Files read as untrusted input: regular files only, never more bytes than a stated limit.

A path given by a user may name a FIFO (opening it blocks until a writer comes, for ever), a
device (``/dev/zero`` reads without end), a socket or a folder. :func:`open_regular` looks at
what the path is before opening it (``os.stat``), opens it without blocking
(``O_NONBLOCK``, harmless for a regular file) and checks again what it opened (``fstat``: the
path may have changed in between); :func:`read_at_most` reads up to a limit and refuses a
file longer than it while reading, whatever its size said before. Both raise ``ValueError``
(:class:`FileRefusedError` when the file is not read) with one line that starts with ``what``
(e.g. ``"model file 'm.npz'"``).
"""
from __future__ import annotations

import os
import stat
from typing import BinaryIO

__all__ = ['FileRefusedError', 'file_kind', 'open_regular', 'read_at_most']

_KINDS = ((stat.S_ISDIR, 'a folder'), (stat.S_ISFIFO, 'a FIFO'), (stat.S_ISSOCK, 'a socket'),
          (stat.S_ISCHR, 'a character device'), (stat.S_ISBLK, 'a block device'))


def file_kind(mode: int) -> str:
    """``'a regular file'``, ``'a FIFO'``, ``'a folder'``, ... for an ``st_mode``."""
    if stat.S_ISREG(mode):
        return 'a regular file'
    return next((name for test, name in _KINDS if test(mode)), 'not a file')


class FileRefusedError(ValueError):
    """A path that is not read: ``kind`` says what it is (``'a FIFO'``, ...) if it is not a
    regular file, else ``''`` and ``cause`` why it cannot be read (``strerror``)."""

    def __init__(self, what: str, *, kind: str = '', cause: str = '') -> None:
        self.kind, self.cause = kind, cause
        super().__init__(f'{what}: not a regular file ({kind}); refused' if kind
                         else f'{what}: cannot read ({cause})')


def _refuse_special(mode: int, what: str) -> None:
    if not stat.S_ISREG(mode):
        raise FileRefusedError(what, kind=file_kind(mode))


def open_regular(path: str | os.PathLike[str], what: str) -> BinaryIO:
    """``path`` opened for reading in binary mode, if it is a regular file (links followed).

    Raises
    ------
    FileRefusedError
        ``'<what>: not a regular file (a FIFO); refused'`` (a folder, a socket, a device), or
        ``'<what>: cannot read (<why>)'``.
    """
    try:
        _refuse_special(os.stat(path).st_mode, what)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, 'O_CLOEXEC', 0))
    except OSError as exc:
        raise FileRefusedError(what, cause=str(exc.strerror or exc)) from None
    try:
        _refuse_special(os.fstat(fd).st_mode, what)      # what was opened, not what was looked at
        os.set_blocking(fd, True)
        return os.fdopen(fd, 'rb')
    except BaseException:
        os.close(fd)
        raise


def read_at_most(f: BinaryIO, limit: int, what: str) -> bytes:
    """Everything ``f`` holds, or ``ValueError`` as soon as it holds more than ``limit`` bytes."""
    try:
        data = f.read(limit + 1)
    except OSError as exc:
        raise FileRefusedError(what, cause=str(exc.strerror or exc)) from None
    if len(data) > limit:
        raise ValueError(f'{what}: larger than the {limit} bytes accepted')
    return data
