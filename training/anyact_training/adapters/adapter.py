"""Motion condition adapters (ControlNet-like), torch.

An adapter is a trainable copy of the frozen base MaskTransformer's backbone. Its input is the
base's own input embedding plus an encoded condition (a zero-initialised projection of a
strided-conv encoding of the per-frame condition, brought to token rate); each copied layer's
output passes a zero-initialised linear layer and is added, layer by layer, to the matching
layer of the frozen base. At initialisation every adapter is therefore an exact no-op.

* 3D-LA: local sparse 3D joints (10 x 3, root-anchored, globally L2-normalised) + mask (10);
* 2D-LA: the projected, augmented, normalised 2D cue (10 x 2) + mask (10);
* 3D-GA: the global root trajectory per frame: planar position (x, z), height, yaw (sin, cos).

Losses: `orthogonality_loss` (L_O) and `alignment_loss` (L_3D), in :mod:`anyact_training.losses.adapter_losses`.
"""
from __future__ import annotations

import copy

import torch
import torch.nn as nn

from anyact_runtime.cue.layout import CONDITION_DIMS

from ..models.generator import MaskTransformer, key_bias

COND_DIMS = CONDITION_DIMS  # the layout of anyact_runtime.cue.layout


class ConditionEncoder(nn.Module):
    """(B, 4N, C) per-frame condition -> (B, N, D) at token rate (two stride-2 convs)."""

    def __init__(self, in_dim: int, d: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv1d(in_dim, d, 3, padding=1), nn.GELU(),
            nn.Conv1d(d, d, 4, stride=2, padding=1), nn.GELU(),
            nn.Conv1d(d, d, 4, stride=2, padding=1))

    def forward(self, x):
        return self.net(x.transpose(1, 2)).transpose(1, 2)


def zero_linear(d: int) -> nn.Linear:
    lin = nn.Linear(d, d)
    nn.init.zeros_(lin.weight)
    nn.init.zeros_(lin.bias)
    return lin


class Adapter(nn.Module):
    def __init__(self, base: MaskTransformer, cond: str):
        super().__init__()
        c = base.c
        self.kind = cond
        self.encoder = ConditionEncoder(COND_DIMS[cond], c.d_model)
        self.zero_in = zero_linear(c.d_model)
        self.pos = nn.Parameter(base.backbone.pos.detach().clone())
        self.blocks = copy.deepcopy(base.backbone.blocks)  # trainable copy
        for p in self.blocks.parameters():
            p.requires_grad_(True)
        self.zero_out = nn.ModuleList([zero_linear(c.d_model) for _ in range(c.n_layers)])

    def forward(self, base_embed, cond, lengths, cond_drop=None):
        """base_embed (B, 1 + N, D): the base's input embedding; cond (B, 4N, C); returns the
        per-layer residuals, a list of n_layers tensors (B, 1 + N, D). `cond_drop` (B,) 1 = off."""
        b, s, d = base_embed.shape
        h = self.zero_in(self.encoder(cond))  # (B, N, D)
        h = torch.cat([torch.zeros_like(h[:, :1]), h], dim=1)
        x = base_embed + h + self.pos[:, :s]
        bias = key_bias(lengths, s - 1, 1)
        keep = None if cond_drop is None else (1.0 - cond_drop)[:, None, None]
        out = []
        for blk, zo in zip(self.blocks, self.zero_out):
            x = blk(x, bias)
            r = zo(x)
            out.append(r if keep is None else r * keep)
        return out


def freeze(module: nn.Module) -> nn.Module:
    for p in module.parameters():
        p.requires_grad_(False)
    return module.eval()


def adapted_logits(base: MaskTransformer, tokens, text, drop, lengths, residual_sets: list[list[torch.Tensor]]):
    """Base logits with the sum of several adapters' per-layer residuals injected."""
    total = None
    for rs in residual_sets:
        total = rs if total is None else [a + b for a, b in zip(total, rs)]
    h = base.backbone(base.embed(tokens, text, drop), lengths, total)
    return base.head(h[:, 1:])
