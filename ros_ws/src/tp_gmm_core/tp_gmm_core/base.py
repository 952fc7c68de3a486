"""What every task-parameterized model shares: input checks, what it offers, files.

A model is fitted on datapoints ``X`` (N, D) with time in column 0 and task parameters
``A`` (N, P, n, n), ``b`` (N, P, n) (one set of P frames per datapoint, acting on the first
``n = frame_dims`` dimensions: all D of a Euclidean model, ``[t, x, y, z]`` of a pose model),
and retrieves the other dimensions given time and new frames. It declares what it offers
(:attr:`TaskParameterizedModel.capabilities`, :data:`~tp_gmm_core.retrieval.CAPABILITIES`)
and the retrievals it serves (:attr:`~TaskParameterizedModel.retrievals`,
:meth:`~TaskParameterizedModel.retriever`): TP-GMM, the pose model and the three baselines
all follow it, so the same nodes can train, save, load and serve any of them without
probing their types.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import model_io
from ._em import EMRun
from ._validation import (
    as_float_array,
    check_choice,
    check_lengths,
    check_number,
    check_positive_int,
    check_random_state,
)
from .frames import validate_frames
from .retrieval import Retriever, RobotState, make_retriever

__all__ = ['TaskParameterizedModel', 'default_dim_names', 'model_options']

_Model = TypeVar('_Model', bound='TaskParameterizedModel')
_Class = TypeVar('_Class', bound=type)


def model_options(cls: _Class) -> _Class:
    """Class decorator of every model: its annotated class attributes are its options.

    Each option is declared once, with its type and default, as a field of a
    :func:`dataclasses.dataclass`; the generated ``__init__`` has scikit-learn's explicit
    signature (the options of the bases first, every option but ``n_components``
    keyword-only) and stores the options as given (checked by ``fit``). A model compares by
    identity and has its own ``repr``, so the dataclass makes neither.
    """
    return dataclass(eq=False, repr=False, kw_only=True)(cls)


def default_dim_names(n_dims: int) -> list[str]:
    """``['t', 'x', 'y', 'z']`` for D = 4, ``['t', 'x1', ...]`` otherwise."""
    if n_dims == 4:
        return ['t', 'x', 'y', 'z']
    return ['t'] + [f'x{i}' for i in range(1, n_dims)]


@model_options
class TaskParameterizedModel:
    """Base class of TP-GMM and the baselines (not used directly).

    It holds what every model shares, as scikit-learn's ``BaseMixture`` does: the options
    common to all (declared here, checked by :meth:`_check_options`), the input checks, the
    reproduce contract and the model file's common fields.

    Parameters
    ----------
    n_components : int
        Components K (of what, each model says; the paper uses 6).
    reg_covar : float
        Added to the diagonal of every covariance after each M-step (squared data units;
        keeps them positive definite).
    max_iter : int
        Maximum EM iterations (of each initialisation, and of each EM where a model runs
        several).
    tol : float
        EM stops when an iteration changes its objective, the mean log-likelihood per
        datapoint, by less than this.
    init : {'time', 'kmeans'}
        ``'time'``: K equal time bins (deterministic); ``'kmeans'``: k-means (on which data,
        each model says).
    n_init : int
        Restarts of ``'kmeans'``; the one of highest objective is kept (``'time'`` runs once).
    random_state : int, numpy Generator or None
        Seed of the k-means initialisation.
    """

    model_type: ClassVar[str] = ''
    capabilities: ClassVar[frozenset[str]] = frozenset({'positions'})
    """What the model offers (:data:`tp_gmm_core.retrieval.CAPABILITIES`): the nodes and the
    model selection ask this, never the model's type."""
    retrievals: ClassVar[tuple[str, ...]] = ('lqt', 'model')
    """The retrieval methods the model serves (:mod:`tp_gmm_core.retrieval`), the default
    first."""
    _init_choices: ClassVar[tuple[str, ...]] = ('time', 'kmeans')
    """The accepted values of the ``init`` option."""
    _stored_options: ClassVar[tuple[str, ...]] = ()
    """The class's own options (besides the common ones) that its model files store."""
    _repr_options: ClassVar[tuple[str, ...]] = ('init',)
    """The options ``repr`` shows after ``n_components``."""

    # The options every model has, with the defaults of all of them (documented by each model).
    n_components: int = field(default=6, kw_only=False)   # the one positional option
    reg_covar: float = 1e-6
    max_iter: int = 200
    tol: float = 1e-4
    init: Literal['time', 'kmeans'] = 'time'
    n_init: int = 1
    random_state: int | np.random.Generator | None = None

    # ----------------------------------------------------------------- options
    def _check_options(self) -> None:
        """Check the options every model shares (subclasses extend it with theirs)."""
        for name in ('n_components', 'max_iter', 'n_init'):
            check_positive_int(getattr(self, name), name)
        for name in ('reg_covar', 'tol'):
            check_number(getattr(self, name), name)
        check_choice(self.init, 'init', self._init_choices)
        check_random_state(self.random_state)

    def _n_restarts(self) -> int:
        """Initialisations to run: ``n_init`` for the random ``'kmeans'``, else one."""
        return self.n_init if self.init == 'kmeans' else 1

    # ------------------------------------------------------------------ inputs
    @classmethod
    def _check_fit_inputs(cls, X: ArrayLike, A: ArrayLike, b: ArrayLike, lengths: ArrayLike | None,
                          n_components: int,
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                                     NDArray[np.int64]]:
        """Cast and check ``X`` (N, D), ``A`` (N, P, D, D) or (P, D, D), ``b`` likewise, and
        the lengths (the datapoints by :meth:`_check_data`, the frames by
        :meth:`_validate_frames`)."""
        X = cls._check_data(X)
        n = X.shape[0]
        A_arr = as_float_array(A, 'A', ndim=(3, 4))
        b_arr = as_float_array(b, 'b', ndim=(2, 3))
        if A_arr.ndim == 3:  # constant frames for every datapoint
            A_arr = np.broadcast_to(A_arr, (n, *A_arr.shape))
        if b_arr.ndim == 2:
            b_arr = np.broadcast_to(b_arr, (n, *b_arr.shape))
        if A_arr.shape[0] != n or b_arr.shape[0] != n:
            raise ValueError(f'A and b must have one set of frames per datapoint: X has {n} rows, '
                             f'A has {A_arr.shape[0]}, b has {b_arr.shape[0]}')
        A_arr, b_arr = cls._validate_frames(A_arr, b_arr, X.shape[1])
        lengths_arr = check_lengths(lengths, n)
        if n < n_components:
            raise ValueError(f'{n} datapoints are fewer than n_components={n_components}; '
                             'record more data or lower n_components')
        if np.ptp(X[:, 0]) == 0:
            raise ValueError('the time column X[:, 0] is constant; column 0 must hold time '
                             '(or phase)')
        return X, A_arr, b_arr, lengths_arr

    @staticmethod
    def _check_data(X: ArrayLike) -> NDArray[np.float64]:
        """Datapoints ``X`` (N, D), time in column 0 (a model of other datapoints overrides it)."""
        X = as_float_array(X, 'X', ndim=2)
        d = X.shape[1]
        if d < 2:
            raise ValueError('X must have time in column 0 and at least one more column, '
                             f'got D = {d}')
        return X

    @staticmethod
    def _validate_frames(A: NDArray[np.float64], b: NDArray[np.float64],
                         n_dims: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-datapoint frames A (N, P, D, D), b (N, P, D) for datapoints of D dimensions."""
        return validate_frames(A, b, n_dims=n_dims)

    def _check_reproduce_inputs(self, t: ArrayLike, A: ArrayLike, b: ArrayLike,
                                ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                           NDArray[np.float64]]:
        """``t`` (T,), ``A`` (P, D, D) or (T, P, D, D),
        ``b`` (P, D) or (T, P, D) -> per-step frames."""
        self._check_fitted()
        p, d = self.n_frames_, self.frame_dims
        t_arr = as_float_array(t, 't', ndim=(0, 1)).reshape(-1)
        A_arr, b_arr = self._validate_reproduce_frames(A, b)
        steps = t_arr.shape[0]
        if A_arr.ndim == 3:
            A_arr = np.broadcast_to(A_arr, (steps, p, d, d))
        elif A_arr.shape[0] != steps:
            raise ValueError(f'per-step frames A must have T = {steps} rows to match t, '
                             f'got {A_arr.shape[0]}')
        if b_arr.ndim == 2:
            b_arr = np.broadcast_to(b_arr, (steps, p, d))
        elif b_arr.shape[0] != steps:
            raise ValueError(f'per-step frames b must have T = {steps} rows to match t, '
                             f'got {b_arr.shape[0]}')
        return t_arr, A_arr, b_arr

    def _validate_reproduce_frames(self, A: ArrayLike, b: ArrayLike,
                                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Frames (P, n, n) or (T, P, n, n) for a retrieval of this fitted model."""
        return validate_frames(A, b, n_dims=self.frame_dims, n_frames=self.n_frames_)

    @staticmethod
    def _check_dim_names(dim_names: Sequence[str] | None, n_dims: int) -> list[str]:
        if dim_names is None:
            return default_dim_names(n_dims)
        names = [str(n) for n in dim_names]
        if len(names) != n_dims:
            raise ValueError(f'dim_names must give {n_dims} names (time first), got {len(names)}')
        return names

    def _check_fitted(self) -> None:
        if not hasattr(self, 'dim_names_'):
            raise ValueError(f'this {type(self).__name__} is not fitted yet; call fit(X, A, b) '
                             'or load a model file')

    @property
    def dims(self) -> tuple[int, int, int]:
        """``(K, P, D)`` of the fitted model: components, frames, dimensions (time included),
        i.e. ``(n_components_, n_frames_, n_features_in_)``.

        Raises
        ------
        ValueError
            If the model is not fitted.
        """
        self._check_fitted()
        return self.n_components_, self.n_frames_, self.n_features_in_

    @property
    def frame_dims(self) -> int:
        """Size ``n`` of each frame's ``A`` (n, n): the dimensions the frames act on (all D)."""
        self._check_fitted()
        return self.n_features_in_

    @property
    def movement_duration(self) -> float:
        """Duration (s) of the movement: the longest demonstration's, else from the model.

        The trainer stores the longest demonstration's duration as
        ``training_metadata_['t_max']``; without it a model estimates it
        (:meth:`_duration_estimate`, e.g. the end of the time span its components cover).

        Raises
        ------
        ValueError
            If neither tells it.
        """
        self._check_fitted()
        t_max = (getattr(self, 'training_metadata_', None) or {}).get('t_max')
        if (isinstance(t_max, (int, float)) and not isinstance(t_max, bool)
                and math.isfinite(t_max) and t_max > 0):
            return float(t_max)
        estimate = self._duration_estimate()
        if estimate is None or not math.isfinite(estimate) or estimate <= 0:
            raise ValueError('cannot tell the movement duration of this model; give a duration')
        return float(estimate)

    def _duration_estimate(self) -> float | None:
        """The movement duration from the fit, if the model can tell (s): the end of the
        demonstrated time axis (``t_max_``, stored in the model file)."""
        return getattr(self, 't_max_', None)

    # ---------------------------------------------------------------- retrieval
    def retriever(self, method: str | None = None, **options: Any) -> Retriever:
        """A :class:`~tp_gmm_core.retrieval.Retriever` of this fitted model.

        Parameters
        ----------
        method : str, optional
            One of :attr:`retrievals` (default: the first, the one the nodes serve).
        **options
            The retriever's keywords (see :mod:`tp_gmm_core.retrieval`).

        Raises
        ------
        ValueError
            If the model is not fitted, does not serve ``method`` or an option is bad.
        """
        self._check_fitted()
        return make_retriever(self, method, **options)

    def _gmr_method(self) -> str:
        """The model's first GMR retrieval (what :meth:`reproduce` uses)."""
        return next(m for m in self.retrievals if m != 'lqt')

    # --------------------------------------------------------------- subclass API
    def _get_state(self) -> tuple[dict[str, Any], dict[str, Any], dict[str, NDArray[np.float64]]]:
        """(params, fit info, arrays) to write to a model file."""
        raise NotImplementedError

    @classmethod
    def _from_state(cls, header: Mapping[str, Any],
                    arrays: Mapping[str, NDArray[np.float64]]) -> Any:
        """Rebuild and validate a fitted model from a file's header and arrays."""
        raise NotImplementedError

    def fit(self: _Model, X: ArrayLike, A: ArrayLike, b: ArrayLike, *,
            lengths: ArrayLike | None = None, dim_names: Sequence[str] | None = None) -> _Model:
        """Fit the model to demonstrations (what the model needs besides: its class notes).

        Parameters
        ----------
        X : array_like, shape (N, D)
            Datapoints ``[t, x]`` of all demonstrations, one after the other.
        A : array_like, shape (N, P, D, D) or (P, D, D)
        b : array_like, shape (N, P, D) or (P, D)
            Frames of every datapoint (constant frames may be given once).
        lengths : array_like of int, shape (M,), optional
            Lengths of the demonstrations (checked).
        dim_names : sequence of str, optional
            Names of the D dimensions, time first (stored in the model file).

        Returns
        -------
        self

        Raises
        ------
        ValueError
            On bad input (as :meth:`TPGMM.fit`), data the model cannot be fitted to, or a
            component that loses all its datapoints.
        """
        self._check_options()
        X_arr, A_arr, b_arr, lengths_arr = self._check_fit_inputs(X, A, b, lengths,
                                                                  self.n_components)
        names = self._check_dim_names(dim_names, X_arr.shape[1])
        self._fit(X_arr, A_arr, b_arr, lengths_arr)
        self._set_fit_data(X_arr, A_arr, lengths_arr, names)
        return self

    def _fit(self, X: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
             lengths: NDArray[np.int64]) -> None:
        """Set the fitted parameters from checked data (the models that use :meth:`fit`)."""
        raise NotImplementedError

    def reproduce(self, t: ArrayLike, A: ArrayLike, b: ArrayLike, *,
                  start: ArrayLike | None = None, start_duration: float | None = None,
                  **options: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Retrieve the movement given time, for constant or moving frames, by GMR.

        The model's GMR retrieval (the paper's; :meth:`retriever` gives the others).

        Parameters
        ----------
        t : array_like, shape (T,)
        A : array_like, shape (P, n, n) or (T, P, n, n)
        b : array_like, shape (P, n) or (T, P, n)
            Constant or per-step frames (``n`` = :attr:`frame_dims`).
        start : array_like, shape (d,), optional
            Where the movement starts at ``t[0]`` (e.g. the robot's measured position): the
            offset to the retrieved first point is blended out over ``start_duration``
            seconds (:class:`~tp_gmm_core.start.StartBlend`).
        start_duration : float, optional
            Seconds of the start blend (default
            :data:`~tp_gmm_core.start.DEFAULT_START_DURATION`).
        **options
            Keywords of the GMR retriever (e.g. ``covariance``).

        Returns
        -------
        means : ndarray, shape (T, D-1)
            The retrieved non-time dimensions (a pose model: position and unit quaternion).
        covariances : ndarray, shape (T, m, m)
            Their covariances in the tangent space (``m = D - 1`` for Euclidean models, 6 for
            a pose model: position, then body-frame rotation vector).
        """
        return self._reproduce(self._gmr_method(), t, A, b, start, start_duration, options)

    def _reproduce(self, method: str, t: ArrayLike, A: ArrayLike, b: ArrayLike,
                   start: ArrayLike | None, start_duration: float | None,
                   options: dict[str, Any]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if start_duration is not None:
            options = {**options, 'start_duration': start_duration}
        retriever = self.retriever(method, **options)
        state = None if start is None else RobotState(as_float_array(start, 'start', ndim=1))
        traj = retriever.path(t, A, b, start=state)
        return traj.means, traj.covariances

    def _retrieve(self, t: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Means (T, D-1) and covariances (T, D-1, D-1) for checked per-step frames."""
        raise NotImplementedError

    def _set_em_result(self, run: EMRun) -> None:
        """Set the fitted attributes of an EM run (kept parameters aside)."""
        self.converged_ = run.converged
        self.n_iter_ = len(run.trace) - 1
        self.lower_bound_ = run.objective
        self.log_likelihood_trace_ = run.trace

    def _set_fit_data(self, X: NDArray[np.float64], A: NDArray[np.float64],
                      lengths: NDArray[np.int64], dim_names: Sequence[str]) -> None:
        """Set the fitted attributes that describe the training data (last step of ``fit``)."""
        self.n_components_ = int(self.n_components)
        self.n_features_in_ = X.shape[1]
        self.n_frames_ = A.shape[1]
        self.n_demonstrations_ = int(lengths.shape[0])
        self.n_samples_fit_ = int(X.shape[0])
        self.dim_names_ = list(dim_names)
        self.t_max_ = float(X[:, 0].max())
        self.training_metadata_ = {}

    # ------------------------------------------------------------------- files
    def _common_params(self) -> dict[str, Any]:
        """The options every model writes to the header's ``params`` object."""
        return {'n_components': int(self.n_components), 'reg_covar': float(self.reg_covar),
                'max_iter': int(self.max_iter), 'tol': float(self.tol), 'init': self.init,
                'n_init': int(self.n_init),
                'random_state': self.random_state if isinstance(self.random_state, int) else None}

    def _em_state(self) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]]]:
        """The header's ``fit`` entries and the array of an EM result (:meth:`_set_em_result`)."""
        return ({**self._common_fit_info(), 'lower_bound': float(self.lower_bound_)},
                {'log_likelihood_trace': np.asarray(self.log_likelihood_trace_, dtype=np.float64)})

    def _common_fit_info(self) -> dict[str, Any]:
        """The fitted scalars every model writes to the header's ``fit`` object."""
        info = {'converged': bool(self.converged_), 'n_iter': int(self.n_iter_),  # type: ignore[attr-defined]
                'n_demonstrations': int(getattr(self, 'n_demonstrations_', 0)),
                'n_samples': int(getattr(self, 'n_samples_fit_', 0))}
        t_max = getattr(self, 't_max_', None)
        if t_max is not None and math.isfinite(t_max):
            info['t_max'] = float(t_max)          # the end of the demonstrated time axis
        selection = getattr(self, 'selection_', None)
        if selection is not None:   # how K was chosen (tp_gmm_core.selection)
            info['selection'] = selection if isinstance(selection, dict) else selection.to_json()
        return info

    @classmethod
    def _from_header(cls, header: Mapping[str, Any]) -> Any:
        """A model with the options stored in the header (the common ones and the class's
        ``_stored_options``, checked) and the fitted attributes every model shares; the
        class's ``_from_state`` adds its arrays."""
        params = dict(header.get('params', {}))
        try:
            kwargs = {key: params[key] for key in (*_COMMON_OPTIONS, *cls._stored_options)
                      if key in params}
            model = cls(header['n_components'], **kwargs)  # type: ignore[call-arg]
            model._check_options()
        except (TypeError, ValueError) as exc:
            raise ValueError(f'stored options are invalid: {exc}') from None
        model._restore_common(header)
        return model

    def _restore_common(self, header: Mapping[str, Any]) -> None:
        """Set the fitted attributes every model shares from a validated header."""
        fit_info = header.get('fit', {})
        self.converged_ = bool(fit_info.get('converged', False))
        self.n_iter_ = int(fit_info.get('n_iter', 0))
        self.n_components_ = int(header['n_components'])
        self.n_features_in_ = int(header['n_dims'])
        self.n_frames_ = int(header['n_frames'])
        self.n_demonstrations_ = int(fit_info.get('n_demonstrations', 0))
        self.n_samples_fit_ = int(fit_info.get('n_samples', 0))
        self.dim_names_ = list(header['dim_names'])
        t_max = fit_info.get('t_max')
        if isinstance(t_max, (int, float)) and not isinstance(t_max, bool) \
                and math.isfinite(t_max):
            self.t_max_ = float(t_max)
        self.training_metadata_ = dict(header.get('training', {}))
        selection = fit_info.get('selection')
        if isinstance(selection, dict):
            self.selection_ = selection

    def _restore_em_result(self, header: Mapping[str, Any],
                           arrays: Mapping[str, NDArray[np.float64]]) -> None:
        """Set what :meth:`_em_state` wrote (files without it load with it unknown)."""
        self.lower_bound_ = float(header.get('fit', {}).get('lower_bound', np.nan))
        self.log_likelihood_trace_ = arrays.get('log_likelihood_trace', np.zeros(0))

    def __repr__(self) -> str:
        options = ''.join(f', {name}={getattr(self, name)!r}' for name in self._repr_options)
        fitted = f', fitted {self._fitted_sizes()}' if hasattr(self, 'dim_names_') else ''
        return f'{type(self).__name__}(n_components={self.n_components}{options}{fitted})'

    def _fitted_sizes(self) -> str:
        """What ``repr`` shows of a fitted model."""
        return f'D={self.n_features_in_} P={self.n_frames_}'

    def save(self, path: str | os.PathLike[str], *,
             training: Mapping[str, Any] | None = None) -> Path:
        """Write the model file atomically (see :mod:`tp_gmm_core.model_io` for the format)."""
        self._check_fitted()
        return model_io.save_model(self, path, training=training)

    def to_bytes(self, *, training: Mapping[str, Any] | None = None) -> bytes:
        """The model file's bytes (for the model topic)."""
        self._check_fitted()
        return model_io.model_to_bytes(self, training=training)

    @classmethod
    def load(cls, source: str | os.PathLike[str] | bytes) -> Any:
        """Load a model of this class from a file path or bytes;
        :class:`ValueError` on a bad file."""
        return model_io.load_model(source, expected_type=cls)


_COMMON_OPTIONS = tuple(f.name for f in fields(TaskParameterizedModel) if f.name != 'n_components')
"""The options every model has besides ``n_components`` (stored in every model file)."""
