"""Pieces shared by the three baselines.

* :func:`fit_gmm`: EM of a plain Gaussian mixture (log domain, ``reg_covar`` on the diagonal
  after every M-step; :func:`~tp_gmm_core._em.run_em`), used per demonstration (GPR) and per
  frame (multi-streams); :func:`fit_gmm_restarts` keeps the best of a model's restarts.
* :func:`gmm_e_step`: its E-step, shared with PGMM.
* :func:`log_gaussians`: ``log N(x_n | mu_(n)i, Sigma_i)`` for every datapoint and component.
* :class:`TaskParameterEncoder`: the task-parameter vector ``Q`` of GPR and PGMM.
* :func:`stored_mixtures`: a batch of mixtures read back from a model file, checked.
* :func:`gmr_time`: Gaussian mixture regression on time (Eq. 3) when every step has its own
  mixture, priors included (GPR predicts priors, so :class:`~tp_gmm_core.GaussianMixture`,
  whose batched form shares one set of weights, cannot hold it).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._em import best_run, check_no_empty_component, initial_labels, run_em
from .._linalg import symmetrized
from .._validation import check_priors, check_spd, check_stored_array
from ..gmm import logsumexp

__all__ = [
    'GMMFit',
    'TaskParameterEncoder',
    'fit_gmm',
    'fit_gmm_restarts',
    'gmm_e_step',
    'gmr_time',
    'log_gaussians',
    'normalised_priors',
    'one_hot',
    'sort_by_time',
    'split_by_lengths',
    'stored_mixtures',
]

_LOG_2PI = float(np.log(2.0 * np.pi))


def split_by_lengths(lengths: NDArray[np.int64]) -> NDArray[np.intp]:
    """Index of the first datapoint of every demonstration, shape (M,)."""
    return np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(np.intp)


def log_gaussians(X: NDArray[np.float64], means: NDArray[np.float64],
                  chol: NDArray[np.float64]) -> NDArray[np.float64]:
    """``log N(x_n | mu, L L^T)`` for every datapoint and component, shape (N, K).

    Parameters
    ----------
    X : ndarray, shape (N, D)
    means : ndarray, shape (K, D), or (N, K, D) for centres that depend on the datapoint (PGMM)
    chol : ndarray, shape (K, D, D)
        Lower Cholesky factors of the covariances.
    """
    diff = X[:, None, :] - (means if means.ndim == 3 else means[None])     # (N, K, D)
    # z = L^-1 diff through K small inverses and one batched matmul, instead of a solve with the
    # factors broadcast to (N, K, D, D).
    chol_inv = np.linalg.inv(chol)                                          # (K, D, D)
    z = np.matmul(np.swapaxes(diff, 0, 1), np.swapaxes(chol_inv, -1, -2))  # (K, N, D)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(-1)  # (K,)
    d = diff.shape[-1]
    return (-0.5 * (np.sum(z * z, axis=-1) + d * _LOG_2PI + log_det[:, None])).T


@dataclass
class GMMFit:
    """Result of :func:`fit_gmm`: priors (K,), means (K, D), covariances (K, D, D), EM trace."""

    priors: NDArray[np.float64]
    means: NDArray[np.float64]
    covariances: NDArray[np.float64]
    trace: NDArray[np.float64]
    converged: bool

    @property
    def objective(self) -> float:
        """The final mean log-likelihood per datapoint (what restarts are compared by)."""
        return float(self.trace[-1])


def gmm_e_step(X: NDArray[np.float64], priors: NDArray[np.float64], means: NDArray[np.float64],
               covariances: NDArray[np.float64],
               what: str) -> tuple[float, NDArray[np.float64]]:
    """Mean log-likelihood per datapoint and responsibilities (N, K), in the log domain.

    ``means`` (K, D), or (N, K, D) for centres that depend on the datapoint (PGMM).
    """
    chol = check_spd(covariances, what)
    log_prob = np.log(priors) + log_gaussians(X, means, chol)
    log_norm = logsumexp(log_prob, axis=1)
    return float(np.mean(log_norm)), np.exp(log_prob - log_norm[:, None])


def one_hot(labels: NDArray[np.intp], n_components: int) -> NDArray[np.float64]:
    """Hard responsibilities (N, K) from a label per datapoint."""
    resp = np.zeros((labels.shape[0], n_components))
    resp[np.arange(labels.shape[0]), labels] = 1.0
    return resp


def _gmm_m_step(X: NDArray[np.float64], resp: NDArray[np.float64], reg_covar: float, what: str,
                iteration: int
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    n, d = X.shape
    nk = resp.sum(axis=0)
    check_no_empty_component(nk, n, iteration, what=what,
                             advice='lower n_components or add datapoints')
    priors = nk / n
    means = (resp.T @ X) / nk[:, None]
    diff = X[None] - means[:, None]                                         # (K, N, D)
    # sum_n r_nk diff diff^T as one batched matmul (a 3-operand einsum is ~10x slower here).
    covs = np.matmul(np.swapaxes(diff * resp.T[:, :, None], 1, 2), diff) / nk[:, None, None]
    covs = symmetrized(covs) + reg_covar * np.eye(d)
    return priors, means, covs


def fit_gmm(X: NDArray[np.float64], labels: NDArray[np.intp], n_components: int, *,
            reg_covar: float, max_iter: int, tol: float, what: str = 'the data') -> GMMFit:
    """EM of a Gaussian mixture on ``X`` (N, D), started from hard ``labels`` (N,).

    The E-step stays in the log domain; ``reg_covar`` is added to the diagonal of every
    covariance after every M-step. Convergence: change of the mean log-likelihood per
    datapoint below ``tol``.

    Raises
    ------
    ValueError
        If a component loses all its datapoints.
    """
    params = _gmm_m_step(X, one_hot(labels, n_components), reg_covar, what, 0)
    run = run_em(params, lambda p: gmm_e_step(X, *p, f'covariances of {what}'),
                 lambda resp, _, it: _gmm_m_step(X, resp, reg_covar, what, it),
                 max_iter=max_iter, tol=tol)
    return GMMFit(*run.params, run.trace, run.converged)


def fit_gmm_restarts(X: NDArray[np.float64], model: Any, rng: np.random.Generator, *,
                     what: str) -> GMMFit:
    """:func:`fit_gmm` with ``model``'s options (K, init, restarts, ...); the best restart."""
    k = model.n_components
    return best_run(fit_gmm(X, initial_labels(X, k, model.init, rng, what=what), k,
                            reg_covar=model.reg_covar, max_iter=model.max_iter, tol=model.tol,
                            what=what)
                    for _ in range(model._n_restarts()))


def sort_by_time(fit: GMMFit) -> GMMFit:
    """The same mixture with components ordered by the time of their centres."""
    order = np.argsort(fit.means[:, 0], kind='stable')
    return GMMFit(fit.priors[order], fit.means[order], fit.covariances[order],
                  fit.trace, fit.converged)


class TaskParameterEncoder:
    """The task-parameter vector ``Q`` of GPR and PGMM, built from the frames.

    The raw vector of a set of frames is, frame after frame, the offset ``b_j`` (D) followed
    by the row-major entries of ``A_j`` (D x D): ``P (D + D^2)`` numbers. :meth:`fit` keeps
    the entries that vary over the training rows, drops exact copies (up to sign, after
    standardisation) of an entry already kept, and standardises what is left (mean 0, sd 1
    over the training rows). For the paper's frames (robot, and dough
    ``A = blkdiag(1, R(yaw))``, ``b = [0, p]``) with doughs at several positions and yaws on
    the worktop this gives ``Q = [p_x, p_y, cos yaw, -sin yaw]``, standardised.

    Attributes (after :meth:`fit`)
    ------------------------------
    columns : ndarray of int, shape (C,)
        Indices of the kept raw entries.
    mean, scale : ndarray, shape (C,)
    """

    def __init__(self, columns: NDArray[np.intp], mean: NDArray[np.float64],
                 scale: NDArray[np.float64], n_raw: int) -> None:
        self.columns = columns
        self.mean = mean
        self.scale = scale
        self.n_raw = n_raw

    @staticmethod
    def raw(A: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        """Raw vectors of frames ``A`` (N, P, D, D), ``b`` (N, P, D): shape (N, P (D + D^2))."""
        n, p, d = b.shape
        return np.concatenate([b, A.reshape(n, p, d * d)], axis=2).reshape(n, p * (d + d * d))

    @classmethod
    def fit(cls, A: NDArray[np.float64], b: NDArray[np.float64]) -> TaskParameterEncoder:
        """Choose and standardise the entries from training frames (N, P, D, D), (N, P, D)."""
        raw = cls.raw(A, b)
        n_raw = raw.shape[1]
        spread = np.ptp(raw, axis=0)
        varying = np.flatnonzero(spread > 1e-9 * (1.0 + np.abs(raw).max(axis=0)))
        mean = raw[:, varying].mean(axis=0)
        scale = raw[:, varying].std(axis=0)
        z = (raw[:, varying] - mean) / scale
        keep: list[int] = []
        for c in range(varying.size):
            if not any(np.allclose(z[:, c], s * z[:, k], atol=1e-6) for k in keep
                       for s in (1.0, -1.0)):
                keep.append(c)
        keep_arr = np.asarray(keep, dtype=np.intp)
        return cls(varying[keep_arr], mean[keep_arr], scale[keep_arr], n_raw)

    def transform(self, A: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        """Standardised ``Q`` of frames (N, P, D, D), (N, P, D): shape (N, C)."""
        return (self.raw(A, b)[:, self.columns] - self.mean) / self.scale

    @property
    def n_features(self) -> int:
        """C, the length of ``Q``."""
        return int(self.columns.shape[0])

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        """Arrays for a model file (indices stored as float64, like every array of the file)."""
        return {'query_columns': self.columns.astype(np.float64), 'query_mean': self.mean,
                'query_scale': self.scale}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray[np.float64]], n_frames: int,
                    n_dims: int) -> TaskParameterEncoder:
        """Rebuild from a model file's arrays; :class:`ValueError` if they are inconsistent."""
        for name in ('query_columns', 'query_mean', 'query_scale'):
            if name not in arrays:
                raise ValueError(f'array {name!r} is missing')
            if arrays[name].ndim != 1:
                raise ValueError(f'array {name!r} must be 1-D, got shape {arrays[name].shape}')
        cols, mean, scale = arrays['query_columns'], arrays['query_mean'], arrays['query_scale']
        n_raw = n_frames * (n_dims + n_dims * n_dims)
        if not (cols.shape == mean.shape == scale.shape):
            raise ValueError('query_columns, query_mean and query_scale must have the same length')
        if np.any(cols != np.round(cols)) or np.any(cols < 0) or np.any(cols >= n_raw) \
                or np.unique(cols).size != cols.size:
            raise ValueError(f'query_columns must be distinct integers in [0, {n_raw})')
        if np.any(scale <= 0):
            raise ValueError('query_scale must be positive')
        return cls(cols.astype(np.intp), mean, scale, n_raw)


def gmr_time(log_priors: NDArray[np.float64], means: NDArray[np.float64],
             covs: NDArray[np.float64], t: NDArray[np.float64]) -> tuple[NDArray[np.float64],
             NDArray[np.float64]]:
    """GMR on time (Eq. 3, covariance ``sum_i h_i^2 Sigma_i^{O|I}``), one mixture per step.

    Parameters
    ----------
    log_priors : ndarray, shape (T, K)
    means : ndarray, shape (T, K, D)
        Time in dimension 0.
    covs : ndarray, shape (T, K, D, D)
    t : ndarray, shape (T,)

    Returns
    -------
    means : ndarray, shape (T, D-1)
    covariances : ndarray, shape (T, D-1, D-1)
    """
    var = covs[:, :, 0, 0]                                                  # (T, K)
    s_o = covs[:, :, 1:, 0]                                                 # (T, K, D-1)
    dt = t[:, None] - means[:, :, 0]
    log_h = log_priors - 0.5 * (_LOG_2PI + np.log(var) + dt * dt / var)
    h = np.exp(log_h - logsumexp(log_h, axis=1)[:, None])
    cond_means = means[:, :, 1:] + s_o * (dt / var)[..., None]
    cond_covs = covs[:, :, 1:, 1:] - s_o[..., :, None] * s_o[..., None, :] / var[..., None, None]
    return np.einsum('tk,tkd->td', h, cond_means), np.einsum('tk,tkde->tde', h * h, cond_covs)


def normalised_priors(arrays: Mapping[str, NDArray[np.float64]], name: str,
                      shape: tuple[int, ...], where: str) -> NDArray[np.float64]:
    """Stored priors (non-negative, summing to 1 along the last axis), renormalised to
    round-off."""
    priors = check_stored_array(arrays, name, shape, where)
    check_priors(priors, name)
    return priors / priors.sum(axis=-1, keepdims=True)


def stored_mixtures(arrays: Mapping[str, NDArray[np.float64]], prefix: str, n: int, k: int,
                    d: int, where: str,
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``n`` stored mixtures of ``k`` components in ``d`` dimensions (one per frame or per
    demonstration), checked: priors (n, k) renormalised, means (n, k, d), covariances
    (n, k, d, d) SPD and symmetrised.

    The arrays are ``{prefix}priors``, ``{prefix}means`` and ``{prefix}covariances``;
    ``where`` names the sizes in the errors.
    """
    priors = normalised_priors(arrays, f'{prefix}priors', (n, k), where)
    means = check_stored_array(arrays, f'{prefix}means', (n, k, d), where)
    covs = check_stored_array(arrays, f'{prefix}covariances', (n, k, d, d), where)
    check_spd(covs, f'{prefix}covariances')
    return priors, means, symmetrized(covs)
