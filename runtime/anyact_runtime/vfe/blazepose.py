"""The pretrained human path: BlazePose's landmark model (MediaPipe, Apache-2.0), on onnxruntime.

``models/vfe/blazepose.onnx`` is MediaPipe's ``pose_landmark_lite.tflite`` from npm
``@mediapipe/pose``, converted by ``make blazepose`` (``export/anyact_export/blazepose.py``;
source, version, licence, conversion command and I/O in ``models/vfe/blazepose.json``). It is a
*landmark* model, not a detector: it needs a crop with one person roughly centred.

Graph interface: ``input_1`` float32 ``(1, 256, 256, 3)``, RGB in [0, 1] (NHWC) ->
``Identity`` ``(1, 195)``: 39 landmarks x (x, y, z, visibility, presence) in crop pixels, the
last two as logits (33 body landmarks, then MediaPipe's auxiliary points: 33 = the body's centre,
34 = a point on the circle that holds the body, which give the next frame's crop);
``Identity_1`` ``(1, 1)``: the pose presence score (the crop holds a person), in [0, 1].
The other outputs (a segmentation mask, a heatmap, world landmarks) are not used.

Crop (:meth:`BlazePoseHead.detect`): a square, rotated so that the body stands upright in it
(MediaPipe's tracking rule: centre at auxiliary point 33, side ``2 * |p34 - p33| * 1.25``,
rotation that puts p34 straight above p33), taken from the previous frame's landmarks. The
first crop comes from the caller's ``box`` (e.g. :func:`box_from_points` of clicked keypoints),
else from the synthetic human head (:class:`~anyact_runtime.vfe.heads.KeypointHead`) when it is
given as ``first_box``, else the whole frame. A presence score under ``PRESENCE_MIN`` drops
the track: the next frame starts again from the first-box rule.

Output: the 33 landmarks mapped to COCO-17 order (:data:`TO_COCO17`), so that
:func:`~anyact_runtime.cue.keypoint_sets.to_cue` (``kind="human"``) makes the 10 cue joints; each
keypoint's confidence is ``sigmoid(visibility) * presence score``.
"""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from ..cards import BlazePoseCard
from ..resources import models_dir
from ..sessions import session
from .heads import HeadError

INPUT = 256
ROI_SCALE = 1.25
PRESENCE_MIN = 0.5
# BlazePose's 33 landmarks -> COCO-17 order (nose, eyes, ears, shoulders, elbows, wrists, hips, knees, ankles)
TO_COCO17 = (0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28)
# cue joint -> BlazePose landmark indices used to place a first crop from clicked points
_CUE_TO_LANDMARKS = {"root": (23, 24), "head": (0,), "l_elbow": (13,), "l_wrist": (15,), "r_elbow": (14,),
                     "r_wrist": (16,), "l_knee": (25,), "l_ankle": (27,), "r_knee": (26,), "r_ankle": (28,)}


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-np.clip(x, -60, 60)))


def roi_from_alignment(center, scale_point) -> tuple[float, float, float, float]:
    """MediaPipe's rule: (centre, point on the body's circle) -> (cx, cy, side, angle_rad)."""
    c, s = np.asarray(center, float), np.asarray(scale_point, float)
    d = s - c
    side = 2.0 * float(np.hypot(*d)) * ROI_SCALE
    # rotation that brings the vector c->s to "up" (image -y): angle of d measured from up
    angle = math.atan2(d[0], -d[1])
    return float(c[0]), float(c[1]), max(side, 16.0), angle


def box_from_points(points, size=None) -> tuple[float, float, float, float] | None:
    """A first crop from some cue joints in pixels (``{name: [x, y]}``, e.g. clicked keypoints):
    centred on the root (else the points' centre), upright along root -> head when both are
    given, large enough to hold every point with a margin. None if fewer than 2 points."""
    pts = {k: np.asarray(v, float) for k, v in dict(points).items() if v is not None}
    if len(pts) < 2:
        return None
    arr = np.stack(list(pts.values()))
    c = pts.get("root", (arr.min(0) + arr.max(0)) / 2)
    angle = 0.0
    if "root" in pts and "head" in pts:
        d = pts["head"] - pts["root"]
        angle = math.atan2(d[0], -d[1])
    reach = float(np.max(np.hypot(*(arr - c).T)))
    if set(pts) <= {"root", "head"}:  # only the trunk: the legs reach about as far below
        reach *= 1.2
    side = max(2.0 * reach * ROI_SCALE * 1.1, 32.0)
    return float(c[0]), float(c[1]), side, angle


def _crop_matrices(box):
    """(cx, cy, side, angle) -> (forward 2x3 image->crop for warpAffine, back 2x3 crop->image),
    continuous pixel coordinates on both sides."""
    cx, cy, side, angle = box
    s = side / INPUT
    ca, sa = math.cos(angle), math.sin(angle)
    # crop point (u, v) -> image: centre + R(angle) @ ((u, v) - INPUT/2) * s
    r = np.array([[ca, -sa], [sa, ca]]) * s
    back = np.concatenate([r, (np.array([cx, cy]) - r @ np.array([INPUT / 2, INPUT / 2]))[:, None]], 1)
    fwd = cv2.invertAffineTransform(back)
    m = fwd.copy()  # cv2 maps pixel centres: continuous p sits at p - 0.5 in index space
    m[:, 2] += 0.5 * (fwd[:, 0] + fwd[:, 1]) - 0.5
    return m, back


class BlazePoseHead:
    """BlazePose landmarks behind the :class:`~anyact_runtime.vfe.heads.KeypointHead` interface
    (``kind = "human"``, COCO-17 output), so the router and ``detect_clip`` use it as the human head.

    ``first_box``: an object with ``detect(frame, threshold)`` (the synthetic human head) that
    places the first crop when no previous landmarks or box exist; None: the whole frame."""

    kind = "human"

    def __init__(self, model_dir: str | Path | None = None, first_box=None):
        d = Path(model_dir) if model_dir else models_dir() / "vfe"
        graph, card = d / "blazepose.onnx", d / "blazepose.json"
        if not graph.is_file() or not card.is_file():
            raise HeadError(f"the BlazePose graph is missing: {graph} and {card} (run `make blazepose`)")
        self.card = BlazePoseCard.load(card)
        self.sess = session(graph)
        self.first_box = first_box
        self.names = self.card.coco17_names
        self.last_presence = 0.0

    @staticmethod
    def available(model_dir: str | Path | None = None) -> bool:
        d = Path(model_dir) if model_dir else models_dir() / "vfe"
        return (d / "blazepose.onnx").is_file() and (d / "blazepose.json").is_file()

    def landmarks(self, rgb: np.ndarray, box) -> tuple[np.ndarray, np.ndarray, float]:
        """One crop -> (39, 2) landmarks in image pixels, (39,) sigmoid(visibility), presence."""
        m, back = _crop_matrices(box)
        crop = cv2.warpAffine(rgb, m, (INPUT, INPUT), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=(0, 0, 0))
        x = (crop.astype(np.float32) / np.float32(255.0))[None]
        out = self.sess.run(["Identity", "Identity_1"], {"input_1": x})
        lm = out[0].reshape(39, 5).astype(np.float64)
        presence = float(np.ravel(out[1])[0])
        pts = lm[:, :2] @ back[:, :2].T + back[:, 2]
        return pts, _sigmoid(lm[:, 3]), presence

    def _first(self, frame_bgr, threshold, w, h):
        if self.first_box is not None:
            p, c, _ = self.first_box.detect(frame_bgr, threshold)
            ok = c >= threshold
            if ok.sum() >= 3:
                from ..cue.keypoint_sets import to_cue
                from ..motion.skeleton import CUE_JOINT_NAMES
                jp, jc = to_cue(p[None], c[None], "human", threshold)
                pts = {n: jp[0, j] for j, n in enumerate(CUE_JOINT_NAMES) if jc[0, j] >= threshold}
                box = box_from_points(pts)
                if box is not None:
                    return box
        return w / 2, h / 2, float(max(w, h)), 0.0

    def detect(self, frame_bgr: np.ndarray, threshold: float = 0.3, box=None):
        """One BGR frame -> (17, 2) COCO-17 keypoints in pixels, (17,) confidences, and the next
        frame's crop (None when no person is present). ``box``: the previous frame's crop
        ``(cx, cy, side, angle)`` (from this method or :func:`box_from_points`)."""
        rgb = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB)
        h, w = rgb.shape[:2]
        tried_first = box is None
        if box is None:
            box = self._first(frame_bgr, threshold, w, h)
        pts, vis, presence = self.landmarks(rgb, box)
        if presence < PRESENCE_MIN and not tried_first:  # the track was lost: start again
            pts, vis, presence = self.landmarks(rgb, self._first(frame_bgr, threshold, w, h))
        self.last_presence = presence
        conf = vis * presence
        nxt = None
        if presence >= PRESENCE_MIN:
            nxt = roi_from_alignment(pts[33], pts[34])
            # refine once on a fresh crop when the first box was a guess (far from the body's own ROI)
            if tried_first:
                pts2, vis2, pr2 = self.landmarks(rgb, nxt)
                if pr2 >= PRESENCE_MIN:
                    pts, conf, presence = pts2, vis2 * pr2, pr2
                    self.last_presence = pr2
                    nxt = roi_from_alignment(pts[33], pts[34])
        idx = list(TO_COCO17)
        return pts[idx], conf[idx], nxt


def make_head(kind: str, model_dir: str | Path | None = None):
    """The head the router uses for ``kind``: for "human", BlazePose when its graph ships (its
    first crop placed by the synthetic human head), else the synthetic human head; for
    "animal", the animal head. On real footage BlazePose measures far better than the
    synthetic human head (``results/vfe_real.md``), so the synthetic one only places crops."""
    from .heads import KeypointHead
    if kind == "human" and BlazePoseHead.available(model_dir):
        return BlazePoseHead(model_dir, first_box=KeypointHead("human", model_dir))
    return KeypointHead(kind, model_dir)
