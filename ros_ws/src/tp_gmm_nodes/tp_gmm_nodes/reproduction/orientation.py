"""The commanded tool orientation: retrieved (pose models) or from a frame's axes."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core.frames import (
    rotation_to_quaternion,
)

from .config import ReproducerConfig
from .frames import FrameSet
from .model import ServedModel

__all__ = ['tool_orientation', 'ToolOrientation']


def tool_orientation(dough_rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tool quaternion (x, y, z, w): z axis down, pin axis along the dough's major axis.

    The pin rolls along the dough's x axis (minor axis), so its axis (the tool's y axis)
    lies along the dough's y axis: tool = dough frame rotated by pi about x.
    """
    flip = np.diag([1.0, -1.0, -1.0])
    return rotation_to_quaternion(dough_rotation @ flip)


@dataclass(frozen=True)
class ToolOrientation:
    """The commanded tool orientation: the retrieved one, or from a task frame's axes.

    ``source`` is ``'model'`` (the retrieved quaternion) or ``'frame_axis'``
    (:func:`tool_orientation` of frame ``frame``'s rotation).
    """

    source: str = 'frame_axis'
    frame: int | None = 1

    @classmethod
    def of(cls, config: ReproducerConfig, served: ServedModel | None = None) -> ToolOrientation:
        """For ``config`` and an accepted model (None: a position-only model)."""
        source = served.orientation if served is not None else (
            'frame_axis' if config.orientation == 'auto' else config.orientation)
        return cls(source, config.frame_index(config.orientation_frame))

    def quaternion(self, frames: FrameSet,
                   retrieved: NDArray[np.float64] | None) -> NDArray[np.float64]:
        """The quaternion (4,) for ``frames`` and the retrieved one (None: position model)."""
        if self.source == 'model':
            if retrieved is None:
                raise ValueError("orientation 'model' needs a model that retrieves one")
            return retrieved
        if self.frame is None:
            raise ValueError('no orientation_frame to take the tool orientation from')
        return tool_orientation(frames.rotations[self.frame])
