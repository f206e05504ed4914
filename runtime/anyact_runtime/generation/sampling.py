"""Iterative masked decoding with classifier-free guidance, in numpy (MoMask-style).

The logits come from a callable, so the same loop drives the ONNX graphs (runtime) and is
mirrored step for step by the torch reference loop (training/anyact_training/models/reference.py) for
parity tests: both draw their Gumbel noise through the same `uniform(shape)` callback, in the
same order, so the same draws give identical tokens.

Per step s of T (progress p = s / (T - 1)): a share cos(pi/2 p) of the N positions, at least
one, is (re)masked — the positions with the lowest confidence so far; the guided logits are
top-k filtered (the top 10% of the codes are kept), divided by the temperature, perturbed by
Gumbel noise and arg-maxed; masked positions take the sampled code and, as confidence, its
softmax probability under the guided logits (unmasked positions keep confidence 1e5).

Best-of-K: the ``*_batch`` loops decode K candidates side by side (one logits call per step
for all of them), each candidate with its own uniform stream; row k is exactly the
single-sequence loop run with stream k.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import AnyActError

UniformFn = Callable[[tuple[int, ...]], np.ndarray]
LOCKED = 1e5
MAX_CANDIDATES = 16


@dataclass
class SampleOptions:
    steps: int = 10
    cond_scale: float = 4.0
    keep_ratio: float = 0.1
    temperature: float = 1.0
    residual_temperature: float = 1.0
    cue_scale: float = 2.0
    residual_layers: int | None = None  # None: the model card's default
    candidates: int = 1  # best-of-K against the cue (needs a cue when > 1), 1..MAX_CANDIDATES
    cue_first: bool = False  # with a cue: rows u, uc (cue, no text), tc and u + cue_scale (uc - u) + cond_scale (tc - uc)

    def validate(self) -> None:
        if isinstance(self.candidates, (bool, np.bool_)) or not (
                isinstance(self.candidates, (int, np.integer)) and 1 <= self.candidates <= MAX_CANDIDATES):
            raise AnyActError(f"candidates must be an integer in 1..{MAX_CANDIDATES}, got {self.candidates!r}")
        if not isinstance(self.cue_first, (bool, np.bool_)):
            raise AnyActError(f"cue_first must be true or false, got {self.cue_first!r}")
        if not (isinstance(self.steps, (int, np.integer)) and 1 <= self.steps <= 100):
            raise AnyActError(f"steps must be an integer in 1..100, got {self.steps!r}")
        for name in ("cond_scale", "cue_scale", "keep_ratio", "temperature", "residual_temperature"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v):
                raise AnyActError(f"{name} must be a finite number, got {v!r}")
        if not 0 < self.keep_ratio <= 1:
            raise AnyActError(f"keep_ratio must be in (0, 1], got {self.keep_ratio}")
        if self.temperature <= 0 or self.residual_temperature <= 0:
            raise AnyActError("temperatures must be > 0")
        if self.residual_layers is not None and not (isinstance(self.residual_layers, (int, np.integer))
                                                     and 0 <= self.residual_layers <= 5):
            raise AnyActError(f"residual_layers must be an integer in 0..5, got {self.residual_layers!r}")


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


def _stacked_uniform(uniforms: Sequence[UniformFn], shape: tuple[int, ...]) -> np.ndarray:
    """One draw of `shape` from each candidate's stream, in candidate order: (K,) + shape."""
    return np.stack([np.asarray(u(shape)) for u in uniforms])


def masked_decode_batch(logits_fn: Callable[[np.ndarray], np.ndarray], n_tokens: int, mask_id: int, num_codes: int,
                        uniforms: Sequence[UniformFn], steps: int = 10, keep_ratio: float = 0.1,
                        temperature: float = 1.0, fixed: np.ndarray | None = None) -> np.ndarray:
    """Base-layer tokens (K, N) of K independent candidates decoded side by side: one
    `logits_fn(ids (K, N)) -> (K, N, C)` call per step (already guided logits) serves all of
    them. Candidate k draws its noise from `uniforms[k]` only, in the single-sequence order, so
    each row equals :func:`masked_decode` run alone with that stream (every operation below is
    per row).

    ``fixed`` (temporal inpainting, MoMask-style): ``(N,)`` codes, -1 where free; fixed positions
    hold their code from the start, are never masked (confidence LOCKED) and condition the
    others; the cosine schedule runs over the free positions only. ``None``: all free (the
    plain loop, unchanged)."""
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    kc = len(uniforms)
    if kc < 1:
        raise ValueError("at least one candidate (one uniform stream) is needed")
    ids = np.full((kc, n_tokens), mask_id, dtype=np.int64)
    scores = np.zeros((kc, n_tokens), dtype=np.float32)
    n_free = n_tokens
    if fixed is not None:
        fixed = np.asarray(fixed, dtype=np.int64).reshape(-1)
        if fixed.shape != (n_tokens,) or (fixed >= num_codes).any():
            raise ValueError(f"fixed must be ({n_tokens},) codes in [-1, {num_codes}), got shape {fixed.shape}")
        keep = fixed >= 0
        ids[:, keep] = fixed[keep]
        scores[:, keep] = LOCKED
        n_free = int((~keep).sum())
        if n_free == 0:
            return ids
    k = topk_keep(num_codes, keep_ratio)
    for n_mask in num_masked_schedule(n_free, steps):
        ranks = np.argsort(np.argsort(scores, axis=-1, kind="stable"), axis=-1, kind="stable")
        is_mask = ranks < n_mask
        ids = np.where(is_mask, mask_id, ids)
        logits = logits_fn(ids)
        pred = filtered_sample(logits, k, temperature, gumbel(_stacked_uniform(uniforms, (n_tokens, num_codes))))
        probs = softmax(logits)
        ids = np.where(is_mask, pred, ids)
        conf = np.take_along_axis(probs, pred[..., None], axis=-1)[..., 0].astype(np.float32)
        scores = np.where(is_mask, conf, np.float32(LOCKED))
    return ids


def masked_decode(logits_fn: Callable[[np.ndarray], np.ndarray], n_tokens: int, mask_id: int, num_codes: int,
                  uniform: UniformFn, steps: int = 10, keep_ratio: float = 0.1, temperature: float = 1.0) -> np.ndarray:
    """Base-layer tokens (N,) by iterative masked decoding. `logits_fn(ids (N,)) -> (N, C)`
    returns the already guided logits for one sequence (:func:`masked_decode_batch` with K = 1)."""
    return masked_decode_batch(lambda ids: logits_fn(ids[0])[None], n_tokens, mask_id, num_codes, [uniform],
                               steps, keep_ratio, temperature)[0]


def residual_decode_batch(logits_fn: Callable[[np.ndarray, int], np.ndarray], base: np.ndarray, num_quantizers: int,
                          num_codes: int, uniforms: Sequence[UniformFn], keep_ratio: float = 0.1,
                          temperature: float = 1.0, layers: int | None = None,
                          fixed: np.ndarray | None = None) -> np.ndarray:
    """All layers (K, N, Q) of K candidates from their base layers `base` (K, N): layers
    q = 1..`layers` (default Q-1) sampled from `logits_fn(tokens (K, N, Q), q) -> (K, N, C)`, one
    call per layer for all candidates, candidate k drawing from `uniforms[k]`; layers above are
    -1 ("not used": the decoder, trained with quantiser dropout, decodes from the layers present).
    ``fixed`` ``(N, Q)``: positions whose row has a code >= 0 in layer 1 keep their fixed residual
    codes (temporal inpainting); sampling still runs for every position, in the same order."""
    base = np.asarray(base)
    if base.ndim != 2 or base.shape[0] != len(uniforms):
        raise ValueError(f"base must be (K, N) with K = {len(uniforms)} uniform streams, got shape {base.shape}")
    kc, n = base.shape
    layers = num_quantizers - 1 if layers is None else layers
    if not 0 <= layers <= num_quantizers - 1:
        raise ValueError(f"residual layers must be in 0..{num_quantizers - 1}, got {layers}")
    tokens = np.full((kc, n, num_quantizers), -1, dtype=np.int64)
    tokens[:, :, 0] = base
    k = topk_keep(num_codes, keep_ratio)
    keep = None
    if fixed is not None:
        fixed = np.asarray(fixed, dtype=np.int64)
        if fixed.shape != (n, num_quantizers):
            raise ValueError(f"fixed must be ({n}, {num_quantizers}), got shape {fixed.shape}")
        keep = fixed[:, 1] >= 0 if num_quantizers > 1 else np.zeros(n, bool)
    for q in range(1, layers + 1):
        logits = logits_fn(tokens, q)
        tokens[:, :, q] = filtered_sample(logits, k, temperature, gumbel(_stacked_uniform(uniforms, (n, num_codes))))
        if keep is not None and keep.any():
            tokens[:, keep, q] = fixed[keep, q]
    return tokens


def residual_decode(logits_fn: Callable[[np.ndarray, int], np.ndarray], base: np.ndarray, num_quantizers: int,
                    num_codes: int, uniform: UniformFn, keep_ratio: float = 0.1, temperature: float = 1.0,
                    layers: int | None = None) -> np.ndarray:
    """All layers (N, Q) of one sequence: :func:`residual_decode_batch` with K = 1, `logits_fn(tokens (N, Q), q)
    -> (N, C)`."""
    return residual_decode_batch(lambda t, q: logits_fn(t[0], q)[None], np.asarray(base)[None], num_quantizers,
                                 num_codes, [uniform], keep_ratio, temperature, layers)[0]


def guide(rows: np.ndarray, scale: float) -> np.ndarray:
    """rows[0] conditional, rows[1] unconditional: u + scale (t - u). Rows may carry more
    leading axes (rows[0] = (K, N, C) for K candidates)."""
    t, u = rows[0], rows[1]
    return u + np.float32(scale) * (t - u)
