"""Fig. 5 metrics: elongation score, RMSE, likelihood after regression, time per step and
penetration."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from tp_gmm_core import TPGMM, metrics
from tp_gmm_core.tasks import PIN_RADIUS, Dough, dough_rolling_demo, per_step_frames

DOUGH = Dough(0.6, -0.1, 0.6)            # minor 0.20 m, major 0.30 m
ROLL_Z = DOUGH.thickness + PIN_RADIUS


def _path(local_xy, z=ROLL_Z, dough=DOUGH):
    """Points given in the dough's (minor, major) coordinates -> robot frame, at height z."""
    local = np.c_[local_xy, np.full(len(local_xy), z - dough.thickness)]
    return local @ dough.rotation.T + dough.position


def test_a_straight_stroke_along_the_minor_axis_scores_its_length():
    u = np.linspace(-0.08, 0.08, 81)
    assert metrics.elongation_score(_path(np.c_[u, np.zeros_like(u)]),
                                    DOUGH) == pytest.approx(0.16)
    # Back and forth counts both ways.
    back = np.r_[u, u[::-1]]
    assert metrics.elongation_score(_path(np.c_[back, np.zeros_like(back)]),
                                    DOUGH) == pytest.approx(0.32)


def test_a_stroke_along_the_major_axis_scores_minus_its_length():
    v = np.linspace(-0.1, 0.1, 81)
    assert metrics.elongation_score(_path(np.c_[np.zeros_like(v), v]),
                                    DOUGH) == pytest.approx(-0.2)
    diag = np.linspace(-0.05, 0.05, 41)
    assert metrics.elongation_score(_path(np.c_[diag, diag]),
                                    DOUGH) == pytest.approx(0.0, abs=1e-12)


def test_only_points_on_the_surface_count():
    u = np.linspace(-0.08, 0.08, 81)
    stroke = np.c_[u, np.zeros_like(u)]
    tol = metrics.SURFACE_TOLERANCE
    assert metrics.elongation_score(_path(stroke, z=ROLL_Z + 1.5 * tol), DOUGH) == 0.0
    assert metrics.elongation_score(_path(stroke, z=ROLL_Z - 1.5 * tol), DOUGH) == 0.0
    assert metrics.elongation_score(_path(stroke, z=ROLL_Z + 0.8 * tol),
                                    DOUGH) == pytest.approx(0.16)
    # A stroke beyond the edge of the ellipse (minor half-axis 0.10 m) counts only over the dough.
    w = np.linspace(0.0, 0.2, 201)
    assert metrics.elongation_score(_path(np.c_[w, np.zeros_like(w)]),
                                    DOUGH) == pytest.approx(0.10, abs=1e-3)
    # Far from the dough: nothing.
    assert metrics.elongation_score(_path(stroke) + [0.5, 0.0, 0.0], DOUGH) == 0.0
    on = metrics.on_dough_surface(_path(np.c_[w, np.zeros_like(w)]), DOUGH)
    assert on[:100].all() and not on[102:].any()


def test_score_is_the_same_in_any_dough_pose_and_can_be_restricted_to_steps():
    u = np.linspace(-0.08, 0.08, 81)
    stroke = np.c_[u, 0.3 * u]
    scores = [metrics.elongation_score(_path(stroke, dough=d), d)
              for d in (DOUGH, Dough(0.4, 0.3, -1.2), Dough(0.9, 0.0, 1.57))]
    np.testing.assert_allclose(scores, 0.16 * 0.7, atol=1e-12)
    first_half = np.arange(81) <= 40
    assert metrics.elongation_score(_path(stroke), DOUGH,
                                    steps=first_half) == pytest.approx(0.08 * 0.7)
    with pytest.raises(ValueError, match='boolean'):
        metrics.elongation_score(_path(stroke), DOUGH, steps=np.ones(80, dtype=bool))


def test_nominal_demonstration_scores_its_four_stroke_amplitudes():
    demo = dough_rolling_demo(DOUGH, rng=np.random.default_rng(0), variability=0.0)
    assert metrics.elongation_score(demo.x, DOUGH) == pytest.approx(4 * 0.75 * DOUGH.minor / 2,
                                                                    abs=0.005)


def test_surface_penetration():
    u = np.linspace(-0.08, 0.08, 11)
    assert metrics.surface_penetration(_path(np.c_[u, 0 * u]),
                                       DOUGH) == pytest.approx(0.0, abs=1e-12)
    below = _path(np.c_[u, 0 * u], z=ROLL_Z - 0.02)
    assert metrics.surface_penetration(below, DOUGH) == pytest.approx(0.02)
    assert metrics.surface_penetration(below + [1.0, 0, 0], DOUGH) == 0.0


def test_rmse():
    a = np.zeros((10, 3))
    b = np.tile([0.03, 0.04, 0.0], (10, 1))
    assert metrics.rmse(a, b) == pytest.approx(0.05)
    with pytest.raises(ValueError, match='same shape'):
        metrics.rmse(a, b[:5])


def test_regression_log_likelihood_matches_scipy():
    rng = np.random.default_rng(0)
    B = rng.normal(size=(6, 3, 3))
    cov = B @ np.swapaxes(B, -1, -2) + 0.01 * np.eye(3)
    mu = rng.normal(size=(6, 3))
    x = rng.normal(size=(6, 3))
    want = [multivariate_normal(mu[i], cov[i]).logpdf(x[i]) for i in range(6)]
    np.testing.assert_allclose(metrics.regression_log_likelihood(x, mu, cov), want, rtol=1e-10)
    origin = metrics.regression_log_likelihood(np.zeros((1, 3)), np.zeros((1, 3)), np.eye(3)[None])
    assert origin[0] == pytest.approx(-1.5 * np.log(2 * np.pi))
    bad = cov.copy()
    bad[0] = -np.eye(3)
    with pytest.raises(ValueError, match='positive definite'):
        metrics.regression_log_likelihood(x, mu, bad)
    with pytest.raises(ValueError, match='shape'):
        metrics.regression_log_likelihood(x, mu[:3], cov)


class _Recording:
    """A real fitted model whose reproduce calls are recorded (to check what is timed)."""

    def __init__(self, model):
        self.model = model
        self.calls = []

    def reproduce(self, t, A, b):
        self.calls.append((np.array(t), np.array(A), np.array(b)))
        return self.model.reproduce(t, A, b)


def test_time_per_step_times_one_reproduce_call_per_step_with_that_steps_frames(dough_data):
    X, A, b, lengths = dough_data
    model = _Recording(TPGMM(6).fit(X, A, b, lengths=lengths))
    t = np.linspace(0, 8, 12)
    Am, bm = per_step_frames([Dough(0.5 + 0.01 * i, 0.0, 0.05 * i) for i in range(12)])
    seconds = metrics.time_per_step(model, t, Am, bm, repeats=2)
    assert np.isfinite(seconds) and seconds > 0
    assert len(model.calls) == 1 + 2 * 12                  # warm-up, then every step twice
    for n, (tt, AA, bb) in enumerate(model.calls[1:13]):
        np.testing.assert_array_equal(tt, t[n:n + 1])
        np.testing.assert_array_equal(AA, Am[n])
        np.testing.assert_array_equal(bb, bm[n])
    with pytest.raises(ValueError, match='one set of frames per step'):
        metrics.time_per_step(model, t[:5], Am, bm)
    with pytest.raises(ValueError, match='repeats'):
        metrics.time_per_step(model, t, Am, bm, repeats=0)


# ------------------------------------------------------------ new situations (issue 10)
def test_start_and_end_errors_are_the_distances_of_the_first_and_last_points():
    path = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [3.0, 4.0, 12.0]])
    assert metrics.start_error(path, [0.3, 0.4, 0.0]) == pytest.approx(0.5)
    assert metrics.end_error(path, [0.0, 0.0, 0.0]) == pytest.approx(13.0)
    with pytest.raises(ValueError, match='start must have shape'):
        metrics.start_error(path, [0.0, 0.0])
    with pytest.raises(ValueError, match='NaN'):
        metrics.end_error(path, [np.nan, 0.0, 0.0])


def test_rolling_offset_is_the_top_view_distance_of_the_strokes_centre_from_the_dough_centre():
    u = np.linspace(-0.08, 0.08, 81)
    centred = _path(np.c_[u, np.zeros_like(u)])
    steps = np.ones(len(u), dtype=bool)
    assert metrics.rolling_offset(centred, DOUGH, steps) == pytest.approx(0.0, abs=1e-12)
    # 3 cm along the minor axis and 4 cm along the major axis, 2 cm too high: 5 cm (height
    # ignored).
    off = _path(np.c_[u + 0.03, np.full_like(u, 0.04)], z=ROLL_Z + 0.02)
    assert metrics.rolling_offset(off, DOUGH, steps) == pytest.approx(0.05)
    # Only the selected steps count: the second half alone is centred at +0.04 on the minor axis.
    half = np.arange(len(u)) > 40
    assert metrics.rolling_offset(centred, DOUGH, half) == pytest.approx(np.mean(u[half]))
    with pytest.raises(ValueError, match='at least one step'):
        metrics.rolling_offset(centred, DOUGH, np.zeros(len(u), dtype=bool))
