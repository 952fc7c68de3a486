"""Torque controller of the WAM: gravity compensation plus a 6-D Cartesian spring-damper.

As on the paper's robot, the arm is torque controlled:

``tau = tau_id(q, qd) + C qd + J^T W + N^T tau_0``

* ``tau_id`` : inverse dynamics at zero acceleration (gravity, Coriolis and centrifugal);
  ``C qd`` cancels the identified viscous joint friction (``friction``).
* ``W = [F; T]`` : the 6-D virtual spring-damper towards the attractor pose ``(x*, R*)``:
  ``F = K (x* - x)``, ``T = K_r e`` with ``e`` the rotation vector (``wam_base``) turning
  the tool's orientation ``R`` into ``R*`` (from the quaternion of ``R* R^T``, the short way
  round), plus the damping ``D ([v*; w*] - [v; w])``. ``D`` (6x6) gives the commanded damping
  ratio on every mode of the 6-D apparent inertia ``Lambda = (J M^-1 J^T)^-1`` with the
  stiffness ``blkdiag(K, K_r)`` (generalised eigenproblem ``K6 u = w Lambda u``): the
  translation and rotation of the tool are coupled in ``Lambda``, and sizing the damping from
  its 3x3 blocks alone under-damps (measured: an effective ratio of 0.67 for 1 commanded).
* ``N^T tau_0`` : the redundancy (the elbow's self-motion, one dimension for a 6-D task of 7
  joints) kept settled: ``tau_0 = M (k_n N_k (q_rest - q) - d_n qd)``, the posture error taken
  in the kinematic null space (``N_k = I - J^+ J``, so a rest posture far from the task's
  reach never saturates the motors) and the torque projected dynamically consistently
  (``N^T = I - J^T Jbar^T``, ``Jbar = M^-1 J^T Lambda``) so that it does not move the tool.
  The gains are accelerations (scaled by the mass matrix ``M``), so the damping stays stable
  at the control rate even for the tiny inertia of the wrist's self-motion near its
  singularity (``q6 = 0``).

Spring force and moment are saturated (``max_force``, ``max_moment``: a far attractor pulls,
it does not jerk), torques to the motors' limits. Plain numpy over a
:class:`~.scene.RobotState`; no simulator and no ROS needed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import CheckedNumbers
from .kinematics import pin_down_rotation, rotation_error
from .scene import RobotState
from .wam_model import EFFORT_LIMITS, HOME_JOINTS, JOINT_FRICTION, N_JOINTS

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
    """Attractor of the 6-D spring-damper (already validated; ``wam_base``).

    Parameters
    ----------
    position : array_like, shape (3,)
        Attractor ``x*`` of the tool point (m).
    rotation : array_like, shape (3, 3)
        Attractor orientation ``R*`` of the tool (its axes as columns).
    stiffness : array_like, shape (3, 3)
        Translational stiffness ``K`` (N/m).
    rotational_stiffness : array_like, shape (3, 3)
        Rotational stiffness ``K_r`` (N m/rad).
    velocity, angular_velocity : array_like, shape (3,)
        Feed-forward attractor velocity ``v*`` (m/s) and angular velocity ``w*`` (rad/s).
    damping_ratio : float or None
        Damping ratio of every mode; None: the controller's ``damping_ratio``.
    """

    position: NDArray[np.float64]
    rotation: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    rotational_stiffness: NDArray[np.float64]
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    angular_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    damping_ratio: float | None = None

    @classmethod
    def pin_down(cls, position: ArrayLike, yaw: float, stiffness: ArrayLike,
                 rotational_stiffness: float | ArrayLike,
                 velocity: ArrayLike | None = None) -> ImpedanceTarget:
        """The pin horizontal (tool z down) at ``yaw``: the first command layout's target."""
        Kr = np.asarray(rotational_stiffness, dtype=np.float64)
        return cls(np.asarray(position, dtype=np.float64), pin_down_rotation(yaw),
                   np.asarray(stiffness, dtype=np.float64),
                   Kr * np.eye(3) if Kr.ndim == 0 else Kr,
                   np.zeros(3) if velocity is None else np.asarray(velocity, dtype=np.float64))


@dataclass(frozen=True)
class ControllerGains(CheckedNumbers, positive=False):
    """Gains of :class:`ImpedanceController`.

    Parameters
    ----------
    orientation_stiffness : float
        Isotropic rotational stiffness (N m/rad) of the targets that carry none of their own
        (hold, the ``impedance_v1`` command): the driver's default, not the controller's.
    damping_ratio : float
        Damping ratio of a target that commands none.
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
    max_moment : float
        Saturation of the norm of the spring moment ``K_r e`` (N m), likewise.
    friction : array_like, shape (7,)
        Viscous joint friction the controller cancels (N m s/rad), the identified friction of
        the arm (by default the simulated plant's,
        :data:`~wam_sim_bridge.wam_model.JOINT_FRICTION`); gravity compensation alone (teach
        mode) leaves it, so that a teacher feels it. Uncancelled, it adds up to 25 % to the
        damping ratio of the slow modes and makes the self-motion settle 4x slower, moving the
        tool by 3 mm (measured, ``bench_impedance``).
    """

    orientation_stiffness: float = 40.0
    damping_ratio: float = 1.0
    null_stiffness: float = 900.0
    null_damping: float = 60.0
    rest_posture: tuple[float, ...] = tuple(HOME_JOINTS.tolist())
    effort_limits: tuple[float, ...] = tuple(EFFORT_LIMITS.tolist())
    max_force: float = 100.0
    max_moment: float = 6.0
    friction: tuple[float, ...] = tuple(JOINT_FRICTION.tolist())

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ('rest_posture', 'effort_limits', 'friction'):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (N_JOINTS,) or not np.all(np.isfinite(v)):
                raise ValueError(f'{name} must be {N_JOINTS} finite numbers, got '
                                 f'{getattr(self, name)!r}')
            object.__setattr__(self, name, tuple(v.tolist()))
        if np.any(np.asarray(self.effort_limits) <= 0):
            raise ValueError('effort_limits must be positive')
        if np.any(np.asarray(self.friction) < 0):
            raise ValueError('friction must be >= 0')


def _saturated(v: NDArray[np.float64], limit: float) -> NDArray[np.float64]:
    """``v`` scaled down to norm ``limit`` if longer."""
    norm = float(np.linalg.norm(v))
    return v * (limit / norm) if norm > limit else v


class ImpedanceController:
    """Gravity compensation + 6-D Cartesian impedance + null-space settling (see module doc)."""

    def __init__(self, gains: ControllerGains | None = None) -> None:
        self.gains = ControllerGains() if gains is None else gains
        self._limits = np.asarray(self.gains.effort_limits)
        self._rest = np.asarray(self.gains.rest_posture)
        self._friction = np.asarray(self.gains.friction)

    def gravity_compensation(self, state: RobotState) -> NDArray[np.float64]:
        """Torques (7,) that hold the arm against gravity (and cancel Coriolis terms)."""
        return np.clip(state.bias, -self._limits, self._limits)

    @staticmethod
    def apparent_inertia(state: RobotState,
                         minv_jt: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The 6-D apparent inertia ``Lambda = (J M^-1 J^T)^-1`` of the tool point (6, 6);
        ``minv_jt`` is ``M^-1 J^T`` (7, 6) when the caller has it."""
        J = state.jacobian
        minv_jt = np.linalg.solve(state.mass_matrix, J.T) if minv_jt is None else minv_jt
        L6 = np.linalg.inv(J @ minv_jt + 1e-6 * np.eye(6))
        return 0.5 * (L6 + L6.T)

    def wrench(self, state: RobotState, target: ImpedanceTarget,
               inertia: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The task wrench ``[F; T]`` (6,) of the spring-damper towards ``target``."""
        g = self.gains
        L6 = self.apparent_inertia(state) if inertia is None else inertia
        K6 = np.zeros((6, 6))
        K6[:3, :3] = target.stiffness
        K6[3:, 3:] = target.rotational_stiffness
        ratio = g.damping_ratio if target.damping_ratio is None else target.damping_ratio
        D6 = critical_damping(K6, L6, ratio)
        spring = _saturated(np.asarray(target.stiffness) @ (target.position - state.position),
                            g.max_force)
        e_o = rotation_error(state.rotation, target.rotation)
        moment = _saturated(np.asarray(target.rotational_stiffness) @ e_o, g.max_moment)
        twist_error = np.concatenate([target.velocity - state.velocity,
                                      target.angular_velocity - state.angular_velocity])
        return np.concatenate([spring, moment]) + D6 @ twist_error

    def null_torques(self, state: RobotState, inertia: NDArray[np.float64] | None = None,
                     minv_jt: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """``N^T tau_0`` (7,): the redundancy's posture and damping, without task effect."""
        g = self.gains
        J, M = state.jacobian, state.mass_matrix
        minv_jt = np.linalg.solve(M, J.T) if minv_jt is None else minv_jt
        L6 = self.apparent_inertia(state, minv_jt) if inertia is None else inertia
        N_T = np.eye(N_JOINTS) - J.T @ (minv_jt @ L6).T
        # kinematic null space: J^+ J with J^+ = J^T (J J^T)^-1 (J has full rank away from
        # singularities; the tiny regularisation keeps it finite at them)
        N_k = np.eye(N_JOINTS) - J.T @ np.linalg.solve(J @ J.T + 1e-9 * np.eye(6), J)
        tau_0 = M @ (g.null_stiffness * (N_k @ (self._rest - state.q)) - g.null_damping * state.qd)
        return N_T @ tau_0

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
        minv_jt = np.linalg.solve(state.mass_matrix, state.jacobian.T)
        L6 = self.apparent_inertia(state, minv_jt)
        tau = (state.bias + self._friction * state.qd
               + state.jacobian.T @ self.wrench(state, target, L6)
               + self.null_torques(state, L6, minv_jt))
        return np.clip(tau, -self._limits, self._limits)
