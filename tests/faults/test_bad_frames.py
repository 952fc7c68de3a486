"""Bad input: dough frames with NaN, a singular rotation, a non-unit quaternion, and friends.

* A running ``reproducer`` (real process) in the middle of a movement receives a burst of
  bad dough poses: every one is rejected in the log, the products do not change, and every
  impedance command sent meanwhile is finite and oriented by the last valid frame (nothing
  of a bad frame reaches the robot); a valid moved pose afterwards does change them (so the
  checks can see a change).
* Property-based (hypothesis): the frame validators the nodes rely on
  (``TaskFrames.update``/``validate_pose``, ``quaternion_to_rotation``, ``validate_rotation``,
  ``object_frame``, ``validate_frames``, ``TPGMM.product``) raise nothing but ``ValueError``
  on random arrays, and never return non-finite frames.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tp_gmm_core.frames import (
    object_frame,
    quaternion_to_rotation,
    validate_frames,
    validate_rotation,
)
from tp_gmm_nodes.reproduction import TaskFrames

pytestmark = [pytest.mark.faults,
              pytest.mark.filterwarnings('ignore::RuntimeWarning')]  # overflow in rejected input

BAD_POSES = [
    ('NaN position', (math.nan, 0.1, 0.02), (0, 0, 0, 1), 'is not 3 finite numbers'),
    ('infinite position', (0.6, math.inf, 0.02), (0, 0, 0, 1), 'is not 3 finite numbers'),
    ('NaN quaternion', (0.6, 0.1, 0.02), (math.nan, 0, 0, 1), 'NaN'),
    ('zero quaternion (singular rotation)', (0.6, 0.1, 0.02), (0, 0, 0, 0), 'not unit length'),
    ('quaternion of norm 2', (0.6, 0.1, 0.02), (0, 0, 0, 2), 'not unit length'),
    ('quaternion of norm 0.9', (0.6, 0.1, 0.02), (0, 0, 0.3, 0.84), 'not unit length'),
    ('huge position', (1e6, 0.1, 0.02), (0, 0, 0, 1), 'outside the workspace'),
]


@pytest.mark.ros
def test_bad_frames_never_reach_the_robot(processes, ros_context, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Float64MultiArray, String

    from tp_gmm_core.frames import yaw_rotation
    from tp_gmm_nodes.reproduction import tool_orientation
    from tp_gmm_runtime.messages import arrays_to_pose, decode_impedance, decode_products

    from fault_helpers import FakeToolPoses, dough_pose, start_small_model_reproducer
    from ros_helpers import LATCHED, RosClient, start_reproducer, wait_for

    # No start blend: every command is then oriented by the dough frame alone (with it, the
    # first 1.5 s turn from the fake driver's orientation).
    proc = start_small_model_reproducer(processes, tmp_path, 30.0, start_blend_duration=0.0)
    client = RosClient(ros_context, 'bad_frames_test')
    driver = FakeToolPoses(client)
    try:
        products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
        commands = client.collect('/wam/impedance_command', Float64MultiArray)
        status = client.collect('/reproducer/status', String, LATCHED)
        pub = client.publisher('/dough/pose', PoseStamped)
        assert wait_for(lambda: 'model loaded' in status.last.data, 120), proc.output()
        yaw = 0.4
        assert wait_for(lambda: (pub.publish(dough_pose(0.6, 0.1, yaw)), len(products) > 0)[1], 60)
        seq = decode_products(products.last).frames_seq
        assert driver.wait_matched()
        res = start_reproducer(client)
        assert res.success, res.message
        assert wait_for(lambda: len(commands) > 20, 60)

        n_before = len(commands)
        # The reproducer keeps only the newest dough pose (keep last 1) and logs a rejection at
        # most once a second: each bad pose is sent until its reason is in the log.
        for name, p, q, reason in BAD_POSES:
            bad = arrays_to_pose(p, q, 'wam_base')
            assert wait_for(lambda: (pub.publish(bad), reason in proc.output())[1], 60, 0.1), \
                f'{name}: not rejected\n{proc.output()[-2000:]}'
        pub.publish(dough_pose(0.6, 0.1, yaw,
                               frame_id='camera_optical'))       # another frame: ignored
        assert proc.wait_for_output("dough pose in frame 'camera_optical'", 60)
        assert proc.output().count('rejected dough pose') >= 1  # throttled to one line a second
        assert wait_for(lambda: len(commands) > n_before + 20, 60) and proc.running
        assert decode_products(products.last).frames_seq == seq
        expected = tool_orientation(yaw_rotation(yaw))
        for msg in list(commands.messages):
            cmd = decode_impedance(msg)
            assert all(np.all(np.isfinite(v)) for v in cmd), cmd
            np.testing.assert_allclose(cmd.quaternion, expected, atol=1e-9)
            assert np.all(np.linalg.eigvalsh(cmd.stiffness) > 0)

        # A valid moved pose does get through: the checks above would have seen a change.
        pub.publish(dough_pose(0.62, 0.05, yaw + 0.3))
        assert wait_for(lambda: decode_products(products.last).frames_seq > seq, 60)
        moved = tool_orientation(yaw_rotation(yaw + 0.3))
        assert wait_for(lambda: np.allclose(decode_impedance(commands.last).quaternion, moved,
                                            atol=1e-9)
                        or status.last.data == 'done', 60)
        assert proc.running
    finally:
        driver.stop()
        client.close()
    assert processes.stop('reproducer') == 0


def test_each_bad_pose_is_rejected_by_task_frames_with_its_reason():
    frames = TaskFrames()
    assert frames.update((0.6, 0.1, 0.02), (0, 0, 0, 1))
    A, b = frames.A.copy(), frames.b.copy()
    for _name, p, q, reason in BAD_POSES:
        with pytest.raises(ValueError, match=reason):
            frames.update(p, q)
        np.testing.assert_array_equal(frames.A, A)
        np.testing.assert_array_equal(frames.b, b)


def test_singular_and_non_finite_frames_are_rejected_by_the_validators(tmp_path):
    from fault_helpers import small_model
    model = small_model(tmp_path / 'm.npz', n_components=3)
    good_A, good_b = np.tile(np.eye(4), (2, 1, 1)), np.zeros((2, 4))
    singular = good_A.copy()
    singular[1, 1:, 1:] = [[1, 0, 0], [0, 1, 0], [0, 0, 0]]           # a rotation with a zero axis
    nan_b = good_b.copy()
    nan_b[1, 2] = np.nan
    for A, b, match in ((singular, good_b, 'singular'), (np.zeros((2, 4, 4)), good_b, 'singular'),
                        (good_A, nan_b, 'NaN')):
        with pytest.raises(ValueError, match=match):
            validate_frames(A, b, n_dims=4, n_frames=2)
        with pytest.raises(ValueError, match=match):
            model.product(A, b)
    with pytest.raises(ValueError, match='not orthonormal'):
        object_frame([0.6, 0.0, 0.02], [[1, 0, 0], [0, 1, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match='reflection'):
        validate_rotation(np.diag([1.0, 1.0, -1.0]))


# ------------------------------------------------------------------------ properties
_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
_any_array = st.one_of(
    hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5),
               elements=_floats),
    hnp.arrays(st.sampled_from([np.int64, np.uint8, np.bool_]), hnp.array_shapes(max_dims=2,
                                                                                 max_side=5)),
    st.lists(_floats, max_size=6), st.text(max_size=5), st.none())
_vec = st.one_of(hnp.arrays(np.float64, st.sampled_from([(3,), (4,)]), elements=_floats),
                 _any_array)
_unit_quaternion = hnp.arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: q / np.linalg.norm(q))


@settings(max_examples=500, deadline=None)
@given(position=_vec, quaternion=st.one_of(_vec, _unit_quaternion))
def test_task_frames_raise_only_value_error_and_stay_finite(position, quaternion):
    frames = TaskFrames()
    try:
        frames.update(position, quaternion)
    except ValueError:
        assert not frames.ready
        return
    assert np.all(np.isfinite(frames.A)) and np.all(np.isfinite(frames.b))
    R = frames.rotation
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(value=st.one_of(_any_array, _unit_quaternion))
def test_quaternion_and_rotation_validators_raise_only_value_error(value):
    for check in (quaternion_to_rotation, validate_rotation):
        try:
            out = check(value)
        except ValueError:
            continue
        assert np.all(np.isfinite(out))


@settings(max_examples=300, deadline=None)
@given(position=_any_array, rotation=_any_array)
def test_object_frame_raises_only_value_error(position, rotation):
    try:
        A, b = object_frame(position, rotation)
    except ValueError:
        return
    assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))


_frames_A = st.one_of(
    hnp.arrays(np.float64, st.sampled_from([(2, 4, 4), (3, 2, 4, 4), (2, 3, 3), (2, 4, 3), (4,
                                                                                            4)]),
                                                                                            elements=_floats),
    hnp.arrays(np.float64, (2, 4, 4), elements=st.floats(-1e3, 1e3)),
    st.just(np.zeros((2, 4, 4))), st.just(np.tile(np.eye(4), (2, 1, 1)) * 1e-200), _any_array)
_frames_b = st.one_of(hnp.arrays(np.float64, st.sampled_from([(2, 4), (3, 2, 4), (2, 3)]),
                                 elements=_floats),
                      _any_array)


@pytest.fixture(scope='module')
def model(tmp_path_factory):
    from fault_helpers import small_model
    return small_model(tmp_path_factory.mktemp('m') / 'm.npz', n_components=3)


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(A=_frames_A, b=_frames_b)
def test_frame_validation_and_products_raise_only_value_error(model, A, b):
    try:
        validate_frames(A, b, n_dims=4, n_frames=2)
    except ValueError:
        pass
    try:
        mix = model.product(A, b)
    except ValueError:
        return
    assert np.all(np.isfinite(mix.means)) and np.all(np.isfinite(mix.covariances))
