"""What the tasks' objects on the worktop share: a frame turned about the vertical.

The worktop is the plane ``z = 0`` of the robot base frame. A dough, an object to pick and
a target to place it on each define a task frame there: an origin at ``(x, y)`` some height
above the worktop, and axes turned by a yaw about the vertical (z up).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..frames import yaw_rotation

__all__ = ['WorktopFrame']


@dataclass(frozen=True)
class WorktopFrame:
    """A frame on the worktop (base class of :class:`~tp_gmm_core.tasks.Dough` and
    :class:`~tp_gmm_core.tasks.TablePose`; a subclass says where its origin is in height)."""

    x: float
    """Frame origin on the worktop along the base x axis (m)."""
    y: float
    """Frame origin on the worktop along the base y axis (m)."""
    yaw: float
    """Rotation of the frame's axes about the vertical from the base axes (rad)."""

    @property
    def origin_height(self) -> float:
        """Height of the frame origin above the worktop (m)."""
        raise NotImplementedError

    @property
    def position(self) -> NDArray[np.float64]:
        """Frame origin in the base frame, ``(x, y, origin_height)``, shape (3,)."""
        return np.array([self.x, self.y, self.origin_height])

    @property
    def rotation(self) -> NDArray[np.float64]:
        """Frame axes in the base frame (columns; z up), shape (3, 3)."""
        return yaw_rotation(self.yaw)
