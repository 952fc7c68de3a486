"""Conversions between numpy arrays and the standard ROS messages the suite uses.

The layouts (``/tp_gmm/products``: a header of ``data_offset`` values, then a row per
component; ``/wam/impedance_command``: 19 values) are defined in ``docs/interfaces.md``
("Message layouts"), the one definition; ``tests/integration/test_interfaces.py`` checks these
encoders and decoders against its tables.

Only message classes are imported here (no rclpy), so this module is tested without ROS.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped
from nav_msgs.msg import Path
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from tp_gmm_core.frames import rotation_to_quaternion

__all__ = [
    'IMPEDANCE_LABEL',
    'IMPEDANCE_SIZE',
    'ImpedanceCommand',
    'Products',
    'arrays_to_pose',
    'decode_impedance',
    'decode_products',
    'encode_impedance',
    'encode_products',
    'mixture_markers',
    'path_message',
    'pose_to_arrays',
    'stamp_to_seconds',
]

IMPEDANCE_LABEL = 'impedance_v1'
IMPEDANCE_SIZE = 19
_PRODUCTS_HEADER = 2
_PRODUCTS_LABELS = ('component', 'weight_mean_cov')


def stamp_to_seconds(stamp: Time) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def pose_to_arrays(msg: PoseStamped | Pose) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) and quaternion (x, y, z, w) (4,) of a pose (not validated)."""
    pose = msg.pose if isinstance(msg, PoseStamped) else msg
    p, q = pose.position, pose.orientation
    return np.array([p.x, p.y, p.z], dtype=float), np.array([q.x, q.y, q.z, q.w], dtype=float)


def arrays_to_pose(position, quaternion, frame_id: str, stamp: Time | None = None) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    p = [float(v) for v in position]
    q = [float(v) for v in quaternion]
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
    (
        msg.pose.orientation.x,
        msg.pose.orientation.y,
        msg.pose.orientation.z,
        msg.pose.orientation.w,
    ) = q
    return msg


class Products(NamedTuple):
    """Decoded ``/tp_gmm/products``: weights (K,), means (K, D), covariances (K, D, D)."""

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    frames_stamp: float
    frames_seq: int


def encode_products(weights, means, covariances, *, frames_stamp: float,
                    frames_seq: int) -> Float64MultiArray:
    """The Eq. 5 products as a Float64MultiArray (layout: docs/interfaces.md)."""
    weights = np.asarray(weights, dtype=float)
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covariances, dtype=float)
    k, d = means.shape
    row = 1 + d + d * d
    msg = Float64MultiArray()
    msg.layout.data_offset = _PRODUCTS_HEADER
    msg.layout.dim = [MultiArrayDimension(label=_PRODUCTS_LABELS[0], size=k, stride=k * row),
                      MultiArrayDimension(label=_PRODUCTS_LABELS[1], size=row, stride=row)]
    body = np.concatenate([weights[:, None], means, covs.reshape(k, d * d)], axis=1)
    msg.data = np.concatenate([[float(frames_stamp), float(frames_seq)], body.ravel()]).tolist()
    return msg


def decode_products(msg: Float64MultiArray) -> Products:
    """Inverse of :func:`encode_products`; ValueError on a malformed message.

    Follows the document's rules for extensions: the body is read at ``data_offset`` (header
    fields may be appended), and a body of other ``layout.dim`` labels is refused.
    """
    dims = msg.layout.dim
    if tuple(d.label for d in dims) != _PRODUCTS_LABELS:
        raise ValueError(
            'not a products message (layout.dim must be [component, weight_mean_cov], got '
            f'{[d.label for d in dims]})'
        )
    k, row = int(dims[0].size), int(dims[1].size)
    d = int(round((-1 + np.sqrt(1 + 4 * (row - 1))) / 2))
    data = np.asarray(msg.data, dtype=float)
    off = int(msg.layout.data_offset)
    if 1 + d + d * d != row or data.size != off + k * row or off < _PRODUCTS_HEADER:
        raise ValueError(f'products message of {data.size} values does not match K={k}, row={row}')
    body = data[off:].reshape(k, row)
    return Products(body[:, 0], body[:, 1:1 + d], body[:, 1 + d:].reshape(k, d, d), float(data[0]),
                    int(data[1]))


class ImpedanceCommand(NamedTuple):
    position: np.ndarray      # (3,)
    quaternion: np.ndarray    # (4,) x y z w
    stiffness: np.ndarray     # (3, 3)
    velocity: np.ndarray      # (3,)


def encode_impedance(position, quaternion, stiffness, velocity=(0.0, 0.0,
                                                                0.0)) -> Float64MultiArray:
    """A ``/wam/impedance_command``; ValueError if any value is not finite (never send NaN)."""
    values = np.concatenate([np.asarray(position, float).ravel(), np.asarray(quaternion,
                                                                             float).ravel(),
                             np.asarray(stiffness, float).ravel(), np.asarray(velocity,
                                                                              float).ravel()])
    if values.size != IMPEDANCE_SIZE:
        raise ValueError(f'an impedance command has {IMPEDANCE_SIZE} values, got {values.size}')
    if not np.all(np.isfinite(values)):
        raise ValueError('refusing to send an impedance command with NaN or infinite values')
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=IMPEDANCE_LABEL, size=IMPEDANCE_SIZE,
                                          stride=IMPEDANCE_SIZE)]
    msg.data = values.tolist()
    return msg


def decode_impedance(msg: Float64MultiArray) -> ImpedanceCommand:
    """Inverse of :func:`encode_impedance` (structure only; the driver validates the values)."""
    data = np.asarray(msg.data, dtype=float)
    if data.size != IMPEDANCE_SIZE:
        raise ValueError(f'an impedance command has {IMPEDANCE_SIZE} values, got {data.size}')
    return ImpedanceCommand(data[0:3], data[3:7], data[7:16].reshape(3, 3), data[16:19])


def mixture_markers(weights, means, covariances, *, frame_id: str, stamp: Time | None = None,
                    ns: str = 'tp_gmm_products', n_std: float = 2.0) -> MarkerArray:
    """One ellipsoid per component (spatial part, dimensions 1..3), ``n_std`` standard deviations.

    A DELETEALL marker first, so components of an earlier, larger model do not linger.
    """
    weights = np.asarray(weights, float)
    means = np.asarray(means, float)[:, 1:4]
    covs = np.asarray(covariances, float)[:, 1:4, 1:4]
    out = MarkerArray()
    clear = Marker()
    clear.header.frame_id = frame_id
    clear.ns = ns
    clear.action = Marker.DELETEALL
    out.markers.append(clear)
    eigvals, eigvecs = np.linalg.eigh(covs)
    wmax = max(float(weights.max()), 1e-12)
    for i in range(len(weights)):
        m = Marker()
        m.header.frame_id = frame_id
        if stamp is not None:
            m.header.stamp = stamp
        m.ns, m.id, m.type, m.action = ns, i, Marker.SPHERE, Marker.ADD
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in means[i])
        R = eigvecs[i]
        if np.linalg.det(R) < 0:
            R = R * np.array([1.0, 1.0, -1.0])
        qx, qy, qz, qw = rotation_to_quaternion(R)
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = (
            float(qx), float(qy), float(qz), float(qw))
        sx, sy, sz = (2.0 * n_std * np.sqrt(np.maximum(eigvals[i], 1e-12))).tolist()
        m.scale.x, m.scale.y, m.scale.z = sx, sy, sz
        m.color.r, m.color.g, m.color.b = 0.1, 0.5, 1.0
        m.color.a = float(0.15 + 0.6 * weights[i] / wmax)
        out.markers.append(m)
    return out


def path_message(positions, quaternion, *, frame_id: str, stamp: Time | None = None) -> Path:
    """A nav_msgs/Path through ``positions`` (T, 3), every pose with ``quaternion``."""
    path = Path()
    path.header.frame_id = frame_id
    if stamp is not None:
        path.header.stamp = stamp
    path.poses = [arrays_to_pose(p, quaternion, frame_id, stamp) for p in np.asarray(positions,
                                                                                     float)]
    return path
