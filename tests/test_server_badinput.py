"""The server against a corpus of bad requests: each one gets a clear 4xx JSON error naming what
is wrong, and the server keeps serving (GET /health after every case).

One server for the module (1 worker, --max-upload-mb 12, --max-seconds 5)."""
from __future__ import annotations

import json
import socket
import time
import zipfile

import cv2
import numpy as np
import pytest

from tests.server_harness import ServerProcess, make_cue_file, multipart
from tests.test_video import write_video

UPLOAD_MB = 12

@pytest.fixture(scope="module")
def files(tmp_path_factory):
    cv2.setNumThreads(1)
    d = tmp_path_factory.mktemp("bad")
    small = write_video(d / "small.mp4", 20, size=(64, 48), fps=10.0, code="mp4v")
    data = small.read_bytes()
    (d / "trunc.mp4").write_bytes(data[: len(data) // 2])
    return {
        "small": small.read_bytes(),
        "trunc": (d / "trunc.mp4").read_bytes(),
        "zero": write_video(d / "zero.avi", 0, size=(64, 48), fps=10.0).read_bytes(),
        "huge": write_video(d / "huge.mp4", 1, size=(5000, 5000), code="mp4v").read_bytes(),
        "long": write_video(d / "long.avi", 70, size=(32, 24), fps=10.0).read_bytes(),
        "png": cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1].tobytes(),
        "cue": make_cue_file(d / "cue.npz").read_bytes(),
        "bomb": _zip_bomb(d / "bomb.npz"),
    }


def _zip_bomb(path):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("joints.npy", b"\0" * (80 * 1024 * 1024))
    return path.read_bytes()


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    s = ServerProcess(tmp_path_factory.mktemp("srv") / "data", workers=1,
                      args=("--max-upload-mb", str(UPLOAD_MB), "--max-seconds", "5"))
    s.start()
    yield s
    s.stop()


# ----------------------------------------------------------------------------------------------
# raw requests
# ----------------------------------------------------------------------------------------------

def raw(srv, data: bytes, shutdown: bool = False, chunks=None, timeout: float = 20.0) -> tuple[int, dict]:
    """Send bytes as they are; returns (status, JSON body)."""
    s = socket.create_connection(("127.0.0.1", srv.port), timeout=timeout)
    try:
        try:
            s.sendall(data)
            for c in chunks or ():
                s.sendall(c)
        except (BrokenPipeError, ConnectionResetError):
            pass
        if shutdown:
            s.shutdown(socket.SHUT_WR)
        buf = b""
        while True:
            try:
                part = s.recv(65536)
            except (TimeoutError, ConnectionResetError):
                break
            if not part:
                break
            buf += part
            head, sep, body = buf.partition(b"\r\n\r\n")
            if sep:
                hdrs = {k.strip().lower(): v.strip() for k, _, v in
                        (line.partition(b":") for line in head.split(b"\r\n")[1:])}
                n = int(hdrs.get(b"content-length", b"-1"))
                if 0 <= n <= len(body):
                    break
    finally:
        s.close()
    head, _, body = buf.partition(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    return status, json.loads(body) if body.strip() else {}


def post_form(srv, fields, path="/jobs"):
    body, ctype = multipart(fields)
    status, obj, _ = srv.json("POST", path, body, {"Content-Type": ctype})
    return status, obj


def post_raw(srv, body: bytes, ctype: str | None, path="/jobs", extra: dict | None = None):
    headers = {"Content-Type": ctype} if ctype else {}
    headers.update(extra or {})
    status, obj, _ = srv.json("POST", path, body, headers)
    return status, obj


def kp_fields(files, points, frame=0):
    return [("video", files["small"], "clip.mp4"), ("text", "a dog walks"),
            ("keypoints", json.dumps({"frame": frame, "points": points}))]


BOUNDARY = "xyzBOUNDARYxyz"
MP = f"multipart/form-data; boundary={BOUNDARY}"


def _chunked_oversize(srv):
    """A well-formed video part sent in 1 MB chunks past the limit: refused while reading."""
    head = (f"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {MP}\r\nTransfer-Encoding: chunked\r\n\r\n").encode()
    first = (f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="video"; filename="big.mp4"\r\n'
             f"Content-Type: video/mp4\r\n\r\n").encode()
    piece = b"a" * (1024 * 1024)
    chunks = [f"{len(first):x}\r\n".encode() + first + b"\r\n"]
    chunks += [f"{len(piece):x}\r\n".encode() + piece + b"\r\n"] * (UPLOAD_MB + 2)
    return raw(srv, head, chunks=chunks, timeout=30)


# (id, request, accepted statuses, words the error must contain)
CASES = [
    ("empty-body", lambda s, f: post_raw(s, b"", MP), {400}, "empty"),
    ("no-content-type", lambda s, f: post_raw(s, b"text=hi", None), {415}, "content-type"),
    ("wrong-content-type", lambda s, f: post_raw(s, b"hello", "text/plain"), {415}, "multipart/form-data"),
    ("no-boundary", lambda s, f: post_raw(s, b"--x\r\n", "multipart/form-data"), {400}, "boundary"),
    ("boundary-mismatch", lambda s, f: post_raw(s, multipart([("text", "hi")])[0], MP), {400}, "boundary"),
    ("multipart-no-closing-boundary",
     lambda s, f: post_raw(s, f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="text"\r\n\r\nhello'.encode(), MP),
     {400}, "truncated"),
    ("multipart-no-disposition",
     lambda s, f: post_raw(s, f"--{BOUNDARY}\r\nContent-Type: text/plain\r\n\r\nhi\r\n--{BOUNDARY}--\r\n".encode(), MP),
     {400}, "content-disposition"),
    ("truncated-upload-body",
     lambda s, f: raw(s, (f"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {MP}\r\nContent-Length: 100000\r\n\r\n"
                          f"--{BOUNDARY}\r\nContent-Disposition: form-data; name=\"video\"; filename=\"a.mp4\"\r\n\r\n"
                          ).encode() + b"\0" * 1000, shutdown=True), {400}, "truncated"),
    ("unknown-field", lambda s, f: post_form(s, [("text", "hi"), ("evil", "x")]), {400}, "unknown form field"),
    ("duplicate-field", lambda s, f: post_form(s, [("text", "hi"), ("text", "again")]), {400}, "twice"),
    ("nothing-to-do", lambda s, f: post_form(s, [("options", "{}")]), {400}, "nothing to do"),
    ("non-video-upload", lambda s, f: post_form(s, [("video", b"this is not a video at all" * 40, "clip.mp4")]),
     {400}, "cannot open"),
    ("empty-video-file", lambda s, f: post_form(s, [("video", b"", "clip.mp4")]), {400}, "empty"),
    ("truncated-video", lambda s, f: post_form(s, [("video", f["trunc"], "cut.mp4")]), {400}, "cannot open"),
    ("zero-frame-video", lambda s, f: post_form(s, [("video", f["zero"], "zero.avi")]), {400}, "0 frames"),
    ("huge-resolution", lambda s, f: post_form(s, [("video", f["huge"], "huge.mp4")]), {400}, "too large"),
    ("still-image", lambda s, f: post_form(s, [("video", f["png"], "frame.png")]), {400}, "still image"),
    ("video-too-long", lambda s, f: post_form(s, [("video", f["long"], "long.avi")]), {400}, "maximum is 5"),
    ("video-and-cue", lambda s, f: post_form(s, [("video", f["small"], "a.mp4"), ("cue", f["cue"], "c.npz")]),
     {400}, "either a video or a cue"),
    ("bad-cue", lambda s, f: post_form(s, [("cue", b"PK\x03\x04 not really a zip", "c.npz")]), {400}, "not a cue"),
    ("cue-zip-bomb", lambda s, f: post_form(s, [("cue", f["bomb"], "bomb.npz")]), {400}, "unpacks"),
    ("options-not-json", lambda s, f: post_form(s, [("text", "hi"), ("options", "{seed: 1")]), {400}, "not valid json"),
    ("options-deep-nesting", lambda s, f: post_form(s, [("text", "hi"), ("options", "[" * 20000 + "]" * 20000)]),
     {400}, "nested too deeply"),
    ("options-huge-float", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"cond_scale": 1e999}')]),
     {400}, "finite"),
    ("options-huge-int", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"seed": ' + "9" * 40 + "}")]),
     {400}, "seed must be an integer in"),
    ("options-giant-int-literal", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"seed": ' + "9" * 6000 + "}")]),
     {400}, "options"),
    ("options-nan", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"cue_scale": NaN}')]), {400}, "nan"),
    ("options-wrong-type", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"seed": "abc"}')]),
     {400}, "seed must be an integer"),
    ("options-bool-as-number", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"cond_scale": true}')]),
     {400}, "cond_scale must be a number"),
    ("options-unknown-key", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"sed": 1}')]),
     {400}, "unknown option"),
    ("options-array", lambda s, f: post_form(s, [("text", "hi"), ("options", "[1, 2]")]), {400}, "json object"),
    ("options-duplicate-key", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"seed": 1, "seed": 2}')]),
     {400}, "duplicate key"),
    ("seconds-out-of-range", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"seconds": 100}')]),
     {400}, "seconds must be in"),
    ("path-malformed", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"path": [[0, 0], [1]]}')]),
     {400}, "[x, z] pair"),
    ("stride-without-video", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"stride": 2}')]),
     {400}, "only applies to a video"),
    ("allow-sparse-without-video", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"allow_sparse": true}')]),
     {400}, "only applies to a video"),
    ("allow-sparse-not-bool", lambda s, f: post_form(s, [("cue", f["cue"], "c.npz"), ("options", '{"allow_sparse": 1}')]),
     {400}, "options.allow_sparse"),
    ("reanchor-without-video", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"reanchor": true}')]),
     {400}, "only applies to a video"),
    ("reanchor-without-keypoints", lambda s, f: post_form(s, [("video", f["small"], "a.mp4"),
                                                               ("options", '{"reanchor": true}')]),
     {400}, "options.reanchor re-anchors the tracks of clicked keypoints"),
    ("reanchor-not-bool", lambda s, f: post_form(s, [("video", f["small"], "a.mp4"), ("options", '{"reanchor": "yes"}')]),
     {400}, "options.reanchor"),
    ("cleanup-out-of-range", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"cleanup": 7}')]),
     {400}, "options.cleanup"),
    ("refine-without-cue", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"refine": 0.5}')]),
     {400}, "options.refine needs a video or a cue"),
    ("candidates-without-cue", lambda s, f: post_raw(s, b'{"text": "hi", "options": {"candidates": 3}}',
                                                     "application/json"), {400}, "options.candidates needs"),
    ("refine-out-of-range", lambda s, f: post_form(s, [("cue", f["cue"], "c.npz"), ("options", '{"refine": 1.5}')]),
     {400}, "options.refine"),
    ("candidates-out-of-range", lambda s, f: post_form(s, [("cue", f["cue"], "c.npz"), ("options", '{"candidates": 17}')]),
     {400}, "options.candidates"),
    ("seconds-with-cue", lambda s, f: post_form(s, [("cue", f["cue"], "c.npz"), ("options", '{"seconds": 2}')]),
     {400}, "seconds cannot be used"),
    ("keypoints-nan", lambda s, f: post_form(s, kp_fields(f, {})[:2] + [
        ("keypoints", '{"frame": 0, "points": {"root": [NaN, 3]}}')]), {400}, "nan"),
    ("keypoints-out-of-frame", lambda s, f: post_form(s, kp_fields(f, {"root": [5000.0, 10.0]})), {400}, "outside"),
    ("keypoints-bad-frame", lambda s, f: post_form(s, kp_fields(f, {"root": [5.0, 10.0]}, frame=999)),
     {400}, "frame"),
    ("keypoints-unknown-joint", lambda s, f: post_form(s, kp_fields(f, {"tail": [5.0, 10.0]})), {400}, "tail"),
    ("keypoints-without-video", lambda s, f: post_form(s, [("text", "hi"),
                                                           ("keypoints", '{"frame": 0, "points": {"root": [1, 1]}}')]),
     {400}, "without a video"),
    ("prompt-10MB", lambda s, f: post_form(s, [("text", "walk " * (2 * 1024 * 1024))]), {400, 413}, "text"),
    ("prompt-not-utf8", lambda s, f: post_form(s, [("text", b"\xff\xfe\xfa")]), {400}, "utf-8"),
    ("prompt-control-chars", lambda s, f: post_form(s, [("text", "walk\x00forward")]), {400}, "control character"),
    ("filename-dotdot", lambda s, f: post_form(s, [("video", f["small"], "../../etc/passwd")]), {400}, "path separator"),
    ("filename-absolute", lambda s, f: post_form(s, [("video", f["small"], "/etc/passwd")]), {400}, "path separator"),
    ("filename-backslash", lambda s, f: post_form(s, [("cue", f["cue"], "..\\..\\boot.ini")]), {400}, "path separator"),
    ("filename-nul", lambda s, f: post_form(s, [("video", f["small"], b"clip.mp4\x00.png")]), {400}, "nul"),
    ("oversize-content-length",
     lambda s, f: raw(s, (f"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {MP}\r\n"
                          f"Content-Length: {(UPLOAD_MB + 1) * 1024 * 1024}\r\n\r\n").encode()), {413}, "limit"),
    ("oversize-chunked", lambda s, f: _chunked_oversize(s), {413}, "limit"),
    ("bad-transfer-encoding", lambda s, f: raw(s, (f"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {MP}\r\n"
                                                   f"Transfer-Encoding: gzip\r\n\r\n").encode()), {400}, "transfer-encoding"),
    ("no-content-length", lambda s, f: raw(s, f"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {MP}\r\n\r\n".encode()),
     {411}, "content-length"),
    ("bad-content-length", lambda s, f: raw(s, (f"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {MP}\r\n"
                                                f"Content-Length: -5\r\n\r\n").encode()), {400}, "content-length"),
    ("json-body-wrong-type", lambda s, f: post_raw(s, b"[1, 2, 3]", "application/json"), {400}, "object"),
    ("json-body-bad-text", lambda s, f: post_raw(s, b'{"text": 42}', "application/json"), {400}, "text must be a string"),
    ("unknown-job-id", lambda s, f: s.json("GET", "/jobs/" + "0" * 32)[:2], {404}, "no job"),
    ("malformed-job-id", lambda s, f: s.json("GET", "/jobs/..%2F..%2Fetc%2Fpasswd")[:2], {404}, "32 lower-case hex"),
    ("unknown-job-result", lambda s, f: s.json("GET", "/jobs/" + "a" * 32 + "/result.bvh")[:2], {404}, "no job"),
    ("cancel-unknown-job", lambda s, f: s.json("POST", "/jobs/" + "b" * 32 + "/cancel")[:2], {404}, "no job"),
    ("unknown-download", lambda s, f: s.json("GET", "/jobs/" + "a" * 32 + "/secret.txt")[:2], {404}, "no such endpoint"),
    ("unknown-path", lambda s, f: s.json("GET", "/etc/passwd")[:2], {404}, "no such endpoint"),
    ("static-traversal", lambda s, f: s.json("GET", "/static/../jobs.db")[:2], {404}, "no such endpoint"),
    ("wrong-method-put", lambda s, f: s.json("PUT", "/jobs", b"{}", {"Content-Type": "application/json"})[:2],
     {405}, "not allowed"),
    ("wrong-method-delete-health", lambda s, f: s.json("DELETE", "/health")[:2], {405}, "not allowed"),
    ("wrong-method-get-cancel", lambda s, f: s.json("GET", "/jobs/" + "c" * 32 + "/cancel")[:2], {405}, "not allowed"),
    ("unknown-method", lambda s, f: raw(s, b"BREW /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"), {405}, "not allowed"),
    ("garbage-request-line", lambda s, f: raw(s, b"\x16\x03\x01 hello there\r\n\r\n"), {400}, "bad"),
    ("bad-query", lambda s, f: s.json("GET", "/jobs?limit=abc")[:2], {400}, "limit must be an integer"),
    ("bad-status-filter", lambda s, f: s.json("GET", "/jobs?status=evil")[:2], {400}, "status must be one of"),
    ("probe-non-video", lambda s, f: post_form(s, [("video", b"nope" * 100, "x.mov")], path="/probe"), {400}, "cannot open"),
    # issue 13 §1
    ("json-lone-surrogate-text", lambda s, f: post_raw(s, b'{"text": "\\ud800 jumps"}', "application/json"),
     {400}, "text contains a lone utf-16 surrogate"),
    ("json-lone-surrogate-option", lambda s, f: post_raw(s, b'{"text": "hi", "options": {"path": [["\\udc00", 1]]}}',
                                                        "application/json"), {400}, "options.path[0][0]"),
    ("form-options-lone-surrogate", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"seed": 1, "\\ud83d": 2}')]),
     {400}, "surrogate"),
    ("keypoints-lone-surrogate", lambda s, f: post_form(s, kp_fields(f, {})[:2] + [
        ("keypoints", '{"frame": 0, "points": {"root": [1, 1]}, "note": "\\udfff"}')]), {400}, "keypoints.note"),
    ("seconds-below-model-minimum", lambda s, f: post_raw(s, b'{"text": "hi", "options": {"seconds": 1e-300}}',
                                                         "application/json"), {400}, "at least 0.2"),
    ("seconds-below-one-token", lambda s, f: post_form(s, [("text", "hi"), ("options", '{"seconds": 0.1}')]),
     {400}, "shortest motion"),
    ("cross-origin-post", lambda s, f: post_raw(s, b'{"text": "hi"}', "application/json",
                                                extra={"Origin": "http://evil.example"}), {403}, "cross-origin"),
    ("cross-origin-delete", lambda s, f: s.json("DELETE", "/jobs/" + "d" * 32, headers={"Origin": "null"})[:2],
     {403}, "origin"),
    ("cross-origin-form", lambda s, f: post_form_origin(s, "https://127.0.0.1.evil.example"), {403}, "cross-origin"),
    ("dns-rebinding-host", lambda s, f: s.json("GET", "/jobs", headers={"Host": "evil.example:8765"})[:2],
     {421}, "does not answer to host"),
    ("dns-rebinding-host-download", lambda s, f: s.json("GET", "/jobs/" + "a" * 32 + "/result.bvh",
                                                          headers={"Host": "attacker.test"})[:2], {421}, "host"),
    ("missing-host-http11", lambda s, f: raw(s, b"GET /health HTTP/1.1\r\n\r\n"), {400}, "host header is missing"),
    ("duplicate-host", lambda s, f: raw(s, b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\nHost: evil.example\r\n\r\n"),
     {400}, "2 host headers"),
    ("duplicate-content-length", lambda s, f: raw(s, (f"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: {MP}\r\n"
                                                      f"Content-Length: 5\r\nContent-Length: 50\r\n\r\nhello").encode()),
     {400}, "2 content-length headers"),
    ("duplicate-equal-content-length", lambda s, f: raw(s, (b"POST /jobs HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                                                            b"Content-Type: application/json\r\nContent-Length: 2\r\n"
                                                            b"Content-Length: 2\r\n\r\n{}")), {400}, "content-length"),
]


def post_form_origin(srv, origin):
    body, ctype = multipart([("text", "hi")])
    status, obj, _ = srv.json("POST", "/jobs", body, {"Content-Type": ctype, "Origin": origin})
    return status, obj


def test_corpus_is_big_enough():
    assert len(CASES) >= 30
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input(srv, files, case):
    name, request, statuses, words = case
    t = time.time()
    status, body = request(srv, files)
    assert status in statuses, (name, status, body)
    assert isinstance(body, dict) and isinstance(body.get("error"), str) and body["status"] == status, body
    assert words.lower() in body["error"].lower(), (name, body["error"])
    assert "/tmp/" not in body["error"] and str(srv.data) not in body["error"]  # no server paths leak
    assert time.time() - t < 30
    assert srv.health()["status"] == "ok"  # still serving


def test_good_requests_still_work_after_the_corpus(srv, files, tmp_path):
    """A valid video job (keypoints clicked on the small clip) is accepted, and /probe answers."""
    status, body = post_form(srv, [("video", files["small"], "clip.mp4")], path="/probe")
    assert status == 200 and (body["width"], body["height"], body["frame_count"]) == (64, 48, 20)
    status, body = post_form(srv, [("text", "a person walks"), ("options", '{"seconds": 1.2, "seed": 2}')])
    assert status == 202, body
    job = srv.wait_job(body["id"], timeout=60)
    assert job["status"] == "done", job
    # a finished job cannot be cancelled; DELETE deletes it
    status, obj, _ = srv.json("POST", f"/jobs/{body['id']}/cancel")
    assert status == 409 and "already done" in obj["error"]
    status, obj, _ = srv.json("DELETE", f"/jobs/{body['id']}")
    assert status == 200 and obj["status"] == "deleted", obj
    assert srv.json("GET", f"/jobs/{body['id']}")[0] == 404
    assert not list((srv.data / "tmp").iterdir())  # no upload left behind
