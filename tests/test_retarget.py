"""Retargeting onto the 22-joint skeleton: identity on a Bandai take, bone lengths, grounded feet and
trajectory agreement on CMU and HDM05 takes, the known answer on a synthetic rig, clear errors."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.motion import Motion
from anyact_runtime.motion.rotations import euler_to_matrix, rotation_between
from anyact_training.data.asf_amc import read_asf_amc
from anyact_training.data.mocap_readers import SourceTake, read_bvh_take
from anyact_training.data.retarget import (
    ASF31_RIG,
    CC_BASE_RIG,
    FOOT_CONTACT_HEIGHT,
    RIGS,
    TARGET_LEG,
    TARGET_REST,
    TOES_CONTACT_HEIGHT,
    RetargetError,
    RigMap,
    ground,
    leg_length,
    retarget,
)

from .test_mocap_readers import hdm05_pairs  # noqa: F401  (fixture)

pytestmark = pytest.mark.torch

ROOT = Path(__file__).resolve().parents[1]
CMU = ROOT / "data" / "raw" / "cmu" / "All_BVH" / "subjects"


def _need(path: Path) -> Path:
    if not path.exists():
        msg = f"{path} missing: run `make data` (it needs ../shared)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


def bone_lengths_ok(motion: Motion) -> float:
    """Worst deviation of FK bone lengths from the skeleton's offsets (metres)."""
    j = motion.joints()
    worst = 0.0
    for k, p in enumerate(sk.PARENTS):
        if p >= 0:
            got = np.linalg.norm(j[:, k] - j[:, p], axis=-1)
            worst = max(worst, float(np.abs(got - np.linalg.norm(sk.OFFSETS[k])).max()))
    return worst


def grounded_clearance(motion: Motion, share: float = 0.2) -> float:
    """Worst |height above contact height| of each foot in its slowest `share` of frames."""
    j = motion.joints()
    worst = 0.0
    for foot, toe in ((sk.JOINT_INDEX["Foot_L"], sk.JOINT_INDEX["Toes_L"]), (sk.JOINT_INDEX["Foot_R"], sk.JOINT_INDEX["Toes_R"])):
        speed = np.linalg.norm(np.gradient(j[:, toe], axis=0), axis=-1) * motion.fps
        slow = speed <= np.quantile(speed, share)
        clear = np.minimum(j[slow, foot, 1] - FOOT_CONTACT_HEIGHT, j[slow, toe, 1] - TOES_CONTACT_HEIGHT)
        worst = max(worst, float(np.abs(clear).max()))
    return worst


def lowest_foot_clearance(motion: Motion) -> float:
    """Worst |height above contact height| of the lowest foot joint in the frames where it is slow."""
    j = motion.joints()[:, list(sk.FOOT_JOINTS)]
    clear = j[..., 1] - np.array([FOOT_CONTACT_HEIGHT, TOES_CONTACT_HEIGHT] * 2)
    speed = np.linalg.norm(np.gradient(j, axis=0), axis=-1) * motion.fps
    k = clear.argmin(1)
    rows = np.arange(len(j))
    slow = speed[rows, k] < 0.3
    assert slow.mean() > 0.2
    return float(np.abs(clear[rows, k][slow]).max())


def correlations(motion: Motion, take: SourceTake, rig: RigMap) -> dict[str, tuple[float, float]]:
    """Per joint: (Pearson r, source rms) of Hips-relative trajectories, ours vs the source's mapped
    joint scaled by the leg ratio."""
    ours = motion.joints()
    _, wp = take.world()
    src = {n: take.index(s) for n, s in rig.joints.items()}
    scale = TARGET_LEG / leg_length(wp, src)
    h = sk.JOINT_INDEX["Hips"]
    out = {}
    for name in sk.JOINT_NAMES[2:]:
        a = ours[:, sk.JOINT_INDEX[name]] - ours[:, h]
        b = (wp[:, src[name]] - wp[:, src["Hips"]]) * scale
        a, b = a - a.mean(0), b - b.mean(0)
        out[name] = (float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum())), float(np.sqrt((b * b).sum(1).mean())))
    return out


@pytest.mark.data
def test_bandai_take_onto_itself_is_the_identity(raw_takes):
    for name in ("dataset-2_walk_normal_001.bvh", "dataset-2_run_active_012.bvh", "dataset-1_kick_normal_001.bvh"):
        path = raw_takes[name]
        take = read_bvh_take(path)
        motion = retarget(take)  # the Bandai names pick the identity map
        ref = Motion.load_bvh(path)
        assert motion.fps == ref.fps == 30.0 and motion.num_frames == ref.num_frames
        err = float(np.abs(motion.joints() - ref.joints()).max())
        assert err < 1e-3, f"{name}: {err * 1000:.2f} mm"
        assert np.abs(motion.rotations - ref.rotations).max() < 5e-3


def test_synthetic_rig_known_answer():
    """A Bandai-named rig with every bone 1.25x ours and random joint rotations: our bones point
    exactly where its bones do, and the hips follow its hips scaled by 1 / 1.25."""
    rng = np.random.default_rng(0)
    f = 40
    rot = euler_to_matrix(rng.normal(0, 0.4, (f, sk.NUM_JOINTS, 3)), "ZXY")
    rot[:, 0] = np.eye(3)
    root = np.cumsum(rng.normal(0, 0.01, (f, 3)), axis=0) + [0, 0.3, 0]
    take = SourceTake(list(sk.JOINT_NAMES), list(sk.PARENTS), sk.OFFSETS * 1.25, rot, root, 30.0, path="synthetic")
    motion = retarget(take, "bandai", grounded=False)
    ours = motion.joints()
    _, theirs = take.world()
    for k, p in enumerate(sk.PARENTS):
        if p > 0:
            a, b = ours[:, k] - ours[:, p], theirs[:, k] - theirs[:, p]
            cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
            assert cos.min() > 1 - 1e-9, sk.JOINT_NAMES[k]
    h = sk.JOINT_INDEX["Hips"]
    assert np.allclose(ours[:, h], theirs[:, h] / 1.25, atol=1e-9)
    assert bone_lengths_ok(motion) < 1e-9


def test_rest_frames_are_rotations():
    for rig in RIGS.values():
        for name in rig.joints:
            r = TARGET_REST[name]
            assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)


def test_cmu_takes(tmp_path):
    """CMU (CC_Base rig): our bone lengths exactly, grounded feet within 3 cm of the floor, and every
    joint that moves (> 3 cm rms about the hips) follows its source joint (r > 0.8). Takes: a walk
    whose source hips never move vertically, forward jumps, dribbling with turns, a walk, a dance."""
    for name in ("002/002_01.bvh", "001/001_01.bvh", "006/006_10.bvh", "007/007_02.bvh", "005/005_02.bvh"):
        take = read_bvh_take(_need(CMU / name))
        motion = retarget(take)
        assert motion.fps == 60.0 and motion.num_frames == take.num_frames
        assert bone_lengths_ok(motion) < 1e-9
        if "005_" not in name:  # a dancer holds a lifted leg still or hangs in a leap; the others do not
            assert grounded_clearance(motion, 0.1) < 0.03, name
            assert lowest_foot_clearance(motion) < 0.03, name
        corr = correlations(motion, take, CC_BASE_RIG)
        moving = {n: r for n, (r, rms) in corr.items() if rms > 0.03}
        assert len(moving) >= 8, (name, corr)
        assert min(moving.values()) > 0.8, (name, moving)
        assert np.mean([r for r, _ in corr.values()]) > 0.85, (name, corr)
        # the toes bend about their local y axis only, as in the Bandai data; they are leaves, so
        # every joint position is that of the untouched transfer
        toes = motion.rotations[:, [sk.JOINT_INDEX["Toes_L"], sk.JOINT_INDEX["Toes_R"]]]
        np.testing.assert_allclose(toes[..., 1, :], np.broadcast_to([0.0, 1.0, 0.0], toes.shape[:-2] + (3,)), atol=1e-12)
        assert all(sk.PARENTS[k] not in (sk.JOINT_INDEX["Toes_L"], sk.JOINT_INDEX["Toes_R"]) for k in range(sk.NUM_JOINTS))
        # a saved and reloaded take is the same motion (what `make data` does)
        motion.save_bvh(tmp_path / "rt.bvh")
        assert np.abs(Motion.load_bvh(tmp_path / "rt.bvh").joints() - motion.joints()).max() < 1e-4


def test_hdm05_takes_touch_the_floor(hdm05_pairs):  # noqa: F811
    """A standing reach (the right heel comes up) and a jog: the lowest foot stands on the floor
    whenever it is still; in the jog each foot's slowest frames are on the floor."""
    for asf, amc in hdm05_pairs:
        take = read_asf_amc(asf, amc)
        motion = retarget(take)
        assert motion.fps == 120.0
        assert bone_lengths_ok(motion) < 1e-9
        assert lowest_foot_clearance(motion) < 0.03, amc.name
        if "jog" in amc.name:
            assert grounded_clearance(motion, 0.1) < 0.03, amc.name
        j = motion.joints()
        lowest = j[:, list(sk.FOOT_JOINTS), 1].min()
        assert 0.0 < lowest < TOES_CONTACT_HEIGHT + 0.01  # touches, never below the floor
        corr = correlations(motion, take, ASF31_RIG)
        moving = {n: r for n, (r, rms) in corr.items() if rms > 0.03}
        assert moving and min(moving.values()) > 0.8, (amc.name, moving)


@pytest.mark.data
def test_ground_moves_feet_to_the_floor(raw_takes):
    ref = Motion.load_bvh(raw_takes["dataset-2_walk_normal_001.bvh"])
    assert np.abs(ground(ref).joints() - ref.joints()).max() < 1e-3  # Bandai feet already are on it
    for dy in (0.15, -0.1):
        up = Motion(ref.rotations, ref.root_positions + [0, dy, 0], ref.fps)
        back = ground(up)
        assert np.abs(back.joints() - ref.joints()).max() < 2e-3, dy
    # one frame pushed 6 cm into the floor is lifted back out
    sunk = ref.root_positions.copy()
    sunk[40, 1] -= 0.06
    fixed = ground(Motion(ref.rotations, sunk, ref.fps)).joints()
    clear = fixed[40, list(sk.FOOT_JOINTS), 1] - [FOOT_CONTACT_HEIGHT, TOES_CONTACT_HEIGHT] * 2
    assert clear.min() > -0.0055
    assert np.abs(fixed[39] - ref.joints()[39]).max() < 1e-3


def test_unknown_rig_and_missing_joints_give_clear_errors():
    take = SourceTake(["a", "b"], [-1, 0], np.zeros((2, 3)), np.broadcast_to(np.eye(3), (3, 2, 3, 3)),
                      np.zeros((3, 3)), 30.0, path="odd.bvh")
    with pytest.raises(RetargetError, match="odd.bvh: no known rig"):
        retarget(take)
    with pytest.raises(RetargetError, match=r"odd.bvh: rig 'asf31' needs joint\(s\)"):
        retarget(take, "asf31")
    with pytest.raises(RetargetError, match="unknown rig 'maya'"):
        retarget(take, "maya")
    with pytest.raises(ValueError, match="joint map must cover"):
        RigMap("half", {"Hips": "a"}, None)


def test_toe_hinge_keeps_the_bend_about_y_only():
    from anyact_training.data.retarget import toe_hinge
    bend = euler_to_matrix(np.array([[0.0, 0.4, 0.0]]), "XYZ")     # 0.4 rad about y: kept as it is
    np.testing.assert_allclose(toe_hinge(bend), bend, atol=1e-12)
    for side in ([0.3, 0.0, 0.0], [0.0, 0.0, -0.2]):                   # about x, about z: gone
        np.testing.assert_allclose(toe_hinge(euler_to_matrix(np.array([side]), "XYZ")), np.eye(3)[None], atol=1e-12)
    mixed = euler_to_matrix(np.array([[0.2, 0.5, -0.1]]), "XYZ")
    h = toe_hinge(mixed)[0]
    np.testing.assert_allclose(h[1], [0.0, 1.0, 0.0], atol=1e-12)   # a rotation about y ...
    assert 0.3 < np.arctan2(h[0, 2], h[0, 0]) < 0.7                  # ... by about the y part of the input


def test_rotation_between():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    b[0] = -a[0] * 2  # opposite
    r = rotation_between(a, b)
    got = np.einsum("nab,nb->na", r, a / np.linalg.norm(a, axis=-1, keepdims=True))
    assert np.allclose(got, b / np.linalg.norm(b, axis=-1, keepdims=True))
    assert np.allclose(np.linalg.det(r), 1.0) and np.allclose(r @ np.swapaxes(r, -1, -2), np.eye(3))


def test_ood_hdm05_round_trip(tmp_path, hdm05_pairs):  # noqa: F811
    """`make ood-data` on two takes: one npz per class and an index; load_hdm05 gives back each take
    as a 20 fps Motion with its class and actor; a broken AMC is listed as rejected with its reason."""
    import shutil

    from anyact_runtime.errors import AnyActError
    from anyact_training.data.ood_data import convert, load_hdm05, write

    raw = tmp_path / "raw"
    for asf, amc in hdm05_pairs:
        dest = raw / "train" / asf.parent.name
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copy(asf, dest / asf.name)
        shutil.copy(amc, dest / amc.name)
    bad = raw / "train" / hdm05_pairs[0][0].parent.name / "HDM_bd_squat1Reps_099_120.amc"
    bad.write_text(hdm05_pairs[0][1].read_text(encoding="latin-1")[:5000].replace("lfemur", "lfemor"), encoding="latin-1")
    takes, rejected = convert(raw, log=lambda *_: None)
    assert [r["file"] for r in rejected] == [bad.name] and "unknown bone 'lfemor'" in rejected[0]["reason"]
    write(takes, rejected, tmp_path / "ood")
    got = load_hdm05(tmp_path / "ood")
    assert sorted((t["name"], t["cls"], t["actor"]) for t in got) == [
        ("HDM_bd_grabHighR_001", "grabHighR", "bd"), ("HDM_dg_jogLeftCircle4StepsRstart_010", "jogLeftCircle4StepsRstart", "dg")]
    for t in got:
        assert isinstance(t["motion"], Motion) and t["motion"].fps == 20.0 and t["fold"] == "train"
        direct = retarget(read_asf_amc(*next(p for p in hdm05_pairs if t["name"] in p[1].name))).resample(20.0)
        assert np.abs(t["motion"].joints() - direct.joints()).max() < 1e-6
    with pytest.raises(AnyActError, match="make ood-data"):
        load_hdm05(tmp_path / "nothing")
