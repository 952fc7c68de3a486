"""Bags of synthetic dough-rolling demonstrations (``tp_gmm_core.tasks``), as a robot would record
them.

For the tests and the fault suite: a :class:`tp_gmm_core.tasks.Demonstration` becomes a
rosbag2 bag with the tool pose at the demonstration's rate, the dough pose at the camera
rate and optionally joint states, written with plain ``rosbags`` (the same files
``ros2 bag record`` produces: mcap or sqlite3, metadata version 9, header stamps set).
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tp_gmm_core.frames import rotation_to_quaternion
from tp_gmm_core.tasks import Demonstration, Dough, dough_rolling_demo
from tp_gmm_nodes.bag_io import default_typestore

from rosbag2_record import ExtraTopic, restore_rosbag2_definitions

__all__ = ['DEFAULT_START_NS', 'make_demos', 'write_demo_bag']

DEFAULT_START_NS = 1_700_000_000_000_000_000


def make_demos(n: int, *, seed: int = 0, duration: float = 4.0, rate: float = 100.0,
               variability: float = 1.0) -> list[Demonstration]:
    """``n`` demonstrations for doughs spread over the worktop (seeded)."""
    rng = np.random.default_rng(seed)
    demos = []
    for _i in range(n):
        dough = Dough(x=0.55 + 0.05 * rng.uniform(-1, 1), y=0.15 * rng.uniform(-1, 1),
                      yaw=np.pi / 3 * rng.uniform(-1, 1))
        demos.append(dough_rolling_demo(dough, rng=rng, duration=duration, rate=rate,
                                        variability=variability))
    return demos


def _stamp(ts: object, ns: int) -> object:
    Time = ts.types['builtin_interfaces/msg/Time']  # type: ignore[attr-defined]
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _pose_msg(ts: object, msgtype: str, stamp_ns: int, frame: str, p: Sequence[float],
              q: Sequence[float]) -> object:
    T = ts.types  # type: ignore[attr-defined]
    header = T['std_msgs/msg/Header'](stamp=_stamp(ts, stamp_ns), frame_id=frame)
    quat = T['geometry_msgs/msg/Quaternion'](x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                             w=float(q[3]))
    if msgtype == 'geometry_msgs/msg/TransformStamped':
        tr = T['geometry_msgs/msg/Transform'](
            translation=T['geometry_msgs/msg/Vector3'](x=float(p[0]), y=float(p[1]),
                                                       z=float(p[2])),
            rotation=quat)
        return T[msgtype](header=header, child_frame_id='tool', transform=tr)
    pose = T['geometry_msgs/msg/Pose'](
        position=T['geometry_msgs/msg/Point'](x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=quat)
    if msgtype == 'geometry_msgs/msg/PoseWithCovarianceStamped':
        return T[msgtype](header=header, pose=T['geometry_msgs/msg/PoseWithCovariance'](
            pose=pose, covariance=np.zeros(36)))
    return T[msgtype](header=header, pose=pose)


def write_demo_bag(path: str | os.PathLike[str], demo: Demonstration, *, storage: str = 'mcap',
                   tool_pose_topic: str = '/wam/tool_pose',
                   dough_pose_topic: str | None = '/dough/pose',
                   pose_type: str = 'geometry_msgs/msg/PoseStamped', dough_rate: float = 15.0,
                   start_ns: int = DEFAULT_START_NS, joint_states: bool = False,
                   header_stamps: bool = True, nan_tool_indices: Sequence[int] = (),
                   nan_dough: bool = False, dough_delay: float = 0.0,
                   dough_stamp_offset: float = 0.0,
                   extra_topics: Sequence[ExtraTopic] = ()) -> Path:
    """Write ``demo`` as a bag at ``path`` (must not exist); returns the path.

    Parameters
    ----------
    storage : {'mcap', 'sqlite3'}
    tool_pose_topic, dough_pose_topic : str
        Topic names; ``dough_pose_topic=None`` leaves the dough topic out.
    pose_type : str
        Type of both pose topics.
    dough_rate : float
        Dough poses per second (the detector's camera rate), over the whole demonstration.
    start_ns : int
        Time of the first tool pose (header stamp and bag timestamp).
    joint_states : bool
        Add ``/wam/joint_states`` (7 joints) at the tool pose rate.
    header_stamps : bool
        False leaves every header stamp at zero (an unstamped driver).
    nan_tool_indices : sequence of int
        Tool poses whose position is NaN.
    nan_dough : bool
        Make the second dough pose NaN.
    dough_delay : float
        Seconds after the start before the first dough pose.
    dough_stamp_offset : float
        Seconds added to the dough poses' header stamps only (a detector on another clock).
    extra_topics : sequence of ExtraTopic
        Further topics stored as rosbag2 stores them (:mod:`rosbag2_record`), their messages
        spread over the demonstration.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    ts = default_typestore()
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[storage]
    path = Path(path)
    t_ns = start_ns + np.round(demo.t * 1e9).astype(np.int64)
    x = np.array(demo.x, dtype=np.float64)
    for i in nan_tool_indices:
        x[i] = np.nan
    q_tool = (1.0, 0.0, 0.0, 0.0)
    q_dough = rotation_to_quaternion(demo.dough.rotation)
    events: list[tuple[int, str, bytes]] = []
    for tn, p in zip(t_ns, x):
        msg = _pose_msg(ts, pose_type, int(tn) if header_stamps else 0, 'wam_base', p, q_tool)
        events.append((int(tn), tool_pose_topic, ts.serialize_cdr(msg, pose_type)))
    if dough_pose_topic is not None:
        n_dough = max(1, int(np.floor((demo.t[-1] - dough_delay) * dough_rate)) + 1)
        for j in range(n_dough):
            tn = start_ns + int(round((dough_delay + j / dough_rate) * 1e9))
            p = demo.dough.position.copy()
            if nan_dough and j == min(1, n_dough - 1):
                p[:] = np.nan
            stamp = tn + int(round(dough_stamp_offset * 1e9))
            msg = _pose_msg(ts, pose_type, stamp if header_stamps else 0, 'wam_base', p, q_dough)
            events.append((tn, dough_pose_topic, ts.serialize_cdr(msg, pose_type)))
    if joint_states:
        JS = ts.types['sensor_msgs/msg/JointState']
        names = [f'wam_j{i}' for i in range(1, 8)]
        for tn in t_ns:
            phase = (int(tn) - start_ns) * 1e-9
            msg = JS(header=ts.types['std_msgs/msg/Header'](stamp=_stamp(ts, int(tn)),
                                                            frame_id=''),
                     name=names, position=np.sin(phase + np.arange(7.0)), velocity=np.zeros(7),
                     effort=np.zeros(7))
            events.append((int(tn), '/wam/joint_states', ts.serialize_cdr(msg,
                                                                          'sensor_msgs/msg/JointState')))
    for extra in extra_topics:
        span = int(t_ns[-1]) - start_ns
        n = len(extra.messages)
        events += [(start_ns + span * (k + 1) // (n + 1), extra.topic, data)
                   for k, data in enumerate(extra.messages)]
    events.sort(key=lambda e: e[0])
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, msgtype in ((tool_pose_topic, pose_type), (dough_pose_topic, pose_type),
                               ('/wam/joint_states', 'sensor_msgs/msg/JointState')):
            if topic is None or (topic == '/wam/joint_states' and not joint_states):
                continue
            conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
        for extra in extra_topics:
            conns[extra.topic] = writer.add_connection(extra.topic, extra.msgtype,
                                                       msgdef=extra.definition,
                                                       rihs01=extra.digest)
        for tn, topic, data in events:
            writer.write(conns[topic], tn, data)
    if extra_topics:
        restore_rosbag2_definitions(path, storage, extra_topics)
    return path
