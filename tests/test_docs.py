"""Docs that match the code: every README command exists, every parameter is documented."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _make_targets() -> set[str]:
    text = (REPO / 'Makefile').read_text()
    return set(re.findall(r'^([a-zA-Z][\w-]*):', text, flags=re.M))


def test_every_make_command_in_the_readmes_is_a_makefile_target():
    targets = _make_targets()
    docs = ([REPO / 'README.md', REPO / 'docker' / 'README.md']
            + list((REPO / 'ros_ws' / 'src').glob('*/README.md'))
            + list((REPO / 'docs').glob('*.md')))
    used = set()
    for doc in docs:
        used |= set(
            re.findall(r'`make ([a-z][\w-]*)', doc.read_text())
            + re.findall(
                r'^\s*make ([a-z][\w-]*)',
                doc.read_text(),
                flags=re.M,
            )
        )
    assert {'demo', 'test'} <= used
    missing = sorted(used - targets)
    assert not missing, f'README mentions make targets the Makefile lacks: {missing}'


def test_ci_runs_make_test():
    assert 'make test' in (REPO / '.ci' / 'run').read_text()


NODES = [('tp_gmm_nodes.dough_detector', 'tp_gmm_nodes', 'tp_gmm_nodes.dough_vision',
          'DoughDetectorConfig'),
         ('tp_gmm_nodes.demo_recorder', 'tp_gmm_nodes', 'tp_gmm_nodes.recording',
          'RecorderConfig'),
         ('tp_gmm_nodes.trainer', 'tp_gmm_nodes', 'tp_gmm_nodes.training', 'TrainingConfig'),
         ('tp_gmm_nodes.reproducer', 'tp_gmm_nodes', 'tp_gmm_nodes.reproduction',
          'ReproducerConfig'),
         ('tp_gmm_nodes.live_view', 'tp_gmm_nodes', 'tp_gmm_nodes.live_scene', 'LiveViewConfig'),
         ('tp_gmm_nodes.cartesian_adapter', 'tp_gmm_nodes', 'tp_gmm_nodes.cartesian_bridge',
          'CartesianAdapterConfig'),
         ('wam_sim_bridge.wam_sim', 'wam_sim_bridge', 'wam_sim_bridge.config', 'WamSimConfig')]


def _config(module: str, name: str):
    import importlib
    return getattr(importlib.import_module(module), name)


@pytest.mark.parametrize('module, pkg, config_module, config_name', NODES)
def test_help_and_the_readme_table_come_from_the_same_declarations(module, pkg, config_module,
                                                                   config_name):
    """``--help`` lists every declared parameter; the package README holds the generated table."""
    from tp_gmm_runtime.config import markdown_table
    cls = _config(config_module, config_name)
    out = subprocess.run([sys.executable, '-m', module, '--help'], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    listed = re.findall(r'^  (\w+)\s+\S', out.stdout.split('parameters (')[1].split('\n', 1)[1],
                        flags=re.M)
    assert listed == [s.name for s in cls.parameters()] and len(listed) >= 5
    readme = (REPO / 'ros_ws' / 'src' / pkg / 'README.md').read_text()
    assert markdown_table(cls) in readme, (
        f'{pkg}/README.md: regenerate the table of {config_name} with '
        'tp_gmm_runtime.config.markdown_table')


@pytest.mark.parametrize('module, pkg, config_module, config_name', NODES)
def test_the_config_file_holds_every_default(module, pkg, config_module, config_name):
    import yaml
    cls = _config(config_module, config_name)
    node = module.rsplit('.', 1)[1]
    values = yaml.safe_load(
        (REPO / 'ros_ws' / 'src' / pkg / 'config' / f'{node}.yaml').read_text()
    )
    assert values[node]['ros__parameters'] == {s.name: s.ros_default for s in cls.parameters()}
