"""``tp-gmm-bench-place``: learned tool orientation on the three-frame approach-and-place task.

For every seed: M demonstrations (:func:`~tp_gmm_core.tasks.demonstration_place_situations`,
:func:`~tp_gmm_core.tasks.approach_place_demo`, human-like variability) train

* ``PoseTPGMM time-coupled``: :class:`~tp_gmm_core.PoseTPGMM` with
  ``covariance_type='time_coupled'`` (position and orientation independent given time);
* ``PoseTPGMM full``: the same with full 7 x 7 covariances (Zeestraten et al.);
* ``robot frame only``: ``PoseTPGMM`` given the robot frame alone (no task parameters);
* ``TP-GMM position only``: :class:`~tp_gmm_core.TPGMM` on ``[t, x, y, z]`` with the same
  frames (positions only, the reference for the position error).

Each is reproduced, by GMR on time, in the demonstrated situations and in new situations
(:func:`~tp_gmm_core.tasks.new_place_situations`: object and target beyond the demonstrated
positions by 8-20 cm, yaws beyond the demonstrated ones by 14-57 deg, the turn from object to
target within the demonstrated 90 deg; and a second set whose turns reach 180 deg, never
demonstrated). Errors are against the nominal motion of each situation (the task without
variability): the position error (mm) and the orientation error (deg, the rotation angle
between the reproduced and the nominal tool orientation), each averaged over the motion;
also the largest orientation error along the motion. Figures are means +- standard errors
over seeds (each seed: the mean over its situations).

Timings, in the same run: the products for P = 3 (:meth:`PoseTPGMM.product`, frames validated
or not) next to the Euclidean Eq. 5 products of the position-only TP-GMM of the same K, one
GMR step with cached products, a whole reproduction. Writes ``place_benchmark.png`` and
``place_metrics.json`` to the output folder (default ``results/``).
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

from . import _bench
from . import quaternion as quat
from .bench_core import _per_call
from .pose_tpgmm import PoseTPGMM
from .tasks.approach_place import (
    PLACE_AREA,
    PlaceSituation,
    TablePose,
    approach_place_demo,
    demonstration_place_situations,
    new_place_situations,
    place_dataset_from_demos,
)
from .tpgmm import TPGMM

__all__ = ['GOAL_ORIENTATION_DEG', 'MODELS', 'PHASES', 'format_table', 'main', 'run_benchmark']

MODELS: dict[str, tuple[Callable[[int], Any], tuple[int, ...]]] = {
    'PoseTPGMM time-coupled': (lambda k: PoseTPGMM(k, covariance_type='time_coupled'), (0, 1, 2)),
    'PoseTPGMM full': (lambda k: PoseTPGMM(k), (0, 1, 2)),
    'robot frame only': (lambda k: PoseTPGMM(k, covariance_type='time_coupled'), (0,)),
    'TP-GMM position only': (lambda k: TPGMM(k), (0, 1, 2)),
}
"""Name -> (model factory given K, frames it is given)."""
MAIN = 'PoseTPGMM time-coupled'
REFERENCE = 'TP-GMM position only'
GOAL_ORIENTATION_DEG = 5.0
"""Issue 14's goal: orientation error in new situations at most this (mean over the motion)."""
PHASES = (0.0, 0.25, 0.35, 0.42, 0.52, 0.78, 0.88, 1.0)
"""Phase boundaries of the task (fractions of the duration), for the figure."""
_SETS = ('demo', 'new', 'turns')
_COLOURS = {'PoseTPGMM time-coupled': '#d62728', 'PoseTPGMM full': '#1f77b4',
            'robot frame only': '#7f7f7f', 'TP-GMM position only': '#2ca02c'}


def _errors(mean: np.ndarray, nominal: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """Position error (T,) in mm and orientation error (T,) in deg (None without orientation)."""
    pos = 1e3 * np.linalg.norm(mean[:, :3] - nominal.x, axis=1)
    if mean.shape[1] < 7:
        return pos, None
    return pos, np.rad2deg(quat.angle_between(mean[:, 3:], nominal.q))


def _evaluate(model: Any, frames: tuple[int, ...], situations: Sequence[PlaceSituation],
              nominals: Sequence[Any]) -> dict[str, list]:
    keys = ('pos_mm', 'ori_deg', 'ori_max_deg', 'pos_curve', 'ori_curve', 'paths')
    out: dict[str, list] = {key: [] for key in keys}
    for s, nom in zip(situations, nominals):
        A, b = s.frames()
        mean, _ = model.reproduce(nom.t, A[list(frames)], b[list(frames)])
        pos, ori = _errors(mean, nom)
        out['pos_mm'].append(float(pos.mean()))
        out['pos_curve'].append(pos)
        out['paths'].append(mean)
        if ori is not None:
            out['ori_deg'].append(float(ori.mean()))
            out['ori_max_deg'].append(float(ori.max()))
            out['ori_curve'].append(ori)
    return out


def _timings(model: PoseTPGMM, reference: TPGMM, situation: PlaceSituation,
             t: np.ndarray) -> dict[str, float]:
    """Seconds per call, best of 3 repeats (see bench_core), in us (reproduce in ms)."""
    A, b = situation.frames()
    products, ref_products = model.product(A, b), reference.product(A, b)
    obj = situation.obj
    moved = PlaceSituation(TablePose(obj.x + 0.002, obj.y, obj.yaw + 0.01, obj.height),
                           situation.target).frames()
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
    return out


def _situations(seed: int, n_demos: int, n_new: int) -> tuple[dict[str, list], list]:
    demo_ss, new_ss, turn_ss = np.random.SeedSequence(seed).spawn(3)
    rng = np.random.default_rng(demo_ss)
    demonstrated = demonstration_place_situations(rng, n_demos)
    demos = [approach_place_demo(s, rng=rng) for s in demonstrated]
    return {'demo': demonstrated,
            'new': new_place_situations(demonstrated, n_new, np.random.default_rng(new_ss)),
            'turns': new_place_situations(demonstrated, n_new, np.random.default_rng(turn_ss),
                                          max_relative_yaw=None)}, demos


def _run_seed(seed: int, *, n_demos: int, n_components: int, n_new: int) -> dict[str, Any]:
    situations, demos = _situations(seed, n_demos, n_new)
    X, A, b, lengths = place_dataset_from_demos(demos)
    nominal = {key: [approach_place_demo(s, variability=0.0) for s in ss]
               for key, ss in situations.items()}
    run: dict[str, Any] = {'seed': seed, 'situations': situations, 'nominal': nominal,
                           'models': {}}
    fitted = {}
    for name, (make, frames) in MODELS.items():
        data = X if isinstance(make(1), PoseTPGMM) else X[:, :4]
        idx = list(frames)
        start = time.perf_counter()
        try:
            model = make(n_components).fit(data, A[:, idx], b[:, idx], lengths=lengths)
        except ValueError as exc:       # a fit that fails is reported, never hidden
            run['models'][name] = {'failed': str(exc)}
            continue
        rec: dict[str, Any] = {'failed': None, 'fit_s': time.perf_counter() - start,
                               'n_iter': model.n_iter_}
        for key in _SETS:
            rec[key] = _evaluate(model, frames, situations[key], nominal[key])
        run['models'][name] = rec
        fitted[name] = model
    if MAIN in fitted and REFERENCE in fitted:
        run['timings'] = _timings(fitted[MAIN], fitted[REFERENCE], situations['new'][0],
                                  nominal['new'][0].t)
    return run


def _mean_se(values: Sequence[float]) -> dict[str, float | int]:
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return {'mean': float('nan'), 'se': float('nan'), 'n': 0}
    se = float(arr.std(ddof=1) / np.sqrt(arr.size)) if arr.size > 1 else 0.0
    return {'mean': float(arr.mean()), 'se': se, 'n': int(arr.size)}


def _summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per model and metric: mean +- s.e. over seeds of the per-seed means."""
    models: dict[str, Any] = {}
    for name in MODELS:
        ok = [(r['seed'], r['models'][name]) for r in runs if not r['models'][name]['failed']]
        summary: dict[str, Any] = {'fit_s': _mean_se([m['fit_s'] for _, m in ok])}
        per_seed: dict[str, Any] = {str(seed): {} for seed, _ in ok}
        for key in _SETS:
            for metric in ('pos_mm', 'ori_deg', 'ori_max_deg'):
                means = [np.mean(m[key][metric]) for _, m in ok if m[key][metric]]
                summary[f'{metric}_{key}'] = _mean_se(means)
                for seed, m in ok:
                    per_seed[str(seed)][f'{metric}_{key}'] = m[key][metric]
        failures = [{'seed': r['seed'], 'error': r['models'][name]['failed']}
                    for r in runs if r['models'][name]['failed']]
        models[name] = {'summary': summary, 'per_seed': per_seed, 'failures': failures}
    return models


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
        90 deg, as demonstrated; ``'turns'``: up to 180 deg, turns never demonstrated).
    progress : callable, optional
        Called with a line of text after each seed.
    """
    runs = _bench.run_seeds(seeds, partial(_run_seed, n_demos=n_demos, n_components=n_components,
                                           n_new=n_new), progress)
    timing_runs = [r['timings'] for r in runs if 'timings' in r]
    timings = {key: _mean_se([t[key] for t in timing_runs]) for key in timing_runs[0]} \
        if timing_runs else {}
    models = _summarise(runs)
    ori = models[MAIN]['summary']['ori_deg_new']
    area = {k: list(getattr(PLACE_AREA, k))
            for k in ('object_x', 'object_y', 'target_x', 'target_y', 'yaw')}
    metrics = {
        'description': 'Learned tool orientation (PoseTPGMM on R^4 x S^3) on the three-frame '
                       'approach-and-place task (tp_gmm_core.tasks.approach_place).',
        'config': {'seeds': [int(s) for s in seeds], 'n_demonstrations': n_demos,
                   'n_components': n_components, 'new_situations_per_set_and_seed': n_new,
                   'demonstrated_area': area, 'python': platform.python_version(),
                   'numpy': np.__version__, 'machine': platform.machine(), 'cpus': os.cpu_count(),
                   'load_average': list(os.getloadavg()) if hasattr(os, 'getloadavg') else None},
        'sets': {'demo': 'the demonstrated situations',
                 'new': 'new positions and yaws, turns within 90 deg',
                 'turns': 'new positions and yaws, turns up to 180 deg (never demonstrated)'},
        'units': {'pos_mm': 'mm, mean over the motion', 'ori_deg': 'deg, mean over the motion',
                  'ori_max_deg': 'deg, largest along the motion', 'fit_s': 's',
                  'timings': 'us per call (reproduce_ms: ms)'},
        'models': models,
        'timings': timings,
        'goal': {'orientation_error_new_deg_at_most': GOAL_ORIENTATION_DEG, 'model': MAIN,
                 'measured': ori, 'holds': bool(ori['mean'] <= GOAL_ORIENTATION_DEG)},
    }
    return metrics, runs


def _cell(s: dict[str, Any], fmt: str) -> str:
    if not s['n']:
        return f'{"-":>15}'
    return f"{format(s['mean'], fmt)} +- {format(s['se'], fmt)}".rjust(15)


def _timing_lines(metrics: dict[str, Any]) -> list[str]:
    t = {key: v['mean'] for key, v in metrics['timings'].items()}
    k = metrics['config']['n_components']
    ratio = t['product_us'] / t['tpgmm_product_us']
    return [f"products, P = 3, K = {k}: {t['product_us']:.0f} us (frames validated), "
            f"{t['product_unchecked_us']:.0f} us (validate=False), {t['product_warm_us']:.0f} us "
            "(warm start, a frame moved by 2 mm and 0.6 deg)",
            f"  the Euclidean Eq. 5 products of the position-only TP-GMM, same run: "
            f"{t['tpgmm_product_us']:.0f} us (the manifold products take x{ratio:.1f})",
            f"GMR step with cached products: {t['gmr_step_us']:.0f} us (position-only TP-GMM: "
            f"{t['tpgmm_gmr_step_us']:.0f} us); reproduce(), T = 201: {t['reproduce_ms']:.1f} ms"]


def format_table(metrics: dict[str, Any]) -> str:
    """The results as a text table (mean +- standard error over seeds), timings, the goal."""
    cols = [('pos_mm_demo', 'pos demo [mm]', '.1f'), ('ori_deg_demo', 'ori demo [deg]', '.2f'),
            ('pos_mm_new', 'pos new [mm]', '.1f'), ('ori_deg_new', 'ori new [deg]', '.2f'),
            ('ori_max_deg_new', 'ori new max', '.1f'), ('ori_deg_turns', 'ori turns [deg]', '.2f'),
            ('fit_s', 'fit [s]', '.2f')]
    lines = [f'{"model":<24}' + ''.join(f'{title:>16}' for _, title, _ in cols)]
    for name, rec in metrics['models'].items():
        cells = ''.join(' ' + _cell(rec['summary'][key], fmt) for key, _, fmt in cols)
        lines.append(f'{name:<24}' + cells)
    if metrics['timings']:
        lines += [''] + _timing_lines(metrics)
    goal = metrics['goal']
    verdict = 'holds' if goal['holds'] else 'DOES NOT HOLD'
    measured = goal['measured']
    lines += ['', f"goal: orientation error in new situations <= "
                  f"{goal['orientation_error_new_deg_at_most']:g} deg ({goal['model']}): "
                  f"{measured['mean']:.2f} +- {measured['se']:.2f} deg -> {verdict}"]
    return '\n'.join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``tp-gmm-bench-place``."""
    parser = _bench.new_parser('tp-gmm-bench-place', __doc__)
    _bench.add_seed_arguments(parser)
    parser.add_argument('--n-demos', type=int, default=10,
                        help='demonstrations per seed (default 10)')
    parser.add_argument('--n-components', type=int, default=12, help='components K (default 12)')
    parser.add_argument('--n-new', type=int, default=5,
                        help='new situations per set and seed (default 5)')
    _bench.add_output_arguments(parser, 'place_metrics.json')
    args = parser.parse_args(argv)
    _bench.require_positive(parser, args, ('seeds', 'n_demos', 'n_components', 'n_new'))
    start = time.perf_counter()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    metrics, runs = run_benchmark(seeds=seeds, n_demos=args.n_demos,
                                  n_components=args.n_components, n_new=args.n_new,
                                  progress=_bench.to_stderr)
    print(format_table(metrics))
    args.out.mkdir(parents=True, exist_ok=True)
    metrics['wall_time_s'] = time.perf_counter() - start
    written = [] if args.no_figures else [_figure(runs, metrics, args.out)]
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
    for name in (MAIN, 'PoseTPGMM full'):
        rec = run['models'][name]
        if not rec['failed']:
            path = rec['new']['paths'][0]
            label = f"{name}: {rec['new']['ori_deg'][0]:.1f} deg, {rec['new']['pos_mm'][0]:.0f} mm"
            ax.plot(path[:, 0], path[:, 1], color=_COLOURS[name], linewidth=1.6, label=label)
            if name == MAIN:
                _tool_axes(ax, path, _COLOURS[name])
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
                  n_new: int) -> None:
    """Mean error over normalised time in new situations, per model (the baseline off scale)."""
    frac = runs[0]['nominal']['new'][0].t / runs[0]['nominal']['new'][0].t[-1]
    top = 0.0
    for name in MODELS:
        curves = [c for r in runs if not r['models'][name]['failed']
                  for c in r['models'][name]['new'][key]]
        if not curves:
            continue
        mean_curve = np.mean(curves, axis=0)
        label = name
        if name == 'robot frame only':        # far off: drawn, but the scale ignores it
            label = f'{name} (mean {mean_curve.mean():.0f} {unit}, off scale)'
        else:
            top = max(top, float(mean_curve.max()))
        ax.plot(frac, mean_curve, color=_COLOURS[name], linewidth=1.6, label=label)
    demo = [c for r in runs if not r['models'][MAIN]['failed']
            for c in r['models'][MAIN]['demo'][key]]
    if demo:
        ax.plot(frac, np.mean(demo, axis=0), color=_COLOURS[MAIN], linestyle='--', linewidth=1.0,
                label=f'{MAIN}, demonstrated situations')
    for i, (lo, hi) in enumerate(zip(PHASES[:-1], PHASES[1:])):
        ax.axvspan(lo, hi, color='0.9' if i % 2 else 'white', zorder=0)
    ax.set_title(f'{title} in new situations, mean over {len(runs)} seeds x {n_new} situations\n'
                 '(bands: phases of the task)', fontsize=9)
    ax.set_xlabel('fraction of the motion')
    ax.set_ylabel(unit)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc='upper right')
    ax.set_ylim(0, 1.3 * top if top > 0 else None)


def _figure(runs: list[dict[str, Any]], metrics: dict[str, Any], out: Path) -> Path:
    fig, axes = _bench.pyplot().subplots(1, 3, figsize=(18, 5.8),
                                  gridspec_kw={'width_ratios': [1.15, 1, 1]})
    _top_view(axes[0], runs[0])
    cfg = metrics['config']
    n_new = cfg['new_situations_per_set_and_seed']
    _error_curves(axes[1], runs, 'ori_curve', 'deg', 'orientation error', n_new)
    _error_curves(axes[2], runs, 'pos_curve', 'mm', 'position error', n_new)
    fig.suptitle(f"Approach and place, P = 3 frames: learned tool orientation "
                 f"(K = {cfg['n_components']}, M = {cfg['n_demonstrations']})", fontsize=11)
    return _bench.save_figure(fig, out / 'place_benchmark.png', (0, 0, 1, 0.95))


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
