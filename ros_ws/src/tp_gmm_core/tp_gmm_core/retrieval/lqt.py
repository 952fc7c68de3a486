"""Optimal-control retrieval: linear quadratic tracking of the retrieved Gaussians.

GMR on the Eq. 5 products (or any GMR retrieval of the model, the ``source``) gives at
every time a Gaussian ``N(mu_t, Sigma_t)``; between two frames' precise phases it switches
as the products' weights do, not as the demonstrations hand over. :class:`LQTRetriever`
tracks that sequence with the attractor's dynamics, a double or triple integrator, and its
speed bound (:func:`tp_gmm_core.lqt.track`): the path keeps to the precise parts and passes
smoothly between them, and it starts from the robot's state (no start blend). Calinon,
"A tutorial on task-parameterized movement learning and retrieval" (Intelligent Service
Robotics, 2016).

Orientations (pose models) are tracked in the tangent space around the retrieved ones
(Calinon, "Gaussians on Riemannian manifolds", IEEE RAM 2020): with ``q_t = qbar_t ⊗
exp(w_t)`` and the development ``phi_t = sum_{s < t} log(qbar_s^-1 qbar_{s+1})`` of the
retrieved orientations, the body-frame rotation between knots is ``phi_{t+1} - phi_t + w_{t+1}
- w_t`` to first order, so position and ``phi + w`` form one 6-D linear problem whose
precisions are the retrieved 6 x 6 ones (position and orientation coupled). When the plan
departs far from the retrieved orientations (a start far from them), the problem is solved
again around the plan itself, until the chart's first-order error is negligible.

In a control loop (:meth:`LQTRetriever.step`) the plan covers the movement from the current
time to its end; it is re-solved from the state the command comes from whenever the frames
(their products) change: the receding-horizon form, so a moving frame bends the rest of
the movement without a jump.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import quaternion as quat
from ..lqt import SpeedBound, TrackingSolution, track
from ._lqt_steering import _interpolate, _optional_positive, _precisions, _Steering, _Via
from .base import Retriever, check_method, check_times
from .steering import (
    DEFAULT_KEEP_OUT_MARGIN,
    KeepOutRegion,
    SteeringReport,
    ViaPoint,
    ViaResult,
    check_steering,
    resolve_region,
    resolve_via_point,
    vias_in_regions,
)
from .trajectory import RobotState, Trajectory

__all__ = ['DEFAULT_CONTROL_WEIGHT', 'DEFAULT_FRAME_RELEVANCE', 'DEFAULT_RATE',
           'DEFAULT_REPLAN_INTERVAL', 'DEFAULT_ROTATION_CONTROL_WEIGHT',
           'HANDOVER_CONTROL_WEIGHT', 'LQTRetriever', 'Plan']

DEFAULT_CONTROL_WEIGHT = 3.0
"""``r`` of the position coordinates (s^4 per 1/m^2, order 2): the plan keeps the amplitude
of fast precise strokes (the dough family of ``make bench-paper``: x0.99 of the nominal
elongation within 0.5 m/s, where 3000 gives x0.65) and smooths only what the speed bound
and the products' imprecision allow. The smoothing that is right depends on the task
(docs/retrieval.md): see :data:`HANDOVER_CONTROL_WEIGHT`."""
HANDOVER_CONTROL_WEIGHT = 1000.0
"""``r`` for slow movements whose frames hand over through imprecise phases, set by
``config/place/place_task.yaml`` (the three-frame place task of ``make bench-place``: about
21 mm from the nominal motion in new situations, 29 mm with :data:`DEFAULT_CONTROL_WEIGHT`;
3000 gets 19.8 mm but smooths the set-down dip so much that the simulated arm of ``make
example-place`` never lowers the object far enough to release it)."""
DEFAULT_ROTATION_CONTROL_WEIGHT = 300.0
"""``r`` of the rotation coordinates (s^4 per 1/rad^2, order 2): chosen by ``make bench-place``."""
DEFAULT_FRAME_RELEVANCE = 0.5
"""Frame relevance of the tracked products (:func:`~tp_gmm_core.products.frame_relevance`):
chosen by ``make bench-place`` (closer to the nominal motion and to the placement in new
situations than Eq. 5's own weights)."""
DEFAULT_RATE = 50.0
"""Knots per second of the plan (the control loop interpolates between them)."""
RELINEARISE_ABOVE = 0.05
"""A plan departing from its chart's base path by more than this (rad) is solved again in the
chart of its own orientations (a Gauss-Newton step on the manifold)."""
MAX_RELINEARISATIONS = 3
DEFAULT_REPLAN_INTERVAL = 0.04
"""Seconds of movement time between two re-plans at most (a plan costs milliseconds: at 25 Hz a
moving frame bends the plan within 40 ms, and the control loop keeps its period)."""


@dataclass(frozen=True)
class Plan:
    """A solved tracking problem at uniform knots: times (T,), positions (T, d), velocities
    (T, d), orientations (T, 4) or None, angular velocities (T, 3) or None, and the source's
    covariances (T, m, m); sampled at any time by :meth:`sample` (positions linear between
    knots with the interval's velocity, orientations along the geodesic); ``steering``: how
    its via-points and keep-out regions were honoured."""

    t: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    covariances: NDArray[np.float64]
    orientations: NDArray[np.float64] | None
    angular_velocities: NDArray[np.float64] | None
    peak_speeds: tuple[float, ...]
    bounds_met: bool
    steering: SteeringReport = SteeringReport()
    version: int = 0
    """The retriever's steering version it was made with (:meth:`LQTRetriever.plan_for`)."""

    def sample(self, t: NDArray[np.float64]) -> Trajectory:
        """The plan at times ``t`` (clamped to its span)."""
        tt = np.clip(t, self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, tt, side='right') - 1, 0, self.t.shape[0] - 2)
        s = (tt - self.t[k]) / (self.t[k + 1] - self.t[k])
        vel = self.velocities[k]
        pos = self.positions[k] + vel * (tt - self.t[k])[:, None]
        cov = self.covariances[k] + s[:, None, None] * (self.covariances[k + 1]
                                                        - self.covariances[k])
        ori = ang = None
        if self.orientations is not None and self.angular_velocities is not None:
            ang = self.angular_velocities[k]
            ori = quat.canonical(quat.exp_map(self.orientations[k],
                                              ang * (tt - self.t[k])[:, None]))
        return Trajectory(t, pos, cov, vel, ori, ang)


class LQTRetriever(Retriever):
    """Linear quadratic tracking of a GMR retrieval (see the module notes).

    Parameters
    ----------
    model : fitted model
        Any model whose ``retrievals`` include ``'lqt'``.
    source : str, optional
        The GMR retrieval tracked (default: the model's first GMR retrieval, ``'product-gmr'``
        for TP-GMM and pose models, ``'model'`` for the baselines).
    order : {2, 3}
        Double (acceleration) or triple (jerk) integrator.
    control_weight, rotation_control_weight : float
        ``r`` of the position and the rotation coordinates (:mod:`tp_gmm_core.lqt`).
    max_speed : float, optional
        Bound on the planned linear speed (m/s), enforced inside the optimisation.
    max_angular_speed : float, optional
        Bound on the planned angular speed (rad/s).
    rate : float
        Knots per second.
    duration : float, optional
        End of the movement (s) for :meth:`step` (default: the model's
        ``movement_duration``).
    replan_interval : float
        :meth:`step` re-plans at most once per this many seconds of movement time (new
        products meanwhile wait for the next re-plan; 0: at every change).
    covariance : {'eq3', 'total'}
        Covariance of the source's GMR.
    via_points : sequence of ViaPoint
        Poses the plan passes at given times (:mod:`.steering`; changed by :meth:`steer`).
    keep_out : sequence of KeepOutRegion
        Regions the planned tool point stays out of.
    keep_out_margin : float
        Clearance (m) the plan aims at beyond a region's surface (it keeps at least half).
    **source_options
        Further keywords of the source retrieval (``'product-gmr'``: ``frame_relevance``,
        default :data:`DEFAULT_FRAME_RELEVANCE`).
    """

    method = 'lqt'
    plans = True

    def __init__(self, model: Any, *, source: str | None = None, order: int = 2,
                 control_weight: float = DEFAULT_CONTROL_WEIGHT,
                 rotation_control_weight: float = DEFAULT_ROTATION_CONTROL_WEIGHT,
                 max_speed: float | None = None, max_angular_speed: float | None = None,
                 rate: float = DEFAULT_RATE, duration: float | None = None,
                 replan_interval: float = DEFAULT_REPLAN_INTERVAL, covariance: str = 'eq3',
                 via_points: Sequence[ViaPoint] = (), keep_out: Sequence[KeepOutRegion] = (),
                 keep_out_margin: float = DEFAULT_KEEP_OUT_MARGIN,
                 **source_options: Any) -> None:
        super().__init__(model)
        gmr = [m for m in model.retrievals if m != 'lqt']
        source = gmr[0] if source is None else source
        if source == 'lqt' or check_method(model, source) != source:
            raise ValueError(f'the source of an LQT retrieval must be one of {gmr}, '
                             f'got {source!r}')
        if source == 'product-gmr':
            source_options.setdefault('frame_relevance', DEFAULT_FRAME_RELEVANCE)
        self.source = model.retriever(source, covariance=covariance, **source_options)
        if order not in (2, 3):
            raise ValueError(f'order must be 2 (double integrator) or 3 (triple), got {order!r}')
        for name, value in (('control_weight', control_weight),
                            ('rotation_control_weight', rotation_control_weight),
                            ('rate', rate)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a positive number, got {value!r}')
        self.order, self.rate = int(order), float(rate)
        self.control_weight, self.rotation_control_weight = float(control_weight), \
            float(rotation_control_weight)
        self.max_speed = _optional_positive(max_speed, 'max_speed')
        self.max_angular_speed = _optional_positive(max_angular_speed, 'max_angular_speed')
        self._duration = None if duration is None else _optional_positive(duration, 'duration')
        if not (isinstance(replan_interval, (int, float)) and math.isfinite(replan_interval)
                and replan_interval >= 0):
            raise ValueError(f'replan_interval must be a number of seconds >= 0, got '
                             f'{replan_interval!r}')
        self.replan_interval = float(replan_interval)
        self.keep_out_margin = _optional_positive(keep_out_margin, 'keep_out_margin')
        self._planned_at = -math.inf
        self.plan: Plan | None = None
        self._planned_for: Any = None
        self._cached_target: tuple[Any, Trajectory] | None = None
        self.via_points: tuple[ViaPoint, ...] = ()
        self.keep_out: tuple[KeepOutRegion, ...] = ()
        self._steering_version = 0      # steer() counts; a plan carries the one it was made with
        self._planned_version = -1
        self.steer(via_points=via_points, keep_out=keep_out)

    @property
    def duration(self) -> float:
        """End of the movement (s) that :meth:`step` plans to (the model's by default)."""
        if self._duration is None:
            self._duration = float(self.model.movement_duration)
        return self._duration

    @property
    def description(self) -> str:
        integrator = 'double' if self.order == 2 else 'triple'
        bound = f', speed <= {self.max_speed:g} m/s' if self.max_speed else ''
        steering = ''.join(f', {len(items)} {what}' for items, what in
                           ((self.via_points, 'via-points'), (self.keep_out, 'keep-out regions'))
                           if items)
        return (f'retrieval lqt ({integrator} integrator tracking {self.source.method}'
                f'{" on R^3 x S^3" if self.pose else ""}{bound}{steering})')

    @property
    def reference(self) -> Retriever:
        return self.source

    def planned(self, t: ArrayLike) -> Trajectory | None:
        plan = self.plan
        return None if plan is None else plan.sample(check_times(t))

    def products(self, A: ArrayLike, b: ArrayLike, *, validate: bool = True) -> Any:
        return self.source.products(A, b, validate=validate)

    def path(self, t: ArrayLike, A: ArrayLike, b: ArrayLike, *, start: RobotState | None = None,
             products: Any = None) -> Trajectory:
        t_arr = check_times(t)
        if np.ndim(A) == 4:       # frames per time: each knot takes the frames at or before it
            return self._path_moving(t_arr, np.asarray(A), np.asarray(b), start)
        plan = self.solve(float(t_arr[0]), float(t_arr[-1]), A, b, start=start,
                          products=products)
        return plan.sample(t_arr)

    def _path_moving(self, t: NDArray[np.float64], A: NDArray[np.float64],
                     b: NDArray[np.float64], start: RobotState | None) -> Trajectory:
        if A.shape[0] != t.shape[0] or np.shape(b)[0] != t.shape[0]:
            raise ValueError(f'per-step frames must have T = {t.shape[0]} rows to match t, got '
                             f'A {A.shape[0]}, b {np.shape(b)[0]}')
        knots = self._knots(float(t[0]), float(t[-1]))
        pick = np.clip(np.searchsorted(t, knots, side='right') - 1, 0, t.shape[0] - 1)
        target = self.source.path(knots, A[pick], b[pick])
        return self._plan(knots, target, start, self._resolve(knots, A[pick], b[pick])).sample(t)

    def step(self, t: float, h: float, A: ArrayLike, b: ArrayLike, *,
             state: RobotState | None = None, products: Any = None,
             replan: bool = True) -> Trajectory:
        """The plan at ``t`` and ``t + h``, re-planned first from ``state`` when the frames'
        products changed and :attr:`replan_interval` has passed, or the steering changed
        (see :meth:`needs_plan`).

        ``replan=False`` only samples the current plan (a caller that re-plans elsewhere,
        e.g. a planning thread, with :meth:`plan_for` and :meth:`adopt`); the first call
        plans anyway.
        """
        if self.plan is None or (replan and self.needs_plan(t, A, b, products)):
            self.adopt(self.plan_for(t, A, b, state=state, products=products),
                       self.frames_key(A, b, products), t)
        assert self.plan is not None
        return self.plan.sample(np.array([t, t + h]))

    @staticmethod
    def frames_key(A: ArrayLike, b: ArrayLike, products: Any) -> Any:
        """What identifies the frames a plan was made for: their products (one object per
        frame set), or the frames' values for a model without products."""
        if products is not None:
            return products
        return (np.asarray(A, dtype=np.float64).tobytes(),
                np.asarray(b, dtype=np.float64).tobytes())

    def needs_plan(self, t: float, A: ArrayLike, b: ArrayLike, products: Any = None) -> bool:
        """Whether the steering changed since the current plan (whatever the interval), or
        the frames changed and it is due for a re-plan."""
        if self.plan is None or self._planned_version != self._steering_version:
            return True
        key = self.frames_key(A, b, products)
        changed = key is not self._planned_for and key != self._planned_for
        return bool(changed and t - self._planned_at >= self.replan_interval)

    def plan_for(self, t: float, A: ArrayLike, b: ArrayLike, *,
                 state: RobotState | None = None, products: Any = None) -> Plan:
        """A plan from movement time ``t`` to the end of the movement (not adopted), made
        with the current steering (its :attr:`Plan.version`)."""
        version = self._steering_version
        end = max(self.duration, t + (self.order + 3) / self.rate)
        plan = self.solve(t, end, A, b, start=state, products=products)
        return replace(plan, version=version)

    def adopt(self, plan: Plan, key: Any, t: float) -> None:
        """Make ``plan`` the current one, planned at movement time ``t`` for the frames of
        ``key`` (:meth:`frames_key`); one assignment, so a reader of :attr:`plan` in
        another thread always sees a whole plan. A plan made before the latest steering
        (a planning thread's, overtaken by :meth:`steer`) is dropped; the next
        :meth:`needs_plan` asks again."""
        if self.plan is not None and plan.version != self._steering_version:
            return
        self._planned_for, self._planned_at = key, t
        self._planned_version = plan.version
        self.plan = plan

    def steer(self, *, via_points: Sequence[ViaPoint] | None = None,
              keep_out: Sequence[KeepOutRegion] | None = None) -> None:
        """Replace the via-points and/or the keep-out regions (None: keep them); the next
        :meth:`step` re-plans with them (whatever ``replan_interval`` says). ValueError with
        one line (nothing changed) on one the model cannot take (:func:`check_steering`)."""
        vias = self.via_points if via_points is None else via_points
        regions = self.keep_out if keep_out is None else keep_out
        self.via_points, self.keep_out = check_steering(
            vias, regions, n_frames=int(self.model.n_frames_),
            d=int(self.model.frame_dims) - 1, poses=self.pose, duration=self.duration)
        self._steering_version += 1

    def try_steer(self, t: float, A: ArrayLike, b: ArrayLike, *,
                  via_points: Sequence[ViaPoint] | None = None,
                  keep_out: Sequence[KeepOutRegion] | None = None,
                  state: RobotState | None = None, products: Any = None) -> Plan:
        """:meth:`steer`, then re-plan now from ``state`` at movement time ``t``; if the plan
        cannot honour the steering (:meth:`SteeringReport.refusal`: a region containing the
        start, an unreachable via-point, a region no path avoids), ValueError with that line
        and the retriever is left as it was (its steering and its plan)."""
        before = (self.via_points, self.keep_out)
        up_to_date = self._planned_version == self._steering_version
        try:
            self.steer(via_points=via_points, keep_out=keep_out)
            plan = self.plan_for(t, A, b, state=state, products=products)
            refusal = plan.steering.refusal()
            if refusal:
                raise ValueError(refusal)
        except ValueError:
            # The old steering back under a new version (a plan a planning thread made with
            # the refused one is then stale); the current plan keeps it if it had it.
            self.via_points, self.keep_out = before
            self._steering_version += 1
            if up_to_date:
                self._planned_version = self._steering_version
            raise
        self.adopt(plan, self.frames_key(A, b, products), t)
        return plan

    def solve(self, t0: float, t1: float, A: ArrayLike, b: ArrayLike, *,
              start: RobotState | None = None, products: Any = None) -> Plan:
        """The plan from ``t0`` to ``t1`` (s) at :attr:`rate` knots per second."""
        knots = self._knots(t0, t1)
        target = self._target(knots, A, b, products)
        base = None
        plan = self.plan
        if plan is not None and plan.orientations is not None and \
                plan.t[0] <= knots[0] and knots[-1] <= plan.t[-1]:
            base = plan.sample(knots).orientations     # the chart around the current plan
        return self._plan(knots, target, start, self._resolve(knots, np.asarray(A),
                                                              np.asarray(b)), base)

    def _target(self, knots: NDArray[np.float64], A: ArrayLike, b: ArrayLike,
                products: Any) -> Trajectory:
        """The source's Gaussians at ``knots``; for the products of the last plan (a re-plan
        for new via-points or regions) interpolated from that plan's, between knots
        ``1 / rate`` apart (the retrieval is smooth at that scale): a steering change
        re-plans without a GMR."""
        cached = self._cached_target
        if products is not None and cached is not None and cached[0] is products and \
                cached[1].t[0] <= knots[0] and knots[-1] <= cached[1].t[-1]:
            return _interpolate(cached[1], knots)
        target = self.source.path(knots, A, b, products=products)
        self._cached_target = None if products is None else (products, target)
        return target

    def _knots(self, t0: float, t1: float) -> NDArray[np.float64]:
        """Uniform knots from ``t0`` to ``t1`` at most ``1 / rate`` apart (at least order + 3)."""
        n_knots = max(int(math.ceil((t1 - t0) * self.rate)) + 1, self.order + 3)
        return np.linspace(t0, max(t1, t0 + (n_knots - 1) / self.rate), n_knots)

    def _resolve(self, knots: NDArray[np.float64], A: NDArray[np.float64],
                 b: NDArray[np.float64]) -> _Steering:
        """The via-points and regions in the base frame for a plan at ``knots``, frames ``A``
        (P, n, n) or one set per knot (T, P, n, n)."""
        if not (self.via_points or self.keep_out):
            return _Steering()
        dt = float(knots[1] - knots[0])
        vias, passed = [], []
        for via in self.via_points:
            tv = via.at(self.duration)
            if tv < knots[0] - 1e-9:                 # behind the plan: not planned again
                passed.append(ViaResult(via, tv, 0.0, passed=True))
                continue
            x = (tv - knots[0]) / dt
            k = min(int(math.floor(x)), knots.shape[0] - 2)
            frames = (A, b) if A.ndim == 3 else (A[min(int(round(x)), A.shape[0] - 1)],
                                                 b[min(int(round(x)), b.shape[0] - 1)])
            position, orientation = resolve_via_point(via, *frames)
            vias.append(_Via(via, tv, k, min(x - k, 1.0), position, orientation))
        regions = tuple(resolve_region(r, A, b, margin=float(self.keep_out_margin),
                                       knots=knots) for r in self.keep_out)
        conflict = vias_in_regions([(v.via, v.position) for v in vias],
                                   list(zip(self.keep_out, regions)))
        return _Steering(tuple(vias), tuple(passed), regions, conflict)

    def _plan(self, knots: NDArray[np.float64], target: Trajectory,
              start: RobotState | None, steering: _Steering | None = None,
              base: NDArray[np.float64] | None = None) -> Plan:
        steering = _Steering() if steering is None else steering
        dt = float(knots[1] - knots[0])
        if target.orientations is None:
            plan, sol = self._positions(knots, target, dt, start, steering)
        else:
            plan, sol = self._poses(knots, target, dt, start, steering, base)
        if not (self.via_points or self.keep_out):
            return plan
        return replace(plan, steering=self._report(plan, sol, steering, start))

    def _report(self, plan: Plan, sol: TrackingSolution, steering: _Steering,
                start: RobotState | None) -> SteeringReport:
        results = list(steering.passed)
        for v in steering.vias:
            at = plan.sample(np.array([v.time]))
            angle = float('nan') if v.orientation is None or at.orientations is None else \
                float(quat.angle_between(at.orientations[0], v.orientation))
            results.append(ViaResult(v.via, v.time, float(np.linalg.norm(
                at.positions[0] - v.position)), angle))
        inside = () if start is None else tuple(
            float(r.signed_distance(start.position[None], np.zeros(1, dtype=np.intp))[0][0])
            for r in steering.regions)
        return SteeringReport(tuple(results), self.keep_out, sol.clearances, inside,
                              sol.bounds_met, steering.conflict)

    def _bounds(self, d: int, rotation: bool) -> list[SpeedBound]:
        bounds = []
        if self.max_speed is not None:
            bounds.append(SpeedBound(tuple(range(d)), self.max_speed))
        if rotation and self.max_angular_speed is not None:
            bounds.append(SpeedBound((d, d + 1, d + 2), self.max_angular_speed))
        return bounds

    def _positions(self, knots: NDArray[np.float64], target: Trajectory, dt: float,
                   start: RobotState | None, steering: _Steering
                   ) -> tuple[Plan, TrackingSolution]:
        d = target.positions.shape[1]
        sol = track(target.positions, _precisions(target.covariances), dt,
                    control_weights=np.full(d, self.control_weight), order=self.order,
                    start=None if start is None else start.position,
                    start_velocity=None if start is None else start.velocity,
                    speed_bounds=self._bounds(d, False), targets=steering.position_targets(d),
                    keep_out=steering.regions)
        return Plan(knots, sol.positions, sol.velocities, target.covariances, None, None,
                    sol.peak_speeds, sol.bounds_met), sol

    def _poses(self, knots: NDArray[np.float64], target: Trajectory, dt: float,
               start: RobotState | None, steering: _Steering,
               base: NDArray[np.float64] | None = None) -> tuple[Plan, TrackingSolution]:
        """Position and orientation planned together in the development chart of a base path:
        first ``base`` (default: the retrieved orientations; a re-plan: the current plan's),
        then (while the plan departs from its base by more than :data:`RELINEARISE_ABOVE`)
        the previous solution, so that the chart's first-order error does not grow with a
        start far from the retrieved orientation (or a via-point's orientation far from it)."""
        d = target.positions.shape[1]
        qbar = target.orientations
        assert qbar is not None
        weights = np.r_[np.full(d, self.control_weight), np.full(3, self.rotation_control_weight)]
        precisions = _precisions(target.covariances)
        base = qbar if base is None else base
        for _ in range(MAX_RELINEARISATIONS + 1):
            phi = np.zeros((knots.shape[0], 3))
            np.cumsum(quat.log(quat.relative(base[:-1], base[1:])), axis=0, out=phi[1:])
            goal = phi + quat.log(quat.relative(base, qbar))       # the retrieved, in the chart
            x0 = v0 = None
            if start is not None:
                offset = np.zeros(3) if start.orientation is None else \
                    quat.log(quat.relative(base[0], start.orientation))
                x0 = np.concatenate([start.position, offset])
                v0 = np.concatenate([start.velocity, start.angular_velocity])
            sol = track(np.concatenate([target.positions, goal], axis=1), precisions, dt,
                        control_weights=weights, order=self.order, start=x0, start_velocity=v0,
                        speed_bounds=self._bounds(d, True),
                        targets=steering.position_targets(d)
                        + steering.orientation_targets(d, phi, base),
                        keep_out=steering.regions)
            departure = sol.positions[:, d:] - phi
            q = quat.canonical(quat.exp_map(base, departure))
            if np.abs(departure).max() <= RELINEARISE_ABOVE:
                break
            base = q
        ang = np.empty((knots.shape[0], 3))
        ang[:-1] = quat.log(quat.relative(q[:-1], q[1:])) / dt
        ang[-1] = ang[-2]
        return Plan(knots, sol.positions[:, :d], sol.velocities[:, :d], target.covariances, q,
                    ang, sol.peak_speeds, sol.bounds_met), sol


