"""Synthetic keypoint images: the pinhole camera and its random placement around a figure.

The camera is the runtime's one camera model (:class:`anyact_runtime.geometry.camera.Camera`, OpenCV
axes) with the clipping planes and the names pyrender takes (an OpenGL camera-to-world ``pose``,
``fx``, ``fy``, ``cx``, ``cy``); :func:`look_at_camera` is the runtime's look-at with a field of view
in degrees.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from anyact_runtime.geometry import camera as geometry_camera

__all__ = ["Camera", "look_at_camera"]

# ----------------------------------------------------------------------------------------------
# camera
# ----------------------------------------------------------------------------------------------

@dataclass(eq=False)
class Camera(geometry_camera.Camera):
    """The runtime pinhole camera (one frame) plus pyrender's ``znear`` / ``zfar``. ``pose``:
    camera-to-world (4, 4) in OpenGL axes (x right, y up, looking along -z); intrinsics in pixels
    of a ``width`` x ``height`` image, continuous coordinates (pixel (i, j) covers [j, j+1] x
    [i, i+1]); ``cx`` / ``cy`` can be set (the principal point)."""

    znear: float = 0.05
    zfar: float = 200.0

    @property
    def pose(self) -> np.ndarray:
        return self.gl_pose(0)

    @property
    def fx(self) -> float:
        return self.focal

    @property
    def fy(self) -> float:
        return self.focal

    @property
    def cx(self) -> float:
        return float(self.principal_point[0])

    @cx.setter
    def cx(self, value: float) -> None:
        self.principal = (float(value), self.cy)

    @property
    def cy(self) -> float:
        return float(self.principal_point[1])

    @cy.setter
    def cy(self, value: float) -> None:
        self.principal = (self.cx, float(value))

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    @property
    def position(self) -> np.ndarray:
        return self.centers[0]

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points -> (N, 2) pixels (x right, y down) and (N,) depth along the view
        axis (positive in front; pixels are NaN where depth <= MIN_DEPTH): the runtime's project."""
        uv, z = geometry_camera.project(np.asarray(pts, dtype=np.float64).reshape(1, -1, 3), self)
        return uv[0], z[0]


def look_at_camera(eye, target, width: int, height: int, fov_deg: float = 50.0, roll_deg: float = 0.0,
                   cx: float | None = None, cy: float | None = None) -> Camera:
    """A camera at ``eye`` looking at ``target`` (world up +y) with horizontal field of view
    ``fov_deg`` over the image width, rolled by ``roll_deg`` (positive: the camera turns
    counter-clockwise about its viewing axis, as :func:`~anyact_runtime.geometry.camera.look_at_rotation`;
    looking straight up or down, image right is world +x)."""
    focal = (width / 2) / math.tan(math.radians(fov_deg) / 2)
    return Camera.look_at(eye, target, math.radians(roll_deg), focal, (int(width), int(height)),
                          principal=(width / 2 if cx is None else cx, height / 2 if cy is None else cy),
                          fallback_right=(1.0, 0.0, 0.0), eps=1e-6)


def random_camera(verts: np.ndarray, rng: np.random.Generator, width: int, height: int) -> Camera:
    """Random view of the point cloud ``verts``: yaw all around, elevation -10..40 deg, fov 30..70,
    subject spanning 35..95 % of the image side, off-centre (sometimes partly cut off)."""
    lo, hi = verts.min(0), verts.max(0)
    target = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(verts - target, axis=1).max())
    yaw = rng.uniform(0, 2 * math.pi)
    elev = math.radians(rng.uniform(-10, 40))
    fov = rng.uniform(30, 70)
    roll = float(np.clip(rng.normal(0, 5), -15, 15))
    fill = rng.uniform(0.35, 0.95)
    d = np.array([math.cos(elev) * math.sin(yaw), math.sin(elev), math.cos(elev) * math.cos(yaw)])
    side = min(width, height)
    dist = radius / math.tan(math.radians(fov) / 2) / fill + radius
    sub = verts[:: max(1, len(verts) // 400)]
    for _ in range(3):
        cam = look_at_camera(target + dist * d, target, width, height, fov, roll)
        uv, _ = cam.project(sub)
        ext = float(max(np.ptp(uv[:, 0]), np.ptp(uv[:, 1])))
        new = dist * ext / (fill * side)
        dist = max(new, radius * 1.1 + 0.1)
    cam = look_at_camera(target + dist * d, target, width, height, fov, roll)
    uv, _ = cam.project(sub)
    umin, umax = uv.min(0), uv.max(0)
    size = umax - umin
    centre = 0.5 * (umin + umax)
    dims = np.array([width, height], float)
    slack = np.maximum(dims - size, 0.0) / 2
    if rng.random() < 0.25:   # partly outside the image: 10..40 % of the box beyond one or two borders
        ang = rng.uniform(0, 2 * math.pi)
        off = np.array([math.cos(ang), math.sin(ang)]) * (slack + rng.uniform(0.1, 0.4) * size)
    else:
        off = rng.uniform(-1, 1, 2) * slack * 0.9
    shift = dims / 2 + off - centre
    cam.cx += float(shift[0])
    cam.cy += float(shift[1])
    cam.znear = max(0.02, 0.5 * (dist - radius))
    cam.zfar = dist + radius + 50.0
    return cam
