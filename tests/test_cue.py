"""Cue type, .npz I/O, validation, resampling and normalisation (runtime/anyact_runtime/cue/cue.py)."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_runtime.cue.cue import CUE_FPS, Cue, CueError, normalize_cue_array, normalize_local_3d, normalized, resample_cue


def make_cue(n: int = 12, fps: float = 30.0, seed: int = 0) -> Cue:
    rng = np.random.default_rng(seed)
    joints = rng.uniform(0, 480, size=(n, 10, 2)).astype(np.float32)
    mask = rng.random((n, 10)) > 0.2
    mask[:, 0] = True
    joints[~mask] = np.nan  # masked joints may hold anything on input
    return Cue(joints=joints, mask=mask, fps=fps, size=(640, 480))


# ---------------------------------------------------------------------------------------------
# Cue, save / load
# ---------------------------------------------------------------------------------------------

def test_constructor_canonicalises():
    cue = make_cue()
    assert cue.joints.dtype == np.float32 and cue.joints.shape == (12, 10, 2)
    assert cue.mask.dtype == bool
    assert np.all(cue.joints[~cue.mask] == 0) and np.isfinite(cue.joints).all()
    assert cue.fps == 30.0 and isinstance(cue.fps, float)
    assert cue.size == (640, 480) and all(type(v) is int for v in cue.size)
    assert cue.num_frames == 12 and cue.duration == pytest.approx(11 / 30)


def test_save_load_round_trip_exact(tmp_path):
    cue = make_cue(n=37, fps=29.97)
    path = cue.save(tmp_path / "clip.npz")
    back = Cue.load(path)
    assert back.joints.dtype == np.float32 and back.mask.dtype == bool
    np.testing.assert_array_equal(back.joints, cue.joints)
    np.testing.assert_array_equal(back.mask, cue.mask)
    assert back.fps == cue.fps and back.size == cue.size
    with np.load(path) as data:  # the file format itself
        assert set(data.files) == {"joints", "mask", "fps", "size"}
        assert data["joints"].dtype == np.float32 and data["joints"].shape == (37, 10, 2)
        assert data["mask"].dtype == bool and data["mask"].shape == (37, 10)
        assert data["fps"].shape == () and data["fps"].dtype.kind == "f"
        assert data["size"].shape == (2,) and data["size"].dtype.kind == "i"


def test_save_keeps_exact_name(tmp_path):
    cue = make_cue()
    cue.save(tmp_path / "cue_without_suffix")
    assert (tmp_path / "cue_without_suffix").is_file()
    np.testing.assert_array_equal(Cue.load(tmp_path / "cue_without_suffix").joints, cue.joints)


def _kw(**over):
    kw = dict(joints=np.zeros((4, 10, 2), np.float32) + 5, mask=np.ones((4, 10), bool), fps=20.0, size=(640, 480))
    kw.update(over)
    return kw


@pytest.mark.parametrize("over, match", [
    (dict(joints=np.zeros((4, 10, 3), np.float32)), r"shape \(N, 10, 2\).*\(4, 10, 3\)"),
    (dict(joints=np.zeros((4, 9, 2), np.float32)), r"shape"),
    (dict(joints=np.zeros((4, 10, 2), dtype=object)), r"dtype"),
    (dict(joints=np.zeros((0, 10, 2), np.float32), mask=np.ones((0, 10), bool)), r"N == 0"),
    (dict(mask=np.ones((4, 9), bool)), r"mask.*shape"),
    (dict(mask=np.full((4, 10), 0.5)), r"mask must be a bool"),
    (dict(mask=np.zeros((4, 10), bool)), r"all joints are masked"),
    (dict(fps=0.0), r"fps.*> 0"),
    (dict(fps=-20.0), r"fps"),
    (dict(fps=float("nan")), r"fps.*finite"),
    (dict(fps=float("inf")), r"fps"),
    (dict(fps="20"), r"fps"),
    (dict(size=(640,)), r"size.*2 positive ints"),
    (dict(size=(640, 0)), r"size"),
    (dict(size=(640.0, 480.0)), r"size"),
    (dict(size=None), r"size"),
])
def test_validation_errors(over, match):
    with pytest.raises(CueError, match=match):
        Cue(**_kw(**over))


def test_nan_in_valid_joint_is_rejected_but_allowed_when_masked():
    joints = np.zeros((4, 10, 2), np.float32) + 5
    joints[2, 3, 1] = np.nan
    with pytest.raises(CueError, match=r"NaN/inf.*frame 2, joint 3 \(l_wrist\)"):
        Cue(**_kw(joints=joints))
    joints[1, 4] = np.inf
    mask = np.ones((4, 10), bool)
    mask[2, 3] = mask[1, 4] = False
    cue = Cue(**_kw(joints=joints, mask=mask))
    assert cue.joints[2, 3].tolist() == [0, 0] and cue.joints[1, 4].tolist() == [0, 0]


def test_validate_catches_later_mutation():
    cue = make_cue()
    cue.fps = 0
    with pytest.raises(CueError, match="fps"):
        cue.validate()
    assert isinstance(CueError("x"), ValueError)


def test_int_mask_and_float64_joints_are_accepted():
    cue = Cue(**_kw(joints=np.ones((4, 10, 2)), mask=np.ones((4, 10), np.int64)))
    assert cue.mask.dtype == bool and cue.joints.dtype == np.float32


def test_load_missing_file(tmp_path):
    with pytest.raises(CueError, match=r"nothere\.npz.*not found"):
        Cue.load(tmp_path / "nothere.npz")


def test_load_not_an_npz(tmp_path):
    text = tmp_path / "text.npz"
    text.write_text("this is not an archive\n" * 10)
    with pytest.raises(CueError, match=r"text\.npz.*not an npz"):
        Cue.load(text)
    npy = tmp_path / "array.npz"
    with open(npy, "wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(CueError, match=r"array\.npz.*not an npz"):
        Cue.load(npy)
    with pytest.raises(CueError, match="not a file"):
        Cue.load(tmp_path)


def test_load_missing_key(tmp_path):
    path = tmp_path / "nofps.npz"
    np.savez(path, joints=np.zeros((3, 10, 2), np.float32), mask=np.ones((3, 10), bool), size=np.array([640, 480]))
    with pytest.raises(CueError, match=r"nofps\.npz.*missing key.*'fps'"):
        Cue.load(path)


@pytest.mark.parametrize("key, value, match", [
    ("joints", np.zeros((3, 10, 3), np.float32), r"joints.*shape"),
    ("mask", np.ones((3, 5), bool), r"mask.*shape"),
    ("fps", np.array([20.0, 30.0]), r"'fps'.*scalar"),
    ("size", np.array([640, 480, 3]), r"'size'.*shape \(2,\)"),
    ("size", np.array([640.0, 480.0]), r"size.*ints"),
])
def test_load_wrong_content(tmp_path, key, value, match):
    arrays = dict(joints=np.ones((3, 10, 2), np.float32), mask=np.ones((3, 10), bool), fps=np.array(20.0),
                  size=np.array([640, 480]))
    arrays[key] = value
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(CueError, match=r"bad\.npz: .*" + match):
        Cue.load(path)


# ---------------------------------------------------------------------------------------------
# resample_cue
# ---------------------------------------------------------------------------------------------

def test_resample_30_to_20_linear_signal_exact():
    n = 31
    t = np.arange(n) / 30.0
    joints = np.zeros((n, 10, 2))
    joints[..., 0] = (3.0 + 60.0 * t)[:, None] + np.arange(10)  # linear in time, exact in fp
    joints[..., 1] = (-30.0 * t)[:, None]
    out, mask = resample_cue(joints, np.ones((n, 10), bool), 30.0, 20.0)
    assert out.shape == (21, 10, 2) and out.dtype == np.float32 and mask.all()
    tk = np.arange(21) / 20.0
    expect = np.stack(np.broadcast_arrays((3.0 + 60.0 * tk)[:, None] + np.arange(10), (-30.0 * tk)[:, None]), -1)
    np.testing.assert_array_equal(out, expect.astype(np.float32))


def test_resample_frame_count_never_extrapolates():
    for n, fps, expect in [(30, 30.0, 20), (31, 30.0, 21), (1, 30.0, 1), (2, 30.0, 1), (3, 30.0, 2),
                           (10, 10.0, 19), (61, 60.0, 21), (121, 120.0, 21)]:
        out, _ = resample_cue(np.zeros((n, 10, 2)), np.ones((n, 10), bool), fps)
        assert out.shape[0] == expect, (n, fps)


def test_resample_identity_at_20():
    cue = make_cue(n=25, fps=20.0)
    out, mask = resample_cue(cue.joints, cue.mask, 20.0, 20.0)
    np.testing.assert_array_equal(out, cue.joints)
    np.testing.assert_array_equal(mask, cue.mask)


def test_resample_mask_propagation():
    n = 13
    joints = np.arange(n * 10 * 2, dtype=np.float64).reshape(n, 10, 2)
    mask = np.ones((n, 10), bool)
    mask[3, 2] = False     # hit exactly by output frame 2 (t = 0.1 s = source frame 3)
    mask[7, 5] = False     # between-frames only: output 4 -> source 6 (exact), output 5 -> 7.5
    joints[3, 2] = joints[7, 5] = np.nan  # masked values must not leak
    out, m = resample_cue(joints, mask, 30.0, 20.0)  # output k <-> source 1.5 k
    assert np.isfinite(out).all()
    # joint 2: only output 2 (exact hit of the masked frame) is invalid; outputs 1 (1.5) and 3
    # (4.5) bracket (1, 2) and (4, 5), neither contains frame 3.
    assert m[:, 2].tolist() == [k != 2 for k in range(9)]
    # joint 5: output 5 (7.5, brackets 7 and 8) is invalid; output 4 hits frame 6 exactly, so the
    # masked neighbour 7 does not matter.
    assert m[:, 5].tolist() == [k != 5 for k in range(9)]
    assert np.all(out[~m] == 0)
    np.testing.assert_array_equal(out[4], joints[6].astype(np.float32))
    np.testing.assert_allclose(out[3, 2], (joints[4, 2] + joints[5, 2]) / 2)


def test_resample_upsampling_midpoints_and_downsampling_picks():
    joints = np.random.default_rng(1).normal(size=(7, 10, 2))
    mask = np.ones((7, 10), bool)
    mask[2, 0] = False
    up, mu = resample_cue(joints, mask, 10.0, 20.0)
    assert up.shape[0] == 13
    assert mu[:, 0].tolist() == [k not in (3, 4, 5) for k in range(13)]
    mid = (joints[:-1] + joints[1:]) / 2
    np.testing.assert_allclose(up[1::2][mu[1::2]], mid[mu[1::2]], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(up[::2][mu[::2]], joints[mu[::2]], rtol=1e-6, atol=1e-6)
    down, md = resample_cue(np.repeat(joints, 3, 0)[:19], np.ones((19, 10), bool), 60.0, 20.0)
    np.testing.assert_array_equal(down, joints.astype(np.float32))


def test_resample_errors():
    with pytest.raises(CueError, match="fps"):
        resample_cue(np.zeros((3, 10, 2)), np.ones((3, 10), bool), 0.0)
    with pytest.raises(CueError, match="mask"):
        resample_cue(np.zeros((3, 10, 2)), np.ones((3, 9), bool), 30.0)
    with pytest.raises(CueError, match="N == 0"):
        resample_cue(np.zeros((0, 10, 2)), np.ones((0, 10), bool), 30.0)


# ---------------------------------------------------------------------------------------------
# normalisation
# ---------------------------------------------------------------------------------------------

def _check_normalised(joints, mask):
    assert joints.dtype == np.float32
    assert np.all(joints[mask[:, 0], 0] == 0)
    assert np.all(joints[~mask] == 0)
    norms = np.linalg.norm(joints[:, 1:], axis=-1)[mask[:, 1:]]
    assert norms.mean() == pytest.approx(1.0, abs=1e-5)


def test_normalized_properties_and_invariance():
    cue = make_cue(n=40, fps=30.0, seed=3)
    cue.mask[5, 0] = False  # a frame without root: all of it is masked
    cue.validate()
    joints, mask = normalized(cue)
    assert joints.shape == (27, 10, 2) and mask.shape == (27, 10)
    _check_normalised(joints, mask)
    assert not mask[np.all(~mask, axis=1)].any()
    # translation + uniform scaling of the image coordinates changes nothing
    moved = Cue(joints=cue.joints * 2.5 + np.float32([100.0, -40.0]), mask=cue.mask, fps=cue.fps,
                size=(1600, 1200))
    joints2, mask2 = normalized(moved)
    np.testing.assert_array_equal(mask2, mask)
    np.testing.assert_allclose(joints2, joints, atol=1e-5)
    # and it differs from a non-uniform change (the test can fail)
    squashed = Cue(joints=cue.joints * np.float32([1.0, 0.5]), mask=cue.mask, fps=cue.fps, size=(640, 480))
    assert not np.allclose(normalized(squashed)[0], joints, atol=1e-3)


def test_normalized_equals_resample_then_normalize_cue_array():
    cue = make_cue(n=33, fps=24.0, seed=5)
    expect = normalize_cue_array(*resample_cue(cue.joints, cue.mask, cue.fps, CUE_FPS))
    got = normalized(cue)
    np.testing.assert_array_equal(got[0], expect[0])
    np.testing.assert_array_equal(got[1], expect[1])


def test_normalized_root_only_raises():
    mask = np.zeros((4, 10), bool)
    mask[:, 0] = True
    with pytest.raises(CueError, match="normalise"):
        normalized(Cue(**_kw(mask=mask)))


def test_normalize_local_3d():
    rng = np.random.default_rng(7)
    j3 = rng.normal(size=(15, 10, 3))
    mask = rng.random((15, 10)) > 0.1
    out, m = normalize_local_3d(j3, mask)
    assert out.shape == (15, 10, 3)
    _check_normalised(out, m)
    out2, _ = normalize_local_3d(j3 * 0.01 + np.array([1.0, 2.0, 3.0]), mask)
    np.testing.assert_allclose(out2, out, atol=1e-5)
    assert normalize_local_3d(j3)[1].all()
    with pytest.raises(CueError, match="shape"):
        normalize_local_3d(np.zeros((15, 10, 2)), mask)


def test_condition_layout_matches_the_shipped_models():
    # the channel sizes and the token stride are defined once (anyact_runtime.cue.layout); the
    # shipped base card and cue graph must agree with them
    import json

    from anyact_runtime.cue.layout import CONDITION_DIMS, LOCAL2D_DIM, LOCAL3D_DIM, TOKEN_STRIDE, condition_rows
    from anyact_runtime.resources import models_dir
    from anyact_runtime.sessions import session

    assert (LOCAL2D_DIM, LOCAL3D_DIM, CONDITION_DIMS["global"]) == (30, 40, 5)
    card = json.loads((models_dir() / "base" / "base.json").read_text())
    assert card["config"]["downsample"] == TOKEN_STRIDE
    cue_input = {i.name: i.shape for i in session(models_dir() / "condition" / "mask_transformer_cue.onnx").get_inputs()}["cue"]
    assert cue_input[-1] == LOCAL2D_DIM
    rows = condition_rows(np.ones((3, 10, 2), np.float32), np.zeros((3, 10), bool))
    assert rows.shape == (3, LOCAL2D_DIM) and (rows[:, :20] == 1).all() and (rows[:, 20:] == 0).all()


def test_shipped_cards_read_through_their_types():
    # issue 12 §3: the runtime parses every model card in one place (anyact_runtime.cards)
    from anyact_runtime.cards import BaseCard, BlazePoseCard, HeadCard, TextEncoderCard
    from anyact_runtime.resources import models_dir

    base = BaseCard.load(models_dir() / "base" / "base.json")
    assert (base.num_codes, base.num_quantizers, base.max_tokens, base.downsample) == (512, 6, 50, 4)
    assert 0 <= base.residual_layers <= base.num_quantizers - 1 and base.raw["config"]["num_codes"] == 512
    for kind in ("human", "animal"):
        head = HeadCard.load(models_dir() / "vfe" / f"{kind}.json")
        assert head.input_size > 0 and head.stride > 0 and len(head.keypoints) == 17
    assert isinstance(BlazePoseCard.load(models_dir() / "vfe" / "blazepose.json").coco17_names, tuple)
    assert TextEncoderCard.load(models_dir() / "text_encoder" / "text_encoder.json").max_length == 128
    with pytest.raises(KeyError):
        BaseCard.from_dict({"config": {}})
