"""The torch eager reference of the runtime's sampling loop (for parity tests and `make bench`).

Mirrors anyact_runtime.generation.sampling step for step with torch ops; Gumbel noise comes from the same
`uniform(shape)` callback in the same order, so the same draws must give identical tokens.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from anyact_runtime.generation.sampling import num_masked_schedule

from .generator import MaskTransformer, ResidualTransformer


def _gumbel(u: np.ndarray) -> torch.Tensor:
    u = torch.from_numpy(np.asarray(u, dtype=np.float64))
    return (-torch.log((-torch.log(u.clamp(min=1e-20))).clamp(min=1e-20))).float()


def _sample(logits: torch.Tensor, k: int, temperature: float, noise: torch.Tensor) -> torch.Tensor:
    kth = torch.topk(logits, k, dim=-1).values[..., -1:]
    filt = logits.masked_fill(logits < kth, float("-inf"))
    return (filt / temperature + noise).argmax(-1)


@torch.no_grad()
def reference_tokens(mask: MaskTransformer, residual: ResidualTransformer, text_vec: np.ndarray, n_tokens: int,
                     uniform, steps: int = 10, cond_scale: float = 4.0, keep_ratio: float = 0.1,
                     temperature: float = 1.0, residual_temperature: float = 1.0,
                     adapter=None, cue: np.ndarray | None = None, cue_scale: float = 2.0,
                     residual_layers: int | None = None, cue_first: bool = False) -> np.ndarray:
    """With `adapter` and `cue` (4N, 30): three rows u (no text, no cue), t (text), tc (text +
    cue) and base-layer logits u + cond_scale (t - u) + cue_scale (tc - t); with `cue_first` the
    middle row is uc (the cue, no text) and the logits u + cue_scale (uc - u) + cond_scale (tc - uc)
    (the runtime's ``SampleOptions.cue_first``); the residual layers use text guidance only."""
    c = mask.c
    text = torch.from_numpy(np.asarray(text_vec, np.float32))[None].expand(2, -1)
    drop = torch.tensor([0.0, 1.0])
    lengths = torch.full((2,), n_tokens, dtype=torch.long)
    k = max(1, math.ceil(keep_ratio * c.num_codes))

    def guided(logits):
        return logits[1] + cond_scale * (logits[0] - logits[1])

    if adapter is not None:
        from ..adapters.adapter import adapted_logits
        text3 = text[:1].expand(3, -1)
        drop3 = torch.tensor([1.0, 1.0 if cue_first else 0.0, 0.0])
        cue_drop3 = torch.tensor([1.0, 0.0 if cue_first else 1.0, 0.0])
        cue3 = torch.from_numpy(np.asarray(cue, np.float32))[None].expand(3, -1, -1)
        len3 = torch.full((3,), n_tokens, dtype=torch.long)

        def mask_logits(ids):
            x = ids[None].expand(3, -1)
            res = adapter(mask.embed(x, text3, drop3), cue3, len3, cue_drop3)
            lg = adapted_logits(mask, x, text3, drop3, len3, [res])
            u, t, tc = lg[0], lg[1], lg[2]
            if cue_first:  # row 1 is uc (the cue, no text): u + cue_scale (uc - u) + cond_scale (tc - uc)
                return u + cue_scale * (t - u) + cond_scale * (tc - t)
            return u + cond_scale * (t - u) + cue_scale * (tc - t)
    else:
        def mask_logits(ids):
            return guided(mask(ids[None].expand(2, -1), text, drop, lengths))

    ids = torch.full((n_tokens,), c.mask_id, dtype=torch.long)
    scores = torch.zeros(n_tokens)
    # the schedule's integers are shared with the runtime: a float64 ulp between two linspace
    # implementations can flip a round(x.5) and would test nothing about the loop itself
    for n_mask in num_masked_schedule(n_tokens, steps).tolist():
        ranks = scores.argsort(stable=True).argsort(stable=True)
        is_mask = ranks < n_mask
        ids = torch.where(is_mask, torch.full_like(ids, c.mask_id), ids)
        logits = mask_logits(ids)
        pred = _sample(logits, k, temperature, _gumbel(uniform((n_tokens, c.num_codes))))
        conf = logits.softmax(-1).gather(-1, pred[:, None])[:, 0]
        ids = torch.where(is_mask, pred, ids)
        scores = torch.where(is_mask, conf, torch.full_like(conf, 1e5))
    tokens = torch.full((n_tokens, c.num_quantizers), -1, dtype=torch.long)
    tokens[:, 0] = ids
    layers = c.num_quantizers - 1 if residual_layers is None else residual_layers
    for q in range(1, layers + 1):
        logits = guided(residual(tokens[None].expand(2, -1, -1), torch.full((2,), q, dtype=torch.long), text, drop, lengths))
        tokens[:, q] = _sample(logits, k, residual_temperature, _gumbel(uniform((n_tokens, c.num_codes))))
    return tokens.numpy()
