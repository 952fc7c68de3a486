"""From detections to a tracked dough pose: smoothing, confirmation, the ``tracking`` / ``lost``
status.

:class:`DoughDetectorConfig` holds the ``dough_detector`` node's parameters: the tracker's
(:class:`TrackerConfig`) and the detection thresholds (:class:`~.detection.DetectorConfig`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.tasks import normalize_yaw
from tp_gmm_runtime.config import NodeConfig, parameter

from ._checks import as_int
from .camera import PinholeCamera
from .detection import DetectorConfig, DoughDetection, detect_dough

__all__ = ['DoughDetectorConfig', 'DoughTracker', 'PoseFilter', 'TrackerConfig', 'TrackerOutput',
           'angle_difference']


def angle_difference(yaw_a: float, yaw_b: float) -> float:
    """Smallest angle (rad, in [0, pi/2]) between two axis directions (modulo pi)."""
    return abs(normalize_yaw(yaw_a - yaw_b))


def _frame_id(value: str) -> str | None:
    return None if value else 'be a non-empty frame id'


@dataclass(frozen=True)
class TrackerConfig(NodeConfig):
    """How detections become a published pose and a status (``dough_detector`` parameters)."""

    base_frame: str = parameter('wam_base', 'Frame of the published pose; /camera/pose must be '
                                            'given in it.',
                                check=_frame_id, runtime=True)
    image_timeout: float = parameter(1.0, 'No image for this long (s, wall clock) reports '
                                          'the dough lost.', gt=0, runtime=True)
    lost_frames: int = parameter(3, 'Consecutive frames without a confident detection before '
                                    'a tracked dough is reported lost (no pose is published '
                                    'for any of them).', ge=1, le=100000,
                                 runtime=True)
    confirm_frames: int = parameter(2, 'Consecutive consistent detections before a newly seen (or '
                                       'moved) dough is published.', ge=1, le=1000, runtime=True)
    smoothing_time_constant: float = parameter(0.15, 'Exponential smoothing time constant '
                                                     '(s) of position, axes and doubled yaw; '
                                                     '0 = no smoothing.', ge=0, runtime=True)
    jump_distance: float = parameter(0.03, 'A detection farther (m) than this from the estimate '
                                           'restarts the filter (dough moved).',
                                     gt=0, runtime=True)
    jump_angle_deg: float = parameter(10.0, 'Same for the minor axis direction (degrees).', gt=0,
                                      runtime=True)


@dataclass(frozen=True)
class DoughDetectorConfig(DetectorConfig, TrackerConfig):
    """Every ``dough_detector`` parameter: the tracker's first, then the detection thresholds."""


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
            raise ValueError(f'jump_distance and jump_angle must be > 0, got {jump_distance}, '
                             f'{jump_angle}')
        self.time_constant = float(time_constant)
        self.jump_distance = float(jump_distance)
        self.jump_angle = float(jump_angle)
        self.confirm_frames = as_int(confirm_frames, 'confirm_frames', 1, 1000)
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
        yaw = normalize_yaw(0.5 * math.atan2(self._dir[1], self._dir[0]))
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

    def __init__(self, config: DetectorConfig = DetectorConfig(),
                 pose_filter: PoseFilter | None = None,
                 lost_frames: int = 3) -> None:
        if not isinstance(config, DetectorConfig):
            raise ValueError(f'config must be a DetectorConfig, got {type(config).__name__}')
        self.config = config
        self.filter = PoseFilter() if pose_filter is None else pose_filter
        self.lost_frames = as_int(lost_frames, 'lost_frames', 1, 100000)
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
        """One camera frame at time ``t`` (s, the image stamp); bad pixels give a miss, not an
        error."""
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
        """A frame (or an input) that gave no pose, for ``reason`` (short) with ``detail``
        (log)."""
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

    @classmethod
    def from_config(cls, config: DoughDetectorConfig, status: str | None = None) -> DoughTracker:
        """The tracker of a node configuration (``status`` carried over from a previous one)."""
        pose_filter = PoseFilter(time_constant=config.smoothing_time_constant,
                                 jump_distance=config.jump_distance,
                                 jump_angle=math.radians(config.jump_angle_deg),
                                 confirm_frames=config.confirm_frames)
        tracker = cls(config, pose_filter, lost_frames=config.lost_frames)
        if status is not None:
            tracker.status = status
        return tracker
