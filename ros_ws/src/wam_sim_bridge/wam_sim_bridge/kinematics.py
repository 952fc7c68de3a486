"""Forward kinematics of the WAM from its DH table, and the rotation maths of the tool.

Plain numpy, no simulator: the reference the PyBullet model is tested against, and the
helpers the controller, the teacher and the node share (quaternions in ROS order
``(x, y, z, w)``, the pin-down tool orientation, orientation errors).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .wam_model import DH_A, DH_ALPHA, DH_D, N_JOINTS, SHOULDER_HEIGHT, ToolGeometry

__all__ = [
    'dh_transform',
    'forward_kinematics',
    'link_frames',
    'matrix_to_quaternion',
    'pin_down_rotation',
    'quaternion_to_matrix',
    'rotation_error',
    'tool_yaw',
    'wrap_pin_yaw',
    'yaw_of_quaternion',
]


def dh_transform(theta: float, d: float, a: float, alpha: float) -> NDArray[np.float64]:
    """Standard DH transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``, shape (4, 4)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def link_frames(q: ArrayLike) -> NDArray[np.float64]:
    """DH frames 0..7 in ``wam_base`` for joint angles ``q`` (7,), shape (8, 4, 4).

    Frame 0 is the shoulder centre, :data:`~wam_sim_bridge.wam_model.SHOULDER_HEIGHT` above
    the worktop; frame 7 is the flange.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (N_JOINTS,):
        raise ValueError(f'q must have shape ({N_JOINTS},), got {q.shape}')
    frames = np.empty((N_JOINTS + 1, 4, 4))
    T = np.eye(4)
    T[2, 3] = SHOULDER_HEIGHT
    frames[0] = T
    for i in range(N_JOINTS):
        T = T @ dh_transform(q[i], DH_D[i], DH_A[i], DH_ALPHA[i])
        frames[i + 1] = T
    return frames


def forward_kinematics(q: ArrayLike, tool: ToolGeometry | None = None) -> NDArray[np.float64]:
    """Pose of the tool point (centre of the pin's axis) in ``wam_base``, shape (4, 4)."""
    tool = ToolGeometry() if tool is None else tool
    T = link_frames(q)[-1].copy()
    T[:3, 3] += T[:3, 2] * tool.offset
    T[:3, :2] *= -1.0  # Rz(pi): the tool's x axis is the flange's -x
    return T


def quaternion_to_matrix(quaternion: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix (3, 3) of a quaternion ``(x, y, z, w)``; normalised first.

    Raises
    ------
    ValueError
        If the quaternion is not finite or has (almost) zero norm.
    """
    qv = np.asarray(quaternion, dtype=np.float64).reshape(-1)
    if qv.shape != (4,) or not np.all(np.isfinite(qv)):
        raise ValueError(f'a quaternion needs 4 finite values (x, y, z, w), got {qv.tolist()}')
    n = float(np.linalg.norm(qv))
    if n < 1e-6:
        raise ValueError(f'quaternion {qv.tolist()} has zero norm; send a unit quaternion (x, y, z, w)')
    x, y, z, w = qv / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of a rotation matrix (3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def pin_down_rotation(yaw: float) -> NDArray[np.float64]:
    """Tool orientation with the pin horizontal: tool z down, tool x at ``yaw`` (rolling
    direction), tool y (the pin's axis) horizontal; ``Rz(yaw) Rx(pi)``, shape (3, 3)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def tool_yaw(R: ArrayLike) -> float:
    """Yaw of the tool's x axis (rolling direction) projected on the worktop (rad).

    Falls back on the tool y axis (turned by -90 degrees) when x is nearly vertical.
    """
    R = np.asarray(R, dtype=np.float64)
    if np.hypot(R[0, 0], R[1, 0]) > 0.1:
        return float(np.arctan2(R[1, 0], R[0, 0]))
    return float(np.arctan2(R[1, 1], R[0, 1]) + np.pi / 2)


def yaw_of_quaternion(quaternion: ArrayLike) -> float:
    """:func:`tool_yaw` of a quaternion ``(x, y, z, w)``."""
    return tool_yaw(quaternion_to_matrix(quaternion))


def wrap_pin_yaw(yaw: float, reference: float) -> float:
    """``yaw + k pi`` closest to ``reference``: the pin is symmetric, a half turn is the same pin."""
    return float(reference + (np.mod(yaw - reference + np.pi / 2, np.pi) - np.pi / 2))


def rotation_error(R: ArrayLike, R_desired: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector (axis * angle, base frame) turning ``R`` into ``R_desired``, shape (3,).

    Uses the quaternion of ``R_desired R^T`` with ``w >= 0`` (the short way round), so the
    error stays well defined for large angles.
    """
    Re = np.asarray(R_desired, dtype=np.float64) @ np.asarray(R, dtype=np.float64).T
    q = matrix_to_quaternion(Re)
    v = q[:3]
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v
    angle = 2.0 * np.arctan2(s, q[3])
    return v / s * angle
