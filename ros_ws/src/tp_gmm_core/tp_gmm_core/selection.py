"""Choosing the number of components K: by cross-validation or by BIC.

Two criteria:

* ``'cv'`` (default): leave-one-demonstration-out cross-validation. For every candidate K and
  every demonstration, the model is fitted on the other M - 1 demonstrations and reproduces
  the left-out one in its own frames, starting where it started; the score is the RMSE of
  that reproduction against the demonstration. The K with the lowest mean score is kept
  (``cv_rule='best'``, the default). ``cv_rule='one-se'`` keeps the smallest K whose mean
  lies within one standard error of the best (the one-standard-error rule: a simpler model
  that is not measurably worse on the held-out demonstrations); with noisy demonstrations
  the standard error is large, the rule picks too few components, and the reproductions in
  new situations roll too little (``make bench-paper`` measures both rules, see the README).
  This measures what users need, the movement in a situation the model has not seen, and
  works for every model type.
* ``'bic'``: the Bayesian information criterion of a fit on all the data (TP-GMM only:
  ``K - 1 + K P (D + D (D + 1) / 2)`` free parameters). It measures how well the model
  explains the datapoints, not how it reproduces in new situations: on the dough task it
  picks K larger than cross-validation does, with worse reproductions far from the
  demonstrations (measured by ``make bench-paper``, see the README).

A K whose fit empties a component (:class:`~tp_gmm_core.EmptyComponentError`) is skipped and
scored ``inf``.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validation import check_choice, check_lengths, check_positive_int
from .exceptions import EmptyComponentError
from .metrics import rmse
from .retrieval import RobotState
from .tpgmm import TPGMM

__all__ = ['CRITERIA', 'CV_RULES', 'DEFAULT_CANDIDATES', 'DEFAULT_CRITERION', 'DEFAULT_CV_RULE',
           'DEFAULT_PATIENCE', 'Selection', 'cross_validate', 'select_n_components']

CRITERIA = ('cv', 'bic')
DEFAULT_CRITERION = 'cv'
"""Chosen by measurement on the dough task family (``make bench-paper``; README)."""
CV_RULES = ('best', 'one-se')
DEFAULT_CV_RULE = 'best'
"""Measured on the dough task family (``make bench-paper``): the one-standard-error rule rolled
far less in the worst new situations, most with noisy demonstrations (README)."""
DEFAULT_CANDIDATES = tuple(range(2, 21))
"""K = 2 ... 20: a movement of several strokes needs two components or more per stroke."""
DEFAULT_PATIENCE = 4
"""Cross-validation stops after 4 candidates in a row without a better mean score."""

Estimator = Callable[[int], Any]
Progress = Callable[[str], None]


def _report(progress: Progress | None, line: str) -> None:
    if progress is not None:
        progress(line)


@dataclass
class Selection:
    """What a selection measured, stored with the chosen model (``model.selection_``).

    Attributes
    ----------
    criterion : str
        ``'cv'`` or ``'bic'``.
    n_components : int
        The chosen K.
    scores : dict
        K -> mean CV RMSE (m, lower is better) or BIC; ``inf`` for a K that could not be fitted.
    standard_errors : dict
        K -> standard error of the mean CV RMSE over the folds (``'cv'`` only).
    rule : str
        How K was chosen from the scores.
    skipped : dict
        K -> why it could not be fitted.
    """

    criterion: str
    n_components: int
    scores: dict[int, float]
    standard_errors: dict[int, float] = field(default_factory=dict)
    rule: str = ''
    skipped: dict[int, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """JSON values only (``inf`` as None), for a model file header."""
        def clean(d: Mapping[int, float]) -> dict[str, float | None]:
            return {str(k): (float(v) if np.isfinite(v) else None) for k, v in d.items()}
        return {'criterion': self.criterion, 'n_components': int(self.n_components),
                'scores': clean(self.scores), 'standard_errors': clean(self.standard_errors),
                'rule': self.rule, 'skipped': {str(k): v for k, v in self.skipped.items()}}


def _candidates(candidates: Iterable[int], n: int) -> list[int]:
    try:
        ks = sorted({int(k) for k in candidates})
    except (TypeError, ValueError):
        raise ValueError(f'candidates must be integers, got {candidates!r}') from None
    ks = [k for k in ks if 1 <= k <= n]
    if not ks:
        raise ValueError(f'no candidate K between 1 and the {n} datapoints; give candidates=...')
    return ks


def cross_validate(estimator: Estimator, X: NDArray[np.float64], A: NDArray[np.float64],
                   b: NDArray[np.float64], lengths: NDArray[np.int64], *,
                   retrieval: str | None = None,
                   retrieval_options: Mapping[str, Any] | None = None) -> NDArray[np.float64]:
    """Leave-one-demonstration-out RMSE (m) of ``estimator()`` for each demonstration, shape (M,).

    Parameters
    ----------
    estimator : callable
        ``estimator()`` returns an unfitted model (e.g. ``lambda: TPGMM(8)``).
    X, A, b : ndarray
        Datapoints (N, D) and per-datapoint frames (N, P, D, D), (N, P, D).
    lengths : ndarray of int, shape (M,)
        Demonstration lengths, M >= 2.
    retrieval : str, optional
        The retrieval method each left-out demonstration is reproduced with
        (``model.retriever(retrieval, **retrieval_options)``; default the model's), from its
        own first position (the start) at its own times and frames.
    retrieval_options : mapping, optional
        Keywords of that retriever.

    Raises
    ------
    EmptyComponentError
        If a fold's fit empties a component.
    """
    if lengths.shape[0] < 2:
        raise ValueError('cross-validation needs at least 2 demonstrations; record more or use '
                         "criterion='bic'")
    bounds = np.concatenate(([0], np.cumsum(lengths)))
    errors = np.empty(lengths.shape[0])
    options = dict(retrieval_options or {})
    for m in range(lengths.shape[0]):
        held = slice(bounds[m], bounds[m + 1])
        keep = np.r_[0:bounds[m], bounds[m + 1]:bounds[-1]]
        model = estimator().fit(X[keep], A[keep], b[keep], lengths=np.delete(lengths, m))
        d = X.shape[1] - 1
        retriever = model.retriever(retrieval, **options)
        traj = retriever.path(X[held, 0], A[held], b[held],
                              start=RobotState(X[bounds[m], 1:1 + d]))
        errors[m] = rmse(traj.positions, X[held, 1:1 + d])
    return errors


def _fit_or_skip(estimator: Estimator, k: int, X, A, b, lengths, skipped: dict[int, str]) -> Any:
    try:
        return estimator(k).fit(X, A, b, lengths=lengths)
    except EmptyComponentError as exc:
        skipped[k] = str(exc)
        return None


def _select_by_cv(estimator: Estimator, ks: list[int], X, A, b, lengths,
                  retrieval: str | None, retrieval_options: Mapping[str, Any] | None,
                  patience: int | None,
                  cv_rule: str, progress: Progress | None) -> Selection:
    scores: dict[int, float] = {}
    ses: dict[int, float] = {}
    skipped: dict[int, str] = {}
    since_best = 0
    for k in ks:
        if patience is not None and since_best >= patience:
            break                      # no better mean for `patience` candidates in a row
        since_best += 1
        try:
            err = cross_validate(lambda k=k: estimator(k), X, A, b, lengths,
                                 retrieval=retrieval, retrieval_options=retrieval_options)
        except EmptyComponentError as exc:
            scores[k], ses[k], skipped[k] = np.inf, np.inf, str(exc)
            _report(progress, f'K={k}: skipped ({exc})')
            continue
        scores[k] = float(err.mean())
        ses[k] = float(err.std(ddof=1) / np.sqrt(err.size))
        _report(progress, f'K={k}: leave-one-out RMSE {scores[k]:.4f} +- {ses[k]:.4f} m '
                          f'({err.size} folds)')
        if scores[k] <= min(scores.values()):
            since_best = 0
    finite = [k for k in scores if np.isfinite(scores[k])]
    if not finite:
        raise ValueError('no candidate K could be fitted on every fold: '
                         + '; '.join(f'K={k}: {why}' for k, why in skipped.items()))
    best = min(finite, key=lambda k: scores[k])
    if cv_rule == 'one-se':
        chosen = min(k for k in finite if scores[k] <= scores[best] + ses[best])
        rule = (f'smallest K within one standard error of the best mean leave-one-out RMSE '
                f'(best K={best}: {scores[best]:.4f} +- {ses[best]:.4f} m)')
    else:
        chosen, rule = best, 'lowest mean leave-one-out RMSE'
    if len(scores) < len(ks):
        rule += f'; stopped after K={max(scores)}: no better mean for {patience} candidates'

    return Selection('cv', chosen, scores, ses, rule, skipped)


def _select_by_bic(estimator: Estimator, ks: list[int], X, A, b, lengths,
                   progress: Progress | None) -> tuple[Selection, Any]:
    scores: dict[int, float] = {}
    skipped: dict[int, str] = {}
    best_model = None
    for k in ks:
        model = _fit_or_skip(estimator, k, X, A, b, lengths, skipped)
        if model is None:
            scores[k] = np.inf
            _report(progress, f'K={k}: skipped ({skipped[k]})')
            continue
        if 'bic' not in model.capabilities:
            raise ValueError("criterion='bic' needs a model with bic(); "
                             f"{type(model).__name__} has none: use criterion='cv'")
        scores[k] = model.bic(X, A, b)
        _report(progress, f'K={k}: BIC {scores[k]:.1f}')
        if best_model is None or scores[k] < scores[best_model.n_components]:
            best_model = model
    if best_model is None:
        raise ValueError('no candidate K could be fitted: '
                         + '; '.join(f'K={k}: {why}' for k, why in skipped.items()))
    sel = Selection('bic', int(best_model.n_components), scores, {}, 'lowest BIC', skipped)
    return sel, best_model


def select_n_components(X: ArrayLike, A: ArrayLike, b: ArrayLike, *,
                        lengths: ArrayLike | None = None,
                        candidates: Iterable[int] = DEFAULT_CANDIDATES,
                        criterion: Literal['cv', 'bic'] = DEFAULT_CRITERION,
                        estimator: Estimator | None = None,
                        retrieval: str | None = None,
                        retrieval_options: Mapping[str, Any] | None = None,
                        patience: int | None = DEFAULT_PATIENCE,
                        cv_rule: Literal['best', 'one-se'] = DEFAULT_CV_RULE,
                        progress: Progress | None = None,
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
        Leave-one-demonstration-out cross-validation (default) or BIC (see the module notes).
    estimator : callable, optional
        ``estimator(k)`` returns an unfitted model with K = k (default: ``TPGMM(k,
        **tpgmm_options)``); e.g. ``lambda k: MultiStreamGMR(k)`` to choose a baseline's K.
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
    progress : callable, optional
        ``progress(line)`` with one line of text after each K (its score); an exception it
        raises stops the selection and propagates (e.g. to cancel a training).
    **tpgmm_options
        Keyword options of :class:`TPGMM` (``reg_covar``, ``init``, ...) when no ``estimator``
        is given.

    Returns
    -------
    best : fitted model
        Fitted on all the data with the chosen K; ``best.selection_`` is the
        :class:`Selection` (written to the model file's header by ``save``).
    scores : dict
        K -> score of every K tried (mean CV RMSE in m, or BIC; ``inf`` where it failed).
    """
    check_choice(criterion, 'criterion', CRITERIA)
    check_choice(cv_rule, 'cv_rule', CV_RULES)
    if estimator is not None and tpgmm_options:
        raise ValueError('give model options either through estimator or as keywords, not both')
    make: Estimator = estimator if estimator is not None else (lambda k: TPGMM(k, **tpgmm_options))
    X_arr = np.asarray(X, dtype=np.float64)
    if X_arr.ndim != 2:
        raise ValueError(f'X must have 2 dimensions, got shape {X_arr.shape}')
    n = X_arr.shape[0]
    ks = _candidates(candidates, n)
    lengths_arr = check_lengths(lengths, n)
    A_arr, b_arr = _per_datapoint(A, b, n)
    if criterion == 'bic':
        sel, best = _select_by_bic(make, ks, X_arr, A_arr, b_arr, lengths_arr, progress)
    else:
        if patience is not None:
            check_positive_int(patience, 'patience')
        sel = _select_by_cv(make, ks, X_arr, A_arr, b_arr, lengths_arr,
                            retrieval, retrieval_options, patience, cv_rule, progress)
        _report(progress, f'chose K={sel.n_components}: {sel.rule}')
        best = make(sel.n_components).fit(X_arr, A_arr, b_arr, lengths=lengths_arr)
    best.selection_ = sel
    return best, dict(sel.scores)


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
