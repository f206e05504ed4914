"""Path B of the video feature extractor: the learned keypoint heads, run with onnxruntime.

Two heads ship in ``models/vfe/``: ``human.onnx`` (COCO-17) and ``animal.onnx`` (AP-10K), each
with a JSON card beside it (input size, keypoint names, training command and validation PCK).

Graph interface: ``image`` float32 ``(B, 3, S, S)``, RGB in [0, 1] -> ``heatmaps`` float32
``(B, 17, S/4, S/4)`` in [0, 1] (a sigmoid); the peak of keypoint k's map is its position and
its height the keypoint's confidence (trained towards 0 where the keypoint is outside the
image; a keypoint hidden by the body is still located, as COCO labels occluded joints).

Detection on a frame is a search, then a refinement. The search runs the head on the whole frame
letterboxed to S x S and on square tiles as high as the frame along its long side (in a 16:9
frame a character is 1.8 times as large in a tile as in the letterboxed frame); each candidate's confident
keypoints place a square crop, which is run again at full head resolution, and the candidate
whose refined keypoints are the most confident (mean over all K) wins. A crop is the keypoints'
extent times the card's ``crop_margin``, measured on the head's own training renders
(:mod:`anyact_training.synth.framing`), so the head sees the character framed as it was trained.
Over a clip the crop box follows the character from frame to frame; the search runs again when
the crop loses it (fewer than 3 confident keypoints) and every ``RESEARCH_SECONDS``, where the
search's answer replaces the followed crop's if it is more confident (a crop that locked onto
something else, or a character that left and came back elsewhere). Each crop runs twice, as it
is and mirrored, and the mirrored pass's heatmaps, mirrored back with left and right swapped,
are averaged with the first's (the flip test, :data:`FLIP_TEST`: the animal head's default). Peaks are refined to
sub-pixel with a quadratic fit of the 3 x 3 neighbourhood. Over a clip, positions are smoothed
by a One-Euro filter and confidence becomes the mask (``threshold``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..cards import HeadCard
from ..cue.keypoint_sets import KEYPOINT_SETS, flip_permutation, to_cue
from ..errors import AnyActError
from ..resources import models_dir
from ..sessions import session

HEAD_KINDS = ("human", "animal")
THRESHOLD = 0.3
RESEARCH_SECONDS = 0.5  # over a clip, the search runs again this often (twice a second)
# Per head kind: are each crop's heatmaps averaged with those of its mirror image (flipped back,
# left and right swapped)? Twice the head's time. On for the animal head, where it was measured
# (README, session 14: `python -m anyact_export.eval_head_boxcrop --whole-clip --flip-test both
# --synthetic data/vfe_animal256`); off for the synthetic human head, which only places BlazePose's
# first crop and was not measured with it.
FLIP_TEST = {"animal": True, "human": False}


class HeadError(AnyActError):
    """A keypoint head that is missing or malformed."""


def letterbox(img: np.ndarray, box: tuple[float, float, float], size: int) -> tuple[np.ndarray, np.ndarray]:
    """Crop the square ``box = (cx, cy, side)`` (pixels; may leave the image: padded grey) from
    an RGB image and resize it to ``size``. Returns the crop and the affine (2, 3) map from crop
    pixels back to image pixels (continuous coordinates)."""
    cx, cy, side = box
    s = side / size
    # image = s * crop + (cx - side / 2, cy - side / 2)
    back = np.array([[s, 0.0, cx - side / 2], [0.0, s, cy - side / 2]])
    fwd = np.array([[1 / s, 0.0, -(cx - side / 2) / s], [0.0, 1 / s, -(cy - side / 2) / s]])
    # cv2 maps pixel centres: a continuous point p sits at p - 0.5 in its index space
    m = fwd.copy()
    m[:, 2] += 0.5 * (fwd[:, 0] + fwd[:, 1]) - 0.5
    crop = cv2.warpAffine(img, m, (size, size), flags=cv2.INTER_AREA if s > 1 else cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(127, 127, 127))
    return crop, back


def decode_heatmaps(hm: np.ndarray, stride: float) -> tuple[np.ndarray, np.ndarray]:
    """(K, h, w) heatmaps -> (K, 2) positions in input pixels (continuous) and (K,) peaks."""
    k, h, w = hm.shape
    flat = hm.reshape(k, -1).argmax(1)
    ys, xs = np.divmod(flat, w)
    conf = hm[np.arange(k), ys, xs].astype(np.float64)
    dx = np.zeros(k)
    dy = np.zeros(k)
    for i in range(k):
        y, x = ys[i], xs[i]
        if 0 < x < w - 1:
            lo, c, hi = hm[i, y, x - 1], hm[i, y, x], hm[i, y, x + 1]
            den = lo - 2 * c + hi
            dx[i] = np.clip(0.5 * (lo - hi) / den, -0.5, 0.5) if den < 0 else 0.0
        if 0 < y < h - 1:
            u, c, d = hm[i, y - 1, x], hm[i, y, x], hm[i, y + 1, x]
            den = u - 2 * c + d
            dy[i] = np.clip(0.5 * (u - d) / den, -0.5, 0.5) if den < 0 else 0.0
    pts = np.stack([(xs + 0.5 + dx) * stride, (ys + 0.5 + dy) * stride], axis=1)
    return pts, conf


class KeypointHead:
    """One shipped head (``kind`` = "human" or "animal") on onnxruntime. ``flip_test``: each
    crop's heatmaps are the mean of the crop's and its mirror image's (None: :data:`FLIP_TEST`)."""

    def __init__(self, kind: str, model_dir: str | Path | None = None, flip_test: bool | None = None):
        if kind not in HEAD_KINDS:
            raise HeadError(f"unknown keypoint head {kind!r}; expected one of {HEAD_KINDS}")
        d = Path(model_dir) if model_dir else models_dir() / "vfe"
        graph, card = d / f"{kind}.onnx", d / f"{kind}.json"
        if not graph.is_file() or not card.is_file():
            raise HeadError(f"the {kind} keypoint head is missing: {graph} and {card} (run `make export-vfe`)")
        self.kind = kind
        self.card = HeadCard.load(card)
        self.size = self.card.input_size
        self.stride = self.card.stride
        self.names = self.card.keypoints
        self.crop_margin = self.card.crop_margin
        if self.names != KEYPOINT_SETS[kind]:
            raise HeadError(f"{card}: keypoint names do not match the {kind} set {KEYPOINT_SETS[kind]}")
        self.sess = session(graph)
        self.flip_test = FLIP_TEST[kind] if flip_test is None else bool(flip_test)
        self.mirror = flip_permutation(kind)

    def heatmaps(self, crops: np.ndarray) -> np.ndarray:
        """(B, S, S, 3) uint8 RGB crops -> (B, K, S/4, S/4) heatmaps: the graph's output as it is."""
        x = np.ascontiguousarray(crops.transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255.0)
        return self.sess.run(None, {"image": x})[0]

    def crop_heatmaps(self, crop: np.ndarray) -> np.ndarray:
        """One (S, S, 3) uint8 RGB crop -> (K, S/4, S/4) heatmaps as the runtime decodes them: with
        ``flip_test``, the mean of the crop's and of its mirror image's, the latter mirrored back
        with left and right keypoints swapped (a map cell i of a mirrored crop is cell w - 1 - i)."""
        hm = self.heatmaps(crop[None])[0]
        if not self.flip_test:
            return hm
        mirrored = self.heatmaps(np.ascontiguousarray(crop[None, :, ::-1]))[0]
        return 0.5 * (hm + mirrored[self.mirror, :, ::-1])

    def _pass(self, rgb: np.ndarray, box) -> tuple[np.ndarray, np.ndarray]:
        crop, back = letterbox(rgb, box, self.size)
        pts, conf = decode_heatmaps(self.crop_heatmaps(crop), self.stride)
        return pts @ back[:, :2].T + back[:, 2], conf

    def detect_in(self, frame_bgr: np.ndarray, box: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """One pass on the square crop ``box = (cx, cy, side)`` of a BGR frame, placed by the caller
        (e.g. by a track, :mod:`.anchor`) -> (K, 2) keypoints in frame pixels and (K,) confidences."""
        return self._pass(cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB), box)

    def detect(self, frame_bgr: np.ndarray, threshold: float = THRESHOLD,
               box: tuple[float, float, float] | None = None,
               search: bool = False) -> tuple[np.ndarray, np.ndarray, tuple | None]:
        """One BGR frame -> (K, 2) keypoints in frame pixels, (K,) confidences, and the crop
        box for the next frame (None if fewer than 3 keypoints are confident). With ``box`` (the
        previous frame's) the crop is run and the search skipped, unless that crop finds too
        little or ``search`` asks for it (then the more confident of the two answers is kept)."""
        rgb = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB)
        h, w = rgb.shape[:2]
        followed = None
        if box is not None:
            pts, conf = self._pass(rgb, box)
            nxt = self.crop_box(pts, conf, threshold, w, h)
            if nxt is not None:
                followed = (pts, conf, nxt)
                if not search:
                    return followed
        found = self._search(rgb, threshold)
        if followed is not None and followed[1].mean() >= found[1].mean():
            return followed
        return found

    def _search(self, rgb: np.ndarray, threshold: float):
        """The whole frame and the tiles of :func:`search_boxes`, each refined on the crop its
        keypoints place; the most confident answer (mean keypoint confidence)."""
        h, w = rgb.shape[:2]
        best = None
        for cand in search_boxes(w, h):
            pts, conf = self._pass(rgb, cand)
            first = self.crop_box(pts, conf, threshold, w, h)
            answer = (pts, conf, first)
            if first is not None:
                pts2, conf2 = self._pass(rgb, first)
                nxt = self.crop_box(pts2, conf2, threshold, w, h)
                if nxt is not None:  # else the crop lost it: keep the coarse answer
                    answer = (pts2, conf2, nxt)
            if best is None or answer[1].mean() > best[1].mean():
                best = answer
        return best

    def crop_box(self, pts, conf, threshold, w, h):
        """The square crop ``(cx, cy, side)`` around the keypoints at least ``threshold``
        confident: their box's longer side times ``crop_margin`` (at least 0.15 of the frame's
        longer side and 16 px); None with fewer than 3 such keypoints."""
        ok = conf >= threshold
        if ok.sum() < 3:
            return None
        lo, hi = pts[ok].min(0), pts[ok].max(0)
        side = max(float((hi - lo).max()) * self.crop_margin, 0.15 * max(w, h), 16.0)
        c = (lo + hi) / 2
        return float(c[0]), float(c[1]), side


def search_boxes(w: int, h: int) -> list[tuple[float, float, float]]:
    """The squares a search runs the head on, for a ``w`` x ``h`` frame: the whole frame
    (letterboxed), then, on a frame at least 1.25 times as long as it is high, tiles as high as
    the frame, overlapping by at least half a tile, from one end of the long side to the other."""
    boxes = [(w / 2, h / 2, float(max(w, h)))]
    side, long = float(min(w, h)), float(max(w, h))
    if long >= 1.25 * side:
        n = int(math.ceil(2 * long / side)) - 1
        for c in np.linspace(side / 2, long - side / 2, n):
            boxes.append((float(c), h / 2, side) if w >= h else (w / 2, float(c), side))
    return boxes


@dataclass
class OneEuro:
    """The One-Euro filter (Casiez et al. 2012) over a (F, ...) series at ``fps``; masked
    samples are skipped and restart the filter after a gap."""

    min_cutoff: float = 1.5
    beta: float = 0.05
    d_cutoff: float = 1.0

    @staticmethod
    def _alpha(cutoff: float, dt: float) -> float:
        tau = 1.0 / (2 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / dt)

    def __call__(self, x: np.ndarray, valid: np.ndarray, fps: float) -> np.ndarray:
        """x (F, J, 2), valid (F, J) -> smoothed copy (invalid samples untouched)."""
        out = np.array(x, dtype=np.float64)
        dt = 1.0 / fps
        for j in range(x.shape[1]):
            prev = dprev = None
            for f in range(x.shape[0]):
                if not valid[f, j]:
                    prev = dprev = None
                    continue
                v = out[f, j]
                if prev is None:
                    prev, dprev = v.copy(), np.zeros_like(v)
                    continue
                d = (v - prev) / dt
                a_d = self._alpha(self.d_cutoff, dt)
                dprev = a_d * d + (1 - a_d) * dprev
                cutoff = self.min_cutoff + self.beta * float(np.linalg.norm(dprev))
                a = self._alpha(cutoff, dt)
                prev = a * v + (1 - a) * prev
                out[f, j] = prev
        return out


def detect_clip(head: KeypointHead, frames, fps: float, threshold: float = THRESHOLD,
                smoother: OneEuro | None = OneEuro(), progress=None,
                research_seconds: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run a head on an iterable of BGR frames -> cue joints (F, 10, 2), mask (F, 10) and the
    per-frame mean keypoint confidence (F,). With ``research_seconds`` (a :class:`KeypointHead`'s
    ``detect(..., search=True)``; e.g. :data:`RESEARCH_SECONDS`) the search also runs that often
    while a crop is followed."""
    every = max(1, round(research_seconds * fps)) if research_seconds else 0
    pts_all, conf_all = [], []
    box = None
    for i, frame in enumerate(frames):
        if every and i % every == 0 and box is not None:
            p, c, box = head.detect(frame, threshold, box, search=True)
        else:
            p, c, box = head.detect(frame, threshold, box)
        pts_all.append(p)
        conf_all.append(c)
        if progress is not None:
            progress(1)
    if not pts_all:
        raise HeadError("no frames to run the keypoint head on")
    pts, conf = np.stack(pts_all), np.stack(conf_all)
    joints, jconf = to_cue(pts, conf, head.kind, threshold)
    mask = jconf >= threshold
    if smoother is not None:
        joints = smoother(joints, mask, fps)
    joints = np.where(mask[..., None], joints, 0.0)
    return joints.astype(np.float32), mask, conf.mean(1)
