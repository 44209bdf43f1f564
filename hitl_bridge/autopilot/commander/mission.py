"""The paper's full mission (Section 4.2) as a sequencer of navigation commands.

RW take-off and climb to 150 m, hover, forward transition, FW cruise at 21 m/s and 150 m with
φ_d = 10 sin(π/10 (t − 78)) deg from t = 78 s, backward transition, RW descent and landing.

The paper gives the cruise airspeed, the transition airspeeds, the altitude and the roll
program; it does not give the phase times. Choices, chosen so the mission lasts about the
paper's 270 s (Table 6: ISE / RMSE^2): transition forward at t = 70 s (the climb at 4 m/s
ends near 40 s, leaving time to settle), back at t = 178 s (five full periods of the roll
program end there, so φ_d returns to zero), land when the vehicle has stopped.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.guidance import NavCommand, VtolState
from hitl_bridge.core.config import num

F64 = NDArray[np.float64]


class MissionPhase(enum.Enum):
    TAKEOFF = "takeoff"
    HOVER = "hover"
    TRANSITION_FW = "transition_fw"
    CRUISE = "cruise"
    TRANSITION_MC = "transition_mc"
    BRAKE = "brake"
    LAND = "land"
    DONE = "done"


@dataclass(frozen=True, kw_only=True)
class PaperMissionParams:
    altitude_m: float = num(150.0, gt=0)
    cruise_airspeed_m_s: float = num(21.0, gt=0)
    forward_transition_time_s: float = num(70.0, ge=0)
    back_transition_time_s: float = num(178.0, gt=0)
    roll_program_start_s: float = num(78.0, ge=0)
    roll_program_amplitude_deg: float = num(10.0, ge=0, le=45)
    roll_program_angular_frequency_rad_s: float = num(math.pi / 10, gt=0)
    #: heading flown in FW (north)
    heading_deg: float = num(0.0, ge=-180, le=360)
    #: brake phase ends when the ground speed is below this
    stop_speed_m_s: float = num(0.5, gt=0)


class PaperMission:
    """Produces a :class:`NavCommand` each control tick from time and the estimated state."""

    def __init__(self, params: PaperMissionParams):
        self.p = params
        self.reset()

    def reset(self) -> None:
        self.phase = MissionPhase.TAKEOFF
        self.phase_log: list[tuple[MissionPhase, float]] = [(MissionPhase.TAKEOFF, 0.0)]
        self._hold = np.zeros(3)
        self._cmd = NavCommand()

    def _go(self, phase: MissionPhase, t_s: float) -> None:
        self.phase = phase
        self.phase_log.append((phase, t_s))

    @property
    def done(self) -> bool:
        return self.phase == MissionPhase.DONE

    def roll_program_rad(self, t_s: float) -> float:
        """φ_d = 10 sin(π/10 (t − 78)) deg from t = 78 s, zero before (paper Section 4.2)."""
        p = self.p
        if t_s < p.roll_program_start_s:
            return 0.0
        return math.radians(p.roll_program_amplitude_deg) * math.sin(
            p.roll_program_angular_frequency_rad_s * (t_s - p.roll_program_start_s)
        )

    def step(self, t_s: float, pos_ned_m: F64, vel_ned_m_s: F64, vtol: VtolState,
             landed: bool) -> NavCommand:
        p = self.p
        cmd = self._cmd
        alt = -float(pos_ned_m[2])
        cmd.roll_program_rad = None
        cmd.land = False
        cmd.vel_ned_m_s = None
        if self.phase == MissionPhase.TAKEOFF:
            cmd.vtol = VtolState.MC
            cmd.pos_ned_m = np.array([0.0, 0.0, -p.altitude_m])
            if abs(alt - p.altitude_m) < 1.0:
                self._go(MissionPhase.HOVER, t_s)
        if self.phase == MissionPhase.HOVER and t_s >= p.forward_transition_time_s:
            self._go(MissionPhase.TRANSITION_FW, t_s)
        if self.phase in (MissionPhase.TRANSITION_FW, MissionPhase.CRUISE):
            psi = math.radians(p.heading_deg)
            far = pos_ned_m[:2] + 5000.0 * np.array([math.cos(psi), math.sin(psi)])
            cmd.vtol = VtolState.FW
            cmd.airspeed_m_s = p.cruise_airspeed_m_s
            cmd.pos_ned_m = np.array([far[0], far[1], -p.altitude_m])
            if self.phase == MissionPhase.TRANSITION_FW and vtol == VtolState.FW:
                self._go(MissionPhase.CRUISE, t_s)
            if self.phase == MissionPhase.CRUISE:
                cmd.roll_program_rad = self.roll_program_rad(t_s)
                if t_s >= p.back_transition_time_s:
                    self._go(MissionPhase.TRANSITION_MC, t_s)
        if self.phase == MissionPhase.TRANSITION_MC:
            cmd.vtol = VtolState.MC
            cmd.pos_ned_m = np.array([pos_ned_m[0], pos_ned_m[1], -p.altitude_m])
            if vtol == VtolState.MC:
                self._go(MissionPhase.BRAKE, t_s)
        if self.phase == MissionPhase.BRAKE:
            cmd.vel_ned_m_s = np.zeros(3)
            cmd.pos_ned_m = np.array([pos_ned_m[0], pos_ned_m[1], -p.altitude_m])
            if float(np.hypot(vel_ned_m_s[0], vel_ned_m_s[1])) < p.stop_speed_m_s:
                self._hold = np.array([pos_ned_m[0], pos_ned_m[1], 0.0])
                self._go(MissionPhase.LAND, t_s)
        if self.phase == MissionPhase.LAND:
            cmd.pos_ned_m = self._hold.copy()
            cmd.land = True
            if landed:
                self._go(MissionPhase.DONE, t_s)
        if self.phase == MissionPhase.DONE:
            cmd.pos_ned_m = self._hold.copy()
            cmd.land = True
        return cmd
