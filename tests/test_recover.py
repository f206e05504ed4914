"""recover.py on tiny models: torch modules rebuilt from graphs written by the real exporters
(`export_models`, `export_cue_graph`) carry exactly the exported weights and compute what the
graphs compute, also for graphs whose weights are stored as fp16 / fp16+int8
(`anyact_export.compact.store_fp16`); a graph with a missing or mis-shaped initializer is refused
with an error naming it. The shipped graphs: tests/test_recover_shipped.py."""
from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")
from onnx import numpy_helper  # noqa: E402

from anyact_export.adapter import CueMaskGraph, export_cue_graph  # noqa: E402
from anyact_export.generator import export_models, tiny_models  # noqa: E402
from anyact_training.adapters.adapter import Adapter  # noqa: E402
from anyact_training.models import recover as R  # noqa: E402
from anyact_training.models.generator import TransformerConfig  # noqa: E402
from anyact_training.models.tokenizer import TokenizerConfig  # noqa: E402

pytestmark = pytest.mark.torch

try:
    from anyact_export import compact as C
    from anyact_export import fp16_storage as S
except ImportError:  # the compact storage is not there (yet)
    C = S = None

GRAPHS = ("base/mask_transformer.onnx", "base/residual_transformer.onnx", "base/decoder.onnx",
          "condition/mask_transformer_cue.onnx")
FP32, FP16, FP16_INT8 = "fp32", "fp16", "fp16+int8"


def _jitter(module, g, scale=0.05):
    """Give every parameter distinct values. torch.onnx merges initializers of identical value
    (e.g. untouched LayerNorms: all ones), which a by-name recovery cannot undo (see
    test_merged_initializers_are_refused); trained weights never coincide."""
    with torch.no_grad():
        for p in module.parameters():
            p.add_(scale * torch.randn(p.shape, generator=g))
    return module


def _ort(path, feeds):
    import onnxruntime as ort
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return sess.run(None, {k: v.numpy() for k, v in feeds.items()})[0]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """tmp/base/{4 graphs, base.json} and tmp/condition/mask_transformer_cue.onnx, the layout
    base_config expects (models/base/base.json two levels above a graph)."""
    root = tmp_path_factory.mktemp("tiny_fp32")
    tok, mask, res, length = tiny_models(seed=0)
    g = torch.Generator().manual_seed(11)
    for m in (tok, mask, res, length):
        _jitter(m, g)
    rng = np.random.default_rng(0)
    mean = rng.normal(size=257).astype(np.float32)
    std = rng.uniform(0.5, 2.0, 257).astype(np.float32)
    export_models(root / "base", tok, mask, res, length, mean, std)
    ad = Adapter(mask, "local2d").eval()
    _jitter(ad, g)  # its blocks start as copies of the base's (identical values: merged)
    with torch.no_grad():  # the zero linears: a trained adapter is not a no-op
        for zo in list(ad.zero_out) + [ad.zero_in]:
            torch.nn.init.normal_(zo.weight, std=0.3, generator=g)
            torch.nn.init.normal_(zo.bias, std=0.1, generator=g)
    export_cue_graph(root / "condition", mask, ad)
    return {"root": root, "tok": tok, "mask": mask, "res": res, "adapter": ad, "mean": mean, "std": std}


@pytest.fixture(scope="module", params=[FP32, FP16, FP16_INT8])
def stored(request, tiny, tmp_path_factory):
    """(storage, folder): the tiny graphs as exported, or rewritten by compact.store_fp16."""
    storage = request.param
    if storage == FP32:
        return storage, tiny["root"]
    if C is None or not hasattr(C, "store_fp16"):
        pytest.skip("anyact_export.compact.store_fp16 does not exist: no fp16-stored graphs to recover from")
    root = tmp_path_factory.mktemp("tiny_" + storage.replace("+", "_"))
    (root / "base").mkdir()
    shutil.copy(tiny["root"] / "base" / "base.json", root / "base" / "base.json")
    for rel in GRAPHS:
        (root / rel).parent.mkdir(exist_ok=True)
        rep = C.store_fp16(tiny["root"] / rel, root / rel, residual=storage == FP16_INT8)
        assert rep["converted"] > 0 and C.storage(onnx.load(str(root / rel))) == storage
    return storage, root


@pytest.fixture(scope="module")
def recovered_mask(stored):
    return R.mask_transformer_from_onnx(stored[1] / "base" / "mask_transformer.onnx")  # config from base/base.json


def _assert_weights(got: dict, want: dict, storage: str, keys=None):
    """Every recovered tensor is the exported one: exactly for fp32 storage (and for the small
    tensors compact leaves fp32); the fp16-rounded value for fp16; within a small fraction of
    the fp16 rounding error for fp16+int8 (the int8 correction is applied)."""
    keys = list(want) if keys is None else keys
    assert keys and set(keys) <= set(got)
    big = 0
    for k in keys:
        a, b = got[k].float(), want[k].float()
        assert a.shape == b.shape, k
        if storage == FP32 or b.numel() < S.MIN_ELEMENTS:
            assert torch.equal(a, b), (k, float((a - b).abs().max()))
            continue
        big += 1
        rounded = b.half().float()
        if storage == FP16:
            assert torch.equal(a, rounded), (k, float((a - rounded).abs().max()))
        else:
            err, err16 = float((a - b).abs().max()), float((rounded - b).abs().max())
            assert err16 > 0 and err < err16 / 20, (k, err, err16)
    assert storage == FP32 or big > 0  # the case checks something


def _mask_feeds(c, b=4, n=11, seed=21):
    g = torch.Generator().manual_seed(seed)
    return {"tokens": torch.randint(0, c.num_codes + 2, (b, n), generator=g),  # + mask / pad ids
            "text": torch.randn(b, c.text_dim, generator=g), "drop": torch.tensor([0.0, 1.0, 0.0, 1.0])[:b],
            "lengths": torch.tensor([n, n - 3, 2, n])[:b]}


def _close(got, ref, tol):
    err = float(np.abs(got - ref).max())
    assert err <= tol * max(1.0, float(np.abs(ref).max())), err


def test_base_config_reads_the_card_beside_the_graphs(tiny):
    c, tc = R.base_config(tiny["root"])
    assert isinstance(c, TransformerConfig) and isinstance(tc, TokenizerConfig)
    assert c == tiny["mask"].c and tc == tiny["tok"].c
    card = json.loads((tiny["root"] / "base" / "base.json").read_text())
    assert card["config"]["num_quantizers"] == c.num_quantizers == 3


def test_mask_transformer(stored, recovered_mask, tiny):
    storage, root = stored
    path = root / "base" / "mask_transformer.onnx"
    m = recovered_mask
    assert not m.training and m.c == tiny["mask"].c
    _assert_weights(m.state_dict(), tiny["mask"].state_dict(), storage)
    feeds = _mask_feeds(m.c)
    with torch.no_grad():
        got = m(*feeds.values()).numpy()
        orig = tiny["mask"](*feeds.values()).numpy()
    _close(got, _ort(path, feeds), 1e-5)
    if storage == FP32:
        np.testing.assert_array_equal(got, orig)
        # an explicit config gives the same module
        m2 = R.mask_transformer_from_onnx(path, tiny["mask"].c)
        assert all(torch.equal(a, b) for a, b in zip(m2.state_dict().values(), m.state_dict().values()))


def test_residual_transformer(stored, tiny):
    storage, root = stored
    path = root / "base" / "residual_transformer.onnx"
    r = R.residual_transformer_from_onnx(path)
    _assert_weights(r.state_dict(), tiny["res"].state_dict(), storage)
    c = r.c
    g = torch.Generator().manual_seed(22)
    feeds = {"tokens": torch.randint(0, c.num_codes, (4, 10, c.num_quantizers), generator=g),
             "q": torch.tensor([1, 2, 2, 1]), "text": torch.randn(4, c.text_dim, generator=g),
             "drop": torch.tensor([0.0, 0.0, 1.0, 1.0]), "lengths": torch.tensor([10, 4, 10, 7])}
    with torch.no_grad():
        got = r(*feeds.values()).numpy()
        orig = tiny["res"](*feeds.values()).numpy()
    _close(got, _ort(path, feeds), 1e-5)
    if storage == FP32:
        np.testing.assert_array_equal(got, orig)


def test_decoder(stored, tiny):
    storage, root = stored
    path = root / "base" / "decoder.onnx"
    tok, mean, std = R.decoder_from_onnx(path)
    np.testing.assert_array_equal(mean, tiny["mean"])
    np.testing.assert_array_equal(std, tiny["std"])
    got_sd, want_sd = tok.state_dict(), tiny["tok"].state_dict()
    shipped = [k for k in want_sd if k.startswith("decoder.") or k.endswith(".codes")]
    assert any(k.endswith(".codes") for k in shipped) and any(k.startswith("decoder.") for k in shipped)
    _assert_weights(got_sd, want_sd, storage, shipped)
    # the encoder is a fresh one (not the exported tokenizer's, not the probe's noise)
    enc = [k for k in want_sd if k.startswith("encoder.") and k.endswith("weight")]
    assert enc and all(not torch.equal(got_sd[k], want_sd[k]) for k in enc)
    # the EMA state agrees with the codes, so an update does not re-initialise a book
    for b in range(tok.c.num_quantizers):
        key = f"rvq.books.{b}."
        assert bool(got_sd[key + "initialised"])
        assert torch.equal(got_sd[key + "ema_sum"], got_sd[key + "codes"])
    g = torch.Generator().manual_seed(23)
    tokens = torch.randint(0, tok.c.codebook_size, (2, 6, tok.c.num_quantizers), generator=g)
    with torch.no_grad():
        got = (tok.decode(tokens) * torch.from_numpy(std) + torch.from_numpy(mean)).numpy()
        orig = (tiny["tok"].decode(tokens) * torch.from_numpy(std) + torch.from_numpy(mean)).numpy()
    assert got.shape == (2, 24, 257)
    _close(got, _ort(path, {"tokens": tokens}), 1e-5)
    if storage == FP32:
        np.testing.assert_allclose(got, orig, rtol=0, atol=1e-7 * max(1.0, np.abs(orig).max()))


def test_cue_adapter(stored, recovered_mask, tiny):
    storage, root = stored
    base = recovered_mask
    path = root / "condition" / "mask_transformer_cue.onnx"
    ad = R.cue_adapter_from_onnx(path, base)
    assert isinstance(ad, Adapter) and ad.kind == "local2d" and not ad.training
    _assert_weights(ad.state_dict(), tiny["adapter"].state_dict(), storage)
    c = base.c
    g = torch.Generator().manual_seed(24)
    b, n = 4, 9
    feeds = {**_mask_feeds(c, b, n, seed=25), "cue": torch.randn(b, 4 * n, 30, generator=g),
             "cue_drop": torch.tensor([0.0, 0.0, 1.0, 0.0])}
    graph = CueMaskGraph(base, ad)
    with torch.no_grad():
        got = graph(*feeds.values()).numpy()
        orig = CueMaskGraph(tiny["mask"], tiny["adapter"])(*feeds.values()).numpy()
        plain = base(*list(feeds.values())[:4]).numpy()
    _close(got, _ort(path, feeds), 1e-5)
    if storage == FP32:
        np.testing.assert_array_equal(got, orig)
    # the adapter does something (rows with the cue on), and cue_drop = 1 is the plain base
    assert np.abs(got[[0, 1, 3]] - plain[[0, 1, 3]]).max() > 1e-2
    np.testing.assert_allclose(got[2], plain[2], atol=1e-5)


def test_cue_adapter_refuses_another_base(tiny):
    """The cue graph's base must be the given base, up to fp16 rounding only: one tensor 1% off is
    refused, and named."""
    import copy
    other = copy.deepcopy(tiny["mask"])
    with torch.no_grad():
        other.backbone.blocks[1].ln2.bias.mul_(1.01)
    with pytest.raises(R.RecoveryError, match=r"base weights \(backbone\.blocks\.1\.ln2\.bias\) differ from the given base"):
        R.cue_adapter_from_onnx(tiny["root"] / "condition" / "mask_transformer_cue.onnx", other)
    # a warm start on a fine-tuned base takes the adapter alone, unchanged
    ad = R.cue_adapter_from_onnx(tiny["root"] / "condition" / "mask_transformer_cue.onnx", other, same_base=False)
    _assert_weights(ad.state_dict(), tiny["adapter"].state_dict(), FP32)


def test_cue_adapter_on_a_base_stored_otherwise(tiny, tmp_path):
    """compact may store the base graph and the cue graph differently: a cue graph with fp16
    weights still recovers on the fp32 base (its base copy differs by fp16 rounding only)."""
    if C is None or not hasattr(C, "store_fp16"):
        pytest.skip("anyact_export.compact.store_fp16 does not exist: no fp16-stored graphs to recover from")
    path = tmp_path / "mask_transformer_cue.onnx"
    C.store_fp16(tiny["root"] / "condition" / "mask_transformer_cue.onnx", path)
    ad = R.cue_adapter_from_onnx(path, tiny["mask"])
    _assert_weights(ad.state_dict(), tiny["adapter"].state_dict(), FP16)


# ---- broken graphs -------------------------------------------------------------------------------

def _generated_name(path):
    """The first initializer under a name torch.onnx generated (a transposed nn.Linear weight)."""
    return next(i.name for i in onnx.load(str(path)).graph.initializer if i.name.startswith("onnx::MatMul"))


def _recover(rel, root, tiny):
    path = root / rel
    if rel.endswith("mask_transformer.onnx"):
        return R.mask_transformer_from_onnx(path)
    if rel.endswith("residual_transformer.onnx"):
        return R.residual_transformer_from_onnx(path)
    if rel.endswith("decoder.onnx"):
        return R.decoder_from_onnx(path)
    return R.cue_adapter_from_onnx(path, tiny["mask"])


BROKEN = [("base/mask_transformer.onnx", None, "missing"), ("base/mask_transformer.onnx", None, "shape"),
          ("base/residual_transformer.onnx", "heads", "shape"), ("base/decoder.onnx", "tok.rvq.books.1.codes", "missing"),
          ("base/decoder.onnx", "mean", "shape"), ("base/decoder.onnx", "tok.decoder.net.4.weight", "shape"),
          ("condition/mask_transformer_cue.onnx", "adapter.pos", "missing")]  # None: a generated name


@pytest.mark.parametrize("rel,name,how", BROKEN)
def test_broken_initializer_is_named(tiny, tmp_path, rel, name, how):
    src = tiny["root"] / rel
    name = name or _generated_name(src)
    model = onnx.load(str(src))
    inits = model.graph.initializer
    k = next(i for i, t in enumerate(inits) if t.name == name)
    if how == "missing":
        del inits[k]
    else:
        a = numpy_helper.to_array(inits[k])
        inits[k].CopyFrom(numpy_helper.from_array(np.zeros((a.shape[0] + 1,) + a.shape[1:], a.dtype), name))
    shutil.copytree(tiny["root"], tmp_path / "m")
    onnx.save(model, str(tmp_path / "m" / rel))
    with pytest.raises(R.RecoveryError) as e:
        _recover(rel, tmp_path / "m", tiny)
    msg = str(e.value)
    assert msg.startswith(str(tmp_path / "m" / rel) + ": "), msg
    msg = msg.replace(str(tmp_path / "m" / rel), "<graph>")  # the tmp path holds the test's id
    assert re.search(re.escape(name) + r"\b", msg), msg
    assert ("missing" in msg) if how == "missing" else ("shape" in msg and str(a.shape[0] + 1) in msg), msg


def test_merged_initializers_are_refused(tmp_path):
    """Untouched tiny_models(): torch.onnx stores all-ones LayerNorm weights once, so the probe's
    names are not all in the graph: a clear error, never silently misplaced weights."""
    from anyact_export.generator import example_inputs, export_onnx
    mask = tiny_models(seed=0)[1]
    tokens, text, drop, lengths, _ = example_inputs(mask.c)  # as export_models writes the graph
    (tmp_path / "base").mkdir()
    export_onnx(mask, (tokens[..., 0], text, drop, lengths), tmp_path / "base" / "mask_transformer.onnx",
            ["tokens", "text", "drop", "lengths"], ["logits"], {"tokens": {0: "batch", 1: "tokens"}})
    with pytest.raises(R.RecoveryError, match=r"initializer '.*ln.*' is missing.*merged"):
        R.mask_transformer_from_onnx(tmp_path / "base" / "mask_transformer.onnx", mask.c)
