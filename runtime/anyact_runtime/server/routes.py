"""The endpoints of ``anyact serve`` (Starlette routes; see ``api.txt``, ``GET /api``): the routes
table (:data:`ROUTES`), and here the page, its static files, the API text and health; the job
endpoints (listing, status, cancel, delete, downloads, submission, probing) are :mod:`.job_routes`.
"""
from __future__ import annotations

import hmac
import json
import os
import re
import time
from pathlib import Path

from starlette.concurrency import run_in_threadpool
from starlette.convertors import Convertor, register_url_convertor
from starlette.requests import Request
from starlette.responses import Response
from starlette.routing import Route

from . import validate as V
from .errors import HttpError
from .job_routes import DOWNLOADS, cancel, download, job, jobs, probe
from .responses import BASE_HEADERS, context_of, jresp, query_of, retry_after
from .settings import ServerContext

STATIC = Path(__file__).resolve().parent / "static"
STATIC_FILES = {"index.html": "text/html; charset=utf-8", "app.js": "text/javascript; charset=utf-8",
                "style.css": "text/css; charset=utf-8"}
API_TEXT = Path(__file__).resolve().parent / "api.txt"
AUTH_COOKIE = "anyact_token"
VERSION = "0.1.0"
CSP = ("default-src 'self'; media-src 'self' blob:; img-src 'self' blob: data:; style-src 'self'; "
       "script-src 'self'; connect-src 'self'")


class _Names(Convertor):
    """A path segment that is one of a fixed set of names (so other names fall through to 404)."""

    def __init__(self, names):
        self.regex = "|".join(re.escape(n) for n in names)

    def convert(self, value: str) -> str:
        return value

    def to_string(self, value: str) -> str:
        return value


register_url_convertor("anyact_download", _Names(DOWNLOADS))
register_url_convertor("anyact_static", _Names(STATIC_FILES))

# ----------------------------------------------------------------------------------------------
# the page, the API text, health
# ----------------------------------------------------------------------------------------------

def index(request: Request) -> Response:
    ctx = context_of(request)
    if ctx.settings.token and "token=" in request.scope.get("query_string", b"").decode("latin-1"):
        return _login(ctx, request)
    return static_file("index.html")


def static(request: Request) -> Response:
    return static_file(request.path_params["name"])


def static_file(name: str) -> Response:
    return Response((STATIC / name).read_bytes(), 200, {**BASE_HEADERS, "Content-Security-Policy": CSP},
                    media_type=STATIC_FILES[name])


def _login(ctx: ServerContext, request: Request) -> Response:
    """``GET /?token=T``: a right token sets an HttpOnly, SameSite=Strict cookie (so the page's
    requests and download links carry it) and redirects to ``/`` (the token leaves the address
    bar)."""
    tok = query_of(request).get("token", "")
    if not hmac.compare_digest(tok.encode("utf-8", "replace"), ctx.settings.token.encode()):
        raise HttpError(401, "the token is wrong", headers={"WWW-Authenticate": 'Bearer error="invalid_token"'})
    return Response(b"", 303, {**BASE_HEADERS, "Location": "/",
                               "Set-Cookie": f"{AUTH_COOKIE}={tok}; Path=/; HttpOnly; SameSite=Strict"},
                    media_type="text/plain")


def api(request: Request) -> Response:
    return Response(API_TEXT.read_bytes(), 200, BASE_HEADERS, media_type="text/plain; charset=utf-8")


async def health(request: Request) -> Response:
    ctx = context_of(request)
    conns = ctx.guard.counts() if ctx.guard is not None else None  # on the event loop, where they change
    return await run_in_threadpool(_health, ctx, conns)


def _health(ctx: ServerContext, conns) -> Response:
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
    return jresp(200, {
        "status": status, "version": VERSION, "pid": os.getpid(),
        "uptime_s": round(now - ctx.started, 1), "problems": problems,
        "workers": {"configured": configured, "ready": ready,
                    "restarts": pool.restarts if pool else 0, "stall_kills": pool.stall_kills if pool else 0,
                    "recycled": pool.recycled if pool else 0,
                    "list": [{"id": w["id"], "pid": w["pid"], "state": w["state"], "job": w["job"],
                              "jobs_done": w["jobs_done"], "heartbeat_age_s": w["heartbeat_age_s"],
                              "stalled": w["stalled"]} for w in workers],
                    "models": notes},
        "queue": {**counts, "max_queued": s.queue, "retry_after_s": retry_after(ctx)},
        "connections": conns,
        "retention": ctx.janitor.summary() if ctx.janitor is not None else None,
        "limits": {"max_upload_mb": s.max_upload_mb, "max_video_seconds": s.max_seconds,
                   "job_timeout_s": s.job_timeout, "job_deadline_s": s.deadline_s,
                   "model_max_seconds": ctx.model_seconds, "model_min_seconds": ctx.model_min_seconds,
                   "max_text_bytes": V.MAX_TEXT_BYTES, "header_timeout_s": s.header_timeout,
                   "request_timeout_s": s.request_timeout, "max_connections": s.max_connections,
                   "max_client_connections": s.max_client_connections,
                   "worker_stall_timeout_s": s.worker_stall_timeout, "worker_max_rss_mb": s.worker_max_rss_mb,
                   "keep_days": s.keep_days,
                   "keep_mb": s.keep_mb},
    })


ROUTES = [
    Route("/", index, methods=["GET"]),
    Route("/static/{name:anyact_static}", static, methods=["GET"]),
    Route("/health", health, methods=["GET"]),
    Route("/api", api, methods=["GET"]),
    Route("/jobs", jobs, methods=["GET", "POST"]),
    Route("/jobs/", jobs, methods=["GET", "POST"]),
    Route("/probe", probe, methods=["POST"]),
    Route("/jobs/{job_id}", job, methods=["GET", "DELETE"]),
    Route("/jobs/{job_id}/cancel", cancel, methods=["POST"]),
    Route("/jobs/{job_id}/{name:anyact_download}", download, methods=["GET"]),
]
