"""Conversions between numpy arrays and the standard ROS messages the suite uses.

The layouts (``/tp_gmm/products``: a header of ``data_offset`` values, K, P, D and the model
kind among them, then a row per component, for position-only and pose models;
``/wam/impedance_command``: ``impedance_v2``, 33 values, and ``impedance_v1``, 19) are
defined in ``docs/interfaces.md`` ("Message layouts"), the one definition;
``tests/integration/test_interfaces.py`` checks these encoders and decoders against its tables.

Only message classes are imported here (no rclpy), so this module is tested without ROS.
"""
from __future__ import annotations

import json
from typing import Any, NamedTuple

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
    'IMPEDANCE_V2_LABEL',
    'IMPEDANCE_V2_SIZE',
    'PRODUCT_KINDS',
    'STEERING_FIELDS',
    'ImpedanceCommand',
    'Products',
    'SteeringRequest',
    'arrays_to_pose',
    'decode_impedance',
    'decode_products',
    'decode_steering',
    'encode_impedance',
    'encode_impedance_v2',
    'encode_products',
    'encode_steering',
    'mixture_markers',
    'path_message',
    'pose_to_arrays',
    'stamp_to_seconds',
    'steering_markers',
]

IMPEDANCE_LABEL = 'impedance_v1'
IMPEDANCE_SIZE = 19
IMPEDANCE_V2_LABEL = 'impedance_v2'
IMPEDANCE_V2_SIZE = 33
_IMPEDANCE_SIZES = {IMPEDANCE_LABEL: IMPEDANCE_SIZE, IMPEDANCE_V2_LABEL: IMPEDANCE_V2_SIZE}
PRODUCT_KINDS = ('position', 'pose')
"""Model kinds of ``/tp_gmm/products`` by their code (header field ``model_kind``): 0 =
position-only (means ``[t, x, y, z]``, D x D covariances), 1 = pose (means
``[t, x, y, z, qx, qy, qz, qw]``, (D-1) x (D-1) tangent covariances over
``[t, x, y, z, rx, ry, rz]``)."""
_PRODUCTS_HEADER = 6          # frames_stamp, frames_seq, n_components, n_frames, n_dims, kind
_PRODUCTS_FIRST_HEADER = 2    # messages before the dims were appended: frames_stamp, frames_seq
_PRODUCTS_LABELS = {'position': ('component', 'weight_mean_cov'),
                    'pose': ('component', 'weight_pose_tangent_cov')}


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
    """Decoded ``/tp_gmm/products``: weights (K,), means (K, D), covariances (K, D, D) (a pose
    model: (K, D-1, D-1) in the tangent space at each mean), the frames' stamp and counter,
    P (0 when a message of the first layout does not say) and the model kind."""

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    frames_stamp: float
    frames_seq: int
    n_frames: int = 0
    kind: str = 'position'


def _row_size(kind: str, d: int) -> int:
    tangent = d - 1 if kind == 'pose' else d
    return 1 + d + tangent * tangent


def encode_products(weights, means, covariances, *, frames_stamp: float, frames_seq: int,
                    n_frames: int, kind: str = 'position') -> Float64MultiArray:
    """The Eq. 5 products as a Float64MultiArray (layout: docs/interfaces.md).

    ``kind`` is ``'position'`` (means (K, D), covariances (K, D, D)) or ``'pose'`` (means
    (K, 8) with a unit quaternion last, tangent covariances (K, 7, 7)); ``n_frames`` is P.
    """
    if kind not in PRODUCT_KINDS:
        raise ValueError(f'kind must be one of {PRODUCT_KINDS}, got {kind!r}')
    weights = np.asarray(weights, dtype=float)
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covariances, dtype=float)
    k, d = means.shape
    tangent = d - 1 if kind == 'pose' else d
    if covs.shape != (k, tangent, tangent) or weights.shape != (k,):
        raise ValueError(f'{kind} products of K={k}, D={d} need weights ({k},) and covariances '
                         f'({k}, {tangent}, {tangent}), got {weights.shape}, {covs.shape}')
    row = _row_size(kind, d)
    labels = _PRODUCTS_LABELS[kind]
    msg = Float64MultiArray()
    msg.layout.data_offset = _PRODUCTS_HEADER
    msg.layout.dim = [MultiArrayDimension(label=labels[0], size=k, stride=k * row),
                      MultiArrayDimension(label=labels[1], size=row, stride=row)]
    body = np.concatenate([weights[:, None], means, covs.reshape(k, tangent * tangent)], axis=1)
    head = [float(frames_stamp), float(frames_seq), float(k), float(n_frames), float(d),
            float(PRODUCT_KINDS.index(kind))]
    msg.data = np.concatenate([head, body.ravel()]).tolist()
    return msg


def decode_products(msg: Float64MultiArray) -> Products:
    """Inverse of :func:`encode_products`; ValueError on a malformed message.

    Follows the document's rules for extensions: the body is read at ``data_offset`` (header
    fields may be appended), and a body of other ``layout.dim`` labels is refused. A message
    of the first layout (``data_offset = 2``, position-only) is read too.
    """
    labels = tuple(d.label for d in msg.layout.dim)
    kinds = [kind for kind, known in _PRODUCTS_LABELS.items() if known == labels]
    if not kinds:
        raise ValueError('not a products message (layout.dim must be one of '
                         f'{[list(v) for v in _PRODUCTS_LABELS.values()]}, got {list(labels)})')
    kind = kinds[0]
    dims = msg.layout.dim
    k, row = int(dims[0].size), int(dims[1].size)
    data = np.asarray(msg.data, dtype=float)
    off = int(msg.layout.data_offset)
    if off >= _PRODUCTS_HEADER and data.size >= _PRODUCTS_HEADER:
        d, n_frames, code = int(data[4]), int(data[3]), int(data[5])
        if int(data[2]) != k or code != PRODUCT_KINDS.index(kind):
            raise ValueError(f'products header says K={int(data[2])}, model_kind {code}; its '
                             f'layout.dim says K={k}, {kind} ({PRODUCT_KINDS.index(kind)})')
    elif off >= _PRODUCTS_FIRST_HEADER and kind == 'position':
        d, n_frames = int(round((-1 + np.sqrt(1 + 4 * (row - 1))) / 2)), 0
    else:
        raise ValueError(f'products message with data_offset {off}: the header is missing')
    if _row_size(kind, d) != row or data.size != off + k * row:
        raise ValueError(f'products message of {data.size} values does not match K={k}, '
                         f'D={d}, row={row} ({kind})')
    tangent = d - 1 if kind == 'pose' else d
    body = data[off:].reshape(k, row)
    return Products(body[:, 0], body[:, 1:1 + d], body[:, 1 + d:].reshape(k, tangent, tangent),
                    float(data[0]), int(data[1]), n_frames, kind)


class ImpedanceCommand(NamedTuple):
    """A decoded ``/wam/impedance_command``; the fields only ``impedance_v2`` carries are None
    (and ``stiffness_frame`` 0) for an ``impedance_v1`` command."""

    position: np.ndarray      # (3,)
    quaternion: np.ndarray    # (4,) x y z w
    stiffness: np.ndarray     # (3, 3) N/m
    velocity: np.ndarray      # (3,) m/s
    rotational_stiffness: np.ndarray | None = None    # (3, 3) N m/rad
    angular_velocity: np.ndarray | None = None        # (3,) rad/s
    damping_ratio: float | None = None
    stiffness_frame: int = 0  # 0: wam_base, 1: the attractor's axes

    @property
    def label(self) -> str:
        """The layout it came in (every field is a number, so a reader may check them all)."""
        return IMPEDANCE_LABEL if self.rotational_stiffness is None else IMPEDANCE_V2_LABEL


def _impedance_message(label: str, parts: list) -> Float64MultiArray:
    values = np.concatenate([np.asarray(v, float).ravel() for v in parts])
    size = _IMPEDANCE_SIZES[label]
    if values.size != size:
        raise ValueError(f'an {label} command has {size} values, got {values.size}')
    if not np.all(np.isfinite(values)):
        raise ValueError('refusing to send an impedance command with NaN or infinite values')
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=size)]
    msg.data = values.tolist()
    return msg


def encode_impedance(position, quaternion, stiffness, velocity=(0.0, 0.0,
                                                                0.0)) -> Float64MultiArray:
    """An ``impedance_v1`` command; ValueError if any value is not finite (never send NaN)."""
    return _impedance_message(IMPEDANCE_LABEL, [position, quaternion, stiffness, velocity])


def encode_impedance_v2(position, quaternion, stiffness, rotational_stiffness,
                        velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0),
                        damping_ratio: float = 1.0,
                        stiffness_frame: int = 0) -> Float64MultiArray:
    """An ``impedance_v2`` command (33 values, docs/interfaces.md): position (3,), quaternion
    (4,), stiffness (3, 3, N/m), rotational stiffness (3, 3, N m/rad), velocity (3,, m/s),
    angular velocity (3,, rad/s), damping ratio, stiffness frame (0: ``wam_base``, 1: the
    attractor's axes); ValueError if any value is not finite."""
    return _impedance_message(IMPEDANCE_V2_LABEL, [
        position, quaternion, stiffness, rotational_stiffness, velocity, angular_velocity,
        [damping_ratio], [stiffness_frame]])


def decode_impedance(msg: Float64MultiArray) -> ImpedanceCommand:
    """Inverse of :func:`encode_impedance` and :func:`encode_impedance_v2` (the layout from
    the label, or from the size when ``layout.dim`` is empty; structure only, the driver
    validates the values)."""
    data = np.asarray(msg.data, dtype=float)
    labels = [d.label for d in msg.layout.dim]
    if labels:
        label = labels[0]
        if len(labels) != 1 or label not in _IMPEDANCE_SIZES:
            raise ValueError(f'not an impedance command (layout.dim labels {labels})')
    else:
        sizes = {n: k for k, n in _IMPEDANCE_SIZES.items()}
        label = sizes.get(data.size, IMPEDANCE_LABEL)
    if data.size != _IMPEDANCE_SIZES[label]:
        raise ValueError(f'an {label} command has {_IMPEDANCE_SIZES[label]} values, got '
                         f'{data.size}')
    head = (data[0:3], data[3:7], data[7:16].reshape(3, 3))
    if label == IMPEDANCE_LABEL:
        return ImpedanceCommand(*head, data[16:19])
    return ImpedanceCommand(*head, data[25:28], data[16:25].reshape(3, 3), data[28:31],
                            float(data[31]), int(data[32]))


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


def path_message(positions, quaternions, *, frame_id: str, stamp: Time | None = None) -> Path:
    """A nav_msgs/Path through ``positions`` (T, 3) with ``quaternions`` (T, 4), or one
    quaternion (4,) for every pose."""
    path = Path()
    path.header.frame_id = frame_id
    if stamp is not None:
        path.header.stamp = stamp
    points = np.asarray(positions, float)
    q = np.broadcast_to(np.asarray(quaternions, float), (points.shape[0], 4))
    path.poses = [arrays_to_pose(p, r, frame_id, stamp) for p, r in zip(points, q)]
    return path


# ------------------------------------------------------------------------------ steering
STEERING_FIELDS = {
    'via_points': ('name', 'frame', 'position', 'orientation', 'time', 'phase', 'tolerance',
                   'angular_tolerance_deg'),
    'keep_out': ('name', 'frame', 'centre', 'radius', 'half_extents', 'orientation',
                 'velocity'),
}
"""``/reproducer/steer`` (std_msgs/String): one JSON object with any of ``via_points`` and
``keep_out`` (lists of objects with these fields), ``remove`` (names) and ``clear`` (true:
drop all first). See docs/interfaces.md ("Steering")."""
_STEERING_KEYS = ('via_points', 'keep_out', 'remove', 'clear')


class SteeringRequest(NamedTuple):
    """A decoded ``/reproducer/steer`` message: items (dicts of :data:`STEERING_FIELDS`)
    added or replaced by name, names removed, and whether everything is cleared first."""

    via_points: tuple[dict[str, Any], ...]
    keep_out: tuple[dict[str, Any], ...]
    remove: tuple[str, ...]
    clear: bool


def _items(doc: dict[str, Any], key: str) -> tuple[dict[str, Any], ...]:
    items = doc.get(key, [])
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ValueError(f'{key} must be a list of objects')
    for item in items:
        unknown = sorted(set(item) - set(STEERING_FIELDS[key]))
        if unknown:
            raise ValueError(f'{key}: unknown field(s) {", ".join(unknown)} (known: '
                             f'{", ".join(STEERING_FIELDS[key])})')
        if not isinstance(item.get('name'), str) or not item['name']:
            raise ValueError(f'every entry of {key} needs a non-empty "name"')
    return tuple(items)


def decode_steering(text: str) -> SteeringRequest:
    """Parse a ``/reproducer/steer`` message; ValueError with one line if it is not one."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f'not JSON ({exc.msg} at character {exc.pos})') from None
    if not isinstance(doc, dict):
        raise ValueError('a steering message is one JSON object')
    unknown = sorted(set(doc) - set(_STEERING_KEYS))
    if unknown:
        raise ValueError(f'unknown key(s) {", ".join(unknown)} (known: '
                         f'{", ".join(_STEERING_KEYS)})')
    remove = doc.get('remove', [])
    if not isinstance(remove, list) or not all(isinstance(n, str) for n in remove):
        raise ValueError('remove must be a list of names')
    if not isinstance(doc.get('clear', False), bool):
        raise ValueError('clear must be true or false')
    return SteeringRequest(_items(doc, 'via_points'), _items(doc, 'keep_out'), tuple(remove),
                           bool(doc.get('clear', False)))


def encode_steering(*, via_points: list[dict[str, Any]] | None = None,
                    keep_out: list[dict[str, Any]] | None = None,
                    remove: list[str] | None = None, clear: bool = False) -> str:
    """The ``/reproducer/steer`` message text (a client's side; arrays as lists)."""
    doc: dict[str, Any] = {}
    for key, value in (('via_points', via_points), ('keep_out', keep_out),
                       ('remove', remove)):
        if value:
            doc[key] = [_jsonable(v) for v in value]
    if clear:
        doc['clear'] = True
    return json.dumps(doc)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def steering_markers(via_points, regions, *, frame_id: str, stamp: Time | None = None,
                     ns: str = 'tp_gmm_steering') -> MarkerArray:
    """Via-points (green spheres of their tolerance, at least 1 cm) and keep-out regions (red,
    translucent: spheres, or boxes of their half extents plus rounding), all in the base
    frame: ``via_points`` a list of (position (3,), tolerance) and ``regions`` of (centre (3,),
    radius, half_extents (3,) or None, axes (3, 3)). A DELETEALL marker of ``ns`` first (a
    removed one disappears)."""
    out = MarkerArray()
    clear = Marker()
    clear.header.frame_id, clear.ns, clear.action = frame_id, ns, Marker.DELETEALL
    out.markers.append(clear)
    shapes = [(p, None, 2.0 * max(tol, 0.005) * np.ones(3), (0.1, 0.8, 0.2, 0.9), Marker.SPHERE)
              for p, tol in via_points]
    for centre, radius, half, axes in regions:
        size = 2.0 * (radius + (np.zeros(3) if half is None else np.asarray(half)))
        kind = Marker.SPHERE if half is None else Marker.CUBE
        shapes.append((centre, axes, size, (0.9, 0.1, 0.1, 0.35), kind))
    for i, (centre, axes, size, colour, kind) in enumerate(shapes):
        m = Marker()
        m.header.frame_id = frame_id
        if stamp is not None:
            m.header.stamp = stamp
        m.ns, m.id, m.type, m.action = ns, i, kind, Marker.ADD
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in centre)
        q = (0.0, 0.0, 0.0, 1.0) if axes is None else rotation_to_quaternion(np.asarray(axes))
        o = m.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in size)
        m.color.r, m.color.g, m.color.b, m.color.a = colour
        out.markers.append(m)
    return out
