"""docker/: what can be checked without a Docker engine (none runs here).

The stop path runs for real in tests/test_container_stop.py; this checks the files: that
each command execs an executable a package installs, that the image copies what exists and
builds PyBullet with numpy support, that the build context holds what the image needs and
not the rest, and that compose and the launch files configure the nodes alike.
"""
from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import yaml
from colcon_build import colcon_install
from launch_standin import launched

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros_ws' / 'src'
DOCKERFILE = (REPO / 'docker' / 'Dockerfile').read_text()
COMPOSE = yaml.safe_load((REPO / 'docker' / 'compose.yaml').read_text())
EXECUTABLE = re.compile(r'/ws/install/(?P<pkg>\w+)/lib/(?P=pkg)/(?P<exe>\w+)')


def _console_scripts(pkg: str) -> set[str]:
    tree = ast.parse((SRC / pkg / 'setup.py').read_text())
    return {node.value.split('=')[0].strip() for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str)
            and ' = ' in node.value and ':' in node.value}


def _dockerfile_runs() -> str:
    """The RUN instructions, continuation lines joined."""
    text = DOCKERFILE.replace('\\\n', ' ')
    return '\n'.join(line for line in text.splitlines() if line.startswith('RUN '))


def _check_executable(command: list[str], where: str) -> None:
    """An installed node executable, exec'd by the entrypoint: not ``ros2 run``, no shell."""
    match = EXECUTABLE.fullmatch(command[0])
    assert match, f'{where}: {command[0]!r} is not /ws/install/<pkg>/lib/<pkg>/<executable>'
    assert match['exe'] in _console_scripts(match['pkg']), f'{where}: {match["pkg"]} installs ' \
        f'no {match["exe"]}'


def test_compose_services_exec_installed_executables_with_existing_parameter_files():
    services = COMPOSE['services']
    assert {'wam_sim', 'dough_detector', 'demo_recorder', 'trainer', 'reproducer',
            'operator'} <= set(services)
    for name, service in services.items():
        cmd = service['command']
        _check_executable(cmd, name)
        for i, arg in enumerate(cmd):
            if arg == '--params-file':
                installed = Path(cmd[i + 1])
                # /ws/install/<pkg>/share/<pkg>/config/x.yaml is ros_ws/src/<pkg>/config/x.yaml
                assert installed.parts[:3] == ('/', 'ws', 'install')
                assert (SRC / installed.parts[3] / 'config' / installed.name).is_file(), installed
        assert service['environment']['ROS_DOMAIN_ID'].startswith('${ROS_DOMAIN_ID')


def test_compose_gives_use_sim_time_to_the_nodes_pipeline_launch_gives_it_to(tmp_path_factory,
                                                                           monkeypatch):
    from colcon_build import ament_prefix_path
    install = colcon_install(tmp_path_factory)
    monkeypatch.setenv('AMENT_PREFIX_PATH', ament_prefix_path(install))
    run = launched(install / 'tp_gmm_nodes' / 'share' / 'tp_gmm_nodes' / 'launch' /
                   'pipeline.launch.py')
    in_launch = {n.name for n in run.nodes if n.parameters.get('use_sim_time') is True}
    in_compose = {name for name, s in COMPOSE['services'].items()
                  if 'use_sim_time:=true' in s['command']}
    assert in_launch == {'dough_detector', 'demo_recorder', 'trainer', 'reproducer'}
    assert in_compose == in_launch


def test_dockerfile_builds_the_workspace_and_copies_what_exists():
    assert DOCKERFILE.startswith('#') and 'FROM ros:jazzy' in DOCKERFILE
    runs = _dockerfile_runs()
    assert 'rosdep install' in runs and 'colcon build' in runs
    # console_direct+ prints the build output; console_direct- (as it was) switches it off
    assert '--event-handlers console_direct+' in runs and 'console_direct-' not in runs
    for line in DOCKERFILE.splitlines():
        if line.startswith('COPY '):
            src = line.split()[1]
            assert (REPO / src).exists(), src
    req = (REPO / 'requirements.txt').read_text()
    for pin in ('pybullet==', 'rosbags==', 'foxglove-sdk=='):
        version = next(line for line in req.splitlines() if line.startswith(pin))
        assert version in runs, f'{version} of requirements.txt is not what the image installs'
    cmd = json.loads(re.search(r'^CMD (.+)$', DOCKERFILE, flags=re.M).group(1))
    _check_executable(cmd, 'Dockerfile CMD')
    assert re.search(r'^ENTRYPOINT \["/entrypoint.sh"\]$', DOCKERFILE, flags=re.M)
    entrypoint = (REPO / 'docker' / 'entrypoint.sh').read_text().strip().splitlines()
    assert entrypoint[-1] == 'exec "$@"', 'the entrypoint must exec the command (PID 1)'


def test_dockerfile_builds_pybullet_against_the_system_numpy():
    """No PyBullet wheel for CPython 3.12: pip compiles it, and only without build isolation
    does its setup.py see numpy (issue 15: 121 ms instead of 27 ms per camera frame)."""
    runs = _dockerfile_runs()
    pip = next(line for line in runs.splitlines() if 'pybullet==' in line)
    assert re.search(r'pip3? install [^&]*--no-build-isolation[^&]*pybullet==', pip), pip
    assert 'isNumpyEnabled()' in pip, 'the build must fail if PyBullet has no numpy support'
    apt = next(line for line in runs.splitlines() if 'apt-get install' in line)
    for package in ('python3-wheel', 'python3-dev'):     # bdist_wheel; Python.h
        assert package in apt.split(), package


def _dockerignore_patterns() -> list[tuple[bool, re.Pattern[str]]]:
    """.dockerignore as Docker reads it: ``**`` any depth, ``*`` within a name, ``!`` keeps."""
    patterns = []
    for line in (REPO / '.dockerignore').read_text().splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        keep = line.startswith('!')
        glob = line.lstrip('!').strip('/')
        regex = ''.join('.*' if tok == '**' else '[^/]*' if tok == '*' else '[^/]' if tok == '?'
                        else re.escape(tok) for tok in re.findall(r'\*\*|\*|\?|[^*?]+', glob))
        patterns.append((keep, re.compile(regex.replace('.*/', '(?:.*/)?'))))
    return patterns


def _in_build_context(path: str) -> bool:
    """Docker's rule: the last pattern matching the path or one of its parents decides."""
    parts = path.split('/')
    prefixes = ['/'.join(parts[:i]) for i in range(1, len(parts) + 1)]
    excluded = False
    for keep, regex in _dockerignore_patterns():
        if any(regex.fullmatch(p) for p in prefixes):
            excluded = not keep
    return not excluded


def test_dockerignore_keeps_what_the_image_copies_and_nothing_else():
    copied = [line.split()[1] for line in DOCKERFILE.splitlines() if line.startswith('COPY ')]
    for src in copied:
        for path in [REPO / src, *sorted((REPO / src).rglob('*'))]:
            rel = path.relative_to(REPO).as_posix()
            if '__pycache__' in rel or '.egg-info' in rel or rel.endswith('.pyc'):
                assert not _in_build_context(rel), rel
            else:
                assert _in_build_context(rel), f'{rel} is COPYed but .dockerignore drops it'
    for rel in ('.venv/bin/python', '.git/HEAD', 'ros_ws/build/x', 'ros_ws/install/setup.bash',
                'bags/run_20260101_000000/demo_001/metadata.yaml', 'results/demo_logs/a.log',
                'models/m.npz', 'ros_ws/src/tp_gmm_core/tp_gmm_core.egg-info/PKG-INFO'):
        assert not _in_build_context(rel), rel


def test_license_is_the_apache_2_0_text_package_xml_names():
    import xml.etree.ElementTree as ET
    text = (REPO / 'LICENSE').read_text()
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text
    assert 'END OF TERMS AND CONDITIONS' in text and len(text.splitlines()) == 202
    for pkg in ('tp_gmm_core', 'tp_gmm_runtime', 'tp_gmm_nodes', 'wam_sim_bridge',
                'tp_gmm_examples'):
        root = ET.parse(SRC / pkg / 'package.xml').getroot()
        assert [e.text for e in root.iter('license')] == ['Apache-2.0'], pkg
        assert "license='Apache-2.0'" in (SRC / pkg / 'setup.py').read_text(), pkg


def test_the_demo_containers_stop_on_sigint():
    """demo_pipeline handles SIGINT (KeyboardInterrupt) only; as PID 1 it ignores SIGTERM."""
    assert re.search(r'^STOPSIGNAL SIGINT$', DOCKERFILE, flags=re.M)
    assert COMPOSE['services']['operator']['stop_signal'] == 'SIGINT'
