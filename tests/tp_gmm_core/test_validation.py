"""Bad input to TPGMM gets a ValueError that says what to change, never a NaN model."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import TPGMM, EmptyComponentError
from tp_gmm_core._em_data import _PreparedData


def _corrupt(dough_data, what):
    X, A, b, lengths = (np.array(a, copy=True) for a in dough_data)
    if what == 'nan_x':
        X[5, 2] = np.nan
    elif what == 'inf_b':
        b[7, 1, 1] = np.inf
    elif what == 'singular_a':
        A[10, 1] = 0.0
    elif what == 'near_singular_a':
        A[10, 1, 3] *= 1e-12
    elif what == 'nan_a':
        A[3, 0, 0, 0] = np.nan
    return X, A, b, lengths


@pytest.mark.parametrize('what, match', [
    ('nan_x', 'X contains 1 NaN'),
    ('inf_b', 'b contains 1 NaN or infinite'),
    ('nan_a', 'A contains 1 NaN'),
    ('singular_a', 'singular'),
    ('near_singular_a', 'singular'),
])
def test_non_finite_and_singular_inputs(dough_data, what, match):
    X, A, b, lengths = _corrupt(dough_data, what)
    with pytest.raises(ValueError, match=match):
        TPGMM(6).fit(X, A, b, lengths=lengths)


def test_shapes(dough_data):
    X, A, b, lengths = dough_data
    with pytest.raises(ValueError, match='2 dimensions'):
        TPGMM(6).fit(X[:, 0], A, b)
    with pytest.raises(ValueError, match='one set of frames per datapoint'):
        TPGMM(6).fit(X, A[:-1], b[:-1])
    with pytest.raises(ValueError, match='must have shape'):
        TPGMM(6).fit(X, A, b[..., :3])
    with pytest.raises(ValueError, match='D = 4 dimensions, the model has 3|frames have D'):
        TPGMM(6).fit(X[:, :3], A, b)
    with pytest.raises(ValueError, match='lengths sum to'):
        TPGMM(6).fit(X, A, b, lengths=[100, 100])
    with pytest.raises(ValueError, match='positive'):
        TPGMM(6).fit(X, A, b, lengths=[len(X) + 1, -1])
    with pytest.raises(ValueError, match='time column'):
        X_const = X.copy()
        X_const[:, 0] = 1.0
        TPGMM(6).fit(X_const, A, b)


def test_fewer_datapoints_than_components(dough_data):
    X, A, b, _ = dough_data
    with pytest.raises(ValueError, match='fewer than n_components=6'):
        TPGMM(6).fit(X[:5], A[:5], b[:5])


def test_empty_time_bins(dough_data):
    X, A, b, _ = dough_data
    X2 = X.copy()
    X2[:, 0] = np.where(X[:, 0] < 4, 0.0, 8.0)       # two instants only: middle bins are empty
    # Its own type (a ValueError), so model selection can skip such a K without matching text.
    with pytest.raises(EmptyComponentError,
                       match="hold no datapoint; lower n_components or use init='kmeans'"):
        TPGMM(6).fit(X2, A, b)


def test_a_component_that_empties_during_em(dough_data):
    X, A, b, _ = dough_data
    resp = np.zeros((len(X), 3))
    resp[:, :2] = 0.5                                     # component 2 has no datapoint at all
    with pytest.raises(EmptyComponentError,
                       match=r'component\(s\) \[2\] lost all their datapoints'):
        TPGMM(3)._m_step(_PreparedData(X, A, b, 8192), resp, iteration=4)


@pytest.mark.parametrize('kwargs, match', [
    (dict(n_components=0), 'n_components must be >= 1'),
    (dict(n_components=2.5), 'n_components must be an integer'),
    (dict(reg_covar=-1.0), 'reg_covar'),
    (dict(tol=float('nan')), 'tol'),
    (dict(init='random'), 'init'),
    (dict(e_step='other'), 'e_step'),
    (dict(max_iter=0), 'max_iter'),
    (dict(n_init=0), 'n_init'),
])
def test_bad_options(dough_data, kwargs, match):
    X, A, b, _ = dough_data
    with pytest.raises(ValueError, match=match):
        TPGMM(**kwargs).fit(X, A, b)


def test_reproduce_checks_its_inputs(dough_data):
    X, A, b, lengths = dough_data
    model = TPGMM(6).fit(X, A, b, lengths=lengths)
    t = np.linspace(0, 8, 10)
    with pytest.raises(ValueError, match='T = 10'):
        model.reproduce(t, A[:3], b[:3])
    with pytest.raises(ValueError, match='frames given, the model has P = 2|frames must be'):
        model.reproduce(t, A[0, :1], b[0, :1])
    with pytest.raises(ValueError, match='NaN'):
        model.reproduce(np.array([0.0, np.nan]), A[0], b[0])
    with pytest.raises(ValueError, match='not fitted'):
        TPGMM(6).reproduce(t, A[0], b[0])
    with pytest.raises(ValueError, match='D = 4, P = 2'):
        model.score(X[:, :3], A[:, :, :3, :3], b[:, :, :3])


def test_complex_input_is_rejected_not_silently_truncated(dough_data):
    X, A, b, lengths = dough_data
    with pytest.raises(ValueError, match='X must be real'):
        TPGMM(6).fit(X + 0j, A, b, lengths=lengths)
