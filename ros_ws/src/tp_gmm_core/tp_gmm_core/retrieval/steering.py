"""Steering a learned skill at run time: via-points and keep-out regions in any task frame.

A :class:`ViaPoint` is a pose (a position, optionally an orientation) the tool must pass at a
movement time or a phase (fraction of the movement's duration), within a tolerance; a
:class:`KeepOutRegion` is a sphere or a box (a rounded box in general) the tool point must
not enter. Both are given in one of the model's task frames (index ``frame``; they move
with it) or in the base frame (``frame=None``). :class:`~tp_gmm_core.retrieval.LQTRetriever`
resolves them against the current frames at every (re)plan (:func:`resolve_via_point`,
:func:`resolve_region`) and hands them to :func:`tp_gmm_core.lqt.track` as one more tracking
cost at the via-point's time and as half-space constraints where the path would enter a
region; the plan's :class:`SteeringReport` says how well each was honoured and
:meth:`SteeringReport.refusal` gives the one line a node answers when they cannot be.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .. import quaternion as quat
from .._validation import as_float_array
from ..keepout import KeepOut

__all__ = ['DEFAULT_ANGULAR_TOLERANCE', 'DEFAULT_KEEP_OUT_MARGIN', 'DEFAULT_TOLERANCE',
           'KeepOutRegion', 'SteeringReport', 'ViaPoint', 'ViaResult', 'check_steering',
           'frame_pose', 'resolve_region', 'resolve_via_point', 'vias_in_regions']

DEFAULT_TOLERANCE = 0.002
"""How far (m) the planned tool point may pass from a via-point's position."""
DEFAULT_ANGULAR_TOLERANCE = math.radians(1.0)
"""How far (rad) the planned orientation may pass from a via-point's orientation."""
DEFAULT_KEEP_OUT_MARGIN = 0.005
"""Clearance (m) a plan aims at beyond a keep-out region's surface (it keeps at least half)."""


def _check_frame(frame: int | None) -> int | None:
    if frame is None:
        return None
    if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)) or frame < 0:
        raise ValueError(f'frame must be a task frame index >= 0 or None (the base), got '
                         f'{frame!r}')
    return int(frame)


def _positive(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not (
            math.isfinite(value) and value > 0):
        raise ValueError(f'{name} must be a positive number, got {value!r}')
    return float(value)


@dataclass(frozen=True)
class ViaPoint:
    """A pose the tool passes at a given time (see the module notes).

    Parameters
    ----------
    position : array_like, shape (d,)
        In the frame ``frame`` (m).
    time : float, optional
        Movement time (s) at which it is passed.
    phase : float, optional
        The same as a fraction of the movement's duration (0..1); exactly one of ``time``
        and ``phase``.
    orientation : array_like, shape (4,), optional
        Unit quaternion ``(x, y, z, w)`` of the tool in the frame (pose models only).
    frame : int or None
        Index of the model's task frame it is given in; None: the base frame.
    tolerance, angular_tolerance : float
        Largest distance (m) and angle (rad) at which it counts as passed.
    name : str
        How it is named in reports (and removed by a node).
    """

    position: NDArray[np.float64]
    time: float | None = None
    phase: float | None = None
    orientation: NDArray[np.float64] | None = None
    frame: int | None = None
    tolerance: float = DEFAULT_TOLERANCE
    angular_tolerance: float = DEFAULT_ANGULAR_TOLERANCE
    name: str = ''

    def __post_init__(self) -> None:
        object.__setattr__(self, 'position',
                           as_float_array(self.position, 'via-point position', ndim=1))
        if (self.time is None) == (self.phase is None):
            raise ValueError('a via-point needs exactly one of time (s) and phase (0..1)')
        if self.time is not None and not (math.isfinite(self.time) and self.time >= 0):
            raise ValueError(f'a via-point time must be >= 0 s, got {self.time!r}')
        if self.phase is not None and not (math.isfinite(self.phase) and 0 <= self.phase <= 1):
            raise ValueError(f'a via-point phase must be in [0, 1], got {self.phase!r}')
        if self.orientation is not None:
            q = quat.check_quaternions(self.orientation, 'via-point orientation')
            if q.shape != (4,):
                raise ValueError(f'a via-point orientation is one quaternion, got {q.shape}')
            object.__setattr__(self, 'orientation', q)
        object.__setattr__(self, 'frame', _check_frame(self.frame))
        _positive(self.tolerance, 'a via-point tolerance')
        _positive(self.angular_tolerance, 'a via-point angular_tolerance')

    def at(self, duration: float) -> float:
        """Its movement time (s) in a movement of ``duration`` s."""
        return float(self.time) if self.time is not None else float(self.phase) * duration

    @property
    def label(self) -> str:
        return f'via-point {self.name!r}' if self.name else 'the via-point'


@dataclass(frozen=True)
class KeepOutRegion:
    """A region the tool point must not enter: a sphere of ``radius``, or a box of
    ``half_extents`` (rounded by ``radius``), in a task frame or the base.

    Parameters
    ----------
    centre : array_like, shape (d,)
        In the frame ``frame`` (m).
    radius : float
        Sphere radius (m), or a box's rounding (default 0).
    half_extents : array_like, shape (d,), optional
        Half sizes of a box along its axes (m).
    orientation : array_like, shape (4,), optional
        The box's axes in the frame (unit quaternion; default the frame's axes).
    frame : int or None
        Index of the model's task frame it is given in; None: the base frame.
    name : str
    velocity : array_like, shape (d,), optional
        How fast the region moves in the frame (m/s, a tracked obstacle): a plan predicts
        where it will be at each knot, ``centre + velocity (t - time)``.
    time : float
        Movement time (s) at which it is at ``centre`` (with ``velocity``).
    """

    centre: NDArray[np.float64]
    radius: float = 0.0
    half_extents: NDArray[np.float64] | None = None
    orientation: NDArray[np.float64] | None = None
    frame: int | None = None
    name: str = ''
    velocity: NDArray[np.float64] | None = None
    time: float = 0.0

    def __post_init__(self) -> None:
        c = as_float_array(self.centre, 'keep-out centre', ndim=1)
        object.__setattr__(self, 'centre', c)
        if self.half_extents is not None:
            object.__setattr__(self, 'half_extents', as_float_array(
                self.half_extents, 'keep-out half_extents', shape=c.shape))
        if self.orientation is not None:
            q = quat.check_quaternions(self.orientation, 'keep-out orientation')
            object.__setattr__(self, 'orientation', q.reshape(4))
        object.__setattr__(self, 'frame', _check_frame(self.frame))
        if self.velocity is not None:
            object.__setattr__(self, 'velocity', as_float_array(
                self.velocity, 'keep-out velocity', shape=c.shape))
        if not math.isfinite(self.time):
            raise ValueError(f'a keep-out time must be finite, got {self.time!r}')
        # One definition of a valid shape: the base-frame region's own checks.
        KeepOut(c, float(self.radius), self.half_extents)

    @property
    def label(self) -> str:
        return f'keep-out region {self.name!r}' if self.name else 'the keep-out region'

    @property
    def shape(self) -> str:
        if self.half_extents is None or not np.any(self.half_extents > 0):
            return f'sphere of radius {self.radius:g} m'
        size = ' x '.join(f'{2 * h:g}' for h in self.half_extents)
        return f'box {size} m' + (f' rounded by {self.radius:g} m' if self.radius else '')


def frame_pose(A: NDArray[np.float64], b: NDArray[np.float64], frame: int | None, d: int,
               *, rigid: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The linear part (..., d, d) and origin (..., d) of task frame ``frame`` (None: the base)
    over the positions of ``A`` (..., P, n, n), ``b`` (..., P, n) (time first). ``rigid``:
    refuse a linear part that is not a rotation."""
    lead = A.shape[:-3]
    if frame is None:
        return np.broadcast_to(np.eye(d), (*lead, d, d)), np.zeros((*lead, d))
    if frame >= A.shape[-3]:
        raise ValueError(f'frame {frame} does not exist: the model has {A.shape[-3]} task '
                         'frames (0 .. P-1) besides the base (None)')
    R, o = A[..., frame, 1:, 1:], b[..., frame, 1:]
    if rigid and not np.allclose(np.swapaxes(R, -1, -2) @ R, np.eye(d), atol=1e-6):
        raise ValueError(f'frame {frame} is not rigid (its linear part is no rotation): a '
                         'keep-out region or an orientation needs a rigid frame')
    return R, o


def resolve_via_point(via: ViaPoint, A: NDArray[np.float64], b: NDArray[np.float64]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """The via-point's position (d,) and orientation (4,) or None in the base frame, for one
    set of frames ``A`` (P, n, n), ``b`` (P, n)."""
    d = A.shape[-1] - 1
    if via.position.shape != (d,):
        raise ValueError(f'{via.label} has {via.position.shape[0]} coordinates; the model '
                         f'plans {d}')
    R, o = frame_pose(A, b, via.frame, d, rigid=via.orientation is not None)
    position = R @ via.position + o
    if via.orientation is None:
        return position, None
    q_frame = quat.from_rotation_matrix(R) if via.frame is not None else np.array(
        [0.0, 0.0, 0.0, 1.0])
    return position, quat.canonical(quat.multiply(q_frame, via.orientation))


def resolve_region(region: KeepOutRegion, A: NDArray[np.float64], b: NDArray[np.float64], *,
                   margin: float = DEFAULT_KEEP_OUT_MARGIN,
                   knots: NDArray[np.float64] | None = None) -> KeepOut:
    """The region in the base frame for frames ``A`` (P, n, n) or one set per knot
    (T, P, n, n) (the region then moves along the plan); with a ``velocity``, where it will
    be at each of the ``knots`` (T,) (movement times, s)."""
    d = A.shape[-1] - 1
    if region.centre.shape != (d,):
        raise ValueError(f'{region.label} has {region.centre.shape[0]} coordinates; the model '
                         f'plans {d}')
    R, o = frame_pose(A, b, region.frame, d, rigid=True)
    local = region.centre
    if region.velocity is not None and knots is not None:
        local = region.centre + np.multiply.outer(knots - region.time, region.velocity)
    centre = np.einsum('...ij,...j->...i', R, local) + o
    axes = R
    if region.orientation is not None:
        if d != 3:
            raise ValueError(f'{region.label}: an oriented box needs 3-D positions, not {d}')
        axes = R @ quat.to_rotation_matrix(region.orientation)
    return KeepOut(centre, float(region.radius), region.half_extents, axes, margin=margin,
                   dims=tuple(range(d)))


@dataclass(frozen=True)
class ViaResult:
    """How a plan passes a via-point: its time (s), the distance (m) and the angle (rad, NaN
    without orientation) at that time, and whether it was already behind the plan's start
    (``passed``: not planned again)."""

    via: ViaPoint
    time: float
    error: float
    angle: float = float('nan')
    passed: bool = False

    @property
    def met(self) -> bool:
        return self.passed or (self.error <= self.via.tolerance and not (
            self.angle > self.via.angular_tolerance))


@dataclass(frozen=True)
class SteeringReport:
    """What a plan did with its via-points and regions: one :class:`ViaResult` each, each
    region's clearance (m: the smallest signed distance of the planned path to it; negative:
    it enters it), the signed distance of the plan's start to each (``start_clearances``,
    negative: the tool is inside), whether the speed bounds held, and a via-point lying inside
    a region (``conflict``, the line saying so)."""

    vias: tuple[ViaResult, ...] = ()
    regions: tuple[KeepOutRegion, ...] = ()
    clearances: tuple[float, ...] = ()
    start_clearances: tuple[float, ...] = ()
    speed_bound_met: bool = True
    conflict: str | None = None

    @property
    def met(self) -> bool:
        return self.refusal() is None

    def refusal(self) -> str | None:
        """One line saying why the steering cannot be honoured, or None when it is."""
        if self.conflict:
            return self.conflict
        for region, c in zip(self.regions, self.start_clearances):
            if c < 0:
                return (f'{region.label} ({region.shape}) contains the tool: its start lies '
                        f'{-1e3 * c:.1f} mm inside')
        for v in self.vias:
            if not v.met:
                angle = '' if math.isnan(v.angle) else f', {math.degrees(v.angle):.1f} deg'
                return (f'{v.via.label} is unreachable: the plan passes {1e3 * v.error:.1f} mm'
                        f'{angle} from it at t = {v.time:.2f} s (tolerance '
                        f'{1e3 * v.via.tolerance:g} mm, '
                        f'{math.degrees(v.via.angular_tolerance):g} deg)'
                        + ('' if self.speed_bound_met else ' within the speed bound'))
        for region, c in zip(self.regions, self.clearances):
            if c < 0:
                return (f'no path avoids {region.label} ({region.shape}): the plan enters it '
                        f'by {-1e3 * c:.1f} mm')
        return None


def check_steering(via_points: Sequence[ViaPoint], keep_out: Sequence[KeepOutRegion], *,
                   n_frames: int, d: int, poses: bool, duration: float
                   ) -> tuple[tuple[ViaPoint, ...], tuple[KeepOutRegion, ...]]:
    """Via-points and regions a model of ``n_frames`` task frames planning ``d`` positions
    (``poses``: and orientations) over ``duration`` s can take, as tuples; ValueError with one
    line on the first that it cannot (a wrong type, an unknown frame, a wrong size, an
    orientation for a position model, a time after the end, a via-point inside a region
    given in the same frame)."""
    vias, regions = tuple(via_points), tuple(keep_out)
    for v in vias:
        if not isinstance(v, ViaPoint):
            raise ValueError(f'via_points must be ViaPoint objects, got {type(v).__name__}')
        _check_item(v.label, v.frame, v.position.shape[0], n_frames, d)
        if v.orientation is not None and not poses:
            raise ValueError(f'{v.label} has an orientation; this model plans positions only')
        if v.at(duration) > duration + 1e-9:
            raise ValueError(f'{v.label} at t = {v.at(duration):.2f} s is after the end of the '
                             f'{duration:.2f} s movement')
    for r in regions:
        if not isinstance(r, KeepOutRegion):
            raise ValueError(f'keep_out must be KeepOutRegion objects, got {type(r).__name__}')
        _check_item(r.label, r.frame, r.centre.shape[0], n_frames, d)
    _check_distinct(vias, regions)
    return vias, regions


def _check_item(label: str, frame: int | None, size: int, n_frames: int, d: int) -> None:
    if frame is not None and frame >= n_frames:
        raise ValueError(f'{label}: frame {frame} does not exist (the model has {n_frames} '
                         'task frames, 0 .. P-1, besides the base: None)')
    if size != d:
        raise ValueError(f'{label} has {size} coordinates; the model plans {d}')


def _check_distinct(vias: Sequence[ViaPoint], regions: Sequence[KeepOutRegion]) -> None:
    names = [x.name for x in (*vias, *regions) if x.name]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f'names must be distinct; {", ".join(map(repr, twice))} given twice')
    for v in vias:                   # same frame: whatever the frames, the via is inside
        for r in regions:
            if r.frame == v.frame:
                axes = None if r.orientation is None else quat.to_rotation_matrix(r.orientation)
                local = KeepOut(r.centre, float(r.radius), r.half_extents, axes,
                                dims=tuple(range(r.centre.shape[0])))
                if local.signed_distance(v.position[None])[0][0] < 0:
                    raise ValueError(f'{v.label} lies inside {r.label}')


def vias_in_regions(vias: Sequence[tuple[ViaPoint, NDArray[np.float64]]],
                    regions: Sequence[tuple[KeepOutRegion, KeepOut]]) -> str | None:
    """One line when a resolved via-point position lies inside a resolved region."""
    for v, p in vias:
        for r, k in regions:
            if k.centre.ndim == 1 and k.signed_distance(p[None])[0][0] < 0:
                return f'{v.label} lies inside {r.label}'
    return None
