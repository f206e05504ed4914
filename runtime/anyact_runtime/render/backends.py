"""The two preview backends over the shared scene (:mod:`anyact_runtime.render.scene`): an OpenCV
painter's-algorithm drawing and pyrender capsule meshes (imported lazily)."""
from __future__ import annotations

import math
import os

import cv2
import numpy as np

from .scene import (
    BONES,
    SUPERSAMPLE,
    ZFAR,
    ZNEAR,
    FollowCamera,
    Ground,
    body_box,
    frame_about,
    unit,
)

# The torso parts are drawn as one piece by the OpenCV backend (outline, fill, highlight), so the
# stacked capsules do not show their seams.
_TORSO_PARTS = {"pelvis", "belly", "waist", "chest", "shoulders", "neck"}


class OpenCVBody:
    """Painter's-algorithm drawing of the body (no GL needed) on the shared ground."""

    name = "opencv"

    def __init__(self, camera: FollowCamera, lengths: np.ndarray, points: np.ndarray | None = None):
        self.cam = camera
        self.ground = Ground(camera)
        light = unit(np.array([-0.4, 1.0, 0.3]))
        lx, ly = float(light @ camera.right), float(light @ camera.up)
        n = math.hypot(lx, ly) or 1.0
        self.light2d = np.array([lx / n, -ly / n])  # image direction towards the light

    def draw(self, k: int, pts: np.ndarray) -> np.ndarray:
        img = self.ground.draw(k, pts)
        uv, depth = self.cam.project(k, pts)
        f = self.cam.focal
        groups: dict[str, list] = {}
        order: list[tuple[float, str]] = []
        for name, a, b, rad, col in BONES:
            da, db = depth[a], depth[b]
            if min(da, db) <= ZNEAR:
                continue
            key = "torso" if name in _TORSO_PARTS else name
            if key not in groups:
                groups[key] = []
            groups[key].append(((da + db) / 2, a, b, rad, col))
        for key, items in groups.items():
            order.append((float(np.mean([it[0] for it in items])), key))
        order.sort(key=lambda it: -it[0])   # far to near
        s = 16.0
        for _, key in order:
            strokes = []
            for d, a, b, rad, col in groups[key]:
                rp = f * rad / d
                base = np.asarray(col)[::-1] * 255
                off = self.light2d * rp * 0.3
                strokes.append((a == b, rp,
                                tuple(int(v) for v in np.round(uv[a] * s)), tuple(int(v) for v in np.round(uv[b] * s)),
                                tuple(int(v) for v in np.round((uv[a] + off) * s)),
                                tuple(int(v) for v in np.round((uv[b] + off) * s)),
                                tuple(float(v) for v in base * 0.35), tuple(float(v) for v in base * 0.78),
                                tuple(float(v) for v in np.minimum(255.0, base + 25))))
            for layer in range(3):  # outline, fill, highlight
                for sphere, rp, pa, pb, ha, hb, dark, fill, lit in strokes:
                    if sphere:
                        rr = max(1, int(round(rp * s)))
                        if layer == 0:
                            cv2.circle(img, pa, rr + int(s), dark, -1, cv2.LINE_AA, shift=4)
                        elif layer == 1:
                            cv2.circle(img, pa, rr, fill, -1, cv2.LINE_AA, shift=4)
                        else:
                            cv2.circle(img, ha, max(1, int(rr * 0.55)), lit, -1, cv2.LINE_AA, shift=4)
                    else:
                        th = max(2, int(round(2 * rp)))
                        if layer == 0:
                            cv2.line(img, pa, pb, dark, th + 2, cv2.LINE_AA, shift=4)
                        elif layer == 1:
                            cv2.line(img, pa, pb, fill, th, cv2.LINE_AA, shift=4)
                        else:
                            cv2.line(img, ha, hb, lit, max(1, int(round(th * 0.45))), cv2.LINE_AA, shift=4)
        return img

    def close(self) -> None:
        pass


def import_pyrender():
    """Import pyrender (choosing OSMesa when there is no display); raises ImportError/OSError/..."""
    if "PYOPENGL_PLATFORM" not in os.environ and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ["PYOPENGL_PLATFORM"] = "osmesa"
    import pyrender  # noqa: F401
    import trimesh  # noqa: F401
    return pyrender, trimesh


def memoize_programs(renderer) -> None:
    """Make this renderer reuse its compiled shader programs.

    pyrender keys its program cache on the current GL context object; under OSMesa PyOpenGL
    returns a new (unequal) pointer object each time, so every draw recompiled its shaders
    (~6 ms per primitive per frame, and a leak). One renderer has one context, so the programs
    are memoised here without that key (for this renderer instance only).
    """
    try:
        cache = renderer._renderer._program_cache
        original = cache.get_program
    except AttributeError:  # pragma: no cover - another pyrender layout: leave it alone
        return
    memo: dict = {}

    def get_program(vertex_shader, fragment_shader, geometry_shader=None, defines=None):
        key = (vertex_shader, fragment_shader, geometry_shader, tuple(sorted((defines or {}).items())))
        prog = memo.get(key)
        if prog is None:
            prog = memo[key] = original(vertex_shader, fragment_shader, geometry_shader, defines)
        return prog

    cache.get_program = get_program


class PyrenderBody:
    """The body in pyrender: one OffscreenRenderer for all frames, only node poses change.

    Only the body is in the GL scene; it is composited over the shared :class:`Ground` (the
    exact y = 0 plane in the same camera, with its contact shadows): shading a full-screen
    ground quad in software GL cost ~20 ms a frame at 480x360. The renderer covers just a
    window around the body (its size is the largest box the body needs over the motion),
    moved per frame by shifting the camera's principal point, at ``SUPERSAMPLE`` times the
    resolution for anti-aliasing (OSMesa has no MSAA).
    """

    name = "pyrender"

    def __init__(self, camera: FollowCamera, lengths: np.ndarray, points: np.ndarray):
        pyrender, trimesh = import_pyrender()
        self.cam = camera
        self.ground = Ground(camera)
        w, h = camera.size
        scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=np.full(3, 0.28))
        self.bone_nodes = []
        self.rots: list[np.ndarray | None] = []
        for (_name, a, b, rad, col), length in zip(BONES, lengths):
            linear = [float(v) ** 2.2 for v in col]  # pyrender's shader works in linear light
            mat = pyrender.MetallicRoughnessMaterial(baseColorFactor=linear + [1.0], metallicFactor=0.0,
                                                     roughnessFactor=0.6)
            if a == b:
                tm = trimesh.creation.icosphere(subdivisions=2, radius=rad)
            else:
                tm = trimesh.creation.capsule(height=max(float(length), 1e-3), radius=rad, count=[20, 10])
            self.bone_nodes.append(scene.add(pyrender.Mesh.from_trimesh(tm, material=mat, smooth=True)))
            self.rots.append(None)
        # key light from above, behind the camera's left; the ambient term fills the shadow side
        ld = unit(-1.0 * np.array([0.0, 1.0, 0.0]) + 0.55 * camera.forward + 0.45 * camera.right)
        lpose = np.eye(4)
        lpose[:3, :3] = frame_about(-ld)  # a directional light shines along its -z
        scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=3.5), pose=lpose)
        # the render window: the largest body box over the motion (at most the image)
        boxes = np.array([body_box(camera, k, points[k]) for k in range(len(points))])
        self.win = (int(min(w, (boxes[:, 2] - boxes[:, 0]).max())), int(min(h, (boxes[:, 3] - boxes[:, 1]).max())))
        self.centres = (boxes[:, :2] + boxes[:, 2:]) / 2
        q = self.ss = SUPERSAMPLE
        self.camera = pyrender.IntrinsicsCamera(fx=camera.focal * q, fy=camera.focal * q, cx=w / 2 * q, cy=h / 2 * q,
                                                znear=ZNEAR, zfar=ZFAR)
        self.cam_node = scene.add(self.camera, pose=camera.pose(0))
        self.scene = scene
        self.renderer = pyrender.OffscreenRenderer(self.win[0] * q, self.win[1] * q)
        memoize_programs(self.renderer)
        self.flags = pyrender.RenderFlags.NONE
        try:
            self.renderer.render(scene, flags=self.flags)  # fails here if no GL context can be made
        except Exception:
            self.close()
            raise

    def draw(self, k: int, pts: np.ndarray) -> np.ndarray:
        sc = self.scene
        for i, (_name, a, b, _rad, _col) in enumerate(BONES):
            m = np.eye(4)
            if a == b:
                m[:3, 3] = pts[a]
            else:
                d = pts[b] - pts[a]
                n = np.linalg.norm(d)
                if n > 1e-6:
                    self.rots[i] = frame_about(d / n, None if self.rots[i] is None else self.rots[i][:, 0])
                m[:3, :3] = self.rots[i] if self.rots[i] is not None else np.eye(3)
                m[:3, 3] = (pts[a] + pts[b]) / 2
            sc.set_pose(self.bone_nodes[i], m)
        w, h = self.cam.size
        rw, rh = self.win
        x0 = int(np.clip(round(self.centres[k, 0] - rw / 2), 0, w - rw))
        y0 = int(np.clip(round(self.centres[k, 1] - rh / 2), 0, h - rh))
        q = self.ss
        self.camera.cx, self.camera.cy = (w / 2 - x0) * q, (h / 2 - y0) * q
        sc.set_pose(self.cam_node, self.cam.pose(k))
        color, depth = self.renderer.render(sc, flags=self.flags)
        # OSMesa gives no alpha: the body's coverage is where the depth is set, averaged over
        # the supersamples. The background is black, so the averaged colour is premultiplied.
        rgb = color[..., :3]
        cov = (depth > 0).astype(np.float32)
        if q > 1:
            rgb = cv2.resize(rgb, (rw, rh), interpolation=cv2.INTER_AREA)
            cov = cv2.resize(cov, (rw, rh), interpolation=cv2.INTER_AREA)
        img = self.ground.draw(k, pts)
        sub = img[y0:y0 + rh, x0:x0 + rw]
        sub[:] = np.clip(sub * (1.0 - cov[..., None]) + rgb[..., ::-1], 0, 255).astype(np.uint8)
        return img

    def close(self) -> None:
        try:
            self.renderer.delete()
        except Exception:  # pragma: no cover - best effort
            pass


