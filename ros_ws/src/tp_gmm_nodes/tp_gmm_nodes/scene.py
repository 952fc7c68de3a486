"""The live view's scene as Foxglove messages: pure functions from numpy arrays (no ROS import).

One definition of what the view shows and on which channel (:data:`CHANNELS`), used by the
``live_view`` node (live over Foxglove's WebSocket protocol and into an mcap file), by the
layout file ``docs/foxglove_layout.json`` and by the picture of the README
(:mod:`tp_gmm_nodes.scene_picture`). Every builder takes arrays and returns a message of
:mod:`foxglove.messages` (encoded as protobuf by the SDK):

* task frames as axes with their names (:func:`frame_axes`) and as transforms
  (:func:`frame_transforms`);
* the Gaussians of the current Eq. 5 products as one-sigma ellipsoids (centres the means,
  axes the eigenvectors of the spatial covariances, diameters ``2 n_std sqrt(eigenvalue)``),
  coloured by their activation ``h_k(t)`` at the movement time (:func:`activations`,
  :func:`gaussian_ellipsoids`);
* the retrieved path, bold ahead of the movement time and faint behind (:func:`path_lines`);
* the commanded attractor with its stiffness as an ellipsoid (axes the eigenvectors of ``K``,
  diameters proportional to its eigenvalues, :func:`attractor_entity`);
* the measured tool path behind, in segments that expire (:func:`trail_segment`);
* demonstrations as faint lines, task objects, the arm's links (:func:`primitives_entity`);
* the tracking figures the layout plots (:func:`tracking_record`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from foxglove.messages import (
    Color,
    CylinderPrimitive,
    Duration,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core import GaussianMixture
from tp_gmm_core.frames import rotation_to_quaternion

__all__ = [
    'CHANNELS',
    'TRACKING_SCHEMA',
    'ChannelSpec',
    'Primitive',
    'activation_colour',
    'activations',
    'attractor_entity',
    'clear_update',
    'ellipsoid_axes',
    'frame_axes',
    'frame_transforms',
    'gaussian_ellipsoids',
    'log_message',
    'path_lines',
    'pose_in_frame',
    'pose_quaternion',
    'primitives_entity',
    'scene_update',
    'stiffness_axes',
    'timestamp',
    'trail_segment',
    'tracking_record',
]


class ChannelSpec(NamedTuple):
    """A channel of the view: its topic and what it carries (``scene``: SceneUpdate,
    ``transforms``: FrameTransforms, ``pose``: PoseInFrame, ``log``: Log, ``json``: a JSON
    object)."""

    topic: str
    kind: str


CHANNELS: dict[str, ChannelSpec] = {
    'transforms': ChannelSpec('/tp_gmm_view/tf', 'transforms'),
    'frames': ChannelSpec('/tp_gmm_view/task_frames', 'scene'),
    'gaussians': ChannelSpec('/tp_gmm_view/gaussians', 'scene'),
    'path': ChannelSpec('/tp_gmm_view/path', 'scene'),
    'attractor': ChannelSpec('/tp_gmm_view/attractor', 'scene'),
    'tool_path': ChannelSpec('/tp_gmm_view/tool_path', 'scene'),
    'demonstrations': ChannelSpec('/tp_gmm_view/demonstrations', 'scene'),
    'objects': ChannelSpec('/tp_gmm_view/objects', 'scene'),
    'robot': ChannelSpec('/tp_gmm_view/robot', 'scene'),
    'tool_pose': ChannelSpec('/tp_gmm_view/tool_pose', 'pose'),
    'tracking': ChannelSpec('/tp_gmm_view/tracking', 'json'),
    'stats': ChannelSpec('/tp_gmm_view/stats', 'json'),
    'log': ChannelSpec('/tp_gmm_view/log', 'log'),
}
"""Every channel of the view by key; the layout file and the tests read the topics here."""

TRACKING_SCHEMA: dict[str, Any] = {
    'type': 'object',
    'title': 'tp_gmm_view.Tracking',
    'properties': {
        'movement': {'type': 'integer', 'description': 'movements since the view started'},
        't': {'type': 'number', 'description': 'movement time (s)'},
        'position_error_m': {'type': 'number',
                             'description': '|commanded attractor - measured tool| (m)'},
        'orientation_error_deg': {'type': 'number',
                                  'description': 'angle between the commanded and the '
                                                 'measured tool orientation (deg)'},
        'stiffness_min_n_per_m': {'type': 'number', 'description': 'smallest eigenvalue of K'},
        'stiffness_mid_n_per_m': {'type': 'number', 'description': 'middle eigenvalue of K'},
        'stiffness_max_n_per_m': {'type': 'number', 'description': 'largest eigenvalue of K'},
    },
}
"""JSON schema of the ``tracking`` channel (what the layout's plots read)."""

_AXIS_COLOURS = ((0.9, 0.15, 0.15), (0.15, 0.75, 0.15), (0.15, 0.35, 0.95))


class Primitive(NamedTuple):
    """A solid in the base frame: ``kind`` ``sphere``, ``cylinder`` (axis z) or ``line``;
    ``pose`` (4, 4); ``size`` (3,) diameters / bounding box (a line: unused); ``rgba``;
    ``points`` (N, 3) for a line."""

    kind: str
    pose: NDArray[np.float64]
    size: NDArray[np.float64]
    rgba: tuple[float, float, float, float]
    points: NDArray[np.float64] | None = None


def timestamp(seconds: float) -> Timestamp:
    """A Foxglove timestamp of ``seconds`` (>= 0) on the node's clock."""
    sec = int(math.floor(seconds))
    return Timestamp(sec, int(round((seconds - sec) * 1e9)) % 1_000_000_000)


def _vector(v: ArrayLike) -> Vector3:
    x, y, z = (float(c) for c in np.asarray(v, dtype=float))
    return Vector3(x=x, y=y, z=z)


def _pose(position: ArrayLike, rotation: ArrayLike | None = None) -> Pose:
    q = np.array([0.0, 0.0, 0.0, 1.0]) if rotation is None else \
        rotation_to_quaternion(rotation, validate=False)
    qx, qy, qz, qw = (float(c) for c in q)
    return Pose(position=_vector(position), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def _colour(rgba: Sequence[float]) -> Color:
    r, g, b, a = (float(c) for c in rgba)
    return Color(r=r, g=g, b=b, a=a)


def _points(points: ArrayLike) -> list[Point3]:
    return [Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in np.asarray(points, float)]


def scene_update(entities: Sequence[SceneEntity]) -> SceneUpdate:
    return SceneUpdate(entities=list(entities))


def clear_update(stamp: float) -> SceneUpdate:
    """Delete every entity of the channel it is sent on (a new movement's path behind)."""
    return SceneUpdate(deletions=[SceneEntityDeletion(timestamp=timestamp(stamp),
                                                      type=SceneEntityDeletionType.All)])


def ellipsoid_axes(covariance: ArrayLike, n_std: float = 1.0
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Principal axes of a 3x3 covariance: a proper rotation (3, 3) whose columns are its
    eigenvectors (ascending eigenvalues; the last one flipped if needed so that det = +1) and
    the ellipsoid's diameters ``2 n_std sqrt(eigenvalue)`` (3,)."""
    values, vectors = np.linalg.eigh(np.asarray(covariance, dtype=float))
    if np.linalg.det(vectors) < 0:
        vectors = vectors * np.array([1.0, 1.0, -1.0])
    return vectors, 2.0 * n_std * np.sqrt(np.maximum(values, 0.0))


def stiffness_axes(stiffness: ArrayLike, scale: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Principal axes of a stiffness ``K`` (3, 3) (proper rotation, ascending eigenvalues) and
    the diameters ``scale * eigenvalue`` (m per N/m): stiffer directions are longer."""
    values, vectors = np.linalg.eigh(np.asarray(stiffness, dtype=float))
    if np.linalg.det(vectors) < 0:
        vectors = vectors * np.array([1.0, 1.0, -1.0])
    return vectors, scale * np.maximum(values, 0.0)


def activations(weights: ArrayLike, means: ArrayLike, covariances: ArrayLike,
                t: float | None) -> NDArray[np.float64]:
    """``h_k(t)`` of Eq. 3 (the GMR responsibilities of the products at time ``t``), (K,).

    ``means`` (K, D) and ``covariances`` (K, D', D') hold time first (a pose model's tangent
    covariances too); ``t`` None gives the weights (no movement running).
    """
    w = np.asarray(weights, dtype=float)
    if t is None:
        return w
    mu = np.asarray(means, dtype=float)[:, :4]
    cov = np.asarray(covariances, dtype=float)[:, :4, :4]
    return GaussianMixture(w, mu, cov, validate=False).conditional_mixture([0], t).weights


def activation_colour(level: float) -> tuple[float, float, float, float]:
    """RGBA of a component at activation ``level`` in [0, 1] (relative to the most active):
    faint blue for idle components, opaque orange for the active one."""
    a = float(np.clip(level, 0.0, 1.0))
    idle, active = np.array([0.2, 0.45, 1.0]), np.array([1.0, 0.45, 0.05])
    r, g, b = idle + a * (active - idle)
    return float(r), float(g), float(b), 0.2 + 0.55 * a


def gaussian_ellipsoids(means: ArrayLike, covariances: ArrayLike, activation: ArrayLike, *,
                        frame_id: str, stamp: float, n_std: float = 1.0) -> SceneEntity:
    """One entity ``gaussians``: a sphere per component at ``means`` (K, 3) with the axes of
    ``covariances`` (K, 3, 3), coloured by ``activation`` (K,)."""
    mu = np.asarray(means, dtype=float)
    act = np.asarray(activation, dtype=float)
    top = max(float(act.max()), 1e-12) if act.size else 1.0
    spheres = []
    for m, c, a in zip(mu, np.asarray(covariances, dtype=float), act):
        axes, size = ellipsoid_axes(c, n_std)
        spheres.append(SpherePrimitive(pose=_pose(m, axes), size=_vector(size),
                                       color=_colour(activation_colour(a / top))))
    return SceneEntity(timestamp=timestamp(stamp), frame_id=frame_id, id='gaussians',
                       spheres=spheres)


def frame_axes(names: Sequence[str], positions: ArrayLike, rotations: ArrayLike, *,
               frame_id: str, stamp: float, length: float = 0.1) -> SceneEntity:
    """One entity ``task_frames``: red/green/blue axes of ``length`` (m) and the name of each
    frame at ``positions`` (P, 3) with ``rotations`` (P, 3, 3)."""
    lines, texts = [], []
    for name, p, R in zip(names, np.asarray(positions, float), np.asarray(rotations, float)):
        for axis, rgb in enumerate(_AXIS_COLOURS):
            lines.append(LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.006,
                                       points=_points([p, p + length * R[:, axis]]),
                                       color=_colour((*rgb, 1.0))))
        texts.append(TextPrimitive(pose=_pose(p + np.array([0.0, 0.0, 0.03])), billboard=True,
                                   font_size=14.0, scale_invariant=True,
                                   color=_colour((1.0, 1.0, 1.0, 1.0)), text=name))
    return SceneEntity(timestamp=timestamp(stamp), frame_id=frame_id, id='task_frames',
                       lines=lines, texts=texts)


def frame_transforms(names: Sequence[str], positions: ArrayLike, rotations: ArrayLike, *,
                     parent: str, stamp: float) -> FrameTransforms:
    """``parent`` -> ``tp_gmm/<name>`` for every frame (the 3D panel draws them as axes)."""
    out = []
    for name, p, R in zip(names, np.asarray(positions, float), np.asarray(rotations, float)):
        out.append(FrameTransform(timestamp=timestamp(stamp), parent_frame_id=parent,
                                  child_frame_id=f'tp_gmm/{name}', translation=_vector(p),
                                  rotation=pose_quaternion(R)))
    return FrameTransforms(transforms=out)


def pose_quaternion(rotation: ArrayLike) -> Quaternion:
    qx, qy, qz, qw = (float(c) for c in rotation_to_quaternion(rotation, validate=False))
    return Quaternion(x=qx, y=qy, z=qz, w=qw)


def pose_in_frame(position: ArrayLike, quaternion: ArrayLike, *, frame_id: str,
                  stamp: float) -> PoseInFrame:
    """A pose (the measured tool) as the 3D panel and the plots read it."""
    qx, qy, qz, qw = (float(c) for c in np.asarray(quaternion, dtype=float))
    return PoseInFrame(timestamp=timestamp(stamp), frame_id=frame_id,
                       pose=Pose(position=_vector(position),
                                 orientation=Quaternion(x=qx, y=qy, z=qz, w=qw)))


def _line(points: ArrayLike, rgba: Sequence[float], thickness: float) -> LinePrimitive:
    return LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=thickness,
                         scale_invariant=True, points=_points(points), color=_colour(rgba))


def path_lines(points: ArrayLike, index: int | None, *, frame_id: str,
               stamp: float) -> SceneEntity:
    """One entity ``path``: the retrieved path (N, 3), bold from point ``index`` on (the
    movement time; None: no movement, all bold) and faint before it."""
    pts = np.asarray(points, dtype=float)
    i = 0 if index is None else int(np.clip(index, 0, max(len(pts) - 1, 0)))
    lines = []
    if i > 0:
        lines.append(_line(pts[:i + 1], (0.1, 0.85, 0.9, 0.35), 2.0))
    if len(pts) - i >= 2:
        lines.append(_line(pts[i:], (0.1, 0.85, 0.9, 1.0), 5.0))
    return SceneEntity(timestamp=timestamp(stamp), frame_id=frame_id, id='path', lines=lines)


def attractor_entity(position: ArrayLike, stiffness: ArrayLike, *, frame_id: str, stamp: float,
                     scale: float = 1e-4) -> SceneEntity:
    """One entity ``attractor``: a small sphere at the commanded ``position`` (3,) and the
    stiffness ellipsoid of ``stiffness`` (3, 3) around it (:func:`stiffness_axes`)."""
    axes, size = stiffness_axes(stiffness, scale)
    spheres = [SpherePrimitive(pose=_pose(position), size=_vector([0.015] * 3),
                               color=_colour((1.0, 0.1, 0.6, 1.0))),
               SpherePrimitive(pose=_pose(position, axes), size=_vector(size),
                               color=_colour((1.0, 0.1, 0.6, 0.25)))]
    return SceneEntity(timestamp=timestamp(stamp), frame_id=frame_id, id='attractor',
                       spheres=spheres)


def trail_segment(index: int, points: ArrayLike, *, frame_id: str, stamp: float,
                  lifetime: float) -> SceneEntity:
    """Entity ``tool_path/<index>``: measured tool positions (N, 3) that expire after
    ``lifetime`` s, so the path behind stays bounded without ever being sent again."""
    sec = int(lifetime)
    return SceneEntity(timestamp=timestamp(stamp), frame_id=frame_id, id=f'tool_path/{index}',
                       lifetime=Duration(sec, int((lifetime - sec) * 1e9)),
                       lines=[_line(points, (1.0, 0.85, 0.1, 0.9), 3.0)])


def primitives_entity(entity_id: str, primitives: Sequence[Primitive], *, frame_id: str,
                      stamp: float) -> SceneEntity:
    """One entity of solids and lines in the base frame (the arm's links, objects,
    demonstrations)."""
    spheres, cylinders, lines = [], [], []
    for p in primitives:
        pose = _pose(p.pose[:3, 3], p.pose[:3, :3])
        if p.kind == 'sphere':
            spheres.append(SpherePrimitive(pose=pose, size=_vector(p.size), color=_colour(p.rgba)))
        elif p.kind == 'cylinder':
            cylinders.append(CylinderPrimitive(pose=pose, size=_vector(p.size), bottom_scale=1.0,
                                               top_scale=1.0, color=_colour(p.rgba)))
        elif p.kind == 'line' and p.points is not None and len(p.points) >= 2:
            lines.append(_line(p.points, p.rgba, 1.5))
    return SceneEntity(timestamp=timestamp(stamp), frame_id=frame_id, id=entity_id,
                       spheres=spheres, cylinders=cylinders, lines=lines)


def _angle_deg(q1: ArrayLike, q2: ArrayLike) -> float:
    a = np.asarray(q1, dtype=float)
    b = np.asarray(q2, dtype=float)
    dot = abs(float(a @ b)) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-12)
    return math.degrees(2.0 * math.acos(min(1.0, dot)))


def tracking_record(attractor: ArrayLike, attractor_quaternion: ArrayLike, stiffness: ArrayLike,
                    tool_position: ArrayLike | None, tool_quaternion: ArrayLike | None, *,
                    t: float, movement: int) -> dict[str, float | int]:
    """The ``tracking`` channel's message: position and orientation error of the measured tool
    against the commanded attractor, and the stiffness eigenvalues (ascending, N/m)."""
    k = np.linalg.eigvalsh(np.asarray(stiffness, dtype=float))
    out: dict[str, float | int] = {'movement': int(movement), 't': float(t),
                                   'stiffness_min_n_per_m': float(k[0]),
                                   'stiffness_mid_n_per_m': float(k[1]),
                                   'stiffness_max_n_per_m': float(k[2])}
    if tool_position is not None:
        out['position_error_m'] = float(np.linalg.norm(np.asarray(attractor, float)
                                                       - np.asarray(tool_position, float)))
    if tool_quaternion is not None:
        out['orientation_error_deg'] = _angle_deg(attractor_quaternion, tool_quaternion)
    return out


_LEVELS: Mapping[str, LogLevel] = {'info': LogLevel.Info, 'warning': LogLevel.Warning,
                                   'error': LogLevel.Error}


def log_message(level: str, text: str, *, stamp: float, name: str = 'live_view') -> Log:
    """A Log message (the Log panel) of ``level`` ``info``, ``warning`` or ``error``."""
    return Log(timestamp=timestamp(stamp), level=_LEVELS.get(level, LogLevel.Info), message=text,
               name=name)
