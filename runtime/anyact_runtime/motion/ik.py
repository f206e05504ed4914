"""Two-bone inverse kinematics on joint positions (numpy, vectorised over frames).

    mid, end, bend = two_bone_ik(root, target, l1, l2, pole)

Used by the clean-up filter (:mod:`anyact_runtime.generation.cleanup`, legs back on their planted
ankles) and the procedural rig (``anyact_training.synth.rig``). The cue-fit refinement picks its
middle joints by Viterbi over the IK circle instead (:mod:`anyact_runtime.generation.refine`).
"""
from __future__ import annotations

import numpy as np

__all__ = ["two_bone_ik"]


def two_bone_ik(root: np.ndarray, target: np.ndarray, l1: float, l2: float, pole: np.ndarray, *,
                min_gap: float = 1e-6, max_stretch: float = 1 - 1e-7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Middle joint, end joint and the unit bend direction ``(..., 3)`` of a chain root -> (l1) -> mid -> (l2) -> end reaching for
    ``target``: the root-to-end distance is clamped to ``[|l1 - l2| + min_gap, (l1 + l2) *
    max_stretch]`` (an unreachable target gets the limb stretched towards it), and the middle joint
    bends towards ``pole`` (its part perpendicular to the limb; a pole along the limb falls back to
    ``limb x (1, 0, 0)``)."""
    d = target - root
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    dh = d / dist.clip(1e-9)
    dc = dist.clip(abs(l1 - l2) + min_gap, (l1 + l2) * max_stretch)
    x = (l1 ** 2 - l2 ** 2 + dc ** 2) / (2 * dc)
    r = np.sqrt(np.clip(l1 ** 2 - x ** 2, 0.0, None))
    u = pole - (pole * dh).sum(-1, keepdims=True) * dh
    n = np.linalg.norm(u, axis=-1, keepdims=True)
    alt = np.cross(dh, np.array([1.0, 0.0, 0.0]))
    alt = alt / np.linalg.norm(alt, axis=-1, keepdims=True).clip(1e-12)
    u = np.where(n > 1e-6, u / n.clip(1e-12), alt)
    return root + x * dh + r * u, root + dc * dh, u
