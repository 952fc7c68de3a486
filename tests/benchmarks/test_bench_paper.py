"""benchmarks/bench_paper.py in a small configuration: the table, the claims,
the figures and metrics.json."""
from __future__ import annotations

import json

import numpy as np
import pytest

import bench_paper
from bench_paper import MODELS, PAPER_FIG5, main
from core_helpers import assert_usage_errors


@pytest.fixture(scope='module')
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp('bench')
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(['--seeds', '2', '--n-new', '2', '--timing-steps', '20', '--timing-repeats',
                     '1', '--out', str(out), '--no-family', '--candidates', '4,6'])
    return code, buf.getvalue(), out


def test_writes_the_three_figures_and_every_number(bench):
    code, _, out = bench
    assert code == 0
    for name in ('fig3_demos.png', 'fig4_new_situations.png', 'fig5_metrics.png'):
        data = (out / name).read_bytes()
        assert data.startswith(b'\x89PNG') and len(data) > 20_000
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['config']['seeds'] == [0, 1] and metrics['config']['n_components'] == 6
    assert metrics['config']['n_demonstrations'] == 4
    assert set(metrics['models']) == set(MODELS)
    for rec in metrics['models'].values():
        assert rec['failures'] == []
        s = rec['summary']
        assert s['rmse']['n'] == 2 * 4 and s['elongation_extrap']['n'] == 2 * 2
        assert s['time_step_moving_ms']['n'] == 2
        for key in ('rmse', 'loglik_mean', 'time_step_moving_ms', 'elongation_interp',
                    'elongation_extrap'):
            assert np.isfinite(s[key]['mean']) and np.isfinite(s[key]['sd'])
        assert 0 < s['rmse']['mean'] < 0.1 and s['time_step_moving_ms']['mean'] > 0
        assert len(rec['per_seed']['0']['elongation_extrap']) == 2
        for key in ('start_error_extrap', 'end_error_extrap', 'rmse_nominal_extrap',
                    'rolling_offset_interp'):
            assert s[key]['n'] == 2 * 2 and 0 <= s[key]['mean'] < 0.5 and s[key]['se'] >= 0
    assert metrics['paper_fig5'] == PAPER_FIG5
    assert set(metrics['claims']) == {'extrapolation_tpgmm_ge_multistreams',
                                      'extrapolation_tpgmm_cv_ge_multistreams',
                                      'extrapolation_tpgmm_above_gpr_and_pgmm',
                                      'time_tpgmm_far_below_multistreams'}
    assert all(isinstance(c['holds'], bool) for c in metrics['claims'].values())


def test_prints_the_fig5_table_next_to_the_papers_figures(bench):
    _, text, _ = bench
    assert 'RMSE demo [m]' in text and 'elong. extrap [m]' in text
    for name in MODELS:
        row = next(line for line in text.splitlines() if line.startswith(name))
        assert f"{PAPER_FIG5[name]['rmse']:.3f}" in row
        assert f"{PAPER_FIG5[name]['elongation']:.3f}" in row
        assert row.count('+-') == 5
    assert "The paper's ordering, measured here:" in text
    assert 'New situations, reproduced as the paper does' in text
    row = next(line for line in text.splitlines() if line.startswith('TP-GMM')
               and 'start' not in line
               and line.count('+-') == 8)
    assert row


def test_seeds_are_reproducible_except_for_timings():
    a, _ = bench_paper.run_benchmark(seeds=[3], n_new=1, timing_steps=2, timing_repeats=1,
                                     candidates=[4, 6])
    b, _ = bench_paper.run_benchmark(seeds=[3], n_new=1, timing_steps=2, timing_repeats=1,
                                     candidates=[4, 6])
    for name in MODELS:
        for key in ('rmse', 'loglik_mean', 'elongation_interp', 'elongation_extrap'):
            assert a['models'][name]['summary'][key] == b['models'][name]['summary'][key]


def test_bad_options_are_refused(capsys):
    assert_usage_errors(main, [['--seeds', '0'], ['--timing-steps', '1000']], capsys, 'must be')
