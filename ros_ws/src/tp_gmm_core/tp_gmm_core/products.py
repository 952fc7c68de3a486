"""The paper's Eq. 5, once per manifold: products of linearly transformed Gaussians.

For Gaussians ``N(mu_j, Sigma_j)`` seen from P frames ``{A_j, b_j}`` the product is::

    Sigma = (sum_j (A_j Sigma_j A_j^T)^-1)^-1
    mu    = Sigma sum_j (A_j Sigma_j A_j^T)^-1 (A_j mu_j + b_j)

Every product of the library is computed here: TP-GMM's components for new frames (and its
E-step), GMR-then-product retrieval and the multi-streams baseline (:func:`euclidean_product`),
and the pose model's components on R^4 x S^3 (:class:`PoseProducts`, by Gauss-Newton on the
manifold, :func:`tp_gmm_core.riemannian.reduced_product`).

Numerics of the Euclidean kernel
--------------------------------
* ``(A Sigma A^T)^-1 = W^T W`` with ``W = U A^-1`` and ``U = L^-1`` (``Sigma = L L^T``): exact
  for any invertible ``A`` (scaled and sheared frames included) and symmetric by
  construction; no ``A Sigma A^-1`` shortcut, which holds for rotations only.
* The frames' offsets never meet the precisions in one matrix: residuals are whitened
  relative to a centre ``c``, the mean of the P transformed means, so that frames
  1e6-1e8 m from the origin give the same digits as frames at the origin
  (``mu = c + Sigma sum_j W_j^T W_j (A_j mu_j + b_j - c)``).
* The covariance comes from the Cholesky factor of the precision (``Sigma = R^-T R^-1``),
  symmetric and positive definite by construction; a result that is not finite raises
  :class:`ValueError` naming the cause instead of returning NaN.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as quat
from ._linalg import fast_inv
from ._validation import as_float_array, check_spd
from .riemannian.products import _block_diagonal, reduced_product

__all__ = ['EuclideanProducts', 'PoseProducts', 'Product', 'euclidean_product',
           'frame_relevance', 'precision_factor']

_LOG_2PI = float(np.log(2.0 * np.pi))


class Product(NamedTuple):
    """An Eq. 5 product: ``mean`` (..., d), ``covariance`` (..., d, d) and the lower Cholesky
    factor ``chol_precision`` (..., d, d) of its precision (``Sigma^-1 = R R^T``), which gives
    log-densities without a second factorisation."""

    mean: NDArray[np.float64]
    covariance: NDArray[np.float64]
    chol_precision: NDArray[np.float64]

    def log_density(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """``log N(x | mean, covariance)`` for ``x`` broadcast against ``mean`` (..., d)."""
        z = np.einsum('...ji,...j->...i', self.chol_precision, x - self.mean)
        log_det = np.log(np.diagonal(self.chol_precision, axis1=-2, axis2=-1)).sum(-1)
        d = self.mean.shape[-1]
        return log_det - 0.5 * (np.einsum('...i,...i->...', z, z) + d * _LOG_2PI)


def precision_factor(covariances: ArrayLike, name: str = 'covariances') -> NDArray[np.float64]:
    """``U = L^-1`` (..., d, d) for ``Sigma = L L^T``: ``U^T U = Sigma^-1`` whitens residuals.

    Raises
    ------
    ValueError
        If a covariance is not symmetric positive definite (named ``name``).
    """
    chol = check_spd(np.asarray(covariances, dtype=np.float64), name)
    eye = np.broadcast_to(np.eye(chol.shape[-1]), chol.shape)
    return np.linalg.solve(chol, eye)


def euclidean_product(means: NDArray[np.float64], factors: NDArray[np.float64],
                      A: NDArray[np.float64] | None = None,
                      b: NDArray[np.float64] | None = None, *,
                      whitened_means: NDArray[np.float64] | None = None) -> Product:
    """Eq. 5 over the second-to-last axis of Gaussians seen from their frames.

    Parameters
    ----------
    means : ndarray, shape (..., P, d)
        ``mu_j`` in frame ``j``'s coordinates.
    factors : ndarray, shape (..., P, d, d)
        Precision factors ``U_j`` of ``Sigma_j`` (:func:`precision_factor`); scaling a factor
        by ``sqrt(w)`` weighs that Gaussian's precision by ``w``.
    A : ndarray, shape (..., P, d, d), optional
        Invertible linear parts of the frames (default: identity, the Gaussians are already
        in the common coordinates).
    b : ndarray, shape (..., P, d), optional
        Offsets of the frames (default 0).
    whitened_means : ndarray, shape (..., P, d), optional
        ``U_j mu_j``, when the caller keeps it (constant Gaussians in moving frames).

    Leading axes broadcast (e.g. K components against T sets of frames: means (K, P, d),
    A (T, 1, P, d, d) gives (T, K, d)).

    Returns
    -------
    Product

    Raises
    ------
    ValueError
        If the product is not finite or not positive definite (degenerate or absurd input).
    """
    # With W_j = U_j A_j^-1 and a centre c: W_j (A_j mu_j + b_j - c) = U_j mu_j + W_j (b_j - c),
    # so the offsets enter relative to c (the mean of the frames' origins), never absolutely.
    # Out-of-range input overflows quietly here and is refused by the finiteness checks
    # (whatever numpy's error state: a ValueError, never a warning or FloatingPointError).
    with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
        return _product(means, factors, A, b, whitened_means)


def _product(means: NDArray[np.float64], factors: NDArray[np.float64],
             A: NDArray[np.float64] | None, b: NDArray[np.float64] | None,
             whitened_means: NDArray[np.float64] | None) -> Product:
    if whitened_means is None:
        whitened_means = (factors @ means[..., None])[..., 0]
    moved = factors if A is None else factors @ fast_inv(A)               # W_j
    if b is None:
        centre = np.zeros(means.shape[-1])
        offset = whitened_means
    else:
        centre = b.mean(axis=-2)
        offset = whitened_means + (moved @ (b - centre[..., None, :])[..., None])[..., 0]
    stacked = moved.reshape(*moved.shape[:-3], -1, moved.shape[-1])      # (..., P d, d)
    stacked_t = np.swapaxes(stacked, -1, -2)
    precision = stacked_t @ stacked
    eta = (stacked_t @ offset.reshape(*offset.shape[:-2], -1, 1))[..., 0]
    return _from_information(precision, eta, centre)


def _from_information(precision: NDArray[np.float64], eta: NDArray[np.float64],
                      centre: NDArray[np.float64]) -> Product:
    """The product of precision ``Lambda`` and information ``eta`` relative to ``centre``."""
    if not math.isfinite(float(precision.sum()) + float(eta.sum())):
        raise ValueError('the Eq. 5 product is not finite: frames or covariances are out of '
                         'range (a covariance eigenvalue far below the scale of the data, or '
                         'frames whose scale overflows)')
    try:
        chol = np.linalg.cholesky(precision)
    except np.linalg.LinAlgError:
        raise ValueError('the Eq. 5 product is not positive definite (the frames leave a '
                         'direction without information)') from None
    chol_inv = fast_inv(chol)
    cov = np.swapaxes(chol_inv, -1, -2) @ chol_inv                       # R^-T R^-1
    mean = (cov @ eta[..., None])[..., 0]
    mean += centre
    if not math.isfinite(float(cov.sum()) + float(mean.sum())):
        raise ValueError('the Eq. 5 product is not finite: frames or covariances are out of '
                         'range')
    return Product(mean, cov, chol)


def _check_weights(frame_weights: ArrayLike, k: int, p: int) -> NDArray[np.float64]:
    w = as_float_array(frame_weights, 'frame_weights', shape=(k, p))
    if np.any(w <= 0):
        raise ValueError('frame_weights must be positive')
    return w


def frame_relevance(covariances: ArrayLike, exponent: float, dims: slice) -> NDArray[np.float64]:
    """Frame weights (K, P) from how consistent the demonstrations are in each frame.

    Sena et al. (IROS 2019) weigh each frame's Gaussian in the product by its relevance, the
    frame in which the demonstrations vary least at that phase counting most. Here the weight
    of frame ``j`` in component ``i`` is ``P v_ij^-e / sum_k v_ik^-e``, with ``v_ij`` the
    geometric-mean variance of the ``dims`` block of ``Z^Sigma_ij`` (position) and ``e`` the
    ``exponent``: 0 gives every frame weight 1 (Eq. 5 itself), larger values sharpen the
    hand-over between frames; the weights of a component sum to P, so the product's overall
    precision keeps its scale.
    """
    cov = as_float_array(covariances, 'covariances', ndim=4)
    block = cov[..., dims, dims]
    v = np.exp(np.linalg.slogdet(block)[1] / block.shape[-1])              # (K, P)
    r = v ** -float(exponent)
    return cov.shape[1] * r / r.sum(axis=1, keepdims=True)


class EuclideanProducts:
    """The Eq. 5 products of K components with a Gaussian in each of P frames.

    Parameters
    ----------
    means : array_like, shape (K, P, D)
        ``Z^mu_ij`` in every frame's coordinates.
    covariances : array_like, shape (K, P, D, D)
        ``Z^Sigma_ij`` (symmetric positive definite).
    frame_weights : array_like, shape (K, P), optional
        Weight of frame ``j``'s precision in component ``i``'s product (frame relevance;
        default 1: the paper's Eq. 5).

    The precision factors are computed once; :meth:`__call__` then costs a dozen batched
    numpy calls for one set of frames or for T of them.
    """

    def __init__(self, means: ArrayLike, covariances: ArrayLike, *,
                 frame_weights: ArrayLike | None = None) -> None:
        self.means = as_float_array(means, 'means', ndim=3)
        k, p, d = self.means.shape
        self.factors = precision_factor(as_float_array(covariances, 'covariances',
                                                       shape=(k, p, d, d)), 'frame covariances')
        if frame_weights is not None:
            self.factors = self.factors * np.sqrt(_check_weights(frame_weights, k, p))[
                ..., None, None]
        with np.errstate(over='ignore', invalid='ignore'):
            self.whitened_means = (self.factors @ self.means[..., None])[..., 0]
        if not (np.isfinite(self.means).all() and np.isfinite(self.whitened_means).all()):
            raise ValueError('the components are out of range: means far beyond the scale of '
                             'their covariances (whitened means not finite); refit the model')
        self.frame_shape = (p, d, d)

    def __call__(self, A: NDArray[np.float64], b: NDArray[np.float64]) -> Product:
        """Products for frames ``A`` (P, D, D) or (T, P, D, D), ``b`` (P, D) or (T, P, D):
        means ([T,] K, D), covariances ([T,] K, D, D)."""
        A = np.asarray(A, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        if A.shape[-3:] != self.frame_shape or b.shape != A.shape[:-1] or A.ndim not in (3, 4):
            p, d, _ = self.frame_shape
            raise ValueError(f'frames must be A (P, D, D) = ({p}, {d}, {d}) and b (P, D), or '
                             f'batched (T, ...); got A {A.shape}, b {b.shape}')
        return euclidean_product(self.means, self.factors, A[..., None, :, :, :],
                                 b[..., None, :, :], whitened_means=self.whitened_means)


class PoseProducts:
    """The products of K components on R^4 x S^3 (time, position, orientation) in P frames.

    Parameters
    ----------
    means : array_like, shape (K, P, 8)
        ``[t, x, y, z, qx, qy, qz, qw]`` of every component seen from every frame.
    covariances : array_like, shape (K, P, 7, 7)
        Tangent covariances at those means.
    frame_weights : array_like, shape (K, P), optional
        Weight of frame ``j``'s precision in component ``i``'s product (frame relevance).

    A frame ``A = blkdiag(1, R)``, ``b`` (over ``[t, x, y, z]``) maps a component's centre to
    ``[A mu + b, q(R) ⊗ mu_q]`` and its tangent residuals by ``blkdiag(A, I_3)``: the
    precision ``Lambda`` becomes ``B^T Lambda B`` with ``B = blkdiag(A^-1, I_3)``. The P
    Gaussians are then multiplied on the manifold with the Euclidean part eliminated in
    closed form (:func:`~tp_gmm_core.riemannian.reduced_product`). What depends on the
    model only (precisions, their rotation blocks, the left matrices ``L(mu_q)``) is
    computed here once; a call maps it to the frames in about ten batched products (``A``
    may be any invertible linear part over ``[t, x, y, z]`` whose rotation block is a
    rotation). Gauss-Newton starts, by default, at the mean of the frame whose world-frame
    precision has the largest trace.
    """

    n_euclidean = 4

    def __init__(self, means: ArrayLike, covariances: ArrayLike, *,
                 frame_weights: ArrayLike | None = None) -> None:
        self.means = as_float_array(means, 'means', ndim=3)
        k, p, _ = self.means.shape
        e = self.n_euclidean
        factors = precision_factor(as_float_array(covariances, 'covariances',
                                                  shape=(k, p, 7, 7)), 'frame covariances')
        if frame_weights is not None:           # frame relevance scales each precision
            factors = factors * np.sqrt(_check_weights(frame_weights, k, p))[..., None, None]
        lam = np.swapaxes(factors, -1, -2) @ factors
        lam = 0.5 * (lam + np.swapaxes(lam, -1, -2))                    # (K, P, 7, 7)
        self._lam_left = np.ascontiguousarray(lam[..., :, :e])           # [L_ee; L_re]
        self._lam_er = lam[..., :e, e:]
        self._rr = _block_diagonal(lam[..., e:, e:])                     # (K, 3P, 3P)
        # blkdiag(L(mu_q,j)) (K, 4P, 4P): [L(q_f,j)]_j @ it = [L(q_f,j ⊗ mu_q,j)]_j.
        self._left_mu = _block_diagonal(quat.left_matrix(self.means[..., e:]))
        self._left_frames = _stacked_left_table(p)                       # (4P, 16P)
        self._rotation_trace = np.einsum('...ii->...', lam[..., e:, e:])      # (K, P)
        self._components = np.arange(k)

    def __call__(self, A: NDArray[np.float64], b: NDArray[np.float64], *,
                 init: NDArray[np.float64] | None = None,
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Means (S, K, 8) and tangent covariances (S, K, 7, 7) for S sets of frames ``A``
        (S, P, 4, 4) (rotation blocks already validated), ``b`` (S, P, 4); ``init`` (S, K, 8):
        where Gauss-Newton starts (e.g. the products a moment ago)."""
        e = self.n_euclidean
        k, p, _ = self.means.shape
        s = A.shape[0]
        a_inv = np.linalg.inv(A)[:, None]                                # (S, 1, P, 4, 4)
        # nu_j = mu_j + A_j^-1 b_j: the world mean is A_j nu_j, and Lambda_w m_j = B^T Lambda nu.
        nu = self.means[..., :e] + (a_inv @ b[:, None, :, :, None])[..., 0]
        lam_nu = self._lam_left @ nu[..., None]                          # (S, K, P, 7, 1)
        right = np.empty((s, k, p, e, e + 4))          # [L_ee A^-1 | L_ee nu | L_er]
        np.matmul(self._lam_left[..., :e, :], a_inv, out=right[..., :e])
        right[..., e] = lam_nu[..., :e, 0]
        right[..., e + 1:] = self._lam_er
        top = np.swapaxes(a_inv, -1, -2) @ right                         # world: A^-T ...
        # The frames' quaternions up to scale and sign (the logs ignore both), and
        # L(q_f ⊗ mu_q) = L(q_f) L(mu_q), stacked over the frames: (S, K, 4, 4 P).
        q_frames = quat.scaled_from_rotation_matrix(A[..., 1:, 1:])       # (S, P, 4)
        left_frames = (q_frames.reshape(s, 4 * p) @ self._left_frames).reshape(s, 1, 4, 4 * p)
        to_local = left_frames @ self._left_mu
        if init is None:     # the mean of the frame with the largest precision trace
            strength = np.einsum('...ii->...', top[..., :e]) + self._rotation_trace
            column = 4 * np.argmax(strength, axis=-1) + 3      # L(mu_w)[:, 3] = mu_w
            x_q = to_local[np.arange(s)[:, None], self._components, :, column]
        else:
            x_q = np.array(np.broadcast_to(init[..., e:], (s, k, 4)))
        mean, cov = reduced_product(top, lam_nu[..., e:, 0], self._rr, to_local, x_q)
        if not math.isfinite(float(mean.sum()) + float(cov.sum())):
            raise ValueError('the pose product is not finite: frames or covariances are out of '
                             'range')
        return mean, cov


def _stacked_left_table(p: int) -> NDArray[np.float64]:
    """``T`` (4 P, 16 P): ``(q.ravel() @ T).reshape(4, 4 P) = [L(q_1) | ... | L(q_P)]`` for
    quaternions ``q`` (P, 4): the stacked left matrices of the frames in one product."""
    table = np.zeros((p, 4, 4, p, 4))                      # (j, m) -> (i, j', k)
    left = quat.left_matrix(np.eye(4))                     # L(e_m)[i, k]
    for j in range(p):
        table[j, :, :, j, :] = left
    return table.reshape(4 * p, 16 * p)
