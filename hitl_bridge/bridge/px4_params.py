"""PX4 parameter files (QGroundControl ``.params``) and pushing them to PX4 over MAVLink.

File format (QGroundControl's ``ParameterManager::readParametersFromStream``): a line starting
with ``#`` is a comment; every other non-blank line is five **tab**-separated fields
``vehicle_id component_id name value type`` with ``type`` a ``MAV_PARAM_TYPE`` (PX4 has only
``6`` = INT32 and ``9`` = REAL32). QGroundControl silently skips a line that does not split into
five fields; :func:`read_param_file` refuses it instead, with a one-line ``file:line:`` error.

Wire encoding: PX4 stores every parameter in 4 bytes and copies those bytes into the float
``param_value`` field of PARAM_SET / PARAM_VALUE (``param_set(param, &set.param_value)`` and
``param_get(param, &msg.param_value)`` in src/modules/mavlink/mavlink_parameters.cpp), i.e.
MAVLink's byte-wise encoding (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``). An int32 is
therefore *not* converted to float: int 5 travels as the bytes ``05 00 00 00`` (a denormal
float), not as ``5.0``. Going through a Python float is not safe either: some int32 bit
patterns are signalling NaNs, which ``struct.pack('<f', ...)`` quietens, so
:func:`apply_params` builds the PARAM_SET payload from the raw bytes and reads the raw bytes of
PARAM_VALUE.

PX4 answers a PARAM_SET of a known parameter with a PARAM_VALUE echo and an unknown one with
only a STATUSTEXT ``[pm] unknown param: NAME`` (no PARAM_VALUE), so "no echo within the
timeout" is how an unknown parameter shows up.
"""

from __future__ import annotations

import logging
import math
import struct
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.core.config import short
from hitl_bridge.mavlink.param_store import MAX_NAME_LEN, ParamType

log = logging.getLogger(__name__)

_PARAM_SET_STRUCT = struct.Struct("<4sBB16sB")  # same layout as PARAM_SET's '<fBB16sB'


class ParamFileError(ValueError):
    """A malformed parameter file; ``str()`` is one line ``file:line: expected ...``."""


@dataclass(frozen=True, slots=True)
class Px4Param:
    """One PX4 parameter: ``name`` (<= 16 chars), ``value`` (int for INT32, float for REAL32)."""

    name: str
    value: int | float
    type: ParamType

    def wire_bytes(self) -> bytes:
        """The 4 little-endian bytes PX4 puts in ``param_value`` (byte-wise encoding)."""
        return encode_param_value(self.value, self.type)


def encode_param_value(value: int | float, ptype: ParamType) -> bytes:
    """4 bytes of ``param_value`` for ``value``: int32 two's complement or IEEE-754 binary32.

    Raises ValueError for an int outside int32, a non-integral INT32 value or a non-finite
    REAL32 value (PX4 would store it, but no sane parameter is NaN).
    """
    if ptype is ParamType.INT32:
        if isinstance(value, float) and not value.is_integer():
            raise ValueError(f"INT32 parameter value {value!r} is not an integer")
        iv = int(value)
        if not -(2**31) <= iv < 2**31:
            raise ValueError(f"INT32 parameter value {iv} is outside int32")
        return struct.pack("<i", iv)
    fv = float(value)
    if not math.isfinite(fv):
        raise ValueError(f"REAL32 parameter value {fv!r} is not finite")
    return struct.pack("<f", fv)


def decode_param_value(raw: bytes, ptype: ParamType) -> int | float:
    """Inverse of :func:`encode_param_value` on the first 4 bytes of ``raw``."""
    raw4 = bytes(raw[:4]).ljust(4, b"\x00")
    if ptype is ParamType.INT32:
        return int(struct.unpack("<i", raw4)[0])
    return float(struct.unpack("<f", raw4)[0])


def as_float32(value: float) -> float:
    """``value`` rounded to binary32, as PX4 stores a REAL32 parameter."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


# --------------------------------------------------------------------------- file

def _err(path: str, lineno: int, msg: str) -> ParamFileError:
    return ParamFileError(f"{path}:{lineno}: {msg}")


def parse_param_line(line: str, path: str = "<string>", lineno: int = 0,
                     vehicle_id: int | None = None) -> Px4Param | None:
    """One line of a ``.params`` file -> :class:`Px4Param`, ``None`` for a comment/blank.

    Raises :class:`ParamFileError` (one line, ``path:lineno: expected ...``).
    """
    text = line.rstrip("\r\n")
    if not text.strip() or text.startswith("#"):
        return None
    fields = text.split("\t")
    if len(fields) != 5:
        raise _err(path, lineno, f"expected 5 tab-separated fields (vehicle_id component_id "
                   f"name value type), got {len(fields)}: {text.strip()[:60]!r}")
    sys_s, comp_s, name, value_s, type_s = (f.strip() for f in fields)
    for label, s in (("vehicle_id", sys_s), ("component_id", comp_s)):
        if not s.isdigit() or not 0 <= int(s) <= 255:
            raise _err(path, lineno, f"expected {label} an integer 0..255, got {short(s)}")
    if vehicle_id is not None and int(sys_s) != vehicle_id:
        raise _err(path, lineno, f"expected vehicle_id {vehicle_id}, got {sys_s}")
    if not name or len(name) > MAX_NAME_LEN or not name.isascii() or not name.isprintable() \
            or " " in name:
        raise _err(path, lineno, f"expected a parameter name of 1..{MAX_NAME_LEN} printable "
                   f"ASCII characters, got {short(name)} ({len(name)} chars)")
    try:
        ptype = ParamType(int(type_s))
    except ValueError:
        raise _err(path, lineno, f"expected type 6 (INT32) or 9 (REAL32), got {short(type_s)}") \
            from None
    value: int | float
    try:
        if ptype is ParamType.INT32:
            value = int(value_s)
        else:
            value = float(value_s)
        encode_param_value(value, ptype)
    except ValueError:
        kind = "an int32" if ptype is ParamType.INT32 else "a finite float"
        raise _err(path, lineno, f"expected {kind} value for {name}, got {short(value_s)}") \
            from None
    return Px4Param(name, value, ptype)


#: A ``.params`` file larger than this is refused unread: PX4 has about 1,600 parameters, a
#: full QGroundControl dump of them is ~60 kB.
MAX_FILE_BYTES = 1 << 20
#: A line longer than this is refused before it is parsed: five fields, a 16-character name
#: and a float need < 60.
MAX_LINE_CHARS = 256


def read_param_file(path: str | Path, vehicle_id: int | None = None) -> list[Px4Param]:
    """Parse a QGroundControl/PX4 ``.params`` file.

    ``vehicle_id``: if given, every line must carry it (QGroundControl refuses a file saved
    from another system id). Raises :class:`ParamFileError` (one line, ``file:line: ...``) for
    a file over :data:`MAX_FILE_BYTES`, a line over :data:`MAX_LINE_CHARS` or not UTF-8 text,
    a NUL byte (a binary file), a malformed line, a name longer than 16 characters, an unknown
    type, a bad value or a parameter given twice; :class:`OSError` if the file cannot be read.
    """
    p = str(path)
    with open(p, "rb") as fh:
        raw = fh.read(MAX_FILE_BYTES + 1)
    if len(raw) > MAX_FILE_BYTES:
        raise ParamFileError(f"{p}: expected a .params file of at most {MAX_FILE_BYTES} bytes "
                             f"(all of PX4's parameters take ~60 kB), got a longer file")
    params: list[Px4Param] = []
    seen: dict[str, int] = {}
    for lineno, raw_line in enumerate(raw.splitlines(), start=1):
        if len(raw_line) > MAX_LINE_CHARS:
            raise _err(p, lineno, f"expected a line of at most {MAX_LINE_CHARS} characters, "
                       f"got {len(raw_line)}")
        if b"\0" in raw_line:
            raise _err(p, lineno, f"expected text, got a NUL byte at column "
                       f"{raw_line.index(0) + 1} (a binary file?)")
        try:
            line = raw_line.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise _err(p, lineno, f"expected UTF-8 text, got byte 0x{raw_line[exc.start]:02x} "
                       f"at column {exc.start + 1}") from None
        param = parse_param_line(line, p, lineno, vehicle_id)
        if param is None:
            continue
        if param.name in seen:
            raise _err(p, lineno, f"expected each parameter once, {param.name} already "
                       f"on line {seen[param.name]}")
        seen[param.name] = lineno
        params.append(param)
    return params


def format_param_file(params: Iterable[Px4Param], vehicle_id: int = 1, component_id: int = 1,
                      header: Sequence[str] = ()) -> str:
    """Text of a ``.params`` file (QGroundControl's layout); ``header`` lines get ``# ``."""
    lines = [f"# {h}".rstrip() for h in header]
    lines.append("# Vehicle-Id\tComponent-Id\tName\tValue\tType")
    for prm in params:
        val = str(int(prm.value)) if prm.type is ParamType.INT32 else repr(float(prm.value))
        lines.append(f"{vehicle_id}\t{component_id}\t{prm.name}\t{val}\t{int(prm.type)}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- MAVLink

class ByteLink(Protocol):
    """What :func:`apply_params` needs of a link: :class:`~hitl_bridge.mavlink.transport.Transport`
    has it (``send(bytes)``, ``recv(timeout_s) -> bytes`` returning b"" on timeout)."""

    def send(self, data: bytes) -> None: ...

    def recv(self, timeout_s: float) -> bytes: ...


@dataclass(slots=True)
class ParamOutcome:
    """What happened to one parameter: ``status`` is ``accepted`` (echo equals the value),
    ``refused`` (echo with another value, e.g. PX4 kept the old one or clamped it) or
    ``no_echo`` (nothing within the time-out and retries: PX4 does not know the name)."""

    param: Px4Param
    status: str
    echoed: int | float | None = None
    attempts: int = 0


@dataclass(slots=True)
class ApplyResult:
    """Result of :func:`apply_params`, per parameter in the order sent."""

    outcomes: list[ParamOutcome] = field(default_factory=list)

    @property
    def accepted(self) -> list[str]:
        return [o.param.name for o in self.outcomes if o.status == "accepted"]

    @property
    def refused(self) -> dict[str, int | float | None]:
        """name -> the value PX4 echoed instead of ours."""
        return {o.param.name: o.echoed for o in self.outcomes if o.status == "refused"}

    @property
    def not_acknowledged(self) -> list[str]:
        """Names with no PARAM_VALUE echo (unknown to PX4, or the link is down)."""
        return [o.param.name for o in self.outcomes if o.status == "no_echo"]

    @property
    def ok(self) -> bool:
        return all(o.status == "accepted" for o in self.outcomes)

    def summary(self) -> str:
        """One line for a log or the CLI."""
        s = f"{len(self.accepted)}/{len(self.outcomes)} parameters accepted"
        if self.refused:
            s += "; refused: " + ", ".join(f"{k}={v}" for k, v in self.refused.items())
        if self.not_acknowledged:
            s += "; no echo (unknown?): " + ", ".join(self.not_acknowledged)
        return s


def _pad_id(name: str) -> bytes:
    return name.encode("ascii").ljust(MAX_NAME_LEN, b"\x00")


def param_set_frame(mav: Any, param: Px4Param, target_system: int,
                    target_component: int) -> bytes:
    """A MAVLink 2 PARAM_SET frame with the value's raw 4 bytes (never via a Python float)."""
    payload = _PARAM_SET_STRUCT.pack(param.wire_bytes(), target_system, target_component,
                                     _pad_id(param.name), int(param.type))
    msg = mavlink2.MAVLink_param_set_message(target_system, target_component,
                                             _pad_id(param.name), 0.0, int(param.type))
    frame: bytes = msg._pack(mav, msg.crc_extra, payload)  # pymavlink frames + CRCs it
    return frame


def _payload_head(frame: bytes) -> bytes:
    """First 4 payload bytes of a MAVLink 1/2 frame (MAVLink 2 trims trailing zeros)."""
    start = 10 if frame[:1] == bytes((0xFD,)) else 6
    plen = frame[1]
    return frame[start:start + min(plen, 4)].ljust(4, b"\x00")


def _echo_matches(param: Px4Param, raw: bytes) -> tuple[bool, int | float]:
    echoed = decode_param_value(raw, param.type)
    if param.type is ParamType.INT32:
        return echoed == int(param.value), echoed
    # REAL32: PX4 stores binary32; compare bit patterns after rounding ours the same way
    return raw[:4] == param.wire_bytes(), echoed


def apply_params(link: str | ByteLink, params: Sequence[Px4Param], timeout_s: float = 1.0, *,
                 retries: int = 3, target_system: int = 1, target_component: int = 1,
                 src_system: int = 255, src_component: int = 190) -> ApplyResult:
    """Send PARAM_SET for each parameter and wait for its PARAM_VALUE echo.

    link: a URL (opened with :func:`hitl_bridge.mavlink.transport.open_transport` and closed
    afterwards, e.g. ``udpout://127.0.0.1:14580`` for PX4 SITL's API port) or an open
    :class:`ByteLink` (left open). timeout_s: wait per attempt (s); each parameter gets
    ``1 + retries`` attempts, so the call returns within about
    ``len(params) * (1 + retries) * timeout_s`` seconds whatever the peer does: it never hangs.
    ``src_system/src_component`` default to a ground station's 255/190 (MAV_COMP_ID_MISSIONPLANNER).

    Parameters are sent one at a time (PX4's receive queue and a UDP link both lose bursts).
    Raises ValueError for timeout_s <= 0, retries < 0; transport errors from opening a URL.
    """
    if not timeout_s > 0.0:
        raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries!r}")
    owned = isinstance(link, str)
    if isinstance(link, str):
        from hitl_bridge.mavlink.transport import open_transport

        byte_link: ByteLink = open_transport(link)
    else:
        byte_link = link
    mav = mavlink2.MAVLink(None, src_system, src_component)
    mav.robust_parsing = True
    result = ApplyResult()
    try:
        for param in params:
            result.outcomes.append(_apply_one(byte_link, mav, param, timeout_s, retries,
                                              target_system, target_component))
    finally:
        if owned:
            close = getattr(byte_link, "close", None)
            if callable(close):
                close()
    log.info("PX4 parameters: %s", result.summary())
    return result


def _apply_one(link: ByteLink, mav: Any, param: Px4Param, timeout_s: float, retries: int,
               target_system: int, target_component: int) -> ParamOutcome:
    outcome = ParamOutcome(param, "no_echo")
    for attempt in range(1, retries + 2):
        outcome.attempts = attempt
        link.send(param_set_frame(mav, param, target_system, target_component))
        if _await_echo(link, mav, param, outcome, target_system, timeout_s):
            return outcome
        log.debug("PARAM_SET %s: attempt %d got %s", param.name, attempt, outcome.status)
    if outcome.status == "refused":
        log.warning("PX4 kept %s = %s (sent %s)", param.name, outcome.echoed, param.value)
    else:
        log.warning("no PARAM_VALUE for %s after %d attempts (unknown to this PX4?)",
                    param.name, outcome.attempts)
    return outcome


def _await_echo(link: ByteLink, mav: Any, param: Px4Param, outcome: ParamOutcome,
                target_system: int, timeout_s: float) -> bool:
    """Wait up to ``timeout_s`` for this parameter's PARAM_VALUE; True if it matched. A
    mismatching echo ends the wait early (status ``refused``) so the caller resends."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0.0:
        data = link.recv(min(left, 0.05))
        if not data:
            continue
        mismatch = False
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() != "PARAM_VALUE" or msg.get_srcSystem() != target_system:
                continue
            name = msg.param_id if isinstance(msg.param_id, str) else \
                msg.param_id.decode("ascii", "replace")
            if name.rstrip("\x00") != param.name:
                continue
            raw = _payload_head(bytes(msg.get_msgbuf()))  # exact for every int32
            match, outcome.echoed = _echo_matches(param, raw)
            if match:
                outcome.status = "accepted"
                return True
            outcome.status = "refused"  # another value: PX4 kept or clamped it
            mismatch = True
        if mismatch:
            return False
    return False
