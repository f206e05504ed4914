"""The job store: SQLite (WAL, synchronous=FULL) shared by the HTTP server and its workers.

One row per job in ``jobs``; every state change is one short transaction. Ownership of a
running job is the pair ``(worker, attempts)`` written when a worker claims it: heartbeats,
progress, completion and failure are conditional UPDATEs on that pair, so a worker whose job
was re-queued (its lease expired, it was cancelled or timed out) can no longer change it.

Completion is exactly-once in the database: :meth:`JobStore.complete` runs inside ``BEGIN
IMMEDIATE``, re-checks ownership, renames the finished files into place and then flips the row
to ``done`` and appends one row to ``completions``. A job whose worker died is re-run from
scratch (at-least-once *execution*); re-running is idempotent because the same inputs and seed
give byte-identical files.
"""
from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

STATUSES = ("queued", "running", "done", "failed", "cancelled")
FINAL = ("done", "failed", "cancelled")

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    status TEXT NOT NULL,
    stage TEXT,
    progress REAL NOT NULL DEFAULT 0,
    message TEXT,
    spec TEXT NOT NULL,
    created REAL NOT NULL,
    started REAL,
    finished REAL,
    updated REAL,
    attempts INTEGER NOT NULL DEFAULT 0,
    first_started REAL,
    worker TEXT,
    lease_until REAL,
    timings TEXT,
    warnings TEXT,
    result TEXT
);
CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs(status, seq);
CREATE TABLE IF NOT EXISTS completions (
    n INTEGER PRIMARY KEY AUTOINCREMENT,
    job TEXT NOT NULL,
    attempt INTEGER NOT NULL,
    worker TEXT,
    at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS workers (
    id TEXT PRIMARY KEY,
    pid INTEGER,
    state TEXT,
    started REAL,
    heartbeat REAL,
    job TEXT,
    jobs_done INTEGER NOT NULL DEFAULT 0,
    message TEXT
);
"""

MAX_ATTEMPTS = 3  # a job whose worker died this many times is failed (a poison job)


def _now() -> float:
    return time.time()


def _loads(text, default):
    if text is None:
        return default
    try:
        return json.loads(text)
    except ValueError:
        return default


class JobStore:
    """A connection to ``<data>/jobs.db``. Thread-safe (one connection behind a lock); each
    process opens its own store."""

    def __init__(self, path: str | Path, *, timeout: float = 30.0):
        self.path = Path(path)
        self._lock = threading.RLock()
        self.db = sqlite3.connect(str(self.path), timeout=timeout, isolation_level=None,
                                  check_same_thread=False)
        self.db.row_factory = sqlite3.Row
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute(f"PRAGMA busy_timeout={int(timeout * 1000)}")

    @classmethod
    def create(cls, path: str | Path) -> JobStore:
        store = cls(path)
        with store._lock:
            store.db.executescript(SCHEMA)
            cols = {r[1] for r in store.db.execute("PRAGMA table_info(jobs)").fetchall()}
            if "first_started" not in cols:  # a database from before the job deadline
                store.db.execute("ALTER TABLE jobs ADD COLUMN first_started REAL")
                store.db.execute("UPDATE jobs SET first_started=started WHERE started IS NOT NULL")
        return store

    def close(self) -> None:
        with self._lock:
            self.db.close()

    # --- transactions ---------------------------------------------------------------------
    @contextlib.contextmanager
    def _lazy(self):
        """Heartbeats, progress and worker states are not worth an fsync each: they commit
        with synchronous=NORMAL (still safe against a killed process; only a power cut may
        lose the last few, which re-queues at worst). Job state changes use FULL."""
        self.db.execute("PRAGMA synchronous=NORMAL")
        try:
            yield
        finally:
            self.db.execute("PRAGMA synchronous=FULL")

    def _tx(self, fn: Callable[[sqlite3.Connection], object]):
        """Run ``fn(db)`` inside BEGIN IMMEDIATE ... COMMIT (rolled back on any exception)."""
        with self._lock:
            for attempt in range(50):
                try:
                    self.db.execute("BEGIN IMMEDIATE")
                    break
                except sqlite3.OperationalError as e:  # "database is locked" past busy_timeout
                    if "locked" not in str(e) or attempt == 49:
                        raise
                    time.sleep(0.05)
            try:
                out = fn(self.db)
            except BaseException:
                self.db.execute("ROLLBACK")
                raise
            self.db.execute("COMMIT")
            return out

    def _query(self, sql: str, args: Iterable = ()) -> list[sqlite3.Row]:
        with self._lock:
            return self.db.execute(sql, tuple(args)).fetchall()

    # --- submission -----------------------------------------------------------------------
    def submit(self, job_id: str, spec: dict, max_queued: int) -> bool:
        """Insert a queued job unless ``max_queued`` jobs are already queued (then False)."""
        def fn(db):
            (n,) = db.execute("SELECT COUNT(*) FROM jobs WHERE status='queued'").fetchone()
            if n >= max_queued:
                return False
            t = _now()
            db.execute("INSERT INTO jobs (id, status, stage, progress, spec, created, updated) "
                       "VALUES (?, 'queued', 'queued', 0, ?, ?, ?)", (job_id, json.dumps(spec), t, t))
            return True
        return self._tx(fn)

    def count(self, status: str) -> int:
        return self._query("SELECT COUNT(*) FROM jobs WHERE status=?", (status,))[0][0]

    def counts(self) -> dict[str, int]:
        out = {s: 0 for s in STATUSES}
        for row in self._query("SELECT status, COUNT(*) FROM jobs GROUP BY status"):
            out[row[0]] = row[1]
        return out

    def mean_run_seconds(self, last: int = 20) -> float | None:
        rows = self._query("SELECT finished - started FROM jobs WHERE status='done' AND started IS NOT NULL "
                           "ORDER BY seq DESC LIMIT ?", (last,))
        vals = [r[0] for r in rows if r[0] is not None and r[0] >= 0]
        return sum(vals) / len(vals) if vals else None

    # --- worker side ----------------------------------------------------------------------
    def has_queued(self) -> bool:
        return bool(self._query("SELECT 1 FROM jobs WHERE status='queued' LIMIT 1"))

    def claim(self, worker: str, lease_s: float) -> dict | None:
        """Take the oldest queued job: status running, owned by (worker, attempts + 1)."""
        if not self.has_queued():  # cheap read first: no write lock while idle
            return None

        def fn(db):
            t = _now()
            row = db.execute(
                "UPDATE jobs SET status='running', stage='starting', progress=0, worker=?, "
                "attempts=attempts+1, started=?, first_started=COALESCE(first_started, ?), updated=?, "
                "lease_until=? WHERE seq=(SELECT seq FROM jobs WHERE status='queued' ORDER BY seq LIMIT 1) "
                "RETURNING *", (worker, t, t, t, t + lease_s)).fetchone()
            if row is not None:
                db.execute("UPDATE workers SET job=?, state='busy', heartbeat=? WHERE id=?", (row["id"], t, worker))
            return dict(row) if row is not None else None
        return self._tx(fn)

    def heartbeat(self, job_id: str, worker: str, attempt: int, lease_s: float,
                  stage: str | None = None, progress: float | None = None) -> bool:
        """Extend the lease (and record stage / progress); False if the job is no longer ours."""
        t = _now()
        sets, args = ["lease_until=?", "updated=?"], [t + lease_s, t]
        if stage is not None:
            sets.append("stage=?")
            args.append(stage)
        if progress is not None:
            sets.append("progress=?")
            args.append(float(progress))
        with self._lock, self._lazy():
            cur = self.db.execute(f"UPDATE jobs SET {', '.join(sets)} WHERE id=? AND status='running' "
                                  f"AND worker=? AND attempts=?", (*args, job_id, worker, attempt))
            self.db.execute("UPDATE workers SET heartbeat=? WHERE id=?", (t, worker))
            return cur.rowcount == 1

    def complete(self, job_id: str, worker: str, attempt: int, finalize: Callable[[], None],
                 result: dict, timings: dict, warnings: list) -> bool:
        """Exactly-once completion: inside one write transaction, check ownership, run
        ``finalize()`` (renames the finished files into place), mark done, log a completion."""
        def fn(db):
            row = db.execute("SELECT 1 FROM jobs WHERE id=? AND status='running' AND worker=? AND attempts=?",
                             (job_id, worker, attempt)).fetchone()
            if row is None:
                return False
            finalize()
            t = _now()
            db.execute("UPDATE jobs SET status='done', stage='done', progress=1, finished=?, updated=?, "
                       "lease_until=NULL, message=NULL, result=?, timings=?, warnings=? WHERE id=?",
                       (t, t, json.dumps(result), json.dumps(timings), json.dumps(warnings), job_id))
            db.execute("INSERT INTO completions (job, attempt, worker, at) VALUES (?, ?, ?, ?)",
                       (job_id, attempt, worker, t))
            db.execute("UPDATE workers SET job=NULL, state='idle', jobs_done=jobs_done+1 WHERE id=?", (worker,))
            return True
        return self._tx(fn)

    def fail(self, job_id: str, worker: str, attempt: int, stage: str, message: str,
             timings: dict | None = None, warnings: list | None = None, result: dict | None = None) -> bool:
        """Mark a running job failed. ``result``: what the job produced before it failed (e.g. the
        extraction's honesty report of a cue too sparse to generate from); it never holds files."""
        def fn(db):
            t = _now()
            cur = db.execute("UPDATE jobs SET status='failed', stage=?, message=?, finished=?, updated=?, "
                             "lease_until=NULL, timings=?, warnings=?, result=? WHERE id=? AND status='running' "
                             "AND worker=? AND attempts=?",
                             (stage, message, t, t, json.dumps(timings or {}), json.dumps(warnings or []),
                              json.dumps(result) if result else None, job_id, worker, attempt))
            db.execute("UPDATE workers SET job=NULL, state='idle' WHERE id=?", (worker,))
            return cur.rowcount == 1
        return self._tx(fn)

    def release(self, job_id: str, worker: str, attempt: int) -> bool:
        """Graceful shutdown: hand a running job back to the queue (the attempt does not count)."""
        def fn(db):
            cur = db.execute("UPDATE jobs SET status='queued', stage='queued', progress=0, worker=NULL, "
                             "lease_until=NULL, attempts=attempts-1, updated=?, first_started=CASE WHEN "
                             "attempts=1 THEN NULL ELSE first_started END WHERE id=? AND status='running' "
                             "AND worker=? AND attempts=?", (_now(), job_id, worker, attempt))
            return cur.rowcount == 1
        return self._tx(fn)

    # --- supervisor side ------------------------------------------------------------------
    def _requeue(self, db, where: str, args: tuple, why: str, max_attempts: int) -> list[str]:
        t = _now()
        rows = db.execute(f"SELECT id, attempts FROM jobs WHERE status='running' AND {where}", args).fetchall()
        out = []
        for r in rows:
            if r["attempts"] >= max_attempts:
                db.execute("UPDATE jobs SET status='failed', stage='failed', finished=?, updated=?, "
                           "lease_until=NULL, message=? WHERE id=?",
                           (t, t, f"the job was attempted {r['attempts']} times and its worker died each "
                                  f"time ({why}); it is not retried again", r["id"]))
            else:
                db.execute("UPDATE jobs SET status='queued', stage='queued', progress=0, worker=NULL, "
                           "lease_until=NULL, updated=?, message=? WHERE id=?",
                           (t, f"re-queued after attempt {r['attempts']}: {why}", r["id"]))
            out.append(r["id"])
        return out

    def requeue_worker(self, worker: str, why: str, max_attempts: int = MAX_ATTEMPTS) -> list[str]:
        def fn(db):
            out = self._requeue(db, "worker=?", (worker,), why, max_attempts)
            db.execute("DELETE FROM workers WHERE id=?", (worker,))
            return out
        return self._tx(fn)

    def requeue_expired(self, max_attempts: int = MAX_ATTEMPTS) -> list[str]:
        if not self._query("SELECT 1 FROM jobs WHERE status='running' AND lease_until < ? LIMIT 1", (_now(),)):
            return []  # the common case, without taking the write lock
        return self._tx(lambda db: self._requeue(db, "lease_until < ?", (_now(),),
                                                 "its worker stopped sending heartbeats", max_attempts))

    def requeue_all_running(self, max_attempts: int = MAX_ATTEMPTS) -> list[str]:
        """At server start (the data directory is locked, so no worker of ours is alive)."""
        def fn(db):
            out = self._requeue(db, "1=1", (), "the server stopped while it ran", max_attempts)
            # the job deadline counts from a job's first start in this server's run (downtime is
            # not the job's fault); the attempts still count
            db.execute("UPDATE jobs SET first_started=NULL WHERE status='queued'")
            db.execute("DELETE FROM workers")
            return out
        return self._tx(fn)

    def time_out(self, timeout_s: float, deadline_s: float | None = None) -> list[tuple[str, str]]:
        """Fail running jobs whose attempt started more than ``timeout_s`` ago, and running or
        re-queued jobs first started more than ``deadline_s`` ago (the deadline across attempts);
        returns the (job, worker) pairs of the running ones (their workers must be stopped)."""
        deadline_s = float(deadline_s) if deadline_s else float("inf")
        t0 = _now()
        if not self._query("SELECT 1 FROM jobs WHERE (status='running' AND started < ?) OR "
                           "(status IN ('running', 'queued') AND first_started < ?) LIMIT 1",
                           (t0 - timeout_s, t0 - deadline_s)):
            return []

        def fn(db):
            t = _now()
            rows = db.execute("SELECT id, worker, status, attempts, started, first_started FROM jobs WHERE "
                              "(status='running' AND started < ?) OR "
                              "(status IN ('running', 'queued') AND first_started < ?)",
                              (t - timeout_s, t - deadline_s)).fetchall()
            out = []
            for r in rows:
                if r["status"] == "running" and r["started"] < t - timeout_s:
                    msg = (f"timeout: the job ran longer than the server's job timeout ({timeout_s:g} s, "
                           f"--job-timeout) and was stopped")
                else:
                    msg = (f"timeout: the job did not finish within the server's job deadline ({deadline_s:g} s "
                           f"from its first start, --job-deadline) after {r['attempts']} attempt(s); it is not "
                           f"retried again")
                db.execute("UPDATE jobs SET status='failed', stage='failed', message=?, finished=?, updated=?, "
                           "lease_until=NULL WHERE id=?", (msg, t, t, r["id"]))
                if r["status"] == "running":
                    out.append((r["id"], r["worker"]))
            return out
        return self._tx(fn)

    def running_started(self) -> list[float]:
        return [float(r[0]) for r in self._query("SELECT started FROM jobs WHERE status='running' "
                                                 "AND started IS NOT NULL")]

    # --- retention ------------------------------------------------------------------------
    def finished_oldest_first(self) -> list[tuple[str, float | None]]:
        return [(r[0], r[1]) for r in self._query(
            "SELECT id, COALESCE(finished, updated, created) FROM jobs WHERE status IN ('done', 'failed', "
            "'cancelled') ORDER BY COALESCE(finished, updated, created), seq")]

    def delete_finished(self, job_id: str) -> bool:
        """Delete a finished job's row (True), or nothing if it is unknown or not finished."""
        def fn(db):
            cur = db.execute("DELETE FROM jobs WHERE id=? AND status IN ('done', 'failed', 'cancelled')",
                             (job_id,))
            return cur.rowcount == 1
        return self._tx(fn)

    def cancel(self, job_id: str) -> tuple[str, str] | None:
        """Cancel a queued or running job. Returns (status before, status after), None if unknown."""
        def fn(db):
            row = db.execute("SELECT status FROM jobs WHERE id=?", (job_id,)).fetchone()
            if row is None:
                return None
            before = row["status"]
            if before in FINAL:
                return before, before
            t = _now()
            db.execute("UPDATE jobs SET status='cancelled', stage='cancelled', message=?, finished=?, "
                       "updated=?, lease_until=NULL WHERE id=?",
                       (f"cancelled by the client while {before}", t, t, job_id))
            return before, "cancelled"
        return self._tx(fn)

    # --- workers table --------------------------------------------------------------------
    def worker_state(self, worker: str, pid: int, state: str, message: str | None = None) -> None:
        t = _now()
        with self._lock, self._lazy():
            self.db.execute("INSERT INTO workers (id, pid, state, started, heartbeat, message) VALUES (?, ?, ?, ?, ?, ?) "
                            "ON CONFLICT(id) DO UPDATE SET state=excluded.state, heartbeat=excluded.heartbeat, "
                            "message=COALESCE(excluded.message, workers.message)",
                            (worker, pid, state, t, t, message))

    def worker_beat(self, worker: str) -> None:
        """The worker process is alive and running (its own thread, busy or idle)."""
        with self._lock, self._lazy():
            self.db.execute("UPDATE workers SET heartbeat=? WHERE id=?", (_now(), worker))

    def workers(self) -> list[dict]:
        return [dict(r) for r in self._query("SELECT * FROM workers ORDER BY id")]

    def forget_worker(self, worker: str) -> None:
        with self._lock:
            self.db.execute("DELETE FROM workers WHERE id=?", (worker,))

    # --- reading --------------------------------------------------------------------------
    def get(self, job_id: str) -> dict | None:
        rows = self._query("SELECT * FROM jobs WHERE id=?", (job_id,))
        return _decode(rows[0]) if rows else None

    def list(self, limit: int, offset: int, status: str | None = None) -> tuple[list[dict], int]:
        where, args = ("WHERE status=?", (status,)) if status else ("", ())
        total = self._query(f"SELECT COUNT(*) FROM jobs {where}", args)[0][0]
        rows = self._query(f"SELECT * FROM jobs {where} ORDER BY seq DESC LIMIT ? OFFSET ?", (*args, limit, offset))
        return [_decode(r) for r in rows], total

    def completions(self, job_id: str | None = None) -> int:
        if job_id is None:
            return self._query("SELECT COUNT(*) FROM completions")[0][0]
        return self._query("SELECT COUNT(*) FROM completions WHERE job=?", (job_id,))[0][0]

    def all_ids(self) -> set[str]:
        return {r[0] for r in self._query("SELECT id FROM jobs")}


def _decode(row: sqlite3.Row) -> dict:
    d = dict(row)
    d["spec"] = _loads(d.get("spec"), {})
    d["timings"] = _loads(d.get("timings"), {})
    d["warnings"] = _loads(d.get("warnings"), [])
    d["result"] = _loads(d.get("result"), None)
    return d


def fsync_dir(path: str | Path) -> None:
    try:
        fd = os.open(str(path), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
