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

The class is put together from one module per job: :mod:`.base` (the state, events, the
mode/arming requests and the commands every mode is built from, Return included),
:mod:`.protection` (battery and geofence failsafes, rally points), :mod:`.sticks` (Position
and Altitude modes), :mod:`.mission_flight` (the uploaded mission), :mod:`.land_detector`
(the landing's confirmation) and this module (the tick: ``step``, landed state, auto-disarm,
the mode's command). Its vocabulary (modes, enums, :class:`GeoPoint`, :class:`MissionItem`,
:class:`CommanderParams`) is :mod:`.types`, re-exported here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.commander.base import Phase
from hitl_bridge.autopilot.commander.inputs import CommanderInputs
from hitl_bridge.autopilot.commander.mission_flight import MissionFlight
from hitl_bridge.autopilot.commander.protection import Protections
from hitl_bridge.autopilot.commander.sticks import ManualControl
from hitl_bridge.autopilot.commander.types import (
    STICK_MODES,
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

F64 = NDArray[np.float64]

__all__ = ["BatteryLevel", "Commander", "CommanderInputs", "CommanderParams", "FlightMode",
           "GeoPoint", "LandedState", "MavCmd", "MavFrame", "MissionItem",
           "MissionItemError", "Severity"]


class Commander(ManualControl, Protections, MissionFlight):
    """Flight modes, arming, landing detection, missions. ``step`` once per control tick.

    Methods that a ground station calls return ``(ok, reason)``; ``reason`` is a short
    user-facing text (PX4-like, for a STATUSTEXT) when ``ok`` is False. Events for the ground
    station (mode changes, arming, mission progress) queue up in :meth:`pop_events`; reached
    mission items in :meth:`pop_reached`.

    Everything it reads of the vehicle comes through :meth:`step`'s
    :class:`CommanderInputs`; :attr:`inputs` is the last tick's.
    """

    # ------------------------------------------------------------------ mode requests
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
            if self._phase == Phase.START:
                self._phase = Phase.TRANSITION
                self._hold_ned_m = self.pos_ned_m.copy()
            if self._phase == Phase.TRANSITION:
                self._want_vtol = VtolState.MC
                if self.vtol_state != VtolState.MC:
                    return self._cmd(self.pos_ned_m)
                self._target_ned_m = self.pos_ned_m.copy()
                self._phase = Phase.LAND
            return self._cmd(np.array([self._target_ned_m[0], self._target_ned_m[1], 0.0]),
                             land=True)
        if mode == FlightMode.RTL:
            return self._rtl_command()
        return self._mission_command()
