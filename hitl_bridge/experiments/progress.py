"""Progress of a long command: a tqdm bar with ETA on a terminal, plain lines otherwise.

Off a terminal (a CI log, a pipe, ``nohup``) a bar's carriage returns make noise, so the
same progress is one plain line every ``every_s`` of wall time, and one at the end:
``campaign: 120/1000 (12 %) in 15 s, ETA 110 s``, or with a unit and a note,
``full_mission: 12.0/300.0 s sim (4 %) in 3 s, ETA 72 s; MC alt 10.0 m``. Either goes to
stderr, so stdout keeps the command's result.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

#: a note, or a function that makes one (called only when the note is shown)
Note = str | Callable[[], str] | None


class Progress:
    """``update(n, note)`` after each finished item (or advance); ``close()`` at the end (or
    use as a context manager). ``enabled=False`` prints nothing.

    ``unit``: tqdm's unit (its rate reads ``run/s``); ``plain_unit``: the text after the
    total in a plain line (none for counted runs); ``precision``: decimals of the counts
    (1 for sim seconds)."""

    def __init__(self, total: float, desc: str, *, enabled: bool = True, initial: float = 0,
                 every_s: float = 5.0, stream: TextIO | None = None, unit: str = "run",
                 plain_unit: str = "", precision: int = 0) -> None:
        self.total = total
        self.desc = desc
        self.done = initial
        self.enabled = enabled
        self.every_s = every_s
        self.plain_unit = plain_unit
        self.precision = precision
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self._next = self.t0 + every_s
        self._printed: float | None = None
        self._note_at = 0.0
        self._bar: Any = None
        if enabled and _isatty(self.stream):
            from tqdm import tqdm

            fmt = None
            if precision:
                fmt = (f"{{l_bar}}{{bar}}| {{n:.{precision}f}}/{{total:.{precision}f}}"
                       f"{plain_unit} [{{elapsed}}<{{remaining}}, {{rate_fmt}}{{postfix}}]")
            self._bar = tqdm(total=total, initial=initial, desc=desc, unit=unit,
                             file=self.stream, dynamic_ncols=True, smoothing=0.1,
                             bar_format=fmt)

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

    def update(self, n: float = 1, note: Note = None) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter()
        if self._bar is not None:
            if note is not None and now >= self._note_at:
                self._note_at = now + 0.5  # a note is text to read, not to flicker
                self._bar.set_postfix_str(note() if callable(note) else note, refresh=False)
            self._bar.update(n)
            return
        if now >= self._next or (self.done >= self.total and self._printed != self.done):
            self._next = now + self.every_s
            self._print(now, note)

    def _print(self, now: float, note: Note) -> None:
        text = self.line(now)
        if note is not None:
            text += f"; {note() if callable(note) else note}"
        print(text, file=self.stream, flush=True)
        self._printed = self.done

    def line(self, now: float | None = None) -> str:
        """The plain progress line."""
        el = (time.perf_counter() if now is None else now) - self.t0
        pct = 100.0 * self.done / self.total if self.total else 100.0
        p = self.precision
        text = (f"{self.desc}: {self.done:.{p}f}/{self.total:.{p}f}{self.plain_unit} "
                f"({pct:.0f} %) in {el:.0f} s")
        if 0 < self.done < self.total:
            text += f", ETA {el / self.done * (self.total - self.done):.0f} s"
        return text

    def close(self, note: Note = None) -> None:
        """End the bar; off a terminal, the last line unless it was printed already."""
        if self._bar is not None:
            if note is not None:
                self._bar.set_postfix_str(note() if callable(note) else note, refresh=False)
            self._bar.close()
            self._bar = None
        elif self.enabled and self._printed != self.done:
            self._print(time.perf_counter(), note)


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
