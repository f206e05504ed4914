"""The worker processes (multiprocessing, spawn context); :mod:`.pool` supervises them.

Each worker imports the runtime once, creates and warms its ONNX sessions at start, then loops:
claim the oldest queued job from SQLite, run it through the runtime (:func:`~anyact_runtime.
vfe.extract_cue` for a video, then :func:`~anyact_runtime.generator.generate`), write the files
under ``work/attempt-N/`` and commit them with :meth:`~.jobs.JobStore.complete` (renames into
place + the ``done`` row in one transaction). A heartbeat thread extends the job's lease every
:data:`HEARTBEAT_S` seconds; when the job stops being ours (cancelled, timed out, re-queued)
the work is abandoned at the next checkpoint and its files are discarded.

A worker above its ``max_rss_mb`` after a job exits with :data:`RECYCLE_EXIT` and is replaced.
"""
from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from .jobs import JobStore, fsync_dir

LEASE_S = 15.0
HEARTBEAT_S = 2.0
POLL_S = 0.15
DEBUG_DELAY_ENV = "ANYACT_SERVER_DEBUG_DELAY"  # testing hook: seconds to sleep in the "generating" stage


@dataclass
class WorkerConfig:
    data: str
    index: int
    parent_pid: int
    max_seconds: float
    lease_s: float = LEASE_S
    verbose: bool = False
    beat_s: float = HEARTBEAT_S  # the process heartbeat (workers.heartbeat), busy or idle
    max_rss_mb: float = 0.0  # recycle (exit RECYCLE_EXIT between jobs) above this resident size; 0: never


RECYCLE_EXIT = 75  # a worker that exits with this code between jobs asked to be replaced (memory)


def resident_mb() -> float:
    """This process's resident set size in MB (Linux /proc; 0 where it cannot be read)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return 0.0


class Abandoned(Exception):
    """The job is no longer ours (cancelled, timed out or re-queued): stop and discard."""


def log(msg: str) -> None:
    print(f"[anyact worker {os.getpid()}] {msg}", file=sys.stderr, flush=True)


def _die_with_parent() -> None:
    """Linux: SIGKILL this process when the server process dies (also after kill -9)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


# ----------------------------------------------------------------------------------------------
# the runtime calls
# ----------------------------------------------------------------------------------------------

def _fresh_generator():
    """The process-wide generator, re-created once if the cue adapter appeared after start."""
    from ..generation import generator as gen
    g = gen.default_generator()
    if g.cue is None and (g.cue_dir / "mask_transformer_cue.onnx").is_file():
        g = gen.default_generator(reload=True)
    return g


def warm() -> dict:
    """Create every ONNX session this worker will use and run one short generation."""
    from ..generation.generator import generate
    t = time.perf_counter()
    notes = {}
    g = _fresh_generator()
    generate(text="a person walks forward", seconds=0.8, seed=0)
    notes["cue_adapter"] = g.cue is not None
    try:
        from ..vfe.heads import HEAD_KINDS, KeypointHead
        for k in HEAD_KINDS:
            KeypointHead(k)
        notes["heads"] = True
    except Exception as e:  # missing heads only matter for video jobs without keypoints
        notes["heads"] = False
        notes["heads_error"] = str(e)[:300]
    notes["warm_s"] = round(time.perf_counter() - t, 3)
    return notes


class _Heartbeat(threading.Thread):
    def __init__(self, store: JobStore, job: str, worker: str, attempt: int, lease_s: float):
        super().__init__(daemon=True, name="heartbeat")
        self.store, self.job, self.worker, self.attempt, self.lease_s = store, job, worker, attempt, lease_s
        self.stage: str | None = None
        self.progress: float | None = None
        self.lost = False
        self._halt = threading.Event()
        self._kick = threading.Event()

    def update(self, stage: str | None = None, progress: float | None = None, now: bool = False) -> None:
        if stage is not None:
            self.stage = stage
        if progress is not None:
            self.progress = progress
        if now:
            self._kick.set()
        if self.lost:
            raise Abandoned()

    def run(self) -> None:
        while not self._halt.is_set():
            try:
                if not self.store.heartbeat(self.job, self.worker, self.attempt, self.lease_s,
                                            self.stage, self.progress):
                    self.lost = True
                    return
            except Exception as e:  # a transient db error: try again on the next beat
                log(f"heartbeat failed: {e}")
            self._kick.wait(HEARTBEAT_S)
            self._kick.clear()

    def stop(self) -> None:
        self._halt.set()
        self._kick.set()


class _JobProgress:
    """The runtime's progress protocol (``with p.stage(name, total) as tick: tick(n)``; also a
    plain ``p(n)`` callable) -> the job's progress in [lo, hi], and a cancellation checkpoint."""

    def __init__(self, hb: _Heartbeat, lo: float, hi: float, total: int | None = None):
        self.hb, self.lo, self.hi, self.total, self.done = hb, lo, hi, total, 0

    def _tick(self, n=1, total=None):
        self.done += n
        total = total or self.total
        frac = min(1.0, self.done / total) if total else 0.0
        self.hb.update(progress=self.lo + (self.hi - self.lo) * frac)

    def __call__(self, n=1):
        self._tick(n)

    @contextlib.contextmanager
    def stage(self, name: str, total: int | None = None):
        self.done = 0
        yield lambda n=1: self._tick(n, total)


def _public_message(exc: BaseException, job_dir: Path) -> str:
    """The runtime's message without the server's directories (job files -> their names,
    the model directory -> ``models``)."""
    from ..resources import models_dir
    msg = str(exc) or type(exc).__name__
    for p in (str(job_dir / "input") + os.sep, str(job_dir) + os.sep, str(job_dir)):
        msg = msg.replace(p, "")
    return msg.replace(str(models_dir()), "models")


def run_job(store: JobStore, job: dict, worker: str, cfg: WorkerConfig) -> str:
    """Run one claimed job; returns its final state as this worker saw it."""
    from ..cue.cue import Cue
    from ..errors import AnyActError
    from ..generation.generator import generate

    job_id, attempt = job["id"], int(job["attempts"])
    spec = json.loads(job["spec"]) if isinstance(job["spec"], str) else job["spec"]
    job_dir = Path(cfg.data) / "jobs" / job_id
    inputs = job_dir / "input"
    work = job_dir / "work" / f"attempt-{attempt}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    opts = dict(spec.get("options") or {})
    timings: dict[str, float] = {"queued_s": round(float(job["started"]) - float(job["created"]), 3)}
    warnings: list[str] = []
    hb = _Heartbeat(store, job_id, worker, attempt, cfg.lease_s)
    hb.stage = "preparing"
    hb.start()
    stage = "preparing"
    t_job = time.perf_counter()

    def enter(name: str, progress: float) -> float:
        nonlocal stage
        stage = name
        hb.update(stage=name, progress=progress, now=True)
        return time.perf_counter()

    try:
        t0 = enter("preparing", 0.02)
        video = inputs / spec["inputs"]["video"]["file"] if "video" in spec.get("inputs", {}) else None
        keypoints = None
        if "keypoints" in spec.get("inputs", {}):
            keypoints = json.loads((inputs / "keypoints.json").read_text())
        cue = Cue.load(inputs / "cue.npz") if "cue" in spec.get("inputs", {}) else None
        if video is not None or cue is not None:
            _fresh_generator()
        timings["preparing_s"] = round(time.perf_counter() - t0, 3)
        files: dict[str, Path] = {}
        result: dict = {}
        if video is not None:
            from ..vfe.router import extract_cue
            t0 = enter("extracting", 0.05)
            cue, info = extract_cue(video, keypoints, stride=int(opts.get("stride", 1)),
                                    max_seconds=cfg.max_seconds, progress=_JobProgress(hb, 0.05, 0.6),
                                    allow_sparse=bool(opts.get("allow_sparse", False)),
                                    reanchor=bool(opts.get("reanchor", False)))
            hb.update()
            cue.save(work / "cue.npz")
            files["cue.npz"] = work / "cue.npz"
            result["extract"] = info
            timings["extracting_s"] = round(time.perf_counter() - t0, 3)
        t0 = enter("generating", 0.6 if video is not None else 0.1)
        delay = float(os.environ.get(DEBUG_DELAY_ENV, "0") or 0)
        end = time.monotonic() + delay
        while time.monotonic() < end:
            time.sleep(min(0.05, max(0.0, end - time.monotonic())))
            hb.update()
        kwargs = {k: opts[k] for k in ("seconds", "jump_height", "arm_spread", "path", "cond_scale",
                                        "cue_scale", "steps", "temperature", "refine", "candidates", "cleanup")
                  if opts.get(k) is not None}
        gen_info: dict = {}
        motion = generate(text=spec.get("text"), seed=int(opts.get("seed", 0)), cue=cue, info=gen_info, **kwargs)
        for key in ("refine", "candidates", "cleanup"):  # JD-Min against the cue before/after, the ranking, jitter
            if key in gen_info:
                result[key] = gen_info[key]
        timings["generating_s"] = round(time.perf_counter() - t0, 3)
        t0 = enter("writing", 0.9)
        motion.save_bvh(work / "result.bvh")
        files["result.bvh"] = work / "result.bvh"
        timings["writing_s"] = round(time.perf_counter() - t0, 3)
        result.update({"frames": int(motion.num_frames), "fps": float(motion.fps),
                       "seconds": round(float(motion.num_frames) / float(motion.fps), 3)})
        if opts.get("preview"):
            t0 = enter("preview", 0.93)
            try:
                from ..render import preview  # optional module: imported lazily
            except ImportError:
                warnings.append("preview unavailable: this runtime has no preview renderer "
                                "(anyact_runtime.preview); the BVH is complete")
            else:
                fmt = "gif" if opts["preview"] == "gif" else "mp4"
                on_preview_frame = _JobProgress(hb, 0.93, 0.99, total=max(1, int(motion.num_frames)))
                try:
                    out = work / f"preview.{fmt}"
                    pinfo = preview.render(motion, out, video=video, cue=cue if video is not None else None,
                                           size=(480, 360), stride=int(opts.get("stride", 1)),
                                           progress=on_preview_frame)
                    written = Path(pinfo.get("path", out)) if isinstance(pinfo, dict) else out
                    if written.is_file():
                        name = "preview" + written.suffix.lower()
                        files[name] = written
                        result["preview"] = {"file": name, **{k: v for k, v in (pinfo or {}).items()
                                                              if k != "path" and isinstance(v, (int, float, str, bool))}}
                        if isinstance(pinfo, dict) and pinfo.get("warning"):
                            warnings.append(f"preview: {pinfo['warning']}")
                    else:
                        warnings.append("preview: the renderer wrote no file")
                except Abandoned:
                    raise
                except AnyActError as e:
                    warnings.append(f"preview failed: {_public_message(e, job_dir)}")
                except Exception as e:  # a broken preview never fails the job: the BVH is the product
                    warnings.append(f"preview failed: {type(e).__name__}: {_public_message(e, job_dir)}")
            timings["preview_s"] = round(time.perf_counter() - t0, 3)
        hb.update()
        for p in files.values():
            _fsync_file(p)
        timings["run_s"] = round(time.perf_counter() - t_job, 3)
        result["files"] = sorted(files)

        def finalize():
            for name, p in files.items():
                os.replace(p, job_dir / name)
            fsync_dir(job_dir)

        ok = store.complete(job_id, worker, attempt, finalize, result, timings, warnings)
        return "done" if ok else "abandoned"
    except Abandoned:
        return "abandoned"
    except (AnyActError, ValueError) as e:
        timings["run_s"] = round(time.perf_counter() - t_job, 3)
        # a cue too sparse to generate from keeps its honesty report (lost spans, suggested keyframes)
        report = getattr(e, "report", None)
        partial = {"extract": {"report": report}} if isinstance(report, dict) else None
        store.fail(job_id, worker, attempt, stage, _public_message(e, job_dir), timings, warnings, partial)
        return "failed"
    except Exception as e:
        log(f"job {job_id}: internal error\n{traceback.format_exc()}")
        timings["run_s"] = round(time.perf_counter() - t_job, 3)
        store.fail(job_id, worker, attempt, stage,
                   f"internal error in stage {stage}: {type(e).__name__}: {_public_message(e, job_dir)}",
                   timings, warnings)
        return "failed"
    finally:
        hb.stop()
        shutil.rmtree(work, ignore_errors=True)
        try:
            (job_dir / "work").rmdir()
        except OSError:
            pass


# ----------------------------------------------------------------------------------------------
# the worker process
# ----------------------------------------------------------------------------------------------

class _Stop(BaseException):
    pass


def worker_main(cfg_dict: dict) -> None:
    cfg = WorkerConfig(**cfg_dict)
    _die_with_parent()
    if os.getppid() != cfg.parent_pid:
        return  # the server died before we were started
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the server, which stops us

    def on_term(signum, frame):
        raise _Stop()

    signal.signal(signal.SIGTERM, on_term)
    worker = f"w{cfg.index}-{os.getpid()}"
    store = JobStore(Path(cfg.data) / "jobs.db")
    current = None
    recycle = False
    beating = threading.Event()

    def beat():  # a stopped (SIGSTOP) or frozen process stops beating: the pool's watchdog sees it
        while not beating.wait(cfg.beat_s):
            try:
                store.worker_beat(worker)
            except Exception as e:
                log(f"worker heartbeat failed: {e}")

    try:
        store.worker_state(worker, os.getpid(), "warming")
        threading.Thread(target=beat, daemon=True, name="worker-beat").start()
        try:
            notes = warm()
            store.worker_state(worker, os.getpid(), "idle", json.dumps(notes))
            if cfg.verbose:
                log(f"{worker} ready: {notes}")
        except Exception as e:  # models missing: keep serving, jobs fail with the clear message
            store.worker_state(worker, os.getpid(), "idle", json.dumps({"warm_error": str(e)[:500]}))
            log(f"{worker}: warm-up failed: {e}")
        while True:
            if os.getppid() != cfg.parent_pid:
                return
            job = store.claim(worker, cfg.lease_s)
            if job is None:
                time.sleep(POLL_S)
                continue
            current = (job["id"], int(job["attempts"]))
            state = run_job(store, job, worker, cfg)
            current = None
            if cfg.verbose:
                log(f"{worker}: job {job['id']} {state}")
            rss = resident_mb()
            if cfg.max_rss_mb and rss > cfg.max_rss_mb:
                # between jobs, nothing of ours is running: leave, and the pool starts a fresh worker
                log(f"{worker}: resident memory {rss:.0f} MB > --worker-max-rss-mb {cfg.max_rss_mb:g}; "
                     f"exiting to be replaced")
                recycle = True
                break
    except _Stop:
        if current is not None:
            try:
                store.release(current[0], worker, current[1])
            except Exception:
                pass
    finally:
        beating.set()
        try:
            store.forget_worker(worker)
            store.close()
        except Exception:
            pass
    if recycle:
        sys.stdout.flush(); sys.stderr.flush()
        os._exit(RECYCLE_EXIT)
