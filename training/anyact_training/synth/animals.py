"""Synthetic keypoint images: the animal rigs (quadrupeds, kangaroo, bird) and :func:`animal_figure`."""
from __future__ import annotations

import math

import numpy as np

from anyact_runtime.cue.keypoint_sets import AP10K
from anyact_runtime.motion.rotations import axis_angle_matrix, cross3, frame_from_lateral_up, unit_vector

from .animal_parts import (
    BIRD,
    GAITS,
    KANGAROO,
    QUAD,
    SPECIES,
    SPECIES_GAITS,
    coat_colours,
    head_parts,
    jitter_params,
    leg_cycle,
    tail_parts,
)
from .figures import (
    SLOT_CLOTH,
    SLOT_HARD,
    SLOT_SKIN,
    X_AXIS,
    Y_AXIS,
    Figure,
    Part,
    capsule_part,
    ellipsoid_part,
    jitter_colour,
    make_pattern,
    smoothstep,
    sphere_part,
    two_bone,
    yaw_pitch_dir,
)

__all__ = ["animal_figure"]


def _quadruped(species: str, p: dict, gait: str, phase: float, rng: np.random.Generator, rgb) -> tuple:
    g = GAITS[gait]
    dark = np.array([0.05, 0.04, 0.04])
    parts: list[Part] = []
    kp, rad = {}, {}
    L = p["body_len"]
    f1, f2, f3 = p["front"]
    h1, h2, h3 = p["hind"]
    paw = p["paw"]
    hf = 0.9 * (f1 + f2 + f3) + paw
    hh = 0.84 * (h1 + h2 + h3) + paw
    leg_len = f1 + f2 + f3
    c0 = np.array([0.0, 0.5 * (hf + hh), 0.0])
    if gait == "gallop":
        bob = g["bob"] * leg_len * math.sin(2 * math.pi * phase)
        pitch = math.radians(g["pitch"]) * math.sin(2 * math.pi * phase + 0.6)
    else:
        bob = g["bob"] * leg_len * math.cos(4 * math.pi * phase)
        pitch = 0.0
    rb = axis_angle_matrix(X_AXIS, -pitch)

    def body(q):   # torso-attached point -> posed
        return c0 + rb @ (np.asarray(q, float) - c0) + np.array([0.0, bob, 0.0])

    w = p["width"]
    chest, belly, rump = p["chest"], p["belly"], p["rump"]
    rot = rb
    parts.append(ellipsoid_part(body((0, hf + 0.35 * chest, L / 2 - 0.05 * L)), rot,
                            (chest * w, chest, 0.28 * L + 0.3 * chest), rgb, SLOT_SKIN, coat=True, tag="body",
                            fine=True))
    parts.append(ellipsoid_part(body((0, 0.5 * (hf + hh) + 0.3 * belly, 0)), rot, (belly * w, belly, 0.42 * L), rgb,
                            SLOT_SKIN, coat=True, tag="body", fine=True))
    rump_c = (0, hh + 0.35 * rump, -L / 2 + 0.02 * L)
    rump_len = 0.22 * L + 0.3 * rump
    parts.append(ellipsoid_part(body(rump_c), rot, (rump * w, rump, rump_len), rgb, SLOT_SKIN, coat=True,
                            tag="body", fine=True))
    # legs
    duty, stride, lift = g["duty"], g["stride"] * leg_len, g["lift"] * leg_len
    hoof_rgb = np.array([0.12, 0.1, 0.08]) if p.get("hoof") else rgb
    jitter = rng.normal(0, 0.04, 4) if gait == "stand" else np.zeros(4)
    for i, (name, side) in enumerate((("F", 1), ("F", -1), ("H", 1), ("H", -1))):
        off = g["offsets"][i]
        dz, dy, swing = leg_cycle(phase + off, duty, stride, lift)
        dz += jitter[i] * leg_len
        lr = "l" if side > 0 else "r"
        if name == "F":
            root = body((side * p["lat_f"], hf, L / 2))
            target = np.array([root[0], paw + dy, L / 2 + 0.04 * leg_len + dz])
            fold = 0.0 if swing < 0 else math.sin(math.pi * swing)
            ang = math.radians(12.0 - 95.0 * fold)          # wrist behind the paw; folds forward in swing
            wrist = target + f3 * np.array([0.0, math.cos(ang), -math.sin(ang)])
            elbow, wrist = two_bone(root, wrist, f1, f2, np.array([0.0, 0.0, -1.0]))
            paw_pt = wrist - f3 * np.array([0.0, math.cos(ang), -math.sin(ang)])
            r0, r1, r2 = p["front_r"]
            parts.append(capsule_part(root, elbow, r0, r1, rgb, SLOT_SKIN, coat=True, tag="leg"))
            parts.append(capsule_part(elbow, wrist, r1, r2, rgb, SLOT_SKIN, coat=True, tag="leg"))
            parts.append(capsule_part(wrist, paw_pt, r2, paw * 0.8, rgb, SLOT_SKIN, coat=True, tag="leg"))
            kp[f"{lr}_shoulder"], rad[f"{lr}_shoulder"] = root, chest * w
            kp[f"{lr}_elbow"], rad[f"{lr}_elbow"] = elbow, 1.3 * r1
            kp[f"{lr}_front_paw"], rad[f"{lr}_front_paw"] = paw_pt, paw
        else:
            root = body((side * p["lat_h"], hh, -L / 2))
            target = np.array([root[0], paw + dy, -L / 2 - 0.06 * leg_len + dz])
            fold = 0.0 if swing < 0 else math.sin(math.pi * swing)
            ang = math.radians(18.0 + 30.0 * fold)          # hock behind the paw
            hock = target + h3 * np.array([0.0, math.cos(ang), -math.sin(ang)])
            knee, hock = two_bone(root, hock, h1, h2, np.array([0.0, 0.0, 1.0]))
            paw_pt = hock - h3 * np.array([0.0, math.cos(ang), -math.sin(ang)])
            r0, r1, r2 = p["hind_r"]
            parts.append(capsule_part(root, knee, r0, r1, rgb, SLOT_SKIN, coat=True, tag="leg"))
            parts.append(capsule_part(knee, hock, r1, r2, rgb, SLOT_SKIN, coat=True, tag="leg"))
            parts.append(capsule_part(hock, paw_pt, r2, paw * 0.8, rgb, SLOT_SKIN, coat=True, tag="leg"))
            kp[f"{lr}_hip"], rad[f"{lr}_hip"] = root, rump * w
            kp[f"{lr}_knee"], rad[f"{lr}_knee"] = knee, 0.5 * (r0 + r1)
            kp[f"{lr}_back_paw"], rad[f"{lr}_back_paw"] = paw_pt, paw
        d_paw = np.array([0.0, 0.0, 1.0])
        parts.append(ellipsoid_part(paw_pt + 0.3 * paw * d_paw - np.array([0, 0.1 * paw, 0]), np.eye(3),
                                (paw * 1.05, paw * 0.8, paw * 1.4), hoof_rgb,
                                SLOT_HARD if p.get("hoof") else SLOT_SKIN, coat=not p.get("hoof"), tag="leg"))
    # neck, head, tail
    neck0 = body((0, hf + 0.75 * chest, L / 2 + 0.12 * L))
    yaw_h = rng.normal(0, 0.3) if gait in ("stand", "walk") else rng.normal(0, 0.12)
    np_ = math.radians(p["neck_pitch"] + rng.normal(0, 10)) + pitch
    neck_dir = yaw_pitch_dir(0.5 * yaw_h, np_)
    head_fwd = yaw_pitch_dir(yaw_h, math.radians(p["head_pitch"] + rng.normal(0, 12)) + pitch)
    style = str(rng.choice(p["ears"]))
    centre, hb, neck1 = head_parts(parts, kp, rad, p, rgb, neck0, neck_dir, p["neck_len"], head_fwd, dark,
                                    ears_style=style)
    if p.get("mane"):
        mane = np.clip(rgb * 0.35, 0, 1) if rng.random() < 0.7 else jitter_colour(rng, (0.9, 0.88, 0.8))
        up_n = unit_vector(cross3(neck_dir, cross3(np.array([0, 1.0, 0]), neck_dir)))
        parts.append(capsule_part(neck0 + 0.6 * p["neck_r"][0] * up_n, neck1 + 0.6 * p["neck_r"][1] * up_n,
                              0.55 * p["neck_r"][0], 0.5 * p["neck_r"][1], mane, SLOT_CLOTH))
        tail_rgb = mane
    else:
        tail_rgb = rgb
    if p.get("horns") and rng.random() < 0.5:
        for s in (1, -1):
            base = centre + hb @ (np.array(p["skull"]) * unit_vector(np.array([s * 0.5, 0.8, 0.1])))
            parts.append(capsule_part(base, base + p["skull"][0] * 1.2 * unit_vector(s * hb[:, 0] + 0.8 * hb[:, 1]),
                                  0.025 * p["size"], 0.008, (0.85, 0.8, 0.7), SLOT_HARD))
    tail_root = body((0, hh + 0.55 * rump, -L / 2 + 0.02 * L - 0.85 * rump_len))
    tp = rng.uniform(*p["tail_pitch"])
    wag = 0.35 * math.sin(2 * math.pi * phase * 2) if species == "dog" else rng.normal(0, 0.15)
    tail_parts(parts, p, tail_rgb, tail_root, tp + math.degrees(pitch), rng.uniform(*p["tail_curl"]), wag,
          coat=tail_rgb is rgb)
    kp["tail_root"], rad["tail_root"] = tail_root, max(p["tail_r"][0], 0.7 * rump * w)
    cycle = stride / duty if duty < 1 else 0.0
    return parts, kp, rad, cycle


def _kangaroo(p: dict, phase: float, rng: np.random.Generator, rgb) -> tuple:
    dark = np.array([0.05, 0.04, 0.04])
    parts: list[Part] = []
    kp, rad = {}, {}
    t = phase % 1.0
    stance = 0.4
    l1, l2, l3 = p["thigh"], p["shin"], p["foot"]
    stand_h = 0.62 * (l1 + l2)
    stride = 0.9 * (l1 + l2 + l3)
    if t < stance:   # on the ground: crouch, feet flat, body passes over the feet
        u = t / stance
        hip_y = stand_h - 0.18 * (l1 + l2) * math.sin(math.pi * u) + p["hind_r"][2]
        hock_dz = stride * (0.25 - 0.6 * u)      # hock relative to the hip
        foot_ang = math.radians(-5 + 45 * max(0.0, u - 0.6) / 0.4)   # heel lifts at push-off
        body_pitch = math.radians(45 - 10 * u)
        airborne = 0.0
    else:            # flight: legs trail backwards then swing forwards for the landing
        s = (t - stance) / (1 - stance)
        airborne = math.sin(math.pi * s)
        hip_y = stand_h + 0.3 * (l1 + l2) * airborne
        hock_dz = stride * (-0.35 + 0.6 * float(smoothstep(np.array(s))))
        foot_ang = math.radians(40 - 45 * s)
        body_pitch = math.radians(35 - 15 * airborne)
    hip_c = np.array([0.0, hip_y, 0.0])
    axis = np.array([0.0, math.sin(body_pitch), math.cos(body_pitch)])
    rot = frame_from_lateral_up(np.array([1.0, 0, 0]), cross3(axis, np.array([1.0, 0, 0])))   # (lat, up, fwd=axis)
    L, br, w = p["body_len"], p["body_r"], p["width"]
    parts.append(ellipsoid_part(hip_c + 0.28 * L * axis + 0.1 * br * rot[:, 1], rot, (br * w * 1.05, br * 1.05, 0.42 * L), rgb,
                            SLOT_SKIN, coat=True, tag="body", fine=True))
    parts.append(ellipsoid_part(hip_c + 0.78 * L * axis + 0.02 * rot[:, 1], rot, (br * w * 0.7, br * 0.72, 0.25 * L),
                            rgb, SLOT_SKIN, coat=True, tag="body", fine=True))
    # hind legs (in phase)
    r0, r1, r2 = p["hind_r"]
    for s in (1, -1):
        lr = "l" if s > 0 else "r"
        hip = hip_c + np.array([s * p["lat_h"], 0.0, 0.0])
        if airborne > 0:
            hock_t = hip + np.array([0.0, -(l1 + l2) * (0.8 + 0.15 * airborne), hock_dz])
        else:
            hock_t = np.array([hip[0], r2 + l3 * math.sin(max(foot_ang, 0.0)), hock_dz])
        knee, hock = two_bone(hip, hock_t, l1, l2, np.array([0.0, 0.0, 1.0]))
        toe = hock + l3 * np.array([0.0, -math.sin(foot_ang), math.cos(foot_ang)])
        parts.append(capsule_part(hip, knee, r0, r1 * 1.4, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(capsule_part(knee, hock, r1, r2, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(capsule_part(hock, toe, r2, r2 * 0.8, rgb, SLOT_SKIN, coat=True, tag="leg"))
        kp[f"{lr}_hip"], rad[f"{lr}_hip"] = hip, br * w
        kp[f"{lr}_knee"], rad[f"{lr}_knee"] = knee, r1 * 1.5
        kp[f"{lr}_back_paw"], rad[f"{lr}_back_paw"] = hock + 0.8 * (toe - hock), r2
    # small front legs held forward
    f1, f2, f3 = p["front"]
    fr0, fr1 = p["front_r"]
    for s in (1, -1):
        lr = "l" if s > 0 else "r"
        sh = hip_c + 0.85 * L * axis + s * p["lat_f"] * rot[:, 0] - 0.03 * rot[:, 1]
        swing = 0.25 * math.sin(2 * math.pi * t) + rng.normal(0, 0.1)
        elbow = sh + f1 * unit_vector(-rot[:, 1] * math.cos(0.5 + swing) + rot[:, 2] * 0.3 + 0.1 * s * rot[:, 0])
        wrist = elbow + f2 * unit_vector(np.array([0.0, -0.3, 1.0]) + 0.1 * s * rot[:, 0])
        paw_pt = wrist + f3 * unit_vector(np.array([0.0, -0.8, 0.6]))
        parts.append(capsule_part(sh, elbow, fr0, fr1, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(capsule_part(elbow, wrist, fr1, fr1 * 0.8, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(capsule_part(wrist, paw_pt, fr1 * 0.8, fr1 * 0.6, rgb, SLOT_SKIN, coat=True, tag="leg"))
        kp[f"{lr}_shoulder"], rad[f"{lr}_shoulder"] = sh, 0.7 * br * w
        kp[f"{lr}_elbow"], rad[f"{lr}_elbow"] = elbow, fr1 * 1.3
        kp[f"{lr}_front_paw"], rad[f"{lr}_front_paw"] = paw_pt, fr1
    # neck and head
    neck0 = hip_c + 0.98 * L * axis + 0.05 * rot[:, 1]
    neck_dir = unit_vector(axis + 1.2 * np.array([0.0, 1.0, 0.0]))
    yaw_h = rng.normal(0, 0.2)
    head_fwd = yaw_pitch_dir(yaw_h, math.radians(rng.normal(-5, 12)))
    head_parts(parts, kp, rad, p, rgb, neck0, neck_dir, p["neck_len"], head_fwd, dark, ears_style="tall")
    # tail: back and down to the ground, lifted in flight
    a = hip_c - 0.08 * L * axis          # the tail starts inside the body
    tail_root = None
    n = 4
    seg = p["tail_len"] / n
    r_a, r_b = p["tail_r"]
    pitch0 = -math.degrees(body_pitch) - 10 + 25 * airborne
    for i in range(n):
        d = yaw_pitch_dir(math.pi + rng.normal(0, 0.03), math.radians(pitch0 + (12 - 10 * airborne) * i))
        b = a + seg * d
        if b[1] < r_a * 0.5:   # tail rests on the ground
            b[1] = r_a * 0.5
        parts.append(capsule_part(a, b, r_a + (r_b - r_a) * i / n, r_a + (r_b - r_a) * (i + 1) / n, rgb, SLOT_SKIN,
                              coat=True, tag="tail"))
        if tail_root is None:            # where the tail leaves the rump, behind the haunches
            tail_root = a + 0.5 * (b - a)
        a = b
    kp["tail_root"], rad["tail_root"] = tail_root, r_a
    return parts, kp, rad, stride


def _bird(p: dict, gait: str, phase: float, rng: np.random.Generator, rgb) -> tuple:
    parts: list[Part] = []
    kp, rad = {}, {}
    t = phase % 1.0
    fem, tib, tar = p["femur"], p["tibia"], p["tarsus"]
    leg_rgb = jitter_colour(rng, [(0.95, 0.7, 0.2), (0.9, 0.5, 0.3), (0.3, 0.3, 0.3), (0.85, 0.6, 0.5)][
        rng.integers(4)])
    beak_rgb = leg_rgb if rng.random() < 0.7 else jitter_colour(rng, (0.2, 0.2, 0.2))
    stand = 0.8 * (tib + tar)
    if gait == "hop":
        stance = 0.45
        air = 0.0 if t < stance else math.sin(math.pi * (t - stance) / (1 - stance))
        crouch = math.sin(math.pi * t / stance) if t < stance else 0.0
        hip_y = stand - 0.2 * tib * crouch + 0.5 * tib * air
        feet = [(0.0, 0.35 * tib * air), (0.0, 0.35 * tib * air)]
        spread = rng.uniform(0.0, 0.3) + 0.6 * air * rng.uniform(0.5, 1.0)
        head_z = 0.0
        stride = 0.7 * (tib + tar)
    else:
        duty, stride = 0.6, 0.6 * (tib + tar)
        feet = []
        for off in (0.0, 0.5):
            dz, dy, _ = leg_cycle(t + off, duty, stride, 0.25 * tar)
            feet.append((dz, dy))
        hip_y = stand + 0.01 * math.cos(4 * math.pi * t)
        spread = rng.uniform(0.0, 0.25) if rng.random() < 0.8 else rng.uniform(0.5, 1.0)
        head_z = 0.04 * math.sin(4 * math.pi * t)          # pigeon head bob
    bp = math.radians(p["body_pitch"] + rng.normal(0, 6))
    rot = axis_angle_matrix(X_AXIS, -bp)   # nose up
    bx = np.array(p["body"])
    centre = np.array([0.0, hip_y + 0.45 * bx[1], 0.0])
    parts.append(ellipsoid_part(centre, rot, bx, rgb, SLOT_SKIN, coat=True, tag="body", fine=True))
    # tail feathers
    tail_root = centre + rot @ np.array([0.0, 0.25 * bx[1], -0.92 * bx[2]])
    tdir = yaw_pitch_dir(math.pi, math.radians(rng.uniform(5, 35)) + bp)
    trot = frame_from_lateral_up(np.array([1.0, 0, 0]), cross3(tdir, np.array([1.0, 0, 0])))
    parts.append(ellipsoid_part(tail_root + 0.3 * p["tail_len"] * tdir, trot,
                            (0.55 * bx[0] * rng.uniform(0.8, 1.4), 0.015, 0.55 * p["tail_len"]), rgb, SLOT_SKIN,
                            coat=True, tag="tail"))
    kp["tail_root"], rad["tail_root"] = tail_root, 0.03
    # legs
    r_tib, r_tar = p["leg_r"]
    for i, s in enumerate((1, -1)):
        lr = "l" if s > 0 else "r"
        hip = centre + rot @ np.array([s * p["hip_lat"], -0.35 * bx[1], -0.1 * bx[2]])
        knee = hip + fem * unit_vector(np.array([0.0, -0.5, 0.85]))
        dz, dy = feet[i]
        foot_t = np.array([hip[0], 0.012 + dy, knee[2] - 0.02 + dz])
        ankle, foot = two_bone(knee, foot_t, tib, tar, np.array([0.0, 0.0, -1.0]))
        parts.append(capsule_part(knee, ankle, r_tib, r_tib * 0.6, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(capsule_part(ankle, foot, r_tar, r_tar, leg_rgb, SLOT_HARD))
        for ang in (-0.5, 0.0, 0.5):
            parts.append(capsule_part(foot, foot + p["toe"] * yaw_pitch_dir(ang, -0.1), r_tar * 0.8, r_tar * 0.6, leg_rgb,
                                  SLOT_HARD))
        parts.append(capsule_part(foot, foot + 0.5 * p["toe"] * yaw_pitch_dir(math.pi, -0.1), r_tar * 0.8, r_tar * 0.6,
                              leg_rgb, SLOT_HARD))
        kp[f"{lr}_hip"], rad[f"{lr}_hip"] = hip, bx[0]
        kp[f"{lr}_knee"], rad[f"{lr}_knee"] = ankle, r_tib
        kp[f"{lr}_back_paw"], rad[f"{lr}_back_paw"] = foot, r_tar + 0.01
    # wings (= front legs): folded along the side or spread; flap when hopping
    w1, w2 = p["wing"]
    chord = p["wing_chord"]
    flap = math.sin(2 * math.pi * t) if gait == "hop" else 0.0
    wing_rgb = rgb if rng.random() < 0.6 else np.clip(rgb * rng.uniform(0.4, 0.8), 0, 1)
    for s in (1, -1):
        lr = "l" if s > 0 else "r"
        root = centre + rot @ np.array([s * 0.8 * bx[0], 0.45 * bx[1], 0.35 * bx[2]])
        d1 = unit_vector((1 - spread) * np.array([s * 0.25, -0.35, -0.4]) +
                   spread * np.array([s * 1.0, 0.25 + 0.5 * flap, 0.05]))
        wrist = root + w1 * d1
        d2 = unit_vector((1 - spread) * (rot @ np.array([s * 0.08, 0.05, -1.0])) +
                   spread * np.array([s * 1.0, 0.4 * flap, -0.35]))
        tip = wrist + w2 * d2
        normal = unit_vector((1 - spread) * np.array([s * 1.0, 0.0, 0.0]) + spread * np.array([0.0, 1.0, 0.0]))
        for a, b, seg_len, c in ((root, wrist, w1, chord), (wrist, tip, w2, 0.8 * chord)):
            seg = unit_vector(b - a)
            cd = unit_vector(cross3(normal, seg))
            if np.dot(cd, np.array([0.0, -0.4, -1.0])) < 0:
                cd = -cd
            r_ = np.stack([seg, cross3(cd, seg), cd], axis=1)   # (along, thickness, chord)
            parts.append(ellipsoid_part(0.5 * (a + b) + 0.35 * c * cd, r_, (0.55 * seg_len, 0.012, 0.55 * c), wing_rgb,
                                    SLOT_SKIN, coat=True, tag="wing"))
        kp[f"{lr}_shoulder"], rad[f"{lr}_shoulder"] = root, 0.025
        kp[f"{lr}_elbow"], rad[f"{lr}_elbow"] = wrist, 0.02
        kp[f"{lr}_front_paw"], rad[f"{lr}_front_paw"] = tip, 0.015
    # neck, head, beak
    neck0 = centre + rot @ np.array([0.0, 0.5 * bx[1], 0.75 * bx[2]])
    nd = unit_vector(np.array([0.0, 1.0, 0.35 + head_z * 5]))
    neck1 = neck0 + p["neck_len"] * nd
    parts.append(capsule_part(neck0, neck1, p["neck_r"] * 1.3, p["neck_r"], rgb, SLOT_SKIN, coat=True, tag="neck"))
    kp["neck"], rad["neck"] = neck0 + 0.33 * (neck1 - neck0), p["neck_r"]
    hr = p["head_r"]
    hc = neck1 + np.array([0.0, 0.5 * hr, 0.2 * hr + head_z])
    parts.append(sphere_part(hc, hr, rgb, SLOT_SKIN, coat=True, tag="head"))
    fwd = yaw_pitch_dir(rng.normal(0, 0.35), math.radians(rng.normal(-10, 12)))
    hb = frame_from_lateral_up(cross3(np.array([0.0, 1.0, 0.0]), fwd), np.array([0.0, 1.0, 0.0]))
    beak0 = hc + 0.8 * hr * hb[:, 2]
    beak1 = beak0 + p["beak_len"] * unit_vector(hb[:, 2] - 0.2 * hb[:, 1])
    parts.append(capsule_part(beak0, beak1, p["beak_r"], 0.003, beak_rgb, SLOT_HARD))
    kp["nose"], rad["nose"] = beak1, 0.015
    if rng.random() < 0.25:   # comb
        parts.append(ellipsoid_part(hc + 0.9 * hr * hb[:, 1], hb, (0.2 * hr, 0.45 * hr, 0.6 * hr), (0.85, 0.1, 0.1),
                                SLOT_HARD))
    e = np.array(p["eye"], float)
    for s, name in ((1, "l_eye"), (-1, "r_eye")):
        d = hb @ unit_vector(np.array([s * e[0], e[1], e[2]]))
        parts.append(sphere_part(hc + (hr - 0.3 * p["eye_r"]) * d, p["eye_r"], (0.03, 0.03, 0.03), SLOT_HARD))
        kp[name], rad[name] = hc + hr * d, 0.015
    return parts, kp, rad, stride


def animal_figure(rng: np.random.Generator, species: str | None = None, *, gait: str | None = None,
                  phase: float | None = None, yaw: float | None = None, params: dict | None = None,
                  rgb: np.ndarray | None = None) -> Figure:
    """A procedural animal of ``species`` (random of :data:`SPECIES` when None) at a random phase of
    one of its gaits, turned by a random global yaw about its centre; AP-10K keypoints.
    ``params``/``rgb`` (from a previous call's ``fig.params``) keep an individual across frames."""
    species = species or str(rng.choice(SPECIES))
    if species not in SPECIES:
        raise ValueError(f"unknown species {species!r}; expected one of {SPECIES}")
    gait = gait or str(rng.choice(SPECIES_GAITS[species]))
    if gait not in SPECIES_GAITS[species]:
        raise ValueError(f"{species} has no gait {gait!r}; it has {SPECIES_GAITS[species]}")
    phase = rng.random() if phase is None else float(phase)
    preset = QUAD.get(species) or {"kangaroo": KANGAROO, "bird": BIRD}[species]
    p = params if params is not None else jitter_params(preset, rng)
    rgb = coat_colours(rng, preset["colours"]) if rgb is None else rgb
    if species in QUAD:
        parts, kp, rad, cycle = _quadruped(species, p, gait, phase, rng, rgb)
        scale = p["body_len"]
    elif species == "kangaroo":
        parts, kp, rad, cycle = _kangaroo(p, phase, rng, rgb)
        scale = p["body_len"] * 1.5
    else:
        parts, kp, rad, cycle = _bird(p, gait, phase, rng, rgb)
        scale = 0.4
    pts = np.concatenate([np.stack([q.a for q in parts])] + [np.stack(list(kp.values()))])
    bbox = np.stack([pts.min(0) - 0.05, pts.max(0) + 0.05])
    pattern = make_pattern(rng, preset["patterns"], scale, bbox, rgb)
    fig = Figure(parts, np.array([kp[n] for n in AP10K]), np.array([rad[n] for n in AP10K]), pattern, "animal",
                 species)
    yaw = rng.uniform(0, 2 * math.pi) if yaw is None else float(yaw)
    t = np.eye(4)
    t[:3, :3] = axis_angle_matrix(Y_AXIS, yaw)
    fig.transform = t
    fig.gait, fig.phase, fig.params, fig.rgb, fig.cycle_distance = gait, phase, p, rgb, cycle
    return fig
