"""PX4's HIL messages <-> the plant's dataclasses (SI inside, wire units only here).

Simulator side (encode): HIL_SENSOR (107), HIL_GPS (113), HIL_STATE_QUATERNION (115); decode
HIL_ACTUATOR_CONTROLS (93). Autopilot side (the stand-in autopilot): the inverse of each.

Each message has two encoders with the same field mapping: ``encode_*`` returns a pymavlink
message object (interoperable, ``msg.pack(mav)`` or :meth:`MavEndpoint.send`), and ``*_payload``
returns the wire payload packed with pymavlink's own struct for that message, for
:meth:`MavEndpoint.send_payload` (the per-step fast path, byte-identical on the wire).
Decoders accept either a :class:`~hitl_bridge.mavlink.mav.RawFrame` (fast: one ``struct.unpack``)
or a pymavlink message object.

Wire facts (PROTOCOL.md, mavlink common.xml): magnetometer in gauss, pressures in hPa,
temperature in degC; GPS lat/lon degE7, alt mm MSL, velocities cm/s, cog cdeg (65535 unknown),
eph/epv cm (PX4 divides by 100 and uses metres); HIL_STATE_QUATERNION accelerations in mG.
Encoders raise ``ValueError`` for a non-finite value (a NaN must not reach the autopilot) and
saturate integer fields to their wire type's range.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.measurements import (
    F64,
    AirspeedSample,
    BaroSample,
    GpsSample,
    GroundTruth,
    ImuSample,
    MagSample,
    SensorFrame,
)
from hitl_bridge.mavlink.mav import MAVLinkMessage, RawFrame
from hitl_bridge.model.layout import N_OUT, N_RIGID, O_SPECIFIC, O_VA, O_VEL_NED, X_OMEGA, X_Q

HIL_SENSOR = mavlink2.MAVLink_hil_sensor_message
HIL_GPS = mavlink2.MAVLink_hil_gps_message
HIL_STATE_QUATERNION = mavlink2.MAVLink_hil_state_quaternion_message
HIL_ACTUATOR_CONTROLS = mavlink2.MAVLink_hil_actuator_controls_message

#: standard gravity used for mG (PX4's CONSTANTS_ONE_G)
#: HIL_GPS.cog / eph / epv / vel "unknown"
UINT16_UNKNOWN = 65535
#: choice: below this ground speed the course over ground is noise; send it as unknown
COG_MIN_GROUND_SPEED_M_S = 0.1
#: HIL_GPS.fix_type of a 3D fix
GPS_FIX_3D = 3


class HilSensorFields(enum.IntFlag):
    """HIL_SENSOR.fields_updated bits (mavlink HIL_SENSOR_UPDATED_FLAGS)."""

    XACC = 1 << 0
    YACC = 1 << 1
    ZACC = 1 << 2
    XGYRO = 1 << 3
    YGYRO = 1 << 4
    ZGYRO = 1 << 5
    XMAG = 1 << 6
    YMAG = 1 << 7
    ZMAG = 1 << 8
    ABS_PRESSURE = 1 << 9
    DIFF_PRESSURE = 1 << 10
    PRESSURE_ALT = 1 << 11
    TEMPERATURE = 1 << 12
    RESET = 1 << 31  #: the sender reset its sensor state (not used here)

    ACCEL = XACC | YACC | ZACC
    GYRO = XGYRO | YGYRO | ZGYRO
    IMU = ACCEL | GYRO
    MAG = XMAG | YMAG | ZMAG
    #: PX4 takes the barometer only if all three are set
    BARO = ABS_PRESSURE | PRESSURE_ALT | TEMPERATURE


_IMU, _MAG, _BARO, _DIFF = (int(HilSensorFields.IMU), int(HilSensorFields.MAG),
                             int(HilSensorFields.BARO), int(HilSensorFields.DIFF_PRESSURE))


class HilActuatorControlsFlags(enum.IntFlag):
    """HIL_ACTUATOR_CONTROLS.flags in SITL. (In HITL PX4 sends a bitmask of motor channels.)"""

    LOCKSTEP = 1


#: HIL_ACTUATOR_CONTROLS.mode bit PX4 sets while armed (MAV_MODE_FLAG_SAFETY_ARMED)
MODE_FLAG_SAFETY_ARMED = 128
N_CONTROLS = 16


def _finite(values: tuple[float, ...] | list[float], what: str) -> None:
    # One sum instead of a test per field: a NaN or inf anywhere makes the sum non-finite, and
    # finite sensor values cannot add up to overflow float64.
    if not math.isfinite(sum(values)):
        bad = [v for v in values if not math.isfinite(v)]
        raise ValueError(f"{what}: non-finite value {bad[0]!r} cannot be sent")


def _int(x: float, lo: int, hi: int) -> int:
    v = round(x)
    return lo if v < lo else hi if v > hi else v


def _wire(obj: RawFrame | MAVLinkMessage, cls: type[Any]) -> tuple[Any, ...]:
    """The fields of ``obj`` (a frame or pymavlink message of type ``cls``) in wire order."""
    if isinstance(obj, RawFrame):
        if obj.msg_id != cls.id:
            raise ValueError(f"expected a {cls.msgname} frame, got message id {obj.msg_id}")
        return obj.unpack()
    if obj.get_msgId() != cls.id:
        raise ValueError(f"expected a {cls.msgname} message, got {obj.get_type()}")
    out: list[Any] = []
    for name in cls.ordered_fieldnames:
        value = getattr(obj, name)
        if isinstance(value, list | tuple):
            out.extend(value)
        else:
            out.append(value)
    return tuple(out)


# --------------------------------------------------------------------------- HIL_SENSOR
class HilSensorEncoder:
    """SensorFrame -> HIL_SENSOR. Holds the last sample of each sensor: a sensor that did not
    sample this tick is sent with its previous value and its ``fields_updated`` bits cleared
    (zeros before its first sample). The barometer sets bits 9, 11 and 12 together, the
    airspeed sensor bit 10. ``sensor_id`` 0 is PX4's lockstep clock."""

    def __init__(self, sensor_id: int = 0) -> None:
        if not 0 <= sensor_id <= 255:
            raise ValueError(f"HIL_SENSOR id must be 0..255, got {sensor_id}")
        self.sensor_id = sensor_id
        self._imu = [0.0] * 6
        self._mag = [0.0] * 3
        self._baro = [0.0, 0.0, 0.0]  # abs_pressure hPa, pressure_alt m, temperature degC
        self._diff = 0.0

    def wire(self, frame: SensorFrame) -> tuple[Any, ...]:
        """HIL_SENSOR fields in wire (= constructor) order."""
        flags = 0
        imu, mag, baro, air = frame.imu, frame.mag, frame.baro, frame.airspeed
        if imu is not None:
            self._imu = imu.accel_frd_m_s2.tolist() + imu.gyro_frd_rad_s.tolist()
            _finite(self._imu, "HIL_SENSOR imu")
            flags |= _IMU
        if mag is not None:
            self._mag = mag.mag_frd_gauss.tolist()
            _finite(self._mag, "HIL_SENSOR mag")
            flags |= _MAG
        if baro is not None:
            self._baro = [baro.pressure_hpa, baro.pressure_alt_m, baro.temperature_c]
            _finite(self._baro, "HIL_SENSOR baro")
            flags |= _BARO
        if air is not None:
            self._diff = air.diff_pressure_hpa
            _finite([self._diff], "HIL_SENSOR diff_pressure")
            flags |= _DIFF
        b = self._baro
        return (frame.time_us, *self._imu, *self._mag, b[0], self._diff, b[1], b[2], flags,
                self.sensor_id)

    def encode(self, frame: SensorFrame) -> MAVLinkMessage:
        return HIL_SENSOR(*self.wire(frame))

    def payload(self, frame: SensorFrame) -> bytes:
        return bytes(HIL_SENSOR.unpacker.pack(*self.wire(frame)))


def encode_hil_sensor(frame: SensorFrame, id: int = 0,
                      encoder: HilSensorEncoder | None = None) -> MAVLinkMessage:
    """One HIL_SENSOR from ``frame``. Pass the same ``encoder`` every tick to repeat the last
    values of sensors that did not sample (see :class:`HilSensorEncoder`)."""
    return (encoder if encoder is not None else HilSensorEncoder(id)).encode(frame)


def decode_hil_sensor(msg: RawFrame | MAVLinkMessage) -> SensorFrame:
    """HIL_SENSOR -> SensorFrame with only the sensors whose bits are all set (IMU needs all six
    accel and gyro bits; baro needs 9, 11 and 12, as PX4). ``gps`` is None. Values are the
    float32 of the wire."""
    (t, ax, ay, az, gx, gy, gz, mx, my, mz, p_hpa, dp_hpa, p_alt, temp, flags,
     _id) = _wire(msg, HIL_SENSOR)
    out = SensorFrame(time_us=t)
    if flags & _IMU == _IMU:
        out.imu = ImuSample(t, np.array([ax, ay, az]), np.array([gx, gy, gz]))
    if flags & _MAG == _MAG:
        out.mag = MagSample(t, np.array([mx, my, mz]))
    if flags & _BARO == _BARO:
        out.baro = BaroSample(t, p_hpa, temp, p_alt)
    if flags & _DIFF:
        out.airspeed = AirspeedSample(t, dp_hpa)
    return out


_SENSOR_UNPACK = HIL_SENSOR.unpacker.unpack


class HilSensorDecoder:
    """:func:`decode_hil_sensor` of a :class:`RawFrame` into one reused :class:`SensorFrame`
    (the autopilot's per-tick fast path): the samples are reused objects whose arrays are
    views of one flat float64 buffer (9,) filled by one assignment; a sensor whose bits are
    not all set is None, as in :func:`decode_hil_sensor`, whose values this gives bit for bit.
    Each :meth:`decode` overwrites the previous frame (``gps`` is reset to None), so a
    consumer must copy what it keeps (the sensor estimator copies every value it reads)."""

    def __init__(self) -> None:
        self._buf = np.zeros(9)
        b = self._buf
        self.frame = SensorFrame(time_us=0)
        self._imu = ImuSample(0, b[0:3], b[3:6])
        self._mag = MagSample(0, b[6:9])
        self._baro = BaroSample(0, 0.0, 0.0, 0.0)
        self._air = AirspeedSample(0, 0.0)

    def decode(self, msg: RawFrame) -> SensorFrame:
        """The frame's samples in :attr:`frame` (returned). Raises ``ValueError`` for a frame
        that is not a HIL_SENSOR."""
        if msg.msg_id != HIL_SENSOR.id:
            raise ValueError(f"expected a HIL_SENSOR frame, got message id {msg.msg_id}")
        (t, ax, ay, az, gx, gy, gz, mx, my, mz, p_hpa, dp_hpa, p_alt, temp, flags,
         _id) = _SENSOR_UNPACK(msg.payload)
        self._buf[:] = (ax, ay, az, gx, gy, gz, mx, my, mz)
        out = self.frame
        out.time_us = t
        out.gps = None
        if flags & _IMU == _IMU:
            out.imu = imu = self._imu
            imu.time_us = t
        else:
            out.imu = None
        if flags & _MAG == _MAG:
            out.mag = mag = self._mag
            mag.time_us = t
        else:
            out.mag = None
        if flags & _BARO == _BARO:
            out.baro = baro = self._baro
            baro.time_us = t
            baro.pressure_hpa = p_hpa
            baro.temperature_c = temp
            baro.pressure_alt_m = p_alt
        else:
            out.baro = None
        if flags & _DIFF:
            out.airspeed = air = self._air
            air.time_us = t
            air.diff_pressure_hpa = dp_hpa
        else:
            out.airspeed = None
        return out


def hil_sensor_id(msg: RawFrame | MAVLinkMessage) -> int:
    """The ``id`` field (0 = the lockstep clock instance)."""
    return int(_wire(msg, HIL_SENSOR)[-1])


# --------------------------------------------------------------------------- HIL_GPS
def _hil_gps_wire(gps: GpsSample, gps_id: int) -> tuple[Any, ...]:
    vn, ve, vd = gps.vel_ned_m_s.tolist()
    values = (gps.lat_deg, gps.lon_deg, gps.alt_msl_m, vn, ve, vd, gps.eph_m, gps.epv_m)
    _finite(values, "HIL_GPS")
    if not -90.0 <= gps.lat_deg <= 90.0 or not -180.0 <= gps.lon_deg <= 180.0:
        raise ValueError(f"HIL_GPS: lat/lon ({gps.lat_deg}, {gps.lon_deg}) out of range")
    ground_m_s = math.hypot(vn, ve)
    if ground_m_s >= COG_MIN_GROUND_SPEED_M_S:
        cog_cdeg = _int(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0, 0, 35999)
    else:
        cog_cdeg = UINT16_UNKNOWN
    return (
        gps.time_us,
        _int(gps.lat_deg * 1e7, -(2**31), 2**31 - 1),
        _int(gps.lon_deg * 1e7, -(2**31), 2**31 - 1),
        _int(gps.alt_msl_m * 1000.0, -(2**31), 2**31 - 1),
        _int(gps.eph_m * 100.0, 0, UINT16_UNKNOWN - 1),
        _int(gps.epv_m * 100.0, 0, UINT16_UNKNOWN - 1),
        _int(ground_m_s * 100.0, 0, UINT16_UNKNOWN - 1),
        _int(vn * 100.0, -32767, 32767),
        _int(ve * 100.0, -32767, 32767),
        _int(vd * 100.0, -32767, 32767),
        cog_cdeg,
        gps.fix_type,
        gps.satellites_visible,
        gps_id,
        0,  # yaw: 0 = not available (common.xml)
    )


def encode_hil_gps(gps: GpsSample, id: int = 0) -> MAVLinkMessage:
    """GpsSample -> HIL_GPS (degE7, mm MSL, cm/s, cog cdeg or 65535 below
    :data:`COG_MIN_GROUND_SPEED_M_S`, eph/epv cm, yaw 0 = unknown)."""
    w = _hil_gps_wire(gps, id)
    # constructor order: time_usec, fix_type, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog,
    # satellites_visible, id, yaw
    return HIL_GPS(w[0], w[11], *w[1:11], w[12], w[13], w[14])


def hil_gps_payload(gps: GpsSample, id: int = 0) -> bytes:
    return bytes(HIL_GPS.unpacker.pack(*_hil_gps_wire(gps, id)))


def decode_hil_gps(msg: RawFrame | MAVLinkMessage) -> GpsSample:
    """HIL_GPS -> GpsSample in SI (lat/lon to 1e-7 deg, alt to 1 mm, velocity to 1 cm/s)."""
    t, lat, lon, alt, eph, epv, _vel, vn, ve, vd, _cog, fix, sats, _id, _yaw = _wire(msg, HIL_GPS)
    return GpsSample(
        time_us=t, lat_deg=lat * 1e-7, lon_deg=lon * 1e-7, alt_msl_m=alt * 1e-3,
        vel_ned_m_s=np.array([vn, ve, vd], dtype=np.float64) * 0.01,
        eph_m=eph * 0.01, epv_m=epv * 0.01, fix_type=fix, satellites_visible=sats,
    )


def hil_gps_cog_cdeg(msg: RawFrame | MAVLinkMessage) -> int:
    """The course over ground field (cdeg, 65535 = unknown)."""
    return int(_wire(msg, HIL_GPS)[10])


# --------------------------------------------------------------------------- HIL_STATE_QUATERNION
@dataclass(slots=True)
class TruthSample:
    """What HIL_STATE_QUATERNION carries of :class:`GroundTruth` (SI, float32/int precision)."""

    time_us: int
    q_wxyz: F64  # (4,), body FRD -> NED
    omega_frd_rad_s: F64
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vel_ned_m_s: F64
    indicated_airspeed_m_s: float
    airspeed_m_s: float  # true airspeed
    accel_frd_m_s2: F64  # specific force


def _hil_state_wire(truth: GroundTruth) -> tuple[Any, ...]:
    q = truth.q_wxyz.tolist()
    w = truth.omega_frd_rad_s.tolist()
    v = truth.vel_ned_m_s.tolist()
    a = truth.accel_frd_m_s2.tolist()
    values = (*q, *w, *v, *a, truth.lat_deg, truth.lon_deg, truth.alt_msl_m,
              truth.indicated_airspeed_m_s, truth.airspeed_m_s)
    _finite(values, "HIL_STATE_QUATERNION")
    mg = 1000.0 / G0_M_S2
    return (
        truth.time_us, *q, *w,
        _int(truth.lat_deg * 1e7, -(2**31), 2**31 - 1),
        _int(truth.lon_deg * 1e7, -(2**31), 2**31 - 1),
        _int(truth.alt_msl_m * 1000.0, -(2**31), 2**31 - 1),
        _int(v[0] * 100.0, -32767, 32767),
        _int(v[1] * 100.0, -32767, 32767),
        _int(v[2] * 100.0, -32767, 32767),
        _int(truth.indicated_airspeed_m_s * 100.0, 0, 65535),
        _int(truth.airspeed_m_s * 100.0, 0, 65535),
        _int(a[0] * mg, -32767, 32767),
        _int(a[1] * mg, -32767, 32767),
        _int(a[2] * mg, -32767, 32767),
    )


_STATE_SIZE = int(HIL_STATE_QUATERNION.unpacker.size)
_I32_MIN, _I32_MAX = -(2**31), 2**31 - 1


@njit(cache=True)
def _wire_int(x: float, lo: float, hi: float) -> float:
    # round half to even, as Python's round(); then saturate (as _int)
    v = np.rint(x)
    return lo if v < lo else hi if v > hi else v


@njit(cache=True)
def _state_payload_kernel(snap: F64, ias_m_s: float, time_us: int, buf: NDArray[np.uint8]) -> bool:
    """HIL_STATE_QUATERNION's wire payload (64 bytes, pymavlink's struct layout
    ``<Q4f3f3i3h2H3h``) from a plant truth snapshot (``Plant.truth_snapshot``) into ``buf``;
    the same bytes as ``HIL_STATE_QUATERNION.unpacker.pack(*_hil_state_wire(truth))``.
    Returns False (``buf`` undefined) if a value is not finite."""
    b = N_RIGID
    g = N_RIGID + N_OUT
    va = snap[b + O_VA]
    total = ias_m_s + va + snap[g] + snap[g + 1] + snap[g + 2]
    for i in range(4):
        total += snap[X_Q + i]
    for i in range(3):
        total += snap[X_OMEGA + i] + snap[b + O_VEL_NED + i] + snap[b + O_SPECIFIC + i]
    if not math.isfinite(total):
        return False
    buf[0:8].view(np.uint64)[0] = np.uint64(time_us)
    f32 = buf[8:36].view(np.float32)
    for i in range(4):
        f32[i] = snap[X_Q + i]
    for i in range(3):
        f32[4 + i] = snap[X_OMEGA + i]
    i32 = buf[36:48].view(np.int32)
    i32[0] = np.int32(_wire_int(snap[g] * 1e7, _I32_MIN, _I32_MAX))
    i32[1] = np.int32(_wire_int(snap[g + 1] * 1e7, _I32_MIN, _I32_MAX))
    i32[2] = np.int32(_wire_int(snap[g + 2] * 1000.0, _I32_MIN, _I32_MAX))
    i16 = buf[48:54].view(np.int16)
    for i in range(3):
        i16[i] = np.int16(_wire_int(snap[b + O_VEL_NED + i] * 100.0, -32767.0, 32767.0))
    u16 = buf[54:58].view(np.uint16)
    u16[0] = np.uint16(_wire_int(ias_m_s * 100.0, 0.0, 65535.0))
    u16[1] = np.uint16(_wire_int(va * 100.0, 0.0, 65535.0))
    mg = 1000.0 / G0_M_S2
    acc = buf[58:64].view(np.int16)
    for i in range(3):
        acc[i] = np.int16(_wire_int(snap[b + O_SPECIFIC + i] * mg, -32767.0, 32767.0))
    return True


class HilStatePacker:
    """HIL_STATE_QUATERNION payloads straight from the plant's truth snapshot, one compiled
    call (the simulator's per-tick path when the autopilot asks for the message every tick):
    byte-identical to :func:`hil_state_quaternion_payload` of ``plant.truth()``, which
    raises the same ``ValueError`` for a non-finite value."""

    def __init__(self) -> None:
        self._buf = np.zeros(_STATE_SIZE, dtype=np.uint8)

    def payload(self, snapshot: F64, truth: GroundTruth) -> bytes:
        """``snapshot``: ``plant.truth_snapshot()`` of the same tick as ``truth``."""
        if not _state_payload_kernel(snapshot, truth.indicated_airspeed_m_s, truth.time_us,
                                     self._buf):
            _hil_state_wire(truth)  # raises, naming the value
            raise ValueError("HIL_STATE_QUATERNION: non-finite value cannot be sent")
        return self._buf.tobytes()


def encode_hil_state_quaternion(truth: GroundTruth) -> MAVLinkMessage:
    """GroundTruth -> HIL_STATE_QUATERNION (q w,x,y,z; rad/s; degE7; mm; cm/s; mG)."""
    w = _hil_state_wire(truth)
    return HIL_STATE_QUATERNION(w[0], list(w[1:5]), *w[5:])


def hil_state_quaternion_payload(truth: GroundTruth) -> bytes:
    return bytes(HIL_STATE_QUATERNION.unpacker.pack(*_hil_state_wire(truth)))


def decode_hil_state_quaternion(msg: RawFrame | MAVLinkMessage) -> TruthSample:
    (t, qw, qx, qy, qz, p, q, r, lat, lon, alt, vx, vy, vz, ias, tas, ax, ay,
     az) = _wire(msg, HIL_STATE_QUATERNION)
    g = G0_M_S2 * 1e-3
    return TruthSample(
        time_us=t, q_wxyz=np.array([qw, qx, qy, qz]), omega_frd_rad_s=np.array([p, q, r]),
        lat_deg=lat * 1e-7, lon_deg=lon * 1e-7, alt_msl_m=alt * 1e-3,
        vel_ned_m_s=np.array([vx, vy, vz], dtype=np.float64) * 0.01,
        indicated_airspeed_m_s=ias * 0.01, airspeed_m_s=tas * 0.01,
        accel_frd_m_s2=np.array([ax, ay, az], dtype=np.float64) * g,
    )


# --------------------------------------------------------------------------- HIL_ACTUATOR_CONTROLS
@dataclass(slots=True)
class ActuatorControls:
    """HIL_ACTUATOR_CONTROLS in SI: ``controls`` (16,) PX4 output channels 1..16 (motors 0..1,
    servos -1..1, all 0 while disarmed), ``armed`` from mode bit 128, ``lockstep`` from flags
    bit 0 (SITL only: in HITL ``flags`` is a motor-channel bitmask, kept raw in ``flags``)."""

    time_us: int
    controls: F64
    armed: bool
    lockstep: bool
    mode: int
    flags: int


def _actuator_wire(time_us: int, controls: Any, armed: bool, lockstep: bool,
                   mode: int | None) -> tuple[Any, ...]:
    c = [float(x) for x in controls]
    if len(c) != N_CONTROLS:
        raise ValueError(f"HIL_ACTUATOR_CONTROLS needs {N_CONTROLS} controls, got {len(c)}")
    if mode is None:
        mode = MODE_FLAG_SAFETY_ARMED if armed else 0
    elif armed:
        mode |= MODE_FLAG_SAFETY_ARMED
    flags = int(HilActuatorControlsFlags.LOCKSTEP) if lockstep else 0
    # NaN is passed through on purpose: this is the autopilot side, and the simulator's
    # channel map (outputs.py) has the policy for bad values; tests feed it NaN this way.
    return (time_us, flags, *c, mode)


def encode_hil_actuator_controls(time_us: int, controls: Any, armed: bool,
                                 lockstep: bool = True, mode: int | None = None) -> MAVLinkMessage:
    """Autopilot side: 16 controls -> HIL_ACTUATOR_CONTROLS (``mode`` defaults to just the
    armed bit)."""
    w = _actuator_wire(time_us, controls, armed, lockstep, mode)
    return HIL_ACTUATOR_CONTROLS(w[0], list(w[2:18]), w[18], w[1])


def hil_actuator_controls_payload(time_us: int, controls: Any, armed: bool,
                                  lockstep: bool = True, mode: int | None = None) -> bytes:
    return bytes(HIL_ACTUATOR_CONTROLS.unpacker.pack(
        *_actuator_wire(time_us, controls, armed, lockstep, mode)))


def decode_hil_actuator_controls(msg: RawFrame | MAVLinkMessage) -> ActuatorControls:
    w = _wire(msg, HIL_ACTUATOR_CONTROLS)
    flags, mode = int(w[1]), int(w[18])
    return ActuatorControls(
        time_us=int(w[0]), controls=np.array(w[2:18], dtype=np.float64),
        armed=bool(mode & MODE_FLAG_SAFETY_ARMED),
        lockstep=bool(flags & HilActuatorControlsFlags.LOCKSTEP), mode=mode, flags=flags,
    )
