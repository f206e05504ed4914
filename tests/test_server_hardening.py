"""`anyact serve` against hostile clients and hung workers (issue 13 §1).

Each case here failed on the server before the hardening: slow sockets locked every client out
(503), a stopped worker stalled the queue forever, the job timeout stopped applying after a
re-queue, nothing was ever deleted, Retry-After ignored the measured drain, the 408 message
said "after 0 bytes". The timing targets (``/health`` p95 under 200 slow sockets, a stopped
worker's job within 2x the job timeout) are measured by ``python -m anyact_runtime.server.bench
--hostile``, not asserted here: these tests wait generously and check behaviour.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time

import pytest

from anyact_runtime.server.bench import drip, open_slow_sockets
from tests.server_harness import ServerProcess, db_rows, pid_alive, server_factory  # noqa: F401

HEAD_S, REQUEST_S, PER_CLIENT = 2, 3, 16


@pytest.fixture(scope="module")
def guarded(tmp_path_factory):
    """One server with short request deadlines and a small per-client cap."""
    s = ServerProcess(tmp_path_factory.mktemp("guarded") / "data", workers=1,
                      args=("--header-timeout", str(HEAD_S), "--request-timeout", str(REQUEST_S),
                            "--max-client-connections", str(PER_CLIENT),
                            "--allow-origin", "https://tools.example"))
    s.start()
    yield s
    s.stop()


def read_all(sock: socket.socket, timeout: float = 30.0) -> bytes:
    """Everything the server sends until it closes (or goes quiet for ``timeout``)."""
    sock.settimeout(timeout)
    buf = b""
    while True:
        try:
            part = sock.recv(65536)
        except (TimeoutError, ConnectionResetError):
            break
        if not part:
            break
        buf += part
    return buf


def _answer(buf: bytes) -> tuple[int, dict]:
    head, _, body = buf.partition(b"\r\n\r\n")
    return int(head.split(b" ", 2)[1]), (json.loads(body) if body.strip() else {})


def test_200_slow_sockets_do_not_lock_out_health_or_new_jobs(guarded):
    srv = guarded
    slow = open_slow_sockets(srv.port, 100, distinct=False) + open_slow_sockets(srv.port, 100, distinct=True)
    stop = threading.Event()
    t = threading.Thread(target=drip, args=(slow, stop), daemon=True)  # a byte a second on each
    t.start()
    try:
        lat = []
        for _ in range(20):
            t0 = time.perf_counter()
            status, body, _ = srv.json("GET", "/health")
            lat.append(time.perf_counter() - t0)
            assert status == 200 and body["status"] == "ok", body
        conns = srv.health()["connections"]
        assert conns["evicted"] >= 100 - PER_CLIENT, conns  # 127.0.0.1 kept at most its cap
        status, body, _ = srv.submit(json_body={"text": "a person walks", "options": {"seconds": 1.2, "seed": 1}})
        assert status == 202, body
        assert srv.wait_job(body["id"], timeout=90)["status"] == "done"
        lat.sort()
        print(f"\n[slow sockets] /health under 200 slow sockets: median {1000 * lat[len(lat) // 2]:.1f} ms, "
              f"max {1000 * lat[-1]:.1f} ms")
        # the whole-request deadline closes every slow socket, dripping or not
        deadline = time.time() + 60
        open_ = list(slow)
        while open_ and time.time() < deadline:
            still = []
            for s in open_:
                s.settimeout(0.01)
                try:
                    if s.recv(65536):
                        still.append(s)  # answered (408), the close follows
                except TimeoutError:
                    still.append(s)
                except OSError:
                    pass
            open_ = still
            time.sleep(0.2)
        assert not open_, f"{len(open_)} slow sockets still open"
        conns = srv.health()["connections"]
        assert conns["timed_out"] >= 1 and conns["head"] <= 2, conns
    finally:
        stop.set()
        t.join(5)
        for s in slow:
            s.close()


def test_request_deadlines_answer_408_with_the_bytes_received(guarded):
    srv = guarded
    # a body that stops arriving: 408 naming how much did arrive
    head = (b"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: multipart/form-data; boundary=xx\r\n"
            b"Content-Length: 100000\r\n\r\n")
    body = b'--xx\r\nContent-Disposition: form-data; name="video"; filename="a.mp4"\r\n\r\n' + b"\0" * 30000
    s = socket.create_connection(("127.0.0.1", srv.port))
    try:
        s.sendall(head + body)
        status, obj = _answer(read_all(s))
    finally:
        s.close()
    assert status == 408, obj
    assert f"{len(body)} bytes of the 100000" in obj["error"] and "--request-timeout" in obj["error"], obj
    # a head that never completes, one byte at a time
    s = socket.create_connection(("127.0.0.1", srv.port))
    try:
        s.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        for _ in range(HEAD_S * 4):
            time.sleep(0.5)
            try:
                s.send(b"X")
            except OSError:
                break
        status, obj = _answer(read_all(s))
    finally:
        s.close()
    assert status == 408 and "--header-timeout" in obj["error"], obj
    assert srv.health()["status"] == "ok"


def test_origin_and_host_checks(guarded):
    srv = guarded
    job = json.dumps({"text": "a person walks", "options": {"seconds": 1.2}}).encode()
    ctype = {"Content-Type": "application/json"}
    total = srv.json("GET", "/jobs")[1]["total"]
    status, body, _ = srv.json("POST", "/jobs", job, {**ctype, "Origin": "http://evil.example"})
    assert status == 403 and "Origin" in body["error"] and body["field"] == "Origin", body
    assert srv.json("GET", "/jobs")[1]["total"] == total  # nothing was queued
    for own in (f"http://127.0.0.1:{srv.port}", "https://tools.example"):
        status, body, _ = srv.json("POST", "/jobs", job, {**ctype, "Origin": own,
                                                          "Host": f"127.0.0.1:{srv.port}"})
        assert status == 202, (own, body)
    status, body, _ = srv.json("DELETE", "/jobs/" + "a" * 32, headers={"Origin": "null"})
    assert status == 403, body
    # a DNS-rebinding page's Host is refused on reads too; loopback names are served
    status, body, _ = srv.json("GET", "/jobs", headers={"Host": f"evil.example:{srv.port}"})
    assert status == 421 and "evil.example" in body["error"], body
    for name in (f"localhost:{srv.port}", f"127.0.0.1:{srv.port}", f"[::1]:{srv.port}"):
        assert srv.json("GET", "/health", headers={"Host": name})[0] == 200, name


def test_stopped_worker_is_killed_replaced_and_its_job_finishes(server_factory):
    srv = server_factory(workers=1, args=("--worker-stall-timeout", "4", "--job-timeout", "60"),
                         env={"ANYACT_SERVER_DEBUG_DELAY": "3"}).start()
    (old,) = srv.worker_pids()
    status, body, _ = srv.submit(json_body={"text": "a person walks", "options": {"seconds": 1.2, "seed": 2}})
    assert status == 202, body
    deadline = time.time() + 60
    while time.time() < deadline:
        if db_rows(srv.data, "SELECT stage FROM jobs WHERE id=?", (body["id"],))[0][0] == "generating":
            break
        time.sleep(0.05)
    os.kill(old, signal.SIGSTOP)
    try:
        seen = set()
        deadline = time.time() + 120
        while time.time() < deadline:
            h = srv.health()
            seen.add(h["status"])
            pids = [w["pid"] for w in h["workers"]["list"]]
            if h["status"] == "ok" and pids and old not in pids and h["workers"]["ready"] == 1:
                break
            time.sleep(0.1)
        assert "degraded" in seen, seen
        assert h["status"] == "ok" and old not in pids and h["workers"]["stall_kills"] >= 1, h
        assert not pid_alive(old)
        job = srv.wait_job(body["id"], timeout=90)
        assert job["status"] == "done" and job["attempts"] >= 2, job
        assert db_rows(srv.data, "SELECT COUNT(*) FROM completions WHERE job=?", (body["id"],))[0][0] == 1
    finally:
        if pid_alive(old):
            os.kill(old, signal.SIGKILL)


def test_job_deadline_holds_across_attempts(server_factory):
    """Each attempt may run 30 s, but the job must finish within 6 s of its first start: a job
    whose first worker died after 2 s of a 5 s run fails on its re-run instead of finishing."""
    srv = server_factory(workers=1, args=("--job-timeout", "30", "--job-deadline", "6"),
                         env={"ANYACT_SERVER_DEBUG_DELAY": "5"}).start()
    status, body, _ = srv.submit(json_body={"text": "a person walks", "options": {"seconds": 1.2}})
    assert status == 202, body
    deadline = time.time() + 60
    while time.time() < deadline:
        rows = db_rows(srv.data, "SELECT stage, worker FROM jobs WHERE id=?", (body["id"],))
        if rows[0][0] == "generating":
            break
        time.sleep(0.05)
    time.sleep(2.0)
    os.kill(int(rows[0][1].split("-")[1]), signal.SIGKILL)
    job = srv.wait_job(body["id"], timeout=120)
    assert job["status"] == "failed" and "--job-deadline" in job["message"], job
    assert job["attempts"] in (1, 2), job
    assert db_rows(srv.data, "SELECT COUNT(*) FROM completions")[0][0] == 0
    h = srv.health()
    assert h["limits"]["job_deadline_s"] == 6


def test_retention_by_size_and_age_and_delete_of_finished_jobs(server_factory):
    # one 1.2 s BVH is ~19 KB: 0.03 MB keeps one finished job; 0.0003 days = 26 s
    srv = server_factory(workers=1, args=("--keep-mb", "0.03", "--keep-days", "0.0003"),
                         env={"ANYACT_SERVER_JANITOR_S": "0.5"}).start()
    ids = []
    for seed in (1, 2):
        status, body, _ = srv.submit(json_body={"text": "a person walks", "options": {"seconds": 1.2, "seed": seed}})
        assert status == 202, body
        ids.append(body["id"])
        assert srv.wait_job(body["id"], timeout=90)["status"] == "done"
    deadline = time.time() + 30
    while time.time() < deadline and srv.request("GET", f"/jobs/{ids[0]}")[0] != 404:
        time.sleep(0.2)
    assert srv.request("GET", f"/jobs/{ids[0]}")[0] == 404  # the oldest went for the size limit
    assert not (srv.data / "jobs" / ids[0]).exists()
    assert srv.request("GET", f"/jobs/{ids[1]}/result.bvh")[0] == 200  # the newest is kept
    deadline = time.time() + 90
    while time.time() < deadline and srv.request("GET", f"/jobs/{ids[1]}")[0] != 404:
        time.sleep(0.5)
    assert srv.request("GET", f"/jobs/{ids[1]}")[0] == 404 and not (srv.data / "jobs" / ids[1]).exists()
    assert srv.health()["retention"]["deleted"] >= 2
    # DELETE: a finished job is deleted (row and files); unknown afterwards
    status, body, _ = srv.submit(json_body={"text": "a person walks", "options": {"seconds": 1.2, "seed": 3}})
    jid = body["id"]
    assert srv.wait_job(jid, timeout=90)["status"] == "done"
    status, body, _ = srv.json("DELETE", f"/jobs/{jid}")
    assert status == 200 and body == {"id": jid, "status": "deleted", "was": "done"}, body
    assert srv.request("GET", f"/jobs/{jid}")[0] == 404 and not (srv.data / "jobs" / jid).exists()
    assert srv.json("DELETE", f"/jobs/{jid}")[0] == 404
    # the completion log keeps its one row per job
    assert db_rows(srv.data, "SELECT COUNT(*) FROM completions")[0][0] == 3


def test_retry_after_comes_from_the_measured_drain(tmp_path):
    """Queue full (32), 2 workers, recent jobs ran 4 s each, the running ones have run 1.5 s and
    0.5 s: a slot frees in ~2.5 s (the old formula said 32 x 4 / 2 = 64 s)."""
    from anyact_runtime.server.app import retry_after_seconds
    from anyact_runtime.server.jobs import JobStore
    store = JobStore.create(tmp_path / "jobs.db")
    now = 1_000_000.0
    rows = []
    for i in range(20):
        rows.append((f"d{i}", "done", now - 200 + 2 * i, now - 196 + 2 * i))
    rows += [("r0", "running", now - 1.5, None), ("r1", "running", now - 0.5, None)]
    rows += [(f"q{i}", "queued", None, None) for i in range(34)]
    for jid, status, started, finished in rows:
        store.db.execute("INSERT INTO jobs (id, status, spec, created, started, finished) VALUES (?, ?, '{}', ?, ?, ?)",
                         (jid, status, now - 300, started, finished))
    assert retry_after_seconds(store, workers=2, queue_limit=34, now=now) == 3
    # two more queued than the limit: two more slots, each a run time shared by the workers
    assert retry_after_seconds(store, workers=2, queue_limit=32, now=now) == 7
    store.close()


def test_page_css_lets_hidden_win():
    from pathlib import Path
    css = (Path(__file__).resolve().parents[1] / "runtime/anyact_runtime/server/static/style.css").read_text()
    assert "[hidden] { display: none !important; }" in css


def test_bearer_token_auth_and_required_beyond_loopback(server_factory, tmp_path):
    import subprocess
    import sys

    from tests.server_harness import ROOT
    # binding beyond loopback without a token: refused at start, exit 2
    bad = subprocess.run([sys.executable, "-m", "anyact_runtime.server", "--host", "0.0.0.0", "--port", "0",
                          "--data", str(tmp_path / "x")], capture_output=True, text=True, timeout=60, cwd=str(ROOT),
                         env={k: v for k, v in os.environ.items() if k != "ANYACT_SERVER_TOKEN"})
    assert bad.returncode == 2 and "needs a bearer token" in bad.stderr, bad.stderr
    token = "s3cret-token-" + "x" * 10
    (tmp_path / "token").write_text(token + "\n")
    srv = server_factory(workers=1, args=("--host", "0.0.0.0", "--token-file", str(tmp_path / "token"))).start()
    assert srv.request("GET", "/")[0] == 200 and srv.request("GET", "/static/app.js")[0] == 200  # the page loads
    status, body, hdrs = srv.json("GET", "/jobs")
    assert status == 401 and "Bearer" in body["error"] and hdrs["www-authenticate"].startswith("Bearer"), body
    assert srv.json("GET", "/jobs", headers={"Authorization": "Bearer wrong-token-xxxxxxxx"})[0] == 401
    auth = {"Authorization": f"Bearer {token}"}
    status, body, _ = srv.json("POST", "/jobs", json.dumps({"text": "a person walks", "options": {"seconds": 1.2}})
                               .encode(), {"Content-Type": "application/json"})
    assert status == 401, body
    status, body, _ = srv.json("POST", "/jobs", json.dumps({"text": "a person walks", "options": {"seconds": 1.2}})
                               .encode(), {"Content-Type": "application/json", **auth})
    assert status == 202, body
    jid = body["id"]
    deadline = time.time() + 90
    while srv.json("GET", f"/jobs/{jid}", headers=auth)[1]["status"] not in ("done", "failed") and time.time() < deadline:
        time.sleep(0.1)
    # the page logs in once with /?token=...: an HttpOnly SameSite cookie, then links work
    status, hdrs, _ = srv.request("GET", f"/?token={token}")
    assert status == 303 and hdrs["location"] == "/" and "HttpOnly" in hdrs["set-cookie"], hdrs
    cookie = hdrs["set-cookie"].split(";")[0]
    status, _, data = srv.request("GET", f"/jobs/{jid}/result.bvh", headers={"Cookie": cookie})
    assert status == 200 and data.startswith(b"HIERARCHY")
    assert srv.request("GET", "/?token=wrong-token-xxxxxxxxx")[0] == 401
    # the token never goes to disk: server.json records only that one is required
    info = json.loads((srv.data / "server.json").read_text())
    assert info["token"] is True and token not in (srv.data / "server.json").read_text()
