"""The configured task frames: validated poses into the paper's task parameters, and when
they moved enough to recompute the products."""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.frames import (
    quaternion_to_rotation,
    task_frames_from_poses,
)

from ..task_layout import (
    DOUGH_FRAMES,
    FrameSpec,
)

__all__ = ['FrameSet', 'TaskFrames']


class FrameSet(NamedTuple):
    """One consistent set of task parameters (what a control tick or a product uses).

    ``A`` (P, 4, 4) and ``b`` (P, 4) are the frames in the configured order; ``positions``
    (P, 3) and ``rotations`` (P, 3, 3) their poses (a fixed frame: zero and identity);
    ``seq`` counts the frame updates (1 for the first set); ``names`` the frames' names and
    ``fixed`` which of them are the fixed base frame.
    """

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    positions: NDArray[np.float64]
    rotations: NDArray[np.float64]
    seq: int
    names: tuple[str, ...] = ()
    fixed: tuple[bool, ...] = ()
    products: dict[int, Any] | None = None
    """The Eq. 5 products computed for these frames, by model (see :func:`frame_products`);
    :class:`TaskFrames` gives every set a dict of its own, None: nothing is kept."""

    def describe(self) -> str:
        """The origins of the frames read from topics, for the start answer."""
        parts = [f'{n} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})'
                 for n, p, fixed in zip(self.names, self.positions, self.fixed) if not fixed]
        return ', '.join(parts) if parts else 'fixed frames only'


class TaskFrames:
    """The current task parameters: one frame per configured :class:`FrameSpec`, in order.

    A fixed frame (no topic) is the identity (``A = I``, ``b = 0``) wherever it stands; every
    other frame takes the poses of its topic through :meth:`update`. Written by one thread
    (the pose callbacks), read by others: :attr:`current` is replaced by one assignment, so a
    reader always gets a consistent :class:`FrameSet`.

    Parameters
    ----------
    position_threshold : float
        A frame moving less than this (m) keeps the current products.
    angle_threshold : float
        Same for rotation (rad).
    workspace_min, workspace_max : array_like, shape (3,)
        A frame pose outside this box is rejected.
    frames : sequence of FrameSpec
        The task frames (default: the dough task, robot then dough).

    Attributes
    ----------
    current : FrameSet or None
        The frames, once every frame read from a topic has given a valid pose.
    """

    def __init__(self, position_threshold: float = 0.001,
                 angle_threshold: float = math.radians(0.5), *,
                 workspace_min: ArrayLike = (-1.5, -1.5, -0.5),
                 workspace_max: ArrayLike = (1.5, 1.5, 1.5),
                 frames: Sequence[FrameSpec] = DOUGH_FRAMES) -> None:
        if not frames:
            raise ValueError('at least one task frame is needed')
        self.position_threshold = float(position_threshold)
        self.angle_threshold = float(angle_threshold)
        self.workspace_min = np.asarray(workspace_min, dtype=np.float64)
        self.workspace_max = np.asarray(workspace_max, dtype=np.float64)
        self.specs = tuple(frames)
        self.names = tuple(f.name for f in self.specs)
        n = len(self.specs)
        self._positions = np.zeros((n, 3))
        self._rotations = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        self._known = np.array([f.fixed for f in self.specs])
        self.current: FrameSet | None = None
        if self._known.all():                 # fixed frames only: ready from the start
            self._publish()

    @property
    def pose_frames(self) -> tuple[FrameSpec, ...]:
        """The frames read from topics, in order."""
        return tuple(f for f in self.specs if not f.fixed)

    def index(self, frame: int | str | None) -> int:
        """Index of a frame by name, by index, or None (the first frame read from a topic)."""
        if frame is None:
            moving = [i for i, f in enumerate(self.specs) if not f.fixed]
            if not moving:
                raise ValueError('every task frame is fixed: there is no pose to update')
            return moving[0]
        if isinstance(frame, str):
            if frame not in self.names:
                raise ValueError(f'no task frame {frame!r} (frames: {list(self.names)})')
            return self.names.index(frame)
        return int(frame)

    def validate_pose(self, position: ArrayLike, quaternion: ArrayLike, name: str = 'dough',
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position (3,) and rotation (3, 3) of a pose, or ValueError saying what is wrong."""
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f'{name} position {p.tolist()} is not 3 finite numbers')
        R = quaternion_to_rotation(quaternion)   # rejects NaN and non-unit quaternions
        lo, hi = self.workspace_min, self.workspace_max
        if np.any(p < lo) or np.any(p > hi):
            raise ValueError(f'{name} position {np.round(p, 3).tolist()} is outside the '
                             f'workspace {lo.tolist()} .. {hi.tolist()}')
        return p, R

    def update(self, position: ArrayLike, quaternion: ArrayLike,
               frame: int | str | None = None) -> bool:
        """Take a new pose of ``frame`` (name or index; default the first frame read from a
        topic); True when the frames moved beyond the thresholds.

        Raises
        ------
        ValueError
            On NaN, a non-unit quaternion, a pose outside the workspace, or a fixed frame
            (the frames keep their last valid value).
        """
        i = self.index(frame)
        spec = self.specs[i]
        if spec.fixed:
            raise ValueError(f'task frame {spec.name!r} is the fixed base frame; it takes no pose')
        p, R = self.validate_pose(position, quaternion, spec.name)
        if self._known[i]:
            old_R = self._rotations[i]
            cos_angle = np.clip((np.trace(old_R.T @ R) - 1.0) / 2.0, -1.0, 1.0)
            if (np.linalg.norm(p - self._positions[i]) < self.position_threshold
                    and math.acos(cos_angle) < self.angle_threshold):
                return False
        positions, rotations = self._positions.copy(), self._rotations.copy()
        positions[i], rotations[i] = p, R
        self._positions, self._rotations = positions, rotations
        self._known[i] = True
        if not self._known.all():
            return False
        self._publish()
        return True

    def _publish(self) -> None:
        A, b = task_frames_from_poses(self._positions, self._rotations, robot=False)
        self.current = FrameSet(A, b, self._positions, self._rotations, self.updates + 1,
                                self.names, tuple(f.fixed for f in self.specs), {})

    def missing(self) -> list[FrameSpec]:
        """Frames read from topics that have not given a valid pose yet."""
        return [f for f, known in zip(self.specs, self._known) if not known]

    @property
    def ready(self) -> bool:
        return self.current is not None

    @property
    def updates(self) -> int:
        """How many times the frames changed."""
        return 0 if self.current is None else self.current.seq

    @property
    def A(self) -> NDArray[np.float64] | None:
        return None if self.current is None else self.current.A

    @property
    def b(self) -> NDArray[np.float64] | None:
        return None if self.current is None else self.current.b

    @property
    def position(self) -> NDArray[np.float64] | None:
        """Origin of the first frame read from a topic (the dough)."""
        return None if self.current is None else self.current.positions[self.index(None)]

    @property
    def rotation(self) -> NDArray[np.float64] | None:
        """Rotation of the first frame read from a topic (the dough)."""
        return None if self.current is None else self.current.rotations[self.index(None)]
