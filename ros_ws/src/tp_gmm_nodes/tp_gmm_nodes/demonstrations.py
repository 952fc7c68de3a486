"""Bags -> demonstrations -> TP-GMM datapoints ``X`` and task parameters ``A``, ``b``.

One bag is one demonstration. From it:

* **datapoints** ``[t, x, y, z]``: the tool point's position (``tool_pose_topic``, in the
  robot base frame) and ``t`` the time since the demonstration's first tool pose, in
  seconds; with ``learn_orientation`` ``[t, x, y, z, qx, qy, qz, qw]``, the tool's
  orientation too, its quaternions made continuous along the demonstration (each in the
  hemisphere of the previous one, so ``q`` and ``-q`` never alternate). Optionally resampled
  at ``resample_rate`` Hz on a uniform grid from 0 to the duration (positions linearly,
  orientations along the geodesic between neighbours); 0 keeps every recorded pose;
* **frames** (docs/interfaces.md), one per entry of ``frame_names`` / ``frame_topics`` /
  ``frame_modes`` (:func:`tp_gmm_nodes.task_layout.task_frame_config`), in that order: a
  frame with topic ``''`` is the fixed robot base (``A = I``, ``b = 0``); any other is the
  pose of an object on its topic (``A = blkdiag(1, R)``, ``b = [0, p]``), by its mode:

  ``'start'`` (the paper's setting): one pose for the whole demonstration, the latest at or
  before the first datapoint, or the first one after it if none came before (a detector may
  see the object only once the recording runs); ``'latest'``: per datapoint, the latest pose
  at or before it (datapoints before the first pose use the first one).

  The defaults are the dough task: ``robot`` (fixed) and ``dough`` on ``/dough/pose``, both
  ``'start'``. Every frame goes through :func:`tp_gmm_core.frames.task_frames_from_poses`
  (a fixed frame as the identity pose), one path for any number of frames.

Times come from the messages' ``header.stamp`` (``time_source='header'``, default: the
driver's and the detectors' clocks, sim time in simulation) or from the bag's receive
timestamps (``'bag'``). If a pose on any of the topics has a zero stamp (an unstamped
driver), the bag's timestamps are used for every topic and the demonstration's notes say so.
Poses are sorted by time; repeated times are dropped.

Only the pose topics are decoded: other topics (camera images, service events of
``ros2 bag record -a``, types outside the typestore) are never a reason to reject a bag; those
whose messages could not be decoded anyway are named in the demonstration's notes.

A bag is **rejected** with a reason (:class:`~tp_gmm_nodes.bag_io.BagError`, message
``'<bag>: <reason>'``, one line; more for the log in ``detail``) when: it is unreadable or
damaged (whatever the failure: :func:`load_demonstrations` turns any exception one bag
raises into that bag's reason), interrupted (unless ``use_incomplete_bags``), being
recorded, holds pose messages that are not of their type (a stored definition of another
type under that name), lacks the tool topic
or a frame topic (the reason names the topic and its frame) or has no messages on it, has a
topic of another type than ``pose_type`` (``frame_pose_type`` for the frame topics), has a
NaN/inf tool position (or, learning orientation, a NaN/inf or non-unit tool quaternion), a
NaN/inf or non-unit frame pose ("frames with NaN"), has a non-positive duration, too few
datapoints (``min_demo_datapoints``), or times of a frame topic and the tool topic from
different clocks (their medians more than an hour apart). Across bags, a demonstration whose
duration differs from the median duration by more than ``max_duration_ratio`` (either way)
is rejected.
"""
from __future__ import annotations

import os
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core import quaternion as quat
from tp_gmm_core.frames import quaternion_to_rotation, task_frames_from_poses
from tp_gmm_runtime.config import parameter

from .bag_io import BagError, BagMessage, BagSummary, read_bag
from .task_layout import FrameSpec, task_frame_config

__all__ = [
    'DemoOptions',
    'DemoSet',
    'FramePoses',
    'POSE_TYPES',
    'PoseSeries',
    'RecordedDemo',
    'TIME_SOURCES',
    'build_dataset',
    'load_demonstration',
    'load_demonstrations',
    'normalize_pose_type',
    'poses_from_messages',
]

POSE_TYPES = ('geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/PoseWithCovarianceStamped',
              'geometry_msgs/msg/TransformStamped')
TIME_SOURCES = ('header', 'bag')
MAX_CLOCK_GAP = 3600.0
"""Seconds between the median times of two topics beyond which their clocks differ."""
UNIT_TOLERANCE = 1e-3
"""Largest accepted ``| |q| - 1 |`` of a recorded quaternion (as :mod:`tp_gmm_core.frames`)."""


def normalize_pose_type(name: str) -> str:
    """Full type name of a supported pose type; accepts ``PoseStamped``,
    ``geometry_msgs/PoseStamped``."""
    text = str(name).strip()
    for full in POSE_TYPES:
        short = full.rsplit('/', 1)[1]
        if text in (full, short, f'geometry_msgs/{short}', f'geometry_msgs.msg.{short}'):
            return full
    raise ValueError(f'pose type {name!r} is not supported; use one of {", ".join(POSE_TYPES)}')


def _absolute_topic(value: str) -> str | None:
    if value.startswith('/') and value.strip() == value and len(value) >= 2:
        return None
    return 'be an absolute topic name like /wam/tool_pose'


def _ratio(value: float) -> str | None:
    return None if value == 0 or value >= 1 else 'be 0 (off) or a factor >= 1'


@dataclass(frozen=True)
class DemoOptions(task_frame_config(runtime=True)):  # type: ignore[misc]
    """How bags become demonstrations (see the module docstring); the trainer's parameters.

    The task frames (``frame_names``, ``frame_topics``, ``frame_modes``; ``.frames``) come
    from :func:`tp_gmm_nodes.task_layout.task_frame_config`.
    """

    tool_pose_topic: str = parameter('/wam/tool_pose', 'Topic of the tool point pose '
                                                       '(the datapoints).',
                                     check=_absolute_topic, runtime=True)
    pose_type: str = parameter('geometry_msgs/msg/PoseStamped',
                               'Message type of tool_pose_topic: geometry_msgs/msg/PoseStamped, '
                               'PoseWithCovarianceStamped or TransformStamped.',
                               convert=lambda v: normalize_pose_type(v), runtime=True)
    frame_pose_type: str = parameter('', 'Message type of every frame topic (one of those of '
                                         'pose_type); empty: same as pose_type.',
                                     convert=lambda v: normalize_pose_type(v) if v else v,
                                     runtime=True)
    learn_orientation: bool = parameter(
        False, 'Learn the tool orientation too: datapoints [t, x, y, z, qx, qy, qz, qw] and a '
        'PoseTPGMM (model_type TPGMM only); false: [t, x, y, z], the orientation is not read.',
        runtime=True)
    time_source: str = parameter('header', "'header': times from header.stamp "
                                           "(falls back to bag times if a stamp is zero); 'bag': "
                                           "the bag's receive timestamps.",
                                 choices=TIME_SOURCES, runtime=True)
    resample_rate: float = parameter(50.0, 'Datapoints per second after resampling each '
                                           'demonstration uniformly (linear interpolation; '
                                           'orientations along the geodesic); 0 keeps every '
                                           'recorded pose.', ge=0, runtime=True)
    min_demo_datapoints: int = parameter(10, 'Fewest datapoints of one demonstration; '
                                             'shorter ones are rejected.', ge=2, runtime=True)
    max_duration_ratio: float = parameter(3.0, 'Reject a demonstration whose duration differs '
                                               'from the median by more than this factor; '
                                               '0 disables the check.',
                                          check=_ratio, rule='0 or >= 1', runtime=True)
    use_incomplete_bags: bool = parameter(False, 'Train also on what was recovered '
                                                 'from interrupted or damaged bags '
                                                 '(default: skip them with a note).', runtime=True)

    def _check(self) -> None:
        super()._check()
        if self.tool_pose_topic in self.frame_topics:
            self._fail('frame_topics', f'not include tool_pose_topic {self.tool_pose_topic}')
        if not self.frame_pose_type:
            object.__setattr__(self, 'frame_pose_type', self.pose_type)


@dataclass
class PoseSeries:
    """Poses of one topic: header stamps and bag times (ns, int64, (n,)), positions (n, 3),
    quaternions (n, 4) ``(x, y, z, w)``."""

    stamp_ns: NDArray[np.int64]
    bag_ns: NDArray[np.int64]
    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


def _pose_fields(msg: object, msgtype: str) -> tuple[object, object, object]:
    if msgtype == 'geometry_msgs/msg/PoseStamped':
        return msg.header.stamp, msg.pose.position, msg.pose.orientation  # type: ignore[attr-defined]
    if msgtype == 'geometry_msgs/msg/PoseWithCovarianceStamped':
        return msg.header.stamp, msg.pose.pose.position, msg.pose.pose.orientation  # type: ignore[attr-defined]
    if msgtype == 'geometry_msgs/msg/TransformStamped':
        return msg.header.stamp, msg.transform.translation, msg.transform.rotation  # type: ignore[attr-defined]
    raise ValueError(f'unsupported pose type {msgtype!r}')


def poses_from_messages(messages: Sequence[BagMessage]) -> PoseSeries:
    """Stamps, positions and orientations of pose messages (any of :data:`POSE_TYPES`)."""
    n = len(messages)
    stamps = np.empty(n, dtype=np.int64)
    bag = np.empty(n, dtype=np.int64)
    values = np.empty((n, 7))
    for i, m in enumerate(messages):
        stamp, p, q = _pose_fields(m.msg, m.msgtype)
        stamps[i] = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]
        bag[i] = m.timestamp
        values[i] = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)  # type: ignore[attr-defined]
    return PoseSeries(stamps, bag, values[:, :3], values[:, 3:])


@dataclass
class FramePoses:
    """The poses of one task frame that a demonstration uses.

    Attributes
    ----------
    spec : FrameSpec
        The frame (name, topic, mode); a fixed frame has one identity pose.
    position : ndarray, shape (M, 3)
    rotation : ndarray, shape (M, 3, 3)
        The M distinct poses used (M = 1 for a fixed frame and in ``'start'`` mode).
    index : ndarray of int, shape (T,)
        Which pose each datapoint uses.
    """

    spec: FrameSpec
    position: NDArray[np.float64]
    rotation: NDArray[np.float64]
    index: NDArray[np.intp]

    @classmethod
    def fixed(cls, spec: FrameSpec, n: int) -> FramePoses:
        """The robot base frame: the identity pose for all ``n`` datapoints."""
        return cls(spec, np.zeros((1, 3)), np.eye(3)[None], np.zeros(n, dtype=np.intp))


@dataclass
class RecordedDemo:
    """One demonstration read from a bag.

    Attributes
    ----------
    bag : Path
    name : str
        Display name used in messages (e.g. ``'bags/demo_20250101_120000_001'``).
    t : ndarray, shape (T,)
        Seconds since the first tool pose.
    x : ndarray, shape (T, 3)
        Tool point positions in the robot base frame (m).
    q : ndarray, shape (T, 4), or None
        Tool orientations ``(x, y, z, w)``, continuous along the demonstration (each in the
        hemisphere of the previous one); None unless ``learn_orientation``.
    frame_poses : list of FramePoses
        One per task frame, in the configured (the model's) frame order.
    start_ns : int
        Absolute time of ``t = 0`` (ns, in the chosen time source).
    time_source : str
        ``'header'`` or ``'bag'`` (what was actually used).
    state : str
        The bag's state (``'complete'``, or ``'interrupted'``/``'damaged'`` if allowed).
    notes : list of str
        Things worth reporting (fallbacks, dropped repeated times, recovered bag, ignored
        topics).
    ignored : dict of str to str
        ``'<topic> (<type>)'`` -> why, for each topic of the bag whose messages cannot be
        decoded (not needed here; e.g. service events).
    """

    bag: Path
    name: str
    t: NDArray[np.float64]
    x: NDArray[np.float64]
    q: NDArray[np.float64] | None
    frame_poses: list[FramePoses]
    start_ns: int
    time_source: str
    state: str = 'complete'
    notes: list[str] = field(default_factory=list)
    ignored: dict[str, str] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.n else 0.0

    @property
    def data(self) -> NDArray[np.float64]:
        """Datapoints ``[t, x, y, z]`` (T, 4), or ``[t, x, y, z, qx, qy, qz, qw]`` (T, 8)."""
        return np.c_[self.t, self.x] if self.q is None else np.c_[self.t, self.x, self.q]

    def frames(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Task parameters ``A`` (T, P, 4, 4) and ``b`` (T, P, 4), frames in configured order."""
        positions = np.stack([f.position[f.index] for f in self.frame_poses], axis=1)
        rotations = np.stack([f.rotation[f.index] for f in self.frame_poses], axis=1)
        return task_frames_from_poses(positions, rotations, robot=False)

    def frame_pose(self, name: str, datapoint: int = 0,
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position (3,) and rotation (3, 3) of frame ``name`` at a datapoint (default the first).

        Raises
        ------
        KeyError
            If no frame has that name.
        """
        for f in self.frame_poses:
            if f.spec.name == name:
                i = int(f.index[datapoint])
                return f.position[i], f.rotation[i]
        raise KeyError(f'no task frame {name!r}; frames: '
                       f'{", ".join(f.spec.name for f in self.frame_poses)}')


def _first_line(exc: BaseException, limit: int) -> str:
    """``'<Type>: <first line of the message>'``, at most ``limit`` characters."""
    lines = str(exc).strip().splitlines()
    text = f'{type(exc).__name__}: {lines[0]}' if lines else type(exc).__name__
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _first_bad_time(bad: NDArray[np.bool_], times_ns: NDArray[np.int64], start_ns: int) -> str:
    i = int(np.flatnonzero(bad)[0])
    return f'{(times_ns[i] - start_ns) * 1e-9:.3f} s'


def load_demonstration(bag: str | os.PathLike[str], options: DemoOptions | None = None, *,
                       name: str | None = None) -> RecordedDemo:
    """Read one bag into a :class:`RecordedDemo`.

    Parameters
    ----------
    bag : path
        A bag folder or file.
    options : DemoOptions, optional
    name : str, optional
        Display name in messages (default: the path as given).

    Raises
    ------
    BagError
        With the reason the bag cannot be used (see the module docstring); ``str(exc)``
        starts with ``name``.
    """
    opts = options or DemoOptions()
    bag = Path(bag)
    label = name or os.fspath(bag)
    summary, tool, frame_series, notes, ignored = _read_poses(bag, label, opts)
    tool_t, frame_t, time_source = _times(tool, frame_series, label, opts, notes)
    start_ns, t, x, q = _datapoints(tool_t, tool, label, opts, notes)
    frame_poses = []
    for spec in opts.frames:
        if spec.fixed:
            frame_poses.append(FramePoses.fixed(spec, len(t)))
        else:
            frame_poses.append(_frame_poses(spec, frame_t[spec.topic], frame_series[spec.topic],
                                            start_ns, t, label))
    return RecordedDemo(bag=bag, name=label, t=t, x=x, q=q, frame_poses=frame_poses,
                        start_ns=start_ns, time_source=time_source, state=summary.state,
                        notes=notes, ignored=ignored)


def _read_poses(bag: Path, label: str, opts: DemoOptions,
                ) -> tuple[BagSummary, PoseSeries, dict[str, PoseSeries], list[str],
                           dict[str, str]]:
    """The bag's summary, the tool poses, each frame topic's poses, notes and ignored topics;
    BagError if a topic is missing or wrong."""
    objects = [f for f in opts.frames if not f.fixed]
    try:
        read = read_bag(bag, [opts.tool_pose_topic, *(f.topic for f in objects)])
    except BagError as exc:
        raise BagError(label, exc.reason, detail=exc.detail) from None
    summary = read.summary
    notes: list[str] = []
    if summary.state != 'complete':
        if not opts.use_incomplete_bags:
            raise BagError(label, f'{summary.note}; skipped (set use_incomplete_bags:=true to '
                                  'use it)',
                           detail=(f'{summary.detail}; ' if summary.detail else '')
                           + f'a complete copy: `python -m tp_gmm_nodes.bag_io recover '
                             f'{os.fspath(bag)}`')
        notes.append(summary.note)
    ignored = {f'{topic} ({summary.topics[topic].msgtype})': why
               for topic, why in summary.ignored.items()}
    notes += [f'ignored {topic}: {why}' for topic, why in ignored.items()]
    wanted = [(opts.tool_pose_topic, '', opts.pose_type, 'pose_type')]
    wanted += [(f.topic, f'frame {f.name}', opts.frame_pose_type, 'frame_pose_type')
               for f in objects]
    series = {}
    for topic, what, expected, which in wanted:
        info = summary.topics.get(topic)
        if info is None:
            listed = ', '.join(sorted(summary.topics)) or 'none'
            which_frame = f'{what}; ' if what else ''
            raise BagError(label, f'no topic {topic} in the bag ({which_frame}topics: {listed})')
        if info.msgtype != expected:
            raise BagError(label, f'{topic} has type {info.msgtype}, expected {expected} '
                                  f'(set {which})')
        msgs = read.topic(topic)
        if not msgs:
            raise BagError(label, f'no messages on {topic}' + (f' ({what})' if what else ''))
        try:
            series[topic] = poses_from_messages(msgs)
        except (AttributeError, TypeError, ValueError) as exc:
            # decoded with the definition the bag stores for that type name: another type
            raise BagError(label, f'messages on {topic} are not {expected}: the bag stores '
                                  f'another definition of it ({_first_line(exc, 60)})') from None
    tool = series.pop(opts.tool_pose_topic)
    return summary, tool, series, notes, ignored


def _times(tool: PoseSeries, frames: dict[str, PoseSeries], label: str, opts: DemoOptions,
           notes: list[str]) -> tuple[NDArray[np.int64], dict[str, NDArray[np.int64]], str]:
    """Times (ns) of the tool poses and of each frame topic's poses in the time source used,
    and that source."""
    time_source = opts.time_source
    every = [tool, *frames.values()]
    if time_source == 'header' and any(np.any(s.stamp_ns == 0) for s in every):
        time_source = 'bag'
        notes.append('zero header stamps: bag receive times used for every topic')

    def times(s: PoseSeries) -> NDArray[np.int64]:
        return s.stamp_ns if time_source == 'header' else s.bag_ns

    tool_t = times(tool)
    frame_t = {topic: times(s) for topic, s in frames.items()}
    for topic, ft in frame_t.items():
        gap = abs(float(np.median(ft)) - float(np.median(tool_t))) * 1e-9
        if gap > MAX_CLOCK_GAP:
            raise BagError(
                label,
                f'{time_source} times of {topic} and {opts.tool_pose_topic} are {gap:.3g} s '
                'apart (two different clocks, e.g. sim time and wall time?); '
                + ("set time_source:=bag" if time_source == 'header' else 'check the recording'),
            )
    return tool_t, frame_t, time_source


def _check_quaternions(q: NDArray[np.float64], times_ns: NDArray[np.int64], start_ns: int,
                       label: str, topic: str) -> None:
    """BagError if a quaternion of ``topic`` is not unit length (round-off aside)."""
    norms = np.linalg.norm(q, axis=1)
    bad = np.abs(norms - 1.0) > UNIT_TOLERANCE
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BagError(label, f'{int(bad.sum())} of {len(q)} poses on {topic} have a non-unit '
                              f'quaternion (norm {norms[i]:.4g} at '
                              f'{(times_ns[i] - start_ns) * 1e-9:.3f} s)')


def _continuous(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternions (T, 4) with each in the hemisphere of the previous one."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    flips = np.einsum('ij,ij->i', q[1:], q[:-1]) < 0
    sign = np.where(np.cumsum(np.r_[False, flips]) % 2 == 1, -1.0, 1.0)
    return q * sign[:, None]


def _resample_orientation(t: NDArray[np.float64], t_rec: NDArray[np.float64],
                          q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Continuous quaternions ``q`` at ``t_rec`` interpolated at ``t`` along the geodesics."""
    i = np.clip(np.searchsorted(t_rec, t, side='right') - 1, 0, len(t_rec) - 2)
    span = t_rec[i + 1] - t_rec[i]
    s = np.clip((t - t_rec[i]) / span, 0.0, 1.0)
    return _continuous(quat.exp_map(q[i], quat.log_map(q[i], q[i + 1]) * s[:, None]))


def _datapoints(tool_t: NDArray[np.int64], tool: PoseSeries, label: str, opts: DemoOptions,
                notes: list[str],
                ) -> tuple[int, NDArray[np.float64], NDArray[np.float64],
                           NDArray[np.float64] | None]:
    """Start time (ns), times (s), tool positions and orientations (None unless learned) of the
    datapoints: sorted, checked, resampled."""
    topic = opts.tool_pose_topic
    order = np.argsort(tool_t, kind='stable')
    if np.any(np.diff(order) != 1):
        notes.append(f'{topic}: poses out of time order were sorted')
    tool_t, pos, q = tool_t[order], tool.position[order], tool.quaternion[order]
    keep = np.r_[True, np.diff(tool_t) > 0]
    if not keep.all():
        notes.append(f'{topic}: {int((~keep).sum())} poses with a repeated time dropped')
        tool_t, pos, q = tool_t[keep], pos[keep], q[keep]
    start_ns = int(tool_t[0])
    bad = ~np.all(np.isfinite(pos), axis=1)
    if bad.any():
        raise BagError(label, f'{int(bad.sum())} of {len(pos)} poses on {topic} hold NaN or '
                              f'infinite positions (first at '
                              f'{_first_bad_time(bad, tool_t, start_ns)})')
    if opts.learn_orientation:
        bad = ~np.all(np.isfinite(q), axis=1)
        if bad.any():
            raise BagError(label, f'{int(bad.sum())} of {len(q)} poses on {topic} hold NaN or '
                                  f'infinite orientations (first at '
                                  f'{_first_bad_time(bad, tool_t, start_ns)})')
        _check_quaternions(q, tool_t, start_ns, label, topic)
        q = _continuous(q)
    duration = (int(tool_t[-1]) - start_ns) * 1e-9
    if duration <= 0:
        raise BagError(label, f'{len(tool_t)} tool pose(s) at one instant; a demonstration needs '
                              'poses over a positive duration')
    t_rec = (tool_t - start_ns) * 1e-9
    if opts.resample_rate > 0:
        t = np.arange(0.0, duration + 1e-9, 1.0 / opts.resample_rate)
        x = np.stack([np.interp(t, t_rec, pos[:, j]) for j in range(3)], axis=1)
        q = _resample_orientation(t, t_rec, q) if opts.learn_orientation else q
    else:
        t, x = t_rec, pos
    if len(t) < opts.min_demo_datapoints:
        how = (
            f'after resampling at {opts.resample_rate:g} Hz'
            if opts.resample_rate > 0
            else 'recorded'
        )
        raise BagError(label, f'only {len(t)} datapoints {how} over {duration:.3f} s '
                              f'(min_demo_datapoints={opts.min_demo_datapoints})')
    return start_ns, t, x, (q if opts.learn_orientation else None)


def _frame_poses(spec: FrameSpec, times_ns: NDArray[np.int64], series: PoseSeries,
                 start_ns: int, t: NDArray[np.float64], label: str) -> FramePoses:
    """The poses of an object frame that the datapoints use, by the frame's mode."""
    order = np.argsort(times_ns, kind='stable')
    times_ns = times_ns[order]
    pos, q = series.position[order], series.quaternion[order]
    bad = ~(np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(q), axis=1))
    if bad.any():
        raise BagError(label, f'frames with NaN: {int(bad.sum())} of {len(pos)} poses on '
                              f'{spec.topic} hold NaN or infinite values (first at '
                              f'{_first_bad_time(bad, times_ns, start_ns)})')
    _check_quaternions(q, times_ns, start_ns, label, spec.topic)
    if spec.mode == 'start':
        i = int(np.searchsorted(times_ns, start_ns, side='right')) - 1
        used = np.array([max(i, 0)])
        index = np.zeros(len(t), dtype=np.intp)
    else:
        abs_t = start_ns + np.round(t * 1e9).astype(np.int64)
        idx = np.clip(np.searchsorted(times_ns, abs_t, side='right') - 1, 0, None)
        used, index = np.unique(idx, return_inverse=True)
        index = index.astype(np.intp)
    rotations = np.stack([quaternion_to_rotation(v) for v in q[used]])
    return FramePoses(spec, pos[used].copy(), rotations, index)


@dataclass
class DemoSet:
    """The outcome of :func:`load_demonstrations`.

    ``demos`` are the usable demonstrations in bag order; ``rejected`` lists
    ``(name, reason)`` of each bag that is not used, the reason one line for people;
    ``details`` holds more about a rejected bag (name -> text, for the log) where there is.
    """

    demos: list[RecordedDemo]
    rejected: list[tuple[str, str]]
    details: dict[str, str] = field(default_factory=dict)

    @property
    def n_datapoints(self) -> int:
        return sum(d.n for d in self.demos)


def load_demonstrations(bags: Sequence[str | os.PathLike[str]], options: DemoOptions | None = None,
                        *,
                        name: Callable[[Path], str] | None = None) -> DemoSet:
    """Load every bag; collect the usable demonstrations and the reason for every other one.

    Parameters
    ----------
    bags : sequence of paths
    options : DemoOptions, optional
    name : callable, optional
        Display name of a bag path in messages (default: the path).
    """
    opts = options or DemoOptions()
    demos: list[tuple[int, RecordedDemo]] = []
    rejected: list[tuple[int, str, str]] = []
    details: dict[str, str] = {}
    for index, bag in enumerate(bags):
        bag = Path(bag)
        label = name(bag) if name else os.fspath(bag)
        try:
            demos.append((index, load_demonstration(bag, opts, name=label)))
        except BagError as exc:
            rejected.append((index, label, exc.reason))
            if exc.detail:
                details[label] = exc.detail
        except Exception as exc:    # whatever else one bag provokes: its reason, not the end
            rejected.append((index, label, f'cannot be read ({_first_line(exc, 120)})'))
            details[label] = traceback.format_exc()
    if opts.max_duration_ratio and len(demos) >= 2:
        durations = np.array([d.duration for _, d in demos])
        median = float(np.median(durations))
        ratio = opts.max_duration_ratio
        kept = []
        for index, d in demos:
            if d.duration > ratio * median or d.duration * ratio < median:
                factor = d.duration / median if d.duration > median else median / d.duration
                longer = 'longer' if d.duration > median else 'shorter'
                rejected.append((index, d.name,
                                 f'duration {d.duration:.2f} s is {factor:.1f}x {longer} than '
                                 f'the median {median:.2f} s of the {len(demos)} demonstrations '
                                 f'(max_duration_ratio={ratio:g})'))
            else:
                kept.append((index, d))
        demos = kept
    rejected.sort(key=lambda r: r[0])
    return DemoSet([d for _, d in demos], [(label, reason) for _, label, reason in rejected],
                   details)


def build_dataset(demos: Sequence[RecordedDemo],
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                             NDArray[np.int64]]:
    """Stack demonstrations: ``X`` (N, 4) or (N, 8) with orientation, ``A`` (N, P, 4, 4),
    ``b`` (N, P, 4), lengths (M,)."""
    if not demos:
        raise ValueError('no demonstration to build a dataset from')
    X = np.concatenate([d.data for d in demos])
    frames = [d.frames() for d in demos]
    A = np.concatenate([f[0] for f in frames])
    b = np.concatenate([f[1] for f in frames])
    return X, A, b, np.array([d.n for d in demos], dtype=np.int64)

