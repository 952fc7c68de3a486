"""Mixtures of Gaussians on R^n x S^3 and GMR on them (:class:`ManifoldGaussianMixture`)."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import quaternion as quat
from .._linalg import symmetrized
from .._validation import as_float_array, check_choice, check_spd
from ..gmm import (
    GMR_COVARIANCES,
    _check_near,
    _regression_inputs,
    _regression_key,
    check_regression,
    logsumexp,
)
from .maps import (
    _LOG_2PI,
    _karcher_mean,
    _karcher_single,
    _left_of,
    _moved_sum,
    _normalised,
    check_points,
    log_gaussian,
)
from .products import _log_rows

__all__ = ['ManifoldGaussianMixture']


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
