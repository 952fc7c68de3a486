"""Gravity compensation and the 6-D Cartesian spring-damper on the real PyBullet model."""
from __future__ import annotations

import numpy as np
import pytest

from wam_sim_bridge.controller import (
    ControllerGains,
    ImpedanceController,
    ImpedanceTarget,
    critical_damping,
)
from wam_sim_bridge.kinematics import pin_down_rotation, rotation_error
from wam_sim_bridge.wam_model import EFFORT_LIMITS, HOME_JOINTS


def run(scene, controller, target, seconds):
    trace = []
    for _ in range(int(round(seconds / scene.time_step))):
        st = scene.robot_state()
        tau = (
            controller.torques(st, target)
            if target is not None
            else controller.gravity_compensation(st)
        )
        scene.step(tau, st.qd)
        trace.append(st.position)
    return np.array(trace), scene.robot_state()


@pytest.mark.sim
@pytest.mark.parametrize('q', [HOME_JOINTS, np.array([0.5, -0.8, 0.4, 1.2, -0.3, 0.6, 0.2]),
                               np.array([-1.0, 1.2, -0.5, 0.4, 0.8, -1.0, 1.0])])
def test_gravity_compensation_holds_still(scene, q):
    scene.reset_robot(q)
    x0 = scene.robot_state().position
    trace, end = run(scene, ImpedanceController(), None, 2.0)
    drift = np.linalg.norm(trace - x0, axis=1).max()
    print(f'gravity compensation drift over 2 s: {drift * 1e3:.2e} mm')
    assert drift < 1e-3
    assert np.abs(end.q - q).max() < 1e-3


@pytest.mark.sim
def test_without_compensation_the_arm_falls(scene):
    # the drift test above can fail: zero torques let the arm sag by far more than 1 mm
    x0 = scene.robot_state().position
    for _ in range(250):
        st = scene.robot_state()
        scene.step(np.zeros(7), st.qd)
    assert np.linalg.norm(scene.robot_state().position - x0) > 0.01


@pytest.mark.sim
@pytest.mark.parametrize('goal, yaw, K', [
    ((0.55, 0.10, 0.20), 0.3, 500 * np.eye(3)),
    ((0.70, -0.20, 0.06), -0.5, np.diag([200.0, 800.0, 400.0])),
    ((0.35, 0.30, 0.50), 1.2, 2000 * np.eye(3)),
])
def test_spring_damper_reaches_the_attractor(scene, goal, yaw, K):
    R = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    K = R @ K @ R.T if not np.allclose(K, K[0, 0] * np.eye(3)) else K  # non-diagonal stiffness too
    target = ImpedanceTarget.pin_down(np.asarray(goal), yaw, K, 40.0)
    trace, end = run(scene, ImpedanceController(), target, 3.0)
    err = np.linalg.norm(end.position - goal)
    print(f'attractor error after 3 s: {err * 1e3:.3f} mm')
    assert err < 0.005
    assert np.degrees(np.arccos(-end.rotation[2, 2])) < 2.0       # pin horizontal
    assert end.rotation == pytest.approx(pin_down_rotation(yaw), abs=0.03)
    # critically damped: no large overshoot beyond the goal along the approach
    start = trace[0]
    d = (goal - start) / np.linalg.norm(goal - start)
    assert ((trace - goal) @ d).max() < 0.02


@pytest.mark.sim
def test_feed_forward_velocity_is_tracked(scene):
    ctrl = ImpedanceController()
    K = 1000 * np.eye(3)
    x0 = scene.robot_state().position
    v = np.array([0.0, 0.1, 0.0])
    errs = []
    for k in range(1000):
        t = k * scene.time_step
        target = ImpedanceTarget.pin_down(x0 + v * t, 0.0, K, 40.0, v)
        st = scene.robot_state()
        scene.step(ctrl.torques(st, target), st.qd)
        if t > 0.5:
            errs.append(np.linalg.norm(st.position - target.position))
    assert max(errs) < 0.003


def test_torques_are_saturated(scene):
    ctrl = ImpedanceController(ControllerGains(max_force=1e6))
    st = scene.robot_state()
    tau = ctrl.torques(st, ImpedanceTarget.pin_down(np.array([0.8, 0.5, 0.05]), 2.0,
                                                    2000 * np.eye(3), 100.0))
    assert np.all(np.abs(tau) <= EFFORT_LIMITS + 1e-12)
    assert np.all(np.isfinite(tau))


def test_force_is_limited_for_a_far_attractor(scene):
    st = scene.robot_state()
    far = ImpedanceTarget(st.position + [0.0, 0.5, 0.0], st.rotation, 2000 * np.eye(3),
                          np.zeros((3, 3)))
    ctrl = ImpedanceController(ControllerGains(max_force=50.0, null_stiffness=0.0))
    tau = ctrl.torques(st, far) - st.bias - ctrl.null_torques(st)
    F = np.linalg.lstsq(st.jacobian[:3].T, tau, rcond=None)[0]
    assert np.linalg.norm(F) == pytest.approx(50.0, rel=0.02)


def test_critical_damping_damps_every_mode_critically(rng):
    for _ in range(20):
        A = rng.normal(size=(3, 3))
        M = A @ A.T + 0.5 * np.eye(3)
        B = rng.normal(size=(3, 3))
        K = B @ B.T * 300 + 10 * np.eye(3)
        D = critical_damping(K, M, 1.0)
        assert D == pytest.approx(D.T)
        # generalised modes: K v = w M v, normalised v^T M v = 1 -> v^T D v = 2 sqrt(w)
        L = np.linalg.cholesky(M)
        Li = np.linalg.inv(L)
        w, U = np.linalg.eigh(Li @ K @ Li.T)
        V = Li.T @ U
        assert V.T @ D @ V == pytest.approx(np.diag(2 * np.sqrt(w)), abs=1e-8 * np.sqrt(w).max())


def tilt(yaw, about_x, about_y):
    """The pin-down orientation at ``yaw`` tilted about the tool's own x and y axes (rad)."""
    cx, sx, cy, sy = np.cos(about_x), np.sin(about_x), np.cos(about_y), np.sin(about_y)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    return pin_down_rotation(yaw) @ Rx @ Ry


@pytest.mark.sim
@pytest.mark.parametrize('about_x, about_y, yaw', [(0.25, 0.0, 0.0), (0.0, -0.3, 0.5),
                                                    (0.2, 0.2, -0.4)])
def test_a_commanded_tilt_is_followed(scene, about_x, about_y, yaw):
    # The first controller kept the pin horizontal: a tilt stayed at 0 deg, only the yaw moved.
    st = scene.robot_state()
    R_goal = tilt(yaw, about_x, about_y)
    target = ImpedanceTarget(st.position.copy(), R_goal, 800 * np.eye(3), 30 * np.eye(3))
    _, end = run(scene, ImpedanceController(), target, 2.5)
    err = np.degrees(np.linalg.norm(rotation_error(end.rotation, R_goal)))
    tilt_deg = np.degrees(np.arccos(np.clip(-end.rotation[2, 2], -1, 1)))
    print(f'tilt {tilt_deg:.2f} deg, orientation error {err:.3f} deg')
    assert err < 0.5
    assert tilt_deg > 10.0
    assert np.linalg.norm(end.position - st.position) < 0.002


@pytest.mark.sim
@pytest.mark.parametrize('axis', [0, 1, 2])
def test_rotational_stiffness_is_applied_as_commanded(scene, axis):
    # The first controller applied its own 40 N m/rad whatever the command.
    st = scene.robot_state()
    Q = np.linalg.qr(np.random.default_rng(5).normal(size=(3, 3)))[0]
    Kr = Q @ np.diag([8.0, 15.0, 25.0]) @ Q.T
    target = ImpedanceTarget(st.position.copy(), st.rotation.copy(), 800 * np.eye(3), Kr)
    ctrl = ImpedanceController()
    torque = 0.5 * Q[:, axis]
    for _ in range(1500):
        s = scene.robot_state()
        scene.step(ctrl.torques(s, target), s.qd, (np.zeros(3), torque))
    end = scene.robot_state()
    deflection = rotation_error(st.rotation, end.rotation)      # base-frame rotation vector
    expected = np.linalg.solve(Kr, torque)
    k_measured = 0.5 / float(Q[:, axis] @ deflection)
    print(f'axis {axis}: {k_measured:.3f} N m/rad measured, {np.diag([8, 15, 25])[axis, axis]} '
          'commanded')
    np.testing.assert_allclose(deflection, expected, rtol=0.03, atol=2e-4)


@pytest.mark.sim
def test_the_null_space_settles_without_moving_the_tool(scene):
    q = HOME_JOINTS.copy()
    for _ in range(50):              # walk 0.25 rad along the self-motion (tool fixed)
        scene.reset_robot(q)
        n = np.linalg.svd(scene.robot_state().jacobian)[2][-1]
        q = q + 0.005 * (n if n[0] > 0 else -n)
    scene.reset_robot(q)
    st = scene.robot_state()
    target = ImpedanceTarget(st.position.copy(), st.rotation.copy(), 200 * np.eye(3),
                             10 * np.eye(3))
    trace, end = run(scene, ImpedanceController(), target, 1.5)
    assert np.abs(end.qd).max() < 0.01                             # at rest
    assert np.linalg.norm(end.q - q) > 0.1                          # the elbow moved back
    assert np.linalg.norm(trace - st.position, axis=1).max() < 0.003


def test_bad_gains_are_refused():
    with pytest.raises(ValueError):
        ControllerGains(orientation_stiffness=-1.0)
    with pytest.raises(ValueError):
        ControllerGains(rest_posture=(0.0,) * 6)
    with pytest.raises(ValueError):
        ControllerGains(effort_limits=(0.0,) * 7)
    with pytest.raises(ValueError):
        ControllerGains(friction=(-0.1,) * 7)
    with pytest.raises(ValueError):
        ControllerGains(max_moment=-1.0)
