"""Request bodies: a size-limited reader (Content-Length or chunked) and a streaming
``multipart/form-data`` parser that writes file parts to disk as they arrive.

Nothing here holds a whole upload in memory: the body is read in 64 KiB chunks, the limit is
enforced while reading (:class:`HttpError` 413 as soon as it is passed), file parts go straight
to files, and small fields have their own byte limits.
"""
from __future__ import annotations

import re
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable

CHUNK = 64 * 1024
MAX_PART_HEADER_BYTES = 8 * 1024
MAX_PARTS = 16
_BOUNDARY_OK = re.compile(r"^[0-9A-Za-z'()+_,\-./:=? ]{0,69}[0-9A-Za-z'()+_,\-./:=?]$")
_TOKEN = re.compile(r"[!#$%&'*+\-.^_`|~0-9A-Za-z]+")
_MAIN = re.compile(r"[!#$%&'*+\-.^_`|~0-9A-Za-z]+(?:/[!#$%&'*+\-.^_`|~0-9A-Za-z]+)?")


class HttpError(Exception):
    """An error answered as JSON: ``{"error": message, "status": status, "field": field}``."""

    def __init__(self, status: int, message: str, field: str | None = None, headers: dict | None = None):
        super().__init__(message)
        self.status, self.message, self.field, self.headers = status, message, field, headers or {}


# ----------------------------------------------------------------------------------------------
# header parameters
# ----------------------------------------------------------------------------------------------

def parse_header_params(value: str, escapes: bool = True) -> tuple[str, dict[str, str]]:
    """``'form-data; name="x"; filename="a b.mp4"'`` -> ``('form-data', {'name': 'x', ...})``.

    Quoted strings may contain ``;`` and (with ``escapes``) backslash escapes; parameter names
    are lower-cased. Raises ValueError on a malformed value. ``escapes=False`` for form-data
    parts: browsers send backslashes in file names as they are (RFC 7578 / HTML)."""
    i, n = 0, len(value)

    def skip_ws():
        nonlocal i
        while i < n and value[i] in " \t":
            i += 1

    skip_ws()
    m = _MAIN.match(value, i)
    if not m:
        raise ValueError(f"expected a token at {value[i:i + 20]!r}")
    main = m.group(0).lower()
    i = m.end()
    params: dict[str, str] = {}
    while True:
        skip_ws()
        if i >= n:
            break
        if value[i] != ";":
            raise ValueError(f"expected ';' at {value[i:i + 20]!r}")
        i += 1
        skip_ws()
        if i >= n:
            break  # a trailing ';' is tolerated
        m = _TOKEN.match(value, i)
        if not m:
            raise ValueError(f"expected a parameter name at {value[i:i + 20]!r}")
        name = m.group(0).lower()
        i = m.end()
        skip_ws()
        if i >= n or value[i] != "=":
            raise ValueError(f"parameter {name!r} has no value")
        i += 1
        skip_ws()
        if i < n and value[i] == '"':
            i += 1
            out = []
            while True:
                if i >= n:
                    raise ValueError(f"unterminated quoted value of parameter {name!r}")
                c = value[i]
                if escapes and c == "\\" and i + 1 < n:
                    out.append(value[i + 1])
                    i += 2
                    continue
                if c == '"':
                    i += 1
                    break
                out.append(c)
                i += 1
            val = "".join(out)
        else:
            m = re.compile(r"[^;\s]*").match(value, i)
            val = m.group(0)
            i = m.end()
        if name in params:
            raise ValueError(f"parameter {name!r} is given twice")
        params[name] = val
    return main, params


# ----------------------------------------------------------------------------------------------
# the body
# ----------------------------------------------------------------------------------------------

class BodyReader:
    """Reads a request body of a declared ``Content-Length`` or ``Transfer-Encoding: chunked``,
    never more than ``limit`` bytes (413 while reading past it)."""

    def __init__(self, rfile: BinaryIO, length: int | None, chunked: bool, limit: int, limit_text: str,
                 expired: Callable[[], str | None] | None = None, deadline_s: float | None = None):
        self.rfile, self.length, self.chunked, self.limit, self.limit_text = rfile, length, chunked, limit, limit_text
        self.expired = expired or (lambda: None)
        self.deadline_s = deadline_s
        self.received = 0   # body bytes received (chunk framing not counted)
        self._wire = 0      # bytes read off the connection
        self._chunk_left = 0
        self._eof = False

    @property
    def complete(self) -> bool:
        return self._eof or (not self.chunked and self.length is not None and self.received >= self.length)

    def _timeout_error(self) -> HttpError:
        of = f" of the {self.length} announced by Content-Length" if self.length is not None else ""
        if self.expired() == "timeout" and self.deadline_s is not None:
            why = f"did not arrive within the server's {self.deadline_s:g} s request deadline (--request-timeout)"
        else:
            why = "stopped arriving (timed out)"
        return HttpError(408, f"the request body {why}: {self.received} bytes{of} received")

    def _raw(self, n: int) -> bytes:
        """At most ``n`` bytes, whatever has arrived (one read: the count stays exact when the
        connection stalls or is cut)."""
        try:
            if n <= 0:
                return b""
            read1 = getattr(self.rfile, "read1", None)
            data = read1(n) if read1 is not None else self.rfile.read(n)
        except socket.timeout:
            raise self._timeout_error() from None
        except (ConnectionError, OSError) as e:
            if self.expired():
                raise self._timeout_error() from None
            raise HttpError(400, f"the connection failed while reading the request body: {e}") from None
        if not data and self.expired():
            raise self._timeout_error()
        self._wire += len(data)
        return data

    def _raw_exact(self, n: int) -> bytes:
        out = b""
        while len(out) < n:
            data = self._raw(n - len(out))
            if not data:
                break
            out += data
        return out

    def _readline(self) -> bytes:
        try:
            line = self.rfile.readline(1024)
        except socket.timeout:
            raise self._timeout_error() from None
        except (ConnectionError, OSError) as e:
            if self.expired():
                raise self._timeout_error() from None
            raise HttpError(400, f"the connection failed while reading the request body: {e}") from None
        if not line.endswith(b"\n") and self.expired():
            raise self._timeout_error()
        return line

    def read(self, n: int = CHUNK) -> bytes:
        """Up to ``n`` bytes; b"" at the end. A body that ends before its declared length
        raises 400 (truncated upload)."""
        if self._eof:
            return b""
        if not self.chunked:
            left = self.length - self.received
            if left <= 0:
                self._eof = True
                return b""
            data = self._raw(min(n, left))
            if not data:
                raise HttpError(400, f"the request body ended after {self.received} of the {self.length} "
                                     f"bytes announced by Content-Length (truncated upload)")
            self.received += len(data)
            return data
        if self._chunk_left == 0:
            line = self._readline()
            if not line:
                raise HttpError(400, "the chunked request body ended without its last chunk (truncated upload)")
            size_text = line.split(b";", 1)[0].strip()
            try:
                size = int(size_text, 16)
                if size < 0:
                    raise ValueError
            except ValueError:
                raise HttpError(400, f"malformed chunked request body: bad chunk size {size_text[:20]!r}") from None
            if size == 0:
                while True:  # trailers, up to the empty line
                    line = self._readline()
                    if line in (b"\r\n", b"\n", b""):
                        break
                self._eof = True
                return b""
            self._chunk_left = size
        if self.received + min(n, self._chunk_left) > self.limit:
            raise HttpError(413, f"the upload is larger than the server's limit of {self.limit_text}")
        data = self._raw(min(n, self._chunk_left))
        if not data:
            raise HttpError(400, "the chunked request body ended inside a chunk (truncated upload)")
        self._chunk_left -= len(data)
        self.received += len(data)
        if self._chunk_left == 0:
            crlf = self._raw_exact(2)
            if crlf != b"\r\n":
                raise HttpError(400, "malformed chunked request body: a chunk is not followed by CRLF")
        return data

    def read_all(self, limit: int, what: str) -> bytes:
        buf = bytearray()
        while True:
            data = self.read()
            if not data:
                return bytes(buf)
            buf += data
            if len(buf) > limit:
                raise HttpError(413, f"{what} is larger than {limit} bytes")

    def drain(self, max_bytes: int = 16 * 1024 * 1024) -> None:
        """Discard what is left (so the client reads our answer); give up past ``max_bytes``."""
        drained = 0
        try:
            while drained < max_bytes and not self.complete:
                if not self.chunked:
                    data = self._raw(min(CHUNK, self.length - self.received))
                    if not data:
                        return
                    self.received += len(data)
                else:
                    saved, self.limit = self.limit, float("inf")
                    try:
                        data = self.read()
                    finally:
                        self.limit = saved
                    if not data:
                        return
                drained += len(data)
        except HttpError:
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


def boundary_of(content_type: str) -> str:
    try:
        main, params = parse_header_params(content_type)
    except ValueError as e:
        raise HttpError(400, f"malformed Content-Type header: {e}") from None
    b = params.get("boundary")
    if not b:
        raise HttpError(400, "malformed multipart request: the Content-Type header has no boundary parameter")
    if not _BOUNDARY_OK.match(b):
        raise HttpError(400, f"malformed multipart request: invalid boundary {b[:80]!r} "
                             f"(1 to 70 characters of the RFC 2046 set)")
    return b


def parse_multipart(body: BodyReader, boundary: str, rules: dict[str, FieldRule], upload_dir: Path,
                    check_filename: Callable[[str, str], None]) -> dict[str, Part]:
    """Stream the body into parts. Unknown or repeated fields, oversize fields, a malformed
    structure or a body that ends before the closing boundary raise :class:`HttpError`."""
    dash = b"--" + boundary.encode("latin-1")
    delim = b"\r\n" + dash
    buf = bytearray()
    parts: dict[str, Part] = {}
    eof = False

    def fill() -> bool:
        nonlocal eof
        if eof:
            return False
        data = body.read()
        if not data:
            eof = True
            return False
        buf.extend(data)
        return True

    # preamble: the first delimiter may come without the leading CRLF
    while True:
        if buf.startswith(dash):
            del buf[:len(dash)]
            break
        k = buf.find(delim)
        if k >= 0:
            del buf[:k + len(delim)]
            break
        if len(buf) > 64 * 1024:
            raise HttpError(400, "malformed multipart body: no boundary line found at its start "
                                 "(is the boundary in Content-Type the one used in the body?)")
        if not fill():
            if not buf and body.received == 0:
                raise HttpError(400, "empty request body: send multipart/form-data with a 'text' field "
                                     "and/or a 'video' or 'cue' file")
            raise HttpError(400, "malformed multipart body: the boundary from Content-Type never appears")

    current: Part | None = None
    while True:
        # after a delimiter: "--" (the end) or CRLF (a part follows); transport padding allowed
        while len(buf) < 2 and fill():
            pass
        if buf[:2] == b"--":
            break
        while True:
            k = buf.find(b"\r\n")
            if k >= 0:
                break
            if len(buf) > 256 or not fill():
                raise HttpError(400, "malformed multipart body: garbage or truncation after a boundary line")
        if buf[:k].strip(b" \t"):
            raise HttpError(400, "malformed multipart body: unexpected bytes after a boundary line")
        del buf[:k + 2]
        # headers
        while True:
            k = buf.find(b"\r\n\r\n")
            if k >= 0 or (buf.startswith(b"\r\n")):
                break
            if len(buf) > MAX_PART_HEADER_BYTES:
                raise HttpError(400, f"malformed multipart body: part headers longer than {MAX_PART_HEADER_BYTES} bytes")
            if not fill():
                raise HttpError(400, "malformed multipart body: it ends inside a part's headers (truncated upload)")
        if buf.startswith(b"\r\n"):
            head, rest_at = b"", 2
        else:
            head, rest_at = bytes(buf[:k]), k + 4
        del buf[:rest_at]
        if len(parts) >= MAX_PARTS:
            raise HttpError(400, f"too many parts in the multipart body (at most {MAX_PARTS})")
        current = _start_part(head, rules, upload_dir, parts, check_filename)
        # data, up to the next delimiter
        while True:
            k = buf.find(delim)
            if k >= 0:
                _write(current, buf[:k], rules)
                del buf[:k + len(delim)]
                break
            keep = len(delim) - 1
            if len(buf) > keep:
                _write(current, buf[:len(buf) - keep], rules)
                del buf[:len(buf) - keep]
            if not fill():
                _close(current)
                raise HttpError(400, f"malformed multipart body: it ends inside the part {current.name!r} "
                                     f"without a closing boundary (truncated upload)", current.name)
        _close(current)
        parts[current.name] = current
        current = None
    body.drain(1024 * 1024)  # the epilogue
    return parts


def _start_part(head: bytes, rules: dict[str, FieldRule], upload_dir: Path, parts: dict[str, Part],
                check_filename: Callable[[str, str], None]) -> Part:
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = head.decode("latin-1")
    headers: dict[str, str] = {}
    for line in text.split("\r\n"):
        if not line.strip():
            continue
        if ":" not in line:
            raise HttpError(400, f"malformed multipart body: bad part header line {line[:80]!r}")
        k, v = line.split(":", 1)
        headers[k.strip().lower()] = v.strip()
    disp = headers.get("content-disposition")
    if disp is None:
        raise HttpError(400, "malformed multipart body: a part has no Content-Disposition header")
    try:
        kind, params = parse_header_params(disp, escapes=False)
    except ValueError as e:
        raise HttpError(400, f"malformed multipart body: bad Content-Disposition ({e})") from None
    if kind != "form-data" or "name" not in params:
        raise HttpError(400, "malformed multipart body: a part's Content-Disposition is not "
                             "'form-data; name=\"...\"'")
    name = params["name"]
    if name not in rules:
        raise HttpError(400, f"unknown form field {name[:60]!r}; the fields are "
                             f"{', '.join(sorted(rules))}", name[:60])
    if name in parts:
        raise HttpError(400, f"form field {name!r} is given twice", name)
    filename = params.get("filename")
    if filename is None and "filename*" in params:
        filename = params["filename*"]
    if filename is not None and filename != "":
        check_filename(name, filename)
    rule = rules[name]
    part = Part(name=name, filename=filename, content_type=headers.get("content-type"))
    if rule.to_file:
        part.path = upload_dir / (rule.file_name or name)
        part._file = open(part.path, "wb")
    else:
        part.data = bytearray()
    return part


def _write(part: Part, data, rules: dict[str, FieldRule]) -> None:
    if not data:
        return
    rule = rules[part.name]
    part.size += len(data)
    if part.size > rule.limit:
        _close(part)
        what = "file" if rule.to_file else "field"
        raise HttpError(413 if rule.to_file else 400,
                        f"form {what} {part.name!r} is too large: more than {rule.limit} bytes", part.name)
    if part._file is not None:
        part._file.write(data)
    else:
        part.data.extend(data)


def _close(part: Part) -> None:
    if part._file is not None:
        part._file.close()
        part._file = None
