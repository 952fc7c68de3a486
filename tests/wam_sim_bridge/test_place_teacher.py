"""The place task's simulated teacher: its reference and its wrench (no simulator)."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import quaternion as quat
from tp_gmm_core.tasks.approach_place import PlaceSituation, TablePose
from wam_sim_bridge.place_teacher import APPROACH, PlaceTeacher
from wam_sim_bridge.scene import GRAVITY
from wam_sim_bridge.teacher import TeacherGains

SITUATION = PlaceSituation(TablePose(0.45, 0.25, 0.4), TablePose(0.55, -0.25, -0.3))
START = np.array([0.36, 0.02, 0.43])
START_Q = quat.exp(np.array([np.pi, 0.0, 0.0]) + [0.0, 0.2, 0.1])


def make(seed=0, **kw):
    return PlaceTeacher(SITUATION, START, START_Q, np.random.default_rng(seed), duration=10.0,
                        rate=200.0, **kw)


def test_reference_starts_at_the_tool_pose_and_becomes_the_demonstration():
    t = make()
    x, v, q, w = t.reference(0.0)
    assert x == pytest.approx(START) and quat.angle_between(q, START_Q) < 1e-9
    later = t.t >= APPROACH * t.duration
    # Smoothed a little: most where the tremor steps down (a jump of up to ~2 mm there).
    assert np.abs(t.x[later] - t.demo.x[later]).max() < 3e-3
    assert np.median(np.abs(t.x[later] - t.demo.x[later])) < 2e-4
    assert np.degrees(quat.angle_between(t.q[later], t.demo.q[later])).max() < 1e-6
    # The hand moves smoothly: no velocity spike where the demonstration's tremor steps down.
    assert np.linalg.norm(t.v, axis=1).max() < 0.45           # 0.63 m/s unsmoothed
    # Its angular velocity integrates to its orientations.
    dq = quat.exp(w * (t.t[1] - t.t[0]))
    assert quat.angle_between(quat.multiply(dq, q), t.q[1]) < 1e-3


def test_demonstrations_vary_with_the_generator():
    a, b = make(0), make(1)
    assert np.abs(a.x - b.x).max() > 0.003
    assert np.degrees(quat.angle_between(a.q, b.q)).max() > 1.0
    assert make(0).x == pytest.approx(a.x)


def test_wrench_pulls_and_turns_towards_the_reference_and_holds_the_payload():
    mass = [0.0]
    t = make(payload=lambda: mass[0])
    g = TeacherGains()
    x, v, q, w = t.reference(5.0)
    R = quat.to_rotation_matrix(q)
    force, torque = t.wrench(5.0, x, v, R, w)
    assert force == pytest.approx(np.zeros(3), abs=1e-9)
    assert torque == pytest.approx(np.zeros(3), abs=1e-9)
    mass[0] = 0.1
    force, _ = t.wrench(5.0, x, v, R, w)
    assert force == pytest.approx([0.0, 0.0, 0.1 * GRAVITY])
    force, _ = t.wrench(5.0, x + [0.01, 0.0, 0.0], v, R, w)
    assert force[0] == pytest.approx(-g.stiffness * 0.01)
    turned = quat.to_rotation_matrix(quat.multiply(quat.exp(np.array([0.0, 0.0, 0.1])), q))
    _, torque = t.wrench(5.0, x, v, turned, w)       # turned by 0.1 rad about the vertical
    assert torque == pytest.approx([0.0, 0.0, -g.orientation_stiffness * 0.1], abs=1e-6)


def test_done_and_bad_input():
    t = make()
    assert not t.done(9.99) and t.done(10.0)
    with pytest.raises(ValueError, match='duration'):
        PlaceTeacher(SITUATION, START, START_Q, np.random.default_rng(0), duration=0.0)
    with pytest.raises(ValueError, match='not unit length'):
        PlaceTeacher(SITUATION, START, [0.0, 0.0, 0.0, 2.0], np.random.default_rng(0))
