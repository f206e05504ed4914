"""Procedural motion (:mod:`anyact_training.synth.motion`): the families down on the floor or a seat:
sitting down, lying down, crawling."""
from __future__ import annotations

import math

import numpy as np

from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.motion import forward_kinematics

from .rig import (
    ANKLE_HEIGHT,
    ARMS,
    CHEST,
    FPS,
    HEAD,
    HIPS,
    L_FORE,
    L_SHIN,
    L_THIGH,
    L_UPPER,
    LEGS,
    NECK,
    REST_VEC,
    SIDE,
    SPINE,
    TOE_HEIGHT,
    Spec,
    apply,
    deg,
    ease,
    head_level,
    hip_offsets,
    joint,
    keep_reach,
    keys,
    leg_reach,
    max_root_height,
    mirror,
    rand_u,
    rx,
    ry,
    standing,
    to_local,
    upper_body,
)

_J = sk.JOINT_INDEX


def sit(rng, t, params):
    spec = standing(rng, t, params)
    seconds = t[-1] + 1.0 / FPS
    times, vals = [0.0], [0.0]
    now = rand_u(rng, 0.2, 1.0)
    reps = 0
    while True:
        dn, hold, upd, rest = rand_u(rng, 0.9, 1.8), rand_u(rng, 0.4, 2.0), rand_u(rng, 0.9, 1.8), rand_u(rng, 0.4, 1.5)
        if now + dn + hold + upd > seconds - 0.2 and reps > 0:
            break
        if reps == 0 and now + dn + hold + upd > seconds - 0.2:   # squeeze one repetition in
            scale = (seconds - 0.2 - now) / (dn + hold + upd)
            dn, hold, upd = dn * scale, hold * scale, upd * scale
        times += [now, now + dn, now + dn + hold, now + dn + hold + upd]
        vals += [0.0, 1.0, 1.0, 0.0]
        now += dn + hold + upd + rest
        reps += 1
        if reps == 3:
            break
    times.append(max(now, times[-1]) + 1.0)
    vals.append(0.0)
    p = keys(t, times, vals)
    seat = rand_u(rng, 0.42, 0.52)                 # Hips joint height when seated
    back = rand_u(rng, 0.28, 0.38)
    extra = deg(rng, 20, 35)
    seated = deg(rng, 0, 15)
    lean = seated * p + extra * 4 * p * (1 - p)
    spec.pelvis[:, 0] = 0.5 * lean
    spec.spine[:, 0] = 0.25 * lean
    spec.chest[:, 0] = 0.25 * lean
    head_level(spec, 0.7)
    spec.root[:, 2] += -back * (p + 0.25 * p * (1 - p))
    knee = rand_u(rng, 4, 12)
    spec.root[:, 1] = 0
    stand_h = float(np.min(max_root_height(spec, leg_reach(knee))[p < 1e-6])) if (p < 1e-6).any() else 0.0
    seat_root = seat - sk.OFFSETS[HIPS][1]
    spec.root[:, 1] = stand_h + (seat_root - stand_h) * (p - 0.1 * p * (1 - p))
    keep_reach(spec)
    for s in (0, 1):
        spec.knee_out[s][:] = abs(spec.foot_yaw[s][0]) * 0.5 + deg(rng, 0, 6)
    style = ("forward", "thighs", "sides")[int(rng.integers(3))]
    for s in (0, 1):
        ch = spec.arms[s]
        if style == "forward":
            ch["elev"] = deg(rng, 6, 12) + deg(rng, 60, 85) * np.clip(p * 1.4, 0, 1)
            ch["plane"][:] = deg(rng, 80, 90)
            ch["elbow"][:] = deg(rng, 5, 20)
        elif style == "thighs":
            ch["elev"] = deg(rng, 6, 12) + deg(rng, 20, 35) * p
            ch["plane"][:] = deg(rng, 75, 90)
            ch["elbow"] = deg(rng, 10, 20) + deg(rng, 20, 40) * p
            ch["rot"][:] = deg(rng, -30, -10)
        else:
            ch["elev"][:] = deg(rng, 6, 18)
            ch["plane"][:] = deg(rng, 10, 40)
            ch["elbow"] = deg(rng, 8, 20) + deg(rng, 0, 20) * p
    params.update(repetitions=reps, seat_hips_height_m=round(seat, 3), hips_back_m=round(back, 3),
                  arms=style, standing_knee_bend_deg=round(knee, 1))
    return spec


def lie(rng, t, params):
    spec = standing(rng, t, params)
    seconds = t[-1] + 1.0 / FPS
    legs = "bent" if rng.random() < 0.5 else "straight"
    arms_lying = "sides" if rng.random() < 0.7 else "overhead"
    lead, tail = rand_u(rng, 0.2, 0.8), rand_u(rng, 0.2, 0.8)
    trans = rng.uniform(0.7, 1.3, 6)
    hold = rand_u(rng, 0.5, 2.5)
    pause = rng.uniform(0.0, 0.3, 4)
    total = lead + trans.sum() + hold + pause.sum() + tail
    scale = (seconds - 0.05) / total if total > seconds - 0.05 else 1.0
    trans, hold, pause, lead = trans * scale, hold * scale, pause * scale, lead * scale
    steps = [lead, trans[0], pause[0], trans[1], pause[1], trans[2], hold, trans[3], pause[2], trans[4], pause[3], trans[5]]
    times = np.concatenate([[0.0], np.cumsum(steps)])
    # poses: stand S, crouch C, sit on the floor F, lie L
    hips_h = sk.OFFSETS[HIPS][1]
    spec.root[:, 1] = 0.0
    stand_h = float(np.min(max_root_height(spec, leg_reach(rand_u(rng, 4, 12)))))
    crouch_h, floor_h, lie_h = rand_u(rng, 0.48, 0.56), rand_u(rng, 0.11, 0.14), rand_u(rng, 0.095, 0.115)
    crouch_z, floor_z, lie_z = -rand_u(rng, 0.08, 0.15), -rand_u(rng, 0.42, 0.5), -rand_u(rng, 0.48, 0.56)
    # name:      S        C                 F                   L
    pose = {
        "y": [stand_h, crouch_h - hips_h, floor_h - hips_h, lie_h - hips_h],
        "z": [0.0, crouch_z, floor_z, lie_z],
        "pelvis": [0.0, deg(rng, 30, 45), deg(rng, -20, -5), math.radians(-88.0)],
        "spine": [0.0, deg(rng, 10, 20), deg(rng, 10, 20), deg(rng, -4, 2)],
        "chest": [0.0, deg(rng, 8, 15), deg(rng, 8, 15), deg(rng, -3, 2)],
        "neck": [0.0, deg(rng, -25, -10), deg(rng, -10, 5), deg(rng, 5, 15)],
        "head": [0.0, deg(rng, -20, -5), deg(rng, -5, 5), deg(rng, 0, 10)],
        "elev": [deg(rng, 6, 14), deg(rng, 40, 60), deg(rng, 25, 45),     # seated: hands towards the knees
                 deg(rng, 8, 20) if arms_lying == "sides" else deg(rng, 160, 175)],
        "plane": [deg(rng, 10, 40), deg(rng, 75, 90), deg(rng, 75, 90), deg(rng, 0, 20)],
        "elbow": [deg(rng, 8, 20), deg(rng, 10, 30), deg(rng, 15, 35), deg(rng, 5, 20)],
    }
    order = [0, 0, 1, 1, 2, 2, 3, 3, 2, 2, 1, 1, 0]        # S->C->F->L, hold, L->F->C->S
    key_t = times
    val = {k: [v[i] for i in order] for k, v in pose.items()}
    spec.root[:, 1] = keys(t, key_t, val["y"])
    spec.root[:, 2] = spec.root[:, 2] + keys(t, key_t, val["z"])
    spec.pelvis[:, 0] = keys(t, key_t, val["pelvis"])
    for arr, k in ((spec.spine, "spine"), (spec.chest, "chest"), (spec.neck, "neck"), (spec.head, "head")):
        arr[:, 0] = keys(t, key_t, val[k])
    for s in (0, 1):
        ch = spec.arms[s]
        for k in ("elev", "plane", "elbow"):
            ch[k] = keys(t, key_t, val[k])
        ch["wrist"][:] = deg(rng, 0, 15)
        spec.knee_out[s][:] = deg(rng, 0, 10)
    if legs == "straight":
        # legs slide out while lying back (F -> L) and back in while sitting up (L -> F)
        out = np.zeros(13)
        out[6:8] = 1.0
        w = keys(t, key_t, out)
        foot_lie = math.radians(-90.0) + deg(rng, -10, 10)    # toes up, resting on the heel
        for s in (0, 1):
            planted = spec.toes[s][0].copy()
            yaw0 = spec.foot_yaw[s][0]
            # the ankle a nearly straight leg away from the lying hip joint, resting on the heel
            hip = np.array([0.0, lie_h - hips_h, lie_z]) + sk.OFFSETS[HIPS] + rx(pose["pelvis"][3]) @ REST_VEC[LEGS[s][0]]
            ankle_lie = np.array([SIDE[s] * rand_u(rng, 0.08, 0.15), 0.085, 0.0])
            gap = leg_reach(rand_u(rng, 3, 12)) ** 2 - (hip[0] - ankle_lie[0]) ** 2 - (hip[1] - ankle_lie[1]) ** 2
            ankle_lie[2] = hip[2] + math.sqrt(gap)
            toe_lie = ankle_lie + ry(yaw0 * 1.5) @ rx(foot_lie) @ REST_VEC[LEGS[s][3]]
            spec.toes[s] = (1 - w[:, None]) * planted + w[:, None] * toe_lie
            spec.foot_pitch[s] = w * foot_lie
            spec.foot_yaw[s] = yaw0 * (1 + 0.5 * w)
            spec.contact[:, s] = w < 1e-9
    keep_reach(spec)
    params.update(legs=legs, arms_lying=arms_lying, lying_hold_s=round(hold, 2),
                  lying_hips_height_m=round(lie_h, 3))
    return spec


def crawl(rng, t, f, params):
    spec = Spec.neutral(t)
    n = len(t)
    stride = rand_u(rng, 0.15, 0.32)
    duty = rand_u(rng, 0.6, 0.75)
    lag = rand_u(rng, 0.0, 0.1)
    v = stride * f
    phase0 = rand_u(rng, 0, 1)
    hand_w, knee_w = rand_u(rng, 0.15, 0.22), rand_u(rng, 0.08, 0.12)
    knee_h = 0.065
    thigh_tilt = deg(rng, -8, 10)                 # + : knees behind the hips
    hip_joint_h = knee_h + L_THIGH * math.cos(thigh_tilt) + 0.01
    params.update(stride_m=round(stride, 3), duty_factor=round(duty, 3), speed_m_s=round(v, 3),
                  hand_half_width_m=round(hand_w, 3), knee_half_width_m=round(knee_w, 3))

    def limb(phase_off, anchor_z, lift):
        """Per-frame (z, lift, stance) of a limb that plants every cycle, centred on anchor_z + v t."""
        c = t * f + phase0 + phase_off
        k = np.floor(c)
        u = c - k
        stance = u < duty
        t_mid = (k + duty / 2 - phase0 - phase_off) / f
        z_k = anchor_z + v * t_mid
        us = np.clip((u - duty) / (1 - duty), 0, 1)
        z = np.where(stance, z_k, z_k + stride * ease(us))
        y = np.where(stance, 0.0, lift * np.sin(np.pi * us))
        return z, y, stance

    # trunk: roughly horizontal, shoulders high enough for nearly straight arms on the floor
    spec.root[:, 2] = v * t
    spec.root[:, 0] = rand_u(rng, 0.005, 0.02) * np.sin(2 * np.pi * (t * f + phase0))
    spec.root[:, 1] = hip_joint_h - sk.OFFSETS[HIPS][1] + 0.006 * np.cos(4 * np.pi * (t * f + phase0))
    pelvis_share = rand_u(rng, 0.75, 0.9)
    # shoulders as high as lets a planted hand reach at the ends of its stance (98.5% of the arm)
    hand_ahead = rand_u(rng, 0.0, 0.04)
    dx = hand_w - abs(REST_VEC[ARMS[0][0]][0] + REST_VEC[ARMS[0][1]][0])
    dz = stride * duty / 2 + hand_ahead
    shoulder_h = 0.04 + math.sqrt((0.985 * (L_UPPER[0] + L_FORE[0])) ** 2 - dx ** 2 - dz ** 2)
    pitch_total = _shoulders_over_hands(hip_joint_h, shoulder_h, pelvis_share)   # Hips at hip_joint_h (root y)
    spec.pelvis[:, 0] = pelvis_share * pitch_total
    spec.spine[:, 0] = 0.5 * (1 - pelvis_share) * pitch_total
    spec.chest[:, 0] = 0.5 * (1 - pelvis_share) * pitch_total
    spec.pelvis[:, 1] = deg(rng, 1, 4) * np.sin(2 * np.pi * (t * f + phase0))
    spec.spine[:, 2] = deg(rng, 1, 4) * np.sin(2 * np.pi * (t * f + phase0) + 0.5)
    spec.neck[:, 0] = -(pitch_total - deg(rng, 20, 45)) * 0.6
    spec.head[:, 0] = -(pitch_total - math.radians(30)) * 0.4 + deg(rng, 1, 4) * np.sin(4 * np.pi * (t * f + phase0))

    # positions of the hips and shoulders at rest pitch (for anchoring the limbs)
    pelvis_m = spec.pelvis_matrix()
    off = hip_offsets(pelvis_m)
    shoulders_z = _shoulder_forward(spec)
    # knees: diagonal with the opposite hand; the foot rests on its top, sole up, toes behind
    foot_pitch = math.radians(180.0 - 12.0) - _rest_foot_pitch()
    knee_phase = (0.5 + lag, lag)              # left knee with the right hand, right knee with the left
    hand_phase = (0.0, 0.5)
    for s in (0, 1):
        hip_z = off[0, s, 2] + L_THIGH * math.sin(-thigh_tilt)
        z, y, st = limb(knee_phase[s], hip_z - L_SHIN * 0.98, rand_u(rng, 0.04, 0.07))
        ankle = np.stack([np.full(n, SIDE[s] * knee_w), 0.055 + y, z], -1)
        yaw = SIDE[s] * deg(rng, 0, 12)
        spec.foot_yaw[s][:] = yaw
        spec.foot_pitch[s][:] = foot_pitch
        spec.toe_bend[s][:] = deg(rng, -20, 0)
        spec.toes[s] = ankle + apply(ry(yaw) @ rx(foot_pitch), REST_VEC[LEGS[s][3]])
        spec.contact[:, s] = st
        spec.knee_out[s][:] = 0.0
    # hands: planted flat, fingers forward, elbows back
    for s in (0, 1):
        z, y, st = limb(hand_phase[s], shoulders_z + hand_ahead, rand_u(rng, 0.05, 0.09))
        target = np.stack([np.full(n, SIDE[s] * hand_w), 0.04 + y, z], -1)
        pole = np.tile(np.array([SIDE[s] * 0.4, 0.0, -1.0]), (n, 1))
        hand = rx(-np.pi / 2) @ ry(-np.pi / 2) @ ry(deg(rng, 0, 20))
        if s == 1:
            hand = mirror(hand)
        spec.arms[s]["ik"] = (target, pole, np.broadcast_to(hand, (n, 3, 3)))
        spec.arms[s]["clav_fwd"][:] = deg(rng, 0, 10)
        spec.arms[s]["elev"][:] = math.radians(80)
        spec.arms[s]["plane"][:] = math.radians(90)
    # sway and roll lift a shoulder a little: lower the body where a planted hand would be out of reach
    _, wp = upper_body(spec)
    drop = np.zeros(n)
    for s in (0, 1):
        d = spec.arms[s]["ik"][0] - wp[:, ARMS[s][1]]
        flat = np.sqrt(d[:, 0] ** 2 + d[:, 2] ** 2)
        limit = 0.985 * (L_UPPER[s] + L_FORE[s])
        need = -d[:, 1] - np.sqrt(np.clip(limit ** 2 - flat ** 2, 0.0, None))
        drop = np.maximum(drop, need)     # continuous in time: the lifted hand of a swing needs less
    smooth = np.convolve(np.pad(drop, 2, mode="edge"), np.ones(5) / 5, mode="valid")
    spec.root[:, 1] -= np.maximum(drop, smooth)
    params["body_lowered_m"] = round(float(drop.max()), 4)
    return spec


def _rest_foot_pitch() -> float:
    return math.asin((ANKLE_HEIGHT - TOE_HEIGHT) / np.linalg.norm(sk.OFFSETS[_J["Toes_L"]]))


def _shoulder_heights(pitch: np.ndarray, pelvis_share: float) -> np.ndarray:
    """Height of the shoulder (UpperArm) joints above Hips for trunks pitched forward by ``pitch`` (K,)."""
    k = len(pitch)
    g = np.tile(np.eye(3), (k, sk.NUM_JOINTS, 1, 1))
    g[:, HIPS] = rx(pelvis_share * pitch)
    g[:, SPINE] = g[:, HIPS] @ rx(0.5 * (1 - pelvis_share) * pitch)
    g[:, CHEST] = g[:, SPINE] @ rx(0.5 * (1 - pelvis_share) * pitch)
    for j in (NECK, HEAD, ARMS[0][0], ARMS[0][1]):
        g[:, j] = g[:, sk.PARENTS[j]]
    _, wp = forward_kinematics(to_local(g), np.zeros((k, 3)))
    return wp[:, ARMS[0][1], 1] - wp[:, HIPS, 1]


def _shoulders_over_hands(hips_h: float, reach: float, pelvis_share: float) -> float:
    """Trunk pitch (rad, 50-100 deg) that puts the shoulder joints ``reach`` above the floor when
    the Hips joint is ``hips_h`` above it."""
    pitch = np.radians(np.linspace(50.0, 100.0, 201))
    height = hips_h + _shoulder_heights(pitch, pelvis_share)   # decreasing in pitch
    return float(np.interp(reach, height[::-1], pitch[::-1]))


def _shoulder_forward(spec: Spec) -> float:
    """Mean forward position of the shoulder joints relative to the root at t = 0 (root z = 0)."""
    g = np.tile(np.eye(3), (1, sk.NUM_JOINTS, 1, 1))
    g[0, HIPS] = spec.pelvis_matrix()[0]
    for j, ang in ((SPINE, spec.spine), (CHEST, spec.chest)):
        g[0, j] = g[0, sk.PARENTS[j]] @ joint(ang[0, 0], ang[0, 1], ang[0, 2])
    for j in (NECK, HEAD, ARMS[0][0], ARMS[0][1], ARMS[1][0], ARMS[1][1]):
        g[0, j] = g[0, sk.PARENTS[j]]
    _, wp = forward_kinematics(to_local(g), np.zeros((1, 3)))
    return float(0.5 * (wp[0, ARMS[0][1], 2] + wp[0, ARMS[1][1], 2]))
