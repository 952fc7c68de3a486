"""The impedance command mapped onto fzi's and franka's Cartesian controllers (no ROS)."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import quaternion as quat
from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
from tp_gmm_nodes.cartesian_bridge import (
    FLAVOURS,
    CartesianAdapterConfig,
    parameters_changed,
    setpoint,
)
from tp_gmm_runtime.messages import decode_impedance, encode_impedance, encode_impedance_v2

Q = rotation_to_quaternion(yaw_rotation(0.6) @ np.diag([1.0, -1.0, -1.0]))
R = quat.to_rotation_matrix(Q)
K_TOOL, KR_TOOL = np.diag([300.0, 900.0, 1500.0]), np.diag([8.0, 20.0, 35.0])


def _v2(K=None, Kr=None):
    K = R @ K_TOOL @ R.T if K is None else K
    Kr = R @ KR_TOOL @ R.T if Kr is None else Kr
    return decode_impedance(encode_impedance_v2([0.5, 0.1, 0.2], Q, K, Kr))


def test_fzi_gets_the_stiffness_diagonal_in_the_tool_frame():
    sp = setpoint(_v2(), 'fzi_compliance')
    assert list(sp.parameters) == list(FLAVOURS['fzi_compliance'].parameters)
    assert [sp.parameters[f'stiffness.trans_{a}'] for a in 'xyz'] == pytest.approx(
        np.diag(K_TOOL))
    assert [sp.parameters[f'stiffness.rot_{a}'] for a in 'xyz'] == pytest.approx(
        np.diag(KR_TOOL))
    assert sp.dropped_coupling < 1e-9
    assert sp.position == pytest.approx([0.5, 0.1, 0.2]) and sp.quaternion == pytest.approx(Q)
    # in the base frame the same stiffness is coupled: the loss is reported
    base = setpoint(_v2(), 'fzi_compliance', compliance_frame='wam_base')
    assert base.dropped_coupling > 0.1
    assert base.parameters['stiffness.trans_z'] == pytest.approx(1500.0)


def test_franka_gets_the_smallest_eigenvalue_never_a_stiffer_arm():
    sp = setpoint(_v2(), 'franka_example')
    assert sp.parameters == pytest.approx({'translational_stiffness': 300.0,
                                           'rotational_stiffness': 8.0})


def test_a_first_layout_command_takes_the_default_rotational_stiffness():
    cmd = decode_impedance(encode_impedance([0.5, 0.0, 0.3], Q, 500 * np.eye(3)))
    sp = setpoint(cmd, 'fzi_compliance', default_rotational_stiffness=25.0)
    assert sp.parameters['stiffness.rot_y'] == pytest.approx(25.0)


@pytest.mark.parametrize('kwargs, match', [({'flavour': 'kuka'}, 'flavour'),
                                           ({'compliance_frame': 'tool0'}, 'compliance_frame')])
def test_bad_mappings_are_refused(kwargs, match):
    args = {'flavour': 'fzi_compliance', **kwargs}
    with pytest.raises(ValueError, match=match):
        setpoint(_v2(), args.pop('flavour'), **args)


def test_parameters_are_set_again_only_when_they_changed():
    old = {'a': 100.0, 'b': 10.0}
    assert parameters_changed(None, old, 0.02)
    assert not parameters_changed(old, {'a': 101.0, 'b': 10.1}, 0.02)
    assert parameters_changed(old, {'a': 110.0, 'b': 10.0}, 0.02)


def test_the_adapter_finds_the_controllers_topic_and_service():
    c = CartesianAdapterConfig()
    assert c.target() == '/cartesian_compliance_controller/target_frame'
    f = CartesianAdapterConfig(flavour='franka_example', controller='my_impedance')
    assert f.target() == '/my_impedance/equilibrium_pose'
    assert f.controller_node() == '/my_impedance'
    with pytest.raises(ValueError, match='flavour'):
        CartesianAdapterConfig(flavour='kuka')
