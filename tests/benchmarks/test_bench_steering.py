"""benchmarks/bench_steering.py runs end to end on a small setting and writes what it reports."""
from __future__ import annotations

import json

import bench_steering


def test_a_small_run_writes_every_figure_and_refuses_the_infeasible_cases(tmp_path, capsys):
    assert bench_steering.main(['--seeds', '1', '--n-new', '1', '--n-demos', '5',
                                '--n-components', '6', '--out', str(tmp_path),
                                '--no-figures']) == 0
    metrics = json.loads((tmp_path / 'steering.json').read_text())
    assert set(metrics['goals']) == set(bench_steering.GOALS)
    assert set(metrics['summary']['via']) == {'position', 'pose', 'moving frame',
                                              'moving, fast carry'}
    assert metrics['summary']['via']['position']['error_mm']['n'] == 1
    infeasible = metrics['summary']['infeasible']
    assert [c['refused'] for c in infeasible] == [True, True]
    assert 'contains the tool' in infeasible[0]['answer']
    fold = metrics['cases']['fold'][0]
    assert fold['fold_iter'] <= 5 < fold['full_iter']
    assert 'goals:' in capsys.readouterr().out
