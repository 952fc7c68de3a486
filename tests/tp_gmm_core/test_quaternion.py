"""Unit quaternions as S^3: algebra, log/exp maps, transport and Jacobians against closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tp_gmm_core import quaternion as quat
from tp_gmm_core.frames import quaternion_to_rotation, rotation_to_quaternion


def _random_quaternions(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _embed(g, omega):
    """Body-frame rotation vector at g -> tangent vector of the unit sphere S^3 in R^4."""
    return quat.multiply(g, np.concatenate([omega / 2, np.zeros((*omega.shape[:-1], 1))], axis=-1))


def _sphere_transport(g, h, v):
    """Parallel transport of v in T_g S^3 along the great circle to h, embedded formula."""
    cos = np.clip(np.sum(g * h, axis=-1, keepdims=True), -1, 1)
    theta = np.arccos(cos)
    u = h - cos * g
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)           # unit direction of the geodesic
    uv = np.sum(u * v, axis=-1, keepdims=True)
    return v - uv * (u * (1 - np.cos(theta)) + g * np.sin(theta))


@pytest.mark.parametrize('n', [7, 2000])   # both code paths of multiply (few / many quaternions)
def test_product_composes_rotations_as_the_frames_module_does(n):
    rng = np.random.default_rng(0)
    p, q = _random_quaternions(rng, n), _random_quaternions(rng, n)
    pq = quat.multiply(p, q)
    for i in range(0, n, max(1, n // 7)):
        np.testing.assert_allclose(quaternion_to_rotation(pq[i]),
                                   quaternion_to_rotation(p[i]) @ quaternion_to_rotation(q[i]),
                                   atol=1e-12)
    np.testing.assert_allclose(quat.to_rotation_matrix(q[:5]),
                               [quaternion_to_rotation(x) for x in q[:5]], atol=1e-15)
    identity = np.tile([0, 0, 0, 1.0], (n, 1))
    np.testing.assert_allclose(quat.multiply(q, quat.conjugate(q)), identity, atol=1e-15)
    np.testing.assert_allclose(quat.left_matrix(p[:3]) @ q[:3, :, None], pq[:3, :, None],
                               atol=1e-15)


def test_rotation_matrix_round_trip_including_half_turns():
    rng = np.random.default_rng(1)
    q = _random_quaternions(rng, 500)
    np.testing.assert_allclose(quat.from_rotation_matrix(quat.to_rotation_matrix(q)),
                               quat.canonical(q), atol=1e-12)
    for R in (np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])):
        np.testing.assert_allclose(quat.from_rotation_matrix(R), rotation_to_quaternion(R),
                                   atol=1e-15)


def test_log_exp_round_trips_at_any_base_point_and_ignore_the_sign():
    rng = np.random.default_rng(2)
    base, q = _random_quaternions(rng, 300), _random_quaternions(rng, 300)
    omega = quat.log_map(base, q)
    assert np.all(np.linalg.norm(omega, axis=1) <= np.pi + 1e-12)
    back = quat.exp_map(base, omega)
    np.testing.assert_allclose(quat.to_hemisphere(back, q), q, atol=1e-12)
    # The double cover: -q, -base, or both, are the same orientations.
    np.testing.assert_array_equal(quat.log_map(base, -q), omega)
    np.testing.assert_allclose(quat.log_map(-base, q), omega, atol=1e-15)
    # exp then log recovers any vector shorter than pi, also at a random base point.
    v = rng.standard_normal((300, 3))
    v *= rng.uniform(0, np.pi - 1e-6, (300, 1)) / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(quat.log_map(base, quat.exp_map(base, v)), v, atol=1e-10)


def test_tangent_vectors_are_body_frame_rotation_vectors_in_radians():
    g = quat.exp([0.3, -0.2, 0.9])
    axis = np.array([0.0, 0.0, 1.0])
    q = quat.exp_map(g, 0.5 * axis)          # rotate by 0.5 rad about the tool's own z axis
    turn = quat.to_rotation_matrix(quat.exp(0.5 * axis))
    np.testing.assert_allclose(quat.to_rotation_matrix(q), quat.to_rotation_matrix(g) @ turn,
                               atol=1e-14)
    assert quat.angle_between(g, q) == pytest.approx(0.5, abs=1e-12)
    # The rotation angle between two orientations is |log_map|, for q and -q alike.
    rng = np.random.default_rng(3)
    p, r = _random_quaternions(rng, 50), _random_quaternions(rng, 50)
    rel = np.einsum('nji,njk->nik', quat.to_rotation_matrix(p), quat.to_rotation_matrix(r))
    angle = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    np.testing.assert_allclose(quat.angle_between(p, -r), angle, atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(quat.log_map(p, r), axis=1), angle, atol=1e-7)


@pytest.mark.parametrize('angle', [0.0, 1e-9, 1e-5, 0.3, 3.0, np.pi - 1e-7])
def test_small_and_large_angles_are_accurate(angle):
    axis = np.array([0.48, -0.6, 0.64])
    omega = angle * axis
    q = quat.exp(omega)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(quat.log(q), omega, atol=1e-12 * max(angle, 1e-3))
    rot, jac = quat.log_with_jacobian(q)
    np.testing.assert_allclose(rot, omega, atol=1e-12)
    np.testing.assert_allclose(jac, quat.right_jacobian_inverse(omega), atol=1e-9)
    np.testing.assert_allclose(quat.right_jacobian(omega) @ quat.right_jacobian_inverse(omega),
                               np.eye(3), atol=1e-9)


def test_transport_is_the_sphere_s_parallel_transport_and_preserves_inner_products():
    rng = np.random.default_rng(4)
    g = _random_quaternions(rng, 200)
    h = quat.to_hemisphere(_random_quaternions(rng, 200), g)
    u, v = rng.standard_normal((200, 3)), rng.standard_normal((200, 3))
    T = quat.transport(g, h)
    Tu, Tv = np.einsum('nij,nj->ni', T, u), np.einsum('nij,nj->ni', T, v)
    np.testing.assert_allclose(np.sum(Tu * Tv, axis=1), np.sum(u * v, axis=1), atol=1e-12)
    # The closed form R(exp(-phi / 2)) agrees with the embedded transport on the unit sphere.
    embedded = _sphere_transport(g, h, _embed(g, u))
    back = 2 * quat.multiply(quat.conjugate(h), embedded)
    np.testing.assert_allclose(back[:, 3], 0.0, atol=1e-12)      # tangent at h
    np.testing.assert_allclose(back[:, :3], Tu, atol=1e-12)
    # It carries the geodesic's direction to itself, and back again is the identity.
    phi = quat.log_map(g, h)
    np.testing.assert_allclose(np.einsum('nij,nj->ni', T, phi), phi, atol=1e-12)
    eye = np.broadcast_to(np.eye(3), T.shape)
    np.testing.assert_allclose(quat.transport(h, g) @ T, eye, atol=1e-12)
    np.testing.assert_allclose(quat.transport(g, g), eye, atol=1e-15)


def test_log_differential_is_transport_times_the_jacobi_factor_and_matches_finite_differences():
    rng = np.random.default_rng(5)
    eps = 1e-6
    for _ in range(20):
        base, q = _random_quaternions(rng, 2)
        D = quat.log_differential(base, q)
        numeric = np.stack([(quat.log_map(base, quat.exp_map(q, eps * e)) -
                             quat.log_map(base, quat.exp_map(q, -eps * e))) / (2 * eps)
                            for e in np.eye(3)], axis=1)
        np.testing.assert_allclose(D, numeric, atol=1e-7)
        # Geometry: parallel transport from q to base, then a / sin(a) across the geodesic,
        # with a half the rotation angle between them (the Jacobi field on the unit sphere).
        phi = quat.log_map(base, q)
        a = np.linalg.norm(phi) / 2
        radial = np.outer(phi, phi) / (phi @ phi)
        scale = radial + (a / np.sin(a)) * (np.eye(3) - radial)
        np.testing.assert_allclose(D, scale @ quat.transport(q, base), atol=1e-12)
        omega = rng.standard_normal(3)
        numeric_jr = np.stack([quat.log_map(quat.exp(omega), quat.exp(omega + eps * e)) / eps
                               for e in np.eye(3)], axis=1)
        np.testing.assert_allclose(quat.right_jacobian(omega), numeric_jr, atol=1e-5)


def test_check_quaternions_normalises_within_tolerance_and_refuses_the_rest():
    q = quat.check_quaternions([[0, 0, 0, 1.0005], [0, 0.6, 0, 0.8]])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    for bad, match in (([0, 0, 0, 1.1], 'not unit length'), ([0, 0, np.nan, 1], 'NaN'),
                       ([0, 0, 1.0], r'shape \(\.\.\., 4\)'), ([[0, 0, 0, 0]], 'not unit length'),
                       ('abc', 'numeric')):
        with pytest.raises(ValueError, match=match) as err:
            quat.check_quaternions(bad)
        assert '\n' not in str(err.value)


def _right_jacobian_series(omega):
    """``I - a K + b K^2`` with ``a``, ``b`` from their Taylor series (exact for small angles)."""
    t2 = float(omega @ omega)
    a = sum((-t2) ** k / math.factorial(2 * k + 2) for k in range(8))
    b = sum((-t2) ** k / math.factorial(2 * k + 3) for k in range(8))
    k = np.array([[0.0, -omega[2], omega[1]], [omega[2], 0.0, -omega[0]],
                  [-omega[1], omega[0], 0.0]])
    return np.eye(3) - a * k + b * (k @ k)


@pytest.mark.parametrize('angle', [1.2e-4, 3e-4, 1e-3, 1e-2, 0.3])
def test_right_jacobian_is_accurate_just_above_its_series_cutoff(angle):
    # 1 - cos t loses ~9 digits at t = 1e-4 (4e-13 in J); 2 sin^2(t/2) loses none.
    rng = np.random.default_rng(7)
    for _ in range(200):
        omega = rng.normal(size=3)
        omega *= angle / np.linalg.norm(omega)
        np.testing.assert_allclose(quat.right_jacobian(omega), _right_jacobian_series(omega),
                                   rtol=0, atol=1e-15)


def test_the_hot_path_forms_give_the_plain_forms_numbers():
    rng = np.random.default_rng(8)
    p, q = rng.normal(size=(2, 3, 5, 4))
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    np.testing.assert_array_equal(quat.relative(p, q), quat.multiply(quat.conjugate(p), q))
    np.testing.assert_array_equal(quat.relative(p[:, :1], q),
                                  quat.multiply(quat.conjugate(p[:, :1]), q))
    for scale in (1e-9, 1e-5, 1e-2, 1.0, 3.0):
        omega = rng.normal(size=(4, 3)) * scale
        q_exp, jac = quat.exp_with_jacobian(omega)
        np.testing.assert_array_equal(q_exp, quat.exp(omega))
        np.testing.assert_array_equal(jac, quat.right_jacobian(omega))
        one, jac_one = quat.exp_with_jacobian(omega[0])          # one vector: same numbers
        np.testing.assert_array_equal(one, q_exp[0])
        np.testing.assert_array_equal(jac_one, jac[0])
