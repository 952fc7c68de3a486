"""Task-parameterized GMM of poses on R^4 x S^3: time, tool position and tool orientation.

Datapoints are ``[t, x, y, z, qx, qy, qz, qw]`` (D = 8 ambient values, tangent dimension 7):
time, the tool position and the tool orientation as a unit quaternion (ROS order). Frames
are those of :class:`~tp_gmm_core.TPGMM`: ``A`` (P, 4, 4), ``b`` (P, 4) over ``[t, x, y, z]``,
as :func:`tp_gmm_core.frames.object_frame` builds them (``A = blkdiag(1, R)``, ``b = [0, p]``);
the frame's orientation is its rotation block ``R = A[1:, 1:]``, which must be a rotation.
A position-only model and a pose model therefore take the same frames.

Seen from frame ``j``, a datapoint is ``[A_j^-1 ([t, x] - b_j), conj(q_j) ⊗ q]`` with
``q_j`` the quaternion of ``R_j``. Every component ``i`` has in every frame a centre
``Z^mu_ij`` (a point of R^4 x S^3) and a covariance ``Z^Sigma_ij`` (7 x 7) in the tangent space
at that centre, orientation in body-frame rotation vectors (:mod:`tp_gmm_core.quaternion`).
Moving a component into the base frame maps its centre to ``[A_j mu + b_j, q_j ⊗ mu_q]``
and its covariance to ``J Sigma J^T`` with ``J = blkdiag(A_j, I_3)``: body-frame rotation
vectors are unchanged by a rotation of the frame. The analogue of Eq. 5 is the product of
these P Gaussians on the manifold (:func:`tp_gmm_core.riemannian.gaussian_product`).

EM (Zeestraten et al., RA-L 2017, with the paper's E-step by default): responsibilities
from the product Gaussians (``e_step='product'``) or from the product of the per-frame
likelihoods (``'per_frame'``); the M-step takes, per component and frame, the weighted
Karcher mean of the local datapoints and their covariance in its tangent space, plus
``reg_covar`` on the diagonal. Quaternions enter only through hemisphere-blind maps, so data
with some quaternions negated gives the same model.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _em as em
from . import quaternion as quat
from ._frame_mixture import _FrameMixtureModel
from ._linalg import symmetrized
from ._validation import (
    as_float_array,
    check_choice,
    check_random_state,
    check_spd,
)
from .base import model_options
from .frames import validate_frames
from .gmm import logsumexp
from .model_io import register_model_type
from .products import PoseProducts
from .retrieval import frame_runs as _frame_runs
from .riemannian import (
    ManifoldGaussianMixture,
    check_points,
    log_gaussian,
    log_map,
    weighted_covariance,
    weighted_mean,
)

__all__ = ['DIM_NAMES', 'N_EUCLIDEAN', 'OUTPUT_NAMES', 'PoseTPGMM', 'covariance_in_base_axes',
           'validate_pose_frames']

N_EUCLIDEAN = 4
"""Euclidean dimensions of a datapoint: ``[t, x, y, z]`` (the frames act on these)."""
DIM_NAMES = ('t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw')
"""Default names of the D = 8 ambient dimensions (the model file's ``dim_names``)."""
OUTPUT_NAMES = ('x', 'y', 'z', 'qx', 'qy', 'qz', 'qw')
"""What :meth:`PoseTPGMM.reproduce` returns per step; its covariance is over the tangent
``(x, y, z, rx, ry, rz)``: position in the base frame, rotation vector in the tool frame."""
ROTATION_TOL = 1e-6
"""Largest accepted ``|R^T R - I|`` entry of a frame's rotation block."""

Callback = Callable[[int, float], None]


def validate_pose_frames(A: ArrayLike, b: ArrayLike, *, n_frames: int | None = None,
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Frames for a pose model: :func:`~tp_gmm_core.frames.validate_frames` over ``[t, x, y, z]``
    plus a proper rotation in every ``A[..., 1:, 1:]``.

    Parameters
    ----------
    A : array_like, shape (..., P, 4, 4)
    b : array_like, shape (..., P, 4)
    n_frames : int, optional
        Expected P.

    Raises
    ------
    ValueError
        On a wrong shape, NaN/inf, a singular frame, or a rotation block that is not a
        rotation (not orthonormal within 1e-6, or a reflection).
    """
    A_arr, b_arr = validate_frames(A, b, n_dims=N_EUCLIDEAN, n_frames=n_frames)
    R = A_arr[..., 1:, 1:]
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))
    if np.any(err > ROTATION_TOL):
        raise ValueError(f'{int(np.sum(err > ROTATION_TOL))} frame(s) have a block A[1:, 1:] '
                         f'that is not a rotation (max |R^T R - I| = {err.max():.3g}); a pose '
                         'model needs A = blkdiag(1, R) with R a rotation '
                         '(tp_gmm_core.frames.object_frame)')
    if np.any(np.linalg.det(R) < 0):
        raise ValueError('a frame rotation block A[1:, 1:] is a reflection (determinant -1)')
    return A_arr, b_arr


def _to_local(X: NDArray[np.float64], A_inv: NDArray[np.float64], b: NDArray[np.float64],
              q_frames: NDArray[np.float64]) -> NDArray[np.float64]:
    """Datapoints (n, 8) seen from their frames (A_inv (n, P, 4, 4), ...) -> (n, P, 8)."""
    e = N_EUCLIDEAN
    out = np.empty((*b.shape[:2], e + 4))
    out[..., :e] = np.matmul(A_inv, (X[:, None, :e] - b)[..., None])[..., 0]
    out[..., e:] = quat.multiply(quat.conjugate(q_frames), X[:, None, e:])
    return out


class _PreparedData:
    """Datapoints, their frames grouped in runs, and the datapoints seen from every frame."""

    def __init__(self, X: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
                 chunk_size: int) -> None:
        self.X, self.n, self.chunk_size = X, X.shape[0], chunk_size
        self.run, self.A_runs, self.b_runs = _frame_runs(A, b)
        self.A_inv_runs = np.linalg.inv(self.A_runs)
        self.q_runs = quat.from_rotation_matrix(self.A_runs[..., 1:, 1:])
        self.log_det_a = np.linalg.slogdet(self.A_runs)[1]             # (S, P)
        self.local = np.empty((self.n, A.shape[1], N_EUCLIDEAN + 4))
        for sl in self.chunks():
            r = self.run[sl]
            self.local[sl] = _to_local(X[sl], self.A_inv_runs[r], self.b_runs[r], self.q_runs[r])

    def chunks(self):
        for start in range(0, self.n, self.chunk_size):
            yield slice(start, min(start + self.chunk_size, self.n))


@register_model_type
@model_options
class PoseTPGMM(_FrameMixtureModel):
    """Task-parameterized GMM on R^4 x S^3 (time, position, orientation), fitted by EM.

    Parameters
    ----------
    n_components : int
        Number of components K.
    reg_covar : float
        Added to the diagonal of every frame covariance after each M-step (s^2, m^2 and
        rad^2 alike).
    max_iter : int
        Maximum EM iterations.
    tol : float
        Convergence threshold on the change of the mean log-likelihood per datapoint.
    init : {'time', 'kmeans'}
        ``'time'``: K equal time bins (deterministic). ``'kmeans'``: k-means on the
        frame-stacked local data, orientations as rotation vectors at each frame's mean.
    n_init : int
        Restarts with ``'kmeans'``; the fit with the highest final log-likelihood is kept.
    random_state : int, numpy Generator or None
        Seed of the k-means initialisation.
    e_step : {'product', 'per_frame'}
        Responsibilities from the likelihood of the product Gaussians (the paper's E-step)
        or from the product of the per-frame likelihoods.
    covariance_type : {'full', 'time_coupled'}
        ``'full'``: any 7 x 7 covariance (Zeestraten et al.). ``'time_coupled'``: position and
        orientation are independent given time in every frame (each correlated with time
        only), the maximum-likelihood estimate under that constraint
        (``Sigma_po = Sigma_pt Sigma_tt^-1 Sigma_to``). It has 9 fewer parameters per
        component and frame, and it stops correlations between position and orientation
        that a handful of demonstrations happen to show from steering the product in new
        situations (see the approach-and-place benchmark). GMR on time is unaffected.
    chunk_size : int
        Datapoints per E-step chunk (bounds memory).
    verbose : int
        ``> 0`` prints each iteration's log-likelihood to stderr.
    warm_start : bool
        If True and the model is fitted, ``fit`` continues EM from the fitted parameters (one
        run; ``init`` is then ignored), e.g. to fold a new demonstration into a served model.
        K and P must match.

    Attributes
    ----------
    priors_ : ndarray, shape (K,)
    means_ : ndarray, shape (K, P, 8)
        ``Z^mu``: ``[t, x, y, z, qx, qy, qz, qw]`` of each component seen from each frame
        (quaternion with ``w >= 0``).
    covariances_ : ndarray, shape (K, P, 7, 7)
        ``Z^Sigma`` in the tangent space at ``Z^mu``: ``[t, x, y, z, rx, ry, rz]``.
    converged_, n_iter_, lower_bound_, log_likelihood_trace_, n_components_, n_frames_,
    dim_names_
        As for :class:`~tp_gmm_core.TPGMM`; ``n_features_in_`` is 8.

    Notes
    -----
    Within the :class:`~tp_gmm_core.base.TaskParameterizedModel` contract: the frames act on
    ``[t, x, y, z]`` (:attr:`frame_dims` = 4 while D = 8), retrievals give poses
    (``'poses'`` in :attr:`capabilities`: means (T, 7) ``[x, y, z, qx, qy, qz, qw]``,
    covariances (T, 6, 6) in the tangent space at the mean), and :meth:`product` returns a
    :class:`~tp_gmm_core.riemannian.ManifoldGaussianMixture`.
    """

    model_type = 'PoseTPGMM'
    capabilities = frozenset({'products', 'likelihood', 'bic', 'poses', 'fit_progress',
                              'warm_start'})
    retrievals = ('lqt', 'product-gmr')
    _stored_options = ('e_step', 'covariance_type', 'chunk_size', 'warm_start')
    _repr_options = ('e_step',)
    frame_dims: ClassVar[int] = N_EUCLIDEAN
    """Size of each frame's ``A`` (4: ``[t, x, y, z]``), where a :class:`TPGMM`'s is its D."""
    _PRODUCTS: ClassVar[type] = PoseProducts
    _RELEVANCE_DIMS: ClassVar[slice] = slice(1, 4)      # the positions, not the rotation

    # Options (documented above) besides those of _FrameMixtureModel, whose chunk_size
    # default this class lowers.
    chunk_size: int = 4096
    covariance_type: Literal['full', 'time_coupled'] = 'full'

    # ----------------------------------------------------------------- options
    def _check_options(self) -> None:
        super()._check_options()
        check_choice(self.covariance_type, 'covariance_type', ('full', 'time_coupled'))

    @staticmethod
    def _check_data(X: ArrayLike) -> NDArray[np.float64]:
        X_arr = as_float_array(X, 'X', ndim=2)
        if X_arr.shape[1] != N_EUCLIDEAN + 4:
            raise ValueError('X must have 8 columns [t, x, y, z, qx, qy, qz, qw], got '
                             f'{X_arr.shape[1]}')
        return check_points(X_arr, N_EUCLIDEAN, 'X')

    @staticmethod
    def _validate_frames(A: NDArray[np.float64], b: NDArray[np.float64],
                         n_dims: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return validate_pose_frames(A, b)

    def _validate_reproduce_frames(self, A: ArrayLike, b: ArrayLike,
                                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return validate_pose_frames(A, b, n_frames=self.n_frames_)

    # --------------------------------------------------------------------- fit
    def fit(self, X: ArrayLike, A: ArrayLike, b: ArrayLike, *, lengths: ArrayLike | None = None,
            dim_names: Sequence[str] | None = None,
            callback: Callback | None = None) -> PoseTPGMM:
        """Fit the model with EM on R^4 x S^3.

        Parameters
        ----------
        X : array_like, shape (N, 8)
            Datapoints ``[t, x, y, z, qx, qy, qz, qw]``; quaternions unit length (within
            1e-3, then normalised), either sign.
        A : array_like, shape (N, P, 4, 4) or (P, 4, 4)
            Frames over ``[t, x, y, z]``; ``A[..., 1:, 1:]`` is the frame's rotation.
        b : array_like, shape (N, P, 4) or (P, 4)
        lengths : array_like of int, optional
            Lengths of the consecutive demonstrations in ``X``.
        dim_names : sequence of 8 str, optional
            Default :data:`DIM_NAMES`.
        callback : callable, optional
            ``callback(iteration, log_likelihood)`` after initialisation and every M-step.

        Returns
        -------
        self : PoseTPGMM

        Raises
        ------
        ValueError
            On bad shapes, NaN/inf, non-unit quaternions, frames that are singular or whose
            rotation block is not a rotation, fewer datapoints than components, or a
            component that loses all its datapoints (:class:`EmptyComponentError`).
        """
        self._check_options()
        X_arr, A_arr, b_arr, lengths_arr = self._check_fit_inputs(X, A, b, lengths,
                                                                  self.n_components)
        names = list(DIM_NAMES) if dim_names is None else self._check_dim_names(dim_names, 8)
        data = _PreparedData(X_arr, A_arr, b_arr, self.chunk_size)
        warm = self._warm_start_params(data.local.shape[1], X_arr.shape[1])
        if warm is not None:
            best = self._em(data, warm, callback, 0)
        else:
            rng = check_random_state(self.random_state)
            best = em.best_run(self._em(data, self._m_step(data, self._initial_resp(data, rng),
                                                        None, iteration=0), callback, restart)
                               for restart in range(self._n_restarts()))
        self.priors_, self.means_, self.covariances_ = best.params
        self._set_em_result(best)
        self._set_fit_data(X_arr, A_arr, lengths_arr, names)
        return self

    def _initial_resp(self, data: _PreparedData, rng: np.random.Generator) -> NDArray[np.float64]:
        k = self.n_components
        if self.init == 'time':
            labels = em.time_bin_labels(data.X[:, 0], k)
        else:
            e = N_EUCLIDEAN
            feats = []
            for j in range(data.local.shape[1]):
                pts = data.local[:, j]
                centre = weighted_mean(pts, np.ones(data.n), e)
                feats.append(log_map(centre, pts, e))
            labels = em.kmeans(np.concatenate(feats, axis=1), k, rng)
        resp = np.zeros((data.n, k))
        resp[np.arange(data.n), labels] = 1.0
        return resp

    def _em(self, data: _PreparedData, params, callback: Callback | None,
            restart: int) -> em.EMRun:
        """EM from ``params`` (the last iterate is kept; Karcher means start from the last)."""
        return em.run_em(params, lambda p: self._e_step(data, p),
                         lambda log_resp, p, it: self._m_step(data, np.exp(log_resp), p[1],
                                                              iteration=it),
                         max_iter=self.max_iter, tol=self.tol,
                         report=em.progress(self, 'mean log-likelihood', restart, callback))

    def _m_step(self, data: _PreparedData, resp: NDArray[np.float64],
                previous_means: NDArray[np.float64] | None, iteration: int):
        """Priors, Karcher means (K, P, 8), tangent covariances (K, P, 7, 7) from resp (N, K)."""
        nk = resp.sum(axis=0)
        em.check_no_empty_component(nk, data.n, iteration, advice='lower n_components (now '
                                    f'{self.n_components}) or add demonstrations')
        k, p, e = resp.shape[1], data.local.shape[1], N_EUCLIDEAN
        means = np.empty((k, p, e + 4))
        covs = np.empty((k, p, e + 3, e + 3))
        w = resp.T
        for j in range(p):
            init = None if previous_means is None else previous_means[:, j]
            means[:, j] = weighted_mean(data.local[:, j], w, e, init=init)
            covs[:, j] = weighted_covariance(data.local[:, j], w, means[:, j], e)
        covs += self.reg_covar * np.eye(e + 3)
        if self.covariance_type == 'time_coupled':
            _couple_through_time(covs)
        return nk / data.n, means, covs

    def _e_step(self, data: _PreparedData, params) -> tuple[float, NDArray[np.float64]]:
        """Mean log-likelihood per datapoint and log-responsibilities (N, K)."""
        log_prob = self._log_prob(data, params, self.e_step)
        log_norm = logsumexp(log_prob, axis=1)
        return float(np.mean(log_norm)), log_prob - log_norm[:, None]

    @staticmethod
    def _log_prob(data: _PreparedData, params, e_step: str) -> NDArray[np.float64]:
        """log(pi_i p_i(xi_n)) (N, K) for the product (paper) or per-frame E-step."""
        priors, means, covs = params
        e = N_EUCLIDEAN
        log_pi = np.log(priors)
        out = np.empty((data.n, priors.shape[0]))
        if e_step == 'per_frame':
            chol_inv = np.linalg.inv(check_spd(covs, 'frame covariances'))
            for sl in data.chunks():
                ll = log_gaussian(data.local[sl][:, None], means, chol_inv, e)       # (n, K, P)
                out[sl] = log_pi + ll.sum(-1) - data.log_det_a[data.run[sl]].sum(-1)[:, None]
            return out
        prod_means, prod_covs = PoseProducts(means, covs)(data.A_runs, data.b_runs)
        chol_inv = np.linalg.inv(check_spd(prod_covs, 'product covariances'))   # (S, K, 7, 7)
        for sl in data.chunks():
            r = data.run[sl]
            out[sl] = log_pi + log_gaussian(data.X[sl][:, None], prod_means[r], chol_inv[r], e)
        return out

    # ------------------------------------------------------------ reproduction
    def product(self, A: ArrayLike, b: ArrayLike, *, validate: bool = True,
                init: ManifoldGaussianMixture | ArrayLike | None = None,
                frame_relevance: float = 0.0) -> ManifoldGaussianMixture:
        """The K product Gaussians on R^4 x S^3 for one set of frames, or one per step.

        Parameters
        ----------
        A : array_like, shape (P, 4, 4) or (T, P, 4, 4)
        b : array_like, shape (P, 4) or (T, P, 4)
        validate : bool
            Check shapes, finiteness, invertibility and rotation blocks (default); ``False``
            for frames already checked with :func:`validate_pose_frames`.
        init : ManifoldGaussianMixture or array_like of shape (K, 8), optional
            Where the Gauss-Newton iterations start: typically the products for the
            previous frames when a frame has moved a little (two or three steps instead of
            about five). The result is the same to within the iterations' tolerance.
        frame_relevance : float
            Exponent of the frames' relevance weights from their position blocks
            (:func:`~tp_gmm_core.products.frame_relevance`; 0, the default: no weights).

        Returns
        -------
        ManifoldGaussianMixture
            weights (K,), means (K, 8) ``[t, x, y, z, qx, qy, qz, qw]``, covariances
            (K, 7, 7) in the tangent space at each mean; batched: (T, K, 8), (T, K, 7, 7).
        """
        self._check_fitted()
        k, p, _ = self.means_.shape
        if validate:
            A_arr, b_arr = validate_pose_frames(A, b, n_frames=p)
        else:
            A_arr, b_arr = np.asarray(A, dtype=np.float64), np.asarray(b, dtype=np.float64)
        batched = A_arr.ndim == 4
        A4 = A_arr if batched else A_arr[None]
        b3 = b_arr if batched else b_arr[None]
        start = None
        if init is not None:
            start = np.asarray(getattr(init, 'means', init), dtype=np.float64)
            if start.shape[-2:] != (k, N_EUCLIDEAN + 4) or start.ndim > (3 if batched else 2):
                raise ValueError(f'init must be the products of this model (means of shape '
                                 f'({k}, 8)), got means of shape {start.shape}')
            start = start if start.ndim == 3 else start[None]
        mean, cov = self._products_kernel(frame_relevance)(A4, b3, init=start)
        if not batched:
            mean, cov = mean[0], cov[0]
        return ManifoldGaussianMixture(self.priors_, mean, cov, N_EUCLIDEAN, validate=False)

    def reproduce(self, t: ArrayLike, A: ArrayLike, b: ArrayLike, *,
                  covariance: Literal['eq3', 'total'] = 'eq3', start: ArrayLike | None = None,
                  start_duration: float | None = None,
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """GMR on R^3 x S^3 given time, for constant or moving frames (the products, then GMR).

        Parameters
        ----------
        t : array_like, shape (T,)
        A : array_like, shape (P, 4, 4) or (T, P, 4, 4)
        b : array_like, shape (P, 4) or (T, P, 4)
        covariance : {'eq3', 'total'}
            See :meth:`ManifoldGaussianMixture.condition`.
        start : array_like, shape (3,), optional
            Where the tool point starts at ``t[0]`` (blended out as for
            :meth:`TPGMM.reproduce`); :meth:`retriever` takes an orientation too.
        start_duration : float, optional
            Seconds of the start blend.

        Returns
        -------
        means : ndarray, shape (T, 7)
            ``[x, y, z, qx, qy, qz, qw]``: position (base frame) and unit quaternion (w >= 0).
        covariances : ndarray, shape (T, 6, 6)
            Tangent covariance at the mean: position (m^2, base-frame axes) and body-frame
            rotation vector (rad^2, tool axes); see :func:`covariance_in_base_axes`.
        """
        return self._reproduce('product-gmr', t, A, b, start, start_duration,
                               {'covariance': covariance})

    def _duration_estimate(self) -> float:
        """The end of the demonstrated time axis; for a model file without it, the end of the
        time span the components cover (centre + 1.5 sd in frame 0), a few percent short."""
        fitted = super()._duration_estimate()
        if fitted is not None:
            return fitted
        return float(np.max(self.means_[:, 0, 0] + 1.5 * np.sqrt(self.covariances_[:, 0, 0, 0])))

    # ----------------------------------------------------------------- scoring
    def score_samples(self, X: ArrayLike, A: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Log-likelihood of each datapoint under the product mixture at its frames, shape (N,)."""
        self._check_fitted()
        X_arr, A_arr, b_arr, _ = self._check_fit_inputs(X, A, b, None, 1)
        if A_arr.shape[1] != self.n_frames_:
            raise ValueError(f'{A_arr.shape[1]} frames given, the model has P = {self.n_frames_}')
        data = _PreparedData(X_arr, A_arr, b_arr, self.chunk_size)
        log_prob = self._log_prob(data, (self.priors_, self.means_, self.covariances_), 'product')
        return logsumexp(log_prob, axis=1)

    def score(self, X: ArrayLike, A: ArrayLike, b: ArrayLike) -> float:
        """Mean log-likelihood per datapoint (product mixture)."""
        return float(np.mean(self.score_samples(X, A, b)))

    def bic(self, X: ArrayLike, A: ArrayLike, b: ArrayLike) -> float:
        """``-2 log L + n_params log N`` (lower is better).

        ``n_params = K - 1 + K P (7 + 28)`` (tangent dimension 7), or ``K - 1 + K P (7 + 19)``
        with ``covariance_type='time_coupled'`` (the 9 position-orientation terms are implied).
        """
        k, p, _ = self.dims
        n = np.asarray(X).shape[0]
        per_frame = 7 + (28 if self.covariance_type == 'full' else 19)
        n_params = (k - 1) + k * p * per_frame
        return float(-2.0 * self.score(X, A, b) * n + n_params * np.log(n))

    # ------------------------------------------------------------------- files
    def _get_state(self):
        params = {**self._common_params(), 'e_step': self.e_step,
                  'covariance_type': self.covariance_type, 'chunk_size': int(self.chunk_size),
                  'warm_start': bool(self.warm_start)}
        return (params, *self._mixture_state())

    @classmethod
    def _from_state(cls, header: Mapping[str, Any],
                    arrays: Mapping[str, NDArray[np.float64]]) -> PoseTPGMM:
        k, p, d = header['n_components'], header['n_frames'], header['n_dims']
        if d != N_EUCLIDEAN + 4:
            raise ValueError('a PoseTPGMM has n_dims = 8 ([t, x, y, z, qx, qy, qz, qw]), the '
                             f'header says {d}')
        priors, means, covs = cls._stored_mixture(arrays, k, (k, p, 8), (k, p, 7, 7),
                                                  f'K={k}, P={p}')
        # Within the tolerance is not unit: the products (quaternion products of these means)
        # are published as they come out. Those unit to round-off are kept bit for bit.
        unit = check_points(means, N_EUCLIDEAN, 'means')
        off = np.abs(np.linalg.norm(means[..., N_EUCLIDEAN:], axis=-1) - 1.0) > 1e-14
        means = np.where(off[..., None], unit, means)
        check_spd(covs, 'covariances')
        return cls._from_mixture(header, arrays, (priors, means, covs))

    def _fitted_sizes(self) -> str:
        return f'P={self.n_frames_}'


def _couple_through_time(covs: NDArray[np.float64]) -> None:
    """Set ``Sigma_po = Sigma_pt Sigma_tt^-1 Sigma_to`` in place (covs (..., 7, 7)).

    The maximum-likelihood covariance with position independent of orientation given time
    (a decomposable Gaussian graphical model: the (t, p) and (t, o) blocks are kept as
    estimated). Positive definite whenever those two blocks are.
    """
    implied = covs[..., 1:4, 0:1] @ covs[..., 0:1, 4:7] / covs[..., 0:1, 0:1]
    covs[..., 1:4, 4:7] = implied
    covs[..., 4:7, 1:4] = np.swapaxes(implied, -1, -2)


def covariance_in_base_axes(means: ArrayLike, covariances: ArrayLike) -> NDArray[np.float64]:
    """Covariances (T, 6, 6) of :meth:`PoseTPGMM.reproduce` with the rotation block in base axes.

    ``reproduce`` gives rotation vectors in the tool frame at the mean (``q ⊗ exp(w)``); a
    ``geometry_msgs/PoseWithCovariance`` wants rotations about the fixed base axes
    (``exp(w') ⊗ q``, ``w' = R(q) w``). Returns ``J C J^T`` with ``J = blkdiag(I_3, R(q))``.
    """
    mu = as_float_array(means, 'means', ndim=2, shape=(None, 7))
    cov = as_float_array(covariances, 'covariances', shape=(mu.shape[0], 6, 6))
    J = np.zeros((mu.shape[0], 6, 6))
    J[:, :3, :3] = np.eye(3)
    J[:, 3:, 3:] = quat.to_rotation_matrix(quat.check_quaternions(mu[:, 3:], 'mean quaternions'))
    out = J @ cov @ np.swapaxes(J, -1, -2)
    return symmetrized(out)
