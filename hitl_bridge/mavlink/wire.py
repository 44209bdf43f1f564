"""Compiled MAVLink 2 framing: the CRC, the frame writer and the frame scanner of the hot path.

pymavlink is the reference codec (``msg.pack(mav)``, ``MAVLink.decode``); this module is the
one fast path beside it, in numba so that a HIL message is packed, framed and sent, or checked
and parsed, in one compiled call without a Python object per message (issue 13). It is written
by hand because no library frames MAVLink from compiled code: pymavlink and fastcrc are called
from Python, one call per field or per buffer.

* :func:`crc16` is CRC-16/MCRF4XX (MAVLink's "x25"), byte for byte pymavlink's ``x25crc``.
* :func:`finish_frame` turns a payload written at ``buf[off + 10:]`` into an unsigned MAVLink 2
  frame in place, as pymavlink's ``MAVLink_message._pack`` does: trailing zero bytes of the
  payload dropped (at least one byte kept), header with seq/sysid/compid, CRC over
  header[1:] + payload + the message's CRC extra.
* :func:`scan_frames` finds the whole, CRC-valid, unsigned MAVLink 2 frames of known ids lying
  back to back from the start of a read and stops at the first byte that is anything else:
  :class:`~hitl_bridge.mavlink.mav.Framer` hands the rest to its general scanner (v1, signed,
  partial frames, noise), so the counters are the same whichever path a byte takes.

The field helpers (:func:`put_int`, :func:`put_f32`, :func:`get_uint`, :func:`get_int`,
:func:`get_u64`, :func:`get_f32`) read and write little-endian wire fields at any byte
offset (a payload starts at offset 10 of a frame, so its fields are not aligned).

The tables come from pymavlink's generated dialect, indexed by message id: the CRC extra
(-1: not in the dialect) and the full payload length (extensions included).
"""

from __future__ import annotations

import math
from typing import Any, TypeAlias

import numpy as np
from numba import njit
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

U8 = NDArray[np.uint8]
#: what the readers take: a uint8 array or the received ``bytes`` themselves (numba reads
#: ``bytes`` in place: no ``np.frombuffer`` per call)
RBuf: TypeAlias = "NDArray[np.uint8] | bytes"
I64 = NDArray[np.int64]
F64 = NDArray[np.float64]

STX_V2 = 0xFD
HEADER_LEN_V2 = 10
#: header + CRC of an unsigned MAVLink 2 frame
OVERHEAD_V2 = HEADER_LEN_V2 + 2
#: the longest unsigned MAVLink 2 frame
MAX_FRAME_V2 = 255 + OVERHEAD_V2

_MAP: dict[int, type] = mavlink2.mavlink_map
#: CRC extra by message id, -1 for an id outside the dialect
CRC_EXTRA: NDArray[np.int16] = np.full(max(_MAP) + 1, -1, dtype=np.int16)
#: full payload length by message id (0 outside the dialect)
PAYLOAD_LEN: NDArray[np.int16] = np.zeros(max(_MAP) + 1, dtype=np.int16)
for _mid, _cls in _MAP.items():
    CRC_EXTRA[_mid] = _cls.crc_extra  # type: ignore[attr-defined]
    PAYLOAD_LEN[_mid] = _cls.unpacker.size  # type: ignore[attr-defined]

# --------------------------------------------------------------------------- fields
@njit(cache=True, inline="always")
def _i64(x: np.integer[Any] | int) -> int:
    """``x`` as a signed 64-bit int in compiled code (numba's ``int()`` of an unsigned
    byte is unsigned, which turns mixed arithmetic into float)."""
    return int(np.int64(x))


@njit(cache=True)
def put_int(buf: U8, i: int, v: int, n: int) -> None:
    """``v`` as ``n`` little-endian bytes (two's complement) at ``buf[i]``."""
    for k in range(n):
        buf[i + k] = (v >> (8 * k)) & 0xFF


@njit(cache=True)
def put_f32(buf: U8, i: int, values: F64, start: int, count: int) -> bool:
    """``values[start:start + count]`` as little-endian float32 at ``buf[i]``; False if one
    overflows float32 (pymavlink's struct refuses it: ``OverflowError``)."""
    f = np.empty(count, dtype=np.float32)
    for k in range(count):
        x = values[start + k]
        f[k] = x
        if math.isinf(f[k]) and not math.isinf(x):
            return False
    b = f.view(np.uint8)
    for k in range(4 * count):
        buf[i + k] = b[k]
    return True


@njit(cache=True)
def get_uint(p: RBuf, i: int, n: int) -> int:
    """An unsigned field of ``n`` <= 7 bytes (uint8..uint32)."""
    v = 0
    for k in range(n):
        v |= _i64(p[i + k]) << (8 * k)
    return v


@njit(cache=True)
def get_u64(p: RBuf, i: int) -> int:
    """A uint64 field (all 64 bits: :func:`get_uint` is signed 64-bit inside)."""
    v = np.uint64(0)
    for k in range(8):
        v |= np.uint64(p[i + k]) << np.uint64(8 * k)
    return int(v)


@njit(cache=True)
def get_int(p: RBuf, i: int, n: int) -> int:
    v = get_uint(p, i, n)
    half = 1 << (8 * n - 1)
    return v - 2 * half if v >= half else v


@njit(cache=True)
def get_f32(p: RBuf, i: int, out: F64, start: int, count: int) -> bool:
    """``count`` little-endian float32 at ``p[i]`` into ``out[start:]`` (exact in float64);
    True if all are finite."""
    f = np.empty(count, dtype=np.float32)
    b = f.view(np.uint8)
    for k in range(4 * count):
        b[k] = p[i + k]
    ok = True
    for k in range(count):
        out[start + k] = f[k]
        if not math.isfinite(f[k]):
            ok = False
    return ok


#: columns of :func:`scan_frames`' output rows
M_START, M_LEN, M_ID, M_SEQ, M_SYSID, M_COMPID = range(6)
N_META = 6


def _crc_table() -> NDArray[np.int64]:
    """The byte-at-a-time table of CRC-16/MCRF4XX (x25's accumulate step applied to each
    byte value from crc 0)."""
    table = np.zeros(256, dtype=np.int64)
    for b in range(256):
        tmp = b
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        table[b] = ((tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return table


#: one entry per byte value: crc' = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
_CRC_TABLE = _crc_table()


@njit(cache=True)
def crc16(buf: RBuf, start: int, end: int, crc: int) -> int:
    """CRC-16/MCRF4XX of ``buf[start:end]`` continued from ``crc`` (0xFFFF to start)."""
    for i in range(start, end):
        crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ _i64(buf[i])) & 0xFF]
    return crc


@njit(cache=True)
def finish_frame(buf: U8, off: int, plen: int, msg_id: int, crc_extra: int, seq: int,
                 sysid: int, compid: int) -> int:
    """Frame the ``plen``-byte payload at ``buf[off + 10:]`` in place (module doc); returns
    the offset just past the frame. ``buf`` must hold ``off + plen + 12`` bytes."""
    p0 = off + HEADER_LEN_V2
    n = plen
    while n > 1 and buf[p0 + n - 1] == 0:
        n -= 1
    buf[off] = STX_V2
    buf[off + 1] = n
    buf[off + 2] = 0
    buf[off + 3] = 0
    buf[off + 4] = seq & 0xFF
    buf[off + 5] = sysid
    buf[off + 6] = compid
    buf[off + 7] = msg_id & 0xFF
    buf[off + 8] = (msg_id >> 8) & 0xFF
    buf[off + 9] = (msg_id >> 16) & 0xFF
    end = p0 + n
    crc = crc16(buf, off + 1, end, 0xFFFF)
    crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ crc_extra) & 0xFF]
    buf[end] = crc & 0xFF
    buf[end + 1] = crc >> 8
    return end + 2


@njit(cache=True)
def scan_frames(data: RBuf, crc_extra: NDArray[np.int16], meta: I64) -> tuple[int, int]:
    """The whole, valid, unsigned MAVLink 2 frames of known ids back to back from
    ``data[0]``, at most ``len(meta)`` of them: one row of ``meta`` each (:data:`M_START`,
    payload length on the wire, id, seq, sysid, compid). Returns (frames found, offset where
    scanning stopped: ``len(data)`` if everything was such frames)."""
    n = len(data)
    i = 0
    k = 0
    while i < n and k < len(meta):
        if data[i] != STX_V2 or n - i < OVERHEAD_V2 or data[i + 2] != 0:
            break
        plen = _i64(data[i + 1])
        msg_id = _i64(data[i + 7]) | (_i64(data[i + 8]) << 8) | (_i64(data[i + 9]) << 16)
        if msg_id >= len(crc_extra) or crc_extra[msg_id] < 0:
            break
        end = i + HEADER_LEN_V2 + plen
        if end + 2 > n:
            break
        crc = crc16(data, i + 1, end, 0xFFFF)
        crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ _i64(crc_extra[msg_id])) & 0xFF]
        if crc != (_i64(data[end]) | (_i64(data[end + 1]) << 8)):
            break
        meta[k, M_START] = i
        meta[k, M_LEN] = plen
        meta[k, M_ID] = msg_id
        meta[k, M_SEQ] = data[i + 4]
        meta[k, M_SYSID] = data[i + 5]
        meta[k, M_COMPID] = data[i + 6]
        k += 1
        i = end + 2
    return k, i


@njit(cache=True)
def padded_payload(data: RBuf, meta: I64, row: int, full: int, out: U8, off: int) -> None:
    """The payload of :func:`scan_frames`' row ``row`` over ``data`` at ``out[off:off + full]``,
    as :class:`~hitl_bridge.mavlink.mav.RawFrame` holds it: the trailing zeros MAVLink 2 trims
    put back, or the extension bytes beyond ``full`` (newer than our dialect) cut."""
    p0 = meta[row, M_START] + HEADER_LEN_V2
    n = min(meta[row, M_LEN], full)
    for k in range(n):
        out[off + k] = data[p0 + k]
    for k in range(n, full):
        out[off + k] = 0
