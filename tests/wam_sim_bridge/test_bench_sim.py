"""The benchmark runs and prints its table; the parameter file and launch file match the node."""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import wam_sim_bridge
from wam_sim_bridge import bench_sim

PKG = Path(wam_sim_bridge.__file__).resolve().parents[1]


@pytest.mark.sim
def test_core_benchmark_prints_rtf_with_and_without_camera(capsys):
    bench_sim.main(['--seconds', '0.3', '--no-ros'])
    out = capsys.readouterr().out
    assert out.count('RTF') == 3 and 'no camera' in out and 'camera 640x480' in out and 'ms/frame' in out
    r = bench_sim.bench_core(0.2, camera=True)
    assert r['frames'] == 3 and np.isfinite(r['frame_ms']) and r['rtf'] > 0


@pytest.mark.ros
@pytest.mark.sim
def test_node_benchmark_runs_the_real_node(ros_domain, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain))
    r = bench_sim.bench_node(0.5, camera=True)
    print(f'node loop, as fast as possible, camera on: {r["steps_per_s"]:.0f} steps/s, RTF {r["rtf"]:.2f}')
    assert r['steps_per_s'] > 0 and np.isfinite(r['frame_ms'])


def test_parameter_file_holds_every_default():
    from wam_sim_bridge.wam_sim import PARAMETERS
    params = yaml.safe_load((PKG / 'config' / 'wam_sim.yaml').read_text())['wam_sim']['ros__parameters']
    assert list(params) == list(PARAMETERS)
    for name, (default, _) in PARAMETERS.items():
        assert params[name] == pytest.approx(default) if not isinstance(default, str) else params[name] == default


def test_launch_file_names_the_installed_executable():
    tree = ast.parse((PKG / 'launch' / 'wam_sim.launch.py').read_text())
    names = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert {'wam_sim_bridge', 'wam_sim', 'wam_sim.yaml'} <= names
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description' for n in tree.body)
    assert 'wam_sim = wam_sim_bridge.wam_sim:main' in (PKG / 'setup.py').read_text()


def test_package_import_pulls_in_neither_pybullet_nor_rclpy():
    import subprocess
    code = 'import sys, wam_sim_bridge; print("pybullet" in sys.modules, "rclpy" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True).stdout
    assert out.strip().endswith('False False')
