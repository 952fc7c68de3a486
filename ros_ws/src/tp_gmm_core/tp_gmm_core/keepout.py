"""Convex keep-out regions in the base frame: rounded boxes (a sphere is a box of no extent).

A :class:`KeepOut` is the set of points within ``radius`` of a box (``half_extents`` along its
``axes`` around ``centre``): ``half_extents = 0`` is a sphere of ``radius``, ``radius = 0`` a
box. Its signed distance (negative inside) is convex, so along a straight segment it has one
minimum: :func:`segment_minima` finds it for every segment of a path (the path a plan's linear
interpolation follows between its knots), which is where :func:`tp_gmm_core.lqt.track` adds
the linearised half-space constraint when the segment enters the region (sequential
convexification), and :func:`path_clearance` reports how far the path stays outside.

A region may move along the path: ``centre`` (T, k) and ``axes`` (T, k, k) give its pose at
each of the T knots (segment ``i`` uses knot ``i``'s).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['KeepOut', 'path_clearance', 'push_normals', 'segment_minima']

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0
_SEARCH_STEPS = 20        # golden-section steps: a box's minimiser to 1e-4 of a segment


@dataclass(frozen=True)
class KeepOut:
    """Points within ``radius`` of a box around ``centre`` (base frame, coordinates ``dims``
    of the path).

    Parameters
    ----------
    centre : array_like, shape (k,) or (T, k)
        Centre (m), or its position at each knot of the path.
    radius : float
        Rounding (m, >= 0): the sphere's radius when ``half_extents`` is zero.
    half_extents : array_like, shape (k,), optional
        Half sizes of the box along its axes (m, >= 0; default 0: a sphere).
    axes : array_like, shape (k, k) or (T, k, k), optional
        The box's axes as columns in the base frame (a rotation; default the base's).
    margin : float
        Clearance (m) the plan aims at beyond the surface: a segment closer than this gets a
        constraint, one closer than half of it a stronger one.
    dims : tuple of int
        The path's coordinates the region is in (the position, by default the first three).
    """

    centre: NDArray[np.float64]
    radius: float = 0.0
    half_extents: NDArray[np.float64] | None = None
    axes: NDArray[np.float64] | None = None
    margin: float = 0.002
    dims: tuple[int, ...] = (0, 1, 2)

    def __post_init__(self) -> None:
        c = np.asarray(self.centre, dtype=np.float64)
        k = len(self.dims)
        if c.ndim not in (1, 2) or c.shape[-1] != k or not np.isfinite(c).all():
            raise ValueError(f'a keep-out centre must be {k} finite values (or one row per '
                             f'knot), got shape {c.shape}')
        h = np.zeros(k) if self.half_extents is None else \
            np.asarray(self.half_extents, dtype=np.float64).reshape(-1)
        if h.shape != (k,) or not (np.isfinite(h).all() and np.all(h >= 0)):
            raise ValueError(f'half_extents must be {k} finite values >= 0, got {h.tolist()}')
        for name in ('radius', 'margin'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f'a keep-out {name} must be a number >= 0, got {v!r}')
        if self.radius == 0 and not np.any(h > 0):
            raise ValueError('a keep-out region needs a radius > 0 or half_extents > 0')
        object.__setattr__(self, 'centre', c)
        object.__setattr__(self, 'half_extents', h)
        if self.axes is not None:
            R = np.asarray(self.axes, dtype=np.float64)
            eye = np.eye(k)
            if R.shape[-2:] != (k, k) or R.ndim not in (2, 3) or not np.allclose(
                    np.swapaxes(R, -1, -2) @ R, eye, atol=1e-6):
                raise ValueError(f'keep-out axes must be a {k} x {k} rotation (or one per '
                                 f'knot), got shape {R.shape}')
            object.__setattr__(self, 'axes', R)

    @property
    def size(self) -> float:
        """The largest distance from the centre to the surface (m): the bounding sphere."""
        return float(np.linalg.norm(self.half_extents) + self.radius)

    def _pose(self, index: NDArray[np.intp] | None, n: int
              ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        if index is None:
            index = np.arange(n)
        c = self.centre if self.centre.ndim == 1 else self.centre[index]
        R = self.axes
        if R is not None and R.ndim == 3:
            R = R[index]
        return np.broadcast_to(c, (n, c.shape[-1])), R

    def _local(self, points: NDArray[np.float64], index: NDArray[np.intp] | None
               ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        c, R = self._pose(index, points.shape[0])
        local = points - c
        if R is not None:
            local = np.einsum('...ji,...j->...i', R, local)       # R^T (p - c)
        return local, R

    def distance(self, points: NDArray[np.float64],
                 index: NDArray[np.intp] | None = None) -> NDArray[np.float64]:
        """Signed distance (M,) of ``points`` (M, k) only (see :meth:`signed_distance`)."""
        q = np.abs(self._local(points, index)[0]) - self.half_extents
        out = np.maximum(q, 0.0)
        return (np.sqrt(np.einsum('mi,mi->m', out, out)) + np.minimum(q.max(axis=1), 0.0)
                - self.radius)

    @property
    def is_sphere(self) -> bool:
        return not np.any(self.half_extents > 0)

    def signed_distance(self, points: ArrayLike, index: ArrayLike | None = None
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Signed distance (M,) of ``points`` (M, k) to the surface (negative inside) and the
        outward unit normals (M, k) there (the gradient of the distance).

        ``index`` (M,): the knot whose pose each point takes (for a moving region).
        """
        p = np.asarray(points, dtype=np.float64)
        local, R = self._local(p, None if index is None else np.asarray(index))
        q = np.abs(local) - self.half_extents
        outside = np.maximum(q, 0.0)
        out_norm = np.linalg.norm(outside, axis=1)
        inner = np.minimum(q.max(axis=1), 0.0)
        dist = out_norm + inner - self.radius
        sign = np.where(local < 0, -1.0, 1.0)
        normal = np.zeros_like(local)
        out = out_norm > 1e-12
        normal[out] = sign[out] * outside[out] / out_norm[out, None]
        face = np.argmax(q[~out], axis=1)                          # inside: the nearest face
        rows = np.flatnonzero(~out)
        normal[rows, face] = sign[rows, face]
        if R is not None:
            normal = np.einsum('...ij,...j->...i', R, normal)
        return dist, normal

    def support(self, normals: ArrayLike, index: ArrayLike | None = None
                ) -> NDArray[np.float64]:
        """``max over the region of n^T (y - centre)`` (M,) for unit ``normals`` (M, k): the
        region lies in ``n^T y <= n^T centre + support``, so ``n^T y >`` that is outside."""
        n = np.asarray(normals, dtype=np.float64)
        _, R = self._pose(None if index is None else np.asarray(index), n.shape[0])
        along = n if R is None else np.einsum('...ji,...j->...i', R, n)
        return np.abs(along) @ self.half_extents + self.radius

    def centres(self, index: ArrayLike, n: int) -> NDArray[np.float64]:
        """The centre (n, k) at the knots ``index`` (n,)."""
        return self._pose(np.asarray(index), n)[0]


def push_normals(region: KeepOut, points: NDArray[np.float64], normals: NDArray[np.float64],
                 distances: NDArray[np.float64], directions: NDArray[np.float64],
                 index: NDArray[np.intp]) -> NDArray[np.float64]:
    """The normals (M, k) of the half-spaces that push ``points`` out of the region.

    Outside, the distance's own gradient ``normals`` (the tight half-space). Inside, the
    direction from the centre across the path's ``directions`` (M, k) instead: the nearest
    surface of a point deep inside lies behind or ahead along the path, and pushing there
    only compresses the path against the tracked Gaussians; across it the path can pass
    around the region. A path straight through the centre goes over it (the component of
    the last coordinate, z up, across the path; else the first).
    """
    out = np.array(normals, dtype=np.float64, copy=True)
    length = np.linalg.norm(directions, axis=1)
    inside = np.flatnonzero((distances < 0) & (length > 1e-9))
    if inside.size == 0:
        return out
    t = directions[inside] / length[inside, None]
    across = points[inside] - region.centres(index[inside], inside.size)
    across -= np.einsum('mi,mi->m', across, t)[:, None] * t
    norm = np.linalg.norm(across, axis=1)
    k = t.shape[1]
    for axis in (k - 1, 0):                  # through the centre: over it (z), else along x
        weak = norm <= 1e-6
        if not weak.any():
            break
        e = np.zeros(k)
        e[axis] = 1.0
        across[weak] = e - t[weak, axis:axis + 1] * t[weak]
        norm[weak] = np.linalg.norm(across[weak], axis=1)
    out[inside] = across / np.maximum(norm, 1e-12)[:, None]
    return out


def segment_minima(region: KeepOut, path: NDArray[np.float64], *, within: float | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Where each straight segment of ``path`` (T, k) comes closest to the region.

    Returns ``fraction`` (T-1,) along each segment, the signed distance (T-1,) there and the
    outward normal (T-1, k). Segments that cannot come within ``within`` (default
    ``region.margin``) of it, by the distance at their start and their length, are not
    searched: their values are those at the start.
    """
    within = region.margin if within is None else within
    a, delta = path[:-1], np.diff(path, axis=0)
    n = a.shape[0]
    knots = np.arange(n)
    d0, normal = region.signed_distance(a, knots)
    frac = np.zeros(n)
    dist = d0.copy()
    near = np.flatnonzero(d0 - np.linalg.norm(delta, axis=1) < within)
    if near.size:
        if region.is_sphere:          # the closest point of a segment to the centre
            c = region.centres(near, near.size)
            dd = delta[near]
            s = np.einsum('mi,mi->m', c - a[near], dd) / np.maximum(
                np.einsum('mi,mi->m', dd, dd), 1e-300)
            s = np.clip(s, 0.0, 1.0)
        else:
            s = _golden_minimum(region, a[near], delta[near], near)
        d, nrm = region.signed_distance(a[near] + s[:, None] * delta[near], near)
        frac[near], dist[near], normal[near] = s, d, nrm
    return frac, dist, normal


def _golden_minimum(region: KeepOut, a: NDArray[np.float64], delta: NDArray[np.float64],
                    knots: NDArray[np.intp]) -> NDArray[np.float64]:
    """Golden-section search of the convex distance along ``a + s delta``, s in [0, 1]: the
    minimiser (M,)."""
    lo, hi = np.zeros(a.shape[0]), np.ones(a.shape[0])

    def f(s: NDArray[np.float64]) -> NDArray[np.float64]:
        return region.distance(a + s[:, None] * delta, knots)

    x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(_SEARCH_STEPS):
        left = f1 <= f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + _GOLDEN * (hi - lo))
        x1n = np.where(left, hi - _GOLDEN * (hi - lo), x2)
        fn = f(np.where(left, x1n, x2n))
        f2, f1 = np.where(left, f1, fn), np.where(left, fn, f2)
        x1, x2 = x1n, x2n
    # The ends are candidates too (the search only narrows the interval towards them).
    cand = np.stack([np.zeros_like(lo), 0.5 * (lo + hi), np.ones_like(lo)], axis=1)
    values = np.stack([f(cand[:, i]) for i in range(3)], axis=1)
    return cand[np.arange(cand.shape[0]), np.argmin(values, axis=1)]


def path_clearance(region: KeepOut, path: ArrayLike) -> float:
    """The smallest signed distance (m) of the polyline ``path`` (T, k) to the region
    (negative: it enters it)."""
    p = np.asarray(path, dtype=np.float64)
    if p.shape[0] == 1:
        return float(region.signed_distance(p, np.zeros(1, dtype=np.intp))[0][0])
    return float(segment_minima(region, p, within=np.inf)[1].min())
