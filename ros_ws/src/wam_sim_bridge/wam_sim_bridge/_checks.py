"""The one check of the numeric fields of the bridge's frozen dataclasses (gains, limits, tool).

Each dataclass names its fields and their bound once (``__post_init__``); the wording of the
error is the same for all: ``'<what><name> must be a positive number, got <value>'`` (``> 0``)
or ``'... must be a finite number >= 0, ...'``.
"""
from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = ['check_numbers']


def check_numbers(obj: object, names: Iterable[str], *, positive: bool, what: str = '') -> None:
    """Raise ``ValueError`` naming the first field of ``obj`` in ``names`` that is not finite
    and ``> 0`` (``positive``) or ``>= 0``; ``what`` prefixes the name (e.g. ``'tool '``)."""
    for name in names:
        v = getattr(obj, name)
        if not (np.isfinite(v) and (v > 0 if positive else v >= 0)):
            rule = 'a positive number' if positive else 'a finite number >= 0'
            raise ValueError(f'{what}{name} must be {rule}, got {v!r}')
