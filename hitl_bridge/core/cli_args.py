"""Command-line values checked like config values: one line for the user, exit code 2.

The ``type=`` callables here refuse, at parse time, what the config loader refuses in a file
(NaN, infinities, out-of-range numbers, integers beyond 64 bits), with the same wording
(``expected a number > 0, got 'nan'``); :class:`OneLineParser` prints argparse's own errors
(a bad value, an unknown flag) as one ``error:`` line instead of a usage block. Checks that need
more than the value (a scenario's memory, an output directory) raise :class:`UsageError` in the
command; the CLI turns it into the same one line.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading
import types
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NoReturn

log = logging.getLogger(__name__)

#: Seeds are 64-bit integers >= 0, as ``seed`` in a scenario file (the loader's int rule).
SEED_MAX = 2**63 - 1


class UsageError(Exception):
    """A user mistake: one line, exit code 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse with its errors on one line: ``error: hitl-bridge fly: argument --duration:
    expected a number > 0, got 'nan' (hitl-bridge fly -h for help)``; exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (`{self.prog} -h` for help)\n")


def _range_text(kind: str, gt: float | None, ge: float | None, le: float | None) -> str:
    parts = [f"{sym} {bound if isinstance(bound, int) else f'{bound:g}'}"
             for sym, bound in ((">", gt), (">=", ge), ("<=", le)) if bound is not None]
    return " and ".join([kind + " " + parts[0], *parts[1:]]) if parts else kind


def number(*, gt: float | None = None, ge: float | None = None,
           le: float | None = None) -> Callable[[str], float]:
    """An argparse ``type``: a finite float within the bounds."""
    expected = _range_text("a number", gt, ge, le)

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if not (math.isfinite(value) and (gt is None or value > gt)
                and (ge is None or value >= ge) and (le is None or value <= le)):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def integer(*, ge: int | None = None, le: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: an integer within the bounds (decimal digits only)."""
    expected = _range_text("an integer", None, ge, le)

    def parse(text: str) -> int:
        digits = text.strip()
        # int() of 4300+ digits raises; a 64-bit value has at most 20 digits
        if len(digits) > 40 or not digits.lstrip("+-").isdigit():
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text[:40]!r}")
        value = int(digits)
        if (ge is not None and value < ge) or (le is not None and value > le):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


#: ``--seed``: as a scenario's ``seed`` (an integer of 64 bits, >= 0)
seed = integer(ge=0, le=SEED_MAX)
#: seconds, rates, factors: finite and > 0
positive = number(gt=0)


def output_dir(path: str | Path, flag: str, *, keep: bool = True) -> Path:
    """Check that ``path`` can be a run's output directory by creating it, so that a file in
    its place or an unwritable location is one line before the run, not a traceback after it
    (permission bits do not tell: root may write anywhere but not in /proc). ``keep=False``
    removes again the directories this created (the command creates them once its other
    checks have passed)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{flag} {out}: expected a directory, got an existing file")
    missing = [d for d in (out, *out.parents) if not d.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag} {out}: expected a directory that can be created "
                         f"({exc.strerror})") from None
    writable = os.access(out, os.W_OK | os.X_OK)
    if not keep:
        for d in missing:  # deepest first, each empty
            d.rmdir()
    if not writable:
        raise UsageError(f"{flag} {out}: expected a writable directory")
    return out


def output_file(path: str | Path, flag: str) -> Path:
    """Check that ``path`` can be written (it is written at the end of a run): not a
    directory, in an existing writable directory."""
    out = Path(path)
    if out.is_dir():
        raise UsageError(f"{flag} {out}: expected a file name, got a directory")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{flag} {out}: expected a file in an existing directory "
                         f"({parent} is not one)")
    if (out.exists() and not os.access(out, os.W_OK)) or not os.access(parent, os.W_OK):
        raise UsageError(f"{flag} {out}: expected a writable file")
    return out


def report(exc: BaseException) -> int:
    """Print ``exc`` as the one ``error:`` line; the exit code for a user error."""
    print(f"error: {exc}", file=sys.stderr)
    return 2


@contextmanager
def stop_on_signals() -> Iterator[Callable[[], bool]]:
    """Yield ``stopped()``; SIGINT and SIGTERM set it instead of killing the process."""
    event = threading.Event()

    def handler(signum: int, frame: types.FrameType | None) -> None:
        log.info("signal %d: stopping", signum)
        event.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield event.is_set
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def open_or_usage_error(what: str, factory: Callable[[], object]) -> object:
    """``factory()``; a ValueError or OSError (a bad URL, a port in use) becomes a
    :class:`UsageError` naming ``what``."""
    try:
        return factory()
    except (ValueError, OSError) as exc:
        raise UsageError(f"{what}: {exc}") from None
