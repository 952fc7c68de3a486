"""benchmarks/bench_situations.py, small: family tasks, K sweep, variants, goals."""
from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from bench_situations import AUTOMATIC, SWEEP_MODELS, VARIANTS, main
from core_helpers import assert_usage_errors


@pytest.fixture(scope='module')
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp('situations')
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(['--family-seeds', '2', '--family-new', '2', '--sweep-k', '4,8',
                     '--candidates', '3,6,9', '--out', str(out)])
    return code, buf.getvalue(), out


def test_writes_the_k_sweep_figure_and_every_number(bench):
    code, _, out = bench
    assert code == 0
    assert (out / 'fig6_k_sweep.png').read_bytes().startswith(b'\x89PNG')
    metrics = json.loads((out / 'situations.json').read_text())
    cfg = metrics['config']
    assert cfg['seeds'] == [0, 1] and cfg['sweep_k'] == [4, 8] and len(cfg['tasks']) == 2
    assert set(metrics['sweep']) == set(SWEEP_MODELS)
    assert set(metrics['variants']) == {v.name for v in VARIANTS}
    for rec in metrics['variants'].values():
        for key in ('interp', 'extrap'):
            s = rec[key]
            assert s['rmse_nominal']['n'] == 4 and np.isfinite(s['elongation_ratio']['mean'])
            if rec['start'] == 'blend':
                assert s['start_error']['mean'] == pytest.approx(0.0, abs=1e-9)
            else:
                assert s['start_error']['mean'] > 1e-4
        assert all(k in (3, 6, 9) for k in rec['n_components']) or rec['selection'] == 'K=6'
    assert set(metrics['goals']) == {'tpgmm_ge_multi-streams cv blend',
                                     'tpgmm_ge_multi-streams K=6 blend', 'score_ge_0.9_nominal',
                                     'start_error_le_1cm', 'rmse_nominal_reported',
                                     'cv_rule_best_vs_one_se'}
    assert cfg['variability_scale'] == 1.0
    assert metrics['goals']['start_error_le_1cm']['holds'] is True


def test_prints_the_sweep_the_variant_tables_and_the_goals(bench):
    _, text, _ = bench
    assert 'K sweep, extrapolation' in text and 'Variants, extrapolation' in text
    assert next(line for line in text.splitlines() if line.startswith(AUTOMATIC)).count('+-') == 7
    assert 'Goals (issue 10), measured here:' in text and '[holds] start error' in text


def test_bad_options_are_refused(capsys):
    assert_usage_errors(main, [['--family-seeds', '0'], ['--sweep-k', 'a,b']], capsys, 'expects')
    assert_usage_errors(main, [['--variability-scale', '-1'], ['--variability-scale', 'nan']],
                        capsys, '--variability-scale must be >= 0')


def test_the_variability_scale_makes_noisier_demonstrations():
    from bench_situations import _situations
    calm, noisy = _situations(0, 2, 1), _situations(0, 2, 1, variability_scale=3.0)
    assert noisy['task'].variability == pytest.approx(3 * calm['task'].variability)
    assert noisy['doughs'] == calm['doughs']
    X_calm, X_noisy = calm['data'][0], noisy['data'][0]
    assert not np.allclose(X_calm[:, 1:].std(axis=0), X_noisy[:, 1:].std(axis=0))
