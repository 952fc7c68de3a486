"""Scenes for the dough detector's tests and benchmark: synthetic and PyBullet renders (no ROS).

- :func:`render_synthetic`: the dough (top ellipse and its side wall, in perspective) on
  the slate worktop through a :class:`~tp_gmm_nodes.dough_vision.PinholeCamera`, with
  optional shading, Gaussian noise, rolling pins and grey boxes as occluders; anti-aliased
  by supersampling.
- :class:`PyBulletScene`: the same scene in PyBullet's tiny renderer (a real rasteriser
  with lighting), the camera given as OpenGL view/projection matrices and converted to
  ``K`` and a ``camera_optical`` pose by :func:`camera_from_gl`, as the simulator does.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from tp_gmm_core.frames import yaw_rotation
from tp_gmm_core.tasks import Dough
from tp_gmm_nodes.dough_vision import PinholeCamera
from wam_sim_bridge.scene import DOUGH_COLOR, PIN_COLOR, WORKTOP_COLOR

__all__ = [
    'BACKGROUND_RGB',
    'DOUGH_RGB',
    'PIN_RGB',
    'Pin',
    'PyBulletScene',
    'SIM_CAMERA',
    'SIM_LIGHT',
    'Box',
    'camera_from_gl',
    'look_at_camera',
    'render_synthetic',
]

DOUGH_RGB, BACKGROUND_RGB, PIN_RGB = DOUGH_COLOR, WORKTOP_COLOR, PIN_COLOR  # the simulator's scene
ROBOT_RGB = (70, 70, 75)
SIM_LIGHT = dict(lightDirection=[0.0, 0.0, 1.0], lightColor=[1.0, 1.0, 1.0], lightDistance=2.0,
                 lightAmbientCoeff=0.6, lightDiffuseCoeff=0.4, lightSpecularCoeff=0.0, shadow=0)
"""The simulator's light (``wam_sim_bridge.scene``): straight above, a top face shows its
colour."""
SIM_CAMERA = dict(eye=(0.62, 0.0, 1.15), target=(0.62, 0.0, 0.0), up=(1.0, 0.0, 0.0),
                  vfov_deg=45.0)
"""The simulator's default camera (``wam_sim_bridge.scene.CameraModel``), 640x480."""


# --------------------------------------------------------------------------------------------
# Cameras
# --------------------------------------------------------------------------------------------

def _look_at_rotation(eye: NDArray[np.float64], target: NDArray[np.float64],
                      up: NDArray[np.float64]) -> NDArray[np.float64]:
    z = target - eye
    z = z / np.linalg.norm(z)
    u = up - np.dot(up, z) * z
    if np.linalg.norm(u) < 1e-9:
        raise ValueError('the up direction is parallel to the viewing direction')
    y = -u / np.linalg.norm(u)                 # optical y points down the image
    x = np.cross(y, z)
    return np.c_[x, y, z]


def look_at_camera(eye: ArrayLike = (0.6, 0.0, 1.2), target: ArrayLike = (0.6, 0.0, 0.0),
                   up: ArrayLike = (1.0, 0.0, 0.0), width: int = 640, height: int = 480,
                   hfov_deg: float = 60.0) -> PinholeCamera:
    """An ideal pinhole camera at ``eye`` looking at ``target``, image "up" towards ``up``.

    The default looks straight down at the middle of the worktop from 1.2 m, the robot at
    the bottom of the image; 60 degrees horizontal field of view (about 2.1 mm per pixel).
    """
    eye_, target_, up_ = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
    return PinholeCamera(K=K, width=width, height=height, rotation=_look_at_rotation(eye_, target_,
                                                                                     up_),
                         position=eye_)


def camera_from_gl(view_matrix: Sequence[float], projection_matrix: Sequence[float],
                   width: int, height: int) -> PinholeCamera:
    """The :class:`PinholeCamera` of PyBullet (OpenGL, column-major) view and projection matrices.

    OpenGL camera axes are x right, y up, z backwards; ``camera_optical`` is x right, y down,
    z forward. PyBullet's image rows run from the top. The principal point follows what the
    tiny renderer does (measured on renders, see the tests): it samples pixel ``i`` at window
    coordinate ``i`` (not ``i + 0.5``) and flips the rows, so ``cx = W/2`` and
    ``cy = H/2 - 1`` for a centred frustum; the textbook ``(W - 1)/2, (H - 1)/2`` would put
    every detection half a pixel off in both directions.
    """
    V = np.asarray(view_matrix, dtype=np.float64).reshape(4, 4).T
    P = np.asarray(projection_matrix, dtype=np.float64).reshape(4, 4).T
    R_gl = V[:3, :3]                                # rows: GL camera axes in the world
    eye = -R_gl.T @ V[:3, 3]
    R = np.c_[R_gl[0], -R_gl[1], -R_gl[2]]
    fx, fy = P[0, 0] * width / 2, P[1, 1] * height / 2
    cx = (1 - P[0, 2]) * width / 2
    cy = (1 + P[1, 2]) * height / 2 - 1.0
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    return PinholeCamera(K=K, width=width, height=height, rotation=R, position=eye)


# --------------------------------------------------------------------------------------------
# Synthetic renderer
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Solid:
    """An occluder of the synthetic scene, drawn as the convex hull of its ``surface()``.

    Its centre is ``(x, y, z)`` in ``wam_base`` (m), its own x axis turned ``yaw`` (rad) from
    the base x axis about the vertical; a subclass declares ``z`` and ``yaw`` (in the order
    of its arguments) and gives the surface points in its own frame to :meth:`_placed`.
    """

    x: float
    y: float

    def _placed(self, local: NDArray[np.float64]) -> NDArray[np.float64]:
        """Points (N, 3) of the solid's frame in ``wam_base``."""
        return local @ yaw_rotation(self.yaw).T + [self.x, self.y, self.z]


@dataclass(frozen=True)
class Pin(_Solid):
    """A rolling pin (cylinder) lying across the scene, its axis along its own x axis."""

    yaw: float
    """Direction of the pin's axis from the base x axis (rad)."""
    length: float = 0.45
    radius: float = 0.03
    z: float = 0.05
    """Height of the axis (default: resting on a 2 cm dough)."""

    def surface(self, n: int = 24) -> NDArray[np.float64]:
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        ring = self.radius * np.c_[np.zeros(n), np.cos(a), np.sin(a)]
        end = np.array([self.length / 2, 0.0, 0.0])
        return self._placed(np.concatenate([ring + end, ring - end]))


@dataclass(frozen=True)
class Box(_Solid):
    """A grey box (robot link, clutter)."""

    z: float
    yaw: float = 0.0
    size: tuple[float, float, float] = (0.1, 0.1, 0.1)
    """Full sizes along its own axes (m)."""

    def surface(self) -> NDArray[np.float64]:
        s = np.array(self.size) / 2
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * s
        return self._placed(corners)


def _dough_rings(dough: Dough, n: int = 360) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    xy = dough.outline(n)
    top = np.c_[xy, np.full(n, dough.thickness)]
    bottom = np.c_[xy, np.zeros(n)]
    return top, bottom


def render_synthetic(camera: PinholeCamera, doughs: Dough | Iterable[Dough] = (), *,
                     pins: Iterable[Pin] = (), boxes: Iterable[Box] = (),
                     rng: np.random.Generator | None = None, noise_std: float = 0.0,
                     shading: float = 0.0, wall_shade: float = 0.8, supersample: int = 3,
                     dough_rgb: Sequence[int] = DOUGH_RGB,
                     background_rgb: Sequence[int] = BACKGROUND_RGB,
                     pin_rgb: Sequence[int] = PIN_RGB,
                     box_rgb: Sequence[int] = ROBOT_RGB) -> NDArray[np.uint8]:
    """Render doughs on the worktop (plane z = 0 filling the view) as an RGB image (H, W, 3).

    Every solid is drawn as the filled convex hull of its projected surface points, far to
    near in the order worktop, dough walls (``wall_shade`` times the dough colour), dough
    tops, pins, boxes; ``supersample`` x ``supersample`` subpixels are averaged per pixel.

    Parameters
    ----------
    camera : PinholeCamera
    doughs : Dough or iterable of Dough
    pins, boxes : iterables of Pin and Box
        Occluders.
    rng : numpy Generator, optional
        Source of the noise (required when ``noise_std > 0`` or ``shading > 0``).
    noise_std : float
        Standard deviation of additive Gaussian pixel noise (0-255 scale).
    shading : float
        Amplitude of a smooth random brightness field (0.3: +-30 %).
    """
    if isinstance(doughs, Dough):
        doughs = [doughs]
    s = int(supersample)
    W, H = camera.width * s, camera.height * s
    K = camera.K.copy()
    K[0, 0] *= s
    K[1, 1] *= s
    K[0, 2] = s * (K[0, 2] + 0.5) - 0.5
    K[1, 2] = s * (K[1, 2] + 0.5) - 0.5
    cam = PinholeCamera(K=K, width=W, height=H, rotation=camera.rotation, position=camera.position,
                        distortion=camera.distortion)
    img = np.empty((H, W, 3), np.uint8)
    img[:] = np.asarray(background_rgb, np.uint8)
    shift = 4

    def fill(points3: NDArray[np.float64], colour: Sequence[float]) -> None:
        uv = cam.project(points3)
        uv = uv[np.all(np.isfinite(uv), axis=1)]
        if len(uv) < 3:
            return
        hull = cv2.convexHull(np.round(uv * (1 << shift)).astype(np.int32))
        cv2.fillPoly(img, [hull], tuple(int(round(c)) for c in colour), lineType=cv2.LINE_8,
                     shift=shift)

    doughs = list(doughs)
    for d in doughs:
        top, bottom = _dough_rings(d)
        fill(np.concatenate([top, bottom]), np.asarray(dough_rgb) * wall_shade)
    for d in doughs:
        top, _ = _dough_rings(d)
        fill(top, dough_rgb)
    for p in pins:
        fill(p.surface(), pin_rgb)
    for b in boxes:
        fill(b.surface(), box_rgb)
    out = cv2.resize(img, (camera.width, camera.height),
                     interpolation=cv2.INTER_AREA) if s > 1 else img
    if shading > 0 or noise_std > 0:
        if rng is None:
            raise ValueError('pass a seeded rng for shading or noise')
        f = out.astype(np.float32)
        if shading > 0:                       # smooth: computed at 1/8 resolution, upsampled
            h8, w8 = -(-camera.height // 8), -(-camera.width // 8)
            yy, xx = np.mgrid[0:h8, 0:w8] * 8.0 / max(camera.width, camera.height)
            field = np.zeros_like(xx)
            for _ in range(3):
                kx, ky = rng.uniform(0.5, 2.5, 2)
                field += np.sin(2 * np.pi * (kx * xx + ky * yy) + rng.uniform(0, 2 * np.pi))
            gain = cv2.resize((1 + shading * field / 3).astype(np.float32), (camera.width,
                                                                             camera.height),
                              interpolation=cv2.INTER_LINEAR)
            f *= gain[:, :, None]
        if noise_std > 0:
            f += np.float32(noise_std) * rng.standard_normal(f.shape, dtype=np.float32)
        out = np.clip(np.round(f), 0, 255).astype(np.uint8)
    return out


# --------------------------------------------------------------------------------------------
# PyBullet renderer
# --------------------------------------------------------------------------------------------

def _prism_mesh(minor: float, major: float, thickness: float, n: int = 96
                ) -> tuple[list[list[float]], list[int], list[list[float]]]:
    """Elliptic prism in its own frame (x along the minor axis, bottom at z = 0): vertices,
    triangle indices, normals (flat top, smooth walls; the bottom is never seen)."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ex, ey = minor / 2 * np.cos(a), major / 2 * np.sin(a)
    nrm = np.c_[np.cos(a) / (minor / 2), np.sin(a) / (major / 2), np.zeros(n)]
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    top = np.c_[ex, ey, np.full(n, thickness)]
    bottom = np.c_[ex, ey, np.zeros(n)]
    verts = [[0.0, 0.0, thickness]] + top.tolist() + top.tolist() + bottom.tolist()
    normals = [[0.0, 0.0, 1.0]] * (1 + n) + nrm.tolist() + nrm.tolist()
    idx: list[int] = []
    for i in range(n):
        j = (i + 1) % n
        idx += [0, 1 + i,
                1 + j]                              # top fan (counter-clockwise from above)
        ti, tj, bi, bj = 1 + n + i, 1 + n + j, 1 + 2 * n + i, 1 + 2 * n + j
        idx += [bi, bj, tj, bi, tj, ti]                       # wall, outward
    return verts, idx, normals


class PyBulletScene:
    """A worktop and doughs in a headless PyBullet client, rendered by the tiny renderer.

    Parameters
    ----------
    eye, target, up : sequences of 3 floats
        Camera placement (``computeViewMatrix``).
    width, height : int
    vfov_deg : float
        Vertical field of view (``computeProjectionMatrixFOV``).
    light : mapping, optional
        Lighting keywords of ``getCameraImage`` (default: PyBullet's own light, which shades
        the dough's top darker and its walls unevenly); :data:`SIM_LIGHT` is the simulator's.
    """

    def __init__(self, eye: Sequence[float] = (0.6, 0.0, 1.2), target: Sequence[float] = (0.6, 0.0,
                                                                                          0.0),
                 up: Sequence[float] = (1.0, 0.0, 0.0), width: int = 640, height: int = 480,
                 vfov_deg: float = 47.0, light: Mapping[str, object] | None = None) -> None:
        import pybullet as pb  # imported here: it prints on import
        self._pb = pb
        self.client = pb.connect(pb.DIRECT)
        self.width, self.height = int(width), int(height)
        self.view = pb.computeViewMatrix(list(eye), list(target), list(up))
        self.projection = pb.computeProjectionMatrixFOV(vfov_deg, self.width / self.height, 0.05,
                                                        5.0)
        self.camera = camera_from_gl(self.view, self.projection, self.width, self.height)
        self.light = dict(light or {})
        top = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[2.0, 2.0, 0.01],
                                   rgbaColor=[c / 255 for c in BACKGROUND_RGB] + [1],
                                   specularColor=[0, 0, 0], physicsClientId=self.client)
        pb.createMultiBody(baseVisualShapeIndex=top, basePosition=[0.5, 0.0, -0.01],
                           physicsClientId=self.client)
        self._bodies: list[int] = []

    def close(self) -> None:
        if self.client is not None:
            self._pb.disconnect(self.client)
            self.client = None

    def __enter__(self) -> PyBulletScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_doughs(self, doughs: Dough | Iterable[Dough]) -> None:
        """Replace the doughs of the scene."""
        pb = self._pb
        for b in self._bodies:
            pb.removeBody(b, physicsClientId=self.client)
        self._bodies = []
        for d in ([doughs] if isinstance(doughs, Dough) else doughs):
            verts, idx, normals = _prism_mesh(d.minor, d.major, d.thickness)
            shape = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=idx,
                                         normals=normals,
                                         rgbaColor=[c / 255 for c in DOUGH_RGB] + [1],
                                         specularColor=[0, 0, 0], physicsClientId=self.client)
            q = pb.getQuaternionFromEuler([0, 0, d.yaw])
            self._bodies.append(pb.createMultiBody(baseVisualShapeIndex=shape, basePosition=[d.x,
                                                                                             d.y,
                                                                                             0.0],
                                                   baseOrientation=q, physicsClientId=self.client))

    def render(self) -> NDArray[np.uint8]:
        """RGB image (H, W, 3) uint8."""
        _, _, rgba, _, _ = self._pb.getCameraImage(self.width, self.height, self.view,
                                                   self.projection,
                                                   renderer=self._pb.ER_TINY_RENDERER,
                                                   physicsClientId=self.client, **self.light)
        return np.ascontiguousarray(np.asarray(rgba, np.uint8).reshape(self.height, self.width,
                                                                       4)[:, :, :3])
