"""The real stand-in (plant + StandInAutopilot over the in-process HIL link, StandInGcs) as a
ground station sees it: QGroundControl's connect sequence, in-flight PARAM_SET of a controller
gain, a refused value, MAVLink 2 signing, and SIGINT on ``hitl-bridge fly`` of the
ground-station scenario. Truth comes from the plant (``GroundStationRun.snapshot``).

The ground station is pymavlink's on an in-memory link (:class:`TransportMavfile`): what is
tested is the stand-in's protocol, not a socket. Only the SIGINT test, a process with the
scenario's UDP links, needs the network."""

from __future__ import annotations

import json
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from net_helpers import memory_url, reap, wait_for
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as m2

from hitl_bridge.autopilot.attitude.fxtismc import Q_MU, FxtdoFxtismc
from hitl_bridge.experiments.ground_station import GroundStationRun, Snapshot, fly_ground_station
from hitl_bridge.experiments.scenario import load_scenario
from hitl_bridge.mavlink.battery_link import battery_status_frame, decode_battery_status
from hitl_bridge.mavlink.mav import Framer
from hitl_bridge.mavlink.mavfile import TransportMavfile

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(32))






def _start(tmp: Path, *, key: bytes | None = None, speed: float | None = None
           ) -> tuple[GroundStationRun, threading.Thread, Any]:
    url = memory_url("standin-gcs")
    gcs = TransportMavfile(url)  # sysid 255, compid 190; the stand-in opens the other end
    sc = load_scenario(ROOT / "configs/scenarios/ground_station.yaml")
    h = GroundStationRun()
    th = threading.Thread(target=fly_ground_station, args=(sc, tmp),
                          kwargs={"links": [url], "speed_factor": speed,
                                  "handle": h, "signing_key": key}, daemon=True)
    th.start()
    assert h.ready.wait(600)  # a cold numba cache compiles first: minutes on a slow machine
    wait_for("the first plant snapshot", lambda: h.snapshot is not None, 300)
    assert gcs.wait_heartbeat(timeout=10) is not None
    return h, th, gcs


@pytest.fixture
def standin(tmp_path: Path) -> Iterator[tuple[GroundStationRun, Any]]:
    h, th, gcs = _start(tmp_path / "run")
    yield h, gcs
    h.stop_event.set()
    th.join(30)
    gcs.close()
    assert not th.is_alive()


def _snap(h: GroundStationRun) -> Snapshot:
    s = h.snapshot
    assert s is not None
    return s


def _recv(gcs: Any, mtype: str, cond: Callable[[Any], bool], what: str,
          timeout_s: float = 30.0) -> Any:  # an event ends it; 30 s: a loaded machine
    """The next ``mtype`` message for which ``cond`` holds; AssertionError naming ``what``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = gcs.recv_match(type=mtype, blocking=True, timeout=0.1)
        if msg is not None and cond(msg):
            return msg
    raise AssertionError(f"no {mtype} {what}")


def _ack(gcs: Any, command: int, timeout_s: float = 30.0) -> int:
    return int(_recv(gcs, "COMMAND_ACK", lambda m: m.command == command, f"for {command}",
                     timeout_s).result)


def _command(gcs: Any, command: int, *params: float, tries: int = 6) -> int:
    """COMMAND_LONG as QGroundControl sends it: re-sent (confirmation + 1) when no COMMAND_ACK
    answers within 5 s, since a frame can be lost when a loaded machine lets the receive
    buffer fill (a UDP socket's, the memory link's 1 MiB); the first ACK's result. Every
    command re-sent here is idempotent."""
    args = list(params) + [0.0] * (7 - len(params))
    for confirmation in range(tries):
        gcs.mav.command_long_send(1, 1, command, confirmation, *args)
        try:
            return _ack(gcs, command, 5.0)
        except AssertionError:
            continue
    raise AssertionError(f"no COMMAND_ACK for {command} after {tries} sends")


def _param(gcs: Any, name: str, timeout_s: float = 30.0) -> float:
    return float(_recv(gcs, "PARAM_VALUE", lambda m: m.param_id == name, name,
                       timeout_s).param_value)


def _param_set(gcs: Any, name: str, value: float, tries: int = 6) -> float:
    """PARAM_SET as QGroundControl sends it: re-sent when no PARAM_VALUE answers within 5 s
    (a lost frame, see :func:`_command`; the set is idempotent); the value echoed."""
    for _ in range(tries):
        gcs.mav.param_set_send(1, 1, name.encode(), value, m2.MAV_PARAM_TYPE_REAL32)
        try:
            return _param(gcs, name, 5.0)
        except AssertionError:
            continue
    raise AssertionError(f"no PARAM_VALUE {name} after {tries} PARAM_SETs")


def _take_off(h: GroundStationRun, gcs: Any, alt_m: float) -> float:
    """MIS_TAKEOFF_ALT, arm, NAV_TAKEOFF (each acknowledged), wait for the hover 1 m below
    ``alt_m``; returns home's down coordinate."""
    home_d = float(_snap(h).pos_ned_m[2])
    assert _param_set(gcs, "MIS_TAKEOFF_ALT", alt_m) == alt_m
    assert _command(gcs, m2.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m2.MAV_RESULT_ACCEPTED
    assert _command(gcs, m2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                    math.nan) == m2.MAV_RESULT_ACCEPTED
    wait_for(f"hover at {alt_m:g} m",
          lambda: home_d - float(_snap(h).pos_ned_m[2]) > alt_m - 1.0, 60)
    return home_d


def test_battery_status_round_trip() -> None:
    """The simulator-side encoding of a 12S pack decodes to the same pack (mV, cA, mAh, %)."""
    buf = np.zeros(128, dtype=np.uint8)
    end = battery_status_frame(48.6, 35.27, 1234.4, 0.834, 12, buf, 0, 0, 1, 1)
    (f,) = Framer().feed(buf[:end].tobytes())
    r = decode_battery_status(f)
    assert r.cells == 12
    np.testing.assert_allclose(r.voltage_v, 48.6, atol=12 * 0.0005)  # 1 mV per cell
    np.testing.assert_allclose(r.current_a, 35.27, atol=0.005)  # cA
    assert r.consumed_mah == 1234.0 and r.remaining == pytest.approx(0.83)


def test_qgc_connect_sequence(standin: tuple[GroundStationRun, Any]) -> None:
    """AUTOPILOT_VERSION, PARAM_REQUEST_LIST, MISSION_REQUEST_LIST (mission, fence, rally)
    answered completely within QGroundControl's 2 s; battery telemetry is the plant's pack."""
    h, gcs = standin
    t0 = time.monotonic()
    gcs.mav.command_long_send(1, 1, m2.MAV_CMD_REQUEST_MESSAGE, 0,
                              m2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    gcs.mav.param_request_list_send(1, 1)
    for mtype in (0, 1, 2):
        gcs.mav.mission_request_list_send(1, 1, mtype)
    params: dict[str, float] = {}
    total = -1
    counts: dict[int, int] = {}
    version = None
    while time.monotonic() - t0 < 2.0:
        msg = gcs.recv_match(blocking=True, timeout=0.05)
        if msg is None:
            continue
        kind = msg.get_type()
        if kind == "PARAM_VALUE":
            params[msg.param_id] = msg.param_value
            total = msg.param_count
        elif kind == "MISSION_COUNT":
            counts[msg.mission_type] = msg.count
        elif kind == "AUTOPILOT_VERSION":
            version = msg
        if version is not None and len(counts) == 3 and len(params) == total:
            break
    assert version is not None and version.capabilities & m2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert counts == {0: 0, 1: 0, 2: 0}
    assert total == len(h.gcs.params) and len(params) == total  # type: ignore[union-attr]
    for name in ("SMC_MU", "DO_L2", "CA_WLS_GAMMA", "FW_AIRSPD_TRIM", "MIS_TAKEOFF_ALT"):
        assert name in params
    assert params["SMC_MU"] == pytest.approx(20.0)  # the paper's Table 1
    bat = gcs.recv_match(type="BATTERY_STATUS", blocking=True, timeout=5)
    assert bat is not None
    s = _snap(h)
    assert bat.battery_remaining == round(100 * s.battery_remaining)
    assert 48.0 < bat.voltages[0] * 1e-3 < 50.5  # 12S full, the base load's sag


def test_param_set_in_flight_changes_the_controller(
        standin: tuple[GroundStationRun, Any]) -> None:
    h, gcs = standin
    assert h.run is not None
    ap = h.run.autopilot
    att = ap.attitude
    assert isinstance(att, FxtdoFxtismc)  # the scenario's controller, the paper's law
    home_d = _take_off(h, gcs, 15.0)
    # in flight: the sliding-mode reaching gain mu 20 -> 30
    assert _param_set(gcs, "SMC_MU", 30.0) == 30.0
    assert att.gains.controller.mu == 30.0
    assert att._P[Q_MU] == 30.0  # the running kernel's flat parameter array
    t_set = _snap(h).time_s
    wait_for("5 s of flight on the new gain", lambda: _snap(h).time_s > t_set + 5.0, 60)
    s = _snap(h)
    # stable: level within 3 deg, at the take-off height within 1.5 m (hold tolerance)
    assert np.all(np.abs(np.degrees(s.euler_rad[:2])) < 3.0)
    assert abs((home_d - float(s.pos_ned_m[2])) - 15.0) < 1.5
    # a bad value (sigma must be in (0, 1)) is refused; the old value comes back
    assert _param_set(gcs, "SMC_SIGMA", 1.5) == pytest.approx(0.1)
    assert att.gains.controller.sigma == pytest.approx(0.1)
    assert h.gcs is not None and h.gcs.server.counters.params_refused >= 1
    # the allocator's gamma goes into its packed parameters too
    assert _param_set(gcs, "CA_WLS_GAMMA", 1e5) == pytest.approx(1e5)
    assert ap.allocator.params.gamma == pytest.approx(1e5)


def test_signing_on_the_standin(tmp_path: Path) -> None:
    """Signed GCS: arm accepted. Unsigned GCS: arm refused (no answer, counted). A replayed
    signed frame: refused (counted)."""
    h, th, gcs = _start(tmp_path / "run", key=KEY)
    try:
        assert h.gcs is not None
        c = h.gcs.server.counters
        # unsigned first: dropped, not armed
        gcs.mav.command_long_send(1, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0,
                                  0)
        wait_for("unsigned counted", lambda: c.unsigned_refused >= 1, 30)
        assert not _snap(h).armed and not h.gcs.commander.armed
        gcs.setup_signing(KEY, sign_outgoing=True)
        captured: list[bytes] = []
        msg = m2.MAVLink_command_long_message(1, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0,
                                              0, 0, 0, 0, 0)
        frame = msg.pack(gcs.mav)
        captured.append(bytes(frame))
        gcs.write(frame)
        assert _ack(gcs, m2.MAV_CMD_COMPONENT_ARM_DISARM) == m2.MAV_RESULT_ACCEPTED
        wait_for("armed (plant outputs)", lambda: _snap(h).armed, 30)
        # disarm (signed), then replay the captured arm frame
        assert _command(gcs, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0) == m2.MAV_RESULT_ACCEPTED
        wait_for("disarmed", lambda: not h.gcs.commander.armed, 30)  # type: ignore[union-attr]
        before = c.replayed
        gcs.write(captured[0])
        wait_for("replay counted", lambda: c.replayed > before, 30)
        time.sleep(0.2)
        assert not h.gcs.commander.armed
    finally:
        h.stop_event.set()
        th.join(30)
        gcs.close()


@pytest.mark.network
def test_sigint_ends_fly_ground_station_cleanly(tmp_path: Path) -> None:
    out = tmp_path / "gs"
    # the scenario uses PX4's defaults (udpout to 14550 and 14540): nothing is bound
    env = dict(os.environ)
    p = subprocess.Popen([sys.executable, "-m", "hitl_bridge", "fly",
                          "configs/scenarios/ground_station.yaml", "--out", str(out),
                          "--no-figures"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    try:
        # the loop has flown about 2 s (the tlog grows ~45 kB per second of sim time) and
        # its signal handlers are installed: an event of the run, not a guess at its speed
        tlog_path = out / "link.tlog"
        wait_for("2 s flown", lambda: tlog_path.exists() and tlog_path.stat().st_size > 90_000,
                 300)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        reap(p)
    assert p.returncode == 0, err
    assert "Traceback" not in err
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_by"] == "stop" and summary["sim_time_s"] > 1.0
    # real time: sim time ~ wall time (loosely: start-up and load on a shared box)
    assert summary["realtime_factor"] < 1.5
    tlog = mavutil.mavlink_connection(str(out / "link.tlog"))
    kinds = set()
    while True:
        msg = tlog.recv_match()
        if msg is None:
            break
        kinds.add(msg.get_type())
    assert {"HIL_SENSOR", "HIL_ACTUATOR_CONTROLS", "BATTERY_STATUS"} <= kinds
    rows = (out / "log.csv").read_text().splitlines()
    assert len(rows) > 250  # > 1 s at the 250 Hz control rate, header included


def test_streaming_log_is_the_whole_log_in_constant_memory(tmp_path: Path) -> None:
    """A ground-station session's log: chunks of a fixed size go to disk as they fill (what a
    killed session leaves is every whole chunk), and the result equals write_csv of the whole
    log, byte for byte, with the whole log mapped back for the summary."""
    from hitl_bridge.experiments.columns import COLUMNS
    from hitl_bridge.experiments.ground_station import _StreamingLog
    from hitl_bridge.experiments.runfiles import write_csv
    from hitl_bridge.experiments.runner import RunLog

    rng = np.random.default_rng(2)
    rows = rng.normal(scale=100.0, size=(30, len(COLUMNS)))
    rows[3, 5] = np.nan  # a column without a value that tick
    sl = _StreamingLog(tmp_path, chunk_rows=7)
    for k, row in enumerate(rows):
        sl.reserve()
        assert sl.log.data.shape[0] == 7  # never grows
        sl.log.data[sl.log.n] = row
        sl.log.n += 1
        if k == 21:  # row 21 needed room: three whole chunks are on disk, flushed
            on_disk = (tmp_path / "log.csv").read_text().splitlines()
            assert len(on_disk) == 1 + 21
    whole = sl.close()
    assert whole.n == 30
    np.testing.assert_array_equal(whole.data, rows)  # bit for bit, NaN included
    ref = RunLog(rows.copy(), 30)
    write_csv(ref, tmp_path / "ref.csv")
    assert (tmp_path / "log.csv").read_bytes() == (tmp_path / "ref.csv").read_bytes()
    del whole
    sl.remove_scratch()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv", "ref.csv"]


def test_altitude_mode_sticks_set_the_attitude(tmp_path: Path) -> None:
    """Altitude mode over MANUAL_CONTROL (pymavlink as the joystick, 20 Hz of wall time): the
    pitch stick sets the plant's true pitch angle (MPC_MAN_TILT_MAX 20 deg at full stick, past
    the 10 % deadzone); centred sticks level the vehicle, which then drifts on (no position
    hold, unlike Position mode); the altitude is held throughout. At 4x real time, and each
    phase timed from when the commander has the new stick (a joystick's 50 ms of wall time
    would otherwise be seconds of sim time)."""
    h, th, gcs = _start(tmp_path / "run", speed=4.0)
    try:
        _fly_altitude_mode(h, gcs)
    finally:
        h.stop_event.set()
        th.join(30)
        gcs.close()
    assert not th.is_alive()


def _fly_altitude_mode(h: GroundStationRun, gcs: Any) -> None:
    refused_without_sticks = _set_mode_result(gcs, 2)  # ALTCTL, no stick input yet
    assert refused_without_sticks == m2.MAV_RESULT_DENIED
    home_d = _take_off(h, gcs, 20.0)
    sticks = [0, 0, 500, 0]
    done = threading.Event()

    def joystick() -> None:
        while not done.is_set():
            gcs.mav.manual_control_send(1, *sticks, 0)
            time.sleep(0.05)

    js = threading.Thread(target=joystick, daemon=True)
    js.start()
    try:
        time.sleep(0.3)
        assert _set_mode_result(gcs, 2) == m2.MAV_RESULT_ACCEPTED
        assert h.gcs is not None and h.gcs.commander.mode.name == "ALTCTL"
        cm = h.gcs.commander
        sticks[0] = 550  # pitch forward, (0.55 - 0.1) / 0.9 of 20 deg = 10 deg nose down
        wait_for("the stick", lambda: cm.sticks is not None and cm.sticks[0] > 0.0, 30)
        t0 = _snap(h).time_s
        wait_for("3 s of sim time", lambda: _snap(h).time_s > t0 + 3.0, 30)
        pitch = [math.degrees(_snap(h).euler_rad[1])]
        t1 = _snap(h).time_s
        while _snap(h).time_s < t1 + 1.0:
            pitch.append(math.degrees(_snap(h).euler_rad[1]))
            time.sleep(0.005)
        # the attitude loop tracks the stick's angle (2 deg: disturbance-free hover, the
        # reference TD settled)
        assert abs(float(np.mean(pitch)) + 10.0) < 2.0
        speed = float(np.hypot(*_snap(h).vel_ned_m_s[:2]))
        assert speed > 3.0  # nose down accelerates the vehicle forward
        sticks[0] = 0
        wait_for("the stick centred", lambda: cm.sticks is not None and cm.sticks[0] == 0.0, 30)
        t2 = _snap(h).time_s
        wait_for("2 s of sim time", lambda: _snap(h).time_s > t2 + 2.0, 30)
        s = _snap(h)
        assert abs(math.degrees(s.euler_rad[1])) < 2.0  # level again
        assert float(np.hypot(*s.vel_ned_m_s[:2])) > 1.0  # and drifting on: no brake
        assert abs((home_d - float(s.pos_ned_m[2])) - 20.0) < 1.5  # altitude held
    finally:
        done.set()
        js.join(2)


def _set_mode_result(gcs: Any, main_mode: int) -> int:
    return _command(gcs, m2.MAV_CMD_DO_SET_MODE, m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    main_mode)


def test_pressure_and_setpoint_streams_follow_the_vehicle(
        standin: tuple[GroundStationRun, Any]) -> None:
    """SCALED_PRESSURE is the ISA static pressure at the estimate's altitude; ATTITUDE_TARGET
    is the identity with zero thrust while disarmed and the attitude loop's (level) setpoint in
    the hover; POSITION_TARGET_LOCAL_NED holds the take-off height."""
    from hitl_bridge.core.atmosphere import isa

    h, gcs = standin
    gp = _recv(gcs, "GLOBAL_POSITION_INT", lambda m: True, "position")
    sp = _recv(gcs, "SCALED_PRESSURE", lambda m: True, "pressure")
    _, p_pa, _ = isa(gp.alt * 1e-3)
    assert sp.press_abs == pytest.approx(p_pa * 0.01, abs=0.05)  # 0.05 hPa ~ 0.4 m
    at = _recv(gcs, "ATTITUDE_TARGET", lambda m: True, "disarmed setpoint")
    assert list(at.q) == [1.0, 0.0, 0.0, 0.0] and at.thrust == 0.0
    home_d = _take_off(h, gcs, 12.0)
    # the link kept the messages of the whole climb (the wait above reads the snapshot): skip
    # them in the stream itself, up to a position in the hover; the first position target of
    # the climb may still be unset (z ignored, sent as 0): once read as the hover's (CI run of
    # 2026-12-22 on a quiet machine: z 0.0)
    _recv(gcs, "GLOBAL_POSITION_INT", lambda m: m.relative_alt * 1e-3 > 11.0, "in the hover")
    at = _recv(gcs, "ATTITUDE_TARGET", lambda m: m.thrust > 0.0, "hover setpoint")
    w, x, y, z = at.q
    assert abs(math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))) < 5.0
    assert abs(math.degrees(math.asin(2 * (w * y - z * x)))) < 5.0
    pt = _recv(gcs, "POSITION_TARGET_LOCAL_NED", lambda m: True, "hover target")
    assert not pt.type_mask & 0b100  # z is a setpoint
    assert pt.z == pytest.approx(home_d - 12.0, abs=0.01)


def test_motor_failure_injected_by_the_ground_station_lands_in_land_mode(
        tmp_path: Path) -> None:
    """SYS_FAILURE_EN 1, then MAV_CMD_INJECT_FAILURE (motor 1 off) in a 10 m hover, all over
    the ground-station link at 4x real time: the failsafe's STATUSTEXT, HEARTBEAT's
    custom_mode AUTO_LAND (what QGroundControl shows as "Land"), and on the plant's truth a
    descent on three rotors to a touchdown below 2 m/s (the summary's faults section)."""
    from hitl_bridge.autopilot.commander.commander import FlightMode

    h, th, gcs = _start(tmp_path / "run", speed=4.0)
    try:
        _take_off(h, gcs, 10.0)
        one = struct.unpack("<f", struct.pack("<i", 1))[0]  # INT32 bytewise, as PX4
        for _ in range(6):  # re-sent like QGroundControl until it is echoed (_command)
            gcs.mav.param_set_send(1, 1, b"SYS_FAILURE_EN", one, m2.MAV_PARAM_TYPE_INT32)
            try:
                _param(gcs, "SYS_FAILURE_EN", 5.0)
                break
            except AssertionError:
                continue
        assert _command(gcs, 420, 101, 1, 1) == m2.MAV_RESULT_ACCEPTED  # motor 1 OFF
        text = _recv(gcs, "STATUSTEXT", lambda m: "motor failure" in m.text,
                     "announcing the motor failsafe")
        assert text.severity == m2.MAV_SEVERITY_CRITICAL
        assert text.text == "Failsafe: motor failure: land"
        hb = _recv(gcs, "HEARTBEAT",
                   lambda m: m.custom_mode == FlightMode.LAND.custom_mode,
                   "in AUTO_LAND after the failsafe")
        assert hb.base_mode & m2.MAV_MODE_FLAG_SAFETY_ARMED
        wait_for("touchdown", lambda: _snap(h).on_ground, 120)
        t_touch = _snap(h).time_s
        # half a second of sim time on the ground before stopping: the run log then holds
        # the touchdown however late this thread sees the snapshot (a loaded machine)
        wait_for("0.5 s on the ground", lambda: _snap(h).time_s >= t_touch + 0.5, 120)
    finally:
        h.stop_event.set()
        th.join(60)
        gcs.close()
    assert not th.is_alive()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    (fault,) = summary["faults"]["faults"]
    r = fault["reaction"]
    print("motor 1 off injected at 10 m over the GCS link:", r)
    assert [f["mode"] for f in r["failsafes"]] == ["LAND"]
    assert r["touchdown_s"] is not None and r["touchdown_vertical_speed_m_s"] < 2.0
