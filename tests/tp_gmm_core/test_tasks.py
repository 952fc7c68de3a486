"""The dough-rolling task: the demonstration generator and the situation samplers of the
benchmark."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from tp_gmm_core import tasks


def test_nominal_demonstration_reaches_the_centre_rolls_along_the_minor_axis_and_lifts():
    dough = tasks.Dough(0.6, 0.1, 0.7)
    demo = tasks.dough_rolling_demo(dough, rng=np.random.default_rng(0), variability=0.0)
    assert demo.data.shape == (401, 4)
    np.testing.assert_allclose(demo.x[0], tasks.DEFAULT_START)
    local = dough.to_local(demo.x)
    t = demo.t / demo.t[-1]
    rolling = (t > 0.3) & (t < 0.85)
    np.testing.assert_allclose(local[rolling, 1:],
                               np.broadcast_to([0.0, tasks.PIN_RADIUS], (rolling.sum(), 2)),
                               atol=1e-12)
    assert np.ptp(local[rolling, 0]) == pytest.approx(0.75 * dough.minor, rel=1e-3)
    assert demo.x[-1, 2] == pytest.approx(dough.thickness + tasks.PIN_RADIUS + 0.15)


def test_demonstrations_are_reproducible_for_a_seed_and_vary_between_seeds():
    dough = tasks.Dough(0.5, 0.0, 0.0)
    a = tasks.dough_rolling_demo(dough, rng=np.random.default_rng(3))
    b = tasks.dough_rolling_demo(dough, rng=np.random.default_rng(3))
    c = tasks.dough_rolling_demo(dough, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(a.x, b.x)
    assert np.abs(a.x - c.x).max() > 0.005


def test_dataset_and_frames_follow_the_paper():
    doughs = [tasks.Dough(0.5, 0.0, 0.2), tasks.Dough(0.6, 0.1, -0.3)]
    demos = [tasks.dough_rolling_demo(d, rng=np.random.default_rng(i))
             for i, d in enumerate(doughs)]
    X, A, b, lengths = tasks.dataset_from_demos(demos)
    assert X.shape == (802, 4) and A.shape == (802, 2, 4, 4) and lengths.tolist() == [401, 401]
    np.testing.assert_array_equal(A[:, 0], np.broadcast_to(np.eye(4), (802, 4, 4)))
    np.testing.assert_array_equal(A[500, 1, 1:, 1:], doughs[1].rotation)
    np.testing.assert_array_equal(b[500, 1], [0.0, 0.6, 0.1, doughs[1].thickness])
    Am, bm = tasks.per_step_frames(doughs)
    np.testing.assert_array_equal(Am[1], tasks.task_frames(doughs[1], 1)[0][0])
    np.testing.assert_array_equal(bm[0], tasks.task_frames(doughs[0], 1)[1][0])


@pytest.mark.parametrize('seed', range(5))
def test_demonstrated_doughs_spread_over_the_area(seed):
    doughs = tasks.demonstration_doughs(np.random.default_rng(seed))
    assert len(doughs) == 4
    area = tasks.DEMONSTRATED_AREA
    for d in doughs:
        assert area.x[0] <= d.x <= area.x[1] and area.y[0] <= d.y <= area.y[1]
        assert area.yaw[0] <= d.yaw <= area.yaw[1]
    yaws = np.array([d.yaw for d in doughs])
    assert np.ptp(yaws) > 0.75 * np.ptp(area.yaw)
    pos = np.array([[d.x, d.y] for d in doughs])
    # Around the centre of the area, one per quadrant-ish: they enclose it.
    assert Delaunay(pos).find_simplex([np.mean(area.x), np.mean(area.y)]) >= 0
    again = tasks.demonstration_doughs(np.random.default_rng(seed))
    assert [(d.x, d.y, d.yaw) for d in again] == [(d.x, d.y, d.yaw) for d in doughs]


def test_interpolation_doughs_lie_inside_the_demonstrated_range():
    rng = np.random.default_rng(0)
    demo = tasks.demonstration_doughs(rng)
    new = tasks.interpolation_doughs(demo, 50, rng)
    hull = Delaunay(np.array([[d.x, d.y] for d in demo]))
    assert np.all(hull.find_simplex(np.array([[d.x, d.y] for d in new])) >= 0)
    yaws = [d.yaw for d in demo]
    assert all(min(yaws) <= d.yaw <= max(yaws) for d in new)


def test_extrapolation_doughs_lie_far_outside_with_unseen_orientations():
    rng = np.random.default_rng(1)
    demo = tasks.demonstration_doughs(rng)
    new = tasks.extrapolation_doughs(demo, 50, rng)
    pos = np.array([[d.x, d.y] for d in demo])
    lo, hi = pos.min(0), pos.max(0)
    p = np.array([[d.x, d.y] for d in new])
    gap = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)
    assert gap.min() >= 0.12 and gap.max() <= 0.30
    r = np.hypot(p[:, 0], p[:, 1])
    assert r.min() >= 0.35 and r.max() <= 0.90 and p[:, 0].min() >= 0.2
    yaws = np.array([d.yaw for d in demo])
    for d in new:
        # Angular distance to the demonstrated interval, on the circle of period pi.
        inside = yaws.min() <= d.yaw <= yaws.max()
        dist = min(abs(d.yaw - yaws.min()), abs(d.yaw - yaws.max()),
                   abs(d.yaw + np.pi - yaws.max()), abs(d.yaw - np.pi - yaws.min()))
        assert not inside and dist >= 0.35 - 1e-9


def test_situation_samplers_reject_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match='positive integer'):
        tasks.demonstration_doughs(rng, 0)
    with pytest.raises(ValueError, match='lo < hi'):
        tasks.SituationArea(x=(0.6, 0.5))
    with pytest.raises(ValueError, match='inside'):
        tasks.SituationArea(yaw=(-2.0, 0.0))
    demo = tasks.demonstration_doughs(rng)
    with pytest.raises(ValueError, match='every orientation'):
        tasks.extrapolation_doughs(demo, 3, rng, yaw_margin=1.5)
    with pytest.raises(ValueError, match='at least one'):
        tasks.interpolation_doughs([], 3, rng)
    with pytest.raises(ValueError, match='at least one'):
        tasks.per_step_frames([])


@pytest.mark.parametrize('duration, rate', [(0.0, 50.0), (8.0, -1.0), (np.nan, 50.0)])
def test_the_teacher_refuses_a_bad_duration_or_rate_with_one_message(duration, rate):
    """Both tasks' demonstrations share the teacher's clock, NaN included."""
    situation = tasks.PlaceSituation(tasks.TablePose(0.5, 0.2, 0.0),
                                     tasks.TablePose(0.5, -0.2, 0.0))
    dough = tasks.Dough(0.6, 0.0, 0.0)
    for call in (lambda: tasks.dough_rolling_demo(dough, duration=duration, rate=rate),
                 lambda: tasks.approach_place_demo(situation, duration=duration, rate=rate)):
        with pytest.raises(ValueError, match='duration and rate must be positive'):
            call()


# -------------------------------------------------------------- the task family (issue 10)
def test_a_task_of_the_family_sets_strokes_stroke_length_start_size_and_duration():
    task = tasks.DoughTask(n_strokes=3, stroke_fraction=0.5, start=(0.35, 0.1, 0.45), duration=6.0,
                           minor=0.18, major=0.27, thickness=0.03)
    dough = task.dough(0.6, 0.0, 0.4)
    assert (dough.minor, dough.major, dough.thickness) == (0.18, 0.27, 0.03)
    nominal = task.nominal(dough)
    np.testing.assert_allclose(nominal.x[0], task.start)
    assert nominal.t[-1] == pytest.approx(6.0) and len(nominal.t) == 301
    s = nominal.t / nominal.t[-1]
    local = dough.to_local(nominal.x)[(s > 0.3) & (s < 0.85), 0]
    assert np.ptp(local) == pytest.approx(0.5 * 0.18, rel=1e-3)
    crossings = np.sum(np.diff(np.sign(local[np.abs(local) > 1e-4])) != 0)
    assert crossings == 2 * 3 - 1                     # 3 back-and-forth strokes about the centre
    demo = task.demo(dough, np.random.default_rng(1))
    assert np.abs(demo.x - nominal.x).max() > 0.003   # the teacher varies


def test_family_samples_stay_in_their_ranges_and_refuse_bad_tasks():
    fam = tasks.DOUGH_TASK_FAMILY
    rng = np.random.default_rng(0)
    sampled = [fam.sample(rng) for _ in range(200)]
    assert {t.n_strokes for t in sampled} == set(range(fam.n_strokes[0], fam.n_strokes[1] + 1))
    for t in sampled:
        assert fam.stroke_fraction[0] <= t.stroke_fraction <= fam.stroke_fraction[1]
        assert fam.minor[0] <= t.minor <= fam.minor[1]
        assert fam.aspect[0] <= t.major / t.minor <= fam.aspect[1]
        offset = np.linalg.norm(np.subtract(t.start, tasks.DEFAULT_START))
        assert offset <= fam.start_radius + 1e-12
    with pytest.raises(ValueError, match='n_strokes'):
        tasks.DoughTask(n_strokes=0)
    with pytest.raises(ValueError, match='stroke_fraction'):
        tasks.DoughTask(stroke_fraction=1.5)
    with pytest.raises(ValueError, match='minor <= major'):
        tasks.DoughTask(minor=0.3, major=0.2)
