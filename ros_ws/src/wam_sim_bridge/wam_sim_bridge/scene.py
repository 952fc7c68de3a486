"""The PyBullet world: worktop, WAM with its rolling pin, the dough, and the camera.

``wam_base`` is PyBullet's world frame; the worktop is the plane ``z = 0``. The dough is an
elliptical slab (a convex mesh) lying on it, whose dough frame (``tp_gmm_core.tasks.Dough``)
is the centre of its top surface with x along the minor axis. The camera is a pinhole
rendered with PyBullet's tiny renderer (CPU, works headless); :class:`CameraModel` holds
its pose and intrinsics so a detector can project and back-project consistently.

Rendering cost of the tiny renderer grows with the number of covered pixels (a worktop
filling the whole image costs ~40 ms per 640x480 frame here), so in DIRECT mode the worktop
is collision-only and the image's background (depth = far plane) is filled with the worktop
colour; the image is the same as rendering a flat, evenly lit worktop.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.frames import rotation_to_quaternion
from tp_gmm_core.tasks import Dough

from .wam_model import HOME_JOINTS, JOINT_FRICTION, N_JOINTS, ToolGeometry, urdf_path

__all__ = [
    'DOUGH_COLOR',
    'GRAVITY',
    'PIN_COLOR',
    'WORKTOP_COLOR',
    'CameraModel',
    'RobotState',
    'WamScene',
    'dough_mesh',
]

DOUGH_COLOR = (235, 200, 140)
"""Default dough colour, RGB (docs/interfaces.md)."""
WORKTOP_COLOR = (60, 80, 100)
"""Worktop colour, RGB."""
PIN_COLOR = (150, 60, 40)
"""Rolling pin colour, RGB."""
GRAVITY = 9.81
"""Gravity's acceleration in the scene (m/s^2), along -z."""

_LIGHT = dict(lightDirection=[0.0, 0.0, 1.0], lightColor=[1.0, 1.0, 1.0], lightDistance=2.0,
              lightAmbientCoeff=0.6, lightDiffuseCoeff=0.4, lightSpecularCoeff=0.0, shadow=0)
# Light straight above, ambient + diffuse = 1: a surface facing up shows its nominal colour.


def _vec3(v: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f'{name} must be 3 finite numbers, got {v!r}')
    return a


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera looking at the worktop, as rendered by PyBullet's tiny renderer.

    Parameters
    ----------
    width, height : int
        Image size (pixels).
    fov_y : float
        Vertical field of view (degrees); pixels are square.
    eye, target : sequence of 3 floats
        Optical centre and a point on the optical axis, ``wam_base`` (m).
    up : sequence of 3 floats
        Direction that appears at the top of the image (must not be parallel to the axis).
    near, far : float
        Clipping planes (m).
    """

    width: int = 640
    height: int = 480
    fov_y: float = 45.0
    eye: tuple[float, float, float] = (0.62, 0.0, 1.15)
    target: tuple[float, float, float] = (0.62, 0.0, 0.0)
    up: tuple[float, float, float] = (1.0, 0.0, 0.0)
    near: float = 0.05
    far: float = 4.0

    def __post_init__(self) -> None:
        for name in ('width', 'height'):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or not (8 <= v <= 4096):
                raise ValueError(f'camera {name} must be an integer in [8, 4096], got {v!r}')
            object.__setattr__(self, name, int(v))
        if not (1.0 <= self.fov_y <= 170.0):
            raise ValueError(f'camera fov_y must be in [1, 170] degrees, got {self.fov_y}')
        if not (0 < self.near < self.far):
            raise ValueError(f'camera clipping needs 0 < near < far, got near={self.near}, '
                             f'far={self.far}')
        for name in ('eye', 'target', 'up'):
            object.__setattr__(self, name, tuple(_vec3(getattr(self, name),
                                                       f'camera {name}').tolist()))
        axis = np.subtract(self.target, self.eye)
        if np.linalg.norm(axis) < 1e-6:
            raise ValueError('camera eye and target must differ')
        if np.linalg.norm(np.cross(axis / np.linalg.norm(axis), self.up)) < 1e-3:
            raise ValueError('camera up vector must not be parallel to the viewing direction')

    @property
    def rotation(self) -> NDArray[np.float64]:
        """Axes of ``camera_optical`` (x right, y down, z forward) in ``wam_base``, shape (3,
        3)."""
        z = np.subtract(self.target, self.eye)
        z = z / np.linalg.norm(z)
        up = np.asarray(self.up, dtype=np.float64)
        y = -(up - up.dot(z) * z)
        y = y / np.linalg.norm(y)
        x = np.cross(y, z)
        return np.column_stack([x, y, z])

    @property
    def position(self) -> NDArray[np.float64]:
        """Origin of ``camera_optical`` in ``wam_base``, shape (3,)."""
        return np.asarray(self.eye, dtype=np.float64)

    @property
    def quaternion(self) -> NDArray[np.float64]:
        """Orientation of ``camera_optical`` in ``wam_base``, ``(x, y, z, w)``."""
        return rotation_to_quaternion(self.rotation)

    @property
    def focal(self) -> float:
        """Focal length in pixels (``fx = fy``)."""
        return (self.height / 2.0) / np.tan(np.radians(self.fov_y) / 2.0)

    @property
    def intrinsics(self) -> NDArray[np.float64]:
        """Camera matrix ``K`` (3, 3), OpenCV / ROS convention (integer pixel = pixel centre).

        The tiny renderer samples the projection at pixel corners and flips rows, which puts
        the optical axis at pixel ``(width / 2, height / 2 - 1)`` (checked against rendered
        images in the tests).
        """
        f = self.focal
        return np.array([[f, 0.0, self.width / 2.0], [0.0, f, self.height / 2.0 - 1.0], [0.0, 0.0,
                                                                                         1.0]])

    def projection_matrix(self) -> NDArray[np.float64]:
        """ROS ``CameraInfo.p``: ``[K | 0]``, shape (3, 4)."""
        return np.c_[self.intrinsics, np.zeros(3)]

    def project(self, points: ArrayLike) -> NDArray[np.float64]:
        """Pixel coordinates ``(u, v)`` of points in ``wam_base``, (N, 3) -> (N, 2).

        Points behind the camera get NaN.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        cam = (pts - self.position) @ self.rotation
        with np.errstate(divide='ignore', invalid='ignore'):
            uvw = cam @ self.intrinsics.T
            uv = uvw[:, :2] / uvw[:, 2:3]
        uv[cam[:, 2] <= 0] = np.nan
        return uv

    def ray(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Unit directions in ``wam_base`` of the rays through pixels ``uv`` (N, 2) -> (N, 3)."""
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))
        d = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(self.intrinsics).T
        d = d @ self.rotation.T
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def view_matrix(self) -> list[float]:
        """PyBullet (OpenGL, column-major) view matrix."""
        import pybullet as pb
        return list(pb.computeViewMatrix(list(self.eye), list(self.target), list(self.up)))

    def gl_projection_matrix(self) -> list[float]:
        """PyBullet (OpenGL) projection matrix."""
        import pybullet as pb
        return list(pb.computeProjectionMatrixFOV(self.fov_y, self.width / self.height, self.near,
                                                  self.far))


def dough_mesh(n: int = 64) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Unit elliptic slab (radius 1, z in [-0.5, 0.5]) as a triangle mesh.

    Top, bottom and side have their own vertices and explicit normals (without them the
    renderer shades the slab like a dome), so the top is evenly lit.

    Returns
    -------
    vertices : ndarray, shape (4n + 2, 3)
    indices : ndarray, shape (12n,)
        Counter-clockwise triangles seen from outside.
    normals : ndarray, shape (4n + 2, 3)
    """
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.c_[np.cos(a), np.sin(a)]
    hi, lo = np.full(n, 0.5), np.full(n, -0.5)
    verts = np.r_[np.c_[ring, hi], np.c_[ring, lo],  # top ring 0..n-1, bottom ring n..2n-1
                  np.c_[ring, hi], np.c_[ring, lo],  # side rings 2n..3n-1 (top), 3n..4n-1 (bottom)
                  [[0.0, 0.0, 0.5], [0.0, 0.0, -0.5]]]
    i = np.arange(n)
    j = (i + 1) % n
    top = np.c_[np.full(n, 4 * n), i, j]
    bottom = np.c_[np.full(n, 4 * n + 1), n + j, n + i]
    side1 = np.c_[2 * n + i, 3 * n + i, 3 * n + j]
    side2 = np.c_[2 * n + i, 3 * n + j, 2 * n + j]
    up, down = np.tile([0.0, 0.0, 1.0], (n, 1)), np.tile([0.0, 0.0, -1.0], (n, 1))
    radial = np.c_[ring, np.zeros(n)]
    normals = np.r_[up, down, radial, radial, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]]
    return verts, np.r_[top, bottom, side1, side2].reshape(-1), normals


@dataclass
class RobotState:
    """Everything the controller needs about the robot at one instant.

    Attributes
    ----------
    q, qd : ndarray, shape (7,)
        Joint positions (rad) and velocities (rad/s).
    position : ndarray, shape (3,)
        Tool point in ``wam_base`` (m).
    rotation : ndarray, shape (3, 3)
        Tool axes in ``wam_base``.
    velocity, angular_velocity : ndarray, shape (3,)
        Tool point linear (m/s) and angular (rad/s) velocity, ``wam_base``.
    jacobian : ndarray, shape (6, 7)
        Linear (rows 0-2) and angular (rows 3-5) Jacobian of the tool point.
    mass_matrix : ndarray, shape (7, 7)
    bias : ndarray, shape (7,)
        Inverse dynamics at zero acceleration: gravity + Coriolis/centrifugal torques.
    """

    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    position: NDArray[np.float64]
    rotation: NDArray[np.float64]
    velocity: NDArray[np.float64]
    angular_velocity: NDArray[np.float64]
    jacobian: NDArray[np.float64] = field(repr=False)
    mass_matrix: NDArray[np.float64] = field(repr=False)
    bias: NDArray[np.float64] = field(repr=False)

    @property
    def quaternion(self) -> NDArray[np.float64]:
        """Tool orientation ``(x, y, z, w)``."""
        return rotation_to_quaternion(self.rotation, validate=False)


class WamScene:
    """One PyBullet physics client holding the worktop, the robot and the dough.

    Not thread-safe: call it from one thread at a time (the simulator holds a lock).

    Parameters
    ----------
    time_step : float
        Physics step (s); one control period.
    gui : bool
        Open PyBullet's GUI (needs a display) instead of DIRECT.
    tool : ToolGeometry
    dough : tp_gmm_core.tasks.Dough
    dough_color : sequence of 3 ints
        RGB 0-255.
    camera : CameraModel
    friction : sequence of 7 floats
        Viscous joint friction of the plant (N m s/rad).
    home : sequence of 7 floats
        Initial joint angles (rad).
    dough_friction : float
        Sliding friction of the dough surface; low, since a rolling pin rolls rather than
        slides (the pin is rigid on the flange here).
    """

    TOOL_LINK = N_JOINTS  # the fixed tool joint follows the 7 revolute joints

    def __init__(self, *, time_step: float = 0.002, gui: bool = False,
                 tool: ToolGeometry | None = None,
                 dough: Dough | None = None, dough_color: Sequence[int] = DOUGH_COLOR,
                 camera: CameraModel | None = None, friction: Sequence[float] = JOINT_FRICTION,
                 home: Sequence[float] = HOME_JOINTS, dough_friction: float = 0.1) -> None:
        import pybullet as pb
        self._pb = pb
        if not (0 < time_step <= 0.02):
            raise ValueError(f'time_step must be in (0, 0.02] s, got {time_step}')
        self.time_step = float(time_step)
        self.tool = ToolGeometry() if tool is None else tool
        self.camera = CameraModel() if camera is None else camera
        self.friction = np.asarray(friction, dtype=np.float64)
        if self.friction.shape != (N_JOINTS,) or np.any(self.friction < 0):
            raise ValueError(f'friction must be 7 non-negative numbers, got {friction!r}')
        self.home = np.asarray(home, dtype=np.float64)
        if self.home.shape != (N_JOINTS,):
            raise ValueError(f'home must be 7 joint angles, got {home!r}')
        color = np.asarray(dough_color, dtype=np.float64)
        if color.shape != (3,) or np.any((color < 0) | (color > 255)):
            raise ValueError(f'dough_color must be 3 values in [0, 255], got {dough_color!r}')
        self.dough_color = tuple(int(round(c)) for c in color)
        self.dough_friction = float(dough_friction)
        self.gui = bool(gui)
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        if self.client < 0:
            raise RuntimeError(
                'could not connect to PyBullet' + (' (GUI needs a display)' if gui else '')
            )
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        pb.setTimeStep(self.time_step, physicsClientId=c)
        if gui:
            pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=c)
        # Worktop: a static plane z = 0 (collision); a visual top only in the GUI (see module doc).
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        # Without a visual shape PyBullet would render the (infinite, checkered) collision plane.
        visual = pb.createVisualShape(pb.GEOM_SPHERE, radius=1e-4, rgbaColor=[0, 0, 0, 0],
                                      visualFramePosition=[0, 0, -1.0], physicsClientId=c)
        if gui:
            visual = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[0.8, 0.8, 0.005],
                                          visualFramePosition=[0.5, 0.0, -0.005],
                                          rgbaColor=[*np.divide(WORKTOP_COLOR, 255.0), 1.0],
                                          physicsClientId=c)
        self.worktop = pb.createMultiBody(0, plane, visual, physicsClientId=c)
        pb.changeDynamics(self.worktop, -1, collisionMargin=0.0, physicsClientId=c)
        self.robot = pb.loadURDF(
            str(urdf_path(self.tool)),
            useFixedBase=True,
            flags=pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_USE_IMPLICIT_CYLINDER,
            physicsClientId=c,
        )
        self.joints = list(range(N_JOINTS))
        for link in range(-1, pb.getNumJoints(self.robot, physicsClientId=c)):
            pb.changeDynamics(self.robot, link, linearDamping=0.0, angularDamping=0.0,
                              jointDamping=0.0,
                              physicsClientId=c)
        pb.changeDynamics(self.robot, self.TOOL_LINK, lateralFriction=0.3, physicsClientId=c)
        # Torque control needs the default velocity motors off.
        pb.setJointMotorControlArray(self.robot, self.joints, pb.VELOCITY_CONTROL,
                                     forces=[0.0] * N_JOINTS,
                                     physicsClientId=c)
        self.reset_robot(self.home)
        self._dough_body: int | None = None
        self._dough_size: tuple[float, float, float] | None = None
        self.dough = Dough(0.6, 0.0, 0.0) if dough is None else dough
        self.set_dough(self.dough)

    # --- robot ---------------------------------------------------------------------------
    def reset_robot(self, q: ArrayLike) -> None:
        """Put the robot at joint angles ``q`` (7,) at rest."""
        q = np.asarray(q, dtype=np.float64)
        for j in self.joints:
            self._pb.resetJointState(self.robot, j, float(q[j]), 0.0, physicsClientId=self.client)

    def joint_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint positions and velocities, each (7,)."""
        states = self._pb.getJointStates(self.robot, self.joints, physicsClientId=self.client)
        return (np.fromiter((s[0] for s in states), float, N_JOINTS),
                np.fromiter((s[1] for s in states), float, N_JOINTS))

    def robot_state(self, *, dynamics: bool = True) -> RobotState:
        """The robot's state; with ``dynamics`` also Jacobian, mass matrix and bias torques."""
        pb, c = self._pb, self.client
        q, qd = self.joint_state()
        ls = pb.getLinkState(self.robot, self.TOOL_LINK, computeLinkVelocity=1,
                             computeForwardKinematics=1,
                             physicsClientId=c)
        R = np.asarray(pb.getMatrixFromQuaternion(ls[5]), dtype=np.float64).reshape(3, 3)
        ql, qdl = q.tolist(), qd.tolist()
        if dynamics:
            jl, ja = pb.calculateJacobian(self.robot, self.TOOL_LINK, [0.0, 0.0, 0.0], ql, qdl,
                                          [0.0] * N_JOINTS,
                                          physicsClientId=c)
            J = np.vstack([np.asarray(jl), np.asarray(ja)])
            M = np.asarray(pb.calculateMassMatrix(self.robot, ql, physicsClientId=c))
            bias = np.asarray(pb.calculateInverseDynamics(self.robot, ql, qdl, [0.0] * N_JOINTS,
                                                          physicsClientId=c))
        else:
            J = np.zeros((6, N_JOINTS))
            M = np.zeros((N_JOINTS, N_JOINTS))
            bias = np.zeros(N_JOINTS)
        return RobotState(q=q, qd=qd, position=np.asarray(ls[4], dtype=np.float64), rotation=R,
                          velocity=np.asarray(ls[6], dtype=np.float64),
                          angular_velocity=np.asarray(ls[7], dtype=np.float64),
                          jacobian=J, mass_matrix=M, bias=bias)

    def step(self, torques: ArrayLike, qd: ArrayLike | None = None,
             wrench: tuple[ArrayLike, ArrayLike] | None = None) -> None:
        """Apply motor ``torques`` (7,) (minus the plant's joint friction at velocities ``qd``)
        and an optional external ``(force, torque)`` on the tool point (``wam_base``), then
        advance one time step."""
        pb, c = self._pb, self.client
        tau = np.asarray(torques, dtype=np.float64)
        if qd is not None:
            tau = tau - self.friction * np.asarray(qd, dtype=np.float64)
        pb.setJointMotorControlArray(self.robot, self.joints, pb.TORQUE_CONTROL,
                                     forces=tau.tolist(),
                                     physicsClientId=c)
        if wrench is not None:
            force, torque = wrench
            pos = pb.getLinkState(self.robot, self.TOOL_LINK, computeForwardKinematics=1,
                                  physicsClientId=c)[4]
            pb.applyExternalForce(self.robot, self.TOOL_LINK, list(map(float, force)), pos,
                                  pb.WORLD_FRAME,
                                  physicsClientId=c)
            pb.applyExternalTorque(self.robot, self.TOOL_LINK, list(map(float, torque)),
                                   pb.WORLD_FRAME,
                                   physicsClientId=c)
        pb.stepSimulation(physicsClientId=c)

    # --- dough ---------------------------------------------------------------------------
    def set_dough(self, dough: Dough) -> None:
        """Place (and, if its size changed, rebuild) the dough."""
        pb, c = self._pb, self.client
        size = (dough.minor, dough.major, dough.thickness)
        if self._dough_body is None or size != self._dough_size:
            if self._dough_body is not None:
                pb.removeBody(self._dough_body, physicsClientId=c)
            verts, idx, normals = dough_mesh()
            rings = verts[:2 * ((len(verts) - 2) // 4)]  # top and bottom rings: the convex hull
            scale = [dough.minor / 2, dough.major / 2, max(dough.thickness, 1e-3)]
            rgba = [*np.divide(self.dough_color, 255.0), 1.0]
            vis = pb.createVisualShape(pb.GEOM_MESH, vertices=verts.tolist(), indices=idx.tolist(),
                                       normals=normals.tolist(), meshScale=scale, rgbaColor=rgba,
                                       physicsClientId=c)
            col = pb.createCollisionShape(pb.GEOM_MESH, vertices=rings.tolist(), meshScale=scale,
                                          physicsClientId=c)
            self._dough_body = pb.createMultiBody(0, col, vis, physicsClientId=c)
            # zero margin: the pin touches the dough's true surface (default margin 1 mm)
            pb.changeDynamics(self._dough_body, -1, lateralFriction=self.dough_friction,
                              collisionMargin=0.0,
                              physicsClientId=c)
            self._dough_size = size
        quat = pb.getQuaternionFromEuler([0.0, 0.0, dough.yaw])
        pb.resetBasePositionAndOrientation(self._dough_body, [dough.x, dough.y,
                                                              dough.thickness / 2], quat,
                                           physicsClientId=c)
        self.dough = dough

    def remove_dough(self) -> None:
        """Take the dough body out of the world (a scene without one, the place task's);
        :meth:`set_dough` puts one back. ``dough`` keeps the last value."""
        if self._dough_body is not None:
            self._pb.removeBody(self._dough_body, physicsClientId=self.client)
            self._dough_body, self._dough_size = None, None

    # --- camera --------------------------------------------------------------------------
    def render(self) -> NDArray[np.uint8]:
        """RGB image (height, width, 3) from :attr:`camera`."""
        pb, cam = self._pb, self.camera
        _, _, rgba, depth, _ = pb.getCameraImage(
            cam.width, cam.height, cam.view_matrix(), cam.gl_projection_matrix(),
            renderer=pb.ER_TINY_RENDERER, flags=pb.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client, **_LIGHT)
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)
        rgb = np.ascontiguousarray(rgba[:, :, :3])
        if not self.gui:
            background = np.asarray(depth).reshape(cam.height, cam.width) >= 1.0
            rgb[background] = WORKTOP_COLOR
        return rgb

    def close(self) -> None:
        """Disconnect from PyBullet (idempotent)."""
        if self.client is not None and self.client >= 0:
            try:
                self._pb.disconnect(physicsClientId=self.client)
            except Exception:
                pass
            self.client = -1

    def __enter__(self) -> WamScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
