"""Progress reporting for long stages (video extraction, previews), on stderr with tqdm.

A ``Progress`` is passed down to the stages; ``with progress.stage("tracking", total) as tick:``
gives a ``tick(n=1)`` callable. ``Progress(enabled=False)`` (``anyact --quiet``, the server, the
library default) reports nothing. Stages whose total is tiny draw no bar (``MIN_TOTAL``).
"""
from __future__ import annotations

import contextlib
import sys

MIN_TOTAL = 20


class Progress:
    def __init__(self, enabled: bool = True, stream=None):
        self.enabled = enabled
        self.stream = stream or sys.stderr

    @contextlib.contextmanager
    def stage(self, name: str, total: int | None):
        if not self.enabled or (total is not None and total < MIN_TOTAL):
            yield lambda n=1: None
            return
        from tqdm import tqdm
        bar = tqdm(total=total, desc=name, unit="frame", file=self.stream, leave=False, dynamic_ncols=True)
        try:
            yield bar.update
        finally:
            bar.close()


QUIET = Progress(enabled=False)
