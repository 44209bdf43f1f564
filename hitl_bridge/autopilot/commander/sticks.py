"""Manual control: MANUAL_CONTROL's sticks and the Position and Altitude modes they fly."""

from __future__ import annotations

import math

import numpy as np

from hitl_bridge.autopilot.commander.base import CommanderBase
from hitl_bridge.autopilot.commander.types import (
    STICK_MODES,
    FlightMode,
    Severity,
)
from hitl_bridge.autopilot.guidance import NavCommand, VtolState
from hitl_bridge.core.rotations import wrap_pi


class ManualControl(CommanderBase):
    """The sticks (deadzone, loss) and the commands of Position and Altitude modes."""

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
