"""The real-footage motion evaluation (anyact_export/eval_real_motion.py): the by-eye reference is
put on the right motion frames (known answer), and on the shortest shared clip the whole product
path runs and its rows mean what they say: the cue-fitted product motion is closer to what the
swan did than text-only with the same prompt (reads ../shared; skips without it)."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_export.eval_real_motion import markdown, reference_cue
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES

from .conftest import SHARED

pytestmark = pytest.mark.torch  # anyact_export is the [train] side's package (this module is torch-free)


def test_reference_cue_puts_annotations_on_the_nearest_motion_frames():
    ref = {"fps": 30.0, "annotated": [
        {"frame": 0, "points": {"root": [10, 20], "head": [10, 5]}},
        {"frame": 15, "points": {"root": [11, 21]}},
        {"frame": 16, "points": {}},                      # an empty annotation: nothing
        {"frame": 30, "points": {"l_wrist": [3, 4]}},     # a keyframe in skip_frames: left out
        {"frame": 45, "points": {"root": [12, 22]}},      # 1.5 s -> frame 30
        {"frame": 300, "points": {"root": [0, 0]}},       # past the motion: left out
    ]}
    j, m = reference_cue(ref, num_frames=40, motion_fps=20.0, skip_frames=[30])
    r, h, lw = (CUE_JOINT_NAMES.index(n) for n in ("root", "head", "l_wrist"))
    assert j.shape == (40, len(CUE_JOINT_NAMES), 2) and m.shape == (40, len(CUE_JOINT_NAMES))
    assert sorted(np.flatnonzero(m.any(1))) == [0, 10, 30]
    np.testing.assert_array_equal(j[0, [r, h]], [[10, 20], [10, 5]])
    np.testing.assert_array_equal(j[10, r], [11, 21])
    np.testing.assert_array_equal(j[30, r], [12, 22])
    assert m.sum() == 4 and not m[:, lw].any()


@pytest.mark.slow
def test_swan_product_motion_is_closer_to_the_reference_than_text_only():
    from anyact_export.eval_real_motion import evaluate
    if not (SHARED / "data" / "videos" / "davis_blackswan.mp4").is_file():
        pytest.skip(f"the shared clips are not at {SHARED / 'data' / 'videos'}")
    res = evaluate(SHARED, seeds=1, clips=["davis_blackswan.mp4"], log=lambda *a: None)
    s = res["davis_blackswan.mp4"]["settings"]["frame-0 keypoints"]
    rows = s["rows"]
    assert s["reference_frames"] >= 4
    for row in rows.values():
        assert all(np.isfinite(row["jd_ref"]["values"])) and all(v > 0 for v in row["jd_ref"]["values"])
    assert rows["cue, product"]["ratio_ref"] < 1.0, rows  # results/real_motion.md: 0.17
    assert rows["cue, product"]["jd_cue"]["mean"] < rows["cue, learned"]["jd_cue"]["mean"]  # refined towards its cue
    text = markdown(res, 1, "a person moves", "cmd")
    assert "| davis_blackswan.mp4 | frame-0 keypoints |" in text and "Median ratio" in text
