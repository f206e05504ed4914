"""Adapters: zero-initialised (an exact no-op at start), per-layer injection, L_O and L_3D."""
from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from anyact_training.adapters.adapter import Adapter, adapted_logits  # noqa: E402
from anyact_training.losses.adapter_losses import alignment_loss, orthogonality_loss  # noqa: E402
from anyact_training.models.generator import MaskTransformer, TransformerConfig  # noqa: E402

pytestmark = pytest.mark.torch


def tiny():
    torch.manual_seed(0)
    c = TransformerConfig(num_codes=16, d_model=32, n_layers=2, n_heads=2, max_tokens=8, dropout=0.0)
    return MaskTransformer(c).eval()


def inputs(b=2, n=6):
    g = torch.Generator().manual_seed(1)
    return (torch.randint(0, 16, (b, n), generator=g), torch.randn(b, 384, generator=g), torch.zeros(b),
            torch.tensor([n, n - 2]), torch.randn(b, 4 * n, 30, generator=g))


def test_zero_init_is_a_no_op_then_learns():
    base = tiny()
    ad = Adapter(base, "local2d")
    tok, text, drop, lens, cue = inputs()
    with torch.no_grad():
        ref = base(tok, text, drop, lens)
        res = ad(base.embed(tok, text, drop), cue, lens)
        out = adapted_logits(base, tok, text, drop, lens, [res])
    assert len(res) == base.c.n_layers and res[0].shape == (2, 7, 32)
    assert torch.equal(out, ref)
    # gradients reach the zero layers, so the adapter can move away from the no-op
    res = ad(base.embed(tok, text, drop), cue, lens)
    adapted_logits(base, tok, text, drop, lens, [res]).sum().backward()
    assert ad.zero_out[0].weight.grad.abs().sum() > 0


def test_cue_drop_switches_the_branch_off():
    base = tiny()
    ad = Adapter(base, "local2d")
    for zo in ad.zero_out:
        torch.nn.init.normal_(zo.weight)
    tok, text, drop, lens, cue = inputs()
    with torch.no_grad():
        on = adapted_logits(base, tok, text, drop, lens, [ad(base.embed(tok, text, drop), cue, lens, torch.zeros(2))])
        off = adapted_logits(base, tok, text, drop, lens, [ad(base.embed(tok, text, drop), cue, lens, torch.ones(2))])
        ref = base(tok, text, drop, lens)
    assert not torch.allclose(on, ref)
    assert torch.allclose(off, ref)


def test_losses_known_answers():
    lens = torch.tensor([3, 2])
    a = [torch.zeros(2, 4, 5)]
    a[0][..., 0] = 1.0
    same = [x.clone() for x in a]
    ortho = [torch.zeros(2, 4, 5)]
    ortho[0][..., 1] = 1.0
    assert float(orthogonality_loss(a, same, lens)) == pytest.approx(1.0, abs=1e-4)
    assert float(orthogonality_loss(a, ortho, lens)) == pytest.approx(0.0, abs=1e-6)
    assert float(alignment_loss(a, same, lens)) == 0.0
    assert float(alignment_loss(a, ortho, lens)) == pytest.approx(2 / 5)
    junk = [x.clone() for x in a]
    junk[0][1, 3] = 100.0  # beyond row 1's length: ignored
    assert float(alignment_loss(junk, a, lens)) == 0.0
