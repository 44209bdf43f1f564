"""The compiled fast path of each hot-path message against the reference (pymavlink).

Protocol facts checked: for HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS and
BATTERY_STATUS the compiled packer's frame equals ``msg.pack(mav)`` of the reference message
byte for byte (MAVLink 2 header, seq, sysid/compid, trailing-zero truncation, CRC-16/MCRF4XX
with CRC extra) over seeded random values, every sequence number with the 255 -> 0 wrap, and
integer fields beyond their wire range (saturated as the reference does); non-finite values
are refused with the reference's error; the compiled parsers give the reference decoders'
values bit for bit; the compiled frame scanner gives the general scanner's frames and counters
on clean, corrupted and truncated streams.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.bridge.lockstep import BridgeCounters, HilSender
from hitl_bridge.core.measurements import (
    ActuatorInputs,
    AirspeedSample,
    BaroSample,
    GpsSample,
    ImuSample,
    MagSample,
    SensorFrame,
)
from hitl_bridge.experiments.loopback import build_plant
from hitl_bridge.mavlink import battery_link as bl
from hitl_bridge.mavlink import hil
from hitl_bridge.mavlink.mav import Framer, MavEndpoint, RawFrame
from hitl_bridge.mavlink.transport import memory_pair
from hitl_bridge.mavlink.wire import crc16

N = 1500  #: random samples per message: seq runs 0..N-1, so it wraps 255 -> 0 five times
Buf = NDArray[np.uint8]


def _junk() -> Buf:
    """A buffer full of junk: a packer must write every byte of its frame (a reused buffer)."""
    return np.full(400, 0xAB, dtype=np.uint8)


def _mav(rng: np.random.Generator, seq: int) -> tuple[mavlink2.MAVLink, int, int]:
    sysid, compid = int(rng.integers(0, 256)), int(rng.integers(0, 256))
    mav = mavlink2.MAVLink(None, sysid, compid)
    mav.seq = seq & 0xFF
    return mav, sysid, compid


def _wide(rng: np.random.Generator, scale: float, n: int | None = None) -> NDArray[np.float64]:
    """Values over many magnitudes (each draw 10^U(-3, 0) to 10^U(0, 3) times ``scale``)."""
    size = 1 if n is None else n
    return np.asarray(rng.choice([-1.0, 1.0], size) * scale * 10.0 ** rng.uniform(-3, 3, size))


def test_crc16_is_pymavlink_x25() -> None:
    rng = np.random.default_rng(0)
    for n in (0, 1, 9, 80, 279):
        data = rng.integers(0, 256, n, dtype=np.uint8)
        assert crc16(data, 0, n, 0xFFFF) == mavlink2.x25crc(data.tobytes()).crc


def test_hil_sensor_frames_equal_pymavlink_pack() -> None:
    """Every combination of sensors present, values over six decades, ids 0..255."""
    rng = np.random.default_rng(1)
    fast, ref = hil.HilSensorEncoder(0), hil.HilSensorEncoder(0)
    for seq in range(N):
        sid = int(rng.integers(0, 256)) if seq % 3 == 0 else 0
        fast.sensor_id = ref.sensor_id = sid
        t = int(rng.integers(0, 2**62))
        present = rng.random(4) < 0.6
        acc, gyro, mag = _wide(rng, 10.0, 3), _wide(rng, 1.0, 3), _wide(rng, 0.5, 3)
        sf = SensorFrame(
            time_us=t, imu=ImuSample(t, acc, gyro) if present[0] else None,
            mag=MagSample(t, mag) if present[1] else None,
            baro=BaroSample(t, *_wide(rng, 1000.0, 3).tolist()) if present[2] else None,
            airspeed=AirspeedSample(t, float(_wide(rng, 1.0)[0])) if present[3] else None)
        mav, sysid, compid = _mav(rng, seq)
        want = ref.encode(sf).pack(mav)
        buf, off = _junk(), seq % 7
        got = buf[off:fast.frame_into(sf, buf, off, seq, sysid, compid)].tobytes()
        assert got == want, seq


def _gps(rng: np.random.Generator, k: int) -> GpsSample:
    still = k % 5 == 0  # below COG_MIN_GROUND_SPEED_M_S: cog unknown
    vel = rng.normal(0.0, 0.03, 3) if still else _wide(rng, 30.0, 3)  # beyond 327 m/s: clamps
    return GpsSample(
        time_us=int(rng.integers(0, 2**62)), lat_deg=float(rng.uniform(-90, 90)),
        lon_deg=float(rng.uniform(-180, 180)),
        alt_msl_m=float(_wide(rng, 10000.0)[0]) if k % 2 else float(rng.uniform(-400, 9000)),
        vel_ned_m_s=vel, eph_m=float(abs(_wide(rng, 10.0)[0])),
        epv_m=float(abs(_wide(rng, 10.0)[0])), fix_type=int(rng.integers(0, 7)),
        satellites_visible=int(rng.integers(0, 256)))


def test_hil_gps_frames_equal_pymavlink_pack() -> None:
    """Including alt beyond int32 mm, eph/epv beyond 655 m, velocities beyond 327 m/s (all
    saturate) and a still receiver (cog 65535)."""
    rng = np.random.default_rng(2)
    saturated = unknown_cog = 0
    for seq in range(N):
        g = _gps(rng, seq)
        gid = int(rng.integers(0, 256))
        mav, sysid, compid = _mav(rng, seq)
        msg = hil.encode_hil_gps(g, gid)
        buf, off = _junk(), seq % 5
        got = buf[off:hil.hil_gps_frame(g, buf, off, seq, sysid, compid, gid)].tobytes()
        assert got == msg.pack(mav), seq
        saturated += 32767 in (abs(msg.vn), abs(msg.ve), abs(msg.vd)) or msg.alt == 2**31 - 1
        unknown_cog += msg.cog == 65535
    assert saturated > 50 and unknown_cog > 50  # both branches taken


def test_hil_state_quaternion_frames_equal_pymavlink_pack() -> None:
    """From the plant's truth snapshot (the simulator's input), random states including
    velocities, accelerations and airspeeds that saturate their int16/uint16 fields."""
    plant = build_plant(seed=0)
    rng = np.random.default_rng(3)
    saturated = 0
    for seq in range(N // 3):
        speed = 400.0 if seq % 4 == 0 else 25.0  # > 327.67 m/s saturates vx, vy, vz
        plant.reset(pos_ned_m=rng.uniform(-2000, 2000, 3), euler_rad=rng.uniform(-3, 3, 3),
                    vel_b_m_s=rng.uniform(-speed, speed, 3),
                    omega_frd_rad_s=rng.uniform(-5, 5, 3))
        tr = plant.truth()
        snap = plant.truth_snapshot()
        mav, sysid, compid = _mav(rng, seq + 250)
        msg = hil.encode_hil_state_quaternion(tr)
        buf, off = _junk(), seq % 3
        end = hil.hil_state_quaternion_frame(snap, tr, buf, off, seq + 250, sysid, compid)
        got = buf[off:end].tobytes()
        assert got == msg.pack(mav), seq
        saturated += 32767 in (abs(msg.vx), abs(msg.vy), abs(msg.vz))
    assert saturated >= 20


def test_hil_actuator_controls_frames_equal_pymavlink_pack() -> None:
    """Controls over six decades, NaN passed through (the simulator's channel map has the
    policy), armed or not, lockstep or not, PX4's other mode bits."""
    rng = np.random.default_rng(4)
    for seq in range(N):
        c = _wide(rng, 1.0, 16)
        if seq % 11 == 0:
            c[int(rng.integers(16))] = math.nan
        armed, lockstep = bool(seq % 2), bool(seq % 3)
        mode = None if seq % 4 else int(rng.integers(0, 128))
        t = 2**64 - 1 if seq == 7 else int(rng.integers(0, 2**62))  # uint64: all 64 bits
        mav, sysid, compid = _mav(rng, seq)
        want = hil.encode_hil_actuator_controls(t, c, armed, lockstep, mode).pack(mav)
        buf, off = _junk(), seq % 9
        end = hil.hil_actuator_controls_frame(t, c, armed, buf, off, seq, sysid, compid,
                                              lockstep, mode)
        got = buf[off:end].tobytes()
        assert got == want, seq


def test_battery_status_frames_equal_pymavlink_pack() -> None:
    """1..20 cells (clamped to 14), current beyond 327 A (clamps), remaining beyond 0..1
    (clamps) and unknown values (NaN -> absent / -1)."""
    rng = np.random.default_rng(5)
    for seq in range(N):
        v = float(rng.uniform(0.0, 70.0))
        a = float(_wide(rng, 10.0)[0])
        mah = float(rng.uniform(0.0, 1e6))
        rem = float(rng.uniform(-0.2, 1.2))
        cells = int(rng.integers(1, 21))
        if seq % 7 == 0:
            v, a, mah, rem = (math.nan if rng.random() < 0.5 else x for x in (v, a, mah, rem))
        mav, sysid, compid = _mav(rng, seq)
        want = bl.encode_battery_status(v, a, mah, rem, cells).pack(mav)
        buf, off = _junk(), seq % 4
        end = bl.battery_status_frame(v, a, mah, rem, cells, buf, off, seq, sysid, compid)
        got = buf[off:end].tobytes()
        assert got == want, seq


def test_the_simulator_tick_wraps_seq_and_equals_the_reference() -> None:
    """300 ticks of :class:`HilSender` (GPS, truth, battery, sensor in one write): pymavlink
    parses every frame, the sequence runs on by one per frame through 255 -> 0, and each
    frame is the reference message packed with that seq."""
    plant = build_plant(seed=2)
    a, b = memory_pair("seq", threaded=False)
    ep = MavEndpoint(a, 1, 51)
    sender = HilSender(ep, BridgeCounters())
    sender.set_state_interval(plant.dt_us)
    parser = mavlink2.MAVLink(None, 2, 1)
    ref_enc = hil.HilSensorEncoder(0)
    mav = mavlink2.MAVLink(None, 1, 51)
    seqs: list[int] = []
    sampled: list[SensorFrame] = []
    sample = plant.sample_sensors

    def sample_and_keep() -> SensorFrame:
        sampled.append(sample())
        return sampled[-1]

    plant.sample_sensors = sample_and_keep  # type: ignore[method-assign]
    for _ in range(300):
        sender.send_tick(plant)
        sf = sampled[-1]
        data = b.recv(0.0)
        msgs = parser.parse_buffer(data)
        want = []
        if sf.gps is not None:
            want.append(hil.encode_hil_gps(sf.gps))
        want.append(hil.encode_hil_state_quaternion(plant.truth()))
        if plant.time_us % bl.BATTERY_INTERVAL_US == 0:
            bat = plant.battery
            want.append(bl.encode_battery_status(bat.voltage_v, bat.current_a, bat.consumed_mah,
                                                 bat.remaining, bat.p.cells))
        want.append(ref_enc.encode(sf))
        expected = b""
        for m in want:
            mav.seq = len(seqs) & 0xFF
            seqs.append(mav.seq)
            expected += m.pack(mav)
        assert data == expected
        assert [m.get_seq() for m in msgs] == seqs[-len(want):]
        plant.step(ActuatorInputs.zeros())
    assert len(seqs) > 600 and seqs.count(0) >= 2  # wrapped at least twice


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_refused_as_the_reference_refuses_them(bad: float) -> None:
    buf = np.zeros(256, dtype=np.uint8)
    t = 4000
    sf = SensorFrame(t, imu=ImuSample(t, np.array([0.0, bad, -9.8]), np.zeros(3)))
    with pytest.raises(ValueError, match="HIL_SENSOR imu: non-finite"):
        hil.HilSensorEncoder(0).frame_into(sf, buf, 0, 0, 1, 1)
    with pytest.raises(ValueError, match="HIL_SENSOR imu: non-finite"):
        hil.HilSensorEncoder(0).encode(sf)
    sf = SensorFrame(t, baro=BaroSample(t, 1013.0, bad, 0.0))
    with pytest.raises(ValueError, match="HIL_SENSOR baro: non-finite"):
        hil.HilSensorEncoder(0).frame_into(sf, buf, 0, 0, 1, 1)
    g = GpsSample(t, 47.0, 8.0, bad, np.zeros(3), 1.0, 1.0, 3, 10)
    for call in (lambda: hil.hil_gps_frame(g, buf, 0, 0, 1, 1), lambda: hil.encode_hil_gps(g)):
        with pytest.raises(ValueError, match="HIL_GPS: non-finite"):
            call()
    plant = build_plant(seed=0)
    plant.x[0] = bad  # a diverged state: a one-line error, nothing sent
    plant.step(ActuatorInputs.zeros())
    tr, snap = plant.truth(), plant.truth_snapshot()
    for call in (lambda: hil.hil_state_quaternion_frame(snap, tr, buf, 0, 0, 1, 1),
                 lambda: hil.encode_hil_state_quaternion(tr)):
        with pytest.raises(ValueError, match="HIL_STATE_QUATERNION: non-finite"):
            call()


def test_out_of_range_values_are_refused_as_the_reference_refuses_them() -> None:
    buf = np.zeros(256, dtype=np.uint8)
    g = GpsSample(0, 91.0, 8.0, 400.0, np.zeros(3), 1.0, 1.0, 3, 10)
    with pytest.raises(ValueError, match="out of range"):
        hil.hil_gps_frame(g, buf, 0, 0, 1, 1)
    # beyond float32: pymavlink's struct refuses it, and so does the fast path
    sf = SensorFrame(0, mag=MagSample(0, np.array([1e39, 0.0, 0.0])))
    with pytest.raises(OverflowError):
        hil.HilSensorEncoder(0).encode(sf).pack(mavlink2.MAVLink(None))
    with pytest.raises(OverflowError):
        hil.HilSensorEncoder(0).frame_into(sf, buf, 0, 0, 1, 1)
    c = np.zeros(16)
    c[3] = -1e40
    with pytest.raises(OverflowError):
        hil.hil_actuator_controls_frame(0, c, True, buf, 0, 0, 1, 1)
    with pytest.raises(Exception) as ref:  # noqa: PT011 - whatever struct raises
        bl.encode_battery_status(-5.0, 1.0, 1.0, 0.5, 4).pack(mavlink2.MAVLink(None))
    with pytest.raises(type(ref.value)):
        bl.battery_status_frame(-5.0, 1.0, 1.0, 0.5, 4, buf, 0, 0, 1, 1)


def _raw(frame: bytes) -> RawFrame:
    (f,) = Framer().feed(frame)
    return f


def test_actuator_parser_equals_the_reference_decoder() -> None:
    rng = np.random.default_rng(6)
    mav = mavlink2.MAVLink(None, 1, 1)
    out = np.empty(16)
    for k in range(500):
        c = _wide(rng, 1.0, 16)
        if k % 9 == 0:
            c[k % 16] = math.nan
        t = 2**64 - 1 if k == 3 else int(rng.integers(0, 2**62))
        f = _raw(hil.encode_hil_actuator_controls(t, c, bool(k % 2), bool(k % 3)).pack(mav))
        want = hil.decode_hil_actuator_controls(f)
        assert hil.parse_hil_actuator_controls(f.payload, out) == (want.time_us, want.flags,
                                                                    want.mode)
        np.testing.assert_array_equal(out, want.controls)  # bit for bit, NaN where NaN


def test_battery_parser_equals_the_reference_decoder() -> None:
    rng = np.random.default_rng(7)
    mav = mavlink2.MAVLink(None, 1, 1)
    for k in range(500):
        v = [float(rng.uniform(0, 60)), float(rng.normal(0, 50)), float(rng.uniform(0, 1e5)),
             float(rng.uniform(-0.2, 1.2))]
        if k % 5 == 0:
            v[k % 4] = math.nan
        f = _raw(bl.encode_battery_status(v[0], v[1], v[2], v[3],
                                          int(rng.integers(1, 17))).pack(mav))
        got, remaining = bl.parse_battery_status(f)
        want = bl.decode_battery_status(f)
        np.testing.assert_array_equal(
            [got.voltage_v, got.current_a, got.consumed_mah, got.remaining, got.cells],
            [want.voltage_v, want.current_a, want.consumed_mah, want.remaining, want.cells])
        assert remaining == f.unpack()[17]


def test_sensor_parser_flags_non_finite_values() -> None:
    mav = mavlink2.MAVLink(None, 1, 1)
    dec = hil.HilSensorDecoder()
    msg = hil.HilSensorEncoder(0).encode(SensorFrame(4000))
    msg.time_usec = 2**64 - 1  # uint64: all 64 bits
    assert dec.decode(_raw(msg.pack(mav))).time_us == 2**64 - 1
    assert dec.finite and dec.sensor_id == 0
    msg.zgyro = math.nan  # a sender that does not refuse NaN
    msg.id = 4
    d = dec.decode(_raw(msg.pack(mav)))
    assert not dec.finite and dec.sensor_id == 4 and d.imu is None


def _stream(rng: np.random.Generator, n: int) -> list[bytes]:
    """Chunks of valid frames of the five messages, some with noise before them, truncated,
    with one flipped bit (bad CRC), doubled, or as MAVLink 1."""
    mav = mavlink2.MAVLink(None, 1, 1)
    plant = build_plant(seed=0)
    chunks = []
    enc = hil.HilSensorEncoder(0)
    for k in range(n):
        kind = k % 5
        if kind == 0:
            msg = hil.encode_hil_actuator_controls(k, rng.standard_normal(16), True)
        elif kind == 1:
            msg = enc.encode(SensorFrame(k, imu=ImuSample(k, rng.normal(size=3), np.zeros(3))))
        elif kind == 2:
            msg = hil.encode_hil_gps(_gps(rng, k))
        elif kind == 3:
            msg = hil.encode_hil_state_quaternion(plant.truth())
        else:
            msg = bl.encode_battery_status(48.0, 3.0, 100.0, 0.5, 12)
        good = msg.pack(mav, force_mavlink1=k % 13 == 0)
        r = rng.integers(6)
        if r == 0:
            good = rng.integers(0, 256, 40, dtype=np.uint8).tobytes() + good
        elif r == 1:
            good = good[: rng.integers(1, len(good))]
        elif r == 2:
            bad = bytearray(good)
            bad[rng.integers(len(bad))] ^= 0x10
            good = bytes(bad)
        chunks.append(good + (good if r == 3 else b""))
    return chunks


def test_compiled_scanner_equals_the_general_scanner_with_its_counters() -> None:
    """Same frames and the same LinkCounters (bad_crc, garbage_bytes, unknown_ids, frames_in)
    chunk after chunk, also when several chunks arrive as one read."""
    rng = np.random.default_rng(11)
    chunks = _stream(rng, 3000)
    fast, general = Framer(), Framer(compiled=False)
    for c in chunks:
        assert fast.feed(c) == general.feed(c)
    assert fast.counters == general.counters
    assert fast.counters.bad_crc > 100 and fast.counters.garbage_bytes > 1000
    fast, general = Framer(), Framer(compiled=False)
    for i in range(0, len(chunks), 7):
        data = b"".join(chunks[i:i + 7])
        assert fast.feed(data) == general.feed(data)
    assert fast.counters == general.counters


def test_bad_crc_and_truncated_frames_are_counted_and_skipped() -> None:
    mav = mavlink2.MAVLink(None, 1, 1)
    good = hil.encode_hil_actuator_controls(7, np.full(16, 0.25), True).pack(mav)
    bad = bytearray(good)
    bad[20] ^= 0x01
    framer = Framer()
    (f,) = framer.feed(bytes(bad) + good)  # the bad one is counted, the good one behind kept
    assert f.frame == good and framer.counters.bad_crc == 1 and framer.counters.frames_in == 1
    assert framer.feed(good[:30]) == []  # truncated: held until the rest arrives
    (f,) = framer.feed(good[30:])
    assert f.frame == good and framer.counters.frames_in == 2 and framer.counters.bad_crc == 1


def test_the_simulator_tick_refuses_a_bad_truth_or_sample_and_sends_nothing() -> None:
    """The usual tick (truth and sensor framed by one compiled call) refuses what the
    references refuse, with their one-line cause, and writes nothing to the link."""
    from hitl_bridge.model.layout import O_VEL_NED

    plant = build_plant(seed=1)
    plant.step(ActuatorInputs.zeros())
    a, b = memory_pair("refuse", threaded=False)

    def sender() -> HilSender:
        s = HilSender(MavEndpoint(a, 1, 51), BridgeCounters())
        s.set_state_interval(plant.dt_us)  # the truth due at the first tick sent
        return s

    sender().send_tick(plant)
    assert [f.msg_id for f in Framer().feed(b.recv(0.0))] == [hil.HIL_STATE_QUATERNION.id,
                                                               hil.HIL_SENSOR.id]
    plant.outputs[O_VEL_NED] = math.nan  # a diverged velocity: no sensor reads it this tick
    plant._truth = plant._snap = None  # the same tick's truth, built again
    with pytest.raises(ValueError, match="HIL_STATE_QUATERNION: non-finite"):
        sender().send_tick(plant)
    assert b.recv(0.0) == b""
    plant.outputs[O_VEL_NED] = 0.0
    plant._truth = plant._snap = None
    t = plant.time_us
    bad = SensorFrame(t, imu=ImuSample(t, np.array([0.0, math.inf, -9.8]), np.zeros(3)))
    plant.sample_sensors = lambda: bad  # type: ignore[method-assign]
    with pytest.raises(ValueError, match="HIL_SENSOR imu: non-finite"):
        sender().send_tick(plant)
    assert b.recv(0.0) == b""
    # times the compiled packer's int64 cannot hold: the reference packs a uint64 one and
    # refuses one beyond it, and so does the fast path
    buf = _junk()
    late = SensorFrame(2**63 + 12345, imu=ImuSample(0, np.ones(3), np.zeros(3)))
    assert hil.HilSensorEncoder(0).frames_into(late, buf, 0, 0, 1, 1) is None
    end = hil.HilSensorEncoder(0).frame_into(late, buf, 0, 7, 1, 1)
    mav = mavlink2.MAVLink(None, 1, 1)
    mav.seq = 7
    assert buf[:end].tobytes() == hil.HilSensorEncoder(0).encode(late).pack(mav)
    far = SensorFrame(2**64, imu=ImuSample(0, np.zeros(3), np.zeros(3)))
    with pytest.raises(Exception) as ref:  # noqa: PT011 - whatever struct raises
        hil.HilSensorEncoder(0).encode(far).pack(mavlink2.MAVLink(None))
    with pytest.raises(type(ref.value)):
        hil.HilSensorEncoder(0).frame_into(far, buf, 0, 0, 1, 1)
    with pytest.raises(ValueError, match="truth snapshot needs its time"):
        hil.HilSensorEncoder(0).frames_into(SensorFrame(4000), buf, 0, 0, 1, 1,
                                            plant.truth_snapshot())


def test_decoders_parse_into_a_given_buffer_of_the_right_shape() -> None:
    from hitl_bridge.standin.autopilot_peer import TruthDecoder

    ws = np.zeros(40)
    dec = hil.HilSensorDecoder(ws[3:16])
    assert np.shares_memory(dec.buffer, ws)
    with pytest.raises(ValueError, match=r"float64 \(13,\)"):
        hil.HilSensorDecoder(np.zeros(12))
    with pytest.raises(ValueError, match=r"float64 \(19,\)"):
        TruthDecoder((47.0, 8.0, 400.0), np.zeros(19, dtype=np.float32))
