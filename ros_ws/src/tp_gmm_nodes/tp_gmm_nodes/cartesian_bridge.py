"""The impedance command mapped onto what common ROS 2 Cartesian controllers take (no ROS).

The reproducer's command (``/wam/impedance_command``, ``impedance_v2``: attractor pose, 3x3
translational and rotational stiffness in ``wam_base``) becomes a target
``geometry_msgs/PoseStamped`` plus the stiffness parameters of a controller
(:data:`FLAVOURS`, names as those controllers declare them):

* ``fzi_compliance``: fzi ``cartesian_controllers``' ``CartesianComplianceController``
  (ROS 2): the target on ``<controller>/target_frame`` (its ``header.frame_id`` must be the
  controller's ``robot_base_link``), the stiffness as the parameters ``stiffness.trans_x``,
  ``stiffness.trans_y``, ``stiffness.trans_z``, ``stiffness.rot_x``, ``stiffness.rot_y``,
  ``stiffness.rot_z``, diagonal in its ``compliance_ref_link``. The matrices are turned into
  that frame (``compliance_frame``: the attractor's axes, for a ``compliance_ref_link`` at
  the tool, or ``wam_base``) and their diagonal taken; what the diagonal cannot carry (the
  coupling between the axes) is reported (:attr:`ControllerSetpoint.dropped_coupling`).
* ``franka_example``: franka_ros's ``cartesian_impedance_example_controller`` (and its ROS 2
  ports): the target on ``<controller>/equilibrium_pose``, the stiffness as the scalar
  parameters ``translational_stiffness`` and ``rotational_stiffness`` (isotropic): the
  smallest eigenvalue of each matrix, so the arm is never stiffer than commanded in any
  direction.

Neither takes a damping ratio: both damp with ``2 sqrt(k)`` of their own. An
``impedance_v1`` command has no rotational stiffness: ``default_rotational_stiffness`` is
used. :class:`CartesianAdapterConfig` declares the adapter node's parameters.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core import quaternion as quat
from tp_gmm_runtime.config import NodeConfig, parameter
from tp_gmm_runtime.messages import ImpedanceCommand

__all__ = ['FLAVOURS', 'CartesianAdapterConfig', 'ControllerSetpoint', 'Flavour',
           'parameters_changed', 'setpoint']


@dataclass(frozen=True)
class Flavour:
    """A controller family: its default node, the target topic under it, its parameters."""

    controller: str
    target: str
    parameters: tuple[str, ...]


FLAVOURS = {
    'fzi_compliance': Flavour('/cartesian_compliance_controller', 'target_frame',
                              ('stiffness.trans_x', 'stiffness.trans_y', 'stiffness.trans_z',
                               'stiffness.rot_x', 'stiffness.rot_y', 'stiffness.rot_z')),
    'franka_example': Flavour('/cartesian_impedance_example_controller', 'equilibrium_pose',
                              ('translational_stiffness', 'rotational_stiffness')),
}
"""The supported controllers by name (the ``flavour`` parameter)."""


@dataclass(frozen=True)
class ControllerSetpoint:
    """What one command becomes for a controller.

    Attributes
    ----------
    position : ndarray, shape (3,)
    quaternion : ndarray, shape (4,)
        The target pose (x, y, z, w) in ``wam_base``.
    parameters : dict of str to float
        The controller's stiffness parameters (N/m, N m/rad).
    dropped_coupling : float
        The largest off-diagonal entry the controller's diagonal stiffness cannot carry,
        relative to the largest diagonal one of the same matrix (0 for the isotropic flavour:
        its loss is the anisotropy itself, never a stiffer direction).
    """

    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    parameters: dict[str, float]
    dropped_coupling: float = 0.0


def _coupling(M: NDArray[np.float64]) -> float:
    off = M - np.diag(np.diag(M))
    return float(np.abs(off).max() / max(float(np.abs(np.diag(M)).max()), 1e-12))


def setpoint(cmd: ImpedanceCommand, flavour: str, *, compliance_frame: str = 'attractor',
             default_rotational_stiffness: float = 40.0) -> ControllerSetpoint:
    """Map a decoded command (:func:`tp_gmm_runtime.messages.decode_impedance`) for ``flavour``.

    Raises
    ------
    ValueError
        An unknown flavour or frame, a non-unit quaternion, a non-finite value.
    """
    if flavour not in FLAVOURS:
        raise ValueError(f'flavour must be one of {sorted(FLAVOURS)}, got {flavour!r}')
    q = quat.check_quaternions(cmd.quaternion, 'the command quaternion')
    K = np.asarray(cmd.stiffness, dtype=np.float64)
    Kr = (default_rotational_stiffness * np.eye(3) if cmd.rotational_stiffness is None
          else np.asarray(cmd.rotational_stiffness, dtype=np.float64))
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(Kr))
            and np.all(np.isfinite(cmd.position))):
        raise ValueError('the command has non-finite values')
    names = FLAVOURS[flavour].parameters
    if flavour == 'franka_example':
        values = [float(np.linalg.eigvalsh(K)[0]), float(np.linalg.eigvalsh(Kr)[0])]
        return ControllerSetpoint(np.asarray(cmd.position, float), q, dict(zip(names, values)))
    if compliance_frame not in ('attractor', 'wam_base'):
        raise ValueError(f"compliance_frame must be 'attractor' or 'wam_base', got "
                         f'{compliance_frame!r}')
    R = quat.to_rotation_matrix(q) if compliance_frame == 'attractor' else np.eye(3)
    Kc, Krc = R.T @ K @ R, R.T @ Kr @ R
    values = np.r_[np.diag(Kc), np.diag(Krc)].tolist()
    return ControllerSetpoint(np.asarray(cmd.position, float), q, dict(zip(names, values)),
                              max(_coupling(Kc), _coupling(Krc)))


def parameters_changed(old: dict[str, float] | None, new: dict[str, float],
                       tolerance: float) -> bool:
    """Whether any value of ``new`` differs from ``old`` by more than ``tolerance``
    (relative): the controller's parameters are set again only then."""
    if old is None or old.keys() != new.keys():
        return True
    return any(abs(new[k] - old[k]) > tolerance * max(abs(old[k]), 1e-9) for k in new)


def _flavour(value: str) -> str | None:
    return None if value in FLAVOURS else f'be one of {sorted(FLAVOURS)}'


@dataclass(frozen=True)
class CartesianAdapterConfig(NodeConfig):
    """The ``cartesian_adapter`` node's parameters (all read at start-up)."""

    flavour: str = parameter(
        'fzi_compliance', "the controller: 'fzi_compliance' (fzi cartesian_controllers' "
        "CartesianComplianceController) or 'franka_example' (franka_ros's "
        'cartesian_impedance_example_controller)', check=_flavour)
    command_topic: str = parameter(
        '/wam/impedance_command', 'the impedance command to map (impedance_v2 or impedance_v1)')
    controller: str = parameter(
        '', "the controller's node name; '' = the flavour's default "
        "('/cartesian_compliance_controller', '/cartesian_impedance_example_controller')")
    target_topic: str = parameter(
        '', "the target pose topic; '' = the controller's 'target_frame' (fzi) or "
        "'equilibrium_pose' (franka)")
    frame_id: str = parameter(
        'wam_base', "header.frame_id of the target pose: the controller's base link "
        '(fzi: robot_base_link; the command is in that frame)')
    compliance_frame: str = parameter(
        'attractor', "fzi: the frame the controller's stiffness is diagonal in, its "
        "compliance_ref_link: 'attractor' (at the tool: the commanded orientation's axes) or "
        "'wam_base'", choices=('attractor', 'wam_base'))
    default_rotational_stiffness: float = parameter(
        40.0, 'rotational stiffness for impedance_v1 commands, which carry none (N m/rad)',
        gt=0)
    parameter_rate: float = parameter(
        10.0, "highest rate of the controller's parameter updates (Hz): setting parameters "
        'is a service call, slower than the pose topic', gt=0, le=100)
    parameter_tolerance: float = parameter(
        0.02, 'a stiffness changing by less than this (relative) is not set again', ge=0)

    def controller_node(self) -> str:
        """The controller's node name (the flavour's default when not given)."""
        name = self.controller or FLAVOURS[self.flavour].controller
        return name if name.startswith('/') else '/' + name

    def target(self) -> str:
        """The target pose topic."""
        return self.target_topic or f'{self.controller_node()}/{FLAVOURS[self.flavour].target}'
