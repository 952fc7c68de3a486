"""Benchmark of the simulated WAM's 6-D impedance: measured, not assumed.

``python benchmarks/bench_impedance.py [--output results/impedance_benchmark.json]``
(``make bench-impedance``)

In PyBullet, with the driver's controller
(:class:`wam_sim_bridge.controller.ImpedanceController`) and the plant's joint friction:

* **stiffness**: a known external force (8 N) and torque (1 N m) at the tool point along each
  principal axis of a rotated anisotropic ``K`` (200/800/1500 N/m) and ``K_r`` (10/25/40
  N m/rad); the steady deflection gives the measured stiffness per direction;
* **damping ratio**: a push along each mode of the 6-D apparent inertia and the stiffness,
  released; the overshoot of the return gives the measured ratio
  ``-ln(OS) / sqrt(pi^2 + ln(OS)^2)``, for commanded ratios 0.3 and 0.6 (critical damping
  has no overshoot to measure: its overshoot is reported);
* **null space**: the elbow moved 0.25 rad along the self-motion with the tool held; the
  time until the posture is within 5 % of its settled one, and how far the tool moved;
* **tilt**: commanded tilts of the pin (not only a yaw), the steady orientation error, and
  the error while the attractor turns through a 25 deg tilt in 1.5 s;
* **compliance where the demonstrations vary** (:func:`compliance_where_demos_vary`): a pose
  model of the approach-and-place task (:mod:`tp_gmm_core.tasks`) trained here, its
  commanded stiffness at the phase where the demonstrations agree most and where they vary
  most, and the deflection under the same push at each.

* **dough reproduction** (:func:`dough_tracking`, with ``--dough-model``, by default the
  demo's ``results/demo_model.npz`` when it exists): the reproducer's logic ticking at 200 Hz
  of simulated time against the driver core, no DDS and so no load on the figures, for the
  demo's four still doughs; the RMS distance of the tool point to the commanded attractor.

Results go to a JSON file (written atomically) and a table is printed; the goals of
issue 24 (within 10 % of the commanded stiffness and damping ratio, the null space settled
within 0.2 s) are printed next to the figures, never asserted.
"""
from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core import quaternion as quat
from wam_sim_bridge.controller import ImpedanceController, ImpedanceTarget
from wam_sim_bridge.kinematics import pin_down_rotation, rotation_error
from wam_sim_bridge.scene import RobotState, WamScene
from wam_sim_bridge.wam_model import HOME_JOINTS

__all__ = ['Rig', 'compliance_where_demos_vary', 'damping_from_overshoot', 'dough_tracking',
           'main',
           'measure_damping', 'measure_null_space', 'measure_stiffness', 'measure_tilts',
           'place_model', 'rotated']

DEFAULT_OUTPUT = Path('results') / 'impedance_benchmark.json'
DEMO_MODEL = Path('results') / 'demo_model.npz'


def rotated(eigenvalues: Sequence[float], seed: int = 3) -> tuple[NDArray[np.float64],
                                                                 NDArray[np.float64]]:
    """A symmetric matrix (3, 3) with ``eigenvalues`` along random axes, and the axes (3, 3)."""
    Q = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))[0]
    M = Q @ np.diag(eigenvalues) @ Q.T
    return 0.5 * (M + M.T), Q


def damping_from_overshoot(overshoot: float) -> float:
    """The damping ratio of a second-order mode with this relative overshoot (inf for none)."""
    if overshoot <= 1e-6:
        return math.inf
    log = math.log(overshoot)
    return -log / math.sqrt(math.pi ** 2 + log ** 2)


class Rig:
    """One PyBullet WAM under the driver's controller, with a target and an external wrench.

    Parameters
    ----------
    controller : ImpedanceController, optional
    q : array_like, shape (7,), optional
        Initial joint angles (default the home posture).
    """

    def __init__(self, controller: ImpedanceController | None = None,
                 q: ArrayLike | None = None) -> None:
        self.scene = WamScene(home=HOME_JOINTS if q is None else q)
        self.controller = ImpedanceController() if controller is None else controller
        self.dt = self.scene.time_step
        st = self.state()
        self.target = ImpedanceTarget(st.position.copy(), st.rotation.copy(), 600 * np.eye(3),
                                      40 * np.eye(3))

    def state(self) -> RobotState:
        return self.scene.robot_state()

    def run(self, seconds: float, wrench: tuple[ArrayLike, ArrayLike] | None = None,
            target: Callable[[float], ImpedanceTarget] | None = None) -> list[RobotState]:
        """Step ``seconds``; ``target(t)`` may move the attractor. Returns the states."""
        out = []
        for k in range(int(round(seconds / self.dt))):
            st = self.state()
            tgt = self.target if target is None else target(k * self.dt)
            self.scene.step(self.controller.torques(st, tgt), st.qd, wrench)
            out.append(st)
        return out

    def close(self) -> None:
        self.scene.close()


def _deflection(rest: RobotState, st: RobotState) -> NDArray[np.float64]:
    """[dx (3,), rotation vector (3,)] of ``st`` from ``rest`` (``wam_base``)."""
    return np.r_[st.position - rest.position, rotation_error(rest.rotation, st.rotation)]


def measure_stiffness(rig: Rig, K: ArrayLike, Kr: ArrayLike, *, force: float = 8.0,
                      torque: float = 1.0, seconds: float = 2.5) -> list[dict[str, Any]]:
    """Steady deflection under a force / torque along each principal axis of ``K`` / ``Kr``.

    Returns one row per direction: ``kind`` ('translation' / 'rotation'), ``axis`` (3,),
    ``commanded`` and ``measured`` stiffness (N/m or N m/rad), ``error`` (relative).
    """
    K, Kr = np.asarray(K, dtype=np.float64), np.asarray(Kr, dtype=np.float64)
    rig.target = ImpedanceTarget(rig.target.position, rig.target.rotation, K, Kr)
    rig.run(1.0)
    rest = rig.state()
    rows = []
    for kind, M, size, sl in (('translation', K, force, slice(0, 3)),
                              ('rotation', Kr, torque, slice(3, 6))):
        w, U = np.linalg.eigh(M)
        for i in range(3):
            wrench = [np.zeros(3), np.zeros(3)]
            wrench[sl.start // 3] = size * U[:, i]
            end = rig.run(seconds, (wrench[0], wrench[1]))[-1]
            along = float(U[:, i] @ _deflection(rest, end)[sl])
            rows.append({'kind': kind, 'axis': U[:, i].round(4).tolist(),
                         'commanded': float(w[i]), 'measured': size / along,
                         'error': size / along / float(w[i]) - 1.0})
            rig.run(1.5)
    return rows


def _modes(K6: NDArray[np.float64], L6: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                      NDArray[np.float64]]:
    """Generalised modes ``K6 v = w L6 v`` (frequencies^2 (6,), modes as columns (6, 6))."""
    L = np.linalg.cholesky(L6)
    Li = np.linalg.inv(L)
    w, U = np.linalg.eigh(Li @ K6 @ Li.T)
    return w, Li.T @ U


def measure_damping(rig: Rig, K: ArrayLike, Kr: ArrayLike, ratio: float, *,
                    force: float = 8.0, torque: float = 1.0) -> list[dict[str, Any]]:
    """Overshoot of the release of a push along each 6-D mode, and the damping ratio of it.

    Returns one row per mode: ``frequency`` (Hz), ``overshoot`` (relative), ``measured`` ratio.
    """
    rig.target = ImpedanceTarget(rig.target.position, rig.target.rotation, np.asarray(K),
                                 np.asarray(Kr), damping_ratio=ratio)
    rig.run(1.0)
    rest = rig.state()
    K6 = np.zeros((6, 6))
    K6[:3, :3], K6[3:, 3:] = K, Kr
    L6 = rig.controller.apparent_inertia(rest)
    w, V = _modes(K6, L6)
    rows = []
    for m in range(6):
        v = V[:, m]
        W = K6 @ v          # the static deflection of this push is the mode itself
        W = W / max(np.linalg.norm(W[:3]) / force, np.linalg.norm(W[3:]) / torque)
        rig.run(2.0, (W[:3], W[3:]))
        trace = np.array([_deflection(rest, st) for st in rig.run(2.0)])
        c = trace @ (L6 @ v) / float(v @ L6 @ v)      # the mode's coordinate
        overshoot = max(0.0, -float(c.min()) / float(c[0]))
        rows.append({'frequency': float(np.sqrt(w[m]) / (2 * np.pi)), 'overshoot': overshoot,
                     'commanded': ratio, 'measured': damping_from_overshoot(overshoot)})
    return rows


def _null_walk(rig: Rig, radians: float = 0.25, step: float = 0.005) -> NDArray[np.float64]:
    """Joint angles ``radians`` along the self-motion from the current ones (tool fixed)."""
    q = rig.state().q.copy()
    for _ in range(int(round(radians / step))):
        rig.scene.reset_robot(q)
        n = np.linalg.svd(rig.state().jacobian)[2][-1]
        q = q + step * (n if n[0] > 0 else -n)
    rig.scene.reset_robot(q)
    return q


def measure_null_space(rig: Rig, seconds: float = 1.5) -> dict[str, float]:
    """Settling of the self-motion after the elbow was moved along it (see the module doc)."""
    _null_walk(rig)
    st = rig.state()
    rig.target = ImpedanceTarget(st.position.copy(), st.rotation.copy(), 200 * np.eye(3),
                                 10 * np.eye(3))
    states = rig.run(seconds)
    q = np.array([s.q for s in states])
    e = np.linalg.norm(q - q[-1], axis=1)
    out = np.nonzero(e > 0.05 * e[0])[0]
    dev = np.array([np.linalg.norm(s.position - st.position) for s in states])
    ang = np.array([np.linalg.norm(rotation_error(st.rotation, s.rotation)) for s in states])
    return {'moved_rad': float(e[0]), 'settle_time_5pct_s': float((out.max() + 1) * rig.dt),
            'max_tool_deviation_mm': float(1e3 * dev.max()),
            'max_tool_rotation_deg': float(np.degrees(ang.max())),
            'tool_deviation_at_end_mm': float(1e3 * dev[-1]),
            'joint_speed_at_end': float(np.abs(states[-1].qd).max())}


def _tilt(R: NDArray[np.float64], about_x: float, about_y: float) -> NDArray[np.float64]:
    return R @ quat.to_rotation_matrix(quat.exp(np.array([about_x, about_y, 0.0])))


def measure_tilts(rig: Rig) -> list[dict[str, Any]]:
    """Commanded tilts held (steady error) and followed through a 1.5 s turn (RMS error)."""
    rows = []
    base = rig.state()
    for about_x, about_y, yaw in ((0.26, 0.0, 0.0), (0.0, -0.26, 0.4), (0.2, 0.2, -0.5)):
        goal = _tilt(pin_down_rotation(yaw), about_x, about_y)
        start = rig.state().rotation
        q0 = quat.from_rotation_matrix(start)
        delta = quat.log_map(q0, quat.from_rotation_matrix(goal))
        omega = start @ delta / 1.5

        def target(t: float, q0=q0, delta=delta, omega=omega, goal=goal) -> ImpedanceTarget:
            s = min(t / 1.5, 1.0)
            R = quat.to_rotation_matrix(quat.exp_map(q0, s * delta)) if s < 1 else goal
            return ImpedanceTarget(base.position, R, 800 * np.eye(3), 30 * np.eye(3),
                                   angular_velocity=omega if s < 1 else np.zeros(3))
        states = rig.run(3.0, target=target)
        errs = np.array([np.linalg.norm(rotation_error(s.rotation, target(k * rig.dt).rotation))
                         for k, s in enumerate(states)])
        end = states[-1]
        rows.append({'tilt_commanded_deg': float(np.degrees(np.arccos(-goal[2, 2]))),
                     'tilt_measured_deg': float(np.degrees(np.arccos(-end.rotation[2, 2]))),
                     'yaw_deg': math.degrees(yaw),
                     'steady_error_deg': float(np.degrees(errs[-1])),
                     'tracking_rms_deg': float(np.degrees(np.sqrt(np.mean(errs[:750] ** 2))))})
    return rows


def place_model(seed: int = 3, n_demos: int = 6) -> tuple[Any, Any]:
    """A small pose model of the approach-and-place task and a situation to reproduce."""
    from tp_gmm_core import PoseTPGMM
    from tp_gmm_core.tasks import (
        PlaceSituation,
        TablePose,
        approach_place_demo,
        demonstration_place_situations,
        place_dataset_from_demos,
    )
    rng = np.random.default_rng(seed)
    demos = [approach_place_demo(s, rng=rng, rate=10)
             for s in demonstration_place_situations(rng, n_demos)]
    X, A, b, lengths = place_dataset_from_demos(demos)
    model = PoseTPGMM(8, covariance_type='time_coupled', random_state=seed).fit(
        X, A, b, lengths=lengths)
    return model, PlaceSituation(TablePose(0.5, 0.25, 0.3), TablePose(0.55, -0.25, -0.4))


def _go_to(rig: Rig, position: NDArray[np.float64], R: NDArray[np.float64],
           K: NDArray[np.float64], Kr: NDArray[np.float64], seconds: float = 2.0) -> None:
    """Move the attractor smoothly to the pose, then let the arm settle there."""
    st = rig.state()
    p0, q0 = st.position.copy(), quat.from_rotation_matrix(st.rotation)
    delta = quat.log_map(q0, quat.from_rotation_matrix(R))

    def target(t: float) -> ImpedanceTarget:
        s = min(t / seconds, 1.0)
        s = s * s * (3 - 2 * s)
        return ImpedanceTarget(p0 + s * (position - p0),
                               quat.to_rotation_matrix(quat.exp_map(q0, s * delta)), K, Kr)
    rig.run(seconds, target=target)
    rig.target = ImpedanceTarget(position, R, K, Kr)
    rig.run(1.0)


def compliance_where_demos_vary(model: Any = None, situation: Any = None, *,
                                force: float = 5.0, torque: float = 0.3, duration: float = 10.0,
                                times: int = 41) -> dict[str, Any]:
    """The same push where the demonstrations agree and where they vary (see the module doc).

    The commanded stiffness at each time comes from the reproducer's policy with its default
    parameters (:class:`tp_gmm_nodes.impedance.ImpedancePolicy`); the phases are the times
    of the smallest and the largest mean compliance (translational plus rotational, each
    relative to its bounds) along the movement for ``situation``. At each, the arm is driven
    to the retrieved pose and pushed along the base x, y and z axes (``force``, N) and turned
    about them (``torque``, N m); the deflection ratio is varying / agreeing.
    """
    from tp_gmm_nodes.impedance import ImpedancePolicy
    if model is None:
        model, situation = place_model()
    policy = ImpedancePolicy()
    A, b = situation.frames()
    t = np.linspace(0.0, duration, times)
    means, covs = model.product(A, b, validate=False).condition([0], t)
    Ks = [policy.stiffness(c[:3, :3]) for c in covs]
    Krs = [policy.rotational(c[3:, 3:], m[3:]) for c, m in zip(covs, means)]
    score = [np.trace(np.linalg.inv(K)) * policy.stiffness_min
             + np.trace(np.linalg.inv(Kr)) * policy.rotational_stiffness_min
             for K, Kr in zip(Ks, Krs)]
    phases = {'agree': int(np.argmin(score)), 'vary': int(np.argmax(score))}
    out: dict[str, Any] = {'force_N': force, 'torque_Nm': torque}
    for name, i in phases.items():
        rig = Rig()
        try:
            R = quat.to_rotation_matrix(quat.check_quaternions(means[i, 3:]))
            _go_to(rig, means[i, :3], R, Ks[i], Krs[i])
            rest = rig.state()
            dx, dr = [], []
            for axis in np.eye(3):
                dx.append(np.linalg.norm(_deflection(rest, rig.run(2.0, (force * axis,
                                                                         np.zeros(3)))[-1])[:3]))
                rig.run(1.0)
                dr.append(np.linalg.norm(_deflection(rest, rig.run(2.0, (np.zeros(3),
                                                                         torque * axis))[-1])[3:]))
                rig.run(1.0)
        finally:
            rig.close()
        out[name] = {'t': float(t[i]), 'position': means[i, :3].round(4).tolist(),
                     'stiffness_eigenvalues': np.linalg.eigvalsh(Ks[i]).round(1).tolist(),
                     'rotational_stiffness_eigenvalues':
                         np.linalg.eigvalsh(Krs[i]).round(2).tolist(),
                     'deflection_mm': [1e3 * d for d in dx],
                     'rotation_deg': [math.degrees(d) for d in dr]}
    agree, vary = out['agree'], out['vary']
    out['translation_ratio'] = [v / a for v, a in zip(vary['deflection_mm'],
                                                      agree['deflection_mm'])]
    out['rotation_ratio'] = [v / a for v, a in zip(vary['rotation_deg'], agree['rotation_deg'])]
    return out


def _reproduce(model: Any, dough: Any) -> NDArray[np.float64]:
    """Tool point minus commanded attractor (N, 3) over one reproduction for ``dough``."""
    from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
    from tp_gmm_nodes import reproduction as rp
    from wam_sim_bridge.command import pack_impedance_command_v2, parse_impedance_command
    from wam_sim_bridge.sim import Mode, SimConfig, WamSimulation
    sim = WamSimulation(SimConfig(dough=dough))
    try:
        cfg = rp.ReproducerConfig(control_rate=250.0)   # a tick every second control step
        frames = rp.TaskFrames(frames=cfg.frames)
        frames.update([dough.x, dough.y, dough.thickness],
                      rotation_to_quaternion(yaw_rotation(dough.yaw)), 'dough')
        tool = rp.ToolOrientation.of(cfg, rp.check_model(model, cfg))
        st = sim.state()
        duration = rp.model_duration(model)
        retrieval = rp.make_retriever(model, cfg, duration=duration)   # the served one
        plan = rp.plan_start(retrieval, frames.current, st.position, cfg, duration,
                             orientation=rotation_to_quaternion(st.rotation), tool=tool)
        ctl = rp.MovementController(cfg, duration, 0.0, retrieval, plan, tool)
        sim.set_mode(Mode.IMPEDANCE)
        errors, target, finished, k = [], None, None, 0
        while finished is None:
            if k % 2 == 0:
                t = sim.time
                tick = ctl.tick(t, frames=frames, last_tool_pose=t, last_frame_poses={'dough': t})
                finished = tick.finished
                if tick.command is not None:
                    c = tick.command
                    target = parse_impedance_command(pack_impedance_command_v2(
                        c.position, c.quaternion, c.stiffness, c.rotational_stiffness,
                        c.velocity, c.angular_velocity, c.damping_ratio))
                    sim.command(target)
            res = sim.step()
            k += 1
            if target is not None:
                errors.append(res.position - target.position)
        return np.array(errors)
    finally:
        sim.close()


def dough_tracking(model: Any) -> list[dict[str, Any]]:
    """RMS tracking of the demo's still doughs by a dough model (see the module doc)."""
    from tp_gmm_core.tasks import Dough
    rows = []
    for dough in (Dough(0.55, -0.10, math.radians(20)), Dough(0.58, 0.02, math.radians(10)),
                  Dough(0.70, 0.32, math.radians(80)), Dough(0.47, -0.33, math.radians(-75))):
        e = _reproduce(model, dough)
        rows.append({'dough': [dough.x, dough.y, round(math.degrees(dough.yaw), 1)],
                     'tracking_rms_mm': float(1e3 * np.sqrt((e ** 2).sum(axis=1).mean())),
                     'per_axis_rms_mm': (1e3 * np.sqrt((e ** 2).mean(axis=0))).round(2).tolist()})
    return rows


def _run_all(dough_model: Path | None = None) -> dict[str, Any]:
    K, _ = rotated([200.0, 800.0, 1500.0])
    Kr, _ = rotated([10.0, 25.0, 40.0], seed=4)
    results: dict[str, Any] = {}
    for name, job in (
            ('stiffness', lambda rig: measure_stiffness(rig, K, Kr)),
            ('damping', lambda rig: {str(r): measure_damping(rig, K, Kr, r)
                                     for r in (0.3, 0.6, 1.0)}),
            ('null_space', measure_null_space),
            ('tilt', measure_tilts)):
        rig = Rig()
        t0 = time.perf_counter()
        try:
            results[name] = job(rig)
        finally:
            rig.close()
        print(f'  {name}: {time.perf_counter() - t0:.1f} s', flush=True)
    t0 = time.perf_counter()
    results['compliance'] = compliance_where_demos_vary()
    print(f'  compliance: {time.perf_counter() - t0:.1f} s', flush=True)
    if dough_model is not None:
        from tp_gmm_core.model_io import load_model
        results['dough_tracking'] = dough_tracking(load_model(dough_model))
        results['dough_model'] = str(dough_model)
    return results


def _report(r: dict[str, Any]) -> str:
    lines = ['stiffness (commanded -> measured, goal within 10 %):']
    for row in r['stiffness']:
        unit = 'N/m' if row['kind'] == 'translation' else 'N m/rad'
        lines.append(f'  {row["kind"]:<11s} {row["commanded"]:8.2f} -> {row["measured"]:8.2f} '
                     f'{unit:<7s} ({100 * row["error"]:+.3f} %)')
    lines.append('damping ratio from the overshoot of a push, per 6-D mode (goal within 10 %):')
    for ratio, rows in r['damping'].items():
        text = ', '.join(f'{m["frequency"]:.1f} Hz: {m["measured"]:.3f}' if
                         math.isfinite(m['measured']) else f'{m["frequency"]:.1f} Hz: no overshoot'
                         for m in rows)
        lines.append(f'  commanded {ratio}: {text}')
    n = r['null_space']
    lines.append(f'null space: settled (5 %) in {n["settle_time_5pct_s"]:.3f} s after a '
                 f'{n["moved_rad"]:.2f} rad self-motion (goal 0.2 s); tool moved at most '
                 f'{n["max_tool_deviation_mm"]:.2f} mm, {n["max_tool_rotation_deg"]:.2f} deg')
    for row in r['tilt']:
        lines.append(f'tilt {row["tilt_commanded_deg"]:.1f} deg (yaw {row["yaw_deg"]:.0f}): '
                     f'measured {row["tilt_measured_deg"]:.2f} deg, steady error '
                     f'{row["steady_error_deg"]:.3f} deg, while turning '
                     f'{row["tracking_rms_deg"]:.2f} deg RMS')
    c = r['compliance']
    lines.append(f'compliance where the demonstrations vary (t = {c["vary"]["t"]:.2f} s) vs agree '
                 f'(t = {c["agree"]["t"]:.2f} s), same push {c["force_N"]} N / {c["torque_Nm"]} '
                 'N m along x, y, z:')
    lines.append('  translation deflection ratio ' + ', '.join(
        f'{v:.2f}' for v in c['translation_ratio']))
    lines.append('  rotation deflection ratio ' + ', '.join(
        f'{v:.2f}' for v in c['rotation_ratio']))
    for row in r.get('dough_tracking', []):
        lines.append(f'dough at {row["dough"]}: tool point {row["tracking_rms_mm"]:.1f} mm RMS '
                     'from the commanded attractor (no DDS)')
    return '\n'.join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """Run every measurement, print the table, write the JSON (see the module doc)."""
    from _bench import write_json
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--output', type=Path, default=DEFAULT_OUTPUT,
                        help=f'JSON file of the results (default {DEFAULT_OUTPUT})')
    parser.add_argument('--dough-model', type=Path, default=None,
                        help=f'a dough model to reproduce (default {DEMO_MODEL} if it exists)')
    args = parser.parse_args(argv)
    model = args.dough_model or (DEMO_MODEL if DEMO_MODEL.is_file() else None)
    print('wam_sim impedance benchmark (PyBullet, 500 Hz, joint friction in the plant):')
    results = _run_all(model)
    print(_report(results))
    print(f'-> {write_json(args.output, results)}')


if __name__ == '__main__':
    main()
