"""Fine-tuning the frozen base on more motion, on tiny models: `train_generator --init` starts from
exactly the given graph's (or checkpoint's) weights, and `anyact_export.base_update` writes a
models folder whose new transformer graphs compute what the fine-tuned checkpoints compute, keeps
the untouched graphs byte for byte, records the previous card, and refuses what does not fit."""
from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from anyact_export.adapter import export_cue_graph  # noqa: E402
from anyact_export.base_update import update_base  # noqa: E402
from anyact_export.generator import export_models, tiny_models  # noqa: E402
from anyact_training.adapters.adapter import Adapter  # noqa: E402
from anyact_training.common import save_checkpoint  # noqa: E402
from anyact_training.models.generator import MaskTransformer, TransformerConfig  # noqa: E402
from anyact_training.stages.train_generator import initial_weights  # noqa: E402

pytestmark = pytest.mark.torch


def _jitter(module, seed, scale=0.05):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(scale * torch.randn(p.shape, generator=g))
    return module.eval()


def _ckpt(path, model, step=7):
    save_checkpoint(path, model=model.state_dict(), step=step, eval={"val_loss": 1.5, "score": 1.5},
                    config={"transformer": model.c.to_dict(), "args": {"lr": "0.0001"}})
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    tok, mask, res, length = tiny_models(seed=0)
    for i, m in enumerate((tok, mask, res, length)):
        _jitter(m, i + 1)
    rng = np.random.default_rng(0)
    export_models(root / "base", tok, mask, res, length, rng.normal(size=257).astype(np.float32),
                  rng.uniform(0.5, 2.0, 257).astype(np.float32), {"training": {"mask": {"steps": 3}}})
    export_cue_graph(root / "condition", mask, _jitter(Adapter(mask, "local2d"), 9))
    return {"root": root, "mask": mask, "res": res}


def _mask_out(model_or_path, c):
    g = torch.Generator().manual_seed(5)
    feeds = {"tokens": torch.randint(0, c.num_codes, (2, 9), generator=g), "text": torch.randn(2, c.text_dim, generator=g),
             "drop": torch.tensor([0.0, 1.0]), "lengths": torch.tensor([9, 6])}
    if isinstance(model_or_path, torch.nn.Module):
        with torch.no_grad():
            return model_or_path(*feeds.values()).numpy()
    import onnxruntime as ort
    sess = ort.InferenceSession(str(model_or_path), providers=["CPUExecutionProvider"])
    return sess.run(None, {k: v.numpy() for k, v in feeds.items()})[0]


def test_init_from_a_graph_and_from_a_checkpoint(tiny, tmp_path):
    m = initial_weights("mask", tiny["root"] / "base" / "mask_transformer.onnx")
    for a, b in zip(m.state_dict().values(), tiny["mask"].state_dict().values()):
        assert torch.equal(a, b)
    r = initial_weights("residual", tiny["root"] / "base" / "residual_transformer.onnx")
    assert all(torch.equal(a, b) for a, b in zip(r.state_dict().values(), tiny["res"].state_dict().values()))
    other = _jitter(MaskTransformer(tiny["mask"].c), 3)
    m2 = initial_weights("mask", _ckpt(tmp_path / "m.pt", other))
    np.testing.assert_array_equal(_mask_out(m2, m2.c), _mask_out(other, m2.c))
    with pytest.raises(FileNotFoundError, match="no such file"):
        initial_weights("mask", tmp_path / "missing.onnx")


def test_update_replaces_the_mask_graph_only(tiny, tmp_path):
    src, out = tiny["root"], tmp_path / "models_new"
    tuned = _jitter(MaskTransformer(tiny["mask"].c), 4)
    tuned.load_state_dict({k: v + 0.01 for k, v in tiny["mask"].state_dict().items()})
    card = update_base(src, out, _ckpt(tmp_path / "mask.pt", tuned), None, note="tiny")
    new = out / "base" / "mask_transformer.onnx"
    want = _mask_out(tuned.eval(), tuned.c)
    assert np.abs(_mask_out(new, tuned.c) - want).max() <= 1e-5 * max(1.0, np.abs(want).max())
    assert np.abs(_mask_out(src / "base" / "mask_transformer.onnx", tuned.c) - want).max() > 1e-3  # it did change
    for name in ("residual_transformer.onnx", "decoder.onnx", "length_estimator.onnx"):
        assert (out / "base" / name).read_bytes() == (src / "base" / name).read_bytes()
    old = json.loads((src / "base" / "base.json").read_text())
    written = json.loads((out / "base" / "base.json").read_text())
    assert written["previous"]["training"] == old["training"]
    assert written["training"]["mask"]["steps"] == 7 and written["training"]["mask"]["fine_tuned_from"] == "previous"
    assert written["config"] == old["config"] and written["note"] == "tiny" and card["parity_max_abs"]["mask"] < 1e-4
    # the source's cue graph embeds the old base: not taken over (text_encoder / vfe would be linked)
    assert not (out / "condition").exists()


def test_refusals(tiny, tmp_path):
    with pytest.raises(ValueError, match="nothing to update"):
        update_base(tiny["root"], tmp_path / "a", None, None)
    c = TransformerConfig(**{**tiny["mask"].c.to_dict(), "n_layers": 1})
    with pytest.raises(ValueError, match="config differs"):
        update_base(tiny["root"], tmp_path / "b", _ckpt(tmp_path / "x.pt", MaskTransformer(c)), None)
