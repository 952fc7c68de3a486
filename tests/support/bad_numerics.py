"""The bad-input suite's numeric cases (issue 23): Eq. 5, GMR and the retrievals on inputs the
validators accept, or on models whose stored numbers are finite but odd.

A case writes a model file (the good one, or with changed arrays) and a JSON file of the
frames and times to ask for (:func:`write_query`). :func:`numeric_case` (kind ``'numeric'``,
in the bounded child) loads the model, then runs every public operation on those frames:
the Eq. 5 product, GMR on it, ``reproduce``, the served ``lqt`` retrieval's path and a
``product-gmr`` control step. Each operation must either return finite numbers (unit
quaternions for a pose model) or raise a one-line ``ValueError``: never a silent NaN, never
another exception. ``reason`` is ``''`` when every operation must succeed, a fragment that at
least one refusal must hold, or None where either is right.
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ['NUMERIC_CASES', 'numeric_case', 'numeric_cases', 'write_query']

QUERY = 'query.json'
"""The frames and times of a case, beside its model file."""


def write_query(path: Path, A: Any, b: Any, t: Any) -> None:
    """The frames ``A`` (P, 4, 4), ``b`` (P, 4) and times ``t`` a case asks for, in JSON."""
    query = {'A': np.asarray(A, float).tolist(), 'b': np.asarray(b, float).tolist(),
             't': np.asarray(t, float).tolist()}
    (path.parent / QUERY).write_text(json.dumps(query))


def _arrays(result: Any) -> list[np.ndarray]:
    """Every float array of a result (tuples, mixtures, trajectories)."""
    if isinstance(result, (tuple, list)):
        return [a for r in result for a in _arrays(r)]
    if isinstance(result, np.ndarray):
        return [result]
    names = ('means', 'covariances', 'weights', 'positions', 'velocities', 'orientations')
    return [np.asarray(getattr(result, n)) for n in names
            if getattr(result, n, None) is not None]


def _outcome(call: Callable[[], Any], pose: bool) -> dict[str, Any]:
    try:
        result = call()
    except ValueError as exc:
        return {'accepted': False, 'message': str(exc)}
    arrays = _arrays(result)
    finite = bool(arrays) and all(np.all(np.isfinite(a)) for a in arrays)
    quaternions = getattr(result, 'orientations', None)
    if pose and quaternions is None and getattr(result, 'means', None) is not None:
        quaternions = np.asarray(result.means)[..., 4:]
    if pose and quaternions is not None and finite:
        finite = bool(np.allclose(np.linalg.norm(quaternions, axis=-1), 1.0, atol=1e-9))
    return {'accepted': True, 'finite': finite}


def numeric_case(path: str) -> dict[str, Any]:
    """Load the model at ``path`` and run every operation on the case's query: what each gave
    (``{'load': ...}`` only when the model is refused at load)."""
    from tp_gmm_core import PoseTPGMM, load_model
    try:
        model = load_model(path)
    except ValueError as exc:
        return {'load': {'accepted': False, 'message': str(exc)}}
    query = json.loads((Path(path).parent / QUERY).read_text())
    A, b, t = (np.array(query[k], dtype=float) for k in ('A', 'b', 't'))
    pose = isinstance(model, PoseTPGMM)
    ops: dict[str, Callable[[], Any]] = {
        'product': lambda: model.product(A, b),
        'gmr': lambda: model.product(A, b).condition([0], t),
        'reproduce': lambda: model.reproduce(t, A, b),
        'lqt': lambda: model.retriever('lqt').path(t, A, b),
        'step': lambda: model.retriever('product-gmr').step(float(t[len(t) // 2]), 0.01, A, b),
    }
    return {name: _outcome(op, pose) for name, op in ops.items()}


# ------------------------------------------------------------------------- the cases
def _frames(model_path: Path, offset: float = 0.0, scale: float = 1.0,
            ) -> tuple[np.ndarray, np.ndarray]:
    """Frames of the model's task (dough: robot and a dough at 0.6, 0.1; pose models: P
    identity frames), moved by ``offset`` metres along x and y, the rotations times ``scale``."""
    from tp_gmm_core import PoseTPGMM, load_model
    from tp_gmm_core.tasks import Dough, task_frames
    model = load_model(model_path)
    if isinstance(model, PoseTPGMM):
        A = np.tile(np.eye(4), (model.n_frames_, 1, 1))
        b = np.zeros((model.n_frames_, 4))
    else:
        A, b = (x[0] for x in task_frames(Dough(0.6, 0.1, 0.5), 1))
    A, b = A.copy(), b.copy()
    A[:, 1:, 1:] *= scale
    b[:, 1:3] += offset
    return A, b


def _times(model_path: Path) -> np.ndarray:
    from tp_gmm_core import load_model
    return np.linspace(0.0, load_model(model_path).movement_duration, 21)


def _query(pose: bool = False, offset: float = 0.0, scale: float = 1.0,
           times: Callable[[np.ndarray], np.ndarray] | None = None,
           arrays: Callable[[dict[str, np.ndarray]], None] | None = None,
           ) -> Callable[[Any, Path], Path]:
    """A case: the good (pose) model, its ``arrays`` changed in place, asked at frames
    moved by ``offset`` (rotations scaled by ``scale``) and at ``times(t)``."""
    def make(src: Any, path: Path) -> Path:
        from bad_inputs import _model_content, _npz
        good = src.pose_model if pose else src.model
        content, _ = _model_content(good)
        if arrays is not None:
            arrays(content)
        path.write_bytes(_npz(content))
        t = _times(good)
        A, b = _frames(good, offset, scale)
        write_query(path, A, b, t if times is None else times(t))
        return path
    return make


def _scaled(name: str, factor: float) -> Callable[[dict[str, np.ndarray]], None]:
    def change(content: dict[str, np.ndarray]) -> None:
        content[name] = content[name] * factor
    return change


def _tiny_eigenvalue(content: dict[str, np.ndarray]) -> None:
    """Every covariance with one eigenvalue 1e-14 of its largest: still SPD to a Cholesky."""
    covs = content['covariances']
    w, v = np.linalg.eigh(covs)
    w[..., 0] = w[..., -1] * 1e-14
    content['covariances'] = (v * w[..., None, :]) @ np.swapaxes(v, -1, -2)


def _absurd_means(content: dict[str, np.ndarray]) -> None:
    content['means'] = content['means'].copy()
    content['means'][..., 1:4] += 1e12


def _nan(t: np.ndarray) -> np.ndarray:
    t = t.copy()
    t[3] = math.nan
    return t


NUMERIC_CASES: list[tuple[str, Callable[[Any, Path], Path], str | None]] = [
    ('Eq. 5: frames 1e6 m away', _query(offset=1e6), ''),
    ('Eq. 5: frames 1e8 m away', _query(offset=1e8), ''),
    ('Eq. 5 on R^3 x S^3: frames 1e6 m away', _query(pose=True, offset=1e6), ''),
    ('Eq. 5 on R^3 x S^3: frames 1e8 m away', _query(pose=True, offset=1e8), ''),
    ('GMR: times 1e12 s', _query(times=lambda t: t + 1e12), 'standard deviations'),
    ('GMR on R^3 x S^3: times 1e12 s', _query(pose=True, times=lambda t: t + 1e12),
     'standard deviations'),
    ('GMR: a NaN time', _query(times=_nan), 'NaN'),
    ('frames: rotations scaled by 1e-12 (nearly singular)', _query(scale=1e-12), 'singular'),
    ('frames: a rotation scaled by 2 (a pose model needs a rotation)',
     _query(pose=True, scale=2.0), 'not a rotation'),
    ('frames: NaN offset', _query(offset=math.nan), 'NaN'),
    ('covariances with an eigenvalue 1e-14 of their largest', _query(arrays=_tiny_eigenvalue),
     None),
    ('pose covariances with an eigenvalue 1e-14 of their largest',
     _query(pose=True, arrays=_tiny_eigenvalue), None),
    ('covariances 1e150 times too large', _query(arrays=_scaled('covariances', 1e150)), None),
    ('covariances 1e-150 times too small', _query(arrays=_scaled('covariances', 1e-150)), None),
    ('means 1e12 m away', _query(arrays=_absurd_means), None),
    ('pose means 1e12 m away', _query(pose=True, arrays=_absurd_means), None),
    ('priors 1e-300', _query(arrays=_scaled('priors', 1e-300)), 'priors must'),
]
r"""(name, make, reason) of every numeric case (:func:`numeric_cases` makes them ``Case``\ s)."""


def numeric_cases(case_type: type) -> list[Any]:
    """The cases as ``case_type`` (``bad_inputs.Case``) of kind ``'numeric'``."""
    return [case_type(name, 'numeric', make, reason)
            for name, make, reason in NUMERIC_CASES]
