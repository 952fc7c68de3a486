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
    docs = [REPO / 'README.md', REPO / 'docker' / 'README.md'] + list((REPO / 'ros_ws' / 'src').glob('*/README.md'))
    used = set()
    for doc in docs:
        used |= set(re.findall(r'`make ([a-z][\w-]*)', doc.read_text()) + re.findall(r'^\s*make ([a-z][\w-]*)', doc.read_text(), flags=re.M))
    assert {'demo', 'test'} <= used
    missing = sorted(used - targets)
    assert not missing, f'README mentions make targets the Makefile lacks: {missing}'


def test_ci_runs_make_test():
    assert 'make test' in (REPO / '.ci' / 'run').read_text()


NODES = [('tp_gmm_nodes.dough_detector', 'tp_gmm_nodes'), ('tp_gmm_nodes.demo_recorder', 'tp_gmm_nodes'),
         ('tp_gmm_nodes.trainer', 'tp_gmm_nodes'), ('tp_gmm_nodes.reproducer', 'tp_gmm_nodes'),
         ('wam_sim_bridge.wam_sim', 'wam_sim_bridge')]


@pytest.mark.parametrize('module, pkg', NODES)
def test_every_parameter_of_a_node_is_in_its_package_readme(module, pkg):
    out = subprocess.run([sys.executable, '-m', module, '--help'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    names = re.findall(r'^  (\w+)\s{2,}', out.stdout.split('parameters (default; description):')[1], flags=re.M)
    assert len(names) >= 5
    readme = (REPO / 'ros_ws' / 'src' / pkg / 'README.md').read_text()
    missing = [n for n in names if f'| `{n}` |' not in readme]
    assert not missing, f'{module}: parameters not documented in {pkg}/README.md: {missing}'
