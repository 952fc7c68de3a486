"""Linear quadratic tracking of a sequence of Gaussians, in batch form, with a speed bound.

The retrieved Gaussians ``N(mu_t, Sigma_t)`` at knots ``t = 0 .. T-1`` (spacing ``dt``) are
tracked by a chain of integrators (the attractor's dynamics) whose control is its
acceleration (``order=2``, a double integrator) or its jerk (``order=3``)::

    min_x  sum_t (x_t - mu_t)^T Q_t (x_t - mu_t)
           + sum_t sum_i r_i |D^order x_t,i|^2 / dt^(2 order - 1)

with ``Q_t = Sigma_t^-1`` and ``D`` the finite difference: the second term is
``sum_i r_i integral |d^order x_i / dt^order|^2 dt`` of the continuous-time problem, so
``r_i`` does not depend on ``dt`` (units: ``s^(2 order)`` per unit of precision, e.g. with
precisions in 1/m^2 and order 2, ``r = 1000`` weighs an acceleration of 1 m/s^2 during
one second like a 1 mm error under a 1 mm standard deviation during 1000 s). The path keeps to
the precise parts of the sequence (large ``Q_t``) and passes smoothly between them where the
sequence is imprecise (the hand-over between frames), as in Calinon's tutorial (Intelligent
Service Robotics, 2016): batch LQT with the state's positions as unknowns is the same problem
as the Riccati form with a double or triple integrator.

The start state is given (``x_0`` and ``(x_1 - x_0) / dt``: the robot's measured or commanded
position and velocity), so a movement starts where the robot is without a blend. The matrix of
the problem is banded (bandwidth ``(order + 1) n - 1``), so one LAPACK banded Cholesky
(:func:`scipy.linalg.solveh_banded`) solves it in O(T).

Speed bound
-----------
``|x_{t+1} - x_t| / dt <= v_max`` over a group of coordinates (the position, or the rotation
vector) is enforced inside the optimisation, not clipped after it: where the solution is too
fast, a quadratic cost on that step's velocity is added and grown until no step exceeds the
bound (a penalty method; each round is one banded solve). The path then slows down where it
must, and stays as close to the tracked Gaussians as the bound allows.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .keepout import KeepOut, push_normals, segment_minima

__all__ = ['DIFFERENCES', 'KeepOut', 'PointTarget', 'SpeedBound', 'TrackingSolution', 'track']

DIFFERENCES = {1: (-1.0, 1.0), 2: (1.0, -2.0, 1.0), 3: (-1.0, 3.0, -3.0, 1.0)}
"""Finite-difference coefficients of each order (forward differences)."""
_SPEED_MARGIN = 0.995     # the penalty rounds stop once every step is below this x v_max
_MAX_ROUNDS = 120          # a small control weight needs ~50 rounds to hold a lagging path (tests)
_NEIGHBOURS = 5            # steps on either side of a too fast one that get the first cost
_MAX_PENALTY = 1e8        # via-point and keep-out costs grow to this x their first weight
_STILL = 1e-7             # a round that moves the solution less than this (m, rad) is the last


@dataclass(frozen=True)
class SpeedBound:
    """``|x_{t+1}[dims] - x_t[dims]| / dt <= limit``: a speed bound on a group of coordinates
    (e.g. ``dims=(0, 1, 2)``, the position, in m/s; or the rotation vector in rad/s)."""

    dims: tuple[int, ...]
    limit: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.limit) and self.limit > 0):
            raise ValueError(f'a speed limit must be a positive number, got {self.limit!r}')


@dataclass(frozen=True)
class TrackingSolution:
    """The tracking path ``positions`` (T, n) at the knots, its ``velocities`` (T, n) (forward
    differences; the last repeats the one before), how many penalty ``rounds`` the bounds
    took, the ``peak_speeds`` of each bound's coordinates (same order as the bounds), each
    via-point's error (``target_errors``, norm over its coordinates) and each keep-out
    region's ``clearances`` (the smallest signed distance of the path's segments, m;
    negative: it enters), with whether all are met."""

    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    rounds: int
    peak_speeds: tuple[float, ...]
    bounds_met: bool
    target_errors: tuple[float, ...] = ()
    targets_met: bool = True
    clearances: tuple[float, ...] = ()
    keep_out_met: bool = True


def _difference_band(weights: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    """Upper band (order + 1, T) of ``D^T diag(weights) D`` for the difference of ``order``:
    ``band[d, j] = M[j - d, j]``."""
    c = DIFFERENCES[order]
    rows = weights.shape[0]                              # T - order
    band = np.zeros((order + 1, rows + order))
    for k in range(order + 1):
        for m in range(k, order + 1):
            band[m - k, m:m + rows] += weights * (c[k] * c[m])
    return band


def _banded_system(precisions: NDArray[np.float64], dt: float, order: int,
                   control: NDArray[np.float64]) -> NDArray[np.float64]:
    """The problem's matrix without penalties in LAPACK's upper band storage
    ``ab[u + i - j, j] = H[i, j]``."""
    T, n = precisions.shape[:2]
    u = (order + 1) * n - 1
    ab = np.zeros((u + 1, T * n))
    # Tracking: block t couples coordinates a <= b of the same knot (scalar offset b - a).
    for a in range(n):
        for b in range(a, n):
            ab[u - (b - a), np.arange(T) * n + b] += precisions[:, a, b]
    _add_scalar_band(ab, u, n, _difference_band(np.full(T - order, 1.0 / dt ** (2 * order - 1)),
                                                order), control)
    return ab


def _add_scalar_band(ab: NDArray[np.float64], u: int, n: int, band: NDArray[np.float64],
                     scale: NDArray[np.float64]) -> None:
    """Add ``kron(M, diag(scale))`` for a scalar band ``M`` (``band[d, j] = M[j - d, j]``)."""
    for d in range(band.shape[0]):
        for i in range(n):
            if scale[i]:
                ab[u - d * n, i::n] += scale[i] * band[d]


def _add_point_costs(ab: NDArray[np.float64], rhs: NDArray[np.float64], n: int,
                     costs: _PointCosts) -> None:
    """Add ``w |G (c0 x_i[dims] + c1 x_{i+1}[dims]) - g|^2`` for every cost (band and
    right-hand side): a block over the coordinates ``dims`` of two consecutive knots."""
    if not costs.weights.size:
        return
    u = ab.shape[0] - 1
    dims = np.asarray(costs.dims)
    c0, c1 = costs.coefficients[:, 0, None, None], costs.coefficients[:, 1, None, None]
    C = np.concatenate([c0 * costs.rows, c1 * costs.rows], axis=2)            # (M, m, 2k)
    idx = np.concatenate([costs.knots[:, None] * n + dims,
                          (costs.knots[:, None] + 1) * n + dims], axis=1)      # (M, 2k)
    w = costs.weights[:, None, None]
    block = w * np.einsum('mri,mrj->mij', C, C)
    np.add.at(rhs, idx, costs.weights[:, None] * np.einsum('mri,mr->mi', C, costs.values))
    ii, jj = np.broadcast_arrays(idx[:, :, None], idx[:, None, :])
    upper = ii <= jj
    np.add.at(ab, (u + ii[upper] - jj[upper], jj[upper]), block[upper])


@dataclass
class _PointCosts:
    """Quadratic costs on ``c0 x_i + c1 x_{i+1}`` over the coordinates ``dims`` of consecutive
    knots: knot ``i`` (M,), ``(c0, c1)`` (M, 2) (``(1 - s, s)``: the point a fraction ``s``
    along the segment; ``(-1, 1)``: the step), rows ``G`` (M, m, k), values ``g`` (M, m),
    weights (M,)."""

    dims: tuple[int, ...]
    knots: NDArray[np.intp]
    coefficients: NDArray[np.float64]
    rows: NDArray[np.float64]
    values: NDArray[np.float64]
    weights: NDArray[np.float64]


@dataclass(frozen=True)
class PointTarget:
    """A via-point: ``(1 - fraction) x_knot + fraction x_{knot+1}`` over the coordinates
    ``dims`` within ``tolerance`` (Euclidean norm) of ``value`` (the plan's linear
    interpolation passes there at the via-point's time)."""

    knot: int
    fraction: float
    dims: tuple[int, ...]
    value: NDArray[np.float64]
    tolerance: float

    def __post_init__(self) -> None:
        value = np.asarray(self.value, dtype=np.float64).reshape(-1)
        if value.shape != (len(self.dims),) or not np.isfinite(value).all():
            raise ValueError(f'a via-point needs {len(self.dims)} finite values, got '
                             f'{value.tolist()}')
        if not (self.knot >= 0 and 0.0 <= self.fraction <= 1.0):
            raise ValueError(f'a via-point needs a knot >= 0 and a fraction in [0, 1], got '
                             f'{self.knot}, {self.fraction}')
        if not (np.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f'a via-point tolerance must be > 0, got {self.tolerance!r}')
        object.__setattr__(self, 'value', value)


def _along(fractions: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(1 - s, s)`` (M, 2): the point a fraction ``s`` along each segment."""
    return np.stack([1.0 - fractions, fractions], axis=1)


class _SpeedPenalties:
    """Velocity costs grown where a step is too fast (the speed bounds)."""

    def __init__(self, bounds: Sequence[SpeedBound], Q: NDArray[np.float64],
                 r: NDArray[np.float64], dt: float) -> None:
        T, n = Q.shape[:2]
        self.bounds, self.dt = list(bounds), dt
        self.weights = [np.zeros(T - 1) for _ in self.bounds]
        self.masks = [_mask(bound.dims, n) for bound in self.bounds]
        # A first cost comparable with the tracking weight of that step.
        self._base = [np.trace(Q, axis1=1, axis2=2)[:-1] * dt * dt + r[list(b.dims)].max()
                      for b in self.bounds]
        self.peaks = tuple(0.0 for _ in self.bounds)

    def add(self, ab: NDArray[np.float64], n: int) -> None:
        u = ab.shape[0] - 1
        for weights, mask in zip(self.weights, self.masks):
            if weights.any():
                _add_scalar_band(ab, u, n, _difference_band(weights / self.dt, 1), mask)

    def update(self, x: NDArray[np.float64]) -> bool:
        """Grow the costs where a step of ``x`` is too fast; True when none is."""
        ok = True
        peaks = []
        for w, base, bound in zip(self.weights, self._base, self.bounds):
            speed = _speeds(x, bound.dims, self.dt)
            peaks.append(float(speed.max(initial=0.0)))
            over = speed > _SPEED_MARGIN * bound.limit
            if over.any():
                ok = False
                # By the square of the excess, from a first cost of the step's stiffness. Its
                # neighbours get the first cost too: a path lagging behind its target would
                # otherwise catch up in the steps next to the held ones, round after round.
                near = _dilated(over, _NEIGHBOURS)
                w[near] = np.maximum(w[near], base[near])
                w[over] = np.maximum(w[over] * 2.0 * (speed[over] / bound.limit) ** 2,
                                     base[over])
        self.peaks = tuple(peaks)
        return ok

    @property
    def met(self) -> bool:
        return all(p <= b.limit * (1 + 1e-9) for p, b in zip(self.peaks, self.bounds))


def _stiffness(ab: NDArray[np.float64], n: int, knots: NDArray[np.intp],
               dims: tuple[int, ...]) -> NDArray[np.float64]:
    """The diagonal of the problem at the coordinates ``dims`` of ``knots`` (largest): the
    scale of a first penalty there."""
    u = ab.shape[0] - 1
    return ab[u][knots[:, None] * n + np.asarray(dims)].max(axis=1)


class _TargetPenalties:
    """Via-point costs grown until each passes within half its tolerance."""

    def __init__(self, targets: Sequence[PointTarget], T: int, n_fixed_knots: int,
                 ab: NDArray[np.float64], n: int) -> None:
        self.targets = list(targets)
        for tg in self.targets:
            if tg.knot + (tg.fraction > 0) >= T or max(tg.dims) >= n:
                raise ValueError(f'a via-point at knot {tg.knot} (+{tg.fraction:.3g}) over '
                                 f'{tg.dims} is outside the problem ({T} knots, {n} coordinates)')
        # The segment each lies on (the last knot: the end of the last segment).
        self.knots = np.array([min(tg.knot, T - 2) for tg in self.targets], dtype=np.intp)
        self.fractions = np.array([tg.fraction if tg.knot <= T - 2 else 1.0
                                   for tg in self.targets])
        # Between two fixed knots (the start state) a target cannot be moved to: no cost.
        self.free = self.knots + (self.fractions > 0) >= n_fixed_knots
        self.weights = np.array([float(_stiffness(ab, n, np.array([k + 1]), tg.dims)[0])
                                 for k, tg in zip(self.knots, self.targets)])
        self.caps = self.weights * _MAX_PENALTY
        self.errors = np.full(len(self.targets), np.inf)

    def costs(self) -> list[_PointCosts]:
        groups: dict[tuple[int, ...], list[int]] = {}
        for i, tg in enumerate(self.targets):
            if self.free[i]:
                groups.setdefault(tg.dims, []).append(i)
        out = []
        for dims, idx in groups.items():
            rows = np.broadcast_to(np.eye(len(dims)), (len(idx), len(dims), len(dims)))
            values = np.stack([self.targets[i].value for i in idx])
            out.append(_PointCosts(dims, self.knots[idx], _along(self.fractions[idx]), rows,
                                   values, self.weights[idx]))
        return out

    def update(self, x: NDArray[np.float64], grow: bool = True) -> bool:
        """Measure each target's error in ``x``; grow the weights of those not within half
        their tolerance (with ``grow``). True when all are."""
        ok = True
        for i, (tg, k, s) in enumerate(zip(self.targets, self.knots, self.fractions)):
            dims = list(tg.dims)
            y = (1 - s) * x[k, dims] + s * x[k + 1, dims]
            self.errors[i] = float(np.linalg.norm(y - tg.value))
            if self.free[i] and self.errors[i] > 0.5 * tg.tolerance:
                ok = False
                if grow:
                    self.weights[i] = min(self.weights[i] * max(
                        4.0, 2.0 * self.errors[i] / (0.5 * tg.tolerance)), self.caps[i])
        return ok

    @property
    def met(self) -> bool:
        return all(e <= tg.tolerance for e, tg in zip(self.errors, self.targets))


class _KeepOutPenalties:
    """Sequential convexification of the keep-out regions: each segment of the path closer
    than a region's margin gets the linearised half-space (re-linearised at every round) as
    a cost, grown until it keeps half the margin; a segment that ends up strictly inside its
    half-space (the cost pulls it in: a negative multiplier) loses it, its weight kept for
    when it comes back."""

    def __init__(self, regions: Sequence[KeepOut], T: int, n_fixed_knots: int,
                 ab: NDArray[np.float64], n: int) -> None:
        self.regions = list(regions)
        for region in self.regions:
            if max(region.dims) >= n or (region.centre.ndim == 2 and region.centre.shape[0] < T):
                raise ValueError(f'a keep-out region over {region.dims} (centre '
                                 f'{region.centre.shape}) does not fit the problem ({T} knots, '
                                 f'{n} coordinates)')
        self.n_fixed = n_fixed_knots
        self.stiffness = [_stiffness(ab, n, np.arange(1, T), r.dims) for r in self.regions]
        self.weights = [np.zeros(T - 1) for _ in self.regions]
        self.active = [np.zeros(T - 1, dtype=bool) for _ in self.regions]
        self.lin: list[tuple[NDArray[np.float64], ...]] = [() for _ in self.regions]
        self.clearances = tuple(np.inf for _ in self.regions)

    def update(self, x: NDArray[np.float64]) -> bool:
        """Re-linearise at ``x``, activate, grow and drop the segments' costs; True when every
        free segment keeps at least half the margin."""
        ok = True
        clear = []
        for j, region in enumerate(self.regions):
            path = x[:, list(region.dims)]
            frac, dist, grad = segment_minima(region, path)
            clear.append(float(dist.min()))
            seg = np.arange(frac.shape[0])
            delta = np.diff(path, axis=0)
            point = path[:-1] + frac[:, None] * delta
            normal = push_normals(region, point, grad, dist, delta, seg)
            value = np.einsum('mi,mi->m', normal, region.centres(seg, seg.size)) + \
                region.support(normal, seg) + region.margin
            w, act = self.weights[j], self.active[j]
            # A segment's closest point on a fixed knot (the start state) cannot be moved.
            free = ~((seg + 1 < self.n_fixed) | ((seg < self.n_fixed) & (frac < 1e-9)))
            if self.lin[j]:                     # the half-spaces of the round just solved
                f_old, n_old, v_old = self.lin[j]
                slack = np.einsum('mi,mi->m', n_old, path[:-1] + f_old[:, None] * delta) - v_old
                act &= ~(slack > 0)
            new = free & ~act & (dist < region.margin)
            w[new & (w == 0)] = self.stiffness[j][new & (w == 0)]
            act |= new
            weak = act & (dist < 0.5 * region.margin)
            ok = ok and not (free & (dist < 0.5 * region.margin)).any()
            w[weak] = np.minimum(w[weak] * np.maximum(
                4.0, 4.0 * (region.margin - dist[weak]) / region.margin),
                self.stiffness[j][weak] * _MAX_PENALTY)
            self.lin[j] = (frac, normal, value)
        self.clearances = tuple(clear)
        return ok

    def costs(self) -> list[_PointCosts]:
        out = []
        for region, w, act, lin in zip(self.regions, self.weights, self.active, self.lin):
            if not lin or not act.any():
                continue
            frac, normal, value = lin
            idx = np.flatnonzero(act)
            out.append(_PointCosts(region.dims, idx, _along(frac[idx]), normal[idx, None, :],
                                   value[idx, None], w[idx]))
        return out

    @property
    def met(self) -> bool:
        return all(c >= 0 for c in self.clearances)


def track(means: ArrayLike, precisions: ArrayLike, dt: float, *, control_weights: ArrayLike,
          order: int = 2, start: ArrayLike | None = None, start_velocity: ArrayLike | None = None,
          speed_bounds: Sequence[SpeedBound] = (), targets: Sequence[PointTarget] = (),
          keep_out: Sequence[KeepOut] = ()) -> TrackingSolution:
    """Batch LQT of Gaussians at uniform knots (see the module notes).

    Parameters
    ----------
    means : array_like, shape (T, n)
    precisions : array_like, shape (T, n, n)
        Symmetric positive semi-definite tracking weights (inverse covariances).
    dt : float
        Knot spacing (s).
    control_weights : array_like, shape (n,)
        ``r_i`` of each coordinate (> 0).
    order : {2, 3}
        Double (acceleration) or triple (jerk) integrator.
    start, start_velocity : array_like, shape (n,), optional
        The state at the first knot; without ``start`` the first knot is free.
    speed_bounds : sequence of SpeedBound
        Bounds on the speed of groups of coordinates.
    targets : sequence of PointTarget
        Via-points, each passed within its tolerance (a cost grown until it is).
    keep_out : sequence of KeepOut
        Convex regions the path (its straight segments between knots) stays out of.

    Raises
    ------
    ValueError
        On bad shapes, non-finite values, or a problem that is not positive definite.
    """
    mu = np.asarray(means, dtype=np.float64)
    Q = np.asarray(precisions, dtype=np.float64)
    T, n = mu.shape
    r = np.asarray(control_weights, dtype=np.float64)
    if order not in (2, 3) or T <= order + 2 or Q.shape != (T, n, n) or r.shape != (n,):
        raise ValueError(f'track needs order 2 or 3, more than order + 2 knots, precisions '
                         f'(T, n, n) and control_weights (n,); got order {order}, means '
                         f'{mu.shape}, precisions {Q.shape}, control_weights {r.shape}')
    if not (np.isfinite(mu).all() and np.isfinite(Q).all() and np.all(r > 0) and dt > 0):
        raise ValueError('track needs finite means and precisions, control weights > 0 and dt > 0')
    fixed = _fixed_values(start, start_velocity, n, dt)
    base = _banded_system(Q, dt, order, r)
    rhs0 = np.einsum('tij,tj->ti', Q, mu).reshape(-1)
    n_fixed = fixed.shape[0] // n
    speed = _SpeedPenalties(speed_bounds, Q, r, dt)
    vias = _TargetPenalties(targets, T, n_fixed, base, n)
    regions = _KeepOutPenalties(keep_out, T, n_fixed, base, n)
    x, rounds = _penalty_rounds(base, rhs0, fixed, n, order, (speed, vias, regions))
    vel = np.empty_like(x)
    vel[:-1] = np.diff(x, axis=0) / dt
    vel[-1] = vel[-2]
    return TrackingSolution(x, vel, rounds, speed.peaks, speed.met,
                            tuple(float(e) for e in vias.errors), vias.met,
                            regions.clearances, regions.met)


def _penalty_rounds(base: NDArray[np.float64], rhs0: NDArray[np.float64],
                    fixed: NDArray[np.float64], n: int, order: int,
                    penalties: tuple[_SpeedPenalties, _TargetPenalties, _KeepOutPenalties],
                    ) -> tuple[NDArray[np.float64], int]:
    """Solve, then grow the penalties until every bound, target and region is honoured (one
    banded solve per round); stops after :data:`_MAX_ROUNDS`, or when a round no longer
    moves the solution (the capped penalties balance: the goals are out of reach).

    The speed bounds come first: a via-point's cost grows only in rounds that keep them (it
    cannot outgrow them), and if the last round breaks them, the last one that kept them is
    the solution (the via-point then reported missed)."""
    speed, vias, regions = penalties
    rounds = 0
    x = previous = kept = None
    while rounds < _MAX_ROUNDS:
        rounds += 1
        ab, rhs = base.copy(), rhs0.copy()
        speed.add(ab, n)
        for costs in vias.costs() + regions.costs():
            _add_point_costs(ab, rhs, n, costs)
        x = _solve_fixed(ab, rhs, fixed, n, order)
        fast = speed.update(x)
        flags = (fast, vias.update(x, grow=fast), regions.update(x))
        kept = x if fast else kept
        if all(flags) or (previous is not None and np.abs(x - previous).max() < _STILL):
            break
        previous = x
    assert x is not None
    if kept is not None and kept is not x:     # measure what is returned
        x = kept
        speed.update(x)
        vias.update(x, grow=False)
        regions.update(x)
    return x, rounds


def _dilated(mask: NDArray[np.bool_], k: int) -> NDArray[np.bool_]:
    """``mask`` grown by ``k`` entries on either side."""
    out = mask.copy()
    for shift in range(1, k + 1):
        out[shift:] |= mask[:-shift]
        out[:-shift] |= mask[shift:]
    return out


def _mask(dims: tuple[int, ...], n: int) -> NDArray[np.float64]:
    mask = np.zeros(n)
    mask[list(dims)] = 1.0
    return mask


def _speeds(x: NDArray[np.float64], dims: tuple[int, ...], dt: float) -> NDArray[np.float64]:
    return np.linalg.norm(np.diff(x[:, list(dims)], axis=0), axis=1) / dt


def _fixed_values(start: ArrayLike | None, start_velocity: ArrayLike | None, n: int,
                  dt: float) -> NDArray[np.float64]:
    """The values of the first knots fixed by the start state: x_0, and x_1 = x_0 + v_0 dt."""
    if start is None:
        return np.zeros(0)
    x0 = np.asarray(start, dtype=np.float64).reshape(-1)
    if x0.shape != (n,) or not np.isfinite(x0).all():
        raise ValueError(f'start must be {n} finite values, got {x0.tolist()}')
    if start_velocity is None:
        return x0
    v0 = np.asarray(start_velocity, dtype=np.float64).reshape(-1)
    if v0.shape != (n,) or not np.isfinite(v0).all():
        raise ValueError(f'start_velocity must be {n} finite values, got {v0.tolist()}')
    return np.concatenate([x0, x0 + v0 * dt])


def _solve_fixed(ab: NDArray[np.float64], rhs: NDArray[np.float64], fixed: NDArray[np.float64],
                 n: int, order: int) -> NDArray[np.float64]:
    """Solve the banded system with its first ``len(fixed)`` unknowns given."""
    u = ab.shape[0] - 1
    f = fixed.shape[0]
    b = rhs.copy()
    if f:
        # Move the coupling of the fixed unknowns to the right-hand side: only the rows
        # within the bandwidth of them are coupled.
        top = min(f + u, b.shape[0])
        dense = np.zeros((top, top))
        for d in range(u + 1):
            j = np.arange(d, top)
            dense[j - d, j] = ab[u - d, j]
        dense = np.triu(dense) + np.triu(dense, 1).T
        b[f:top] -= dense[f:top, :f] @ fixed
    from scipy.linalg import solveh_banded  # scipy only where a plan is solved
    try:
        free = solveh_banded(ab[:, f:], b[f:], lower=False, check_finite=False)
    except np.linalg.LinAlgError:
        raise ValueError('the tracking problem is not positive definite') from None
    return np.concatenate([fixed, free]).reshape(-1, n)
