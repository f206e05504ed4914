"""Training building blocks: RVQ behaviour, masking corruption, checkpoint + resume."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from anyact_training.common import lr_at, train_loop  # noqa: E402
from anyact_training.models.generator import TransformerConfig  # noqa: E402
from anyact_training.models.tokenizer import RVQVAE, TokenizerConfig  # noqa: E402
from anyact_training.stages.train_generator import corrupt  # noqa: E402

pytestmark = pytest.mark.torch


def tiny_tok():
    return RVQVAE(TokenizerConfig(width=16, code_dim=8, num_quantizers=3, codebook_size=16, res_depth=1))


def test_rvq_shapes_and_residual_refinement():
    torch.manual_seed(0)
    m = tiny_tok()
    x = torch.randn(4, 32, 257)
    m.train()
    for _ in range(30):  # EMA codebooks learn the encoder outputs
        m(x)
    m.eval()
    idx = m.encode(x)
    assert idx.shape == (4, 8, 3) and idx.min() >= 0 and idx.max() < 16
    assert m.decode(idx).shape == (4, 32, 257)
    z = m.encoder(x)
    errs = []
    for n in (1, 2, 3):  # each residual layer reduces the quantisation error
        part = idx.clone()
        part[..., n:] = -1
        errs.append(float((m.rvq.decode_indices(part) - z).pow(2).mean().detach()))
    assert errs[0] > errs[1] > errs[2]


def test_dead_codes_are_reseeded():
    torch.manual_seed(0)
    m = tiny_tok().train()
    book = m.rvq.books[0]
    x = torch.randn(2, 32, 257)
    m(x)  # initialises from data
    book.codes[3] = 1e3  # a code far from everything: never used
    book.ema_sum[3] = 1e3
    for _ in range(400):
        m(x)
    assert float(book.codes[3].abs().max()) < 100  # re-seeded from encoder outputs


def test_corruption_masks_cosine_share_of_valid_positions():
    c = TransformerConfig(num_codes=32)
    rng = np.random.default_rng(0)
    tokens = torch.randint(0, 32, (512, 20))
    lengths = torch.from_numpy(rng.integers(5, 21, 512))
    x, target = corrupt(tokens, lengths, c, rng)
    valid = torch.arange(20)[None] < lengths[:, None]
    assert not (target & ~valid).any()          # padding is never a target
    assert (target.sum(1) >= 1).all()
    share = (target.sum(1).float() / lengths.float()).mean()
    assert 0.55 < float(share) < 0.75            # E[cos(pi u / 2)] = 2/pi ~ 0.64
    t = target
    frac_mask = float((x[t] == c.mask_id).float().mean())
    frac_kept = float((x[t] == tokens[t]).float().mean())
    assert 0.75 < frac_mask < 0.85 and 0.08 < frac_kept < 0.16  # 80% MASK, 10% kept (+ random hits)
    assert (x[~t] == tokens[~t]).all()


def test_resume_continues_exactly(tmp_path):
    class Killed(Exception):
        pass

    def run(out, steps, kill_at=None):
        torch.manual_seed(0)
        model = torch.nn.Linear(3, 1)
        opt = torch.optim.AdamW(model.parameters(), lr=1e-2)

        def step_fn(step):
            if step == kill_at:
                raise Killed
            g = torch.Generator().manual_seed(step)
            x = torch.randn(8, 3, generator=g)
            return {"loss": (model(x) - x.sum(1, keepdim=True)).pow(2).mean()}

        train_loop(out=out, model=model, opt=opt, steps=steps, lr=1e-2, warmup=2, step_fn=step_fn,
                   eval_fn=lambda: {"score": 0.0}, config={}, eval_every=1000, ckpt_every=5, log_every=1000)
        return model
    straight = run(tmp_path / "a", 10)
    with pytest.raises(Killed):           # killed at step 7, last checkpoint at step 5
        run(tmp_path / "b", 10, kill_at=7)
    resumed = run(tmp_path / "b", 10)      # a later session continues
    for p, q in zip(straight.parameters(), resumed.parameters()):
        assert torch.equal(p, q)
    assert lr_at(0, 1.0, 10, 100) == pytest.approx(0.1) and lr_at(100, 1.0, 10, 100) == pytest.approx(0.1)
