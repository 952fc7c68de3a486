"""The trainer's choice of K (tp_gmm_nodes.training): folds, parallel fits, cancelling them
(issue 21). The pose model's cross-validation is in test_task_frames.py."""

from __future__ import annotations

import threading

import pytest

from tp_gmm_core import read_header
from tp_gmm_nodes.training import TrainingCancelled, TrainingConfig, TrainingError, train

from synthetic_bags import make_demos, write_demo_bag


@pytest.fixture(scope='module')
def dough_root(tmp_path_factory):
    """data_root with bags/ holding 6 dough demonstrations (4 s at 100 Hz)."""
    root = tmp_path_factory.mktemp('selection')
    for i, demo in enumerate(make_demos(6, seed=11, duration=4.0, rate=100.0)):
        write_demo_bag(root / 'bags' / f'demo_{i + 1:03d}', demo)
    return root


def _config(root, **kw):
    return TrainingConfig(data_root=str(root), resample_rate=10.0, k_candidates=[2, 3, 4],
                          retrieval='product-gmr', **kw)


def test_two_fits_at_once_train_the_same_model(dough_root):
    """n_jobs=2 sends the fits to two worker processes; the trainer's stop flag (an Event,
    which cannot be pickled) stays behind, and the choice and the scores are the same."""
    stop = threading.Event()
    lines = []
    one = train(_config(dough_root, output_path='models/one.npz'), should_stop=stop.is_set)
    two = train(_config(dough_root, output_path='models/two.npz', n_jobs=2),
                should_stop=stop.is_set, log=lines.append)
    assert two.selection.scores == one.selection.scores
    assert two.selection.standard_errors == one.selection.standard_errors
    assert two.n_components == one.n_components
    assert 'choosing K by cv among 2..4 (reproducing with retrieval product-gmr); 2 fits at ' \
           'once' in lines
    scores, ses = one.selection.scores, one.selection.standard_errors
    assert [line for line in lines if line.startswith('cv: K=')] == \
        [f'cv: K={k}: leave-one-out RMSE {scores[k]:.4f} +- {ses[k]:.4f} m (6 folds)'
         for k in sorted(scores)]


def test_k_folds_of_consecutive_demonstrations(dough_root):
    result = train(_config(dough_root, output_path='models/folds.npz', cv_folds=3))
    sel = result.selection
    assert sel.cv_scheme == '3-fold' and sel.n_folds == 3
    k = sel.n_components
    assert f'\nK={k} chosen by cv among 2..4 (3-fold RMSE {sel.scores[k]:.3f} +- ' \
        in result.message
    header = read_header(result.path)['fit']['selection']
    assert header['cv_scheme'] == '3-fold' and header['n_folds'] == 3
    # 0 is leave-one-out, as is the automatic choice for 6 demonstrations.
    loo = train(_config(dough_root, output_path='models/loo.npz', cv_folds=0)).selection
    assert loo.cv_scheme == 'leave-one-out' and loo.n_folds == 6
    assert loo.scores != sel.scores


def test_a_stop_request_cancels_parallel_fits(dough_root):
    polls = []

    def stop():                 # a stop request after a few fits of the first K
        polls.append(1)
        return len(polls) > 3

    lines = []
    with pytest.raises(TrainingCancelled):
        train(_config(dough_root, output_path='models/stopped.npz', n_jobs=2),
              should_stop=stop, log=lines.append)
    assert not any(line.startswith('cv: K=') for line in lines)     # before the first K ended
    assert not (dough_root / 'models' / 'stopped.npz').exists()


def test_bad_fold_and_job_counts_are_refused():
    for bad, match in (({'cv_folds': 1}, 'cv_folds must not be 1'),
                       ({'cv_folds': -2}, 'cv_folds must be an integer >= -1'),
                       ({'n_jobs': 0}, 'n_jobs must not be 0')):
        with pytest.raises(TrainingError, match=match):
            TrainingConfig.from_mapping(bad)
    assert TrainingConfig().selection_options()['cv_folds'] == 'auto'
    assert TrainingConfig(cv_folds=4).selection_options()['cv_folds'] == 4
