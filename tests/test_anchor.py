"""Re-anchoring clicked-keypoint tracks on BlazePose (anyact_runtime/vfe/anchor.py): the keyframe
agreement gate (accepts a detector that finds the clicked character, swaps its sides when the
clicks say so, refuses one that finds someone else or too little), the per-frame fusion (clicks
never change, a frame whose detection jumped away keeps the track, unreported joints keep the
track, lost joints are recovered), and on the real human clip of ../shared the product path
(extract_cue with frame-0 keypoints and reanchor=True) going from the drifting track to BlazePose's accuracy, while
on a dog clip BlazePose is refused and the track is returned unchanged."""
from __future__ import annotations

import json

import numpy as np
import pytest

from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.vfe import anchor as A

from .conftest import ROOT, SHARED

J = len(CUE_JOINT_NAMES)


def person(k: int, seed: int = 0) -> np.ndarray:
    """K frames of a plausible 10-joint figure (pixels), left joints at smaller x."""
    base = np.array([[200, 300], [200, 150], [160, 230], [150, 290], [240, 230], [250, 290],
                     [180, 380], [180, 460], [220, 380], [220, 460]], float)
    rng = np.random.default_rng(seed)
    return base[None] + rng.normal(0, 3, (k, J, 2))


def test_side_swap_is_an_involution_that_exchanges_sides():
    assert (A.SIDE_SWAP[A.SIDE_SWAP] == np.arange(J)).all()
    for j, n in enumerate(CUE_JOINT_NAMES):
        other = CUE_JOINT_NAMES[A.SIDE_SWAP[j]]
        assert other == (n if n in ("root", "head") else ("r_" + n[2:] if n.startswith("l_") else "l_" + n[2:]))


def test_agreement_accepts_swaps_and_refuses():
    clicks = person(3)
    cm = np.ones((3, J), bool)
    diag = A.box_diagonal(clicks[0])
    assert diag == pytest.approx(np.hypot(*(clicks[0].max(0) - clicks[0].min(0))))
    ok = A.agreement(clicks + 2.0, cm, clicks, cm, diag)
    assert ok.accepted and not ok.swapped and ok.agree == 1.0 and ok.checks == 30
    sw = A.agreement(clicks[:, A.SIDE_SWAP], cm, clicks, cm, diag)  # the detector's sides are the other way
    assert sw.accepted and sw.swapped and sw.agree == 1.0
    far = A.agreement(clicks + np.array([300.0, 0.0]), cm, clicks, cm, diag)  # someone else, beside the character
    assert not far.accepted and "not finding this character" in far.reason and far.agree == 0.0
    few = np.zeros((3, J), bool); few[0, :2] = True
    little = A.agreement(clicks, few, clicks, cm, diag)
    assert not little.accepted and little.checks == 2 and "at least 3" in little.reason
    assert not A.agreement(clicks, cm, clicks, cm, 0.0).accepted


def test_reanchor_replaces_drift_keeps_clicks_and_refuses_jumps():
    f = 6
    truth = person(f, seed=1)
    track = truth + np.linspace(0, 75, f)[:, None, None]  # drifts away frame by frame (21 px a frame)
    tmask = np.ones((f, J), bool)
    tmask[4, 3] = False  # the tracker lost the left wrist in frame 4
    det = truth.copy()
    dmask = np.ones((f, J), bool)
    dmask[2, 5] = False  # the detector does not report the right wrist in frame 2
    det[5] += 400.0  # in frame 5 it jumped to someone else
    keep = np.zeros((f, J), bool); keep[0] = True  # frame 0 holds the clicks
    diag = A.box_diagonal(truth[0])
    joints, mask, st = A.reanchor(track, tmask, det, dmask, diag, keep)
    assert st["frames_refused"] == 1 and st["entries_recovered"] == 1
    np.testing.assert_array_equal(joints[0], track[0].astype(np.float32))  # clicks untouched
    np.testing.assert_allclose(joints[1:5][dmask[1:5]], truth[1:5][dmask[1:5]], atol=1e-4)  # re-anchored
    np.testing.assert_allclose(joints[2, 5], track[2, 5], atol=1e-4)  # unreported: the track stays
    assert mask[4, 3] and np.allclose(joints[4, 3], truth[4, 3], atol=1e-4)  # lost joint recovered
    np.testing.assert_allclose(joints[5], track[5], atol=1e-4)  # the jumped frame keeps the track
    j2, _, _ = A.reanchor(track, tmask, det[:, A.SIDE_SWAP], dmask[:, A.SIDE_SWAP], diag, keep, swapped=True)
    np.testing.assert_allclose(j2, joints, atol=1e-4)  # swapped detections, swapped back
    close = track + 3.0  # a detection a few pixels off a good track: the track is kept
    j3, m3, st3 = A.reanchor(track, tmask, close, dmask, diag)
    assert st3["entries_replaced"] == 0 and st3["entries_recovered"] == 1 and (j3[tmask] == track[tmask].astype(np.float32)).all()
    with pytest.raises(ValueError, match="must match"):
        A.reanchor(track[:3], tmask, det, dmask, diag)


def test_reanchor_without_keypoints_is_an_error():
    from anyact_runtime.errors import AnyActError
    from anyact_runtime.vfe.router import extract_cue
    with pytest.raises(AnyActError, match="reanchor=True re-anchors the tracks of clicked keypoints: give keypoints"):
        extract_cue(ROOT / "examples" / "demo_kangaroo.mp4", None, reanchor=True)


def _reference(clip: str) -> tuple[dict, list]:
    ref = json.loads((ROOT / "examples" / "reference" / "reference.json").read_text())["clips"][clip]
    ann = [a for a in ref["annotated"] if a["points"]]
    return ref, ann


def _pck(ref: dict, ann: list, joints: np.ndarray, mask: np.ndarray) -> float:
    hits = n = 0
    for a in ann[1:]:
        x0, y0, x1, y1 = a["box"]
        thr = 0.1 * np.hypot(x1 - x0, y1 - y0)
        for name, p in a["points"].items():
            j = CUE_JOINT_NAMES.index(name)
            n += 1
            hits += bool(mask[a["frame"], j] and np.hypot(*(joints[a["frame"], j] - p)) <= thr)
    return hits / n


@pytest.mark.slow
def test_real_human_clip_reanchored_and_dog_clip_left_to_the_tracker():
    from anyact_runtime.vfe.router import extract_cue
    videos = SHARED / "data" / "videos"
    if not (videos / "tfjs_pose_squats.mp4").is_file():
        pytest.skip(f"the shared clips are not at {videos}")
    ref, ann = _reference("tfjs_pose_squats.mp4")
    kp = {"keyframes": [{"frame": ann[0]["frame"], "points": ann[0]["points"]}]}
    plain, i0 = extract_cue(videos / "tfjs_pose_squats.mp4", kp, max_seconds=None)
    cue, info = extract_cue(videos / "tfjs_pose_squats.mp4", kp, max_seconds=None, reanchor=True)
    assert "reanchor" not in i0 and info["reanchor"]["used"] and not info["reanchor"]["swapped"], info["reanchor"]
    before, after = _pck(ref, ann, plain.joints, plain.mask), _pck(ref, ann, cue.joints, cue.mask)
    assert after >= 0.9 and after > before + 0.2, (before, after)
    np.testing.assert_array_equal(cue.joints[0][plain.mask[0]], plain.joints[0][plain.mask[0]])  # the clicks
    ref, ann = _reference("dlclive_dog_clip.avi")
    kp = {"keyframes": [{"frame": ann[0]["frame"], "points": ann[0]["points"]}]}
    plain, _ = extract_cue(videos / "dlclive_dog_clip.avi", kp, max_seconds=None, allow_sparse=True)
    cue, info = extract_cue(videos / "dlclive_dog_clip.avi", kp, max_seconds=None, allow_sparse=True, reanchor=True)
    assert not info["reanchor"]["used"] and info["reanchor"]["reason"], info["reanchor"]
    np.testing.assert_array_equal(cue.joints, plain.joints)
    np.testing.assert_array_equal(cue.mask, plain.mask)
