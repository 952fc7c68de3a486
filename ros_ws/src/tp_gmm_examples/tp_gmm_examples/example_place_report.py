"""The worked example's plain parts (no rclpy): its configuration, cases, nominal motion, metrics.

:mod:`tp_gmm_examples.example_place` drives the real nodes over DDS; everything it decides or
measures that needs no ROS is here, so it is tested without ROS:

* :class:`PlaceTaskConfig`: the task's parameters file (``config/place/place_task.yaml``), the
  one place its frames and topic names are written; the operator reads its topics from it.
* :class:`PlaceCase`, :func:`example_cases`: situations to reproduce, with the frames moved
  during the movement (:class:`FrameMove`).
* :func:`nominal_motion`: what the reproduction is compared with. **For moved frames it is the
  task's noise-free demonstration for the situation the frames were in at the end** (the final
  object and target, ``approach_place_demo(final, variability=0)``), over the whole movement.
  A target moved before the carry starts (phase 0.52) changes nothing of that motion before
  the move (the approach, grasp and lift depend on the start and the object only), so there
  it is the nominal motion of the situation as it was then as well.
* :func:`evaluate` (:class:`CaseMetrics`), :func:`write_results`: errors against it, the
  figure ``example_place.png`` and ``example_place.json``.
"""
from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core import quaternion as quat
from tp_gmm_core.tasks.approach_place import (
    PlaceDemonstration,
    PlaceSituation,
    TablePose,
    approach_place_demo,
    new_place_situations,
)
from tp_gmm_nodes.task_layout import FrameSpec, frame_specs

__all__ = [
    'GOALS',
    'PLACE_PHASE',
    'CaseMetrics',
    'FrameMove',
    'PlaceCase',
    'PlaceTaskConfig',
    'Reproduction',
    'commanded_at',
    'evaluate',
    'example_cases',
    'goals',
    'measured_metrics',
    'metrics_line',
    'movement_times',
    'nominal_motion',
    'placement_metrics',
    'write_results',
]

LATE_TICK_PERIODS = 10
"""A late control tick advances a movement by at most this many control periods (the
reproducer's ``MovementController``: on a loaded host the movement slows down instead of
jumping ahead). Commands carry no time of their own, so :func:`movement_times` rebuilds the
movement's clock from their publication times the same way."""
PLACE_PHASE = 0.88
"""Fraction of the movement at which the object is set down (end of the descent onto the
target, :mod:`tp_gmm_core.tasks.approach_place`)."""
_NODES = ('demo_recorder', 'trainer', 'reproducer')


# ------------------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class PlaceTaskConfig:
    """The task's parameters file: per node its parameters (``/**`` merged under each node's).

    The three task frames must be, in order, the fixed robot base, the object the tool
    approaches and grasps, the target it places the object on (the order of
    :meth:`PlaceSituation.frames`).
    """

    path: Path
    params: Mapping[str, Mapping[str, Any]]

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> PlaceTaskConfig:
        """Read and check ``path``; ValueError with the reason on a bad file."""
        import yaml
        path = Path(path)
        try:
            raw = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f'cannot read the task configuration {path}: {exc}') from None
        if not isinstance(raw, dict):
            raise ValueError(f'{path}: expected node sections with ros__parameters')
        common = dict((raw.get('/**') or {}).get('ros__parameters') or {})
        params = {node: {**common, **((raw.get(node) or {}).get('ros__parameters') or {})}
                  for node in _NODES}
        config = cls(path, params)
        config.frames      # checks them  # noqa: B018
        for node, name in (('reproducer', 'tool_pose_topic'), ('reproducer', 'command_topic'),
                           ('demo_recorder', 'topics')):
            if not config.params[node].get(name):
                raise ValueError(f'{path}: {node} needs {name}')
        return config

    @property
    def frames(self) -> tuple[FrameSpec, ...]:
        p = self.params['reproducer']
        try:
            frames = frame_specs(p.get('frame_names', ()), p.get('frame_topics', ()),
                                 p.get('frame_modes', ()))
        except ValueError as exc:
            raise ValueError(f'{self.path}: {exc}') from None
        if len(frames) != 3 or not frames[0].fixed or frames[1].fixed or frames[2].fixed:
            raise ValueError(f'{self.path}: the place task has three frames, the fixed robot '
                             'base first, then the object and the target (each a pose topic), '
                             f'got {[f.describe() for f in frames]}')
        return frames

    @property
    def object_frame(self) -> FrameSpec:
        return self.frames[1]

    @property
    def target_frame(self) -> FrameSpec:
        return self.frames[2]

    @property
    def tool_topic(self) -> str:
        return str(self.params['reproducer']['tool_pose_topic'])

    @property
    def command_topic(self) -> str:
        return str(self.params['reproducer']['command_topic'])

    @property
    def control_rate(self) -> float:
        """The reproducer's command rate (Hz): its parameter, or its declared default."""
        from tp_gmm_nodes.reproduction import ReproducerConfig
        default = {s.name: s.default for s in ReproducerConfig.parameters()}['control_rate']
        return float(self.params['reproducer'].get('control_rate', default))

    @property
    def base_frame(self) -> str:
        return str(self.params['reproducer'].get('base_frame', 'wam_base'))

    @property
    def recorded_topics(self) -> tuple[str, ...]:
        return tuple(self.params['demo_recorder']['topics'])


# ------------------------------------------------------------------------------------- cases
@dataclass(frozen=True)
class FrameMove:
    """At ``at`` (fraction of the movement) the frame ``frame`` ('object' or 'target') jumps to
    ``pose``."""

    at: float
    frame: str
    pose: TablePose

    def __post_init__(self) -> None:
        if self.frame not in ('object', 'target'):
            raise ValueError(f"a frame move names 'object' or 'target', got {self.frame!r}")
        if not 0.0 < self.at < 1.0:
            raise ValueError(f'a frame move happens during the movement (0 < at < 1), got '
                             f'{self.at}')


@dataclass(frozen=True)
class PlaceCase:
    """A situation to reproduce and the frame moves during its movement (in time order)."""

    name: str
    situation: PlaceSituation
    moves: tuple[FrameMove, ...] = ()

    @property
    def final(self) -> PlaceSituation:
        """The situation at the end of the movement (every move applied)."""
        s = self.situation
        for m in self.moves:
            s = replace(s, obj=m.pose) if m.frame == 'object' else replace(s, target=m.pose)
        return s


def _moved(pose: TablePose, dx: float, dy: float, dyaw_deg: float) -> TablePose:
    return TablePose(pose.x + dx, pose.y + dy, pose.yaw + math.radians(dyaw_deg), pose.height)


def example_cases(demonstrated: Sequence[PlaceSituation], n: int, rng: np.random.Generator,
                  ) -> list[PlaceCase]:
    """``n`` situations never demonstrated (:func:`new_place_situations`): the first just
    outside the demonstrated ones (up to 4 cm, 9 deg), the others far outside (8-20 cm, yaws
    14-57 deg beyond: extrapolation). In each the target moves by 5 cm and 20 deg at 45 % of
    the movement (during the lift, before the carry); in the third the object also moves, by
    4 cm and 15 deg at 8 % (during the approach, before the grasp)."""
    situations = new_place_situations(demonstrated, 1, rng, distance=(0.0, 0.04),
                                      yaw_beyond=(0.0, 0.15))
    if n > 1:
        situations += new_place_situations(demonstrated, n - 1, rng)
    cases = []
    for i, s in enumerate(situations):
        sign = 1.0 if i % 2 == 0 else -1.0
        moves = [FrameMove(0.45, 'target', _moved(s.target, 0.03, sign * 0.04, -sign * 20.0))]
        if i == 2:
            moves.insert(0, FrameMove(0.08, 'object', _moved(s.obj, -0.04, 0.0, 15.0)))
        name = 'near the demonstrated' if i == 0 else f'extrapolation {i}'
        cases.append(PlaceCase(name, s, tuple(moves)))
    return cases


def movement_times(sent: NDArray[np.float64], control_rate: float) -> NDArray[np.float64]:
    """The movement time (s) of each command from the times it was sent (C,): each tick
    advances it by the clock time since the previous one, at most :data:`LATE_TICK_PERIODS`
    control periods; the first command is at 0."""
    sent = np.asarray(sent, dtype=np.float64)
    steps = np.clip(np.diff(sent, prepend=sent[:1]), 0.0, LATE_TICK_PERIODS / control_rate)
    return np.cumsum(steps)


# ---------------------------------------------------------------------------- nominal motion
def nominal_motion(situation: PlaceSituation, t: NDArray[np.float64], duration: float, *,
                   rate: float = 200.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The task's noise-free motion for ``situation`` at times ``t`` (s): positions (T, 3),
    quaternions (T, 4) (interpolated from ``rate`` Hz, at most 0.1 deg and 0.05 mm off)."""
    demo = approach_place_demo(situation, variability=0.0, duration=duration, rate=rate)
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, duration)
    x = np.stack([np.interp(t, demo.t, demo.x[:, k]) for k in range(3)], axis=1)
    q = demo.q.copy()
    flip = np.cumprod(np.where(np.einsum('ij,ij->i', q[1:], q[:-1]) < 0, -1.0, 1.0))
    q[1:] *= flip[:, None]                 # one hemisphere along the path, then interpolate
    q = np.stack([np.interp(t, demo.t, q[:, k]) for k in range(4)], axis=1)
    return x, q / np.linalg.norm(q, axis=1, keepdims=True)


# ----------------------------------------------------------------------------------- metrics
@dataclass
class Reproduction:
    """What the operator measured of one case."""

    case: PlaceCase
    """The case reproduced."""
    t: NDArray[np.float64]
    """Movement time of each impedance command, shape (C,) (s): :func:`movement_times`
    scaled by ``duration / rebuilt_end`` to end at ``duration``, where the reproducer's last
    command is (it clamps its movement time to the duration); the commands' publication
    times are not quite the reproducer's ticks (GIL and scheduler delays in between)."""
    x: NDArray[np.float64]
    """Commanded attractor of each command, shape (C, 3) (m)."""
    q: NDArray[np.float64]
    """Commanded orientation of each command ``(x, y, z, w)``, shape (C, 4)."""
    tool_start: NDArray[np.float64]
    """Where the driver's tool was at the start, shape (3,) (m)."""
    duration: float
    """The model's movement duration (s)."""
    sent_for: float
    """Clock time from the first to the last command (s)."""
    rebuilt_end: float
    """The last command's movement time before the scaling (s)."""
    moved_at: list[float] = field(default_factory=list)
    """Movement time of each move of the frames (s)."""
    products_after_move: list[int] = field(default_factory=list)
    """Products messages received after each move (until the next one)."""
    measured_t: NDArray[np.float64] | None = None
    """On the simulated arm: movement time of each **measured** tool pose, shape (M,) (s),
    from when it was published, on the commands' clock (None with the stand-in driver)."""
    measured_x: NDArray[np.float64] | None = None
    """The measured tool point of each, shape (M, 3) (m)."""
    measured_q: NDArray[np.float64] | None = None
    """The measured tool orientation of each ``(x, y, z, w)``, shape (M, 4)."""
    object_end: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    """Where the object ended up, its centre (3,) and orientation (4,) (the simulator's true
    pose once it settled after the movement; None with the stand-in driver)."""
    gripper_end: str = ''
    """The simulated gripper's state after the movement (``'open'``: the object let go)."""
    real_time_factor: float = math.nan
    """Simulated seconds per wall-clock second during the movement (the tool poses' stamps
    over their publication times)."""


@dataclass
class CaseMetrics:
    """Errors of one reproduction against the nominal motion for the final frames."""

    name: str
    object: dict[str, float]
    target: dict[str, float]
    moves: list[dict[str, Any]]
    n_commands: int
    commanded_for_s: float
    movement_time_s: float
    position_rmse_m: float
    position_mean_m: float
    position_max_m: float
    orientation_mean_deg: float
    orientation_max_deg: float
    start_error_m: float
    place_error_m: float
    place_from_original_target_m: float
    place_orientation_error_deg: float
    place_orientation_from_original_deg: float
    end_error_m: float
    products_after_move: list[int]
    measured: dict[str, float] | None = None
    """On the simulated arm (:func:`measured_metrics`): the measured tool pose against the
    nominal motion and against the commanded one; None with the stand-in driver."""
    placed: dict[str, Any] | None = None
    """On the simulated arm (:func:`placement_metrics`): where the object ended up against
    the nominal placement on the moved target; None with the stand-in driver."""


def _pose_dict(p: TablePose) -> dict[str, float]:
    return {'x': p.x, 'y': p.y, 'yaw_deg': math.degrees(p.yaw)}


def _place_point(s: PlaceSituation) -> NDArray[np.float64]:
    return s.target.position + np.array([0.0, 0.0, s.obj.height])


def evaluate(rep: Reproduction) -> CaseMetrics:
    """Errors of the commanded motion against :func:`nominal_motion` of the final frames.

    Position errors are the distances of the commanded attractor to the nominal tool point;
    orientation errors the rotation angle between the commanded and the nominal orientation.
    ``start_error_m``: the first command from where the tool was; ``place_error_m``: the
    commanded position when the object is set down (:data:`PLACE_PHASE`) from the nominal one
    (``place_from_original_target_m``: from where it would be set on the target as it was
    before the move), ``place_orientation_error_deg`` the same for the orientation (and
    ``place_orientation_from_original_deg``); ``end_error_m``: the last command from the
    nominal end.
    """
    case, final = rep.case, rep.case.final
    x_nom, q_nom = nominal_motion(final, rep.t, rep.duration)
    pos = np.linalg.norm(rep.x - x_nom, axis=1)
    ori = np.degrees(quat.angle_between(rep.q, q_nom))
    place_t = PLACE_PHASE * rep.duration
    at_place = np.array([np.interp(place_t, rep.t, rep.x[:, k]) for k in range(3)])
    nom_place, q_place = nominal_motion(final, np.array([place_t]), rep.duration)
    _, q_original = nominal_motion(case.situation, np.array([place_t]), rep.duration)
    q_at_place = rep.q[min(int(np.searchsorted(rep.t, place_t)), len(rep.t) - 1)]
    original = _place_point(case.situation)
    end_nom, _ = nominal_motion(final, np.array([rep.duration]), rep.duration)
    return CaseMetrics(
        name=case.name, object=_pose_dict(case.situation.obj),
        target=_pose_dict(case.situation.target),
        moves=[{'at_fraction': m.at, 'at_s': a, 'frame': m.frame, 'to': _pose_dict(m.pose)}
               for m, a in zip(case.moves, rep.moved_at)],
        n_commands=int(len(rep.t)), commanded_for_s=float(rep.sent_for),
        movement_time_s=float(rep.rebuilt_end),
        position_rmse_m=float(np.sqrt(np.mean(pos ** 2))), position_mean_m=float(pos.mean()),
        position_max_m=float(pos.max()), orientation_mean_deg=float(ori.mean()),
        orientation_max_deg=float(ori.max()),
        start_error_m=float(np.linalg.norm(rep.x[0] - rep.tool_start)),
        place_error_m=float(np.linalg.norm(at_place - nom_place[0])),
        place_from_original_target_m=float(np.linalg.norm(at_place - original)),
        place_orientation_error_deg=float(np.degrees(quat.angle_between(q_at_place,
                                                                         q_place[0]))),
        place_orientation_from_original_deg=float(np.degrees(quat.angle_between(
            q_at_place, q_original[0]))),
        end_error_m=float(np.linalg.norm(rep.x[-1] - end_nom[0])),
        products_after_move=list(rep.products_after_move),
        measured=measured_metrics(rep), placed=placement_metrics(rep))


def commanded_at(rep: Reproduction, t: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                      NDArray[np.float64]]:
    """The commanded attractor (T, 3) and orientation (T, 4) in force at movement times ``t``
    (T,): the last command sent by then (the driver holds a command until the next)."""
    k = np.clip(np.searchsorted(rep.t, t, side='right') - 1, 0, len(rep.t) - 1)
    return rep.x[k], rep.q[k]


def measured_metrics(rep: Reproduction) -> dict[str, float] | None:
    """The measured tool pose against the nominal motion for the final frames (``position_*``,
    ``orientation_*``) and against the command in force (``tracking_*``: what the arm's
    impedance control achieved), RMS / mean / max over the movement; None without
    measurements."""
    if rep.measured_t is None or rep.measured_x is None or rep.measured_q is None or \
            len(rep.measured_t) < 2:
        return None
    t, x, q = rep.measured_t, rep.measured_x, rep.measured_q
    x_nom, q_nom = nominal_motion(rep.case.final, t, rep.duration)
    x_cmd, q_cmd = commanded_at(rep, t)
    pos = np.linalg.norm(x - x_nom, axis=1)
    ori = np.degrees(quat.angle_between(q, q_nom))
    track = np.linalg.norm(x - x_cmd, axis=1)
    track_ori = np.degrees(quat.angle_between(q, q_cmd))

    def rms(v: NDArray[np.float64]) -> float:
        return float(np.sqrt(np.mean(v ** 2)))
    return {'n_poses': int(len(t)), 'position_rmse_m': rms(pos),
            'position_max_m': float(pos.max()), 'orientation_rms_deg': rms(ori),
            'orientation_max_deg': float(ori.max()), 'tracking_position_rms_m': rms(track),
            'tracking_position_max_m': float(track.max()),
            'tracking_orientation_rms_deg': rms(track_ori),
            'tracking_orientation_max_deg': float(track_ori.max()),
            'real_time_factor': float(rep.real_time_factor)}


def placement_metrics(rep: Reproduction) -> dict[str, Any] | None:
    """Where the object ended up (``x``, ``y``, ``z``, ``yaw_deg``) against the nominal
    placement on the moved target (its centre ``obj.height`` above the target's top centre,
    upright at the target's yaw): ``error_m``, ``error_deg`` (the rotation angle between
    them, tilt included); ``from_original_m``, ``from_original_deg`` against the placement on
    the target as it was before the move; ``gripper`` after the movement. None without it."""
    if rep.object_end is None:
        return None
    centre, q = (np.asarray(v, dtype=np.float64) for v in rep.object_end)

    def against(s: PlaceSituation) -> tuple[float, float]:
        return (float(np.linalg.norm(centre - _place_point(s))),
                float(np.degrees(quat.angle_between(q, s.target.quaternion))))
    error_m, error_deg = against(rep.case.final)
    original_m, original_deg = against(rep.case.situation)
    yaw = math.degrees(2 * math.atan2(q[2], q[3]))
    return {'x': float(centre[0]), 'y': float(centre[1]), 'z': float(centre[2]),
            'yaw_deg': yaw, 'error_m': error_m, 'error_deg': error_deg,
            'from_original_m': original_m, 'from_original_deg': original_deg,
            'gripper': rep.gripper_end}


GOALS = {'tracking_orientation_rms_deg': 3.0, 'placement_error_m': 0.010,
         'placement_error_deg': 3.0, 'real_time_factor': 0.99}
"""The goals of the worked example on the simulated arm (issue 24): the measured tool
orientation within 3 deg RMS of the commanded one; the object placed within 10 mm and 3 deg
of the nominal placement on the moved target, in every situation; the simulator keeping
real time with the camera off (paced to the wall clock it cannot run faster: 0.99 allows
for the jitter of the publication times it is measured from)."""


def goals(metrics: Sequence[CaseMetrics]) -> dict[str, dict[str, Any]]:
    """Each goal of :data:`GOALS` against the worst case of ``metrics`` (``goal``, ``worst``,
    ``met``); only those measured (none with the stand-in driver)."""
    measured = [m.measured for m in metrics if m.measured is not None]
    placed = [m.placed for m in metrics if m.placed is not None]
    worst: dict[str, float] = {}
    if measured:
        worst['tracking_orientation_rms_deg'] = max(d['tracking_orientation_rms_deg']
                                                    for d in measured)
        worst['real_time_factor'] = min(d['real_time_factor'] for d in measured)
    if placed:
        worst['placement_error_m'] = max(p['error_m'] for p in placed)
        worst['placement_error_deg'] = max(p['error_deg'] for p in placed)
    out = {}
    for name, value in worst.items():
        goal = GOALS[name]
        met = value >= goal if name == 'real_time_factor' else value <= goal
        out[name] = {'goal': goal, 'worst': value, 'met': bool(met)}
    return out


def metrics_line(m: CaseMetrics) -> str:
    """One progress line of a case's figures (the commanded path; the measured one and the
    object's placement on the simulated arm)."""
    text = _commanded_line(m)
    if m.measured is not None:
        d = m.measured
        text += (f'; MEASURED tool: position RMSE {1e3 * d["position_rmse_m"]:.1f} mm and '
                 f'orientation RMS {d["orientation_rms_deg"]:.2f} deg from the nominal motion, '
                 f'{1e3 * d["tracking_position_rms_m"]:.1f} mm and '
                 f'{d["tracking_orientation_rms_deg"]:.2f} deg RMS (max '
                 f'{d["tracking_orientation_max_deg"]:.1f}) from the commanded pose, '
                 f'real-time factor {d["real_time_factor"]:.3f}')
    if m.placed is not None:
        p = m.placed
        text += (f'; OBJECT placed {1e3 * p["error_m"]:.1f} mm and {p["error_deg"]:.2f} deg '
                 'from the nominal placement on the moved target '
                 f'({1e3 * p["from_original_m"]:.0f} mm, {p["from_original_deg"]:.0f} deg from '
                 'that on the original), gripper '
                 f'{p["gripper"]}')
    return text


def _commanded_line(m: CaseMetrics) -> str:
    return (f'position RMSE {1e3 * m.position_rmse_m:.1f} mm (mean {1e3 * m.position_mean_m:.1f}'
            f', max {1e3 * m.position_max_m:.1f}), orientation error mean '
            f'{m.orientation_mean_deg:.2f} deg (max {m.orientation_max_deg:.1f}), start error '
            f'{1e3 * m.start_error_m:.1f} mm, set down {1e3 * m.place_error_m:.1f} mm and '
            f'{m.place_orientation_error_deg:.1f} deg from the nominal placement on the moved '
            f'target ({1e3 * m.place_from_original_target_m:.0f} mm and '
            f'{m.place_orientation_from_original_deg:.0f} deg from that on the original), '
            'products republished after the moves: '
            f'{m.products_after_move}')


# ------------------------------------------------------------------------------------ output
def _atomic_json(path: Path, data: Any) -> Path:
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(json.dumps(data, indent=2, allow_nan=True) + '\n')
    os.replace(tmp, path)
    return path


def write_results(folder: str | os.PathLike[str], reproductions: Sequence[Reproduction],
                  metrics: Sequence[CaseMetrics], demos: Sequence[PlaceDemonstration],
                  extra: Mapping[str, Any]) -> list[Path]:
    """``example_place.json`` (``extra``, then one entry per case) and, when there is a
    reproduction, ``example_place.png``, both written atomically; returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    payload = {**extra, 'cases': [asdict(m) for m in metrics]}
    written = [_atomic_json(folder / 'example_place.json', payload)]
    if reproductions:
        written.insert(0, _figure(folder / 'example_place.png', reproductions, metrics, demos))
    return written


def _draw_pose(ax: Any, pose: TablePose, colour: str, style: str = '-') -> None:
    half = np.array([[-0.03, -0.02], [0.03, -0.02], [0.03, 0.02], [-0.03, 0.02], [-0.03, -0.02]])
    corners = half @ pose.rotation[:2, :2].T + [pose.x, pose.y]
    ax.fill(corners[:, 0], corners[:, 1], color=colour, alpha=0.35 if style == '-' else 0.1)
    ax.plot(corners[:, 0], corners[:, 1], color='k', linestyle=style, linewidth=0.8)


def _tool_axes(ax: Any, x: NDArray[np.float64], q: NDArray[np.float64], colour: str,
               n: int = 14) -> None:
    """The tool's x axis (top view) at ``n`` instants: how the orientation turns."""
    idx = np.linspace(0, len(x) - 1, n).astype(int)
    axis = quat.to_rotation_matrix(q[idx])[:, :, 0]
    ax.quiver(x[idx, 0], x[idx, 1], axis[:, 0], axis[:, 1], color=colour, angles='xy',
              scale_units='xy', scale=25, width=0.004, alpha=0.9)


def _top_view(ax: Any, rep: Reproduction, m: CaseMetrics,
              demos: Sequence[PlaceDemonstration]) -> None:
    for d in demos:
        ax.plot(d.x[:, 0], d.x[:, 1], color='0.8', linewidth=0.7)
    case = rep.case
    _draw_pose(ax, case.situation.obj, '#ebc88c', ':' if case.final.obj != case.situation.obj
               else '-')
    _draw_pose(ax, case.situation.target, '#8cc4eb', ':')
    _draw_pose(ax, case.final.obj, '#ebc88c')
    _draw_pose(ax, case.final.target, '#8cc4eb')
    t = np.linspace(0.0, rep.duration, 400)
    x_nom, q_nom = nominal_motion(case.final, t, rep.duration)
    ax.plot(x_nom[:, 0], x_nom[:, 1], 'k:', linewidth=1.5, label='nominal, final frames')
    _tool_axes(ax, x_nom, q_nom, 'k')
    if rep.measured_x is not None and m.measured is not None:
        ax.plot(rep.x[:, 0], rep.x[:, 1], color='#d62728', linewidth=0.8, linestyle='--',
                label='commanded')
        ax.plot(rep.measured_x[:, 0], rep.measured_x[:, 1], color='#d62728', linewidth=1.6,
                label=f'measured: RMSE {1e3 * m.measured["position_rmse_m"]:.0f} mm')
        _tool_axes(ax, rep.measured_x, rep.measured_q, '#d62728')
    else:
        ax.plot(rep.x[:, 0], rep.x[:, 1], color='#d62728', linewidth=1.6,
                label=f'commanded: RMSE {1e3 * m.position_rmse_m:.0f} mm')
        _tool_axes(ax, rep.x, rep.q, '#d62728')
    if m.placed is not None:
        p = m.placed
        _draw_pose(ax, TablePose(p['x'], p['y'], math.radians(p['yaw_deg'])), '#d62728')
        ax.plot([], [], 's', color='#d62728', alpha=0.35,
                label=f'object placed: {1e3 * p["error_m"]:.1f} mm, {p["error_deg"]:.1f} deg off')
    for at in rep.moved_at:
        k = int(np.searchsorted(rep.t, at))
        ax.plot(*rep.x[min(k, len(rep.x) - 1), :2], 'o', color='#d62728', markersize=6)
    ax.set_title(f'{case.name}: top view (dotted outlines: frames before the move, '
                 'dots: moves)', fontsize=8)
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc='best')


def _error_curves(ax: Any, rep: Reproduction, m: CaseMetrics) -> None:
    if rep.measured_t is not None and m.measured is not None:
        t, x, q, d = rep.measured_t, rep.measured_x, rep.measured_q, m.measured
        x_nom, q_nom = nominal_motion(rep.case.final, t, rep.duration)
        _, q_cmd = commanded_at(rep, t)
        ax.plot(t, np.degrees(quat.angle_between(q, q_nom)), color='#d62728',
                label=f'measured orientation [deg], RMS {d["orientation_rms_deg"]:.1f}')
        ax.plot(t, 1e2 * np.linalg.norm(x - x_nom, axis=1), color='#1f77b4',
                label=f'measured position [cm], RMS {1e2 * d["position_rmse_m"]:.1f}')
        ax.plot(t, np.degrees(quat.angle_between(q, q_cmd)), color='#2ca02c', linewidth=0.9,
                label='measured against commanded orientation [deg], RMS '
                      f'{d["tracking_orientation_rms_deg"]:.1f}')
        title = 'measured tool pose: error against the nominal motion for the final frames'
    else:
        x_nom, q_nom = nominal_motion(rep.case.final, rep.t, rep.duration)
        ax.plot(rep.t, np.degrees(quat.angle_between(rep.q, q_nom)), color='#d62728',
                label=f'orientation [deg], mean {m.orientation_mean_deg:.1f}')
        ax.plot(rep.t, 1e2 * np.linalg.norm(rep.x - x_nom, axis=1), color='#1f77b4',
                label=f'position [cm], mean {1e2 * m.position_mean_m:.1f}')
        title = 'error against the nominal motion for the final frames'
    for at, move in zip(rep.moved_at, rep.case.moves):
        ax.axvline(at, color='k', linestyle='--', linewidth=0.8)
        ax.text(at, 0.5, f' {move.frame} moved', fontsize=7, rotation=90, va='center',
                transform=ax.get_xaxis_transform())
    ax.set_title(title, fontsize=8)
    ax.set_xlabel('movement time [s]')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc='upper left')


def _figure(path: Path, reproductions: Sequence[Reproduction], metrics: Sequence[CaseMetrics],
            demos: Sequence[PlaceDemonstration]) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    n = len(reproductions)
    fig, axes = plt.subplots(n, 2, figsize=(13, 4.6 * n), squeeze=False,
                             gridspec_kw={'width_ratios': [1, 1.3]})
    for row, rep, m in zip(axes, reproductions, metrics):
        _top_view(row[0], rep, m, demos)
        _error_curves(row[1], rep, m)
    where = ('on the simulated WAM' if any(r.measured_t is not None for r in reproductions)
             else 'over DDS')
    fig.suptitle(f'Approach and place {where}: recorded, trained (PoseTPGMM), reproduced with '
                 'the frames moving', fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    tmp = path.with_name(path.name + '.tmp')
    fig.savefig(tmp, dpi=90, format='png')
    plt.close(fig)
    os.replace(tmp, path)
    return path
