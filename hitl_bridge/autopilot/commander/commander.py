"""The stand-in autopilot's commander: flight modes, arming, landing detection and missions.

The commander sits above :class:`hitl_bridge.autopilot.guidance.Guidance`: once per control tick
``step(inputs)`` (a :class:`~hitl_bridge.autopilot.commander.inputs.CommanderInputs` its caller
builds: estimate, VTOL state, ground contact, estimator validity, battery) turns the mode, the
ground station's requests and the mission into a :class:`NavCommand` (or ``None`` while
disarmed: motors off). It knows nothing of MAVLink framing; :mod:`hitl_bridge.standin.gcs`
maps messages onto its methods.
The numbers it shares with MAVLink (PX4 custom modes, MAV_CMD, MAV_FRAME, MAV_LANDED_STATE,
MAV_MISSION_RESULT, MAV_SEVERITY) are spelled as enums here with the protocol's values.

Frames: positions are NED metres relative to the simulation's origin (the sim's ``Home``,
:class:`GeoPoint`); ``home_ned_m`` is where the vehicle was armed (PX4 sets home at arming) and
is where RTL returns and relative altitudes count from.

Behaviour modelled on PX4 (v1.14/1.15 commander and navigator), simplified:

* Modes: Position (MANUAL_CONTROL sticks, :meth:`Commander.manual_control`: MC body-frame
  velocity / climb / yaw rate with stop-and-hold, FW course and altitude; without sticks it
  holds like Hold), Altitude (the sticks set the attitude, altitude held; needs sticks), Hold
  (MC: hold a point; FW: clockwise loiter circle), Takeoff (MC climb, then Hold), Mission,
  Land (a FW vehicle first transitions back), RTL (climb to the return altitude, fly to the
  nearest of home and the rally points, transition back near it, land). Manual (unassisted
  sticks) is not supported.
* Failsafes: sticks lost -> Hold; geofence breach -> GF_ACTION; battery levels ->
  COM_LOW_BAT_ACT (see the geofence and battery sections).
* Arming: pre-arm checks (estimator valid, on ground, a mode that can be armed in, a mission
  for Mission mode); ``force`` skips them like PX4's 21196. Disarming in the air needs force.
* Landing detection: ``landed`` from the caller (ground contact / the autopilot's detector) or,
  while a descent is commanded, a vehicle that has stopped moving; either must hold for
  ``land_detect_time_s``. Auto-disarm ``disarm_after_land_s`` after landing and
  ``disarm_preflight_s`` after arming without taking off (PX4's COM_DISARM_LAND/PRFLT).
* Mission: NAV_TAKEOFF, NAV_VTOL_TAKEOFF, NAV_WAYPOINT, NAV_LOITER_TIME/UNLIM, NAV_LAND,
  NAV_VTOL_LAND, NAV_RETURN_TO_LAUNCH, DO_VTOL_TRANSITION, DO_CHANGE_SPEED; camera commands are
  accepted as no-ops (a QGroundControl survey contains them; no payload is simulated). FW
  waypoints are approached by course and count as reached inside the FW acceptance radius or
  once passed (the along-track distance to the previous leg's end turns negative), so that a
  turn radius larger than the acceptance radius does not make the vehicle circle a waypoint.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import logging
import math

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.commander.geofence import Geofence
from hitl_bridge.autopilot.commander.inputs import CommanderInputs
from hitl_bridge.autopilot.commander.land_detector import LandingConfirmation
from hitl_bridge.autopilot.commander.types import (
    ARMABLE_MODES,
    GLOBAL_FRAMES,
    NAV_COMMANDS,
    NO_OP_COMMANDS,
    RELATIVE_FRAMES,
    STICK_MODES,
    SUPPORTED_COMMANDS,
    BatteryLevel,
    CommanderParams,
    FlightMode,
    GeoPoint,
    LandedState,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionItemError,
    Severity,
)
from hitl_bridge.autopilot.guidance import NavCommand, VtolState
from hitl_bridge.core.rotations import wrap_pi

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

__all__ = ["BatteryLevel", "Commander", "CommanderInputs", "CommanderParams", "FlightMode",
           "GeoPoint", "LandedState", "MavCmd", "MavFrame", "MissionItem",
           "MissionItemError", "Severity"]


class _Phase(enum.Enum):
    """Sub-steps inside a mode or a mission item."""

    START = "start"
    CLIMB = "climb"
    GO = "go"
    TRANSITION = "transition"
    APPROACH = "approach"
    HOLD = "hold"
    LAND = "land"


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


# --------------------------------------------------------------------------- commander
class Commander:
    """Flight modes, arming, landing detection, missions. ``step`` once per control tick.

    Methods that a ground station calls return ``(ok, reason)``; ``reason`` is a short
    user-facing text (PX4-like, for a STATUSTEXT) when ``ok`` is False. Events for the ground
    station (mode changes, arming, mission progress) queue up in :meth:`pop_events`; reached
    mission items in :meth:`pop_reached`.

    Everything it reads of the vehicle comes through :meth:`step`'s
    :class:`CommanderInputs`; :attr:`inputs` is the last tick's.
    """

    def __init__(self, params: CommanderParams, origin: GeoPoint | None = None):
        self.p = params
        self.origin = origin if origin is not None else GeoPoint(0.0, 0.0, 0.0)
        #: the last tick's inputs (before the first: at the origin, estimator not valid)
        self.inputs = CommanderInputs(0.0, np.zeros(3), np.zeros(3), VtolState.MC, True)
        self.armed = False
        self.mode = FlightMode.HOLD
        self.landed_state = LandedState.ON_GROUND
        self.vtol_state = VtolState.MC
        self.home_ned_m = np.zeros(3)
        self.t_s = 0.0
        self.pos_ned_m = np.zeros(3)
        self.vel_ned_m_s = np.zeros(3)
        self.mission: list[MissionItem] = []
        self.mission_index = 0
        self._events: collections.deque[tuple[Severity, str]] = collections.deque(maxlen=64)
        self._reached_items: collections.deque[int] = collections.deque(maxlen=64)
        self._want_vtol = VtolState.MC
        self._hold_ned_m = np.zeros(3)
        self._hold_orbit = False
        self._hold_yaw_rad: float | None = None
        self._airspeed_m_s: float | None = None
        self._takeoff_rel_alt_m = params.takeoff_alt_m
        self._target_ned_m = np.zeros(3)
        self._phase = _Phase.START
        self._phase_t_s = 0.0
        self._leg_start_ned_m = np.zeros(3)
        self._landing = LandingConfirmation()
        self._ground_since: float | None = None
        self._was_in_air = False
        self._armed_t_s = 0.0
        self._descending = False
        self._prev_vtol = VtolState.MC
        self._approach_d_m = 0.0
        self._takeoff_xy = np.zeros(2)
        #: the latest sticks (x pitch fwd+, y roll right+, z throttle -1..1 with 0 centre,
        #: r yaw right+), deadzone applied; None = no manual input
        self._sticks: tuple[float, float, float, float] | None = None
        self._braking = False
        self._course_rad = 0.0
        self.fence = Geofence()
        #: rally points (NED m from the origin): Return goes to the nearest of them and home
        self.rally_ned_m: list[F64] = []
        self._rtl_dest = np.zeros(3)
        self.battery_level = BatteryLevel.OK
        #: a breach is acted on once, when it begins
        self.fence_breached = False
        self.fence_breaches = 0

    # ------------------------------------------------------------------ events
    def _event(self, severity: Severity, text: str) -> None:
        log.info("commander: %s", text)
        self._events.append((severity, text))

    def announce_failsafe(self, text: str, mode: FlightMode | None = None) -> None:
        """A failsafe of the autopilot (:mod:`hitl_bridge.autopilot.commander.failsafe`), for
        the ground station's STATUSTEXT (critical, as PX4 announces its failsafes), and the mode
        it puts the vehicle in (None: the mode stays). The failsafe flies the vehicle from then
        on (it overrides this commander's command); the mode is what PX4 would show for it, in
        HEARTBEAT.custom_mode, with the "Mode ..." event a mode change gives."""
        self._event(Severity.CRITICAL, text[:50])
        if mode is not None:
            self._set_mode(mode)
            self._target_ned_m = self.pos_ned_m.copy()
            self._hold_ned_m = self.pos_ned_m.copy()

    def pop_events(self) -> list[tuple[Severity, str]]:
        """Events since the last call (severity, text up to 50 characters)."""
        out = list(self._events)
        self._events.clear()
        return out

    def pop_reached(self) -> list[int]:
        """Indices of mission items reached since the last call."""
        out = list(self._reached_items)
        self._reached_items.clear()
        return out

    # ------------------------------------------------------------------ state queries
    @property
    def estimator_valid(self) -> bool:
        """The estimate may be armed on (the last tick's input; a pre-arm check)."""
        return self.inputs.estimator_valid

    @property
    def heading_rad(self) -> float:
        """The vehicle's heading as the estimator has it (the last tick's input), rad."""
        return self.inputs.heading_rad

    @property
    def battery_remaining(self) -> float | None:
        """The battery's remaining fraction 0..1 (the last tick's input; None: unknown)."""
        return self.inputs.battery_remaining

    @property
    def in_air(self) -> bool:
        return self.landed_state in (LandedState.IN_AIR, LandedState.TAKEOFF,
                                     LandedState.LANDING)

    @property
    def home_geo(self) -> tuple[float, float, float]:
        """Home as (lat deg, lon deg, alt m)."""
        return self.origin.from_ned(self.home_ned_m)

    def prearm_failure(self) -> str | None:
        """The first failing pre-arm check as a user text, None if arming is allowed."""
        if not self.estimator_valid:
            return "Arming denied: estimator not ready"
        if self.landed_state != LandedState.ON_GROUND:
            return "Arming denied: not landed"
        if self.mode not in ARMABLE_MODES:
            return f"Arming denied: not possible in {self.mode.name} mode"
        if self.mode == FlightMode.MISSION and not self.mission:
            return "Arming denied: no valid mission"
        return None

    # ------------------------------------------------------------------ GCS requests
    def arm(self, force: bool = False) -> tuple[bool, str]:
        """Arm (pre-arm checks unless ``force``). Arming when armed succeeds."""
        if self.armed:
            return True, ""
        why = self.prearm_failure()
        if why is not None and not force:
            self._event(Severity.CRITICAL, why)
            return False, why
        if self.mode in (FlightMode.RTL, FlightMode.LAND) and not self.in_air:
            # Land or Return chosen on the ground: arming in them would take off or descend
            # into the ground; hold instead, where a take-off or a mission starts from
            self._set_mode(FlightMode.HOLD)
        self.armed = True
        self.home_ned_m = self.pos_ned_m.copy()
        self._hold_ned_m = self.pos_ned_m.copy()
        self._hold_orbit = False
        self._armed_t_s = self.t_s
        self._was_in_air = self.in_air
        self._ground_since = self.t_s if not self.in_air else None
        if self.mode == FlightMode.TAKEOFF:
            self._start_takeoff()
        if self.mode == FlightMode.MISSION:
            if self.mission_index >= len(self.mission):
                self.mission_index = 0
            self._phase = _Phase.START
        self._event(Severity.INFO, "Armed")
        return True, ""

    def disarm(self, force: bool = False) -> tuple[bool, str]:
        """Disarm; in the air only with ``force`` (motors stop: the vehicle falls)."""
        if not self.armed:
            return True, ""
        if self.in_air and not force:
            why = "Disarming denied: not landed"
            self._event(Severity.CRITICAL, why)
            return False, why
        self._disarm("Disarmed")
        return True, ""

    def _disarm(self, text: str) -> None:
        self.armed = False
        self._descending = False
        if self.mode in (FlightMode.LAND, FlightMode.RTL, FlightMode.TAKEOFF):
            self.mode = FlightMode.HOLD
        self._event(Severity.INFO, text)

    def _set_mode(self, mode: FlightMode) -> None:
        if mode != self.mode:
            self.mode = mode
            self._event(Severity.INFO, f"Mode {mode.name}")
        self._phase = _Phase.START
        self._phase_t_s = self.t_s

    def takeoff(self, alt_m: float | None = None) -> tuple[bool, str]:
        """Take off (MC) to ``alt_m`` above home (None/NaN: ``takeoff_alt_m``), then Hold.

        Accepted while disarmed like PX4: the climb starts when the vehicle is armed.
        """
        alt = self.p.takeoff_alt_m if alt_m is None or math.isnan(alt_m) else float(alt_m)
        if not math.isfinite(alt) or alt <= 0.0:
            return False, "Takeoff denied: altitude must be above home"
        if self.in_air and self.vtol_state != VtolState.MC:
            return False, "Takeoff denied: not in multicopter mode"
        self._takeoff_rel_alt_m = alt
        self._set_mode(FlightMode.TAKEOFF)
        self._start_takeoff()
        return True, ""

    def _start_takeoff(self) -> None:
        self._target_ned_m = np.array([self.pos_ned_m[0], self.pos_ned_m[1],
                                       self.home_ned_m[2] - self._takeoff_rel_alt_m])

    def transition(self, target: VtolState) -> tuple[bool, str]:
        """Request the VTOL configuration ``target`` (``VtolState.FW`` or ``VtolState.MC``)."""
        if target not in (VtolState.FW, VtolState.MC):
            return False, "Transition denied: target must be FW or MC"
        if not self.armed or not self.in_air:
            return False, "Transition denied: not in air"
        if self.mode in (FlightMode.LAND, FlightMode.TAKEOFF) and target == VtolState.FW:
            return False, f"Transition denied in {self.mode.name} mode"
        self._want_vtol = target
        return True, ""

    def land(self) -> tuple[bool, str]:
        """Land here (a FW vehicle transitions back first). On the ground, disarmed, the mode
        becomes Land and nothing moves, as PX4 answers it (accepted)."""
        self._set_mode(FlightMode.LAND)
        self._target_ned_m = self.pos_ned_m.copy()
        return True, ""

    def rtl(self) -> tuple[bool, str]:
        """Return to home at ``rtl_return_alt_m`` (or higher) and land there. On the ground,
        disarmed, the mode becomes Return and nothing moves, as PX4 answers it (accepted;
        arming then holds, see :meth:`arm`); armed on the ground it is refused (the return
        would climb from the ground)."""
        if self.armed and not self.in_air:
            return False, "RTL denied: landed"
        self._set_mode(FlightMode.RTL)
        return True, ""

    def hold(self) -> tuple[bool, str]:
        """Hold here (MC) or loiter around here (FW)."""
        self._set_mode(FlightMode.HOLD)
        self._hold_here()
        return True, ""

    def _hold_here(self) -> None:
        self._hold_ned_m = self.pos_ned_m.copy()
        self._hold_orbit = False
        if self.vtol_state == VtolState.FW:
            self._hold_ned_m = self._orbit_center_here()
            self._hold_orbit = True

    def reposition(self, pos_ned_m: F64, yaw_rad: float | None = None) -> tuple[bool, str]:
        """Go to ``pos_ned_m`` (3,) NED m and hold (FW: loiter) there; mode becomes Hold."""
        pos = np.asarray(pos_ned_m, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            return False, "Reposition denied: invalid position"
        if not self.armed or not self.in_air:
            return False, "Reposition denied: not in air"
        self._set_mode(FlightMode.HOLD)
        self._hold_ned_m = pos.copy()
        self._hold_orbit = self.vtol_state != VtolState.MC
        self._hold_yaw_rad = yaw_rad
        return True, ""

    def set_mode(self, mode: FlightMode) -> tuple[bool, str]:
        """Switch to ``mode`` (the same as the specific requests above)."""
        if mode == FlightMode.MANUAL:
            return False, "Manual mode not supported: use Position or Altitude"
        if mode == FlightMode.ALTCTL:
            if self._sticks is None:
                return False, "Altitude mode needs manual control input"
            self._set_mode(FlightMode.ALTCTL)
            self._hold_here()
            return True, ""
        if mode == FlightMode.TAKEOFF:
            return self.takeoff(None)
        if mode == FlightMode.LAND:
            return self.land()
        if mode == FlightMode.RTL:
            return self.rtl()
        if mode == FlightMode.MISSION:
            return self.start_mission()
        if mode == FlightMode.POSCTL:
            self._set_mode(FlightMode.POSCTL)
            self._hold_here()
            self._braking = False
            if self.vtol_state == VtolState.FW and self._sticks is not None:
                self._start_course_hold()
            return True, ""
        return self.hold()

    # ------------------------------------------------------------------ battery
    def _check_battery(self) -> None:
        """PX4's battery failsafe: each level is announced once, when it is reached; the
        action (``low_bat_action``) applies in the air. A level never goes back down (the
        pack does not recharge in flight)."""
        rem = self.battery_remaining
        if rem is None or not math.isfinite(rem):
            return
        p = self.p
        level = (BatteryLevel.EMERGENCY if rem <= p.bat_emergency_thr else
                 BatteryLevel.CRITICAL if rem <= p.bat_crit_thr else
                 BatteryLevel.LOW if rem <= p.bat_low_thr else BatteryLevel.OK)
        if level <= self.battery_level:
            return
        self.battery_level = level
        pct = round(100.0 * rem)
        action = p.low_bat_action
        airborne = self.armed and self.in_air
        if level == BatteryLevel.LOW:
            self._event(Severity.WARNING, f"Low battery level: {pct}% remaining")
            return
        if level == BatteryLevel.CRITICAL:
            if airborne and action == 2 and self.mode != FlightMode.LAND:
                self._event(Severity.CRITICAL, f"Critical battery: {pct}%, landing")
                self.land()
            elif airborne and action == 3 and self.mode not in (FlightMode.RTL,
                                                                 FlightMode.LAND):
                self._event(Severity.CRITICAL, f"Critical battery: {pct}%, returning")
                self.rtl()
            else:
                self._event(Severity.CRITICAL, f"Critical battery level: {pct}% remaining")
            return
        if airborne and action in (2, 3) and self.mode != FlightMode.LAND:
            self._event(Severity.EMERGENCY, f"Emergency battery: {pct}%, landing")
            self.land()
        else:
            self._event(Severity.EMERGENCY, f"Emergency battery level: {pct}% remaining")

    # ------------------------------------------------------------------ geofence
    def set_rally(self, points_ned_m: list[F64]) -> None:
        """Rally points (NED m from the origin): Return goes to the nearest of them and home."""
        self.rally_ned_m = [np.asarray(r, dtype=float) for r in points_ned_m]

    def set_fence(self, fence: Geofence) -> None:
        """Replace the geofence (an empty one: no polygon/circle fence)."""
        self.fence = fence
        self.fence_breached = False

    def fence_inside(self) -> bool:
        """Whether the current position keeps the fence and GF_MAX_HOR/VER_DIST."""
        p = self.p
        pos, home = self.pos_ned_m, self.home_ned_m
        if p.fence_max_hor_dist_m > 0 and float(
                np.hypot(pos[0] - home[0], pos[1] - home[1])) > p.fence_max_hor_dist_m:
            return False
        if p.fence_max_ver_dist_m > 0 and float(home[2] - pos[2]) > p.fence_max_ver_dist_m:
            return False
        return self.fence.inside(float(pos[0]), float(pos[1]))

    def _check_fence(self) -> None:
        if not (self.armed and self.in_air):
            self.fence_breached = False
            return
        inside = self.fence_inside()
        if inside or self.fence_breached:
            self.fence_breached = not inside
            return
        self.fence_breached = True
        self.fence_breaches += 1
        action = self.p.fence_action
        if action == 0:
            return
        what = {2: "Hold", 3: "Return", 5: "Land"}.get(action, "warning only")
        self._event(Severity.CRITICAL, f"Geofence breached: {what}")
        if action == 2:
            self.hold()
        elif action == 3:
            self.rtl()
        elif action == 5:
            self.land()

    # ------------------------------------------------------------------ manual control
    def manual_control(self, x: float, y: float, z: float, r: float) -> None:
        """The latest MANUAL_CONTROL sticks, normalised as PX4 does: ``x`` pitch (forward +),
        ``y`` roll (right +), ``r`` yaw (right +) in -1..1, ``z`` throttle 0..1 (0.5 centre).
        Used in Position mode: MC, the sticks command body-frame velocity (``x``, ``y`` up
        to ``manual_max_speed_m_s``), climb rate (``z``) and yaw rate (``r``); centred, the
        vehicle brakes and holds where it stopped. FW, ``y`` turns the course, ``x`` climbs
        (back) or descends (forward); centred, course and altitude are held."""
        dz = self.p.manual_deadzone

        def shape(v: float) -> float:
            v = min(max(float(v), -1.0), 1.0)
            return 0.0 if abs(v) <= dz else math.copysign((abs(v) - dz) / (1.0 - dz), v)

        first = self._sticks is None
        self._sticks = (shape(x), shape(y), shape(2.0 * z - 1.0), shape(r))
        if first and self.mode == FlightMode.POSCTL and self.vtol_state == VtolState.FW:
            self._start_course_hold()

    def _start_course_hold(self) -> None:
        """FW Position mode with sticks: hold the current course and altitude (not a loiter)."""
        self._hold_orbit = False
        self._course_rad = math.atan2(float(self.vel_ned_m_s[1]), float(self.vel_ned_m_s[0]))
        self._hold_ned_m = self.pos_ned_m.copy()

    def manual_control_lost(self) -> None:
        """The sticks stopped coming (the ground station's timeout): Position mode falls back
        to Hold (PX4's NAV_RCL_ACT 1 = Hold; its default, Return, would fly the vehicle
        home from a ground station that merely closed its joystick window)."""
        if self._sticks is None:
            return
        self._sticks = None
        if self.mode in STICK_MODES:
            self._event(Severity.WARNING, "Manual control lost: Hold")
            self.hold()

    @property
    def has_manual_control(self) -> bool:
        return self._sticks is not None

    @property
    def sticks(self) -> tuple[float, float, float, float] | None:
        """The latest sticks as the modes use them (deadzone applied; throttle as -1..1 with
        0 centre), or None without manual control input."""
        return self._sticks

    def _stick_climb(self, dt_s: float) -> None:
        """Move the held altitude with the climb stick: MC the throttle stick, FW the pitch
        stick (back = climb, as a pilot expects; the FW airspeed stays the cruise airspeed).
        The setpoint never runs more than 2 s of climb ahead of the vehicle."""
        assert self._sticks is not None
        x, _, z, _ = self._sticks
        p = self.p
        if self.vtol_state not in (VtolState.MC, VtolState.FW):
            return
        stick = -x if self.vtol_state == VtolState.FW else z
        climb = stick * (p.manual_max_climb_m_s if stick > 0 else p.manual_max_descent_m_s)
        if climb != 0.0:
            hold, pos = self._hold_ned_m, self.pos_ned_m
            lead = 2.0 * abs(climb)
            hold[2] = min(max(hold[2] - climb * dt_s, pos[2] - lead), pos[2] + lead)

    def _stick_yaw(self, dt_s: float) -> float:
        """The MC yaw setpoint, turned by the yaw stick (``manual_max_yaw_rate_deg_s``)."""
        assert self._sticks is not None
        r = self._sticks[3]
        yaw = self._hold_yaw_rad if self._hold_yaw_rad is not None else self.heading_rad
        if r != 0.0:
            yaw = wrap_pi(yaw + r * math.radians(self.p.manual_max_yaw_rate_deg_s) * dt_s)
        self._hold_yaw_rad = yaw
        return yaw

    def _altctl_command(self, dt_s: float) -> NavCommand:
        """Altitude mode: the sticks set the attitude (MC: roll and pitch up to
        ``manual_max_tilt_deg``, centred = level, so the vehicle drifts with the wind; FW:
        the roll stick is the bank angle), the climb stick the climb rate, altitude held."""
        sticks = self._sticks
        if sticks is None:  # lost between the GCS's timeout checks: hold what we have
            return self._hold_command(self._hold_ned_m, self._hold_orbit)
        x, y, _, _ = sticks
        pos, hold = self.pos_ned_m, self._hold_ned_m
        self._stick_climb(dt_s)
        if self.vtol_state == VtolState.FW:
            v = self.vel_ned_m_s
            ahead = np.array([pos[0] + 1000.0 * float(v[0]), pos[1] + 1000.0 * float(v[1]),
                              hold[2]])
            cmd = self._cmd(ahead)
            cmd.roll_program_rad = y * math.radians(self.p.fw_manual_roll_max_deg)
            return cmd
        cmd = self._cmd(np.array([pos[0], pos[1], hold[2]]))
        if self.vtol_state == VtolState.MC:
            tilt = math.radians(self.p.manual_max_tilt_deg)
            # pitch stick forward (x > 0) = nose down = negative pitch angle
            cmd.attitude_rad = np.array([y * tilt, -x * tilt, self._stick_yaw(dt_s)])
        return cmd

    def _posctl_command(self, dt_s: float) -> NavCommand:
        sticks = self._sticks
        if sticks is None:
            return self._hold_command(self._hold_ned_m, self._hold_orbit)
        x, y, _, _ = sticks
        p = self.p
        hold = self._hold_ned_m
        pos = self.pos_ned_m
        fw = self.vtol_state == VtolState.FW
        self._stick_climb(dt_s)
        if self.vtol_state != VtolState.MC:
            if fw:
                self._course_rad = wrap_pi(self._course_rad + y * math.radians(
                    p.manual_max_turn_rate_deg_s) * dt_s)
                c = self._course_rad
                target = np.array([pos[0] + 1000.0 * math.cos(c),
                                   pos[1] + 1000.0 * math.sin(c), hold[2]])
                return self._cmd(target)
            return self._cmd(np.array([pos[0], pos[1], hold[2]]))  # transitions: no sticks
        yaw = self._stick_yaw(dt_s)
        cmd = self._cmd(hold)
        if x != 0.0 or y != 0.0:
            fwd, right = x * p.manual_max_speed_m_s, y * p.manual_max_speed_m_s
            c, s_ = math.cos(yaw), math.sin(yaw)
            cmd.vel_ned_m_s = np.array([c * fwd - s_ * right, s_ * fwd + c * right, 0.0])
            self._braking = True
        elif self._braking:
            # sticks released: brake to a stop, then hold that point (no spring back)
            v = self.vel_ned_m_s
            if float(np.hypot(v[0], v[1])) > 0.3:
                cmd.vel_ned_m_s = np.zeros(3)
            else:
                self._braking = False
                hold[0], hold[1] = pos[0], pos[1]
                cmd = self._cmd(hold)
        return cmd

    # ------------------------------------------------------------------ mission
    def validate_item(self, item: MissionItem) -> MissionItemError | None:
        """None if the commander can fly ``item``, else why not (a MAV_MISSION_RESULT)."""
        cmd = item.command
        if cmd not in SUPPORTED_COMMANDS:
            return MissionItemError.UNSUPPORTED
        if cmd in NAV_COMMANDS:
            if item.frame not in GLOBAL_FRAMES:
                return MissionItemError.UNSUPPORTED_FRAME
            if not -900_000_000 <= item.x <= 900_000_000:
                return MissionItemError.INVALID_PARAM5_X
            if not -1_800_000_000 <= item.y <= 1_800_000_000:
                return MissionItemError.INVALID_PARAM6_Y
            if not math.isfinite(item.z) or abs(item.z) > 20_000.0:
                return MissionItemError.INVALID_PARAM7
        if cmd in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME):
            if not (math.isfinite(item.param1) and item.param1 >= 0.0):
                return MissionItemError.INVALID_PARAM1
        if cmd == MavCmd.NAV_WAYPOINT and (item.param2 < 0.0 or math.isinf(item.param2)):
            return MissionItemError.INVALID_PARAM2
        if cmd == MavCmd.NAV_LOITER_TIME and math.isinf(item.param3):
            return MissionItemError.INVALID_PARAM3
        if cmd == MavCmd.DO_VTOL_TRANSITION and item.param1 not in (VtolState.MC, VtolState.FW):
            return MissionItemError.INVALID_PARAM1
        if cmd == MavCmd.DO_CHANGE_SPEED and not math.isfinite(item.param2):
            return MissionItemError.INVALID_PARAM2
        return None

    def set_mission(self, items: list[MissionItem]) -> MissionItemError | None:
        """Replace the mission (all items valid, else nothing changes and the error is
        returned). An empty list clears it; Mission mode then falls back to Hold."""
        if len(items) > self.p.max_mission_items:
            return MissionItemError.NO_SPACE
        for item in items:
            err = self.validate_item(item)
            if err is not None:
                return err
        self.mission = list(items)
        self.mission_index = 0
        self._phase = _Phase.START
        if self.mode == FlightMode.MISSION and not items:
            self.hold()
        return None

    def set_mission_current(self, index: int) -> tuple[bool, str]:
        if not 0 <= index < len(self.mission):
            return False, "Mission item out of range"
        self.mission_index = index
        self._phase = _Phase.START
        return True, ""

    def start_mission(self) -> tuple[bool, str]:
        if not self.mission:
            return False, "Mission denied: no mission"
        if self.mission_index >= len(self.mission):
            self.mission_index = 0
        self._set_mode(FlightMode.MISSION)
        return True, ""

    def _item_ned(self, item: MissionItem) -> F64:
        """NED target of a global-frame item; lat = lon = 0 means "here" (PX4's convention
        for take-off and landing items)."""
        if item.x == 0 and item.y == 0 and item.command != MavCmd.NAV_WAYPOINT:
            n, e = float(self.pos_ned_m[0]), float(self.pos_ned_m[1])
            d_abs = self.origin.alt_m - item.z
        else:
            n, e, d_abs = (float(v) for v in self.origin.to_ned(item.x * 1e-7, item.y * 1e-7,
                                                                 item.z))
        if item.frame in RELATIVE_FRAMES:
            d = float(self.home_ned_m[2]) - item.z
        else:
            d = d_abs
        return np.array([n, e, d])

    # ------------------------------------------------------------------ the tick
    def step(self, inputs: CommanderInputs) -> NavCommand | None:
        """One tick on ``inputs`` (:class:`CommanderInputs`). Returns the navigation command,
        or None while disarmed."""
        self.inputs = inputs
        dt_s = min(max(float(inputs.t_s) - self.t_s, 0.0), 0.1)
        self.t_s = float(inputs.t_s)
        self.pos_ned_m = np.asarray(inputs.pos_ned_m, dtype=float).copy()
        self.vel_ned_m_s = np.asarray(inputs.vel_ned_m_s, dtype=float).copy()
        self._prev_vtol, self.vtol_state = self.vtol_state, inputs.vtol_state
        self._detect_land(inputs.landed)
        if not self.armed:
            self.home_ned_m = self.pos_ned_m.copy()  # home follows the vehicle until arming
            self._want_vtol = VtolState.MC
            return None
        if self._auto_disarm():
            return None
        if self.vtol_state != self._prev_vtol and (self.mode == FlightMode.HOLD
                                                   or self.mode in STICK_MODES):
            if self.vtol_state == VtolState.FW:
                self._hold_here()
                if self.mode == FlightMode.POSCTL and self._sticks is not None:
                    self._start_course_hold()
            elif self.vtol_state == VtolState.MC:
                self._hold_ned_m = np.array([self.pos_ned_m[0], self.pos_ned_m[1],
                                             self._hold_ned_m[2]])
                self._hold_orbit = False
        self._check_fence()
        self._check_battery()
        cmd = self._mode_command(dt_s)
        self._descending = cmd.land
        if self.landed_state in (LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING):
            self.landed_state = (LandedState.LANDING if cmd.land else
                                 LandedState.TAKEOFF if self.mode == FlightMode.TAKEOFF
                                 else LandedState.IN_AIR)
        return cmd

    def _detect_land(self, landed: bool) -> None:
        """The landed state from the land detector's confirmation (:mod:`.land_detector`):
        on the ground once it has held ``land_detect_time_s``, in the air when it ends."""
        p = self.p
        held_s = self._landing.update(self.t_s, self.vel_ned_m_s, landed, self._descending,
                                      self.armed, p.land_max_horizontal_speed_m_s,
                                      p.land_max_vertical_speed_m_s)
        if held_s is not None:
            if self.landed_state != LandedState.ON_GROUND and held_s >= p.land_detect_time_s:
                self.landed_state = LandedState.ON_GROUND
                self._ground_since = self.t_s
                if self.armed:
                    self._event(Severity.INFO, "Landing detected")
        elif self.landed_state == LandedState.ON_GROUND and self.armed:
            self.landed_state = LandedState.IN_AIR
            self._ground_since = None
            self._was_in_air = True

    def _auto_disarm(self) -> bool:
        p = self.p
        if self.landed_state != LandedState.ON_GROUND or self._ground_since is None:
            return False
        on_ground_s = self.t_s - self._ground_since
        landing_mode = self.mode in (FlightMode.LAND, FlightMode.RTL)
        if (self._was_in_air or landing_mode) and on_ground_s >= p.disarm_after_land_s:
            if self.mode == FlightMode.MISSION:
                if self.mission_index < len(self.mission):  # landed by a LAND/RTL item
                    self.mission_index = len(self.mission) - 1
                    self._advance()
                self.mode = FlightMode.HOLD
            self._disarm("Disarmed after landing")
            return True
        lifting = self.mode in (FlightMode.TAKEOFF, FlightMode.MISSION)
        if (not self._was_in_air and not lifting and p.disarm_preflight_s > 0
                and self.t_s - self._armed_t_s >= p.disarm_preflight_s):
            self._disarm("Disarmed: no takeoff")
            return True
        return False

    # ------------------------------------------------------------------ building blocks
    def _cmd(self, pos_ned_m: F64, land: bool = False) -> NavCommand:
        want = self._want_vtol
        return NavCommand(pos_ned_m=np.asarray(pos_ned_m, dtype=float).copy(),
                          yaw_rad=self._hold_yaw_rad, vtol=want,
                          airspeed_m_s=self._airspeed_m_s, land=land)

    def _orbit_center_here(self) -> F64:
        """Centre of a clockwise circle through the current position (to the right of the
        course), at the current altitude."""
        v = self.vel_ned_m_s
        speed = float(np.hypot(v[0], v[1]))
        if speed < 1.0:
            right = np.array([0.0, 1.0])
        else:
            right = np.array([-v[1], v[0]]) / speed
        c = self.pos_ned_m[:2] + self.p.loiter_radius_fw_m * right
        return np.array([c[0], c[1], self.pos_ned_m[2]])

    def _orbit_point(self, center_ned_m: F64, radius_m: float) -> F64:
        """Carrot on a clockwise circle, half a radius ahead of the vehicle's projection."""
        r = self.pos_ned_m[:2] - center_ned_m[:2]
        dist = float(np.hypot(r[0], r[1]))
        angle = math.atan2(float(r[1]), float(r[0])) if dist > 1e-3 else 0.0
        lead = 0.5 if dist < 2.0 * radius_m else 0.0  # rad: fly straight to the circle first
        a = angle + lead
        return np.array([center_ned_m[0] + radius_m * math.cos(a),
                         center_ned_m[1] + radius_m * math.sin(a), center_ned_m[2]])

    def _hold_command(self, center_ned_m: F64, orbit: bool, radius_m: float | None = None
                      ) -> NavCommand:
        if orbit and self.vtol_state != VtolState.MC:
            return self._cmd(self._orbit_point(center_ned_m, radius_m or
                                               self.p.loiter_radius_fw_m))
        return self._cmd(center_ned_m)

    def _horizontal_dist(self, target_ned_m: F64) -> float:
        d = target_ned_m[:2] - self.pos_ned_m[:2]
        return float(np.hypot(d[0], d[1]))

    def _reached(self, target_ned_m: F64, radius_m: float | None = None,
                 leg_start_ned_m: F64 | None = None) -> bool:
        p = self.p
        alt_err = abs(float(target_ned_m[2] - self.pos_ned_m[2]))
        if self.vtol_state == VtolState.MC:
            r = radius_m if radius_m else p.acceptance_radius_mc_m
            return self._horizontal_dist(target_ned_m) <= r and alt_err <= p.alt_acceptance_mc_m
        r = max(radius_m or 0.0, p.acceptance_radius_fw_m)
        if alt_err > p.alt_acceptance_fw_m:
            return False
        if self._horizontal_dist(target_ned_m) <= r:
            return True
        if leg_start_ned_m is not None:
            leg = target_ned_m[:2] - leg_start_ned_m[:2]
            if float(np.hypot(leg[0], leg[1])) > 1.0:
                return float(np.dot(target_ned_m[:2] - self.pos_ned_m[:2], leg)) < 0.0
        return False

    def _land_at(self, target_ned_m: F64) -> NavCommand:
        """Fly to ``target_ned_m``'s horizontal position (transitioning back when near, if in
        FW) and descend there. Uses ``_phase``: GO -> TRANSITION -> APPROACH -> LAND."""
        if self._phase in (_Phase.START, _Phase.GO):
            self._phase = _Phase.GO
            if self.vtol_state == VtolState.MC and self._want_vtol == VtolState.MC:
                self._phase = _Phase.TRANSITION
            elif self._horizontal_dist(target_ned_m) <= self.p.back_transition_dist_m:
                self._phase = _Phase.TRANSITION
            else:
                return self._cmd(target_ned_m)
        if self._phase == _Phase.TRANSITION:
            self._want_vtol = VtolState.MC
            if self.vtol_state != VtolState.MC:
                return self._cmd(np.array([self.pos_ned_m[0], self.pos_ned_m[1],
                                           target_ned_m[2]]))
            self._approach_d_m = float(self.pos_ned_m[2])
            self._phase = _Phase.APPROACH
        if self._phase == _Phase.APPROACH:
            if self._horizontal_dist(target_ned_m) > self.p.acceptance_radius_mc_m:
                return self._cmd(np.array([target_ned_m[0], target_ned_m[1],
                                           self._approach_d_m]))
            self._phase = _Phase.LAND
        return self._cmd(np.array([target_ned_m[0], target_ned_m[1], 0.0]), land=True)

    # ------------------------------------------------------------------ modes
    def _mode_command(self, dt_s: float) -> NavCommand:
        mode = self.mode
        sticks = self._sticks
        manual_climb = mode in STICK_MODES and sticks is not None and sticks[2] > 0.0
        if not self.in_air and mode not in (FlightMode.TAKEOFF, FlightMode.MISSION) \
                and not manual_climb:  # Position mode takes off with the throttle stick
            # armed on the ground: keep the rotors idle on the ground
            return self._cmd(np.array([self.pos_ned_m[0], self.pos_ned_m[1], 0.0]), land=True)
        if mode == FlightMode.HOLD:
            return self._hold_command(self._hold_ned_m, self._hold_orbit)
        if mode == FlightMode.POSCTL:
            return self._posctl_command(dt_s)
        if mode == FlightMode.ALTCTL:
            return self._altctl_command(dt_s)
        if mode == FlightMode.TAKEOFF:
            self._want_vtol = VtolState.MC
            if self.in_air and (abs(float(self._target_ned_m[2] - self.pos_ned_m[2]))
                                <= self.p.alt_acceptance_mc_m):
                self._event(Severity.INFO, "Takeoff complete")
                self._set_mode(FlightMode.HOLD)
                self._hold_ned_m = self._target_ned_m.copy()
                self._hold_orbit = False
            return self._cmd(self._target_ned_m)
        if mode == FlightMode.LAND:
            if self._phase == _Phase.START:
                self._phase = _Phase.TRANSITION
                self._hold_ned_m = self.pos_ned_m.copy()
            if self._phase == _Phase.TRANSITION:
                self._want_vtol = VtolState.MC
                if self.vtol_state != VtolState.MC:
                    return self._cmd(self.pos_ned_m)
                self._target_ned_m = self.pos_ned_m.copy()
                self._phase = _Phase.LAND
            return self._cmd(np.array([self._target_ned_m[0], self._target_ned_m[1], 0.0]),
                             land=True)
        if mode == FlightMode.RTL:
            return self._rtl_command()
        return self._mission_command()

    def _rtl_destination(self) -> F64:
        """Home or the closest rally point, whichever is nearer (horizontally)."""
        best, best_d = self.home_ned_m, self._horizontal_dist(self.home_ned_m)
        which = -1
        for i, r in enumerate(self.rally_ned_m):
            d = self._horizontal_dist(r)
            if d < best_d:
                best, best_d, which = r, d, i
        if which >= 0:
            self._event(Severity.INFO, f"Return to rally point {which + 1}")
        return np.asarray(best, dtype=float)

    def _rtl_command(self) -> NavCommand:
        p = self.p
        home = self.home_ned_m
        alt_d = min(float(self.pos_ned_m[2]) if self._phase == _Phase.START
                    else float(self._hold_ned_m[2]), float(home[2]) - p.rtl_return_alt_m)
        if self._phase == _Phase.START:
            self._rtl_dest = self._rtl_destination()
            self._hold_ned_m = np.array([self.pos_ned_m[0], self.pos_ned_m[1], alt_d])
            self._phase = _Phase.CLIMB if self.vtol_state == VtolState.MC else _Phase.GO
        if self._phase == _Phase.CLIMB:
            if abs(float(self.pos_ned_m[2]) - alt_d) > p.alt_acceptance_mc_m:
                return self._cmd(self._hold_ned_m)
            self._phase = _Phase.GO
        dest = self._rtl_dest
        target = np.array([dest[0], dest[1], alt_d])
        if self._phase == _Phase.GO and self.vtol_state != VtolState.MC:
            if self._horizontal_dist(target) > p.back_transition_dist_m:
                return self._cmd(target)
        if self._phase == _Phase.GO:
            self._phase = _Phase.TRANSITION
        return self._land_at(target)

    def _next_nav_target(self) -> F64 | None:
        for item in self.mission[self.mission_index + 1:]:
            if item.command in NAV_COMMANDS:
                return self._item_ned(item)
        return None

    def _advance(self) -> None:
        self._reached_items.append(self.mission_index)
        self._leg_start_ned_m = self.pos_ned_m.copy()
        self.mission_index += 1
        self._phase = _Phase.START
        self._phase_t_s = self.t_s
        if self.mission_index >= len(self.mission):
            self._event(Severity.INFO, "Mission finished")

    def _mission_command(self) -> NavCommand:
        # Items that complete at once (DO commands) are consumed in the same tick; the bound
        # keeps a pathological mission from looping forever.
        for _ in range(len(self.mission) + 1):
            if self.mission_index >= len(self.mission):
                if self.in_air:
                    self._set_mode(FlightMode.HOLD)
                    self._hold_here()
                    return self._hold_command(self._hold_ned_m, self._hold_orbit)
                return self._cmd(np.array([self.pos_ned_m[0], self.pos_ned_m[1], 0.0]),
                                 land=True)
            cmd = self._item_command(self.mission[self.mission_index])
            if cmd is not None:
                return cmd
        return self._cmd(self.pos_ned_m)

    def _item_command(self, item: MissionItem) -> NavCommand | None:
        """NavCommand for the current item, or None when it completed this tick."""
        p = self.p
        c = item.command
        if c == MavCmd.DO_CHANGE_SPEED:
            if item.param2 > 0:
                self._airspeed_m_s = float(item.param2)
            elif item.param2 == -2:
                self._airspeed_m_s = None
            self._advance()
            return None
        if c in NO_OP_COMMANDS:
            self._advance()
            return None
        if c == MavCmd.DO_VTOL_TRANSITION:
            self._want_vtol = VtolState(int(item.param1))
            if self.vtol_state == self._want_vtol:
                self._advance()
                return None
            if self._phase == _Phase.START:
                self._phase = _Phase.TRANSITION
                nxt = self._next_nav_target()
                if nxt is None or self._want_vtol == VtolState.MC:
                    v = self.vel_ned_m_s[:2]
                    sp = float(np.hypot(v[0], v[1]))
                    ahead = v / sp * 1000.0 if sp > 1.0 else np.array([1000.0, 0.0])
                    nxt = np.array([self.pos_ned_m[0] + ahead[0], self.pos_ned_m[1] + ahead[1],
                                    self.pos_ned_m[2]])
                    if self._want_vtol == VtolState.MC:
                        nxt = self.pos_ned_m.copy()
                self._target_ned_m = nxt
            return self._cmd(self._target_ned_m)
        if c == MavCmd.NAV_RETURN_TO_LAUNCH:  # the RTL sequence, inside the mission
            return self._rtl_command()
        target = self._item_ned(item)
        if self._phase == _Phase.START:
            self._target_ned_m = target
            self._phase_t_s = self.t_s
            self._phase = _Phase.CLIMB if c in (MavCmd.NAV_TAKEOFF,
                                                MavCmd.NAV_VTOL_TAKEOFF) else _Phase.GO
            self._takeoff_xy = self.pos_ned_m[:2].copy()
            if c in (MavCmd.NAV_LAND, MavCmd.NAV_VTOL_LAND):
                self._phase = _Phase.GO
                self._hold_ned_m = self.pos_ned_m.copy()
            if c == MavCmd.NAV_LAND and self.vtol_state != VtolState.MC:
                # PX4 lands a FW vehicle after a back transition where it is
                self._phase = _Phase.TRANSITION
        target = self._target_ned_m
        if c in (MavCmd.NAV_TAKEOFF, MavCmd.NAV_VTOL_TAKEOFF):
            climb_to = np.array([self._takeoff_xy[0], self._takeoff_xy[1], target[2]])
            if self._phase == _Phase.CLIMB:
                self._want_vtol = VtolState.MC
                if self.in_air and abs(float(target[2] - self.pos_ned_m[2])) \
                        <= p.alt_acceptance_mc_m:
                    if c == MavCmd.NAV_TAKEOFF:
                        self._advance()
                        return None
                    self._phase = _Phase.TRANSITION
                else:
                    return self._cmd(climb_to)
            # VTOL take-off: transition towards the item's location, done once in FW
            self._want_vtol = VtolState.FW
            if self.vtol_state == VtolState.FW:
                self._advance()
                return None
            far = target if self._horizontal_dist(target) > 1.0 else climb_to
            return self._cmd(far)
        if c in (MavCmd.NAV_LAND, MavCmd.NAV_VTOL_LAND):
            if self.landed_state == LandedState.ON_GROUND and self._phase == _Phase.LAND:
                self._advance()
                return None
            return self._land_at(target)
        # waypoint and loiters
        if self._phase == _Phase.GO:
            radius = item.param2 if c == MavCmd.NAV_WAYPOINT and item.param2 > 0 else None
            leg = self._leg_start_ned_m if c == MavCmd.NAV_WAYPOINT else None
            if not self._reached(target, radius, leg):
                return self._cmd(target)
            self._phase = _Phase.HOLD
            self._phase_t_s = self.t_s
            if c == MavCmd.NAV_WAYPOINT and (item.param1 <= 0 or self.vtol_state != VtolState.MC):
                self._advance()
                return None
        hold_s = item.param1 if c in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME) else math.inf
        if c == MavCmd.NAV_LOITER_UNLIM:
            hold_s = math.inf
        if self.t_s - self._phase_t_s >= hold_s:
            self._advance()
            return None
        radius_m = abs(item.param3) if c != MavCmd.NAV_WAYPOINT and item.param3 else None
        return self._hold_command(target, orbit=True, radius_m=radius_m)

    # ------------------------------------------------------------------ parameters
    def replace_params(self, **changes: float) -> None:
        """Change settings in flight (the parameter protocol's setter); raises ValueError for
        an unknown name."""
        self.p = dataclasses.replace(self.p, **changes)  # type: ignore[arg-type]
