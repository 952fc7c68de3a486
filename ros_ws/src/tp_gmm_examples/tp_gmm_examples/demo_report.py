"""Metrics and pictures of the demo pipeline (plain module: numpy, matplotlib, OpenCV; no rclpy).

A *run* is a measured tool path (times, positions in ``wam_base``) with the dough it was
meant for. The metrics are those of the paper's task:

* elongation score (:func:`tp_gmm_core.metrics.elongation_score`) of the measured path on the
  true dough;
* distance from the dough centre while rolling: horizontal distance of the tool point to the
  dough centre over the rolling phase (fractions 0.35 to 0.80 of the movement);
* RMSE against the demonstration recorded for the same dough pose, where one exists (both
  paths on the same time grid);
* the start and the commanded attractor (:func:`attractor_figures`): how far the first
  commanded attractor was from the robot's measured position (the start error, goal
  <= 1 cm), and the attractor's largest speed over 0.1 s of driver time (the reproducer
  bounds each step by ``max_attractor_speed`` on its own clock; its own figure, from its
  log, is ``node_attractor_speed_m_s``).
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core.metrics import elongation_score, on_dough_surface, rmse, surface_penetration
from tp_gmm_core.tasks import Dough

__all__ = ['Run', 'RunMetrics', 'attractor_figures', 'camera_view_figure', 'evaluate',
           'metrics_table', 'save_paths', 'top_view_figure', 'write_metrics']

ROLLING_WINDOW = (0.35, 0.80)
SPEED_WINDOW = 0.1
"""Seconds of driver time over which the attractor's speed is measured: the operator stamps a
command with the latest tool pose's time (2 ms steps), so shorter windows measure the
stamping more than the speed."""


@dataclass
class Run:
    """A measured path: ``t`` (T,) seconds from the start, ``x`` (T, 3) tool positions."""

    name: str
    kind: str  # 'demonstration', 'demonstrated', 'interpolation', 'extrapolation', 'moving'
    dough: Dough                  # the (final) true dough
    t: NDArray[np.float64]
    x: NDArray[np.float64]
    detected: Dough | None = None
    dough_before: Dough | None = None   # 'moving': where the dough was when the movement started
    moved_at: float | None = None  # 'moving': time of the move (s from the start)
    planned: NDArray[np.float64] | None = None   # (S, 3) the reproducer's planned path
    commands: NDArray[np.float64] | None = None  # (C, 4) [t, x, y, z] commanded attractors
    node_speed: float | None = None              # the reproducer's own largest step (m/s)
    notes: list[str] = field(default_factory=list)


@dataclass
class RunMetrics:
    """The figures of one run (:func:`evaluate`, see the module docstring). The path figures
    count from the move on for a dough moved during the movement; a figure that needs what
    the run lacks (a demonstration, a plan, commands, a detection) is None."""

    name: str
    """The run's name."""
    kind: str
    """The run's kind (see :class:`Run`)."""
    dough: dict[str, float]
    """The true (final) dough: ``x``, ``y`` (m, ``wam_base``) and ``yaw_deg``."""
    duration_s: float
    """Time from the first to the last measured sample (s)."""
    samples: int
    """Measured tool positions."""
    elongation_m: float
    """The paper's elongation score of the measured path on the dough (m)."""
    rolled_minor_m: float
    """Distance rolled along the dough's minor axis: the steps along it between consecutive
    samples on the dough's surface (m)."""
    rolled_major_m: float
    """Distance rolled along the dough's major axis, the same way (m)."""
    rolling_distance_to_centre_mean_m: float
    """Mean horizontal distance of the tool point to the dough centre while rolling (m)."""
    rolling_distance_to_centre_max_m: float
    """Largest horizontal distance of the tool point to the dough centre while rolling (m)."""
    max_penetration_m: float
    """Largest depth of the tool point over the dough below the rolling height, the dough's
    thickness plus the pin's radius (m)."""
    rmse_vs_demonstration_m: float | None = None
    """RMSE against the demonstration for the same dough, on one time grid (m)."""
    tracking_rmse_m: float | None = None
    """RMSE of the measured path against the reproducer's planned path, at the same phase (m);
    None for a moved dough."""
    detection_position_error_m: float | None = None
    """Horizontal distance of the detected dough to the true one, where it was when the
    movement started (m)."""
    detection_angle_error_deg: float | None = None
    """Yaw difference of the detected dough to that true one, folded into [0, 90] (deg)."""
    start_error_m: float | None = None
    """Distance from the measured tool position to the first commanded attractor (m)."""
    max_attractor_speed_m_s: float | None = None
    """The attractor's largest speed over ``SPEED_WINDOW`` s of driver time (m/s)."""
    node_attractor_speed_m_s: float | None = None
    """The reproducer's own largest attractor step, from its log (m/s)."""
    notes: list[str] = field(default_factory=list)
    """The run's notes."""


def _resample(t: NDArray[np.float64], x: NDArray[np.float64],
              grid: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.stack([np.interp(grid, t, x[:, i]) for i in range(x.shape[1])], axis=1)


def attractor_figures(t: NDArray[np.float64], x: NDArray[np.float64],
                      commands: NDArray[np.float64], *,
                      window: float = SPEED_WINDOW) -> tuple[float, float]:
    """Start error (m) and largest attractor speed (m/s) of a movement.

    Parameters
    ----------
    t, x : ndarray, shape (T,), (T, 3)
        The measured tool path.
    commands : ndarray, shape (C, 4)
        ``[t, x, y, z]`` of every commanded attractor, on the clock of ``t``.
    window : float
        Seconds over which the speed is measured.

    Returns
    -------
    start_error : float
        Distance from the robot's measured position when the first command came (its latest
        sample then) to the first commanded attractor.
    max_speed : float
        Largest distance the attractor moved over ``window`` seconds, divided by the time.
    """
    tc, xc = commands[:, 0], commands[:, 1:]
    before = max(int(np.searchsorted(t, tc[0], side='right')) - 1, 0)
    start_error = float(np.linalg.norm(xc[0] - x[before]))
    later = np.searchsorted(tc, tc + window)
    ok = later < len(tc)
    if not ok.any():
        return start_error, float('nan')
    i, j = np.nonzero(ok)[0], later[ok]
    speeds = np.linalg.norm(xc[j] - xc[i], axis=1) / (tc[j] - tc[i])
    return start_error, float(speeds.max())


def evaluate(run: Run, demonstration: Run | None = None) -> RunMetrics:
    """The metrics of one run (see the module docstring)."""
    t, x = np.asarray(run.t, float), np.asarray(run.x, float)
    if t.size < 2:
        raise ValueError(f'{run.name}: fewer than 2 measured samples')
    duration = float(t[-1] - t[0])
    select = t >= (run.moved_at if run.moved_at is not None else t[0])
    local = run.dough.to_local(x)
    steps = np.abs(np.diff(local, axis=0))
    on = on_dough_surface(x, run.dough) & select
    both = on[1:] & on[:-1]
    rolled_minor, rolled_major = float(steps[both, 0].sum()), float(steps[both, 1].sum())
    phase = (t - t[0]) / max(duration, 1e-9)
    rolling = (phase >= ROLLING_WINDOW[0]) & (phase <= ROLLING_WINDOW[1]) & select
    dist = np.linalg.norm(x[rolling, :2] - run.dough.position[:2],
                          axis=1) if rolling.any() else np.array([np.nan])
    metrics = RunMetrics(
        name=run.name, kind=run.kind,
        dough={'x': run.dough.x, 'y': run.dough.y, 'yaw_deg': math.degrees(run.dough.yaw)},
        duration_s=duration, samples=int(t.size),
        elongation_m=elongation_score(x[select], run.dough),
        rolled_minor_m=rolled_minor, rolled_major_m=rolled_major,
        rolling_distance_to_centre_mean_m=float(np.nanmean(dist)),
        rolling_distance_to_centre_max_m=float(np.nanmax(dist)),
        max_penetration_m=surface_penetration(x[select], run.dough),
        node_attractor_speed_m_s=run.node_speed, notes=list(run.notes))
    if demonstration is not None:
        end = min(t[-1] - t[0], demonstration.t[-1] - demonstration.t[0])
        grid = np.linspace(0.0, end, 200)
        metrics.rmse_vs_demonstration_m = rmse(_resample(t - t[0], x, grid),
                                               _resample(demonstration.t - demonstration.t[0],
                                                         demonstration.x, grid))
    if run.planned is not None and len(run.planned) >= 2 and run.moved_at is None:
        # The planned path spans the movement evenly: compare it with the measured path at the
        # same phase.
        grid = np.linspace(0.0, duration, len(run.planned))
        metrics.tracking_rmse_m = rmse(_resample(t - t[0], x, grid), run.planned)
    if run.commands is not None and len(run.commands) >= 2:
        metrics.start_error_m, metrics.max_attractor_speed_m_s = attractor_figures(
            t, x, np.asarray(run.commands, float))
    if run.detected is not None:
        d, g = run.detected, run.dough_before or run.dough
        metrics.detection_position_error_m = float(np.linalg.norm(d.position[:2] - g.position[:2]))
        diff = (d.yaw - g.yaw + math.pi / 2) % math.pi - math.pi / 2
        metrics.detection_angle_error_deg = abs(math.degrees(diff))
    return metrics


def _mm(value: float | None) -> str:
    return '' if value is None else f'{1000 * value:.1f}'


def metrics_table(metrics: Sequence[RunMetrics]) -> str:
    """The reproductions' figures as a Markdown table (printed by the demo, as in the README)."""
    rows = ['| situation | elongation score [m] | rolled along minor / major [m] | tracking '
            'error [m RMS] | start error [mm] | largest attractor speed, node / driver [m/s] | '
            'detection error |', '|---|---|---|---|---|---|---|']
    for m in metrics:
        track = '' if m.tracking_rmse_m is None else f'{m.tracking_rmse_m:.3f}'
        node = '' if m.node_attractor_speed_m_s is None else f'{m.node_attractor_speed_m_s:.3f}'
        driver = ('' if m.max_attractor_speed_m_s is None
                  else f'{m.max_attractor_speed_m_s:.2f}')
        speed = f'{node} / {driver}'
        detection = ('' if m.detection_position_error_m is None else
                     f'{_mm(m.detection_position_error_m)} mm, '
                     f'{m.detection_angle_error_deg:.1f} deg')
        rows.append(f'| {m.name} | {m.elongation_m:.3f} | {m.rolled_minor_m:.3f} / '
                    f'{m.rolled_major_m:.3f} | {track} | {_mm(m.start_error_m)} | {speed} | '
                    f'{detection} |')
    return '\n'.join(rows)


def write_metrics(path: str | Path, metrics: Sequence[RunMetrics], extra: dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = dict(extra)
    payload['runs'] = [asdict(m) for m in metrics]
    tmp = path.with_suffix(path.suffix + '.tmp')
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=False) + '\n')
    tmp.replace(path)
    return path


def _save(fig: Any, path: str | Path) -> Path:
    """Lay out, write (creating the folder) and close a figure; returns its path."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _plot_dough(ax: Any, dough: Dough, **kwargs: Any) -> None:
    from matplotlib.patches import Polygon
    ax.add_patch(Polygon(dough.outline(), closed=True, **kwargs))


def top_view_figure(path: str | Path, demonstrations: Sequence[Run], reproductions: Sequence[Run],
                    metrics: dict[str, RunMetrics]) -> Path:
    """Top view: the recorded demonstrations, then every reproduction on its dough."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    n = 1 + len(reproductions)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.8 * rows), squeeze=False)
    ax = axes[0][0]
    colours = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for i, demo in enumerate(demonstrations):
        c = colours[i % len(colours)]
        _plot_dough(ax, demo.dough, facecolor=c, alpha=0.12, edgecolor=c)
        ax.plot(demo.x[:, 0], demo.x[:, 1], color=c, lw=1.2, label=demo.name)
        ax.plot(demo.x[0, 0], demo.x[0, 1], 'o', color=c, ms=4)
    ax.set_title(f'{len(demonstrations)} demonstrations (simulated teacher)')
    ax.legend(fontsize=7, loc='best')
    train_xy = np.array([[d.dough.x, d.dough.y] for d in demonstrations]).reshape(-1, 2)
    for k, run in enumerate(reproductions, start=1):
        ax = axes[k // cols][k % cols]
        if run.dough_before is not None:
            _plot_dough(ax, run.dough_before, facecolor='none', edgecolor='0.5', ls='--',
                        label='dough before the move')
        _plot_dough(ax, run.dough, facecolor='#f0d9a8', edgecolor='#a08050', alpha=0.8,
                    label='dough')
        if run.commands is not None and len(run.commands):
            ax.plot(run.commands[:, 1], run.commands[:, 2], color='tab:blue', lw=0.8, ls='--',
                    label='commanded attractor')
        ax.plot(run.x[:, 0], run.x[:, 1], color='tab:red', lw=1.5, label='robot (measured)')
        ax.plot(run.x[0, 0], run.x[0, 1], 'o', color='tab:red', ms=4)
        if run.moved_at is not None:
            i = int(np.searchsorted(run.t - run.t[0], run.moved_at))
            i = min(i, len(run.x) - 1)
            ax.plot(run.x[i, 0], run.x[i, 1], 'kx', ms=8, label='dough moved here')
        if train_xy.size:
            ax.plot(train_xy[:, 0], train_xy[:, 1], 'k+', ms=9, label='demonstrated doughs')
        m = metrics.get(run.name)
        subtitle = f'\nelongation {m.elongation_m:.3f} m' if m else ''
        if m and m.rmse_vs_demonstration_m is not None:
            subtitle += f', RMSE vs demo {m.rmse_vs_demonstration_m:.3f} m'
        if m and m.start_error_m is not None:
            subtitle += f', start error {_mm(m.start_error_m)} mm'
        ax.set_title(f'{run.name} ({run.kind}, yaw {math.degrees(run.dough.yaw):.0f} '
                     f'deg){subtitle}', fontsize=10)
        ax.legend(fontsize=7, loc='best')
    for r in range(rows):
        for c in range(cols):
            a = axes[r][c]
            if r * cols + c >= n:
                a.axis('off')
                continue
            a.set_aspect('equal')
            a.set_xlim(0.25, 0.95)
            a.set_ylim(-0.5, 0.5)
            a.set_xlabel('x [m] (wam_base)')
            a.set_ylabel('y [m]')
            a.grid(alpha=0.3)
    fig.suptitle('Dough rolling in the simulator: demonstrations and reproductions (top view)')
    return _save(fig, path)


def camera_view_figure(path: str | Path, image: NDArray[np.uint8], camera: Any, detection: Any,
                       truth: Dough | None) -> Path:
    """The camera image with the detected ellipse, its axes and (dashed) the true outline."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 6.2))
    ax.imshow(image)
    if detection is not None:
        d = Dough(detection.position[0], detection.position[1], detection.yaw,
                  minor=detection.minor,
                  major=detection.major, thickness=detection.thickness)
        ring = np.c_[d.outline(200), np.full(200, d.thickness)]
        uv = camera.project(ring)
        ax.plot(uv[:, 0], uv[:, 1], color='lime', lw=1.5, label='detected ellipse')
        centre = camera.project(d.position[None])[0]
        for axis, colour, name, length in ((0, 'red', 'x: minor axis (rolling)', d.minor / 2),
                                           (1, 'deepskyblue', 'y: major axis', d.major / 2)):
            tip = camera.project((d.position + d.rotation[:, axis] * length)[None])[0]
            ax.annotate('', xy=tip, xytext=centre, arrowprops=dict(arrowstyle='->', color=colour,
                                                                   lw=2))
            ax.plot([], [], color=colour, label=name)
        ax.plot(*centre, '+', color='lime', ms=12)
    if truth is not None:
        ring = np.c_[truth.outline(200), np.full(200, truth.thickness)]
        uv = camera.project(ring)
        ax.plot(uv[:, 0], uv[:, 1], 'w--', lw=1, label='ground truth')
    title = 'camera view (from above; image top = +x of wam_base) with the detected dough frame'
    if detection is not None:
        title += (f'\ndetected: ({detection.position[0]:.3f}, {detection.position[1]:.3f}) m, '
                  f'yaw {math.degrees(detection.yaw):.1f} deg')
        if truth is not None:
            title += (
                f'; true: ({truth.x:.3f}, {truth.y:.3f}) m, yaw {math.degrees(truth.yaw):.1f} deg'
            )
    ax.set_title(title, fontsize=10)
    ax.legend(loc='lower right', fontsize=8)
    ax.set_xlabel('u [px]')
    ax.set_ylabel('v [px]')
    return _save(fig, path)


def save_paths(path: str | Path, runs: Sequence[Run]) -> Path:
    """Every measured path as plain arrays (``run<i>_t``, ``run<i>_x``, ``run<i>_planned``,
    ``run<i>_commands``) plus a JSON index."""
    arrays: dict[str, Any] = {}
    index = []
    for i, r in enumerate(runs):
        arrays[f'run{i}_t'] = np.asarray(r.t, float)
        arrays[f'run{i}_x'] = np.asarray(r.x, float)
        if r.planned is not None:
            arrays[f'run{i}_planned'] = np.asarray(r.planned, float)
        if r.commands is not None:
            arrays[f'run{i}_commands'] = np.asarray(r.commands, float)
        index.append({'name': r.name, 'kind': r.kind,
                      'dough': [r.dough.x, r.dough.y, r.dough.yaw]})
    arrays['index'] = np.frombuffer(json.dumps(index).encode(), dtype=np.uint8)
    path = Path(path)
    np.savez(path, **arrays)
    return path
