"""The stand-in's failure detection and failsafes: lift-motor loss, airspeed sensor, position loss.

:class:`FailsafeMonitor` runs every control tick between the commander and the guidance: it
watches the estimate, the latest sensor frame and the commands the autopilot sent, and when a
check fails it announces it (:attr:`FailsafeMonitor.events`, with the sim time) and replaces the
navigation command (or the airspeed the guidance flies on). Modelled on PX4 (v1.14/1.15),
simplified; a failsafe, once triggered, stays until the autopilot is reset (PX4 leaves it to the
pilot to take over).

* **Lift-motor failure** (PX4's failure detector, FD_ACT_EN, judges it from ESC telemetry, which
  HIL does not carry). Here: in MC, airborne, one lift rotor commanded at full throttle
  (>= ``motor_full_throttle``) for ``motor_detect_s`` while the mean of the other three is
  below ``motor_others_max_throttle``: the allocator asks the rotor whose thrust is missing for
  ever more. The quad-X cannot hold attitude, yaw and altitude on three rotors (roll and pitch
  balance force the diagonal partner to zero, leaving two same-spin rotors: an uncompensated
  yaw torque, and less than the weight), so above ``motor_transition_min_height_m`` the
  stand-in makes an **emergency forward transition** (pusher at transition thrust, the wing
  and tail take over), then loiters in FW at a constant bank holding altitude (a VTOL landing
  is no longer possible: the pilot decides); below that height it lands (descends).
* **Airspeed sensor** (PX4's airspeed_selector with ASPD_DO_CHECKS): in FW, the measured airspeed
  is declared invalid when no new sample came for ``airspeed_timeout_s`` (data missing), when
  the differential pressure repeats exactly ``airspeed_stuck_samples`` times (data stuck), or
  when the innovation |V_a - |v_ground|| integrated above ``airspeed_innovation_m_s`` exceeds
  ``airspeed_innovation_integral_m`` (ASPD_FS_INNOV / ASPD_FS_INTEG; the stand-in has no wind
  estimate, so the prediction is the ground speed: valid in light wind only). Then the guidance
  flies on a synthetic airspeed, the estimate's 3-D ground speed (PX4: ground speed minus the
  wind estimate).
* **Position loss** (COM_POS_FS_DELAY): no valid GPS position for ``position_fs_delay_s``: MC
  descends with a level attitude at the landing descent rate (PX4's Descend; without a
  position the vehicle drifts with the wind and with its tilt-estimate error), FW flies on at
  the bank ``position_loss_fw_roll_deg`` holding the baro altitude and the pitot airspeed
  (PX4's NAV_GPSF loiter). Its default is 0, wings level: the stand-in's attitude filter
  compensates the centripetal acceleration only with GPS velocity, so in a sustained turn
  without GPS the tilt estimate is pulled toward level and the true bank grows (a constant
  15 deg bank spiralled down 85 m in 20 s when tried).

With the ideal estimator the airspeed and position are the truth, so only the motor check can
fire. When nothing fires, the monitor returns the commander's command object unchanged.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass
from typing import TypedDict

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.commander.types import FlightMode
from hitl_bridge.autopilot.estimation.estimator import StateEstimate
from hitl_bridge.autopilot.guidance import NavCommand, VtolState
from hitl_bridge.core.config import num
from hitl_bridge.core.measurements import ActuatorInputs, SensorFrame

F64 = NDArray[np.float64]
log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class FailsafeParams:
    # --- lift-motor failure
    motor_checks: bool = True
    motor_full_throttle: float = num(0.99, gt=0, le=1)
    motor_others_max_throttle: float = num(0.8, gt=0, le=1)
    motor_detect_s: float = num(0.3, gt=0)
    motor_transition_min_height_m: float = num(20.0, ge=0)
    #: bank angle of the FW loiter after an emergency transition, deg
    motor_loiter_roll_deg: float = num(15.0, ge=0, lt=45)
    #: take the failed rotor out of the allocation in the emergency transition too (it always
    #: is when landing). Off by default: on three rotors the allocator holds altitude, roll
    #: and pitch through the transition (lowest point 0.8 m below the start, against 6.5 m)
    #: but gives up yaw (a 55 deg swing), and the FW phase starts in a 19 deg sideslip that
    #: the saturated A-tail does not recover (21 m lost by 14 s); with the dead rotor still in
    #: the allocation its partner stays near zero and the yaw swing is 22 deg
    motor_reallocate_in_transition: bool = False
    # --- airspeed sensor (ASPD_DO_CHECKS)
    airspeed_checks: bool = True
    airspeed_timeout_s: float = num(1.0, gt=0)
    airspeed_stuck_samples: int = num(50, ge=2)
    airspeed_innovation_m_s: float = num(5.0, gt=0)  # ASPD_FS_INNOV
    airspeed_innovation_integral_m: float = num(10.0, gt=0)  # ASPD_FS_INTEG
    # --- position loss
    position_checks: bool = True
    position_fs_delay_s: float = num(1.0, ge=0)  # COM_POS_FS_DELAY
    #: FW bank without position, deg: 0 = wings level (see the module doc)
    position_loss_fw_roll_deg: float = num(0.0, ge=0, lt=45)


class Failsafe(enum.Enum):
    MOTOR_TRANSITION = "motor failure: emergency transition to FW"
    MOTOR_LAND = "motor failure: land"
    AIRSPEED_INVALID = "airspeed invalid: synthetic airspeed"
    POSITION_DESCEND = "position lost: descend"
    POSITION_LOITER = "position lost: FW loiter"

    @property
    def mode(self) -> FlightMode | None:
        """The commander mode a ground station sees once this failsafe is in force (None:
        the mode stays), as PX4 shows its own: a motor failure's Land (COM_ACT_FAIL_ACT 2)
        or, after the emergency transition, Hold (the FW loiter; COM_ACT_FAIL_ACT 1); a
        position loss's Descend, which PX4 reports as AUTO_LAND in HEARTBEAT.custom_mode (MC
        and FW alike: PX4's FW flies Descend as its fixed-bank GPS-failure loiter); an
        invalid airspeed changes no mode (PX4 only warns and flies on synthetic airspeed)."""
        return _MODES[self]


_MODES: dict[Failsafe, FlightMode | None] = {
    Failsafe.MOTOR_TRANSITION: FlightMode.HOLD,
    Failsafe.MOTOR_LAND: FlightMode.LAND,
    Failsafe.AIRSPEED_INVALID: None,
    Failsafe.POSITION_DESCEND: FlightMode.LAND,
    Failsafe.POSITION_LOITER: FlightMode.LAND,
}


class FailsafeEvent(TypedDict):
    """One failsafe that fired (a plain dict: it goes into the run's JSON as it is)."""

    t_s: float  #: simulation time, s
    check: str  #: the check that failed
    failsafe: str  #: the :class:`Failsafe`'s value
    detail: str  #: what the check saw, for a person
    mode: str | None  #: the FlightMode name the failsafe puts the vehicle in (None: unchanged)


class FailsafeMonitor:
    """The checks and failsafes (module doc). ``reset()``; ``step(...)`` every control tick.

    :attr:`events`: :class:`FailsafeEvent` records in the order they fired;
    :attr:`active`: the failsafes in force.
    """

    def __init__(self, params: FailsafeParams, dt_s: float):
        self.p = params
        self.dt_s = dt_s
        self.events: list[FailsafeEvent] = []
        self.reset()

    def reset(self) -> None:
        self.active: set[Failsafe] = set()
        self.failed_motor: int | None = None
        self.airspeed_valid = True
        self._motor_timer = [0.0] * 4
        self._air_last_t: float | None = None
        self._air_last_dp: float | None = None
        self._air_repeats = 0
        self._air_innov_int = 0.0
        self._pos_lost_since: float | None = None
        self._cmd: NavCommand | None = None

    def _fire(self, t_s: float, fs: Failsafe, check: str, detail: str) -> None:
        self.active.add(fs)
        mode = fs.mode
        self.events.append({"t_s": t_s, "check": check, "failsafe": fs.value, "detail": detail,
                            "mode": None if mode is None else mode.name})
        log.warning("failsafe at %.3f s: %s (%s)", t_s, fs.value, detail)

    # ------------------------------------------------------------------ the tick
    def step(self, t_s: float, est: StateEstimate, frame: SensorFrame | None, cmd: NavCommand,
             vtol: VtolState, landed: bool, last_inputs: ActuatorInputs,
             sensor_estimator: bool) -> NavCommand:
        """Run the checks; return the command to fly (``cmd`` itself when nothing fired).
        May overwrite ``est.airspeed_m_s`` with the synthetic airspeed."""
        p = self.p
        airborne = not landed
        if p.motor_checks and airborne and vtol == VtolState.MC and self.failed_motor is None:
            self._check_motors(t_s, est, last_inputs)
        if sensor_estimator:
            if p.airspeed_checks and self.airspeed_valid:
                self._check_airspeed(t_s, est, frame, vtol == VtolState.FW and airborne)
            if not self.airspeed_valid:
                v = est.vel_ned_m_s
                est.airspeed_m_s = float(math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))
            if p.position_checks and airborne:
                self._check_position(t_s, est, vtol)
        if self._cmd is None:
            return cmd
        return self._override(est, vtol)

    # ------------------------------------------------------------------ checks
    def _check_motors(self, t_s: float, est: StateEstimate, u: ActuatorInputs) -> None:
        p = self.p
        thr = u.values[0:4].tolist()
        if max(thr) < p.motor_full_throttle:
            # no rotor at full throttle (nearly every tick): each timer restarts, none can
            # reach motor_detect_s (> 0), as in the loop below (a NaN is never full throttle)
            timer = self._motor_timer
            if timer[0] or timer[1] or timer[2] or timer[3]:
                timer[:] = [0.0] * 4
            return
        # numpy sums four elements left to right: the same total, without four ufunc calls
        total = ((thr[0] + thr[1]) + thr[2]) + thr[3]
        for i in range(4):
            others = (total - thr[i]) / 3.0
            if thr[i] >= p.motor_full_throttle and others < p.motor_others_max_throttle:
                self._motor_timer[i] += self.dt_s
            else:
                self._motor_timer[i] = 0.0
            if self._motor_timer[i] >= p.motor_detect_s:
                self.failed_motor = i
                height = -float(est.pos_ned_m[2])
                detail = (f"lift_{i + 1} at full throttle for {p.motor_detect_s:g} s, others "
                          f"{others:.2f}; height {height:.1f} m")
                psi = float(est.euler_rad[2])
                if height >= p.motor_transition_min_height_m:
                    self._fire(t_s, Failsafe.MOTOR_TRANSITION, "motor", detail)
                    self._cmd = NavCommand(
                        pos_ned_m=np.array([0.0, 0.0, float(est.pos_ned_m[2])]),
                        vtol=VtolState.FW, yaw_rad=psi,
                        roll_program_rad=math.radians(p.motor_loiter_roll_deg))
                else:
                    self._fire(t_s, Failsafe.MOTOR_LAND, "motor", detail)
                    self._cmd = NavCommand(pos_ned_m=np.array(est.pos_ned_m, dtype=float),
                                           vtol=VtolState.MC, land=True)
                return

    def _check_airspeed(self, t_s: float, est: StateEstimate, frame: SensorFrame | None,
                        fw: bool) -> None:
        p = self.p
        air = None if frame is None else frame.airspeed
        if air is not None:
            dp = float(air.diff_pressure_hpa)
            if self._air_last_dp is not None and dp == self._air_last_dp:
                self._air_repeats += 1
            else:
                self._air_repeats = 0
            self._air_last_dp = dp
            self._air_last_t = t_s
        if not fw:
            self._air_innov_int = 0.0
            return
        why = None
        if self._air_last_t is not None and t_s - self._air_last_t > p.airspeed_timeout_s:
            why = f"no airspeed sample for {t_s - self._air_last_t:.2f} s"
        elif self._air_repeats >= p.airspeed_stuck_samples:
            why = f"airspeed reading repeated {self._air_repeats} times"
        elif est.position_valid:
            vn, ve, vd = est.vel_ned_m_s.tolist()  # the same floats as float(v[i])
            ground = math.sqrt(vn ** 2 + ve ** 2 + vd ** 2)
            excess = abs(float(est.airspeed_m_s) - ground) - p.airspeed_innovation_m_s
            self._air_innov_int = max(self._air_innov_int + excess * self.dt_s, 0.0)
            if self._air_innov_int > p.airspeed_innovation_integral_m:
                why = (f"airspeed {est.airspeed_m_s:.1f} m/s against ground speed "
                       f"{ground:.1f} m/s")
        if why is not None:
            self.airspeed_valid = False
            self._fire(t_s, Failsafe.AIRSPEED_INVALID, "airspeed", why)

    def _check_position(self, t_s: float, est: StateEstimate, vtol: VtolState) -> None:
        if est.position_valid:
            self._pos_lost_since = None
            return
        if self._pos_lost_since is None:
            self._pos_lost_since = t_s
        lost_s = t_s - self._pos_lost_since
        if lost_s < self.p.position_fs_delay_s or self._cmd is not None:
            return
        detail = f"no valid position for {lost_s:.2f} s"
        psi = float(est.euler_rad[2])
        if vtol == VtolState.MC:
            self._fire(t_s, Failsafe.POSITION_DESCEND, "position", detail)
            self._cmd = NavCommand(pos_ned_m=np.array(est.pos_ned_m, dtype=float),
                                   vtol=VtolState.MC, land=True,
                                   attitude_rad=np.array([0.0, 0.0, psi]))
        else:
            self._fire(t_s, Failsafe.POSITION_LOITER, "position", detail)
            self._cmd = NavCommand(
                pos_ned_m=np.array([0.0, 0.0, float(est.pos_ned_m[2])]), vtol=VtolState.FW,
                roll_program_rad=math.radians(self.p.position_loss_fw_roll_deg))

    def _override(self, est: StateEstimate, vtol: VtolState) -> NavCommand:
        cmd = self._cmd
        assert cmd is not None
        if cmd.land and cmd.attitude_rad is not None:
            # PX4's Descend: level attitude, the heading it had; altitude from the baro
            cmd.pos_ned_m = np.array([est.pos_ned_m[0], est.pos_ned_m[1], 0.0])
        return cmd
