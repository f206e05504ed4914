"""Frames for path A's tracker: grey conversion at tracking resolution, decoding run ahead in a thread, and
the backward pass' frame buffer (RAM or a temporary memory-mapped file)."""
from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np

__all__ = ["FrameBuffer", "prefetch", "prepare_gray"]


class FrameBuffer:
    """Grey frames for the backward pass: RAM up to ``limit_bytes``, else a temp memmap."""

    def __init__(self, count: int, shape: tuple[int, int], limit_bytes: float):
        self.kind, self.data, self._tmp = "none", None, None
        if count <= 0:
            return
        if count * shape[0] * shape[1] <= limit_bytes:
            self.data, self.kind = np.empty((count,) + shape, np.uint8), "memory"
        else:
            self._tmp = tempfile.TemporaryDirectory(prefix="anyact_track_")
            self.data = np.memmap(Path(self._tmp.name) / "frames.u8", dtype=np.uint8, mode="w+",
                                  shape=(count,) + shape)
            self.kind = "disk"

    def close(self) -> None:
        if isinstance(self.data, np.memmap):
            self.data._mmap.close()  # release the file before deleting it
        self.data = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def prefetch(items, fn, depth: int = 8):
    """Yield ``fn(item)`` for every item of the iterator ``items``, both run ahead (at most
    ``depth`` items) in a background thread: decoding and grey conversion (OpenCV, which releases
    the GIL) overlap the tracking of the previous frames. An exception in the thread is raised
    here, at the item where it happened; leaving early stops the thread."""
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()
    done = object()

    def put(x) -> bool:
        while not stop.is_set():
            try:
                q.put(x, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work():
        try:
            for item in items:
                if not put((True, fn(item))):
                    break
            else:
                put((True, done))
        except BaseException as e:  # handed to the consumer
            put((False, e))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()

    th = threading.Thread(target=work, name="anyact-decode", daemon=True)
    th.start()
    try:
        while True:
            ok, x = q.get()
            if not ok:
                raise x
            if x is done:
                return
            yield x
    finally:
        stop.set()
        th.join()


def prepare_gray(frame: np.ndarray, tsize: tuple[int, int]) -> np.ndarray:
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if (gray.shape[1], gray.shape[0]) != tsize:
        gray = cv2.resize(gray, tsize, interpolation=cv2.INTER_AREA)
    return gray


