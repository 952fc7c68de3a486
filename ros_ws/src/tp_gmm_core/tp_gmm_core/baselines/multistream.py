"""Multi-streams GMR (the paper's Alg. 2): one GMM per frame, GMR in every frame, product.

Fitting: the datapoints are projected into every candidate frame,
``xi^(j)_n = A_nj^-1 (xi_n - b_nj)``, and a separate GMM of K components is fitted by EM on
each frame's data (one EM per frame: the frames never share responsibilities, unlike the
single EM of TP-GMM).

Reproduction, at every step ``n`` and for every frame ``j``: GMR (Eq. 3) of frame ``j``'s GMM
at the step's time seen from that frame, ``t_j = (t_n - b_nj[0]) / A_nj[0, 0]``, gives
``N(mu_j, Sigma_j)`` over the frame's spatial coordinates; it is projected into the robot
frame, ``N(A^x_j mu_j + A^xt_j t_j + b^x_j, A^x_j Sigma_j A^x_j^T)`` (``A^x`` the spatial block,
``A^xt`` the time column), and the P projected Gaussians are multiplied
(Eq. 5,
:func:`~tp_gmm_core.products.euclidean_product`). The time coordinate of a frame may be scaled and
offset but must not depend on space (``A_j[0, 1:] = 0``), otherwise GMR on time is not
defined in that frame.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._em_data import _PreparedData
from .._validation import check_random_state, check_stored_array
from ..base import TaskParameterizedModel, model_options
from ..gmm import GaussianMixture
from ..model_io import register_model_type
from ..retrieval import check_time_decoupled, gmr_then_product
from ._common import (
    fit_gmm_restarts,
    stored_mixtures,
)

__all__ = ['MultiStreamGMR']


@register_model_type
@model_options
class MultiStreamGMR(TaskParameterizedModel):
    """Multi-streams approach: P GMMs trained separately, GMR in each frame, Gaussian product.

    Frame ``j``'s GMM is fitted on every datapoint seen from frame ``j``; a reproduction
    conditions each on time, moves the P results with their frames and multiplies them.

    Parameters
    ----------
    n_components : int
        Components K of every frame's GMM (the same K in every frame).
    reg_covar, max_iter, tol, init, n_init, random_state
        The EM options of :class:`~tp_gmm_core.base.TaskParameterizedModel`, for the EM of
        every frame's GMM on the data seen from that frame (k-means and restarts per frame).

    Attributes
    ----------
    priors_ : ndarray, shape (P, K)
    means_ : ndarray, shape (P, K, D)
    covariances_ : ndarray, shape (P, K, D, D)
        Frame ``j``'s GMM, in frame ``j``'s coordinates.
    lower_bounds_ : ndarray, shape (P,)
        Final mean log-likelihood per datapoint of every frame's GMM on its projected data.
    converged_ : bool
        Every frame's EM converged.
    n_iter_ : int
        Largest number of M-steps over the frames.
    n_components_, n_features_in_, n_frames_ : int
    dim_names_ : list of str

    Notes
    -----
    :meth:`fit` and :meth:`reproduce` refuse frames whose time coordinate depends on space
    (``A[..., 0, 1:] != 0``): GMR on time would not be defined in such a frame.
    """

    model_type = 'MultiStreamGMR'

    def _fit(self, X: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
             lengths: NDArray[np.int64]) -> None:
        """One GMM per frame on the datapoints projected into that frame (all demonstrations
        pooled)."""
        check_time_decoupled(A, 'MultiStreamGMR')
        local = _PreparedData(X, A, b, chunk_size=8192).local              # (N, P, D)
        rng = check_random_state(self.random_state)
        fits = [fit_gmm_restarts(local[:, j], self, rng, what=f'frame {j}')
                for j in range(A.shape[1])]
        self.priors_ = np.stack([f.priors for f in fits])
        self.means_ = np.stack([f.means for f in fits])
        self.covariances_ = np.stack([f.covariances for f in fits])
        self.lower_bounds_ = np.array([f.trace[-1] for f in fits])
        self.converged_ = all(f.converged for f in fits)
        self.n_iter_ = int(max(len(f.trace) - 1 for f in fits))
        self._mixtures = None

    def frame_mixtures(self) -> list[GaussianMixture]:
        """The P per-frame GMMs (cached, so their GMR parts are computed once)."""
        self._check_fitted()
        if getattr(self, '_mixtures', None) is None:
            self._mixtures = [GaussianMixture(w, mu, cov, validate=False)
                              for w, mu, cov in zip(self.priors_, self.means_, self.covariances_)]
        return self._mixtures

    def _retrieve(self, t: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """P GMRs, projection of each result with its frame, product (Alg. 2, step 3)."""
        check_time_decoupled(A, 'MultiStreamGMR')
        return gmr_then_product(self.frame_mixtures(), t, A, b)

    # ------------------------------------------------------------------- files
    def _get_state(self) -> tuple[dict[str, Any], dict[str, Any], dict[str, NDArray[np.float64]]]:
        arrays = {'priors': self.priors_, 'means': self.means_, 'covariances': self.covariances_,
                  'lower_bounds': np.asarray(self.lower_bounds_, dtype=np.float64)}
        return self._common_params(), self._common_fit_info(), arrays

    @classmethod
    def _from_state(cls, header: Mapping[str, Any],
                    arrays: Mapping[str, NDArray[np.float64]]) -> MultiStreamGMR:
        k, p, d = header['n_components'], header['n_frames'], header['n_dims']
        where = f'K={k}, P={p}, D={d}'
        mixtures = stored_mixtures(arrays, '', p, k, d, where)
        lower = (check_stored_array(arrays, 'lower_bounds', (p,), where)
                 if 'lower_bounds' in arrays else np.full(p, np.nan))
        model = cls._from_header(header)
        model.priors_, model.means_, model.covariances_ = mixtures
        model.lower_bounds_ = lower
        model._mixtures = None
        return model
