"""Path A tracker (runtime/anyact_runtime/vfe/tracking.py) on synthetic clips with known joints, plus a
smoke test on a real clip of a dog.

The synthetic scene (rendered once, 3 s at 30 fps, 854x480): a textured figure doing jumping
jacks (built procedurally, no mocap needed) slides to its left (image right); its left wrist
swings out of the right edge of the image after frame 60; its right wrist passes behind a
static textured banner hanging at the top of the image (twice) and comes out again.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from anyact_runtime.cue.cue import Cue  # noqa: E402
from anyact_runtime.cue.keypoints import Keyframe, KeypointError, keyframes_to_dict  # noqa: E402
from anyact_runtime.geometry.camera import look_at_camera, project  # noqa: E402
from anyact_runtime.motion.motion import Motion  # noqa: E402
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES, CUE_JOINT_NAMES  # noqa: E402
from anyact_runtime.testing.synthetic import fit_camera, procedural_figure, render_clip, render_motion  # noqa: E402
from anyact_runtime.vfe.track_blend import combine_tracks  # noqa: E402
from anyact_runtime.vfe.tracker_params import TrackerParams  # noqa: E402
from anyact_runtime.vfe.tracking import TrackStats, track_keypoints  # noqa: E402
from anyact_runtime.vfe.video import VideoError  # noqa: E402
from tests.conftest import SHARED  # noqa: E402

cv2.setNumThreads(1)
FPS, FRAMES, SIZE = 30.0, 90, (854, 480)
J = {name: i for i, name in enumerate(CUE_JOINT_NAMES)}
DOG = SHARED / "data" / "videos" / "dlclive_dog_clip.avi"


def scene_joints() -> np.ndarray:
    joints = procedural_figure(FRAMES, FPS, sway_m=0.1)
    joints[..., 0] += 0.45 * (np.arange(FRAMES) / FPS)[:, None]  # slides 1.35 m to its left
    return joints


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    cam = look_at_camera(np.array([-0.35, 1.0, 3.4]), np.array([-0.35, 0.95, 0.0]), 0.0, 700.0, SIZE)
    banner = np.array([[440, 0], [515, 0], [515, 110], [440, 110]], float)
    clip = render_clip(scene_joints(), tmp_path_factory.mktemp("track") / "jacks.mp4", camera=cam,
                       fps=FPS, occluders=[banner], seed=3)
    # the scene is what the tests below rely on
    assert clip.num_frames == FRAMES and clip.size == SIZE
    assert not (clip.visible & ~clip.in_frame).any()
    assert clip.visible[0].all()
    assert clip.in_frame[:61, J["l_wrist"]].all() and (~clip.in_frame[61:, J["l_wrist"]]).sum() >= 4
    hidden = np.flatnonzero(~clip.visible[:, J["r_wrist"]])
    assert len(hidden) >= 5 and hidden[0] > 10 and hidden[-1] < 50  # hidden by the banner ...
    assert clip.visible[hidden[-1] + 1:, J["r_wrist"]].all()         # ... and seen again
    return clip


def keyframes(clip, frames) -> list[Keyframe]:
    return [Keyframe(f, {n: clip.point(f, n) for n in CUE_JOINT_NAMES if clip.visible[f, J[n]]})
            for f in frames]


def errors(cue: Cue, clip) -> np.ndarray:
    return np.linalg.norm(cue.joints - clip.joints[: cue.num_frames], axis=-1)


@pytest.fixture(scope="module")
def tracked_2kf(scene):
    return track_keypoints(scene.path, keyframes(scene, [0, 60]), return_stats=True)


@pytest.fixture(scope="module")
def tracked_1kf(scene):
    return track_keypoints(scene.path, keyframes(scene, [0]), return_stats=True)


# ---- accuracy ---------------------------------------------------------------------------------

def test_accuracy_on_valid_points(scene, tracked_2kf):
    cue, stats = tracked_2kf
    assert isinstance(cue, Cue) and isinstance(stats, TrackStats)
    assert cue.num_frames == FRAMES and cue.fps == FPS and cue.size == SIZE
    err = errors(cue, scene)[cue.mask]
    median, within5 = float(np.median(err)), float((err < 5).mean())
    print(f"\nsynthetic 2 keyframes: median {median:.2f} px, mean {err.mean():.2f} px, "
          f"{100 * within5:.1f}% within 5 px, max {err.max():.1f} px, "
          f"{100 * cue.mask[scene.visible].mean():.1f}% of visible joints valid, {stats.fps:.0f} fps")
    assert median < 1.5
    assert within5 >= 0.9
    # hardly any point is carried far from the truth (known limit of the patch tracker: the
    # backward track of the right wrist follows the banner's edge for a few frames, ~1% here; since
    # the combination prefers a confident track to a masked joint, 4 more frames of it where the
    # forward track turns weak behind the banner are reported from the wrong backward one: 13)
    assert (err >= 15.0).sum() <= 14
    # and it does not get there by masking everything: most visible joints are tracked
    assert cue.mask[scene.visible].mean() >= 0.85
    for name in ("root", "head", "l_knee", "l_ankle", "r_knee", "r_ankle", "l_elbow"):
        assert cue.mask[:, J[name]].mean() >= 0.9, name
    assert stats.given == CUE_JOINT_NAMES and stats.keyframes == 2 and stats.buffer == "memory"
    assert stats.valid_share["root"] == pytest.approx(cue.mask[:, 0].mean())
    # a confidence per joint and frame: 0 where masked, 1 on the keyframes
    assert stats.confidence.shape == cue.mask.shape and stats.method == "patch"
    assert (stats.confidence[~cue.mask] == 0).all() and (stats.confidence[cue.mask] > 0).all()
    assert (stats.confidence[[0, 60]][cue.mask[[0, 60]]] == 1).all()


def test_keyframes_are_output_exactly(scene, tracked_2kf):
    cue, _ = tracked_2kf
    for f in (0, 60):
        for n in CUE_JOINT_NAMES:
            if scene.visible[f, J[n]]:
                assert cue.mask[f, J[n]]
                np.testing.assert_allclose(cue.joints[f, J[n]], scene.point(f, n), atol=1e-4)


# ---- occlusion and leaving the frame: masked, never fabricated ---------------------------------

def test_out_of_frame_and_occluded_points_are_masked(scene, tracked_1kf, tracked_2kf):
    for cue, _ in (tracked_1kf, tracked_2kf):
        assert not (cue.mask & ~scene.in_frame).any()          # never outside the image
        assert (cue.mask & ~scene.visible).sum() <= 10         # hardly ever while hidden (of 900)
    assert (errors(tracked_2kf[0], scene)[tracked_2kf[0].mask] >= 15.0).sum() <= 14  # 13: test_accuracy_on_valid_points
    # known limit: from one keyframe, the right wrist re-acquired at the banner's edge can stay
    # there a while (about 40 of 870 joint-frames)
    assert (errors(tracked_1kf[0], scene)[tracked_1kf[0].mask] >= 15.0).mean() <= 0.06


def test_lost_points_are_masked_and_recovered(scene, tracked_1kf, tracked_2kf):
    cue1, stats1 = tracked_1kf
    cue2, _ = tracked_2kf
    wrist = J["r_wrist"]
    hidden = np.flatnonzero(~scene.visible[:, wrist])
    # the right wrist goes behind the banner: masked while hidden, and with the single keyframe
    # re-acquired when it comes out again (the patch tracker)
    assert cue1.mask[:hidden[0] - 3, wrist].all()
    assert cue1.mask[hidden, wrist].sum() <= 3
    assert stats1.lost["r_wrist"] >= 1 and stats1.recovered["r_wrist"] >= 1
    assert cue1.mask[hidden[-1] + 1:, wrist].any()
    # the single-pixel tracker of issue 5 never recovers: once lost, it stays lost
    old = track_keypoints(scene.path, keyframes(scene, [0]), params=TrackerParams(method="point"))
    assert not old.mask[hidden[0]:, wrist].any()
    # the keyframe at 60 re-anchors it, and its backward track recovers the frames back to the
    # end of the occlusion
    back = cue2.mask[hidden[-1] + 1:61, wrist]
    assert len(back) >= 10 and back[2:].all()
    e = errors(cue2, scene)[hidden[-1] + 1:61, wrist][back]
    assert np.median(e) < 2.0 and e.max() < 15.0
    # the left wrist leaves the image after the last keyframe: tracked until then, masked after
    gone = int(np.flatnonzero(~scene.in_frame[:, J["l_wrist"]])[0])
    assert cue2.mask[60:gone - 3, J["l_wrist"]].all()
    assert not cue2.mask[gone:, J["l_wrist"]].any()


def test_the_appearance_test_is_what_stops_drift_onto_the_banner(scene, tracked_2kf):
    """Without it, LK follows the right wrist onto the banner (valid while hidden, far off):
    the checks above are not passed by accident."""
    off = TrackerParams(ncc_threshold=None, ncc_drop=None)
    cue = track_keypoints(scene.path, keyframes(scene, [0, 60]), params=off)
    bad = (cue.mask & ~scene.visible).sum() + (errors(cue, scene)[cue.mask] >= 15.0).sum()
    good = (tracked_2kf[0].mask & ~scene.visible).sum() + (errors(tracked_2kf[0], scene)[tracked_2kf[0].mask] >= 15.0).sum()
    assert bad > good + 5


# ---- stride, off-grid keyframes, downscaling, the disk buffer ---------------------------------

def test_stride_and_off_grid_keyframe(scene):
    cue, stats = track_keypoints(scene.path, keyframes(scene, [0, 61]), stride=2, return_stats=True)
    assert cue.fps == FPS / 2 and cue.num_frames == FRAMES // 2 and stats.num_frames == FRAMES // 2
    err = np.linalg.norm(cue.joints - scene.joints[::2], axis=-1)
    assert not (cue.mask & ~scene.in_frame[::2]).any()
    assert float(np.median(err[cue.mask])) < 1.5
    assert cue.mask[30:32, J["root"]].all()        # frames 60 and 62, next to the keyframe at 61
    assert err[30:32, J["root"]].max() < 2.0


def test_disk_buffer_gives_the_same_cue(scene, tracked_2kf):
    cue, stats = track_keypoints(scene.path, keyframes(scene, [0, 60]), params=TrackerParams(buffer_mb=0),
                                 return_stats=True)
    assert stats.buffer == "disk"
    np.testing.assert_array_equal(cue.mask, tracked_2kf[0].mask)
    np.testing.assert_array_equal(cue.joints, tracked_2kf[0].joints)


def test_downscaled_tracking_maps_back_to_original_pixels(tmp_path):
    joints = procedural_figure(20, FPS)
    cam = look_at_camera(np.array([0.0, 1.0, 3.6]), np.array([0.0, 0.95, 0.0]), 0.0, 1000.0, (1280, 720))
    clip = render_clip(joints, tmp_path / "hd.mp4", camera=cam, size=(1280, 720), fps=FPS)
    cue, stats = track_keypoints(clip.path, keyframes(clip, [0]), return_stats=True)
    assert stats.scale == pytest.approx(480 / 720, abs=1e-3)   # tracked at 853x480
    assert cue.size == (1280, 720)
    err = errors(cue, clip)[cue.mask]
    assert cue.mask[:, J["root"]].all() and float(np.median(err)) < 2.0


def test_blending_weights_and_disagreement():
    frames = [0, 5, 10]
    kfs = [Keyframe(0, {"root": (0.5, 0.5)}), Keyframe(10, {"root": (10.5, 0.5)})]
    fwd = np.zeros((3, 10, 2)); bwd = np.zeros((3, 10, 2))  # noqa: E702
    fwd_ok = np.zeros((3, 10), bool); bwd_ok = np.zeros((3, 10), bool)  # noqa: E702
    fwd[:, 0] = [[0, 0], [2, 0], [4, 0]]; bwd[:, 0] = [[6, 0], [6, 0], [10, 0]]  # noqa: E702
    fwd_ok[:, 0] = bwd_ok[:, 0] = True
    out, mask = combine_tracks(frames, kfs, {"fwd": (fwd, fwd_ok), "bwd": (bwd, bwd_ok)}, 8.0, 1.0, 1.0)
    assert mask[:, 0].all() and not mask[:, 1:].any()
    assert out[0, 0].tolist() == [0.5, 0.5] and out[2, 0].tolist() == [10.5, 0.5]  # keyframes exact
    assert out[1, 0, 0] == pytest.approx(0.5 * 2 + 0.5 * 6 + 0.5)                   # halfway: 50/50
    bwd[1, 0] = [12, 0]                                                             # 10 px apart
    out, _ = combine_tracks(frames, kfs, {"fwd": (fwd, fwd_ok), "bwd": (bwd, bwd_ok)}, 8.0, 1.0, 1.0)
    assert out[1, 0, 0] == pytest.approx(2.5)   # tie in distance: the forward track alone
    bwd_ok[1, 0] = False
    out, mask = combine_tracks(frames, kfs, {"fwd": (fwd, fwd_ok), "bwd": (bwd, bwd_ok)}, 8.0, 1.0, 1.0)
    assert mask[1, 0] and out[1, 0, 0] == pytest.approx(2.5)
    fwd_ok[1, 0] = False
    _, mask = combine_tracks(frames, kfs, {"fwd": (fwd, fwd_ok), "bwd": (bwd, bwd_ok)}, 8.0, 1.0, 1.0)
    assert not mask[1, 0]                       # neither track: masked, not interpolated


def _two_tracks(n: int = 11):
    """A root between keyframes 0 and ``n - 1`` (truth x = t, y = 0; tracking px = original px - 0.5)."""
    frames = list(range(n))
    kfs = [Keyframe(0, {"root": (0.5, 0.5)}), Keyframe(n - 1, {"root": (n - 0.5, 0.5)})]
    truth = np.stack([np.arange(n, dtype=float), np.zeros(n)], axis=1)
    fwd, bwd = np.zeros((n, 10, 2)), np.zeros((n, 10, 2))
    fwd[:, 0] = bwd[:, 0] = truth
    ok = np.zeros((n, 10), bool)
    ok[:, 0] = True
    arrive = {d: (np.zeros((n, 10, 2)), np.zeros((n, 10), bool)) for d in ("fwd", "bwd")}
    return frames, kfs, truth, fwd, bwd, ok, arrive


def test_switch_where_forward_and_backward_tracks_agree():
    """The forward track jumps onto a distractor after frame 2 and stays there; the backward track is
    right from frame 2 on (they meet there): halfway blending keeps the wrong forward track on frames
    3-5, the agreement switch uses the backward one from the frame where the two met."""
    frames, kfs, truth, fwd, bwd, ok, arrive = _two_tracks()
    fwd[3:, 0, 1] += 40.0     # forward: on the distractor from frame 3 on
    bwd[:2, 0, 1] -= 40.0     # backward: lost its way before frame 2
    tracks = {"fwd": (fwd, ok), "bwd": (bwd, ok)}
    old, _ = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0)
    assert old[3:6, 0, 1] == pytest.approx(40.5)                 # halfway: the nearer (forward) track, wrong
    out, mask = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, arrive=arrive)
    assert mask[:, 0].all()
    assert out[1:10, 0] == pytest.approx(truth[1:10] + 0.5)      # right on every frame
    # tracks that never meet say nothing of where either went wrong: halfway, as before
    fwd[2, 0, 1] += 40.0
    bwd[2, 0, 1] -= 40.0
    out, _ = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, arrive=arrive)
    assert out[3:6, 0, 1] == pytest.approx(40.5) and out[6:10, 0] == pytest.approx(truth[6:10] + 0.5)
    # ... unless one of them arrives on the other keyframe where the user clicked: that one is right all along
    (ab, ab_ok) = arrive["bwd"]
    ab[0, 0], ab_ok[0, 0] = truth[0], True
    fwd[:, 0] = truth + [0.0, 40.0]
    fwd[0, 0] = truth[0]
    bwd[:, 0] = truth
    out, _ = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, arrive=arrive)
    assert out[1:10, 0] == pytest.approx(truth[1:10] + 0.5)


def test_combined_confidence_from_agreement():
    """Two tracks from two keyframes that meet are evidence of their own (confidence >= 0.6 x (1 -
    distance / disagreement)); where they disagree and the chosen one is below ``min_conf``, the
    confident other one is used instead of masking the joint."""
    frames, kfs, truth, fwd, bwd, ok, _ = _two_tracks()
    cf, cb = np.zeros((11, 10)), np.zeros((11, 10))
    cf[:, 0] = cb[:, 0] = 0.05
    cf[[0, 10], 0] = cb[[0, 10], 0] = 1.0
    bwd[3, 0, 0] += 4.0       # 4 px apart: half the disagreement
    tracks = {"fwd": (fwd, ok, cf), "bwd": (bwd, ok, cb)}
    _, _, conf0 = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, return_conf=True)
    assert conf0[5, 0] == pytest.approx(0.05)                       # without min_conf: the blend
    _, _, conf = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, return_conf=True, min_conf=0.1)
    assert conf[5, 0] == pytest.approx(0.6) and conf[3, 0] == pytest.approx(0.3)
    bwd[3, 0, 0] += 20.0      # apart; the nearer (forward) track is not confident, the backward one is
    cb[3, 0] = 0.9
    out0, _, conf0 = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, return_conf=True)
    out, _, conf = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, return_conf=True, min_conf=0.1)
    assert conf0[3, 0] == pytest.approx(0.05) and out0[3, 0, 0] == pytest.approx(3.5)
    assert conf[3, 0] == pytest.approx(0.9) and out[3, 0, 0] == pytest.approx(27.5)


def test_drift_corrected_blend_of_tracks_that_never_meet():
    """Both tracks follow the true motion but drift linearly (a smooth surface sliding under the patch):
    the forward one ends 30 px below the second click, the backward one 30 px above the first. They never
    meet (30 px apart everywhere), so the nearer keyframe's track alone is up to 15 px off and jumps 30 px
    halfway; with each track's drift taken out they coincide with the truth. A jump onto a distractor is
    not a drift: the corrected tracks disagree there and the old rule stays."""
    frames, kfs, truth, fwd, bwd, ok, arrive = _two_tracks()
    t = np.arange(11, dtype=float)
    fwd[:, 0, 1] += 3.0 * t             # 0 on frame 0, 30 on frame 10
    bwd[:, 0, 1] -= 3.0 * (10 - t)      # -30 on frame 0, 0 on frame 10
    (af, af_ok), (ab, ab_ok) = arrive["fwd"], arrive["bwd"]
    af[10, 0], af_ok[10, 0] = fwd[10, 0], True   # where each arrived on the other keyframe
    ab[0, 0], ab_ok[0, 0] = bwd[0, 0], True
    fwd[10, 0], bwd[0, 0] = truth[10], truth[0]  # ... before it was re-anchored on the click
    cf = np.where(ok, 0.05, 0.0)
    cf[[0, 10], 0] = 1.0
    tracks = {"fwd": (fwd, ok, cf), "bwd": (bwd, ok, cf.copy())}
    old, _ = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, arrive=arrive, min_conf=0.1)
    assert old[5, 0, 1] == pytest.approx(15.5) and old[6, 0, 1] == pytest.approx(-11.5)   # the jump halfway
    out, mask, conf = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, return_conf=True, arrive=arrive,
                               min_conf=0.1, drift=True)
    assert mask[:, 0].all() and out[:, 0] == pytest.approx(truth + 0.5)
    assert conf[1:10, 0] == pytest.approx(0.6)             # two tracks that agree, as for raw agreement
    # not a drift: the forward track jumps 30 px on frame 5 (it arrives as far off as before)
    fwd[:, 0, 1] = np.where(t >= 5, 30.0, 0.0)
    out, _ = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, arrive=arrive, min_conf=0.1, drift=True)
    old, _ = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, arrive=arrive, min_conf=0.1)
    assert out[4:7, 0] == pytest.approx(old[4:7, 0])       # corrected tracks 12-15 px apart: unchanged
    # within the joint's feature patch they still count as agreeing (radius 16 px): the corrected blend
    out, _ = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, arrive=arrive, min_conf=0.1, drift=True,
                      radius=np.full(10, 16.0))
    assert not out[4:7, 0] == pytest.approx(old[4:7, 0])
    # tracks that meet somewhere (here: the backward one arrives on the first click): the agreement switch
    ab[0, 0] = truth[0]
    bwd[:, 0] = truth
    out, _ = combine_tracks(frames, kfs, tracks, 8.0, 1.0, 1.0, arrive=arrive, min_conf=0.1, drift=True,
                      radius=np.full(10, 16.0))
    assert out[1:10, 0] == pytest.approx(truth[1:10] + 0.5)


def test_gap_fill_on_a_rendered_clip_is_reported(scene):
    """With keyframes 2/3 s apart, the wrist hidden behind the banner is interpolated where it is lost
    between two keyframes (with gap_fill_seconds=None those entries stay masked), the stats mark
    exactly the filled entries, and extract_cue's report names their share and spans."""
    from anyact_runtime.vfe.router import extract_cue
    kfs = keyframes(scene, [0, 20, 40, 60])  # the right wrist is visible on all four
    cue, stats = track_keypoints(scene.path, kfs, return_stats=True)
    off, _ = track_keypoints(scene.path, kfs, return_stats=True, params=TrackerParams(gap_fill_seconds=None))
    filled = stats.interpolated
    assert filled.shape == cue.mask.shape and filled.any()
    assert not (filled & off.mask).any() and (cue.mask == (off.mask | filled)).all()
    assert (cue.joints[off.mask] == off.joints[off.mask]).all()      # nothing tracked was moved
    assert not filled[[0, 20, 40, 60]].any() and not filled[61:].any()   # only between two keyframes
    assert stats.valid_share["r_wrist"] > float(off.mask[:, J["r_wrist"]].mean())
    _, info = extract_cue(scene.path, keyframes_to_dict(kfs), allow_sparse=True)
    spans = info["interpolated_spans"]
    assert info["interpolated_share"] > 0 and spans
    for name, ss in spans.items():
        for a, b in ss:
            assert filled[a:b + 1, J[name]].all()


def test_lost_joint_is_placed_by_fresh_offsets_only():
    """A lost joint coasts with the joints it was last seen beside, but only by offsets seen lately
    (``offset_age``): a body changes shape, and an offset from long ago put a dog's head onto its hip
    on the walkway clip. With a stale offset it coasts with the body's motion instead."""
    from anyact_runtime.vfe.patch_tracker import PatchState, PatchTracker
    rng = np.random.default_rng(0)
    big = cv2.GaussianBlur(rng.integers(0, 255, (200, 260), dtype=np.uint8), (0, 0), 1.5)
    img0, img1 = big[:160, 30:250].copy(), big[:160, 27:247].copy()   # the scene moves 3 px right
    p = TrackerParams(reacquire=None, offset_age=10.0)
    for age, want in ((2.0, [100.0 + 3.0, 60.0]), (50.0, [40.0 + 3.0, 120.0])):
        lk = PatchTracker(p, img0.shape)
        state = PatchState(np.full(10, 8.0))
        for j, xy in ((0, (100.0, 80.0)), (1, (140.0, 80.0))):
            lk.anchor(state, j, img0, np.array(xy))
        state.coast[2] = [40.0, 120.0]       # lost, last seen here
        state.off[2, [0, 1]] = [[0.0, -20.0], [-40.0, -20.0]]
        state.off_age[2, [0, 1]] = age
        lk.step(img0, img1, state, 1.0)
        assert state.pts[0] == pytest.approx([103.0, 80.0], abs=0.3)
        assert state.coast[2] == pytest.approx(want, abs=0.5)
    lk.close()


@pytest.mark.data
def test_render_mocap_take(raw_takes, tmp_path):
    """The synthetic renderer also films a mocap take (ground truth = the pinhole projection)."""
    motion = Motion.load_bvh(raw_takes["dataset-2_walk_normal_001.bvh"]).slice(0, 24)
    joints = motion.resample(FPS).joints()
    cam = fit_camera(joints, SIZE, yaw_deg=30.0, follow=True)
    clip = render_motion(motion, tmp_path / "take.mp4", fps=FPS, camera=cam)
    assert clip.joints.shape == (joints.shape[0], 10, 2) and clip.path.exists()
    uv, _ = project(joints[:, list(CUE_JOINT_INDICES)], cam)
    np.testing.assert_allclose(clip.joints, uv, atol=1e-3)
    assert clip.in_frame.all() and not (clip.visible & ~clip.in_frame).any()
    assert clip.visible.mean() > 0.6   # side view: some joints hidden by the body
    cue = track_keypoints(clip.path, keyframes(clip, [0]))
    assert float(np.median(errors(cue, clip)[cue.mask])) < 1.5


# ---- errors -----------------------------------------------------------------------------------

def test_bad_keypoints_and_stride(scene):
    with pytest.raises(KeypointError, match="outside the frame"):
        track_keypoints(scene.path, [Keyframe(0, {"root": (900.0, 10.0)})])
    with pytest.raises(KeypointError, match="out of range"):
        track_keypoints(scene.path, {"frame": FRAMES, "points": {"root": [10, 10]}})
    with pytest.raises(VideoError, match="stride must be a positive integer"):
        track_keypoints(scene.path, keyframes(scene, [0]), stride=0)
    with pytest.raises(TypeError):
        track_keypoints(scene.path, [("root", 1, 2)])


# ---- a real clip ------------------------------------------------------------------------------

@pytest.mark.skipif(not DOG.exists(), reason="shared clips absent")
def test_real_dog_clip_smoke():
    # Points placed by hand on frame 0 (the dog faces right): rump, head, a front leg (as the
    # right arm) and a hind leg (as the right leg).
    points = {"root": [112, 205], "head": [220, 230], "r_elbow": [148, 280], "r_wrist": [156, 320],
              "r_knee": [116, 262], "r_ankle": [121, 294]}
    cue, stats = track_keypoints(DOG, {"frame": 0, "points": points}, return_stats=True)
    assert isinstance(cue, Cue)
    assert cue.num_frames == 296 and cue.fps == 30.0 and cue.size == (350, 370)
    assert cue.mask[0].sum() == 6 and not cue.mask[:, [2, 3, 6, 7]].any()
    np.testing.assert_allclose(cue.joints[0, J["head"]], [220, 230])
    valid = cue.joints[cue.mask]
    assert ((valid >= 0) & (valid <= [350, 370])).all()
    assert stats.valid_share["root"] > 0.9                   # the rump is followed (or estimated)
    steps = np.linalg.norm(np.diff(cue.joints[:, 0], axis=0), axis=1)[cue.mask[1:, 0] & cue.mask[:-1, 0]]
    assert steps.max() < 40                                  # no jumps
    strided = track_keypoints(DOG, {"frame": 0, "points": points}, stride=3)
    assert strided.num_frames == 99 and strided.fps == 10.0 and strided.mask[0].sum() == 6


# ---- issue 11: hard synthetic cases, the root fallback ------------------------------------------

@pytest.fixture(scope="module")
def hard(tmp_path_factory):
    from anyact_runtime.testing.tracking_cases import CASES, hard_case
    tmp = tmp_path_factory.mktemp("hard")
    return {name: hard_case(name, tmp / f"{name}.mp4", frames=45) for name in CASES}


@pytest.mark.parametrize("name,min_valid,min_within5", [
    ("fast", 0.6, 0.8), ("dark", 0.9, 0.5), ("blur", 0.7, 0.7), ("crossing", 0.65, 0.7)])
def test_hard_cases_patch_beats_point(hard, name, min_valid, min_within5):
    clip = hard[name]
    kf = keyframes(clip, [0])
    new = track_keypoints(clip.path, kf)
    old = track_keypoints(clip.path, kf, params=TrackerParams(method="point"))
    v_new, v_old = new.mask[clip.visible].mean(), old.mask[clip.visible].mean()
    err = errors(new, clip)[new.mask]
    print(f"\n{name}: valid share of visible joints {v_old:.2f} -> {v_new:.2f}, {100 * (err < 5).mean():.0f}% "
          f"within 5 px, median {np.median(err):.2f} px")
    assert v_new >= min_valid and v_new > v_old
    assert (err < 5).mean() >= min_within5 and np.median(err) < 3.0
    assert not (new.mask & ~clip.in_frame).any()


def test_root_fallback_unit():
    from anyact_runtime.vfe.root_fallback import root_fallback
    m = 20
    joints = np.zeros((m, 10, 2))
    joints[:, 0] = np.stack([np.arange(m) * 2.0, np.full(m, 50.0)], 1)       # root moves right
    joints[:, 1] = joints[:, 0] + [0, -30]                                   # head above it
    joints[:, 6] = joints[:, 0] + [5, 20]                                    # a knee below
    mask = np.zeros((m, 10), bool)
    mask[:, [1, 6]] = True
    mask[:8, 0] = True                                                       # root lost after 8
    mask[15:, 6] = False                                                     # the knee too, after 15
    conf = mask.astype(float)
    j2, m2, c2, est = root_fallback(joints, mask, conf, 20.0)
    assert est.tolist() == [False] * 8 + [True] * 12 and m2[:, 0].all()
    np.testing.assert_allclose(j2[8:, 0], joints[8:, 0], atol=1e-9)       # rigid offsets: exact
    assert (c2[est, 0] > 0).all() and (c2[est, 0] <= 0.5).all()
    none = mask.copy()
    none[10:, 1:] = False                                                    # nothing else valid
    _, m3, _, est3 = root_fallback(joints, none, none.astype(float), 20.0)
    assert not m3[10:, 0].any() and est3[8:10].all()


def test_root_fallback_keeps_frames_of_a_covered_root(tmp_path):
    """The hips pass behind a banner: the root is estimated from the other joints, so the cue's
    normalisation does not blank frames whose head and limbs are tracked."""
    from anyact_runtime.cue.cue import normalized
    joints = procedural_figure(45, FPS, sway_m=0.0)
    joints[..., 0] += 0.6 * (np.arange(45) / FPS)[:, None]
    cam = look_at_camera(np.array([0.45, 1.0, 3.4]), np.array([0.45, 0.95, 0.0]), 0.0, 700.0, SIZE)
    pole = np.array([[470, 230], [510, 230], [510, 290], [470, 290]], float)   # around the hips' path
    clip = render_clip(joints, tmp_path / "pole.mp4", camera=cam, fps=FPS, occluders=[pole], seed=5)
    assert (~clip.visible[:, J["root"]]).sum() >= 5
    cue, stats = track_keypoints(clip.path, keyframes(clip, [0]), return_stats=True)
    hid = ~clip.visible[:, J["root"]]
    assert stats.root_estimated[hid].mean() >= 0.5 and cue.mask[:, 0].all()
    est = stats.root_estimated
    err = np.linalg.norm(cue.joints[est, 0] - clip.joints[est, 0], axis=-1)
    assert np.median(err) < 8.0
    err = np.linalg.norm(cue.joints[hid, 0] - clip.joints[hid, 0], axis=-1)
    assert np.median(err) < 8.0
    nj, nm = normalized(cue)
    assert nm[:, 1].mean() >= 0.9     # the head survives the normalisation
    off = track_keypoints(clip.path, keyframes(clip, [0]), params=TrackerParams(root_fallback=False))
    assert not off.mask[hid, 0].all()
