"""Eq. 5 products against a direct, unvectorised computation."""
from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest

from tp_gmm_core import TPGMM, gaussian_product

from core_helpers import random_invertible, random_spd


def _fitted_model(rng, k=4, p=3, d=4) -> TPGMM:
    """A 'fitted' TPGMM with random parameters (what EM produces is irrelevant to Eq. 5)."""
    model = TPGMM(k)
    model.priors_ = rng.dirichlet(np.ones(k))
    model.means_ = rng.standard_normal((k, p, d))
    model.covariances_ = random_spd(rng, (k, p), d)
    model.n_components_, model.n_features_in_, model.n_frames_ = k, d, p
    model.dim_names_ = ['t'] + [f'x{i}' for i in range(1, d)]

    return model


def _model_and_frames(rng):
    """A fitted model and one set of P = 3 scaled and sheared frames A (3, 4, 4), b (3, 4)."""
    return _fitted_model(rng), random_invertible(rng, (3,), 4), rng.standard_normal((3, 4))


def _direct_product(model, A, b):
    """Eq. 5 literally: Sigma = (sum_j (A Z A^T)^-1)^-1,
    mu = Sigma sum_j (A Z A^T)^-1 (A Z^mu + b)."""
    k, p, d = model.means_.shape
    means, covs = np.zeros((k, d)), np.zeros((k, d, d))
    for i in range(k):
        lam, eta = np.zeros((d, d)), np.zeros(d)
        for j in range(p):
            sigma_j = A[j] @ model.covariances_[i, j] @ A[j].T
            prec_j = np.linalg.inv(sigma_j)
            lam += prec_j
            eta += prec_j @ (A[j] @ model.means_[i, j] + b[j])
        covs[i] = np.linalg.inv(lam)
        means[i] = covs[i] @ eta
    return means, covs


@pytest.mark.parametrize('seed', range(5))
def test_product_matches_direct_computation_for_scaled_sheared_frames(seed):
    rng = np.random.default_rng(seed)
    model = _fitted_model(rng)
    A = random_invertible(rng, (3,), 4)
    # Not orthonormal: the A Sigma A^-1 shortcut of some implementations would be wrong here.
    assert np.abs(A[0].T @ A[0] - np.eye(4)).max() > 0.1
    b = rng.standard_normal((3, 4))
    mix = model.product(A, b)
    means, covs = _direct_product(model, A, b)
    np.testing.assert_allclose(mix.means, means, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(mix.covariances, covs, rtol=1e-8, atol=1e-12)
    np.testing.assert_array_equal(mix.covariances, np.swapaxes(mix.covariances, -1, -2))
    np.testing.assert_allclose(mix.weights, model.priors_)


def test_batched_product_equals_per_step_products(rng):
    model = _fitted_model(rng)
    A = random_invertible(rng, (7, 3), 4)
    b = rng.standard_normal((7, 3, 4))
    batched = model.product(A, b)
    assert batched.means.shape == (7, 4, 4) and batched.covariances.shape == (7, 4, 4, 4)
    for s in range(7):
        single = model.product(A[s], b[s])
        np.testing.assert_allclose(batched.means[s], single.means, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(batched.covariances[s], single.covariances,
                                   rtol=1e-10, atol=1e-14)


def test_gaussian_product_of_two_gaussians_closed_form():
    # 1-D: N(0, 1) * N(2, 1) -> N(1, 0.5)
    mean, cov = gaussian_product(np.array([[0.0], [2.0]]), np.array([[[1.0]], [[1.0]]]))
    np.testing.assert_allclose(mean, [1.0])
    np.testing.assert_allclose(cov, [[0.5]])


@pytest.mark.parametrize('bad, match', [
    (lambda A, b: (A[:2], b), 'must have shape'),
    (lambda A, b: (A, b[:, :3]), 'must have shape'),
    (lambda A, b: (np.where(np.eye(4, dtype=bool), np.nan, A), b), 'NaN'),
    (lambda A, b: (A * np.array([1, 1, 1, 0.0])[None, None, :], b), 'singular'),
    (lambda A, b: (A * np.array([1, 1, 1, 1e-13])[None, None, :], b), 'singular'),
])
def test_product_rejects_bad_frames(rng, bad, match):
    model, A, b = _model_and_frames(rng)
    A_bad, b_bad = bad(A, b)
    with pytest.raises(ValueError, match=match):
        model.product(A_bad, b_bad)


def test_product_before_fit_says_so():
    with pytest.raises(ValueError, match='not fitted'):
        TPGMM(3).product(np.eye(2)[None], np.zeros((1, 2)))


@pytest.mark.parametrize('covariance', ['eq3', 'total'])
@pytest.mark.parametrize('seed', range(3))
def test_stepper_equals_product_then_gmr_for_moving_scaled_frames(seed, covariance):
    rng = np.random.default_rng(seed)
    model = _fitted_model(rng)
    stepper = model.stepper(covariance=covariance)
    for _ in range(5):                          # the frames move at every tick
        A = random_invertible(rng, (3,), 4)
        b = rng.standard_normal((3, 4))
        t = rng.normal(0.0, 2.0)
        mean, cov = stepper(t, A, b)
        ref_mean, ref_cov = model.product(A, b).condition([0], [t], covariance=covariance)
        np.testing.assert_allclose(mean, ref_mean[0], rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(cov, ref_cov[0], rtol=1e-7, atol=1e-10)
        # Same frames, another time: the products are reused.
        mean2, _ = stepper(t + 0.5)
        ref2, _ = model.product(A, b).condition([0], [t + 0.5], covariance=covariance)
        np.testing.assert_allclose(mean2, ref2[0], rtol=1e-8, atol=1e-10)


def test_stepper_stays_finite_far_from_every_component(rng):
    model, A, b = _model_and_frames(rng)
    stepper = model.stepper()
    for t in (-1e4, 1e4, 3e2):
        mean, cov = stepper(t, A, b)
        ref, _ = model.product(A, b).condition([0], [t])
        assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
        np.testing.assert_allclose(mean, ref[0], rtol=1e-6, atol=1e-8)


def test_stepper_rejects_bad_input_and_keeps_the_last_frames(rng):
    model, A, b = _model_and_frames(rng)
    stepper = model.stepper()
    with pytest.raises(ValueError, match='no frames yet'):
        stepper(1.0)
    before = stepper(1.0, A, b)[0].copy()
    for bad_A, bad_b, match in [(A[:2], b, r'frames must be A \(P, D, D\) = \(3, 4, 4\)'),
                                (A, np.full((3, 4), np.nan), 'NaN'),
                                (A * np.array([1, 1, 1, 0.0]), b, 'singular'),
                                (A * np.array([1, 1, 1, 1e-13]), b, 'singular')]:
        with pytest.raises(ValueError, match=match):
            stepper(1.0, bad_A, bad_b)
    np.testing.assert_array_equal(stepper(1.0)[0], before)
    with pytest.raises(ValueError, match='t must be finite'):
        stepper(float('nan'))
    with pytest.raises(ValueError, match='give both A and b'):
        stepper(1.0, A)
    with pytest.raises(ValueError, match="covariance must be 'eq3' or 'total'"):
        model.stepper(covariance='full')


def _rotation_frames(rng, p, d):
    """Rigid frames ``A = blkdiag(1, R)`` (time unchanged) and offsets with ``b_t = 0``."""
    A = np.zeros((p, d, d))
    A[:, 0, 0] = 1.0
    A[:, 1:, 1:] = np.linalg.qr(rng.standard_normal((p, d - 1, d - 1)))[0]
    b = rng.standard_normal((p, d))
    b[:, 0] = 0.0
    return A, b


@pytest.mark.parametrize('case', ['one frame', 'rigid frames', 'one frame given twice'])
@pytest.mark.parametrize('covariance', ['eq3', 'total'])
def test_stepper_equals_product_then_gmr_for_special_frames(rng, case, covariance):
    # P = 1 and twice the same frame make the homogeneous information matrix singular (the
    # product's mean fits every frame exactly): the stepper's factorisation must not fail.
    model = _fitted_model(rng, p=1 if case == 'one frame' else 2)
    if case == 'one frame given twice':
        model.means_[:, 1], model.covariances_[:, 1] = model.means_[:, 0], model.covariances_[:, 0]
    stepper = model.stepper(covariance=covariance)
    for _ in range(3):
        if case == 'rigid frames':
            A, b = _rotation_frames(rng, 2, 4)
        else:
            A, b = random_invertible(rng, (1,), 4), rng.standard_normal((1, 4))
            if case == 'one frame given twice':
                A, b = np.concatenate([A, A]), np.concatenate([b, b])
        t = rng.normal(0.0, 2.0)
        mean, cov = stepper(t, A, b)
        ref_mean, ref_cov = model.product(A, b).condition([0], [t], covariance=covariance)
        np.testing.assert_allclose(mean, ref_mean[0], rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(cov, ref_cov[0], rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize('bad, match', [
    (lambda A, b: (A * np.array([1, 1, 1, 0.0]), b), 'singular'),
    (lambda A, b: (np.where(np.eye(4, dtype=bool), np.inf, A), b), 'NaN or infinite'),
    (lambda A, b: (A, np.full_like(b, -np.inf)), 'NaN or infinite'),
    (lambda A, b: (np.full_like(A, np.nan), b), 'NaN or infinite'),
])
def test_bad_frames_raise_only_the_value_error_whatever_the_error_state(rng, bad, match):
    # The frames are solved before they are checked: neither that solve nor the checks may
    # warn, or raise FloatingPointError under np.errstate(all='raise'), instead.
    model, A, b = _model_and_frames(rng)
    A_bad, b_bad = bad(A, b)
    stepper = model.stepper()
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        for state in ('warn', 'raise'):
            with np.errstate(all=state):
                with pytest.raises(ValueError, match=match):
                    model.product(A_bad, b_bad)
                with pytest.raises(ValueError, match=match):
                    stepper(1.0, A_bad, b_bad)
                assert np.geterr()['invalid'] == state      # the error state is restored


def test_a_model_that_made_products_deep_copies_and_its_copy_gives_the_same(rng):
    model, A, b = _model_and_frames(rng)
    before = model.product(A, b)                 # caches the product kernel (work arrays, lock)
    twin = copy.deepcopy(model)
    after = twin.product(A, b)
    np.testing.assert_array_equal(after.means, before.means)
    np.testing.assert_array_equal(after.covariances, before.covariances)


@pytest.mark.parametrize('offset', [1e6, 1e7, 1e8])
def test_frames_far_from_the_origin_give_the_direct_products(rng, offset):
    """Frames 1e6-1e8 m away (a tracker in a far-away map frame): the offsets never meet the
    precisions in one matrix, so the digits are those of the direct computation (which a
    padded or homogeneous information matrix loses: NaN before)."""
    model = _fitted_model(rng)
    A = random_invertible(rng, (3,), 4)
    b = rng.standard_normal((3, 4)) + offset * rng.choice([-1.0, 1.0], size=4)
    mix = model.product(A, b)
    means, covs = _direct_product(model, A, b)
    assert np.isfinite(mix.means).all() and np.isfinite(mix.covariances).all()
    np.testing.assert_allclose(mix.means, means, rtol=1e-9, atol=1e-6 * offset * 1e-6)
    np.testing.assert_allclose(mix.covariances, covs, rtol=1e-6, atol=1e-12)


def test_gaussian_product_matches_the_direct_formula(rng):
    means = rng.standard_normal((5, 3, 4))
    covs = random_spd(rng, (5, 3), 4)
    mean, cov = gaussian_product(means, covs)
    for s in range(5):
        lam = sum(np.linalg.inv(c) for c in covs[s])
        eta = sum(np.linalg.inv(c) @ m for c, m in zip(covs[s], means[s]))
        np.testing.assert_allclose(cov[s], np.linalg.inv(lam), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(mean[s], np.linalg.solve(lam, eta), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('eigenvalue', [1e-30, 1e-150, 1e-300])
def test_tiny_stored_eigenvalues_give_the_products_or_a_value_error(rng, eigenvalue):
    """Covariances that pass the positive-definiteness check but are absurdly thin: the
    products are right, or refused with a reason; never NaN."""
    model = _fitted_model(rng)
    covs = model.covariances_.copy()
    w, v = np.linalg.eigh(covs[0, 0])
    w[0] = eigenvalue
    covs[0, 0] = (v * w) @ v.T
    model.covariances_ = covs
    A, b = random_invertible(rng, (3,), 4), rng.standard_normal((3, 4))
    try:
        mix = model.product(A, b)
    except ValueError as exc:
        assert 'Eq. 5' in str(exc) or 'positive definite' in str(exc)
        return
    assert np.isfinite(mix.means).all() and np.isfinite(mix.covariances).all()


@pytest.mark.parametrize('value', [1e150, 1e305, 1.7e308])
def test_absurd_means_give_the_products_or_a_value_error(rng, value):
    model = _fitted_model(rng)
    means = model.means_.copy()
    means[0, 0] = value
    model.means_ = means
    A, b = random_invertible(rng, (3,), 4), rng.standard_normal((3, 4))
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)      # the direct formula overflows
        direct, _ = _direct_product(model, A, b)
    try:
        mix = model.product(A, b)
    except ValueError as exc:
        assert 'not finite' in str(exc)
        return
    assert np.isfinite(mix.means).all() and np.isfinite(mix.covariances).all()
    np.testing.assert_allclose(mix.means, direct, rtol=1e-6)


def test_assigning_fitted_arrays_invalidates_every_derived_state(rng):
    """One rule for derived state: a new means_ (or covariances_, priors_) array rebuilds the
    product kernel and the per-frame mixtures alike."""
    model, A, b = _model_and_frames(rng)
    before, frames_before = model.product(A, b), model.frame_mixtures()
    model.means_ = model.means_ + 1.0
    after = model.product(A, b)
    means, _ = _direct_product(model, A, b)
    np.testing.assert_allclose(after.means, means, rtol=1e-8, atol=1e-10)
    assert not np.allclose(after.means, before.means)
    np.testing.assert_allclose(model.frame_mixtures()[0].means, model.means_[:, 0])
    assert frames_before[0].means is not model.frame_mixtures()[0].means


def test_the_e_step_scores_the_direct_product_densities(rng):
    """The paper's E-step uses the same Eq. 5 kernel: log N(xi | mu_i, Sigma_i) at each
    datapoint's frames equals the direct density."""
    model = _fitted_model(rng)
    A = random_invertible(rng, (3,), 4)
    b = rng.standard_normal((3, 4))
    X = rng.standard_normal((20, 4))
    scores = model.score_samples(X, A, b)
    means, covs = _direct_product(model, A, b)
    direct = []
    for x in X:
        parts = [np.log(w) - 0.5 * ((x - m) @ np.linalg.solve(c, x - m)
                                    + np.linalg.slogdet(2 * np.pi * c)[1])
                 for w, m, c in zip(model.priors_, means, covs)]
        direct.append(np.logaddexp.reduce(parts))
    np.testing.assert_allclose(scores, direct, rtol=1e-9, atol=1e-9)
