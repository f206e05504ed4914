"""`make eval-ood`: the cue adapter on out-of-distribution motion (issue 10, section 4).

Three parts, each reported per *family* and per method (a labelled run of a cue graph):

(i) **HDM05 cut actions** (evaluation only, CC BY-SA 3.0; Müller et al. 2007, "Documentation
    Mocap Database HDM05", CG-2007-2, Universität Bonn), read by ``anyact_training.data.ood_data.
    load_hdm05`` from ``make ood-data`` output. Per class (= family) up to ``--takes`` takes
    (seeded, spread over the actors), each clipped to <= 10 s and filmed by ``--cameras`` seeded
    random cameras (``project_cue`` with the training augmentation off, as ``make eval`` makes
    its test cues), each generated with a neutral prompt ("a person moves") and a descriptive
    prompt of the class (:data:`HDM05_PROMPTS`).
(ii) **Leave-content-out**: an adapter graph trained without one content group
    (``--graph-loco PATH --loco-content wave``) on cues of the Bandai test takes of that group
    (``data/processed``), beside the shipped graph on the same cues. Without ``--graph-loco``
    the section says "not run".
(iii) **Authored non-human-like cues** with known frequencies, built directly as parametric 3D
    stick figures on our skeleton (no mocap) and filmed by fixed cameras of the same camera
    model (side / front / three-quarter view), in three proportions (human, short forelimbs,
    long neck): two-footed hops, arm flaps, a four-beat gallop, a head bob, a sit-down
    (:data:`AUTHORED`). Each with the neutral and a descriptive prompt.

Metrics per family (``seeds`` seeds per case; the text-only reference uses the same prompt, the
same length and the same seeds): JD-Min ratio = mean JD-Min with the cue / mean JD-Min of the
text-only motion against the same cue (100 views); the rhythm share = share of generations of
the periodic cases whose dominant frequency (generated sparse joints, root-relative, in the best
JD view, as in ``eval_condition``) is within 10% of the case's known frequency (authored cases
only: the HDM05 cuts are single repetitions, too short for ``dominant_frequency``); R-Jitter and
R-FSR (cue / text-only); foot-floor penetration = mean over frames of the depth below the floor
of the lowest foot joint (cm). Summary: median over the HDM05 families of the ratio (neutral and
descriptive prompt separately), the authored median ratio, the authored rhythm share.

Runs are stored in the ``.json`` beside ``--out`` keyed by ``--label``; every stored label is
rendered into the markdown, so earlier runs ("before") stay beside the new one. Re-running a
label replaces it. Needs numpy + onnxruntime only (no torch). With ``ANYACT_THREADS=N`` (or
``--threads N``) onnxruntime sessions get N intra-op threads.

    python -m anyact_training.eval.ood --out results/condition_ood.md --label shipped-2026-12
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import inspect
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from anyact_runtime import sessions
from anyact_runtime.cue.cue import Cue, normalized
from anyact_runtime.cue.layout import whole_tokens
from anyact_runtime.errors import AnyActError
from anyact_runtime.geometry.metrics import compute_metrics, dominant_frequency
from anyact_runtime.geometry.projection import AugmentParams, CameraParams, project_cue
from anyact_runtime.geometry.views import JD_VIEWS, orthographic_view_project
from anyact_runtime.motion.features import FPS, features_to_motion
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES, FOOT_JOINTS, JOINT_INDEX, NUM_JOINTS

NEUTRAL_PROMPT = "a person moves"
MAX_SECONDS = 10.0
RHYTHM_TOL = 0.10
MIN_RHYTHM_HZ = 0.3  # dominant_frequency's default lower bound: two periods must fit
TARGETS = {"hdm05_neutral": 0.7, "authored": 0.6, "rhythm": 0.7}

# HDM05 class -> (family key, descriptive prompt). Matched by prefix of the class name (the
# full names carry repetition counts, e.g. squat1Reps, hopBothLegs1hops).
HDM05_PROMPTS: dict[str, tuple[str, str]] = {
    "squat": ("squat", "a person does squats"),
    "hopBothLegs": ("hopBothLegs", "a person hops on both legs"),
    "depositFloor": ("depositFloorR", "a person bends down and puts something on the floor with the right hand"),
    "kickLFront": ("kickLFront", "a person kicks forward with the left leg"),
    "grabHigh": ("grabHighR", "a person reaches up high with the right hand"),
    "elbowToKnee": ("elbowToKnee", "a person touches the elbow to the opposite knee"),
    "lieDownFloor": ("lieDownFloor", "a person lies down on the floor"),
    "jogLeftCircle": ("jogLeftCircle", "a person jogs in a circle to the left"),
    "rotateArms": ("rotateArmsBackward", "a person circles the arms backward"),
    "sneak": ("sneak", "a person sneaks forward"),
    "throwBasketball": ("throwBasketball", "a person throws a basketball"),
}


def hdm05_family(cls: object) -> tuple[str, str]:
    """(family key, descriptive prompt) of an HDM05 class name; ValueError for an unknown class."""
    name = str(cls)
    for prefix, value in HDM05_PROMPTS.items():
        if name.startswith(prefix) or name == value[0]:
            return value
    raise ValueError(f"unknown HDM05 class {name!r}: eval_ood knows {sorted(HDM05_PROMPTS)} (prefixes)")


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


# ==============================================================================================
# Metrics and aggregation
# ==============================================================================================

def floor_penetration_cm(joints: np.ndarray) -> float:
    """Mean over frames of the depth below the floor (y = 0) of the lowest foot joint
    (Foot/Toes, left/right), in cm; 0 for a motion whose feet never go below the floor."""
    lowest = np.asarray(joints)[:, list(FOOT_JOINTS), 1].min(axis=1)
    return float(np.maximum(-lowest, 0.0).mean() * 100.0)


def generated_frequency(joints: np.ndarray, view: int) -> float:
    """Dominant frequency of the generated sparse joints (root-relative) seen in JD view
    ``view`` — eval_condition's rhythm computation."""
    yaw, pitch = JD_VIEWS[view]
    proj = orthographic_view_project(joints[:, list(CUE_JOINT_INDICES)] - joints[:, [JOINT_INDEX["Hips"]]], yaw, pitch)
    return dominant_frequency(proj.reshape(len(joints), -1), FPS)


def rhythm_hit(freq: float, known: float, tol: float = RHYTHM_TOL) -> bool:
    return bool(abs(freq - known) <= tol * known)


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 and np.isfinite(a) and np.isfinite(b) else float("nan")


def family_stats(records: list[dict]) -> dict:
    """Aggregate per-generation records of one family and prompt (each: ``jd_cue``, ``jd_text``,
    ``jitter_cue``, ``jitter_text``, ``fsr_cue``, ``fsr_text``, ``pen_cue``, ``pen_text``,
    ``rhythm_cue`` / ``rhythm_text`` = True / False / None (not periodic)). Means over all
    records (every case has the same number of seeds, so this is the mean over cases of the
    per-case seed means); ratios are cue mean / text-only mean."""
    if not records:
        raise ValueError("family_stats: no records")
    mean = {k: float(np.mean([r[k] for r in records]))
            for k in ("jd_cue", "jd_text", "jitter_cue", "jitter_text", "fsr_cue", "fsr_text", "pen_cue", "pen_text")}
    out = dict(mean, generations=len(records),
               jd_ratio=_ratio(mean["jd_cue"], mean["jd_text"]),
               r_jitter=_ratio(mean["jitter_cue"], mean["jitter_text"]),
               r_fsr=_ratio(mean["fsr_cue"], mean["fsr_text"]))
    for side in ("cue", "text"):
        hits = [r[f"rhythm_{side}"] for r in records if r.get(f"rhythm_{side}") is not None]
        out[f"rhythm_{side}_hits"] = int(sum(hits))
        out[f"rhythm_{side}_total"] = len(hits)
        out[f"rhythm_{side}_share"] = float(np.mean(hits)) if hits else float("nan")
    return out


def _median(values) -> float:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def summarize(families: list[dict]) -> dict:
    """The summary rows from the family rows (each with ``part``, ``prompt_kind`` and the
    :func:`family_stats` fields): median JD-Min ratio over the HDM05 families per prompt kind,
    the same over the authored families, and the authored rhythm share (hits / periodic
    generations, over both prompts, and per prompt)."""
    out: dict = {}
    for part in ("hdm05", "authored"):
        for kind in ("neutral", "descriptive"):
            rows = [f for f in families if f["part"] == part and f["prompt_kind"] == kind]
            out[f"{part}_{kind}_median_ratio"] = _median([f["jd_ratio"] for f in rows])
            out[f"{part}_{kind}_families"] = len(rows)
    for kinds, name in ((("neutral", "descriptive"), "authored_rhythm"), (("neutral",), "authored_rhythm_neutral"),
                        (("descriptive",), "authored_rhythm_descriptive")):
        rows = [f for f in families if f["part"] == "authored" and f["prompt_kind"] in kinds]
        hits = sum(f["rhythm_cue_hits"] for f in rows)
        total = sum(f["rhythm_cue_total"] for f in rows)
        out[f"{name}_hits"], out[f"{name}_total"] = hits, total
        out[f"{name}_share"] = hits / total if total else float("nan")
        t_hits = sum(f["rhythm_text_hits"] for f in rows)
        out[f"{name}_text_share"] = t_hits / total if total else float("nan")
    return out


# ==============================================================================================
# Generation
# ==============================================================================================

def runtime_supports_candidates() -> bool:
    """Whether this runtime's generate() takes ``candidates=`` (best-of-K): generate() passes its
    keyword options (``inspect.signature``: ``**sample_options``) to ``SampleOptions``, which
    ``BaseGenerator.generate`` (what this benchmark calls) takes, so the option exists iff it is
    an explicit parameter of both or a ``SampleOptions`` field."""
    from anyact_runtime.generation import generator
    params = inspect.signature(generator.generate).parameters
    forwards = "candidates" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    return forwards and "candidates" in {f.name for f in dataclasses.fields(generator.SampleOptions)}


def check_cue_graph(path: Path) -> Path:
    """The ONNX file of a cue graph (a file, or a folder holding mask_transformer_cue.onnx);
    ValueError naming the problem."""
    path = Path(path)
    if path.is_dir():
        path = path / "mask_transformer_cue.onnx"
    if not path.is_file():
        raise ValueError(f"cue graph not found: {path} (give the .onnx file or its folder)")
    s = sessions.session(path)
    names = {i.name for i in s.get_inputs()}
    need = {"tokens", "text", "drop", "lengths", "cue", "cue_drop"}
    if not need <= names:
        raise ValueError(f"{path} is not a cue graph: inputs {sorted(names)}, needs {sorted(need)}")
    return path


class Generator:
    """The runtime's generator (``BaseGenerator.generate``: the numpy loop over the ONNX graphs,
    best-of-K included when ``candidates`` is among the options), one instance per cue graph
    (sessions are shared process-wide); text-only motions cached by (prompt, frames, seed)."""

    def __init__(self, options: dict, refine: float = 0.0):
        self.options = options
        self.refine = refine  # cue-fit refinement strength (anyact_runtime.generation.refine; 0: off)
        self._gens: dict = {}
        self._text_cache: dict = {}
        self.timing = {"cue_calls": 0, "cue_s": 0.0, "cue_frames": 0, "text_calls": 0, "text_s": 0.0}
        self.current: Path | None = None

    def _generator(self, path: Path | None):
        from anyact_runtime.generation.generator import BaseGenerator
        key = None if path is None else str(Path(path).resolve())
        if key not in self._gens:
            if path is None:
                g = BaseGenerator()
            elif Path(path).name == "mask_transformer_cue.onnx":
                g = BaseGenerator(cue_model_dir=Path(path).parent)
            else:  # a differently named graph file: this instance's cue session only
                g = BaseGenerator()
                g.cue = sessions.session(path)
            self._gens[key] = g
        return self._gens[key]

    @contextlib.contextmanager
    def graph(self, path: Path | None):
        """Cue-guided calls inside use the cue graph ``path`` (None: the shipped one)."""
        old, self.current = self.current, path
        try:
            yield
        finally:
            self.current = old

    def text(self, prompt: str, frames: int, seed: int) -> np.ndarray:
        from anyact_runtime.generation.generator import SampleOptions
        key = (prompt, frames, seed)
        if key not in self._text_cache:
            t0 = time.perf_counter()
            m = self._generator(None).generate(prompt, frames / FPS, seed, SampleOptions())
            self.timing["text_s"] += time.perf_counter() - t0
            self.timing["text_calls"] += 1
            self._text_cache[key] = m.joints()
        return self._text_cache[key]

    def cue(self, prompt: str, cue: Cue, seed: int) -> np.ndarray:
        from anyact_runtime.generation.generator import SampleOptions
        t0 = time.perf_counter()
        m = self._generator(self.current).generate(prompt, None, seed, SampleOptions(**self.options), cue=cue)
        if self.refine:
            from anyact_runtime.generation.refine import refine_to_cue
            cj, cm = normalized(cue)
            m = refine_to_cue(m, cj[:m.num_frames], cm[:m.num_frames], self.refine)[0]
        self.timing["cue_s"] += time.perf_counter() - t0
        self.timing["cue_calls"] += 1
        self.timing["cue_frames"] += m.num_frames
        return m.joints()


def evaluate_cue(gen: Generator, cue: Cue, prompt: str, seeds: list[int], known_hz: float | None) -> list[dict]:
    """Per seed: the cue-guided and the text-only motion (same prompt, same length, same seed)
    against the cue; one record per seed (see :func:`family_stats`)."""
    cj, cm = normalized(cue)
    frames = whole_tokens(len(cj))  # the generator crops the cue to whole tokens
    cj, cm = cj[:frames], cm[:frames]
    periodic = known_hz is not None and frames >= 2 * FPS / MIN_RHYTHM_HZ
    out = []
    for seed in seeds:
        rec = {"seed": seed}
        for side, joints in (("cue", gen.cue(prompt, cue, seed)), ("text", gen.text(prompt, frames, seed))):
            if len(joints) != frames:
                raise RuntimeError(f"{side} motion has {len(joints)} frames, the cue {frames}")
            met = compute_metrics(joints, FPS, cj, cm)
            rec[f"jd_{side}"] = met["jd_min"]
            rec[f"jitter_{side}"] = met["jitter"]
            rec[f"fsr_{side}"] = met["fsr"]
            rec[f"pen_{side}"] = floor_penetration_cm(joints)
            if periodic:
                hz = generated_frequency(joints, met["jd_min_view"])
                rec[f"hz_{side}"] = hz
                rec[f"rhythm_{side}"] = rhythm_hit(hz, known_hz)
            else:
                rec[f"rhythm_{side}"] = None
        out.append(rec)
    return out


# ==============================================================================================
# The three parts
# ==============================================================================================

def select_takes(takes: list[dict], n: int, rng: np.random.Generator) -> list[dict]:
    """Up to ``n`` takes, spread over the actors: actors in a seeded order, each actor's takes
    shuffled, then one take per actor in turn."""
    by_actor: dict[str, list[dict]] = {}
    for t in sorted(takes, key=lambda t: str(t["name"])):
        by_actor.setdefault(str(t["actor"]), []).append(t)
    actors = sorted(by_actor)
    actors = [actors[i] for i in rng.permutation(len(actors))]
    queues = [[by_actor[a][i] for i in rng.permutation(len(by_actor[a]))] for a in actors]
    picked = []
    while len(picked) < n and any(queues):
        for q in queues:
            if q and len(picked) < n:
                picked.append(q.pop(0))
    return picked


def load_hdm05_takes(root: Path) -> list[dict]:
    try:
        from ..data.ood_data import load_hdm05
    except ImportError as e:
        raise ValueError(f"the HDM05 reader anyact_training.data.ood_data.load_hdm05 is not available ({e}); "
                         f"skip this part with --parts authored") from None
    if not Path(root).exists():
        raise ValueError(f"HDM05 data not found at {root}: run `make ood-data` (or skip it with --parts authored)")
    try:
        return load_hdm05(root)
    except AnyActError as e:
        raise ValueError(f"{e} (or skip HDM05 with --parts authored)") from None


def run_hdm05(gen: Generator, takes: list[dict], args, log) -> tuple[list[dict], list[dict], list[str]]:
    by_family: dict[str, list[dict]] = {}
    prompts: dict[str, str] = {}
    for t in takes:
        fam, prompt = hdm05_family(t["cls"])
        by_family.setdefault(fam, []).append(t)
        prompts[fam] = prompt
    order = [v[0] for v in HDM05_PROMPTS.values() if v[0] in by_family]
    notes = []
    if args.families:
        absent = [f for f in args.families if f not in AUTHORED and f not in by_family]
        if absent:
            notes.append(f"HDM05 families asked for but absent from the data: {', '.join(absent)}")
            log(notes[-1])
        order = [f for f in order if f in args.families]
    families, cases = [], []
    for fi, fam in enumerate(order):
        picked = select_takes(by_family[fam], args.takes, np.random.default_rng([args.seed, 1, fi]))
        records = {"neutral": [], "descriptive": []}
        for ti, take in enumerate(picked):
            motion = take["motion"]
            if abs(motion.fps - FPS) > 1e-6:
                motion = motion.resample(FPS)
            joints = motion.joints()[: int(MAX_SECONDS * FPS)]
            joints = joints[: whole_tokens(len(joints))]
            if len(joints) < 8:
                log(f"  skip {take['name']}: {len(joints)} frames")
                continue
            for cam in range(args.cameras):
                cue = project_cue(joints, FPS, np.random.default_rng([args.seed, 1, fi, ti, cam]),
                                  augment=AugmentParams.none())
                for kind, prompt in (("neutral", NEUTRAL_PROMPT), ("descriptive", prompts[fam])):
                    recs = evaluate_cue(gen, cue, prompt, args.seed_list, None)
                    records[kind] += recs
                    cases.append({"part": "hdm05", "family": fam, "take": str(take["name"]), "actor": str(take["actor"]),
                                  "camera": cam, "prompt_kind": kind, "frames": len(joints), "records": recs})
        for kind, prompt in (("neutral", NEUTRAL_PROMPT), ("descriptive", prompts[fam])):
            if records[kind]:
                families.append(dict(family_stats(records[kind]), part="hdm05", family=fam, prompt_kind=kind,
                                     prompt=prompt, takes=len(picked), cases=len(records[kind]) // len(args.seed_list)))
        log(f"hdm05 {fam}: {len(picked)} takes x {args.cameras} cameras done")
    return families, cases, notes


def run_authored(gen: Generator, args, log) -> tuple[list[dict], list[dict]]:
    fams = [f for f in AUTHORED if not args.families or f in args.families]
    all_cases = authored_cases(fams, args.views, args.proportions, args.authored_seconds, args.seed)
    families, cases = [], []
    for fam in fams:
        records = {"neutral": [], "descriptive": []}
        mine = [c for c in all_cases if c["family"] == fam]
        for c in mine:
            for kind, prompt in (("neutral", NEUTRAL_PROMPT), ("descriptive", AUTHORED[fam].prompt)):
                recs = evaluate_cue(gen, c["cue"], prompt, args.seed_list, c["known_hz"])
                records[kind] += recs
                cases.append({"part": "authored", "family": fam, "case": c["name"], "view": c["view"],
                              "proportions": c["proportions"], "known_hz": c["known_hz"], "onset_s": c["onset_s"],
                              "prompt_kind": kind, "frames": c["cue"].num_frames, "records": recs})
        for kind, prompt in (("neutral", NEUTRAL_PROMPT), ("descriptive", AUTHORED[fam].prompt)):
            hz = [c["known_hz"] for c in mine if c["known_hz"] is not None]
            families.append(dict(family_stats(records[kind]), part="authored", family=fam, prompt_kind=kind, prompt=prompt,
                                 cases=len(mine), known_hz=[min(hz), max(hz)] if hz else None))
        log(f"authored {fam}: {len(mine)} cases done")
    return families, cases


def run_loco(gen: Generator, args, log) -> dict:
    """Leave-content-out: the loco graph and the shipped graph on cues of the Bandai test takes of
    one content group (content name starting with ``--loco-content``), with the take's first
    caption and the neutral prompt."""
    manifest_path = args.data / "manifest.json"
    if not manifest_path.is_file():
        raise ValueError(f"{manifest_path} missing: run `make data` (needed by --graph-loco)")
    manifest = json.loads(manifest_path.read_text())
    d = np.load(args.data / "test.npz")
    index = {str(n): i for i, n in enumerate(d["names"])}
    group = [t for t in manifest["takes"] if t["split"] == "test" and t["content"].startswith(args.loco_content)
             and t["file"] in index]
    if not group:
        contents = sorted({t["content"] for t in manifest["takes"] if t["split"] == "test"})
        raise ValueError(f"no test take of content {args.loco_content!r}*; test contents: {contents}")
    rng = np.random.default_rng([args.seed, 2])
    picked = [group[i] for i in sorted(rng.permutation(len(group))[: args.loco_takes])]
    contents = sorted({t["content"] for t in picked})
    rows: dict[str, dict] = {}
    for method, path in (("shipped graph (saw the content)", None), ("leave-content-out graph", args.graph_loco)):
        records = {"caption": [], "neutral": []}
        with gen.graph(path):
            for k, take in enumerate(picked):
                i = index[take["file"]]
                feats = d["features"][d["starts"][i]: d["starts"][i] + d["lengths"][i]]
                joints = features_to_motion(feats).joints()[: int(MAX_SECONDS * FPS)]
                joints = joints[: whole_tokens(len(joints))]
                cue = project_cue(joints, FPS, np.random.default_rng([args.seed, 2, k]), augment=AugmentParams.none())
                cj, cm = normalized(cue)
                frames = whole_tokens(len(cj))
                known = None
                if frames >= 2 * FPS / MIN_RHYTHM_HZ:  # periodic content: the cue's own frequency
                    known = dominant_frequency(cj[:frames].reshape(frames, -1), FPS)
                for kind, prompt in (("caption", take["captions"][0]), ("neutral", NEUTRAL_PROMPT)):
                    records[kind] += evaluate_cue(gen, cue, prompt, args.seed_list, known)
        rows[method] = {kind: family_stats(r) for kind, r in records.items()}
        log(f"loco {method}: done")
    return {"status": "run", "content": args.loco_content, "contents": contents, "takes": len(picked),
            "graph": str(args.graph_loco), "rows": rows}


# ==============================================================================================
# Output
# ==============================================================================================

def _f(x, fmt="{:.3f}") -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "n/a"
    return fmt.format(x)


def _share(hits, total) -> str:
    return f"{hits / total:.2f} ({hits}/{total})" if total else "-"


def _verdict(value: float, target: float, le: bool) -> str:
    if value is None or not np.isfinite(value):
        return "not run"
    ok = value <= target if le else value >= target
    return "met" if ok else "missed"


def render_markdown(store: dict) -> str:
    runs = store["runs"]
    labels = list(runs)
    lines = ["# Motion condition learning — out-of-distribution cues (issue 10 §4)", "",
             "Written by `python -m anyact_training.eval.ood` (`make eval-ood`); one column per stored run "
             "(label), earlier runs kept beside later ones; the protocol is in the module docstring of "
             "`training/anyact_training/eval/ood.py`. JD-Min ratio = mean JD-Min with the cue / mean JD-Min "
             "of the text-only base with the same prompt, length and seeds (lower is better); rhythm = share "
             "of generations of periodic authored cases whose dominant frequency is within 10% of the known "
             "one; R-Jitter / R-FSR = cue / text-only; penetration = mean depth of the lowest foot joint "
             "below the floor (cm).", "",
             "HDM05 (evaluation only): M. Müller, T. Röder, M. Clausen, B. Eberhardt, B. Krüger, A. Weber, "
             "\"Documentation Mocap Database HDM05\", CG-2007-2, Universität Bonn, 2007 (CC BY-SA 3.0); the "
             "cut actions of zhangchi8620/JointLearning-HDM05. No HDM05 data or motion is stored here, only "
             "these numbers.", "", "## Summary", "",
             "| | target | " + " | ".join(f"`{lab}`" for lab in labels) + " |",
             "|---|---|" + "---|" * len(labels)]

    def row(name, target, cells):
        lines.append(f"| {name} | {target} | " + " | ".join(cells) + " |")

    def s(lab):
        return runs[lab]["summary"]

    def ratio_cell(lab, key, target=None):
        v = s(lab).get(key, float("nan"))
        if not np.isfinite(v):
            return "not run"
        n = s(lab).get(key.replace("median_ratio", "families"), 0)
        tail = f" {_verdict(v, target, True)}" if target is not None else ""
        return f"{v:.3f} ({n} families){tail}"

    row("HDM05: median JD-Min ratio, neutral prompt", f"<= {TARGETS['hdm05_neutral']}",
        [ratio_cell(lab, "hdm05_neutral_median_ratio", TARGETS["hdm05_neutral"]) for lab in labels])
    row("HDM05: median JD-Min ratio, descriptive prompt", "report",
        [ratio_cell(lab, "hdm05_descriptive_median_ratio") for lab in labels])
    row("authored: median JD-Min ratio, neutral prompt", f"<= {TARGETS['authored']}",
        [ratio_cell(lab, "authored_neutral_median_ratio", TARGETS["authored"]) for lab in labels])
    row("authored: median JD-Min ratio, descriptive prompt", "report",
        [ratio_cell(lab, "authored_descriptive_median_ratio") for lab in labels])

    def rhythm_cell(lab, name, target=None):
        su = s(lab)
        total = su.get(f"{name}_total", 0)
        if not total:
            return "not run"
        v = su[f"{name}_share"]
        tail = f" {_verdict(v, target, False)}" if target is not None else ""
        return f"{_share(su[f'{name}_hits'], total)}{tail}; text-only {su[f'{name}_text_share']:.2f}"

    row("authored: rhythm within 10%, both prompts", f">= {TARGETS['rhythm']:.0%}",
        [rhythm_cell(lab, "authored_rhythm", TARGETS["rhythm"]) for lab in labels])
    row("authored: rhythm within 10%, neutral / descriptive", "report",
        [(rhythm_cell(lab, "authored_rhythm_neutral").split(";")[0] + " / "
          + rhythm_cell(lab, "authored_rhythm_descriptive").split(";")[0]) for lab in labels])

    def loco_cell(lab):
        lo = runs[lab].get("loco", {})
        if lo.get("status") != "run":
            return "not run"
        r = lo["rows"]
        a = r["leave-content-out graph"]["neutral"]["jd_ratio"]
        b = r["shipped graph (saw the content)"]["neutral"]["jd_ratio"]
        return f"{a:.3f} (shipped {b:.3f})"

    row("leave-content-out: JD-Min ratio, neutral prompt", "report", [loco_cell(lab) for lab in labels])
    row("cue graph", "", [f"`{runs[lab]['graph']}`" for lab in labels])
    row("options", "", [", ".join(f"{k}={v}" for k, v in runs[lab]["options"].items()) or "defaults" for lab in labels])
    def time_cell(run):
        cpu = run.get("cpu_s")
        cpu_s = f", CPU {cpu / 60:.1f} min" if cpu is not None and np.isfinite(cpu) else ""
        return (f"{run['wall_s'] / 60:.1f} min wall{cpu_s} ({run['timing']['cue_calls']} cue + "
                f"{run['timing']['text_calls']} text generations, {run['threads']} thread(s))")

    row("run time (2 cores; wall time grows with other load)", "<= ~15 min", [time_cell(runs[lab]) for lab in labels])

    for lab in labels:
        run = runs[lab]
        lines += ["", f"## `{lab}`", "", f"Command: `{run['command']}` ({run['date']}).", ""]
        if run.get("notes"):
            lines += [f"* {n}" for n in run["notes"]] + [""]
        fams = run["families"]
        if fams:
            lines += ["| part | family | prompt | cases | gens | JD-Min cue | JD-Min text | ratio | R-Jitter | R-FSR | "
                      "penetration cue / text (cm) | rhythm cue | rhythm text | known Hz |",
                      "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
            for f in fams:
                hz = f.get("known_hz")
                hz_s = "-" if not hz else (f"{hz[0]:.2f}" if abs(hz[1] - hz[0]) < 1e-9 else f"{hz[0]:.2f}-{hz[1]:.2f}")
                lines.append(
                    f"| {f['part']} | {f['family']} | {f['prompt_kind']}: \"{f['prompt']}\" | {f['cases']} | "
                    f"{f['generations']} | "
                    f"{f['jd_cue']:.4f} | {f['jd_text']:.4f} | {_f(f['jd_ratio'])} | {_f(f['r_jitter'])} | "
                    f"{_f(f['r_fsr'])} | {f['pen_cue']:.2f} / {f['pen_text']:.2f} | "
                    f"{_share(f['rhythm_cue_hits'], f['rhythm_cue_total'])} | "
                    f"{_share(f['rhythm_text_hits'], f['rhythm_text_total'])} | {hz_s} |")
        for part, reason in run.get("not_run", {}).items():
            lines.append(f"\n{part}: not run — {reason}")
        lo = run.get("loco", {})
        lines += ["", "### Leave-content-out", ""]
        if lo.get("status") != "run":
            lines.append(f"Not run: {lo.get('reason', 'no --graph-loco given')}.")
        else:
            lines += [f"Content group `{lo['content']}*` ({', '.join(lo['contents'])}), {lo['takes']} Bandai test takes, "
                      f"one seeded camera each (augmentation off); graph `{lo['graph']}`.", "",
                      "| method | prompt | gens | JD-Min cue | JD-Min text | ratio | R-Jitter | R-FSR | "
                      "rhythm cue (cue's own Hz) |",
                      "|---|---|---|---|---|---|---|---|---|"]
            for method, kinds in lo["rows"].items():
                for kind, f in kinds.items():
                    lines.append(f"| {method} | {kind} | {f['generations']} | {f['jd_cue']:.4f} | {f['jd_text']:.4f} | "
                                 f"{_f(f['jd_ratio'])} | {_f(f['r_jitter'])} | {_f(f['r_fsr'])} | "
                                 f"{_share(f['rhythm_cue_hits'], f['rhythm_cue_total'])} |")
    return "\n".join(lines) + "\n"


def _clean(obj):
    """JSON-safe: NaN -> None, numpy scalars -> Python, floats to 6 significant digits."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(f"{float(obj):.6g}")
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _unclean(obj):
    """Back from JSON: None in numeric summary slots -> NaN (for rendering)."""
    if isinstance(obj, dict):
        return {k: (float("nan") if v is None and k not in ("known_hz", "onset_s", "reason") else _unclean(v))
                for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unclean(v) for v in obj]
    return obj


def load_store(path: Path) -> dict:
    if not path.exists():
        return {"runs": {}}
    try:
        store = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path} exists but is not readable JSON ({e}); move it away to start afresh") from None
    if not isinstance(store, dict) or not isinstance(store.get("runs"), dict):
        raise ValueError(f"{path} exists but is not an eval_ood results file (no 'runs' object)")
    return store


# ==============================================================================================
# CLI
# ==============================================================================================

PARTS = ("hdm05", "authored", "loco")


def _csv(value: str | None, known, what: str, ap) -> list[str] | None:
    if value is None:
        return None
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in known]
    if bad or not items:
        ap.error(f"unknown {what} {', '.join(map(repr, bad)) or repr(value)}; choose from {', '.join(known)}")
    return items


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m anyact_training.eval.ood", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("results/condition_ood.md"), help="markdown path; the .json goes beside it")
    ap.add_argument("--label", default="current", help="the name of this run's column (default: current)")
    ap.add_argument("--graph", type=Path, default=None,
                    help="cue graph to evaluate (.onnx or its folder; default: models/condition)")
    ap.add_argument("--candidates", type=int, default=None,
                    help="best-of-K: passed to generate(candidates=K) if the runtime has it")
    ap.add_argument("--cue-scale", type=float, default=None, help="passed to generate(cue_scale=...) (runtime default 2)")
    ap.add_argument("--refine", type=float, default=0.0,
                    help="cue-fit refinement strength in (0, 1] applied after generation (a post-process: give "
                         "the run its own --label); 0: off")
    ap.add_argument("--parts", default=None,
                    help=f"comma-separated subset of {','.join(PARTS)} (default: all; loco runs only with --graph-loco)")
    fam_names = [v[0] for v in HDM05_PROMPTS.values()] + list(AUTHORED)
    ap.add_argument("--families", default=None, help="comma-separated subset of families: " + ", ".join(fam_names))
    ap.add_argument("--hdm05", type=Path, default=Path("data/ood/hdm05"), help="`make ood-data` output")
    ap.add_argument("--data", type=Path, default=Path("data/processed"), help="`make data` output (leave-content-out)")
    ap.add_argument("--takes", type=int, default=None, help="HDM05 takes per class (default 4; --quick 1)")
    ap.add_argument("--cameras", type=int, default=None, help="cameras per HDM05 take (default 2; --quick 1)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per case (default 3; --quick 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--views", default=None, help=f"authored views (default all: {','.join(VIEWS)}; --quick side)")
    ap.add_argument("--proportions", default=None,
                    help=f"authored proportions (default all: {','.join(PROPORTIONS)}; --quick human)")
    ap.add_argument("--authored-seconds", type=float, default=None, help="authored cue length (default 8; --quick 7)")
    ap.add_argument("--graph-loco", type=Path, default=None, help="leave-content-out cue graph (.onnx or its folder)")
    ap.add_argument("--loco-content", default="wave", help="the content group left out (prefix of the manifest's content names)")
    ap.add_argument("--loco-takes", type=int, default=None, help="test takes of that group (default 12; --quick 2)")
    ap.add_argument("--threads", type=int, default=None,
                    help="onnxruntime intra-op threads (default: $ANYACT_THREADS, else the runtime's 2)")
    ap.add_argument("--quick", action="store_true",
                    help="a small run for tests: 1 seed, 1 take, 1 camera, side view, human proportions")
    args = ap.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)

    q = args.quick
    defaults = dict(takes=(1, 4), cameras=(1, 2), seeds=(1, 3), loco_takes=(2, 12), authored_seconds=(7.0, 8.0))
    for name, (quick, full) in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, quick if q else full)
    for name in ("takes", "cameras", "seeds", "loco_takes"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not (2 * 1 / MIN_RHYTHM_HZ <= args.authored_seconds <= MAX_SECONDS):
        ap.error(f"--authored-seconds must be in [{2 / MIN_RHYTHM_HZ:.2f}, {MAX_SECONDS:g}] (two periods of "
                 f"{MIN_RHYTHM_HZ} Hz for the rhythm check, at most the model's {MAX_SECONDS:g} s), got {args.authored_seconds}")
    if args.seed < 0:
        ap.error(f"--seed must be >= 0, got {args.seed}")
    args.seed_list = [args.seed * 1000 + k for k in range(args.seeds)]
    label = args.label.strip()
    if not label or any(c in label for c in "|`\n\r"):
        ap.error(f"--label must be a non-empty name without '|', '`' or newlines, got {args.label!r}")
    args.label = label
    if args.out.suffix != ".md":
        ap.error(f"--out must be a .md path (the .json is written beside it), got {args.out}")
    args.parts = _csv(args.parts, PARTS, "part", ap) or list(PARTS)
    args.families = _csv(args.families, fam_names, "family", ap)
    args.views = _csv(args.views, list(VIEWS), "view", ap) or (["side"] if q else list(VIEWS))
    args.proportions = _csv(args.proportions, list(PROPORTIONS), "proportions", ap) or (["human"] if q else list(PROPORTIONS))
    if args.families:
        hdm = [f for f in args.families if f not in AUTHORED]
        if not hdm and "hdm05" in args.parts and args.parts != list(PARTS):
            ap.error("--families names no HDM05 family but --parts asks for hdm05")
    threads = args.threads
    if threads is None and os.environ.get("ANYACT_THREADS"):
        try:
            threads = int(os.environ["ANYACT_THREADS"])
        except ValueError:
            ap.error(f"ANYACT_THREADS must be an integer, got {os.environ['ANYACT_THREADS']!r}")
    if threads is not None and threads < 1:
        ap.error(f"threads must be >= 1, got {threads}")
    args.threads = threads
    if args.candidates is not None:
        if args.candidates < 1:
            ap.error(f"--candidates must be >= 1, got {args.candidates}")
        if not runtime_supports_candidates():
            ap.error("--candidates: this runtime's generate() has no candidates= parameter (best-of-K is not "
                     "available); drop --candidates")
    if not (np.isfinite(args.refine) and 0.0 <= args.refine <= 1.0):
        ap.error(f"--refine must be a strength in [0, 1], got {args.refine}")
    if args.cue_scale is not None and not (np.isfinite(args.cue_scale) and args.cue_scale >= 0):
        ap.error(f"--cue-scale must be a finite number >= 0, got {args.cue_scale}")
    if args.threads is not None:
        # the runtime reads this when it creates a session (sessions.py); sessions made before keep theirs
        sessions.INTRA_OP_THREADS = args.threads
    for name in ("graph", "graph_loco"):
        path = getattr(args, name)
        if path is not None:
            try:
                setattr(args, name, check_cue_graph(path))
            except (ValueError, AnyActError) as e:
                ap.error(f"--{name.replace('_', '-')}: {e}")
    return args


def main(argv=None, hdm05_loader: Callable[[Path], list[dict]] | None = None, log=None) -> int:
    """``hdm05_loader`` replaces ``ood_data.load_hdm05`` (tests)."""
    args = parse_args(argv)
    log = log or (lambda msg: print(msg, flush=True))
    json_path = args.out.with_suffix(".json")
    try:
        store = load_store(json_path)
    except ValueError as e:
        print(f"eval_ood: error: {e}", file=sys.stderr)
        return 2
    options = {}
    if args.candidates is not None:
        options["candidates"] = args.candidates
    if args.cue_scale is not None:
        options["cue_scale"] = args.cue_scale

    takes = None
    if "hdm05" in args.parts and (not args.families or any(f not in AUTHORED for f in args.families)):
        try:
            takes = (hdm05_loader or load_hdm05_takes)(args.hdm05)
        except ValueError as e:
            print(f"eval_ood: error: {e}", file=sys.stderr)
            return 2
        if not takes:
            print(f"eval_ood: error: no HDM05 take in {args.hdm05}", file=sys.stderr)
            return 2
        try:
            for t in takes:
                hdm05_family(t["cls"])
        except ValueError as e:
            print(f"eval_ood: error: {e}", file=sys.stderr)
            return 2

    t0, c0 = time.perf_counter(), time.process_time()
    gen = Generator(options, refine=args.refine)
    families, cases, not_run, notes = [], [], {}, []
    with gen.graph(args.graph):
        if takes is not None:
            fam, cas, more = run_hdm05(gen, takes, args, log)
            families += fam
            cases += cas
            notes += more
            notes.append(f"HDM05: {len({c['take'] for c in cas})} takes, {args.cameras} camera(s) each, "
                         f"{len(args.seed_list)} seed(s), clipped to {MAX_SECONDS:g} s; no rhythm check (single repetitions, "
                         f"shorter than two periods of {MIN_RHYTHM_HZ} Hz).")
        elif "hdm05" in args.parts:
            not_run["HDM05"] = "no HDM05 family among --families"
        else:
            not_run["HDM05"] = "not asked for (--parts)"
        if "authored" in args.parts and (not args.families or any(f in AUTHORED for f in args.families)):
            fam, cas = run_authored(gen, args, log)
            families += fam
            cases += cas
            notes.append(f"Authored: views {', '.join(args.views)} (pitch {VIEW_PITCH_DEG:g} deg, 4 m, fov 55 deg), "
                         f"proportions {', '.join(args.proportions)}, {args.authored_seconds:g} s each, "
                         f"{len(args.seed_list)} seed(s); frequencies drawn per case from each family's range.")
        else:
            not_run["Authored"] = "not asked for (--parts / --families)"
    if "loco" in args.parts and args.graph_loco is not None:
        try:
            loco = run_loco(gen, args, log)
        except ValueError as e:
            print(f"eval_ood: error: {e}", file=sys.stderr)
            return 2
    else:
        reason = "no --graph-loco given (the leave-content-out graph is trained separately)" \
            if args.graph_loco is None else "not asked for (--parts)"
        loco = {"status": "not run", "reason": reason}
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    timing = dict(gen.timing)
    if timing["cue_calls"]:
        timing["cue_s_per_10s_motion"] = timing["cue_s"] / (timing["cue_frames"] / FPS) * 10.0
    run = {
        "command": "python -m anyact_training.eval.ood " + " ".join(shlex.quote(a) for a in args.argv),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "graph": str(args.graph) if args.graph else "models/condition (shipped)",
        "options": options, "refine": args.refine, "threads": args.threads or sessions.INTRA_OP_THREADS,
        "seeds": args.seed_list, "wall_s": wall, "cpu_s": cpu, "timing": timing, "notes": notes, "not_run": not_run,
        "families": families, "summary": summarize(families), "loco": loco, "cases": cases,
    }
    store["runs"][args.label] = _clean(run)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(store, indent=1) + "\n")
    md = render_markdown(_unclean(store))
    args.out.write_text(md)
    log(md)
    log(f"wrote {args.out} and {json_path} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
