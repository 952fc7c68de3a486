"""The scan over K, by cross-validation or BIC: :func:`select_n_components`."""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import check_choice, check_lengths, check_positive_int
from ..exceptions import EmptyComponentError
from ..tpgmm import TPGMM
from .cv import CVScores, _check_cv_options, _fold_errors, _FoldData, _run
from .options import (
    CRITERIA,
    CV_RULES,
    DEFAULT_CANDIDATES,
    DEFAULT_CRITERION,
    DEFAULT_CV_FOLDS,
    DEFAULT_CV_RULE,
    DEFAULT_ORIENTATION_SCALE,
    DEFAULT_PATIENCE,
    CVFolds,
    Estimator,
    Poll,
    Progress,
    Selection,
    _candidates,
    _report,
)

__all__ = [
    'select_n_components',
]


@dataclass
class _Scan:
    """The scores of the K tried so far, in K order, and the early stop."""

    patience: int | None
    scores: dict[int, float] = field(default_factory=dict)
    ses: dict[int, float] = field(default_factory=dict)
    skipped: dict[int, str] = field(default_factory=dict)
    position: dict[int, float] = field(default_factory=dict)
    orientation: dict[int, float] = field(default_factory=dict)
    since_best: int = 0
    scheme: str = ''

    @property
    def stopped(self) -> bool:
        """No better mean for ``patience`` candidates in a row."""
        return self.patience is not None and self.since_best >= self.patience

    def add(self, k: int, cv: CVScores | str) -> str:
        """Record K's result; returns its progress line."""
        self.since_best += 1
        if isinstance(cv, str):
            self.scores[k], self.ses[k], self.skipped[k] = np.inf, np.inf, cv
            return f'K={k}: skipped ({cv})'
        self.scheme = cv.scheme
        self.scores[k], self.ses[k] = cv.mean, cv.standard_error
        if self.scores[k] <= min(self.scores.values()):
            self.since_best = 0
        head = f'K={k}: {cv.scheme} '
        score = f'RMSE {cv.mean:.4f} +- {cv.standard_error:.4f} m'
        if cv.orientation is None:
            return f'{head}{score} ({len(cv.folds)} folds)'
        self.position[k] = float(cv.position.mean())
        self.orientation[k] = float(cv.orientation.mean())
        return (f'{head}pose {score} (position {self.position[k]:.4f} m, orientation '
                f'{math.degrees(self.orientation[k]):.2f} deg; {len(cv.folds)} folds)')


def _batch_size(n_jobs: int | None, folds: int) -> int:
    """K per batch: enough (K, fold) fits to keep every worker busy, at least one K."""
    import joblib

    return max(1, -(-joblib.effective_n_jobs(n_jobs) // folds))


def _scan(estimator: Estimator, ks: list[int], data: _FoldData, folds: list[NDArray[np.intp]],
          scale: float, patience: int | None, n_jobs: int | None, progress: Progress | None,
          poll: Poll | None) -> _Scan:
    """Cross-validate the candidates in batches of K, in K order, until the early stop."""
    from joblib import delayed

    scan = _Scan(patience)
    per_batch = _batch_size(n_jobs, len(folds))
    for first in range(0, len(ks), per_batch):
        if scan.stopped:
            break
        batch = ks[first:first + per_batch]
        tasks = [delayed(_fold_errors)(estimator, (k,), f, *data) for k in batch for f in folds]
        results = _run(tasks, n_jobs, poll)
        for i, k in enumerate(batch):
            if scan.stopped:            # K fitted past the stop are dropped (same as n_jobs=1)
                break
            per_k = results[i * len(folds):(i + 1) * len(folds)]
            _report(progress, scan.add(k, CVScores.from_folds(per_k, folds, scale)))
    return scan


def _select_by_cv(scan: _Scan, ks: list[int], cv_rule: str, scale: float | None,
                  n_folds_: int) -> Selection:
    scores, ses, skipped = scan.scores, scan.ses, scan.skipped
    finite = [k for k in scores if np.isfinite(scores[k])]
    if not finite:
        raise ValueError('no candidate K could be fitted on every fold: '
                         + '; '.join(f'K={k}: {why}' for k, why in skipped.items()))
    best = min(finite, key=lambda k: scores[k])
    what = f'{scan.scheme} ' + ('RMSE' if scale is None else
                                f'pose RMSE (orientation at {scale:g} m/rad)')
    if cv_rule == 'one-se':
        chosen = min(k for k in finite if scores[k] <= scores[best] + ses[best])
        rule = (f'smallest K within one standard error of the best mean {what} '
                f'(best K={best}: {scores[best]:.4f} +- {ses[best]:.4f} m)')
    else:
        chosen, rule = best, f'lowest mean {what}'
    if len(scores) < len(ks):
        rule += f'; stopped after K={max(scores)}: no better mean for {scan.patience} candidates'
    return Selection('cv', chosen, scores, ses, rule, skipped, scan.position, scan.orientation,
                     scale, scan.scheme, n_folds_)


# ------------------------------------------------------------------------ BIC
def _bic_task(estimator: Estimator, k: int, X, A, b, lengths) -> tuple[Any, float] | str:
    """A fit on all the data and its BIC, or why it failed (a component emptied)."""
    try:
        model = estimator(k).fit(X, A, b, lengths=lengths)
    except EmptyComponentError as exc:
        return str(exc)
    if 'bic' not in model.capabilities:
        raise ValueError("criterion='bic' needs a model with bic(); "
                         f"{type(model).__name__} has none: use criterion='cv'")
    return model, model.bic(X, A, b)


def _select_by_bic(estimator: Estimator, ks: list[int], X, A, b, lengths, n_jobs: int | None,
                   progress: Progress | None, poll: Poll | None) -> tuple[Selection, Any]:
    from joblib import delayed

    scores: dict[int, float] = {}
    skipped: dict[int, str] = {}
    best_model = None
    per_batch = _batch_size(n_jobs, 1)
    for first in range(0, len(ks), per_batch):
        batch = ks[first:first + per_batch]
        results = _run([delayed(_bic_task)(estimator, k, X, A, b, lengths) for k in batch],
                       n_jobs, poll)
        for k, result in zip(batch, results):
            if isinstance(result, str):
                scores[k], skipped[k] = np.inf, result
                _report(progress, f'K={k}: skipped ({result})')
                continue
            model, scores[k] = result
            _report(progress, f'K={k}: BIC {scores[k]:.1f}')
            if best_model is None or scores[k] < scores[best_model.n_components]:
                best_model = model
    if best_model is None:
        raise ValueError('no candidate K could be fitted: '
                         + '; '.join(f'K={k}: {why}' for k, why in skipped.items()))
    sel = Selection('bic', int(best_model.n_components), scores, {}, 'lowest BIC', skipped)
    return sel, best_model


# ---------------------------------------------------------------------- entry
def select_n_components(X: ArrayLike, A: ArrayLike, b: ArrayLike, *,
                        lengths: ArrayLike | None = None,
                        candidates: Iterable[int] = DEFAULT_CANDIDATES,
                        criterion: Literal['cv', 'bic'] = DEFAULT_CRITERION,
                        estimator: Estimator | None = None,
                        retrieval: str | None = None,
                        retrieval_options: Mapping[str, Any] | None = None,
                        patience: int | None = DEFAULT_PATIENCE,
                        cv_rule: Literal['best', 'one-se'] = DEFAULT_CV_RULE,
                        cv_folds: CVFolds = DEFAULT_CV_FOLDS,
                        orientation_scale: float = DEFAULT_ORIENTATION_SCALE,
                        n_jobs: int | None = None,
                        progress: Progress | None = None,
                        poll: Poll | None = None,
                        **tpgmm_options: Any) -> tuple[Any, dict[int, float]]:
    """Fit a model for each K in ``candidates`` and keep the one the criterion prefers.

    Parameters
    ----------
    X, A, b, lengths
        As for :meth:`TPGMM.fit` (``lengths`` splits ``X`` into demonstrations; ``'cv'`` needs
        at least 2).
    candidates : iterable of int
        Numbers of components to try; those larger than the number of datapoints are skipped.
    criterion : {'cv', 'bic'}
        Cross-validation over demonstrations (default) or BIC (see the module notes).
    estimator : callable, optional
        ``estimator(k)`` returns an unfitted model with K = k (default: ``TPGMM(k,
        **tpgmm_options)``); e.g. ``lambda k: PoseTPGMM(k)`` or ``lambda k:
        MultiStreamGMR(k)``. Picklable (cloudpickle) when the fits run in other processes.
    retrieval : str, optional
        The retrieval method the cross-validation reproduces with (default: each model's
        default, the one the nodes serve): choose K for the retrieval the model will be
        served with.
    retrieval_options : mapping, optional
        Keywords of that retriever.
    patience : int or None
        ``'cv'`` only: stop trying larger K once this many candidates in a row (in increasing
        order) did not improve the best mean score (``None``: try every candidate). The score
        against K falls, then flattens or rises; this saves the fits past the minimum.
    cv_rule : {'best', 'one-se'}
        ``'cv'`` only: keep the K with the lowest mean score (default), or the smallest K
        within one standard error of it (see the module notes).
    cv_folds : None, 0, 'auto' or int >= 2
        ``'cv'`` only: leave-one-demonstration-out (None, 0), k folds of consecutive
        demonstrations, or ``'auto'`` (default: leave-one-out up to 10 demonstrations, 5
        folds above).
    orientation_scale : float
        ``'cv'`` of a pose model: ``L`` (m per rad), the weight of the orientation error in
        the score (module notes; default 0.1).
    n_jobs : int, optional
        Fits at once, through joblib (None: 1 unless in a :func:`joblib.parallel_config`
        context; -1: every core); the result does not depend on it (module notes).
    progress : callable, optional
        ``progress(line)`` with one line of text after each K (its score), in K order; an
        exception it raises stops the selection and propagates (e.g. to cancel a training).
    poll : callable, optional
        Called in this process after every fit; an exception it raises stops the selection
        (the fits not yet done are cancelled) and propagates.
    **tpgmm_options
        Keyword options of :class:`TPGMM` (``reg_covar``, ``init``, ...) when no ``estimator``
        is given.

    Returns
    -------
    best : fitted model
        Fitted on all the data with the chosen K (in this process); ``best.selection_`` is
        the :class:`Selection` (written to the model file's header by ``save``).
    scores : dict
        K -> score of every K tried (mean CV score in m, or BIC; ``inf`` where it failed).
    """
    check_choice(criterion, 'criterion', CRITERIA)
    check_choice(cv_rule, 'cv_rule', CV_RULES)
    if estimator is not None and tpgmm_options:
        raise ValueError('give model options either through estimator or as keywords, not both')
    make: Estimator = estimator if estimator is not None else _DefaultEstimator(tpgmm_options)
    X_arr = np.asarray(X, dtype=np.float64)
    if X_arr.ndim != 2:
        raise ValueError(f'X must have 2 dimensions, got shape {X_arr.shape}')
    n = X_arr.shape[0]
    ks = _candidates(candidates, n)
    lengths_arr = check_lengths(lengths, n)
    A_arr, b_arr = _per_datapoint(A, b, n)
    if criterion == 'bic':
        sel, best = _select_by_bic(make, ks, X_arr, A_arr, b_arr, lengths_arr, n_jobs,
                                   progress, poll)
    else:
        if patience is not None:
            check_positive_int(patience, 'patience')
        folds, scale = _check_cv_options(lengths_arr.shape[0], cv_folds, orientation_scale)
        data = _FoldData(X_arr, A_arr, b_arr, lengths_arr, retrieval,
                         dict(retrieval_options or {}))
        scan = _scan(make, ks, data, folds, scale, patience, n_jobs, progress, poll)
        sel = _select_by_cv(scan, ks, cv_rule, scale if scan.orientation else None, len(folds))
        _report(progress, f'chose K={sel.n_components}: {sel.rule}')
        best = make(sel.n_components).fit(X_arr, A_arr, b_arr, lengths=lengths_arr)
    best.selection_ = sel
    return best, dict(sel.scores)


@dataclass(frozen=True)
class _DefaultEstimator:
    """``TPGMM(k, **options)`` (a picklable estimator)."""

    options: Mapping[str, Any]

    def __call__(self, k: int) -> TPGMM:
        return TPGMM(k, **self.options)


def _per_datapoint(A: ArrayLike, b: ArrayLike,
                   n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Frames broadcast to one set per datapoint (so folds can slice them)."""
    A_arr = np.asarray(A, dtype=np.float64)
    b_arr = np.asarray(b, dtype=np.float64)
    if A_arr.ndim == 3:
        A_arr = np.broadcast_to(A_arr, (n, *A_arr.shape))
    if b_arr.ndim == 2:
        b_arr = np.broadcast_to(b_arr, (n, *b_arr.shape))
    return A_arr, b_arr
