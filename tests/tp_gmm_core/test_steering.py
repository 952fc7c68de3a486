"""Steering the optimal-control retrieval: via-points and keep-out regions in task frames."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tp_gmm_core import TPGMM, PoseTPGMM
from tp_gmm_core import quaternion as quat
from tp_gmm_core.keepout import path_clearance
from tp_gmm_core.retrieval import RobotState
from tp_gmm_core.retrieval.steering import (
    KeepOutRegion,
    ViaPoint,
    check_steering,
    resolve_region,
    resolve_via_point,
)
from tp_gmm_core.tasks import Dough, per_step_frames, task_frames
from tp_gmm_core.tasks import approach_place as place

SPEED = {'max_speed': 0.5}


def dough_frames(x, y, yaw):
    A, b = task_frames(Dough(x, y, yaw), 1)
    return A[0], b[0]


@pytest.fixture(scope='module')
def dough_model(dough_data):
    X, A, b, lengths = dough_data
    return TPGMM(6).fit(X, A, b, lengths=lengths)


@pytest.fixture(scope='module')
def place_model():
    rng = np.random.default_rng(4)
    situations = place.demonstration_place_situations(rng, 6)
    demos = [place.approach_place_demo(s, rng=rng) for s in situations]
    X, A, b, lengths = place.place_dataset_from_demos(demos)
    model = PoseTPGMM(10, covariance_type='time_coupled').fit(X, A, b, lengths=lengths)
    return model, place.new_place_situations(situations, 2, np.random.default_rng(5))


START = RobotState([0.4, 0.0, 0.4])


def test_a_via_point_in_a_task_frame_is_passed_and_moves_with_the_frame(dough_model):
    """3 cm above the dough's centre halfway through the rolling, in the dough frame: passed
    within its tolerance wherever the dough lies; far from its time the plan is the
    unconstrained one to a millimetre (the learned precision holds it)."""
    via = ViaPoint([0.0, 0.0, 0.06], phase=0.55, frame=1, tolerance=0.002, name='above')
    t = np.linspace(0, 8, 401)
    passed = []
    for frames in (dough_frames(0.6, 0.0, 0.2), dough_frames(0.66, 0.08, -0.4)):
        free = dough_model.retriever('lqt', **SPEED).path(t, *frames, start=START)
        steered = dough_model.retriever('lqt', via_points=[via], **SPEED)
        plan = steered.solve(0.0, 8.0, *frames, start=START)
        where, _ = resolve_via_point(via, *frames)
        tv = 0.55 * steered.duration
        at = plan.sample(np.array([tv])).positions[0]
        assert np.linalg.norm(at - where) <= via.tolerance
        report = plan.steering.vias[0]
        assert report.met and report.error == pytest.approx(np.linalg.norm(at - where))
        assert report.time == pytest.approx(tv)
        traj = plan.sample(t)
        assert np.linalg.norm(traj.positions - free.positions, axis=1).max() > 0.02
        far = np.abs(t - tv) > 2.0
        assert np.linalg.norm(traj.positions[far] - free.positions[far], axis=1).max() < 1e-3
        passed.append(where)
    frames = dough_frames(0.66, 0.08, -0.4)
    np.testing.assert_allclose(passed[1], frames[1][1][1:] + [0.0, 0.0, 0.06])


def test_a_pose_via_point_passes_the_position_and_the_orientation(place_model):
    model, situations = place_model
    A, b = situations[0].frames()
    r0 = model.retriever('lqt', **SPEED)
    start = RobotState([0.35, 0.0, 0.45], orientation=r0.products(A, b).means[0, 4:])
    free = r0.path([6.5], A, b, start=start)
    q_via = quat.multiply(free.orientations[0], quat.exp(np.array([0.0, 0.0, 0.3])))
    via = ViaPoint(free.positions[0] + [0.0, 0.02, 0.04], time=6.5, orientation=q_via,
                   tolerance=0.002, angular_tolerance=math.radians(1.0))
    steered = model.retriever('lqt', via_points=[via], **SPEED)
    plan = steered.solve(0.0, 10.0, A, b, start=start)
    at = plan.sample(np.array([6.5]))
    assert np.linalg.norm(at.positions[0] - via.position) <= 0.002
    assert quat.angle_between(at.orientations[0], q_via) <= math.radians(1.0)
    assert plan.steering.vias[0].angle == pytest.approx(
        float(quat.angle_between(at.orientations[0], q_via)))
    assert '1 via-points' in steered.description


def test_step_replans_at_once_when_steered_and_keeps_a_passed_via_point_behind(dough_model):
    retriever = dough_model.retriever('lqt', duration=8.0, replan_interval=10.0, **SPEED)
    A, b = dough_frames(0.6, 0.0, 0.0)
    products = retriever.products(A, b)
    retriever.step(0.0, 0.01, A, b, state=START, products=products)
    plan = retriever.plan
    retriever.step(0.5, 0.01, A, b, state=START, products=products)
    assert retriever.plan is plan
    retriever.steer(via_points=[ViaPoint([0.55, 0.05, 0.25], time=3.0),
                    ViaPoint([0.4, 0.0, 0.4], time=0.2, name='early')])
    state = RobotState(plan.sample(np.array([1.0])).positions[0])
    step = retriever.step(1.0, 0.01, A, b, state=state, products=products)
    assert retriever.plan is not plan                     # despite replan_interval
    np.testing.assert_allclose(step.positions[0], state.position)
    results = {v.via.name: v for v in retriever.plan.steering.vias}
    assert results['early'].passed and results['early'].met
    assert results[''].error <= 0.002
    retriever.steer(via_points=[])
    retriever.step(1.1, 0.01, A, b, state=state, products=products)
    assert retriever.via_points == () and retriever.plan.steering.vias == ()


def test_a_keep_out_region_in_a_task_frame_is_avoided_within_the_speed_bound(place_model):
    """A sphere of 4 cm on the learned carry, in the target frame (it moves with it)."""
    model, situations = place_model
    A, b = situations[1].frames()
    start = RobotState([0.35, 0.0, 0.45])
    free = model.retriever('lqt', **SPEED).path(np.linspace(0, 10, 501), A, b, start=start)
    on_path = free.positions[300]
    R, o = A[2, 1:, 1:], b[2, 1:]
    region = KeepOutRegion(R.T @ (on_path - o), radius=0.04, frame=2, name='ball')
    steered = model.retriever('lqt', keep_out=[region], **SPEED)
    plan = steered.solve(0.0, 10.0, A, b, start=start)
    dense = plan.sample(np.linspace(0, 10, 5001))
    ball = resolve_region(region, A, b)
    assert path_clearance(ball, dense.positions) >= 0.0
    assert plan.steering.met and plan.steering.clearances[0] >= 0.0
    assert plan.bounds_met and plan.peak_speeds[0] <= 0.5 * (1 + 1e-9)
    np.testing.assert_allclose(ball.centre, on_path, atol=1e-12)


def test_with_frames_per_time_the_region_and_the_via_point_move_along(dough_model):
    """path() with frames per time: the region is where its frame is at each knot, the
    via-point where its frame is at the via-point's time."""
    t = np.linspace(0, 8, 201)
    doughs = [Dough(0.6 + 0.1 * s, 0.0, 0.0) for s in np.linspace(0, 1, t.size)]
    A, b = per_step_frames(doughs)
    region = KeepOutRegion([0.0, 0.0, 0.03], radius=0.05, frame=1)
    via = ViaPoint([0.0, 0.0, 0.12], time=6.0, frame=1)
    steered = dough_model.retriever('lqt', keep_out=[region], via_points=[via], **SPEED)
    traj = steered.path(t, A, b, start=START)
    i = int(np.searchsorted(t, 6.0))
    np.testing.assert_allclose(traj.positions[i], b[i, 1, 1:] + [0.0, 0.0, 0.12], atol=0.003)
    dist = [resolve_region(region, A[k], b[k]).signed_distance(traj.positions[k:k + 1])[0][0]
            for k in range(t.size)]
    assert min(dist) >= 0.0



def test_a_plan_made_before_the_latest_steering_is_not_adopted(dough_model):
    """A planning thread's plan (plan_for, then adopt) overtaken by steer(): dropped, and a
    re-plan is asked for again; one made after it is adopted."""
    retriever = dough_model.retriever('lqt', duration=8.0, replan_interval=10.0, **SPEED)
    A, b = dough_frames(0.6, 0.0, 0.0)
    products = retriever.products(A, b)
    retriever.step(0.0, 0.01, A, b, state=START, products=products)
    first, key = retriever.plan, retriever.frames_key(A, b, products)
    stale = retriever.plan_for(0.5, A, b, state=START, products=products)
    retriever.steer(via_points=[ViaPoint([0.55, 0.05, 0.25], time=3.0)])
    retriever.adopt(stale, key, 0.5)
    assert retriever.plan is first and retriever.needs_plan(0.5, A, b, products)
    fresh = retriever.plan_for(0.5, A, b, state=START, products=products)
    retriever.adopt(fresh, key, 0.5)
    assert retriever.plan is fresh and not retriever.needs_plan(0.6, A, b, products)
    assert fresh.steering.vias[0].met

@pytest.mark.parametrize('case', ['start inside', 'unreachable', 'via in region',
                                  'unknown frame', 'orientation', 'after the end'])
def test_try_steer_refuses_with_one_line_and_changes_nothing(dough_model, case):
    retriever = dough_model.retriever('lqt', duration=8.0, **SPEED)
    A, b = dough_frames(0.6, 0.0, 0.0)
    products = retriever.products(A, b)
    retriever.step(0.0, 0.01, A, b, state=START, products=products)
    kept = ViaPoint([0.5, 0.0, 0.3], time=4.0, name='kept')
    retriever.try_steer(0.0, A, b, via_points=[kept], state=START, products=products)
    plan = retriever.plan
    options, match = {
        'start inside': ({'keep_out': [KeepOutRegion([0.41, 0.0, 0.4], radius=0.05)]},
                         r'contains the tool: its start lies 40\.0 mm inside'),
        'unreachable': ({'via_points': [ViaPoint([0.4, 0.9, 0.4], time=0.8, name='far')]},
                        "via-point 'far' is unreachable: the plan passes"),
        'via in region': ({'via_points': [kept], 'keep_out': [
            KeepOutRegion([0.5, 0.0, 0.31], radius=0.03, name='ball')]},
            "via-point 'kept' lies inside keep-out region 'ball'"),
        'unknown frame': ({'via_points': [ViaPoint([0.0, 0.0, 0.1], time=1.0, frame=2)]},
                          'frame 2 does not exist'),
        'orientation': ({'via_points': [ViaPoint([0.4, 0.0, 0.3], time=1.0,
                                                 orientation=[0, 0, 0, 1.0])]},
                        'this model plans positions only'),
        'after the end': ({'via_points': [ViaPoint([0.4, 0.0, 0.3], time=9.0)]},
                          'after the end of the 8.00 s movement'),
    }[case]
    with pytest.raises(ValueError, match=match) as err:
        retriever.try_steer(0.0, A, b, state=START, products=products, **options)
    assert '\n' not in str(err.value)
    assert retriever.plan is plan and retriever.via_points == (kept,)
    assert retriever.keep_out == ()
    retriever.step(0.01, 0.01, A, b, state=START, products=products)
    assert retriever.plan is plan                           # no re-plan pending either


@pytest.mark.parametrize('kwargs, match', [
    ({'position': [0.0, 0.0, 0.1]}, 'exactly one of time'),
    ({'position': [0.0, 0.0, 0.1], 'time': 1.0, 'phase': 0.5}, 'exactly one of time'),
    ({'position': [0.0, np.nan, 0.1], 'time': 1.0}, 'NaN'),
    ({'position': [0.0, 0.0, 0.1], 'phase': 1.5}, r'phase must be in \[0, 1\]'),
    ({'position': [0.0, 0.0, 0.1], 'time': -1.0}, 'time must be >= 0'),
    ({'position': [0.0, 0.0, 0.1], 'time': 1.0, 'frame': -1}, 'frame must be'),
    ({'position': [0.0, 0.0, 0.1], 'time': 1.0, 'tolerance': 0.0}, 'tolerance must be'),
    ({'position': [0.0, 0.0, 0.1], 'time': 1.0, 'orientation': [0, 0, 0, 2.0]}, 'unit length'),
])
def test_bad_via_points_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ViaPoint(**kwargs)


def test_bad_regions_are_refused():
    with pytest.raises(ValueError, match='radius must be'):
        KeepOutRegion([0.0, 0.0, 0.0], radius=-0.1)
    with pytest.raises(ValueError, match='radius > 0 or half_extents'):
        KeepOutRegion([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='NaN'):
        KeepOutRegion([0.0, np.inf, 0.0], radius=0.1)
    with pytest.raises(ValueError, match='shape'):
        KeepOutRegion([0.0, 0.0, 0.0], half_extents=[0.1, 0.1])
    with pytest.raises(ValueError, match='names must be distinct'):
        check_steering([ViaPoint([0, 0, 0.1], time=1.0, name='a')],
                       [KeepOutRegion([1.0, 0, 0], radius=0.1, name='a')],
                       n_frames=2, d=3, poses=False, duration=5.0)
