"""Procedural motion (:mod:`anyact_training.synth.motion`): the standing families: hops (in place, forward,
one foot), jumping jacks, squats, arm flaps and circles, head bobs."""
from __future__ import annotations

import math

import numpy as np

from anyact_runtime.motion.rotations import rotation_between

from .rig import (
    ANKLE_HEIGHT,
    GRAVITY,
    LEGS,
    REST_VEC,
    SIDE,
    Spec,
    apply,
    bump,
    deg,
    ease,
    fit_standing_height,
    hands_on_hips,
    head_level,
    hip_offsets,
    keys,
    leg_reach,
    max_root_height,
    rand_u,
    relaxed_arms,
    rx,
    ry,
    shoulder_rotation,
    standing,
    unit,
)

# ----------------------------------------------------------------------------------------------
# Families
# ----------------------------------------------------------------------------------------------

def hops(kind: str, rng: np.random.Generator, t: np.ndarray, f: float, params: dict) -> Spec:
    """Rhythmic hopping: kind in {"in_place", "forward", "one_foot", "jacks"}; ``f`` = hops / s."""
    spec = Spec.neutral(t)
    n = len(t)
    period = 1.0 / f
    if kind == "one_foot":
        q = rand_u(rng, max(0.3, 0.2 * f), max(0.5, 0.2 * f + 0.05))
    elif kind == "jacks":
        q = rand_u(rng, max(0.35, 0.2 * f), max(0.55, 0.2 * f + 0.05))
    else:
        q = rand_u(rng, max(0.4, 0.2 * f), 0.6)
    t_flight = q * period
    t_contact = period - t_flight
    v0 = GRAVITY * t_flight / 2.0
    extra = rand_u(rng, 0.0, 1.0) * 0.8 * GRAVITY * t_contact ** 2 / (2 * np.pi ** 2)
    phase0 = rand_u(rng, 0.0, 1.0)
    if kind == "forward":
        speed = rand_u(rng, 0.4, 1.4)
    elif kind == "one_foot" and rng.random() < 0.4:   # some one-footed hops drift forward
        speed = rand_u(rng, 0.0, 0.3)
    else:
        speed = 0.0
    params.update(flight_share=q, flight_s=t_flight, jump_height_m=GRAVITY * t_flight ** 2 / 8, speed_m_s=speed)

    def cycle(tt):
        c = tt * f + phase0
        k = np.floor(c)
        return k.astype(int), (c - k) * period

    def rel_height(tt):
        _, s = cycle(tt)
        tau = s - t_contact
        stance = -(v0 * t_contact / np.pi) * np.sin(np.pi * s / t_contact) - extra * bump(s / t_contact)
        return np.where(s < t_contact, stance, v0 * tau - 0.5 * GRAVITY * tau ** 2)

    k, s = cycle(t)
    stance = s < t_contact
    u_st = np.clip(s / t_contact, 0, 1)
    u_fl = np.clip((s - t_contact) / t_flight, 0, 1)
    rel = rel_height(t)
    dip = np.clip(-rel, 0, None)
    depth = max(float(dip.max()), 1e-3)

    # trunk: leans into the crouch, gaze kept ahead
    lean0 = deg(rng, 0, 10)
    lean = deg(rng, 10, 30) * dip / 0.25
    spec.pelvis[:, 0] = lean0 * 0.5 + 0.6 * lean
    spec.spine[:, 0] = lean0 * 0.25 + 0.2 * lean
    spec.chest[:, 0] = lean0 * 0.25 + 0.2 * lean
    head_level(spec)

    # feet: one pin per cycle and foot; heel drops mid-stance, rises for the push-off
    k_lo, k_hi = int(k.min()), int(k.max()) + 1
    t_mid = (np.arange(k_lo, k_hi + 1) + 0.5 * t_contact / period - phase0) / f
    t_to = (np.arange(k_lo, k_hi + 1) + t_contact / period - phase0) / f
    t_ld = (np.arange(k_lo, k_hi + 1) - phase0) / f
    sway_x = 0.0
    stance_sides = (0, 1)
    if kind == "one_foot":
        stance_sides = (int(rng.integers(2)),)
        sway_x = SIDE[stance_sides[0]] * rand_u(rng, 0.02, 0.05)
        params["side"] = "left" if stance_sides[0] == 0 else "right"
        spec.pelvis[:, 1] += -SIDE[stance_sides[0]] * deg(rng, 0, 4)   # hip drops a bit on the free side
        spec.spine[:, 1] += SIDE[stance_sides[0]] * deg(rng, 1, 5)     # trunk over the stance foot
    root_xz = lambda tt: np.stack([np.full_like(tt, sway_x), speed * tt], -1)  # noqa: E731

    w_in = rand_u(rng, 0.06, 0.12) if kind == "jacks" else rand_u(rng, 0.07, 0.14)
    w_out = rand_u(rng, 0.22, 0.38)
    out_in, out_out = deg(rng, 0, 12), deg(rng, 12, 30)
    parity = int(rng.integers(2))
    beta_air = deg(rng, 20, 40)
    beta_min = 0.0 if rng.random() < 0.6 else beta_air * rand_u(rng, 0.3, 0.7)
    tuck = min(0.12, rand_u(rng, 0.0, 0.6) * params["jump_height_m"] + 0.01)
    params.update(on_toes=bool(beta_min > 0), tuck_m=round(tuck, 3))
    if kind == "jacks":
        params.update(wide_half_width_m=round(w_out, 3), narrow_half_width_m=round(w_in, 3))
    kk = np.arange(k_lo, k_hi + 1)
    wide = ((kk + parity) % 2 == 0) if kind == "jacks" else np.zeros(len(kk), bool)
    ks = k - k_lo
    for side in stance_sides:
        sgn = SIDE[side]
        if kind == "one_foot":   # the stance foot goes under the body, which shifts over it
            half = np.full(len(kk), rand_u(rng, 0.0, 0.04))
        else:
            half = np.where(wide, w_out, w_in)
        yaw_k = sgn * np.where(wide, out_out, out_in) + np.deg2rad(rng.uniform(-2, 2, len(kk)))
        ankle_x = sgn * half
        ankle_z = root_xz(t_mid)[:, 1] + rand_u(rng, -0.02, 0.04) + rng.uniform(-0.01, 0.01, len(kk))
        pins = (np.stack([ankle_x, np.full(len(kk), ANKLE_HEIGHT), ankle_z], -1)
                + apply(ry(yaw_k), REST_VEC[LEGS[side][3]]))
        beta_st = beta_air + (beta_min - beta_air) * bump(u_st)
        rel_to = pins - np.concatenate([root_xz(t_to)[:, :1], np.zeros((len(kk), 1)), root_xz(t_to)[:, 1:]], -1)
        rel_ld = pins - np.concatenate([root_xz(t_ld)[:, :1], np.zeros((len(kk), 1)), root_xz(t_ld)[:, 1:]], -1)
        e = ease(u_fl)[:, None]
        nxt = np.minimum(ks + 1, len(kk) - 1)
        here = np.concatenate([root_xz(t)[:, :1], rel[:, None], root_xz(t)[:, 1:]], -1)
        fly = here + (1 - e) * rel_to[ks] + e * rel_ld[nxt]
        fly[:, 1] += tuck * np.sin(np.pi * u_fl)
        spec.toes[side] = np.where(stance[:, None], pins[ks], fly)
        spec.foot_yaw[side] = np.where(stance, yaw_k[ks], (1 - e[:, 0]) * yaw_k[ks] + e[:, 0] * yaw_k[nxt])
        spec.foot_pitch[side] = np.where(stance, beta_st, beta_air)
        spec.toe_bend[side] = np.where(stance, beta_st, beta_air * (1 - np.sin(np.pi * u_fl)))
        spec.knee_out[side][:] = np.where(wide[ks], out_out, out_in) * 0.8
        spec.contact[:, side] = stance
    spec.root[:, 0], spec.root[:, 2] = root_xz(t)[:, 0], root_xz(t)[:, 1]

    # take-off / landing height: the highest at which the stance legs reach with a near-straight knee
    spec.root[:, 1] = 0.0
    h = max_root_height(spec, leg_reach(rand_u(rng, 4, 10)), sides=stance_sides)
    y0 = float(np.min((h - rel)[stance])) - 0.002
    spec.root[:, 1] = y0 + rel
    params["takeoff_height_m"] = y0       # root height at every take-off and landing (unrounded)

    if kind == "one_foot":
        free = 1 - stance_sides[0]
        sgn = SIDE[free]
        hip = spec.root + hip_offsets(spec.pelvis_matrix())[:, free]
        back = rng.random() < 0.6
        knee = deg(rng, 60, 110)
        down = rand_u(rng, 0.45, 0.6) if back else rand_u(rng, 0.35, 0.55)
        fz = -math.sqrt(max(leg_reach(math.degrees(knee)) ** 2 - down ** 2, 0.01)) * (0.9 if back else -0.7)
        c = t * f + phase0
        ankle = hip + np.stack([np.full(n, sgn * rand_u(rng, 0.0, 0.04)),
                                -down + 0.025 * np.sin(2 * np.pi * c - 1.0),
                                np.full(n, fz) + 0.03 * np.sin(2 * np.pi * c)], -1)
        pitch = deg(rng, 25, 50)
        yaw_f = sgn * deg(rng, 0, 10)
        spec.foot_yaw[free][:] = yaw_f
        spec.foot_pitch[free][:] = pitch
        spec.toe_bend[free][:] = 0.0
        spec.toes[free] = ankle + apply(ry(yaw_f) @ rx(pitch), REST_VEC[LEGS[free][3]])
        spec.knee_out[free][:] = deg(rng, 0, 12)
        spec.contact[:, free] = False
        params.update(free_leg="back" if back else "forward", free_knee_deg=round(math.degrees(knee), 1))

    # arms
    c = t * f + phase0
    if kind == "jacks":
        top = deg(rng, 150, 175) if rng.random() < 0.75 else deg(rng, 80, 100)
        low = deg(rng, 5, 20)
        c0 = (-parity) % 2 + 0.5 * t_contact / period - rand_u(rng, 0.0, 0.2)
        openness = 0.5 * (1 + np.cos(np.pi * (c - c0)))
        elbow = deg(rng, 5, 25)
        plane = deg(rng, 0, 15)
        for side in (0, 1):
            ch = spec.arms[side]
            ch["elev"] = low + (top - low) * openness
            ch["plane"][:] = plane
            ch["elbow"] = elbow * (0.6 + 0.4 * openness)
            ch["clav_elev"] = deg(rng, 8, 18) * np.clip((ch["elev"] - np.pi / 2) / (np.pi / 2), 0, 1)
            ch["wrist"][:] = deg(rng, 0, 15)
        params.update(arms="full" if top > np.pi * 0.7 else "half", arms_top_deg=round(math.degrees(top), 1))
    else:
        styles = ("out", "relaxed", "bent", "hips") if kind == "one_foot" else ("swing", "relaxed", "bent", "hips", "out")
        style = styles[int(rng.integers(len(styles)))]
        params["arms"] = style
        if style == "swing":
            amp, mean = deg(rng, 20, 50), deg(rng, 0, 20)
            peak = t_contact / period + rand_u(rng, -0.05, 0.1)
            wave = np.cos(2 * np.pi * (c - peak))
            for side in (0, 1):
                ch = spec.arms[side]
                ch["elev"] = mean + amp * wave
                ch["plane"][:] = deg(rng, 75, 90)
                ch["elbow"] = deg(rng, 15, 40) + deg(rng, 0, 20) * (0.5 + 0.5 * wave)
                ch["wrist"][:] = deg(rng, 0, 15)
        elif style == "hips":
            hands_on_hips(spec)
        else:
            relaxed_arms(rng, spec, style)
            lag = rand_u(rng, 0.1, 0.3)
            for side in (0, 1):   # the arms bounce a little behind the body
                spec.arms[side]["elev"] = spec.arms[side]["elev"] + deg(rng, 2, 8) * np.cos(2 * np.pi * (c - lag))
                spec.arms[side]["elbow"] = spec.arms[side]["elbow"] + deg(rng, 0, 10) * np.cos(2 * np.pi * (c - lag))
    params["crouch_m"] = round(depth, 3)
    return spec


def squat(rng, t, f, params):
    spec = standing(rng, t, params, width=(0.10, 0.22), toe_out=(5, 25))
    down, bottom, up = rand_u(rng, 0.3, 0.4), rand_u(rng, 0.0, 0.12), rand_u(rng, 0.3, 0.4)
    down, bottom, up = (x * min(1.0, 0.95 / (down + bottom + up)) for x in (down, bottom, up))
    phase = (t * f + rand_u(rng, 0, 1)) % 1.0
    p = keys(phase, [0, down, down + bottom, down + bottom + up, 1.0], [0, 1, 1, 0, 0])
    drop = rand_u(rng, 0.18, 0.45)
    back = drop * rand_u(rng, 0.55, 0.85)
    lean = math.radians(rng.uniform(35, 55)) * (drop / 0.45) ** 0.7
    share = rand_u(rng, 0.5, 0.7)
    spec.pelvis[:, 0] = share * lean * p
    spec.spine[:, 0] = 0.5 * (1 - share) * lean * p
    spec.chest[:, 0] = 0.5 * (1 - share) * lean * p
    head_level(spec, 0.7)
    spec.root[:, 2] += -back * p
    for s in (0, 1):
        spec.knee_out[s][:] = abs(spec.foot_yaw[s][0]) * 0.8 + deg(rng, 0, 8)
    knee = rand_u(rng, 4, 12)
    fit_standing_height(spec, knee, -drop * p)
    style = ("forward", "clasped", "hips", "sides")[int(rng.integers(4))]
    if style == "forward":
        top = deg(rng, 75, 95)
        for s in (0, 1):
            ch = spec.arms[s]
            ch["elev"] = deg(rng, 6, 12) + (top - math.radians(8)) * p
            ch["plane"][:] = deg(rng, 80, 90)
            ch["elbow"][:] = deg(rng, 3, 15)
    elif style == "clasped":
        for s in (0, 1):
            ch = spec.arms[s]
            ch["elev"] = deg(rng, 25, 35) + deg(rng, 10, 25) * p
            ch["plane"][:] = deg(rng, 70, 85)
            ch["rot"][:] = deg(rng, -45, -30)
            ch["elbow"][:] = deg(rng, 100, 120)
    elif style == "hips":
        hands_on_hips(spec)
    else:
        relaxed_arms(rng, spec)
    params.update(hip_drop_m=round(drop, 3), hips_back_m=round(back, 3), trunk_lean_deg=round(math.degrees(lean), 1),
                  arms=style, standing_knee_bend_deg=round(knee, 1))
    return spec


def arm_flap(rng, t, f, params):
    spec = standing(rng, t, params)
    bounce = rand_u(rng, 0.0, 0.02) if rng.random() < 0.5 else 0.0
    phase0 = rand_u(rng, 0, 1)
    c = t * f + phase0
    low, high = deg(rng, 5, 40), deg(rng, 70, 140)
    plane = deg(rng, 0, 25)
    mode = ("both", "offset", "one")[int(rng.choice(3, p=[0.5, 0.25, 0.25]))]
    offset = rand_u(rng, 0.05, 0.5) if mode == "offset" else 0.0
    active = (0, 1) if mode != "one" else (int(rng.integers(2)),)
    relaxed_arms(rng, spec)
    for s in active:
        ch = spec.arms[s]
        ph = c - (offset if s == 1 else 0.0)
        wave = 0.5 * (1 - np.cos(2 * np.pi * ph))
        ch["elev"] = low + (high - low) * wave
        ch["plane"][:] = plane
        ch["elbow"] = deg(rng, 5, 25) + deg(rng, 0, 20) * np.sin(2 * np.pi * ph)   # lags the upper arm
        ch["wrist"] = deg(rng, 0, 30) * np.sin(2 * np.pi * (ph - 0.2))
        ch["clav_elev"] = deg(rng, 5, 15) * np.clip((ch["elev"] - np.pi / 3) / (np.pi / 2), 0, 1)
    fit_standing_height(spec, rand_u(rng, 4, 12), -bounce * 0.5 * (1 - np.cos(2 * np.pi * c)))
    params.update(low_deg=round(math.degrees(low), 1), high_deg=round(math.degrees(high), 1), symmetry=mode,
                  phase_offset=round(offset, 3), knee_bounce_m=round(bounce, 3))
    if mode == "one":
        params["side"] = "left" if active[0] == 0 else "right"
    return spec


def arm_circle(rng, t, f, params):
    spec = standing(rng, t, params)
    phase0 = rand_u(rng, 0, 1)
    direction = "forward" if rng.random() < 0.5 else "backward"
    cone = deg(rng, 12, 45)
    elev, plane = deg(rng, 75, 100), deg(rng, 0, 30)
    mode = ("both", "alternating", "one")[int(rng.choice(3, p=[0.55, 0.2, 0.25]))]
    active = (0, 1) if mode != "one" else (int(rng.integers(2)),)
    relaxed_arms(rng, spec)
    sign = 1.0 if direction == "forward" else -1.0
    centre = shoulder_rotation(elev, plane, 0.0)
    axis = centre @ np.array([0.0, -1.0, 0.0])           # left arm direction at the cone's centre
    e2 = unit(np.array([0.0, 1.0, 0.0]) - axis[1] * axis)
    e3 = np.cross(axis, e2)                                # forward-ish for the left arm
    if e3[2] < 0:
        e3 = -e3
    for s in active:
        ph = 2 * np.pi * (sign * (t * f + phase0 + (0.5 if (mode == "alternating" and s == 1) else 0.0)))
        d = np.cos(cone) * axis + np.sin(cone) * (np.cos(ph)[:, None] * e2 + np.sin(ph)[:, None] * e3)
        ch = spec.arms[s]
        ch["shoulder"] = rotation_between(axis, d) @ centre
        ch["elbow"][:] = deg(rng, 0, 15)
        ch["wrist"][:] = deg(rng, 0, 15)
        ch["clav_elev"][:] = deg(rng, 0, 8)
    fit_standing_height(spec, rand_u(rng, 4, 12))
    params.update(direction=direction, cone_half_angle_deg=round(math.degrees(cone), 1),
                  arm_elevation_deg=round(math.degrees(elev), 1), symmetry=mode)
    if mode == "one":
        params["side"] = "left" if active[0] == 0 else "right"
    return spec


def head_bob(rng, t, f, params):
    spec = standing(rng, t, params)
    phase0 = rand_u(rng, 0, 1)
    c = 2 * np.pi * (t * f + phase0)
    nod = deg(rng, 6, 20)
    style = "nod" if rng.random() < 0.65 else "pigeon"
    if style == "nod":
        spec.neck[:, 0] = 0.4 * nod * (0.5 + 0.5 * np.sin(c))
        spec.head[:, 0] = 0.6 * nod * (0.5 + 0.5 * np.sin(c - 0.3))
    else:   # the head slides forward and back, staying level
        spec.neck[:, 0] = nod * (0.5 + 0.5 * np.sin(c))
        spec.head[:, 0] = -0.9 * nod * (0.5 + 0.5 * np.sin(c - 0.1))
    bounce = rand_u(rng, 0.0, 0.03) if rng.random() < 0.5 else 0.0
    shrug = deg(rng, 0, 6)
    relaxed_arms(rng, spec, "relaxed" if rng.random() < 0.7 else "bent")
    for s in (0, 1):
        spec.arms[s]["clav_elev"] = shrug * (0.5 + 0.5 * np.sin(c + 0.5))
    spec.chest[:, 0] = deg(rng, 0, 3) * np.sin(c)
    fit_standing_height(spec, rand_u(rng, 4, 12), -bounce * (0.5 + 0.5 * np.sin(c - 0.6)))
    params.update(nod_deg=round(math.degrees(nod), 1), style=style, body_bounce_m=round(bounce, 3),
                  shoulder_bounce_deg=round(math.degrees(shrug), 1))
    return spec
