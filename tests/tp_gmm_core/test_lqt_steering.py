"""Via-points and keep-out regions inside the banded LQT (tp_gmm_core.lqt, .keepout)."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core.keepout import KeepOut, path_clearance, push_normals, segment_minima
from tp_gmm_core.lqt import PointTarget, SpeedBound, track

from core_helpers import dense_tracking_problem


def _line_problem(T=120, dt=0.02, precision=1e4):
    """A straight line at constant speed along x, tracked with a uniform precision."""
    t = np.arange(T) * dt
    mu = np.c_[0.2 * t, np.zeros(T), np.full(T, 0.3)]
    Q = np.broadcast_to(np.eye(3) * precision, (T, 3, 3)).copy()
    return mu, Q, dt


def _equality_constrained(mu, Q, dt, r, order, start, velocity, knot, s, value):
    """The same problem written densely, with the via-point as a hard equality (KKT)."""
    T, n = mu.shape
    H, g = dense_tracking_problem(mu, Q, dt, r, order)
    fixed = np.r_[start, start + velocity * dt]
    C = np.zeros((n, T * n))
    C[:, knot * n:(knot + 1) * n] = (1 - s) * np.eye(n)
    C[:, (knot + 1) * n:(knot + 2) * n] = s * np.eye(n)
    f = fixed.shape[0]
    K = np.block([[H[f:, f:], C[:, f:].T], [C[:, f:], np.zeros((n, n))]])
    rhs = np.r_[g[f:] - H[f:, :f] @ fixed, value - C[:, :f] @ fixed]
    x = np.linalg.solve(K, rhs)[:T * n - f]
    return np.r_[fixed, x].reshape(T, n)


def test_a_via_point_between_knots_is_passed_as_the_hard_constraint_would_be():
    """The via-point's cost, grown until it passes within half its tolerance, gives the
    solution of the equality-constrained problem (solved densely by KKT) to within the
    tolerance everywhere, and the unconstrained one far from it."""
    mu, Q, dt = _line_problem()
    r = np.full(3, 10.0)
    start, velocity = mu[0], np.array([0.2, 0.0, 0.0])
    value = mu[60] + [0.0, 0.05, 0.03]
    target = PointTarget(60, 0.4, (0, 1, 2), value, 0.002)
    free = track(mu, Q, dt, control_weights=r, start=start, start_velocity=velocity)
    sol = track(mu, Q, dt, control_weights=r, start=start, start_velocity=velocity,
                targets=[target])
    passed = 0.6 * sol.positions[60] + 0.4 * sol.positions[61]
    assert np.linalg.norm(passed - value) <= 0.001 and sol.targets_met
    assert sol.target_errors[0] == pytest.approx(np.linalg.norm(passed - value))
    exact = _equality_constrained(mu, Q, dt, r, 2, start, velocity, 60, 0.4, value)
    np.testing.assert_allclose(sol.positions, exact, atol=0.002)
    assert np.abs(free.positions[60] - exact[60]).max() > 0.02      # it did move there
    # Far from it, the path is the unconstrained one (the precision holds it).
    np.testing.assert_allclose(sol.positions[:30], free.positions[:30], atol=1e-3)
    assert sol.positions[0] == pytest.approx(start)


def test_via_points_on_some_coordinates_only_and_several_at_once():
    mu, Q, dt = _line_problem()
    r = np.full(3, 10.0)
    tg = [PointTarget(30, 0.0, (2,), [0.4], 0.001), PointTarget(90, 0.5, (1,), [-0.05], 0.001)]
    sol = track(mu, Q, dt, control_weights=r, targets=tg)
    assert abs(sol.positions[30, 2] - 0.4) <= 0.0005
    assert abs(0.5 * (sol.positions[90, 1] + sol.positions[91, 1]) + 0.05) <= 0.0005
    assert sol.targets_met and len(sol.target_errors) == 2


def test_a_via_point_against_the_speed_bound_is_reported_not_met():
    """1 m away 0.2 s after the start at 0.5 m/s: the bound holds, the via-point is missed,
    and the rounds stop once the capped costs balance (not after every round)."""
    mu, Q, dt = _line_problem()
    tg = PointTarget(10, 0.0, (0, 1, 2), mu[10] + [0.0, 1.0, 0.0], 0.002)
    sol = track(mu, Q, dt, control_weights=np.full(3, 10.0), start=mu[0],
                start_velocity=np.zeros(3), speed_bounds=[SpeedBound((0, 1, 2), 0.5)],
                targets=[tg])
    assert not sol.targets_met and sol.target_errors[0] > 0.5
    speed = np.linalg.norm(np.diff(sol.positions, axis=0), axis=1) / dt
    assert speed.max() <= 0.5 * 1.01


def _sphere_on_line(mu, radius=0.04, at=60):
    return KeepOut(mu[at] + [0.0, 0.005, 0.0], radius=radius, margin=0.004)


@pytest.mark.parametrize('shape', ['sphere', 'box', 'rotated box'])
def test_the_path_goes_around_a_region_on_it_within_the_speed_bound(shape):
    mu, Q, dt = _line_problem()
    c = mu[60] + [0.0, 0.005, 0.0]
    region = {'sphere': KeepOut(c, radius=0.04, margin=0.004),
              'box': KeepOut(c, half_extents=[0.03, 0.02, 0.04], margin=0.004),
              'rotated box': KeepOut(c, half_extents=[0.03, 0.02, 0.04], margin=0.004,
                                     axes=_rot_z(0.5))}[shape]
    r = np.full(3, 10.0)
    bound = SpeedBound((0, 1, 2), 0.5)
    free = track(mu, Q, dt, control_weights=r, start=mu[0], start_velocity=[0.2, 0, 0])
    assert path_clearance(region, free.positions) < -0.01               # straight through
    sol = track(mu, Q, dt, control_weights=r, start=mu[0], start_velocity=[0.2, 0, 0],
                speed_bounds=[bound], keep_out=[region])
    dense = _densified(sol.positions, 20)
    assert sol.keep_out_met and min(_brute_distance(region, dense)) >= 0.0
    assert sol.clearances[0] == pytest.approx(path_clearance(region, sol.positions))
    assert sol.clearances[0] >= 0.5 * region.margin - 1e-9
    assert sol.bounds_met
    np.testing.assert_allclose(sol.positions[:15], free.positions[:15], atol=2e-3)
    np.testing.assert_allclose(sol.positions[-15:], free.positions[-15:], atol=2e-3)


def test_a_region_moving_along_the_plan_is_avoided_where_it_is_at_each_knot():
    """The centre per knot: a sphere sliding across the line while the path passes is kept
    out of where it is at each knot; one moving ahead of the tool along the line needs no
    detour at all (where it was at the start, the path goes through)."""
    mu, Q, dt = _line_problem()
    T = mu.shape[0]
    r = np.full(3, 10.0)
    centre = mu[60] + np.c_[np.zeros(T), np.linspace(-0.15, 0.15, T), np.zeros(T)]
    crossing = KeepOut(centre, radius=0.03, margin=0.004)
    sol = track(mu, Q, dt, control_weights=r, keep_out=[crossing])
    assert crossing.signed_distance(sol.positions, np.arange(T))[0].min() < 0.03
    d, _ = crossing.signed_distance(sol.positions, np.arange(T))
    assert sol.keep_out_met and d.min() >= 0
    free = track(mu, Q, dt, control_weights=r)
    ahead = KeepOut(mu + [0.08, 0.0, 0.0], radius=0.03, margin=0.004)
    sol = track(mu, Q, dt, control_weights=r, keep_out=[ahead])
    np.testing.assert_allclose(sol.positions, free.positions, atol=1e-12)
    assert KeepOut(ahead.centre[0], radius=0.03).signed_distance(sol.positions)[0].min() < 0


def test_a_start_inside_a_region_is_reported():
    mu, Q, dt = _line_problem()
    region = KeepOut(mu[0], radius=0.05, margin=0.004)
    sol = track(mu, Q, dt, control_weights=np.full(3, 10.0), start=mu[0],
                start_velocity=np.zeros(3), keep_out=[region])
    assert not sol.keep_out_met and sol.clearances[0] < 0
    assert sol.rounds < 60


def test_track_refuses_targets_and_regions_outside_the_problem():
    mu, Q, dt = _line_problem(T=20)
    r = np.ones(3)
    with pytest.raises(ValueError, match='outside the problem'):
        track(mu, Q, dt, control_weights=r, targets=[PointTarget(19, 0.5, (0,), [0.0], 1e-3)])
    with pytest.raises(ValueError, match='does not fit the problem'):
        track(mu, Q, dt, control_weights=r, keep_out=[KeepOut(np.zeros((5, 3)), radius=0.1)])
    with pytest.raises(ValueError, match='finite values'):
        PointTarget(3, 0.0, (0, 1), [0.0, np.nan], 1e-3)
    with pytest.raises(ValueError, match='tolerance must be > 0'):
        PointTarget(3, 0.0, (0,), [0.0], 0.0)


# ---------------------------------------------------------------------- geometry
def _rot_z(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def _brute_distance(region, points):
    """Signed distance by definition: outside, the distance to the nearest of many surface
    samples; inside, minus the distance to the surface."""
    c, R = region.centre, np.eye(3) if region.axes is None else region.axes
    local = (points - c) @ R
    h, rad = region.half_extents, region.radius
    out = []
    for p in local:
        nearest = np.clip(p, -h, h)
        gap = np.linalg.norm(p - nearest)
        if gap > 0:
            out.append(gap - rad)
        else:
            out.append(-np.min(h - np.abs(p)) - rad)
    return np.array(out)


def _densified(path, per):
    s = np.linspace(0, 1, per, endpoint=False)
    seg = path[:-1, None, :] + s[None, :, None] * np.diff(path, axis=0)[:, None, :]
    return np.r_[seg.reshape(-1, path.shape[1]), path[-1:]]


@pytest.mark.parametrize('region', [
    KeepOut([0.1, 0.2, 0.3], radius=0.05),
    KeepOut([0.1, 0.2, 0.3], half_extents=[0.05, 0.02, 0.08]),
    KeepOut([0.1, 0.2, 0.3], half_extents=[0.05, 0.02, 0.08], radius=0.01, axes=_rot_z(0.7))])
def test_signed_distance_and_normals_against_the_definition(rng, region):
    points = region.centre + rng.uniform(-0.15, 0.15, (400, 3))
    d, normal = region.signed_distance(points)
    np.testing.assert_allclose(d, _brute_distance(region, points), atol=1e-12)
    np.testing.assert_allclose(region.distance(points), d, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0)
    eps = 1e-6                                   # the normal is the distance's gradient
    moved = region.signed_distance(points + eps * normal)[0]
    np.testing.assert_allclose((moved - d) / eps, 1.0, atol=1e-4)
    # The support: the region lies in n^T (y - c) <= support, reached on its surface.
    surface = points - d[:, None] * normal
    support = region.support(normal)
    assert np.all(np.einsum('mi,mi->m', normal, surface - region.centre) <= support + 1e-9)


@pytest.mark.parametrize('region', [KeepOut([0.0, 0.0, 0.0], radius=0.05),
                                    KeepOut([0.0, 0.0, 0.0], half_extents=[0.04, 0.02, 0.03],
                                            axes=_rot_z(0.4))])
def test_segment_minima_find_the_closest_point_of_every_segment(rng, region):
    path = np.cumsum(rng.normal(0, 0.02, (60, 3)), axis=0) - [0.3, 0.0, 0.0]
    path[:, 0] += np.linspace(0, 0.6, 60)
    frac, dist, _ = segment_minima(region, path, within=np.inf)
    s = np.linspace(0, 1, 2001)
    for i in range(59):
        dense = path[i] + s[:, None] * (path[i + 1] - path[i])
        brute = _brute_distance(region, dense)
        assert dist[i] <= brute.min() + 1e-7
        assert dist[i] == pytest.approx(_brute_distance(region, (path[i] + frac[i] * (
            path[i + 1] - path[i]))[None])[0])
    assert path_clearance(region, path) == pytest.approx(dist.min())


def test_inside_a_region_the_push_goes_across_the_path():
    region = KeepOut([0.0, 0.0, 0.0], radius=0.05)
    points = np.array([[-0.02, 0.01, 0.0], [0.0, 0.0, 0.0]])
    d, normal = region.signed_distance(points)
    push = push_normals(region, points, normal, d, np.array([[1.0, 0, 0], [1.0, 0, 0]]),
                        np.zeros(2, dtype=np.intp))
    np.testing.assert_allclose(push[0], [0.0, 1.0, 0.0])          # sideways, not backwards
    np.testing.assert_allclose(push[1], [0.0, 0.0, 1.0])          # through the centre: over


def test_bad_regions_are_refused():
    for kwargs, match in [({'centre': [0.0, np.nan, 0.0], 'radius': 0.1}, 'finite'),
                          ({'centre': [0.0, 0.0, 0.0]}, 'radius > 0 or half_extents'),
                          ({'centre': [0.0, 0.0, 0.0], 'radius': -1.0}, 'radius must be'),
                          ({'centre': [0.0, 0.0, 0.0], 'half_extents': [0.1, -0.1, 0.1]},
                           'half_extents must be'),
                          ({'centre': [0.0, 0.0, 0.0], 'radius': 0.1, 'axes': 2 * np.eye(3)},
                           'rotation')]:
        with pytest.raises(ValueError, match=match):
            KeepOut(**kwargs)
