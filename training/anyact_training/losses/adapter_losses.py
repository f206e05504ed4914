"""The adapter losses, defined exactly: :func:`orthogonality_loss` (L_O) and :func:`alignment_loss` (L_3D),
on the per-layer residuals the adapters inject into the frozen base (:mod:`anyact_training.adapters.adapter`)."""
from __future__ import annotations

import torch


def _valid_tokens(lengths, n: int):
    return (torch.arange(n, device=lengths.device)[None] < lengths[:, None]).float()  # (B, N)


def orthogonality_loss(global_res: list[torch.Tensor], local_res: list[torch.Tensor], lengths, eps: float = 1e-6):
    """L_O: squared cosine similarity between the 3D-GA's and the local adapter's per-layer
    condition features (the zero-linear outputs injected into the base), computed per token
    (D-dim vectors), averaged over the valid motion tokens (the text prefix excluded) and then
    over the layers."""
    n = global_res[0].shape[1] - 1
    w = _valid_tokens(lengths, n)
    per_layer = []
    for g, loc in zip(global_res, local_res):
        g, loc = g[:, 1:], loc[:, 1:]
        cos = (g * loc).sum(-1) / (g.norm(dim=-1) * loc.norm(dim=-1) + eps)
        per_layer.append((cos.pow(2) * w).sum() / w.sum())
    return torch.stack(per_layer).mean()


def alignment_loss(res_2d: list[torch.Tensor], res_3d: list[torch.Tensor], lengths):
    """L_3D: mean squared difference between the 2D-LA's and the (frozen) 3D-LA's per-layer
    outputs on the same sample, averaged over valid motion tokens and channels, then layers."""
    n = res_2d[0].shape[1] - 1
    w = _valid_tokens(lengths, n)[..., None]
    per_layer = [(((a[:, 1:] - b[:, 1:].detach()) ** 2) * w).sum() / (w.sum() * a.shape[-1]) for a, b in zip(res_2d, res_3d)]
    return torch.stack(per_layer).mean()
