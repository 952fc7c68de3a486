"""Gaussians on R^n x S^3: Karcher means, tangent covariances, products and GMR (:mod:`.maps`,
:mod:`.products`, :mod:`.mixture`, each importing only those before it).

A point of the manifold is an array ``(..., n + 4)``: ``n`` Euclidean coordinates followed by
a unit quaternion ``(qx, qy, qz, qw)``. A tangent vector at a point is ``(..., n + 3)``: the
Euclidean difference followed by the body-frame rotation vector of
:mod:`tp_gmm_core.quaternion` (radians). A Gaussian ``N(mu, Sigma)`` on the manifold is the
density of ``x = exp_map(mu, v)`` with ``v ~ N(0, Sigma)`` in the tangent space at ``mu``
(Zeestraten et al., RA-L 2017; Calinon, IEEE RAM 2020), so ``Sigma`` is ``(n + 3, n + 3)``.

What differs from a Euclidean Gaussian, and how it is handled here:

* **Means** are Karcher (Frechet) means: ``mu`` with ``sum_n w_n log_map(mu, x_n) = 0``,
  found by fixed-point iteration from the chordal mean of the quaternions (the principal
  eigenvector of ``sum w q q^T``, which is blind to the sign of each quaternion).
* **Changes of tangent space** (the chart at one point to the chart at another) use the
  differential of the log map (:func:`log_differential`): parallel transport times the
  Jacobi-field factor of the sphere. Transport alone is its isometric part (first order in
  the distance); the differential is exact to first order in the spread.
* **Products** of Gaussians (the Eq. 5 analogue) are the mode of the product density,
  ``argmin_x sum_j |log_map(mu_j, x)|^2_{Lambda_j}``, found by Gauss-Newton with the exact
  residual Jacobians (the precisions moved to the estimate by the differential), and the
  covariance ``(sum_j J_j^T Lambda_j J_j)^-1`` at the mode (the Laplace / Gauss-Newton
  approximation). Zeestraten's iteration, which moves the precisions by parallel transport
  only, converges to a point a second-order distance away; this one to the exact mode. The
  cost is quadratic in the Euclidean part, which is eliminated in closed form, so that the
  iterations run on S^3 alone (:func:`reduced_product`).
* **GMR** conditions every component on the Euclidean input in its own tangent space,
  moves each conditional Gaussian to the chart of the weighted Karcher mean of the
  conditional means, and mixes them there.
"""
from __future__ import annotations

from .maps import (
    GMR_MEAN_TOL,
    MAX_ITER,
    MEAN_TOL,
    PRODUCT_TOL,
    check_points,
    exp_map,
    log_differential,
    log_gaussian,
    log_map,
    weighted_covariance,
    weighted_mean,
)
from .mixture import ManifoldGaussianMixture
from .products import gaussian_product, reduced_product

__all__ = [
    'GMR_MEAN_TOL',
    'MAX_ITER',
    'MEAN_TOL',
    'PRODUCT_TOL',
    'ManifoldGaussianMixture',
    'check_points',
    'exp_map',
    'gaussian_product',
    'log_differential',
    'log_gaussian',
    'log_map',
    'reduced_product',
    'weighted_covariance',
    'weighted_mean',
]
