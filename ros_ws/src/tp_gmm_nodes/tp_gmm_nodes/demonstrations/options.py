"""How demonstrations are read from bags: the options (:class:`DemoOptions`) and pose types."""
from __future__ import annotations

from dataclasses import dataclass

from tp_gmm_runtime.config import parameter

from ..task_layout import task_frame_config

__all__ = [
    'DemoOptions',
    'MAX_CLOCK_GAP',
    'normalize_pose_type',
    'POSE_TYPES',
    'TIME_SOURCES',
    'UNIT_TOLERANCE',
]


POSE_TYPES = ('geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/PoseWithCovarianceStamped',
              'geometry_msgs/msg/TransformStamped')
TIME_SOURCES = ('header', 'bag')
MAX_CLOCK_GAP = 3600.0
"""Seconds between the median times of two topics beyond which their clocks differ."""
UNIT_TOLERANCE = 1e-3
"""Largest accepted ``| |q| - 1 |`` of a recorded quaternion (as :mod:`tp_gmm_core.frames`)."""


def normalize_pose_type(name: str) -> str:
    """Full type name of a supported pose type; accepts ``PoseStamped``,
    ``geometry_msgs/PoseStamped``."""
    text = str(name).strip()
    for full in POSE_TYPES:
        short = full.rsplit('/', 1)[1]
        if text in (full, short, f'geometry_msgs/{short}', f'geometry_msgs.msg.{short}'):
            return full
    raise ValueError(f'pose type {name!r} is not supported; use one of {", ".join(POSE_TYPES)}')


def _absolute_topic(value: str) -> str | None:
    if value.startswith('/') and value.strip() == value and len(value) >= 2:
        return None
    return 'be an absolute topic name like /wam/tool_pose'


def _ratio(value: float) -> str | None:
    return None if value == 0 or value >= 1 else 'be 0 (off) or a factor >= 1'


@dataclass(frozen=True)
class DemoOptions(task_frame_config(runtime=True)):  # type: ignore[misc]
    """How bags become demonstrations (see the module docstring); the trainer's parameters.

    The task frames (``frame_names``, ``frame_topics``, ``frame_modes``; ``.frames``) come
    from :func:`tp_gmm_nodes.task_layout.task_frame_config`.
    """

    tool_pose_topic: str = parameter('/wam/tool_pose', 'Topic of the tool point pose '
                                                       '(the datapoints).',
                                     check=_absolute_topic, runtime=True)
    pose_type: str = parameter('geometry_msgs/msg/PoseStamped',
                               'Message type of tool_pose_topic: geometry_msgs/msg/PoseStamped, '
                               'PoseWithCovarianceStamped or TransformStamped.',
                               convert=lambda v: normalize_pose_type(v), runtime=True)
    frame_pose_type: str = parameter('', 'Message type of every frame topic (one of those of '
                                         'pose_type); empty: same as pose_type.',
                                     convert=lambda v: normalize_pose_type(v) if v else v,
                                     runtime=True)
    learn_orientation: bool = parameter(
        False, 'Learn the tool orientation too: datapoints [t, x, y, z, qx, qy, qz, qw] and a '
        'PoseTPGMM (model_type TPGMM only); false: [t, x, y, z], the orientation is not read.',
        runtime=True)
    time_source: str = parameter('header', "'header': times from header.stamp "
                                           "(falls back to bag times if a stamp is zero); 'bag': "
                                           "the bag's receive timestamps.",
                                 choices=TIME_SOURCES, runtime=True)
    resample_rate: float = parameter(50.0, 'Datapoints per second after resampling each '
                                           'demonstration uniformly (linear interpolation; '
                                           'orientations along the geodesic); 0 keeps every '
                                           'recorded pose.', ge=0, runtime=True)
    min_demo_datapoints: int = parameter(10, 'Fewest datapoints of one demonstration; '
                                             'shorter ones are rejected.', ge=2, runtime=True)
    max_duration_ratio: float = parameter(3.0, 'Reject a demonstration whose duration differs '
                                               'from the median by more than this factor; '
                                               '0 disables the check.',
                                          check=_ratio, rule='0 or >= 1', runtime=True)
    use_incomplete_bags: bool = parameter(False, 'Train also on what was recovered '
                                                 'from interrupted or damaged bags '
                                                 '(default: skip them with a note).', runtime=True)

    def _check(self) -> None:
        super()._check()
        if self.tool_pose_topic in self.frame_topics:
            self._fail('frame_topics', f'not include tool_pose_topic {self.tool_pose_topic}')
        if not self.frame_pose_type:
            object.__setattr__(self, 'frame_pose_type', self.pose_type)
