"""One bag into one demonstration (:func:`load_demonstration`): its poses read, checked,
resampled and put in the task frames."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core import quaternion as quat
from tp_gmm_core.frames import quaternion_to_rotation

from ..bag_io import BagError, BagSummary, read_bag
from ..task_layout import FrameSpec
from .options import MAX_CLOCK_GAP, UNIT_TOLERANCE, DemoOptions
from .poses import FramePoses, PoseSeries, RecordedDemo, poses_from_messages

__all__ = [
    'load_demonstration',
]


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
