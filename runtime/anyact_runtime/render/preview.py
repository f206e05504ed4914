"""Motion previews: a :class:`~anyact_runtime.motion.motion.Motion` as a shaded body on a ground plane.

:func:`render` (also :meth:`Motion.render <anyact_runtime.motion.motion.Motion.render>`) writes a short
video (``.mp4``; ``.avi`` with MJPG where mp4v is missing) or a ``.gif`` of the motion:

* the body is a set of capsules on the 22-joint skeleton (head a sphere with a small "nose"
  showing where the face points); left limbs in warm, right limbs in cool colours, the same hues
  the cue overlay uses (left arm amber, right arm blue, left leg green, right leg magenta);
* a checkered ground at y = 0 with soft contact shadows under the feet (dark when a foot is
  planted, fading as it lifts) and under the pelvis;
* a following camera: a fixed offset (in front of the character's mean facing, 30 degrees to
  its left, 15 degrees above) from the hips track smoothed over ~0.3 s (Gaussian), so it does not shake;
  its distance is chosen once so that the whole motion stays inside the frame.

Two backends draw the same scene with the same camera (same framing):

* ``"pyrender"``: the body as capsule meshes (trimesh) lit by a directional light + ambient,
  offscreen OpenGL (OSMesa when there is no display), one renderer for all frames, only node
  poses change per frame; it is composited over the ground below;
* ``"opencv"``: a painter's-algorithm drawing (capsules as thick shaded lines ordered by depth)
  for installs without pyrender / PyOpenGL / OSMesa. ``backend="auto"`` uses pyrender when a GL
  context can be made and falls back to OpenCV otherwise, warning once per process.

The ground (the y = 0 plane in the same camera, checkered, fading to its mean colour towards the
horizon) and its blob shadows are computed per pixel and shared by both backends.

With ``video`` the output is side by side: the input clip (letterboxed, with the cue drawn by
:func:`anyact_runtime.render.overlay.draw_cue_frame` when ``cue`` is given) on the left, the body on the
right, time-aligned: output frame ``k`` is at ``t = k / fps``; the motion is sampled at
``t * motion.fps`` (linear interpolation), the clip shows frame ``round(t * video_fps)`` and the
cue frame ``round(t * video_fps / stride)`` (cue frame ``c`` is video frame ``c * stride``, as
for ``anyact cue --stride``), all clamped to their last frame. The output lasts as long as the
motion.

pyrender, trimesh, PyOpenGL and Pillow are imported lazily: the runtime needs only numpy and
OpenCV.
"""
from __future__ import annotations

import logging
import math
import numbers
import os
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np

from ..errors import AnyActError
from ..geometry.smoothing import gaussian_smooth
from ..motion import skeleton as sk

__all__ = ["PreviewError", "render", "SUFFIXES", "BACKENDS"]

log = logging.getLogger(__name__)

SUFFIXES = (".mp4", ".avi", ".gif")
BACKENDS = ("auto", "pyrender", "opencv")

YFOV = math.radians(35.0)
ELEVATION = math.radians(15.0)
AZIMUTH = math.radians(30.0)      # camera direction: from the facing, towards the character's left
SMOOTH_SECONDS = 0.3              # Gaussian sigma of the camera track (walking sway -> ~1 cm)
ZNEAR, ZFAR = 0.1, 200.0
TILE = 0.5                        # ground checker tile, metres
GROUND_A = np.array([0.80, 0.80, 0.78])
GROUND_B = np.array([0.62, 0.64, 0.66])
SKY = np.array([0.86, 0.89, 0.92])
SHADOW = 0.55                     # darkness of a planted foot's shadow
SUPERSAMPLE = 2                   # pyrender renders this many times larger (anti-aliasing)

_J = sk.JOINT_INDEX
# Extra points appended after the 22 joints (computed from the world rotations).
HEAD_C, NOSE, HAND_TIP_L, HAND_TIP_R, TOE_TIP_L, TOE_TIP_R = range(22, 28)
NUM_POINTS = 28

# RGB 0..1. Hues follow overlay.COLOURS (left arm amber, right arm blue, left leg green, right leg magenta).
TORSO = (0.86, 0.85, 0.82)
L_ARM, R_ARM = (0.98, 0.70, 0.12), (0.15, 0.45, 0.95)
L_LEG, R_LEG = (0.35, 0.80, 0.20), (0.85, 0.22, 0.72)
NOSE_C = (0.45, 0.45, 0.48)

# (name, point a, point b, radius m, colour); a == b: a sphere.
BONES: tuple[tuple[str, int, int, float, tuple], ...] = (
    ("pelvis", _J["UpperLeg_L"], _J["UpperLeg_R"], 0.085, TORSO),
    ("belly", _J["Hips"], _J["Spine"], 0.105, TORSO),
    ("waist", _J["Spine"], _J["Chest"], 0.11, TORSO),
    ("chest", _J["Chest"], _J["Neck"], 0.12, TORSO),
    ("shoulders", _J["UpperArm_L"], _J["UpperArm_R"], 0.06, TORSO),
    ("neck", _J["Neck"], _J["Head"], 0.045, TORSO),
    ("head", HEAD_C, HEAD_C, 0.105, TORSO),
    ("nose", NOSE, NOSE, 0.032, NOSE_C),
    ("upperarm_l", _J["UpperArm_L"], _J["LowerArm_L"], 0.047, L_ARM),
    ("forearm_l", _J["LowerArm_L"], _J["Hand_L"], 0.039, L_ARM),
    ("hand_l", _J["Hand_L"], HAND_TIP_L, 0.035, L_ARM),
    ("upperarm_r", _J["UpperArm_R"], _J["LowerArm_R"], 0.047, R_ARM),
    ("forearm_r", _J["LowerArm_R"], _J["Hand_R"], 0.039, R_ARM),
    ("hand_r", _J["Hand_R"], HAND_TIP_R, 0.035, R_ARM),
    ("thigh_l", _J["UpperLeg_L"], _J["LowerLeg_L"], 0.07, L_LEG),
    ("shin_l", _J["LowerLeg_L"], _J["Foot_L"], 0.053, L_LEG),
    ("foot_l", _J["Foot_L"], _J["Toes_L"], 0.042, L_LEG),
    ("toes_l", _J["Toes_L"], TOE_TIP_L, 0.034, L_LEG),
    ("thigh_r", _J["UpperLeg_R"], _J["LowerLeg_R"], 0.07, R_LEG),
    ("shin_r", _J["LowerLeg_R"], _J["Foot_R"], 0.053, R_LEG),
    ("foot_r", _J["Foot_R"], _J["Toes_R"], 0.042, R_LEG),
    ("toes_r", _J["Toes_R"], TOE_TIP_R, 0.034, R_LEG),
)
# Blob shadows: (points averaged for the centre, base radius m, base darkness).
BLOBS: tuple[tuple[tuple[int, ...], float, float], ...] = (
    ((_J["Hips"],), 0.30, 0.22),
    ((_J["Foot_L"], _J["Toes_L"]), 0.10, SHADOW),
    ((_J["Foot_R"], _J["Toes_R"]), 0.10, SHADOW),
)

_fallback_warned = False


class PreviewError(AnyActError):
    """A preview that cannot be made; the message names what is wrong."""


# ----------------------------------------------------------------------------------------------
# geometry and camera (shared by both backends)
# ----------------------------------------------------------------------------------------------

def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def body_points(motion) -> np.ndarray:
    """(F, 28, 3): the 22 world joints, then head centre, nose, hand tips (L, R), toe tips (L, R)."""
    wr, wp = motion.world()
    f = wp.shape[0]
    pts = np.empty((f, NUM_POINTS, 3))
    pts[:, :22] = wp
    head = wr[:, _J["Head"]]
    pts[:, HEAD_C] = wp[:, _J["Head"]] + 0.085 * head[:, :, 0]   # local x runs up the head
    pts[:, NOSE] = pts[:, HEAD_C] + 0.095 * head[:, :, 1]         # local y is the face direction
    # Bones of the right side run along -x (see skeleton.OFFSETS).
    pts[:, HAND_TIP_L] = wp[:, _J["Hand_L"]] + 0.08 * wr[:, _J["Hand_L"], :, 0]
    pts[:, HAND_TIP_R] = wp[:, _J["Hand_R"]] - 0.08 * wr[:, _J["Hand_R"], :, 0]
    pts[:, TOE_TIP_L] = wp[:, _J["Toes_L"]] + 0.05 * wr[:, _J["Toes_L"], :, 0]
    pts[:, TOE_TIP_R] = wp[:, _J["Toes_R"]] - 0.05 * wr[:, _J["Toes_R"], :, 0]
    return pts


def sample_points(points: np.ndarray, motion_fps: float, times: np.ndarray) -> np.ndarray:
    """Linear interpolation of (F, P, 3) points at ``times`` seconds (clamped to the motion)."""
    s = np.clip(times * motion_fps, 0.0, points.shape[0] - 1)
    i0 = np.floor(s + 1e-9).astype(int).clip(0, points.shape[0] - 1)
    i1 = np.minimum(i0 + 1, points.shape[0] - 1)
    w = (s - i0).clip(0.0, 1.0)[:, None, None]
    return points[i0] * (1 - w) + points[i1] * w


class FollowCamera:
    """A perspective camera with a fixed orientation whose position follows the smoothed root.

    ``positions``: (N, 3) camera centres; ``right``, ``up``, ``forward``: its axes (world);
    ``focal``: pixels; ``size``: (W, H). Pixel coordinates are continuous (the image spans
    [0, W] x [0, H]), y down, the same mapping as OpenGL's viewport.
    """

    def __init__(self, points: np.ndarray, fps: float, size: tuple[int, int]):
        w, h = size
        self.size = (int(w), int(h))
        self.aspect = w / h
        self.focal = (h / 2) / math.tan(YFOV / 2)
        hips = points[:, _J["Hips"]]
        track = gaussian_smooth(hips[:, [0, 2]], SMOOTH_SECONDS * fps, ends="extrapolate")
        top = float(np.percentile(points[..., 1].max(axis=1), 90)) + 0.1
        target_y = float(np.clip(0.5 * top, 0.5, 1.2))
        self.targets = np.stack([track[:, 0], np.full(len(track), target_y), track[:, 1]], axis=1)

        # mean facing: forward = left x up, from the hip and shoulder lines
        left = (points[:, _J["UpperLeg_L"]] - points[:, _J["UpperLeg_R"]]
                + points[:, _J["UpperArm_L"]] - points[:, _J["UpperArm_R"]])
        fwd = np.stack([-left[:, 2], np.zeros(len(left)), left[:, 0]], axis=1)  # cross(left, up)
        fwd = _unit(fwd)
        mean = fwd.mean(axis=0)
        if np.linalg.norm(mean) < 0.3:
            mean = fwd[0] if np.linalg.norm(fwd[0]) > 0.5 else np.array([0.0, 0.0, 1.0])
        mean = _unit(mean)
        side = np.array([mean[2], 0.0, -mean[0]])  # the character's left (up x forward)
        horiz = math.cos(AZIMUTH) * mean + math.sin(AZIMUTH) * side
        self.back = _unit(math.cos(ELEVATION) * horiz + np.array([0.0, math.sin(ELEVATION), 0.0]))
        self.forward = -self.back
        self.right = _unit(np.cross(self.forward, [0.0, 1.0, 0.0]))
        self.up = np.cross(self.right, self.forward)
        self.distance = self._fit_distance(points)
        self.positions = self.targets + self.distance * self.back

    def _fit_distance(self, points: np.ndarray) -> float:
        """Smallest distance (>= a standing adult's framing) keeping every point in the central 90 %."""
        rel = points - self.targets[:, None, :]
        x = rel @ self.right
        y = rel @ self.up
        z = rel @ self.forward
        tan_y = math.tan(YFOV / 2) * 0.9
        tan_x = tan_y * self.aspect
        d = 1.05 / math.tan(YFOV / 2)
        for _ in range(60):
            depth = np.maximum(d + z, 1e-3)
            if (np.abs(y) <= tan_y * depth).all() and (np.abs(x) <= tan_x * depth).all():
                break
            d *= 1.08
        return float(d)

    def project(self, k: int, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P, 2) pixel positions and (P,) depths of world points in output frame ``k``."""
        rel = pts - self.positions[k]
        depth = rel @ self.forward
        dz = np.maximum(depth, 1e-6)
        w, h = self.size
        u = w / 2 + self.focal * (rel @ self.right) / dz
        v = h / 2 - self.focal * (rel @ self.up) / dz
        return np.stack([u, v], axis=-1), depth

    def pose(self, k: int) -> np.ndarray:
        """Camera-to-world 4x4 (OpenGL convention: looks along -z, y up)."""
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = self.right, self.up, self.back, self.positions[k]
        return m


def _frame_about(d: np.ndarray, hint: np.ndarray | None = None) -> np.ndarray:
    """A rotation whose z axis is the unit vector ``d``."""
    if hint is None or abs(float(hint @ d)) > 0.95:
        hint = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = _unit(np.cross(hint, d))
    y = np.cross(d, x)
    return np.stack([x, y, d], axis=1)


def _blob_params(pts: np.ndarray) -> list[tuple[np.ndarray, float, float]]:
    """(ground centre, radius m, darkness 0..1) per blob for one frame's points."""
    out = []
    for idx, r0, a0 in BLOBS:
        c = pts[list(idx)].mean(axis=0)
        h = max(0.0, float(c[1]) - (0.06 if len(idx) > 1 else 0.75))
        if len(idx) > 1:  # a foot: a contact shadow, fades within ~25 cm of lift
            a = a0 * float(np.clip(1.0 - h / 0.25, 0.0, 1.0))
            r = r0 + 0.4 * min(h, 0.25)
        else:
            a = a0 * float(np.clip(1.0 - h / 1.0, 0.2, 1.0))
            r = r0 + 0.3 * min(h, 1.0)
        out.append((np.array([c[0], 0.0, c[2]]), r, a))
    return out


def _label(img: np.ndarray, text: str) -> None:
    h = img.shape[0]
    scale = max(0.35, h / 900)
    org = (6, h - 8)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (60, 60, 60), 1, cv2.LINE_AA)


# ----------------------------------------------------------------------------------------------
# backends
# ----------------------------------------------------------------------------------------------

class _Ground:
    """The ground (checker at y = 0) and the blob shadows, per pixel, for both backends.

    The camera's orientation and height never change, so each pixel's ray hits the ground at a
    fixed offset from the camera: a frame only shifts a precomputed lookup by the camera's
    (x, z) (``cv2.remap`` of one checker period, wrapped). The checker fades to its mean colour
    where a pixel covers a large part of a tile (no aliasing towards the horizon).
    pyrender composites its body over this same ground.
    """

    TEX = 64  # texture pixels per tile

    def __init__(self, camera: FollowCamera):
        self.cam = camera
        w, h = camera.size
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        rays = (((u - w / 2) / camera.focal)[..., None] * camera.right
                - ((v - h / 2) / camera.focal)[..., None] * camera.up + camera.forward)
        cy = float(camera.positions[0, 1])
        down = rays[..., 1] < -1e-6
        s = np.where(down, -cy / np.where(down, rays[..., 1], -1.0), 0.0)
        norm = np.linalg.norm(rays, axis=-1)
        hit = down & (s * norm < 0.8 * ZFAR)
        s = np.where(hit, s, 0.0)
        scale = self.TEX / TILE
        self.off_x = (s * rays[..., 0] * scale).astype(np.float32)
        self.off_z = (s * rays[..., 2] * scale).astype(np.float32)
        # a pixel's footprint on the ground, in tiles; full contrast below 0.3 tile, none above 1
        cos_inc = np.abs(rays[..., 1]) / norm
        fp = s * norm / camera.focal / np.maximum(cos_inc, 0.05) / TILE
        contrast = np.where(hit, np.clip((1.0 - fp) / 0.7, 0.0, 1.0), 0.0)
        mid = ((GROUND_A + GROUND_B) / 2)[::-1] * 255      # BGR
        amp = ((GROUND_A - GROUND_B) / 2)[::-1] * 255
        self.base = np.where(hit[..., None], mid, SKY[::-1] * 255).astype(np.float32)
        self.amp = (contrast[..., None] * amp).astype(np.float32)
        t = self.TEX
        tex = np.ones((2 * t, 2 * t), np.float32)
        tex[:t, t:] = -1.0
        tex[t:, :t] = -1.0
        self.tex = tex
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        self.circle = np.stack([np.cos(ang), np.zeros_like(ang), np.sin(ang)], axis=1)
        self.blur = max(3, int(h / 40) | 1)

    def draw(self, k: int, pts: np.ndarray) -> np.ndarray:
        c = self.cam.positions[k]
        period = 2 * self.TEX
        scale = self.TEX / TILE
        # the texture spans [0, period); wrap the camera's offset into it (remap wraps the rest)
        mx = self.off_x + np.float32((c[0] * scale) % period)
        mz = self.off_z + np.float32((c[2] * scale) % period)
        val = cv2.remap(self.tex, mx - 0.5, mz - 0.5, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        img = cv2.convertScaleAbs(self.base + val[..., None] * self.amp)
        self._shadows(img, k, pts)
        return img

    def _shadows(self, img: np.ndarray, k: int, pts: np.ndarray) -> None:
        h, w = img.shape[:2]
        polys = []
        for c, r, a in sorted(_blob_params(pts), key=lambda it: it[2]):  # darkest drawn last
            if a <= 0.01:
                continue
            uv, depth = self.cam.project(k, c + r * 0.8 * self.circle)
            if (depth > ZNEAR).all():
                polys.append((uv, a))
        if not polys:
            return
        m = self.blur
        lo = np.min([p.min(axis=0) for p, _ in polys], axis=0)
        hi = np.max([p.max(axis=0) for p, _ in polys], axis=0)
        x0, y0 = (np.floor(lo).astype(int) - m).clip(0, [w, h])
        x1, y1 = (np.ceil(hi).astype(int) + m + 1).clip(0, [w, h])
        if x1 <= x0 or y1 <= y0:
            return
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        for uv, a in polys:
            cv2.fillConvexPoly(mask, np.round((uv - [x0, y0]) * 16).astype(np.int32), int(255 * a),
                               cv2.LINE_AA, shift=4)
        mask = cv2.GaussianBlur(mask, (m, m), 0)
        sub = img[y0:y1, x0:x1]
        sub[:] = (sub * (1.0 - mask[..., None] / 255.0)).astype(np.uint8)


def _body_box(camera: FollowCamera, k: int, pts: np.ndarray, margin: float = 0.15) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1), not clipped to the image, that holds the body drawn in frame ``k``
    (``margin`` metres around the points covers the capsules' radii)."""
    uv, depth = camera.project(k, pts)
    pad = camera.focal * margin / max(float(depth.min()), ZNEAR)
    x0, y0 = np.floor(uv.min(axis=0) - pad).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0) + pad).astype(int)
    return int(x0), int(y0), int(x1), int(y1)


# The torso parts are drawn as one piece by the OpenCV backend (outline, fill, highlight), so the
# stacked capsules do not show their seams.
_TORSO_PARTS = {"pelvis", "belly", "waist", "chest", "shoulders", "neck"}


class _OpenCVBody:
    """Painter's-algorithm drawing of the body (no GL needed) on the shared ground."""

    name = "opencv"

    def __init__(self, camera: FollowCamera, lengths: np.ndarray, points: np.ndarray | None = None):
        self.cam = camera
        self.ground = _Ground(camera)
        light = _unit(np.array([-0.4, 1.0, 0.3]))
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


def _import_pyrender():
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


class _PyrenderBody:
    """The body in pyrender: one OffscreenRenderer for all frames, only node poses change.

    Only the body is in the GL scene; it is composited over the shared :class:`_Ground` (the
    exact y = 0 plane in the same camera, with its contact shadows): shading a full-screen
    ground quad in software GL cost ~20 ms a frame at 480x360. The renderer covers just a
    window around the body (its size is the largest box the body needs over the motion),
    moved per frame by shifting the camera's principal point, at ``SUPERSAMPLE`` times the
    resolution for anti-aliasing (OSMesa has no MSAA).
    """

    name = "pyrender"

    def __init__(self, camera: FollowCamera, lengths: np.ndarray, points: np.ndarray):
        pyrender, trimesh = _import_pyrender()
        self.cam = camera
        self.ground = _Ground(camera)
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
        ld = _unit(-1.0 * np.array([0.0, 1.0, 0.0]) + 0.55 * camera.forward + 0.45 * camera.right)
        lpose = np.eye(4)
        lpose[:3, :3] = _frame_about(-ld)  # a directional light shines along its -z
        scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=3.5), pose=lpose)
        # the render window: the largest body box over the motion (at most the image)
        boxes = np.array([_body_box(camera, k, points[k]) for k in range(len(points))])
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
                    self.rots[i] = _frame_about(d / n, None if self.rots[i] is None else self.rots[i][:, 0])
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


# ----------------------------------------------------------------------------------------------
# output writers
# ----------------------------------------------------------------------------------------------

def _write_video(path: Path, frames: Iterator[np.ndarray], fps: float, size: tuple[int, int]) -> Path:
    from .writers import open_writer

    writer, actual = open_writer(path, fps, size)
    try:
        for img in frames:
            writer.write(img)
    finally:
        writer.release()
    return actual


def _gif_durations(n: int, fps: float) -> list[int]:
    """Per-frame durations in ms, multiples of 10 (GIF stores centiseconds) without drift."""
    edges = np.round(np.arange(n + 1) / fps * 100).astype(int) * 10
    return [max(10, int(v)) for v in np.diff(edges)]


def _write_gif(path: Path, frames: Iterator[np.ndarray], fps: float, n: int) -> Path:
    try:
        from PIL import Image
    except ImportError:
        Image = None
    durations = _gif_durations(n, fps)
    if Image is not None:
        def pal(img):
            rgb = Image.fromarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
            return rgb.quantize(colors=255, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)

        it = iter(frames)
        first = pal(next(it))
        first.save(path, save_all=True, append_images=(pal(f) for f in it), duration=durations,
                   loop=0, optimize=False, disposal=1)
        return path
    try:
        import imageio
    except ImportError:
        raise PreviewError(f"{path}: writing a .gif needs Pillow or imageio; install one "
                           f"(`pip install pillow`), or write .mp4 instead") from None
    # Without Pillow, imageio writes GIFs through one of its other plugins (e.g. imageio-ffmpeg),
    # whose timing options differ: try fps, then the plugin's defaults.
    try:
        try:
            writer = imageio.get_writer(str(path), mode="I", fps=fps)
        except TypeError:
            writer = imageio.get_writer(str(path), mode="I")
    except Exception as exc:
        raise PreviewError(f"{path}: imageio cannot write a .gif here ({type(exc).__name__}: {exc}); "
                           f"install Pillow (`pip install pillow`), or write .mp4 instead") from exc
    with writer:
        for img in frames:
            writer.append_data(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return path


# ----------------------------------------------------------------------------------------------
# the clip panel
# ----------------------------------------------------------------------------------------------

def _nearest(x: np.ndarray) -> np.ndarray:
    return np.floor(x + 0.5 + 1e-9).astype(int)


class _ClipPanel:
    """Streams the clip frames needed by the output times and draws the cue on them."""

    def __init__(self, video, cue, times: np.ndarray, stride: int, size: tuple[int, int]):
        from ..cue.cue import Cue, CueError
        from ..vfe.video import VideoError, iter_frames, probe

        try:
            self.info = probe(video)
        except VideoError:
            raise
        except Exception as exc:  # pragma: no cover - OpenCV oddities
            raise PreviewError(f"{video}: cannot read the video ({type(exc).__name__}: {exc})") from exc
        info = self.info
        self.size = size
        self.idx = np.minimum(_nearest(times * info.fps), info.frame_count - 1)
        self.cue = None
        if cue is not None:
            if isinstance(cue, (str, os.PathLike)):
                cue = Cue.load(cue)
            if not isinstance(cue, Cue):
                raise PreviewError(f"cue must be a Cue or the path of a cue .npz, got {type(cue).__name__}")
            want = info.fps / stride
            if abs(cue.fps - want) > 0.01 * want:
                hint = info.fps / cue.fps
                raise CueError(f"the cue's fps ({cue.fps:g}) does not match the video's fps / stride "
                               f"({info.fps:g} / {stride} = {want:g}); pass the stride the cue was "
                               f"tracked with (stride={round(hint)}?)")
            self.cue = cue
            self.cue_idx = np.minimum(_nearest(times * info.fps / stride), cue.num_frames - 1)
            self.cue_scale = np.array([info.width / cue.size[0], info.height / cue.size[1]])
        # letterbox
        w, h = size
        s = min(w / info.width, h / info.height)
        self.scale = s
        self.dw, self.dh = max(1, int(round(info.width * s))), max(1, int(round(info.height * s)))
        self.ox, self.oy = (w - self.dw) // 2, (h - self.dh) // 2
        self.stream = iter_frames(video, frames=np.unique(self.idx).tolist(), info=info)
        self.cur_index, self.cur = -1, None

    def frame(self, k: int) -> np.ndarray:
        want = int(self.idx[k])
        while self.cur_index < want:
            try:
                self.cur_index, self.cur = next(self.stream)
            except StopIteration:  # the container over-reported its count: hold the last frame
                self.cur_index = want
                break
        w, h = self.size
        panel = np.zeros((h, w, 3), np.uint8)
        if self.cur is not None:
            interp = cv2.INTER_AREA if self.scale < 1 else cv2.INTER_LINEAR
            panel[self.oy:self.oy + self.dh, self.ox:self.ox + self.dw] = cv2.resize(self.cur, (self.dw, self.dh),
                                                                                   interpolation=interp)
        if self.cue is not None:
            from .overlay import draw_cue_frame

            c = int(self.cue_idx[k])
            pix = self.cue.joints[c] * self.cue_scale * self.scale + [self.ox, self.oy]
            panel = draw_cue_frame(panel, pix, self.cue.mask[c])
        return panel


# ----------------------------------------------------------------------------------------------
# render
# ----------------------------------------------------------------------------------------------

def _check_size(size) -> tuple[int, int]:
    try:
        items = tuple(size)
    except TypeError:
        items = ()
    ok = len(items) == 2 and all(isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))
                                 and 16 <= v <= 4096 for v in items)
    if not ok:
        raise PreviewError(f"size must be (width, height), two ints in [16, 4096], got {size!r}")
    return int(items[0]), int(items[1])


def _make_backend(backend: str, camera: FollowCamera, lengths: np.ndarray, points: np.ndarray):
    """(drawer, warning or None)."""
    global _fallback_warned
    if backend == "opencv":
        return _OpenCVBody(camera, lengths), None
    try:
        return _PyrenderBody(camera, lengths, points), None
    except Exception as exc:  # ImportError, OSError, RuntimeError, GL errors: no GL context
        reason = f"{type(exc).__name__}: {exc}".strip()
        if backend == "pyrender":
            raise PreviewError(f"backend='pyrender' cannot render ({reason}); install pyrender and "
                               f"PyOpenGL (`pip install pyrender`) and OSMesa (`apt install libosmesa6`), "
                               f"or use backend='opencv'") from exc
        msg = (f"motion preview: pyrender unavailable ({reason}); drawing with OpenCV instead "
               f"(install pyrender + PyOpenGL and OSMesa for shaded previews)")
        if not _fallback_warned:
            _fallback_warned = True
            warnings.warn(msg, RuntimeWarning, stacklevel=3)
        else:
            log.debug(msg)
        return _OpenCVBody(camera, lengths), msg


def render(motion, path, *, video=None, cue=None, size=(480, 360), backend="auto", fps=None,
           stride=1, progress: Callable[[int], object] | None = None) -> dict:
    """Writes path (.mp4/.avi/.gif). video: the input clip path (side by side; cue: a Cue or .npz path to overlay).
    backend: "auto" | "pyrender" | "opencv". Returns {"path", "backend", "frames", "size", "fps", "warning"?}.

    ``size``: (width, height) of one panel (with ``video`` the output is two panels wide;
    rounded down to even numbers for .mp4/.avi);
    ``fps``: output frame rate (default: the motion's); ``stride``: the cue's stride (cue frame c
    is video frame c * stride); ``progress``: called with 1 after each frame. ``path`` is the file
    requested; an .mp4 falls back to MJPG .avi where mp4v is not available, and the returned
    ``path`` is the file written. See the module docstring for the time alignment.
    """
    from ..motion.motion import Motion

    if not isinstance(motion, Motion):
        raise PreviewError(f"render needs an anyact_runtime.motion.motion.Motion, got {type(motion).__name__}")
    rot = np.asarray(motion.rotations)
    if rot.ndim != 4 or rot.shape[0] < 1 or np.asarray(motion.root_positions).shape[0] != rot.shape[0]:
        raise PreviewError(f"the motion is empty or malformed (rotations {rot.shape}, root_positions "
                           f"{np.asarray(motion.root_positions).shape}); nothing to render")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise PreviewError(f"{path}: unsupported output extension {path.suffix or '(none)'!r}; "
                           f"use one of {', '.join(SUFFIXES)}")
    if not path.parent.is_dir():
        raise PreviewError(f"{path}: the output folder {path.parent} does not exist")
    if backend not in BACKENDS:
        raise PreviewError(f"backend must be one of {BACKENDS}, got {backend!r}")
    w, h = _check_size(size)
    if suffix != ".gif":  # video codecs want even sizes (mp4v silently crops odd ones)
        w, h = w - w % 2, h - h % 2
    if fps is None:
        fps = motion.fps
    if isinstance(fps, (bool, np.bool_)) or not isinstance(fps, numbers.Real) or not (math.isfinite(fps) and 0 < fps <= 240):
        raise PreviewError(f"fps must be a number in (0, 240], got {fps!r}")
    fps = float(fps)
    if isinstance(stride, (bool, np.bool_)) or not isinstance(stride, numbers.Integral) or stride < 1:
        raise PreviewError(f"stride must be a positive int (the cue's video stride), got {stride!r}")
    if progress is not None and not callable(progress):
        raise PreviewError(f"progress must be callable (called with 1 per frame), got {type(progress).__name__}")
    if cue is not None and video is None:
        raise PreviewError("a cue is drawn on its video: pass video= together with cue=")

    n = max(1, int(round(motion.num_frames / motion.fps * fps)))
    times = np.arange(n) / fps
    pts_all = body_points(motion)
    pts = sample_points(pts_all, motion.fps, times)
    clip = _ClipPanel(video, cue, times, int(stride), (w, h)) if video is not None else None
    camera = FollowCamera(pts, fps, (w, h))
    lengths = np.array([np.median(np.linalg.norm(pts_all[:, b] - pts_all[:, a], axis=1)) for _, a, b, _, _ in BONES])
    drawer, warning = _make_backend(backend, camera, lengths, pts)
    out_size = (2 * w, h) if clip is not None else (w, h)

    def frames() -> Iterator[np.ndarray]:
        for k in range(n):
            img = drawer.draw(k, pts[k])
            _label(img, f"{times[k]:.2f} s")
            if clip is not None:
                img = np.concatenate([clip.frame(k), img], axis=1)
            yield img
            if progress is not None:
                progress(1)

    try:
        if suffix == ".gif":
            actual = _write_gif(path, frames(), fps, n)
        else:
            actual = _write_video(path, frames(), fps, out_size)
    finally:
        drawer.close()
    res = {"path": str(actual), "backend": drawer.name, "frames": n, "size": list(out_size), "fps": fps}
    if warning:
        res["warning"] = warning
    return res
