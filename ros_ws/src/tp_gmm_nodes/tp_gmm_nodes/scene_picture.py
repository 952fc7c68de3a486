"""A screenshot-like picture of a recorded scene, drawn with matplotlib from its mcap file.

There is no browser here to take a screenshot of Foxglove, so this draws what the layout
``docs/foxglove_layout.json`` shows, from the same messages the live view sent (read back
from the mcap with the ``mcap`` reader and decoded with each channel's own schema): the 3D
panel at one moment of the last movement (frames, Gaussians, path ahead, attractor and
stiffness, tool path behind, demonstrations, object, arm) beside the plots of the tracking
errors and of the stiffness over that movement. ::

    python -m tp_gmm_nodes.scene_picture results/demo_scene.mcap -o results/demo_scene_view.png
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .scene import CHANNELS

__all__ = ['Snapshot', 'choose_time', 'main', 'picture', 'read_scene', 'render', 'report',
           'snapshot_at']

_SCENE_TOPICS = {spec.topic for spec in CHANNELS.values() if spec.kind == 'scene'}
_TRACKING = CHANNELS['tracking'].topic


def read_scene(path: str | Path) -> Iterator[tuple[int, str, Any]]:
    """``(log time ns, topic, decoded message)`` of every message of the file, in log order
    (SceneUpdates as protobuf messages, JSON channels as dicts)."""
    from mcap.reader import make_reader

    from .foxglove_client import decoder
    with open(path, 'rb') as f:
        reader = make_reader(f)
        decoders: dict[int, Any] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.id not in decoders:
                data = schema.data if schema is not None else b''
                decoders[channel.id] = decoder(channel.message_encoding,
                                               schema.name if schema is not None else '', data)
            yield message.log_time, channel.topic, decoders[channel.id](message.data)


@dataclass
class Snapshot:
    """The scene at one time: entities by (topic, id), and the tracking records of the
    movement running then (dicts in time order)."""

    time_ns: int
    entities: dict[tuple[str, str], Any] = field(default_factory=dict)
    tracking: list[dict[str, Any]] = field(default_factory=list)


def choose_time(messages: list[tuple[int, str, Any]], fraction: float = 0.6) -> int | None:
    """The log time at ``fraction`` of the last movement (by its tracking records)."""
    track = [(t, m) for t, topic, m in messages if topic == _TRACKING]
    if not track:
        return None
    last = max(m.get('movement', 0) for _, m in track)
    times = [t for t, m in track if m.get('movement', 0) == last]
    return times[min(len(times) - 1, int(fraction * len(times)))]


def _alive(entity: Any, now_ns: int) -> bool:
    life = entity.lifetime.seconds * 1_000_000_000 + entity.lifetime.nanos
    born = entity.timestamp.seconds * 1_000_000_000 + entity.timestamp.nanos
    return life == 0 or born + life >= now_ns


def snapshot_at(messages: list[tuple[int, str, Any]], time_ns: int) -> Snapshot:
    """Replay the scene's messages up to ``time_ns`` as the 3D panel does (an entity replaces
    the one of the same id, expires after its lifetime)."""
    snap = Snapshot(time_ns)
    movement = None
    for t, topic, msg in messages:
        if t > time_ns:
            break
        if topic in _SCENE_TOPICS:
            for d in msg.deletions:      # type 1: All (of the topic), 0: MatchingId
                snap.entities = {k: e for k, e in snap.entities.items()
                                 if k[0] != topic or (d.type == 0 and k[1] != d.id)}
            for e in msg.entities:
                snap.entities[(topic, e.id)] = e
        elif topic == _TRACKING:
            if msg.get('movement') != movement:
                movement, snap.tracking = msg.get('movement'), []
            snap.tracking.append(msg)
    snap.entities = {k: e for k, e in snap.entities.items() if _alive(e, time_ns)}
    return snap


def _rotation(q: Any) -> NDArray[np.float64]:
    from tp_gmm_core.frames import normalize_quaternion, quaternion_to_rotation
    return quaternion_to_rotation(normalize_quaternion([q.x, q.y, q.z, q.w]))


def _centre(pose: Any) -> NDArray[np.float64]:
    return np.array([pose.position.x, pose.position.y, pose.position.z])


def _surface(ax: Any, pose: Any, x: NDArray[np.float64], y: NDArray[np.float64],
             z: NDArray[np.float64], colour: Any, fade: float = 1.0) -> None:
    R, c = _rotation(pose.orientation), _centre(pose)
    pts = R @ np.stack([x.ravel(), y.ravel(), z.ravel()]) + c[:, None]
    shape = x.shape
    ax.plot_surface(pts[0].reshape(shape), pts[1].reshape(shape), pts[2].reshape(shape),
                    color=(colour.r, colour.g, colour.b),
                    alpha=min(1.0, max(colour.a * fade, 0.05)), linewidth=0, shade=True)


def _draw_entity(ax: Any, e: Any, fade: float = 1.0) -> None:
    """Draw one entity's solids and lines (``fade`` scales their opacity)."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 18), np.linspace(0, np.pi, 10))
    for s in e.spheres:
        _surface(ax, s.pose, 0.5 * s.size.x * np.cos(u) * np.sin(v),
                 0.5 * s.size.y * np.sin(u) * np.sin(v), 0.5 * s.size.z * np.cos(v), s.color,
                 fade)
    uc, h = np.meshgrid(np.linspace(0, 2 * np.pi, 18), np.array([-0.5, 0.5]))
    for c in e.cylinders:
        _surface(ax, c.pose, 0.5 * c.size.x * np.cos(uc), 0.5 * c.size.y * np.sin(uc),
                 c.size.z * h, c.color, fade)
    for line in e.lines:
        pts = np.array([[p.x, p.y, p.z] for p in line.points])
        if len(pts) >= 2:
            col = line.color
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=(col.r, col.g, col.b),
                    alpha=max(col.a, 0.1), linewidth=max(0.6, 0.5 * line.thickness))
    for text in e.texts:
        p = _centre(text.pose)
        ax.text(p[0], p[1], p[2], text.text, color='white', fontsize=8)


def _plots(fig: Any, grid: Any, tracking: list[dict[str, Any]], now_t: float | None) -> None:
    t = np.array([m.get('t', 0.0) for m in tracking])
    panels = [('Position error: measured tool vs attractor', 'm',
               [('position_error_m', 'position error', '#f5774d')]),
              ('Orientation error', 'deg', [('orientation_error_deg', 'orientation error',
                                             '#4e98e2')]),
              ('Commanded stiffness (eigenvalues of K)', 'N/m',
               [('stiffness_min_n_per_m', 'smallest', '#9cd87f'),
                ('stiffness_mid_n_per_m', 'middle', '#f7df71'),
                ('stiffness_max_n_per_m', 'largest', '#e05d5d')])]
    for row, (title, unit, series) in enumerate(panels):
        ax = fig.add_subplot(grid[row, 1])
        ax.set_facecolor('#1b1b22')
        for key, label, colour in series:
            y = np.array([m.get(key, np.nan) for m in tracking], dtype=float)
            ax.plot(t, y, color=colour, label=label, linewidth=1.4)
        if now_t is not None:
            ax.axvline(now_t, color='white', alpha=0.4, linewidth=0.8)
        ax.set_title(title, color='#dddddd', fontsize=9, loc='left')
        ax.set_ylabel(unit, color='#aaaaaa', fontsize=8)
        ax.tick_params(colors='#aaaaaa', labelsize=7)
        for spine in ax.spines.values():
            spine.set_color('#444444')
        ax.legend(fontsize=7, loc='upper right', facecolor='#26262e', labelcolor='#dddddd',
                  edgecolor='#444444')
    ax.set_xlabel('movement time (s)', color='#aaaaaa', fontsize=8)


def render(snapshot: Snapshot, out: str | Path, *, title: str = '') -> Path:
    """Draw ``snapshot`` as the layout shows it: the 3D panel left, the plots right."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(14, 7.5), facecolor='#121217')
    grid = fig.add_gridspec(3, 2, width_ratios=[1.55, 1.0], left=0.01, right=0.98,
                            top=0.93, bottom=0.07, hspace=0.45, wspace=0.08)
    ax = fig.add_subplot(grid[:, 0], projection='3d', facecolor='#121217')
    order = ['robot', 'objects', 'demonstrations', 'task_frames', 'gaussians', 'path',
             'tool_path', 'attractor']
    rank = {name: i for i, name in enumerate(order)}
    for _key, e in sorted(snapshot.entities.items(),
                                key=lambda kv: rank.get(kv[0][0].rsplit('/', 1)[-1], 99)):
        # matplotlib does not sort depth across solids: the arm is drawn see-through, the
        # (faint, small) Gaussians more opaque than in Foxglove
        kind = _key[0].rsplit('/', 1)[-1]
        _draw_entity(ax, e, {'robot': 0.35, 'gaussians': 2.0}.get(kind, 1.0))
    _frame_3d(ax, snapshot.entities)
    now_t = snapshot.tracking[-1].get('t') if snapshot.tracking else None
    _plots(fig, grid, snapshot.tracking, now_t)
    if title:
        fig.suptitle(title, color='#eeeeee', fontsize=11, x=0.01, ha='left')
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f'.{out.name}.tmp.png')
    fig.savefig(tmp, dpi=100, facecolor=fig.get_facecolor())
    plt.close(fig)
    tmp.replace(out)
    return out


def _frame_3d(ax: Any, entities: dict[tuple[str, str], Any]) -> None:
    """Frame the task: the box around the path, the Gaussians and the frames (not the whole
    arm), seen from the front right, over the worktop's grid."""
    pts = [np.array([[p.x, p.y, p.z] for p in line.points]) for (topic, _), e in
           entities.items() if not topic.endswith(('robot', 'demonstrations'))
           for line in e.lines if len(line.points)]
    pts += [np.array([_centre(s.pose) for s in e.spheres]) for (topic, _), e in
            entities.items() if e.spheres and not topic.endswith('robot')]
    cloud = np.vstack(pts) if pts else np.array([[0.3, -0.3, 0.0], [0.9, 0.3, 0.5]])
    lo, hi = cloud.min(axis=0), cloud.max(axis=0)
    centre, half = 0.5 * (lo + hi), max(0.5 * float((hi - lo).max()), 0.15) * 1.25
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(0.0, 2 * half)
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=1.35)
    ax.view_init(elev=32, azim=-35)
    step = 0.05
    xs = np.arange(np.floor((centre[0] - half) / step), np.ceil((centre[0] + half) / step) + 1)
    ys = np.arange(np.floor((centre[1] - half) / step), np.ceil((centre[1] + half) / step) + 1)
    x0, x1, y0, y1 = xs[0] * step, xs[-1] * step, ys[0] * step, ys[-1] * step
    for x in xs * step:
        ax.plot([x, x], [y0, y1], [0, 0], color='#248eff', alpha=0.12, linewidth=0.6)
    for y in ys * step:
        ax.plot([x0, x1], [y, y], [0, 0], color='#248eff', alpha=0.12, linewidth=0.6)
    ax.set_axis_off()


def picture(mcap: str | Path, out: str | Path, *, at: float | None = None,
            title: str = '') -> Path | None:
    """Render the scene of ``mcap`` at ``at`` s after its first message (default 60 % into the
    last movement); None when the file holds no scene to draw."""
    messages = list(read_scene(mcap))
    if not messages:
        return None
    when = (messages[0][0] + int(at * 1e9)) if at is not None else choose_time(messages)
    if when is None:
        when = messages[-1][0]
    return render(snapshot_at(messages, when), out, title=title)


def report(mcap: Path, png: Path, shown: Any, *, title: str = '') -> list[str]:
    """What a demo prints at its end: the scene's mcap, its picture (drawn here), and how to
    open the live view; ``shown(path)`` shows a path to the user."""
    from .live_scene import open_hint
    lines = [open_hint(mcap if mcap.exists() else None, shown(mcap))]
    if mcap.exists():
        try:
            drawn = picture(mcap, png, title=title)
        except ImportError as exc:       # the image has foxglove-sdk but not mcap/protobuf
            lines.append(f'scene picture skipped ({exc}; pip install mcap protobuf)')
        except (OSError, ValueError) as exc:
            lines.append(f'scene picture failed: {exc}')
        else:
            if drawn is not None:
                lines.append(f'scene picture -> {shown(drawn)}')
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('mcap', help='a scene recorded by the live view (mcap_path)')
    parser.add_argument('-o', '--output', default=None,
                        help='picture to write (default: next to the mcap, _view.png)')
    parser.add_argument('--at', type=float, default=None, metavar='SECONDS',
                        help='moment to draw, seconds after the first message (default: 60 %% '
                             'into the last movement)')
    args = parser.parse_args(argv)
    out = args.output or str(Path(args.mcap).with_suffix('')) + '_view.png'
    try:
        written = picture(args.mcap, out, at=args.at)
    except (OSError, ValueError) as exc:
        print(f'{args.mcap}: {exc}', file=sys.stderr)
        return 1
    print(written if written is not None else f'{args.mcap}: no scene to draw')
    return 0 if written is not None else 1


if __name__ == '__main__':
    sys.exit(main())
