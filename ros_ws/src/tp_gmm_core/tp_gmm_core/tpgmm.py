"""Task-parameterized Gaussian mixture model (Calinon et al., IROS 2013, Alg. 4).

Model parameters: priors ``pi_i`` and, for every component ``i`` and frame ``j``, a centre
``Z^mu_ij`` and covariance ``Z^Sigma_ij`` expressed in the frame. For frames ``{A_j, b_j}``
the model is the mixture of the products of linearly transformed Gaussians (Eq. 5)::

    Sigma_i = (sum_j (A_j Z^Sigma_ij A_j^T)^-1)^-1
    mu_i    = Sigma_i sum_j (A_j Z^Sigma_ij A_j^T)^-1 (A_j Z^mu_ij + b_j)

What EM maximises
-----------------
The M-step adds ``reg_covar = r`` to the diagonal of every ``Z^Sigma_ij`` (as pbdlib and
scikit-learn do). That M-step is the exact maximiser for the datapoints ``y_nj = A_j^-1
(xi_n - b_j)`` of every frame blurred by isotropic noise ``eps ~ N(0, r I)``, so EM with
``e_step='per_frame'`` is an exact EM, monotone, for the objective (:data:`OBJECTIVES`)::

    mean_n log sum_i pi_i prod_j exp(E_eps log N(y_nj + eps | Z^mu_ij, Z^Sigma_ij)) / |det A_j|
      = mean_n log sum_i pi_i prod_j N(xi_n | A_j Z^mu_ij + b_j, S_ij) e^(-r tr(Z^Sigma_ij^-1)/2)

with ``S_ij = A_j Z^Sigma_ij A_j^T``: the per-frame log-likelihood for ``r = 0``, and its
E-step weighs components by the factor ``e^(-r tr / 2)``. The paper's ``'product'``
E-step (the likelihood of the Eq. 5 product) with this M-step is no exact EM for any
objective: its objective, the product mixture's log-likelihood, can fall. Either way
``fit`` keeps the iterate of highest objective.

Implementation notes
--------------------
* The products are the library's one Euclidean Eq. 5 kernel
  (:mod:`tp_gmm_core.products`): the model's precision factors are computed once per fitted
  parameters (derived state, :meth:`TPGMM._derived`), then a dozen batched numpy calls give
  the products of one set of frames or of many.
* Frames are usually constant over long stretches (one set per demonstration), so products
  are computed once per run of identical frames and shared by its datapoints (the paper's
  footnote 4); time-varying frames simply make every run one datapoint long.
* The E-step works in the log domain with components along the first axis (numpy reduces
  long contiguous rows fast) and in chunks of datapoints, so memory grows as N x (K + P D)
  plus one chunk, not N x K x P x D x D.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._em import (
    EMRun,
    best_run,
    check_no_empty_component,
    kmeans,
    progress,
    run_em,
    time_bin_labels,
)
from ._em_data import (
    _log_prob_per_frame,
    _log_prob_product,
    _mean_log_norm,
    _mT,
    _normalise_in_place,
    _PreparedData,
)
from ._frame_mixture import E_STEPS, OBJECTIVES, Params, _FrameMixtureModel
from ._linalg import fast_inv, symmetrized
from ._validation import (
    as_float_array,
    check_choice,
    check_random_state,
    check_spd,
    cholesky,
)
from .base import model_options
from .gmm import GaussianMixture, logsumexp
from .model_io import register_model_type
from .stepper import ReproductionStepper

__all__ = ['E_STEPS', 'OBJECTIVES', 'TPGMM', 'ReproductionStepper', 'kmeans']


Callback = Callable[[int, float], None]


@register_model_type
@model_options
class TPGMM(_FrameMixtureModel):
    """Task-parameterized GMM trained by the EM algorithm of the paper's Eq. 6.

    Parameters
    ----------
    n_components : int
        Number of Gaussian components K (the paper uses 6).
    reg_covar : float
        Added to the diagonal of every frame covariance by each M-step (squared data units;
        keeps them positive definite). For ``e_step='per_frame'`` it is also the variance of
        the noise in the objective EM maximises (see :data:`OBJECTIVES`).
    max_iter : int
        Maximum EM iterations per initialisation.
    tol : float
        EM stops when an iteration changes the objective (per datapoint) by less than this.
    init : {'time', 'kmeans', 'given'}
        ``'time'``: K equal time bins (deterministic, aligned across frames by construction).
        ``'kmeans'``: k-means on the frame-stacked local data ``[A_1^-1(xi-b_1), ...,
        A_P^-1(xi-b_P)]`` (the paper's modified k-means: one clustering shared by all
        frames). ``'given'``: start from ``priors_init``, ``means_init``, ``covariances_init``.
    n_init : int
        Restarts of ``'kmeans'``; the fit with the highest objective is kept (the other
        initialisations are deterministic and run once).
    random_state : int, numpy Generator or None
        Seed of the k-means initialisation.
    e_step : {'product', 'per_frame'}
        ``'product'`` (default) is the paper's E-step: responsibilities from the likelihood of
        the Eq. 5 product Gaussian. ``'per_frame'`` uses the product of the per-frame
        likelihoods (a later variant; an exact EM for its objective).
    chunk_size : int
        Datapoints per E-step chunk (bounds memory).
    warm_start : bool
        If True and the model is fitted, ``fit`` continues from the fitted parameters (one
        initialisation; ``init`` is then ignored), e.g. to refine a loaded model with new
        demonstrations. K, P and D must match.
    priors_init : array_like, shape (K,), optional
        Initial priors for ``init='given'``: positive, summing to 1.
    means_init : array_like, shape (K, P, D), optional
        Initial centres ``Z^mu`` for ``init='given'``, in every frame's local coordinates.
    covariances_init : array_like, shape (K, P, D, D), optional
        Initial covariances ``Z^Sigma`` for ``init='given'`` (symmetric positive definite),
        in the frames' local coordinates.
    verbose : int
        ``> 0`` prints each iteration's objective to stderr.

    Attributes
    ----------
    priors_ : ndarray, shape (K,)
    means_ : ndarray, shape (K, P, D)
        ``Z^mu``: the centre of each component seen from each frame.
    covariances_ : ndarray, shape (K, P, D, D)
        ``Z^Sigma``.
    converged_ : bool
        Whether an iteration changed the objective by less than ``tol``.
    n_iter_ : int
        M-steps run in the kept initialisation.
    best_iteration_ : int
        Index in ``log_likelihood_trace_`` of the kept parameters (0: the initialisation).
    lower_bound_ : float
        The objective of the kept parameters, ``max(log_likelihood_trace_)``, in nats per
        datapoint: ``OBJECTIVES[e_step]``. For ``'per_frame'`` it includes
        ``-sum_j log|det A_j|`` (and, for ``reg_covar > 0``, the noise factor); for
        ``'product'`` it is the product mixture's log-likelihood, ``score`` on the
        training data.
    log_likelihood_trace_ : ndarray, shape (n_iter_ + 1,)
        The objective after initialisation and after every M-step.
    log_likelihood_product_, log_likelihood_per_frame_ : float
        Mean log-likelihood per datapoint of the training data under the kept parameters
        for each E-step's model, without the noise factor (``score`` is the product one).
        Both are log-densities of ``xi`` in the data's coordinates, so they compare.
    log_det_frames_ : float
        Mean over the training datapoints of ``sum_j log|det A_j|``: adding it to
        ``log_likelihood_per_frame_`` gives the per-frame log-likelihood in the frames'
        local coordinates (the convention of pbdlib).
    n_components_ : int
        K of the fitted model (:attr:`dims` is ``(K, P, D)``).
    n_features_in_ : int
        D, time included.
    n_frames_ : int
        P.
    dim_names_ : list of str
    """

    model_type = 'TPGMM'
    capabilities = frozenset({'products', 'likelihood', 'bic', 'positions', 'fit_progress',
                              'warm_start'})
    retrievals = ('lqt', 'product-gmr', 'gmr-product')
    _init_choices = ('time', 'kmeans', 'given')
    _stored_options = ('e_step', 'chunk_size', 'warm_start')
    _repr_options = ('init', 'e_step')

    # Options (documented above) besides those of _FrameMixtureModel; init gains 'given'.
    init: Literal['time', 'kmeans', 'given'] = 'time'
    priors_init: ArrayLike | None = None
    means_init: ArrayLike | None = None
    covariances_init: ArrayLike | None = None

    # ----------------------------------------------------------------- options
    def _check_options(self) -> None:
        super()._check_options()
        given = [n for n in _INIT_ARRAYS if getattr(self, n) is not None]
        if given and self.init != 'given':
            raise ValueError(f"{', '.join(given)} are used only with init='given' (init is "
                             f'{self.init!r}); set init=\'given\' or drop them')

    def _check_given_init(self, n_frames: int, n_dims: int) -> Params:
        """``priors_init``, ``means_init``, ``covariances_init`` checked against K, P, D."""
        missing = [n for n in _INIT_ARRAYS if getattr(self, n) is None]
        if missing:
            raise ValueError(f"init='given' needs priors_init, means_init and covariances_init; "
                             f'missing {", ".join(missing)} (or use init=\'time\' or \'kmeans\')')
        k, p, d = self.n_components, n_frames, n_dims
        what = f'(K = n_components = {k}; the data has P = {p} frames of D = {d} dimensions)'
        arrays = []
        for name, shape in zip(_INIT_ARRAYS, ((k,), (k, p, d), (k, p, d, d))):
            arr = as_float_array(getattr(self, name), name)
            if arr.shape != shape:
                raise ValueError(f'{name} must have shape {shape} {what}, got {arr.shape}')
            arrays.append(arr)
        priors, means, covs = arrays
        if np.any(priors <= 0) or abs(priors.sum() - 1.0) > 1e-6:
            raise ValueError(f'priors_init must be positive and sum to 1, got sum '
                             f'{priors.sum():.9g} and minimum {priors.min():.3g}')
        check_spd(covs, 'covariances_init (in the frames\' local coordinates)')
        return priors, means, symmetrized(covs)

    # --------------------------------------------------------------------- fit
    def fit(self, X: ArrayLike, A: ArrayLike, b: ArrayLike, *, lengths: ArrayLike | None = None,
            dim_names: Sequence[str] | None = None, callback: Callback | None = None) -> TPGMM:
        """Fit the model with EM (Eq. 6), keeping the parameters of highest objective.

        Parameters
        ----------
        X : array_like, shape (N, D)
            Datapoints ``[t, x]``, time in column 0.
        A : array_like, shape (N, P, D, D) or (P, D, D)
            Linear part of the P frames of every datapoint (constant frames may be given once).
        b : array_like, shape (N, P, D) or (P, D)
            Offsets of the frames.
        lengths : array_like of int, optional
            Lengths of the consecutive demonstrations in ``X`` (hmmlearn's convention).
        dim_names : sequence of str, optional
            Names of the D dimensions, time first (stored in the model file).
        callback : callable, optional
            ``callback(iteration, objective)`` after initialisation (iteration 0) and
            every M-step, e.g. to log progress.

        Returns
        -------
        self : TPGMM

        Raises
        ------
        ValueError
            On bad shapes, NaN/inf, singular frames, fewer datapoints than components, bad
            initial parameters, or a component that loses all its datapoints.
        """
        self._check_options()
        X, A_arr, b_arr, lengths_arr = self._check_fit_inputs(X, A, b, lengths, self.n_components)
        names = self._check_dim_names(dim_names, X.shape[1])
        data = _PreparedData(X, A_arr, b_arr, self.chunk_size)
        best = best_run(self._em(data, params, callback, restart)
                        for restart, params in enumerate(self._starting_points(data)))
        self._store_fit(best, data)
        self._set_fit_data(X, A_arr, lengths_arr, names)
        return self

    def _starting_points(self, data: _PreparedData) -> Iterator[Params]:
        """Initial parameters: the fitted ones (warm start), the given ones, or restarts."""
        warm = self._warm_start_params(data.p, data.d)
        if warm is not None:
            yield warm
            return
        if self.init == 'given':
            yield self._check_given_init(data.p, data.d)
            return
        rng = check_random_state(self.random_state)
        for _ in range(self._n_restarts()):
            yield self._initialise(data, rng)

    def _initialise(self, data: _PreparedData, rng: np.random.Generator | None) -> Params:
        k = self.n_components
        if self.init == 'kmeans':
            assert rng is not None
            labels = kmeans(data.local_t.reshape(data.p * data.d, data.n).T, k, rng)
        else:
            labels = time_bin_labels(data.X[:, 0], k)
        resp = np.zeros((k, data.n))     # (K, N): the M-step reads its transposed view fastest
        resp[labels, np.arange(data.n)] = 1.0
        return self._m_step(data, resp.T, iteration=0)

    def _em(self, data: _PreparedData, params: Params, callback: Callback | None,
            restart: int) -> EMRun:
        """EM from ``params``; keeps the iterate of highest objective."""
        return run_em(params, lambda p: self._e_step(data, p),
                      lambda resp, _, it: self._m_step(data, resp.T, iteration=it),
                      max_iter=self.max_iter, tol=self.tol, keep_best=True,
                      report=progress(self, 'objective', restart, callback))

    def _store_fit(self, run: EMRun, data: _PreparedData) -> None:
        """Set the fitted attributes from the kept EM run (both E-steps' likelihoods too)."""
        priors, means, covs = run.params
        self.priors_, self.means_, self.covariances_ = priors, means, covs
        self._set_em_result(run)
        self.best_iteration_ = run.best_iteration
        chol = check_spd(covs, 'frame covariances')
        chol_inv = fast_inv(chol)
        self.log_likelihood_product_ = _mean_log_norm(
            _log_prob_product(data, priors, means, chol_inv))
        self.log_likelihood_per_frame_ = _mean_log_norm(
            _log_prob_per_frame(data, priors, means, chol, chol_inv, 0.0)) - data.mean_log_det_a
        self.log_det_frames_ = data.mean_log_det_a

    # ------------------------------------------------------------------ E and M
    def _m_step(self, data: _PreparedData, resp: NDArray[np.float64], iteration: int) -> Params:
        """MAP M-step of Eq. 6 from responsibilities ``resp`` (N, K) (a view of (K, N) is best)."""
        r = resp.T                                                          # (K, N)
        n = data.n
        nk = r.sum(axis=1)
        check_no_empty_component(nk, n, iteration, advice=f'lower n_components (now {nk.size}), '
                                 "add demonstrations, or try init='time'")
        k, p, d = nk.size, data.p, data.d
        means = (r @ data.local_t.reshape(p * d, n).T).reshape(k, p, d) / nk[:, None, None]
        covs = np.zeros((k, p, d, d))
        for sl in data.chunks():
            m = sl.stop - sl.start
            diff = np.subtract(data.local_t[None, :, :, sl], means[..., None],
                               out=data.work('diff', k, p, d)[..., :m])     # (K, P, D, n)
            weighted = np.multiply(diff, r[:, None, None, sl],
                                   out=data.work('weighted', k, p, d)[..., :m])
            covs += np.matmul(weighted, _mT(diff))
        covs /= nk[:, None, None, None]
        covs += np.swapaxes(covs, -1, -2)
        covs *= 0.5
        covs += self.reg_covar * np.eye(d)
        return nk / n, means, covs

    def _e_step(self, data: _PreparedData, params: Params, e_step: str | None = None,
                ) -> tuple[float, NDArray[np.float64]]:
        """The objective per datapoint (``OBJECTIVES``) and the responsibilities (K, N)."""
        priors, means, covs = params
        chol = cholesky(covs, 'frame covariances')   # symmetric: checked or made so
        chol_inv = fast_inv(chol)
        if (e_step or self.e_step) == 'product':
            log_prob = _log_prob_product(data, priors, means, chol_inv)
            return _normalise_in_place(log_prob), log_prob
        log_prob = _log_prob_per_frame(data, priors, means, chol, chol_inv, self.reg_covar)
        return _normalise_in_place(log_prob) - data.mean_log_det_a, log_prob

    def objective(self, X: ArrayLike, A: ArrayLike, b: ArrayLike, *,
                  e_step: Literal['product', 'per_frame'] | None = None) -> float:
        """The EM objective per datapoint on ``(X, A, b)``: ``OBJECTIVES[e_step]``.

        ``e_step`` defaults to the model's. On the training data this is what ``fit``
        maximised, and ``lower_bound_`` is its value for the kept parameters.
        """
        self._check_fitted()
        X_arr, A_arr, b_arr, _ = self._check_fit_inputs_for_score(X, A, b)
        if e_step is not None:
            check_choice(e_step, 'e_step', E_STEPS)
        data = _PreparedData(X_arr, A_arr, b_arr, self.chunk_size)
        return self._e_step(data, (self.priors_, self.means_, self.covariances_), e_step)[0]

    # ------------------------------------------------------------ reproduction
    def product(self, A: ArrayLike, b: ArrayLike, *, validate: bool = True,
                frame_relevance: float = 0.0) -> GaussianMixture:
        """The Eq. 5 products for one set of frames, or one per step.

        Parameters
        ----------
        A : array_like, shape (P, D, D) or (T, P, D, D)
        b : array_like, shape (P, D) or (T, P, D)
        validate : bool
            Check finiteness and invertibility of the frames (default). ``False`` skips
            those checks, for frames already validated (e.g. on arrival in a node); the
            shapes are always checked.
        frame_relevance : float
            Exponent of the frames' relevance weights
            (:func:`~tp_gmm_core.products.frame_relevance`; 0, the default: Eq. 5 itself).

        Returns
        -------
        GaussianMixture
            weights (K,), means (K, D), covariances (K, D, D); batched: means (T, K, D),
            covariances (T, K, D, D).

        Raises
        ------
        ValueError
            If the frames have the wrong shape, NaN/inf values or a singular ``A``, or the
            product is not finite (:mod:`tp_gmm_core.products`).
        """
        self._check_fitted()
        if validate:
            A, b = self._validate_reproduce_frames(A, b)
        product = self._products_kernel(frame_relevance)(A, b)
        return GaussianMixture(self.priors_, product.mean, product.covariance, validate=False)

    def stepper(self, *, covariance: Literal['eq3', 'total'] = 'eq3',
                validate: bool = True) -> ReproductionStepper:
        """A :class:`ReproductionStepper`: Eq. 5 products and GMR at one time, per control tick.

        ``stepper(t, A, b) -> (mean (D-1,), covariance (D-1, D-1))`` equals
        ``reproduce([t], A, b)`` for one step; see :class:`ReproductionStepper`.
        """
        return ReproductionStepper(self, covariance=covariance, validate=validate)

    def reproduce(self, t: ArrayLike, A: ArrayLike, b: ArrayLike, *,
                  order: Literal['product-gmr', 'gmr-product'] = 'product-gmr',
                  covariance: Literal['eq3', 'total'] = 'eq3', start: ArrayLike | None = None,
                  start_duration: float | None = None,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Retrieve the movement (non-time dimensions) given time, for constant or moving frames.

        Parameters
        ----------
        t : array_like, shape (T,)
            Time of each reproduction step.
        A : array_like, shape (P, D, D) or (T, P, D, D)
            Frames, constant or one set per step. Products are computed once per run of
            identical frames (footnote 4).
        b : array_like, shape (P, D) or (T, P, D)
        order : {'product-gmr', 'gmr-product'}
            The GMR retrieval (:mod:`tp_gmm_core.retrieval`): ``'product-gmr'`` (default) the
            paper's Eq. 5 products, then GMR (Eq. 3) on the product mixture;
            ``'gmr-product'`` GMR in each frame, then the product of the P frame Gaussians
            mapped to the robot frame (TP-GMR). :meth:`retriever` gives every retrieval,
            the optimal-control one (``'lqt'``) the nodes serve included.
        covariance : {'eq3', 'total'}
            See :meth:`GaussianMixture.condition` (in each frame for ``'gmr-product'``).
        start : array_like, shape (D-1,), optional
            Where the movement starts at ``t[0]`` (e.g. the robot's measured position): the
            offset to the retrieved first point is blended out over ``start_duration``
            seconds (:class:`~tp_gmm_core.start.StartBlend`). Without it, the retrieved
            means are returned as they are.
        start_duration : float, optional
            Seconds of the start blend (default
            :data:`~tp_gmm_core.start.DEFAULT_START_DURATION`).

        Returns
        -------
        means : ndarray, shape (T, D-1)
        covariances : ndarray, shape (T, D-1, D-1)
            The retrieved covariances (not changed by the start blend).
        """
        if order not in _GMR_ORDERS:
            raise ValueError(f"order must be one of {', '.join(repr(o) for o in _GMR_ORDERS)}, "
                             f'got {order!r}')
        return self._reproduce(order, t, A, b, start, start_duration,
                               {'covariance': covariance})

    def frame_mixtures(self) -> list[GaussianMixture]:
        """Each frame's marginal mixture ``(pi, Z^mu_:j, Z^Sigma_:j)`` (P of them, derived
        state: their GMR parts are computed once)."""
        self._check_fitted()
        return self._derived('frame_mixtures', lambda: [
            GaussianMixture(self.priors_, self.means_[:, j], self.covariances_[:, j],
                            validate=False) for j in range(self.means_.shape[1])])

    def _duration_estimate(self) -> float:
        """The end of the demonstrated time axis; for a model file without it, the end of the
        time span the components cover (centre + 1.5 sd in frame 0), a few percent short."""
        fitted = super()._duration_estimate()
        if fitted is not None:
            return fitted
        return float(np.max(self.means_[:, 0, 0] + 1.5 * np.sqrt(self.covariances_[:, 0, 0, 0])))

    # ----------------------------------------------------------------- scoring
    def score_samples(self, X: ArrayLike, A: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Log-likelihood of each datapoint under the Eq. 5 product mixture at its frames,
        shape (N,)."""
        self._check_fitted()
        X_arr, A_arr, b_arr, _ = self._check_fit_inputs_for_score(X, A, b)
        data = _PreparedData(X_arr, A_arr, b_arr, self.chunk_size)
        chol_inv = self._products_kernel().factors
        log_prob = _log_prob_product(data, self.priors_, self.means_, chol_inv)
        return logsumexp(log_prob, axis=0)

    def score(self, X: ArrayLike, A: ArrayLike, b: ArrayLike) -> float:
        """Mean log-likelihood per datapoint (Eq. 5 product mixture), without the prior."""
        return float(np.mean(self.score_samples(X, A, b)))

    def _n_parameters(self) -> int:
        k, p, d = self.dims
        return (k - 1) + k * p * (d + d * (d + 1) // 2)

    def bic(self, X: ArrayLike, A: ArrayLike, b: ArrayLike) -> float:
        """Bayesian information criterion, ``-2 log L + n_params log N`` (lower is better).

        ``n_params = K - 1 + K P (D + D (D + 1) / 2)``: priors, and a centre and a
        covariance per component and frame.
        """
        n = np.asarray(X).shape[0]
        return float(-2.0 * self.score(X, A, b) * n + self._n_parameters() * np.log(n))

    def _check_fit_inputs_for_score(self, X: ArrayLike, A: ArrayLike, b: ArrayLike):
        X_arr, A_arr, b_arr, lengths = self._check_fit_inputs(X, A, b, None, 1)
        _, p, d = self.dims
        if X_arr.shape[1] != d or A_arr.shape[1] != p:
            raise ValueError(f'data has D = {X_arr.shape[1]}, P = {A_arr.shape[1]}; the model has '
                             f'D = {d}, P = {p}')
        return X_arr, A_arr, b_arr, lengths

    # ------------------------------------------------------------------- files
    def _get_state(self):
        params = {**self._common_params(), 'e_step': self.e_step,
                  'chunk_size': int(self.chunk_size), 'warm_start': bool(self.warm_start)}
        fit_info, arrays = self._mixture_state()
        fit_info['objective'] = OBJECTIVES[self.e_step]
        for name in _FIT_SCALARS:
            value = getattr(self, name + '_', None)
            if value is not None and np.isfinite(value):
                fit_info[name] = int(value) if name == 'best_iteration' else float(value)
        return params, fit_info, arrays

    @classmethod
    def _from_state(cls, header: Mapping[str, Any],
                    arrays: Mapping[str, NDArray[np.float64]]) -> TPGMM:
        k, p, d = header['n_components'], header['n_frames'], header['n_dims']
        params = cls._stored_mixture(arrays, k, (k, p, d), (k, p, d, d), f'K={k}, P={p}, D={d}')
        check_spd(params[2], 'covariances')
        # A model fitted with init='given' loads with init='given' and no initial arrays (they
        # are not stored): refitting it needs them again, or warm_start=True.
        model = cls._from_mixture(header, arrays, params)
        fit_info = header.get('fit', {})
        for name in _FIT_SCALARS:
            value = fit_info.get(name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
                and math.isfinite(value)
            if name == 'best_iteration':
                model.best_iteration_ = int(value) if ok and value == int(value) else None
            else:
                setattr(model, name + '_', float(value) if ok else np.nan)
        return model


_INIT_ARRAYS = ('priors_init', 'means_init', 'covariances_init')
_GMR_ORDERS = ('product-gmr', 'gmr-product')
# Fitted scalars written to the header's "fit" object besides lower_bound (attribute name + '_').
_FIT_SCALARS = ('best_iteration', 'log_likelihood_product', 'log_likelihood_per_frame',
                'log_det_frames')
