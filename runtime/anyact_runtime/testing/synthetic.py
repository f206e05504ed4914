"""Synthetic test clips with known 2D joints: a textured articulated figure rendered with OpenCV.

Any ``(F, 22, 3)`` array of world joint positions on the canonical skeleton (metres, y up; from
a mocap :class:`~anyact_runtime.motion.motion.Motion` via :func:`render_motion`, or procedural, e.g.
:func:`procedural_figure`) is filmed through a pinhole :class:`~anyact_runtime.geometry.camera.Camera`
and drawn as a simple articulated figure:

* every bone is a filled, anti-aliased **capsule** (thick limbs: thighs 8 cm radius, upper arms
  5.5 cm, ...), the torso a convex hull around shoulders and hips, the head a capsule above the
  ``Head`` joint, hands and feet short capsules;
* each part carries its own random **texture** (multi-scale blurred noise, ~1.5 cm features, with
  cylinder shading baked in) **attached to the part**: the texture is warped with the affine map
  fixed by the part's projected end points, so the pattern moves with the limb and optical flow
  has something real to follow;
* parts are painted far to near (mean camera depth; distal parts of a chain win ties at the
  joint between them), on a static textured background, optionally under static textured
  foreground **occluders** (polygons in image pixels), plus sensor noise; the clip is written
  with ``cv2.VideoWriter`` (``mp4v`` in .mp4, falling back to ``MJPG`` in .avi).

Ground truth (:class:`SyntheticClip`): the projected 10 cue joints per frame in the
:class:`~anyact_runtime.cue.cue.Cue` convention (pixels, x right, y down, continuous coordinates:
the image spans ``[0, w] x [0, h]``; the pixel with index (i, j) covers [j, j+1] x [i, i+1]),
``in_frame`` (projectable and inside the image) and ``visible`` (in frame **and** the pixel under
the joint shows one of the joint's own body parts: not hidden by an occluder or another part).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..cue.cue import Cue
from ..geometry.camera import Camera, in_image, look_at_camera, project
from ..motion.skeleton import CUE_JOINT_INDICES, CUE_JOINT_NAMES, JOINT_INDEX, NUM_JOINTS
from ..render.writers import open_writer

__all__ = ["SyntheticClip", "procedural_figure", "fit_camera", "render_clip", "render_motion",
           "DEFAULT_SIZE", "DEFAULT_FPS"]

DEFAULT_SIZE = (854, 480)
DEFAULT_FPS = 30.0
_TEX_PER_M = 400.0  # texture texels per metre of body surface
_J = JOINT_INDEX


@dataclass(frozen=True)
class _Part:
    name: str
    a: int              # joint index, or -1 - k for the k-th virtual point
    b: int
    ra: float           # radius at a, metres
    rb: float
    own: tuple[str, ...] = ()  # cue joints lying on this part
    level: int = 1      # 1 next to the torso .. 3 hands/feet: distal parts are painted on top


# Painting order: far to near by mean camera depth, with distal parts of a chain pulled this much
# nearer per level, so that connected parts keep a stable order at the joint between them
# (sorting by raw depth flips the order of, e.g., thigh and shin from frame to frame).
_LEVEL_BIAS_M = 0.06


# Virtual points (computed from the joints): 0 head top, 1/2 left/right hand tip, 3/4 toe tips.
_PARTS: tuple[_Part, ...] = (
    _Part("neck", _J["Chest"], _J["Head"], 0.05, 0.05, ("head",)),
    _Part("head", _J["Head"], -1, 0.095, 0.095, ("head",), 2),
    _Part("upperarm_l", _J["UpperArm_L"], _J["LowerArm_L"], 0.055, 0.048, ("l_elbow",)),
    _Part("forearm_l", _J["LowerArm_L"], _J["Hand_L"], 0.046, 0.038, ("l_elbow", "l_wrist"), 2),
    _Part("hand_l", _J["Hand_L"], -2, 0.04, 0.035, ("l_wrist",), 3),
    _Part("upperarm_r", _J["UpperArm_R"], _J["LowerArm_R"], 0.055, 0.048, ("r_elbow",)),
    _Part("forearm_r", _J["LowerArm_R"], _J["Hand_R"], 0.046, 0.038, ("r_elbow", "r_wrist"), 2),
    _Part("hand_r", _J["Hand_R"], -3, 0.04, 0.035, ("r_wrist",), 3),
    _Part("thigh_l", _J["UpperLeg_L"], _J["LowerLeg_L"], 0.08, 0.06, ("l_knee",)),
    _Part("shin_l", _J["LowerLeg_L"], _J["Foot_L"], 0.058, 0.045, ("l_knee", "l_ankle"), 2),
    _Part("foot_l", _J["Foot_L"], -4, 0.045, 0.035, ("l_ankle",), 3),
    _Part("thigh_r", _J["UpperLeg_R"], _J["LowerLeg_R"], 0.08, 0.06, ("r_knee",)),
    _Part("shin_r", _J["LowerLeg_R"], _J["Foot_R"], 0.058, 0.045, ("r_knee", "r_ankle"), 2),
    _Part("foot_r", _J["Foot_R"], -5, 0.045, 0.035, ("r_ankle",), 3),
)
_TORSO_ID = len(_PARTS) + 1  # part ids 1.._PARTS, torso, then occluders
_TORSO_JOINTS = (_J["UpperArm_L"], _J["UpperArm_R"], _J["UpperLeg_R"], _J["UpperLeg_L"], _J["Hips"],
                 _J["Chest"])
_TORSO_RADII = (0.07, 0.07, 0.09, 0.09, 0.1, 0.1)


@dataclass(eq=False)
class SyntheticClip:
    """A rendered clip and its ground truth.

    ``path``: the video file; ``joints`` float32 ``(F, 10, 2)`` the projected cue joints (cue
    convention, NaN where behind the camera); ``in_frame`` bool ``(F, 10)``: projectable and
    inside the image; ``visible`` bool ``(F, 10)``: in frame and not hidden; ``joints22``
    float32 ``(F, 22, 2)``: all projected skeleton joints; ``fps``; ``size`` = (w, h);
    ``camera``; ``occluders``: the occluder polygons (image pixels).
    """

    path: Path
    joints: np.ndarray
    visible: np.ndarray
    in_frame: np.ndarray
    joints22: np.ndarray
    fps: float
    size: tuple[int, int]
    camera: Camera
    occluders: list = field(default_factory=list)

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    def cue(self) -> Cue:
        """The ground-truth cue: the visible joints."""
        return Cue(joints=np.nan_to_num(self.joints), mask=self.visible, fps=self.fps, size=self.size)

    def point(self, frame: int, name: str) -> tuple[float, float]:
        x, y = self.joints[frame, CUE_JOINT_NAMES.index(name)]
        return float(x), float(y)


# ----------------------------------------------------------------------------------------------
# procedural motion and cameras
# ----------------------------------------------------------------------------------------------

def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def procedural_figure(frames: int, fps: float = DEFAULT_FPS, *, rate_hz: float = 0.5,
                      sway_m: float = 0.25, yaw_deg: float = 15.0, arm_max_deg: float = 160.0,
                      seed: int = 0) -> np.ndarray:
    """A character doing jumping jacks while swaying sideways and turning a little.

    Returns ``(frames, 22, 3)`` world joints (metres, y up, facing +z, left = +x) on the
    canonical skeleton: arms swing in the frontal plane from hanging to ``arm_max_deg`` above
    (the right arm lags a little, elbows bend), legs open and close, hips bob, the body sways
    ``sway_m`` sideways and turns ``yaw_deg`` about the vertical. ``rate_hz`` jacks per second;
    frame 0 is at rest with the arms down. ``seed`` shifts the phases of sway and lean.
    Deterministic.
    """
    if frames < 1 or not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"need frames >= 1 and fps > 0, got {frames}, {fps}")
    rng = np.random.default_rng(seed)
    ph1, ph2 = rng.uniform(0, 2 * np.pi, size=2)
    t = np.arange(frames) / fps
    w = 2 * np.pi * rate_hz
    p = 0.5 - 0.5 * np.cos(w * t)                          # 0 closed .. 1 open
    p_r = 0.5 - 0.5 * np.cos(w * t - 0.35)                 # right arm lags
    out = np.zeros((frames, NUM_JOINTS, 3))

    hips = np.stack([sway_m * np.sin(2 * np.pi * 0.13 * t + ph1), 0.91 + 0.04 * np.sin(2 * w * t),
                     0.1 * np.sin(2 * np.pi * 0.09 * t + ph2)], axis=1)
    lean = 0.06 * np.sin(2 * np.pi * 0.2 * t + ph1)        # sideways lean of the spine, rad
    up = np.stack([np.sin(lean), np.cos(lean), np.zeros_like(t)], axis=1)
    side = np.stack([np.cos(lean), -np.sin(lean), np.zeros_like(t)], axis=1)   # towards +x (left)
    fwd = np.array([0.0, 0.0, 1.0])

    def put(name, v):
        out[:, _J[name]] = v

    put("Hips", hips)
    put("joint_Root", hips * np.array([1, 0, 1]))
    put("Spine", hips + 0.16 * up)
    put("Chest", hips + 0.25 * up)
    put("Neck", hips + 0.41 * up)
    put("Head", hips + 0.475 * up + 0.02 * fwd)
    for s, side_name, pp in ((1.0, "L", p), (-1.0, "R", p_r)):
        shoulder = hips + 0.38 * up + s * 0.05 * side
        upper = hips + 0.385 * up + s * 0.18 * side
        theta = np.deg2rad(12.0) + pp * np.deg2rad(arm_max_deg - 12.0)   # 0 = hanging down
        d1 = s * np.sin(theta)[:, None] * side - np.cos(theta)[:, None] * up
        elbow = upper + 0.27 * d1 + 0.03 * fwd
        phi = np.deg2rad(25.0) - pp * np.deg2rad(15.0)
        d2 = s * np.sin(theta + phi)[:, None] * side - np.cos(theta + phi)[:, None] * up
        hand = elbow + 0.24 * _unit(d2 + 0.15 * fwd)
        put(f"Shoulder_{side_name}", shoulder)
        put(f"UpperArm_{side_name}", upper)
        put(f"LowerArm_{side_name}", elbow)
        put(f"Hand_{side_name}", hand)
        psi = np.deg2rad(4.0) + p * np.deg2rad(16.0)
        hip_j = hips - 0.065 * up + s * 0.09 * side
        leg = s * np.sin(psi)[:, None] * side - np.cos(psi)[:, None] * up
        knee = hip_j + 0.39 * _unit(leg + (0.12 + 0.1 * p)[:, None] * fwd)
        ankle = knee + 0.41 * _unit(leg - 0.05 * fwd)
        put(f"UpperLeg_{side_name}", hip_j)
        put(f"LowerLeg_{side_name}", knee)
        put(f"Foot_{side_name}", ankle)
        put(f"Toes_{side_name}", ankle + np.array([0.0, -0.06, 0.13]))

    # Turn the whole body about the vertical through the hips.
    yaw = np.deg2rad(yaw_deg) * np.sin(2 * np.pi * 0.17 * t)
    c, s_ = np.cos(yaw), np.sin(yaw)
    rel = out - hips[:, None] * np.array([1, 0, 1])
    x = c[:, None] * rel[..., 0] + s_[:, None] * rel[..., 2]
    z = -s_[:, None] * rel[..., 0] + c[:, None] * rel[..., 2]
    out = np.stack([x, rel[..., 1], z], axis=-1) + hips[:, None] * np.array([1, 0, 1])
    return out


def fit_camera(joints22: np.ndarray, size: Sequence[int] = DEFAULT_SIZE, *, yaw_deg: float = 0.0,
               pitch_deg: float = 5.0, fov_deg: float = 50.0, fill: float = 0.85,
               follow: bool = False) -> Camera:
    """A camera from direction (``yaw_deg``, ``pitch_deg``) (see :mod:`~anyact_runtime.geometry.projection`)
    with horizontal field of view ``fov_deg``.

    ``follow=False``: static, every joint of every frame inside ``fill`` of the image.
    ``follow=True``: the camera keeps its orientation and moves with the (smoothed) ``Hips``
    trajectory, framed for the largest body extent about it (for mocap takes that travel).
    The renderer's background is a fixed picture either way (a following camera therefore
    films a subject on a treadmill in front of a backdrop)."""
    j = np.asarray(joints22, dtype=np.float64)
    w, h = size
    focal = (w / 2) / math.tan(math.radians(fov_deg) / 2)
    half = fill * min(w, h) / 2 / focal
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    direction = np.array([math.cos(pitch) * math.sin(yaw), math.sin(pitch), math.cos(pitch) * math.cos(yaw)])
    if follow:
        hips = j[:, _J["Hips"]]
        k = max(1, int(round(len(hips) / 10)))
        kernel = np.ones(2 * k + 1) / (2 * k + 1)
        padded = np.pad(hips, ((k, k), (0, 0)), mode="edge")
        center = np.stack([np.convolve(padded[:, d], kernel, mode="valid") for d in range(3)], axis=1)
        # aim at the middle of the body's height, not at the hips
        mid = float(np.median((j[..., 1].max(1) + j[..., 1].min(1)) / 2 - hips[:, 1]))
        center = center + np.array([0.0, mid, 0.0])
        radius = float(np.linalg.norm(j - center[:, None], axis=-1).max())
    else:
        pts = j.reshape(-1, 3)
        center = ((pts.min(0) + pts.max(0)) / 2)[None]
        radius = float(np.linalg.norm(pts - center, axis=1).max())
    radius += 0.2  # the head above the Head joint, limb thickness
    dist = radius / math.sin(math.atan(half))
    return look_at_camera(center + dist * direction, center, 0.0, focal, (w, h))


# ----------------------------------------------------------------------------------------------
# textures
# ----------------------------------------------------------------------------------------------

def _noise_texture(rng: np.random.Generator, h: int, w: int, feature: float, base: np.ndarray,
                   contrast: float = 70.0) -> np.ndarray:
    """BGR uint8 ``(h, w, 3)``: ``base`` colour + multi-scale blurred noise (``feature`` px)."""
    acc = np.zeros((h, w), np.float32)
    for scale, amp in ((feature, 1.0), (feature * 2.5, 0.7), (feature * 7.0, 0.5)):
        n = rng.standard_normal((h, w)).astype(np.float32)
        n = cv2.GaussianBlur(n, (0, 0), scale)
        n /= max(float(n.std()), 1e-6)
        acc += amp * n
    acc /= float(acc.std()) + 1e-6
    tint = rng.uniform(0.6, 1.0, size=3).astype(np.float32)
    img = base[None, None, :].astype(np.float32) + contrast * acc[..., None] * tint
    return np.clip(img, 0, 255).astype(np.uint8)


def _background(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    img = _noise_texture(rng, h, w, 3.0, np.array([120.0, 135.0, 125.0]), contrast=45.0)
    ramp = np.linspace(0.8, 1.15, h, dtype=np.float32)[:, None, None]
    return np.clip(img.astype(np.float32) * ramp, 0, 255).astype(np.uint8)


# ----------------------------------------------------------------------------------------------
# rendering
# ----------------------------------------------------------------------------------------------

def _virtual_points(j: np.ndarray) -> np.ndarray:
    """(F, 5, 3): head top, left/right hand tip, left/right toe tip."""
    head = j[:, _J["Head"]] + 0.13 * _unit(j[:, _J["Head"]] - j[:, _J["Neck"]])
    hand_l = j[:, _J["Hand_L"]] + 0.09 * _unit(j[:, _J["Hand_L"]] - j[:, _J["LowerArm_L"]])
    hand_r = j[:, _J["Hand_R"]] + 0.09 * _unit(j[:, _J["Hand_R"]] - j[:, _J["LowerArm_R"]])
    toe_l = j[:, _J["Toes_L"]] + 0.04 * _unit(j[:, _J["Toes_L"]] - j[:, _J["Foot_L"]])
    toe_r = j[:, _J["Toes_R"]] + 0.04 * _unit(j[:, _J["Toes_R"]] - j[:, _J["Foot_R"]])
    return np.stack([head, hand_l, hand_r, toe_l, toe_r], axis=1)


def _capsule_hull(a: np.ndarray, b: np.ndarray, ra: float, rb: float, n: int = 20) -> np.ndarray:
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    circ = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    pts = np.concatenate([a + ra * circ, b + rb * circ]).astype(np.float32)
    return cv2.convexHull(pts)[:, 0]


def _paint(frame: np.ndarray, ids: np.ndarray, hull: np.ndarray, tex: np.ndarray, tex_pts: np.ndarray,
           img_pts: np.ndarray, part_id: int) -> None:
    """Warp ``tex`` (affine ``tex_pts`` -> ``img_pts``, 3 points, OpenCV pixel coordinates) into
    the convex polygon ``hull`` of ``frame``, anti-aliased, and stamp ``part_id`` into ``ids``."""
    h, w = frame.shape[:2]
    x0, y0 = np.floor(hull.min(0)).astype(int) - 2
    x1, y1 = np.ceil(hull.max(0)).astype(int) + 3
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return
    bw, bh = x1 - x0, y1 - y0
    mask = np.zeros((bh, bw), np.uint8)
    shift = 4
    poly = np.round((hull - [x0, y0]) * (1 << shift)).astype(np.int32)
    cv2.fillConvexPoly(mask, poly, 255, cv2.LINE_AA, shift)
    m = cv2.getAffineTransform(tex_pts.astype(np.float32), (img_pts - [x0, y0]).astype(np.float32))
    patch = cv2.warpAffine(tex, m, (bw, bh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    alpha = (mask.astype(np.float32) / 255.0)[..., None]
    roi = frame[y0:y1, x0:x1]
    roi[:] = (roi * (1.0 - alpha) + patch * alpha + 0.5).astype(np.uint8)
    ids[y0:y1, x0:x1][mask >= 128] = part_id


def render_clip(joints22: np.ndarray, path: str | Path, *, camera: Camera | None = None,
                fps: float = DEFAULT_FPS, size: Sequence[int] = DEFAULT_SIZE,
                occluders: Sequence[np.ndarray] = (), noise_sigma: float = 2.0, thickness: float = 1.0,
                seed: int = 0) -> SyntheticClip:
    """Render ``joints22`` ``(F, 22, 3)`` (metres, y up) as a textured figure and write the clip.

    ``camera``: default :func:`fit_camera` (a static frontal camera keeping the figure in view);
    ``fps``: frame rate of the written clip (one joints frame per video frame); ``size``:
    (width, height); ``occluders``: static foreground polygons ``(K, 2)`` in image pixels
    (continuous coordinates) drawn over the figure with their own texture; ``noise_sigma``:
    sensor noise (grey levels; i.i.d. uniform integers of about this standard deviation);
    ``thickness`` scales every limb radius; ``seed`` fixes
    textures and noise. Returns the :class:`SyntheticClip` (the written path may differ in its
    suffix if the mp4v codec is not available, see :func:`open_writer`).
    """
    j3 = np.asarray(joints22, dtype=np.float64)
    if j3.ndim != 3 or j3.shape[1:] != (NUM_JOINTS, 3) or j3.shape[0] < 1:
        raise ValueError(f"joints22 must have shape (F, {NUM_JOINTS}, 3), got {j3.shape}")
    if not np.isfinite(j3).all():
        raise ValueError("joints22 contains NaN/inf")
    w, h = (int(v) for v in size)
    if camera is None:
        camera = fit_camera(j3, (w, h))
    if tuple(camera.size) != (w, h):
        raise ValueError(f"camera size {camera.size} differs from the clip size {(w, h)}")
    rng = np.random.default_rng(seed)
    n = j3.shape[0]

    virt = _virtual_points(j3)
    uv_all, depth_all = project(np.concatenate([j3, virt], axis=1), camera)  # (F, 27, 2)
    uv22, uvv = uv_all[:, :NUM_JOINTS], uv_all[:, NUM_JOINTS:]
    d22, dv = depth_all[:, :NUM_JOINTS], depth_all[:, NUM_JOINTS:]
    cue_idx = list(CUE_JOINT_INDICES)
    gt = uv22[:, cue_idx]
    in_frame = in_image(gt, (w, h))

    # textures, one per part, sized in texels per metre of the part
    def part_texture(length_m: float, radius_m: float) -> np.ndarray:
        tw = int(math.ceil((length_m + 2 * radius_m + 0.1) * _TEX_PER_M))
        th = int(math.ceil((2 * radius_m + 0.04) * _TEX_PER_M))
        tex = _noise_texture(rng, th, tw, 0.015 * _TEX_PER_M / 2.5, rng.uniform(60, 200, size=3), 55.0)
        v = (np.arange(th, dtype=np.float32) - th / 2) / (radius_m * _TEX_PER_M)
        shade = 0.65 + 0.35 * np.sqrt(np.clip(1.0 - v ** 2, 0.0, 1.0))
        return np.clip(tex * shade[:, None, None], 0, 255).astype(np.uint8)

    def point(k: int, f: int) -> tuple[np.ndarray, float]:
        return (uv22[f, k], d22[f, k]) if k >= 0 else (uvv[f, -1 - k], dv[f, -1 - k])

    def point3(k: int) -> np.ndarray:
        return j3[:, k] if k >= 0 else virt[:, -1 - k]

    textures, lengths = [], []
    for part in _PARTS:
        length = float(np.median(np.linalg.norm(point3(part.a) - point3(part.b), axis=-1)))
        lengths.append(length)
        textures.append(part_texture(length, max(part.ra, part.rb) * thickness))
    torso_tex = _noise_texture(rng, int(0.9 * _TEX_PER_M), int(0.9 * _TEX_PER_M), 0.015 * _TEX_PER_M / 2.5,
                               rng.uniform(60, 200, size=3), 55.0)
    background = _background(rng, w, h)
    occ = [np.asarray(o, dtype=np.float64).reshape(-1, 2) for o in occluders]
    occ_tex = [_noise_texture(rng, h, w, 4.0, rng.uniform(40, 220, size=3), 50.0) for _ in occ]
    ident = np.array([[0, 0], [1, 0], [0, 1]], np.float64)
    noise_k = 0
    while noise_sigma > 0 and math.sqrt(noise_k * (noise_k + 1) / 3.0) < noise_sigma:
        noise_k += 1
    offset = np.full((h, w, 3), noise_k, np.uint8)

    writer, out_path = open_writer(path, fps, (w, h))
    visible = np.zeros_like(in_frame)
    own = {name: {i + 1 for i, p in enumerate(_PARTS) if name in p.own} for name in CUE_JOINT_NAMES}
    # the pelvis centre is surrounded by the torso and the tops of the thighs
    own["root"] = {_TORSO_ID} | {i + 1 for i, p in enumerate(_PARTS) if p.name.startswith("thigh")}
    try:
        for f in range(n):
            frame = background.copy()
            ids = np.zeros((h, w), np.uint8)
            items = []
            for i, part in enumerate(_PARTS):
                (a, da), (b, db) = point(part.a, f), point(part.b, f)
                if not (np.isfinite(a).all() and np.isfinite(b).all()):
                    continue
                items.append(((da + db) / 2 - _LEVEL_BIAS_M * part.level, i))
            items.append((float(d22[f, list(_TORSO_JOINTS)].mean()), -1))
            for _, i in sorted(items, key=lambda it: -it[0]):
                if i == -1:
                    pts = uv22[f, list(_TORSO_JOINTS)] - 0.5
                    ds = d22[f, list(_TORSO_JOINTS)]
                    if not np.isfinite(pts).all():
                        continue
                    hull = np.concatenate([_capsule_hull(p, p, camera.focal * r / d, camera.focal * r / d)
                                           for p, r, d in zip(pts, _TORSO_RADII, ds)])
                    hull = cv2.convexHull(hull.astype(np.float32))[:, 0]
                    hips, neck, sh = (uv22[f, _J[k]] - 0.5 for k in ("Hips", "Neck", "UpperArm_L"))
                    c = 0.45 * _TEX_PER_M
                    tex_pts = np.array([[c, c], [c, c - 0.41 * _TEX_PER_M], [c + 0.18 * _TEX_PER_M,
                                                                                c - 0.385 * _TEX_PER_M]])
                    _paint(frame, ids, hull, torso_tex, tex_pts, np.stack([hips, neck, sh]), _TORSO_ID)
                    continue
                part = _PARTS[i]
                (a, da), (b, db) = point(part.a, f), point(part.b, f)
                a, b = a - 0.5, b - 0.5
                ra = camera.focal * part.ra * thickness / da
                rb = camera.focal * part.rb * thickness / db
                hull = _capsule_hull(a, b, ra, rb)
                axis = b - a
                length_px = float(np.linalg.norm(axis))
                nrm = np.array([-axis[1], axis[0]]) / length_px if length_px > 1e-6 else np.array([0.0, 1.0])
                tex = textures[i]
                th = tex.shape[0]
                r_m = max(part.ra, part.rb) * thickness
                pad = (r_m + 0.05) * _TEX_PER_M
                tex_pts = np.array([[pad, th / 2], [pad + lengths[i] * _TEX_PER_M, th / 2],
                                    [pad, th / 2 + r_m * _TEX_PER_M]])
                img_pts = np.stack([a, b, a + nrm * ra * (r_m / (part.ra * thickness))])
                _paint(frame, ids, hull, tex, tex_pts, img_pts, i + 1)
            for k, (poly, tex) in enumerate(zip(occ, occ_tex)):
                hull = cv2.convexHull((poly - 0.5).astype(np.float32))[:, 0]
                _paint(frame, ids, hull, tex, ident, ident, 200 + k)
            # ground-truth visibility: the pixel under the joint shows one of its own parts
            for jj, name in enumerate(CUE_JOINT_NAMES):
                if in_frame[f, jj]:
                    x, y = gt[f, jj]
                    px, py = min(int(x), w - 1), min(int(y), h - 1)
                    visible[f, jj] = int(ids[py, px]) in own[name]
            if noise_k > 0:  # uniform integer noise in [-k, k] (std ~ noise_sigma), saturated
                frame = cv2.subtract(cv2.add(frame, rng.integers(0, 2 * noise_k + 1, frame.shape,
                                                                  dtype=np.uint8)), offset)
            writer.write(frame)
    finally:
        writer.release()
    return SyntheticClip(path=out_path, joints=gt.astype(np.float32), visible=visible, in_frame=in_frame,
                         joints22=uv22.astype(np.float32), fps=float(fps), size=(w, h), camera=camera,
                         occluders=occ)


def render_motion(motion, path: str | Path, *, fps: float = DEFAULT_FPS, **kwargs) -> SyntheticClip:
    """Render a :class:`~anyact_runtime.motion.motion.Motion` (e.g. ``Motion.load_bvh(...)``) resampled
    to ``fps``; ``kwargs`` go to :func:`render_clip`."""
    m = motion.resample(fps) if abs(motion.fps - fps) > 1e-9 else motion
    return render_clip(m.joints(), path, fps=fps, **kwargs)
