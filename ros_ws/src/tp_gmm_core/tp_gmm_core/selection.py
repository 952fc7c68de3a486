"""Choosing the number of components K: by cross-validation or by BIC.

Two criteria:

* ``'cv'`` (default): cross-validation over demonstrations. For every candidate K and every
  fold, a model is fitted on the demonstrations outside the fold and reproduces each
  demonstration of the fold in its own frames, starting where it started (its position,
  and its orientation for a pose model), in the retrieval that will serve it; the score of
  that demonstration is the RMSE of the reproduction against it (below). The K with the
  lowest mean score over the demonstrations is kept (``cv_rule='best'``, the default).
  ``cv_rule='one-se'`` keeps the smallest K whose mean lies within one standard error of
  the best (the one-standard-error rule: a simpler model that is not measurably worse on the
  held-out demonstrations); with noisy demonstrations the standard error is large, the rule
  picks too few components, and the reproductions in new situations roll too little
  (``make bench-paper`` measures both rules, see the README). This measures what users
  need, the movement in a situation the model has not seen, and works for every model type.
* ``'bic'``: the Bayesian information criterion of a fit on all the data (models with
  ``'bic'`` in their capabilities: TP-GMM, ``K - 1 + K P (D + D (D + 1) / 2)`` free
  parameters, and the pose model). It measures how well the model explains the datapoints,
  not how it reproduces in new situations: on the dough task it picks K larger than
  cross-validation does, with worse reproductions far from the demonstrations (``make
  bench-paper``). And it depends on how densely the demonstrations are resampled (the
  log-likelihood grows with the number of datapoints N, the penalty with log N): on the
  three-frame place task it chose K = 9, 10 and 19 at 100 points per demonstration, 20 Hz
  and 50 Hz, where the cross-validation scores at every K agreed within 1 mm (``make
  bench-selection``).

**The score.** Position models: the RMSE (m) of the reproduced positions over the
held-out demonstration's samples. Pose models (``'poses'`` in the capabilities): the RMS,
over the samples, of ``sqrt(|dp|^2 + (L theta)^2)``, ``dp`` the position error and
``theta`` the rotation angle (rad) between the reproduced and the demonstrated
orientation, ``L = orientation_scale`` (default :data:`DEFAULT_ORIENTATION_SCALE`, 0.1 m
per rad). A rotation by ``theta`` moves a point at ``L`` from the tool point by about
``L theta``, so the score is the RMS displacement (m) of the points of a tool or a held
object of size ``L`` (a gripper's fingers, a cup), the left-invariant distance on SE(3)
with length scale ``L``: position and orientation count alike where they displace such a
point alike (1 deg = 1.7 mm). Both parts are reported too (the position RMSE in m, the
orientation RMSE in rad). Being means over the samples, the scores do not depend on the
resampling rate: a demonstration resampled twice as densely has the same time-averaged
error.

**Folds** (``cv_folds``): leave-one-demonstration-out (``None`` or 0; M folds), or k folds
of consecutive demonstrations (k >= 2; ``k >= M`` is leave-one-out). Consecutive, not
shuffled: demonstrations recorded one situation after the next leave out a region of
situations together, which the other folds must then extrapolate to, as the model must in
new situations. The default ``'auto'`` is leave-one-out up to :data:`LEAVE_ONE_OUT_MAX` (10)
demonstrations and :data:`AUTO_FOLDS` (5) folds above: leave-one-out costs M fits of M - 1
demonstrations per K, its cost growing with M^2 (position TP-GMM, dough task, one core: 4 /
8 / 16 / 32 demonstrations in 1.7 / 9.9 / 32.5 / 135 s), 5 folds cost 5 fits of 0.8 M
(``make bench-selection`` measures both). Each demonstration is held out exactly once, so
the scores are always per demonstration and comparable between fold settings.

**Parallel fits** (``n_jobs``, as scikit-learn): the (K, fold) fits are
:func:`joblib.Parallel` tasks, ``n_jobs`` of them at once (None: 1, unless inside a
:func:`joblib.parallel_config` context; -1: every core), on joblib's backend of the moment:
worker processes by default, a Dask or Ray cluster with ``with
joblib.parallel_config(backend='dask'): select_n_components(...)``. The estimator and the
data are sent to the workers (so ``estimator`` must be picklable by cloudpickle: a lambda or
a module-level class is). Candidates are scanned in batches of ``ceil(n_jobs / n_folds)`` K
(at least one); results are taken in K order, the early stop (``patience``) applies to them
as it does one K at a time and K fitted past it are dropped, so the scores and the choice do
not depend on ``n_jobs`` or the backend (tests). ``progress`` gets its line after each K,
in order. **Cancelling**: ``poll()`` is called in this process after every finished fit
(and ``progress`` after every K); an exception either raises stops the selection, the fits
not yet done are cancelled by joblib (worker processes that are mid-fit are stopped), and it
propagates. With ``n_jobs=1`` and the default backend the fits run in this process, so an
estimator whose fit polls a stop flag (the trainer's) stops inside EM too.

A K whose fit empties a component on some fold (:class:`~tp_gmm_core.EmptyComponentError`)
is skipped and scored ``inf``.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validation import check_choice, check_lengths, check_number, check_positive_int
from .exceptions import EmptyComponentError
from .quaternion import angle_between
from .retrieval import RobotState
from .tpgmm import TPGMM

__all__ = ['AUTO_FOLDS', 'CRITERIA', 'CVScores', 'CV_RULES', 'DEFAULT_CANDIDATES',
           'DEFAULT_CRITERION', 'DEFAULT_CV_FOLDS', 'DEFAULT_CV_RULE',
           'DEFAULT_ORIENTATION_SCALE', 'DEFAULT_PATIENCE', 'LEAVE_ONE_OUT_MAX', 'Selection',
           'cross_validate', 'cv_scheme', 'cv_splits', 'n_folds', 'select_n_components']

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
DEFAULT_CV_FOLDS = 'auto'
"""Leave-one-out up to :data:`LEAVE_ONE_OUT_MAX` demonstrations, :data:`AUTO_FOLDS` folds
above (module notes)."""
LEAVE_ONE_OUT_MAX = 10
"""Most demonstrations ``cv_folds='auto'`` leaves out one at a time."""
AUTO_FOLDS = 5
"""Folds of ``cv_folds='auto'`` above :data:`LEAVE_ONE_OUT_MAX` demonstrations (scikit-learn's
default number of folds)."""
DEFAULT_ORIENTATION_SCALE = 0.1
"""``L`` (m per rad) of a pose model's score: an orientation error counts as the
displacement of a point 10 cm from the tool point (module notes)."""

Estimator = Callable[..., Any]
Progress = Callable[[str], None]
Poll = Callable[[], None]
CVFolds = int | Literal['auto'] | None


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
        K -> mean CV score (m, lower is better; see the module notes) or BIC; ``inf`` for a
        K that could not be fitted.
    standard_errors : dict
        K -> standard error of the mean CV score over the demonstrations (``'cv'`` only).
    rule : str
        How K was chosen from the scores.
    skipped : dict
        K -> why it could not be fitted.
    position_scores, orientation_scores : dict
        A pose model's CV: K -> mean position RMSE (m) and mean orientation RMSE (rad) over
        the demonstrations, the two parts of its scores (empty otherwise).
    orientation_scale : float or None
        ``L`` (m per rad) of a pose model's scores.
    cv_scheme : str
        ``'leave-one-out'`` or ``'k-fold'`` with k the number (``''`` for BIC).
    n_folds : int
        Folds of the cross-validation (0 for BIC).
    """

    criterion: str
    n_components: int
    scores: dict[int, float]
    standard_errors: dict[int, float] = field(default_factory=dict)
    rule: str = ''
    skipped: dict[int, str] = field(default_factory=dict)
    position_scores: dict[int, float] = field(default_factory=dict)
    orientation_scores: dict[int, float] = field(default_factory=dict)
    orientation_scale: float | None = None
    cv_scheme: str = ''
    n_folds: int = 0

    def to_json(self) -> dict[str, Any]:
        """JSON values only (``inf`` as None), for a model file header."""
        def clean(d: Mapping[int, float]) -> dict[str, float | None]:
            return {str(k): (float(v) if np.isfinite(v) else None) for k, v in d.items()}
        out = {'criterion': self.criterion, 'n_components': int(self.n_components),
               'scores': clean(self.scores), 'standard_errors': clean(self.standard_errors),
               'rule': self.rule, 'skipped': {str(k): v for k, v in self.skipped.items()}}
        if self.criterion == 'cv':
            out.update(cv_scheme=self.cv_scheme, n_folds=int(self.n_folds))
        if self.orientation_scale is not None:
            out.update(position_scores=clean(self.position_scores),
                       orientation_scores=clean(self.orientation_scores),
                       orientation_scale=float(self.orientation_scale))
        return out


def _candidates(candidates: Iterable[int], n: int) -> list[int]:
    try:
        ks = sorted({int(k) for k in candidates})
    except (TypeError, ValueError):
        raise ValueError(f'candidates must be integers, got {candidates!r}') from None
    ks = [k for k in ks if 1 <= k <= n]
    if not ks:
        raise ValueError(f'no candidate K between 1 and the {n} datapoints; give candidates=...')
    return ks


# ------------------------------------------------------------------- folds
def n_folds(cv_folds: CVFolds, n_demonstrations: int) -> int:
    """The number of folds ``cv_folds`` gives for ``n_demonstrations`` (module notes).

    Raises
    ------
    ValueError
        Fewer than 2 demonstrations, or ``cv_folds`` neither None, 0, ``'auto'`` nor an
        integer >= 2.
    """
    m = int(n_demonstrations)
    if m < 2:
        raise ValueError('cross-validation needs at least 2 demonstrations; record more or use '
                         "criterion='bic'")
    if cv_folds == 'auto':
        return m if m <= LEAVE_ONE_OUT_MAX else AUTO_FOLDS
    if cv_folds is None or (isinstance(cv_folds, (int, np.integer))
                            and not isinstance(cv_folds, bool) and cv_folds == 0):
        return m
    if isinstance(cv_folds, bool) or not isinstance(cv_folds, (int, np.integer)) \
            or cv_folds < 2:
        raise ValueError("cv_folds must be None or 0 (leave-one-out), 'auto' or an integer "
                         f'>= 2 (folds of consecutive demonstrations), got {cv_folds!r}')
    return min(int(cv_folds), m)


def cv_scheme(folds: int, n_demonstrations: int) -> str:
    """``'leave-one-out'`` when every fold holds one demonstration, else ``'<k>-fold'``."""
    return 'leave-one-out' if folds >= n_demonstrations else f'{folds}-fold'


def cv_splits(n_demonstrations: int, cv_folds: CVFolds = DEFAULT_CV_FOLDS,
              ) -> list[NDArray[np.intp]]:
    """The demonstrations held out by each fold: consecutive indices, sizes within one.

    Parameters
    ----------
    n_demonstrations : int
        M >= 2.
    cv_folds : None, 0, 'auto' or int >= 2
        See :func:`n_folds`.

    Returns
    -------
    list of ndarray of int
        One array per fold; together they are ``0 .. M-1``, each index once.
    """
    k = n_folds(cv_folds, n_demonstrations)
    return [np.asarray(f, dtype=np.intp) for f in np.array_split(np.arange(n_demonstrations), k)]


# ------------------------------------------------------------ one fold's fit
class _FoldData(NamedTuple):
    """What every fit of a cross-validation shares: the trailing arguments of
    :func:`_fold_errors`, each its own argument so that joblib's backends send the arrays
    once per batch (loky memory-maps them, Dask scatters them) rather than with every task."""

    X: NDArray[np.float64]
    A: NDArray[np.float64]
    b: NDArray[np.float64]
    lengths: NDArray[np.int64]
    retrieval: str | None
    retrieval_options: Mapping[str, Any]


def _fold_errors(build: Estimator, args: tuple, held: NDArray[np.intp], *shared: Any,
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None] | str:
    """Fit ``build(*args)`` without the demonstrations ``held`` and reproduce each of them
    (``shared``: the fields of :class:`_FoldData`).

    Returns the mean squared position error (m^2) and, for a pose model, the mean squared
    orientation angle (rad^2) over each held-out demonstration's samples, each (h,); or the
    reason the fit failed (a component emptied), so that one fold does not abort the others.
    """
    data = _FoldData(*shared)
    lengths = data.lengths
    bounds = np.concatenate(([0], np.cumsum(lengths)))
    out_of_fold = np.ones(lengths.shape[0], dtype=bool)
    out_of_fold[held] = False
    rows = np.repeat(out_of_fold, lengths)
    try:
        model = build(*args).fit(data.X[rows], data.A[rows], data.b[rows],
                                 lengths=lengths[out_of_fold])
    except EmptyComponentError as exc:
        return str(exc)
    retriever = model.retriever(data.retrieval, **data.retrieval_options)
    pose = 'poses' in model.capabilities
    d = model.frame_dims - 1                # positions follow time in the frames' dimensions
    pos_sq = np.empty(held.shape[0])
    rot_sq = np.empty(held.shape[0]) if pose else None
    for i, m in enumerate(held):
        rows_m = slice(bounds[m], bounds[m + 1])
        X_m = data.X[rows_m]
        p, q = X_m[:, 1:1 + d], X_m[:, 1 + d:1 + d + 4]
        start = RobotState(p[0], orientation=q[0] if pose else None)
        traj = retriever.path(X_m[:, 0], data.A[rows_m], data.b[rows_m], start=start)
        pos_sq[i] = np.mean(np.sum((traj.positions - p) ** 2, axis=1))
        if rot_sq is not None:
            rot_sq[i] = np.mean(angle_between(traj.orientations, q) ** 2)
    return pos_sq, rot_sq


@dataclass(frozen=True)
class CVScores:
    """The cross-validation errors of one estimator, one entry per demonstration.

    Attributes
    ----------
    scores : ndarray, shape (M,)
        Each demonstration's score (m) when held out: the position RMSE, or for a pose model
        the RMS of ``sqrt(|dp|^2 + (L theta)^2)`` (module notes).
    position : ndarray, shape (M,)
        Position RMSE (m).
    orientation : ndarray, shape (M,) or None
        Orientation RMSE (rad, rotation angle); None for a position model.
    folds : tuple of ndarray of int
        The demonstrations each fold held out (:func:`cv_splits`).
    orientation_scale : float
        ``L`` (m per rad).
    """

    scores: NDArray[np.float64]
    position: NDArray[np.float64]
    orientation: NDArray[np.float64] | None
    folds: tuple[NDArray[np.intp], ...]
    orientation_scale: float

    @property
    def mean(self) -> float:
        """Mean score over the demonstrations (m)."""
        return float(self.scores.mean())

    @property
    def standard_error(self) -> float:
        """Standard error of :attr:`mean` over the demonstrations (m)."""
        return float(self.scores.std(ddof=1) / np.sqrt(self.scores.size))

    @property
    def scheme(self) -> str:
        """``'leave-one-out'`` or ``'<k>-fold'``."""
        return cv_scheme(len(self.folds), self.scores.size)

    @classmethod
    def from_folds(cls, results: Sequence[Any], folds: Sequence[NDArray[np.intp]],
                   scale: float) -> CVScores | str:
        """Per-demonstration scores from :func:`_fold_errors` of every fold (or the first
        failure's reason)."""
        for r in results:
            if isinstance(r, str):
                return r
        m = sum(f.shape[0] for f in folds)
        pos_sq = np.empty(m)
        pose = results[0][1] is not None
        rot_sq = np.empty(m) if pose else None
        for (p, r), held in zip(results, folds):
            pos_sq[held] = p
            if rot_sq is not None:
                rot_sq[held] = r
        scores = np.sqrt(pos_sq if rot_sq is None else pos_sq + scale ** 2 * rot_sq)
        return cls(scores, np.sqrt(pos_sq), None if rot_sq is None else np.sqrt(rot_sq),
                   tuple(folds), float(scale))


def _run(tasks: list[Any], n_jobs: int | None, poll: Poll | None) -> list[Any]:
    """Results of joblib ``tasks`` in order, ``poll()`` after each; an exception it raises
    closes joblib's generator, which cancels the tasks not yet done."""
    import joblib

    results = []
    outputs = joblib.Parallel(n_jobs=n_jobs, return_as='generator')(tasks)
    try:
        for result in outputs:
            results.append(result)
            if poll is not None:
                poll()
    except BaseException:
        with warnings.catch_warnings():     # joblib's advice for a cancel we asked for
            warnings.filterwarnings('ignore', '.*tasks which were still being processed',
                                    UserWarning)
            outputs.close()
        raise
    return results


def _check_cv_options(n: int, cv_folds: CVFolds, orientation_scale: float,
                      ) -> tuple[list[NDArray[np.intp]], float]:
    return cv_splits(n, cv_folds), check_number(orientation_scale, 'orientation_scale')


def cross_validate(estimator: Estimator, X: NDArray[np.float64], A: NDArray[np.float64],
                   b: NDArray[np.float64], lengths: NDArray[np.int64], *,
                   retrieval: str | None = None,
                   retrieval_options: Mapping[str, Any] | None = None,
                   cv_folds: CVFolds = DEFAULT_CV_FOLDS,
                   orientation_scale: float = DEFAULT_ORIENTATION_SCALE,
                   n_jobs: int | None = None, poll: Poll | None = None) -> CVScores:
    """Cross-validation errors of ``estimator()``, one per demonstration (module notes).

    Parameters
    ----------
    estimator : callable
        ``estimator()`` returns an unfitted model (e.g. ``lambda: TPGMM(8)``); picklable
        (cloudpickle) when the fits run in other processes.
    X, A, b : ndarray
        Datapoints (N, D) and per-datapoint frames (N, P, n, n), (N, P, n).
    lengths : ndarray of int, shape (M,)
        Demonstration lengths, M >= 2.
    retrieval : str, optional
        The retrieval method each held-out demonstration is reproduced with
        (``model.retriever(retrieval, **retrieval_options)``; default the model's), from its
        own first sample (position, and orientation for a pose model) at its own times and
        frames.
    retrieval_options : mapping, optional
        Keywords of that retriever.
    cv_folds : None, 0, 'auto' or int >= 2
        Leave-one-out (None, 0), k folds of consecutive demonstrations, or ``'auto'``
        (default: leave-one-out up to 10 demonstrations, 5 folds above).
    orientation_scale : float
        ``L`` (m per rad) of a pose model's score.
    n_jobs : int, optional
        Fits at once (joblib; None: 1 unless in a :func:`joblib.parallel_config` context).
    poll : callable, optional
        Called after every fit; an exception it raises cancels the rest and propagates.

    Returns
    -------
    CVScores

    Raises
    ------
    EmptyComponentError
        If a fold's fit empties a component.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    folds, scale = _check_cv_options(lengths.shape[0], cv_folds, orientation_scale)
    from joblib import delayed

    data = _FoldData(X, A, b, lengths, retrieval, dict(retrieval_options or {}))
    results = _run([delayed(_fold_errors)(estimator, (), f, *data) for f in folds], n_jobs, poll)
    scores = CVScores.from_folds(results, folds, scale)
    if isinstance(scores, str):
        raise EmptyComponentError(scores)
    return scores


# ------------------------------------------------------------------ the scan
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
