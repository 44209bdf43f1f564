"""The one land detector (hitl_bridge.autopilot.commander.land_detector): its ground-contact
stage lands after ``hold_s`` of low, level, light-thrust multicopter flight and takes off at
once above ``takeoff_height_m``; its confirmation stage times how long the vehicle has looked
landed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hitl_bridge.autopilot.commander.land_detector import (
    GroundContact,
    LandDetectorParams,
    LandingConfirmation,
)
from hitl_bridge.autopilot.guidance import VtolState
from hitl_bridge.core.constants import G0_M_S2

MASS_KG = 12.0
WEIGHT_N = MASS_KG * G0_M_S2
DT_S = 0.01


def ticks_to_land(det: GroundContact, thrust_n: float, vtol: VtolState = VtolState.MC,
                  height_m: float = 0.3, vel_down_m_s: float = 0.0, max_ticks: int = 1000
                  ) -> int | None:
    for k in range(1, max_ticks + 1):
        if det.update(height_m, vel_down_m_s, thrust_n, vtol):
            return k
    return None


def test_ground_contact_needs_hold_s_of_low_thrust_near_the_ground() -> None:
    p = LandDetectorParams()
    det = GroundContact(p, DT_S, WEIGHT_N)
    det.reset(False)
    light = 0.69 * WEIGHT_N  # below max_thrust_fraction (0.7) of the weight
    assert ticks_to_land(det, light) == math.ceil(p.hold_s / DT_S)
    # hovering (thrust = weight), sinking, high or in fixed-wing flight never lands
    for kw in ({"thrust_n": WEIGHT_N}, {"thrust_n": light, "vel_down_m_s": 0.5},
               {"thrust_n": light, "height_m": p.max_height_m + 0.1},
               {"thrust_n": light, "vtol": VtolState.FW}):
        det.reset(False)
        assert ticks_to_land(det, **kw) is None, kw  # type: ignore[arg-type]


def test_ground_contact_timer_restarts_when_a_condition_breaks() -> None:
    p = LandDetectorParams()
    det = GroundContact(p, DT_S, WEIGHT_N)
    det.reset(False)
    light = 0.5 * WEIGHT_N
    n = math.ceil(p.hold_s / DT_S)
    assert ticks_to_land(det, light, max_ticks=n - 1) is None
    assert not det.update(0.3, 0.0, WEIGHT_N, VtolState.MC)  # a thrust burst: start again
    assert ticks_to_land(det, light) == n


def test_ground_contact_takes_off_above_takeoff_height_at_once() -> None:
    p = LandDetectorParams()
    det = GroundContact(p, DT_S, WEIGHT_N)
    det.reset(True)
    assert det.update(p.takeoff_height_m - 0.01, -2.0, WEIGHT_N, VtolState.MC)
    assert not det.update(p.takeoff_height_m + 0.01, -2.0, WEIGHT_N, VtolState.MC)


def test_landing_confirmation_times_the_landed_look() -> None:
    conf = LandingConfirmation()
    still, moving = np.zeros(3), np.array([2.0, 0.0, 0.0])
    limits = (0.5, 0.3)
    assert conf.update(10.0, moving, True, False, True, *limits) == 0.0  # contact counts
    assert conf.update(10.7, moving, True, False, True, *limits) == pytest.approx(0.7)
    assert conf.update(10.8, moving, False, True, True, *limits) is None  # moving: not landed
    # stopped counts only while a descent is commanded, or disarmed
    assert conf.update(11.0, still, False, False, True, *limits) is None
    assert conf.update(11.0, still, False, True, True, *limits) == 0.0
    assert conf.update(12.5, still, False, False, False, *limits) == pytest.approx(1.5)
    assert conf.update(12.6, np.array([0.0, 0.0, 0.4]), False, True, True, *limits) is None
