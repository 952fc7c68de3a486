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

__all__ = ['DIFFERENCES', 'SpeedBound', 'TrackingSolution', 'track']

DIFFERENCES = {1: (-1.0, 1.0), 2: (1.0, -2.0, 1.0), 3: (-1.0, 3.0, -3.0, 1.0)}
"""Finite-difference coefficients of each order (forward differences)."""
_SPEED_MARGIN = 0.995     # the penalty rounds stop once every step is below this x v_max
_MAX_ROUNDS = 120          # a small control weight needs ~50 rounds to hold a lagging path (tests)
_NEIGHBOURS = 5            # steps on either side of a too fast one that get the first cost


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
    differences; the last repeats the one before), how many penalty ``rounds`` the speed bound
    took, and the ``peak_speeds`` of each bound's coordinates (same order as the bounds)."""

    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    rounds: int
    peak_speeds: tuple[float, ...]
    bounds_met: bool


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
                   control: NDArray[np.float64], penalties: Sequence[tuple[NDArray[np.float64],
                                                                           NDArray[np.float64]]],
                   ) -> NDArray[np.float64]:
    """The problem's matrix in LAPACK's upper band storage ``ab[u + i - j, j] = H[i, j]``."""
    T, n = precisions.shape[:2]
    u = (order + 1) * n - 1
    ab = np.zeros((u + 1, T * n))
    # Tracking: block t couples coordinates a <= b of the same knot (scalar offset b - a).
    for a in range(n):
        for b in range(a, n):
            ab[u - (b - a), np.arange(T) * n + b] += precisions[:, a, b]
    _add_scalar_band(ab, u, n, _difference_band(np.full(T - order, 1.0 / dt ** (2 * order - 1)),
                                                order), control)
    for weights, mask in penalties:                        # speed bounds: velocity costs
        _add_scalar_band(ab, u, n, _difference_band(weights / dt, 1), mask)
    return ab


def _add_scalar_band(ab: NDArray[np.float64], u: int, n: int, band: NDArray[np.float64],
                     scale: NDArray[np.float64]) -> None:
    """Add ``kron(M, diag(scale))`` for a scalar band ``M`` (``band[d, j] = M[j - d, j]``)."""
    for d in range(band.shape[0]):
        for i in range(n):
            if scale[i]:
                ab[u - d * n, i::n] += scale[i] * band[d]


def track(means: ArrayLike, precisions: ArrayLike, dt: float, *, control_weights: ArrayLike,
          order: int = 2, start: ArrayLike | None = None, start_velocity: ArrayLike | None = None,
          speed_bounds: Sequence[SpeedBound] = ()) -> TrackingSolution:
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
    rhs = np.einsum('tij,tj->ti', Q, mu).reshape(-1)
    weights = [np.zeros(T - 1) for _ in speed_bounds]
    masks = [_mask(bound.dims, n) for bound in speed_bounds]
    rounds = 0
    while rounds < _MAX_ROUNDS:
        rounds += 1
        ab = _banded_system(Q, dt, order, r, list(zip(weights, masks)))
        x = _solve_fixed(ab, rhs, fixed, n, order)
        speeds = [_speeds(x, bound.dims, dt) for bound in speed_bounds]
        over = [s > _SPEED_MARGIN * bound.limit for s, bound in zip(speeds, speed_bounds)]
        if not any(o.any() for o in over):
            break
        for w, s, o, bound in zip(weights, speeds, over, speed_bounds):
            # Grow the velocity cost where a step is too fast, by the square of the excess;
            # a first cost comparable with the tracking weight of that step. Its neighbours
            # get the first cost too: a path lagging behind its target otherwise catches up
            # in the steps next to the ones held back, round after round.
            base = np.trace(Q, axis1=1, axis2=2)[:-1] * dt * dt + r[list(bound.dims)].max()
            near = _dilated(o, _NEIGHBOURS)
            w[near] = np.maximum(w[near], base[near])
            w[o] = np.maximum(w[o] * 2.0 * (s[o] / bound.limit) ** 2, base[o])
    peaks = tuple(float(s.max(initial=0.0)) for s in speeds)
    met = all(p <= bound.limit * (1 + 1e-9) for p, bound in zip(peaks, speed_bounds))
    vel = np.empty_like(x)
    vel[:-1] = np.diff(x, axis=0) / dt
    vel[-1] = vel[-2]
    return TrackingSolution(x, vel, rounds, peaks, met)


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
