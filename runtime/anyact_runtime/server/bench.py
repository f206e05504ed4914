"""Throughput of the server against the runtime called directly.

:func:`bench_server` starts a real ``anyact serve`` (its default worker count, a temporary data
directory, a free loopback port), submits ``n_jobs`` text jobs at once, waits for all of them,
then runs the same jobs back to back through :func:`~anyact_runtime.generator.generate` in this
process (after one warm-up call, as the workers warm up at start) and compares.

``python -m anyact_runtime.server.bench [--jobs N] [--workers W] [--json out.json]``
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
                _, body = _request(port, "GET", f"/jobs?limit=200")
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

        from ..generator import generate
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m anyact_runtime.server.bench")
    ap.add_argument("--jobs", type=int, default=10)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=4.0, help="motion length of each job")
    ap.add_argument("--json", default=None, help="also write the result here")
    args = ap.parse_args(argv)
    res = bench_server(args.jobs, args.workers, args.seconds)
    print(json.dumps(res, indent=1))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
