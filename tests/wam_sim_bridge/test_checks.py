"""The number checks of the bridge's gains, limits and tool: which fields, which message."""
from __future__ import annotations

import math

import pytest

from wam_sim_bridge.command import CommandLimits
from wam_sim_bridge.controller import ControllerGains
from wam_sim_bridge.teacher import TeacherGains
from wam_sim_bridge.wam_model import ToolGeometry

CASES = [
    (ControllerGains, 'null_damping', -1.0, 'null_damping must be a finite number >= 0, got -1.0'),
    (ControllerGains, 'max_force', math.inf, 'max_force must be a finite number >= 0, got inf'),
    (TeacherGains, 'press_force', -0.5,
     'teacher press_force must be a finite number >= 0, got -0.5'),
    (TeacherGains, 'damping', math.nan, 'teacher damping must be a finite number >= 0, got nan'),
    (ToolGeometry, 'mass', 0.0, 'tool mass must be a positive number, got 0.0'),
    (ToolGeometry, 'pin_length', -0.3, 'tool pin_length must be a positive number, got -0.3'),
    (CommandLimits, 'max_speed', 0.0, 'max_speed must be a positive number, got 0.0'),
    (CommandLimits, 'symmetry_tol', math.nan, 'symmetry_tol must be a positive number, got nan'),
]


@pytest.mark.parametrize('cls, name, value, message', CASES)
def test_a_bad_number_is_refused_naming_the_field(cls, name, value, message):
    with pytest.raises(ValueError) as info:
        cls(**{name: value})
    assert str(info.value) == message


@pytest.mark.parametrize('cls', [ControllerGains, TeacherGains, ToolGeometry, CommandLimits])
def test_the_defaults_pass(cls):
    cls()


def test_zero_is_accepted_where_the_bound_is_not_strict():
    assert TeacherGains(press_force=0.0).press_force == 0.0
    assert ControllerGains(null_stiffness=0.0).null_stiffness == 0.0
