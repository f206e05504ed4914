"""The harness of the server tests: a real `anyact serve` process on loopback (ServerProcess, its
`server_factory` fixture), multipart bodies, the direct-generate twin of a job, cue files and the
job database. Shared by test_server.py, test_server_badinput.py, test_server_hardening.py,
test_server_asgi.py, test_browser.py and test_batch.py.

Every server starts as `python -m anyact_runtime.server --port 0` on a temporary data directory;
`ServerProcess.stop` (the fixture's teardown) kills its process group.
"""
from __future__ import annotations

import http.client
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
FINAL = ("done", "failed", "cancelled")
CUE_MODEL = ROOT / "models" / "condition" / "mask_transformer_cue.onnx"


def multipart(fields: list[tuple]) -> tuple[bytes, str]:
    """fields: (name, value bytes|str) or (name, value, filename[, content type])."""
    boundary = "----anyact" + uuid.uuid4().hex
    out = bytearray()
    for f in fields:
        name, value = f[0], f[1]
        value = value.encode() if isinstance(value, str) else value
        out += f"--{boundary}\r\n".encode()
        if len(f) > 2:
            fn = f[2].encode() if isinstance(f[2], str) else f[2]
            out += b'Content-Disposition: form-data; name="' + name.encode() + b'"; filename="' + fn + b'"\r\n'
            out += f"Content-Type: {f[3] if len(f) > 3 else 'application/octet-stream'}\r\n".encode()
        else:
            out += f'Content-Disposition: form-data; name="{name}"\r\n'.encode()
        out += b"\r\n" + value + b"\r\n"
    out += f"--{boundary}--\r\n".encode()
    return bytes(out), f"multipart/form-data; boundary={boundary}"


def pid_alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


class ServerProcess:
    """`python -m anyact_runtime.server` on a free loopback port (its own process group)."""

    def __init__(self, data: Path, workers: int = 1, args: tuple = (), env: dict | None = None):
        self.data, self.workers, self.args = Path(data), workers, tuple(args)
        self.env = {**os.environ, "OMP_NUM_THREADS": "1", **(env or {})}
        self.proc: subprocess.Popen | None = None
        self.port: int | None = None
        self.log_path = self.data.parent / f"{self.data.name}-server.log"
        self.known_pids: set[int] = set()

    def start(self, timeout: float = 90.0) -> ServerProcess:
        self.data.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "anyact_runtime.server", "--port", "0", "--data", str(self.data),
               "--workers", str(self.workers), *self.args]
        self._log = open(self.log_path, "a")
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, env=self.env, cwd=str(ROOT),
                                     start_new_session=True)
        self.known_pids.add(self.proc.pid)
        deadline = time.time() + timeout
        self.port = None
        while time.time() < deadline:
            assert self.proc.poll() is None, f"server exited ({self.proc.returncode}):\n{self.log()}"
            if self.port is None:
                try:
                    info = json.loads((self.data / "server.json").read_text())
                    if info.get("pid") == self.proc.pid:
                        self.port = int(info["port"])
                except (OSError, ValueError):
                    pass
            if self.port is not None:
                try:
                    h = self.health()
                    if h["workers"]["ready"] >= self.workers:
                        return self
                except (OSError, ValueError, KeyError):
                    pass
            time.sleep(0.1)
        raise AssertionError(f"server not ready after {timeout} s:\n{self.log()}")

    def log(self) -> str:
        try:
            return self.log_path.read_text()[-4000:]
        except OSError:
            return ""

    def request(self, method: str, path: str, body: bytes | None = None, headers: dict | None = None,
                timeout: float = 60.0) -> tuple[int, dict, bytes]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)
        try:
            conn.request(method, path, body=body, headers=headers or {})
            r = conn.getresponse()
            return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
        finally:
            conn.close()

    def json(self, method: str, path: str, body: bytes | None = None, headers: dict | None = None):
        status, hdrs, data = self.request(method, path, body, headers)
        return status, json.loads(data), hdrs

    def health(self) -> dict:
        status, body, _ = self.json("GET", "/health")
        assert status == 200
        for w in body["workers"]["list"]:
            self.known_pids.add(int(w["pid"]))
        return body

    def submit(self, fields: list[tuple] | None = None, json_body: dict | None = None) -> tuple[int, dict, dict]:
        if json_body is not None:
            return self.json("POST", "/jobs", json.dumps(json_body).encode(), {"Content-Type": "application/json"})
        body, ctype = multipart(fields)
        return self.json("POST", "/jobs", body, {"Content-Type": ctype})

    def wait_job(self, job_id: str, timeout: float = 60.0, states=FINAL) -> dict:
        deadline = time.time() + timeout
        while time.time() < deadline:
            status, job, _ = self.json("GET", f"/jobs/{job_id}")
            assert status == 200, job
            if job["status"] in states:
                return job
            time.sleep(0.1)
        raise AssertionError(f"job {job_id} not in {states} after {timeout} s: {job}\n{self.log()}")

    def worker_pids(self) -> list[int]:
        return [int(w["pid"]) for w in self.health()["workers"]["list"]]

    def kill9(self) -> None:
        """kill -9 the server process only (its workers must die with it)."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                pass
        for pid in list(self.known_pids):  # our server and the workers it reported, by pid
            if pid_alive(pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
        if self.proc is not None:
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                pass
        if getattr(self, "_log", None):
            self._log.close()


@pytest.fixture
def server_factory(tmp_path):
    made: list[ServerProcess] = []

    def make(name="data", **kw) -> ServerProcess:
        s = ServerProcess(tmp_path / name, **kw)
        made.append(s)
        return s
    yield make
    for s in made:
        s.stop()


def direct_bvh(tmp_path: Path, name: str, **kw) -> bytes:
    """The same job through generate() in this process."""
    from anyact_runtime.generation.generator import generate
    m = generate(**kw)
    p = tmp_path / f"direct-{name}.bvh"
    m.save_bvh(p)
    return p.read_bytes()


def bvh_frames(data: bytes, tmp_path: Path) -> int:
    from anyact_runtime.motion.motion import Motion
    p = tmp_path / f"check-{uuid.uuid4().hex}.bvh"
    p.write_bytes(data)
    return Motion.load_bvh(p).num_frames


def make_cue_file(path: Path, frames: int = 48, fps: float = 20.0, seed: int = 0) -> Path:
    from anyact_runtime.geometry.projection import project_cue
    from anyact_runtime.testing.synthetic import procedural_figure
    cue = project_cue(procedural_figure(frames, fps), fps, np.random.default_rng(seed))
    cue.save(path)
    return path


def db_rows(data: Path, sql: str, args=()) -> list:
    db = sqlite3.connect(str(data / "jobs.db"), timeout=30)
    try:
        return db.execute(sql, args).fetchall()
    finally:
        db.close()
