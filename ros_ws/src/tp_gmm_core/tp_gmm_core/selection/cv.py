"""Cross-validation over demonstrations: the folds, one fold's fit, :func:`cross_validate`."""
from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._validation import check_number
from ..exceptions import EmptyComponentError
from ..quaternion import angle_between
from ..retrieval import RobotState
from .options import (
    AUTO_FOLDS,
    DEFAULT_CV_FOLDS,
    DEFAULT_ORIENTATION_SCALE,
    LEAVE_ONE_OUT_MAX,
    CVFolds,
    Estimator,
    Poll,
)

__all__ = [
    'cross_validate',
    'cv_scheme',
    'cv_splits',
    'CVScores',
    'n_folds',
]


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
