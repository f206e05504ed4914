"""What the route modules share (:mod:`.routes`, :mod:`.job_routes`): the JSON response with the
server's base headers, the request's server context and query, the queue-full answer."""
from __future__ import annotations

import json
from urllib.parse import parse_qsl

from starlette.requests import Request
from starlette.responses import Response

from .errors import HttpError
from .settings import ServerContext, retry_after_seconds

BASE_HEADERS = {"X-Content-Type-Options": "nosniff", "Cache-Control": "no-store"}


def jresp(status: int, obj, headers: dict | None = None) -> Response:
    return Response((json.dumps(obj, indent=1) + "\n").encode(), status, {**BASE_HEADERS, **(headers or {})},
                    media_type="application/json")


def context_of(request: Request) -> ServerContext:
    return request.app.state.ctx


def query_of(request: Request) -> dict:
    qs = request.scope.get("query_string", b"").decode("latin-1")
    try:
        return dict(parse_qsl(qs, keep_blank_values=True, strict_parsing=bool(qs), max_num_fields=20))
    except ValueError as e:
        raise HttpError(400, f"malformed query string: {e}") from None


def retry_after(ctx: ServerContext) -> int:
    return retry_after_seconds(ctx.store, ctx.settings.workers, ctx.settings.queue)


def queue_full(ctx: ServerContext) -> HttpError:
    ra = retry_after(ctx)
    return HttpError(429, f"the job queue is full ({ctx.settings.queue} jobs waiting, --queue); retry after about "
                          f"{ra} s", headers={"Retry-After": str(ra)})

