"""MAV_CMD_INJECT_FAILURE (420) for the stand-in: PX4's failure injection, acting on the plant.

PX4 accepts the command only with ``SYS_FAILURE_EN`` = 1 and answers MAV_RESULT_DENIED
otherwise; the module that handles a unit answers ACCEPTED or, for a type it does not simulate,
UNSUPPORTED (PX4's SimulatorMavlink::check_failure_injections, FailureInjector). param1 is the
FAILURE_UNIT, param2 the FAILURE_TYPE, param3 the instance (0: all, 1..: that one), each
rounded as PX4 does (``int(x + 0.5)``). In a PX4 SITL run PX4 handles the command itself (it
blocks or freezes the simulator's data on its side); in the loopback and ground-station runs the
stand-in holds the plant, so the command becomes a plant fault (:mod:`hitl_bridge.sim.faults`):

==================  =========================================================================
unit                types -> plant fault
==================  =========================================================================
SENSOR_GYRO (0),    OK: clear; OFF: dropout; STUCK: freeze; GARBAGE: noise x100;
ACCEL (1), MAG (2), WRONG: drift (gyro 0.01 rad/s/s, accel 0.1 m/s^2/s, mag 0.01 G/s on x;
BARO (3),           baro +0.5 hPa/s; airspeed -0.2 hPa/s: a blocked pitot reads ever less;
AIRSPEED (8),       GPS 1 m/s north); SLOW: one sample in 5; INTERMITTENT: out for 0.5 s of
GPS (4)             every 1 s; DELAYED: refused (UNSUPPORTED, below)
SYSTEM_MOTOR (101)  instance 1-4 lift rotors, 5 pusher, 0 all five: OK clear, OFF lost,
                    WRONG degraded to half thrust
SYSTEM_SERVO (102)  instance 1 aileron, 2 right, 3 left ruddervator, 0 all: OK clear,
                    OFF floating (no torque), STUCK stuck where it is
SYSTEM_BATTERY      OK clear; OFF or WRONG: one cell fails (shorted)
(100)
==================  =========================================================================

Everything else is MAV_RESULT_UNSUPPORTED, as PX4 answers a type its simulator does not
model, with a STATUSTEXT saying why (the text :meth:`FailureInjection.command` returns):

* DELAYED on a sensor: a HIL sample goes out in the frame it is taken in, and a delay line
  would hold the whole frame (every sensor) back; a delay is a link fault instead (``link:``
  ``delay_ms`` in a faults file, on the real-time links);
* SLOW, DELAYED, INTERMITTENT on a motor, a servo or the battery: no model of a slow or
  intermittent actuator or pack (a motor's speed lag is its time constant, a vehicle
  parameter); STUCK and GARBAGE on a motor, GARBAGE and WRONG on a servo, STUCK, GARBAGE,
  SLOW, DELAYED, INTERMITTENT on the battery likewise;
* an instance above 1 on a sensor (the plant has one of each), above 5 on a motor, above 3 on
  a servo; any other unit (optical flow, VIO, distance sensor, avoidance, RC and MAVLink
  signal: the plant has none of them, or they are not the simulator's).
"""

from __future__ import annotations

import enum
import logging
import math
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.mavlink.param_store import ParamStore, ParamType
from hitl_bridge.sim.faults import FaultInjector, FaultSpec, FaultTarget, FaultType

log = logging.getLogger(__name__)


class FailureUnit(enum.IntEnum):
    """FAILURE_UNIT (mavlink common.xml)."""

    SENSOR_GYRO = 0
    SENSOR_ACCEL = 1
    SENSOR_MAG = 2
    SENSOR_BARO = 3
    SENSOR_GPS = 4
    SENSOR_OPTICAL_FLOW = 5
    SENSOR_VIO = 6
    SENSOR_DISTANCE_SENSOR = 7
    SENSOR_AIRSPEED = 8
    SYSTEM_BATTERY = 100
    SYSTEM_MOTOR = 101
    SYSTEM_SERVO = 102
    SYSTEM_AVOIDANCE = 103
    SYSTEM_RC_SIGNAL = 104
    SYSTEM_MAVLINK_SIGNAL = 105


class FailureType(enum.IntEnum):
    """FAILURE_TYPE (mavlink common.xml)."""

    OK = 0
    OFF = 1
    STUCK = 2
    GARBAGE = 3
    WRONG = 4
    SLOW = 5
    DELAYED = 6
    INTERMITTENT = 7


MAV_CMD_INJECT_FAILURE = 420
_SENSOR = {
    FailureUnit.SENSOR_GYRO: FaultTarget.GYROSCOPE,
    FailureUnit.SENSOR_ACCEL: FaultTarget.ACCELEROMETER,
    FailureUnit.SENSOR_MAG: FaultTarget.MAGNETOMETER,
    FailureUnit.SENSOR_BARO: FaultTarget.BAROMETER,
    FailureUnit.SENSOR_GPS: FaultTarget.GPS,
    FailureUnit.SENSOR_AIRSPEED: FaultTarget.AIRSPEED,
}
_WRONG_DRIFT: dict[FaultTarget, dict[str, Any]] = {
    FaultTarget.GYROSCOPE: {"drift_rad_s_per_s": (0.01, 0.0, 0.0)},
    FaultTarget.ACCELEROMETER: {"drift_m_s2_per_s": (0.1, 0.0, 0.0)},
    FaultTarget.MAGNETOMETER: {"drift_gauss_per_s": (0.01, 0.0, 0.0)},
    FaultTarget.BAROMETER: {"drift_hpa_per_s": 0.5},
    FaultTarget.AIRSPEED: {"drift_hpa_per_s": -0.2},
    FaultTarget.GPS: {"drift_ned_m_per_s": (1.0, 0.0, 0.0)},
}
_MOTORS = (FaultTarget.LIFT_1, FaultTarget.LIFT_2, FaultTarget.LIFT_3, FaultTarget.LIFT_4,
           FaultTarget.PUSHER)
_SERVOS = (FaultTarget.AILERON, FaultTarget.RUDDERVATOR_RIGHT, FaultTarget.RUDDERVATOR_LEFT)


def _instances(instance: int, targets: tuple[FaultTarget, ...]) -> tuple[FaultTarget, ...]:
    if instance == 0:
        return targets
    if 1 <= instance <= len(targets):
        return (targets[instance - 1],)
    return ()


class FaultablePlant(Protocol):
    """What failure injection needs of the plant (:class:`hitl_bridge.sim.plant.Plant`)."""

    @property
    def time_us(self) -> int:
        """The plant's simulation time, µs."""
        ...

    def fault_injector(self) -> FaultInjector:
        """The plant's fault injector (created on first use)."""
        ...


class FailureInjection:
    """The stand-in's handler of MAV_CMD_INJECT_FAILURE onto ``plant`` (None: the plant is in
    another process, every unit is UNSUPPORTED). ``enabled`` is SYS_FAILURE_EN (0 by default,
    as in PX4). :attr:`log` keeps each accepted command with its sim time."""

    def __init__(self, plant: FaultablePlant | None = None, enabled: int = 0):
        self.plant = plant
        self.enabled = enabled
        self.log: list[dict[str, Any]] = []

    def register(self, params: ParamStore) -> None:
        """Add SYS_FAILURE_EN (INT32, 0 or 1) to ``params``."""
        def put(v: float) -> None:
            self.enabled = int(v)

        params.add("SYS_FAILURE_EN", lambda: float(self.enabled), put, ptype=ParamType.INT32,
                   min_value=0, max_value=1,
                   description="accept MAV_CMD_INJECT_FAILURE (PX4: disabled by default)")

    def command(self, param1: float, param2: float, param3: float) -> tuple[int, str]:
        """(MAV_RESULT, a text for the ground station, '' if none)."""
        if self.enabled != 1:
            return mavlink2.MAV_RESULT_DENIED, "Failure injection disabled (SYS_FAILURE_EN)"
        if not all(math.isfinite(v) and -1.0 <= v <= 65535.0 for v in (param1, param2, param3)):
            return mavlink2.MAV_RESULT_DENIED, "Failure injection: bad parameters"
        unit, ftype, instance = (int(v + 0.5) for v in (param1, param2, param3))
        if self.plant is None:
            return mavlink2.MAV_RESULT_UNSUPPORTED, ""
        specs, targets = self._specs(unit, ftype, instance)
        if specs is None:
            return mavlink2.MAV_RESULT_UNSUPPORTED, self.refusal(unit, ftype, instance)
        inj = self.plant.fault_injector()
        t_s = self.plant.time_us * 1e-6
        inj.clear(targets)
        for spec in specs:
            inj.inject(spec, source=f"MAV_CMD_INJECT_FAILURE {unit} {ftype} {instance}")
        self.log.append({"t_s": t_s, "unit": unit, "type": ftype, "instance": instance,
                         "faults": [s.describe() for s in specs] or "cleared"})
        log.warning("MAV_CMD_INJECT_FAILURE unit %d type %d instance %d at %.3f s", unit, ftype,
                    instance, t_s)
        return mavlink2.MAV_RESULT_ACCEPTED, ""

    @staticmethod
    def refusal(unit: int, ftype: int, instance: int) -> str:
        """Why a command is unsupported, for the STATUSTEXT (at most 50 characters)."""
        try:
            uname = FailureUnit(unit).name.split("_", 1)[1].lower()
        except ValueError:
            return f"Inject failure: unknown unit {unit}"
        try:
            tname = FailureType(ftype).name
        except ValueError:
            return f"Inject failure: unknown type {ftype}"
        if unit not in _SENSOR and unit not in (FailureUnit.SYSTEM_MOTOR,
                                                FailureUnit.SYSTEM_SERVO,
                                                FailureUnit.SYSTEM_BATTERY):
            return f"Inject failure: no {uname} simulated"
        count = (1 if unit in _SENSOR else len(_MOTORS) if unit == FailureUnit.SYSTEM_MOTOR
                 else len(_SERVOS) if unit == FailureUnit.SYSTEM_SERVO else 1)
        if instance > count:
            return f"Inject failure: no {uname} {instance}"
        if unit in _SENSOR and ftype == FailureType.DELAYED:
            return "Inject failure: DELAYED not simulated (link)"
        return f"Inject failure: {tname} {uname} not simulated"

    @staticmethod
    def _specs(unit: int, ftype: int, instance: int
               ) -> tuple[list[FaultSpec] | None, tuple[FaultTarget, ...]]:
        """The faults a command means and the targets it clears first; (None, ()) if
        unsupported."""
        t = FailureType
        if unit in _SENSOR:
            target = _SENSOR[FailureUnit(unit)]
            if instance > 1:
                return None, ()
            kinds: dict[int, tuple[FaultType, dict[str, Any]]] = {
                t.OFF: (FaultType.DROPOUT, {}), t.STUCK: (FaultType.FREEZE, {}),
                t.GARBAGE: (FaultType.NOISE, {"noise_factor": 100.0}),
                t.WRONG: (FaultType.DRIFT, _WRONG_DRIFT[target]),
                t.SLOW: (FaultType.SLOW, {"rate_divisor": 5}),
                t.INTERMITTENT: (FaultType.INTERMITTENT, {"period_s": 1.0, "duty": 0.5}),
            }
            if ftype == t.OK:
                return [], (target,)
            if ftype not in kinds:
                return None, ()
            kind, params = kinds[ftype]
            return [FaultSpec(target=target, type=kind, **params)], (target,)
        if unit in (FailureUnit.SYSTEM_MOTOR, FailureUnit.SYSTEM_SERVO):
            group = _MOTORS if unit == FailureUnit.SYSTEM_MOTOR else _SERVOS
            targets = _instances(instance, group)
            if not targets:
                return None, ()
            if ftype == t.OK:
                return [], targets
            motor = unit == FailureUnit.SYSTEM_MOTOR
            table: dict[int, tuple[FaultType, dict[str, Any]]] = (
                {t.OFF: (FaultType.LOST, {}),
                 t.WRONG: (FaultType.DEGRADED, {"thrust_factor": 0.5})} if motor else
                {t.OFF: (FaultType.FLOATING, {}), t.STUCK: (FaultType.STUCK, {})})
            if ftype not in table:
                return None, ()
            kind, params = table[ftype]
            return [FaultSpec(target=x, type=kind, **params) for x in targets], targets
        if unit == FailureUnit.SYSTEM_BATTERY:
            if ftype == t.OK:
                return [], (FaultTarget.BATTERY,)
            if ftype in (t.OFF, t.WRONG):
                return ([FaultSpec(target=FaultTarget.BATTERY, type=FaultType.CELL_FAILURE,
                                   cells_lost=1)], (FaultTarget.BATTERY,))
        return None, ()
