"""What a task is to the nodes: its task frames and the layout of its datapoints (no ROS import).

One definition shared by the trainer (which frames to read from the bags, what goes into a
datapoint), the model header (what the model was trained for) and the reproducer (which topics
to subscribe to, which models it can serve).

* :class:`FrameSpec`: one task frame, a name and either a pose topic or ``''`` for the fixed
  robot base frame (``A = I``, ``b = 0``), with its mode: ``'start'`` (one pose per
  demonstration: the latest at or before its start, else the first) or ``'latest'`` (per
  datapoint, the latest pose at or before it).
* :func:`frame_specs` builds and validates them from the nodes' parallel string-array
  parameters ``frame_names``, ``frame_topics``, ``frame_modes``.
* :func:`task_frame_config` makes the node-configuration mixin that declares those three
  parameters once (with their validation) for the trainer, the recorder and the reproducer.
* :class:`TaskLayout`: the frames plus the datapoint dimensions (``POSITION_DIMS`` for
  ``[t, x, y, z]`` models, ``POSE_DIMS`` when the tool orientation is learned); written to the
  model header's ``training['task']`` and read back from it (:meth:`TaskLayout.from_header`;
  models written before frames were configurable are the dough task, ``DOUGH_FRAMES``).

Frame order is the model's frame order: frame ``j`` of ``A (N, P, 4, 4)`` is ``frames[j]``.
"""
from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from tp_gmm_runtime.config import NodeConfig, parameter

__all__ = [
    'DOUGH_FRAMES',
    'FRAME_MODES',
    'FrameListError',
    'POSE_DIMS',
    'POSITION_DIMS',
    'FrameSpec',
    'TaskLayout',
    'frame_specs',
    'task_frame_config',
]

FRAME_MODES = ('start', 'latest')
POSITION_DIMS = ('t', 'x', 'y', 'z')
POSE_DIMS = POSITION_DIMS + ('qx', 'qy', 'qz', 'qw')
_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]*\Z')


@dataclass(frozen=True)
class FrameSpec:
    """One task frame: ``name``, pose ``topic`` (``''`` = the fixed robot base) and ``mode``."""

    name: str
    topic: str
    mode: str = 'start'

    @property
    def fixed(self) -> bool:
        """The robot base frame (identity), read from no topic."""
        return self.topic == ''

    def as_dict(self) -> dict[str, str]:
        return {'name': self.name, 'topic': self.topic, 'mode': self.mode}

    def describe(self) -> str:
        if self.fixed:
            return f'{self.name} (fixed base)'
        return f'{self.name} ({self.topic}, {self.mode})'


DOUGH_FRAMES = (FrameSpec('robot', ''), FrameSpec('dough', '/dough/pose'))
"""The dough task's frames: the robot base, then the dough from the detector."""


class FrameListError(ValueError):
    """A bad frame list; ``str()`` is ``'<parameter> <reason>'``, the parameter being
    ``frame_names``, ``frame_topics`` or ``frame_modes``."""

    def __init__(self, parameter: str, reason: str) -> None:
        self.parameter, self.reason = parameter, reason
        super().__init__(f'{parameter} {reason}')


def _check_entry(i: int, name: str, topic: str, mode: str) -> None:
    if not _NAME.match(name):
        raise FrameListError('frame_names', f"entry {i} {name!r} must be an identifier like "
                                            "'dough'")
    if topic and not (topic.startswith('/') and len(topic) >= 2 and topic.strip() == topic):
        raise FrameListError('frame_topics', f"entry {i} {topic!r} must be an absolute topic "
                                             "name like /dough/pose, or '' for the fixed robot "
                                             'base frame')
    if mode not in FRAME_MODES:
        raise FrameListError('frame_modes', f"entry {i} {mode!r} must be one of "
                                            f"{', '.join(FRAME_MODES)}")


def frame_specs(names: Sequence[str], topics: Sequence[str],
                modes: Sequence[str] = ()) -> tuple[FrameSpec, ...]:
    """Task frames from parallel lists; ``modes`` empty means ``'start'`` for every frame.

    Raises
    ------
    FrameListError
        (a ValueError) naming the parameter and the bad entry: lengths differ, no frame, a
        bad name or topic, a repeated name or topic, an unknown mode.
    """
    names, topics, modes = list(names), list(topics), list(modes) or ['start'] * len(names)
    if not names:
        raise FrameListError('frame_names', 'must name at least one task frame')
    if not len(names) == len(topics) == len(modes):
        raise FrameListError('frame_names', f'({len(names)}), frame_topics ({len(topics)}) and '
                                            f'frame_modes ({len(modes)}) must have one entry '
                                            'per frame')
    for i, entry in enumerate(zip(names, topics, modes)):
        _check_entry(i, *entry)
    for label, values in (('frame_names', names), ('frame_topics', [t for t in topics if t])):
        repeated = sorted({v for v in values if values.count(v) > 1})
        if repeated:
            raise FrameListError(label, f'must not repeat {", ".join(repeated)}')
    return tuple(FrameSpec(n, t, m) for n, t, m in zip(names, topics, modes))


def task_frame_config(*, runtime: bool) -> type[NodeConfig]:
    """A :class:`NodeConfig` mixin declaring ``frame_names``, ``frame_topics``, ``frame_modes``.

    Defaults are the dough task (:data:`DOUGH_FRAMES`). ``runtime`` says whether the node
    accepts changes while it runs (the trainer reads them at each training; the reproducer
    at start-up). The mixin's ``frames`` property gives the validated :class:`FrameSpec` s;
    a bad combination raises the node's parameter error naming the entry.
    """

    @dataclass(frozen=True)
    class TaskFrameConfig(NodeConfig):
        frame_names: list[str] = parameter(
            [f.name for f in DOUGH_FRAMES], 'Names of the task frames, in the model\'s frame '
            'order (one entry per frame; frame_topics and frame_modes are parallel lists).',
            runtime=runtime)
        frame_topics: list[str] = parameter(
            [f.topic for f in DOUGH_FRAMES], "Pose topic of each task frame; '' = the fixed "
            'robot base frame (A = I, b = 0).', runtime=runtime)
        frame_modes: list[str] = parameter(
            [f.mode for f in DOUGH_FRAMES], "Per frame: 'start' (one pose per demonstration: "
            "the latest at or before its start, else the first) or 'latest' (per datapoint, "
            'the latest pose at or before it); the reproducer always uses the latest pose.',
            runtime=runtime)

        def _check(self) -> None:
            super()._check()
            try:
                frame_specs(self.frame_names, self.frame_topics, self.frame_modes)
            except FrameListError as exc:
                raise self.error_type(exc.parameter, exc.reason) from exc

        @property
        def frames(self) -> tuple[FrameSpec, ...]:
            return frame_specs(self.frame_names, self.frame_topics, self.frame_modes)

    return TaskFrameConfig


@dataclass(frozen=True)
class TaskLayout:
    """Task frames and datapoint dimensions of a model (the header's ``training['task']``)."""

    frames: tuple[FrameSpec, ...]
    dims: tuple[str, ...] = POSITION_DIMS

    def __post_init__(self) -> None:
        if self.dims not in (POSITION_DIMS, POSE_DIMS):
            raise ValueError(f'datapoint dimensions {list(self.dims)} are neither '
                             f'{list(POSITION_DIMS)} nor {list(POSE_DIMS)}')

    @property
    def learns_orientation(self) -> bool:
        return self.dims == POSE_DIMS

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    @property
    def frame_topics(self) -> tuple[str, ...]:
        """Topics of the frames read from topics (the fixed base frame has none)."""
        return tuple(f.topic for f in self.frames if not f.fixed)

    def to_header(self) -> dict[str, Any]:
        return {'frames': [f.as_dict() for f in self.frames], 'dims': list(self.dims)}

    @classmethod
    def from_header(cls, training: Mapping[str, Any] | None, n_dims: int) -> TaskLayout:
        """The layout a model was trained for; ``n_dims`` is the model's D.

        A header without ``training['task']`` (models of the dough-only trainer) is the dough
        task: :data:`DOUGH_FRAMES`, ``[t, x, y, z]`` (or the pose dims when ``n_dims == 8``).
        """
        task = (training or {}).get('task')
        if task is None:
            return cls(DOUGH_FRAMES, POSE_DIMS if n_dims == len(POSE_DIMS) else POSITION_DIMS)
        try:
            frames = tuple(FrameSpec(str(f['name']), str(f['topic']), str(f.get('mode', 'start')))
                           for f in task['frames'])
            dims = tuple(str(d) for d in task['dims'])
        except (KeyError, TypeError) as exc:
            raise ValueError(f'model header training.task is malformed ({exc!r}): expected '
                             "{'frames': [{'name', 'topic', 'mode'}, ...], 'dims': [...]}"
                             ) from exc
        layout = cls(frames, dims)
        if len(dims) != n_dims:
            raise ValueError(f'model header lists {len(dims)} dimensions {list(dims)} but the '
                             f'model has D = {n_dims}')
        return layout

    def mismatch(self, configured: TaskLayout) -> str | None:
        """Why a model of this layout cannot be served with the ``configured`` one, or None.

        Frames must agree in number, order and name, and the fixed base frame must be the
        same one (topics may differ: a user may remap them, the configured ones are used).
        The dimensions are the model's own (a node serving both kinds checks them itself).
        """
        ours = [f.name for f in self.frames]
        theirs = [f.name for f in configured.frames]
        if ours != theirs:
            return (f'the model was trained with frames {ours} but the node is configured for '
                    f'{theirs} (set frame_names/frame_topics to the model\'s frames)')
        fixed = [f.fixed for f in self.frames] != [f.fixed for f in configured.frames]
        if fixed:
            return ('the model\'s fixed base frame is not the configured one: '
                    f'model {[f.describe() for f in self.frames]}, configured '
                    f'{[f.describe() for f in configured.frames]}')
        return None
