"""Synthetic keypoint images: body parts (capsules, ellipsoids, spheres), figures and their meshes, colours
and surface patterns, and the small geometry helpers the rigs share."""
from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from anyact_runtime.motion.rotations import frame_from_z, unit_vector

__all__ = ["Part", "Figure"]

# material slots: one pyrender primitive (and material) per slot
SLOT_SKIN, SLOT_CLOTH, SLOT_HARD, SLOT_OCCLUDER = 0, 1, 2, 3


# ----------------------------------------------------------------------------------------------
# small geometry helpers (the rotation helpers are anyact_runtime.motion.rotations')
# ----------------------------------------------------------------------------------------------

X_AXIS, Y_AXIS = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])  # axes of the x / y turns


def yaw_pitch_dir(yaw: float, pitch: float) -> np.ndarray:
    """Unit vector: forward (+z) turned by ``yaw`` towards +x, raised by ``pitch``."""
    return np.array([math.sin(yaw) * math.cos(pitch), math.sin(pitch), math.cos(yaw) * math.cos(pitch)])


def two_bone(root: np.ndarray, target: np.ndarray, l1: float, l2: float, bend: np.ndarray):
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


def capsule_part(a, b, ra, rb=None, rgb=(0.7, 0.7, 0.7), slot=SLOT_SKIN, **kw) -> Part:
    return Part("capsule", np.asarray(a, float), np.asarray(b, float), float(ra),
                float(ra if rb is None else rb), rgb=np.asarray(rgb, float), slot=slot, **kw)


def ellipsoid_part(c, rot, axes, rgb=(0.7, 0.7, 0.7), slot=SLOT_SKIN, **kw) -> Part:
    return Part("ellipsoid", np.asarray(c, float), rot=np.asarray(rot, float),
                axes=np.asarray(axes, float), rgb=np.asarray(rgb, float), slot=slot, **kw)


def sphere_part(c, r, rgb=(0.7, 0.7, 0.7), slot=SLOT_SKIN, **kw) -> Part:
    return ellipsoid_part(c, np.eye(3), (r, r, r), rgb, slot, **kw)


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


def random_colour(rng: np.random.Generator, sat=(0.2, 1.0), val=(0.15, 0.95)) -> np.ndarray:
    return _hsv(rng.random(), rng.uniform(*sat), rng.uniform(*val))


def jitter_colour(rng: np.random.Generator, c, amount: float = 0.06) -> np.ndarray:
    return np.clip(np.asarray(c, float) * rng.uniform(0.85, 1.15) + rng.normal(0, amount, 3), 0.02, 0.98)


SKIN_TONES = np.array([[0.98, 0.84, 0.72], [0.94, 0.75, 0.6], [0.85, 0.64, 0.48], [0.72, 0.5, 0.35],
                        [0.55, 0.37, 0.25], [0.38, 0.25, 0.17], [0.95, 0.8, 0.65]])
HAIR = np.array([[0.06, 0.05, 0.05], [0.25, 0.15, 0.08], [0.45, 0.3, 0.15], [0.8, 0.65, 0.35],
                  [0.6, 0.6, 0.6], [0.55, 0.22, 0.1], [0.12, 0.1, 0.09]])


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def make_pattern(rng: np.random.Generator, kinds: tuple[str, ...], scale: float, bbox: np.ndarray,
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
            col = random_colour(rng)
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
                m = 1.0 - smoothstep((d - 0.7 * rad) / (0.3 * rad + 1e-6))
            elif kind == "stripes":
                axis = unit_vector(np.array([r.normal(0, 0.3), r.normal(0, 0.3), 1.0]))
                wl = scale * r.uniform(0.06, 0.14)
                wob = 0.8 * np.sin(pts @ (r.normal(size=3) * 6.0 / scale))
                m = smoothstep((np.sin(2 * np.pi * (pts @ axis) / wl + wob) - 0.2) * 2.5)
            elif kind == "belly":
                m = smoothstep((-nrm[:, 1] - 0.1) * 2.0)
                if tag in ("leg", "tail"):
                    m = m * 0.3
            elif kind == "back":
                m = smoothstep((nrm[:, 1] - 0.2) * 2.0) * (tag not in ("leg",))
            elif kind == "socks":
                h = r.uniform(0.15, 0.35) * scale
                m = (tag == "leg") * smoothstep((h - pts[:, 1]) / (0.05 * scale))
            else:
                continue
            m = np.asarray(m, float)[:, None]
            out = out * (1 - m) + col[None] * m
        return out

    return pattern
