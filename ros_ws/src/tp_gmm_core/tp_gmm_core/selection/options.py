"""The choices of model selection (criteria, rules, candidates, folds) and its result,
:class:`Selection`."""
from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

__all__ = [
    'AUTO_FOLDS',
    'CRITERIA',
    'CV_RULES',
    'CVFolds',
    'DEFAULT_CANDIDATES',
    'DEFAULT_CRITERION',
    'DEFAULT_CV_FOLDS',
    'DEFAULT_CV_RULE',
    'DEFAULT_ORIENTATION_SCALE',
    'DEFAULT_PATIENCE',
    'Estimator',
    'LEAVE_ONE_OUT_MAX',
    'Poll',
    'Progress',
    'Selection',
]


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
