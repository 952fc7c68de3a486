"""Poses as read from a bag (:class:`PoseSeries`, :class:`FramePoses`) and one demonstration
ready to train on (:class:`RecordedDemo`)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core.frames import task_frames_from_poses

from ..bag_io import BagMessage
from ..task_layout import FrameSpec

__all__ = [
    'FramePoses',
    'poses_from_messages',
    'PoseSeries',
    'RecordedDemo',
]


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
