"""Parsing and validation of the 19-value impedance command."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tp_gmm_core.frames import rotation_to_quaternion as matrix_to_quaternion
from wam_sim_bridge.command import (
    IMPEDANCE_LABEL,
    IMPEDANCE_SIZE,
    CommandError,
    CommandLimits,
    clip_stiffness,
    pack_impedance_command,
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
    assert not c.clipped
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
    (cmd(quaternion=(0, 0, 0, 0)), 'zero'),
    (cmd(K=[[500, 100, 0], [0, 500, 0], [0, 0, 500]]), 'not symmetric'),
    (cmd(K=np.diag([500, -1.0, 500])), 'not positive definite'),
    (cmd(K=np.zeros((3, 3))), 'not positive definite'),
    (cmd(K=[[100, 200, 0], [200, 100, 0], [0, 0, 100]]), 'not positive definite'),
    (cmd(K=np.diag([500, 500, 2e5])), 'safe bound'),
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


def test_stiffness_is_clipped_keeping_its_axes(rng):
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    K = R @ np.diag([1.0, 800.0, 5000.0]) @ R.T
    c = parse_impedance_command(cmd(K=K))
    assert c.clipped
    w, U = np.linalg.eigh(c.stiffness)
    assert w == pytest.approx([10.0, 800.0, 2000.0])
    assert np.abs(U.T @ R).max(axis=0) == pytest.approx(np.ones(3))  # same principal directions
    Kc, clipped = clip_stiffness(np.diag([20.0, 30.0, 40.0]), 10.0, 2000.0)
    assert not clipped and Kc == pytest.approx(np.diag([20.0, 30.0, 40.0]))


def test_limits_are_parameters():
    limits = CommandLimits(workspace_min=(0.0, -1.0, 0.0), workspace_max=(2.0, 1.0, 2.0),
                           max_reach=5.0)
    assert parse_impedance_command(cmd(position=(1.5, 0.0, 0.3)), limits).position[0] == 1.5
    with pytest.raises(ValueError):
        CommandLimits(workspace_min=(1, 0, 0), workspace_max=(0, 1, 1))
    with pytest.raises(ValueError):
        CommandLimits(stiffness_min=100.0, stiffness_max=10.0)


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
