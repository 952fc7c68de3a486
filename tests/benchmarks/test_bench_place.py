"""benchmarks/bench_place.py, small: the table, the goals, both figures and the metrics."""
from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from bench_place import GOALS, MAIN, MAX_SPEED, ROWS, main, row_name
from core_helpers import assert_usage_errors


@pytest.fixture(scope='module')
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp('bench_place')
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(['--seeds', '2', '--n-demos', '6', '--n-components', '8', '--n-new', '2',
                     '--out', str(out)])
    return code, buf.getvalue(), out


def test_writes_both_figures_and_every_number(bench):
    code, _, out = bench
    assert code == 0
    for name in ('place_benchmark.png', 'place_errors_along_motion.png'):
        data = (out / name).read_bytes()
        assert data.startswith(b'\x89PNG') and len(data) > 20_000
    metrics = json.loads((out / 'place_metrics.json').read_text())
    assert metrics['config']['seeds'] == [0, 1] and metrics['config']['n_components'] == 8
    assert list(metrics['rows']) == [row_name(m, r) for m, r in ROWS]
    for name, rec in metrics['rows'].items():
        assert rec['failures'] == []
        s = rec['summary']
        assert s['pos_mm_new']['n'] == 2 and np.isfinite(s['pos_mm_new']['se'])
        assert 0 < s['pos_mm_demo']['mean'] < 100
        if not name.startswith('TP-GMM position only'):
            assert s['ori_deg_new']['n'] == 2 and 0 < s['ori_deg_demo']['mean'] < 30
            assert len(rec['per_seed']['1']['ori_deg_turns']) == 2
        if not name.startswith('robot frame only'):
            assert s['place_mm_moved']['n'] == 2 and s['place_mm_moved']['mean'] > 0
        if name.endswith('| lqt'):           # the speed bound is inside the plan
            assert s['peak_speed_new']['mean'] <= MAX_SPEED * (1 + 1e-6)
    rows = metrics['rows']
    # The task parameters matter: without them, new situations are far off.
    assert rows['robot frame only | product-gmr']['summary']['ori_deg_new']['mean'] > \
        2 * rows[MAIN]['summary']['ori_deg_new']['mean']
    for key in ('product_us', 'product_unchecked_us', 'product_warm_us', 'tpgmm_product_us',
                'gmr_step_us', 'reproduce_ms', 'lqt_plan_ms', 'lqt_replan_ms'):
        assert metrics['timings'][key]['mean'] > 0
    for key, goal in metrics['goals'].items():
        assert goal['holds'] == (goal['measured'] <= goal['at_most'] * (1 + 1e-6)), key
    assert set(GOALS) <= set(metrics['goals'])


def test_prints_the_table_timings_and_goals(bench):
    _, text, _ = bench
    assert 'ori new max' in text and 'products, P = 3, K = 8' in text and 'LQT plan' in text
    for model, retrieval in ROWS:
        assert any(line.startswith(row_name(model, retrieval)) for line in text.splitlines())
    assert f'goals ({MAIN}, new situations):' in text and 'pos_mm_new <= 20' in text


def test_bad_options_exit_with_a_message(capsys):
    assert_usage_errors(main, [['--seeds', '0']], capsys, '--seeds must be >= 1')
