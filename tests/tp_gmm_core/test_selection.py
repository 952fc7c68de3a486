"""BIC and the choice of K: cross-validation of positions and poses, folds, parallel fits."""
from __future__ import annotations

import joblib
import numpy as np
import pytest

from tp_gmm_core import TPGMM, PoseTPGMM, load_model, select_n_components
from tp_gmm_core import quaternion as quat
from tp_gmm_core.retrieval import RobotState
from tp_gmm_core.selection import cross_validate, cv_splits, n_folds
from tp_gmm_core.tasks import (
    approach_place_demo,
    demonstration_place_situations,
    place_dataset_from_demos,
)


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
    cv = cross_validate(lambda: TPGMM(4), X, A, b, lengths)
    errors = cv.scores
    assert errors.shape == (4,) and np.all(errors > 0) and cv.scheme == 'leave-one-out'
    assert cv.orientation is None and np.array_equal(cv.position, errors)
    # By hand for the first fold: train on demonstrations 2-4, reproduce the first one.
    n0 = lengths[0]
    model = TPGMM(4).fit(X[n0:], A[n0:], b[n0:], lengths=lengths[1:])
    # The default is the served retrieval (optimal control), from the demonstration's start.
    mu = model.retriever().path(X[:n0, 0], A[:n0], b[:n0], start=RobotState(X[0, 1:])).positions
    assert errors[0] == pytest.approx(np.sqrt(np.mean(np.sum((mu - X[:n0, 1:]) ** 2, axis=1))))
    # The retrieval of the served model is the one cross-validated.
    for other_method in ('gmr-product', 'product-gmr'):
        other = cross_validate(lambda: TPGMM(4), X, A, b, lengths, retrieval=other_method)
        assert not np.allclose(other.scores, errors)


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
    from tp_gmm_core.metrics import elongation_score

    from _bench import dough_frames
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


# ------------------------------------------------------------- poses (issue 21)
@pytest.fixture(scope='module')
def place_data():
    """4 demonstrations of the three-frame place task, 6 s at 5 Hz: X (124, 8), P = 3."""
    rng = np.random.default_rng(3)
    demos = [approach_place_demo(s, rng=rng, duration=6.0, rate=5.0)
             for s in demonstration_place_situations(rng, 4)]
    return place_dataset_from_demos(demos)


TURN = quat.exp(np.array([0.3, 0.0, 0.0]))
"""A 0.3 rad turn about the tool's x axis."""


class _TurnedPoseModel:
    """A pose model fitted on orientations all turned by :data:`TURN` in the tool frame: the
    same EM (a body-frame turn leaves the likelihood unchanged), so the same positions, and
    orientations off by about 0.3 rad in every situation."""

    def __init__(self, k):
        self.model = PoseTPGMM(k, covariance_type='time_coupled')

    def fit(self, X, A, b, *, lengths=None):
        turned = X.copy()
        turned[:, 4:] = quat.multiply(X[:, 4:], TURN)
        return self.model.fit(turned, A, b, lengths=lengths)


def test_pose_cross_validation_scores_orientation_against_the_held_out_demonstration(place_data):
    X, A, b, lengths = place_data
    right = cross_validate(lambda: PoseTPGMM(3, covariance_type='time_coupled'), X, A, b, lengths)
    turned = cross_validate(lambda: _TurnedPoseModel(3), X, A, b, lengths)
    # Positions alike, orientations wrong: the turned model scores worse.
    np.testing.assert_allclose(turned.position, right.position, rtol=0.2)
    assert np.all(turned.orientation > 0.2)
    assert np.all(turned.orientation > 1.5 * right.orientation)
    assert np.all(turned.scores > right.scores)
    # By hand for the first demonstration: fit on the others, retrieve with the served
    # retrieval from its start pose, RMS over its samples of sqrt(|dp|^2 + (0.1 theta)^2).
    n0 = lengths[0]
    model = PoseTPGMM(3, covariance_type='time_coupled').fit(X[n0:], A[n0:], b[n0:],
                                                             lengths=lengths[1:])
    traj = model.retriever().path(X[:n0, 0], A[:n0], b[:n0],
                                  start=RobotState(X[0, 1:4], orientation=X[0, 4:]))
    dp2 = np.sum((traj.positions - X[:n0, 1:4]) ** 2, axis=1)
    theta = quat.angle_between(traj.orientations, X[:n0, 4:])
    assert right.scores[0] == pytest.approx(np.sqrt(np.mean(dp2 + 0.01 * theta ** 2)))
    assert right.position[0] == pytest.approx(np.sqrt(np.mean(dp2)))
    assert right.orientation[0] == pytest.approx(np.sqrt(np.mean(theta ** 2)))
    # The weight of the orientation is the length scale L (m per rad).
    coarse = cross_validate(lambda: PoseTPGMM(3, covariance_type='time_coupled'), X, A, b,
                            lengths, orientation_scale=1.0)
    np.testing.assert_allclose(coarse.scores, np.hypot(right.position, right.orientation))


def test_a_pose_selection_reports_both_parts_and_stores_them(place_data, tmp_path):
    X, A, b, lengths = place_data
    lines = []
    best, scores = select_n_components(X, A, b, lengths=lengths, candidates=[2, 3],
                                       estimator=lambda k: PoseTPGMM(k), progress=lines.append)
    sel = best.selection_
    assert isinstance(best, PoseTPGMM) and sel.criterion == 'cv'
    assert set(sel.position_scores) == set(sel.orientation_scores) == {2, 3}
    for k in (2, 3):
        assert sel.position_scores[k] < scores[k]
        assert lines[k - 2].startswith(f'K={k}: leave-one-out pose RMSE {scores[k]:.4f} +- ')
        assert (f'(position {sel.position_scores[k]:.4f} m, orientation '
                f'{np.degrees(sel.orientation_scores[k]):.2f} deg; 4 folds)') in lines[k - 2]
    assert sel.rule == 'lowest mean leave-one-out pose RMSE (orientation at 0.1 m/rad)'
    stored = load_model(best.save(tmp_path / 'pose.npz')).selection_
    assert stored['orientation_scale'] == 0.1 and stored['cv_scheme'] == 'leave-one-out'
    assert stored['orientation_scores'] == {str(k): v for k, v in sel.orientation_scores.items()}
    assert stored['position_scores'] == {str(k): v for k, v in sel.position_scores.items()}


# ------------------------------------------------------------- folds (issue 21)
def test_k_fold_splits_partition_the_demonstrations_into_consecutive_folds():
    for m in range(2, 25):
        for folds in (None, 0, 2, 3, 5, 7, 'auto', 100):
            split = cv_splits(m, folds)
            assert np.array_equal(np.concatenate(split), np.arange(m))   # each once, in order
            assert all(np.all(np.diff(f) == 1) for f in split)            # consecutive
            sizes = [len(f) for f in split]
            assert min(sizes) >= 1 and max(sizes) - min(sizes) <= 1
            assert len(split) == n_folds(folds, m)
        assert n_folds(None, m) == n_folds(0, m) == n_folds(m + 3, m) == m
        assert n_folds('auto', m) == (m if m <= 10 else 5)
    for bad in (1, -1, 2.5, True, 'loo'):
        with pytest.raises(ValueError, match="cv_folds must be None or 0 .*'auto'"):
            cv_splits(6, bad)
    with pytest.raises(ValueError, match='at least 2 demonstrations'):
        cv_splits(1, 'auto')


def test_k_fold_cross_validation_holds_each_fold_out_of_its_fit(dough_data):
    X, A, b, lengths = dough_data
    cv = cross_validate(lambda: TPGMM(4), X, A, b, lengths, cv_folds=2)
    assert cv.scheme == '2-fold' and [list(f) for f in cv.folds] == [[0, 1], [2, 3]]
    # Demonstrations 0 and 1 are reproduced by a model fitted on 2 and 3 alone.
    n01 = lengths[0] + lengths[1]
    model = TPGMM(4).fit(X[n01:], A[n01:], b[n01:], lengths=lengths[2:])
    for m, rows in ((0, slice(0, lengths[0])), (1, slice(lengths[0], n01))):
        mu = model.retriever().path(X[rows, 0], A[rows], b[rows],
                                    start=RobotState(X[rows][0, 1:])).positions
        assert cv.scores[m] == pytest.approx(np.sqrt(np.mean(np.sum((mu - X[rows, 1:]) ** 2,
                                                                    axis=1))))
    loo = cross_validate(lambda: TPGMM(4), X, A, b, lengths, cv_folds=None)
    assert not np.allclose(loo.scores, cv.scores)
    best, _ = select_n_components(X, A, b, lengths=lengths, candidates=[3, 5], cv_folds=2)
    assert best.selection_.cv_scheme == '2-fold' and best.selection_.n_folds == 2
    assert best.selection_.rule == 'lowest mean 2-fold RMSE'


# ---------------------------------------------------------- parallel fits (issue 21)
def test_parallel_fits_give_exactly_the_same_scores_and_choice(dough_data):
    X, A, b, lengths = dough_data
    options = dict(lengths=lengths, candidates=[2, 4, 6], retrieval='product-gmr')
    one, scores_one = select_n_components(X, A, b, n_jobs=1, **options)
    two, scores_two = select_n_components(X, A, b, n_jobs=2, **options)      # two processes
    assert scores_two == scores_one
    assert two.selection_.standard_errors == one.selection_.standard_errors
    assert two.n_components == one.n_components
    np.testing.assert_array_equal(two.means_, one.means_)


def test_batches_of_candidates_stop_where_one_at_a_time_stops(dough_data):
    """Four fits at once over 2 folds: two K per batch; the K fitted past the early stop are
    dropped, so the scan is the sequential one."""
    X, A, b, lengths = dough_data
    options = dict(lengths=lengths, candidates=range(2, 12), patience=2, cv_folds=2,
                   retrieval='product-gmr')
    lines_one, lines_four, fits = [], [], []
    _, sequential = select_n_components(X, A, b, progress=lines_one.append, **options)
    with joblib.parallel_config(backend='threading'):
        _, batched = select_n_components(X, A, b, n_jobs=4, progress=lines_four.append,
                                         poll=lambda: fits.append(1), **options)
    assert batched == sequential and len(sequential) < 10
    assert lines_four == lines_one
    assert len(fits) == 2 * (len(sequential) + 1)     # the last batch's second K was dropped


def test_a_poll_that_raises_cancels_the_parallel_fits(dough_data):
    X, A, b, lengths = dough_data

    class Cancelled(Exception):
        pass

    fits, lines = [], []

    def poll():
        fits.append(1)
        if len(fits) == 2:
            raise Cancelled('stop')

    with pytest.raises(Cancelled):
        select_n_components(X, A, b, lengths=lengths, candidates=[2, 4], n_jobs=2, poll=poll,
                            progress=lines.append)
    assert len(fits) == 2 and lines == []      # stopped inside the first K's folds


def test_a_dask_cluster_gives_the_same_choice(dough_data):
    """joblib's Dask backend (a local cluster of worker threads here; the benchmark runs
    worker processes): the fits go to the cluster, the result is the same."""
    distributed = pytest.importorskip('dask.distributed')
    X, A, b, lengths = dough_data
    options = dict(lengths=lengths, candidates=[2, 4], retrieval='product-gmr')
    _, local = select_n_components(X, A, b, **options)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster), joblib.parallel_config(backend='dask'):
        best, on_dask = select_n_components(X, A, b, **options)
    assert on_dask == local and best.n_components == min(local, key=local.get)
