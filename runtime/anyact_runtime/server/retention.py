"""Retention: finished jobs (done, failed, cancelled) are deleted when they are older than
``--keep-days`` or, oldest first, while their files together exceed ``--keep-mb``. Queued and
running jobs are never touched. The row goes first (one transaction), then the folder; a crash
in between leaves an orphan folder that the next start removes (``app._recover``).

The :class:`Janitor` runs in a thread of the server process, a pass every
:data:`INTERVAL_S` seconds (``ANYACT_SERVER_JANITOR_S`` overrides it, for tests). A finished
job's size is measured once (its files no longer change) and cached.
"""
from __future__ import annotations

import os
import shutil
import sys
import threading
import time
from pathlib import Path

from .jobs import JobStore

INTERVAL_S = 30.0
INTERVAL_ENV = "ANYACT_SERVER_JANITOR_S"


def dir_bytes(path: Path) -> int:
    total = 0
    for root, _dirs, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(root, f)).st_size
            except OSError:
                pass
    return total


class Janitor:
    def __init__(self, data: Path, store: JobStore, *, keep_days: float, keep_mb: float,
                 interval_s: float | None = None):
        self.data, self.store = Path(data), store
        self.keep_s = float(keep_days) * 86400.0
        self.keep_bytes = int(float(keep_mb) * 1024 * 1024)
        env = os.environ.get(INTERVAL_ENV)
        self.interval_s = float(env) if env else (interval_s or INTERVAL_S)
        self._sizes: dict[str, int] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="janitor")
        self.deleted = 0
        self.kept_bytes = 0
        self.last_pass: float | None = None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def forget(self, job_id: str) -> None:
        with self._lock:
            self._sizes.pop(job_id, None)

    def summary(self) -> dict:
        return {"keep_days": self.keep_s / 86400.0, "keep_mb": self.keep_bytes / 1048576.0,
                "finished_mb": round(self.kept_bytes / 1048576.0, 3), "deleted": self.deleted,
                "last_pass": self.last_pass}

    def _run(self) -> None:
        while True:
            try:
                self.run_once()
            except Exception as e:  # never take the server down; try again next pass
                print(f"[anyact janitor] {type(e).__name__}: {e}", file=sys.stderr, flush=True)
            if self._stop.wait(self.interval_s):
                return

    def _delete(self, job_id: str) -> bool:
        if not self.store.delete_finished(job_id):
            return False
        shutil.rmtree(self.data / "jobs" / job_id, ignore_errors=True)
        self.forget(job_id)
        self.deleted += 1
        return True

    def run_once(self, now: float | None = None) -> list[str]:
        """One pass; returns the ids deleted."""
        now = time.time() if now is None else now
        rows = self.store.finished_oldest_first()  # [(id, finished)]
        gone: list[str] = []
        if self.keep_s > 0:
            for jid, finished in rows:
                if finished is not None and now - float(finished) > self.keep_s and self._delete(jid):
                    gone.append(jid)
        left = [(j, f) for j, f in rows if j not in set(gone)]
        sizes = []
        for jid, _ in left:
            with self._lock:
                n = self._sizes.get(jid)
            if n is None:
                n = dir_bytes(self.data / "jobs" / jid)
                with self._lock:
                    self._sizes[jid] = n
            sizes.append(n)
        total = sum(sizes)
        if self.keep_bytes > 0:
            for (jid, _), n in zip(left, sizes):
                if total <= self.keep_bytes:
                    break
                if self._delete(jid):
                    gone.append(jid)
                    total -= n
        self.kept_bytes = total
        self.last_pass = round(now, 3)
        return gone
