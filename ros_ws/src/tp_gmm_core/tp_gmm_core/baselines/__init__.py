"""The three families of task-parameterized models the paper compares TP-GMM with.

* :class:`GPRTrajectoryModels` (Alg. 1): a GMM per demonstration, Gaussian process regression
  of the GMM parameters from the task parameters, then GMR.
* :class:`MultiStreamGMR` (Alg. 2): a GMM per candidate frame, GMR in every frame, projection
  with the frames and product of the Gaussians.
* :class:`ParametricGMM` (Alg. 3): Wilson and Bobick's PGMM, centres linear in the
  task-parameter vector, constant covariances.

All three follow :class:`~tp_gmm_core.TPGMM`'s interface: ``fit(X, A, b, *, lengths)``,
``reproduce(t, A, b) -> (means (T, D-1), covariances (T, D-1, D-1))`` for constant (P, D, D)
or per-step (T, P, D, D) frames, ``save``/``load`` through :mod:`tp_gmm_core.model_io`
(``tp_gmm_core.load_model`` loads any of the four once this package is imported).
"""
from __future__ import annotations

from .gpr import GPRTrajectoryModels
from .multistream import MultiStreamGMR
from .pgmm import ParametricGMM

__all__ = ['GPRTrajectoryModels', 'MultiStreamGMR', 'ParametricGMM']
