"""The paper's task: rolling out a pizza dough (Section IV).

The rolling pin moves from a start pose in the robot frame to the centre of the dough,
rolls back and forth along the dough's minor axis, then lifts. The dough is an ellipse
lying on the worktop (plane ``z = 0`` of the robot base frame). Positions are those of the
tool point (centre of the pin's axis) in metres, time in seconds.

Demonstrations get human-like variability from a seeded generator: start pose, stroke
amplitude and count phase, timing (a smooth monotonic time warp) and a smooth tremor.

The simulator's teacher (``wam_sim_bridge``) uses :func:`dough_rolling_demo` as the
reference it pushes the robot along, so the synthetic and the simulated demonstrations
share one definition of the task.

Situations for the paper's comparison (Fig. 3-5): :func:`demonstration_doughs` spreads the
demonstrated doughs over :data:`DEMONSTRATED_AREA`; :func:`interpolation_doughs` draws new
doughs inside the convex hull of the demonstrated ones; :func:`extrapolation_doughs` draws
doughs beyond the demonstrated positions with orientations never demonstrated.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..frames import object_frame, robot_frame
from ._worktop import WorktopFrame

__all__ = [
    'DEFAULT_START',
    'DEMONSTRATED_AREA',
    'DOUGH_TASK_FAMILY',
    'Demonstration',
    'Dough',
    'DoughTask',
    'DoughTaskFamily',
    'PAPER_TASK',
    'PIN_RADIUS',
    'SituationArea',
    'dataset_from_demos',
    'demonstration_doughs',
    'dough_rolling_demo',
    'extrapolation_doughs',
    'interpolation_doughs',
    'normalize_yaw',
    'per_step_frames',
    'task_frames',
]

DEFAULT_START = (0.40, 0.0, 0.40)
"""Nominal start of the tool point in the robot frame (m)."""

PIN_RADIUS = 0.03
"""Radius of the rolling pin (m): the tool point rolls this high above the dough surface."""


def normalize_yaw(yaw: float) -> float:
    """Yaw of the dough's minor axis folded into (-pi/2, pi/2] (the ellipse is symmetric)."""
    y = float(np.mod(yaw + np.pi / 2, np.pi) - np.pi / 2)
    return np.pi / 2 if np.isclose(y, -np.pi / 2) else y


@dataclass(frozen=True)
class Dough(WorktopFrame):
    """An elliptical dough on the worktop: ``Dough(x, y, yaw, minor, major, thickness)``.

    ``x, y`` is its centre. Its frame has the origin at the centre of the top surface and the
    x axis along the minor axis (the rolling direction), at ``yaw`` from the base x axis;
    an ellipse is symmetric under a half turn, so ``yaw`` is stored folded into
    (-pi/2, pi/2] (:func:`normalize_yaw`).
    """

    minor: float = 0.20
    """Full length of the ellipse's minor axis, the rolling direction (m)."""
    major: float = 0.30
    """Full length of the ellipse's major axis (m)."""
    thickness: float = 0.02
    """Height of the top surface above the worktop (m)."""

    def __post_init__(self) -> None:
        for name in ('x', 'y', 'yaw', 'minor', 'major', 'thickness'):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f'dough {name} must be finite, got {v!r}')
        if not (0 < self.minor <= self.major):
            raise ValueError('dough axes must satisfy 0 < minor <= major, '
                             f'got minor={self.minor}, major={self.major}')
        if self.thickness < 0:
            raise ValueError(f'dough thickness must be >= 0, got {self.thickness}')
        object.__setattr__(self, 'yaw', normalize_yaw(self.yaw))

    @property
    def origin_height(self) -> float:
        """The frame origin is on the top surface: ``thickness`` (m)."""
        return self.thickness

    def frame(self, *, with_time: bool = True) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The dough frame as task parameters ``A = blkdiag(1, R)``, ``b = [0, p]``."""
        return object_frame(self.position, self.rotation, with_time=with_time)

    def to_local(self, points: ArrayLike) -> NDArray[np.float64]:
        """Points (N, 3) in the base frame -> dough frame coordinates (N, 3)."""
        pts = np.asarray(points, dtype=np.float64)
        return (pts - self.position) @ self.rotation

    def contains_xy(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Which points (N, 2 or 3) lie over the ellipse (top view), shape (N,)."""
        pts = np.asarray(points, dtype=np.float64)
        local = self.to_local(np.c_[pts[:, :2], np.full(len(pts), self.thickness)])
        return (local[:, 0] / (self.minor / 2)) ** 2 + (local[:, 1] / (self.major / 2)) ** 2 <= 1.0

    def outline(self, n: int = 100) -> NDArray[np.float64]:
        """Top-view outline of the ellipse in the base frame, shape (n, 2)."""
        a = np.linspace(0, 2 * np.pi, n)
        local = np.c_[self.minor / 2 * np.cos(a), self.major / 2 * np.sin(a), np.zeros(n)]
        return (local @ self.rotation.T + self.position)[:, :2]


@dataclass
class Demonstration:
    """One demonstration: times (T,), tool positions (T, 3) in the base frame, its dough."""

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    dough: Dough
    start: NDArray[np.float64] = field(default_factory=lambda: np.asarray(DEFAULT_START, float))

    @property
    def data(self) -> NDArray[np.float64]:
        """Datapoints ``[t, x, y, z]``, shape (T, 4)."""
        return np.c_[self.t, self.x]


def _min_jerk(s: NDArray[np.float64]) -> NDArray[np.float64]:
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s * s)


def _smooth_noise(t: NDArray[np.float64], rng: np.random.Generator, std: float, n_dims: int,
                  max_freq: float = 1.5) -> NDArray[np.float64]:
    """A smooth random signal: a few low-frequency sinusoids per dimension, std ~ ``std``."""
    n_waves = 4
    freqs = rng.uniform(0.2, max_freq, (n_waves, n_dims))
    phases = rng.uniform(0, 2 * np.pi, (n_waves, n_dims))
    amps = rng.normal(0, std * np.sqrt(2.0 / n_waves), (n_waves, n_dims))
    return np.einsum('wd,twd->td', amps, np.sin(2 * np.pi * freqs * t[:, None, None] + phases))


def _teacher_clock(duration: float, rate: float, rng: np.random.Generator | None,
                   variability: float, start: Sequence[float],
                   ) -> tuple[np.random.Generator, float, NDArray[np.float64],
                              NDArray[np.float64], NDArray[np.float64]]:
    """What every task's teacher draws first: ``(rng, v, t (n,), s (n,), start point (3,))``.

    ``t`` samples the duration at ``rate``; ``s`` is the normalised time with a smooth
    monotonic warp (the teacher is sometimes early, sometimes late); the start point is
    ``start`` jittered by a few cm. ``v`` scales every variation.
    """
    if not (duration > 0 and rate > 0):
        raise ValueError(f'duration and rate must be positive, got {duration}, {rate}')
    rng = np.random.default_rng() if rng is None else rng
    v = float(variability)
    n = int(round(duration * rate)) + 1
    t = np.linspace(0.0, duration, n)
    s = t / duration
    s = s + v * 0.02 * rng.uniform(-1, 1) * np.sin(2 * np.pi * s)
    start_pt = np.asarray(start, dtype=np.float64) + v * rng.normal(0, [0.015, 0.015, 0.01])
    return rng, v, t, s, start_pt


def dough_rolling_demo(dough: Dough, *, rng: np.random.Generator | None = None,
                       duration: float = 8.0, rate: float = 50.0,
                       start: Sequence[float] = DEFAULT_START, n_strokes: int = 1,
                       stroke_fraction: float = 0.75, pin_radius: float = PIN_RADIUS,
                       variability: float = 1.0) -> Demonstration:
    """A human-like demonstration of rolling out ``dough``.

    Phases (fractions of ``duration``): approach from ``start`` to the dough centre (0-0.3),
    ``n_strokes`` back-and-forth strokes along the minor axis (0.3-0.85), lift (0.85-1).

    Parameters
    ----------
    dough : Dough
    rng : numpy Generator, optional
        Source of the variability (seed it for reproducible demonstrations).
    duration : float
        Length of the demonstration (s).
    rate : float
        Samples per second.
    start : sequence of 3 floats
        Nominal start of the tool point (robot frame, m); jittered by a few cm.
    n_strokes : int
        Back-and-forth strokes.
    stroke_fraction : float
        Amplitude of a stroke (from the centre) as a fraction of the minor semi-axis.
    pin_radius : float
        Height of the tool point above the dough surface while rolling (m).
    variability : float
        Scale of every random variation (0: the nominal motion).

    Returns
    -------
    Demonstration
    """
    if not 0 < stroke_fraction <= 1:
        raise ValueError(f'stroke_fraction must lie in (0, 1], got {stroke_fraction}')
    rng, v, t, s, start_pt = _teacher_clock(duration, rate, rng, variability, start)
    n = t.shape[0]
    roll_origin = dough.position + np.array([0.0, 0.0, pin_radius])
    s1, s2 = 0.3, 0.85

    # Approach: minimum-jerk line from the start to the dough centre, over a small arc.
    sa = _min_jerk(s / s1)
    x = start_pt + (roll_origin - start_pt) * sa[:, None]
    x[:, 2] += 0.05 * np.sin(np.pi * np.clip(s / s1, 0, 1))

    # Rolling: strokes along the minor axis with a smooth envelope at both ends.
    sr = np.clip((s - s1) / (s2 - s1), 0.0, 1.0)
    amp = (stroke_fraction * dough.minor / 2) * (1 + v * 0.1 * rng.uniform(-1, 1))
    envelope = _min_jerk(sr / 0.08) * _min_jerk((1 - sr) / 0.08)
    u = amp * envelope * np.sin(2 * np.pi * n_strokes * sr)
    rolling = (s > s1) & (s < s2)
    local = np.zeros((n, 3))
    local[:, 0] = np.where(rolling, u, 0.0)
    x = x + local @ dough.rotation.T

    # Lift straight up.
    sl = _min_jerk((s - s2) / (1 - s2))
    x[:, 2] += 0.15 * sl

    # Tremor of the teacher's hand, mostly horizontal while on the dough.
    tremor = _smooth_noise(t, rng, v * 0.003, 3)
    tremor[:, 2] *= np.where(rolling, 0.2, 1.0)
    x = x + tremor
    return Demonstration(t=t, x=x, dough=dough, start=start_pt)


@dataclass(frozen=True)
class DoughTask:
    """One dough-rolling task: how the teacher rolls and what doughs look like.

    The benchmarks draw tasks from a :class:`DoughTaskFamily`, so that no choice of the
    suite (K, retrieval order, start handling) is tuned to one setting; :data:`PAPER_TASK`
    is the setting of the paper's comparison (Fig. 5).

    Parameters
    ----------
    n_strokes : int
        Back-and-forth strokes per demonstration.
    stroke_fraction : float
        Stroke amplitude (from the centre) as a fraction of the minor semi-axis.
    start : tuple of 3 floats
        Nominal start of the tool point (robot frame, m); demonstrations jitter it.
    duration, rate : float
        Length (s) and sampling rate (Hz) of a demonstration.
    minor, major, thickness : float
        Dough size (m).
    variability : float
        Scale of the teacher's variability (timing, start, amplitude, tremor).
    """

    n_strokes: int = 1
    stroke_fraction: float = 0.75
    start: tuple[float, float, float] = DEFAULT_START
    duration: float = 8.0
    rate: float = 50.0
    # The default Dough's size: one definition of the dough the suite rolls unless told.
    minor: float = Dough.minor
    major: float = Dough.major
    thickness: float = Dough.thickness
    variability: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.n_strokes, bool) or not isinstance(self.n_strokes, (int, np.integer)) \
                or self.n_strokes < 1:
            raise ValueError(f'n_strokes must be a positive integer, got {self.n_strokes!r}')
        if not (0 < self.stroke_fraction <= 1):
            raise ValueError(f'stroke_fraction must lie in (0, 1], got {self.stroke_fraction}')
        if len(self.start) != 3 or not np.all(np.isfinite(self.start)):
            raise ValueError(f'start must be 3 finite numbers, got {self.start!r}')
        if not (self.duration > 0 and self.rate > 0 and self.variability >= 0):
            raise ValueError('duration and rate must be positive and variability >= 0, got '
                             f'{self.duration}, {self.rate}, {self.variability}')
        Dough(0.0, 0.0, 0.0, self.minor, self.major, self.thickness)   # validates the size

    def dough(self, x: float, y: float, yaw: float) -> Dough:
        """A dough of this task's size at ``(x, y)`` with minor axis along ``yaw``."""
        return Dough(float(x), float(y), float(yaw), self.minor, self.major, self.thickness)

    def demo(self, dough: Dough, rng: np.random.Generator) -> Demonstration:
        """A human-like demonstration of this task for ``dough``."""
        return dough_rolling_demo(dough, rng=rng, duration=self.duration, rate=self.rate,
                                  start=self.start, n_strokes=self.n_strokes,
                                  stroke_fraction=self.stroke_fraction,
                                  variability=self.variability)

    def nominal(self, dough: Dough) -> Demonstration:
        """The nominal (ground-truth) motion for ``dough``: no variability, exact start."""
        return dough_rolling_demo(dough, rng=np.random.default_rng(0), duration=self.duration,
                                  rate=self.rate, start=self.start, n_strokes=self.n_strokes,
                                  stroke_fraction=self.stroke_fraction, variability=0.0)

    def doughs(self, centres_and_yaws: Sequence[tuple[float, float, float]]) -> list[Dough]:
        """Doughs of this task's size from ``(x, y, yaw)`` triples."""
        return [self.dough(*c) for c in centres_and_yaws]


PAPER_TASK = DoughTask()
"""The paper's setting: one stroke of 75 % of the minor semi-axis, 8 s, a 20 x 30 cm dough."""


@dataclass(frozen=True)
class DoughTaskFamily:
    """Ranges from which :meth:`sample` draws dough-rolling tasks (uniformly).

    Parameters
    ----------
    n_strokes : tuple of 2 ints
        Inclusive range of strokes per demonstration.
    stroke_fraction, duration, minor, aspect, thickness, variability : tuple of 2 floats
        Ranges of the :class:`DoughTask` fields (``aspect`` = major / minor).
    start_radius : float
        The task's nominal start lies within this distance (m) of :data:`DEFAULT_START`.
    """

    n_strokes: tuple[int, int] = (1, 3)
    stroke_fraction: tuple[float, float] = (0.55, 0.85)
    duration: tuple[float, float] = (6.0, 10.0)
    minor: tuple[float, float] = (0.16, 0.26)
    aspect: tuple[float, float] = (1.2, 1.8)
    thickness: tuple[float, float] = (0.01, 0.04)
    variability: tuple[float, float] = (0.5, 1.5)
    start_radius: float = 0.08

    def sample(self, rng: np.random.Generator) -> DoughTask:
        """One task of the family."""
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        radius = self.start_radius * rng.uniform(0, 1) ** (1 / 3)
        start = np.asarray(DEFAULT_START) + radius * direction
        minor = rng.uniform(*self.minor)
        return DoughTask(n_strokes=int(rng.integers(self.n_strokes[0], self.n_strokes[1] + 1)),
                         stroke_fraction=float(rng.uniform(*self.stroke_fraction)),
                         start=tuple(float(v) for v in start),
                         duration=float(rng.uniform(*self.duration)), minor=float(minor),
                         major=float(minor * rng.uniform(*self.aspect)),
                         thickness=float(rng.uniform(*self.thickness)),
                         variability=float(rng.uniform(*self.variability)))


DOUGH_TASK_FAMILY = DoughTaskFamily()
"""The family of the new-situations benchmark: 1-3 strokes, 55-85 % stroke length, 6-10 s,
doughs of 16-26 cm (aspect 1.2-1.8, 1-4 cm thick), starts within 8 cm of the nominal one,
teacher variability x0.5-1.5."""


def task_frames(dough: Dough, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The paper's P = 2 frames for ``n`` datapoints: A (n, 2, 4, 4), b (n, 2, 4)."""
    A1, b1 = robot_frame(4)
    A2, b2 = dough.frame()
    A = np.broadcast_to(np.stack([A1, A2]), (n, 2, 4, 4)).copy()
    b = np.broadcast_to(np.stack([b1, b2]), (n, 2, 4)).copy()
    return A, b


def dataset_from_demos(demos: Sequence[Demonstration],
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                                  NDArray[np.int64]]:
    """Stack demonstrations into ``X`` (N, 4), ``A`` (N, 2, 4, 4), ``b`` (N, 2, 4),
    lengths (M,)."""
    if not demos:
        raise ValueError('at least one demonstration is needed')
    X = np.concatenate([d.data for d in demos])
    frames = [task_frames(d.dough, len(d.t)) for d in demos]
    A = np.concatenate([f[0] for f in frames])
    b = np.concatenate([f[1] for f in frames])
    return X, A, b, np.array([len(d.t) for d in demos], dtype=np.int64)


# ---------------------------------------------------------------------------- situations
def _check_ranges(area: object, names: Sequence[str]) -> None:
    """Every field ``names`` of ``area`` is a range ``(lo, hi)`` of finite numbers, lo < hi."""
    for name in names:
        lo, hi = getattr(area, name)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f'{name} range must be two finite numbers lo < hi, got {(lo, hi)}')


def _spread_positions(rng: np.random.Generator, n: int, xr: tuple[float, float],
                      yr: tuple[float, float]) -> NDArray[np.float64]:
    """``n`` points (n, 2) near the ellipse inscribed in the box ``xr`` x ``yr``: evenly spaced
    angles with a random phase, 85-100 % of the radius (so they surround the box's centre)."""
    angles = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
    radius = rng.uniform(0.85, 1.0, n)
    return np.c_[np.mean(xr) + np.ptp(xr) / 2 * radius * np.cos(angles),
                 np.mean(yr) + np.ptp(yr) / 2 * radius * np.sin(angles)]


def _spread_yaws(rng: np.random.Generator, n: int, yr: tuple[float, float]) -> NDArray[np.float64]:
    """``n`` yaws evenly spaced over ``yr`` in random order, jittered by up to 10 % of their
    spacing (one uniform yaw for ``n = 1``)."""
    if n == 1:
        return np.array([rng.uniform(*yr)])
    spacing = np.ptp(yr) / (n - 1)
    yaws = np.linspace(yr[0], yr[1], n)[rng.permutation(n)] + rng.uniform(-0.1, 0.1, n) * spacing
    return np.clip(yaws, *yr)


@dataclass(frozen=True)
class SituationArea:
    """A box of dough situations on the worktop.

    Parameters
    ----------
    x, y : tuple of 2 floats
        Ranges of the dough centre in the robot frame (m).
    yaw : tuple of 2 floats
        Range of the minor-axis direction (rad), inside (-pi/2, pi/2].
    """

    x: tuple[float, float] = (0.45, 0.65)
    y: tuple[float, float] = (-0.15, 0.15)
    yaw: tuple[float, float] = (-np.pi / 4, np.pi / 4)

    def __post_init__(self) -> None:
        _check_ranges(self, ('x', 'y', 'yaw'))
        if self.yaw[0] <= -np.pi / 2 or self.yaw[1] > np.pi / 2:
            raise ValueError(f'yaw range must lie inside (-pi/2, pi/2], got {self.yaw}')


DEMONSTRATED_AREA = SituationArea()
"""Where the demonstrated doughs lie: centres over x 0.45-0.65 m, y -0.15-0.15 m in front of
the robot, minor axis within +-45 deg of the robot's x axis."""


def _check_count(n: int, name: str = 'n') -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f'{name} must be a positive integer, got {n!r}')
    return int(n)


def demonstration_doughs(rng: np.random.Generator, n: int = 4, *,
                         area: SituationArea = DEMONSTRATED_AREA,
                         **dough_options: float) -> list[Dough]:
    """``n`` doughs spread over ``area`` (the demonstrated situations).

    Centres lie near the ellipse inscribed in the area's x-y box, at evenly spaced angles
    with a random phase and 85-100 % of the radius, so they surround the area's centre;
    yaws are evenly spaced over the yaw range (random order, jittered by up to 10 % of
    their spacing).

    Parameters
    ----------
    rng : numpy Generator
    n : int
        Number of doughs (the paper demonstrates 4 situations).
    area : SituationArea
    **dough_options
        Passed to :class:`Dough` (``minor``, ``major``, ``thickness``).

    Returns
    -------
    list of Dough
    """
    n = _check_count(n)
    centres = _spread_positions(rng, n, area.x, area.y)
    yaws = _spread_yaws(rng, n, area.yaw)
    return [Dough(float(c[0]), float(c[1]), float(w), **dough_options)
            for c, w in zip(centres, yaws)]


def interpolation_doughs(demonstrated: Sequence[Dough], n: int, rng: np.random.Generator,
                         **dough_options: float) -> list[Dough]:
    """``n`` new doughs inside the demonstrated range (interpolation).

    Each is a random convex combination (uniform Dirichlet weights) of the demonstrated
    doughs' ``(x, y, yaw)``, so it lies in their convex hull. Yaws are combined linearly:
    the demonstrated yaws must not straddle +-pi/2 (true for :data:`DEMONSTRATED_AREA`).
    """
    n = _check_count(n)
    if not demonstrated:
        raise ValueError('at least one demonstrated dough is needed')
    params = np.array([[d.x, d.y, d.yaw] for d in demonstrated])
    w = rng.dirichlet(np.ones(len(demonstrated)), size=n)
    new = w @ params
    return [Dough(float(a), float(c), float(yaw), **dough_options) for a, c, yaw in new]


def extrapolation_doughs(demonstrated: Sequence[Dough], n: int, rng: np.random.Generator, *,
                         distance: tuple[float, float] = (0.12, 0.30), yaw_margin: float = 0.35,
                         reach: tuple[float, float] = (0.35, 0.90),
                         **dough_options: float) -> list[Dough]:
    """``n`` new doughs far outside the demonstrated range (extrapolation).

    Positions: uniform over the part of the worktop in front of the robot (``x >= 0.2`` m,
    distance from the base axis within ``reach``) whose distance to the bounding box of the
    demonstrated centres lies within ``distance`` (m). Orientations: never demonstrated,
    uniform over the yaws farther than ``yaw_margin`` (rad) from the interval of the
    demonstrated yaws (the ellipse is symmetric, so yaws wrap around at +-pi/2).

    Raises
    ------
    ValueError
        If no yaw is left outside the demonstrated interval plus the margin, or no position
        satisfies the constraints.
    """
    n = _check_count(n)
    if not demonstrated:
        raise ValueError('at least one demonstrated dough is needed')
    if not (0 <= distance[0] < distance[1]):
        raise ValueError(f'distance must be (lo, hi) with 0 <= lo < hi, got {distance}')
    pos = np.array([[d.x, d.y] for d in demonstrated])
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    yaws = np.array([d.yaw for d in demonstrated])
    y_lo, y_hi = yaws.min() - yaw_margin, yaws.max() + yaw_margin
    free = np.pi - (y_hi - y_lo)          # length of the never-demonstrated arc of yaws
    if free <= 0:
        raise ValueError('the demonstrated yaws plus the margin cover every orientation; lower '
                         'yaw_margin or demonstrate a narrower range of yaws')
    out: list[Dough] = []
    for _ in range(200):                  # batches of candidates, rejection sampling
        cand = rng.uniform([0.2, -reach[1]], [reach[1], reach[1]], (64, 2))
        gap = np.linalg.norm(np.maximum(np.maximum(lo - cand, cand - hi), 0.0), axis=1)
        r = np.hypot(cand[:, 0], cand[:, 1])
        ok = (gap >= distance[0]) & (gap <= distance[1]) & (r >= reach[0]) & (r <= reach[1])
        for p in cand[ok]:
            yaw = y_hi + rng.uniform(0, free)             # on the arc from y_hi to y_lo + pi
            out.append(Dough(float(p[0]), float(p[1]), float(yaw), **dough_options))
            if len(out) == n:
                return out
    raise ValueError('could not place extrapolation doughs within reach; widen reach '
                     'or lower distance')


def per_step_frames(doughs: Sequence[Dough]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-step frames of a moving dough, one :class:`Dough` per step: A (T, 2, 4, 4),
    b (T, 2, 4)."""
    if not doughs:
        raise ValueError('at least one dough is needed')
    A1, b1 = robot_frame(4)
    frames = [d.frame() for d in doughs]
    t = len(doughs)
    A = np.empty((t, 2, 4, 4))
    b = np.empty((t, 2, 4))
    A[:, 0], b[:, 0] = A1, b1
    A[:, 1] = np.stack([f[0] for f in frames])
    b[:, 1] = np.stack([f[1] for f in frames])
    return A, b
