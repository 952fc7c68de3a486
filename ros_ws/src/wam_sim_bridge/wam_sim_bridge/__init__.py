"""wam_sim_bridge: a PyBullet Barrett WAM behind the ROS 2 interface of a real driver.

The node (``python -m wam_sim_bridge.wam_sim``) is thin; the logic lives in plain modules
usable without ROS: :mod:`.wam_model` (kinematics/inertias, URDF), :mod:`.kinematics`,
:mod:`.controller`, :mod:`.command` (the impedance commands, ``impedance_v1`` and
``impedance_v2``), :mod:`.scene` (PyBullet world, camera model), :mod:`.teacher`, :mod:`.sim`
(the driver core) and :mod:`.bench_sim`. It depends on the core's maths and the shared node
runtime (``tp_gmm_runtime``) only, not on the suite's nodes; the impedance benchmark, which
drives it with the reproducer's commands, is ``benchmarks/bench_impedance.py``. Importing this
package does not import PyBullet or rclpy.
"""
from __future__ import annotations

__version__ = '0.1.0'

from .command import (
                      IMPEDANCE_LABEL,
                      IMPEDANCE_SIZE,
                      IMPEDANCE_V2_LABEL,
                      IMPEDANCE_V2_SIZE,
                      CommandError,
                      CommandLimits,
                      ImpedanceCommand,
                      pack_impedance_command,
                      pack_impedance_command_v2,
                      parse_impedance_command,
)
from .kinematics import forward_kinematics, pin_down_rotation
from .scene import CameraModel
from .wam_model import HOME_JOINTS, JOINT_NAMES, ToolGeometry

__all__ = [
    'HOME_JOINTS',
    'IMPEDANCE_LABEL',
    'IMPEDANCE_SIZE',
    'IMPEDANCE_V2_LABEL',
    'IMPEDANCE_V2_SIZE',
    'JOINT_NAMES',
    'CameraModel',
    'CommandError',
    'CommandLimits',
    'ImpedanceCommand',
    'ToolGeometry',
    '__version__',
    'forward_kinematics',
    'pack_impedance_command',
    'pack_impedance_command_v2',
    'parse_impedance_command',
    'pin_down_rotation',
]
