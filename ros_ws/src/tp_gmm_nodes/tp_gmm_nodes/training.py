"""Offline training: bags -> demonstrations -> a fitted model file (what the trainer node serves).

:func:`train` does everything the ``/trainer/train`` service does, without ROS: path checks
(``bag_dir`` and ``output_path`` must resolve inside ``data_root``), bag discovery, per-bag
validation (:mod:`tp_gmm_nodes.demonstrations`), fitting any of the four model types of
``tp_gmm_core`` with a fixed K or by BIC over ``bic_candidates``, an atomic write of the
model file (:func:`tp_gmm_core.model_io.save_model`) and its bytes for the model topic.

Every problem raises :class:`TrainingError` whose message says what is wrong and, for a
bag, which one (``'bags/demo_003: no messages on /dough/pose'``). Bags that cannot be used
are skipped when ``skip_bad_bags`` is true and enough good ones remain; the result's
``message`` then lists them.

The baseline models (``GPRTrajectoryModels``, ``MultiStreamGMR``, ``ParametricGMM``) come
from ``tp_gmm_core.baselines``, imported only when asked for; until that module exists a
request for them gets a clear :class:`TrainingError`.
"""
from __future__ import annotations

import importlib
import inspect
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from tp_gmm_core import model_io

from .bag_io import find_bags, resolve_under_root
from .demonstrations import DemoOptions, DemoSet, build_dataset, load_demonstrations

__all__ = [
    'MODEL_TYPES',
    'PARAMETER_DESCRIPTIONS',
    'TrainingCancelled',
    'TrainingConfig',
    'TrainingError',
    'TrainingResult',
    'available_model_types',
    'fit_model',
    'model_class',
    'train',
]

MODEL_TYPES = ('TPGMM', 'GPRTrajectoryModels', 'MultiStreamGMR', 'ParametricGMM')

Progress = Callable[[int, int, float], None]
"""``progress(n_components, iteration, log_likelihood)`` after every EM iteration."""


class TrainingError(ValueError):
    """Training cannot be done; the message says why (and which bag)."""


class TrainingCancelled(RuntimeError):
    """``should_stop()`` became true while training (e.g. the node is shutting down)."""


PARAMETER_DESCRIPTIONS: dict[str, str] = {
    'bag_dir': 'Folder of the demonstration bags (one bag per demonstration), absolute or '
               'relative to data_root; must resolve inside data_root.',
    'data_root': 'Root folder for every path (relative to the working directory); bag_dir and '
                 'output_path outside it are refused.',
    'output_path': 'Model file to write (atomically), absolute or relative to data_root; must '
                   'resolve inside data_root. Re-published on /tp_gmm/model at start-up if it loads.',
    'model_type': "Model to fit: 'TPGMM', 'GPRTrajectoryModels', 'MultiStreamGMR' or 'ParametricGMM'.",
    'n_components': 'Number of Gaussian components K; 0 selects K by BIC among bic_candidates.',
    'bic_candidates': 'Values of K tried when n_components is 0 (those above the number of '
                      'datapoints are skipped).',
    'tool_pose_topic': 'Topic of the tool point pose (datapoints [t, x, y, z]).',
    'dough_pose_topic': 'Topic of the dough pose (the second task frame).',
    'pose_type': 'Message type of tool_pose_topic: geometry_msgs/msg/PoseStamped, '
                 'PoseWithCovarianceStamped or TransformStamped.',
    'dough_pose_type': 'Message type of dough_pose_topic; empty: same as pose_type.',
    'time_source': "'header': times from header.stamp (falls back to bag times if a stamp is "
                   "zero); 'bag': the bag's receive timestamps.",
    'dough_frame': "'start': one dough frame per demonstration (latest dough pose at or before "
                   "its start, else the first one); 'latest': per datapoint, the latest dough pose "
                   'at or before it.',
    'resample_rate': 'Datapoints per second after resampling each demonstration uniformly (linear '
                     'interpolation); 0 keeps every recorded pose.',
    'min_datapoints': 'Fewest datapoints (all demonstrations together) to train.',
    'min_demo_datapoints': 'Fewest datapoints of one demonstration; shorter ones are rejected.',
    'min_demonstrations': 'Fewest usable demonstrations to train.',
    'max_duration_ratio': 'Reject a demonstration whose duration differs from the median by more '
                          'than this factor; 0 disables the check.',
    'skip_bad_bags': 'Skip unusable bags (reported in the answer) when enough good ones remain; '
                     'false: any unusable bag fails the training.',
    'use_incomplete_bags': 'Train also on what was recovered from interrupted or damaged bags '
                           '(default: skip them with a note).',
    'reg_covar': 'Added to the diagonal of every covariance after each M-step.',
    'max_iter': 'Maximum EM iterations.',
    'tol': 'EM convergence threshold on the change of the mean log-likelihood per datapoint.',
    'init': "EM initialisation: 'time' (equal time bins) or 'kmeans'.",
    'random_seed': 'Seed of the k-means initialisation (reproducible training).',
    'log_every': 'Log EM progress every this many iterations (and the first and last).',
}


@dataclass
class TrainingConfig:
    """Every input of a training (the trainer node's parameters). See :data:`PARAMETER_DESCRIPTIONS`."""

    bag_dir: str = 'bags'
    data_root: str = '.'
    output_path: str = 'models/tp_gmm_model.npz'
    model_type: str = 'TPGMM'
    n_components: int = 6
    bic_candidates: list[int] = field(default_factory=lambda: [2, 3, 4, 5, 6, 7, 8, 9, 10])
    # How bags become demonstrations: the defaults are DemoOptions' own (one place).
    tool_pose_topic: str = DemoOptions.tool_pose_topic
    dough_pose_topic: str = DemoOptions.dough_pose_topic
    pose_type: str = DemoOptions.pose_type
    dough_pose_type: str = DemoOptions.dough_pose_type
    time_source: str = DemoOptions.time_source
    dough_frame: str = DemoOptions.dough_frame
    resample_rate: float = DemoOptions.resample_rate
    min_datapoints: int = 100
    min_demo_datapoints: int = DemoOptions.min_demo_datapoints
    min_demonstrations: int = 2
    max_duration_ratio: float = DemoOptions.max_duration_ratio
    skip_bad_bags: bool = True
    use_incomplete_bags: bool = DemoOptions.use_incomplete_bags
    reg_covar: float = 1e-6
    max_iter: int = 200
    tol: float = 1e-4
    init: str = 'time'
    random_seed: int = 0
    log_every: int = 10

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'TrainingConfig':
        """From a mapping of parameter values; unknown keys are refused."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise TrainingError(f'unknown training parameter(s) {unknown}; known: {sorted(names)}')
        cfg = cls(**{k: (list(v) if k == 'bic_candidates' else v) for k, v in values.items()})
        return cfg

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def demo_options(self) -> DemoOptions:
        """The :class:`DemoOptions` part; :class:`TrainingError` on a bad value."""
        try:
            return DemoOptions(
                tool_pose_topic=self.tool_pose_topic, dough_pose_topic=self.dough_pose_topic,
                pose_type=self.pose_type, dough_pose_type=self.dough_pose_type,
                time_source=self.time_source, dough_frame=self.dough_frame,
                resample_rate=float(self.resample_rate), min_demo_datapoints=self.min_demo_datapoints,
                max_duration_ratio=float(self.max_duration_ratio),
                use_incomplete_bags=bool(self.use_incomplete_bags))
        except ValueError as exc:
            raise TrainingError(f'bad parameter: {exc}') from None

    def validate(self) -> None:
        """Check every value; :class:`TrainingError` names the parameter and what to change."""
        problems = [p for name in PARAMETER_DESCRIPTIONS
                    if (p := check_parameter(name, getattr(self, name))) is not None]
        if problems:
            raise TrainingError('bad parameter: ' + '; '.join(problems))
        self.demo_options()


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)


def check_parameter(name: str, value: Any) -> str | None:
    """None if ``value`` is acceptable for parameter ``name``, else what is wrong."""
    if name == 'model_type':
        return None if value in MODEL_TYPES else f'model_type={value!r}: use one of {", ".join(MODEL_TYPES)}'
    if name == 'n_components':
        return None if _is_int(value) and value >= 0 else \
            f'n_components={value!r}: use a positive K, or 0 to select K by BIC'
    if name == 'bic_candidates':
        ok = not isinstance(value, (str, bytes)) and hasattr(value, '__len__') and len(value) > 0 \
            and all(_is_int(k) and k >= 1 for k in value)
        return None if ok else f'bic_candidates={value!r}: give a non-empty list of integers >= 1'
    if name in ('min_datapoints', 'min_demonstrations', 'max_iter', 'log_every'):
        return None if _is_int(value) and value >= 1 else f'{name}={value!r}: use an integer >= 1'
    if name == 'min_demo_datapoints':
        return None if _is_int(value) and value >= 2 else f'{name}={value!r}: use an integer >= 2'
    if name == 'random_seed':
        return None if _is_int(value) and value >= 0 else f'{name}={value!r}: use an integer >= 0'
    if name in ('reg_covar', 'tol', 'resample_rate'):
        return None if _is_num(value) and value >= 0 else f'{name}={value!r}: use a finite number >= 0'
    if name == 'max_duration_ratio':
        return None if _is_num(value) and (value == 0 or value >= 1) else \
            f'{name}={value!r}: use 0 (off) or a factor >= 1'
    if name in ('skip_bad_bags', 'use_incomplete_bags'):
        return None if isinstance(value, bool) else f'{name}={value!r}: use true or false'
    if name == 'init':
        return None if value in ('time', 'kmeans') else f"init={value!r}: use 'time' or 'kmeans'"
    if name in ('bag_dir', 'output_path', 'data_root'):
        return None if isinstance(value, str) and value.strip() else f'{name}={value!r}: give a path'
    if name in ('tool_pose_topic', 'dough_pose_topic', 'pose_type', 'dough_pose_type',
                'time_source', 'dough_frame'):
        if not isinstance(value, str):
            return f'{name}={value!r}: must be a string'
        try:
            DemoOptions(**{name: value})
        except ValueError as exc:
            return str(exc)
        return None
    return None


# ------------------------------------------------------------------ models
def model_class(model_type: str) -> type:
    """The class of ``model_type``; baselines imported lazily.

    Raises
    ------
    TrainingError
        Unknown type, or a baseline whose module is not available (yet).
    """
    if model_type not in MODEL_TYPES:
        raise TrainingError(f'model_type={model_type!r} is unknown; use one of {", ".join(MODEL_TYPES)}')
    if model_type == 'TPGMM':
        from tp_gmm_core import TPGMM
        return TPGMM
    try:
        module = importlib.import_module('tp_gmm_core.baselines')
    except ImportError as exc:
        raise TrainingError(f'model_type={model_type!r} is not available: tp_gmm_core.baselines cannot '
                            f'be imported ({exc}); available now: {", ".join(available_model_types())}') from None
    cls = getattr(module, model_type, None)
    if cls is None:
        raise TrainingError(f'model_type={model_type!r} is not available: tp_gmm_core.baselines has no '
                            f'{model_type}; available now: {", ".join(available_model_types())}')
    return cls


def available_model_types() -> list[str]:
    """The model types that can be trained with the installed tp_gmm_core."""
    out = ['TPGMM']
    try:
        module = importlib.import_module('tp_gmm_core.baselines')
    except ImportError:
        return out
    return out + [t for t in MODEL_TYPES[1:] if hasattr(module, t)]


def _accepts(func: Callable[..., Any], name: str) -> bool:
    try:
        params = inspect.signature(func).parameters
    except (TypeError, ValueError):
        return False
    return name in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def _make(cls: type, k: int | None, config: TrainingConfig) -> Any:
    options = {'reg_covar': float(config.reg_covar), 'max_iter': int(config.max_iter),
               'tol': float(config.tol), 'init': config.init, 'random_state': int(config.random_seed)}
    kwargs = {name: v for name, v in options.items() if _accepts(cls, name)}
    if k is not None:
        kwargs['n_components'] = int(k)
    return cls(**kwargs)


def _n_components_of(model: Any, default: int | None) -> int | None:
    try:
        return int(model._dims()[0])
    except Exception:  # noqa: BLE001 - a model without _dims still trains
        return default


def fit_model(X: np.ndarray, A: np.ndarray, b: np.ndarray, lengths: np.ndarray, config: TrainingConfig, *,
              progress: Progress | None = None, should_stop: Callable[[], bool] | None = None,
              log: Callable[[str], None] | None = None) -> tuple[Any, dict[int, float] | None]:
    """Fit ``config.model_type`` with K = ``n_components`` or the best BIC of ``bic_candidates``.

    Returns
    -------
    model
        The fitted model.
    bic : dict or None
        BIC per K tried (inf for a K whose fit emptied a component); None for a fixed K.

    Raises
    ------
    TrainingError
        K larger than the number of datapoints, no candidate K left, or a failed fit.
    TrainingCancelled
        If ``should_stop()`` turned true.
    """
    cls = model_class(config.model_type)
    n = int(X.shape[0])
    has_k = _accepts(cls, 'n_components')
    fit_kwargs: dict[str, Any] = {}
    if _accepts(cls.fit, 'lengths'):
        fit_kwargs['lengths'] = lengths
    if _accepts(cls.fit, 'dim_names'):
        fit_kwargs['dim_names'] = ['t', 'x', 'y', 'z']
    with_callback = _accepts(cls.fit, 'callback')

    def run(k: int | None) -> Any:
        if should_stop is not None and should_stop():
            raise TrainingCancelled('training cancelled')
        model = _make(cls, k, config)
        kwargs = dict(fit_kwargs)
        if with_callback:
            def callback(iteration: int, ll: float) -> None:
                if should_stop is not None and should_stop():
                    raise TrainingCancelled('training cancelled')
                if progress is not None:
                    progress(int(k or 0), int(iteration), float(ll))
            kwargs['callback'] = callback
        model.fit(X, A, b, **kwargs)
        return model

    if not has_k:
        if log:
            log(f'{config.model_type} has no number of components; n_components is not used')
        try:
            return run(None), None
        except (TrainingCancelled, TrainingError):
            raise
        except ValueError as exc:
            raise TrainingError(f'fitting {config.model_type} failed: {exc}') from None

    if config.n_components > 0:
        k = int(config.n_components)
        if k > n:
            raise TrainingError(f'n_components={k} is larger than the {n} datapoints; refused (lower '
                                'n_components or record more demonstrations)')
        try:
            return run(k), None
        except (TrainingCancelled, TrainingError):
            raise
        except ValueError as exc:
            raise TrainingError(f'fitting {config.model_type} with K={k} failed: {exc}') from None

    candidates = sorted({int(k) for k in config.bic_candidates})
    usable = [k for k in candidates if k <= n]
    if not usable:
        raise TrainingError(f'every K in bic_candidates={candidates} is larger than the {n} datapoints; '
                            'refused (give smaller candidates)')
    if not hasattr(cls, 'bic'):
        raise TrainingError(f'{config.model_type} has no bic(); set n_components > 0')
    scores: dict[int, float] = {}
    best: Any = None
    best_score = math.inf
    failures: list[str] = []
    for k in usable:
        try:
            model = run(k)
            score = float(model.bic(X, A, b))
        except TrainingCancelled:
            raise
        except ValueError as exc:
            scores[k] = math.inf
            failures.append(f'K={k}: {exc}')
            if log:
                log(f'BIC: K={k} failed ({exc})')
            continue
        scores[k] = score
        if log:
            log(f'BIC: K={k}: {score:.2f}')
        if best is None or score < best_score:
            best, best_score = model, score
    if best is None:
        raise TrainingError('no candidate K could be fitted: ' + '; '.join(failures))
    return best, scores


# ------------------------------------------------------------------ result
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
    bic: dict[int, float] | None
    seconds: float
    model_bytes: bytes
    message: str = ''


def _display(path: Path, root: Path) -> str:
    try:
        rel = path.relative_to(root)
    except ValueError:
        return os.fspath(path)
    return rel.as_posix() or '.'


def _log_likelihood(model: Any, X: np.ndarray, A: np.ndarray, b: np.ndarray) -> float | None:
    value = getattr(model, 'lower_bound_', None)
    if value is None and hasattr(model, 'score'):
        try:
            value = model.score(X, A, b)
        except Exception:  # noqa: BLE001 - a baseline without a likelihood reports n/a
            value = None
    return float(value) if value is not None and math.isfinite(float(value)) else None


def _list_reasons(items: Sequence[tuple[str, str]]) -> str:
    return '; '.join(f'{name}: {reason}' for name, reason in items)


def train(config: TrainingConfig, *, progress: Progress | None = None,
          should_stop: Callable[[], bool] | None = None,
          log: Callable[[str], None] | None = None) -> TrainingResult:
    """Train a model from the bags of ``config.bag_dir`` and write it to ``config.output_path``.

    Parameters
    ----------
    config : TrainingConfig
    progress : callable, optional
        ``progress(K, iteration, mean_log_likelihood)`` during EM.
    should_stop : callable, optional
        Polled between and during fits; True cancels (:class:`TrainingCancelled`).
    log : callable, optional
        Receives human-readable lines (bags skipped, BIC scores, ...).

    Returns
    -------
    TrainingResult

    Raises
    ------
    TrainingError
        With the reason (and the bag) when training cannot be done; nothing is written then.
    """
    started = time.monotonic()
    config.validate()
    root = Path(config.data_root).expanduser().resolve()
    try:
        bag_dir = resolve_under_root(config.bag_dir, root, what='bag_dir')
        out_path = resolve_under_root(config.output_path, root, what='output_path')
    except ValueError as exc:
        raise TrainingError(str(exc)) from None
    if out_path.is_dir():
        raise TrainingError(f'output_path {_display(out_path, root)} is a folder; give a file name')
    model_class(config.model_type)           # fail early if the model type is not available
    options = config.demo_options()
    shown_dir = _display(bag_dir, root)
    try:
        bags, ignored_paths = find_bags(bag_dir)
    except ValueError:
        raise TrainingError(f'bag_dir {shown_dir} does not exist or is not a folder') from None
    ignored = [(_display(p, root), why) for p, why in ignored_paths]
    if not bags:
        if ignored:
            raise TrainingError(f'no bags in {shown_dir}: {len(ignored)} entr{"y" if len(ignored) == 1 else "ies"}, '
                                f'none a bag ({_list_reasons(ignored)})')
        raise TrainingError(f'no bags in {shown_dir} (empty folder)')

    def name(p: Path) -> str:
        return _display(p, root)

    # A bag that is a symlink out of data_root would be a way around the bag_dir check.
    order = {name(b): i for i, b in enumerate(bags)}
    n_bags = len(bags)
    escaping = []
    for bag in list(bags):
        try:
            resolve_under_root(bag, root, what=name(bag))
        except ValueError:
            escaping.append((name(bag), f'a link to {bag.resolve()}, outside data_root {root}; refused'))
            bags.remove(bag)
    demoset: DemoSet = load_demonstrations(bags, options, name=name)
    demos = demoset.demos
    rejected = sorted(escaping + list(demoset.rejected), key=lambda r: order.get(r[0], len(order)))
    for label, reason in rejected:
        if log:
            log(f'{label}: {reason}')
    if rejected and not config.skip_bad_bags:
        raise TrainingError(f'{len(rejected)} of {n_bags} bags cannot be used (skip_bad_bags is false): '
                            + _list_reasons(rejected))
    if len(demos) < config.min_demonstrations:
        used = ', '.join(d.name for d in demos)
        head = (f'no usable demonstration in {shown_dir}' if not demos else
                f'only {len(demos)} usable demonstration{"s" if len(demos) > 1 else ""} ({used}) in '
                f'{shown_dir}; min_demonstrations={config.min_demonstrations} are needed')
        tail = f': {_list_reasons(rejected)}' if rejected else ''
        raise TrainingError(f'{head} ({n_bags} bag{"s" if n_bags != 1 else ""}){tail}')
    X, A, b, lengths = build_dataset(demos)
    n = int(X.shape[0])
    if n < config.min_datapoints:
        raise TrainingError(f'too few datapoints: {n} from {len(demos)} demonstrations '
                            f'(min_datapoints={config.min_datapoints}); record longer demonstrations '
                            'or raise resample_rate')
    for d in demos:
        for note in d.notes:
            if log:
                log(f'{d.name}: {note}')
    if log:
        log(f'fitting {config.model_type} on {len(demos)} demonstrations, {n} datapoints')
    model, bic = fit_model(X, A, b, lengths, config, progress=progress, should_stop=should_stop, log=log)
    k = _n_components_of(model, config.n_components or None)
    ll = _log_likelihood(model, X, A, b)

    training_meta = {
        'trainer': 'tp_gmm_nodes.training',
        'bag_dir': shown_dir,
        'bags': [d.name for d in demos],
        'skipped': [f'{n_}: {r}' for n_, r in rejected],
        'lengths': [int(v) for v in lengths],
        'n_datapoints': n,
        'tool_pose_topic': options.tool_pose_topic,
        'dough_pose_topic': options.dough_pose_topic,
        'time_source': options.time_source,
        'dough_frame': options.dough_frame,
        'resample_rate': float(options.resample_rate),
        'bic': {str(kk): (v if math.isfinite(v) else None) for kk, v in bic.items()} if bic else None,
    }
    if should_stop is not None and should_stop():
        raise TrainingCancelled('training cancelled')
    try:
        model_io.save_model(model, out_path, training=training_meta)
        data = out_path.read_bytes()
        model_io.load_model(data)
    except (OSError, ValueError) as exc:
        raise TrainingError(f'writing the model file {_display(out_path, root)} failed: {exc}') from None

    shown_out = _display(out_path, root)
    ll_text = f'{ll:.4f} per datapoint' if ll is not None else 'n/a'
    msg = (f'trained {config.model_type}: K={k if k is not None else "n/a"}, log-likelihood {ll_text}, '
           f'{len(demos)} demonstrations, {n} datapoints; model written to {shown_out}')
    if bic:
        finite = {kk: v for kk, v in bic.items() if math.isfinite(v)}
        msg += f'; K chosen by BIC among {sorted(bic)} (' + ', '.join(
            f'{kk}: {v:.1f}' for kk, v in sorted(finite.items())) + ')'
    if rejected:
        msg += f'; skipped {len(rejected)} bag{"s" if len(rejected) > 1 else ""}: {_list_reasons(rejected)}'
    incomplete = [d.name for d in demos if d.state != 'complete']
    if incomplete:
        msg += f'; used recovered messages of {", ".join(incomplete)}'
    if ignored:
        msg += f'; ignored {len(ignored)} non-bag entr{"y" if len(ignored) == 1 else "ies"}: ' + \
            ', '.join(n_ for n_, _ in ignored)
    return TrainingResult(model=model, model_type=config.model_type, path=out_path, display_path=shown_out,
                          n_components=k, log_likelihood=ll, n_demonstrations=len(demos), n_datapoints=n,
                          bags=[d.name for d in demos], skipped=list(rejected), ignored=ignored, bic=bic,
                          seconds=time.monotonic() - started, model_bytes=data, message=msg)
