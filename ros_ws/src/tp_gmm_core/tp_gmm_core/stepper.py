"""GMR one control step at a time on cached products (:class:`ReproductionStepper`)."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validation import (
    check_choice,
)
from .gmm import GMR_COVARIANCES, GaussianMixture

if TYPE_CHECKING:
    from .tpgmm import TPGMM

__all__ = ['ReproductionStepper']


class ReproductionStepper:
    """Eq. 5 products and Eq. 3 GMR at one time, for frames that may move at every tick.

    Made by :meth:`TPGMM.stepper`; equal to ``model.reproduce([t], A, b)`` for one step.
    ``stepper(t, A, b)`` computes the products for new frames (the model's Eq. 5 kernel,
    :mod:`tp_gmm_core.products`) and conditions them on ``t``; ``stepper(t)`` conditions the
    last frames' products on a new time (the regression's parts are kept with them).

    Parameters
    ----------
    model : TPGMM
        A fitted model.
    covariance : {'eq3', 'total'}
        See :meth:`GaussianMixture.condition`.
    validate : bool
        Check each new set of frames (finiteness, condition number) and each time (finite).
        ``False`` skips the frame checks, for frames validated on arrival.

    The returned arrays are new for every call; use one stepper per thread.
    """

    def __init__(self, model: TPGMM, *, covariance: Literal['eq3', 'total'] = 'eq3',
                 validate: bool = True) -> None:
        check_choice(covariance, 'covariance', GMR_COVARIANCES)
        model._check_fitted()
        self.model, self.covariance, self.validate = model, covariance, bool(validate)
        self.n_components, self.n_frames, self.n_dims = model.dims
        self.products: GaussianMixture | None = None

    def set_frames(self, A: ArrayLike, b: ArrayLike) -> None:
        """Compute the products for frames ``A`` (P, D, D), ``b`` (P, D).

        Raises
        ------
        ValueError
            On a wrong shape, NaN/inf or a singular ``A`` (checked with ``validate=True``);
            the previous frames are kept then.
        """
        A = np.asarray(A, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        p, d = self.n_frames, self.n_dims
        if A.shape != (p, d, d) or b.shape != (p, d):
            raise ValueError(f'frames must be A (P, D, D) = ({p}, {d}, {d}) and b (P, D) = '
                             f'({p}, {d}); got A {A.shape}, b {b.shape}')
        self.products = self.model.product(A, b, validate=self.validate)

    def __call__(self, t: float, A: ArrayLike | None = None, b: ArrayLike | None = None,
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """GMR at time ``t``: ``(mean (D-1,), covariance (D-1, D-1))``.

        With ``A`` and ``b`` the frames are set first (:meth:`set_frames`); without, the
        last frames' products are reused.
        """
        if A is not None or b is not None:
            if A is None or b is None:
                raise ValueError('give both A and b, or neither to reuse the last frames')
            self.set_frames(A, b)
        elif self.products is None:
            raise ValueError('no frames yet: call stepper(t, A, b) first')
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f't must be finite, got {t}')
        assert self.products is not None
        mean, cov = self.products.condition([0], t, covariance=self.covariance)
        return mean[0], cov[0]
