"""Ground-station server against a pymavlink ground station over an in-memory link (the
protocol, not the socket: the same bytes a UDP link carries, without a port to find).

The vehicle behind the server is the Commander flying the kinematic test double
(tests/point_mass_double.py); the real autopilot replaces both later.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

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
    MavCmd,
    MavFrame,
)
from hitl_bridge.autopilot.commander.inputs import CommanderInputs
from hitl_bridge.autopilot.guidance import GuidanceParams
from hitl_bridge.mavlink.mav import MAV_TYPE_VTOL_FIXEDROTOR
from hitl_bridge.mavlink.param_store import ParamStore, ParamType
from hitl_bridge.mavlink.transport import open_transport
from hitl_bridge.standin.gcs import (
    CAPABILITIES,
    GcsServer,
    commander_params,
    signing_timestamp,
    view_from_state,
)

ORIGIN = GeoPoint(47.397742, 8.545594, 488.0)
M = mavlink2


@dataclasses.dataclass
class GuidanceHolder:
    """Stands in for the autopilot object that owns the guidance parameters."""

    p: GuidanceParams = dataclasses.field(default_factory=GuidanceParams)


class Bench:
    """Server + commander + kinematic double; ``pump()`` = one 20 ms sim tick and a poll.
    ``link``: the ground stations' end of the server's in-memory link."""

    def __init__(self, key: bytes | Path | None = None) -> None:
        url = memory_url("gcs-bench")
        self.veh = PointMassVehicleDouble(dt_s=0.02)
        # no preflight auto-disarm: the bench runs many times faster than real time, so a
        # test waiting on the wall clock would see COM_DISARM_PRFLT fire
        self.cmdr = Commander(CommanderParams(disarm_preflight_s=0.0), ORIGIN)
        self.estimator_valid = True  #: the commander's input each tick
        self.store = ParamStore()
        commander_params(self.store, self.cmdr)
        self.guid = GuidanceHolder()
        for i, f in enumerate(dataclasses.fields(GuidanceParams)):
            self.store.add_field(f"GD_{i:02d}", self.guid, "p", f.name)
        self.int_value = 3
        self.store.add("HB_TEST_INT", lambda: float(self.int_value),
                       lambda v: setattr(self, "int_value", int(v)), ptype=ParamType.INT32,
                       min_value=-10, max_value=100)
        self.server = GcsServer([url], self._view(), self.cmdr, self.store, signing_key=key)
        # the other end; its 1 MiB buffer holds ~50 s of the ~20 kB/s QGroundControl streams,
        # more than a test pumps without reading
        self.link = open_transport(url)

    def _view(self) -> Any:
        v = self.veh
        q = np.array([math.cos(v.heading_rad / 2), 0.0, 0.0, math.sin(v.heading_rad / 2)])
        return view_from_state(self.cmdr, v.t_s, v.pos_ned_m, v.vel_ned_m_s, q, np.zeros(3),
                               v.speed, battery_voltage_v=16.2, battery_current_a=12.5,
                               battery_remaining_pct=87.0, servo_output_us=(1500,) * 8)

    def inputs(self) -> CommanderInputs:
        """The commander's inputs this tick (the double's state, the estimator validity)."""
        v = self.veh
        return CommanderInputs(v.t_s, v.pos_ned_m, v.vel_ned_m_s, v.vtol, v.landed,
                               estimator_valid=self.estimator_valid)

    def pump(self) -> None:
        cmd = self.cmdr.step(self.inputs())
        self.veh.step(cmd)
        self.server.vehicle = self._view()
        self.server.poll(time.monotonic())

    def close(self) -> None:
        self.server.close()
        self.link.close()


class GroundStation:
    """A pymavlink ground station on the bench's link (several may share it)."""

    def __init__(self, bench: Bench, key: bytes | None = None, sysid: int = 255,
                 compid: int = 190) -> None:
        self.bench = bench
        self.mav = M.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = signing_timestamp(time.time())
        self.inbox: list[Any] = []

    def drain(self) -> None:
        while data := self.bench.link.recv(0.0):
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    self.inbox.append(m)

    def send(self, msg: Any, **kw: Any) -> bytes:
        buf: bytes = msg.pack(self.mav, **kw)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.send_raw(buf)
        return buf

    def send_raw(self, buf: bytes) -> None:
        self.bench.link.send(buf)

    def wait(self, mtype: str, cond: Callable[[Any], bool] | None = None,
             timeout_s: float = 2.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while True:
            self.bench.pump()
            self.drain()
            for i, m in enumerate(self.inbox):
                if m.get_type() == mtype and (cond is None or cond(m)):
                    del self.inbox[i]
                    return m
            if time.monotonic() > deadline:
                return None
            time.sleep(0.0005)

    def forget(self, mtype: str) -> None:
        """Drop queued messages of a type (e.g. heartbeats showing a mode already left)."""
        self.inbox = [m for m in self.inbox if m.get_type() != mtype]

    def command(self, cmd: int, *params: float, timeout_s: float = 1.0) -> Any:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout_s)

    def command_int(self, cmd: int, frame: int, p: list[float], x: int, y: int, z: float,
                    timeout_s: float = 1.0) -> Any:
        p = [*p, *([0.0] * (4 - len(p)))]
        self.send(M.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, *p, x, y, z))
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout_s)


@pytest.fixture
def bench() -> Iterator[Bench]:
    b = Bench()
    yield b
    b.close()


def decode_param(m: Any) -> float:
    if m.param_type == ParamType.INT32:
        import struct
        return float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
    return float(m.param_value)


# ----------------------------------------------------------------------------- identity
def test_qgc_connect_sequence_within_2_s(bench: Bench) -> None:
    gcs = GroundStation(bench)
    hb = gcs.wait("HEARTBEAT")
    assert hb is not None
    # QGC creates a vehicle only for compid 1 with a vehicle type (PROTOCOL.md)
    assert hb.get_srcComponent() == 1 and hb.get_srcSystem() == 1
    assert hb.type == MAV_TYPE_VTOL_FIXEDROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == FlightMode.HOLD.custom_mode == (4 << 16) | (3 << 24)
    t0 = time.monotonic()
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    av = gcs.wait("AUTOPILOT_VERSION")
    assert av.capabilities == CAPABILITIES
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
        assert av.capabilities & cap
    gcs.send(M.MAVLink_param_request_list_message(1, 1))
    n = len(bench.store)
    got: dict[int, Any] = {}
    while len(got) < n:
        m = gcs.wait("PARAM_VALUE", timeout_s=2.0)
        assert m is not None, f"got {len(got)} of {n} parameters"
        assert m.param_count == n
        got[m.param_index] = m
    for i, m in got.items():
        assert m.param_id == bench.store.param(i).name
        # float32 on the wire: relative 1e-7 is float32's resolution
        assert_allclose(decode_param(m), bench.store.get(m.param_id), rtol=1e-7)
    for mtype in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                  M.MAV_MISSION_TYPE_RALLY):
        gcs.send(M.MAVLink_mission_request_list_message(1, 1, mtype))
        cnt = gcs.wait("MISSION_COUNT", lambda m, t=mtype: bool(m.mission_type == t))  # type: ignore[misc]
        assert cnt is not None and cnt.count == 0
        gcs.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, mtype))
    elapsed = time.monotonic() - t0
    # the requirement: the whole sequence inside 2 s of wall time (QGC's patience)
    assert elapsed < 2.0


# ----------------------------------------------------------------------------- commands
def test_arm_disarm_and_refusals(bench: Bench) -> None:
    gcs = GroundStation(bench)
    bench.estimator_valid = False
    ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert gcs.wait("STATUSTEXT", lambda m: "estimator" in m.text) is not None
    bench.estimator_valid = True
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    hb = gcs.wait("HEARTBEAT", lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and bench.cmdr.armed
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("HEARTBEAT",
                    lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 7).result == M.MAV_RESULT_DENIED


@pytest.mark.parametrize("cmd", [M.MAV_CMD_DO_SET_SERVO, M.MAV_CMD_PREFLIGHT_CALIBRATION,
                                 31000, 65535])
def test_unsupported_command_nacked(bench: Bench, cmd: int) -> None:
    gcs = GroundStation(bench)
    t0 = time.monotonic()
    ack = gcs.command(cmd, 1, 2, 3)
    assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
    # MAVSDK retries after 0.5 s without an ACK: ours is the first thing it hears
    assert time.monotonic() - t0 < 0.5
    ack = gcs.command_int(cmd, M.MAV_FRAME_GLOBAL_INT, [1.0], 0, 0, 0.0)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    assert bench.server.counters.commands_unsupported == 2


def test_takeoff_transition_telemetry_and_rates(bench: Bench) -> None:
    gcs = GroundStation(bench)
    for mid in (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_SYS_STATUS):
        ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 50_000)  # 20 Hz
        assert ack.result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    home = gcs.wait("HOME_POSITION")
    # home is where the vehicle armed: the origin (1e-7 deg is the wire resolution)
    assert_allclose([home.latitude * 1e-7, home.longitude * 1e-7],
                    [ORIGIN.lat_deg, ORIGIN.lon_deg], atol=1.5e-7)
    # NAV_TAKEOFF param7 is AMSL (MAVSDK sends home + relative): 15 m above home
    ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                      home.altitude / 1000 + 15.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    hb = gcs.wait("HEARTBEAT", lambda m: m.custom_mode == FlightMode.TAKEOFF.custom_mode)
    assert hb is not None
    gp = gcs.wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 14_000, timeout_s=10.0)
    assert gp is not None
    ess = gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR,
                   timeout_s=3.0)
    assert ess is not None and ess.vtol_state == M.MAV_VTOL_STATE_MC
    gcs.forget("HEARTBEAT")
    gcs.wait("HEARTBEAT", lambda m: m.custom_mode == FlightMode.HOLD.custom_mode, 10.0)
    # within the MC altitude acceptance (1 m) of 15 m after takeoff completes
    assert_allclose(bench.cmdr.home_ned_m[2] - bench.veh.pos_ned_m[2], 15.0, atol=1.0)
    ack = gcs.command(M.MAV_CMD_DO_VTOL_TRANSITION, M.MAV_VTOL_STATE_FW)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ess = gcs.wait("EXTENDED_SYS_STATE", lambda m: m.vtol_state == M.MAV_VTOL_STATE_FW, 10.0)
    assert ess is not None
    gcs.inbox.clear()
    vfr = gcs.wait("VFR_HUD")
    assert vfr.airspeed > 18.0  # the double's transition ends at 18 m/s
    for name in ("SYS_STATUS", "ATTITUDE", "ATTITUDE_QUATERNION",
                 "LOCAL_POSITION_NED", "GPS_RAW_INT", "ALTITUDE", "SERVO_OUTPUT_RAW",
                 "MISSION_CURRENT"):
        assert gcs.wait(name, timeout_s=3.0) is not None, name
    gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_BATTERY_STATUS)
    bs = gcs.wait("BATTERY_STATUS")
    assert bs.voltages[0] == 16200 and bs.battery_remaining == 87
    # rates: set, read back, disable; unknown message and heartbeat refused
    ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
    mi = gcs.wait("MESSAGE_INTERVAL")
    assert mi.message_id == M.MAVLINK_MSG_ID_ATTITUDE and mi.interval_us == 20000
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000).result == \
        M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, -1).result == M.MAV_RESULT_DENIED
    ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.inbox.clear()
    assert gcs.wait("ATTITUDE", timeout_s=0.3) is None
    # reposition (COMMAND_INT, relative altitude) puts the vehicle in Hold around the point
    lat, lon, _ = ORIGIN.from_ned(np.array([500.0, 200.0, 0.0]))
    ack = gcs.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                          [-1, 1, 0, math.nan], round(lat * 1e7), round(lon * 1e7), 25.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    # the NED target from the wire's degE7 (1e-7 deg ~ 1 cm) and 25 m above home
    assert_allclose(bench.cmdr._hold_ned_m,
                    [500.0, 200.0, bench.cmdr.home_ned_m[2] - 25.0], atol=0.05)
    ack = gcs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("HEARTBEAT", lambda m: m.custom_mode == FlightMode.RTL.custom_mode)


def test_set_mode_and_land(bench: Bench) -> None:
    gcs = GroundStation(bench)
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, custom, 1, 0).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, custom, 3, 0).result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("HEARTBEAT", lambda m: m.custom_mode == 3 << 16) is not None
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.forget("HEARTBEAT")
    gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert gcs.wait("HEARTBEAT", lambda m: m.custom_mode == FlightMode.HOLD.custom_mode, 10.0)
    assert bench.cmdr.in_air
    assert gcs.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    hb = gcs.wait("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 20.0)
    assert hb is not None  # auto-disarm after landing
    assert bench.veh.pos_ned_m[2] == 0.0


# ----------------------------------------------------------------------------- parameters
def test_param_set_in_range_out_of_range_unknown(bench: Bench) -> None:
    gcs = GroundStation(bench)
    gcs.wait("HEARTBEAT")
    name = "MIS_TAKEOFF_ALT"
    gcs.send(M.MAVLink_param_set_message(1, 1, name.encode(), 25.0, M.MAV_PARAM_TYPE_REAL32))
    pv = gcs.wait("PARAM_VALUE", lambda m: m.param_id == name)
    assert pv.param_value == 25.0 and bench.cmdr.p.takeoff_alt_m == 25.0
    # takeoff_alt_m is num(gt=0): 0 is refused and the old value echoed
    gcs.send(M.MAVLink_param_set_message(1, 1, name.encode(), 0.0, M.MAV_PARAM_TYPE_REAL32))
    pv = gcs.wait("PARAM_VALUE", lambda m: m.param_id == name)
    assert pv.param_value == 25.0 and bench.cmdr.p.takeoff_alt_m == 25.0
    gcs.send(M.MAVLink_param_set_message(1, 1, name.encode(), math.nan,
                                         M.MAV_PARAM_TYPE_REAL32))
    assert gcs.wait("PARAM_VALUE", lambda m: m.param_id == name).param_value == 25.0
    # a guidance gain: the holder's frozen dataclass is replaced
    gd = "GD_00"
    gcs.send(M.MAVLink_param_set_message(1, 1, gd.encode(), 1.25, M.MAV_PARAM_TYPE_REAL32))
    assert gcs.wait("PARAM_VALUE", lambda m: m.param_id == gd).param_value == 1.25
    assert bench.guid.p.pos_p_1_s == 1.25
    # INT32 bytewise both ways (negative in range, then out of range)
    import struct
    enc = struct.unpack("<f", struct.pack("<i", -7))[0]
    gcs.send(M.MAVLink_param_set_message(1, 1, b"HB_TEST_INT", enc, M.MAV_PARAM_TYPE_INT32))
    pv = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "HB_TEST_INT")
    assert pv.param_type == M.MAV_PARAM_TYPE_INT32 and decode_param(pv) == -7.0
    assert bench.int_value == -7
    enc = struct.unpack("<f", struct.pack("<i", 1000))[0]
    gcs.send(M.MAVLink_param_set_message(1, 1, b"HB_TEST_INT", enc, M.MAV_PARAM_TYPE_INT32))
    assert decode_param(gcs.wait("PARAM_VALUE", lambda m: m.param_id == "HB_TEST_INT")) == -7
    # unknown: no PARAM_VALUE (there is no old value), a STATUSTEXT, counted
    before = bench.server.counters.params_refused
    gcs.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert gcs.wait("STATUSTEXT", lambda m: "NO_SUCH_PARAM" in m.text) is not None
    assert gcs.wait("PARAM_VALUE", lambda m: m.param_id == "NO_SUCH_PARAM", 0.3) is None
    assert bench.server.counters.params_refused == before + 1
    # read by name and by index
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"RTL_RETURN_ALT", -1))
    pv = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "RTL_RETURN_ALT")
    assert pv.param_value == bench.cmdr.p.rtl_return_alt_m
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"", 2))
    assert gcs.wait("PARAM_VALUE", lambda m: m.param_index == 2).param_id == \
        bench.store.param(2).name


# ----------------------------------------------------------------------------- missions
def item_msg(seq: int, cmd: int, n_m: float, e_m: float, alt: float, frame: int =
             MavFrame.GLOBAL_RELATIVE_ALT_INT, p1: float = 0.0, mtype: int = 0) -> Any:
    lat, lon, _ = ORIGIN.from_ned(np.array([n_m, e_m, 0.0]))
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, cmd, 0, 1, p1, 0, 0, math.nan,
                                              round(lat * 1e7), round(lon * 1e7), alt, mtype)


def upload(gcs: GroundStation, items: list[Any], mtype: int = 0) -> Any:
    gcs.send(M.MAVLink_mission_count_message(1, 1, len(items), mtype))
    while True:
        req = gcs.wait("MISSION_REQUEST_INT", timeout_s=1.0)
        ack = None
        if req is None:
            return gcs.wait("MISSION_ACK", timeout_s=0.5)
        assert req.mission_type == mtype
        gcs.send(items[req.seq])
        if req.seq == len(items) - 1:
            ack = gcs.wait("MISSION_ACK", timeout_s=1.0)
            return ack
        for m in gcs.inbox:
            if m.get_type() == "MISSION_ACK":
                gcs.inbox.remove(m)
                return m


def download(gcs: GroundStation, mtype: int = 0) -> list[Any]:
    gcs.send(M.MAVLink_mission_request_list_message(1, 1, mtype))
    cnt = gcs.wait("MISSION_COUNT")
    out = []
    for seq in range(cnt.count):
        gcs.send(M.MAVLink_mission_request_int_message(1, 1, seq, mtype))
        out.append(gcs.wait("MISSION_ITEM_INT", lambda m, s=seq: bool(m.seq == s)))  # type: ignore[misc]
    gcs.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, mtype))
    return out


def test_mission_upload_download_clear_invalid(bench: Bench) -> None:
    gcs = GroundStation(bench)
    gcs.wait("HEARTBEAT")
    items = [item_msg(0, MavCmd.NAV_VTOL_TAKEOFF, 200, 0, 40),
             item_msg(1, MavCmd.NAV_WAYPOINT, 600, 0, 50),
             item_msg(2, MavCmd.NAV_WAYPOINT, 600, 400, 50),
             M.MAVLink_mission_item_int_message(1, 1, 3, MavFrame.MISSION,
                                                MavCmd.DO_VTOL_TRANSITION, 0, 1, 3, 0, 0, 0,
                                                0, 0, 0, 0),
             item_msg(4, MavCmd.NAV_VTOL_LAND, 0, 400, 0)]
    ack = upload(gcs, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED and len(bench.cmdr.mission) == 5
    back = download(gcs)
    for sent, got in zip(items, back, strict=True):
        assert (got.command, got.frame, got.x, got.y) == (sent.command, sent.frame, sent.x,
                                                          sent.y)
        assert got.z == sent.z and got.param1 == sent.param1
    # an invalid item ends the upload with the item's result; the old mission stays
    bad = [item_msg(0, MavCmd.NAV_TAKEOFF, 0, 0, 10), item_msg(1, 183, 0, 0, 10)]
    assert upload(gcs, bad).type == M.MAV_MISSION_UNSUPPORTED
    bad = [item_msg(0, MavCmd.NAV_WAYPOINT, 0, 0, 10, frame=MavFrame.LOCAL_NED)]
    assert upload(gcs, bad).type == M.MAV_MISSION_UNSUPPORTED_FRAME
    bad = [M.MAVLink_mission_item_int_message(1, 1, 0, MavFrame.GLOBAL_RELATIVE_ALT_INT,
                                              MavCmd.NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                              950_000_000, 0, 10.0, 0)]
    assert upload(gcs, bad).type == M.MAV_MISSION_INVALID_PARAM5_X
    assert len(bench.cmdr.mission) == 5
    # rally: empty is fine; rally points go up and come back; other commands are refused
    assert upload(gcs, [], mtype=M.MAV_MISSION_TYPE_RALLY).type == M.MAV_MISSION_ACCEPTED
    rally = [item_msg(0, 5100, 300, 0, 30, mtype=M.MAV_MISSION_TYPE_RALLY),
             item_msg(1, 5100, 0, -400, 30, mtype=M.MAV_MISSION_TYPE_RALLY)]
    assert upload(gcs, rally, mtype=M.MAV_MISSION_TYPE_RALLY).type == M.MAV_MISSION_ACCEPTED
    assert_allclose(bench.cmdr.rally_ned_m[1][:2], [0.0, -400.0], atol=0.02)  # degE7
    assert [(m.command, m.x, m.y) for m in download(gcs, mtype=M.MAV_MISSION_TYPE_RALLY)] == [
        (m.command, m.x, m.y) for m in rally]
    bad = [item_msg(0, MavCmd.NAV_WAYPOINT, 0, 0, 10, mtype=M.MAV_MISSION_TYPE_RALLY)]
    assert upload(gcs, bad, mtype=M.MAV_MISSION_TYPE_RALLY).type == M.MAV_MISSION_UNSUPPORTED
    assert len(bench.cmdr.rally_ned_m) == 2
    gcs.send(M.MAVLink_mission_request_int_message(1, 1, 7, 0))
    assert gcs.wait("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    gcs.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
    assert gcs.wait("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert bench.cmdr.mission == [] and download(gcs) == []


def test_mission_flown_through_mavlink(bench: Bench) -> None:
    gcs = GroundStation(bench)
    gcs.wait("HEARTBEAT")
    items = [item_msg(0, MavCmd.NAV_TAKEOFF, 0, 0, 12),
             item_msg(1, MavCmd.NAV_WAYPOINT, 30, 0, 12),
             item_msg(2, MavCmd.NAV_LAND, 30, 0, 0)]
    assert upload(gcs, items).type == M.MAV_MISSION_ACCEPTED
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, custom, 4, 4).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    reached: list[int] = []
    for _ in range(3):
        m = gcs.wait("MISSION_ITEM_REACHED", timeout_s=15.0)
        assert m is not None, reached
        reached.append(m.seq)
    assert reached == [0, 1, 2]
    assert gcs.wait("HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 10)
    assert np.hypot(bench.veh.pos_ned_m[0] - 30.0, bench.veh.pos_ned_m[1]) < 2.0


# ----------------------------------------------------------------------------- signing
def test_signing(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    key = bytes(range(100, 132))
    key_file = tmp_path / "gcs.key"
    key_file.write_text(key.hex() + "\n")
    bench = Bench(key=key_file)
    try:
        signed = GroundStation(bench, key=key)
        hb = signed.wait("HEARTBEAT")
        assert hb._signed  # the vehicle signs what it sends
        unsigned = GroundStation(bench, sysid=254)
        c = bench.server.counters
        assert unsigned.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.5) is None
        assert not bench.cmdr.armed and c.unsigned_refused == 1
        wrong = GroundStation(bench, key=bytes(32), sysid=253)
        assert wrong.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=0.5) is None
        assert not bench.cmdr.armed and c.bad_signature == 1
        v1 = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0,
                                            0, 0, 0, 0)
        signed.send(v1, force_mavlink1=True)  # MAVLink 1 cannot carry a signature
        assert signed.wait("COMMAND_ACK", timeout_s=0.5) is None
        assert not bench.cmdr.armed and c.mavlink1_refused == 1
        assert signed.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
            M.MAV_RESULT_ACCEPTED
        disarm = signed.send(M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))
        assert signed.wait("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
        assert not bench.cmdr.armed
        assert signed.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == \
            M.MAV_RESULT_ACCEPTED
        signed.send_raw(disarm)  # a recorded, validly signed frame played again
        assert signed.wait("COMMAND_ACK", timeout_s=0.5) is None
        assert bench.cmdr.armed and c.replayed == 1
        # a forged frame (bad signature) with a far-future timestamp on the real GCS's
        # stream must not lock the real GCS out (pymavlink's own check would store it)
        forged = bytearray(disarm)
        forged[-12:-6] = (2**47).to_bytes(6, "little")
        signed.send_raw(bytes(forged))
        assert signed.wait("COMMAND_ACK", timeout_s=0.3) is None and c.bad_signature == 2
        assert bench.cmdr.armed
        assert signed.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == \
            M.MAV_RESULT_ACCEPTED
    finally:
        bench.close()
    assert key.hex() not in caplog.text and repr(key)[2:20] not in caplog.text


def test_bad_key_file(tmp_path: Path) -> None:
    f = tmp_path / "short.key"
    f.write_bytes(b"0123")
    with pytest.raises(ValueError, match="32 raw bytes or 64 hex"):
        Bench(key=f)


# ----------------------------------------------------------------------------- bad input
def test_malformed_frames_counted_never_crash(bench: Bench) -> None:
    gcs = GroundStation(bench)
    gcs.wait("HEARTBEAT")
    rng = np.random.default_rng(5)
    lc = bench.server.link_counters(0)
    gcs.send_raw(rng.integers(0, 256, 3000, dtype=np.uint8).tobytes())
    good = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0,
                                          0, 0, 0, 0).pack(gcs.mav)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    gcs.send_raw(bytes(bad_crc))
    unknown = bytearray(good)
    unknown[7:10] = bytes((0xDE, 0xBC, 0x0A))  # message id 0x0ABCDE: not in the dialect
    gcs.send_raw(bytes(unknown))
    gcs.send_raw(good[:9])  # a truncated frame, then nothing
    for _ in range(20):
        bench.pump()
    assert lc.bad_crc >= 1 and lc.unknown_ids >= 1 and lc.garbage_bytes >= 3000
    assert not bench.cmdr.armed
    # CRC-valid but nonsensical content
    nan = math.nan
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, nan).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, nan, nan, nan).result == M.MAV_RESULT_DENIED
    # a supported command with an invalid parameter (common.xml's DENIED; was UNSUPPORTED)
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, nan).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_DO_VTOL_TRANSITION, math.inf).result == M.MAV_RESULT_DENIED
    gcs.send(M.MAVLink_param_set_message(1, 1, b"\xff\xfe\x00", 1.0, 9))
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"", 30000))
    gcs.send(M.MAVLink_mission_item_int_message(1, 1, 5, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0))
    gcs.send(M.MAVLink_mission_count_message(1, 1, 60000, 0))
    assert gcs.wait("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
    gcs.send(M.MAVLink_mission_count_message(1, 1, 1, 77))
    assert gcs.wait("MISSION_ACK").type == M.MAV_MISSION_UNSUPPORTED
    # addressed to someone else: ignored
    gcs.send(M.MAVLink_command_long_message(9, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0,
                                            0, 0, 0, 0))
    assert gcs.wait("COMMAND_ACK", timeout_s=0.2) is None
    assert bench.server.counters.handler_errors == 0
    assert bench.server.guard.bad == 4  # the NaN/inf parameters, counted by message and field
    # and the link still works
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED


def fence_square(half_m: float, kind: int = 5001, mtype: int = M.MAV_MISSION_TYPE_FENCE,
                 count: float = 4.0) -> list[Any]:
    corners = [(half_m, half_m), (half_m, -half_m), (-half_m, -half_m), (-half_m, half_m)]
    return [item_msg(i, kind, n, e, 0.0, frame=MavFrame.GLOBAL_INT, p1=count, mtype=mtype)
            for i, (n, e) in enumerate(corners)]


def test_geofence_upload_download_refusals_and_breach(bench: Bench) -> None:
    """A 200 m square inclusion fence with a 30 m exclusion circle in it: uploaded, downloaded
    unchanged, bad fences refused with the old one kept; flying out of it in Position mode
    triggers GF_ACTION (Hold) once, with a STATUSTEXT, and the vehicle stops past the fence by
    no more than its braking distance."""
    gcs = GroundStation(bench)
    gcs.wait("HEARTBEAT")
    fence = fence_square(100.0) + [item_msg(4, 5004, 0.0, 60.0, 0.0, frame=MavFrame.GLOBAL_INT,
                                            p1=30.0, mtype=M.MAV_MISSION_TYPE_FENCE)]
    assert upload(gcs, fence, mtype=M.MAV_MISSION_TYPE_FENCE).type == M.MAV_MISSION_ACCEPTED
    f = bench.cmdr.fence
    assert len(f.areas) == 2
    assert f.inside(0.0, 0.0) and f.inside(99.0, -99.0)
    assert not f.inside(101.0, 0.0)  # outside the square
    assert not f.inside(0.0, 60.0) and f.inside(0.0, 95.0)  # the hole, and beside it
    back = download(gcs, mtype=M.MAV_MISSION_TYPE_FENCE)
    assert [(m.command, m.x, m.y, m.param1) for m in back] == [
        (m.command, m.x, m.y, m.param1) for m in fence]
    assert download(gcs) == []  # the mission list is separate
    # refused: a polygon of 2, a circle of radius 0, a mission command; the fence stays
    for bad, result in ((fence_square(100.0, count=2.0)[:2], M.MAV_MISSION_INVALID_PARAM1),
                        ([item_msg(0, 5003, 0, 0, 0, frame=MavFrame.GLOBAL_INT, p1=0.0,
                                   mtype=M.MAV_MISSION_TYPE_FENCE)],
                         M.MAV_MISSION_INVALID_PARAM1),
                        ([item_msg(0, MavCmd.NAV_WAYPOINT, 0, 0, 10,
                                   mtype=M.MAV_MISSION_TYPE_FENCE)],
                         M.MAV_MISSION_UNSUPPORTED)):
        assert upload(gcs, bad, mtype=M.MAV_MISSION_TYPE_FENCE).type == result
        assert len(bench.cmdr.fence.areas) == 2
    # fly north out of it: take off, Position mode, full pitch stick
    cm = bench.cmdr
    assert cm.arm()[0] and cm.takeoff(20.0)[0]
    for _ in range(3000):
        if cm.mode == FlightMode.HOLD:
            break
        bench.pump()
    assert cm.mode == FlightMode.HOLD
    cm.manual_control(0.0, 0.0, 0.5, 0.0)
    assert cm.set_mode(FlightMode.POSCTL)[0]
    north = []
    for _ in range(3000):  # 60 s of sim
        cm.manual_control(1.0, 0.0, 0.5, 0.0)
        bench.pump()
        north.append(float(bench.veh.pos_ned_m[0]))
        if cm.mode == FlightMode.HOLD:
            break
    assert cm.mode == FlightMode.HOLD and cm.fence_breaches == 1
    assert 100.0 < north[-1] < 101.0  # caught within one 20 ms tick at 5 m/s
    for _ in range(500):  # 10 s
        bench.pump()
    # stopped: the double brakes at 4 m/s^2 from 5 m/s, ~3 m; Hold holds where it began
    assert 100.0 < bench.veh.pos_ned_m[0] < 106.0 and bench.veh.speed < 0.1
    assert gcs.wait("STATUSTEXT", lambda m: "Geofence breached: Hold" in m.text) is not None
    # GF_ACTION 4 (flight termination) is refused, the old value echoed
    gcs.send(M.MAVLink_param_set_message(1, 1, b"GF_ACTION", 4.0, M.MAV_PARAM_TYPE_INT32))
    pv = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "GF_ACTION")
    assert cm.p.fence_action == 2 and pv is not None
    # clearing the fence: nothing left to breach
    gcs.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_FENCE))
    assert gcs.wait("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert cm.fence.empty and download(gcs, mtype=M.MAV_MISSION_TYPE_FENCE) == []


def test_px4_streams_setpoints_estimator_pressure_vibration(bench: Bench) -> None:
    """The streams PX4 sends that QGroundControl's instruments read: ATTITUDE_TARGET (the
    setpoint's quaternion, body rates ignored), POSITION_TARGET_LOCAL_NED (unset axes flagged
    ignored), ESTIMATOR_STATUS (solution flags follow the estimator's validity),
    SCALED_PRESSURE and VIBRATION from the view; per-link modes: the API link ("onboard")
    streams ATTITUDE at PX4's 100 Hz where the QGroundControl link ("normal") has 10 Hz."""
    gcs = GroundStation(bench)
    v = bench._view()
    target = np.radians([5.0, -3.0, 90.0])
    v.attitude_target_rad = target
    v.thrust_target = 0.6
    v.pos_target_ned_m = np.array([10.0, -4.0, -20.0])
    v.pressure_hpa, v.diff_pressure_hpa, v.temperature_c = 954.6, 2.7, 11.8
    v.vibration_m_s2 = np.array([0.3, 0.2, 0.5])
    def pump() -> None:  # the commander ticks, the view stays the test's
        bench.cmdr.step(bench.inputs())
        bench.server.poll(time.monotonic())

    bench.pump = pump  # type: ignore[method-assign]
    bench.server.vehicle = v
    at = gcs.wait("ATTITUDE_TARGET", timeout_s=3.0)
    w, x, y, z = at.q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(2 * (w * y - z * x))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    assert_allclose([roll, pitch, yaw], target, atol=1e-6)  # float32 on the wire
    assert at.type_mask == 0b111 and at.thrust == pytest.approx(0.6)
    pt = gcs.wait("POSITION_TARGET_LOCAL_NED", timeout_s=3.0)
    assert_allclose([pt.x, pt.y, pt.z], [10.0, -4.0, -20.0])
    assert pt.type_mask & 0b111 == 0 and pt.type_mask & 0b111000 == 0b111000  # no velocity
    es = gcs.wait("ESTIMATOR_STATUS", timeout_s=5.0)
    assert es.flags & M.ESTIMATOR_POS_HORIZ_ABS and es.flags & M.ESTIMATOR_ATTITUDE
    sp = gcs.wait("SCALED_PRESSURE", timeout_s=3.0)
    assert (sp.press_abs, sp.temperature) == (pytest.approx(954.6), 1180)
    vib = gcs.wait("VIBRATION", timeout_s=15.0)
    assert_allclose([vib.vibration_x, vib.vibration_y, vib.vibration_z], [0.3, 0.2, 0.5],
                    rtol=1e-6)
    bench.estimator_valid = False
    gcs.inbox.clear()
    es = gcs.wait("ESTIMATOR_STATUS", timeout_s=5.0)
    assert es.flags == 0
    # the onboard profile: PX4's API link rates
    from hitl_bridge.standin.gcs import LINK_RATES_HZ

    assert LINK_RATES_HZ["onboard"][M.MAVLINK_MSG_ID_ATTITUDE] == 100.0
    assert LINK_RATES_HZ["normal"][M.MAVLINK_MSG_ID_ATTITUDE] == 10.0
