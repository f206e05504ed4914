"""Path A's coherence gate (vfe/coherence.py): joints that have left the character are masked."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from anyact_runtime.cue.keypoints import Keyframe
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.vfe.coherence import coherence_gate, keyframe_extents
from anyact_runtime.vfe.tracker_params import TrackerParams

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def _body(cx: float = 100.0, cy: float = 100.0) -> np.ndarray:
    """10 joints spread over a 60 x 80 px box (diagonal 100 px) around (cx, cy)."""
    rng = np.random.default_rng(0)
    p = rng.uniform((-30, -40), (30, 40), size=(10, 2))
    p[0], p[1] = (-30, -40), (30, 40)  # the box's corners: its diagonal is exactly 100 px
    return p + (cx, cy)


def test_keyframe_extents_takes_the_nearest_keyframe_with_two_points():
    kfs = [Keyframe(0, {"root": (0.0, 0.0), "head": (30.0, 40.0)}),   # 50 px
           Keyframe(10, {"head": (5.0, 5.0)}),                          # one point: no extent
           Keyframe(20, {"root": (0.0, 0.0), "l_ankle": (60.0, 80.0)})]  # 100 px
    ext = keyframe_extents([0, 4, 9, 11, 16, 20, 30], kfs)
    np.testing.assert_allclose(ext, [50, 50, 50, 100, 100, 100, 100])
    assert np.isnan(keyframe_extents([0, 1], [Keyframe(0, {"head": (1.0, 1.0)})])).all()


def test_gate_masks_the_joints_that_jumped_and_keeps_the_rest():
    j = np.stack([_body(), _body(), _body()])
    j[1, 3] += (400, 0)      # frame 1: the left wrist and the right knee jumped onto something else
    j[1, 8] += (380, 30)
    j[2, 5] += (60, 0)       # frame 2: a limb reaches out, the box stays within 2x the extent
    mask = np.ones((3, 10), bool)
    conf = np.full((3, 10), 0.9)
    new, gated = coherence_gate(j, mask, conf, np.full(3, 100.0), 2.0)
    assert gated.sum() == 2 and gated[1, 3] and gated[1, 8]
    np.testing.assert_array_equal(new, mask & ~gated)
    # the sum of confidences decides: two confident joints far away beat eight weak ones together
    # (2.0 against 0.8) and lose to eight less weak ones (2.0 against 2.4)
    conf2 = conf.copy()
    conf2[1] = 0.1
    conf2[1, [3, 8]] = 1.0
    _, g2 = coherence_gate(j, mask, conf2, np.full(3, 100.0), 2.0)
    assert not g2[1, [3, 8]].any() and g2[1].sum() == 8
    conf2[1, [0, 1, 2, 4, 5, 6, 7, 9]] = 0.3
    _, g3 = coherence_gate(j, mask, conf2, np.full(3, 100.0), 2.0)
    assert g3[1, [3, 8]].all() and g3[1].sum() == 2


def test_gate_never_masks_clicks_skips_frames_without_extent_and_checks_its_factor():
    j = _body()[None].copy()
    j[0, 4] += (500, 0)
    mask = np.ones((1, 10), bool)
    conf = np.ones((1, 10))
    keep = np.zeros((1, 10), bool)
    keep[0, 4] = True  # the far joint is a click: the group must hold it
    new, gated = coherence_gate(j, mask, conf, np.array([100.0]), 2.0, keep)
    assert new[0, 4] and gated[0].sum() == 9  # nothing else lies within 200 px of it
    new, gated = coherence_gate(j, mask, conf, np.array([np.nan]), 2.0)
    assert not gated.any() and new.all()
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="factor must be > 0"):
            coherence_gate(j, mask, conf, np.array([100.0]), bad)
    with pytest.raises(ValueError, match="coherence_gate must be > 0 or None"):
        TrackerParams(coherence_gate=0.0)
    assert TrackerParams(coherence_gate=None).coherence_gate is None


def test_gate_masks_nothing_on_a_fast_coherent_figure(tmp_path):
    """Jumping jacks at 1.6 Hz from one keyframe: the limbs move fast but stay on the figure."""
    from anyact_runtime.testing.tracking_cases import hard_case
    from anyact_runtime.vfe.tracking import track_keypoints
    clip = hard_case("fast", tmp_path / "fast.mp4", frames=45)
    kp = {"keyframes": [{"frame": 0, "points": {n: [float(v) for v in clip.joints[0, j]]
                                                for j, n in enumerate(CUE_JOINT_NAMES) if clip.visible[0, j]}}]}
    _, stats = track_keypoints(clip.path, kp, return_stats=True)
    assert stats.gated is not None and stats.gated.sum() == 0


@pytest.mark.slow
def test_walkway_dog_joints_gated_off_the_dog_are_wrong_and_reanchoring_searches_there():
    """The walkway dog from its frame-0 reference points: the dog runs out of the frame past the
    woman; the joints the gate masks on annotated frames are nearly all more than 0.1 box diagonals
    from the truth, and re-anchoring searches the frames the gate fired on."""
    from anyact_runtime.vfe.router import extract_cue
    clip = "sam2_dog_walkway.mp4"
    video = SHARED / "data" / "videos" / clip
    if not video.is_file():
        pytest.skip(f"the shared clips are not at {video.parent}")
    from anyact_runtime.vfe.tracking import track_keypoints
    ref = json.loads((ROOT / "examples" / "reference" / "reference.json").read_text())["clips"][clip]
    ann = [a for a in ref["annotated"] if a["points"]]
    kp = {"keyframes": [{"frame": ann[0]["frame"], "points": ann[0]["points"]}]}
    plain = track_keypoints(video, kp, max_seconds=None, params=TrackerParams(coherence_gate=None))
    _, stats = track_keypoints(video, kp, max_seconds=None, return_stats=True)
    assert stats.gated.any(1).mean() > 0.3  # the tracks spread over the dog and the woman for much of the clip
    wrong = right = 0
    for a in ann[1:]:
        thr = 0.1 * np.hypot(a["box"][2] - a["box"][0], a["box"][3] - a["box"][1])
        for name, p in a["points"].items():
            j = CUE_JOINT_NAMES.index(name)
            if stats.gated[a["frame"], j]:
                assert plain.mask[a["frame"], j]  # only a tracked joint can be gated
                far = np.hypot(*(plain.joints[a["frame"], j] - p)) > thr
                wrong, right = wrong + far, right + (not far)
    assert wrong >= 8 and right <= 1, (wrong, right)  # measured: 9 wrong, 0 right
    _, info = extract_cue(video, kp, max_seconds=None, allow_sparse=True, reanchor=True)
    r = info["reanchor"]
    assert r["used"] and r["detector"] == "animal" and r["frames_searched"] > 0, r
    assert 0.05 < info["gated_share"] < 0.5, info["gated_share"]  # said in the extraction info
