"""The number checks of the bridge's gains, limits and tool: which fields, which message."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import pytest

from wam_sim_bridge._checks import CheckedNumbers
from wam_sim_bridge.command import CommandLimits
from wam_sim_bridge.controller import ControllerGains
from wam_sim_bridge.teacher import TeacherGains
from wam_sim_bridge.wam_model import ToolGeometry

CHECKED = (ControllerGains, TeacherGains, ToolGeometry, CommandLimits)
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


@pytest.mark.parametrize('cls', CHECKED)
def test_the_defaults_pass(cls):
    cls()


def test_zero_is_accepted_where_the_bound_is_not_strict():
    assert TeacherGains(press_force=0.0).press_force == 0.0
    assert ControllerGains(null_stiffness=0.0).null_stiffness == 0.0


FLOAT_FIELDS = [(cls, f.name) for cls in CHECKED for f in dataclasses.fields(cls)
                if f.type == 'float']


@pytest.mark.parametrize('cls, name', FLOAT_FIELDS,
                         ids=[f'{cls.__name__}.{name}' for cls, name in FLOAT_FIELDS])
def test_every_float_field_is_checked(cls, name):
    with pytest.raises(ValueError, match=f'^(teacher |tool )?{name} must be '):
        cls(**{name: math.nan})


@dataclass(frozen=True)
class _Probe(CheckedNumbers, positive=False, what='probe '):
    gain: float = 1.0
    sizes: tuple[float, ...] = (1.0,)
    count: int = -1


def test_a_subclass_states_its_bound_once_and_its_float_fields_are_checked():
    assert _Probe(gain=0.0).gain == 0.0                        # >= 0: zero accepted
    with pytest.raises(ValueError, match='^probe gain must be a finite number >= 0, got -1.0$'):
        _Probe(gain=-1.0)
    assert _Probe(sizes=(-1.0,), count=-5).count == -5         # only float fields are checked
