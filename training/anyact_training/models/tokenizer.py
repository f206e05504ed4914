"""Residual-VQ motion tokenizer (MoMask-style RVQ-VAE), torch.

1-D conv encoder with 4x temporal downsampling -> 6 residual codebooks of 512 codes (EMA
updates, dead-code reset, quantiser dropout 0.2) -> mirrored conv decoder. Features are the
normalised (F, 257) vectors of :mod:`anyact_runtime.motion.features`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F


@dataclass
class TokenizerConfig:
    feature_dim: int = 257
    width: int = 256
    code_dim: int = 256
    num_quantizers: int = 6
    codebook_size: int = 512
    down_t: int = 2            # 2 stride-2 stages: 4x downsampling
    res_depth: int = 2
    dilation_growth: int = 3
    quantizer_dropout: float = 0.2
    ema_decay: float = 0.99
    commit_beta: float = 0.02

    def to_dict(self) -> dict:
        return asdict(self)


class ResBlock(nn.Module):
    def __init__(self, width: int, dilation: int):
        super().__init__()
        self.conv1 = nn.Conv1d(width, width, 3, padding=dilation, dilation=dilation)
        self.conv2 = nn.Conv1d(width, width, 1)

    def forward(self, x):
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


def res_stack(width: int, depth: int, growth: int, reverse: bool = False) -> nn.Sequential:
    dil = [growth ** d for d in range(depth)]
    return nn.Sequential(*[ResBlock(width, d) for d in (dil[::-1] if reverse else dil)])


class Encoder(nn.Module):
    def __init__(self, c: TokenizerConfig):
        super().__init__()
        layers = [nn.Conv1d(c.feature_dim, c.width, 3, padding=1), nn.ReLU()]
        for _ in range(c.down_t):
            layers += [nn.Conv1d(c.width, c.width, 4, stride=2, padding=1), res_stack(c.width, c.res_depth, c.dilation_growth)]
        layers += [nn.Conv1d(c.width, c.code_dim, 3, padding=1)]
        self.net = nn.Sequential(*layers)

    def forward(self, x):  # (B, T, D) -> (B, T/4, C)
        return self.net(x.transpose(1, 2)).transpose(1, 2)


class Decoder(nn.Module):
    def __init__(self, c: TokenizerConfig):
        super().__init__()
        layers = [nn.Conv1d(c.code_dim, c.width, 3, padding=1), nn.ReLU()]
        for _ in range(c.down_t):
            layers += [res_stack(c.width, c.res_depth, c.dilation_growth, reverse=True),
                       nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv1d(c.width, c.width, 3, padding=1)]
        layers += [nn.Conv1d(c.width, c.width, 3, padding=1), nn.ReLU(), nn.Conv1d(c.width, c.feature_dim, 3, padding=1)]
        self.net = nn.Sequential(*layers)

    def forward(self, z):  # (B, N, C) -> (B, 4N, D)
        return self.net(z.transpose(1, 2)).transpose(1, 2)


DEAD_CODE_USAGE = 0.05  # EMA of uses per step below which a code is re-seeded


class EMACodebook(nn.Module):
    def __init__(self, size: int, dim: int, decay: float):
        super().__init__()
        self.decay = decay
        self.register_buffer("codes", torch.randn(size, dim) * 0.01)
        self.register_buffer("ema_sum", self.codes.clone())
        self.register_buffer("ema_count", torch.ones(size))
        self.register_buffer("initialised", torch.tensor(False))

    def nearest(self, x):  # x: (M, C) -> indices (M,)
        d = (x.pow(2).sum(1, keepdim=True) - 2 * x @ self.codes.t() + self.codes.pow(2).sum(1)[None])
        return d.argmin(1)

    @torch.no_grad()
    def update(self, x, idx):
        if not bool(self.initialised):
            pick = x[torch.randint(0, x.shape[0], (self.codes.shape[0],), device=x.device)]
            self.codes.copy_(pick); self.ema_sum.copy_(pick); self.ema_count.fill_(1.0)
            self.initialised.fill_(True)
            return
        onehot = F.one_hot(idx, self.codes.shape[0]).type(x.dtype)
        count = onehot.sum(0)
        self.ema_count.mul_(self.decay).add_(count, alpha=1 - self.decay)
        self.ema_sum.mul_(self.decay).add_(onehot.t() @ x, alpha=1 - self.decay)
        codes = self.ema_sum / self.ema_count.clamp_min(1e-5)[:, None]
        dead = self.ema_count < DEAD_CODE_USAGE
        if dead.any():  # dead-code reset: re-seed from current encoder outputs
            pick = x[torch.randint(0, x.shape[0], (int(dead.sum()),), device=x.device)]
            codes[dead] = pick
            self.ema_sum[dead] = pick
            self.ema_count[dead] = 1.0
        self.codes.copy_(codes)


class ResidualVQ(nn.Module):
    def __init__(self, c: TokenizerConfig):
        super().__init__()
        self.c = c
        self.books = nn.ModuleList([EMACodebook(c.codebook_size, c.code_dim, c.ema_decay) for _ in range(c.num_quantizers)])
        self.frozen = False  # True: the codebooks are fixed (no EMA updates, no dead-code reset) even in training

    def forward(self, z, n_active: int | None = None):
        """z: (B, N, C). Returns quantised z (straight-through), indices (B, N, Q), commit loss."""
        b, n, cdim = z.shape
        flat = z.reshape(-1, cdim)
        residual = flat
        quant = torch.zeros_like(flat)
        idxs = []
        q_total = self.c.num_quantizers if n_active is None else n_active
        for q, book in enumerate(self.books):
            if q >= q_total:
                idxs.append(torch.full((flat.shape[0],), -1, dtype=torch.long, device=z.device))
                continue
            idx = book.nearest(residual.detach())
            if self.training and not self.frozen:
                book.update(residual.detach(), idx)
                idx = book.nearest(residual.detach())
            code = book.codes[idx]
            quant = quant + code
            residual = residual - code
            idxs.append(idx)
        commit = F.mse_loss(flat, quant.detach())
        quant_st = flat + (quant - flat).detach()
        return quant_st.reshape(b, n, cdim), torch.stack(idxs, -1).reshape(b, n, -1), commit

    def decode_indices(self, idx):
        """idx: (B, N, Q) long, -1 = layer not used -> (B, N, C)."""
        out = 0
        for q, book in enumerate(self.books):
            i = idx[..., q]
            valid = (i >= 0).unsqueeze(-1).to(book.codes.dtype)
            out = out + book.codes[i.clamp_min(0)] * valid
        return out


class RVQVAE(nn.Module):
    def __init__(self, c: TokenizerConfig = TokenizerConfig()):
        super().__init__()
        self.c = c
        self.encoder = Encoder(c)
        self.rvq = ResidualVQ(c)
        self.decoder = Decoder(c)

    def forward(self, x):
        z = self.encoder(x)
        n_active = None
        if self.training and torch.rand(()) < self.c.quantizer_dropout:
            n_active = int(torch.randint(1, self.c.num_quantizers + 1, ()))
        zq, idx, commit = self.rvq(z, n_active)
        return self.decoder(zq), idx, commit

    @torch.no_grad()
    def encode(self, x):
        _, idx, _ = self.rvq(self.encoder(x))
        return idx

    def decode(self, idx):
        return self.decoder(self.rvq.decode_indices(idx))
