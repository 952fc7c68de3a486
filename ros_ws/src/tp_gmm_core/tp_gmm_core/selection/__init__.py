"""Choosing the number of components K: by cross-validation or by BIC.

By concern, each module importing only those before it: :mod:`.options`, :mod:`.cv`,
:mod:`.search`.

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

from .cv import CVScores, cross_validate, cv_scheme, cv_splits, n_folds
from .options import (
    AUTO_FOLDS,
    CRITERIA,
    CV_RULES,
    DEFAULT_CANDIDATES,
    DEFAULT_CRITERION,
    DEFAULT_CV_FOLDS,
    DEFAULT_CV_RULE,
    DEFAULT_ORIENTATION_SCALE,
    DEFAULT_PATIENCE,
    LEAVE_ONE_OUT_MAX,
    Selection,
)
from .search import select_n_components

__all__ = [
    'AUTO_FOLDS',
    'CRITERIA',
    'CVScores',
    'CV_RULES',
    'DEFAULT_CANDIDATES',
    'DEFAULT_CRITERION',
    'DEFAULT_CV_FOLDS',
    'DEFAULT_CV_RULE',
    'DEFAULT_ORIENTATION_SCALE',
    'DEFAULT_PATIENCE',
    'LEAVE_ONE_OUT_MAX',
    'Selection',
    'cross_validate',
    'cv_scheme',
    'cv_splits',
    'n_folds',
    'select_n_components',
]
