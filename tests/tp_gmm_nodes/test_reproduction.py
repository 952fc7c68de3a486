"""Reproduction logic without ROS: frames, stiffness policy, movement time, message layouts,
the control tick, the retrievals the reproducer serves and how a movement starts."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tp_gmm_core import TPGMM
from tp_gmm_core.frames import quaternion_to_rotation, rotation_to_quaternion, yaw_rotation
from tp_gmm_core.retrieval import GMR_METHODS, Retriever, Trajectory
from tp_gmm_core.tasks import Dough, dataset_from_demos, dough_rolling_demo
from tp_gmm_nodes.reproduction import (
    ImpedancePolicy,
    Movement,
    ReproducerConfig,
    TaskFrames,
    check_model,
    model_duration,
    tool_orientation,
)
from tp_gmm_runtime.messages import (
    decode_impedance,
    decode_products,
    encode_impedance,
    encode_products,
    mixture_markers,
    path_message,
)


def _q(yaw):
    return rotation_to_quaternion(yaw_rotation(yaw))


def test_task_frames_follow_the_dough_and_ignore_jitter():
    frames = TaskFrames(position_threshold=0.001, angle_threshold=math.radians(0.5))
    assert not frames.ready
    assert frames.update([0.6, 0.1, 0.02], _q(0.3))
    np.testing.assert_allclose(frames.A[0], np.eye(4))
    np.testing.assert_allclose(frames.A[1, 1:, 1:], yaw_rotation(0.3), atol=1e-12)
    np.testing.assert_allclose(frames.b[1], [0, 0.6, 0.1, 0.02])
    assert not frames.update([0.6003, 0.1, 0.02], _q(0.3 + math.radians(0.2)))   # jitter
    assert frames.updates == 1
    assert frames.update([0.603, 0.1, 0.02], _q(0.3))                               # moved 3 mm
    assert frames.update([0.603, 0.1, 0.02],
                         _q(0.32))                              # turned 1.1 deg
    assert frames.updates == 3


@pytest.mark.parametrize('position, quaternion, match', [
    ([np.nan, 0, 0], [0, 0, 0, 1], 'finite'),
    ([0.5, 0, 0], [0, 0, 0, 2], 'not unit length'),
    ([0.5, 0, 0], [0, 0, np.nan, 1], 'NaN'),
    ([5.0, 0, 0], [0, 0, 0, 1], 'outside the workspace'),
])
def test_bad_dough_poses_are_rejected_and_the_last_frames_kept(position, quaternion, match):
    frames = TaskFrames()
    frames.update([0.6, 0.1, 0.02], _q(0.3))
    A, b = frames.A.copy(), frames.b.copy()
    with pytest.raises(ValueError, match=match):
        frames.update(position, quaternion)
    np.testing.assert_array_equal(frames.A, A)
    np.testing.assert_array_equal(frames.b, b)


def test_stiffness_is_the_clipped_scaled_precision():
    policy = ImpedancePolicy(stiffness_scale=0.01, stiffness_min=100, stiffness_max=2000)
    R = yaw_rotation(0.4)
    cov = R @ np.diag([(0.003) ** 2, (0.03) ** 2, (0.0005) ** 2]) @ R.T
    K = policy.stiffness(cov)
    eig, vec = np.linalg.eigh(K)
    np.testing.assert_allclose(sorted(eig), [100.0, 0.01 / 0.003 ** 2, 2000.0], rtol=1e-9)
    # principal directions kept: the stiffest axis is the least variable one (z)
    assert abs(vec[:, np.argmax(eig)] @ [0, 0, 1]) > 0.999
    np.testing.assert_array_equal(K, K.T)
    with pytest.raises(ValueError, match='positive definite'):
        policy.stiffness(-np.eye(3))
    with pytest.raises(ValueError, match='finite'):
        policy.stiffness(np.full((3, 3), np.nan))


def test_movement_time_pauses_while_the_driver_is_silent():
    mv = Movement(2.0)
    assert mv.advance(10.0, driver_alive=True) == 0.0
    assert mv.advance(10.5, driver_alive=True) == pytest.approx(0.5)
    assert mv.advance(11.5,
                      driver_alive=False) == pytest.approx(0.5)   # silent second: no progress
    assert mv.advance(11.7, driver_alive=True) == pytest.approx(0.7)
    assert not mv.done
    assert mv.advance(20.0, driver_alive=True) == 2.0 and mv.done
    with pytest.raises(ValueError):
        Movement(0.0)


def test_model_checks_and_duration():
    rng = np.random.default_rng(0)
    demos = [dough_rolling_demo(Dough(0.6, y, yaw), rng=rng, duration=6.0, rate=10) for y, yaw in
             [(-0.1, 0.2), (0.1, -0.4), (0.0, 0.9)]]
    X, A, b, lengths = dataset_from_demos(demos)
    model = TPGMM(5).fit(X, A, b, lengths=lengths)
    check_model(model)
    assert 5.0 < model_duration(model) < 7.5
    model.training_metadata_ = {'t_max': 6.0}
    assert model_duration(model) == 6.0
    with pytest.raises(ValueError, match='not a fitted'):
        check_model(TPGMM(3))
    one_frame = TPGMM(3).fit(X, A[:, :1], b[:, :1])
    with pytest.raises(ValueError, match='P = 1'):
        check_model(one_frame)


def test_tool_orientation_points_down_with_the_pin_along_the_major_axis():
    R_dough = yaw_rotation(0.7)
    R_tool = quaternion_to_rotation(tool_orientation(R_dough))
    np.testing.assert_allclose(R_tool[:, 2], [0, 0, -1], atol=1e-12)       # tool z down
    np.testing.assert_allclose(abs(R_tool[:, 1] @ R_dough[:, 1]), 1.0, atol=1e-12)   # pin axis


def test_products_and_impedance_layouts_round_trip(rng):
    k, d = 3, 4
    w = rng.dirichlet(np.ones(k))
    mu = rng.standard_normal((k, d))
    cov = np.stack([np.eye(d) * (i + 1) for i in range(k)])
    msg = encode_products(w, mu, cov, frames_stamp=12.5, frames_seq=7, n_frames=2)
    assert msg.layout.data_offset == 6 and [dm.size for dm in msg.layout.dim] == [3, 21]
    back = decode_products(msg)
    np.testing.assert_allclose(back.weights, w)
    np.testing.assert_allclose(back.means, mu)
    np.testing.assert_allclose(back.covariances, cov)
    assert back.frames_stamp == 12.5 and back.frames_seq == 7
    assert (back.n_frames, back.kind) == (2, 'position')

    K = np.diag([500.0, 600.0, 700.0])
    cmd = encode_impedance([0.5, 0, 0.1], [0, 0, 0, 1], K, [0.1, 0, 0])
    assert cmd.layout.dim[0].label == 'impedance_v1' and len(cmd.data) == 19
    back = decode_impedance(cmd)
    np.testing.assert_allclose(back.stiffness, K)
    np.testing.assert_allclose(back.position, [0.5, 0, 0.1])
    with pytest.raises(ValueError, match='NaN'):
        encode_impedance([np.nan, 0, 0], [0, 0, 0, 1], K)


def test_markers_and_path(rng):
    mu = rng.standard_normal((4, 4))
    cov = np.stack([np.diag([1.0, 0.01, 0.04, 0.0001])] * 4)
    markers = mixture_markers(np.full(4, 0.25), mu, cov, frame_id='wam_base')
    assert len(markers.markers) == 5 and markers.markers[0].action == markers.markers[0].DELETEALL
    m = markers.markers[1]
    assert sorted([m.scale.x, m.scale.y, m.scale.z]) == pytest.approx([0.04, 0.4, 0.8])
    path = path_message(rng.standard_normal((10, 3)), [0, 0, 0, 1], frame_id='wam_base')
    assert len(path.poses) == 10 and path.header.frame_id == 'wam_base'


def test_safe_attractor_limits_speed_and_keeps_the_pin_out_of_the_dough():
    from tp_gmm_nodes.reproduction import safe_attractor
    # Within the speed bound and above the floor: unchanged.
    x, v, clamped = safe_attractor([0.5, 0, 0.1], [0.1, 0, 0], [0.499, 0, 0.1], dt=0.01,
                                   max_speed=0.5, z_floor=0.045)
    np.testing.assert_allclose(x, [0.5, 0, 0.1]) and np.testing.assert_allclose(v, [0.1, 0, 0])
    assert not clamped
    # A 10 cm jump in one 10 ms tick is cut to 5 mm (0.5 m/s).
    x, v, _ = safe_attractor([0.6, 0, 0.1], [0, 0, 0], [0.5, 0, 0.1], dt=0.01, max_speed=0.5,
                             z_floor=0.045)
    np.testing.assert_allclose(x, [0.505, 0, 0.1])
    np.testing.assert_allclose(v, [0.5, 0, 0])
    # Below the rolling height: held at the floor, no downward feed-forward.
    x, v, clamped = safe_attractor([0.5, 0, 0.0], [0, 0, -0.2], None, dt=0.01, max_speed=0.5,
                                   z_floor=0.045)
    assert clamped and x[2] == 0.045 and v[2] == 0.0


def test_reproducer_config_file_lists_the_code_defaults():
    from pathlib import Path

    import yaml

    from tp_gmm_nodes.reproduction import ReproducerConfig
    path = Path(__file__).resolve().parents[2] / 'ros_ws/src/tp_gmm_nodes/config/reproducer.yaml'
    values = yaml.safe_load(path.read_text())['reproducer']['ros__parameters']
    assert values == ReproducerConfig().as_mapping()


def test_a_late_tick_does_not_make_the_movement_jump_ahead():
    mv = Movement(8.0, max_step=0.05)
    mv.advance(0.0, driver_alive=True)
    mv.advance(0.01, driver_alive=True)
    assert mv.advance(3.0, driver_alive=True) == pytest.approx(0.06)   # frozen for 3 s: +0.05 only


@pytest.mark.parametrize('change, match', [
    ({'control_rate': 0.0}, 'control_rate must be a positive'),
    ({'stiffness_min': 3000.0}, 'must not exceed stiffness_max'),
    ({'use_clock': 'sundial'}, "use_clock must be 'ros' or 'wall'"),
    ({'path_steps': 1}, 'path_steps'),
    ({'max_penetration': -0.1}, 'max_penetration'),
])
def test_reproducer_refuses_parameters_it_cannot_run_with(change, match):
    from tp_gmm_nodes.reproduction import ReproducerConfig
    with pytest.raises(ValueError, match=match):
        ReproducerConfig(**change)


@pytest.mark.ros
def test_reproducer_process_exits_2_with_the_reason_on_a_bad_parameter(ros_env):
    import subprocess
    import sys
    res = subprocess.run([sys.executable, '-m', 'tp_gmm_nodes.reproducer', '--ros-args', '-p',
                          'control_rate:=-5.0'],
                         capture_output=True, text=True, timeout=60, env=ros_env)
    assert res.returncode == 2
    assert 'invalid parameters: control_rate must be a positive number' in res.stdout + res.stderr


# ---------------------------------------------------------------- the control tick, without DDS
class _Line(Retriever):
    """Stands for a retrieval in the tick-logic tests: a straight path, positions
    ``start + velocity * t``, an isotropic covariance; no products, no plan."""

    method = 'line'

    def __init__(self, start, velocity, sd=0.003):      # no model to check
        self.model = object()        # frame_products keeps the products by model
        self.start, self.velocity, self.sd = np.asarray(start), np.asarray(velocity), sd

    def products(self, A, b, *, validate=True):
        return None

    def path(self, t, A, b, *, start=None, products=None):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return Trajectory.from_samples(t, self.start + np.outer(t, self.velocity),
                                       np.broadcast_to(np.eye(3) * self.sd ** 2, (len(t), 3, 3)))


def _config(**options):
    from tp_gmm_nodes.reproduction import ReproducerConfig
    return ReproducerConfig(**{'control_rate': 100.0, 'max_attractor_speed': 0.5,
                               'stiffness_min': 300.0, **options})


def _controller(retrieval=None, plan=None, duration=2.0, **options):
    from tp_gmm_nodes.reproduction import MovementController
    retrieval = retrieval if retrieval is not None else _Line([0.5, 0.0, 0.2], [0, 0, 0])
    return MovementController(_config(**options), duration, 10.0, retrieval, plan)


def _frames(x=0.6, y=0.0, yaw=0.0):
    frames = TaskFrames()
    frames.update([x, y, 0.02], _q(yaw))
    return frames


def _tick(ctl, now, frames, last_tool_pose=None, last_dough_pose=None):
    dough = now if last_dough_pose is None else last_dough_pose
    return ctl.tick(now, frames=frames,
                    last_tool_pose=now if last_tool_pose is None else last_tool_pose,
                    last_frame_poses={'dough': dough})


def test_tick_pauses_while_the_driver_is_silent_and_resumes_where_it_stopped():
    ctl, frames = _controller(_Line([0.5, 0.0, 0.2], [0.01, 0.0, 0.0]), driver_timeout=0.3), \
        _frames()
    first = _tick(ctl, 10.01, frames)
    assert ctl.movement.elapsed == 0.0                                  # the first command: t = 0
    np.testing.assert_allclose(first.command.position, [0.5, 0.0, 0.2])
    tick = _tick(ctl, 10.11, frames, 10.1, 10.1)
    assert tick.command is not None and not tick.events
    assert ctl.movement.elapsed == pytest.approx(0.1)
    silent = _tick(ctl, 11.0, frames, 10.6, 10.9)
    assert silent.command is None and silent.finished is None
    assert [(e.level, e.status) for e in silent.events] == [('error',
                                                             'paused: robot driver silent')]
    again = _tick(ctl, 11.5, frames, 10.6, 11.4)
    assert again.command is None and not again.events                  # reported once
    back = _tick(ctl, 11.51, frames, 11.5, 11.5)
    assert back.command is not None and [e.status for e in back.events] == ['moving']
    # + 10 ms since the last tick, not the silent second
    assert ctl.movement.elapsed == pytest.approx(0.11)


def test_tick_holds_the_attractor_above_the_rolling_height():
    ctl = _controller(_Line([0.6, 0.0, 0.0], [0.0, 0.0, -0.05]), pin_radius=0.03,
                      max_penetration=0.005)                            # into the worktop
    frames = _frames()
    tick = _tick(ctl, 10.01, frames, 10.0, 10.0)
    assert tick.command.position[2] == pytest.approx(0.02 + 0.03 - 0.005)
    assert tick.command.velocity[2] >= 0.0
    assert [e.level for e in tick.events] == ['warning']
    assert 'rolling height' in tick.events[0].text
    tick = _tick(ctl, 10.02, frames, 10.0, 10.0)
    assert tick.command.position[2] == pytest.approx(0.045) and not tick.events   # warned once


def test_tick_bounds_the_attractor_speed_over_the_real_time_since_the_last_command():
    ctl, frames = _controller(max_attractor_speed=0.5), _frames()
    first = _tick(ctl, 10.01, frames)
    np.testing.assert_allclose(first.command.position, [0.5, 0.0, 0.2])  # no start: as retrieved
    ctl.retrieval = _Line([0.7, 0.0, 0.2], [0, 0, 0])                    # far away at once
    step = _tick(ctl, 10.02, frames)
    np.testing.assert_allclose(step.command.position, [0.505, 0.0, 0.2])    # 0.5 m/s over 10 ms
    late = _tick(ctl, 10.22, frames)
    np.testing.assert_allclose(late.command.position, [0.555, 0.0, 0.2])    # at most 10 periods
    early = _tick(ctl, 10.222, frames)                                      # 2 ms after: 1 mm
    np.testing.assert_allclose(early.command.position, [0.556, 0.0, 0.2])
    assert ctl.peak_speed == pytest.approx(0.5)
    assert ctl.speed_clips == 0                # a GMR retrieval is clipped by design: not counted


def test_tick_ends_the_movement_done_or_on_an_error():
    ctl, frames = _controller(), _frames()
    _tick(ctl, 10.01, frames)
    end = _tick(ctl, 12.5, frames)
    assert end.finished is None  # a late tick: +10 periods only
    t = 12.5
    while end.finished is None:
        t += 0.1
        end = _tick(ctl, t, frames)
    assert end.finished == 'done' and end.command is not None
    assert 'movement done (2.00 s; fastest attractor step 0.000 m/s)' == end.events[-1].text

    class Broken(_Line):
        def path(self, t, A, b, *, start=None, products=None):
            t = np.atleast_1d(np.asarray(t, dtype=float))
            return Trajectory.from_samples(t, np.zeros((len(t), 3)),
                                           np.full((len(t), 3, 3), np.nan))

    broken = _tick(_controller(Broken([0, 0, 0], [0, 0, 0])), 10.01, frames)
    assert broken.command is None and broken.finished.startswith('error: ')
    assert 'not finite' in broken.finished


def test_a_silent_dough_is_reported_once_and_again_when_it_is_back():
    ctl, frames = _controller(frame_timeout=1.0), _frames()
    tick = _tick(ctl, 12.0, frames, last_dough_pose=10.5)
    assert [e.level for e in tick.events] == ['warning']
    assert 'no dough pose for 1.0 s' in tick.events[0].text
    assert not _tick(ctl, 12.01, frames, last_dough_pose=10.5).events
    back = _tick(ctl, 12.02, frames, last_dough_pose=12.015)
    assert [e.text for e in back.events] == ['dough frames are updated again']


# ------------------------------------------------- retrievals, their step, the start
@pytest.fixture(scope='module')
def dough_model():
    rng = np.random.default_rng(4)
    demos = [dough_rolling_demo(Dough(0.6, y, yaw), rng=rng, duration=4.0, rate=20)
             for y, yaw in [(-0.1, 0.2), (0.1, -0.4), (0.0, 0.9), (0.05, 0.0)]]
    X, A, b, lengths = dataset_from_demos(demos)
    return TPGMM(5).fit(X, A, b, lengths=lengths)


def _first(retriever, frames):
    """The retrieved first position (3,) of ``retriever``'s GMR for ``frames`` (TaskFrames)."""
    return retriever.reference.path([0.0], frames.A, frames.b).positions[0]


@pytest.mark.parametrize('method', GMR_METHODS)
def test_a_gmr_retrieval_serves_its_method_and_its_step_equals_reproduce(dough_model, method):
    from tp_gmm_nodes.reproduction import frame_products, make_retriever
    retriever, frames = make_retriever(dough_model, _config(retrieval=method)), \
        _frames(0.75, 0.25, 1.1)
    assert retriever.method == method and not retriever.plans
    assert retriever.reference is retriever and method in retriever.description
    t = np.linspace(0.0, 4.0, 41)
    path = retriever.path(t, frames.A, frames.b,
                          products=frame_products(retriever, frames.current))
    ref_means, ref_covs = dough_model.reproduce(t, frames.A, frames.b, order=method)
    np.testing.assert_allclose(path.positions, ref_means, atol=1e-12)
    np.testing.assert_allclose(path.covariances, ref_covs, atol=1e-15)
    assert path.orientations is None                           # a position-only model
    other = next(m for m in GMR_METHODS if m != method)
    assert np.abs(path.positions - dough_model.reproduce(t, frames.A, frames.b,
                                                         order=other)[0]).max() \
        > 1e-4                                 # the two retrievals differ: the parameter matters
    h = 0.005
    for t0 in (0.3, 0.305, 2.0):               # frames fixed, then moved (new products)
        step = retriever.step(t0, h, frames.A, frames.b, state=None,
                              products=frame_products(retriever, frames.current))
        ref, ref_cov = dough_model.reproduce(np.array([t0, t0 + h]), frames.A, frames.b,
                                             order=method)
        np.testing.assert_allclose(step.positions, ref, atol=1e-12)
        np.testing.assert_allclose(step.velocities[0], (ref[1] - ref[0]) / h, atol=1e-9)
        np.testing.assert_allclose(step.position_covariances[0], ref_cov[0], atol=1e-15)
        frames.update([0.55, -0.2, 0.02], _q(-0.6 + t0))


def test_lqt_is_served_by_default_with_the_parameters_bounds(dough_model):
    from tp_gmm_nodes.reproduction import PLAN_SPEED_FRACTION, make_retriever
    assert ReproducerConfig().retrieval == 'lqt' == dough_model.retrievals[0]
    default = make_retriever(dough_model, ReproducerConfig())
    # The plan keeps below the bound the control loop enforces: a tick timed by the clock a
    # little earlier than the plan's knots must not clip it (a loaded CI run clipped once).
    assert default.plans and default.max_speed == pytest.approx(
        PLAN_SPEED_FRACTION * ReproducerConfig().max_attractor_speed) and PLAN_SPEED_FRACTION < 1
    assert default.reference.method == 'product-gmr'        # it tracks the published products
    assert default.duration == dough_model.movement_duration
    retriever = make_retriever(dough_model, _config(lqt_order=3, lqt_control_weight=500.0,
                                                    lqt_rate=40.0, max_attractor_speed=0.3,
                                                    max_angular_speed=2.0), duration=3.5)
    assert (retriever.order, retriever.control_weight, retriever.rate, retriever.max_speed,
            retriever.max_angular_speed, retriever.duration) == (
                3, 500.0, 40.0, pytest.approx(0.3 * PLAN_SPEED_FRACTION),
                pytest.approx(2.0 * PLAN_SPEED_FRACTION), 3.5)


def test_baselines_are_served_with_lqt_or_their_own_retrieval(rng):
    from tp_gmm_core import MultiStreamGMR
    from tp_gmm_nodes.reproduction import frame_products, make_retriever
    demos = [dough_rolling_demo(Dough(0.6, y, yaw), rng=rng, duration=4.0, rate=10)
             for y, yaw in [(-0.1, 0.2), (0.1, -0.4), (0.0, 0.9)]]
    X, A, b, lengths = dataset_from_demos(demos)
    model = MultiStreamGMR(3).fit(X, A, b, lengths=lengths)
    check_model(model)                                               # 'lqt', the default
    with pytest.raises(ValueError, match="retrieval is 'product-gmr' but a MultiStreamGMR "
                                         'serves lqt, model: set retrieval'):
        check_model(model, _config(retrieval='product-gmr'))
    own, frames = make_retriever(model, _config(retrieval='model')), _frames()
    t = np.linspace(0.0, 4.0, 9)
    np.testing.assert_allclose(own.path(t, frames.A, frames.b).positions,
                               model.reproduce(t, frames.A, frames.b)[0], atol=1e-12)
    step = own.step(1.0, 0.01, frames.A, frames.b)
    np.testing.assert_allclose(step.positions, model.reproduce([1.0, 1.01], frames.A,
                                                               frames.b)[0], atol=1e-12)
    # With 'lqt' it has no products to publish, and still re-plans when the dough moves.
    lqt = make_retriever(model, _config(control_rate=200.0), duration=4.0)
    assert lqt.reference.method == 'model' and frame_products(lqt, frames.current) is None
    ctl = _controller(lqt, duration=4.0, control_rate=200.0)
    _run(ctl, frames, 0.5)
    before = lqt.plan
    assert before is not None and frames.update([0.7, 0.2, 0.02], _q(1.0))
    _tick(ctl, 10.505, frames)
    assert lqt.plan is not before and lqt.plan.t[0] == pytest.approx(ctl.movement.elapsed)


def _run(ctl, frames, until, dt=0.005, t0=10.0, moves=None):
    """Ticks every ``dt`` from ``t0``, the dough moved by ``moves`` ({clock time: (x, y,
    yaw)}) just before the tick at that time; returns the times and the commands."""
    times, commands = [], []
    now = t0
    pending = dict(moves or {})
    while True:
        now += dt
        for at in [at for at in pending if at <= now + 1e-9]:
            x, y, yaw = pending.pop(at)
            frames.update([x, y, 0.02], _q(yaw))
        tick = _tick(ctl, now, frames)
        times.append(now)
        commands.append(tick.command)
        if tick.finished or now - t0 >= until:
            return np.array(times), commands


def _steps(start, commands, times, t0=10.0):
    """Length (m) of each commanded step from ``start`` on, and the clock time of each."""
    positions = np.array([c.position for c in commands])
    return (np.linalg.norm(np.diff(np.vstack([start, positions]), axis=0), axis=1),
            np.diff(np.concatenate([[t0], times])))


@pytest.mark.parametrize('method', GMR_METHODS)
def test_a_movement_starts_at_the_measured_position_without_a_step_above_the_bound(dough_model,
                                                                                  method):
    from tp_gmm_nodes.reproduction import make_retriever, plan_start
    frames = _frames(0.8, 0.3, 1.3)                           # outside the demonstrated area
    config = _config(control_rate=200.0, max_attractor_speed=0.5, retrieval=method)
    retrieval = make_retriever(dough_model, config)
    robot = _first(retrieval, frames) + np.array([0.12, -0.09, 0.10])         # 18 cm away
    plan = plan_start(retrieval, frames.current, robot, config, 4.0)
    assert plan.distance == pytest.approx(np.linalg.norm([0.12, -0.09, 0.10]))
    assert 'robot 0.180 m from the retrieved start, blended out over' in plan.summary()
    ctl = _controller(retrieval, plan, duration=4.0, control_rate=200.0, max_attractor_speed=0.5)
    times, commands = _run(ctl, frames, 5.0)
    positions = np.array([c.position for c in commands])
    assert np.linalg.norm(positions[0] - robot) < 1e-3       # the first command: where it is
    steps, dts = _steps(robot, commands, times)
    assert np.all(steps <= 0.5 * dts + 1e-12)                  # no step above the bound
    assert 0.0 < ctl.peak_speed <= 0.5 + 1e-9
    end = retrieval.path([4.0], frames.A, frames.b).positions
    # It ends where the learned motion ends (a few mm behind where the bound slowed it down).
    assert np.linalg.norm(positions[-1] - end[0]) < 0.01


@pytest.mark.parametrize('method', GMR_METHODS)
def test_the_command_is_the_learned_motion_plus_the_blend(dough_model, method):
    from tp_gmm_nodes.reproduction import make_retriever, plan_start
    frames = _frames(0.7, -0.2, -0.8)
    bounds = {'max_attractor_speed': 100.0, 'floor_frame': ''}     # never binding
    config = _config(control_rate=200.0, retrieval=method, **bounds)
    retrieval = make_retriever(dough_model, config)
    robot = _first(retrieval, frames) + np.array([0.05, 0.03, 0.04])
    plan = plan_start(retrieval, frames.current, robot, config, 4.0)
    assert plan.blend.duration == config.start_blend_duration and not plan.events
    ctl = _controller(retrieval, plan, duration=4.0, control_rate=200.0, **bounds)
    times, commands = _run(ctl, frames, 2.0)
    t = times - times[0]                           # movement time: 0 at the first tick
    h = 0.005
    mu, _ = dough_model.reproduce(t, frames.A, frames.b, order=method)
    ahead, _ = dough_model.reproduce(t + h, frames.A, frames.b, order=method)
    correction, correction_velocity = plan.blend.at(t)
    np.testing.assert_allclose([c.position for c in commands], mu + correction, atol=1e-9)
    np.testing.assert_allclose([c.velocity for c in commands],
                               (ahead - mu) / h + correction_velocity, atol=1e-6)
    after = t > plan.blend.duration
    assert after.any() and np.allclose(np.array([c.position for c in commands])[after],
                                       mu[after], atol=1e-12)
    # The planned path is the same attractor path (what /tp_gmm/path shows while moving).
    np.testing.assert_allclose(ctl.planned_path(t, frames.current), mu + correction, atol=1e-9)
    # Given the positions it would retrieve (the visualisation has them), it adds the blend
    # only: the same path without a second GMR over it.
    retrieved = retrieval.path(t, frames.A, frames.b).positions
    np.testing.assert_array_equal(ctl.planned_path(t, frames.current, retrieved=retrieved),
                                  ctl.planned_path(t, frames.current))


@pytest.mark.parametrize('method', GMR_METHODS)
def test_a_moved_dough_changes_the_learned_motion_but_not_the_start_offset(dough_model, method):
    from tp_gmm_nodes.reproduction import make_retriever, plan_start
    frames = _frames(0.6, 0.0, 0.0)
    config = _config(max_attractor_speed=100.0, retrieval=method)
    retrieval = make_retriever(dough_model, config)
    robot = _first(retrieval, frames) + np.array([0.0, 0.06, 0.05])
    plan = plan_start(retrieval, frames.current, robot, config, 4.0)
    ctl = _controller(retrieval, plan, duration=4.0, max_attractor_speed=100.0)
    before = _tick(ctl, 10.3, frames)
    assert frames.update([0.7, 0.2, 0.02], _q(1.0))                       # the dough moved
    after = _tick(ctl, 10.31, frames)
    t = ctl.movement.elapsed
    mu, _ = dough_model.reproduce(np.array([t]), frames.A, frames.b, order=method)
    np.testing.assert_allclose(after.command.position, mu[0] + plan.blend.at(t)[0][0], atol=1e-9)
    assert np.linalg.norm(after.command.position - before.command.position) > 0.05
    np.testing.assert_allclose(after.command.quaternion, tool_orientation(yaw_rotation(1.0)))


@pytest.mark.parametrize('method', GMR_METHODS)
def test_the_start_blend_is_lengthened_for_a_big_offset_and_can_be_switched_off(dough_model,
                                                                               method):
    from tp_gmm_nodes.reproduction import make_retriever, plan_start
    frames = _frames()
    retrieval = make_retriever(dough_model, _config(retrieval=method))
    robot = _first(retrieval, frames) + np.array([0.0, 0.5, 0.0])              # 0.5 m away
    plan = plan_start(retrieval, frames.current, robot, _config(max_attractor_speed=0.5), 4.0)
    # 1.875 x 0.5 m / (0.5 / 2 m/s) = 3.75 s instead of the default 1.5 s
    assert plan.blend.duration == pytest.approx(3.75)
    assert plan.blend.peak_speed == pytest.approx(0.25)
    assert [e.level for e in plan.events] == ['info']
    assert 'start blend lengthened from 1.50 s to 3.75 s' in plan.events[0].text
    short = plan_start(retrieval, frames.current, robot, _config(max_attractor_speed=0.5), 3.0)
    assert 'outlasts the 3.00 s movement' in short.events[-1].text
    off = plan_start(retrieval, frames.current, robot, _config(start_blend_duration=0.0), 4.0)
    assert off.blend is None and off.summary() == ('robot 0.500 m from the retrieved start, '
                                                   'no start blend')
    with pytest.raises(ValueError, match='not 3 finite numbers'):
        plan_start(retrieval, frames.current, [np.nan, 0, 0], _config(), 4.0)
    unknown = plan_start(retrieval, frames.current, None, _config(), 4.0)
    assert unknown.blend is None and 'unknown' in unknown.summary()


# --------------------------------------------------------- 'lqt': planned from the robot
def _lqt_reference(model, config, duration):
    """An independent 'lqt' retriever of ``model`` with the node's options (not the
    controller's: its plans are the expected commands)."""
    return model.retriever('lqt', **config.retriever_options('lqt', duration))


def test_lqt_starts_exactly_at_the_measured_position_and_its_plan_is_never_clipped(dough_model):
    from tp_gmm_core.retrieval import RobotState
    from tp_gmm_nodes.reproduction import make_retriever, plan_start
    frames = _frames(0.8, 0.3, 1.3)                           # outside the demonstrated area
    config = _config(control_rate=200.0, max_attractor_speed=0.5)
    retrieval = make_retriever(dough_model, config, duration=4.0)
    robot = _first(retrieval, frames) + np.array([0.12, -0.09, 0.10])         # 18 cm away
    plan = plan_start(retrieval, frames.current, robot, config, 4.0)
    assert plan.planned and plan.blend is None and not plan.events   # no blend to lengthen
    assert plan.summary() == 'robot 0.180 m from the retrieved start, planned from there'
    ctl = _controller(retrieval, plan, duration=4.0, control_rate=200.0, max_attractor_speed=0.5)
    ctl.prepare(frames.current)                  # the start plans: the first tick samples it
    planned = retrieval.plan
    assert planned is not None and planned.t[0] == 0.0
    times, commands = _run(ctl, frames, 5.0)
    assert retrieval.plan is planned             # the frames stood still: no re-plan
    positions = np.array([c.position for c in commands])
    np.testing.assert_array_equal(positions[0], robot)        # the measured start, exactly
    steps, dts = _steps(robot, commands, times)
    assert np.all(steps <= 0.5 * dts * (1 + 1e-9))             # within the bound ...
    assert ctl.speed_clips == 0                                # ... by the plan, not clipped
    assert 0.4 < ctl.peak_speed <= 0.5
    assert 'clipped' not in ctl._done_text()
    # The commands are the plan of an independent 'lqt' retrieval from the robot's position
    # (above the floor), and the path /tp_gmm/path shows is that plan.
    t = np.minimum(times - times[0], 4.0)     # movement times (the plan's knots end at 4 s)
    expected = _lqt_reference(dough_model, config, 4.0).path(
        t, frames.A, frames.b, start=RobotState(robot)).positions
    floor = 0.02 + config.pin_radius - config.max_penetration
    assert expected[:, 2].min() > floor
    np.testing.assert_allclose(positions, expected, atol=1e-9)
    np.testing.assert_allclose(ctl.planned_path(t, frames.current), expected, atol=1e-9)


def test_lqt_replans_from_the_last_command_when_the_dough_moves(dough_model):
    from tp_gmm_core.retrieval import RobotState
    from tp_gmm_nodes.reproduction import make_retriever, plan_start
    frames = _frames(0.8, 0.3, 1.3)
    # a smoothing weight whose plan dips into the dough after the move (the floor's check)
    smooth = {'control_rate': 200.0, 'max_attractor_speed': 0.5, 'lqt_control_weight': 3000.0}
    config = _config(**smooth)
    retrieval = make_retriever(dough_model, config, duration=4.0)
    robot = _first(retrieval, frames) + np.array([0.12, -0.09, 0.10])
    ctl = _controller(retrieval, plan_start(retrieval, frames.current, robot, config, 4.0),
                      duration=4.0, **smooth)
    times, commands = _run(ctl, frames, 1.0)
    last, t_last, first_plan = commands[-1], ctl.movement.elapsed, retrieval.plan
    more, after = _run(ctl, frames, 5.0, t0=times[-1], moves={times[-1] + 0.005: (0.7, 0.1, 0.5)})
    t_move = t_last + 0.005
    assert retrieval.plan is not first_plan and retrieval.plan.t[0] == pytest.approx(t_move)
    # The new plan starts from the last command carried on at its velocity: what an
    # independent retrieval plans from that state for the new frames.
    state = RobotState(last.position + last.velocity * (retrieval.plan.t[0] - t_last),
                       last.velocity)
    reference = _lqt_reference(dough_model, config, 4.0)
    replanned = reference.step(retrieval.plan.t[0], config.period, frames.A, frames.b,
                               state=state)
    np.testing.assert_allclose(after[0].position, replanned.positions[0], atol=1e-12)
    t = more - times[0]
    floor = 0.02 + config.pin_radius - config.max_penetration
    expected = reference.planned(t).positions
    assert expected[:, 2].min() < floor - 1e-3              # the new plan dips into the dough,
    expected[:, 2] = np.maximum(expected[:, 2], floor)          # the rolling height holds
    np.testing.assert_allclose([c.position for c in after], expected, atol=1e-9)
    # No jump at the move, nor after it: every step within max_attractor_speed * dt, and the
    # speed bound never clipped the plan (the floor is no speed clip).
    steps, dts = _steps(robot, commands + after, np.concatenate([times, more]))
    assert np.all(steps <= 0.5 * dts * (1 + 1e-9)) and ctl.speed_clips == 0
    assert after[-1] is not None and ctl.movement.done


@pytest.mark.parametrize('method', ['lqt', *GMR_METHODS])
def test_the_tool_orientation_starts_at_the_measured_one_and_turns_smoothly(dough_model, method):
    from tp_gmm_core import quaternion as quat
    from tp_gmm_nodes.reproduction import make_retriever, plan_start
    frames = _frames(0.7, 0.3, np.radians(80))        # a dough turned far from the home pose
    config = _config(control_rate=200.0, retrieval=method)
    retrieval = make_retriever(dough_model, config, duration=4.0)
    robot = _first(retrieval, frames)
    measured = np.array([1.0, 0.0, 0.0, 0.0])         # the tool z down, pin along y
    plan = plan_start(retrieval, frames.current, robot, config, 4.0, orientation=measured)
    target = tool_orientation(frames.rotation)
    assert plan.angle == pytest.approx(float(quat.angle_between(measured, target)))
    assert np.degrees(plan.angle) == pytest.approx(80.0, abs=1e-6)
    assert 'robot 0.000 m and 80 deg from the retrieved start' in plan.summary()
    ctl = _controller(retrieval, plan, duration=4.0, control_rate=200.0)
    times, commands = _run(ctl, frames, 4.0)
    q = np.array([c.quaternion for c in commands])
    t = times - times[0]
    assert float(quat.angle_between(q[0], measured)) < 1e-9         # where the tool is
    after = t >= plan.blend.duration
    assert np.all(quat.angle_between(q[after], target) < 1e-9)       # then the learned one
    turn = np.degrees(quat.angle_between(q[1:], q[:-1])) / np.diff(t)
    # At most the blend's peak rate, 1.875 x 80 deg / 1.5 s = 100 deg/s: no jump.
    assert turn.max() <= 1.875 * 80.0 / plan.blend.duration + 1e-6
    with pytest.raises(ValueError, match='not unit length'):
        plan_start(retrieval, frames.current, robot, config, 4.0, orientation=[0, 0, 0, 2])


def test_a_model_cross_validated_for_another_retrieval_is_named(dough_model):
    import copy

    from tp_gmm_nodes.reproduction import retrieval_mismatch
    model = copy.copy(dough_model)
    model.selection_ = {'criterion': 'cv', 'n_components': 5}
    model.training_metadata_ = {'retrieval': 'product-gmr'}
    assert retrieval_mismatch(model, 'product-gmr') is None
    text = retrieval_mismatch(model, 'lqt')
    assert 'cross-validated for retrieval product-gmr, it is served with lqt' in text
    assert 'set retrieval:=product-gmr, or train again with retrieval:=lqt' in text
    model.selection_ = {'criterion': 'bic', 'n_components': 5}
    assert retrieval_mismatch(model, 'lqt') is None


def test_the_former_retrieval_order_parameter_is_refused_with_its_new_name():
    # rcl ignores an override of an undeclared name: without this, a launch file that set
    # retrieval_order would silently be served with the default retrieval.
    from tp_gmm_runtime.config import ParameterError
    with pytest.raises(ParameterError, match='^retrieval_order was renamed: retrieval_order -> '
                                             'retrieval '):
        ReproducerConfig.from_mapping({'retrieval_order': 'gmr-product'})


def test_realtime_priority_is_checked_before_it_is_asked_for():
    from tp_gmm_nodes.scheduling import set_realtime_priority
    with pytest.raises(ValueError, match='1 to 99'):
        set_realtime_priority(120)
