"""Gaussians on R^n x S^3 against closed forms and a direct numerical optimisation."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from tp_gmm_core import GaussianMixture
from tp_gmm_core import gaussian_product as euclidean_product
from tp_gmm_core import quaternion as quat
from tp_gmm_core import riemannian as rie

from core_helpers import random_spd


def _sample(rng, mean, cov, n_euclidean, size):
    """Points exp_map(mean, v), v ~ N(0, cov): a Gaussian on R^n x S^3 by its definition."""
    v = rng.multivariate_normal(np.zeros(cov.shape[0]), cov, size=size)
    return rie.exp_map(mean, v, n_euclidean)


def test_a_gaussian_on_r3_x_s3_is_recovered_from_its_samples():
    rng = np.random.default_rng(0)
    mean = np.r_[0.4, -0.1, 0.3, quat.exp([0.4, -1.2, 2.0])]
    cov = random_spd(rng, (), 6) * 0.05            # rotations of ~10-20 deg, with cross terms
    n = 40_000
    x = _sample(rng, mean, cov, 3, n)
    x[rng.random(n) < 0.5, 3:] *= -1                # either sign of every quaternion
    est = rie.weighted_mean(x, np.ones(n), 3)
    sd = np.sqrt(np.diag(cov))
    err = rie.log_map(mean, est, 3)
    assert np.all(np.abs(err) < 5 * sd / np.sqrt(n)), err / (sd / np.sqrt(n))
    est_cov = rie.weighted_covariance(x, np.ones((1, n)), est[None], 3)[0]
    # Standard error of a sample covariance entry: sqrt((S_ii S_jj + S_ij^2) / n).
    se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov ** 2) / n)
    assert np.all(np.abs(est_cov - cov) < 5 * se), np.abs(est_cov - cov) / se


def test_karcher_mean_of_two_orientations_is_on_their_geodesic():
    rng = np.random.default_rng(1)
    for w in (0.1, 0.5, 0.8):
        a, b = quat.exp(rng.standard_normal(3)), quat.exp(rng.standard_normal(3))
        pts = np.stack([np.r_[1.0, 2.0, a], np.r_[3.0, -2.0, -b]])      # b given as -b
        est = rie.weighted_mean(pts, np.array([w, 1 - w]), 2)
        expected = quat.exp_map(a, (1 - w) * quat.log_map(a, b))         # slerp by 1 - w
        assert quat.angle_between(est[2:], expected) < 1e-9
        np.testing.assert_allclose(est[:2], w * pts[0, :2] + (1 - w) * pts[1, :2])
        assert est[-1] >= 0


def test_means_and_covariances_ignore_the_sign_of_each_quaternion():
    rng = np.random.default_rng(2)
    x = _sample(rng, np.r_[0.0, quat.exp([1.0, 2.0, -0.5])], random_spd(rng, (), 4) * 0.1, 1, 300)
    flipped = x.copy()
    flip = rng.random(300) < 0.5
    flipped[flip, 1:] *= -1
    w = rng.random((3, 300))
    m1, m2 = rie.weighted_mean(x, w, 1), rie.weighted_mean(flipped, w, 1)
    np.testing.assert_allclose(m1, m2, atol=1e-14)
    np.testing.assert_allclose(rie.weighted_covariance(x, w, m1, 1),
                               rie.weighted_covariance(flipped, w, m2, 1), atol=1e-14)


def _direct_mode(means, precisions, n, start):
    """argmin_x sum_j |log_map(mu_j, x)|^2_{Lambda_j} by BFGS in the chart at ``start``."""
    def cost(v):
        r = rie.log_map(means, rie.exp_map(start, v, n)[None], n)
        return float(np.einsum('pi,pij,pj->', r, precisions, r))
    res = minimize(cost, np.zeros(n + 3), method='BFGS', options={'gtol': 1e-13, 'maxiter': 1000})
    return rie.exp_map(start, res.x, n)


@pytest.mark.parametrize('seed', range(4))
def test_product_of_two_gaussians_on_s3_is_the_mode_of_the_product_density(seed):
    rng = np.random.default_rng(seed)
    means = np.stack([quat.exp(rng.standard_normal(3) * 0.7) for _ in range(2)])   # 0-80 deg apart
    covs = random_spd(rng, (2,), 3) * 0.2
    mean, cov = rie.gaussian_product(means, covs, 0, tol=1e-13)
    prec = np.linalg.inv(covs)
    direct = _direct_mode(means, prec, 0, means[0])
    assert quat.angle_between(mean, direct) < 1e-7
    # The covariance is (sum_j J_j^T Lambda_j J_j)^-1 with J_j the Jacobian of
    # log_map(mu_j, .) at the mode, here by finite differences.
    eps = 1e-6
    hess = np.zeros((3, 3))
    for j in range(2):
        J = np.stack([(quat.log_map(means[j], quat.exp_map(direct, eps * e)) -
                       quat.log_map(means[j], quat.exp_map(direct, -eps * e))) / (2 * eps)
                      for e in np.eye(3)], 1)
        hess += J.T @ prec[j] @ J
    np.testing.assert_allclose(cov, np.linalg.inv(hess), rtol=1e-6, atol=1e-12)


def test_product_of_two_isotropic_gaussians_is_their_midpoint_with_a_curved_covariance():
    sigma2, alpha = 0.04, 1.2                        # means 1.2 rad (69 deg) apart
    axis = np.array([0.0, 0.6, 0.8])
    m1 = quat.exp([0.2, 0.1, -0.3])
    m2 = quat.exp_map(m1, alpha * axis)
    mean, cov = rie.gaussian_product(np.stack([m1, m2]), np.stack([sigma2 * np.eye(3)] * 2), 0)
    assert quat.angle_between(mean, quat.exp_map(m1, alpha / 2 * axis)) < 1e-9
    # Each residual is alpha / 2 long; the log's Jacobian stretches the directions across the
    # geodesic by a / sin(a), a = alpha / 4 (half the residual's rotation angle).
    a = alpha / 4
    radial = np.outer(axis, axis)
    expected = sigma2 / 2 * (radial + (np.sin(a) / a) ** 2 * (np.eye(3) - radial))
    np.testing.assert_allclose(cov, expected, atol=1e-12)


def test_product_is_eq5_on_the_euclidean_part_when_orientations_agree():
    rng = np.random.default_rng(5)
    q = quat.exp([0.3, 0.2, 0.1])
    mu_e = rng.standard_normal((3, 4))
    means = np.concatenate([mu_e, np.tile(q, (3, 1))], axis=1)
    covs = np.zeros((3, 7, 7))
    covs[:, :4, :4] = random_spd(rng, (3,), 4)
    covs[:, 4:, 4:] = random_spd(rng, (3,), 3) * 0.01
    mean, cov = rie.gaussian_product(means, covs, 4)
    ref_mean, ref_cov = euclidean_product(mu_e, covs[:, :4, :4])
    np.testing.assert_allclose(mean[:4], ref_mean, atol=1e-12)
    np.testing.assert_allclose(cov[:4, :4], ref_cov, atol=1e-12)
    assert quat.angle_between(mean[4:], q) < 1e-12
    np.testing.assert_allclose(cov[:4, 4:], 0.0, atol=1e-15)


def test_gmr_of_one_component_is_the_conditional_gaussian_in_its_tangent_space():
    rng = np.random.default_rng(6)
    mean = np.r_[2.0, 0.5, -0.2, 0.1, quat.exp([0.5, -0.3, 1.0])]
    cov = random_spd(rng, (), 7) * 0.05
    mix = rie.ManifoldGaussianMixture([1.0], mean[None], cov[None], 4)
    t = np.array([1.5, 2.0, 2.7])
    mu, sigma = mix.condition([0], t)
    gain = cov[1:, 0] / cov[0, 0]
    for i, ti in enumerate(t):
        shift = gain * (ti - mean[0])
        np.testing.assert_allclose(mu[i], rie.exp_map(mean[1:], shift, 3), atol=1e-12)
        # The conditional covariance, moved to the chart at the returned mean by J_r(shift).
        cond = cov[1:, 1:] - np.outer(cov[1:, 0], cov[0, 1:]) / cov[0, 0]
        J = np.eye(6)
        J[3:, 3:] = quat.right_jacobian(shift[3:])
        np.testing.assert_allclose(sigma[i], J @ cond @ J.T, atol=1e-12)


def test_gmr_positions_match_euclidean_gmr_when_the_orientation_is_constant():
    rng = np.random.default_rng(7)
    k = 4
    means_e = np.c_[np.linspace(0, 3, k), rng.standard_normal((k, 3))]
    covs = np.zeros((k, 7, 7))
    covs[:, :4, :4] = random_spd(rng, (k,), 4)
    covs[:, 4:, 4:] = 1e-4 * np.eye(3)
    weights = rng.dirichlet(np.ones(k))
    q = quat.exp([0.1, 0.2, 0.3])
    mix = rie.ManifoldGaussianMixture(weights, np.c_[means_e, np.tile(q, (k, 1))], covs, 4)
    t = np.linspace(-0.5, 3.5, 30)
    for kind in ('eq3', 'total'):
        mu, sigma = mix.condition([0], t, covariance=kind)
        euclidean = GaussianMixture(weights, means_e, covs[:, :4, :4])
        ref_mu, ref_sigma = euclidean.condition([0], t, covariance=kind)
        np.testing.assert_allclose(mu[:, :3], ref_mu, atol=1e-12)
        np.testing.assert_allclose(sigma[:, :3, :3], ref_sigma, atol=1e-12)
        assert np.all(quat.angle_between(mu[:, 3:], q) < 1e-12)


def test_gmr_and_products_give_the_same_result_for_either_sign_of_the_means():
    rng = np.random.default_rng(8)
    k = 3
    means = np.c_[np.arange(k, dtype=float), rng.standard_normal((k, 3)),
                  [quat.exp(v) for v in rng.standard_normal((k, 3)) * 0.4]]
    covs = random_spd(rng, (k,), 7) * 0.1
    flipped = means.copy()
    flipped[1, 4:] *= -1
    t = np.linspace(0, 2, 9)
    a = rie.ManifoldGaussianMixture(np.ones(k) / k, means, covs, 4).condition([0], t)
    b = rie.ManifoldGaussianMixture(np.ones(k) / k, flipped, covs, 4).condition([0], t)
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], atol=1e-12)
    p1 = rie.gaussian_product(means, covs, 4)
    p2 = rie.gaussian_product(flipped, covs, 4)
    np.testing.assert_allclose(p1[0], p2[0], atol=1e-12)
    np.testing.assert_allclose(p1[1], p2[1], atol=1e-12)


def test_log_pdf_is_the_tangent_space_gaussian_density():
    rng = np.random.default_rng(9)
    mean = np.r_[0.3, quat.exp([0.2, -0.4, 0.1])]
    cov = random_spd(rng, (), 4) * 0.05
    mix = rie.ManifoldGaussianMixture([1.0], mean[None], cov[None], 1)
    v = rng.standard_normal(4) * 0.1
    x = rie.exp_map(mean, v, 1)
    expected = -0.5 * (v @ np.linalg.solve(cov, v) + 4 * np.log(2 * np.pi)
                       + np.linalg.slogdet(cov)[1])
    antipodal = np.r_[x[0], -x[1:]]                     # the same point, the other sign
    np.testing.assert_allclose(mix.log_pdf(np.stack([x, antipodal])), expected, atol=1e-10)


def test_bad_inputs_raise_one_line_value_errors():
    good_means = np.c_[np.zeros((2, 1)), np.tile([0, 0, 0, 1.0], (2, 1))]
    long_means = np.c_[np.zeros((2, 1)), np.tile([0, 0, 0, 2.0], (2, 1))]
    nan_means = np.where(good_means == 0, np.nan, good_means)
    covs = np.stack([np.eye(4)] * 2)
    mix = rie.ManifoldGaussianMixture([0.5, 0.5], good_means, covs, 1)
    cases = [
        (lambda: rie.gaussian_product(long_means, covs, 1), 'not unit length'),
        (lambda: rie.gaussian_product(nan_means, covs, 1), 'NaN'),
        (lambda: rie.gaussian_product(good_means[:, 1:], covs, 1), r'shape \(\.\.\., 5\)'),
        (lambda: rie.gaussian_product(good_means, covs[:, :3, :3], 1), 'covariances must have'),
        (lambda: rie.gaussian_product(good_means, -covs, 1), 'positive definite'),
        (lambda: rie.ManifoldGaussianMixture([0.5, 0.6], good_means, covs, 1), 'sum to 1'),
        (lambda: mix.condition([1], [0.0]), 'Euclidean dimensions'),
        (lambda: mix.condition([0], [np.inf]), 'NaN'),
        (lambda: rie.weighted_mean(good_means, np.zeros(2), 1), 'positive sum'),
    ]
    for call, match in cases:
        with pytest.raises(ValueError, match=match) as err:
            call()
        assert '\n' not in str(err.value)


def _plain_gmr(weights, means, covs, n, in_idx, x, covariance):
    """GMR on R^n x S^3 as the module's docstring states it, one component at a time, no
    shortcuts: the reference for the batched hot path (which must give the same numbers).
    The Karcher iterations of all times stop together, once every step is below
    GMR_MEAN_TOL, as the batched ones do."""
    d = n + 3
    out_t = [i for i in range(d) if i not in in_idx]
    out_a = [i for i in range(n + 4) if i not in in_idx]
    m = n - len(in_idx)
    hs, ys, conds, mean_qs = [], [], [], []
    for xt in x:
        log_h, y, cond = [], [], []
        for w, mu, c in zip(weights, means, covs):
            s_ii, s_oi = c[np.ix_(in_idx, in_idx)], c[np.ix_(out_t, in_idx)]
            gain = s_oi @ np.linalg.inv(s_ii)
            diff = xt - mu[in_idx]
            log_h.append(np.log(w) - 0.5 * diff @ np.linalg.solve(s_ii, diff)
                         - 0.5 * np.log(np.linalg.det(2 * np.pi * s_ii)))
            shift = gain @ diff
            y.append(rie.exp_map(mu[out_a], shift, m))
            jac = np.eye(d - len(in_idx))
            jac[m:, m:] = quat.right_jacobian(shift[m:])       # to the chart at y_k
            cond.append((jac, c[np.ix_(out_t, out_t)] - gain @ s_oi.T))
        h = np.exp(np.array(log_h) - max(log_h))
        h /= h.sum()
        y = np.array(y)
        start = np.sum(h[:, None] * quat.to_hemisphere(y[:, m:], y[np.argmax(h), m:]), axis=0)
        hs, ys, conds = hs + [h], ys + [y], conds + [cond]
        mean_qs.append(start / np.linalg.norm(start))
    for _ in range(rie.MAX_ITER):
        steps = [h @ quat.log_map(mq, y[:, m:]) for h, y, mq in zip(hs, ys, mean_qs)]
        mean_qs = [quat.exp_map(mq, step) for mq, step in zip(mean_qs, steps)]
        if max(np.max(np.abs(step)) for step in steps) < rie.GMR_MEAN_TOL:
            break
    means_out, covs_out = [], []
    for h, y, cond, mean_q in zip(hs, ys, conds, mean_qs):
        mean = np.r_[h @ y[:, :m], quat.canonical(mean_q)]
        cov = np.zeros((d - len(in_idx),) * 2)
        for hk, yk, (jac, ck) in zip(h, y, cond):
            to_mean = np.eye(len(cov))
            to_mean[m:, m:] = quat.log_differential(mean[m:], yk[m:])
            moved = to_mean @ jac @ ck @ jac.T @ to_mean.T
            e = rie.log_map(mean, yk, m)
            cov += hk * hk * moved if covariance == 'eq3' else hk * (moved + np.outer(e, e))
        means_out.append(mean)
        covs_out.append(cov)
    return np.array(means_out), np.array(covs_out)


@pytest.mark.parametrize('in_idx', [[0], [0, 1], [2], [1, 3]])
@pytest.mark.parametrize('covariance', ['eq3', 'total'])
def test_gmr_gives_the_numbers_of_the_plain_formula_on_random_mixtures(in_idx, covariance):
    rng = np.random.default_rng(11)
    n, k = 4, 5
    for _ in range(10):
        # Orientations up to ~90 deg apart, either sign (a fitted model's spread; over the
        # whole sphere the Karcher iteration contracts slowly and stops at GMR_MEAN_TOL
        # wherever rounding puts it, for the reference as well).
        q = quat.exp_map(quat.exp(rng.normal(size=3)), rng.normal(size=(k, 3)) * 0.5)
        q[rng.random(k) < 0.5] *= -1
        means = np.concatenate([rng.normal(size=(k, n)), q], axis=1)
        covs = random_spd(rng, (k,), n + 3) * rng.uniform(0.01, 1.0)
        weights = rng.dirichlet(np.ones(k))
        x = rng.normal(size=(6, len(in_idx)))
        got = rie.ManifoldGaussianMixture(weights, means, covs, n).condition(
            in_idx, x, covariance=covariance)
        want = _plain_gmr(weights, means, covs, n, in_idx, x, covariance)
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[1], want[1], rtol=1e-12, atol=1e-12)
