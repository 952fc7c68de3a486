"""What EM maximises (issue 11, points 1 and 3): the kept model is the best iterate, and the
per-frame E-step with ``reg_covar`` is an exact (MAP) EM, monotone for its stated objective.

The objective is recomputed here from the kept parameters by a direct, unvectorised
formula (scipy densities), not read back from the fit.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from tp_gmm_core import TPGMM


def _per_frame_objective(model: TPGMM, X, A, b) -> float:
    """Mean over datapoints of log sum_i pi_i prod_j N(xi | A_j Z^mu_ij + b_j, A_j Z^Sigma_ij
    A_j^T) exp(-reg tr(Z^Sigma_ij^-1) / 2): the per-frame likelihood of noise-blurred data.

    Written out per demonstration (constant frames), component and frame.
    """
    k, p, _ = model.means_.shape
    starts = np.flatnonzero(np.r_[True, np.any(A[1:] != A[:-1], axis=(1, 2, 3))])
    out = []
    for rows in np.split(np.arange(len(X)), starts[1:]):
        Aj, bj = A[rows[0]], b[rows[0]]
        terms = np.zeros((len(rows), k))
        for i in range(k):
            terms[:, i] = np.log(model.priors_[i])
            for j in range(p):
                mean = Aj[j] @ model.means_[i, j] + bj[j]
                cov = Aj[j] @ model.covariances_[i, j] @ Aj[j].T
                terms[:, i] += multivariate_normal(mean, cov).logpdf(X[rows])
                trace_inv = np.trace(np.linalg.inv(model.covariances_[i, j]))
                terms[:, i] -= 0.5 * model.reg_covar * trace_inv
        out.append(logsumexp(terms, axis=1))
    return float(np.mean(np.concatenate(out)))


def _objective(model: TPGMM, X, A, b, e_step: str) -> float:
    return _per_frame_objective(model, X, A, b) if e_step == 'per_frame' else model.score(X, A, b)


# Cases where the previous fit (stop on |change| < tol, keep the last iterate) ended below its
# best iterate on this data (measured: 1.6e-4 to 6.1e-4 nats per datapoint), and two where it
# did not.
@pytest.mark.parametrize('e_step, reg_covar, init', [
    ('per_frame', 1e-6, 'time'), ('per_frame', 1e-6, 'kmeans'), ('per_frame', 0.0, 'time'),
    ('product', 0.0, 'time'), ('product', 1e-6, 'kmeans'), ('product', 1e-4, 'time'),
])
def test_the_kept_model_is_the_best_iterate_and_its_objective_is_the_trace_maximum(
        dough_data, e_step, reg_covar, init):
    X, A, b, lengths = dough_data
    model = TPGMM(6, e_step=e_step, reg_covar=reg_covar, init=init, random_state=0,
                  max_iter=300).fit(X, A, b, lengths=lengths)
    trace = model.log_likelihood_trace_
    assert model.lower_bound_ == trace.max()
    assert _objective(model, X, A, b, e_step) == pytest.approx(trace.max(), abs=1e-9)


@pytest.mark.parametrize('reg_covar', [1e-6, 1e-4, 1e-3])
@pytest.mark.parametrize('init', ['time', 'kmeans'])
def test_per_frame_em_with_regularisation_is_monotone_for_its_objective(dough_data, reg_covar,
                                                                        init):
    """reg_covar on the diagonal is the exact M-step for noise-blurred data: an exact EM.

    Before, the trace was the plain per-frame log-likelihood, which this M-step does not
    maximise: it fell by up to 3.2e-4 nats per datapoint in one step with reg_covar = 1e-6.
    """
    X, A, b, lengths = dough_data
    model = TPGMM(6, e_step='per_frame', reg_covar=reg_covar, init=init, random_state=0,
                  max_iter=300, tol=1e-8).fit(X, A, b, lengths=lengths)
    trace = model.log_likelihood_trace_
    assert len(trace) > 10
    assert np.diff(trace).min() > -1e-9 * max(1.0, abs(trace[-1])), np.diff(trace).min()
    assert model.objective(X, A, b) == pytest.approx(model.lower_bound_, abs=1e-10)


def test_the_likelihoods_of_both_e_steps_are_stored_and_comparable(dough_data):
    X, A, b, lengths = dough_data
    for e_step in ('product', 'per_frame'):
        model = TPGMM(6, e_step=e_step, reg_covar=1e-4).fit(X, A, b, lengths=lengths)
        assert model.log_likelihood_product_ == pytest.approx(model.score(X, A, b), abs=1e-10)
        unblurred = TPGMM(6, e_step='per_frame', reg_covar=0.0)
        for name in ('priors_', 'means_', 'covariances_', 'dim_names_', 'n_components_',
                     'n_frames_', 'n_features_in_'):
            setattr(unblurred, name, getattr(model, name))
        assert model.log_likelihood_per_frame_ == pytest.approx(
            unblurred.objective(X, A, b), abs=1e-10)
        assert model.lower_bound_ == pytest.approx(model.objective(X, A, b), abs=1e-10)
    # The per-frame likelihood in the frames' local coordinates (pbdlib's) differs by log|det A|:
    # the robot frame is the identity and the dough frames are rotations, so here it is 0.
    assert model.log_det_frames_ == pytest.approx(0.0, abs=1e-12)
