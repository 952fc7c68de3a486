"""The core benchmark runs and prints every figure next to its plain-numpy reference."""
from __future__ import annotations

import re

import numpy as np
import pytest

from tp_gmm_core import TPGMM

from bench_core import compare_e_steps, letter_demos, main


def test_the_benchmark_prints_ratios_to_plain_numpy(capsys):
    assert main(['--quick', '--sizes', '2000', '--scaling-iters', '1', '--seeds', '1']) == 0
    out = capsys.readouterr().out
    for figure in ('Eq. 5 product, validated', 'moving-frame step: stepper(t, A, b)',
                   'GMR step, cached products: stepper(t)', 'one EM iteration, e_step=per_frame',
                   'EM to convergence, e_step=product'):
        line = next(row for row in out.splitlines() if figure in row)
        assert re.search(r'\d+\.\d (us|ms) +\d+\.\d (us|ms) +\d+\.\d\d', line), line
    assert re.search(r'^ +2000 +per_frame', out, flags=re.M)
    assert 'Data02-like letters, K = 3, reg 1e-4 (seed 0)' in out


def test_letter_demos_are_data02_like():
    """4 demonstrations of 200 points, time x 0.1, two scaled-rotation frames with det ~ 0.1."""
    X, A, b, lengths = letter_demos(seed=3)
    assert X.shape == (800, 3) and A.shape == (800, 2, 3, 3) and lengths.tolist() == [200] * 4
    np.testing.assert_allclose(X[:200, 0], 0.1 * np.arange(1, 201))
    R = A[:, :, 1:, 1:]
    scale_sq = np.linalg.det(R)
    gram = np.einsum('npji,npjk->npik', R, R)
    np.testing.assert_allclose(gram, scale_sq[..., None, None] * np.eye(2), atol=1e-12)   # s R
    assert np.all((scale_sq > 0.1 * 0.8) & (scale_sq < 0.1 * 1.22))
    model = TPGMM(3, e_step='per_frame', reg_covar=1e-4).fit(X, A, b, lengths=lengths)
    assert model.log_det_frames_ == pytest.approx(np.mean(np.log(scale_sq).sum(axis=1)), rel=1e-12)
    assert model.log_det_frames_ == pytest.approx(2 * np.log(0.1), abs=0.2)


def test_compare_e_steps_reports_both_models():
    X, A, b, lengths = letter_demos(seed=0)
    result = compare_e_steps(X, A, b, lengths, 3, 1e-4)
    assert result['mean_difference'].shape == (4,) and np.all(result['mean_difference'] > 0)
    assert np.all((result['path_length'] > 1.0) & (result['path_length'] < 3.5))
    assert set(result['rmse']) == {'product', 'per_frame'}
    assert result['models']['per_frame'].e_step == 'per_frame'
