"""Torch modules from the shipped ONNX graphs: the frozen base and the shipped 2D-LA as a warm start.

The shipped graphs are the only copy of the trained weights that the repository keeps (runs/ is
git-ignored and does not survive a machine). The base generator is frozen after its training (the
method), so a later adapter or tokenizer-encoder run needs the exact torch modules back:

* `mask_transformer_from_onnx(models/base/mask_transformer.onnx)` -> MaskTransformer
* `decoder_from_onnx(models/base/decoder.onnx)` -> (RVQVAE whose decoder and codebooks are the
  shipped ones and whose encoder is untrained, mean, std); `train_tokenizer --frozen-decoder`
  trains an encoder against it
* `cue_adapter_from_onnx(models/condition/mask_transformer_cue.onnx, base)` -> the 2D-LA Adapter

How: torch.onnx names every parameter it stores unchanged, except the weights of `nn.Linear`
layers, which it stores transposed under generated names (`onnx::MatMul_<n>`). We export a module
of the same configuration with known random weights through the same exporter, identify each
generated name's parameter by value, and read the shipped graph by the same names. Every
recovery is checked: the recovered module, re-run through the shipped graph on random inputs,
must agree within 1e-4 (`check_parity`), else an error says so.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.cards import BaseCard
from anyact_runtime.cue.layout import LOCAL2D_DIM, TOKEN_STRIDE
from anyact_runtime.errors import AnyActError

from .generator import MaskTransformer, TransformerConfig
from .tokenizer import RVQVAE, TokenizerConfig


class RecoveryError(AnyActError):
    pass


STORAGE_NODE_PREFIX = "fp16_storage_"  # the nodes of anyact_export.fp16_storage.store_fp16


def graph_weights(path: Path) -> dict[str, np.ndarray]:
    """Every initializer by name, as float32 with the values the graph computes with: for a graph
    whose weights are stored compactly (anyact_export.compact: an fp16 tensor under the weight's
    own name, read through Cast, for fp16+int8 plus Cast(int8) * scale) the storage is undone."""
    import onnx
    from onnx import numpy_helper
    model = onnx.load(str(path))
    vals = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
    made: dict[str, np.ndarray] = {}
    source: dict[str, str] = {}  # a storage node's output -> the stored weight it comes from
    storage = [n for n in model.graph.node if n.name.startswith(STORAGE_NODE_PREFIX)]
    for n in storage:
        args = [made[x] if x in made else vals.get(x) for x in n.input]
        if n.op_type not in ("Cast", "Mul", "Add") or any(a is None for a in args):
            raise RecoveryError(f"{path}: unexpected weight-storage node {n.name} ({n.op_type} of {list(n.input)})")
        a = [x.astype(np.float32) for x in args]
        made[n.output[0]] = a[0] if n.op_type == "Cast" else a[0] * a[1] if n.op_type == "Mul" else a[0] + a[1]
        source[n.output[0]] = source.get(n.input[0], n.input[0])
    consumed = {x for n in storage for x in n.input}
    vals.update({source[k]: v for k, v in made.items() if k not in consumed})
    return {k: v.astype(np.float32) for k, v in vals.items()}


def _name_map(module: torch.nn.Module, export) -> dict[str, tuple[str, bool]]:
    """onnx initializer name -> (parameter/buffer name, transposed) for `module` as `export`
    writes it. `export(module, path)` must write the graph exactly like the shipped one."""
    with torch.no_grad():
        g = torch.Generator().manual_seed(1234)
        for p in module.parameters():  # distinct values so each tensor is identifiable
            p.copy_(torch.randn(p.shape, generator=g))
    state = {k: v.detach().numpy().astype(np.float32) for k, v in module.state_dict().items()}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "probe.onnx"
        export(module, path)
        probe = graph_weights(path)
    out: dict[str, tuple[str, bool]] = {}
    for name, arr in probe.items():
        if name in state:
            out[name] = (name, False)
            continue
        hits = [k for k, v in state.items() if v.ndim == 2 and v.T.shape == arr.shape and np.array_equal(v.T, arr)]
        hits += [k for k, v in state.items() if v.shape == arr.shape and np.array_equal(v, arr)]
        if len(hits) != 1:
            raise RecoveryError(f"cannot identify the parameter behind initializer {name!r} {arr.shape}: {hits}")
        out[name] = (hits[0], state[hits[0]].shape != arr.shape or not np.array_equal(state[hits[0]], arr))
    return out


def _load(module: torch.nn.Module, export, shipped: Path, prefix: str = "") -> torch.nn.Module:
    """Fill `module` (of the shipped configuration) from the graph `shipped`. `prefix`: the name
    under which `module` sits in the exported wrapper (e.g. "base." in the cue graph)."""
    names = _name_map(module, export)
    inits = graph_weights(shipped)
    state = {k: v.clone() for k, v in module.state_dict().items()}
    filled = set()
    for onnx_name, (param, transposed) in names.items():
        if not param.startswith(prefix):
            continue
        if onnx_name not in inits:
            raise RecoveryError(f"{shipped}: initializer {onnx_name!r} is missing: the graph was not written by "
                                f"this exporter for this configuration (or torch.onnx merged that weight into "
                                f"another initializer of identical value, e.g. untrained LayerNorms)")
        arr = inits[onnx_name].T if transposed else inits[onnx_name]
        key = param[len(prefix):]
        if tuple(state[key].shape) != arr.shape:
            raise RecoveryError(f"{shipped}: {onnx_name} has shape {arr.shape}, {key} needs {tuple(state[key].shape)}")
        state[key] = torch.from_numpy(np.ascontiguousarray(arr))
        filled.add(key)
    missing = [k for k in state if k not in filled and not k.endswith(("initialised", "ema_sum", "ema_count"))]
    if missing:
        raise RecoveryError(f"{shipped}: no weights found for {missing[:5]}{'...' if len(missing) > 5 else ''}")
    module.load_state_dict(state)
    return module.eval()


def base_config(models: Path = Path("models")) -> tuple[TransformerConfig, TokenizerConfig]:
    card = BaseCard.load(Path(models) / "base" / "base.json").raw
    return TransformerConfig(**card["config"]["transformer"]), TokenizerConfig(**card["config"]["tokenizer"])


def mask_transformer_from_onnx(path: Path, c: TransformerConfig | None = None) -> MaskTransformer:
    from anyact_export.generator import export_mask_graph
    path = Path(path)
    c = c or base_config(path.parent.parent)[0]
    model = _load(MaskTransformer(c), export_mask_graph, path)
    check_parity(path, lambda *a: model(*a), "mask", c)
    return model


class _Decoder(torch.nn.Module):
    def __init__(self, tok: RVQVAE, mean, std):
        super().__init__()
        self.tok = tok
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))

    def forward(self, tokens):
        return self.tok.decode(tokens) * self.std + self.mean


def decoder_from_onnx(path: Path, tc: TokenizerConfig | None = None) -> tuple[RVQVAE, np.ndarray, np.ndarray]:
    """RVQVAE with the shipped decoder and codebooks (encoder untrained), and the feature
    mean / std the graph de-normalises with."""
    from anyact_export.generator import export_decoder_graph
    path = Path(path)
    tc = tc or base_config(path.parent.parent)[1]
    inits = graph_weights(path)

    def init(name: str, shape) -> np.ndarray:
        if name not in inits:
            raise RecoveryError(f"{path}: initializer {name!r} is missing: the graph was not written by this "
                                f"exporter for this configuration")
        if inits[name].shape != tuple(shape):
            raise RecoveryError(f"{path}: {name} has shape {inits[name].shape}, needs {tuple(shape)}")
        return inits[name]
    inits["mean"], inits["std"] = init("mean", (tc.feature_dim,)), init("std", (tc.feature_dim,))
    wrapper = _Decoder(RVQVAE(tc), inits["mean"], inits["std"])

    def export(m, p):
        export_decoder_graph(m, tc.num_quantizers, p)
    # codebooks are buffers: give them distinct values for the probe, then read them by name
    with torch.no_grad():
        for book in wrapper.tok.rvq.books:
            book.codes.normal_()
    names = _name_map(wrapper, export)
    state = wrapper.state_dict()
    for onnx_name, (param, transposed) in names.items():
        shape = tuple(state[param].shape)
        arr = init(onnx_name, shape[::-1] if transposed else shape)
        state[param] = torch.from_numpy(np.ascontiguousarray(arr.T if transposed else arr))
    for book in range(tc.num_quantizers):  # the EMA state matches the shipped codes
        key = f"tok.rvq.books.{book}."
        state[key + "codes"] = torch.from_numpy(init(key + "codes", state[key + "codes"].shape))
        state[key + "ema_sum"] = state[key + "codes"].clone()
        state[key + "ema_count"] = torch.ones(tc.codebook_size)
        state[key + "initialised"] = torch.tensor(True)
    wrapper.load_state_dict(state)
    wrapper.eval()
    check_parity(path, lambda tokens: wrapper(tokens), "decoder", tc)
    from .tokenizer import Encoder
    wrapper.tok.encoder = Encoder(tc)  # the probe filled it with unit-variance noise: a fresh init
    return wrapper.tok, inits["mean"], inits["std"]


def cue_adapter_from_onnx(path: Path, base: MaskTransformer, same_base: bool = True):
    """The shipped 2D-LA (models/condition/mask_transformer_cue.onnx) as an Adapter on `base`.

    ``same_base`` (default): the graph's own base must be ``base`` (an evaluation of the graph as
    shipped). False: only the adapter is taken, to warm-start a 2D-LA on another (e.g. a fine-tuned)
    base; the graph is still parity-checked with its own base."""
    from anyact_export.adapter import CueMaskGraph, export_cue_module

    from ..adapters.adapter import Adapter
    path = Path(path)
    adapter = Adapter(base, "local2d")
    wrapper = CueMaskGraph(MaskTransformer(base.c), adapter)

    _load(wrapper, export_cue_module, path)
    check_parity(path, lambda *a: wrapper(*a), "cue", base.c)  # the graph as recovered, with its own base
    # the shipped graph's base must be the frozen base we were given, up to fp16 rounding: a compact
    # weight storage (anyact_export.compact) may store the two graphs differently (fp32/fp16/fp16+int8)
    for (k, a), b in zip(wrapper.base.state_dict().items(), base.state_dict().values()) if same_base else ():
        if not torch.allclose(a, b, rtol=2 ** -10, atol=1e-6):
            raise RecoveryError(f"{path}: its base weights ({k}) differ from the given base model")
    wrapper.base = base
    return adapter.eval()


def check_parity(path: Path, fn, kind: str, c, tol: float = 1e-4) -> float:
    """Run a graph and a torch module (``fn``) on the same random inputs of ``kind`` ("mask", "cue",
    "residual", "decoder"); returns the max abs difference or raises RecoveryError."""
    import onnxruntime as ort
    g = torch.Generator().manual_seed(7)
    if kind == "decoder":
        tokens = torch.randint(0, c.codebook_size, (2, 9, c.num_quantizers), generator=g)
        feeds = {"tokens": tokens}
    elif kind == "residual":
        b, n = 3, 9
        feeds = {"tokens": torch.randint(0, c.num_codes, (b, n, c.num_quantizers), generator=g),
                 "q": torch.tensor([1, 3, 5]).clamp(max=c.num_quantizers - 1), "text": torch.randn(b, c.text_dim, generator=g),
                 "drop": torch.tensor([1.0, 0.0, 0.0]), "lengths": torch.tensor([n, n - 2, n])}
    else:
        b, n = 3, 9
        feeds = {"tokens": torch.randint(0, c.num_codes, (b, n), generator=g), "text": torch.randn(b, c.text_dim, generator=g),
                 "drop": torch.tensor([1.0, 0.0, 0.0]), "lengths": torch.tensor([n, n - 2, n])}
        if kind == "cue":
            feeds["cue"] = torch.randn(b, TOKEN_STRIDE * n, LOCAL2D_DIM, generator=g)
            feeds["cue_drop"] = torch.tensor([1.0, 1.0, 0.0])
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    ref = sess.run(None, {k: v.numpy() for k, v in feeds.items()})[0]
    with torch.no_grad():
        got = fn(*feeds.values()).numpy()
    err = float(np.abs(ref - got).max())
    if not err <= tol * max(1.0, float(np.abs(ref).max())):
        raise RecoveryError(f"{path}: recovered torch module differs from the graph by {err:.3g} (> {tol})")
    return err


def residual_transformer_from_onnx(path: Path, c: TransformerConfig | None = None):
    from anyact_export.generator import export_residual_graph

    from .generator import ResidualTransformer
    path = Path(path)
    c = c or base_config(path.parent.parent)[0]

    model = _load(ResidualTransformer(c), export_residual_graph, path)
    check_parity(path, lambda *a: model(*a), "residual", c)
    return model
