"""The three packages are real ament_python packages: colcon builds them and their executables start."""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros_ws' / 'src'
PACKAGES = ['tp_gmm_core', 'tp_gmm_nodes', 'wam_sim_bridge']


def _console_scripts(pkg: str) -> list[str]:
    """Executable names declared in the package's setup.py (parsed, not executed)."""
    tree = ast.parse((SRC / pkg / 'setup.py').read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and ' = ' in node.value \
                and ':' in node.value:
            names.append(node.value.split('=')[0].strip())
    return names


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_manifest_and_layout(pkg):
    root = ET.parse(SRC / pkg / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == pkg
    assert root.find('export').findtext('build_type') == 'ament_python'
    assert (SRC / pkg / 'resource' / pkg).is_file()
    assert (SRC / pkg / pkg / '__init__.py').is_file()
    assert (SRC / pkg / pkg / 'py.typed').is_file()
    cfg = (SRC / pkg / 'setup.cfg').read_text()
    assert f'install_scripts=$base/lib/{pkg}' in cfg and f'script_dir=$base/lib/{pkg}' in cfg
    assert _console_scripts(pkg)


def test_core_imports_no_ros_module():
    code = (
        'import importlib, pkgutil, sys, tp_gmm_core\n'
        'for m in pkgutil.walk_packages(tp_gmm_core.__path__, "tp_gmm_core."):\n'
        '    importlib.import_module(m.name)\n'
        'ros = sorted(m for m in sys.modules if m.split(".")[0] in {"rclpy", "rosbags", "rosidl_runtime_py",'
        ' "std_msgs", "geometry_msgs", "sensor_msgs", "builtin_interfaces", "rcl_interfaces"})\n'
        'print(ros)\n'
        'sys.exit(1 if ros else 0)\n')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    """``colcon build`` of ros_ws/src into a temporary build and install base."""
    base = tmp_path_factory.mktemp('colcon')
    colcon = Path(sys.executable).with_name('colcon')
    assert colcon.exists(), 'colcon is missing from the venv (colcon-common-extensions in requirements.txt)'
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = str(Path(sys.prefix))
    env['PATH'] = f'{Path(sys.executable).parent}:{env.get("PATH", "")}'
    res = subprocess.run([str(colcon), 'build', '--base-paths', str(SRC), '--build-base', str(base / 'build'),
                          '--install-base', str(base / 'install'), '--event-handlers', 'console_direct-'],
                         cwd=base, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    return base / 'install'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_colcon_installs_the_package(colcon_install, pkg):
    share = colcon_install / pkg / 'share'
    assert (share / pkg / 'package.xml').is_file()
    assert (share / 'ament_index' / 'resource_index' / 'packages' / pkg).is_file()
    for exe in _console_scripts(pkg):
        path = colcon_install / pkg / 'lib' / pkg / exe
        assert path.is_file() and os.access(path, os.X_OK), f'{path} missing'


@pytest.mark.parametrize('pkg, exe', [(p, e) for p in PACKAGES for e in _console_scripts(p)])
def test_installed_executable_starts(colcon_install, pkg, exe, tmp_path):
    """What ``ros2 run <pkg> <exe> --help`` runs on a full install."""
    env = dict(os.environ)
    prefixes = [str(colcon_install / p) for p in PACKAGES] + [sys.prefix]
    env['AMENT_PREFIX_PATH'] = ':'.join(prefixes)
    site = [str(next((colcon_install / p / 'lib').glob('python3*/site-packages'))) for p in PACKAGES]
    env['PYTHONPATH'] = ':'.join(site + [env.get('PYTHONPATH', '')])
    env['ROS_LOG_DIR'] = str(tmp_path)
    res = subprocess.run([str(colcon_install / pkg / 'lib' / pkg / exe), '--help'], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert 'usage' in (res.stdout + res.stderr).lower()
    # It ran the installed copy, not the source tree.
    assert str(SRC) not in res.stderr
    shutil.rmtree(tmp_path, ignore_errors=True)


@pytest.mark.parametrize('launch_file', sorted(str(p.relative_to(SRC)) for p in SRC.glob('*/launch/*.launch.py')))
def test_launch_files_compile_and_name_existing_configs(launch_file):
    """``ros2 launch`` is not on PyPI, so the launch files cannot run here: check what can be checked."""
    import re
    path = SRC / launch_file
    compile(path.read_text(), str(path), 'exec')
    pkg = launch_file.split('/')[0]
    for config in re.findall(r"_config\('([^']+)'\)|'config', '([^']+)'", path.read_text()):
        name = config[0] or config[1]
        assert (SRC / pkg / 'config' / name).is_file() or any((SRC / p / 'config' / name).is_file() for p in PACKAGES), name
    for config in re.findall(r"node\('\w+', '([^']+\.yaml)'", path.read_text()):
        assert (SRC / pkg / 'config' / config).is_file(), config
