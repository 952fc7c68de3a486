"""Folding a new demonstration into a fitted model (tp_gmm_core.incremental.fold_in)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tp_gmm_core import TPGMM, ParametricGMM, PoseTPGMM
from tp_gmm_core import quaternion as quat
from tp_gmm_core.incremental import fold_in
from tp_gmm_core.tasks import approach_place as place


def _split(data, n_old):
    X, A, b, lengths = data
    n = int(lengths[:n_old].sum())
    return (X[:n], A[:n], b[:n], lengths[:n_old]), (X[n:], A[n:], b[n:], lengths[n_old:])


def test_a_new_demonstration_moves_the_model_and_the_answer_says_how(dough_data):
    old, new = _split(dough_data, 3)
    served = TPGMM(5).fit(*old[:3], lengths=old[3])
    served.training_metadata_ = {'t_max': 8.0}
    result = fold_in(served, old, new)
    X, A, b, lengths = (np.concatenate([o, n]) for o, n in zip(old, new))
    assert result.log_likelihood_before == pytest.approx(served.score(X, A, b))
    assert result.log_likelihood_after == pytest.approx(result.model.score(X, A, b))
    assert result.new_after > result.new_before             # the new one is explained better
    assert result.log_likelihood_after > result.log_likelihood_before
    assert result.model is not served and served.n_demonstrations_ == 3
    assert result.model.n_demonstrations_ == 4 and result.model.training_metadata_ == {
        't_max': 8.0}
    # The largest change of a mean, by hand.
    step = np.linalg.norm(result.model.means_[..., 1:] - served.means_[..., 1:], axis=-1)
    assert result.mean_shift == pytest.approx(step.max())
    assert step[result.component, result.frame] == pytest.approx(step.max())
    assert math.isnan(result.rotation_shift)
    # EM started from the served model: its first objective is the served model's.
    assert result.model.log_likelihood_trace_[0] == pytest.approx(result.log_likelihood_before)
    line = result.summary(['robot', 'dough'])
    assert 'log-likelihood' in line and "mm (component" in line and '\n' not in line


def test_a_pose_model_reports_the_change_of_an_orientation():
    rng = np.random.default_rng(8)
    situations = place.demonstration_place_situations(rng, 5)
    data = place.place_dataset_from_demos([place.approach_place_demo(s, rng=rng, rate=10.0)
                                           for s in situations])
    old, new = _split(data, 4)
    served = PoseTPGMM(6, covariance_type='time_coupled').fit(*old[:3], lengths=old[3])
    result = fold_in(served, old, new)
    angles = quat.angle_between(served.means_[..., 4:], result.model.means_[..., 4:])
    assert result.rotation_shift == pytest.approx(angles.max()) and result.rotation_shift > 0
    assert 'deg' in result.summary()


def test_a_model_without_warm_start_is_refused(dough_data):
    old, new = _split(dough_data, 3)
    model = ParametricGMM(4).fit(*old[:3], lengths=old[3])
    with pytest.raises(ValueError, match='cannot fold in a demonstration .* warm_start'):
        fold_in(model, old, new)


def test_the_refit_stops_after_max_iter_and_keeps_the_model_s_own_setting(dough_data):
    old, new = _split(dough_data, 3)
    served = TPGMM(5, tol=1e-12).fit(*old[:3], lengths=old[3])
    short = fold_in(served, old, new, max_iter=2)
    full = fold_in(served, old, new, max_iter=None)
    assert short.n_iter == 2 < full.n_iter
    assert short.model.max_iter == served.max_iter == full.model.max_iter
    with pytest.raises(ValueError, match='max_iter must be a positive integer'):
        fold_in(served, old, new, max_iter=0)
