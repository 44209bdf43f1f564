"""CRC-valid MAVLink frames with extreme field values, for the fuzz test
(tests/test_fuzz_frames.py) and scripts/fuzz_links.py.

For a message class and a valid baseline (the values a handler would act on), :func:`cases`
yields each field in turn set to each extreme of its wire type (floats: NaN, +inf, -inf, 0,
the largest and the most negative finite value; integers: 0, the type's min and max; strings:
empty and 0xFF bytes; arrays: the whole array and its first element), then every field at once
at the k-th extreme of its type. :func:`garbage` makes the non-CRC-valid kinds (random bytes,
mutated and truncated frames, huge length fields). Everything is packed by pymavlink.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

FLT_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
_FLOATS = (math.nan, math.inf, -math.inf, 0.0, FLT_MAX, -FLT_MAX)
_DOUBLES = (math.nan, math.inf, -math.inf, 0.0, 1.7976931348623157e308, -1.7976931348623157e308)


def extremes(ftype: str, length: int = 0) -> tuple[Any, ...]:
    """The extreme values of a pymavlink field type (``float``, ``uint16_t``, ``char`` ...);
    ``length``: a char field's size."""
    if ftype == "float":
        return _FLOATS
    if ftype == "double":
        return _DOUBLES
    if ftype == "char":
        return (b"", b"\xff" * max(length, 1))
    bits = int("".join(ch for ch in ftype if ch.isdigit()))
    if ftype.startswith("u"):
        return (0, 2**bits - 1)
    return (0, -(2 ** (bits - 1)), 2 ** (bits - 1) - 1)


def _zero(ftype: str) -> Any:
    return b"" if ftype == "char" else 0.0 if ftype in ("float", "double") else 0


@dataclass(frozen=True, slots=True)
class Case:
    """One fuzzed message: ``label`` says which field(s) got which value; ``values`` are all
    the message's fields (arrays as lists)."""

    label: str
    values: dict[str, Any]
    cls: type[Any]

    def message(self) -> Any:
        return self.cls(**self.values)


def fields(cls: type[Any]) -> list[tuple[str, str, int]]:
    """(name, type, array length or 0) of each field of a message class, in its declared
    order."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return [(n, t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]


def baseline(cls: type[Any], **given: Any) -> dict[str, Any]:
    """Every field of ``cls`` zero (arrays of zeros, empty strings), then ``given``."""
    out: dict[str, Any] = {}
    for name, ftype, n in fields(cls):
        out[name] = [_zero(ftype)] * n if n and ftype != "char" else _zero(ftype)
    unknown = set(given) - set(out)
    if unknown:
        raise ValueError(f"{cls.msgname}: no fields {sorted(unknown)}")
    out.update(given)
    return out


def cases(cls: type[Any], base: dict[str, Any]) -> Iterator[Case]:
    """The fuzz cases of the module doc, from the valid ``base`` (see :func:`baseline`)."""
    specs = fields(cls)
    for name, ftype, n in specs:
        is_array = bool(n) and ftype != "char"
        for v in extremes(ftype, n):
            vals = dict(base)
            if is_array:
                vals[name] = [v] * n
                yield Case(f"{cls.msgname}.{name}[:]={v!r}", vals, cls)
                vals = dict(base)
                vals[name] = [v] + list(base[name][1:])
                yield Case(f"{cls.msgname}.{name}[0]={v!r}", vals, cls)
            else:
                vals[name] = v
                yield Case(f"{cls.msgname}.{name}={v!r}", vals, cls)
    depth = max(len(extremes(t, n)) for _, t, n in specs)
    for k in range(depth):
        vals = {}
        for name, ftype, n in specs:
            ext = extremes(ftype, n)
            v = ext[k % len(ext)]
            vals[name] = [v] * n if n and ftype != "char" else v
        yield Case(f"{cls.msgname}.*=extreme[{k}]", vals, cls)


def garbage(rng: random.Random, valid: bytes) -> bytes:
    """One chunk that is not a valid frame: random bytes, ``valid`` with a byte flipped, cut
    short, or with a huge length field (the CRC then fails)."""
    kind = rng.randrange(4)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 300))
    if kind == 1:
        b = bytearray(valid)
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
        return bytes(b)
    if kind == 2:
        return valid[:rng.randrange(1, len(valid))]
    b = bytearray(valid)
    b[1] = 255  # payload length field at its largest: the frame "continues" into what follows
    return bytes(b)


def pack(mav: mavlink2.MAVLink, msg: Any) -> bytes:
    """``msg`` packed by pymavlink with ``mav``'s ids and sequence (advanced)."""
    frame: bytes = msg.pack(mav, force_mavlink1=False)
    mav.seq = (mav.seq + 1) & 0xFF
    return frame
