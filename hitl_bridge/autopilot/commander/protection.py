"""The commander's protections: the battery failsafe (BAT_*_THR, COM_LOW_BAT_ACT) and the geofence
(GF_ACTION, GF_MAX_HOR/VER_DIST, the uploaded fence), and the rally points Return may go to.
"""

from __future__ import annotations

import math

import numpy as np

from hitl_bridge.autopilot.commander.base import F64, CommanderBase
from hitl_bridge.autopilot.commander.geofence import Geofence
from hitl_bridge.autopilot.commander.types import (
    BatteryLevel,
    FlightMode,
    Severity,
)


class Protections(CommanderBase):
    """Battery levels, geofence breaches and their actions; the rally points."""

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
