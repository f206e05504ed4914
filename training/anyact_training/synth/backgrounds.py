"""Synthetic keypoint images: random backgrounds (procedural or photos), degradations and compositing."""
from __future__ import annotations

import functools
import importlib.util
import math
from pathlib import Path

import cv2
import numpy as np

from .figures import random_colour

__all__ = ["random_background", "degrade"]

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
    cols = np.stack([random_colour(rng, sat=(0.0, 0.8), val=(0.1, 0.95)) for _ in range(k)])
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
        c1, c2 = random_colour(rng), random_colour(rng)
        if kind == "checker":
            m = ((np.floor(xx / cell) + np.floor(yy / cell)) % 2).astype(np.float32)
        else:
            m = ((np.floor(xx / cell)) % 2).astype(np.float32)
        img = c1[None, None] * (1 - m[..., None]) + c2[None, None] * m[..., None]
    elif kind == "polygons":
        img = np.ones((h, w, 3), np.float32) * random_colour(rng)[None, None]
        for _ in range(int(rng.integers(5, 30))):
            col = tuple(float(c) for c in random_colour(rng))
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


def composite(rgb: np.ndarray, mask: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """Figure over background with a one-pixel soft edge (OSMesa has no multisampling)."""
    comp = np.where(mask[..., None], rgb, bg)
    m8 = mask.astype(np.uint8)
    ker = np.ones((3, 3), np.uint8)
    edge = (cv2.dilate(m8, ker) - cv2.erode(m8, ker)).astype(bool)
    if edge.any():
        soft = cv2.GaussianBlur(comp, (3, 3), 0.7)
        comp[edge] = soft[edge]
    return comp
