"""The training side's error: library code raises it (never ``SystemExit``); a command's
``__main__`` turns it into a message on stderr and exit status 1 through :func:`run_main`."""
from __future__ import annotations

import sys
from collections.abc import Callable

from anyact_runtime.errors import AnyActError


class TrainingError(AnyActError):
    """A missing or mismatched input of a data build, a training run or an export; the message
    names it and what to run."""


def run_main(main: Callable[[], int | None]) -> int:
    """Run a command's ``main()``: a :class:`TrainingError` prints its message on stderr and gives
    exit status 1 (what ``raise SystemExit(message)`` did inside the library before)."""
    try:
        return main() or 0
    except TrainingError as e:
        print(e, file=sys.stderr)
        return 1
