"""Throughput of the server against the runtime called directly.

:func:`bench_server` starts a real ``anyact serve`` (its default worker count, a temporary data
directory, a free loopback port), submits ``n_jobs`` text jobs at once, waits for all of them,
then runs the same jobs back to back through :func:`~anyact_runtime.generator.generate` in this
process (after one warm-up call, as the workers warm up at start) and compares.

``python -m anyact_runtime.server.bench [--jobs N] [--workers W] [--json out.json]``

``--hostile`` measures the issue-13 targets instead (:func:`bench_slow_sockets`,
:func:`bench_stopped_worker`); ``--preview-memory`` a worker's memory over preview jobs
(:func:`bench_preview_memory`).
"""
from __future__ import annotations

import argparse
import http.client
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PROMPTS = ("a person walks forward", "a person jumps in place", "a person waves with the right hand",
           "a person runs in a circle", "a person does jumping jacks")


def _request(port: int, method: str, path: str, body: bytes | None = None, headers: dict | None = None):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


def _jobs(n: int, seconds: float) -> list[dict]:
    return [{"text": PROMPTS[i % len(PROMPTS)], "options": {"seed": i, "seconds": seconds}} for i in range(n)]


def proc_mem_mb(pid: int) -> tuple[float, float]:
    """(VmRSS, VmHWM) of a process in MB, 0 if it is gone."""
    out = {"VmRSS": 0.0, "VmHWM": 0.0}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            k = line.split(":", 1)[0]
            if k in out:
                out[k] = int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return out["VmRSS"], out["VmHWM"]


def bench_server(n_jobs: int = 10, workers: int | None = None, seconds: float = 4.0) -> dict:
    """N text jobs through a real server vs the same jobs through generate() in one process.

    Returns ``{"n_jobs", "workers", "server_s", "direct_s", "ratio" (server_s / direct_s),
    "server_jobs_per_s", "direct_jobs_per_s", "peak_rss_mb": {...}}``."""
    from . import default_workers

    workers = workers or default_workers()
    if not 1 <= n_jobs <= 200:
        raise ValueError(f"n_jobs must be in 1..200, got {n_jobs}")
    jobs = _jobs(n_jobs, seconds)
    with tempfile.TemporaryDirectory(prefix="anyact-bench-") as tmp:
        data = Path(tmp) / "data"
        log = open(Path(tmp) / "server.log", "w")
        cmd = [sys.executable, "-m", "anyact_runtime.server", "--port", "0", "--data", str(data),
               "--workers", str(workers), "--queue", str(max(32, n_jobs))]
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            port = _wait_ready(proc, data, workers)
            t0 = time.perf_counter()
            ids = []
            for job in jobs:
                status, body = _request(port, "POST", "/jobs", json.dumps(job).encode(),
                                        {"Content-Type": "application/json"})
                if status != 202:
                    raise RuntimeError(f"bench: POST /jobs answered {status}: {body[:300]!r}")
                ids.append(json.loads(body)["id"])
            pending = set(ids)
            while pending:  # one listing request per poll, not one per job
                _, body = _request(port, "GET", "/jobs?limit=200")
                for j in json.loads(body)["jobs"]:
                    if j["id"] in pending and j["status"] in ("failed", "cancelled"):
                        raise RuntimeError(f"bench: job {j['id']} {j['status']}: {j.get('message')}")
                    if j["id"] in pending and j["status"] == "done":
                        pending.discard(j["id"])
                if pending:
                    time.sleep(0.05)
            server_s = time.perf_counter() - t0
            _, body = _request(port, "GET", "/health")
            pids = [proc.pid] + [w["pid"] for w in json.loads(body)["workers"]["list"]]
            hwm = {str(p): round(proc_mem_mb(p)[1], 1) for p in pids}
        finally:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
            log.close()

        from ..generation.generator import generate
        generate(text="a person walks forward", seconds=0.8, seed=0)  # warm, as the workers are
        t0 = time.perf_counter()
        for i, job in enumerate(jobs):
            m = generate(text=job["text"], **job["options"])
            m.save_bvh(Path(tmp) / f"direct-{i}.bvh")
        direct_s = time.perf_counter() - t0
    return {"n_jobs": n_jobs, "workers": workers, "cpu_count": os.cpu_count(), "seconds_per_job": seconds,
            "server_s": round(server_s, 3), "direct_s": round(direct_s, 3),
            "ratio": round(server_s / direct_s, 3),
            "server_jobs_per_s": round(n_jobs / server_s, 3), "direct_jobs_per_s": round(n_jobs / direct_s, 3),
            "peak_rss_mb": {"server": hwm.get(str(pids[0])),
                            "workers": [hwm[str(p)] for p in pids[1:]],
                            "total": round(sum(hwm.values()), 1)}}


class _Server:
    """``anyact serve`` on a free loopback port in a temporary directory (its own process group)."""

    def __init__(self, tmp: str, workers: int, args: tuple = (), env: dict | None = None):
        self.data = Path(tmp) / "data"
        self.log = open(Path(tmp) / "server.log", "w")
        cmd = [sys.executable, "-m", "anyact_runtime.server", "--port", "0", "--data", str(self.data),
               "--workers", str(workers), *args]
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True,
                                     env={**os.environ, **(env or {})})
        self.port = _wait_ready(self.proc, self.data, workers)

    def json(self, method: str, path: str, obj=None):
        body = json.dumps(obj).encode() if obj is not None else None
        status, data = _request(self.port, method, path, body, {"Content-Type": "application/json"} if body else {})
        return status, json.loads(data)

    def wait(self, job_id: str, timeout: float = 600.0) -> dict:
        deadline = time.time() + timeout
        while time.time() < deadline:
            _, job = self.json("GET", f"/jobs/{job_id}")
            if job["status"] in ("done", "failed", "cancelled"):
                return job
            time.sleep(0.05)
        raise RuntimeError(f"bench: job {job_id} did not finish in {timeout} s")

    def close(self) -> None:
        os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        self.log.close()


def _pct(vals: list[float], q: float) -> float:
    v = sorted(vals)
    return v[min(len(v) - 1, max(0, int(round(q * (len(v) - 1)))))]


def open_slow_sockets(port: int, n: int, distinct: bool) -> list:
    """``n`` sockets that send the start of a request head and then nothing; with ``distinct``
    each from its own loopback address (127.0.1.x ...: n different clients, where the system has
    them; otherwise they all come from 127.0.0.1)."""
    import socket
    out = []
    for i in range(n):
        s = socket.socket()
        if distinct:
            try:
                s.bind((f"127.0.{1 + i // 250}.{1 + i % 250}", 0))
            except OSError:
                pass
        s.connect(("127.0.0.1", port))
        s.sendall(b"GET /health HTTP/1.1\r\nX-Slow: ")
        out.append(s)
    return out


def drip(sockets: list, stop) -> None:
    """One byte a second on every socket until ``stop`` (a threading.Event) is set: a per-read
    timeout never fires (a thread target)."""
    while not stop.wait(1.0):
        for s in sockets:
            try:
                s.send(b"a")
            except OSError:
                pass


def bench_slow_sockets(n_sockets: int = 200, n_health: int = 100, workers: int | None = None) -> dict:
    """Issue 13 target: with ``n_sockets`` slow sockets open (half from 127.0.0.1, half each from
    its own 127.0.1.x address; each sends the start of a request head, then a byte a second),
    ``/health`` p95 < 100 ms and a new job is accepted and finishes."""
    import threading

    from . import default_workers
    workers = workers or default_workers()
    with tempfile.TemporaryDirectory(prefix="anyact-bench-") as tmp:
        srv = _Server(tmp, workers)
        slow, stop = [], threading.Event()
        try:
            slow = (open_slow_sockets(srv.port, n_sockets // 2, distinct=False)
                    + open_slow_sockets(srv.port, n_sockets - n_sockets // 2, distinct=True))
            threading.Thread(target=drip, args=(slow, stop), daemon=True).start()
            time.sleep(0.5)
            lat, codes = [], {}
            for _ in range(n_health):
                t0 = time.perf_counter()
                status, _ = _request(srv.port, "GET", "/health")
                lat.append(1000 * (time.perf_counter() - t0))
                codes[status] = codes.get(status, 0) + 1
                time.sleep(0.02)
            _, h = srv.json("GET", "/health")
            t0 = time.perf_counter()
            status, body = srv.json("POST", "/jobs", {"text": "a person walks forward", "options": {"seconds": 2}})
            submit_ms = 1000 * (time.perf_counter() - t0)
            job = srv.wait(body["id"]) if status == 202 else {"status": f"refused {status}"}
        finally:
            stop.set()
            for s in slow:
                s.close()
            srv.close()
    return {"slow_sockets": n_sockets, "health_requests": n_health, "health_status_codes": codes,
            "health_p50_ms": round(_pct(lat, 0.5), 2), "health_p95_ms": round(_pct(lat, 0.95), 2),
            "health_max_ms": round(max(lat), 2), "target_p95_ms": 100, "met": _pct(lat, 0.95) < 100 and
            codes.get(200) == n_health and status == 202 and job["status"] == "done",
            "new_job_submit_status": status, "new_job_submit_ms": round(submit_ms, 1),
            "new_job_status": job["status"], "connections": h.get("connections")}


def bench_stopped_worker(job_timeout: float = 30.0, stall_timeout: float = 20.0) -> dict:
    """Issue 13 target: SIGSTOP the only worker in the middle of a job; it is killed and
    replaced and the job finishes within 2 x the job timeout of its submission."""
    with tempfile.TemporaryDirectory(prefix="anyact-bench-") as tmp:
        srv = _Server(tmp, 1, ("--job-timeout", str(job_timeout), "--worker-stall-timeout", str(stall_timeout)),
                      env={"ANYACT_SERVER_DEBUG_DELAY": "2"})
        try:
            _, h = srv.json("GET", "/health")
            old = h["workers"]["list"][0]["pid"]
            t0 = time.time()
            _, body = srv.json("POST", "/jobs", {"text": "a person walks forward", "options": {"seconds": 2}})
            while srv.json("GET", f"/jobs/{body['id']}")[1]["stage"] != "generating":
                time.sleep(0.02)
            os.kill(old, signal.SIGSTOP)
            t_stop = time.time()
            degraded_at = replaced_at = None
            while replaced_at is None and time.time() - t0 < 4 * job_timeout:
                _, h = srv.json("GET", "/health")
                if h["status"] == "degraded" and degraded_at is None:
                    degraded_at = time.time()
                pids = [w["pid"] for w in h["workers"]["list"]]
                if pids and old not in pids and h["workers"]["ready"] >= 1:
                    replaced_at = time.time()
                time.sleep(0.05)
            job = srv.wait(body["id"], timeout=4 * job_timeout)
            t_done = time.time()
        finally:
            try:
                os.kill(old, signal.SIGKILL)
            except OSError:
                pass
            srv.close()
    total = t_done - t0
    return {"job_timeout_s": job_timeout, "worker_stall_timeout_s": stall_timeout, "job_status": job["status"],
            "attempts": job["attempts"], "stopped_after_s": round(t_stop - t0, 2),
            "degraded_after_stop_s": round(degraded_at - t_stop, 2) if degraded_at else None,
            "replaced_after_stop_s": round(replaced_at - t_stop, 2) if replaced_at else None,
            "job_done_after_submit_s": round(total, 2), "limit_s": 2 * job_timeout,
            "met": job["status"] == "done" and total <= 2 * job_timeout}


def bench_preview_memory(n_jobs: int = 8, seconds: float = 4.0) -> dict:
    """A worker's resident memory over ``n_jobs`` text jobs with a preview, one at a time, never
    recycled (``--worker-max-rss-mb 0``): whether it plateaus (the renderer's context, once) or
    grows per job (what ``--worker-max-rss-mb`` bounds)."""
    with tempfile.TemporaryDirectory(prefix="anyact-bench-") as tmp:
        srv = _Server(tmp, 1, ("--worker-max-rss-mb", "0"))
        try:
            _, h = srv.json("GET", "/health")
            pid = h["workers"]["list"][0]["pid"]
            after_warm = proc_mem_mb(pid)[0]
            rows = []
            for i in range(n_jobs):
                _, body = srv.json("POST", "/jobs", {"text": PROMPTS[i % len(PROMPTS)],
                                                     "options": {"seed": i, "seconds": seconds, "preview": "mp4"}})
                job = srv.wait(body["id"], timeout=300)
                backend = ((job.get("result") or {}).get("preview") or {}).get("backend")
                rows.append({"job": i, "status": job["status"], "backend": backend,
                             "rss_mb": round(proc_mem_mb(pid)[0], 1)})
            peak = proc_mem_mb(pid)[1]
        finally:
            srv.close()
    rss = [r["rss_mb"] for r in rows]
    return {"jobs": rows, "rss_after_warm_mb": round(after_warm, 1), "rss_after_first_mb": rss[0],
            "rss_after_last_mb": rss[-1], "growth_per_job_after_first_mb": round((rss[-1] - rss[0]) / max(1, len(rss) - 1), 2),
            "peak_mb": round(peak, 1)}


def _wait_ready(proc: subprocess.Popen, data: Path, workers: int, timeout: float = 120.0) -> int:
    deadline = time.time() + timeout
    port = None
    while time.time() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"bench: the server exited with code {proc.returncode}")
        if port is None:
            try:
                info = json.loads((data / "server.json").read_text())
                if info.get("pid") == proc.pid:
                    port = int(info["port"])
            except (OSError, ValueError):
                pass
        if port is not None:
            try:
                _, body = _request(port, "GET", "/health")
                if json.loads(body)["workers"]["ready"] >= workers:
                    return port
            except (OSError, ValueError):
                pass
        time.sleep(0.1)
    raise RuntimeError("bench: the server did not become ready in time")


def _mixed_rows(tmp: Path, n: int) -> list[dict]:
    """``n`` mixed jobs: every third a cue job (a projected procedural figure, 2-3 s), the rest
    text jobs of 2-4 s."""
    import numpy as np

    from ..geometry.projection import project_cue
    from ..testing.synthetic import procedural_figure
    rows = []
    for i in range(n):
        if i % 3 == 2:
            cue = tmp / f"cue{i}.npz"
            frames = 40 + 10 * (i % 3)
            project_cue(procedural_figure(frames, 20.0), 20.0, np.random.default_rng(i)).save(cue)
            rows.append({"output": f"out/{i}.bvh", "cue": str(cue), "text": PROMPTS[i % len(PROMPTS)],
                         "options": {"seed": i}})
        else:
            rows.append({"output": f"out/{i}.bvh", "text": PROMPTS[i % len(PROMPTS)],
                         "options": {"seed": i, "seconds": 2.0 + (i % 3)}})
    return rows


def _multipart(fields: list[tuple]) -> tuple[bytes, str]:
    import uuid
    b = "----anyact" + uuid.uuid4().hex
    out = bytearray()
    for f in fields:
        out += f"--{b}\r\n".encode()
        if len(f) > 2:
            out += f'Content-Disposition: form-data; name="{f[0]}"; filename="{f[2]}"\r\n'.encode()
            out += b"Content-Type: application/octet-stream\r\n"
        else:
            out += f'Content-Disposition: form-data; name="{f[0]}"\r\n'.encode()
        out += b"\r\n" + (f[1] if isinstance(f[1], bytes) else f[1].encode()) + b"\r\n"
    out += f"--{b}--\r\n".encode()
    return bytes(out), f"multipart/form-data; boundary={b}"


def bench_batch(n_jobs: int = 20, workers: int | None = None) -> dict:
    """Issue 13 §3: the same ``n_jobs`` mixed jobs through a plain loop (generate() back to back
    in one process), ``anyact batch`` on the process pool, ``anyact batch --ray`` (a local Ray,
    one actor per worker) and the server, in one run; ratios to the plain loop, Ray against
    the pool, peak RSS per worker. Every path's BVHs are checked byte-identical to the loop's."""
    from .. import batch as B
    from . import default_workers
    workers = workers or default_workers()
    out: dict = {"n_jobs": n_jobs, "workers": workers, "cpu_count": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="anyact-bench-batch-") as tmp:
        tmp = Path(tmp)
        rows = _mixed_rows(tmp, n_jobs)
        from ..generation.generator import generate
        B.warm()
        (tmp / "loop").mkdir()
        t0 = time.perf_counter()
        for i, r in enumerate(rows):
            m = generate(text=r["text"], cue=r.get("cue"), **r["options"])
            m.save_bvh(tmp / "loop" / f"{i}.bvh")
        out["loop_s"] = round(time.perf_counter() - t0, 3)
        want = {i: (tmp / "loop" / f"{i}.bvh").read_bytes() for i in range(n_jobs)}

        def run(kind: str, **kw) -> dict:
            d = tmp / kind
            d.mkdir()
            man = d / "m.jsonl"
            man.write_text("".join(json.dumps(r) + "\n" for r in rows))
            res = B.run_batch(man, workers=workers, **kw)
            if res["done"] != n_jobs:
                raise RuntimeError(f"bench: batch {kind}: {res}")
            for i in range(n_jobs):
                if (d / "out" / f"{i}.bvh").read_bytes() != want[i]:
                    raise RuntimeError(f"bench: batch {kind}: row {i} differs from the plain loop")
            return res

        pool = run("pool")
        out["pool_s"] = pool["wall_s"]
        out["pool_peak_rss_mb_per_worker"] = pool["peak_rss_mb_per_worker"]
        try:
            import ray  # noqa: F401
        except ImportError:
            out["ray_s"] = None
        else:
            os.environ.setdefault("RAY_worker_niceness", "0")  # as `anyact batch --ray` starts a local Ray
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
            try:
                t0 = time.perf_counter()
                res = run("ray", use_ray=True)
                out["ray_s"] = res["wall_s"]
                out["ray_s_with_actor_start"] = round(time.perf_counter() - t0, 3)
                out["ray_peak_rss_mb_per_worker"] = res["peak_rss_mb_per_worker"]
                out["ray_worker_niceness"] = res.get("ray_worker_niceness")
            finally:
                ray.shutdown()
        srv = _Server(str(tmp), workers, ("--queue", str(max(32, n_jobs))))
        try:
            t0 = time.perf_counter()
            ids = []
            for r in rows:
                fields = [("text", r["text"]), ("options", json.dumps(r["options"]))]
                if r.get("cue"):
                    fields.append(("cue", Path(r["cue"]).read_bytes(), "cue.npz"))
                body, ctype = _multipart(fields)
                status, data = _request(srv.port, "POST", "/jobs", body, {"Content-Type": ctype})
                if status != 202:
                    raise RuntimeError(f"bench: POST /jobs answered {status}: {data[:300]!r}")
                ids.append(json.loads(data)["id"])
            for i, jid in enumerate(ids):
                job = srv.wait(jid)
                if job["status"] != "done":
                    raise RuntimeError(f"bench: server job {i} {job['status']}: {job.get('message')}")
            out["server_s"] = round(time.perf_counter() - t0, 3)
            for i, jid in enumerate(ids):
                if _request(srv.port, "GET", f"/jobs/{jid}/result.bvh")[1] != want[i]:
                    raise RuntimeError(f"bench: server job {i} differs from the plain loop")
            _, h = srv.json("GET", "/health")
            out["server_peak_rss_mb_per_worker"] = sorted(round(proc_mem_mb(w["pid"])[1], 1)
                                                          for w in h["workers"]["list"])
        finally:
            srv.close()
    loop = out["loop_s"]
    out["ratios_to_loop"] = {k: round(out[f"{k}_s"] / loop, 3) for k in ("pool", "ray", "server")
                             if out.get(f"{k}_s")}
    if out.get("ray_s"):
        out["ray_over_pool"] = round(out["ray_s"] / out["pool_s"], 3)
        out["ray_within_15pct_of_pool"] = out["ray_over_pool"] <= 1.15
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m anyact_runtime.server.bench")
    ap.add_argument("--jobs", type=int, default=10)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=4.0, help="motion length of each job")
    ap.add_argument("--json", default=None, help="also write the result here")
    ap.add_argument("--hostile", action="store_true",
                    help="issue 13 targets instead: /health p95 under 200 slow sockets; a stopped worker's job "
                         "finishing within 2x the job timeout")
    ap.add_argument("--sockets", type=int, default=200, help="slow sockets for --hostile (default 200)")
    ap.add_argument("--job-timeout", type=float, default=30.0, help="job timeout for --hostile (default 30)")
    ap.add_argument("--batch", action="store_true",
                    help="issue 13 §3 instead: --jobs mixed jobs through a plain loop, anyact batch (pool, Ray) and "
                         "the server")
    ap.add_argument("--preview-memory", action="store_true",
                    help="a worker's resident memory over --jobs text jobs with a preview (one at a time, never recycled)")
    args = ap.parse_args(argv)
    if args.preview_memory:
        res = bench_preview_memory(args.jobs, args.seconds)
    elif args.batch:
        res = bench_batch(args.jobs, args.workers)
    elif args.hostile:
        res = {"slow_sockets": bench_slow_sockets(args.sockets, workers=args.workers),
               "stopped_worker": bench_stopped_worker(args.job_timeout), "cpu_count": os.cpu_count()}
    else:
        res = bench_server(args.jobs, args.workers, args.seconds)
    print(json.dumps(res, indent=1))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
