"""The retrieval protocol: what a model offers and the one interface every retrieval has.

A model declares what it offers in :attr:`~tp_gmm_core.base.TaskParameterizedModel.capabilities`
(:data:`CAPABILITIES`) and which retrievals it serves (``retrievals``, the first its
default); ``model.retriever(method, **options)`` makes one. Every retriever answers

* :meth:`Retriever.products` the Eq. 5 products for the frames (what a node publishes), or
  None for a model without products;
* :meth:`Retriever.path` the movement at given times as a :class:`Trajectory`, optionally from
  a :class:`RobotState` (where the robot is);
* :meth:`Retriever.step` the control loop's fast path: the trajectory at ``t`` and ``t + h``,
  given the state the command comes from.

Both take the products computed for the same frames (``products=``), so that what a
reproducer commands is computed from what it publishes.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_float_array
from .trajectory import RobotState, Trajectory

__all__ = ['CAPABILITIES', 'Retriever', 'check_method', 'check_times']

CAPABILITIES = {
    'products': 'Eq. 5 products of its components for given frames (model.product)',
    'likelihood': 'log-likelihood of datapoints (score, score_samples)',
    'bic': 'Bayesian information criterion (bic)',
    'fit_progress': 'fit(..., callback=) reports every EM iteration (progress, a way to stop)',
    'warm_start': 'fit continues from the fitted parameters with warm_start=True '
                  '(tp_gmm_core.incremental.fold_in: a new demonstration without retraining)',
    'positions': 'retrieves positions [x, y, z] given time',
    'poses': 'retrieves positions and orientations [x, y, z, qx, qy, qz, qw] given time',
}
"""What a model may offer, by name (a model's ``capabilities`` is a subset)."""


def check_method(model: Any, method: str | None) -> str:
    """The retrieval ``method`` (None: the model's default), or ValueError naming the accepted
    ones."""
    methods = tuple(getattr(model, 'retrievals', ()))
    if not methods:
        raise ValueError(f'{type(model).__name__} serves no retrieval')
    if method is None:
        return methods[0]
    if method not in methods:
        raise ValueError(f'{type(model).__name__} serves the retrievals '
                         f"{', '.join(repr(m) for m in methods)}; got {method!r}")
    return method


def check_times(t: ArrayLike) -> NDArray[np.float64]:
    """Times (T,) as finite floats, non-decreasing."""
    t_arr = as_float_array(t, 't', ndim=(0, 1)).reshape(-1)
    if t_arr.size == 0:
        raise ValueError('t must hold at least one time')
    if np.any(np.diff(t_arr) < 0):
        raise ValueError('times t must not decrease')
    return t_arr


class Retriever(ABC):
    """One way of retrieving a movement from a fitted model (see the module notes).

    Parameters
    ----------
    model : fitted task-parameterized model

    A retriever may keep state between calls (a plan, a cache of regressions): use one per
    thread and per movement.
    """

    method: ClassVar[str] = ''
    """The name ``model.retriever(method)`` knows it by."""
    plans: ClassVar[bool] = False
    """True for a retrieval that plans from the state it is given (it needs no start blend)."""

    def __init__(self, model: Any) -> None:
        model._check_fitted()
        self.model = model

    @property
    def pose(self) -> bool:
        """Whether the retrieved trajectories carry orientations."""
        return 'poses' in self.model.capabilities

    @property
    def description(self) -> str:
        """How the movement is retrieved, in a few words (logs, start answers)."""
        return f'retrieval {self.method}'

    @property
    def reference(self) -> Retriever:
        """The GMR retrieval whose Gaussians this one follows (itself for a GMR retrieval)."""
        return self

    def planned(self, t: ArrayLike) -> Trajectory | None:
        """The movement at times ``t`` as currently planned by :meth:`step` (None: this
        retrieval does not plan, or has not stepped yet)."""
        return None

    def products(self, A: ArrayLike, b: ArrayLike, *, validate: bool = True) -> Any:
        """The Eq. 5 products for frames ``A``, ``b`` (P frames), or None without products."""
        if 'products' not in self.model.capabilities:
            return None
        return self.model.product(A, b, validate=validate)

    @abstractmethod
    def path(self, t: ArrayLike, A: ArrayLike, b: ArrayLike, *, start: RobotState | None = None,
             products: Any = None) -> Trajectory:
        """The movement at times ``t`` (T,) for constant frames ``A`` (P, n, n), ``b`` (P, n).

        ``start``: the movement starts there at ``t[0]`` (without it, where the model
        retrieves it). ``products``: this retriever's :meth:`products` for the same frames,
        when the caller has them.
        """

    def step(self, t: float, h: float, A: ArrayLike, b: ArrayLike, *,
             state: RobotState | None = None, products: Any = None,
             replan: bool = True) -> Trajectory:
        """The trajectory at ``t`` and ``t + h`` (2 rows) for the current frames.

        ``state`` is where the command comes from (the last command, or the robot at the
        start); a retriever that plans re-plans from it when the frames (the ``products``)
        changed, unless ``replan`` is False (the caller re-plans elsewhere). The default
        retrieves the two times (velocities: their difference).
        """
        traj = self.path([t, t + h], A, b, products=products)
        velocity = (traj.positions[1] - traj.positions[0]) / h
        vel = np.stack([velocity, velocity])
        ang = traj.angular_velocities
        if traj.orientations is not None:
            from .. import quaternion as quat
            w = quat.log(quat.relative(traj.orientations[0], traj.orientations[1])) / h
            ang = np.stack([w, w])
        return Trajectory(traj.t, traj.positions, traj.covariances, vel, traj.orientations, ang)
