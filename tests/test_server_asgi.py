"""`anyact serve` on its ASGI stack (issue 13 §2): Starlette + uvicorn (h11) + python-multipart
behind the ``[server]`` extra, and what the connection guard (server/guard.py) adds to them.

* the extra is optional: the runtime core, ``anyact_runtime.server`` (the CLI's flags) and
  ``anyact batch`` import without it, and ``anyact serve`` without it exits 2 naming
  ``pip install 'anyact[server]'``;
* the pins in pyproject.toml are the versions installed here (the guard subclasses uvicorn's h11
  protocol, so the tests run against exactly the pinned stack);
* framing that h11 lets through or answers in plain text (equal duplicate Content-Length, a
  request head past 64 KB) is a JSON 4xx; a client that half-closes after its request gets its
  answer; keep-alive and pipelining still work; ``Expect: 100-continue`` with an oversize body is
  refused before the body is sent.
The §1 cases themselves (slow sockets, deadlines, Origin/Host, the watchdog, retention, tokens,
the bad-input corpus) are in test_server_hardening.py and test_server_badinput.py.
"""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import pytest
import tomllib

from tests.server_harness import ROOT, ServerProcess
from tests.test_server_hardening import read_all

EXTRA = ("starlette", "uvicorn", "python_multipart")
BLOCK = ("import sys\n"
         "class _B:\n"
         "    def find_spec(self, name, path=None, target=None):\n"
         f"        if name.partition('.')[0] in {EXTRA!r}:\n"
         "            raise ModuleNotFoundError(name + ' blocked', name=name)\n"
         "sys.meta_path.insert(0, _B())\n")


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    s = ServerProcess(tmp_path_factory.mktemp("asgi") / "data", workers=1,
                      args=("--max-upload-mb", "2", "--header-timeout", "2"))
    s.start()
    yield s
    s.stop()


def _exchange(port: int, data: bytes, half_close: bool = False, timeout: float = 20.0) -> bytes:
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    try:
        s.sendall(data)
        if half_close:
            s.shutdown(socket.SHUT_WR)
        return read_all(s, timeout)
    finally:
        s.close()


def _answers(buf: bytes) -> list[tuple[int, dict]]:
    """Every (status, JSON body) in a byte stream of responses (Content-Length framed)."""
    out = []
    while buf:
        head, _, rest = buf.partition(b"\r\n\r\n")
        lines = head.split(b"\r\n")
        hdrs = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(b":") for ln in lines[1:])}
        n = int(hdrs.get(b"content-length", b"0"))
        body, buf = rest[:n], rest[n:]
        out.append((int(lines[0].split(b" ", 2)[1]), json.loads(body) if body.strip() else {}))
    return out


def test_core_server_flags_and_batch_import_without_the_extra():
    code = BLOCK + ("import anyact_runtime, anyact_runtime.cli, anyact_runtime.batch, anyact_runtime.server\n"
                    "import anyact_runtime.server.validate, anyact_runtime.server.jobs, anyact_runtime.server.settings\n"
                    "import argparse\n"
                    "p = anyact_runtime.server.add_arguments(argparse.ArgumentParser())\n"
                    "print('ok', sorted(m for m in sys.modules if m.partition('.')[0] in " + repr(EXTRA) + "))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=str(ROOT))
    assert out.returncode == 0 and out.stdout.strip() == "ok []", out.stderr


def test_serve_without_the_extra_names_it(tmp_path):
    code = BLOCK + "from anyact_runtime.server import main\nsys.exit(main(sys.argv[1:]))\n"
    out = subprocess.run([sys.executable, "-c", code, "--port", "0", "--data", str(tmp_path / "d")],
                         capture_output=True, text=True, timeout=120, cwd=str(ROOT))
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert "pip install 'anyact[server]'" in out.stderr and "starlette" in out.stderr, out.stderr
    assert not (tmp_path / "d").exists()  # refused before touching the data directory


def test_server_extra_is_pinned_to_what_is_installed():
    import importlib.metadata as md
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    pins = cfg["project"]["optional-dependencies"]["server"]
    names = set()
    for pin in pins:
        name, sep, version = pin.partition("==")
        assert sep, f"{pin}: the [server] extra pins exact versions"
        assert md.version(name) == version, f"{name} {md.version(name)} is installed, pyproject.toml pins {version}"
        names.add(name)
    assert {"starlette", "uvicorn", "python-multipart", "h11"} <= names


def test_h11_merges_equal_content_lengths_so_the_guard_refuses_them():
    """Why the guard scans the head itself: h11 accepts two equal Content-Length headers (and
    answers conflicting ones only in uvicorn's plain text)."""
    import h11

    from anyact_runtime.server.guard import duplicate_framing
    head = b"POST /jobs HTTP/1.1\r\nHost: a\r\nContent-Length: 2\r\ncontent-length: 2\r\n\r\n"
    c = h11.Connection(h11.SERVER)
    c.receive_data(head)
    assert isinstance(c.next_event(), h11.Request)
    assert duplicate_framing(head) == "the request has 2 Content-Length headers; send exactly one"
    assert duplicate_framing(b"GET / HTTP/1.1\r\nHost: a\r\nX-Host: b\r\n\r\n") is None


def test_framing_errors_are_json(srv):
    (status, body), = _answers(_exchange(srv.port, b"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 2\r\n"
                                                   b"Content-Length: 2\r\n\r\n{}"))
    assert status == 400 and "2 Content-Length headers" in body["error"], body
    big = b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n" + b"X-Pad: " + b"a" * 70000 + b"\r\n\r\n"
    (status, body), = _answers(_exchange(srv.port, big))
    assert status in (400, 431) and "64 KB" in body["error"], body
    (status, body), = _answers(_exchange(srv.port, b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                                                   b"Transfer-Encoding: chunked\r\nTransfer-Encoding: chunked\r\n\r\n"))
    assert status == 400 and "Transfer-Encoding" in body["error"], body
    assert srv.health()["status"] == "ok"


def test_half_closed_client_gets_its_answer(srv):
    (status, body), = _answers(_exchange(srv.port, b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", half_close=True))
    assert status == 200 and body["status"] == "ok"
    job = json.dumps({"text": "a person walks", "options": {"seconds": 1.2}}).encode()
    req = (b"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: "
           + str(len(job)).encode() + b"\r\n\r\n" + job)
    (status, body), = _answers(_exchange(srv.port, req, half_close=True))
    assert status == 202 and body["status"] == "queued", body
    assert srv.wait_job(body["id"], timeout=90)["status"] == "done"


def test_keep_alive_and_pipelined_requests(srv):
    one = b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"
    last = b"GET /jobs?limit=1 HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    answers = _answers(_exchange(srv.port, one + one + last))
    assert [a[0] for a in answers] == [200, 200, 200] and "jobs" in answers[2][1], answers
    # an idle keep-alive connection is closed after --header-timeout (2 s), without a 408
    s = socket.create_connection(("127.0.0.1", srv.port), timeout=20)
    try:
        s.sendall(one)
        t0 = time.time()
        buf = b""
        while True:
            part = s.recv(65536)
            if not part:
                break
            buf += part
        assert 1.5 < time.time() - t0 < 15
        assert [a[0] for a in _answers(buf)] == [200], buf[:300]
    finally:
        s.close()


def test_expect_100_continue(srv):
    # oversize: refused from Content-Length, before the client sends the body (no 100 Continue)
    buf = _exchange(srv.port, b"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                              b"Expect: 100-continue\r\nContent-Length: 5000000\r\n\r\n")
    assert not buf.startswith(b"HTTP/1.1 100"), buf[:200]
    (status, body), = _answers(buf)
    assert status == 413 and "--max-upload-mb" in body["error"], body
    # within the limit: 100 Continue, then the job
    job = json.dumps({"text": "a person walks", "options": {"seconds": 1.2}}).encode()
    s = socket.create_connection(("127.0.0.1", srv.port), timeout=20)
    try:
        s.sendall(b"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nExpect: 100-continue\r\n"
                  b"Connection: close\r\nContent-Length: " + str(len(job)).encode() + b"\r\n\r\n")
        first = s.recv(65536)
        assert first.startswith(b"HTTP/1.1 100"), first[:200]
        s.sendall(job)
        buf = first.partition(b"\r\n\r\n")[2]
        while part := s.recv(65536):
            buf += part
    finally:
        s.close()
    (status, body), = _answers(buf)
    assert status == 202, body


def test_download_ranges(srv):
    """Starlette's FileResponse serves the ranges; the ones it would refuse in plain text are JSON 416."""
    status, body, _ = srv.json("POST", "/jobs", json.dumps({"text": "a person jumps", "options": {"seconds": 1.2}})
                               .encode(), {"Content-Type": "application/json"})
    assert status == 202, body
    assert srv.wait_job(body["id"], timeout=90)["status"] == "done"
    url = f"/jobs/{body['id']}/result.bvh"
    status, hdrs, data = srv.request("GET", url)
    size = len(data)
    status, hdrs, part = srv.request("GET", url, headers={"Range": "bytes=-4"})
    assert status == 206 and part == data[-4:] and hdrs["content-range"] == f"bytes {size - 4}-{size - 1}/{size}"
    for bad in ("bytes=abc", "items=0-1", "bytes=9-2", f"bytes={size}-"):
        status, obj, hdrs = srv.json("GET", url, headers={"Range": bad})
        assert status == 416 and "Range" in obj["error"] and hdrs["content-range"] == f"bytes */{size}", (bad, obj)
