"""``tp-gmm``: fit, inspect and reproduce task-parameterized models from the command line.

Examples
--------
Fit a TP-GMM with K = 6 on datapoints and frames stored in an ``.npz``::

    tp-gmm fit demos.npz -o model.npz -k 6

``demos.npz`` holds ``X`` (N, D) with time in column 0, ``A`` (N, P, D, D) or (P, D, D),
``b`` (N, P, D) or (P, D), and optionally ``lengths`` (M,) and ``dim_names`` (D,) strings.

Reproduce for new frames (``frames.npz``: ``A`` (P, D, D) or (T, P, D, D), ``b``, and
optionally ``t`` (T,))::

    tp-gmm reproduce model.npz frames.npz -o reproduction.npz --steps 200

Choose K by leave-one-demonstration-out cross-validation (or ``--criterion bic``)::

    tp-gmm fit demos.npz -o model.npz --select 2..20

Progress (EM iterations, log-likelihood) goes to stderr; results to files or stdout.
"""
from __future__ import annotations

import argparse
import json
import sys
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .retrieval import METHODS, RobotState
from .selection import (
    CRITERIA,
    CV_RULES,
    DEFAULT_CRITERION,
    DEFAULT_CV_FOLDS,
    DEFAULT_CV_RULE,
    n_folds,
)
from .start import DEFAULT_START_DURATION

__all__ = ['main']


def _load_arrays(path: str, required: Sequence[str]) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except FileNotFoundError:
        raise ValueError(f'{path}: no such file') from None
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f'{path}: not a readable .npz of plain arrays ({exc})') from None
    missing = [name for name in required if name not in arrays]
    if missing:
        raise ValueError(f'{path}: missing array(s) {missing}; it holds {sorted(arrays)}')
    return arrays


def _parse_candidates(text: str) -> list[int]:
    try:
        if '..' in text:
            lo, hi = text.split('..')
            return list(range(int(lo), int(hi) + 1))
        return [int(v) for v in text.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected "2..10" or "2,4,6", got {text!r}') from None


def _parse_folds(text: str) -> int | str:
    """``'auto'`` or a number of folds (0: leave-one-out), checked as select_n_components
    does."""
    try:
        folds = text if text == 'auto' else int(text)
        n_folds(folds, 2)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected auto, 0 or an integer >= 2, got {text!r}") \
            from None
    return folds


def _parse_vector(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError('expected comma-separated numbers, '
                                         f'got {text!r}') from None


def _cmd_fit(args: argparse.Namespace) -> int:
    from .model_io import load_model
    from .selection import select_n_components
    from .tpgmm import TPGMM

    data = _load_arrays(args.data, ['X', 'A', 'b'])
    lengths = data.get('lengths')
    names = [str(n) for n in data['dim_names']] if 'dim_names' in data else None
    options = dict(reg_covar=args.reg_covar, max_iter=args.max_iter, tol=args.tol, init=args.init,
                   n_init=args.n_init, random_state=args.seed, e_step=args.e_step)

    def progress(it: int, ll: float) -> None:
        print(f'iteration {it:3d}  mean log-likelihood {ll:.6f}', file=sys.stderr)

    if args.bic is not None:          # --bic KS: the older spelling of --select KS --criterion bic
        args.select, args.criterion = args.bic, 'bic'
    training: dict = {'source': str(Path(args.data).resolve())}
    if args.select is not None:
        print(f'selecting K by {args.criterion} over {args.select}', file=sys.stderr)
        model, scores = select_n_components(data['X'], data['A'], data['b'], lengths=lengths,
                                            candidates=args.select, criterion=args.criterion,
                                            cv_rule=args.cv_rule, cv_folds=args.cv_folds,
                                            n_jobs=args.n_jobs,
                                            retrieval=args.retrieval, **options)
        label = 'BIC' if args.criterion == 'bic' else 'CV RMSE'
        for k, v in scores.items():
            print(f'  K={k:3d}  {label}={v:.6g}', file=sys.stderr)
        print(f'chose K={model.n_components}: {model.selection_.rule}', file=sys.stderr)
        if names is not None:
            model.dim_names_ = model._check_dim_names(names, model.n_features_in_)
    else:
        model = TPGMM(args.n_components, **options)
        model.fit(data['X'], data['A'], data['b'], lengths=lengths, dim_names=names,
                  callback=progress)
    path = model.save(args.output, training=training)
    load_model(path)  # what was written must load
    print(f'K={model.n_components} converged={model.converged_} iterations={model.n_iter_} '
          f'log-likelihood={model.lower_bound_:.6f} -> {path}', file=sys.stderr)
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .model_io import load_model

    model = load_model(args.model)
    frames = _load_arrays(args.frames, ['A', 'b'])
    A, b = frames['A'], frames['b']
    if 't' in frames:
        t = np.asarray(frames['t'], dtype=float)
    else:
        if A.ndim == 4:
            steps = A.shape[0]
        else:
            steps = args.steps
        t_end = args.t_end if args.t_end is not None else _default_duration(model)
        t = np.linspace(args.t_start, t_end, steps)
    options = {}
    method = args.retrieval or next(m for m in model.retrievals if m != 'lqt')
    if method != 'lqt':
        options['start_duration'] = args.start_duration
    start = None if args.start is None else RobotState(args.start)
    traj = model.retriever(method, **options).path(t, A, b, start=start)
    means, covs = traj.means, traj.covariances
    if args.output:
        out = Path(args.output)
        if out.suffix == '.csv':
            header = ','.join([model.dim_names_[0]] + list(model.dim_names_[1:]))
            np.savetxt(out, np.c_[t, means], delimiter=',', header=header, comments='')
        else:
            np.savez(out, t=t, means=means, covariances=covs)
        print(f'{len(t)} steps -> {out}', file=sys.stderr)
    else:
        np.savetxt(sys.stdout, np.c_[t, means], delimiter=',', fmt='%.6f')
    return 0


def _default_duration(model) -> float:
    means = getattr(model, 'means_', None)
    if means is not None and np.ndim(means) == 3:
        # The time span covered by the components (time is not modulated by the frames).
        t = means[:, 0, 0]
        sd = np.sqrt(model.covariances_[:, 0, 0, 0])
        return float(np.max(t + sd))
    return 1.0


def _cmd_info(args: argparse.Namespace) -> int:
    from .model_io import read_header
    header = read_header(args.model)
    if args.json:
        print(json.dumps(header, indent=2, sort_keys=True))
    else:
        print('\n'.join(_info_lines(args.model, header)))
    return 0


def _info_lines(path: str, header: dict) -> list[str]:
    """A readable summary of a model header, with both TP-GMM objectives in the same units."""
    fit, params = header.get('fit', {}), header.get('params', {})
    kept = f" (kept iteration {fit['best_iteration']})" if 'best_iteration' in fit else ''
    lines = [f"{path}: {header['model_type']}, K = {header['n_components']}, "
             f"P = {header['n_frames']} frames, D = {header['n_dims']} "
             f"({', '.join(header['dim_names'])}), written {header.get('created', '?')}",
             'options: ' + ', '.join(f'{k}={v}' for k, v in sorted(params.items())),
             f"fit: converged={fit.get('converged')} after {fit.get('n_iter')} iterations{kept}, "
             f"{fit.get('n_demonstrations')} demonstrations, {fit.get('n_samples')} datapoints"]
    if header['model_type'] != 'TPGMM':
        extra = {k: v for k, v in fit.items() if k not in ('converged', 'n_iter')}
        return lines + [f'fit values: {json.dumps(extra, sort_keys=True)}']

    def nats(key: str) -> str:
        value = fit.get(key)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return 'not stored (a model file of an older version)'
        return f'{round(value, 6) + 0.0:.6f}'

    e_step = params.get('e_step', 'product')
    return lines + [
        f"objective EM maximised (e_step={e_step}): {nats('lower_bound')} nats per datapoint",
        f"  = {fit.get('objective', 'not stored')}",
        'training data, mean log-likelihood per datapoint (nats; densities of xi in the '
        "data's coordinates):",
        '  product mixture (Eq. 5, what reproduction uses, score): '
        + nats('log_likelihood_product'),
        '  per-frame model, prod_j N(xi | A_j Z^mu + b_j, ...):     '
        + nats('log_likelihood_per_frame'),
        '    (a product of P densities of xi, without the reg_covar noise factor; for the '
        "frames'",
        "    local coordinates, pbdlib's convention, add mean sum_j log|det A_j| = "
        f"{nats('log_det_frames')})"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='tp-gmm', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)

    fit = sub.add_parser('fit', help='fit a TP-GMM on X, A, b (and lengths) from an .npz')
    fit.add_argument('data',
                     help='.npz with X (N, D), A (N, P, D, D), b (N, P, D), optional lengths')
    fit.add_argument('-o', '--output', required=True, help='model file to write (.npz)')
    group = fit.add_mutually_exclusive_group()
    group.add_argument('-k', '--n-components', type=int, default=6,
                       help='number of components (default 6)')
    group.add_argument('--select', type=_parse_candidates, metavar='KS',
                       help='select K among candidates, e.g. 2..20 or 4,6,8 (see --criterion)')
    group.add_argument('--bic', type=_parse_candidates, metavar='KS',
                       help='same as --select KS --criterion bic')
    fit.add_argument('--criterion', choices=list(CRITERIA), default=DEFAULT_CRITERION,
                     help='how --select chooses K: leave-one-demonstration-out cross-validation '
                          f'(cv) or BIC (default {DEFAULT_CRITERION})')
    fit.add_argument('--cv-rule', choices=list(CV_RULES), default=DEFAULT_CV_RULE,
                     help='which K cross-validation keeps: the lowest mean score (best) or the '
                          'smallest within one standard error of it (one-se; default '
                          f'{DEFAULT_CV_RULE})')
    fit.add_argument('--cv-folds', type=_parse_folds, default=DEFAULT_CV_FOLDS, metavar='K',
                     help='folds of the cross-validation: 0 leave-one-demonstration-out, k >= 2 '
                          'k folds of consecutive demonstrations, auto (default: leave-one-out '
                          'up to 10 demonstrations, 5 folds above)')
    fit.add_argument('--n-jobs', type=int, default=1,
                     help='fits of --select run at once (joblib processes; -1: every core; '
                          'default 1); the choice does not depend on it')
    fit.add_argument('--retrieval', '--order', choices=list(METHODS), default=None,
                     help="retrieval the cross-validation reproduces with (default: the model's "
                          'served one, lqt)')
    fit.add_argument('--init', choices=['time', 'kmeans'], default='time',
                     help='initialisation (default time)')
    fit.add_argument('--e-step', choices=['product', 'per_frame'], default='product',
                     help="E-step variant (default: the paper's 'product')")
    fit.add_argument('--reg-covar', type=float, default=1e-6,
                     help='diagonal regularisation (default 1e-6)')
    fit.add_argument('--max-iter', type=int, default=200,
                     help='maximum EM iterations (default 200)')
    fit.add_argument('--tol', type=float, default=1e-4,
                     help='convergence tolerance (default 1e-4)')
    fit.add_argument('--n-init', type=int, default=1, help='restarts for init=kmeans (default 1)')
    fit.add_argument('--seed', type=int, default=None, help='random seed for init=kmeans')
    fit.set_defaults(func=_cmd_fit)

    rep = sub.add_parser('reproduce', help='GMR of the movement for new frames')
    rep.add_argument('model', help='model file (.npz)')
    rep.add_argument('frames', help='.npz with A (P, D, D) or (T, P, D, D), b, optional t (T,)')
    rep.add_argument('-o', '--output',
                     help='output .npz (t, means, covariances) or .csv; default: CSV to stdout')
    rep.add_argument('--steps', type=int, default=200,
                     help='number of steps when t is not given (default 200)')
    rep.add_argument('--t-start', type=float, default=0.0, help='first time step (default 0)')
    rep.add_argument('--t-end', type=float, default=None,
                     help='last time step (default: end of the model)')
    rep.add_argument('--retrieval', '--order', choices=list(METHODS), default=None,
                     help="retrieval: the model's GMR (default: product-gmr for TP-GMM, Eq. 5 "
                          'products then GMR), gmr-product (GMR in each frame, then the '
                          'product), lqt (optimal control) or model (a baseline\'s own)')
    rep.add_argument('--start', type=_parse_vector, metavar='X,Y,Z',
                     help='start the movement here (e.g. the robot position); '
                          'the offset is blended out (lqt: the start state)')
    rep.add_argument('--start-duration', type=float, default=DEFAULT_START_DURATION,
                     help=f'seconds of the start blend (default {DEFAULT_START_DURATION})')
    rep.set_defaults(func=_cmd_reproduce)

    info = sub.add_parser('info', help='summarise a model file: options, fit, both objectives')
    info.add_argument('model', help='model file (.npz)')
    info.add_argument('--json', action='store_true', help='print the whole JSON header instead')
    info.set_defaults(func=_cmd_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as exc:
        print(f'tp-gmm {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
