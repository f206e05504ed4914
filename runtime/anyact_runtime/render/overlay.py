"""Draw a cue on the video it came from (the `anyact cue --overlay` output).

Valid joints are drawn as filled dots with their part's colour and the bones between valid
joints as lines; masked joints are listed in the corner (never drawn where they are not known).
Frames are streamed from the video (never all in memory).
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..cue.cue import Cue
from ..motion.skeleton import CUE_JOINT_NAMES
from ..vfe.video import iter_frames, probe
from .writers import open_writer

BONES = ((0, 1), (0, 2), (2, 3), (0, 4), (4, 5), (0, 6), (6, 7), (0, 8), (8, 9))
COLOURS = {0: (255, 255, 255), 1: (255, 255, 255), 2: (0, 200, 255), 3: (0, 200, 255), 4: (255, 120, 0),
           5: (255, 120, 0), 6: (0, 255, 120), 7: (0, 255, 120), 8: (200, 0, 255), 9: (200, 0, 255)}  # BGR


def draw_cue_frame(frame: np.ndarray, joints: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = frame.copy()
    r = max(2, int(round(min(frame.shape[:2]) / 120)))
    for a, b in BONES:
        if mask[a] and mask[b]:
            cv2.line(out, tuple(int(v) for v in joints[a]), tuple(int(v) for v in joints[b]), (230, 230, 230),
                     max(1, r // 2), cv2.LINE_AA)
    for j in range(len(CUE_JOINT_NAMES)):
        if mask[j]:
            cv2.circle(out, tuple(int(v) for v in joints[j]), r, COLOURS[j], -1, cv2.LINE_AA)
            cv2.circle(out, tuple(int(v) for v in joints[j]), r, (0, 0, 0), 1, cv2.LINE_AA)
    lost = [CUE_JOINT_NAMES[j] for j in range(len(CUE_JOINT_NAMES)) if not mask[j]]
    if lost:
        cv2.putText(out, "masked: " + ", ".join(lost), (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 255), 1, cv2.LINE_AA)
    return out


def write_overlay(video: str | Path, cue: Cue, out: str | Path, stride: int = 1) -> Path:
    """Write the video with the cue drawn on it; cue frame k is video frame k * stride."""
    info = probe(video)
    writer, path = open_writer(out, info.fps / stride, (info.width, info.height))
    try:
        for k, (_, frame) in enumerate(iter_frames(video, stride=stride)):
            if k >= cue.num_frames:
                break
            writer.write(draw_cue_frame(frame, cue.joints[k], cue.mask[k]))
    finally:
        writer.release()
    return path
