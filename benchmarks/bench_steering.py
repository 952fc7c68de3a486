"""``benchmarks/bench_steering.py``: steering the learned approach-and-place skill at run time.

For every seed, M demonstrations of :mod:`tp_gmm_core.tasks.approach_place` train the pose
model the reproducer serves (:class:`~tp_gmm_core.PoseTPGMM`, time-coupled, K components),
retrieved by optimal control (``lqt`` with the reproducer's speed bounds, from the nominal
start pose); in new situations (:func:`~tp_gmm_core.tasks.new_place_situations`) it is
steered by

* **via-points** (:class:`~tp_gmm_core.retrieval.steering.ViaPoint`) in the target frame
  during the carry, 5 cm above and 3 cm beside the learned path: a position, a pose (also
  turned 15 deg about the tool's x axis), and a position while the target moves (5 cm and
  12 deg during the carry, reproduced tick by tick as the reproducer does, the via-point
  moving with its frame; at half the movement, and a limit case at 0.6 where the frame
  moves fastest and the carry runs at the speed bound, kept out of the goal).
  Measured: the distance and angle at the via-point's time (the
  moving one against where its frame truly is then), and how far the rest of the path moved
  from the unconstrained plan (beyond 1.5 s from the via-point: the largest distance in mm
  and in standard deviations of the learned precision);
* **keep-out regions** (:class:`~tp_gmm_core.retrieval.steering.KeepOutRegion`) on the
  learned carry: spheres of 3, 5 and 8 cm in the base frame, a 6 cm box in the object frame,
  and a sphere of 4 cm crossing the carry at 5 cm/s, its pose published at 12.5 Hz with
  its velocity (reproduced tick by tick). Measured: the clearance (the smallest distance of
  the planned path, or of the commands, to the surface: >= 0 means the tool point stays at
  least the radius from a sphere's centre), the peak speed against the bound. Cases without
  a feasible path are made on purpose and reported apart: a region containing the tool's
  start, a via-point inside a region, an obstacle heading at the tool at 1 m/s (twice the
  speed bound);
* **a new demonstration** folded into the model (:func:`tp_gmm_core.incremental.fold_in`:
  EM warm-started from the served model on the old and the new datapoints) against a full
  retraining from scratch with the same K on the same M + 1 demonstrations. Measured: the
  CPU time of each, and the held-out score of each (the mean log-likelihood per datapoint of
  demonstrations in other situations of the demonstrated area, and the LQT reproduction's
  position error in new situations).

Timings (CPU time, best of 3, as ``make bench-core``): an LQT plan of the whole movement
without steering, with a via-point, with a sphere, and a steering re-plan from the middle of
the movement (:meth:`~tp_gmm_core.retrieval.LQTRetriever.try_steer`: the last GMR reused).
Writes ``steering.json`` and ``steering_example.png`` to the output folder (default
``results/``).
"""
from __future__ import annotations

import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from tp_gmm_core import quaternion as quat
from tp_gmm_core.incremental import fold_in
from tp_gmm_core.keepout import path_clearance
from tp_gmm_core.pose_tpgmm import PoseTPGMM
from tp_gmm_core.retrieval import RobotState
from tp_gmm_core.retrieval.steering import (
    KeepOutRegion,
    ViaPoint,
    resolve_region,
    resolve_via_point,
)
from tp_gmm_core.tasks.approach_place import (
    PlaceSituation,
    approach_place_demo,
    demonstration_place_situations,
    place_dataset_from_demos,
)

import _bench
from bench_core import _per_call
from bench_place import (
    CONTROL_RATE,
    MAX_SPEED,
    RETRIEVALS,
    TRACKER_RATE,
    _moved_target,
    _situations,
)

__all__ = ['GOALS', 'format_table', 'main', 'run_benchmark']

LQT = dict(RETRIEVALS['lqt'][1])
"""The place task's retrieval as its configuration serves it: 'lqt' with the reproducer's
speed bounds and the hand-over control weight (``bench_place.RETRIEVALS``)."""
VIA_PHASE, VIA_OFFSET, VIA_TURN = 0.65, np.array([0.0, 0.03, 0.05]), math.radians(15.0)
"""The via-point: at this fraction of the movement, this far from the learned path (m, base
frame), turned this much about the tool's x axis (rad)."""
MOVING_VIA_PHASE, FAST_VIA_PHASE = 0.5, 0.6
"""The moving-frame via-point's phases: while the target moves (0.45-0.70); at 0.6 the frame
moves fastest (the via-point ~45 mm/s) where the learned carry runs at the speed bound: a
limit case, reported apart from the goal (re-plans there miss it; see the README)."""
ELSEWHERE = 1.5
"""'Elsewhere': more than this (s) from the via-point's time."""
SPHERES, SPHERE_PHASE = (0.03, 0.05, 0.08), 0.6
BOX, BOX_PHASE = np.array([0.03, 0.03, 0.03]), 0.56
OBSTACLE_RADIUS, OBSTACLE_SPEED = 0.04, 0.05
"""The tracked obstacle crossing the carry: radius (m), speed (m/s)."""
CHASER_SPEED = 1.0
"""The obstacle heading at the tool (m/s): faster than the speed bound, no path keeps out."""
GOALS = {'via_mm': 5.0, 'via_deg': 2.0, 'keep_out_pct': 100.0, 'fold_time_ratio': 0.2,
         'fold_score_rel': 0.05}
"""Issue 25's goals: the via-point passed within 5 mm and 2 deg (every case), clearance >= the
radius in 100 % of the feasible keep-out cases, a new demonstration folded in within 20 % of
a full retraining's time with a held-out score within 5 % of it."""


# ---------------------------------------------------------------------------------- cases
def _setting(situation: PlaceSituation) -> tuple[Any, ...]:
    A, b = situation.frames()
    nominal = approach_place_demo(situation, variability=0.0)
    start = RobotState(nominal.x[0], orientation=nominal.q[0])
    return A, b, nominal.t, start


def _plan(model: Any, situation: PlaceSituation, **steering: Any) -> tuple[Any, Any]:
    """The retriever and its plan of the whole movement from the nominal start."""
    A, b, t, start = _setting(situation)
    retriever = model.retriever('lqt', **LQT, **steering)
    return retriever, retriever.solve(0.0, float(t[-1]), A, b, start=start)


def _local_pose(A: np.ndarray, b: np.ndarray, frame: int, p: np.ndarray,
                q: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """A base-frame pose in frame ``frame``'s coordinates."""
    R, o = A[frame, 1:, 1:], b[frame, 1:]
    q_local = None if q is None else quat.multiply(quat.conjugate(
        quat.from_rotation_matrix(R)), q)
    return R.T @ (p - o), q_local


def _deviation(traj: Any, free: Any, t: np.ndarray, tv: float) -> dict[str, float]:
    """How far ``traj`` moved from ``free``: mm and learned standard deviations, beyond
    :data:`ELSEWHERE` from ``tv``, and the largest anywhere."""
    delta = traj.positions - free.positions
    mm = 1e3 * np.linalg.norm(delta, axis=1)
    prec = np.linalg.inv(free.position_covariances)
    sd = np.sqrt(np.einsum('ti,tij,tj->t', delta, prec, delta))
    far = np.abs(t - tv) > ELSEWHERE
    return {'moved_far_mm': float(mm[far].max()), 'moved_far_sd': float(sd[far].max()),
            'moved_far_rms_mm': float(np.sqrt(np.mean(mm[far] ** 2))),
            'moved_max_mm': float(mm.max())}


def _via_static(model: Any, situation: PlaceSituation, orientation: bool) -> dict[str, Any]:
    A, b, t, _ = _setting(situation)
    _, free_plan = _plan(model, situation)
    free = free_plan.sample(t)
    i = int(round(VIA_PHASE * (t.size - 1)))
    p = free.positions[i] + VIA_OFFSET
    q = quat.multiply(free.orientations[i], quat.exp(np.array([VIA_TURN, 0.0, 0.0]))) \
        if orientation else None
    p_local, q_local = _local_pose(A, b, 2, p, q)
    via = ViaPoint(p_local, time=float(t[i]), orientation=q_local, frame=2, name='carry')
    _, plan = _plan(model, situation, via_points=[via])
    traj = plan.sample(t)
    out = {'case': 'pose' if orientation else 'position', 'error_mm': 1e3 * float(
        np.linalg.norm(traj.positions[i] - p)), 'error_deg': float('nan'),
        'peak_speed': float(plan.peak_speeds[0]), **_deviation(traj, free, t, float(t[i]))}
    if orientation:
        out['error_deg'] = float(np.degrees(quat.angle_between(traj.orientations[i], q)))
    return out


def _tick_by_tick(retriever: Any, frames_at: Callable[[float], tuple[np.ndarray, np.ndarray]],
                  start: RobotState, duration: float,
                  on_pose: Callable[[float, RobotState], None] | None = None,
                  on_step: Callable[[float, Any], None] | None = None) -> dict[str, np.ndarray]:
    """The reproducer's loop: the frames read at the tracker's rate (``on_pose(t, state)``
    then, e.g. a tracked obstacle's update), one step per control tick from the last
    command's state (``on_step(t, step)`` after each)."""
    h = 1.0 / CONTROL_RATE
    per_pose = max(1, int(round(CONTROL_RATE / TRACKER_RATE)))
    state, current, products = start, None, None
    times = np.arange(0.0, duration + 1e-9, h)
    positions = []
    for i, t in enumerate(times):
        if current is None or i % per_pose == 0:
            current = frames_at(float(t))
            products = retriever.products(*current)
            if on_pose is not None:
                on_pose(float(t), state)
        step = retriever.step(float(t), h, *current, state=state, products=products)
        positions.append(step.positions[0])
        if on_step is not None:
            on_step(float(t), step)
        state = RobotState(step.positions[1], step.velocities[0], step.orientations[1],
                           step.angular_velocities[0])
    return {'t': times, 'positions': np.array(positions)}


def _via_moving(model: Any, situation: PlaceSituation, phase: float = MOVING_VIA_PHASE
                ) -> dict[str, Any]:
    """The via-point in the moving target's frame, defined where the static case puts it
    (at ``phase`` of the movement)."""
    A, b, t, start = _setting(situation)
    duration = float(t[-1])
    tv = phase * duration
    free = _plan(model, situation)[1].sample(np.array([tv]))
    p_local, _ = _local_pose(A, b, 2, free.positions[0] + VIA_OFFSET, None)
    via = ViaPoint(p_local, time=tv, frame=2, name='moving')
    retriever = model.retriever('lqt', **LQT, duration=duration, via_points=[via])
    run = _tick_by_tick(retriever, lambda s: _moved_target(situation, s / duration).frames(),
                        start, duration)
    k = int(np.argmin(np.abs(run['t'] - tv)))
    where, _ = resolve_via_point(via, *_moved_target(situation, tv / duration).frames())
    fast = phase == FAST_VIA_PHASE
    return {'case': 'moving, fast carry' if fast else 'moving frame', 'limit': fast,
            'error_mm': 1e3 * float(np.linalg.norm(
        run['positions'][k] - where)), 'error_deg': float('nan'),
        'frame_moved_mm': 1e3 * float(np.linalg.norm(where - (A[2, 1:, 1:] @ p_local
                                                               + b[2, 1:])))}


def _keep_out_static(model: Any, situation: PlaceSituation, kind: str,
                     radius: float = 0.0) -> dict[str, Any]:
    A, b, t, _ = _setting(situation)
    free = _plan(model, situation)[1].sample(t)
    if kind == 'sphere':
        centre = free.positions[int(round(SPHERE_PHASE * (t.size - 1)))]
        region = KeepOutRegion(centre, radius=radius, name=f'sphere {100 * radius:g} cm')
    else:
        centre = free.positions[int(round(BOX_PHASE * (t.size - 1)))]
        local, _ = _local_pose(A, b, 1, centre, None)
        region = KeepOutRegion(local, half_extents=BOX, frame=1, name='box 6 cm')
    _, plan = _plan(model, situation, keep_out=[region])
    shape = resolve_region(region, A, b)
    return {'case': region.name, 'feasible': True,
            'clearance_mm': 1e3 * path_clearance(shape, plan.positions),
            'free_clearance_mm': 1e3 * path_clearance(shape, free.positions),
            'reported_mm': 1e3 * plan.steering.clearances[0],
            'peak_speed': float(plan.peak_speeds[0]), 'speed_ok': bool(plan.bounds_met),
            'moved_max_mm': 1e3 * float(np.linalg.norm(plan.sample(t).positions
                                                       - free.positions, axis=1).max())}


def _obstacle(model: Any, situation: PlaceSituation, speed: float, chase: bool
              ) -> dict[str, Any]:
    """A sphere tracked at the tracker's rate (its pose and velocity, in the base frame):
    crossing the carry at ``speed`` where and when the learned path passes, or (``chase``)
    turning at 40 % of the movement to head at the tool's last command."""
    A, b, t, start = _setting(situation)
    duration, h = float(t[-1]), 1.0 / CONTROL_RATE
    free = _plan(model, situation)[1].sample(t)
    p_cross = free.positions[int(round(SPHERE_PHASE * (t.size - 1)))]
    velocity = np.array([speed, 0.0, 0.0])
    obstacle = {'centre': p_cross - velocity * SPHERE_PHASE * duration, 'velocity': velocity}
    retriever = model.retriever('lqt', **LQT, duration=duration)
    gaps: list[float] = []

    def on_pose(now: float, state: RobotState) -> None:
        if chase and now >= 0.4 * duration:
            away = state.position - obstacle['centre']
            obstacle['velocity'] = speed * away / max(float(np.linalg.norm(away)), 1e-9)
        retriever.steer(keep_out=[KeepOutRegion(obstacle['centre'], radius=OBSTACLE_RADIUS,
                                                velocity=obstacle['velocity'], time=now,
                                                name='obstacle')])

    def on_step(now: float, step: Any) -> None:        # the command against the true pose
        gaps.append(float(np.linalg.norm(step.positions[0] - obstacle['centre'])
                          - OBSTACLE_RADIUS))
        obstacle['centre'] = obstacle['centre'] + obstacle['velocity'] * h

    run = _tick_by_tick(retriever, lambda now: (A, b), start, duration, on_pose, on_step)
    speeds = np.linalg.norm(np.diff(run['positions'], axis=0), axis=1) / h
    return {'case': f'chasing obstacle {CHASER_SPEED:g} m/s' if chase else
            f'tracked obstacle {100 * OBSTACLE_SPEED:g} cm/s', 'feasible': not chase,
            'clearance_mm': 1e3 * min(gaps), 'free_clearance_mm': float('nan'),
            'reported_mm': float('nan'), 'peak_speed': float(speeds.max()),
            'speed_ok': bool(speeds.max() <= MAX_SPEED * (1 + 1e-6)),
            'moved_max_mm': float('nan')}


def _infeasible(model: Any, situation: PlaceSituation) -> list[dict[str, Any]]:
    """Cases without a feasible path: what the retriever answers."""
    A, b, t, start = _setting(situation)
    retriever = model.retriever('lqt', **LQT)
    free = _plan(model, situation)[1].sample(t)
    i = int(round(VIA_PHASE * (t.size - 1)))
    cases = {'region containing the start': {'keep_out': [KeepOutRegion(
                 start.position + [0.01, 0.0, 0.0], radius=0.05, name='around the tool')]},
             'via-point inside a region': {
                 'via_points': [ViaPoint(free.positions[i], time=float(t[i]), name='inside')],
                 'keep_out': [KeepOutRegion(free.positions[i] + [0.0, 0.0, 0.01], radius=0.04,
                                            name='ball')]}}
    out = []
    for name, steering in cases.items():
        try:
            retriever.try_steer(0.0, A, b, state=start, **steering)
            out.append({'case': name, 'refused': False, 'answer': 'accepted'})
        except ValueError as exc:
            out.append({'case': name, 'refused': True, 'answer': str(exc)})
    return out


# ---------------------------------------------------------------------------- fold-in
def _fold(seed: int, n_demos: int, n_components: int) -> dict[str, Any]:
    """M demonstrations served, one more folded in, against a retraining on all M + 1."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 25]))
    situations = demonstration_place_situations(rng, n_demos + 1 + 5)
    demos = [approach_place_demo(s, rng=rng) for s in situations]
    old = place_dataset_from_demos(demos[:n_demos])
    new = place_dataset_from_demos(demos[n_demos:n_demos + 1])
    held = place_dataset_from_demos(demos[n_demos + 1:])
    make = partial(PoseTPGMM, n_components, covariance_type='time_coupled')
    served = make().fit(*old[:3], lengths=old[3])
    X, A, b, lengths = (np.concatenate([o, n]) for o, n in zip(old, new))
    cpu = time.process_time()
    wall = time.perf_counter()
    full = make().fit(X, A, b, lengths=lengths)
    full_cpu, full_wall = time.process_time() - cpu, time.perf_counter() - wall
    cpu = time.process_time()
    wall = time.perf_counter()
    folded = fold_in(served, old, new)            # FOLD_IN_MAX_ITER (5) iterations at most
    fold_cpu, fold_wall = time.process_time() - cpu, time.perf_counter() - wall
    held_full, held_fold = full.score(*held[:3]), folded.model.score(*held[:3])
    new_ss = list(situations[n_demos + 1:])
    return {'full_cpu_s': full_cpu, 'full_wall_s': full_wall, 'full_iter': int(full.n_iter_),
            'fold_cpu_s': fold_cpu, 'fold_wall_s': fold_wall, 'fold_iter': folded.n_iter,
            'time_ratio': fold_cpu / full_cpu, 'held_out_full': float(held_full),
            'held_out_fold': float(held_fold), 'held_out_served': float(served.score(*held[:3])),
            'score_rel': abs(held_fold - held_full) / abs(held_full),
            'reproduction_mm_full': _reproduction_mm(full, new_ss),
            'reproduction_mm_fold': _reproduction_mm(folded.model, new_ss),
            'summary': folded.summary(['robot', 'object', 'target'])}


def _reproduction_mm(model: Any, situations: Sequence[PlaceSituation]) -> float:
    errors = []
    for s in situations:
        A, b, t, start = _setting(s)
        traj = model.retriever('lqt', **LQT).path(t, A, b, start=start)
        nominal = approach_place_demo(s, variability=0.0)
        errors.append(1e3 * np.linalg.norm(traj.positions - nominal.x, axis=1).mean())
    return float(np.mean(errors))


# ---------------------------------------------------------------------------- timings
def _timings(model: Any, situation: PlaceSituation) -> dict[str, float]:
    """CPU ms per call, best of 3: plans of the whole movement, a steering re-plan."""
    A, b, t, start = _setting(situation)
    duration = float(t[-1])
    free = _plan(model, situation)[1].sample(t)
    i = int(round(VIA_PHASE * (t.size - 1)))
    via = ViaPoint(free.positions[i] + VIA_OFFSET, time=float(t[i]))
    ball = KeepOutRegion(free.positions[int(round(SPHERE_PHASE * (t.size - 1)))], radius=0.05)
    products = model.retriever('lqt').products(A, b)

    def plan(**steering: Any) -> Callable[[], object]:
        retriever = model.retriever('lqt', **LQT, **steering)
        return lambda: retriever.solve(0.0, duration, A, b, start=start, products=products)

    steered = model.retriever('lqt', **LQT, duration=duration)
    steered.step(0.0, 0.02, A, b, state=start, products=products)
    half = 0.5 * duration
    mid = steered.plan.sample(np.array([half]))
    mid_state = RobotState(mid.positions[0], mid.velocities[0], mid.orientations[0],
                           mid.angular_velocities[0])
    calls = {'plan_ms': plan(), 'plan_via_ms': plan(via_points=[via]),
             'plan_sphere_ms': plan(keep_out=[ball]),
             'steer_replan_ms': lambda: steered.try_steer(half, A, b, via_points=[via],
                                                          state=mid_state, products=products)}
    return {key: 1e3 * _per_call(call, min_time=0.2, repeat=3) for key, call in calls.items()}


# ------------------------------------------------------------------------------- runs
def _run_seed(seed: int, *, n_demos: int, n_components: int, n_new: int) -> dict[str, Any]:
    situations, demos = _situations(seed, n_demos, n_new)
    X, A, b, lengths = place_dataset_from_demos(demos)
    model = PoseTPGMM(n_components, covariance_type='time_coupled').fit(X, A, b,
                                                                        lengths=lengths)
    new = situations['new']
    via = [_via_static(model, s, o) for s in new for o in (False, True)]
    via += [_via_moving(model, s, p) for s in new for p in (MOVING_VIA_PHASE, FAST_VIA_PHASE)]
    keep = [_keep_out_static(model, s, 'sphere', r) for s in new for r in SPHERES]
    keep += [_keep_out_static(model, s, 'box') for s in new]
    keep += [_obstacle(model, s, OBSTACLE_SPEED, chase=False) for s in new]
    keep += [_obstacle(model, s, CHASER_SPEED, chase=True) for s in new[:1]]
    return {'seed': seed, 'via': via, 'keep_out': keep,
            'infeasible': _infeasible(model, new[0]),
            'fold': _fold(seed, n_demos, n_components), 'timings': _timings(model, new[0]),
            'example': _example(model, new[0])}


def _example(model: Any, situation: PlaceSituation) -> dict[str, Any]:
    """The paths the figure draws: unconstrained, with the via-point, with the sphere."""
    A, b, t, _ = _setting(situation)
    free = _plan(model, situation)[1].sample(t)
    i = int(round(VIA_PHASE * (t.size - 1)))
    via = ViaPoint(free.positions[i] + VIA_OFFSET, time=float(t[i]), name='via')
    centre = free.positions[int(round(SPHERE_PHASE * (t.size - 1)))]
    ball = KeepOutRegion(centre, radius=0.05, name='ball')
    both = _plan(model, situation, via_points=[via], keep_out=[ball])[1].sample(t)
    return {'t': t, 'free': free.positions, 'via_path': _plan(
        model, situation, via_points=[via])[1].sample(t).positions,
        'ball_path': _plan(model, situation, keep_out=[ball])[1].sample(t).positions,
        'both_path': both.positions, 'via': via.position, 'via_time': float(t[i]),
        'ball': centre, 'radius': 0.05, 'situation': situation}


def _stats(values: Sequence[float]) -> dict[str, float | int]:
    arr = np.asarray([v for v in values if np.isfinite(v)], dtype=float)
    if arr.size == 0:
        return {'mean': float('nan'), 'max': float('nan'), 'min': float('nan'), 'n': 0}
    return {'mean': float(arr.mean()), 'max': float(arr.max()), 'min': float(arr.min()),
            'n': int(arr.size)}


def _summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    via = [c for r in runs for c in r['via']]
    keep = [c for r in runs for c in r['keep_out']]
    out: dict[str, Any] = {'via': {}, 'keep_out': {}}
    for case in sorted({c['case'] for c in via}):
        cs = [c for c in via if c['case'] == case]
        out['via'][case] = {key: _stats([c.get(key, float('nan')) for c in cs]) for key in
                            ('error_mm', 'error_deg', 'moved_far_mm', 'moved_far_sd',
                             'moved_far_rms_mm', 'moved_max_mm', 'frame_moved_mm')}
    for case in dict.fromkeys(c['case'] for c in keep):
        cs = [c for c in keep if c['case'] == case]
        out['keep_out'][case] = {
            'feasible': cs[0]['feasible'], 'cases': len(cs),
            'kept_out': int(sum(c['clearance_mm'] >= 0 for c in cs)),
            **{key: _stats([c[key] for c in cs]) for key in
               ('clearance_mm', 'free_clearance_mm', 'peak_speed', 'moved_max_mm')}}
    folds = [r['fold'] for r in runs]
    out['fold'] = {key: _stats([f[key] for f in folds]) for key in
                   ('full_cpu_s', 'fold_cpu_s', 'full_wall_s', 'fold_wall_s', 'time_ratio',
                    'full_iter', 'fold_iter', 'held_out_full', 'held_out_fold',
                    'held_out_served', 'score_rel', 'reproduction_mm_full',
                    'reproduction_mm_fold')}
    out['timings'] = {key: _stats([r['timings'][key] for r in runs]) for key in runs[0]['timings']}
    out['infeasible'] = [dict(c, seed=r['seed']) for r in runs for c in r['infeasible']]
    return out


def _goals(summary: dict[str, Any], runs: list[dict[str, Any]]) -> dict[str, Any]:
    via = [c for r in runs for c in r['via'] if not c.get('limit')]
    feasible = [c for r in runs for c in r['keep_out'] if c['feasible']]
    kept = 100.0 * sum(c['clearance_mm'] >= 0 for c in feasible) / max(len(feasible), 1)
    measured = {'via_mm': max(c['error_mm'] for c in via),
                'via_deg': max((c['error_deg'] for c in via if np.isfinite(c['error_deg'])),
                               default=float('nan')),
                'keep_out_pct': kept,
                'fold_time_ratio': summary['fold']['time_ratio']['max'],
                'fold_score_rel': summary['fold']['score_rel']['max']}
    out = {}
    for key, bound in GOALS.items():
        value = measured[key]
        holds = value >= bound if key == 'keep_out_pct' else value <= bound
        out[key] = {'bound': bound, 'measured': value, 'holds': bool(np.isfinite(value) and holds),
                    'kind': 'at least' if key == 'keep_out_pct' else 'at most'}
    return out


def run_benchmark(*, seeds: Sequence[int], n_demos: int = 10, n_components: int = 12,
                  n_new: int = 4, progress: Callable[[str], None] | None = None,
                  ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run the benchmark; returns (the metrics of ``steering.json``, per-seed runs)."""
    runs = _bench.run_seeds(seeds, partial(_run_seed, n_demos=n_demos,
                                           n_components=n_components, n_new=n_new), progress)
    summary = _summarise(runs)
    metrics = {
        'description': 'Steering the learned approach-and-place skill at run time: via-points, '
                       'keep-out regions, a new demonstration folded in (issue 25).',
        'config': {'seeds': [int(s) for s in seeds], 'n_demonstrations': n_demos,
                   'n_components': n_components, 'new_situations_per_seed': n_new,
                   'lqt': LQT, 'via_phase': VIA_PHASE, 'via_offset_m': VIA_OFFSET.tolist(),
                   'via_turn_deg': math.degrees(VIA_TURN), 'moving_via_phase': MOVING_VIA_PHASE,
                   'fast_via_phase': FAST_VIA_PHASE,
                   'elsewhere_s': ELSEWHERE, 'spheres_m': list(SPHERES),
                   'box_half_extents_m': BOX.tolist(), 'obstacle_radius_m': OBSTACLE_RADIUS,
                   'obstacle_speed_m_s': OBSTACLE_SPEED, 'chaser_speed_m_s': CHASER_SPEED,
                   'control_rate_hz': CONTROL_RATE, 'tracker_rate_hz': TRACKER_RATE,
                   'python': platform.python_version(), 'numpy': np.__version__,
                   'machine': platform.machine(), 'cpus': os.cpu_count(),
                   'load_average': list(os.getloadavg()) if hasattr(os, 'getloadavg') else None},
        'units': {'error_mm': 'mm at the via-point time', 'error_deg': 'deg at the via-point time',
                  'moved_far_mm': f'mm, largest beyond {ELSEWHERE} s of the via-point',
                  'moved_far_sd': 'the same in standard deviations of the learned covariance',
                  'clearance_mm': 'mm, smallest signed distance of the path to the surface',
                  'fold': 'CPU s; held-out: mean log-likelihood per datapoint',
                  'timings': 'CPU ms per call, best of 3'},
        'summary': summary, 'goals': _goals(summary, runs),
        'cases': {'via': [dict(c, seed=r['seed']) for r in runs for c in r['via']],
                  'keep_out': [dict(c, seed=r['seed']) for r in runs for c in r['keep_out']],
                  'fold': [dict(r['fold'], seed=r['seed']) for r in runs]},
    }
    return metrics, runs


# ------------------------------------------------------------------------------- text
def format_table(metrics: dict[str, Any]) -> str:
    """Via-points, keep-out regions, the fold-in, timings and goals as text."""
    s = metrics['summary']
    lines = [f'{"via-point":<20}{"error mm":>18}{"error deg":>18}{"moved far mm":>18}'
             f'{"moved far sd":>18}{"moved max mm":>16}']
    for case, v in s['via'].items():
        lines.append(f'{case:<20}{_mm(v["error_mm"]):>18}{_mm(v["error_deg"], ".2f"):>18}'
                     f'{_mm(v["moved_far_mm"]):>18}{_mm(v["moved_far_sd"], ".2f"):>18}'
                     f'{_mm(v["moved_max_mm"], ".0f"):>16}')
    lines += ['', f'{"keep-out":<36}{"kept out":>10}{"clearance mm":>22}{"free mm":>10}'
                  f'{"peak m/s":>10}{"moved max mm":>14}']
    for case, k in s['keep_out'].items():
        tag = '' if k['feasible'] else ' (no path)'
        lines.append(f'{case + tag:<36}{k["kept_out"]:>5}/{k["cases"]:<4}'
                     f'{_mm(k["clearance_mm"]):>22}{k["free_clearance_mm"]["mean"]:>10.1f}'
                     f'{k["peak_speed"]["max"]:>10.3f}{k["moved_max_mm"]["mean"]:>14.0f}')
    for c in s['infeasible']:
        lines.append(f'  seed {c["seed"]} {c["case"]}: '
                     f'{"refused" if c["refused"] else "ACCEPTED"}: {c["answer"]}')
    f = s['fold']
    lines += ['', f'new demonstration folded in: {f["fold_cpu_s"]["mean"]:.2f} s CPU '
                  f'({f["fold_iter"]["mean"]:.0f} EM iterations) against a retraining with the '
                  f'same K: {f["full_cpu_s"]["mean"]:.2f} s ({f["full_iter"]["mean"]:.0f} '
                  f'iterations); ratio {f["time_ratio"]["mean"]:.3f} (worst '
                  f'{f["time_ratio"]["max"]:.3f})',
              f'  held-out log-likelihood per datapoint: folded {f["held_out_fold"]["mean"]:.3f}, '
              f'retrained {f["held_out_full"]["mean"]:.3f}, served before '
              f'{f["held_out_served"]["mean"]:.3f} (worst relative difference '
              f'{f["score_rel"]["max"]:.4f}); LQT in new situations: folded '
              f'{f["reproduction_mm_fold"]["mean"]:.1f} mm, retrained '
              f'{f["reproduction_mm_full"]["mean"]:.1f} mm']
    t = {key: v['mean'] for key, v in s['timings'].items()}
    lines += ['', f'LQT plan of the whole movement (CPU): {t["plan_ms"]:.1f} ms; with a '
                  f'via-point {t["plan_via_ms"]:.1f} ms; with a sphere {t["plan_sphere_ms"]:.1f} '
                  f'ms; a steering re-plan from the middle {t["steer_replan_ms"]:.1f} ms',
              '', 'goals:']
    for key, g in metrics['goals'].items():
        verdict = 'holds' if g['holds'] else 'DOES NOT HOLD'
        lines.append(f"  {key} {g['kind']} {g['bound']:g}: {g['measured']:.3f} -> {verdict}")
    return '\n'.join(lines)


def _mm(stat: dict[str, Any], fmt: str = '.1f') -> str:
    if not stat.get('n'):
        return '-'
    return f"{format(stat['mean'], fmt)} (max {format(stat['max'], fmt)})"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python benchmarks/bench_steering.py``."""
    args, metrics, runs, start = _bench.place_main(
        'bench_steering.py', __doc__, argv, results='steering.json', n_new=4,
        n_new_help='new situations per seed', run_benchmark=run_benchmark,
        format_table=format_table, seeds=3)
    written = [] if args.no_figures else [_figure(runs[0]['example'], args.out)]
    written.append(_bench.write_json(args.out / 'steering.json', metrics))
    print('\nwrote ' + ', '.join(str(p) for p in written)
          + f' in {time.perf_counter() - start:.1f} s')
    return 0


# ----------------------------------------------------------------------------- figure
def _figure(example: dict[str, Any], out: Path) -> Path:
    from matplotlib.patches import Circle
    fig, axes = _bench.pyplot().subplots(1, 2, figsize=(13, 5.4))
    paths = (('free', 'learned (no steering)', 'k', ':'),
             ('via_path', 'via-point', '#1f77b4', '-'),
             ('ball_path', 'keep-out sphere', '#d62728', '-'),
             ('both_path', 'both', '#2ca02c', '--'))
    t = example['t']
    for key, label, colour, style in paths:
        p = example[key]
        axes[0].plot(p[:, 0], p[:, 1], color=colour, linestyle=style, label=label, lw=1.5)
        axes[1].plot(t, p[:, 2], color=colour, linestyle=style, label=label, lw=1.5)
    ball, via, radius = example['ball'], example['via'], example['radius']
    axes[0].add_patch(Circle(ball[:2], radius, color='#d62728', alpha=0.25))
    axes[0].plot(*via[:2], 'o', color='#1f77b4', ms=8, label='via-point')
    s = example['situation']
    axes[0].plot(s.obj.x, s.obj.y, 's', color='#8c6d3f', ms=9, label='object')
    axes[0].plot(s.target.x, s.target.y, 'D', color='#3f6d8c', ms=8, label='target')
    axes[0].set_aspect('equal', adjustable='datalim')
    axes[0].set_xlabel('x [m]')
    axes[0].set_ylabel('y [m]')
    axes[0].set_title('top view (sphere: 5 cm keep-out at its centre height)', fontsize=9)
    axes[1].axvline(example['via_time'], color='#1f77b4', alpha=0.4)
    axes[1].plot(example['via_time'], via[2], 'o', color='#1f77b4', ms=8)
    axes[1].set_xlabel('movement time [s]')
    axes[1].set_ylabel('z [m]')
    axes[1].set_title('height along the movement', fontsize=9)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc='best')
    fig.suptitle('Steering the learned approach-and-place skill: a via-point 5 cm above and '
                 '3 cm beside the carry, a keep-out sphere on it (LQT, speed <= 0.5 m/s)',
                 fontsize=10)
    return _bench.save_figure(fig, out / 'steering_example.png', (0, 0, 1, 0.94))


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
