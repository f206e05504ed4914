"""The shipped BlazePose graph (models/vfe/blazepose.onnx, issue 11 §4): it loads through the
runtime's one session factory, has the documented interface and card, and finds the joints of a
person in one of our own synthetic renders. (Parity against the TFLite original is checked at
export time, `make blazepose`, and recorded in the card: it needs ai-edge-litert.)"""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.resources import models_dir
from anyact_runtime.sessions import session
from anyact_runtime.vfe.blazepose import TO_COCO17, BlazePoseHead, box_from_points, make_head, roi_from_alignment
from anyact_runtime.vfe.heads import KeypointHead, detect_clip

VFE = models_dir() / "vfe"


def test_graph_interface():
    s = session(VFE / "blazepose.onnx")
    (inp,) = s.get_inputs()
    assert inp.name == "input_1" and list(inp.shape) == [1, 256, 256, 3]
    outs = {o.name: list(o.shape) for o in s.get_outputs()}
    assert outs["Identity"] == [1, 195] and outs["Identity_1"] == [1, 1]


def test_card():
    card = json.loads((VFE / "blazepose.json").read_text())
    assert card["source"]["npm_package"] == "@mediapipe/pose" and card["source"]["version"]
    assert card["licence"].startswith("Apache-2.0")
    assert "tf2onnx" in card["conversion"]["converter"] and "make blazepose" in card["conversion"]["command"]
    assert card["input"]["shape"] == [1, 256, 256, 3]
    assert card["landmarks_to_coco17"] == list(TO_COCO17)
    assert card["sha256"] == hashlib.sha256((VFE / "blazepose.onnx").read_bytes()).hexdigest()
    assert card["parity_vs_tflite"]["shipped_graph"]["max_landmark_diff_px"] < 0.5
    # the wheel carries models/: BlazePose must stay small (tests/test_wheel.py checks the whole)
    assert (VFE / "blazepose.onnx").stat().st_size < 6e6


def test_roi_geometry():
    cx, cy, side, angle = roi_from_alignment((100, 200), (100, 100))  # scale point straight above
    assert (cx, cy) == (100, 200) and side == pytest.approx(250) and angle == pytest.approx(0)
    _, _, _, angle = roi_from_alignment((100, 200), (200, 200))  # body lying towards +x
    assert angle == pytest.approx(np.pi / 2)
    box = box_from_points({"root": [50, 60], "head": [50, 10], "l_ankle": [60, 110]})
    assert box[:2] == (50.0, 60.0) and box[3] == pytest.approx(0) and box[2] > 2 * 50
    assert box_from_points({"root": [1, 2]}) is None


def test_blank_frame_finds_nobody():
    p, c, nxt = BlazePoseHead().detect(np.full((240, 320, 3), 127, np.uint8))
    assert p.shape == (17, 2) and c.shape == (17,)
    assert nxt is None and c.max() < 0.3


def test_router_uses_blazepose_for_humans():
    assert isinstance(make_head("human"), BlazePoseHead)
    assert isinstance(make_head("animal"), KeypointHead)


def test_finds_the_joints_of_a_synthetic_person(tmp_path):
    from anyact_runtime.testing.synthetic import procedural_figure, render_clip
    from anyact_runtime.vfe.video import iter_frames
    clip = render_clip(procedural_figure(30), tmp_path / "person.mp4")
    head = BlazePoseHead()
    first = box_from_points({n: clip.joints[0, j] for j, n in enumerate(CUE_JOINT_NAMES) if clip.visible[0, j]})

    class Seeded:  # the first crop from "clicked" keypoints, then from the landmarks
        kind = head.kind
        started = False

        def detect(self, frame, threshold, box):
            if not self.started:
                self.started, box = True, first
            return head.detect(frame, threshold, box)

    joints, mask, _ = detect_clip(Seeded(), (f for _, f in iter_frames(clip.path, max_seconds=None)), clip.fps)
    gt, vis = clip.joints, clip.visible
    diag = np.hypot(*(np.nanmax(gt, 1) - np.nanmin(gt, 1)).T)
    hit = (np.hypot(*(joints - gt).transpose(2, 0, 1)) <= 0.1 * diag[:, None]) & mask & vis
    assert hit.sum() / vis.sum() >= 0.7  # 0.84 measured; the capsule figure is not a real person
    assert hit[:, 0].mean() >= 0.9  # the root


def test_extract_cue_runs_blazepose_as_the_human_head(tmp_path):
    """The router's human head is BlazePose (its own landmark tracking, no crop search): a forced
    human path over a rendered person gives a cue from it, rooted in most frames."""
    from anyact_runtime.testing.synthetic import procedural_figure, render_clip
    from anyact_runtime.vfe.router import extract_cue
    clip = render_clip(procedural_figure(30), tmp_path / "person.mp4")
    cue, info = extract_cue(clip.path, path="human", allow_sparse=True)
    assert info["path"] == "human" and cue.num_frames == 30
    assert cue.mask[:, 0].mean() >= 0.7  # 0.8 measured (the first crop from the synthetic human head)
