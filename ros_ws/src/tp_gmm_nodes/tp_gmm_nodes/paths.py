"""Paths of data files: kept inside a data root, and shown relative to it (no ROS import)."""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ['data_root_path', 'display_path', 'resolve_under_root']


def data_root_path(root: str | os.PathLike[str]) -> Path:
    """The data root a parameter names: ``~`` expanded, relative to the working directory,
    symlinks resolved. Every user of ``data_root`` goes through this one expansion."""
    return Path(root).expanduser().resolve()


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
    root_res = data_root_path(root)
    candidate = Path(path).expanduser()
    if not candidate.is_absolute():
        candidate = root_res / candidate
    resolved = candidate.resolve()
    if resolved != root_res and not resolved.is_relative_to(root_res):
        raise ValueError(f'{what} {os.fspath(path)!r} resolves to {resolved}, outside data_root '
                         f'{root_res}; refused (set data_root to allow it)')
    return resolved


def display_path(path: str | os.PathLike[str], root: str | os.PathLike[str]) -> str:
    """``path`` relative to ``root`` (POSIX separators) when it is below it, else as given."""
    try:
        rel = Path(path).relative_to(root)
    except ValueError:
        return os.fspath(path)
    return rel.as_posix() or '.'
