"""Cue-guided generation: the base + 2D-LA graph vs torch (1e-4) and the three-row numpy loop
vs the torch reference (identical tokens), on tiny random models exported in the test run."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from anyact_export.adapter import CueMaskGraph, export_cue_graph  # noqa: E402
from anyact_export.generator import export_models, tiny_models  # noqa: E402
from anyact_runtime.cue.cue import Cue  # noqa: E402
from anyact_runtime.errors import AnyActError  # noqa: E402
from anyact_runtime.generation.generator import BaseGenerator, SampleOptions  # noqa: E402
from anyact_runtime.sessions import session  # noqa: E402
from anyact_training.adapters.adapter import Adapter  # noqa: E402
from anyact_training.models.reference import reference_tokens  # noqa: E402

pytestmark = pytest.mark.torch


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    base_dir, cue_dir = tmp_path_factory.mktemp("base"), tmp_path_factory.mktemp("cue")
    tok, mask, res, length = tiny_models(seed=1)
    export_models(base_dir, tok, mask, res, length, np.zeros(257, np.float32), np.ones(257, np.float32))
    torch.manual_seed(2)
    ad = Adapter(mask, "local2d").eval()
    for zo in list(ad.zero_out) + [ad.zero_in]:  # a trained adapter is not a no-op
        torch.nn.init.normal_(zo.weight, std=0.3)
    export_cue_graph(cue_dir, mask, ad)
    return base_dir, cue_dir, mask, res, ad


def test_cue_graph_matches_torch(tiny):
    _, cue_dir, mask, _, ad = tiny
    graph = CueMaskGraph(mask, ad)
    g = torch.Generator().manual_seed(3)
    for b, n in ((3, 5), (1, 12), (4, 2)):
        args = (torch.randint(0, mask.c.num_codes, (b, n), generator=g), torch.randn(b, 384, generator=g),
                torch.randint(0, 2, (b,), generator=g).float(), torch.full((b,), n, dtype=torch.long),
                torch.randn(b, 4 * n, 30, generator=g), torch.randint(0, 2, (b,), generator=g).float())
        with torch.no_grad():
            ref = graph(*args).numpy()
        names = ["tokens", "text", "drop", "lengths", "cue", "cue_drop"]
        got = session(cue_dir / "mask_transformer_cue.onnx").run(None, {k: v.numpy() for k, v in zip(names, args)})[0]
        np.testing.assert_allclose(got, ref, atol=1e-4)
    # cue_drop = 1 gives exactly the plain base
    with torch.no_grad():
        a = graph(args[0], args[1], args[2], args[3], args[4], torch.ones(len(args[0])))
        np.testing.assert_allclose(a.numpy(), mask(*args[:4]).numpy(), atol=1e-6)


@pytest.mark.parametrize("seed,n_tokens", [(0, 12), (1, 3)])
def test_three_row_loop_matches_torch_reference(tiny, seed, n_tokens):
    base_dir, cue_dir, mask, res, ad = tiny
    gen = BaseGenerator(base_dir, cue_model_dir=cue_dir)
    rng = np.random.default_rng(seed)
    text_vec = rng.normal(size=384).astype(np.float32)
    cue_feat = rng.normal(size=(4 * n_tokens, 30)).astype(np.float32)
    draws = np.random.default_rng(50 + seed).random((10 + mask.c.num_quantizers, n_tokens, mask.c.num_codes))

    def feeder():
        it = iter(draws)
        return lambda shape: next(it).reshape(shape)

    ours = gen.sample_tokens_cue(text_vec, cue_feat, feeder(), SampleOptions(cond_scale=4.0, cue_scale=2.0))
    ref = reference_tokens(mask, res, text_vec, n_tokens, feeder(), cond_scale=4.0, adapter=ad, cue=cue_feat, cue_scale=2.0)
    np.testing.assert_array_equal(ours, ref)
    plain = gen.sample_tokens(text_vec, n_tokens, feeder(), SampleOptions())
    assert (plain != ours).any()  # the cue changes the result
    # cue-first guidance (rows u, uc, tc): the same loop and the torch reference agree too, and it is another result
    first = gen.sample_tokens_cue(text_vec, cue_feat, feeder(), SampleOptions(cond_scale=4.0, cue_scale=2.0, cue_first=True))
    ref = reference_tokens(mask, res, text_vec, n_tokens, feeder(), cond_scale=4.0, adapter=ad, cue=cue_feat, cue_scale=2.0,
                           cue_first=True)
    np.testing.assert_array_equal(first, ref)
    ids = ours[None, :, 0]
    a = gen.guided_cue_logits(ids, text_vec, cue_feat, SampleOptions(cond_scale=4.0, cue_scale=2.0))
    b = gen.guided_cue_logits(ids, text_vec, cue_feat, SampleOptions(cond_scale=4.0, cue_scale=2.0, cue_first=True))
    u, t, tc = gen.cue_rows(ids, text_vec, cue_feat)
    np.testing.assert_allclose(a, u + 4 * (t - u) + 2 * (tc - t), atol=1e-5)
    assert np.abs(a - b).max() > 1e-3  # another combination of other rows


def test_cue_sets_length_and_limits(tiny):
    base_dir, cue_dir, *_ = tiny
    gen = BaseGenerator(base_dir, cue_model_dir=cue_dir)
    rng = np.random.default_rng(0)
    joints = rng.uniform(0, 100, size=(60, 10, 2)).astype(np.float32)  # 2 s at 30 fps -> 40 frames at 20
    cue = Cue(joints, np.ones((60, 10), bool), 30.0, (100, 100))
    m = gen.generate(None, None, 0, cue=cue)
    assert m.num_frames == 40  # 1.97 s -> 40 frames at 20 fps -> 10 whole tokens -> 40 frames
    long = Cue(rng.uniform(0, 100, size=(300, 10, 2)).astype(np.float32), np.ones((300, 10), bool), 30.0, (100, 100))
    with pytest.raises(AnyActError, match="at most"):
        gen.generate(None, None, 0, cue=long)
    with pytest.raises(AnyActError, match="either a cue or seconds"):
        gen.generate(None, 2.0, 0, cue=cue)
