"""Augmentation (:mod:`anyact_training.data.augment`), cue level (3D joints before projection): limb
scales, crouch, arms to the ground, head forward, their random draw, and the condition_data hook
(:func:`augmented_views`)."""
from __future__ import annotations

import numpy as np

from anyact_runtime.cue.cue import CUE_FPS, normalized
from anyact_runtime.geometry.projection import AugmentParams, CameraParams, project_cue
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.features import facing_angles

from .augment import check_joints, check_rng, check_strength

__all__ = [
    "LIMB_SCALE_PROB", "ARM_SCALE", "LEG_SCALE", "NECK_SCALE", "LIMB_ASYMMETRY",
    "CROUCH_PROB", "ARMS_TO_GROUND_PROB", "HEAD_FORWARD_PROB", "DISTORTION_STRENGTH",
    "ARMS_TO_GROUND_REACH", "HEAD_FORWARD_DISTANCE",
    "draw_limb_scales", "scale_limbs", "limb_scale_3d", "crouch_root", "arms_to_ground", "head_forward",
    "random_cue_augment", "augmented_views",
]


# ---- cue level ------------------------------------------------------------------------------
LIMB_SCALE_PROB = 0.3
ARM_SCALE = (0.5, 1.3)              # forelimbs: upper arm + forearm
LEG_SCALE = (0.8, 1.6)              # hind limbs: thigh + shin + foot
NECK_SCALE = (1.0, 2.0)             # chest -> neck -> head
LIMB_ASYMMETRY = 0.1                # each side: shared scale x U(1 - a, 1 + a), clipped to the range
CROUCH_PROB = 0.15
ARMS_TO_GROUND_PROB = 0.15
HEAD_FORWARD_PROB = 0.15
DISTORTION_STRENGTH = (0.3, 1.0)
ARMS_TO_GROUND_REACH = 0.3          # wrist lands this fraction of the shoulder height in front
HEAD_FORWARD_DISTANCE = 1.0         # head shift at strength 1, in mean hips-head distances

_J = sk.JOINT_INDEX


# ==============================================================================================
# cue level (3D joints before projection)
# ==============================================================================================

# The bone ending at each joint that each limb scale multiplies.
_LIMB_BONES = {
    "arm_L": ("LowerArm_L", "Hand_L"), "arm_R": ("LowerArm_R", "Hand_R"),
    "leg_L": ("LowerLeg_L", "Foot_L", "Toes_L"), "leg_R": ("LowerLeg_R", "Foot_R", "Toes_R"),
    "neck": ("Neck", "Head"),
}
_LIMB_RANGES = {"arm_L": ARM_SCALE, "arm_R": ARM_SCALE, "leg_L": LEG_SCALE, "leg_R": LEG_SCALE,
                "neck": NECK_SCALE}


def draw_limb_scales(rng: np.random.Generator) -> dict[str, float]:
    """Draw the scales of :func:`limb_scale_3d`: one arm scale in :data:`ARM_SCALE`, one leg
    scale in :data:`LEG_SCALE`, one neck scale in :data:`NECK_SCALE`; each side's arm and leg is
    the shared scale times U(1 - a, 1 + a), a = :data:`LIMB_ASYMMETRY`, clipped to the range.
    Returns ``{"arm_L", "arm_R", "leg_L", "leg_R", "neck"}`` -> factor. 7 draws."""
    check_rng(rng)
    arm, leg, neck = rng.uniform(*ARM_SCALE), rng.uniform(*LEG_SCALE), rng.uniform(*NECK_SCALE)
    side = rng.uniform(1.0 - LIMB_ASYMMETRY, 1.0 + LIMB_ASYMMETRY, size=4)
    return {"arm_L": float(np.clip(arm * side[0], *ARM_SCALE)), "arm_R": float(np.clip(arm * side[1], *ARM_SCALE)),
            "leg_L": float(np.clip(leg * side[2], *LEG_SCALE)), "leg_R": float(np.clip(leg * side[3], *LEG_SCALE)),
            "neck": float(neck)}


def scale_limbs(joints22: np.ndarray, scales: dict[str, float]) -> np.ndarray:
    """Scale bone vectors limb by limb, along each chain from the root, so connectivity holds.

    ``scales`` maps any of ``arm_L/arm_R`` (upper arm + forearm: the bones ending at LowerArm,
    Hand), ``leg_L/leg_R`` (thigh, shin, foot: ending at LowerLeg, Foot, Toes) and ``neck``
    (chest -> neck -> head: ending at Neck, Head) to a factor > 0 (missing = 1). Every joint is
    moved by its parent's displacement plus ``(s - 1)`` times its own bone vector, so scaled bones
    get exactly ``s`` times their length, every other bone keeps its vector, and joint_Root,
    Hips, the spine, the shoulders and the hip joints stay where they are (bit-exact).
    """
    x = check_joints(joints22, "scale_limbs")
    if not isinstance(scales, dict):
        raise TypeError(f"scale_limbs: scales must be a dict like draw_limb_scales() returns, got {type(scales).__name__}")
    unknown = sorted(set(scales) - set(_LIMB_BONES))
    if unknown:
        raise ValueError(f"scale_limbs: unknown limb(s) {unknown}; expected some of {sorted(_LIMB_BONES)}")
    factor = np.ones(sk.NUM_JOINTS)
    for limb, value in scales.items():
        v = float(value)
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"scale_limbs: scale of {limb!r} must be a finite number > 0, got {value!r}")
        for name in _LIMB_BONES[limb]:
            factor[_J[name]] = v
    disp = np.zeros_like(x)
    for j, p in enumerate(sk.PARENTS):
        if p < 0:
            continue
        disp[:, j] = disp[:, p]
        if factor[j] != 1.0:
            disp[:, j] += (factor[j] - 1.0) * (x[:, j] - x[:, p])
    return x + disp


def limb_scale_3d(joints22: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Non-human proportions: :func:`scale_limbs` with :func:`draw_limb_scales` (arms 0.5-1.3x,
    legs 0.8-1.6x, neck + head 1-2x, small left/right asymmetry). Returns ``(F, 22, 3)``."""
    x = check_joints(joints22, "limb_scale_3d")
    return scale_limbs(x, draw_limb_scales(rng))


def _forward(joints: np.ndarray) -> np.ndarray:
    """(F, 3) unit horizontal body-forward directions (features.facing_angles)."""
    th = facing_angles(joints)
    return np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], axis=1)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12), n[..., 0]


def crouch_root(joints22: np.ndarray, strength: float) -> np.ndarray:
    """Lower the hips toward the knees, feet planted: a crouching or squat-legged character.

    Per frame, ``d = strength * max(hips_y - mean knee y, 0)``: Hips and everything above it
    (spine, head, arms) and the hip joints move straight down by ``d``; joint_Root (the ground
    point), Foot and Toes stay; each knee is re-solved by two-bone IK so thigh and shin keep
    their lengths, bending in the knee's current bend plane (forward for a straight leg).
    ``strength`` in [0, 1]; 0 returns the joints unchanged.
    """
    x = check_joints(joints22, "crouch_root")
    s = check_strength(strength, "crouch_root")
    out = x.copy()
    if s == 0.0:
        return out
    knees = [_J["LowerLeg_L"], _J["LowerLeg_R"]]
    d = s * np.maximum(x[:, _J["Hips"], 1] - x[:, knees, 1].mean(1), 0.0)
    moved = [j for j in range(1, sk.NUM_JOINTS)
             if j not in knees and j not in (_J["Foot_L"], _J["Toes_L"], _J["Foot_R"], _J["Toes_R"])]
    out[:, moved, 1] -= d[:, None]
    fwd = _forward(x)
    for side in "LR":
        h0, k0, a = x[:, _J[f"UpperLeg_{side}"]], x[:, _J[f"LowerLeg_{side}"]], x[:, _J[f"Foot_{side}"]]
        h = out[:, _J[f"UpperLeg_{side}"]]
        l1 = np.linalg.norm(k0 - h0, axis=-1)
        l2 = np.linalg.norm(a - k0, axis=-1)
        axis, dist = _unit(a - h)
        dist = np.clip(dist, np.abs(l1 - l2) + 1e-9, l1 + l2)
        bend = (k0 - h0) - ((k0 - h0) * axis).sum(-1, keepdims=True) * axis
        fallback = fwd - (fwd * axis).sum(-1, keepdims=True) * axis
        bend = np.where(np.linalg.norm(bend, axis=-1, keepdims=True) > 1e-6, bend, fallback)
        bend, _ = _unit(bend)
        along = (l1 ** 2 - l2 ** 2 + dist ** 2) / (2.0 * dist)
        across = np.sqrt(np.maximum(l1 ** 2 - along ** 2, 0.0))
        out[:, _J[f"LowerLeg_{side}"]] = h + along[:, None] * axis + across[:, None] * bend
    return out


def arms_to_ground(joints22: np.ndarray, strength: float) -> np.ndarray:
    """Move the elbows and wrists toward front legs that reach the floor.

    The target arm is straight, from the shoulder joint (UpperArm) to a wrist on the floor
    (the lowest foot/toe height over the sequence) :data:`ARMS_TO_GROUND_REACH` x the shoulder's
    height above it in front of the shoulder (body forward from the hips and shoulders); the
    target elbow divides it like the arm's upper/fore lengths. Elbow and wrist move linearly
    toward their targets by ``strength`` in [0, 1] (1 = on the target, the wrist on the floor).
    Only LowerArm and Hand joints change.
    """
    x = check_joints(joints22, "arms_to_ground")
    s = check_strength(strength, "arms_to_ground")
    out = x.copy()
    if s == 0.0:
        return out
    floor = float(x[:, list(sk.FOOT_JOINTS), 1].min())
    fwd = _forward(x)
    for side in "LR":
        sh, el, wr = (x[:, _J[f"{n}_{side}"]] for n in ("UpperArm", "LowerArm", "Hand"))
        height = np.maximum(sh[:, 1] - floor, 0.0)
        wrist_t = sh + ARMS_TO_GROUND_REACH * height[:, None] * fwd
        wrist_t[:, 1] = floor
        l1 = np.linalg.norm(el - sh, axis=-1)
        l2 = np.linalg.norm(wr - el, axis=-1)
        ratio = l1 / np.maximum(l1 + l2, 1e-12)
        elbow_t = sh + ratio[:, None] * (wrist_t - sh)
        out[:, _J[f"LowerArm_{side}"]] = el + s * (elbow_t - el)
        out[:, _J[f"Hand_{side}"]] = wr + s * (wrist_t - wr)
    return out


def head_forward(joints22: np.ndarray, strength: float) -> np.ndarray:
    """Put the head far forward of the root, like a quadruped's or a bird's.

    The head moves horizontally along the body's forward direction by ``strength`` x
    :data:`HEAD_FORWARD_DISTANCE` x the mean hips-head distance of the sequence, the neck by half
    of that (the head stays above the neck's line); nothing else moves. ``strength`` in [0, 1].
    """
    x = check_joints(joints22, "head_forward")
    s = check_strength(strength, "head_forward")
    out = x.copy()
    if s == 0.0:
        return out
    reach = float(np.linalg.norm(x[:, _J["Head"]] - x[:, _J["Hips"]], axis=-1).mean())
    shift = (s * HEAD_FORWARD_DISTANCE * reach) * _forward(x)
    out[:, _J["Head"]] += shift
    out[:, _J["Neck"]] += 0.5 * shift
    return out


def random_cue_augment(joints22: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Apply each cue-level augmentation with its probability, in this order: limb scaling
    (:data:`LIMB_SCALE_PROB`), :func:`crouch_root` (:data:`CROUCH_PROB`), :func:`arms_to_ground`
    (:data:`ARMS_TO_GROUND_PROB`), :func:`head_forward` (:data:`HEAD_FORWARD_PROB`), each
    distortion with a strength uniform in :data:`DISTORTION_STRENGTH`.

    Returns the joints ``(F, 22, 3)`` and ``{"limb_scale": scales dict or None, "crouch_root":
    strength or None, "arms_to_ground": ..., "head_forward": ...}``. 14 draws, always.
    """
    x = check_joints(joints22, "random_cue_augment")
    check_rng(rng)
    u = rng.random(4)
    scales = draw_limb_scales(rng)
    strengths = rng.uniform(*DISTORTION_STRENGTH, size=3)
    applied: dict = {"limb_scale": None, "crouch_root": None, "arms_to_ground": None, "head_forward": None}
    out = x.copy()
    if u[0] < LIMB_SCALE_PROB:
        out = scale_limbs(out, scales)
        applied["limb_scale"] = scales
    for k, (name, prob, fn) in enumerate((("crouch_root", CROUCH_PROB, crouch_root),
                                          ("arms_to_ground", ARMS_TO_GROUND_PROB, arms_to_ground),
                                          ("head_forward", HEAD_FORWARD_PROB, head_forward))):
        if u[k + 1] < prob:
            out = fn(out, strengths[k])
            applied[name] = float(strengths[k])
    return out, applied


# ==============================================================================================
# the condition_data hook
# ==============================================================================================

def augmented_views(joints22: np.ndarray, fps: float, rng: np.random.Generator, views: int,
                    camera: CameraParams = CameraParams(), augment: AugmentParams = AugmentParams(),
                    *, cue_augment: bool = True, return_info: bool = False):
    """``local2d`` of ``condition_data.take_conditions`` with the cue-level augmentation.

    For each of ``views`` views: :func:`random_cue_augment` on ``joints22`` (skipped, with no
    draws, when ``cue_augment`` is False: the output is then identical to take_conditions'
    ``local2d`` for the same ``rng`` state), then ``project_cue(joints, fps, rng,
    camera_params=camera, augment=augment)`` and ``cue.normalized``; row layout 10 x 2 joints then
    the 10 mask values. ``fps`` must be the model rate (20): the rows are frame-aligned with the
    take's features (ValueError otherwise). Returns float32 ``(views, F, 30)``, and the list of
    per-view :func:`random_cue_augment` dicts too if ``return_info``.
    """
    x = check_joints(joints22, "augmented_views")
    check_rng(rng)
    try:
        fps_value = float(fps)
    except (TypeError, ValueError):
        raise ValueError(f"augmented_views: fps must be a number, got {fps!r}") from None
    if abs(fps_value - CUE_FPS) > 1e-6:
        raise ValueError(f"augmented_views: fps must be the model rate {CUE_FPS:g} (the views are frame-aligned "
                         f"with the 20 fps features), got {fps!r}; resample the motion first")
    if isinstance(views, bool) or not isinstance(views, (int, np.integer)) or views < 1:
        raise ValueError(f"augmented_views: views must be an int >= 1, got {views!r}")
    f = x.shape[0]
    out = np.zeros((int(views), f, 30), np.float32)
    infos = []
    for k in range(int(views)):
        if cue_augment:
            j3, info = random_cue_augment(x, rng)
        else:
            j3, info = x, {}
        cue = project_cue(j3, fps_value, rng, camera_params=camera, augment=augment)
        j2, m2 = normalized(cue)
        if len(j2) != f:  # cannot happen at 20 fps; guards the frame alignment
            raise RuntimeError(f"augmented_views: normalised cue has {len(j2)} frames, expected {f}")
        out[k, :, :20] = j2.reshape(f, 20)
        out[k, :, 20:] = m2
        infos.append(info)
    return (out, infos) if return_info else out
