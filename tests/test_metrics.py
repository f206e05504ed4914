"""Known-answer tests for anyact_runtime.geometry.metrics (numpy only)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from anyact_runtime.cue.cue import normalize_cue_array
from anyact_runtime.geometry import metrics as M
from anyact_runtime.geometry import views as V
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES, FOOT_JOINTS, JOINT_INDEX, NUM_JOINTS

FPS = 20.0
RUNTIME = Path(__file__).resolve().parents[1] / "runtime"


# ------------------------------------------------------------------------------------------
# builders
# ------------------------------------------------------------------------------------------

def still_pose(seed: int = 0, foot_y: float = 0.0) -> np.ndarray:
    """A (22, 3) constant pose: body joints random above the ground, toes at foot_y, ankles 7.5 cm higher."""
    rng = np.random.default_rng(seed)
    pose = rng.uniform([-0.4, 0.3, -0.3], [0.4, 1.7, 0.3], size=(NUM_JOINTS, 3))
    pose[[JOINT_INDEX["Toes_L"], JOINT_INDEX["Toes_R"]], 1] = foot_y
    pose[[JOINT_INDEX["Foot_L"], JOINT_INDEX["Foot_R"]], 1] = foot_y + 0.075
    assert sorted(FOOT_JOINTS) == sorted(JOINT_INDEX[n] for n in ("Foot_L", "Toes_L", "Foot_R", "Toes_R"))
    return pose


def dragged(speed: float, frames: int = 60, foot_y: float = 0.02, direction=(1.0, 0.0, 0.0)) -> np.ndarray:
    """The still pose translated rigidly at `speed` m/s along a horizontal direction."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    t = np.arange(frames) / FPS
    return still_pose(foot_y=foot_y)[None] + (speed * t)[:, None, None] * d


def moving_motion(seed: int, frames: int = 40) -> np.ndarray:
    """A random-ish smooth (F, 22, 3) motion: random pose + per-joint sinusoids + a drift."""
    rng = np.random.default_rng(seed)
    base = rng.normal(scale=0.4, size=(NUM_JOINTS, 3)) + [0.0, 1.0, 0.0]
    amp = rng.normal(scale=0.15, size=(NUM_JOINTS, 3))
    freq = rng.uniform(0.3, 1.5, size=(NUM_JOINTS, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(NUM_JOINTS, 3))
    t = (np.arange(frames) / FPS)[:, None, None]
    drift = t * np.array([0.5, 0.0, 0.3])
    return base + amp * np.sin(2 * np.pi * freq * t + phase) + drift


def cue_from(joints22: np.ndarray, yaw: float, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """A normalised 2D cue made by viewing a motion with the metric's own projection."""
    proj = V.orthographic_view_project(joints22[:, list(CUE_JOINT_INDICES)], yaw, pitch)
    return normalize_cue_array(proj, np.ones(proj.shape[:2], dtype=bool))


# ------------------------------------------------------------------------------------------
# view set and projection
# ------------------------------------------------------------------------------------------

def test_view_set_layout():
    v = M.JD_VIEWS
    assert v.shape == (100, 2) and v.dtype == np.float64
    assert not v.flags.writeable
    yaws = np.unique(np.round(np.degrees(v[:, 0]), 9))
    pitches = np.unique(np.round(np.degrees(v[:, 1]), 9))
    np.testing.assert_allclose(yaws, np.arange(20) * 18.0)
    np.testing.assert_allclose(pitches, [-10.0, 5.0, 20.0, 35.0, 50.0])
    # yaw-major, deterministic
    np.testing.assert_allclose(np.degrees(v[7]), [18.0, 20.0])
    np.testing.assert_array_equal(V.fixed_views(100), v)
    with pytest.raises(ValueError, match="100"):
        V.fixed_views(50)


def test_projection_conventions():
    pts = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])  # +x (left), up, front
    front = V.orthographic_view_project(pts, 0.0, 0.0)[0]
    # camera on +z sees the front: the character's left (+x) is image right; up is image -y
    np.testing.assert_allclose(front, [[1, 0], [0, -1], [0, 0]], atol=1e-12)
    side = V.orthographic_view_project(pts, np.pi / 2, 0.0)[0]
    # camera on +x (the character's left side): the character's front (+z) is image left
    np.testing.assert_allclose(side, [[0, 0], [0, -1], [-1, 0]], atol=1e-12)
    p = np.radians(30.0)
    above = V.orthographic_view_project(pts, 0.0, p)[0]
    # looking down: up shrinks by cos(p); the near (front) point moves down the image by sin(p)
    np.testing.assert_allclose(above, [[1, 0], [0, -np.cos(p)], [0, np.sin(p)]], atol=1e-12)
    # the batched projection agrees with the single-view one
    motion = moving_motion(3, 7)
    batched = V.orthographic_project_views(motion, M.JD_VIEWS[[0, 13, 99]])
    for k, (yaw, pitch) in enumerate(M.JD_VIEWS[[0, 13, 99]]):
        np.testing.assert_allclose(batched[k], V.orthographic_view_project(motion, yaw, pitch), atol=1e-12)


# ------------------------------------------------------------------------------------------
# jitter
# ------------------------------------------------------------------------------------------

def test_jitter_still_and_quadratic_are_zero():
    still = np.repeat(still_pose()[None], 30, axis=0)
    assert M.jitter(still, FPS) == 0.0
    t = (np.arange(50) / FPS)[:, None, None]
    quad = still_pose() + t * [0.3, -0.2, 1.0] + t**2 * [2.0, 0.5, -1.0]
    assert M.jitter(quad, FPS) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("fps", [20.0, 30.0])
def test_jitter_cubic_known_answer(fps):
    t = np.arange(40) / fps
    direction = np.array([0.6, 0.0, 0.8])  # unit
    cubic = still_pose()[None] + (t**3)[:, None, None] * direction
    assert M.jitter(cubic, fps) == pytest.approx(6.0, rel=1e-6)
    # jitter is linear in the cubic coefficient
    assert M.jitter(still_pose()[None] + (2 * t**3)[:, None, None] * direction, fps) == pytest.approx(12.0, rel=1e-6)


def test_jitter_detects_noise():
    rng = np.random.default_rng(0)
    noisy = np.repeat(still_pose()[None], 30, axis=0) + rng.normal(scale=0.01, size=(30, NUM_JOINTS, 3))
    assert M.jitter(noisy, FPS) > 10.0


# ------------------------------------------------------------------------------------------
# foot contact
# ------------------------------------------------------------------------------------------

def test_still_pose_has_no_skating_or_sliding():
    still = np.repeat(still_pose()[None], 40, axis=0)
    assert M.foot_skating_ratio(still, FPS) == 0.0
    assert M.foot_sliding_distance(still, FPS) == 0.0
    assert M.foot_floating(still, FPS) == 0.0


def test_planted_feet_dragged_fast_skate():
    motion = dragged(1.0, direction=(1.0, 0.0, 1.0))
    assert M.foot_skating_ratio(motion, FPS) >= 0.95
    assert M.foot_skating_ratio(motion, FPS) == 1.0  # odd-reflection smoothing keeps the edges linear
    assert M.foot_sliding_distance(motion, FPS) == pytest.approx(1.0, rel=1e-9)
    assert M.foot_sliding_distance(dragged(0.3), FPS) == pytest.approx(0.3, rel=1e-9)


def test_planted_feet_dragged_slowly_do_not_skate():
    assert M.foot_skating_ratio(dragged(0.3), FPS) == 0.0


def test_dragged_in_the_air_is_not_skating_but_floating():
    motion = dragged(1.0, foot_y=0.3)
    assert M.foot_skating_ratio(motion, FPS) == 0.0
    assert M.foot_sliding_distance(motion, FPS) == 0.0
    assert M.foot_floating(motion, FPS) == 1.0


def test_one_foot_skating_counts_and_fsd_averages_feet():
    motion = dragged(1.0)
    motion[:, [JOINT_INDEX["Foot_R"], JOINT_INDEX["Toes_R"]], 1] = 0.3  # right foot lifted
    assert M.foot_skating_ratio(motion, FPS) == 1.0
    assert M.foot_sliding_distance(motion, FPS) == pytest.approx(0.5, rel=1e-9)


def test_contact_uses_toe_height_in_both_frames():
    # a toe that is low only every other frame is never in contact over a frame pair
    motion = dragged(1.0)
    toes = [JOINT_INDEX["Toes_L"], JOINT_INDEX["Toes_R"]]
    motion[1::2, toes, 1] = 0.2
    assert M.foot_skating_ratio(motion, FPS, smooth=1) == 0.0
    assert M.foot_sliding_distance(motion, FPS, smooth=1) == 0.0
    # the ankle's height does not define contact: toes up, ankles down -> no contact
    flipped = dragged(1.0)
    ankles = [JOINT_INDEX["Foot_L"], JOINT_INDEX["Foot_R"]]
    flipped[:, toes, 1], flipped[:, ankles, 1] = 0.12, 0.01
    assert M.foot_skating_ratio(flipped, FPS) == 0.0
    # ... while the toes alone (ankles high) do
    assert M.foot_skating_ratio(dragged(1.0), FPS) == 1.0


def test_foot_speed_is_that_of_the_ankle_toe_midpoint():
    # ankles fixed, toes sliding at 1.2 m/s: the foot centre moves at 0.6 m/s
    motion = np.repeat(still_pose(foot_y=0.02)[None], 40, axis=0)
    toes = [JOINT_INDEX["Toes_L"], JOINT_INDEX["Toes_R"]]
    motion[:, toes, 2] += (1.2 * np.arange(40) / FPS)[:, None]
    assert M.foot_skating_ratio(motion, FPS) == 1.0
    assert M.foot_skating_ratio(motion, FPS, speed_thresh=0.7) == 0.0
    assert M.foot_sliding_distance(motion, FPS) == pytest.approx(0.6, rel=1e-9)


def test_fsr_is_share_of_frame_pairs():
    # feet planted for the first half, then moving at 1 m/s: about half the pairs skate
    frames = 81
    t = np.arange(frames) / FPS
    x = np.where(t < 2.0, 0.0, t - 2.0)
    motion = still_pose(foot_y=0.01)[None] + x[:, None, None] * [1.0, 0.0, 0.0]
    fsr = M.foot_skating_ratio(motion, FPS)
    assert 0.45 <= fsr <= 0.55
    assert M.foot_skating_ratio(motion, FPS, smooth=1) == pytest.approx(40 / 80)


def test_foot_floating():
    hover = np.repeat(still_pose(foot_y=0.3)[None], 20, axis=0)
    assert M.foot_floating(hover, FPS) == 1.0
    ground = np.repeat(still_pose(foot_y=0.0)[None], 20, axis=0)
    assert M.foot_floating(ground, FPS) == 0.0
    # one toe down is enough to be grounded
    one_down = hover.copy()
    one_down[:, JOINT_INDEX["Toes_L"], 1] = 0.04
    assert M.foot_floating(one_down, FPS) == 0.0
    # within the tolerance band (0.05 .. 0.10 m) still counts as grounded; above it floats
    assert M.foot_floating(np.repeat(still_pose(foot_y=0.08)[None], 20, axis=0), FPS) == 0.0
    assert M.foot_floating(np.repeat(still_pose(foot_y=0.11)[None], 20, axis=0), FPS) == 1.0
    assert M.foot_floating(np.repeat(still_pose(foot_y=0.08)[None], 20, axis=0), FPS, tolerance=0.0) == 1.0
    # half the frames hovering
    half = ground.copy()
    half[:10] = hover[:10]
    assert M.foot_floating(half, FPS) == 0.5


def test_smooth_preserves_linear_and_constant():
    t = np.arange(12, dtype=float)[:, None]
    lin = 3.0 + 0.7 * t
    np.testing.assert_allclose(M._smooth(lin, 5), lin, atol=1e-12)
    np.testing.assert_allclose(M._smooth(np.full((9, 2), 4.2), 7), 4.2, atol=1e-12)
    spike = np.zeros((11, 1))
    spike[5] = 5.0
    np.testing.assert_allclose(M._smooth(spike, 5)[3:8, 0], 1.0)


# ------------------------------------------------------------------------------------------
# JD / JD-Min
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("view", [0, 37, 64, 99])
def test_jd_min_recovers_the_generating_view(view):
    motion = moving_motion(1)
    cue, mask = cue_from(motion, *M.JD_VIEWS[view])
    value, best = M.jd_min(motion, cue, mask)
    assert value < 1e-5
    assert best == view
    assert isinstance(value, float) and isinstance(best, int)


def test_jd_min_separates_a_different_motion():
    motion = moving_motion(1)
    cue, mask = cue_from(motion, *M.JD_VIEWS[37])
    other, _ = M.jd_min(moving_motion(2), cue, mask)
    swapped = motion.copy()
    arms_l = [JOINT_INDEX[n] for n in ("UpperArm_L", "LowerArm_L", "Hand_L")]
    arms_r = [JOINT_INDEX[n] for n in ("UpperArm_R", "LowerArm_R", "Hand_R")]
    swapped[:, arms_l + arms_r] = motion[:, arms_r + arms_l]
    swapped_value, _ = M.jd_min(swapped, cue, mask)
    assert other > 0.1
    assert swapped_value > 0.1
    # a view between two grid views (9 deg yaw, 7.5 deg pitch off) is still close
    between_cue, between_mask = cue_from(motion, np.radians(18 * 7 + 9.0), np.radians(27.5))
    between, best = M.jd_min(motion, between_cue, between_mask)
    other_between, _ = M.jd_min(moving_motion(2), between_cue, between_mask)
    assert 1e-5 < between < 0.5 * min(other, other_between)
    assert M.JD_VIEWS[best][1] in np.radians([20.0, 35.0])


def test_jd_min_matches_jd_per_view():
    motion = moving_motion(4)
    cue, mask = cue_from(motion, *M.JD_VIEWS[12])
    mask = mask.copy()
    mask[3, 5] = False  # a masked joint
    mask[7, 0] = False  # a frame with its root masked
    sparse = motion[:, list(CUE_JOINT_INDICES)]
    per_view = np.array([M.jd(sparse, cue, mask, yaw, pitch) for yaw, pitch in M.JD_VIEWS])
    ncue, nvalid = M._check_cue(cue, mask, motion.shape[0])
    np.testing.assert_allclose(M._jd_all_views(sparse, ncue, nvalid, M.JD_VIEWS), per_view, atol=1e-5)
    value, best = M.jd_min(motion, cue, mask)
    assert best == int(np.argmin(per_view))
    assert value == pytest.approx(per_view.min(), abs=1e-5)
    # custom view sets are honoured
    value2, best2 = M.jd_min(motion, cue, mask, views=M.JD_VIEWS[[40, 12]])
    assert best2 == 1 and value2 == pytest.approx(value, abs=1e-9)


def test_jd_ignores_masked_joints_and_accepts_raw_pixel_cues():
    motion = moving_motion(5)
    sparse = motion[:, list(CUE_JOINT_INDICES)]
    yaw, pitch = M.JD_VIEWS[55]
    pixels = V.orthographic_view_project(sparse, yaw, pitch) * 400.0 + [320.0, 240.0]  # raw pixel-like cue
    mask = np.ones(pixels.shape[:2], dtype=bool)
    assert M.jd(sparse, pixels, mask, yaw, pitch) < 1e-5
    # garbage at masked joints (even NaN) does not matter: both sides are scaled over the
    # cue's valid joints, so a perfect match stays 0 — also with a whole part missing
    corrupted = pixels.copy()
    corrupted[::4, 3] = np.nan
    mask[::4, 3] = False
    assert M.jd(sparse, corrupted, mask, yaw, pitch) < 1e-5
    mask[:, 4:6] = False  # the right arm never seen
    assert M.jd(sparse, corrupted, mask, yaw, pitch) < 1e-5
    assert M.jd_min(motion, corrupted, mask)[0] < 1e-5
    # the root is excluded: JD is a mean over the 9 non-root joints. Swapping two non-root cue
    # joints keeps the cue's scale, so only those two joints differ, each by ||c2 - c4||.
    cue, m = cue_from(motion, yaw, pitch)
    swapped = cue.copy()
    swapped[:, [2, 4]] = cue[:, [4, 2]]
    expected = 2.0 * np.linalg.norm(cue[:, 2] - cue[:, 4], axis=-1).mean() / 9.0
    assert expected > 0.05
    assert M.jd(sparse, swapped, m, yaw, pitch) == pytest.approx(expected, abs=1e-5)


# ------------------------------------------------------------------------------------------
# compute_metrics
# ------------------------------------------------------------------------------------------

def test_compute_metrics_json_and_keys():
    motion = moving_motion(6)
    out = M.compute_metrics(motion, FPS)
    assert set(out) == {"jitter", "fsr", "ffl", "fsd"}
    cue, mask = cue_from(motion, *M.JD_VIEWS[21])
    full = M.compute_metrics(motion, FPS, cue, mask)
    assert set(full) == {"jitter", "fsr", "ffl", "fsd", "jd_min", "jd_min_view"}
    assert all(type(v) is float for k, v in full.items() if k != "jd_min_view")
    assert type(full["jd_min_view"]) is int and full["jd_min_view"] == 21
    assert full["jd_min"] < 1e-5
    assert json.loads(json.dumps(full)) == full
    assert M.compute_metrics(motion, FPS, cue)["jd_min_view"] == 21  # mask defaults to all-valid


# ------------------------------------------------------------------------------------------
# bad inputs
# ------------------------------------------------------------------------------------------

def test_length_mismatch_names_both_lengths():
    motion = moving_motion(1, frames=40)
    cue, mask = cue_from(moving_motion(1, frames=30), 0.0, 0.0)
    with pytest.raises(ValueError, match=r"40 frames.*30"):
        M.jd_min(motion, cue, mask)
    with pytest.raises(ValueError, match=r"40 frames.*30"):
        M.compute_metrics(motion, FPS, cue, mask)


def test_nan_inputs_raise():
    motion = moving_motion(1)
    motion[5, 3, 1] = np.nan
    for fn in (M.jitter, M.foot_skating_ratio, M.foot_floating, M.foot_sliding_distance, M.compute_metrics):
        with pytest.raises(ValueError, match="non-finite"):
            fn(motion, FPS)
    good = moving_motion(1)
    cue, mask = cue_from(good, 0.0, 0.0)
    with pytest.raises(ValueError, match="non-finite"):
        M.jd_min(motion, cue, mask)
    bad_cue = cue.astype(np.float64)
    bad_cue[2, 4] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        M.jd_min(good, bad_cue, mask)


@pytest.mark.parametrize(
    "shape", [(40, 21, 3), (40, 22, 2), (40, 22), (22, 3)],
)
def test_wrong_motion_shapes_raise(shape):
    with pytest.raises(ValueError, match="shape"):
        M.foot_skating_ratio(np.zeros(shape), FPS)
    with pytest.raises(ValueError, match="shape"):
        M.compute_metrics(np.zeros(shape), FPS)


def test_wrong_cue_and_view_shapes_raise():
    motion = moving_motion(1)
    cue, mask = cue_from(motion, 0.0, 0.0)
    with pytest.raises(ValueError, match="cue_joints must have shape"):
        M.jd_min(motion, cue[:, :9], mask)
    with pytest.raises(ValueError, match="cue_joints must have shape"):
        M.jd_min(motion, np.concatenate([cue, cue[..., :1]], axis=-1), mask)
    with pytest.raises(ValueError, match="cue_mask must have shape"):
        M.jd_min(motion, cue, mask[:, :5])
    with pytest.raises(ValueError, match="views must have shape"):
        M.jd_min(motion, cue, mask, views=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="sparse3d must have shape"):
        M.jd(motion, cue, mask, 0.0, 0.0)
    with pytest.raises(ValueError, match="cue_mask was given without"):
        M.compute_metrics(motion, FPS, None, mask)
    with pytest.raises(ValueError, match="no valid non-root joint"):
        M.jd_min(motion, cue, np.zeros_like(mask))


def test_too_few_frames_raise():
    with pytest.raises(ValueError, match="at least 4 frames, got 3"):
        M.jitter(np.zeros((3, 22, 3)), FPS)
    with pytest.raises(ValueError, match="at least 5 frames, got 4"):
        M.foot_skating_ratio(np.zeros((4, 22, 3)), FPS)
    with pytest.raises(ValueError, match="at least 2 frames, got 1"):
        M.foot_sliding_distance(np.zeros((1, 22, 3)), FPS, smooth=1)
    with pytest.raises(ValueError, match="at least 5 frames"):
        M.compute_metrics(np.zeros((4, 22, 3)), FPS)
    with pytest.raises(ValueError, match="at least 1 frames, got 0"):
        M.foot_floating(np.zeros((0, 22, 3)), FPS)


def test_bad_parameters_raise():
    motion = dragged(1.0)
    for fps in (0.0, -20.0, float("nan"), "20", True):
        with pytest.raises(ValueError, match="fps"):
            M.jitter(motion, fps)
    for smooth in (0, 4, 2.0, -1):
        with pytest.raises(ValueError, match="smooth"):
            M.foot_skating_ratio(motion, FPS, smooth=smooth)
    with pytest.raises(ValueError, match="height_thresh"):
        M.foot_sliding_distance(motion, FPS, height_thresh=0.0)


def test_runtime_metrics_do_not_import_torch():
    code = "import sys, anyact_runtime.geometry.metrics; assert 'torch' not in sys.modules, 'torch imported'"
    env = {"PYTHONPATH": str(RUNTIME)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)


def test_dominant_frequency_known_answer():
    fps = 20.0
    t = np.arange(200) / fps
    sig = np.stack([np.sin(2 * np.pi * 1.5 * t), 0.3 * np.cos(2 * np.pi * 1.5 * t + 1)], 1)
    assert M.dominant_frequency(sig, fps) == pytest.approx(1.5, abs=0.03)
    noisy = sig + 0.2 * np.random.default_rng(0).normal(size=sig.shape)
    assert M.dominant_frequency(noisy, fps) == pytest.approx(1.5, abs=0.05)
    with pytest.raises(ValueError, match="too short"):
        M.dominant_frequency(sig[:20], fps)


def test_band_power_share_known_answers():
    fps, t = 20.0, np.arange(320) / 20.0
    beat, slow = np.sin(2 * np.pi * 2.0 * t), np.sin(2 * np.pi * 0.5 * t + 0.3)
    assert M.band_power_share(beat, fps, 2.0) > 0.95
    assert M.band_power_share(slow, fps, 2.0) < 0.01  # no power at the beat
    # equal amplitudes: half the power each; the beat at a fifth of the amplitude: ~1/26 of it
    assert M.band_power_share(np.stack([beat, slow], 1), fps, 2.0) == pytest.approx(0.5, abs=0.03)
    assert M.band_power_share(0.2 * beat + slow, fps, 2.0) == pytest.approx(0.04 / 1.04, abs=0.01)
    assert M.band_power_share(np.zeros(320), fps, 2.0) == 0.0
    with pytest.raises(ValueError, match="must lie in"):
        M.band_power_share(beat, fps, 9.0)
    with pytest.raises(ValueError, match="too short"):
        M.band_power_share(beat[:20], fps, 2.0)


def test_root_relative_mpjpe_known_answers():
    rng = np.random.default_rng(0)
    ref = rng.normal(size=(7, 22, 3))
    assert M.root_relative_mpjpe(ref, ref) == 0.0
    assert M.root_relative_mpjpe(ref + np.array([0.3, -1.0, 2.0]), ref) == pytest.approx(0.0, abs=1e-9)  # the whole body moved
    moved = ref.copy()
    moved[:, 5, 0] += 0.01  # one joint (not the hips) 1 cm off in every frame
    assert M.root_relative_mpjpe(moved, ref) == pytest.approx(10.0 / 22)
    with pytest.raises(ValueError, match="same shape"):
        M.root_relative_mpjpe(ref[:5], ref)
    with pytest.raises(ValueError, match="non-finite"):
        M.root_relative_mpjpe(np.full_like(ref, np.nan), ref)
