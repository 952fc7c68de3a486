"""The one check of the numeric fields of the bridge's frozen dataclasses (gains, limits, tool).

A dataclass deriving from :class:`CheckedNumbers` states its bound once, as class keywords
(``class ToolGeometry(CheckedNumbers, what='tool ')``), and every field it declares as
``float`` is checked when it is made, in declaration order: a new field cannot be left
out. The wording of the error is the same for all (:func:`check_numbers`):
``'<what><name> must be a positive number, got <value>'`` (``> 0``) or
``'... must be a finite number >= 0, ...'``.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import Any, ClassVar

import numpy as np

__all__ = ['CheckedNumbers', 'check_numbers']


def check_numbers(obj: object, names: Iterable[str], *, positive: bool, what: str = '') -> None:
    """Raise ``ValueError`` naming the first field of ``obj`` in ``names`` that is not finite
    and ``> 0`` (``positive``) or ``>= 0``; ``what`` prefixes the name (e.g. ``'tool '``)."""
    for name in names:
        v = getattr(obj, name)
        if not (np.isfinite(v) and (v > 0 if positive else v >= 0)):
            rule = 'a positive number' if positive else 'a finite number >= 0'
            raise ValueError(f'{what}{name} must be {rule}, got {v!r}')


class CheckedNumbers:
    """Base of a frozen dataclass whose ``float`` fields are checked by ``__post_init__``.

    Class keywords: ``positive`` (default True: each must be ``> 0``; False: ``>= 0``) and
    ``what``, the prefix of the field's name in the error. A subclass with checks of its
    own extends ``__post_init__`` and calls ``super().__post_init__()``.
    """

    _positive: ClassVar[bool] = True
    _what: ClassVar[str] = ''

    def __init_subclass__(cls, *, positive: bool | None = None, what: str | None = None,
                          **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if positive is not None:
            cls._positive = positive
        if what is not None:
            cls._what = what

    def __post_init__(self) -> None:
        # Annotations are strings here (``from __future__ import annotations``) or types.
        names = [f.name for f in dataclasses.fields(self)
                 if f.type in (float, 'float')]
        check_numbers(self, names, positive=self._positive, what=self._what)
