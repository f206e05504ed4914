"""The video feature extractor's router: which path runs, and the errors when none can."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from anyact_runtime.cue.keypoint_sets import AP10K, COCO17
from anyact_runtime.errors import AnyActError
from anyact_runtime.generation.generator import generate
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.testing.synthetic import procedural_figure, render_clip
from anyact_runtime.vfe.router import RouterError, extract_cue

torch = pytest.importorskip("torch")

from anyact_export.vfe import export_head, tiny_head  # noqa: E402

pytestmark = pytest.mark.torch


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    cv2.setNumThreads(1)
    d = tmp_path_factory.mktemp("clip")
    return render_clip(procedural_figure(30, 30.0, sway_m=0.1), d / "fig.mp4", fps=30.0, size=(320, 240))


@pytest.fixture(scope="module")
def untrained_heads(tmp_path_factory):
    """Randomly initialised heads: never confident, like real heads on an unfamiliar clip."""
    d = tmp_path_factory.mktemp("vfe")
    for kind, names in (("human", COCO17), ("animal", AP10K)):
        export_head(tiny_head(seed=3), d / f"{kind}.onnx", {"kind": kind, "keypoints": list(names)})
    return d


def _kp(clip):
    return {"frame": 0, "points": {n: [float(x), float(y)] for n, (x, y), ok in
                                   zip(CUE_JOINT_NAMES, clip.joints[0], clip.visible[0]) if ok}}


def test_keypoints_take_the_tracking_path(clip, untrained_heads):
    cue, info = extract_cue(clip.path, _kp(clip), model_dir=untrained_heads)
    assert info["path"] == "track" and cue.num_frames == 30
    err = np.linalg.norm(cue.joints - clip.joints, axis=-1)[cue.mask & clip.visible]
    assert np.median(err) < 3.0


def test_router_refuses_when_no_head_is_confident(clip, untrained_heads):
    with pytest.raises(RouterError) as e:
        extract_cue(clip.path, model_dir=untrained_heads)
    msg = str(e.value)
    assert "neither keypoint head is confident" in msg and '"points"' in msg and "l_wrist" in msg


def test_missing_heads_ask_for_keypoints(clip, tmp_path):
    with pytest.raises(RouterError, match="supply keypoints"):
        extract_cue(clip.path, model_dir=tmp_path)


def test_forced_head_that_finds_nothing_says_so(clip, untrained_heads):
    with pytest.raises(AnyActError, match="root .* never found"):
        extract_cue(clip.path, path="human", model_dir=untrained_heads)


def test_bad_arguments(clip, tmp_path):
    with pytest.raises(AnyActError, match="unknown extraction path"):
        extract_cue(clip.path, path="magic")
    with pytest.raises(AnyActError, match="forces a learned head"):
        extract_cue(clip.path, _kp(clip), path="animal")
    with pytest.raises(AnyActError, match="needs keypoints"):
        extract_cue(clip.path, path="track")
    with pytest.raises(AnyActError, match="without a video"):
        generate(text="a person walks", keypoints=_kp(clip))
    (tmp_path / "x.mp4").write_text("not a video")
    with pytest.raises(AnyActError, match="x.mp4"):
        extract_cue(tmp_path / "x.mp4", _kp(clip))
