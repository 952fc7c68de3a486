"""The node's parameter table, parameter file, launch file and DDS profile (no ROS graph)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest
import yaml

import wam_sim_bridge
from wam_sim_bridge.config import WamSimConfig
from wam_sim_bridge.wam_sim import FASTDDS_PROFILE, large_data_profile, use_large_data_profile

PKG = Path(wam_sim_bridge.__file__).resolve().parents[1]


def test_parameter_file_holds_every_default():
    params = yaml.safe_load((PKG / 'config' / 'wam_sim.yaml').read_text())['wam_sim'][
        'ros__parameters'
    ]
    defaults = WamSimConfig().as_mapping()
    assert list(params) == list(defaults)
    for name, default in defaults.items():
        assert (
            params[name] == pytest.approx(default)
            if not isinstance(default, str)
            else params[name] == default
        )


def test_launch_file_names_the_installed_executable():
    tree = ast.parse((PKG / 'launch' / 'wam_sim.launch.py').read_text())
    names = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value,
                                                                                           str)}
    assert {'wam_sim_bridge', 'wam_sim', 'wam_sim.yaml'} <= names
    assert any(
        isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
        for n in tree.body
    )
    assert 'wam_sim = wam_sim_bridge.wam_sim:main' in (PKG / 'setup.py').read_text()


def test_every_parameter_has_a_description():
    for spec in WamSimConfig.parameters():
        assert len(spec.description) > 15, spec.name


def test_large_data_profile_is_set_only_when_nothing_else_is():
    env = {}
    path = use_large_data_profile(env)
    assert path and Path(path).is_file() and env['FASTRTPS_DEFAULT_PROFILES_FILE'] == path
    assert large_data_profile({}) == PKG / FASTDDS_PROFILE
    text = Path(path).read_text()       # the node's own profile with the suite's services'
    assert '<segment_size>8388608</segment_size>' in text and 'profile_name="service"' in text
    for env in ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/x.xml'},
                {'FASTDDS_DEFAULT_PROFILES_FILE': '/x.xml'},
                {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, {'WAM_SIM_FASTDDS_PROFILE': '0'},
                {'TP_GMM_FASTDDS_PROFILE': '0'}):
        before = dict(env)
        assert use_large_data_profile(env) is None and env == before
    assert large_data_profile({'WAM_SIM_FASTDDS_PROFILE': '0'}) is None
