"""Is one method's JD-Min better than another's beyond what the test takes' spread allows? A paired
bootstrap over takes (both methods scored on the same takes, cameras and seeds, as
:mod:`anyact_training.eval.condition` does), so that a ship decision on a 0.004 difference in
the ratio to text-only can say whether that difference is measured or noise.

Two runs of ``eval.condition`` on the same takes (e.g. two guidance settings of one graph), row by
row from their JSON files (``jd_min_per_take``):

    python -m anyact_training.eval.paired NEW.json OLD.json [--row b0] [--row-old b0]
"""
from __future__ import annotations

import argparse
import json
import sys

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


def compare_files(new_path, old_path, row: str, row_old: str | None = None) -> tuple[dict, str]:
    """The paired difference of row ``row`` of ``new_path`` against ``row_old`` (default the same
    row) of ``old_path``, two ``eval.condition`` JSON files; ValueError naming what is missing or
    why the takes cannot be paired."""
    row_old = row_old or row
    per = []
    for path, key in ((new_path, row), (old_path, row_old)):
        try:
            data = json.loads(open(path, encoding="utf-8").read())
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a readable eval.condition JSON file ({e})") from None
        takes = data.get("jd_min_per_take") if isinstance(data, dict) else None
        if not isinstance(takes, dict) or key not in takes:
            have = ", ".join(sorted(takes)) if isinstance(takes, dict) else "none"
            raise ValueError(f"{path}: no row {key!r} in jd_min_per_take (rows: {have})")
        per.append(takes[key])
    if len(per[0]) != len(per[1]):
        raise ValueError(f"{new_path} has {len(per[0])} takes, {old_path} {len(per[1])}: runs on the same takes are needed")
    stats = paired_difference(per[0], per[1])
    return stats, describe(stats, f"{row} of {new_path}", f"{row_old} of {old_path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m anyact_training.eval.paired", description=__doc__.splitlines()[0])
    ap.add_argument("new", help="eval.condition JSON of the new setting")
    ap.add_argument("old", help="eval.condition JSON of the reference setting (same takes, same order)")
    ap.add_argument("--row", default="b0", help="the row of the new file (default b0)")
    ap.add_argument("--row-old", default=None, help="the row of the old file (default: --row)")
    args = ap.parse_args(argv)
    try:
        _, text = compare_files(args.new, args.old, args.row, args.row_old)
    except ValueError as e:
        print(f"paired: error: {e}", file=sys.stderr)
        return 2
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
