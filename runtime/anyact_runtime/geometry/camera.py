"""The one pinhole camera model of the project: :class:`Camera`, :func:`project` and the one look-at
(:func:`look_at_rotation`, :meth:`Camera.look_at`).

Its users: the augmented cue projection and the random cameras (:mod:`~anyact_runtime.geometry.projection`),
the synthetic test clips (:mod:`~anyact_runtime.testing.synthetic`), the preview's follow camera
(:class:`~anyact_runtime.render.scene.FollowCamera`) and the synthetic keypoint renders of training
(``anyact_training.synth.camera``, which adds the clipping planes pyrender takes).

Conventions
-----------
* World: metres, y up; a character at rest faces +z with its left side towards +x.
* Camera (``R``, ``t`` map world -> camera: ``X_cam = R @ X_world + t``), OpenCV axes: the camera
  looks along its +z axis; camera x is image right, camera y is image **down** (world up maps to
  image down). :meth:`Camera.gl_pose` gives the same camera in OpenGL axes (camera-to-world, x
  right, y up, looking along -z: the OpenCV axes with y and z negated), as pyrender takes it.
* Image: pixels, x right, y down, origin at the top-left corner, continuous coordinates (the image
  spans ``[0, width] x [0, height]``, pixel ``(i, j)`` covers ``[j, j + 1] x [i, i + 1]``);
  principal point ``(cx, cy)`` at the image centre ``(width / 2, height / 2)`` unless given;
  ``u = cx + focal * x / z``, ``v = cy + focal * y / z`` (square pixels).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["MIN_DEPTH", "DEFAULT_SIZE", "Camera", "project", "in_image", "look_at_rotation", "look_at_camera"]

MIN_DEPTH = 1e-6          # metres; a point with depth <= MIN_DEPTH is behind the camera
DEFAULT_SIZE = (640, 480)  # (width, height) in pixels

_WORLD_UP = np.array([0.0, 1.0, 0.0])
_GL_FLIP = np.array([1.0, -1.0, -1.0])  # OpenCV camera axes -> OpenGL camera axes (y, z negated)


@dataclass(eq=False)
class Camera:
    """A pinhole camera with per-frame extrinsics.

    ``R``: ``(F, 3, 3)`` world -> camera rotations; ``t``: ``(F, 3)`` translations (metres), so
    ``X_cam = R @ X_world + t``; ``focal``: focal length in pixels (square pixels); ``size``:
    ``(width, height)`` in pixels; ``principal``: the principal point ``(cx, cy)`` in pixels, None
    for the image centre. ``meta`` holds the sampled scalar parameters of
    :func:`~anyact_runtime.geometry.projection.random_camera` (for logging/debugging).
    A camera with F == 1 broadcasts over the frames of any point array.
    """

    R: np.ndarray
    t: np.ndarray
    focal: float
    size: tuple[int, int] = DEFAULT_SIZE
    principal: tuple[float, float] | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64)
        if R.ndim == 2:
            R = R[None]
        if t.ndim == 1:
            t = t[None]
        if R.ndim != 3 or R.shape[1:] != (3, 3):
            raise ValueError(f"Camera.R must have shape (F, 3, 3), got {R.shape}")
        if t.shape != (R.shape[0], 3):
            raise ValueError(f"Camera.t must have shape ({R.shape[0]}, 3), got {t.shape}")
        focal = float(self.focal)
        if not np.isfinite(focal) or focal <= 0:
            raise ValueError(f"Camera.focal must be a finite number of pixels > 0, got {self.focal}")
        w, h = (int(v) for v in self.size)
        if w <= 0 or h <= 0:
            raise ValueError(f"Camera.size must be 2 positive ints, got {self.size}")
        if self.principal is not None:
            cx, cy = (float(v) for v in self.principal)
            if not (np.isfinite(cx) and np.isfinite(cy)):
                raise ValueError(f"Camera.principal must be 2 finite pixel coordinates, got {self.principal}")
            self.principal = (cx, cy)
        self.R, self.t, self.focal, self.size = R, t, focal, (w, h)

    @classmethod
    def look_at(cls, eye: np.ndarray, target: np.ndarray, roll: np.ndarray | float, focal: float,
                size: Sequence[int] = DEFAULT_SIZE, *, principal: Sequence[float] | None = None,
                fallback_right: Sequence[float] | None = None, eps: float = 1e-9, **fields) -> Camera:
        """A camera at ``eye`` ``(F, 3)`` (or ``(3,)``) looking at ``target`` ``(F, 3)`` (or ``(3,)``),
        world up = +y, rolled by ``roll`` radians (scalar or ``(F,)``); ``focal`` in pixels, ``size``
        = (width, height), ``principal`` (default: the image centre). ``fallback_right`` and ``eps``:
        see :func:`look_at_rotation`; ``fields``: further fields of a subclass."""
        eye = np.atleast_2d(np.asarray(eye, dtype=np.float64))
        target = np.atleast_2d(np.asarray(target, dtype=np.float64))
        eye, target = np.broadcast_arrays(eye, target)
        R = look_at_rotation(target - eye, roll, fallback_right=fallback_right, eps=eps)
        t = -np.einsum("fij,fj->fi", R, eye)
        return cls(R=R, t=t, focal=focal, size=tuple(size),
                   principal=None if principal is None else tuple(principal), **fields)

    @classmethod
    def from_gl_pose(cls, pose: np.ndarray, focal: float, size: Sequence[int] = DEFAULT_SIZE, **fields) -> Camera:
        """The camera of ``(F, 4, 4)`` (or ``(4, 4)``) camera-to-world poses in OpenGL axes (the
        inverse of :meth:`gl_pose`); ``fields``: ``principal`` and the rest."""
        pose = np.asarray(pose, dtype=np.float64).reshape(-1, 4, 4)
        R = np.swapaxes(pose[:, :3, :3] * _GL_FLIP, -1, -2)
        t = -np.einsum("fij,fj->fi", R, pose[:, :3, 3])
        return cls(R=R, t=t, focal=focal, size=tuple(size), **fields)

    @property
    def num_frames(self) -> int:
        return int(self.R.shape[0])

    @property
    def principal_point(self) -> np.ndarray:
        """``(cx, cy)`` pixels: ``principal``, or the image centre."""
        if self.principal is not None:
            return np.array(self.principal)
        return np.array([self.size[0] / 2.0, self.size[1] / 2.0])

    @property
    def intrinsics(self) -> np.ndarray:
        """The 3x3 intrinsic matrix K."""
        cx, cy = self.principal_point
        return np.array([[self.focal, 0.0, cx], [0.0, self.focal, cy], [0.0, 0.0, 1.0]])

    @property
    def centers(self) -> np.ndarray:
        """Camera centres (eye positions) in world coordinates, ``(F, 3)`` metres: ``-R^-1 t`` (``R`` is
        orthonormal but for a look-at's ``fallback_right`` not perpendicular to ``forward``)."""
        return -np.linalg.solve(self.R, self.t[..., None])[..., 0]

    def frame(self, k: int) -> Camera:
        """The one-frame camera of frame ``k`` (same type, intrinsics and other fields)."""
        return replace(self, R=self.R[k][None], t=self.t[k][None])

    def gl_pose(self, k: int | None = None) -> np.ndarray:
        """Camera-to-world ``(F, 4, 4)`` poses in OpenGL axes (x right, y up, looking along -z), or
        frame ``k``'s ``(4, 4)``: rotation ``R^T`` with its y and z columns negated, translation
        :attr:`centers`. :meth:`from_gl_pose` inverts it."""
        cam = self if k is None else self.frame(k)
        pose = np.zeros((cam.num_frames, 4, 4))
        pose[:, :3, :3] = np.swapaxes(cam.R, -1, -2) * _GL_FLIP
        pose[:, :3, 3] = cam.centers
        pose[:, 3, 3] = 1.0
        return pose if k is None else pose[0]


def project(points: np.ndarray, camera: Camera, *, clamp_depth: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of world points.

    ``points``: ``(F, J, 3)`` metres. Returns ``uv`` ``(F, J, 2)`` pixels (x right, y down) and
    ``depth`` ``(F, J)`` metres along the camera's viewing axis. Points behind the camera
    (``depth <= MIN_DEPTH``) are flagged by ``uv = NaN``; callers mask them (``in_image`` does).
    ``clamp_depth``: divide by ``max(depth, MIN_DEPTH)`` instead, every ``uv`` finite (for drawing
    code that tests the depth itself, as the preview does).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise ValueError(f"points must have shape (F, J, 3), got {pts.shape}")
    if camera.num_frames not in (1, pts.shape[0]) and pts.shape[0] != 1:
        raise ValueError(f"camera has {camera.num_frames} frames, points have {pts.shape[0]}")
    cam = pts @ np.swapaxes(camera.R, -1, -2) + camera.t[:, None, :]
    depth = cam[..., 2]
    if clamp_depth:
        return camera.focal * cam[..., :2] / np.maximum(depth, MIN_DEPTH)[..., None] + camera.principal_point, depth
    front = depth > MIN_DEPTH
    safe = np.where(front, depth, 1.0)
    uv = camera.focal * cam[..., :2] / safe[..., None] + camera.principal_point
    uv[~front] = np.nan
    return uv, depth


def in_image(uv: np.ndarray, size: Sequence[int]) -> np.ndarray:
    """``(...,)`` bool: finite and inside ``[0, width] x [0, height]``."""
    uv = np.asarray(uv)
    w, h = size
    with np.errstate(invalid="ignore"):
        return (np.isfinite(uv).all(-1) & (uv[..., 0] >= 0) & (uv[..., 0] <= w)
                & (uv[..., 1] >= 0) & (uv[..., 1] <= h))


def look_at_rotation(forward: np.ndarray, roll: np.ndarray | float = 0.0, *,
                     fallback_right: Sequence[float] | None = None, eps: float = 1e-9) -> np.ndarray:
    """World -> camera rotations ``(F, 3, 3)`` for viewing directions ``forward`` ``(F, 3)``: the one look-at.

    Rows are the camera axes in world coordinates: image right = ``forward x up``, image down =
    ``forward x right``, viewing axis = ``forward`` (up = world +y). Looking straight up or down
    (``|forward x up| <= eps`` for the unit ``forward``), image right falls back to
    ``fallback_right``, or by default to ``forward x (0, 0, -1)``. Then the camera is rolled by
    ``roll`` radians about its viewing axis: ``R = Rz(roll) @ R0`` with
    ``Rz = [[c, -s, 0], [s, c, 0], [0, 0, 1]]``, i.e. positive roll turns the image content
    clockwise on screen (the camera counter-clockwise). In OpenGL axes (camera-to-world ``C``,
    :meth:`Camera.gl_pose`) that is ``C = C0 @ Rz(roll)``: ``diag(1, -1, -1)`` conjugates ``Rz^T``
    back to ``Rz``, the same rotation about the camera's z axis, by the same angle.
    """
    f = np.atleast_2d(np.asarray(forward, dtype=np.float64))
    f = f / np.linalg.norm(f, axis=-1, keepdims=True)
    right = np.cross(f, _WORLD_UP)
    n = np.linalg.norm(right, axis=-1, keepdims=True)
    if fallback_right is None:
        alt = np.cross(f, np.array([0.0, 0.0, -1.0]))
        right = np.where(n > eps, right, alt)
        right /= np.linalg.norm(right, axis=-1, keepdims=True)
    else:
        right = np.where(n > eps, right / np.where(n > eps, n, 1.0), np.asarray(fallback_right, dtype=np.float64))
    down = np.cross(f, right)
    r0 = np.stack([right, down, f], axis=-2)
    roll = np.broadcast_to(np.asarray(roll, dtype=np.float64), f.shape[:1])
    c, s = np.cos(roll), np.sin(roll)
    rz = np.zeros((f.shape[0], 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    return rz @ r0


def look_at_camera(eye: np.ndarray, target: np.ndarray, roll: np.ndarray | float, focal: float,
                   size: Sequence[int] = DEFAULT_SIZE, **kwargs) -> Camera:
    """:meth:`Camera.look_at`: a camera at ``eye`` looking at ``target``, rolled by ``roll`` radians."""
    return Camera.look_at(eye, target, roll, focal, size, **kwargs)
