"""Real-time reproduction logic of the ``reproducer`` node, without ROS, by concern in an acyclic
order: :mod:`.config`, :mod:`.model`, :mod:`.frames`, :mod:`.orientation`, :mod:`.retrieval`,
:mod:`.commands`, :mod:`.start`, :mod:`.control` (each imports only those before it).


* :class:`ReproducerConfig`: the node's parameters (declared once, see
  :mod:`tp_gmm_runtime.config`).
* :func:`check_model` says whether a model can be served with the configured task frames
  (:class:`~tp_gmm_nodes.task_layout.TaskLayout` of its header) and how
  (:class:`ServedModel`: position-only or pose model, where the orientation comes from).
* :class:`TaskFrames` turns validated poses of the configured frames (any P >= 1, the fixed
  base frame anywhere) into the paper's task parameters and tells when they moved enough
  to recompute products.
* :func:`make_retriever` is the configured retrieval of the served model (the core's
  :class:`~tp_gmm_core.retrieval.Retriever`: optimal-control tracking of the products by
  default, re-planned from the command's state when a frame moves; or GMR), and
  :func:`frame_products` the Eq. 5 products of a frame set, computed once and shared by the
  publication, the control tick and the visualisation.
* :class:`ToolOrientation`: the commanded orientation, retrieved (pose models) or from a
  frame's axes (the dough's).
* :class:`~tp_gmm_nodes.impedance.ImpedancePolicy` (re-exported here) turns a GMR output
  into the translational and rotational stiffness of the 6-D command (``impedance_v2``).
* :class:`Movement` advances the movement's time and pauses it while the driver is silent.
* :class:`MovementController` is one movement: it starts where the robot is (``'lqt'``:
  planned from there; a GMR retrieval: the offset to the retrieved start blended out,
  :class:`~tp_gmm_core.start.StartBlend`), and each control tick gives movement time, the
  retrieval's step, the impedance command with its safety bounds (speed, z floor), driver
  silence and stale frames, all returned as a :class:`Tick` (the command to send and the
  events to log); the node only publishes and logs.

Everything raises :class:`ValueError` with a reason on bad input; the node logs the reason
and tells the robot to hold.
"""
from __future__ import annotations

from ..impedance import ImpedancePolicy
from .commands import Command, Event, Movement, Tick, safe_attractor
from .config import ORIENTATIONS, PLAN_SPEED_FRACTION, ReproducerConfig
from .control import MovementController
from .frames import FrameSet, TaskFrames
from .model import ServedModel, check_model, model_duration, retrieval_mismatch
from .orientation import ToolOrientation, tool_orientation
from .retrieval import frame_products, make_retriever
from .start import StartPlan, plan_start

__all__ = [
    'check_model',
    'Command',
    'Event',
    'frame_products',
    'FrameSet',
    'ImpedancePolicy',
    'make_retriever',
    'model_duration',
    'Movement',
    'MovementController',
    'ORIENTATIONS',
    'PLAN_SPEED_FRACTION',
    'plan_start',
    'ReproducerConfig',
    'retrieval_mismatch',
    'safe_attractor',
    'ServedModel',
    'StartPlan',
    'TaskFrames',
    'Tick',
    'tool_orientation',
    'ToolOrientation',
]
