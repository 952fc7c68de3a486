"""Linear quadratic tracking (tp_gmm_core.lqt) against a dense, direct solution."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core.lqt import SpeedBound, track

from core_helpers import dense_tracking_problem


def _dense_tracking(mu, Q, dt, r, order, start=None, start_velocity=None):
    """The same quadratic problem written out densely and solved with np.linalg.solve."""
    T, n = mu.shape
    H, g = dense_tracking_problem(mu, Q, dt, r, order)
    fixed = []
    if start is not None:
        fixed = list(start) + ([] if start_velocity is None
                               else list(np.asarray(start) + np.asarray(start_velocity) * dt))
    f = len(fixed)
    x = np.empty(T * n)
    x[:f] = fixed
    x[f:] = np.linalg.solve(H[f:, f:], g[f:] - H[f:, :f] @ np.asarray(fixed, dtype=float))
    return x.reshape(T, n)


def _problem(rng, T=60, n=4):
    mu = np.cumsum(rng.standard_normal((T, n)), axis=0) * 0.02
    B = rng.standard_normal((T, n, n))
    Q = B @ np.swapaxes(B, 1, 2) * 50.0 + 0.1 * np.eye(n)
    return mu, Q


@pytest.mark.parametrize('order', [2, 3])
@pytest.mark.parametrize('fixed', ['free', 'position', 'state'])
def test_banded_solution_equals_the_dense_one(rng, order, fixed):
    mu, Q = _problem(rng)
    r = np.array([10.0, 30.0, 1.0, 100.0])
    start = mu[0] + 0.05 if fixed != 'free' else None
    velocity = np.array([0.1, -0.2, 0.0, 0.3]) if fixed == 'state' else None
    sol = track(mu, Q, 0.05, control_weights=r, order=order, start=start,
                start_velocity=velocity)
    want = _dense_tracking(mu, Q, 0.05, r, order, start, velocity)
    # The jerk cost is ~1e7 times the tracking weights at this dt: both solves lose digits.
    np.testing.assert_allclose(sol.positions, want, rtol=1e-6 if order == 3 else 1e-8,
                               atol=1e-8 if order == 3 else 1e-10)
    if start is not None:
        np.testing.assert_array_equal(sol.positions[0], start)     # the start state exactly
    if velocity is not None:
        np.testing.assert_allclose(sol.velocities[0], velocity, rtol=1e-12)
    assert sol.rounds == 1 and sol.bounds_met


def test_a_small_control_weight_follows_the_targets_and_a_large_one_smooths(rng):
    mu, Q = _problem(rng)
    close = track(mu, Q * 1e6, 0.05, control_weights=np.full(4, 1e-6)).positions
    np.testing.assert_allclose(close, mu, atol=1e-6)
    smooth = track(mu, Q, 0.05, control_weights=np.full(4, 1e3)).positions
    assert np.abs(np.diff(smooth, 2, axis=0)).max() < 0.2 * np.abs(np.diff(mu, 2, axis=0)).max()


def test_the_speed_bound_holds_inside_the_optimisation(rng):
    """A target that jumps: unbounded, the path moves faster than the bound; bounded, no step
    is faster, the path still reaches the target, and where the bound is slack it is the
    unbounded solution."""
    T, dt = 100, 0.02
    mu = np.zeros((T, 3))
    mu[40:] = [0.3, 0.0, 0.0]
    Q = np.broadcast_to(np.eye(3) * 1e5, (T, 3, 3)).copy()
    r = np.full(3, 1e-2)
    free = track(mu, Q, dt, control_weights=r, start=np.zeros(3), start_velocity=np.zeros(3))
    speed = np.linalg.norm(np.diff(free.positions, axis=0), axis=1) / dt
    assert speed.max() > 2.0
    bounded = track(mu, Q, dt, control_weights=r, start=np.zeros(3), start_velocity=np.zeros(3),
                    speed_bounds=[SpeedBound((0, 1, 2), 0.5)])
    speed_b = np.linalg.norm(np.diff(bounded.positions, axis=0), axis=1) / dt
    assert bounded.bounds_met and speed_b.max() <= 0.5 * (1 + 1e-9)
    assert bounded.peak_speeds[0] == pytest.approx(speed_b.max())
    np.testing.assert_allclose(bounded.positions[-1], [0.3, 0.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(bounded.positions[:10], free.positions[:10], atol=1e-4)


def test_bad_problems_are_refused(rng):
    mu, Q = _problem(rng)
    r = np.ones(4)
    with pytest.raises(ValueError, match='order 2 or 3'):
        track(mu, Q, 0.05, control_weights=r, order=1)
    with pytest.raises(ValueError, match='finite'):
        track(np.where(mu > 0, np.nan, mu), Q, 0.05, control_weights=r)
    with pytest.raises(ValueError, match='control weights > 0'):
        track(mu, Q, 0.05, control_weights=np.zeros(4))
    with pytest.raises(ValueError, match='start must be 4 finite'):
        track(mu, Q, 0.05, control_weights=r, start=[0.0, np.inf, 0.0, 0.0])
    with pytest.raises(ValueError, match='positive number'):
        SpeedBound((0,), 0.0)
