"""``benchmarks/bench_core.py``: the core library timed next to plain numpy (a benchmark, not
a test).

Every timing is printed next to a plain batched-numpy implementation of the same formula
(the ``_plain_*`` functions below: what one writes with ``np.linalg.inv``, ``solve`` and
``einsum(optimize=True)``) timed in the same run, and their ratio (< 1: the library is
faster). Small timings are CPU times of this process (``time.process_time``, best of
several repeats), so other jobs on a shared machine inflate them less than wall time.

1. K = 6, P = 2, D = 4 (the dough task): Eq. 5 product, one reproduction step with moving
   frames (product + GMR at one time, :class:`~tp_gmm_core.tpgmm.ReproductionStepper`), a
   GMR step with cached products, GMR over T = 200; the cost of one small numpy call.
2. EM for N = 800: one iteration with each E-step, EM to convergence.
3. EM scaling to N = 1e6: wall time per iteration and peak memory (tracemalloc).
4. The two E-steps compared on the benchmark's dough task and on Data02-like letters
   (:func:`letter_demos`): GMR-mean differences and RMSE against the demonstrations.

Goals (issue 11): product <= 20 us validated, moving-frame step <= 25 us, GMR step with
cached products <= 10 us, a per-frame EM iteration no slower than a product one, EM to
convergence for N = 800 <= 15 ms, EM linear in N with bounded memory. Printed, never asserted.
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
import timeit
import tracemalloc
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core._em_data import _PreparedData
from tp_gmm_core.gmm import logsumexp
from tp_gmm_core.tasks import (
    Dough,
    dataset_from_demos,
    demonstration_doughs,
    dough_rolling_demo,
    task_frames,
)
from tp_gmm_core.tpgmm import TPGMM

__all__ = ['compare_e_steps', 'letter_demos', 'main']

_LOG_2PI = float(np.log(2.0 * np.pi))
Dataset = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]


# ---------------------------------------------------------------------------------- data
def _dough_data(n_demos: int, points: int, seed: int) -> Dataset:
    """``n_demos`` dough-rolling demonstrations of ``points`` datapoints, doughs drawn at random
    (the data of the timings since issue 2, so that figures stay comparable)."""
    rng = np.random.default_rng(seed)
    doughs = [Dough(rng.uniform(0.5, 0.7), rng.uniform(-0.15, 0.15),
                    rng.uniform(-np.pi / 2, np.pi / 2))
              for _ in range(n_demos)]
    duration = 8.0
    demos = [dough_rolling_demo(d, rng=rng, duration=duration, rate=(points - 1) / duration)
             for d in doughs]
    return dataset_from_demos(demos)


def letter_demos(n_demos: int = 4, n_points: int = 200, *, seed: int = 0,
                 scale: float = float(np.sqrt(0.1)), rotation: float = 1.0, offset: float = 0.4,
                 noise: float = 0.003) -> Dataset:
    """Synthetic data in the manner of pbdlib's Data02 (its TP-GMM demos), made up here.

    2-D letter-like strokes from a start frame to an end frame, ``n_demos`` demonstrations
    of ``n_points`` datapoints at times 0.1, 0.2, ..., each frame a scaled rotation
    ``A = blkdiag(1, s R)`` with ``s ~ scale`` (``det = s^2 ~ 0.1``). The stroke is a hook
    drawn in the start frame blended, over time, into a curl drawn in the end frame; the
    frames' angles vary by +-``rotation`` rad and their centres by +-``offset``, which
    makes the paths 1.7 to 2.9 long. Returns ``X`` (N, 3), ``A`` (N, 2, 3, 3),
    ``b`` (N, 2, 3), lengths.
    """
    rng = np.random.default_rng(seed)
    tau = np.linspace(0.0, 1.0, n_points)
    hook = np.stack([1.6 * tau, 1.2 * np.sin(np.pi * tau) + 0.3 * np.sin(3 * np.pi * tau)], -1)
    curl = np.stack([-1.6 * (1 - tau) + 0.4 * np.sin(2 * np.pi * tau),
                     -0.9 * np.sin(np.pi * (1 - tau)) ** 2], -1)
    blend = 1.0 / (1.0 + np.exp(-10.0 * (tau - 0.5)))[:, None]
    t = 0.1 * np.arange(1, n_points + 1)
    X, A, b = [], [], []
    for _ in range(n_demos):
        frames = []
        for centre, angle in (((-0.8, -0.6), 0.3), ((0.4, 0.5), -1.2)):
            a = angle + rng.uniform(-rotation, rotation)
            s = scale * rng.uniform(0.9, 1.1)
            Aj, bj = np.eye(3), np.zeros(3)
            Aj[1:, 1:] = s * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
            bj[1:] = np.asarray(centre) + rng.uniform(-offset, offset, 2)
            frames.append((Aj, bj))
        start = hook @ frames[0][0][1:, 1:].T + frames[0][1][1:]
        end = curl @ frames[1][0][1:, 1:].T + frames[1][1][1:]
        x = (1 - blend) * start + blend * end + noise * rng.standard_normal((n_points, 2))
        X.append(np.c_[t, x])
        A.append(np.broadcast_to(np.stack([f[0] for f in frames]), (n_points, 2, 3, 3)))
        b.append(np.broadcast_to(np.stack([f[1] for f in frames]), (n_points, 2, 3)))
    return (np.concatenate(X), np.concatenate(A), np.concatenate(b),
            np.full(n_demos, n_points, dtype=np.int64))


# ------------------------------------------------------------------- plain implementations
def _plain_product(priors, means, covs, A, b):
    """Eq. 5 as written: ``Sigma = (sum_j (A Z A^T)^-1)^-1``,
    ``mu = Sigma sum_j (A Z A^T)^-1 (A Z^mu + b)``."""
    prec = np.linalg.inv(A @ covs @ np.swapaxes(A, -1, -2))                  # (K, P, D, D)
    cov = np.linalg.inv(prec.sum(axis=1))
    eta = np.einsum('kpde,kpe->kd', prec, np.einsum('pde,kpe->kpd', A, means) + b, optimize=True)
    return np.einsum('kde,ke->kd', cov, eta, optimize=True), cov


def _plain_gmr(priors, mu, cov, t):
    """Eq. 3 at times ``t`` (T,) for one mixture (time in dimension 0)."""
    t = np.atleast_1d(t)
    var = cov[:, 0, 0]
    diff = t[:, None] - mu[:, 0]                                             # (T, K)
    log_h = np.log(priors) - 0.5 * (diff ** 2 / var + np.log(2 * np.pi * var))
    h = np.exp(log_h - logsumexp(log_h, axis=1)[:, None])
    gain = cov[:, 1:, 0] / var[:, None]
    cond_mean = mu[None, :, 1:] + diff[..., None] * gain                    # (T, K, D-1)
    cond_cov = cov[:, 1:, 1:] - np.einsum('ko,kp->kop', cov[:, 1:, 0], gain)
    return np.einsum('tk,tko->to', h, cond_mean), np.einsum('tk,kop->top', h ** 2, cond_cov)


def _plain_em_iteration(local, X, A_demo, b_demo, lengths, params, e_step, reg):
    """One EM iteration (E-step, M-step) written plainly on all datapoints at once."""
    priors, means, covs = params
    n, p, d = local.shape
    if e_step == 'per_frame':
        diff = local[:, None] - means[None]                                  # (N, K, P, D)
        maha = np.einsum('nkpd,kpde,nkpe->nkp', diff, np.linalg.inv(covs), diff, optimize=True)
        log_det = np.linalg.slogdet(covs)[1]
        log_prob = np.log(priors) - 0.5 * (maha + log_det + d * _LOG_2PI).sum(-1)
    else:
        pieces = [_plain_product(priors, means, covs, Aj, bj) for Aj, bj in zip(A_demo, b_demo)]
        mu = np.repeat(np.stack([m for m, _ in pieces]), lengths, axis=0)    # (N, K, D)
        cov = np.repeat(np.stack([c for _, c in pieces]), lengths, axis=0)
        diff = X[:, None] - mu
        maha = np.einsum('nkd,nkd->nk', diff, np.linalg.solve(cov, diff[..., None])[..., 0])
        log_prob = np.log(priors) - 0.5 * (maha + np.linalg.slogdet(cov)[1] + d * _LOG_2PI)
    resp = np.exp(log_prob - logsumexp(log_prob, axis=1)[:, None])
    nk = resp.sum(axis=0)
    new_means = np.einsum('nk,npd->kpd', resp, local, optimize=True) / nk[:, None, None]
    diff = local[:, None] - new_means[None]
    new_covs = np.einsum('nk,nkpd,nkpe->kpde', resp, diff, diff, optimize=True)
    return nk / n, new_means, new_covs / nk[:, None, None, None] + reg * np.eye(d)


# ------------------------------------------------------------------------------- timing
_QUICK = {'on': False}   # --quick: one short repeat per figure (checks the output, not the speed)


def _per_call(fn: Callable[[], object], min_time: float = 0.2, repeat: int = 5) -> float:
    """Best-of-``repeat`` CPU seconds per call of ``fn`` (each repeat lasts ~``min_time``)."""
    if _QUICK['on']:
        min_time, repeat = 0.002, 1
    number = 1
    while True:
        t = timeit.timeit(fn, number=number, timer=time.process_time)
        if t >= min_time / 4 or number >= 1 << 20:
            break
        number *= 4
    number = max(1, int(number * (min_time / max(t, 1e-9))))
    return min(timeit.repeat(fn, number=number, repeat=repeat, timer=time.process_time)) / number


def _row(name: str, ours: float, plain: float | None, note: str = '', unit: str = 'us') -> None:
    scale = 1e6 if unit == 'us' else 1e3
    ratio = f'{plain * scale:9.1f} {unit}  {ours / plain:5.2f}' if plain else f'{"":12}{"":7}'
    print(f'  {name:<38}{ours * scale:9.1f} {unit} {ratio}  {note}')


def _header(title: str) -> None:
    print(f'\n{title}')
    print(f'  {"":<38}{"ours":>12} {"plain":>12} {"ratio":>6}')


def _bench_reproduction(model: TPGMM) -> None:
    _header('Reproduction (K = 6, P = 2, D = 4; CPU time per call, best of 5)')
    p_args = (model.priors_, model.means_, model.covariances_)
    A0, b0 = (a[0] for a in task_frames(Dough(0.8, 0.3, 1.2), 1))
    plain = _per_call(lambda: _plain_product(*p_args, A0, b0))
    _row('Eq. 5 product, validated', _per_call(lambda: model.product(A0, b0)), plain,
         'goal <= 20 us')
    _row('Eq. 5 product, validate=False',
         _per_call(lambda: model.product(A0, b0, validate=False)), plain)
    rng = np.random.default_rng(1)
    doughs = [Dough(0.6 + 0.1 * rng.standard_normal(), 0.1 * rng.standard_normal(),
                    rng.uniform(-1.5, 1.5)) for _ in range(64)]
    moving = [tuple(a[0] for a in task_frames(dough, 1)) for dough in doughs]
    state = {'i': 0}

    def frames() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        i = state['i'] = (state['i'] + 1) & 63
        return moving[i]

    def plain_step() -> None:
        a, v = frames()
        _plain_gmr(model.priors_, *_plain_product(*p_args, a, v), 4.0)

    plain = _per_call(plain_step)
    stepper, fast = model.stepper(), model.stepper(validate=False)
    _row('moving-frame step: stepper(t, A, b)', _per_call(lambda: stepper(4.0, *frames())), plain,
         'goal <= 25 us; product + GMR at one time')
    _row('  the same, validate=False', _per_call(lambda: fast(4.0, *frames())), plain)
    _row('  product(A, b).condition([0], t)',
         _per_call(lambda: model.product(*frames()).condition([0], 4.0)), plain)
    products = model.product(A0, b0)
    mu, cov = products.means, products.covariances
    plain = _per_call(lambda: _plain_gmr(model.priors_, mu, cov, 4.0))
    _row('GMR step, cached products: stepper(t)', _per_call(lambda: stepper(4.0)), plain,
         'goal <= 10 us')
    _row('  products.condition([0], t)', _per_call(lambda: products.condition([0], 4.0)), plain)
    t_grid = np.linspace(0, 8, 200)
    _row('GMR, T = 200', _per_call(lambda: products.condition([0], t_grid)),
         _per_call(lambda: _plain_gmr(model.priors_, mu, cov, t_grid)))
    x, y = np.ones(6), np.empty(6)
    call = _per_call(lambda: np.multiply(x, x, out=y))
    print(f'  one numpy call on 6 numbers (np.multiply(x, x, out=y)): {call * 1e6:.2f} us. The '
          'products are the one Euclidean Eq. 5 kernel\n  (tp_gmm_core.products: whitened '
          'residuals relative to a centre, a Cholesky factor of the precision), public numpy.')


def _bench_em(X, A, b, lengths) -> None:
    _header(f'EM, N = {len(X)} ({len(lengths)} demonstrations; CPU time)')
    data = _PreparedData(*TPGMM._check_fit_inputs(X, A, b, lengths, 6)[:3], 8192)
    params = TPGMM(6)._initialise(data, None)
    starts = np.r_[0, np.cumsum(lengths)[:-1]]
    local = data.local
    per_iter, plain_iter = {}, {}
    for e_step in ('product', 'per_frame'):
        model = TPGMM(6, e_step=e_step)

        def iteration(model: TPGMM = model) -> None:
            _, resp = model._e_step(data, params)
            model._m_step(data, resp.T, 1)

        plain_iter[e_step] = _per_call(lambda e_step=e_step, model=model: _plain_em_iteration(
            local, X, A[starts], b[starts], lengths, params, e_step, model.reg_covar))
        per_iter[e_step] = _per_call(iteration)
        goal = 'goal: no slower than a product iteration' if e_step == 'per_frame' else ''
        _row(f'one EM iteration, e_step={e_step}', per_iter[e_step], plain_iter[e_step], goal,
             unit='ms')
    for e_step in ('product', 'per_frame'):
        fitted = TPGMM(6, e_step=e_step).fit(X, A, b, lengths=lengths)
        whole = _per_call(lambda e_step=e_step: TPGMM(6, e_step=e_step).fit(
            X, A, b, lengths=lengths), 0.5, 3)
        plain = plain_iter[e_step] * (fitted.n_iter_ + 1)
        _row(f'EM to convergence, e_step={e_step}', whole, plain,
             f'{fitted.n_iter_} iterations (plain: as many plain ones)'
             + ('; goal <= 15 ms' if e_step == 'product' else ''), unit='ms')


def _bench_scaling(sizes: Sequence[int], iters: int) -> None:
    print(f'\nEM scaling ({iters} iterations each, time init, chunked E-step, wall time)')
    print(f'  {"N":>9}  {"e_step":>9}  {"per iteration":>14}  {"per 1e4 points":>14}  '
          f'{"peak fit memory":>15}  {"bytes/point":>11}  {"of which input checks":>21}')
    for n in sizes:
        n_demos = max(1, n // 1000)
        Xn, An, bn, ln = _dough_data(n_demos, n // n_demos, seed=2)
        tracemalloc.start()
        base, _ = tracemalloc.get_traced_memory()
        TPGMM._check_fit_inputs(Xn, An, bn, ln, 6)
        checks = tracemalloc.get_traced_memory()[1] - base
        tracemalloc.stop()
        for e_step in ('product', 'per_frame'):
            tracemalloc.start()
            base, _ = tracemalloc.get_traced_memory()
            t0 = time.perf_counter()
            TPGMM(6, max_iter=iters, tol=0.0, e_step=e_step).fit(Xn, An, bn, lengths=ln)
            dt = time.perf_counter() - t0
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            per_iter = dt / (iters + 1)   # + the initialisation's M-step and E-step
            extra = peak - base
            print(f'  {len(Xn):>9d}  {e_step:>9}  {per_iter * 1e3:11.1f} ms  '
                  f'{per_iter / len(Xn) * 1e4 * 1e3:11.2f} ms  {extra / 2**20:12.1f} MB  '
                  f'{extra / len(Xn):11.0f}  {checks / len(Xn):15.0f} B/pt')
        del Xn, An, bn
    print('  (the inputs A (N, P, D, D) and b are not counted; "input checks" is the peak of\n'
          '   TaskParameterizedModel._check_fit_inputs alone. A dense E-step would need\n'
          '   N x K x P x D x D x 8 = 1536 bytes/point for the products.)')


def compare_e_steps(X, A, b, lengths, n_components: int, reg_covar: float) -> dict[str, object]:
    """Fit with both E-steps; GMR means of each model for every demonstration's frames.

    Returns the fits' iterations and objectives, the largest distance between the two
    models' GMR means per demonstration (``mean_difference``), each demonstration's path
    length, and each model's RMSE against the demonstrations (positions, all datapoints).
    """
    models = {e: TPGMM(n_components, e_step=e, reg_covar=reg_covar).fit(X, A, b, lengths=lengths)
              for e in ('product', 'per_frame')}
    bounds = np.r_[0, np.cumsum(lengths)]
    differences, paths, errors = [], [], {e: [] for e in models}
    for start, stop in zip(bounds[:-1], bounds[1:]):
        t, demo = X[start:stop, 0], X[start:stop, 1:]
        means = {e: m.product(A[start], b[start]).condition([0], t)[0] for e, m in models.items()}
        differences.append(np.linalg.norm(means['product'] - means['per_frame'], axis=1).max())
        paths.append(np.linalg.norm(np.diff(demo, axis=0), axis=1).sum())
        for e in models:
            errors[e].append(np.sum((means[e] - demo) ** 2, axis=1))
    return {'models': models, 'mean_difference': np.array(differences),
            'path_length': np.array(paths),
            'rmse': {e: float(np.sqrt(np.mean(np.concatenate(v)))) for e, v in errors.items()}}


def _bench_e_steps(seeds: int) -> None:
    print(f'\nThe two E-steps compared (seeds 0 to {seeds - 1}; GMR means for each '
          "demonstration's frames;\n  difference: the largest distance between the two models' "
          'means over a demonstration, range over the 4)')
    print(f'  {"data":<54}{"difference":>14}{"path length":>16}{"RMSE product":>14}'
          f'{"per_frame":>11}')
    cases = [('dough task (bench-paper), K = 6, reg 1e-6', 6, 1e-6, _dough_data_paper),
             ('Data02-like letters, K = 3, reg 1e-4', 3, 1e-4, lambda s: letter_demos(seed=s))]
    for name, k, reg, make in cases:
        for seed in range(seeds):
            r = compare_e_steps(*make(seed), k, reg)
            d, p = r['mean_difference'], r['path_length']
            print(f'  {name + f" (seed {seed})":<54}{d.min():>5.3f} to {d.max():.3f}'
                  f'{p.min():>8.2f} to {p.max():.2f}{r["rmse"]["product"]:>14.4f}'
                  f'{r["rmse"]["per_frame"]:>11.4f}')


def _dough_data_paper(seed: int) -> Dataset:
    """The demonstrations of ``make bench-paper``: 4 doughs, 8 s at 50 Hz each."""
    rng = np.random.default_rng(seed)
    demos = [dough_rolling_demo(d, rng=rng) for d in demonstration_doughs(rng, 4)]
    return dataset_from_demos(demos)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='bench_core.py',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--sizes', default='1e4,1e5,1e6',
                        help='datapoint counts for the EM scaling run (default 1e4,1e5,1e6)')
    parser.add_argument('--scaling-iters', type=int, default=3,
                        help='EM iterations timed per size in the scaling run (default 3)')
    parser.add_argument('--seeds', type=int, default=5,
                        help='seeds of the E-step comparison (default 5; 0 skips it)')
    parser.add_argument('--quick', action='store_true',
                        help='time each figure once, briefly (to check the output, not the speed)')
    args = parser.parse_args(argv)
    _QUICK['on'] = args.quick
    sizes = [int(float(s)) for s in args.sizes.split(',') if s]

    print(f'tp_gmm_core benchmark  (Python {platform.python_version()}, numpy {np.__version__}, '
          f'{platform.machine()})')
    X, A, b, lengths = _dough_data(4, 200, seed=0)
    _bench_reproduction(TPGMM(6).fit(X, A, b, lengths=lengths))
    _bench_em(X, A, b, lengths)
    if sizes:
        _bench_scaling(sizes, args.scaling_iters)
    if args.seeds > 0:
        _bench_e_steps(args.seeds)
    sys.stdout.flush()
    return 0


if __name__ == '__main__':
    sys.exit(main())
