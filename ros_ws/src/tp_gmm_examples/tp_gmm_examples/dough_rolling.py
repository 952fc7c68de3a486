"""Learn the dough-rolling skill from 4 synthetic demonstrations and reproduce it for new doughs.

Run with ``python -m tp_gmm_examples.dough_rolling [--out results/core_example.png]``.
No ROS needed: this is the core library on its own.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from tp_gmm_core import TPGMM
from tp_gmm_core.tasks import Dough, dataset_from_demos, dough_rolling_demo, task_frames


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default='results/core_example.png',
                        help='top-view figure to write')
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    train = [Dough(0.55, -0.12, 0.3), Dough(0.65, 0.10, -0.5), Dough(0.50, 0.15, 1.0),
             Dough(0.70, -0.05, 0.0)]
    demos = [dough_rolling_demo(d, rng=rng) for d in train]
    X, A, b, lengths = dataset_from_demos(demos)
    model = TPGMM(6).fit(X, A, b, lengths=lengths)
    print(f'trained TP-GMM: K=6, {len(demos)} demonstrations, {len(X)} datapoints, '
          f'{model.n_iter_} EM iterations, mean log-likelihood {model.lower_bound_:.3f}')
    new = [Dough(0.45, -0.30, 1.3), Dough(0.85, 0.30, -1.2), Dough(0.60, 0.0, 0.7)]
    t = demos[0].t
    results = []
    for dough in new:
        A_new, b_new = task_frames(dough, 1)
        means, _ = model.reproduce(t, A_new[0], b_new[0])
        local = dough.to_local(means)
        on_dough = dough.contains_xy(means) & (np.abs(local[:, 2] - 0.03) < 0.02)
        steps = np.abs(np.diff(local, axis=0))
        both = on_dough[1:] & on_dough[:-1]
        score = float(steps[both, 0].sum() - steps[both, 1].sum())
        results.append((dough, means))
        print(f'  dough at ({dough.x:.2f}, {dough.y:.2f}) m, yaw {np.degrees(dough.yaw):6.1f} '
              f'deg: {on_dough.sum():3d} steps on the dough, rolled {steps[both, 0].sum():.3f} m '
              f'along the minor axis, {steps[both, 1].sum():.3f} m along the major axis '
              f'(elongation {score:.3f} m)')
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover
        return 0
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.5))
    for demo in demos:
        axes[0].plot(demo.x[:, 0], demo.x[:, 1], lw=1)
        o = demo.dough.outline()
        axes[0].plot(o[:, 0], o[:, 1], 'k--', lw=0.8)
    axes[0].set_title('4 demonstrations')
    for dough, means in results:
        axes[1].plot(means[:, 0], means[:, 1], lw=1.5)
        o = dough.outline()
        axes[1].plot(o[:, 0], o[:, 1], 'k--', lw=0.8)
    axes[1].plot([d.x for d in train], [d.y for d in train], 'k+', ms=10, label='training doughs')
    axes[1].set_title('TP-GMM reproductions for new doughs')
    axes[1].legend(loc='upper left')
    for ax in axes:
        ax.set_aspect('equal')
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        ax.grid(alpha=0.3)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f'top view -> {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
