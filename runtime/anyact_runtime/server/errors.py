"""The one error type of the server's request checks (and of ``anyact batch``, which reuses them).

Kept free of any HTTP library so that :mod:`.validate` and :mod:`anyact_runtime.batch` import
without the ``[server]`` extra."""
from __future__ import annotations


class HttpError(Exception):
    """An error answered as JSON: ``{"error": message, "status": status, "field": field}``."""

    def __init__(self, status: int, message: str, field: str | None = None, headers: dict | None = None):
        super().__init__(message)
        self.status, self.message, self.field, self.headers = status, message, field, headers or {}
