"""Offline training: bags -> demonstrations -> a fitted model file (what the trainer node serves).

By concern, each module importing only those before it: :mod:`.config`, :mod:`.fitting`,
:mod:`.pipeline` (:func:`train`), :mod:`.fold_in`.

:func:`train` does everything the ``/trainer/train`` service does, without ROS: path checks
(``bag_dir`` and ``output_path`` must resolve inside ``data_root``), bag discovery, per-bag
validation (:mod:`tp_gmm_nodes.demonstrations`: the task frames of ``frame_names`` /
``frame_topics`` / ``frame_modes``), fitting any of the four model types of ``tp_gmm_core``
with a fixed K or K chosen by :func:`tp_gmm_core.select_n_components`
(``selection_criterion`` over ``k_candidates``: cross-validation over the demonstrations for
every model type, reproducing with ``retrieval``, ``cv_folds`` folds, ``n_jobs`` fits at once;
BIC for TP-GMM and pose models), an atomic write of the model file
(:func:`tp_gmm_core.model_io.save_model`, its header's ``training`` holding the task
(``training['task']``: frames and datapoint dimensions,
:class:`tp_gmm_nodes.task_layout.TaskLayout`), the demonstrations' durations and ``t_max``)
and its bytes for the model topic.

With ``learn_orientation`` the datapoints are ``[t, x, y, z, qx, qy, qz, qw]`` and the model
is a :class:`tp_gmm_core.PoseTPGMM` (``model_type`` TPGMM; ``covariance_type``, default
``'time_coupled'``: 4.1 deg against 6.4 deg for ``'full'`` in new situations of the
three-frame task, ``make bench-place``). Its K is chosen as a position model's: by default
by cross-validation, which scores poses (each held-out demonstration reproduced from its
start pose, position and orientation errors together; :mod:`tp_gmm_core.selection`), so
that K no longer depends on ``resample_rate`` as BIC's does (``make bench-selection``). The
baselines learn positions only: ``learn_orientation`` is refused for them before any bag is
read.

The selection's fits run ``n_jobs`` at once in worker processes (joblib). A stop request
(``should_stop``) is seen after every finished fit, then the fits still running are
cancelled (their processes stopped); with ``n_jobs = 1`` the fits run in this process and
also stop inside EM.

Every problem raises :class:`TrainingError` whose message says what is wrong and, for a
bag, which one (``'bags/demo_003: no messages on /dough/pose'``). Bags that cannot be used
are skipped when ``skip_bad_bags`` is true and enough good ones remain; the result's
``message`` then lists them, a line of at most ``ANSWER_LINE`` characters per bag (the log
gets the whole reason and any detail), and the topics that were ignored.
"""
from __future__ import annotations

from .config import (
    COVARIANCE_TYPES,
    MODEL_TYPES,
    RENAMED_PARAMETERS,
    TrainingCancelled,
    TrainingConfig,
    TrainingError,
)
from .fitting import check_orientation, check_selection, fit_model, selection_summary
from .fold_in import fold_in_bag
from .pipeline import TrainingResult, model_file, train

__all__ = [
    'COVARIANCE_TYPES',
    'MODEL_TYPES',
    'RENAMED_PARAMETERS',
    'check_orientation',
    'check_selection',
    'TrainingCancelled',
    'TrainingConfig',
    'TrainingError',
    'TrainingResult',
    'fit_model',
    'fold_in_bag',
    'model_file',
    'selection_summary',
    'train',
]
