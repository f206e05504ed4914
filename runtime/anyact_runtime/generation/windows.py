"""Motions longer than the model's window: overlapping windows stitched by temporal inpainting.

The shipped transformers (``models/base/mask_transformer.onnx``, ``models/condition/
mask_transformer_cue.onnx``) have learned positions for at most ``max_tokens`` = 50 tokens
(10 s at 20 fps, 4 frames a token; a 51st position fails inside the graph), while the decoder
is convolutional and decodes any length. So a long motion (up to :data:`MAX_TOTAL_SECONDS`) is
sampled window by window (:func:`plan_windows`): window k covers tokens ``[a_k, b_k)`` of at
most ``max_tokens``; its first tokens overlap the previous window and are **fixed** to that
window's tokens (all residual layers too), MoMask-style masked-token inpainting: they are never
masked and condition the new tokens, which are the only ones the cosine schedule samples. With
a cue, each window sees its slice of the cue (normalised once over the whole clip). The whole
token sequence is then decoded in **one** decoder run, so the root (integrated from the decoded
velocities) is continuous and nothing is cut at a seam.

:func:`seam_jerk` measures what a seam would show: jerk (third difference of the joints) within
``radius`` frames of each seam against everywhere else.
"""
from __future__ import annotations

import numpy as np

__all__ = ["MAX_TOTAL_SECONDS", "OVERLAP_TOKENS", "plan_windows", "seams", "seam_jerk"]

MAX_TOTAL_SECONDS = 60.0
OVERLAP_TOKENS = 12   # 2.4 s of context from the previous window


def plan_windows(n_tokens: int, window: int, overlap: int = OVERLAP_TOKENS) -> list[tuple[int, int]]:
    """Token ranges ``[(a, b)]`` covering ``0..n_tokens``: one window if it fits, else windows of
    ``window`` tokens, each starting ``window - overlap`` after the previous one; the last ends
    at ``n_tokens`` (its overlap may be longer)."""
    if n_tokens < 1 or window < 2 or not 0 < overlap < window:
        raise ValueError(f"need n_tokens >= 1, window >= 2 and 0 < overlap < window, got {n_tokens}, {window}, {overlap}")
    if n_tokens <= window:
        return [(0, n_tokens)]
    out, a = [], 0
    while a + window < n_tokens:
        out.append((a, a + window))
        a += window - overlap
    out.append((n_tokens - window, n_tokens))
    return out


def seams(windows: list[tuple[int, int]], downsample: int) -> list[int]:
    """Motion frames where a window's newly sampled tokens begin (the previous window's end)."""
    return [windows[k - 1][1] * downsample for k in range(1, len(windows))]


def seam_jerk(joints: np.ndarray, fps: float, seam_frames, radius: int = 8) -> dict:
    """Jerk at seams vs elsewhere. ``joints`` ``(F, J, 3)`` metres; jerk at frame t is the mean
    over joints of ``|x[t+3] - 3x[t+2] + 3x[t+1] - x[t]| * fps^3`` (m/s^3, centred at t + 1.5).
    Returns ``{"seam": mean within radius frames of a seam, "rest": mean elsewhere, "ratio":
    seam / rest, "seams": the frames}``."""
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or len(j) < 8:
        raise ValueError(f"joints must be (F >= 8, J, 3), got {j.shape}")
    d3 = j[3:] - 3 * j[2:-1] + 3 * j[1:-2] - j[:-3]
    jerk = np.linalg.norm(d3, axis=-1).mean(-1) * fps ** 3
    centre = np.arange(len(jerk)) + 1.5
    near = np.zeros(len(jerk), bool)
    for s in seam_frames:
        near |= np.abs(centre - s) <= radius
    if not near.any() or near.all():
        raise ValueError("no seam inside the motion (or nothing but seams)")
    seam, rest = float(jerk[near].mean()), float(jerk[~near].mean())
    return {"seam": seam, "rest": rest, "ratio": seam / rest if rest > 0 else float("inf"),
            "seams": [int(s) for s in seam_frames]}
