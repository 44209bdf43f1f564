"""Telemetry streams: HEARTBEAT, the per-link streamed messages and the event messages.

Each link streams the messages of its mode (:data:`~.links.LINK_RATES_HZ`) at per-link rates
(SET_MESSAGE_INTERVAL on a link changes that link only, like PX4), scheduled on the WALL clock
so a ground station is served the same whether the simulation runs in real time or faster.
HEARTBEAT goes at 1 Hz, and at once when the armed state or the mode changes. Telemetry fields
saturate, so a state driven far off by its inputs is still reported.
"""

from __future__ import annotations

import hashlib
import logging
import math
import struct
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.autopilot.commander.commander import FlightMode, LandedState
from hitl_bridge.mavlink.mav import MAV_TYPE_VTOL_FIXEDROTOR, MAVLinkMessage
from hitl_bridge.standin.gcs.links import Link, LinkDispatch
from hitl_bridge.standin.gcs.vehicle import F64

log = logging.getLogger(__name__)

#: PX4 v1.15.0, FIRMWARE_VERSION_TYPE_OFFICIAL (major << 24 | minor << 16 | patch << 8 | type)
PX4_FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
INT32_MAX = 2**31 - 1

CAPABILITIES = (mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)

# MAV_SYS_STATUS_SENSOR bits the stand-in reports present/enabled/healthy
_SENSORS = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink2.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
            | mavlink2.MAV_SYS_STATUS_SENSOR_GPS | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | mavlink2.MAV_SYS_STATUS_AHRS | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
            | mavlink2.MAV_SYS_STATUS_PREARM_CHECK)



class TelemetryStreams(LinkDispatch):
    """The messages the vehicle sends unasked: streams at each link's rates, events."""

    #: the message builders by message id (streams, and what REQUEST_MESSAGE may ask for)
    _builders: dict[int, Callable[[], MAVLinkMessage | None]]
    _last_state: tuple[bool, FlightMode]
    _last_mission_current: tuple[int, int] | None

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

    def _send_due(self, link: Link, now: float) -> None:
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
            _sat(v.battery_consumed_mah, -1, INT32_MAX, -1), -1,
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
    return _sat(x, -(2**31), INT32_MAX, 0)

