"""The scripted-flight ground station (hitl_bridge.experiments.scripted_flight) against the
stand-in's ground-station server: the client PX4's SITL tests and the PX4 mission use, proven
here without PX4 on the same protocol (heartbeat, SET_MESSAGE_INTERVAL, the mission upload,
DO_SET_MODE, arming, EXTENDED_SYS_STATE, GLOBAL_POSITION_INT), over an in-memory link: the
protocol, not the socket (the UDP client is PX4's, tested with PX4)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from net_helpers import memory_url
from numpy.testing import assert_allclose
from point_mass_double import PointMassVehicleDouble
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.autopilot.commander.commander import (
    Commander,
    CommanderParams,
    FlightMode,
    GeoPoint,
)
from hitl_bridge.autopilot.commander.inputs import CommanderInputs
from hitl_bridge.experiments.scripted_flight import GroundStationClient
from hitl_bridge.mavlink.param_store import ParamStore
from hitl_bridge.standin.gcs import GcsServer, VehicleView, view_from_state

ORIGIN = GeoPoint(47.397742, 8.545594, 488.0)
M = mavlink2


class Vehicle:
    """The stand-in's commander and server over a kinematic double, ticking 20 ms of sim time
    every ~2 ms of wall time in a thread."""

    def __init__(self, url: str) -> None:
        self.veh = PointMassVehicleDouble(dt_s=0.02)
        self.cmdr = Commander(CommanderParams(disarm_preflight_s=0.0), ORIGIN)
        self.server = GcsServer([url], self._view(), self.cmdr, ParamStore())
        self.max_north_m = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _view(self) -> VehicleView:
        v = self.veh
        return view_from_state(self.cmdr, v.t_s, v.pos_ned_m, v.vel_ned_m_s,
                               np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), v.speed)

    def _run(self) -> None:
        while not self._stop.is_set():
            v = self.veh
            cmd = self.cmdr.step(CommanderInputs(v.t_s, v.pos_ned_m, v.vel_ned_m_s, v.vtol,
                                                 v.landed, estimator_valid=True))
            v.step(cmd)
            self.max_north_m = max(self.max_north_m, float(v.pos_ned_m[0]))
            self.server.vehicle = self._view()
            self.server.poll(time.monotonic())
            time.sleep(0.002)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.server.close()


def test_client_flies_an_uploaded_mission_on_the_standin() -> None:
    url = memory_url("scripted-flight")
    gcs = GroundStationClient(0, 1, error=AssertionError, stage_timeout_s=30.0, link=url)
    vehicle = Vehicle(url)
    try:
        gcs.wait("the heartbeat", lambda: gcs.hb is not None)
        assert gcs.hb.autopilot == M.MAV_AUTOPILOT_PX4 and gcs.armed is False
        for mid in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            assert gcs.stream(mid, 50_000) == M.MAV_RESULT_ACCEPTED
        assert gcs.stream(M.MAVLINK_MSG_ID_HEARTBEAT, 50_000) == M.MAV_RESULT_DENIED  # 1 Hz
        gcs.wait("the position", lambda: gcs.lat_lon is not None and gcs.vtol is not None)
        assert gcs.lat_lon is not None
        lat, lon = gcs.lat_lon
        assert_allclose([lat, lon], [ORIGIN.lat_deg, ORIGIN.lon_deg], rtol=0, atol=1e-7)  # degE7
        north_lat, _, _ = ORIGIN.from_ned(np.array([40.0, 0.0, 0.0]))
        nan = float("nan")
        wp = (round(north_lat * 1e7), round(lon * 1e7))
        gcs.upload([(M.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, nan), 0, 0, 10.0),
                    (M.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, nan), *wp, 10.0),
                    (M.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, nan), *wp, 0.0)])
        assert len(vehicle.cmdr.mission) == 3
        mission = FlightMode.MISSION
        gcs.until_accepted("Mission mode", M.MAV_CMD_DO_SET_MODE,
                           M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mission.px4_main, mission.px4_sub)
        gcs.until_accepted("arm", M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.wait("armed", lambda: gcs.armed is True)
        t_arm = gcs.t_ms
        gcs.wait("the lift-off", lambda: gcs.landed not in (None, M.MAV_LANDED_STATE_ON_GROUND))
        gcs.wait("10 m", lambda: gcs.alt_m > 9.0)
        gcs.wait("landed and disarmed", lambda: gcs.landed == M.MAV_LANDED_STATE_ON_GROUND
                 and gcs.armed is False, 60.0)
        # the vehicle time (time_boot_ms) only runs forward, and the flight took sim seconds
        assert gcs.t_ms > t_arm + 5_000
        times = [t for t, _, _ in gcs.vtol_log]
        assert times == sorted(times)
        # it landed at the waypoint 40 m north (the double stops within the acceptance radius)
        assert vehicle.max_north_m == pytest.approx(40.0, abs=3.0)
        assert "Armed" in gcs.texts
    finally:
        vehicle.close()
        gcs.close()


def test_client_times_out_with_the_callers_error() -> None:
    gcs = GroundStationClient(0, 7, error=LookupError, stage_timeout_s=0.3,
                              link=memory_url("nobody"))  # no vehicle at the other end
    try:
        with pytest.raises(LookupError, match="timed out waiting for a heartbeat"):
            gcs.wait("a heartbeat", lambda: gcs.hb is not None)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.05) == -1
    finally:
        gcs.close()
