"""Fitting one model of the configured type: a fixed K, or K chosen by the configured criterion."""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tp_gmm_core import (
    TPGMM,
    PoseTPGMM,
    select_n_components,
)
from tp_gmm_core.selection import (
    DEFAULT_PATIENCE,
    Selection,
)

from .config import Progress, TrainingCancelled, TrainingConfig, TrainingError

__all__ = [
    'check_orientation',
    'check_selection',
    'fit_model',
    'selection_summary',
]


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
