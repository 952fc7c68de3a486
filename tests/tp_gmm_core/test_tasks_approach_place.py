"""The approach-and-place task: orientation follows the frames, situations lie where stated."""
from __future__ import annotations

import numpy as np
import pytest

import tp_gmm_core.tasks as tasks
from tp_gmm_core import quaternion as quat
from tp_gmm_core.tasks import approach_place as place

SITUATION = place.PlaceSituation(place.TablePose(0.5, 0.25, 0.6),
                                 place.TablePose(0.45, -0.3, -0.9, height=0.01))


def _at(demo, fraction):
    i = int(np.argmin(np.abs(demo.t / demo.t[-1] - fraction)))
    return demo.x[i], demo.q[i]


def test_nominal_motion_grasps_and_places_aligned_with_each_frame():
    demo = place.approach_place_demo(SITUATION, variability=0.0)
    obj, target = SITUATION.obj, SITUATION.target
    x, q = _at(demo, 0.38)                                        # grasping
    np.testing.assert_allclose(x, obj.position, atol=1e-12)
    assert quat.angle_between(q, quat.multiply(obj.quaternion, place.GRIPPER_DOWN)) < 1e-9
    x, q = _at(demo, 0.88)                                        # placed
    np.testing.assert_allclose(x, target.position + [0, 0, obj.height], atol=1e-12)
    assert quat.angle_between(q, quat.multiply(target.quaternion, place.GRIPPER_DOWN)) < 1e-9
    x, _ = _at(demo, 0.30)
    assert obj.position[2] < x[2] < obj.position[2] + place.HOVER   # descending onto the object
    _, q = _at(demo, 0.65)                                        # midway in the carry: tilted
    tool_z = quat.to_rotation_matrix(q) @ [0, 0, 1.0]
    tilt_deg = np.rad2deg(np.arccos(-tool_z[2]))
    assert tilt_deg == pytest.approx(np.rad2deg(place.CARRY_TILT), abs=0.5)
    assert demo.x[:, 2].max() > obj.height + place.LIFT
    assert demo.data.shape == (len(demo.t), 8) and np.all(demo.q[:, 3] >= 0)


def test_variability_is_seeded_and_human_sized():
    a = place.approach_place_demo(SITUATION, rng=np.random.default_rng(4))
    b = place.approach_place_demo(SITUATION, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(a.data, b.data)
    nominal = place.approach_place_demo(SITUATION, variability=0.0)
    dev = np.linalg.norm(a.x - nominal.x, axis=1)
    ang = np.rad2deg(quat.angle_between(a.q, nominal.q))
    assert 0.001 < dev.mean() < 0.03 and 0.3 < ang.mean() < 6
    np.testing.assert_allclose(np.linalg.norm(a.q, axis=1), 1.0, atol=1e-12)


def test_frames_and_dataset():
    A, b = SITUATION.frames()
    assert A.shape == (3, 4, 4) and b.shape == (3, 4)
    np.testing.assert_array_equal(A[0], np.eye(4))
    np.testing.assert_allclose(quat.from_rotation_matrix(A[1, 1:, 1:]),
                               quat.canonical(SITUATION.obj.quaternion))
    np.testing.assert_allclose(b[2, 1:], SITUATION.target.position)
    demos = [place.approach_place_demo(SITUATION, rng=np.random.default_rng(i), rate=5.0)
             for i in range(3)]
    X, A_n, b_n, lengths = place.place_dataset_from_demos(demos)
    assert X.shape == (153, 8) and A_n.shape == (153, 3, 4, 4) and b_n.shape == (153, 3, 4)
    assert lengths.tolist() == [51, 51, 51]
    np.testing.assert_array_equal(place.place_task_frames(SITUATION, 2)[0][1], A)


def test_demonstrated_and_new_situations_lie_where_stated():
    rng = np.random.default_rng(0)
    demo = place.demonstration_place_situations(rng, 8)
    yaws = np.array([[s.obj.yaw, s.target.yaw] for s in demo])
    assert np.all((yaws >= place.PLACE_AREA.yaw[0]) & (yaws <= place.PLACE_AREA.yaw[1]))
    assert all(0.38 <= s.obj.x <= 0.62 and 0.14 <= s.obj.y <= 0.36 and s.target.y < 0
               for s in demo)
    new = place.new_place_situations(demo, 30, rng)
    lo, hi = yaws.min(), yaws.max()
    for s in new:
        for pose, key in ((s.obj, 'obj'), (s.target, 'target')):
            assert pose.yaw >= hi + 0.25 - 1e-12 or pose.yaw <= lo - 0.25 + 1e-12
            pts = np.array([[getattr(d, key).x, getattr(d, key).y] for d in demo])
            xy = np.array([pose.x, pose.y])
            gap = np.linalg.norm(np.maximum(np.maximum(pts.min(0) - xy, xy - pts.max(0)), 0))
            assert 0.08 - 1e-12 <= gap <= 0.20 + 1e-12
        assert abs(np.angle(np.exp(1j * (s.target.yaw - s.obj.yaw)))) <= np.pi / 2 + 1e-12
    turns = [abs(np.angle(np.exp(1j * (s.target.yaw - s.obj.yaw))))
             for s in place.new_place_situations(demo, 30, rng, max_relative_yaw=None)]
    assert max(turns) > np.pi / 2


def test_bad_inputs_raise_value_errors():
    for call, match in ((lambda: place.TablePose(0.5, np.nan, 0.0), 'finite'),
                        (lambda: place.approach_place_demo(SITUATION, duration=0.0), 'positive'),
                        (lambda: place.demonstration_place_situations(np.random.default_rng(0), 0),
                         'positive integer'),
                        (lambda: place.new_place_situations([], 2, np.random.default_rng(0)),
                         'at least one'),
                        (lambda: place.place_dataset_from_demos([]), 'at least one')):
        with pytest.raises(ValueError, match=match):
            call()


def test_the_dough_names_are_still_exported_next_to_the_new_ones():
    for name in ('Dough', 'dough_rolling_demo', 'task_frames', 'dataset_from_demos',
                 'DEMONSTRATED_AREA', 'PlaceSituation', 'approach_place_demo', 'place_task_frames',
                 'new_place_situations'):
        assert name in tasks.__all__ and hasattr(tasks, name)
    assert len(set(tasks.__all__)) == len(tasks.__all__)
