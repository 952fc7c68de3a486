"""The E-step numerics of the Euclidean TP-GMM: datapoints prepared per frame in chunks
(:class:`_PreparedData`), per-frame and product log-likelihoods in the log domain."""
from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from ._linalg import solve_into
from .gmm import logsumexp
from .products import euclidean_product
from .retrieval import frame_runs as _frame_runs

__all__ = []


_LOG_2PI = float(np.log(2.0 * np.pi))


if hasattr(np.ndarray, 'mT'):   # numpy >= 2: a view without np.swapaxes' Python overhead
    def _mT(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return a.mT
else:  # pragma: no cover - numpy 1.x
    def _mT(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.swapaxes(a, -1, -2)

# Runs of identical frames at least this long (on average) are handled one run at a time
# with matrix products; shorter ones (time-varying frames) datapoint by datapoint.
_LONG_RUN = 64


def _normalise_in_place(log_prob: NDArray[np.float64]) -> float:
    """Turn ``log(pi_i p_i(xi_n))`` (K, N) into responsibilities; returns the mean log-norm."""
    top = log_prob.max(axis=0)
    log_prob -= top
    np.exp(log_prob, out=log_prob)
    total = log_prob.sum(axis=0)
    log_prob /= total
    return float(np.mean(np.log(total) + top))


def _mean_log_norm(log_prob: NDArray[np.float64]) -> float:
    """Mean over datapoints of ``log sum_i exp(log_prob[i, n])`` for (K, N)."""
    return float(np.mean(logsumexp(log_prob, axis=0)))


def _frame_matrix(A: NDArray[np.float64], b: NDArray[np.float64], *, guard: bool,
                  ) -> NDArray[np.float64]:
    """``[A^-1 b | A^-1]`` ([S,] P, D, D+1) by one batched solve ``A^-1 [b | I]``.

    ``guard=False`` for frames known to be invertible (a singular one would also warn).
    """
    rhs = np.empty((*b.shape, b.shape[-1] + 1))
    rhs[..., 1:] = np.eye(b.shape[-1])
    rhs[..., 0] = b
    out = np.empty_like(rhs)
    if guard:
        with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
            solve_into(A, rhs, out)
    else:
        solve_into(A, rhs, out)
    return out


def _log_prob_per_frame(data: _PreparedData, priors: NDArray[np.float64],
                        means: NDArray[np.float64], chol: NDArray[np.float64],
                        chol_inv: NDArray[np.float64], noise: float) -> NDArray[np.float64]:
    """``log pi_i + sum_j [log N(local_nj | Z^mu_ij, Z^Sigma_ij) - noise tr(Z^Sigma_ij^-1) / 2]``
    (K, N), in the frames' local coordinates (no ``log|det A|`` term)."""
    k, p, d = means.shape
    # Rows (i, d) of L_ij^-1 for each frame j: one (K D x D) @ (D x n) product per frame
    # whitens every datapoint for every component.
    rows = chol_inv.transpose(1, 0, 2, 3).reshape(p, k * d, d)
    offset = np.matmul(chol_inv, means[..., None]).transpose(1, 0, 2, 3).reshape(p, k * d, 1)
    half_log_det = np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(axis=(1, 2))   # (K,)
    const = np.log(priors) - half_log_det - 0.5 * p * d * _LOG_2PI
    if noise:   # E_eps of the Mahalanobis term: tr(Z^Sigma^-1) = ||L^-1||_F^2
        const -= 0.5 * noise * np.square(chol_inv).sum(axis=(1, 2, 3))
    out = np.empty((k, data.n))
    for sl in data.chunks():
        m = sl.stop - sl.start
        z = np.matmul(rows, data.local_t[:, :, sl], out=data.work('whitened', p, k * d)[..., :m])
        z -= offset
        z *= z
        _minus_half_sum_plus(z.reshape(p, k, d, m), (0, 2), const, out[:, sl])
    return out


def _minus_half_sum_plus(z: NDArray[np.float64], axis: tuple[int, ...], const: NDArray[np.float64],
                         out: NDArray[np.float64]) -> None:
    """``out[...] = const[:, None] - z.sum(axis) / 2`` without temporaries."""
    np.sum(z, axis=axis, out=out)
    out *= -0.5
    out += const[:, None]


def _log_prob_product(data: _PreparedData, priors: NDArray[np.float64],
                      means: NDArray[np.float64],
                      chol_inv: NDArray[np.float64]) -> NDArray[np.float64]:
    """``log pi_i + log N(xi_n | mu_i, Sigma_i)`` (K, N) of the Eq. 5 product at each frame."""
    k, _, d = means.shape
    log_pi = np.log(priors)
    whitened = (chol_inv @ means[..., None])[..., 0]
    out = np.empty((k, data.n))
    for sl in data.chunks():
        first, last = int(data.run[sl.start]), int(data.run[sl.stop - 1]) + 1
        prod = euclidean_product(means, chol_inv, data.A_runs[first:last, None],
                                 data.b_runs[first:last, None], whitened_means=whitened)
        r_t = np.swapaxes(prod.chol_precision, -1, -2)                    # Lambda = R R^T
        mu = prod.mean[..., None]                                          # (S, K, D, 1)
        const = log_pi + np.log(np.diagonal(r_t, axis1=-2, axis2=-1)).sum(-1) - 0.5 * d * _LOG_2PI
        if data.long_runs:   # few runs: one (K D x D) @ (D x n_s) product per run
            rows = r_t.reshape(-1, k * d, d)                               # R_i^T stacked
            offsets = np.matmul(r_t, mu).reshape(-1, k * d, 1)
            for s in range(first, last):
                start = max(int(data.run_starts[s]), sl.start)
                stop = min(int(data.run_starts[s + 1]), sl.stop)
                z = np.matmul(rows[s - first], data.X[start:stop].T,
                              out=data.work('run_z', k * d)[:, :stop - start])
                z -= offsets[s - first]
                z *= z
                _minus_half_sum_plus(z.reshape(k, d, -1), (1,), const[s - first],
                                     out[:, start:stop])
        else:                # time-varying frames: every datapoint has its own products
            loc = data.run[sl] - first
            diff = data.X[sl][:, None, :, None] - mu[loc]                  # (n, K, D, 1)
            z = np.matmul(r_t[loc], diff)[..., 0]
            out[:, sl] = (const[loc] - 0.5 * np.einsum('nkd,nkd->nk', z, z)).T
    return out


class _PreparedData:
    """Datapoints with their frames grouped in runs and projected into every frame."""

    def __init__(self, X: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
                 chunk_size: int) -> None:
        self.X = X
        self.n, self.d = X.shape
        self.p = A.shape[1]
        self.chunk_size = chunk_size
        self._work: dict[str, NDArray[np.float64]] = {}
        self.run, self.A_runs, self.b_runs = _frame_runs(A, b)
        n_runs = self.A_runs.shape[0]
        self.run_starts = np.searchsorted(self.run, np.arange(n_runs + 1))  # (S+1,), n last
        self.long_runs = self.n >= _LONG_RUN * n_runs
        self.frame_runs = _frame_matrix(self.A_runs, self.b_runs, guard=False)   # [A^-1 b | A^-1]
        self.A_inv_runs = self.frame_runs[..., 1:]
        log_det = np.linalg.slogdet(self.A_runs)[1].sum(axis=1)             # (S,)
        self.mean_log_det_a = float(np.diff(self.run_starts) @ log_det) / self.n
        local_b = self.frame_runs[..., :1]                                  # (S, P, D, 1)
        self.local_t = np.empty((self.p, self.d, self.n))                   # A_j^-1 (xi - b_j)
        if self.long_runs:
            for s in range(n_runs):
                rows = slice(int(self.run_starts[s]), int(self.run_starts[s + 1]))
                self.local_t[:, :, rows] = np.matmul(self.A_inv_runs[s], X[rows].T) - local_b[s]
        else:
            for sl in self.chunks():
                r = self.run[sl]
                local = np.matmul(self.A_inv_runs[r], X[sl][:, None, :, None]) - local_b[r]
                self.local_t[:, :, sl] = local[..., 0].transpose(1, 2, 0)

    def work(self, name: str, *shape: int) -> NDArray[np.float64]:
        """A work array ``(*shape, chunk length)`` allocated once per name and reused.

        Large temporaries allocated anew at every EM step cost more in page faults than
        their arithmetic (measured: 2 x 300 kB per M-step tripled its time at N = 800).
        """
        full = (*shape, min(self.chunk_size, self.n))
        buf = self._work.get(name)
        if buf is None or buf.shape != full:
            buf = self._work[name] = np.empty(full)
        return buf

    @property
    def local(self) -> NDArray[np.float64]:
        """The datapoints in every frame, (N, P, D)."""
        return np.ascontiguousarray(self.local_t.transpose(2, 0, 1))

    def chunks(self) -> Iterator[slice]:
        for start in range(0, self.n, self.chunk_size):
            yield slice(start, min(start + self.chunk_size, self.n))
