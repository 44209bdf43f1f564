"""What the plant hands to the outside world: sensor samples, ground truth and actuator inputs.

These plain containers are the contract between ``sim/`` (which fills them), ``link/`` (which
turns them into HIL_SENSOR / HIL_GPS / HIL_STATE_QUATERNION bytes and HIL_ACTUATOR_CONTROLS back
into :class:`ActuatorInputs`) and ``control/`` (the stand-in autopilot's estimator reads them).
Arrays are float64 of shape (3,) unless stated; units and frames are in the names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(slots=True)
class ImuSample:
    time_us: int
    accel_frd_m_s2: F64  # specific force
    gyro_frd_rad_s: F64


@dataclass(slots=True)
class MagSample:
    time_us: int
    mag_frd_gauss: F64


@dataclass(slots=True)
class BaroSample:
    time_us: int
    pressure_hpa: float
    temperature_c: float
    pressure_alt_m: float  # ISA altitude of the measured pressure (HIL_SENSOR.pressure_alt)


@dataclass(slots=True)
class AirspeedSample:
    time_us: int
    diff_pressure_hpa: float


@dataclass(slots=True)
class GpsSample:
    time_us: int  # time the fix is valid at (before the delay), microseconds of sim time
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vel_ned_m_s: F64
    eph_m: float
    epv_m: float
    fix_type: int
    satellites_visible: int


@dataclass(slots=True)
class SensorFrame:
    """Everything sampled at one physics tick; a sensor that did not sample this tick is None."""

    time_us: int
    imu: ImuSample | None = None
    mag: MagSample | None = None
    baro: BaroSample | None = None
    airspeed: AirspeedSample | None = None
    gps: GpsSample | None = None


@dataclass(slots=True)
class GroundTruth:
    """The true state, for HIL_STATE_QUATERNION, logs and the 'ideal' estimator."""

    time_us: int
    pos_ned_m: F64
    vel_ned_m_s: F64
    q_wxyz: F64  # shape (4,), body FRD -> NED
    omega_frd_rad_s: F64
    accel_frd_m_s2: F64  # specific force, noiseless
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    air_vel_frd_m_s: F64  # velocity relative to the air, body FRD (what a pitot tube sees)
    airspeed_m_s: float  # true airspeed
    indicated_airspeed_m_s: float
    alpha_rad: float
    beta_rad: float
    on_ground: bool


class ActuatorInputError(ValueError):
    """A plant actuator input is not finite or lies outside its physical range.

    The plant refuses such input instead of clamping it; what to do (clamp, hold the last valid
    command, count) is the link layer's policy. ``index`` names the input (see the constants
    below), ``value`` is what was given.
    """

    def __init__(self, index: int, value: float, allowed: str):
        super().__init__(f"actuator input {ACTUATOR_NAMES[index]} = {value!r}: expected {allowed}")
        self.index = index
        self.value = value


#: Index of each plant actuator input in :class:`ActuatorInputs.values`.
LIFT_1, LIFT_2, LIFT_3, LIFT_4, PUSHER, AILERON, RUDDERVATOR_RIGHT, RUDDERVATOR_LEFT = range(8)
N_ACTUATORS = 8
ACTUATOR_NAMES = (
    "lift_1", "lift_2", "lift_3", "lift_4", "pusher", "aileron", "ruddervator_right",
    "ruddervator_left",
)


@dataclass(slots=True)
class ActuatorInputs:
    """Physical plant inputs, shape (8,): throttles 1-4 (lift, PX4 quad-X order) and 5 (pusher)
    in [0, 1], then aileron, right and left ruddervator deflections in radians (positive
    trailing edge down, Beard & McLain)."""

    values: F64

    @classmethod
    def zeros(cls) -> ActuatorInputs:
        return cls(np.zeros(N_ACTUATORS))
