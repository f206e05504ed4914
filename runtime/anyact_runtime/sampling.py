"""Iterative masked decoding with classifier-free guidance, in numpy (MoMask-style).

The logits come from a callable, so the same loop drives the ONNX graphs (runtime) and is
mirrored step for step by the torch reference loop (training/anyact_training/reference.py) for
parity tests: both draw their Gumbel noise through the same `uniform(shape)` callback, in the
same order, so the same draws give identical tokens.

Per step s of T (progress p = s / (T - 1)): a share cos(pi/2 p) of the N positions, at least
one, is (re)masked — the positions with the lowest confidence so far; the guided logits are
top-k filtered (the top 10% of the codes are kept), divided by the temperature, perturbed by
Gumbel noise and arg-maxed; masked positions take the sampled code and, as confidence, its
softmax probability under the guided logits (unmasked positions keep confidence 1e5).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

UniformFn = Callable[[tuple[int, ...]], np.ndarray]
LOCKED = 1e5


def num_masked_schedule(n_tokens: int, steps: int) -> np.ndarray:
    """Tokens masked at each of the `steps` steps (cosine schedule, at least 1)."""
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    p = np.linspace(0.0, 1.0, steps) if steps > 1 else np.zeros(1)
    return np.maximum(np.round(np.cos(p * math.pi / 2) * n_tokens), 1).astype(np.int64)


def topk_keep(num_codes: int, keep_ratio: float) -> int:
    if not 0 < keep_ratio <= 1:
        raise ValueError(f"top-k keep ratio must be in (0, 1], got {keep_ratio}")
    return max(1, math.ceil(keep_ratio * num_codes))


def gumbel(u: np.ndarray) -> np.ndarray:
    """Gumbel noise from uniform draws in [0, 1), float32."""
    u = np.clip(np.asarray(u, dtype=np.float64), 1e-20, 1.0)
    inner = np.maximum(-np.log(u), 1e-20)
    return (-np.log(inner)).astype(np.float32)


def filtered_sample(logits: np.ndarray, k: int, temperature: float, noise: np.ndarray) -> np.ndarray:
    """Top-k filter (others -inf), / temperature, + Gumbel noise, argmax over the last axis."""
    kth = np.partition(logits, -k, axis=-1)[..., -k][..., None]
    filt = np.where(logits < kth, -np.inf, logits).astype(np.float32)
    return np.argmax(filt / np.float32(temperature) + noise, axis=-1)


def softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def masked_decode(logits_fn: Callable[[np.ndarray], np.ndarray], n_tokens: int, mask_id: int, num_codes: int,
                  uniform: UniformFn, steps: int = 10, keep_ratio: float = 0.1, temperature: float = 1.0) -> np.ndarray:
    """Base-layer tokens (N,) by iterative masked decoding. `logits_fn(ids (N,)) -> (N, C)`
    returns the already guided logits for one sequence."""
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    ids = np.full(n_tokens, mask_id, dtype=np.int64)
    scores = np.zeros(n_tokens, dtype=np.float32)
    k = topk_keep(num_codes, keep_ratio)
    for n_mask in num_masked_schedule(n_tokens, steps):
        ranks = np.argsort(np.argsort(scores, kind="stable"), kind="stable")
        is_mask = ranks < n_mask
        ids = np.where(is_mask, mask_id, ids)
        logits = logits_fn(ids)
        pred = filtered_sample(logits, k, temperature, gumbel(uniform((n_tokens, num_codes))))
        probs = softmax(logits)
        ids = np.where(is_mask, pred, ids)
        conf = np.take_along_axis(probs, pred[:, None], axis=-1)[:, 0].astype(np.float32)
        scores = np.where(is_mask, conf, np.float32(LOCKED))
    return ids


def residual_decode(logits_fn: Callable[[np.ndarray, int], np.ndarray], base: np.ndarray, num_quantizers: int,
                    num_codes: int, uniform: UniformFn, keep_ratio: float = 0.1, temperature: float = 1.0,
                    layers: int | None = None) -> np.ndarray:
    """All layers (N, Q): layers q = 1..`layers` (default Q-1) sampled from
    `logits_fn(tokens (N, Q), q) -> (N, C)`; layers above are -1 ("not used": the decoder, trained
    with quantiser dropout, decodes from the layers present)."""
    n = base.shape[0]
    layers = num_quantizers - 1 if layers is None else layers
    if not 0 <= layers <= num_quantizers - 1:
        raise ValueError(f"residual layers must be in 0..{num_quantizers - 1}, got {layers}")
    tokens = np.full((n, num_quantizers), -1, dtype=np.int64)
    tokens[:, 0] = base
    k = topk_keep(num_codes, keep_ratio)
    for q in range(1, layers + 1):
        logits = logits_fn(tokens, q)
        tokens[:, q] = filtered_sample(logits, k, temperature, gumbel(uniform((n, num_codes))))
    return tokens


def guide(rows: np.ndarray, scale: float) -> np.ndarray:
    """rows[0] conditional, rows[1] unconditional: u + scale (t - u)."""
    t, u = rows[0], rows[1]
    return u + np.float32(scale) * (t - u)
