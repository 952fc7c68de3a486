"""The tp-gmm command line tool, run as a real process."""
from __future__ import annotations

import subprocess
import sys

import numpy as np

from tp_gmm_core import TPGMM
from tp_gmm_core.tasks import Dough, task_frames


def _run(*args, cwd):
    return subprocess.run([sys.executable, '-m', 'tp_gmm_core.cli', *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def _fit(tmp_path, dough_data, *options, **arrays):
    """``tp-gmm fit demos.npz -o model.npz OPTIONS`` on the dough data; it must succeed."""
    X, A, b, lengths = dough_data
    np.savez(tmp_path / 'demos.npz', X=X, A=A, b=b, lengths=lengths, **arrays)
    fit = _run('fit', 'demos.npz', '-o', 'model.npz', *options, cwd=tmp_path)
    assert fit.returncode == 0, fit.stderr
    return fit


def test_fit_then_reproduce(tmp_path, dough_data):
    fit = _fit(tmp_path, dough_data, '-k', '6', dim_names=np.array(['t', 'x', 'y', 'z']))
    assert 'iteration   1  mean log-likelihood' in fit.stderr        # progress on stderr
    assert 'K=6 converged=True' in fit.stderr
    model = TPGMM.load(tmp_path / 'model.npz')
    assert model.dim_names_ == ['t', 'x', 'y', 'z']

    A_new, b_new = task_frames(Dough(0.8, 0.3, 1.2), 1)
    np.savez(tmp_path / 'frames.npz', A=A_new[0], b=b_new[0], t=np.linspace(0, 8, 50))
    rep = _run('reproduce', 'model.npz', 'frames.npz', '-o', 'out.npz', cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr
    with np.load(tmp_path / 'out.npz') as out:
        ref, _ = model.reproduce(out['t'], A_new[0], b_new[0])
        np.testing.assert_allclose(out['means'], ref)
        assert out['covariances'].shape == (50, 3, 3)
    csv = _run('reproduce', 'model.npz', 'frames.npz', cwd=tmp_path)
    assert csv.returncode == 0 and len(csv.stdout.strip().splitlines()) == 50

    info = _run('info', 'model.npz', '--json', cwd=tmp_path)
    assert info.returncode == 0 and '"model_type": "TPGMM"' in info.stdout


def test_info_prints_both_objectives_in_the_same_units(tmp_path, dough_data):
    X, A, b, lengths = dough_data
    model = TPGMM(6, e_step='per_frame').fit(X, A, b, lengths=lengths)
    model.save(tmp_path / 'model.npz')
    info = _run('info', 'model.npz', cwd=tmp_path)
    assert info.returncode == 0, info.stderr
    out = info.stdout
    assert 'model.npz: TPGMM, K = 6, P = 2 frames, D = 4 (t, x, y, z)' in out
    assert (f'objective EM maximised (e_step=per_frame): {model.lower_bound_:.6f} nats per '
            'datapoint') in out
    assert '= mean over datapoints of log sum_i pi_i prod_j N(xi | A_j Z^mu_ij + b_j' in out
    assert f'score): {model.score(X, A, b):.6f}' in out
    assert f'...):     {model.log_likelihood_per_frame_:.6f}' in out
    assert 'add mean sum_j log|det A_j| = 0.000000' in out
    assert f'kept iteration {model.best_iteration_}' in out


def test_info_on_a_model_file_of_an_older_version_says_what_is_not_stored(tmp_path, dough_data):
    import json
    X, A, b, lengths = dough_data
    TPGMM(6).fit(X, A, b, lengths=lengths).save(tmp_path / 'new.npz')
    with np.load(tmp_path / 'new.npz') as npz:
        content = {k: npz[k] for k in npz.files}
    header = json.loads(content['header'].tobytes())
    header['fit'] = {k: header['fit'][k] for k in ('converged', 'n_iter', 'lower_bound')}
    content['header'] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(tmp_path / 'old.npz', **content)
    info = _run('info', 'old.npz', cwd=tmp_path)
    assert info.returncode == 0, info.stderr
    assert 'per-frame model, prod_j N(xi | A_j Z^mu + b_j, ...):     not stored' in info.stdout


def test_bic_selection_from_the_command_line(tmp_path, dough_data):
    fit = _fit(tmp_path, dough_data, '--bic', '3..5')
    assert 'K=  3  BIC=' in fit.stderr and 'K=  5  BIC=' in fit.stderr


def test_errors_are_one_clear_line_and_exit_2(tmp_path, dough_data):
    X, A, b, lengths = dough_data
    X = X.copy()
    X[3, 1] = np.nan
    np.savez(tmp_path / 'bad.npz', X=X, A=A, b=b)
    res = _run('fit', 'bad.npz', '-o', 'model.npz', cwd=tmp_path)
    assert res.returncode == 2
    assert 'tp-gmm fit: error: X contains 1 NaN' in res.stderr and 'Traceback' not in res.stderr
    res = _run('fit', 'missing.npz', '-o', 'model.npz', cwd=tmp_path)
    assert res.returncode == 2 and 'no such file' in res.stderr
    np.savez(tmp_path / 'noA.npz', X=X)
    res = _run('fit', 'noA.npz', '-o', 'model.npz', cwd=tmp_path)
    assert res.returncode == 2 and "missing array(s) ['A', 'b']" in res.stderr
    (tmp_path / 'notamodel.npz').write_bytes(b'garbage')
    res = _run('reproduce', 'notamodel.npz', 'bad.npz', cwd=tmp_path)
    assert res.returncode == 2 and 'not a model file' in res.stderr
    assert not (tmp_path / 'model.npz').exists()


def test_cv_selection_order_and_start_from_the_command_line(tmp_path, dough_data):
    fit = _fit(tmp_path, dough_data, '--select', '3,5')
    assert 'selecting K by cv' in fit.stderr and 'K=  3  CV RMSE=' in fit.stderr
    assert 'lowest mean leave-one-out RMSE' in fit.stderr
    one_se = _fit(tmp_path, dough_data, '--select', '3,5', '--cv-rule', 'one-se')
    assert 'smallest K within one standard error' in one_se.stderr
    model = TPGMM.load(tmp_path / 'model.npz')
    assert model.selection_['criterion'] == 'cv' and model.n_components in (3, 5)
    (tmp_path / 'folds').mkdir()
    folds = _fit(tmp_path / 'folds', dough_data, '--select', '3,5', '--cv-folds', '2',
                 '--n-jobs', '2')
    assert 'lowest mean 2-fold RMSE' in folds.stderr
    assert TPGMM.load(tmp_path / 'folds' / 'model.npz').selection_['cv_scheme'] == '2-fold'

    A_new, b_new = task_frames(Dough(0.8, 0.3, 1.2), 1)
    t = np.linspace(0, 8, 50)
    np.savez(tmp_path / 'frames.npz', A=A_new[0], b=b_new[0], t=t)
    rep = _run('reproduce', 'model.npz', 'frames.npz', '-o', 'out.npz', '--order', 'gmr-product',
               '--start', '0.3,0.1,0.4', cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr
    with np.load(tmp_path / 'out.npz') as out:
        ref, _ = model.reproduce(t, A_new[0], b_new[0], order='gmr-product', start=[0.3, 0.1, 0.4])
        np.testing.assert_allclose(out['means'], ref)
        np.testing.assert_allclose(out['means'][0], [0.3, 0.1, 0.4], atol=1e-12)
    bad = _run('reproduce', 'model.npz', 'frames.npz', '--start', '0.3,0.1', cwd=tmp_path)
    assert bad.returncode == 2 and 'start must have shape' in bad.stderr
