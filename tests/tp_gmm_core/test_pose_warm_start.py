"""PoseTPGMM warm starts: EM continued from a fitted (or loaded) model, e.g. one more
demonstration folded into the served model."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import PoseTPGMM, load_model
from tp_gmm_core.tasks import approach_place as place


@pytest.fixture(scope='module')
def place_data():
    rng = np.random.default_rng(3)
    situations = place.demonstration_place_situations(rng, 5)
    demos = [place.approach_place_demo(s, rng=rng, rate=10.0) for s in situations]
    return place.place_dataset_from_demos(demos)


def test_warm_start_continues_the_fit(place_data):
    """3 iterations, then 2 more warm-started, equal 5 iterations in one fit."""
    X, A, b, lengths = place_data
    model = PoseTPGMM(6, max_iter=3, tol=0.0, warm_start=True).fit(X, A, b, lengths=lengths)
    first = model.log_likelihood_trace_
    model.max_iter = 2
    model.fit(X, A, b, lengths=lengths)
    single = PoseTPGMM(6, max_iter=5, tol=0.0).fit(X, A, b, lengths=lengths)
    np.testing.assert_allclose(model.means_, single.means_, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.covariances_, single.covariances_, rtol=1e-7, atol=1e-14)
    np.testing.assert_allclose(model.log_likelihood_trace_, single.log_likelihood_trace_[3:],
                               rtol=1e-10)
    assert model.log_likelihood_trace_[0] == pytest.approx(first[-1], rel=1e-10)


def test_a_loaded_model_folds_in_a_new_demonstration(place_data, tmp_path):
    X, A, b, lengths = place_data
    n_old = int(lengths[:4].sum())
    served = PoseTPGMM(6).fit(X[:n_old], A[:n_old], b[:n_old], lengths=lengths[:4])
    loaded = load_model(served.save(tmp_path / 'm.npz'))
    assert loaded.warm_start is False
    loaded.warm_start = True
    loaded.fit(X, A, b, lengths=lengths)
    assert loaded.n_demonstrations_ == 5 and loaded.converged_
    # It started from the served parameters: the first objective is theirs on all the data.
    assert loaded.log_likelihood_trace_[0] == pytest.approx(served.score(X, A, b), rel=1e-10)
    assert loaded.score(X, A, b) > served.score(X, A, b)
    assert load_model(loaded.save(tmp_path / 'w.npz')).warm_start is True


def test_warm_start_checks_the_dimensions_and_needs_a_fit(place_data):
    X, A, b, lengths = place_data
    model = PoseTPGMM(6, warm_start=True).fit(X, A, b, lengths=lengths)
    plain = PoseTPGMM(6).fit(X, A, b, lengths=lengths)
    np.testing.assert_array_equal(model.means_, plain.means_)          # unfitted: init
    model.n_components = 5
    with pytest.raises(ValueError, match='warm_start: the fitted model has K = 6, P = 3, D = 8'):
        model.fit(X, A, b, lengths=lengths)
    model.n_components = 6
    with pytest.raises(ValueError, match='P = 2, D = 8; match them or set warm_start=False'):
        model.fit(X, A[:, :2], b[:, :2], lengths=lengths)
    with pytest.raises(ValueError, match='warm_start must be True or False'):
        PoseTPGMM(6, warm_start='yes').fit(X, A, b, lengths=lengths)
