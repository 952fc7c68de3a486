"""``make bench-selection``: choosing K with parallel fits, k folds, and for pose models.

1. **Dough task, position TP-GMM** (``tp_gmm_core.select_n_components`` with its defaults:
   K = 2..20, patience 4, the served retrieval): for 8 and 16 demonstrations, the wall time of
   the cross-validation with ``n_jobs`` = 1, 2 and -1 (every core), and under a Dask local
   cluster (``dask.distributed.LocalCluster(n_workers=2, processes=True)`` with
   ``joblib.parallel_config(backend='dask')``); whether every run chose the same K with the
   same scores; and the cost of leave-one-out against 5 folds (``cv_folds``).
2. **Place task, pose model** (``PoseTPGMM``, ``covariance_type='time_coupled'`` as the
   trainer fits it, :mod:`tp_gmm_core.tasks.approach_place`): the same demonstrations
   resampled at 100 points per demonstration, 20 Hz and 50 Hz; the K chosen by pose
   cross-validation and by BIC at each rate, and with each K the final-orientation error
   (deg) and final-position error (mm) against the nominal motion, in the demonstrated
   situations and in new ones, retrieved with the served retrieval from the nominal start.

Writes ``selection.json`` (default ``results/``); about 75 min on the loaded 2-core machine.
Lives in tests/support because Dask is a test and benchmark dependency only (the library
needs joblib alone). Wall times depend on what else runs on the machine: the load average is
recorded with them.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import joblib
import numpy as np

from tp_gmm_core import PoseTPGMM, select_n_components
from tp_gmm_core import quaternion as quat
from tp_gmm_core.retrieval import RobotState
from tp_gmm_core.selection import DEFAULT_CANDIDATES
from tp_gmm_core.tasks import (
    approach_place_demo,
    dataset_from_demos,
    demonstration_doughs,
    demonstration_place_situations,
    dough_rolling_demo,
    new_place_situations,
    place_dataset_from_demos,
)

from _bench import write_json

PLACE_DURATION = 10.0
"""Seconds of a place demonstration (the task's default)."""
PLACE_RATES = {'100 points': 99 / PLACE_DURATION, '20 Hz': 20.0, '50 Hz': 50.0}
"""Resampling rates of the place demonstrations (Hz): 100 points per demonstration, 20 Hz,
and the trainer's 50 Hz (issue 21 saw BIC choose K = 20 at 50 Hz and K = 7 at 100 points)."""
EVALUATION_RATE = 20.0
"""Samples per second at which the retrieved place motions are compared with the nominal."""


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _load() -> float:
    return float(os.getloadavg()[0])


CANDIDATES: list[int] = list(DEFAULT_CANDIDATES)
"""The K tried (``--candidates``)."""


def _timed(X, A, b, lengths, **options: Any) -> tuple[dict[str, Any], Any]:
    """One selection: its wall time, the load average around it, what it chose."""
    load, start = _load(), time.perf_counter()
    best, _ = select_n_components(X, A, b, lengths=lengths, candidates=CANDIDATES, **options)
    seconds = time.perf_counter() - start
    sel = best.selection_
    record = {'seconds': round(seconds, 2), 'load_before': round(load, 1),
              'load_after': round(_load(), 1), 'n_components': int(sel.n_components),
              'criterion': sel.criterion, 'scores': sel.to_json()['scores']}
    if sel.criterion == 'cv':
        record.update(cv_scheme=sel.cv_scheme, n_folds=sel.n_folds)
    if sel.orientation_scores:
        record.update(position_scores=sel.to_json()['position_scores'],
                      orientation_scores_deg={str(k): round(float(np.degrees(v)), 3)
                                              for k, v in sel.orientation_scores.items()})
    return record, best


def _warm_up(X, A, b, lengths, n_jobs: int | None) -> float:
    """Seconds of a first, small selection (joblib starts its worker processes, which import
    the library), so that the timed run measures the fits, not the start-up."""
    start = time.perf_counter()
    select_n_components(X, A, b, lengths=lengths, candidates=[2], n_jobs=n_jobs, cv_folds=2)
    return round(time.perf_counter() - start, 2)


def _on_dask(workers: int, run: Callable[[], tuple[dict[str, Any], Any]],
             run_warm_up: Callable[[], float]) -> tuple[dict[str, Any], Any]:
    """``run()`` with joblib's Dask backend on a local cluster of ``workers`` processes."""
    from dask.distributed import Client, LocalCluster

    start = time.perf_counter()
    with LocalCluster(n_workers=workers, processes=True, threads_per_worker=1,
                      dashboard_address=None) as cluster, Client(cluster):
        started = time.perf_counter() - start
        with joblib.parallel_config(backend='dask'):
            warm_up = run_warm_up()
            record, best = run()
    record['cluster_start_seconds'] = round(started, 2)
    record['worker_start_seconds'] = warm_up
    return record, best


# ---------------------------------------------------------------------- dough
def dough_data(n_demos: int, seed: int):
    """``n_demos`` demonstrations of the paper's dough task (8 s at 50 Hz), seeded."""
    rng = np.random.default_rng([seed, n_demos])
    doughs = demonstration_doughs(rng, n_demos)
    return dataset_from_demos([dough_rolling_demo(d, rng=rng) for d in doughs])


def bench_dough(n_demos: int, seed: int, jobs: Sequence[int],
                dask_workers: int) -> dict[str, Any]:
    """Cross-validation of the dough task with ``n_demos`` demonstrations, several ways."""
    X, A, b, lengths = dough_data(n_demos, seed)
    runs: dict[str, dict[str, Any]] = {}
    for n_jobs in jobs:
        warm_up = _warm_up(X, A, b, lengths, n_jobs)
        runs[f'n_jobs={n_jobs}'], _ = _timed(X, A, b, lengths, n_jobs=n_jobs)
        runs[f'n_jobs={n_jobs}']['worker_start_seconds'] = warm_up
        _say(f'dough M={n_demos} n_jobs={n_jobs}: {_line(runs[f"n_jobs={n_jobs}"])}')
    if dask_workers > 0:
        runs['dask'], _ = _on_dask(dask_workers, lambda: _timed(X, A, b, lengths),
                                   lambda: _warm_up(X, A, b, lengths, None))
        _say(f'dough M={n_demos} dask ({dask_workers} worker processes): {_line(runs["dask"])}')
    default = runs[f'n_jobs={jobs[0]}']
    other = None if n_demos > 10 else 5            # the scheme 'auto' did not take
    key = 'leave-one-out' if other is None else '5-fold'
    runs[key], _ = _timed(X, A, b, lengths, cv_folds=other)
    _say(f'dough M={n_demos} {key}: {_line(runs[key])}')
    same = [name for name, r in runs.items() if name != key
            and r['n_components'] == default['n_components'] and r['scores'] == default['scores']]
    base = default['seconds']
    return {'n_demonstrations': n_demos, 'n_datapoints': int(X.shape[0]), 'runs': runs,
            'identical_to_n_jobs_1': same,
            'all_identical': len(same) == len(runs) - 1,
            'speedup': {name: round(base / r['seconds'], 2) for name, r in runs.items()}}


def _line(record: dict[str, Any]) -> str:
    k = record['n_components']
    return (f"K={k} ({record.get('cv_scheme', record['criterion'])}, score "
            f"{record['scores'][str(k)]:.5g}) in {record['seconds']:.1f} s "
            f"(load {record['load_before']:.0f})")


# ---------------------------------------------------------------------- place
def place_demos(n_demos: int, seed: int, rate: float) -> list[Any]:
    """The same teacher at every rate: each demonstration has its own seeded generator, and
    the task draws nothing that depends on the number of samples."""
    situations = demonstration_place_situations(np.random.default_rng([seed, 0]), n_demos)
    return [approach_place_demo(s, rng=np.random.default_rng([seed, 1, i]),
                                duration=PLACE_DURATION, rate=rate)
            for i, s in enumerate(situations)]


def final_errors(model: Any, situations: Sequence[Any]) -> dict[str, float]:
    """Errors against the nominal motion (no variability) of each situation, retrieved with
    the served retrieval from the nominal start pose: at the end (orientation in deg,
    position in mm) and averaged over the motion; means and largest over the situations."""
    retriever = model.retriever()
    ends_q, ends_p, means_q = [], [], []
    for s in situations:
        nominal = approach_place_demo(s, duration=PLACE_DURATION, rate=EVALUATION_RATE,
                                      variability=0.0)
        traj = retriever.path(nominal.t, *s.frames(),
                              start=RobotState(nominal.x[0], orientation=nominal.q[0]))
        angle = np.degrees(quat.angle_between(traj.orientations, nominal.q))
        ends_q.append(float(angle[-1]))
        means_q.append(float(angle.mean()))
        ends_p.append(1e3 * float(np.linalg.norm(traj.positions[-1] - nominal.x[-1])))
    return {'final_orientation_deg_mean': round(float(np.mean(ends_q)), 2),
            'final_orientation_deg_max': round(float(np.max(ends_q)), 2),
            'final_position_mm_mean': round(float(np.mean(ends_p)), 1),
            'orientation_deg_mean_along_motion': round(float(np.mean(means_q)), 2)}


def bench_place(n_demos: int, seed: int, rates: dict[str, float], n_new: int, n_jobs: int,
                bic: bool) -> dict[str, Any]:
    """K by pose cross-validation (and by BIC) at each rate, and its final errors."""
    situations = demonstration_place_situations(np.random.default_rng([seed, 0]), n_demos)
    new = new_place_situations(situations, n_new, np.random.default_rng([seed, 2]))
    out: dict[str, Any] = {}
    for name, rate in rates.items():
        X, A, b, lengths = place_dataset_from_demos(place_demos(n_demos, seed, rate))
        per_rate: dict[str, Any] = {'points_per_demonstration': int(lengths[0])}
        for criterion in ('cv', 'bic') if bic else ('cv',):
            record, best = _timed(X, A, b, lengths, criterion=criterion, n_jobs=n_jobs,
                                  estimator=lambda k: PoseTPGMM(k,
                                                                covariance_type='time_coupled'))
            record['demonstrated'] = final_errors(best, situations)
            record['new'] = final_errors(best, new)
            per_rate[criterion] = record
            _say(f'place {name} ({lengths[0]} points) {criterion}: {_line(record)}; final '
                 f"orientation {record['demonstrated']['final_orientation_deg_mean']:.1f} deg "
                 f"(demonstrated), {record['new']['final_orientation_deg_mean']:.1f} deg (new)")
        out[name] = per_rate
    chosen = {name: r['cv']['n_components'] for name, r in out.items()}
    return {'n_demonstrations': n_demos, 'n_new_situations': n_new, 'rates': out,
            'cv_chosen_k': chosen, 'cv_k_spread': max(chosen.values()) - min(chosen.values()),
            'bic_chosen_k': ({name: r['bic']['n_components'] for name, r in out.items()}
                             if bic else None)}


# ---------------------------------------------------------------------- main
def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='bench_selection', description=__doc__.split('\n\n')[0])
    parser.add_argument('--dough-demos', default='8,16',
                        help='numbers of dough demonstrations (default 8,16; empty: skip)')
    parser.add_argument('--jobs', default='1,2,-1', help='n_jobs values timed (default 1,2,-1)')
    parser.add_argument('--dask-workers', type=int, default=2,
                        help='worker processes of the Dask local cluster (0: skip; default 2)')
    parser.add_argument('--place-demos', type=int, default=6,
                        help='place demonstrations (default 6; 0 skips the place task)')
    parser.add_argument('--rates', default=','.join(PLACE_RATES),
                        help=f'place resampling rates among {", ".join(PLACE_RATES)}')
    parser.add_argument('--no-bic', action='store_true', help='skip BIC on the place task')
    parser.add_argument('--new', type=int, default=10, help='new place situations (default 10)')
    parser.add_argument('--candidates', default='2..20', help='K tried: "2..20" or "2,4,6"')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--out', type=Path, default=Path('results'),
                        help='output folder (default results/)')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    jobs = [int(j) for j in args.jobs.split(',') if j]
    lo, _, hi = args.candidates.partition('..')
    CANDIDATES[:] = (list(range(int(lo), int(hi) + 1)) if hi
                     else [int(k) for k in args.candidates.split(',')])
    rates = {name: PLACE_RATES[name] for name in args.rates.split(',') if name}
    results: dict[str, Any] = {
        'machine': {'python': platform.python_version(), 'numpy': np.__version__,
                    'joblib': joblib.__version__, 'cores': os.cpu_count(),
                    'effective_n_jobs(-1)': joblib.effective_n_jobs(-1)},
        'dough': [bench_dough(int(m), args.seed, jobs, args.dask_workers)
                  for m in args.dough_demos.split(',') if m]}
    if args.place_demos > 0 and rates:
        results['place'] = bench_place(args.place_demos, args.seed, rates, args.new,
                                       n_jobs=-1, bic=not args.no_bic)
    args.out.mkdir(parents=True, exist_ok=True)
    path = write_json(args.out / 'selection.json', results)
    print(_summary(results))
    print(f'wrote {path}')
    return 0


def _summary(results: dict[str, Any]) -> str:
    lines = ['dough task, position TP-GMM, K = 2..20 by cross-validation:']
    for d in results['dough']:
        lines.append(f"  M={d['n_demonstrations']} ({d['n_datapoints']} datapoints), same K and "
                     f"scores in every run: {d['all_identical']}")
        for name, r in d['runs'].items():
            lines.append(f"    {name:14s} {_line(r)}  x{d['speedup'][name]:.2f}")
    place = results.get('place')
    if place:
        lines.append(f"place task, PoseTPGMM, {place['n_demonstrations']} demonstrations: K by "
                     f"pose CV {place['cv_chosen_k']}, by BIC {place['bic_chosen_k']}")
        for name, r in place['rates'].items():
            for criterion in ('cv', 'bic'):
                if criterion in r:
                    c = r[criterion]
                    lines.append(f"    {name:10s} {criterion:3s} {_line(c)}; final orientation "
                                 f"{c['demonstrated']['final_orientation_deg_mean']:.1f} / "
                                 f"{c['new']['final_orientation_deg_mean']:.1f} deg (max "
                                 f"{c['new']['final_orientation_deg_max']:.1f}), final position "
                                 f"{c['new']['final_position_mm_mean']:.0f} mm (new)")
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.exit(main())
