"""Synthetic keypoint images: the animal presets (species, proportions), gaits and the parts the rigs share
(leg cycles, heads, tails)."""
from __future__ import annotations

import math

import numpy as np

from anyact_runtime.motion.rotations import cross3, frame_from_lateral_up, unit_vector

from .figures import (
    SLOT_HARD,
    SLOT_SKIN,
    capsule_part,
    ellipsoid_part,
    jitter_colour,
    random_colour,
    smoothstep,
    sphere_part,
    yaw_pitch_dir,
)

__all__ = ["SPECIES"]

# ----------------------------------------------------------------------------------------------
# animals: presets, gaits, rigs
# ----------------------------------------------------------------------------------------------

# Quadruped presets (metres). front/hind: leg segment lengths (upper, lower, metacarpus/-tarsus);
# *_r: radii; heights follow from the legs. chest/belly/rump: vertical semi-axes of the torso
# ellipsoids (lateral = width x that). eye: unit-sphere direction of the left eye on the skull.
QUAD = {
    "dog": dict(body_len=0.5, lat_f=0.07, lat_h=0.07, chest=0.14, belly=0.11, rump=0.115, width=0.78,
                front=(0.16, 0.17, 0.07), front_r=(0.05, 0.032, 0.024), hind=(0.19, 0.19, 0.1),
                hind_r=(0.065, 0.036, 0.024), paw=0.03, neck_len=0.2, neck_pitch=48, neck_r=(0.075, 0.06),
                skull=(0.06, 0.065, 0.075), muzzle_len=0.1, muzzle_r=0.035, head_pitch=-15,
                ears=("erect", "floppy"), ear_len=0.08, ear_r=0.028, tail_len=0.33, tail_r=(0.03, 0.014),
                tail_pitch=(-10, 45), tail_curl=(-25, 10), eye=(0.5, 0.42, 0.76), eye_r=0.012,
                gaits=("walk", "trot", "gallop", "stand"),
                colours=[(0.76, 0.6, 0.42), (0.45, 0.3, 0.18), (0.1, 0.08, 0.07), (0.92, 0.9, 0.86),
                         (0.85, 0.65, 0.3), (0.55, 0.55, 0.55), (0.6, 0.32, 0.15)],
                patterns=("spots", "patches", "belly", "back", "socks")),
    "cat": dict(body_len=0.32, lat_f=0.04, lat_h=0.045, chest=0.08, belly=0.07, rump=0.075, width=0.8,
                front=(0.1, 0.11, 0.04), front_r=(0.03, 0.02, 0.016), hind=(0.12, 0.12, 0.07),
                hind_r=(0.042, 0.022, 0.016), paw=0.02, neck_len=0.08, neck_pitch=50, neck_r=(0.045, 0.04),
                skull=(0.045, 0.045, 0.048), muzzle_len=0.025, muzzle_r=0.025, head_pitch=-10,
                ears=("erect",), ear_len=0.045, ear_r=0.02, tail_len=0.3, tail_r=(0.018, 0.012),
                tail_pitch=(10, 80), tail_curl=(-30, 5), eye=(0.45, 0.3, 0.84), eye_r=0.011,
                gaits=("walk", "trot", "gallop", "stand"),
                colours=[(0.9, 0.55, 0.25), (0.5, 0.5, 0.52), (0.08, 0.08, 0.08), (0.93, 0.92, 0.9),
                         (0.93, 0.85, 0.7), (0.5, 0.4, 0.3)],
                patterns=("stripes", "patches", "belly", "socks")),
    "horse": dict(body_len=0.95, lat_f=0.13, lat_h=0.14, chest=0.3, belly=0.28, rump=0.29, width=0.72,
                  front=(0.35, 0.42, 0.38), front_r=(0.1, 0.06, 0.04), hind=(0.45, 0.45, 0.45),
                  hind_r=(0.13, 0.07, 0.04), paw=0.06, neck_len=0.6, neck_pitch=40, neck_r=(0.2, 0.12),
                  skull=(0.09, 0.11, 0.14), muzzle_len=0.35, muzzle_r=0.08, head_pitch=-55,
                  ears=("erect",), ear_len=0.13, ear_r=0.04, tail_len=0.75, tail_r=(0.05, 0.07),
                  tail_pitch=(-75, -40), tail_curl=(-15, 0), eye=(0.72, 0.45, 0.52), eye_r=0.022,
                  gaits=("walk", "trot", "gallop", "stand"), hoof=True, mane=True,
                  colours=[(0.45, 0.25, 0.12), (0.6, 0.3, 0.12), (0.08, 0.07, 0.07), (0.82, 0.81, 0.78),
                           (0.85, 0.7, 0.45), (0.6, 0.5, 0.38)],
                  patterns=("socks", "patches", "spots")),
    "cow": dict(body_len=1.05, lat_f=0.15, lat_h=0.16, chest=0.33, belly=0.33, rump=0.3, width=0.82,
                front=(0.3, 0.35, 0.25), front_r=(0.11, 0.065, 0.045), hind=(0.38, 0.38, 0.3),
                hind_r=(0.14, 0.07, 0.045), paw=0.06, neck_len=0.4, neck_pitch=20, neck_r=(0.2, 0.15),
                skull=(0.12, 0.13, 0.16), muzzle_len=0.22, muzzle_r=0.1, head_pitch=-45,
                ears=("side",), ear_len=0.12, ear_r=0.04, tail_len=0.8, tail_r=(0.04, 0.02),
                tail_pitch=(-85, -70), tail_curl=(0, 5), eye=(0.75, 0.4, 0.5), eye_r=0.022,
                gaits=("walk", "stand"), hoof=True, horns=True,
                colours=[(0.1, 0.08, 0.07), (0.92, 0.9, 0.86), (0.5, 0.3, 0.2), (0.75, 0.6, 0.42)],
                patterns=("patches", "patches", "belly", "socks")),
}
KANGAROO = dict(body_len=0.55, body_r=0.2, width=0.85, lat_h=0.09, lat_f=0.07, thigh=0.28, shin=0.42,
                 foot=0.28, hind_r=(0.12, 0.045, 0.028), front=(0.12, 0.12, 0.04), front_r=(0.035, 0.025),
                 neck_len=0.12, neck_r=0.065, skull=(0.06, 0.065, 0.08), muzzle_len=0.08, muzzle_r=0.032,
                 ear_len=0.13, ear_r=0.03, tail_len=0.9, tail_r=(0.075, 0.022), eye=(0.6, 0.45, 0.66),
                 eye_r=0.012,
                 colours=[(0.7, 0.5, 0.35), (0.55, 0.45, 0.38), (0.78, 0.6, 0.45), (0.5, 0.38, 0.3)],
                 patterns=("belly", "back"))
BIRD = dict(body=(0.09, 0.1, 0.16), body_pitch=20, neck_len=0.08, neck_r=0.038, head_r=0.045,
             beak_len=0.05, beak_r=0.014, wing=(0.11, 0.15), wing_chord=0.07, tail_len=0.14, hip_lat=0.045,
             femur=0.07, tibia=0.11, tarsus=0.08, toe=0.05, leg_r=(0.028, 0.009), eye=(0.78, 0.35, 0.52),
             eye_r=0.01,
             colours=[(0.55, 0.42, 0.3), (0.6, 0.6, 0.62), (0.95, 0.95, 0.93), (0.1, 0.1, 0.12),
                      (0.75, 0.4, 0.2), (0.35, 0.45, 0.6)],
             patterns=("belly", "back", "spots"))

SPECIES: tuple[str, ...] = ("dog", "cat", "horse", "cow", "kangaroo", "bird")
SPECIES_GAITS = {**{s: QUAD[s]["gaits"] for s in QUAD}, "kangaroo": ("hop",), "bird": ("walk", "hop")}

# quadruped gaits: leg phase offsets (LF, RF, LH, RH), duty factor, stride and lift in leg lengths
GAITS = {
    "walk": dict(offsets=(0.25, 0.75, 0.0, 0.5), duty=0.68, stride=0.5, lift=0.12, bob=0.01, pitch=0.0),
    "trot": dict(offsets=(0.0, 0.5, 0.5, 0.0), duty=0.45, stride=0.75, lift=0.18, bob=0.02, pitch=0.0),
    "gallop": dict(offsets=(0.5, 0.6, 0.0, 0.1), duty=0.32, stride=1.0, lift=0.22, bob=0.045, pitch=7.0),
    "stand": dict(offsets=(0.0, 0.0, 0.0, 0.0), duty=1.0, stride=0.0, lift=0.0, bob=0.0, pitch=0.0),
}
_LENGTH_KEYS = {"body_len", "front", "hind", "neck_len", "skull", "muzzle_len", "ear_len", "tail_len", "thigh",
                "shin", "foot", "body", "beak_len", "wing", "tibia", "tarsus", "femur", "toe", "lat_f", "lat_h"}
_THICK_KEYS = {"chest", "belly", "rump", "front_r", "hind_r", "paw", "neck_r", "muzzle_r", "ear_r", "tail_r",
               "body_r", "head_r", "beak_r", "leg_r", "wing_chord"}


def jitter_params(preset: dict, rng: np.random.Generator, amount: float = 0.22) -> dict:
    """Per-sample proportions: every length x U(1 -+ amount), thickness x a shared factor."""
    thick = rng.uniform(0.8, 1.22)
    size = rng.uniform(0.85, 1.15)      # overall size
    out = {}
    for k, v in preset.items():
        if k in _LENGTH_KEYS or k in _THICK_KEYS:
            f = size * (thick * rng.uniform(0.9, 1.1) if k in _THICK_KEYS else rng.uniform(1 - amount, 1 + amount))
            out[k] = tuple(float(x) * f * rng.uniform(0.95, 1.05) for x in v) if isinstance(v, tuple) else float(v) * f
        else:
            out[k] = v
    out["size"] = size
    return out


def coat_colours(rng: np.random.Generator, palette) -> np.ndarray:
    if rng.random() < 0.25:
        return random_colour(rng, val=(0.2, 0.95))
    return jitter_colour(rng, palette[rng.integers(len(palette))])


def leg_cycle(t: float, duty: float, stride: float, lift: float) -> tuple[float, float, float]:
    """Paw (forward offset, height, swing progress 0..1 or -1 in stance) at leg phase ``t``."""
    t %= 1.0
    if duty >= 1.0 or t < duty:
        u = t / duty if duty < 1.0 else 0.5
        return stride * (0.5 - u), 0.0, -1.0
    s = (t - duty) / (1.0 - duty)
    return stride * (-0.5 + float(smoothstep(np.array(s)))), lift * math.sin(math.pi * s), s


def head_parts(parts, kp, rad, p, rgb, neck0, neck_dir, neck_len, head_fwd, dark, *, ears_style,
                coat=True):
    """Neck capsule, skull, muzzle, nose, eyes and ears; fills kp: neck, nose, l_eye, r_eye."""
    nr0, nr1 = p["neck_r"] if isinstance(p["neck_r"], tuple) else (p["neck_r"], p["neck_r"])
    neck1 = neck0 + neck_len * neck_dir
    parts.append(capsule_part(neck0, neck1, nr0, nr1, rgb, SLOT_SKIN, coat=coat, tag="neck"))
    hb = frame_from_lateral_up(cross3(np.array([0.0, 1.0, 0.0]), head_fwd), cross3(head_fwd, cross3(
        np.array([0.0, 1.0, 0.0]), head_fwd)))
    lat, up, fwd = hb[:, 0], hb[:, 1], hb[:, 2]
    sk = np.array(p["skull"])
    centre = neck1 + 0.35 * sk[1] * up + 0.2 * sk[2] * fwd
    parts.append(ellipsoid_part(centre, hb, sk, rgb, SLOT_SKIN, coat=coat, tag="head"))
    m0 = centre + 0.45 * sk[2] * fwd - 0.25 * sk[1] * up
    m1 = m0 + p["muzzle_len"] * fwd - 0.1 * p["muzzle_len"] * up
    mr = p["muzzle_r"]
    parts.append(capsule_part(m0, m1, mr, mr * 0.85, rgb, SLOT_SKIN, coat=coat, tag="head"))
    nose = m1 + 0.85 * mr * fwd
    parts.append(sphere_part(m1 + 0.55 * mr * fwd + 0.25 * mr * up, 0.45 * mr, dark, SLOT_HARD))
    e = np.array(p["eye"], float)
    for s, name in ((1, "l_eye"), (-1, "r_eye")):
        d = unit_vector(np.array([s * e[0], e[1], e[2]]))
        pt = centre + hb @ (sk * d)
        parts.append(sphere_part(pt - 0.3 * p["eye_r"] * (hb @ (d / sk) / np.linalg.norm(d / sk)), p["eye_r"],
                             dark, SLOT_HARD))
        kp[name], rad[name] = pt, 0.015
    kp["nose"], rad["nose"] = nose, 0.015
    kp["neck"], rad["neck"] = neck0 + 0.33 * neck_len * neck_dir, nr0
    el, er = p["ear_len"], p["ear_r"]
    for s in (1, -1):
        base = centre + hb @ (sk * unit_vector(np.array([s * 0.55, 0.75, -0.2])))
        if ears_style == "erect":
            tip = base + el * unit_vector(up + 0.25 * s * lat - 0.2 * fwd)
            parts.append(capsule_part(base, tip, er, er * 0.2, rgb, SLOT_SKIN, coat=coat, tag="head"))
        elif ears_style == "floppy":
            tip = base + el * unit_vector(-up + 0.5 * s * lat - 0.1 * fwd)
            parts.append(capsule_part(base, tip, er * 0.9, er * 0.7, rgb, SLOT_SKIN, coat=coat, tag="head"))
        elif ears_style == "side":
            tip = base + el * unit_vector(s * lat - 0.2 * up - 0.2 * fwd)
            parts.append(capsule_part(base, tip, er, er * 0.5, rgb, SLOT_SKIN, coat=coat, tag="head"))
        elif ears_style == "tall":
            tip = base + el * unit_vector(up - 0.35 * fwd + 0.2 * s * lat)
            parts.append(capsule_part(base, tip, er, er * 0.35, rgb, SLOT_SKIN, coat=coat, tag="head"))
    return centre, hb, neck1


def tail_parts(parts, p, rgb, root, back_dir_pitch, curl, wag, n=4, coat=True, r=None):
    """A tail of ``n`` capsules from ``root``: first segment pitched ``back_dir_pitch`` (deg, up
    positive, pointing backwards), each next one curled by ``curl`` deg, wagging ``wag`` rad."""
    r0, r1 = p["tail_r"] if r is None else r
    seg = p["tail_len"] / n
    a = root
    for i in range(n):
        pitch = math.radians(back_dir_pitch + curl * i)
        d = yaw_pitch_dir(math.pi + wag * (1 + 0.5 * i), pitch)
        b = a + seg * d
        parts.append(capsule_part(a, b, r0 + (r1 - r0) * i / n, r0 + (r1 - r0) * (i + 1) / n, rgb, SLOT_SKIN,
                              coat=coat, tag="tail"))
        a = b
