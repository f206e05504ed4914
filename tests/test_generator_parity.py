"""Base generator: torch vs onnxruntime graph parity (within 1e-4) and the numpy sampling loop
vs the torch reference loop (identical tokens for the same injected draws), on a tiny randomly
initialised model exported in the test run — independent of the shipped weights."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from anyact_export.generator import example_inputs, export_models, tiny_models  # noqa: E402
from anyact_runtime.generation.generator import BaseGenerator, SampleOptions  # noqa: E402
from anyact_runtime.sessions import session  # noqa: E402
from anyact_training.models.reference import reference_tokens  # noqa: E402

pytestmark = pytest.mark.torch


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_base")
    tok, mask, res, length = tiny_models()
    rng = np.random.default_rng(0)
    mean, std = rng.normal(size=257).astype(np.float32), rng.uniform(0.5, 2, 257).astype(np.float32)
    export_models(out, tok, mask, res, length, mean, std)
    return out, tok, mask, res, length, mean, std


def test_graphs_match_torch(tiny):
    out, tok, mask, res, length, mean, std = tiny
    c = mask.c
    for b, n in ((1, 1), (3, 5), (2, 12)):  # other shapes than the export's (2, 7)
        tokens, text, drop, lengths, q = example_inputs(c, b, n)
        tokens[0, 0, 0] = c.mask_id  # special ids are valid inputs
        lengths[-1] = max(1, n - 2)   # and padding
        with torch.no_grad():
            ref_mask = mask(tokens[..., 0], text, drop, lengths).numpy()
            ref_res = res(tokens, q, text, drop, lengths).numpy()
            ref_dec = tok.decode(tokens[..., :3].clamp(max=c.num_codes - 1)) * torch.from_numpy(std) + torch.from_numpy(mean)
            ref_dec = ref_dec.numpy()
            ref_len = length(text).numpy()
        common = {"text": text.numpy(), "drop": drop.numpy(), "lengths": lengths.numpy()}
        got_mask = session(out / "mask_transformer.onnx").run(None, {"tokens": tokens[..., 0].numpy(), **common})[0]
        got_res = session(out / "residual_transformer.onnx").run(None, {"tokens": tokens.numpy(), "q": q.numpy(), **common})[0]
        got_dec = session(out / "decoder.onnx").run(None, {"tokens": tokens[..., :3].clamp(max=c.num_codes - 1).numpy()})[0]
        got_len = session(out / "length_estimator.onnx").run(None, {"text": text.numpy()})[0]
        np.testing.assert_allclose(got_mask, ref_mask, atol=1e-4)
        np.testing.assert_allclose(got_res, ref_res, atol=1e-4)
        np.testing.assert_allclose(got_dec, ref_dec, atol=1e-4)
        np.testing.assert_allclose(got_len, ref_len, atol=1e-4)
        assert got_dec.shape == (b, 4 * n, 257)


@pytest.mark.parametrize("seed,n_tokens,steps", [(0, 12, 10), (1, 5, 10), (2, 9, 4), (3, 1, 1)])
def test_numpy_loop_matches_torch_reference(tiny, seed, n_tokens, steps):
    out, tok, mask, res, length, mean, std = tiny
    gen = BaseGenerator(out)
    text_vec = np.random.default_rng(seed).normal(size=384).astype(np.float32)
    draws = np.random.default_rng(100 + seed).random((steps + mask.c.num_quantizers, n_tokens, mask.c.num_codes))

    def feeder():
        it = iter(draws)
        return lambda shape: next(it).reshape(shape)

    opts = SampleOptions(steps=steps, cond_scale=4.0)
    ours = gen.sample_tokens(text_vec, n_tokens, feeder(), opts)
    ref = reference_tokens(mask, res, text_vec, n_tokens, feeder(), steps=steps, cond_scale=4.0)
    assert ours.shape == (n_tokens, mask.c.num_quantizers)
    np.testing.assert_array_equal(ours, ref)
    assert (ours >= 0).all() and (ours < mask.c.num_codes).all()  # no MASK id left


def test_loop_uses_its_draws(tiny):
    """Different draws give different tokens (the test above could not pass by accident)."""
    out, *_ = tiny
    gen = BaseGenerator(out)
    v = np.ones(384, np.float32)
    a = gen.sample_tokens(v, 12, np.random.default_rng(0).random, SampleOptions())
    b = gen.sample_tokens(v, 12, np.random.default_rng(1).random, SampleOptions())
    assert (a != b).any()
