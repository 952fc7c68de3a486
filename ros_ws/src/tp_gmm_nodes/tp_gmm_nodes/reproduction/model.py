"""Model admission: whether a model can be served with the configured task frames, and how."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..task_layout import (
    POSE_DIMS,
    POSITION_DIMS,
    TaskLayout,
)
from .config import ReproducerConfig

__all__ = ['check_model', 'model_duration', 'retrieval_mismatch', 'ServedModel']


@dataclass(frozen=True)
class ServedModel:
    """How the reproducer serves an accepted model (:func:`check_model`).

    ``layout`` is the model's task (frames, dims); ``pose`` whether it learned the tool
    orientation (:class:`~tp_gmm_core.PoseTPGMM`, D = 8); ``orientation`` the resolved
    source of the commanded orientation, ``'model'`` or ``'frame_axis'``.
    """

    layout: TaskLayout
    pose: bool
    orientation: str

    @property
    def kind(self) -> str:
        return 'pose' if self.pose else 'position'


def check_model(model: Any, config: ReproducerConfig | None = None) -> ServedModel:
    """Whether the reproducer configured by ``config`` (default: the dough task) serves ``model``.

    Served: position-only models (D = 4, ``[t, x, y, z]``: TP-GMM and the baselines) and pose
    models (:class:`~tp_gmm_core.PoseTPGMM`, D = 8) whose frames (the header's
    ``training['task']``, else the dough task) match the configured frames in number, order,
    names and fixed base frame.

    Raises
    ------
    ValueError
        One line saying why not: not fitted, a D it cannot serve, other frames, or an
        orientation setting the model cannot give.
    """
    config = config if config is not None else ReproducerConfig()
    try:
        k, p, d = model.dims
        capabilities, retrievals = model.capabilities, model.retrievals
    except (AttributeError, ValueError) as exc:
        raise ValueError(f'not a fitted task-parameterized model ({exc})') from None
    pose = 'poses' in capabilities
    if config.retrieval not in retrievals:
        raise ValueError(f'retrieval is {config.retrieval!r} but a {model.model_type} serves '
                         f"{', '.join(retrievals)}: set retrieval to one of them")
    if d != (len(POSE_DIMS) if pose else len(POSITION_DIMS)):
        raise ValueError(f'the model has D = {d}; the reproducer needs D = 4 ([t, x, y, z]) '
                         'or, for a PoseTPGMM, D = 8 ([t, x, y, z, qx, qy, qz, qw])')
    layout = TaskLayout.from_header(getattr(model, 'training_metadata_', None), d)
    if layout.n_frames != p:
        raise ValueError(f'the model has P = {p} frames but its header lists '
                         f'{layout.n_frames} ({[f.name for f in layout.frames]})')
    mismatch = layout.mismatch(TaskLayout(config.frames, layout.dims))
    if mismatch:
        raise ValueError(mismatch)
    orientation = config.orientation
    if orientation == 'auto':
        orientation = 'model' if pose else 'frame_axis'
    if orientation == 'model' and not pose:
        raise ValueError("orientation is 'model' but the model does not learn the tool "
                         'orientation (D = 4); serve a PoseTPGMM or set orientation:=frame_axis')
    if orientation == 'frame_axis' and not config.orientation_frame:
        raise ValueError('the model does not learn the tool orientation and no '
                         'orientation_frame is configured to take it from')
    return ServedModel(layout, pose, orientation)


def model_duration(model: Any) -> float:
    """Movement duration (s) of a fitted model (:attr:`movement_duration` of the core: the
    longest demonstration's, else from the components); ValueError if it cannot tell."""
    return float(model.movement_duration)


def retrieval_mismatch(model: Any, method: str) -> str | None:
    """Why serving ``model`` with retrieval ``method`` is not what its K was chosen for, or None.

    The trainer records the retrieval its cross-validation reproduced with
    (``training.retrieval``) next to the selection (``fit.selection``) in the header.
    """
    selection = getattr(model, 'selection_', None)
    criterion = (selection.get('criterion') if isinstance(selection, dict)
                 else getattr(selection, 'criterion', None))
    trained = (getattr(model, 'training_metadata_', {}) or {}).get('retrieval')
    if criterion != 'cv' or not isinstance(trained, str) or trained == method:
        return None
    return (f'its K was cross-validated for retrieval {trained}, it is served with {method}: '
            f'set retrieval:={trained}, or train again with retrieval:={method}')
