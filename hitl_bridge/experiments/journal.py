"""A run's log and summary streamed to its directory while it flies.

A run that is killed (SIGKILL, a crash, the machine going down) keeps ``log.csv`` up to the last
flush and a ``summary.json`` of what it flew until then, marked ``"complete": false``; a run that
is interrupted (SIGINT, SIGTERM, a ``stop()`` callback) stops at the next tick and writes both
in full, marked with what stopped it. Policies:

* **Cadence.** Every ``every_s`` of wall time (default 1 s; checked once per 50 ticks) the rows
  recorded since the last flush are appended to ``log.csv`` (flushed to the OS) and the summary
  of the run so far replaces ``summary.json``. A SIGKILL therefore loses at most the rows of the
  last ``every_s`` of wall time (plus the at most 50 ticks between checks).
* **Never a torn file.** ``summary.json`` is written to a temporary name and renamed over the
  old one (atomic on POSIX): a reader sees the previous summary or the new one, never half of
  one. ``log.csv`` is append-only, whole rows: a kill mid-write can leave at most one partial
  last line, which CSV readers report and skip (``pandas.read_csv(on_bad_lines="skip")``).
* **Same bytes.** The rows are formatted by :func:`~hitl_bridge.experiments.fly.write_csv_rows`,
  so the streamed ``log.csv`` of a complete run is byte-identical to writing the whole log at
  the end.
* **Not on the clock.** The time spent writing is measured (``log_write_s``) and taken out of
  the run's ``wall_time_s``, so ``realtime_factor`` measures the flight, as it did when the log
  was written after it.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hitl_bridge.experiments.columns import COLUMNS
from hitl_bridge.experiments.runner import RunLog

#: ticks between two looks at the wall clock
CHECK_EVERY_TICKS = 50


def write_json_atomic(path: Path, obj: Any) -> None:
    """``obj`` as indented, key-sorted JSON at ``path``, replaced atomically."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


class RunJournal:
    """Streams ``runlog`` (filled by the flight loop) to ``out/log.csv`` and the partial
    summary to ``out/summary.json`` (module doc: cadence and policies).

    ``summarize(runlog, wall_s)`` returns the summary dict of the rows recorded so far (JSON
    ready). ``stop()`` is looked at by :meth:`tick`; :meth:`stop_requested`, the flight loop's
    stop callback, returns what it last saw (a flag read, cheap enough for every tick).
    """

    def __init__(self, out: Path, runlog: RunLog,
                 summarize: Callable[[RunLog, float], dict[str, Any]], *,
                 every_s: float = 1.0, stop: Callable[[], bool] | None = None,
                 log_csv: bool = True) -> None:
        self.out = out
        self.runlog = runlog
        self.summarize = summarize
        self.every_s = every_s
        self.stop = stop
        self.written = 0
        self.write_s = 0.0
        self.t0 = time.perf_counter()
        self._next = self.t0 + every_s
        self._ticks = 0
        self._stop_seen = False
        # without log_csv only the summary is streamed (the log is written at the end in
        # another format, or not at all: a campaign's metrics come from memory)
        self._fh: Any = None
        self._csv: Any = None
        if log_csv:
            self._fh = (out / "log.csv").open("w", newline="")
            self._csv = csv.writer(self._fh)
            self._csv.writerow(COLUMNS)
            self._fh.flush()

    @property
    def wall_s(self) -> float:
        """Wall time since the start, without the time spent writing."""
        return time.perf_counter() - self.t0 - self.write_s

    def stop_requested(self) -> bool:
        return self._stop_seen

    def tick(self) -> None:
        """Called by the flight loop after each recorded row: cheap except every
        :data:`CHECK_EVERY_TICKS` ticks, when it may flush and looks at ``stop()``."""
        self._ticks += 1
        if self._ticks % CHECK_EVERY_TICKS:
            return
        if self.stop is not None and self.stop():
            self._stop_seen = True
        if time.perf_counter() >= self._next:
            self.flush(partial=True)

    def flush(self, *, partial: bool) -> None:
        """Append the new rows to log.csv; with ``partial`` also replace summary.json by the
        summary so far (``"complete": false``)."""
        from hitl_bridge.experiments.runfiles import jsonable, write_csv_rows

        t = time.perf_counter()
        n = self.runlog.n
        if self._fh is not None:
            if n > self.written:
                write_csv_rows(self._fh, self.runlog.data[self.written:n])
                self.written = n
            self._fh.flush()
        if partial:
            s = self.summarize(self.runlog, self.wall_s)
            s["complete"] = False
            s["stopped_by"] = None
            write_json_atomic(self.out / "summary.json", jsonable(s))
        now = time.perf_counter()
        self.write_s += now - t
        self._next = now + self.every_s

    def finish(self, summary: dict[str, Any]) -> None:
        """Write the remaining rows, close log.csv and write the final ``summary``."""
        from hitl_bridge.experiments.runfiles import jsonable

        self.flush(partial=False)
        if self._fh is not None:
            self._fh.close()
        summary["log_write_s"] = self.write_s
        write_json_atomic(self.out / "summary.json", jsonable(summary))

    def close(self) -> None:
        """Flush the rows recorded so far and close log.csv (after a failure)."""
        if self._fh is not None and not self._fh.closed:
            self.flush(partial=False)
            self._fh.close()
