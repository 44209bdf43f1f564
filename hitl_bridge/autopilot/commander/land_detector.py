"""The land detector: ground contact (in the autopilot) and its confirmation (in the commander).

One detector in two stages, as PX4's land detector feeds its commander:

1. :class:`GroundContact` runs in the autopilot every control tick on the estimate and the
   guidance's lift thrust: low (below ``max_height_m`` above home), not climbing or sinking
   (``max_vertical_speed_m_s``), lift thrust below ``max_thrust_fraction`` of the weight, in
   multicopter flight, all for ``hold_s``: on the ground. It is in the air again at once above
   ``takeoff_height_m``. Its answer keeps the attitude law from winding up against the ground,
   tells the guidance it is on the ground and is the ``landed`` of
   :class:`~hitl_bridge.autopilot.commander.inputs.CommanderInputs`.
2. :class:`LandingConfirmation` runs in the commander on that ground contact and the estimated
   velocity: ground contact, or a vehicle that has stopped moving (horizontal and vertical
   speed below the commander's limits) while a descent is commanded or while disarmed; the
   commander declares the landing once it has held for ``land_detect_time_s``
   (:class:`~hitl_bridge.autopilot.commander.commander.CommanderParams`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.guidance import VtolState
from hitl_bridge.core.config import num

F64 = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class LandDetectorParams:
    """``land_detector`` of ``kind: autopilot``: the ground-contact stage."""

    #: height above home below which the vehicle may be landed, m: the CG rests 0.26 m up, and
    #: the baro/GPS height estimate drifts by tenths of a metre over a flight (0.45 m after
    #: the HITL-like mission, which a 0.6 m limit never let land); PX4's land detector uses no
    #: absolute height at all, the low thrust and zero climb rate decide
    max_height_m: float = num(2.0, gt=0)
    max_vertical_speed_m_s: float = num(0.3, gt=0)
    #: lift-rotor thrust below this fraction of the weight counts as "not flying"
    max_thrust_fraction: float = num(0.7, gt=0, le=1.2)
    #: conditions must hold this long, s
    hold_s: float = num(1.0, ge=0)
    #: height above which the vehicle counts as airborne at once, m
    takeoff_height_m: float = num(1.0, gt=0)


class GroundContact:
    """Stage 1 (module doc): ground contact from the estimate and the lift thrust, updated once
    per control tick of ``dt_s``; ``weight_n`` is the vehicle's weight (N)."""

    def __init__(self, params: LandDetectorParams, dt_s: float, weight_n: float) -> None:
        self.p = params
        self.dt_s = dt_s
        self.weight_n = weight_n
        self.reset(True)

    def reset(self, landed: bool) -> None:
        self.landed = landed
        self._timer_s = 0.0

    def update(self, height_m: float, vel_down_m_s: float, thrust_rw_n: float,
               vtol_state: VtolState) -> bool:
        """One tick: ``height_m`` above home (up +), ``vel_down_m_s`` (NED, down +), the lift
        thrust asked for (N) and the VTOL state. Returns whether the vehicle is on the ground."""
        p = self.p
        if self.landed:
            if height_m > p.takeoff_height_m:
                self.landed = False
                self._timer_s = 0.0
            return self.landed
        low = (height_m < p.max_height_m and abs(vel_down_m_s) < p.max_vertical_speed_m_s
               and thrust_rw_n < p.max_thrust_fraction * self.weight_n
               and vtol_state == VtolState.MC)
        self._timer_s = self._timer_s + self.dt_s if low else 0.0
        if self._timer_s >= p.hold_s:
            self.landed = True
        return self.landed


class LandingConfirmation:
    """Stage 2 (module doc): how long the vehicle has looked landed, on the commander's clock."""

    def __init__(self) -> None:
        self._since_s: float | None = None

    def update(self, t_s: float, vel_ned_m_s: F64, contact: bool, descending: bool,
               armed: bool, max_horizontal_speed_m_s: float,
               max_vertical_speed_m_s: float) -> float | None:
        """The time (s) the vehicle has looked landed at ``t_s`` (0 on the first tick), None if
        it does not: ground ``contact`` (stage 1), or stopped (``vel_ned_m_s`` (3,) NED m/s
        below the speed limits, m/s) while ``descending`` is commanded or while not
        ``armed``."""
        v = vel_ned_m_s
        still = (float(np.hypot(v[0], v[1])) < max_horizontal_speed_m_s
                 and abs(float(v[2])) < max_vertical_speed_m_s)
        maybe = contact or (descending and still)
        if not armed:
            maybe = maybe or still
        if not maybe:
            self._since_s = None
            return None
        if self._since_s is None:
            self._since_s = t_s
        return t_s - self._since_s
