"""Small batched linear algebra on hot paths.

At the sizes of a control tick (K = 6 matrices of 4 x 4) numpy's per-call overhead, not the
arithmetic, is the cost: ``np.linalg.inv`` spends ~2.5 us in Python-side checks before its
gufunc runs, and ``np.errstate`` costs ~0.9 us. These helpers call the gufuncs directly, and
:func:`solve_into_quiet` silences floating-point errors by setting numpy's error-state context
variable itself (~0.2 us).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['cholesky_into', 'fast_inv', 'solve_into', 'solve_into_quiet',
           'symmetrized']


def symmetrized(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Symmetric part ``(a + a^T) / 2`` of a batch of square matrices ``(..., n, n)``: removes
    the round-off asymmetry of a computed (or stored) covariance or precision."""
    return 0.5 * (a + np.swapaxes(a, -1, -2))

try:  # The gufuncs behind np.linalg.inv and solve, without their Python-side checks.
    from numpy.linalg import _umath_linalg as _ul

    def fast_inv(a: NDArray[np.float64]) -> NDArray[np.float64]:
        """Batched inverse of float64 ``(..., n, n)``; a singular matrix gives NaN, not an error.

        Callers check the result for finiteness (every caller here does, or inverts matrices
        that are positive definite by construction).
        """
        with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
            return _ul.inv(a, signature='d->d')

    def solve_into(a: NDArray[np.float64], b: NDArray[np.float64],
                   out: NDArray[np.float64]) -> None:
        """``out[...] = a^-1 b`` for invertible ``a`` (..., n, n) and ``b`` (..., n, m); no
        error-state guard (a singular ``a`` would warn)."""
        _ul.solve(a, b, signature='dd->d', out=out)

    def cholesky_into(a: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        """``out[...]`` = lower Cholesky factors of ``a`` (..., n, n) positive definite by
        construction (only the lower triangle of ``a`` is read); no error-state guard."""
        _ul.cholesky_lo(a, signature='d->d', out=out)
except (ImportError, AttributeError):  # pragma: no cover - other numpy layouts
    def fast_inv(a: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            return np.linalg.inv(a)
        except np.linalg.LinAlgError:
            return np.full_like(a, np.nan)

    def solve_into(a: NDArray[np.float64], b: NDArray[np.float64],
                   out: NDArray[np.float64]) -> None:
        out[...] = np.linalg.solve(a, b)

    def cholesky_into(a: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        out[...] = np.linalg.cholesky(a)

try:  # numpy >= 2: np.errstate is a context variable holding an "extobj" capsule.
    from numpy._core.umath import _extobj_contextvar, _make_extobj
    from numpy.linalg._umath_linalg import solve as _solve_gufunc

    # Built once, from the error state at import: only these three flags are changed.
    _QUIET = _make_extobj(invalid='ignore', divide='ignore', over='ignore')

    def solve_into_quiet(a: NDArray[np.float64], b: NDArray[np.float64],
                         out: NDArray[np.float64]) -> None:
        """:func:`solve_into` for any ``a``: a singular or non-finite one gives NaN/inf in
        ``out`` without a warning (the caller checks ``out``). Other floating-point settings
        inside this one call are numpy's defaults."""
        token = _extobj_contextvar.set(_QUIET)
        try:
            _solve_gufunc(a, b, signature='dd->d', out=out)
        finally:
            _extobj_contextvar.reset(token)
except (ImportError, AttributeError):  # pragma: no cover - numpy 1.x
    def solve_into_quiet(a: NDArray[np.float64], b: NDArray[np.float64],
                         out: NDArray[np.float64]) -> None:
        with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
            solve_into(a, b, out)
