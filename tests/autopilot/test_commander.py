"""Commander: modes, arming, landing detection, missions, flown by a kinematic test double."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from point_mass_double import PointMassVehicleDouble

from hitl_bridge.autopilot.commander.commander import (
    Commander,
    CommanderParams,
    FlightMode,
    GeoPoint,
    LandedState,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionItemError,
)
from hitl_bridge.autopilot.commander.inputs import CommanderInputs
from hitl_bridge.autopilot.guidance import VtolState

ORIGIN = GeoPoint(47.397742, 8.545594, 488.0)


class Rig:
    """The commander's caller: builds its inputs each tick from a kinematic double and the
    estimator validity, heading and battery the test sets."""

    def __init__(self, **params: float) -> None:
        self.veh = PointMassVehicleDouble(dt_s=0.05)
        self.cmdr = Commander(CommanderParams(**params), ORIGIN)  # type: ignore[arg-type]
        self.estimator_valid = True
        self.heading_rad = 0.0
        self.battery_remaining: float | None = None
        self.tick()

    def tick(self) -> None:
        v = self.veh
        cmd = self.cmdr.step(CommanderInputs(
            v.t_s, v.pos_ned_m, v.vel_ned_m_s, v.vtol, v.landed, heading_rad=self.heading_rad,
            estimator_valid=self.estimator_valid, battery_remaining=self.battery_remaining))
        v.step(cmd)

    def run_until(self, cond: object, max_s: float) -> float:
        assert callable(cond)
        t0 = self.veh.t_s
        while not cond():
            assert self.veh.t_s - t0 < max_s, f"timed out after {max_s} s"
            self.tick()
        return self.veh.t_s - t0

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / self.veh.dt_s)):
            self.tick()


def geo_item(cmd: int, n_m: float, e_m: float, rel_alt_m: float, **kw: Any) -> MissionItem:
    lat, lon, _ = ORIGIN.from_ned(np.array([n_m, e_m, 0.0]))
    return MissionItem(command=cmd, frame=MavFrame.GLOBAL_RELATIVE_ALT_INT,
                       x=round(lat * 1e7), y=round(lon * 1e7), z=rel_alt_m, **kw)


def test_px4_custom_modes() -> None:
    # values from PX4's px4_custom_mode.h; custom_mode = main << 16 | sub << 24
    assert FlightMode.MISSION.custom_mode == (4 << 16) | (4 << 24)
    assert FlightMode.POSCTL.custom_mode == 3 << 16
    assert FlightMode.HOLD.px4_sub == 3 and FlightMode.RTL.px4_sub == 5
    for mode in FlightMode:
        assert FlightMode.from_custom_mode(mode.custom_mode) is mode
    assert FlightMode.from_px4(4, 0) is None  # AUTO needs a sub mode


def test_prearm_checks_and_disarmed_means_no_command() -> None:
    r = Rig()
    r.estimator_valid = False
    r.tick()
    ok, why = r.cmdr.arm()
    assert not ok and "estimator" in why
    assert r.cmdr.step(CommanderInputs(0.1, np.zeros(3), np.zeros(3), VtolState.MC, True)) is None
    r.estimator_valid = True
    r.tick()
    r.cmdr.set_mode(FlightMode.MISSION)  # refused: no mission, mode unchanged
    assert r.cmdr.mode == FlightMode.HOLD
    assert r.cmdr.arm() == (True, "")
    assert r.cmdr.disarm() == (True, "")


def test_takeoff_hold_land_and_auto_disarm() -> None:
    r = Rig()
    assert r.cmdr.arm()[0]
    assert r.cmdr.takeoff(20.0)[0]
    r.run_until(lambda: r.cmdr.mode == FlightMode.HOLD, 30.0)
    assert r.cmdr.landed_state == LandedState.IN_AIR
    # takeoff completes inside the MC altitude acceptance (1 m)
    assert_allclose(-r.veh.pos_ned_m[2], 20.0, atol=1.0)
    ok, why = r.cmdr.disarm()
    assert not ok and "not landed" in why  # no disarm in the air without force
    r.run(5.0)
    assert_allclose(r.veh.pos_ned_m, [0, 0, -20], atol=0.3)  # Hold holds (double settles)
    assert r.cmdr.land()[0]
    r.run_until(lambda: not r.cmdr.armed, 60.0)
    assert r.cmdr.landed_state == LandedState.ON_GROUND  # type: ignore[comparison-overlap]  # changed by the calls above
    assert r.veh.pos_ned_m[2] == 0.0
    assert any("Disarmed after landing" in t for _, t in r.cmdr.pop_events())


def test_preflight_auto_disarm() -> None:
    r = Rig(disarm_preflight_s=3.0)
    assert r.cmdr.arm()[0]
    t = r.run_until(lambda: not r.cmdr.armed, 10.0)
    assert_allclose(t, 3.0, atol=0.1)  # one 50 ms tick of resolution plus the arm tick


def test_transition_fw_loiters_then_rtl_lands_home() -> None:
    r = Rig(rtl_return_alt_m=40.0)
    r.cmdr.arm()
    r.cmdr.takeoff(30.0)
    r.run_until(lambda: r.cmdr.mode == FlightMode.HOLD, 30.0)
    assert r.cmdr.transition(VtolState.FW)[0]
    r.run_until(lambda: r.veh.vtol == VtolState.FW, 30.0)
    r.run(20.0)  # settle on the circle
    center = r.cmdr._hold_ned_m.copy()
    radii = []
    for _ in range(1200):  # one minute of loitering
        r.tick()
        radii.append(float(np.hypot(*(r.veh.pos_ned_m[:2] - center[:2]))))
    # the carrot-on-circle law flies a circle close to the loiter radius (80 m); the double's
    # bank-limited turn radius is 21^2/(g tan 30) = 78 m, so a 15 % band is tight enough to
    # catch a wrong centre or a spiral
    assert 0.85 * 80 < min(radii) and max(radii) < 1.15 * 80
    r.cmdr.reposition(np.array([600.0, 300.0, -35.0]))
    r.run(60.0)
    assert r.cmdr.rtl()[0]
    r.run_until(lambda: not r.cmdr.armed, 300.0)
    # landed at home inside the MC acceptance radius, back in MC
    assert np.hypot(*r.veh.pos_ned_m[:2]) < 2.0
    assert r.veh.vtol == VtolState.MC


def test_vtol_mission_with_transitions() -> None:
    r = Rig()
    items = [
        geo_item(MavCmd.NAV_VTOL_TAKEOFF, 300.0, 0.0, 40.0),
        MissionItem(command=MavCmd.DO_CHANGE_SPEED, frame=MavFrame.MISSION, param1=0,
                    param2=20.0, param3=-1),
        geo_item(MavCmd.NAV_WAYPOINT, 800.0, 0.0, 50.0),
        geo_item(MavCmd.NAV_WAYPOINT, 800.0, 600.0, 50.0),
        geo_item(MavCmd.NAV_WAYPOINT, 0.0, 600.0, 50.0),
        MissionItem(command=MavCmd.IMAGE_START_CAPTURE, frame=MavFrame.MISSION),
        geo_item(MavCmd.NAV_WAYPOINT, -300.0, 300.0, 50.0),
        MissionItem(command=MavCmd.DO_VTOL_TRANSITION, frame=MavFrame.MISSION,
                    param1=float(VtolState.MC)),
        geo_item(MavCmd.NAV_VTOL_LAND, -200.0, 200.0, 0.0),
    ]
    assert r.cmdr.set_mission(items) is None
    assert r.cmdr.set_mode(FlightMode.MISSION)[0]
    assert r.cmdr.arm()[0]
    passed: list[tuple[int, np.ndarray, VtolState]] = []
    t0 = r.veh.t_s
    while r.cmdr.armed:
        r.tick()
        for i in r.cmdr.pop_reached():
            passed.append((i, r.veh.pos_ned_m.copy(), r.veh.vtol))
        assert r.veh.t_s - t0 < 600.0
    assert [i for i, _, _ in passed] == list(range(len(items)))
    wp = {i: pos for i, pos, _ in passed}
    # FW waypoints: reached inside NAV_ACC_RAD (40 m) horizontally and the FW altitude band
    for i, (n, e) in {2: (800, 0), 3: (800, 600), 4: (0, 600), 6: (-300, 300)}.items():
        assert np.hypot(wp[i][0] - n, wp[i][1] - e) <= 40.0 + 21.0 * 0.05
        assert abs(-wp[i][2] - 50.0) <= 10.0
    assert passed[0][2] == VtolState.FW  # VTOL take-off ends in FW
    assert passed[7][2] == VtolState.MC  # transition item waits for MC
    # landed at the VTOL_LAND point inside the MC acceptance radius (2 m)
    assert np.hypot(r.veh.pos_ned_m[0] + 200.0, r.veh.pos_ned_m[1] - 200.0) < 2.0
    assert r.veh.pos_ned_m[2] == 0.0
    assert r.cmdr.mode == FlightMode.HOLD


def test_mc_mission_waypoint_hold_time_and_rtl_item() -> None:
    r = Rig()
    items = [geo_item(MavCmd.NAV_TAKEOFF, 0, 0, 15.0),
             geo_item(MavCmd.NAV_WAYPOINT, 40.0, 0.0, 15.0, param1=5.0),
             MissionItem(command=MavCmd.NAV_RETURN_TO_LAUNCH, frame=MavFrame.MISSION)]
    assert r.cmdr.set_mission(items) is None
    r.cmdr.set_mode(FlightMode.MISSION)
    r.cmdr.arm()
    times: dict[int, float] = {}
    while r.cmdr.armed:
        r.tick()
        for i in r.cmdr.pop_reached():
            times[i] = r.veh.t_s
        assert r.veh.t_s < 300.0
    assert sorted(times) == [0, 1, 2]
    assert np.hypot(*r.veh.pos_ned_m[:2]) < 2.0


@pytest.mark.parametrize(("item", "err"), [
    (MissionItem(command=183), MissionItemError.UNSUPPORTED),  # DO_SET_SERVO
    (MissionItem(command=MavCmd.NAV_WAYPOINT, frame=MavFrame.LOCAL_NED),
     MissionItemError.UNSUPPORTED_FRAME),
    (MissionItem(command=MavCmd.NAV_WAYPOINT, x=950_000_000), MissionItemError.INVALID_PARAM5_X),
    (MissionItem(command=MavCmd.NAV_WAYPOINT, y=-1_900_000_000),
     MissionItemError.INVALID_PARAM6_Y),
    (MissionItem(command=MavCmd.NAV_WAYPOINT, z=math.nan), MissionItemError.INVALID_PARAM7),
    (MissionItem(command=MavCmd.NAV_LOITER_TIME, param1=-1.0), MissionItemError.INVALID_PARAM1),
    (MissionItem(command=MavCmd.DO_VTOL_TRANSITION, param1=7.0),
     MissionItemError.INVALID_PARAM1),
])
def test_invalid_items_refused_and_mission_kept(item: MissionItem, err: MissionItemError) -> None:
    r = Rig()
    good = [geo_item(MavCmd.NAV_TAKEOFF, 0, 0, 10.0)]
    assert r.cmdr.set_mission(good) is None
    assert r.cmdr.validate_item(item) == err
    assert r.cmdr.set_mission([*good, item]) == err
    assert r.cmdr.mission == good


class StickRig(Rig):
    """A Rig whose pilot holds the sticks every tick (x, y, z, r as MANUAL_CONTROL scales
    them: -1..1, throttle 0..1 with 0.5 centre)."""

    sticks = (0.0, 0.0, 0.5, 0.0)

    def tick(self) -> None:
        if hasattr(self, "cmdr"):
            self.heading_rad = self.veh.heading_rad
            self.cmdr.manual_control(*self.sticks)
        super().tick()


def test_position_mode_sticks_fly_body_velocity_yaw_and_climb() -> None:
    r = StickRig()
    assert r.cmdr.arm()[0] and r.cmdr.set_mode(FlightMode.POSCTL)[0]
    assert r.cmdr.mode == FlightMode.POSCTL
    # on the ground the throttle stick up takes off (PX4's Position mode)
    r.sticks = (0.0, 0.0, 1.0, 0.0)
    r.run(4.0)
    assert r.cmdr.landed_state == LandedState.IN_AIR and -r.veh.pos_ned_m[2] > 5.0
    r.sticks = (0.0, 0.0, 0.5, 0.0)
    r.run(3.0)
    alt = -float(r.veh.pos_ned_m[2])
    r.run(5.0)
    assert_allclose(-r.veh.pos_ned_m[2], alt, atol=0.3)  # centred throttle holds altitude
    # full pitch stick forward at heading 0: north at MPC_VEL_MANUAL (5 m/s)
    r.sticks = (1.0, 0.0, 0.5, 0.0)
    r.run(5.0)
    assert_allclose(r.veh.vel_ned_m_s[:2], [5.0, 0.0], atol=0.05)
    # full yaw right for 1.5 s = 90 deg at 60 deg/s; then forward is east
    r.sticks = (0.0, 0.0, 0.5, 1.0)
    r.run(1.5)
    r.sticks = (1.0, 0.0, 0.5, 0.0)
    r.run(5.0)
    assert_allclose(r.veh.vel_ned_m_s[:2], [0.0, 5.0], atol=0.1)
    # half roll stick right (past the 10 % deadzone: (0.5 - 0.1) / 0.9 of 5 m/s) = south
    r.sticks = (0.0, 0.5, 0.5, 0.0)
    r.run(5.0)
    assert_allclose(r.veh.vel_ned_m_s[:2], [-5.0 * 0.4 / 0.9, 0.0], atol=0.1)
    # released: brakes and holds where it stopped (no spring back to an old point)
    r.sticks = (0.0, 0.0, 0.5, 0.0)
    r.run(4.0)
    stop = r.veh.pos_ned_m.copy()
    r.run(5.0)
    assert r.veh.speed < 0.05
    assert np.hypot(*(r.veh.pos_ned_m[:2] - stop[:2])) < 0.2
    # the sticks stop coming: Hold, with a warning for the ground station
    r.cmdr.manual_control_lost()
    assert r.cmdr.mode == FlightMode.HOLD and not r.cmdr.has_manual_control  # type: ignore[comparison-overlap]  # changed by the calls above
    assert any("Manual control lost" in t for _, t in r.cmdr.pop_events())


def test_position_mode_fixed_wing_holds_course_and_turns_with_roll_stick() -> None:
    r = StickRig()
    r.cmdr.arm()
    r.cmdr.takeoff(40.0)
    r.run_until(lambda: r.cmdr.mode == FlightMode.HOLD, 30.0)
    r.cmdr.transition(VtolState.FW)
    r.run_until(lambda: r.veh.vtol == VtolState.FW, 30.0)
    r.run(2.0)
    assert r.cmdr.set_mode(FlightMode.POSCTL)[0]
    r.run(1.0)
    course0 = r.veh.heading_rad
    alt0 = -float(r.veh.pos_ned_m[2])
    r.run(20.0)  # centred sticks: straight and level
    assert abs((r.veh.heading_rad - course0 + math.pi) % (2 * math.pi) - math.pi) < 0.02
    assert abs(-r.veh.pos_ned_m[2] - alt0) < 1.0
    # full roll stick right: the course turns at 12 deg/s (the double turns up to 13.5)
    r.sticks = (0.0, 1.0, 0.5, 0.0)
    h0 = r.veh.heading_rad
    r.run(5.0)
    turned = math.degrees((r.veh.heading_rad - h0) % (2 * math.pi))
    assert 45.0 < turned < 65.0
    # pitch stick back: climbs
    r.sticks = (-1.0, 0.0, 0.5, 0.0)
    alt1 = -float(r.veh.pos_ned_m[2])
    r.run(5.0)
    assert -r.veh.pos_ned_m[2] - alt1 > 8.0


def test_altitude_mode_needs_sticks_and_falls_back_to_hold() -> None:
    cm = Commander(CommanderParams(), ORIGIN)
    ok, why = cm.set_mode(FlightMode.ALTCTL)
    assert not ok and "manual control" in why
    cm.manual_control(0.0, 0.0, 0.5, 0.0)
    assert cm.set_mode(FlightMode.ALTCTL)[0] and cm.mode == FlightMode.ALTCTL
    # PX4's custom mode of ALTCTL: main 2, sub 0
    assert cm.mode.custom_mode == 2 << 16
    cm.manual_control_lost()
    assert cm.mode == FlightMode.HOLD  # type: ignore[comparison-overlap]  # changed by the calls above


def test_battery_failsafe_levels_and_actions() -> None:
    """PX4's levels (BAT_LOW_THR 15 %, BAT_CRIT_THR 7 %, BAT_EMERGEN_THR 5 %): each announced
    once; COM_LOW_BAT_ACT 3 returns at critical and lands at emergency; 0 only warns."""
    from hitl_bridge.core.config import Invalid

    r = Rig(low_bat_action=3)
    r.cmdr.arm()
    r.cmdr.takeoff(30.0)
    r.run_until(lambda: r.cmdr.mode == FlightMode.HOLD, 30.0)
    assert r.cmdr.reposition(np.array([200.0, 0.0, -30.0]))[0]
    r.run(40.0)
    r.cmdr.pop_events()
    r.battery_remaining = 0.5
    r.run(1.0)
    assert r.cmdr.pop_events() == []
    r.battery_remaining = 0.14
    r.run(1.0)
    ev = [t for _, t in r.cmdr.pop_events()]
    assert ev == ["Low battery level: 14% remaining"] and r.cmdr.mode == FlightMode.HOLD
    r.run(1.0)
    assert r.cmdr.pop_events() == []  # once
    r.battery_remaining = 0.07
    r.run(1.0)
    assert r.cmdr.mode == FlightMode.RTL  # type: ignore[comparison-overlap]  # changed by the calls above
    assert any("Critical battery: 7%, returning" in t for _, t in r.cmdr.pop_events())
    r.run(5.0)
    r.battery_remaining = 0.049
    r.run(0.5)
    assert r.cmdr.mode == FlightMode.LAND
    assert any("Emergency battery: 5%, landing" in t for _, t in r.cmdr.pop_events())
    r.run_until(lambda: not r.cmdr.armed, 120.0)
    assert r.veh.pos_ned_m[0] > 100.0  # landed where the emergency struck, not at home
    # warning only (PX4's default action)
    w = Rig()
    w.cmdr.arm()
    w.cmdr.takeoff(20.0)
    w.run_until(lambda: w.cmdr.mode == FlightMode.HOLD, 30.0)
    w.battery_remaining = 0.04
    w.run(1.0)
    assert w.cmdr.mode == FlightMode.HOLD
    assert any("Emergency battery level: 4% remaining" in t for _, t in w.cmdr.pop_events())
    with pytest.raises(Invalid):
        CommanderParams(bat_crit_thr=0.2).validate()  # above BAT_LOW_THR


def test_return_goes_to_the_nearest_of_home_and_the_rally_points() -> None:
    r = Rig()
    r.cmdr.set_rally([np.array([300.0, 0.0, 0.0]), np.array([0.0, -400.0, 0.0])])
    r.cmdr.arm()
    r.cmdr.takeoff(30.0)
    r.run_until(lambda: r.cmdr.mode == FlightMode.HOLD, 30.0)
    assert r.cmdr.reposition(np.array([250.0, 50.0, -30.0]))[0]
    r.run_until(lambda: np.hypot(*(r.veh.pos_ned_m[:2] - [250.0, 50.0])) < 1.0, 120.0)
    r.cmdr.pop_events()
    assert r.cmdr.rtl()[0]
    r.run_until(lambda: not r.cmdr.armed, 300.0)
    # rally point 1 is 71 m away, home 255 m: landed at the rally point (MC acceptance 2 m)
    assert np.hypot(*(r.veh.pos_ned_m[:2] - [300.0, 0.0])) < 2.0
    assert any("Return to rally point 1" in t for _, t in r.cmdr.pop_events())
