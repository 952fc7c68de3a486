"""Gaussians on R^n x S^3: Karcher means, tangent covariances, products and GMR.

A point of the manifold is an array ``(..., n + 4)``: ``n`` Euclidean coordinates followed by
a unit quaternion ``(qx, qy, qz, qw)``. A tangent vector at a point is ``(..., n + 3)``: the
Euclidean difference followed by the body-frame rotation vector of
:mod:`tp_gmm_core.quaternion` (radians). A Gaussian ``N(mu, Sigma)`` on the manifold is the
density of ``x = exp_map(mu, v)`` with ``v ~ N(0, Sigma)`` in the tangent space at ``mu``
(Zeestraten et al., RA-L 2017; Calinon, IEEE RAM 2020), so ``Sigma`` is ``(n + 3, n + 3)``.

What differs from a Euclidean Gaussian, and how it is handled here:

* **Means** are Karcher (Frechet) means: ``mu`` with ``sum_n w_n log_map(mu, x_n) = 0``,
  found by fixed-point iteration from the chordal mean of the quaternions (the principal
  eigenvector of ``sum w q q^T``, which is blind to the sign of each quaternion).
* **Changes of tangent space** (the chart at one point to the chart at another) use the
  differential of the log map (:func:`log_differential`): parallel transport times the
  Jacobi-field factor of the sphere. Transport alone is its isometric part (first order in
  the distance); the differential is exact to first order in the spread.
* **Products** of Gaussians (the Eq. 5 analogue) are the mode of the product density,
  ``argmin_x sum_j |log_map(mu_j, x)|^2_{Lambda_j}``, found by Gauss-Newton with the exact
  residual Jacobians (the precisions moved to the estimate by the differential), and the
  covariance ``(sum_j J_j^T Lambda_j J_j)^-1`` at the mode (the Laplace / Gauss-Newton
  approximation). Zeestraten's iteration, which moves the precisions by parallel transport
  only, converges to a point a second-order distance away; this one to the exact mode. The
  cost is quadratic in the Euclidean part, which is eliminated in closed form, so that the
  iterations run on S^3 alone (:func:`reduced_product`).
* **GMR** conditions every component on the Euclidean input in its own tangent space,
  moves each conditional Gaussian to the chart of the weighted Karcher mean of the
  conditional means, and mixes them there.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as quat
from ._linalg import symmetrized
from ._validation import as_float_array, check_choice, check_spd
from .gmm import (
    GMR_COVARIANCES,
    _check_near,
    _regression_inputs,
    _regression_key,
    check_regression,
    logsumexp,
)

__all__ = [
    'ManifoldGaussianMixture',
    'check_points',
    'exp_map',
    'gaussian_product',
    'log_differential',
    'log_gaussian',
    'log_map',
    'reduced_product',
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


# ------------------------------------------------------------------------------- products
def gaussian_product(means: ArrayLike, covariances: ArrayLike, n_euclidean: int, *,
                     max_iter: int = MAX_ITER, tol: float = PRODUCT_TOL,
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Product of Gaussians on R^n x S^3 over the second-to-last axis: its mode and covariance.

    Parameters
    ----------
    means : array_like, shape (..., P, n + 4)
    covariances : array_like, shape (..., P, n + 3, n + 3)
        Tangent covariances at each mean.
    n_euclidean : int
    max_iter : int
        Largest number of Gauss-Newton steps.
    tol : float
        Stop once a step is shorter than ``tol`` standard deviations of the product
        (:data:`PRODUCT_TOL`); the mean is then within ~``tol / 30`` of them from the mode.

    Returns
    -------
    mean : ndarray, shape (..., n + 4)
        ``argmin_x sum_j log_map(mu_j, x)^T Sigma_j^-1 log_map(mu_j, x)``.
    covariance : ndarray, shape (..., n + 3, n + 3)
        ``(sum_j J_j^T Sigma_j^-1 J_j)^-1`` at the mean, ``J_j`` the differential of
        ``log_map(mu_j, .)``; for n-dimensional Euclidean parts alone this is Eq. 5 exactly.
    """
    mu = check_points(means, n_euclidean, 'means')
    d = n_euclidean + 3
    cov = as_float_array(covariances, 'covariances', shape=(*mu.shape[:-1], d, d))
    return product_from_factors(mu, precision_factors(check_spd(cov, 'covariances')), n_euclidean,
                                max_iter=max_iter, tol=tol)


def precision_factors(chol: NDArray[np.float64]) -> NDArray[np.float64]:
    """``U = L^-1`` (..., d, d) from lower Cholesky factors ``L`` of covariances ``L L^T``.

    ``U^T U`` is the precision, so ``U`` whitens residuals: ``|U r|^2 = r^T Sigma^-1 r``. A
    linear change of coordinates ``r = B r'`` maps it to ``U B``: no new factorisation.
    """
    return np.linalg.inv(chol)


def product_from_factors(means: NDArray[np.float64], factors: NDArray[np.float64],
                         n_euclidean: int, *, init: NDArray[np.float64] | None = None,
                         max_iter: int = MAX_ITER, tol: float = PRODUCT_TOL,
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`gaussian_product` for validated means and precision factors (no checks).

    ``factors`` (..., P, d, d) are ``U_j`` with ``Lambda_j = U_j^T U_j`` (see
    :func:`precision_factors`); ``init`` (..., n + 4) is where the orientation starts (default:
    the mean of the factor with the largest rotation precision). See :func:`reduced_product`
    for the method; :class:`tp_gmm_core.products.PoseProducts` builds its inputs from frames.
    """
    n = n_euclidean
    lam = np.swapaxes(factors, -1, -2) @ factors
    lam = symmetrized(lam)
    m_e = means[..., :n]
    top = np.concatenate([lam[..., :n, :n], lam[..., :n, :n] @ m_e[..., None],
                          lam[..., :n, n:]], axis=-1)                    # (..., P, n, n + 4)
    lr = (lam[..., n:, :n] @ m_e[..., None])[..., 0]                     # (..., P, 3)
    to_local = _stacked_left(quat.left_matrix(means[..., n:]))
    if init is None:
        strength = np.einsum('...ii->...', lam[..., n:, n:])
        start = np.take_along_axis(means[..., n:], np.argmax(strength, axis=-1)[..., None, None],
                                   axis=-2)[..., 0, :]
    else:
        start = init[..., n:]
    x_q = np.array(np.broadcast_to(start, (*means.shape[:-2], 4)))
    return reduced_product(top, lr, _block_diagonal(lam[..., n:, n:]), to_local, x_q,
                           max_iter=max_iter, tol=tol)


def _stacked_left(left: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[L(mu_1) | ... | L(mu_P)]`` (..., 4, 4 P) from ``L(mu_j)`` (..., P, 4, 4)."""
    return np.swapaxes(left, -3, -2).reshape(*left.shape[:-3], 4, 4 * left.shape[-3])


def _block_diagonal(blocks: NDArray[np.float64]) -> NDArray[np.float64]:
    """``blkdiag(B_1, ..., B_P)`` (..., P m, P m) from square blocks ``B_j`` (..., P, m, m)."""
    p, m = blocks.shape[-3], blocks.shape[-1]
    out = np.zeros((*blocks.shape[:-3], p, m, p, m))
    idx = np.arange(p)
    out[..., idx, :, idx, :] = np.moveaxis(blocks, -3, 0)
    return out.reshape(*blocks.shape[:-3], p * m, p * m)


def reduced_product(top: NDArray[np.float64], lr: NDArray[np.float64],
                    rr: NDArray[np.float64], to_local: NDArray[np.float64],
                    x_q: NDArray[np.float64], *, max_iter: int = MAX_ITER,
                    tol: float = PRODUCT_TOL,
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The product's mode and Laplace covariance, the Euclidean part eliminated in closed form.

    The cost ``sum_j |[x_e - m_j, omega_j]|^2_{Lambda_j}``, ``omega_j = log(conj(mu_j) ⊗ x_q)``,
    is quadratic in ``x_e``: its minimiser ``x_e = H^-1 (c - G omega)`` (``H = sum_j
    Lambda_ee,j``, ``c = sum_j Lambda_ee,j m_j``, ``G = [Lambda_er,j]_j``) leaves
    ``f(omega) = omega^T Q omega + 2 l^T omega + const`` over the 3 P stacked rotation
    residuals, ``Q = blkdiag(Lambda_rr,j) - G^T H^-1 G``, ``l = G^T H^-1 c -
    [Lambda_re,j m_j]_j``, which depend on the frames only. Gauss-Newton then runs on S^3
    alone: a 3 x 3 system per step (the Schur complement of the full Gauss-Newton matrix, so
    the steps and the mode are those of Gauss-Newton on R^n x S^3 with the Euclidean part
    re-optimised each step). The covariance is the inverse of the full matrix at the last
    linearisation point, by blocks.

    Parameters
    ----------
    top : ndarray, shape (..., P, n, n + 4)
        ``[Lambda_ee,j | Lambda_ee,j m_j | Lambda_er,j]`` in world coordinates.
    lr : ndarray, shape (..., P, 3)
        ``Lambda_re,j m_j``.
    rr : ndarray, shape (..., 3 P, 3 P)
        ``blkdiag(Lambda_rr,j)`` (may broadcast).
    to_local : ndarray, shape (..., 4, 4 P)
        ``[L(mu_1) | ... | L(mu_P)]``: ``x^T L(mu_j) = conj(mu_j) ⊗ x`` for every j in one
        product.
    x_q : ndarray, shape (..., 4)
        Starting orientation (any nonzero scale or sign).
    max_iter, tol
        As for :func:`gaussian_product`.

    Returns
    -------
    mean : ndarray, shape (..., n + 4)
    covariance : ndarray, shape (..., n + 3, n + 3)
    """
    n, p = top.shape[-2], top.shape[-3]
    lead = top.shape[:-3]
    # [H | c] summed over the frames; then H^-1 and H^-1 [G | c] (the gains and the
    # unconstrained Euclidean mean).
    sums = top[..., :n + 1].sum(axis=-3)                                # (..., n, n + 1)
    rhs = np.empty((*lead, n, 3 * p + 1))
    rhs[..., :3 * p].reshape(*lead, n, p, 3)[...] = np.swapaxes(top[..., n + 1:], -3, -2)
    rhs[..., 3 * p] = sums[..., n]
    h_inv = np.linalg.inv(sums[..., :n])
    gains = h_inv @ rhs
    quad = np.empty((*lead, 3 * p, 3 * p + 1))                          # [Q | -l]
    quad[..., :3 * p] = rr
    quad[..., 3 * p] = lr.reshape(*lead, 3 * p)
    quad -= np.swapaxes(rhs[..., :3 * p], -1, -2) @ gains
    rel, rows, s_inv, step = _rotation_gauss_newton(to_local, quad, x_q, max_iter, tol)
    x_q = (to_local[..., :4] @ rel[..., 0, :, None])[..., 0]             # L(mu_1) rel_1
    return _product_moments(x_q, rows, s_inv, step, gains, h_inv)


def _rotation_gauss_newton(to_local: NDArray[np.float64], quad: NDArray[np.float64],
                           x: NDArray[np.float64], max_iter: int, tol: float):
    """Gauss-Newton on S^3 for ``f(omega(x))`` (see :func:`reduced_product`).

    The iterate is carried by the residual quaternions ``rel_j = conj(mu_j) ⊗ x``
    themselves: a step ``d`` maps them to ``rel_j ⊗ (d / 2, 1)`` (a retraction equal to
    ``x ⊗ exp(d)`` to second order; nothing is normalised, the logs do not depend on the
    scale), one product with a right-multiplication matrix for all of them. ``rows``
    (..., 3 P, 4) holds ``[J | omega]`` with ``J`` the stacked ``J_r^-1(omega_j)``, so that
    ``J^T (Q [J | omega] + [0 | l])`` is the Gauss-Newton matrix and gradient
    ``[J^T Q J | J^T (Q omega + l)]`` in two products. Returns the last ``rel``, ``rows``
    and ``(J^T Q J)^-1`` at the point before it, and the last step.
    """
    lead, p = x.shape[:-1], to_local.shape[-1] // 4
    rel = (x[..., None, :] @ to_local).reshape(*lead, p, 4)             # conj(mu_j) ⊗ x
    q_mat = np.ascontiguousarray(quad[..., :3 * p])
    lin = -quad[..., 3 * p]                                             # l
    rows = np.empty((*lead, p, 12))
    stacked = rows.reshape(*lead, 3 * p, 4)
    jac_t = np.swapaxes(stacked[..., :3], -1, -2)
    rhs = np.zeros((*lead, 3, 4))
    rhs[..., 1:] = np.eye(3)
    terms = np.empty((*lead, p, 4))
    sol = rhs
    for _ in range(max_iter):
        _log_rows(rel, terms, rows)
        qz = q_mat @ stacked
        qz[..., 3] += lin
        normal = jac_t @ qz                                             # [J^T Q J | grad]
        rhs[..., 0] = normal[..., 3]
        sol = np.linalg.solve(normal[..., :3], rhs)                     # [step | (J^T Q J)^-1]
        step = sol[..., None, :, 0]                                     # (..., 1, 3)
        right = step @ _HALF_STEP_ROWS                                  # M((-step / 2, 1))
        right += _IDENTITY_ROWS
        rel = rel @ right.reshape(*lead, 4, 4)
        if (step @ rhs[..., :1]).max() < tol * tol:                     # step^T H step
            break
    return rel, stacked, sol[..., 1:], -sol[..., 0]


_HALF_STEP_ROWS = -0.5 * quat._RIGHT_ROWS[:3]
"""``d @ _HALF_STEP_ROWS + _IDENTITY_ROWS`` is the right multiplication by ``(-d / 2, 1)``."""
_IDENTITY_ROWS = quat._RIGHT_ROWS[3]


_ROWS_MATRIX = np.zeros((16, 12))
"""``(rel ⊗ [kappa v, r]).ravel() @ _ROWS_MATRIX + _ROWS_CONST = [J | omega]`` rows (3 x 4)
for ``rel = (v, w)``: ``J_r^-1(omega) = (1 - kappa |v|^2) I + r [v]x + kappa v v^T`` and
``omega = 2 r v``, where ``r`` is half of ``omega / v`` (see :func:`_log_rows`)."""
for _a in range(3):
    for _b in range(3):
        _ROWS_MATRIX[_a * 4 + _b, _a * 4 + _b] += 1.0                 # kappa v_a v_b
        _ROWS_MATRIX[_b * 5, _a * 4 + _a] -= 1.0          # - kappa |v|^2 on the diagonal
    _ROWS_MATRIX[_a * 4 + 3, _a * 4 + 3] = 2.0                        # omega_a = 2 r v_a
for _a, _b, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):                 # r [v]x, [v]x_ab = -e_abk v_k
    _ROWS_MATRIX[_k * 4 + 3, _a * 4 + _b] = -1.0
    _ROWS_MATRIX[_k * 4 + 3, _b * 4 + _a] = 1.0
_ROWS_CONST = np.zeros(12)
_ROWS_CONST[[0, 5, 10]] = 1.0
del _a, _b, _k


def _log_rows(rel: NDArray[np.float64], terms: NDArray[np.float64],
              out: NDArray[np.float64]) -> None:
    """``[J_r^-1(omega) | omega]`` (..., 12) into ``out`` for ``omega = log(rel)`` (..., 4).

    The quantities of :func:`tp_gmm_core.quaternion.log_with_jacobian` (any scale of
    ``rel``): ``r = copysign(atan2(|v|, |w|) / |v|, w)`` and ``kappa = (1 - a cot a) /
    |v|^2``, then every entry as one bilinear form of ``rel`` and ``[kappa v, r]``
    (``terms``, a buffer).
    """
    v = rel[..., :3]
    w = rel[..., 3]
    n = np.sqrt((v[..., None, :] @ v[..., :, None])[..., 0, 0])
    n += quat._TINY
    aw = np.abs(w)
    ratio = np.arctan2(n, aw)
    ratio /= n
    kappa = aw * ratio
    np.subtract(1.0, kappa, out=kappa)
    n *= n
    kappa /= n
    np.multiply(v, kappa[..., None], out=terms[..., :3])
    np.copysign(ratio, w, out=terms[..., 3])
    outer = rel[..., :, None] * terms[..., None, :]
    np.matmul(outer.reshape(*outer.shape[:-2], 16), _ROWS_MATRIX, out=out)
    out += _ROWS_CONST


def _product_moments(x_q: NDArray[np.float64], rows: NDArray[np.float64],
                     s_inv: NDArray[np.float64], step: NDArray[np.float64],
                     gains: NDArray[np.float64], h_inv: NDArray[np.float64],
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean (..., n + 4) and covariance (..., n + 3, n + 3) from the rotation's solution.

    ``x_e = H^-1 (c - G omega)`` with ``omega`` linearised at the last step; the covariance
    is the inverse of ``[[H, G J], [J^T G^T, J^T blkdiag(Lambda_rr) J]]`` by blocks:
    ``S^-1`` with ``S = J^T Q J`` the Schur complement, ``-W S^-1`` and
    ``H^-1 + W S^-1 W^T`` with ``W = H^-1 G J``. ``x_q`` is normalised with ``w >= 0``.
    """
    n, k3 = h_inv.shape[-1], rows.shape[-2]
    jac, omega = rows[..., :3], rows[..., 3]
    omega_lin = omega + (jac @ step[..., None])[..., 0]
    mean = np.empty((*x_q.shape[:-1], n + 4))
    mean[..., :n] = gains[..., k3] - (gains[..., :k3] @ omega_lin[..., None])[..., 0]
    norm = np.sqrt((x_q[..., None, :] @ x_q[..., :, None])[..., 0])
    np.divide(x_q, np.copysign(norm, x_q[..., 3:]), out=mean[..., n:])   # unit, w >= 0
    w_gain = gains[..., :k3] @ jac                                       # W = H^-1 G J
    cross = w_gain @ s_inv
    cov = np.empty((*x_q.shape[:-1], n + 3, n + 3))
    cov[..., n:, n:] = s_inv
    np.negative(cross, out=cov[..., :n, n:])
    cov[..., n:, :n] = np.swapaxes(cov[..., :n, n:], -1, -2)
    np.matmul(cross, np.swapaxes(w_gain, -1, -2), out=cov[..., :n, :n])
    cov[..., :n, :n] += h_inv
    return mean, symmetrized(cov)


# ------------------------------------------------------------------------------------ GMR
class ManifoldGaussianMixture:
    """A mixture of Gaussians on R^n x S^3, optionally one per step (products over time).

    Parameters
    ----------
    weights : array_like, shape (K,)
    means : array_like, shape (K, n + 4) or (T, K, n + 4)
        Points ``[euclidean..., qx, qy, qz, qw]``.
    covariances : array_like, shape (K, n + 3, n + 3) or (T, K, n + 3, n + 3)
        Tangent covariances at each mean (rotation block in body-frame rotation vectors).
    n_euclidean : int
        ``n``.
    validate : bool
        Check shapes, finiteness, unit quaternions and positive definiteness (default).
    """

    __slots__ = ('weights', 'means', 'covariances', 'n_euclidean', '_regressions')

    def __init__(self, weights: ArrayLike, means: ArrayLike, covariances: ArrayLike,
                 n_euclidean: int, *, validate: bool = True) -> None:
        self.n_euclidean = int(n_euclidean)
        if validate:
            weights = as_float_array(weights, 'weights', ndim=1)
            means = check_points(means, self.n_euclidean, 'means')
            if means.ndim not in (2, 3):
                raise ValueError(f'means must be (K, D) or (T, K, D), got {means.shape}')
            d = self.n_euclidean + 3
            covariances = as_float_array(covariances, 'covariances',
                                         shape=(*means.shape[:-1], d, d))
            if weights.shape != (means.shape[-2],):
                raise ValueError(f'weights must have shape ({means.shape[-2]},), got '
                                 f'{weights.shape}')
            if np.any(weights < 0) or not np.isclose(weights.sum(), 1.0, atol=1e-8):
                raise ValueError('weights must be non-negative and sum to 1')
            check_spd(covariances, 'covariances')
        self.weights: NDArray[np.float64] = np.asarray(weights)
        self.means: NDArray[np.float64] = np.asarray(means)
        self.covariances: NDArray[np.float64] = np.asarray(covariances)
        self._regressions: dict[tuple[int, ...], _ManifoldRegression] = {}

    @property
    def n_components(self) -> int:
        return int(self.weights.shape[0])

    @property
    def batched(self) -> bool:
        """True when the mixture holds one set of components per step (means (T, K, D))."""
        return self.means.ndim == 3

    def log_pdf(self, X: ArrayLike) -> NDArray[np.float64]:
        """Log-density (tangent-space Gaussians) of points ``X`` (N, n + 4), shape (N,)."""
        x = check_points(X, self.n_euclidean, 'X')
        if x.ndim != 2:
            raise ValueError(f'X must be (N, {self.n_euclidean + 4}), got {x.shape}')
        if self.batched and x.shape[0] != self.means.shape[0]:
            raise ValueError(f'a batched mixture of {self.means.shape[0]} steps needs one point '
                             f'per step, got {x.shape[0]}')
        chol_inv = np.linalg.inv(np.linalg.cholesky(self.covariances))
        means = self.means if self.batched else self.means[None]
        chol_inv = chol_inv if self.batched else chol_inv[None]
        ll = log_gaussian(x[:, None, :], means, chol_inv, self.n_euclidean)
        return logsumexp(np.log(np.maximum(self.weights, 1e-300)) + ll, axis=1)

    def condition(self, in_idx: Sequence[int], x_in: ArrayLike, *,
                  covariance: Literal['eq3', 'total'] = 'eq3',
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """GMR: the other dimensions given Euclidean inputs ``x_in`` (e.g. time).

        ``in_idx``, ``x_in`` and ``covariance`` are those of
        :meth:`tp_gmm_core.gmm.GaussianMixture.condition`, with the inputs among the Euclidean
        dimensions (``[0]`` for time). On the manifold, the conditional covariances ``C_k`` are
        tangent ones, and ``'total'`` is ``sum_k h_k (C_k + e_k e_k^T)`` with ``e_k`` the
        tangent vector from the returned mean to component k's conditional mean.

        Returns
        -------
        means : ndarray, shape (T, n - len(in_idx) + 4)
            The other Euclidean dimensions (in order) and a unit quaternion (``w >= 0``).
        covariances : ndarray, shape (T, n - len(in_idx) + 3, n - len(in_idx) + 3)
            Tangent covariance at the returned mean (rotation block in body-frame
            rotation vectors, rad^2).
        """
        check_choice(covariance, 'covariance', GMR_COVARIANCES)
        reg = self._regression(in_idx)
        steps = self.means.shape[0] if self.batched else None
        x = _regression_inputs(x_in, len(reg.in_idx), steps)
        with np.errstate(over='ignore', invalid='ignore', under='ignore'):
            means, covs = reg.predict(x, covariance)
        return check_regression(means, covs)

    def _regression(self, in_idx: Sequence[int]) -> _ManifoldRegression:
        key = _regression_key(in_idx)
        reg = self._regressions.get(key)
        if reg is None:
            n = self.n_euclidean
            if not key or min(key) < 0 or max(key) >= n or len(set(key)) != len(key):
                raise ValueError(f'in_idx must list distinct Euclidean dimensions in [0, {n}), '
                                 f'got {list(key)} (orientation cannot be an input)')
            reg = self._regressions[key] = _ManifoldRegression(self, key)
        return reg

    def __repr__(self) -> str:
        batch = f'{self.means.shape[0]} steps, ' if self.batched else ''
        return (f'ManifoldGaussianMixture({batch}K={self.n_components}, '
                f'R^{self.n_euclidean} x S^3)')


class _ManifoldRegression:
    """Input-independent parts of GMR for one mixture and one set of Euclidean inputs.

    With one input (time) every component's conditional mean moves along a fixed direction of
    its tangent space, ``shift = g (t - mu_t)``; the rotation part keeps the axis ``g_hat`` of
    the gain, so ``mu_q ⊗ exp(shift)`` and ``J_r(shift)`` are fixed combinations of the sine
    and cosine of ``|g| (t - mu_t) / 2`` (:class:`_AxisTerms`, precomputed here): a GMR call
    then costs one sine for all components instead of a general exponential map.
    """

    __slots__ = ('in_idx', 'n_out', 'log_norm', 'mu_in', 'mu_out', 'gain', 'cond_covs',
                 'chol_in', 'inv_var', 'cond_chol', 'axis')

    def __init__(self, mix: ManifoldGaussianMixture, in_key: tuple[int, ...]) -> None:
        n = mix.n_euclidean
        self.in_idx = in_key
        self.n_out = n - len(in_key)                                   # Euclidean outputs
        mu, cov = mix.means, mix.covariances
        if in_key == tuple(range(len(in_key))):    # the leading ones (time): views, no copies
            i, o = slice(0, len(in_key)), slice(len(in_key), None)
            self.mu_in, self.mu_out = mu[..., i], mu[..., o]
            s_ii, s_oi, s_oo = cov[..., i, i], cov[..., o, i], cov[..., o, o]
        else:
            in_idx = np.array(in_key, dtype=np.intp)
            out_tan = np.array([i for i in range(n + 3) if i not in in_key], dtype=np.intp)
            out_amb = np.array([i for i in range(n + 4) if i not in in_key], dtype=np.intp)
            self.mu_in = mu[..., in_idx]                               # (..., K, Di)
            self.mu_out = mu[..., out_amb]                             # (..., K, n_out + 4)
            s_ii = cov[..., in_idx[:, None], in_idx]
            s_oi = cov[..., out_tan[:, None], in_idx]
            s_oo = cov[..., out_tan[:, None], out_tan]
        if len(in_key) == 1:   # time: 1 x 1 blocks, no factorisation (a pose model's tick
            var = s_ii[..., 0]  # conditions new products on every new frame set)
            if not np.all(var > 0):
                raise ValueError('input block of the covariances must be positive definite; '
                                 'increase reg_covar or check the data')
            self.chol_in = np.sqrt(var)[..., None]
            self.gain = s_oi / var[..., None]
        else:
            self.chol_in = check_spd(s_ii, 'input block of the covariances')
            self.gain = np.swapaxes(np.linalg.solve(s_ii, np.swapaxes(s_oi, -1, -2)), -1, -2)
        cond = s_oo - self.gain @ np.swapaxes(s_oi, -1, -2)
        self.cond_covs = symmetrized(cond)      # (..., K, do, do)
        # One input (time): scalar variances, no triangular solves on the hot path.
        self.inv_var = 1.0 / s_ii[..., 0, 0] if len(in_key) == 1 else None
        self.log_norm = np.log(np.maximum(mix.weights, 1e-300)) - 0.5 * len(in_key) * _LOG_2PI \
            - np.log(np.diagonal(self.chol_in, axis1=-2, axis2=-1)).sum(-1)
        # C_k = F_k F_k^T: a moved covariance M C M^T is (M F)(M F)^T, and their weighted sum
        # one product of the stacked factors (_moved_sum).
        try:
            self.cond_chol = np.linalg.cholesky(self.cond_covs)
        except np.linalg.LinAlgError:
            raise ValueError('the conditional covariances of the GMR are not positive definite '
                             '(a covariance is singular to working precision); increase '
                             'reg_covar or check the data') from None
        self.axis = _AxisTerms(self) if self.inv_var is not None else None

    def _activations(self, x: NDArray[np.float64],
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Responsibilities h (T, K) and the components' tangent shifts (T, K, do) at ``x``."""
        diff = x[:, None, :] - self.mu_in                               # (T, K, Di)
        chol = np.broadcast_to(self.chol_in, (*diff.shape, diff.shape[-1]))
        z = np.linalg.solve(chol, diff[..., None])[..., 0]
        half_sq = 0.5 * np.sum(z * z, axis=-1)
        _check_near(half_sq.min(axis=-1))
        shift = (self.gain @ diff[..., None])[..., 0]
        return _normalised(self.log_norm - half_sq), shift

    def predict(self, x: NDArray[np.float64], covariance: str,
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self.axis is not None:
            if x.shape[0] == 1 and self.mu_in.ndim == 2:
                return self._predict_single(float(x[0, 0]), covariance)
            return self._predict_one_input(x[:, 0], covariance)
        m = self.n_out
        h, shift = self._activations(x)
        # Component k's conditional mean y_k = exp_map(mu_k, shift_k), then their Karcher mean.
        y_e = self.mu_out[..., :m] + shift[..., :m]
        step_q, to_y = quat.exp_with_jacobian(shift[..., m:])
        y_q = quat.multiply(self.mu_out[..., m:], step_q)
        return self._mix(h, y_e, np.einsum('tk,tkd->td', h, y_e), y_q, to_y, covariance)

    def _predict_one_input(self, x: NDArray[np.float64], covariance: str,
                           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`predict` for one input ``x`` (T,): the shifts along the gains' axes."""
        ax = self.axis
        dt = x[:, None] - ax.mu_in                                      # (T, K)
        log_h = dt * dt
        log_h *= ax.half_inv_var
        _check_near(log_h.min(axis=-1))
        np.subtract(self.log_norm, log_h, out=log_h)
        h = _normalised(log_h)
        half = dt * ax.half_rate                                        # signed, (T, K)
        half += quat._TINY                      # sin(half) / half -> 1 where the rate is 0
        sines = np.sin(half[..., None] + _SIN_MINUS_COS)                # [sin, -cos]
        y_q = (ax.y_basis @ sines[..., None])[..., 0]                   # mu_q ⊗ exp(shift)
        # [alpha, beta - 1] of J_r = I - alpha [g]x + beta [g]x^2 (see _AxisTerms).
        coef = sines * (sines[..., 0] / half)[..., None]
        to_y = coef[..., None, :] @ ax.jr_basis
        to_y += ax.jr_const
        to_y = to_y.reshape(*half.shape, 3, 3)
        mean_e = (h[:, None, :] @ ax.mu_e)[:, 0] + ((h * dt)[:, None, :] @ ax.gain_e)[:, 0]
        y_e = None if covariance == 'eq3' else ax.mu_e + ax.gain_e * dt[..., None]
        return self._mix(h, y_e, mean_e, y_q, to_y, covariance)

    def _predict_single(self, t: float, covariance: str,
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`_predict_one_input` at one input of an unbatched mixture (a control tick):
        the same numbers, on (K,) arrays, the Karcher mean's quaternion in Python floats."""
        ax, m = self.axis, self.n_out
        dt = t - ax.mu_in                                               # (K,)
        log_h = dt * dt
        log_h *= ax.half_inv_var
        _check_near(log_h.min())
        np.subtract(self.log_norm, log_h, out=log_h)
        log_h -= log_h.max()
        h = np.exp(log_h, out=log_h)
        h /= h.sum()
        half = dt * ax.half_rate
        half += quat._TINY
        sines = np.sin(half[:, None] + _SIN_MINUS_COS)                  # (K, 2)
        y_q = (ax.y_basis @ sines[:, :, None])[:, :, 0]                 # (K, 4)
        coef = sines * (sines[:, 0] / half)[:, None]
        to_y = (coef[:, None, :] @ ax.jr_basis)[:, 0]
        to_y += ax.jr_const[:, 0]
        mean_q = _karcher_single(y_q, h)
        rows = np.empty((h.shape[0], 12))
        _log_rows(y_q @ _left_of(mean_q), np.empty((h.shape[0], 4)), rows)
        rows = rows.reshape(-1, 3, 4)
        rot = (rows[..., :3] @ to_y.reshape(-1, 3, 3))[None]            # (1, K, 3, 3)
        mean = np.empty((1, m + 4))
        np.matmul(h, ax.mu_e, out=mean[0, :m])
        mean[0, :m] += (h * dt) @ ax.gain_e                             # sum h (mu + g dt)
        mean[0, m:] = mean_q
        if covariance == 'eq3':
            return mean, _moved_sum(h[None], rot, self.cond_chol, m)
        y_e = ax.mu_e + ax.gain_e * dt[:, None]
        e = np.concatenate([y_e - mean[:, :m], rows[..., 3]], axis=-1)[None]
        return mean, _moved_sum(np.sqrt(h)[None], rot, self.cond_chol, m, e)

    def _mix(self, h: NDArray[np.float64], y_e: NDArray[np.float64] | None,
             mean_e: NDArray[np.float64], y_q: NDArray[np.float64], to_y: NDArray[np.float64],
             covariance: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mean and covariance of the conditional components: ``y_q`` (T, K, 4) their
        orientations, ``to_y`` (T, K, 3, 3) the map from the chart at ``mu_k`` to that at
        ``y_k`` (``J_r(shift_k)``), ``mean_e`` (T, m) the mixed Euclidean outputs."""
        m = self.n_out
        mean_q = _karcher_mean(y_q, h)
        mean = np.empty((mean_q.shape[0], m + 4))
        mean[:, :m] = mean_e
        mean[:, m:] = mean_q
        e_q, to_mean = quat.log_with_jacobian(y_q @ quat.left_matrix(mean_q))
        # Conditional covariances move from the chart at mu_k to the chart at the mean:
        # J_r(shift) to the chart at y_k, then the log differential J_r^-1(e) to the mean's.
        rot = to_mean @ to_y
        if covariance == 'eq3':
            return mean, _moved_sum(h, rot, self.cond_chol, m)
        e = np.concatenate([y_e - mean_e[:, None, :], e_q], axis=-1)
        return mean, _moved_sum(np.sqrt(h), rot, self.cond_chol, m, e)


class _AxisTerms:
    """Per-component constants of one-input GMR (the input-independent half of a tick).

    With ``phi = |g| dt`` and ``g_hat`` the unit axis of the rotation gain ``g`` (0 if g is),
    ``exp(g dt) = [sin(phi/2) g_hat, cos(phi/2)]``, so ``mu_q ⊗ exp(g dt) = y_basis @
    [sin, -cos]`` with ``y_basis = [mu_q ⊗ (g_hat, 0), -mu_q]``, and
    ``J_r(g dt) = I - alpha [g_hat]x + beta [g_hat]x^2`` with ``alpha = (1 - cos phi) / phi =
    sigma sin(phi/2)``, ``beta = 1 - sin(phi) / phi = 1 - sigma cos(phi/2)``,
    ``sigma = sin(phi/2) / (phi/2)``: ``[alpha, beta - 1] = sigma [sin, -cos]`` against
    ``jr_basis = [-[g_hat]x, [g_hat]x^2]``, plus ``jr_const = I + [g_hat]x^2``.
    """

    __slots__ = ('mu_in', 'half_inv_var', 'mu_e', 'gain_e', 'half_rate', 'y_basis',
                 'jr_basis', 'jr_const')

    def __init__(self, reg: _ManifoldRegression) -> None:
        m = reg.n_out
        g = reg.gain[..., 0]                                            # (..., K, m + 3)
        self.mu_in = np.ascontiguousarray(reg.mu_in[..., 0])            # (..., K)
        self.half_inv_var = 0.5 * reg.inv_var
        self.mu_e = np.ascontiguousarray(reg.mu_out[..., :m])          # Euclidean outputs
        self.gain_e = np.ascontiguousarray(g[..., :m])                  # mu_e + gain_e dt
        rate = np.sqrt(np.einsum('...i,...i->...', g[..., m:], g[..., m:]))
        self.half_rate = 0.5 * rate
        axis = g[..., m:] / np.where(rate > 0, rate, 1.0)[..., None]   # (..., K, 3)
        mu_q = reg.mu_out[..., m:]
        pure = np.concatenate([axis, np.zeros((*axis.shape[:-1], 1))], axis=-1)
        self.y_basis = np.stack([quat.multiply(mu_q, pure), -mu_q], axis=-1)   # (..., K, 4, 2)
        skew = (axis @ quat._SKEW_MATRIX).reshape(*axis.shape[:-1], 3, 3)
        skew2 = skew @ skew
        self.jr_basis = np.stack([-skew, skew2], axis=-3).reshape(*axis.shape[:-1], 2, 9)
        self.jr_const = (np.eye(3) + skew2).reshape(*axis.shape[:-1], 1, 9)


_SIN_MINUS_COS = np.array([0.0, -0.5 * np.pi])
"""``sin(x + _SIN_MINUS_COS) = [sin x, -cos x]``: both from one call (exact to an ulp)."""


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
