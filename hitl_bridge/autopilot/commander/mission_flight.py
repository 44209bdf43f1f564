"""Mission flight: validating and storing the uploaded mission, and flying it item by item."""

from __future__ import annotations

import math

import numpy as np

from hitl_bridge.autopilot.commander.base import F64, CommanderBase, Phase
from hitl_bridge.autopilot.commander.types import (
    GLOBAL_FRAMES,
    NAV_COMMANDS,
    NO_OP_COMMANDS,
    RELATIVE_FRAMES,
    SUPPORTED_COMMANDS,
    FlightMode,
    LandedState,
    MavCmd,
    MissionItem,
    MissionItemError,
    Severity,
)
from hitl_bridge.autopilot.guidance import NavCommand, VtolState


class MissionFlight(CommanderBase):
    """The mission: item checks, upload, current item, and the command of each item."""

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
        self._phase = Phase.START
        if self.mode == FlightMode.MISSION and not items:
            self.hold()
        return None

    def set_mission_current(self, index: int) -> tuple[bool, str]:
        if not 0 <= index < len(self.mission):
            return False, "Mission item out of range"
        self.mission_index = index
        self._phase = Phase.START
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

    def _next_nav_target(self) -> F64 | None:
        for item in self.mission[self.mission_index + 1:]:
            if item.command in NAV_COMMANDS:
                return self._item_ned(item)
        return None

    def _advance(self) -> None:
        self._reached_items.append(self.mission_index)
        self._leg_start_ned_m = self.pos_ned_m.copy()
        self.mission_index += 1
        self._phase = Phase.START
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
            if self._phase == Phase.START:
                self._phase = Phase.TRANSITION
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
        if self._phase == Phase.START:
            self._target_ned_m = target
            self._phase_t_s = self.t_s
            self._phase = Phase.CLIMB if c in (MavCmd.NAV_TAKEOFF,
                                                MavCmd.NAV_VTOL_TAKEOFF) else Phase.GO
            self._takeoff_xy = self.pos_ned_m[:2].copy()
            if c in (MavCmd.NAV_LAND, MavCmd.NAV_VTOL_LAND):
                self._phase = Phase.GO
                self._hold_ned_m = self.pos_ned_m.copy()
            if c == MavCmd.NAV_LAND and self.vtol_state != VtolState.MC:
                # PX4 lands a FW vehicle after a back transition where it is
                self._phase = Phase.TRANSITION
        target = self._target_ned_m
        if c in (MavCmd.NAV_TAKEOFF, MavCmd.NAV_VTOL_TAKEOFF):
            climb_to = np.array([self._takeoff_xy[0], self._takeoff_xy[1], target[2]])
            if self._phase == Phase.CLIMB:
                self._want_vtol = VtolState.MC
                if self.in_air and abs(float(target[2] - self.pos_ned_m[2])) \
                        <= p.alt_acceptance_mc_m:
                    if c == MavCmd.NAV_TAKEOFF:
                        self._advance()
                        return None
                    self._phase = Phase.TRANSITION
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
            if self.landed_state == LandedState.ON_GROUND and self._phase == Phase.LAND:
                self._advance()
                return None
            return self._land_at(target)
        # waypoint and loiters
        if self._phase == Phase.GO:
            radius = item.param2 if c == MavCmd.NAV_WAYPOINT and item.param2 > 0 else None
            leg = self._leg_start_ned_m if c == MavCmd.NAV_WAYPOINT else None
            if not self._reached(target, radius, leg):
                return self._cmd(target)
            self._phase = Phase.HOLD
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
