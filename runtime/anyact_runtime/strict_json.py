"""Strict JSON: the one parser for JSON the product reads from a user (keypoint files, the
server's request bodies and form fields).

:func:`loads` refuses what :func:`json.loads` lets through: ``NaN`` / ``Infinity`` (not JSON),
duplicate keys in an object (the last would silently win), text that is not UTF-8, an empty
document, nesting deeper than ``max_depth`` (checked before parsing, so a hostile document cannot
exhaust the recursion limit), and integers with too many digits. Every refusal is a
:class:`StrictJSONError` whose ``kind`` says which rule and whose message names what is wrong;
callers prefix it with what they were reading (a file name, a form field) and raise their own
error type.
"""
from __future__ import annotations

import json
from typing import Any

__all__ = ["StrictJSONError", "loads", "nesting_depth", "MAX_DEPTH"]

MAX_DEPTH = 32


class StrictJSONError(ValueError):
    """``kind``: "encoding", "empty", "depth", "constant", "duplicate", "digits" or "syntax"."""

    def __init__(self, message: str, kind: str, detail: str | None = None):
        super().__init__(message)
        self.kind = kind
        self.detail = detail  # the offending constant or key, where there is one


def _reject_constant(name: str):
    raise StrictJSONError(f"{name} is not allowed in JSON (numbers must be finite)", "constant", name)


def _no_duplicate_keys(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise StrictJSONError(f"duplicate key {k!r} in a JSON object: each key may appear once", "duplicate", k)
        out[k] = v
    return out


def nesting_depth(text: str) -> int:
    """Bracket nesting depth outside strings (a cheap pre-check before parsing)."""
    depth = best = 0
    in_str = esc = False
    for c in text:
        if in_str:
            if esc:
                esc = False
            elif c == "\\":
                esc = True
            elif c == '"':
                in_str = False
        elif c == '"':
            in_str = True
        elif c in "[{":
            depth += 1
            best = max(best, depth)
        elif c in "]}":
            depth -= 1
    return best


def loads(raw: bytes | str, max_depth: int = MAX_DEPTH) -> Any:
    """Parse ``raw`` (UTF-8 bytes, a BOM allowed, or text) under the rules above."""
    if isinstance(raw, bytes):
        try:
            raw = raw.decode("utf-8-sig")
        except UnicodeDecodeError as e:
            raise StrictJSONError(f"not UTF-8 text (invalid byte at position {e.start})", "encoding") from None
    if not raw.strip():
        raise StrictJSONError("empty; expected a JSON object", "empty")
    depth = nesting_depth(raw)
    if depth > max_depth:
        raise StrictJSONError(f"JSON nested too deeply ({depth} levels; at most {max_depth})", "depth")
    try:
        return json.loads(raw, parse_constant=_reject_constant, object_pairs_hook=_no_duplicate_keys)
    except StrictJSONError:
        raise
    except json.JSONDecodeError as e:
        raise StrictJSONError(f"not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}", "syntax") from None
    except RecursionError:
        raise StrictJSONError("JSON nested too deeply", "depth") from None
    except ValueError as e:  # an integer with too many digits (int max str digits)
        msg = str(e)
        if "digits" in msg and "integer" in msg:
            raise StrictJSONError("invalid JSON: a number has too many digits", "digits") from None
        raise StrictJSONError(f"invalid JSON: {msg}", "syntax") from None
