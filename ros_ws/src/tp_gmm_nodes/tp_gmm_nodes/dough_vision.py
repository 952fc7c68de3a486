"""Find the dough in a camera image and measure its frame on the worktop (no ROS import).

Pipeline of :func:`detect_dough` for one RGB image:

1. **Colour segmentation** (:func:`segment`): HSV thresholds give the dough mask (median
   filtered against noise) and the background (worktop) mask; what is neither, in patches
   wider than ``occluder_min_width`` pixels, is an *occluder* (rolling pin, robot arm).
2. **Blobs**: connected components of the dough mask. Specks below ``min_blob_pixels`` are
   ignored; every component at least ``fragment_ratio`` times the largest takes part (one
   dough cut in pieces by the pin, or a second dough: the ellipse fit tells them apart).
3. **Outline**: the external contours of those components. Contour points next to an
   occluder are *hidden* (their true edge is under the occluder); the others are *visible*.
4. **Image -> worktop geometry** (:class:`PinholeCamera`): each visible contour pixel is
   back-projected onto the plane of the dough's top surface ``z = dough_thickness`` of
   ``wam_base``, so the ellipse is fitted in metric coordinates, free of perspective.
   A camera off the dough's vertical also sees the near side wall: such outline points are
   those of the bottom rim, and are mapped back onto the top rim (:func:`fit_dough_outline`).
5. **Ellipse fit** (OpenCV ``fitEllipseDirect``) and **confidence checks**: RMS distance of
   the outline to the ellipse, visible fraction of the outline, area and axis ratio. Any
   doubt gives a :class:`DetectionResult` with a reason instead of a pose.

The dough frame (``docs/interfaces.md``): origin at the centre of the top surface, x along
the ellipse's minor axis, z up, yaw folded into (-pi/2, pi/2] (:func:`fold_yaw`).
:class:`PoseFilter` smooths jitter (exponential smoothing of the position, the axes and of
the doubled angle ``2 yaw``, so the ellipse's 180-degree symmetry never flips the
estimate), resets on a jump, and waits for ``confirm_frames`` consistent frames.
:class:`DoughTracker` adds the ``tracking`` / ``lost: <reason>`` status logic of the node.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping, Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.frames import quaternion_to_rotation, rotation_to_quaternion, validate_rotation, yaw_rotation
from tp_gmm_core.tasks import normalize_yaw

__all__ = [
    'CONFIG_DESCRIPTIONS',
    'SUPPORTED_ENCODINGS',
    'DetectionResult',
    'DetectorConfig',
    'DoughDetection',
    'DoughTracker',
    'EllipseFit',
    'PinholeCamera',
    'PoseFilter',
    'REJECTION_REASONS',
    'Segmentation',
    'TrackerOutput',
    'angle_difference',
    'detect_dough',
    'ellipse_distance',
    'fit_dough_outline',
    'fit_ellipse',
    'fold_yaw',
    'image_from_buffer',
    'segment',
    'validate_image',
]

SUPPORTED_ENCODINGS = ('rgb8', 'bgr8', 'rgba8', 'bgra8')
"""``sensor_msgs/Image`` encodings :func:`image_from_buffer` accepts (colour is needed)."""

_MAX_IMAGE_SIDE = 16384
_EDGE_OFFSET_PX = 0.5
"""Contour points are the centres of the outermost dough pixels: half a pixel inside the edge."""


# --------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------

def fold_yaw(yaw: float) -> float:
    """Yaw of the minor axis folded into (-pi/2, pi/2] (x axis away from the robot, +x half-plane)."""
    if not np.isfinite(yaw):
        raise ValueError(f'yaw must be finite, got {yaw!r}')
    return normalize_yaw(float(yaw))


def angle_difference(yaw_a: float, yaw_b: float) -> float:
    """Smallest angle (rad, in [0, pi/2]) between two axis directions (modulo pi)."""
    d = float(np.mod(yaw_a - yaw_b + np.pi / 2, np.pi) - np.pi / 2)
    return abs(d)


def _as_finite(value: ArrayLike, name: str, shape: tuple[int, ...] | None = None) -> NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be numeric, got {type(value).__name__}: {exc}') from None
    if shape is not None and arr.shape != shape:
        raise ValueError(f'{name} must have shape {shape}, got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} contains NaN or infinite values: {arr.tolist()}')
    return arr


def _as_int(value: object, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f'{name} must be an integer in [{lo}, {hi}], got {value!r}')
    if not lo <= int(value) <= hi:
        raise ValueError(f'{name} must be in [{lo}, {hi}], got {value}')
    return int(value)


# --------------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------------

def validate_image(image: ArrayLike) -> NDArray[np.uint8]:
    """An RGB image as a C-contiguous ``uint8`` array of shape (H, W, 3).

    Raises
    ------
    ValueError
        If it is not (H, W, 3) with ``1 <= H, W <= 16384``, or not of dtype uint8 (scale and
        cast float images yourself: the colour thresholds are 8-bit HSV).
    """
    if not isinstance(image, np.ndarray):
        raise ValueError(f'image must be a numpy array (H, W, 3) of uint8, got {type(image).__name__}')
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f'image must have shape (H, W, 3) (RGB), got {image.shape}')
    if not (1 <= image.shape[0] <= _MAX_IMAGE_SIDE and 1 <= image.shape[1] <= _MAX_IMAGE_SIDE):
        raise ValueError(f'image sides must be in [1, {_MAX_IMAGE_SIDE}], got {image.shape[:2]}')
    if image.dtype != np.uint8:
        raise ValueError(f'image must be uint8 (rgb8), got dtype {image.dtype}')
    return np.ascontiguousarray(image)


def image_from_buffer(data: bytes | bytearray | memoryview | ArrayLike, height: int, width: int,
                      encoding: str, step: int | None = None) -> NDArray[np.uint8]:
    """Decode the fields of a ``sensor_msgs/Image`` into an RGB array (H, W, 3) uint8.

    Parameters
    ----------
    data : bytes-like or uint8 array
        The pixel buffer (``msg.data``), rows of ``step`` bytes.
    height, width : int
        Image size in pixels.
    encoding : str
        One of :data:`SUPPORTED_ENCODINGS` (``rgb8`` as published by the simulator, ``bgr8``
        as many camera drivers do; alpha is dropped).
    step : int, optional
        Bytes per row (``msg.step``); default ``width * channels``. Padding is skipped.

    Raises
    ------
    ValueError
        On an unsupported encoding, a size out of range, a step shorter than a row, or a
        buffer shorter than ``height * step``.
    """
    if not isinstance(encoding, str) or encoding.lower() not in SUPPORTED_ENCODINGS:
        raise ValueError(f'unsupported image encoding {encoding!r}; publish one of {SUPPORTED_ENCODINGS}')
    enc = encoding.lower()
    height = _as_int(height, 'image height', 1, _MAX_IMAGE_SIDE)
    width = _as_int(width, 'image width', 1, _MAX_IMAGE_SIDE)
    channels = 4 if enc.endswith('a8') else 3
    row = width * channels
    step = row if step is None or (not isinstance(step, bool) and step == 0) else step
    step = _as_int(step, 'image step', 1, 1 << 30)
    if step < row:
        raise ValueError(f'image step {step} is shorter than a row of {width} {enc} pixels ({row} bytes)')
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8:
            raise ValueError(f'image data must be bytes or a uint8 array, got dtype {data.dtype}')
        buf = np.ascontiguousarray(data).reshape(-1)
    else:
        try:
            buf = np.frombuffer(memoryview(data), dtype=np.uint8)
        except (TypeError, ValueError) as exc:
            raise ValueError(f'image data must be bytes-like, got {type(data).__name__}: {exc}') from None
    need = (height - 1) * step + row
    if buf.size < need:
        raise ValueError(f'image data has {buf.size} bytes, {height}x{width} {enc} with step {step} '
                         f'needs at least {need}')
    if buf.size < height * step:   # the last row's padding may be missing
        buf = np.concatenate([buf, np.zeros(height * step - buf.size, np.uint8)])
    img = buf[:height * step].reshape(height, step)[:, :row].reshape(height, width, channels)
    img = img[:, :, :3]
    if enc.startswith('bgr'):
        img = img[:, :, ::-1]
    return np.ascontiguousarray(img)


# --------------------------------------------------------------------------------------------
# Camera geometry
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """A calibrated camera at a known pose: pixels <-> points of ``wam_base``.

    Parameters
    ----------
    K : array_like, shape (3, 3) or (9,)
        Intrinsic matrix (``CameraInfo.k``, row-major); pixel ``(u, v)`` = column, row of
        the pixel's centre (the OpenCV / ROS convention).
    width, height : int
        Image size in pixels.
    rotation : array_like, shape (3, 3)
        Axes of ``camera_optical`` (z forward, x right, y down) in ``wam_base`` (columns).
    position : array_like, shape (3,)
        Optical centre in ``wam_base`` (m).
    distortion : array_like, shape (n,), optional
        ``plumb_bob`` / ``rational_polynomial`` coefficients (``CameraInfo.d``); zeros or
        empty: an ideal pinhole.
    """

    K: NDArray[np.float64]
    width: int
    height: int
    rotation: NDArray[np.float64]
    position: NDArray[np.float64]
    distortion: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        K = _as_finite(self.K, 'camera K')
        if K.shape == (9,):
            K = K.reshape(3, 3)
        if K.shape != (3, 3):
            raise ValueError(f'camera K must be 3x3 (or 9 values row-major), got shape {K.shape}')
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise ValueError(f'camera K needs positive focal lengths fx, fy, got {K[0, 0]}, {K[1, 1]}; '
                             'is the camera calibrated (CameraInfo.k all zero means not)?')
        if not (K[1, 0] == 0 and np.allclose(K[2], [0.0, 0.0, 1.0])):
            raise ValueError(f'camera K must be upper triangular with last row [0, 0, 1], got {K.tolist()}')
        width = _as_int(self.width, 'camera width', 1, _MAX_IMAGE_SIDE)
        height = _as_int(self.height, 'camera height', 1, _MAX_IMAGE_SIDE)
        R = validate_rotation(_as_finite(self.rotation, 'camera rotation', (3, 3)), name='camera rotation', tol=1e-4)
        t = _as_finite(self.position, 'camera position', (3,))
        d = _as_finite(self.distortion, 'camera distortion').reshape(-1)
        if d.size and not np.any(d):
            d = np.zeros(0)
        if d.size not in (0, 4, 5, 8, 12, 14):
            raise ValueError(f'camera distortion must have 4, 5, 8, 12 or 14 coefficients (OpenCV), got {d.size}')
        for name, value in (('K', K), ('width', width), ('height', height), ('rotation', R),
                            ('position', t), ('distortion', d)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, '_K_inv', np.linalg.inv(K))

    @classmethod
    def from_ros(cls, k: ArrayLike, width: int, height: int, position: ArrayLike, quaternion: ArrayLike,
                 d: ArrayLike = (), distortion_model: str = 'plumb_bob') -> 'PinholeCamera':
        """From ``CameraInfo`` fields and the ``/camera/pose`` position and quaternion (x, y, z, w).

        Raises
        ------
        ValueError
            On an unsupported distortion model with non-zero coefficients, a non-unit
            quaternion, or any invalid intrinsic (see the class).
        """
        dist = _as_finite(np.asarray(d, dtype=np.float64).reshape(-1) if np.size(d) else np.zeros(0),
                          'camera distortion')
        if dist.size and np.any(dist) and distortion_model not in ('plumb_bob', 'rational_polynomial'):
            raise ValueError(f'unsupported distortion model {distortion_model!r} with non-zero coefficients; '
                             'use plumb_bob or rational_polynomial, or rectified images with d = 0')
        q = _as_finite(quaternion, 'camera quaternion', (4,))
        if np.abs(q).max() > 2.0:
            raise ValueError(f'camera quaternion {q.tolist()} is not unit length; expected (x, y, z, w) with norm 1')
        R = quaternion_to_rotation(q)
        return cls(K=k, width=width, height=height, rotation=R, position=position, distortion=dist)

    @property
    def optical_axis(self) -> NDArray[np.float64]:
        """Viewing direction (the optical z axis) in ``wam_base``, shape (3,)."""
        return self.rotation[:, 2].copy()

    def normalized(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Pixels (N, 2) -> undistorted normalised image coordinates (N, 2)."""
        uv = _as_finite(uv, 'pixels').reshape(-1, 2)
        if self.distortion.size:
            pts = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.distortion)
            return pts.reshape(-1, 2).astype(np.float64)
        h = np.c_[uv, np.ones(len(uv))] @ self._K_inv.T   # type: ignore[attr-defined]
        return h[:, :2] / h[:, 2:]

    def rays(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Directions (not unit) of the rays through pixels (N, 2), in ``wam_base``, shape (N, 3)."""
        xy = self.normalized(uv)
        return np.c_[xy, np.ones(len(xy))] @ self.rotation.T

    def intersect_plane(self, uv: ArrayLike, z: float) -> NDArray[np.float64]:
        """Points (N, 3) where the rays through pixels (N, 2) meet the plane ``z`` of ``wam_base``.

        Raises
        ------
        ValueError
            If a ray misses the plane in front of the camera (parallel, or the plane behind).
        """
        d = self.rays(uv)
        dz = d[:, 2]
        with np.errstate(divide='ignore', invalid='ignore'):
            s = (z - self.position[2]) / dz
        bad = ~(np.isfinite(s) & (s > 0))
        if np.any(bad):
            raise ValueError(f'{int(bad.sum())} of {len(d)} image rays do not meet the plane z = {z:g} m '
                             'in front of the camera; check /camera/pose (camera_optical in wam_base)')
        return self.position + s[:, None] * d

    def project(self, points: ArrayLike) -> NDArray[np.float64]:
        """Pixels (N, 2) of points (N, 3) of ``wam_base`` (points behind the camera give NaN)."""
        P = _as_finite(points, 'points').reshape(-1, 3)
        pc = (P - self.position) @ self.rotation        # camera coordinates
        out = np.full((len(P), 2), np.nan)
        front = pc[:, 2] > 1e-9
        if self.distortion.size:
            if np.any(front):
                img, _ = cv2.projectPoints(pc[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                           self.K, self.distortion)
                out[front] = img.reshape(-1, 2)
            return out
        xy = pc[front, :2] / pc[front, 2:]
        out[front] = xy @ self.K[:2, :2].T + self.K[:2, 2]
        return out

    def pixel_footprint(self, point: ArrayLike, z: float | None = None) -> float:
        """Side (m) of the square a pixel covers on the horizontal plane through ``point`` (3,)."""
        p = _as_finite(point, 'point', (3,))
        z = float(p[2]) if z is None else float(z)
        uv = self.project(p[None])[0]
        if not np.all(np.isfinite(uv)):
            raise ValueError(f'point {p.tolist()} is behind the camera')
        q = self.intersect_plane(np.array([uv, uv + [1.0, 0.0], uv + [0.0, 1.0]]), z)
        j = np.c_[q[1, :2] - q[0, :2], q[2, :2] - q[0, :2]]
        return float(np.sqrt(abs(np.linalg.det(j))))


# --------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------

_HSV_MAX = np.array([179, 255, 255])


@dataclass(frozen=True)
class DetectorConfig:
    """Thresholds of :func:`detect_dough` (each is a node parameter of the same name).

    Colours are OpenCV 8-bit HSV (H in [0, 179], S and V in [0, 255]); a hue range with
    ``low > high`` wraps around red. Lengths in metres, areas in m^2, pixels as stated.
    """

    dough_hsv_low: tuple[int, int, int] = (8, 45, 60)
    dough_hsv_high: tuple[int, int, int] = (32, 175, 255)
    background_hsv_low: tuple[int, int, int] = (90, 50, 20)
    background_hsv_high: tuple[int, int, int] = (130, 255, 235)
    occlusion_handling: bool = True
    occluder_min_width: int = 7
    occluder_margin: int = 3
    blur_kernel: int = 5
    median_kernel: int = 5
    min_blob_pixels: int = 150
    fragment_ratio: float = 0.1
    border_margin: int = 2
    dough_thickness: float = 0.02
    min_area: float = 0.003
    max_area: float = 0.25
    min_axis_ratio: float = 1.08
    max_axis_ratio: float = 4.0
    max_fit_residual: float = 0.003
    min_visible_fraction: float = 0.5
    min_quarter_fraction: float = 0.05
    wall_correction: bool = True

    def __post_init__(self) -> None:
        for name in ('dough_hsv_low', 'dough_hsv_high', 'background_hsv_low', 'background_hsv_high'):
            value = getattr(self, name)
            try:
                arr = np.asarray(value)
            except (TypeError, ValueError):
                arr = np.zeros(0)
            if arr.shape != (3,) or not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.bool_) \
                    or not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)) \
                    or np.any(arr < 0) or np.any(arr > _HSV_MAX):
                raise ValueError(f'{name} must be 3 integers H in [0, 179], S and V in [0, 255], got {value!r}')
            object.__setattr__(self, name, tuple(int(v) for v in arr))
        for lo, hi in (('dough_hsv_low', 'dough_hsv_high'), ('background_hsv_low', 'background_hsv_high')):
            a, b = getattr(self, lo), getattr(self, hi)
            if a[1] > b[1] or a[2] > b[2]:
                raise ValueError(f'{lo} S and V must not exceed those of {hi}, got {a} and {b}')
        for name, lo, hi in (('occluder_min_width', 1, 255), ('occluder_margin', 0, 255),
                             ('median_kernel', 1, 31), ('blur_kernel', 1, 31), ('min_blob_pixels', 1, 1 << 28),
                             ('border_margin', 0, 1000)):
            object.__setattr__(self, name, _as_int(getattr(self, name), name, lo, hi))
        for name in ('median_kernel', 'blur_kernel'):
            if getattr(self, name) % 2 == 0:
                raise ValueError(f'{name} must be odd, got {getattr(self, name)}')
        for name in ('occlusion_handling', 'wall_correction'):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f'{name} must be a bool, got {getattr(self, name)!r}')
        for name, lo, hi, lo_open in (('fragment_ratio', 0.0, 1.0, True), ('dough_thickness', 0.0, 1.0, False),
                                      ('min_area', 0.0, 100.0, True), ('max_area', 0.0, 100.0, True),
                                      ('min_axis_ratio', 1.0, 100.0, False), ('max_axis_ratio', 1.0, 100.0, False),
                                      ('max_fit_residual', 0.0, 1.0, True),
                                      ('min_visible_fraction', 0.0, 1.0, False),
                                      ('min_quarter_fraction', 0.0, 1.0, False)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not np.isfinite(v) or not (lo < v if lo_open else lo <= v) or v > hi:
                raise ValueError(f'{name} must be a number in {"(" if lo_open else "["}{lo}, {hi}], got {v!r}')
            object.__setattr__(self, name, float(v))
        if self.min_area >= self.max_area:
            raise ValueError(f'min_area must be < max_area, got {self.min_area} and {self.max_area}')
        if self.min_axis_ratio > self.max_axis_ratio:
            raise ValueError(f'min_axis_ratio must be <= max_axis_ratio, got {self.min_axis_ratio} '
                             f'and {self.max_axis_ratio}')

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'DetectorConfig':
        """Build from a mapping (e.g. node parameters); unknown keys are ignored."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: (tuple(v) if hasattr(v, '__len__') and not isinstance(v, (str, bytes)) else v)
                      for k, v in values.items() if k in names})

    def with_changes(self, **changes: Any) -> 'DetectorConfig':
        """A validated copy with some fields changed."""
        return replace(self, **changes)


CONFIG_DESCRIPTIONS: dict[str, str] = {
    'dough_hsv_low': ('Lower HSV bound of the dough colour (default beige RGB (235, 200, 140) is H 19, S 103, '
                      'V 235).'),
    'dough_hsv_high': 'Upper HSV bound of the dough colour (excludes the pin, S 187, and grey, S ~0).',
    'background_hsv_low': ('Lower HSV bound of the worktop (slate RGB (60, 80, 100) is H 105, S 102, V 100; '
                           'the grey robot, S < 30, is not worktop).'),
    'background_hsv_high': 'Upper HSV bound of the worktop.',
    'occlusion_handling': 'Treat outline points next to a non-dough, non-worktop patch as hidden (pin, arm).',
    'occluder_min_width': ('Occluders narrower than this (px) are ignored (anti-aliased edges, shaded dough '
                           'walls).'),
    'occluder_margin': 'Outline points within this distance (px) of an occluder are hidden.',
    'blur_kernel': 'Gaussian blur of the image before thresholding (px, odd; 1 = off): pixel noise.',
    'median_kernel': 'Median filter of the dough mask (px, odd; 1 = off): removes speckle noise.',
    'min_blob_pixels': 'Dough-coloured components smaller than this (px) are specks and ignored.',
    'fragment_ratio': ('Components at least this fraction of the largest one are analysed with it (pieces of '
                       'the dough cut by the pin merge when one ellipse fits them all; a second dough is '
                       'rejected).'),
    'border_margin': 'A blob within this distance (px) of the image border is partly out of view: rejected.',
    'dough_thickness': "Height (m) of the dough's top surface above the worktop; rays meet the plane z = this.",
    'min_area': 'Smallest plausible ellipse area (m^2).',
    'max_area': 'Largest plausible ellipse area (m^2).',
    'min_axis_ratio': 'Smallest major/minor ratio: a rounder dough has no reliable rolling direction.',
    'max_axis_ratio': 'Largest plausible major/minor ratio.',
    'max_fit_residual': 'Largest RMS distance (m) of the visible outline to the fitted ellipse.',
    'min_visible_fraction': "Smallest fraction of the ellipse's perimeter seen unoccluded.",
    'min_quarter_fraction': ('Smallest fraction of each quarter of the perimeter (between the axes) seen '
                             'unoccluded.'),
    'wall_correction': "Map outline points of the dough's near side wall (bottom rim) onto the top rim.",
}
"""What each :class:`DetectorConfig` field means (the node's parameter descriptions)."""


# --------------------------------------------------------------------------------------------
# Segmentation
# --------------------------------------------------------------------------------------------

@dataclass
class Segmentation:
    """Masks (H, W) uint8 (0 or 255) of one image."""

    dough: NDArray[np.uint8]
    """Dough-coloured pixels, median filtered."""
    occluder: NDArray[np.uint8]
    """Pixels near (within ``occluder_margin``) an occluder patch: outline points there are hidden."""


def _hsv_range(hsv: NDArray[np.uint8], low: Sequence[int], high: Sequence[int]) -> NDArray[np.uint8]:
    if low[0] <= high[0]:
        return cv2.inRange(hsv, np.array(low, np.uint8), np.array(high, np.uint8))
    a = cv2.inRange(hsv, np.array(low, np.uint8), np.array([179, high[1], high[2]], np.uint8))
    b = cv2.inRange(hsv, np.array([0, low[1], low[2]], np.uint8), np.array(high, np.uint8))
    return cv2.bitwise_or(a, b)


def _disk(diameter: int) -> NDArray[np.uint8]:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (diameter, diameter))


def segment(image: ArrayLike, config: DetectorConfig = DetectorConfig()) -> Segmentation:
    """Dough and occluder masks of an RGB image (H, W, 3) uint8 (see the module docstring)."""
    rgb = validate_image(image)
    if config.blur_kernel > 1:
        rgb = cv2.GaussianBlur(rgb, (config.blur_kernel, config.blur_kernel), 0)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    dough = _hsv_range(hsv, config.dough_hsv_low, config.dough_hsv_high)
    if config.median_kernel > 1:
        dough = cv2.medianBlur(dough, config.median_kernel)
    if config.occlusion_handling:
        background = _hsv_range(hsv, config.background_hsv_low, config.background_hsv_high)
        if config.median_kernel > 1:
            background = cv2.medianBlur(background, config.median_kernel)
        other = cv2.bitwise_not(cv2.bitwise_or(dough, background))
        if config.occluder_min_width > 1:
            other = cv2.morphologyEx(other, cv2.MORPH_OPEN, _disk(config.occluder_min_width))
        if config.occluder_margin > 0:
            other = cv2.dilate(other, _disk(2 * config.occluder_margin + 1))
    else:
        other = np.zeros_like(dough)
    return Segmentation(dough=dough, occluder=other)


# --------------------------------------------------------------------------------------------
# Ellipse fit
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class EllipseFit:
    """An ellipse in a plane: centre (2,), full axis lengths, direction of the minor axis (rad)."""

    centre: NDArray[np.float64]
    minor: float
    major: float
    yaw: float
    """Direction of the minor axis from the plane's x axis, folded into (-pi/2, pi/2]."""

    @property
    def area(self) -> float:
        return math.pi * self.minor * self.major / 4.0

    @property
    def perimeter(self) -> float:
        """Ramanujan's approximation of the perimeter."""
        a, b = self.major / 2, self.minor / 2
        h = ((a - b) / (a + b)) ** 2
        return math.pi * (a + b) * (1 + 3 * h / (10 + math.sqrt(4 - 3 * h)))

    def points(self, n: int = 100) -> NDArray[np.float64]:
        """Points (n, 2) on the ellipse."""
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        local = np.c_[self.minor / 2 * np.cos(a), self.major / 2 * np.sin(a)]
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return local @ np.array([[c, s], [-s, c]]) + self.centre


def fit_ellipse(points: ArrayLike) -> EllipseFit:
    """Least-squares ellipse (OpenCV ``fitEllipseDirect``, Fitzgibbon) through points (N, 2), N >= 5.

    Raises
    ------
    ValueError
        With fewer than 5 finite points, or points that determine no proper ellipse
        (collinear, a single point).
    """
    P = _as_finite(points, 'ellipse points')
    if P.ndim != 2 or P.shape[1] != 2 or P.shape[0] < 5:
        raise ValueError(f'ellipse points must have shape (N >= 5, 2), got {P.shape}')
    with np.errstate(over='ignore', invalid='ignore'):
        mean = P.mean(axis=0)
        scale = float(np.sqrt(((P - mean) ** 2).sum(axis=1).mean()))
    if not np.isfinite(scale) or not np.all(np.isfinite(mean)):
        raise ValueError('ellipse points are too large (overflow); use metres or pixels')
    if not scale > 1e-12:
        raise ValueError('ellipse points all coincide; no ellipse through them')
    Q = ((P - mean) / scale).astype(np.float32)
    try:
        (cx, cy), (w, h), angle = cv2.fitEllipseDirect(Q)
    except cv2.error as exc:
        raise ValueError(f'no ellipse fits the points: {exc}') from None
    vals = np.array([cx, cy, w, h, angle], dtype=np.float64)
    if not np.all(np.isfinite(vals)) or not (w > 1e-6 and h > 1e-6) or max(w, h) > 1e3:
        raise ValueError('the points determine no proper ellipse (collinear or degenerate)')
    theta = math.radians(angle)          # direction of the "width" axis
    if w <= h:
        minor, major, yaw = w, h, theta
    else:
        minor, major, yaw = h, w, theta + math.pi / 2
    return EllipseFit(centre=mean + scale * np.array([cx, cy]), minor=float(minor * scale),
                      major=float(major * scale), yaw=fold_yaw(yaw))


def ellipse_distance(ellipse: EllipseFit, points: ArrayLike) -> NDArray[np.float64]:
    """Approximate signed distance (Sampson, first order) of points (N, 2) to the ellipse, (N,).

    Positive outside. Accurate near the outline, which is where it is used.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 2) - ellipse.centre
    c, s = math.cos(ellipse.yaw), math.sin(ellipse.yaw)
    x = P[:, 0] * c + P[:, 1] * s           # along the minor axis
    y = -P[:, 0] * s + P[:, 1] * c          # along the major axis
    a2, b2 = (ellipse.minor / 2) ** 2, (ellipse.major / 2) ** 2
    f = x * x / a2 + y * y / b2 - 1.0
    g = 2.0 * np.sqrt(x * x / (a2 * a2) + y * y / (b2 * b2))
    return f / np.maximum(g, 1e-12)


def _outward_normals(ellipse: EllipseFit, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Gradient directions (not unit) of the ellipse's implicit function at points (N, 2)."""
    P = points - ellipse.centre
    c, s = math.cos(ellipse.yaw), math.sin(ellipse.yaw)
    x = P[:, 0] * c + P[:, 1] * s
    y = -P[:, 0] * s + P[:, 1] * c
    gx, gy = x / (ellipse.minor / 2) ** 2, y / (ellipse.major / 2) ** 2
    return np.c_[gx * c - gy * s, gx * s + gy * c]


def fit_dough_outline(points: ArrayLike, camera_xy: ArrayLike | None = None, wall_scale: float = 1.0,
                      iterations: int = 2) -> tuple[EllipseFit, NDArray[np.float64]]:
    """Fit the top rim of the dough to outline points on the plane of its top surface.

    A camera off the dough's vertical sees part of the side wall: along that stretch the
    outline is the bottom rim, which appears on the top plane as the top rim shrunk towards
    the camera's nadir ``c`` by ``wall_scale = (h_c - t) / h_c`` (camera height ``h_c``,
    dough thickness ``t``). The outline is the convex hull of both rims; a point ``p`` with
    outward normal ``n`` belongs to the bottom rim exactly where ``(p - c) . n < 0`` (the
    side facing the nadir), and is then mapped back to ``c + (p - c) / wall_scale``. The
    normals come from the previous fit (the first is off by at most half the wall's width,
    which hardly turns a normal), so a couple of alternations converge.

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Outline points on the top plane (m, ``wam_base`` x and y).
    camera_xy : array_like, shape (2,), optional
        The camera's nadir; ``None`` (or ``wall_scale == 1``) fits the points as they are.
    wall_scale : float
        In (0, 1].
    iterations : int
        Alternations of assignment and fit.

    Returns
    -------
    fit : EllipseFit
    residuals : ndarray, shape (N,)
        Distance of each point (mapped as assigned) to the ellipse.
    """
    P = _as_finite(points, 'outline points')
    fit = fit_ellipse(P)
    if camera_xy is None or not (0.0 < wall_scale < 1.0):
        return fit, np.abs(ellipse_distance(fit, P))
    c = _as_finite(camera_xy, 'camera_xy', (2,))
    B = c + (P - c) / wall_scale
    Q = P
    for _ in range(max(1, iterations)):
        bottom = np.einsum('ij,ij->i', P - c, _outward_normals(fit, P)) < 0
        Q = np.where(bottom[:, None], B, P)
        fit = fit_ellipse(Q)
    return fit, np.abs(ellipse_distance(fit, Q))


# --------------------------------------------------------------------------------------------
# Detection
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class DoughDetection:
    """A measured dough frame in ``wam_base``.

    ``position`` (3,) is the centre of the top surface, ``yaw`` the minor axis direction
    folded into (-pi/2, pi/2], ``minor``/``major`` the full axis lengths (m).
    """

    position: NDArray[np.float64]
    yaw: float
    minor: float
    major: float
    thickness: float
    residual: float = 0.0
    """RMS distance (m) of the visible outline to the ellipse."""
    visible_fraction: float = 1.0
    """Fraction of the perimeter seen unoccluded."""
    n_points: int = 0
    """Outline points used."""

    @property
    def rotation(self) -> NDArray[np.float64]:
        """Dough frame axes in ``wam_base`` (x minor axis, z up), shape (3, 3)."""
        return yaw_rotation(self.yaw)

    @property
    def quaternion(self) -> NDArray[np.float64]:
        """Orientation ``(x, y, z, w)``, shape (4,)."""
        return rotation_to_quaternion(self.rotation)

    @property
    def size(self) -> NDArray[np.float64]:
        """``/dough/size`` layout: (minor, major, thickness), shape (3,)."""
        return np.array([self.minor, self.major, self.thickness])


@dataclass(frozen=True)
class DetectionResult:
    """Outcome of :func:`detect_dough`: a detection, or ``None`` and why it was rejected."""

    detection: DoughDetection | None
    reason: str = ''
    """Short, stable reason (one of :data:`REJECTION_REASONS`): the status topic says it."""
    detail: str = ''
    """The reason with its figures, for the log."""

    @property
    def ok(self) -> bool:
        return self.detection is not None


REJECTION_REASONS = (
    'no dough in view',
    'several doughs in view',
    'dough partly out of view',
    'dough occluded',
    'irregular outline',
    'implausible size',
    'dough too round',
    'outline off the worktop',
)
"""Every ``DetectionResult.reason`` of a rejection."""


def _reject(reason: str, detail: str = '') -> DetectionResult:
    assert reason in REJECTION_REASONS
    return DetectionResult(None, reason, f'{reason}: {detail}' if detail else reason)


def detect_dough(image: ArrayLike, camera: PinholeCamera,
                 config: DetectorConfig = DetectorConfig()) -> DetectionResult:
    """Find the dough in an RGB image and measure its frame (see the module docstring).

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        RGB image of ``camera``.
    camera : PinholeCamera
    config : DetectorConfig

    Returns
    -------
    DetectionResult
        A :class:`DoughDetection`, or none and the reason when the dough is not seen with
        confidence (no dough, several doughs, partly out of view, occluded, irregular or
        implausible outline).

    Raises
    ------
    ValueError
        If the image is not an RGB uint8 array of the camera's size.
    """
    rgb = validate_image(image)
    if rgb.shape[:2] != (camera.height, camera.width):
        raise ValueError(f'image is {rgb.shape[1]}x{rgb.shape[0]} but the camera info says '
                         f'{camera.width}x{camera.height}')
    seg = segment(rgb, config)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(seg.dough, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    if areas.size == 0 or areas.max() < config.min_blob_pixels:
        return _reject('no dough in view', 'no dough-coloured blob')
    threshold = max(config.min_blob_pixels, config.fragment_ratio * areas.max())
    blobs = 1 + np.flatnonzero(areas >= threshold)
    H, W = seg.dough.shape
    m = config.border_margin
    x0, y0 = stats[blobs, cv2.CC_STAT_LEFT], stats[blobs, cv2.CC_STAT_TOP]
    x1 = x0 + stats[blobs, cv2.CC_STAT_WIDTH] - 1
    y1 = y0 + stats[blobs, cv2.CC_STAT_HEIGHT] - 1
    if np.any((x0 <= m) | (y0 <= m) | (x1 >= W - 1 - m) | (y1 >= H - 1 - m)):
        return _reject('dough partly out of view', 'a dough-coloured blob touches the image border')

    # Outline of every blob taking part; neighbours along a contour give arc lengths.
    pts_list, nxt_list = [], []
    offset = 0
    for i, lab in enumerate(blobs):
        sx, sy = int(x0[i]), int(y0[i])
        crop = (labels[sy:y1[i] + 1, sx:x1[i] + 1] == lab).astype(np.uint8)
        contours, _ = cv2.findContours(crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = max(contours, key=len).reshape(-1, 2) + (sx, sy)
        pts_list.append(c)
        nxt_list.append(offset + (np.arange(len(c)) + 1) % len(c))
        offset += len(c)
    uv = np.concatenate(pts_list).astype(np.float64)
    nxt = np.concatenate(nxt_list)
    visible = seg.occluder[uv[:, 1].astype(int), uv[:, 0].astype(int)] == 0
    if visible.sum() < 20:
        return _reject('dough occluded', f'only {int(visible.sum())} outline pixels visible')

    h = config.dough_thickness
    try:
        plane = camera.intersect_plane(uv, h)[:, :2]
    except ValueError as exc:
        return _reject('outline off the worktop', str(exc))
    cz = float(camera.position[2])
    wall_scale = (cz - h) / cz if (config.wall_correction and cz > h > 0) else 1.0
    try:
        fit, res = fit_dough_outline(plane[visible], camera.position[:2], wall_scale)
    except ValueError as exc:
        return _reject('irregular outline', f'no ellipse fits it ({exc})')

    seg_len = np.linalg.norm(plane[nxt] - plane, axis=1)
    seen_len = np.where(visible & visible[nxt], seg_len, 0.0)
    perimeter = fit.perimeter
    visible_fraction = min(1.0, float(seen_len.sum()) / perimeter) if perimeter > 0 else 0.0
    # Seen length per quarter of the ellipse (between its axes): a fit from one side only
    # extrapolates the other side.
    rel = plane - fit.centre
    cy, sy = math.cos(fit.yaw), math.sin(fit.yaw)
    phi = np.arctan2((-rel[:, 0] * sy + rel[:, 1] * cy) / fit.major, (rel[:, 0] * cy + rel[:, 1] * sy) / fit.minor)
    quarter = (np.floor(phi / (np.pi / 2)).astype(int)) % 4
    quarter_seen = np.bincount(quarter, weights=seen_len, minlength=4) / (perimeter / 4)
    rms = float(np.sqrt(np.mean(res ** 2)))
    n_blobs = len(blobs)
    if rms > config.max_fit_residual:
        if n_blobs > 1:
            return _reject('several doughs in view', f'{n_blobs} large dough-coloured blobs that no single '
                           f'ellipse fits (fit residual {rms * 1000:.1f} mm)')
        return _reject('irregular outline', f'fit residual {rms * 1000:.1f} mm > '
                       f'{config.max_fit_residual * 1000:.1f} mm (noise, a torn or partly hidden dough)')
    if visible_fraction < config.min_visible_fraction:
        return _reject('dough occluded', f'{visible_fraction:.0%} of its outline visible '
                       f'< {config.min_visible_fraction:.0%}')
    if quarter_seen.min() < config.min_quarter_fraction:
        return _reject('dough occluded', f'only {quarter_seen.min():.0%} of one quarter of its outline '
                       f'visible < {config.min_quarter_fraction:.0%}')
    # Contour pixels are the centres of the outermost dough pixels: half a pixel inside.
    centre3 = np.array([fit.centre[0], fit.centre[1], h])
    try:
        grow = 2 * _EDGE_OFFSET_PX * camera.pixel_footprint(centre3)
    except ValueError as exc:
        return _reject('outline off the worktop', f'dough centre not in front of the camera ({exc})')
    minor, major = fit.minor + grow, fit.major + grow
    area = math.pi * minor * major / 4
    if not config.min_area <= area <= config.max_area:
        return _reject('implausible size', f'area {area:.4f} m^2 outside '
                       f'[{config.min_area:g}, {config.max_area:g}] ({minor:.3f} x {major:.3f} m)')
    ratio = major / minor
    if ratio < config.min_axis_ratio:
        return _reject('dough too round', f'no reliable rolling direction: axis ratio {ratio:.3f} '
                       f'< {config.min_axis_ratio:g}')
    if ratio > config.max_axis_ratio:
        return _reject('implausible size', f'axis ratio {ratio:.2f} > {config.max_axis_ratio:g}')
    return DetectionResult(DoughDetection(position=centre3, yaw=fit.yaw, minor=minor, major=major,
                                          thickness=h, residual=rms, visible_fraction=visible_fraction,
                                          n_points=int(visible.sum())))


# --------------------------------------------------------------------------------------------
# Smoothing and tracking
# --------------------------------------------------------------------------------------------

class PoseFilter:
    """Exponential smoothing of dough detections; resets on a jump; confirms new doughs.

    Position and axis lengths are smoothed directly; the yaw through the unit vector of its
    double ``(cos 2 yaw, sin 2 yaw)``, which is the same for both directions of the axis, so
    detections on either side of the fold at +-pi/2 average correctly and the output is
    folded again into (-pi/2, pi/2].

    Parameters
    ----------
    time_constant : float
        Smoothing time constant (s); the weight of a new detection after ``dt`` seconds is
        ``1 - exp(-dt / time_constant)``; 0 disables smoothing.
    jump_distance : float
        A detection farther (m) than this from the estimate restarts the filter (dough moved).
    jump_angle : float
        Same for the axis direction (rad).
    confirm_frames : int
        Consecutive consistent detections needed before :meth:`update` returns a pose.
    """

    def __init__(self, time_constant: float = 0.15, jump_distance: float = 0.03,
                 jump_angle: float = math.radians(10.0), confirm_frames: int = 2) -> None:
        for name, v in (('time_constant', time_constant), ('jump_distance', jump_distance),
                        ('jump_angle', jump_angle)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not np.isfinite(v) or v < 0:
                raise ValueError(f'{name} must be a finite number >= 0, got {v!r}')
        if not (jump_distance > 0 and jump_angle > 0):
            raise ValueError(f'jump_distance and jump_angle must be > 0, got {jump_distance}, {jump_angle}')
        self.time_constant = float(time_constant)
        self.jump_distance = float(jump_distance)
        self.jump_angle = float(jump_angle)
        self.confirm_frames = _as_int(confirm_frames, 'confirm_frames', 1, 1000)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate (after a lost dough)."""
        self._pos: NDArray[np.float64] | None = None
        self._dir = np.zeros(2)
        self._axes = np.zeros(2)
        self._t = 0.0
        self._count = 0
        self._last: DoughDetection | None = None

    @property
    def confirmed(self) -> bool:
        return self._pos is not None and self._count >= self.confirm_frames

    def _start(self, det: DoughDetection, t: float) -> None:
        self._pos = np.array(det.position, dtype=np.float64)
        self._dir = np.array([math.cos(2 * det.yaw), math.sin(2 * det.yaw)])
        self._axes = np.array([det.minor, det.major])
        self._t = t
        self._count = 1

    def is_jump(self, det: DoughDetection) -> bool:
        """Whether ``det`` is too far from the current estimate to be the same dough at rest."""
        if self._pos is None:
            return False
        yaw = 0.5 * math.atan2(self._dir[1], self._dir[0])
        return bool(np.linalg.norm(det.position - self._pos) > self.jump_distance
                    or angle_difference(det.yaw, yaw) > self.jump_angle)

    def update(self, det: DoughDetection, t: float) -> DoughDetection | None:
        """Add a detection at time ``t`` (s); the smoothed detection once confirmed, else ``None``.

        A time going backwards (a restarted simulation, a looped bag) restarts the filter.
        """
        if not np.isfinite(t):
            raise ValueError(f'time must be finite, got {t!r}')
        if self._pos is None or t < self._t or self.is_jump(det):
            self._start(det, t)
        else:
            dt = t - self._t
            alpha = 1.0 if self.time_constant == 0 else 1.0 - math.exp(-dt / self.time_constant)
            self._pos = self._pos + alpha * (det.position - self._pos)
            new_dir = np.array([math.cos(2 * det.yaw), math.sin(2 * det.yaw)])
            d = self._dir + alpha * (new_dir - self._dir)
            self._dir = d / max(float(np.linalg.norm(d)), 1e-12)
            self._axes = self._axes + alpha * (np.array([det.minor, det.major]) - self._axes)
            self._t = t
            self._count += 1
        if self._count < self.confirm_frames:
            return None
        yaw = fold_yaw(0.5 * math.atan2(self._dir[1], self._dir[0]))
        assert self._pos is not None
        return replace(det, position=self._pos.copy(), yaw=yaw, minor=float(self._axes[0]),
                       major=float(self._axes[1]))


@dataclass(frozen=True)
class TrackerOutput:
    """What the node does after a frame: publish ``pose`` (if not None), the status if changed."""

    pose: DoughDetection | None
    status: str
    status_changed: bool
    detail: str = ''
    """Why this frame gave no pose, with figures, for the log ('' when it gave one)."""


class DoughTracker:
    """Detection, smoothing and the ``tracking`` / ``lost: <reason>`` status of the node.

    Every frame either gives a confident, confirmed pose (published, status ``tracking``)
    or none. After ``lost_frames`` consecutive frames without a pose the status becomes
    ``lost: <reason>`` (a short, stable reason, so a lost status does not flicker with the
    figures of every frame) and the filter is reset, so a dough seen again is confirmed
    afresh; :meth:`timeout` (no image for a while) reports lost at once. A frame without a
    pose never repeats an older pose.

    Parameters
    ----------
    config : DetectorConfig
    pose_filter : PoseFilter, optional
    lost_frames : int
        Consecutive frames without a pose before a tracked dough is reported lost.
    """

    INITIAL_STATUS = 'lost: waiting for camera images'

    def __init__(self, config: DetectorConfig = DetectorConfig(), pose_filter: PoseFilter | None = None,
                 lost_frames: int = 3) -> None:
        if not isinstance(config, DetectorConfig):
            raise ValueError(f'config must be a DetectorConfig, got {type(config).__name__}')
        self.config = config
        self.filter = PoseFilter() if pose_filter is None else pose_filter
        self.lost_frames = _as_int(lost_frames, 'lost_frames', 1, 100000)
        self.status = self.INITIAL_STATUS
        self._misses = 0

    @property
    def tracking(self) -> bool:
        return self.status == 'tracking'

    def _set_status(self, status: str, pose: DoughDetection | None, detail: str) -> TrackerOutput:
        changed = status != self.status
        self.status = status
        return TrackerOutput(pose, status, changed, detail)

    def process(self, image: ArrayLike, camera: PinholeCamera, t: float) -> TrackerOutput:
        """One camera frame at time ``t`` (s, the image stamp); bad pixels give a miss, not an error."""
        try:
            result = detect_dough(image, camera, self.config)
        except ValueError as exc:
            return self.miss('bad image', str(exc))
        if not result.ok:
            return self.miss(result.reason, result.detail)
        assert result.detection is not None
        pose = self.filter.update(result.detection, t)
        if pose is None:
            return TrackerOutput(None, self.status, False, 'confirming a newly seen dough pose')
        self._misses = 0
        return self._set_status('tracking', pose, '')

    def miss(self, reason: str, detail: str = '') -> TrackerOutput:
        """A frame (or an input) that gave no pose, for ``reason`` (short) with ``detail`` (log)."""
        self._misses += 1
        detail = detail or reason
        if self._misses >= self.lost_frames or not self.tracking:
            self.filter.reset()
            return self._set_status(f'lost: {reason}', None, detail)
        return TrackerOutput(None, self.status, False, detail)

    def timeout(self, reason: str) -> TrackerOutput:
        """Inputs stopped (e.g. no image for the node's timeout): lost at once."""
        self._misses = max(self._misses, self.lost_frames)
        self.filter.reset()
        return self._set_status(f'lost: {reason}', None, reason)
