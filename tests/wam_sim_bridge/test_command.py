"""Parsing and validation of the impedance commands (impedance_v1, 19 values; impedance_v2, 33)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tp_gmm_core.frames import rotation_to_quaternion as matrix_to_quaternion
from wam_sim_bridge.command import (
    IMPEDANCE_LABEL,
    IMPEDANCE_SIZE,
    IMPEDANCE_V2_LABEL,
    IMPEDANCE_V2_SIZE,
    CommandError,
    CommandLimits,
    pack_impedance_command,
    pack_impedance_command_v2,
    parse_impedance_command,
)
from wam_sim_bridge.kinematics import pin_down_rotation
from wam_sim_bridge.wam_model import ToolGeometry

GOOD_POS = (0.55, 0.05, 0.15)
GOOD_Q = tuple(matrix_to_quaternion(pin_down_rotation(0.4)))


def cmd(position=GOOD_POS, quaternion=GOOD_Q, K=None, velocity=(0.0, 0.0, 0.0)):
    return pack_impedance_command(position, quaternion, 500 * np.eye(3) if K is None else K,
                                  velocity)


def test_round_trip():
    K = np.array([[400.0, 50, 0], [50, 600, 10], [0, 10, 300]])
    c = parse_impedance_command(cmd(K=K, velocity=(0.1, 0, 0)), dims=[(IMPEDANCE_LABEL, 19, 19)])
    assert c.position == pytest.approx(GOOD_POS)
    assert c.quaternion == pytest.approx(GOOD_Q)
    assert c.stiffness == pytest.approx(K)
    assert c.velocity == pytest.approx([0.1, 0, 0])
    assert c.yaw == pytest.approx(0.4)
    assert c.label == IMPEDANCE_LABEL and c.rotational_stiffness is None
    assert c.damping_ratio is None and not np.any(c.angular_velocity)
    assert len(cmd()) == IMPEDANCE_SIZE


def test_quaternion_is_normalised_and_empty_layout_accepted():
    c = parse_impedance_command(pack_impedance_command(GOOD_POS, np.asarray(GOOD_Q) * 3.0,
                                                       500 * np.eye(3)))
    assert np.linalg.norm(c.quaternion) == pytest.approx(1.0)


@pytest.mark.parametrize('data, reason', [
    (np.r_[cmd()[:5], np.nan, cmd()[6:]], 'non-finite'),
    (np.r_[cmd()[:8], np.inf, cmd()[9:]], 'non-finite'),
    (cmd()[:18], 'needs 19 values'),
    (np.r_[cmd(), 0.0], 'needs 19 values'),
    (np.r_[cmd(), np.zeros(13)], 'needs 19 values'),
    (cmd(quaternion=(0, 0, 0, 0)), 'zero'),
    (cmd(K=[[500, 100, 0], [0, 500, 0], [0, 0, 500]]), 'not symmetric'),
    (cmd(K=np.diag([500, -1.0, 500])), 'not positive definite'),
    (cmd(K=np.zeros((3, 3))), 'not positive definite'),
    (cmd(K=[[100, 200, 0], [200, 100, 0], [0, 0, 100]]), 'not positive definite'),
    (cmd(K=np.diag([500, 500, 2e5])), 'outside the range the driver applies'),
    (cmd(K=np.diag([500, 500, 3000])), r'refused, not clipped'),
    (cmd(K=np.diag([5.0, 500, 500])), 'outside the range'),
    (cmd(position=(0.55, 0.05, -0.10)), 'z=-0.100'),
    (cmd(position=(1.5, 0.0, 0.3)), 'x=1.500'),
    (cmd(position=(0.55, 0.9, 0.3)), 'y=0.900'),
    (cmd(position=(0.84, 0.55, 0.05)), 'out of reach'),
    (cmd(velocity=(3.0, 0, 0)), 'feed-forward velocity'),
])
def test_bad_commands_are_rejected_with_a_reason(data, reason):
    with pytest.raises(CommandError, match=reason):
        parse_impedance_command(data)


def test_bad_layout_is_rejected():
    with pytest.raises(CommandError, match='layout'):
        parse_impedance_command(cmd(), dims=[('impedance_v0', 19, 19)])
    with pytest.raises(CommandError, match='layout'):
        parse_impedance_command(cmd(), dims=[(IMPEDANCE_LABEL, 19, 19), ('x', 1, 1)])


def test_non_numbers_are_rejected():
    with pytest.raises(CommandError):
        parse_impedance_command(['a'] * 19)


def test_a_stiffness_at_its_bounds_is_accepted(rng):
    # The reproducer clips eigenvalues to its bounds (2000 N/m by default, the driver's too);
    # turned back into a matrix they come out of eigvalsh as 2000.0000000002: no refusal.
    for _ in range(50):
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        K = R @ np.diag([10.0, 2000.0, 2000.0]) @ R.T
        Kr = R @ np.diag([0.5, 100.0, 100.0]) @ R.T
        parse_impedance_command(cmd(K=0.5 * (K + K.T)))
        parse_impedance_command(cmd2(K=0.5 * (K + K.T), Kr=0.5 * (Kr + Kr.T)))
    with pytest.raises(CommandError, match='outside the range'):
        parse_impedance_command(cmd(K=np.diag([500.0, 500.0, 2000.001])))


def test_limits_are_parameters():
    limits = CommandLimits(workspace_min=(0.0, -1.0, 0.0), workspace_max=(2.0, 1.0, 2.0),
                           max_reach=5.0)
    assert parse_impedance_command(cmd(position=(1.5, 0.0, 0.3)), limits).position[0] == 1.5
    with pytest.raises(ValueError):
        CommandLimits(workspace_min=(1, 0, 0), workspace_max=(0, 1, 1))
    with pytest.raises(ValueError):
        CommandLimits(stiffness_min=100.0, stiffness_max=10.0)
    with pytest.raises(ValueError, match='rotational_stiffness'):
        CommandLimits(rotational_stiffness_min=100.0, rotational_stiffness_max=10.0)
    soft = CommandLimits(stiffness_max=400.0)
    with pytest.raises(CommandError, match='outside the range'):
        parse_impedance_command(cmd(), soft)


def test_the_default_wrist_height_is_the_default_tools():
    # The reach check of a pin-down tool adds it to the tool point: a stale copy of the
    # tool's figure would check the wrong wrist position.
    assert CommandLimits().wrist_height == ToolGeometry().wrist_height


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0, max_size=25))
def test_any_input_is_either_valid_or_a_command_error(values):
    try:
        c = parse_impedance_command(values)
    except CommandError:
        return
    assert np.all(np.isfinite(c.stiffness)) and np.all(np.linalg.eigvalsh(c.stiffness) > 0)
    assert np.all(np.isfinite(c.position)) and np.linalg.norm(c.quaternion) == pytest.approx(1.0)


# --- impedance_v2 -----------------------------------------------------------------------------
TILTED_Q = tuple(matrix_to_quaternion(pin_down_rotation(0.4) @ np.array(
    [[1.0, 0.0, 0.0], [0.0, np.cos(0.3), -np.sin(0.3)], [0.0, np.sin(0.3), np.cos(0.3)]])))


def cmd2(position=GOOD_POS, quaternion=TILTED_Q, K=None, Kr=None, velocity=(0.0, 0.0, 0.0),
         angular_velocity=(0.0, 0.0, 0.0), ratio=0.7, frame=0):
    return pack_impedance_command_v2(position, quaternion, 500 * np.eye(3) if K is None else K,
                                     np.diag([10.0, 20.0, 30.0]) if Kr is None else Kr,
                                     velocity, angular_velocity, ratio, frame)


def test_v2_round_trip():
    Kr = np.array([[20.0, 2.0, 0.0], [2.0, 30.0, 1.0], [0.0, 1.0, 15.0]])
    data = cmd2(Kr=Kr, velocity=(0.1, 0, 0), angular_velocity=(0, 0.2, 0))
    assert len(data) == IMPEDANCE_V2_SIZE
    for dims in ([(IMPEDANCE_V2_LABEL, 33, 33)], []):
        c = parse_impedance_command(data, dims=dims)
        assert c.label == IMPEDANCE_V2_LABEL
        assert c.position == pytest.approx(GOOD_POS)
        assert c.quaternion == pytest.approx(TILTED_Q)
        assert c.rotational_stiffness == pytest.approx(Kr)
        assert c.angular_velocity == pytest.approx([0, 0.2, 0])
        assert c.velocity == pytest.approx([0.1, 0, 0])
        assert c.damping_ratio == pytest.approx(0.7)


def test_v2_stiffness_in_the_attractor_frame_is_turned_into_the_base_frame():
    K, Kr = np.diag([200.0, 800.0, 1500.0]), np.diag([5.0, 20.0, 40.0])
    c = parse_impedance_command(cmd2(K=K, Kr=Kr, frame=1))
    R = c.rotation
    assert c.stiffness == pytest.approx(R @ K @ R.T)
    assert c.rotational_stiffness == pytest.approx(R @ Kr @ R.T)
    base = parse_impedance_command(cmd2(K=K, Kr=Kr, frame=0))
    assert base.rotational_stiffness == pytest.approx(Kr)


def _set(data, index, value):
    out = np.array(data, dtype=float)
    out[index] = value
    return out


@pytest.mark.parametrize('data, reason', [
    (_set(cmd2(), 20, np.nan), 'non-finite'),
    (_set(cmd2(), 31, np.inf), 'non-finite'),
    (cmd2()[:32], 'needs 19 values'),
    (cmd2(Kr=[[10, 5, 0], [0, 20, 0], [0, 0, 30]]), 'rotational stiffness K_r is not symmetric'),
    (cmd2(Kr=np.diag([10.0, -1.0, 30.0])), 'rotational stiffness K_r is not positive definite'),
    (cmd2(Kr=np.zeros((3, 3))), 'K_r is not positive definite'),
    (cmd2(Kr=np.diag([10.0, 20.0, 150.0])), 'K_r eigenvalues .* refused, not clipped'),
    (cmd2(Kr=np.diag([0.1, 20.0, 30.0])), 'K_r eigenvalues .* outside the range'),
    (cmd2(K=np.diag([500.0, 500.0, 2500.0])), 'stiffness K eigenvalues'),
    (cmd2(angular_velocity=(0.0, 0.0, 5.0)), 'angular velocity'),
    (cmd2(velocity=(2.0, 0.0, 0.0)), 'feed-forward velocity'),
    (cmd2(ratio=0.0), 'damping ratio'),
    (cmd2(ratio=3.0), 'damping ratio'),
    (cmd2(ratio=-1.0), 'damping ratio'),
    (cmd2(frame=2), 'stiffness_frame'),
    (cmd2(frame=0.5), 'stiffness_frame'),
    (cmd2(quaternion=(0, 0, 0, 0)), 'zero'),
    (cmd2(position=(0.55, 0.05, -0.10)), 'z=-0.100'),
])
def test_bad_v2_commands_are_rejected_with_a_reason(data, reason):
    with pytest.raises(CommandError, match=reason):
        parse_impedance_command(data)


def test_v2_layout_must_match_its_size():
    with pytest.raises(CommandError, match='needs 33 values'):
        parse_impedance_command(cmd(), dims=[(IMPEDANCE_V2_LABEL, 33, 33)])
    with pytest.raises(CommandError, match='needs 19 values'):
        parse_impedance_command(cmd2(), dims=[(IMPEDANCE_LABEL, 19, 19)])
    with pytest.raises(CommandError, match='layout'):
        parse_impedance_command(cmd2(), dims=[(IMPEDANCE_V2_LABEL, 19, 19)])
