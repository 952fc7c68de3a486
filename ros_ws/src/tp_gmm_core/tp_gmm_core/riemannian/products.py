"""Products of Gaussians on R^n x S^3 (the Eq. 5 analogue): the mode of the product density by
Gauss-Newton, the Euclidean part eliminated in closed form (:func:`reduced_product`)."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import quaternion as quat
from .._linalg import symmetrized
from .._validation import as_float_array, check_spd
from .maps import MAX_ITER, PRODUCT_TOL, check_points

__all__ = ['gaussian_product', 'reduced_product']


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
