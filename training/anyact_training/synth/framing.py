"""How the keypoint heads were trained to see a character: the crop margin the runtime must use.

    python -m anyact_training.synth.framing --kind animal --card models/vfe/animal.json
    python -m anyact_training.synth.framing --kind human --card models/vfe/human.json

The renders of :mod:`.keypoints` place the figure so that it spans 35-95% of the image side. At
run time a head is fed the square crop around its own confident keypoints, ``crop_margin`` times
their extent (:class:`anyact_runtime.vfe.heads.KeypointHead`). Keypoints lie inside the body
(paws, eyes, tail root), so their extent is smaller than the figure's: a margin picked by eye
(1.35 until session 12) makes the keypoints fill 74% of the crop, where the training images have
them fill a median of about half. This module measures that share on the head's own training
distribution (``n`` seeded renders at the head's input size, the same sampler as the data build)
and gives ``crop_margin = 1 / median`` share; with ``--card`` it writes the value and its record
into the head's card (the card then reads it through :class:`anyact_runtime.cards.HeadCard`).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from anyact_runtime.cards import HeadCard, read_card

__all__ = ["keypoint_extent", "framing", "measure", "main"]

# seeds of the measurement: a split id the data build never uses (it uses 0 = train, 1 = val)
_SPLIT_ID = 7


def keypoint_extent(keypoints: np.ndarray, visible: np.ndarray, size: float) -> np.ndarray:
    """(N, K, 2) pixel keypoints and (N, K) visibility of square ``size``-px images -> (M,) the
    longer side of each image's visible-keypoint box over ``size``, for the M images with at least
    3 visible keypoints (the runtime's rule for placing a crop)."""
    kp = np.asarray(keypoints, np.float64)
    vis = np.asarray(visible, bool)
    if kp.ndim != 3 or kp.shape[-1] != 2 or vis.shape != kp.shape[:2]:
        raise ValueError(f"keypoints (N, K, 2) and visible (N, K) expected, got {kp.shape} and {vis.shape}")
    out = []
    for p, v in zip(kp, vis):
        if v.sum() >= 3:
            q = p[v]
            out.append(float((q.max(0) - q.min(0)).max()) / size)
    return np.array(out)


def framing(keypoints: np.ndarray, visible: np.ndarray, size: float) -> dict:
    """The framing record of a set of training images: the quartiles of :func:`keypoint_extent`
    and ``crop_margin`` = 1 / its median (ValueError if no image has 3 visible keypoints)."""
    ext = keypoint_extent(keypoints, visible, size)
    if ext.size == 0:
        raise ValueError("no image has 3 visible keypoints: nothing to measure the framing on")
    q25, med, q75 = np.percentile(ext, [25, 50, 75])
    return {"images": int(ext.size), "extent_median": round(float(med), 4), "extent_q25": round(float(q25), 4),
            "extent_q75": round(float(q75), 4), "crop_margin": round(1.0 / float(med), 3)}


def measure(kind: str, size: int, n: int = 300, seed: int = 0, processed: Path | None = None) -> dict:
    """Render ``n`` training samples of head ``kind`` ("human" / "animal") at ``size`` px with the
    data build's sampler (humans posed from ``processed``'s train split, else procedural poses)
    and return :func:`framing` of them."""
    from anyact_runtime.testing.synthetic import procedural_figure

    from .keypoints import PoseSource
    from .renderer import SynthRenderer
    kind_id = {"human": 0, "animal": 1}[kind]
    kps, vis = np.zeros((n, 17, 2)), np.zeros((n, 17), bool)
    poses = None
    if kind == "human":
        poses = PoseSource(processed, "train") if processed is not None else None
        fallback = procedural_figure(max(n, 2), 30.0, rate_hz=0.45, seed=seed) if poses is None else None
    with SynthRenderer(size) as r:
        for i in range(n):
            rng = np.random.default_rng([seed, kind_id, _SPLIT_ID, i])
            if kind == "animal":
                s = r.animal_sample(rng)
            else:
                s = r.human_sample(poses.sample(rng) if poses is not None else fallback[i], rng)
            kps[i], vis[i] = s.keypoints, s.visible
    return framing(kps, vis, size)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", choices=("human", "animal"), required=True)
    ap.add_argument("--card", type=Path, help="the head's card: its input size is used and crop_margin written")
    ap.add_argument("--size", type=int, help="render size (default: the card's input size)")
    ap.add_argument("-n", type=int, default=300, help="renders (default 300)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--processed", type=Path, default=Path("data/processed"),
                    help="human poses from this data build's train split (procedural poses if it is missing)")
    args = ap.parse_args(argv)
    card = HeadCard.load(args.card) if args.card else None
    size = args.size or (card.input_size if card else None)
    if size is None:
        ap.error("give --size or --card")
    processed = args.processed if (args.processed / "manifest.json").is_file() else None
    rec = measure(args.kind, size, args.n, args.seed, processed)
    rec.update(size=size, seed=args.seed, poses=("mocap train split" if processed else "procedural") if args.kind == "human"
               else "animal sampler", command=" ".join(["python -m anyact_training.synth.framing", *(argv or sys.argv[1:])]))
    print(json.dumps(rec, indent=1))
    if card is not None:
        raw = read_card(args.card)
        raw["crop_margin"] = rec["crop_margin"]
        raw["framing"] = rec
        HeadCard.from_dict(raw, where=str(args.card)).write(args.card)
        print(f"wrote crop_margin {rec['crop_margin']} into {args.card}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
