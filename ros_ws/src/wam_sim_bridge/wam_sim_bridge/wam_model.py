"""The Barrett WAM 7-DOF with a rolling pin: kinematic and inertial data, URDF generation.

Kinematics follow Barrett's published standard Denavit-Hartenberg table of the 7-DOF WAM
(upper arm 0.55 m, forearm 0.3 m, elbow offsets 0.045 m, wrist-to-flange 0.06 m); masses,
centres of mass and inertias are those of Barrett's *WAM Inertial Specifications* (AC-02),
given for link ``i`` in DH frame ``i``. The robot stands on the worktop: ``wam_base`` is the
worktop plane ``z = 0`` below the shoulder, whose centre (the intersection of the J1 and J2
axes, the DH frame 0) is :data:`SHOULDER_HEIGHT` above it.

URDF layout: the frame of link ``i`` is DH frame ``i-1`` turned by ``q_i`` about its z axis,
so joint ``i`` turns about ``z`` and carries the constant part ``Tz(d) Tx(a) Rx(alpha)`` of DH
row ``i-1`` as its origin. The tool link ``wam_tool`` is the rolling pin; its frame is the
**tool point** (centre of the pin's axis), ``z`` along the flange axis (pointing away from
the wrist, so *down* when the pin is horizontal), ``y`` along the pin's axis, and ``x``
(the rolling direction) turned by 180 degrees about ``z`` from the flange's x axis, so that
the tool's x axis points forward (yaw 0) in the home configuration.

A static URDF generated with the default tool lives in ``urdf/wam7_rolling_pin.urdf``
(``python -m wam_sim_bridge.wam_model --write``); :func:`urdf_path` finds it in a source
tree or a colcon install, and :func:`write_urdf` makes a variant for other tool sizes.
"""
from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ._checks import CheckedNumbers

__all__ = [
    'DH_A',
    'DH_ALPHA',
    'DH_D',
    'EFFORT_LIMITS',
    'HOME_JOINTS',
    'JOINT_FRICTION',
    'JOINT_LOWER',
    'JOINT_NAMES',
    'JOINT_UPPER',
    'LINK_COMS',
    'LINK_INERTIAS',
    'LINK_MASSES',
    'N_JOINTS',
    'SHOULDER_HEIGHT',
    'STATIC_URDF_NAME',
    'ToolGeometry',
    'package_file',
    'urdf_path',
    'wam_urdf',
    'write_urdf',
]

N_JOINTS = 7
JOINT_NAMES = tuple(f'wam_j{i}' for i in range(1, N_JOINTS + 1))
"""Joint names of ``/wam/joint_states`` (and of the URDF)."""

SHOULDER_HEIGHT = 0.346
"""Height of the shoulder centre (DH frame 0) above the worktop / ``wam_base`` (m)."""

_PI2 = np.pi / 2
DH_A = np.array([0.0, 0.0, 0.045, -0.045, 0.0, 0.0, 0.0])
"""Standard DH link lengths ``a_i`` (m)."""
DH_ALPHA = np.array([-_PI2, _PI2, -_PI2, _PI2, -_PI2, _PI2, 0.0])
"""Standard DH link twists ``alpha_i`` (rad)."""
DH_D = np.array([0.0, 0.0, 0.55, 0.0, 0.30, 0.0, 0.06])
"""Standard DH link offsets ``d_i`` (m): upper arm 0.55, forearm 0.3, wrist to flange 0.06."""

JOINT_LOWER = np.array([-2.6, -2.0, -2.8, -0.9, -4.76, -1.6, -3.0])
"""Joint lower limits (rad), Barrett's 7-DOF ranges."""
JOINT_UPPER = np.array([2.6, 2.0, 2.8, 3.1, 1.24, 1.6, 3.0])
"""Joint upper limits (rad)."""
EFFORT_LIMITS = np.array([60.0, 60.0, 45.0, 30.0, 10.0, 10.0, 3.0])
"""Torque saturation of the simulated motors (N m), of the order of the WAM's peak torques."""
JOINT_FRICTION = np.array([0.5, 0.5, 0.3, 0.3, 0.05, 0.05, 0.02])
"""Viscous joint friction of the simulated plant (N m s/rad): the cable drives' back-drive
friction a teacher feels; the controller does not know it."""

HOME_JOINTS = np.array([0.0, 0.4161, 0.0, 2.4075, 0.0, 0.3180, 0.0])
"""Home configuration (rad): elbow up, pin horizontal and pointing down, tool point near
``tp_gmm_core.tasks.DEFAULT_START`` = (0.40, 0, 0.40)."""

# Barrett WAM Inertial Specifications (AC-02), 7-DOF arm without hand: mass (kg), centre of
# mass (m) and inertia at the centre of mass (kg m^2) of link i in DH frame i. The booklet
# lists products of inertia as +int(x y dm) (its values at the frame origin follow from those
# at the centre of mass by P_O = P_C + m c_a c_b); URDF wants tensor entries -int(x y dm).
LINK_MASSES = np.array([10.76768767, 3.87493756, 1.80228141, 2.40016804, 0.12376019, 0.41797364,
                        0.06864753])
LINK_COMS = np.array([
    [-0.00443422, 0.12189039, -0.00066489],
    [-0.00236983, 0.03105614, 0.01542114],
    [-0.03825858, 0.20750770, 0.00003309],
    [0.00498512, -0.00022942, 0.13271662],
    [0.00008921, 0.00511217, 0.00435824],
    [0.00012262, -0.01703194, 0.02468336],
    [-0.00007974, 0.00016313, -0.00323552],
])
_PRODUCTS = np.array([  # Ixx, Pxy, Pxz, Iyy, Pyz, Izz at the centre of mass, booklet convention
    [0.13488033, -0.00213041, -0.00012485, 0.11328369, 0.00068555, 0.09046330],
    [0.02140958, 0.00027172, 0.00002461, 0.01377875, -0.00181920, 0.01558906],
    [0.05911077, -0.00249612, 0.00000738, 0.00324550, -0.00001767, 0.05927043],
    [0.01491672, 0.00001741, -0.00150604, 0.01482922, -0.00002109, 0.00294463],
    [0.00005029, 0.00000020, -0.00000005, 0.00007582, -0.00000359, 0.00006270],
    [0.00055516, 0.00000235, -0.00000328, 0.00024367, -0.00004590, 0.00045358],
    [0.00003773, -0.00000019, 0.00000000, 0.00003806, 0.00000000, 0.00007408],
])
LINK_INERTIAS = np.array([[[r[0], -r[1], -r[2]], [-r[1], r[3], -r[4]], [-r[2], -r[4],
                                                                        r[5]]] for r in _PRODUCTS])
"""Inertia tensors at the centre of mass, in DH frame i, shape (7, 3, 3) (kg m^2)."""

STATIC_URDF_NAME = 'wam7_rolling_pin.urdf'

_GREY = (0.62, 0.63, 0.66, 1.0)
_BLACK = (0.13, 0.13, 0.14, 1.0)
_PIN = (150 / 255, 60 / 255, 40 / 255, 1.0)


@dataclass(frozen=True)
class ToolGeometry(CheckedNumbers, what='tool '):
    """The rolling pin on the flange.

    Parameters
    ----------
    pin_radius : float
        Radius of the pin's body (m); the tool point rolls this high above a surface.
    pin_length : float
        Length of the pin's body along its axis (m), handles not included.
    handle_length : float
        Length of each handle (m).
    offset : float
        Distance from the flange to the pin's axis along the flange axis (m).
    mass : float
        Mass of pin, handles and stem (kg).
    """

    pin_radius: float = 0.03
    pin_length: float = 0.30
    handle_length: float = 0.07
    offset: float = 0.10
    mass: float = 0.70

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.offset <= self.pin_radius:
            raise ValueError(f'tool offset ({self.offset} m) must exceed the pin radius '
                             f'({self.pin_radius} m): the pin would cut the flange')

    @property
    def wrist_height(self) -> float:
        """Distance from the tool point up to the wrist centre when the pin is horizontal (m)."""
        return float(DH_D[6] + self.offset)

    def inertia(self) -> NDArray[np.float64]:
        """Inertia at the tool point (solid cylinder along y), shape (3, 3)."""
        r, length, m = self.pin_radius, self.pin_length + 2 * self.handle_length, self.mass
        i_axial = 0.5 * m * r * r
        i_trans = m * (3 * r * r + length * length) / 12.0
        return np.diag([i_trans, i_axial, i_trans])


def _f(values: Sequence[float]) -> str:
    return ' '.join(f'{float(v):.10g}' if abs(float(v)) > 1e-12 else '0' for v in values)


def _rgba(c: Sequence[float]) -> str:
    return ' '.join(f'{v:.4g}' for v in c)


def _cylinder(xyz: Sequence[float], rpy: Sequence[float], radius: float, length: float,
              material: str, collide: bool) -> str:
    geom = f'<geometry><cylinder radius="{radius:.6g}" length="{length:.6g}"/></geometry>'
    origin = f'<origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>'
    out = f'    <visual>{origin}{geom}<material name="{material}"/></visual>\n'
    if collide:
        out += f'    <collision>{origin}{geom}</collision>\n'
    return out


def _sphere(xyz: Sequence[float], radius: float, material: str, collide: bool) -> str:
    geom = f'<geometry><sphere radius="{radius:.6g}"/></geometry>'
    origin = f'<origin xyz="{_f(xyz)}" rpy="0 0 0"/>'
    out = f'    <visual>{origin}{geom}<material name="{material}"/></visual>\n'
    if collide:
        out += f'    <collision>{origin}{geom}</collision>\n'
    return out


def _inertial(xyz: Sequence[float], rpy: Sequence[float], mass: float,
              inertia: NDArray[np.float64]) -> str:
    i = inertia
    return (f'    <inertial><origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/><mass value="{mass:.8g}"/>'
            f'<inertia ixx="{i[0, 0]:.8g}" ixy="{i[0, 1]:.8g}" ixz="{i[0, 2]:.8g}" '
            f'iyy="{i[1, 1]:.8g}" iyz="{i[1, 2]:.8g}" izz="{i[2, 2]:.8g}"/></inertial>\n')


def _rx(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


# Visuals per link, in the URDF link frame (DH frame i-1 turned by q_i): shape, xyz, rpy,
# radius, length, material, collide. Coarse cylinders and spheres following the arm's hull.
_LINK_SHAPES: dict[int, list[tuple]] = {
    1: [('cyl', (0, 0, -0.02), (0, 0, 0), 0.10, 0.22, 'wam_black', False)],
    2: [('cyl', (0, 0, 0), (0, 0, 0), 0.075, 0.17, 'wam_grey', False)],
    3: [('cyl', (0, 0, 0.30), (0, 0, 0), 0.048, 0.42, 'wam_grey', True),
        ('sph', (0.045, 0, 0.55), 0.055, 'wam_black', True)],
    4: [('cyl', (-0.045, -0.15, 0), (_PI2, 0, 0), 0.040, 0.24, 'wam_grey', True)],
    5: [('sph', (0, 0, 0.30), 0.045, 'wam_black', True)],
    6: [('cyl', (0, 0, 0), (0, 0, 0), 0.035, 0.07, 'wam_black', True)],
    7: [('cyl', (0, 0, 0.04), (0, 0, 0), 0.038, 0.04, 'wam_grey', True)],
}


def wam_urdf(tool: ToolGeometry | None = None) -> str:
    """URDF text of the WAM on its worktop with a rolling pin (``wam_base`` ... ``wam_tool``).

    Parameters
    ----------
    tool : ToolGeometry, optional
        The pin (default :class:`ToolGeometry()`).

    Returns
    -------
    str
    """
    tool = ToolGeometry() if tool is None else tool
    out = ['<?xml version="1.0"?>\n',
           '<!-- Barrett WAM 7-DOF (standard DH table, Barrett inertial specifications AC-02) '
           'with a rolling pin.\n',
           '     Generated by wam_sim_bridge.wam_model (python -m wam_sim_bridge.wam_model, '
           'option write);\n',
           '     do not edit by hand. -->\n',
           '<robot name="wam7_rolling_pin">\n',
           f'  <material name="wam_grey"><color rgba="{_rgba(_GREY)}"/></material>\n',
           f'  <material name="wam_black"><color rgba="{_rgba(_BLACK)}"/></material>\n',
           f'  <material name="rolling_pin"><color rgba="{_rgba(_PIN)}"/></material>\n']
    # Base: pedestal from the worktop up to the shoulder housing (fixed, its mass is inert).
    out.append('  <link name="wam_base">\n')
    out.append(_inertial((0, 0, 0.15), (0, 0, 0), 9.97059584, np.diag([0.11, 0.11, 0.09])))
    out.append(_cylinder((0, 0, 0.12), (0, 0, 0), 0.11, 0.24, 'wam_black', False))
    out.append('  </link>\n')
    for i in range(1, N_JOINTS + 1):
        k = i - 1
        # constant part of DH row i (in link i's URDF frame): Tz(d) Tx(a) Rx(alpha)
        fixed_xyz = np.array([DH_A[k], 0.0, DH_D[k]])
        com = fixed_xyz + _rx(DH_ALPHA[k]) @ LINK_COMS[k]
        out.append(f'  <link name="wam_link{i}">\n')
        out.append(_inertial(com, (DH_ALPHA[k], 0, 0), LINK_MASSES[k], LINK_INERTIAS[k]))
        for shape in _LINK_SHAPES[i]:
            if shape[0] == 'cyl':
                out.append(_cylinder(*shape[1:]))
            else:
                out.append(_sphere(*shape[1:]))
        out.append('  </link>\n')
        if i == 1:
            parent, origin_xyz, origin_rpy = 'wam_base', (0, 0, SHOULDER_HEIGHT), (0, 0, 0)
        else:
            parent = f'wam_link{i - 1}'
            origin_xyz, origin_rpy = (DH_A[k - 1], 0, DH_D[k - 1]), (DH_ALPHA[k - 1], 0, 0)
        out.append(f'  <joint name="{JOINT_NAMES[k]}" type="revolute">\n'
                   f'    <parent link="{parent}"/><child link="wam_link{i}"/>\n'
                   f'    <origin xyz="{_f(origin_xyz)}" rpy="{_f(origin_rpy)}"/>'
                   '<axis xyz="0 0 1"/>\n'
                   f'    <limit lower="{JOINT_LOWER[k]:.6g}" upper="{JOINT_UPPER[k]:.6g}" '
                   f'effort="{EFFORT_LIMITS[k]:.6g}" velocity="2.5"/>\n'
                   f'    <dynamics damping="0" friction="0"/>\n'
                   f'  </joint>\n')
    # Tool: the rolling pin; its link frame is the tool point.
    r, off = tool.pin_radius, tool.offset
    stem_len = off - r
    out.append('  <link name="wam_tool">\n')
    out.append(_inertial((0, 0, 0), (0, 0, 0), tool.mass, tool.inertia()))
    out.append(_cylinder((0, 0, -(r + stem_len / 2)), (0, 0, 0), 0.012, stem_len, 'rolling_pin',
                         False))
    out.append(_cylinder((0, 0, 0), (_PI2, 0, 0), r, tool.pin_length, 'rolling_pin', True))
    for side in (-1, 1):
        y = side * (tool.pin_length + tool.handle_length) / 2
        out.append(_cylinder((0, y, 0), (_PI2, 0, 0), 0.4 * r, tool.handle_length, 'rolling_pin',
                             False))
    out.append('  </link>\n')
    out.append('  <joint name="wam_tool_joint" type="fixed">\n'
               '    <parent link="wam_link7"/><child link="wam_tool"/>\n'
               f'    <origin xyz="0 0 {DH_D[6] + off:.8g}" rpy="0 0 {np.pi:.17g}"/>\n'
               '  </joint>\n')
    out.append('</robot>\n')
    return ''.join(out)


def _package_dirs() -> list[Path]:
    """Candidate folders holding the package's ``urdf/``: source tree, then colcon share/."""
    here = Path(__file__).resolve().parent
    dirs = [here.parent]  # ros_ws/src/wam_sim_bridge in a source tree / editable install
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory('wam_sim_bridge')))
    except Exception:
        pass
    # colcon install: <prefix>/lib/pythonX.Y/site-packages/wam_sim_bridge ->
    # <prefix>/share/wam_sim_bridge
    for parent in here.parents:
        cand = parent / 'share' / 'wam_sim_bridge'
        if cand.is_dir():
            dirs.append(cand)
            break
    return dirs


def package_file(relative: str) -> Path | None:
    """A data file of the package (e.g. ``'config/wam_sim.yaml'``) in the source tree or in
    ``share/wam_sim_bridge``; None if it is in neither."""
    for d in _package_dirs():
        cand = d / relative
        if cand.is_file():
            return cand
    return None


def urdf_path(tool: ToolGeometry | None = None) -> Path:
    """Path of a URDF for ``tool``: the static file for the default tool, else a generated one.

    The static file is looked up in the source tree and in ``share/wam_sim_bridge/urdf``; if it
    is missing, or the tool differs from the default, the URDF is generated into a temporary
    folder (same content as :func:`wam_urdf`).
    """
    tool = ToolGeometry() if tool is None else tool
    if tool == ToolGeometry():
        static = package_file(f'urdf/{STATIC_URDF_NAME}')
        if static is not None:
            return static
    folder = (
        Path(tempfile.gettempdir())
        / f'wam_sim_bridge_{os.getuid() if hasattr(os, "getuid") else 0}'
    )
    return write_urdf(folder / f'wam7_pin_{abs(hash(tool)):x}.urdf', tool)


def write_urdf(path: str | os.PathLike[str], tool: ToolGeometry | None = None) -> Path:
    """Write :func:`wam_urdf` to ``path`` atomically (creating folders); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = wam_urdf(tool)
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m wam_sim_bridge.wam_model [--write [PATH]]``: print or write the URDF."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--write', nargs='?', const='', default=None,
                        help=f'write the URDF (default: urdf/{STATIC_URDF_NAME} of '
                             'the source tree)')
    args = parser.parse_args(argv)
    if args.write is None:
        print(wam_urdf(), end='')
        return
    target = (
        Path(args.write)
        if args.write
        else Path(__file__).resolve().parent.parent / 'urdf' / STATIC_URDF_NAME
    )
    print(write_urdf(target))


if __name__ == '__main__':
    main()
