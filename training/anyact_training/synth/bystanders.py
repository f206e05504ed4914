"""Bystanders for the animal head's training images: a rendered person pasted beside the animal.

On real footage a pet is often filmed with its owner: on the walkway dog the animal head, trained on
animals alone (and on people alone as negatives), takes the woman for the dog in several of the
frames looked at. A training image with a person *beside* the animal, and only the animal
labelled, says "the person is not the animal" where it matters: in the same crop.

:func:`paste_bystanders` takes animal renders (uint8 (B, S, S, 3), their keypoints and in-frame
flags) and, for each with probability ``share``, pastes a person cut out of a human render (its
figure mask, occluders included, stored by :mod:`.keypoints` for the human sets) at a random size
(:data:`SCALE` x its rendered size), standing on the animal's ground line (the lowest in-frame
keypoint, +- :data:`GROUND_JITTER` of the side) and entirely to its left or right: the person's box
never overlaps the box of the animal's in-frame keypoints, so no animal keypoint is covered. It
may run out of the image, as a person beside a dog does in a crop around the dog. Labels are
unchanged. ``train_keypoints_bp features --bystanders P --bystander-source DIR`` uses it.
"""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["SCALE", "GROUND_JITTER", "GAP", "paste_bystanders"]

SCALE = (0.7, 1.5)      # the person's size against its own render
GROUND_JITTER = 0.05    # its feet this far (share of the side) above or below the animal's lowest keypoint
GAP = (0.0, 0.15)       # the horizontal gap between the animal's keypoint box and the person (share of the side)


def _cutout(image: np.ndarray, mask: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray] | None:
    ys, xs = np.nonzero(mask)
    if len(ys) < 50:
        return None
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    w, h = max(1, round((x1 - x0) * scale)), max(1, round((y1 - y0) * scale))
    rgb = cv2.resize(image[y0:y1, x0:x1], (w, h), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    m = cv2.resize(mask[y0:y1, x0:x1].astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
    return rgb, m


def paste_bystanders(images: np.ndarray, keypoints: np.ndarray, in_frame: np.ndarray, people: np.ndarray,
                     people_masks: np.ndarray, rng: np.random.Generator, share: float) -> tuple[np.ndarray, np.ndarray]:
    """Paste people beside the animals (module docstring). ``people`` uint8 (N, S, S, 3) human
    renders, ``people_masks`` (N, S, ceil(S / 8)) their bit-packed figure masks. Returns the new
    images (a copy) and (B,) bool: which got a person."""
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"the bystander share must lie in [0, 1], got {share}")
    out = images.copy()
    b, s = images.shape[0], images.shape[1]
    pasted = np.zeros(b, bool)
    if share == 0 or not len(people):
        return out, pasted
    for i in range(b):
        if rng.random() >= share or not in_frame[i].any():
            continue
        j = int(rng.integers(len(people)))
        mask = np.unpackbits(people_masks[j], axis=-1, count=s).astype(bool)
        cut = _cutout(people[j], mask, float(rng.uniform(*SCALE)))
        if cut is None:
            continue
        rgb, m = cut
        h, w = m.shape
        kp = keypoints[i][in_frame[i]]
        lo, hi = kp.min(0), kp.max(0)
        gap = rng.uniform(*GAP) * s
        left = rng.random() < 0.5
        x = int(np.floor(lo[0] - gap)) - 1 - w if left else int(np.ceil(hi[0] + gap)) + 1  # one pixel clear at least
        y = int(round(hi[1] + rng.uniform(-GROUND_JITTER, GROUND_JITTER) * s)) - h  # the feet on the ground line
        # the part of the person inside the image
        cx0, cy0, cx1, cy1 = max(x, 0), max(y, 0), min(x + w, s), min(y + h, s)
        if cx1 <= cx0 or cy1 <= cy0:
            continue
        sub = m[cy0 - y:cy1 - y, cx0 - x:cx1 - x]
        if sub.sum() < 50:
            continue
        region = out[i, cy0:cy1, cx0:cx1]
        region[sub] = rgb[cy0 - y:cy1 - y, cx0 - x:cx1 - x][sub]
        pasted[i] = True
    return out, pasted
