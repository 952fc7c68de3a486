"""One more demonstration folded into the served model without a restart."""
from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tp_gmm_core import (
    model_io,
)
from tp_gmm_core.incremental import FoldIn, fold_in

from ..demonstrations import RecordedDemo, build_dataset, load_demonstrations
from ..paths import display_path, resolve_under_root
from ..task_layout import TaskLayout
from .config import TrainingConfig, TrainingError
from .pipeline import (
    TrainingResult,
    _resolve_paths,
    _training_metadata,
    _usable_demonstrations,
    _write_model,
)

__all__ = [
    'fold_in_bag',
]


def fold_in_bag(config: TrainingConfig, *, log: Callable[[str], None] | None = None
                ) -> TrainingResult:
    """Add the demonstration of ``config.fold_in_bag`` to the model of ``output_path``
    without training it again (:func:`tp_gmm_core.incremental.fold_in`: EM continued from it
    on the bags it was trained on, read again, and the new one), and write it there
    atomically; the result's ``message`` says how the model changed.

    Raises
    ------
    TrainingError
        No model file or bag, a bag already in the model, one of its bags gone, data the
        model cannot take; nothing is written then.
    """
    started = time.monotonic()
    say = log or (lambda text: None)
    root, _, out_path = _resolve_paths(config)
    model = _served_model(out_path, root)
    meta = dict(getattr(model, 'training_metadata_', {}) or {})
    if not config.fold_in_bag.strip():
        raise TrainingError('set fold_in_bag to the bag to add')
    try:
        bag = resolve_under_root(config.fold_in_bag, root, what='fold_in_bag')
    except ValueError as exc:
        raise TrainingError(str(exc)) from None
    name = display_path(bag, root)
    if name in meta.get('bags', []):
        raise TrainingError(f'{name} is already one of the model\'s demonstrations')
    old = _model_demonstrations(meta, config, root)
    new = _usable_demonstrations([bag], config.replace(min_demonstrations=1), root, name, say)[0]
    try:
        result = fold_in(model, build_dataset(old), build_dataset(new))
    except ValueError as exc:
        raise TrainingError(f'{name} cannot be folded in: {exc}') from None
    demos = [*old, *new]
    lengths = build_dataset(demos)[3]
    bag_dir = root / str(meta.get('bag_dir', config.bag_dir))
    training = _training_metadata(config, demos, [], lengths, bag_dir, root)
    data = _write_model(result.model, out_path, root, training)
    n = int(np.sum(lengths))
    out = TrainingResult(model=result.model, model_type=model.model_type, path=out_path,
                         display_path=display_path(out_path, root),
                         n_components=int(result.model.dims[0]),
                         log_likelihood=result.log_likelihood_after, n_demonstrations=len(demos),
                         n_datapoints=n, bags=[d.name for d in demos], skipped=[], ignored=[],
                         selection=None, seconds=time.monotonic() - started, model_bytes=data)
    out.message = _fold_answer(result, name, out, config.layout)
    return out


def _served_model(path: Path, root: Path) -> Any:
    if not path.exists():
        raise TrainingError(f'no model at {display_path(path, root)} to fold a bag into: '
                            'call ~/train first')
    try:
        return model_io.load_model(model_io.read_model_file(path))
    except (OSError, ValueError) as exc:
        raise TrainingError(f'the model {display_path(path, root)} cannot be read: '
                            f'{exc}') from None


def _model_demonstrations(meta: dict[str, Any], config: TrainingConfig, root: Path
                          ) -> list[RecordedDemo]:
    """The model's own demonstrations, read again from the bags its header names."""
    names = list(meta.get('bags', []))
    if not names:
        raise TrainingError('the model does not say which bags it was trained on (trained '
                            'elsewhere?): train it again with ~/train')
    paths = [root / n for n in names]
    demoset = load_demonstrations(paths, config, name=lambda p: display_path(p, root))
    if demoset.rejected:
        label, reason = demoset.rejected[0]
        raise TrainingError(f'a bag of the model cannot be read again ({label}: {reason}): '
                            'train again with ~/train')
    return list(demoset.demos)


def _fold_answer(result: FoldIn, name: str, out: TrainingResult, layout: TaskLayout
                 ) -> str:
    return (f'folded {name} into {out.model_type} K={out.n_components}: '
            f'{result.summary([f.name for f in layout.frames])}; '
            f'{out.n_demonstrations} demonstrations, '
            f'{out.n_datapoints} datapoints; model written to {out.display_path}')
