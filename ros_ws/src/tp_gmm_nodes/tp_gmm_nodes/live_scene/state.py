"""The scene at one instant, built from the inputs (:class:`SceneState`)."""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tp_gmm_runtime.messages import decode_impedance, decode_products, pose_to_arrays

from .. import scene
from ..reproduction import TaskFrames, model_duration
from ..urdf_model import RobotModel
from .inputs import _REFRESH, Events, LiveViewConfig, _Movement, demonstration_paths

__all__ = [
    'SceneState',
]


@dataclass
class SceneState:
    """The current scene from the inputs; see the module docstring.

    Parameters
    ----------
    config : LiveViewConfig
    robot : RobotModel, optional
        The arm's links; None: the tool only.
    demonstrations : callable, optional
        ``(model, data_root) -> (paths, sentence)`` (default :func:`demonstration_paths`).
    """

    config: LiveViewConfig
    robot: RobotModel | None = None
    demonstrations: Callable[[Any, Path], tuple[list[Any], str]] = demonstration_paths
    frames: TaskFrames = field(init=False)
    model: Any = None
    products: Any = None
    path: NDArray[np.float64] | None = None
    command: Any = None
    tool: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    joints: dict[str, float] = field(default_factory=dict)
    object_size: NDArray[np.float64] | None = None
    demo_paths: list[NDArray[np.float64]] = field(default_factory=list)
    movement: _Movement = field(default_factory=_Movement)
    _dirty: set[str] = field(default_factory=set)
    _segments: int = 0
    _trail_movement: int = 0
    _last_sample: NDArray[np.float64] | None = None
    _refreshed: float = -math.inf

    def __post_init__(self) -> None:
        self.frames = TaskFrames(0.0, 0.0, frames=self.config.frames)

    def mark(self, keys: Iterable[str]) -> None:
        """Send these channels' scene again at the next update (a client subscribed)."""
        self._dirty.update(keys)

    # ---------------------------------------------------------------- inputs
    def take(self, slots: Mapping[str, Any], status: Iterable[str], now: float) -> Events:
        """Decode what the inbox handed over; returns ``(level, text)`` events to log."""
        events: Events = []
        for text in status:
            self.movement.status(text, now)
            self._dirty.update(('gaussians', 'path'))
        for key, msg in slots.items():
            try:
                events += self._take(key, msg)
            except ValueError as exc:         # a bad message: said once, the scene keeps the last
                events.append(('warning', f'ignored a message on {key}: {exc}'))
        return events

    def _take(self, key: str, msg: Any) -> Events:
        if key.startswith('frame:'):
            position, quaternion = pose_to_arrays(msg)
            self.frames.update(position, quaternion, key[len('frame:'):])
            self._dirty.update(('frames', 'objects'))
            return []
        handler = getattr(self, f'_take_{key}')
        return handler(msg)

    def _take_model(self, msg: Any) -> Events:
        from tp_gmm_core import load_model
        self.model = load_model(bytes(msg.data))
        paths, sentence = self.demonstrations(self.model, Path(self.config.data_root))
        self.demo_paths = paths
        self._dirty.update(('demonstrations', 'path'))
        return [('info', f'model {self.model.model_type} K={self.model.dims[0]}; {sentence}')]

    def _take_products(self, msg: Any) -> Events:
        first = self.products is None
        self.products = decode_products(msg)
        self._dirty.add('gaussians')
        if first:
            return [('info', f'products of K={len(self.products.weights)} components '
                             f'({self.products.kind} model) shown as {self.config.n_std:g}-sigma '
                             'ellipsoids')]
        return []

    def _take_path(self, msg: Any) -> Events:
        pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                        for p in msg.poses], dtype=float).reshape(-1, 3)
        self.path = pts if np.all(np.isfinite(pts)) else None
        self._dirty.add('path')
        return []

    def _take_command(self, msg: Any) -> Events:
        cmd = decode_impedance(msg)
        # an impedance_v1 command leaves the v2-only fields None
        if not all(np.all(np.isfinite(v)) for v in cmd if v is not None):
            raise ValueError('the command holds NaN or infinite values')
        self.command = cmd
        self._dirty.update(('attractor', 'tracking'))
        return []

    def _take_tool(self, msg: Any) -> Events:
        self.tool = pose_to_arrays(msg)
        self._dirty.add('tool_pose')
        return []

    def _take_joints(self, msg: Any) -> Events:
        self.joints = {str(n): float(v) for n, v in zip(msg.name, msg.position)
                       if math.isfinite(v)}
        self._dirty.add('robot')
        return []

    def _take_object_size(self, msg: Any) -> Events:
        self.object_size = np.array([msg.vector.x, msg.vector.y, msg.vector.z], dtype=float)
        self._dirty.add('objects')
        return []

    # -------------------------------------------------------------- messages
    def update(self, slots: Mapping[str, Any], status: Iterable[str], samples: NDArray[np.float64],
               now: float) -> tuple[list[tuple[str, Any]], Events]:
        """Take the inputs and build what changed: ``[(channel key, message)]`` and events."""
        events = self.take(slots, status, now)
        if now - self._refreshed >= _REFRESH:
            self._refreshed = now
            self._dirty.update(('frames', 'gaussians', 'path', 'demonstrations', 'objects',
                                'attractor', 'robot'))
        if self.movement.running:
            self._dirty.update(('gaussians', 'path'))
        out = self._messages(now)
        if self.movement.count != self._trail_movement:    # a new movement: a new path behind
            self._trail_movement, self._last_sample = self.movement.count, None
            out.append(('tool_path', scene.clear_update(now)))
        segment = self._trail(samples, now)
        if segment is not None:
            out.append(('tool_path', scene.scene_update([segment])))
        self._dirty.clear()
        return out, events

    def _messages(self, now: float) -> list[tuple[str, Any]]:
        out: list[tuple[str, Any]] = []
        for key in ('frames', 'gaussians', 'path', 'attractor', 'tracking', 'tool_pose',
                    'robot', 'objects', 'demonstrations'):
            if key in self._dirty:
                built = getattr(self, f'_build_{key}')(now)
                out.extend(built)
        return out

    def _build_frames(self, now: float) -> list[tuple[str, Any]]:
        current = self.frames.current
        if current is None:
            return []
        base = self.config.base_frame
        names, p, R = current.names, current.positions, current.rotations
        return [('transforms', scene.frame_transforms(names, p, R, parent=base, stamp=now)),
                ('frames', scene.scene_update([scene.frame_axes(
                    names, p, R, frame_id=base, stamp=now, length=self.config.axis_length)]))]

    def movement_time(self, now: float) -> float | None:
        return self.movement.time(now)

    def _build_gaussians(self, now: float) -> list[tuple[str, Any]]:
        mix = self.products
        if mix is None:
            return []
        h = scene.activations(mix.weights, mix.means, mix.covariances, self.movement_time(now))
        entity = scene.gaussian_ellipsoids(mix.means[:, 1:4], mix.covariances[:, 1:4, 1:4], h,
                                           frame_id=self.config.base_frame, stamp=now,
                                           n_std=self.config.n_std)
        return [('gaussians', scene.scene_update([entity]))]

    def path_index(self, now: float) -> int | None:
        """The planned path's point at the movement time (the path spans the duration)."""
        t = self.movement_time(now)
        if t is None or self.path is None or len(self.path) < 2:
            return None
        duration = self.config.duration or (model_duration(self.model) if self.model else 0.0)
        if duration <= 0:
            return None
        return int(round(min(t / duration, 1.0) * (len(self.path) - 1)))

    def _build_path(self, now: float) -> list[tuple[str, Any]]:
        if self.path is None:
            return []
        return [('path', scene.scene_update([scene.path_lines(
            self.path, self.path_index(now), frame_id=self.config.base_frame, stamp=now)]))]

    def _build_attractor(self, now: float) -> list[tuple[str, Any]]:
        if self.command is None:
            return []
        return [('attractor', scene.scene_update([scene.attractor_entity(
            self.command.position, self.command.stiffness, frame_id=self.config.base_frame,
            stamp=now, scale=self.config.stiffness_scale)]))]

    def _build_tracking(self, now: float) -> list[tuple[str, Any]]:
        if self.command is None:
            return []
        t = self.movement_time(now)
        p, q = self.tool if self.tool is not None else (None, None)
        record = scene.tracking_record(self.command.position, self.command.quaternion,
                                       self.command.stiffness, p, q,
                                       t=t if t is not None else 0.0,
                                       movement=self.movement.count)
        return [('tracking', record)]

    def _build_tool_pose(self, now: float) -> list[tuple[str, Any]]:
        if self.tool is None:
            return []
        return [('tool_pose', scene.pose_in_frame(*self.tool, frame_id=self.config.base_frame,
                                                  stamp=now))]

    def _build_robot(self, now: float) -> list[tuple[str, Any]]:
        if self.robot is None or not self.joints:
            return []
        return [('robot', scene.scene_update([scene.primitives_entity(
            'robot', self.robot.primitives(self.joints), frame_id=self.config.base_frame,
            stamp=now)]))]

    def _build_objects(self, now: float) -> list[tuple[str, Any]]:
        current, size = self.frames.current, self.object_size
        name = self.config.object_frame
        if current is None or size is None or name not in current.names:
            return []
        i = current.names.index(name)
        T = np.eye(4)
        T[:3, :3] = current.rotations[i]
        # The frame's origin is the centre of the object's top surface (the dough's, z up).
        T[:3, 3] = current.positions[i] - 0.5 * size[2] * current.rotations[i][:, 2]
        solid = scene.Primitive('cylinder', T, size, (0.92, 0.78, 0.55, 0.9))
        return [('objects', scene.scene_update([scene.primitives_entity(
            'objects', [solid], frame_id=self.config.base_frame, stamp=now)]))]

    def _build_demonstrations(self, now: float) -> list[tuple[str, Any]]:
        if not self.demo_paths:
            return []
        lines = [scene.Primitive('line', np.eye(4), np.zeros(3), (0.85, 0.85, 0.85, 0.35), p)
                 for p in self.demo_paths]
        return [('demonstrations', scene.scene_update([scene.primitives_entity(
            'demonstrations', lines, frame_id=self.config.base_frame, stamp=now)]))]

    def _trail(self, samples: NDArray[np.float64], now: float) -> Any:
        """A new segment of the path behind from the samples since the last one."""
        if len(samples) == 0:
            return None
        pts = samples[:, 1:4]
        if self._last_sample is not None:
            pts = np.vstack([self._last_sample, pts])
        self._last_sample = pts[-1]
        if len(pts) < 2:
            return None
        self._segments += 1
        return scene.trail_segment(self._segments, pts, frame_id=self.config.base_frame,
                                   stamp=now, lifetime=self.config.trail_seconds)
