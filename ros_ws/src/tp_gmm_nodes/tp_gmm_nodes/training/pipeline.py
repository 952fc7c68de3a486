"""A training: bags -> demonstrations -> a fitted model file, with the one-line answer."""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tp_gmm_core import (
    model_io,
)
from tp_gmm_core.selection import (
    Selection,
)

from ..bag_io import find_bags
from ..demonstrations import RecordedDemo, build_dataset, load_demonstrations
from ..paths import data_root_path, display_path, resolve_under_root
from ..task_layout import TaskLayout
from .config import Progress, TrainingConfig, TrainingError
from .fitting import (
    _check_cancel,
    check_orientation,
    check_selection,
    fit_model,
    selection_summary,
)

__all__ = [
    'ANSWER_LINE',
    'model_file',
    'train',
    'TrainingResult',
]


@dataclass
class TrainingResult:
    """What a successful training produced (``message`` is the service's answer)."""

    model: Any
    model_type: str
    path: Path
    display_path: str
    n_components: int | None
    log_likelihood: float | None
    n_demonstrations: int
    n_datapoints: int
    bags: list[str]
    skipped: list[tuple[str, str]]
    ignored: list[tuple[str, str]]
    selection: Selection | None
    seconds: float
    model_bytes: bytes
    message: str = ''
    selection_text: str = ''


def _log_likelihood(model: Any, X: np.ndarray, A: np.ndarray, b: np.ndarray) -> float | None:
    value = getattr(model, 'lower_bound_', None)
    if value is None and 'likelihood' in model.capabilities:
        try:
            value = model.score(X, A, b)
        except Exception:
            value = None
    return float(value) if value is not None and math.isfinite(float(value)) else None


ANSWER_LINE = 200
"""Most characters of the answer's line about one bag or topic (the log has everything)."""


def _one_line(text: str, limit: int = ANSWER_LINE) -> str:
    line = ' '.join(text.split())
    return line if len(line) <= limit else line[:limit - 3] + '...'


def _list_reasons(items: Sequence[tuple[str, str]]) -> str:
    """``name: reason`` of short fixed reasons (non-bag entries), on one line."""
    return '; '.join(f'{name}: {reason}' for name, reason in items)


def _bag_lines(items: Sequence[tuple[str, str]]) -> str:
    """A line per bag (or topic), ``'\n  <name>: <reason>'``, each at most ANSWER_LINE long."""
    return ''.join('\n  ' + _one_line(f'{name}: {reason}', ANSWER_LINE - 2)
                   for name, reason in items)


def _ignored_topics(demos: Sequence[RecordedDemo]) -> list[tuple[str, str]]:
    """``('<topic> (<type>) in N bags', reason)`` of every topic ignored in some bag."""
    bags: dict[str, list[str]] = {}
    reasons: dict[str, str] = {}
    for d in demos:
        for topic, why in d.ignored.items():
            bags.setdefault(topic, []).append(d.name)
            reasons.setdefault(topic, why)
    return [(f'{topic} in {_count(len(names), "bag")}', reasons[topic])
            for topic, names in bags.items()]


def _count(n: int, one: str) -> str:
    return f'{n} {_plural(n, one, one + "s")}'


def _plural(n: int, one: str, many: str) -> str:
    return one if n == 1 else many


def train(config: TrainingConfig, *, progress: Progress | None = None,
          should_stop: Callable[[], bool] | None = None,
          log: Callable[[str], None] | None = None) -> TrainingResult:
    """Train a model from the bags of ``config.bag_dir`` and write it to ``config.output_path``.

    Parameters
    ----------
    config : TrainingConfig
    progress : callable, optional
        ``progress(K, iteration, mean_log_likelihood)`` during EM of a fixed K.
    should_stop : callable, optional
        Polled between and during fits; True cancels (:class:`TrainingCancelled`).
    log : callable, optional
        Receives human-readable lines (bags skipped, one line per candidate K with its
        score while K is chosen, ...).

    Returns
    -------
    TrainingResult

    Raises
    ------
    TrainingError
        With the reason (and the bag) when training cannot be done; nothing is written then.
    """
    started = time.monotonic()
    say = log or (lambda text: None)
    check_orientation(config)
    check_selection(config)
    root, bag_dir, out_path = _resolve_paths(config)
    bags, ignored = _find_bags(bag_dir, root)
    demos, rejected = _usable_demonstrations(bags, config, root, display_path(bag_dir, root), say)
    X, A, b, lengths = build_dataset(demos)
    n = int(X.shape[0])
    if n < config.min_datapoints:
        raise TrainingError(f'too few datapoints: {n} from {len(demos)} demonstrations '
                            f'(min_datapoints={config.min_datapoints}); record longer '
                            'demonstrations or raise resample_rate')
    for d in demos:
        for note in d.notes:
            say(f'{d.name}: {note}')
    say(f'fitting {config.model_class.model_type} on {len(demos)} demonstrations, {n} '
        f'datapoints; {_task_text(config.layout)}')
    model, selection = fit_model(X, A, b, lengths, config, progress=progress,
                                 should_stop=should_stop, log=log)
    _check_cancel(should_stop)
    training = _training_metadata(config, demos, rejected, lengths, bag_dir, root)
    data = _write_model(model, out_path, root, training)
    result = TrainingResult(model=model, model_type=model.model_type, path=out_path,
                            display_path=display_path(out_path, root),
                            n_components=int(model.dims[0]),
                            log_likelihood=_log_likelihood(model, X, A, b),
                            n_demonstrations=len(demos),
                            n_datapoints=n, bags=[d.name for d in demos], skipped=list(rejected),
                            ignored=ignored, selection=selection,
                            seconds=time.monotonic() - started, model_bytes=data)
    if selection is not None:
        result.selection_text = selection_summary(
            selection, [k for k in sorted(set(config.k_candidates)) if k <= n])
    result.message = _answer(result, demos, config.layout)
    return result


def _training_metadata(config: TrainingConfig, demos: Sequence[RecordedDemo],
                       rejected: Sequence[tuple[str, str]], lengths: np.ndarray, bag_dir: Path,
                       root: Path) -> dict[str, Any]:
    """The header's ``training`` record: what was trained on, and how long it lasts.

    ``task`` is :meth:`TaskLayout.to_header` (frames: name, topic, mode; dims), always
    written. ``durations`` (s) are the demonstrations' spans (on the resampling grid);
    ``t_max``, the longest, is the movement's duration for the reproducer (``duration: 0``).
    ``retrieval`` is the retrieval the model was meant to be served with (and its K
    cross-validated for).
    """
    durations = [float(d.t[-1] - d.t[0]) for d in demos]
    meta: dict[str, Any] = {
        'trainer': 'tp_gmm_nodes.training',
        'bag_dir': display_path(bag_dir, root),
        'bags': [d.name for d in demos],
        'skipped': [_one_line(f'{name}: {reason}') for name, reason in rejected],
        'lengths': [int(v) for v in lengths],
        'durations': durations,
        't_max': max(durations),
        'n_datapoints': int(np.sum(lengths)),
        'task': config.layout.to_header(),
        'tool_pose_topic': config.tool_pose_topic,
        'pose_type': config.pose_type,
        'frame_pose_type': config.frame_pose_type,
        'time_source': config.time_source,
        'resample_rate': float(config.resample_rate),
    }
    meta['retrieval'] = config.retrieval
    return meta


def model_file(config: TrainingConfig) -> Path:
    """The model file a training writes (and the trainer re-publishes at start-up).

    Raises
    ------
    ValueError
        If ``output_path`` resolves outside ``data_root``.
    """
    return resolve_under_root(config.output_path, data_root_path(config.data_root),
                              what='output_path')


def _resolve_paths(config: TrainingConfig) -> tuple[Path, Path, Path]:
    """The data root, the bag folder and the model file, both refused outside the root."""
    root = data_root_path(config.data_root)
    try:
        bag_dir = resolve_under_root(config.bag_dir, root, what='bag_dir')
        out_path = model_file(config)
    except ValueError as exc:
        raise TrainingError(str(exc)) from None
    if out_path.is_dir():
        raise TrainingError(f'output_path {display_path(out_path, root)} is a folder; '
                            'give a file name')
    return root, bag_dir, out_path


def _find_bags(bag_dir: Path, root: Path) -> tuple[list[Path], list[tuple[str, str]]]:
    """The bags of ``bag_dir`` and the entries that are not bags; TrainingError if there is no
    bag."""
    shown = display_path(bag_dir, root)
    try:
        bags, ignored_paths = find_bags(bag_dir)
    except ValueError:
        raise TrainingError(f'bag_dir {shown} does not exist or is not a folder') from None
    ignored = [(display_path(p, root), why) for p, why in ignored_paths]
    if not bags:
        if ignored:
            raise TrainingError(f'no bags in {shown}: {len(ignored)} '
                                f'{_plural(len(ignored), "entry", "entries")}, '
                                f'none a bag ({_list_reasons(ignored)})')
        raise TrainingError(f'no bags in {shown} (empty folder)')
    return bags, ignored


def _usable_demonstrations(bags: list[Path], config: TrainingConfig, root: Path, shown: str,
                           log: Callable[[str], None],
                           ) -> tuple[list[RecordedDemo], list[tuple[str, str]]]:
    """The demonstrations to train on and the ``(bag, reason)`` of every other bag, in bag
    order."""

    def name(p: Path) -> str:
        return display_path(p, root)

    order = {name(b): i for i, b in enumerate(bags)}
    escaping, inside = [], []
    for bag in bags:   # a bag that is a symlink out of data_root would be a way around bag_dir
        try:
            resolve_under_root(bag, root, what=name(bag))
            inside.append(bag)
        except ValueError:
            escaping.append((name(bag), f'a link to {bag.resolve()}, outside data_root '
                                        f'{root}; refused'))
        except (OSError, RuntimeError) as exc:      # a symlink loop, a vanished entry
            escaping.append((name(bag), f'cannot be resolved ({type(exc).__name__}: '
                                        f'{" ".join(str(exc).split())[:100]})'))
    demoset = load_demonstrations(inside, config, name=name)
    demos = demoset.demos
    rejected = sorted(escaping + list(demoset.rejected), key=lambda r: order.get(r[0], len(order)))
    for label, reason in rejected:
        detail = demoset.details.get(label)
        log(f'{label}: {reason}' + (f'\n  {detail}' if detail else ''))
    n_bags = len(bags)
    if rejected and not config.skip_bad_bags:
        raise TrainingError(f'{len(rejected)} of {n_bags} bags cannot be used '
                            '(skip_bad_bags is false):'
                            + _bag_lines(rejected))
    if len(demos) < config.min_demonstrations:
        used = ', '.join(d.name for d in demos)
        head = (f'no usable demonstration in {shown}' if not demos else
                f'only {len(demos)} usable '
                f'{_plural(len(demos), "demonstration", "demonstrations")} ({used}) '
                f'in {shown}; min_demonstrations={config.min_demonstrations} are needed')
        tail = f':{_bag_lines(rejected)}' if rejected else ''
        raise TrainingError(f'{head} ({n_bags} {_plural(n_bags, "bag", "bags")}){tail}')
    return demos, rejected


def _write_model(model: Any, path: Path, root: Path, training: dict[str, Any]) -> bytes:
    """Write the model file atomically, check that it loads; returns its bytes."""
    try:
        model_io.save_model(model, path, training=training)
        data = path.read_bytes()
        model_io.load_model(data)
    except (OSError, ValueError) as exc:
        raise TrainingError(f'writing the model file {display_path(path, root)} failed: '
                            f'{exc}') from None
    return data


def _task_text(layout: TaskLayout) -> str:
    """``'frames robot (fixed base), dough (/dough/pose, start); orientation not learned'``."""
    learned = ('orientation learned ([t, x, y, z, qx, qy, qz, qw])' if layout.learns_orientation
               else 'orientation not learned ([t, x, y, z])')
    return f'frames {", ".join(f.describe() for f in layout.frames)}; {learned}'


def _answer(result: TrainingResult, demos: Sequence[RecordedDemo], layout: TaskLayout) -> str:
    """The service's answer: what was trained, on what (its frames), what was skipped."""
    ll = ('n/a' if result.log_likelihood is None
          else f'{result.log_likelihood:.4f} per datapoint')
    msg = (f'trained {result.model_type}: K={result.n_components}, log-likelihood {ll}, '
           f'{result.n_demonstrations} demonstrations, {result.n_datapoints} datapoints; '
           f'model written to {result.display_path}')
    if result.selection_text:    # its own line: with the first it would pass ANSWER_LINE
        msg += f'\n{result.selection_text}'
    msg += '\n' + _one_line(_task_text(layout))
    if result.skipped:
        msg += f'\nskipped {_count(len(result.skipped), "bag")}:' + _bag_lines(result.skipped)
    incomplete = [d.name for d in demos if d.state != 'complete']
    if incomplete:
        msg += f'\nused recovered messages of {", ".join(incomplete)}'
    if result.ignored:
        msg += (f'\nignored {len(result.ignored)} non-bag '
                f'{_plural(len(result.ignored), "entry", "entries")}: '
                + ', '.join(n for n, _ in result.ignored))
    topics = _ignored_topics(demos)
    if topics:
        msg += (f'\nignored {_count(len(topics), "topic")} whose messages cannot be decoded '
                '(not needed):' + _bag_lines(topics))
    return msg
