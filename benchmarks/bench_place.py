"""``benchmarks/bench_place.py``: learned tool orientation on the three-frame approach-and-place
task.

For every seed: M demonstrations (:func:`~tp_gmm_core.tasks.demonstration_place_situations`,
:func:`~tp_gmm_core.tasks.approach_place_demo`, human-like variability) train

* ``PoseTPGMM time-coupled``: :class:`~tp_gmm_core.PoseTPGMM` with
  ``covariance_type='time_coupled'`` (position and orientation independent given time);
* ``PoseTPGMM full``: the same with full 7 x 7 covariances (Zeestraten et al.);
* ``robot frame only``: ``PoseTPGMM`` given the robot frame alone (no task parameters);
* ``TP-GMM position only``: :class:`~tp_gmm_core.TPGMM` on ``[t, x, y, z]`` with the same
  frames (positions only, the reference for the position error).

Each model is reproduced by its retrievals (:data:`ROWS`, :mod:`tp_gmm_core.retrieval`): GMR on
time (``product-gmr``, the paper; ``gmr-product`` for TP-GMM), from the retrieved start as in
the paper, and optimal control (``lqt``: the GMR Gaussians tracked by a double integrator with
the reproducer's speed bounds, starting at the demonstrations' nominal start pose), with and
without frame relevance (``lqt eq5``: the paper's Eq. 5 products tracked). Situations: the
demonstrated ones, new ones
(:func:`~tp_gmm_core.tasks.new_place_situations`: object and target beyond the demonstrated
positions by 8-20 cm, yaws beyond the demonstrated ones by 14-57 deg, the turn from object to
target within the demonstrated 90 deg), a second new set whose turns reach 180 deg (never
demonstrated), and the new situations with the **target moving during the carry** (5 cm and
12 deg, reproduced tick by tick as the reproducer does: re-planned from the last command
whenever the tracker reports the target). Errors are against the nominal motion of each
situation (the task without variability): the position error (mm) and the orientation error
(deg, the rotation angle between the reproduced and the nominal tool orientation), each
averaged over the motion; the largest orientation error along the motion; the peak speed of
the path; and, with the moving target, the placement error at the release against the
nominal placement on the moved target. Figures are means +- standard errors over seeds (each
seed: the mean over its situations).

Timings, in the same run: the products for P = 3 (:meth:`PoseTPGMM.product`, frames validated
or not) next to the Euclidean Eq. 5 products of the position-only TP-GMM of the same K, one
GMR step with cached products, a whole reproduction, an LQT plan over the whole movement and
a re-plan from its middle. Writes ``place_benchmark.png``, ``place_errors_along_motion.png``
and ``place_metrics.json`` to the output folder (default ``results/``).
"""
from __future__ import annotations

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
from tp_gmm_core.pose_tpgmm import PoseTPGMM
from tp_gmm_core.retrieval import RobotState
from tp_gmm_core.retrieval.lqt import DEFAULT_CONTROL_WEIGHT, HANDOVER_CONTROL_WEIGHT
from tp_gmm_core.tasks.approach_place import (
    PLACE_AREA,
    PlaceSituation,
    TablePose,
    approach_place_demo,
    demonstration_place_situations,
    new_place_situations,
    place_dataset_from_demos,
)
from tp_gmm_core.tpgmm import TPGMM

import _bench
from bench_core import _per_call

__all__ = ['GOALS', 'MODELS', 'PHASES', 'RETRIEVALS', 'ROWS', 'format_table', 'main',
           'run_benchmark']

MODELS: dict[str, tuple[Callable[[int], Any], tuple[int, ...]]] = {
    'PoseTPGMM time-coupled': (lambda k: PoseTPGMM(k, covariance_type='time_coupled'), (0, 1, 2)),
    'PoseTPGMM full': (lambda k: PoseTPGMM(k), (0, 1, 2)),
    'robot frame only': (lambda k: PoseTPGMM(k, covariance_type='time_coupled'), (0,)),
    'TP-GMM position only': (lambda k: TPGMM(k), (0, 1, 2)),
}
"""Name -> (model factory given K, frames it is given)."""
MAX_SPEED, MAX_ANGULAR_SPEED = _bench.MAX_SPEED, _bench.MAX_ANGULAR_SPEED
_BOUNDS = {'max_speed': MAX_SPEED, 'max_angular_speed': MAX_ANGULAR_SPEED}
RETRIEVALS: dict[str, tuple[str, dict[str, Any]]] = {
    'product-gmr': ('product-gmr', {}),
    'gmr-product': ('gmr-product', {}),
    'lqt': ('lqt', {**_BOUNDS, 'control_weight': HANDOVER_CONTROL_WEIGHT}),
    'lqt eq5': ('lqt', {**_BOUNDS, 'control_weight': HANDOVER_CONTROL_WEIGHT,
                        'frame_relevance': 0.0}),
    'lqt r=3': ('lqt', {**_BOUNDS, 'control_weight': DEFAULT_CONTROL_WEIGHT}),
}
"""Name -> (retrieval method, its options): ``'lqt'`` as the place task's configuration
serves it (``lqt_control_weight`` :data:`~tp_gmm_core.retrieval.lqt.HANDOVER_CONTROL_WEIGHT`,
frame relevance :data:`~tp_gmm_core.retrieval.lqt.DEFAULT_FRAME_RELEVANCE`), ``'lqt eq5'``
tracking the paper's Eq. 5 products (no frame relevance), ``'lqt r=3'`` with the library's
default control weight (:data:`~tp_gmm_core.retrieval.lqt.DEFAULT_CONTROL_WEIGHT`)."""
ROWS = (('PoseTPGMM time-coupled', 'product-gmr'), ('PoseTPGMM time-coupled', 'lqt'),
        ('PoseTPGMM time-coupled', 'lqt eq5'), ('PoseTPGMM time-coupled', 'lqt r=3'),
        ('PoseTPGMM full', 'product-gmr'),
        ('PoseTPGMM full', 'lqt'), ('robot frame only', 'product-gmr'),
        ('TP-GMM position only', 'product-gmr'), ('TP-GMM position only', 'gmr-product'),
        ('TP-GMM position only', 'lqt'))
"""(model, retrieval) pairs measured, one row each."""
MAIN = 'PoseTPGMM time-coupled | lqt'
"""The pose model the reproducer serves by default (its retrieval too)."""
PAPER = 'PoseTPGMM time-coupled | product-gmr'
REFERENCE = 'TP-GMM position only | product-gmr'
GOALS = {'pos_mm_new': 20.0, 'ori_max_deg_new': 10.0, 'ori_deg_new': 3.0,
         'place_mm_moved': 5.0, 'place_deg_moved': 1.0}
"""Issue 21's goals for the served model (:data:`MAIN`): upper bounds, new situations."""
PHASES = (0.0, 0.25, 0.35, 0.42, 0.52, 0.78, 0.88, 1.0)
"""Phase boundaries of the task (fractions of the duration), for the figure."""
RELEASE = 0.88
"""Fraction of the movement at which the object is released on the target."""
TARGET_MOVE = (0.45, 0.70, np.array([0.05, -0.04]), np.deg2rad(12.0))
"""The moving target: from this fraction to that, by this offset (m) and this turn (rad)."""
CONTROL_RATE, TRACKER_RATE = 50.0, 12.5
"""Ticks and target poses per second of the moving-target reproductions (Hz)."""
_SETS = ('demo', 'new', 'turns')
_METRICS = ('pos_mm', 'ori_deg', 'ori_max_deg', 'peak_speed', 'peak_angular_speed')
_COLOURS = {'PoseTPGMM time-coupled': '#d62728', 'PoseTPGMM full': '#1f77b4',
            'robot frame only': '#7f7f7f', 'TP-GMM position only': '#2ca02c'}


def row_name(model: str, retrieval: str) -> str:
    return f'{model} | {retrieval}'


def _errors(traj: Any, nominal: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """Position error (T,) in mm and orientation error (T,) in deg (None without orientation)."""
    pos = 1e3 * np.linalg.norm(traj.positions - nominal.x, axis=1)
    if traj.orientations is None:
        return pos, None
    return pos, np.rad2deg(quat.angle_between(traj.orientations, nominal.q))


def _retrieve(model: Any, retrieval: str, frames: tuple[int, ...], situation: PlaceSituation,
              nominal: Any) -> Any:
    """The row's trajectory at the nominal times (LQT from the nominal start pose)."""
    method, options = RETRIEVALS[retrieval]
    A, b = situation.frames()
    start = None
    if method == 'lqt':
        start = RobotState(nominal.x[0], orientation=nominal.q[0] if 'poses' in
                           model.capabilities else None)
    return model.retriever(method, **options).path(nominal.t, A[list(frames)], b[list(frames)],
                                                   start=start)


def _speeds(traj: Any) -> tuple[float, float]:
    dt = np.diff(traj.t)
    lin = float(np.max(np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) / dt))
    if traj.orientations is None:
        return lin, float('nan')
    ang = quat.angle_between(traj.orientations[:-1], traj.orientations[1:]) / dt
    return lin, float(np.max(ang))


def _evaluate(model: Any, retrieval: str, frames: tuple[int, ...],
              situations: Sequence[PlaceSituation], nominals: Sequence[Any]) -> dict[str, list]:
    keys = (*_METRICS, 'pos_curve', 'ori_curve', 'paths')
    out: dict[str, list] = {key: [] for key in keys}
    for s, nom in zip(situations, nominals):
        traj = _retrieve(model, retrieval, frames, s, nom)
        pos, ori = _errors(traj, nom)
        out['pos_mm'].append(float(pos.mean()))
        out['pos_curve'].append(pos)
        out['paths'].append(traj.means)
        lin, ang = _speeds(traj)
        out['peak_speed'].append(lin)
        if ori is not None:
            out['ori_deg'].append(float(ori.mean()))
            out['ori_max_deg'].append(float(ori.max()))
            out['ori_curve'].append(ori)
            out['peak_angular_speed'].append(ang)
    return out


def _moved_target(situation: PlaceSituation, s: float) -> PlaceSituation:
    """The situation at movement fraction ``s`` with the target moving (:data:`TARGET_MOVE`)."""
    lo, hi, offset, turn = TARGET_MOVE
    w = float(np.clip((s - lo) / (hi - lo), 0.0, 1.0))
    w = w * w * (3 - 2 * w)
    t = situation.target
    return PlaceSituation(situation.obj, TablePose(t.x + w * offset[0], t.y + w * offset[1],
                                                   t.yaw + w * turn, t.height))


def _reproduce_moving(model: Any, retrieval: str, frames: tuple[int, ...],
                      situation: PlaceSituation, duration: float) -> dict[str, Any]:
    """Tick by tick, as the reproducer: the target moves during the carry (a tracker at
    :data:`TRACKER_RATE`), the retrieval steps from the last command's state; returns the
    commanded path and its placement error at the release against the moved target."""
    method, options = RETRIEVALS[retrieval]
    retriever = model.retriever(method, **options, **({'duration': duration}
                                                      if method == 'lqt' else {}))
    h = 1.0 / CONTROL_RATE
    final = _moved_target(situation, 1.0)
    nominal = approach_place_demo(final, variability=0.0)
    pose = 'poses' in model.capabilities
    state = RobotState(nominal.x[0], orientation=nominal.q[0] if pose else None)
    per_pose = max(1, int(round(CONTROL_RATE / TRACKER_RATE)))
    positions, orientations = [], []
    current, products = None, None
    for i, t in enumerate(np.arange(0.0, duration + 1e-9, h)):
        if current is None or i % per_pose == 0:
            A, b = _moved_target(situation, t / duration).frames()
            current = (A[list(frames)], b[list(frames)])
            products = retriever.products(*current)
        step = retriever.step(t, h, *current, state=state, products=products)
        positions.append(step.positions[0])
        q = None if step.orientations is None else step.orientations[0]
        orientations.append(q)
        state = RobotState(step.positions[1], step.velocities[0], None if q is None else
                           step.orientations[1],
                           None if q is None else step.angular_velocities[0])
    release = int(round(RELEASE * duration / h))
    place = 1e3 * float(np.linalg.norm(positions[release] - _nominal_at(nominal, release * h)))
    out = {'place_mm': place, 'path': np.array(positions)}
    if pose:
        q_nom = _nominal_q_at(nominal, release * h)
        out['place_deg'] = float(np.rad2deg(quat.angle_between(orientations[release], q_nom)))
    return out


def _nominal_at(nominal: Any, t: float) -> np.ndarray:
    return np.array([np.interp(t, nominal.t, nominal.x[:, i]) for i in range(3)])


def _nominal_q_at(nominal: Any, t: float) -> np.ndarray:
    i = int(np.clip(np.searchsorted(nominal.t, t), 0, len(nominal.t) - 1))
    return nominal.q[i]


def _situations(seed: int, n_demos: int, n_new: int) -> tuple[dict[str, list], list]:
    demo_ss, new_ss, turn_ss = np.random.SeedSequence(seed).spawn(3)
    rng = np.random.default_rng(demo_ss)
    demonstrated = demonstration_place_situations(rng, n_demos)
    demos = [approach_place_demo(s, rng=rng) for s in demonstrated]
    return {'demo': demonstrated,
            'new': new_place_situations(demonstrated, n_new, np.random.default_rng(new_ss)),
            'turns': new_place_situations(demonstrated, n_new, np.random.default_rng(turn_ss),
                                          max_relative_yaw=None)}, demos


def _fit(name: str, n_components: int, X: np.ndarray, A: np.ndarray, b: np.ndarray,
         lengths: np.ndarray) -> tuple[Any, dict[str, Any]]:
    make, frames = MODELS[name]
    data = X if 'poses' in make(1).capabilities else X[:, :4]
    idx = list(frames)
    start = time.perf_counter()
    try:
        model = make(n_components).fit(data, A[:, idx], b[:, idx], lengths=lengths)
    except ValueError as exc:           # a fit that fails is reported, never hidden
        return None, {'failed': str(exc)}
    return model, {'failed': None, 'fit_s': time.perf_counter() - start,
                   'n_iter': model.n_iter_}


def _run_seed(seed: int, *, n_demos: int, n_components: int, n_new: int) -> dict[str, Any]:
    situations, demos = _situations(seed, n_demos, n_new)
    X, A, b, lengths = place_dataset_from_demos(demos)
    nominal = {key: [approach_place_demo(s, variability=0.0) for s in ss]
               for key, ss in situations.items()}
    duration = float(nominal['new'][0].t[-1])
    run: dict[str, Any] = {'seed': seed, 'situations': situations, 'nominal': nominal,
                           'rows': {}}
    fitted = {name: _fit(name, n_components, X, A, b, lengths) for name in MODELS}
    for model_name, retrieval in ROWS:
        model, rec = fitted[model_name]
        rec = dict(rec)
        if model is not None:
            frames = MODELS[model_name][1]
            for key in _SETS:
                rec[key] = _evaluate(model, retrieval, frames, situations[key], nominal[key])
            if model_name != 'robot frame only':
                rec['moved'] = [_reproduce_moving(model, retrieval, frames, s, duration)
                                for s in situations['new']]
        run['rows'][row_name(model_name, retrieval)] = rec
    main, ref = fitted['PoseTPGMM time-coupled'][0], fitted['TP-GMM position only'][0]
    if main is not None and ref is not None:
        run['timings'] = _timings(main, ref, situations['new'][0], nominal['new'][0].t)
    return run


def _timings(model: PoseTPGMM, reference: TPGMM, situation: PlaceSituation,
             t: np.ndarray) -> dict[str, float]:
    """Seconds per call, best of 3 repeats (see bench_core), in us (reproduce and plans in
    ms)."""
    A, b = situation.frames()
    products, ref_products = model.product(A, b), reference.product(A, b)
    obj = situation.obj
    moved = PlaceSituation(TablePose(obj.x + 0.002, obj.y, obj.yaw + 0.01, obj.height),
                           situation.target).frames()
    lqt = model.retriever('lqt', **RETRIEVALS['lqt'][1])
    start = RobotState([0.35, 0.0, 0.45], orientation=products.means[0, 4:])
    half = 0.5 * float(t[-1])
    calls = {
        'product_us': lambda: model.product(A, b),
        'product_unchecked_us': lambda: model.product(A, b, validate=False),
        'product_warm_us': lambda: model.product(*moved, validate=False, init=products),
        'tpgmm_product_us': lambda: reference.product(A, b),
        'gmr_step_us': lambda: products.condition([0], t[100:101]),
        'tpgmm_gmr_step_us': lambda: ref_products.condition([0], t[100:101]),
    }
    out = {key: 1e6 * _per_call(call, min_time=0.2, repeat=3) for key, call in calls.items()}
    out['reproduce_ms'] = 1e3 * _per_call(lambda: model.reproduce(t, A, b), min_time=0.2, repeat=3)
    out['lqt_plan_ms'] = 1e3 * _per_call(
        lambda: lqt.solve(0.0, float(t[-1]), A, b, start=start, products=products),
        min_time=0.2, repeat=3)
    out['lqt_replan_ms'] = 1e3 * _per_call(
        lambda: lqt.solve(half, float(t[-1]), A, b, start=start, products=products),
        min_time=0.2, repeat=3)
    return out


def _mean_se(values: Sequence[float]) -> dict[str, float | int]:
    arr = np.asarray([v for v in values if np.isfinite(v)], dtype=float)
    if arr.size == 0:
        return {'mean': float('nan'), 'se': float('nan'), 'n': 0}
    se = float(arr.std(ddof=1) / np.sqrt(arr.size)) if arr.size > 1 else 0.0
    return {'mean': float(arr.mean()), 'se': se, 'n': int(arr.size)}


def _summarise_row(name: str, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One row: mean +- s.e. over seeds of the per-seed means, and the per-seed values."""
    ok = [(r['seed'], r['rows'][name]) for r in runs if not r['rows'][name]['failed']]
    summary: dict[str, Any] = {'fit_s': _mean_se([m['fit_s'] for _, m in ok])}
    per_seed: dict[str, Any] = {str(seed): {} for seed, _ in ok}
    for key in _SETS:
        for metric in _METRICS:
            means = [np.mean(m[key][metric]) for _, m in ok if m[key][metric]]
            summary[f'{metric}_{key}'] = _mean_se(means)
            for seed, m in ok:
                per_seed[str(seed)][f'{metric}_{key}'] = m[key][metric]
    for metric in ('place_mm', 'place_deg'):
        means = [np.mean([c[metric] for c in m['moved']]) for _, m in ok
                 if 'moved' in m and metric in m['moved'][0]]
        summary[f'{metric}_moved'] = _mean_se(means)
        summary[f'{metric}_moved_worst'] = max(
            (c[metric] for _, m in ok for c in m.get('moved', ()) if metric in c),
            default=float('nan'))
    failures = [{'seed': r['seed'], 'error': r['rows'][name]['failed']}
                for r in runs if r['rows'][name]['failed']]
    return {'summary': summary, 'per_seed': per_seed, 'failures': failures}


def _goals(rows: dict[str, Any]) -> dict[str, Any]:
    """Issue 21's goals, measured on the served model (:data:`MAIN`)."""
    s = rows[MAIN]['summary']
    out = {}
    for key, bound in GOALS.items():
        measured = s[key]['mean'] if key in s and 'mean' in s[key] else float('nan')
        out[key] = {'at_most': bound, 'measured': measured,
                    'holds': bool(np.isfinite(measured) and measured <= bound)}
    peak = s['peak_speed_new']['mean']
    out['peak_speed_within_bound'] = {'at_most': MAX_SPEED, 'measured': peak,
                                      'holds': bool(peak <= MAX_SPEED * (1 + 1e-6))}
    return out


def run_benchmark(*, seeds: Sequence[int], n_demos: int = 10, n_components: int = 12,
                  n_new: int = 5, progress: Callable[[str], None] | None = None,
                  ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run the benchmark; returns (the metrics written to ``place_metrics.json``, per-seed runs).

    Parameters
    ----------
    seeds : sequence of int
        One run per seed, which draws the demonstrated situations, their demonstrations and
        the two sets of new situations (three independent streams spawned from the seed).
    n_demos, n_components : int
        M demonstrations and K components of every model.
    n_new : int
        New situations per seed in each of the two new sets, both beyond the demonstrated
        positions and yaws (``'new'``: a turn from the object's yaw to the target's of at most
        90 deg, as demonstrated; ``'turns'``: up to 180 deg, turns never demonstrated); the
        ``'new'`` ones are also reproduced with the target moving.
    progress : callable, optional
        Called with a line of text after each seed.
    """
    runs = _bench.run_seeds(seeds, partial(_run_seed, n_demos=n_demos, n_components=n_components,
                                           n_new=n_new), progress)
    timing_runs = [r['timings'] for r in runs if 'timings' in r]
    timings = {key: _mean_se([t[key] for t in timing_runs]) for key in timing_runs[0]} \
        if timing_runs else {}
    rows = {row_name(m, r): _summarise_row(row_name(m, r), runs) for m, r in ROWS}
    area = {k: list(getattr(PLACE_AREA, k))
            for k in ('object_x', 'object_y', 'target_x', 'target_y', 'yaw')}
    metrics = {
        'description': 'Learned tool orientation (PoseTPGMM on R^4 x S^3) on the three-frame '
                       'approach-and-place task (tp_gmm_core.tasks.approach_place), every '
                       'retrieval (tp_gmm_core.retrieval).',
        'config': {'seeds': [int(s) for s in seeds], 'n_demonstrations': n_demos,
                   'n_components': n_components, 'new_situations_per_set_and_seed': n_new,
                   'demonstrated_area': area, 'retrievals': {k: [m, o] for k, (m, o)
                                                             in RETRIEVALS.items()},
                   'target_move': {'from': TARGET_MOVE[0], 'to': TARGET_MOVE[1],
                                   'offset_m': TARGET_MOVE[2].tolist(),
                                   'turn_deg': float(np.rad2deg(TARGET_MOVE[3]))},
                   'control_rate_hz': CONTROL_RATE, 'tracker_rate_hz': TRACKER_RATE,
                   'python': platform.python_version(), 'numpy': np.__version__,
                   'machine': platform.machine(), 'cpus': os.cpu_count(),
                   'load_average': list(os.getloadavg()) if hasattr(os, 'getloadavg') else None},
        'sets': {'demo': 'the demonstrated situations',
                 'new': 'new positions and yaws, turns within 90 deg',
                 'turns': 'new positions and yaws, turns up to 180 deg (never demonstrated)',
                 'moved': "the 'new' situations with the target moving during the carry"},
        'units': {'pos_mm': 'mm, mean over the motion', 'ori_deg': 'deg, mean over the motion',
                  'ori_max_deg': 'deg, largest along the motion', 'fit_s': 's',
                  'peak_speed': 'm/s', 'peak_angular_speed': 'rad/s',
                  'place_mm': 'mm at the release, against the nominal placement on the moved '
                              'target', 'place_deg': 'deg, the same',
                  'timings': 'us per call (reproduce and plans: ms)'},
        'rows': rows, 'timings': timings, 'goals': _goals(rows),
    }
    return metrics, runs


def _cell(s: dict[str, Any], fmt: str) -> str:
    if not s.get('n'):
        return f'{"-":>13}'
    return f"{format(s['mean'], fmt)}+-{format(s['se'], fmt)}".rjust(13)


_COLUMNS = (('pos_mm_demo', 'pos demo', '.1f'), ('pos_mm_new', 'pos new', '.1f'),
            ('ori_deg_new', 'ori new', '.2f'), ('ori_max_deg_new', 'ori new max', '.1f'),
            ('ori_deg_turns', 'ori turns', '.2f'), ('peak_speed_new', 'peak m/s', '.2f'),
            ('place_mm_moved', 'place mm', '.1f'), ('place_deg_moved', 'place deg', '.2f'))


def _timing_lines(metrics: dict[str, Any]) -> list[str]:
    t = {key: v['mean'] for key, v in metrics['timings'].items()}
    k = metrics['config']['n_components']
    ratio = t['product_us'] / t['tpgmm_product_us']
    step_ratio = t['gmr_step_us'] / t['tpgmm_gmr_step_us']
    return [f"products, P = 3, K = {k}: {t['product_us']:.0f} us (frames validated), "
            f"{t['product_unchecked_us']:.0f} us (validate=False), {t['product_warm_us']:.0f} us "
            "(warm start, a frame moved by 2 mm and 0.6 deg)",
            f"  the Euclidean Eq. 5 products of the position-only TP-GMM, same run: "
            f"{t['tpgmm_product_us']:.0f} us (the manifold products take x{ratio:.1f}; goal "
            "x3 at most)",
            f"GMR step with cached products: {t['gmr_step_us']:.0f} us (position-only TP-GMM: "
            f"{t['tpgmm_gmr_step_us']:.0f} us, x{step_ratio:.1f}); reproduce(), T = 201: "
            f"{t['reproduce_ms']:.1f} ms",
            f"LQT plan of the whole movement (pose, 50 knots/s): {t['lqt_plan_ms']:.1f} ms; "
            f"a re-plan from its middle: {t['lqt_replan_ms']:.1f} ms"]


def format_table(metrics: dict[str, Any]) -> str:
    """The results as a text table (mean +- standard error over seeds), timings, the goals."""
    width = 44
    lines = [f'{"model | retrieval":<{width}}' + ''.join(f'{c[1]:>14}' for c in _COLUMNS)]
    for name, rec in metrics['rows'].items():
        cells = ''.join(' ' + _cell(rec['summary'].get(key, {}), fmt) for key, _, fmt in _COLUMNS)
        lines.append(f'{name:<{width}}' + cells)
    if metrics['timings']:
        lines += [''] + _timing_lines(metrics)
    lines += ['', f'goals ({MAIN}, new situations):']
    for key, goal in metrics['goals'].items():
        verdict = 'holds' if goal['holds'] else 'DOES NOT HOLD'
        lines.append(f"  {key} <= {goal['at_most']:g}: {goal['measured']:.2f} -> {verdict}")
    return '\n'.join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python benchmarks/bench_place.py``."""
    args, metrics, runs, start = _bench.place_main(
        'bench_place.py', __doc__, argv, results='place_metrics.json', n_new=5,
        n_new_help='new situations per set and seed', run_benchmark=run_benchmark,
        format_table=format_table)
    written = [] if args.no_figures else [_figure(runs, metrics, args.out),
                                          _errors_figure(runs, metrics, args.out)]
    written.append(_bench.write_json(args.out / 'place_metrics.json', metrics))
    elapsed = time.perf_counter() - start
    print('\nwrote ' + ', '.join(str(p) for p in written) + f' in {elapsed:.1f} s')
    return 0


# ---------------------------------------------------------------------------------- figure
def _draw_pose(ax: Any, pose: Any, colour: str, label: str) -> None:
    from matplotlib.patches import Polygon
    half = np.array([[-0.03, -0.02], [0.03, -0.02], [0.03, 0.02], [-0.03, 0.02]])
    corners = half @ pose.rotation[:2, :2].T + [pose.x, pose.y]
    ax.add_patch(Polygon(corners, closed=True, facecolor=colour, edgecolor='k', alpha=0.45,
                         label=label))
    tip = (pose.x + 0.06 * np.cos(pose.yaw), pose.y + 0.06 * np.sin(pose.yaw))
    ax.annotate('', xy=tip, xytext=(pose.x, pose.y), arrowprops=dict(arrowstyle='->', lw=1.0))


def _tool_axes(ax: Any, path: np.ndarray, colour: str, every: int = 12) -> None:
    """The tool's x axis (top view) at every ``every``-th step: how the orientation turns."""
    idx = np.arange(0, len(path), every)
    x_axis = quat.to_rotation_matrix(path[idx, 3:7])[:, :, 0]
    ax.quiver(path[idx, 0], path[idx, 1], x_axis[:, 0], x_axis[:, 1], color=colour, angles='xy',
              scale_units='xy', scale=25, width=0.004, alpha=0.9)


_STYLES = {'product-gmr': '--', 'gmr-product': ':', 'lqt': '-', 'lqt eq5': '-.',
           'lqt r=3': (0, (5, 1, 1, 1))}


def _row_colour(name: str) -> str:
    return _COLOURS[name.split(' | ')[0]]


def _row_style(name: str) -> str:
    return _STYLES[name.split(' | ')[1]]


def _top_view(ax: Any, run: dict[str, Any]) -> None:
    from matplotlib.lines import Line2D
    s, nom = run['situations']['new'][0], run['nominal']['new'][0]
    for d in run['situations']['demo']:
        ax.plot(d.obj.x, d.obj.y, '+', color='#8c6d3f', markersize=9)
        ax.plot(d.target.x, d.target.y, 'x', color='#3f6d8c', markersize=7)
    _draw_pose(ax, s.obj, '#ebc88c', 'new object')
    _draw_pose(ax, s.target, '#8cc4eb', 'new target')
    ax.plot(nom.x[:, 0], nom.x[:, 1], color='k', linestyle=':', linewidth=1.5)
    _tool_axes(ax, np.c_[nom.x, nom.q], 'k')
    for name in (PAPER, MAIN):
        rec = run['rows'][name]
        if not rec['failed']:
            path = rec['new']['paths'][0]
            label = f"{name}: {rec['new']['ori_deg'][0]:.1f} deg, {rec['new']['pos_mm'][0]:.0f} mm"
            ax.plot(path[:, 0], path[:, 1], color='#1f77b4' if name == PAPER else '#d62728',
                    linewidth=1.6, label=label)
            if name == MAIN:
                _tool_axes(ax, path, '#d62728')
    ax.set_title(f'a new situation (seed {run["seed"]}; object yaw {np.degrees(s.obj.yaw):.0f} '
                 f'deg, target {np.degrees(s.target.yaw):.0f} deg)\narrows: tool x axis, '
                 'black = nominal', fontsize=9)
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x, robot frame [m]')
    ax.set_ylabel('y, robot frame [m]')
    ax.grid(True, alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color='k', linestyle=':', label='nominal motion'),
                Line2D([], [], color='#8c6d3f', marker='+', linestyle='',
                       label='demonstrated objects (+)'),
                Line2D([], [], color='#3f6d8c', marker='x', linestyle='',
                       label='demonstrated targets (x)')]
    ax.legend(handles=handles, fontsize=7, loc='best', framealpha=0.85)


def _error_curves(ax: Any, runs: list[dict[str, Any]], key: str, unit: str, title: str,
                  n_new: int, rows: Sequence[str]) -> None:
    """Mean error over normalised time in new situations, per row (the baseline off scale)."""
    frac = runs[0]['nominal']['new'][0].t / runs[0]['nominal']['new'][0].t[-1]
    top = 0.0
    for name in rows:
        curves = [c for r in runs if not r['rows'][name]['failed']
                  for c in r['rows'][name]['new'][key]]
        if not curves:
            continue
        mean_curve = np.mean(curves, axis=0)
        label = name
        if name.startswith('robot frame only'):       # far off: drawn, the scale ignores it
            label = f'{name} (mean {mean_curve.mean():.0f} {unit}, off scale)'
        else:
            top = max(top, float(mean_curve.max()))
        ax.plot(frac, mean_curve, color=_row_colour(name), linestyle=_row_style(name),
                linewidth=1.5, label=label)
    for i, (lo, hi) in enumerate(zip(PHASES[:-1], PHASES[1:])):
        ax.axvspan(lo, hi, color='0.9' if i % 2 else 'white', zorder=0)
    ax.set_title(f'{title} in new situations, mean over {len(runs)} seeds x {n_new} situations\n'
                 '(bands: phases of the task; dashed: GMR, solid: LQT)', fontsize=9)
    ax.set_xlabel('fraction of the motion')
    ax.set_ylabel(unit)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6.5, loc='upper right')
    ax.set_ylim(0, 1.3 * top if top > 0 else None)


def _figure(runs: list[dict[str, Any]], metrics: dict[str, Any], out: Path) -> Path:
    fig, axes = _bench.pyplot().subplots(1, 3, figsize=(18, 5.8),
                                         gridspec_kw={'width_ratios': [1.15, 1, 1]})
    _top_view(axes[0], runs[0])
    cfg = metrics['config']
    n_new = cfg['new_situations_per_set_and_seed']
    main_rows = (PAPER, MAIN, 'PoseTPGMM full | lqt', 'robot frame only | product-gmr')
    _error_curves(axes[1], runs, 'ori_curve', 'deg', 'orientation error', n_new, main_rows)
    _error_curves(axes[2], runs, 'pos_curve', 'mm', 'position error', n_new,
                  (*main_rows, 'TP-GMM position only | lqt'))
    fig.suptitle(f"Approach and place, P = 3 frames: learned tool orientation "
                 f"(K = {cfg['n_components']}, M = {cfg['n_demonstrations']})", fontsize=11)
    return _bench.save_figure(fig, out / 'place_benchmark.png', (0, 0, 1, 0.95))


def _errors_figure(runs: list[dict[str, Any]], metrics: dict[str, Any], out: Path) -> Path:
    """Position and orientation error along the motion, every row side by side."""
    fig, axes = _bench.pyplot().subplots(1, 2, figsize=(15, 5.6))
    cfg = metrics['config']
    n_new = cfg['new_situations_per_set_and_seed']
    rows = [row_name(m, r) for m, r in ROWS]
    _error_curves(axes[0], runs, 'pos_curve', 'mm', 'position error', n_new, rows)
    _error_curves(axes[1], runs, 'ori_curve', 'deg', 'orientation error', n_new,
                  [r for r in rows if not r.startswith('TP-GMM position only')])
    fig.suptitle(f"Approach and place: every retrieval along the motion (K = "
                 f"{cfg['n_components']}, M = {cfg['n_demonstrations']})", fontsize=11)
    return _bench.save_figure(fig, out / 'place_errors_along_motion.png', (0, 0, 1, 0.93))


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
