"""PX4's HIL messages <-> the plant's dataclasses (SI inside, wire units only here).

Simulator side (encode): HIL_SENSOR (107), HIL_GPS (113), HIL_STATE_QUATERNION (115); decode
HIL_ACTUATOR_CONTROLS (93). Autopilot side (the stand-in autopilot): the inverse of each.
(BATTERY_STATUS, the fifth message of the simulator link, is in :mod:`.battery_link`.)

Each message has two implementations with the same field mapping, and no third:

* **the reference**, pymavlink's message objects: ``encode_*`` returns a message
  (``msg.pack(mav)`` or :meth:`MavEndpoint.send`: any link, signed or not, any tool), and
  ``decode_*`` reads a message or a :class:`~hitl_bridge.mavlink.mav.RawFrame` (unpacked with
  pymavlink's own struct for that message);
* **the fast path**, one compiled (numba) call per message and side: ``*_frame`` functions
  (and :meth:`HilSensorEncoder.frame_into`) pack the payload and frame it as an unsigned
  MAVLink 2 frame (:func:`hitl_bridge.mavlink.wire.finish_frame`) into a preallocated buffer,
  byte for byte what ``msg.pack(mav)`` gives for the reference's message; the parsers
  (:class:`HilSensorDecoder`, :func:`parse_hil_actuator_controls`) check and unpack a payload
  into preallocated float64 arrays. tests/mavlink/test_hil_compiled.py holds the two
  together over random values, sequence wrap-around and saturated fields.

A signed link takes the reference path (the fast path writes unsigned frames only).

Wire facts (PROTOCOL.md, mavlink common.xml): magnetometer in gauss, pressures in hPa,
temperature in degC; GPS lat/lon degE7, alt mm MSL, velocities cm/s, cog cdeg (65535 unknown),
eph/epv cm (PX4 divides by 100 and uses metres); HIL_STATE_QUATERNION accelerations in mG.
Encoders raise ``ValueError`` for a non-finite value (a NaN must not reach the autopilot) and
saturate integer fields to their wire type's range; both paths raise the same error (the fast
path, on a value it refuses, runs the reference on the same input to raise it).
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

from hitl_bridge.core.constants import G0_M_S2, RHO0_KG_M3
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
from hitl_bridge.mavlink.wire import (
    CRC_EXTRA,
    HEADER_LEN_V2,
    I64,
    M_ID,
    U8,
    RBuf,
    finish_frame,
    get_f32,
    get_u64,
    get_uint,
    padded_payload,
    put_f32,
    put_int,
    scan_frames,
)
from hitl_bridge.model.layout import (
    N_SNAP,
    O_RHO,
    O_SPECIFIC,
    O_VA,
    O_VEL_NED,
    SNAP_LAT,
    SNAP_OUT,
    X_OMEGA,
    X_Q,
)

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
#: HIL_ACTUATOR_CONTROLS.flags bit: the autopilot runs in lockstep with the simulator
LOCKSTEP_FLAG = int(HilActuatorControlsFlags.LOCKSTEP)


def _finite(values: tuple[float, ...] | list[float], what: str) -> None:
    # One sum instead of a test per field: a NaN or inf anywhere makes the sum non-finite, and
    # finite sensor values cannot add up to overflow float64.
    if not math.isfinite(sum(values)):
        bad = [v for v in values if not math.isfinite(v)]
        raise ValueError(f"{what}: non-finite value {bad[0] if bad else sum(values)!r} cannot "
                         "be sent")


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


# --------------------------------------------------------------------------- compiled helpers
_I32_MIN, _I32_MAX = -(2**31), 2**31 - 1
_RAD_TO_DEG = 180.0 / math.pi  # CPython's math.degrees factor, so both paths round alike
#: fast-path results below zero: a value the reference refuses with ValueError (non-finite,
#: out of range), or one pymavlink's struct refuses (a field outside its wire type)
REFUSED, STRUCT_REFUSED = -1, -2


@njit(cache=True)
def _wire_int(x: float, lo: float, hi: float) -> float:
    # round half to even, as Python's round(); then saturate (as _int)
    v = np.rint(x)
    return lo if v < lo else hi if v > hi else v


#: integers the kernels take (int64); beyond, the reference packs the frame
_U64_HALF = 2**63


def _reference_into(msg: MAVLinkMessage, buf: U8, off: int, seq: int, sysid: int,
                    compid: int) -> int:
    """``msg`` packed by pymavlink with that seq, sysid and compid, copied to ``buf[off]``
    (the fast path's fallback for what its kernels do not take); the offset past it."""
    mav = mavlink2.MAVLink(None, sysid, compid)
    mav.seq = seq & 0xFF
    frame: bytes = msg.pack(mav)
    buf[off:off + len(frame)] = np.frombuffer(frame, dtype=np.uint8)
    return off + len(frame)


def _frame_info(cls: type[Any]) -> tuple[int, int, int]:
    """(message id, full payload length, CRC extra) of a pymavlink message class."""
    return int(cls.id), int(cls.unpacker.size), int(cls.crc_extra)


# --------------------------------------------------------------------------- HIL_SENSOR
_SENSOR_ID, _SENSOR_LEN, _SENSOR_EXTRA = _frame_info(HIL_SENSOR)
#: indices in :class:`HilSensorEncoder`'s held values (HIL_SENSOR's float fields in wire order)
_S_ACC, _S_GYRO, _S_MAG, _S_ABS, _S_DIFF, _S_ALT, _S_TEMP = 0, 3, 6, 9, 10, 11, 12
N_SENSOR_FLOATS = 13
_NO3 = np.zeros(3)  #: stands in for the arrays of a sensor that did not sample (not read)
_NO_SNAPSHOT = np.zeros(1)  #: stands in for the truth snapshot of a tick without the state
#: :func:`_hil_frames_kernel`'s float arguments: barometer (hPa, m, degC), pitot (hPa)
_SC_P, _SC_ALT, _SC_TEMP, _SC_DIFF = range(4)
_N_SC = 4
#: its integer arguments: where the write starts, the sensor's time_usec, fields_updated and
#: id, the first frame's seq, sysid, compid, the state's time_usec (-1: no state frame); and
#: out, the offset past the state frame (-1: the state was refused)
(_IV_OFF, _IV_TIME, _IV_FLAGS, _IV_ID, _IV_SEQ, _IV_SYSID, _IV_COMPID, _IV_STATE_TIME,
 _IV_STATE_END) = range(9)
_N_IV = 9


@njit(cache=True)
def _hil_sensor_kernel(buf: U8, off: int, held: F64, acc: F64, gyro: F64, mag: F64,
                       p_hpa: float, alt_m: float, temp_c: float, diff_hpa: float, time_us: int,
                       flags: int, sensor_id: int, seq: int, sysid: int, compid: int) -> int:
    """This tick's samples into the held values (13,) as :meth:`HilSensorEncoder._update`
    takes them (the arguments of a sensor whose bits are clear are not read), then HIL_SENSOR
    framed at ``buf[off]``; the offset past the frame, or :data:`REFUSED` /
    :data:`STRUCT_REFUSED`. The finiteness test is the reference's: one sum per group of
    fields updated this tick (:meth:`HilSensorEncoder.wire`)."""
    if len(acc) != 3 or len(gyro) != 3 or len(mag) != 3:
        return STRUCT_REFUSED
    if (flags & _IMU) != 0:
        for i in range(3):
            held[_S_ACC + i] = acc[i]
            held[_S_GYRO + i] = gyro[i]
    if (flags & _MAG) != 0:
        for i in range(3):
            held[_S_MAG + i] = mag[i]
    if (flags & _BARO) != 0:
        held[_S_ABS] = p_hpa
        held[_S_ALT] = alt_m
        held[_S_TEMP] = temp_c
    if (flags & _DIFF) != 0:
        held[_S_DIFF] = diff_hpa
    if (flags & _IMU) != 0:
        s = 0.0
        for i in range(6):
            s += held[_S_ACC + i]
        if not math.isfinite(s):
            return REFUSED
    if (flags & _MAG) != 0 and not math.isfinite(held[_S_MAG] + held[_S_MAG + 1]
                                                 + held[_S_MAG + 2]):
        return REFUSED
    if (flags & _BARO) != 0 and not math.isfinite(held[_S_ABS] + held[_S_ALT] + held[_S_TEMP]):
        return REFUSED
    if (flags & _DIFF) != 0 and not math.isfinite(held[_S_DIFF]):
        return REFUSED
    if time_us < 0:
        return STRUCT_REFUSED
    p = off + HEADER_LEN_V2
    put_int(buf, p, time_us, 8)
    if not put_f32(buf, p + 8, held, 0, N_SENSOR_FLOATS):
        return STRUCT_REFUSED
    put_int(buf, p + 60, flags, 4)
    buf[p + 64] = sensor_id
    return finish_frame(buf, off, _SENSOR_LEN, _SENSOR_ID, _SENSOR_EXTRA, seq, sysid, compid)


@njit(cache=True)
def hil_sensor_parse(p: RBuf, out: F64) -> tuple[int, int, int, bool]:
    """A HIL_SENSOR payload (65 bytes): its 13 floats into ``out``; returns (time_usec,
    fields_updated, id, all floats finite). Compiled: callable from other kernels (the
    stand-in's per-tick reader)."""
    ok = get_f32(p, 8, out, 0, N_SENSOR_FLOATS)
    return get_u64(p, 0), get_uint(p, 60, 4), get_uint(p, 64, 1), ok


class HilSensorEncoder:
    """SensorFrame -> HIL_SENSOR. Holds the last sample of each sensor: a sensor that did not
    sample this tick is sent with its previous value and its ``fields_updated`` bits cleared
    (zeros before its first sample). The barometer sets bits 9, 11 and 12 together, the
    airspeed sensor bit 10. ``sensor_id`` 0 is PX4's lockstep clock.

    :meth:`encode` is the reference (a pymavlink message), :meth:`frame_into` the fast path
    (one compiled call: payload and frame into a buffer); both share the held values."""

    def __init__(self, sensor_id: int = 0) -> None:
        if not 0 <= sensor_id <= 255:
            raise ValueError(f"HIL_SENSOR id must be 0..255, got {sensor_id}")
        self.sensor_id = sensor_id
        #: xacc..zacc, xgyro..zgyro, xmag..zmag, abs_pressure hPa, diff_pressure hPa,
        #: pressure_alt m, temperature degC: the last sample of each sensor
        self._held = np.zeros(N_SENSOR_FLOATS)
        #: the compiled packer's scalar arguments (:data:`_SC_P` ..., :data:`_IV_OFF` ...),
        #: passed in two arrays (one call frames the truth and the sensor: 19 arguments else)
        self._sc = np.zeros(_N_SC)
        self._iv = np.zeros(_N_IV, dtype=np.int64)

    def _update(self, frame: SensorFrame) -> int:
        """Take this tick's samples into the held values; the ``fields_updated`` bits."""
        flags = 0
        h = self._held
        imu, mag, baro, air = frame.imu, frame.mag, frame.baro, frame.airspeed
        if imu is not None:
            h[_S_ACC:_S_ACC + 3] = imu.accel_frd_m_s2
            h[_S_GYRO:_S_GYRO + 3] = imu.gyro_frd_rad_s
            flags |= _IMU
        if mag is not None:
            h[_S_MAG:_S_MAG + 3] = mag.mag_frd_gauss
            flags |= _MAG
        if baro is not None:
            h[_S_ABS] = baro.pressure_hpa
            h[_S_ALT] = baro.pressure_alt_m
            h[_S_TEMP] = baro.temperature_c
            flags |= _BARO
        if air is not None:
            h[_S_DIFF] = air.diff_pressure_hpa
            flags |= _DIFF
        return flags

    def _check(self, flags: int) -> None:
        h = self._held.tolist()
        if flags & _IMU:
            _finite(h[_S_ACC:_S_ACC + 6], "HIL_SENSOR imu")
        if flags & _MAG:
            _finite(h[_S_MAG:_S_MAG + 3], "HIL_SENSOR mag")
        if flags & _BARO:
            _finite([h[_S_ABS], h[_S_ALT], h[_S_TEMP]], "HIL_SENSOR baro")
        if flags & _DIFF:
            _finite([h[_S_DIFF]], "HIL_SENSOR diff_pressure")

    def _fields(self, time_us: int, flags: int) -> tuple[Any, ...]:
        return (time_us, *self._held.tolist(), flags, self.sensor_id)

    def wire(self, frame: SensorFrame) -> tuple[Any, ...]:
        """HIL_SENSOR fields in wire (= constructor) order."""
        flags = self._update(frame)
        self._check(flags)
        return self._fields(frame.time_us, flags)

    def encode(self, frame: SensorFrame) -> MAVLinkMessage:
        """The reference: a pymavlink HIL_SENSOR."""
        return HIL_SENSOR(*self.wire(frame))

    def frames_into(self, frame: SensorFrame, buf: U8, off: int, seq: int, sysid: int,
                    compid: int, snapshot: F64 | None = None,
                    state_time_us: int = -1) -> tuple[int, int] | None:
        """:meth:`frame_into`, after a HIL_STATE_QUATERNION of the plant's truth when
        ``snapshot`` (``Plant.truth_snapshot()``) is given, stamped ``state_time_us`` (the
        bytes :func:`hil_state_quaternion_frame` makes of that tick's truth, at ``buf[off]``
        with ``seq``; the sensor after it with ``seq + 1``), both by one compiled call: the
        simulator's per-tick write. Returns (offset past the state frame, ``off`` without
        one; offset past the sensor frame), or None if a value cannot be sent: then call the
        references (:func:`hil_state_quaternion_frame`, :meth:`frame_into`), which raise
        naming it."""
        imu, mag, baro, air = frame.imu, frame.mag, frame.baro, frame.airspeed
        sc = self._sc
        iv = self._iv
        flags = 0
        acc = gyro = mag3 = _NO3
        if imu is not None:
            acc, gyro = imu.accel_frd_m_s2, imu.gyro_frd_rad_s
            flags = _IMU
        if mag is not None:
            mag3 = mag.mag_frd_gauss
            flags |= _MAG
        if baro is not None:
            sc[_SC_P] = baro.pressure_hpa
            sc[_SC_ALT] = baro.pressure_alt_m
            sc[_SC_TEMP] = baro.temperature_c
            flags |= _BARO
        if air is not None:
            sc[_SC_DIFF] = air.diff_pressure_hpa
            flags |= _DIFF
        if not (0 <= frame.time_us < _U64_HALF and -1 <= state_time_us < _U64_HALF):
            return None  # beyond the kernel's int64
        if snapshot is not None and (state_time_us < 0 or snapshot.shape != (N_SNAP,)):
            raise ValueError(f"a truth snapshot needs its time and shape ({N_SNAP},), "
                             f"got {state_time_us} and {snapshot.shape}")
        iv[_IV_OFF] = off
        iv[_IV_TIME] = frame.time_us
        iv[_IV_FLAGS] = flags
        iv[_IV_ID] = self.sensor_id
        iv[_IV_SEQ] = seq
        iv[_IV_SYSID] = sysid
        iv[_IV_COMPID] = compid
        if snapshot is None:
            iv[_IV_STATE_TIME] = -1
            snapshot = _NO_SNAPSHOT
        else:
            iv[_IV_STATE_TIME] = state_time_us
        end: int = _hil_frames_kernel(buf, self._held, acc, gyro, mag3, sc, iv, snapshot)
        if end < 0:
            return None
        return int(iv[_IV_STATE_END]), end

    def frame_into(self, frame: SensorFrame, buf: U8, off: int, seq: int, sysid: int,
                   compid: int) -> int:
        """The fast path: ``frame`` as an unsigned MAVLink 2 HIL_SENSOR frame at ``buf[off]``
        (77 bytes room), the bytes of ``encode(frame).pack(mav)`` for a ``mav`` with that seq,
        sysid and compid. Returns the offset past the frame; raises as :meth:`encode`."""
        ends = self.frames_into(frame, buf, off, seq, sysid, compid)
        if ends is None:  # the reference: it raises naming the value, or packs what the
            # kernel's int64 cannot hold (a time from 2**63 on)
            return _reference_into(self.encode(frame), buf, off, seq, sysid, compid)
        return ends[1]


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


class HilSensorDecoder:
    """The fast path of :func:`decode_hil_sensor`: one compiled call parses a HIL_SENSOR
    payload into one reused :class:`SensorFrame` (the autopilot's per-tick path) whose sample
    arrays are views of one flat float64 buffer (13,); a sensor whose bits are not all set is
    None, as in :func:`decode_hil_sensor`, whose values this gives bit for bit. Each
    :meth:`decode` overwrites the previous frame (``gps`` is reset to None), so a consumer must
    copy what it keeps (the sensor estimator copies every value it reads). After a
    :meth:`decode` (not a :meth:`fill`), :attr:`sensor_id` is the frame's id and
    :attr:`finite` says whether all 13 floats were."""

    def __init__(self, buffer: F64 | None = None) -> None:
        """``buffer``: the float64 (13,) to parse into (a view of a caller's larger array, say),
        else one of its own."""
        self._buf = np.zeros(N_SENSOR_FLOATS) if buffer is None else buffer
        if self._buf.shape != (N_SENSOR_FLOATS,) or self._buf.dtype != np.float64:
            raise ValueError(f"HilSensorDecoder's buffer must be float64 ({N_SENSOR_FLOATS},)")
        b = self._buf
        self.frame = SensorFrame(time_us=0)
        self._imu = ImuSample(0, b[_S_ACC:_S_ACC + 3], b[_S_GYRO:_S_GYRO + 3])
        self._mag = MagSample(0, b[_S_MAG:_S_MAG + 3])
        self._baro = BaroSample(0, 0.0, 0.0, 0.0)
        self._air = AirspeedSample(0, 0.0)
        self.sensor_id = 0
        self.finite = True

    @property
    def buffer(self) -> F64:
        """The 13 floats behind :attr:`frame`'s samples (HIL_SENSOR's, in wire order), for a
        compiled reader that parses straight into them and then calls :meth:`fill`."""
        return self._buf

    def decode(self, msg: RawFrame) -> SensorFrame:
        """The frame's samples in :attr:`frame` (returned). Raises ``ValueError`` for a frame
        that is not a HIL_SENSOR."""
        if msg.msg_id != _SENSOR_ID:
            raise ValueError(f"expected a HIL_SENSOR frame, got message id {msg.msg_id}")
        t, flags, self.sensor_id, self.finite = hil_sensor_parse(msg.payload, self._buf)
        return self.fill(t, flags)

    def fill(self, t: int, flags: int) -> SensorFrame:
        """:attr:`frame` for a HIL_SENSOR with that ``time_usec`` and ``fields_updated`` whose
        floats are in :attr:`buffer` (returned)."""
        b = self._buf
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
            baro.pressure_hpa = float(b[_S_ABS])
            baro.temperature_c = float(b[_S_TEMP])
            baro.pressure_alt_m = float(b[_S_ALT])
        else:
            out.baro = None
        if flags & _DIFF:
            out.airspeed = air = self._air
            air.time_us = t
            air.diff_pressure_hpa = float(b[_S_DIFF])
        else:
            out.airspeed = None
        return out


def hil_sensor_id(msg: RawFrame | MAVLinkMessage) -> int:
    """The ``id`` field (0 = the lockstep clock instance)."""
    return int(_wire(msg, HIL_SENSOR)[-1])


# --------------------------------------------------------------------------- HIL_GPS
_GPS_ID, _GPS_LEN, _GPS_EXTRA = _frame_info(HIL_GPS)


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


@njit(cache=True)
def _hil_gps_kernel(buf: U8, off: int, seq: int, sysid: int, compid: int, time_us: int,
                    lat_deg: float, lon_deg: float, alt_m: float, vn: float, ve: float,
                    vd: float, eph_m: float, epv_m: float, ground_m_s: float, fix_type: int,
                    sats: int, gps_id: int) -> int:
    """HIL_GPS framed at ``buf[off]`` with :func:`_hil_gps_wire`'s arithmetic (``ground_m_s``
    is its ``math.hypot(vn, ve)``, CPython's); the offset past the frame, or < 0 (refused)."""
    s = lat_deg + lon_deg + alt_m + vn + ve + vd + eph_m + epv_m
    if not math.isfinite(s):
        return REFUSED
    if not -90.0 <= lat_deg <= 90.0 or not -180.0 <= lon_deg <= 180.0:
        return REFUSED
    if time_us < 0 or not (0 <= fix_type <= 255 and 0 <= sats <= 255 and 0 <= gps_id <= 255):
        return STRUCT_REFUSED
    if ground_m_s >= COG_MIN_GROUND_SPEED_M_S:
        cog = _wire_int(math.atan2(ve, vn) * _RAD_TO_DEG % 360.0 * 100.0, 0.0, 35999.0)
    else:
        cog = float(UINT16_UNKNOWN)
    p = off + HEADER_LEN_V2
    put_int(buf, p, time_us, 8)
    put_int(buf, p + 8, int(_wire_int(lat_deg * 1e7, _I32_MIN, _I32_MAX)), 4)
    put_int(buf, p + 12, int(_wire_int(lon_deg * 1e7, _I32_MIN, _I32_MAX)), 4)
    put_int(buf, p + 16, int(_wire_int(alt_m * 1000.0, _I32_MIN, _I32_MAX)), 4)
    put_int(buf, p + 20, int(_wire_int(eph_m * 100.0, 0.0, UINT16_UNKNOWN - 1.0)), 2)
    put_int(buf, p + 22, int(_wire_int(epv_m * 100.0, 0.0, UINT16_UNKNOWN - 1.0)), 2)
    put_int(buf, p + 24, int(_wire_int(ground_m_s * 100.0, 0.0, UINT16_UNKNOWN - 1.0)), 2)
    put_int(buf, p + 26, int(_wire_int(vn * 100.0, -32767.0, 32767.0)), 2)
    put_int(buf, p + 28, int(_wire_int(ve * 100.0, -32767.0, 32767.0)), 2)
    put_int(buf, p + 30, int(_wire_int(vd * 100.0, -32767.0, 32767.0)), 2)
    put_int(buf, p + 32, int(cog), 2)
    buf[p + 34] = fix_type
    buf[p + 35] = sats
    buf[p + 36] = gps_id
    put_int(buf, p + 37, 0, 2)  # yaw: 0 = not available
    return finish_frame(buf, off, _GPS_LEN, _GPS_ID, _GPS_EXTRA, seq, sysid, compid)


def hil_gps_frame(gps: GpsSample, buf: U8, off: int, seq: int, sysid: int, compid: int,
                  id: int = 0) -> int:
    """The fast path of :func:`encode_hil_gps`: an unsigned MAVLink 2 HIL_GPS frame at
    ``buf[off]`` (51 bytes room), the bytes of ``encode_hil_gps(gps, id).pack(mav)``. Returns
    the offset past the frame; raises as :func:`encode_hil_gps`."""
    vn, ve, vd = gps.vel_ned_m_s.tolist()
    end: int = _hil_gps_kernel(buf, off, seq, sysid, compid, gps.time_us, gps.lat_deg,
                               gps.lon_deg, gps.alt_msl_m, vn, ve, vd, gps.eph_m, gps.epv_m,
                               math.hypot(vn, ve), gps.fix_type, gps.satellites_visible, id)
    if end < 0:
        HIL_GPS.unpacker.pack(*_hil_gps_wire(gps, id))  # raises, naming the value
        raise ValueError("HIL_GPS: a value cannot be sent")  # pragma: no cover
    return end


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
_STATE_ID, _STATE_LEN, _STATE_EXTRA = _frame_info(HIL_STATE_QUATERNION)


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


def encode_hil_state_quaternion(truth: GroundTruth) -> MAVLinkMessage:
    """GroundTruth -> HIL_STATE_QUATERNION (q w,x,y,z; rad/s; degE7; mm; cm/s; mG)."""
    w = _hil_state_wire(truth)
    return HIL_STATE_QUATERNION(w[0], list(w[1:5]), *w[5:])


@njit(cache=True)
def _hil_state_kernel(buf: U8, off: int, snap: F64, ias_m_s: float, time_us: int, seq: int,
                      sysid: int, compid: int) -> int:
    """HIL_STATE_QUATERNION framed at ``buf[off]`` from a plant truth snapshot
    (``Plant.truth_snapshot``), with :func:`_hil_state_wire`'s arithmetic (and its finiteness
    sum, in its order); the offset past the frame, or < 0 (refused)."""
    b = SNAP_OUT
    g = SNAP_LAT
    va = snap[b + O_VA]
    total = 0.0
    for i in range(4):
        total += snap[X_Q + i]
    for i in range(3):
        total += snap[X_OMEGA + i]
    for i in range(3):
        total += snap[b + O_VEL_NED + i]
    for i in range(3):
        total += snap[b + O_SPECIFIC + i]
    for x in (snap[g], snap[g + 1], snap[g + 2], ias_m_s, va):
        total += x
    if not math.isfinite(total):
        return REFUSED
    if time_us < 0:
        return STRUCT_REFUSED
    p = off + HEADER_LEN_V2
    put_int(buf, p, time_us, 8)
    if not (put_f32(buf, p + 8, snap, X_Q, 4) and put_f32(buf, p + 24, snap, X_OMEGA, 3)):
        return STRUCT_REFUSED
    put_int(buf, p + 36, int(_wire_int(snap[g] * 1e7, _I32_MIN, _I32_MAX)), 4)
    put_int(buf, p + 40, int(_wire_int(snap[g + 1] * 1e7, _I32_MIN, _I32_MAX)), 4)
    put_int(buf, p + 44, int(_wire_int(snap[g + 2] * 1000.0, _I32_MIN, _I32_MAX)), 4)
    for i in range(3):
        put_int(buf, p + 48 + 2 * i,
             int(_wire_int(snap[b + O_VEL_NED + i] * 100.0, -32767.0, 32767.0)), 2)
    put_int(buf, p + 54, int(_wire_int(ias_m_s * 100.0, 0.0, 65535.0)), 2)
    put_int(buf, p + 56, int(_wire_int(va * 100.0, 0.0, 65535.0)), 2)
    mg = 1000.0 / G0_M_S2
    for i in range(3):
        put_int(buf, p + 58 + 2 * i,
             int(_wire_int(snap[b + O_SPECIFIC + i] * mg, -32767.0, 32767.0)), 2)
    return finish_frame(buf, off, _STATE_LEN, _STATE_ID, _STATE_EXTRA, seq, sysid, compid)


@njit(cache=True)
def _hil_frames_kernel(buf: U8, held: F64, acc: F64, gyro: F64, mag: F64, sc: F64, iv: I64,
                       snap: F64) -> int:
    """The simulator's per-tick write in one call: HIL_STATE_QUATERNION from ``snap`` when
    ``iv[_IV_STATE_TIME] >= 0`` (:func:`_hil_state_kernel`), then HIL_SENSOR
    (:func:`_hil_sensor_kernel`) after it with the next seq. Arguments in ``sc`` and ``iv``
    (:data:`_SC_P` ..., :data:`_IV_OFF` ...). Returns the offset past the sensor frame or < 0
    (``iv[_IV_STATE_END]`` = -1 if the state was refused, before the held values change)."""
    off = iv[_IV_OFF]
    seq = iv[_IV_SEQ]
    sysid = iv[_IV_SYSID]
    compid = iv[_IV_COMPID]
    if iv[_IV_STATE_TIME] >= 0:
        # the indicated airspeed as Plant.truth computes it
        va = snap[SNAP_OUT + O_VA]
        ias = va * math.sqrt(snap[SNAP_OUT + O_RHO] / RHO0_KG_M3)
        off = _hil_state_kernel(buf, off, snap, ias, iv[_IV_STATE_TIME], seq, sysid, compid)
        if off < 0:
            iv[_IV_STATE_END] = -1
            return off
        seq += 1
    iv[_IV_STATE_END] = off
    return _hil_sensor_kernel(buf, off, held, acc, gyro, mag, sc[_SC_P], sc[_SC_ALT],
                              sc[_SC_TEMP], sc[_SC_DIFF], iv[_IV_TIME], iv[_IV_FLAGS],
                              iv[_IV_ID], seq, sysid, compid)


def hil_state_quaternion_frame(snapshot: F64, truth: GroundTruth, buf: U8, off: int, seq: int,
                               sysid: int, compid: int) -> int:
    """The fast path of :func:`encode_hil_state_quaternion`, straight from the plant's truth
    snapshot (``snapshot``: ``plant.truth_snapshot()`` of the same tick as ``truth``): an
    unsigned MAVLink 2 frame at ``buf[off]`` (76 bytes room), the bytes of
    ``encode_hil_state_quaternion(truth).pack(mav)``. Returns the offset past the frame;
    raises as the reference."""
    end: int = _hil_state_kernel(buf, off, snapshot, truth.indicated_airspeed_m_s,
                                 truth.time_us, seq, sysid, compid)
    if end < 0:
        HIL_STATE_QUATERNION.unpacker.pack(*_hil_state_wire(truth))  # raises, naming it
        raise ValueError("HIL_STATE_QUATERNION: non-finite value cannot be sent")
    return end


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
_ACT_ID, _ACT_LEN, _ACT_EXTRA = _frame_info(HIL_ACTUATOR_CONTROLS)
#: HIL_ACTUATOR_CONTROLS' full payload length (81 bytes)
ACTUATOR_PAYLOAD_LEN = _ACT_LEN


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
    mode = _actuator_mode(armed, mode)
    flags = int(HilActuatorControlsFlags.LOCKSTEP) if lockstep else 0
    # NaN is passed through on purpose: this is the autopilot side, and the simulator's
    # channel map (outputs.py) has the policy for bad values; tests feed it NaN this way.
    return (time_us, flags, *c, mode)


def _actuator_mode(armed: bool, mode: int | None) -> int:
    if mode is None:
        return MODE_FLAG_SAFETY_ARMED if armed else 0
    return mode | MODE_FLAG_SAFETY_ARMED if armed else mode


def encode_hil_actuator_controls(time_us: int, controls: Any, armed: bool,
                                 lockstep: bool = True, mode: int | None = None) -> MAVLinkMessage:
    """Autopilot side: 16 controls -> HIL_ACTUATOR_CONTROLS (``mode`` defaults to just the
    armed bit)."""
    w = _actuator_wire(time_us, controls, armed, lockstep, mode)
    return HIL_ACTUATOR_CONTROLS(w[0], list(w[2:18]), w[18], w[1])


@njit(cache=True)
def _hil_actuator_kernel(buf: U8, off: int, seq: int, sysid: int, compid: int, time_us: int,
                         controls: F64, mode: int, flags: int) -> int:
    """HIL_ACTUATOR_CONTROLS framed at ``buf[off]``; the offset past the frame, or < 0."""
    if time_us < 0 or flags < 0 or not 0 <= mode <= 255 or len(controls) != N_CONTROLS:
        return STRUCT_REFUSED
    p = off + HEADER_LEN_V2
    put_int(buf, p, time_us, 8)
    put_int(buf, p + 8, flags, 8)
    if not put_f32(buf, p + 16, controls, 0, N_CONTROLS):
        return STRUCT_REFUSED
    buf[p + 80] = mode
    return finish_frame(buf, off, _ACT_LEN, _ACT_ID, _ACT_EXTRA, seq, sysid, compid)


def hil_actuator_controls_frame(time_us: int, controls: F64, armed: bool, buf: U8, off: int,
                                seq: int, sysid: int, compid: int, lockstep: bool = True,
                                mode: int | None = None) -> int:
    """The fast path of :func:`encode_hil_actuator_controls` (``controls``: float64 (16,)):
    an unsigned MAVLink 2 frame at ``buf[off]`` (93 bytes room), the bytes of the reference's
    ``msg.pack(mav)``. Returns the offset past the frame; raises as the reference."""
    if not 0 <= time_us < _U64_HALF:  # the kernel's int64 (a peer may echo any uint64 time)
        return _reference_into(encode_hil_actuator_controls(time_us, controls, armed, lockstep,
                                                            mode), buf, off, seq, sysid, compid)
    m = _actuator_mode(armed, mode)
    flags = LOCKSTEP_FLAG if lockstep else 0
    end: int = _hil_actuator_kernel(buf, off, seq, sysid, compid, time_us, controls, m, flags)
    if end < 0:
        HIL_ACTUATOR_CONTROLS.unpacker.pack(*_actuator_wire(time_us, controls, armed,
                                                            lockstep, mode))
        raise ValueError("HIL_ACTUATOR_CONTROLS: a value cannot be sent")  # pragma: no cover
    return end


@njit(cache=True)
def _hil_actuator_parse(p: RBuf, controls: F64) -> tuple[int, int, int]:
    get_f32(p, 16, controls, 0, N_CONTROLS)
    return get_u64(p, 0), get_u64(p, 8), get_uint(p, 80, 1)


@njit(cache=True)
def _actuator_read(data: RBuf, crc_extra: NDArray[np.int16], meta: I64, payload: U8,
                   controls: F64) -> tuple[int, Any, Any, int]:
    k, stop = scan_frames(data, crc_extra, meta)
    if k != 1 or stop != len(data) or meta[0, M_ID] != _ACT_ID:
        return -1, np.uint64(0), np.uint64(0), 0  # the types of the parse's (numba unifies)
    padded_payload(data, meta, 0, _ACT_LEN, payload, 0)
    t, flags, mode = _hil_actuator_parse(payload, controls)
    return 1, t, flags, mode


#: :func:`read_actuator_frame`'s kernel, for a caller that calls it straight: ``(data,
#: CRC_EXTRA, meta, payload, controls)`` -> (1, time_usec, flags, mode) for the usual read,
#: (-1, 0, 0, 0) for any other (the uint64 fields as numpy integers)
read_actuator_kernel = _actuator_read


def read_actuator_frame(data: bytes, meta: I64, payload: U8,
                        controls: F64) -> tuple[int, int, int] | None:
    """The simulator's per-tick read in one compiled call: if ``data`` is exactly one whole,
    CRC-valid, unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS frame, its payload (zero-padded to its
    81 bytes, as ``RawFrame.payload``) into ``payload`` (uint8 (81,)), its controls into
    ``controls`` and (time_usec, flags, mode) returned, the frame's row in ``meta``
    (:func:`~hitl_bridge.mavlink.wire.scan_frames`); None for any other read (the framer takes
    it)."""
    ok, t, flags, mode = _actuator_read(data, CRC_EXTRA, meta, payload, controls)
    if ok < 0:
        return None
    return int(t), int(flags), int(mode)


def parse_hil_actuator_controls(payload: bytes, controls: F64) -> tuple[int, int, int]:
    """The fast path of :func:`decode_hil_actuator_controls` for a full-length payload
    (``RawFrame.payload``): the 16 controls into ``controls`` (float64 (16,), the float32 of
    the wire exactly); returns (time_usec, flags, mode)."""
    t, flags, mode = _hil_actuator_parse(payload, controls)
    return int(t), int(flags), int(mode)


def decode_hil_actuator_controls(msg: RawFrame | MAVLinkMessage) -> ActuatorControls:
    w = _wire(msg, HIL_ACTUATOR_CONTROLS)
    flags, mode = int(w[1]), int(w[18])
    return ActuatorControls(
        time_us=int(w[0]), controls=np.array(w[2:18], dtype=np.float64),
        armed=bool(mode & MODE_FLAG_SAFETY_ARMED),
        lockstep=bool(flags & HilActuatorControlsFlags.LOCKSTEP), mode=mode, flags=flags,
    )
