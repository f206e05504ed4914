"""The preview scene both backends draw (:mod:`anyact_runtime.render.preview`): the body on the 22-joint
skeleton (capsules, their colours), the following camera, the checkered ground with its blob shadows."""
from __future__ import annotations

import math

import cv2
import numpy as np

from ..geometry.camera import Camera, look_at_rotation, project
from ..geometry.smoothing import gaussian_smooth
from ..motion import skeleton as sk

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


# ----------------------------------------------------------------------------------------------
# geometry and camera (shared by both backends)
# ----------------------------------------------------------------------------------------------

def unit(v: np.ndarray) -> np.ndarray:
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

    ``camera``: the :class:`~anyact_runtime.geometry.camera.Camera` (one frame per output frame, the
    one look-at's orientation); ``positions``: (N, 3) camera centres; ``right``, ``up``, ``forward``:
    its axes (world); ``focal``: pixels; ``size``: (W, H). Pixel coordinates are continuous (the
    image spans [0, W] x [0, H]), y down, the same mapping as OpenGL's viewport.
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
        fwd = unit(fwd)
        mean = fwd.mean(axis=0)
        if np.linalg.norm(mean) < 0.3:
            mean = fwd[0] if np.linalg.norm(fwd[0]) > 0.5 else np.array([0.0, 0.0, 1.0])
        mean = unit(mean)
        side = np.array([mean[2], 0.0, -mean[0]])  # the character's left (up x forward)
        horiz = math.cos(AZIMUTH) * mean + math.sin(AZIMUTH) * side
        self.back = unit(math.cos(ELEVATION) * horiz + np.array([0.0, math.sin(ELEVATION), 0.0]))
        rot = look_at_rotation(-self.back)[0]  # rows: image right, image down, viewing axis
        self.right, self.up, self.forward = rot[0], -rot[1], rot[2]
        self.distance = self._fit_distance(points)
        self.positions = self.targets + self.distance * self.back
        self.camera = Camera(np.broadcast_to(rot, (len(self.positions), 3, 3)), -self.positions @ rot.T,
                             self.focal, self.size)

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
        """(P, 2) pixel positions and (P,) depths of world points in output frame ``k`` (points
        behind the camera stay finite: the callers test the depth)."""
        uv, depth = project(np.asarray(pts, dtype=np.float64).reshape(1, -1, 3), self.camera.frame(k),
                            clamp_depth=True)
        return uv[0], depth[0]

    def pose(self, k: int) -> np.ndarray:
        """Camera-to-world 4x4 (OpenGL convention: looks along -z, y up)."""
        return self.camera.gl_pose(k)


def frame_about(d: np.ndarray, hint: np.ndarray | None = None) -> np.ndarray:
    """A rotation whose z axis is the unit vector ``d``."""
    if hint is None or abs(float(hint @ d)) > 0.95:
        hint = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = unit(np.cross(hint, d))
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


def label(img: np.ndarray, text: str) -> None:
    h = img.shape[0]
    scale = max(0.35, h / 900)
    org = (6, h - 8)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (60, 60, 60), 1, cv2.LINE_AA)


# ----------------------------------------------------------------------------------------------
# the ground (shared by both backends)
# ----------------------------------------------------------------------------------------------

class Ground:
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


def body_box(camera: FollowCamera, k: int, pts: np.ndarray, margin: float = 0.15) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1), not clipped to the image, that holds the body drawn in frame ``k``
    (``margin`` metres around the points covers the capsules' radii)."""
    uv, depth = camera.project(k, pts)
    pad = camera.focal * margin / max(float(depth.min()), ZNEAR)
    x0, y0 = np.floor(uv.min(axis=0) - pad).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0) + pad).astype(int)
    return int(x0), int(y0), int(x1), int(y1)


