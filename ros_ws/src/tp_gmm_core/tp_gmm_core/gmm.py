"""Gaussian mixtures: log-densities, conditioning (GMR, the paper's Eq. 3), Gaussian products.

Everything is batched with numpy and stays in the log domain until normalised.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._linalg import symmetrized
from ._validation import as_float_array, check_choice, check_spd

__all__ = ['GMR_COVARIANCES', 'GaussianMixture', 'check_regression', 'gaussian_product',
           'logsumexp']

_LOG_2PI = float(np.log(2.0 * np.pi))

GMR_COVARIANCES = ('eq3', 'total')
"""What GMR returns as covariance: the paper's Eq. 3 or the law of total covariance."""


def _regression_key(in_idx: Sequence[int]) -> tuple[int, ...]:
    """The input dimensions of a GMR as a tuple (the key of a mixture's regression cache)."""
    try:
        return tuple(int(i) for i in in_idx)
    except (TypeError, ValueError):
        raise ValueError(f'in_idx must be a sequence of dimension indices, got {in_idx!r}'
                         ) from None


def _regression_inputs(x_in: ArrayLike, n_in: int, n_steps: int | None) -> NDArray[np.float64]:
    """GMR inputs as (T, n_in): ``x_in`` (T, n_in), or (T,) for one input dimension; finite.

    ``n_steps``: the steps of a batched mixture (one input per step), ``None`` if unbatched.
    """
    x = np.asarray(x_in, dtype=np.float64)
    if x.ndim < 2:
        x = x.reshape(-1, 1) if n_in == 1 else x.reshape(1, -1)
    if x.ndim != 2 or x.shape[1] != n_in:
        raise ValueError(f'x_in must have {n_in} columns (one per input dimension), '
                         f'got shape {x.shape}')
    if not np.isfinite(x).all():
        raise ValueError('x_in contains NaN or infinite values')
    if n_steps is not None and x.shape[0] != n_steps:
        raise ValueError(f'a batched mixture of {n_steps} steps needs one input per step, '
                         f'got {x.shape[0]}')
    return x


def logsumexp(a: NDArray[np.float64], axis: int = -1) -> NDArray[np.float64]:
    """``log(sum(exp(a), axis))`` without overflow or underflow (``-inf`` rows give ``-inf``)."""
    amax = np.max(a, axis=axis, keepdims=True)
    amax = np.where(np.isfinite(amax), amax, 0.0)
    with np.errstate(divide='ignore'):
        out = np.log(np.sum(np.exp(a - amax), axis=axis, keepdims=True)) + amax
    return np.squeeze(out, axis=axis)


def _log_gaussian_cholesky(diff: NDArray[np.float64],
                           chol: NDArray[np.float64]) -> NDArray[np.float64]:
    """log N(diff | 0, L L^T) for ``diff`` (..., D) and lower Cholesky factors ``chol``
    (..., D, D)."""
    d = diff.shape[-1]
    if d == 1:
        sd = chol[..., 0, 0]
        z = diff[..., 0] / sd
        return -0.5 * (z * z + _LOG_2PI) - np.log(sd)
    z = np.linalg.solve(chol, diff[..., None])[..., 0]
    log_det = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * (np.sum(z * z, axis=-1) + d * _LOG_2PI + log_det)


def _weighted_sum(w: NDArray[np.float64], mats: NDArray[np.float64]) -> NDArray[np.float64]:
    """sum_k w[t, k] mats[(t,) k] for weights (T, K) and matrices (K, a, b) or (T, K, a, b)."""
    if mats.ndim == 3:
        k, a, b = mats.shape
        return (w @ mats.reshape(k, a * b)).reshape(-1, a, b)
    return np.einsum('tk,tkab->tab', w, mats)


class GaussianMixture:
    """A mixture of Gaussians, optionally one per step of a batch (Eq. 5 products over time).

    Parameters
    ----------
    weights : array_like, shape (K,)
        Mixing coefficients, non-negative, summing to 1.
    means : array_like, shape (K, D) or (T, K, D)
        Centres; the batched form holds one mixture per step ``T``.
    covariances : array_like, shape (K, D, D) or (T, K, D, D)
        Symmetric positive definite covariances, batched like ``means``.
    validate : bool
        Check shapes, finiteness and positive definiteness (default). Internal callers that
        built the arrays themselves pass ``False`` on hot paths.
    """

    __slots__ = ('weights', 'means', 'covariances', '_chol', '_regressions')

    def __init__(self, weights: ArrayLike, means: ArrayLike, covariances: ArrayLike, *,
                 validate: bool = True) -> None:
        if validate:
            weights = as_float_array(weights, 'weights', ndim=1)
            means = as_float_array(means, 'means', ndim=(2, 3))
            k, d = means.shape[-2:]
            covariances = as_float_array(covariances, 'covariances', shape=(*means.shape, d))
            if weights.shape != (k,):
                raise ValueError(f'weights must have shape ({k},) to match means, '
                                 f'got {weights.shape}')
            if np.any(weights < 0) or not np.isclose(weights.sum(), 1.0, atol=1e-8):
                raise ValueError('weights must be non-negative and sum to 1')
            self._chol: NDArray[np.float64] | None = check_spd(covariances, 'covariances')
        else:
            self._chol = None
        self.weights: NDArray[np.float64] = np.asarray(weights)
        self.means: NDArray[np.float64] = np.asarray(means)
        self.covariances: NDArray[np.float64] = np.asarray(covariances)
        self._regressions: dict[tuple[int, ...], _Regression] | None = None

    @property
    def n_components(self) -> int:
        return int(self.weights.shape[0])

    @property
    def n_dims(self) -> int:
        return int(self.means.shape[-1])

    @property
    def batched(self) -> bool:
        """True when the mixture holds one set of components per step (means (T, K, D))."""
        return self.means.ndim == 3

    def _cholesky(self) -> NDArray[np.float64]:
        if self._chol is None:
            self._chol = check_spd(self.covariances, 'covariances')
        return self._chol

    def __getitem__(self, step: int) -> GaussianMixture:
        """The mixture of one step of a batched mixture."""
        if not self.batched:
            raise TypeError('only a batched mixture (means (T, K, D)) can be indexed by step')
        return GaussianMixture(self.weights, self.means[step],
                               self.covariances[step], validate=False)

    def log_pdf(self, X: ArrayLike) -> NDArray[np.float64]:
        """Log-density of each point.

        Parameters
        ----------
        X : array_like, shape (N, D)
            Points; for a batched mixture ``N`` must equal ``T`` (point ``n`` under mixture ``n``).

        Returns
        -------
        log_density : ndarray, shape (N,)
        """
        return logsumexp(self._log_weighted(X), axis=-1)

    def _log_weighted(self, X: ArrayLike) -> NDArray[np.float64]:
        X = as_float_array(X, 'X', ndim=2, shape=(None, self.n_dims))
        if self.batched and X.shape[0] != self.means.shape[0]:
            raise ValueError(f'a batched mixture of {self.means.shape[0]} steps needs one point '
                             f'per step, got {X.shape[0]}')
        diff = X[:, None, :] - self.means if self.batched else X[:, None, :] - self.means[None]
        chol = self._cholesky() if self.batched else self._cholesky()[None]
        return np.log(np.maximum(self.weights, 1e-300)) + _log_gaussian_cholesky(diff, chol)

    def condition(self, in_idx: Sequence[int], x_in: ArrayLike, *,
                  covariance: Literal['eq3', 'total'] = 'eq3',
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Gaussian mixture regression: the distribution of the other dimensions given ``x_in``.

        Parameters
        ----------
        in_idx : sequence of int
            Input dimensions (e.g. ``[0]`` for time); the output is every other dimension, in
            order.
        x_in : array_like, shape (T, len(in_idx)), or (T,) when there is one input dimension
            Input values. For a batched mixture ``T`` must equal its number of steps.
        covariance : {'eq3', 'total'}
            ``'eq3'`` is the paper's Eq. 3, ``sum_i h_i^2 Sigma_i^{O|I}``; ``'total'`` the law of
            total covariance of the conditional mixture (adds the spread of the component means).

        Returns
        -------
        means : ndarray, shape (T, D_out)
        covariances : ndarray, shape (T, D_out, D_out)

        Notes
        -----
        The input-independent parts (blocks, regression gains, conditional covariances) are
        computed once per mixture and input split and cached, so conditioning the same
        mixture at each control tick costs a handful of small matrix products. A mixture is
        treated as immutable: do not modify its arrays in place.
        """
        check_choice(covariance, 'covariance', GMR_COVARIANCES)
        reg = self._regression(in_idx)
        scalar = isinstance(x_in, (float, int)) and not isinstance(x_in, bool)
        with np.errstate(over='ignore', invalid='ignore', under='ignore'):
            if scalar and reg.inv_var is not None and covariance == 'eq3' and not self.batched:
                # A control tick: one time, one mixture (about 15 small numpy calls).
                if not math.isfinite(x_in):
                    raise ValueError('x_in contains NaN or infinite values')
                means, covs = reg.predict_scalar(float(x_in))
            else:
                steps = self.means.shape[0] if self.batched else None
                x = _regression_inputs(x_in, len(reg.in_idx), steps)
                means, covs = reg.predict(x, covariance)
        return check_regression(means, covs)

    def conditional_mixture(self, in_idx: Sequence[int], x_in: ArrayLike) -> GaussianMixture:
        """The conditional mixture ``p(x_out | x_in)`` for a single input (a new mixture)."""
        if self.batched:
            raise TypeError('conditional_mixture needs an unbatched mixture; index a step first')
        reg = self._regression(in_idx)
        x = as_float_array(x_in, 'x_in', ndim=(0, 1)).reshape(1, -1)
        if x.shape[1] != len(reg.in_idx):
            raise ValueError(f'x_in must have {len(reg.in_idx)} values, got {x.shape[1]}')
        h, cond_means = reg.responsibilities(x)
        return GaussianMixture(h[0] / h[0].sum(), cond_means[0], reg.cond_covs, validate=False)

    def marginal(self, idx: Sequence[int]) -> GaussianMixture:
        """The marginal mixture over dimensions ``idx``."""
        idx_arr = np.asarray(list(idx), dtype=int)
        return GaussianMixture(self.weights, self.means[..., idx_arr],
                               self.covariances[..., idx_arr[:, None], idx_arr], validate=False)

    def _regression(self, in_idx: Sequence[int]) -> _Regression:
        key = _regression_key(in_idx)
        cache = self._regressions
        if cache is None:
            cache = self._regressions = {}
        reg = cache.get(key)
        if reg is None:
            d = self.n_dims
            if not key or len(key) >= d or min(key) < 0 or max(key) >= d \
                    or len(set(key)) != len(key):
                raise ValueError(f'in_idx must list distinct dimensions in [0, {d}) and leave at '
                                 f'least one output dimension, got {list(key)}')
            out = tuple(i for i in range(d) if i not in key)
            reg = cache[key] = _Regression(self, key, out)
        return reg

    def __repr__(self) -> str:
        batch = f'{self.means.shape[0]} steps, ' if self.batched else ''
        return f'GaussianMixture({batch}K={self.n_components}, D={self.n_dims})'


def _as_slice(idx: tuple[int, ...]) -> slice | None:
    """``idx`` as a slice when it is a contiguous increasing range, else None."""
    if idx == tuple(range(idx[0], idx[-1] + 1)):
        return slice(idx[0], idx[-1] + 1)
    return None


class _Regression:
    """Input-independent parts of GMR for one mixture and one input/output split (Eq. 3)."""

    __slots__ = ('in_idx', 'out_idx', 'batched', 'log_norm', 'mu_in', 'mu_out', 'gain',
                 'cond_covs', 'inv_var', 'half_inv_var', 'chol_in', '_packed')

    def __init__(self, mix: GaussianMixture, in_key: tuple[int, ...],
                 out_key: tuple[int, ...]) -> None:
        self.in_idx, self.out_idx, self.batched = in_key, out_key, mix.batched
        mu, cov = mix.means, mix.covariances
        # Contiguous index sets become slices: views instead of fancy-indexed copies.
        ii, oo = _as_slice(in_key), _as_slice(out_key)
        if ii is not None and oo is not None:
            self.mu_in, self.mu_out = mu[..., ii], mu[..., oo]  # (..., K, Di), (..., K, Do)
            s_ii, s_oi, s_oo = cov[..., ii, ii], cov[..., oo, ii], cov[..., oo, oo]
        else:
            in_idx = np.array(in_key, dtype=np.intp)
            out_idx = np.array(out_key, dtype=np.intp)
            self.mu_in, self.mu_out = mu[..., in_idx], mu[..., out_idx]
            s_ii = cov[..., in_idx[:, None], in_idx]
            s_oi = cov[..., out_idx[:, None], in_idx]
            s_oo = cov[..., out_idx[:, None], out_idx]
        log_w = np.log(np.maximum(mix.weights, 1e-300))
        self._packed: tuple[NDArray[np.float64], ...] | None = None
        if len(in_key) == 1:
            # Time as the only input: scalar variances, no factorisation needed.
            var = s_ii[..., 0, 0]
            if not (var > 0).all():
                raise ValueError('input variances must be positive')
            self.inv_var = 1.0 / var                                        # (..., K)
            self.half_inv_var = 0.5 * self.inv_var
            self.gain = s_oi[..., 0] * self.inv_var[..., None]              # (..., K, Do)
            self.log_norm = log_w - 0.5 * (_LOG_2PI + np.log(var))
            self.chol_in = None
            # s_oo - s_oi s_oi^T / var: the outer product is symmetric to the bit, as is s_oo.
            s_o = s_oi[..., 0]
            outer = s_o[..., :, None] * s_o[..., None, :]
            self.cond_covs = s_oo - outer * self.inv_var[..., None, None]
        else:
            n_in = len(in_key)
            chol = check_spd(s_ii, 'input block of the covariances')
            self.chol_in = chol
            self.inv_var = self.half_inv_var = None
            # (..., K, Do, Di)
            self.gain = np.swapaxes(np.linalg.solve(s_ii, np.swapaxes(s_oi, -1, -2)), -1, -2)
            self.log_norm = log_w - 0.5 * (n_in * _LOG_2PI) \
                - np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)
            cond = s_oo - self.gain @ np.swapaxes(s_oi, -1, -2)
            self.cond_covs = symmetrized(cond)     # (..., K, Do, Do)

    def responsibilities(self, x: NDArray[np.float64]
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """h (T, K) and the components' conditional means (T, K, Do) at inputs ``x`` (T, Di)."""
        h, diff = self._activations(x)
        if self.inv_var is not None:
            cond_means = self.mu_out + self.gain * diff[..., None]
        else:
            sub = 'tkoi,tki->tko' if self.batched else 'koi,tki->tko'
            cond_means = self.mu_out + np.einsum(sub, self.gain, diff)
        return h, cond_means

    def _activations(self, x: NDArray[np.float64]):
        if self.inv_var is not None:
            diff = x - self.mu_in[..., 0]                                   # (T, K)
            half_sq = diff * diff * self.half_inv_var
        else:
            diff = x[:, None, :] - self.mu_in                               # (T, K, Di)
            z = np.linalg.solve(self.chol_in, diff[..., None])[..., 0] if self.batched \
                else np.linalg.solve(self.chol_in[None], diff[..., None])[..., 0]
            half_sq = 0.5 * np.sum(z * z, axis=-1)
        _check_near(half_sq.min(axis=-1))
        log_h = self.log_norm - half_sq
        log_h = log_h - log_h.max(axis=-1, keepdims=True)
        h = np.exp(log_h)
        h /= h.sum(axis=-1, keepdims=True)
        return h, diff

    def predict_scalar(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Eq. 3 at one scalar input of an unbatched mixture: means (1, Do), covs (1, Do, Do).

        The component terms are packed once as ``[mu_O - g mu_I | g | Sigma^O|I]`` (K, ...),
        so the weighted sums for the mean and the covariance are one (2, K) matrix product.
        """
        if self._packed is None:
            k, do = self.mu_out.shape
            mu_t = np.ascontiguousarray(self.mu_in[:, 0])
            packed = np.concatenate([self.mu_out - self.gain * mu_t[:, None], self.gain,
                                     self.cond_covs.reshape(k, do * do)], axis=1)
            self._packed = (mu_t, packed)
        mu_t, packed = self._packed
        do = self.mu_out.shape[1]
        q = t - mu_t
        q *= q
        q *= self.half_inv_var
        _check_near(q.min())
        np.subtract(self.log_norm, q, out=q)
        q -= q.max()
        h = np.empty((2, q.shape[0]))
        h0 = h[0]
        np.exp(q, out=h0)
        h0 /= h0.sum()
        np.multiply(h0, h0, out=h[1])
        sums = h @ packed              # [sum h (mu_O - g mu_I) | sum h g | sum h^2 Sigma]
        first = sums[0]
        mean = first[:do] + t * first[do:2 * do]
        return mean.reshape(1, do), sums[1, 2 * do:].reshape(1, do, do)

    def predict(self, x: NDArray[np.float64],
                covariance: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if covariance == 'eq3' and self.inv_var is not None and not self.batched:
            # Hot path (time input, one mixture): sum_k h_k (mu_O + g_k dt_k) as two products.
            h, diff = self._activations(x)
            means = h @ self.mu_out + (h * diff) @ self.gain
            return means, _weighted_sum(h * h, self.cond_covs)
        h, cond_means = self.responsibilities(x)
        means = np.einsum('tk,tko->to', h, cond_means)
        if covariance == 'eq3':
            return means, _weighted_sum(h * h, self.cond_covs)
        dm = cond_means - means[:, None, :]
        return means, _weighted_sum(h, self.cond_covs) + np.einsum('tk,tko,tkp->top', h, dm, dm)


_FAR = 0.5e16
"""Half the squared Mahalanobis distance (1e8 standard deviations) beyond which a GMR input is
refused: there the responsibilities lose every digit (the components become indistinguishable)."""


def _check_near(half_sq_min: NDArray[np.float64] | float) -> None:
    """ValueError if a GMR input lies more than 1e8 standard deviations from every component."""
    if not np.all(half_sq_min <= _FAR):              # NaN too
        raise ValueError('the GMR input lies more than 1e8 standard deviations from every '
                         'component (e.g. a time far outside the movement); refused')


def check_regression(means: NDArray[np.float64], covariances: NDArray[np.float64],
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """GMR's result, or ValueError when it is not finite (an input so far from every component
    that no weight is left, or components out of range): never a silent NaN."""
    if not math.isfinite(float(means.sum()) + float(covariances.sum())):
        raise ValueError('GMR is not finite: the input lies too far from every component '
                         '(no responsibility left), or the mixture is out of range')
    return means, covariances


def gaussian_product(means: ArrayLike,
                     covariances: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Product of Gaussians over the second-to-last axis (normalised): Eq. 5 with identity
    frames (:func:`tp_gmm_core.products.euclidean_product`).

    Parameters
    ----------
    means : array_like, shape (..., P, D)
    covariances : array_like, shape (..., P, D, D)

    Returns
    -------
    mean : ndarray, shape (..., D)
    covariance : ndarray, shape (..., D, D)
        ``Sigma = (sum_j Sigma_j^-1)^-1``, ``mu = Sigma sum_j Sigma_j^-1 mu_j``.

    Raises
    ------
    ValueError
        If a covariance is not symmetric positive definite or the product is not finite.
    """
    from .products import euclidean_product, precision_factor  # products imports this module
    mu = as_float_array(means, 'means', ndim=None)
    factors = precision_factor(covariances)
    product = euclidean_product(mu, factors)
    return product.mean, product.covariance
