"""Temporal smoothing: the one Gaussian filter along time, with its two ways of treating the ends.

* ``ends="hold"``: the first and last samples are repeated (edge padding). The camera follow of the
  augmented cue projection (:func:`~anyact_runtime.geometry.projection.random_camera`) and the
  training's time warps use it.
* ``ends="extrapolate"``: the ends are padded by point reflection (``2 x[0] - x[i]``), so a steady
  drift is followed exactly up to the last frame (no lag at the ends). The preview's follow camera
  (:class:`~anyact_runtime.render.scene.FollowCamera`) uses it.
"""
from __future__ import annotations

import math

import numpy as np

ENDS = ("hold", "extrapolate")


def gaussian_kernel(sigma: float) -> np.ndarray:
    """The normalised Gaussian kernel of ``sigma`` samples, truncated at 3 sigma."""
    r = int(math.ceil(3.0 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    return k / k.sum()


def gaussian_smooth(x: np.ndarray, sigma: float, *, ends: str = "hold") -> np.ndarray:
    """Gaussian filter along axis 0 of ``x`` ``(F, D)``, ``sigma`` in samples (frames).

    ``sigma < 0.5`` or fewer than 2 samples: a copy of ``x``. ``ends``: see the module docstring.
    With ``ends="hold"`` the result is float64; with ``"extrapolate"`` it keeps ``x``'s dtype."""
    if ends not in ENDS:
        raise ValueError(f"ends must be one of {ENDS}, not {ends!r}")
    if sigma < 0.5 or len(x) < 2:
        return x.copy()
    k = gaussian_kernel(sigma)
    r = (len(k) - 1) // 2
    if ends == "hold":
        padded = np.pad(x, ((r, r), (0, 0)), mode="edge")
        return np.stack([np.convolve(padded[:, d], k, mode="valid") for d in range(x.shape[1])], axis=1)
    idx = np.arange(1, r + 1)
    left = 2 * x[0] - x[np.minimum(idx, len(x) - 1)][::-1]
    right = 2 * x[-1] - x[np.maximum(len(x) - 1 - idx, 0)]
    pad = np.concatenate([left, x, right])
    out = np.empty_like(x)
    for c in range(x.shape[1]):
        out[:, c] = np.convolve(pad[:, c], k, mode="valid")
    return out
