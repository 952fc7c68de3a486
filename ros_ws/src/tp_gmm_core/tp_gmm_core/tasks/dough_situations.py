"""Where the dough lies: the demonstrated area and the situations drawn inside and outside it
(interpolation and extrapolation, the paper's Fig. 4)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .dough import Dough

__all__ = [
    'DEMONSTRATED_AREA',
    'demonstration_doughs',
    'extrapolation_doughs',
    'interpolation_doughs',
    'SituationArea',
]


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
