"""The commander's state and mode/arming state machine: requests, events, building blocks.

:class:`CommanderBase` holds everything the commander knows (``__init__``), queues its events,
answers the state queries, and carries out the requests that change the mode or the arming
(arm, disarm, take-off, transition, land, return, hold, reposition) and the commands every mode
is built from (hold a point, orbit, land at a point, return). The jobs built on it are
:mod:`.protection` (battery and geofence failsafes), :mod:`.sticks` (Position and Altitude
modes), :mod:`.mission_flight` (the uploaded mission) and :mod:`.commander` (the tick).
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
    BatteryLevel,
    CommanderParams,
    FlightMode,
    GeoPoint,
    LandedState,
    MissionItem,
    Severity,
)
from hitl_bridge.autopilot.guidance import NavCommand, VtolState

# the commander's events keep the logger name they had before the split
log = logging.getLogger("hitl_bridge.autopilot.commander.commander")

F64 = NDArray[np.float64]


class Phase(enum.Enum):
    """Sub-steps inside a mode or a mission item."""

    START = "start"
    CLIMB = "climb"
    GO = "go"
    TRANSITION = "transition"
    APPROACH = "approach"
    HOLD = "hold"
    LAND = "land"


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class CommanderBase:
    """The commander's state, events, requests and building blocks (module doc)."""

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
        self._phase = Phase.START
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
            self._phase = Phase.START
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
        self._phase = Phase.START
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
        if self._phase in (Phase.START, Phase.GO):
            self._phase = Phase.GO
            if self.vtol_state == VtolState.MC and self._want_vtol == VtolState.MC:
                self._phase = Phase.TRANSITION
            elif self._horizontal_dist(target_ned_m) <= self.p.back_transition_dist_m:
                self._phase = Phase.TRANSITION
            else:
                return self._cmd(target_ned_m)
        if self._phase == Phase.TRANSITION:
            self._want_vtol = VtolState.MC
            if self.vtol_state != VtolState.MC:
                return self._cmd(np.array([self.pos_ned_m[0], self.pos_ned_m[1],
                                           target_ned_m[2]]))
            self._approach_d_m = float(self.pos_ned_m[2])
            self._phase = Phase.APPROACH
        if self._phase == Phase.APPROACH:
            if self._horizontal_dist(target_ned_m) > self.p.acceptance_radius_mc_m:
                return self._cmd(np.array([target_ned_m[0], target_ned_m[1],
                                           self._approach_d_m]))
            self._phase = Phase.LAND
        return self._cmd(np.array([target_ned_m[0], target_ned_m[1], 0.0]), land=True)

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
        alt_d = min(float(self.pos_ned_m[2]) if self._phase == Phase.START
                    else float(self._hold_ned_m[2]), float(home[2]) - p.rtl_return_alt_m)
        if self._phase == Phase.START:
            self._rtl_dest = self._rtl_destination()
            self._hold_ned_m = np.array([self.pos_ned_m[0], self.pos_ned_m[1], alt_d])
            self._phase = Phase.CLIMB if self.vtol_state == VtolState.MC else Phase.GO
        if self._phase == Phase.CLIMB:
            if abs(float(self.pos_ned_m[2]) - alt_d) > p.alt_acceptance_mc_m:
                return self._cmd(self._hold_ned_m)
            self._phase = Phase.GO
        dest = self._rtl_dest
        target = np.array([dest[0], dest[1], alt_d])
        if self._phase == Phase.GO and self.vtol_state != VtolState.MC:
            if self._horizontal_dist(target) > p.back_transition_dist_m:
                return self._cmd(target)
        if self._phase == Phase.GO:
            self._phase = Phase.TRANSITION
        return self._land_at(target)

    def replace_params(self, **changes: float) -> None:
        """Change settings in flight (the parameter protocol's setter); raises ValueError for
        an unknown name."""
        self.p = dataclasses.replace(self.p, **changes)  # type: ignore[arg-type]
