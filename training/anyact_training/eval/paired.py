"""Is one method's JD-Min better than another's beyond what the test takes' spread allows? A paired
bootstrap over takes (both methods scored on the same takes, cameras and seeds, as
:mod:`anyact_training.eval.condition` does), so that a ship decision on a 0.004 difference in
the ratio to text-only can say whether that difference is measured or noise."""
from __future__ import annotations

import numpy as np

BOOTSTRAP = 2000  # resamples of the takes
LEVEL = 0.95      # the interval's coverage


def paired_difference(new, old, boot: int = BOOTSTRAP, level: float = LEVEL, seed: int = 0) -> dict:
    """``new - old`` per take (same takes, same order): the mean difference, its ``level`` interval
    from a bootstrap over takes (percentiles of ``boot`` resampled means), the relative mean
    difference (mean difference / mean of ``old``) with its interval, and the share of takes where
    ``new`` is lower. ValueError for lists of different lengths, fewer than 2 takes, or non-finite
    values."""
    a, b = np.asarray(new, np.float64), np.asarray(old, np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired_difference: two equal-length lists are needed, got {a.shape} and {b.shape}")
    if len(a) < 2:
        raise ValueError(f"paired_difference: at least 2 takes are needed, got {len(a)}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("paired_difference: non-finite values")
    d = a - b
    idx = np.random.default_rng(seed).integers(0, len(d), size=(boot, len(d)))
    means = d[idx].mean(axis=1)
    rel = means / b[idx].mean(axis=1)
    q = [(1 - level) / 2 * 100, (1 + level) / 2 * 100]
    lo, hi = np.percentile(means, q)
    rlo, rhi = np.percentile(rel, q)
    return {"mean": float(d.mean()), "lo": float(lo), "hi": float(hi), "rel": float(d.mean() / b.mean()),
            "rel_lo": float(rlo), "rel_hi": float(rhi), "new_lower_share": float((d < 0).mean()), "takes": len(d)}


def describe(stats: dict, new: str, old: str) -> str:
    """One sentence for a results file: the difference, its interval and what it means."""
    if stats["lo"] > 0:
        verdict = f"({new}) is worse than ({old}) beyond the spread of the takes"
    elif stats["hi"] < 0:
        verdict = f"({new}) is better than ({old}) beyond the spread of the takes"
    else:
        verdict = "the interval contains 0: no difference is measured at this number of takes"
    return (f"({new}) - ({old}), JD-Min per take: mean {stats['mean']:+.4f} ({stats['rel']:+.1%}), "
            f"{LEVEL:.0%} paired-bootstrap interval [{stats['lo']:+.4f}, {stats['hi']:+.4f}] "
            f"([{stats['rel_lo']:+.1%}, {stats['rel_hi']:+.1%}]); ({new}) lower on {stats['new_lower_share']:.0%} "
            f"of {stats['takes']} takes: {verdict}")
