"""The pool that supervises the worker processes, from a thread of the server process.

It starts ``n`` workers (:func:`.worker.worker_main`, spawn context), re-queues the jobs of a
worker that died and starts a new one (a worker that exited with :data:`.worker.RECYCLE_EXIT`
between jobs is replaced without counting as a death), kills and replaces a worker whose
heartbeat stopped (the watchdog), re-queues jobs whose lease expired, and kills the worker of a
job that ran past the job timeout or the job deadline (the job is failed with "timeout").
"""
from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import asdict
from pathlib import Path

from .jobs import MAX_ATTEMPTS, JobStore
from .worker import HEARTBEAT_S, RECYCLE_EXIT, WorkerConfig, log, worker_main


class WorkerPool:
    """Starts ``n`` workers and supervises them from a thread of the server process."""

    def __init__(self, data: Path, n: int, store: JobStore, *, job_timeout: float, max_seconds: float,
                 verbose: bool = False, stall_timeout: float = 20.0, job_deadline: float | None = None,
                 max_rss_mb: float = 0.0):
        import multiprocessing as mp
        self.ctx = mp.get_context("spawn")
        self.data, self.n, self.store = Path(data), int(n), store
        self.job_timeout, self.max_seconds, self.verbose = float(job_timeout), float(max_seconds), verbose
        self.job_deadline = float(job_deadline) if job_deadline else 2.0 * self.job_timeout
        # the watchdog: a worker whose process heartbeat is older than stall_timeout is killed
        # (SIGKILL works on a stopped process too) and replaced; /health calls it stalled sooner
        self.stall_timeout = float(stall_timeout)
        self.beat_s = max(0.1, min(HEARTBEAT_S, self.stall_timeout / 4.0))
        self.stale_s = min(self.stall_timeout, max(3.0 * self.beat_s, 1.0))
        self.startup_grace = max(120.0, 3.0 * self.stall_timeout)  # spawn -> first heartbeat (imports)
        self.procs: list = [None] * self.n
        self.spawned: list[float] = [0.0] * self.n
        self.deaths: list[list[float]] = [[] for _ in range(self.n)]
        self.stopping = threading.Event()
        self._thread = threading.Thread(target=self._supervise, daemon=True, name="worker-pool")
        self.max_rss_mb = float(max_rss_mb)
        self.restarts = 0
        self.stall_kills = 0
        self.recycled = 0  # workers replaced after they exceeded max_rss_mb (not counted as deaths)
        self.ever_ready = False

    def worker_id(self, i: int) -> str | None:
        p = self.procs[i]
        return f"w{i}-{p.pid}" if p is not None and p.pid else None

    def pids(self) -> list[int]:
        return [p.pid for p in self.procs if p is not None and p.pid]

    def _spawn(self, i: int) -> None:
        cfg = WorkerConfig(data=str(self.data), index=i, parent_pid=os.getpid(), max_seconds=self.max_seconds,
                           verbose=self.verbose, beat_s=self.beat_s, max_rss_mb=self.max_rss_mb)
        p = self.ctx.Process(target=worker_main, args=(asdict(cfg),), name=f"anyact-worker-{i}", daemon=True)
        p.start()
        self.procs[i] = p
        self.spawned[i] = time.time()

    def start(self) -> None:
        self._thread.start()

    def _supervise(self) -> None:
        # all workers are spawned from this (long-lived) thread: PR_SET_PDEATHSIG follows the
        # thread that created a child
        for i in range(self.n):
            self._spawn(i)
        while not self.stopping.wait(0.25):
            try:
                self._tick()
            except Exception as e:
                log(f"supervisor: {e}")
        self._shutdown()

    def _tick(self) -> None:
        now = time.time()
        for i, p in enumerate(self.procs):
            if p is not None and not p.is_alive():
                wid = f"w{i}-{p.pid}"
                jobs = self.store.requeue_worker(wid, f"worker process {p.pid} exited with code {p.exitcode}",
                                                 MAX_ATTEMPTS)
                p.join(0)
                self.procs[i] = None
                if p.exitcode == RECYCLE_EXIT and not jobs:  # a planned replacement, not a death
                    self.recycled += 1
                    if self.verbose:
                        log(f"supervisor: worker {wid} recycled (--worker-max-rss-mb)")
                else:
                    log(f"supervisor: worker {wid} exited ({p.exitcode}); re-queued {jobs or 'nothing'}")
                    self.deaths[i] = [t for t in self.deaths[i] if now - t < 60] + [now]
            if self.procs[i] is None and not self.stopping.is_set():
                if len(self.deaths[i]) >= 5 and now - self.deaths[i][-1] < 5.0:
                    continue  # crashing in a loop: back off
                self._spawn(i)
                self.restarts += 1
        self._watchdog(now)
        self.store.requeue_expired(MAX_ATTEMPTS)
        for job, wid in self.store.time_out(self.job_timeout, self.job_deadline):
            for i in range(self.n):
                if wid is not None and self.worker_id(i) == wid and self.procs[i].is_alive():
                    log(f"supervisor: job {job} timed out; killing worker {wid}")
                    try:
                        os.kill(self.procs[i].pid, signal.SIGKILL)
                    except OSError:
                        pass

    def _watchdog(self, now: float) -> None:
        """Kill a live worker process whose heartbeat stopped (SIGSTOP, a frozen process); the
        next tick re-queues its job and starts a replacement, like any worker death."""
        beats = {w["id"]: w.get("heartbeat") for w in self.store.workers()}
        for i, p in enumerate(self.procs):
            if p is None or not p.is_alive():
                continue
            wid = self.worker_id(i)
            hb = beats.get(wid)
            silent = now - (float(hb) if hb else self.spawned[i])
            limit = self.stall_timeout if hb else self.startup_grace
            if silent > limit:
                log(f"supervisor: worker {wid} sent no heartbeat for {silent:.1f} s (--worker-stall-timeout "
                     f"{self.stall_timeout:g}); killing and replacing it")
                self.stall_kills += 1
                try:
                    os.kill(p.pid, signal.SIGKILL)
                except OSError:
                    pass
                p.join(2.0)

    def _shutdown(self, grace: float = 5.0) -> None:
        """SIGTERM every worker (each hands its running job back to the queue), then SIGKILL
        what is left. Runs on the supervisor thread: the workers die with the thread that
        started them (PR_SET_PDEATHSIG)."""
        for p in self.procs:
            if p is not None and p.is_alive():
                p.terminate()
        deadline = time.time() + grace
        for p in self.procs:
            if p is not None:
                p.join(max(0.0, deadline - time.time()))
                if p.is_alive():
                    p.kill()
                    p.join(1.0)

    def stop(self) -> None:
        self.stopping.set()
        self._thread.join(timeout=10.0)
