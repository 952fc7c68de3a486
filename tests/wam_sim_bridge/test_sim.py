"""The driver core without ROS: modes, command timeout and rejection, teaching, reset."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core.frames import rotation_to_quaternion as matrix_to_quaternion
from tp_gmm_core.tasks import PIN_RADIUS, Dough
from wam_sim_bridge.command import (
    pack_impedance_command,
    pack_impedance_command_v2,
    parse_impedance_command,
)
from wam_sim_bridge.kinematics import pin_down_rotation, rotation_error
from wam_sim_bridge.sim import Mode
from wam_sim_bridge.wam_model import HOME_JOINTS

pytestmark = pytest.mark.sim


def steps(sim, seconds):
    return [sim.step() for _ in range(int(round(seconds / sim.dt)))]


def command(position, yaw=0.0, k=800.0):
    return parse_impedance_command(pack_impedance_command(position,
                                                          matrix_to_quaternion(pin_down_rotation(yaw)),
                                                          k * np.eye(3)))


def rolling_stats(positions, dough):
    pos = np.asarray(positions)
    on = dough.contains_xy(pos) & (np.abs(pos[:, 2] - (dough.thickness + PIN_RADIUS)) < 0.01)
    local = dough.to_local(pos[on])
    return on, local


@pytest.mark.parametrize('dough', [Dough(0.62, 0.05, 0.4), Dough(0.50, -0.15, -0.9, 0.18, 0.28,
                                                                 0.03)])
def test_teaching_rolls_the_dough(make_sim, dough):
    sim = make_sim(dough=dough, teach_seed=4, teach_duration=6.0)
    run = sim.start_teaching()
    assert sim.mode is Mode.TEACH
    out = []
    while not run.event.is_set():
        out.append(sim.step())
    assert run.success, run.message
    assert 'path length' in run.message
    pos = np.array([r.position for r in out])
    on, local = rolling_stats(pos, dough)
    print(f'on the dough {on.mean():.0%} of the time, stroke {np.ptp(local[:, 0]) * 1e3:.0f} mm, '
          f'off-axis {np.abs(local[:, 1]).max() * 1e3:.1f} mm, height '
          f'{local[:, 2].min() * 1e3:.1f}-{local[:, 2].max() * 1e3:.1f} mm')
    assert on.mean() > 0.4
    assert np.ptp(local[:, 0]) > 0.6 * dough.minor           # back and forth along the minor axis
    assert np.abs(local[:, 1]).max() < 0.02                    # little motion along the major axis
    assert local[:,
                 2].min() > PIN_RADIUS - 0.002              # the pin rests on the dough, not in it
    # the robot's own motion, not a replay: it lags the reference by a little, never much
    ref = run.teacher.x[:len(pos)]
    dev = np.linalg.norm(pos - ref[:len(pos)], axis=1)
    assert 0.0005 < dev.max() < 0.03
    # pin across the rolling direction: tool yaw follows the dough (modulo a half turn)
    R = sim.state().rotation
    assert abs(np.sin(np.arctan2(R[1, 0], R[0, 0]) - dough.yaw)) < 0.1
    # afterwards it holds where the demonstration ended
    assert sim.mode is Mode.HOLD
    x_end = sim.state().position
    steps(sim, 1.5)
    x_held = sim.state().position
    assert np.linalg.norm(x_held - x_end) < 0.02
    steps(sim, 0.5)
    assert np.linalg.norm(sim.state().position - x_held) < 0.001


def test_two_demonstrations_differ(make_sim):
    sim = make_sim(teach_duration=3.0, teach_seed=1)
    traces = []
    for _ in range(2):
        sim.reset()
        run = sim.start_teaching()
        trace = []
        while not run.event.is_set():
            trace.append(sim.step().position)
        traces.append(np.array(trace))
    n = min(map(len, traces))
    assert np.abs(traces[0][:n] - traces[1][:n]).max() > 0.005


def test_impedance_mode_tracks_then_holds_on_timeout(make_sim):
    logs = []
    sim = make_sim(command_timeout=0.2)
    sim._log = lambda level, msg: logs.append((level, msg))
    sim.set_mode('impedance')
    goal = np.array([0.55, 0.1, 0.25])
    for _ in range(100):  # 2 s of commands at 50 Hz
        sim.command(command(goal))
        steps(sim, 0.02)
    assert np.linalg.norm(sim.state().position - goal) < 0.005
    x_stop = sim.state().position
    stale = goal + [0.0, 0.0, 0.06]
    sim.command(command(stale, k=100.0))  # one last (soft) command, then silence
    steps(sim, 1.5)
    x = sim.state().position
    # it started towards the stale target, held after 0.2 s and never got there
    assert 0.003 < x[2] - x_stop[2] < 0.04
    assert np.linalg.norm(x - stale) > 0.02
    steps(sim, 0.5)
    assert np.linalg.norm(sim.state().position - x) < 0.001
    assert any('no impedance command for 0.2 s' in m for _, m in logs)
    assert sim.mode is Mode.IMPEDANCE


def test_rejected_command_holds(make_sim):
    sim = make_sim()
    sim.set_mode(Mode.IMPEDANCE)
    goal = np.array([0.5, 0.0, 0.3])
    for _ in range(50):
        sim.command(command(goal))
        steps(sim, 0.02)
    sim.reject('target outside the workspace box')
    x = sim.state().position
    steps(sim, 0.5)
    assert np.linalg.norm(sim.state().position - x) < 0.003
    sim.command(command([0.5, 0.1, 0.3]))       # the next valid command resumes tracking
    for _ in range(50):
        sim.command(command([0.5, 0.1, 0.3]))
        steps(sim, 0.02)
    assert np.linalg.norm(sim.state().position - [0.5, 0.1, 0.3]) < 0.005


def test_commands_in_hold_mode_are_not_applied(make_sim):
    sim = make_sim()
    x = sim.state().position
    for _ in range(25):
        sim.command(command([0.6, 0.2, 0.2]))
        steps(sim, 0.02)
    assert sim.mode is Mode.HOLD
    assert np.linalg.norm(sim.state().position - x) < 0.002


def test_switching_mode_aborts_teaching_and_reset_goes_home(make_sim):
    sim = make_sim(teach_duration=4.0)
    run = sim.start_teaching()
    steps(sim, 1.0)
    sim.set_mode('hold')
    assert run.event.is_set() and not run.success and 'mode switched to hold' in run.message
    run = sim.start_teaching()
    steps(sim, 0.5)
    sim.reset()
    assert run.event.is_set() and not run.success
    assert sim.mode is Mode.HOLD
    assert sim.state().q == pytest.approx(HOME_JOINTS, abs=1e-9)
    steps(sim, 0.5)
    assert sim.state().q == pytest.approx(HOME_JOINTS, abs=2e-3)
    assert sim.pop_mode_changes()[-1] is Mode.HOLD
    with pytest.raises(ValueError, match='unknown mode'):
        sim.set_mode('dance')


def test_gravity_compensation_in_teach_mode_without_teacher(make_sim):
    sim = make_sim()
    sim.set_mode('teach')
    x = sim.state().position
    pos = np.array([r.position for r in steps(sim, 2.0)])
    assert np.linalg.norm(pos - x, axis=1).max() < 0.001


def test_dough_moves_while_running_and_frames_at_camera_rate(make_sim):
    sim = make_sim(camera_rate=15.0)
    out = steps(sim, 1.0)
    assert sum(r.frame_due for r in out) == 15
    sim.set_dough(Dough(0.7, 0.2, 1.0))
    steps(sim, 0.1)
    assert (sim.dough.x, sim.dough.y) == (0.7, 0.2)
    assert sim.render().shape == (480, 640, 3)


def test_step_result_is_consistent(make_sim):
    sim = make_sim()
    r = sim.step()
    assert r.time == 0.0 and sim.time == pytest.approx(sim.dt)
    assert r.q == pytest.approx(HOME_JOINTS, abs=1e-9)
    assert np.linalg.norm(r.quaternion) == pytest.approx(1.0)
    assert r.mode is Mode.HOLD


def command_v2(position, rotation, K=800.0, Kr=30.0, ratio=1.0):
    return parse_impedance_command(pack_impedance_command_v2(
        position, matrix_to_quaternion(rotation), K * np.eye(3), Kr * np.eye(3), None, None,
        ratio))


def test_a_v2_command_tilts_the_pin_and_v1_keeps_it_horizontal(make_sim):
    sim = make_sim()
    sim.set_mode(Mode.IMPEDANCE)
    goal = np.array([0.50, 0.05, 0.25])
    c, s = np.cos(0.3), np.sin(0.3)
    tilted = pin_down_rotation(0.2) @ np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    for _ in range(int(2.0 / sim.dt)):
        sim.command(command_v2(goal, tilted))
        sim.step()
    st = sim.state()
    err = np.degrees(np.linalg.norm(rotation_error(st.rotation, tilted)))
    assert err < 0.5, err
    assert np.linalg.norm(st.position - goal) < 0.003
    # the same quaternion in the first layout: only its yaw, the pin horizontal again
    for _ in range(int(2.0 / sim.dt)):
        sim.command(parse_impedance_command(pack_impedance_command(
            goal, matrix_to_quaternion(tilted), 800 * np.eye(3))))
        sim.step()
    st = sim.state()
    assert np.degrees(np.arccos(-st.rotation[2, 2])) < 1.0


def test_the_applied_stiffness_follows_a_jump_at_the_bounded_rate(make_sim):
    sim = make_sim(max_stiffness_rate=5000.0, max_rotational_stiffness_rate=200.0)
    sim.set_mode(Mode.IMPEDANCE)
    goal = sim.state().position
    R = sim.state().rotation
    for _ in range(20):
        sim.command(command_v2(goal, R, K=200.0, Kr=10.0))
        sim.step()
    K0, Kr0 = sim.applied_stiffness
    assert K0 == pytest.approx(200 * np.eye(3)) and Kr0 == pytest.approx(10 * np.eye(3))
    applied = []
    for _ in range(int(0.5 / sim.dt)):
        sim.command(command_v2(goal, R, K=1800.0, Kr=50.0))
        sim.step()
        applied.append(sim.applied_stiffness)
    K_steps = np.diff([a[0][0, 0] for a in applied])
    Kr_steps = np.diff([a[1][0, 0] for a in applied])
    assert K_steps.max() <= 5000.0 * sim.dt + 1e-9 and Kr_steps.max() <= 200.0 * sim.dt + 1e-9
    assert applied[10][0][0, 0] < 400.0                      # not at once
    assert applied[-1][0] == pytest.approx(1800 * np.eye(3))  # but all of it in the end
    assert applied[-1][1] == pytest.approx(50 * np.eye(3))
