"""The real-footage reference set (examples/reference) and its metric (anyact_export/eval_vfe.py):
the annotations are well formed and cover every shared clip, the PCK and its swap tolerance do
what the README says, and on the human reference clip the shipped BlazePose path reaches the
issue's target (>= 0.8) — that last one reads ../shared/data/videos and skips without it."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_export.eval_vfe import REFERENCE, frame_score, load_reference, run_blazepose, score, whole_second_frames
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES

from .conftest import SHARED

pytestmark = pytest.mark.torch

CLIPS = {"dlclive_dog_clip.avi", "sam2_dog_walkway.mp4", "cockatoo.mp4", "davis_blackswan.mp4", "tfjs_pose_squats.mp4"}


@pytest.fixture(scope="module")
def ref():
    return load_reference(REFERENCE)


def test_reference_covers_every_clip(ref):
    assert set(ref["clips"]) == CLIPS
    for clip, c in ref["clips"].items():
        w, h = c["size"]
        scored = [a for a in c["annotated"] if a["points"]]
        assert len(scored) >= 5, clip
        frames = [a["frame"] for a in c["annotated"]]
        assert frames == sorted(set(frames)) and frames[-1] < c["frames_in_clip"], clip
        assert scored[0]["frame"] == 0 and "root" in scored[0]["points"], clip  # tracking starts from frame 0
        for a in scored:
            x0, y0, x1, y1 = a["box"]
            assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h, (clip, a["frame"])
            for name, (x, y) in a["points"].items():
                assert name in CUE_JOINT_NAMES
                assert x0 - 5 <= x <= x1 + 5 and y0 - 5 <= y <= y1 + 5, (clip, a["frame"], name)
        assert len(whole_second_frames(c)) >= 2, clip
    assert ref["clips"]["tfjs_pose_squats.mp4"]["swap_tolerant"] is False
    assert all(ref["clips"][c]["swap_tolerant"] for c in CLIPS - {"tfjs_pose_squats.mp4"})


def test_whole_seconds(ref):
    assert whole_second_frames(ref["clips"]["sam2_dog_walkway.mp4"]) == [0, 30, 60, 120, 150, 180, 210, 240, 270]  # 90: dog away
    assert whole_second_frames(ref["clips"]["tfjs_pose_squats.mp4"]) == list(range(0, 61, 5))


def _pred(points: dict):
    j = np.zeros((10, 2))
    m = np.zeros(10, bool)
    for n, p in points.items():
        j[CUE_JOINT_NAMES.index(n)] = p
        m[CUE_JOINT_NAMES.index(n)] = True
    return j, m


def test_pck_and_swap_tolerance():
    ann = {"box": [0, 0, 300, 400], "points": {"root": [100, 100], "l_wrist": [10, 300], "r_wrist": [200, 300],
                                               "l_ankle": [50, 390]}}  # threshold: 0.1 * 500 = 50 px
    j, m = _pred({"root": [140, 100], "l_wrist": [200, 300], "r_wrist": [10, 300], "l_ankle": [50, 200]})
    assert frame_score(ann, j, m, swap_tolerant=False) == {"hits": 1, "reported": 4, "annotated": 4}
    assert frame_score(ann, j, m, swap_tolerant=True) == {"hits": 3, "reported": 4, "annotated": 4}
    j, m = _pred({"root": [100, 160]})  # too far, and the rest unreported: misses
    assert frame_score(ann, j, m, swap_tolerant=True) == {"hits": 0, "reported": 1, "annotated": 4}
    clip = {"swap_tolerant": True, "annotated": [{"frame": 0, **ann}, {"frame": 1, "box": None, "points": {}}]}
    j, m = _pred(ann["points"])
    s = score(clip, np.stack([j, j]), np.stack([m, m]))
    assert s["pck"] == 1.0 and s["frames"] == 1


def test_blazepose_on_the_human_reference_clip(ref):
    video = SHARED / "data" / "videos" / "tfjs_pose_squats.mp4"
    if not video.is_file():
        pytest.skip(f"{video} missing (../shared)")
    c = ref["clips"]["tfjs_pose_squats.mp4"]
    joints, mask, _ = run_blazepose(video, c["annotated"][0]["points"])
    assert score(c, joints, mask)["pck"] >= 0.8  # 0.996 measured (results/vfe_real.md)
