"""Synthetic training images for the learned keypoint heads (path B of the video feature extractor).

No pretrained pose weights exist in this project, so the two small heatmap heads (HUMAN: COCO-17,
ANIMAL: AP-10K 17, see :mod:`anyact_runtime.cue.keypoint_sets`) are trained from scratch on images
rendered here with **pyrender** (offscreen; headless machines use OSMesa, set
``PYOPENGL_PLATFORM=egl`` for a GPU). Every sample is a figure built from capsules and ellipsoids,
filmed by a random camera under random lights, composited over a random background and degraded.

Figures
-------
*Human* (:func:`human_figure`): a mocap pose (22 joints of :mod:`anyact_runtime.motion.skeleton`, metres,
y up) dressed with tapered capsules (``trimesh.creation.capsule`` templates oriented along every
bone: thigh 8 -> 6 cm radius, shin 5.5 -> 4.3, upper arm 5.2 -> 4.5, forearm 4.2 -> 3.4, hands,
feet with a heel, clavicles, neck), a torso of three ellipsoids (chest between the shoulders,
abdomen, pelvis between the hips, oriented by the shoulder / hip axes), and an ellipsoid head
(~11 cm) above the ``Head`` joint, offset a little up and forward, with hair, ears, eye dots and a
nose. The head faces ``forward = left x up`` (``left`` = shoulder axis, ``up`` = Neck->Head), with
a small random yaw/pitch. Body scale, limb thickness and torso width are randomised (+-15 %),
clothes (sleeve/trouser length, colours, stripes), skin tone and hair per sample.
COCO ground truth: shoulders/elbows/wrists = UpperArm/LowerArm/Hand, hips/knees/ankles =
UpperLeg/LowerLeg/Foot, nose at the nose tip, eyes on the face +-3.5 cm lateral and 1.2 cm above
the head centre (3.7 cm above the nose), ears on the sides of the head (+-8 cm lateral).

*Animals* (:func:`animal_figure`, presets in :data:`SPECIES`): the rig lives in a local frame
(+z forward, +x left, y up, ground y = 0) and every length of the preset is jittered per sample
(+-20..25 %: body length, leg segments, thickness, neck, head, muzzle, tail, ears).

* quadrupeds (``dog``, ``cat``, ``horse``, ``cow``): a torso of chest / belly / rump ellipsoids
  over the shoulder and hip joints, 3-segment legs (front: shoulder-elbow-wrist-paw, elbow bent
  backwards; hind: hip-knee-hock-paw, knee forwards) solved by two-bone IK towards the paw target
  of a **gait** evaluated at a random phase: every leg cycles through stance (paw planted, sliding
  back by one stride relative to the body) and swing (paw lifted along a sine arc, wrist/hock
  folded), with the phase offsets of the gait: ``walk`` (lateral sequence LH 0, LF .25, RH .5,
  RF .75; duty .68), ``trot`` (diagonal pairs LF+RH 0, RF+LH .5; duty .45), ``gallop`` (rotary:
  LH 0, RH .1, LF .5, RF .6; duty .32, body pitch and bob) or ``stand``. Neck, head (skull +
  muzzle + ears), tail (3-4 segments with droop, curl and wag) and a mane (horse) follow.
* ``kangaroo``: biped ``hop``: both hind legs in phase (stance: crouch on flat feet; flight:
  legs extended back then swung forward, body lower pitch), a big tapering tail reaching the
  ground, small front legs held forward, tall ears.
* ``bird``: biped ``walk`` (legs in anti-phase, head bob) or ``hop`` (legs in phase, wings
  flapping); wings are the "front legs": wing root / wrist / wing tip = shoulder / elbow / front
  paw, folded along the body or spread. The bird's AP-10K ``knee`` is the visible backward-bending
  joint (the intertarsal joint; the true knee hides in the feathers), ``back_paw`` the foot and
  ``nose`` the beak tip.

AP-10K ground truth comes straight from the rig points: eyes on the skull surface, nose at the
muzzle tip, neck a third of the way up the neck, tail root on the rump, then the leg joints.
Coats get random colours (species palettes or, 1 in 4, any colour) and optional vertex-colour
patterns (spots, patches, stripes, pale belly, dark back, white socks).

Camera, light, background, degradations
---------------------------------------
A perspective camera from any yaw, elevation -10..40 deg, field of view 30..70 deg and a small
roll, at the distance where the figure spans 35..95 % of the image side; the principal point is
moved so the figure sits off-centre, and now and then partly outside the image (the effect of a
crop). 1-3 directional lights, sometimes a point light, ambient 0.1..0.5. With probability 0.2 a
random occluding object stands between the camera and the figure. Backgrounds are procedural
(multi-scale blurred noise, gradients, checkerboards / stripes, random polygons, sky + floor) and
real photographs when a package that ships them is installed: scikit-learn's two sample photos
(``china.jpg``, ``flower.jpg``; random crops). ``skimage.data`` is not installed here and
imageio's test images are downloaded on demand, so they are not used; nothing is ever downloaded.
Degradations: Gaussian blur, motion blur, colour jitter (brightness, contrast, saturation, hue,
gamma, grey), low resolution, sensor noise and JPEG (``cv2.imencode`` at a random quality).

Keypoints and visibility
------------------------
Keypoints are in pixels, x right, y down, continuous coordinates: pixel (i, j) covers
[j, j+1] x [i, i+1], so its centre is (j + 0.5, i + 0.5) (checked against the rasteriser in the
tests). ``in_frame``: in front of the camera and inside [0, W) x [0, H). ``visible``: in frame and
not occluded: with ``z`` the keypoint's camera depth and ``zbuf`` pyrender's (linear) depth buffer
at its pixel, ``zbuf == 0`` (nothing drawn there) or ``z - zbuf <= r + 3 cm``, where ``r`` is the
local body-part radius at the keypoint (keypoints are joint centres inside capsules: limb radius
for elbows / knees / paws, the torso's half width for shoulders / hips, 1.5-3 cm for the surface
points eyes / nose / ears). A keypoint on a silhouette (where one low-resolution pixel spans a
steep depth change) also counts as visible when the test passes at 3 or more of its 8 neighbours.

Speed and platform
------------------
All parts of a figure are merged into one pyrender primitive per material slot (skin / cloth /
hard / occluder), which keeps a render at ~7 ms; a 128 x 128 sample costs ~20-26 ms on one CPU
core in all (geometry, render, background, degradations), i.e. the default build of 2 x (6000 +
600) images takes ~5-6 minutes. Under OSMesa pyrender's shader-program cache never hits (see
:func:`anyact_runtime.render.backends.memoize_programs`, fixed on our renderer instance) and RGBA read-back is unavailable,
so the figure mask is always taken from the depth buffer.

API
---
:class:`SynthRenderer` (``human``, ``animal``, ``*_sample`` with more outputs, ``render_parts``),
:func:`build_dataset`, :func:`render_animal_clip`, :func:`write_preview` and the CLI
``python -m anyact_training.synth.keypoints --processed data/processed --out data/vfe``.
"""
from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from anyact_runtime.cue.keypoint_sets import AP10K, COCO17
from anyact_runtime.motion.rotations import axis_angle_matrix, cross3, frame_from_lateral_up, frame_from_z, unit_vector
from anyact_runtime.motion.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS
from anyact_runtime.render.backends import memoize_programs

__all__ = ["SynthRenderer", "Sample", "Camera", "Part", "Figure", "SPECIES", "build_dataset",
           "render_animal_clip", "write_preview", "human_figure", "animal_figure", "look_at_camera",
           "main"]

_J = JOINT_INDEX
TOL_EXTRA = 0.03          # visibility tolerance added to the local body-part radius, metres
DEFAULT_SIZE = 128
# Build size of the CLI (per head: human and animal each); chosen for <~6 min on one core.
DEFAULT_TRAIN = 6000
DEFAULT_VAL = 600

# material slots: one pyrender primitive (and material) per slot
SLOT_SKIN, SLOT_CLOTH, SLOT_HARD, SLOT_OCCLUDER = 0, 1, 2, 3


# ----------------------------------------------------------------------------------------------
# small geometry helpers (the rotation helpers are anyact_runtime.motion.rotations')
# ----------------------------------------------------------------------------------------------

_X, _Y = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])  # axes of the x / y turns


def _dir(yaw: float, pitch: float) -> np.ndarray:
    """Unit vector: forward (+z) turned by ``yaw`` towards +x, raised by ``pitch``."""
    return np.array([math.sin(yaw) * math.cos(pitch), math.sin(pitch), math.cos(yaw) * math.cos(pitch)])


def _two_bone(root: np.ndarray, target: np.ndarray, l1: float, l2: float, bend: np.ndarray):
    """Two-bone IK: (middle joint, end) with the end as close to ``target`` as reachable and the
    middle joint displaced towards ``bend`` (a direction roughly perpendicular to root->target)."""
    v = target - root
    d = float(np.linalg.norm(v))
    u = v / max(d, 1e-9)
    d = min(max(d, abs(l1 - l2) + 1e-3), (l1 + l2) * 0.9995)
    cos_a = (l1 * l1 + d * d - l2 * l2) / (2 * l1 * d)
    a = math.acos(max(-1.0, min(1.0, cos_a)))
    b = unit_vector(bend - np.dot(bend, u) * u)
    mid = root + l1 * (math.cos(a) * u + math.sin(a) * b)
    return mid, root + d * u


# ----------------------------------------------------------------------------------------------
# parts, figures, meshes
# ----------------------------------------------------------------------------------------------

@dataclass
class Part:
    """One solid: a tapered ``capsule`` from ``a`` (radius ``ra``) to ``b`` (radius ``rb``) or an
    ``ellipsoid`` at ``a`` with rotation ``rot`` (columns = axes) and semi-axes ``axes``.
    ``rgb`` sRGB in [0, 1]; ``slot`` material slot; ``coat``: receives the figure's pattern;
    ``tag``: e.g. "leg" (patterns such as socks use it); ``fine``: finer tessellation."""

    kind: str
    a: np.ndarray
    b: np.ndarray | None = None
    ra: float = 0.0
    rb: float = 0.0
    rot: np.ndarray | None = None
    axes: np.ndarray | None = None
    rgb: np.ndarray = field(default_factory=lambda: np.full(3, 0.7))
    slot: int = SLOT_SKIN
    coat: bool = False
    tag: str = ""
    fine: bool = False


def _capsule(a, b, ra, rb=None, rgb=(0.7, 0.7, 0.7), slot=SLOT_SKIN, **kw) -> Part:
    return Part("capsule", np.asarray(a, float), np.asarray(b, float), float(ra),
                float(ra if rb is None else rb), rgb=np.asarray(rgb, float), slot=slot, **kw)


def _ellipsoid(c, rot, axes, rgb=(0.7, 0.7, 0.7), slot=SLOT_SKIN, **kw) -> Part:
    return Part("ellipsoid", np.asarray(c, float), rot=np.asarray(rot, float),
                axes=np.asarray(axes, float), rgb=np.asarray(rgb, float), slot=slot, **kw)


def _sphere(c, r, rgb=(0.7, 0.7, 0.7), slot=SLOT_SKIN, **kw) -> Part:
    return _ellipsoid(c, np.eye(3), (r, r, r), rgb, slot, **kw)


Pattern = Callable[[np.ndarray, np.ndarray, str, np.ndarray], np.ndarray]


@dataclass
class Figure:
    """Parts plus 17 keypoints (3D) with their local body-part radii (for the visibility rule).
    ``pattern(points, normals, tag, base_rgb) -> rgb`` colours the ``coat`` parts (local frame)."""

    parts: list[Part]
    keypoints: np.ndarray
    radii: np.ndarray
    pattern: Pattern | None = None
    kind: str = "human"
    species: str = "human"
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))   # local -> world
    # animals: the gait and phase drawn, the jittered proportions and coat colour (pass them back
    # to animal_figure to keep an individual over time), distance covered per gait cycle (m)
    gait: str = ""
    phase: float = 0.0
    params: dict | None = None
    rgb: np.ndarray | None = None
    cycle_distance: float = 0.0


@functools.cache
def _capsule_template(lat: int = 8, around: int = 12):
    """Unit-sphere coordinates of a trimesh capsule template and which half each vertex is in."""
    import trimesh
    m = trimesh.creation.capsule(height=2.0, radius=1.0, count=[lat, around])
    v = np.asarray(m.vertices, dtype=np.float64)
    mid = 0.5 * (v[:, 2].max() + v[:, 2].min())
    top = v[:, 2] > mid
    s = v.copy()
    s[:, 2] -= mid + np.where(top, 1.0, -1.0)
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    return s, top, np.asarray(m.faces, dtype=np.uint32)


@functools.cache
def _sphere_template(subdivisions: int = 2):
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(m.vertices, dtype=np.float64)
    return v / np.linalg.norm(v, axis=1, keepdims=True), np.asarray(m.faces, dtype=np.uint32)


def _part_geometry(p: Part) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, normals, faces of one part (local frame)."""
    if p.kind == "capsule":
        s, top, faces = _capsule_template(10, 14) if p.fine else _capsule_template()
        d = p.b - p.a
        rot = frame_from_z(d) if np.linalg.norm(d) > 1e-9 else np.eye(3)
        n = s @ rot.T
        v = np.where(top[:, None], p.b + p.rb * n, p.a + p.ra * n)
        return v, n, faces
    s, faces = _sphere_template(3 if p.fine else 2)
    m = p.rot * p.axes[None, :]
    v = p.a + s @ m.T
    n = (s / p.axes[None, :]) @ p.rot.T
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return v, n, faces


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.clip(c, 0.0, 1.0) ** 2.2


def build_mesh(fig: Figure, extra: list[Part] = ()) -> dict[int, tuple]:
    """Per material slot: (positions, normals, linear vertex colours RGBA, faces), world frame."""
    acc: dict[int, list] = {}
    for p in list(fig.parts):
        v, n, f = _part_geometry(p)
        if p.coat and fig.pattern is not None:
            rgb = fig.pattern(v, n, p.tag, p.rgb)
        else:
            rgb = np.broadcast_to(p.rgb, v.shape)
        acc.setdefault(p.slot, []).append((v, n, rgb, f))
    t = fig.transform
    out = {}
    for slot, items in acc.items():
        out[slot] = _merge(items, t)
    for p in extra:  # world-frame parts (occluders)
        v, n, f = _part_geometry(p)
        out.setdefault(p.slot, None)
        item = _merge([(v, n, np.broadcast_to(p.rgb, v.shape), f)], np.eye(4))
        out[p.slot] = item if out[p.slot] is None else _merge_two(out[p.slot], item)
    return out


def _merge(items, t: np.ndarray):
    vs, ns, cs, fs, off = [], [], [], [], 0
    for v, n, c, f in items:
        vs.append(v); ns.append(n); cs.append(c); fs.append(f + off); off += len(v)
    v = np.concatenate(vs) @ t[:3, :3].T + t[:3, 3]
    n = np.concatenate(ns) @ t[:3, :3].T
    c = _srgb_to_linear(np.concatenate(cs))
    c = np.concatenate([c, np.ones((len(c), 1))], axis=1)
    return v.astype(np.float32), n.astype(np.float32), c.astype(np.float32), np.concatenate(fs)


def _merge_two(a, b):
    off = len(a[0])
    return (np.concatenate([a[0], b[0]]), np.concatenate([a[1], b[1]]), np.concatenate([a[2], b[2]]),
            np.concatenate([a[3], b[3] + off]))


def world_keypoints(fig: Figure) -> np.ndarray:
    t = fig.transform
    return fig.keypoints @ t[:3, :3].T + t[:3, 3]


# ----------------------------------------------------------------------------------------------
# colours and patterns
# ----------------------------------------------------------------------------------------------

def _hsv(h: float, s: float, v: float) -> np.ndarray:
    c = cv2.cvtColor(np.uint8([[[int(h * 179) % 180, int(s * 255), int(v * 255)]]]), cv2.COLOR_HSV2RGB)
    return c[0, 0].astype(np.float64) / 255.0


def _random_colour(rng: np.random.Generator, sat=(0.2, 1.0), val=(0.15, 0.95)) -> np.ndarray:
    return _hsv(rng.random(), rng.uniform(*sat), rng.uniform(*val))


def _jitter_colour(rng: np.random.Generator, c, amount: float = 0.06) -> np.ndarray:
    return np.clip(np.asarray(c, float) * rng.uniform(0.85, 1.15) + rng.normal(0, amount, 3), 0.02, 0.98)


_SKIN_TONES = np.array([[0.98, 0.84, 0.72], [0.94, 0.75, 0.6], [0.85, 0.64, 0.48], [0.72, 0.5, 0.35],
                        [0.55, 0.37, 0.25], [0.38, 0.25, 0.17], [0.95, 0.8, 0.65]])
_HAIR = np.array([[0.06, 0.05, 0.05], [0.25, 0.15, 0.08], [0.45, 0.3, 0.15], [0.8, 0.65, 0.35],
                  [0.6, 0.6, 0.6], [0.55, 0.22, 0.1], [0.12, 0.1, 0.09]])


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _make_pattern(rng: np.random.Generator, kinds: tuple[str, ...], scale: float, bbox: np.ndarray,
                  base: np.ndarray) -> Pattern | None:
    """A vertex-colour pattern over the local frame. ``kinds``: allowed pattern names; ``scale``:
    body size (m); ``bbox``: (2, 3) local box for spot centres; ``base``: coat colour."""
    n_layers = int(rng.choice([0, 1, 1, 2]))
    if not kinds or n_layers == 0:
        return None
    layers = []
    for kind in rng.choice(kinds, size=n_layers, replace=False if n_layers <= len(kinds) else True):
        if rng.random() < 0.5:
            col = np.clip(base * rng.uniform(0.15, 0.5), 0, 1)        # darker
        else:
            col = np.clip(base + (1 - base) * rng.uniform(0.5, 0.95), 0, 1)   # paler
        if rng.random() < 0.2:
            col = _random_colour(rng)
        layers.append((str(kind), col, rng.integers(1 << 30)))

    def pattern(pts: np.ndarray, nrm: np.ndarray, tag: str, rgb: np.ndarray) -> np.ndarray:
        out = np.broadcast_to(rgb, pts.shape).copy()
        for kind, col, sd in layers:
            r = np.random.default_rng(sd)
            if kind in ("spots", "patches"):
                k = int(r.integers(12, 40)) if kind == "spots" else int(r.integers(3, 8))
                rad = scale * (r.uniform(0.03, 0.07) if kind == "spots" else r.uniform(0.12, 0.25))
                cen = bbox[0] + r.random((k, 3)) * (bbox[1] - bbox[0])
                d = np.sqrt(((pts[:, None, :] - cen[None]) ** 2).sum(-1)).min(1)
                m = 1.0 - _smoothstep((d - 0.7 * rad) / (0.3 * rad + 1e-6))
            elif kind == "stripes":
                axis = unit_vector(np.array([r.normal(0, 0.3), r.normal(0, 0.3), 1.0]))
                wl = scale * r.uniform(0.06, 0.14)
                wob = 0.8 * np.sin(pts @ (r.normal(size=3) * 6.0 / scale))
                m = _smoothstep((np.sin(2 * np.pi * (pts @ axis) / wl + wob) - 0.2) * 2.5)
            elif kind == "belly":
                m = _smoothstep((-nrm[:, 1] - 0.1) * 2.0)
                if tag in ("leg", "tail"):
                    m = m * 0.3
            elif kind == "back":
                m = _smoothstep((nrm[:, 1] - 0.2) * 2.0) * (tag not in ("leg",))
            elif kind == "socks":
                h = r.uniform(0.15, 0.35) * scale
                m = (tag == "leg") * _smoothstep((h - pts[:, 1]) / (0.05 * scale))
            else:
                continue
            m = np.asarray(m, float)[:, None]
            out = out * (1 - m) + col[None] * m
        return out

    return pattern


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
    skin = _jitter_colour(rng, _SKIN_TONES[rng.integers(len(_SKIN_TONES))], 0.03)
    top = _random_colour(rng)
    bottom = _random_colour(rng, val=(0.1, 0.8)) if rng.random() < 0.75 else _jitter_colour(
        rng, [0.2, 0.25, 0.45])
    shoes = _random_colour(rng, sat=(0.0, 0.6), val=(0.05, 0.7))
    hair = _jitter_colour(rng, _HAIR[rng.integers(len(_HAIR))], 0.03)
    long_sleeves, long_pants = rng.random() < 0.5, rng.random() < 0.7
    bare_chest = rng.random() < 0.04
    if bare_chest:
        top = skin
    parts: list[Part] = []

    def cap(a, b, ra, rb, rgb, slot, **kw):
        parts.append(_capsule(a, b, ra * t, rb * t, rgb, slot, **kw))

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
    parts.append(_ellipsoid(chest_c, chest_r, (max(half_s * 0.95 + 0.045 * t, 0.1 * g), 0.135 * sc, 0.105 * g),
                            top, SLOT_CLOTH, coat=True, tag="top", fine=True))
    parts.append(_ellipsoid(J["Spine"] + 0.3 * (J["Chest"] - J["Spine"]), abd_r, (0.135 * g, 0.15 * sc, 0.098 * g),
                            top, SLOT_CLOTH, coat=True, tag="top", fine=True))
    parts.append(_ellipsoid(J["Hips"] - 0.02 * sc * pel_r[:, 1], pel_r, (half_h + 0.085 * g, 0.12 * sc, 0.105 * g),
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
    parts.append(_ellipsoid(centre, hb, axes, skin, SLOT_SKIN, fine=True))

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
        parts.append(_sphere(e - 0.006 * k * fwd, 0.011 * k, dark, SLOT_HARD))
    parts.append(_sphere(nose_base + 0.002 * k * fwd, 0.017 * k, skin * 0.95, SLOT_SKIN))
    for e, s in ((ear_l, 1), (ear_r, -1)):
        parts.append(_ellipsoid(e - 0.004 * k * s * lat, hb, (0.012 * k, 0.028 * k, 0.018 * k), skin, SLOT_SKIN))
    if rng.random() < 0.9:
        hc = centre + rng.uniform(0.015, 0.035) * k * up - rng.uniform(0.015, 0.035) * k * fwd
        parts.append(_ellipsoid(hc, hb, axes * rng.uniform(1.03, 1.08), hair, SLOT_HARD, fine=True))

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
    stripes = _make_pattern(rng, ("stripes",), 1.0, np.stack([pts.min(0), pts.max(0)]), top) \
        if rng.random() < 0.25 else None

    def pattern(v, n, tag, rgb):   # clothes: stripes on the top sometimes, mild shading noise
        out = stripes(v, n, tag, rgb) if (stripes is not None and tag == "top") else np.broadcast_to(rgb, v.shape)
        wob = 1.0 + 0.06 * np.sin(v @ np.array([23.0, 31.0, 17.0]) + len(tag))
        return np.clip(out * wob[:, None], 0, 1)

    return Figure(parts, np.array([kp[n] for n in COCO17]), np.array([rad[n] for n in COCO17]),
                  pattern, "human", "human")


# ----------------------------------------------------------------------------------------------
# animals: presets, gaits, rigs
# ----------------------------------------------------------------------------------------------

# Quadruped presets (metres). front/hind: leg segment lengths (upper, lower, metacarpus/-tarsus);
# *_r: radii; heights follow from the legs. chest/belly/rump: vertical semi-axes of the torso
# ellipsoids (lateral = width x that). eye: unit-sphere direction of the left eye on the skull.
_QUAD = {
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
_KANGAROO = dict(body_len=0.55, body_r=0.2, width=0.85, lat_h=0.09, lat_f=0.07, thigh=0.28, shin=0.42,
                 foot=0.28, hind_r=(0.12, 0.045, 0.028), front=(0.12, 0.12, 0.04), front_r=(0.035, 0.025),
                 neck_len=0.12, neck_r=0.065, skull=(0.06, 0.065, 0.08), muzzle_len=0.08, muzzle_r=0.032,
                 ear_len=0.13, ear_r=0.03, tail_len=0.9, tail_r=(0.075, 0.022), eye=(0.6, 0.45, 0.66),
                 eye_r=0.012,
                 colours=[(0.7, 0.5, 0.35), (0.55, 0.45, 0.38), (0.78, 0.6, 0.45), (0.5, 0.38, 0.3)],
                 patterns=("belly", "back"))
_BIRD = dict(body=(0.09, 0.1, 0.16), body_pitch=20, neck_len=0.08, neck_r=0.038, head_r=0.045,
             beak_len=0.05, beak_r=0.014, wing=(0.11, 0.15), wing_chord=0.07, tail_len=0.14, hip_lat=0.045,
             femur=0.07, tibia=0.11, tarsus=0.08, toe=0.05, leg_r=(0.028, 0.009), eye=(0.78, 0.35, 0.52),
             eye_r=0.01,
             colours=[(0.55, 0.42, 0.3), (0.6, 0.6, 0.62), (0.95, 0.95, 0.93), (0.1, 0.1, 0.12),
                      (0.75, 0.4, 0.2), (0.35, 0.45, 0.6)],
             patterns=("belly", "back", "spots"))

SPECIES: tuple[str, ...] = ("dog", "cat", "horse", "cow", "kangaroo", "bird")
SPECIES_GAITS = {**{s: _QUAD[s]["gaits"] for s in _QUAD}, "kangaroo": ("hop",), "bird": ("walk", "hop")}

# quadruped gaits: leg phase offsets (LF, RF, LH, RH), duty factor, stride and lift in leg lengths
_GAITS = {
    "walk": dict(offsets=(0.25, 0.75, 0.0, 0.5), duty=0.68, stride=0.5, lift=0.12, bob=0.01, pitch=0.0),
    "trot": dict(offsets=(0.0, 0.5, 0.5, 0.0), duty=0.45, stride=0.75, lift=0.18, bob=0.02, pitch=0.0),
    "gallop": dict(offsets=(0.5, 0.6, 0.0, 0.1), duty=0.32, stride=1.0, lift=0.22, bob=0.045, pitch=7.0),
    "stand": dict(offsets=(0.0, 0.0, 0.0, 0.0), duty=1.0, stride=0.0, lift=0.0, bob=0.0, pitch=0.0),
}
_LENGTH_KEYS = {"body_len", "front", "hind", "neck_len", "skull", "muzzle_len", "ear_len", "tail_len", "thigh",
                "shin", "foot", "body", "beak_len", "wing", "tibia", "tarsus", "femur", "toe", "lat_f", "lat_h"}
_THICK_KEYS = {"chest", "belly", "rump", "front_r", "hind_r", "paw", "neck_r", "muzzle_r", "ear_r", "tail_r",
               "body_r", "head_r", "beak_r", "leg_r", "wing_chord"}


def _jitter_params(preset: dict, rng: np.random.Generator, amount: float = 0.22) -> dict:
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


def _coat_colours(rng: np.random.Generator, palette) -> np.ndarray:
    if rng.random() < 0.25:
        return _random_colour(rng, val=(0.2, 0.95))
    return _jitter_colour(rng, palette[rng.integers(len(palette))])


def _leg_cycle(t: float, duty: float, stride: float, lift: float) -> tuple[float, float, float]:
    """Paw (forward offset, height, swing progress 0..1 or -1 in stance) at leg phase ``t``."""
    t %= 1.0
    if duty >= 1.0 or t < duty:
        u = t / duty if duty < 1.0 else 0.5
        return stride * (0.5 - u), 0.0, -1.0
    s = (t - duty) / (1.0 - duty)
    return stride * (-0.5 + float(_smoothstep(np.array(s)))), lift * math.sin(math.pi * s), s


def _head_parts(parts, kp, rad, p, rgb, neck0, neck_dir, neck_len, head_fwd, dark, *, ears_style,
                coat=True):
    """Neck capsule, skull, muzzle, nose, eyes and ears; fills kp: neck, nose, l_eye, r_eye."""
    nr0, nr1 = p["neck_r"] if isinstance(p["neck_r"], tuple) else (p["neck_r"], p["neck_r"])
    neck1 = neck0 + neck_len * neck_dir
    parts.append(_capsule(neck0, neck1, nr0, nr1, rgb, SLOT_SKIN, coat=coat, tag="neck"))
    hb = frame_from_lateral_up(cross3(np.array([0.0, 1.0, 0.0]), head_fwd), cross3(head_fwd, cross3(
        np.array([0.0, 1.0, 0.0]), head_fwd)))
    lat, up, fwd = hb[:, 0], hb[:, 1], hb[:, 2]
    sk = np.array(p["skull"])
    centre = neck1 + 0.35 * sk[1] * up + 0.2 * sk[2] * fwd
    parts.append(_ellipsoid(centre, hb, sk, rgb, SLOT_SKIN, coat=coat, tag="head"))
    m0 = centre + 0.45 * sk[2] * fwd - 0.25 * sk[1] * up
    m1 = m0 + p["muzzle_len"] * fwd - 0.1 * p["muzzle_len"] * up
    mr = p["muzzle_r"]
    parts.append(_capsule(m0, m1, mr, mr * 0.85, rgb, SLOT_SKIN, coat=coat, tag="head"))
    nose = m1 + 0.85 * mr * fwd
    parts.append(_sphere(m1 + 0.55 * mr * fwd + 0.25 * mr * up, 0.45 * mr, dark, SLOT_HARD))
    e = np.array(p["eye"], float)
    for s, name in ((1, "l_eye"), (-1, "r_eye")):
        d = unit_vector(np.array([s * e[0], e[1], e[2]]))
        pt = centre + hb @ (sk * d)
        parts.append(_sphere(pt - 0.3 * p["eye_r"] * (hb @ (d / sk) / np.linalg.norm(d / sk)), p["eye_r"],
                             dark, SLOT_HARD))
        kp[name], rad[name] = pt, 0.015
    kp["nose"], rad["nose"] = nose, 0.015
    kp["neck"], rad["neck"] = neck0 + 0.33 * neck_len * neck_dir, nr0
    el, er = p["ear_len"], p["ear_r"]
    for s in (1, -1):
        base = centre + hb @ (sk * unit_vector(np.array([s * 0.55, 0.75, -0.2])))
        if ears_style == "erect":
            tip = base + el * unit_vector(up + 0.25 * s * lat - 0.2 * fwd)
            parts.append(_capsule(base, tip, er, er * 0.2, rgb, SLOT_SKIN, coat=coat, tag="head"))
        elif ears_style == "floppy":
            tip = base + el * unit_vector(-up + 0.5 * s * lat - 0.1 * fwd)
            parts.append(_capsule(base, tip, er * 0.9, er * 0.7, rgb, SLOT_SKIN, coat=coat, tag="head"))
        elif ears_style == "side":
            tip = base + el * unit_vector(s * lat - 0.2 * up - 0.2 * fwd)
            parts.append(_capsule(base, tip, er, er * 0.5, rgb, SLOT_SKIN, coat=coat, tag="head"))
        elif ears_style == "tall":
            tip = base + el * unit_vector(up - 0.35 * fwd + 0.2 * s * lat)
            parts.append(_capsule(base, tip, er, er * 0.35, rgb, SLOT_SKIN, coat=coat, tag="head"))
    return centre, hb, neck1


def _tail(parts, p, rgb, root, back_dir_pitch, curl, wag, n=4, coat=True, r=None):
    """A tail of ``n`` capsules from ``root``: first segment pitched ``back_dir_pitch`` (deg, up
    positive, pointing backwards), each next one curled by ``curl`` deg, wagging ``wag`` rad."""
    r0, r1 = p["tail_r"] if r is None else r
    seg = p["tail_len"] / n
    a = root
    for i in range(n):
        pitch = math.radians(back_dir_pitch + curl * i)
        d = _dir(math.pi + wag * (1 + 0.5 * i), pitch)
        b = a + seg * d
        parts.append(_capsule(a, b, r0 + (r1 - r0) * i / n, r0 + (r1 - r0) * (i + 1) / n, rgb, SLOT_SKIN,
                              coat=coat, tag="tail"))
        a = b


def _quadruped(species: str, p: dict, gait: str, phase: float, rng: np.random.Generator, rgb) -> tuple:
    g = _GAITS[gait]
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
    rb = axis_angle_matrix(_X, -pitch)

    def body(q):   # torso-attached point -> posed
        return c0 + rb @ (np.asarray(q, float) - c0) + np.array([0.0, bob, 0.0])

    w = p["width"]
    chest, belly, rump = p["chest"], p["belly"], p["rump"]
    rot = rb
    parts.append(_ellipsoid(body((0, hf + 0.35 * chest, L / 2 - 0.05 * L)), rot,
                            (chest * w, chest, 0.28 * L + 0.3 * chest), rgb, SLOT_SKIN, coat=True, tag="body",
                            fine=True))
    parts.append(_ellipsoid(body((0, 0.5 * (hf + hh) + 0.3 * belly, 0)), rot, (belly * w, belly, 0.42 * L), rgb,
                            SLOT_SKIN, coat=True, tag="body", fine=True))
    rump_c = (0, hh + 0.35 * rump, -L / 2 + 0.02 * L)
    rump_len = 0.22 * L + 0.3 * rump
    parts.append(_ellipsoid(body(rump_c), rot, (rump * w, rump, rump_len), rgb, SLOT_SKIN, coat=True,
                            tag="body", fine=True))
    # legs
    duty, stride, lift = g["duty"], g["stride"] * leg_len, g["lift"] * leg_len
    hoof_rgb = np.array([0.12, 0.1, 0.08]) if p.get("hoof") else rgb
    jitter = rng.normal(0, 0.04, 4) if gait == "stand" else np.zeros(4)
    for i, (name, side) in enumerate((("F", 1), ("F", -1), ("H", 1), ("H", -1))):
        off = g["offsets"][i]
        dz, dy, swing = _leg_cycle(phase + off, duty, stride, lift)
        dz += jitter[i] * leg_len
        lr = "l" if side > 0 else "r"
        if name == "F":
            root = body((side * p["lat_f"], hf, L / 2))
            target = np.array([root[0], paw + dy, L / 2 + 0.04 * leg_len + dz])
            fold = 0.0 if swing < 0 else math.sin(math.pi * swing)
            ang = math.radians(12.0 - 95.0 * fold)          # wrist behind the paw; folds forward in swing
            wrist = target + f3 * np.array([0.0, math.cos(ang), -math.sin(ang)])
            elbow, wrist = _two_bone(root, wrist, f1, f2, np.array([0.0, 0.0, -1.0]))
            paw_pt = wrist - f3 * np.array([0.0, math.cos(ang), -math.sin(ang)])
            r0, r1, r2 = p["front_r"]
            parts.append(_capsule(root, elbow, r0, r1, rgb, SLOT_SKIN, coat=True, tag="leg"))
            parts.append(_capsule(elbow, wrist, r1, r2, rgb, SLOT_SKIN, coat=True, tag="leg"))
            parts.append(_capsule(wrist, paw_pt, r2, paw * 0.8, rgb, SLOT_SKIN, coat=True, tag="leg"))
            kp[f"{lr}_shoulder"], rad[f"{lr}_shoulder"] = root, chest * w
            kp[f"{lr}_elbow"], rad[f"{lr}_elbow"] = elbow, 1.3 * r1
            kp[f"{lr}_front_paw"], rad[f"{lr}_front_paw"] = paw_pt, paw
        else:
            root = body((side * p["lat_h"], hh, -L / 2))
            target = np.array([root[0], paw + dy, -L / 2 - 0.06 * leg_len + dz])
            fold = 0.0 if swing < 0 else math.sin(math.pi * swing)
            ang = math.radians(18.0 + 30.0 * fold)          # hock behind the paw
            hock = target + h3 * np.array([0.0, math.cos(ang), -math.sin(ang)])
            knee, hock = _two_bone(root, hock, h1, h2, np.array([0.0, 0.0, 1.0]))
            paw_pt = hock - h3 * np.array([0.0, math.cos(ang), -math.sin(ang)])
            r0, r1, r2 = p["hind_r"]
            parts.append(_capsule(root, knee, r0, r1, rgb, SLOT_SKIN, coat=True, tag="leg"))
            parts.append(_capsule(knee, hock, r1, r2, rgb, SLOT_SKIN, coat=True, tag="leg"))
            parts.append(_capsule(hock, paw_pt, r2, paw * 0.8, rgb, SLOT_SKIN, coat=True, tag="leg"))
            kp[f"{lr}_hip"], rad[f"{lr}_hip"] = root, rump * w
            kp[f"{lr}_knee"], rad[f"{lr}_knee"] = knee, 0.5 * (r0 + r1)
            kp[f"{lr}_back_paw"], rad[f"{lr}_back_paw"] = paw_pt, paw
        d_paw = np.array([0.0, 0.0, 1.0])
        parts.append(_ellipsoid(paw_pt + 0.3 * paw * d_paw - np.array([0, 0.1 * paw, 0]), np.eye(3),
                                (paw * 1.05, paw * 0.8, paw * 1.4), hoof_rgb,
                                SLOT_HARD if p.get("hoof") else SLOT_SKIN, coat=not p.get("hoof"), tag="leg"))
    # neck, head, tail
    neck0 = body((0, hf + 0.75 * chest, L / 2 + 0.12 * L))
    yaw_h = rng.normal(0, 0.3) if gait in ("stand", "walk") else rng.normal(0, 0.12)
    np_ = math.radians(p["neck_pitch"] + rng.normal(0, 10)) + pitch
    neck_dir = _dir(0.5 * yaw_h, np_)
    head_fwd = _dir(yaw_h, math.radians(p["head_pitch"] + rng.normal(0, 12)) + pitch)
    style = str(rng.choice(p["ears"]))
    centre, hb, neck1 = _head_parts(parts, kp, rad, p, rgb, neck0, neck_dir, p["neck_len"], head_fwd, dark,
                                    ears_style=style)
    if p.get("mane"):
        mane = np.clip(rgb * 0.35, 0, 1) if rng.random() < 0.7 else _jitter_colour(rng, (0.9, 0.88, 0.8))
        up_n = unit_vector(cross3(neck_dir, cross3(np.array([0, 1.0, 0]), neck_dir)))
        parts.append(_capsule(neck0 + 0.6 * p["neck_r"][0] * up_n, neck1 + 0.6 * p["neck_r"][1] * up_n,
                              0.55 * p["neck_r"][0], 0.5 * p["neck_r"][1], mane, SLOT_CLOTH))
        tail_rgb = mane
    else:
        tail_rgb = rgb
    if p.get("horns") and rng.random() < 0.5:
        for s in (1, -1):
            base = centre + hb @ (np.array(p["skull"]) * unit_vector(np.array([s * 0.5, 0.8, 0.1])))
            parts.append(_capsule(base, base + p["skull"][0] * 1.2 * unit_vector(s * hb[:, 0] + 0.8 * hb[:, 1]),
                                  0.025 * p["size"], 0.008, (0.85, 0.8, 0.7), SLOT_HARD))
    tail_root = body((0, hh + 0.55 * rump, -L / 2 + 0.02 * L - 0.85 * rump_len))
    tp = rng.uniform(*p["tail_pitch"])
    wag = 0.35 * math.sin(2 * math.pi * phase * 2) if species == "dog" else rng.normal(0, 0.15)
    _tail(parts, p, tail_rgb, tail_root, tp + math.degrees(pitch), rng.uniform(*p["tail_curl"]), wag,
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
        hock_dz = stride * (-0.35 + 0.6 * float(_smoothstep(np.array(s))))
        foot_ang = math.radians(40 - 45 * s)
        body_pitch = math.radians(35 - 15 * airborne)
    hip_c = np.array([0.0, hip_y, 0.0])
    axis = np.array([0.0, math.sin(body_pitch), math.cos(body_pitch)])
    rot = frame_from_lateral_up(np.array([1.0, 0, 0]), cross3(axis, np.array([1.0, 0, 0])))   # (lat, up, fwd=axis)
    L, br, w = p["body_len"], p["body_r"], p["width"]
    parts.append(_ellipsoid(hip_c + 0.28 * L * axis + 0.1 * br * rot[:, 1], rot, (br * w * 1.05, br * 1.05, 0.42 * L), rgb,
                            SLOT_SKIN, coat=True, tag="body", fine=True))
    parts.append(_ellipsoid(hip_c + 0.78 * L * axis + 0.02 * rot[:, 1], rot, (br * w * 0.7, br * 0.72, 0.25 * L),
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
        knee, hock = _two_bone(hip, hock_t, l1, l2, np.array([0.0, 0.0, 1.0]))
        toe = hock + l3 * np.array([0.0, -math.sin(foot_ang), math.cos(foot_ang)])
        parts.append(_capsule(hip, knee, r0, r1 * 1.4, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(_capsule(knee, hock, r1, r2, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(_capsule(hock, toe, r2, r2 * 0.8, rgb, SLOT_SKIN, coat=True, tag="leg"))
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
        parts.append(_capsule(sh, elbow, fr0, fr1, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(_capsule(elbow, wrist, fr1, fr1 * 0.8, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(_capsule(wrist, paw_pt, fr1 * 0.8, fr1 * 0.6, rgb, SLOT_SKIN, coat=True, tag="leg"))
        kp[f"{lr}_shoulder"], rad[f"{lr}_shoulder"] = sh, 0.7 * br * w
        kp[f"{lr}_elbow"], rad[f"{lr}_elbow"] = elbow, fr1 * 1.3
        kp[f"{lr}_front_paw"], rad[f"{lr}_front_paw"] = paw_pt, fr1
    # neck and head
    neck0 = hip_c + 0.98 * L * axis + 0.05 * rot[:, 1]
    neck_dir = unit_vector(axis + 1.2 * np.array([0.0, 1.0, 0.0]))
    yaw_h = rng.normal(0, 0.2)
    head_fwd = _dir(yaw_h, math.radians(rng.normal(-5, 12)))
    _head_parts(parts, kp, rad, p, rgb, neck0, neck_dir, p["neck_len"], head_fwd, dark, ears_style="tall")
    # tail: back and down to the ground, lifted in flight
    a = hip_c - 0.08 * L * axis          # the tail starts inside the body
    tail_root = None
    n = 4
    seg = p["tail_len"] / n
    r_a, r_b = p["tail_r"]
    pitch0 = -math.degrees(body_pitch) - 10 + 25 * airborne
    for i in range(n):
        d = _dir(math.pi + rng.normal(0, 0.03), math.radians(pitch0 + (12 - 10 * airborne) * i))
        b = a + seg * d
        if b[1] < r_a * 0.5:   # tail rests on the ground
            b[1] = r_a * 0.5
        parts.append(_capsule(a, b, r_a + (r_b - r_a) * i / n, r_a + (r_b - r_a) * (i + 1) / n, rgb, SLOT_SKIN,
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
    leg_rgb = _jitter_colour(rng, [(0.95, 0.7, 0.2), (0.9, 0.5, 0.3), (0.3, 0.3, 0.3), (0.85, 0.6, 0.5)][
        rng.integers(4)])
    beak_rgb = leg_rgb if rng.random() < 0.7 else _jitter_colour(rng, (0.2, 0.2, 0.2))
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
            dz, dy, _ = _leg_cycle(t + off, duty, stride, 0.25 * tar)
            feet.append((dz, dy))
        hip_y = stand + 0.01 * math.cos(4 * math.pi * t)
        spread = rng.uniform(0.0, 0.25) if rng.random() < 0.8 else rng.uniform(0.5, 1.0)
        head_z = 0.04 * math.sin(4 * math.pi * t)          # pigeon head bob
    bp = math.radians(p["body_pitch"] + rng.normal(0, 6))
    rot = axis_angle_matrix(_X, -bp)   # nose up
    bx = np.array(p["body"])
    centre = np.array([0.0, hip_y + 0.45 * bx[1], 0.0])
    parts.append(_ellipsoid(centre, rot, bx, rgb, SLOT_SKIN, coat=True, tag="body", fine=True))
    # tail feathers
    tail_root = centre + rot @ np.array([0.0, 0.25 * bx[1], -0.92 * bx[2]])
    tdir = _dir(math.pi, math.radians(rng.uniform(5, 35)) + bp)
    trot = frame_from_lateral_up(np.array([1.0, 0, 0]), cross3(tdir, np.array([1.0, 0, 0])))
    parts.append(_ellipsoid(tail_root + 0.3 * p["tail_len"] * tdir, trot,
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
        ankle, foot = _two_bone(knee, foot_t, tib, tar, np.array([0.0, 0.0, -1.0]))
        parts.append(_capsule(knee, ankle, r_tib, r_tib * 0.6, rgb, SLOT_SKIN, coat=True, tag="leg"))
        parts.append(_capsule(ankle, foot, r_tar, r_tar, leg_rgb, SLOT_HARD))
        for ang in (-0.5, 0.0, 0.5):
            parts.append(_capsule(foot, foot + p["toe"] * _dir(ang, -0.1), r_tar * 0.8, r_tar * 0.6, leg_rgb,
                                  SLOT_HARD))
        parts.append(_capsule(foot, foot + 0.5 * p["toe"] * _dir(math.pi, -0.1), r_tar * 0.8, r_tar * 0.6,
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
            parts.append(_ellipsoid(0.5 * (a + b) + 0.35 * c * cd, r_, (0.55 * seg_len, 0.012, 0.55 * c), wing_rgb,
                                    SLOT_SKIN, coat=True, tag="wing"))
        kp[f"{lr}_shoulder"], rad[f"{lr}_shoulder"] = root, 0.025
        kp[f"{lr}_elbow"], rad[f"{lr}_elbow"] = wrist, 0.02
        kp[f"{lr}_front_paw"], rad[f"{lr}_front_paw"] = tip, 0.015
    # neck, head, beak
    neck0 = centre + rot @ np.array([0.0, 0.5 * bx[1], 0.75 * bx[2]])
    nd = unit_vector(np.array([0.0, 1.0, 0.35 + head_z * 5]))
    neck1 = neck0 + p["neck_len"] * nd
    parts.append(_capsule(neck0, neck1, p["neck_r"] * 1.3, p["neck_r"], rgb, SLOT_SKIN, coat=True, tag="neck"))
    kp["neck"], rad["neck"] = neck0 + 0.33 * (neck1 - neck0), p["neck_r"]
    hr = p["head_r"]
    hc = neck1 + np.array([0.0, 0.5 * hr, 0.2 * hr + head_z])
    parts.append(_sphere(hc, hr, rgb, SLOT_SKIN, coat=True, tag="head"))
    fwd = _dir(rng.normal(0, 0.35), math.radians(rng.normal(-10, 12)))
    hb = frame_from_lateral_up(cross3(np.array([0.0, 1.0, 0.0]), fwd), np.array([0.0, 1.0, 0.0]))
    beak0 = hc + 0.8 * hr * hb[:, 2]
    beak1 = beak0 + p["beak_len"] * unit_vector(hb[:, 2] - 0.2 * hb[:, 1])
    parts.append(_capsule(beak0, beak1, p["beak_r"], 0.003, beak_rgb, SLOT_HARD))
    kp["nose"], rad["nose"] = beak1, 0.015
    if rng.random() < 0.25:   # comb
        parts.append(_ellipsoid(hc + 0.9 * hr * hb[:, 1], hb, (0.2 * hr, 0.45 * hr, 0.6 * hr), (0.85, 0.1, 0.1),
                                SLOT_HARD))
    e = np.array(p["eye"], float)
    for s, name in ((1, "l_eye"), (-1, "r_eye")):
        d = hb @ unit_vector(np.array([s * e[0], e[1], e[2]]))
        parts.append(_sphere(hc + (hr - 0.3 * p["eye_r"]) * d, p["eye_r"], (0.03, 0.03, 0.03), SLOT_HARD))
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
    preset = _QUAD.get(species) or {"kangaroo": _KANGAROO, "bird": _BIRD}[species]
    p = params if params is not None else _jitter_params(preset, rng)
    rgb = _coat_colours(rng, preset["colours"]) if rgb is None else rgb
    if species in _QUAD:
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
    pattern = _make_pattern(rng, preset["patterns"], scale, bbox, rgb)
    fig = Figure(parts, np.array([kp[n] for n in AP10K]), np.array([rad[n] for n in AP10K]), pattern, "animal",
                 species)
    yaw = rng.uniform(0, 2 * math.pi) if yaw is None else float(yaw)
    t = np.eye(4)
    t[:3, :3] = axis_angle_matrix(_Y, yaw)
    fig.transform = t
    fig.gait, fig.phase, fig.params, fig.rgb, fig.cycle_distance = gait, phase, p, rgb, cycle
    return fig


# ----------------------------------------------------------------------------------------------
# camera
# ----------------------------------------------------------------------------------------------

@dataclass
class Camera:
    """Pinhole camera. ``pose``: camera-to-world (4, 4) in OpenGL axes (x right, y up, looking
    along -z); intrinsics in pixels of a ``width`` x ``height`` image, continuous coordinates
    (pixel (i, j) covers [j, j+1] x [i, i+1])."""

    pose: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    znear: float = 0.05
    zfar: float = 200.0

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points -> (N, 2) pixels (x right, y down) and (N,) depth along the view
        axis (positive in front; pixels are NaN where depth <= 0)."""
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        r, c = self.pose[:3, :3], self.pose[:3, 3]
        pc = (pts - c) @ r
        z = -pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.cx + self.fx * pc[:, 0] / z
            v = self.cy - self.fy * pc[:, 1] / z
        uv = np.stack([u, v], axis=1)
        uv[z <= 1e-6] = np.nan
        return uv, z

    @property
    def position(self) -> np.ndarray:
        return self.pose[:3, 3].copy()


def look_at_camera(eye, target, width: int, height: int, fov_deg: float = 50.0, roll_deg: float = 0.0,
                   cx: float | None = None, cy: float | None = None) -> Camera:
    """A camera at ``eye`` looking at ``target`` (world up +y) with horizontal field of view
    ``fov_deg`` over the image width."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    f = unit_vector(target - eye)
    right = cross3(f, np.array([0.0, 1.0, 0.0]))
    right = unit_vector(right) if np.linalg.norm(right) > 1e-6 else np.array([1.0, 0, 0])
    up = cross3(right, f)
    r = np.stack([right, up, -f], axis=1)
    if roll_deg:
        r = r @ axis_angle_matrix(np.array([0, 0, 1.0]), math.radians(roll_deg))
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = r, eye
    focal = (width / 2) / math.tan(math.radians(fov_deg) / 2)
    return Camera(pose, focal, focal, width / 2 if cx is None else cx, height / 2 if cy is None else cy,
                  int(width), int(height))


def _random_camera(verts: np.ndarray, rng: np.random.Generator, width: int, height: int) -> Camera:
    """Random view of the point cloud ``verts``: yaw all around, elevation -10..40 deg, fov 30..70,
    subject spanning 35..95 % of the image side, off-centre (sometimes partly cut off)."""
    lo, hi = verts.min(0), verts.max(0)
    target = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(verts - target, axis=1).max())
    yaw = rng.uniform(0, 2 * math.pi)
    elev = math.radians(rng.uniform(-10, 40))
    fov = rng.uniform(30, 70)
    roll = float(np.clip(rng.normal(0, 5), -15, 15))
    fill = rng.uniform(0.35, 0.95)
    d = np.array([math.cos(elev) * math.sin(yaw), math.sin(elev), math.cos(elev) * math.cos(yaw)])
    side = min(width, height)
    dist = radius / math.tan(math.radians(fov) / 2) / fill + radius
    sub = verts[:: max(1, len(verts) // 400)]
    for _ in range(3):
        cam = look_at_camera(target + dist * d, target, width, height, fov, roll)
        uv, _ = cam.project(sub)
        ext = float(max(np.ptp(uv[:, 0]), np.ptp(uv[:, 1])))
        new = dist * ext / (fill * side)
        dist = max(new, radius * 1.1 + 0.1)
    cam = look_at_camera(target + dist * d, target, width, height, fov, roll)
    uv, _ = cam.project(sub)
    umin, umax = uv.min(0), uv.max(0)
    size = umax - umin
    centre = 0.5 * (umin + umax)
    dims = np.array([width, height], float)
    slack = np.maximum(dims - size, 0.0) / 2
    if rng.random() < 0.25:   # partly outside the image: 10..40 % of the box beyond one or two borders
        ang = rng.uniform(0, 2 * math.pi)
        off = np.array([math.cos(ang), math.sin(ang)]) * (slack + rng.uniform(0.1, 0.4) * size)
    else:
        off = rng.uniform(-1, 1, 2) * slack * 0.9
    shift = dims / 2 + off - centre
    cam.cx += float(shift[0])
    cam.cy += float(shift[1])
    cam.znear = max(0.02, 0.5 * (dist - radius))
    cam.zfar = dist + radius + 50.0
    return cam


# ----------------------------------------------------------------------------------------------
# backgrounds and degradations
# ----------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def _photos() -> tuple[np.ndarray, ...]:
    """RGB photos shipped offline by installed packages (scikit-learn's sample images)."""
    out = []
    try:
        spec = importlib.util.find_spec("sklearn")
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        d = Path(list(spec.submodule_search_locations)[0]) / "datasets" / "images"
        for p in sorted(d.glob("*.jp*g")):
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is not None:
                out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return tuple(out)


def photo_backgrounds_available() -> int:
    return len(_photos())


def _noise_field(rng: np.random.Generator, h: int, w: int, cell: float) -> np.ndarray:
    """Smooth noise with features of ``cell`` pixels, ~N(0, 1)."""
    gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
    n = rng.standard_normal((gh, gw)).astype(np.float32)
    n = cv2.resize(n, (w, h), interpolation=cv2.INTER_CUBIC)
    return n / (float(n.std()) + 1e-6)


def _palette_map(rng: np.random.Generator, x: np.ndarray, k: int | None = None) -> np.ndarray:
    """Map a scalar field to colours through a random k-colour ramp. Returns float RGB [0, 1]."""
    k = k or int(rng.integers(2, 5))
    cols = np.stack([_random_colour(rng, sat=(0.0, 0.8), val=(0.1, 0.95)) for _ in range(k)])
    x = (x - x.min()) / (np.ptp(x) + 1e-6) * (k - 1)
    i = np.clip(np.floor(x).astype(int), 0, k - 2)
    f = (x - i)[..., None]
    return cols[i] * (1 - f) + cols[i + 1] * f


def _coords(rng, h, w):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    if rng.random() < 0.5:   # perspective-ish warp (a floor or a wall seen at an angle)
        src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
        dst = src + rng.uniform(-0.35, 0.35, (4, 2)).astype(np.float32) * np.float32([w, h])
        m = cv2.getPerspectiveTransform(src, dst)
        p = np.stack([xx, yy, np.ones_like(xx)], -1) @ m.T.astype(np.float32)
        xx, yy = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
    a = rng.uniform(0, math.pi)
    return xx * math.cos(a) + yy * math.sin(a), -xx * math.sin(a) + yy * math.cos(a)


_BACKGROUNDS = ("noise", "gradient", "checker", "stripes", "polygons", "horizon", "photo")


def random_background(rng: np.random.Generator, w: int, h: int, kinds: tuple[str, ...] = _BACKGROUNDS) -> np.ndarray:
    """A random background (h, w, 3) uint8 RGB of one of ``kinds``: noise, gradient, checker,
    stripes, polygons, horizon (sky over a floor) or photo (a crop of an offline photo; skipped
    when none is installed)."""
    photos = _photos()
    kinds = [k for k in kinds if k != "photo" or photos] or ["noise"]
    kind = str(rng.choice(kinds))
    side = max(w, h)
    if kind == "photo":
        src = photos[rng.integers(len(photos))]
        sh, sw = src.shape[:2]
        c = int(min(sh, sw) * rng.uniform(0.15, 1.0))
        ch, cw = (c, max(1, int(c * w / h))) if w <= h else (max(1, int(c * h / w)), c)
        ch, cw = min(ch, sh), min(cw, sw)
        y0, x0 = rng.integers(0, sh - ch + 1), rng.integers(0, sw - cw + 1)
        img = cv2.resize(src[y0:y0 + ch, x0:x0 + cw], (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
        if rng.random() < 0.5:
            img = img[:, ::-1]
        if rng.random() < 0.3:
            img = img[..., rng.permutation(3)]
    elif kind == "noise":
        x = sum(a * _noise_field(rng, h, w, side * s) for a, s in ((1.0, rng.uniform(0.2, 0.6)),
                                                                   (0.6, rng.uniform(0.05, 0.15)),
                                                                   (0.3, rng.uniform(0.01, 0.04))))
        img = _palette_map(rng, x)
    elif kind == "gradient":
        xx, yy = _coords(rng, h, w)
        x = xx if rng.random() < 0.6 else np.hypot(xx - rng.uniform(0, w), yy - rng.uniform(0, h))
        img = _palette_map(rng, x + 0.15 * side * _noise_field(rng, h, w, side * 0.3), int(rng.integers(2, 4)))
    elif kind in ("checker", "stripes"):
        xx, yy = _coords(rng, h, w)
        cell = side * rng.uniform(0.03, 0.25)
        c1, c2 = _random_colour(rng), _random_colour(rng)
        if kind == "checker":
            m = ((np.floor(xx / cell) + np.floor(yy / cell)) % 2).astype(np.float32)
        else:
            m = ((np.floor(xx / cell)) % 2).astype(np.float32)
        img = c1[None, None] * (1 - m[..., None]) + c2[None, None] * m[..., None]
    elif kind == "polygons":
        img = np.ones((h, w, 3), np.float32) * _random_colour(rng)[None, None]
        for _ in range(int(rng.integers(5, 30))):
            col = tuple(float(c) for c in _random_colour(rng))
            if rng.random() < 0.6:
                pts = (rng.uniform(-0.2, 1.2, (int(rng.integers(3, 7)), 2)) * [w, h]).astype(np.int32)
                hull = cv2.convexHull(pts) if rng.random() < 0.7 else pts
                cv2.fillPoly(img, [hull.reshape(-1, 2)], col, cv2.LINE_AA)
            elif rng.random() < 0.5:
                cv2.circle(img, (int(rng.uniform(0, w)), int(rng.uniform(0, h))), int(rng.uniform(2, side / 3)),
                           col, -1, cv2.LINE_AA)
            else:
                p1 = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
                p2 = (int(rng.uniform(0, w)), int(rng.uniform(0, h)))
                cv2.line(img, p1, p2, col, int(rng.integers(1, max(2, side // 12))), cv2.LINE_AA)
    else:   # horizon: sky gradient over a textured floor
        hz = int(h * rng.uniform(0.2, 0.8))
        sky = _palette_map(rng, np.mgrid[0:h, 0:w][0].astype(np.float32) + 3 * _noise_field(rng, h, w, side / 4), 2)
        floor = _palette_map(rng, sum(_noise_field(rng, h, w, side * s) for s in (0.3, 0.08, 0.02)))
        if rng.random() < 0.4:
            xx, yy = _coords(rng, h, w)
            m = ((np.floor(xx / (side * 0.1)) + np.floor(yy / (side * 0.1))) % 2)[..., None]
            floor = floor * (0.75 + 0.25 * m)
        img = sky.copy()
        img[hz:] = floor[hz:]
    img = np.asarray(img, np.float32)
    if rng.random() < 0.5:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.5, 2.5))
    img = img * rng.uniform(0.7, 1.2) + rng.normal(0, 0.03, 3).astype(np.float32)
    return np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)


def degrade(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random blur, motion blur, colour jitter, low resolution, sensor noise and JPEG (RGB uint8)."""
    h, w = img.shape[:2]
    x = img.astype(np.float32)
    if rng.random() < 0.3:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.3, 1.3))
    if rng.random() < 0.2:
        k = int(rng.integers(3, 8))
        ker = np.zeros((k, k), np.float32)
        ker[k // 2, :] = 1.0
        rot = cv2.getRotationMatrix2D(((k - 1) / 2, (k - 1) / 2), rng.uniform(0, 180), 1.0)
        ker = cv2.warpAffine(ker, rot, (k, k))
        x = cv2.filter2D(x, -1, ker / max(float(ker.sum()), 1e-6))
    if rng.random() < 0.15:
        f = rng.uniform(0.4, 0.8)
        small = cv2.resize(x, (max(8, int(w * f)), max(8, int(h * f))), interpolation=cv2.INTER_AREA)
        x = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    if rng.random() < 0.8:   # colour jitter
        x = x / 255.0
        grey = x.mean(axis=2, keepdims=True)
        x = grey + (x - grey) * rng.uniform(0.6, 1.4)                           # saturation
        x = (x - 0.5) * rng.uniform(0.7, 1.3) + 0.5 + rng.uniform(-0.12, 0.12)  # contrast, brightness
        x = x * rng.uniform(0.9, 1.1, 3).astype(np.float32)                     # white balance
        x = np.clip(x, 0, 1) ** rng.uniform(0.8, 1.25)                          # gamma
        x = x * 255.0
        if rng.random() < 0.2:
            hsv = cv2.cvtColor(np.clip(x, 0, 255).astype(np.uint8), cv2.COLOR_RGB2HSV)
            hsv[..., 0] = ((hsv[..., 0].astype(int) + int(rng.integers(-8, 9))) % 180).astype(np.uint8)
            x = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).astype(np.float32)
    if rng.random() < 0.05:
        x = np.repeat(x.mean(axis=2, keepdims=True), 3, axis=2)
    if rng.random() < 0.6:
        x = x + rng.normal(0, rng.uniform(1, 7), x.shape).astype(np.float32)
    out = np.clip(x + 0.5, 0, 255).astype(np.uint8)
    if rng.random() < 0.5:
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(20, 96))])
        if ok:
            out = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return out


def _composite(rgb: np.ndarray, mask: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """Figure over background with a one-pixel soft edge (OSMesa has no multisampling)."""
    comp = np.where(mask[..., None], rgb, bg)
    m8 = mask.astype(np.uint8)
    ker = np.ones((3, 3), np.uint8)
    edge = (cv2.dilate(m8, ker) - cv2.erode(m8, ker)).astype(bool)
    if edge.any():
        soft = cv2.GaussianBlur(comp, (3, 3), 0.7)
        comp[edge] = soft[edge]
    return comp


# ----------------------------------------------------------------------------------------------
# the renderer
# ----------------------------------------------------------------------------------------------

@dataclass
class Sample:
    """One rendered sample: ``image`` (H, W, 3) uint8 RGB; ``keypoints`` (17, 2) float32 pixels;
    ``visible`` / ``in_frame`` (17,) bool; ``depth`` (17,) camera depth; ``mask`` (H, W) bool
    figure (and occluder) pixels; ``camera``; ``figure``."""

    image: np.ndarray
    keypoints: np.ndarray
    visible: np.ndarray
    in_frame: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    camera: Camera
    figure: Figure | None = None


def _ensure_gl_platform() -> None:
    if "PYOPENGL_PLATFORM" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["PYOPENGL_PLATFORM"] = "osmesa"


class SynthRenderer:
    """Renders synthetic keypoint samples; owns one pyrender.OffscreenRenderer (reused)."""

    def __init__(self, size: int = DEFAULT_SIZE, height: int | None = None):
        _ensure_gl_platform()
        import pyrender
        self._pr = pyrender
        self.width = int(size)
        self.height = int(size if height is None else height)
        self._r = pyrender.OffscreenRenderer(self.width, self.height)
        memoize_programs(self._r)  # the OSMesa shader-cache fix, shared with the previews

    # -- public API -------------------------------------------------------------------------
    def human(self, joints22: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(22, 3) world joints -> image (S, S, 3) uint8 RGB, keypoints (17, 2) float32 px (COCO-17
        order), visible (17,) bool."""
        s = self.human_sample(joints22, rng)
        return s.image, s.keypoints, s.visible

    def animal(self, rng: np.random.Generator, species: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A random animal (of ``species``) -> image, keypoints (17, 2) (AP-10K order), visible."""
        s = self.animal_sample(rng, species)
        return s.image, s.keypoints, s.visible

    def human_sample(self, joints22: np.ndarray, rng: np.random.Generator, **kw) -> Sample:
        return self.render_figure(human_figure(joints22, rng), rng, **kw)

    def animal_sample(self, rng: np.random.Generator, species: str | None = None, **kw) -> Sample:
        return self.render_figure(animal_figure(rng, species), rng, **kw)

    def close(self) -> None:
        if self._r is not None:
            self._r.delete()
            self._r = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- rendering --------------------------------------------------------------------------
    def render_figure(self, fig: Figure, rng: np.random.Generator, *, camera: Camera | None = None,
                      background: np.ndarray | None = None, degrade_image: bool = True,
                      occluders: bool = True, lights: list | None = None) -> Sample:
        """Film ``fig``: random (or given) camera, lights, occluders, background, degradations."""
        mesh = build_mesh(fig)
        verts = np.concatenate([m[0] for m in mesh.values()]).astype(np.float64)
        cam = camera if camera is not None else _random_camera(verts, rng, self.width, self.height)
        extra = _random_occluders(rng, fig, cam, verts) if occluders and rng.random() < 0.2 else []
        if extra:
            mesh = build_mesh(fig, extra)
        lights = lights if lights is not None else random_lights(rng, verts, cam)
        rgb, depth = self._render(mesh, cam, lights, rng)
        bg = background if background is not None else random_background(rng, self.width, self.height)
        img = _composite(rgb, depth > 0, bg)
        if degrade_image:
            img = degrade(img, rng)
        kp3 = world_keypoints(fig)
        uv, z, in_frame, visible = keypoint_visibility(kp3, fig.radii, cam, depth)
        return Sample(img, uv.astype(np.float32), visible, in_frame, z.astype(np.float32), depth > 0, cam, fig)

    def render_parts(self, parts: list[Part], camera: Camera, lights: list | None = None):
        """Render world-frame ``parts`` with ``camera``: (rgb (H, W, 3) uint8, depth (H, W) float32,
        0 where empty). For tests and debugging."""
        fig = Figure(list(parts), np.zeros((0, 3)), np.zeros(0))
        mesh = build_mesh(fig)
        verts = np.concatenate([m[0] for m in mesh.values()]).astype(np.float64)
        lights = lights if lights is not None else [("dir", camera.position - verts.mean(0), (1, 1, 1), 3.0)]
        return self._render(mesh, camera, lights, np.random.default_rng(0), ambient=0.4)

    def _render(self, mesh: dict, cam: Camera, lights: list, rng: np.random.Generator, ambient: float | None = None):
        pr = self._pr
        if (cam.width, cam.height) != (self.width, self.height):
            raise ValueError(f"camera is {cam.width}x{cam.height}, renderer {self.width}x{self.height}")
        amb = rng.uniform(0.1, 0.5) if ambient is None else ambient
        scene = pr.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=np.full(3, amb) * rng.uniform(0.9, 1.1, 3))
        prims = []
        for slot, (v, n, c, f) in sorted(mesh.items()):
            mat = pr.MetallicRoughnessMaterial(
                baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=float(rng.uniform(0, 0.15)),
                roughnessFactor=float(rng.uniform(0.3, 0.6) if slot == SLOT_HARD else rng.uniform(0.5, 1.0)))
            prims.append(pr.Primitive(positions=v, normals=n, color_0=c, indices=f, material=mat))
        scene.add(pr.Mesh(prims))
        scene.add(pr.IntrinsicsCamera(cam.fx, cam.fy, cam.cx, cam.cy, znear=cam.znear, zfar=cam.zfar), pose=cam.pose)
        for kind, vec, col, inten in lights:
            if kind == "dir":   # vec: direction towards the light
                pose = np.eye(4)
                pose[:3, :3] = frame_from_z(vec)
                scene.add(pr.DirectionalLight(color=np.asarray(col, float), intensity=float(inten)), pose=pose)
            else:               # vec: position
                pose = np.eye(4)
                pose[:3, 3] = vec
                scene.add(pr.PointLight(color=np.asarray(col, float), intensity=float(inten)), pose=pose)
        # RGBA is honoured with framebuffers (EGL, pyglet); OSMesa renders to its default buffer and
        # returns RGB only, so the figure mask is taken from the depth buffer (> 0) everywhere.
        color, depth = self._r.render(scene, flags=pr.RenderFlags.RGBA)
        return np.ascontiguousarray(color[..., :3]), np.asarray(depth, dtype=np.float32)


def random_lights(rng: np.random.Generator, verts: np.ndarray, cam: Camera) -> list:
    """1-3 directional lights (mostly from above, random azimuth, tinted) and sometimes a point light."""
    target = verts.mean(0)
    radius = float(np.linalg.norm(verts - target, axis=1).max())
    out = []
    for i in range(int(rng.integers(1, 4))):
        az, el = rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(10, 85))
        d = np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])
        tint = np.clip(1.0 + rng.normal(0, 0.08, 3), 0.7, 1.2)
        out.append(("dir", d, tint, rng.uniform(1.5, 4.5) if i == 0 else rng.uniform(0.3, 2.0)))
    if rng.random() < 0.3:
        pos = target + unit_vector(rng.normal(size=3) + np.array([0, 0.8, 0])) * radius * rng.uniform(1.5, 4)
        dist2 = float(np.sum((pos - target) ** 2))
        out.append(("point", pos, np.clip(1.0 + rng.normal(0, 0.1, 3), 0.7, 1.2), rng.uniform(2, 8) * dist2))
    return out


def _random_occluders(rng, fig: Figure, cam: Camera, verts: np.ndarray) -> list[Part]:
    """1-2 objects on the line between the camera and a random point of the figure."""
    out = []
    radius = 0.5 * float(np.linalg.norm(np.ptp(verts, axis=0)))
    for _ in range(int(rng.integers(1, 3))):
        p = verts[rng.integers(len(verts))]
        c = cam.position + (p - cam.position) * rng.uniform(0.4, 0.85)
        size = radius * rng.uniform(0.12, 0.4)
        col = _random_colour(rng)
        if rng.random() < 0.5:
            rot = axis_angle_matrix(rng.normal(size=3), rng.uniform(0, math.pi))
            out.append(_ellipsoid(c, rot, size * rng.uniform(0.3, 1.0, 3), col, SLOT_OCCLUDER))
        else:
            d = unit_vector(rng.normal(size=3))
            out.append(_capsule(c - size * d, c + size * d, size * rng.uniform(0.15, 0.4), None, col, SLOT_OCCLUDER))
    return out


def keypoint_visibility(kp3: np.ndarray, radii: np.ndarray, cam: Camera, depth: np.ndarray,
                        tol_extra: float = TOL_EXTRA):
    """Project keypoints and apply the visibility rule (module docstring). Returns uv (K, 2),
    z (K,), in_frame (K,), visible (K,)."""
    uv, z = cam.project(kp3)
    h, w = depth.shape
    ok = np.isfinite(uv).all(axis=1) & (z > 0)
    in_frame = ok & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    visible = np.zeros(len(kp3), bool)
    pad = np.pad(depth, 1, mode="edge")
    for k in np.flatnonzero(in_frame):
        i, j = int(uv[k, 1]), int(uv[k, 0])
        zb = pad[i:i + 3, j:j + 3]
        ok = (zb <= 0) | (z[k] - zb <= radii[k] + tol_extra)
        # the keypoint's own pixel, or (a point on a silhouette, where one pixel spans a steep depth
        # change) at least 3 of its 8 neighbours
        visible[k] = bool(ok[1, 1]) or int(ok.sum()) >= 3
    uv = np.where(np.isfinite(uv), uv, -1.0)
    return uv, z, in_frame, visible


# ----------------------------------------------------------------------------------------------
# human poses from the processed mocap
# ----------------------------------------------------------------------------------------------

_MIRROR = [JOINT_INDEX[n[:-1] + {"L": "R", "R": "L"}[n[-1]] if n[-2:] in ("_L", "_R") else n] for n in JOINT_NAMES]


class PoseSource:
    """Random single-frame poses (22, 3) from one split of ``data/processed``: a random take and
    frame, de-normalised features -> :func:`features_to_motion` -> joints; mirrored half the time."""

    def __init__(self, processed: Path, split: str):
        from anyact_runtime.motion.features import features_to_motion

        from ..common import FeatureSet
        self._fs = FeatureSet(Path(processed), split)
        self._to_motion = features_to_motion

    def __len__(self) -> int:
        return len(self._fs)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        fs = self._fs
        i = int(rng.integers(len(fs)))
        f = int(rng.integers(fs.lengths[i]))
        feats = fs.features[fs.starts[i] + f][None].astype(np.float64) * fs.std + fs.mean
        j = self._to_motion(feats).joints()[0]
        if rng.random() < 0.5:
            j = j[_MIRROR] * np.array([-1.0, 1.0, 1.0])
        return j


def _procedural_poses(n: int, seed: int) -> np.ndarray:
    from anyact_runtime.testing.synthetic import procedural_figure
    return procedural_figure(max(n, 2), 30.0, rate_hz=0.45, seed=seed)


# ----------------------------------------------------------------------------------------------
# dataset, clip, preview
# ----------------------------------------------------------------------------------------------

def _render_split(renderer: SynthRenderer, kind: str, n: int, seed: int, split_id: int, poses: PoseSource | None,
                  progress: Callable[[str], None] | None, counter: list) -> dict:
    s = renderer.width
    images = np.zeros((n, s, s, 3), np.uint8)
    kps = np.zeros((n, 17, 2), np.float32)
    vis = np.zeros((n, 17), bool)
    inf = np.zeros((n, 17), bool)
    species = []
    kind_id = 0 if kind == "human" else 1
    for i in range(n):
        rng = np.random.default_rng([seed, kind_id, split_id, i])
        if kind == "human":
            smp = renderer.human_sample(poses.sample(rng), rng)
        else:
            smp = renderer.animal_sample(rng)
            species.append(smp.figure.species)
        images[i], kps[i], vis[i], inf[i] = smp.image, smp.keypoints, smp.visible, smp.in_frame
        counter[0] += 1
        if progress and counter[0] % 500 == 0:
            progress(f"{counter[0]} images, {time.time() - counter[1]:.0f} s")
    return dict(images=images, keypoints=kps, visible=vis, in_frame=inf,
                species=np.array(species if species else ["human"] * n))


def build_dataset(out: Path, processed: Path, n_train: int, n_val: int, seed: int = 0, size: int = DEFAULT_SIZE,
                  progress: Callable[[str], None] | None = None) -> dict:
    """Writes out/human_{train,val}.npz and out/animal_{train,val}.npz with arrays images
    (N, S, S, 3) uint8, keypoints (N, 17, 2) float32, visible (N, 17) bool (plus in_frame
    (N, 17) bool and species (N,) str), and out/meta.json (counts, seconds, ms per image, species
    histogram, visibility rates). ``n_train``/``n_val`` are per head. Human train images come from
    the 'train' split takes, val from the 'val' split. Deterministic for a seed (every sample has
    its own generator seeded by (seed, head, split, index))."""
    out, processed = Path(out), Path(processed)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    counter = [0, t0]
    meta = {"size": size, "seed": seed, "n_train": n_train, "n_val": n_val, "keypoints": {
        "human": list(COCO17), "animal": list(AP10K)}, "photo_backgrounds": photo_backgrounds_available(),
        "files": {}, "species": {}, "visible_rate": {}}
    renderer = SynthRenderer(size)
    try:
        for kind in ("human", "animal"):
            for split_id, (split, n) in enumerate((("train", n_train), ("val", n_val))):
                poses = PoseSource(processed, split) if kind == "human" and n > 0 else None
                d = _render_split(renderer, kind, n, seed, split_id, poses, progress, counter)
                name = f"{kind}_{split}"
                np.savez(out / f"{name}.npz", **d)
                meta["files"][name] = n
                if kind == "animal":
                    sp, cnt = np.unique(d["species"], return_counts=True)
                    meta["species"][split] = {str(a): int(b) for a, b in zip(sp, cnt)}
                if n:
                    meta["visible_rate"][name] = round(float(d["visible"].mean()), 4)
                del d, poses
    finally:
        renderer.close()
    meta["seconds"] = round(time.time() - t0, 2)
    total = 2 * (n_train + n_val)
    meta["images"] = total
    meta["ms_per_image"] = round(1000 * meta["seconds"] / max(total, 1), 2)
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
    return meta


def render_animal_clip(path: Path, species: str = "kangaroo", seconds: float = 4.0, fps: float = 20.0,
                       size: tuple[int, int] = (480, 360), seed: int = 0, pan: float = 0.85) -> dict:
    """A procedurally animated animal (continuous gait over time, moving across a fixed background
    with a slowly panning camera) written as an .mp4 (cv2.VideoWriter 'mp4v'); returns per-frame
    AP-10K keypoints (F, 17, 2) and visible (F, 17) for the clip (plus in_frame, fps, size, gait,
    path).

    The animal moves sideways (to the image right) at the speed its gait implies (planted paws do
    not slide); the camera translates along with it by the fraction ``pan`` (0: fixed camera) and
    the backdrop, a picture 2.5x farther away than the animal, scrolls accordingly. One individual
    (proportions, colours, pattern) for the whole clip; fixed lights; mild sensor noise."""
    from anyact_runtime.render.writers import open_writer
    rng = np.random.default_rng(seed)
    w, h = int(size[0]), int(size[1])
    pan = float(np.clip(pan, 0.0, 1.0))
    gait = {"kangaroo": "hop", "bird": "walk"}.get(species, "walk" if species in ("cow", "horse") else "trot")
    cadence = {"kangaroo": 0.55, "bird": 0.5, "horse": 1.0, "cow": 1.2, "dog": 0.45, "cat": 0.4}.get(species, 0.6)
    frames = max(1, int(round(seconds * fps)))
    probe = animal_figure(np.random.default_rng(seed), species, gait=gait, phase=0.0, yaw=math.pi / 2)
    params, rgb, pattern = probe.params, probe.rgb, probe.pattern
    speed = probe.cycle_distance / cadence
    path_len = speed * seconds
    mesh = build_mesh(probe)
    v0 = np.concatenate([m[0] for m in mesh.values()]).astype(np.float64)
    lo, hi = v0.min(0), v0.max(0)
    ext = hi - lo
    fov = 45.0
    focal = (w / 2) / math.tan(math.radians(fov) / 2)
    travel = (1.0 - pan) * path_len                       # how far it moves across the frame
    dist = max((ext[0] * 1.3 + travel) * focal / (0.92 * w), ext[1] * 1.3 * focal / (0.75 * h),
               max(ext[0], ext[1]) * focal / (0.55 * w)) + 0.5 * ext[2]
    centre = np.array([0.0, lo[1] + 0.5 * ext[1], 0.0])
    elev = math.radians(8.0)
    eye_off = dist * np.array([0.0, math.sin(elev), math.cos(elev)])
    d_bg = 2.5 * dist
    scroll = focal * pan * path_len / d_bg                # backdrop shift over the clip, pixels
    wide = random_background(rng, w + int(math.ceil(scroll)) + 2, h, kinds=("horizon", "photo", "noise"))
    lights = [("dir", np.array([0.4, 1.0, 0.6]), (1.0, 0.98, 0.95), 3.2),
              ("dir", np.array([-0.5, 0.3, 0.4]), (0.9, 0.95, 1.0), 1.0)]
    renderer = SynthRenderer(w, h)
    writer, out_path = open_writer(path, fps, (w, h))
    kps = np.zeros((frames, 17, 2), np.float32)
    vis = np.zeros((frames, 17), bool)
    inf = np.zeros((frames, 17), bool)
    try:
        for f in range(frames):
            t = f / fps
            x = -0.5 * path_len + speed * t
            cam_x = pan * x
            look = centre + np.array([cam_x, 0.0, 0.0])
            cam = look_at_camera(look + eye_off, look, w, h, fov)
            cam.znear, cam.zfar = max(0.05, 0.3 * dist), dist * 3 + 20
            x0 = focal * pan * (x + 0.5 * path_len) / d_bg
            i0 = int(math.floor(x0))
            fr = x0 - i0
            bg = (wide[:, i0:i0 + w].astype(np.float32) * (1 - fr) + wide[:, i0 + 1:i0 + 1 + w] * fr)
            bg = np.clip(bg + 0.5, 0, 255).astype(np.uint8)
            frng = np.random.default_rng([seed, 7])    # the same individual details every frame
            fig = animal_figure(frng, species, gait=gait, phase=(t / cadence) % 1.0, yaw=math.pi / 2,
                                params=params, rgb=rgb)
            fig.pattern = pattern
            fig.transform[:3, 3] = np.array([x, 0.0, 0.0])
            smp = renderer.render_figure(fig, np.random.default_rng([seed, 1, f]), camera=cam, background=bg,
                                         degrade_image=False, occluders=False, lights=lights)
            img = smp.image.astype(np.int16) + np.random.default_rng([seed, 2, f]).integers(-2, 3, smp.image.shape)
            writer.write(cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR))
            kps[f], vis[f], inf[f] = smp.keypoints, smp.visible, smp.in_frame
    finally:
        writer.release()
        renderer.close()
    return {"path": str(out_path), "keypoints": kps, "visible": vis, "in_frame": inf, "fps": float(fps),
            "size": (w, h), "species": species, "gait": gait, "frames": frames}


_SIDE_COLOURS = {"l": (60, 220, 60), "r": (230, 60, 60), "c": (240, 220, 40)}


def draw_keypoints(img: np.ndarray, kps: np.ndarray, visible: np.ndarray, names, scale: int = 1,
                   in_frame: np.ndarray | None = None) -> np.ndarray:
    """Visible keypoints as dots (left green, right red, centre yellow); in-frame hidden ones as
    small grey crosses."""
    out = cv2.resize(img, (img.shape[1] * scale, img.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    for (x, y), v, n, f in zip(kps, visible, names, in_frame if in_frame is not None else visible):
        p = (int(round(x * scale)), int(round(y * scale)))
        if v:
            col = _SIDE_COLOURS.get(n[:1] if n[1:2] == "_" else "c", _SIDE_COLOURS["c"])
            cv2.circle(out, p, max(2, scale + 1), col, -1, cv2.LINE_AA)
            cv2.circle(out, p, max(2, scale + 1), (0, 0, 0), 1, cv2.LINE_AA)
        elif f:
            cv2.drawMarker(out, p, (160, 160, 160), cv2.MARKER_TILTED_CROSS, 3 * scale, 1)
    return out


def write_preview(path: Path, processed: Path | None = None, n: int = 32, seed: int = 0, size: int = DEFAULT_SIZE,
                  cols: int = 8, scale: int = 2) -> Path:
    """A contact sheet of ``n`` samples (half human, half animal, every species), keypoints drawn."""
    poses = None
    if processed is not None and (Path(processed) / "val.npz").exists():
        poses = PoseSource(Path(processed), "val")
    proc = _procedural_poses(64, seed) if poses is None else None
    tiles = []
    with SynthRenderer(size) as r:
        for i in range(n):
            rng = np.random.default_rng([seed, 99, i])
            if i % 2 == 0:
                j = poses.sample(rng) if poses is not None else proc[rng.integers(len(proc))]
                s, names = r.human_sample(j, rng), COCO17
            else:
                s, names = r.animal_sample(rng, SPECIES[(i // 2) % len(SPECIES)]), AP10K
            tiles.append(draw_keypoints(s.image, s.keypoints, s.visible, names, scale, s.in_frame))
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[k:k + cols], axis=1) for k in range(0, len(tiles), cols)]
    sheet = np.concatenate(rows, axis=0)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m anyact_training.synth.keypoints", description=__doc__.split("\n")[0])
    ap.add_argument("--processed", type=Path, default=Path("data/processed"))
    ap.add_argument("--out", type=Path, default=Path("data/vfe"))
    ap.add_argument("--train", type=int, default=None, help=f"images per head (default {DEFAULT_TRAIN})")
    ap.add_argument("--val", type=int, default=None, help=f"images per head (default {DEFAULT_VAL})")
    ap.add_argument("--size", type=int, default=DEFAULT_SIZE)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preview", type=Path, default=None,
                    help="write a contact sheet of 32 samples here; with neither --train nor --val given, "
                         "only the preview is written")
    a = ap.parse_args(argv)
    if a.preview is not None:
        p = write_preview(a.preview, a.processed, seed=a.seed, size=a.size)
        print(f"preview: {p}", flush=True)
        if a.train is None and a.val is None:
            return 0
    meta = build_dataset(a.out, a.processed, DEFAULT_TRAIN if a.train is None else a.train,
                         DEFAULT_VAL if a.val is None else a.val, a.seed, a.size,
                         progress=lambda s: print(s, file=sys.stderr, flush=True))
    print(json.dumps(meta, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
