"""Retrieval by Gaussian mixture regression on time (the paper's Eq. 3), in three forms.

* :class:`ProductGMR` (``'product-gmr'``): the Eq. 5 products of the components for the
  frames, then GMR on the product mixture (the paper; Euclidean or on R^3 x S^3).
* :class:`GMRProduct` (``'gmr-product'``): GMR in each frame, then the product of the P
  frame Gaussians mapped to the base frame (Calinon's later "TP-GMR"); the multi-streams
  baseline retrieves the same way with its separately trained mixtures
  (:func:`gmr_then_product`).
* :class:`ModelGMR` (``'model'``): a baseline's own retrieval.

Time is part of every frame's coordinates: frame ``j`` sees time ``(t - b_j[0]) / A_j[0, 0]``,
and GMR-then-product needs frames whose time coordinate does not depend on space
(``A_j[0, 1:] = 0``). A start (:class:`RobotState`) is honoured by blending the offset to
the retrieved start out over ``start_duration`` seconds (:mod:`tp_gmm_core.start`), the
orientation offset with the same weight.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import quaternion as quat
from .._validation import check_choice
from ..gmm import GMR_COVARIANCES, GaussianMixture
from ..products import euclidean_product, precision_factor
from ..riemannian import ManifoldGaussianMixture
from ..start import DEFAULT_START_DURATION, StartBlend, blend_weight
from .base import Retriever, check_times
from .trajectory import RobotState, Trajectory

__all__ = ['GMRProduct', 'ModelGMR', 'ProductGMR', 'check_time_decoupled', 'frame_runs',
           'gmr_then_product', 'per_step_frames']


def check_time_decoupled(A: NDArray[np.float64], what: str) -> None:
    """Refuse frames whose time coordinate depends on space
    (GMR on time needs ``A[..., 0, 1:] = 0``)."""
    if np.any(A[..., 0, 1:] != 0.0):
        raise ValueError(f'{what} needs frames whose time coordinate does not depend on space '
                         '(A[..., 0, 1:] == 0), so that GMR on time is defined in every frame; '
                         'use frames like blkdiag(1, R)')


def per_step_frames(model: Any, t: NDArray[np.float64], A: ArrayLike, b: ArrayLike,
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Frames validated for ``model``, one set per time: (T, P, n, n), (T, P, n)."""
    return model._check_reproduce_inputs(t, A, b)[1:]


def frame_runs(A: NDArray[np.float64], b: NDArray[np.float64],
               ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """Runs of identical consecutive frames: run index per row (N,), A (S, P, n, n),
    b (S, P, n) (products are computed once per run: the paper's footnote 4)."""
    n = A.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.intp), A[:0], b[:0]
    changed = np.empty(n, dtype=bool)
    changed[0] = True
    changed[1:] = np.any(A[1:] != A[:-1], axis=(1, 2, 3)) | np.any(b[1:] != b[:-1], axis=(1, 2))
    run = np.cumsum(changed) - 1
    return run, np.ascontiguousarray(A[changed]), np.ascontiguousarray(b[changed])


def gmr_then_product(mixtures: Sequence[GaussianMixture], t: NDArray[np.float64],
                     A: NDArray[np.float64], b: NDArray[np.float64], *,
                     covariance: Literal['eq3', 'total'] = 'eq3',
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """GMR on time in each frame, each result mapped to the base frame, then Eq. 5.

    Parameters
    ----------
    mixtures : sequence of P GaussianMixture
        Frame ``j``'s mixture over ``[t, x]`` in frame ``j``'s coordinates (D dimensions).
    t : ndarray, shape (T,)
    A : ndarray, shape (T, P, D, D)
    b : ndarray, shape (T, P, D)
        Per-step frames (broadcast views are fine), validated and time-decoupled.
    covariance : {'eq3', 'total'}
        Covariance of each frame's GMR (see :meth:`GaussianMixture.condition`).

    Returns
    -------
    means : ndarray, shape (T, D-1)
    covariances : ndarray, shape (T, D-1, D-1)
    """
    mus, covs, offsets = [], [], []
    for j, mix in enumerate(mixtures):
        Aj, bj = A[:, j], b[:, j]
        t_local = (t - bj[:, 0]) / Aj[:, 0, 0]
        mu_l, cov_l = mix.condition([0], t_local[:, None], covariance=covariance)
        mus.append(mu_l)
        covs.append(cov_l)
        offsets.append(Aj[:, 1:, 0] * t_local[:, None] + bj[:, 1:])
    product = euclidean_product(np.stack(mus, axis=1), precision_factor(np.stack(covs, axis=1),
                                                                       'frame GMR covariances'),
                                A[:, :, 1:, 1:], np.stack(offsets, axis=1))
    return product.mean, product.covariance


class _GMRRetriever(Retriever):
    """What the GMR retrievers share: the start blend and the step (see the module notes)."""

    def __init__(self, model: Any, *, covariance: Literal['eq3', 'total'] = 'eq3',
                 start_duration: float = DEFAULT_START_DURATION) -> None:
        super().__init__(model)
        self.covariance = check_choice(covariance, 'covariance', GMR_COVARIANCES)
        if not (np.isfinite(start_duration) and start_duration > 0):
            raise ValueError(f'start_duration must be a positive number of seconds, got '
                             f'{start_duration!r}')
        self.start_duration = float(start_duration)

    def path(self, t: ArrayLike, A: ArrayLike, b: ArrayLike, *, start: RobotState | None = None,
             products: Any = None) -> Trajectory:
        t_arr = check_times(t)
        means, covs = self._retrieve(t_arr, A, b, products)
        d = covs.shape[-1] - (3 if self.pose else 0)
        positions = means[:, :d]
        orientations = means[:, d:] if self.pose else None
        if start is not None:
            positions, orientations = self._blended(t_arr, positions, orientations, start)
        return Trajectory.from_samples(t_arr, positions, covs, orientations)

    def _retrieve(self, t: NDArray[np.float64], A: ArrayLike, b: ArrayLike, products: Any,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Means (T, d [+ 4]) and tangent covariances (T, m, m) at times ``t``."""
        raise NotImplementedError

    def _blended(self, t: NDArray[np.float64], positions: NDArray[np.float64],
                 orientations: NDArray[np.float64] | None, start: RobotState,
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """The retrieved path starting at ``start`` at ``t[0]`` (offsets blended out)."""
        blend = StartBlend.between(start.position, positions[0], t0=float(t[0]),
                                   duration=self.start_duration)
        positions = blend.apply(t, positions)
        if orientations is not None and start.orientation is not None:
            offset = quat.log_map(orientations[0], start.orientation)
            w, _ = blend_weight((t - blend.t0) / blend.duration)
            orientations = quat.canonical(quat.exp_map(orientations, w[:, None] * offset))
        return positions, orientations


class ProductGMR(_GMRRetriever):
    """The paper's retrieval: Eq. 5 products for the frames, then GMR (Eq. 3) on time.

    Parameters
    ----------
    model : TPGMM or PoseTPGMM
    covariance : {'eq3', 'total'}
        See :meth:`GaussianMixture.condition`.
    start_duration : float
        Seconds over which a start offset is blended out.
    frame_relevance : float
        Weigh each frame's Gaussians in the products by their relevance, with this exponent
        (:func:`~tp_gmm_core.products.frame_relevance`; 0: the paper's Eq. 5).

    Frames may be constant (P, n, n) or one set per time (T, P, n, n): products are computed
    once per run of identical frames.
    """

    method = 'product-gmr'

    def __init__(self, model: Any, *, covariance: Literal['eq3', 'total'] = 'eq3',
                 start_duration: float = DEFAULT_START_DURATION,
                 frame_relevance: float = 0.0) -> None:
        super().__init__(model, covariance=covariance, start_duration=start_duration)
        if not (isinstance(frame_relevance, (int, float)) and np.isfinite(frame_relevance)
                and frame_relevance >= 0):
            raise ValueError(f'frame_relevance must be a number >= 0, got {frame_relevance!r}')
        self.frame_relevance = float(frame_relevance)

    def products(self, A: ArrayLike, b: ArrayLike, *, validate: bool = True) -> Any:
        return self.model.product(A, b, validate=validate, frame_relevance=self.frame_relevance)

    @property
    def description(self) -> str:
        where = ' on R^3 x S^3 (orientation learned)' if self.pose else ''
        return f'retrieval product-gmr{where}'

    def _retrieve(self, t: NDArray[np.float64], A: ArrayLike, b: ArrayLike, products: Any,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if products is None and np.ndim(A) == 3:                        # constant frames
            products = self.products(A, b)
        if products is not None:
            return products.condition([0], t, covariance=self.covariance)
        A_arr, b_arr = per_step_frames(self.model, t, A, b)
        run, A_runs, b_runs = frame_runs(A_arr, b_arr)
        mix = self.products(A_runs, b_runs, validate=False)
        if isinstance(mix, ManifoldGaussianMixture):
            per_step: Any = ManifoldGaussianMixture(mix.weights, mix.means[run],
                                                    mix.covariances[run], mix.n_euclidean,
                                                    validate=False)
        else:
            per_step = GaussianMixture(mix.weights, mix.means[run], mix.covariances[run],
                                       validate=False)
        return per_step.condition([0], t, covariance=self.covariance)


class GMRProduct(_GMRRetriever):
    """GMR in each frame, then the product of the P results (TP-GMR; TP-GMM only).

    Parameters as :class:`ProductGMR`. Needs frames whose time coordinate does not depend
    on space. The products it would publish (:meth:`products`) are the components' Eq. 5
    products, which this retrieval does not use.
    """

    method = 'gmr-product'

    def _retrieve(self, t: NDArray[np.float64], A: ArrayLike, b: ArrayLike, products: Any,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        A_arr, b_arr = per_step_frames(self.model, t, A, b)
        check_time_decoupled(A_arr, "retrieval 'gmr-product'")
        return gmr_then_product(self.model.frame_mixtures(), t, A_arr, b_arr,
                                covariance=self.covariance)


class ModelGMR(_GMRRetriever):
    """A baseline's own retrieval (``model._retrieve``: GPR, PGMM, multi-streams)."""

    method = 'model'

    @property
    def description(self) -> str:
        return f"the {self.model.model_type}'s own retrieval"

    def _retrieve(self, t: NDArray[np.float64], A: ArrayLike, b: ArrayLike, products: Any,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        A_arr, b_arr = per_step_frames(self.model, t, A, b)
        return self.model._retrieve(t, A_arr, b_arr)
