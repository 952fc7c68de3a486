"""Bags -> demonstrations -> TP-GMM datapoints ``X`` and task parameters ``A``, ``b``.

By concern, each module importing only those before it:
:mod:`.options`, :mod:`.poses`, :mod:`.loading`, :mod:`.dataset`.

One bag is one demonstration. From it:

* **datapoints** ``[t, x, y, z]``: the tool point's position (``tool_pose_topic``, in the
  robot base frame) and ``t`` the time since the demonstration's first tool pose, in
  seconds; with ``learn_orientation`` ``[t, x, y, z, qx, qy, qz, qw]``, the tool's
  orientation too, its quaternions made continuous along the demonstration (each in the
  hemisphere of the previous one, so ``q`` and ``-q`` never alternate). Optionally resampled
  at ``resample_rate`` Hz on a uniform grid from 0 to the duration (positions linearly,
  orientations along the geodesic between neighbours); 0 keeps every recorded pose;
* **frames** (docs/interfaces.md), one per entry of ``frame_names`` / ``frame_topics`` /
  ``frame_modes`` (:func:`tp_gmm_nodes.task_layout.task_frame_config`), in that order: a
  frame with topic ``''`` is the fixed robot base (``A = I``, ``b = 0``); any other is the
  pose of an object on its topic (``A = blkdiag(1, R)``, ``b = [0, p]``), by its mode:

  ``'start'`` (the paper's setting): one pose for the whole demonstration, the latest at or
  before the first datapoint, or the first one after it if none came before (a detector may
  see the object only once the recording runs); ``'latest'``: per datapoint, the latest pose
  at or before it (datapoints before the first pose use the first one).

  The defaults are the dough task: ``robot`` (fixed) and ``dough`` on ``/dough/pose``, both
  ``'start'``. Every frame goes through :func:`tp_gmm_core.frames.task_frames_from_poses`
  (a fixed frame as the identity pose), one path for any number of frames.

Times come from the messages' ``header.stamp`` (``time_source='header'``, default: the
driver's and the detectors' clocks, sim time in simulation) or from the bag's receive
timestamps (``'bag'``). If a pose on any of the topics has a zero stamp (an unstamped
driver), the bag's timestamps are used for every topic and the demonstration's notes say so.
Poses are sorted by time; repeated times are dropped.

Only the pose topics are decoded: other topics (camera images, service events of
``ros2 bag record -a``, types outside the typestore) are never a reason to reject a bag; those
whose messages could not be decoded anyway are named in the demonstration's notes.

A bag is **rejected** with a reason (:class:`~tp_gmm_nodes.bag_io.BagError`, message
``'<bag>: <reason>'``, one line; more for the log in ``detail``) when: it is unreadable or
damaged (whatever the failure: :func:`load_demonstrations` turns any exception one bag
raises into that bag's reason), interrupted (unless ``use_incomplete_bags``), being
recorded, holds pose messages that are not of their type (a stored definition of another
type under that name), lacks the tool topic
or a frame topic (the reason names the topic and its frame) or has no messages on it, has a
topic of another type than ``pose_type`` (``frame_pose_type`` for the frame topics), has a
NaN/inf tool position (or, learning orientation, a NaN/inf or non-unit tool quaternion), a
NaN/inf or non-unit frame pose ("frames with NaN"), has a non-positive duration, too few
datapoints (``min_demo_datapoints``), or times of a frame topic and the tool topic from
different clocks (their medians more than an hour apart). Across bags, a demonstration whose
duration differs from the median duration by more than ``max_duration_ratio`` (either way)
is rejected.
"""
from __future__ import annotations

from .dataset import DemoSet, build_dataset, load_demonstrations
from .loading import load_demonstration
from .options import (
    POSE_TYPES,
    TIME_SOURCES,
    DemoOptions,
    normalize_pose_type,
)
from .poses import FramePoses, PoseSeries, RecordedDemo, poses_from_messages

__all__ = [
    'DemoOptions',
    'DemoSet',
    'FramePoses',
    'POSE_TYPES',
    'PoseSeries',
    'RecordedDemo',
    'TIME_SOURCES',
    'build_dataset',
    'load_demonstration',
    'load_demonstrations',
    'normalize_pose_type',
    'poses_from_messages',
]
