"""The bad-input suite: every case of ``bad_inputs.CASES`` under a time and a memory bound.

Each case (a damaged, hostile or odd bag or model file, made from good ones) runs in its own
forked child with ``RLIMIT_AS`` at its address space plus :data:`MEMORY_MIB` and a
:data:`TIMEOUT` (``bounded_run``; two at a time): a reader that hangs or asks for
gigabytes fails that case. What each kind must get (see ``bad_inputs``):

* a bag: the training goes on without it, its one-line reason (at most 200 characters) in
  the answer and in the model header, the good bags trained on, the model's products finite,
  and the bags untouched; a bag that is usable is trained on;
* a model file: a one-line ``ValueError`` naming the file and the reason, by path and by
  bytes, nothing unpickled; a usable one loads with finite (and unit) products;
* numbers (Eq. 5, GMR, ``reproduce``, the LQT path, a control step on odd frames, times or
  stored values): each finite (unit quaternions) or a one-line ``ValueError``, never NaN.

Then the training of a folder of bad bags only: it fails, listing each bag with its reason,
and the previous model is untouched, no temporary file left.
"""
from __future__ import annotations

import os

import pytest

from bad_inputs import CASES, make_sources
from bounded_run import BoundedPool

pytestmark = pytest.mark.faults

TIMEOUT = 90.0
"""Seconds a case may take (a loaded machine; an idle one needs well under 2)."""
MEMORY_MIB = 512
"""Memory a case may take beyond the worker's (the bombs ask for 4 GiB and more)."""
ANSWER_LINE = 200
PRELOAD = ('tp_gmm_nodes.training', 'fault_helpers', 'bad_inputs', 'bad_inputs:warm')


@pytest.fixture(scope='module')
def marker(tmp_path_factory):
    """A folder where an unpickled ``bad_inputs._Marker`` would create ``UNPICKLED``."""
    folder = tmp_path_factory.mktemp('marker')
    os.environ['BAD_INPUT_MARKER'] = str(folder)
    yield folder
    assert not (folder / 'UNPICKLED').exists(), 'something was unpickled'


@pytest.fixture(scope='module')
def pool(marker):
    """Two bounded-run workers (the machine's two cores); they warm up meanwhile."""
    with BoundedPool(2, PRELOAD) as workers:
        yield workers


@pytest.fixture(scope='module')
def sources(pool, tmp_path_factory):
    return make_sources(tmp_path_factory.mktemp('sources'))


def _run(pool, requests):
    return pool.map([dict(r, timeout=TIMEOUT, memory_mib=MEMORY_MIB) for r in requests])


@pytest.fixture(scope='module')
def outcomes(request, pool, sources, tmp_path_factory):
    """Every selected case made and checked in the workers, two at a time: name -> result."""
    wanted = {item.callspec.params['case'].name for item in request.session.items
              if item.originalname == 'test_bad_input'}
    cases = [c for c in CASES if c.name in wanted]
    results = _run(pool, [{'op': 'bad_inputs:run_case', 'name': c.name,
                           'folder': str(tmp_path_factory.mktemp('case')),
                           'sources': str(sources.folder)} for c in cases])
    return {c.name: r for c, r in zip(cases, results)}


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


def _check_model(case, value: dict, path: str) -> None:
    for how, got in value.items():
        if case.reason == '' or (case.reason is None and got['accepted']):
            assert got['accepted'] and got['finite'], f'{how}: {got}'
            continue
        assert not got['accepted'], f'{how}: accepted'
        message = got['message']
        assert (case.reason or '') in message and '\n' not in message, f'{how}: {message}'
        if how == 'path':
            assert message.startswith(f'model file {path!r}'), message


def _check_numeric(case, value: dict) -> None:
    refusals = [got['message'] for got in value.values() if not got['accepted']]
    for op, got in value.items():
        if got['accepted']:
            assert got['finite'], f'{op}: a silent NaN, infinite or non-unit result'
        else:
            assert '\n' not in got['message'] and got['message'], f'{op}: {got["message"]!r}'
    if case.reason == '':
        assert not refusals and 'load' not in value, refusals
    elif case.reason:
        assert any(case.reason in m for m in refusals), refusals


@pytest.mark.parametrize('case', CASES, ids=[c.name for c in CASES])
def test_bad_input(case, outcomes):
    out = _returned(outcomes[case.name])
    if case.kind == 'bag':
        _check_bag(case, out['value'], out['bag'])
        assert out['untouched'], 'reading changed a bag'
        assert out['models'] == ['m.npz'], out['models']       # no temporary file left
    elif case.kind == 'numeric':
        _check_numeric(case, out['value'])
    else:
        _check_model(case, out['value'], out['path'])


def test_a_folder_of_bad_bags_only_fails_listing_each_and_keeps_the_model(pool, sources,
                                                                          tmp_path):
    [result] = _run(pool, [{'op': 'bad_inputs:run_bad_folder', 'folder': str(tmp_path),
                            'sources': str(sources.folder), 'every': 3}])
    out = _returned(result)
    value = out['value']
    assert not value['success'], value['message']
    assert value['message'].startswith('no usable demonstration in bags'), value['message']
    for name, reason, bag in out['cases']:
        line = _line_of(value['message'], f'{bag}:')
        assert reason in line and len(line) <= ANSWER_LINE, f'{name}: {line}'
    assert out['model_kept'] and out['models'] == ['m.npz'], out['models']
