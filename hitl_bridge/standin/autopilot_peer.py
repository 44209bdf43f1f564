"""The stand-in autopilot as a MAVLink peer, speaking PX4 SITL's side of simulator_mavlink.

On every new connection: one HEARTBEAT (compid 1, MAV_AUTOPILOT_PX4, MAV_TYPE_VTOL_FIXEDROTOR)
and COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, interval), in one write,
and the autopilot reset (a connection is a boot). Then: HIL_GPS and HIL_STATE_QUATERNION are
kept as the latest of their kind; each HIL_SENSOR with ``id == 0`` (the clock) runs
:meth:`StandInAutopilot.step` once at ``time_usec`` and is answered with one
HIL_ACTUATOR_CONTROLS (``flags = LOCKSTEP``, ``mode`` = 128 while armed, all controls and mode 0
while disarmed), stamped with that ``time_usec``.

The autopilot sees only what came over the wire (float32 sensor fields, degE7, cm/s, mG), in
the in-process loopback as over TCP, which is what makes the two bit-for-bit equal. In ideal
estimator mode the :class:`GroundTruth` is rebuilt from the latest HIL_STATE_QUATERNION
(position from lat/lon/alt through :func:`hitl_bridge.core.geodesy.geodetic_to_ned` about the
sim's home); it asks for the truth every physics tick, sensor mode at PX4's 5000 us.

BATTERY_STATUS from the simulator (the plant's pack) is kept in :attr:`battery`.

Policies: a HIL_SENSOR with another id is counted and ignored; in ideal mode, before any truth
arrived, the answer is disarmed zeros (counted in ``no_truth``); every other frame is counted
and kept in :attr:`received` (the last 256) for whoever serves the ground station.

Field checks (:mod:`.validate`; each refusal counted in :attr:`AutopilotPeer.guard` and logged,
rate-limited): a clock HIL_SENSOR whose ``time_usec`` runs backwards or jumps more than
:data:`MAX_SENSOR_GAP_US` is answered with the last command and does not step the controllers;
one with a non-finite value is counted and stepped (the estimator refuses the bad samples,
the good ones of the frame are used); a HIL_GPS with latitude/longitude or altitude
(:data:`MAX_ALT_MM`) out of range, a HIL_STATE_QUATERNION with a non-finite or non-unit
attitude, non-finite rates or position out of range, and a BATTERY_STATUS with a remaining
charge outside -1..100 % are ignored (the previous one stays in use).
"""

from __future__ import annotations

import collections
import logging
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.autopilot.autopilot import AutopilotReset, FixedCommander, StandInAutopilot
from hitl_bridge.autopilot.guidance import NavCommand
from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.geodesy import geodetic_to_ned
from hitl_bridge.core.measurements import (
    F64,
    GpsSample,
    GroundTruth,
    ImuSample,
    MagSample,
    SensorFrame,
)
from hitl_bridge.mavlink.battery_link import (
    ID_BATTERY_STATUS,
    BatteryReading,
    parse_battery_status,
)
from hitl_bridge.mavlink.hil import (
    HIL_GPS,
    HIL_SENSOR,
    HIL_STATE_QUATERNION,
    N_SENSOR_FLOATS,
    HilSensorDecoder,
    decode_hil_gps,
    decode_hil_state_quaternion,
    encode_hil_actuator_controls,
    hil_actuator_controls_frame,
    hil_sensor_parse,
)
from hitl_bridge.mavlink.mav import (
    MAV_TYPE_VTOL_FIXEDROTOR,
    Framer,
    RawFrame,
    TlogWriter,
    endpoint,
)
from hitl_bridge.mavlink.transport import Transport, open_transport
from hitl_bridge.mavlink.validate import BadField, InputGuard, finite, in_range, int_in
from hitl_bridge.mavlink.wire import (
    CRC_EXTRA,
    I64,
    M_ID,
    N_META,
    U8,
    RBuf,
    get_f32,
    get_int,
    get_u64,
    get_uint,
    padded_payload,
    scan_frames,
)

log = logging.getLogger(__name__)

PX4_STATE_INTERVAL_US = 5000  #: what PX4 SITL asks for on connect (PROTOCOL.md)
#: the largest step of the clock between two HIL_SENSOR (id 0) a simulator makes (it sends
#: every physics tick, 4 ms); the first one of a connection counts from time 0
MAX_SENSOR_GAP_US = 1_000_000
#: the altitudes (mm) a HIL_GPS or HIL_STATE_QUATERNION may report: the Dead Sea shore to the
#: top of the standard atmosphere the plant models (beyond, the estimate and the telemetry
#: built from it would leave their wire fields)
MIN_ALT_MM, MAX_ALT_MM = -1_000_000, 86_000_000

_ID_SENSOR = int(HIL_SENSOR.id)
_ID_GPS = int(HIL_GPS.id)
_ID_STATE = int(HIL_STATE_QUATERNION.id)
_ZEROS16 = np.zeros(16)
_NOT_STOCK = object()  #: matches no handler


@dataclass(slots=True)
class PeerCounters:
    connections: int = 0
    sensors_in: int = 0  #: HIL_SENSOR id 0 (each one a control step)
    other_sensor_ids: int = 0
    gps_in: int = 0
    state_in: int = 0
    actuators_out: int = 0
    no_truth: int = 0
    battery_in: int = 0  #: BATTERY_STATUS from the simulator (the plant's pack)
    other_in: int = 0  #: non-HIL frames (commands, heartbeats, acks)
    #: reads taken whole by the compiled per-tick reader (:meth:`AutopilotPeer.service`)
    fast_reads: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


_STATE_UNPACK = HIL_STATE_QUATERNION.unpacker.unpack
_SENSOR_UNPACK = HIL_SENSOR.unpacker.unpack
_GPS_UNPACK = HIL_GPS.unpacker.unpack
#: (field, index in the unpacked payload) of the floats the stand-in reads
_SENSOR_FLOATS = tuple((n, i + 1) for i, n in enumerate(
    ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag", "abs_pressure",
     "diff_pressure", "pressure_alt", "temperature")))
_STATE_FLOATS = (("attitude_quaternion", 1), ("attitude_quaternion", 2),
                 ("attitude_quaternion", 3), ("attitude_quaternion", 4), ("rollspeed", 5),
                 ("pitchspeed", 6), ("yawspeed", 7))
_MG_TO_M_S2 = G0_M_S2 * 1e-3


def truth_from_state(state_frame: RawFrame, home: tuple[float, float, float]) -> GroundTruth:
    """GroundTruth as far as HIL_STATE_QUATERNION carries it (``home`` = lat deg, lon deg,
    alt m of the NED origin), through the reference decoder
    :func:`~hitl_bridge.mavlink.hil.decode_hil_state_quaternion` (position from lat/lon/alt
    about home). Fields the message lacks: air velocity = the true airspeed along body x,
    alpha = beta = 0, ``on_ground`` False. :class:`TruthDecoder` is its compiled fast path."""
    s = decode_hil_state_quaternion(state_frame)
    n, e, d = geodetic_to_ned(s.lat_deg, s.lon_deg, s.alt_msl_m, home[0], home[1], home[2])
    return GroundTruth(
        time_us=s.time_us, pos_ned_m=np.array((n, e, d)), vel_ned_m_s=s.vel_ned_m_s,
        q_wxyz=s.q_wxyz, omega_frd_rad_s=s.omega_frd_rad_s, accel_frd_m_s2=s.accel_frd_m_s2,
        lat_deg=s.lat_deg, lon_deg=s.lon_deg, alt_msl_m=s.alt_msl_m,
        air_vel_frd_m_s=np.array((s.airspeed_m_s, 0.0, 0.0)), airspeed_m_s=s.airspeed_m_s,
        indicated_airspeed_m_s=s.indicated_airspeed_m_s, alpha_rad=0.0, beta_rad=0.0,
        on_ground=False,
    )


#: slices of :class:`TruthDecoder`'s flat buffer, one per GroundTruth array
_T_POS, _T_VEL, _T_Q, _T_OMEGA, _T_ACCEL, _T_AIR = (slice(0, 3), slice(3, 6), slice(6, 10),
                                                    slice(10, 13), slice(13, 16), slice(16, 19))
_N_TRUTH = 19


class TruthDecoder:
    """:func:`truth_from_state` into one reused :class:`GroundTruth` (the per-tick fast path of
    the ideal estimator): its arrays are views of one flat float64 buffer (19,), filled by one
    assignment per frame. Same values bit for bit as :func:`truth_from_state`. Each
    :meth:`decode` overwrites the previous result, so a consumer must copy what it keeps (the
    ideal estimator copies every field it reads)."""

    def __init__(self, home: tuple[float, float, float], buffer: F64 | None = None) -> None:
        """``buffer``: the float64 (19,) to decode into (a view of a caller's larger array,
        say), else one of its own."""
        self.home = home
        self._buf = np.zeros(_N_TRUTH) if buffer is None else buffer
        if self._buf.shape != (_N_TRUTH,) or self._buf.dtype != np.float64:
            raise ValueError(f"TruthDecoder's buffer must be float64 ({_N_TRUTH},)")
        b = self._buf
        self.truth = GroundTruth(
            time_us=0, pos_ned_m=b[_T_POS], vel_ned_m_s=b[_T_VEL], q_wxyz=b[_T_Q],
            omega_frd_rad_s=b[_T_OMEGA], accel_frd_m_s2=b[_T_ACCEL], lat_deg=0.0, lon_deg=0.0,
            alt_msl_m=0.0, air_vel_frd_m_s=b[_T_AIR], airspeed_m_s=0.0,
            indicated_airspeed_m_s=0.0, alpha_rad=0.0, beta_rad=0.0, on_ground=False)

    @property
    def buffer(self) -> F64:
        """The flat buffer behind :attr:`truth`'s arrays (for :func:`_peer_read`)."""
        return self._buf

    def decode(self, state_frame: RawFrame) -> GroundTruth:
        """The frame's truth in :attr:`truth` (returned), the previous one overwritten."""
        home = self.home
        return self.fill(*_truth_kernel(state_frame.payload, home[0], home[1], home[2],
                                        self._buf))

    def fill(self, t: int, lat_deg: float, lon_deg: float, alt_m: float, tas_m_s: float,
             ias_m_s: float) -> GroundTruth:
        """:attr:`truth` (returned) with its arrays already in :attr:`buffer` and these
        scalars (what :func:`_truth_kernel` returns)."""
        tr = self.truth
        tr.time_us = t
        tr.lat_deg = lat_deg
        tr.lon_deg = lon_deg
        tr.alt_msl_m = alt_m
        tr.airspeed_m_s = tas_m_s
        tr.indicated_airspeed_m_s = ias_m_s
        return tr


@njit(cache=True)
def _truth_kernel(payload: RBuf, lat0_deg: float, lon0_deg: float,
                  alt0_m: float, buf: F64) -> tuple[int, float, float, float, float, float]:
    """HIL_STATE_QUATERNION's payload (64 bytes, ``<Q4f3f3i3h2H3h``) into ``buf`` (the
    :data:`_T_POS` ... slices) in SI; returns (time us, lat deg, lon deg, alt m, true and
    indicated airspeed m/s). The arithmetic of the wire units is :func:`truth_from_state`'s."""
    t = get_u64(payload, 0)
    f = np.empty(7)
    get_f32(payload, 8, f, 0, 7)
    lat_deg = get_int(payload, 36, 4) * 1e-7
    lon_deg = get_int(payload, 40, 4) * 1e-7
    alt_m = get_int(payload, 44, 4) * 1e-3
    n, e, d = geodetic_to_ned(lat_deg, lon_deg, alt_m, lat0_deg, lon0_deg, alt0_m)
    buf[0], buf[1], buf[2] = n, e, d
    for i in range(3):
        buf[3 + i] = get_int(payload, 48 + 2 * i, 2) * 0.01
        buf[10 + i] = f[4 + i]
        buf[13 + i] = get_int(payload, 58 + 2 * i, 2) * _MG_TO_M_S2
    for i in range(4):
        buf[6 + i] = f[i]
    tas_m_s = get_uint(payload, 56, 2) * 0.01
    buf[16] = tas_m_s
    buf[17] = 0.0
    buf[18] = 0.0
    return t, lat_deg, lon_deg, alt_m, tas_m_s, get_uint(payload, 54, 2) * 0.01


@njit(cache=True)
def _state_ok(p: RBuf, min_alt_mm: int, max_alt_mm: int) -> bool:
    """The checks of :meth:`AutopilotPeer._state_frame` on a HIL_STATE_QUATERNION payload in
    one compiled call: attitude and rates finite, the quaternion's norm within 0.5..1.5,
    lat/lon/alt within range."""
    f = np.empty(7)
    if not get_f32(p, 8, f, 0, 7):  # the quaternion and the rates, exact in float64
        return False
    qn = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2 + f[3] ** 2)
    if not 0.5 <= qn <= 1.5:
        return False
    lat = get_int(p, 36, 4)
    lon = get_int(p, 40, 4)
    alt = get_int(p, 44, 4)
    return (-900_000_000 <= lat <= 900_000_000 and -1_800_000_000 <= lon <= 1_800_000_000
            and min_alt_mm <= alt <= max_alt_mm)


_SENSOR_LEN = int(HIL_SENSOR.unpacker.size)
_STATE_LEN = int(HIL_STATE_QUATERNION.unpacker.size)
_GPS_LEN = int(HIL_GPS.unpacker.size)
#: where :func:`_peer_read` pads the sensor's, the state's and the GPS's payloads in its
#: scratch buffer
_SCRATCH_STATE = 80
_SCRATCH_GPS = _SCRATCH_STATE + _STATE_LEN
_SCRATCH_LEN = _SCRATCH_GPS + _GPS_LEN
#: :func:`_gps_read`'s output: lat deg, lon deg, alt m, velocity NED (3) m/s, eph m, epv m,
#: fix type, satellites
_G_LAT, _G_LON, _G_ALT, _G_VEL, _G_EPH, _G_EPV, _G_FIX, _G_SATS = 0, 1, 2, 3, 6, 7, 8, 9
_N_G = 10
#: the uint64 zero of :func:`_peer_read`'s time fields (one type on every return: numba
#: would otherwise unify int64 and uint64 into float64)
_U0: Any = np.uint64(0)
_U63: Any = np.uint64(1 << 63)


@njit(cache=True)
def _gps_read(p: RBuf, out: F64) -> int:
    """A HIL_GPS payload (39 bytes, ``<Q3i3H3hH3BH``) into ``out`` (:data:`_G_LAT` ...) with
    :func:`~hitl_bridge.mavlink.hil.decode_hil_gps`'s arithmetic, if it passes
    :meth:`AutopilotPeer._gps_frame`'s checks (lat/lon/alt in range) and its time is below
    2**63: returns its time_usec (an integer: float64 would round it from 2**53 on); -1
    (nothing written) otherwise."""
    t = get_u64(p, 0)
    lat = get_int(p, 8, 4)
    lon = get_int(p, 12, 4)
    alt = get_int(p, 16, 4)
    if not (t < _U63 and -900_000_000 <= lat <= 900_000_000
            and -1_800_000_000 <= lon <= 1_800_000_000 and MIN_ALT_MM <= alt <= MAX_ALT_MM):
        return -1
    out[_G_LAT] = lat * 1e-7
    out[_G_LON] = lon * 1e-7
    out[_G_ALT] = alt * 1e-3
    out[_G_EPH] = get_uint(p, 20, 2) * 0.01
    out[_G_EPV] = get_uint(p, 22, 2) * 0.01
    for i in range(3):
        out[_G_VEL + i] = get_int(p, 26 + 2 * i, 2) * 0.01
    out[_G_FIX] = get_uint(p, 34, 1)
    out[_G_SATS] = get_uint(p, 35, 1)
    ti: int = np.int64(t)  # type: ignore[assignment]
    return ti


@njit(cache=True)
def _peer_read(data: RBuf, crc_extra: NDArray[np.int16], meta: I64, scratch: U8,
               sensor_out: F64, truth_buf: F64, truth_out: F64, gps_out: F64,
               lat0_deg: float, lon0_deg: float, alt0_m: float, last_us: int, max_gap_us: int,
               min_alt_mm: int, max_alt_mm: int) -> tuple[int, int, int, Any, int, Any, int]:
    """The usual lockstep read of the stand-in (module doc of :meth:`AutopilotPeer.service`)
    checked and parsed in one call. Returns (frames k, row of the HIL_STATE_QUATERNION or -1,
    row of the HIL_GPS or -1, the HIL_SENSOR's time_usec and fields_updated, the state's
    time_usec, the GPS's time_usec); k = -1 when the read is anything else, before anything
    is written."""
    k, stop = scan_frames(data, crc_extra, meta)
    last = k - 1
    if k == 0 or stop != len(data) or meta[last, M_ID] != _ID_SENSOR:
        return -1, -1, -1, _U0, 0, _U0, 0
    state_row = -1
    gps_row = -1
    for i in range(last):
        mid = meta[i, M_ID]
        if mid == _ID_SENSOR or (mid == _ID_STATE and state_row >= 0) or (
                mid == _ID_GPS and gps_row >= 0):
            return -1, -1, -1, _U0, 0, _U0, 0
        if mid == _ID_STATE:
            state_row = i
        elif mid == _ID_GPS:
            gps_row = i
    padded_payload(data, meta, last, _SENSOR_LEN, scratch, 0)
    f = np.empty(N_SENSOR_FLOATS)  # not yet the decoder's: nothing is written before the end
    t, flags, sensor_id, finite = hil_sensor_parse(scratch[:_SENSOR_LEN], f)
    if sensor_id != 0 or not finite or t >= _U63:
        return -1, -1, -1, _U0, 0, _U0, 0
    ti = np.int64(t)  # compared as int64: uint64 against int64 would compare in float64
    if not last_us <= ti <= last_us + max_gap_us:
        return -1, -1, -1, _U0, 0, _U0, 0
    state = scratch[_SCRATCH_STATE:_SCRATCH_STATE + _STATE_LEN]
    if state_row >= 0:
        padded_payload(data, meta, state_row, _STATE_LEN, scratch, _SCRATCH_STATE)
        if not _state_ok(state, min_alt_mm, max_alt_mm):
            return -1, -1, -1, _U0, 0, _U0, 0
    g = np.empty(_N_G)
    gps_t = 0
    if gps_row >= 0:
        padded_payload(data, meta, gps_row, _GPS_LEN, scratch, _SCRATCH_GPS)
        gps_t = _gps_read(scratch[_SCRATCH_GPS:_SCRATCH_GPS + _GPS_LEN], g)
        if gps_t < 0:
            return -1, -1, -1, _U0, 0, _U0, 0
        gps_out[:] = g
    sensor_out[:] = f
    state_t = _U0
    if state_row >= 0:
        state_t, truth_out[0], truth_out[1], truth_out[2], truth_out[3], truth_out[4] = \
            _truth_kernel(state, lat0_deg, lon0_deg, alt0_m, truth_buf)
    return k, state_row, gps_row, t, flags, state_t, gps_t


#: :func:`_peer_read_ws`'s float64 workspace: the sensor decoder's 13 floats, the truth
#: decoder's 19, the truth's scalars (lat, lon, alt, tas, ias), home (lat, lon, alt), the
#: HIL_GPS (:data:`_G_LAT` ...)
_F_SENSOR, _F_TRUTH, _F_TRUTH_OUT, _F_HOME = 0, N_SENSOR_FLOATS, N_SENSOR_FLOATS + _N_TRUTH, \
    N_SENSOR_FLOATS + _N_TRUTH + 5
_F_GPS = _F_HOME + 3
_N_F = _F_GPS + _N_G
#: its int64 workspace: in, the last clock time, the largest gap, the altitude range (mm);
#: out, the state's row, the sensor's time_usec and fields_updated, the state's time_usec
#: (as int64: a time from 2**63 on reads negative), the GPS's row and time_usec
(_I_LAST, _I_GAP, _I_MIN_ALT, _I_MAX_ALT, _I_STATE_ROW, _I_T, _I_FLAGS, _I_STATE_T,
 _I_GPS_ROW, _I_GPS_T) = range(10)
_N_I = 10


@njit(cache=True)
def _peer_read_ws(data: RBuf, crc_extra: NDArray[np.int16], meta: I64, scratch: U8, fbuf: F64,
                  ibuf: I64) -> int:
    """:func:`_peer_read` with its arguments and results in two workspaces (:data:`_F_SENSOR`
    ..., :data:`_I_LAST` ...): fewer arguments for numba to unbox (0.2 of the 1.1 us the
    call took). Returns the frames k (-1: not the usual read)."""
    k, state_row, gps_row, t, flags, state_t, gps_t = _peer_read(
        data, crc_extra, meta, scratch, fbuf[_F_SENSOR:_F_SENSOR + N_SENSOR_FLOATS],
        fbuf[_F_TRUTH:_F_TRUTH + _N_TRUTH], fbuf[_F_TRUTH_OUT:_F_TRUTH_OUT + 5],
        fbuf[_F_GPS:_F_GPS + _N_G], fbuf[_F_HOME], fbuf[_F_HOME + 1], fbuf[_F_HOME + 2],
        ibuf[_I_LAST], ibuf[_I_GAP], ibuf[_I_MIN_ALT], ibuf[_I_MAX_ALT])
    if k >= 0:
        ibuf[_I_STATE_ROW] = state_row
        ibuf[_I_T] = np.int64(t)
        ibuf[_I_FLAGS] = flags
        ibuf[_I_STATE_T] = np.int64(state_t)
        ibuf[_I_GPS_ROW] = gps_row
        ibuf[_I_GPS_T] = gps_t
    return k


class AutopilotPeer:
    """PX4's side of the SITL link around a :class:`StandInAutopilot` (module doc).

    ``link``: ``tcp://127.0.0.1:4560`` (client, retries like PX4), ``memory://name`` or an open
    :class:`Transport` (owned from then on). ``state_interval_us``: what to ask
    HIL_STATE_QUATERNION at (default: every tick in ideal mode, PX4's 5000 us otherwise).
    ``reset_kwargs``: passed to ``autopilot.reset`` on each connection.
    """

    def __init__(self, autopilot: StandInAutopilot, link: str | Transport, *,
                 src_system: int = 1, state_interval_us: int | None = None,
                 tlog: str | Path | TlogWriter | None = None,
                 reset_kwargs: AutopilotReset | None = None) -> None:
        self.autopilot = autopilot
        self.transport = open_transport(link) if isinstance(link, str) else link
        writer = TlogWriter(tlog) if isinstance(tlog, str | Path) else tlog
        self.ep = endpoint(self.transport, src_system, 1, writer)
        self.ideal = autopilot.params.estimator == "ideal"
        if state_interval_us is None:
            state_interval_us = autopilot.sim.dt_us if self.ideal else PX4_STATE_INTERVAL_US
        self.state_interval_us = state_interval_us
        home = autopilot.sim.home
        self.home = (home.lat_deg, home.lon_deg, home.alt_msl_m)
        #: the compiled reader's workspaces (:func:`_peer_read_ws`): the decoders parse into
        #: views of the float one
        self._fbuf = np.zeros(_N_F)
        self._fbuf[_F_HOME:_F_HOME + 3] = self.home
        self._ibuf = np.zeros(_N_I, dtype=np.int64)
        self._ibuf[_I_GAP] = MAX_SENSOR_GAP_US
        self._ibuf[_I_MIN_ALT] = MIN_ALT_MM
        self._ibuf[_I_MAX_ALT] = MAX_ALT_MM
        self._truth_decoder = TruthDecoder(self.home, self._fbuf[_F_TRUTH:_F_TRUTH + _N_TRUTH])
        self._sensor_decoder = HilSensorDecoder(
            self._fbuf[_F_SENSOR:_F_SENSOR + N_SENSOR_FLOATS])
        self.reset_kwargs: AutopilotReset = {} if reset_kwargs is None else reset_kwargs
        self.counters = PeerCounters()
        self.guard = InputGuard(f"autopilot {self.transport.url}")
        #: what the peer acts on, by message id (everything else goes to :attr:`received`):
        #: the fuzz test sends extreme values of every field of each of these
        self.handlers: dict[int, Callable[[RawFrame], int]] = {
            _ID_SENSOR: self._sensor, _ID_GPS: self._gps_frame, _ID_STATE: self._state_frame,
            ID_BATTERY_STATUS: self._battery_frame}
        #: the sensor and state handlers :attr:`handlers` holds while the compiled read may
        #: stand in for them (:meth:`_stock_handlers`)
        self._stock = (self.handlers[_ID_SENSOR], self.handlers[_ID_STATE]) if (
            type(self)._sensor is AutopilotPeer._sensor
            and type(self)._state_frame is AutopilotPeer._state_frame) else (_NOT_STOCK,) * 2
        self._last_sensor_us = 0
        self._last_controls: F64 = _ZEROS16
        self._last_armed = False
        self.received: collections.deque[RawFrame] = collections.deque(maxlen=256)
        #: take the usual lockstep read by one compiled call (:meth:`service`); False: the
        #: framer and the handlers for every read (tests compare the two)
        self.fast_read = True
        self._meta = np.zeros((64, N_META), dtype=np.int64)
        self._scratch = np.zeros(_SCRATCH_LEN, dtype=np.uint8)
        self._seen_epoch = 0
        self._gps: GpsSample | None = None
        self._state: RawFrame | None = None
        self._truth: GroundTruth | None = None
        #: the plant's battery as the simulator last reported it (None before the first)
        self.battery: BatteryReading | None = None

    # ------------------------------------------------------------------ connection
    def _on_connect(self) -> None:
        self.counters.connections += 1
        self.autopilot.reset(**self.reset_kwargs)
        self._gps = None
        self._state = None
        self._truth = None
        self.battery = None
        self._last_sensor_us = 0
        self._last_controls, self._last_armed = _ZEROS16, False
        hb = mavlink2.MAVLink_heartbeat_message(
            MAV_TYPE_VTOL_FIXEDROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0,
            mavlink2.MAV_STATE_BOOT, 3)
        cmd = mavlink2.MAVLink_command_long_message(
            0, 0, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(_ID_STATE),
            float(self.state_interval_us), 0, 0, 0, 0, 0)
        frames = [self.ep.pack(msg) for msg in (hb, cmd)]
        self.transport.send(b"".join(frames))  # one write: the bridge sees both at once
        self.ep.counters.frames_out += 2
        if self.ep.tlog is not None:
            for fr in frames:
                self.ep.tlog.write(fr)
        log.info("autopilot: connected to %s (connection %d)", self.transport.url,
                 self.counters.connections)

    def wait_connected(self, timeout_s: float) -> bool:
        """Retry connecting for up to ``timeout_s`` (client transports; others: connected)."""
        waiter = getattr(self.transport, "wait_connected", None)
        if waiter is not None:
            return bool(waiter(timeout_s))
        return self.transport.connected

    # ------------------------------------------------------------------ the loop
    def service(self, timeout_s: float) -> int:
        """Read what arrived within ``timeout_s`` and answer every clock HIL_SENSOR. Returns
        the number of control steps run.

        The usual lockstep read, whole unsigned frames ending in the tick's one clock
        HIL_SENSOR (in time, all floats finite) with at most one valid HIL_STATE_QUATERNION
        and at most one valid HIL_GPS before it, is checked and parsed by one compiled call
        (:func:`_peer_read`) straight into the decoders' buffers; the read's other frames
        (BATTERY_STATUS, ...) go to their handlers in order, then the sensor steps the
        autopilot. Every other read
        takes the framer and the handlers frame by frame, which give the same result for the
        usual read (tests/standin/test_peer_fast_read.py holds the two together)."""
        ep = self.ep
        data = ep.recv_data(timeout_s)
        if self.transport.epoch != self._seen_epoch:
            # a connection's first read: framed (and logged) before the hello goes out, as
            # its frames arrived before it, then handled after the reset
            frames = ep.frames_of(data) if data else []
            self._seen_epoch = self.transport.epoch
            self._on_connect()
            return sum(self._dispatch(f) for f in frames)
        if not data:
            return 0
        if ep.framer.idle and self.fast_read and self._stock_handlers():
            steps = self._fast_read(data)
            if steps >= 0:
                return steps
        steps = 0
        for f in ep.frames_of(data):
            steps += self._dispatch(f)
        return steps

    def _stock_handlers(self) -> bool:
        """Whether the sensor and state handlers are this class's own: the compiled path
        does their work, so a subclass or a test that replaced either must not be bypassed
        (hook :meth:`_stepped` instead)."""
        h = self.handlers
        stock = self._stock
        if h.get(_ID_SENSOR) is stock[0] and h.get(_ID_STATE) is stock[1]:
            return True  # the objects put there at construction, this class's own
        return (getattr(h.get(_ID_SENSOR), "__func__", None) is AutopilotPeer._sensor
                and getattr(h.get(_ID_STATE), "__func__", None) is AutopilotPeer._state_frame)

    def _dispatch(self, f: RawFrame) -> int:
        handler = self.handlers.get(f.msg_id)
        if handler is None:
            self.counters.other_in += 1
            self.received.append(f)
            return 0
        try:
            return handler(f)
        except BadField as exc:  # the frame is ignored (module doc)
            self.guard.refuse(exc)
            return 0

    def _fast_read(self, data: bytes) -> int:
        """:meth:`service`'s compiled path; -1 if ``data`` is not the usual read (nothing
        changed then)."""
        meta = self._meta
        ibuf = self._ibuf
        ibuf[_I_LAST] = self._last_sensor_us
        k = _peer_read_ws(data, CRC_EXTRA, meta, self._scratch, self._fbuf, ibuf)
        if k < 0:
            return -1
        _, _, _, _, state_row, t, flags, state_t, gps_row, gps_t = ibuf.tolist()
        self.ep.took_frames(data, meta, k)
        c = self.counters
        c.fast_reads += 1
        fbuf = self._fbuf
        if state_row >= 0:
            c.state_in += 1
            lat, lon, alt, tas, ias = fbuf[_F_TRUTH_OUT:_F_TRUTH_OUT + 5].tolist()
            self._truth = self._truth_decoder.fill(state_t if state_t >= 0 else state_t + 2**64,
                                                   lat, lon, alt, tas, ias)
            self._state = None  # decoded already
        if k > 1 + (state_row >= 0) + (gps_row >= 0):
            # BATTERY_STATUS, ...: in order, before the step (the GPS is the kernel's)
            for i, f in enumerate(Framer.frames_at(data, meta, k - 1)):
                if i != state_row and i != gps_row:
                    self._dispatch(f)
        if gps_row >= 0:
            c.gps_in += 1
            g = fbuf[_F_GPS:_F_GPS + _N_G]
            lat, lon, alt, _, _, _, eph, epv, fix, sats = g.tolist()
            self._gps = GpsSample(time_us=gps_t, lat_deg=lat, lon_deg=lon, alt_msl_m=alt,
                                  vel_ned_m_s=g[_G_VEL:_G_VEL + 3].copy(), eph_m=eph,
                                  epv_m=epv, fix_type=int(fix), satellites_visible=int(sats))
        c.sensors_in += 1
        self._last_sensor_us = t
        self._step(self._sensor_decoder.fill(t, flags), t)
        return 1

    def _gps_frame(self, f: RawFrame) -> int:
        self.counters.gps_in += 1
        w = _GPS_UNPACK(f.payload)  # time_usec, lat, lon, alt, eph, epv, vel, vn, ve, vd, ...
        int_in("HIL_GPS", "lat", w[1], -900_000_000, 900_000_000)
        int_in("HIL_GPS", "lon", w[2], -1_800_000_000, 1_800_000_000)
        int_in("HIL_GPS", "alt", w[3], MIN_ALT_MM, MAX_ALT_MM)
        self._gps = decode_hil_gps(f)
        return 0

    def _state_frame(self, f: RawFrame) -> int:
        self.counters.state_in += 1
        if _state_ok(f.payload, MIN_ALT_MM, MAX_ALT_MM):
            self._state = f
            self._truth = None
            return 0
        # refused: the checks once more, field by field, to name what is wrong
        w = _STATE_UNPACK(f.payload)  # time_usec, q[4], rates[3], lat, lon, alt, ...
        for name, i in _STATE_FLOATS:
            finite("HIL_STATE_QUATERNION", name, w[i])
        if not 0.5 <= math.sqrt(w[1] ** 2 + w[2] ** 2 + w[3] ** 2 + w[4] ** 2) <= 1.5:
            raise BadField("HIL_STATE_QUATERNION", "attitude_quaternion", w[1:5],
                           "not a unit quaternion")
        int_in("HIL_STATE_QUATERNION", "lat", w[8], -900_000_000, 900_000_000)
        int_in("HIL_STATE_QUATERNION", "lon", w[9], -1_800_000_000, 1_800_000_000)
        int_in("HIL_STATE_QUATERNION", "alt", w[10], MIN_ALT_MM, MAX_ALT_MM)
        raise BadField("HIL_STATE_QUATERNION", "payload", w, "refused")  # pragma: no cover

    def _battery_frame(self, f: RawFrame) -> int:
        self.counters.battery_in += 1
        reading, remaining = parse_battery_status(f)
        in_range("BATTERY_STATUS", "battery_remaining", remaining, -1, 100)  # -1: unknown
        self.battery = reading
        return 0

    def _sensor(self, f: RawFrame) -> int:
        c = self.counters
        if f.payload[-1] != 0:  # the id field is the payload's last byte (uint8)
            c.other_sensor_ids += 1
            return 0
        c.sensors_in += 1
        frame = self._sensor_decoder.decode(f)
        t = frame.time_us
        if not self._last_sensor_us <= t <= self._last_sensor_us + MAX_SENSOR_GAP_US:
            # the lockstep clock never runs backwards nor skips a second: answer (the
            # simulator waits for it) with the last command, but do not run the controllers
            # back in time or a day ahead (one such frame would lock out every later one)
            self.guard.refuse(BadField("HIL_SENSOR", "time_usec", t,
                                       f"not within 0..{MAX_SENSOR_GAP_US} us after the last"))
            self._answer(t, self._last_controls, self._last_armed)
            return 1
        self._last_sensor_us = t
        if not self._sensor_decoder.finite:
            # counted here; the estimator refuses the non-finite samples (and counts them)
            w = _SENSOR_UNPACK(f.payload)
            name, v = next((n, w[i]) for n, i in _SENSOR_FLOATS if not math.isfinite(w[i]))
            self.guard.refuse(BadField("HIL_SENSOR", name, v, "not finite"))
        self._step(frame, t)
        return 1

    def _step(self, frame: SensorFrame, t: int) -> None:
        """One control step on a clock HIL_SENSOR's samples, answered."""
        c = self.counters
        if self._gps is not None:
            frame.gps = self._gps
            self._gps = None
        ap = self.autopilot
        truth = None
        if self.ideal:
            if self._state is not None and self._truth is None:
                self._truth = self._truth_decoder.decode(self._state)
            truth = self._truth
        if self.ideal and truth is None:
            c.no_truth += 1
            controls: F64 = _ZEROS16
            armed = False
        else:
            bat = self.battery
            ap.step(t, frame, truth,
                    battery_remaining=None if bat is None else float(bat.remaining))
            armed = ap.armed
            controls = ap.controls() if armed else _ZEROS16
        self._answer(t, controls, armed)
        if truth is not None or not self.ideal:
            self._stepped(t)

    def _stepped(self, t: int) -> None:
        """Called after each control step the autopilot ran (at the clock HIL_SENSOR's
        ``time_usec`` ``t``), whichever path read it: a subclass's hook (the TCP runs'
        :class:`~hitl_bridge.experiments.remote.LoggingPeer` logs there)."""

    def _answer(self, t: int, controls: F64, armed: bool) -> None:
        """HIL_ACTUATOR_CONTROLS (LOCKSTEP, mode = the armed bit) stamped ``t``: one compiled
        call packs and frames it (pymavlink's packing on a signing link)."""
        ep = self.ep
        if ep.fast:
            mav = ep.mav
            end = hil_actuator_controls_frame(t, controls, armed, ep.txbuf, 0, ep.take_seq(),
                                              mav.srcSystem, mav.srcComponent)
            ep.send_built([end])
        else:
            ep.send(encode_hil_actuator_controls(t, controls, armed))
        self.counters.actuators_out += 1
        self._last_controls, self._last_armed = controls, armed

    def run(self, *, stop: object = None, poll_s: float = 0.05,
            max_steps: int | None = None) -> dict[str, int]:
        """Serve until ``stop()`` (a callable) is true or ``max_steps`` control steps ran."""
        n = 0
        while not (callable(stop) and stop()):
            n += self.service(poll_s)
            if max_steps is not None and n >= max_steps:
                break
        return self.counters.as_dict()

    def close(self) -> None:
        self.ep.close()


def warm_up(autopilot: StandInAutopilot) -> None:
    """Run one step of a throwaway copy of ``autopilot`` so that numba's compiled kernels are
    loaded before the link comes up (the first call otherwise takes most of a second, during
    which PX4's bridge would keep pacing real time). ``autopilot`` itself is untouched."""
    spare = StandInAutopilot(autopilot.vehicle, autopilot.sim, autopilot.params,
                             autopilot.controller_config,
                             commander=FixedCommander(NavCommand(pos_ned_m=np.zeros(3))))
    g = G0_M_S2
    frame = SensorFrame(time_us=0, imu=ImuSample(0, np.array([0.0, 0.0, -g]), np.zeros(3)),
                        mag=MagSample(0, np.array([0.2, 0.0, 0.4])))
    truth = GroundTruth(
        time_us=0, pos_ned_m=np.zeros(3), vel_ned_m_s=np.zeros(3),
        q_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), omega_frd_rad_s=np.zeros(3),
        accel_frd_m_s2=np.array([0.0, 0.0, -g]), lat_deg=autopilot.sim.home.lat_deg,
        lon_deg=autopilot.sim.home.lon_deg, alt_msl_m=autopilot.sim.home.alt_msl_m,
        air_vel_frd_m_s=np.zeros(3), airspeed_m_s=0.0, indicated_airspeed_m_s=0.0,
        alpha_rad=0.0, beta_rad=0.0, on_ground=True)
    for k in range(3):
        spare.step(k * autopilot.sim.dt_us, frame, truth)
    spare.controls()
    geodetic_to_ned(truth.lat_deg, truth.lon_deg, truth.alt_msl_m, truth.lat_deg,
                    truth.lon_deg, truth.alt_msl_m)
    assert math.isfinite(float(spare.last_inputs.values.sum()))
    # the compiled per-tick reader, on a read of one clock HIL_SENSOR
    mav = mavlink2.MAVLink(None, 1, 51)
    read = HIL_SENSOR(0, *([0.0] * 13), 0, 0).pack(mav)
    ibuf = np.zeros(_N_I, dtype=np.int64)
    ibuf[_I_GAP], ibuf[_I_MIN_ALT], ibuf[_I_MAX_ALT] = MAX_SENSOR_GAP_US, MIN_ALT_MM, MAX_ALT_MM
    k = _peer_read_ws(read, CRC_EXTRA, np.zeros((64, N_META), dtype=np.int64),
                      np.zeros(_SCRATCH_LEN, dtype=np.uint8), np.zeros(_N_F), ibuf)
    assert k == 1
