"""No CRC-valid frame ends a link (issue 14, item 2): every field of every message id the
simulator bridges, the stand-in peer and the stand-in's ground-station server act on is sent
with extreme values (NaN, +-inf, 0, the type's min and max; each field in turn, then all at
once); the loop keeps serving afterwards and every refused value is counted.

The ids come from the handlers' own dispatch tables (``SimBridge.handlers``,
``RealtimeBridge.handlers``, ``AutopilotPeer.handlers``, ``GcsServer.handlers`` and its command
table), so a new handler is fuzzed by these tests the day it is added."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import plant_fixtures
import pytest
from net_helpers import memory_url, read_port, reap, wait_for
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.bridge.lockstep import SimBridge
from hitl_bridge.bridge.realtime import RealtimeBridge
from hitl_bridge.experiments import fuzz
from hitl_bridge.experiments.loopback import build_autopilot
from hitl_bridge.mavlink.hil import HIL_ACTUATOR_CONTROLS, HIL_SENSOR
from hitl_bridge.mavlink.mav import MavEndpoint
from hitl_bridge.mavlink.transport import memory_pair, open_transport
from hitl_bridge.mavlink.validate import BadField
from hitl_bridge.standin.autopilot_peer import MAX_SENSOR_GAP_US, AutopilotPeer
from hitl_bridge.standin.gcs import COMMAND_RULES, signing_timestamp
from hitl_bridge.standin.standin_gcs import StandInGcs

PY = sys.executable
ROOT = Path(__file__).resolve().parents[2]

# A PX4-like peer that opens with the reported frames: SET_MESSAGE_INTERVAL with param1 NaN,
# +inf, -inf and param2 +inf (then a valid one), answers every clock HIL_SENSOR, and prints
# the COMMAND_ACK results once 100 lockstep steps ran after them.
BAD_INTERVAL_PEER = r"""
import math, socket, sys, time
from pymavlink.dialects.v20 import common as m
port = int(sys.argv[1])
deadline = time.monotonic() + 30
while True:
    try:
        s = socket.create_connection(("127.0.0.1", port), timeout=0.5); break
    except OSError:
        assert time.monotonic() < deadline
        time.sleep(0.01)
s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
s.settimeout(60)
mav = m.MAVLink(None, 1, 1)
mav.robust_parsing = True
inf, nan = math.inf, math.nan
out = m.MAVLink_heartbeat_message(22, 12, 0, 0, 0, 3).pack(mav)
for p1, p2 in ((nan, 5000.0), (inf, 5000.0), (-inf, 5000.0), (115.0, inf), (115.0, 5000.0)):
    out += m.MAVLink_command_long_message(0, 0, 511, 0, p1, p2, 0, 0, 0, 0, 0).pack(mav)
s.sendall(out)
acks, steps, printed = [], 0, False
while True:
    data = s.recv(65536)
    if not data:
        break
    for msg in mav.parse_buffer(data) or []:
        if msg.get_msgId() == 77:
            acks.append(msg.result)
        if msg.get_msgId() == 107 and msg.id == 0:
            steps += 1
            s.sendall(m.MAVLink_hil_actuator_controls_message(
                msg.time_usec, [0.0] * 16, 0, 1).pack(mav))
    if len(acks) == 5 and steps >= 100 and not printed:
        print("acks", *acks, flush=True)
        printed = True
"""


@pytest.mark.network
def test_reported_set_message_interval_nan_inf_keeps_sitl_running(tmp_path: Path) -> None:
    """The defect of issue 14: SET_MESSAGE_INTERVAL with param1 NaN or +-inf, or param2 +inf,
    ended `hitl-bridge sitl` with a traceback in handle_set_message_interval (no summary).
    Now each is answered MAV_RESULT_DENIED and counted, the lockstep runs on, and SIGTERM ends
    the process with exit 0 and the summary written."""
    script = tmp_path / "peer.py"
    script.write_text(BAD_INTERVAL_PEER)
    summary = tmp_path / "summary.json"
    sitl = subprocess.Popen(
        [PY, "-m", "hitl_bridge", "sitl", "--listen", "tcpin://127.0.0.1:0", "--prelock-speed",
         "0", "--summary-json", str(summary)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peer = None
    try:
        port = read_port(sitl)
        peer = subprocess.Popen([PY, str(script), str(port)], stdout=subprocess.PIPE, text=True)
        assert peer.stdout is not None
        line = peer.stdout.readline()  # bounded: the peer exits when the link closes
        assert sitl.poll() is None, "sitl ended"
        sitl.send_signal(signal.SIGTERM)
        out, err = sitl.communicate(timeout=30)
    finally:
        reap(sitl, peer)
    assert line.split() == ["acks", "2", "2", "2", "2", "0"]  # DENIED x4, then ACCEPTED
    assert sitl.returncode == 0, err
    assert "Traceback" not in err
    got = json.loads(summary.read_text())
    assert got["bad_fields"]["by_field"] == {"COMMAND_LONG(SET_MESSAGE_INTERVAL).param1": 3,
                                             "COMMAND_LONG(SET_MESSAGE_INTERVAL).param2": 1}
    assert got["bridge"]["steps"] >= 100 and got["bridge"]["state_out"] > 0


# --------------------------------------------------------------------------- shared
M = mavlink2
CLASSES: dict[int, type[Any]] = M.mavlink_map
SMI = M.MAV_CMD_SET_MESSAGE_INTERVAL


def _finite(v: Any) -> bool:
    return all(math.isfinite(x) for x in (v if isinstance(v, list) else [v]))


def _rule_fails(rule: Callable[[str, str, float], float] | None, value: float) -> bool:
    if rule is None:
        return False
    try:
        rule("m", "f", value)
    except BadField:
        return True
    return False


def _smi_bad(v: dict[str, Any]) -> bool:
    """The simulator side's SET_MESSAGE_INTERVAL: an integer id and -1..int32 max us."""
    p1, p2 = v["param1"], v["param2"]
    return v["command"] == SMI and not (
        math.isfinite(p1) and p1 == int(p1) and 0 <= p1 < 2**24
        and math.isfinite(p2) and -1 <= p2 <= 2**31 - 1)


def _sim_cases() -> list[tuple[int, fuzz.Case]]:
    return fuzz.all_cases(list(fuzz.sim_bases().items()))


def _sim_expect_bad(mid: int, v: dict[str, Any], mapped: set[int]) -> bool:
    if mid == M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
        return bool(v["mode"] & 128) and not all(math.isfinite(v["controls"][i]) for i in mapped)
    if mid == M.MAVLINK_MSG_ID_COMMAND_LONG:
        return _smi_bad(v)
    return False


def _sensor_times(peer: MavEndpoint) -> list[int]:
    return [int(f.unpack()[0]) for f in peer.recv_frames(0.0) if f.msg_id == HIL_SENSOR.id]


# --------------------------------------------------------------------------- (a) lockstep
def test_lockstep_survives_extreme_values_of_every_handled_message() -> None:
    plant = plant_fixtures.plant()
    a, b = memory_pair("fuzz-sim", max_bytes=1 << 26)
    bridge = SimBridge(plant, a, status_interval_s=1e9, timeout_s=60.0)
    peer = MavEndpoint(b, 1, 1)
    assert set(bridge.handlers) == {mid for mid, _ in _sim_cases()}  # every handler fuzzed
    mapped = {int(c) for c in bridge.channel_map.src}
    mav = M.MAVLink(None, 1, 1)
    ok_act = HIL_ACTUATOR_CONTROLS
    bridge.service(0.0)
    peer.send(M.MAVLink_heartbeat_message(22, 12, 0, 0, 0, 3))
    bridge.service(0.0)
    (t_us,) = _sensor_times(peer)
    n = expected = 0
    for mid, case in _sim_cases():
        v = dict(case.values)
        tick = plant.tick
        bad0 = bridge.guard.bad
        if mid == ok_act.id:
            if not case.label.startswith(("HIL_ACTUATOR_CONTROLS.time_usec",
                                          "HIL_ACTUATOR_CONTROLS.*")):
                v["time_usec"] = t_us  # the tick's time, unless that is the field fuzzed
            b.send(fuzz.pack(mav, fuzz.Case(case.label, v, case.cls).message()))
        else:
            b.send(fuzz.pack(mav, case.message()))
            b.send(fuzz.pack(mav, M.MAVLink_hil_actuator_controls_message(
                t_us, [0.0] * 16, 128, 1)))
        bridge.service(0.0)
        assert plant.tick == tick + 1, case.label  # still one step per actuator message
        bad = _sim_expect_bad(mid, v, mapped)
        assert bridge.guard.bad - bad0 == int(bad), case.label
        expected += bad
        n += 1
        times = _sensor_times(peer)
        assert len(times) == 1, case.label
        t_us = times[0]
    assert n > 50 and expected == bridge.guard.bad > 0
    assert np.all(np.isfinite(plant.x))
    # still serves: a valid SET_MESSAGE_INTERVAL is accepted and the lockstep goes on
    peer.send(M.MAVLink_command_long_message(0, 0, SMI, 0, 115.0, 4000.0, 0, 0, 0, 0, 0))
    acks = []
    for _ in range(20):
        b.send(fuzz.pack(mav, M.MAVLink_hil_actuator_controls_message(
            t_us, [0.0] * 16, 128, 1)))
        bridge.service(0.0)
        frames = peer.recv_frames(0.0)
        acks += [f for f in frames if f.msg_id == M.MAVLINK_MSG_ID_COMMAND_ACK]
        t_us = max(int(f.unpack()[0]) for f in frames if f.msg_id == HIL_SENSOR.id)
    assert [peer.decode(f).result for f in acks][-1] == M.MAV_RESULT_ACCEPTED
    assert bridge.summary()["bad_fields"]["bad"] == expected
    bridge.close()
    peer.close()


# --------------------------------------------------------------------------- (b) real time
def test_realtime_bridge_survives_extreme_values_of_every_handled_message() -> None:
    plant = plant_fixtures.plant()
    a, b = memory_pair("fuzz-rt", max_bytes=1 << 26)
    bridge = RealtimeBridge(plant, a, status_interval_s=1e9, spin_s=0.0)
    assert set(bridge.handlers) <= {mid for mid, _ in _sim_cases()}  # every handler fuzzed
    mapped = {int(c) for c in bridge.channel_map.src}
    mav = M.MAVLink(None, 1, 1)
    expected = 0
    batch: list[bytes] = []
    for mid, case in _sim_cases():
        batch.append(fuzz.pack(mav, case.message()))
        expected += _sim_expect_bad(mid, case.values, mapped)
    for i in range(0, len(batch), 50):
        b.send(b"".join(batch[i:i + 50]))
        bridge.run(0.004)  # one real-time step; the frames are read while it waits
    wait_for("every frame read", lambda: bridge.run(0.004) is not None
             and bridge.counters.actuator_in + bridge.counters.non_hil_in == len(batch), 10.0)
    assert bridge.guard.bad == expected > 0
    assert np.all(np.isfinite(plant.x))
    # still serves: a valid command is applied at the next step
    cmd = np.zeros(16)
    cmd[:4] = 0.6
    b.send(fuzz.pack(mav, M.MAVLink_hil_actuator_controls_message(0, list(cmd), 128, 0)))
    bridge.run(0.008)
    assert bridge.armed and np.all(bridge._inputs.values[:4] > 0)
    bridge.close()


# --------------------------------------------------------------------------- (d) the peer
_sensor_base = fuzz.sensor_base
_peer_bases = fuzz.peer_bases


def _peer_expect_bad(mid: int, v: dict[str, Any], last_us: int) -> bool:
    lat_ok = -900_000_000 <= v.get("lat", 0) <= 900_000_000
    lon_ok = -1_800_000_000 <= v.get("lon", 0) <= 1_800_000_000
    alt_ok = -1_000_000 <= v.get("alt", 0) <= 86_000_000  # mm
    if mid == HIL_SENSOR.id:
        if v["id"] != 0:
            return False
        floats = [v[n] for n in ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag",
                                 "ymag", "zmag", "abs_pressure", "diff_pressure",
                                 "pressure_alt", "temperature")]
        in_time = last_us <= v["time_usec"] <= last_us + MAX_SENSOR_GAP_US
        return not in_time or not all(math.isfinite(x) for x in floats)
    if mid == M.MAVLINK_MSG_ID_HIL_GPS:
        return not (lat_ok and lon_ok and alt_ok)
    if mid == M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
        q = v["attitude_quaternion"]
        rates = [v["rollspeed"], v["pitchspeed"], v["yawspeed"]]
        if not (_finite(q) and _finite(rates)):
            return True
        return not (0.5 <= math.sqrt(sum(x * x for x in q)) <= 1.5 and lat_ok and lon_ok
                    and alt_ok)
    if mid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
        return not -1 <= v["battery_remaining"] <= 100
    return False


@pytest.mark.parametrize("estimator", ["ideal", "sensors"])
def test_autopilot_peer_survives_extreme_values_of_every_handled_message(estimator: str
                                                                         ) -> None:
    a, b = memory_pair(f"fuzz-peer-{estimator}", max_bytes=1 << 26)
    peer = AutopilotPeer(build_autopilot(hover_alt_m=5.0, estimator=estimator), b)
    sim = MavEndpoint(a, 1, 51)
    assert set(peer.handlers) == set(_peer_bases(0))  # every handler fuzzed
    mav = M.MAVLink(None, 1, 51)
    peer.service(0.0)  # connect: HEARTBEAT + SET_MESSAGE_INTERVAL
    last = 0
    n = expected = 0
    for mid, base in _peer_bases(0).items():
        cls = CLASSES[mid]
        for case in fuzz.cases(cls, fuzz.baseline(cls, **base)):
            t = last + 4000
            v = dict(case.values)
            if "time_usec" in v and not case.label.startswith(
                    (f"{cls.msgname}.time_usec", f"{cls.msgname}.*")):
                v["time_usec"] = t
            bad0, out0 = peer.guard.bad, peer.counters.actuators_out
            a.send(fuzz.pack(mav, cls(**v)))
            clocks = int(mid == HIL_SENSOR.id and v["id"] == 0)
            bad = _peer_expect_bad(mid, v, last)
            if clocks and last <= v["time_usec"] <= last + MAX_SENSOR_GAP_US:
                last = v["time_usec"]  # a refused clock is answered, but the time stays
            if mid != HIL_SENSOR.id:  # then a normal tick: the lockstep goes on
                a.send(fuzz.pack(mav, CLASSES[HIL_SENSOR.id](**_sensor_base(t))))
                clocks, last = 1, t
            peer.service(0.0)
            assert peer.guard.bad - bad0 == int(bad), case.label
            assert peer.counters.actuators_out - out0 == clocks, case.label  # lockstep answers
            expected += bad
            n += 1
    assert n > 100 and peer.guard.bad == expected > 0
    # still serves: a normal tick is answered with a finite command stamped with its time
    sim.recv_frames(0.0)
    a.send(fuzz.pack(mav, CLASSES[HIL_SENSOR.id](**_sensor_base(last + 4000))))
    peer.service(0.0)
    (act,) = [f for f in sim.recv_frames(0.0) if f.msg_id == HIL_ACTUATOR_CONTROLS.id]
    w = act.unpack()
    assert w[0] == last + 4000 and all(math.isfinite(x) for x in w[2:18])
    peer.close()
    sim.close()


# --------------------------------------------------------------------------- (c) GCS server
GCS_SYSID, GCS_COMPID = 255, 190  # QGroundControl's ids


class GcsClient:
    """A ground station on an in-memory link to the stand-in's server (what is fuzzed is the
    protocol, not a socket), pumped from this thread (the server's one-thread rule) until it
    has read what was sent."""

    def __init__(self, key: bytes | None = None) -> None:
        url = memory_url("fuzz-gcs")
        self.ap = build_autopilot(hover_alt_m=5.0, estimator="ideal")
        self.gcs = StandInGcs(self.ap, [url], poll_interval_s=0.0, signing_key=key)
        self.link = open_transport(url)
        self.mav = M.MAVLink(None, GCS_SYSID, GCS_COMPID)
        if key is not None:  # every frame we send is signed with the server's key
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = signing_timestamp(time.time())
        self.parser = M.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True
        self.got: list[Any] = []
        wait_for("the first heartbeat", lambda: self.pump() or self._heartbeats() > 0, 10.0)

    def _heartbeats(self) -> int:
        return sum(m.get_type() == "HEARTBEAT" for m in self.got)

    def pump(self) -> bool:
        """Serve and receive what arrived; False (so ``pump() or condition`` waits on it)."""
        self.gcs.update()
        while data := self.link.recv(0.0):
            self.got += [m for m in self.parser.parse_buffer(data) or []
                         if m.get_type() != "BAD_DATA"]
        return False

    @property
    def read(self) -> int:
        c = self.gcs.server.counters
        return c.messages_in + c.undecodable

    def send(self, *msgs: Any) -> None:
        """Send and pump until the server has decoded all of them."""
        n = self.read + len(msgs)
        for msg in msgs:
            self.link.send(fuzz.pack(self.mav, msg))
        wait_for("the server to read the frames", lambda: self.pump() or self.read >= n, 5.0,
                 poll_s=0.0002)

    def close(self) -> None:
        self.gcs.close()
        self.link.close()


def _for_us(v: dict[str, Any], mission: bool = False) -> bool:
    comps = (0, 1, GCS_COMPID) if mission else (0, 1)
    return v.get("target_system", 0) in (0, 1) and v.get("target_component", 0) in comps


def _gcs_cases() -> list[tuple[int, fuzz.Case]]:
    return fuzz.all_cases(fuzz.gcs_bases())


def _gcs_expect_bad(mid: int, v: dict[str, Any]) -> bool:
    if mid in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
        rules = COMMAND_RULES.get(v["command"])
        if rules is None or not _for_us(v):
            return False
        if mid == M.MAVLINK_MSG_ID_COMMAND_INT:
            values = [v["param1"], v["param2"], v["param3"], v["param4"], float(v["x"]),
                      float(v["y"]), v["z"]]
        else:
            values = [v[f"param{i}"] for i in range(1, 8)]
        return any(_rule_fails(r, x) for r, x in zip(rules, values, strict=True))
    if mid == M.MAVLINK_MSG_ID_MANUAL_CONTROL:
        axes = [v[k] for k in "xyzr"]
        return v["target"] in (0, 1) and any(a != 32767 and not -1000 <= a <= 1000
                                               for a in axes)
    if mid == M.MAVLINK_MSG_ID_PARAM_SET:
        if not _for_us(v):
            return False
        t = v["param_type"]
        return not 1 <= t <= 10 or (t > 6 and not math.isfinite(v["param_value"]))
    if mid in (M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ITEM):
        if not (_for_us(v, mission=True) and v["seq"] == 0 and v["mission_type"] in (0, 1, 2)):
            return False  # not the item the upload waits for: asked again, not read
        xy = [v["x"], v["y"]] if mid == M.MAVLINK_MSG_ID_MISSION_ITEM else []
        return (any(math.isinf(v[f"param{i}"]) for i in range(1, 5))
                or not all(math.isfinite(x) for x in [v["z"], *xy]))
    return False


@pytest.mark.parametrize("signed", [False, True])
def test_gcs_server_survives_extreme_values_of_every_handled_message(signed: bool) -> None:
    """Signed too: a correctly signed frame passes the signature and meets the same checks."""
    client = GcsClient(bytes(range(32)) if signed else None)
    server = client.gcs.server
    try:
        fuzzed = {mid for mid, _ in _gcs_cases()}
        assert set(server.handlers) == fuzzed  # every handler fuzzed
        n = expected = 0
        for mid, case in _gcs_cases():
            bad0 = server.guard.bad
            msg = case.message()
            if mid in (M.MAVLINK_MSG_ID_MISSION_ITEM_INT, M.MAVLINK_MSG_ID_MISSION_ITEM):
                # an upload of one item of its type, waiting for item 0
                client.send(M.MAVLink_mission_count_message(1, 1, 1, case.values["mission_type"]),
                            msg)
            else:
                client.send(msg)
            bad = _gcs_expect_bad(mid, case.values)
            assert server.guard.bad - bad0 == int(bad), case.label
            expected += bad
            n += 1
        # every parameter the stand-in exposes, at each extreme float
        params = client.gcs.params
        for name in params.names():
            ptype = int(params.param(params.index_of(name)).ptype)
            for value in fuzz.extremes("float"):
                bad0 = server.guard.bad
                client.send(M.MAVLink_param_set_message(1, 1, name.encode(), value, ptype))
                bad = ptype == 9 and not math.isfinite(value)
                assert server.guard.bad - bad0 == int(bad), (name, value)
                expected += bad
                n += 1
        assert server.counters.handler_errors == 0  # no handler raised
        assert n > 1000 and server.guard.bad == expected > 0
        # the protocol's answers: a DENIED ACK per refused command, and the PARAM_VALUE of
        # every parameter after its refused sets
        client.pump()
        denied = [m for m in client.got if m.get_type() == "COMMAND_ACK"
                  and m.result == M.MAV_RESULT_DENIED]
        assert len(denied) >= sum(v for k, v in server.guard.by_field.items()
                                  if k.startswith("COMMAND_"))
        echoed = {m.param_id for m in client.got if m.get_type() == "PARAM_VALUE"}
        assert echoed >= set(params.names())
        # still serves: a PARAM_REQUEST_READ is answered, heartbeats keep coming
        client.got.clear()
        client.send(M.MAVLink_param_request_read_message(1, 1, b"MAV_TYPE", -1))
        wait_for("PARAM_VALUE", lambda: client.pump() or any(
            m.get_type() == "PARAM_VALUE" and m.param_id == "MAV_TYPE" for m in client.got),
            5.0)
        wait_for("a heartbeat", lambda: client.pump() or client._heartbeats() > 0, 5.0)
    finally:
        client.close()


def test_telemetry_of_a_state_far_off_its_wire_fields_is_saturated_not_raised() -> None:
    """Found by scripts/fuzz_links.py: the stand-in's estimate, driven 2000 km up by a HIL_GPS
    at int32 max mm, ended `hitl-bridge autopilot` in GLOBAL_POSITION_INT's pack (struct.error:
    argument out of range). Every telemetry message now packs for any view (NaN, +-1e30)."""
    from hitl_bridge.standin.gcs import VehicleView

    client = GcsClient()
    server = client.gcs.server
    mav = M.MAVLink(None, 1, 1)
    try:
        for x in (math.nan, 1e30, -1e30, math.inf):
            arr = np.full(3, x)
            server.vehicle = VehicleView(
                time_s=1.0, lat_deg=x, lon_deg=x, alt_msl_m=x, pos_ned_m=arr, vel_ned_m_s=arr,
                q_wxyz=np.full(4, x), euler_rad=arr, omega_frd_rad_s=arr, airspeed_m_s=x,
                throttle=x, battery_voltage_v=x, battery_current_a=x, battery_remaining_pct=x,
                battery_consumed_mah=x)
            for build in server._builders.values():
                msg = build()
                if msg is not None:
                    msg.pack(mav)  # raised struct.error / ValueError before
    finally:
        client.close()


# --------------------------------------------------------------------------- the log
def test_refusals_are_all_counted_but_logged_at_most_once_per_interval(
        caplog: pytest.LogCaptureFixture) -> None:
    """A flood of bad frames cannot flood the log: one line per (message, field) per
    LOG_INTERVAL_S, saying how many were refused since; every refusal counted."""
    import logging

    from hitl_bridge.mavlink.validate import InputGuard, finite

    now = [0.0]
    guard = InputGuard("test", log_interval_s=10.0, clock=lambda: now[0])
    caplog.set_level(logging.WARNING)
    for i in range(100_000):
        now[0] = i * 1e-4  # 10 s of refusals at 10 kHz
        for field in ("param1", "param2"):
            try:
                finite("COMMAND_LONG", field, math.nan)
            except BadField as exc:
                guard.refuse(exc)
    lines = [r.getMessage() for r in caplog.records]
    assert guard.bad == 200_000 and guard.by_field == {"COMMAND_LONG.param1": 100_000,
                                                       "COMMAND_LONG.param2": 100_000}
    assert len(lines) == 2 and all("COMMAND_LONG refused: param" in ln for ln in lines)
    now[0] = 10.0
    try:
        finite("COMMAND_LONG", "param1", math.inf)
    except BadField as exc:
        guard.refuse(exc)
    assert len(caplog.records) == 3
    assert "(99999 more refused since the last report)" in caplog.records[-1].getMessage()
