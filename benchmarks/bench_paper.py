"""``benchmarks/bench_paper.py``: the paper's comparison (Fig. 3, 4 and 5) on the dough-rolling
task.

For every seed: M = 4 demonstrations (:func:`~tp_gmm_core.tasks.demonstration_doughs`,
:func:`~tp_gmm_core.tasks.dough_rolling_demo`) train TP-GMM and the three baselines with
K = 6 and their default options. Each model is evaluated

* in the demonstrated situations: RMSE against each demonstration (reproduced at its times),
  log-likelihood of the demonstration's datapoints under the regression output
  ``N(mu_t, Sigma_t)`` (mean per datapoint; the sum per demonstration is in the JSON), and
  the elongation score;
* in new situations inside the demonstrated range (interpolation,
  :func:`~tp_gmm_core.tasks.interpolation_doughs`) and far outside it (extrapolation,
  :func:`~tp_gmm_core.tasks.extrapolation_doughs`: positions beyond the demonstrated area,
  orientations never demonstrated): the elongation score of the reproduced mean path;
* for speed: the median time of one reproduction step with frames that move at every step
  (:func:`~tp_gmm_core.metrics.time_per_step`), and, for reference, the time per step of a
  whole reproduction with constant frames (where TP-GMM computes its products once, the
  paper's footnote 4).

Means and standard deviations pool every demonstration or situation of every seed (the
timings: every seed). The table is printed next to the paper's own figures, and
``fig3_demos.png``, ``fig4_new_situations.png``, ``fig5_metrics.png`` and ``metrics.json``
are written to the output folder (default ``results/``).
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

from tp_gmm_core.metrics import (
    SURFACE_TOLERANCE,
    elongation_score,
    end_error,
    regression_log_likelihood,
    rmse,
    rolling_offset,
    start_error,
    surface_penetration,
    time_per_step,
)
from tp_gmm_core.retrieval import SERVED_METHOD
from tp_gmm_core.selection import DEFAULT_CANDIDATES, select_n_components
from tp_gmm_core.tasks import (
    DEMONSTRATED_AREA,
    Demonstration,
    Dough,
    dataset_from_demos,
    demonstration_doughs,
    dough_rolling_demo,
    extrapolation_doughs,
    interpolation_doughs,
    per_step_frames,
)

import _bench
import bench_situations
from _stats import paired_difference, summary

__all__ = ['MODELS', 'PAPER_FIG5', 'ROLLING_WINDOW', 'check_claims', 'format_extra_table',
           'format_new_situation_table', 'format_table',
           'main', 'run_benchmark']

MODELS: dict[str, Callable[[int], Any]] = _bench.FIG5_MODELS
"""The four models, default options, by the names of the paper's Fig. 5."""

PAPER_FIG5: dict[str, dict[str, float]] = {
    'TP-GMM': {'rmse': 0.019, 'likelihood': 2.0e5, 'time_ms': 2.3, 'elongation': 0.343},
    'multi-streams GMR': {'rmse': 0.022, 'likelihood': 6.9e4, 'time_ms': 60.8,
                          'elongation': 0.325},
    'PGMM': {'rmse': 0.031, 'likelihood': 9.5e4, 'time_ms': 1.7, 'elongation': 0.080},
    'GPR trajectory models': {'rmse': 0.029, 'likelihood': 1.1e4, 'time_ms': 3.7,
                              'elongation': 0.262},
}
"""Figures read from the paper's Fig. 5 (likelihood: a sum over the paper's own data; times:
Matlab on 2013 hardware; elongation: over its new situations)."""

_COLOURS = {'TP-GMM': '#d62728', 'multi-streams GMR': '#1f77b4', 'PGMM': '#2ca02c',
            'GPR trajectory models': '#9467bd'}
_NEW_SITUATION_METRICS = ('start_error', 'end_error', 'rmse_nominal', 'rolling_offset')
_METRICS = ('rmse', 'loglik_mean', 'loglik_sum', 'elongation_demo', 'elongation_interp',
            'elongation_extrap', 'elongation_extrap_rolling', 'penetration_extrap_mm',
            'time_step_moving_ms', 'time_step_static_us',
            'fit_s') + tuple(f'{m}_{key}' for key in ('interp', 'extrap')
                                                   for m in _NEW_SITUATION_METRICS)
ROLLING_WINDOW = (0.35, 0.80)
"""Fractions of the duration of the core of the rolling phase (the demonstrations roll from 0.30
to 0.85; the margins leave out the transitions from the approach and into the lift), for a
breakdown of the extrapolation score: strokes themselves vs. transitions."""


def _moving_doughs(start: Dough, t: np.ndarray) -> list[Dough]:
    """A dough sliding (2 cm/s, 1 cm/s) and turning (0.05 rad/s): new frames at every step."""
    return [Dough(start.x + 0.02 * s, start.y + 0.01 * s, start.yaw + 0.05 * s) for s in t]


def _run_seed(seed: int, *, n_demos: int, n_components: int, n_new: int, timing_steps: int,
              timing_repeats: int, candidates: Sequence[int]) -> dict[str, Any]:
    demo_ss, interp_ss, extrap_ss = np.random.SeedSequence(seed).spawn(3)
    rng = np.random.default_rng(demo_ss)
    doughs = demonstration_doughs(rng, n_demos)
    demos = [dough_rolling_demo(d, rng=rng) for d in doughs]
    X, A, b, lengths = dataset_from_demos(demos)
    interp = interpolation_doughs(doughs, n_new, np.random.default_rng(interp_ss))
    extrap = extrapolation_doughs(doughs, n_new, np.random.default_rng(extrap_ss))
    t = demos[0].t
    rolling = (t >= ROLLING_WINDOW[0] * t[-1]) & (t <= ROLLING_WINDOW[1] * t[-1])
    nominal_motions = {key: [dough_rolling_demo(d, rng=np.random.default_rng(0),
                                                variability=0.0) for d in ds]
                       for key, ds in (('interp', interp), ('extrap', extrap))}
    nominal = {key: [elongation_score(m.x, d) for m, d in zip(nominal_motions[key], ds)]
               for key, ds in (('interp', interp), ('extrap', extrap))}
    moving_A, moving_b = per_step_frames(_moving_doughs(doughs[0], t[:timing_steps]))
    out: dict[str, Any] = {'seed': seed, 'doughs': doughs, 'demos': demos, 'interp': interp,
                           'extrap': extrap, 'nominal': nominal, 'models': {}, 'paths': {}}
    for name, make in MODELS.items():
        rec: dict[str, Any] = {m: [] for m in _METRICS}
        paths: dict[str, list[np.ndarray]] = {'demo': [], 'interp': [], 'extrap': []}
        try:
            start = time.perf_counter()
            model = make(n_components).fit(X, A, b, lengths=lengths)
            rec['fit_s'].append(time.perf_counter() - start)
            for demo in demos:
                mu, cov = model.reproduce(demo.t, *_bench.dough_frames(demo.dough))
                ll = regression_log_likelihood(demo.x, mu, cov)
                rec['rmse'].append(rmse(mu, demo.x))
                rec['loglik_mean'].append(float(ll.mean()))
                rec['loglik_sum'].append(float(ll.sum()))
                rec['elongation_demo'].append(elongation_score(mu, demo.dough))
                paths['demo'].append(mu)
            for key, ds in (('interp', interp), ('extrap', extrap)):
                for d, nom in zip(ds, nominal_motions[key]):
                    mu, _ = model.reproduce(t, *_bench.dough_frames(d))
                    rec[f'elongation_{key}'].append(elongation_score(mu, d))
                    # Reproduced as the paper does (no start handling): what a new situation costs.
                    rec[f'start_error_{key}'].append(start_error(mu, nom.x[0]))
                    rec[f'end_error_{key}'].append(end_error(mu, nom.x[-1]))
                    rec[f'rmse_nominal_{key}'].append(rmse(mu, nom.x))
                    rec[f'rolling_offset_{key}'].append(rolling_offset(mu, d, rolling))
                    if key == 'extrap':
                        rec['elongation_extrap_rolling'].append(
                            elongation_score(mu, d, steps=rolling))
                        rec['penetration_extrap_mm'].append(1e3 * surface_penetration(mu, d))
                    paths[key].append(mu)
            step = time_per_step(model, t[:timing_steps], moving_A, moving_b,
                                 repeats=timing_repeats)
            rec['time_step_moving_ms'].append(1e3 * step)
            A0, b0 = _bench.dough_frames(doughs[0])
            best = math.inf
            for _ in range(timing_repeats):
                start = time.perf_counter()
                model.reproduce(t, A0, b0)
                best = min(best, time.perf_counter() - start)
            rec['time_step_static_us'].append(1e6 * best / t.shape[0])
            rec['failed'] = None
        except ValueError as exc:       # a fit that fails is reported, never hidden
            rec = {m: [] for m in _METRICS}
            rec['failed'] = str(exc)
            paths = {}
        out['models'][name] = rec
        out['paths'][name] = paths
    # K chosen by leave-one-demonstration-out cross-validation (issue 10), for every TP-GMM
    # retrieval (each cross-validated with the retrieval it is served with; from the
    # retrieved start, as the other models of the comparison).
    out['auto'] = {}
    for method in AUTO_RETRIEVALS:
        auto, _ = select_n_components(X, A, b, lengths=lengths, candidates=candidates,
                                      retrieval=method)
        retriever = auto.retriever(method)
        out['auto'][method] = {
            'n_components': int(auto.n_components),
            **{f'elongation_{key}': [elongation_score(retriever.path(
                t, *_bench.dough_frames(d)).positions, d)
                for d in ds] for key, ds in (('interp', interp), ('extrap', extrap))}}
    return out


AUTO_RETRIEVALS = ('product-gmr', 'gmr-product', 'lqt')
"""The TP-GMM retrievals measured with K chosen by cross-validation."""


def run_benchmark(*, seeds: Sequence[int], n_demos: int = 4, n_components: int = 6, n_new: int = 5,
                  timing_steps: int = 401, timing_repeats: int = 3,
                  candidates: Sequence[int] = DEFAULT_CANDIDATES,
                  progress: Callable[[str], None] | None = None
                  ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run the comparison; returns (the metrics as written to ``metrics.json``, per-seed runs).

    Parameters
    ----------
    seeds : sequence of int
        One run per seed, which draws the demonstrated doughs, their demonstrations and the
        new doughs (three independent streams spawned from the seed).
    n_demos, n_components : int
        M demonstrations and K components of every model (the paper: 4 and 6).
    n_new : int
        Interpolation and extrapolation situations per seed (each).
    timing_steps, timing_repeats : int
        Steps (at most the demonstration length, 401) and passes of the moving-frames timing.
    candidates : sequence of int
        The K among which leave-one-demonstration-out cross-validation chooses TP-GMM's K
        for every retrieval of :data:`AUTO_RETRIEVALS` (``'auto'`` of every run;
        :func:`~tp_gmm_core.selection.select_n_components`).
    progress : callable, optional
        Called with a line of text after each seed.
    """
    runs = _bench.run_seeds(seeds, partial(_run_seed, n_demos=n_demos, n_components=n_components,
                                           n_new=n_new, timing_steps=timing_steps,
                                           timing_repeats=timing_repeats, candidates=candidates),
                            progress)
    models: dict[str, Any] = {}
    for name in MODELS:
        pooled = {m: [v for r in runs for v in r['models'][name][m]] for m in _METRICS}
        failures = [{'seed': r['seed'], 'error': r['models'][name]['failed']} for r in runs
                    if r['models'][name]['failed']]
        models[name] = {'summary': {m: summary(v) for m, v in pooled.items()},
                        'per_seed': {str(r['seed']): {m: r['models'][name][m]
                                                      for m in _METRICS} for r in runs},
                        'failures': failures}
    nominal = {key: summary([v for r in runs for v in r['nominal'][key]])
               for key in ('interp', 'extrap')}
    metrics = {
        'description': 'Reproduction of the Fig. 5 comparison of Calinon et al., IROS 2013, '
                       'on the synthetic dough-rolling task (tp_gmm_core.tasks).',
        'config': {'seeds': [int(s) for s in seeds], 'n_demonstrations': n_demos,
                   'n_components': n_components, 'new_situations_per_set_and_seed': n_new,
                   'timing_steps': timing_steps,
                   'timing_repeats': timing_repeats, 'surface_tolerance_m': SURFACE_TOLERANCE,
                   'rolling_window_fraction_of_duration': list(ROLLING_WINDOW),
                   'demonstrated_area': {'x': list(DEMONSTRATED_AREA.x),
                                         'y': list(DEMONSTRATED_AREA.y),
                                         'yaw': list(DEMONSTRATED_AREA.yaw)},
                   'model_options': 'defaults of each class',
                   'python': platform.python_version(), 'numpy': np.__version__,
                   'machine': platform.machine(), 'cpus': os.cpu_count()},
        'units': {'rmse': 'm', 'loglik_mean': 'nats per datapoint',
                  'loglik_sum': 'nats per demonstration', 'elongation_demo': 'm',
                  'elongation_interp': 'm', 'elongation_extrap': 'm',
                  'elongation_extrap_rolling': 'm, displacements during the rolling window only',
                  'penetration_extrap_mm': 'mm below the rolling height while over the dough '
                                           '(max per path)',
                  'time_step_moving_ms': 'ms', 'time_step_static_us': 'us', 'fit_s': 's',
                  **{f'{m}_{key}': 'm, against the nominal motion of the new situation '
                                   '(no start handling)'
                     for key in ('interp', 'extrap') for m in _NEW_SITUATION_METRICS}},
        'models': models,
        'nominal_motion_elongation': nominal,
        'paper_fig5': PAPER_FIG5,
    }
    return metrics, runs


# --------------------------------------------------------------------------------- table
def _ms(s: dict[str, Any], fmt: str) -> str:
    if s['n'] == 0:
        return 'failed'
    return f"{s['mean']:{fmt}}+-{s['sd']:{fmt}}"


_TABLE_COLUMNS = [('RMSE demo [m]', 'rmse', '.3f', 'rmse', '.3f'),
                  ('loglik/point', 'loglik_mean', '.2f', 'likelihood', '.1e'),
                  ('step, moving [ms]', 'time_step_moving_ms', '.3f', 'time_ms', '.1f'),
                  ('elong. interp [m]', 'elongation_interp', '.3f', None, ''),
                  ('elong. extrap [m]', 'elongation_extrap', '.3f', 'elongation', '.3f')]


def format_table(metrics: dict[str, Any]) -> str:
    """The Fig. 5 table: measured mean+-sd, then the paper's figure, one row per model."""
    cols = _TABLE_COLUMNS
    width = 22
    header = f"{'model':<{width}}" + ''.join(f' | {c[0]:<{width}}' for c in cols)
    sub = f"{'':<{width}}" + ''.join(f" | {'here':<13} {'paper' if c[3] else '':<8}" for c in cols)
    lines = [header, sub, '-' * len(header)]
    for name, rec in metrics['models'].items():
        row = f'{name:<{width}}'
        for _, key, fmt, pkey, pfmt in cols:
            paper = f'{PAPER_FIG5[name][pkey]:{pfmt}}' if pkey else ''
            row += f" | {_ms(rec['summary'][key], fmt):<13} {paper:<8}"
        if rec['failures']:
            row += f"  [{len(rec['failures'])} seed(s) failed]"
        lines.append(row)
    nom = metrics['nominal_motion_elongation']
    lines.append(f"{'nominal motion (ref.)':<{width}}"
                 + ''.join(f" | {'':<{width}}" for _ in cols[:3])
                 + f" | {_ms(nom['interp'], '.3f'):<{width}} | "
                   f"{_ms(nom['extrap'], '.3f'):<{width}}")
    cfg = metrics['config']
    notes = [
        f"K = {cfg['n_components']}, M = {cfg['n_demonstrations']} demonstrations, "
        f"seeds {cfg['seeds']}, {cfg['new_situations_per_set_and_seed']} interpolation "
        f"+ {cfg['new_situations_per_set_and_seed']} extrapolation situations per seed; "
        "mean+-sd over demonstrations (or situations) x seeds, timings over seeds.",
        'loglik/point: mean log-likelihood per datapoint of the demonstrations under '
        "reproduce()'s N(mu_t, Sigma_t); the paper's figures are sums over its own data "
        '(not comparable).',
        'step, moving: one reproduce() call with frames that change at every step; '
        "the paper's times are Matlab on 2013 hardware (ordering only). The paper's elongation is "
        'over its new situations.',
    ]
    return '\n'.join(lines + [''] + notes)


def format_extra_table(metrics: dict[str, Any]) -> str:
    """Secondary figures: elongation in demonstrated situations and while rolling,
    static step time, fit time."""
    cols = [('elong. demo [m]', 'elongation_demo', '.3f'),
            ('elong. extrap, rolling [m]', 'elongation_extrap_rolling', '.3f'),
            ('dip extrap [mm]', 'penetration_extrap_mm', '.1f'),
            ('step, constant frames [us]', 'time_step_static_us', '.2f'),
            ('fit [s]', 'fit_s', '.2f')]
    lines = [f"{'model':<22}" + ''.join(f' | {c[0]:<26}' for c in cols)]
    for name, rec in metrics['models'].items():
        lines.append(f'{name:<22}'
                     + ''.join(f" | {_ms(rec['summary'][k], f):<26}" for _, k, f in cols))
    lines.append(f'rolling: only the displacements between t = {ROLLING_WINDOW[0]:.2f} and '
                 f'{ROLLING_WINDOW[1]:.2f} of the duration (core of the strokes); dip: '
                 'deepest point below the rolling height over the dough (pin pressed into it); '
                 'step, constant frames: a whole reproduction (T = 401) / T.')
    return '\n'.join(lines)


def format_new_situation_table(metrics: dict[str, Any]) -> str:
    """Start error, end error, RMSE against the nominal motion, rolling offset (mean+-s.e., mm)."""
    cols = [(f'{label} {key} [mm]', f'{m}_{key}') for key in ('interp', 'extrap')
            for label, m in (('start', 'start_error'), ('end', 'end_error'),
                             ('RMSE nom.', 'rmse_nominal'), ('roll off', 'rolling_offset'))]
    lines = ['New situations, reproduced as the paper does (no start handling; mean+-s.e. in mm):',
             f"{'model':<22}" + ''.join(f' | {c[0]:<19}' for c in cols)]
    for name, rec in metrics['models'].items():
        cells = []
        for _, key in cols:
            s = rec['summary'][key]
            cells.append('failed' if not s['n'] else f"{1e3 * s['mean']:.1f}+-{1e3 * s['se']:.1f}")
        lines.append(f'{name:<22}' + ''.join(f' | {c:<19}' for c in cells))
    lines.append('start: first reproduced point vs the nominal start (where the robot is); '
                 'end: last point vs the nominal end; RMSE nom.: against the nominal motion '
                 "for the new dough; roll off: top-view distance of the strokes' centre from "
                 'the dough centre.')
    return '\n'.join(lines)


# ------------------------------------------------------------------------------- figures
def _draw_dough(ax: Any, dough: Dough, **kw: Any) -> None:
    outline = dough.outline()
    ax.fill(outline[:, 0], outline[:, 1], facecolor=kw.pop('facecolor', '#ebc88c'),
            alpha=kw.pop('alpha', 0.5), edgecolor=kw.pop('edgecolor', '#8c6d3f'), linewidth=1.0,
            **kw)
    c, s = np.cos(dough.yaw), np.sin(dough.yaw)
    h = dough.minor / 2
    ax.plot([dough.x - h * c, dough.x + h * c], [dough.y - h * s, dough.y + h * s],
            color='#8c6d3f', linewidth=0.8, linestyle=':')


def _figures(run: dict[str, Any], metrics: dict[str, Any], out: Path) -> list[Path]:
    plt = _bench.pyplot()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    written = []
    demos: list[Demonstration] = run['demos']
    demo_colours = plt.get_cmap('tab10')(np.arange(len(demos)) % 10)

    # Fig. 3: demonstrations and reproductions in the demonstrated situations.
    fig, axes = plt.subplots(2, 2, figsize=(11, 10), sharex=True, sharey=True)
    for ax, name in zip(axes.flat, MODELS):
        for i, demo in enumerate(demos):
            _draw_dough(ax, demo.dough, edgecolor=demo_colours[i], alpha=0.35)
            ax.plot(demo.x[:, 0], demo.x[:, 1], color=demo_colours[i], linewidth=1.0, alpha=0.6)
            ax.plot(*demo.x[0, :2], 'o', color=demo_colours[i], markersize=5)
            paths = run['paths'][name].get('demo', [])
            if paths:
                ax.plot(paths[i][:, 0], paths[i][:, 1], color=demo_colours[i],
                        linewidth=2.2, linestyle='--')
        s = metrics['models'][name]['summary']['rmse']
        ax.set_title(f'{name}  (RMSE {s["mean"]:.3f} m over all seeds)' if s['n']
                     else f'{name} (fit failed)')
        ax.set_aspect('equal')
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('x, robot frame [m]')
    for ax in axes[:, 0]:
        ax.set_ylabel('y, robot frame [m]')
    handles = [Line2D([], [], color='k', linewidth=1.0, alpha=0.6, label='demonstration'),
               Line2D([], [], color='k', linewidth=2.2, linestyle='--',
                      label='reproduction (GMR mean)'),
               Line2D([], [], color='k', marker='o', linestyle='', label='start of demonstration'),
               Patch(facecolor='#ebc88c', edgecolor='#8c6d3f', alpha=0.5,
                     label='dough (dotted: minor axis)')]
    fig.legend(handles=handles, loc='lower center', ncol=4, frameon=False)
    fig.suptitle(f'Fig. 3: demonstrations and reproductions in the demonstrated situations '
                 f'(top view, seed {run["seed"]}; one colour per demonstration)')
    written.append(_bench.save_figure(fig, out / 'fig3_demos.png', (0, 0.04, 1, 0.97)))

    # Fig. 4: reproductions in new situations.
    cases = [('interpolation', 'interp', 0)] + [(f'extrapolation {i + 1}', 'extrap', i)
                                                for i in range(min(3, len(run['extrap'])))]
    cases = [c for c in cases if c[2] < len(run[c[1]])]
    n_cols = 2 if len(cases) > 1 else 1
    n_rows = int(np.ceil(len(cases) / n_cols))
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(6.2 * n_cols, 6.4 * n_rows), squeeze=False)
    for ax in axes.flat[len(cases):]:
        ax.set_visible(False)
    axes = axes.flat
    centres = np.array([[d.x, d.y] for d in run['doughs']])
    for ax, (title, key, i) in zip(axes, cases):
        dough = run[key][i]
        _draw_dough(ax, dough)
        ax.plot(centres[:, 0], centres[:, 1], '+', color='k', markersize=11, markeredgewidth=1.8)
        nominal = dough_rolling_demo(dough, rng=np.random.default_rng(0), variability=0.0).x
        ax.plot(nominal[:, 0], nominal[:, 1], color='0.4', linewidth=1.2, linestyle=':')
        for name in MODELS:
            paths = run['paths'][name].get(key, [])
            if paths:
                score = elongation_score(paths[i], dough)
                ax.plot(paths[i][:, 0], paths[i][:, 1], color=_COLOURS[name], linewidth=1.8,
                        label=f'{name}: {score:.2f} m')
        ax.plot(*nominal[0, :2], 'o', color='0.4', markersize=5)
        ax.set_title(f'{title}\n(dough yaw {np.degrees(dough.yaw):.0f} deg)')
        ax.set_xlabel('x, robot frame [m]')
        ax.set_aspect('equal', adjustable='datalim')
        ax.grid(True, alpha=0.3)
        ax.set_ylabel('y, robot frame [m]')
        ax.legend(loc='best', fontsize=8, title='model: elongation score', title_fontsize=8,
                  framealpha=0.85)
    handles = [Line2D([], [], color='k', marker='+', linestyle='', markersize=10,
                      label='training dough positions'),
               Line2D([], [], color='0.4', linestyle=':',
                      label='nominal motion for the new dough'),
               Patch(facecolor='#ebc88c', edgecolor='#8c6d3f', alpha=0.5, label='new dough')]
    fig.legend(handles=handles, loc='lower center', ncol=3, frameon=False)
    fig.suptitle(f'Fig. 4: reproductions in new situations (top view, seed {run["seed"]}); '
                 'extrapolation = dough beyond the demonstrated area, orientation '
                 'never demonstrated')
    written.append(_bench.save_figure(fig, out / 'fig4_new_situations.png', (0, 0.04, 1, 0.96)))

    # Fig. 5: the four metrics with error bars.
    names = list(MODELS)
    colours = [_COLOURS[n] for n in names]
    x = np.arange(len(names))
    fig, axes = plt.subplots(1, 4, figsize=(17, 5.2))
    panels = [('rmse', 'RMSE in demonstrated situations\n', 'm', 'rmse'),
              ('loglik_mean',
               'log-likelihood after regression\n(paper: sums over its data, not shown)',
               'nats per datapoint', None),
              ('time_step_moving_ms',
               'time per reproduction step\n(frames moving, this machine)', 'ms', None)]
    for ax, (key, title, unit, pkey) in zip(axes, panels):
        s = [metrics['models'][n]['summary'][key] for n in names]
        ax.bar(x, [v['mean'] for v in s], yerr=[v['sd'] for v in s], color=colours,
               capsize=4, alpha=0.85)
        if pkey:
            ax.plot(x, [PAPER_FIG5[n][pkey] for n in names], 'D', color='k',
                    label='paper (Fig. 5)')
            ax.legend(loc='upper left', fontsize=8)
        ax.set_title(title)
        ax.set_ylabel(unit)
    ax = axes[3]
    w = 0.38
    for off, key, hatch in ((-w / 2, 'elongation_interp', ''), (w / 2, 'elongation_extrap', '//')):
        s = [metrics['models'][n]['summary'][key] for n in names]
        ax.bar(x + off, [v['mean'] for v in s], w, yerr=[v['sd'] for v in s], color=colours,
               hatch=hatch, edgecolor='k', linewidth=0.5, capsize=3, alpha=0.85)
    ax.plot(x, [PAPER_FIG5[n]['elongation'] for n in names], 'D', color='k')
    nom = metrics['nominal_motion_elongation']['extrap']['mean']
    ax.axhline(nom, color='0.4', linestyle=':')
    ax.axhline(0, color='k', linewidth=0.6)
    ax.set_ylim(min(-0.06, ax.get_ylim()[0]), 0.55)
    ax.set_title('elongation score in new situations\n')
    ax.set_ylabel('m')
    ax.legend(handles=[Patch(facecolor='white', edgecolor='k', label='interpolation'),
                       Patch(facecolor='white', edgecolor='k', hatch='//', label='extrapolation'),
                       Line2D([], [], marker='D', color='k', linestyle='',
                              label='paper (new situations)'),
                       Line2D([], [], color='0.4', linestyle=':', label='nominal motion')],
              loc='upper right', fontsize=7, ncol=2)
    for ax in axes:
        ax.set_xticks(x)
        ax.set_xticklabels([n.replace(' ', '\n', 1) for n in names], fontsize=8)
        ax.grid(True, axis='y', alpha=0.3)
    cfg = metrics['config']
    fig.suptitle(f"Fig. 5: comparison on the dough-rolling task (K = {cfg['n_components']}, "
                 f"M = {cfg['n_demonstrations']}, {len(cfg['seeds'])} seeds; bars: mean, "
                 "error bars: sd)")
    written.append(_bench.save_figure(fig, out / 'fig5_metrics.png', (0, 0, 1, 0.94)))
    return written


def _paired(runs: list[dict[str, Any]], a: str, b: str, key: str) -> dict[str, float | int]:
    """Paired differences ``a - b`` of a per-situation metric over the same situations."""
    va = [v for r in runs for v in r['models'][a][key]]
    vb = [v for r in runs for v in r['models'][b][key]]
    if not va or len(va) != len(vb):
        return {'mean': float('nan'), 'sd': float('nan'), 'n': 0, 'a_ge_b': 0}
    d = np.asarray(va) - np.asarray(vb)
    return {'mean': float(d.mean()), 'sd': float(d.std(ddof=1)) if d.size > 1 else 0.0,
            'n': int(d.size), 'a_ge_b': int(np.sum(d >= 0))}


def _auto_claim(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """TP-GMM with K chosen by cross-validation (every retrieval) against multi-streams at the
    paper's K; the verdict is the served retrieval's."""
    ms = [v for r in runs for v in r['models']['multi-streams GMR']['elongation_extrap']]
    out: dict[str, Any] = {'by_order': {}}
    texts = []
    for order in AUTO_RETRIEVALS:
        auto = [v for r in runs for v in r['auto'][order]['elongation_extrap']]
        d = paired_difference(auto, ms)
        ks = [r['auto'][order]['n_components'] for r in runs]
        beyond = bool(d['n'] and abs(d['mean']) > 2 * d['se'])
        out['by_order'][order] = {'holds': bool(d['mean'] >= 0), 'beyond_2_se': beyond,
                                  'paired_difference': d, 'n_components': ks}
        texts.append(f"{order} (K {min(ks)}-{max(ks)}) {np.mean(auto):.3f} m, {d['mean']:+.3f} +- "
                     f"{d['se']:.3f} ({'beyond' if beyond else 'within'} 2 s.e., >= in "
                     f"{d['a_ge_b']}/{d['n']})")
    out['holds'] = bool(out['by_order'][SERVED_METHOD]['holds'])
    out['text'] = ('with K chosen by cross-validation, TP-GMM extrapolation elongation minus '
                   'multi-streams (K = 6): ' + '; '.join(texts))
    return out


def check_claims(metrics: dict[str, Any], runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The paper's ordering, measured: one entry per claim with the numbers and a verdict.

    Verdicts: TP-GMM's extrapolation elongation "at least that of multi-streams" holds when
    the mean paired difference over the same situations is >= 0; "clearly above GPR and
    PGMM" when it exceeds both by more than 0.1 m; the time per step with moving frames is
    "far below" multi-streams' when at least 3 times smaller.
    """
    s = {n: metrics['models'][n]['summary'] for n in MODELS}

    def m(name: str, key: str) -> float:
        return float(s[name][key]['mean'])

    tp = m('TP-GMM', 'elongation_extrap')
    pair = _paired(runs, 'TP-GMM', 'multi-streams GMR', 'elongation_extrap')
    pair_roll = _paired(runs, 'TP-GMM', 'multi-streams GMR', 'elongation_extrap_rolling')
    se = pair['sd'] / np.sqrt(pair['n']) if pair['n'] else float('nan')
    others = {n: m(n, 'elongation_extrap') for n in ('GPR trajectory models', 'PGMM')}
    t_tp, t_ms = m('TP-GMM', 'time_step_moving_ms'), m('multi-streams GMR', 'time_step_moving_ms')
    ts_tp, ts_ms = m('TP-GMM', 'time_step_static_us'), m('multi-streams GMR',
                                                         'time_step_static_us')
    claims = {
        'extrapolation_tpgmm_ge_multistreams': {
            'holds': bool(pair['mean'] >= 0),
            'text': ("extrapolation elongation, TP-GMM - multi-streams over "
                     f"the same {pair['n']} situations: {pair['mean']:+.3f} m "
                     f"(sd {pair['sd']:.3f}, {abs(pair['mean']) / se:.1f} s.e.; TP-GMM >= "
                     f"in {pair['a_ge_b']}/{pair['n']}); core of the rolling phase only: "
                     f"{pair_roll['mean']:+.3f} m (sd {pair_roll['sd']:.3f})"),
            'paired_difference': pair, 'paired_difference_rolling': pair_roll},
        'extrapolation_tpgmm_cv_ge_multistreams': _auto_claim(runs),
        'extrapolation_tpgmm_above_gpr_and_pgmm': {
            'holds': bool(all(tp > v + 0.1 for v in others.values())),
            'text': f"extrapolation elongation: TP-GMM {tp:.3f} m, "
                    + ', '.join(f'{n} {v:.3f} m' for n, v in others.items())},
        'time_tpgmm_far_below_multistreams': {
            'holds': bool(t_ms / t_tp >= 3.0),
            'text': (f'time per step with moving frames: TP-GMM {t_tp:.3f} ms, '
                     f'multi-streams {t_ms:.3f} ms (x{t_ms / t_tp:.1f}); constant frames: '
                     f'{ts_tp:.2f} us vs {ts_ms:.2f} us (x{ts_ms / ts_tp:.1f})'),
            'ratio_moving': t_ms / t_tp, 'ratio_constant_frames': ts_ms / ts_tp},
    }
    return claims


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python benchmarks/bench_paper.py``."""
    parser = _bench.new_parser('bench_paper.py', __doc__)
    _bench.add_seed_arguments(parser)
    parser.add_argument('--n-new', type=int, default=5,
                        help='interpolation and extrapolation situations per seed, '
                             'each (default 5)')
    parser.add_argument('--timing-steps', type=int, default=401,
                        help='reproduction steps timed with moving frames per model and seed '
                             '(default 401)')
    parser.add_argument('--timing-repeats', type=int, default=3,
                        help='passes over the timed steps (default 3)')
    _bench.add_output_arguments(parser, 'metrics.json')
    parser.add_argument('--no-family', action='store_true',
                        help='only the Fig. 5 comparison, not the task-family benchmark '
                             '(benchmarks/bench_situations.py)')
    bench_situations.add_arguments(parser)
    args = parser.parse_args(argv)
    _bench.require_positive(parser, args, ('seeds', 'n_new', 'timing_steps', 'timing_repeats'))
    if args.timing_steps > 401:
        parser.error('--timing-steps must be <= 401 (the length of a demonstration)')
    start = time.perf_counter()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    candidates = bench_situations.parse_ks(args.candidates, parser, '--candidates')
    metrics, runs = run_benchmark(seeds=seeds, n_new=args.n_new, timing_steps=args.timing_steps,
                                  timing_repeats=args.timing_repeats, candidates=candidates,
                                  progress=_bench.to_stderr)
    print(format_table(metrics))
    print()
    print(format_extra_table(metrics))
    print()
    print(format_new_situation_table(metrics))
    print()
    metrics['claims'] = check_claims(metrics, runs)
    print("The paper's ordering, measured here:")
    for claim in metrics['claims'].values():
        print(f"  [{'holds' if claim['holds'] else 'DOES NOT HOLD'}] {claim['text']}")
    args.out.mkdir(parents=True, exist_ok=True)
    metrics['wall_time_s'] = time.perf_counter() - start
    written = [] if args.no_figures else _figures(runs[0], metrics, args.out)
    written.append(_bench.write_json(args.out / 'metrics.json', metrics))
    print('\nwrote ' + ', '.join(str(p) for p in written)
          + f' in {time.perf_counter() - start:.1f} s')
    if not args.no_family:
        print('\n' + '=' * 100
              + '\nNew situations over the dough task family (benchmarks/bench_situations.py)\n')
        bench_situations.run_from_args(args, parser, args.out, not args.no_figures)
        print(f'total {time.perf_counter() - start:.1f} s')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
