"""The place task's bodies in the WAM simulator: fixture, object, target, and the grasp.

The three-frame approach-and-place task (:mod:`tp_gmm_core.tasks.approach_place`) as
PyBullet bodies next to the WAM (scene ``place`` of the ``wam_sim`` node):

* the **object**, a box (``object_length`` along its x axis, ``object_width``, ``object_height``,
  ``object_mass``), its frame at its centre: the grasp point, ``object_height / 2`` above its
  bottom (the task's ``TablePose.height`` of the object);
* the **fixture**, two low static rails either side of the object's y sides, with the object
  standing between them on the worktop; its frame (the task's object frame, published as a
  tracker of the fixture would) is where the object's centre is when it sits in it;
* the **target**, a static block whose top (``target_height`` above the worktop) the object is
  placed on; its frame is the centre of that top (the task's target frame).

The gripper is virtual: the rolling pin stays on the flange, shown, but in this scene it
collides with nothing (a gripper's open fingers would pass either side of the object). The
object is **grasped** by a fixed constraint between the tool link and the object when the
tool point comes within ``grasp_distance`` of the object's centre moving slower than
``grasp_speed``: as a parallel gripper closing on a box (``centring``, the default), the
object is centred between the fingers (which close along the tool's y axis) and turned
upright to them (its x axis along the tool's, or against it: a box turned by pi is the same
box), its offset along the fingers (tool x) and in height kept; without ``centring`` the
constraint keeps their relative pose of that moment. It is **released** (the constraint
removed) when the held object's lowest corner comes within ``release_gap`` of the target's
top with its centre over the target (the place phase: the object set down). After a release
the gripper grasps again only once the tool point has been ``rearm_distance`` away from the
object. Moving the fixture puts the object back into it unless the gripper holds it (this
is how an operator resets the object between demonstrations); moving the target leaves the
object where it is.

Plain PyBullet over a :class:`~.scene.WamScene`; no ROS. Not thread-safe (the simulator's
lock serialises the calls).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.tasks.approach_place import PlaceSituation, TablePose

from ._checks import CheckedNumbers
from .scene import WamScene

__all__ = ['FIXTURE_COLOR', 'OBJECT_COLOR', 'PLACE_HOME', 'TARGET_COLOR', 'PlaceConfig',
           'PlaceGeometry', 'PlaceScene']

PLACE_HOME = (0.0, 0.3471, 0.0, 2.3272, 0.0, 0.8164, 0.0)
"""Home configuration of the place scene (rad): the task's start pose
(:data:`~tp_gmm_core.tasks.approach_place.PLACE_START`, the gripper down tilted by
``START_TILT`` about the base y axis), found by inverse kinematics from
:data:`~wam_sim_bridge.wam_model.HOME_JOINTS` (the tests check it)."""
OBJECT_COLOR = (230, 120, 30)
"""Object colour, RGB (orange)."""
TARGET_COLOR = (110, 170, 225)
"""Target colour, RGB (light blue)."""
FIXTURE_COLOR = (90, 90, 95)
"""Fixture colour, RGB (dark grey)."""


@dataclass(frozen=True)
class PlaceGeometry(CheckedNumbers, what='place '):
    """Sizes (m), mass (kg) and the gripper's thresholds of the place scene (module doc)."""

    object_length: float = 0.06
    object_width: float = 0.04
    object_height: float = 0.06
    object_mass: float = 0.1
    target_length: float = 0.14
    target_width: float = 0.10
    target_height: float = 0.03
    rail_height: float = 0.015
    rail_width: float = 0.01
    rail_clearance: float = 0.01
    friction: float = 0.6
    grasp_distance: float = 0.01
    grasp_speed: float = 0.02
    release_gap: float = 0.003
    rearm_distance: float = 0.05
    max_grip_force: float = 200.0
    centring: bool = True

    @property
    def grasp_height(self) -> float:
        """Height of the object's centre (the grasp point) above its bottom (m)."""
        return 0.5 * self.object_height

    def fixture_pose(self, x: float, y: float, yaw: float) -> TablePose:
        """The fixture's frame at ``(x, y)``, ``yaw``: the object's centre when it sits in it."""
        return TablePose(float(x), float(y), float(yaw), height=self.grasp_height)

    def target_pose(self, x: float, y: float, yaw: float) -> TablePose:
        """The target's frame at ``(x, y)``, ``yaw``: the centre of its top."""
        return TablePose(float(x), float(y), float(yaw), height=self.target_height)


@dataclass(frozen=True)
class PlaceConfig:
    """The place scene at start-up: its geometry and where fixture and target stand (each
    ``(x, y, yaw)`` in ``wam_base``, m and rad)."""

    geometry: PlaceGeometry = field(default_factory=PlaceGeometry)
    fixture: tuple[float, float, float] = (0.50, 0.25, 0.0)
    target: tuple[float, float, float] = (0.50, -0.25, 0.0)

    def __post_init__(self) -> None:
        for name in ('fixture', 'target'):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f'{name} must be 3 finite numbers (x, y, yaw), got '
                                 f'{getattr(self, name)!r}')
            object.__setattr__(self, name, tuple(v.tolist()))


def _yaw_quaternion(yaw: float) -> list[float]:
    return [0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))]


def _rgba(color: tuple[int, int, int]) -> list[float]:
    return [*np.divide(color, 255.0).tolist(), 1.0]


class PlaceScene:
    """Fixture, object and target in ``scene``'s PyBullet client, and the grasp (module doc).

    Parameters
    ----------
    scene : WamScene
        The robot's world; its dough should be removed (``scene.remove_dough()``).
    config : PlaceConfig
    """

    def __init__(self, scene: WamScene, config: PlaceConfig | None = None) -> None:
        config = PlaceConfig() if config is None else config
        self._pb, self._c = scene._pb, scene.client
        self.robot, self.tool_link = scene.robot, scene.TOOL_LINK
        self.geometry = g = config.geometry
        self.object = self._box([g.object_length, g.object_width, g.object_height],
                                OBJECT_COLOR, g.object_mass)
        self.target_body = self._box([g.target_length, g.target_width, g.target_height],
                                     TARGET_COLOR, 0.0)
        self.fixture_body = self._rails()
        # The virtual gripper: the pin passes through everything of this scene.
        for body in (scene.worktop, self.object, self.target_body, self.fixture_body):
            self._pb.setCollisionFilterPair(self.robot, body, self.tool_link, -1, 0,
                                            physicsClientId=self._c)
        self._constraint: int | None = None
        self._armed = True
        self.fixture = g.fixture_pose(*config.fixture)
        self.target = g.target_pose(*config.target)
        self.set_target(self.target)
        self.set_fixture(self.fixture)

    # --- bodies --------------------------------------------------------------------------
    def _box(self, size: list[float], color: tuple[int, int, int], mass: float) -> int:
        pb, c = self._pb, self._c
        half = [0.5 * s for s in size]
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=_rgba(color),
                                   physicsClientId=c)
        body = pb.createMultiBody(mass, col, vis, physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=self.geometry.friction, physicsClientId=c)
        return body

    def _rails(self) -> int:
        """Two rails along the object's x axis, either side of it (one static body)."""
        pb, c, g = self._pb, self._c, self.geometry
        half = [0.5 * (g.object_length + 0.02), 0.5 * g.rail_width, 0.5 * g.rail_height]
        offset = 0.5 * g.object_width + g.rail_clearance + 0.5 * g.rail_width
        # The body's frame is the object's centre in the fixture: rails on the worktop.
        z = 0.5 * g.rail_height - g.grasp_height
        positions = [[0.0, offset, z], [0.0, -offset, z]]
        col = pb.createCollisionShapeArray([pb.GEOM_BOX] * 2, halfExtents=[half] * 2,
                                           collisionFramePositions=positions,
                                           physicsClientId=c)
        vis = pb.createVisualShapeArray([pb.GEOM_BOX] * 2, halfExtents=[half] * 2,
                                        visualFramePositions=positions,
                                        rgbaColors=[_rgba(FIXTURE_COLOR)] * 2,
                                        physicsClientId=c)
        return pb.createMultiBody(0.0, col, vis, physicsClientId=c)

    def _put(self, body: int, position: ArrayLike, yaw: float) -> None:
        pb = self._pb
        pb.resetBasePositionAndOrientation(body, [float(v) for v in position],
                                           _yaw_quaternion(yaw), physicsClientId=self._c)
        pb.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self._c)

    def set_fixture(self, pose: TablePose) -> None:
        """Move the fixture to ``pose`` (its height is the geometry's); the object goes back into
        it unless the gripper holds it."""
        self.fixture = self.geometry.fixture_pose(pose.x, pose.y, pose.yaw)
        self._put(self.fixture_body, self.fixture.position, self.fixture.yaw)
        if self._constraint is None:
            self._put(self.object, self.fixture.position, self.fixture.yaw)
            self._armed = True

    def set_target(self, pose: TablePose) -> None:
        """Move the target to ``pose`` (its height is the geometry's)."""
        self.target = self.geometry.target_pose(pose.x, pose.y, pose.yaw)
        centre = self.target.position - [0.0, 0.0, 0.5 * self.geometry.target_height]
        self._put(self.target_body, centre, self.target.yaw)

    @property
    def situation(self) -> PlaceSituation:
        """The task's situation now: the object's frame is the fixture's."""
        return PlaceSituation(self.fixture, self.target)

    def object_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The object's centre (3,) and orientation ``(x, y, z, w)`` (4,) in ``wam_base``."""
        p, q = self._pb.getBasePositionAndOrientation(self.object, physicsClientId=self._c)
        return np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)

    # --- the gripper -----------------------------------------------------------------------
    @property
    def holding(self) -> bool:
        """Whether the gripper holds the object."""
        return self._constraint is not None

    @property
    def payload(self) -> float:
        """The mass the tool carries (kg): the object's while it is held."""
        return self.geometry.object_mass if self.holding else 0.0

    def update(self, tool_position: ArrayLike, tool_velocity: ArrayLike) -> list[str]:
        """Grasp or release after a step, from the measured tool point (3,) and its velocity
        (3,) (``wam_base``); returns what happened, a line each (module doc)."""
        g = self.geometry
        tool = np.asarray(tool_position, dtype=np.float64)
        centre, _ = self.object_pose()
        distance = float(np.linalg.norm(tool - centre))
        if self._constraint is not None:
            gap, over = self._gap_over_target()
            if over and gap < g.release_gap:
                self.release()
                return [f'released the object on the target ({1e3 * gap:.1f} mm above its '
                        'top)']
            return []
        if not self._armed:
            self._armed = distance > g.rearm_distance
            return []
        speed = float(np.linalg.norm(np.asarray(tool_velocity, dtype=np.float64)))
        if distance < g.grasp_distance and speed < g.grasp_speed:
            shift, turn = self._grasp()
            return [f'grasped the object, the tool point {1e3 * distance:.1f} mm from its centre'
                    + (f' (centred by {1e3 * shift:.1f} mm, turned by {np.degrees(turn):.1f} '
                       'deg)' if g.centring else '')]
        return []

    def _grasp(self) -> tuple[float, float]:
        """A fixed constraint between the tool link and the object, the object centred between
        the fingers and turned to them (module doc); the shift (m) and turn (rad) that took."""
        pb, c = self._pb, self._c
        link = pb.getLinkState(self.robot, self.tool_link, computeForwardKinematics=1,
                               physicsClientId=c)
        obj_pos, obj_orn = pb.getBasePositionAndOrientation(self.object, physicsClientId=c)
        inv_pos, inv_orn = pb.invertTransform(link[4], link[5])        # the tool point's frame
        rel_pos, rel_orn = pb.multiplyTransforms(inv_pos, inv_orn, obj_pos, obj_orn)
        held_pos, held_orn = np.array(rel_pos), np.array(rel_orn)
        if self.geometry.centring:
            held_pos[1] = 0.0
            # Upright between the fingers: the tool turned by pi about its x axis, or also by
            # pi about its z axis, whichever is closer (a box is the same box turned by pi).
            upright = [np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0, 0.0])]
            held_orn = max(upright, key=lambda q: abs(float(q @ np.array(rel_orn))))
        # A constraint's parent frame is the link's centre of mass.
        com_inv = pb.invertTransform(link[0], link[1])
        in_com = pb.multiplyTransforms(*com_inv, *pb.multiplyTransforms(
            link[4], link[5], held_pos.tolist(), held_orn.tolist()))
        self._constraint = pb.createConstraint(
            self.robot, self.tool_link, self.object, -1, pb.JOINT_FIXED, [0.0, 0.0, 0.0],
            in_com[0], [0.0, 0.0, 0.0], parentFrameOrientation=in_com[1],
            childFrameOrientation=[0.0, 0.0, 0.0, 1.0], physicsClientId=c)
        pb.changeConstraint(self._constraint, maxForce=self.geometry.max_grip_force,
                            physicsClientId=c)
        turn = 2.0 * np.arccos(min(1.0, abs(float(held_orn @ np.array(rel_orn)))))
        return float(abs(rel_pos[1] - held_pos[1])), float(turn)

    def release(self) -> None:
        """Open the gripper (the object falls or rests where it is); idempotent."""
        if self._constraint is not None:
            self._pb.removeConstraint(self._constraint, physicsClientId=self._c)
            self._constraint = None
            self._armed = False

    def _gap_over_target(self) -> tuple[float, bool]:
        """Height of the object's lowest corner above the target's top (m), and whether the
        object's centre is over the target."""
        g = self.geometry
        centre, q = self.object_pose()
        R = np.reshape(self._pb.getMatrixFromQuaternion(q.tolist()), (3, 3))
        half = 0.5 * np.array([g.object_length, g.object_width, g.object_height])
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        lowest = float(np.min((signs * half) @ R[2]) + centre[2])
        local = self.target.rotation.T @ (centre - self.target.position)
        over = abs(local[0]) <= 0.5 * g.target_length and abs(local[1]) <= 0.5 * g.target_width
        return lowest - self.target.position[2], bool(over)

    def reset(self) -> None:
        """Gripper open, the object back in the fixture."""
        self.release()
        self.set_fixture(self.fixture)

    def describe(self) -> str:
        """One phrase: where fixture and target are."""
        f, t = self.fixture, self.target
        return (f'fixture at ({f.x:.3f}, {f.y:.3f}) yaw {f.yaw:.3f}, target at ({t.x:.3f}, '
                f'{t.y:.3f}) yaw {t.yaw:.3f}')

    def __repr__(self) -> str:
        return f'PlaceScene({self.describe()}, holding={self.holding})'
