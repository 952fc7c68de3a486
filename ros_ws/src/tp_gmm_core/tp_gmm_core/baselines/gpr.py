"""Gaussian process regression with a trajectory-models database (the paper's Alg. 1).

Fitting
-------
1. One GMM of K components per demonstration ``m``, fitted by EM on that demonstration's
   datapoints ``[t, x]`` (robot frame). Components are aligned across demonstrations: with
   ``init='time'`` (default) each EM starts from the same K equal time bins, and the
   components of every fitted GMM are then sorted by the time of their centres, so
   component ``i`` is "the i-th part of the movement" in every demonstration.
2. The query point ``q_m`` of a demonstration is the task-parameter vector ``Q`` of the
   frames of its **first datapoint** (frames are constant during a demonstration in the
   paper's setting; a variation inside a demonstration is ignored). ``Q`` is built by
   :class:`~tp_gmm_core.baselines._common.TaskParameterEncoder`: the entries of ``A_j`` and
   ``b_j`` that vary across the demonstrations, copies removed, standardised; for the dough
   task, ``Q = [p_x, p_y, cos yaw, -sin yaw]``.
3. The output ``theta_m`` of a demonstration is its GMM in an unconstrained
   parameterisation, so every prediction is a valid GMM: ``log pi_i`` (priors by a softmax),
   ``mu_i``, and the upper triangle of the matrix logarithm of ``Sigma_i`` (log-Euclidean:
   a predicted ``expm`` of a symmetric matrix is always symmetric positive definite, and it
   commutes with rotations, ``logm(R S R^T) = R logm(S) R^T``).
4. Outputs are centred and scaled per entry (mean and standard deviation over the
   demonstrations); one squared-exponential kernel ``k(q, q') = s^2 exp(-|q - q'|^2 / (2 l^2))``
   with noise ``sigma^2`` is shared by all outputs (independent GPs with common
   hyperparameters). ``[K(Q, Q) + sigma^2 I]^-1 Theta`` is precomputed (Alg. 1, step 2).

Hyperparameters
---------------
``hyperparameters='median'`` (default), a documented rule: ``l`` = median distance between
the demonstrations' standardised query points (the "median heuristic"), ``s^2 = 1`` (the
outputs have unit variance), ``sigma^2 = 1e-4`` (each demonstration's model is returned,
to 1 %, at its own query point). ``hyperparameters='ml'``: type-II maximum likelihood (the
summed log marginal likelihood of all outputs, L-BFGS-B from a few starts within
:data:`HYPER_BOUNDS`). With the paper's M = 4 demonstrations, maximum likelihood is
degenerate: outputs centred over 4 points are negatively correlated on average, which no
squared-exponential kernel expresses, so ``l`` runs to its lower bound and the GP becomes
white noise that predicts the average model at every new query (measured on the dough
task); hence the rule as default. Any of ``length_scale``, ``signal_variance``,
``noise_variance`` given as a number is used as is (with ``'ml'``, the others are optimised).

Reproduction
------------
For new frames: ``Q^d``, Eq. 2 ``Theta^d = K(Q^d, Q)[K(Q, Q) + sigma^2 I]^-1 Theta`` (plus the
output mean), back to a GMM, then GMR on time (Eq. 3). Far from every query point the
kernel vanishes and the prediction falls back to the average of the demonstrations'
models, which is the extrapolation weakness the paper tests.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._linalg import symmetrized
from .._validation import check_random_state, check_stored_array
from ..base import TaskParameterizedModel, model_options
from ..frames import validate_frames
from ..gmm import GaussianMixture
from ..model_io import register_model_type
from ..retrieval import frame_runs as _frame_runs
from ._common import (
    TaskParameterEncoder,
    fit_gmm_restarts,
    gmr_time,
    sort_by_time,
    split_by_lengths,
    stored_mixtures,
)

__all__ = ['GPRTrajectoryModels', 'HYPER_BOUNDS']

HYPER_BOUNDS: dict[str, tuple[float, float]] = {
    'length_scale': (0.05, 100.0),
    'signal_variance': (1e-2, 1e2),
    'noise_variance': (1e-6, 10.0),
}
"""Search ranges of the kernel hyperparameters (standardised query and output units)."""

_HYPER_NAMES = ('length_scale', 'signal_variance', 'noise_variance')


def _sym_logm(S: NDArray[np.float64]) -> NDArray[np.float64]:
    w, V = np.linalg.eigh(S)
    return np.einsum('...ij,...j,...kj->...ik', V, np.log(w), V)


def _sym_expm(L: NDArray[np.float64]) -> NDArray[np.float64]:
    w, V = np.linalg.eigh(L)
    return np.einsum('...ij,...j,...kj->...ik', V, np.exp(w), V)


def _sq_dist(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.maximum(np.sum(a * a, 1)[:, None] + np.sum(b * b, 1)[None] - 2.0 * a @ b.T, 0.0)


def _neg_log_marginal(log_h: NDArray[np.float64], d2: NDArray[np.float64],
                      Y: NDArray[np.float64]) -> float:
    ell, sf2, sn2 = np.exp(log_h)
    m, n_out = Y.shape
    K = sf2 * np.exp(-0.5 * d2 / (ell * ell)) + sn2 * np.eye(m)
    try:
        L = np.linalg.cholesky(K)
    except np.linalg.LinAlgError:
        return 1e300
    alpha = np.linalg.solve(L.T, np.linalg.solve(L, Y))
    return float(0.5 * np.sum(Y * alpha) + n_out * np.sum(np.log(np.diag(L)))
                 + 0.5 * m * n_out * np.log(2 * np.pi))


@register_model_type
@model_options
class GPRTrajectoryModels(TaskParameterizedModel):
    """GPR over a database of per-demonstration GMMs (Alg. 1), then GMR.

    Parameters
    ----------
    n_components : int
        Components K of every demonstration's GMM (the paper uses 6).
    reg_covar, max_iter, tol, init, n_init, random_state
        The EM options of :class:`~tp_gmm_core.base.TaskParameterizedModel`, for the EM of
        every demonstration's GMM on its datapoints (restarts per demonstration; see the
        module notes on how the components are aligned across demonstrations).
    hyperparameters : {'median', 'ml'}
        Rule for the kernel hyperparameters not given explicitly (see the module notes):
        median heuristic (default) or maximum marginal likelihood.
    length_scale, signal_variance, noise_variance : float or None
        Kernel hyperparameters in standardised units (query entries and outputs have unit
        standard deviation over the demonstrations); ``None`` (default): set by the rule.

    Attributes
    ----------
    demo_priors_ : ndarray, shape (M, K)
    demo_means_ : ndarray, shape (M, K, D)
    demo_covariances_ : ndarray, shape (M, K, D, D)
        The trajectory-models database, components aligned across demonstrations.
    queries_ : ndarray, shape (M, C)
        Standardised query points of the demonstrations.
    hyperparameters_ : dict
        ``length_scale``, ``signal_variance``, ``noise_variance`` used.
    log_marginal_likelihood_ : float
        Of the outputs under the chosen hyperparameters.
    converged_ : bool
        Every per-demonstration EM converged.
    n_components_, n_features_in_, n_frames_, n_demonstrations_ : int
    dim_names_ : list of str

    Notes
    -----
    :meth:`fit` needs the lengths of at least 2 demonstrations (in different situations),
    each of at least K datapoints; each demonstration's query point comes from the frames
    of its first datapoint.
    """

    model_type = 'GPRTrajectoryModels'
    _stored_options = ('hyperparameters', *_HYPER_NAMES)

    def _fitted_sizes(self) -> str:
        return f'{super()._fitted_sizes()} M={self.n_demonstrations_}'

    # Options (documented above) besides the common ones.
    hyperparameters: Literal['median', 'ml'] = 'median'
    length_scale: float | None = None
    signal_variance: float | None = None
    noise_variance: float | None = None

    def _check_options(self) -> None:
        super()._check_options()
        if self.hyperparameters not in ('median', 'ml'):
            raise ValueError("hyperparameters must be 'median' or 'ml', "
                             f"got {self.hyperparameters!r}")
        for name in _HYPER_NAMES:
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool)
                                  or not isinstance(v, (int, float, np.floating))
                                  or not np.isfinite(v) or v <= 0):
                raise ValueError(f'{name} must be a positive number or None (maximum marginal '
                                 f'likelihood), got {v!r}')

    # --------------------------------------------------------------------- fit
    def _fit(self, X: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
             lengths: NDArray[np.int64]) -> None:
        """One GMM per demonstration, then the GPR from query points to GMM parameters."""
        if lengths.shape[0] < 2:
            raise ValueError('GPRTrajectoryModels needs at least 2 demonstrations in different '
                             'situations; pass their lengths with lengths=[T_1, T_2, ...]')
        k = self.n_components
        if lengths.min() < k:
            raise ValueError(f'demonstration {int(np.argmin(lengths))} has '
                             f'{int(lengths.min())} datapoints, fewer than n_components={k}; '
                             'GPR fits one GMM per demonstration')
        rng = check_random_state(self.random_state)
        starts = split_by_lengths(lengths)
        fits = []
        for i, (s, n) in enumerate(zip(starts, lengths)):
            fits.append(sort_by_time(fit_gmm_restarts(X[s:s + n], self, rng,
                                                      what=f'demonstration {i}')))
        encoder = TaskParameterEncoder.fit(A[starts], b[starts])
        self.demo_priors_ = np.stack([f.priors for f in fits])
        self.demo_means_ = np.stack([f.means for f in fits])
        self.demo_covariances_ = np.stack([f.covariances for f in fits])
        self.converged_ = all(f.converged for f in fits)
        self.n_iter_ = int(max(len(f.trace) - 1 for f in fits))
        self._encoder = encoder
        self.queries_ = encoder.transform(A[starts], b[starts])
        self._prepare(fixed={n: getattr(self, n) for n in _HYPER_NAMES})

    def _outputs(self) -> NDArray[np.float64]:
        """Theta (M, K (1 + D + D (D + 1) / 2)): log priors, means, log-Euclidean covariances."""
        m, k, d = self.demo_means_.shape
        iu = np.triu_indices(d)
        logs = _sym_logm(self.demo_covariances_)[:, :, iu[0], iu[1]]
        return np.concatenate([np.log(self.demo_priors_), self.demo_means_.reshape(m, -1),
                               logs.reshape(m, -1)], axis=1)

    def _standardised_outputs(self) -> NDArray[np.float64]:
        """Theta centred and scaled per entry over the demonstrations (M, n_out);
        keeps mean and scale."""
        theta = self._outputs()
        self._out_mean = theta.mean(axis=0)
        scale = theta.std(axis=0)
        self._out_scale = np.where(scale > 1e-12 * (1.0 + np.abs(self._out_mean)), scale, 1.0)
        return (theta - self._out_mean) / self._out_scale

    def _prepare(self, fixed: Mapping[str, float | None]) -> None:
        """Standardise the outputs, choose the hyperparameters, precompute the GPR weights."""
        Y = self._standardised_outputs()
        d2 = _sq_dist(self.queries_, self.queries_)
        rule = {'length_scale': float(np.median(np.sqrt(d2[np.triu_indices(d2.shape[0], 1)]))),
                'signal_variance': 1.0, 'noise_variance': 1e-4}
        if not rule['length_scale'] > 0:   # every query identical: the GP is a constant
            rule['length_scale'] = 1.0
        hyper = np.array([fixed.get(n) or rule[n] for n in _HYPER_NAMES], dtype=np.float64)
        log_h = np.log(hyper)
        free = [i for i, n in enumerate(_HYPER_NAMES) if fixed.get(n) is None] \
            if self.hyperparameters == 'ml' else []
        if free:
            from scipy.optimize import minimize  # only for 'ml' (keeps `import tp_gmm_core` light)

            bounds = np.log([HYPER_BOUNDS[_HYPER_NAMES[i]] for i in free])
            grid = {0: np.log([0.3, 1.0, 3.0]), 1: np.log([1.0]), 2: np.log([1e-4, 1e-2, 0.3])}
            mesh = np.meshgrid(*[grid[i] for i in free], indexing='ij')
            starts = np.stack(mesh, -1).reshape(-1, len(free))
            best_val, best_x = np.inf, None

            def objective(x: NDArray[np.float64]) -> float:
                h = log_h.copy()
                h[free] = x
                return _neg_log_marginal(h, d2, Y)

            for x0 in starts:
                res = minimize(objective, x0, method='L-BFGS-B', bounds=bounds)
                if res.fun < best_val:
                    best_val, best_x = float(res.fun), res.x
            hyper[free] = np.exp(best_x)
        self._set_hyper(hyper, d2, Y)

    def _set_hyper(self, hyper: NDArray[np.float64], d2: NDArray[np.float64],
                   Y: NDArray[np.float64]) -> None:
        ell, sf2, sn2 = (float(v) for v in hyper)
        self.hyperparameters_ = {'length_scale': ell, 'signal_variance': sf2,
                                 'noise_variance': sn2}
        self.log_marginal_likelihood_ = -_neg_log_marginal(np.log(hyper), d2, Y)
        K = sf2 * np.exp(-0.5 * d2 / (ell * ell)) + sn2 * np.eye(d2.shape[0])
        self._alpha = np.linalg.solve(K, Y)                                 # (M, n_out)

    # ------------------------------------------------------------ reproduction
    def _predict(self, A_runs: NDArray[np.float64], b_runs: NDArray[np.float64],
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Eq. 2 for S sets of frames: log priors (S, K), means (S, K, D),
        covariances (S, K, D, D)."""
        m, k, d = self.demo_means_.shape
        q = self._encoder.transform(A_runs, b_runs)                          # (S, C)
        h = self.hyperparameters_
        k_star = h['signal_variance'] * np.exp(-0.5 * _sq_dist(q, self.queries_)
                                               / h['length_scale'] ** 2)
        theta = (k_star @ self._alpha) * self._out_scale + self._out_mean    # (S, n_out)
        s = theta.shape[0]
        log_pi = theta[:, :k]
        log_pi = log_pi - np.max(log_pi, axis=1, keepdims=True)
        log_pi = log_pi - np.log(np.sum(np.exp(log_pi), axis=1, keepdims=True))
        means = theta[:, k:k + k * d].reshape(s, k, d)
        iu = np.triu_indices(d)
        L = np.zeros((s, k, d, d))
        L[:, :, iu[0], iu[1]] = theta[:, k + k * d:].reshape(s, k, -1)
        L = L + np.swapaxes(np.triu(L, 1), -1, -2)
        covs = _sym_expm(L)
        covs = symmetrized(covs)
        return log_pi, means, covs

    def mixture(self, A: ArrayLike, b: ArrayLike) -> GaussianMixture:
        """The GMM predicted by Eq. 2 for one set of frames A (P, D, D), b (P, D)."""
        self._check_fitted()
        A_arr, b_arr = validate_frames(A, b, n_dims=self.n_features_in_, n_frames=self.n_frames_)
        if A_arr.ndim != 3:
            raise ValueError('mixture needs one set of frames A (P, D, D), '
                             f'got A of shape {A_arr.shape}')
        log_pi, means, covs = self._predict(A_arr[None], b_arr[None])
        return GaussianMixture(np.exp(log_pi[0]), means[0], covs[0], validate=False)

    def _retrieve(self, t: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """GMR (Eq. 3) of the GMM predicted for the frames of each step (one prediction per run
        of identical frames)."""
        run, A_runs, b_runs = _frame_runs(A, b)
        log_pi, means, covs = self._predict(A_runs, b_runs)
        if A_runs.shape[0] == 1:
            mix = GaussianMixture(np.exp(log_pi[0]), means[0], covs[0], validate=False)
            return mix.condition([0], t[:, None])
        return gmr_time(log_pi[run], means[run], covs[run], t)

    # ------------------------------------------------------------------- files
    def _get_state(self) -> tuple[dict[str, Any], dict[str, Any], dict[str, NDArray[np.float64]]]:
        params = {**self._common_params(), 'hyperparameters': self.hyperparameters}
        for n in _HYPER_NAMES:
            v = getattr(self, n)
            params[n] = None if v is None else float(v)
        fit_info = {**self._common_fit_info(),
                    'log_marginal_likelihood': float(self.log_marginal_likelihood_)}
        arrays = {'demo_priors': self.demo_priors_, 'demo_means': self.demo_means_,
                  'demo_covariances': self.demo_covariances_, 'queries': self.queries_,
                  'hyperparameters': np.array([self.hyperparameters_[n] for n in _HYPER_NAMES]),
                  **self._encoder.arrays()}
        return params, fit_info, arrays

    @classmethod
    def _from_state(cls, header: Mapping[str, Any],
                    arrays: Mapping[str, NDArray[np.float64]]) -> GPRTrajectoryModels:
        k, p, d = header['n_components'], header['n_frames'], header['n_dims']
        if 'demo_priors' not in arrays or arrays['demo_priors'].ndim != 2:
            raise ValueError("array 'demo_priors' must be present with shape (M, K)")
        m = arrays['demo_priors'].shape[0]
        if m < 2:
            raise ValueError(f'the database holds {m} demonstration(s); GPR needs at least 2')
        where = f'K={k}, P={p}, D={d}, M={m}'
        mixtures = stored_mixtures(arrays, 'demo_', m, k, d, where)
        encoder = TaskParameterEncoder.from_arrays(arrays, p, d)
        queries = check_stored_array(arrays, 'queries', (m, encoder.n_features), where)
        hyper = check_stored_array(arrays, 'hyperparameters', (3,), where)
        if np.any(hyper <= 0):
            raise ValueError('hyperparameters must be positive')
        model = cls._from_header(header)
        model.demo_priors_, model.demo_means_, model.demo_covariances_ = mixtures
        model.queries_ = queries
        model._encoder = encoder
        model.n_demonstrations_ = m          # the stored per-demonstration models are the truth
        Y = model._standardised_outputs()
        try:
            model._set_hyper(hyper, _sq_dist(queries, queries), Y)
        except np.linalg.LinAlgError:
            raise ValueError('the kernel matrix of the stored query points is singular') from None
        return model
