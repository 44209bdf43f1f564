"""The real MAVSDK (PyPI ``mavsdk`` 4.x, the native binding) flies the stand-in in loopback.

A MAVSDK script written for PX4 SITL: connect, read telemetry, arm, take off, transition,
fly a four-waypoint mission uploaded with ``mission_raw``, transition back, land, disarm. At
each stage the vehicle's TRUE state comes from the plant (``GroundStationRun.snapshot``), not
from the telemetry MAVSDK reports. The simulation runs as fast as it can (several times real
time); heartbeats and telemetry follow the wall clock.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from net_helpers import free_udp_port, wait_for

mavsdk = pytest.importorskip("mavsdk")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402
from mavsdk.plugins.telemetry import VtolState as MavsdkVtol  # noqa: E402

from hitl_bridge.autopilot.commander.commander import GeoPoint  # noqa: E402
from hitl_bridge.autopilot.guidance import VtolState  # noqa: E402
from hitl_bridge.experiments.ground_station import GroundStationRun, Snapshot, fly_ground_station  # noqa: E402
from hitl_bridge.experiments.runfiles import read_csv  # noqa: E402
from hitl_bridge.experiments.scenario import load_scenario  # noqa: E402

pytestmark = pytest.mark.network

ROOT = Path(__file__).resolve().parents[2]
TAKEOFF_ALT_M = 30.0
MISSION_ALT_M = 50.0
ACCEPTANCE_M = 40.0  # NAV_ACC_RAD, the commander's FW acceptance radius




def _mavsdk_listening() -> tuple[Any, int]:
    """A MAVSDK ground station already bound to its UDP port, before any vehicle starts: a
    port found free and bound later can be taken in between on a loaded machine (the kernel
    hands it to another socket), so the bind comes first and a taken port is tried again."""
    from mavsdk import ConnectionResult

    for _ in range(20):
        port = free_udp_port()
        ms = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        result = ms.add_any_connection(f"udpin://0.0.0.0:{port}")
        if result == ConnectionResult.SUCCESS:
            return ms, port
        ms.destroy()
        assert result == ConnectionResult.BIND_ERROR, result
    raise AssertionError("no free UDP port for MAVSDK in 20 tries")


def _start_standin(tmp_path: Path, port: int) -> tuple[GroundStationRun, threading.Thread]:
    """The ground-station scenario as fast as it runs, in a thread, sending to UDP ``port``."""
    sc = load_scenario(ROOT / "configs/scenarios/ground_station.yaml")
    h = GroundStationRun()
    th = threading.Thread(target=lambda: fly_ground_station(
        sc, tmp_path / "run", links=[f"udpout://127.0.0.1:{port}"], speed_factor=None,
        handle=h), daemon=True)
    th.start()
    assert h.ready.wait(600)  # a cold numba cache compiles first: minutes on a slow machine
    wait_for("the first plant snapshot", lambda: h.snapshot is not None, 300)
    return h, th




def test_mavsdk_script_flies_the_standin(tmp_path: Path) -> None:
    ms, port = _mavsdk_listening()
    try:
        h, th = _start_standin(tmp_path, port)
    except BaseException:
        ms.destroy()
        raise
    try:
        leg = _fly_with_mavsdk(ms, h)
    finally:
        h.stop_event.set()
        th.join(30)
        ms.destroy()
    assert not th.is_alive()
    assert (tmp_path / "run" / "summary.json").exists()
    _check_mission_leg(tmp_path / "run" / "log.csv", leg)


def _check_mission_leg(log_csv: Path, leg: dict[str, Any]) -> None:
    """The square mission from the true state logged at the control rate (the snapshots a
    test thread can sample are tens of milliseconds of wall time apart, metres of flight at
    the speed-up this runs at, so the closest approach is judged from the run's own log)."""
    log = read_csv(log_csv)
    t = log["t_s"]
    w = (t >= leg["t0_s"]) & (t <= leg["t1_s"])
    assert int(w.sum()) > 100 * (leg["t1_s"] - leg["t0_s"])  # the control rate, not snapshots
    for i, (n, e) in enumerate(leg["corners"]):
        d = float(np.min(np.hypot(log["north_m"][w] - n, log["east_m"][w] - e)))
        assert d < ACCEPTANCE_M, f"waypoint {i} missed by {d:.1f} m"
    # stayed in fixed-wing flight all along (the paper's transition end is 18 m/s)
    assert float(np.min(log["airspeed_m_s"][w])) > 18.0


def _snap(h: GroundStationRun) -> Snapshot:
    s = h.snapshot
    assert s is not None
    return s


def _fly_with_mavsdk(ms: Any, h: GroundStationRun) -> dict[str, Any]:
    """Fly the whole script; returns the square mission's corners and sim-time window."""
    system = ms.first_autopilot(10.0)
    assert system is not None
    tel, act, mis = Telemetry(system), Action(system), MissionRaw(system)
    assert h.run is not None
    home = h.run.sim.home
    origin = GeoPoint(home.lat_deg, home.lon_deg, home.alt_msl_m)

    # --- telemetry against the plant (on the ground, at rest: no timing skew)
    # each telemetry stream arrives on its own (MAVSDK reports NaN until it has)
    wait_for("battery, position and attitude telemetry",
             lambda: math.isfinite(tel.battery().voltage_v)
             and math.isfinite(tel.position().latitude_deg)
             and math.isfinite(tel.attitude_euler().roll_deg), 60)
    s = _snap(h)
    pos = tel.position()
    lat, lon, alt = origin.from_ned(s.pos_ned_m)
    # 1e-6 deg ~ 0.1 m: degE7 quantization plus float32 on the HIL link
    assert abs(pos.latitude_deg - lat) < 1e-6 and abs(pos.longitude_deg - lon) < 1e-6
    assert abs(pos.absolute_altitude_m - alt) < 0.05
    att = tel.attitude_euler()
    assert abs(att.roll_deg - math.degrees(s.euler_rad[0])) < 0.5
    assert abs(att.pitch_deg - math.degrees(s.euler_rad[1])) < 0.5
    assert tel.flight_mode() == FlightMode.HOLD
    assert tel.vtol_state() == MavsdkVtol.MC
    bat = tel.battery()
    # 12S LiPo, full: 12 x 4.2 V minus the sag of the base load (V within 2 %)
    assert 48.0 < bat.voltage_v < 50.5
    assert bat.remaining_percent == pytest.approx(100.0 * s.battery_remaining, abs=1.0)
    assert not s.armed and s.on_ground

    # --- arm and take off (MIS_TAKEOFF_ALT through MAVSDK's set_takeoff_altitude)
    act.set_takeoff_altitude(TAKEOFF_ALT_M)
    home_d = float(_snap(h).pos_ned_m[2])
    act.arm()
    wait_for("armed", lambda: tel.armed(), 30)
    act.takeoff()
    wait_for("take-off done (Hold)", lambda: tel.flight_mode() == FlightMode.HOLD
          and home_d - float(_snap(h).pos_ned_m[2]) > TAKEOFF_ALT_M - 1.5, 300)
    time.sleep(0.5)
    rel = home_d - float(_snap(h).pos_ned_m[2])
    assert abs(rel - TAKEOFF_ALT_M) < 1.5  # NAV_MC_ALT_RAD 1 m plus the hold's settling
    assert _snap(h).armed and not _snap(h).on_ground

    # --- forward transition
    act.transition_to_fixedwing()
    wait_for("FW", lambda: _snap(h).vtol_state == VtolState.FW, 300)
    wait_for("FW reported", lambda: tel.vtol_state() == MavsdkVtol.FW, 30)
    assert _snap(h).airspeed_m_s > 18.0  # the paper's transition end, true airspeed

    # --- a four-waypoint mission, a 500 m square ahead, at 50 m above home
    s = _snap(h)
    n0, e0 = float(s.pos_ned_m[0]), float(s.pos_ned_m[1])
    corners = [(n0 + 500.0, e0), (n0 + 500.0, e0 + 500.0), (n0, e0 + 500.0), (n0, e0)]
    items = []
    for i, (n, e) in enumerate(corners):
        la, lo, _ = origin.from_ned(np.array([n, e, 0.0]))
        items.append(MissionItem(seq=i, frame=6, command=16, current=int(i == 0),
                                 autocontinue=1, param1=0.0, param2=0.0, param3=0.0,
                                 param4=float("nan"), x=round(la * 1e7), y=round(lo * 1e7),
                                 z=MISSION_ALT_M, mission_type=0))
    mis.upload_mission(items)
    cm = h.gcs.commander if h.gcs is not None else None
    assert cm is not None and len(cm.mission) == 4
    mis.start_mission()
    t0_s = _snap(h).time_s
    wait_for("Mission mode", lambda: tel.flight_mode() == FlightMode.MISSION, 30)
    wait_for("mission finished", lambda: cm.mission_index >= 4, 600)
    s = _snap(h)
    t1_s = s.time_s
    assert abs((home_d - float(s.pos_ned_m[2])) - MISSION_ALT_M) < 10.0  # NAV_FW_ALT_RAD

    # --- back transition, land, auto-disarm
    act.transition_to_multicopter()
    wait_for("MC", lambda: _snap(h).vtol_state == VtolState.MC, 300)
    assert _snap(h).airspeed_m_s < 8.0 + 2.0  # back transition ends below 8 m/s
    act.land()
    wait_for("landed and disarmed", lambda: _snap(h).on_ground and not _snap(h).armed, 300)
    wait_for("disarm reported", lambda: not tel.armed(), 30)
    s = _snap(h)
    assert float(np.hypot(s.vel_ned_m_s[0], s.vel_ned_m_s[1])) < 0.5
    return {"corners": corners, "t0_s": t0_s, "t1_s": t1_s}


def test_mavsdk_manual_control_flies_position_mode(tmp_path: Path) -> None:
    """MAVSDK's ManualControl plugin (what a joystick script uses): sticks at 20 Hz of wall
    time, Position mode, full pitch forward flies along the heading at MPC_VEL_MANUAL; centred
    sticks stop and hold; sticks that stop coming put the vehicle in Hold."""
    from mavsdk.plugins.manual_control import ManualControl

    ms, port = _mavsdk_listening()
    h, th = _start_standin(tmp_path, port)
    sticks = [0.0, 0.0, 0.5, 0.0]
    sending = threading.Event()
    done = threading.Event()
    try:
        system = ms.first_autopilot(10.0)
        assert system is not None
        tel, act, man = Telemetry(system), Action(system), ManualControl(system)

        def pilot() -> None:
            while not done.is_set():
                if sending.is_set():
                    man.set_manual_control_input(*sticks)
                time.sleep(0.05)

        stick_thread = threading.Thread(target=pilot, daemon=True)
        stick_thread.start()
        wait_for("battery telemetry", lambda: math.isfinite(tel.battery().voltage_v), 60)
        act.set_takeoff_altitude(15.0)
        act.arm()
        act.takeoff()
        wait_for("take-off done", lambda: tel.flight_mode() == FlightMode.HOLD
              and -float(_snap(h).pos_ned_m[2]) > 13.5, 300)
        sending.set()
        time.sleep(0.3)  # MAVSDK: input must be flowing before the mode switch
        man.start_position_control()
        wait_for("Position mode", lambda: tel.flight_mode() == FlightMode.POSCTL, 30)
        sticks[0] = 1.0  # full pitch forward
        wait_for("5 m/s along the heading",
              lambda: float(np.hypot(*_snap(h).vel_ned_m_s[:2])) > 4.8, 120)
        s = _snap(h)
        course = math.atan2(s.vel_ned_m_s[1], s.vel_ned_m_s[0])
        err = (course - float(s.euler_rad[2]) + math.pi) % (2 * math.pi) - math.pi
        assert abs(err) < math.radians(5.0)  # body-frame stick: forward is the nose
        assert float(np.hypot(*s.vel_ned_m_s[:2])) < 5.0 + 0.5  # MPC_VEL_MANUAL
        sticks[0] = 0.0
        wait_for("stopped", lambda: float(np.hypot(*_snap(h).vel_ned_m_s[:2])) < 0.2, 120)
        p0, t0 = _snap(h).pos_ned_m.copy(), _snap(h).time_s
        wait_for("5 s of sim time", lambda: _snap(h).time_s > t0 + 5.0, 60)
        assert float(np.hypot(*(_snap(h).pos_ned_m[:2] - p0[:2]))) < 0.5  # holds
        sending.clear()  # the joystick goes quiet: Hold after MANUAL_CONTROL_LOSS_S
        wait_for("Hold after manual control loss", lambda: tel.flight_mode() == FlightMode.HOLD,
              60)
        assert h.gcs is not None and h.gcs.server.counters.manual_control_lost == 1
        # (how many arrived depends on how fast the simulation ran: not a count to assert)
        assert h.gcs.server.counters.manual_control_in > 0
    finally:
        done.set()
        h.stop_event.set()
        th.join(30)
        ms.destroy()
    assert not th.is_alive()


def test_mavsdk_geofence_upload_download_clear(tmp_path: Path) -> None:
    """MAVSDK's Geofence plugin: a polygon inclusion fence and an exclusion circle go up, come
    back down unchanged (to degE7), are enforced by the commander, and clear."""
    from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, Point, Polygon

    ms, port = _mavsdk_listening()
    h, th = _start_standin(tmp_path, port)
    try:
        system = ms.first_autopilot(10.0)
        assert system is not None
        gf = Geofence(system)
        assert h.run is not None
        home = h.run.sim.home
        origin = GeoPoint(home.lat_deg, home.lon_deg, home.alt_msl_m)

        def point(n: float, e: float) -> Any:
            la, lo, _ = origin.from_ned(np.array([n, e, 0.0]))
            return Point(la, lo)

        square = [point(150, 150), point(150, -150), point(-150, -150), point(-150, 150)]
        hole = Circle(point(0, 100), 25.0, FenceType.EXCLUSION)
        gf.upload_geofence(GeofenceData([Polygon(square, FenceType.INCLUSION)], [hole]))
        assert h.gcs is not None
        fence = h.gcs.commander.fence
        assert len(fence.areas) == 2
        assert fence.inside(0.0, 0.0) and not fence.inside(0.0, 100.0)
        assert not fence.inside(151.0, 0.0) and fence.inside(149.0, 0.0)
        back = gf.download_geofence()
        assert len(back.polygons) == 1 and len(back.circles) == 1
        got = back.polygons[0].points
        assert [(round(p.latitude_deg * 1e7), round(p.longitude_deg * 1e7)) for p in got] == [
            (round(p.latitude_deg * 1e7), round(p.longitude_deg * 1e7)) for p in square]
        assert back.circles[0].radius == pytest.approx(25.0)
        assert back.circles[0].fence_type == FenceType.EXCLUSION
        gf.clear_geofence()
        wait_for("fence cleared", lambda: h.gcs is not None and h.gcs.commander.fence.empty, 30)
    finally:
        h.stop_event.set()
        th.join(30)
        ms.destroy()
    assert not th.is_alive()
