"""``tp-gmm-bench-core``: timings of the core library (a benchmark, not a test).

For K = 6, P = 2, D = 4, N = 800 (4 dough-rolling demonstrations of 200 points):
EM time per iteration and to convergence, Eq. 5 product time, one reproduction step with
moving frames (product + GMR at one time), GMR for T = 200; then EM time per iteration for
N = 1e4, 1e5, 1e6 with the peak memory EM allocates beyond its inputs.

Goals (issue 2): product <= 25 us, one step with moving frames <= 50 us, GMR T = 200 <=
0.15 ms, EM linear in N. The figures are printed, never asserted.
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
import timeit
import tracemalloc
from typing import Callable, Sequence

import numpy as np

from .tasks import Dough, dataset_from_demos, dough_rolling_demo, task_frames
from .tpgmm import TPGMM

__all__ = ['main']


def _per_call(fn: Callable[[], object], min_time: float = 0.3, repeat: int = 5) -> float:
    """Best-of-``repeat`` seconds per call of ``fn`` (each repeat lasts ~``min_time``)."""
    number = 1
    while True:
        t = timeit.timeit(fn, number=number)
        if t >= min_time / 4 or number >= 1 << 20:
            break
        number *= 4
    number = max(1, int(number * (min_time / max(t, 1e-9))))
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def _demo_data(n_demos: int, points: int, seed: int):
    rng = np.random.default_rng(seed)
    doughs = [Dough(rng.uniform(0.5, 0.7), rng.uniform(-0.15, 0.15), rng.uniform(-np.pi / 2, np.pi / 2))
              for _ in range(n_demos)]
    duration = 8.0
    demos = [dough_rolling_demo(d, rng=rng, duration=duration, rate=(points - 1) / duration) for d in doughs]
    return dataset_from_demos(demos)


def _fmt_us(seconds: float) -> str:
    return f'{seconds * 1e6:9.1f} us'


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='tp-gmm-bench-core', description=__doc__.split('\n\n')[0])
    parser.add_argument('--sizes', default='1e4,1e5,1e6',
                        help='datapoint counts for the EM scaling run (default 1e4,1e5,1e6)')
    parser.add_argument('--scaling-iters', type=int, default=3,
                        help='EM iterations timed per size in the scaling run (default 3)')
    args = parser.parse_args(argv)
    sizes = [int(float(s)) for s in args.sizes.split(',') if s]

    print(f'tp_gmm_core benchmark  (Python {platform.python_version()}, numpy {np.__version__}, '
          f'{platform.machine()})')
    X, A, b, lengths = _demo_data(4, 200, seed=0)
    print(f'\nK = 6, P = 2, D = 4, N = {len(X)} ({len(lengths)} demonstrations)')

    t0 = time.perf_counter()
    model = TPGMM(6).fit(X, A, b, lengths=lengths)
    total = time.perf_counter() - t0
    iters = max(model.n_iter_, 1)
    print(f'  EM to convergence           {total * 1e3:9.1f} ms  ({model.n_iter_} iterations, '
          f'converged={model.converged_}, {total / iters * 1e3:.2f} ms per iteration incl. init)')
    one = TPGMM(6, max_iter=20, tol=0.0)
    t_fixed = _per_call(lambda: one.fit(X, A, b, lengths=lengths), min_time=0.5, repeat=3)
    print(f'  EM per iteration            {t_fixed / 20 * 1e3:9.2f} ms  (20 iterations, tol = 0)')

    dough = Dough(0.8, 0.3, 1.2)
    A_new, b_new = task_frames(dough, 1)
    A0, b0 = A_new[0], b_new[0]
    t_product = _per_call(lambda: model.product(A0, b0))
    t_product_nv = _per_call(lambda: model.product(A0, b0, validate=False))
    print(f'  Eq. 5 product               {_fmt_us(t_product)}  (frames validated; '
          f'{t_product_nv * 1e6:.1f} us with validate=False)   goal <= 25 us')

    # One reproduction step with moving frames: the frames change every step, so the
    # products are recomputed, then GMR at the step's time.
    rng = np.random.default_rng(1)
    moving = [task_frames(Dough(0.6 + 0.1 * rng.standard_normal(), 0.1 * rng.standard_normal(),
                                rng.uniform(-1.5, 1.5)), 1) for _ in range(64)]
    moving = [(a[0], v[0]) for a, v in moving]
    state = {'i': 0}

    def step() -> None:
        i = state['i'] = (state['i'] + 1) & 63
        a, v = moving[i]
        model.product(a, v).condition([0], 4.0)

    t_step = _per_call(step)
    print(f'  reproduction step (moving)  {_fmt_us(t_step)}  (product + GMR at one time)   goal <= 50 us')
    products = model.product(A0, b0)
    t_cond = _per_call(lambda: products.condition([0], 4.0))
    print(f'  GMR step (frames fixed)     {_fmt_us(t_cond)}  (products cached, footnote 4)')
    t_grid = np.linspace(0, 8, 200)
    products = model.product(A0, b0)
    products.condition([0], t_grid)
    t_gmr = _per_call(lambda: products.condition([0], t_grid))
    print(f'  GMR, T = 200                {_fmt_us(t_gmr)}   goal <= 150 us')
    t_rep = _per_call(lambda: model.reproduce(t_grid, A0, b0))
    print(f'  reproduce(), T = 200        {_fmt_us(t_rep)}  (validation + product + GMR)')

    print(f'\nEM scaling ({args.scaling_iters} iterations each, time init, chunked E-step)')
    print(f'  {"N":>9}  {"per iteration":>14}  {"per 1e4 points":>14}  {"peak EM memory":>15}  {"bytes/point":>11}')
    for n in sizes:
        n_demos = max(1, n // 1000)
        Xn, An, bn, ln = _demo_data(n_demos, n // n_demos, seed=2)
        tracemalloc.start()
        base, _ = tracemalloc.get_traced_memory()
        t0 = time.perf_counter()
        TPGMM(6, max_iter=args.scaling_iters, tol=0.0).fit(Xn, An, bn, lengths=ln)
        dt = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        per_iter = dt / (args.scaling_iters + 1)   # + the initialisation's M-step and E-step
        extra = peak - base
        print(f'  {len(Xn):>9d}  {per_iter * 1e3:11.1f} ms  {per_iter / len(Xn) * 1e4 * 1e3:11.2f} ms  '
              f'{extra / 2**20:12.1f} MB  {extra / len(Xn):11.0f}')
        del Xn, An, bn
    print('\n(inputs A (N, P, D, D) and b are not counted; a dense E-step would need '
          'N x K x P x D x D x 8 bytes = 1536 bytes/point just for the per-point products)')
    sys.stdout.flush()
    return 0


if __name__ == '__main__':
    sys.exit(main())
