"""adapter_data.build on a tiny fake data build: base tokens from an encoder checkpoint trained
against a decoder graph (here: the tiny tokenizer of tiny_models(), its decoder exported with
export_models), conditions frame-aligned with the tokens, augmented copies only in train (named
'#aug<k>', mirrored copies with mirrored captions), the neutral prompt among the captions; an
encoder checkpoint without a frozen decoder is refused. The sentence encoder is replaced by a
deterministic fake."""
from __future__ import annotations

import json
import zlib

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from anyact_export.generator import export_models, tiny_models  # noqa: E402
from anyact_runtime.cue.cue import normalize_local_3d  # noqa: E402
from anyact_runtime.motion import skeleton as sk  # noqa: E402
from anyact_runtime.motion.features import FPS, HIPS, facing_angles, features_to_motion, motion_to_features  # noqa: E402
from anyact_runtime.motion.motion import Motion  # noqa: E402
from anyact_runtime.motion.rotations import axis_rotation  # noqa: E402
from anyact_training.common import save_checkpoint  # noqa: E402
from anyact_training.data import adapter_data, augment, tokens  # noqa: E402
from anyact_training.errors import TrainingError  # noqa: E402

pytestmark = pytest.mark.torch

VIEWS = 2

# name, split, frames, captions, source (None: the manifest entry has no "source")
TAKES = [
    ("wave_a.bvh", "train", 40, ["a person waves the left hand", "Left foot steps to the right"], "bandai"),
    ("kick_b.bvh", "train", 51, ["a person kicks with the right leg"], "cmu"),
    ("turn_c.bvh", "train", 46, ["someone turns right"], "bandai"),
    ("walk_d.bvh", "val", 36, ["a person walks forward with the left arm swinging"], None),
    ("step_e.bvh", "test", 30, ["a person steps to the right"], "bandai"),
]
# train copies: call k of random_motion_augment mirrors when k is even (see `built`)
MIRRORED = {"wave_a.bvh#aug0": True, "kick_b.bvh#aug0": False, "turn_c.bvh#aug0": True}


def swing_motion(frames: int, phase: float, speed: float) -> Motion:
    """The rest pose walking forward (+z) with swinging arms and legs, turning slowly."""
    t = np.arange(frames) / FPS
    rot = np.broadcast_to(np.eye(3), (frames, sk.NUM_JOINTS, 3, 3)).copy()
    arm = 0.6 * np.sin(2 * np.pi * t + phase)
    leg = 0.4 * np.sin(2 * np.pi * t + phase)
    j = sk.JOINT_INDEX
    rot[:, j["UpperArm_L"]] = axis_rotation("X", arm)
    rot[:, j["UpperArm_R"]] = axis_rotation("X", -arm)
    rot[:, j["LowerArm_L"]] = axis_rotation("X", 0.3 + 0.2 * arm)
    rot[:, j["UpperLeg_L"]] = axis_rotation("X", -leg)
    rot[:, j["UpperLeg_R"]] = axis_rotation("X", leg)
    rot[:, j["Hips"]] = axis_rotation("Y", 0.2 * t + phase)
    root = np.stack([0.1 * np.sin(t), np.zeros_like(t), speed * t], axis=1)
    return Motion(rot, root, FPS)


def fake_embed(texts):
    out = []
    for s in texts:
        v = np.random.default_rng(zlib.crc32(s.encode())).normal(size=384)
        out.append(v / np.linalg.norm(v))
    return np.array(out, np.float32).reshape(len(texts), 384)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """tmp/processed (manifest + split npz of real features), tmp/base (the tiny graphs + card),
    tmp/encoder/best.pt (the tiny tokenizer as train_tokenizer --frozen-decoder saves it)."""
    root = tmp_path_factory.mktemp("adapter_data")
    proc = root / "processed"
    proc.mkdir()
    manifest, feats = [], {}
    for i, (name, split, frames, caps, src) in enumerate(TAKES):
        f = motion_to_features(swing_motion(frames, 0.7 * i, 0.8 + 0.2 * i)).astype(np.float32)
        feats.setdefault(split, []).append((name, f))
        entry = {"file": name, "split": split, "captions": caps, "frames": frames}
        if src is not None:
            entry["source"] = src
        manifest.append(entry)
    (proc / "manifest.json").write_text(json.dumps({"takes": manifest}))
    for split, items in feats.items():
        lengths = np.array([len(f) for _, f in items], np.int64)
        np.savez(proc / f"{split}.npz", features=np.concatenate([f for _, f in items]),
                 starts=np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64), lengths=lengths,
                 names=np.array([n for n, _ in items]))
    tok, mask, res, length = tiny_models(seed=4)
    rng = np.random.default_rng(1)
    mean = rng.normal(0, 0.1, 257).astype(np.float32)
    std = rng.uniform(0.5, 2.0, 257).astype(np.float32)
    export_models(root / "base", tok, mask, res, length, mean, std)
    graph = root / "base" / "decoder.onnx"
    config = {"tokenizer": tok.c.to_dict(), "frozen_decoder": str(graph), "args": {}}
    save_checkpoint(root / "encoder" / "best.pt", model=tok.state_dict(), step=0, eval={}, config=config)
    save_checkpoint(root / "plain" / "best.pt", model=tok.state_dict(), step=0, eval={},
                    config={**config, "frozen_decoder": ""})
    save_checkpoint(root / "tuned" / "best.pt", model=tok.state_dict(), step=0, eval={},
                    config={**config, "args": {"tune_decoder": "True"}})
    return {"root": root, "processed": proc, "tok": tok, "mean": mean, "std": std, "raw": feats}


@pytest.fixture(scope="module")
def built(setup):
    mp = pytest.MonkeyPatch()
    calls = []

    def no_sentence_encoder():
        raise AssertionError("the real sentence encoder must not be loaded")

    real = augment.random_motion_augment

    def alternating(motion, rng, pool=None):  # mirror on calls 0, 2, ...; the rest as drawn
        mp.setattr(augment, "MIRROR_PROB", 1.0 if len(calls) % 2 == 0 else 0.0)
        m, applied = real(motion, rng, pool)
        calls.append(applied)
        return m, applied

    mp.setattr(tokens, "sentence_encoder", no_sentence_encoder)
    mp.setattr(tokens, "embed_texts", fake_embed)
    mp.setattr(adapter_data, "embed_texts", fake_embed)
    mp.setattr(augment, "random_motion_augment", alternating)
    out = setup["root"] / "adapter"
    try:
        torch.set_num_threads(1)
        summary = adapter_data.build(setup["processed"], setup["root"] / "encoder" / "best.pt", out,
                                     copies=1, views=VIEWS, synthetic=0, seed=3, log=lambda *a: None)
    finally:
        mp.undo()
    splits = {s: dict(np.load(out / f"{s}.npz")) for s in ("train", "val", "test")}
    caps = dict(np.load(out / "captions.npz"))
    return {"out": out, "summary": summary, "splits": splits, "captions": caps, "calls": calls}


def _expected_names(split):
    names = [n for n, s, *_ in TAKES if s == split]
    return [v for n in names for v in ([n, n + "#aug0"] if split == "train" else [n])]


def test_names_sources_and_augmented_copies(built):
    assert [c["mirror"] for c in built["calls"]] == [True, False, True]  # one copy per train take
    for split, d in built["splits"].items():
        assert list(d["names"]) == _expected_names(split)
        src = {n: s or "bandai" for n, _, _, _, s in TAKES}
        assert list(d["sources"]) == [src[n.split("#")[0]] for n in d["names"]]
    assert not any("#" in n for s in ("val", "test") for n in built["splits"][s]["names"])
    summ = built["summary"]
    assert summ["copies"] == 1 and summ["views"] == VIEWS and summ["neutral_prompt"] == augment.NEUTRAL_PROMPT
    assert summ["sources"]["train"]["bandai"]["takes"] == 2 and summ["sources"]["train"]["bandai"]["augmented"] == 2
    assert summ["sources"]["train"]["cmu"]["takes"] == 1 and summ["sources"]["train"]["cmu"]["augmented"] == 1
    assert summ["sources"]["val"]["bandai"] == {**summ["sources"]["val"]["bandai"], "takes": 1, "augmented": 0}
    assert json.loads((built["out"] / "summary.json").read_text()) == summ


def test_tokens_and_frames_are_aligned(built, setup):
    q = setup["tok"].c.num_quantizers
    for d in built["splits"].values():
        lengths, starts, fstarts = d["lengths"], d["starts"], d["fstarts"]
        total, frames = int(lengths.sum()), 4 * int(lengths.sum())
        assert d["tokens"].dtype == np.int16 and d["tokens"].shape == (total, q)
        assert d["tokens"].min() >= 0 and d["tokens"].max() < setup["tok"].c.codebook_size
        np.testing.assert_array_equal(starts, np.concatenate([[0], np.cumsum(lengths)[:-1]]))
        np.testing.assert_array_equal(fstarts, 4 * starts)
        assert d["local3d"].shape == (frames, 40) and d["local3d"].dtype == np.float32
        assert d["global_"].shape == (frames, 5)
        assert d["local2d"].shape == (VIEWS, frames, 30) and np.isfinite(d["local2d"]).all()
        assert set(np.unique(d["local3d"][:, 30:])) == {1.0}  # every 3D joint valid
        assert set(np.unique(d["local2d"][..., 20:])) <= {0.0, 1.0}
        assert (lengths >= adapter_data.MIN_FRAMES // 4).all()
        np.testing.assert_allclose(np.hypot(d["global_"][:, 3], d["global_"][:, 4]), 1.0, atol=1e-5)


def test_original_takes_match_their_features(built, setup):
    """Each take's token rows are the encoder's tokens of its own (normalised by the decoder
    graph's mean / std) features, cropped to whole tokens, and its condition rows are its frames."""
    tok = setup["tok"]
    for split, items in setup["raw"].items():
        d = built["splits"][split]
        names = list(d["names"])
        for name, raw in items:
            i = names.index(name)
            f = len(raw) // 4 * 4
            assert d["lengths"][i] == f // 4
            feats = motion_to_features(features_to_motion(raw.astype(np.float64), FPS)).astype(np.float32)[:f]
            with torch.no_grad():
                want = tok.encode(torch.from_numpy((feats - setup["mean"]) / setup["std"])[None])[0].numpy()
            t0, fs = d["starts"][i], d["fstarts"][i]
            np.testing.assert_array_equal(d["tokens"][t0:t0 + f // 4], want)
            joints = features_to_motion(feats.astype(np.float64), FPS).joints()
            l3, m3 = normalize_local_3d(joints[:, list(sk.CUE_JOINT_INDICES)], np.ones((f, 10), bool))
            np.testing.assert_allclose(d["local3d"][fs:fs + f, :30], l3.reshape(f, 30), atol=1e-5)
            hips, yaw = joints[:, HIPS], facing_angles(joints)
            want_g = np.stack([hips[:, 0], hips[:, 2], hips[:, 1], np.sin(yaw), np.cos(yaw)], axis=1)
            np.testing.assert_allclose(d["global_"][fs:fs + f], want_g, atol=1e-5)
            np.testing.assert_allclose(d["global_"][fs:fs + f, 2], raw[:f, 3], atol=1e-5)  # hips height


def test_captions(built):
    caps, vecs = list(built["captions"]["captions"]), built["captions"]["vectors"]
    assert caps == sorted(set(caps)) and augment.NEUTRAL_PROMPT in caps
    np.testing.assert_array_equal(vecs, fake_embed(caps))  # one vector per caption, in order
    per_take = {n: c for n, _, _, c, _ in TAKES}
    used = {augment.NEUTRAL_PROMPT}
    for d in built["splits"].values():
        assert d["caption_ids"].shape == (len(d["names"]), adapter_data.CAPTIONS_PER_TAKE)
        for name, ids in zip(d["names"], d["caption_ids"]):
            got = [caps[k] for k in ids]
            orig = per_take[name.split("#")[0]]
            want = [augment.mirror_caption(c) for c in orig] if MIRRORED.get(name) else orig
            assert got == (want * 4)[:adapter_data.CAPTIONS_PER_TAKE], name
            used.update(got)
    assert set(caps) == used
    d = built["splits"]["train"]
    by_name = {n: [caps[k] for k in ids] for n, ids in zip(d["names"], d["caption_ids"])}
    # a mirrored copy: left <-> right (case kept); a copy that is not mirrored keeps its words
    assert by_name["wave_a.bvh#aug0"][:2] == ["a person waves the right hand", "Right foot steps to the left"]
    assert by_name["wave_a.bvh"][:2] == ["a person waves the left hand", "Left foot steps to the right"]
    assert by_name["turn_c.bvh#aug0"][0] == "someone turns left"
    assert by_name["kick_b.bvh#aug0"][0] == "a person kicks with the right leg"


def test_encoder_without_frozen_decoder_is_refused(setup, tmp_path):
    ckpt = setup["root"] / "plain" / "best.pt"
    with pytest.raises(TrainingError, match=r"not an encoder trained against the shipped decoder.*--frozen-decoder") as e:
        adapter_data.build(setup["processed"], ckpt, tmp_path / "out", copies=1, views=VIEWS, synthetic=0)
    assert str(e.value).startswith(f"error: {ckpt} ")  # names the checkpoint
    assert not list((tmp_path / "out").glob("*.npz"))


def test_encoder_tuned_with_its_decoder_is_refused(setup, tmp_path):
    """An encoder fine-tuned together with its decoder picks other codes than the frozen base's
    (results/token_dialect.md): the adapters would learn that dialect, so the build refuses it."""
    ckpt = setup["root"] / "tuned" / "best.pt"
    with pytest.raises(TrainingError, match=r"fine-tuned together with its decoder.*make encoder") as e:
        adapter_data.build(setup["processed"], ckpt, tmp_path / "out", copies=1, views=VIEWS, synthetic=0)
    assert str(e.value).startswith(f"error: {ckpt} ")
    assert not list((tmp_path / "out").glob("*.npz"))


def test_summary_names_the_encoder(setup, built):
    on_disk = json.loads((built["out"] / "summary.json").read_text())
    assert on_disk["encoder"] == built["summary"]["encoder"] == str(setup["root"] / "encoder" / "best.pt")


def test_token_dialect_known_answers(setup, built, tmp_path):
    """eval.token_dialect on the tiny build: the same tokens twice agree fully and score the same;
    a copy whose base-layer codes are shifted by one agrees nowhere and decodes to other motion."""
    from anyact_training.eval import token_dialect
    other = tmp_path / "shifted"
    other.mkdir()
    for f in built["out"].iterdir():
        (other / f.name).write_bytes(f.read_bytes())
    val = dict(np.load(other / "val.npz"))
    val["tokens"] = val["tokens"].copy()
    val["tokens"][:, 0] = (val["tokens"][:, 0] + 1) % setup["tok"].c.codebook_size
    np.savez(other / "val.npz", **val)
    _, mask, res, length = tiny_models(seed=4)
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():  # distinct values: torch.onnx merges identical initializers, which recovery refuses
        for p in mask.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g))
    base = tmp_path / "base"
    export_models(base, setup["tok"], mask, res, length, setup["mean"], setup["std"])
    res = token_dialect.measure([built["out"], built["out"], other], setup["processed"], base / "mask_transformer.onnx",
                                base / "decoder.onnx", limit=None)
    a, b, c = res["rows"]
    assert a["takes"] == 1 and a["encoder"] == str(setup["root"] / "encoder" / "best.pt")
    assert a["agree_with_first"] == b["agree_with_first"] == 1.0 and c["agree_with_first"] == 0.0
    assert a["base_ce"] == b["base_ce"] and np.isfinite(a["base_ce"]) and 0.0 <= a["base_acc"] <= 1.0
    assert a["decoder_mpjpe_mm"] == b["decoder_mpjpe_mm"] != c["decoder_mpjpe_mm"]
    assert "| `" + str(other) in token_dialect.report(res, base / "base.json", "python -m anyact_training.eval.token_dialect")
    with pytest.raises(TrainingError, match="no val.npz"):
        token_dialect.measure([tmp_path / "nothing"], setup["processed"], base / "mask_transformer.onnx",
                              base / "decoder.onnx", limit=None)


@pytest.mark.parametrize("cue_augment", [True, False])
def test_cue_augment_switch(setup, tmp_path, monkeypatch, cue_augment):
    """--cue-augment 0: the train views get the virtual cameras' own augmentation only (the
    cue-level distortions off); val and test never get the distortions; the summary says which."""
    from anyact_training.data import augment_cue
    seen = []
    real = augment_cue.augmented_views

    def recording(joints, fps, rng, views, **kw):
        seen.append(kw["cue_augment"])
        return real(joints, fps, rng, views, **kw)

    monkeypatch.setattr(tokens, "sentence_encoder", lambda: (_ for _ in ()).throw(AssertionError("no real encoder")))
    monkeypatch.setattr(adapter_data, "embed_texts", fake_embed)
    monkeypatch.setattr(augment_cue, "augmented_views", recording)
    summary = adapter_data.build(setup["processed"], setup["root"] / "encoder" / "best.pt", tmp_path / "out", copies=1,
                                 views=VIEWS, synthetic=0, seed=3, log=lambda *a: None, cue_augment=cue_augment)
    n_train = 2 * sum(1 for _, s, *_ in TAKES if s == "train")  # originals + one copy each
    assert seen[:n_train] == [cue_augment] * n_train and not any(seen[n_train:])
    assert len(seen) == n_train + sum(1 for _, s, *_ in TAKES if s != "train")
    assert summary["cue_augment"] is cue_augment
