"""Test double for the plant plus the guidance: a kinematic point mass that obeys NavCommands.

Not a flight model. It stands in for "the vehicle" wherever a test needs something that flies
the commander's commands with the right qualitative behaviour: MC position/velocity tracking
with speed and acceleration limits, transitions that end at PX4-like airspeeds (18 m/s forward,
8 m/s back), FW flight at constant airspeed with a bank-limited turn rate, and a ground.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.guidance import NavCommand, VtolState

F64 = NDArray[np.float64]
G = 9.80665


class PointMassVehicleDouble:
    """Kinematic stand-in; ``step(cmd)`` advances ``dt_s``. ``cmd is None``: motors off."""

    def __init__(self, dt_s: float = 0.05) -> None:
        self.dt_s = dt_s
        self.t_s = 0.0
        self.pos_ned_m = np.zeros(3)
        self.vel_ned_m_s = np.zeros(3)
        self.vtol = VtolState.MC
        self.heading_rad = 0.0
        self.max_h_speed = 8.0
        self.accel = 4.0

    @property
    def landed(self) -> bool:
        return bool(self.pos_ned_m[2] >= -0.02 and abs(self.vel_ned_m_s[2]) < 0.2)

    @property
    def speed(self) -> float:
        return float(np.hypot(self.vel_ned_m_s[0], self.vel_ned_m_s[1]))

    def _vtol_logic(self, want: VtolState) -> None:
        s = self.vtol
        if s == VtolState.MC and want == VtolState.FW:
            self.vtol = VtolState.TRANSITION_FW
        elif s == VtolState.TRANSITION_FW:
            if want == VtolState.MC:
                self.vtol = VtolState.TRANSITION_MC
            elif self.speed >= 18.0:
                self.vtol = VtolState.FW
        elif s == VtolState.FW and want == VtolState.MC:
            self.vtol = VtolState.TRANSITION_MC
        elif s == VtolState.TRANSITION_MC and self.speed < 8.0:
            self.vtol = VtolState.MC

    def step(self, cmd: NavCommand | None) -> None:
        dt = self.dt_s
        self.t_s += dt
        v = self.vel_ned_m_s
        if cmd is None:
            v[:2] *= 0.0 if self.landed else 1.0
            v[2] = min(v[2] + G * dt, 10.0)
        else:
            self._vtol_logic(cmd.vtol)
            s = self.vtol
            if s == VtolState.MC:
                if cmd.vel_ned_m_s is not None:
                    vsp = np.array(cmd.vel_ned_m_s[:2], dtype=float)
                else:
                    vsp = 0.8 * (cmd.pos_ned_m[:2] - self.pos_ned_m[:2])
                sp = float(np.hypot(vsp[0], vsp[1]))
                if sp > self.max_h_speed:
                    vsp *= self.max_h_speed / sp
                dv = vsp - v[:2]
                n = float(np.hypot(dv[0], dv[1]))
                lim = self.accel * dt
                v[:2] += dv if n <= lim else dv * lim / n
                vz_sp = 1.0 if cmd.land else float(np.clip(1.0 * (cmd.pos_ned_m[2]
                                                                  - self.pos_ned_m[2]), -4, 2.5))
                v[2] += float(np.clip(vz_sp - v[2], -self.accel * dt, self.accel * dt))
            else:
                if self.speed > 1.0:
                    self.heading_rad = math.atan2(v[1], v[0])
                if s == VtolState.FW:
                    speed = cmd.airspeed_m_s or 21.0
                    d = cmd.pos_ned_m[:2] - self.pos_ned_m[:2]
                    chi_d = math.atan2(d[1], d[0])
                    err = (chi_d - self.heading_rad + math.pi) % (2 * math.pi) - math.pi
                    rate_max = G * math.tan(math.radians(30.0)) / speed
                    self.heading_rad += float(np.clip(err, -rate_max * dt, rate_max * dt))
                    vz = float(np.clip(0.5 * (cmd.pos_ned_m[2] - self.pos_ned_m[2]), -3, 3))
                elif s == VtolState.TRANSITION_FW:
                    speed = self.speed + 3.0 * dt
                    vz = 0.0
                else:
                    speed = max(self.speed - 3.0 * dt, 0.0)
                    vz = 0.0
                v[0] = speed * math.cos(self.heading_rad)
                v[1] = speed * math.sin(self.heading_rad)
                v[2] = vz
        self.pos_ned_m += v * dt
        if self.pos_ned_m[2] > 0.0:  # the ground
            self.pos_ned_m[2] = 0.0
            v[2] = 0.0
            v[:2] = 0.0
