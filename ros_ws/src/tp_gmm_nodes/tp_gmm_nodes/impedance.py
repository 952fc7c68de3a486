"""Stiffness from what the demonstrations agree on: the reproducer's impedance policy (no ROS).

The translational stiffness is the scaled precision of the retrieved position covariance,
``K = clip(scale Sigma^-1)`` (N/m, eigenvalues clipped, principal directions kept). The
rotational stiffness is the same rule in the tangent space of the orientation: a pose model
(:class:`~tp_gmm_core.PoseTPGMM`) retrieves the rotation covariance ``Sigma_r`` (3, 3, rad^2)
over body-frame rotation vectors at the retrieved mean quaternion ``q*``
(``q = q* ⊗ exp(r)``, :mod:`tp_gmm_core.quaternion`), so ``K_r = R* clip(scale_r
Sigma_r^-1) R*^T`` (N m/rad) in ``wam_base``, ``R*`` the rotation of ``q*``: stiff about the
axes the demonstrations held the tool still around, compliant about those they turned it
about. A position-only model, or an orientation taken from a frame's axes, has no rotation
covariance: then ``K_r`` is a configured constant, isotropic.

:func:`angular_velocity` gives the feed-forward angular velocity of consecutive commanded
orientations. :class:`ImpedancePolicy` is made from the reproducer's parameters
(:meth:`ImpedancePolicy.from_config`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core import quaternion as quat

__all__ = ['ImpedancePolicy', 'angular_velocity', 'clipped_precision']


def clipped_precision(covariance: ArrayLike, scale: float, low: float, high: float,
                      what: str = 'covariance') -> NDArray[np.float64]:
    """``clip(scale * Sigma^-1)`` (3, 3): eigenvalues clipped into ``[low, high]``.

    Parameters
    ----------
    covariance : array_like, shape (3, 3)
        Symmetric positive definite ``Sigma``.
    scale, low, high : float
        Stiffness per unit of precision and the bounds of the stiffness eigenvalues.
    what : str
        Names the covariance in the error.

    Raises
    ------
    ValueError
        If the covariance is not a finite 3x3 positive definite matrix.
    """
    cov = np.asarray(covariance, dtype=np.float64)
    if cov.shape != (3, 3) or not np.all(np.isfinite(cov)):
        raise ValueError(f'the retrieved {what} is not a finite 3x3 matrix')
    eigvals, eigvecs = np.linalg.eigh(0.5 * (cov + cov.T))
    if eigvals[0] <= 0:
        raise ValueError(f'the retrieved {what} is not positive definite')
    k = np.clip(scale / eigvals, low, high)
    K = (eigvecs * k) @ eigvecs.T
    return 0.5 * (K + K.T)


def angular_velocity(previous: ArrayLike | None, current: ArrayLike, dt: float,
                     max_speed: float) -> NDArray[np.float64]:
    """Angular velocity (3,, rad/s, ``wam_base``) turning ``previous`` into ``current``
    (unit quaternions x, y, z, w) in ``dt`` seconds, its norm at most ``max_speed``.

    Zero without a previous orientation or time step. An orientation that jumps (a frame
    moved) is bounded rather than sent as a spike the driver would refuse.
    """
    if previous is None or not dt > 0:
        return np.zeros(3)
    body = quat.log_map(previous, current)                 # current = previous ⊗ exp(body)
    w = quat.to_rotation_matrix(previous) @ body / dt
    speed = float(np.linalg.norm(w))
    return w * (max_speed / speed) if speed > max_speed else w


@dataclass
class ImpedancePolicy:
    """Stiffness from the retrieved covariances (see the module doc).

    Parameters
    ----------
    stiffness_scale : float
        N/m per unit of precision (1/m^2): a 3 mm standard deviation (precision 1.1e5) gives
        1100 N/m with the default 0.01.
    stiffness_min, stiffness_max : float
        Bounds of the translational stiffness eigenvalues (N/m).
    rotational_stiffness_scale : float
        N m/rad per unit of rotational precision (1/rad^2): a 3 deg standard deviation
        (precision 365) gives 36 N m/rad with the default 0.1.
    rotational_stiffness_min, rotational_stiffness_max : float
        Bounds of the rotational stiffness eigenvalues (N m/rad).
    rotational_stiffness : float
        The isotropic rotational stiffness without a rotation covariance (N m/rad).
    """

    stiffness_scale: float = 0.01
    stiffness_min: float = 300.0
    stiffness_max: float = 2000.0
    rotational_stiffness_scale: float = 0.1
    rotational_stiffness_min: float = 5.0
    rotational_stiffness_max: float = 60.0
    rotational_stiffness: float = 40.0

    def __post_init__(self) -> None:
        if not (0 < self.stiffness_min <= self.stiffness_max) or not self.stiffness_scale > 0:
            raise ValueError('need 0 < stiffness_min <= stiffness_max and stiffness_scale > 0')
        if not (0 < self.rotational_stiffness_min <= self.rotational_stiffness_max) or \
                not self.rotational_stiffness_scale > 0 or not self.rotational_stiffness > 0:
            raise ValueError('need 0 < rotational_stiffness_min <= rotational_stiffness_max, '
                             'rotational_stiffness_scale > 0 and rotational_stiffness > 0')

    @classmethod
    def from_config(cls, config: Any) -> ImpedancePolicy:
        """The policy of a :class:`~tp_gmm_nodes.reproduction.ReproducerConfig`."""
        return cls(**{name: getattr(config, name) for name in cls.__dataclass_fields__})

    def stiffness(self, covariance: ArrayLike) -> NDArray[np.float64]:
        """Clipped stiffness (3, 3) of a position covariance (3, 3); ValueError if it is not
        SPD or not finite."""
        return clipped_precision(covariance, self.stiffness_scale, self.stiffness_min,
                                 self.stiffness_max)

    def rotational(self, rotation_covariance: ArrayLike | None = None,
                   quaternion: ArrayLike | None = None) -> NDArray[np.float64]:
        """Rotational stiffness (3, 3, N m/rad) in ``wam_base``.

        Parameters
        ----------
        rotation_covariance : array_like, shape (3, 3), optional
            The retrieved covariance of body-frame rotation vectors (rad^2) at
            ``quaternion``; None: the constant ``rotational_stiffness``.
        quaternion : array_like, shape (4,), optional
            The retrieved mean orientation (x, y, z, w) the covariance is tangent at.
        """
        if rotation_covariance is None:
            return self.rotational_stiffness * np.eye(3)
        if quaternion is None:
            raise ValueError('a rotation covariance needs the orientation it is tangent at')
        body = clipped_precision(rotation_covariance, self.rotational_stiffness_scale,
                                 self.rotational_stiffness_min, self.rotational_stiffness_max,
                                 'rotation covariance')
        R = quat.to_rotation_matrix(quat.check_quaternions(quaternion, 'the orientation'))
        K = R @ body @ R.T
        return 0.5 * (K + K.T)
