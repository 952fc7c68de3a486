"""EM of TP-GMM (Eq. 6): monotonicity, convergence, determinism, invariance, plain-GMM case."""
from __future__ import annotations

import numpy as np
import pytest
from sklearn.mixture import GaussianMixture as SkGaussianMixture

from tp_gmm_core import TPGMM
from tp_gmm_core._em_data import _PreparedData
from tp_gmm_core.frames import yaw_rotation
from tp_gmm_core.tasks import Dough, task_frames


@pytest.mark.parametrize('init', ['time', 'kmeans'])
def test_exact_em_never_decreases_its_objective_and_converges(dough_data, init):
    """The per-frame E-step makes Eq. 6 an exact EM: monotone up to round-off.

    With the default reg_covar (1e-6 m^2, larger than some variances of this data: 0.6 mm of
    height noise while rolling) the objective is that of noise-blurred data (tpgmm notes);
    the plain log-likelihood would fall by up to 3e-4 nats per datapoint (measured).
    """
    X, A, b, lengths = dough_data
    model = TPGMM(6, e_step='per_frame', init=init, random_state=0,
                  max_iter=300).fit(X, A, b, lengths=lengths)
    trace = model.log_likelihood_trace_
    assert model.converged_
    assert model.n_iter_ == len(trace) - 1 >= 2
    assert np.diff(trace).min() > -1e-9, np.diff(trace).min()
    assert trace[-1] > trace[0] + 0.1
    assert model.lower_bound_ == trace.max() == trace[model.best_iteration_]


@pytest.mark.parametrize('init', ['time', 'kmeans'])
def test_paper_e_step_converges_with_bounded_decreases_and_keeps_the_best(dough_data, init):
    """The paper's E-step (likelihood of the Eq. 5 product) with the Eq. 6 M-step is not an
    exact EM: near convergence the product likelihood can dip slightly (measured: at most
    2.3e-3 nats per datapoint over 3 seeds x 2 inits, with reg_covar down to 1e-12). It still
    converges; the kept parameters are the best iterate, and the objective is the likelihood
    of the product mixture (``score``).
    """
    X, A, b, lengths = dough_data
    model = TPGMM(6, init=init, random_state=0, max_iter=300).fit(X, A, b, lengths=lengths)
    trace = model.log_likelihood_trace_
    assert model.converged_
    assert np.diff(trace).min() > -5e-3, np.diff(trace).min()
    assert trace[-1] > trace[0] + 0.1
    assert model.lower_bound_ == trace.max()
    assert model.score(X, A, b) == pytest.approx(model.lower_bound_, abs=1e-9)


def test_fit_is_deterministic_for_a_fixed_random_state(dough_data):
    X, A, b, lengths = dough_data
    m1 = TPGMM(6, init='kmeans', n_init=2, random_state=3).fit(X, A, b, lengths=lengths)
    m2 = TPGMM(6, init='kmeans', n_init=2, random_state=3).fit(X, A, b, lengths=lengths)
    np.testing.assert_array_equal(m1.means_, m2.means_)
    np.testing.assert_array_equal(m1.covariances_, m2.covariances_)
    np.testing.assert_array_equal(m1.log_likelihood_trace_, m2.log_likelihood_trace_)


def test_restarts_keep_the_best_fit(dough_data):
    X, A, b, lengths = dough_data
    best = TPGMM(6, init='kmeans', n_init=4, random_state=5).fit(X, A, b, lengths=lengths)
    # The same generator stream: the first of the 4 restarts is this single fit.
    single = TPGMM(6, init='kmeans', n_init=1, random_state=5).fit(X, A, b, lengths=lengths)
    assert best.lower_bound_ >= single.lower_bound_


def _rigid(points, rotation, offset):
    return points @ rotation.T + offset


def test_moving_demonstrations_and_frames_rigidly_leaves_the_model_unchanged(dough_data):
    X, A, b, lengths = dough_data
    model = TPGMM(6).fit(X, A, b, lengths=lengths)

    Q = yaw_rotation(0.7) @ np.array([[1, 0, 0], [0, np.cos(0.3), -np.sin(0.3)],
                                      [0, np.sin(0.3), np.cos(0.3)]])
    c = np.array([0.3, -1.2, 0.5])
    G = np.eye(4)
    G[1:, 1:] = Q
    X_moved = X.copy()
    X_moved[:, 1:] = _rigid(X[:, 1:], Q, c)
    A_moved = np.einsum('ij,npjk->npik', G, A)             # every frame, the robot frame included
    b_moved = b.copy()
    b_moved[..., 1:] = _rigid(b[..., 1:], Q, c)
    moved = TPGMM(6).fit(X_moved, A_moved, b_moved, lengths=lengths)

    np.testing.assert_allclose(moved.priors_, model.priors_, atol=1e-9)
    np.testing.assert_allclose(moved.means_, model.means_, atol=1e-9)
    np.testing.assert_allclose(moved.covariances_, model.covariances_, atol=1e-11)

    # And the reproduction moves with the frames.
    dough = Dough(0.8, 0.3, -1.0)
    A_new, b_new = task_frames(dough, 1)
    A_new_moved = np.einsum('ij,pjk->pik', G, A_new[0])
    b_new_moved = b_new[0].copy()
    b_new_moved[:, 1:] = _rigid(b_new[0][:, 1:], Q, c)
    t = np.linspace(0, 8, 50)
    mu, cov = model.reproduce(t, A_new[0], b_new[0])
    mu_moved, cov_moved = moved.reproduce(t, A_new_moved, b_new_moved)
    np.testing.assert_allclose(mu_moved, _rigid(mu, Q, c), atol=1e-9)
    np.testing.assert_allclose(cov_moved, Q @ cov @ Q.T, atol=1e-11)


@pytest.mark.filterwarnings('ignore::sklearn.exceptions.ConvergenceWarning')  # tol=0 on purpose
def test_one_identity_frame_is_a_plain_gmm_as_in_scikit_learn(dough_data):
    X, _, _, lengths = dough_data
    n, d = X.shape
    A = np.broadcast_to(np.eye(d), (n, 1, d, d))
    b = np.zeros((n, 1, d))
    iters = 25
    ours = TPGMM(5, max_iter=iters, tol=0.0, reg_covar=1e-6).fit(X, A, b, lengths=lengths)
    # Start scikit-learn from our initialisation (the time-bin M-step) and run as many iterations.
    priors, means, covs = TPGMM(5)._initialise(_PreparedData(X, A, b, chunk_size=8192), rng=None)
    sk = SkGaussianMixture(5, covariance_type='full', reg_covar=1e-6, max_iter=iters, tol=0.0,
                           weights_init=priors, means_init=means[:, 0],
                           precisions_init=np.linalg.inv(covs[:, 0]))
    sk.fit(X)
    np.testing.assert_allclose(ours.priors_, sk.weights_, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(ours.means_[:, 0], sk.means_, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(ours.covariances_[:, 0], sk.covariances_, rtol=1e-5, atol=1e-10)
    assert ours.score(X, A, b) == pytest.approx(sk.score(X), rel=1e-7)


def test_time_varying_frames_are_accepted_and_products_follow_them(dough_data):
    X, A, b, lengths = dough_data
    A_var, b_var = A.copy(), b.copy()
    # Each datapoint's dough frame drifts a little: the model must accept per-datapoint frames.
    drift = np.linspace(0, 0.01, len(X))
    b_var[:, 1, 1] += drift
    X_var = X.copy()
    X_var[:, 1] += drift * (np.arange(len(X)) % 2)
    model = TPGMM(6).fit(X_var, A_var, b_var, lengths=lengths)
    assert model.converged_ and np.isfinite(model.lower_bound_)
    t = X[:50, 0]
    mu, cov = model.reproduce(t, A_var[:50], b_var[:50])
    per_step = np.array([model.reproduce(t[i:i + 1], A_var[i], b_var[i])[0][0] for i in range(50)])
    np.testing.assert_allclose(mu, per_step, atol=1e-12)


def test_per_run_and_per_datapoint_e_steps_agree(dough_data, monkeypatch):
    """Constant frames are handled one run at a time, time-varying ones per datapoint."""
    import tp_gmm_core._em_data as em_data_module
    X, A, b, lengths = dough_data
    model = TPGMM(6).fit(X, A, b, lengths=lengths)
    params = (model.priors_, model.means_, model.covariances_)
    by_run = _PreparedData(X, A, b, chunk_size=150)                  # chunks split runs
    monkeypatch.setattr(em_data_module, '_LONG_RUN', 10 ** 9)
    by_point = _PreparedData(X, A, b, chunk_size=150)
    assert by_run.long_runs and not by_point.long_runs
    np.testing.assert_allclose(by_point.local_t, by_run.local_t, rtol=0, atol=1e-14)
    for e_step in ('product', 'per_frame'):
        obj_run, resp_run = model._e_step(by_run, params, e_step)
        obj_point, resp_point = model._e_step(by_point, params, e_step)
        assert obj_point == pytest.approx(obj_run, abs=1e-11)
        np.testing.assert_allclose(resp_point, resp_run, atol=1e-10)
