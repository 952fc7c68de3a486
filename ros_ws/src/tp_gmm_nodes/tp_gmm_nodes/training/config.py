"""The training's parameters (:class:`TrainingConfig`, declared once), the model types it fits
and its errors."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from tp_gmm_core import (
    TPGMM,
    GPRTrajectoryModels,
    MultiStreamGMR,
    ParametricGMM,
    PoseTPGMM,
)
from tp_gmm_core.retrieval import METHODS, SERVED_METHOD
from tp_gmm_core.selection import (
    AUTO_FOLDS,
    CRITERIA,
    DEFAULT_CANDIDATES,
    DEFAULT_CRITERION,
    LEAVE_ONE_OUT_MAX,
)
from tp_gmm_runtime.config import ParameterError, parameter

from ..demonstrations import DemoOptions
from ..task_layout import POSE_DIMS, POSITION_DIMS, TaskLayout

__all__ = [
    'COVARIANCE_TYPES',
    'MODEL_CLASSES',
    'MODEL_TYPES',
    'Progress',
    'RENAMED_PARAMETERS',
    'TrainingCancelled',
    'TrainingConfig',
    'TrainingError',
    'TrainingParameterError',
]


MODEL_CLASSES: dict[str, type] = {cls.model_type: cls for cls in
                                  (TPGMM, GPRTrajectoryModels, MultiStreamGMR, ParametricGMM)}
MODEL_TYPES = tuple(MODEL_CLASSES)
COVARIANCE_TYPES = ('time_coupled', 'full')
RENAMED_PARAMETERS = {'dough_pose_topic': 'frame_topics', 'dough_frame': 'frame_modes',
                      'dough_pose_type': 'frame_pose_type', 'retrieval_order': 'retrieval'}
"""Former parameters -> what replaced them (refused with that hint)."""

Progress = Callable[[int, int, float], None]
"""``progress(n_components, iteration, log_likelihood)`` after every EM iteration."""


class TrainingError(ValueError):
    """Training cannot be done; the message says why (and which bag)."""


class TrainingParameterError(TrainingError, ParameterError):
    """A bad training parameter: both a :class:`TrainingError` and a :class:`ParameterError`."""


class TrainingCancelled(RuntimeError):
    """``should_stop()`` became true while training (e.g. the node is shutting down)."""


def _path(value: str) -> str | None:
    return None if value.strip() else 'be a path'


def _candidates(value: list[int]) -> str | None:
    return None if value else 'be a non-empty list of integers >= 1'


def _folds(value: int) -> str | None:
    return None if value != 1 else 'not be 1 (a fold needs demonstrations to fit on)'


def _jobs(value: int) -> str | None:
    return None if value != 0 else 'not be 0 (1: one fit at a time, -1: one per core)'


@dataclass(frozen=True)
class TrainingConfig(DemoOptions):
    """Every input of a training: how bags become demonstrations, then the model and its fit."""

    error_type = TrainingParameterError
    renamed = RENAMED_PARAMETERS

    bag_dir: str = parameter('bags', 'Folder of the demonstration bags (one bag per '
                                     'demonstration), absolute or relative to data_root; '
                                     'must resolve inside data_root.', check=_path, runtime=True)
    data_root: str = parameter('.', 'Root folder for every path (relative to the working '
                                    'directory); bag_dir and output_path outside it are refused.',
                               check=_path, runtime=True)
    output_path: str = parameter('models/tp_gmm_model.npz',
                                 'Model file to write (atomically), absolute or relative to '
                                 'data_root; must resolve inside data_root. Re-published on '
                                 '/tp_gmm/model at start-up if it loads.', check=_path,
                                 runtime=True)
    model_type: str = parameter('TPGMM', 'Model to fit (TP-GMM or one of the baselines).',
                                choices=MODEL_TYPES, runtime=True)
    covariance_type: str = parameter(
        'time_coupled', "Covariances of a PoseTPGMM (learn_orientation): 'time_coupled' "
        '(position and orientation independent given time; 4.1 deg in new situations of the '
        "three-frame task) or 'full' (6.4 deg; README, Learning orientation).",
        choices=COVARIANCE_TYPES, runtime=True)
    n_components: int = parameter(
        0, 'Number of Gaussian components K; 0 chooses K by selection_criterion among '
        'k_candidates.', ge=0, runtime=True)
    selection_criterion: str = parameter(
        DEFAULT_CRITERION, "How K is chosen when n_components is 0: 'cv' (cross-validation "
        'over the demonstrations: the K with the lowest mean RMSE of the held-out '
        'reproductions, position and orientation (x 0.1 m/rad) for learn_orientation; every '
        "model type) or 'bic' (TPGMM and learn_orientation; depends on resample_rate).",
        choices=CRITERIA, runtime=True)
    k_candidates: list[int] = parameter(
        list(DEFAULT_CANDIDATES), 'Values of K tried when n_components is 0 (those above the '
        'number of datapoints are skipped; cv stops 4 candidates after the best).', ge=1,
        check=_candidates, rule='not empty', runtime=True)
    cv_folds: int = parameter(
        -1, 'Folds of the cross-validation: 0 leave-one-demonstration-out, k >= 2 k folds of '
        'consecutive demonstrations (leave-one-out when k >= their number), -1 automatic '
        f'(leave-one-out up to {LEAVE_ONE_OUT_MAX} demonstrations, {AUTO_FOLDS} folds above).',
        ge=-1, check=_folds, rule='not 1', runtime=True)
    n_jobs: int = parameter(
        1, 'Fits of the selection run at once (joblib worker processes): 1 one at a time in '
        'the trainer, k > 1 k processes, -1 one per core, -2 all cores but one; same K and '
        'scores whatever the value.', check=_jobs, rule='not 0', runtime=True)
    retrieval: str = parameter(
        SERVED_METHOD, "Retrieval the model is meant to be served with and the cross-"
        "validation reproduces with (the reproducer's retrieval): 'lqt' (optimal control, "
        "every model), 'product-gmr' (TPGMM and pose models), 'gmr-product' (TPGMM) or "
        "'model' (a baseline's own GMR).", choices=tuple(METHODS), runtime=True)
    min_datapoints: int = parameter(100, 'Fewest datapoints (all demonstrations '
                                         'together) to train.', ge=1, runtime=True)
    min_demonstrations: int = parameter(2, 'Fewest usable demonstrations to train.', ge=1,
                                        runtime=True)
    skip_bad_bags: bool = parameter(True, 'Skip unusable bags (reported in the answer) '
                                          'when enough good ones remain; false: '
                                          'any unusable bag fails the training.', runtime=True)
    reg_covar: float = parameter(1e-6, 'Added to the diagonal of every covariance '
                                       'after each M-step.', ge=0, runtime=True)
    max_iter: int = parameter(200, 'Maximum EM iterations.', ge=1, runtime=True)
    tol: float = parameter(1e-4, 'EM convergence threshold on the change of the mean '
                                 'log-likelihood per datapoint.', ge=0, runtime=True)
    init: str = parameter('time', "EM initialisation: 'time' (equal time bins) or 'kmeans'.",
                          choices=('time', 'kmeans'), runtime=True)
    random_seed: int = parameter(
        0, 'Seed of the k-means initialisation (reproducible training).', ge=0, runtime=True)
    log_every: int = parameter(
        10, 'Log EM progress every this many iterations (and the first and last).', ge=1,
        runtime=True)
    fold_in_bag: str = parameter(
        '', 'Bag (absolute or relative to data_root; inside it) that ~/fold_in adds to the '
            'model of output_path: EM continued from it on its bags and this one.',
        runtime=True)

    @property
    def model_class(self) -> type:
        """The class fitted: :class:`PoseTPGMM` when learning orientation, else model_type's."""
        return PoseTPGMM if self.learn_orientation else MODEL_CLASSES[self.model_type]

    @property
    def criterion(self) -> str:
        """The selection criterion (``selection_criterion``), for every model class."""
        return self.selection_criterion

    @property
    def layout(self) -> TaskLayout:
        """The task the model is trained for (the header's ``training['task']``)."""
        return TaskLayout(self.frames, POSE_DIMS if self.learn_orientation else POSITION_DIMS)

    def model_options(self) -> dict[str, Any]:
        """Keyword options of :attr:`model_class` (all five take these, a PoseTPGMM also its
        covariance_type)."""
        options = {'reg_covar': self.reg_covar, 'max_iter': self.max_iter, 'tol': self.tol,
                   'init': self.init, 'random_state': self.random_seed}
        if self.learn_orientation:
            options['covariance_type'] = self.covariance_type
        return options

    def selection_options(self) -> dict[str, Any]:
        """Keyword options of :func:`tp_gmm_core.select_n_components` beyond the estimator."""
        return {'criterion': self.criterion, 'retrieval': self.retrieval,
                'cv_folds': 'auto' if self.cv_folds < 0 else self.cv_folds,
                'n_jobs': self.n_jobs}
