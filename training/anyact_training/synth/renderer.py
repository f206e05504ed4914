"""Synthetic keypoint images: the pyrender renderer (:class:`SynthRenderer`), lights, occluders and keypoint
visibility."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from anyact_runtime.motion.rotations import axis_angle_matrix, frame_from_z, unit_vector
from anyact_runtime.render.backends import memoize_programs

from .animals import animal_figure
from .backgrounds import composite, degrade, random_background
from .camera import Camera, random_camera
from .figures import (
    SLOT_HARD,
    SLOT_OCCLUDER,
    Figure,
    Part,
    build_mesh,
    capsule_part,
    ellipsoid_part,
    random_colour,
    world_keypoints,
)
from .human import human_figure

__all__ = ["SynthRenderer", "Sample"]

TOL_EXTRA = 0.03          # visibility tolerance added to the local body-part radius, metres
DEFAULT_SIZE = 128
# ----------------------------------------------------------------------------------------------
# the renderer
# ----------------------------------------------------------------------------------------------

@dataclass
class Sample:
    """One rendered sample: ``image`` (H, W, 3) uint8 RGB; ``keypoints`` (17, 2) float32 pixels;
    ``visible`` / ``in_frame`` (17,) bool; ``depth`` (17,) camera depth; ``mask`` (H, W) bool
    figure (and occluder) pixels; ``camera``; ``figure``."""

    image: np.ndarray
    keypoints: np.ndarray
    visible: np.ndarray
    in_frame: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    camera: Camera
    figure: Figure | None = None


def _ensure_gl_platform() -> None:
    if "PYOPENGL_PLATFORM" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["PYOPENGL_PLATFORM"] = "osmesa"


class SynthRenderer:
    """Renders synthetic keypoint samples; owns one pyrender.OffscreenRenderer (reused)."""

    def __init__(self, size: int = DEFAULT_SIZE, height: int | None = None):
        _ensure_gl_platform()
        import pyrender
        self._pr = pyrender
        self.width = int(size)
        self.height = int(size if height is None else height)
        self._r = pyrender.OffscreenRenderer(self.width, self.height)
        memoize_programs(self._r)  # the OSMesa shader-cache fix, shared with the previews

    # -- public API -------------------------------------------------------------------------
    def human(self, joints22: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(22, 3) world joints -> image (S, S, 3) uint8 RGB, keypoints (17, 2) float32 px (COCO-17
        order), visible (17,) bool."""
        s = self.human_sample(joints22, rng)
        return s.image, s.keypoints, s.visible

    def animal(self, rng: np.random.Generator, species: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A random animal (of ``species``) -> image, keypoints (17, 2) (AP-10K order), visible."""
        s = self.animal_sample(rng, species)
        return s.image, s.keypoints, s.visible

    def human_sample(self, joints22: np.ndarray, rng: np.random.Generator, **kw) -> Sample:
        return self.render_figure(human_figure(joints22, rng), rng, **kw)

    def animal_sample(self, rng: np.random.Generator, species: str | None = None, **kw) -> Sample:
        return self.render_figure(animal_figure(rng, species), rng, **kw)

    def close(self) -> None:
        if self._r is not None:
            self._r.delete()
            self._r = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- rendering --------------------------------------------------------------------------
    def render_figure(self, fig: Figure, rng: np.random.Generator, *, camera: Camera | None = None,
                      background: np.ndarray | None = None, degrade_image: bool = True,
                      occluders: bool = True, lights: list | None = None) -> Sample:
        """Film ``fig``: random (or given) camera, lights, occluders, background, degradations."""
        mesh = build_mesh(fig)
        verts = np.concatenate([m[0] for m in mesh.values()]).astype(np.float64)
        cam = camera if camera is not None else random_camera(verts, rng, self.width, self.height)
        extra = _random_occluders(rng, fig, cam, verts) if occluders and rng.random() < 0.2 else []
        if extra:
            mesh = build_mesh(fig, extra)
        lights = lights if lights is not None else random_lights(rng, verts, cam)
        rgb, depth = self._render(mesh, cam, lights, rng)
        bg = background if background is not None else random_background(rng, self.width, self.height)
        img = composite(rgb, depth > 0, bg)
        if degrade_image:
            img = degrade(img, rng)
        kp3 = world_keypoints(fig)
        uv, z, in_frame, visible = keypoint_visibility(kp3, fig.radii, cam, depth)
        return Sample(img, uv.astype(np.float32), visible, in_frame, z.astype(np.float32), depth > 0, cam, fig)

    def render_parts(self, parts: list[Part], camera: Camera, lights: list | None = None):
        """Render world-frame ``parts`` with ``camera``: (rgb (H, W, 3) uint8, depth (H, W) float32,
        0 where empty). For tests and debugging."""
        fig = Figure(list(parts), np.zeros((0, 3)), np.zeros(0))
        mesh = build_mesh(fig)
        verts = np.concatenate([m[0] for m in mesh.values()]).astype(np.float64)
        lights = lights if lights is not None else [("dir", camera.position - verts.mean(0), (1, 1, 1), 3.0)]
        return self._render(mesh, camera, lights, np.random.default_rng(0), ambient=0.4)

    def _render(self, mesh: dict, cam: Camera, lights: list, rng: np.random.Generator, ambient: float | None = None):
        pr = self._pr
        if (cam.width, cam.height) != (self.width, self.height):
            raise ValueError(f"camera is {cam.width}x{cam.height}, renderer {self.width}x{self.height}")
        amb = rng.uniform(0.1, 0.5) if ambient is None else ambient
        scene = pr.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=np.full(3, amb) * rng.uniform(0.9, 1.1, 3))
        prims = []
        for slot, (v, n, c, f) in sorted(mesh.items()):
            mat = pr.MetallicRoughnessMaterial(
                baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=float(rng.uniform(0, 0.15)),
                roughnessFactor=float(rng.uniform(0.3, 0.6) if slot == SLOT_HARD else rng.uniform(0.5, 1.0)))
            prims.append(pr.Primitive(positions=v, normals=n, color_0=c, indices=f, material=mat))
        scene.add(pr.Mesh(prims))
        scene.add(pr.IntrinsicsCamera(cam.fx, cam.fy, cam.cx, cam.cy, znear=cam.znear, zfar=cam.zfar), pose=cam.pose)
        for kind, vec, col, inten in lights:
            if kind == "dir":   # vec: direction towards the light
                pose = np.eye(4)
                pose[:3, :3] = frame_from_z(vec)
                scene.add(pr.DirectionalLight(color=np.asarray(col, float), intensity=float(inten)), pose=pose)
            else:               # vec: position
                pose = np.eye(4)
                pose[:3, 3] = vec
                scene.add(pr.PointLight(color=np.asarray(col, float), intensity=float(inten)), pose=pose)
        # RGBA is honoured with framebuffers (EGL, pyglet); OSMesa renders to its default buffer and
        # returns RGB only, so the figure mask is taken from the depth buffer (> 0) everywhere.
        color, depth = self._r.render(scene, flags=pr.RenderFlags.RGBA)
        return np.ascontiguousarray(color[..., :3]), np.asarray(depth, dtype=np.float32)


def random_lights(rng: np.random.Generator, verts: np.ndarray, cam: Camera) -> list:
    """1-3 directional lights (mostly from above, random azimuth, tinted) and sometimes a point light."""
    target = verts.mean(0)
    radius = float(np.linalg.norm(verts - target, axis=1).max())
    out = []
    for i in range(int(rng.integers(1, 4))):
        az, el = rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(10, 85))
        d = np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])
        tint = np.clip(1.0 + rng.normal(0, 0.08, 3), 0.7, 1.2)
        out.append(("dir", d, tint, rng.uniform(1.5, 4.5) if i == 0 else rng.uniform(0.3, 2.0)))
    if rng.random() < 0.3:
        pos = target + unit_vector(rng.normal(size=3) + np.array([0, 0.8, 0])) * radius * rng.uniform(1.5, 4)
        dist2 = float(np.sum((pos - target) ** 2))
        out.append(("point", pos, np.clip(1.0 + rng.normal(0, 0.1, 3), 0.7, 1.2), rng.uniform(2, 8) * dist2))
    return out


def _random_occluders(rng, fig: Figure, cam: Camera, verts: np.ndarray) -> list[Part]:
    """1-2 objects on the line between the camera and a random point of the figure."""
    out = []
    radius = 0.5 * float(np.linalg.norm(np.ptp(verts, axis=0)))
    for _ in range(int(rng.integers(1, 3))):
        p = verts[rng.integers(len(verts))]
        c = cam.position + (p - cam.position) * rng.uniform(0.4, 0.85)
        size = radius * rng.uniform(0.12, 0.4)
        col = random_colour(rng)
        if rng.random() < 0.5:
            rot = axis_angle_matrix(rng.normal(size=3), rng.uniform(0, math.pi))
            out.append(ellipsoid_part(c, rot, size * rng.uniform(0.3, 1.0, 3), col, SLOT_OCCLUDER))
        else:
            d = unit_vector(rng.normal(size=3))
            out.append(capsule_part(c - size * d, c + size * d, size * rng.uniform(0.15, 0.4), None, col, SLOT_OCCLUDER))
    return out


def keypoint_visibility(kp3: np.ndarray, radii: np.ndarray, cam: Camera, depth: np.ndarray,
                        tol_extra: float = TOL_EXTRA):
    """Project keypoints and apply the visibility rule (module docstring). Returns uv (K, 2),
    z (K,), in_frame (K,), visible (K,)."""
    uv, z = cam.project(kp3)
    h, w = depth.shape
    ok = np.isfinite(uv).all(axis=1) & (z > 0)
    in_frame = ok & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    visible = np.zeros(len(kp3), bool)
    pad = np.pad(depth, 1, mode="edge")
    for k in np.flatnonzero(in_frame):
        i, j = int(uv[k, 1]), int(uv[k, 0])
        zb = pad[i:i + 3, j:j + 3]
        ok = (zb <= 0) | (z[k] - zb <= radii[k] + tol_extra)
        # the keypoint's own pixel, or (a point on a silhouette, where one pixel spans a steep depth
        # change) at least 3 of its 8 neighbours
        visible[k] = bool(ok[1, 1]) or int(ok.sum()) >= 3
    uv = np.where(np.isfinite(uv), uv, -1.0)
    return uv, z, in_frame, visible
