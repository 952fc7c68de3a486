"""Finding the dough in one image: colour segmentation, outline, ellipse fit, confidence checks."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
from tp_gmm_runtime.config import NodeConfig, parameter

from .camera import PinholeCamera
from .ellipse import EllipseFit, fit_dough_outline
from .images import validate_image

__all__ = ['REJECTION_REASONS', 'DetectionResult', 'DetectorConfig', 'DoughDetection',
           'Segmentation',
           'detect_dough', 'segment']

_EDGE_OFFSET_PX = 0.5
"""Contour points are the centres of the outermost dough pixels: half a pixel inside the edge."""


_HSV_MAX = (179, 255, 255)


def _hsv(value: tuple[int, int, int]) -> str | None:
    if all(0 <= v <= hi for v, hi in zip(value, _HSV_MAX)):
        return None
    return 'be 3 integers H in [0, 179], S and V in [0, 255]'


def _odd(value: int) -> str | None:
    return None if value % 2 == 1 else 'be odd'


@dataclass(frozen=True)
class DetectorConfig(NodeConfig):
    """Thresholds of :func:`detect_dough` (each is a ``dough_detector`` parameter of the same
    name).

    Colours are OpenCV 8-bit HSV (H in [0, 179], S and V in [0, 255]); a hue range with
    ``low > high`` wraps around red. Lengths in metres, areas in m^2, pixels as stated.
    """

    dough_hsv_low: tuple[int, int, int] = parameter(
        (8, 45, 60), 'Lower HSV bound of the dough colour (default beige RGB (235, 200, 140) is '
                     'H 19, S 103, V 235).',
        length=3, check=_hsv, rule='H <= 179, S, V <= 255', runtime=True)
    dough_hsv_high: tuple[int, int, int] = parameter(
        (32, 175, 255), 'Upper HSV bound of the dough colour '
                        '(excludes the pin, S 187, and grey, S ~0).',
        length=3, check=_hsv, rule='H <= 179, S, V <= 255', runtime=True)
    background_hsv_low: tuple[int, int, int] = parameter(
        (90, 50, 20), 'Lower HSV bound of the worktop (slate RGB (60, 80, 100) is H 105, S 102, V '
                      '100; the grey robot, S < 30, is not worktop).',
        length=3, check=_hsv, rule='H <= 179, S, V <= 255', runtime=True)
    background_hsv_high: tuple[int, int, int] = parameter(
        (130, 255, 235), 'Upper HSV bound of the worktop.', length=3, check=_hsv,
        rule='H <= 179, S, V <= 255', runtime=True)
    occlusion_handling: bool = parameter(True, 'Treat outline points next to a non-dough, '
                                               'non-worktop patch as hidden (pin, arm).',
                                         runtime=True)
    occluder_min_width: int = parameter(7, 'Occluders narrower than this (px) are ignored '
                                           '(anti-aliased edges, shaded dough walls).',
                                        ge=1, le=255, runtime=True)
    occluder_margin: int = parameter(3, 'Outline points within this distance '
                                        '(px) of an occluder are hidden.',
                                     ge=0, le=255, runtime=True)
    blur_kernel: int = parameter(5, 'Gaussian blur of the image before thresholding '
                                    '(px, odd; 1 = off): pixel noise.',
                                 ge=1, le=31, check=_odd, rule='odd', runtime=True)
    median_kernel: int = parameter(5, 'Median filter of the dough mask (px, odd; 1 = off): '
                                      'removes speckle noise.',
                                   ge=1, le=31, check=_odd, rule='odd', runtime=True)
    min_blob_pixels: int = parameter(150, 'Dough-coloured components smaller than this '
                                          '(px) are specks and ignored.',
                                     ge=1, le=1 << 28, runtime=True)
    fragment_ratio: float = parameter(0.1, 'Components at least this fraction of the largest one '
                                           'are analysed with it (pieces of the dough cut by the '
                                           'pin merge when one ellipse fits them all; a second '
                                           'dough is rejected).', gt=0, le=1, runtime=True)
    border_margin: int = parameter(2, 'A blob within this distance (px) of the image border is '
                                      'partly out of view: rejected.', ge=0, le=1000, runtime=True)
    dough_thickness: float = parameter(0.02, "Height (m) of the dough's top surface above the "
                                             "worktop; rays meet the plane z = this.",
                                       ge=0, le=1, runtime=True)
    min_area: float = parameter(0.003, 'Smallest plausible ellipse area (m^2).', gt=0, le=100,
                                runtime=True)
    max_area: float = parameter(0.25, 'Largest plausible ellipse area (m^2).', gt=0, le=100,
                                runtime=True)
    min_axis_ratio: float = parameter(1.08, 'Smallest major/minor ratio: a rounder dough has no '
                                            'reliable rolling direction.',
                                      ge=1, le=100, runtime=True)
    max_axis_ratio: float = parameter(4.0, 'Largest plausible major/minor ratio.', ge=1, le=100,
                                      runtime=True)
    max_fit_residual: float = parameter(0.003, 'Largest RMS distance (m) of the visible outline '
                                               'to the fitted ellipse.', gt=0, le=1, runtime=True)
    min_visible_fraction: float = parameter(0.5, "Smallest fraction of the ellipse's perimeter "
                                                 "seen unoccluded.",
                                            ge=0, le=1, runtime=True)
    min_quarter_fraction: float = parameter(0.05, 'Smallest fraction of each quarter of the '
                                                  'perimeter (between the axes) seen unoccluded.',
                                            ge=0, le=1, runtime=True)
    wall_correction: bool = parameter(True, "Map outline points of the dough's near side wall "
                                            "(bottom rim) onto the top rim.", runtime=True)

    def _check(self) -> None:
        super()._check()
        for lo, hi in (('dough_hsv_low', 'dough_hsv_high'), ('background_hsv_low',
                                                             'background_hsv_high')):
            a, b = getattr(self, lo), getattr(self, hi)
            if a[1] > b[1] or a[2] > b[2]:
                self._fail(lo, f'have S and V at most those of {hi} {b}')
        if self.min_area >= self.max_area:
            self._fail('min_area', f'be below max_area ({self.max_area})')
        if self.min_axis_ratio > self.max_axis_ratio:
            self._fail('min_axis_ratio', f'not exceed max_axis_ratio ({self.max_axis_ratio})')


@dataclass
class Segmentation:
    """Masks (H, W) uint8 (0 or 255) of one image."""

    dough: NDArray[np.uint8]
    """Dough-coloured pixels, median filtered."""
    occluder: NDArray[np.uint8]
    """Pixels near (within ``occluder_margin``) an occluder patch: outline points there are
    hidden."""


def _hsv_range(hsv: NDArray[np.uint8], low: Sequence[int],
               high: Sequence[int]) -> NDArray[np.uint8]:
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


@dataclass(frozen=True)
class DoughDetection:
    """A measured dough frame in ``wam_base``: origin at the centre of the top surface, x
    along the minor axis, z up (:attr:`rotation`, :attr:`quaternion`)."""

    position: NDArray[np.float64]
    """Centre of the dough's top surface, shape (3,) (m)."""
    yaw: float
    """Direction of the minor axis from the base x axis, folded into (-pi/2, pi/2] (rad)."""
    minor: float
    """Full length of the minor axis (m)."""
    major: float
    """Full length of the major axis (m)."""
    thickness: float
    """Height of the top surface above the worktop (m): the configured ``dough_thickness``,
    the plane the outline's camera rays are intersected with (one camera cannot measure it)."""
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


class _Rejected(Exception):
    """A check failed: carries the :class:`DetectionResult` that says why."""

    def __init__(self, reason: str, detail: str = '') -> None:
        super().__init__(reason)
        self.result = _reject(reason, detail)


def detect_dough(image: ArrayLike, camera: PinholeCamera,
                 config: DetectorConfig = DetectorConfig()) -> DetectionResult:
    """Find the dough in an RGB image and measure its frame (see the package docstring).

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
    try:
        labels, stats, blobs = _blobs(seg, config)
        uv, nxt, visible = _outline(labels, stats, blobs, seg)
        h = config.dough_thickness
        plane, fit, rms = _fit(uv, visible, camera, config)
        visible_fraction = _check_coverage(plane, nxt, visible, fit, rms, len(blobs), config)
        return DetectionResult(_measure(fit, rms, visible_fraction, int(visible.sum()), camera, h,
                                        config))
    except _Rejected as rejected:
        return rejected.result


def _blobs(seg: Segmentation, config: DetectorConfig,
           ) -> tuple[NDArray[np.int32], NDArray[np.int32], NDArray[np.intp]]:
    """Connected components of the dough mask: labels, stats and the blobs taking part."""
    _, labels, stats, _ = cv2.connectedComponentsWithStats(seg.dough, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    if areas.size == 0 or areas.max() < config.min_blob_pixels:
        raise _Rejected('no dough in view', 'no dough-coloured blob')
    threshold = max(config.min_blob_pixels, config.fragment_ratio * areas.max())
    blobs = 1 + np.flatnonzero(areas >= threshold)
    H, W = seg.dough.shape
    m = config.border_margin
    x0, y0 = stats[blobs, cv2.CC_STAT_LEFT], stats[blobs, cv2.CC_STAT_TOP]
    x1 = x0 + stats[blobs, cv2.CC_STAT_WIDTH] - 1
    y1 = y0 + stats[blobs, cv2.CC_STAT_HEIGHT] - 1
    if np.any((x0 <= m) | (y0 <= m) | (x1 >= W - 1 - m) | (y1 >= H - 1 - m)):
        raise _Rejected('dough partly out of view', 'a dough-coloured blob touches '
                                                    'the image border')
    return labels, stats, blobs


def _outline(labels: NDArray[np.int32], stats: NDArray[np.int32], blobs: NDArray[np.intp],
             seg: Segmentation,
             ) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.bool_]]:
    """Outline pixels (N, 2) of every blob, each one's neighbour along its contour, visibility."""
    pts_list, nxt_list = [], []
    offset = 0
    for lab in blobs:
        sx, sy = int(stats[lab, cv2.CC_STAT_LEFT]), int(stats[lab, cv2.CC_STAT_TOP])
        w, h = int(stats[lab, cv2.CC_STAT_WIDTH]), int(stats[lab, cv2.CC_STAT_HEIGHT])
        crop = (labels[sy:sy + h, sx:sx + w] == lab).astype(np.uint8)
        contours, _ = cv2.findContours(crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = max(contours, key=len).reshape(-1, 2) + (sx, sy)
        pts_list.append(c)
        nxt_list.append(offset + (np.arange(len(c)) + 1) % len(c))
        offset += len(c)
    uv = np.concatenate(pts_list).astype(np.float64)
    visible = seg.occluder[uv[:, 1].astype(int), uv[:, 0].astype(int)] == 0
    if visible.sum() < 20:
        raise _Rejected('dough occluded', f'only {int(visible.sum())} outline pixels visible')
    return uv, np.concatenate(nxt_list), visible


def _fit(uv: NDArray[np.float64], visible: NDArray[np.bool_], camera: PinholeCamera,
         config: DetectorConfig,
         ) -> tuple[NDArray[np.float64], EllipseFit, float]:
    """The outline on the top plane (N, 2), the ellipse fitted to its visible part, the RMS
    residual."""
    h = config.dough_thickness
    try:
        plane = camera.intersect_plane(uv, h)[:, :2]
    except ValueError as exc:
        raise _Rejected('outline off the worktop', str(exc)) from None
    cz = float(camera.position[2])
    wall_scale = (cz - h) / cz if (config.wall_correction and cz > h > 0) else 1.0
    try:
        fit, res = fit_dough_outline(plane[visible], camera.position[:2], wall_scale)
    except ValueError as exc:
        raise _Rejected('irregular outline', f'no ellipse fits it ({exc})') from None
    return plane, fit, float(np.sqrt(np.mean(res ** 2)))


def _check_coverage(plane: NDArray[np.float64], nxt: NDArray[np.intp], visible: NDArray[np.bool_],
                    fit: EllipseFit, rms: float, n_blobs: int, config: DetectorConfig) -> float:
    """Reject an irregular or too hidden outline; returns the visible fraction of the perimeter."""
    seg_len = np.linalg.norm(plane[nxt] - plane, axis=1)
    seen_len = np.where(visible & visible[nxt], seg_len, 0.0)
    perimeter = fit.perimeter
    visible_fraction = min(1.0, float(seen_len.sum()) / perimeter) if perimeter > 0 else 0.0
    # Seen length per quarter of the ellipse (between its axes): a fit from one side only
    # extrapolates the other side.
    rel = plane - fit.centre
    cy, sy = math.cos(fit.yaw), math.sin(fit.yaw)
    phi = np.arctan2(
        (-rel[:, 0] * sy + rel[:, 1] * cy) / fit.major,
        (rel[:, 0] * cy + rel[:, 1] * sy) / fit.minor,
    )
    quarter = (np.floor(phi / (np.pi / 2)).astype(int)) % 4
    quarter_seen = np.bincount(quarter, weights=seen_len, minlength=4) / (perimeter / 4)
    if rms > config.max_fit_residual:
        if n_blobs > 1:
            raise _Rejected('several doughs in view', f'{n_blobs} large dough-coloured '
                                                      'blobs that no single ellipse fits '
                                                      f'(fit residual {rms * 1000:.1f} mm)')
        raise _Rejected('irregular outline', f'fit residual {rms * 1000:.1f} mm > '
                                             f'{config.max_fit_residual * 1000:.1f} mm '
                                             '(noise, a torn or partly hidden dough)')
    if visible_fraction < config.min_visible_fraction:
        raise _Rejected('dough occluded', f'{visible_fraction:.0%} of its outline visible < '
                                          f'{config.min_visible_fraction:.0%}')
    if quarter_seen.min() < config.min_quarter_fraction:
        raise _Rejected('dough occluded', f'only {quarter_seen.min():.0%} of one quarter of its '
                                          f'outline visible < {config.min_quarter_fraction:.0%}')
    return visible_fraction


def _measure(fit: EllipseFit, rms: float, visible_fraction: float, n_points: int,
             camera: PinholeCamera,
             h: float, config: DetectorConfig) -> DoughDetection:
    """The detection, with the plausibility checks of its size and shape."""
    # Contour pixels are the centres of the outermost dough pixels: half a pixel inside.
    centre3 = np.array([fit.centre[0], fit.centre[1], h])
    try:
        grow = 2 * _EDGE_OFFSET_PX * camera.pixel_footprint(centre3)
    except ValueError as exc:
        raise _Rejected('outline off the worktop', 'dough centre not in front of '
                                                   f'the camera ({exc})') from None
    minor, major = fit.minor + grow, fit.major + grow
    area = math.pi * minor * major / 4
    if not config.min_area <= area <= config.max_area:
        raise _Rejected(
            'implausible size',
            f'area {area:.4f} m^2 outside '
            f'[{config.min_area:g}, {config.max_area:g}] ({minor:.3f} x {major:.3f} m)',
        )
    ratio = major / minor
    if ratio < config.min_axis_ratio:
        raise _Rejected('dough too round', 'no reliable rolling direction: '
                                           f'axis ratio {ratio:.3f} < {config.min_axis_ratio:g}')
    if ratio > config.max_axis_ratio:
        raise _Rejected('implausible size', f'axis ratio {ratio:.2f} > {config.max_axis_ratio:g}')
    return DoughDetection(position=centre3, yaw=fit.yaw, minor=minor, major=major, thickness=h,
                          residual=rms,
                          visible_fraction=visible_fraction, n_points=n_points)
