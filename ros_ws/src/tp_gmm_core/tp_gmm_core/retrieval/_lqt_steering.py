"""What the LQT retrieval keeps of its via-points and keep-out regions between plans, and the
small helpers its plans share."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from ..keepout import KeepOut
from ..lqt import PointTarget
from .steering import (
    ViaPoint,
    ViaResult,
)
from .trajectory import Trajectory

__all__ = [
]


@dataclass(frozen=True)
class _Via:
    """A via-point resolved for one plan: its time, the knot interval it falls in (knot,
    fraction), its base-frame position and orientation."""

    via: ViaPoint
    time: float
    knot: int
    fraction: float
    position: NDArray[np.float64]
    orientation: NDArray[np.float64] | None


@dataclass(frozen=True)
class _Steering:
    """The steering of one plan: via-points ahead of it, those behind it, the regions in the
    base frame, and a via-point inside a region (the line saying so), if any."""

    vias: tuple[_Via, ...] = ()
    passed: tuple[ViaResult, ...] = ()
    regions: tuple[KeepOut, ...] = ()
    conflict: str | None = None

    def position_targets(self, d: int) -> list[PointTarget]:
        return [PointTarget(v.knot, v.fraction, tuple(range(d)), v.position, v.via.tolerance)
                for v in self.vias]

    def orientation_targets(self, d: int, phi: NDArray[np.float64],
                            base: NDArray[np.float64]) -> list[PointTarget]:
        """The via-points' orientations in the development chart ``phi`` of ``base``: the
        chart's value between the knots plus the rotation from the base there to the
        orientation (first order, as the tracked orientations)."""
        out = []
        for v in self.vias:
            if v.orientation is None:
                continue
            k, s = v.knot, v.fraction
            step = quat.log(quat.relative(base[k], base[k + 1]))
            between = quat.exp_map(base[k], s * step)
            value = phi[k] + s * step + quat.log(quat.relative(between, v.orientation))
            out.append(PointTarget(k, s, (d, d + 1, d + 2), value, v.via.angular_tolerance))
        return out


def _interpolate(traj: Trajectory, t: NDArray[np.float64]) -> Trajectory:
    """``traj`` at times ``t`` within its span: linear between its samples, orientations
    along the geodesic."""
    k = np.clip(np.searchsorted(traj.t, t, side='right') - 1, 0, traj.t.shape[0] - 2)
    s = np.clip((t - traj.t[k]) / (traj.t[k + 1] - traj.t[k]), 0.0, 1.0)

    def lerp(x: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
        if x is None:
            return None
        w = s.reshape(-1, *([1] * (x.ndim - 1)))
        return (1 - w) * x[k] + w * x[k + 1]

    ori = None
    if traj.orientations is not None:
        q = traj.orientations
        ori = quat.canonical(quat.exp_map(q[k], s[:, None] * quat.log(quat.relative(q[k],
                                                                                 q[k + 1]))))
    return Trajectory(t, lerp(traj.positions), lerp(traj.covariances), lerp(traj.velocities),
                      ori, lerp(traj.angular_velocities))


def _precisions(covariances: NDArray[np.float64]) -> NDArray[np.float64]:
    """Symmetric inverses (T, m, m) of the retrieved covariances (the tracking weights)."""
    prec = np.linalg.inv(covariances)
    return 0.5 * (prec + np.swapaxes(prec, -1, -2))


def _optional_positive(value: float | None, name: str) -> float | None:
    if value is None:
        return None
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f'{name} must be a positive number or None, got {value!r}')
    return float(value)
