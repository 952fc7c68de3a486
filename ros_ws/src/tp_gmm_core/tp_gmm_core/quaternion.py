"""Unit quaternions as the sphere S^3: products, log/exp maps, transport, the double cover.

Conventions (one definition for the whole library)
--------------------------------------------------
* Order ``(x, y, z, w)``, as ROS messages; Hamilton product; ``q`` rotates vectors as
  ``R(q) v``, and ``p ⊗ q`` is the rotation ``R(p) R(q)``.
* **Tangent coordinates are body-frame rotation vectors in radians.** At a base point ``g``
  the tangent vector ``omega`` (3,) stands for the orientation ``g ⊗ exp(omega)``: a rotation
  of ``|omega|`` radians about the axis ``omega`` expressed in the frame of ``g`` (the local
  or "right" perturbation). In the sphere's own terms the tangent vector is
  ``g ⊗ (omega / 2, 0)`` in R^4: coordinates are those of an orthonormal basis of
  ``T_g S^3`` scaled by 2, i.e. the metric of the sphere of radius 2, whose geodesic
  distance is the rotation angle between two orientations. Scaling a metric changes no
  geodesic, mean or transport; it makes covariances come out in rad^2 of rotation.
* **Double cover.** ``q`` and ``-q`` are the same orientation. Every map here treats them
  alike: :func:`log_map` always returns the shorter of the two tangent vectors
  (``|omega| <= pi``), so means, covariances and products never depend on the sign a
  quaternion arrived with. :func:`canonical` picks ``w >= 0`` for storage.

Everything is batched over leading axes and pure numpy.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validation import as_float_array

__all__ = [
    'UNIT_TOLERANCE',
    'angle_between',
    'canonical',
    'check_quaternions',
    'conjugate',
    'exp',
    'exp_map',
    'exp_with_jacobian',
    'from_rotation_matrix',
    'left_matrix',
    'log',
    'log_differential',
    'log_map',
    'log_with_jacobian',
    'multiply',
    'relative',
    'right_jacobian',
    'right_jacobian_inverse',
    'scaled_from_rotation_matrix',
    'to_hemisphere',
    'to_rotation_matrix',
    'transport',
]

UNIT_TOLERANCE = 1e-3
"""Largest accepted ``| |q| - 1 |`` of an input quaternion (the same bound as
:func:`tp_gmm_core.frames.quaternion_to_rotation`): beyond round-off of a few digits, a
non-unit quaternion means a broken upstream and is refused, never silently normalised."""

_SMALL = 1e-6   # below this angle (rad) the series expansions are used


def check_quaternions(q: ArrayLike, name: str = 'quaternions', *,
                      tol: float = UNIT_TOLERANCE) -> NDArray[np.float64]:
    """Cast to float64 ``(..., 4)``, check finiteness and unit norm, and normalise.

    Raises
    ------
    ValueError
        If the last axis is not 4 long, a value is NaN or infinite, or a norm differs from
        1 by more than ``tol``.
    """
    arr = as_float_array(q, name)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise ValueError(f'{name} must have shape (..., 4) = (x, y, z, w), got {arr.shape}')
    norm = np.sqrt(np.einsum('...i,...i->...', arr, arr))
    bad = np.abs(norm - 1.0) > tol
    if np.any(bad):
        worst = float(norm.reshape(-1)[np.argmax(np.abs(norm - 1.0).reshape(-1))])
        raise ValueError(f'{name}: {int(bad.sum())} quaternion(s) are not unit length (norm up '
                         f'to {worst:.6g}, tolerance {tol:g}); pass (x, y, z, w) with norm 1')
    return arr / norm[..., None]


def _product_tensor() -> NDArray[np.float64]:
    """``C`` (4, 4, 4) with ``(p ⊗ q)_i = sum_jk C_ijk p_j q_k`` in ``(x, y, z, w)`` order."""
    c = np.zeros((4, 4, 4))
    # w1 w2 - v1.v2, and w1 v2 + w2 v1 + v1 x v2
    c[3, 3, 3] = 1.0
    for i in range(3):
        c[3, i, i] = -1.0
        c[i, 3, i] = c[i, i, 3] = 1.0
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        c[k, i, j], c[k, j, i] = 1.0, -1.0
    return c


_PRODUCT = _product_tensor()
_PRODUCT_MATRIX = np.ascontiguousarray(_PRODUCT.reshape(4, 16).T)    # (16, 4)
# conj(p) ⊗ q: the same tensor with the signs of p's vector part folded in (exact).
_RELATIVE_MATRIX = _PRODUCT_MATRIX * np.repeat([-1.0, -1.0, -1.0, 1.0], 4)[:, None]
# L(p) flattened, p @ _LEFT_MATRIX: every entry is one signed p_j (exact, one matmul).
_LEFT_MATRIX = np.ascontiguousarray(_PRODUCT.transpose(1, 0, 2).reshape(4, 16))
# (q @ _RIGHT_ROWS).reshape(4, 4) = M with p @ M = p ⊗ q for rows p: right multiplication.
_RIGHT_ROWS = np.ascontiguousarray(_PRODUCT.transpose(2, 1, 0).reshape(4, 16))
_TINY = 1e-100
"""Added to a norm (|v| of a quaternion, half a rotation angle) before it divides: at 0 the
quotient takes its limit, and any norm above ~1e-84 is unchanged to the last bit."""


def multiply(p: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product ``p ⊗ q`` of ``(..., 4)`` arrays (broadcast), ``(x, y, z, w)`` order."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    shape = p.shape if p.shape == q.shape else np.broadcast_shapes(p.shape, q.shape)
    if math.prod(shape) <= 2048:
        # Few quaternions (the hot paths): the 16 products p_j q_k, then one small matmul
        # with the structure tensor; a few microseconds.
        outer = p[..., :, None] * q[..., None, :]
        return outer.reshape(*outer.shape[:-2], 16) @ _PRODUCT_MATRIX
    x1, y1, z1, w1 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    x2, y2, z2, w2 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(shape)
    out[..., 0] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    out[..., 1] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    out[..., 2] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    out[..., 3] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    return out


def relative(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``conj(p) ⊗ q`` (broadcast): ``q`` seen from ``p``, for float64 arrays (no checks).

    The hot-path form of ``multiply(conjugate(p), q)`` (the same numbers): the 16 products
    ``p_j q_k`` and one small matmul with the structure tensor, the conjugation folded in.
    """
    outer = p[..., :, None] * q[..., None, :]
    return outer.reshape(*outer.shape[:-2], 16) @ _RELATIVE_MATRIX


def left_matrix(p: ArrayLike) -> NDArray[np.float64]:
    """``L(p)`` (..., 4, 4) with ``p ⊗ q = L(p) q``: multiplies many ``q`` by a fixed ``p``.

    ``L`` is linear in ``p`` and a homomorphism, ``L(p ⊗ q) = L(p) L(q)``; for a unit ``p``
    it is orthogonal, so ``conj(p) ⊗ q = L(p)^T q``.
    """
    p = np.asarray(p, dtype=np.float64)
    return (p @ _LEFT_MATRIX).reshape(*p.shape[:-1], 4, 4)


def conjugate(q: ArrayLike) -> NDArray[np.float64]:
    """``(-x, -y, -z, w)``: the inverse of a unit quaternion."""
    out = np.array(q, dtype=np.float64, copy=True)
    out[..., :3] *= -1.0
    return out


def canonical(q: ArrayLike) -> NDArray[np.float64]:
    """The representative with ``w >= 0`` (the same orientation; used for storage)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., 3:] < 0, -q, q)


def to_hemisphere(q: ArrayLike, reference: ArrayLike) -> NDArray[np.float64]:
    """``q`` or ``-q``, whichever lies in the hemisphere of ``reference`` (dot >= 0)."""
    q = np.asarray(q, dtype=np.float64)
    dot = np.einsum('...i,...i->...', q, np.asarray(reference, dtype=np.float64))
    return np.where(dot[..., None] < 0, -q, q)


def exp(omega: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion of the rotation vector ``omega`` (..., 3): ``|omega|`` rad about it."""
    omega = np.asarray(omega, dtype=np.float64)
    t2 = np.einsum('...i,...i->...', omega, omega)
    return _exp_parts(omega, t2, np.sqrt(t2))[0]


def _exp_parts(omega: NDArray[np.float64], t2: NDArray[np.float64], angle: NDArray[np.float64],
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``exp(omega)`` (..., 4) and ``sin``, ``cos`` of half the angle (few numpy calls)."""
    half = 0.5 * angle
    sin_half = np.sin(half)
    # sin(angle / 2) / angle, with its series 1/2 - angle^2 / 48 below 2 _SMALL.
    scale = np.asarray(0.5 - t2 / 48.0)                 # an array also for one quaternion
    np.divide(sin_half, angle, out=scale, where=half >= _SMALL)
    out = np.empty((*omega.shape[:-1], 4))
    np.multiply(omega, scale[..., None], out=out[..., :3])
    cos_half = np.cos(half, out=out[..., 3])
    return out, sin_half, cos_half


def exp_with_jacobian(omega: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``exp(omega)`` (..., 4) and ``right_jacobian(omega)`` (..., 3, 3), sharing their work.

    The Jacobian's coefficients from the half-angle sine and cosine the exponential computes:
    ``1 - cos t = 2 sin^2(t/2)``, ``sin t = 2 sin(t/2) cos(t/2)``. The first has no
    cancellation: ``1 - cos t`` itself loses ~9 digits at ``t = 1e-4`` (4e-13 in ``J``).
    """
    omega = np.asarray(omega, dtype=np.float64)
    t2 = np.einsum('...i,...i->...', omega, omega)
    angle = np.sqrt(t2)
    q, sin_half, cos_half = _exp_parts(omega, t2, angle)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    safe2 = safe * safe
    skew = np.where(small, t2 / 24.0 - 0.5, -2.0 * sin_half * sin_half / safe2)
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0,
                 (safe - 2.0 * sin_half * cos_half) / (safe2 * safe))
    return q, _assemble_jacobian(omega, t2, skew[..., None], c)


def _log_parts(q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                       NDArray[np.float64]]:
    """Rotation vector (the shorter one), its angle and ``a cot a`` (``a`` half the angle).

    ``omega = v * 2 atan2(|v|, |w|) / |v|``, its sign flipped when ``w < 0`` (the rotation
    vector of ``-q``): few numpy calls, since every Gauss-Newton step and GMR call takes
    logs. The same for ``q`` and ``s q`` at any ``s != 0``: the quaternion need not be
    normalised. ``a cot a = |w| a / |v|`` is 1 at 0 and 0 at pi; at ``|v| = 0`` the angle
    is 2e-100, not 0 (see ``_TINY``), so that ``(1 - a cot a) / angle^2`` stays finite.
    """
    omega, half, ratio, w = _log_ratio(q)
    return omega, half + half, w * (0.5 * ratio)


def _log_ratio(q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                       NDArray[np.float64], NDArray[np.float64]]:
    """Rotation vector, half angle, ``angle / |v|`` and ``|w|`` (see :func:`_log_parts`)."""
    q = np.asarray(q, dtype=np.float64)
    v = q[..., :3]
    w = np.abs(q[..., 3])
    n = np.sqrt((v[..., None, :] @ v[..., :, None])[..., 0, 0])
    n += _TINY                       # |v| = 0: the ratio below is its limit 2 / |w|
    half = np.arctan2(n, w)                                            # in [0, pi / 2]
    ratio = half / n
    ratio += ratio
    omega = v * np.copysign(ratio, q[..., 3])[..., None]   # w < 0: -q's, the shorter one
    return omega, half, ratio, w


def log(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector (..., 3) of unit quaternions (..., 4), the shorter one: ``|omega| <= pi``.

    ``q`` and ``-q`` give the same result (the double cover).
    """
    return _log_ratio(q)[0]


def log_with_jacobian(q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``log(q)`` and ``right_jacobian_inverse(log(q))`` together, sharing their work.

    With ``t = |omega|`` and ``a = t / 2``, the coefficient ``1 / t^2 - (1 + cos t) /
    (2 t sin t)`` of the inverse Jacobian is ``(1 - a cot a) / t^2``, and ``a cot a`` is
    ``|w| a / |v|``: no trigonometric call, finite up to ``t = pi``. Near ``t = 0`` the
    numerator cancels, but it multiplies ``omega omega^T`` and ``t^2``: the Jacobian keeps
    an absolute accuracy of a few 1e-16 at any angle.
    """
    omega, angle, a_cot_a = _log_parts(q)
    t2 = angle * angle
    c = 1.0 - a_cot_a
    c /= t2
    return omega, _assemble_jacobian(omega, t2, 0.5, c)


def exp_map(base: ArrayLike, omega: ArrayLike) -> NDArray[np.float64]:
    """``base ⊗ exp(omega)``: the point reached from ``base`` along the tangent ``omega``."""
    return multiply(base, exp(omega))


def log_map(base: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """The tangent vector at ``base`` pointing to ``q`` (..., 3), ``|omega| <= pi``.

    ``log_map(base, q) = log(conj(base) ⊗ q)``; the inverse of :func:`exp_map`, and the same
    for ``q`` and ``-q`` (and for ``base`` and ``-base``).
    """
    return log(multiply(conjugate(base), q))


def angle_between(p: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """Rotation angle (rad, in [0, pi]) between orientations ``p`` and ``q`` (geodesic distance).

    ``2 atan2(|v|, |w|)`` of ``conj(p) ⊗ q``: accurate for small angles too (an arccos of
    the dot product loses half the digits there).
    """
    rel = relative(np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64))
    v = rel[..., :3]
    return 2.0 * np.arctan2(np.sqrt(np.einsum('...i,...i->...', v, v)), np.abs(rel[..., 3]))


def to_rotation_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def _shepperd_tables() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``M`` (9, 16), ``c`` (16,): the four candidates ``4 q_i q`` are ``R.ravel() @ M + c``."""
    m = np.zeros((3, 3, 4, 4))
    c = np.zeros((4, 4))
    diag_signs = {0: (1, -1, -1), 1: (-1, 1, -1), 2: (-1, -1, 1), 3: (1, 1, 1)}
    for i, signs in diag_signs.items():       # 4 q_i^2 = 1 +- R00 +- R11 +- R22
        c[i, i] = 1.0
        for a in range(3):
            m[a, a, i, i] = signs[a]
    for i, j in ((0, 1), (0, 2), (1, 2)):     # 4 q_i q_j = R_ij + R_ji (vector parts)
        for r, col in ((i, j), (j, i)):
            m[r, col, i, j] = m[r, col, j, i] = 1.0
    for i, (a, b) in enumerate(((2, 1), (0, 2), (1, 0))):   # 4 q_i w = R_ab - R_ba
        m[a, b, i, 3] = m[a, b, 3, i] = 1.0
        m[b, a, i, 3] = m[b, a, 3, i] = -1.0
    return m.reshape(9, 16), c.reshape(16)


_SHEPPERD_M, _SHEPPERD_C = _shepperd_tables()


def from_rotation_matrix(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions (..., 4) with ``w >= 0`` of rotation matrices (..., 3, 3).

    Shepperd's method, batched: of the four candidate rows ``4 q_i (x, y, z, w)`` (linear in
    the entries of ``R``), each matrix uses the one with the largest ``4 q_i^2``, for
    stability. The matrices are assumed to be rotations (validate them first).
    """
    row = scaled_from_rotation_matrix(R)
    # |4 q_i q| = 4 |q_i|: normalised with w >= 0 in one division.
    norm = np.sqrt(np.einsum('...i,...i->...', row, row))[..., None]
    return row / np.copysign(norm, row[..., 3:])


def scaled_from_rotation_matrix(R: ArrayLike) -> NDArray[np.float64]:
    """``s q`` (..., 4) for rotation matrices (..., 3, 3): Shepperd's pivot row, ``s = 4 q_i``.

    The quaternion up to a nonzero scale and sign (``|s| >= 1``), for the maps that do not
    depend on either (:func:`log`, products whose logs are taken); two fewer steps than
    :func:`from_rotation_matrix`.
    """
    R = np.asarray(R, dtype=np.float64)
    cand = (R.reshape(*R.shape[:-2], 9) @ _SHEPPERD_M + _SHEPPERD_C).reshape(*R.shape[:-2], 4, 4)
    pivot = np.argmax(np.diagonal(cand, axis1=-2, axis2=-1), axis=-1)
    flat = cand.reshape(-1, 4, 4)                 # plain indexing: take_along_axis costs ~8 us
    return flat[np.arange(flat.shape[0]), pivot.reshape(-1)].reshape(*R.shape[:-2], 4)


_SKEW_MATRIX = np.zeros((3, 3, 3))
"""``omega @ _SKEW_MATRIX.reshape(3, 9)`` is ``[omega]x`` flattened: ``[w]x_ij = -eps_ijk w_k``."""
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _SKEW_MATRIX[_k, _i, _j], _SKEW_MATRIX[_k, _j, _i] = -1.0, 1.0
del _i, _j, _k
_SKEW_MATRIX = _SKEW_MATRIX.reshape(3, 9)


def _assemble_jacobian(omega: NDArray[np.float64], t2: NDArray[np.float64], skew: ArrayLike,
                       c: NDArray[np.float64]) -> NDArray[np.float64]:
    """``skew [omega]x + c omega omega^T + (1 - c |omega|^2) I`` (..., 3, 3).

    Few numpy calls (this runs every Gauss-Newton step of a pose product): the skew part
    is one small matrix product, the identity part is added on the strided diagonal.
    """
    flat = (skew * omega) @ _SKEW_MATRIX                                # (..., 9)
    out = flat.reshape(*omega.shape[:-1], 3, 3)
    out += (c[..., None] * omega)[..., :, None] * omega[..., None, :]
    flat[..., ::4] += (1.0 - c * t2)[..., None]                         # the diagonal
    return out


def right_jacobian(omega: ArrayLike) -> NDArray[np.float64]:
    """``J_r(omega)`` (..., 3, 3): ``exp(omega + d) = exp(omega) ⊗ exp(J_r d)`` to first order.

    The differential of :func:`exp_map` at ``omega`` in body coordinates at both ends:
    ``I - a K + b K^2`` with ``K = [omega]x``, ``a = (1 - cos t) / t^2``,
    ``b = (t - sin t) / t^3``, ``t = |omega|`` (see :func:`exp_with_jacobian`).
    """
    return exp_with_jacobian(omega)[1]


def right_jacobian_inverse(omega: ArrayLike) -> NDArray[np.float64]:
    """``J_r(omega)^-1`` (..., 3, 3): ``log(exp(omega) ⊗ exp(d)) = omega + J_r^-1 d``, 1st order.

    Closed form ``I + K/2 + c K^2`` with ``K = [omega]x``,
    ``c = 1 / t^2 - (1 + cos t) / (2 t sin t)``; valid for ``|omega| < 2 pi``, so for the
    tangent vectors :func:`log_map` returns (``|omega| <= pi``).
    """
    omega = np.asarray(omega, dtype=np.float64)
    t2 = np.einsum('...i,...i->...', omega, omega)
    theta = np.sqrt(t2)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    c = np.where(small, 1.0 / 12.0 + t2 / 720.0,
                 1.0 / (safe * safe) - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(safe)))
    return _assemble_jacobian(omega, t2, 0.5, c)


def log_differential(base: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """Differential of ``x -> log_map(base, x)`` at ``x = q`` (..., 3, 3), body coordinates.

    It maps a tangent vector at ``q`` to one at ``base``: ``log_map(base, q ⊗ exp(d)) =
    log_map(base, q) + D d`` to first order. Geometrically ``D`` is the parallel transport
    from ``q`` to ``base`` (:func:`transport`) followed by the Jacobi-field factor
    ``a / sin(a)`` (``a`` = half the rotation angle between them) across the geodesic; the
    factor is what a product computed with transported precisions alone leaves out.
    """
    return log_with_jacobian(multiply(conjugate(base), q))[1]


def transport(base: ArrayLike, target: ArrayLike) -> NDArray[np.float64]:
    """Parallel transport along the geodesic from ``base`` to ``target`` (..., 3, 3).

    Maps body coordinates of a tangent vector at ``base`` to body coordinates of the
    transported vector at ``target``; an orthogonal matrix (inner products are preserved).
    On S^3 it is the rotation by minus half the geodesic's rotation vector
    ``phi = log_map(base, target)``: ``R(exp(-phi / 2))``. It fixes ``phi`` itself (the
    geodesic's direction), as it must.
    """
    phi = log_map(base, target)
    return to_rotation_matrix(exp(-0.5 * phi))
