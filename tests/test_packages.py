"""The five packages are real ament_python packages: colcon builds them, their executables
start, their package.xml declares what they import, and they import in layers: the nodes and the
simulated driver side by side over the core's maths and the shared node runtime, the
applications (tp_gmm_examples, and benchmarks/ outside the packages) above them."""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from colcon_build import colcon_install as build_workspace
from colcon_build import install_environment

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / 'ros_ws' / 'src'
PACKAGES = ['tp_gmm_core', 'tp_gmm_runtime', 'tp_gmm_nodes', 'wam_sim_bridge', 'tp_gmm_examples']
LIBRARIES = {'tp_gmm_runtime'}
"""Packages without executables of their own."""
LAYERS = {'tp_gmm_core': set(), 'tp_gmm_runtime': {'tp_gmm_core'},
          'tp_gmm_nodes': {'tp_gmm_core', 'tp_gmm_runtime'},
          'wam_sim_bridge': {'tp_gmm_core', 'tp_gmm_runtime'},
          'tp_gmm_examples': {'tp_gmm_core', 'tp_gmm_runtime', 'tp_gmm_nodes', 'wam_sim_bridge'}}
"""What each package may import of the suite: no arrow up, the nodes and the simulator unaware
of each other (a real driver replaces the simulator, a robot PC runs the nodes without it)."""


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
    assert bool(_console_scripts(pkg)) == (pkg not in LIBRARIES)


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_relative_import_names_a_module_that_exists(pkg):
    """Also those inside functions, which importing the package does not run (a module moved
    into a subpackage kept ``from .demonstrations import ...`` in a function: the live view
    then showed no demonstrations, and only the demo's scene check noticed)."""
    missing = []
    for path in sorted((SRC / pkg / pkg).rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not (isinstance(node, ast.ImportFrom) and node.level):
                continue
            base = path.parent.joinpath(*[os.pardir] * (node.level - 1)).resolve()
            names = [node.module] if node.module else [a.name for a in node.names]
            for name in names:
                target = base.joinpath(*name.split('.'))
                found = target.with_suffix('.py').is_file() or (target / '__init__.py').is_file()
                if not found and not (node.module is None and _defined_in(base, name)):
                    missing.append(f'{path.relative_to(SRC)}:{node.lineno} {name}')
    assert not missing, missing


def _defined_in(package: Path, name: str) -> bool:
    """``name`` is bound in ``package/__init__.py``, imported or assigned there (``from . import
    name`` of a re-export or of ``__version__``)."""
    init = package / '__init__.py'
    if not init.is_file():
        return False
    bound = set()
    for n in ast.walk(ast.parse(init.read_text())):
        if isinstance(n, ast.ImportFrom):
            bound |= {a.asname or a.name for a in n.names}
        elif isinstance(n, ast.Assign):
            bound |= {t.id for t in n.targets if isinstance(t, ast.Name)}
    return name in bound


@pytest.mark.parametrize('pkg', ['tp_gmm_core', 'tp_gmm_runtime'])
def test_the_bottom_floor_holds_no_application(pkg):
    """The core's maths and the shared runtime plot nothing and time nothing: figures and
    benchmarks are applications (benchmarks/, tp_gmm_examples)."""
    assert 'matplotlib' not in _imported_modules(pkg)
    apps = sorted(p.name for p in (SRC / pkg / pkg).rglob('*.py')
                  if p.stem.startswith(('bench', '_bench', 'demo', 'example')))
    assert not apps, f'{pkg} holds applications: {apps}'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_packages_import_only_the_layers_below(pkg):
    suite = set(PACKAGES) - {pkg}
    used = {m: where for m, where in _imported_modules(pkg).items() if m in suite}
    assert set(used) <= LAYERS[pkg], f'{pkg} imports {sorted(set(used) - LAYERS[pkg])}: {used}'


def test_core_imports_no_ros_module():
    code = (
        'import importlib, pkgutil, sys, tp_gmm_core\n'
        'for m in pkgutil.walk_packages(tp_gmm_core.__path__, "tp_gmm_core."):\n'
        '    importlib.import_module(m.name)\n'
        'ros = sorted(m for m in sys.modules if m.split(".")[0] in {"rclpy", "rosbags",'
        ' "rosidl_runtime_py",'
        ' "std_msgs", "geometry_msgs", "sensor_msgs", "builtin_interfaces", "rcl_interfaces"})\n'
        'print(ros)\n'
        'sys.exit(1 if ros else 0)\n')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    """``colcon build`` of ros_ws/src into a temporary build and install base."""
    return build_workspace(tmp_path_factory)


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
    env = install_environment(colcon_install)
    env['ROS_LOG_DIR'] = str(tmp_path)
    res = subprocess.run([str(colcon_install / pkg / 'lib' / pkg / exe), '--help'], env=env,
                         cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert 'usage' in (res.stdout + res.stderr).lower()
    # It ran the installed copy, not the source tree.
    assert str(SRC) not in res.stderr
    shutil.rmtree(tmp_path, ignore_errors=True)


# Imports that are no rosdep key of their own: pip-only (the Dockerfile pip-installs pybullet,
# rosbags and foxglove-sdk, pinned; their rosdep keys would install them unpinned), or modules
# rosbags brings along, which bag_io uses: lz4/zstd for compressed mcap chunks, ruamel.yaml for
# metadata.yaml (the parser rosbags itself uses). websockets, google.protobuf and mcap: the live
# view's client, decoder and reader (tests, benchmark, README picture; requirements.txt).
PIP_ONLY = {'pybullet', 'rosbags', 'lz4', 'backports', 'compression', 'ruamel', 'foxglove',
            'websockets', 'google', 'mcap'}
# Python modules whose rosdep key is not their name; any other non-stdlib import is a ROS
# package of that name (rclpy, std_msgs, launch, launch_ros, ...).
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'cv2': 'python3-opencv',
               'matplotlib': 'python3-matplotlib', 'yaml': 'python3-yaml',
               'joblib': 'python3-joblib'}


def _imported_modules(pkg: str) -> dict[str, str]:
    """``{top-level module: first file importing it}`` over the package's Python and launch files
    (setup.py aside: setuptools is colcon's)."""
    found: dict[str, str] = {}
    files = sorted((SRC / pkg / pkg).rglob('*.py')) + sorted((SRC / pkg / 'launch').glob('*.py'))
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split('.')[0], str(path.relative_to(SRC)))
    return found


@pytest.mark.parametrize('pkg', PACKAGES)
def test_every_import_is_a_declared_dependency(pkg):
    """rosdep installs what package.xml declares: an undeclared import fails on a fresh install
    (issue 15: launch, launch_ros, ament_index_python, rcl_interfaces, builtin_interfaces)."""
    root = ET.parse(SRC / pkg / 'package.xml').getroot()
    declared = {e.text for tag in ('depend', 'exec_depend') for e in root.iter(tag)}
    missing = {}
    for module, where in _imported_modules(pkg).items():
        if module in sys.stdlib_module_names or module in PIP_ONLY or module == pkg:
            continue
        key = ROSDEP_KEYS.get(module, module)
        if key not in declared:
            missing[key] = where
    assert not missing, f'{pkg}/package.xml lacks <exec_depend> of {missing}'


def _pins(name: str) -> dict[str, tuple[str, str]]:
    """``{package: (version, comment)}`` of a requirements file."""
    pins = {}
    for line in (REPO / name).read_text().splitlines():
        spec, _, comment = line.partition('#')
        if spec.strip():
            package, version = spec.strip().split('==')
            pins[package] = (version, comment.strip())
    return pins


def test_noble_requirements_are_requirements_txt_with_noble_library_versions():
    """requirements-noble.txt (make test-noble) differs only in Ubuntu 24.04's apt versions."""
    current, noble = _pins('requirements.txt'), _pins('requirements-noble.txt')
    assert list(noble) == list(current)
    changed = {p for p in current if noble[p][0] != current[p][0]}
    marked = {p for p, (_, comment) in noble.items() if comment == 'noble'}
    assert changed == marked == {'numpy', 'scipy', 'opencv-python-headless', 'matplotlib'}
