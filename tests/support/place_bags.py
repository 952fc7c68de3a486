"""Bags of the three-frame approach-and-place task, recorded by the demo recorder's logic.

A :class:`tp_gmm_core.tasks.PlaceDemonstration` becomes a bag written by
:class:`tp_gmm_nodes.recording.Recorder` (so by the project's bag writer,
:class:`tp_gmm_nodes.bag_io.DemoBagWriter`), with its own topic names: the tool pose (its
orientation included) at the demonstration's rate, the object's and the target's poses at a
detector's rate. The recorder is configured as a user would for a new task (its ``topics``),
from :class:`tp_gmm_nodes.recording.RecorderConfig`.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from tp_gmm_core.tasks import PlaceDemonstration, TablePose
from tp_gmm_nodes.bag_io import default_typestore
from tp_gmm_nodes.recording import Recorder, RecorderConfig

__all__ = ['PLACE_TOPICS', 'START_NS', 'pose_cdr', 'record_place_bag']

PLACE_TOPICS = {'tool': '/arm/tool_pose', 'object': '/fixture/pose', 'target': '/target/pose'}
"""The task's own topic names (none of the dough task's)."""
START_NS = 1_700_000_000_000_000_000
POSE = 'geometry_msgs/msg/PoseStamped'

Motion = Callable[[float], TablePose]
"""``motion(t)``: where a frame is ``t`` seconds into the demonstration."""


def pose_cdr(stamp_ns: int, position: Sequence[float], quaternion: Sequence[float]) -> bytes:
    """A serialized ``geometry_msgs/msg/PoseStamped`` in ``wam_base``."""
    ts = default_typestore()
    T = ts.types
    msg = T[POSE](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=int(stamp_ns // 1_000_000_000),
                                                   nanosec=int(stamp_ns % 1_000_000_000)),
            frame_id='wam_base'),
        pose=T['geometry_msgs/msg/Pose'](
            position=T['geometry_msgs/msg/Point'](x=float(position[0]), y=float(position[1]),
                                                  z=float(position[2])),
            orientation=T['geometry_msgs/msg/Quaternion'](
                x=float(quaternion[0]), y=float(quaternion[1]), z=float(quaternion[2]),
                w=float(quaternion[3]))))
    return ts.serialize_cdr(msg, POSE)


def record_place_bag(root: str | os.PathLike[str], demo: PlaceDemonstration, *,
                     bag_dir: str = 'bags', frame_rate: float = 10.0,
                     topics: dict[str, str] | None = None,
                     leave_out: Sequence[str] = (), flip_every_other: bool = False,
                     motions: dict[str, Motion] | None = None) -> Path:
    """Record ``demo`` into a new bag of ``<root>/<bag_dir>``; returns the bag's path.

    Parameters
    ----------
    topics : dict, optional
        ``{'tool', 'object', 'target'}`` -> topic (default :data:`PLACE_TOPICS`).
    leave_out : sequence of str
        Keys of topics that get no publisher (the recorder never subscribes to them).
    flip_every_other : bool
        Negate every other tool quaternion (the same orientations: a driver free to send
        either sign).
    motions : dict, optional
        ``'object'`` / ``'target'`` -> ``motion(t)``: that frame moves during the
        demonstration (default: where the demonstration's situation puts it).
    """
    names = {**PLACE_TOPICS, **(topics or {})}
    config = RecorderConfig.from_mapping({'data_root': os.fspath(root), 'bag_dir': bag_dir,
                                          'topics': list(names.values())})
    rec = Recorder(config.bag_dir, data_root=config.data_root, topics=config.topics)
    for key, topic in names.items():
        if key not in leave_out:
            rec.add_topic(topic, POSE)
    events = []
    t_ns = START_NS + np.round(demo.t * 1e9).astype(np.int64)
    q = demo.q * np.where(np.arange(len(demo.t)) % 2 == 1, -1.0, 1.0)[:, None] \
        if flip_every_other else demo.q
    for i, stamp in enumerate(t_ns):
        events.append((int(stamp), names['tool'], pose_cdr(int(stamp), demo.x[i], q[i])))
    fixed = {'object': demo.situation.obj, 'target': demo.situation.target}
    for key, pose in fixed.items():
        motion = (motions or {}).get(key, lambda t, pose=pose: pose)
        for t in np.arange(0.0, demo.t[-1] + 1e-9, 1.0 / frame_rate):
            stamp = START_NS + int(round(t * 1e9))
            at = motion(float(t))
            events.append((stamp, names[key], pose_cdr(stamp, at.position, at.quaternion)))
    events.sort(key=lambda e: e[0])
    ok, message = rec.start(START_NS)
    assert ok, message
    path = rec.current
    for stamp, topic, data in events:
        rec.on_message(topic, data, stamp)
    ok, message = rec.stop()
    assert ok, message
    return path
