"""Summaries the benchmarks print: mean, standard deviation, standard error, paired differences."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ['format_mean_se', 'paired_difference', 'summary']


def summary(values: Sequence[float]) -> dict[str, float | int]:
    """``{'mean', 'sd', 'se', 'n'}`` of finite values (NaN when there are none)."""
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return {'mean': float('nan'), 'sd': float('nan'), 'se': float('nan'), 'n': 0}
    sd = float(arr.std(ddof=1)) if arr.size > 1 else 0.0
    return {'mean': float(arr.mean()), 'sd': sd, 'se': sd / float(np.sqrt(arr.size)),
            'n': int(arr.size)}


def paired_difference(a: Sequence[float], b: Sequence[float]) -> dict[str, float | int]:
    """Summary of ``a - b`` over the same cases, plus ``a_ge_b`` (cases where a >= b)."""
    va, vb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if va.shape != vb.shape or va.size == 0:
        return {'mean': float('nan'), 'sd': float('nan'), 'se': float('nan'), 'n': 0, 'a_ge_b': 0}
    d = va - vb
    out = summary(d)
    out['a_ge_b'] = int(np.sum(d >= 0))
    return out


def format_mean_se(s: dict[str, float | int], fmt: str = '.3f') -> str:
    """``mean+-se`` (or ``n/a``)."""
    if not s['n']:
        return 'n/a'
    return f"{s['mean']:{fmt}}+-{s['se']:{fmt}}"
