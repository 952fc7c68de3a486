"""The reproducer's impedance policy: translational and rotational stiffness, angular velocity."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import quaternion as quat
from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
from tp_gmm_nodes.impedance import ImpedancePolicy, angular_velocity, clipped_precision
from tp_gmm_nodes.reproduction import ReproducerConfig


def test_rotational_stiffness_is_the_scaled_body_frame_precision_turned_into_the_base():
    policy = ImpedancePolicy(rotational_stiffness_scale=0.1, rotational_stiffness_min=5.0,
                             rotational_stiffness_max=60.0)
    q = rotation_to_quaternion(yaw_rotation(0.7) @ np.diag([1.0, -1.0, -1.0]))
    # The demonstrations agree about the tool's own z axis (2 deg), vary about x (20 deg).
    sd = np.radians([20.0, 6.0, 2.0])
    Kr = policy.rotational(np.diag(sd ** 2), q)
    R = quat.to_rotation_matrix(q)
    body = R.T @ Kr @ R
    assert body == pytest.approx(np.diag([5.0, 0.1 / sd[1] ** 2, 60.0]), rel=1e-9)
    assert Kr == pytest.approx(Kr.T)
    # A torque about the axis the demonstrations held still deflects the least.
    assert np.linalg.solve(Kr, R[:, 2]) @ R[:, 2] < np.linalg.solve(Kr, R[:, 0]) @ R[:, 0]


def test_without_a_rotation_covariance_the_constant_is_used():
    policy = ImpedancePolicy(rotational_stiffness=25.0)
    assert policy.rotational() == pytest.approx(25.0 * np.eye(3))
    with pytest.raises(ValueError, match='tangent at'):
        policy.rotational(np.eye(3) * 0.01)


@pytest.mark.parametrize('cov, match', [(np.diag([0.01, -0.01, 0.01]), 'positive definite'),
                                        (np.full((3, 3), np.nan), 'finite'),
                                        (np.eye(2), 'finite 3x3')])
def test_a_bad_rotation_covariance_is_refused(cov, match):
    with pytest.raises(ValueError, match=match):
        ImpedancePolicy().rotational(cov, [0.0, 0.0, 0.0, 1.0])


def test_the_translational_stiffness_is_unchanged():
    assert clipped_precision(np.diag([1e-6, 1e-5, 1e-3]), 0.01, 300, 2000) == \
        pytest.approx(np.diag([2000.0, 1000.0, 300.0]))
    assert ImpedancePolicy().stiffness(np.diag([1e-6, 1e-5, 1e-3])) == \
        pytest.approx(np.diag([2000.0, 1000.0, 300.0]))


def test_bad_policies_are_refused():
    with pytest.raises(ValueError, match='rotational'):
        ImpedancePolicy(rotational_stiffness_min=80.0, rotational_stiffness_max=60.0)
    with pytest.raises(ValueError, match='rotational'):
        ImpedancePolicy(rotational_stiffness=0.0)
    with pytest.raises(ValueError, match='rotational_stiffness_min'):
        ReproducerConfig(rotational_stiffness_min=80.0, rotational_stiffness_max=60.0)


def test_the_policy_comes_from_the_reproducers_parameters():
    config = ReproducerConfig(rotational_stiffness=12.0, rotational_stiffness_scale=0.5,
                              stiffness_min=100.0)
    policy = ImpedancePolicy.from_config(config)
    assert policy.rotational_stiffness == 12.0 and policy.rotational_stiffness_scale == 0.5
    assert policy.stiffness_min == 100.0


def test_angular_velocity_of_consecutive_orientations():
    q0 = rotation_to_quaternion(yaw_rotation(0.3) @ np.diag([1.0, -1.0, -1.0]))
    w = np.array([0.1, -0.2, 0.4])                       # rad/s in the base frame
    q1 = quat.multiply(quat.exp(w * 0.01), q0)           # turned in the base frame for 10 ms
    assert angular_velocity(q0, q1, 0.01, 5.0) == pytest.approx(w, rel=1e-6)
    assert np.linalg.norm(angular_velocity(q0, q1, 0.01, 0.2)) == pytest.approx(0.2)
    assert not np.any(angular_velocity(None, q1, 0.01, 5.0))
    assert not np.any(angular_velocity(q0, q1, 0.0, 5.0))
