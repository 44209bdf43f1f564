"""What the ground station is shown of the vehicle: VehicleView and view_from_state."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypedDict, Unpack

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.commander.commander import Commander

F64 = NDArray[np.float64]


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


class ViewExtras(TypedDict, total=False):
    """The :class:`VehicleView` fields :func:`view_from_state` does not derive from the state
    (units and meaning as there)."""

    throttle: float
    battery_voltage_v: float
    battery_current_a: float
    battery_remaining_pct: float
    battery_consumed_mah: float
    servo_output_us: tuple[int, ...]
    gps_fix_type: int
    gps_satellites: int
    gps_hdop: float
    gps_vdop: float
    attitude_target_rad: F64
    thrust_target: float
    pos_target_ned_m: F64
    vel_target_ned_m_s: F64
    pressure_hpa: float
    diff_pressure_hpa: float
    temperature_c: float
    vibration_m_s2: F64


def view_from_state(commander: Commander, time_s: float, pos_ned_m: F64, vel_ned_m_s: F64,
                    q_wxyz: F64, omega_frd_rad_s: F64, airspeed_m_s: float,
                    **extra: Unpack[ViewExtras]) -> VehicleView:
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
