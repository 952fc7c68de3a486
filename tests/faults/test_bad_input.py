"""The bad-input suite: every case of ``bad_inputs.CASES`` under a time and a memory bound.

Each case (a damaged, hostile or odd bag or model file, made from good ones) runs in its own
forked child with ``RLIMIT_AS`` at its address space plus :data:`MEMORY_MIB` and a
:data:`TIMEOUT` (``bounded_run``; two at a time): a reader that hangs or asks for
gigabytes fails that case. What each kind must get (see ``bad_inputs``):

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
from bounded_run import BoundedPool
from fault_helpers import file_digest, tree_digest

pytestmark = pytest.mark.faults

TIMEOUT = 90.0
"""Seconds a case may take (a loaded machine; an idle one needs well under 2)."""
MEMORY_MIB = 512
"""Memory a case may take beyond the worker's (the bombs ask for 4 GiB and more)."""
ANSWER_LINE = 200
PRELOAD = ('tp_gmm_nodes.training', 'bad_inputs', 'bad_inputs:warm')


@pytest.fixture(scope='module')
def sources(tmp_path_factory):
    return make_sources(tmp_path_factory.mktemp('sources'))


@pytest.fixture(scope='module')
def marker(tmp_path_factory):
    """A folder where an unpickled ``bad_inputs._Marker`` would create ``UNPICKLED``."""
    folder = tmp_path_factory.mktemp('marker')
    os.environ['BAD_INPUT_MARKER'] = str(folder)
    yield folder
    assert not (folder / 'UNPICKLED').exists(), 'something was unpickled'


def _prepare(case, sources, folder: Path) -> dict:
    """Make the case's input in ``folder``; what to run and what to compare afterwards."""
    if case.kind == 'bag':
        shutil.copytree(sources.good_bags, folder / 'bags', copy_function=os.link)
        bag = case.make(sources, folder / 'bags' / BAD_BAG)
        return {'root': folder, 'name': bag.relative_to(folder).as_posix(),
                'before': tree_digest(folder / 'bags'),
                'request': {'op': 'bad_inputs:train_case', 'root': str(folder)}}
    path = case.make(sources, folder / 'model.npz')
    return {'path': path, 'request': {'op': 'bad_inputs:load_model_case', 'path': str(path)}}


@pytest.fixture(scope='module')
def pool(marker):
    """Two bounded-run workers (the machine's two cores)."""
    with BoundedPool(2, PRELOAD) as workers:
        yield workers


def _run(pool, requests):
    return pool.map([dict(r, timeout=TIMEOUT, memory_mib=MEMORY_MIB) for r in requests])


@pytest.fixture(scope='module')
def outcomes(request, sources, pool, tmp_path_factory):
    """Every selected case prepared, then run two at a time: name -> (prepared, result)."""
    wanted = {item.callspec.params['case'].name for item in request.session.items
              if item.originalname == 'test_bad_input'}
    cases = [c for c in CASES if c.name in wanted]
    prepared = [_prepare(c, sources, tmp_path_factory.mktemp('case')) for c in cases]
    results = _run(pool, [p['request'] for p in prepared])
    return {c.name: (p, r) for c, p, r in zip(cases, prepared, results)}


def _returned(result):
    print(f'{result["seconds"]:.2f} s, peak memory +{result["rss_growth_mib"]:.0f} MiB')
    assert result['outcome'] == 'returned', (
        f'{result["outcome"]}: {result.get("error")}: {result.get("message")}\n'
        f'{result.get("traceback", "")}')
    return result['value']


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
def test_bad_input(case, outcomes):
    prepared, result = outcomes[case.name]
    value = _returned(result)
    if case.kind == 'bag':
        root = prepared['root']
        _check_bag(case, value, prepared['name'])
        assert tree_digest(root / 'bags') == prepared['before'], 'reading changed a bag'
        assert [p.name for p in (root / 'models').iterdir()] == ['m.npz']
    else:
        _check_model(case, value, prepared['path'])


def test_a_folder_of_bad_bags_only_fails_listing_each_and_keeps_the_model(sources, pool,
                                                                          tmp_path):
    cases = [c for c in CASES if c.kind == 'bag' and c.reason][::3]   # each one refused
    names = [case.make(sources, tmp_path / 'bags' / f'bad_{i:02d}').relative_to(tmp_path)
             .as_posix() for i, case in enumerate(cases)]
    models = tmp_path / 'models'
    models.mkdir()
    shutil.copy(sources.model, models / 'm.npz')
    digest = file_digest(models / 'm.npz')
    [result] = _run(pool, [{'op': 'bad_inputs:train_case', 'root': str(tmp_path)}])
    value = _returned(result)
    assert not value['success'], value['message']
    assert value['message'].startswith('no usable demonstration in bags'), value['message']
    for name, case in zip(names, cases):
        line = _line_of(value['message'], f'{name}:')
        assert case.reason in line and len(line) <= ANSWER_LINE, f'{case.name}: {line}'
    assert file_digest(models / 'm.npz') == digest
    assert sorted(p.name for p in models.iterdir()) == ['m.npz']
