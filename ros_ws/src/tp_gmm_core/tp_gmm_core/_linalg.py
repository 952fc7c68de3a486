"""Small batched linear algebra on hot paths."""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['fast_inv']

try:  # The gufunc behind np.linalg.inv, without its Python-side checks (~2.5 us saved per call).
    from numpy.linalg import _umath_linalg as _ul

    def fast_inv(a: NDArray[np.float64]) -> NDArray[np.float64]:
        """Batched inverse of float64 ``(..., n, n)``; a singular matrix gives NaN, not an error.

        Callers check the result for finiteness (every caller here does, or inverts matrices
        that are positive definite by construction).
        """
        with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
            return _ul.inv(a, signature='d->d')
except (ImportError, AttributeError):  # pragma: no cover - other numpy layouts
    def fast_inv(a: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            return np.linalg.inv(a)
        except np.linalg.LinAlgError:
            return np.full_like(a, np.nan)
