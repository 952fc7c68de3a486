"""Standard parametric GMM (the paper's Alg. 3; Wilson and Bobick's PHMM without transitions).

Model: ``p(xi | Q) = sum_i pi_i N(xi | Z_i [Q; 1], Sigma_i)``: the centres are linear in the
task-parameter vector ``Q`` (Eq. 4), priors and covariances are constant.

``Q`` is computed per datapoint from its frames by
:class:`~tp_gmm_core.baselines._common.TaskParameterEncoder` (the frame entries that vary over
the training data, copies removed, standardised; for the dough task
``Q = [p_x, p_y, cos yaw, -sin yaw]``), so time-varying frames are used as they are.

EM (Wilson and Bobick, 1999), with ``Omega_n = [Q_n; 1]``:

* E-step: ``gamma_ni ∝ pi_i N(xi_n | Z_i Omega_n, Sigma_i)`` (log domain);
* M-step: ``pi_i = sum_n gamma_ni / N``,
  ``Z_i = (sum_n gamma_ni xi_n Omega_n^T) (sum_n gamma_ni Omega_n Omega_n^T + lambda N_i E)^-1``,
  ``Sigma_i = sum_n gamma_ni (xi_n - Z_i Omega_n)(xi_n - Z_i Omega_n)^T / N_i + reg_covar I``,
  with ``N_i = sum_n gamma_ni``.

``lambda = reg_task`` is a ridge on the task columns of ``Z_i`` (``E`` is the identity with a 0
for the constant column): with few demonstrations ``sum_n gamma_ni Omega_n Omega_n^T`` is
singular (4 demonstrations give at most 4 distinct ``Omega`` for 5 unknowns per row of
``Z_i`` in the dough task), and the small default gives the minimum-norm solution that the
plain M-step leaves undetermined. It is relative (``N_i``) and in standardised ``Q`` units.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._em import EMRun, best_run, check_no_empty_component, initial_labels, run_em
from .._linalg import symmetrized
from .._validation import check_number, check_random_state, check_spd, check_stored_array
from ..base import TaskParameterizedModel, model_options
from ..gmm import GaussianMixture
from ..model_io import register_model_type
from ..retrieval import frame_runs as _frame_runs
from ._common import (
    TaskParameterEncoder,
    gmm_e_step,
    normalised_priors,
    one_hot,
)

__all__ = ['ParametricGMM']


@register_model_type
@model_options
class ParametricGMM(TaskParameterizedModel):
    """PGMM: centres ``mu_i = Z_i [Q; 1]`` linear in the task parameters, constant covariances.

    ``Q`` is computed from the frames of every datapoint, so frames that vary within a
    demonstration are used as they are; EM is Wilson and Bobick's (see the module notes).

    Parameters
    ----------
    n_components : int
        Components K (the paper uses 6).
    reg_task : float
        Relative ridge on the task-parameter columns of ``Z_i`` (see the module notes).
    reg_covar, max_iter, tol, init, n_init, random_state
        The EM options of :class:`~tp_gmm_core.base.TaskParameterizedModel` (k-means on the
        datapoints in the robot frame).

    Attributes
    ----------
    priors_ : ndarray, shape (K,)
    centres_ : ndarray, shape (K, D, C + 1)
        ``Z_i``; the last column is the constant term.
    covariances_ : ndarray, shape (K, D, D)
    converged_ : bool
    n_iter_ : int
    lower_bound_ : float
        Final mean log-likelihood per datapoint.
    log_likelihood_trace_ : ndarray, shape (n_iter_ + 1,)
    n_components_, n_features_in_, n_frames_ : int
    dim_names_ : list of str
    """

    model_type = 'ParametricGMM'
    _stored_options = ('reg_task',)

    # Options (documented above) besides the common ones.
    reg_task: float = 1e-3

    def _check_options(self) -> None:
        super()._check_options()
        check_number(self.reg_task, 'reg_task', strict=True)

    # --------------------------------------------------------------------- fit
    def _fit(self, X: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
             lengths: NDArray[np.int64]) -> None:
        """Wilson and Bobick's EM, ``Q`` computed per datapoint from its frames."""
        encoder = TaskParameterEncoder.fit(A, b)
        omega = np.c_[encoder.transform(A, b), np.ones(X.shape[0])]          # (N, C + 1)
        rng = check_random_state(self.random_state)
        best = best_run(self._em(X, omega, initial_labels(X, self.n_components, self.init, rng))
                        for _ in range(self._n_restarts()))
        self.priors_, self.centres_, self.covariances_ = best.params
        self._set_em_result(best)
        self._encoder = encoder

    def _m_step(self, X: NDArray[np.float64], omega: NDArray[np.float64],
                resp: NDArray[np.float64], iteration: int) -> tuple[NDArray[np.float64],
                NDArray[np.float64], NDArray[np.float64]]:
        n, d = X.shape
        nk = resp.sum(axis=0)
        check_no_empty_component(nk, n, iteration, advice='lower n_components (now '
                                 f'{self.n_components}) or add demonstrations')
        c1 = omega.shape[1]
        ridge = np.eye(c1)
        ridge[-1, -1] = 0.0
        W = (np.einsum('nk,na,nb->kab', resp, omega, omega)
             + self.reg_task * nk[:, None, None] * ridge)
        B = np.einsum('nk,nd,nb->kbd', resp, X, omega)  # (K, C+1, D) = (sum g Omega xi^T)
        centres = np.swapaxes(np.linalg.solve(W, B), -1, -2)               # (K, D, C+1)
        diff = X[:, None, :] - np.einsum('kdc,nc->nkd', centres, omega)
        covs = np.einsum('nk,nkd,nke->kde', resp, diff, diff) / nk[:, None, None]
        covs = symmetrized(covs) + self.reg_covar * np.eye(d)
        return nk / n, centres, covs

    def _em(self, X: NDArray[np.float64], omega: NDArray[np.float64],
            labels: NDArray[np.intp]) -> EMRun:
        """EM from hard ``labels``; the E-step of a mixture whose centres depend on ``Q``."""
        def e_step(params: tuple[NDArray[np.float64], ...]) -> tuple[float, NDArray[np.float64]]:
            priors, centres, covs = params
            means = np.einsum('kdc,nc->nkd', centres, omega)
            return gmm_e_step(X, priors, means, covs, 'PGMM covariances')

        return run_em(self._m_step(X, omega, one_hot(labels, self.n_components), 0), e_step,
                      lambda resp, _, it: self._m_step(X, omega, resp, it),
                      max_iter=self.max_iter, tol=self.tol)

    # ------------------------------------------------------------ reproduction
    def centres_for(self, A: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Eq. 4 centres ``Z_i [Q; 1]`` for frames A (S, P, D, D), b (S, P, D): shape (S, K, D)."""
        A_arr = np.asarray(A, dtype=np.float64)
        b_arr = np.asarray(b, dtype=np.float64)
        q = self._encoder.transform(A_arr, b_arr)
        omega = np.c_[q, np.ones(q.shape[0])]
        return np.einsum('kdc,sc->skd', self.centres_, omega)

    def _retrieve(self, t: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """GMR (Eq. 3) of the mixture with Eq. 4 centres for the frames of each step."""
        run, A_runs, b_runs = _frame_runs(A, b)
        means = self.centres_for(A_runs, b_runs)                            # (S, K, D)
        if A_runs.shape[0] == 1:
            mix = GaussianMixture(self.priors_, means[0], self.covariances_, validate=False)
        else:
            k, d = means.shape[1:]
            covs = np.broadcast_to(self.covariances_, (run.shape[0], k, d, d))
            mix = GaussianMixture(self.priors_, means[run], covs, validate=False)
        return mix.condition([0], t[:, None])

    # ------------------------------------------------------------------- files
    def _get_state(self) -> tuple[dict[str, Any], dict[str, Any], dict[str, NDArray[np.float64]]]:
        fit_info, em_arrays = self._em_state()
        arrays = {'priors': self.priors_, 'centres': self.centres_,
                  'covariances': self.covariances_, **em_arrays, **self._encoder.arrays()}
        return {**self._common_params(), 'reg_task': float(self.reg_task)}, fit_info, arrays

    @classmethod
    def _from_state(cls, header: Mapping[str, Any],
                    arrays: Mapping[str, NDArray[np.float64]]) -> ParametricGMM:
        k, p, d = header['n_components'], header['n_frames'], header['n_dims']
        encoder = TaskParameterEncoder.from_arrays(arrays, p, d)
        where = f'K={k}, P={p}, D={d}, C={encoder.n_features}'
        priors = normalised_priors(arrays, 'priors', (k,), where)
        centres = check_stored_array(arrays, 'centres', (k, d, encoder.n_features + 1), where)
        covs = check_stored_array(arrays, 'covariances', (k, d, d), where)
        check_spd(covs, 'covariances')
        model = cls._from_header(header)
        model.priors_ = priors
        model.centres_ = centres
        model.covariances_ = symmetrized(covs)
        model._encoder = encoder
        model._restore_em_result(header, arrays)
        return model
