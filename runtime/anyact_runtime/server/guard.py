"""Connections: uvicorn's h11 protocol with what it does not do against slow or hostile clients.

uvicorn (``--http h11``) parses the requests, closes idle keep-alive connections
(``timeout_keep_alive`` = ``--header-timeout``), bounds a request head still arriving
(``h11_max_incomplete_event_size``) and the number of connections and tasks
(``limit_concurrency``, a backstop here). What it lacks, added by :class:`GuardedH11Protocol`
(a subclass: the ``http`` protocol class of the uvicorn config, pinned with uvicorn's version in
the ``[server]`` extra):

* **deadlines that a dripped byte cannot reset**: a request head must arrive within
  ``--header-timeout`` of when the server started waiting for it (408, or a silent close for an
  idle connection), the whole request, body included, within ``--request-timeout`` (the app's
  body reader answers 408 naming the bytes received; see :mod:`.uploads`). A reaper task checks
  every connection 5 times a second;
* **connection caps with eviction**: past ``--max-client-connections`` open connections from one
  address, or ``--max-connections`` in all, the connection that has waited longest for a request
  head is closed to make room (503 + ``Retry-After: 1`` only when none is waiting);
* **framing h11 accepts or answers in plain text**: a request head over 64 KB (h11 bounds only an
  incomplete one) is a JSON 431; two ``Content-Length`` (h11 merges equal
  ones), ``Transfer-Encoding`` or ``Host`` headers are refused with a JSON 400; every other h11
  parse error (a missing Host, a bad request line, a Transfer-Encoding other than chunked) is a
  JSON 400 too;
* **a client that half-closes after its request** (``shutdown(SHUT_WR)``) still gets its answer
  (uvicorn would close the connection at once), and a body cut short by it is a 400.

Each connection's state (:class:`Conn`) reaches the app as ``scope["state"]["anyact_conn"]``.
"""
from __future__ import annotations

import asyncio
import json
import time

import h11
from h11._connection import DEFAULT_MAX_INCOMPLETE_EVENT_SIZE
from uvicorn.protocols.http.h11_impl import H11Protocol

MAX_HEAD_BYTES = 64 * 1024
FRAMING_HEADERS = {b"content-length": "Content-Length", b"transfer-encoding": "Transfer-Encoding", b"host": "Host"}


class Conn:
    """One connection. ``phase``: "head" (waiting for a request line and headers, also between
    keep-alive requests), "body" (its body arriving), "work" (the app answering). ``deadline``
    (monotonic) applies to the head and body phases."""

    __slots__ = ("proto", "ip", "phase", "since", "deadline", "expired", "requests", "head_bytes", "scan", "eof",
                 "cycle", "close_at")

    def __init__(self, proto):
        self.proto, self.ip = proto, "?"
        self.phase, self.since, self.deadline = "head", time.monotonic(), None
        self.expired: str | None = None  # "timeout" / "evicted" once cut
        self.requests, self.head_bytes, self.eof, self.cycle, self.close_at = 0, 0, False, None, None
        self.scan: bytearray | None = bytearray()

    def head(self, timeout: float) -> None:
        self.phase, self.since = "head", time.monotonic()
        self.deadline = self.since + timeout
        self.head_bytes, self.scan = 0, bytearray()

    def starved(self) -> bool:
        """The client half-closed and nothing of the body is left to read: it never comes."""
        cyc = self.proto.cycle
        return self.eof and cyc is not None and cyc.more_body and not cyc.body

    def wake(self) -> None:
        """Wake the app if it waits for body bytes (it then sees ``expired`` / ``eof``)."""
        cyc = self.proto.cycle
        if cyc is not None:
            cyc.message_event.set()


def raw_response(status: int, reason: str, obj: dict, headers: dict | None = None) -> bytes:
    body = (json.dumps(obj, indent=1) + "\n").encode()
    head = [f"HTTP/1.1 {status} {reason}", "Content-Type: application/json", f"Content-Length: {len(body)}",
            "Connection: close", *(f"{k}: {v}" for k, v in (headers or {}).items())]
    return ("\r\n".join(head) + "\r\n\r\n").encode() + body


def duplicate_framing(head: bytes) -> str | None:
    """The problem with a request head's framing headers (two Content-Length, ...), None if none."""
    counts: dict[bytes, int] = {}
    for line in head.split(b"\r\n")[1:]:
        name = line.split(b":", 1)[0].strip().lower()
        if name in FRAMING_HEADERS:
            counts[name] = counts.get(name, 0) + 1
    for name, n in counts.items():
        if n > 1:
            return f"the request has {n} {FRAMING_HEADERS[name]} headers; send exactly one"
    return None


H11_MESSAGES = (  # h11's parse errors -> what the client is told
    ("Missing mandatory Host", "the Host header is missing (HTTP/1.1 requires it)"),
    ("Only Transfer-Encoding: chunked", "a Transfer-Encoding other than chunked is not supported (only chunked)"),
    ("bad Content-Length", "malformed Content-Length header"),
    ("conflicting Content-Length", "the request has 2 Content-Length headers; send exactly one"),
    ("multiple Transfer-Encoding", "the request has 2 Transfer-Encoding headers; send exactly one"),
    ("multiple Host", "the request has 2 Host headers; send exactly one"),
)


class Guard:
    """The connections of one server: caps, eviction, deadlines, counters (``/health``)."""

    def __init__(self, settings):
        self.s = settings
        self.conns: dict = {}  # protocol -> Conn (touched only on the event loop)
        self.evicted = self.refused = self.timed_out = 0
        self.reaper: asyncio.Task | None = None

    def counts(self) -> dict:
        phases = {"head": 0, "body": 0, "work": 0}
        for c in list(self.conns.values()):
            phases[c.phase] = phases.get(c.phase, 0) + 1
        return {"open": len(self.conns), **phases, "evicted": self.evicted, "refused": self.refused,
                "timed_out": self.timed_out}

    def admit(self, c: Conn) -> str | None:
        """Register a new connection, closing the longest-waiting idle one of its address (or of
        all) past a cap. Returns why it is refused (every connection busy), None when admitted."""
        s = self.s
        mine = [x for x in self.conns.values() if x.ip == c.ip and x.expired is None]
        live = [x for x in self.conns.values() if x.expired is None]
        pool = mine if len(mine) >= s.max_client_connections else (live if len(live) >= s.max_connections else None)
        if pool is not None:
            idle = [x for x in pool if x.phase == "head"]
            if not idle:
                self.refused += 1
                return ("from your address (--max-client-connections)" if pool is mine else "(--max-connections)")
            victim = min(idle, key=lambda x: x.since)
            victim.expired = "evicted"
            self.evicted += 1
            self.conns.pop(victim.proto, None)
            victim.proto.transport.close()
        self.conns[c.proto] = c
        return None

    async def reap(self) -> None:
        while True:
            await asyncio.sleep(0.2)
            now = time.monotonic()
            for c in list(self.conns.values()):
                try:
                    self._check(c, now)
                except Exception:  # a connection torn down meanwhile; never let the reaper die
                    pass

    def _check(self, c: Conn, now: float) -> None:
        t = c.proto.transport
        if c.close_at is not None and now > c.close_at:
            t.close()
            return
        if c.expired is not None or c.deadline is None or now <= c.deadline or c.phase not in ("head", "body"):
            return
        self.timed_out += 1
        c.expired = "timeout"
        if c.phase == "head":
            if c.head_bytes:  # part of a head arrived: say why the connection is closed
                t.write(raw_response(408, "Request Timeout", {
                    "error": f"the request head did not arrive within the server's {self.s.header_timeout:g} s "
                             f"(--header-timeout)", "status": 408}))
            t.close()
        else:  # the app's body reader answers 408 with the byte count; close if it does not soon
            c.close_at = now + 5.0
            c.wake()


class GuardedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with the checks of :class:`Guard` (see the module docstring)."""

    guard: Guard  # set on the class made by :func:`protocol_class`

    def __init__(self, config, server_state, app_state, _loop=None):
        self._c = Conn(self)
        super().__init__(config, server_state, {**app_state, "anyact_conn": self._c}, _loop)
        size = config.h11_max_incomplete_event_size or DEFAULT_MAX_INCOMPLETE_EVENT_SIZE
        self.conn = _H11Connection(h11.SERVER, size)

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        g, c = self.guard, self._c
        c.ip = self.client[0] if self.client else "?"
        c.head(g.s.header_timeout)
        if g.reaper is None or g.reaper.done():
            g.reaper = self.loop.create_task(g.reap())
        why = g.admit(c)
        if why is not None:
            c.expired = "refused"
            transport.write(raw_response(503, "Service Unavailable", {
                "error": f"the server is busy: too many open connections {why}; retry shortly", "status": 503},
                {"Retry-After": "1"}))
            transport.close()

    def connection_lost(self, exc) -> None:
        self.guard.conns.pop(self, None)
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        c = self._c
        if c.expired in ("evicted", "refused") or (c.expired == "timeout" and c.phase == "head"):
            return
        if c.phase == "head":
            c.head_bytes += len(data)
            if c.scan is not None:  # the framing headers of this head, before h11 merges or rejects them
                c.scan += data
                end = c.scan.find(b"\r\n\r\n")
                if (end if end >= 0 else len(c.scan)) > MAX_HEAD_BYTES:
                    self._reject(431, "Request Header Fields Too Large",
                                 f"the request head is larger than {MAX_HEAD_BYTES // 1024} KB")
                    return
                if end >= 0:
                    problem = duplicate_framing(bytes(c.scan[:end]))
                    c.scan = None
                    if problem:
                        self._reject(400, "Bad Request", problem)
                        return
        super().data_received(data)
        self._sync()

    def _sync(self) -> None:
        c, cyc = self._c, self.cycle
        if cyc is not None and cyc is not c.cycle:  # a new request's head arrived
            c.cycle, c.requests = cyc, c.requests + 1
            c.phase, c.deadline, c.scan = "body", c.since + self.guard.s.request_timeout, None
        if c.phase == "body" and cyc is not None and not cyc.more_body:
            c.phase, c.deadline = "work", None

    def eof_received(self):
        cyc = self.cycle
        if cyc is not None and not cyc.response_complete:
            self._c.eof = True  # the client half-closed: answer it, then close
            cyc.message_event.set()
            return True
        return None

    def on_response_complete(self) -> None:
        c = self._c
        if not self.transport.is_closing() and (c.eof or c.expired or self.conn.their_state is h11.SEND_BODY):
            self.transport.close()  # a half-closed client, or an unread body: no further request
        c.head(self.guard.s.header_timeout)
        super().on_response_complete()
        self._sync()

    def send_400_response(self, msg: str) -> None:
        """h11 refused the request: a JSON 400 (431 for an oversize head) naming why."""
        err = str(self.conn.last_error or msg)
        status, reason, text = 400, "Bad Request", f"bad request: {err}"
        for key, say in H11_MESSAGES:
            if key in err:
                text = say
        if "buffer too long" in err:
            status, reason = 431, "Request Header Fields Too Large"
            text = f"the request head is larger than {MAX_HEAD_BYTES // 1024} KB"
        self._reject(status, reason, text)

    def _reject(self, status: int, reason: str, text: str) -> None:
        self._c.expired = "refused"
        if not self.transport.is_closing():
            self.transport.write(raw_response(status, reason, {"error": text, "status": status}))
            self.transport.close()


class _H11Connection(h11.Connection):
    """h11's connection, remembering its last parse error (uvicorn's message drops it)."""

    last_error: Exception | None = None

    def next_event(self):
        try:
            return super().next_event()
        except h11.RemoteProtocolError as e:
            self.last_error = e
            raise


def protocol_class(guard: Guard) -> type:
    return type("AnyActH11Protocol", (GuardedH11Protocol,), {"guard": guard})
