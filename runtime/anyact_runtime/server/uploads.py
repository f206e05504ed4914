"""Request bodies over ASGI: a size- and deadline-limited reader (:class:`Body`) and the
``multipart/form-data`` parse (python-multipart's streaming :class:`MultipartParser`) that writes
file parts to disk as they arrive.

Nothing here holds a whole upload in memory: the limit is enforced while reading (413 as soon as
it is passed), file parts go straight to files, small fields have their own byte limits, and a
part may have at most python-multipart's 8 headers of 4 KB. The framing itself (Content-Length,
chunked) is uvicorn's (h11); a body cut short, by a half-close or by the request deadline of
:mod:`.guard`, is a 400 or 408 naming the bytes received.
"""
from __future__ import annotations

import asyncio
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, MultipartState, parse_options_header

from .errors import HttpError

MAX_PARTS = 16
DRAIN_BYTES = 16 * 1024 * 1024
_BOUNDARY_OK = re.compile(r"^[0-9A-Za-z'()+_,\-./:=? ]{0,69}[0-9A-Za-z'()+_,\-./:=?]$")


def header(scope, name: bytes) -> str | None:
    for k, v in scope["headers"]:
        if k == name:
            return v.decode("latin-1")
    return None


class Body:
    """The request body of ``scope``, read through ``receive``: never more than the server's
    upload limit, never after the request deadline (:class:`~.guard.Conn` ``expired``)."""

    def __init__(self, scope, receive, settings):
        self.receive, self.s = receive, settings
        self.conn = (scope.get("state") or {}).get("anyact_conn")
        te, cl = header(scope, b"transfer-encoding"), header(scope, b"content-length")
        self.limit = settings.max_upload_bytes
        self.limit_text = f"{settings.max_upload_mb:g} MB (--max-upload-mb)"
        if te is not None and cl is not None:
            raise HttpError(400, "give either Content-Length or Transfer-Encoding: chunked, not both")
        if te is None and cl is None:
            raise HttpError(411, "Content-Length is required (or Transfer-Encoding: chunked)")
        self.chunked = te is not None
        self.length = None if self.chunked else int(cl)
        if self.length is not None and self.length > self.limit:
            raise HttpError(413, f"the upload ({self.length} bytes) is larger than the server's limit of "
                                 f"{self.limit_text}")
        self.received = 0
        self.complete = self.length == 0

    def _late(self) -> HttpError:
        of = f" of the {self.length} announced by Content-Length" if self.length is not None else ""
        return HttpError(408, f"the request body did not arrive within the server's {self.s.request_timeout:g} s "
                              f"request deadline (--request-timeout): {self.received} bytes{of} received")

    def _truncated(self) -> HttpError:
        if self.length is not None:
            return HttpError(400, f"the request body ended after {self.received} of the {self.length} bytes "
                                  f"announced by Content-Length (truncated upload)")
        return HttpError(400, "the chunked request body ended without its last chunk (truncated upload)")

    async def read(self) -> bytes:
        """The next bytes; b"" at the end."""
        c = self.conn
        while not self.complete:
            if c is not None and c.expired == "timeout":
                raise self._late()
            if c is not None and c.starved():
                raise self._truncated()
            msg = await self.receive()
            if msg["type"] == "http.disconnect":
                raise self._late() if c is not None and c.expired == "timeout" else self._truncated()
            data = msg.get("body", b"")
            self.received += len(data)
            if not msg.get("more_body", False):
                self.complete = True
            if c is not None and c.expired == "timeout":
                self.complete = False
                raise self._late()
            if self.received > self.limit:
                raise HttpError(413, f"the upload is larger than the server's limit of {self.limit_text}")
            if data:
                return data
            if not self.complete and c is not None and c.eof:
                raise self._truncated()
        return b""

    async def read_all(self, limit: int, what: str) -> bytes:
        buf = bytearray()
        while data := await self.read():
            buf += data
            if len(buf) > limit:
                raise HttpError(413, f"{what} is larger than {limit} bytes")
        return bytes(buf)

    async def drain(self) -> None:
        """Before an error answer: read and discard what the client is still sending (at most 16
        MB, pausing at most 1 s), so that it gets to read the answer instead of a reset."""
        if self.complete or (self.conn is not None and (self.conn.expired or self.conn.eof)):
            return
        if self.length is not None and self.length - self.received > DRAIN_BYTES:
            return
        got, loop = 0, asyncio.get_running_loop()
        until = loop.time() + 5.0
        try:
            while got < DRAIN_BYTES and not self.complete and loop.time() < until:
                msg = await asyncio.wait_for(self.receive(), 1.0)
                if msg["type"] == "http.disconnect":
                    return
                got += len(msg.get("body", b""))
                self.complete = not msg.get("more_body", False)
                if self.conn is not None and (self.conn.expired or self.conn.eof) and not msg.get("body"):
                    return
        except asyncio.TimeoutError:
            return


# ----------------------------------------------------------------------------------------------
# multipart/form-data
# ----------------------------------------------------------------------------------------------

@dataclass
class Part:
    name: str
    filename: str | None
    content_type: str | None
    size: int = 0
    data: bytearray | None = None  # memory fields
    path: Path | None = None       # file fields
    _file: BinaryIO | None = field(default=None, repr=False)


@dataclass
class FieldRule:
    """How a form field is stored: in memory (``limit`` bytes) or as a file under the upload dir."""
    to_file: bool
    limit: int
    file_name: str | None = None


def content_type_of(scope) -> tuple[str, dict]:
    raw = header(scope, b"content-type")
    if not raw:
        raise HttpError(415, "Content-Type is missing: send multipart/form-data (or application/json for a "
                             "text-only job)")
    main, params = parse_options_header(raw)
    return main.decode("latin-1"), params


def boundary_of(params: dict) -> bytes:
    b = params.get(b"boundary")
    if not b:
        raise HttpError(400, "malformed multipart request: the Content-Type header has no boundary parameter")
    if not _BOUNDARY_OK.match(b.decode("latin-1")):
        raise HttpError(400, f"malformed multipart request: invalid boundary {b[:80].decode('latin-1')!r} "
                             f"(1 to 70 characters of the RFC 2046 set)")
    return b


def _text(raw: bytes) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


class _Collector:
    """python-multipart's callbacks: parts by the rules, files written as they arrive."""

    def __init__(self, rules: dict[str, FieldRule], upload_dir: Path, check_filename: Callable[[str, str], None]):
        self.rules, self.dir, self.check_filename = rules, upload_dir, check_filename
        self.parts: dict[str, Part] = {}
        self.current: Part | None = None
        self._headers: list[list[bytes]] = []

    def callbacks(self) -> dict:
        return {"on_part_begin": self.part_begin, "on_header_field": self.header_field,
                "on_header_value": self.header_value, "on_headers_finished": self.headers_finished,
                "on_part_data": self.part_data, "on_part_end": self.part_end}

    def part_begin(self) -> None:
        if len(self.parts) >= MAX_PARTS:
            raise HttpError(400, f"too many parts in the multipart body (at most {MAX_PARTS})")
        self._headers = []

    def header_field(self, data: bytes, start: int, end: int) -> None:
        if not self._headers or self._headers[-1][1] is not None:
            self._headers.append([b"", None])
        self._headers[-1][0] += data[start:end]

    def header_value(self, data: bytes, start: int, end: int) -> None:
        h = self._headers[-1]
        h[1] = (h[1] or b"") + data[start:end]

    def headers_finished(self) -> None:
        headers = {k.strip().lower(): (v or b"").strip() for k, v in self._headers}
        disp = headers.get(b"content-disposition")
        if disp is None:
            raise HttpError(400, "malformed multipart body: a part has no Content-Disposition header")
        kind, params = parse_options_header(disp)
        if kind != b"form-data" or b"name" not in params:
            raise HttpError(400, "malformed multipart body: a part's Content-Disposition is not "
                                 "'form-data; name=\"...\"'")
        name = _text(params[b"name"])
        if name not in self.rules:
            raise HttpError(400, f"unknown form field {name[:60]!r}; the fields are {', '.join(sorted(self.rules))}",
                            name[:60])
        if name in self.parts:
            raise HttpError(400, f"form field {name!r} is given twice", name)
        filename = _text(params[b"filename"]) if b"filename" in params else None
        if filename:
            self.check_filename(name, filename)
        rule = self.rules[name]
        ctype = headers.get(b"content-type")
        part = Part(name=name, filename=filename, content_type=ctype.decode("latin-1") if ctype else None)
        if rule.to_file:
            part.path = self.dir / (rule.file_name or name)
            part._file = open(part.path, "wb")
        else:
            part.data = bytearray()
        self.current = part

    def part_data(self, data: bytes, start: int, end: int) -> None:
        part, n = self.current, end - start
        if part is None or n <= 0:
            return
        rule = self.rules[part.name]
        part.size += n
        if part.size > rule.limit:
            self.close()
            what = "file" if rule.to_file else "field"
            raise HttpError(413 if rule.to_file else 400,
                            f"form {what} {part.name!r} is too large: more than {rule.limit} bytes", part.name)
        if part._file is not None:
            part._file.write(data[start:end])
        else:
            part.data.extend(data[start:end])

    def part_end(self) -> None:
        if self.current is not None:
            self.close()
            self.parts[self.current.name] = self.current
            self.current = None

    def close(self) -> None:
        if self.current is not None and self.current._file is not None:
            self.current._file.close()
            self.current._file = None


async def parse_multipart(body: Body, boundary: bytes, rules: dict[str, FieldRule], upload_dir: Path,
                          check_filename: Callable[[str, str], None]) -> dict[str, Part]:
    """Stream the body into parts. Unknown or repeated fields, oversize fields, a malformed
    structure or a body that ends before the closing boundary raise :class:`HttpError`."""
    col = _Collector(rules, upload_dir, check_filename)
    parser = MultipartParser(boundary, col.callbacks())
    total = 0
    try:
        while data := await body.read():
            total += len(data)
            try:
                parser.write(data)
            except MultipartParseError as e:
                if parser.state in (MultipartState.START, MultipartState.START_BOUNDARY):
                    raise HttpError(400, "malformed multipart body: no boundary line found at its start (is the "
                                         "boundary in Content-Type the one used in the body?)") from None
                raise HttpError(400, f"malformed multipart body: {e}") from None
    finally:
        col.close()
    if total == 0:
        raise HttpError(400, "empty request body: send multipart/form-data with a 'text' field and/or a 'video' "
                             "or 'cue' file")
    if parser.state != MultipartState.END:
        if col.current is not None:
            raise HttpError(400, f"malformed multipart body: it ends inside the part {col.current.name!r} without "
                                 f"a closing boundary (truncated upload)", col.current.name)
        if parser.state in (MultipartState.START, MultipartState.START_BOUNDARY):
            raise HttpError(400, "malformed multipart body: the boundary from Content-Type never appears")
        raise HttpError(400, "malformed multipart body: it ends before its closing boundary (truncated upload)")
    return col.parts
