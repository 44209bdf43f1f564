"""The per-tick compiled readers give what the framer and the handlers give (issue 13, item 1).

:meth:`AutopilotPeer.service` takes the usual lockstep read (whole frames ending in the one
clock HIL_SENSOR, at most one HIL_STATE_QUATERNION before it) by one compiled call, and
:meth:`SimBridge.service` the awaited HIL_ACTUATOR_CONTROLS alone the same way; every other read
takes the framer and the handlers. Here the same reads go to a peer (or bridge) with the fast
path and to one without it: recorded simulator traffic with, in between, each kind of read the
fast path must hand over (non-finite sensor, another sensor id, a clock running backwards, a
refused state, two sensors in a read, a frame split over two reads, garbage, a frame after the
sensor, a refused HIL_GPS, a command). The answers must be the same bytes, and every counter,
refusal and kept frame the same, except the count of fast reads, which must be what the
traffic allows."""

from __future__ import annotations

import csv
import math
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from net_helpers import memory_url
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.bridge.lockstep import SimBridge
from hitl_bridge.bridge.sitl_run import RecordingBridge
from hitl_bridge.experiments.loopback import build_autopilot, build_plant
from hitl_bridge.mavlink.hil import (
    ACTUATOR_PAYLOAD_LEN,
    HIL_ACTUATOR_CONTROLS,
    HIL_GPS,
    HIL_SENSOR,
    HIL_STATE_QUATERNION,
    encode_hil_actuator_controls,
    parse_hil_actuator_controls,
    read_actuator_frame,
)
from hitl_bridge.mavlink.mav import Framer, MavEndpoint, TlogWriter
from hitl_bridge.mavlink.transport import memory_pair, open_transport
from hitl_bridge.mavlink.wire import N_META
from hitl_bridge.standin.autopilot_peer import (
    MAX_ALT_MM,
    MAX_SENSOR_GAP_US,
    MIN_ALT_MM,
    AutopilotPeer,
)

TICK_US = 4000


def record_simulator_reads(n_ticks: int, state_interval_us: int) -> list[bytes]:
    """What a SimBridge writes per tick (GPS, truth at ``state_interval_us``, battery,
    sensor), answered with zero controls by a bare endpoint: one entry per write."""
    plant = build_plant(seed=2)
    a, b = memory_pair("rec", max_bytes=1 << 24, threaded=False)
    bridge = SimBridge(plant, a, status_interval_s=1e9, prelock_speed=0)
    far = MavEndpoint(b, 1, 1)
    cmd = mavlink2.MAVLink_command_long_message(0, 0, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                float(HIL_STATE_QUATERNION.id),
                                                float(state_interval_us), 0, 0, 0, 0, 0)
    bridge.service(0.0)
    far.send(cmd)
    reads: list[bytes] = []
    while len(reads) < n_ticks:
        bridge.service(0.0)
        data = b.recv(0.0)
        frames = Framer().feed(data)
        sensor = [f for f in frames if f.msg_id == HIL_SENSOR.id]
        if not sensor:
            continue  # the COMMAND_ACK
        reads.append(data)
        far.send(encode_hil_actuator_controls(int(sensor[0].unpack()[0]), np.zeros(16), False))
    bridge.close()
    return reads


def frames_of(data: bytes) -> list[Any]:
    mav = mavlink2.MAVLink(None, 1, 51)
    return [mav.decode(bytearray(f.frame)) for f in Framer().feed(data)]


def pack(*msgs: Any, seq: int = 0) -> bytes:
    mav = mavlink2.MAVLink(None, 1, 51)
    mav.seq = seq
    return b"".join(m.pack(mav) for m in msgs)


def with_fields(data: bytes, msg_id: int, **fields: Any) -> bytes:
    """The read with these fields of its message ``msg_id`` changed."""
    msgs = frames_of(data)
    for m in msgs:
        if m.get_msgId() == msg_id:
            for k, v in fields.items():
                setattr(m, k, v)
    return pack(*msgs)


def with_sensor(data: bytes, **fields: Any) -> bytes:
    return with_fields(data, HIL_SENSOR.id, **fields)


def with_state(data: bytes, **fields: Any) -> bytes:
    return with_fields(data, HIL_STATE_QUATERNION.id, **fields)


def sensor_of(data: bytes) -> Any:
    return next(m for m in frames_of(data) if m.get_msgId() == HIL_SENSOR.id)


#: (what, build(read of the tick, previous read) -> list of writes, fast reads it allows)
Variant = tuple[str, Callable[[bytes, bytes], list[bytes]], int]
VARIANTS: list[Variant] = [
    ("non-finite accel", lambda d, p: [with_sensor(d, xacc=math.nan)], 0),
    ("another sensor id after the clock", lambda d, p: [d + pack(
        sensor_of(d).__class__(*[getattr(sensor_of(d), n) for n in
                                 HIL_SENSOR.fieldnames[:-1]], 1))], 0),
    ("another sensor id alone", lambda d, p: [with_sensor(d, id=1)], 0),
    ("clock backwards", lambda d, p: [with_sensor(d, time_usec=sensor_of(p).time_usec - TICK_US)],
     0),
    ("clock a day ahead", lambda d, p: [with_sensor(d, time_usec=86_400 * 10**6)], 0),
    ("state not a unit quaternion", lambda d, p: [with_state(d, attitude_quaternion=[0.0] * 4)],
     0),
    ("two clock sensors in one read", lambda d, p: [p + d], 0),
    ("split over two reads", lambda d, p: [d[:37], d[37:]], 0),
    ("garbage first", lambda d, p: [b"\x00\x55" + d], 0),
    ("a heartbeat after the sensor", lambda d, p: [d + pack(
        mavlink2.MAVLink_heartbeat_message(22, 12, 0, 0, 4, 3))], 0),
    ("a command before the sensor", lambda d, p: [pack(mavlink2.MAVLink_command_long_message(
        1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1, 0, 0, 0, 0, 0, 0)) + d], 1),
    ("a refused HIL_GPS before the sensor", lambda d, p: [pack(HIL_GPS(
        0, 3, 950_000_000, 0, 0, 100, 100, 0, 0, 0, 0, 0, 10, 0, 0)) + d], 0),
    ("a HIL_GPS at the edges of its checks", lambda d, p: [pack(HIL_GPS(
        2**63 - 1, 255, -900_000_000, 1_800_000_000, MIN_ALT_MM, 65535, 0, 65535, -32768,
        32767, -1, 65535, 255, 255, 65535)) + d], 1),
    ("a HIL_GPS stamped 2**63", lambda d, p: [pack(HIL_GPS(
        2**63, 3, 0, 0, MAX_ALT_MM, 100, 100, 0, 0, 0, 0, 0, 10, 0, 0)) + d], 0),
    ("two HIL_GPS in one read", lambda d, p: [pack(*[HIL_GPS(
        0, 3, lat, 0, 0, 100, 100, 0, 0, 0, 0, 0, 10, 0, 0) for lat in (1, 2)]) + d], 0),
    ("two states in one read", lambda d, p: [two_states(d, p)], 0),
    ("a state alone, then the sensor alone", lambda d, p: split_state(d), 1),
    ("the clock one past the largest step", lambda d, p: [with_sensor(
        d, time_usec=sensor_of(p).time_usec + MAX_SENSOR_GAP_US + 1)], 0),
    ("a refused BATTERY_STATUS before the sensor", lambda d, p: [pack(
        mavlink2.MAVLink_battery_status_message(0, 0, 0, 2000, [4000] * 10, 100, 10, -1,
                                                120)) + d], 1),
    ("64 frames ending in the sensor", lambda d, p: [padded_to(d, 64)], 1),
    ("65 frames ending in the sensor", lambda d, p: [padded_to(d, 65)], 0),
    ("a sensor longer than our dialect", lambda d, p: [longer_sensor(d)], 1),
    ("a state longer than our dialect", lambda d, p: [longer_state(d)], 1),
]


def padded_to(d: bytes, n: int) -> bytes:
    """The read with heartbeats before it, ``n`` frames in all (the compiled scan takes at
    most 64 frames a read)."""
    hb = mavlink2.MAVLink_heartbeat_message(22, 12, 0, 0, 4, 3)
    return pack(*[hb] * (n - len(frames_of(d)))) + d


def longer_sensor(d: bytes) -> bytes:
    """The read with its HIL_SENSOR carrying three bytes past its 65 (a newer dialect's
    extension fields): framed by hand, CRC included."""
    msgs = frames_of(d)
    (raw,) = [f for f in Framer().feed(pack(msgs[-1]))]
    ep = MavEndpoint(memory_pair("x", threaded=False)[0], 1, 51)
    return pack(*msgs[:-1]) + ep.frame_payload(HIL_SENSOR, raw.payload + b"\x07\x07\x07")


def longer_state(d: bytes) -> bytes:
    """The read with a HIL_STATE_QUATERNION (its own, or one built from its sensor's time)
    carrying three bytes past its 64, before the sensor: framed by hand, CRC included."""
    msgs = frames_of(d)
    states = [m for m in msgs if m.get_msgId() == HIL_STATE_QUATERNION.id]
    state = states[0] if states else HIL_STATE_QUATERNION(
        msgs[-1].time_usec, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 473_977_000, 85_456_000,
        488_000, 0, 0, 0, 0, 0, 0, 0, 0)
    (raw,) = Framer().feed(pack(state))
    ep = MavEndpoint(memory_pair("x", threaded=False)[0], 1, 51)
    rest = [m for m in msgs if m.get_msgId() != HIL_STATE_QUATERNION.id]
    return (pack(*rest[:-1]) + ep.frame_payload(HIL_STATE_QUATERNION, raw.payload + b"\x05" * 3)
            + pack(rest[-1]))
#: the last write: the clock at the largest step it may take (every later write would be
#: behind it)
LAST: Variant = ("the clock at the largest step", lambda d, p: [with_sensor(
    d, time_usec=sensor_of(p).time_usec + MAX_SENSOR_GAP_US)], 1)


def two_states(d: bytes, p: bytes) -> bytes:
    """The read with the previous read's HIL_STATE_QUATERNION (or its own) put first."""
    state = [m for m in frames_of(p) + frames_of(d)
             if m.get_msgId() == HIL_STATE_QUATERNION.id][:1]
    return pack(*state, *frames_of(d))


def split_state(d: bytes) -> list[bytes]:
    """The read as two writes: everything but the sensor, then the sensor alone."""
    msgs = frames_of(d)
    return [pack(*msgs[:-1]), pack(msgs[-1])]


def build_traffic(state_interval_us: int) -> tuple[list[bytes], int]:
    """Recorded reads with each variant in place of one tick; the fast reads they allow."""
    reads = record_simulator_reads(60 + 20 * len(VARIANTS), state_interval_us)
    out = reads[:50]
    fast = 50
    for i, (_, build, allowed) in enumerate(VARIANTS):
        k = 50 + 20 * i
        out += build(reads[k], reads[k - 1])
        fast += allowed
        out += reads[k + 1:k + 20]
        fast += 19
    k = 50 + 20 * len(VARIANTS)
    out += LAST[1](reads[k], reads[k - 1])
    return out, fast + LAST[2]


def serve(reads: list[bytes], fast: bool, estimator: str, tlog: Path) -> dict[str, Any]:
    ap = build_autopilot(hover_alt_m=5.0, estimator=estimator)
    a, b = memory_pair("peer", max_bytes=1 << 24, threaded=False)
    peer = AutopilotPeer(ap, b, tlog=TlogWriter(tlog, clock_us=lambda: 0))
    peer.fast_read = fast
    peer.service(0.0)  # connects: the hello
    hello = a.recv(0.0)
    answers = []
    for data in reads:
        a.send(data)
        peer.service(0.0)
        answers.append(a.recv(0.0))
    counters = peer.counters.as_dict()
    peer.close()
    return {"hello": hello, "answers": answers, "counters": counters, "tlog": tlog.read_bytes(),
            "link": peer.transport.counters.as_dict(), "refused": peer.guard.as_dict(),
            "received": [f.frame for f in peer.received], "battery": peer.battery}


@pytest.fixture(scope="module", params=[4000, 5000], ids=["truth every tick", "PX4's 5 ms"])
def traffic(request: pytest.FixtureRequest) -> tuple[list[bytes], int]:
    return build_traffic(request.param)


@pytest.mark.parametrize("estimator", ["ideal", "sensors"])
def test_peer_fast_read_answers_as_the_framer_and_handlers_do(
        traffic: tuple[list[bytes], int], estimator: str, tmp_path: Path) -> None:
    reads, fast_allowed = traffic
    fast = serve(reads, True, estimator, tmp_path / "fast.tlog")
    slow = serve(reads, False, estimator, tmp_path / "slow.tlog")
    assert fast["hello"] == slow["hello"]
    assert fast["tlog"] == slow["tlog"] and len(fast["tlog"]) > 50_000
    assert len(fast["answers"]) == len(reads)
    for i, (x, y) in enumerate(zip(fast["answers"], slow["answers"], strict=True)):
        assert x == y, f"answer to write {i} differs"
    n_fast = fast["counters"].pop("fast_reads")
    assert slow["counters"].pop("fast_reads") == 0
    assert n_fast == fast_allowed
    assert fast["counters"] == slow["counters"]
    assert fast["link"] == slow["link"]
    assert fast["refused"] == slow["refused"]
    assert fast["received"] == slow["received"]
    assert fast["battery"] == slow["battery"]
    # the variants did reach the checks they were made for
    by_field = fast["refused"]["by_field"]
    for key in ("HIL_SENSOR.xacc", "HIL_SENSOR.time_usec",
                "HIL_STATE_QUATERNION.attitude_quaternion", "HIL_GPS.lat",
                "BATTERY_STATUS.battery_remaining"):
        assert by_field.get(key, 0) >= 1, key
    assert by_field["HIL_SENSOR.time_usec"] == 3  # backwards, a day ahead, one past
    assert fast["counters"]["other_sensor_ids"] == 2
    # one clock sensor per write, but one in the two halves of each split, two in the pair
    # and none in the write of another id alone
    assert fast["counters"]["sensors_in"] == len(reads) - 2 + 1 - 1
    assert fast["link"]["garbage_bytes"] == 2


def test_read_actuator_frame_is_the_framer_and_parser_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    meta = np.zeros((1, N_META), dtype=np.int64)
    payload = np.zeros(ACTUATOR_PAYLOAD_LEN, dtype=np.uint8)
    for i in range(300):
        controls = rng.uniform(-1, 1, 16).astype(np.float32).astype(np.float64)
        controls[rng.integers(0, 17):] = 0.0  # trailing zeros: a trimmed payload
        t = int(rng.integers(0, 2**64, dtype=np.uint64)) if i % 7 == 0 else 4000 * i
        armed = bool(i % 2)
        data = pack(encode_hil_actuator_controls(t, controls, armed, lockstep=bool(i % 3)),
                    seq=i % 256)
        (f,) = Framer().feed(data)
        want = np.empty(16)
        expected = parse_hil_actuator_controls(f.payload, want)
        got = np.empty(16)
        assert read_actuator_frame(data, meta, payload, got) == expected
        assert payload.tobytes() == f.payload
        assert got.tobytes() == want.tobytes()
        assert meta[0].tolist()[:3] == [0, len(data) - 12, HIL_ACTUATOR_CONTROLS.id]
        # anything but that one frame alone is the framer's
        hb = pack(mavlink2.MAVLink_heartbeat_message(22, 12, 0, 0, 4, 3))
        for other in (data + hb, hb + data, data[:-1], b"\x00" + data, hb, data + data):
            assert read_actuator_frame(other, meta, payload, got) is None


@pytest.mark.parametrize("recording", [False, True], ids=["SimBridge", "RecordingBridge"])
def test_bridge_fast_read_steps_as_the_framer_and_handlers_do(recording: bool,
                                                              tmp_path: Path) -> None:
    """The bridge with and without its compiled actuator reader, answered the same way, with
    a heartbeat beside some answers, some answers split over two writes, some in MAVLink 1
    and some signed (neither is the compiled reader's): the same plant, the same hashes and
    counters. ``hitl-bridge sitl``'s RecordingBridge keeps the armed state
    through a hook both paths call: the same truth.csv, armed in it."""
    results = []
    for fast in (True, False):
        plant = build_plant(seed=4)
        url = memory_url(f"br-{fast}")
        truth_csv = tmp_path / f"truth-{fast}.csv"
        bridge = (RecordingBridge(plant, url, truth_csv, status_interval_s=1e9, prelock_speed=0)
                  if recording else SimBridge(plant, url, status_interval_s=1e9,
                                              prelock_speed=0))
        b = open_transport(url)
        bridge.fast_read = fast
        far = MavEndpoint(b, 1, 1)
        v1 = mavlink2.MAVLink(None, 1, 1)
        signer = mavlink2.MAVLink(None, 1, 1)
        signer.signing.secret_key = bytes(range(32))
        signer.signing.link_id = 1
        signer.signing.timestamp = 1
        signer.signing.sign_outgoing = True
        bridge.service(0.0)
        far.send(mavlink2.MAVLink_heartbeat_message(22, 12, 0, 0, 4, 3))
        rng = np.random.default_rng(9)
        for k in range(300):
            bridge.service(0.0)
            (sensor,) = [f for f in far.recv_frames(0.0) if f.msg_id == HIL_SENSOR.id]
            t = int(sensor.unpack()[0])
            controls = np.zeros(16)
            controls[:4] = 0.55 + 0.01 * rng.standard_normal(4)
            if k == 120:
                controls[0] = math.nan  # a channel in use: held, counted
            frame = far.pack(encode_hil_actuator_controls(t, controls, True))
            if k % 50 == 11:  # MAVLink 1, and a signed MAVLink 2 frame: the framer's
                frame = encode_hil_actuator_controls(t, controls, True).pack(
                    v1, force_mavlink1=True)
            elif k % 50 == 19:
                frame = encode_hil_actuator_controls(t, controls, True).pack(signer)
            if k % 25 == 3:
                frame += far.pack(mavlink2.MAVLink_heartbeat_message(22, 12, 0, 0, 4, 3))
            if k % 40 == 7:
                b.send(frame[:20])
                bridge.service(0.0)
                frame = frame[20:]
            b.send(frame)
        bridge.service(0.0)
        s = bridge.summary()
        bridge.close()
        results.append((s, plant.x.copy(), truth_csv.read_text() if recording else ""))
    (fs, fx, ftruth), (ss, sx, struth) = results
    assert ftruth == struth
    if recording:
        rows = list(csv.DictReader(ftruth.splitlines()))
        assert len(rows) >= 60 and rows[-1]["armed"] == "1"
    assert fx.tobytes() == sx.tobytes()
    assert fs["actuator_sha256"] == ss["actuator_sha256"]
    assert ss["bridge"].pop("fast_reads") == 0
    # 300 answers: 12 with a heartbeat, 8 split, 6 MAVLink 1, 6 signed, the rest alone
    assert fs["bridge"].pop("fast_reads") == 300 - 12 - 8 - 6 - 6
    assert fs["bridge"]["actuator_in"] == 300 and fs["bridge"]["steps"] >= 300
    assert fs["bridge"] == ss["bridge"]
    assert fs["link"] == ss["link"]
    assert fs["outputs"] == ss["outputs"] and fs["outputs"]["nonfinite"] == 1
    assert fs["bad_fields"] == ss["bad_fields"]


def _answer_ticks(bridge: SimBridge, sock: socket.socket, n: int, mav: Any,
                  partial_last: bool = False) -> int:
    """Answer ``n`` of the bridge's ticks on ``sock`` (armed, a little thrust), serving the
    bridge in this thread; with ``partial_last`` the last answer is only its first half,
    served until the bridge has read it. Returns the answers written whole."""
    framer = Framer()
    done = 0
    deadline = time.monotonic() + 30.0
    while done < n:
        assert time.monotonic() < deadline, "no tick from the bridge"
        bridge.service(0.01)
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            continue
        for f in framer.feed(data):
            if f.msg_id != HIL_SENSOR.id:
                continue
            controls = np.zeros(16)
            controls[:4] = 0.5 + 0.001 * done
            frame = encode_hil_actuator_controls(int(f.unpack()[0]), controls, True).pack(mav)
            if partial_last and done == n - 1:
                half = frame[:len(frame) // 2]
                want = bridge.transport.counters.bytes_in + len(half)
                sock.sendall(half)
                while bridge.transport.counters.bytes_in < want:  # read: the framer holds it
                    assert time.monotonic() < deadline, "the half answer did not arrive"
                    bridge.service(0.01)
                return done
            sock.sendall(frame)
            done += 1
    return done


def _client(port: int, mav: Any) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setblocking(False)
    sock.sendall(mavlink2.MAVLink_heartbeat_message(22, 12, 0, 0, 4, 3).pack(mav))
    return sock


@pytest.mark.parametrize("how", ["closed", "replaced"])
def test_bridge_fast_read_after_a_reconnect_with_a_partial_frame_pending(how: str) -> None:
    """A PX4 that goes away with half an answer written (its socket closed, or a restarted
    PX4 that connects before the old socket is seen dead): the half is the old peer's and
    is dropped with it, and the new peer's whole answers are the compiled reader's again;
    the same plant and counters with the reader and without it, over real TCP."""
    results = []
    for fast in (True, False):
        plant = build_plant(seed=4)
        bridge = SimBridge(plant, "tcpin://127.0.0.1:0", status_interval_s=1e9,
                           prelock_speed=0, timeout_s=30.0)
        bridge.fast_read = fast
        port = bridge.transport.port  # type: ignore[attr-defined]
        mav = mavlink2.MAVLink(None, 1, 1)
        first = _client(port, mav)
        try:
            assert _answer_ticks(bridge, first, 21, mav, partial_last=True) == 20
            if how == "closed":
                first.close()
            second = _client(port, mavlink2.MAVLink(None, 1, 1))
            try:
                assert _answer_ticks(bridge, second, 30, mav) == 30
                deadline = time.monotonic() + 30.0
                while bridge.counters.steps < 50 and time.monotonic() < deadline:
                    bridge.service(0.01)
            finally:
                second.close()
        finally:
            first.close()
            s = bridge.summary()
            bridge.close()
        results.append((s, plant.x.copy()))
    (fs, fx), (ss, sx) = results
    assert fs["bridge"]["epochs"] == ss["bridge"]["epochs"] == 2
    assert fs["bridge"]["steps"] == ss["bridge"]["steps"] == 50  # 20, then 30 from tick 0
    assert fx.tobytes() == sx.tobytes()
    assert fs["actuator_sha256"] == ss["actuator_sha256"]
    assert ss["bridge"].pop("fast_reads") == 0
    assert fs["bridge"].pop("fast_reads") == 50
    assert fs["bridge"] == ss["bridge"]
    assert fs["link"]["bad_crc"] == ss["link"]["bad_crc"] == 0
    assert fs["link"]["garbage_bytes"] == ss["link"]["garbage_bytes"] == 0


def test_compiled_gps_read_equals_decode_hil_gps_over_random_fields() -> None:
    """The HIL_GPS the compiled read takes (:func:`_gps_read`) gives decode_hil_gps's values
    bit for bit over random fields, the range edges of the peer's checks included, and
    refuses (writes nothing) what :meth:`AutopilotPeer._gps_frame` refuses or a time from
    2**63 on."""
    from hitl_bridge.mavlink.hil import decode_hil_gps
    from hitl_bridge.standin.autopilot_peer import _G_VEL, _N_G, _gps_read

    rng = np.random.default_rng(13)
    mav = mavlink2.MAVLink(None, 1, 51)
    edges = [(-900_000_000, -1_800_000_000, MIN_ALT_MM), (900_000_000, 1_800_000_000,
                                                           MAX_ALT_MM)]
    for i in range(600):
        lat, lon, alt = edges[i] if i < 2 else (
            int(rng.integers(-900_000_000, 900_000_001)),
            int(rng.integers(-1_800_000_000, 1_800_000_001)),
            int(rng.integers(MIN_ALT_MM, MAX_ALT_MM + 1)))
        u16 = [int(v) for v in rng.integers(0, 65536, 4)]
        i16 = [int(v) for v in rng.integers(-32768, 32768, 3)]
        u8 = [int(v) for v in rng.integers(0, 256, 3)]
        t = int(rng.integers(0, 2**63 - 1))
        msg = HIL_GPS(t, u8[0], lat, lon, alt, u16[0], u16[1], u16[2], *i16, u16[3], u8[1],
                      u8[2], 0)
        (raw,) = Framer().feed(msg.pack(mav))
        ref = decode_hil_gps(raw)
        out = np.full(_N_G, -7.0)
        assert _gps_read(raw.payload, out) == ref.time_us
        got = out.tolist()
        assert got[:3] == [ref.lat_deg, ref.lon_deg, ref.alt_msl_m]
        assert out[_G_VEL:_G_VEL + 3].tobytes() == ref.vel_ned_m_s.tobytes()
        assert got[6:] == [ref.eph_m, ref.epv_m, ref.fix_type, ref.satellites_visible]
    for t, lat, lon, alt in [(0, 900_000_001, 0, 0), (0, 0, -1_800_000_001, 0),
                             (0, 0, 0, MIN_ALT_MM - 1), (0, 0, 0, MAX_ALT_MM + 1),
                             (2**63, 0, 0, 0)]:
        (raw,) = Framer().feed(HIL_GPS(t, 3, lat, lon, alt, 1, 1, 0, 0, 0, 0, 0, 9, 0,
                                       0).pack(mav))
        out = np.full(_N_G, -7.0)
        assert _gps_read(raw.payload, out) == -1
        assert (out == -7.0).all()
