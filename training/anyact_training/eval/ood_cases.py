"""`make eval-ood` (:mod:`anyact_training.eval.ood`), part iii: the authored cues (parametric 3D stick
figures on the 22-joint skeleton, filmed by fixed cameras)."""
from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from anyact_runtime.geometry.projection import AugmentParams, CameraParams, project_cue
from anyact_runtime.motion.features import FPS
from anyact_runtime.motion.skeleton import JOINT_INDEX, NUM_JOINTS

# ==============================================================================================
# (iii) Authored cues: parametric 3D stick figures on the 22-joint skeleton, filmed by fixed
# cameras of projection.py's camera model.
# ==============================================================================================

# body dimensions (metres), from the skeleton's median offsets
THIGH, SHIN = 0.391, 0.410
ANKLE_H = 0.08          # ankle joint above the floor with the foot flat
HIP_W, HIP_DROP = 0.065, 0.022
SPINE_UP, CHEST_UP, NECK_UP, SHOULDER_UP = 0.157, 0.247, 0.411, 0.377
SHOULDER_W, CLAVICLE_W = 0.15, 0.05
UPPER_ARM, FOREARM = 0.243, 0.223
HEAD_LEN = 0.0646
TOE_LEN = 0.1175
STAND_HIPS = HIP_DROP + 0.98 * (THIGH + SHIN) + ANKLE_H  # hips height standing, knees barely bent


@dataclasses.dataclass(frozen=True)
class Proportions:
    arm: float = 1.0   # scales upper arm and forearm (the "forelimbs")
    neck: float = 1.0  # scales the Neck -> Head segment


PROPORTIONS: dict[str, Proportions] = {
    "human": Proportions(),
    "short-forelimbs": Proportions(arm=0.5),
    "long-neck": Proportions(neck=4.0),
}
# camera yaw (degrees; 0 = in front of the character, 90 = on its left side), fixed pitch
VIEWS: dict[str, float] = {"side": 90.0, "front": 0.0, "three-quarter": 45.0}
VIEW_PITCH_DEG = 8.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def two_bone(base: np.ndarray, target: np.ndarray, a: float, b: float, bend: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two-bone IK: (middle joint, end joint) for segments a, b from ``base`` towards ``target``
    ``(F, 3)``; the middle joint bends towards ``bend`` ``(3,)`` or ``(F, 3)``; an unreachable
    target gives the straight limb pointing at it."""
    d_vec = target - base
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    e = d_vec / np.maximum(d, 1e-9)
    d = np.clip(d, abs(a - b) + 1e-6, (a + b) * (1 - 1e-6))
    n = np.broadcast_to(bend, e.shape)
    n = _unit(n - (n * e).sum(-1, keepdims=True) * e)
    cos_a = (a * a + d * d - b * b) / (2 * a * d)
    mid = base + a * (cos_a * e + np.sqrt(np.clip(1 - cos_a ** 2, 0, 1)) * n)
    end = base + d * e
    return mid, end


def assemble(root: np.ndarray, up: np.ndarray, head: np.ndarray, elbows: np.ndarray, wrists: np.ndarray,
             knees: np.ndarray, ankles: np.ndarray, forward=(0.0, 0.0, 1.0)) -> np.ndarray:
    """The 22 joints ``(F, 22, 3)`` of a stick figure: ``root`` = Hips ``(F, 3)``, ``up`` the
    hips -> neck direction ``(F, 3)``, limb joints ``(F, 2, 3)`` (left, right); the rest (spine,
    shoulders, hip joints, toes, joint_Root on the floor) is filled in from the skeleton's
    dimensions."""
    f = root.shape[0]
    up = _unit(np.broadcast_to(up, (f, 3)))
    fwd = np.broadcast_to(np.asarray(forward, np.float64), (f, 3))
    left = _unit(np.cross(np.array([0.0, 1.0, 0.0]), fwd))  # the facing sets left, whatever the torso's pitch
    out = np.zeros((f, NUM_JOINTS, 3))
    j = JOINT_INDEX
    out[:, j["joint_Root"]] = root * np.array([1.0, 0.0, 1.0])
    out[:, j["Hips"]] = root
    out[:, j["Spine"]] = root + SPINE_UP * up
    out[:, j["Chest"]] = root + CHEST_UP * up
    out[:, j["Neck"]] = root + NECK_UP * up
    out[:, j["Head"]] = head
    for side, s in (("L", 1.0), ("R", -1.0)):
        k = 0 if side == "L" else 1
        out[:, j[f"Shoulder_{side}"]] = root + SHOULDER_UP * up + s * CLAVICLE_W * left
        out[:, j[f"UpperArm_{side}"]] = shoulder_point(root, up, left, s)
        out[:, j[f"LowerArm_{side}"]] = elbows[:, k]
        out[:, j[f"Hand_{side}"]] = wrists[:, k]
        out[:, j[f"UpperLeg_{side}"]] = hip_point(root, up, left, s)
        out[:, j[f"LowerLeg_{side}"]] = knees[:, k]
        out[:, j[f"Foot_{side}"]] = ankles[:, k]
        toe_dir = _unit(fwd * np.array([1.0, 0.0, 1.0]))
        out[:, j[f"Toes_{side}"]] = ankles[:, k] + TOE_LEN * toe_dir - np.array([0.0, 0.05, 0.0])
    return out


def shoulder_point(root, up, left, s):
    return root + SHOULDER_UP * up + s * SHOULDER_W * left


def hip_point(root, up, left, s):
    return root - HIP_DROP * up + s * HIP_W * left


def _standing_legs(root: np.ndarray, feet_z: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Knees and ankles (F, 2, 3) of feet planted under the hip joints (ankle at ANKLE_H, at
    ``feet_z``), knees bending forward."""
    f = root.shape[0]
    knees, ankles = np.zeros((f, 2, 3)), np.zeros((f, 2, 3))
    for k, s in enumerate((1.0, -1.0)):
        hip = root + np.array([s * HIP_W, -HIP_DROP, 0.0])
        target = np.stack([hip[:, 0], np.full(f, ANKLE_H), np.broadcast_to(feet_z, (f,))], axis=-1)
        knees[:, k], ankles[:, k] = two_bone(hip, target, THIGH, SHIN, np.array([0.0, 0.0, 1.0]))
    return knees, ankles


def _hanging_arms(root: np.ndarray, up: np.ndarray, p: Proportions, spread: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    f = root.shape[0]
    up = _unit(np.broadcast_to(up, (f, 3)))
    left = _unit(np.cross(up, np.array([0.0, 0.0, 1.0])))
    elbows, wrists = np.zeros((f, 2, 3)), np.zeros((f, 2, 3))
    for k, s in enumerate((1.0, -1.0)):
        sh = shoulder_point(root, up, left, s)
        d1 = _unit(-up + s * spread * left + 0.05 * np.array([0.0, 0.0, 1.0]))
        d2 = _unit(-up + s * spread * left + 0.35 * np.array([0.0, 0.0, 1.0]))
        elbows[:, k] = sh + p.arm * UPPER_ARM * d1
        wrists[:, k] = elbows[:, k] + p.arm * FOREARM * d2
    return elbows, wrists


def _head(root: np.ndarray, up: np.ndarray, p: Proportions, direction: np.ndarray | None = None) -> np.ndarray:
    up = _unit(np.broadcast_to(up, root.shape))
    d = up if direction is None else _unit(np.broadcast_to(direction, root.shape))
    return root + NECK_UP * up + p.neck * HEAD_LEN * d


def author_hops(t: np.ndarray, f: float, p: Proportions) -> np.ndarray:
    """Two-footed hops at ``f`` Hz: a crouch on the ground (45% of the cycle: hips lower by 20 cm,
    knees flex, torso leans) then a flight (hips and feet rise 12 cm together, moving forward
    30 cm), arms swinging once per hop."""
    s = (f * t) % 1.0
    c = 0.45
    contact = s < c
    crouch = np.where(contact, 0.20 * np.sin(np.pi * s / c), 0.0)
    flight = np.where(contact, 0.0, 0.12 * np.sin(np.pi * (s - c) / (1 - c)))
    hop = np.floor(f * t) + np.where(contact, 0.0, (s - c) / (1 - c))
    z = 0.30 * hop
    root = np.stack([np.zeros_like(t), STAND_HIPS - crouch + flight, z], axis=-1)
    lean = 0.35 * crouch / 0.20
    up = np.stack([np.zeros_like(t), np.cos(lean), np.sin(lean)], axis=-1)
    f_n = len(t)
    knees, ankles = np.zeros((f_n, 2, 3)), np.zeros((f_n, 2, 3))
    for k, sgn in enumerate((1.0, -1.0)):
        hip = hip_point(root, up, _unit(np.cross(up, np.array([0.0, 0.0, 1.0]))), sgn)
        # on the ground the feet stay planted at the hips' z; in flight the legs hang extended
        ground = np.stack([hip[:, 0], np.full(f_n, ANKLE_H), z], axis=-1)
        air = hip - np.array([0.0, 0.98 * (THIGH + SHIN), 0.0])
        target = np.where(contact[:, None], ground, air)
        knees[:, k], ankles[:, k] = two_bone(hip, target, THIGH, SHIN, np.array([0.0, 0.0, 1.0]))
    swing = 0.5 + 0.6 * np.sin(2 * np.pi * f * t)  # shoulder flexion, radians from hanging
    elbows, wrists = np.zeros((f_n, 2, 3)), np.zeros((f_n, 2, 3))
    left = _unit(np.cross(up, np.array([0.0, 0.0, 1.0])))
    for k, sgn in enumerate((1.0, -1.0)):
        sh = shoulder_point(root, up, left, sgn)
        d1 = np.stack([sgn * 0.1 * np.ones_like(t), -np.cos(swing), np.sin(swing)], axis=-1)
        d2 = np.stack([sgn * 0.1 * np.ones_like(t), -np.cos(swing + 0.6), np.sin(swing + 0.6)], axis=-1)
        elbows[:, k] = sh + p.arm * UPPER_ARM * _unit(d1)
        wrists[:, k] = elbows[:, k] + p.arm * FOREARM * _unit(d2)
    return assemble(root, up, _head(root, up, p), elbows, wrists, knees, ankles)


def author_flaps(t: np.ndarray, f: float, p: Proportions) -> np.ndarray:
    """Arm flaps at ``f`` Hz: both arms beat up and down in the frontal plane (upper arm from 40
    degrees below to 60 above the horizontal, the forearm lagging), everything else still."""
    n = len(t)
    root = np.tile([0.0, STAND_HIPS, 0.0], (n, 1))
    up = np.tile([0.0, 1.0, 0.0], (n, 1))
    knees, ankles = _standing_legs(root)
    w = 2 * np.pi * f * t
    theta = 0.15 + 0.9 * np.sin(w)
    theta_f = theta + 0.35 * np.sin(w - 0.8)
    elbows, wrists = np.zeros((n, 2, 3)), np.zeros((n, 2, 3))
    for k, sgn in enumerate((1.0, -1.0)):
        sh = shoulder_point(root, up, np.array([1.0, 0.0, 0.0]), sgn)
        d1 = np.stack([sgn * np.cos(theta), np.sin(theta), np.full(n, 0.1)], axis=-1)
        d2 = np.stack([sgn * np.cos(theta_f), np.sin(theta_f), np.full(n, 0.1)], axis=-1)
        elbows[:, k] = sh + p.arm * UPPER_ARM * _unit(d1)
        wrists[:, k] = elbows[:, k] + p.arm * FOREARM * _unit(d2)
    return assemble(root, up, _head(root, up, p), elbows, wrists, knees, ankles)


GALLOP_PHASES = (0.0, 0.25, 0.5, 0.75)  # left leg, right leg, left arm, right arm


def author_gallop(t: np.ndarray, f: float, p: Proportions) -> np.ndarray:
    """A four-beat gallop at ``f`` Hz on all fours: torso pitched forward, the arms are the
    forelegs (elbows bend back), the legs the hind legs (knees forward); each limb's end steps
    through a 60% stance (sliding back 30 cm on the floor, in place) and a 40% swing (lifted 8
    cm), the four limbs at phases 0, .25, .5, .75 of the cycle; the hips bob slightly."""
    n = len(t)
    fore = p.arm * (UPPER_ARM + FOREARM)
    h_sh = 0.9 * fore + 0.05
    h_hip = min(0.62, h_sh + 0.25)
    drop = float(np.clip(h_sh - h_hip, -0.9 * SHOULDER_UP, 0.9 * SHOULDER_UP))
    up0 = _unit(np.array([0.0, drop, np.sqrt(SHOULDER_UP ** 2 - drop ** 2)]))
    bob = 0.02 * np.sin(2 * np.pi * f * t)
    root = np.stack([np.zeros(n), h_hip + bob, np.zeros(n)], axis=-1)
    up = np.tile(up0, (n, 1))
    left = np.tile([1.0, 0.0, 0.0], (n, 1))
    stride, stance, lift = 0.30, 0.6, 0.08

    def foot(phase: float) -> tuple[np.ndarray, np.ndarray]:
        ph = (f * t - phase) % 1.0
        sw = (ph - stance) / (1 - stance)
        dz = np.where(ph < stance, stride / 2 - stride * ph / stance, -stride / 2 + stride * sw)
        dy = np.where(ph < stance, 0.0, lift * np.sin(np.pi * np.clip(sw, 0, 1)))
        return dz, dy

    knees, ankles = np.zeros((n, 2, 3)), np.zeros((n, 2, 3))
    elbows, wrists = np.zeros((n, 2, 3)), np.zeros((n, 2, 3))
    for k, sgn in enumerate((1.0, -1.0)):
        hip = hip_point(root, up, left, sgn)
        dz, dy = foot(GALLOP_PHASES[k])
        target = np.stack([hip[:, 0], ANKLE_H + dy, hip[:, 2] + dz], axis=-1)
        knees[:, k], ankles[:, k] = two_bone(hip, target, THIGH, SHIN, np.array([0.0, 0.0, 1.0]))
        sh = shoulder_point(root, up, left, sgn)
        dz, dy = foot(GALLOP_PHASES[2 + k])
        target = np.stack([sh[:, 0], 0.05 + dy, sh[:, 2] + dz + 0.05], axis=-1)
        elbows[:, k], wrists[:, k] = two_bone(sh, target, p.arm * UPPER_ARM, p.arm * FOREARM, np.array([0.0, 0.0, -1.0]))
    head = _head(root, up, p, direction=up0 + np.array([0.0, 0.8, 0.0]))
    return assemble(root, up, head, elbows, wrists, knees, ankles)


def author_head_bob(t: np.ndarray, f: float, p: Proportions) -> np.ndarray:
    """A head bob at ``f`` Hz (2 by default): only the head moves, 3.5 cm up-down and 4.5 cm
    forward-back in phase; the body stands still, arms hanging."""
    n = len(t)
    root = np.tile([0.0, STAND_HIPS, 0.0], (n, 1))
    up = np.tile([0.0, 1.0, 0.0], (n, 1))
    knees, ankles = _standing_legs(root)
    elbows, wrists = _hanging_arms(root, up, p)
    wave = np.sin(2 * np.pi * f * t)
    head = _head(root, up, p) + np.stack([np.zeros(n), 0.035 * wave, 0.045 * wave], axis=-1)
    return assemble(root, up, head, elbows, wrists, knees, ankles)


def author_sit_down(t: np.ndarray, onset: float, p: Proportions) -> np.ndarray:
    """A sit-down (not periodic): standing until ``onset`` s, then over 1.2 s the hips go back
    22 cm and down to 50 cm (on an invisible chair), the torso leaning forward on the way and
    settling at a slight lean; then it stays seated."""
    n = len(t)
    x = np.clip((t - onset) / 1.2, 0.0, 1.0)
    prog = x * x * (3 - 2 * x)
    root = np.stack([np.zeros(n), STAND_HIPS + (0.50 - STAND_HIPS) * prog, -0.22 * prog], axis=-1)
    lean = 0.5 * np.sin(np.pi * prog) + 0.2 * prog
    up = np.stack([np.zeros(n), np.cos(lean), np.sin(lean)], axis=-1)
    knees, ankles = _standing_legs(root, feet_z=0.05)
    elbows, wrists = _hanging_arms(root, up, p)
    return assemble(root, up, _head(root, up, p), elbows, wrists, knees, ankles)


@dataclasses.dataclass(frozen=True)
class AuthoredFamily:
    key: str
    prompt: str
    build: Callable[[np.ndarray, float, Proportions], np.ndarray]
    freq_hz: tuple[float, float] | None  # range of the known frequency; None: not periodic
    onset_s: tuple[float, float] | None = None  # the sit-down's start


AUTHORED: dict[str, AuthoredFamily] = {
    "hops": AuthoredFamily("hops", "a person hops on both legs", author_hops, (1.5, 2.5)),
    "arm-flaps": AuthoredFamily("arm-flaps", "a person flaps the arms like wings", author_flaps, (1.0, 2.0)),
    "gallop": AuthoredFamily("gallop", "a person gallops on all fours", author_gallop, (1.2, 2.0)),
    "head-bob": AuthoredFamily("head-bob", "a person bobs the head", author_head_bob, (2.0, 2.0)),
    "sit-down": AuthoredFamily("sit-down", "a person sits down", author_sit_down, None, (1.5, 3.0)),
}


def view_camera(view: str) -> CameraParams:
    """A fixed (non-random) camera of projection.py's model: yaw of the view, pitch 8 degrees,
    4 m, 55 degrees horizontal field of view, following the hips, no roll, no drift."""
    yaw = VIEWS[view]
    return CameraParams.static(yaw_deg=(yaw, yaw), pitch_deg=(VIEW_PITCH_DEG,) * 2, roll_deg=(0.0, 0.0),
                               distance=(4.0, 4.0), fov_deg=(55.0, 55.0), follow=(1.0, 1.0))


def authored_case(family: str, view: str, proportions: str, seconds: float, rng: np.random.Generator) -> dict:
    """One authored case: its 3D joints, its cue (pixels, exactly projected) and its known
    frequency (None for non-periodic families). The frequency (or onset) is drawn from ``rng``."""
    fam = AUTHORED[family]
    t = np.arange(int(round(seconds * FPS))) / FPS
    if fam.freq_hz is not None:
        param = float(rng.uniform(*fam.freq_hz))
        known = param
    else:
        param = float(rng.uniform(*fam.onset_s))
        known = None
    joints = fam.build(t, param, PROPORTIONS[proportions])
    cue = project_cue(joints, FPS, np.random.default_rng(0), camera_params=view_camera(view), augment=AugmentParams.none())
    return {"family": family, "view": view, "proportions": proportions, "known_hz": known,
            "onset_s": None if known is not None else param, "joints": joints, "cue": cue}


def authored_cases(families, views, proportions, seconds: float, seed: int) -> list[dict]:
    cases = []
    for fi, fam in enumerate(families):
        for vi, view in enumerate(views):
            for pi, prop in enumerate(proportions):
                rng = np.random.default_rng([seed, 3, fi, vi, pi])
                case = authored_case(fam, view, prop, seconds, rng)
                case["name"] = f"{fam}/{view}/{prop}"
                cases.append(case)
    return cases
