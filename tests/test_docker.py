"""docker/: what can be checked without a Docker engine (none runs here)."""
from __future__ import annotations

import ast
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros_ws' / 'src'


def _console_scripts(pkg: str) -> set[str]:
    tree = ast.parse((SRC / pkg / 'setup.py').read_text())
    return {node.value.split('=')[0].strip() for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and ' = ' in node.value and ':' in node.value}


def test_compose_services_run_installed_executables_with_existing_parameter_files():
    compose = yaml.safe_load((REPO / 'docker' / 'compose.yaml').read_text())
    services = compose['services']
    assert {'wam_sim', 'dough_detector', 'demo_recorder', 'trainer', 'reproducer', 'operator'} <= set(services)
    for name, service in services.items():
        cmd = service['command']
        assert cmd[:2] == ['ros2', 'run'], name
        pkg, exe = cmd[2], cmd[3]
        assert exe in _console_scripts(pkg), f'{name}: {pkg} installs no {exe}'
        for i, arg in enumerate(cmd):
            if arg == '--params-file':
                installed = Path(cmd[i + 1])
                # /ws/install/<pkg>/share/<pkg>/config/x.yaml comes from ros_ws/src/<pkg>/config/x.yaml
                assert installed.parts[:3] == ('/', 'ws', 'install')
                assert (SRC / installed.parts[3] / 'config' / installed.name).is_file(), installed
        assert service['environment']['ROS_DOMAIN_ID'].startswith('${ROS_DOMAIN_ID')


def test_dockerfile_builds_the_workspace_and_copies_what_exists():
    text = (REPO / 'docker' / 'Dockerfile').read_text()
    assert text.startswith('#') and 'FROM ros:jazzy' in text
    assert 'rosdep install' in text and 'colcon build' in text
    for line in text.splitlines():
        if line.startswith('COPY '):
            src = line.split()[1]
            assert (REPO / src).exists(), src
    req = (REPO / 'requirements.txt').read_text()
    for pin in ('pybullet==', 'rosbags=='):
        version = next(l for l in req.splitlines() if l.startswith(pin))
        assert version in text, f'{version} of requirements.txt is not what the image installs'
