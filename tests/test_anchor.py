"""Re-anchoring clicked-keypoint tracks (anyact_runtime/vfe/anchor.py): the keyframe
agreement gate (accepts a detector that finds the clicked character, swaps its sides when the
clicks say so, refuses one that finds someone else or too little), BlazePose's per-frame fusion (clicks
never change, a frame whose detection jumped away keeps the track, unreported joints keep the
track, lost joints are recovered), the animal head's fill-in (only weak or lost tracked joints
change) and its crop placed by the track, and on the real clips of ../shared the product path
(extract_cue with frame-0 keypoints and reanchor=True): the human clip goes from the drifting
track to BlazePose's accuracy; on a dog clip BlazePose is refused and the animal head fills in
the weak parts of the track, lifting its PCK; on the swan both are refused and the track is
returned unchanged."""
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


def test_fill_low_confidence_replaces_only_weak_or_lost_joints():
    f = 4
    truth = person(f, seed=2)
    track = truth + 40.0  # every tracked joint is off; only the confidence says which to trust
    tmask = np.ones((f, J), bool)
    tmask[2, 6] = False  # lost
    conf = np.full((f, J), 0.95, np.float32)
    conf[1, :3] = 0.5  # weak
    conf[3, 4] = A.TRACK_TRUST  # exactly at the trust level: kept
    conf[2, 6] = 0.0
    det = truth.copy()
    dmask = np.ones((f, J), bool)
    dmask[1, 2] = False  # not reported: the weak track stays
    keep = np.zeros((f, J), bool); keep[1, 0] = True  # a click, weak or not, never changes
    joints, mask, st = A.fill_low_confidence(track, tmask, conf, det, dmask, keep)
    changed = np.zeros((f, J), bool); changed[1, 1] = True; changed[2, 6] = True
    np.testing.assert_allclose(joints[changed], truth[changed], atol=1e-4)
    np.testing.assert_array_equal(joints[~changed], track[~changed].astype(np.float32))
    assert mask.all() and st == {"entries_replaced": 1, "entries_recovered": 1, "frames": f}
    j2, _, _ = A.fill_low_confidence(track, tmask, conf, det[:, A.SIDE_SWAP], dmask[:, A.SIDE_SWAP], keep, swapped=True)
    np.testing.assert_allclose(j2, joints, atol=1e-4)  # swapped detections, swapped back
    nothing = np.zeros((f, J), bool)
    j3, m3, st3 = A.fill_low_confidence(track, tmask, conf, det, nothing)
    assert st3["entries_recovered"] == st3["entries_replaced"] == 0 and (m3 == tmask).all()
    with pytest.raises(ValueError, match="must match"):
        A.fill_low_confidence(track, tmask, conf[:2], det, dmask)


def test_track_box_covers_the_tracked_joints_with_a_floor_on_its_side():
    margin = 2.0
    joints = np.zeros((J, 2)); mask = np.zeros(J, bool)
    joints[0], joints[1] = (100, 200), (140, 120)
    mask[:2] = True
    cx, cy, side = A.track_box(joints, mask, diag=50.0, margin=margin)  # extent 80 px beats 0.7 x 50
    assert (cx, cy) == (120.0, 160.0) and side == pytest.approx(80 * margin)
    assert A.track_box(joints, mask, diag=400.0, margin=margin)[2] == pytest.approx(A.TRACK_CROP_MIN * 400 * margin)
    mask[1] = False
    assert A.track_box(joints, mask, diag=400.0, margin=margin) is None  # one joint says nothing about the extent


def test_agreement_levels_are_parameters():
    clicks = person(3, seed=4)
    cm = np.ones((3, J), bool)
    diag = A.box_diagonal(clicks[0])
    off = clicks + 0.15 * diag / np.sqrt(2)  # 0.15 diagonals from every click
    assert not A.agreement(off, cm, clicks, cm, diag).accepted  # BlazePose's 0.1
    assert A.agreement(off, cm, clicks, cm, diag, within=A.ANIMAL_AGREE_PCK, need=A.ANIMAL_MIN_AGREE).accepted
    half = cm.copy(); half[:, 5:] = False
    mixed = np.where(half[..., None], off, clicks + diag)  # 50% within 0.2, the rest far
    assert A.agreement(mixed, cm, clicks, cm, diag, within=0.2, need=0.35).agree == pytest.approx(0.5)
    assert not A.agreement(mixed, cm, clicks, cm, diag, within=0.2, need=0.6).accepted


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


def _tracked_twice(clip: str, allow_sparse: bool = False):
    """The shared clip's frame-0 reference points tracked without and with re-anchoring:
    (ref, ann, plain cue, its info, re-anchored cue, its info); skips without ../shared."""
    from anyact_runtime.vfe.router import extract_cue
    video = SHARED / "data" / "videos" / clip
    if not video.is_file():
        pytest.skip(f"the shared clips are not at {video.parent}")
    ref, ann = _reference(clip)
    kp = {"keyframes": [{"frame": ann[0]["frame"], "points": ann[0]["points"]}]}
    plain, i0 = extract_cue(video, kp, max_seconds=None, allow_sparse=allow_sparse)
    cue, info = extract_cue(video, kp, max_seconds=None, allow_sparse=allow_sparse, reanchor=True)
    return ref, ann, plain, i0, cue, info


@pytest.mark.slow
@pytest.mark.torch  # scores with anyact_export.eval_vfe
def test_real_human_clip_reanchored_on_blazepose_and_dog_clip_filled_by_the_animal_head():
    ref, ann, plain, i0, cue, info = _tracked_twice("tfjs_pose_squats.mp4")
    assert "reanchor" not in i0 and info["reanchor"]["used"] and not info["reanchor"]["swapped"], info["reanchor"]
    before, after = _pck(ref, ann, plain.joints, plain.mask), _pck(ref, ann, cue.joints, cue.mask)
    assert after >= 0.9 and after > before + 0.2, (before, after)
    np.testing.assert_array_equal(cue.joints[0][plain.mask[0]], plain.joints[0][plain.mask[0]])  # the clicks
    ref, ann, plain, _, cue, info = _tracked_twice("dlclive_dog_clip.avi", allow_sparse=True)
    r = info["reanchor"]
    assert r["used"] and r["detector"] == "animal" and r["refused"][0]["detector"] == "blazepose", r
    from anyact_export.eval_vfe import score  # the reference set's swap-tolerant PCK, as make eval-vfe-real scores
    later = {a["frame"] for a in ann[1:]}
    before, after = score(ref, plain.joints, plain.mask, later)["pck"], score(ref, cue.joints, cue.mask, later)["pck"]
    assert after >= 0.6 and after > before + 0.15, (before, after)  # make eval-vfe-real: 0.462 -> 0.773
    same = cue.mask & plain.mask & (cue.joints == plain.joints).all(-1)
    assert same.sum() > 0.3 * plain.mask.sum()  # the confident track is kept, not replaced wholesale
    np.testing.assert_array_equal(cue.joints[0][plain.mask[0]], plain.joints[0][plain.mask[0]])  # the clicks


@pytest.mark.slow
def test_swan_both_detectors_refused_and_the_track_returned_unchanged():
    _, _, plain, _, cue, info = _tracked_twice("davis_blackswan.mp4", allow_sparse=True)
    r = info["reanchor"]
    assert not r["used"] and r["detector"] == "animal" and r["reason"] and r["refused"][0]["detector"] == "blazepose", r
    np.testing.assert_array_equal(cue.joints, plain.joints)
    np.testing.assert_array_equal(cue.mask, plain.mask)
