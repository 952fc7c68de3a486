"""The live view's logic: its parameters, bounded inputs, scene state and Foxglove sinks.

No rclpy here (message classes only), so all of it is tested without DDS:

* :class:`LiveViewConfig`: the ``live_view`` node's parameters;
* :class:`Inbox`: what the subscriptions hand over, bounded: the latest message per input
  (an older one not yet taken is dropped and counted) and a bounded queue of tool samples
  for the path behind;
* :class:`SceneState`: the inputs decoded into the current scene (frames, products, path,
  command, tool, joints, object, demonstrations, the movement clock) and the messages of
  :mod:`tp_gmm_nodes.scene` that changed since the last update;
* :class:`SceneSinks`: the Foxglove SDK's WebSocket server and optional mcap file on one
  context, a channel per entry of :data:`tp_gmm_nodes.scene.CHANNELS`.

The node (:mod:`tp_gmm_nodes.live_view`) only subscribes, fills the inbox from its
callbacks (no work there) and runs :meth:`SceneState.update` in a thread of its own at
``rate``; a slow or vanished client costs the robot nothing: the SDK queues at most
``message_backlog`` messages per client and drops the oldest.
"""
from __future__ import annotations

import math
import os
import tempfile
import threading
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
from numpy.typing import NDArray

from tp_gmm_runtime.config import parameter
from tp_gmm_runtime.messages import decode_impedance, decode_products, pose_to_arrays

from . import scene
from .reproduction import TaskFrames, model_duration
from .task_layout import task_frame_config
from .urdf_model import RobotModel

__all__ = ['FOXGLOVE_APP', 'Inbox', 'LiveViewConfig', 'SceneSinks', 'SceneState', 'app_url',
           'demonstration_paths', 'live_view_line', 'open_hint', 'parse_serving_url',
           'serving_line']

FOXGLOVE_APP = 'https://app.foxglove.dev/'
_SERVING = 'live view: serving on '
_REFRESH = 2.0      # s: the scene that changes rarely is sent again this often (late clients)


@dataclass(frozen=True)
class LiveViewConfig(task_frame_config(runtime=False)):  # type: ignore[misc]
    """The ``live_view`` node's parameters (read at start-up)."""

    host: str = parameter('127.0.0.1', 'Address the WebSocket server listens on (127.0.0.1: '
                          'this computer only; 0.0.0.0: every interface, for a laptop on the '
                          "robot's network)")
    port: int = parameter(8765, 'Port of the WebSocket server (0: any free port; a busy port '
                          'falls back to a free one, logged)', ge=0, le=65535)
    rate: float = parameter(10.0, 'Scene updates per second (Hz)', gt=0, le=100)
    mcap_path: str = parameter('', 'Also write the scene into this mcap file (relative to '
                               "data_root; '' = none); written atomically when the node stops")
    data_root: str = parameter('.', 'Root folder for mcap_path and for the demonstrations '
                               "named in the model header (relative to the working directory)")
    base_frame: str = parameter('wam_base', 'Frame of the robot base: every pose and entity')
    model_topic: str = parameter('/tp_gmm/model', 'Model topic (the served model)')
    products_topic: str = parameter('/tp_gmm/products', 'Eq. 5 products topic')
    path_topic: str = parameter('/tp_gmm/path', 'Planned path topic (nav_msgs/Path)')
    status_topic: str = parameter('/reproducer/status', "The reproducer's status (the movement "
                                  'clock: time runs while it is moving)')
    tool_pose_topic: str = parameter('/wam/tool_pose', 'Measured tool pose topic')
    command_topic: str = parameter('/wam/impedance_command', 'Impedance command topic')
    joint_states_topic: str = parameter('/wam/joint_states', "Joint states of the arm ('' = "
                                        'none: the tool only)')
    urdf_path: str = parameter('', "URDF of the arm ('' = the WAM of wam_sim_bridge when it is "
                               'installed, else the tool only)')
    object_size_topic: str = parameter('/dough/size', "Size of the task object (Vector3Stamped; "
                                       "'' = none)")
    object_frame: str = parameter('dough', 'Task frame the object size belongs to')
    n_std: float = parameter(1.0, 'Ellipsoids of the Gaussians span this many standard '
                             'deviations', gt=0)
    stiffness_scale: float = parameter(5e-5, 'Diameter of the stiffness ellipsoid per unit of '
                                       'stiffness (m per N/m)', gt=0)
    axis_length: float = parameter(0.1, 'Length of the drawn frame axes (m)', gt=0)
    trail_seconds: float = parameter(20.0, 'The measured tool path behind spans this long (s)',
                                     gt=0)
    trail_rate: float = parameter(50.0, 'Tool samples per second kept for that path (Hz)', gt=0)
    duration: float = parameter(0.0, "Movement duration (s) that maps the movement time onto "
                                "the planned path; 0 = the model's (as the reproducer)", ge=0)
    message_backlog: int = parameter(256, 'Messages queued per client before the oldest are '
                                     'dropped (a slow client costs nothing)', gt=0)
    niceness: int = parameter(10, 'Scheduling niceness of the process (and of its session '
                              'group): the view yields the cores to the robot', ge=0, le=19)


class Inbox:
    """The subscriptions' hand-over, bounded: one slot per input and a sample queue.

    Parameters
    ----------
    samples : int
        Tool samples kept for the path behind; the oldest beyond it are dropped (counted).
    sample_period : float
        Samples closer than this (s, message stamps) to the previous one are not kept.
    """

    def __init__(self, samples: int = 1000, sample_period: float = 0.02) -> None:
        self._lock = threading.Lock()
        self._slots: dict[str, Any] = {}
        self._status: deque[str] = deque(maxlen=16)
        self._samples: deque[tuple[float, float, float, float]] = deque(maxlen=samples)
        self._last_sample = -math.inf
        self._marks: set[str] = set()
        self.sample_period = float(sample_period)
        self.received: dict[str, int] = {}
        self.dropped: dict[str, int] = {}

    def put(self, key: str, value: Any) -> None:
        """The latest message of input ``key`` (an untaken older one is dropped, counted)."""
        with self._lock:
            self.received[key] = self.received.get(key, 0) + 1
            if key in self._slots:
                self.dropped[key] = self.dropped.get(key, 0) + 1
            self._slots[key] = value

    def put_status(self, text: str) -> None:
        """A status string: every transition counts (a bounded queue of the last 16)."""
        with self._lock:
            self.received['status'] = self.received.get('status', 0) + 1
            if len(self._status) == self._status.maxlen:
                self.dropped['status'] = self.dropped.get('status', 0) + 1
            self._status.append(text)

    def put_sample(self, stamp: float, position: tuple[float, float, float]) -> None:
        """A measured tool position at ``stamp`` (s) for the path behind (thinned to
        ``sample_period``)."""
        with self._lock:
            if stamp - self._last_sample < self.sample_period and stamp >= self._last_sample:
                return
            if len(self._samples) == self._samples.maxlen:
                self.dropped['tool_samples'] = self.dropped.get('tool_samples', 0) + 1
            self._last_sample = stamp
            self._samples.append((stamp, *position))

    def take(self) -> tuple[dict[str, Any], list[str], NDArray[np.float64]]:
        """Everything handed over since the last call: latest messages by input, statuses in
        order, samples ``(N, 4)`` rows ``[stamp, x, y, z]``."""
        with self._lock:
            slots, self._slots = self._slots, {}
            status = list(self._status)
            self._status.clear()
            samples = np.array(self._samples, dtype=float).reshape(-1, 4)
            self._samples.clear()
        return slots, status, samples

    def mark(self, channel: str) -> None:
        """A client subscribed to ``channel`` (from the SDK's threads): send it again."""
        with self._lock:
            self._marks.add(channel)

    def take_marks(self) -> set[str]:
        with self._lock:
            marks, self._marks = self._marks, set()
        return marks

    def counts(self) -> dict[str, dict[str, int]]:
        with self._lock:
            return {'received': dict(self.received), 'dropped': dict(self.dropped)}


@dataclass
class _Movement:
    """The movement clock: time runs while the reproducer says ``moving`` (and stands while
    it says ``paused``); a ``moving`` after anything else starts a new movement."""

    running: bool = False
    paused: bool = False
    count: int = 0
    elapsed: float = 0.0
    since: float = 0.0

    def status(self, text: str, now: float) -> None:
        if text == 'moving':
            if not self.running:
                if not self.paused:
                    self.count, self.elapsed = self.count + 1, 0.0
                self.running, self.since = True, now
            self.paused = False
            return
        if self.running:
            self.elapsed += now - self.since
        self.running = False
        self.paused = text.startswith('paused')

    def time(self, now: float) -> float | None:
        """Movement time (s) now, None when no movement runs or is paused."""
        if self.running:
            return self.elapsed + now - self.since
        return self.elapsed if self.paused else None


Events = list[tuple[str, str]]


def demonstration_paths(model: Any, data_root: Path) -> tuple[list[NDArray[np.float64]], str]:
    """The tool paths (each (T, 3), in the base frame) of the bags the model header names,
    read from ``data_root``/``bag_dir``, and a sentence saying what was shown or why not."""
    meta = getattr(model, 'training_metadata_', {}) or {}
    bags, folder = meta.get('bags'), meta.get('bag_dir')
    if not bags or not isinstance(folder, str):
        return [], ('demonstrations not shown: the model holds none and its header names no '
                    'bags (trained outside the trainer)')
    from .demonstrations import load_demonstrations
    root = Path(data_root)

    def where(name: str) -> Path | None:
        # The trainer names each bag relative to its data_root (or to bag_dir).
        return next((p for p in (root / name, root / folder / name) if p.exists()), None)

    found = [p for p in (where(str(b)) for b in bags) if p is not None]
    if not found:
        return [], (f'demonstrations not shown: the model names {len(bags)} bags in {folder}, '
                    f'none found under data_root {data_root}')
    demos = load_demonstrations(found).demos
    return ([np.asarray(d.x, dtype=float)[:, :3] for d in demos],
            f'{len(demos)} demonstrations of the model shown (bags in {folder})')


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


def app_url(host: str, port: int) -> str:
    """The Foxglove app's address that opens the view at ``ws://host:port`` as a data source."""
    shown = '127.0.0.1' if host in ('0.0.0.0', '') else host
    return (f'{FOXGLOVE_APP}?ds=foxglove-websocket&ds.url='
            f'{quote(f"ws://{shown}:{port}", safe="")}')


def serving_line(host: str, port: int) -> str:
    """The log line that says where the view is (:func:`parse_serving_url` reads it back)."""
    shown = '127.0.0.1' if host in ('0.0.0.0', '') else host
    return (f'{_SERVING}ws://{shown}:{port} - open {app_url(host, port)} (Foxglove), or in '
            f'Lichtblick: Open connection > Foxglove WebSocket > ws://{shown}:{port}; layout: '
            'docs/foxglove_layout.json')


def parse_serving_url(text: str) -> str | None:
    """The ``ws://`` address of the last serving line in a node's output, else None."""
    found = None
    for line in text.splitlines():
        if _SERVING in line:
            found = line.split(_SERVING, 1)[1].split()[0]
    return found


def live_view_line(process: Any, timeout: float = 30.0) -> str:
    """What an operator prints about the live view it started (a ``NodeProcess``, or None when
    it started none), from the node's output; waits up to ``timeout`` s for the line (a
    loaded machine starts it slowly)."""
    if process is None:
        return 'live view: none started (attached to nodes started elsewhere)'
    process.wait_for_output(_SERVING, timeout)
    for line in reversed(process.output().splitlines()):
        if _SERVING in line:
            return 'live view of this run: ' + line.split(_SERVING, 1)[1]
    return f'live view: not serving after {timeout:.0f} s (see the live_view log)'


def open_hint(mcap: Path | None, shown: str) -> str:
    """What a run prints about its scene: the mcap written and how to open the live view."""
    head = (f'scene -> {shown} (open it in Foxglove or Lichtblick with the layout '
            'docs/foxglove_layout.json)' if mcap is not None and mcap.exists()
            else 'scene: no mcap written (see the live_view log)')
    return (f'{head}; live view of a running robot: python -m tp_gmm_nodes.live_view, then open '
            f'{app_url("127.0.0.1", 8765)}')


class _Listener:
    """The server's callbacks (SDK threads): a subscription marks the channel to send again."""

    def __init__(self, on_subscribe: Callable[[str], None]) -> None:
        self._on_subscribe = on_subscribe
        self.clients: set[int] = set()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.clients.add(int(client.id))
        self._on_subscribe(str(channel.topic))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        pass


class SceneSinks:
    """The WebSocket server and the optional mcap file, with a channel per view channel.

    Parameters
    ----------
    host, port : str, int
        Where the server listens; a port that cannot be bound falls back to a free one
        (:attr:`fallback` says why).
    backlog : int
        Messages queued per client before the oldest are dropped (the SDK's
        ``message_backlog_size``).
    mcap_path : path, optional
        Also record into this file: written to a temporary file next to it and renamed on
        :meth:`close` (a reader never sees half a file).
    on_subscribe : callable, optional
        Called with a channel key when a client subscribes to it.
    """

    def __init__(self, host: str, port: int, *, backlog: int = 256,
                 mcap_path: Path | None = None,
                 on_subscribe: Callable[[str], None] | None = None) -> None:
        import foxglove
        self.context = foxglove.Context()
        by_topic = {spec.topic: key for key, spec in scene.CHANNELS.items()}
        self.listener = _Listener(lambda topic: on_subscribe and by_topic.get(topic)
                                  and on_subscribe(by_topic[topic]))
        self.fallback = ''
        self.server = self._start(host, port, backlog)
        self.host, self.port = host, int(self.server.port)
        self.mcap_path = mcap_path
        self._mcap, self._partial = self._open_mcap(mcap_path) if mcap_path else (None, None)
        self.channels = {key: self._channel(spec) for key, spec in scene.CHANNELS.items()}

    def _start(self, host: str, port: int, backlog: int) -> Any:
        import foxglove
        kwargs = dict(name='tp_gmm live view', host=host, context=self.context,
                      server_listener=self.listener, message_backlog_size=backlog)
        try:
            return foxglove.start_server(port=port, **kwargs)
        except Exception as exc:        # the SDK raises RuntimeError subclasses (port in use)
            if port == 0:
                raise
            self.fallback = f'port {port} unavailable ({exc}); serving on a free port instead'
            return foxglove.start_server(port=0, **kwargs)

    def _open_mcap(self, path: Path) -> tuple[Any, Path]:
        import foxglove
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
        os.close(fd)
        partial = Path(name)
        return foxglove.open_mcap(partial, allow_overwrite=True, context=self.context), partial

    def _channel(self, spec: scene.ChannelSpec) -> Any:
        import foxglove
        from foxglove import channels
        kinds = {'scene': channels.SceneUpdateChannel,
                 'transforms': channels.FrameTransformsChannel,
                 'pose': channels.PoseInFrameChannel, 'log': channels.LogChannel}
        if spec.kind == 'json':
            schema = scene.TRACKING_SCHEMA if spec.topic.endswith('tracking') else {
                'type': 'object', 'title': 'tp_gmm_view.Stats'}
            return foxglove.Channel(spec.topic, schema=schema, context=self.context)
        return kinds[spec.kind](spec.topic, context=self.context)

    @property
    def active(self) -> bool:
        """Whether anyone takes the scene (a subscribed client or the mcap file)."""
        return self._mcap is not None or any(c.has_sinks() for c in self.channels.values())

    def log(self, key: str, message: Any, log_time_ns: int) -> None:
        self.channels[key].log(message, log_time=log_time_ns)

    def close(self) -> Path | None:
        """Stop the server, finish the mcap file and move it into place (returned)."""
        self.server.stop()
        if self._mcap is None or self._partial is None or self.mcap_path is None:
            return None
        self._mcap.close()
        self._mcap = None
        os.chmod(self._partial, 0o644)      # mkstemp made it private; an mcap is to be shared
        os.replace(self._partial, self.mcap_path)
        return self.mcap_path
