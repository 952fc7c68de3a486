"""The benchmark runs and prints its table; importing the package stays light."""
from __future__ import annotations

import sys

import numpy as np
import pytest

import bench_sim


@pytest.mark.sim
def test_core_benchmark_prints_rtf_with_and_without_camera(capsys):
    bench_sim.main(['--seconds', '0.3', '--no-ros'])
    out = capsys.readouterr().out
    assert (
        out.count('RTF') == 4
        and 'no camera' in out
        and 'place scene, a teacher demonstration' in out
        and 'camera 640x480' in out
        and 'ms/frame' in out
    )
    r = bench_sim.bench_core(0.2, camera=True)
    assert r['frames'] == 3 and np.isfinite(r['frame_ms']) and r['rtf'] > 0


@pytest.mark.ros
@pytest.mark.sim
def test_node_benchmark_runs_the_real_node(ros_domain, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain))
    r = bench_sim.bench_node(0.5, camera=True)
    print(f'node loop, as fast as possible, camera on: {r["steps_per_s"]:.0f} steps/s, RTF '
          f'{r["rtf"]:.2f}')
    assert r['steps_per_s'] > 0 and np.isfinite(r['frame_ms'])


def test_package_import_pulls_in_neither_pybullet_nor_rclpy():
    import subprocess
    code = 'import sys, wam_sim_bridge; print("pybullet" in sys.modules, "rclpy" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip().endswith('False False')
