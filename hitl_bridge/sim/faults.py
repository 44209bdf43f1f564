"""Faults of the plant: rotors, control surfaces, sensors and the battery, on a time schedule.

A fault is a :class:`FaultSpec` (a scenario's ``faults:`` entry, or one injected at run time by
MAV_CMD_INJECT_FAILURE): a target, a type, a start time, an optional end time and the type's
parameters. The plant's :class:`FaultInjector` activates and ends them on the plant's clock and
logs each transition with its time (:attr:`FaultInjector.events`).

The models (what each fault does to the plant, and nothing else):

* **rotor lost** (``lift_1`` .. ``lift_4``, ``pusher``): the motor is dead: its throttle is
  forced to 0 (the rotor spins down with its motor lag) and its thrust and torque coefficients
  are 0, so it gives no thrust at any speed (not even the idle speed ``k_b``).
* **rotor degraded** (``thrust_factor`` f in [0, 1]): a damaged propeller: c_T, c_M and the
  inflow terms of that rotor are multiplied by f, so its thrust is f times the nominal thrust at
  the same speed, its reaction torque and its shaft power likewise.
* **surface stuck** (``aileron``, ``ruddervator_right``, ``ruddervator_left``): the servo jams;
  the surface stays at ``deflection_deg`` (clipped to the servo limit) or, without it, where it
  is when the fault starts, whatever is commanded.
* **surface floating** (a disconnected linkage, zero hinge moment): the free surface weathercocks
  into the local flow. The aerodynamic model has no hinge moments and no local-flow angle at the
  tail, so the model is the surface at zero deflection relative to the flow: deflection 0 at
  once and held, i.e. the surface gives no control moment (no authority), whatever is commanded.
* **sensor freeze** (``accelerometer``, ``gyroscope``, ``magnetometer``, ``barometer``,
  ``airspeed``, ``gps``): the sensor keeps sending, at its rate, the reading it had when the
  fault started (PX4's FAILURE_TYPE_STUCK).
* **sensor drift**: a bias ramp added to the reading, in the sensor's own units per second:
  ``drift_m_s2_per_s`` (accelerometer, (3,) FRD), ``drift_rad_s_per_s`` (gyroscope, (3,) FRD),
  ``drift_gauss_per_s`` (magnetometer, (3,) FRD), ``drift_hpa_per_s`` (barometer: absolute
  pressure, the pressure altitude follows; airspeed: differential pressure),
  ``drift_ned_m_per_s`` (GPS position, (3,) NED; the reported velocity is left as it is, as a
  multipath wander would). The bias is rate x (sample time - start time).
* **sensor noise** (``noise_factor`` k >= 0): the white-noise standard deviation of the sensor
  is k times its configured value (the same random draws, scaled: the stream of random numbers
  is unchanged). Bias random walks are unchanged.
* **sensor dropout**: no new samples: the frame carries None for that sensor, so the HIL link
  clears its ``fields_updated`` bits (HIL_SENSOR) or sends no HIL_GPS. The accelerometer and
  the gyroscope share one IMU sample: the dropout of either drops both (bits 0-5).
* **sensor slow** (``rate_divisor`` n, default 5; PX4's FAILURE_TYPE_SLOW): the sensor reports
  at 1/n of its rate: one sample in n is sent, the others are dropped as in a dropout (the
  first sample after the start is sent).
* **sensor intermittent** (``period_s`` T, default 1 s, ``duty`` d, default 0.5; PX4's
  FAILURE_TYPE_INTERMITTENT): the sensor drops out for the first d T of every period T counted
  from the fault's start, and works in between.
* **GPS no fix** (``no_fix``): HIL_GPS is still sent, with fix_type 0 and 0 satellites (PX4 and
  the stand-in reject a fix below 3D). "GPS loss" is either this or a GPS dropout.
* **battery cell failure** (``cells_lost`` n): n of the pack's series cells fail shorted: the
  open-circuit voltage and the internal resistance of the pack are those of the remaining
  cells, so the terminal voltage at a given current drops by n / cells (exactly, at rest); the
  charge (mAh) of a series string is unchanged, its energy drops by the same share.

Nothing here runs when no fault was ever scheduled: the plant holds ``faults = None`` and its
step is the same computation, bit for bit.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.core.atmosphere import pressure_altitude_m
from hitl_bridge.core.config import Invalid, num
from hitl_bridge.core.geodesy import geodetic_to_ned, ned_to_geodetic
from hitl_bridge.core.measurements import SensorFrame
from hitl_bridge.model.layout import (
    N_ROTORS,
    P_ROTOR,
    P_SURF_MAX,
    R_CM,
    R_CT,
    R_KV1,
    R_KV2,
    R_STRIDE,
    X_SURF,
)

if TYPE_CHECKING:
    from hitl_bridge.sim.plant import Plant

F64 = NDArray[np.float64]
Vec3 = tuple[float, float, float]
log = logging.getLogger(__name__)


class FaultTarget(enum.Enum):
    LIFT_1 = "lift_1"
    LIFT_2 = "lift_2"
    LIFT_3 = "lift_3"
    LIFT_4 = "lift_4"
    PUSHER = "pusher"
    AILERON = "aileron"
    RUDDERVATOR_RIGHT = "ruddervator_right"
    RUDDERVATOR_LEFT = "ruddervator_left"
    ACCELEROMETER = "accelerometer"
    GYROSCOPE = "gyroscope"
    MAGNETOMETER = "magnetometer"
    BAROMETER = "barometer"
    AIRSPEED = "airspeed"
    GPS = "gps"
    BATTERY = "battery"


class FaultType(enum.Enum):
    LOST = "lost"
    DEGRADED = "degraded"
    STUCK = "stuck"
    FLOATING = "floating"
    FREEZE = "freeze"
    DRIFT = "drift"
    NOISE = "noise"
    DROPOUT = "dropout"
    NO_FIX = "no_fix"
    CELL_FAILURE = "cell_failure"
    SLOW = "slow"
    INTERMITTENT = "intermittent"


ROTORS = (FaultTarget.LIFT_1, FaultTarget.LIFT_2, FaultTarget.LIFT_3, FaultTarget.LIFT_4,
          FaultTarget.PUSHER)
SURFACES = (FaultTarget.AILERON, FaultTarget.RUDDERVATOR_RIGHT, FaultTarget.RUDDERVATOR_LEFT)
SENSORS = (FaultTarget.ACCELEROMETER, FaultTarget.GYROSCOPE, FaultTarget.MAGNETOMETER,
           FaultTarget.BAROMETER, FaultTarget.AIRSPEED, FaultTarget.GPS)
_SENSOR_TYPES = (FaultType.FREEZE, FaultType.DRIFT, FaultType.NOISE, FaultType.DROPOUT,
                 FaultType.SLOW, FaultType.INTERMITTENT)
#: the fault types of each target
ALLOWED: dict[FaultTarget, tuple[FaultType, ...]] = {
    **{t: (FaultType.LOST, FaultType.DEGRADED) for t in ROTORS},
    **{t: (FaultType.STUCK, FaultType.FLOATING) for t in SURFACES},
    **{t: _SENSOR_TYPES for t in SENSORS},
    FaultTarget.GPS: _SENSOR_TYPES + (FaultType.NO_FIX,),
    FaultTarget.BATTERY: (FaultType.CELL_FAILURE,),
}
#: the drift key of each sensor (its units per second)
DRIFT_KEY = {
    FaultTarget.ACCELEROMETER: "drift_m_s2_per_s",
    FaultTarget.GYROSCOPE: "drift_rad_s_per_s",
    FaultTarget.MAGNETOMETER: "drift_gauss_per_s",
    FaultTarget.BAROMETER: "drift_hpa_per_s",
    FaultTarget.AIRSPEED: "drift_hpa_per_s",
    FaultTarget.GPS: "drift_ned_m_per_s",
}
_VECTOR_DRIFT = ("drift_m_s2_per_s", "drift_rad_s_per_s", "drift_gauss_per_s",
                 "drift_ned_m_per_s")
#: the parameter keys each fault type needs (required) and may have (optional)
_REQUIRED = {FaultType.DEGRADED: ("thrust_factor",), FaultType.NOISE: ("noise_factor",)}
_OPTIONAL = {FaultType.STUCK: ("deflection_deg",), FaultType.CELL_FAILURE: ("cells_lost",),
             FaultType.SLOW: ("rate_divisor",), FaultType.INTERMITTENT: ("period_s", "duty")}
_PARAM_KEYS = ("thrust_factor", "deflection_deg", "noise_factor", "cells_lost",
               "rate_divisor", "period_s", "duty",
               "drift_m_s2_per_s", "drift_rad_s_per_s", "drift_gauss_per_s", "drift_hpa_per_s",
               "drift_ned_m_per_s")


@dataclass(frozen=True, kw_only=True)
class FaultSpec:
    """One fault: ``target`` and ``type`` (see the module doc for the models), active from
    ``start_s`` (sim time) to ``end_s`` (None: to the end of the run), and the parameters its
    type needs; a parameter its type does not use is an error."""

    target: FaultTarget
    type: FaultType
    start_s: float = num(0.0, ge=0)
    end_s: float | None = num(None, gt=0)
    thrust_factor: float | None = num(None, ge=0, le=1)
    deflection_deg: float | None = num(None, ge=-90, le=90)
    noise_factor: float | None = num(None, ge=0, le=1000)
    cells_lost: int | None = num(None, ge=1, le=23)
    rate_divisor: int | None = num(None, ge=2, le=1000)
    period_s: float | None = num(None, gt=0, le=3600)
    duty: float | None = num(None, gt=0, lt=1)
    drift_m_s2_per_s: Vec3 | None = None
    drift_rad_s_per_s: Vec3 | None = None
    drift_gauss_per_s: Vec3 | None = None
    drift_hpa_per_s: float | None = None
    drift_ned_m_per_s: Vec3 | None = None

    def validate(self) -> None:
        allowed = ALLOWED[self.target]
        if self.type not in allowed:
            raise Invalid("type", f"one of {', '.join(t.value for t in allowed)} for a "
                          f"{self.target.value} fault", self.type.value)
        if self.end_s is not None and self.end_s <= self.start_s:
            raise Invalid("end_s", f"a time after start_s ({self.start_s:g} s)", self.end_s)
        required = list(_REQUIRED.get(self.type, ()))
        if self.type == FaultType.DRIFT:
            required.append(DRIFT_KEY[self.target])
        usable = set(required) | set(_OPTIONAL.get(self.type, ()))
        for key in _PARAM_KEYS:
            given = getattr(self, key) is not None
            if key in required and not given:
                raise Invalid(key, f"this key for a {self.type.value} fault on "
                              f"{self.target.value}")
            if given and key not in usable:
                raise Invalid(key, f"no {key} for a {self.type.value} fault on "
                              f"{self.target.value}" + (f" (use {', '.join(sorted(usable))})"
                                                        if usable else ""), "a value")
        for key in _VECTOR_DRIFT:
            v = getattr(self, key)
            if v is not None and not all(abs(x) <= 1e6 for x in v):
                raise Invalid(key, "rates of magnitude <= 1e6", v)
        if self.drift_hpa_per_s is not None and abs(self.drift_hpa_per_s) > 1e4:
            raise Invalid("drift_hpa_per_s", "a rate of magnitude <= 1e4", self.drift_hpa_per_s)

    def describe(self) -> str:
        params = {k: getattr(self, k) for k in _PARAM_KEYS if getattr(self, k) is not None}
        text = f"{self.target.value} {self.type.value}"
        if params:
            text += " (" + ", ".join(f"{k} {v}" for k, v in params.items()) + ")"
        return text

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"target": self.target.value, "type": self.type.value,
                               "start_s": self.start_s, "end_s": self.end_s}
        for k in _PARAM_KEYS:
            v = getattr(self, k)
            if v is not None:
                out[k] = list(v) if isinstance(v, tuple) else v
        return out


def _us(t_s: float | None) -> int | None:
    return None if t_s is None else round(t_s * 1e6)


@dataclass
class _Fault:
    """A scheduled fault; times in integer microseconds of sim time (the plant's clock)."""

    spec: FaultSpec
    start_us: int
    end_us: int | None
    active: bool = False
    #: the frozen reading (sensor freeze), the jam position (surface stuck)
    held: Any = None
    #: sim times the fault started / ended (None: not yet)
    started_s: float | None = None
    ended_s: float | None = None
    source: str = "scenario"


@dataclass
class _Effects:
    """What the active faults do, recomputed when one starts or ends."""

    rotor_factor: list[float] = field(default_factory=lambda: [1.0] * N_ROTORS)
    rotor_off: list[bool] = field(default_factory=lambda: [False] * N_ROTORS)
    surface: list[float | None] = field(default_factory=lambda: [None] * 3)
    sensor: list[_Fault] = field(default_factory=list)
    cells_lost: int = 0


class FaultInjector:
    """The plant's faults. ``schedule`` a :class:`FaultSpec`; :meth:`inject` / :meth:`clear`
    at run time; the plant calls :meth:`update` (its clock), :meth:`actuators` before each
    physics step and :meth:`sensors` on each frame. :attr:`events` logs every start and end:
    ``{"t_s", "event": "start" | "end", "fault": description, ...}``."""

    def __init__(self, plant: Plant):
        self.plant = plant
        self.faults: list[_Fault] = []
        self.events: list[dict[str, Any]] = []
        self._nominal = plant.p.copy()
        self._nominal_c_m = plant._c_m.copy()
        self._fx = _Effects()
        self._t_us = -1

    # ------------------------------------------------------------------ schedule
    def schedule(self, spec: FaultSpec, source: str = "scenario") -> None:
        """Add a fault at its own times (a scenario entry)."""
        start = _us(spec.start_s)
        assert start is not None
        self.faults.append(_Fault(spec, start, _us(spec.end_s), source=source))

    def inject(self, spec: FaultSpec, source: str = "runtime") -> None:
        """Start ``spec`` now (its start_s and end_s are taken relative to now)."""
        now = self.plant.time_us
        start = now + round(spec.start_s * 1e6)
        end = None if spec.end_s is None else start + round((spec.end_s - spec.start_s) * 1e6)
        self.faults.append(_Fault(spec, start, end, source=source))
        self.update(now, force=True)

    def clear(self, targets: tuple[FaultTarget, ...] | None = None) -> int:
        """End now every active or pending fault on ``targets`` (None: all); returns how many."""
        now = self.plant.time_us
        n = 0
        for f in self.faults:
            if (targets is None or f.spec.target in targets) and f.ended_s is None \
                    and (f.end_us is None or f.end_us > now):
                f.end_us = max(now, f.start_us)
                n += 1
        self.update(now, force=True)
        return n

    def reset(self) -> None:
        """A new epoch (the plant's reset): every fault ends, the log stays, the schedule is
        replayed from time 0."""
        for f in self.faults:
            if f.active:
                self._log(self.plant.time_us, "end", f, why="plant reset")
            f.active = False
            f.held = None
            f.started_s = f.ended_s = None
        self._t_us = -1
        self._apply()

    @property
    def active(self) -> list[FaultSpec]:
        return [f.spec for f in self.faults if f.active]

    # ------------------------------------------------------------------ clock
    def update(self, t_us: int, force: bool = False) -> None:
        """Start and end faults at sim time ``t_us`` (integer microseconds)."""
        if t_us == self._t_us and not force:
            return
        self._t_us = t_us
        changed = force
        for f in self.faults:
            want = f.start_us <= t_us and (f.end_us is None or t_us < f.end_us)
            if want and not f.active and f.ended_s is None:
                f.active = True
                f.started_s = t_us / 1e6
                f.held = self._hold_value(f)
                self._log(t_us, "start", f)
                changed = True
            elif f.active and not want:
                f.active = False
                f.ended_s = t_us / 1e6
                self._log(t_us, "end", f)
                changed = True
        if changed:
            self._apply()

    def _log(self, t_us: int, event: str, f: _Fault, why: str | None = None) -> None:
        t_s = t_us / 1e6
        entry: dict[str, Any] = {"t_s": t_s, "event": event, "fault": f.spec.describe(),
                                 "source": f.source}
        if why:
            entry["why"] = why
        self.events.append(entry)
        log.info("fault %s at %.3f s: %s (%s)", event, t_s, f.spec.describe(), f.source)

    def _hold_value(self, f: _Fault) -> Any:
        spec = f.spec
        if spec.type == FaultType.STUCK:
            k = SURFACES.index(spec.target)
            lim = float(self._nominal[P_SURF_MAX + k])
            if spec.deflection_deg is None:
                return float(self.plant.x[X_SURF + k])
            return min(max(math.radians(spec.deflection_deg), -lim), lim)
        if spec.type == FaultType.FLOATING:
            return 0.0
        return None  # a frozen sensor captures its first reading in sensors()

    def _apply(self) -> None:
        fx = _Effects()
        for f in self.faults:
            if not f.active:
                continue
            spec = f.spec
            if spec.target in ROTORS:
                i = ROTORS.index(spec.target)
                if spec.type == FaultType.LOST:
                    fx.rotor_off[i] = True
                    fx.rotor_factor[i] = 0.0
                else:
                    assert spec.thrust_factor is not None
                    fx.rotor_factor[i] *= spec.thrust_factor
            elif spec.target in SURFACES:
                fx.surface[SURFACES.index(spec.target)] = float(f.held)
            elif spec.target == FaultTarget.BATTERY:
                fx.cells_lost += spec.cells_lost or 1
            else:
                fx.sensor.append(f)
        plant = self.plant
        p = plant.p
        for i in range(N_ROTORS):
            base = P_ROTOR + i * R_STRIDE
            k = fx.rotor_factor[i]
            for r in (R_CT, R_CM, R_KV1, R_KV2):
                # k = 1 restores the nominal value itself (bit for bit), not value * 1 / 1
                p[base + r] = self._nominal[base + r] if k == 1.0 \
                    else self._nominal[base + r] * k
            plant._c_m[i] = self._nominal_c_m[i] if k == 1.0 else self._nominal_c_m[i] * k
        plant.battery.set_cells_lost(fx.cells_lost)
        suite = plant.sensor_suite
        set_noise = getattr(suite, "set_noise_factor", None)
        if set_noise is not None:
            factors = {t: 1.0 for t in SENSORS}
            for f in fx.sensor:
                if f.spec.type == FaultType.NOISE:
                    assert f.spec.noise_factor is not None
                    factors[f.spec.target] *= f.spec.noise_factor
            for t, k in factors.items():
                set_noise(t.value, k)
        self._fx = fx

    # ------------------------------------------------------------------ plant hooks
    def actuators(self, u: F64, x: F64) -> F64:
        """The inputs the faulty actuators take instead of ``u`` (8,), a copy; moves a jammed
        or floating surface's state ``x[18:21]`` to where the fault holds it."""
        fx = self._fx
        if not (any(fx.rotor_off) or any(s is not None for s in fx.surface)):
            return u
        v = u.copy()
        for i in range(N_ROTORS):
            if fx.rotor_off[i]:
                v[i] = 0.0
        for k in range(3):
            s = fx.surface[k]
            if s is not None:
                x[X_SURF + k] = s
                v[N_ROTORS + k] = s
        return v

    def sensors(self, frame: SensorFrame) -> None:
        """Apply the active sensor faults to ``frame`` in place."""
        for f in self._fx.sensor:
            kind = f.spec.type
            if kind == FaultType.SLOW or kind == FaultType.INTERMITTENT:
                self._rate_fault(f, frame)
            else:
                _SENSOR_HOOKS[f.spec.target](self, f, frame)

    def _rate_fault(self, f: _Fault, frame: SensorFrame) -> None:
        """Slow (one sample in n) and intermittent (out for d T of every T) sensors: the
        dropped samples go as in a dropout (the IMU's accelerometer and gyroscope together)."""
        name = _FRAME_FIELD[f.spec.target]
        if getattr(frame, name) is None:
            return
        spec = f.spec
        if spec.type == FaultType.SLOW:
            n = spec.rate_divisor or 5
            count = 0 if f.held is None else int(f.held)
            f.held = count + 1
            if count % n != 0:
                setattr(frame, name, None)
            return
        period_us = round((spec.period_s or 1.0) * 1e6)
        out_us = round((spec.duty if spec.duty is not None else 0.5) * period_us)
        if (int(self.plant.time_us) - f.start_us) % period_us < out_us:
            setattr(frame, name, None)

    # per sensor: freeze / drift / dropout (noise acts inside the sensor suite)
    def _accel_or_gyro(self, f: _Fault, frame: SensorFrame) -> None:
        imu = frame.imu
        if imu is None:
            return
        spec = f.spec
        acc = spec.target == FaultTarget.ACCELEROMETER
        arr = imu.accel_frd_m_s2 if acc else imu.gyro_frd_rad_s
        if spec.type == FaultType.DROPOUT:
            frame.imu = None
        elif spec.type == FaultType.FREEZE:
            if f.held is None:
                f.held = arr.copy()
            arr[:] = f.held
        elif spec.type == FaultType.DRIFT:
            rate = spec.drift_m_s2_per_s if acc else spec.drift_rad_s_per_s
            assert rate is not None
            arr += np.asarray(rate) * ((imu.time_us - f.start_us) / 1e6)

    def _mag(self, f: _Fault, frame: SensorFrame) -> None:
        mag = frame.mag
        if mag is None:
            return
        spec = f.spec
        if spec.type == FaultType.DROPOUT:
            frame.mag = None
        elif spec.type == FaultType.FREEZE:
            if f.held is None:
                f.held = mag.mag_frd_gauss.copy()
            mag.mag_frd_gauss[:] = f.held
        elif spec.type == FaultType.DRIFT:
            assert spec.drift_gauss_per_s is not None
            mag.mag_frd_gauss += np.asarray(spec.drift_gauss_per_s) * (
                (mag.time_us - f.start_us) / 1e6)

    def _baro(self, f: _Fault, frame: SensorFrame) -> None:
        baro = frame.baro
        if baro is None:
            return
        spec = f.spec
        if spec.type == FaultType.DROPOUT:
            frame.baro = None
        elif spec.type == FaultType.FREEZE:
            if f.held is None:
                f.held = (baro.pressure_hpa, baro.temperature_c, baro.pressure_alt_m)
            baro.pressure_hpa, baro.temperature_c, baro.pressure_alt_m = f.held
        elif spec.type == FaultType.DRIFT:
            assert spec.drift_hpa_per_s is not None
            baro.pressure_hpa += spec.drift_hpa_per_s * ((baro.time_us - f.start_us) / 1e6)
            baro.pressure_alt_m = float(pressure_altitude_m(baro.pressure_hpa * 100.0))

    def _airspeed(self, f: _Fault, frame: SensorFrame) -> None:
        air = frame.airspeed
        if air is None:
            return
        spec = f.spec
        if spec.type == FaultType.DROPOUT:
            frame.airspeed = None
        elif spec.type == FaultType.FREEZE:
            if f.held is None:
                f.held = air.diff_pressure_hpa
            air.diff_pressure_hpa = f.held
        elif spec.type == FaultType.DRIFT:
            assert spec.drift_hpa_per_s is not None
            air.diff_pressure_hpa += spec.drift_hpa_per_s * ((air.time_us - f.start_us) / 1e6)

    def _gps(self, f: _Fault, frame: SensorFrame) -> None:
        gps = frame.gps
        if gps is None:
            return
        spec = f.spec
        if spec.type == FaultType.DROPOUT:
            frame.gps = None
        elif spec.type == FaultType.NO_FIX:
            gps.fix_type = 0
            gps.satellites_visible = 0
        elif spec.type == FaultType.FREEZE:
            if f.held is None:
                f.held = (gps.lat_deg, gps.lon_deg, gps.alt_msl_m, gps.vel_ned_m_s.copy())
            gps.lat_deg, gps.lon_deg, gps.alt_msl_m = f.held[0:3]
            gps.vel_ned_m_s = f.held[3].copy()
        elif spec.type == FaultType.DRIFT:
            assert spec.drift_ned_m_per_s is not None
            home = self.plant.sim.home
            n, e, d = geodetic_to_ned(gps.lat_deg, gps.lon_deg, gps.alt_msl_m, home.lat_deg,
                                      home.lon_deg, home.alt_msl_m)
            dt = (gps.time_us - f.start_us) / 1e6
            r = spec.drift_ned_m_per_s
            gps.lat_deg, gps.lon_deg, gps.alt_msl_m = ned_to_geodetic(
                n + r[0] * dt, e + r[1] * dt, d + r[2] * dt, home.lat_deg, home.lon_deg,
                home.alt_msl_m)


#: the SensorFrame field each sensor's samples are in
_FRAME_FIELD = {
    FaultTarget.ACCELEROMETER: "imu", FaultTarget.GYROSCOPE: "imu",
    FaultTarget.MAGNETOMETER: "mag", FaultTarget.BAROMETER: "baro",
    FaultTarget.AIRSPEED: "airspeed", FaultTarget.GPS: "gps",
}
_SENSOR_HOOKS = {
    FaultTarget.ACCELEROMETER: FaultInjector._accel_or_gyro,
    FaultTarget.GYROSCOPE: FaultInjector._accel_or_gyro,
    FaultTarget.MAGNETOMETER: FaultInjector._mag,
    FaultTarget.BAROMETER: FaultInjector._baro,
    FaultTarget.AIRSPEED: FaultInjector._airspeed,
    FaultTarget.GPS: FaultInjector._gps,
}
