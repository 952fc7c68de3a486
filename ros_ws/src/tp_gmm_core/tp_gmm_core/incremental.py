"""A new demonstration folded into a fitted model without training it again from scratch.

:func:`fold_in` copies the served model and continues its EM (``warm_start``) on the old
datapoints and the new ones together: the old demonstrations keep the model where it was
(EM's objective is over all of them), the new one moves it where it disagrees. K is kept:
choosing K again is what a full retraining does. The answer (:class:`FoldIn`) says how the
model changed: its log-likelihood per datapoint on all the data and on the new
demonstration, before and after, and the largest change of a component's mean (position,
in the frame where it moved most; for pose models also the orientation).
"""
from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import quaternion as quat

__all__ = ['FOLD_IN_MAX_ITER', 'FoldIn', 'fold_in']

FOLD_IN_MAX_ITER = 5
"""EM iterations of a fold-in at most: the served model is near the optimum of the old and
new data together, and a few iterations take it there (``make bench-steering``: the held-out
score of a full retraining, at a fraction of its time)."""

Dataset = tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike]
"""``(X, A, b, lengths)`` of :meth:`fit`."""


@dataclass(frozen=True)
class FoldIn:
    """How a model changed by :func:`fold_in`.

    Attributes
    ----------
    model
        The refitted copy (the served model is not modified).
    log_likelihood_before, log_likelihood_after : float
        Mean log-likelihood per datapoint of all the data (old and new) under the served
        and the refitted model.
    new_before, new_after : float
        The same over the new demonstration's datapoints only.
    mean_shift : float
        The largest change (m) of a component's position mean in one frame's coordinates.
    component, frame : int
        Where it is.
    rotation_shift : float
        The largest change (rad) of a component's mean orientation (NaN for position models).
    n_iter : int
        EM iterations of the refit.
    seconds : float
        Wall time of the refit.
    """

    model: Any
    log_likelihood_before: float
    log_likelihood_after: float
    new_before: float
    new_after: float
    mean_shift: float
    component: int
    frame: int
    rotation_shift: float
    n_iter: int
    seconds: float

    def summary(self, frame_names: list[str] | None = None) -> str:
        """One line: the log-likelihoods before -> after and the largest change of a mean."""
        frame = frame_names[self.frame] if frame_names else f'frame {self.frame}'
        rotation = '' if math.isnan(self.rotation_shift) else \
            f', of an orientation {math.degrees(self.rotation_shift):.1f} deg'
        return (f'log-likelihood {self.log_likelihood_before:.4f} -> '
                f'{self.log_likelihood_after:.4f} per datapoint (the new demonstration: '
                f'{self.new_before:.3f} -> {self.new_after:.3f}); largest change of a component '
                f'mean {1e3 * self.mean_shift:.1f} mm (component {self.component}, {frame})'
                f'{rotation}; {self.n_iter} EM iterations in {self.seconds:.3f} s')


def fold_in(model: Any, old: Dataset, new: Dataset, *,
            max_iter: int | None = FOLD_IN_MAX_ITER,
            callback: Callable[[int, float], None] | None = None) -> FoldIn:
    """Continue ``model``'s EM on the ``old`` datapoints and the ``new`` ones.

    Parameters
    ----------
    model : fitted model with ``'warm_start'`` and ``'likelihood'`` in its capabilities
    old, new : tuple
        ``(X, A, b, lengths)`` of the demonstrations it was fitted on and of the new ones.
    max_iter : int or None
        EM iterations at most (default :data:`FOLD_IN_MAX_ITER`); None: the model's own
        ``max_iter`` (EM to its tolerance).
    callback : callable, optional
        ``callback(iteration, objective)`` of the refit (progress, a way to stop).

    Raises
    ------
    ValueError
        A model that cannot be warm-started, or data it cannot take (other K, P or D).
    """
    missing = {'warm_start', 'likelihood'} - set(model.capabilities)
    if missing:
        raise ValueError(f'{type(model).__name__} cannot fold in a demonstration (it lacks '
                         f"{', '.join(sorted(missing))}): train it again instead")
    if max_iter is not None and (isinstance(max_iter, bool) or not isinstance(max_iter, int)
                                 or max_iter < 1):
        raise ValueError(f'max_iter must be a positive integer or None, got {max_iter!r}')
    X_new, A_new, b_new, _ = (np.asarray(v) for v in new)
    X, A, b, lengths = (np.concatenate([np.asarray(o), np.asarray(n)])
                        for o, n in zip(old, new))
    before_new = float(model.score(X_new, A_new, b_new))
    refit = copy.deepcopy(model)
    refit.warm_start = True
    if max_iter is not None:
        refit.max_iter = max_iter
    started = time.perf_counter()
    kwargs = {} if callback is None else {'callback': callback}
    refit.fit(X, A, b, lengths=lengths, dim_names=list(model.dim_names_), **kwargs)
    seconds = time.perf_counter() - started
    # EM's first objective is the served model's log-likelihood on all the data (an E-step
    # saved); a model without the trace is scored.
    trace = getattr(refit, 'log_likelihood_trace_', None)
    before_all = float(trace[0]) if trace is not None and len(trace) else \
        float(model.score(X, A, b))
    refit.training_metadata_ = dict(getattr(model, 'training_metadata_', {}))
    refit.max_iter = model.max_iter          # the model's own setting for a later fit
    shift, component, frame, rotation = _mean_shift(model, refit)
    return FoldIn(refit, before_all, float(refit.score(X, A, b)), before_new,
                  float(refit.score(X_new, A_new, b_new)), shift, component, frame, rotation,
                  int(refit.n_iter_), seconds)


def _mean_shift(before: Any, after: Any) -> tuple[float, int, int, float]:
    """The largest position change (m) of a component mean over the frames, where (k, j), and
    the largest orientation change (rad; NaN without orientations)."""
    m0, m1 = np.asarray(before.means_), np.asarray(after.means_)
    d = int(before.frame_dims) - 1
    step = np.linalg.norm(m1[..., 1:1 + d] - m0[..., 1:1 + d], axis=-1)       # (K, P)
    k, j = np.unravel_index(int(np.argmax(step)), step.shape)
    rotation = float('nan')
    if 'poses' in before.capabilities:
        rotation = float(np.max(quat.angle_between(m0[..., 1 + d:], m1[..., 1 + d:])))
    return float(step[k, j]), int(k), int(j), rotation

