"""Condition pairs for the adapters, built only from human mocap (`make condition-data`).

For every take (20 fps, canonical, decoded from the `make data` features) this writes, aligned
frame by frame with the features:
  local3d (F, 40): the 10 sparse joints, root-anchored and globally L2-normalised (30) + mask (10)
  global  (F, 5):  root planar position x, z (m, from the take's start), root height (m), yaw sin, cos
  local2d (K, F, 30): K random virtual-camera projections with the training augmentation
                   (symmetric limb scaling, global rotation, jitter, dropout), normalised like
                   every cue (`anyact_runtime.cue.cue.normalized`): 10 x 2 + mask (10)
Derived from the shared data: git-ignored under data/, never committed.

    python -m anyact_training.data.condition_data --data data/processed --out data/condition [--views 4]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from anyact_runtime.cue.cue import normalize_local_3d, normalized
from anyact_runtime.cue.layout import LOCAL2D_DIM, NUM_CUE_JOINTS, condition_rows
from anyact_runtime.geometry.projection import AugmentParams, CameraParams, project_cue
from anyact_runtime.motion.features import FPS, HIPS, facing_angles, features_to_motion
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES


def take_conditions(features: np.ndarray, rng: np.random.Generator, views: int,
                    camera: CameraParams = CameraParams(), augment: AugmentParams = AugmentParams()):
    joints = features_to_motion(features, FPS).joints()
    f = len(joints)
    sparse = joints[:, list(CUE_JOINT_INDICES)]
    l3, m3 = normalize_local_3d(sparse, np.ones((f, NUM_CUE_JOINTS), bool))
    local3d = condition_rows(l3, m3)
    yaw = facing_angles(joints)
    root = joints[:, HIPS]
    glob = np.stack([root[:, 0], root[:, 2], root[:, 1], np.sin(yaw), np.cos(yaw)], axis=1).astype(np.float32)
    local2d = np.zeros((views, f, LOCAL2D_DIM), np.float32)
    for k in range(views):
        cue = project_cue(joints, FPS, rng, camera_params=camera, augment=augment)
        j2, m2 = normalized(cue)
        local2d[k] = condition_rows(j2, m2)
    return local3d, glob, local2d


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/processed"))
    ap.add_argument("--out", type=Path, default=Path("data/condition"))
    ap.add_argument("--views", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for si, split in enumerate(("train", "val", "test")):
        d = np.load(args.data / f"{split}.npz")
        rng = np.random.default_rng([args.seed, si])
        l3s, gs, l2s = [], [], []
        for s, n in zip(d["starts"], d["lengths"]):
            l3, g, l2 = take_conditions(d["features"][s:s + n].astype(np.float64), rng, args.views)
            l3s.append(l3); gs.append(g); l2s.append(l2)
        np.savez(args.out / f"{split}.npz", local3d=np.concatenate(l3s), global_=np.concatenate(gs),
                 local2d=np.concatenate(l2s, axis=1), starts=d["starts"], lengths=d["lengths"], names=d["names"])
        print(f"{split}: {len(l3s)} takes, {args.views} views each", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
