"""``anyact serve`` on an ASGI stack: a Starlette app (:mod:`.routes`, :mod:`.job_routes`) served
by uvicorn with the connection guard of :mod:`.guard`, plus the lifecycle (data directory lock,
recovery, worker pool, retention, graceful stop).

Every request first passes :class:`Checks` (Host against the bound address, Origin on
state-changing requests, the bearer token); every error is JSON ``{"error", "status", "field"}``.
The job store (SQLite, WAL) and the worker processes are the same as before the move to ASGI.
Needs the ``[server]`` extra (starlette, uvicorn, python-multipart).
"""
from __future__ import annotations

import asyncio
import contextlib
import fcntl
import hmac
import json
import os
import shutil
import signal
import socket
import sys
import threading
import traceback
from dataclasses import asdict
from pathlib import Path

import uvicorn
from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.requests import Request

from .errors import HttpError
from .guard import MAX_HEAD_BYTES, Guard, protocol_class
from .jobs import JobStore
from .pool import WorkerPool
from .responses import jresp
from .retention import Janitor
from .routes import AUTH_COOKIE, ROUTES, VERSION
from .settings import ServerContext, Settings, host_allowed, is_loopback_host, origin_key, retry_after_seconds, split_host  # noqa: F401
from .uploads import Body, header

OPEN_PREFIXES = ("/static/",)
OPEN_PATHS = ("/", "/api", "/health")  # served without the token: the page, its assets, the API text, health


# ----------------------------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------------------------

async def error_response(scope, receive, settings, e: HttpError, body: Body | None = None):
    """The JSON answer to ``e``. A request body not read yet is drained first (bounded), so the
    client reads the answer rather than a reset; one that is still incomplete closes the
    connection."""
    if body is None and (header(scope, b"content-length") not in (None, "0") or header(scope, b"transfer-encoding")):
        try:
            body = Body(scope, receive, settings)
        except HttpError:
            body = None
    headers = dict(e.headers)
    if body is not None:
        await body.drain()
        if not body.complete:
            headers["Connection"] = "close"
    obj = {"error": e.message, "status": e.status}
    if e.field:
        obj["field"] = e.field
    return jresp(e.status, obj, headers)


async def on_http_error(request: Request, e: HttpError):
    return await error_response(request.scope, request.receive, request.app.state.ctx.settings, e,
                                getattr(request.state, "body", None))


async def on_starlette_error(request: Request, e: HTTPException):
    """Starlette's routing errors (no route: 404, wrong method: 405) in our words."""
    path = request.scope["path"][:100]
    if e.status_code == 405:
        allowed = (e.headers or {}).get("Allow", "")
        err = HttpError(405, f"method {request.method[:20]} is not allowed on {path}; allowed: {allowed}",
                        headers={"Allow": allowed})
    elif e.status_code == 404:
        err = HttpError(404, f"no such endpoint {path!r}; GET /api describes the API")
    else:
        err = HttpError(e.status_code, str(e.detail), headers=dict(e.headers or {}))
    return await on_http_error(request, err)


async def on_crash(request: Request, e: Exception):
    sys.stderr.write(f"[anyact http] internal error on {request.method} {request.scope['path'][:200]}\n"
                     f"{traceback.format_exc()}")
    return jresp(500, {"error": f"internal server error: {type(e).__name__}", "status": 500}, {"Connection": "close"})


# ----------------------------------------------------------------------------------------------
# Host, Origin, token
# ----------------------------------------------------------------------------------------------

class Checks:
    """ASGI middleware in front of the routes: refuse a Host this server does not answer to (DNS
    rebinding: 421), a state-changing request from another site's page (cross-site request
    forgery: 403) and, with a token configured, a request without it (401). Routing uses the path
    as sent (a ``%2F`` stays inside its segment)."""

    def __init__(self, app, ctx: ServerContext):
        self.app, self.ctx = app, ctx

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        raw = scope.get("raw_path")
        if raw:
            scope["path"] = raw.decode("latin-1")
        try:
            self.check(scope)
        except HttpError as e:
            resp = await error_response(scope, receive, self.ctx.settings, e)
            return await resp(scope, receive, send)
        return await self.app(scope, receive, send)

    def check(self, scope) -> None:
        s, ctx = self.ctx.settings, self.ctx
        host = header(scope, b"host")
        if host is not None:
            hp = split_host(host)
            if hp is None:
                raise HttpError(400, f"malformed Host header {host[:80]!r}")
            if not host_allowed(hp[0], ctx.bound_host, tuple(s.allow_hosts)):
                raise HttpError(421, f"this server does not answer to Host {host[:80]!r}: it serves "
                                     f"{ctx.bound_host} and loopback names (add a name with --allow-host)")
        if scope["method"] not in ("GET", "HEAD", "OPTIONS"):
            origin = header(scope, b"origin")
            if origin is not None:  # browsers send Origin on POST/DELETE; curl and scripts do not
                key = origin_key(origin)
                own = None
                if host is not None and split_host(host) is not None:
                    h, port = split_host(host)
                    own = ("http", h, port or "80")
                allowed = {origin_key(o) for o in s.allow_origins}
                if key is None or (key != own and key not in allowed):
                    raise HttpError(403, f"cross-origin request refused: Origin {origin[:80]!r} is not this "
                                         f"server's own page (allow another origin with --allow-origin)", "Origin")
        path = scope["path"]
        if s.token and path not in OPEN_PATHS and not path.startswith(OPEN_PREFIXES):
            self.check_token(scope)

    def check_token(self, scope) -> None:
        got = None
        auth = header(scope, b"authorization")
        if auth is not None:
            kind, _, value = auth.strip().partition(" ")
            got = value.strip() if kind.lower() == "bearer" else ""
        else:
            for part in (header(scope, b"cookie") or "").split(";"):
                k, _, v = part.strip().partition("=")
                if k == AUTH_COOKIE:
                    got = v
        if got is None:
            raise HttpError(401, "this server needs a token: send 'Authorization: Bearer <token>' (the page: open "
                                 "/?token=<token> once)", headers={"WWW-Authenticate": 'Bearer realm="anyact"'})
        if not hmac.compare_digest(got.encode("utf-8", "replace"), self.ctx.settings.token.encode()):
            raise HttpError(401, "the token is wrong", headers={"WWW-Authenticate": 'Bearer error="invalid_token"'})


def create_app(ctx: ServerContext):
    """The ASGI app: the routes behind :class:`Checks`, every error as JSON."""
    app = Starlette(routes=ROUTES, exception_handlers={HttpError: on_http_error, HTTPException: on_starlette_error,
                                                       Exception: on_crash})
    app.state.ctx = ctx
    return Checks(app, ctx)


# ----------------------------------------------------------------------------------------------
# lifecycle
# ----------------------------------------------------------------------------------------------

class _Server(uvicorn.Server):
    """uvicorn's server without its signal capture (it re-raises SIGTERM after the shutdown,
    which would end the process with -15 instead of our exit 0); :func:`serve` sets
    ``should_exit`` itself."""

    @contextlib.contextmanager
    def capture_signals(self):
        yield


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


def _listen(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host.strip("[]"), port))
        sock.listen(256)
    except OSError as e:
        sock.close()
        raise RuntimeError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
    sock.setblocking(False)
    return sock


def uvicorn_config(app, settings: Settings, guard: Guard) -> uvicorn.Config:
    """What uvicorn itself enforces: the keep-alive idle time, the request head size, a backstop on
    connections and tasks, the graceful-stop wait."""
    return uvicorn.Config(app, http=protocol_class(guard), ws="none", lifespan="off", loop="asyncio",
                          interface="asgi3", timeout_keep_alive=max(1, int(round(settings.header_timeout))),
                          h11_max_incomplete_event_size=MAX_HEAD_BYTES,
                          limit_concurrency=2 * settings.max_connections, backlog=256,
                          timeout_graceful_shutdown=5, access_log=settings.verbose,
                          log_level="info" if settings.verbose else "warning", server_header=False,
                          headers=[("Server", f"anyact/{VERSION}")])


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
        sock = _listen(settings.host, settings.port)
    except RuntimeError:
        lock.close()
        raise
    pool = WorkerPool(data, settings.workers, store, job_timeout=settings.job_timeout,
                      max_seconds=settings.max_seconds, verbose=settings.verbose,
                      stall_timeout=settings.worker_stall_timeout, job_deadline=settings.deadline_s,
                      max_rss_mb=settings.worker_max_rss_mb)
    ctx.pool = pool
    pool.start()
    janitor = Janitor(data, store, keep_days=settings.keep_days, keep_mb=settings.keep_mb)
    ctx.janitor = janitor
    janitor.start()
    ctx.guard = guard = Guard(settings)
    server = _Server(uvicorn_config(create_app(ctx), settings, guard))
    host, port = sock.getsockname()[:2]
    url = f"http://{host}:{port}/"
    # the token itself never goes to disk: server.json says only whether one is required
    (data / "server.json").write_text(json.dumps({**asdict(settings), "token": bool(settings.token), "url": url,
                                                  "host": host, "port": port, "pid": os.getpid()}))
    print(f"anyact serve: listening on {url} (data {data}, {settings.workers} worker(s), "
          f"requeued {recovered['requeued']} job(s))", flush=True)
    if settings.token:
        print("anyact serve: bearer-token authentication is on (Authorization: Bearer <token>; the page: "
              f"{url}?token=<token>)", flush=True)

    def _exit(*_a):
        server.should_exit = True

    installed = []
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            installed.append((sig, signal.signal(sig, _exit)))
    if stop is not None:
        threading.Thread(target=lambda: (stop.wait(), _exit()), daemon=True, name="stop").start()
    if ready is not None:
        ready.set()
    try:
        asyncio.run(server.serve(sockets=[sock]))
    finally:
        print("anyact serve: stopping", flush=True)
        sock.close()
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
