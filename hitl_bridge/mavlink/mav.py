"""MAVLink over a :class:`~hitl_bridge.mavlink.transport.Transport`: framing, counters, .tlog.

pymavlink is the codec: its generated dialect (``pymavlink.dialects.v20.common``) supplies each
message's wire struct, CRC extra and message class, and ``MAVLink.decode`` / ``msg.pack`` are
used for every message that is not on the per-step hot path. What this module adds:

* :class:`Framer`, a MAVLink 1/2 frame scanner that never raises and resynchronises byte by
  byte. pymavlink's ``parse_buffer`` consumes the whole claimed length of a frame that fails its
  CRC (so a false start marker in noise swallows the valid frame behind it), accepts any frame
  with an unknown id without a check (noise becomes phantom messages, PROTOCOL.md), and, without
  ``robust_parsing``, raises on the first garbage byte and then advances one byte per call.
  Here a candidate that fails its CRC or has an unknown id is counted and scanning restarts at
  the next byte; an incomplete candidate is not allowed to stall the link when a complete,
  CRC-valid frame follows it (a lockstep peer waits for our answer and sends nothing more).
* :class:`MavEndpoint`: ``send(msg)`` (pymavlink packing), ``send_payload(cls, payload)`` (the
  fast path: the caller packs the payload with the class's own ``unpacker`` struct, framing and
  CRC are done here with fastcrc, byte-identical to pymavlink's output), ``recv_frames`` (raw,
  CRC-checked :class:`RawFrame`), ``recv_messages`` (pymavlink message objects).
* :class:`TlogWriter`: each record is an 8-byte big-endian microsecond timestamp followed by the
  raw frame, as MAVProxy writes and ``mavutil.mavlink_connection(path)`` reads.

Measured on the 2-core CI box (``hitl-bridge bench``): the fast path frames a HIL_SENSOR in
about a quarter of the time of ``msg.pack(mav)`` and unpacks a frame without building a message
object; see :mod:`hitl_bridge.bench.codec`.
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, NamedTuple, TypeAlias

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.mavlink.transport import LinkCounters, Transport

try:  # pymavlink depends on fastcrc; keep a fallback so a missing wheel is slow, not broken
    import fastcrc

    _mcrf4xx: Callable[[Any, int], int] = fastcrc.crc16.mcrf4xx
except ImportError:  # pragma: no cover - fastcrc is a pymavlink dependency

    def _mcrf4xx(buf: Any, crc: int) -> int:
        acc = mavlink2.x25crc()
        acc.crc = crc
        acc.accumulate(bytes(buf))
        return int(acc.crc)


log = logging.getLogger(__name__)

STX_V1 = 0xFE
STX_V2 = 0xFD
HEADER_LEN_V1 = 6
HEADER_LEN_V2 = 10
SIGNATURE_LEN = 13
#: MAV_TYPE_VTOL_FIXEDROTOR (22; pymavlink 2.4's common.xml still calls it VTOL_RESERVED2):
#: the quadplane type PX4's standard VTOL reports, and both of the stand-in's links
MAV_TYPE_VTOL_FIXEDROTOR = int(getattr(mavlink2, "MAV_TYPE_VTOL_FIXEDROTOR", 22))
IFLAG_SIGNED = 0x01

#: ``pymavlink.dialects.v20.common.MAVLink_message`` (pymavlink ships no type stubs)
MAVLinkMessage: TypeAlias = Any
_MSG_MAP: dict[int, type[Any]] = mavlink2.mavlink_map
_V2_HEADER = struct.Struct("<BBBBBBBHB")
#: CRC extra of each message id as one byte (fed to the CRC after the payload)
_CRC_EXTRA: dict[int, bytes] = {mid: bytes((cls.crc_extra,)) for mid, cls in _MSG_MAP.items()}
#: full payload size of each message (MAVLink 2 extensions included)
_PAYLOAD_SIZE: dict[int, int] = {mid: int(cls.unpacker.size) for mid, cls in _MSG_MAP.items()}


class RawFrame(NamedTuple):
    """One CRC-checked frame of a known message id.

    ``payload`` is the payload zero-padded (or cut) to the message's full wire length, ready
    for ``mavlink_map[msg_id].unpacker.unpack(payload)`` (MAVLink 2 trims trailing zeros on the
    wire). ``frame`` is the raw bytes as received (for logs and forwarding).
    """

    msg_id: int
    sysid: int
    compid: int
    seq: int
    payload: bytes
    frame: bytes

    def unpack(self) -> tuple[Any, ...]:
        """The payload's fields in wire order (pymavlink's ``unpacker``; arrays flattened)."""
        return tuple(_MSG_MAP[self.msg_id].unpacker.unpack(self.payload))


def frame_length(msg_cls: type[Any]) -> int:
    """Full (untrimmed, unsigned) MAVLink 2 frame length of a message class in bytes."""
    return int(msg_cls.unpacker.size) + HEADER_LEN_V2 + 2


_OK, _INCOMPLETE, _BAD, _UNKNOWN = range(4)


class Framer:
    """Turns a byte stream into :class:`RawFrame` objects; counts what it rejects.

    The internal buffer holds at most one incomplete frame (< 280 bytes) between calls.
    ``accept_v1=False`` treats MAVLink 1 frames as garbage (a signed link must refuse them).
    """

    def __init__(self, counters: LinkCounters | None = None, accept_v1: bool = True) -> None:
        self.counters = counters if counters is not None else LinkCounters()
        self.accept_v1 = accept_v1
        self._buf = bytearray()

    def reset(self) -> None:
        """Forget a partial frame (e.g. after a reconnect: the new stream starts afresh)."""
        self._buf.clear()

    def _check(self, buf: bytearray, i: int, n: int) -> tuple[int, int]:
        """Classify the candidate frame at ``buf[i]`` (a start marker): (status, length)."""
        if buf[i] == STX_V2:
            if n - i < HEADER_LEN_V2:
                return _INCOMPLETE, 0
            plen = buf[i + 1]
            incompat = buf[i + 2]
            if incompat & ~IFLAG_SIGNED:
                return _BAD, 0
            msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            hlen = HEADER_LEN_V2
            total = plen + HEADER_LEN_V2 + 2 + (SIGNATURE_LEN if incompat & IFLAG_SIGNED else 0)
        else:
            if n - i < HEADER_LEN_V1:
                return _INCOMPLETE, 0
            plen = buf[i + 1]
            msg_id = buf[i + 5]
            hlen = HEADER_LEN_V1
            total = plen + HEADER_LEN_V1 + 2
        extra = _CRC_EXTRA.get(msg_id)
        if extra is None:
            return _UNKNOWN, 0
        if hlen == HEADER_LEN_V1 and plen > _PAYLOAD_SIZE[msg_id]:
            # A MAVLink 1 frame carries no extensions: longer than the message cannot be. Its
            # 8-bit ids are nearly all known, so noise makes v1 candidates often, and 1 in 65536
            # passes the CRC by chance; hypothesis found one swallowing the real frame behind it.
            return _BAD, 0
        if n - i < total:
            return _INCOMPLETE, 0
        end = i + hlen + plen
        crc = _mcrf4xx(memoryview(buf)[i + 1:end], 0xFFFF)
        crc = _mcrf4xx(extra, crc)
        if crc != buf[end] | (buf[end + 1] << 8):
            return _BAD, 0
        return _OK, total

    def _next_stx(self, buf: bytearray, i: int, n: int) -> int:
        j = buf.find(STX_V2, i)
        if self.accept_v1:
            k = buf.find(STX_V1, i, j if j >= 0 else n)
            if k >= 0:
                return k
        return j

    def _find_complete(self, buf: bytearray, i: int, n: int) -> int:
        """Position of the first complete CRC-valid frame at or after ``i``, or -1."""
        while i < n:
            j = self._next_stx(buf, i, n)
            if j < 0:
                return -1
            if self._check(buf, j, n)[0] == _OK:
                return j
            i = j + 1
        return -1

    def feed(self, data: bytes) -> list[RawFrame]:
        """Add received bytes; return the complete valid frames now available, in order."""
        buf = self._buf
        if data:
            buf += data
        out: list[RawFrame] = []
        c = self.counters
        n = len(buf)
        i = 0
        while i < n:
            j = self._next_stx(buf, i, n)
            if j < 0:
                c.garbage_bytes += n - i
                i = n
                break
            c.garbage_bytes += j - i
            i = j
            status, total = self._check(buf, i, n)
            if status == _OK:
                out.append(self._make(buf, i, total))
                i += total
            elif status == _INCOMPLETE:
                k = self._find_complete(buf, i + 1, n)
                if k < 0:
                    break  # maybe a real frame still arriving: wait for more bytes
                c.garbage_bytes += k - i  # a false start: the frame at k overlaps it
                i = k
            else:
                if status == _BAD:
                    c.bad_crc += 1
                else:
                    c.unknown_ids += 1
                c.garbage_bytes += 1
                i += 1
        del buf[:i]
        c.frames_in += len(out)
        return out

    @staticmethod
    def _make(buf: bytearray, i: int, total: int) -> RawFrame:
        frame = bytes(buf[i:i + total])
        if frame[0] == STX_V2:
            _, plen, _, _, seq, sysid, compid, lo, hi = _V2_HEADER.unpack_from(frame)
            msg_id = lo | (hi << 16)
            payload = frame[HEADER_LEN_V2:HEADER_LEN_V2 + plen]
        else:
            plen, seq, sysid, compid, msg_id = frame[1], frame[2], frame[3], frame[4], frame[5]
            payload = frame[HEADER_LEN_V1:HEADER_LEN_V1 + plen]
        size = _MSG_MAP[msg_id].unpacker.size
        if len(payload) < size:
            payload += bytes(size - len(payload))
        elif len(payload) > size:
            payload = payload[:size]  # extension fields newer than our dialect
        return RawFrame(msg_id, sysid, compid, seq, payload, frame)


class TlogWriter:
    """Writes a MAVLink telemetry log (.tlog): per frame an 8-byte big-endian timestamp in
    microseconds, then the raw frame bytes. ``clock_us`` defaults to wall-clock Unix time (what
    MAVProxy writes and mavutil expects within a few days of the neighbouring records)."""

    def __init__(self, path: str | Path, clock_us: Callable[[], int] | None = None) -> None:
        self.path = Path(path)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self._clock_us = clock_us if clock_us is not None else (lambda: time.time_ns() // 1000)
        self._stamp = struct.Struct(">Q")

    def write(self, frame: bytes, time_us: int | None = None) -> None:
        t = self._clock_us() if time_us is None else time_us
        self._file.write(self._stamp.pack(t) + frame)

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


class MavEndpoint:
    """A MAVLink 2 endpoint over a transport: one writer and one reader (pymavlink holds no
    locks: sequence numbers are per link). Counters are the transport's :class:`LinkCounters`.

    ``src_component`` defaults to 1 (an autopilot component): QGroundControl ignores
    heartbeats from component 0, pymavlink's default.
    """

    def __init__(self, transport: Transport, src_system: int = 1, src_component: int = 1, *,
                 accept_v1: bool = True, tlog: TlogWriter | None = None) -> None:
        self.transport = transport
        self.counters = transport.counters
        self.mav = mavlink2.MAVLink(None, src_system, src_component)
        self.mav.robust_parsing = True
        self.framer = Framer(self.counters, accept_v1=accept_v1)
        self.tlog = tlog
        self._epoch = transport.epoch
        self._prefix: dict[type[Any], tuple[bytes, bytes]] = {}

    @property
    def src_system(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def src_component(self) -> int:
        return int(self.mav.srcComponent)

    def _write(self, frame: bytes) -> None:
        self.transport.send(frame)
        self.counters.frames_out += 1
        if self.tlog is not None:
            self.tlog.write(frame)

    def send(self, msg: MAVLinkMessage) -> bytes:
        """Pack ``msg`` with pymavlink (MAVLink 2, our sysid/compid/seq) and send it; returns
        the frame. Use for everything off the hot path."""
        frame: bytes = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self._write(frame)
        return frame

    def frame_payload(self, msg_cls: type[Any], payload: bytes) -> bytes:
        """Frame a payload packed with ``msg_cls.unpacker`` (full length) as MAVLink 2, exactly
        as pymavlink's ``pack`` would (trailing zeros trimmed, CRC extra), and advance seq."""
        prefix = self._prefix.get(msg_cls)
        if prefix is None:
            mid = int(msg_cls.id)
            prefix = (bytes((mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16)), _CRC_EXTRA[mid])
            self._prefix[msg_cls] = prefix
        body = payload.rstrip(b"\x00") or b"\x00"
        mav = self.mav
        head = bytes((STX_V2, len(body), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent))
        head += prefix[0]
        crc = _mcrf4xx(head[1:] + body + prefix[1], 0xFFFF)
        mav.seq = (mav.seq + 1) & 0xFF
        return head + body + bytes((crc & 0xFF, crc >> 8))

    def send_payload(self, msg_cls: type[Any], payload: bytes) -> bytes:
        """Fast path of :meth:`send`: frame ``payload`` (see :meth:`frame_payload`), send it."""
        frame = self.frame_payload(msg_cls, payload)
        self._write(frame)
        return frame

    def recv_frames(self, timeout_s: float) -> list[RawFrame]:
        """Wait at most ``timeout_s`` for bytes; return the valid frames they complete (maybe
        none). Garbage, bad CRCs and unknown ids are counted and skipped, never raised."""
        data = self.transport.recv(timeout_s)
        if self.transport.epoch != self._epoch:
            self._epoch = self.transport.epoch
            self.framer.reset()  # a new peer: a partial frame of the old one is garbage
        if not data:
            return []
        frames = self.framer.feed(data)
        if self.tlog is not None:
            for f in frames:
                self.tlog.write(f.frame)
        return frames

    def decode(self, frame: RawFrame) -> MAVLinkMessage:
        """pymavlink message object of a frame (already CRC-checked by the framer)."""
        return self.mav.decode(bytearray(frame.frame))

    def recv_messages(self, timeout_s: float) -> list[MAVLinkMessage]:
        """Like :meth:`recv_frames`, decoded by pymavlink. A frame pymavlink refuses (e.g. a
        signed frame while signing is configured and the signature is wrong) is counted as
        ``bad_crc`` and skipped."""
        out: list[MAVLinkMessage] = []
        for f in self.recv_frames(timeout_s):
            try:
                out.append(self.decode(f))
            except mavlink2.MAVError as exc:
                self.counters.bad_crc += 1
                self.counters.frames_in -= 1
                log.debug("%s: frame refused by pymavlink: %s", self.transport.url, exc)
        return out

    def close(self) -> None:
        self.transport.close()
        if self.tlog is not None:
            self.tlog.close()


# --------------------------------------------------------------------------- fast framing
#: per message id: (CRC extra as one byte, full payload length), from pymavlink's dialect
_FAST_INFO: dict[int, tuple[bytes, int]] = {
    mid: (_CRC_EXTRA[mid], int(cls.unpacker.size)) for mid, cls in _MSG_MAP.items()}
#: zero padding for MAVLink 2's trimmed trailing zeros (a payload is at most 255 bytes)
_ZERO_PAD = bytes(255)
_MIN_FRAME_V2 = HEADER_LEN_V2 + 2
_tuple_new = tuple.__new__


class FastFramer(Framer):
    """:class:`Framer` with a fast path for the common case of a lockstep link: the buffer is
    empty and the bytes read are whole, CRC-valid, unsigned MAVLink 2 frames (one write of the
    peer per read). Anything else (a partial frame, noise, v1, signed) takes the general
    scanner, with the same counters and the same result."""

    def feed(self, data: bytes) -> list[RawFrame]:
        if self._buf or not data:
            return super().feed(data)
        out: list[RawFrame] = []
        n = len(data)
        i = 0
        info = _FAST_INFO
        crc16 = _mcrf4xx
        new = _tuple_new
        mv = memoryview(data)
        while i < n:
            if data[i] != STX_V2 or n - i < _MIN_FRAME_V2 or data[i + 2]:
                return self._general(out, data, i)
            plen = data[i + 1]
            end = i + HEADER_LEN_V2 + plen
            msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            entry = info.get(msg_id)
            if entry is None or end + 2 > n or crc16(entry[0], crc16(mv[i + 1:end], 0xFFFF)) \
                    != data[end] | (data[end + 1] << 8):
                return self._general(out, data, i)
            size = entry[1]
            if plen == size:
                payload = data[i + HEADER_LEN_V2:end]
            elif plen < size:
                payload = data[i + HEADER_LEN_V2:end] + _ZERO_PAD[:size - plen]
            else:
                payload = data[i + HEADER_LEN_V2:i + HEADER_LEN_V2 + size]
            # tuple.__new__ directly: RawFrame's generated __new__ is a Python-level call
            out.append(new(RawFrame, (msg_id, data[i + 5], data[i + 6], data[i + 4], payload,
                                      data[i:end + 2])))
            i = end + 2
        self.counters.frames_in += len(out)
        return out

    def _general(self, out: list[RawFrame], data: bytes, i: int) -> list[RawFrame]:
        self.counters.frames_in += len(out)
        return out + super().feed(data[i:])


def endpoint(transport: Transport, src_system: int, src_component: int,
             tlog: TlogWriter | None = None) -> MavEndpoint:
    """A :class:`MavEndpoint` whose framer is a :class:`FastFramer`."""
    ep = MavEndpoint(transport, src_system, src_component, tlog=tlog)
    ep.framer = FastFramer(ep.counters)
    return ep
