"""Numeric helpers shared by the core tests."""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pytest

from tp_gmm_core.tasks import Demonstration, Dough, dataset_from_demos


def random_spd(rng: np.random.Generator, shape: tuple[int, ...], d: int,
               scale: float = 1.0) -> np.ndarray:
    """SPD matrices (*shape, d, d) with condition numbers up to ~1e3."""
    m = rng.standard_normal((*shape, d, d))
    q, _ = np.linalg.qr(m)
    eig = scale * np.exp(rng.uniform(np.log(1e-3), 0, (*shape, d)))
    return np.einsum('...ij,...j,...kj->...ik', q, eig, q)


def random_invertible(rng: np.random.Generator, shape: tuple[int, ...], d: int) -> np.ndarray:
    """Scaled and sheared (non-orthonormal) invertible matrices (*shape, d, d)."""
    q, _ = np.linalg.qr(rng.standard_normal((*shape, d, d)))
    scale = np.exp(rng.uniform(-1.5, 1.5, (*shape, d)))
    shear = np.triu(rng.uniform(-1, 1, (*shape, d, d)), 1) + np.eye(d)
    return q * scale[..., None, :] @ shear


def dough_dataset(demos: list[tuple[np.ndarray, Dough]]) -> tuple[np.ndarray, ...]:
    """``X`` (N, 4), ``A`` (N, 2, 4, 4), ``b`` (N, 2, 4), lengths (M,) of demonstrations given
    as ``(datapoints [t, x, y, z] (T, 4), dough)`` (the paper's frames: robot and dough)."""
    return dataset_from_demos([Demonstration(t=x[:, 0], x=x[:, 1:], dough=dough)
                               for x, dough in demos])


def assert_usage_errors(main: Callable[[Sequence[str]], int], argvs: Sequence[Sequence[str]],
                        capsys: pytest.CaptureFixture[str], message: str) -> None:
    """Each command line in ``argvs`` ends ``main`` with argparse's usage error (exit 2), and
    ``message`` is in what they print."""
    for argv in argvs:
        with pytest.raises(SystemExit) as exc:
            main(list(argv))
        assert exc.value.code == 2
    assert message in capsys.readouterr().err


def dense_tracking_problem(mu: np.ndarray, Q: np.ndarray, dt: float, r: np.ndarray,
                           order: int) -> tuple[np.ndarray, np.ndarray]:
    """The LQT cost of ``tp_gmm_core.lqt.track`` written out densely: the Hessian H
    (T n, T n) and the linear term g (T n,) of ``x^T H x / 2 - g^T x`` (tracking of ``mu``
    (T, n) with precisions ``Q`` (T, n, n), control weights ``r`` (n,))."""
    from tp_gmm_core.lqt import DIFFERENCES
    T, n = mu.shape
    H = np.zeros((T * n, T * n))
    g = np.zeros(T * n)
    for t in range(T):
        H[t * n:(t + 1) * n, t * n:(t + 1) * n] += Q[t]
        g[t * n:(t + 1) * n] += Q[t] @ mu[t]
    c = np.array(DIFFERENCES[order])
    for row in range(T - order):              # r_i |D x_i|^2 / dt^(2 order - 1) per window
        D = np.zeros(T)
        D[row:row + order + 1] = c
        H += np.kron(np.outer(D, D), np.diag(r)) / dt ** (2 * order - 1)
    return H, g
