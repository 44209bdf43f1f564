"""MAVLink framing under noise (hypothesis fuzz), counters, endpoint round trips, .tlog."""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.core.measurements import SensorFrame
from hitl_bridge.mavlink import hil
from hitl_bridge.mavlink.mav import Framer, MavEndpoint, TlogWriter
from hitl_bridge.mavlink.transport import memory_pair

_MAV = mavlink2.MAVLink(None, 1, 1)


def valid_frames(n: int, seed: int) -> list[bytes]:
    """n distinct valid HIL_ACTUATOR_CONTROLS / HEARTBEAT frames (time_usec = index)."""
    rng = random.Random(seed)
    out = []
    for i in range(n):
        if i % 5 == 4:
            msg = _MAV.heartbeat_encode(2, 12, 0, i & 0xFFFF, 4)
        else:
            msg = hil.encode_hil_actuator_controls(i, [rng.random() for _ in range(16)], True)
        out.append(msg.pack(_MAV))
    return out


def corrupt(frame: bytes, rng: random.Random) -> bytes:
    kind = rng.randrange(3)
    if kind == 0:
        # Truncated by >= 3 bytes. (A frame cut by k bytes followed by a frame whose first k
        # bytes equal the cut ones IS a valid frame: no parser can tell. For k = 1 that is a
        # 1/256 chance, hypothesis found it; for k >= 3 it is < 2^-24 per truncation.)
        return frame[: rng.randrange(1, len(frame) - 2)]
    b = bytearray(frame)
    if kind == 1:  # one flipped bit after the start marker
        i = rng.randrange(1, len(b))
        b[i] ^= 1 << rng.randrange(8)
    else:  # a random run of bytes overwritten
        i = rng.randrange(1, len(b))
        b[i:i + 4] = bytes(rng.randrange(256) for _ in range(4))
    return bytes(b)


FRAMES_PER_EXAMPLE = 1000
EXAMPLES = 60  # 60 x (1000 valid + ~1000 damaged) frames > 100,000 frames across the fuzz


@settings(max_examples=EXAMPLES, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), chunk=st.integers(1, 700))
@example(seed=6603, chunk=1)  # a v1 phantom (plen 100 for a 27-byte message) passed the CRC
@example(seed=87840, chunk=1)  # a v2 phantom: a truncated copy's CRC matched by chance
def test_interleaved_garbage_never_raises_and_valid_frames_survive(seed: int, chunk: int) -> None:
    rng = random.Random(seed)
    good = valid_frames(FRAMES_PER_EXAMPLE, seed)
    stream = bytearray()
    expected_times = []
    at = {}  # where each intact frame starts in the stream
    damaged = 0
    for i, f in enumerate(good):
        r = rng.random()
        if r < 0.3:
            stream += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))  # noise
        elif r < 0.8:
            stream += corrupt(good[(i + 7) % len(good)], rng)
            damaged += 1
        at[i] = len(stream)
        stream += f
        if i % 5 != 4:
            expected_times.append(i)
    framer = Framer()
    frames = []
    for k in range(0, len(stream), chunk):  # arbitrary chunking, as a socket delivers it
        frames += framer.feed(bytes(stream[k:k + chunk]))
    # Every intact frame is recovered, whatever precedes it: the framer rescans after each
    # failed candidate. A corrupted copy of an earlier frame can pass only if the damage
    # missed it entirely (a rewrite with the same bytes), or, once in 65,536 damaged
    # candidates, by the 16-bit CRC: a truncated copy whose claimed length runs into the
    # next intact frame and whose CRC matches by chance is a valid frame to any parser, and
    # it swallows the frame it overlaps (seed 87840, chunk 1: the first 29 bytes of one
    # frame and 64 of the next). So: at most 2 such phantoms per example (about 500
    # candidates each: a third is 2.2e-9), and every intact frame missing is overlapped
    # by one; all the others recovered, in order.
    gset = set(good)
    spans, cursor = [], 0
    for rf in frames:
        p = stream.find(rf.frame, cursor)
        assert p >= 0  # every frame is bytes of the stream, in order
        cursor = p + len(rf.frame)
        if rf.frame not in gset:
            spans.append((p, cursor))
    assert len(spans) <= 2
    phantom_times = {f.unpack()[0] for f in frames if f.frame not in gset
                     and f.msg_id == hil.HIL_ACTUATOR_CONTROLS.id}

    def swallowed(i: int) -> bool:
        a, b = at[i], at[i] + len(good[i])
        return any(p < b and a < q for p, q in spans)

    got_times = [f.unpack()[0] for f in frames if f.msg_id == hil.HIL_ACTUATOR_CONTROLS.id
                 and f.frame in gset]
    it = iter(got_times)
    assert all(t in it for t in expected_times if not swallowed(t))
    assert len(got_times) + len(phantom_times) <= len(expected_times) + damaged
    c = framer.counters
    assert c.frames_in == len(frames)
    assert c.garbage_bytes > 0
    assert c.bad_crc + c.unknown_ids > 0 or damaged == 0


@settings(max_examples=200, deadline=None)
@given(data=st.binary(min_size=0, max_size=600))
def test_random_bytes_never_raise(data: bytes) -> None:
    framer = Framer()
    framer.feed(data)
    framer.feed(data[::-1])
    assert len(framer._buf) < 280 + 10  # at most one incomplete frame is held


def test_counters_count_each_kind() -> None:
    good = hil.encode_hil_actuator_controls(1, np.zeros(16), True).pack(_MAV)
    bad = bytearray(good)
    bad[20] ^= 0xFF
    unknown = bytearray(good)
    unknown[7] = 0xFF  # message id 0xFF_00_5D... not in the common dialect
    unknown[8] = 0xFF
    unknown[9] = 0xFF
    framer = Framer()
    frames = framer.feed(b"\x00\x01\x02" + bytes(bad) + bytes(unknown) + good)
    assert len(frames) == 1 and frames[0].frame == good
    c = framer.counters
    assert (c.frames_in, c.bad_crc, c.unknown_ids) == (1, 1, 1)
    assert c.garbage_bytes == 3 + len(bad) + len(unknown)


def test_false_start_does_not_stall_a_lockstep_link() -> None:
    # noise ending in a start marker claiming 255 payload bytes, then the one frame the peer
    # sends before it waits for us: the frame must come out now, not after 255 more bytes
    good = hil.encode_hil_actuator_controls(2, np.zeros(16), True).pack(_MAV)
    frames = Framer().feed(b"\xfd\xff\x00\x00" + good)
    assert [f.frame for f in frames] == [good]


def test_pymavlink_parse_buffer_loses_frames_our_framer_keeps() -> None:
    # documents why the framer exists: a false start swallows the next frame in pymavlink
    good = hil.encode_hil_actuator_controls(3, np.zeros(16), True).pack(_MAV)
    stream = b"\xfd\x10\x00\x00\x00\x01\x01\x6b\x00\x00" + good + good
    mav = mavlink2.MAVLink(None, 2, 1)
    mav.robust_parsing = True
    theirs = [m for m in (mav.parse_buffer(stream) or []) if m.get_type() != "BAD_DATA"]
    ours = Framer().feed(stream)
    assert len(ours) == 2 and len(theirs) < 2


def test_endpoint_round_trip_seq_and_decode() -> None:
    a, b = memory_pair()
    sim, ap = MavEndpoint(a, 1, 1), MavEndpoint(b, 1, 1)
    sim.send(_MAV.heartbeat_encode(6, 8, 0, 0, 4))
    enc = hil.HilSensorEncoder(0)
    frame = SensorFrame(time_us=4000)
    sim.send_built([enc.frame_into(frame, sim.txbuf, 0, sim.take_seq(), 1, 1)])
    msgs = ap.recv_messages(0.1)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "HIL_SENSOR"]
    assert [m.get_seq() for m in msgs] == [0, 1]  # one sequence across both send paths
    assert msgs[1].time_usec == 4000 and msgs[1].fields_updated == 0
    assert sim.counters.frames_out == 2 and ap.counters.frames_in == 2
    assert ap.recv_messages(0.0) == []


def test_tlog_is_readable_by_mavutil(tmp_path: Path) -> None:
    path = tmp_path / "link.tlog"
    a, b = memory_pair()
    clock = iter(range(1_700_000_000_000_000, 1_800_000_000_000_000, 4000))
    tlog = TlogWriter(path, clock_us=lambda: next(clock))
    sim = MavEndpoint(a, 1, 1, tlog=tlog)
    ap = MavEndpoint(b, 1, 1)
    enc = hil.HilSensorEncoder(0)
    for tick in range(5):
        end = enc.frame_into(SensorFrame(time_us=tick * 4000), sim.txbuf, 0, sim.take_seq(), 1, 1)
        sim.send_built([end])
        ap.send(hil.encode_hil_actuator_controls(tick * 4000, np.full(16, 0.5), True))
        sim.recv_frames(0.1)  # received frames are logged too
    sim.close()
    log = mavutil.mavlink_connection(str(path))
    types, times = [], []
    while (m := log.recv_msg()) is not None:
        types.append(m.get_type())
        times.append(m._timestamp)
    assert types == ["HIL_SENSOR", "HIL_ACTUATOR_CONTROLS"] * 5
    # the record timestamps come back (seconds, float64: 1 us resolution at 1.7e9 s)
    np.testing.assert_allclose(np.diff(times), 0.004, atol=2e-6)
    assert path.stat().st_size == sum(8 + len(m.get_msgbuf()) for m in log_msgs(path))


def log_msgs(path: Path) -> list[Any]:
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_msg()) is not None:
        out.append(m)
    return out
