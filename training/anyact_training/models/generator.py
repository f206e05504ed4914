"""The base generator's transformers (MoMask-style), torch.

* `MaskTransformer` predicts the base-layer (q0) motion tokens by iterative masked decoding.
* `ResidualTransformer` predicts residual layer q (1..Q-1) from the sum of the embeddings of
  layers < q, given q.
* `LengthEstimator` predicts a token-length distribution from the text vector.

The text condition is the 384-d MiniLM sentence vector; a per-row `drop` flag (1 = drop)
replaces it by the explicit unconditional vector (zeros) — the same thing the runtime feeds
for the unconditional guidance row. Attention masks use a large negative number, never -inf,
so the graphs export to ONNX cleanly. Layers are written out (no nn.TransformerEncoder fast
path) so that adapters can add per-layer residuals (ControlNet style, see the adapters).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn as nn

NEG = -1e4  # additive attention mask value (not -inf: ONNX- and fp16-safe)


@dataclass
class TransformerConfig:
    num_codes: int = 512       # codebook size; MASK = num_codes, PAD = num_codes + 1
    text_dim: int = 384
    d_model: int = 256
    n_layers: int = 6
    n_heads: int = 4
    ff_mult: int = 4
    dropout: float = 0.1
    max_tokens: int = 50       # 10 s at 20 fps with 4x downsampling
    num_quantizers: int = 6    # for the residual transformer

    @property
    def mask_id(self) -> int:
        return self.num_codes

    @property
    def pad_id(self) -> int:
        return self.num_codes + 1

    def to_dict(self) -> dict:
        return asdict(self)


class Block(nn.Module):
    """Pre-LN transformer block with explicit attention (exportable, residual-injectable)."""

    def __init__(self, c: TransformerConfig):
        super().__init__()
        self.h = c.n_heads
        self.ln1 = nn.LayerNorm(c.d_model)
        self.qkv = nn.Linear(c.d_model, 3 * c.d_model)
        self.proj = nn.Linear(c.d_model, c.d_model)
        self.ln2 = nn.LayerNorm(c.d_model)
        self.ff = nn.Sequential(nn.Linear(c.d_model, c.ff_mult * c.d_model), nn.GELU(),
                                nn.Linear(c.ff_mult * c.d_model, c.d_model))
        self.drop = nn.Dropout(c.dropout)

    def forward(self, x, attn_bias):  # x (B, S, D); attn_bias (B, 1, 1, S) additive
        b, s, d = x.shape
        q, k, v = self.qkv(self.ln1(x)).view(b, s, 3, self.h, d // self.h).permute(2, 0, 3, 1, 4)
        att = (q @ k.transpose(-1, -2)) * (1.0 / math.sqrt(d // self.h)) + attn_bias
        y = (att.softmax(-1) @ v).transpose(1, 2).reshape(b, s, d)
        x = x + self.drop(self.proj(y))
        return x + self.drop(self.ff(self.ln2(x)))


def key_bias(lengths, n_tokens: int, n_prefix: int):
    """Additive key mask (B, 1, 1, n_prefix + n_tokens): prefix tokens always visible."""
    pos = torch.arange(n_tokens, device=lengths.device)[None]
    valid = pos < lengths[:, None]
    valid = torch.cat([torch.ones_like(valid[:, :1]).expand(-1, n_prefix), valid], dim=1)
    return ((~valid).to(torch.float32) * NEG)[:, None, None, :]


class Backbone(nn.Module):
    """Embeddings in, per-layer hidden states out; optional per-layer residuals added."""

    def __init__(self, c: TransformerConfig, n_prefix: int):
        super().__init__()
        self.c = c
        self.n_prefix = n_prefix
        self.pos = nn.Parameter(torch.randn(1, c.max_tokens + n_prefix, c.d_model) * 0.02)
        self.blocks = nn.ModuleList([Block(c) for _ in range(c.n_layers)])
        self.ln_f = nn.LayerNorm(c.d_model)

    def forward(self, x, lengths, residuals=None):
        """x: (B, P + N, D) prefix + token embeddings. residuals: list of n_layers tensors
        (B, P + N, D) or None. Returns the final normalised hidden states."""
        s = x.shape[1]
        x = x + self.pos[:, :s]
        bias = key_bias(lengths, s - self.n_prefix, self.n_prefix)
        for i, blk in enumerate(self.blocks):
            x = blk(x, bias)
            if residuals is not None:
                x = x + residuals[i]
        return self.ln_f(x)


class MaskTransformer(nn.Module):
    def __init__(self, c: TransformerConfig = TransformerConfig()):
        super().__init__()
        self.c = c
        self.tok = nn.Embedding(c.num_codes + 2, c.d_model)
        self.text = nn.Linear(c.text_dim, c.d_model)
        self.backbone = Backbone(c, n_prefix=1)
        self.head = nn.Linear(c.d_model, c.num_codes)

    def embed(self, tokens, text, drop):
        cond = self.text(text * (1.0 - drop)[:, None])[:, None]
        return torch.cat([cond, self.tok(tokens)], dim=1)

    def forward(self, tokens, text, drop, lengths, residuals=None):
        """tokens (B, N) long (MASK/PAD ids allowed), text (B, 384), drop (B,) float 0/1,
        lengths (B,) long -> logits (B, N, num_codes)."""
        h = self.backbone(self.embed(tokens, text, drop), lengths, residuals)
        return self.head(h[:, 1:])


class ResidualTransformer(nn.Module):
    def __init__(self, c: TransformerConfig = TransformerConfig()):
        super().__init__()
        self.c = c
        nq = c.num_quantizers
        self.tok = nn.ModuleList([nn.Embedding(c.num_codes + 2, c.d_model) for _ in range(nq - 1)])
        self.layer = nn.Embedding(nq, c.d_model)
        self.text = nn.Linear(c.text_dim, c.d_model)
        self.backbone = Backbone(c, n_prefix=2)
        self.heads = nn.Parameter(torch.randn(nq - 1, c.d_model, c.num_codes) * 0.02)

    def forward(self, tokens, q, text, drop, lengths):
        """tokens (B, N, Q) long — layers >= q are ignored; q (B,) long in 1..Q-1 -> logits of
        layer q (B, N, num_codes)."""
        nq = self.c.num_quantizers
        emb = 0
        for j in range(nq - 1):  # layer j's embedding counts when j < q
            use = (j < q).to(torch.float32)[:, None, None]
            emb = emb + self.tok[j](tokens[..., j].clamp(0, self.c.num_codes + 1)) * use
        prefix = torch.stack([self.text(text * (1.0 - drop)[:, None]), self.layer(q)], dim=1)
        h = self.backbone(torch.cat([prefix, emb], dim=1), lengths)[:, 2:]
        w = self.heads[q - 1]  # (B, D, codes)
        return torch.einsum("bnd,bdc->bnc", h, w)


class LengthEstimator(nn.Module):
    """Text vector -> logits over token lengths 0..max_tokens (0 unused)."""

    def __init__(self, c: TransformerConfig = TransformerConfig(), hidden: int = 256):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(c.text_dim, hidden), nn.GELU(), nn.Dropout(0.2),
                                 nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, c.max_tokens + 1))

    def forward(self, text):
        return self.net(text)


def cosine_mask_ratio(u):
    """MaskGIT/MoMask schedule: the share of masked tokens for progress u in [0, 1]."""
    return torch.cos(u * math.pi / 2)


def load_transformer(path, cls):
    """A trained MaskTransformer / ResidualTransformer checkpoint (runs/<stage>/best.pt) -> eval model."""
    st = torch.load(path, map_location="cpu", weights_only=False)
    model = cls(TransformerConfig(**st["config"]["transformer"]))
    model.load_state_dict(st["model"])
    return model.eval()
