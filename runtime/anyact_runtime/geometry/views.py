"""The JD view set and the orthographic view projection, written once (JD / JD-Min, the cue-fit
refinement's best view, the evaluations' rhythm check).

A view is ``(yaw, pitch)`` in radians. The camera sits on the unit direction
``d = (sin(yaw) cos(pitch), sin(pitch), cos(yaw) cos(pitch))`` from the subject and looks back
along ``-d``: ``yaw = 0, pitch = 0`` is a camera on the +z side looking towards -z, i.e. seeing
the character's front; positive yaw turns the camera counter-clockwise seen from above (about
+y, so ``yaw = pi/2`` puts it on the +x side, the character's left); positive pitch raises the
camera so that it looks *down* at the subject. The projection is orthographic onto the image
axes ``right = (cos(yaw), 0, -sin(yaw))`` and ``down = -up`` with
``up = (-sin(yaw) sin(pitch), cos(pitch), -cos(yaw) sin(pitch))``: image x grows to the right and
image y grows **downwards** (world up maps to image up, i.e. to smaller y), like pixel
coordinates. Depth is discarded.

An orthographic camera on purpose: the cue is root-anchored and scale-normalised
(:func:`~anyact_runtime.cue.cue.normalize_cue_array`), which removes the camera distance and focal
length entirely, so only the viewing direction matters (up to perspective effects, which the
orthographic model leaves out). It is the limit of the pinhole camera of
:mod:`~anyact_runtime.geometry.projection` far away on the same direction.
"""
from __future__ import annotations

import numpy as np

__all__ = ["JD_PITCHES_DEG", "JD_YAWS_DEG", "JD_VIEWS", "fixed_views", "camera_axes", "view_rotation",
           "orthographic_view_project", "orthographic_project_views"]

#: The 5 pitches of the JD-Min view set, degrees (positive = camera above, looking down).
JD_PITCHES_DEG: tuple[float, ...] = (-10.0, 5.0, 20.0, 35.0, 50.0)
NUM_JD_YAWS = 20
#: The 20 yaws of the JD-Min view set, degrees: 0, 18, ..., 342 (evenly over the full circle).
JD_YAWS_DEG: tuple[float, ...] = tuple(360.0 * k / NUM_JD_YAWS for k in range(NUM_JD_YAWS))
NUM_JD_VIEWS = NUM_JD_YAWS * len(JD_PITCHES_DEG)


def fixed_views(n: int = NUM_JD_VIEWS) -> np.ndarray:
    """The fixed, deterministic JD-Min view set as an ``(n, 2)`` float64 array of (yaw, pitch), radians.

    Only ``n = 100`` is defined: 20 yaws ``360 * k / 20`` degrees (k = 0..19) times the 5
    pitches -10, 5, 20, 35, 50 degrees, yaw-major — view ``i`` has yaw index ``i // 5`` and pitch
    index ``i % 5``. (Yaws are in [0, 2 pi); pitches in [-10, 50] degrees.)
    """
    if n != NUM_JD_VIEWS:
        raise ValueError(f"the JD-Min view set has exactly {NUM_JD_VIEWS} views, got n={n}")
    yaw = np.radians(np.asarray(JD_YAWS_DEG, dtype=np.float64))
    pitch = np.radians(np.asarray(JD_PITCHES_DEG, dtype=np.float64))
    yy, pp = np.meshgrid(yaw, pitch, indexing="ij")
    return np.stack([yy.ravel(), pp.ravel()], axis=-1)


#: The 100 JD-Min views, ``(100, 2)`` radians (yaw, pitch); see :func:`fixed_views`. Read-only.
JD_VIEWS: np.ndarray = fixed_views()
JD_VIEWS.setflags(write=False)


def camera_axes(yaw: np.ndarray, pitch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image-x (right) and image-y (down) world axes for views; each ``(..., 3)``."""
    yaw = np.asarray(yaw, dtype=np.float64)
    pitch = np.asarray(pitch, dtype=np.float64)
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    zero = np.zeros_like(yaw + pitch)
    right = np.stack([cy + zero, zero, -sy + zero], axis=-1)
    down = np.stack([sy * sp, -cp + zero, cy * sp], axis=-1)  # = -up
    return right, down


def view_rotation(yaw: float, pitch: float) -> np.ndarray:
    """World -> camera rotation ``(3, 3)`` of view ``(yaw, pitch)``: rows image right, image down
    and the viewing direction (towards the subject), without roll."""
    right, down = camera_axes(np.float64(yaw), np.float64(pitch))
    return np.stack([right, down, np.cross(right, down)])


def orthographic_view_project(points: np.ndarray, yaw: float, pitch: float) -> np.ndarray:
    """Orthographic view projection: ``(F, J, 3)`` world points -> ``(F, J, 2)`` image (x right,
    y down), units kept (metres in, metres out); the viewing axis through the origin maps to 0."""
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1] != 3:
        raise ValueError(f"points must have shape (F, J, 3), got {points.shape}")
    right, down = camera_axes(np.float64(yaw), np.float64(pitch))
    return np.stack([points @ right, points @ down], axis=-1)


def orthographic_project_views(points: np.ndarray, views: np.ndarray) -> np.ndarray:
    """:func:`orthographic_view_project` for many views at once: ``(F, J, 3)``, ``(V, 2)`` ->
    ``(V, F, J, 2)``."""
    right, down = camera_axes(views[:, 0], views[:, 1])  # (V, 3) each
    axes = np.stack([right, down], axis=-1)  # (V, 3, 2)
    return np.einsum("fjc,vcd->vfjd", points, axes)
