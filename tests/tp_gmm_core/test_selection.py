"""BIC and the choice of K."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import TPGMM, select_n_components
from tp_gmm_core.retrieval import RobotState
from tp_gmm_core.selection import cross_validate


def test_bic_counts_the_free_parameters(dough_data):
    X, A, b, lengths = dough_data
    model = TPGMM(6).fit(X, A, b, lengths=lengths)
    k, p, d = 6, 2, 4
    n_params = k - 1 + k * p * (d + d * (d + 1) // 2)
    assert model._n_parameters() == n_params == 173
    assert model.bic(X, A, b) == pytest.approx(-2 * model.score(X, A, b) * len(X)
                                               + n_params * np.log(len(X)))


def _three_cluster_data(rng):
    """A plain 2-D mixture of 3 well separated Gaussians along time, one identity frame."""
    centres = np.array([[0.0, 0.0], [1.0, 3.0], [2.0, -3.0]])
    X = np.concatenate([c + 0.1 * rng.standard_normal((150, 2)) for c in centres])
    n = len(X)
    return X, np.broadcast_to(np.eye(2), (n, 1, 2, 2)), np.zeros((n, 1, 2))


def test_bic_selects_the_true_number_of_components(rng):
    X, A, b = _three_cluster_data(rng)
    best, scores = select_n_components(X, A, b, candidates=range(1, 7), criterion='bic',
                                       init='kmeans', random_state=0, n_init=3)
    assert best.n_components == 3, scores
    assert min(scores, key=scores.get) == 3
    assert set(scores) == set(range(1, 7))


def test_selection_rejects_empty_candidate_lists(rng):
    X, A, b = _three_cluster_data(rng)
    with pytest.raises(ValueError, match='no candidate K'):
        select_n_components(X, A, b, candidates=[10_000])


# ------------------------------------------------------------- cross-validation (issue 10)
_CENTRES = np.array([[1.0, 0.0], [3.0, 1.0], [5.0, -0.5]])
_SLOPES = np.array([0.5, -0.8, 0.3])


def _known_k_demonstrations(seed, n_demos=5, n=120):
    """Demonstrations whose datapoints are drawn from a known mixture of K = 3 Gaussians."""
    rng = np.random.default_rng(seed)
    demos = []
    for _ in range(n_demos):
        comp = rng.integers(0, 3, n)
        t = _CENTRES[comp, 0] + 0.4 * rng.standard_normal(n)
        x = _CENTRES[comp, 1] + _SLOPES[comp] * (t - _CENTRES[comp, 0]) \
            + 0.03 * rng.standard_normal(n)
        order = np.argsort(t)
        demos.append(np.c_[t[order], x[order]])
    X = np.concatenate(demos)
    A = np.broadcast_to(np.eye(2), (len(X), 1, 2, 2))
    return X, A, np.zeros((len(X), 1, 2)), [n] * n_demos


def test_cross_validation_finds_the_right_number_of_components():
    """The one-standard-error rule finds the K of a known mixture; the lowest mean score (the
    default, chosen for reproductions in new situations) never takes fewer."""
    chosen, lowest = [], []
    for seed in range(6):
        X, A, b, lengths = _known_k_demonstrations(seed)
        # The paper's GMR scores the held-out demonstrations of a known mixture.
        best, scores = select_n_components(X, A, b, lengths=lengths, candidates=range(1, 8),
                                           init='kmeans', random_state=0, n_init=3,
                                           cv_rule='one-se', retrieval='product-gmr')
        assert best.selection_.criterion == 'cv'
        assert best.n_components == best.selection_.n_components
        # too few components fit badly
        assert scores[1] > 3 * scores[3] and scores[2] > 2 * scores[3]
        chosen.append(best.n_components)
        lowest.append(select_n_components(X, A, b, lengths=lengths, candidates=range(1, 8),
                                          init='kmeans', random_state=0, n_init=3,
                                          retrieval='product-gmr')[0].n_components)
    assert chosen.count(3) >= 5, chosen
    assert min(lowest) >= 3, lowest


def test_cross_validation_reproduces_each_left_out_demonstration_from_its_start(dough_data):
    X, A, b, lengths = dough_data
    errors = cross_validate(lambda: TPGMM(4), X, A, b, lengths)
    assert errors.shape == (4,) and np.all(errors > 0)
    # By hand for the first fold: train on demonstrations 2-4, reproduce the first one.
    n0 = lengths[0]
    model = TPGMM(4).fit(X[n0:], A[n0:], b[n0:], lengths=lengths[1:])
    # The default is the served retrieval (optimal control), from the demonstration's start.
    mu = model.retriever().path(X[:n0, 0], A[:n0], b[:n0], start=RobotState(X[0, 1:])).positions
    assert errors[0] == pytest.approx(np.sqrt(np.mean(np.sum((mu - X[:n0, 1:]) ** 2, axis=1))))
    # The retrieval of the served model is the one cross-validated.
    for other_method in ('gmr-product', 'product-gmr'):
        other = cross_validate(lambda: TPGMM(4), X, A, b, lengths, retrieval=other_method)
        assert not np.allclose(other, errors)


def test_cv_keeps_the_lowest_mean_score_or_applies_the_one_standard_error_rule(dough_data):
    X, A, b, lengths = dough_data
    best, scores = select_n_components(X, A, b, lengths=lengths, candidates=[2, 4, 6, 8])
    assert best.n_components == min(scores, key=scores.get)
    assert best.selection_.rule == 'lowest mean leave-one-out RMSE'
    one_se, scores_se = select_n_components(X, A, b, lengths=lengths, candidates=[2, 4, 6, 8],
                                            cv_rule='one-se')
    sel = one_se.selection_
    k_min = min(scores_se, key=scores_se.get)
    assert one_se.n_components == min(k for k in scores_se if scores_se[k] <= scores_se[k_min]
                                      + sel.standard_errors[k_min])
    assert 'one standard error' in sel.rule
    # A K that empties a component on some fold is skipped, not fatal.
    X2 = X.copy()
    X2[:, 0] = np.where(X[:, 0] < 4, 0.0, 8.0)
    best2, scores2 = select_n_components(X2, A, b, lengths=lengths, candidates=[2, 5])
    assert scores2[5] == np.inf and 5 in best2.selection_.skipped and best2.n_components == 2


def test_selection_works_for_a_baseline_and_is_stored_in_the_model_file(dough_data, tmp_path):
    from tp_gmm_core import MultiStreamGMR, load_model
    X, A, b, lengths = dough_data
    best, _ = select_n_components(X, A, b, lengths=lengths, candidates=[3, 5],
                                  estimator=lambda k: MultiStreamGMR(k))
    assert isinstance(best, MultiStreamGMR)
    loaded = load_model(best.save(tmp_path / 'ms.npz'))
    assert loaded.selection_['criterion'] == 'cv'
    assert loaded.selection_['n_components'] == best.n_components
    assert set(loaded.selection_['scores']) == {'3', '5'}


def test_bad_selection_arguments_are_refused(dough_data):
    X, A, b, lengths = dough_data
    with pytest.raises(ValueError, match="criterion must be 'cv' or 'bic'"):
        select_n_components(X, A, b, lengths=lengths, criterion='aic')
    with pytest.raises(ValueError, match="cv_rule must be 'best' or 'one-se'"):
        select_n_components(X, A, b, lengths=lengths, cv_rule='1se')
    with pytest.raises(ValueError, match='at least 2 demonstrations'):
        select_n_components(X, A, b, candidates=[2])
    with pytest.raises(ValueError, match='either through estimator or as keywords'):
        select_n_components(X, A, b, lengths=lengths, estimator=lambda k: TPGMM(k), reg_covar=1e-3)


def test_patience_stops_after_the_minimum_without_changing_the_choice():
    X, A, b, lengths = _known_k_demonstrations(0)
    options = dict(init='kmeans', random_state=0, n_init=3, retrieval='product-gmr')
    full, all_scores = select_n_components(X, A, b, lengths=lengths, candidates=range(1, 9),
                                           patience=None, **options)
    early, scores = select_n_components(X, A, b, lengths=lengths, candidates=range(1, 9),
                                        patience=2, **options)
    assert early.n_components == full.n_components == min(all_scores, key=all_scores.get)
    assert len(scores) < len(all_scores) and 'stopped after' in early.selection_.rule
    assert all(scores[k] == all_scores[k] for k in scores)


def test_progress_reports_each_candidate_and_can_cancel(dough_data):
    X, A, b, lengths = dough_data
    lines = []
    select_n_components(X, A, b, lengths=lengths, candidates=[2, 4], progress=lines.append)
    assert lines[0].startswith('K=2: leave-one-out RMSE') and lines[1].startswith('K=4: ')
    assert lines[-1].startswith('chose K=')
    bic_lines = []
    select_n_components(X, A, b, lengths=lengths, candidates=[2, 4], criterion='bic',
                        progress=bic_lines.append)
    assert [line.split(':')[0] for line in bic_lines] == ['K=2', 'K=4']

    class Cancelled(Exception):
        pass

    def cancel(line):
        raise Cancelled(line)

    with pytest.raises(Cancelled, match='K=2'):
        select_n_components(X, A, b, lengths=lengths, candidates=[2, 4], progress=cancel)


def test_noisy_demonstrations_still_get_enough_components_to_roll_in_new_situations():
    """Regression: with the one-standard-error rule, demonstrations three times as variable as
    the family's (a teacher on a loaded host) got K = 5 and rolled 0.40 x the nominal motion in
    extrapolation; the lowest mean score keeps K = 6 and rolls like the nominal motion."""
    import dataclasses

    from tp_gmm_core import tasks
    from tp_gmm_core._bench import dough_frames
    from tp_gmm_core.metrics import elongation_score
    task_ss, demo_ss, new_ss = np.random.SeedSequence([0, 10]).spawn(3)
    task = tasks.DOUGH_TASK_FAMILY.sample(np.random.default_rng(task_ss))
    task = dataclasses.replace(task, variability=3 * task.variability)
    size = {'minor': task.minor, 'major': task.major, 'thickness': task.thickness}
    rng = np.random.default_rng(demo_ss)
    doughs = tasks.demonstration_doughs(rng, 4, **size)
    X, A, b, lengths = tasks.dataset_from_demos([task.demo(d, rng) for d in doughs])
    best, _ = select_n_components(X, A, b, lengths=lengths, candidates=range(2, 11),
                                  retrieval='gmr-product')
    ratios = []
    for dough in tasks.extrapolation_doughs(doughs, 5, np.random.default_rng(new_ss),
                                            distance=(0.15, 0.40), **size):
        nominal = task.nominal(dough)
        mu, _ = best.reproduce(nominal.t, *dough_frames(dough), order='gmr-product',
                               start=nominal.x[0])
        ratios.append(elongation_score(mu, dough) / elongation_score(nominal.x, dough))
    assert np.mean(ratios) > 0.8, (best.n_components, ratios)
