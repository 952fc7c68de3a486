"""A robot's links from its URDF, placed by joint states: forward kinematics (no ROS import).

:class:`RobotModel` reads a URDF's links (their visual cylinders, spheres and boxes with
their materials) and joints (fixed, revolute, continuous, prismatic: origin ``xyz``/``rpy``
and axis), and :meth:`RobotModel.link_poses` chains the joint transforms from the root
link for joint positions given by name (missing joints at 0). The live view draws the
result (:meth:`RobotModel.primitives`); for the WAM the URDF is the one of
``wam_sim_bridge`` (:func:`find_wam_urdf`), found without importing that package (it is
no dependency of ``tp_gmm_nodes``).
"""
from __future__ import annotations

import importlib.util
import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .scene import Primitive

__all__ = ['WAM_URDF', 'Joint', 'RobotModel', 'Visual', 'find_wam_urdf', 'rpy_rotation']

WAM_URDF = 'urdf/wam7_rolling_pin.urdf'
"""The simulated WAM's URDF inside the ``wam_sim_bridge`` package (source tree or share/)."""

_JOINT_TYPES = ('fixed', 'revolute', 'continuous', 'prismatic')


def rpy_rotation(rpy: NDArray[np.float64]) -> NDArray[np.float64]:
    """URDF's fixed-axis roll, pitch, yaw: ``Rz(yaw) Ry(pitch) Rx(roll)``, (3, 3)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
        math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _numbers(text: str | None, n: int, what: str) -> NDArray[np.float64]:
    try:
        values = np.array([float(v) for v in (text or '').split()], dtype=float)
    except ValueError:
        raise ValueError(f'{what} {text!r} is not {n} numbers') from None
    if values.shape != (n,) or not np.all(np.isfinite(values)):
        raise ValueError(f'{what} {text!r} is not {n} finite numbers')
    return values


def _origin(element: ET.Element | None, what: str) -> NDArray[np.float64]:
    T = np.eye(4)
    if element is None:
        return T
    T[:3, :3] = rpy_rotation(_numbers(element.get('rpy', '0 0 0'), 3, f'{what} rpy'))
    T[:3, 3] = _numbers(element.get('xyz', '0 0 0'), 3, f'{what} xyz')
    return T


@dataclass(frozen=True)
class Visual:
    """A visual solid of a link: ``kind`` (``cylinder`` along z, ``sphere``, ``box``), its pose
    in the link (4, 4), size (3,) (diameters, or the box's edges) and colour."""

    kind: str
    origin: NDArray[np.float64]
    size: NDArray[np.float64]
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Joint:
    """A joint: ``parent`` -> ``child`` link at ``origin`` (4, 4), moving about or along
    ``axis`` (3,) for ``type`` revolute/continuous or prismatic."""

    name: str
    type: str
    parent: str
    child: str
    origin: NDArray[np.float64]
    axis: NDArray[np.float64]


def _materials(root: ET.Element) -> dict[str, tuple[float, float, float, float]]:
    out = {}
    for m in root.iter('material'):
        colour = m.find('color')
        if m.get('name') and colour is not None:
            r, g, b, a = _numbers(colour.get('rgba'), 4, f'material {m.get("name")} rgba')
            out[m.get('name', '')] = (float(r), float(g), float(b), float(a))
    return out


def _visual(v: ET.Element, link: str, materials: Mapping[str, tuple[float, ...]]
            ) -> Visual | None:
    geometry = v.find('geometry')
    if geometry is None or len(geometry) == 0:
        return None
    shape = geometry[0]
    what = f'link {link} {shape.tag}'
    if shape.tag == 'cylinder':
        d = 2 * float(_numbers(shape.get('radius'), 1, f'{what} radius')[0])
        size = np.array([d, d, float(_numbers(shape.get('length'), 1, f'{what} length')[0])])
    elif shape.tag == 'sphere':
        size = np.full(3, 2 * float(_numbers(shape.get('radius'), 1, f'{what} radius')[0]))
    elif shape.tag == 'box':
        size = _numbers(shape.get('size'), 3, f'{what} size')
    else:                # meshes: not drawn (the view has no mesh files)
        return None
    material = v.find('material')
    rgba = (0.6, 0.6, 0.6, 1.0)
    if material is not None:
        inline = material.find('color')
        if inline is not None:
            rgba = tuple(float(c) for c in _numbers(inline.get('rgba'), 4, f'{what} rgba'))
        else:
            rgba = tuple(materials.get(material.get('name', ''), rgba))
    return Visual('cylinder' if shape.tag == 'cylinder' else shape.tag,
                  _origin(v.find('origin'), f'{what} origin'), size, rgba)  # type: ignore[arg-type]


def _joint(j: ET.Element) -> Joint:
    name, kind = j.get('name', ''), j.get('type', '')
    if kind not in _JOINT_TYPES:
        raise ValueError(f'joint {name!r} has type {kind!r}; supported: {", ".join(_JOINT_TYPES)}')
    parent, child = j.find('parent'), j.find('child')
    if parent is None or child is None:
        raise ValueError(f'joint {name!r} lacks its parent or child link')
    axis_el = j.find('axis')
    axis = _numbers(axis_el.get('xyz') if axis_el is not None else '1 0 0', 3,
                    f'joint {name} axis')
    norm = float(np.linalg.norm(axis))
    if kind != 'fixed' and norm < 1e-9:
        raise ValueError(f'joint {name!r} has a zero axis')
    return Joint(name, kind, parent.get('link', ''), child.get('link', ''),
                 _origin(j.find('origin'), f'joint {name} origin'), axis / max(norm, 1e-12))


class RobotModel:
    """Links and joints of a URDF (a tree); see the module docstring.

    Raises
    ------
    ValueError
        From :meth:`from_urdf` or the constructor on a malformed URDF (the reason names the
        element), a joint type other than fixed/revolute/continuous/prismatic, or links that
        do not form one tree.
    """

    def __init__(self, links: Mapping[str, list[Visual]], joints: list[Joint]) -> None:
        children = {j.child for j in joints}
        roots = [name for name in links if name not in children]
        if len(roots) != 1:
            raise ValueError(f'the URDF links must form one tree; roots: {roots}')
        self.root = roots[0]
        self.links = dict(links)
        self.joints = self._ordered(joints)

    def _ordered(self, joints: list[Joint]) -> list[Joint]:
        """The joints parents first (so one pass places every link)."""
        known, ordered, left = {self.root}, [], list(joints)
        while left:
            ready = [j for j in left if j.parent in known]
            if not ready:
                raise ValueError(f'joints {[j.name for j in left]} hang off no known link')
            for j in ready:
                ordered.append(j)
                known.add(j.child)
                left.remove(j)
        return ordered

    @classmethod
    def from_urdf(cls, text: str) -> RobotModel:
        """The model of a URDF document's text."""
        try:
            root = ET.fromstring(text)
        except ET.ParseError as exc:
            raise ValueError(f'the URDF is not well-formed XML ({exc})') from None
        if root.tag != 'robot':
            raise ValueError(f'the URDF root element is <{root.tag}>, not <robot>')
        materials = _materials(root)
        links = {}
        for link in root.findall('link'):
            name = link.get('name', '')
            visuals = [_visual(v, name, materials) for v in link.findall('visual')]
            links[name] = [v for v in visuals if v is not None]
        return cls(links, [_joint(j) for j in root.findall('joint')])

    @property
    def movable(self) -> list[str]:
        """Names of the joints that joint states move."""
        return [j.name for j in self.joints if j.type != 'fixed']

    def link_poses(self, positions: Mapping[str, float]) -> dict[str, NDArray[np.float64]]:
        """Pose (4, 4) of every link in the root link's frame for joint ``positions`` (rad or
        m, by joint name; a joint not given stands at 0)."""
        poses = {self.root: np.eye(4)}
        for j in self.joints:
            T = poses[j.parent] @ j.origin
            q = float(positions.get(j.name, 0.0))
            if j.type in ('revolute', 'continuous'):
                M = np.eye(4)
                M[:3, :3] = _axis_angle(j.axis, q)
                T = T @ M
            elif j.type == 'prismatic':
                M = np.eye(4)
                M[:3, 3] = j.axis * q
                T = T @ M
            poses[j.child] = T
        return poses

    def primitives(self, positions: Mapping[str, float]) -> list[Primitive]:
        """Every visual solid placed in the root link's frame (boxes drawn as spheres of
        their edges would mislead: they are skipped; the WAM has none)."""
        poses = self.link_poses(positions)
        out = []
        for name, visuals in self.links.items():
            for v in visuals:
                if v.kind in ('cylinder', 'sphere'):
                    out.append(Primitive(v.kind, poses[name] @ v.origin, v.size, v.rgba))
        return out


def _axis_angle(axis: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    """Rodrigues' rotation about the unit ``axis`` by ``angle`` rad, (3, 3)."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def find_wam_urdf() -> Path | None:
    """The WAM URDF of ``wam_sim_bridge``: its colcon share folder, else its source tree next
    to the installed module (an editable install); None when the package is not there."""
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory('wam_sim_bridge')) / WAM_URDF
        if share.is_file():
            return share
    except Exception:       # not installed with colcon, or no ament index: try the source tree
        pass
    spec = importlib.util.find_spec('wam_sim_bridge')
    if spec is None or spec.origin is None:
        return None
    source = Path(spec.origin).resolve().parent.parent / WAM_URDF
    return source if source.is_file() else None
