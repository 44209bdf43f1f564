"""HIL codec: every field round-trips in its wire unit; frame sizes; fields_updated bits; the fast
path's frames are byte-identical to pymavlink's packing (here on fixed values; over random values
in test_hil_compiled.py); pymavlink decodes what we send."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.core.measurements import (
    AirspeedSample,
    BaroSample,
    GpsSample,
    GroundTruth,
    ImuSample,
    MagSample,
    SensorFrame,
)
from hitl_bridge.mavlink import hil
from hitl_bridge.mavlink.hil import HilSensorEncoder, HilSensorFields
from hitl_bridge.mavlink.mav import Framer, MavEndpoint, RawFrame, frame_length
from hitl_bridge.mavlink.transport import memory_pair

# float32 on the wire: relative resolution 2^-24 ~ 6e-8; 1e-6 leaves margin for rounding.
F32_RTOL = 1e-6


def full_frame(t_us: int = 4000) -> SensorFrame:
    return SensorFrame(
        time_us=t_us,
        imu=ImuSample(t_us, np.array([0.12, -0.34, -9.81]), np.array([0.01, -0.02, 0.5])),
        mag=MagSample(t_us, np.array([0.21, 0.01, 0.42])),
        baro=BaroSample(t_us, pressure_hpa=1001.25, temperature_c=14.5, pressure_alt_m=101.3),
        airspeed=AirspeedSample(t_us, diff_pressure_hpa=0.61),
    )


def gps_sample() -> GpsSample:
    return GpsSample(time_us=200_000, lat_deg=47.3977419, lon_deg=8.5455938, alt_msl_m=488.123,
                     vel_ned_m_s=np.array([3.21, -4.56, 0.78]), eph_m=0.9, epv_m=1.6,
                     fix_type=3, satellites_visible=12)


def truth() -> GroundTruth:
    q = np.array([0.9, 0.1, -0.2, 0.3])
    return GroundTruth(
        time_us=8000, pos_ned_m=np.array([1.0, 2.0, -3.0]), vel_ned_m_s=np.array([12.3, -1.2, 0.4]),
        q_wxyz=q / np.linalg.norm(q), omega_frd_rad_s=np.array([0.1, -0.2, 0.3]),
        accel_frd_m_s2=np.array([0.5, -0.25, -9.80665]), lat_deg=-33.8688197, lon_deg=151.2092955,
        alt_msl_m=52.345, air_vel_frd_m_s=np.array([14.0, 0.5, 0.2]), airspeed_m_s=14.01,
        indicated_airspeed_m_s=13.57, alpha_rad=0.01, beta_rad=0.03, on_ground=False,
    )


def built(pack: Callable[[NDArray[np.uint8], int, int, int, int], int], seq: int = 0,
          sysid: int = 1, compid: int = 1) -> bytes:
    """The frame a compiled packer writes: ``pack(buf, off, seq, sysid, compid)``."""
    buf = np.zeros(256, dtype=np.uint8)
    end = pack(buf, 0, seq, sysid, compid)
    return buf[:end].tobytes()


def sensor_frame(sf: SensorFrame, sensor_id: int = 0,
                 enc: HilSensorEncoder | None = None) -> bytes:
    e = enc if enc is not None else HilSensorEncoder(sensor_id)
    return built(lambda b, o, s, y, c: e.frame_into(sf, b, o, s, y, c))


def gps_frame(g: GpsSample) -> bytes:
    return built(lambda b, o, s, y, c: hil.hil_gps_frame(g, b, o, s, y, c))


def actuator_frame(t_us: int, controls: NDArray[np.float64], armed: bool) -> bytes:
    return built(lambda b, o, s, y, c: hil.hil_actuator_controls_frame(
        t_us, controls, armed, b, o, s, y, c))


def roundtrip(frame: bytes) -> tuple[RawFrame, Any, bytes]:
    """Send a frame on one endpoint, receive it on another: (raw frame, pymavlink msg, bytes)."""
    a, b = memory_pair()
    rx = MavEndpoint(b, 2, 1)
    a.send(frame)
    frames = rx.recv_frames(0.1)
    assert len(frames) == 1
    return frames[0], rx.decode(frames[0]), frame


def test_full_frame_sizes_match_protocol() -> None:
    # PROTOCOL.md: MAVLink 2 frame sizes (full, unsigned). MAVLink 2 trims trailing zero
    # payload bytes on the wire, so these are upper bounds per frame.
    assert frame_length(hil.HIL_SENSOR) == 77
    assert frame_length(hil.HIL_GPS) == 51
    assert frame_length(hil.HIL_ACTUATOR_CONTROLS) == 93
    assert frame_length(hil.HIL_STATE_QUATERNION) == 76


def test_hil_sensor_with_nonzero_id_is_77_bytes_and_id0_is_trimmed() -> None:
    _, _, frame = roundtrip(sensor_frame(full_frame(), 1))
    assert len(frame) == 77
    # id = 0 (last byte) and the high bytes of fields_updated are zero: 3 bytes trimmed
    _, msg, frame = roundtrip(sensor_frame(full_frame(), 0))
    assert len(frame) == 74
    assert msg.id == 0 and msg.fields_updated == 0x1FFF


@pytest.mark.parametrize("sensor_id", [0, 3])
def test_fast_path_is_byte_identical_to_pymavlink_pack(sensor_id: int) -> None:
    enc, ref = HilSensorEncoder(sensor_id), HilSensorEncoder(sensor_id)
    mav = mavlink2.MAVLink(None, 7, 1)
    buf = np.zeros(128, dtype=np.uint8)
    for seq in range(3):
        mav.seq = seq
        expected = ref.encode(full_frame(4000 * seq)).pack(mav)
        assert buf[:enc.frame_into(full_frame(4000 * seq), buf, 0, seq, 7, 1)].tobytes() == \
            expected
    mav.seq = 3
    controls = np.linspace(-1, 1, 16)
    msg = hil.encode_hil_actuator_controls(5, controls, armed=True)
    assert built(lambda b, o, s, y, c: hil.hil_actuator_controls_frame(
        5, controls, True, b, o, s, y, c), 3, 7, 1) == msg.pack(mav)
    mav.seq = 4
    expected = hil.encode_hil_gps(gps_sample()).pack(mav)
    assert built(lambda b, o, s, y, c: hil.hil_gps_frame(gps_sample(), b, o, s, y, c),
                 4, 7, 1) == expected


def test_hil_sensor_round_trip_every_field() -> None:
    f = full_frame(123_456_000)
    raw, msg, _ = roundtrip(sensor_frame(f))
    for decoded in (hil.decode_hil_sensor(raw), hil.decode_hil_sensor(msg)):
        assert decoded.time_us == 123_456_000
        assert f.imu is not None and decoded.imu is not None
        assert_allclose(decoded.imu.accel_frd_m_s2, f.imu.accel_frd_m_s2, rtol=F32_RTOL)
        assert_allclose(decoded.imu.gyro_frd_rad_s, f.imu.gyro_frd_rad_s, rtol=F32_RTOL)
        assert f.mag is not None and decoded.mag is not None
        assert_allclose(decoded.mag.mag_frd_gauss, f.mag.mag_frd_gauss, rtol=F32_RTOL)
        assert f.baro is not None and decoded.baro is not None
        assert_allclose([decoded.baro.pressure_hpa, decoded.baro.temperature_c,
                         decoded.baro.pressure_alt_m],
                        [f.baro.pressure_hpa, f.baro.temperature_c, f.baro.pressure_alt_m],
                        rtol=F32_RTOL)
        assert f.airspeed is not None and decoded.airspeed is not None
        assert_allclose(decoded.airspeed.diff_pressure_hpa, f.airspeed.diff_pressure_hpa,
                        rtol=F32_RTOL)
    # the raw wire fields are what PX4 reads: gauss, hPa, degC
    assert_allclose([msg.xmag, msg.abs_pressure, msg.diff_pressure, msg.temperature],
                    [0.21, 1001.25, 0.61, 14.5], rtol=F32_RTOL)
    assert hil.hil_sensor_id(raw) == 0


def test_fields_updated_bits_and_held_values() -> None:
    enc = HilSensorEncoder(0)
    first = enc.encode(full_frame(4000))
    assert first.fields_updated == 0x1FFF  # bits 0-12
    # next tick: only the IMU sampled; the others repeat their last value with bits cleared
    imu_only = SensorFrame(time_us=8000, imu=ImuSample(8000, np.array([1.0, 2.0, 3.0]),
                                                       np.array([0.1, 0.2, 0.3])))
    m = enc.encode(imu_only)
    assert m.fields_updated == int(HilSensorFields.IMU) == 0b111111
    assert (m.xmag, m.abs_pressure, m.diff_pressure, m.temperature) == (
        first.xmag, first.abs_pressure, first.diff_pressure, first.temperature)
    d = hil.decode_hil_sensor(m)
    assert d.mag is None and d.baro is None and d.airspeed is None and d.imu is not None
    # baro alone: bits 9, 11, 12 (PX4 takes baro only with all three), not 10
    baro_only = SensorFrame(time_us=12000, baro=BaroSample(12000, 990.0, 10.0, 180.0))
    m = enc.encode(baro_only)
    assert m.fields_updated == (1 << 9) | (1 << 11) | (1 << 12)
    assert m.xacc == pytest.approx(1.0)  # held IMU value
    # airspeed alone: bit 10 only
    m = enc.encode(SensorFrame(time_us=16000, airspeed=AirspeedSample(16000, 0.3)))
    assert m.fields_updated == 1 << 10


def test_decoder_needs_all_three_baro_bits() -> None:
    msg = HilSensorEncoder(0).encode(full_frame())
    msg.fields_updated = int(HilSensorFields.ABS_PRESSURE | HilSensorFields.TEMPERATURE)
    assert hil.decode_hil_sensor(msg).baro is None


def _same_sensor_frame(got: SensorFrame, want: SensorFrame) -> None:
    """Field by field, arrays bit for bit (the loopback must not change by a bit)."""
    assert got.time_us == want.time_us and got.gps is None and want.gps is None
    for name in ("imu", "mag", "baro", "airspeed"):
        g, w = getattr(got, name), getattr(want, name)
        assert (g is None) == (w is None), name
        if w is None:
            continue
        for field in type(w).__slots__:
            gv, wv = getattr(g, field), getattr(w, field)
            if isinstance(wv, np.ndarray):
                np.testing.assert_array_equal(gv, wv)
                assert gv.dtype == wv.dtype and gv.shape == wv.shape
            else:
                assert gv == wv and type(gv) is type(wv), (name, field)


def test_reusing_sensor_decoder_equals_decode_hil_sensor() -> None:
    """The peer's fast path (one reused SensorFrame) gives exactly decode_hil_sensor's result
    for every combination of sensors present, tick after tick (a sensor absent this tick must
    be None even though it was present last tick), and refuses another message."""
    enc = HilSensorEncoder(0)
    dec = hil.HilSensorDecoder()
    framer = Framer()
    t = 4000
    frames = [full_frame(t)]
    for imu in (True, False):
        for mag in (True, False):
            for baro in (True, False):
                for air in (False, True):
                    t += 4000
                    f = full_frame(t)
                    frames.append(SensorFrame(
                        time_us=t, imu=f.imu if imu else None, mag=f.mag if mag else None,
                        baro=f.baro if baro else None, airspeed=f.airspeed if air else None))
    out = None
    for i, sf in enumerate(frames):
        if sf.imu is not None:  # different values each tick
            sf.imu.accel_frd_m_s2 = sf.imu.accel_frd_m_s2 + 0.1 * i
        (raw,) = framer.feed(sensor_frame(sf, enc=enc))
        got = dec.decode(raw)
        out = got if out is None else out
        assert got is out
        _same_sensor_frame(got, hil.decode_hil_sensor(raw))
    (raw,) = framer.feed(gps_frame(gps_sample()))
    with pytest.raises(ValueError, match="HIL_SENSOR"):
        dec.decode(raw)


def test_non_finite_sensor_value_is_refused() -> None:
    f = full_frame()
    assert f.mag is not None
    f.mag.mag_frd_gauss[1] = math.nan
    with pytest.raises(ValueError, match="mag"):
        HilSensorEncoder(0).encode(f)


def test_hil_gps_round_trip_and_units() -> None:
    g = gps_sample()
    raw, msg, frame = roundtrip(gps_frame(g))
    assert len(frame) == 48  # id = 0 and yaw = 0 (extension) are the last 3 bytes: trimmed
    assert (msg.lat, msg.lon, msg.alt) == (473977419, 85455938, 488123)  # degE7, mm
    assert (msg.vn, msg.ve, msg.vd) == (321, -456, 78)  # cm/s
    assert msg.vel == round(math.hypot(3.21, 4.56) * 100)
    assert msg.cog == round((math.degrees(math.atan2(-4.56, 3.21)) % 360) * 100)  # cdeg
    assert (msg.eph, msg.epv) == (90, 160)  # cm
    assert (msg.fix_type, msg.satellites_visible, msg.yaw) == (3, 12, 0)
    for d in (hil.decode_hil_gps(raw), hil.decode_hil_gps(msg)):
        # wire resolution: 1e-7 deg, 1 mm, 1 cm/s, 1 cm
        assert_allclose([d.lat_deg, d.lon_deg], [g.lat_deg, g.lon_deg], atol=0.6e-7)
        assert_allclose(d.alt_msl_m, g.alt_msl_m, atol=0.6e-3)
        assert_allclose(d.vel_ned_m_s, g.vel_ned_m_s, atol=0.006)
        assert_allclose([d.eph_m, d.epv_m], [g.eph_m, g.epv_m], atol=0.006)
        assert (d.time_us, d.fix_type, d.satellites_visible) == (200_000, 3, 12)
    # the message-object encoder (constructor order differs from wire order) agrees
    m2 = hil.encode_hil_gps(g)
    assert (m2.lat, m2.fix_type, m2.cog, m2.satellites_visible) == (
        msg.lat, msg.fix_type, msg.cog, msg.satellites_visible)


def test_hil_gps_cog_unknown_when_still() -> None:
    g = gps_sample()
    g.vel_ned_m_s = np.array([0.01, 0.02, -0.5])
    assert hil.encode_hil_gps(g).cog == 65535


def test_hil_state_quaternion_round_trip_and_units() -> None:
    t = truth()
    raw, msg, frame = roundtrip(hil.encode_hil_state_quaternion(t).pack(
        mavlink2.MAVLink(None, 1, 1)))
    assert len(frame) == 76
    assert_allclose(msg.attitude_quaternion, t.q_wxyz, rtol=F32_RTOL)
    assert (msg.vx, msg.vy, msg.vz) == (1230, -120, 40)  # cm/s
    assert (msg.ind_airspeed, msg.true_airspeed) == (1357, 1401)  # cm/s
    assert msg.zacc == -1000  # -1 g specific force = -1000 mG
    assert (msg.xacc, msg.yacc) == (round(0.5 / 9.80665 * 1000), round(-0.25 / 9.80665 * 1000))
    for d in (hil.decode_hil_state_quaternion(raw), hil.decode_hil_state_quaternion(msg)):
        assert_allclose(d.q_wxyz, t.q_wxyz, rtol=F32_RTOL)
        assert_allclose(d.omega_frd_rad_s, t.omega_frd_rad_s, rtol=F32_RTOL)
        assert_allclose([d.lat_deg, d.lon_deg], [t.lat_deg, t.lon_deg], atol=0.6e-7)
        assert_allclose(d.alt_msl_m, t.alt_msl_m, atol=0.6e-3)
        assert_allclose(d.vel_ned_m_s, t.vel_ned_m_s, atol=0.006)
        assert_allclose([d.indicated_airspeed_m_s, d.airspeed_m_s],
                        [t.indicated_airspeed_m_s, t.airspeed_m_s], atol=0.006)
        # 1 mG = 9.8e-3 m/s^2 resolution: half of it
        assert_allclose(d.accel_frd_m_s2, t.accel_frd_m_s2, atol=0.5 * 9.80665e-3)
    m2 = hil.encode_hil_state_quaternion(t)
    assert (m2.lat, m2.vz, m2.zacc) == (msg.lat, msg.vz, msg.zacc)


def test_hil_actuator_controls_round_trip_flags_and_mode() -> None:
    controls = np.array([0.1, 0.2, 0.3, 0.4, 0.5, -1.0, 0.25, -0.75] + [0.0] * 8)
    raw, msg, frame = roundtrip(actuator_frame(64_000, controls, True))
    assert len(frame) == 93  # mode = 128 is the last byte: nothing trimmed
    assert msg.flags == 1 and msg.mode == 128
    for d in (hil.decode_hil_actuator_controls(raw), hil.decode_hil_actuator_controls(msg)):
        assert d.time_us == 64_000 and d.armed and d.lockstep
        assert_allclose(d.controls, controls, rtol=F32_RTOL)
    d = hil.decode_hil_actuator_controls(
        hil.encode_hil_actuator_controls(4000, np.zeros(16), armed=False, lockstep=False))
    assert not d.armed and not d.lockstep and d.mode == 0 and d.flags == 0
    # PX4 sets other mode bits too (custom mode enabled = 1); armed is bit 128 only
    d = hil.decode_hil_actuator_controls(
        hil.encode_hil_actuator_controls(4000, np.zeros(16), armed=False, mode=1 | 16))
    assert not d.armed


def test_decoder_refuses_the_wrong_message() -> None:
    msg = hil.encode_hil_actuator_controls(1, np.zeros(16), armed=True)
    with pytest.raises(ValueError, match="HIL_SENSOR"):
        hil.decode_hil_sensor(msg)


def test_pymavlink_parser_reads_our_frames() -> None:
    # interoperability: pymavlink's own parser (as MAVProxy / mavutil use it) accepts our frames
    from hitl_bridge.experiments.loopback import build_plant

    plant = build_plant(seed=0)
    buf = np.zeros(256, dtype=np.uint8)
    off = HilSensorEncoder(0).frame_into(full_frame(), buf, 0, 0, 1, 1)
    off = hil.hil_gps_frame(gps_sample(), buf, off, 1, 1, 1)
    off = hil.hil_state_quaternion_frame(plant.truth_snapshot(), plant.truth(), buf, off, 2, 1, 1)
    stream = buf[:off].tobytes()
    msgs = mavlink2.MAVLink(None, 2, 1).parse_buffer(stream)
    assert [m.get_type() for m in msgs] == ["HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION"]
    assert [m.get_seq() for m in msgs] == [0, 1, 2]
    assert Framer().feed(stream)[2].msg_id == 115
