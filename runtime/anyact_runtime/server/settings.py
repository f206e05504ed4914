"""The server's settings (one :class:`Settings` per run, checked at start) and context, the Host
and Origin rules, and the ``Retry-After`` estimate. No HTTP library is needed here."""
from __future__ import annotations

import ipaddress
import math
import os
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from . import validate as V
from .errors import HttpError
from .jobs import JobStore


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
    worker_max_rss_mb: float = 1024.0   # a worker above this RSS after a job is recycled (0: never)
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
        for name in ("keep_days", "keep_mb", "worker_max_rss_mb"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        for o in self.allow_origins:
            if origin_key(o) is None:
                raise ValueError(f"--allow-origin takes scheme://host[:port], got {o!r}")
        if self.token is not None and (len(self.token) < 16 or any(c.isspace() for c in self.token)):
            raise ValueError("the token (--token-file / ANYACT_SERVER_TOKEN) must be at least 16 characters without "
                             "spaces")
        if not is_loopback_host(self.host) and not self.token:
            raise ValueError(f"binding {self.host!r} (beyond loopback) needs a bearer token: --token-file PATH or "
                             f"ANYACT_SERVER_TOKEN (clients send 'Authorization: Bearer <token>')")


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


LOOPBACK_NAMES = ("localhost", "localhost.localdomain", "ip6-localhost", "ip6-loopback")


def is_loopback_host(host: str) -> bool:
    if host.lower() in LOOPBACK_NAMES:
        return True
    ip = _ip(host.strip("[]"))
    return ip is not None and ip.is_loopback


def split_host(value: str) -> tuple[str, str | None] | None:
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


def origin_key(origin: str) -> tuple[str, str, str] | None:
    try:
        u = urlsplit(origin.strip())
    except ValueError:
        return None
    if u.scheme not in ("http", "https") or not u.netloc or u.path not in ("", "/") or u.query or "@" in u.netloc:
        return None
    hp = split_host(u.netloc)
    if hp is None:
        return None
    port = hp[1] or ("443" if u.scheme == "https" else "80")
    return u.scheme, hp[0], port


class ServerContext:
    def __init__(self, settings, data: Path, store, pool):
        self.settings, self.data, self.store, self.pool = settings, data, store, pool
        self.started = time.time()
        self.validation = threading.BoundedSemaphore(2)  # uploads validated at once
        self.model_seconds = V.model_max_seconds()
        self.model_min_seconds = V.model_min_seconds()
        self.bound_host = settings.host
        self.janitor = None
        self.guard = None


class validation_slot:
    def __init__(self, ctx: ServerContext):
        self.sem = ctx.validation

    def __enter__(self):
        if not self.sem.acquire(timeout=30):
            raise HttpError(503, "the server is busy checking other uploads; retry shortly",
                            headers={"Retry-After": "2"})

    def __exit__(self, *exc):
        self.sem.release()


def tmpdir(ctx: ServerContext) -> Path:
    tmp = ctx.data / "tmp" / uuid.uuid4().hex
    tmp.mkdir(parents=True)
    return tmp
