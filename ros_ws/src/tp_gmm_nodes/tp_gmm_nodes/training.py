"""Offline training: bags -> demonstrations -> a fitted model file (what the trainer node serves).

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

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tp_gmm_core import (
    TPGMM,
    GPRTrajectoryModels,
    MultiStreamGMR,
    ParametricGMM,
    PoseTPGMM,
    model_io,
    select_n_components,
)
from tp_gmm_core.incremental import FoldIn, fold_in
from tp_gmm_core.retrieval import METHODS, SERVED_METHOD
from tp_gmm_core.selection import (
    AUTO_FOLDS,
    CRITERIA,
    DEFAULT_CANDIDATES,
    DEFAULT_CRITERION,
    DEFAULT_PATIENCE,
    LEAVE_ONE_OUT_MAX,
    Selection,
)
from tp_gmm_runtime.config import ParameterError, parameter

from .bag_io import find_bags
from .demonstrations import DemoOptions, RecordedDemo, build_dataset, load_demonstrations
from .paths import data_root_path, display_path, resolve_under_root
from .task_layout import POSE_DIMS, POSITION_DIMS, TaskLayout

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


# ------------------------------------------------------------------ models
def _check_cancel(should_stop: Callable[[], bool] | None) -> None:
    if should_stop is not None and should_stop():
        raise TrainingCancelled('training cancelled')


def fit_model(X: np.ndarray, A: np.ndarray, b: np.ndarray, lengths: np.ndarray,
              config: TrainingConfig, *,
              progress: Progress | None = None, should_stop: Callable[[], bool] | None = None,
              log: Callable[[str], None] | None = None) -> tuple[Any, Selection | None]:
    """Fit ``config.model_type`` with K = ``n_components``, or choose K (``n_components = 0``).

    Returns
    -------
    model
        The fitted model (after a selection, fitted on all the data with the chosen K).
    selection : Selection or None
        What the selection measured (also ``model.selection_``, written to the header);
        None for a fixed K.

    Raises
    ------
    TrainingError
        K larger than the number of datapoints, no candidate K left, BIC asked for a
        baseline, learn_orientation for a baseline, or a failed fit.
    TrainingCancelled
        If ``should_stop()`` turned true (polled at every EM iteration of TP-GMM fits in
        this process, and after every fit of the selection, see the module notes).
    """
    _check_cancel(should_stop)
    check_orientation(config)
    if config.n_components > 0:
        return _fit_fixed(X, A, b, lengths, config, progress, should_stop), None
    return _select(X, A, b, lengths, config, should_stop, log or (lambda text: None))


def _fit_fixed(X: np.ndarray, A: np.ndarray, b: np.ndarray, lengths: np.ndarray,
               config: TrainingConfig, progress: Progress | None,
               should_stop: Callable[[], bool] | None) -> Any:
    cls = config.model_class
    k, n = config.n_components, int(X.shape[0])
    if k > n:
        raise TrainingError(f'n_components={k} is larger than the {n} datapoints; refused '
                            '(lower n_components or record more demonstrations)')
    model = cls(k, **config.model_options())
    kwargs: dict[str, Any] = {'lengths': lengths, 'dim_names': list(config.layout.dims)}
    if 'fit_progress' in cls.capabilities:   # EM reports every iteration: progress, a stop

        def callback(iteration: int, ll: float) -> None:
            _check_cancel(should_stop)
            if progress is not None:
                progress(k, int(iteration), float(ll))
        kwargs['callback'] = callback
    try:
        return model.fit(X, A, b, **kwargs)
    except ValueError as exc:
        raise TrainingError(f'fitting {cls.model_type} with K={k} failed: {exc}') from None


def check_orientation(config: TrainingConfig) -> None:
    """Refuse ``learn_orientation`` for a baseline (they learn positions only) before any work."""
    if config.learn_orientation and config.model_type != 'TPGMM':
        raise TrainingError(f'learn_orientation works with model_type TPGMM only (a '
                            f'PoseTPGMM); {config.model_type} learns positions only: set '
                            'learn_orientation:=false or model_type:=TPGMM')


def check_selection(config: TrainingConfig) -> None:
    """Refuse what the model class does not offer before any work: BIC without a
    likelihood, a retrieval it does not serve."""
    cls = config.model_class
    if config.n_components == 0 and config.criterion == 'bic' \
            and 'bic' not in cls.capabilities:
        raise TrainingError(f"selection_criterion='bic' needs a model with a likelihood; "
                            f"{config.model_type} has none to compare: use "
                            "selection_criterion='cv' or set n_components > 0")
    if config.retrieval not in cls.retrievals:
        raise TrainingError(f'retrieval {config.retrieval!r} is not served by a '
                            f"{cls.model_type} (it serves {', '.join(cls.retrievals)}): set "
                            'retrieval to one of them')


class _StoppableFit:
    """An unfitted TP-GMM (or PoseTPGMM) whose ``fit`` polls ``should_stop`` at every EM
    iteration.

    :func:`tp_gmm_core.select_n_components` calls ``estimator(k).fit(X, A, b,
    lengths=...)`` and uses what it returns: the fitted model itself.
    """

    def __init__(self, model: TPGMM | PoseTPGMM, should_stop: Callable[[], bool] | None,
                 dim_names: Sequence[str]) -> None:
        self._model, self._should_stop, self._dim_names = model, should_stop, list(dim_names)

    def fit(self, X: np.ndarray, A: np.ndarray, b: np.ndarray, *,
            lengths: np.ndarray | None = None) -> TPGMM | PoseTPGMM:
        return self._model.fit(X, A, b, lengths=lengths, dim_names=self._dim_names,
                               callback=lambda it, ll: _check_cancel(self._should_stop))


class _Estimator:
    """``estimator(k)`` of the selection: ``model_class(k, **model_options)``, whose fits poll
    ``should_stop`` at every EM iteration when the class reports them.

    Pickled for a worker process (``n_jobs``) it leaves ``should_stop`` behind: a stop flag
    of this process means nothing there (and a ``threading.Event`` cannot be pickled); the
    selection then sees a stop request after every finished fit (its ``poll``).
    """

    def __init__(self, cls: type, options: dict[str, Any], dims: Sequence[str],
                 should_stop: Callable[[], bool] | None) -> None:
        self.cls, self.options, self.dims, self.should_stop = cls, options, list(dims), \
            should_stop

    def __call__(self, k: int) -> Any:
        model = self.cls(k, **self.options)
        if 'fit_progress' in self.cls.capabilities:
            return _StoppableFit(model, self.should_stop, self.dims)
        return model

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, 'should_stop': None}


def _select(X: np.ndarray, A: np.ndarray, b: np.ndarray, lengths: np.ndarray,
            config: TrainingConfig, should_stop: Callable[[], bool] | None,
            log: Callable[[str], None]) -> tuple[Any, Selection]:
    check_selection(config)
    cls, n = config.model_class, int(X.shape[0])
    candidates = sorted(set(config.k_candidates))
    usable = [k for k in candidates if k <= n]
    if not usable:
        raise TrainingError(f'every K in k_candidates={candidates} is larger than the '
                            f'{n} datapoints; refused (give smaller candidates)')
    criterion = config.criterion
    log(f'choosing K by {criterion} among {_span(usable)}'
        + (f' (reproducing with retrieval {config.retrieval})' if criterion == 'cv' else '')
        + (f'; {config.n_jobs} fits at once' if config.n_jobs != 1 else ''))

    def report(line: str) -> None:          # after every K: log it, and a way to stop
        log(f'{criterion}: {line}')
        _check_cancel(should_stop)

    try:
        model, _ = select_n_components(
            X, A, b, lengths=lengths, candidates=usable,
            estimator=_Estimator(cls, config.model_options(), config.layout.dims, should_stop),
            progress=report, poll=lambda: _check_cancel(should_stop),
            **config.selection_options())
    except ValueError as exc:
        raise TrainingError(f'choosing K failed: {exc}') from None
    return model, model.selection_


def _span(ks: Sequence[int]) -> str:
    """``'2..20'`` for consecutive values, else ``'2, 4, 6'``."""
    ks = sorted(ks)
    if len(ks) > 2 and ks == list(range(ks[0], ks[-1] + 1)):
        return f'{ks[0]}..{ks[-1]}'
    return ', '.join(map(str, ks))


def selection_summary(selection: Selection, candidates: Sequence[int]) -> str:
    """One phrase: which K, by what, among which, with its score (the service answer)."""
    k, scores = selection.n_components, selection.scores
    finite = {kk: v for kk, v in scores.items() if math.isfinite(v)}
    head = f'K={k} chosen by {selection.criterion} among {_span(candidates)}'
    others = [kk for kk in finite if kk != k]
    runner = min(others, key=lambda kk: finite[kk]) if others else None
    if selection.criterion == 'bic':
        parts = [f'BIC {scores[k]:.1f}']
        if runner is not None:
            parts.append(f'next best K={runner}: {finite[runner]:.1f}')
    else:
        se = selection.standard_errors
        parts = [_cv_score_text(selection)]
        if runner is not None and finite[runner] < scores[k]:   # the one-standard-error rule
            parts.append(f'best K={runner}: {finite[runner]:.3f} +- {se[runner]:.3f} m, within '
                         'one standard error')
        elif runner is not None:
            parts.append(f'next best K={runner}: {finite[runner]:.3f} +- {se[runner]:.3f} m')
    tried = sorted(scores)
    if tried != sorted(candidates):
        parts.append(f'tried {_span(tried)}, then stopped: no better score for '
                     f'{DEFAULT_PATIENCE} candidates')
    if selection.skipped:
        parts.append('skipped K=' + ', '.join(map(str, sorted(selection.skipped)))
                     + ' (a component emptied)')
    return f'{head} ({"; ".join(parts)})'


def _cv_score_text(selection: Selection) -> str:
    """``'leave-one-out RMSE 0.028 +- 0.001 m'``; a pose model's with its two parts."""
    k, scheme = selection.n_components, selection.cv_scheme or 'leave-one-out'
    score = f'{selection.scores[k]:.3f} +- {selection.standard_errors[k]:.3f} m'
    if k not in selection.orientation_scores:
        return f'{scheme} RMSE {score}'
    return (f'{scheme} pose RMSE {score}: position {selection.position_scores[k]:.3f} m, '
            f'orientation {math.degrees(selection.orientation_scores[k]):.1f} deg '
            f'x {selection.orientation_scale:g} m/rad')


# ------------------------------------------------------------------ result
@dataclass
class TrainingResult:
    """What a successful training produced (``message`` is the service's answer)."""

    model: Any
    model_type: str
    path: Path
    display_path: str
    n_components: int | None
    log_likelihood: float | None
    n_demonstrations: int
    n_datapoints: int
    bags: list[str]
    skipped: list[tuple[str, str]]
    ignored: list[tuple[str, str]]
    selection: Selection | None
    seconds: float
    model_bytes: bytes
    message: str = ''
    selection_text: str = ''


def _log_likelihood(model: Any, X: np.ndarray, A: np.ndarray, b: np.ndarray) -> float | None:
    value = getattr(model, 'lower_bound_', None)
    if value is None and 'likelihood' in model.capabilities:
        try:
            value = model.score(X, A, b)
        except Exception:
            value = None
    return float(value) if value is not None and math.isfinite(float(value)) else None


ANSWER_LINE = 200
"""Most characters of the answer's line about one bag or topic (the log has everything)."""


def _one_line(text: str, limit: int = ANSWER_LINE) -> str:
    line = ' '.join(text.split())
    return line if len(line) <= limit else line[:limit - 3] + '...'


def _list_reasons(items: Sequence[tuple[str, str]]) -> str:
    """``name: reason`` of short fixed reasons (non-bag entries), on one line."""
    return '; '.join(f'{name}: {reason}' for name, reason in items)


def _bag_lines(items: Sequence[tuple[str, str]]) -> str:
    """A line per bag (or topic), ``'\n  <name>: <reason>'``, each at most ANSWER_LINE long."""
    return ''.join('\n  ' + _one_line(f'{name}: {reason}', ANSWER_LINE - 2)
                   for name, reason in items)


def _ignored_topics(demos: Sequence[RecordedDemo]) -> list[tuple[str, str]]:
    """``('<topic> (<type>) in N bags', reason)`` of every topic ignored in some bag."""
    bags: dict[str, list[str]] = {}
    reasons: dict[str, str] = {}
    for d in demos:
        for topic, why in d.ignored.items():
            bags.setdefault(topic, []).append(d.name)
            reasons.setdefault(topic, why)
    return [(f'{topic} in {_count(len(names), "bag")}', reasons[topic])
            for topic, names in bags.items()]


def _count(n: int, one: str) -> str:
    return f'{n} {_plural(n, one, one + "s")}'


def _plural(n: int, one: str, many: str) -> str:
    return one if n == 1 else many


def train(config: TrainingConfig, *, progress: Progress | None = None,
          should_stop: Callable[[], bool] | None = None,
          log: Callable[[str], None] | None = None) -> TrainingResult:
    """Train a model from the bags of ``config.bag_dir`` and write it to ``config.output_path``.

    Parameters
    ----------
    config : TrainingConfig
    progress : callable, optional
        ``progress(K, iteration, mean_log_likelihood)`` during EM of a fixed K.
    should_stop : callable, optional
        Polled between and during fits; True cancels (:class:`TrainingCancelled`).
    log : callable, optional
        Receives human-readable lines (bags skipped, one line per candidate K with its
        score while K is chosen, ...).

    Returns
    -------
    TrainingResult

    Raises
    ------
    TrainingError
        With the reason (and the bag) when training cannot be done; nothing is written then.
    """
    started = time.monotonic()
    say = log or (lambda text: None)
    check_orientation(config)
    check_selection(config)
    root, bag_dir, out_path = _resolve_paths(config)
    bags, ignored = _find_bags(bag_dir, root)
    demos, rejected = _usable_demonstrations(bags, config, root, display_path(bag_dir, root), say)
    X, A, b, lengths = build_dataset(demos)
    n = int(X.shape[0])
    if n < config.min_datapoints:
        raise TrainingError(f'too few datapoints: {n} from {len(demos)} demonstrations '
                            f'(min_datapoints={config.min_datapoints}); record longer '
                            'demonstrations or raise resample_rate')
    for d in demos:
        for note in d.notes:
            say(f'{d.name}: {note}')
    say(f'fitting {config.model_class.model_type} on {len(demos)} demonstrations, {n} '
        f'datapoints; {_task_text(config.layout)}')
    model, selection = fit_model(X, A, b, lengths, config, progress=progress,
                                 should_stop=should_stop, log=log)
    _check_cancel(should_stop)
    training = _training_metadata(config, demos, rejected, lengths, bag_dir, root)
    data = _write_model(model, out_path, root, training)
    result = TrainingResult(model=model, model_type=model.model_type, path=out_path,
                            display_path=display_path(out_path, root),
                            n_components=int(model.dims[0]),
                            log_likelihood=_log_likelihood(model, X, A, b),
                            n_demonstrations=len(demos),
                            n_datapoints=n, bags=[d.name for d in demos], skipped=list(rejected),
                            ignored=ignored, selection=selection,
                            seconds=time.monotonic() - started, model_bytes=data)
    if selection is not None:
        result.selection_text = selection_summary(
            selection, [k for k in sorted(set(config.k_candidates)) if k <= n])
    result.message = _answer(result, demos, config.layout)
    return result


def _training_metadata(config: TrainingConfig, demos: Sequence[RecordedDemo],
                       rejected: Sequence[tuple[str, str]], lengths: np.ndarray, bag_dir: Path,
                       root: Path) -> dict[str, Any]:
    """The header's ``training`` record: what was trained on, and how long it lasts.

    ``task`` is :meth:`TaskLayout.to_header` (frames: name, topic, mode; dims), always
    written. ``durations`` (s) are the demonstrations' spans (on the resampling grid);
    ``t_max``, the longest, is the movement's duration for the reproducer (``duration: 0``).
    ``retrieval`` is the retrieval the model was meant to be served with (and its K
    cross-validated for).
    """
    durations = [float(d.t[-1] - d.t[0]) for d in demos]
    meta: dict[str, Any] = {
        'trainer': 'tp_gmm_nodes.training',
        'bag_dir': display_path(bag_dir, root),
        'bags': [d.name for d in demos],
        'skipped': [_one_line(f'{name}: {reason}') for name, reason in rejected],
        'lengths': [int(v) for v in lengths],
        'durations': durations,
        't_max': max(durations),
        'n_datapoints': int(np.sum(lengths)),
        'task': config.layout.to_header(),
        'tool_pose_topic': config.tool_pose_topic,
        'pose_type': config.pose_type,
        'frame_pose_type': config.frame_pose_type,
        'time_source': config.time_source,
        'resample_rate': float(config.resample_rate),
    }
    meta['retrieval'] = config.retrieval
    return meta


def model_file(config: TrainingConfig) -> Path:
    """The model file a training writes (and the trainer re-publishes at start-up).

    Raises
    ------
    ValueError
        If ``output_path`` resolves outside ``data_root``.
    """
    return resolve_under_root(config.output_path, data_root_path(config.data_root),
                              what='output_path')


def _resolve_paths(config: TrainingConfig) -> tuple[Path, Path, Path]:
    """The data root, the bag folder and the model file, both refused outside the root."""
    root = data_root_path(config.data_root)
    try:
        bag_dir = resolve_under_root(config.bag_dir, root, what='bag_dir')
        out_path = model_file(config)
    except ValueError as exc:
        raise TrainingError(str(exc)) from None
    if out_path.is_dir():
        raise TrainingError(f'output_path {display_path(out_path, root)} is a folder; '
                            'give a file name')
    return root, bag_dir, out_path


def _find_bags(bag_dir: Path, root: Path) -> tuple[list[Path], list[tuple[str, str]]]:
    """The bags of ``bag_dir`` and the entries that are not bags; TrainingError if there is no
    bag."""
    shown = display_path(bag_dir, root)
    try:
        bags, ignored_paths = find_bags(bag_dir)
    except ValueError:
        raise TrainingError(f'bag_dir {shown} does not exist or is not a folder') from None
    ignored = [(display_path(p, root), why) for p, why in ignored_paths]
    if not bags:
        if ignored:
            raise TrainingError(f'no bags in {shown}: {len(ignored)} '
                                f'{_plural(len(ignored), "entry", "entries")}, '
                                f'none a bag ({_list_reasons(ignored)})')
        raise TrainingError(f'no bags in {shown} (empty folder)')
    return bags, ignored


def _usable_demonstrations(bags: list[Path], config: TrainingConfig, root: Path, shown: str,
                           log: Callable[[str], None],
                           ) -> tuple[list[RecordedDemo], list[tuple[str, str]]]:
    """The demonstrations to train on and the ``(bag, reason)`` of every other bag, in bag
    order."""

    def name(p: Path) -> str:
        return display_path(p, root)

    order = {name(b): i for i, b in enumerate(bags)}
    escaping, inside = [], []
    for bag in bags:   # a bag that is a symlink out of data_root would be a way around bag_dir
        try:
            resolve_under_root(bag, root, what=name(bag))
            inside.append(bag)
        except ValueError:
            escaping.append((name(bag), f'a link to {bag.resolve()}, outside data_root '
                                        f'{root}; refused'))
        except (OSError, RuntimeError) as exc:      # a symlink loop, a vanished entry
            escaping.append((name(bag), f'cannot be resolved ({type(exc).__name__}: '
                                        f'{" ".join(str(exc).split())[:100]})'))
    demoset = load_demonstrations(inside, config, name=name)
    demos = demoset.demos
    rejected = sorted(escaping + list(demoset.rejected), key=lambda r: order.get(r[0], len(order)))
    for label, reason in rejected:
        detail = demoset.details.get(label)
        log(f'{label}: {reason}' + (f'\n  {detail}' if detail else ''))
    n_bags = len(bags)
    if rejected and not config.skip_bad_bags:
        raise TrainingError(f'{len(rejected)} of {n_bags} bags cannot be used '
                            '(skip_bad_bags is false):'
                            + _bag_lines(rejected))
    if len(demos) < config.min_demonstrations:
        used = ', '.join(d.name for d in demos)
        head = (f'no usable demonstration in {shown}' if not demos else
                f'only {len(demos)} usable '
                f'{_plural(len(demos), "demonstration", "demonstrations")} ({used}) '
                f'in {shown}; min_demonstrations={config.min_demonstrations} are needed')
        tail = f':{_bag_lines(rejected)}' if rejected else ''
        raise TrainingError(f'{head} ({n_bags} {_plural(n_bags, "bag", "bags")}){tail}')
    return demos, rejected


def _write_model(model: Any, path: Path, root: Path, training: dict[str, Any]) -> bytes:
    """Write the model file atomically, check that it loads; returns its bytes."""
    try:
        model_io.save_model(model, path, training=training)
        data = path.read_bytes()
        model_io.load_model(data)
    except (OSError, ValueError) as exc:
        raise TrainingError(f'writing the model file {display_path(path, root)} failed: '
                            f'{exc}') from None
    return data


def _task_text(layout: TaskLayout) -> str:
    """``'frames robot (fixed base), dough (/dough/pose, start); orientation not learned'``."""
    learned = ('orientation learned ([t, x, y, z, qx, qy, qz, qw])' if layout.learns_orientation
               else 'orientation not learned ([t, x, y, z])')
    return f'frames {", ".join(f.describe() for f in layout.frames)}; {learned}'


def _answer(result: TrainingResult, demos: Sequence[RecordedDemo], layout: TaskLayout) -> str:
    """The service's answer: what was trained, on what (its frames), what was skipped."""
    ll = ('n/a' if result.log_likelihood is None
          else f'{result.log_likelihood:.4f} per datapoint')
    msg = (f'trained {result.model_type}: K={result.n_components}, log-likelihood {ll}, '
           f'{result.n_demonstrations} demonstrations, {result.n_datapoints} datapoints; '
           f'model written to {result.display_path}')
    if result.selection_text:    # its own line: with the first it would pass ANSWER_LINE
        msg += f'\n{result.selection_text}'
    msg += '\n' + _one_line(_task_text(layout))
    if result.skipped:
        msg += f'\nskipped {_count(len(result.skipped), "bag")}:' + _bag_lines(result.skipped)
    incomplete = [d.name for d in demos if d.state != 'complete']
    if incomplete:
        msg += f'\nused recovered messages of {", ".join(incomplete)}'
    if result.ignored:
        msg += (f'\nignored {len(result.ignored)} non-bag '
                f'{_plural(len(result.ignored), "entry", "entries")}: '
                + ', '.join(n for n, _ in result.ignored))
    topics = _ignored_topics(demos)
    if topics:
        msg += (f'\nignored {_count(len(topics), "topic")} whose messages cannot be decoded '
                '(not needed):' + _bag_lines(topics))
    return msg


# ------------------------------------------------------------------------------- fold-in
def fold_in_bag(config: TrainingConfig, *, log: Callable[[str], None] | None = None
                ) -> TrainingResult:
    """Add the demonstration of ``config.fold_in_bag`` to the model of ``output_path``
    without training it again (:func:`tp_gmm_core.incremental.fold_in`: EM continued from it
    on the bags it was trained on, read again, and the new one), and write it there
    atomically; the result's ``message`` says how the model changed.

    Raises
    ------
    TrainingError
        No model file or bag, a bag already in the model, one of its bags gone, data the
        model cannot take; nothing is written then.
    """
    started = time.monotonic()
    say = log or (lambda text: None)
    root, _, out_path = _resolve_paths(config)
    model = _served_model(out_path, root)
    meta = dict(getattr(model, 'training_metadata_', {}) or {})
    if not config.fold_in_bag.strip():
        raise TrainingError('set fold_in_bag to the bag to add')
    try:
        bag = resolve_under_root(config.fold_in_bag, root, what='fold_in_bag')
    except ValueError as exc:
        raise TrainingError(str(exc)) from None
    name = display_path(bag, root)
    if name in meta.get('bags', []):
        raise TrainingError(f'{name} is already one of the model\'s demonstrations')
    old = _model_demonstrations(meta, config, root)
    new = _usable_demonstrations([bag], config.replace(min_demonstrations=1), root, name, say)[0]
    try:
        result = fold_in(model, build_dataset(old), build_dataset(new))
    except ValueError as exc:
        raise TrainingError(f'{name} cannot be folded in: {exc}') from None
    demos = [*old, *new]
    lengths = build_dataset(demos)[3]
    bag_dir = root / str(meta.get('bag_dir', config.bag_dir))
    training = _training_metadata(config, demos, [], lengths, bag_dir, root)
    data = _write_model(result.model, out_path, root, training)
    n = int(np.sum(lengths))
    out = TrainingResult(model=result.model, model_type=model.model_type, path=out_path,
                         display_path=display_path(out_path, root),
                         n_components=int(result.model.dims[0]),
                         log_likelihood=result.log_likelihood_after, n_demonstrations=len(demos),
                         n_datapoints=n, bags=[d.name for d in demos], skipped=[], ignored=[],
                         selection=None, seconds=time.monotonic() - started, model_bytes=data)
    out.message = _fold_answer(result, name, out, config.layout)
    return out


def _served_model(path: Path, root: Path) -> Any:
    if not path.exists():
        raise TrainingError(f'no model at {display_path(path, root)} to fold a bag into: '
                            'call ~/train first')
    try:
        return model_io.load_model(model_io.read_model_file(path))
    except (OSError, ValueError) as exc:
        raise TrainingError(f'the model {display_path(path, root)} cannot be read: '
                            f'{exc}') from None


def _model_demonstrations(meta: dict[str, Any], config: TrainingConfig, root: Path
                          ) -> list[RecordedDemo]:
    """The model's own demonstrations, read again from the bags its header names."""
    names = list(meta.get('bags', []))
    if not names:
        raise TrainingError('the model does not say which bags it was trained on (trained '
                            'elsewhere?): train it again with ~/train')
    paths = [root / n for n in names]
    demoset = load_demonstrations(paths, config, name=lambda p: display_path(p, root))
    if demoset.rejected:
        label, reason = demoset.rejected[0]
        raise TrainingError(f'a bag of the model cannot be read again ({label}: {reason}): '
                            'train again with ~/train')
    return list(demoset.demos)


def _fold_answer(result: FoldIn, name: str, out: TrainingResult, layout: TaskLayout
                 ) -> str:
    return (f'folded {name} into {out.model_type} K={out.n_components}: '
            f'{result.summary([f.name for f in layout.frames])}; '
            f'{out.n_demonstrations} demonstrations, '
            f'{out.n_datapoints} datapoints; model written to {out.display_path}')
