"""Torque controller of the WAM: gravity compensation plus a Cartesian spring-damper.

As on the paper's robot, the arm is torque controlled:

``tau = tau_id(q, qd) + J_v^T F + J_w^T T + N^T tau_0``

* ``tau_id`` : inverse dynamics at zero acceleration (gravity, Coriolis and centrifugal).
* ``F = K (x* - x) + D (v* - v)`` : the translational virtual spring-damper towards the
  attractor ``x*`` with stiffness ``K`` (3x3, symmetric positive definite); ``D`` gives
  critical damping on every principal axis of ``K`` for the arm's apparent mass
  ``Lambda_v = (J_v M^-1 J_v^T)^-1`` (generalised eigenproblem ``K u = w Lambda_v u``).
* ``T`` : orientation spring-damper keeping the pin horizontal (tool z down) with the
  commanded yaw, critically damped the same way with ``Lambda_w``.
* ``N^T tau_0`` : joint-space damping and a weak pull to a rest posture,
  ``tau_0 = M (k_n (q_rest - q) - d_n qd)``, projected into the null space of the 6-D task
  (dynamically consistent), which settles the redundant elbow. The gains are accelerations
  (scaled by the mass matrix ``M``), so the damping stays stable at the control rate even
  for the tiny inertia of the wrist's self-motion near its singularity (``q6 = 0``).

Torques are saturated to the motors' limits. Plain numpy over a :class:`~.scene.RobotState`;
no simulator and no ROS needed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import CheckedNumbers
from .kinematics import pin_down_rotation, rotation_error
from .scene import RobotState
from .wam_model import EFFORT_LIMITS, HOME_JOINTS, N_JOINTS

__all__ = [
    'ControllerGains',
    'ImpedanceController',
    'ImpedanceTarget',
    'critical_damping',
]


def critical_damping(K: ArrayLike, mass: ArrayLike, ratio: float = 1.0) -> NDArray[np.float64]:
    """Damping matrix giving ``ratio`` x critical damping on every mode of ``(mass, K)``.

    Parameters
    ----------
    K : array_like, shape (d, d)
        Symmetric positive semi-definite stiffness.
    mass : array_like, shape (d, d)
        Symmetric positive definite mass (apparent inertia).
    ratio : float
        Damping ratio (1 = critical).

    Returns
    -------
    D : ndarray, shape (d, d)
        ``L U diag(2 ratio sqrt(w)) U^T L^T`` with ``mass = L L^T`` and
        ``L^-1 K L^-T = U diag(w) U^T``; symmetric positive semi-definite.
    """
    K = np.asarray(K, dtype=np.float64)
    L = np.linalg.cholesky(np.asarray(mass, dtype=np.float64))
    Li = np.linalg.inv(L)
    w, U = np.linalg.eigh(Li @ K @ Li.T)
    LU = L @ U
    return (LU * (2.0 * ratio * np.sqrt(np.clip(w, 0.0, None)))) @ LU.T


@dataclass(frozen=True)
class ImpedanceTarget:
    """Attractor of the spring-damper.

    Parameters
    ----------
    position : array_like, shape (3,)
        Attractor ``x*`` of the tool point, ``wam_base`` (m).
    yaw : float
        Yaw of the tool's x axis (rolling direction) (rad); the tool z axis points down.
    stiffness : array_like, shape (3, 3)
        Translational stiffness ``K`` (N/m), already validated and clipped.
    velocity : array_like, shape (3,)
        Feed-forward attractor velocity ``v*`` (m/s).
    """

    position: NDArray[np.float64]
    yaw: float
    stiffness: NDArray[np.float64]
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class ControllerGains(CheckedNumbers, positive=False):
    """Gains of :class:`ImpedanceController`.

    Parameters
    ----------
    orientation_stiffness : float
        Rotational stiffness of the pin's orientation (N m/rad), isotropic.
    damping_ratio : float
        Damping ratio of the translational and rotational spring-dampers.
    null_stiffness : float
        Pull of the null-space posture term towards ``rest_posture`` (1/s^2, scaled by ``M``).
    null_damping : float
        Joint-space damping in the null space (1/s, scaled by ``M``).
    rest_posture : array_like, shape (7,)
        Posture the redundancy is drawn to (rad).
    effort_limits : array_like, shape (7,)
        Torque saturation (N m).
    max_force : float
        Saturation of the norm of the spring force ``K (x* - x)`` (N): a far attractor pulls
        with at most this force instead of jerking the arm (the damping is not saturated).
    """

    orientation_stiffness: float = 40.0
    damping_ratio: float = 1.0
    null_stiffness: float = 10.0
    null_damping: float = 6.0
    rest_posture: tuple[float, ...] = tuple(HOME_JOINTS.tolist())
    effort_limits: tuple[float, ...] = tuple(EFFORT_LIMITS.tolist())
    max_force: float = 100.0

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ('rest_posture', 'effort_limits'):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (N_JOINTS,) or not np.all(np.isfinite(v)):
                raise ValueError(f'{name} must be {N_JOINTS} finite numbers, got '
                                 f'{getattr(self, name)!r}')
            object.__setattr__(self, name, tuple(v.tolist()))
        if np.any(np.asarray(self.effort_limits) <= 0):
            raise ValueError('effort_limits must be positive')


class ImpedanceController:
    """Gravity compensation + Cartesian impedance + null-space damping (see module doc)."""

    def __init__(self, gains: ControllerGains | None = None) -> None:
        self.gains = ControllerGains() if gains is None else gains
        self._limits = np.asarray(self.gains.effort_limits)
        self._rest = np.asarray(self.gains.rest_posture)
        self._Ko = self.gains.orientation_stiffness * np.eye(3)

    def gravity_compensation(self, state: RobotState) -> NDArray[np.float64]:
        """Torques (7,) that hold the arm against gravity (and cancel Coriolis terms)."""
        return np.clip(state.bias, -self._limits, self._limits)

    def torques(self, state: RobotState, target: ImpedanceTarget) -> NDArray[np.float64]:
        """Joint torques (7,) tracking ``target``.

        Parameters
        ----------
        state : RobotState
            With Jacobian, mass matrix and bias torques.
        target : ImpedanceTarget

        Returns
        -------
        tau : ndarray, shape (7,)
            Saturated to the effort limits; finite for any finite state.
        """
        g = self.gains
        J = state.jacobian
        Jv, Jw = J[:3], J[3:]
        Minv = np.linalg.inv(state.mass_matrix)
        eps = 1e-9 * np.eye(3)
        Lv = np.linalg.inv(Jv @ Minv @ Jv.T + eps)
        Lw = np.linalg.inv(Jw @ Minv @ Jw.T + eps)
        Lv, Lw = 0.5 * (Lv + Lv.T), 0.5 * (Lw + Lw.T)
        K = np.asarray(target.stiffness, dtype=np.float64)
        D = critical_damping(K, Lv, g.damping_ratio)
        spring = K @ (np.asarray(target.position) - state.position)
        s_norm = float(np.linalg.norm(spring))
        if s_norm > g.max_force:  # a far attractor pulls with max_force; the damping still brakes
            spring *= g.max_force / s_norm
        F = spring + D @ (np.asarray(target.velocity) - state.velocity)
        Do = critical_damping(self._Ko, Lw, g.damping_ratio)
        e_o = rotation_error(state.rotation, pin_down_rotation(target.yaw))
        T = self._Ko @ e_o - Do @ state.angular_velocity
        tau_task = Jv.T @ F + Jw.T @ T
        # Dynamically consistent null-space projection of the posture / damping torques.
        L6 = np.linalg.inv(J @ Minv @ J.T + 1e-6 * np.eye(6))
        Jbar = Minv @ J.T @ L6
        N_T = np.eye(N_JOINTS) - J.T @ Jbar.T
        tau_0 = state.mass_matrix @ (
            g.null_stiffness * (self._rest - state.q) - g.null_damping * state.qd
        )
        tau = state.bias + tau_task + N_T @ tau_0
        return np.clip(tau, -self._limits, self._limits)
