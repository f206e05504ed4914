"""The HTTP side of ``anyact serve``: a standard-library ThreadingHTTPServer answering JSON.

Submitting a job (``POST /jobs``) streams the upload into ``<data>/tmp/<random>/`` (limits
enforced while reading), validates everything (options, text, the video via ``probe``, a cue
via ``Cue.load``, keypoints via ``load_keypoints``), moves the directory to
``<data>/jobs/<id>/input`` and inserts the queued row: a 202 means the job is on disk and in
the database. The work itself happens in the worker processes (:mod:`.worker`).
See ``api.txt`` (``GET /api``) for the endpoints.
"""
from __future__ import annotations

import fcntl
import hmac
import ipaddress
import json
import math
import os
import re
import shutil
import signal
import socket
import sys
import threading
import time
import uuid
from dataclasses import asdict, dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qsl, urlsplit

from . import validate as V
from .jobs import STATUSES, JobStore, fsync_dir
from .multipart import BodyReader, FieldRule, HttpError, boundary_of, parse_header_params, parse_multipart
from .retention import Janitor
from .worker import WorkerPool

STATIC = Path(__file__).resolve().parent / "static"
STATIC_FILES = {"index.html": "text/html; charset=utf-8", "app.js": "text/javascript; charset=utf-8",
                "style.css": "text/css; charset=utf-8"}
API_TEXT = Path(__file__).resolve().parent / "api.txt"
DOWNLOADS = {"result.bvh": "application/octet-stream", "preview.mp4": "video/mp4",
             "preview.avi": "video/x-msvideo", "preview.gif": "image/gif", "cue.npz": "application/octet-stream"}
JOB_ID = re.compile(r"^[0-9a-f]{32}$")
MAX_CONNECTIONS = 64
VALIDATION_SLOTS = 2
VERSION = "0.1.0"


@dataclass
class Settings:
    host: str = "127.0.0.1"
    port: int = 8765
    workers: int = max(1, (os.cpu_count() or 2) // 2)
    queue: int = 32
    data: str = "./anyact_jobs"
    job_timeout: float = 300.0
    max_upload_mb: float = 50.0
    max_seconds: float = 60.0
    verbose: bool = False
    header_timeout: float = 10.0        # a request head (line + headers) must arrive within this
    request_timeout: float = 120.0      # the whole request (head + body) must arrive within this
    max_connections: int = 512          # open connections in all
    max_client_connections: int = 32    # open connections per client address
    worker_stall_timeout: float = 20.0  # a worker silent this long is killed and replaced
    job_deadline: float | None = None   # seconds from a job's first start, across attempts (2 x job_timeout)
    keep_days: float = 7.0              # finished jobs older than this are deleted (0: kept forever)
    keep_mb: float = 2048.0             # finished jobs' files beyond this total are deleted, oldest first (0: no limit)
    allow_hosts: tuple = ()             # extra Host names served (besides the bound address and loopback)
    allow_origins: tuple = ()           # extra origins allowed to POST/DELETE (besides the server's own)
    token: str | None = None            # bearer token; required when binding a non-loopback address

    @property
    def max_upload_bytes(self) -> int:
        return int(self.max_upload_mb * 1024 * 1024)

    @property
    def deadline_s(self) -> float:
        return float(self.job_deadline) if self.job_deadline else 2.0 * float(self.job_timeout)

    def check(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"--port must be in 0..65535, got {self.port}")
        for name, lo in (("workers", 1), ("queue", 1), ("max_connections", 1), ("max_client_connections", 1)):
            if getattr(self, name) < lo:
                raise ValueError(f"--{name.replace('_', '-')} must be >= {lo}, got {getattr(self, name)}")
        for name in ("job_timeout", "max_upload_mb", "max_seconds", "header_timeout", "request_timeout",
                     "worker_stall_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {getattr(self, name)}")
        if self.job_deadline is not None and not self.job_deadline > 0:
            raise ValueError(f"--job-deadline must be > 0, got {self.job_deadline}")
        for name in ("keep_days", "keep_mb"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        for o in self.allow_origins:
            if _origin_key(o) is None:
                raise ValueError(f"--allow-origin takes scheme://host[:port], got {o!r}")
        if self.token is not None and (len(self.token) < 16 or any(c.isspace() for c in self.token)):
            raise ValueError("the token (--token-file / ANYACT_SERVER_TOKEN) must be at least 16 characters without "
                             "spaces")
        if not is_loopback_host(self.host) and not self.token:
            raise ValueError(f"binding {self.host!r} (beyond loopback) needs a bearer token: --token-file PATH or "
                             f"ANYACT_SERVER_TOKEN (clients send 'Authorization: Bearer <token>')")


class ServerContext:
    def __init__(self, settings: Settings, data: Path, store: JobStore, pool: WorkerPool | None):
        self.settings, self.data, self.store, self.pool = settings, data, store, pool
        self.started = time.time()
        self.validation = threading.BoundedSemaphore(VALIDATION_SLOTS)
        self.model_seconds = V.model_max_seconds()
        self.model_min_seconds = V.model_min_seconds()
        self.bound_host = settings.host
        self.janitor = None


# ----------------------------------------------------------------------------------------------
# connections: deadlines, caps, eviction
# ----------------------------------------------------------------------------------------------

class _Conn:
    """One accepted socket. ``phase``: "head" (waiting for a request line and headers, also
    between keep-alive requests), "body" (reading a request body), "work" (answering).
    ``deadline`` (monotonic) applies to the head and body phases; the reaper thread shuts a
    connection's read side down when it passes, which wakes the blocked read at once (a byte
    dripped every few seconds no longer keeps a connection alive)."""

    __slots__ = ("sock", "ip", "accepted", "phase", "since", "deadline", "expired", "requests")

    def __init__(self, sock, ip: str):
        self.sock, self.ip = sock, ip
        self.accepted = self.since = time.monotonic()
        self.phase, self.deadline, self.expired, self.requests = "head", None, None, 0

    def head(self, timeout: float) -> None:
        self.phase, self.since = "head", time.monotonic()
        self.deadline = self.since + timeout

    def body(self, timeout: float) -> None:
        """The request head arrived: the rest of the request must arrive ``timeout`` s after
        its head began."""
        self.phase, self.deadline = "body", self.since + timeout
        self.requests += 1

    def work(self) -> None:
        self.phase, self.deadline = "work", None

    def cut(self, why: str) -> None:
        """Wake the blocked read: EOF for the handler, which then sees ``expired``."""
        if self.expired is None:
            self.expired = why
        try:
            self.sock.shutdown(socket.SHUT_RD if why == "timeout" else socket.SHUT_RDWR)
        except OSError:
            pass


class AnyActHTTPServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 256

    def __init__(self, address, ctx: ServerContext):
        self.ctx = ctx
        self._conns: dict = {}  # socket -> _Conn
        self._conns_lock = threading.Lock()
        self.evicted = 0
        self.refused = 0
        self.timed_out = 0
        self._closing = threading.Event()
        super().__init__(address, Handler)
        self._reaper = threading.Thread(target=self._reap, daemon=True, name="http-reaper")
        self._reaper.start()

    def conn_of(self, sock) -> _Conn | None:
        with self._conns_lock:
            return self._conns.get(sock)

    def connection_counts(self) -> dict:
        with self._conns_lock:
            conns = list(self._conns.values())
        phases = {"head": 0, "body": 0, "work": 0}
        for c in conns:
            phases[c.phase] = phases.get(c.phase, 0) + 1
        return {"open": len(conns), **phases, "evicted": self.evicted, "refused": self.refused,
                "timed_out": self.timed_out}

    def _reap(self) -> None:
        while not self._closing.wait(0.2):
            now = time.monotonic()
            with self._conns_lock:
                late = [c for c in self._conns.values()
                        if c.deadline is not None and c.phase in ("head", "body") and now > c.deadline
                        and c.expired is None]
            for c in late:
                self.timed_out += 1
                c.cut("timeout")

    def server_close(self):
        self._closing.set()
        super().server_close()

    def process_request(self, request, client_address):
        s = self.ctx.settings
        ip = client_address[0] if client_address else "?"
        conn = _Conn(request, ip)
        victim = None
        with self._conns_lock:
            mine = [c for c in self._conns.values() if c.ip == ip and c.expired is None]
            live = [c for c in self._conns.values() if c.expired is None]
            pool = mine if len(mine) >= s.max_client_connections else (
                live if len(live) >= s.max_connections else None)
            busy = False
            if pool is not None:
                # favour the new connection over the one that has waited longest for its request
                # head (a stalled or idle socket); if every connection is busy, refuse the new one
                idle = [c for c in pool if c.phase == "head"]
                if idle:
                    victim = min(idle, key=lambda c: c.since)
                    victim.expired = "evicted"
                    del self._conns[victim.sock]
                else:
                    busy = True
            if not busy:
                self._conns[request] = conn
        if victim is not None:
            self.evicted += 1
            victim.cut("evicted")
        if busy:
            self.refused += 1
            which = ("from your address (--max-client-connections)" if pool is mine
                     else "(--max-connections)")
            try:
                request.settimeout(1.0)
                body = json.dumps({"error": f"the server is busy: too many open connections {which}; "
                                            f"retry shortly", "status": 503}).encode()
                request.sendall(b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
                                b"Retry-After: 1\r\nConnection: close\r\nContent-Length: "
                                + str(len(body)).encode() + b"\r\n\r\n" + body)
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except Exception:
            with self._conns_lock:
                self._conns.pop(request, None)
            raise

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            with self._conns_lock:
                self._conns.pop(request, None)

    def handle_error(self, request, client_address):
        c = self.conn_of(request)
        if c is not None and c.expired:
            return  # an evicted or timed-out socket: nothing to report
        super().handle_error(request, client_address)


def retry_after_seconds(store: JobStore, workers: int, queue_limit: int, now: float | None = None) -> int:
    """Seconds until a queue slot is expected to free (what a client turned away with 429 should
    wait): the measured mean run time of recent jobs, less what the running jobs have already run,
    for the first slot; each further slot (when more jobs are queued than the limit) adds one run
    time shared by the workers. Clamped to [1, 300]."""
    now = time.time() if now is None else now
    mean = store.mean_run_seconds() or 2.0
    running = store.running_started()
    queued = store.count("queued")
    need = max(1, queued - queue_limit + 1)
    if running:
        first = min(max(0.5, mean - (now - t)) for t in running)
    else:
        first = 0.5  # nothing running: a worker is about to claim a job
    eta = first + (need - 1) * mean / max(1, workers)
    return int(max(1, min(300, math.ceil(eta))))


def _retry_after(ctx: ServerContext) -> int:
    return retry_after_seconds(ctx.store, ctx.settings.workers, ctx.settings.queue)


# ----------------------------------------------------------------------------------------------
# Host and Origin
# ----------------------------------------------------------------------------------------------

LOOPBACK_NAMES = ("localhost", "localhost.localdomain", "ip6-localhost", "ip6-loopback")
AUTH_COOKIE = "anyact_token"
OPEN_ROUTES = ("static", "api", "health")  # served without the token: the page, its assets, the API text, health


def is_loopback_host(host: str) -> bool:
    if host.lower() in LOOPBACK_NAMES:
        return True
    ip = _ip(host.strip("[]"))
    return ip is not None and ip.is_loopback


def _split_host(value: str) -> tuple[str, str | None] | None:
    """``'example.org:8765'`` -> ``('example.org', '8765')``; ``'[::1]:80'`` -> ``('::1', '80')``;
    None when malformed."""
    v = value.strip()
    if not v or any(c in v for c in " \t/\\@?#"):
        return None
    if v.startswith("["):
        end = v.find("]")
        if end < 0:
            return None
        name, rest = v[1:end], v[end + 1:]
        if rest and not (rest.startswith(":") and rest[1:].isdigit()):
            return None
        return name.lower(), (rest[1:] or None)
    if v.count(":") == 1:
        name, port = v.split(":")
        if not port.isdigit():
            return None
        return name.lower().rstrip("."), port
    if ":" in v:
        return v.lower(), None  # a bare IPv6 literal
    return v.lower().rstrip("."), None


def _ip(name: str):
    try:
        return ipaddress.ip_address(name)
    except ValueError:
        return None


def host_allowed(name: str, bound: str, allow: tuple = ()) -> bool:
    """A Host name this server answers to: a loopback name, the bound address, one of
    ``--allow-host``, or an IP literal that can reach the bound address (any IP when bound to
    0.0.0.0 / ::). A DNS name that is none of these is what a DNS-rebinding page sends."""
    name = name.lower()
    if name in LOOPBACK_NAMES or name.endswith(".localhost"):
        return True
    if name in {a.lower() for a in allow} or name == bound.lower():
        return True
    ip, bip = _ip(name), _ip(bound)
    if ip is None:
        return False
    if ip.is_loopback:
        return True
    if bip is not None and bip.is_unspecified:
        return True
    return bip is not None and ip == bip


def _origin_key(origin: str) -> tuple[str, str, str] | None:
    try:
        u = urlsplit(origin.strip())
    except ValueError:
        return None
    if u.scheme not in ("http", "https") or not u.netloc or u.path not in ("", "/") or u.query or "@" in u.netloc:
        return None
    hp = _split_host(u.netloc)
    if hp is None:
        return None
    port = hp[1] or ("443" if u.scheme == "https" else "80")
    return u.scheme, hp[0], port


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    default_request_version = "HTTP/1.0"  # so even an unparseable request gets a status line
    server_version = "anyact/" + VERSION
    timeout = 60  # seconds a single read may stall (the request deadlines are shorter; see _Conn)

    # --- plumbing -------------------------------------------------------------------------
    @property
    def ctx(self) -> ServerContext:
        return self.server.ctx

    def setup(self):
        s = self.server.ctx.settings
        self.timeout = min(60.0, s.request_timeout + 1.0)
        self._conn = self.server.conn_of(self.request) or _Conn(self.request, "?")
        super().setup()

    def handle_one_request(self):
        """One request, with the head under ``--header-timeout`` and the whole request under
        ``--request-timeout`` (the reaper cuts the read side when a deadline passes)."""
        c = self._conn
        self._body = None
        c.head(self.ctx.settings.header_timeout)
        try:
            super().handle_one_request()
        except OSError:  # reset by the peer, or cut (evicted / timed out) while answering
            self.close_connection = True
        if c.expired:
            self.close_connection = True

    def parse_request(self):
        c = self._conn
        if c.expired:  # the head was cut: what arrived is partial, do not act on it
            self._head_expired()
            return False
        ok = super().parse_request()
        if c.expired:
            self._head_expired()
            return False
        if ok:
            c.body(self.ctx.settings.request_timeout)
        return ok

    def _head_expired(self) -> None:
        self.close_connection = True
        if self._conn.expired == "timeout":
            s = self.ctx.settings
            self.requestline = str(getattr(self, "raw_requestline", b""), "iso-8859-1").rstrip("\r\n")[:200]
            self.command = getattr(self, "command", None) or "GET"
            self.request_version = "HTTP/1.1"
            try:
                self._send_json(408, {"error": f"the request head did not arrive within the server's "
                                               f"{s.header_timeout:g} s (--header-timeout)", "status": 408})
            except OSError:
                pass

    def log_message(self, format, *args):
        if self.ctx.settings.verbose:
            sys.stderr.write("[anyact http] %s - %s\n" % (self.address_string(), format % args))

    def send_error(self, code, message=None, explain=None):
        """Errors from the standard library's request parsing, as JSON too."""
        try:
            text = message or HTTPStatus(code).phrase
        except ValueError:
            text = message or "error"
        self.close_connection = True
        if code == 501 and self.command:
            code, text = 405, f"method {self.command[:20]!r} is not supported"
        self._send_json(code, {"error": text, "status": code})

    def __getattr__(self, name):
        if name.startswith("do_"):  # any other method: JSON 405 (or 404 for unknown paths)
            return self._dispatch
        raise AttributeError(name)

    def do_GET(self):
        self._dispatch()

    def do_HEAD(self):
        self._dispatch()

    def do_POST(self):
        self._dispatch()

    def do_DELETE(self):
        self._dispatch()

    def handle_expect_100(self):
        """``Expect: 100-continue``: refuse an oversize upload before the client sends it."""
        cl = (self.headers.get("Content-Length") or "").strip()
        limit = self.ctx.settings.max_upload_bytes
        if self.command == "POST" and cl.isdigit() and len(cl) <= 18 and int(cl) > limit:
            self.close_connection = True
            self._error(HttpError(413, f"the upload ({int(cl)} bytes) is larger than the server's limit of "
                                       f"{self.ctx.settings.max_upload_mb:g} MB (--max-upload-mb)"))
            return False
        return super().handle_expect_100()

    def _send(self, status: int, body: bytes, ctype: str, headers: dict | None = None,
              head_only: bool = False) -> None:
        reader = getattr(self, "_body", None)
        if reader is not None and not reader.complete:
            self.close_connection = True  # unread request bytes: this connection cannot be reused
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Cache-Control", "no-store")
        for k, v in (headers or {}).items():
            self.send_header(k, str(v))
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if not head_only and self.command != "HEAD":
            try:
                self.wfile.write(body)
            except (BrokenPipeError, ConnectionResetError):
                self.close_connection = True

    def _send_json(self, status: int, obj, headers: dict | None = None) -> None:
        body = (json.dumps(obj, indent=1) + "\n").encode()
        self._send(status, body, "application/json", headers)

    def _error(self, e: HttpError) -> None:
        obj = {"error": e.message, "status": e.status}
        if e.field:
            obj["field"] = e.field
        self._send_json(e.status, obj, e.headers)

    def _has_body(self) -> bool:
        return bool(self.headers.get("Transfer-Encoding")) or self.headers.get("Content-Length", "0").strip() not in ("", "0")

    def _dispatch(self) -> None:
        body = self._body = None
        try:
            method = self.command
            try:
                parts = urlsplit(self.path)
            except ValueError:
                raise HttpError(400, "malformed request target") from None
            path = parts.path
            self._check_headers(method)
            route, allowed = self._route(path)
            if route is None:
                raise HttpError(404, f"no such endpoint {path[:100]!r}; GET /api describes the API")
            if self.ctx.settings.token and route[0] not in OPEN_ROUTES:
                self._check_token()
            if (self.ctx.settings.token and route == ("static", "index.html") and method in ("GET", "HEAD")
                    and "token=" in (parts.query or "")):
                return self._login(parts.query)
            if method not in allowed:
                raise HttpError(405, f"method {method[:20]} is not allowed on {path[:100]}; allowed: "
                                     f"{', '.join(allowed)}", headers={"Allow": ", ".join(allowed)})
            if method in ("GET", "HEAD", "DELETE") or route[0] == "cancel":
                if self._has_body():
                    self.close_connection = True  # an unexpected body is not read
            try:
                query = parse_qsl(parts.query, keep_blank_values=True, strict_parsing=bool(parts.query),
                                  max_num_fields=20)
            except ValueError as e:
                raise HttpError(400, f"malformed query string: {e}") from None
            kind, arg = route
            if method == "POST" and kind in ("jobs", "probe"):
                body = self._body = self._body_reader()
            else:
                self._conn.work()
            getattr(self, "h_" + kind)(arg, dict(query), body)
        except HttpError as e:
            if body is None and self._has_body():
                self.close_connection = True
                te = (self.headers.get("Transfer-Encoding") or "").strip().lower()
                cl = (self.headers.get("Content-Length") or "").strip()
                if te == "chunked":
                    body = BodyReader(self.rfile, None, True, 1 << 62, "", self._expired)
                elif cl.isdigit() and len(cl) <= 18 and len(self.headers.get_all("Content-Length") or ()) == 1:
                    body = BodyReader(self.rfile, int(cl), False, 1 << 62, "", self._expired)
            if body is not None and not body.complete:
                self.close_connection = True
            self._error(e)
            if body is not None and not body.complete:
                # read (and discard) a bounded amount so the client gets to read our answer
                # instead of a connection reset; nothing of it is stored
                self._drain(body)
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True
        except Exception as e:  # a bug: answer 500, keep serving
            import traceback
            sys.stderr.write(f"[anyact http] internal error on {self.command} {self.path[:200]}\n{traceback.format_exc()}")
            self.close_connection = True
            try:
                self._send_json(500, {"error": f"internal server error: {type(e).__name__}", "status": 500})
            except OSError:
                pass

    def _drain(self, body: BodyReader) -> None:
        if self._conn.expired:
            return
        try:
            self.connection.settimeout(2.0)
            body.drain(16 * 1024 * 1024)
        except OSError:
            pass

    def _expired(self) -> str | None:
        """Why the connection was cut ("timeout" / "evicted"), None while it is not."""
        return self._conn.expired

    def _presented_token(self) -> str | None:
        auth = self.headers.get("Authorization")
        if auth is not None:
            scheme, _, value = auth.strip().partition(" ")
            return value.strip() if scheme.lower() == "bearer" else ""
        for part in (self.headers.get("Cookie") or "").split(";"):
            k, _, v = part.strip().partition("=")
            if k == AUTH_COOKIE:
                return v
        return None

    def _check_token(self) -> None:
        got = self._presented_token()
        want = self.ctx.settings.token
        if got is None:
            raise HttpError(401, "this server needs a token: send 'Authorization: Bearer <token>' (the page: open "
                                 "/?token=<token> once)", headers={"WWW-Authenticate": 'Bearer realm="anyact"'})
        if not hmac.compare_digest(got.encode("utf-8", "replace"), want.encode()):
            raise HttpError(401, "the token is wrong", headers={"WWW-Authenticate": 'Bearer error="invalid_token"'})

    def _login(self, query: str) -> None:
        """``GET /?token=T``: a right token sets an HttpOnly, SameSite=Strict cookie (so the
        page's requests and download links carry it) and redirects to ``/`` (the token leaves
        the address bar)."""
        tok = dict(parse_qsl(query, keep_blank_values=True)).get("token", "")
        if not hmac.compare_digest(tok.encode("utf-8", "replace"), self.ctx.settings.token.encode()):
            raise HttpError(401, "the token is wrong", headers={"WWW-Authenticate": 'Bearer error="invalid_token"'})
        self._send(303, b"", "text/plain", {"Location": "/", "Set-Cookie": f"{AUTH_COOKIE}={tok}; Path=/; HttpOnly; "
                                                                           f"SameSite=Strict"})

    def _check_headers(self, method: str) -> None:
        """Refuse ambiguous framing, a Host this server does not answer to (DNS rebinding) and a
        state-changing request from another site's page (cross-site request forgery)."""
        for name in ("Content-Length", "Transfer-Encoding", "Host"):
            vals = self.headers.get_all(name) or []
            if len(vals) > 1:
                self.close_connection = True
                raise HttpError(400, f"the request has {len(vals)} {name} headers; send exactly one")
        s, ctx = self.ctx.settings, self.ctx
        host = self.headers.get("Host")
        if host is None:
            if self.request_version != "HTTP/1.0":
                raise HttpError(400, "the Host header is missing (HTTP/1.1 requires it)")
        else:
            hp = _split_host(host)
            if hp is None:
                raise HttpError(400, f"malformed Host header {host[:80]!r}")
            if not host_allowed(hp[0], ctx.bound_host, tuple(s.allow_hosts)):
                raise HttpError(421, f"this server does not answer to Host {host[:80]!r}: it serves "
                                     f"{ctx.bound_host} and loopback names (add a name with --allow-host)")
        if method in ("GET", "HEAD", "OPTIONS"):
            return
        origin = self.headers.get("Origin")
        if origin is None:
            return  # not a browser page's request (curl, scripts); browsers send Origin on POST/DELETE
        key = _origin_key(origin)
        own = None
        if host is not None and _split_host(host) is not None:
            h, port = _split_host(host)
            own = ("http", h, port or "80")
        allowed = {_origin_key(o) for o in s.allow_origins}
        if key is None or (key != own and key not in allowed):
            raise HttpError(403, f"cross-origin request refused: Origin {origin[:80]!r} is not this server's "
                                 f"own page (allow another origin with --allow-origin)", "Origin")

    def _route(self, path: str):
        if path == "/":
            return ("static", "index.html"), ("GET", "HEAD")
        if path.startswith("/static/"):
            name = path[len("/static/"):]
            return (("static", name) if name in STATIC_FILES else None), ("GET", "HEAD")
        if path == "/health":
            return ("health", None), ("GET", "HEAD")
        if path == "/api":
            return ("api", None), ("GET", "HEAD")
        if path in ("/jobs", "/jobs/"):
            return ("jobs", None), ("GET", "HEAD", "POST")
        if path == "/probe":
            return ("probe", None), ("POST",)
        m = re.fullmatch(r"/jobs/([^/]{1,200})(?:/([^/]{1,100}))?", path)
        if m:
            job, sub = m.group(1), m.group(2)
            if sub is None:
                return ("job", job), ("GET", "HEAD", "DELETE")
            if sub == "cancel":
                return ("cancel", job), ("POST",)
            if sub in DOWNLOADS:
                return ("download", (job, sub)), ("GET", "HEAD")
            return None, ()
        return None, ()

    # --- bodies ---------------------------------------------------------------------------
    def _body_reader(self) -> BodyReader:
        s = self.ctx.settings
        te = self.headers.get("Transfer-Encoding")
        cl = self.headers.get("Content-Length")
        limit = s.max_upload_bytes
        limit_text = f"{s.max_upload_mb:g} MB (--max-upload-mb)"
        if te is not None:
            if te.strip().lower() != "chunked":
                self.close_connection = True
                raise HttpError(400, f"Transfer-Encoding {te[:40]!r} is not supported (only chunked)")
            if cl is not None:
                self.close_connection = True
                raise HttpError(400, "give either Content-Length or Transfer-Encoding: chunked, not both")
            return BodyReader(self.rfile, None, True, limit, limit_text, self._expired, s.request_timeout)
        if cl is None:
            self.close_connection = True
            raise HttpError(411, "Content-Length is required (or Transfer-Encoding: chunked)")
        if not cl.strip().isdigit() or len(cl.strip()) > 18:
            self.close_connection = True
            raise HttpError(400, f"malformed Content-Length {cl[:40]!r}")
        n = int(cl)
        if n > limit:
            self.close_connection = True
            raise HttpError(413, f"the upload ({n} bytes) is larger than the server's limit of {limit_text}")
        return BodyReader(self.rfile, n, False, limit, limit_text, self._expired, s.request_timeout)

    def _content_type(self) -> tuple[str, str]:
        raw = self.headers.get("Content-Type")
        if not raw:
            raise HttpError(415, "Content-Type is missing: send multipart/form-data (or application/json "
                                 "for a text-only job)")
        try:
            main, _ = parse_header_params(raw)
        except ValueError as e:
            raise HttpError(400, f"malformed Content-Type header: {e}") from None
        return main, raw

    # --- endpoints ------------------------------------------------------------------------
    def h_static(self, name, query, body):
        data = (STATIC / name).read_bytes()
        self._send(200, data, STATIC_FILES[name], {
            "Content-Security-Policy": "default-src 'self'; media-src 'self' blob:; img-src 'self' blob: data:; "
                                       "style-src 'self'; script-src 'self'; connect-src 'self'"})

    def h_api(self, name, query, body):
        self._send(200, API_TEXT.read_bytes(), "text/plain; charset=utf-8")

    def h_health(self, arg, query, body):
        ctx = self.ctx
        workers = ctx.store.workers()
        notes = {}
        for w in workers:
            try:
                notes = json.loads(w["message"]) if w.get("message") else notes
            except ValueError:
                pass
        counts = ctx.store.counts()
        now = time.time()
        pool = ctx.pool
        stale_s = pool.stale_s if pool is not None else 10.0
        problems = []
        for w in workers:
            age = now - float(w["heartbeat"] or 0)
            w["heartbeat_age_s"] = round(age, 1)
            w["stalled"] = age > stale_s
            if w["stalled"]:
                problems.append(f"worker {w['id']}: no heartbeat for {age:.1f} s")
        ready = sum(1 for w in workers if w["state"] in ("idle", "busy") and not w["stalled"])
        configured = ctx.settings.workers
        if pool is not None and ready >= configured:
            pool.ever_ready = True
        if ready >= configured:
            status = "ok"
        elif pool is not None and pool.ever_ready:
            status = "degraded"
            problems.append(f"{ready} of {configured} worker(s) ready")
        else:
            status = "starting"
        s = ctx.settings
        self._send_json(200, {
            "status": status, "version": VERSION, "pid": os.getpid(),
            "uptime_s": round(now - ctx.started, 1), "problems": problems,
            "workers": {"configured": configured, "ready": ready,
                        "restarts": pool.restarts if pool else 0, "stall_kills": pool.stall_kills if pool else 0,
                        "list": [{"id": w["id"], "pid": w["pid"], "state": w["state"], "job": w["job"],
                                  "jobs_done": w["jobs_done"], "heartbeat_age_s": w["heartbeat_age_s"],
                                  "stalled": w["stalled"]} for w in workers],
                        "models": notes},
            "queue": {**counts, "max_queued": s.queue, "retry_after_s": _retry_after(ctx)},
            "connections": self.server.connection_counts(),
            "retention": ctx.janitor.summary() if ctx.janitor is not None else None,
            "limits": {"max_upload_mb": s.max_upload_mb, "max_video_seconds": s.max_seconds,
                       "job_timeout_s": s.job_timeout, "job_deadline_s": s.deadline_s,
                       "model_max_seconds": ctx.model_seconds, "model_min_seconds": ctx.model_min_seconds,
                       "max_text_bytes": V.MAX_TEXT_BYTES, "header_timeout_s": s.header_timeout,
                       "request_timeout_s": s.request_timeout, "max_connections": s.max_connections,
                       "max_client_connections": s.max_client_connections,
                       "worker_stall_timeout_s": s.worker_stall_timeout, "keep_days": s.keep_days,
                       "keep_mb": s.keep_mb},
        })

    def h_jobs(self, arg, query, body):
        if self.command == "POST":
            return self.h_submit(arg, query, body)
        unknown = sorted(set(query) - {"limit", "offset", "status"})
        if unknown:
            raise HttpError(400, f"unknown query parameter(s) {', '.join(map(repr, unknown))}; use limit, offset, status")
        limit = _qint(query, "limit", 20, 1, 200)
        offset = _qint(query, "offset", 0, 0, 10**9)
        status = query.get("status")
        if status is not None and status not in STATUSES:
            raise HttpError(400, f"status must be one of {', '.join(STATUSES)}, got {status[:40]!r}", "status")
        rows, total = self.ctx.store.list(limit, offset, status)
        nxt = offset + len(rows) if offset + len(rows) < total else None
        self._send_json(200, {"jobs": [job_view(r, brief=True) for r in rows], "total": total, "limit": limit,
                              "offset": offset, "next_offset": nxt})

    def _job(self, job_id: str) -> dict:
        if not JOB_ID.match(job_id):
            raise HttpError(404, f"no job {job_id[:60]!r}: job ids are 32 lower-case hex characters")
        row = self.ctx.store.get(job_id)
        if row is None:
            raise HttpError(404, f"no job {job_id!r} on this server")
        return row

    def h_job(self, job_id, query, body):
        if self.command == "DELETE":
            return self.h_delete(job_id, query, body)
        self._send_json(200, job_view(self._job(job_id)))

    def h_delete(self, job_id, query, body):
        """DELETE /jobs/{id}: cancel a queued or running job; delete a finished one (its row and
        files)."""
        row = self._job(job_id)
        if row["status"] not in ("queued", "running"):
            if not self.ctx.store.delete_finished(job_id):
                row = self._job(job_id)  # it changed meanwhile
                raise HttpError(409, f"job {job_id} is {row['status']}: it cannot be deleted now")
            shutil.rmtree(self.ctx.data / "jobs" / job_id, ignore_errors=True)
            if self.ctx.janitor is not None:
                self.ctx.janitor.forget(job_id)
            self._send_json(200, {"id": job_id, "status": "deleted", "was": row["status"]})
            return
        self.h_cancel(job_id, query, body)

    def h_cancel(self, job_id, query, body):
        row = self._job(job_id)
        out = self.ctx.store.cancel(job_id)
        if out is None:
            raise HttpError(404, f"no job {job_id!r} on this server")
        before, after = out
        if after != "cancelled" or before == "cancelled":
            raise HttpError(409, f"job {job_id} is already {before}: nothing to cancel (DELETE /jobs/{job_id} "
                                 f"deletes it)")
        self._send_json(200, job_view(self.ctx.store.get(job_id) or row))

    def h_download(self, arg, query, body):
        job_id, name = arg
        row = self._job(job_id)
        job_dir = self.ctx.data / "jobs" / job_id
        path = job_dir / name
        if name == "cue.npz" and not path.is_file() and "cue" in row["spec"].get("inputs", {}):
            path = job_dir / "input" / "cue.npz"  # the uploaded cue
        elif row["status"] != "done":
            msg = f"job {job_id} is {row['status']}"
            if row["status"] in ("queued", "running"):
                raise HttpError(409, f"{msg}: {name} is not ready yet (poll GET /jobs/{job_id})")
            raise HttpError(409, f"{msg}: there is no {name}" + (f" ({row['message']})" if row.get("message") else ""))
        if not path.is_file():
            files = (row.get("result") or {}).get("files", [])
            hint = {"cue.npz": "only video and cue jobs have a cue",
                    "result.bvh": "the result file is missing on disk"}.get(name, "a preview was not rendered "
                                                                                  "(options.preview) or is unavailable")
            raise HttpError(404, f"job {job_id} has no {name}: {hint}; it has {', '.join(files) or 'no files'}")
        self._send_file(path, DOWNLOADS[name], f"anyact-{job_id[:8]}-{name}")

    def _send_file(self, path: Path, ctype: str, download_name: str) -> None:
        size = path.stat().st_size
        start, end, status = 0, size - 1, 200
        rng = self.headers.get("Range")
        headers = {"Accept-Ranges": "bytes", "Content-Disposition": f'attachment; filename="{download_name}"'}
        if ctype.startswith(("video/", "image/")):
            headers["Content-Disposition"] = f'inline; filename="{download_name}"'
        if rng:
            m = re.fullmatch(r"bytes=(\d{0,18})-(\d{0,18})", rng.strip())
            if not m or (not m.group(1) and not m.group(2)):
                raise HttpError(416, f"unsupported Range {rng[:60]!r} (one 'bytes=a-b' range)",
                                headers={"Content-Range": f"bytes */{size}"})
            if m.group(1):
                start = int(m.group(1))
                end = min(int(m.group(2)), size - 1) if m.group(2) else size - 1
            else:
                start, end = max(0, size - int(m.group(2))), size - 1
            if start > end or start >= size:
                raise HttpError(416, f"Range {rng[:60]!r} is outside the file ({size} bytes)",
                                headers={"Content-Range": f"bytes */{size}"})
            status = 206
            headers["Content-Range"] = f"bytes {start}-{end}/{size}"
        n = end - start + 1
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(n))
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in headers.items():
            self.send_header(k, v)
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if self.command == "HEAD":
            return
        with open(path, "rb") as f:
            f.seek(start)
            while n > 0:
                chunk = f.read(min(n, 256 * 1024))
                if not chunk:
                    break
                self.wfile.write(chunk)
                n -= len(chunk)

    # --- submission -----------------------------------------------------------------------
    def h_probe(self, arg, query, body: BodyReader):
        ctype, raw = self._content_type()
        if ctype != "multipart/form-data":
            raise HttpError(415, f"POST /probe takes multipart/form-data with a 'video' file, got {ctype!r}")
        tmp = self._tmpdir()
        try:
            parts = parse_multipart(body, boundary_of(raw), {"video": FieldRule(True, body.limit, "upload")},
                                    tmp, V.check_filename)
            self._conn.work()
            part = parts.get("video")
            if part is None or part.size == 0:
                raise HttpError(400, "POST /probe needs a non-empty 'video' file", "video")
            target = tmp / V.video_file_name(part.filename)
            os.replace(part.path, target)
            label = f"video {part.filename!r}" if part.filename else "video"
            with self._validation_slot():
                info = V.check_video(target, label, self.ctx.settings.max_seconds, self.ctx.model_seconds)
            d = info.to_dict()
            d.pop("path", None)
            d["bytes"] = part.size
            self._send_json(200, d)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def _tmpdir(self) -> Path:
        tmp = self.ctx.data / "tmp" / uuid.uuid4().hex
        tmp.mkdir(parents=True)
        return tmp

    def _validation_slot(self):
        sem = self.ctx.validation

        class _Slot:
            def __enter__(self_):
                if not sem.acquire(timeout=30):
                    raise HttpError(503, "the server is busy checking other uploads; retry shortly",
                                    headers={"Retry-After": "2"})

            def __exit__(self_, *exc):
                sem.release()
        return _Slot()

    def _queue_full(self) -> HttpError:
        ra = _retry_after(self.ctx)
        return HttpError(429, f"the job queue is full ({self.ctx.settings.queue} jobs waiting, --queue); "
                              f"retry after about {ra} s", headers={"Retry-After": str(ra)})

    def h_submit(self, arg, query, body: BodyReader):
        ctx = self.ctx
        ctype, raw = self._content_type()
        if ctype not in ("multipart/form-data", "application/json"):
            raise HttpError(415, f"POST /jobs takes multipart/form-data (fields video or cue, text, keypoints, "
                                 f"options) or application/json ({{\"text\": ..., \"options\": {{...}}}}); "
                                 f"got Content-Type {ctype[:60]!r}")
        if query:
            raise HttpError(400, "POST /jobs takes no query parameters: put them in the form's 'options' JSON")
        if ctx.store.count("queued") >= ctx.settings.queue:
            raise self._queue_full()
        tmp = self._tmpdir()
        try:
            if ctype == "application/json":
                raw_json = body.read_all(V.MAX_OPTIONS_BYTES + V.MAX_TEXT_BYTES * 8, "the JSON body")
                self._conn.work()
                obj = V.parse_json(raw_json, "the JSON body", field="")
                if not isinstance(obj, dict):
                    raise HttpError(400, f"the JSON body must be an object {{\"text\": ..., \"options\": {{...}}}}, "
                                         f"got {type(obj).__name__}")
                extra = sorted(set(obj) - {"text", "options"})
                if extra:
                    raise HttpError(400, f"unknown key(s) {', '.join(map(repr, extra))} in the JSON body; a JSON "
                                         f"job has 'text' and 'options' (uploads need multipart/form-data)")
                text_raw, options_obj, parts = obj.get("text"), obj.get("options"), {}
                if text_raw is not None and not isinstance(text_raw, str):
                    raise HttpError(400, f"text must be a string, got {type(text_raw).__name__}", "text")
            else:
                rules = {"video": FieldRule(True, body.limit, "video.upload"),
                         "cue": FieldRule(True, body.limit, "cue.npz"),
                         "keypoints": FieldRule(False, V.MAX_KEYPOINT_BYTES),
                         "text": FieldRule(False, V.MAX_TEXT_BYTES),
                         "options": FieldRule(False, V.MAX_OPTIONS_BYTES)}
                parts = parse_multipart(body, boundary_of(raw), rules, tmp, V.check_filename)
                self._conn.work()
                # an empty file input (no file chosen) arrives as filename="" and no bytes
                for name in ("video", "cue"):
                    p = parts.get(name)
                    if p is not None and p.size == 0 and not p.filename:
                        os.unlink(p.path)
                        del parts[name]
                text_raw = bytes(parts["text"].data) if "text" in parts else None
                options_obj = None
                if "options" in parts and parts["options"].data.strip():
                    options_obj = V.parse_json(bytes(parts["options"].data), "options")
            spec = self._validate(parts, text_raw, options_obj, tmp)
            job_id = uuid.uuid4().hex
            job_dir = ctx.data / "jobs" / job_id
            for p in tmp.iterdir():
                with open(p, "rb") as f:
                    os.fsync(f.fileno())
            job_dir.mkdir(parents=True)
            os.replace(tmp, job_dir / "input")
            fsync_dir(job_dir)
            fsync_dir(job_dir.parent)
            if not ctx.store.submit(job_id, spec, ctx.settings.queue):
                shutil.rmtree(job_dir, ignore_errors=True)
                raise self._queue_full()
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        self._send_json(202, {"id": job_id, "status": "queued", "url": f"/jobs/{job_id}"},
                        {"Location": f"/jobs/{job_id}"})

    def _validate(self, parts: dict, text_raw, options_obj, tmp: Path) -> dict:
        ctx = self.ctx
        text = V.check_text(text_raw)
        options = V.check_options(options_obj, ctx.model_seconds, ctx.model_min_seconds)
        inputs: dict = {}
        video, cue = parts.get("video"), parts.get("cue")
        if video is not None and cue is not None:
            raise HttpError(400, "give either a video or a cue, not both", "video")
        kp_part = parts.get("keypoints")
        if kp_part is not None and video is None:
            raise HttpError(400, "keypoints were given without a video: they are clicked on a video's frames",
                            "keypoints")
        if video is None and cue is None:
            if text is None:
                raise HttpError(400, "nothing to do: give a 'text' prompt, and/or a 'video' file or a 'cue' .npz",
                                "text")
            for k in ("stride", "allow_sparse"):
                if k in options:
                    raise HttpError(400, f"options.{k} only applies to a video job", f"options.{k}")
            for k, off in (("refine", 0.0), ("candidates", 1)):
                if options.get(k, off) != off:
                    raise HttpError(400, f"options.{k} needs a video or a cue: it fits the motion to the cue",
                                    f"options.{k}")
        else:
            if "seconds" in options:
                raise HttpError(400, "options.seconds cannot be used with a video or a cue: its length sets the "
                                     "motion's", "options.seconds")
            for k in ("stride", "allow_sparse"):
                if cue is not None and k in options:
                    raise HttpError(400, f"options.{k} only applies to a video job", f"options.{k}")
        with self._validation_slot():
            if video is not None:
                if video.size == 0:
                    raise HttpError(400, f"video {video.filename or ''!r} is empty (0 bytes), not a video", "video")
                target = tmp / V.video_file_name(video.filename)
                os.replace(video.path, target)
                label = f"video {video.filename!r}" if video.filename else "video"
                info = V.check_video(target, label, ctx.settings.max_seconds, ctx.model_seconds)
                stride = options.get("stride", 1)
                if stride > info.frame_count:
                    raise HttpError(400, f"options.stride {stride} is larger than the video's {info.frame_count} "
                                         f"frames", "options.stride")
                d = info.to_dict()
                d.pop("path", None)
                inputs["video"] = {"file": target.name, "name": _display_name(video.filename),
                                   "bytes": video.size, "info": d}
                if kp_part is not None:
                    kp = V.parse_json(bytes(kp_part.data), "keypoints")
                    V.check_keypoints(kp, info)
                    (tmp / "keypoints.json").write_text(json.dumps(kp))
                    inputs["keypoints"] = {"keyframes": len(kp.get("keyframes", [kp]))
                                           if isinstance(kp.get("keyframes", None), list) else 1}
            if cue is not None:
                if cue.size == 0:
                    raise HttpError(400, "cue file is empty (0 bytes), not a cue .npz", "cue")
                label = f"cue {cue.filename!r}" if cue.filename else "cue"
                c = V.check_cue(cue.path, label, ctx.model_seconds)
                inputs["cue"] = {"file": "cue.npz", "name": _display_name(cue.filename), "bytes": cue.size,
                                 "frames": int(c.num_frames), "fps": float(c.fps), "size": [int(v) for v in c.size]}
        return {"text": text, "options": options, "inputs": inputs, "submitted": time.time()}


def _display_name(name: str | None) -> str | None:
    return name[:120] if name else None


def _qint(query: dict, name: str, default: int, lo: int, hi: int) -> int:
    if name not in query:
        return default
    v = query[name]
    if not re.fullmatch(r"\d{1,10}", v or ""):
        raise HttpError(400, f"{name} must be an integer in [{lo}, {hi}], got {v[:40]!r}", name)
    n = int(v)
    if not lo <= n <= hi:
        raise HttpError(400, f"{name} must be an integer in [{lo}, {hi}], got {n}", name)
    return n


def job_view(row: dict, brief: bool = False) -> dict:
    spec = row.get("spec") or {}
    jid = row["id"]
    files = {}
    result = row.get("result") or {}
    if row["status"] == "done":
        for name in result.get("files", []):
            files[name] = f"/jobs/{jid}/{name}"
    if "cue" in spec.get("inputs", {}):
        files.setdefault("cue.npz", f"/jobs/{jid}/cue.npz")
    text = spec.get("text")
    out = {"id": jid, "status": row["status"], "stage": row.get("stage"),
           "progress": round(float(row.get("progress") or 0), 3), "message": row.get("message"),
           "created": row.get("created"), "finished": row.get("finished"), "url": f"/jobs/{jid}"}
    if brief:
        out["text"] = text[:80] if text else None
        out["inputs"] = sorted(spec.get("inputs", {}))
        return out
    out.update({"started": row.get("started"), "attempts": row.get("attempts"),
                "warnings": row.get("warnings") or [], "timings": row.get("timings") or {},
                "text": text, "options": spec.get("options", {}), "inputs": spec.get("inputs", {}),
                "result": {k: v for k, v in result.items() if k != "files"} or None, "files": files})
    if row["status"] in ("queued", "running"):
        out["elapsed_s"] = round(time.time() - float(row.get("created") or time.time()), 3)
    return out


# ----------------------------------------------------------------------------------------------
# lifecycle
# ----------------------------------------------------------------------------------------------

def _lock(data: Path):
    f = open(data / "server.lock", "a+")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise RuntimeError(f"another anyact server is already using {data} (server.lock is held)") from None
    return f


def _recover(data: Path, store: JobStore) -> dict:
    """At start: re-queue what was running, drop half-received uploads and orphan job folders."""
    requeued = store.requeue_all_running()
    shutil.rmtree(data / "tmp", ignore_errors=True)
    (data / "tmp").mkdir()
    ids = store.all_ids()
    orphans = 0
    for d in (data / "jobs").iterdir():
        if d.name not in ids:  # moved into place but never inserted (crash in between)
            shutil.rmtree(d, ignore_errors=True)
            orphans += 1
        else:
            shutil.rmtree(d / "work", ignore_errors=True)
    return {"requeued": len(requeued), "orphans_removed": orphans}


def serve(settings: Settings, ready: threading.Event | None = None, stop: threading.Event | None = None) -> int:
    """Run the server until SIGINT/SIGTERM (or ``stop`` is set). Returns an exit code."""
    settings.check()
    data = Path(settings.data).resolve()
    (data / "jobs").mkdir(parents=True, exist_ok=True)
    lock = _lock(data)
    store = JobStore.create(data / "jobs.db")
    recovered = _recover(data, store)
    ctx = ServerContext(settings, data, store, None)
    try:
        httpd = AnyActHTTPServer((settings.host, settings.port), ctx)
    except OSError as e:
        lock.close()
        raise RuntimeError(f"cannot listen on {settings.host}:{settings.port}: {e.strerror or e}") from None
    pool = WorkerPool(data, settings.workers, store, job_timeout=settings.job_timeout,
                      max_seconds=settings.max_seconds, verbose=settings.verbose,
                      stall_timeout=settings.worker_stall_timeout, job_deadline=settings.deadline_s)
    ctx.pool = pool
    pool.start()
    janitor = Janitor(data, store, keep_days=settings.keep_days, keep_mb=settings.keep_mb)
    ctx.janitor = janitor
    janitor.start()
    host, port = httpd.server_address[:2]
    url = f"http://{host}:{port}/"
    # the token itself never goes to disk: server.json says only whether one is required
    (data / "server.json").write_text(json.dumps({**asdict(settings), "token": bool(settings.token), "url": url,
                                                  "host": host, "port": port, "pid": os.getpid()}))
    print(f"anyact serve: listening on {url} (data {data}, {settings.workers} worker(s), "
          f"requeued {recovered['requeued']} job(s))", flush=True)
    if settings.token:
        print("anyact serve: bearer-token authentication is on (Authorization: Bearer <token>; the page: "
              f"{url}?token=<token>)", flush=True)
    stop = stop or threading.Event()
    installed = []
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            installed.append((sig, signal.signal(sig, lambda *a: stop.set())))
    t = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.25}, daemon=True, name="http")
    t.start()
    if ready is not None:
        ready.set()
    try:
        while not stop.wait(0.5):
            pass
    finally:
        print("anyact serve: stopping", flush=True)
        httpd.shutdown()
        httpd.server_close()
        janitor.stop()
        pool.stop()
        try:
            (data / "server.json").unlink()
        except OSError:
            pass
        store.close()
        lock.close()
        for sig, old in installed:
            signal.signal(sig, old)
    return 0
