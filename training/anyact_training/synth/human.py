"""Synthetic keypoint images: the human figure (capsule body, clothes, hair) posed by 22 mocap joints."""
from __future__ import annotations

import math

import numpy as np

from anyact_runtime.cue.keypoint_sets import COCO17
from anyact_runtime.motion.rotations import axis_angle_matrix, frame_from_lateral_up, unit_vector
from anyact_runtime.motion.skeleton import JOINT_NAMES, NUM_JOINTS

from .figures import (
    HAIR,
    SKIN_TONES,
    SLOT_CLOTH,
    SLOT_HARD,
    SLOT_SKIN,
    Figure,
    Part,
    capsule_part,
    ellipsoid_part,
    jitter_colour,
    make_pattern,
    random_colour,
    sphere_part,
)

__all__ = ["human_figure"]

# ----------------------------------------------------------------------------------------------
# the human figure
# ----------------------------------------------------------------------------------------------

def human_figure(joints22: np.ndarray, rng: np.random.Generator) -> Figure:
    """A clothed capsule body on the (22, 3) world joints and its COCO-17 keypoints."""
    j0 = np.asarray(joints22, dtype=np.float64)
    if j0.shape != (NUM_JOINTS, 3) or not np.isfinite(j0).all():
        raise ValueError(f"joints22 must be a finite ({NUM_JOINTS}, 3) array, got {j0.shape}")
    # Body scale: the joints are the mocap's (so that keypoints are exactly the given joints), the
    # flesh around them is scaled: overall (sc), limb thickness (th), torso girth (tw), head (hs).
    sc = rng.uniform(0.85, 1.15)
    th = rng.uniform(0.85, 1.15)
    tw = th * rng.uniform(0.9, 1.15)
    hs = rng.uniform(0.92, 1.08)
    J = {n: j0[i] for i, n in enumerate(JOINT_NAMES)}
    t = th * sc
    skin = jitter_colour(rng, SKIN_TONES[rng.integers(len(SKIN_TONES))], 0.03)
    top = random_colour(rng)
    bottom = random_colour(rng, val=(0.1, 0.8)) if rng.random() < 0.75 else jitter_colour(
        rng, [0.2, 0.25, 0.45])
    shoes = random_colour(rng, sat=(0.0, 0.6), val=(0.05, 0.7))
    hair = jitter_colour(rng, HAIR[rng.integers(len(HAIR))], 0.03)
    long_sleeves, long_pants = rng.random() < 0.5, rng.random() < 0.7
    bare_chest = rng.random() < 0.04
    if bare_chest:
        top = skin
    parts: list[Part] = []

    def cap(a, b, ra, rb, rgb, slot, **kw):
        parts.append(capsule_part(a, b, ra * t, rb * t, rgb, slot, **kw))

    # torso frames
    lat_s = J["UpperArm_L"] - J["UpperArm_R"]
    lat_h = J["UpperLeg_L"] - J["UpperLeg_R"]
    chest_r = frame_from_lateral_up(lat_s, J["Neck"] - J["Chest"])
    abd_r = frame_from_lateral_up(lat_s + lat_h, J["Chest"] - J["Spine"])
    pel_r = frame_from_lateral_up(lat_h, J["Spine"] - J["Hips"])
    half_s = 0.5 * np.linalg.norm(lat_s)
    half_h = 0.5 * np.linalg.norm(lat_h)
    g = tw * sc
    chest_c = J["Chest"] + 0.5 * (J["Neck"] - J["Chest"])
    parts.append(ellipsoid_part(chest_c, chest_r, (max(half_s * 0.95 + 0.045 * t, 0.1 * g), 0.135 * sc, 0.105 * g),
                            top, SLOT_CLOTH, coat=True, tag="top", fine=True))
    parts.append(ellipsoid_part(J["Spine"] + 0.3 * (J["Chest"] - J["Spine"]), abd_r, (0.135 * g, 0.15 * sc, 0.098 * g),
                            top, SLOT_CLOTH, coat=True, tag="top", fine=True))
    parts.append(ellipsoid_part(J["Hips"] - 0.02 * sc * pel_r[:, 1], pel_r, (half_h + 0.085 * g, 0.12 * sc, 0.105 * g),
                            bottom, SLOT_CLOTH, coat=True, tag="bottom", fine=True))
    # arms
    for s in ("L", "R"):
        sh, ua, la, ha = J[f"Shoulder_{s}"], J[f"UpperArm_{s}"], J[f"LowerArm_{s}"], J[f"Hand_{s}"]
        cap(sh, ua, 0.055, 0.056, top, SLOT_CLOTH, coat=True, tag="top")
        cap(ua, la, 0.052, 0.045, top, SLOT_CLOTH, coat=True, tag="top")
        fore = top if long_sleeves and not bare_chest else skin
        cap(la, ha, 0.042, 0.034, fore, SLOT_CLOTH if fore is top else SLOT_SKIN, coat=fore is top, tag="top")
        d = unit_vector(ha - la)
        cap(ha, ha + 0.075 * sc * d, 0.036, 0.031, skin, SLOT_SKIN)
        # legs
        ul, ll, ft, to = J[f"UpperLeg_{s}"], J[f"LowerLeg_{s}"], J[f"Foot_{s}"], J[f"Toes_{s}"]
        cap(ul, ll, 0.08, 0.058, bottom, SLOT_CLOTH, coat=True, tag="bottom")
        shin = bottom if long_pants else skin
        cap(ll, ft, 0.055, 0.043, shin, SLOT_CLOTH if long_pants else SLOT_SKIN, coat=long_pants, tag="bottom")
        fd = unit_vector(to - ft)
        heel = ft + 0.072 * sc * unit_vector(ft - ll) - 0.01 * sc * fd
        cap(heel, to + 0.04 * sc * fd, 0.042, 0.036, shoes, SLOT_HARD)
    # neck and head
    up_h = unit_vector(J["Head"] - J["Neck"])
    hb = frame_from_lateral_up(lat_s, up_h)
    yaw_j, pitch_j = rng.normal(0, 0.25), rng.normal(0, 0.15)
    hb = axis_angle_matrix(hb[:, 1], yaw_j) @ axis_angle_matrix(hb[:, 0], -pitch_j) @ hb
    lat, up, fwd = hb[:, 0], hb[:, 1], hb[:, 2]
    k = sc * hs
    centre = J["Head"] + 0.11 * k * up + 0.025 * k * fwd
    axes = np.array([0.08, 0.112, 0.098]) * k
    cap(J["Neck"] - 0.02 * sc * up, J["Head"] + 0.04 * sc * up, 0.052, 0.05, skin, SLOT_SKIN)
    parts.append(ellipsoid_part(centre, hb, axes, skin, SLOT_SKIN, fine=True))

    def surf(x, y):   # point on the front of the head ellipsoid at lateral x, height y (head frame)
        zz = axes[2] * math.sqrt(max(1e-4, 1 - (x / axes[0]) ** 2 - (y / axes[1]) ** 2))
        return centre + x * lat + y * up + zz * fwd

    eye_l, eye_r = surf(0.035 * k, 0.012 * k), surf(-0.035 * k, 0.012 * k)
    nose_base = surf(0.0, -0.025 * k)
    nose = nose_base + 0.016 * k * fwd
    ear_l = centre + axes[0] * lat - 0.01 * k * fwd
    ear_r = centre - axes[0] * lat - 0.01 * k * fwd
    dark = np.array([0.05, 0.04, 0.04])
    for e in (eye_l, eye_r):
        parts.append(sphere_part(e - 0.006 * k * fwd, 0.011 * k, dark, SLOT_HARD))
    parts.append(sphere_part(nose_base + 0.002 * k * fwd, 0.017 * k, skin * 0.95, SLOT_SKIN))
    for e, s in ((ear_l, 1), (ear_r, -1)):
        parts.append(ellipsoid_part(e - 0.004 * k * s * lat, hb, (0.012 * k, 0.028 * k, 0.018 * k), skin, SLOT_SKIN))
    if rng.random() < 0.9:
        hc = centre + rng.uniform(0.015, 0.035) * k * up - rng.uniform(0.015, 0.035) * k * fwd
        parts.append(ellipsoid_part(hc, hb, axes * rng.uniform(1.03, 1.08), hair, SLOT_HARD, fine=True))

    kp = {"nose": nose, "l_eye": eye_l, "r_eye": eye_r, "l_ear": ear_l, "r_ear": ear_r}
    rad = {"nose": 0.015, "l_eye": 0.015, "r_eye": 0.015, "l_ear": 0.03, "r_ear": 0.03}   # surface points
    for side, s in (("l", "L"), ("r", "R")):
        kp[f"{side}_shoulder"], rad[f"{side}_shoulder"] = J[f"UpperArm_{s}"], 0.07 * t
        kp[f"{side}_elbow"], rad[f"{side}_elbow"] = J[f"LowerArm_{s}"], 0.048 * t
        kp[f"{side}_wrist"], rad[f"{side}_wrist"] = J[f"Hand_{s}"], 0.038 * t
        kp[f"{side}_hip"], rad[f"{side}_hip"] = J[f"UpperLeg_{s}"], 0.1 * g
        kp[f"{side}_knee"], rad[f"{side}_knee"] = J[f"LowerLeg_{s}"], 0.06 * t
        kp[f"{side}_ankle"], rad[f"{side}_ankle"] = J[f"Foot_{s}"], 0.048 * t

    pts = np.array([p for p in J.values()])
    stripes = make_pattern(rng, ("stripes",), 1.0, np.stack([pts.min(0), pts.max(0)]), top) \
        if rng.random() < 0.25 else None

    def pattern(v, n, tag, rgb):   # clothes: stripes on the top sometimes, mild shading noise
        out = stripes(v, n, tag, rgb) if (stripes is not None and tag == "top") else np.broadcast_to(rgb, v.shape)
        wob = 1.0 + 0.06 * np.sin(v @ np.array([23.0, 31.0, 17.0]) + len(tag))
        return np.clip(out * wob[:, None], 0, 1)

    return Figure(parts, np.array([kp[n] for n in COCO17]), np.array([rad[n] for n in COCO17]),
                  pattern, "human", "human")
