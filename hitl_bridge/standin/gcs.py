"""The stand-in autopilot's ground-station side: what QGroundControl and MAVSDK talk to.

:class:`GcsServer` serves one or more ground-station links (transport URLs; PX4 SITL's
defaults are ``udpout://127.0.0.1:14550`` for QGroundControl and ``udpout://127.0.0.1:14540``
for APIs) as a PX4 vehicle would (PROTOCOL.md, "What a ground station needs from a vehicle"):

* identity: HEARTBEAT at 1 Hz from (sysid, compid 1), MAV_AUTOPILOT_PX4,
  MAV_TYPE_VTOL_FIXEDROTOR, base_mode (custom mode enabled, armed, PX4's auto/guided/stabilize
  flags), custom_mode = PX4 main << 16 | sub << 24; AUTOPILOT_VERSION on request.
* telemetry at per-link rates (SET_MESSAGE_INTERVAL on a link changes that link only, like
  PX4), scheduled on the WALL clock so a ground station is served the same whether the
  simulation runs in real time or faster.
* commands (COMMAND_LONG and COMMAND_INT) with a COMMAND_ACK each; unknown ones are answered
  MAV_RESULT_UNSUPPORTED at once.
* the PARAM protocol over a :class:`~hitl_bridge.mavlink.param_store.ParamStore` (int32 values
  encoded bytewise, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, as PX4).
* the MISSION protocol (int items; float MISSION_ITEM/REQUEST answered too) for the mission;
  the geofence (polygon and circle inclusion/exclusion areas,
  :mod:`hitl_bridge.autopilot.commander.geofence`) is stored, downloadable and enforced by
  the commander (GF_ACTION on a breach); rally points (MAV_CMD_NAV_RALLY_POINT) are stored
  and Return goes to the nearest of them and home.
* MAVLink 2 signing when a key is configured: every incoming frame must carry a valid signature
  (unsigned, wrongly signed, MAVLink 1 and replayed frames are dropped and counted; no reply,
  as PX4 and ArduPilot do); outgoing frames are signed. The key is never logged.

Field checks (:mod:`hitl_bridge.mavlink.validate`, the server's ``guard``): every command's
parameters by :data:`COMMAND_RULES` (refused: MAV_RESULT_DENIED), PARAM_SET's type and value
(refused: the PARAM_VALUE of the unchanged value), mission items' params, x, y, z (refused:
MISSION_ACK MAV_MISSION_INVALID_PARAMn), MANUAL_CONTROL's axes (refused: ignored); each refusal
counted by message and field and logged, rate-limited. Telemetry fields saturate, so a state
driven far off by its inputs is still reported.

Threading: one thread owns the server (``poll`` and the vehicle/commander it reads); pymavlink
keeps per-link sequence numbers and signing timestamps without locks (PROTOCOL.md).

Known limits (see the module's tests for what is verified): no MAVLink FTP, no component
metadata, no RC_CHANNELS_OVERRIDE, no parameter-file caching (_HASH_CHECK).
MANUAL_CONTROL drives Position and Altitude modes (:meth:`Commander.manual_control`); sticks
silent for :data:`MANUAL_CONTROL_LOSS_S` of wall time switch either to Hold.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import logging
import math
import struct
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.autopilot.commander.commander import (
    Commander,
    FlightMode,
    LandedState,
    MissionItem,
    MissionItemError,
    Severity,
)
from hitl_bridge.autopilot.commander.geofence import (
    FENCE_COMMANDS,
    FenceError,
    FenceItem,
    fence_from_items,
)
from hitl_bridge.autopilot.guidance import VtolState
from hitl_bridge.mavlink.mav import (
    IFLAG_SIGNED,
    MAV_TYPE_VTOL_FIXEDROTOR,
    STX_V1,
    MavEndpoint,
    MAVLinkMessage,
    RawFrame,
)
from hitl_bridge.mavlink.param_store import ParamStore, ParamType
from hitl_bridge.mavlink.transport import LinkCounters, open_transport
from hitl_bridge.mavlink.validate import (
    BadField,
    InputGuard,
    finite,
    finite_or_nan,
    in_range,
    int_in,
)

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: PX4 v1.15.0, FIRMWARE_VERSION_TYPE_OFFICIAL (major << 24 | minor << 16 | patch << 8 | type)
PX4_FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
#: seconds between 1970-01-01 and 2015-01-01 (the MAVLink signing epoch)
_SIGNING_EPOCH_UNIX_S = 1420070400
#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces (PX4: skips the checks)
_FORCE_MAGIC = 21196
_INT32_MAX = 2**31 - 1

CAPABILITIES = (mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)

MAX_READS_PER_POLL = 16  #: transport reads per link per poll (bounds the time in poll)
PARAMS_PER_POLL = 24  #: PARAM_VALUEs per link per poll while a list is streaming
MISSION_RETRY_S = 1.0  #: re-request a mission item after this long without an answer
MISSION_RETRIES = 5
MIN_INTERVAL_S = 0.004  #: fastest telemetry rate accepted (250 Hz)

#: modes in which PX4 answers a transition to FW with TEMPORARILY_REJECTED (vtol_att_control:
#: take-off, land, return; the stand-in has no orbit mode)
_NO_FW_TRANSITION_MODES = (FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RTL)

_M = mavlink2
# Messages the server streams and their default rates (Hz; 0 = off until requested), per link
# mode. "normal" (the QGroundControl link, UDP 14550) has the message set of PX4's mavlink
# "normal" mode at its rates, except the seven position/attitude streams that PX4 SITL's
# px4-rc.mavlink raises to 50 Hz: here 5-10 Hz, what QGroundControl needs (a Python server
# packing 50 Hz streams on two links costs the in-process loop more than it gives; a ground
# station wanting more asks with SET_MESSAGE_INTERVAL). "onboard" (the API link, UDP 14540) has
# PX4's onboard-mode rates. Measured on PX4 SITL (airframe 1040) through `hitl-bridge sitl`, in
# PX4's time; PX4's OPEN_DRONE_ID_*, PING, TIMESYNC, SYSTEM_TIME, ODOMETRY and HIGHRES_IMU are
# not sent (docs/px4_differences.md).
LINK_RATES_HZ: dict[str, dict[int, float]] = {
    "normal": {
        _M.MAVLINK_MSG_ID_ATTITUDE: 10.0, _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
        _M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0, _M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 5.0,
        _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0, _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
        _M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0, _M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
        _M.MAVLINK_MSG_ID_VFR_HUD: 4.0, _M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        _M.MAVLINK_MSG_ID_ALTITUDE: 1.0, _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        _M.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0, _M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
        _M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5, _M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.5,
        _M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, _M.MAVLINK_MSG_ID_VIBRATION: 0.1,
    },
    "onboard": {
        _M.MAVLINK_MSG_ID_ATTITUDE: 100.0, _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
        _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0, _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
        _M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0, _M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
        _M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0, _M.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
        _M.MAVLINK_MSG_ID_VFR_HUD: 10.0, _M.MAVLINK_MSG_ID_ALTITUDE: 10.0,
        _M.MAVLINK_MSG_ID_SYS_STATUS: 5.0, _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
        _M.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0, _M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
        _M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0, _M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        _M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, _M.MAVLINK_MSG_ID_VIBRATION: 0.5,
    },
}
#: the QGroundControl link's rates (the first link's)
DEFAULT_RATES_HZ: dict[int, float] = LINK_RATES_HZ["normal"]

# MAV_SYS_STATUS_SENSOR bits the stand-in reports present/enabled/healthy
_SENSORS = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink2.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
            | mavlink2.MAV_SYS_STATUS_SENSOR_GPS | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | mavlink2.MAV_SYS_STATUS_AHRS | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
            | mavlink2.MAV_SYS_STATUS_PREARM_CHECK)


# --------------------------------------------------------------------------- vehicle snapshot
def _zeros(n: int) -> Callable[[], F64]:
    return lambda: np.zeros(n)


@dataclass(slots=True)
class VehicleView:
    """What the ground station shows, filled by the autopilot each tick (assign a new one or
    update this one in place: ``server.vehicle`` is read at every ``poll``).

    Armed state, mode, VTOL state, landed state and home come from the :class:`Commander`
    (the object the commands change), so that an ACK and the next HEARTBEAT never disagree.
    """

    time_s: float = 0.0  #: simulation time since boot (s)
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_msl_m: float = 0.0  #: altitude (the project's "MSL": WGS-84 ellipsoidal height)
    pos_ned_m: F64 = field(default_factory=_zeros(3))  #: (3,) NED from the sim origin
    vel_ned_m_s: F64 = field(default_factory=_zeros(3))  #: (3,) NED velocity
    q_wxyz: F64 = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))  #: FRD->NED
    euler_rad: F64 = field(default_factory=_zeros(3))  #: (3,) roll, pitch, yaw (ZYX)
    omega_frd_rad_s: F64 = field(default_factory=_zeros(3))  #: (3,) body rates
    airspeed_m_s: float = 0.0
    throttle: float = 0.0  #: 0..1 (VFR_HUD)
    battery_voltage_v: float = math.nan
    battery_current_a: float = math.nan
    battery_remaining_pct: float = -1.0  #: -1 unknown
    battery_consumed_mah: float = -1.0  #: -1 unknown
    servo_output_us: tuple[int, ...] = ()  #: up to 16 outputs, PWM µs (SERVO_OUTPUT_RAW)
    gps_fix_type: int = 3  #: GPS_FIX_TYPE (3 = 3D)
    gps_satellites: int = 12
    gps_hdop: float = 0.8
    gps_vdop: float = 1.2
    #: (3,) attitude setpoint roll, pitch, yaw (rad; NaN: none yet) and its normalised thrust
    attitude_target_rad: F64 = field(default_factory=lambda: np.full(3, math.nan))
    thrust_target: float = math.nan
    #: (3,) position and velocity setpoints, NED (NaN where the guidance sets none)
    pos_target_ned_m: F64 = field(default_factory=lambda: np.full(3, math.nan))
    vel_target_ned_m_s: F64 = field(default_factory=lambda: np.full(3, math.nan))
    #: static and differential pressure (hPa) and temperature (degC), ISA at the altitude
    pressure_hpa: float = 1013.25
    diff_pressure_hpa: float = 0.0
    temperature_c: float = 15.0
    #: (3,) accelerometer vibration levels (m/s^2, RMS of the high-passed samples)
    vibration_m_s2: F64 = field(default_factory=_zeros(3))

    @property
    def groundspeed_m_s(self) -> float:
        return float(np.hypot(self.vel_ned_m_s[0], self.vel_ned_m_s[1]))

    @property
    def heading_deg(self) -> float:
        """Yaw in degrees, 0..360."""
        return math.degrees(float(self.euler_rad[2])) % 360.0


# --------------------------------------------------------------------------- counters
@dataclass(slots=True)
class GcsCounters:
    """Protocol-level counters (framing counters are each link's :class:`LinkCounters`)."""

    messages_in: int = 0
    messages_out: int = 0
    undecodable: int = 0  #: CRC-valid frames pymavlink could not decode
    unsigned_refused: int = 0  #: MAVLink 2 frames without a signature on a signed link
    mavlink1_refused: int = 0  #: MAVLink 1 frames on a signed link
    bad_signature: int = 0
    replayed: int = 0  #: signature timestamp not newer than the stream's last one
    stale_stream: int = 0  #: a new signed stream more than a minute behind our clock
    not_for_us: int = 0  #: addressed to another system/component, or our own echo
    handler_errors: int = 0  #: a handler raised: logged, the link goes on
    telemetry_errors: int = 0  #: a telemetry message that could not be packed (not sent)
    commands: int = 0
    commands_unsupported: int = 0
    commands_refused: int = 0
    params_set: int = 0
    params_refused: int = 0
    mission_uploads: int = 0
    mission_errors: int = 0
    manual_control_in: int = 0  #: MANUAL_CONTROL accepted (joystick, MAVSDK ManualControl)
    manual_control_lost: int = 0  #: sticks that stopped for MANUAL_CONTROL_LOSS_S

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


# --------------------------------------------------------------------------- signing
#: Bytes read from a signing key file (64 hex digits and some whitespace fit many times).
_MAX_KEY_FILE_BYTES = 1024


def load_signing_key(source: bytes | str | Path) -> bytes:
    """The 32-byte signing key: raw ``bytes``, or a file holding 32 raw bytes or 64 hex
    digits (whitespace ignored). Raises ValueError naming the file, never showing the key."""
    if isinstance(source, bytes):
        data = source
        where = "signing key"
    else:
        path = Path(source)
        where = f"signing key file {path}"
        try:
            with path.open("rb") as fh:  # a key is 32 or ~65 bytes: never read a device whole
                data = fh.read(_MAX_KEY_FILE_BYTES + 1)
        except OSError as exc:
            raise ValueError(f"{where}: cannot read ({exc.strerror})") from None
        if len(data) > _MAX_KEY_FILE_BYTES:
            raise ValueError(f"{where}: expected 32 raw bytes or 64 hex digits, got a file of "
                             f"more than {_MAX_KEY_FILE_BYTES} bytes")
    if len(data) == 32:
        return data
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ValueError(f"{where}: expected 32 raw bytes or 64 hex digits")


def signing_timestamp(unix_s: float) -> int:
    """MAVLink signing timestamp (10 µs units since 2015-01-01) of a Unix time."""
    return int((unix_s - _SIGNING_EPOCH_UNIX_S) * 100_000)


class _Codec(mavlink2.MAVLink):  # type: ignore[misc]
    """pymavlink's codec with a signature check that verifies the signature BEFORE it records
    the stream's timestamp: pymavlink's own check stores the timestamp first, so one forged
    frame with a future timestamp would lock the real ground station out."""

    def __init__(self, src_system: int, src_component: int) -> None:
        super().__init__(None, src_system, src_component)
        self.last_failure = ""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        h = hashlib.sha256()
        h.update(signing.secret_key)
        h.update(bytes(msgbuf[:-6]))
        if not hmac.compare_digest(h.digest()[:6], bytes(msgbuf[-6:])):
            self.last_failure = "bad_signature"
            return False
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        key = (link_id, srcSystem, srcComponent)
        last = signing.stream_timestamps.get(key)
        if last is not None:
            if timestamp <= last:
                self.last_failure = "replayed"
                return False
        elif timestamp + 6_000_000 < signing.timestamp:  # 60 s in 10 µs units
            self.last_failure = "stale_stream"
            return False
        signing.stream_timestamps[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


# --------------------------------------------------------------------------- links
class _Link:
    def __init__(self, url: str, endpoint: MavEndpoint, index: int, mode: str) -> None:
        self.url = url
        self.ep = endpoint
        self.index = index
        self.mode = mode
        self.rates_hz = LINK_RATES_HZ[mode]
        self.intervals_s: dict[int, float] = {
            mid: (1.0 / hz if hz > 0 else -1.0) for mid, hz in self.rates_hz.items()}
        self.next_due_s: dict[int, float] = {}
        self.next_heartbeat_s = 0.0
        self.param_queue: collections.deque[int] = collections.deque()

    @property
    def codec(self) -> _Codec:
        codec: _Codec = self.ep.mav
        return codec


@dataclass(slots=True)
class _Upload:
    link: _Link
    partner: tuple[int, int]
    mission_type: int
    count: int
    items: list[MissionItem]
    last_s: float
    retries: int = 0


@dataclass(slots=True)
class _Cmd:
    """A command normalised from COMMAND_LONG or COMMAND_INT."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    is_int: bool
    frame: int  #: COMMAND_INT's frame; COMMAND_LONG: MAV_FRAME_GLOBAL (PX4's reading)
    x: int  #: COMMAND_INT x (degE7 in global frames)
    y: int


def _encode_param(ptype: ParamType, value: float) -> float:
    if ptype == ParamType.INT32:  # bytewise: the int's bytes in the float field (PX4)
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


#: MANUAL_CONTROL timeout on the wall clock (PX4's COM_RC_LOSS_T default): the sticks come
#: from a person at wall-clock rate whatever the simulation's speed
MANUAL_CONTROL_LOSS_S = 0.5
_AXIS_UNUSED = 32767  # INT16_MAX: the axis is not used (common.xml)
_RALLY_POINT = 5100  # MAV_CMD_NAV_RALLY_POINT
_INJECT_FAILURE = 420  # MAV_CMD_INJECT_FAILURE
_FENCE_FRAMES = frozenset({mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT,
                           mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})


#: the MAV_MISSION_RESULT of a mission item field that failed its check
_MISSION_PARAM_ERRORS = {
    "param1": MissionItemError.INVALID_PARAM1, "param2": MissionItemError.INVALID_PARAM2,
    "param3": MissionItemError.INVALID_PARAM3, "param4": MissionItemError.INVALID_PARAM4,
    "x": MissionItemError.INVALID_PARAM5_X, "y": MissionItemError.INVALID_PARAM6_Y,
    "z": MissionItemError.INVALID_PARAM7}


def _message_id(message: str, field: str, value: float) -> float:
    return int_in(message, field, value, 0, 2**24 - 1)  # MAVLink 2 ids are 24 bits


def _interval_us(message: str, field: str, value: float) -> float:
    # -1 stops, 0 is the default rate; MESSAGE_INTERVAL reports the interval as an int32
    return in_range(message, field, value, -1.0, 2**31 - 1)


#: A field check: (message name, field name, value) -> the value, or raises BadField.
FieldRule = Callable[[str, str, float], float]
_F: FieldRule = finite
_N: FieldRule = finite_or_nan  # NaN = not set (common.xml)

#: The commands the server runs, with the check of each of the 7 parameters it reads (None:
#: not read). A command not listed is answered MAV_RESULT_UNSUPPORTED; one whose parameter
#: fails is answered MAV_RESULT_DENIED (counted in ``guard``). COMMAND_INT's param5/6 are its
#: integer x, y.
COMMAND_RULES: dict[int, tuple[FieldRule | None, ...]] = {
    mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: (_F, _N, None, None, None, None, None),
    mavlink2.MAV_CMD_NAV_TAKEOFF: (None, None, None, None, None, None, _N),
    mavlink2.MAV_CMD_DO_VTOL_TRANSITION: (_F, None, None, None, None, None, None),
    mavlink2.MAV_CMD_NAV_LAND: (None,) * 7,
    mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: (None,) * 7,
    mavlink2.MAV_CMD_DO_SET_MODE: (_F, _F, _F, None, None, None, None),
    mavlink2.MAV_CMD_DO_REPOSITION: (None, None, None, _N, _N, _N, _N),
    mavlink2.MAV_CMD_MISSION_START: (None,) * 7,
    mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT: (_F, None, None, None, None, None, None),
    mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: (_message_id, _interval_us, None, None, None, None,
                                            None),
    mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL: (_message_id, None, None, None, None, None, None),
    mavlink2.MAV_CMD_REQUEST_MESSAGE: (_message_id, None, None, None, None, None, None),
    mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (None,) * 7,
    # failure unit, failure type, instance (hitl_bridge.standin.failure_injection)
    _INJECT_FAILURE: (_F, _F, _F, None, None, None, None),
}


def check_command(cmd: _Cmd) -> None:
    """Raise BadField for the first parameter of ``cmd`` that fails its :data:`COMMAND_RULES`
    check (unknown commands pass: they are answered unsupported)."""
    rules = COMMAND_RULES.get(cmd.command)
    if rules is None:
        return
    kind = "COMMAND_INT" if cmd.is_int else "COMMAND_LONG"
    entry = mavlink2.enums["MAV_CMD"].get(cmd.command)
    message = f"{kind}({entry.name if entry is not None else cmd.command})"
    names = ("param1", "param2", "param3", "param4") + (
        ("x", "y", "z") if cmd.is_int else ("param5", "param6", "param7"))
    for rule, name, value in zip(rules, names, cmd.params, strict=True):
        if rule is not None:
            rule(message, name, value)


_INT_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


def _decode_param(wire_type: int, raw: float) -> float:
    fmt = _INT_FORMATS.get(wire_type)
    if fmt is None:
        return float(raw)
    buf = struct.pack("<f", raw)
    return float(struct.unpack_from(fmt, buf)[0])


class GcsServer:
    """Serves ground-station links for one vehicle. Call :meth:`poll` often (each control
    tick); it never blocks and does bounded work (see the ``*_PER_POLL`` constants).

    ``links``: transport URLs (see :func:`hitl_bridge.mavlink.transport.open_transport`).
    ``signing_key``: None (no signing), 32 key bytes, or a key file path
    (:func:`load_signing_key`). Raises ValueError for a bad URL or key, OSError if a port
    cannot be opened.
    """

    def __init__(self, links: list[str], vehicle: VehicleView, commander: Commander,
                 params: ParamStore, sysid: int = 1, compid: int = 1,
                 signing_key: bytes | str | Path | None = None,
                 modes: list[str] | None = None) -> None:
        if not 1 <= sysid <= 255 or not 1 <= compid <= 255:
            raise ValueError("sysid and compid must be 1..255 (QGC ignores 0)")
        self.vehicle = vehicle
        self.commander = commander
        self.params = params
        self.sysid, self.compid = sysid, compid
        self.counters = GcsCounters()
        self.guard = InputGuard("gcs")
        self._key = load_signing_key(signing_key) if signing_key is not None else None
        self._links: list[_Link] = []
        try:
            for i, url in enumerate(links):
                ep = MavEndpoint(open_transport(url), sysid, compid)
                ep.mav = _Codec(sysid, compid)
                if self._key is not None:
                    s = ep.mav.signing
                    s.secret_key = self._key
                    s.sign_outgoing = True
                    s.link_id = i & 0xFF
                    s.timestamp = signing_timestamp(time.time())
                    log.info("%s: MAVLink 2 signing on", url)
                mode = modes[i] if modes is not None else ("normal" if i == 0 else "onboard")
                if mode not in LINK_RATES_HZ:
                    raise ValueError(f"link mode must be one of {sorted(LINK_RATES_HZ)}, got "
                                     f"{mode!r}")
                self._links.append(_Link(url, ep, i, mode))
        except BaseException:
            self.close()
            raise
        self._upload: _Upload | None = None
        self._manual_last_s: float | None = None
        self._fence: list[MissionItem] = []
        self._rally: list[MissionItem] = []
        self._last_mission_current: tuple[int, int] | None = None
        self._last_state = (commander.armed, commander.mode)
        #: MAV_CMD_INJECT_FAILURE's handler (:mod:`hitl_bridge.standin.failure_injection`),
        #: set by the owner of the plant; None: the command is UNSUPPORTED
        self.failure_injection: Any = None
        #: what the server acts on, by message id (the fuzz test sends extreme values of
        #: every field of each of these; commands: :data:`COMMAND_RULES`)
        self.handlers: dict[int, Callable[[_Link, MAVLinkMessage, float], None]] = {
            mavlink2.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mavlink2.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            mavlink2.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            mavlink2.MAVLINK_MSG_ID_MANUAL_CONTROL: self._on_manual_control,
            mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            mavlink2.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            mavlink2.MAVLINK_MSG_ID_MISSION_COUNT: self._on_mission_count,
            mavlink2.MAVLINK_MSG_ID_MISSION_ITEM_INT: self._on_mission_item,
            mavlink2.MAVLINK_MSG_ID_MISSION_ITEM: self._on_mission_item,
            mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_mission_request_list,
            mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_INT: self._on_mission_request,
            mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST: self._on_mission_request,
            mavlink2.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_mission_clear_all,
            mavlink2.MAVLINK_MSG_ID_MISSION_SET_CURRENT: self._on_mission_set_current,
            mavlink2.MAVLINK_MSG_ID_MISSION_ACK: lambda link, msg, now: None,
        }
        self._builders: dict[int, Callable[[], MAVLinkMessage | None]] = {
            mavlink2.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            mavlink2.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            mavlink2.MAVLINK_MSG_ID_ALTITUDE: self._altitude,
            mavlink2.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT: self._mission_current,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target_local_ned,
            mavlink2.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._estimator_status,
            mavlink2.MAVLINK_MSG_ID_SCALED_PRESSURE: self._scaled_pressure,
            mavlink2.MAVLINK_MSG_ID_VIBRATION: self._vibration,
            mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            mavlink2.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
        }

    # ------------------------------------------------------------------ lifecycle
    @property
    def link_urls(self) -> list[str]:
        return [link.url for link in self._links]

    def link_counters(self, index: int) -> LinkCounters:
        """Framing counters (bytes, frames, bad CRCs, unknown ids, garbage) of link ``index``."""
        return self._links[index].ep.counters

    def close(self) -> None:
        for link in self._links:
            link.ep.close()

    def poll(self, now_wall_s: float) -> None:
        """Receive and answer what arrived, then send what is due at ``now_wall_s`` (a
        monotonic wall-clock time in seconds, e.g. ``time.monotonic()``)."""
        if self._key is not None:
            ts = signing_timestamp(time.time())
            for link in self._links:
                s = link.codec.signing
                s.timestamp = max(s.timestamp, ts)
        for link in self._links:
            for _ in range(MAX_READS_PER_POLL):
                frames = link.ep.recv_frames(0.0)
                if not frames:
                    break
                for frame in frames:
                    self._on_frame(link, frame, now_wall_s)
        self._check_manual_control(now_wall_s)
        self._send_events()
        self._check_upload(now_wall_s)
        for link in self._links:
            self._send_due(link, now_wall_s)

    # ------------------------------------------------------------------ sending
    def _send(self, link: _Link, msg: MAVLinkMessage) -> None:
        link.ep.send(msg)
        self.counters.messages_out += 1

    def _broadcast(self, msg: MAVLinkMessage) -> None:
        for link in self._links:
            self._send(link, msg)

    def statustext(self, severity: Severity, text: str) -> None:
        """Send a STATUSTEXT (at most 50 characters are kept) on every link."""
        data = text.encode("ascii", "replace")[:50]
        self._broadcast(mavlink2.MAVLink_statustext_message(int(severity), data, 0, 0))

    def _send_events(self) -> None:
        for severity, text in self.commander.pop_events():
            self.statustext(severity, text)
        for seq in self.commander.pop_reached():
            self._broadcast(mavlink2.MAVLink_mission_item_reached_message(seq))
        state = (self.commander.armed, self.commander.mode)
        if state != self._last_state:  # e.g. auto-disarm, takeoff done: tell them at once
            self._last_state = state
            self._broadcast(self._heartbeat())
        cur = (self.commander.mission_index, len(self.commander.mission))
        if cur != self._last_mission_current:
            self._last_mission_current = cur
            self._broadcast(self._mission_current())

    def _send_due(self, link: _Link, now: float) -> None:
        if now >= link.next_heartbeat_s:
            self._send(link, self._heartbeat())
            link.next_heartbeat_s = max(link.next_heartbeat_s + 1.0, now)
        for mid, interval in link.intervals_s.items():
            if interval <= 0:
                continue
            due = link.next_due_s.get(mid, now)
            if now >= due:
                try:
                    msg = self._builders[mid]()
                    if msg is not None:
                        self._send(link, msg)
                except (ValueError, OverflowError, struct.error) as exc:  # a value off its field
                    self.counters.telemetry_errors += 1
                    if self.counters.telemetry_errors == 1:
                        log.warning("%s: telemetry message %d not sent: %s (further ones are "
                                    "only counted)", link.url, mid, exc)
                # keep the phase, but never try to catch up a backlog after a stall
                nxt = due + interval
                link.next_due_s[mid] = nxt if nxt > now else now + interval
        n = len(self.params)
        for _ in range(min(PARAMS_PER_POLL, len(link.param_queue))):
            i = link.param_queue.popleft()
            if i < n:
                self._send(link, self._param_value(i))

    # ------------------------------------------------------------------ receiving
    def _on_frame(self, link: _Link, frame: RawFrame, now: float) -> None:
        c = self.counters
        codec = link.codec
        try:
            msg = link.ep.decode(frame)
        except mavlink2.MAVError as exc:
            if self._key is not None and "signature" in str(exc):
                raw = frame.frame
                if raw[0] == STX_V1:
                    c.mavlink1_refused += 1
                elif raw[2] & IFLAG_SIGNED:
                    name = codec.last_failure or "bad_signature"
                    setattr(c, name, getattr(c, name) + 1)
                else:
                    c.unsigned_refused += 1
            else:
                c.undecodable += 1
            codec.last_failure = ""
            return
        c.messages_in += 1
        if frame.sysid == self.sysid and frame.compid == self.compid:
            c.not_for_us += 1  # our own frames coming back (a loop in the network)
            return
        handler = self.handlers.get(frame.msg_id)
        if handler is None:
            return
        try:
            handler(link, msg, now)
        except BadField as exc:  # a field failed its check: the message is ignored
            self.guard.refuse(exc)
        except Exception:  # a malformed but CRC-valid message must not stop the vehicle
            c.handler_errors += 1
            log.exception("%s: error handling %s", link.url, msg.get_type())

    def _for_us(self, msg: MAVLinkMessage, mission: bool = False) -> bool:
        ts = int(getattr(msg, "target_system", 0))
        tc = int(getattr(msg, "target_component", 0))
        comps = (0, self.compid, mavlink2.MAV_COMP_ID_MISSIONPLANNER) if mission else (
            0, self.compid)
        if ts in (0, self.sysid) and tc in comps:
            return True
        self.counters.not_for_us += 1
        return False

    # ------------------------------------------------------------------ commands
    def _on_command_long(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg):
            return
        cmd = _Cmd(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                      msg.param5, msg.param6, msg.param7), False,
                   mavlink2.MAV_FRAME_GLOBAL, 0, 0)
        self._command(link, msg, cmd)

    def _on_command_int(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg):
            return
        cmd = _Cmd(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                      float(msg.x), float(msg.y), msg.z), True, int(msg.frame),
                   int(msg.x), int(msg.y))
        self._command(link, msg, cmd)

    def _on_set_mode(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if int(msg.target_system) != self.sysid:
            self.counters.not_for_us += 1
            return
        cmd = _Cmd(mavlink2.MAV_CMD_DO_SET_MODE,
                   (float(msg.base_mode), float((msg.custom_mode >> 16) & 0xFF),
                    float((msg.custom_mode >> 24) & 0xFF), 0.0, 0.0, 0.0, 0.0), False,
                   mavlink2.MAV_FRAME_GLOBAL, 0, 0)
        self._command(link, msg, cmd)

    def _on_manual_control(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        """Sticks, scaled as PX4's mavlink receiver does (x, y, r / 1000; z / 1000 in 0..1,
        0.5 centre). An axis at INT16_MAX is "not used": centred; one outside -1000..1000
        refuses the message (BadField)."""
        if int(msg.target) not in (0, self.sysid):
            self.counters.not_for_us += 1
            return

        def axis(name: str, v: int, centre: float = 0.0) -> float:
            if v == _AXIS_UNUSED:
                return centre
            return in_range("MANUAL_CONTROL", name, v, -1000, 1000) / 1000.0

        sticks = (axis("x", msg.x), axis("y", msg.y), axis("z", msg.z, 0.5), axis("r", msg.r))

        self.counters.manual_control_in += 1
        self._manual_last_s = now
        self.commander.manual_control(*sticks)

    def _check_manual_control(self, now: float) -> None:
        last = self._manual_last_s
        if last is not None and now - last > MANUAL_CONTROL_LOSS_S:
            self._manual_last_s = None
            self.counters.manual_control_lost += 1
            log.warning("manual control lost (no MANUAL_CONTROL for %.1f s)",
                        MANUAL_CONTROL_LOSS_S)
            self.commander.manual_control_lost()

    def _command(self, link: _Link, msg: MAVLinkMessage, cmd: _Cmd) -> None:
        c = self.counters
        c.commands += 1
        after: list[MAVLinkMessage] = []
        try:
            check_command(cmd)
        except BadField as exc:
            self.guard.refuse(exc)
            result, reason = mavlink2.MAV_RESULT_DENIED, ""
        else:
            result, reason = self._run_command(link, cmd, after)
        if result == mavlink2.MAV_RESULT_UNSUPPORTED:
            c.commands_unsupported += 1
        elif result != mavlink2.MAV_RESULT_ACCEPTED:
            c.commands_refused += 1
        self._send(link, mavlink2.MAVLink_command_ack_message(
            cmd.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        for extra in after:
            self._send(link, extra)
        if reason and cmd.command != mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            self.statustext(Severity.WARNING, reason)  # the commander reports arming itself

    def _run_command(self, link: _Link, cmd: _Cmd, after: list[MAVLinkMessage]
                     ) -> tuple[int, str]:
        p = cmd.params
        cm = self.commander
        ok_res = mavlink2.MAV_RESULT_ACCEPTED
        denied = mavlink2.MAV_RESULT_DENIED
        k = cmd.command
        if k not in COMMAND_RULES:
            return mavlink2.MAV_RESULT_UNSUPPORTED, ""
        if k == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(p[1]) == _FORCE_MAGIC if math.isfinite(p[1]) else False
            if p[0] == 1.0:
                ok, why = cm.arm(force)
                return (ok_res, "") if ok else (mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, why)
            if p[0] == 0.0:
                ok, why = cm.disarm(force)
                return (ok_res, "") if ok else (denied, why)
            return denied, "Arm/disarm: param1 must be 0 or 1"
        if k == mavlink2.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            rel: float | None = None
            if math.isfinite(alt):
                rel = alt if self._relative_frame(cmd) else alt - cm.home_geo[2]
            return self._ok(cm.takeoff(rel))
        if k == mavlink2.MAV_CMD_DO_VTOL_TRANSITION:
            if p[0] not in (float(VtolState.MC), float(VtolState.FW)):
                return denied, "Transition: param1 must be 3 (MC) or 4 (FW)"
            target = VtolState(int(p[0]))
            if not (cm.armed and cm.in_air):
                # PX4's vtol_att_control accepts it and its preflight check then complains
                self.statustext(Severity.CRITICAL, "Transition ignored: vehicle on the ground")
                return ok_res, ""
            if target == VtolState.FW and cm.mode in _NO_FW_TRANSITION_MODES:
                # PX4 (vtol_att_control): not now, retry later; no text
                return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, ""
            return self._ok(cm.transition(target))
        if k == mavlink2.MAV_CMD_NAV_LAND:
            return self._ok(cm.land())
        if k == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._ok(cm.rtl())
        if k == mavlink2.MAV_CMD_DO_SET_MODE:
            custom = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if not math.isfinite(p[0]) or not int(p[0]) & custom:
                return denied, "Only PX4 custom modes are supported"
            main = int(p[1]) if math.isfinite(p[1]) else -1
            sub = int(p[2]) if math.isfinite(p[2]) else -1
            mode = FlightMode.from_px4(main, sub)
            if mode is None:
                return denied, f"Mode {main}/{sub} not supported"
            return self._ok(cm.set_mode(mode))
        if k == mavlink2.MAV_CMD_DO_REPOSITION:
            return self._reposition(cmd)
        if k == mavlink2.MAV_CMD_MISSION_START:
            return self._ok(cm.start_mission())
        if k == mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT:
            if not math.isfinite(p[0]):
                return denied, "Mission item out of range"
            return self._ok(cm.set_mission_current(int(p[0])))
        if k == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(link, p[0], p[1])
        if k == mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            if mid not in link.intervals_s:
                return mavlink2.MAV_RESULT_UNSUPPORTED, ""
            iv = link.intervals_s[mid]
            after.append(mavlink2.MAVLink_message_interval_message(
                mid, int(round(iv * 1e6)) if iv > 0 else -1))
            return ok_res, ""
        if k in (mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            mid = mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            if k == mavlink2.MAV_CMD_REQUEST_MESSAGE:
                mid = int(p[0]) if math.isfinite(p[0]) else -1
            builder = self._builders.get(mid)
            if builder is None:
                return mavlink2.MAV_RESULT_UNSUPPORTED, ""
            out = builder()
            if out is None:
                return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, ""
            after.append(out)
            return ok_res, ""
        if k == _INJECT_FAILURE:
            return self._inject_failure(p)
        return mavlink2.MAV_RESULT_UNSUPPORTED, ""

    # ------------------------------------------------------------------ failure injection
    def _inject_failure(self, p: Any) -> tuple[int, str]:
        """MAV_CMD_INJECT_FAILURE: the plant's failure injection decides (DENIED unless
        SYS_FAILURE_EN is 1, as PX4)."""
        fi = self.failure_injection
        if fi is None:
            return mavlink2.MAV_RESULT_UNSUPPORTED, ""
        result, text = fi.command(float(p[0]), float(p[1]), float(p[2]))
        return int(result), text

    @staticmethod
    def _ok(outcome: tuple[bool, str]) -> tuple[int, str]:
        ok, why = outcome
        return (mavlink2.MAV_RESULT_ACCEPTED, "") if ok else (mavlink2.MAV_RESULT_DENIED, why)

    @staticmethod
    def _relative_frame(cmd: _Cmd) -> bool:
        return cmd.is_int and cmd.frame in (mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                            mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

    def _reposition(self, cmd: _Cmd) -> tuple[int, str]:
        cm = self.commander
        p = cmd.params
        if cmd.is_int and cmd.frame not in (
                mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT,
                mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return mavlink2.MAV_RESULT_UNSUPPORTED, "Reposition: unsupported frame"
        if cmd.is_int:
            unset = (cmd.x == 0 and cmd.y == 0) or _INT32_MAX in (cmd.x, cmd.y)
            lat, lon = (math.nan, math.nan) if unset else (cmd.x * 1e-7, cmd.y * 1e-7)
        else:
            lat, lon = p[4], p[5]
        alt = p[6]
        here = cm.pos_ned_m
        if math.isfinite(lat) and math.isfinite(lon):
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return mavlink2.MAV_RESULT_DENIED, "Reposition: invalid position"
            target = cm.origin.to_ned(lat, lon, cm.origin.alt_m)
        else:
            target = here.copy()
        if math.isfinite(alt):
            if self._relative_frame(cmd):
                target[2] = float(cm.home_ned_m[2]) - alt
            else:
                target[2] = cm.origin.alt_m - alt
        else:
            target[2] = here[2]
        yaw = math.radians(p[3]) if math.isfinite(p[3]) else None
        return self._ok(cm.reposition(target, yaw))

    def _set_interval(self, link: _Link, mid_f: float, interval_us: float) -> tuple[int, str]:
        mid = int(mid_f) if math.isfinite(mid_f) else -1
        if mid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            return mavlink2.MAV_RESULT_DENIED, "HEARTBEAT stays at 1 Hz"
        if mid not in self._builders or mid == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION \
                or not math.isfinite(interval_us):
            return mavlink2.MAV_RESULT_UNSUPPORTED, ""
        if interval_us == 0:  # the link's default rate
            hz = link.rates_hz.get(mid, 0.0)
            link.intervals_s[mid] = 1.0 / hz if hz > 0 else -1.0
        elif interval_us < 0:
            link.intervals_s[mid] = -1.0
        else:
            link.intervals_s[mid] = max(interval_us * 1e-6, MIN_INTERVAL_S)
        link.next_due_s.pop(mid, None)
        return mavlink2.MAV_RESULT_ACCEPTED, ""

    # ------------------------------------------------------------------ parameters
    def _param_value(self, index: int) -> MAVLinkMessage:
        prm = self.params.param(index)
        value = _encode_param(prm.ptype, prm.getter())
        return mavlink2.MAVLink_param_value_message(prm.name.encode("ascii"), value,
                                                    int(prm.ptype), len(self.params), index)

    def _on_param_request_list(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if self._for_us(msg):
            link.param_queue = collections.deque(range(len(self.params)))

    @staticmethod
    def _param_name(msg: MAVLinkMessage) -> str:
        name = msg.param_id
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        return str(name).rstrip("\0")

    def _on_param_request_read(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg):
            return
        index = int(msg.param_index)
        if index < 0:
            name = self._param_name(msg)
            if name not in self.params:
                self.counters.params_refused += 1
                self.statustext(Severity.WARNING, f"unknown parameter {name}")
                return
            index = self.params.index_of(name)
        if index >= len(self.params):
            self.counters.params_refused += 1
            return
        self._send(link, self._param_value(index))

    def _on_param_set(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg):
            return
        name = self._param_name(msg)
        try:
            ptype = int_in("PARAM_SET", "param_type", msg.param_type, 1, 10)  # MAV_PARAM_TYPE
            value = finite("PARAM_SET", "param_value", _decode_param(ptype, msg.param_value))
        except BadField as exc:
            self.guard.refuse(exc)
            ok, why = False, f"{name}: {exc.field} {exc.why}"
        else:
            ok, why = self.params.set(name, value)
        if ok:
            self.counters.params_set += 1
            log.info("parameter %s = %g", name, value)
        else:
            self.counters.params_refused += 1
            self.statustext(Severity.WARNING, why)
            if name not in self.params:
                return  # no value to report back
        # the current value (new, or old after a refusal) goes to every link, like PX4
        self._broadcast(self._param_value(self.params.index_of(name)))

    # ------------------------------------------------------------------ missions
    def _mission_ack(self, link: _Link, msg: MAVLinkMessage, result: int,
                     mission_type: int) -> None:
        if result != mavlink2.MAV_MISSION_ACCEPTED:
            self.counters.mission_errors += 1
        self._send(link, mavlink2.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type))

    def _stored(self, mission_type: int) -> list[MissionItem] | None:
        if mission_type == mavlink2.MAV_MISSION_TYPE_MISSION:
            return self.commander.mission
        if mission_type == mavlink2.MAV_MISSION_TYPE_FENCE:
            return self._fence
        if mission_type == mavlink2.MAV_MISSION_TYPE_RALLY:
            return self._rally
        return None

    def _request_item(self, up: _Upload, seq: int) -> None:
        self._send(up.link, mavlink2.MAVLink_mission_request_int_message(
            up.partner[0], up.partner[1], seq, up.mission_type))

    def _on_mission_count(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None and (self._upload.partner != partner
                                         or self._upload.link is not link):
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_DENIED, mtype)
            return
        self._upload = None
        count = int(msg.count)
        if self._stored(mtype) is None:
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if count > self.commander.p.max_mission_items:
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_NO_SPACE, mtype)
            return
        if count == 0:
            if mtype == mavlink2.MAV_MISSION_TYPE_MISSION:
                self.commander.set_mission([])
            elif mtype == mavlink2.MAV_MISSION_TYPE_FENCE:
                self._set_fence([])
            elif mtype == mavlink2.MAV_MISSION_TYPE_RALLY:
                self._set_rally([])
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)
            return
        self._upload = _Upload(link, partner, mtype, count, [], now)
        self._request_item(self._upload, 0)

    def _on_mission_item(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        up = self._upload
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if up is None or up.partner != partner or up.link is not link:
            return  # a late duplicate after the upload ended
        mtype = int(getattr(msg, "mission_type", 0))
        seq = int(msg.seq)
        if mtype != up.mission_type or seq != len(up.items):
            self._request_item(up, len(up.items))  # out of order: ask again for ours
            up.last_s = now
            return
        err: MissionItemError | None = None
        try:
            item = self._item_from_msg(msg)
        except BadField as exc:
            self.guard.refuse(exc)
            item = None
            err = _MISSION_PARAM_ERRORS[exc.field]
        if err is not None:
            pass  # a field failed its check
        elif item is None:
            err = MissionItemError.UNSUPPORTED_FRAME
        elif mtype == mavlink2.MAV_MISSION_TYPE_FENCE:
            err = (None if item.command in FENCE_COMMANDS else MissionItemError.UNSUPPORTED)
            if err is None and item.frame not in _FENCE_FRAMES:
                err = MissionItemError.UNSUPPORTED_FRAME
        elif mtype == mavlink2.MAV_MISSION_TYPE_RALLY:
            err = (None if item.command == _RALLY_POINT else MissionItemError.UNSUPPORTED)
            if err is None and item.frame not in _FENCE_FRAMES:
                err = MissionItemError.UNSUPPORTED_FRAME
            if err is None and not (-900_000_000 <= item.x <= 900_000_000
                                    and -1_800_000_000 <= item.y <= 1_800_000_000):
                err = MissionItemError.INVALID_PARAM5_X
        else:
            err = self.commander.validate_item(item)
        if err is not None or item is None:
            self._upload = None
            self._mission_ack(link, msg, int(err or MissionItemError.UNSUPPORTED), mtype)
            why = err.name if err is not None else "?"
            self.statustext(Severity.WARNING, f"Mission item {seq} refused ({why})")
            return
        up.items.append(item)
        up.last_s = now
        up.retries = 0
        if len(up.items) < up.count:
            self._request_item(up, len(up.items))
            return
        self._upload = None
        if mtype == mavlink2.MAV_MISSION_TYPE_RALLY:
            self._set_rally(up.items)
            self.counters.mission_uploads += 1
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)
            return
        if mtype == mavlink2.MAV_MISSION_TYPE_FENCE:
            try:
                self._set_fence(up.items)
            except FenceError as exc:
                self._mission_ack(link, msg, mavlink2.MAV_MISSION_INVALID_PARAM1
                                  if exc.bad_param1 else mavlink2.MAV_MISSION_UNSUPPORTED,
                                  mtype)
                self.statustext(Severity.WARNING, f"Geofence refused: item {exc.seq}")
                log.warning("geofence upload refused: %s", exc)
                return
            self.counters.mission_uploads += 1
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)
            return
        err2 = self.commander.set_mission(up.items)
        if err2 is not None:
            self._mission_ack(link, msg, int(err2), mtype)
            return
        self.counters.mission_uploads += 1
        self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)

    def _set_rally(self, items: list[MissionItem]) -> None:
        """Store the rally points; the commander returns to the nearest of them and home."""
        origin = self.commander.origin
        self._rally = list(items)
        self.commander.rally_ned_m = [
            np.asarray(origin.to_ned(it.x * 1e-7, it.y * 1e-7, origin.alt_m), dtype=float)
            for it in items]

    def _set_fence(self, items: list[MissionItem]) -> None:
        """Store and apply a fence (raises FenceError, keeping the old one, if it is bad)."""
        origin = self.commander.origin

        def to_ne(lat_deg: float, lon_deg: float) -> tuple[float, float]:
            n, e, _ = origin.to_ned(lat_deg, lon_deg, origin.alt_m)
            return float(n), float(e)

        fence = fence_from_items([FenceItem(it.command, it.param1, it.x, it.y)
                                  for it in items], to_ne)
        self._fence = list(items)
        self.commander.set_fence(fence)
        if items:
            self.statustext(Severity.INFO, f"Geofence: {len(fence.areas)} area(s)")

    @staticmethod
    def _item_from_msg(msg: MAVLinkMessage) -> MissionItem | None:
        """The item (None: a float message whose x, y do not fit its frame's int32); raises
        BadField for an infinite param1..4 (NaN: not set), a non-finite x, y or z."""
        name = msg.get_type()
        for i in range(1, 5):
            finite_or_nan(name, f"param{i}", getattr(msg, f"param{i}"))
        finite(name, "z", msg.z)
        if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_MISSION_ITEM:
            finite(name, "x", msg.x)
            finite(name, "y", msg.y)
        frame = int(msg.frame)
        if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_MISSION_ITEM:
            if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
                return None
            global_frame = frame in (mavlink2.MAV_FRAME_GLOBAL,
                                     mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT)
            scale = 1e7 if global_frame else 1.0
            if abs(msg.x * scale) > _INT32_MAX or abs(msg.y * scale) > _INT32_MAX:
                return None
            x, y = round(msg.x * scale), round(msg.y * scale)
            # the float message names its global frames without _INT; store the int ones
            frame = {mavlink2.MAV_FRAME_GLOBAL: mavlink2.MAV_FRAME_GLOBAL_INT,
                     mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT:
                         mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}.get(frame, frame)
        else:
            x, y = int(msg.x), int(msg.y)
        return MissionItem(command=int(msg.command), frame=frame, param1=float(msg.param1),
                           param2=float(msg.param2), param3=float(msg.param3),
                           param4=float(msg.param4), x=x, y=y, z=float(msg.z),
                           autocontinue=bool(msg.autocontinue))

    def _check_upload(self, now: float) -> None:
        up = self._upload
        if up is None or now - up.last_s < MISSION_RETRY_S:
            return
        if up.retries >= MISSION_RETRIES:
            log.warning("%s: mission upload timed out at item %d", up.link.url, len(up.items))
            self._upload = None
            self.counters.mission_errors += 1
            self._send(up.link, mavlink2.MAVLink_mission_ack_message(
                up.partner[0], up.partner[1], mavlink2.MAV_MISSION_OPERATION_CANCELLED,
                up.mission_type))
            return
        up.retries += 1
        up.last_s = now
        self._request_item(up, len(up.items))

    def _on_mission_request_list(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        items = self._stored(mtype)
        if items is None:
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)
            return
        self._send(link, mavlink2.MAVLink_mission_count_message(
            msg.get_srcSystem(), msg.get_srcComponent(), len(items), mtype))

    def _on_mission_request(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        items = self._stored(mtype)
        seq = int(msg.seq)
        if items is None or not 0 <= seq < len(items):
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = items[seq]
        current = int(seq == self.commander.mission_index)
        dst = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_INT:
            out = mavlink2.MAVLink_mission_item_int_message(
                dst[0], dst[1], seq, it.frame, it.command, current, int(it.autocontinue),
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype)
        else:
            frame = {mavlink2.MAV_FRAME_GLOBAL_INT: mavlink2.MAV_FRAME_GLOBAL,
                     mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
                         mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(it.frame, it.frame)
            scale = 1e-7 if frame in (mavlink2.MAV_FRAME_GLOBAL,
                                      mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT) else 1.0
            out = mavlink2.MAVLink_mission_item_message(
                dst[0], dst[1], seq, frame, it.command, current, int(it.autocontinue),
                it.param1, it.param2, it.param3, it.param4, it.x * scale, it.y * scale, it.z,
                mtype)
        self._send(link, out)

    def _on_mission_clear_all(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype in (mavlink2.MAV_MISSION_TYPE_MISSION, mavlink2.MAV_MISSION_TYPE_ALL):
            self.commander.set_mission([])
        if mtype in (mavlink2.MAV_MISSION_TYPE_FENCE, mavlink2.MAV_MISSION_TYPE_ALL):
            self._set_fence([])
        if mtype in (mavlink2.MAV_MISSION_TYPE_RALLY, mavlink2.MAV_MISSION_TYPE_ALL):
            self._set_rally([])
        if mtype != mavlink2.MAV_MISSION_TYPE_ALL and self._stored(mtype) is None:
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)
            return
        self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)

    def _on_mission_set_current(self, link: _Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        ok, why = self.commander.set_mission_current(int(msg.seq))
        if not ok:
            self.statustext(Severity.WARNING, why)
        self._send(link, self._mission_current())

    # ------------------------------------------------------------------ messages
    def _time_boot_ms(self) -> int:
        return int(self.vehicle.time_s * 1000.0) & 0xFFFFFFFF

    def _time_usec(self) -> int:
        return int(self.vehicle.time_s * 1e6)

    def _heartbeat(self) -> MAVLinkMessage:
        cm = self.commander
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if cm.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        assisted = (mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
                    | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED)
        if cm.mode == FlightMode.POSCTL:
            base |= mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | assisted
        elif cm.mode == FlightMode.ALTCTL:
            base |= (mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                     | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED)
        elif cm.mode != FlightMode.MANUAL:
            base |= mavlink2.MAV_MODE_FLAG_AUTO_ENABLED | assisted
        status = mavlink2.MAV_STATE_ACTIVE if cm.armed else mavlink2.MAV_STATE_STANDBY
        return mavlink2.MAVLink_heartbeat_message(MAV_TYPE_VTOL_FIXEDROTOR,
                                                  mavlink2.MAV_AUTOPILOT_PX4, base,
                                                  cm.mode.custom_mode, status, 3)

    def _autopilot_version(self) -> MAVLinkMessage:
        uid = int.from_bytes(hashlib.sha256(f"hitl-bridge-{self.sysid}".encode()).digest()[:8],
                             "little")
        return mavlink2.MAVLink_autopilot_version_message(
            CAPABILITIES, PX4_FLIGHT_SW_VERSION, 0, 0, 0, list(b"standin\0"), [0] * 8,
            [0] * 8, 0, 0, uid, [0] * 18)

    def _sys_status(self) -> MAVLinkMessage:
        v = self.vehicle
        health = _SENSORS
        if self.commander.prearm_failure() is not None and not self.commander.armed:
            health &= ~mavlink2.MAV_SYS_STATUS_PREARM_CHECK
        return mavlink2.MAVLink_sys_status_message(
            _SENSORS, _SENSORS, health, 0, _sat(v.battery_voltage_v * 1000, 0, 0xFFFF, 0xFFFF),
            _sat(v.battery_current_a * 100, -1, 32767, -1),
            _sat(v.battery_remaining_pct, -1, 100, -1), 0, 0, 0, 0, 0, 0)

    def _battery_status(self) -> MAVLinkMessage | None:
        v = self.vehicle
        if not math.isfinite(v.battery_voltage_v):
            # no reading from the simulator yet: nothing rather than an "unknown" pack, which
            # MAVSDK would report as NaN volts
            return None
        volts = [0xFFFF] * 10
        volts[0] = _sat(v.battery_voltage_v * 1000, 0, 0xFFFE, 0xFFFF)
        return mavlink2.MAVLink_battery_status_message(
            0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO, 32767, volts,
            _sat(v.battery_current_a * 100, -1, 32767, -1),
            _sat(v.battery_consumed_mah, -1, _INT32_MAX, -1), -1,
            _sat(v.battery_remaining_pct, -1, 100, -1), 0, 0, [0] * 4, 0, 0)

    def _attitude(self) -> MAVLinkMessage:
        v = self.vehicle
        e, w = v.euler_rad, v.omega_frd_rad_s
        return mavlink2.MAVLink_attitude_message(self._time_boot_ms(), e[0], e[1], e[2],
                                                 w[0], w[1], w[2])

    def _attitude_quaternion(self) -> MAVLinkMessage:
        v = self.vehicle
        q, w = v.q_wxyz, v.omega_frd_rad_s
        return mavlink2.MAVLink_attitude_quaternion_message(
            self._time_boot_ms(), q[0], q[1], q[2], q[3], w[0], w[1], w[2], [0.0] * 4)

    def _rel_alt_m(self) -> float:
        return float(self.commander.home_ned_m[2] - self.vehicle.pos_ned_m[2])

    def _global_position_int(self) -> MAVLinkMessage:
        v = self.vehicle
        vel = v.vel_ned_m_s
        return mavlink2.MAVLink_global_position_int_message(
            self._time_boot_ms(), _i32(v.lat_deg * 1e7), _i32(v.lon_deg * 1e7),
            _i32(v.alt_msl_m * 1000), _i32(self._rel_alt_m() * 1000),
            *(_i16(x * 100) for x in vel), _sat(v.heading_deg * 100, 0, 35999, 0xFFFF))

    def _local_position_ned(self) -> MAVLinkMessage:
        v = self.vehicle
        p, vel = v.pos_ned_m, v.vel_ned_m_s
        return mavlink2.MAVLink_local_position_ned_message(self._time_boot_ms(), p[0], p[1],
                                                           p[2], vel[0], vel[1], vel[2])

    def _gps_raw_int(self) -> MAVLinkMessage:
        v = self.vehicle
        vel = v.vel_ned_m_s
        cog = math.degrees(math.atan2(vel[1], vel[0])) % 360.0 if v.groundspeed_m_s > 0.5 \
            else None
        return mavlink2.MAVLink_gps_raw_int_message(
            self._time_usec(), v.gps_fix_type, _i32(v.lat_deg * 1e7), _i32(v.lon_deg * 1e7),
            _i32(v.alt_msl_m * 1000), _sat(v.gps_hdop * 100, 0, 0xFFFE, 0xFFFF),
            _sat(v.gps_vdop * 100, 0, 0xFFFE, 0xFFFF),
            _sat(v.groundspeed_m_s * 100, 0, 0xFFFE, 0xFFFF),
            0xFFFF if cog is None else int(cog * 100) % 36000, v.gps_satellites,
            _i32(v.alt_msl_m * 1000), 0, 0, 0, 0, 0)

    def _vfr_hud(self) -> MAVLinkMessage:
        v = self.vehicle
        return mavlink2.MAVLink_vfr_hud_message(
            v.airspeed_m_s, v.groundspeed_m_s, _sat(v.heading_deg, 0, 359, 0),
            _sat(v.throttle * 100, 0, 100, 0), v.alt_msl_m, -float(v.vel_ned_m_s[2]))

    def _altitude(self) -> MAVLinkMessage:
        v = self.vehicle
        return mavlink2.MAVLink_altitude_message(
            self._time_usec(), v.alt_msl_m, v.alt_msl_m, -float(v.pos_ned_m[2]),
            self._rel_alt_m(), math.nan, math.nan)

    def _home_position(self) -> MAVLinkMessage:
        cm = self.commander
        lat, lon, alt = cm.home_geo
        h = cm.home_ned_m
        return mavlink2.MAVLink_home_position_message(
            _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000), h[0], h[1], h[2],
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self._time_usec())

    def _extended_sys_state(self) -> MAVLinkMessage:
        cm = self.commander
        landed = cm.landed_state if cm.armed or cm.landed_state == LandedState.ON_GROUND \
            else LandedState.IN_AIR
        return mavlink2.MAVLink_extended_sys_state_message(int(cm.vtol_state), int(landed))

    def _servo_output_raw(self) -> MAVLinkMessage:
        out = [min(max(int(u), 0), 0xFFFF) for u in self.vehicle.servo_output_us[:16]]
        out += [0] * (16 - len(out))
        return mavlink2.MAVLink_servo_output_raw_message(self._time_usec() & 0xFFFFFFFF, 0, *out)

    def _attitude_target(self) -> MAVLinkMessage:
        """The attitude loop's setpoint (ignore the body rates: type_mask bits 0-2)."""
        v = self.vehicle
        e = v.attitude_target_rad
        q = _quat_from_euler(e) if np.all(np.isfinite(e)) else [1.0, 0.0, 0.0, 0.0]
        thrust = v.thrust_target if math.isfinite(v.thrust_target) else 0.0
        return mavlink2.MAVLink_attitude_target_message(
            self._time_boot_ms(), 0b111, q, 0.0, 0.0, 0.0, min(max(thrust, 0.0), 1.0))

    def _position_target_local_ned(self) -> MAVLinkMessage:
        """The guidance's position and velocity setpoints; unset axes flagged ignored."""
        v = self.vehicle
        p, vel = v.pos_target_ned_m, v.vel_target_ned_m_s
        mask = 0b110111000000  # no acceleration, force, yaw or yaw rate setpoint
        for i in range(3):
            if not math.isfinite(float(p[i])):
                mask |= 1 << i
            if not math.isfinite(float(vel[i])):
                mask |= 1 << (i + 3)
        pz = [float(x) if math.isfinite(float(x)) else 0.0 for x in p]
        vz = [float(x) if math.isfinite(float(x)) else 0.0 for x in vel]
        return mavlink2.MAVLink_position_target_local_ned_message(
            self._time_boot_ms(), mavlink2.MAV_FRAME_LOCAL_NED, mask, *pz, *vz, 0.0, 0.0, 0.0,
            0.0, 0.0)

    def _estimator_status(self) -> MAVLinkMessage:
        """The solution flags of the stand-in's estimator (all or none: it has one validity);
        its test ratios are not computed and sent as 0 (docs/px4_differences.md)."""
        ok = self.commander.estimator_valid
        flags = (mavlink2.ESTIMATOR_ATTITUDE | mavlink2.ESTIMATOR_VELOCITY_HORIZ
                 | mavlink2.ESTIMATOR_VELOCITY_VERT | mavlink2.ESTIMATOR_POS_HORIZ_REL
                 | mavlink2.ESTIMATOR_POS_HORIZ_ABS | mavlink2.ESTIMATOR_POS_VERT_ABS
                 | mavlink2.ESTIMATOR_PRED_POS_HORIZ_REL
                 | mavlink2.ESTIMATOR_PRED_POS_HORIZ_ABS) if ok else 0
        return mavlink2.MAVLink_estimator_status_message(
            self._time_usec(), flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _scaled_pressure(self) -> MAVLinkMessage:
        v = self.vehicle
        return mavlink2.MAVLink_scaled_pressure_message(
            self._time_boot_ms(), v.pressure_hpa, v.diff_pressure_hpa,
            _i16(v.temperature_c * 100), 0)

    def _vibration(self) -> MAVLinkMessage:
        vib = self.vehicle.vibration_m_s2
        return mavlink2.MAVLink_vibration_message(self._time_usec(), float(vib[0]),
                                                  float(vib[1]), float(vib[2]), 0, 0, 0)

    def _mission_current(self) -> MAVLinkMessage:
        cm = self.commander
        n = len(cm.mission)
        if n == 0:
            state = mavlink2.MISSION_STATE_NO_MISSION
        elif cm.mission_index >= n:
            state = mavlink2.MISSION_STATE_COMPLETE
        elif cm.mode == FlightMode.MISSION and cm.armed:
            state = mavlink2.MISSION_STATE_ACTIVE
        else:
            state = mavlink2.MISSION_STATE_NOT_STARTED
        return mavlink2.MAVLink_mission_current_message(
            min(cm.mission_index, max(n - 1, 0)), n, state,
            1 if cm.mode == FlightMode.MISSION else 2)


def _quat_from_euler(e: F64) -> list[float]:
    cr, sr = math.cos(e[0] / 2), math.sin(e[0] / 2)
    cp, sp = math.cos(e[1] / 2), math.sin(e[1] / 2)
    cy, sy = math.cos(e[2] / 2), math.sin(e[2] / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def _sat(x: float, lo: int, hi: int, unknown: int) -> int:
    """``x`` rounded and saturated to ``lo..hi`` for an integer wire field; ``unknown`` if it
    is NaN (a state driven far off by its inputs must still be reportable)."""
    if math.isnan(x):
        return unknown
    if x <= lo:
        return lo
    if x >= hi:
        return hi
    return round(x)


def _i16(x: float) -> int:
    return _sat(x, -32768, 32767, 0)


def _i32(x: float) -> int:
    return _sat(x, -(2**31), _INT32_MAX, 0)


def commander_params(store: ParamStore, commander: Commander) -> None:
    """Expose the commander's settings under PX4's names (MAVSDK's ``set_takeoff_altitude``
    and ``set_return_to_launch_altitude`` write MIS_TAKEOFF_ALT and RTL_RETURN_ALT)."""
    for name, fld in (("MIS_TAKEOFF_ALT", "takeoff_alt_m"),
                      ("RTL_RETURN_ALT", "rtl_return_alt_m"),
                      ("NAV_ACC_RAD", "acceptance_radius_fw_m"),
                      ("NAV_MC_ALT_RAD", "alt_acceptance_mc_m"),
                      ("NAV_FW_ALT_RAD", "alt_acceptance_fw_m"),
                      ("NAV_LOITER_RAD", "loiter_radius_fw_m"),
                      ("COM_DISARM_LAND", "disarm_after_land_s"),
                      ("COM_DISARM_PRFLT", "disarm_preflight_s"),
                      ("MPC_VEL_MANUAL", "manual_max_speed_m_s"),
                      # the guidance's MPC_Z_VEL_MAX_UP/DN bound these too
                      ("SI_MAN_Z_VEL_UP", "manual_max_climb_m_s"),
                      ("SI_MAN_Z_VEL_DN", "manual_max_descent_m_s"),
                      ("MPC_MAN_Y_MAX", "manual_max_yaw_rate_deg_s"),
                      ("MAN_DEADZONE", "manual_deadzone"),
                      ("MPC_MAN_TILT_MAX", "manual_max_tilt_deg"),
                      ("FW_MAN_R_MAX", "fw_manual_roll_max_deg"),
                      ("GF_ACTION", "fence_action"),
                      ("GF_MAX_HOR_DIST", "fence_max_hor_dist_m"),
                      ("GF_MAX_VER_DIST", "fence_max_ver_dist_m"),
                      ("BAT_LOW_THR", "bat_low_thr"),
                      ("BAT_CRIT_THR", "bat_crit_thr"),
                      ("BAT_EMERGEN_THR", "bat_emergency_thr"),
                      ("COM_LOW_BAT_ACT", "low_bat_action")):
        store.add_field(name, commander, "p", fld)


def view_from_state(commander: Commander, time_s: float, pos_ned_m: F64, vel_ned_m_s: F64,
                    q_wxyz: F64, omega_frd_rad_s: F64, airspeed_m_s: float,
                    **extra: Any) -> VehicleView:
    """A :class:`VehicleView` from a state in the commander's NED frame: geodetic position
    from the commander's origin, ZYX Euler angles from ``q_wxyz`` (FRD -> NED). ``extra``:
    other VehicleView fields (battery, servos, GPS quality)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    lat, lon, alt = commander.origin.from_ned(pos_ned_m)
    return VehicleView(time_s=time_s, lat_deg=lat, lon_deg=lon, alt_msl_m=alt,
                       pos_ned_m=np.array(pos_ned_m, dtype=float),
                       vel_ned_m_s=np.array(vel_ned_m_s, dtype=float),
                       q_wxyz=np.array(q_wxyz, dtype=float),
                       euler_rad=np.array([roll, pitch, yaw]),
                       omega_frd_rad_s=np.array(omega_frd_rad_s, dtype=float),
                       airspeed_m_s=airspeed_m_s, **extra)
