"""Small batched linear algebra on hot paths, with numpy's public API only.

Earlier versions called numpy's private gufuncs (``numpy.linalg._umath_linalg``) to save the
~2.5 us of Python-side checks per call; a changed private signature then broke ``import
tp_gmm_core``. The public functions cost a few microseconds more per control tick and cannot
break that way (``tests/tp_gmm_core/test_public_numpy.py``).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['fast_inv', 'solve_into', 'symmetrized']


def symmetrized(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Symmetric part ``(a + a^T) / 2`` of a batch of square matrices ``(..., n, n)``: removes
    the round-off asymmetry of a computed (or stored) covariance or precision."""
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def fast_inv(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched inverse of float64 ``(..., n, n)``; a singular matrix in the batch gives NaN
    (the whole result), not an error.

    Callers check the result for finiteness (every caller here does, or inverts matrices that
    are positive definite by construction).
    """
    try:
        with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
            return np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return np.full(np.shape(a), np.nan)


def solve_into(a: NDArray[np.float64], b: NDArray[np.float64],
               out: NDArray[np.float64]) -> None:
    """``out[...] = a^-1 b`` for invertible ``a`` (..., n, n) and ``b`` (..., n, m)."""
    out[...] = np.linalg.solve(a, b)
