"""Best-of-K against the cue (``candidates``) and the u/t-split of the cue-guided rows.

* tiny random models exported in the test run (need torch): the split rows give the cue graph's
  logits (1e-4) and identical tokens; the batched K-candidate loop equals K single loops and the
  torch reference; a cue graph on another base is detected and not split;
* the shipped models: K = 1 is byte-identical to the loop as it was before candidates (frozen
  below), K = 4 returns the candidate with the lowest JD-Min (candidate 0 being the K = 1 draw),
  bad values get clear errors, and ``anyact generate --candidates K --json`` end to end.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from anyact_runtime.errors import AnyActError
from anyact_runtime.generation.generator import BaseGenerator, SampleOptions, candidate_rngs
from anyact_runtime.motion.features import FPS, features_to_motion

try:
    from anyact_runtime.resources import models_dir
except ImportError:  # before the resolver moved to resources.py
    from anyact_runtime.generation.text import models_dir


# ------------------------------------------------------------------------------------------
# tiny models (torch)
# ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    torch = pytest.importorskip("torch")
    from anyact_export.adapter import export_cue_graph
    from anyact_export.generator import export_models, tiny_models
    from anyact_training.adapters.adapter import Adapter

    base_dir, cue_dir, other_dir = (tmp_path_factory.mktemp(n) for n in ("base", "cue", "other_base"))
    tok, mask, res, length = tiny_models(seed=1)
    stats = np.zeros(257, np.float32), np.ones(257, np.float32)
    export_models(base_dir, tok, mask, res, length, *stats)
    torch.manual_seed(2)
    ad = Adapter(mask, "local2d").eval()
    for zo in list(ad.zero_out) + [ad.zero_in]:  # a trained adapter is not a no-op
        torch.nn.init.normal_(zo.weight, std=0.3)
    export_cue_graph(cue_dir, mask, ad)
    export_models(other_dir, *tiny_models(seed=5), *stats)  # a base the cue graph was not built on
    return base_dir, cue_dir, other_dir, mask, res, ad


def _inputs(mask, seed: int, n: int):
    rng = np.random.default_rng(seed)
    return rng.normal(size=384).astype(np.float32), rng.normal(size=(4 * n, 30)).astype(np.float32)


def _feeder(draws):
    it = iter(draws)
    return lambda shape: next(it).reshape(shape)


@pytest.mark.torch
@pytest.mark.parametrize("k,n", [(1, 9), (3, 4)])
def test_split_rows_equal_the_cue_graph_rows(tiny, k, n):
    base_dir, cue_dir, _, mask, *_ = tiny
    gen = BaseGenerator(base_dir, cue_model_dir=cue_dir)
    assert gen.split_rows_match()
    text, cue = _inputs(mask, k, n)
    ids = np.random.default_rng(7).integers(0, mask.c.num_codes, (k, n))
    ids[:, ::2] = gen.mask_id
    split = gen.cue_rows(ids, text, cue, split=True)
    batched = gen.cue_rows(ids, text, cue, split=False)
    for name, a, b in zip("u t tc".split(), split, batched):
        assert a.shape == b.shape == (k, n, mask.c.num_codes), name
        np.testing.assert_allclose(a, b, atol=1e-4, err_msg=name)
    assert np.abs(batched[2] - batched[1]).max() > 1e-3  # the cue row differs: the adapter is on
    # the one-sequence (3, N, C) view is the same rows
    np.testing.assert_array_equal(gen.cue_logits(ids[0], text, cue), np.stack([r[0] for r in batched]))


@pytest.mark.torch
@pytest.mark.parametrize("seed,n", [(0, 12), (1, 3)])
def test_batched_candidates_equal_single_loops_and_the_reference(tiny, seed, n):
    from anyact_training.models.reference import reference_tokens
    base_dir, cue_dir, _, mask, res, ad = tiny
    gen = BaseGenerator(base_dir, cue_model_dir=cue_dir)
    text, cue = _inputs(mask, seed, n)
    k = 3
    draws = [np.random.default_rng(100 * seed + i).random((10 + mask.c.num_quantizers, n, mask.c.num_codes))
             for i in range(k)]
    opts = SampleOptions(cond_scale=4.0, cue_scale=2.0)
    split = gen.sample_tokens_cue_batch(text, cue, [_feeder(d) for d in draws], opts, split=True)
    batched = gen.sample_tokens_cue_batch(text, cue, [_feeder(d) for d in draws], opts, split=False)
    assert split.shape == (k, n, mask.c.num_quantizers)
    np.testing.assert_array_equal(split, batched)
    assert len({split[i].tobytes() for i in range(k)}) == k  # different streams, different candidates
    for i, d in enumerate(draws):
        np.testing.assert_array_equal(gen.sample_tokens_cue(text, cue, _feeder(d), opts), split[i])
        ref = reference_tokens(mask, res, text, n, _feeder(d), cond_scale=4.0, adapter=ad, cue=cue, cue_scale=2.0)
        np.testing.assert_array_equal(split[i], ref)


@pytest.mark.torch
def test_cue_graph_on_another_base_is_not_split(tiny):
    _, cue_dir, other_dir, mask, *_ = tiny
    gen = BaseGenerator(other_dir, cue_model_dir=cue_dir)
    assert not gen.split_rows_match()
    text, cue = _inputs(mask, 0, 5)
    ids = np.full((1, 5), gen.mask_id)
    # the default layout falls back to the cue graph's own rows
    for a, b in zip(gen.cue_rows(ids, text, cue), gen.cue_rows(ids, text, cue, split=False)):
        np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------------------------------
# the shipped models
# ------------------------------------------------------------------------------------------

shipped = pytest.mark.skipif(not (models_dir() / "condition" / "mask_transformer_cue.onnx").is_file()
                             or not (models_dir() / "base" / "base.json").is_file(),
                             reason="models/base or models/condition not exported yet")


def _legacy_masked(logits_fn, n, mask_id, num_codes, uniform, steps, keep_ratio, temperature):
    """The single-sequence masked decoding loop as it was before candidates (frozen copy)."""
    from anyact_runtime.generation.sampling import LOCKED, filtered_sample, gumbel, num_masked_schedule, softmax, topk_keep
    ids = np.full(n, mask_id, dtype=np.int64)
    scores = np.zeros(n, dtype=np.float32)
    k = topk_keep(num_codes, keep_ratio)
    for n_mask in num_masked_schedule(n, steps):
        ranks = np.argsort(np.argsort(scores, kind="stable"), kind="stable")
        is_mask = ranks < n_mask
        ids = np.where(is_mask, mask_id, ids)
        logits = logits_fn(ids)
        pred = filtered_sample(logits, k, temperature, gumbel(uniform((n, num_codes))))
        probs = softmax(logits)
        ids = np.where(is_mask, pred, ids)
        conf = np.take_along_axis(probs, pred[:, None], axis=-1)[:, 0].astype(np.float32)
        scores = np.where(is_mask, conf, np.float32(LOCKED))
    return ids


def _legacy_tokens(gen: BaseGenerator, text_vec, uniform, opts: SampleOptions, n=None, cue_feat=None):
    """The pre-candidates loop: 3 rows u/t/tc in one cue-graph run (or 2 text rows), then the
    residual layers with 2 rows each; one sequence, straight session calls."""
    from anyact_runtime.generation.sampling import filtered_sample, guide, gumbel, topk_keep
    vec2 = np.broadcast_to(text_vec, (2, 384)).astype(np.float32)
    if cue_feat is not None:
        n = cue_feat.shape[0] // gen.downsample
        vec3 = np.broadcast_to(text_vec, (3, 384)).astype(np.float32)

        def logits(ids):
            u, t, tc = gen.cue.run(None, {
                "tokens": np.broadcast_to(ids, (3, n)).astype(np.int64), "text": vec3,
                "drop": np.float32([1, 0, 0]), "lengths": np.full(3, n, np.int64),
                "cue": np.broadcast_to(cue_feat, (3,) + cue_feat.shape).astype(np.float32),
                "cue_drop": np.float32([1, 1, 0])})[0]
            return u + np.float32(opts.cond_scale) * (t - u) + np.float32(opts.cue_scale) * (tc - t)
    else:
        def logits(ids):
            rows = gen.mask.run(None, {"tokens": np.broadcast_to(ids, (2, n)).astype(np.int64), "text": vec2,
                                       "drop": np.float32([0, 1]), "lengths": np.full(2, n, np.int64)})[0]
            return guide(rows, opts.cond_scale)
    base = _legacy_masked(logits, n, gen.mask_id, gen.num_codes, uniform, opts.steps, opts.keep_ratio, opts.temperature)
    tokens = np.full((n, gen.num_quantizers), -1, dtype=np.int64)
    tokens[:, 0] = base
    k = topk_keep(gen.num_codes, opts.keep_ratio)
    for q in range(1, gen.default_residual_layers + 1):
        rows = gen.residual.run(None, {"tokens": np.broadcast_to(tokens, (2,) + tokens.shape).astype(np.int64),
                                       "q": np.full(2, q, np.int64), "text": vec2, "drop": np.float32([0, 1]),
                                       "lengths": np.full(2, n, np.int64)})[0]
        tokens[:, q] = filtered_sample(guide(rows, opts.cond_scale), k, opts.residual_temperature,
                                       gumbel(uniform((n, gen.num_codes))))
    return tokens


@pytest.fixture(scope="module")
def cue3s():
    """A 3 s cue: a generated walk filmed by a seeded camera (no data needed)."""
    from anyact_runtime.generation.generator import generate
    from anyact_runtime.geometry.projection import project_cue
    walk = generate(text="a person walks forward", seconds=3, seed=11)
    cue = project_cue(walk.joints(), FPS, np.random.default_rng(3))
    assert cue.num_frames == 60
    return cue


def _bvh(motion, path):
    motion.save_bvh(path)
    return path.read_bytes()


@shipped
@pytest.mark.parametrize("split", [True, False])
def test_k1_is_byte_identical_to_the_loop_before_candidates(tmp_path, cue3s, split, monkeypatch):
    from anyact_runtime.generation.generator import default_generator, generate
    gen = default_generator()
    monkeypatch.setattr(gen, "split_cue_rows", split)
    text = "a person walks forward"
    vec = gen.text_vector(text)
    for seed, kw in ((0, {}), (5, {"cue_scale": 3.0, "steps": 6})):
        opts = SampleOptions(**kw)
        rng = np.random.default_rng(seed)
        legacy = _legacy_tokens(gen, vec, rng.random, opts, cue_feat=gen.cue_features(cue3s))
        tokens = gen.sample_tokens_cue(vec, gen.cue_features(cue3s), np.random.default_rng(seed).random, opts)
        np.testing.assert_array_equal(tokens, legacy)
        want = _bvh(features_to_motion(gen.decode(legacy), FPS), tmp_path / "legacy.bvh")
        for k_opt in ({}, {"candidates": 1}):
            info: dict = {}
            got = _bvh(generate(text=text, cue=cue3s, seed=seed, info=info, refine=0, cleanup=0, **kw, **k_opt),
                       tmp_path / "new.bvh")
            assert got == want
            assert "candidates" not in info  # K = 1 ranks nothing
    # the text-only path (the same loop functions) is unchanged too
    legacy = _legacy_tokens(gen, vec, np.random.default_rng(2).random, SampleOptions(), n=gen.tokens_for_seconds(2.0))
    want = _bvh(features_to_motion(gen.decode(legacy), FPS), tmp_path / "legacy_text.bvh")
    assert _bvh(generate(text=text, seconds=2.0, seed=2, cleanup=0), tmp_path / "text.bvh") == want


@shipped
def test_best_of_4_returns_the_lowest_jd_min(cue3s):
    from anyact_runtime.cue.cue import normalized
    from anyact_runtime.generation.generator import generate
    from anyact_runtime.geometry.metrics import jd_min
    cj, cm = normalized(cue3s)
    one = generate(text="a person walks forward", cue=cue3s, seed=0, refine=0, cleanup=0)  # the learned draws
    info: dict = {}
    best = generate(text="a person walks forward", cue=cue3s, seed=0, candidates=4, info=info, refine=0, cleanup=0)
    c = info["candidates"]
    assert c["count"] == 4 and len(c["jd_min"]) == 4 and c["seeds"] == [0, [0, 1], [0, 2], [0, 3]]
    assert c["chosen"] == int(np.argmin(c["jd_min"]))
    assert len(set(c["jd_min"])) == 4  # four different candidates
    got = jd_min(best.joints(), cj, cm)[0]
    assert got == pytest.approx(min(c["jd_min"]), abs=1e-12)
    k1 = jd_min(one.joints(), cj, cm)[0]
    assert c["jd_min"][0] == pytest.approx(k1, abs=1e-12)  # candidate 0 is the K = 1 draw
    assert got <= k1
    # deterministic, and a different seed gives different candidates
    again: dict = {}
    np.testing.assert_array_equal(generate(text="a person walks forward", cue=cue3s, seed=0, candidates=4,
                                           info=again, refine=0, cleanup=0).joints(), best.joints())
    assert again == info
    other: dict = {}
    generate(text="a person walks forward", cue=cue3s, seed=1, candidates=2, info=other)
    assert other["candidates"]["jd_min"][0] not in c["jd_min"]


def test_candidates_are_validated():
    for bad in (0, 17, -1, 2.5, True, "3", None):
        with pytest.raises(AnyActError, match=r"candidates must be an integer in 1\.\.16"):
            SampleOptions(candidates=bad).validate()
    SampleOptions(candidates=16).validate()
    SampleOptions(candidates=np.int64(2)).validate()


def test_candidate_seeds():
    a, b = candidate_rngs(7, 3), candidate_rngs(7, 3)
    assert [g.random() for g in a] == [g.random() for g in b]
    assert candidate_rngs(7, 1)[0].random() == np.random.default_rng(7).random()
    draws = [g.random(4).tolist() for g in candidate_rngs(7, 4)]
    assert len({tuple(d) for d in draws}) == 4


@shipped
def test_candidates_need_a_cue():
    from anyact_runtime.generation.generator import generate
    with pytest.raises(AnyActError, match="needs a cue"):
        generate(text="a person walks", seconds=2, candidates=3)
    with pytest.raises(AnyActError, match="candidates must be"):
        generate(text="a person walks", seconds=2, candidates=0)


@shipped
def test_cli_candidates_json_end_to_end(tmp_path, cue3s, capsys):
    from anyact_runtime.cli import main
    cue_path = tmp_path / "cue.npz"
    cue3s.save(cue_path)
    out = tmp_path / "best.bvh"
    assert main(["generate", "--cue", str(cue_path), "--text", "a person walks forward", "--seed", "3",
                 "--candidates", "3", "--refine", "0", "-o", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert "refine" not in res  # --refine 0: the learned result alone
    c = res["candidates"]
    assert c["count"] == 3 and len(c["jd_min"]) == 3 and c["chosen"] == int(np.argmin(c["jd_min"]))
    assert res["jd_min"] == min(c["jd_min"]) and res["frames"] == 60
    # the written BVH scores what was reported (BVH stores centimetres with rounding)
    assert main(["metrics", str(out), "--cue", str(cue_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["jd_min"] == pytest.approx(res["jd_min"], abs=1e-3)
    # K = 1 (the default) reports no candidates and writes the plain draw
    assert main(["generate", "--cue", str(cue_path), "--text", "a person walks forward", "--seed", "3",
                 "-o", str(tmp_path / "one.bvh"), "--json"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert "candidates" not in one
    # by default the cue-fit refinement runs after the choice: jd_min is the written motion's
    assert one["jd_min"] == one["refine"]["jd_min_after"] < one["refine"]["jd_min_before"]
    assert main(["metrics", str(tmp_path / "one.bvh"), "--cue", str(cue_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["jd_min"] == pytest.approx(one["jd_min"], abs=1e-3)
    # bad input: exit 2 with the reason
    assert main(["generate", "--cue", str(cue_path), "--text", "walk", "--candidates", "40", "-o", str(out)]) == 2
    assert "candidates must be an integer in 1..16" in capsys.readouterr().err
    assert main(["generate", "--text", "walk", "--seconds", "2", "--candidates", "2", "-o", str(out)]) == 2
    assert "needs a cue" in capsys.readouterr().err


@shipped
def test_cli_cue_first_guidance(tmp_path, cue3s):
    """--cue-first changes the guided motion (the other row order), is deterministic, and is
    generate(cue_first=True); a non-boolean cue_first is refused."""
    from anyact_runtime.cli import main
    from anyact_runtime.generation.generator import generate
    cue_path = tmp_path / "cue.npz"
    cue3s.save(cue_path)
    base = ["generate", "--cue", str(cue_path), "--text", "a person moves", "--seed", "2", "--refine", "0"]
    assert main(base + ["-o", str(tmp_path / "text_first.bvh")]) == 0
    assert main(base + ["--cue-first", "-o", str(tmp_path / "cue_first.bvh")]) == 0
    a = (tmp_path / "cue_first.bvh").read_bytes()
    assert a != (tmp_path / "text_first.bvh").read_bytes()
    generate(text="a person moves", cue=str(cue_path), seed=2, refine=0, cue_first=True).save_bvh(tmp_path / "api.bvh")
    assert (tmp_path / "api.bvh").read_bytes() == a
    with pytest.raises(AnyActError, match="cue_first must be true or false"):
        generate(text="a person moves", cue=str(cue_path), seed=2, cue_first="yes")
