"""Many bags into a training set (:func:`load_demonstrations`, :func:`build_dataset`)."""
from __future__ import annotations

import os
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..bag_io import BagError
from .loading import _first_line, load_demonstration
from .options import DemoOptions
from .poses import RecordedDemo

__all__ = [
    'build_dataset',
    'DemoSet',
    'load_demonstrations',
]


@dataclass
class DemoSet:
    """The outcome of :func:`load_demonstrations`.

    ``demos`` are the usable demonstrations in bag order; ``rejected`` lists
    ``(name, reason)`` of each bag that is not used, the reason one line for people;
    ``details`` holds more about a rejected bag (name -> text, for the log) where there is.
    """

    demos: list[RecordedDemo]
    rejected: list[tuple[str, str]]
    details: dict[str, str] = field(default_factory=dict)

    @property
    def n_datapoints(self) -> int:
        return sum(d.n for d in self.demos)


def load_demonstrations(bags: Sequence[str | os.PathLike[str]], options: DemoOptions | None = None,
                        *,
                        name: Callable[[Path], str] | None = None) -> DemoSet:
    """Load every bag; collect the usable demonstrations and the reason for every other one.

    Parameters
    ----------
    bags : sequence of paths
    options : DemoOptions, optional
    name : callable, optional
        Display name of a bag path in messages (default: the path).
    """
    opts = options or DemoOptions()
    demos: list[tuple[int, RecordedDemo]] = []
    rejected: list[tuple[int, str, str]] = []
    details: dict[str, str] = {}
    for index, bag in enumerate(bags):
        bag = Path(bag)
        label = name(bag) if name else os.fspath(bag)
        try:
            demos.append((index, load_demonstration(bag, opts, name=label)))
        except BagError as exc:
            rejected.append((index, label, exc.reason))
            if exc.detail:
                details[label] = exc.detail
        except Exception as exc:    # whatever else one bag provokes: its reason, not the end
            rejected.append((index, label, f'cannot be read ({_first_line(exc, 120)})'))
            details[label] = traceback.format_exc()
    if opts.max_duration_ratio and len(demos) >= 2:
        durations = np.array([d.duration for _, d in demos])
        median = float(np.median(durations))
        ratio = opts.max_duration_ratio
        kept = []
        for index, d in demos:
            if d.duration > ratio * median or d.duration * ratio < median:
                factor = d.duration / median if d.duration > median else median / d.duration
                longer = 'longer' if d.duration > median else 'shorter'
                rejected.append((index, d.name,
                                 f'duration {d.duration:.2f} s is {factor:.1f}x {longer} than '
                                 f'the median {median:.2f} s of the {len(demos)} demonstrations '
                                 f'(max_duration_ratio={ratio:g})'))
            else:
                kept.append((index, d))
        demos = kept
    rejected.sort(key=lambda r: r[0])
    return DemoSet([d for _, d in demos], [(label, reason) for _, label, reason in rejected],
                   details)


def build_dataset(demos: Sequence[RecordedDemo],
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                             NDArray[np.int64]]:
    """Stack demonstrations: ``X`` (N, 4) or (N, 8) with orientation, ``A`` (N, P, 4, 4),
    ``b`` (N, P, 4), lengths (M,)."""
    if not demos:
        raise ValueError('no demonstration to build a dataset from')
    X = np.concatenate([d.data for d in demos])
    frames = [d.frames() for d in demos]
    A = np.concatenate([f[0] for f in frames])
    b = np.concatenate([f[1] for f in frames])
    return X, A, b, np.array([d.n for d in demos], dtype=np.int64)
