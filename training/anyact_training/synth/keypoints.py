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
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from anyact_runtime.cue.keypoint_sets import AP10K, COCO17
from anyact_runtime.motion.skeleton import JOINT_INDEX, JOINT_NAMES

from .animal_parts import SPECIES
from .animals import animal_figure
from .backgrounds import photo_backgrounds_available, random_background
from .camera import look_at_camera
from .figures import build_mesh
from .renderer import DEFAULT_SIZE, SynthRenderer

__all__ = ["build_dataset", "render_animal_clip", "write_preview", "main"]


_J = JOINT_INDEX
# Build size of the CLI (per head: human and animal each); chosen for <~6 min on one core.
DEFAULT_TRAIN = 6000
DEFAULT_VAL = 600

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
    masks = np.zeros((n, s, (s + 7) // 8), np.uint8) if kind == "human" else None  # figure pixels, bit-packed
    kind_id = 0 if kind == "human" else 1
    for i in range(n):
        rng = np.random.default_rng([seed, kind_id, split_id, i])
        if kind == "human":
            smp = renderer.human_sample(poses.sample(rng), rng)
        else:
            smp = renderer.animal_sample(rng)
            species.append(smp.figure.species)
        images[i], kps[i], vis[i], inf[i] = smp.image, smp.keypoints, smp.visible, smp.in_frame
        if masks is not None:
            masks[i] = np.packbits(smp.mask, axis=-1)
        counter[0] += 1
        if progress and counter[0] % 500 == 0:
            progress(f"{counter[0]} images, {time.time() - counter[1]:.0f} s")
    out = dict(images=images, keypoints=kps, visible=vis, in_frame=inf,
               species=np.array(species if species else ["human"] * n))
    if masks is not None:  # the human figures' pixels: cut-outs for the animal head's bystanders (synth/bystanders.py)
        out["masks"] = masks
    return out


def build_dataset(out: Path, processed: Path, n_train: int, n_val: int, seed: int = 0, size: int = DEFAULT_SIZE,
                  progress: Callable[[str], None] | None = None, kinds: tuple[str, ...] = ("human", "animal")) -> dict:
    """Writes out/human_{train,val}.npz and out/animal_{train,val}.npz with arrays images
    (N, S, S, 3) uint8, keypoints (N, 17, 2) float32, visible (N, 17) bool (plus in_frame
    (N, 17) bool and species (N,) str; the human sets also masks (N, S, ceil(S / 8)) uint8, the
    figure pixels bit-packed along x), and out/meta.json (counts, seconds, ms per image, species
    histogram, visibility rates). ``n_train``/``n_val`` are per head. Human train images come from
    the 'train' split takes, val from the 'val' split. Deterministic for a seed (every sample has
    its own generator seeded by (seed, head, split, index)). ``kinds`` restricts the build to
    some heads (then the meta file is meta_{kind}.json, so two builds can share a folder)."""
    out, processed = Path(out), Path(processed)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    counter = [0, t0]
    meta = {"size": size, "seed": seed, "n_train": n_train, "n_val": n_val, "keypoints": {
        "human": list(COCO17), "animal": list(AP10K)}, "photo_backgrounds": photo_backgrounds_available(),
        "files": {}, "species": {}, "visible_rate": {}}
    renderer = SynthRenderer(size)
    try:
        for kind in kinds:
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
    total = len(kinds) * (n_train + n_val)
    meta["images"] = total
    meta["ms_per_image"] = round(1000 * meta["seconds"] / max(total, 1), 2)
    name = "meta.json" if tuple(kinds) == ("human", "animal") else f"meta_{'_'.join(kinds)}.json"
    (out / name).write_text(json.dumps(meta, indent=2))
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
    ap.add_argument("--kinds", nargs="+", choices=["human", "animal"], default=["human", "animal"],
                    help="render only these heads' sets")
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
                         progress=lambda s: print(s, file=sys.stderr, flush=True), kinds=tuple(a.kinds))
    print(json.dumps(meta, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
