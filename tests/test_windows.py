"""Issue 11 §6: --start/--end stretches, and clips longer than the model's 10 s window generated
in overlapping windows stitched by masked-token inpainting (no seam)."""
from __future__ import annotations

import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from anyact_runtime.cli import main  # noqa: E402
from anyact_runtime.cue.cue import Cue  # noqa: E402
from anyact_runtime.errors import AnyActError  # noqa: E402
from anyact_runtime.generation.sampling import masked_decode_batch, residual_decode_batch  # noqa: E402
from anyact_runtime.generation.windows import OVERLAP_TOKENS, plan_windows, seam_jerk, seams  # noqa: E402
from anyact_runtime.geometry.camera import look_at_camera, project  # noqa: E402
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES, CUE_JOINT_NAMES  # noqa: E402
from anyact_runtime.resources import models_dir  # noqa: E402
from anyact_runtime.testing.synthetic import procedural_figure, render_clip  # noqa: E402
from anyact_runtime.vfe.router import extract_cue, frame_range  # noqa: E402
from anyact_runtime.vfe.tracking import TrackingError, track_keypoints  # noqa: E402
from anyact_runtime.vfe.video import probe  # noqa: E402

cv2.setNumThreads(1)
shipped = pytest.mark.skipif(not (models_dir() / "condition" / "mask_transformer_cue.onnx").is_file(),
                             reason="shipped graphs absent")


# ---- windows ----------------------------------------------------------------------------------

def test_plan_windows():
    assert plan_windows(30, 50) == [(0, 30)]
    assert plan_windows(50, 50) == [(0, 50)]
    assert plan_windows(70, 50, 12) == [(0, 50), (20, 70)]
    w = plan_windows(300, 50, 12)
    assert w[0] == (0, 50) and w[-1][1] == 300 and all(b - a == 50 for a, b in w)
    assert all(w[k][0] < w[k - 1][1] - 11 for k in range(1, len(w)))   # overlap >= 12 everywhere
    assert seams([(0, 50), (20, 70)], 4) == [200]
    with pytest.raises(ValueError):
        plan_windows(10, 50, 50)


def test_seam_jerk():
    t = np.arange(200) / 20.0
    smooth = np.stack([np.sin(t), np.cos(t), t], -1)[:, None].repeat(3, 1)
    r = seam_jerk(smooth, 20.0, [100])
    assert r["ratio"] == pytest.approx(1.0, abs=0.2)
    kinked = smooth.copy()
    kinked[100:] += 0.05       # a jump at the seam
    assert seam_jerk(kinked, 20.0, [100])["ratio"] > 5


def test_inpainting_keeps_fixed_tokens():
    rng = np.random.default_rng(0)
    n, c, q = 12, 16, 3
    table = rng.standard_normal((n, c)).astype(np.float32)
    logits = lambda ids: np.broadcast_to(table, ids.shape + (c,)).copy()  # noqa: E731
    draws = rng.random((20, n, c))
    it = iter(draws)
    free = masked_decode_batch(logits, n, c, c, [lambda s: next(it)], steps=4)
    it = iter(draws)
    same = masked_decode_batch(logits, n, c, c, [lambda s: next(it)], steps=4, fixed=np.full(n, -1))
    np.testing.assert_array_equal(free, same)                     # all free = the plain loop
    fixed = np.full(n, -1)
    fixed[:5] = [3, 1, 4, 1, 5]
    it = iter(draws)
    got = masked_decode_batch(logits, n, c, c, [lambda s: next(it)], steps=4, fixed=fixed)
    assert got[0, :5].tolist() == [3, 1, 4, 1, 5] and (got[0, 5:] < c).all()
    fx = np.full((n, q), -1)
    fx[:5] = 7
    res = residual_decode_batch(lambda t, qq: np.broadcast_to(table, t.shape[:2] + (c,)).copy(), got, q, c,
                                [lambda s: rng.random(s)], fixed=fx)
    assert (res[0, :5, 1:] == 7).all() and (res[0, :, 0] == got[0]).all()


def _long_cue(seconds: float, fps: float = 20.0) -> Cue:
    frames = int(round(seconds * fps))
    j = procedural_figure(frames, fps, rate_hz=0.4)
    cam = look_at_camera(np.array([0.0, 1.0, 4.0]), np.array([0.0, 0.9, 0.0]), 0.0, 600.0, (640, 480))
    uv, _ = project(j[:, list(CUE_JOINT_INDICES)], cam)
    return Cue(uv.astype(np.float32), np.ones(uv.shape[:2], bool), fps, (640, 480))


@shipped
def test_a_14s_cue_generates_a_14s_motion_without_seams():
    from anyact_runtime.generation.generator import generate
    cue = _long_cue(14.0)
    ratios = []
    for seed in range(3):
        info: dict = {}
        m = generate(text="a person does jumping jacks", cue=cue, seed=seed, info=info)
        assert m.num_frames == 280 and m.seconds == pytest.approx(14.0, abs=0.05)
        assert info["windows"]["tokens"] == [[0, 50], [20, 70]] and info["windows"]["seam_frames"] == [200]
        root = m.joints()[:, 0]
        assert np.abs(np.diff(root, axis=0)).max() < 0.2          # a continuous root
        ratios.append(seam_jerk(m.joints(), 20.0, info["windows"]["seam_frames"])["ratio"])
    print("seam / rest jerk ratios", [round(r, 2) for r in ratios])
    assert np.mean(ratios) <= 1.5
    # same seed, same motion
    a = generate(text="a person does jumping jacks", cue=cue, seed=1).joints()
    np.testing.assert_array_equal(a, generate(text="a person does jumping jacks", cue=cue, seed=1).joints())
    with pytest.raises(AnyActError, match="candidates"):
        generate(text="a person does jumping jacks", cue=cue, candidates=2)
    with pytest.raises(AnyActError, match="at most 60 s"):
        generate(text="a person walks", cue=_long_cue(61.0))
    assert OVERLAP_TOKENS >= 8


# ---- --start / --end --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stretch")
    c = render_clip(procedural_figure(60, 30.0, sway_m=0.1), tmp / "fig.mp4", fps=30.0, size=(428, 240))
    kp = {"keyframes": [{"frame": f, "points": {n: [float(x), float(y)] for n, (x, y), ok in
                                                zip(CUE_JOINT_NAMES, c.joints[f], c.visible[f]) if ok}}
                        for f in (0, 30)]}
    (tmp / "kp.json").write_text(json.dumps(kp))
    return c, tmp / "kp.json"


def test_frame_range_validation(clip):
    info = probe(clip[0].path)
    assert frame_range(info) == (0, 60)
    assert frame_range(info, 0.5, 1.5) == (15, 45)
    assert frame_range(info, start=1.0) == (30, 60)
    for kw, match in (({"start": -1}, ">= 0"), ({"start": 1.0, "end": 0.5}, "after start"),
                      ({"end": 5.0}, "past the end"), ({"start": "1"}, "number"),
                      ({"start": float("nan")}, "number"), ({"start": 1.0, "end": 1.02}, "at least 2")):
        with pytest.raises(AnyActError, match=match):
            frame_range(info, **kw)


def test_stretch_tracking_and_extract(clip, tmp_path, capsys):
    c, kp = clip
    cue, info = extract_cue(c.path, kp, start=1.0, end=1.8)
    assert cue.num_frames == 24 and info["video_frames"] == [30, 54] and info["report"]["first_frame"] == 30
    err = np.linalg.norm(cue.joints - c.joints[30:54], axis=-1)[cue.mask]
    assert cue.mask[:, 0].all() and np.median(err) < 2.0
    with pytest.raises(TrackingError, match="no keyframe lies in the chosen stretch"):
        track_keypoints(c.path, {"frame": 0, "points": {"root": list(map(float, c.joints[0, 0]))}},
                        start_frame=10, end_frame=20)
    out = tmp_path / "s.npz"
    assert main(["cue", "--video", str(c.path), "--keypoints", str(kp), "--start", "1", "--end", "1.8",
                 "-o", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["frames"] == 24 and Cue.load(out).num_frames == 24
    assert main(["cue", "--video", str(c.path), "--keypoints", str(kp), "--start", "3", "-o", str(out)]) == 2
    assert "past the end" in capsys.readouterr().err
    assert main(["generate", "--text", "a person walks", "--start", "1", "-o", str(tmp_path / "x.bvh")]) == 2
    assert "start/end" in capsys.readouterr().err


@shipped
def test_generate_stretch(clip):
    from anyact_runtime.generation.generator import generate
    c, kp = clip
    info: dict = {}
    m = generate(text="a person does jumping jacks", video=c.path, keypoints=kp, start=0.5, end=1.7, info=info)
    assert info["video_frames"] == [15, 51] and m.seconds == pytest.approx(1.2, abs=0.21)
