"""What :class:`~tp_gmm_core.tpgmm.TPGMM` and :class:`~tp_gmm_core.pose_tpgmm.PoseTPGMM`
share: the fitted mixture of Gaussians in every frame, its options, its derived state (one
rule) and its storage; the E-steps and their objectives."""
from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from ._validation import (
    check_choice,
    check_positive_int,
    check_priors,
    check_stored_array,
)
from .base import TaskParameterizedModel, model_options
from .products import EuclideanProducts
from .products import frame_relevance as frame_relevance_weights

__all__ = ['E_STEPS', 'OBJECTIVES']


OBJECTIVES = {
    'per_frame': 'mean over datapoints of log sum_i pi_i prod_j N(xi | A_j Z^mu_ij + b_j, '
                 'A_j Z^Sigma_ij A_j^T) exp(-reg_covar tr(Z^Sigma_ij^-1) / 2)',
    'product': 'mean over datapoints of log sum_i pi_i N(xi | mu_i, Sigma_i), the Eq. 5 '
               "products at the datapoint's frames",
}
"""What ``fit`` maximises for each E-step (per datapoint, in nats); the model header stores it
as ``fit.objective``. Both are densities of ``xi`` in the coordinates of the data, so the
per-frame one includes ``-sum_j log|det A_j|``."""

E_STEPS = ('product', 'per_frame')
"""The E-steps ``fit`` offers (the paper's first); see :data:`OBJECTIVES`."""


Params = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


@model_options
class _FrameMixtureModel(TaskParameterizedModel):
    """What :class:`TPGMM` and :class:`~tp_gmm_core.pose_tpgmm.PoseTPGMM` share: K components
    with a Gaussian in each of the P frames (``priors_`` (K,), ``means_`` (K, P, ...),
    ``covariances_`` (K, P, ...)), fitted by EM with one of :data:`E_STEPS` over data
    prepared in chunks of ``chunk_size`` datapoints, and stored as those three arrays."""

    # The Eq. 5 kernel of the model's manifold and the dimensions frame relevance weighs
    # (positions only); not options.
    _PRODUCTS: ClassVar[type] = EuclideanProducts
    _RELEVANCE_DIMS: ClassVar[slice] = slice(1, None)

    # The options both have (documented by each), after the common ones.
    e_step: Literal['product', 'per_frame'] = 'product'
    chunk_size: int = 8192
    verbose: int = 0
    warm_start: bool = False

    def _check_options(self) -> None:
        super()._check_options()
        check_positive_int(self.chunk_size, 'chunk_size')
        check_choice(self.e_step, 'e_step', E_STEPS)
        if not isinstance(self.warm_start, (bool, np.bool_)):
            raise ValueError(f'warm_start must be True or False, got {self.warm_start!r}')

    def _products_kernel(self, frame_relevance: float = 0.0) -> Any:
        """The products kernel (``_PRODUCTS``) of the fitted parameters (:meth:`_derived`),
        with frames weighed by their relevance (:func:`~tp_gmm_core.products.frame_relevance`,
        over the dimensions ``_RELEVANCE_DIMS``) if ``frame_relevance`` > 0."""
        if not frame_relevance:
            return self._derived('products', lambda: self._PRODUCTS(self.means_,
                                                                    self.covariances_))

        def weighted() -> Any:
            weights = frame_relevance_weights(self.covariances_, frame_relevance,
                                              self._RELEVANCE_DIMS)
            return self._PRODUCTS(self.means_, self.covariances_, frame_weights=weights)
        return self._derived(f'products-relevance-{frame_relevance!r}', weighted)

    def _warm_start_params(self, n_frames: int, n_dims: int) -> Params | None:
        """The fitted parameters EM continues from (``warm_start`` and fitted), checked against
        K, P, D of the data; None for a fit from an initialisation."""
        if not (self.warm_start and hasattr(self, 'means_')):
            return None
        k, p, d = self.dims
        if (k, p, d) != (self.n_components, n_frames, n_dims):
            raise ValueError(f'warm_start: the fitted model has K = {k}, P = {p}, D = {d}; '
                             f'n_components is {self.n_components} and the data has '
                             f'P = {n_frames}, D = {n_dims}; match them or set warm_start=False')
        return self.priors_, self.means_, self.covariances_

    def _derived(self, name: str, build: Callable[[], Any]) -> Any:
        """Derived state (a product kernel, per-frame mixtures), by one rule: rebuilt whenever
        ``priors_``, ``means_`` or ``covariances_`` is another array than the one it was built
        from (assigning a fitted array after ``fit`` or ``load`` invalidates every derived
        state at once; like every mixture here, fitted arrays are not modified in place)."""
        key = (self.priors_, self.means_, self.covariances_)
        cache = self.__dict__.setdefault('_derived_state', {})
        kept = cache.get(name)
        if kept is None or any(x is not y for x, y in zip(kept[0], key)):
            kept = cache[name] = (key, build())
        return kept[1]

    def __getstate__(self) -> dict[str, Any]:
        # Derived state is rebuilt on demand: a copy (copy, deepcopy, joblib) need not carry it.
        state = dict(self.__dict__)
        state.pop('_derived_state', None)
        return state

    def _mixture_state(self) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]]]:
        """The header's ``fit`` entries and the arrays: the mixture's and the EM result's."""
        fit_info, em_arrays = self._em_state()
        arrays = {'priors': self.priors_, 'means': self.means_, 'covariances': self.covariances_,
                  **em_arrays}
        return fit_info, arrays

    @staticmethod
    def _stored_mixture(arrays: Mapping[str, NDArray[np.float64]], n_components: int,
                        means_shape: tuple[int, ...], covariances_shape: tuple[int, ...],
                        where: str) -> Params:
        """Priors (checked), means and covariances of a model file, of the given shapes."""
        priors = check_stored_array(arrays, 'priors', (n_components,), where)
        means = check_stored_array(arrays, 'means', means_shape, where)
        covs = check_stored_array(arrays, 'covariances', covariances_shape, where)
        check_priors(priors)
        return priors, means, covs

    @classmethod
    def _from_mixture(cls, header: Mapping[str, Any], arrays: Mapping[str, NDArray[np.float64]],
                      params: Params) -> Any:
        """A model of the header's options with the checked ``params`` and the EM result."""
        model = cls._from_header(header)
        # Kept bit-for-bit as stored: a loaded model reproduces exactly what the saved one did.
        model.priors_, model.means_, model.covariances_ = params
        model._restore_em_result(header, arrays)
        return model
