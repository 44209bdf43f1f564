"""Field checks on received MAVLink messages, before anything acts on them (issue 14).

A CRC proves a frame was not damaged on the wire, not that its values make sense: a peer (or
an attacker on the link) can send NaN, infinity or an out-of-range integer in any field. Each
handler of the bridge, the stand-in and its ground-station server reads the fields it acts on
through the helpers below; a value that fails raises :class:`BadField` naming the message and
the field, and the handler's caller gives the protocol's answer (COMMAND_ACK
MAV_RESULT_DENIED, the PARAM_VALUE of the old value, a MISSION_ACK error, or the frame is
ignored) and hands the exception to :meth:`InputGuard.refuse`, which counts it and logs it.

The rules follow common.xml's conventions: NaN in a command or mission parameter often means
"not set" (MAV_CMD_DO_REPOSITION's position, MAV_CMD_NAV_TAKEOFF's yaw), so those fields take
:func:`finite_or_nan`; infinity is never a value. A float that carries an integer (a message
id in SET_MESSAGE_INTERVAL's param1) must be finite, integral and in range.

Logging is rate-limited per (message, field): the first refusal is a warning, later ones at
most one line per :data:`LOG_INTERVAL_S` with the number refused since, so a flood of bad frames
cannot flood the log.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

log = logging.getLogger(__name__)

LOG_INTERVAL_S = 10.0  #: at most one log line per (message, field) per this many seconds


class BadField(ValueError):
    """A received field failed its check: ``message`` (MAVLink name), ``field``, ``value``,
    ``why`` (a short text for the log and STATUSTEXT)."""

    def __init__(self, message: str, field: str, value: object, why: str) -> None:
        super().__init__(f"{message}.{field} = {value!r}: {why}")
        self.message = message
        self.field = field
        self.value = value
        self.why = why

    @property
    def key(self) -> str:
        return f"{self.message}.{self.field}"


def finite(message: str, field: str, value: float) -> float:
    """``value`` as a float; BadField if it is NaN or infinite."""
    v = float(value)
    if not math.isfinite(v):
        raise BadField(message, field, v, "not finite")
    return v


def finite_or_nan(message: str, field: str, value: float) -> float:
    """``value`` as a float, NaN allowed ("not set" in common.xml); BadField if infinite."""
    v = float(value)
    if math.isinf(v):
        raise BadField(message, field, v, "infinite")
    return v


def in_range(message: str, field: str, value: float, lo: float, hi: float) -> float:
    """``value`` (finite) in ``lo..hi`` inclusive, else BadField."""
    v = finite(message, field, value)
    if not lo <= v <= hi:
        raise BadField(message, field, v, f"outside {lo:g}..{hi:g}")
    return v


def int_in(message: str, field: str, value: float, lo: int, hi: int) -> int:
    """A float field that carries an integer (e.g. a message id in a command parameter):
    finite, integral and in ``lo..hi``, else BadField."""
    v = in_range(message, field, value, lo, hi)
    if v != int(v):
        raise BadField(message, field, v, "not an integer")
    return int(v)


class InputGuard:
    """Counts refused fields (``bad`` in all, ``by_field`` per "MESSAGE.field") and logs them
    rate-limited (module doc). ``where`` prefixes each log line (the link's name).
    ``clock`` is monotonic seconds (injectable for tests)."""

    def __init__(self, where: str, *, log_interval_s: float = LOG_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.where = where
        self.log_interval_s = log_interval_s
        self.clock = clock
        self.bad = 0
        self.by_field: dict[str, int] = {}
        self._next_log_s: dict[str, float] = {}
        self._unlogged: dict[str, int] = {}

    def refuse(self, exc: BadField) -> None:
        """Count ``exc`` and log it unless its (message, field) was logged recently."""
        self.bad += 1
        key = exc.key
        self.by_field[key] = self.by_field.get(key, 0) + 1
        now = self.clock()
        if now < self._next_log_s.get(key, -math.inf):
            self._unlogged[key] = self._unlogged.get(key, 0) + 1
            return
        self._next_log_s[key] = now + self.log_interval_s
        since = self._unlogged.pop(key, 0)
        more = f" ({since} more refused since the last report)" if since else ""
        log.warning("%s: %s refused: %s = %r %s%s", self.where, exc.message, exc.field,
                    exc.value, exc.why, more)

    def as_dict(self) -> dict[str, object]:
        return {"bad": self.bad, "by_field": dict(sorted(self.by_field.items()))}
