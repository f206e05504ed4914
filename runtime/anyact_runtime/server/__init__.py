"""``anyact serve``: a CPU batch server around the one runtime core.

HTTP on an ASGI stack (Starlette + uvicorn + python-multipart: the ``[server]`` extra) on
127.0.0.1 by default; jobs persist in SQLite (WAL) + files under ``--data``; worker processes
(spawn) hold the ONNX sessions and run the jobs. See ``docs/server.md`` and ``GET /api``.
This module and the flags need no extra; :func:`run` checks for it first.

Wiring into the main CLI::

    from anyact_runtime.server import add_cli
    add_cli(subparsers)          # registers `serve`, with set_defaults(func=run)

``python -m anyact_runtime.server [flags]`` runs the same thing stand-alone.
"""
from __future__ import annotations

import argparse
import os
import sys

__all__ = ["add_cli", "add_arguments", "run", "main", "settings_from_args", "default_workers", "require_extra"]

# the [server] extra: distribution -> module (pinned in pyproject.toml)
EXTRA_MODULES = {"starlette": "starlette", "uvicorn": "uvicorn", "python-multipart": "python_multipart"}


def default_workers() -> int:
    return max(1, (os.cpu_count() or 2) // 2)


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: loopback only)")
    p.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0 = any free port)")
    p.add_argument("--workers", type=int, default=default_workers(),
                   help=f"worker processes (default: cores // 2 = {default_workers()})")
    p.add_argument("--queue", type=int, default=32, help="max queued jobs; beyond it POST /jobs answers 429 (default 32)")
    p.add_argument("--data", default="./anyact_jobs", help="directory of the job database and files (default ./anyact_jobs)")
    p.add_argument("--job-timeout", type=float, default=300.0, help="seconds a job may run before it is failed (default 300)")
    p.add_argument("--max-upload-mb", type=float, default=50.0, help="max request body in MB (default 50)")
    p.add_argument("--max-seconds", type=float, default=60.0, help="max video duration in seconds (default 60)")
    p.add_argument("--job-deadline", type=float, default=None,
                   help="seconds from a job's first start, across re-runs, before it is failed (default 2 x --job-timeout)")
    p.add_argument("--worker-stall-timeout", type=float, default=20.0,
                   help="seconds without a heartbeat before a worker is killed and replaced (default 20)")
    p.add_argument("--worker-max-rss-mb", type=float, default=1024.0,
                   help="a worker whose resident memory exceeds this after a job exits and is replaced, "
                        "like gunicorn's max_requests (default 1024; 0: never)")
    p.add_argument("--header-timeout", type=float, default=10.0,
                   help="seconds a request's line and headers may take to arrive (default 10; also the keep-alive idle time)")
    p.add_argument("--request-timeout", type=float, default=120.0,
                   help="seconds a whole request, upload included, may take to arrive (default 120)")
    p.add_argument("--max-connections", type=int, default=512, help="open connections in all (default 512)")
    p.add_argument("--max-client-connections", type=int, default=32,
                   help="open connections per client address (default 32); past it the client's longest-waiting "
                        "idle connection is closed")
    p.add_argument("--keep-days", type=float, default=7.0,
                   help="delete finished jobs older than this many days (default 7; 0 keeps them)")
    p.add_argument("--keep-mb", type=float, default=2048.0,
                   help="keep at most this many MB of finished jobs' files, deleting the oldest (default 2048; 0: no limit)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="also answer requests whose Host is NAME (repeatable; the bound address and loopback names always)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                   help="also accept POST/DELETE from pages of ORIGIN, e.g. https://tools.example (repeatable)")
    p.add_argument("--token-file", default=None, metavar="PATH",
                   help="require 'Authorization: Bearer <token>' with the token in PATH (or $ANYACT_SERVER_TOKEN); "
                        "required when --host is not a loopback address")
    p.add_argument("--verbose", action="store_true", help="log every request and job")
    return p


def _token(args) -> str | None:
    path = getattr(args, "token_file", None)
    if path:
        try:
            return open(path, encoding="utf-8").read().strip() or None
        except OSError as e:
            raise ValueError(f"--token-file {path!r}: cannot read it ({e.strerror or e})") from None
    return os.environ.get("ANYACT_SERVER_TOKEN") or None


def require_extra() -> None:
    """Raise ValueError naming ``pip install 'anyact[server]'`` when the HTTP stack is missing."""
    import importlib.util
    missing = []
    for dist, mod in EXTRA_MODULES.items():
        try:
            found = importlib.util.find_spec(mod) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            missing.append(dist)
    if missing:
        raise ValueError(f"the server needs the [server] extra ({', '.join(missing)} not installed): "
                         f"pip install 'anyact[server]'")


def settings_from_args(args):
    from .settings import Settings
    g = lambda name, default: getattr(args, name, default)  # noqa: E731
    return Settings(host=args.host, port=args.port, workers=args.workers, queue=args.queue, data=args.data,
                    job_timeout=args.job_timeout, max_upload_mb=args.max_upload_mb, max_seconds=args.max_seconds,
                    verbose=bool(g("verbose", False)), job_deadline=g("job_deadline", None),
                    worker_stall_timeout=g("worker_stall_timeout", 20.0), header_timeout=g("header_timeout", 10.0),
                    worker_max_rss_mb=g("worker_max_rss_mb", 1024.0),
                    request_timeout=g("request_timeout", 120.0), max_connections=g("max_connections", 512),
                    max_client_connections=g("max_client_connections", 32), keep_days=g("keep_days", 7.0),
                    keep_mb=g("keep_mb", 2048.0), allow_hosts=tuple(g("allow_host", []) or ()),
                    allow_origins=tuple(g("allow_origin", []) or ()), token=_token(args))


def run(args) -> None:
    """Run the server until SIGINT/SIGTERM (the ``func`` of ``anyact serve``). A bad flag, a
    data directory in use by another server or a port that cannot be bound raise ValueError
    (the CLI prints it and exits 2)."""
    settings = settings_from_args(args)
    settings.check()
    require_extra()
    from .app import serve
    try:
        serve(settings)
    except RuntimeError as e:
        raise ValueError(str(e)) from None
    return None


def main(argv=None) -> int:
    """``python -m anyact_runtime.server``: exit 0 after SIGINT/SIGTERM, 2 on a bad flag."""
    ap = add_arguments(argparse.ArgumentParser(prog="python -m anyact_runtime.server",
                                               description="AnyAct HTTP batch server"))
    try:
        run(ap.parse_args(argv))
    except ValueError as e:
        print(f"anyact serve: error: {e}", file=sys.stderr)
        return 2
    return 0


def add_cli(subparsers, parents=()) -> argparse.ArgumentParser:
    """Register ``serve`` on an argparse subparsers object (``set_defaults(func=run)``)."""
    p = subparsers.add_parser("serve", parents=list(parents),
                              help="run the HTTP batch server (jobs in SQLite, CPU worker processes)",
                              description="Serve AnyAct over HTTP: POST /jobs, GET /jobs/{id}, a browser page at /.")
    add_arguments(p)
    p.set_defaults(func=run)
    return p
