"""recover.py on the shipped graphs (models/base, models/condition), whatever their weight storage
(fp32, or fp16 / fp16+int8 written by anyact_export.compact): every recovery succeeds (it runs its
own parity check) and the torch module computes what onnxruntime computes on fresh random inputs
(other shapes and seeds than the built-in check), within 1e-4 of the output's scale."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from anyact_export.adapter import CueMaskGraph  # noqa: E402
from anyact_training.adapters.adapter import Adapter  # noqa: E402
from anyact_training.models import recover as R  # noqa: E402

pytestmark = pytest.mark.torch

MODELS = Path(__file__).resolve().parents[1] / "models"
BASE, COND = MODELS / "base", MODELS / "condition"
TOL = 1e-4


def _ort(path, feeds):
    import onnxruntime as ort
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return sess.run(None, {k: v.numpy() for k, v in feeds.items()})[0]


def _assert_close(got, ref):
    assert got.shape == ref.shape and np.isfinite(got).all()
    err = float(np.abs(got - ref).max())
    assert err <= TOL * max(1.0, float(np.abs(ref).max())), err


def _feeds(c, seed, b=2):
    g = torch.Generator().manual_seed(seed)
    n = c.max_tokens
    text = torch.randn(b, c.text_dim, generator=g)
    return {"tokens": torch.randint(0, c.num_codes + 2, (b, n), generator=g),  # codes + mask / pad ids
            "text": text / text.norm(dim=1, keepdim=True), "drop": torch.tensor([0.0, 1.0])[:b],
            "lengths": torch.tensor([n, n // 3])[:b]}


@pytest.fixture(scope="module")
def base():
    m = R.mask_transformer_from_onnx(BASE / "mask_transformer.onnx")  # config from models/base/base.json
    card = json.loads((BASE / "base.json").read_text())
    assert m.c.to_dict() == card["config"]["transformer"]
    return m


def test_mask_transformer(base):
    feeds = _feeds(base.c, seed=101)
    with torch.no_grad():
        got = base(*feeds.values()).numpy()
    _assert_close(got, _ort(BASE / "mask_transformer.onnx", feeds))


def test_residual_transformer():
    r = R.residual_transformer_from_onnx(BASE / "residual_transformer.onnx")
    c = r.c
    feeds = _feeds(c, seed=102)
    g = torch.Generator().manual_seed(103)
    feeds = {"tokens": torch.randint(0, c.num_codes, (2, c.max_tokens, c.num_quantizers), generator=g),
             "q": torch.tensor([2, c.num_quantizers - 1]), **{k: feeds[k] for k in ("text", "drop", "lengths")}}
    with torch.no_grad():
        got = r(*feeds.values()).numpy()
    _assert_close(got, _ort(BASE / "residual_transformer.onnx", feeds))


def test_decoder():
    tok, mean, std = R.decoder_from_onnx(BASE / "decoder.onnx")
    assert mean.shape == std.shape == (tok.c.feature_dim,) and (std > 0).all()
    g = torch.Generator().manual_seed(104)
    tokens = torch.randint(0, tok.c.codebook_size, (2, 13, tok.c.num_quantizers), generator=g)
    with torch.no_grad():
        got = (tok.decode(tokens) * torch.from_numpy(std) + torch.from_numpy(mean)).numpy()
    assert got.shape == (2, 4 * 13, tok.c.feature_dim)
    _assert_close(got, _ort(BASE / "decoder.onnx", {"tokens": tokens}))


def test_cue_adapter(base):
    ad = R.cue_adapter_from_onnx(COND / "mask_transformer_cue.onnx", base)
    assert isinstance(ad, Adapter) and ad.kind == "local2d"
    c = base.c
    feeds = _feeds(c, seed=105)
    g = torch.Generator().manual_seed(106)
    feeds["cue"] = torch.randn(2, 4 * c.max_tokens, 30, generator=g)
    feeds["cue_drop"] = torch.tensor([0.0, 0.0])
    with torch.no_grad():
        got = CueMaskGraph(base, ad)(*feeds.values()).numpy()
        plain = base(*list(feeds.values())[:4]).numpy()
    _assert_close(got, _ort(COND / "mask_transformer_cue.onnx", feeds))
    assert np.abs(got - plain).max() > 1e-2  # the shipped adapter changes the logits
