"""Video writers: the one place that opens a ``cv2.VideoWriter`` (previews, overlays, test clips)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2


def open_writer(path: str | Path, fps: float, size: Sequence[int]) -> tuple[cv2.VideoWriter, Path]:
    """A ``cv2.VideoWriter`` for ``path``: ``mp4v`` (.mp4) first, then ``MJPG`` (.avi; the suffix
    is changed if needed). Returns the writer and the path actually written."""
    path = Path(path)
    tries = [("mp4v", path.with_suffix(".mp4")), ("MJPG", path.with_suffix(".avi"))]
    if path.suffix.lower() == ".avi":
        tries = [("MJPG", path), ("mp4v", path.with_suffix(".mp4"))]
    for code, p in tries:
        writer = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*code), float(fps), tuple(int(v) for v in size))
        if writer.isOpened():
            if code == "MJPG":
                writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 95)
            return writer, p
        writer.release()
    raise RuntimeError(f"no working video codec (tried mp4v, MJPG) to write {path}")
