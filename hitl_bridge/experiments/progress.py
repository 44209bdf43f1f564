"""Progress of a long command: a tqdm bar with ETA on a terminal, plain lines otherwise.

Off a terminal (a CI log, a pipe, ``nohup``) a bar's carriage returns make noise, so the
same progress is one plain line every ``every_s`` of wall time (and at the end):
``campaign: 120/1000 (12 %) in 15 s, ETA 110 s``. Either goes to stderr, so stdout keeps
the command's result.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class Progress:
    """``update(n, note)`` after each finished item; ``close()`` at the end (or use as a
    context manager). ``enabled=False`` prints nothing."""

    def __init__(self, total: int, desc: str, *, enabled: bool = True, initial: int = 0,
                 every_s: float = 5.0, stream: TextIO | None = None) -> None:
        self.total = total
        self.desc = desc
        self.done = initial
        self.enabled = enabled
        self.every_s = every_s
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self._next = self.t0 + every_s
        self._bar: Any = None
        if enabled and _isatty(self.stream):
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=initial, desc=desc, unit="run",
                             file=self.stream, dynamic_ncols=True, smoothing=0.1)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, text: str) -> None:
        """A line of its own (above the bar on a terminal)."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def update(self, n: int = 1, note: str | None = None) -> None:
        self.done += n
        if not self.enabled:
            return
        if self._bar is not None:
            if note:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(n)
            return
        now = time.perf_counter()
        if now >= self._next or self.done >= self.total:
            self._next = now + self.every_s
            print(self.line(now) + (f"; {note}" if note else ""), file=self.stream,
                  flush=True)

    def line(self, now: float | None = None) -> str:
        """The plain progress line."""
        el = (time.perf_counter() if now is None else now) - self.t0
        pct = 100.0 * self.done / self.total if self.total else 100.0
        text = f"{self.desc}: {self.done}/{self.total} ({pct:.0f} %) in {el:.0f} s"
        if 0 < self.done < self.total:
            text += f", ETA {el / self.done * (self.total - self.done):.0f} s"
        return text

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
