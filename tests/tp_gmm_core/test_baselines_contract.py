"""The three baselines follow TPGMM's contract: fit/reproduce shapes, frames, bad input,
model files."""
from __future__ import annotations

import inspect
import json

import numpy as np
import pytest

import tp_gmm_core
from tp_gmm_core import TPGMM, PoseTPGMM, load_model, model_from_bytes, read_header
from tp_gmm_core.baselines import GPRTrajectoryModels, MultiStreamGMR, ParametricGMM
from tp_gmm_core.tasks import Dough, per_step_frames, place_dataset_from_demos, task_frames

BASELINES = [GPRTrajectoryModels, MultiStreamGMR, ParametricGMM]
SPD_ARRAY = {GPRTrajectoryModels: 'demo_covariances', MultiStreamGMR: 'covariances',
             ParametricGMM: 'covariances'}


@pytest.fixture(scope='module', params=BASELINES, ids=lambda c: c.__name__)
def fitted(request, dough_data):
    X, A, b, lengths = dough_data
    return request.param(6).fit(X, A, b, lengths=lengths, dim_names=['t', 'x', 'y', 'z'])


def _frames(dough):
    A, b = task_frames(dough, 1)
    return A[0], b[0]


def test_the_package_exports_the_three_classes():
    import tp_gmm_core.baselines as baselines
    assert sorted(baselines.__all__) == ['GPRTrajectoryModels', 'MultiStreamGMR', 'ParametricGMM']
    for cls in BASELINES:
        assert getattr(tp_gmm_core, cls.__name__) is cls
        assert issubclass(cls, tp_gmm_core.TaskParameterizedModel)


@pytest.mark.parametrize('cls', BASELINES, ids=lambda c: c.__name__)
def test_options_are_keyword_only_and_fit_returns_self(cls, dough_data):
    X, A, b, lengths = dough_data
    with pytest.raises(TypeError):
        cls(6, 1e-6)
    model = cls(6, reg_covar=1e-5)
    assert model.fit(X, A, b, lengths=lengths) is model
    assert model.n_features_in_ == 4 and model.n_frames_ == 2
    assert model.dim_names_ == ['t', 'x', 'y', 'z']
    assert model.dims == (6, 2, 4) and model.n_components_ == 6


COMMON_OPTIONS = {'reg_covar': 1e-6, 'max_iter': 200, 'tol': 1e-4, 'init': 'time', 'n_init': 1,
                  'random_state': None}
OWN_OPTIONS = {
    TPGMM: {'e_step': 'product', 'chunk_size': 8192, 'warm_start': False, 'priors_init': None,
            'means_init': None, 'covariances_init': None, 'verbose': 0},
    PoseTPGMM: {'e_step': 'product', 'covariance_type': 'full', 'chunk_size': 4096,
                'verbose': 0, 'warm_start': False},
    GPRTrajectoryModels: {'hyperparameters': 'median', 'length_scale': None,
                          'signal_variance': None, 'noise_variance': None},
    MultiStreamGMR: {},
    ParametricGMM: {'reg_task': 1e-3},
}


@pytest.mark.parametrize('cls', list(OWN_OPTIONS), ids=lambda c: c.__name__)
def test_every_model_has_its_explicit_signature_and_stores_options_as_given(cls):
    """The options (declared once, as fields) give scikit-learn's explicit signature."""
    params = inspect.signature(cls).parameters
    first = params['n_components']
    assert first.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD and first.default == 6
    keyword = {name: p.default for name, p in params.items() if name != 'n_components'}
    assert keyword == {**COMMON_OPTIONS, **OWN_OPTIONS[cls]}
    assert all(params[name].kind is inspect.Parameter.KEYWORD_ONLY for name in keyword)
    model = cls(3, tol='not checked yet')
    assert (model.n_components, model.tol, model.max_iter) == (3, 'not checked yet', 200)
    assert model != cls(3, tol='not checked yet')   # models compare by identity


def test_reproduce_returns_finite_means_and_spd_covariances(fitted):
    t = np.linspace(0, 8, 50)
    mu, cov = fitted.reproduce(t, *_frames(Dough(0.6, 0.0, 0.2)))
    assert mu.shape == (50, 3) and cov.shape == (50, 3, 3)
    assert np.isfinite(mu).all() and np.isfinite(cov).all()
    np.testing.assert_allclose(cov, np.swapaxes(cov, -1, -2), atol=1e-12)
    assert np.linalg.eigvalsh(cov).min() > 0


def test_per_step_frames_match_constant_frames_and_single_steps(fitted):
    t = np.linspace(0, 8, 30)
    dough = Dough(0.62, -0.05, 0.4)
    A, b = _frames(dough)
    mu_const, cov_const = fitted.reproduce(t, A, b)
    mu_steps, cov_steps = fitted.reproduce(t, np.broadcast_to(A, (30, *A.shape)),
                                           np.broadcast_to(b, (30, *b.shape)))
    np.testing.assert_allclose(mu_steps, mu_const, atol=1e-12)
    np.testing.assert_allclose(cov_steps, cov_const, atol=1e-14)
    # Frames that move at every step: the batched path equals one call per step.
    moving = [Dough(0.5 + 0.01 * i, -0.1 + 0.005 * i, -0.6 + 0.04 * i) for i in range(30)]
    Am, bm = per_step_frames(moving)
    mu_m, cov_m = fitted.reproduce(t, Am, bm)
    for i in (0, 11, 29):
        mu_i, cov_i = fitted.reproduce(t[i:i + 1], Am[i], bm[i])
        np.testing.assert_allclose(mu_m[i], mu_i[0], atol=1e-10)
        np.testing.assert_allclose(cov_m[i], cov_i[0], atol=1e-12)


def test_reproduction_in_a_demonstrated_situation_follows_the_demonstration(fitted, dough_data):
    X, A, b, lengths = dough_data
    n = int(lengths[0])
    mu, _ = fitted.reproduce(X[:n, 0], A[0], b[0])
    err = np.sqrt(np.mean(np.sum((mu - X[:n, 1:]) ** 2, axis=1)))
    assert err < 0.04, err


@pytest.mark.parametrize('cls', BASELINES, ids=lambda c: c.__name__)
def test_bad_fit_input_is_rejected_with_a_reason(cls, dough_data):
    X, A, b, lengths = dough_data
    bad_x = X.copy()
    bad_x[3, 2] = np.nan
    with pytest.raises(ValueError, match='NaN'):
        cls(6).fit(bad_x, A, b, lengths=lengths)
    with pytest.raises(ValueError, match='one set of frames per datapoint'):
        cls(6).fit(X, A[:-1], b[:-1], lengths=lengths)
    singular = A.copy()
    singular[:, 1] = 0.0
    with pytest.raises(ValueError, match='singular'):
        cls(6).fit(X, singular, b, lengths=lengths)
    with pytest.raises(ValueError, match='lengths sum'):
        cls(6).fit(X, A, b, lengths=[100, 100])
    with pytest.raises(ValueError, match='fewer than n_components'):
        cls(6).fit(X[:5], A[:5], b[:5], lengths=[5])
    with pytest.raises(ValueError, match='time column'):
        cls(2).fit(np.c_[np.zeros(len(X)), X[:, 1:]], A, b, lengths=lengths)
    for options in ({'n_components': 0}, {'n_components': True}, {'reg_covar': -1.0},
                    {'init': 'random'}, {'max_iter': 0}, {'tol': float('nan')},
                    {'random_state': 'seed'}):
        opts = {'n_components': 6, **options}
        with pytest.raises(ValueError):
            cls(**opts).fit(X, A, b, lengths=lengths)


def test_bad_reproduce_input_is_rejected_with_a_reason(fitted):
    A, b = _frames(Dough(0.6, 0.0, 0.0))
    t = np.linspace(0, 8, 5)
    with pytest.raises(ValueError, match='not fitted'):
        type(fitted)(6).reproduce(t, A, b)
    with pytest.raises(ValueError, match='frames given'):
        fitted.reproduce(t, A[:1], b[:1])
    with pytest.raises(ValueError, match='D = 3'):
        fitted.reproduce(t, A[:, :3, :3], b[:, :3])
    with pytest.raises(ValueError, match='NaN'):
        fitted.reproduce([0.0, np.nan], A, b)
    with pytest.raises(ValueError, match='T = 5'):
        fitted.reproduce(t, np.broadcast_to(A, (4, *A.shape)), np.broadcast_to(b, (4, *b.shape)))
    with pytest.raises(ValueError, match='singular'):
        fitted.reproduce(t, np.zeros_like(A), b)


def test_model_file_round_trip_and_generic_loading(fitted, tmp_path):
    path = fitted.save(tmp_path / 'model.npz', training={'bags': ['a']})
    header = read_header(path)
    assert header['model_type'] == type(fitted).model_type
    assert (header['n_components'], header['n_frames'], header['n_dims']) == (6, 2, 4)
    loaded = load_model(path)
    assert type(loaded) is type(fitted) and loaded.dims == fitted.dims == (6, 2, 4)
    assert loaded.training_metadata_ == {'bags': ['a']} and loaded.dim_names_ == fitted.dim_names_
    t = np.linspace(0, 8, 40)
    for dough in (Dough(0.58, 0.02, 0.3), Dough(0.9, -0.4, 1.4)):
        mu0, cov0 = fitted.reproduce(t, *_frames(dough))
        mu1, cov1 = loaded.reproduce(t, *_frames(dough))
        np.testing.assert_allclose(mu1, mu0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(cov1, cov0, rtol=0, atol=1e-14)
    again = model_from_bytes(loaded.to_bytes())
    # Not bit for bit: loading recomputes derived arrays (normalised priors, GPR weights), and
    # numpy's SIMD reductions may sum in an order set by the arrays' memory alignment, which
    # differs between a model read from a file and one read from bytes (numpy 1.26.4 of
    # Ubuntu 24.04, make test-noble: 1.1e-16 apart; identical with numpy 2.4).
    frames = _frames(Dough(0.6, 0, 0))
    np.testing.assert_allclose(again.reproduce(t, *frames)[0], loaded.reproduce(t, *frames)[0],
                               rtol=0, atol=1e-12)
    assert type(fitted).load(path).model_type == fitted.model_type
    with pytest.raises(ValueError, match='not a TPGMM'):
        TPGMM.load(path)


def _tamper(path, out, **arrays):
    with np.load(path, allow_pickle=False) as npz:
        content = {k: npz[k] for k in npz.files}
    header = json.loads(content['header'].tobytes())
    for name, value in arrays.items():
        if value is None:
            del content[name]
            del header['arrays'][name]
        else:
            content[name] = value
            header['arrays'][name] = list(value.shape)
    content['header'] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(out, **content)
    return out


def test_tampered_model_files_are_rejected(fitted, tmp_path):
    path = fitted.save(tmp_path / 'model.npz')
    name = SPD_ARRAY[type(fitted)]
    with np.load(path) as npz:
        covs = npz[name].copy()
    not_spd = covs.copy()
    not_spd[..., 1, 1] = -1.0
    with pytest.raises(ValueError, match='positive definite'):
        load_model(_tamper(path, tmp_path / 'a.npz', **{name: not_spd}))
    with pytest.raises(ValueError, match='shape'):
        load_model(_tamper(path, tmp_path / 'b.npz', **{name: covs[..., :3, :3].copy()}))
    with pytest.raises(ValueError, match='missing'):
        load_model(_tamper(path, tmp_path / 'c.npz', **{name: None}))
    asym = covs.copy()
    asym[..., 0, 1] += 1.0
    with pytest.raises(ValueError, match='symmetric'):
        load_model(_tamper(path, tmp_path / 'd.npz', **{name: asym}))


def test_dims_is_public_for_every_model_type(dough_data):
    from tp_gmm_core import TPGMM
    X, A, b, lengths = dough_data
    for cls in (TPGMM, *BASELINES):
        model = cls(3)
        with pytest.raises(ValueError, match='not fitted'):
            _ = model.dims
        assert model.fit(X, A, b, lengths=lengths).dims == (3, 2, 4)


def test_tampered_options_are_rejected_for_every_baseline(fitted, tmp_path):
    """Stored options go through the model's own checks on loading (multi-streams included)."""
    path = fitted.save(tmp_path / 'model.npz')
    with np.load(path) as npz:
        content = {k: npz[k] for k in npz.files}
    header = json.loads(content['header'].tobytes())
    header['params']['max_iter'] = 0
    content['header'] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(tmp_path / 'bad.npz', **content)
    with pytest.raises(ValueError, match='stored options are invalid: max_iter must be >= 1'):
        load_model(tmp_path / 'bad.npz')


def _pose_data():
    from tp_gmm_core.tasks import approach_place_demo, demonstration_place_situations
    rng = np.random.default_rng(0)
    demos = [approach_place_demo(s, rng=rng, rate=4.0)
             for s in demonstration_place_situations(rng, 2)]
    return place_dataset_from_demos(demos)


@pytest.mark.parametrize('cls', [TPGMM, PoseTPGMM, *BASELINES], ids=lambda c: c.__name__)
def test_every_model_checks_the_shared_options_alike(cls, dough_data):
    """The options all models share have one check (the base class): same errors, same types."""
    X, A, b, lengths = _pose_data() if cls is PoseTPGMM else dough_data
    for options, match in [({'random_state': 'seed'}, 'random_state must be an int, a numpy'),
                           ({'reg_covar': -1.0}, 'reg_covar must be a finite number >= 0'),
                           ({'tol': True}, 'tol must be a finite number >= 0'),
                           ({'n_init': 0}, 'n_init must be >= 1'),
                           ({'init': 'none'}, "init must be 'time',? (or )?'kmeans'"),
                           ]:
        with pytest.raises(ValueError, match=match):
            cls(2, **options).fit(X, A, b, lengths=lengths)
    model = cls(2, reg_covar=np.float32(1e-5), tol=np.float32(1e-3), max_iter=3)
    assert model.fit(X, A, b, lengths=lengths) is model
