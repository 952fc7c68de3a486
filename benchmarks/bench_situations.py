"""``benchmarks/bench_situations.py``: the skill in situations never shown, over a family of
dough tasks.

``make bench-paper`` runs it after the paper's Fig. 5 comparison (``benchmarks/bench_paper.py``).
For every seed a task is drawn from :data:`~tp_gmm_core.tasks.DOUGH_TASK_FAMILY` (1-3
strokes, stroke length, start pose, dough size, teacher variability), M = 4 demonstrations
are recorded from it, and the models reproduce the task in new situations inside the
demonstrated area (interpolation) and farther out than the Fig. 5 comparison
(extrapolation: 15-40 cm beyond the demonstrated doughs, orientations never shown), each
time starting where the robot is (the task's nominal start). Every reproduction is compared
with the nominal motion of the task for that dough (what the teacher would have done,
without variability): elongation score (and its ratio to the nominal's), RMSE, start
error, end error, the offset of the rolling phase from the dough centre, and the peak
speed of the reproduced path.

Two parts:

* **K sweep**: the four models (TP-GMM and the three baselines, default options) for K in
  :data:`SWEEP_K`: elongation and RMSE in extrapolation against K (``fig6_k_sweep.png``).
* **Variants** (:data:`VARIANTS`): TP-GMM with K fixed at the paper's 6, chosen by BIC, or
  by leave-one-demonstration-out cross-validation (the lowest mean score; and, for the
  served retrieval, the one-standard-error rule, ``cv-1se``); retrieval product-then-GMR (the
  paper), GMR-then-product or optimal control (``lqt``, :mod:`tp_gmm_core.retrieval`); start
  as retrieved or from the robot's pose (blended for GMR; the LQT's start state); and
  multi-streams GMR with K = 6 and by cross-validation as the reference.

The goals of issue 10 are checked at the end, with paired differences over the same
situations (mean +- standard error), and the two cross-validation rules are compared.
``--variability-scale`` multiplies the teacher variability of every task: noisier
demonstrations, as a teacher on a loaded host records them (``make demo``).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from tp_gmm_core.baselines import MultiStreamGMR
from tp_gmm_core.metrics import elongation_score, end_error, rmse, rolling_offset, start_error
from tp_gmm_core.retrieval import SERVED_METHOD, RobotState
from tp_gmm_core.retrieval.lqt import HANDOVER_CONTROL_WEIGHT
from tp_gmm_core.selection import DEFAULT_CANDIDATES, select_n_components
from tp_gmm_core.tasks import (
    DOUGH_TASK_FAMILY,
    Dough,
    DoughTask,
    dataset_from_demos,
    demonstration_doughs,
    extrapolation_doughs,
    interpolation_doughs,
)
from tp_gmm_core.tpgmm import TPGMM

import _bench
from _stats import format_mean_se, paired_difference, summary

__all__ = ['EXTRAPOLATION_DISTANCE', 'SWEEP_K', 'SWEEP_MODELS', 'VARIANTS', 'Variant',
           'check_goals', 'format_sweep_table', 'format_variants_table', 'main', 'run_benchmark']

EXTRAPOLATION_DISTANCE = (0.15, 0.40)
"""Distance (m) of the extrapolation doughs beyond the box of the demonstrated ones."""

SWEEP_K = (4, 6, 8, 10, 12, 16, 20)

SWEEP_MODELS: dict[str, Callable[[int], Any]] = _bench.FIG5_MODELS

# core of the strokes, fractions of the duration (they roll from 0.30 to 0.85)
_ROLLING = (0.35, 0.80)
_METRICS = ('elongation', 'elongation_ratio', 'rmse_nominal', 'start_error', 'end_error',
            'rolling_offset', 'peak_speed')


@dataclass(frozen=True)
class Variant:
    """One way of building and serving a model.

    Attributes
    ----------
    name : str
    model : {'TP-GMM', 'multi-streams GMR'}
    selection : {'K=6', 'bic', 'cv', 'cv-1se'}
        K fixed at the paper's 6, or chosen by :func:`~tp_gmm_core.select_n_components`
        (``'cv-1se'``: ``criterion='cv', cv_rule='one-se'``).
    retrieval : {'product-gmr', 'gmr-product', 'lqt', 'model'}
        The retrieval method (:mod:`tp_gmm_core.retrieval`; multi-streams: ``'model'``, its
        own GMR-then-product).
    start : {'retrieved', 'blend'}
        Start where the retrieval starts, or at the robot's pose (the start blend of GMR, the
        start state of LQT).
    control_weight : float, optional
        ``'lqt'``: its control weight (default the library's).
    """

    name: str
    model: str
    selection: str
    retrieval: str = 'product-gmr'
    start: str = 'blend'
    control_weight: float | None = None

    @property
    def options(self) -> dict[str, Any]:
        """Keywords of ``model.retriever``: LQT within the reproducer's speed bound."""
        if self.retrieval != 'lqt':
            return {}
        weight = {} if self.control_weight is None else {'control_weight': self.control_weight}
        return {'max_speed': _bench.MAX_SPEED, **weight}


def _variant(model: str, selection: str, retrieval: str, start: str,
             control_weight: float | None = None) -> Variant:
    short = 'TP-GMM' if model == 'TP-GMM' else 'multi-streams'
    shown = '' if retrieval == 'model' else f' {retrieval}'
    shown += '' if control_weight is None else f' r={control_weight:g}'
    return Variant(f'{short} {selection}{shown} {start}', model, selection, retrieval, start,
                   control_weight)


def _variants() -> list[Variant]:
    out = []
    for selection in ('K=6', 'bic', 'cv'):
        for retrieval in ('product-gmr', 'gmr-product'):
            for start in ('retrieved', 'blend'):
                out.append(_variant('TP-GMM', selection, retrieval, start))
        out.append(_variant('TP-GMM', selection, 'lqt', 'blend'))
    # the place task's weight (docs/retrieval.md, "Choosing the control weight")
    out.append(_variant('TP-GMM', 'cv', 'lqt', 'blend', HANDOVER_CONTROL_WEIGHT))
    out.append(_variant('TP-GMM', 'cv-1se', SERVED_METHOD, 'blend'))
    for selection in ('K=6', 'cv'):
        for start in ('retrieved', 'blend'):
            out.append(_variant('multi-streams GMR', selection, 'model', start))
    return out


ONE_SE = f'TP-GMM cv-1se {SERVED_METHOD} blend'
"""The served TP-GMM but with K by the one-standard-error rule (``cv_rule='one-se'``)."""
_SELECTIONS = {'bic': {'criterion': 'bic'}, 'cv': {'criterion': 'cv', 'cv_rule': 'best'},
               'cv-1se': {'criterion': 'cv', 'cv_rule': 'one-se'}}
"""``select_n_components`` keywords of each selection but the fixed K = 6."""


VARIANTS = _variants()
AUTOMATIC = f'TP-GMM cv {SERVED_METHOD} blend'
"""The TP-GMM the suite serves by default: K by cross-validation, the served retrieval
(:data:`~tp_gmm_core.retrieval.SERVED_METHOD`), starting from the robot's pose."""
REFERENCE = 'multi-streams cv blend'


# ---------------------------------------------------------------------------- situations
def _situations(seed: int, n_demos: int, n_new: int,
                variability_scale: float = 1.0) -> dict[str, Any]:
    task_ss, demo_ss, new_ss = np.random.SeedSequence([seed, 10]).spawn(3)
    task = DOUGH_TASK_FAMILY.sample(np.random.default_rng(task_ss))
    task = dataclasses.replace(task, variability=task.variability * variability_scale)
    size = {'minor': task.minor, 'major': task.major, 'thickness': task.thickness}
    rng = np.random.default_rng(demo_ss)
    doughs = demonstration_doughs(rng, n_demos, **size)
    demos = [task.demo(d, rng) for d in doughs]
    rng_new = np.random.default_rng(new_ss)
    return {'task': task, 'doughs': doughs, 'data': dataset_from_demos(demos),
            'interp': interpolation_doughs(doughs, n_new, rng_new, **size),
            'extrap': extrapolation_doughs(doughs, n_new, rng_new,
                                           distance=EXTRAPOLATION_DISTANCE, **size)}


def _evaluate(model: Any, task: DoughTask, doughs: Sequence[Dough], *, start: str,
              retrieval: str | None, options: dict[str, Any] | None = None,
              ) -> dict[str, list[float]]:
    """Every metric of every situation, reproduced at the nominal motion's times."""
    rec: dict[str, list[float]] = {m: [] for m in _METRICS}
    for dough in doughs:
        nominal = task.nominal(dough)
        state = RobotState(nominal.x[0]) if start == 'blend' else None
        retriever = model.retriever(retrieval, **(options or {}))
        mu = retriever.path(nominal.t, *_bench.dough_frames(dough), start=state).positions
        s = nominal.t / nominal.t[-1]
        rolling = (s >= _ROLLING[0]) & (s <= _ROLLING[1])
        score, nominal_score = elongation_score(mu, dough), elongation_score(nominal.x, dough)
        rec['elongation'].append(score)
        rec['elongation_ratio'].append(score / nominal_score)
        rec['rmse_nominal'].append(rmse(mu, nominal.x))
        rec['start_error'].append(start_error(mu, nominal.x[0]))
        rec['end_error'].append(end_error(mu, nominal.x[-1]))
        rec['rolling_offset'].append(rolling_offset(mu, dough, rolling))
        rec['peak_speed'].append(float(np.max(np.linalg.norm(np.diff(mu, axis=0), axis=1)
                                              / np.diff(nominal.t))))
    return rec


# ---------------------------------------------------------------------------- one seed
def _fit(variant: Variant, data: tuple, candidates: Sequence[int], cache: dict) -> Any:
    """The variant's model (fits shared between variants that differ only in how they
    reproduce)."""
    X, A, b, lengths = data
    cv_retrieval = variant.retrieval if variant.selection.startswith('cv') else None
    key = (variant.model, variant.selection, cv_retrieval)
    if key not in cache:
        make = (lambda k: TPGMM(k)) if variant.model == 'TP-GMM' else (lambda k: MultiStreamGMR(k))
        if variant.selection == 'K=6':
            cache[key] = make(6).fit(X, A, b, lengths=lengths)
        else:
            cache[key], _ = select_n_components(
                X, A, b, lengths=lengths, candidates=candidates, estimator=make,
                **_SELECTIONS[variant.selection], retrieval=cv_retrieval)
    return cache[key]


def _gmr(model: Any) -> str:
    """The model's first GMR retrieval (the paper's way for every model of the K sweep)."""
    return next(m for m in model.retrievals if m != 'lqt')


def _run_seed(seed: int, *, n_demos: int, n_new: int, sweep_ks: Sequence[int],
              candidates: Sequence[int], variants: Sequence[Variant],
              variability_scale: float) -> dict[str, Any]:
    sit = _situations(seed, n_demos, n_new, variability_scale)
    task, data = sit['task'], sit['data']
    out: dict[str, Any] = {'seed': seed, 'task': task, 'situations': sit,
                           'sweep': {}, 'variants': {},
                           'nominal': [elongation_score(task.nominal(d).x, d)
                                       for d in sit['extrap']]}
    for name, make in SWEEP_MODELS.items():
        for k in sweep_ks:
            try:
                model = make(k).fit(*data[:3], lengths=data[3])
                out['sweep'][(name, k)] = _evaluate(model, task, sit['extrap'],
                                                    start='blend', retrieval=_gmr(model))
            except ValueError as exc:           # e.g. an emptied component: reported, never hidden
                out['sweep'][(name, k)] = {'failed': str(exc)}
    cache: dict = {}
    for variant in variants:
        model = _fit(variant, data, candidates, cache)
        rec = {key: _evaluate(model, task, sit[key], start=variant.start,
                              retrieval=variant.retrieval, options=variant.options)
               for key in ('interp', 'extrap')}
        rec['n_components'] = int(model.dims[0])
        out['variants'][variant.name] = rec
    return out


def run_benchmark(*, seeds: Sequence[int], n_demos: int = 4, n_new: int = 5,
                  sweep_ks: Sequence[int] = SWEEP_K,
                  candidates: Sequence[int] = DEFAULT_CANDIDATES,
                  variants: Sequence[Variant] = tuple(VARIANTS),
                  variability_scale: float = 1.0,
                  progress: Callable[[str], None] | None = None
                  ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run both parts; returns (the metrics as written to ``situations.json``, per-seed runs).

    ``variability_scale`` multiplies each task's teacher variability (1: the family's).
    """
    config = {'n_demos': n_demos, 'n_new': n_new, 'sweep_ks': sweep_ks,
              'candidates': candidates, 'variants': variants,
              'variability_scale': variability_scale}
    runs = _bench.run_seeds(seeds, partial(_run_seed, **config), progress, _describe)
    return _collect(runs, **config), runs


def _describe(run: dict[str, Any]) -> str:
    """The progress line's account of a seed: its task and the chosen K."""
    t = run['task']
    ks = {v: r['n_components'] for v, r in run['variants'].items()
          if v in (AUTOMATIC, ONE_SE, f'TP-GMM bic {SERVED_METHOD} blend')}
    return f'{t.n_strokes} stroke(s), {t.duration:.1f} s; chosen K {ks}; '


def _collect(runs: list[dict[str, Any]], **config: Any) -> dict[str, Any]:
    sweep: dict[str, Any] = {}
    for name in SWEEP_MODELS:
        for k in config['sweep_ks']:
            recs = [r['sweep'][(name, k)] for r in runs]
            ok = [rec for rec in recs if 'failed' not in rec]
            sweep.setdefault(name, {})[str(k)] = {
                m: summary([v for rec in ok for v in rec[m]]) for m in _METRICS}
            sweep[name][str(k)]['failures'] = len(recs) - len(ok)
    variants: dict[str, Any] = {}
    for variant in config['variants']:
        recs = [r['variants'][variant.name] for r in runs]
        variants[variant.name] = {
            'model': variant.model, 'selection': variant.selection,
            'retrieval': variant.retrieval,
            'start': variant.start,
            'n_components': [rec['n_components'] for rec in recs],
            **{key: {m: summary([v for rec in recs for v in rec[key][m]]) for m in _METRICS}
               for key in ('interp', 'extrap')}}
    nominal = summary([v for r in runs for v in r['nominal']])
    return {
        'description': 'New situations over a family of dough-rolling tasks (issue 10).',
        'config': {'seeds': [r['seed'] for r in runs], 'n_demonstrations': config['n_demos'],
                   'new_situations_per_set_and_seed': config['n_new'],
                   'extrapolation_distance_m': list(EXTRAPOLATION_DISTANCE),
                   'sweep_k': list(config['sweep_ks']),
                   'cv_and_bic_candidates': list(config['candidates']),
                   'variability_scale': config['variability_scale'],
                   'rolling_window_fraction_of_duration': list(_ROLLING),
                   'tasks': [vars(r['task']) for r in runs]},
        'units': {'elongation': 'm', 'elongation_ratio': 'score / nominal motion score',
                  'rmse_nominal': 'm, against the nominal motion', 'start_error': 'm',
                  'end_error': 'm', 'rolling_offset': 'm, top view', 'peak_speed': 'm/s'},
        'sweep': sweep, 'variants': variants, 'nominal_elongation_extrap': nominal,
        'goals': check_goals(runs),
    }


# --------------------------------------------------------------------------------- goals
def _values(runs: list[dict[str, Any]], variant: str, key: str, metric: str) -> list[float]:
    return [v for r in runs for v in r['variants'][variant][key][metric]]


def check_goals(runs: list[dict[str, Any]], automatic: str = AUTOMATIC,
                reference: str = REFERENCE) -> dict[str, Any]:
    """The goals of issue 10, measured: each with its figures and a verdict."""
    tp = {m: summary(_values(runs, automatic, 'extrap', m)) for m in _METRICS}
    vs = {ref: paired_difference(_values(runs, automatic, 'extrap', 'elongation'),
                                 _values(runs, ref, 'extrap', 'elongation'))
          for ref in (reference, 'multi-streams K=6 blend')}
    nominal = summary([v for r in runs for v in r['nominal']])
    start_max = max(_values(runs, automatic, 'extrap', 'start_error')
                    + _values(runs, automatic, 'interp', 'start_error'))
    goals = {}
    for ref, d in vs.items():
        beyond = abs(d['mean']) > 2 * d['se'] if d['n'] else False
        goals[f'tpgmm_ge_{ref}'] = {
            'holds': bool(d['mean'] >= 0), 'beyond_2_se': bool(beyond), 'paired_difference': d,
            'text': (f"extrapolation elongation, {automatic} - {ref}: {d['mean']:+.4f} m +- "
                     f"{d['se']:.4f} (s.e., n = {d['n']}; {'beyond' if beyond else 'within'} 2 "
                     f"s.e.; TP-GMM >= in {d['a_ge_b']}/{d['n']})")}
    ratio = tp['elongation']['mean'] / nominal['mean']
    goals['score_ge_0.9_nominal'] = {
        'holds': bool(ratio >= 0.9), 'ratio_of_means': ratio,
        'mean_of_ratios': tp['elongation_ratio'],
        'text': (f"extrapolation elongation {tp['elongation']['mean']:.3f} m vs nominal "
                 f"{nominal['mean']:.3f} m: x{ratio:.3f} (mean of per-situation ratios "
                 f"{format_mean_se(tp['elongation_ratio'])})")}
    goals['start_error_le_1cm'] = {
        'holds': bool(start_max <= 0.01), 'max_m': start_max,
        'text': f"start error: mean {tp['start_error']['mean'] * 1e3:.2f} mm, "
                f"max {start_max * 1e3:.2f} mm (all new situations)"}
    goals['rmse_nominal_reported'] = {
        'holds': True, 'summary': tp['rmse_nominal'],
        'text': ("RMSE against the nominal motion in extrapolation: "
                 f"{tp['rmse_nominal']['mean']:.3f} m +- {tp['rmse_nominal']['se']:.3f} (s.e.), "
                 f"sd {tp['rmse_nominal']['sd']:.3f}")}
    if all(ONE_SE in r['variants'] for r in runs):
        goals['cv_rule_best_vs_one_se'] = _compare_cv_rules(runs, automatic)
    return goals


def _compare_cv_rules(runs: list[dict[str, Any]], automatic: str) -> dict[str, Any]:
    """The default rule (lowest mean score) against the one-standard-error rule: it holds when
    the default reproduces the nominal motions at least as closely (paired RMSE over the same
    situations); the worst situation's elongation ratio of each is reported beside it."""
    d = paired_difference(_values(runs, ONE_SE, 'extrap', 'rmse_nominal'),
                          _values(runs, automatic, 'extrap', 'rmse_nominal'))
    worst = {name: min(_values(runs, name, 'extrap', 'elongation_ratio'))
             for name in (automatic, ONE_SE)}
    return {
        'holds': bool(d['mean'] >= 0), 'paired_rmse_difference': d,
        'worst_elongation_ratio': worst,
        'text': (f"K rule, extrapolation: worst elongation ratio x{worst[automatic]:.3f} "
                 f"(lowest mean CV score) vs x{worst[ONE_SE]:.3f} (one standard error); RMSE "
                 f"one-se - best {1e3 * d['mean']:+.1f} +- {1e3 * d['se']:.1f} mm (s.e., "
                 f"best as close or closer in {d['a_ge_b']}/{d['n']})")}


# ---------------------------------------------------------------------------------- text
def format_sweep_table(metrics: dict[str, Any]) -> str:
    """Elongation ratio and RMSE against the nominal motion (extrapolation) for every K."""
    ks = metrics['config']['sweep_k']
    lines = ['K sweep, extrapolation (mean+-s.e.): elongation / nominal | RMSE against '
             'the nominal [m]',
             f"{'model':<22}" + ''.join(f' | K={k:<15}' for k in ks)]
    for name, rows in metrics['sweep'].items():
        cells = []
        for k in ks:
            s = rows[str(k)]
            cells.append('failed' if s['failures'] == len(metrics['config']['seeds'])
                         else f"{s['elongation_ratio']['mean']:.2f} "
                              f"{s['rmse_nominal']['mean']:.3f}")
        lines.append(f'{name:<22}' + ''.join(f' | {c:<17}' for c in cells))
    return '\n'.join(lines)


_VARIANT_COLUMNS = (('elong/nom', 'elongation_ratio', '.3f', 1),
                    ('elong [m]', 'elongation', '.3f', 1), ('RMSE [m]', 'rmse_nominal', '.3f', 1),
                    ('start [mm]', 'start_error', '.1f', 1e3),
                    ('end [mm]', 'end_error', '.1f', 1e3),
                    ('roll off [mm]', 'rolling_offset', '.1f', 1e3),
                    ('peak [m/s]', 'peak_speed', '.2f', 1))


def format_variants_table(metrics: dict[str, Any], key: str = 'extrap') -> str:
    """Selection criterion x retrieval order x start handling, one row each (mean+-s.e.)."""
    width = 36
    lines = [f"Variants, {'extrapolation' if key == 'extrap' else 'interpolation'} (mean+-s.e. "
             "over situations x seeds; K: chosen per seed)",
             f"{'variant':<{width}} | {'K':<12}"
             + ''.join(f' | {c[0]:<13}' for c in _VARIANT_COLUMNS)]
    for name, rec in metrics['variants'].items():
        ks = rec['n_components']
        k_text = f'{min(ks)}-{max(ks)}' if min(ks) != max(ks) else str(ks[0])
        cells = []
        for _, m, fmt, scale in _VARIANT_COLUMNS:
            s = dict(rec[key][m])
            s['mean'], s['se'] = s['mean'] * scale, s['se'] * scale
            cells.append(format_mean_se(s, fmt))
        lines.append(f'{name:<{width}} | {k_text:<12}' + ''.join(f' | {c:<13}' for c in cells))
    return '\n'.join(lines)


def _figure(metrics: dict[str, Any], out: Path) -> Path:
    colours = {'TP-GMM': '#d62728', 'multi-streams GMR': '#1f77b4', 'PGMM': '#2ca02c',
               'GPR trajectory models': '#9467bd'}
    ks = metrics['config']['sweep_k']
    fig, axes = _bench.pyplot().subplots(1, 2, figsize=(12, 4.6))
    for name, rows in metrics['sweep'].items():
        for ax, m in zip(axes, ('elongation_ratio', 'rmse_nominal')):
            mean = np.array([rows[str(k)][m]['mean'] for k in ks])
            se = np.array([rows[str(k)][m]['se'] for k in ks])
            ax.errorbar(ks, mean, yerr=se, marker='o', capsize=3, color=colours[name], label=name)
    axes[0].axhline(1.0, color='0.4', linestyle=':', label='nominal motion')
    axes[0].axhline(0.9, color='0.6', linestyle='--', linewidth=0.8, label='goal: 0.9 x nominal')
    axes[0].set_ylabel('elongation score / nominal motion score')
    axes[1].set_ylabel('RMSE against the nominal motion [m, log scale]')
    axes[1].set_yscale('log')
    for ax in axes:
        ax.set_xlabel('K (components)')
        ax.grid(True, alpha=0.3)
        ax.set_xticks(ks)
    axes[0].legend(fontsize=8)
    cfg = metrics['config']
    fig.suptitle(f"Extrapolation over the dough task family against K ({len(cfg['seeds'])} seeds, "
                 f"{cfg['new_situations_per_set_and_seed']} situations each, start "
                 "blended; mean +- s.e.)")
    return _bench.save_figure(fig, out / 'fig6_k_sweep.png', (0, 0, 1, 0.93))


def print_report(metrics: dict[str, Any]) -> None:
    print(format_sweep_table(metrics))
    print()
    print(format_variants_table(metrics, 'extrap'))
    print()
    print(format_variants_table(metrics, 'interp'))
    print()
    print('Goals (issue 10), measured here:')
    for goal in metrics['goals'].values():
        print(f"  [{'holds' if goal['holds'] else 'DOES NOT HOLD'}] {goal['text']}")


def write_results(metrics: dict[str, Any], out: Path, *, figures: bool = True) -> list[Path]:
    """``situations.json`` (atomically) and ``fig6_k_sweep.png`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    written = [_figure(metrics, out)] if figures else []
    return written + [_bench.write_json(out / 'situations.json', metrics)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of this benchmark (shared with ``benchmarks/bench_paper.py``)."""
    parser.add_argument('--family-seeds', type=int, default=10,
                        help='tasks drawn from the family, one per seed (default 10)')
    parser.add_argument('--family-new', type=int, default=5,
                        help='interpolation and extrapolation situations per task, '
                             'each (default 5)')
    parser.add_argument('--sweep-k', default=','.join(map(str, SWEEP_K)),
                        help=f"K values of the sweep (default {','.join(map(str, SWEEP_K))})")
    parser.add_argument('--candidates',
                        default=f'{DEFAULT_CANDIDATES[0]}..{DEFAULT_CANDIDATES[-1]}',
                        help='candidate K of cv and bic selection, e.g. 2..20 or 4,6,8')
    parser.add_argument('--variability-scale', type=float, default=1.0,
                        help="multiply every task's teacher variability (noisier "
                             'demonstrations; default 1)')


def parse_ks(text: str, parser: argparse.ArgumentParser, option: str) -> list[int]:
    try:
        if '..' in text:
            lo, hi = text.split('..')
            ks = list(range(int(lo), int(hi) + 1))
        else:
            ks = [int(v) for v in text.split(',') if v]
    except ValueError:
        parser.error(f'{option} expects "2..20" or "4,6,8", got {text!r}')
    if not ks or min(ks) < 1:
        parser.error(f'{option} needs positive K values, got {text!r}')
    return ks


def run_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser, out: Path,
                  figures: bool) -> dict[str, Any]:
    _bench.require_positive(parser, args, ('family_seeds', 'family_new'))
    if not args.variability_scale >= 0:     # NaN too
        parser.error(f'--variability-scale must be >= 0, got {args.variability_scale}')
    metrics, _ = run_benchmark(seeds=range(args.family_seeds), n_new=args.family_new,
                               sweep_ks=parse_ks(args.sweep_k, parser, '--sweep-k'),
                               candidates=parse_ks(args.candidates, parser, '--candidates'),
                               variability_scale=args.variability_scale,
                               progress=_bench.to_stderr)
    print_report(metrics)
    written = write_results(metrics, out, figures=figures)
    print('\nwrote ' + ', '.join(str(p) for p in written))
    return metrics


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python benchmarks/bench_situations.py``."""
    parser = _bench.new_parser('bench_situations.py', __doc__)
    add_arguments(parser)
    _bench.add_output_arguments(parser, 'situations.json')
    args = parser.parse_args(argv)
    start = time.perf_counter()
    run_from_args(args, parser, args.out, not args.no_figures)
    print(f'in {time.perf_counter() - start:.1f} s')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
