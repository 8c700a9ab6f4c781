"""A plain-text progress bar on stderr: one redrawn line on a terminal, one line per update otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR_WIDTH = 30
"""Characters of the bar itself."""

LINE_WIDTH = 150
"""A terminal line is cut (and padded) to this many characters."""


class Progress:
    """Counts finished cases out of ``total`` and redraws ``[####----] done/total elapsed label note``.

    ``min_interval_s``: when the stream is not a terminal, lines closer together than this are skipped
    (the last case and every error always print); 0 prints one line per case.
    """

    def __init__(self, total: int, stream: TextIO | None = None, min_interval_s: float = 0.0) -> None:
        self.total, self.done, self.cached = total, 0, 0
        self.stream = sys.stderr if stream is None else stream  # looked up now: tests capture sys.stderr
        self.tty = self.stream.isatty()
        self.min_interval_s = float(min_interval_s)
        self.t0 = time.perf_counter()
        self._last_line = -float('inf')

    def update(self, label: str, note: str = '', cached: bool = False) -> None:
        """One more case done (``cached``: taken from the cache): redraw the bar with ``label`` and ``note``."""
        self.done += 1
        self.cached += cached
        filled = int(BAR_WIDTH * self.done / max(self.total, 1))
        bar = '#' * filled + '-' * (BAR_WIDTH - filled)
        now = time.perf_counter()
        line = f'[{bar}] {self.done:3d}/{self.total} {now - self.t0:6.1f} s  {label} {note}'
        if self.tty:
            self.stream.write('\r' + line[:LINE_WIDTH].ljust(LINE_WIDTH))
            if self.done == self.total:
                self.stream.write('\n')
        else:
            last = self.done == self.total
            if not last and note != 'error' and now - self._last_line < self.min_interval_s:
                return
            self._last_line = now
            self.stream.write(line + '\n')
        self.stream.flush()
