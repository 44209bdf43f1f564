"""What a commander reads each control tick: :class:`CommanderInputs`, built by its caller."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.guidance import VtolState

F64 = NDArray[np.float64]


class CommanderInputs(NamedTuple):
    """One tick's inputs of a commander (:meth:`Commander.step`), all from the same tick.

    Positions are NED metres from the simulation's origin. The arrays are the caller's: a
    commander that keeps one copies it. Immutable; a NamedTuple rather than a frozen
    dataclass because one is built every control tick (1.0 µs against 2.0 µs here).
    """

    t_s: float  #: simulation time, s
    pos_ned_m: F64  #: (3,) estimated position, NED m
    vel_ned_m_s: F64  #: (3,) estimated velocity, NED m/s
    vtol_state: VtolState  #: the guidance's current VTOL state
    landed: bool  #: ground contact as the autopilot's land detector sees it
    #: the estimator's yaw, rad (the heading Position mode's sticks turn from)
    heading_rad: float = 0.0
    #: the estimate may be armed on (attitude, heading and position aligned): a pre-arm check
    estimator_valid: bool = False
    #: the battery's remaining fraction 0..1 as last reported (None: unknown, no battery
    #: failsafe)
    battery_remaining: float | None = None
