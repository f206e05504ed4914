"""Issue 11 §2: after extraction the valid share and lost spans per joint are reported; under
60 % valid, `generate` / `cue` (API and CLI) stop naming the frames where a keyframe would help,
unless allow_sparse / --allow-sparse."""
from __future__ import annotations

import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from anyact_runtime.cli import main  # noqa: E402
from anyact_runtime.cue.cue import Cue  # noqa: E402
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES  # noqa: E402
from anyact_runtime.render.writers import open_writer  # noqa: E402
from anyact_runtime.testing.synthetic import procedural_figure, render_clip  # noqa: E402
from anyact_runtime.vfe.router import MIN_VALID_SHARE, SparseCueError, check_sparse, cue_report, extract_cue  # noqa: E402

cv2.setNumThreads(1)
FRAMES, DARK_FROM = 40, 12


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    """A figure clip, and the same clip going black (no evidence) from frame DARK_FROM on."""
    tmp = tmp_path_factory.mktemp("honesty")
    clip = render_clip(procedural_figure(FRAMES, 30.0, sway_m=0.1), tmp / "fig.mp4", fps=30.0, size=(428, 240))
    cap = cv2.VideoCapture(str(clip.path))
    writer, dark = open_writer(tmp / "dark.mp4", 30.0, clip.size)
    i = 0
    while True:
        ok, f = cap.read()
        if not ok:
            break
        writer.write(f if i < DARK_FROM else np.full_like(f, 90))
        i += 1
    cap.release()
    writer.release()
    kp = {"frame": 0, "points": {n: [float(x), float(y)] for n, (x, y), ok in
                                 zip(CUE_JOINT_NAMES, clip.joints[0], clip.visible[0]) if ok}}
    (tmp / "kp.json").write_text(json.dumps(kp))
    return clip, dark, tmp / "kp.json"


def test_report_spans_and_suggestions():
    n = 30
    mask = np.ones((n, 10), bool)
    mask[5:15, 3] = False          # l_wrist lost in 5..14
    mask[20:26, 0] = False         # root lost in 20..25: every joint of those frames counts as lost
    cue = Cue(np.ones((n, 10, 2), np.float32) * np.arange(10)[None, :, None], mask, 10.0, (64, 64))
    rep = cue_report(cue, ["root", "head", "l_wrist"], first_frame=100, stride=2, video_fps=20.0)
    assert rep["given"] == ["root", "head", "l_wrist"]
    assert rep["valid_share"]["l_wrist"] == pytest.approx(20 / 30, abs=1e-3)
    assert rep["lost_spans"]["l_wrist"] == [[110, 128], [140, 150]]   # video frames: 100 + 2 i
    assert rep["lost_spans"]["head"] == [[140, 150]]
    assert rep["cue_valid_share"] == pytest.approx((90 - 10 - 18 + 1 * 0) / 90, abs=0.02)
    # frames where < 60 % of the given joints are valid: 20..25 (all lost); 5..14 has 2/3 valid
    assert rep["weak_spans"] == [[140, 150]]
    assert rep["suggest_keyframes"] == [144] and rep["suggest_seconds"] == [7.2]
    check_sparse(rep, "x.mp4", allow_sparse=False)   # 0.73 valid: fine


def test_sparse_report_raises_naming_frames():
    n = 40
    mask = np.zeros((n, 10), bool)
    mask[:8, :2] = True
    cue = Cue(np.ones((n, 10, 2), np.float32) * np.arange(10)[None, :, None], mask, 20.0, (64, 64))
    rep = cue_report(cue, ["root", "head"])
    assert rep["cue_valid_share"] == pytest.approx(0.2) and rep["weak_spans"] == [[8, 39]]
    with pytest.raises(SparseCueError, match=r"only 20% of the cue is valid \(60% needed.*frame\(s\) 23 \(1.15 s\)"
                                             r".*--allow-sparse") as e:
        check_sparse(rep, "x.mp4", allow_sparse=False)
    assert e.value.report is rep
    check_sparse(rep, "x.mp4", allow_sparse=True)
    assert MIN_VALID_SHARE == 0.6


def test_extract_cue_reports_and_stops(clips):
    clip, dark, kp = clips
    cue, info = extract_cue(clip.path, kp)
    rep = info["report"]
    assert rep["cue_valid_share"] >= 0.8 and set(rep["valid_share"]) == set(rep["given"])
    assert all(isinstance(s, list) for s in rep["lost_spans"].values())
    with pytest.raises(SparseCueError) as e:
        extract_cue(dark, kp)
    msg = str(e.value)
    assert "keyframe would help" in msg and "--allow-sparse" in msg
    rep = e.value.report
    assert rep["cue_valid_share"] < MIN_VALID_SHARE
    assert rep["suggest_keyframes"] and all(DARK_FROM <= f < FRAMES for f in rep["suggest_keyframes"])
    cue, info = extract_cue(dark, kp, allow_sparse=True)
    assert cue.mask[:DARK_FROM - 2, 0].all() and not cue.mask[DARK_FROM + 3:].any()


def test_generate_and_cli_stop_unless_allowed(clips, tmp_path, capsys):
    from anyact_runtime.generation.generator import generate
    _, dark, kp = clips
    with pytest.raises(SparseCueError, match="keyframe would help"):
        generate(text="a person waves", video=dark, keypoints=kp)
    out = tmp_path / "c.npz"
    assert main(["cue", "--video", str(dark), "--keypoints", str(kp), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "keyframe would help at frame(s)" in err and not out.exists()
    assert main(["cue", "--video", str(dark), "--keypoints", str(kp), "-o", str(out), "--allow-sparse", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["report"]["cue_valid_share"] < MIN_VALID_SHARE and out.exists()
    bvh = tmp_path / "m.bvh"
    assert main(["generate", "--video", str(dark), "--keypoints", str(kp), "--text", "a person waves",
                 "-o", str(bvh)]) == 2
    assert "keyframe would help" in capsys.readouterr().err and not bvh.exists()
