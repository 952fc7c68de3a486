"""What the live view receives: its parameters, the bounded inbox of inputs, the served model's
demonstrations as paths."""
from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tp_gmm_runtime.config import parameter

from ..task_layout import task_frame_config

__all__ = [
    'demonstration_paths',
    'Events',
    'FOXGLOVE_APP',
    'Inbox',
    'LiveViewConfig',
]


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
    from ..demonstrations import load_demonstrations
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
