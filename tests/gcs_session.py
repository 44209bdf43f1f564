"""One scripted ground-station session, run unchanged against PX4 SITL and against the stand-in:
what a ground station sees (heartbeat, streams and their rates in the vehicle's time, version,
parameters) and how the vehicle answers a fixed sequence of commands, missions and parameter
sets in right and wrong states. The differential test compares two such records.

The session is a pymavlink client on its own UDP socket (an ephemeral port, so it never collides
with a QGroundControl on 14550). It talks first to a known vehicle port (PX4's GCS link listens
on 18570+i and answers whoever spoke last) or waits for the vehicle's first frame (the stand-in's
``udpout`` links send to the session's port) and answers its source.
"""

from __future__ import annotations

import collections
import math
import socket
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as m

GCS_SYSID, GCS_COMPID = 255, m.MAV_COMP_ID_MISSIONPLANNER

#: streams of 10-100 Hz: counted and kept as the latest of their type, not queued
HIGH_RATE = frozenset({
    "ATTITUDE", "ATTITUDE_QUATERNION", "ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED",
    "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SERVO_OUTPUT_RAW", "ODOMETRY",
    "HIGHRES_IMU", "TIMESYNC", "VFR_HUD", "GPS_RAW_INT", "ALTITUDE"})


@dataclass
class SessionRecord:
    """What one session saw. Rates are per second of the vehicle's clock (ATTITUDE's
    time_boot_ms), so a vehicle running faster than real time is measured on its own time."""

    heartbeat: dict[str, int] = field(default_factory=dict)
    rates_hz: dict[str, float] = field(default_factory=dict)
    capabilities: int = 0
    param_count: int = 0
    params: dict[str, tuple[float, int]] = field(default_factory=dict)
    acks: dict[str, int] = field(default_factory=dict)
    statustext: dict[str, list[int]] = field(default_factory=dict)
    texts: dict[str, list[str]] = field(default_factory=dict)
    mission_acks: dict[str, int] = field(default_factory=dict)
    param_sets: dict[str, tuple[float, int] | None] = field(default_factory=dict)
    vehicle_time_s: float = 0.0
    #: MAVSDK's first view of the vehicle (filled by the caller)
    mavsdk: dict[str, Any] = field(default_factory=dict)


class GcsSession:
    """A pymavlink ground station on ``127.0.0.1:port`` (0: ephemeral). ``vehicle``: where to
    send first (None: wait for the vehicle to speak); ``sysid``: only frames of this system
    are taken (several PX4 instances may share the machine)."""

    def __init__(self, sysid: int, vehicle: tuple[str, int] | None = None, port: int = 0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # PX4 SITL streams ~25 kB per second of its time, several seconds per wall second in
        # lockstep: room for a few seconds of it on a loaded machine, so no ACK is dropped
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.01)
        self.port = self.sock.getsockname()[1]
        self.sysid = sysid
        self.peer = vehicle
        self.mav = m.MAVLink(None, GCS_SYSID, GCS_COMPID)
        self.mav.robust_parsing = True
        self.queue: collections.deque[Any] = collections.deque(maxlen=5000)
        self.latest: dict[str, Any] = {}
        self.counts: collections.Counter[str] = collections.Counter()
        self.counting = False
        self.boot_ms: list[int] = []
        self._next_hb = 0.0

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: Any) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def pump(self, seconds: float) -> None:
        """Receive for ``seconds`` of wall time, a GCS heartbeat every second."""
        end = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if now >= self._next_hb:
                self.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID,
                                                      0, 0, m.MAV_STATE_ACTIVE, 3))
                self._next_hb = now + 1.0
            if now >= end:
                return
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_srcSystem() != self.sysid or msg.get_type() == "BAD_DATA":
                    continue
                if self.peer is None:
                    self.peer = addr
                self.latest[msg.get_type()] = msg
                if msg.get_type() not in HIGH_RATE:  # looked at by type, never queued
                    self.queue.append(msg)
                if self.counting:
                    self.counts[msg.get_type()] += 1
                    if msg.get_type() == "ATTITUDE":
                        self.boot_ms.append(int(msg.time_boot_ms))

    def wait(self, mtype: str, timeout_s: float, cond: Any = None) -> Any:
        """The first queued (or arriving) message of ``mtype`` satisfying ``cond``."""
        deadline = time.monotonic() + timeout_s
        while True:
            for msg in list(self.queue):
                if msg.get_type() == mtype and (cond is None or cond(msg)):
                    self.queue.remove(msg)
                    return msg
            if time.monotonic() >= deadline:
                return None
            self.pump(0.02)

    def forget(self, *mtypes: str) -> None:
        for msg in list(self.queue):
            if msg.get_type() in mtypes:
                self.queue.remove(msg)

    def command(self, cmd: int, *params: float, timeout_s: float = 10.0) -> int:
        """COMMAND_LONG to the autopilot; the COMMAND_ACK's result (-1: no answer)."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.forget("COMMAND_ACK")
        self.send(m.MAVLink_command_long_message(self.sysid, 1, cmd, 0, *p))
        ack = self.wait("COMMAND_ACK", timeout_s, lambda a: a.command == cmd)
        return -1 if ack is None else int(ack.result)


def _statustexts(s: GcsSession, settle_s: float, texts: list[str]) -> list[int]:
    s.pump(settle_s)
    out = []
    while (t := s.wait("STATUSTEXT", 0.0)) is not None:
        out.append(int(t.severity))
        texts.append(str(t.text))
    return out


#: parameters both the stand-in and PX4 have, with a value inside and one outside PX4's
#: bounds (the stand-in's validate() refuses the latter; what PX4 does is what we compare)
SHARED_PARAMS = ("MIS_TAKEOFF_ALT", "NAV_ACC_RAD", "MPC_XY_VEL_MAX", "GF_ACTION",
                 "COM_LOW_BAT_ACT", "BAT_LOW_THR", "MPC_MAN_TILT_MAX")

#: the fixed command sequence on the ground, disarmed: name -> (command, params)
GROUND_COMMANDS: tuple[tuple[str, int, tuple[float, ...]], ...] = (
    ("unknown command", 31999, ()),
    ("transition to FW, disarmed on the ground", m.MAV_CMD_DO_VTOL_TRANSITION, (4.0,)),
    ("transition to an invalid state", m.MAV_CMD_DO_VTOL_TRANSITION, (7.0,)),
    ("land on the ground", m.MAV_CMD_NAV_LAND, ()),
    ("return on the ground", m.MAV_CMD_NAV_RETURN_TO_LAUNCH, ()),
    ("disarm while disarmed", m.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,)),
    ("arm with param1 2", m.MAV_CMD_COMPONENT_ARM_DISARM, (2.0,)),
    ("set mode Position", m.MAV_CMD_DO_SET_MODE, (1.0, 3.0)),
    ("set mode Altitude", m.MAV_CMD_DO_SET_MODE, (1.0, 2.0)),
    ("set mode Hold", m.MAV_CMD_DO_SET_MODE, (1.0, 4.0, 3.0)),
    ("set mode unknown main mode 99", m.MAV_CMD_DO_SET_MODE, (1.0, 99.0)),
    ("set message interval ATTITUDE 10 Hz", m.MAV_CMD_SET_MESSAGE_INTERVAL, (30.0, 1e5)),
    ("set message interval ATTITUDE default", m.MAV_CMD_SET_MESSAGE_INTERVAL, (30.0, 0.0)),
    ("request AUTOPILOT_VERSION", m.MAV_CMD_REQUEST_MESSAGE, (148.0,)),
    ("arm", m.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)),
    ("disarm", m.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,)),
)


def _upload(s: GcsSession, mission_type: int, items: list[tuple[int, int, float, float,
                                                                  float, float]]) -> int:
    """MISSION_COUNT, answer each MISSION_REQUEST_INT; the MISSION_ACK type (-1: none)."""
    s.forget("MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST")
    s.send(m.MAVLink_mission_count_message(s.sysid, 1, len(items), mission_type))
    deadline = time.monotonic() + 10.0

    def ours(msg: Any) -> bool:
        return int(getattr(msg, "mission_type", 0)) == mission_type

    while time.monotonic() < deadline:
        ack = s.wait("MISSION_ACK", 0.0, ours)
        if ack is not None:
            s.pump(0.2)  # let re-sent requests and acks of this transfer arrive, then drop them
            s.forget("MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST")
            return int(ack.type)
        req = s.wait("MISSION_REQUEST_INT", 0.05, ours) or s.wait("MISSION_REQUEST", 0.0, ours)
        if req is None or not 0 <= req.seq < len(items):
            continue
        cmd, frame, p1, lat, lon, alt = items[req.seq]
        s.send(m.MAVLink_mission_item_int_message(
            s.sysid, 1, req.seq, frame, cmd, 0, 1, p1, 0, 0, math.nan,
            int(lat * 1e7), int(lon * 1e7), alt, mission_type))
    return -1


def run_session(s: GcsSession, home_lat_deg: float, home_lon_deg: float,
                stream_s: float = 6.0) -> SessionRecord:
    """The scripted session (module doc); the vehicle on the ground, disarmed, ready."""
    rec = SessionRecord()
    hb = s.wait("HEARTBEAT", 60.0, lambda h: h.get_srcComponent() == 1)
    assert hb is not None, "no autopilot heartbeat"
    rec.heartbeat = {"type": hb.type, "autopilot": hb.autopilot, "base_mode": hb.base_mode,
                     "custom_mode": hb.custom_mode, "system_status": hb.system_status}
    # streams, counted on the vehicle's clock from the first ATTITUDE on
    assert s.wait("HEARTBEAT", 30.0) is not None
    while "ATTITUDE" not in s.latest:
        s.pump(0.05)
    s.counting = True
    s.pump(stream_s)
    s.counting = False
    span = (s.boot_ms[-1] - s.boot_ms[0]) * 1e-3 if len(s.boot_ms) > 1 else math.nan
    rec.vehicle_time_s = span
    rec.rates_hz = {k: v / span for k, v in s.counts.items()}
    s.queue.clear()
    # identity
    s.send(m.MAVLink_command_long_message(s.sysid, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0,
                                          0, 0, 0, 0))
    av = s.wait("AUTOPILOT_VERSION", 5.0)
    rec.capabilities = int(av.capabilities) if av is not None else -1
    # parameters: the count, then the shared ones read, set inside and outside bounds
    s.send(m.MAVLink_param_request_read_message(s.sysid, 1, b"MIS_TAKEOFF_ALT", -1))
    pv = s.wait("PARAM_VALUE", 5.0)
    rec.param_count = int(pv.param_count) if pv is not None else -1
    for name in SHARED_PARAMS:
        s.forget("PARAM_VALUE")
        s.send(m.MAVLink_param_request_read_message(s.sysid, 1, name.encode(), -1))
        pv = s.wait("PARAM_VALUE", 30.0, lambda v, n=name: v.param_id == n)
        if pv is not None:
            rec.params[name] = (float(pv.param_value), int(pv.param_type))
    # each parameter set once: PX4 can send a second PARAM_VALUE for a set (its answer, then
    # the change's broadcast), and under load that one came after the next set of the same
    # name and was read as its answer; with one set per name a late copy repeats its own
    for name, value in (("MPC_MAN_TILT_MAX", 30.0), ("NAV_ACC_RAD", -5.0),
                        ("MIS_TAKEOFF_ALT", 1e6)):
        if name not in rec.params:
            continue
        s.forget("PARAM_VALUE")
        s.send(m.MAVLink_param_set_message(s.sysid, 1, name.encode(), value,
                                           rec.params[name][1]))
        pv = s.wait("PARAM_VALUE", 30.0, lambda v, n=name: v.param_id == n)
        rec.param_sets[f"{name}={value:g}"] = (
            None if pv is None else (float(pv.param_value), int(pv.param_type)))
    for name, _ in rec.params.items():  # restore
        s.send(m.MAVLink_param_set_message(s.sysid, 1, name.encode(), rec.params[name][0],
                                           rec.params[name][1]))
    s.pump(0.5)
    # commands on the ground, each with the STATUSTEXT severities that followed it
    for label, cmd, params in GROUND_COMMANDS:
        s.forget("STATUSTEXT")
        rec.acks[label] = s.command(cmd, *params)
        rec.statustext[label] = _statustexts(s, 0.3, rec.texts.setdefault(label, []))
        if cmd == m.MAV_CMD_DO_SET_MODE:
            s.command(m.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0)  # back to Hold
    # missions: a mission, a fence, rally points; then clear all
    lat, lon = home_lat_deg, home_lon_deg
    rel = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    rec.mission_acks["mission"] = _upload(s, m.MAV_MISSION_TYPE_MISSION, [
        (m.MAV_CMD_NAV_VTOL_TAKEOFF, rel, 0, lat, lon, 30.0),
        (m.MAV_CMD_NAV_WAYPOINT, rel, 0, lat + 0.001, lon, 30.0),
        (m.MAV_CMD_NAV_VTOL_LAND, rel, 0, lat, lon, 0.0)])
    d = 0.003
    rec.mission_acks["fence polygon"] = _upload(s, m.MAV_MISSION_TYPE_FENCE, [
        (m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, rel, 4, lat + a, lon + b, 0.0)
        for a, b in ((-d, -d), (-d, d), (d, d), (d, -d))])
    rec.mission_acks["rally point"] = _upload(s, m.MAV_MISSION_TYPE_RALLY, [
        (m.MAV_CMD_NAV_RALLY_POINT, rel, 0, lat + 0.001, lon + 0.001, 20.0)])
    rec.mission_acks["mission item out of range"] = _upload(s, m.MAV_MISSION_TYPE_MISSION, [
        (m.MAV_CMD_NAV_WAYPOINT, rel, 0, 91.0, lon, 30.0)])
    for mt in (m.MAV_MISSION_TYPE_MISSION, m.MAV_MISSION_TYPE_FENCE, m.MAV_MISSION_TYPE_RALLY):
        s.forget("MISSION_ACK")
        s.send(m.MAVLink_mission_clear_all_message(s.sysid, 1, mt))
        ack = s.wait("MISSION_ACK", 5.0, lambda a, t=mt: int(a.mission_type) == t)
        rec.mission_acks[f"clear type {mt}"] = -1 if ack is None else int(ack.type)
    # in the air: a transition to FW while the take-off runs
    rec.acks["arm for take-off"] = s.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    # COMMAND_LONG's take-off altitude is AMSL: 20 m above where the vehicle stands now (as
    # MAVSDK computes it; an estimate read at boot may not have converged)
    s.forget("STATUSTEXT")
    s.pump(0.3)
    here_amsl_m = s.latest["GLOBAL_POSITION_INT"].alt * 1e-3
    rec.acks["take-off to 20 m"] = s.command(m.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6),
                                             here_amsl_m + 20.0)
    rec.statustext["take-off to 20 m"] = _statustexts(
        s, 0.3, rec.texts.setdefault("take-off to 20 m", []))
    s.wait("EXTENDED_SYS_STATE", 30.0,
           lambda e: e.landed_state == m.MAV_LANDED_STATE_TAKEOFF
           or e.landed_state == m.MAV_LANDED_STATE_IN_AIR)
    s.forget("STATUSTEXT")
    rec.acks["transition to FW during the take-off"] = s.command(
        m.MAV_CMD_DO_VTOL_TRANSITION, 4.0)
    rec.statustext["transition to FW during the take-off"] = _statustexts(
        s, 0.3, rec.texts.setdefault("transition to FW during the take-off", []))
    rec.acks["land"] = s.command(m.MAV_CMD_NAV_LAND)
    return rec
