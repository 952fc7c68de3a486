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
  only, converges to a point a second-order distance away; this one to the exact mode.
* **GMR** conditions every component on the Euclidean input in its own tangent space,
  moves each conditional Gaussian to the chart of the weighted Karcher mean of the
  conditional means, and mixes them there.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as quat
from ._linalg import fast_inv, symmetrized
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
    return fast_inv(chol)


def product_from_factors(means: NDArray[np.float64], factors: NDArray[np.float64],
                         n_euclidean: int, *, init: NDArray[np.float64] | None = None,
                         max_iter: int = MAX_ITER, tol: float = PRODUCT_TOL,
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`gaussian_product` for validated means and precision factors (hot path, no checks).

    ``factors`` (..., P, d, d) are ``U_j`` with ``Lambda_j = U_j^T U_j`` (see
    :func:`precision_factors`). Gauss-Newton on the whitened residuals ``U_j log_map(mu_j, x)``
    stacked over the P factors: each step is one small least-squares solve. ``init``
    (..., n + 4) is the starting point (e.g. the products for the frames a moment ago); by
    default the mean of the most precise factor.

    All components step together (one array operation per quantity and step, over every
    leading axis): the numpy calls, not the arithmetic, are the cost at K = 12, P = 3, so a
    step is about 25 calls. The whitened Jacobian and residual share one array, so that
    ``J^T [J | r]`` gives the Gauss-Newton matrix and gradient in one product; only the
    rotation columns of ``J`` change from step to step (the Euclidean ones are ``U_j``'s).
    """
    n = n_euclidean
    d = n + 3
    p = means.shape[-2]
    lead = means.shape[:-2]
    if init is None:
        init = _most_precise_mean(means, factors)
    if init.shape[:-1] != lead:
        init = np.broadcast_to(init, (*lead, n + 4))
    x_e = init[..., :n].copy()
    x_q = init[..., n:].copy()
    m_e = means[..., :n]
    # conj(mu_j) ⊗ x = L(mu_j)^T x (L of a unit quaternion is orthogonal): as a row vector,
    # x^T L(mu_j), for every j at once.
    to_local = quat.left_matrix(means[..., n:])
    u_rot = factors[..., n:]                                           # columns of the rotation
    # [U_j J_j | U_j r_j] per factor; the Euclidean columns of U_j J_j are those of U_j.
    system = np.empty((*lead, p, d, d + 1))
    system[..., :n] = factors[..., :n]
    resid = np.empty((*lead, p, d, 1))
    stacked = system.reshape(*lead, p * d, d + 1)
    jac_t = np.swapaxes(stacked[..., :d], -1, -2)
    cov = None
    for _ in range(max_iter):
        rot, jac_rot = quat.log_with_jacobian((x_q[..., None, None, :] @ to_local)[..., 0, :])
        np.subtract(x_e[..., None, :], m_e, out=resid[..., :n, 0])
        resid[..., n:, 0] = rot                                         # log_map(mu_j, x)
        np.matmul(u_rot, jac_rot, out=system[..., n:d])                 # U_j J_j
        np.matmul(factors, resid, out=system[..., d:])                  # U_j r_j
        normal = jac_t @ stacked                                        # [J^T J | J^T r]
        cov = fast_inv(normal[..., :d])                                 # (sum J^T Lambda J)^-1
        grad = normal[..., d]
        step = (cov @ normal[..., d:])[..., 0]
        x_e -= step[..., :n]
        x_q = quat.multiply(x_q, quat.exp(-step[..., n:]))
        if np.einsum('...i,...i->...', step, grad).max() < tol * tol:       # step^T H step
            break
    assert cov is not None
    cov = symmetrized(cov)
    return np.concatenate([x_e, quat.canonical(x_q)], axis=-1), cov


def _most_precise_mean(means: NDArray[np.float64],
                       factors: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean (..., n + 4) of the factor with the largest precision trace ``|U|_F^2`` (..., P)."""
    strength = np.einsum('...ij,...ij->...', factors, factors)
    flat = means.reshape(-1, *means.shape[-2:])
    best = np.argmax(strength.reshape(flat.shape[:2]), axis=-1)
    return flat[np.arange(flat.shape[0]), best].reshape(*means.shape[:-2], means.shape[-1])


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
    """Input-independent parts of GMR for one mixture and one set of Euclidean inputs."""

    __slots__ = ('in_idx', 'n_out', 'log_norm', 'mu_in', 'mu_out', 'gain', 'cond_covs',
                 'chol_in', 'inv_var')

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

    def _activations(self, x: NDArray[np.float64],
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Responsibilities h (T, K) and the components' tangent shifts (T, K, do) at ``x``."""
        diff = x[:, None, :] - self.mu_in                               # (T, K, Di)
        if self.inv_var is not None:
            d0 = diff[..., 0]
            half_sq = 0.5 * d0 * d0 * self.inv_var
            shift = self.gain[..., 0] * d0[..., None]
        else:
            chol = np.broadcast_to(self.chol_in, (*diff.shape, diff.shape[-1]))
            z = np.linalg.solve(chol, diff[..., None])[..., 0]
            half_sq = 0.5 * np.sum(z * z, axis=-1)
            shift = (self.gain @ diff[..., None])[..., 0]
        _check_near(half_sq.min(axis=-1))
        log_h = self.log_norm - half_sq
        log_h = log_h - log_h.max(axis=-1, keepdims=True)
        h = np.exp(log_h)
        h /= h.sum(axis=-1, keepdims=True)
        return h, shift

    def predict(self, x: NDArray[np.float64], covariance: str,
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        m = self.n_out
        h, shift = self._activations(x)
        # Component k's conditional mean y_k = exp_map(mu_k, shift_k), then their Karcher mean.
        y_e = self.mu_out[..., :m] + shift[..., :m]
        step_q, to_y = quat.exp_with_jacobian(shift[..., m:])
        y_q = quat.multiply(self.mu_out[..., m:], step_q)
        mean_q = _karcher_mean(y_q, h)
        mean = np.concatenate([np.einsum('tk,tkd->td', h, y_e), mean_q], axis=1)
        e_q, to_mean = quat.log_with_jacobian(quat.relative(mean_q[:, None], y_q))
        # Conditional covariances move from the chart at mu_k to the chart at the mean:
        # J_r(shift) to the chart at y_k, then the log differential J_r^-1(e) to the mean's.
        rot = to_mean @ to_y
        cond = _sandwich(rot, self.cond_covs, m)
        if covariance == 'eq3':
            cov = np.einsum('tk,tkij->tij', h * h, cond)
        else:
            e = np.concatenate([y_e - mean[:, None, :m], e_q], axis=-1)
            cov = np.einsum('tk,tkij->tij', h, cond) + np.swapaxes(e * h[..., None], -1, -2) @ e
        cov += np.swapaxes(cov, -1, -2)
        cov *= 0.5
        return mean, cov


def _sandwich(rot: NDArray[np.float64], cov: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """``M C M^T`` with ``M = blkdiag(I_n, rot)``: ``rot`` (T, K, 3, 3), ``C`` ((T,) K, d, d)."""
    out = np.array(np.broadcast_to(cov, (*rot.shape[:-2], *cov.shape[-2:])))
    out[..., :, n:] = out[..., :, n:] @ np.swapaxes(rot, -1, -2)
    out[..., n:, :] = rot @ out[..., n:, :]
    return out


def _karcher_mean(q: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Weighted Karcher means over axis 1 of quaternions ``q`` (T, K, 4), weights ``h`` (T, K).

    Starts from the normalised weighted sum of the quaternions brought to the hemisphere of
    the most weighted one (within a third-order term of the answer), so that one or two
    fixed-point steps reach :data:`GMR_MEAN_TOL`. The steps of all times stop together,
    once every one is below it.
    """
    ref = q[np.arange(q.shape[0]), np.argmax(h, axis=1)]                  # (T, 4)
    # sum_k h_k s_k q_k with s_k the sign that brings q_k to ref's hemisphere.
    signed = np.where(np.einsum('tkd,td->tk', q, ref) < 0, -h, h)
    mean = np.einsum('tk,tkd->td', signed, q)
    mean /= np.sqrt(np.einsum('td,td->t', mean, mean))[:, None]
    for _ in range(MAX_ITER):
        logs = quat.log(quat.relative(mean[:, None], q))
        step = np.einsum('tk,tkd->td', h, logs)
        mean = quat.multiply(mean, quat.exp(step))
        if np.max(np.abs(step)) < GMR_MEAN_TOL:
            break
    return quat.canonical(mean)
