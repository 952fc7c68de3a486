"""The manifold R^n x S^3 itself: points, log and exp maps, the differential of the log map,
weighted Karcher means and tangent covariances, the log-density of a Gaussian."""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import quaternion as quat
from .._linalg import symmetrized
from .._validation import as_float_array

__all__ = [
    'check_points',
    'exp_map',
    'log_differential',
    'log_gaussian',
    'log_map',
    'weighted_covariance',
    'weighted_mean',
]


_LOG_2PI = float(np.log(2.0 * np.pi))
MEAN_TOL = 1e-10
"""Karcher-mean iterations of the M-step stop once the update is below this (rad)."""
GMR_MEAN_TOL = 1e-8
"""Karcher-mean iterations of GMR stop once the update is below this (rad, 6e-7 deg): one or
two steps from the start :func:`_karcher_mean` takes."""
PRODUCT_TOL = 1e-2
"""Gauss-Newton steps of a product stop once a step is below this many standard deviations of
the product (its Mahalanobis length, so time, metres and radians weigh by their own spread).
Convergence is linear (the residuals do not vanish when frames disagree), by a factor of ~30
per step on the approach-and-place task, so the mean is then within ~3e-4 standard
deviations of the mode (about a micrometre and 1e-4 deg there): three steps from the
default start, two from a warm start."""
MAX_ITER = 50


def check_points(x: ArrayLike, n_euclidean: int, name: str = 'points') -> NDArray[np.float64]:
    """Cast manifold points ``(..., n + 4)``, check them and normalise their quaternions.

    Raises
    ------
    ValueError
        On a wrong last axis, NaN/inf, or a quaternion that is not unit length.
    """
    arr = as_float_array(x, name)
    if arr.ndim == 0 or arr.shape[-1] != n_euclidean + 4:
        raise ValueError(f'{name} must have shape (..., {n_euclidean + 4}) ({n_euclidean} '
                         f'Euclidean values then a quaternion x, y, z, w), got {arr.shape}')
    out = arr.copy()
    out[..., n_euclidean:] = quat.check_quaternions(arr[..., n_euclidean:], f'{name} quaternions')
    return out


def log_map(base: ArrayLike, x: ArrayLike, n_euclidean: int) -> NDArray[np.float64]:
    """Tangent vectors ``(..., n + 3)`` at ``base`` pointing to ``x`` (both ``(..., n + 4)``)."""
    base = np.asarray(base, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    n = n_euclidean
    return np.concatenate([x[..., :n] - base[..., :n], quat.log_map(base[..., n:], x[..., n:])],
                          axis=-1)


def exp_map(base: ArrayLike, v: ArrayLike, n_euclidean: int) -> NDArray[np.float64]:
    """Points ``(..., n + 4)`` reached from ``base`` along tangent vectors ``v`` (..., n + 3)."""
    base = np.asarray(base, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    n = n_euclidean
    return np.concatenate([base[..., :n] + v[..., :n], quat.exp_map(base[..., n:], v[..., n:])],
                          axis=-1)


def _block_jacobian(rot: NDArray[np.float64], n_euclidean: int) -> NDArray[np.float64]:
    """``blkdiag(I_n, rot)`` for 3x3 blocks ``rot`` (..., 3, 3)."""
    n = n_euclidean
    out = np.zeros((*rot.shape[:-2], n + 3, n + 3))
    idx = np.arange(n)
    out[..., idx, idx] = 1.0
    out[..., n:, n:] = rot
    return out


def log_differential(base: ArrayLike, x: ArrayLike, n_euclidean: int) -> NDArray[np.float64]:
    """Differential of ``y -> log_map(base, y)`` at ``y = x``, ``(..., n + 3, n + 3)``.

    Identity on the Euclidean block; :func:`tp_gmm_core.quaternion.log_differential` on the
    rotation block. Moving a covariance ``C`` at ``x`` to the chart at ``base`` gives
    ``D C D^T``; a precision ``L`` at ``base`` seen from ``x`` is ``D^T L D``.
    """
    base = np.asarray(base, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    n = n_euclidean
    return _block_jacobian(quat.log_differential(base[..., n:], x[..., n:]), n)


# ------------------------------------------------------------------- means and covariances
def _chordal_mean(q: NDArray[np.float64], weights: NDArray[np.float64]) -> NDArray[np.float64]:
    """Principal eigenvector of ``sum_n w_n q_n q_n^T`` (B, 4), the same for q and -q."""
    outer = (q[:, :, None] * q[:, None, :]).reshape(-1, 16)
    scatter = (weights @ outer).reshape(-1, 4, 4)
    _, vecs = np.linalg.eigh(scatter)
    return quat.canonical(vecs[..., -1])


def weighted_mean(points: ArrayLike, weights: ArrayLike, n_euclidean: int, *,
                  init: ArrayLike | None = None, max_iter: int = MAX_ITER,
                  tol: float = MEAN_TOL) -> NDArray[np.float64]:
    """Weighted Karcher means of manifold points, one per row of ``weights``.

    Parameters
    ----------
    points : array_like, shape (N, n + 4)
        Validated points (see :func:`check_points`).
    weights : array_like, shape (B, N) or (N,)
        Non-negative weights; each row must have a positive sum.
    n_euclidean : int
    init : array_like, shape (B, n + 4) or (n + 4,), optional
        Starting points (e.g. the previous EM iteration's means); default: the chordal mean.
    max_iter, tol : int, float
        Fixed-point iterations ``mu <- exp_map(mu, sum_n w_n log_map(mu, x_n))`` stop when the
        step is below ``tol``.

    Returns
    -------
    mean : ndarray, shape (B, n + 4) or (n + 4,)
        Quaternion part canonical (``w >= 0``). The Euclidean part is the weighted average.
    """
    x = np.asarray(points, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    single = w.ndim == 1
    w = np.atleast_2d(w)
    total = w.sum(axis=1, keepdims=True)
    if np.any(total <= 0):
        raise ValueError('every row of weights must have a positive sum')
    w = w / total
    n = n_euclidean
    q = x[:, n:]
    mean_q = _chordal_mean(q, w) if init is None else np.atleast_2d(np.asarray(init, float))[:, n:]
    for _ in range(max_iter):
        step = np.einsum('bn,bnd->bd', w, quat.log_map(mean_q[:, None, :], q[None]))
        mean_q = quat.exp_map(mean_q, step)
        if np.max(np.abs(step)) < tol:
            break
    mean = np.concatenate([w @ x[:, :n], quat.canonical(mean_q)], axis=1)
    return mean[0] if single else mean


def weighted_covariance(points: ArrayLike, weights: ArrayLike, mean: ArrayLike,
                        n_euclidean: int) -> NDArray[np.float64]:
    """Weighted covariances of ``log_map(mean_b, x_n)`` (B, n + 3, n + 3): the tangent covariance.

    ``points`` (N, n + 4), ``weights`` (B, N), ``mean`` (B, n + 4); each row of ``weights``
    is normalised to sum 1 (the maximum-likelihood estimate).
    """
    x = np.asarray(points, dtype=np.float64)
    w = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    mu = np.atleast_2d(np.asarray(mean, dtype=np.float64))
    w = w / w.sum(axis=1, keepdims=True)
    diff = log_map(mu[:, None, :], x[None], n_euclidean)              # (B, N, d)
    cov = np.swapaxes(diff * w[..., None], -1, -2) @ diff
    return symmetrized(cov)


def log_gaussian(x: ArrayLike, mean: ArrayLike, chol_inv: ArrayLike,
                 n_euclidean: int) -> NDArray[np.float64]:
    """``log N(log_map(mean, x); 0, Sigma)`` (broadcast over leading axes).

    ``x`` and ``mean`` (..., n + 4); ``chol_inv`` (..., n + 3, n + 3) is ``L^-1`` for the
    lower Cholesky factor ``L`` of the tangent covariance ``Sigma = L L^T`` (computed once
    by the caller, so that many points cost one product each). This is the tangent-space
    density: the curvature of S^3 shrinks the volume element by ``(sin(a) / a)^2``, ``a``
    half the angle from the mean (1 % at 20 deg), which is neglected, as in Zeestraten et al.
    """
    diff = log_map(mean, x, n_euclidean)
    chol_inv = np.asarray(chol_inv, dtype=np.float64)
    z = np.einsum('...ij,...j->...i', chol_inv, diff)
    d = diff.shape[-1]
    log_det = -2.0 * np.sum(np.log(np.diagonal(chol_inv, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * (np.sum(z * z, axis=-1) + d * _LOG_2PI + log_det)


def _normalised(log_h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Responsibilities (T, K) from their logarithms (overwritten)."""
    log_h -= log_h.max(axis=-1, keepdims=True)
    h = np.exp(log_h, out=log_h)
    h /= h.sum(axis=-1, keepdims=True)
    return h


def _moved_sum(scale: NDArray[np.float64], rot: NDArray[np.float64],
               chol: NDArray[np.float64], m: int, spread: NDArray[np.float64] | None = None,
               ) -> NDArray[np.float64]:
    """``sum_k s_k^2 M_k C_k M_k^T`` (T, do, do) with ``M_k = blkdiag(I_m, rot_k)``.

    ``scale`` (T, K) is ``s``; ``rot`` (T, K, 3, 3); ``chol`` ((T,) K, do, do) the Cholesky
    factors ``F_k`` of ``C_k``. With ``G_k = s_k M_k F_k`` (only its last three rows meet
    ``rot``) the sum is ``G G^T`` for ``G = [G_1 ... G_K]`` (do, K do): one product.
    ``spread`` (T, K, do), optional: adds ``sum_k s_k^2 e_k e_k^T`` (the law of total
    covariance) as K more columns of ``G``.
    """
    t, k, d = scale.shape[0], scale.shape[1], chol.shape[-1]
    cols = k * d if spread is None else k * (d + 1)
    stacked = np.empty((t, d, cols))
    blocks = stacked[..., :k * d].reshape(t, d, k, d)                 # G_k in (row, k, col)
    g = chol * scale[..., None, None]                                    # (T, K, do, do)
    g[..., m:, :] = rot @ g[..., m:, :]
    blocks[...] = np.swapaxes(g, -3, -2)
    if spread is not None:
        np.multiply(np.swapaxes(spread, -1, -2), scale[:, None, :], out=stacked[..., k * d:])
    return stacked @ np.swapaxes(stacked, -1, -2)      # symmetric: numpy uses a rank-k update


def _left_of(p: tuple[float, float, float, float]) -> NDArray[np.float64]:
    """``L(p)`` (4, 4) of one quaternion given as floats: ``q @ L(p) = conj(p) ⊗ q`` for rows."""
    x, y, z, w = p
    return np.array([[w, -z, y, x], [z, w, -x, y], [-y, x, w, z], [-x, -y, -z, w]])


_VECTOR_PART = np.array([1.0, 1.0, 1.0, 0.0])


def _weighted_log(rel: NDArray[np.float64], h: NDArray[np.float64]) -> list[float]:
    """``sum_k h_k log(rel_k)`` for quaternions ``rel`` (K, 4): the logs of
    :func:`tp_gmm_core.quaternion.log` (``2 copysign(atan2(|v|, |w|) / |v|, w) v``) with
    the weights folded into their scalar factors, one product for the sum."""
    n = np.sqrt((rel * rel) @ _VECTOR_PART)
    n += quat._TINY
    w = rel[:, 3]
    ratio = np.arctan2(n, np.abs(w))
    ratio /= n
    np.copysign(ratio, w, out=ratio)
    ratio *= h
    sx, sy, sz = (ratio @ rel[:, :3]).tolist()
    return [sx + sx, sy + sy, sz + sz]


def _karcher_single(q: NDArray[np.float64], h: NDArray[np.float64],
                    ) -> tuple[float, float, float, float]:
    """:func:`_karcher_mean` for one time: ``q`` (K, 4), ``h`` (K,), the same iteration (start,
    steps and stop) with the mean's four numbers and the step's exponential in floats."""
    signed = np.copysign(h, q @ q[int(h.argmax())])
    x, y, z, w = (signed @ q).tolist()
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    for _ in range(MAX_ITER):
        sx, sy, sz = _weighted_log(q @ _left_of((x, y, z, w)), h)
        t2 = sx * sx + sy * sy + sz * sz
        angle = math.sqrt(t2)
        # exp(step) as quaternion.exp computes it (its series below 2e-6 rad).
        scale = math.sin(0.5 * angle) / angle if angle >= 2.0 * quat._SMALL else 0.5 - t2 / 48.0
        ex, ey, ez, ew = sx * scale, sy * scale, sz * scale, math.cos(0.5 * angle)
        x, y, z, w = (w * ex + x * ew + y * ez - z * ey, w * ey - x * ez + y * ew + z * ex,
                      w * ez + x * ey - y * ex + z * ew, w * ew - x * ex - y * ey - z * ez)
        if max(abs(sx), abs(sy), abs(sz)) < GMR_MEAN_TOL:
            break
    return (x, y, z, w) if w >= 0 else (-x, -y, -z, -w)


def _karcher_mean(q: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Weighted Karcher means over axis 1 of quaternions ``q`` (T, K, 4), weights ``h`` (T, K).

    Starts from the normalised weighted sum of the quaternions brought to the hemisphere of
    the most weighted one (within a third-order term of the answer), so that one or two
    fixed-point steps reach :data:`GMR_MEAN_TOL`. The steps of all times stop together,
    once every one is below it. ``conj(mean) ⊗ q_k`` is ``L(mean)^T q_k`` and
    ``mean ⊗ exp(step)`` is ``L(mean) exp(step)``: one left matrix per step serves both.
    """
    ref = q[np.arange(q.shape[0]), np.argmax(h, axis=1)]                  # (T, 4)
    # sum_k h_k s_k q_k with s_k the sign that brings q_k to ref's hemisphere.
    signed = np.copysign(h, (q @ ref[:, :, None])[..., 0])
    mean = (signed[:, None, :] @ q)[:, 0]
    mean /= np.sqrt(np.einsum('td,td->t', mean, mean))[:, None]
    for _ in range(MAX_ITER):
        left = quat.left_matrix(mean)                                    # (T, 4, 4)
        step = (h[:, None, :] @ quat.log(q @ left))[:, 0]                # (T, 3)
        mean = (left @ quat.exp(step)[..., None])[..., 0]
        if np.max(np.abs(step)) < GMR_MEAN_TOL:
            break
    return quat.canonical(mean)
