"""One retrieval interface: every model, every method, one Trajectory."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import (
    TPGMM,
    GPRTrajectoryModels,
    MultiStreamGMR,
    ParametricGMM,
    PoseTPGMM,
)
from tp_gmm_core import quaternion as quat
from tp_gmm_core.products import euclidean_product, precision_factor
from tp_gmm_core.retrieval import CAPABILITIES, METHODS, RobotState, Trajectory
from tp_gmm_core.tasks import Dough, task_frames
from tp_gmm_core.tasks import approach_place as place

POSITION_MODELS = {'TPGMM': lambda: TPGMM(5), 'MultiStreamGMR': lambda: MultiStreamGMR(4),
                   'ParametricGMM': lambda: ParametricGMM(4),
                   'GPRTrajectoryModels': lambda: GPRTrajectoryModels(4)}


def dough_frames(x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """The P = 2 frames (robot, dough) of a dough at (x, y) turned by ``yaw``."""
    A, b = task_frames(Dough(x, y, yaw), 1)
    return A[0], b[0]


@pytest.fixture(scope='module')
def position_models(dough_data):
    X, A, b, lengths = dough_data
    return {name: make().fit(X, A, b, lengths=lengths) for name, make in POSITION_MODELS.items()}


@pytest.fixture(scope='module')
def place_model():
    rng = np.random.default_rng(4)
    situations = place.demonstration_place_situations(rng, 5)
    demos = [place.approach_place_demo(s, rng=rng) for s in situations]
    X, A, b, lengths = place.place_dataset_from_demos(demos)
    return PoseTPGMM(8, covariance_type='time_coupled').fit(X, A, b, lengths=lengths), situations


def test_every_model_declares_what_it_offers(position_models, place_model):
    for model in [*position_models.values(), place_model[0]]:
        assert model.capabilities <= set(CAPABILITIES)
        assert model.retrievals[0] == 'lqt' and set(model.retrievals) <= set(METHODS)
        assert ('poses' in model.capabilities) != ('positions' in model.capabilities)
        assert ('products' in model.capabilities) == hasattr(model, 'product')
        assert ('bic' in model.capabilities) == hasattr(model, 'bic')
    with pytest.raises(ValueError, match="serves the retrievals 'lqt', 'model'"):
        position_models['ParametricGMM'].retriever('product-gmr')


@pytest.mark.parametrize('name', sorted(POSITION_MODELS))
def test_every_retrieval_of_a_position_model_is_a_trajectory(position_models, name):
    model = position_models[name]
    A, b = dough_frames(0.62, -0.05, 0.4)
    t = np.linspace(0.0, 8.0, 60)
    start = RobotState([0.5, 0.1, 0.3])
    for method in model.retrievals:
        retriever = model.retriever(method)
        traj = retriever.path(t, A, b, start=start)
        assert isinstance(traj, Trajectory) and len(traj) == 60
        assert traj.positions.shape == (60, 3) and traj.covariances.shape == (60, 3, 3)
        assert traj.orientations is None and traj.velocities.shape == (60, 3)
        np.testing.assert_allclose(traj.positions[0], start.position, atol=1e-12)
        step = model.retriever(method).step(2.0, 0.01, A, b, state=start)
        assert len(step) == 2 and np.allclose(step.t, [2.0, 2.01])
        if method != 'lqt':     # the GMR retrievals step through their own path
            ref = model.retriever(method).path([2.0, 2.01], A, b)
            np.testing.assert_allclose(step.positions, ref.positions)
            np.testing.assert_allclose(step.velocities[0],
                                       (ref.positions[1] - ref.positions[0]) / 0.01)


def test_product_gmr_is_gmr_on_the_published_products(position_models):
    model = position_models['TPGMM']
    A, b = dough_frames(0.7, 0.1, -0.3)
    t = np.linspace(0, 8, 30)
    products = model.retriever('product-gmr').products(A, b)
    mean, cov = products.condition([0], t)
    traj = model.retriever('product-gmr').path(t, A, b, products=products)
    np.testing.assert_array_equal(traj.positions, mean)
    np.testing.assert_array_equal(traj.covariances, cov)
    np.testing.assert_array_equal(model.reproduce(t, A, b)[0], mean)


def test_gmr_product_against_a_straightforward_computation(position_models):
    model = position_models['TPGMM']
    A, b = dough_frames(0.55, -0.12, 0.9)
    t = np.linspace(0, 8, 25)
    traj = model.retriever('gmr-product').path(t, A, b)
    for i, ti in enumerate(t):
        mus, covs = [], []
        for j, mix in enumerate(model.frame_mixtures()):
            mu, cov = mix.condition([0], [ti])
            mus.append(A[j, 1:, 1:] @ mu[0] + b[j, 1:])
            covs.append(A[j, 1:, 1:] @ cov[0] @ A[j, 1:, 1:].T)
        lam = sum(np.linalg.inv(c) for c in covs)
        want = np.linalg.solve(lam, sum(np.linalg.inv(c) @ m for c, m in zip(covs, mus)))
        np.testing.assert_allclose(traj.positions[i], want, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(traj.covariances[i], np.linalg.inv(lam), rtol=1e-8,
                                   atol=1e-14)
    prod = euclidean_product(np.zeros((2, 3)), precision_factor(np.stack([np.eye(3)] * 2)))
    np.testing.assert_allclose(prod.covariance, 0.5 * np.eye(3))


def test_lqt_tracks_the_products_with_the_speed_bound_and_starts_at_the_robot(position_models):
    model = position_models['TPGMM']
    A, b = dough_frames(0.9, 0.35, 1.2)            # far outside the demonstrated doughs
    t = np.linspace(0, 8, 401)
    start = RobotState([0.3, -0.3, 0.5])
    lqt = model.retriever('lqt')
    gmr = lqt.source.path(t, A, b)             # what it tracks (products with frame relevance)
    free = lqt.path(t, A, b, start=start)
    bounded = model.retriever('lqt', max_speed=0.2).path(t, A, b, start=start)
    speed = np.linalg.norm(np.diff(bounded.positions, axis=0), axis=1) / np.diff(t)
    assert speed.max() <= 0.2 * (1 + 1e-6)
    assert np.max(np.linalg.norm(np.diff(free.positions, axis=0), axis=1) / np.diff(t)) > 0.2
    for traj in (free, bounded):
        np.testing.assert_array_equal(traj.positions[0], start.position)
    # Where the products are precise (the rolling), the plan keeps to them.
    rolling = (t > 3.0) & (t < 6.0)
    err = np.linalg.norm(free.positions[rolling] - gmr.positions[rolling], axis=1)
    assert err.max() < 0.02


def test_lqt_step_replans_only_when_the_products_change(position_models):
    model = position_models['TPGMM']
    retriever = model.retriever('lqt', duration=8.0, replan_interval=0.0)
    A, b = dough_frames(0.6, 0.0, 0.0)
    products = retriever.products(A, b)
    assert retriever.planned([0.0]) is None
    first = retriever.step(0.0, 0.005, A, b, state=RobotState([0.4, 0.0, 0.4]),
                           products=products)
    plan = retriever.plan
    retriever.step(1.0, 0.005, A, b, state=RobotState([9.0, 9.0, 9.0]), products=products)
    assert retriever.plan is plan                         # same products: the same plan
    np.testing.assert_array_equal(first.positions[0], [0.4, 0.0, 0.4])
    A2, b2 = dough_frames(0.65, 0.02, 0.1)
    state = RobotState(plan.sample(np.array([2.0])).positions[0])
    moved = retriever.step(2.0, 0.005, A2, b2, state=state, products=retriever.products(A2, b2))
    assert retriever.plan is not plan
    np.testing.assert_allclose(moved.positions[0], state.position)   # no jump on a re-plan


def test_pose_retrievals_give_unit_orientations_and_start_at_the_measured_pose(place_model):
    model, situations = place_model
    A, b = situations[0].frames()
    t = np.linspace(0, 10, 101)
    q0 = quat.exp(np.array([0.1, -0.2, 0.05]))
    start = RobotState([0.35, 0.0, 0.45], orientation=q0)
    for method in model.retrievals:
        traj = model.retriever(method).path(t, A, b, start=start)
        assert traj.positions.shape == (101, 3) and traj.covariances.shape == (101, 6, 6)
        np.testing.assert_allclose(np.linalg.norm(traj.orientations, axis=1), 1.0, atol=1e-12)
        assert quat.angle_between(traj.orientations[0], q0) < 1e-9
        np.testing.assert_allclose(traj.positions[0], start.position, atol=1e-12)
        assert traj.angular_velocities.shape == (101, 3)
    means, covs = model.reproduce(t, A, b)
    gmr = model.retriever('product-gmr').path(t, A, b)
    np.testing.assert_array_equal(gmr.means, means)
    np.testing.assert_array_equal(gmr.covariances, covs)


def test_lqt_orientation_speed_bound(place_model):
    model, situations = place_model
    A, b = situations[1].frames()
    t = np.linspace(0, 10, 201)
    q0 = quat.exp(np.array([0.0, 0.0, 2.5]))            # far from the retrieved start
    traj = model.retriever('lqt', max_angular_speed=0.6).path(
        t, A, b, start=RobotState([0.35, 0.0, 0.45], orientation=q0))
    turn = quat.angle_between(traj.orientations[:-1], traj.orientations[1:]) / np.diff(t)
    assert turn.max() <= 0.6 * 1.02      # the development chart is exact to first order


def test_a_bad_retrieval_option_is_a_value_error(position_models):
    model = position_models['TPGMM']
    for options, match in [({'order': 4}, 'order must be 2'),
                           ({'control_weight': -1.0}, 'control_weight must be'),
                           ({'max_speed': float('nan')}, 'max_speed must be'),
                           ({'source': 'lqt'}, 'source of an LQT'),
                           ({'colour': 'red'}, "unexpected keyword argument 'colour'")]:
        with pytest.raises(ValueError, match=match):
            model.retriever('lqt', **options)
    with pytest.raises(ValueError, match='times t must not decrease'):
        model.retriever('product-gmr').path([1.0, 0.5], *dough_frames(0.6, 0.0, 0.0))


def test_lqt_step_replans_at_most_once_per_interval(position_models):
    model = position_models['TPGMM']
    retriever = model.retriever('lqt', duration=8.0, replan_interval=0.1)
    A, b = dough_frames(0.6, 0.0, 0.0)
    state = RobotState([0.4, 0.0, 0.4])
    retriever.step(0.0, 0.01, A, b, state=state, products=retriever.products(A, b))
    plan = retriever.plan
    A2, b2 = dough_frames(0.62, 0.0, 0.0)
    retriever.step(0.05, 0.01, A2, b2, state=state, products=retriever.products(A2, b2))
    assert retriever.plan is plan                     # new products, but too soon
    retriever.step(0.1, 0.01, A2, b2, state=state, products=retriever.products(A2, b2))
    assert retriever.plan is not plan
    with pytest.raises(ValueError, match='replan_interval'):
        model.retriever('lqt', replan_interval=-1.0)
