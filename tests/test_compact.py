"""fp16 weight storage (anyact_export.compact): the rewrite keeps fp32 compute on fp16-rounded
weights, leaves alone what fp16 cannot hold, is idempotent, and `compact` replaces a graph (and
its card entry) only when the parity check passes. Also: the shipped cards match the shipped
graphs and record how each graph stores its weights."""
from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from anyact_export import compact as C  # noqa: E402
from anyact_export import fp16_storage as S  # noqa: E402
from anyact_export import parity as P  # noqa: E402
from anyact_runtime.resources import MODEL_KINDS, models_dir  # noqa: E402
from anyact_runtime.sessions import session  # noqa: E402

pytestmark = pytest.mark.torch


def _sha(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def tiny_base(tmp_path_factory):
    pytest.importorskip("torch")
    from anyact_export.generator import export_models, tiny_models
    out = tmp_path_factory.mktemp("tiny_base")
    tok, mask, res, length = tiny_models(seed=3)
    rng = np.random.default_rng(0)
    export_models(out, tok, mask, res, length, rng.normal(size=257).astype(np.float32),
                  rng.uniform(0.5, 2, 257).astype(np.float32))
    return out


@pytest.fixture
def base_copy(tiny_base, tmp_path):
    d = tmp_path / "base"
    shutil.copytree(tiny_base, d)
    return d


def _mask_feeds(n=7):
    rng = np.random.default_rng(1)
    return {"tokens": rng.integers(0, 25, (2, n)), "text": rng.normal(size=(2, 384)).astype(np.float32),
            "drop": np.array([0.0, 1.0], np.float32), "lengths": np.full(2, n, np.int64)}


def test_store_fp16_is_fp32_compute_on_rounded_weights(tiny_base, tmp_path):
    src = tiny_base / "mask_transformer.onnx"
    dst = tmp_path / "m16.onnx"
    rep = C.store_fp16(src, dst)
    assert rep["converted"] > 0 and rep["bytes_after"] < 0.75 * rep["bytes_before"]
    m = onnx.load(str(dst))
    assert C.storage(m) == "fp16" and C.storage(onnx.load(str(src))) == "fp32"
    big = [t for t in m.graph.initializer if np.prod(t.dims) >= S.MIN_ELEMENTS]
    assert big and all(t.data_type == TensorProto.FLOAT16 for t in big)
    small = [t for t in m.graph.initializer if t.data_type == TensorProto.FLOAT]
    assert small and all(np.prod(t.dims) < S.MIN_ELEMENTS for t in small)  # biases, norms stay fp32
    casts = [n for n in m.graph.node if n.op_type == "Cast" and n.name.startswith("fp16_storage_cast")]
    assert len(casts) == rep["converted"] and all(a.i == TensorProto.FLOAT for n in casts for a in n.attribute)
    assert [o.type.tensor_type.elem_type for o in m.graph.output] == [TensorProto.FLOAT]
    # the reference: the same graph with its fp32 weights rounded through fp16
    ref = onnx.load(str(src))
    for t in ref.graph.initializer:
        a = numpy_helper.to_array(t)
        if a.dtype == np.float32 and a.size >= S.MIN_ELEMENTS:
            t.CopyFrom(numpy_helper.from_array(a.astype(np.float16).astype(np.float32), t.name))
    onnx.save(ref, str(tmp_path / "rounded.onnx"))
    feeds = _mask_feeds()
    got = session(dst).run(None, feeds)[0]
    np.testing.assert_array_equal(got, session(tmp_path / "rounded.onnx").run(None, feeds)[0])
    full = session(src).run(None, feeds)[0]
    assert 0 < np.abs(got - full).max() < 1e-2 * np.abs(full).max()
    # readers of weights by name find every one, with the values the graph computes with
    w = S.fp32_initializers(dst)
    ref_w = {t.name: numpy_helper.to_array(t) for t in ref.graph.initializer}
    assert w.keys() == ref_w.keys()
    assert all(w[k].dtype == ref_w[k].dtype and np.array_equal(w[k], ref_w[k]) for k in w)
    by_name = {t.name: t for t in m.graph.initializer}
    assert all(by_name[t.name].data_type == TensorProto.FLOAT16 for t in big)
    # idempotent: nothing left to convert
    rep2 = C.store_fp16(dst, dst)
    assert rep2["converted"] == 0 and rep2["fp32_weight_bytes_left"] == rep["fp32_weight_bytes_left"]


def test_residual_storage_is_closer_to_fp32(tiny_base, tmp_path):
    src = tiny_base / "residual_transformer.onnx"
    r16 = C.store_fp16(src, tmp_path / "r16.onnx")
    r24 = C.store_fp16(src, tmp_path / "r24.onnx", residual=True)
    assert r24["storage"] == "fp16+int8" and r24["converted"] == r16["converted"]
    assert r16["bytes_after"] < r24["bytes_after"] < 0.85 * r24["bytes_before"]
    m = onnx.load(str(tmp_path / "r24.onnx"))
    assert sum(t.data_type == TensorProto.INT8 for t in m.graph.initializer) == r24["converted"]
    # every converted weight is there under its own name (its fp16 part)
    by_name = {t.name: t for t in m.graph.initializer}
    big = [t.name for t in onnx.load(str(src)).graph.initializer if np.prod(t.dims) >= S.MIN_ELEMENTS]
    assert big and all(by_name[n].data_type == TensorProto.FLOAT16 for n in big)
    rng = np.random.default_rng(2)
    feeds = {"tokens": rng.integers(0, 24, (2, 6, 3)), "q": np.array([1, 2]),
             "text": rng.normal(size=(2, 384)).astype(np.float32),
             "drop": np.zeros(2, np.float32), "lengths": np.full(2, 6, np.int64)}
    full = session(src).run(None, feeds)[0]
    e16 = np.abs(session(tmp_path / "r16.onnx").run(None, feeds)[0] - full).max()
    got = session(tmp_path / "r24.onnx").run(None, feeds)[0]
    e24 = np.abs(got - full).max()
    assert 0 < e24 < e16 / 10, (e16, e24)
    # fp32_initializers gives exactly the weights the session folds: a plain fp32 graph made of
    # them computes the same numbers, and they are close to the original weights
    w = S.fp32_initializers(tmp_path / "r24.onnx")
    orig = onnx.load(str(src))
    for t in orig.graph.initializer:
        a = numpy_helper.to_array(t)
        assert w[t.name].shape == a.shape and np.abs(w[t.name] - a).max() <= 2e-3 * max(np.abs(a).max(), 1e-6) / 254 + 1e-12
        t.CopyFrom(numpy_helper.from_array(w[t.name].astype(a.dtype), t.name))
    assert len(w) == len(orig.graph.initializer)
    onnx.save(orig, str(tmp_path / "rebuilt.onnx"))
    np.testing.assert_array_equal(session(tmp_path / "rebuilt.onnx").run(None, feeds)[0], got)


def test_store_fp16_keeps_what_fp16_cannot_hold(tmp_path):
    rng = np.random.default_rng(0)
    w_ok = rng.normal(size=(64, 64)).astype(np.float32)
    w_big = w_ok * 1e6           # above 65504
    w_tiny = w_ok * 1e-9         # below fp16's subnormals: would become 0
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 64])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 64])
    nodes = [helper.make_node("MatMul", ["x", "w_ok"], ["a"]), helper.make_node("MatMul", ["a", "w_big"], ["b"]),
             helper.make_node("MatMul", ["b", "w_tiny"], ["y"])]
    inits = [numpy_helper.from_array(w, n) for w, n in ((w_ok, "w_ok"), (w_big, "w_big"), (w_tiny, "w_tiny"))]
    model = helper.make_model(helper.make_graph(nodes, "g", [x], [y], inits), opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(tmp_path / "g.onnx"))
    rep = C.store_fp16(tmp_path / "g.onnx", tmp_path / "g16.onnx")
    assert rep["converted"] == 1
    assert {k["name"]: k["why"].split()[0] for k in rep["kept_fp32"]} == {"w_big": "outside", "w_tiny": "fp16"}
    xv = rng.normal(size=(1, 64)).astype(np.float32)
    a = session(tmp_path / "g.onnx").run(None, {"x": xv})[0]
    b = session(tmp_path / "g16.onnx").run(None, {"x": xv})[0]
    np.testing.assert_allclose(b, a, rtol=5e-3, atol=1e-3 * np.abs(a).max())


def test_store_fp16_refuses_non_onnx(tmp_path):
    (tmp_path / "x.onnx").write_bytes(b"not a graph")
    with pytest.raises(C.CompactError, match="not a readable ONNX graph"):
        C.store_fp16(tmp_path / "x.onnx", tmp_path / "y.onnx")


def test_compact_in_place_updates_the_card(base_copy):
    graph = base_copy / "decoder.onnx"
    old_sha, old_bytes = _sha(graph), graph.stat().st_size
    lines = []
    fields = C.compact(graph, log=lines.append, prompts=("a person walks forward",), seeds=(0,))
    assert fields["weights_storage"] == "fp16" and fields["storage_parity"]["fp16"]["passed"] is True
    assert list(fields["storage_parity"]) == ["fp16"]  # the first storage that passes is kept
    card = json.loads((base_copy / "base.json").read_text())
    entry = card["graphs"]["decoder.onnx"]
    assert entry["sha256"] == _sha(graph) != old_sha and entry["bytes"] == graph.stat().st_size < old_bytes
    assert entry["fp32_sha256"] == old_sha and entry["weights_storage"] == "fp16"
    assert entry["storage_parity"]["fp16"]["features_max_abs"] <= P.DECODER_TOLERANCE["features_max_abs"]
    assert card["graphs"]["mask_transformer.onnx"].get("weights_storage") is None  # only this graph
    assert C.storage(onnx.load(str(graph))) == "fp16"
    # a second run does nothing; the CLI says so
    assert C.compact(graph, log=lines.append)["unchanged"] is True
    assert C.main([str(graph)]) == 0
    assert _sha(graph) == entry["sha256"]


def test_compact_keeps_fp32_when_parity_fails(base_copy, monkeypatch):
    graph = base_copy / "mask_transformer.onnx"
    old_sha = _sha(graph)
    real = C.store_fp16

    def perturbed(src, dst, **kw):  # a rewrite that changes the model: the check must catch it
        rep = real(src, dst, **kw)
        m = onnx.load(str(dst))
        for t in m.graph.initializer:
            if t.data_type == TensorProto.FLOAT16:
                t.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(t) * np.float16(1.5), t.name))
        onnx.save(m, str(dst))
        return rep

    monkeypatch.setattr(C, "store_fp16", perturbed)
    lines = []
    fields = C.compact(graph, log=lines.append, prompts=("a person walks forward", None), seeds=(0, 1))
    assert fields["weights_storage"] == "fp32" and list(fields["storage_parity"]) == ["fp16", "fp16+int8"]
    for parity in fields["storage_parity"].values():
        assert parity["passed"] is False and parity["sequences_differing"] > 0
    assert _sha(graph) == old_sha and C.storage(onnx.load(str(graph))) == "fp32"
    assert any("FAILED" in line for line in lines) and "kept fp32" in lines[-2]
    entry = json.loads((base_copy / "base.json").read_text())["graphs"]["mask_transformer.onnx"]
    assert entry["sha256"] == old_sha and entry["weights_storage"] == "fp32"
    # not checked again unless asked
    lines.clear()
    assert C.compact(graph, log=lines.append)["unchanged"] is True and "failed its parity check before" in lines[0]


def test_compact_refuses_a_stale_card(base_copy):
    card = json.loads((base_copy / "base.json").read_text())
    card["graphs"]["length_estimator.onnx"]["sha256"] = "0" * 64
    (base_copy / "base.json").write_text(json.dumps(card))
    with pytest.raises(C.CompactError, match="stale"):
        C.compact(base_copy / "length_estimator.onnx", log=lambda _: None)
    assert C.main([str(base_copy / "length_estimator.onnx")]) == 2
    with pytest.raises(C.CompactError, match="no parity check"):
        P.check_parity(base_copy / "base.json", base_copy / "base.json")


def test_token_parity_tells_different_graphs_apart(tiny_base, tmp_path):
    """The token check is not vacuous: the fp32 graph against itself passes, a graph with other
    weights fails."""
    pytest.importorskip("torch")
    from anyact_export.generator import export_models, tiny_models
    graph = tiny_base / "mask_transformer.onnx"
    same = P.check_parity(graph, graph, prompts=("a person walks forward",), seeds=(0,))
    assert same["passed"] and same["sequences_differing"] == 0 and same["logits_max_abs_diff"] == 0
    other = tmp_path / "other"
    tok, mask, res, length = tiny_models(seed=4)
    export_models(other, tok, mask, res, length, np.zeros(257, np.float32), np.ones(257, np.float32))
    diff = P.check_parity(graph, other / "mask_transformer.onnx", prompts=("a person walks forward",), seeds=(0, 1))
    assert not diff["passed"] and diff["sequences_differing"] > 0


# ------------------------------------------------------------------------------------------------
# the shipped models

def _entries(card, path=()):
    if isinstance(card, dict):
        if "sha256" in card:
            yield path, card
        for k, v in card.items():
            yield from _entries(v, path + (k,))


def _graph_entries():
    out = []
    for kind in MODEL_KINDS:
        for card_path in sorted((models_dir() / kind).glob("*.json")):
            card = json.loads(card_path.read_text())
            for path, e in _entries(card):
                name = e.get("file") or (path[-1] if path and path[-1].endswith(".onnx") else None)
                name = name or next(p.name for p in card_path.parent.glob("*.onnx") if _sha(p) == e["sha256"])
                out.append((card_path.parent / name, e))
    return out


def test_shipped_cards_record_each_graph_and_its_storage():
    entries = _graph_entries()
    graphs = sorted(p for kind in MODEL_KINDS for p in (models_dir() / kind).glob("*.onnx"))
    assert sorted(p for p, _ in entries) == graphs and len(graphs) == 9  # + models/vfe/blazepose.onnx
    for path, e in entries:
        assert _sha(path) == e["sha256"], path
        if "bytes" in e:
            assert e["bytes"] == path.stat().st_size, path
        stored = C.storage(onnx.load(str(path), load_external_data=False))
        assert e.get("weights_storage", "fp32") == stored, path
        if stored != "fp32" and "parity_vs_tflite" in e:  # converted from TFLite: parity against the source
            tol = e["parity_vs_tflite"]["shipped_graph"]
            assert tol["max_landmark_diff_px"] < 0.5 and tol["max_presence_diff"] < 1e-3, path
        elif stored != "fp32":
            assert e["storage_parity"][stored]["passed"] is True, path
            assert e["fp32_sha256"] != e["sha256"], path


def test_shipped_cue_graph_agrees_with_the_base_graph():
    """Whatever the two graphs' storage, the cue graph's base part computes what the base graph
    does, so the runtime can take the u/t guidance rows from the base graph
    (BaseGenerator.split_rows_match; compact stores the cue graph only like the base graph)."""
    from anyact_runtime.generation.generator import BaseGenerator
    gen = BaseGenerator()
    if not hasattr(gen, "split_rows_match"):
        pytest.skip("this runtime has no u/t split")
    assert gen.split_rows_match()
