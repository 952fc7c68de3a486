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
    'DOUGH_TASK_FAMILY',
    'Demonstration',
    'Dough',
    'DoughTask',
    'DoughTaskFamily',
    'PAPER_TASK',
    'PIN_RADIUS',
    'dataset_from_demos',
    'dough_rolling_demo',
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
