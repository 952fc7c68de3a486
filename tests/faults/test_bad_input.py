"""The bad-input suite: every case of ``bad_inputs.CASES`` under a time and a memory bound.

Each case (a damaged, hostile or odd bag or model file, made from good ones) runs in its own
forked child with ``RLIMIT_AS`` at its address space plus :data:`MEMORY_MIB` and a
:data:`TIMEOUT` (``bounded_run``): a reader that hangs or asks for gigabytes fails that case.
What each kind must get (see ``bad_inputs``):

* a bag: the training goes on without it, its one-line reason (at most 200 characters) in
  the answer and in the model header, the good bags trained on, the model's products finite,
  and the bags untouched; a bag that is usable is trained on;
* a model file: a one-line ``ValueError`` naming the file and the reason, by path and by
  bytes, nothing unpickled; a usable one loads with finite (and unit) products.

Then the training of a folder of bad bags only: it fails, listing each bag with its reason,
and the previous model is untouched, no temporary file left.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from bad_inputs import BAD_BAG, CASES, make_sources
from bounded_run import BoundedRunner
from fault_helpers import file_digest, tree_digest

pytestmark = pytest.mark.faults

TIMEOUT = 60.0
"""Seconds a case may take (a loaded machine; an idle one needs well under 2)."""
MEMORY_MIB = 512
"""Memory a case may take beyond the worker's (the bombs ask for 4 GiB and more)."""
ANSWER_LINE = 200


@pytest.fixture(scope='module')
def sources(tmp_path_factory):
    return make_sources(tmp_path_factory.mktemp('sources'))


@pytest.fixture(scope='module')
def runner(tmp_path_factory):
    marker = tmp_path_factory.mktemp('marker')
    os.environ['BAD_INPUT_MARKER'] = str(marker)
    worker = BoundedRunner(preload=('tp_gmm_nodes.training', 'bad_inputs', 'bad_inputs:warm'))
    yield worker
    worker.close()
    assert not (marker / 'UNPICKLED').exists(), 'something was unpickled'


def _bounded(runner, op, **args):
    result = runner.run(op, timeout=TIMEOUT, memory_mib=MEMORY_MIB, **args)
    print(f'{result["seconds"]:.2f} s, peak memory +{result["rss_growth_mib"]:.0f} MiB')
    assert result['outcome'] == 'returned', (
        f'{result["outcome"]}: {result.get("error")}: {result.get("message")}\n'
        f'{result.get("traceback", "")}')
    return result['value']


def _bag_root(sources, folder: Path) -> Path:
    shutil.copytree(sources.good_bags, folder / 'bags', copy_function=os.link)
    return folder


def _line_of(message: str, name: str) -> str:
    lines = [line.strip() for line in message.splitlines() if line.strip().startswith(name)]
    assert len(lines) == 1, message
    return lines[0]


def _check_bag(case, value: dict, bag: str) -> None:
    assert value['success'], value['message']
    assert value['finite'], 'NaN or infinite products'
    assert {'bags/demo_001', 'bags/demo_002'} <= set(value['bags']), value['message']
    if case.reason == '' or (case.reason is None and bag in value['bags']):
        assert bag in value['bags'], value['message']
        return
    line = _line_of(value['message'], f'{bag}:')
    [entry] = [s for s in value['skipped'] if s.startswith(f'{bag}:')]
    assert len(line) <= ANSWER_LINE and len(entry) <= ANSWER_LINE and '\n' not in entry, entry
    assert (case.reason or '') in line and (case.reason or '') in entry, line


def _check_model(case, value: dict, path: Path) -> None:
    for how, got in value.items():
        if case.reason == '' or (case.reason is None and got['accepted']):
            assert got['accepted'] and got['finite'], f'{how}: {got}'
            continue
        assert not got['accepted'], f'{how}: accepted'
        message = got['message']
        assert (case.reason or '') in message and '\n' not in message, f'{how}: {message}'
        if how == 'path':
            assert message.startswith(f'model file {os.fspath(path)!r}'), message


@pytest.mark.parametrize('case', CASES, ids=[c.name for c in CASES])
def test_bad_input(case, sources, runner, tmp_path):
    if case.kind == 'bag':
        root = _bag_root(sources, tmp_path)
        case.make(sources, root / 'bags' / BAD_BAG)
        before = tree_digest(root / 'bags')
        value = _bounded(runner, 'bad_inputs:train_case', root=str(root))
        _check_bag(case, value, f'bags/{BAD_BAG}')
        assert tree_digest(root / 'bags') == before, 'a bag was changed by reading it'
        assert [p.name for p in (root / 'models').iterdir()] == ['m.npz']
    else:
        path = case.make(sources, tmp_path / 'model.npz')
        _check_model(case, _bounded(runner, 'bad_inputs:load_model_case', path=str(path)),
                     path)


def test_a_folder_of_bad_bags_only_fails_listing_each_and_keeps_the_model(sources, runner,
                                                                          tmp_path):
    bags = tmp_path / 'bags'
    cases = [c for c in CASES if c.kind == 'bag' and c.reason]   # each one refused
    for i, case in enumerate(cases):
        case.make(sources, bags / f'bad_{i:02d}')
    models = tmp_path / 'models'
    models.mkdir()
    shutil.copy(sources.model, models / 'm.npz')
    digest = file_digest(models / 'm.npz')
    value = _bounded(runner, 'bad_inputs:train_case', root=str(tmp_path))
    assert not value['success'], value['message']
    assert value['message'].startswith('no usable demonstration in bags'), value['message']
    for i, case in enumerate(cases):
        line = _line_of(value['message'], f'bags/bad_{i:02d}:')
        assert case.reason in line and len(line) <= ANSWER_LINE, f'{case.name}: {line}'
    assert file_digest(models / 'm.npz') == digest
    assert sorted(p.name for p in models.iterdir()) == ['m.npz']
