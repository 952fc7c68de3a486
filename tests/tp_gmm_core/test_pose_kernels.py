"""The pose kernels (Eq. 5 on R^4 x S^3, GMR on time) against plain implementations.

The references are written from the definitions, one component and one frame at a time,
with scipy's rotations for the exponential and logarithm and finite differences for every
Jacobian, so that they share nothing with :mod:`tp_gmm_core.riemannian` but the conventions
(body-frame rotation vectors, tangent covariances).
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tp_gmm_core import quaternion as quat
from tp_gmm_core import riemannian as rie
from tp_gmm_core.pose_tpgmm import PoseTPGMM
from tp_gmm_core.tasks import (
    approach_place_demo,
    demonstration_place_situations,
    new_place_situations,
    place_dataset_from_demos,
)

EPS = 1e-6                                   # finite-difference step (rad)


@pytest.fixture(scope='module')
def place():
    rng = np.random.default_rng(21)
    situations = demonstration_place_situations(rng, 6)
    demos = [approach_place_demo(s, rng=rng, rate=5.0) for s in situations]
    new = new_place_situations(situations, 3, rng) + \
        new_place_situations(situations, 2, rng, max_relative_yaw=None)
    return situations, new, place_dataset_from_demos(demos), demos[0].t


@pytest.fixture(scope='module', params=['time_coupled', 'full'])
def model(request, place):
    _, _, (X, A, b, lengths), _ = place
    return PoseTPGMM(6, covariance_type=request.param, max_iter=15, tol=0.0).fit(
        X, A, b, lengths=lengths)


# ------------------------------------------------------------------ plain Gauss-Newton
def _rot(q):
    return Rotation.from_quat(q)                  # (x, y, z, w), as the library's order


def _residual(x_e, x_rot, m_e, m_rot):
    """[x_e - m_e, rotation vector of m^-1 x] (7,): the tangent residual at the factor."""
    return np.r_[x_e - m_e, (m_rot.inv() * x_rot).as_rotvec()]


def _jacobian(x_e, x_rot, m_e, m_rot):
    """d residual / d (de, dr) at (x_e + de, x_rot * exp(dr)), by central differences."""
    jac = np.zeros((7, 7))
    jac[:4, :4] = np.eye(4)
    for i in range(3):
        d = np.zeros(3)
        d[i] = EPS
        plus = _residual(x_e, x_rot * Rotation.from_rotvec(d), m_e, m_rot)[4:]
        minus = _residual(x_e, x_rot * Rotation.from_rotvec(-d), m_e, m_rot)[4:]
        jac[4:, 4 + i] = (plus - minus) / (2 * EPS)
    return jac


def _plain_product(means_e, rots, precisions):
    """Mode and Laplace covariance of prod_j N(m_j, Lambda_j^-1) on R^4 x S^3.

    Gauss-Newton from every factor's mean, to a step of 1e-10 (the round-off floor is ~1e-11);
    the lowest cost wins.
    """
    best = None
    for start in range(len(rots)):
        x_e, x_rot = means_e[start].copy(), rots[start]
        for _ in range(100):
            H, g = np.zeros((7, 7)), np.zeros(7)
            for m_e, m_rot, lam in zip(means_e, rots, precisions):
                r = _residual(x_e, x_rot, m_e, m_rot)
                J = _jacobian(x_e, x_rot, m_e, m_rot)
                H += J.T @ lam @ J
                g += J.T @ lam @ r
            step = -np.linalg.solve(H, g)
            x_e = x_e + step[:4]
            x_rot = x_rot * Rotation.from_rotvec(step[4:])
            if np.abs(step).max() < 1e-10:
                break
        else:
            continue                      # no mode from this start (Gauss-Newton cycles)
        cost, H = 0.0, np.zeros((7, 7))
        for m_e, m_rot, lam in zip(means_e, rots, precisions):
            r = _residual(x_e, x_rot, m_e, m_rot)
            J = _jacobian(x_e, x_rot, m_e, m_rot)
            cost += r @ lam @ r
            H += J.T @ lam @ J
        if best is None or cost < best[0]:
            best = (cost, np.r_[x_e, x_rot.as_quat()], np.linalg.inv(H))
    assert best is not None, 'the plain Gauss-Newton found no mode'
    return best[1], best[2]


def _plain_products(model, A, b):
    """The K products for frames (P, 4, 4), (P, 4): each component's frame Gaussians moved
    to the world (mean [A mu + b, q(R) ⊗ mu_q], covariance blkdiag(A, I) Sigma (...)^T)."""
    means, covs = [], []
    for i in range(model.n_components):
        m_e, rots, lams = [], [], []
        for j in range(A.shape[0]):
            mu, sigma = model.means_[i, j], model.covariances_[i, j]
            m_e.append(A[j] @ mu[:4] + b[j])
            rots.append(Rotation.from_matrix(A[j, 1:, 1:]) * _rot(mu[4:]))
            J = np.eye(7)
            J[:4, :4] = A[j]
            lams.append(np.linalg.inv(J @ sigma @ J.T))
        mean, cov = _plain_product(m_e, rots, lams)
        means.append(mean)
        covs.append(cov)
    return np.array(means), np.array(covs)


def _assert_same_products(got_means, got_covs, want_means, want_covs, tol):
    """Means within ``tol`` standard deviations of the reference mode (orientation by its
    rotation vector), covariances within ``tol`` of sd_i sd_j."""
    sd = np.sqrt(np.diagonal(want_covs, axis1=-2, axis2=-1))
    gap = np.concatenate([got_means[:, :4] - want_means[:, :4],
                          (_rot(want_means[:, 4:]).inv() * _rot(got_means[:, 4:])).as_rotvec()],
                         axis=1) / sd
    assert np.abs(gap).max() < tol, np.abs(gap).max()
    cov_gap = np.abs(got_covs - want_covs) / (sd[:, :, None] * sd[:, None, :])
    assert cov_gap.max() < tol, cov_gap.max()


def _time_scaled(A, b):
    """The same frames with time scaled by 1.03 and shifted by 0.05 s in the first frame: an
    A that is not blkdiag(1, R) (the kernel takes any invertible A over [t, x, y, z])."""
    A, b = A.copy(), b.copy()
    A[0, 0, 0], b[0, 0] = 1.03, 0.05
    return A, b


def test_products_are_the_modes_of_a_plain_gauss_newton_per_component(model, place):
    demo, new, _, _ = place
    # The documented accuracy: the mean within ~PRODUCT_TOL / 30 standard deviations of
    # the mode; the covariance is the Laplace one at the last linearisation point.
    for s in [demo[0], demo[3], *new]:
        A, b = s.frames()
        prod = model.product(A, b)
        want = _plain_products(model, A, b)
        _assert_same_products(prod.means, prod.covariances, *want, tol=2e-3)
    A, b = _time_scaled(*new[0].frames())
    prod = model.product(A, b)
    _assert_same_products(prod.means, prod.covariances, *_plain_products(model, A, b), tol=2e-3)


def test_batched_and_warm_started_products_give_the_same_modes(model, place):
    _, new, _, _ = place
    frames = [s.frames() for s in new]
    A = np.stack([f[0] for f in frames])
    b = np.stack([f[1] for f in frames])
    batched = model.product(A, b)
    warm = model.product(A[1:], b[1:], init=batched.means[:-1])     # each from its neighbour
    for i, (Ai, bi) in enumerate(frames):
        want = _plain_products(model, Ai, bi)
        _assert_same_products(batched.means[i], batched.covariances[i], *want, tol=2e-3)
        if i:
            _assert_same_products(warm.means[i - 1], warm.covariances[i - 1], *want, tol=2e-3)


# ------------------------------------------------------------------------- plain GMR
def _plain_karcher(q, h):
    """Weighted Karcher mean of rotations (scipy), from the chordal mean to a 1e-15 step."""
    scatter = np.einsum('k,ki,kj->ij', h, q, q)
    mean = _rot(np.linalg.eigh(scatter)[1][:, -1])
    for _ in range(200):
        step = np.einsum('k,ki->i', h, (mean.inv() * _rot(q)).as_rotvec())
        mean = mean * Rotation.from_rotvec(step)
        if np.abs(step).max() < 1e-15:
            break
    return mean


def _log_differential(base, y):
    """d/dv of rotvec(base^-1 (y exp(v))) at v = 0 (3, 3), by central differences."""
    D = np.zeros((3, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = EPS
        plus = (base.inv() * y * Rotation.from_rotvec(d)).as_rotvec()
        minus = (base.inv() * y * Rotation.from_rotvec(-d)).as_rotvec()
        D[:, i] = (plus - minus) / (2 * EPS)
    return D


def _plain_gmr_step(mix, t, covariance):
    """GMR on time of a ManifoldGaussianMixture on R^4 x S^3 at one time, from the
    definitions: each component's conditional Gaussian in its tangent space, moved to the
    chart at the Karcher mean of the conditional means, mixed there (Eq. 3 or total)."""
    log_h, y_e, y_rot, conds, shifts = [], [], [], [], []
    for w, mu, c in zip(mix.weights, mix.means, mix.covariances):
        var = c[0, 0]
        log_h.append(np.log(w) - 0.5 * (t - mu[0]) ** 2 / var - 0.5 * np.log(2 * np.pi * var))
        shift = c[1:, 0] / var * (t - mu[0])
        y_e.append(mu[1:4] + shift[:3])
        y_rot.append(_rot(mu[4:]) * Rotation.from_rotvec(shift[3:]))
        conds.append(c[1:, 1:] - np.outer(c[1:, 0], c[0, 1:]) / var)
        shifts.append(shift[3:])
    h = np.exp(np.array(log_h) - max(log_h))
    h /= h.sum()
    mean_rot = _plain_karcher(np.array([r.as_quat() for r in y_rot]), h)
    mean_e = h @ np.array(y_e)
    cov = np.zeros((6, 6))
    for hk, ye, yr, ck, sk in zip(h, y_e, y_rot, conds, shifts):
        M = np.eye(6)
        # chart at mu_k -> chart at y_k (the differential of exp at the shift, body
        # coordinates at both ends) -> chart at the mean (the log's differential).
        to_y = np.zeros((3, 3))
        for i in range(3):
            d = np.zeros(3)
            d[i] = EPS
            plus = (Rotation.from_rotvec(sk).inv() * Rotation.from_rotvec(sk + d)).as_rotvec()
            minus = (Rotation.from_rotvec(sk).inv() * Rotation.from_rotvec(sk - d)).as_rotvec()
            to_y[:, i] = (plus - minus) / (2 * EPS)
        M[3:, 3:] = _log_differential(mean_rot, yr) @ to_y
        moved = M @ ck @ M.T
        e = np.r_[ye - mean_e, (mean_rot.inv() * yr).as_rotvec()]
        cov += hk * hk * moved if covariance == 'eq3' else hk * (moved + np.outer(e, e))
    q = mean_rot.as_quat()
    return np.r_[mean_e, q if q[3] >= 0 else -q], cov


@pytest.mark.parametrize('covariance', ['eq3', 'total'])
def test_a_gmr_step_is_plain_gmr_on_the_manifold(model, place, covariance):
    _, new, _, t = place
    prod = model.product(*new[0].frames())
    span = t[-1] - t[0]
    times = [t[0] - 0.1 * span, t[0], *np.quantile(t, [0.13, 0.5, 0.71]), t[-1] + 0.2 * span]
    for ti in times:
        want_mean, want_cov = _plain_gmr_step(prod, ti, covariance)
        for x_in in (ti, [ti], np.array([ti, ti + 0.01])):             # a tick, a step
            mean, cov = prod.condition([0], x_in, covariance=covariance)
            np.testing.assert_allclose(mean[0, :3], want_mean[:3], rtol=0, atol=1e-12)
            # The Karcher iterations stop once a step is below GMR_MEAN_TOL.
            assert quat.angle_between(mean[0, 3:], want_mean[3:]) < 2 * rie.GMR_MEAN_TOL
            scale = np.sqrt(np.outer(np.diag(want_cov), np.diag(want_cov)))
            np.testing.assert_array_less(np.abs(cov[0] - want_cov), 1e-6 * scale + 1e-15)


@pytest.mark.parametrize('covariance', ['eq3', 'total'])
def test_one_time_and_many_times_give_the_same_numbers(model, place, covariance):
    _, new, _, t = place
    prod = model.product(*new[1].frames())
    many = prod.condition([0], t, covariance=covariance)
    for i in range(0, len(t), 5):
        one = prod.condition([0], float(t[i]), covariance=covariance)
        np.testing.assert_allclose(one[0][0], many[0][i], rtol=0, atol=1e-13)
        np.testing.assert_allclose(one[1][0], many[1][i], rtol=0, atol=1e-13)
    # Components whose orientation does not move with time (a zero rotation gain).
    frozen = rie.ManifoldGaussianMixture(prod.weights, prod.means, _decoupled(prod.covariances),
                                         4)
    many = frozen.condition([0], t, covariance=covariance)
    for i in (0, len(t) // 2):
        one = frozen.condition([0], [t[i]], covariance=covariance)
        np.testing.assert_allclose(one[0][0], many[0][i], rtol=0, atol=1e-13)
        np.testing.assert_allclose(one[1][0], many[1][i], rtol=0, atol=1e-13)
        np.testing.assert_allclose(quat.angle_between(one[0][0, 3:], many[0][i, 3:]), 0.0,
                                   atol=1e-12)


def _decoupled(covs):
    """Covariances with the time-rotation terms removed (still positive definite)."""
    out = covs.copy()
    out[:, 0, 4:] = out[:, 4:, 0] = 0.0
    out[:, 4:, :4] = out[:, :4, 4:] = 0.0
    return out
