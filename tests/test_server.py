"""`anyact serve` (runtime/anyact_runtime/server/): a real server process on loopback.

Every test starts its own server (`python -m anyact_runtime.server --port 0`) on a temporary
data directory and kills its process group on teardown. The harness (ServerProcess, multipart,
wait_job, the server_factory fixture) is tests/server_harness.py.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from anyact_runtime.server.bench import proc_mem_mb
from tests.server_harness import (
    CUE_MODEL,
    ROOT,
    bvh_frames,
    db_rows,
    direct_bvh,
    make_cue_file,
    pid_alive,
    server_factory,  # noqa: F401  (the fixture)
)

# ----------------------------------------------------------------------------------------------
# tests
# ----------------------------------------------------------------------------------------------

TEXT_CONFIGS = [("a person walks forward", 2.0, 0), ("a person jumps in place", 1.6, 7),
                ("a person waves with the right hand", 2.4, 3), ("a person runs in a circle", 1.2, 11)]


def test_twenty_concurrent_text_jobs_identical_to_generate_and_bounded_rss(server_factory, tmp_path):
    t_start = time.time()
    srv = server_factory(workers=2).start()
    pids = [srv.proc.pid] + srv.worker_pids()
    peak_rss = {p: 0.0 for p in pids}
    sampling = threading.Event()

    def sample():
        while not sampling.is_set():
            for p in pids:
                peak_rss[p] = max(peak_rss[p], proc_mem_mb(p)[0])
            sampling.wait(0.1)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    jobs = [TEXT_CONFIGS[i % len(TEXT_CONFIGS)] for i in range(20)]
    ids: list = [None] * 20
    answers: list = [None] * 20

    def submit(i):
        text, seconds, seed = jobs[i]
        answers[i] = srv.submit([("text", text), ("options", json.dumps({"seed": seed, "seconds": seconds}))])

    threads = [threading.Thread(target=submit, args=(i,)) for i in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    for i, (status, body, hdrs) in enumerate(answers):
        assert status == 202, body
        assert body["status"] == "queued" and hdrs["location"] == f"/jobs/{body['id']}"
        ids[i] = body["id"]
    done = [srv.wait_job(j, timeout=90) for j in ids]
    sampling.set()
    sampler.join(2)
    assert [d["status"] for d in done] == ["done"] * 20, [d.get("message") for d in done]

    expected = {c: direct_bvh(tmp_path, str(k), text=c[0], seconds=c[1], seed=c[2])
                for k, c in enumerate(TEXT_CONFIGS)}
    for i, job in enumerate(done):
        status, hdrs, data = srv.request("GET", f"/jobs/{ids[i]}/result.bvh")
        assert status == 200 and hdrs["content-type"] == "application/octet-stream"
        assert data == expected[jobs[i]], f"job {i} differs from a direct generate() call"
        frames = bvh_frames(data, tmp_path)
        assert frames == round(jobs[i][1] * 20) == job["result"]["frames"]
        assert job["timings"]["generating_s"] > 0 and job["attempts"] == 1
    # exactly one completion per job, recorded in the database
    rows = db_rows(srv.data, "SELECT job, COUNT(*) FROM completions GROUP BY job")
    assert sorted(r[0] for r in rows) == sorted(ids) and all(r[1] == 1 for r in rows)

    hwm = {p: proc_mem_mb(p)[1] for p in pids}
    total = sum(hwm.values())
    print(f"\n[server RSS] 20 jobs, 2 workers: peak VmHWM server {hwm[pids[0]]:.0f} MB, workers "
          f"{', '.join(f'{hwm[p]:.0f}' for p in pids[1:])} MB, total {total:.0f} MB "
          f"(sampled VmRSS peak total {sum(peak_rss.values()):.0f} MB); wall {time.time() - t_start:.1f} s")
    assert hwm[pids[0]] < 400, hwm
    assert all(hwm[p] < 1500 for p in pids[1:]), hwm
    assert total < 3000, hwm
    assert srv.health()["status"] == "ok"


def skip_without_cue_model(job: dict) -> None:
    """Outside CI, before the cue adapter is exported, a cue job must fail with a clear message."""
    if job["status"] == "failed" and not CUE_MODEL.is_file() and not os.environ.get("CI"):
        assert "mask_transformer_cue.onnx" in job["message"], job
        pytest.skip("cue jobs fail clearly until the cue adapter is exported: " + job["message"][:100])


def test_cue_jobs_identical_to_generate(server_factory, tmp_path):
    srv = server_factory(workers=1).start()
    cues = [make_cue_file(tmp_path / f"cue{i}.npz", frames=40 + 8 * i, seed=i) for i in range(2)]
    ids = []
    # the second job also sets the cue-fit refinement, best-of-K and the clean-up filter (the first gets their defaults)
    extra = [{}, {"refine": 0.5, "candidates": 2, "cleanup": 0}]
    for i, c in enumerate(cues):
        status, body, _ = srv.submit([("cue", c.read_bytes(), c.name), ("text", "a person does jumping jacks"),
                                      ("options", json.dumps({"seed": 5 + i, "cond_scale": 4, "cue_scale": 2.5,
                                                              "jump_height": 1.3, "arm_spread": 10, **extra[i]}))])
        assert status == 202, body
        ids.append(body["id"])
    for i, jid in enumerate(ids):
        job = srv.wait_job(jid, timeout=60)
        skip_without_cue_model(job)
        assert job["status"] == "done", job
        status, _, data = srv.request("GET", f"/jobs/{jid}/result.bvh")
        assert status == 200
        want = direct_bvh(tmp_path, f"cue{i}", text="a person does jumping jacks", cue=str(cues[i]), seed=5 + i,
                          cond_scale=4, cue_scale=2.5, jump_height=1.3, arm_spread=10, **extra[i])
        assert data == want
        ref = job["result"]["refine"]  # on by default with a cue (strength 1), 0.5 when asked
        assert ref["strength"] == (1.0 if i == 0 else 0.5) and {"jd_min_before", "jd_min_after"} <= set(ref)
        assert ("candidates" in job["result"]) == (i == 1)
        assert ("cleanup" in job["result"]) == (i == 0)  # on by default, off with cleanup 0
        if i == 0:
            assert job["result"]["cleanup"]["jitter_after"] < job["result"]["cleanup"]["jitter_before"]
        assert bvh_frames(data, tmp_path) == job["result"]["frames"]
        status, _, cue_bytes = srv.request("GET", f"/jobs/{jid}/cue.npz")
        assert status == 200 and cue_bytes == cues[i].read_bytes()


def test_video_job_with_keypoints_identical_to_generate(server_factory, tmp_path):
    import cv2

    from anyact_runtime.cue.cue import Cue
    from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
    from anyact_runtime.testing.synthetic import procedural_figure, render_clip
    cv2.setNumThreads(1)
    clip = render_clip(procedural_figure(30, 20.0, sway_m=0.1), tmp_path / "fig.mp4", fps=20.0, size=(320, 180))
    kp = {"frame": 0, "points": {n: [float(x), float(y)] for n, (x, y), ok in
                                 zip(CUE_JOINT_NAMES, clip.joints[0], clip.visible[0]) if ok}}
    srv = server_factory(workers=1).start()
    status, body, _ = srv.submit([("video", clip.path.read_bytes(), clip.path.name), ("text", "jumping jacks"),
                                  ("keypoints", json.dumps(kp)), ("options", json.dumps({"seed": 4}))])
    assert status == 202, body
    job = srv.wait_job(body["id"], timeout=60)
    assert job["stage"] != "extracting" or job["status"] != "failed", job  # tracking itself must work
    skip_without_cue_model(job)
    assert job["status"] == "done", job
    assert job["result"]["extract"]["path"] == "track" and job["timings"]["extracting_s"] > 0
    status, _, cue_bytes = srv.request("GET", f"/jobs/{body['id']}/cue.npz")
    assert status == 200
    (tmp_path / "got.npz").write_bytes(cue_bytes)
    assert Cue.load(tmp_path / "got.npz").num_frames == 30
    data = srv.request("GET", f"/jobs/{body['id']}/result.bvh")[2]
    assert data == direct_bvh(tmp_path, "video", text="jumping jacks", video=str(clip.path), keypoints=kp, seed=4)


def test_api_listing_cancel_queue_limit_and_downloads(server_factory, tmp_path):
    srv = server_factory(workers=1, args=("--queue", "3"), env={"ANYACT_SERVER_DEBUG_DELAY": "1.5"}).start()
    status, hdrs, page = srv.request("GET", "/")
    assert status == 200 and hdrs["content-type"].startswith("text/html")
    for el in (b'id="video-file"', b'id="frame"', b'id="overlay"', b'id="legend"', b'id="text"',
               b'id="cond-scale"', b'id="cue-scale"', b'id="jump-height"', b'id="arm-spread"', b'id="submit"',
               b'id="status"', b'id="download-bvh"', b'id="preview-video"'):
        assert el in page
    for name in ("app.js", "style.css"):
        assert srv.request("GET", f"/static/{name}")[0] == 200
    status, hdrs, api = srv.request("GET", "/api")
    assert status == 200 and b"POST /jobs" in api and b"GET /jobs/{id}/result.bvh" in api

    # four jobs: one runs (1.5 s delay each), three wait; the queue holds 3 -> the fifth is 429
    ids = []
    for i in range(4):
        status, body, _ = srv.submit(json_body={"text": "a person walks forward",
                                                "options": {"seed": i, "seconds": 1.2}})
        assert status == 202, body
        ids.append(body["id"])
        if i == 0:
            srv.wait_job(ids[0], states=("running",), timeout=20)
    status, body, hdrs = srv.submit(json_body={"text": "one too many"})
    assert status == 429 and "queue is full" in body["error"] and int(hdrs["retry-after"]) >= 1

    # listing, paginated, newest first
    status, page1, _ = srv.json("GET", "/jobs?limit=3")
    assert status == 200 and page1["total"] == 4 and len(page1["jobs"]) == 3 and page1["next_offset"] == 3
    assert [j["id"] for j in page1["jobs"]] == ids[::-1][:3]
    status, page2, _ = srv.json("GET", "/jobs?limit=3&offset=3")
    assert [j["id"] for j in page2["jobs"]] == [ids[0]] and page2["next_offset"] is None
    assert srv.json("GET", "/jobs?status=running")[1]["total"] == 1

    # cancel: a queued job (DELETE), the running one (POST .../cancel); a result that is not ready
    assert srv.request("GET", f"/jobs/{ids[1]}/result.bvh")[0] == 409
    status, body, _ = srv.json("DELETE", f"/jobs/{ids[3]}")
    assert status == 200 and body["status"] == "cancelled"
    status, body, _ = srv.json("POST", f"/jobs/{ids[0]}/cancel")
    assert status == 200 and body["status"] == "cancelled"
    status, body, _ = srv.json("POST", f"/jobs/{ids[0]}/cancel")
    assert status == 409 and "already cancelled" in body["error"]
    done = srv.wait_job(ids[2], timeout=30)
    assert done["status"] == "done"
    assert srv.wait_job(ids[1])["status"] == "done"
    assert srv.json("GET", f"/jobs/{ids[0]}")[1]["status"] == "cancelled"  # the abandoned run did not finish it
    assert db_rows(srv.data, "SELECT COUNT(*) FROM completions WHERE job IN (?, ?)", (ids[0], ids[3]))[0][0] == 0
    assert srv.request("GET", f"/jobs/{ids[3]}/result.bvh")[0] == 409
    status, body, _ = srv.json("POST", f"/jobs/{ids[2]}/cancel")
    assert status == 409 and "already done" in body["error"]

    # downloads: full, HEAD, a byte range; absent files are 404 with a reason
    status, hdrs, data = srv.request("GET", f"/jobs/{ids[2]}/result.bvh")
    assert status == 200 and data.startswith(b"HIERARCHY") and bvh_frames(data, tmp_path) == 24
    status, hdrs, head = srv.request("HEAD", f"/jobs/{ids[2]}/result.bvh")
    assert status == 200 and head == b"" and int(hdrs["content-length"]) == len(data)
    status, hdrs, part = srv.request("GET", f"/jobs/{ids[2]}/result.bvh", headers={"Range": "bytes=0-8"})
    assert status == 206 and part == b"HIERARCHY" and hdrs["content-range"] == f"bytes 0-8/{len(data)}"
    status, body, _ = srv.json("GET", f"/jobs/{ids[2]}/cue.npz")
    assert status == 404 and "only video and cue jobs" in body["error"]
    status, body, _ = srv.json("GET", f"/jobs/{ids[2]}/preview.mp4")
    assert status == 404 and "preview" in body["error"]
    job = srv.json("GET", f"/jobs/{ids[2]}")[1]
    assert set(job["timings"]) >= {"queued_s", "generating_s", "writing_s", "run_s"}
    assert job["files"] == {"result.bvh": f"/jobs/{ids[2]}/result.bvh"} and job["result"]["frames"] == 24
    # DELETE of a finished job deletes it (a queued or running one is cancelled, above)
    status, body, _ = srv.json("DELETE", f"/jobs/{ids[2]}")
    assert status == 200 and body["status"] == "deleted", body
    assert srv.request("GET", f"/jobs/{ids[2]}")[0] == 404 and not (srv.data / "jobs" / ids[2]).exists()


def test_preview_option_renders_a_file_or_warns(server_factory, tmp_path):
    import importlib.util
    have_preview = importlib.util.find_spec("anyact_runtime.render.preview") is not None
    srv = server_factory(workers=1).start()
    ids = []
    for fmt in (True, "gif"):
        status, body, _ = srv.submit(json_body={"text": "a person jumps", "options": {"seconds": 1.2, "preview": fmt}})
        assert status == 202, body
        ids.append(body["id"])
    for jid, fmt in zip(ids, (True, "gif")):
        job = srv.wait_job(jid, timeout=90)
        assert job["status"] == "done", job
        previews = [f for f in job["files"] if f.startswith("preview.")]
        if not have_preview:
            assert not previews and any("preview unavailable" in w for w in job["warnings"]), job
            continue
        assert len(previews) == 1, job
        assert previews[0] == ("preview.gif" if fmt == "gif" else previews[0])
        assert previews[0] in ("preview.mp4", "preview.avi", "preview.gif")
        status, hdrs, data = srv.request("GET", job["files"][previews[0]])
        assert status == 200 and len(data) > 1000
        assert job["timings"]["preview_s"] > 0
        if previews[0] == "preview.gif":
            assert data[:6] in (b"GIF89a", b"GIF87a") and hdrs["content-type"] == "image/gif"


def test_job_timeout_kills_the_worker_and_the_server_keeps_serving(server_factory):
    """Robust under load: nothing here depends on how fast the machine is, only on order (the
    job runs 30 s in its generating stage, the timeout is 1 s; waits are generous)."""
    srv = server_factory(workers=1, args=("--job-timeout", "1"), env={"ANYACT_SERVER_DEBUG_DELAY": "30"}).start()
    before = srv.worker_pids()
    status, body, _ = srv.submit(json_body={"text": "a person walks", "options": {"seconds": 1.2}})
    assert status == 202, body
    job = srv.wait_job(body["id"], timeout=120)
    assert job["status"] == "failed" and job["message"].startswith("timeout"), job
    deadline = time.time() + 120
    h = srv.health()
    while time.time() < deadline:
        h = srv.health()
        pids = [int(w["pid"]) for w in h["workers"]["list"]]
        if h["workers"]["ready"] == 1 and pids and pids != before and not pid_alive(before[0]):
            break
        time.sleep(0.2)
    assert srv.worker_pids() != before and not pid_alive(before[0]), h  # killed and replaced
    assert h["workers"]["restarts"] >= 1 and h["status"] == "ok", h
    assert db_rows(srv.data, "SELECT COUNT(*) FROM completions")[0][0] == 0
    assert srv.json("GET", f"/jobs/{body['id']}")[1]["status"] == "failed"  # the killed run did not finish it


def test_worker_over_its_memory_limit_is_recycled_between_jobs(server_factory):
    """--worker-max-rss-mb: a worker above the limit after a job exits (RECYCLE_EXIT) and a fresh
    one takes its place; no job is lost, re-run or failed, and /health counts the recycles apart
    from deaths. A limit of 1 MB recycles after every job."""
    srv = server_factory(workers=1, args=("--worker-max-rss-mb", "1")).start()
    first = srv.worker_pids()
    ids = []
    for i in range(3):
        status, body, _ = srv.submit(json_body={"text": "a person walks", "options": {"seconds": 1.2, "seed": i}})
        assert status == 202, body
        ids.append(body["id"])
    for jid in ids:
        job = srv.wait_job(jid, timeout=240)
        assert job["status"] == "done", job
    deadline = time.time() + 120
    h = srv.health()
    while time.time() < deadline:
        h = srv.health()
        if h["workers"]["recycled"] >= 3 and h["workers"]["ready"] == 1:
            break
        time.sleep(0.2)
    assert h["workers"]["recycled"] >= 3 and h["workers"]["ready"] == 1 and h["status"] == "ok", h
    assert h["limits"]["worker_max_rss_mb"] == 1
    assert srv.worker_pids() != first and not pid_alive(first[0])
    assert db_rows(srv.data, "SELECT COUNT(*) FROM completions")[0][0] == 3  # each job completed once
    assert [r[0] for r in db_rows(srv.data, "SELECT attempts FROM jobs ORDER BY created")] == [1, 1, 1]
    with pytest.raises(ValueError, match="--worker-max-rss-mb must be >= 0"):
        from anyact_runtime.server.settings import Settings
        Settings(worker_max_rss_mb=-1).check()


def test_kill9_server_and_worker_loses_nothing_and_does_nothing_twice(server_factory, tmp_path):
    srv = server_factory(workers=1, env={"ANYACT_SERVER_DEBUG_DELAY": "0.6"}).start()
    configs = [TEXT_CONFIGS[i % 2] for i in range(10)]
    ids = []
    for text, seconds, seed in configs:
        status, body, _ = srv.submit(json_body={"text": text, "options": {"seed": seed, "seconds": seconds}})
        assert status == 202
        ids.append(body["id"])

    def running_job(timeout=30):
        deadline = time.time() + timeout
        while time.time() < deadline:
            rows = db_rows(srv.data, "SELECT id, worker, stage FROM jobs WHERE status='running'")
            if rows and rows[0][2] == "generating":
                return rows[0]
            time.sleep(0.05)
        raise AssertionError("no running job")

    # 1. kill -9 the worker in the middle of a job: the job is re-queued and redone once
    srv.wait_job(ids[1], timeout=30)
    job_a, worker_a, _ = running_job()
    os.kill(int(worker_a.split("-")[1]), signal.SIGKILL)
    # 2. kill -9 the server in the middle of another job: its worker dies with it
    srv.wait_job(job_a, timeout=30)
    job_b, worker_b, _ = running_job()
    assert job_b != job_a
    srv.kill9()
    wpid = int(worker_b.split("-")[1])
    deadline = time.time() + 10
    while pid_alive(wpid) and time.time() < deadline:
        time.sleep(0.05)
    assert not pid_alive(wpid), "the worker outlived the killed server"
    assert db_rows(srv.data, "SELECT status FROM jobs WHERE id=?", (job_b,))[0][0] == "running"
    # 3. restart on the same data: everything finishes, each job exactly once
    srv.start()
    jobs = [srv.wait_job(j, timeout=40) for j in ids]
    assert [j["status"] for j in jobs] == ["done"] * 10, [j.get("message") for j in jobs]
    counts = dict(db_rows(srv.data, "SELECT job, COUNT(*) FROM completions GROUP BY job"))
    assert counts == {j: 1 for j in ids}
    attempts = dict(db_rows(srv.data, "SELECT id, attempts FROM jobs"))
    assert attempts[job_a] == 2 and attempts[job_b] == 2
    assert sum(attempts.values()) == 12
    first = {}
    for cfg, jid in zip(configs, ids):
        data = srv.request("GET", f"/jobs/{jid}/result.bvh")[2]
        assert first.setdefault(cfg, data) == data  # re-runs are byte-identical
        assert bvh_frames(data, tmp_path) == round(cfg[1] * 20)
    assert not list((srv.data / "tmp").iterdir())
    assert not any((srv.data / "jobs" / j / "work").exists() for j in ids)


def test_graceful_stop_requeues_and_restart_finishes(server_factory):
    srv = server_factory(workers=1, env={"ANYACT_SERVER_DEBUG_DELAY": "3"}).start()
    status, body, _ = srv.submit(json_body={"text": "a person walks", "options": {"seconds": 1.2}})
    srv.wait_job(body["id"], states=("running",), timeout=20)
    srv.proc.send_signal(signal.SIGTERM)
    assert srv.proc.wait(20) == 0
    row = db_rows(srv.data, "SELECT status, attempts FROM jobs WHERE id=?", (body["id"],))[0]
    assert row == ("queued", 0)  # handed back, the interrupted attempt does not count
    srv.env["ANYACT_SERVER_DEBUG_DELAY"] = "0"
    srv.start()
    assert srv.wait_job(body["id"], timeout=30)["status"] == "done"


def test_cli_wiring_and_busy_data_dir(server_factory, tmp_path):
    import argparse

    from anyact_runtime.server import add_cli
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command")
    add_cli(sub)
    args = ap.parse_args(["serve", "--port", "9999", "--workers", "3", "--data", str(tmp_path / "d")])
    assert (args.host, args.port, args.workers, args.queue, args.job_timeout, args.max_upload_mb,
            args.max_seconds) == ("127.0.0.1", 9999, 3, 32, 300.0, 50.0, 60.0)
    assert callable(args.func)
    srv = server_factory(workers=1).start()
    second = subprocess.run([sys.executable, "-m", "anyact_runtime.server", "--port", "0", "--data", str(srv.data)],
                            capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert second.returncode == 2 and "already using" in second.stderr
    bad = subprocess.run([sys.executable, "-m", "anyact_runtime.server", "--workers", "0", "--data",
                          str(tmp_path / "x")], capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert bad.returncode == 2 and "--workers" in bad.stderr
