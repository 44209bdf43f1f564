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
  The start of a read that is whole unsigned MAVLink 2 frames takes the compiled scanner of
  :mod:`.wire` first (one call per read).
* :class:`MavEndpoint`: ``send(msg)`` (pymavlink packing: the reference, and every message off
  the hot path); the hot path's compiled packers (:mod:`.hil`, :mod:`.battery_link`) build
  their frames in :attr:`MavEndpoint.txbuf` and :meth:`MavEndpoint.send_built` sends them in
  one write; ``recv_frames`` (raw, CRC-checked :class:`RawFrame`), ``recv_messages``
  (pymavlink message objects).
* :class:`TlogWriter`: each record is an 8-byte big-endian microsecond timestamp followed by the
  raw frame, as MAVProxy writes and ``mavutil.mavlink_connection(path)`` reads.

The CRC of the general scanner is fastcrc's (pymavlink's dependency); the compiled paths use
:func:`hitl_bridge.mavlink.wire.crc16`, the same CRC. Figures: ``hitl-bridge bench``
(:mod:`hitl_bridge.bench.codec`).
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, NamedTuple, TypeAlias

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.mavlink import wire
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
#: room for one write of the compiled packers (a lockstep tick needs about 300 bytes)
_TXBUF_LEN = 2048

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
_EXTRA_BY_ID = wire.CRC_EXTRA
#: frames one compiled scan takes at most (a lockstep tick writes four)
_MAX_SCAN = 64
#: zero padding for MAVLink 2's trimmed trailing zeros (a payload is at most 255 bytes)
_ZERO_PAD = bytes(255)
_tuple_new = tuple.__new__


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

    Fast path (``compiled=True``, the default): when no partial frame is pending, the whole,
    CRC-valid, unsigned MAVLink 2 frames at the start of a read (a lockstep peer's one write
    per tick) are found by one compiled call (:func:`~hitl_bridge.mavlink.wire.scan_frames`);
    whatever follows the first byte it does not take (a partial frame, noise, v1, signed)
    goes to the general scanner, so the frames and counters are the same either way
    (``compiled=False``: the general scanner only; tests compare the two).
    """

    def __init__(self, counters: LinkCounters | None = None, accept_v1: bool = True, *,
                 compiled: bool = True) -> None:
        self.counters = counters if counters is not None else LinkCounters()
        self.accept_v1 = accept_v1
        self.compiled = compiled
        self._buf = bytearray()
        self._meta = np.zeros((_MAX_SCAN, wire.N_META), dtype=np.int64)

    def reset(self) -> None:
        """Forget a partial frame (e.g. after a reconnect: the new stream starts afresh)."""
        self._buf.clear()

    @property
    def idle(self) -> bool:
        """True if no partial frame is held and the compiled scanner is on: a read may then be
        taken whole by a compiled per-tick reader (:meth:`MavEndpoint.took_frames`)."""
        return self.compiled and not self._buf

    @staticmethod
    def frames_at(data: bytes, meta: wire.I64, k: int) -> list[RawFrame]:
        """The :class:`RawFrame` of each of the first ``k`` rows of ``meta``
        (:func:`~hitl_bridge.mavlink.wire.scan_frames`' rows over ``data``), payloads padded
        (or cut) to their message's full length."""
        out: list[RawFrame] = []
        size = _PAYLOAD_SIZE
        new = _tuple_new
        for start, plen, msg_id, seq, sysid, compid in meta[:k].tolist():
            p0 = start + HEADER_LEN_V2
            full = size[msg_id]
            if plen == full:
                payload = data[p0:p0 + plen]
            elif plen < full:
                payload = data[p0:p0 + plen] + _ZERO_PAD[:full - plen]
            else:
                payload = data[p0:p0 + full]  # extension fields newer than our dialect
            # tuple.__new__ directly: RawFrame's generated __new__ is a Python-level call
            out.append(new(RawFrame, (msg_id, sysid, compid, seq, payload,
                                      data[start:p0 + plen + 2])))
        return out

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
        if self._buf or not data or not self.compiled:
            return self._feed(data)
        if type(data) is not bytes:
            data = bytes(data)
        k, stop = wire.scan_frames(data, _EXTRA_BY_ID, self._meta)
        out: list[RawFrame] = []
        if k:
            out = self.frames_at(data, self._meta, k)
            self.counters.frames_in += k
        if stop < len(data):
            out += self._feed(data[stop:])
        return out

    def _feed(self, data: bytes) -> list[RawFrame]:
        """The general scanner (module doc)."""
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
        #: where the compiled packers build one write's frames (:meth:`send_built`)
        self.txbuf = np.zeros(_TXBUF_LEN, dtype=np.uint8)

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

    def pack(self, msg: MAVLinkMessage) -> bytes:
        """``msg`` packed by pymavlink (MAVLink 2, our sysid/compid/seq, signed if the link
        signs); seq advanced."""
        frame: bytes = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return frame

    def send(self, msg: MAVLinkMessage) -> bytes:
        """Pack ``msg`` with pymavlink (:meth:`pack`) and send it; returns the frame. Use for
        everything off the hot path."""
        frame = self.pack(msg)
        self._write(frame)
        return frame

    @property
    def fast(self) -> bool:
        """True if the compiled packers may write this link's frames (it does not sign)."""
        return not self.mav.signing.sign_outgoing

    def take_seq(self, n: int = 1) -> int:
        """The sequence number of the next frame, advanced by ``n`` frames (wraps at 256)."""
        mav = self.mav
        seq = int(mav.seq)
        mav.seq = (seq + n) & 0xFF
        return seq

    def send_built(self, ends: list[int]) -> bytes:
        """Send the frames the compiled packers built at the start of :attr:`txbuf` (frame i
        ends at ``ends[i]``) in one write; returns the bytes."""
        data = self.txbuf[:ends[-1]].tobytes()
        self.transport.send(data)
        self.counters.frames_out += len(ends)
        if self.tlog is not None:
            start = 0
            for end in ends:
                self.tlog.write(data[start:end])
                start = end
        return data

    def frame_payload(self, msg_cls: type[Any], payload: bytes) -> bytes:
        """Frame a payload packed with ``msg_cls.unpacker`` (full length) as MAVLink 2, exactly
        as pymavlink's ``pack`` would (trailing zeros trimmed, CRC extra), and advance seq
        (the compiled framer; for messages without a compiled packer, e.g. tests' odd
        payloads)."""
        n = len(payload)
        buf = np.zeros(n + wire.OVERHEAD_V2, dtype=np.uint8)
        buf[HEADER_LEN_V2:HEADER_LEN_V2 + n] = np.frombuffer(payload, dtype=np.uint8)
        mid = int(msg_cls.id)
        end = wire.finish_frame(buf, 0, n, mid, int(msg_cls.crc_extra), self.take_seq(),
                                int(self.mav.srcSystem), int(self.mav.srcComponent))
        return buf[:end].tobytes()

    def recv_frames(self, timeout_s: float) -> list[RawFrame]:
        """Wait at most ``timeout_s`` for bytes; return the valid frames they complete (maybe
        none). Garbage, bad CRCs and unknown ids are counted and skipped, never raised."""
        data = self.recv_data(timeout_s)
        return self.frames_of(data) if data else []

    def recv_data(self, timeout_s: float) -> bytes:
        """The first half of :meth:`recv_frames`: wait at most ``timeout_s`` for bytes and
        return them unframed (b"" if none); the framer forgets a partial frame when the
        transport has a new peer. Pass them to :meth:`frames_of`, or, if a compiled per-tick
        reader takes the whole read, account for its frames with :meth:`took_frames`."""
        data = self.transport.recv(timeout_s)
        if self.transport.epoch != self._epoch:
            self._epoch = self.transport.epoch
            self.framer.reset()  # a new peer: a partial frame of the old one is garbage
        return data

    def frames_of(self, data: bytes) -> list[RawFrame]:
        """The frames ``data`` (from :meth:`recv_data`) completes, through the framer (counted
        there), each written to the tlog."""
        frames = self.framer.feed(data)
        if self.tlog is not None:
            for f in frames:
                self.tlog.write(f.frame)
        return frames

    def took_frames(self, data: bytes, meta: wire.I64, k: int) -> None:
        """What :meth:`frames_of` would have done besides framing, for a read a compiled
        reader took whole (``data`` = the ``k`` frames of ``meta``'s rows, back to back, with
        the framer :attr:`~Framer.idle`): the frames counted and written to the tlog."""
        self.counters.frames_in += k
        tlog = self.tlog
        if tlog is not None:
            for start, plen in meta[:k, :2].tolist():
                tlog.write(data[start:start + plen + wire.OVERHEAD_V2])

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


def endpoint(transport: Transport, src_system: int, src_component: int,
             tlog: TlogWriter | None = None) -> MavEndpoint:
    """A :class:`MavEndpoint` (the framer's compiled fast path is on by default)."""
    return MavEndpoint(transport, src_system, src_component, tlog=tlog)
