"""The stand-in answers ground stations as PX4 does: one scripted ground-station session
(tests/gcs_session.py) run against the real PX4 SITL through ``hitl-bridge sitl`` and against
the stand-in's ground-station scenario, and the two records compared. Every difference is
either gone or listed, with its reason, in :data:`ACCEPTED` (the same table as
docs/px4_differences.md); a difference that is in neither fails the test, and so does a listed
one that no longer shows (the table must stay true).

Runs where a PX4 SITL build is found (``$HITL_BRIDGE_PX4``, else ``../shared/px4-sitl``);
skipped with the reason otherwise.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from gcs_session import GcsSession, SessionRecord, run_session

from hitl_bridge.experiments.ground_station import GroundStationRun, fly_ground_station
from hitl_bridge.experiments.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.px4, pytest.mark.network]


def px4_path() -> Path | None:
    """``$HITL_BRIDGE_PX4`` (a build directory, its bin/px4 or a launcher), else
    ../shared/px4-sitl's run-px4-sitl; None when neither exists."""
    env = os.environ.get("HITL_BRIDGE_PX4")
    p = Path(env) if env else ROOT.parent / "shared" / "px4-sitl" / "run-px4-sitl"
    return p if p.exists() else None


def _free_instance() -> int:
    """A PX4 instance whose simulator, GCS and API ports are all free here (other PX4s may
    run on the machine)."""
    from hitl_bridge.bridge.px4_launch import free_px4_instance

    k = free_px4_instance()
    if k is None:
        pytest.skip("no free PX4 instance (ports 4560+k and their UDP ports in use)")
    return k


class Px4Run:
    """`hitl-bridge sitl` (1x real time, its default) and PX4 SITL instance ``i`` as two
    processes: the documented two-terminal procedure. :meth:`stop` stops PX4 while the bridge
    still steps its lockstep clock, then the bridge."""

    def __init__(self, path: Path, instance: int, workdir: Path) -> None:
        from hitl_bridge.bridge.px4_launch import Px4Process, find_px4

        self.instance = instance
        self.sysid = instance + 1
        self.sitl = subprocess.Popen(
            [sys.executable, "-m", "hitl_bridge", "sitl", "--listen",
             f"tcpin://127.0.0.1:{4560 + instance}", "--tlog", str(workdir / "link.tlog")],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=(workdir / "sitl.err").open("w"))
        self.out = workdir / "px4.log"
        self.px4 = Px4Process(find_px4(path), instance, env={}, log_path=self.out,
                              workdir=workdir / "px4")
        self.px4.start()

    def wait_ready(self, timeout_s: float = 400.0) -> None:
        """PX4's "Ready for takeoff!" (EKF2 aligned on the bridge's sensors, checks passed);
        the ceiling covers the bridge compiling its kernels on a cold cache."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            assert self.px4.poll() is None, self.out.read_text()[-2000:]
            assert self.sitl.poll() is None, "hitl-bridge sitl exited"
            if "Ready for takeoff" in self.out.read_text(errors="replace"):
                return
            time.sleep(0.2)
        raise AssertionError("PX4 never became ready:\n" + self.out.read_text()[-2000:])

    def stop(self) -> None:
        self.px4.request_stop()  # the bridge process keeps stepping PX4's clock meanwhile
        deadline = time.monotonic() + 60.0
        while self.px4.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        self.px4.stop_now(5.0)
        if self.sitl.poll() is None:
            self.sitl.send_signal(signal.SIGTERM)
            try:
                self.sitl.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.sitl.kill()
                self.sitl.wait(timeout=10)


@pytest.fixture(scope="module")
def px4_record(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SessionRecord]:
    path = px4_path()
    if path is None:
        pytest.skip("no PX4 SITL build: set HITL_BRIDGE_PX4 to a PX4 build directory, bin/px4 "
                    "or run-px4-sitl, or provide ../shared/px4-sitl")
    work = tmp_path_factory.mktemp("px4")
    run = Px4Run(path, _free_instance(), work)
    try:
        run.wait_ready()
        view = mavsdk_view(14540 + run.instance)
        # PX4 talks to the first ground station that speaks on its GCS port (18570+i)
        s = GcsSession(run.sysid, ("127.0.0.1", 18570 + run.instance))
        try:
            rec = _session(s)
            rec.mavsdk = view
            yield rec
        finally:
            s.close()
    finally:
        run.stop()


@pytest.fixture(scope="module")
def standin_record(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SessionRecord]:
    work = tmp_path_factory.mktemp("standin")
    s = GcsSession(1, None)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
        u.bind(("127.0.0.1", 0))
        api_port = u.getsockname()[1]
    sc = load_scenario(ROOT / "configs/scenarios/ground_station.yaml")
    h = GroundStationRun()
    th = threading.Thread(target=fly_ground_station, args=(sc, work), daemon=True, kwargs={
        "links": [f"udpout://127.0.0.1:{s.port}", f"udpout://127.0.0.1:{api_port}"],
        "speed_factor": 1.0, "handle": h})
    th.start()
    try:
        assert h.ready.wait(600)  # a cold numba cache compiles first
        view = mavsdk_view(api_port)
        rec = _session(s)
        rec.mavsdk = view
        yield rec
    finally:
        h.stop_event.set()
        th.join(60)
        s.close()


def mavsdk_view(port: int) -> dict[str, Any]:
    """What a MAVSDK script sees first on ``udpin://0.0.0.0:PORT`` (the API link), on the
    ground before anything is commanded: the same for PX4 and the stand-in."""
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.telemetry import Telemetry

    ms = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(
        mavsdk.ComponentType.GROUND_STATION))
    try:
        ms.add_any_connection(f"udpin://0.0.0.0:{port}")
        system = ms.first_autopilot(60.0)
        assert system is not None, f"MAVSDK found no autopilot on {port}"
        tel = Telemetry(system)
        deadline = time.monotonic() + 60.0
        # MAVSDK reports 0 (undefined) until the vehicle's first EXTENDED_SYS_STATE
        while not (tel.health_all_ok() and str(tel.vtol_state()) != "0"
                   and str(tel.landed_state()) != "0"):
            assert time.monotonic() < deadline, f"no complete first view: {tel.health()}"
            time.sleep(0.1)
        return {"flight_mode": str(tel.flight_mode()), "vtol_state": str(tel.vtol_state()),
                "armed": tel.armed(), "in_air": tel.in_air(),
                "landed_state": str(tel.landed_state()), "health_all_ok": True}
    finally:
        ms.destroy()


def _session(s: GcsSession) -> SessionRecord:
    deadline = time.monotonic() + 120.0
    while "GLOBAL_POSITION_INT" not in s.latest:
        assert time.monotonic() < deadline, "no GLOBAL_POSITION_INT"
        s.pump(0.1)
    gp = s.latest["GLOBAL_POSITION_INT"]
    return run_session(s, gp.lat * 1e-7, gp.lon * 1e-7)


# --------------------------------------------------------------------------- the table
#: Differences that stay, and why (docs/px4_differences.md says the same). Keys: the record's
#: section and entry; values: (PX4's answer, the stand-in's, the reason).
ACCEPTED: dict[tuple[str, str], tuple[Any, Any, str]] = {
    ("acks", "transition to an invalid state"): (
        0, 2, "PX4 accepts DO_VTOL_TRANSITION param1 7 and does nothing; DENIED tells the "
        "script its request was wrong"),
    ("acks", "set mode unknown main mode 99"): (
        0, 2, "PX4 accepts an unknown custom main mode and stays in its mode; DENIED says so"),
    ("acks", "arm with param1 2"): (
        -1, 2, "PX4 sends no COMMAND_ACK for an ARM_DISARM param1 other than 0/1 (only a "
        "critical text); a ground station waiting for the ACK would time out"),
    ("acks", "set mode Altitude"): (
        0, 2, "the stand-in flies Altitude mode only from MANUAL_CONTROL sticks and refuses it "
        "before any arrived; PX4 accepts it and fails over later if no stick input comes"),
    ("mission_acks", "mission item out of range"): (
        0, 10, "PX4 stores a waypoint at latitude 91 deg and refuses the mission when it "
        "starts (feasibility check); the stand-in refuses the item at upload "
        "(MAV_MISSION_INVALID_PARAM5_X)"),
    ("param_sets", "NAV_ACC_RAD=-5"): (
        (-5.0, 9), (40.0, 9), "PX4 stores a value outside the parameter's bounds when it "
        "comes over MAVLink; the stand-in refuses it and echoes the value it keeps"),
    ("params", "NAV_ACC_RAD"): (
        (5.0, 9), (40.0, 9), "the stand-in's FW acceptance radius for 21 m/s cruise"),
    ("params", "MPC_MAN_TILT_MAX"): ((35.0, 9), (20.0, 9), "the stand-in's tilt limit"),
    ("params", "COM_LOW_BAT_ACT"): (
        (3, 6), (0, 6), "the stand-in warns by default; PX4 1040 returns/lands"),
}

#: messages PX4 streams that the stand-in does not, and why
NOT_STREAMED = {
    "OPEN_DRONE_ID_LOCATION": "no Remote ID in the stand-in",
    "OPEN_DRONE_ID_SYSTEM": "no Remote ID in the stand-in",
    "PING": "no link latency probing (PX4's PING is a request the GCS answers)",
}

#: streams the stand-in sends slower than PX4 SITL on the QGroundControl link: PX4's
#: px4-rc.mavlink raises seven streams to 50 Hz for SITL; the stand-in keeps PX4's "normal"
#: mode rates, what QGroundControl needs (SET_MESSAGE_INTERVAL raises them)
SLOWER: dict[str, float] = {
    "ATTITUDE": 10.0, "ATTITUDE_QUATERNION": 10.0, "ATTITUDE_TARGET": 10.0,
    "POSITION_TARGET_LOCAL_NED": 5.0, "LOCAL_POSITION_NED": 5.0, "GLOBAL_POSITION_INT": 5.0,
    "SERVO_OUTPUT_RAW": 1.0}

#: capability bits PX4 has and the stand-in does not claim: FTP, PARAM_FLOAT, offboard
#: (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_*), terrain, flight termination
MISSING_CAPABILITIES = (2 | 32 | 64 | 128 | 256 | 512 | 2048)

#: a stream rate, measured on each vehicle's own clock over a few seconds, agrees within this
#: (the stand-in schedules its telemetry on the wall clock and runs at 1x; on a loaded machine
#: a poll can come late)
RATE_RTOL = 0.35


def _decode_int(value: float) -> int:
    """PX4's INT32 parameters travel bytewise in the float field."""
    import struct

    return int(struct.unpack("<i", struct.pack("<f", value))[0])


def _normalise(rec: SessionRecord) -> dict[tuple[str, str], Any]:
    out: dict[tuple[str, str], Any] = {}
    for section in ("acks", "mission_acks", "param_sets"):
        for k, v in getattr(rec, section).items():
            out[(section, k)] = tuple(v) if isinstance(v, list) else v
    for k, (v, t) in rec.params.items():
        out[("params", k)] = (_decode_int(v) if t == 6 else round(v, 4), t)
    return out


def test_heartbeat_is_the_same(px4_record: SessionRecord,
                               standin_record: SessionRecord) -> None:
    assert standin_record.heartbeat == px4_record.heartbeat


def test_command_mission_and_parameter_answers(px4_record: SessionRecord,
                                               standin_record: SessionRecord) -> None:
    a, b = _normalise(px4_record), _normalise(standin_record)
    assert set(a) == set(b)
    unexpected, stale = [], []
    for key in sorted(a):
        if a[key] == b[key]:
            if key in ACCEPTED:
                stale.append(f"{key}: listed as a difference but both answer {a[key]}")
            continue
        listed = ACCEPTED.get(key)
        if listed is None or (listed[0], listed[1]) != (a[key], b[key]):
            unexpected.append(f"{key}: PX4 {a[key]!r}, stand-in {b[key]!r}")
    assert not unexpected, "unlisted differences:\n" + "\n".join(unexpected)
    assert not stale, "\n".join(stale)


def test_refusal_texts_have_px4_severities(px4_record: SessionRecord,
                                           standin_record: SessionRecord) -> None:
    """Where PX4 explains an answer with a STATUSTEXT, the stand-in does too, and its most
    severe text has PX4's severity (the texts differ: the stand-in names its own reasons)."""
    for label, sev in px4_record.statustext.items():
        if not sev or ("acks", label) in ACCEPTED:
            continue
        got = standin_record.statustext.get(label, [])
        assert got and min(got) == min(sev), (label, sev, got, standin_record.texts[label])


def test_streams_and_rates(px4_record: SessionRecord, standin_record: SessionRecord) -> None:
    from pymavlink.dialects.v20 import common as m

    from hitl_bridge.standin.gcs import LINK_RATES_HZ

    pa, sa = px4_record.rates_hz, standin_record.rates_hz
    # streams slower than 0.3 Hz may not show in a few seconds: those must be in the
    # stand-in's profile for the link at PX4's rate
    slow = {n for n, hz in pa.items() if hz < 0.3 and n not in NOT_STREAMED}
    for name in slow:
        mid = getattr(m, f"MAVLINK_MSG_ID_{name}")
        assert LINK_RATES_HZ["normal"].get(mid, 0.0) == pytest.approx(pa[name], rel=0.5), name
    missing = set(pa) - set(sa) - set(NOT_STREAMED) - slow
    assert not missing, f"PX4 streams these, the stand-in does not: {sorted(missing)}"
    for name, px4_hz in pa.items():
        if name in NOT_STREAMED or name in slow:
            continue
        want = SLOWER.get(name, px4_hz)
        assert math.isclose(sa[name], want, rel_tol=RATE_RTOL), (name, px4_hz, sa[name])


def test_capabilities(px4_record: SessionRecord, standin_record: SessionRecord) -> None:
    assert standin_record.capabilities == px4_record.capabilities & ~MISSING_CAPABILITIES


def test_mavsdk_sees_the_same_vehicle(px4_record: SessionRecord,
                                      standin_record: SessionRecord) -> None:
    """MAVSDK's first view over the API link (udpin on 14540+i): Hold, MC, disarmed, on the
    ground, health all ok, on both."""
    assert standin_record.mavsdk == px4_record.mavsdk
    from mavsdk.plugins.telemetry import FlightMode

    assert px4_record.mavsdk["flight_mode"] == str(FlightMode.HOLD)
    assert px4_record.mavsdk["vtol_state"] == "3"  # MAV_VTOL_STATE_MC
    assert px4_record.mavsdk["landed_state"] == "1"  # on the ground
