"""`anyact cue`: video + keypoints -> tracked cue file (+ overlay), and its errors."""
from __future__ import annotations

import json

import cv2
import numpy as np

from anyact_runtime.cli import main
from anyact_runtime.cue.cue import Cue
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.testing.synthetic import procedural_figure, render_clip
from anyact_runtime.vfe.video import probe


def test_cue_from_synthetic_clip(tmp_path, capsys):
    cv2.setNumThreads(1)
    clip = render_clip(procedural_figure(45, 30.0, sway_m=0.1), tmp_path / "fig.mp4", fps=30.0, size=(428, 240))
    kp = {"frame": 0, "points": {n: [float(x), float(y)] for n, (x, y), ok in
                                 zip(CUE_JOINT_NAMES, clip.joints[0], clip.visible[0]) if ok}}
    (tmp_path / "kp.json").write_text(json.dumps(kp))
    out = tmp_path / "cue.npz"
    assert main(["cue", "--video", str(clip.path), "--keypoints", str(tmp_path / "kp.json"), "-o", str(out),
                 "--overlay", str(tmp_path / "overlay.mp4"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    cue = Cue.load(out)
    assert cue.num_frames == 45 and cue.fps == 30.0 and tuple(cue.size) == (428, 240)
    ok = cue.mask & clip.visible
    err = np.linalg.norm(cue.joints - clip.joints, axis=-1)[ok]
    assert ok.sum() > 0.5 * clip.visible.sum() and np.median(err) < 3.0
    assert probe(res["overlay"]).frame_count == 45


def test_cue_errors_exit_2(tmp_path, capsys):
    assert main(["cue", "--video", str(tmp_path / "missing.mp4"), "--keypoints", "kp.json", "-o", str(tmp_path / "c.npz")]) == 2
    assert "missing.mp4" in capsys.readouterr().err
    (tmp_path / "v.mp4").write_text("not a video")
    assert main(["cue", "--video", str(tmp_path / "v.mp4"), "-o", str(tmp_path / "c.npz")]) == 2
    assert "v.mp4" in capsys.readouterr().err
