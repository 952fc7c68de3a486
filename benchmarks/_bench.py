"""What the benchmark commands share: their models, command line, per-seed loop and files.

``bench_paper.py``, ``bench_situations.py`` and ``bench_place.py`` (``benchmarks/``) each measure
something else; this module holds what they do alike: the four models of the paper's
comparison, the seed and output options and their checks, the loop over seeds with a progress
line, JSON results written atomically and figures written to files (matplotlib imported only
when a figure is drawn).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core.baselines import GPRTrajectoryModels, MultiStreamGMR, ParametricGMM
from tp_gmm_core.tasks import Dough, task_frames
from tp_gmm_core.tpgmm import TPGMM

__all__ = ['FIG5_MODELS', 'MAX_ANGULAR_SPEED', 'MAX_SPEED', 'add_output_arguments',
           'add_seed_arguments', 'dough_frames', 'new_parser', 'place_main', 'pyplot',
           'require_positive', 'run_seeds', 'save_figure', 'to_stderr', 'write_json']

FIG5_MODELS: dict[str, Callable[[int], Any]] = {
    'TP-GMM': lambda k: TPGMM(k),
    'multi-streams GMR': lambda k: MultiStreamGMR(k),
    'PGMM': lambda k: ParametricGMM(k),
    'GPR trajectory models': lambda k: GPRTrajectoryModels(k),
}
"""The four models of the paper's comparison, default options, by the names of its Fig. 5."""
MAX_SPEED, MAX_ANGULAR_SPEED = 0.5, 2.0
"""The reproducer's default speed bounds (m/s, rad/s: ``max_attractor_speed``,
``max_angular_speed``), inside the LQT retrievals every benchmark measures."""


def dough_frames(dough: Dough) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The P = 2 frames of one dough situation: A (2, 4, 4), b (2, 4)."""
    A, b = task_frames(dough, 1)
    return A[0], b[0]


def new_parser(prog: str, doc: str | None) -> argparse.ArgumentParser:
    """The command's parser, described by the first paragraph of its module docstring."""
    return argparse.ArgumentParser(prog=prog, description=(doc or '').split('\n\n')[0])


def add_seed_arguments(parser: argparse.ArgumentParser) -> None:
    """``--seeds`` and ``--first-seed``."""
    parser.add_argument('--seeds', type=int, default=10, help='number of seeds (default 10)')
    parser.add_argument('--first-seed', type=int, default=0, help='first seed (default 0)')


def add_output_arguments(parser: argparse.ArgumentParser, results: str) -> None:
    """``--out`` and ``--no-figures`` (the JSON file ``results`` is written either way)."""
    parser.add_argument('--out', type=Path, default=Path('results'),
                        help='output folder (default results/)')
    parser.add_argument('--no-figures', action='store_true', help=f'write {results} only')


def require_positive(parser: argparse.ArgumentParser, args: argparse.Namespace,
                     names: Sequence[str]) -> None:
    """Exit with the parser's usage error unless every option ``names`` is >= 1."""
    for name in names:
        if getattr(args, name) < 1:
            parser.error(f'--{name.replace("_", "-")} must be >= 1')


def place_main(prog: str, doc: str | None, argv: Sequence[str] | None, *, results: str,
               n_new: int, n_new_help: str, run_benchmark: Callable[..., tuple[Any, Any]],
               format_table: Callable[[Any], str], seeds: int | None = None
               ) -> tuple[argparse.Namespace, dict[str, Any], Any, float]:
    """The command line of a benchmark of the place task (seeds, ``--n-demos``,
    ``--n-components``, ``--n-new``, output): parse ``argv``, run ``run_benchmark`` and print
    its table; returns (args, metrics, per-seed runs, the start's perf_counter)."""
    parser = new_parser(prog, doc)
    add_seed_arguments(parser)
    if seeds is not None:
        parser.set_defaults(seeds=seeds)
    parser.add_argument('--n-demos', type=int, default=10,
                        help='demonstrations per seed (default 10)')
    parser.add_argument('--n-components', type=int, default=12, help='components K (default 12)')
    parser.add_argument('--n-new', type=int, default=n_new,
                        help=f'{n_new_help} (default {n_new})')
    add_output_arguments(parser, results)
    args = parser.parse_args(argv)
    require_positive(parser, args, ('seeds', 'n_demos', 'n_components', 'n_new'))
    start = time.perf_counter()
    first = args.first_seed
    metrics, runs = run_benchmark(seeds=list(range(first, first + args.seeds)),
                                  n_demos=args.n_demos, n_components=args.n_components,
                                  n_new=args.n_new, progress=to_stderr)
    print(format_table(metrics))
    args.out.mkdir(parents=True, exist_ok=True)
    metrics['wall_time_s'] = time.perf_counter() - start
    return args, metrics, runs, start


def to_stderr(line: str) -> None:
    """Progress lines of the commands go to stderr (the tables to stdout)."""
    print(line, file=sys.stderr, flush=True)


def run_seeds(seeds: Iterable[int], run_seed: Callable[[int], dict[str, Any]],
              progress: Callable[[str], None] | None,
              describe: Callable[[dict[str, Any]], str] = lambda run: '',
              ) -> list[dict[str, Any]]:
    """``run_seed(seed)`` for every seed, then ``progress('seed S: <describe(run)>T s')``."""
    runs = []
    for seed in seeds:
        start = time.perf_counter()
        runs.append(run_seed(int(seed)))
        if progress is not None:
            progress(f'seed {seed}: {describe(runs[-1])}{time.perf_counter() - start:.1f} s')
    return runs


def write_json(path: Path, data: Any) -> Path:
    """``data`` as indented JSON, atomically (a temporary file next to it, then a rename)."""
    tmp = path.with_suffix(path.suffix + '.tmp')
    tmp.write_text(json.dumps(data, indent=2, allow_nan=True) + '\n')
    os.replace(tmp, path)
    return path


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the file-only Agg backend."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig: Any, path: Path, rect: tuple[float, float, float, float]) -> Path:
    """Lay ``fig`` out within ``rect`` (room for a suptitle or legend), write it, close it."""
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path
