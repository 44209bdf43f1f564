"""Against the real PX4 SITL (marker ``px4``): flights, restarts, ground stations, bad input.

PX4 is found through ``HITL_BRIDGE_PX4`` (a PX4 build directory, its ``bin/px4`` or a launcher
such as ``run-px4-sitl``), else ``../shared/px4-sitl/run-px4-sitl`` beside the repository;
without either every test here is skipped with one line saying so. PX4 instances use the first
free instance number (simulator TCP 4560 + k, API UDP 14540 + k), so a PX4 someone else runs on
the same machine does not collide; the ground-station port 14550 is PX4's own and shared.

Everything runs lockstep as fast as PX4 answers (``--speed max``). Every wait is bounded by an
event (a line of the bridge, a MAVLink message, a process exit) with a generous wall-clock
ceiling; none assumes a machine speed. The flight is judged on the plant's true state
(``truth.csv`` of the run directory), not on PX4's telemetry.
"""

from __future__ import annotations

import csv
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hitl_bridge.bridge.px4_launch import Px4Process, find_px4, param_env
from hitl_bridge.bridge.px4_params import read_param_file
from hitl_bridge.experiments.scripted_flight import BridgeProcess, GroundStationClient

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
PARAMS = ROOT / "configs/px4/dual_system_hybrid.params"
DEFAULT_PX4 = ROOT.parent / "shared/px4-sitl/run-px4-sitl"


def _px4_path() -> tuple[Path | None, str]:
    env = os.environ.get("HITL_BRIDGE_PX4")
    if env:
        return Path(env), f"HITL_BRIDGE_PX4={env}"
    if DEFAULT_PX4.exists():
        return DEFAULT_PX4, str(DEFAULT_PX4)
    return None, ("no PX4 SITL build: set HITL_BRIDGE_PX4 to a PX4 build directory, bin/px4 "
                  f"or run-px4-sitl (default {DEFAULT_PX4} is absent)")


PX4, _WHY = _px4_path()
pytestmark = [pytest.mark.px4, pytest.mark.network,
              pytest.mark.skipif(PX4 is None, reason=_WHY)]

# wall-clock ceilings, far above what any event takes here (boot 4-6 s, a flight 60-190 s)
BOOT_S = 400.0  # includes compiling the kernels on a cold cache (CI: a fresh clone)
FLIGHT_STAGE_S = 240.0
MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LAND = 22, 21
MAV_CMD_DO_VTOL_TRANSITION, MAV_CMD_COMPONENT_ARM_DISARM = 3000, 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
VTOL_MC, VTOL_FW = 3, 4
LANDED_ON_GROUND = 1
MAV_AUTOPILOT_PX4 = 12
TAKEOFF_ALT_M = 30.0
CRUISE_S = 30.0


# ---------------------------------------------------------------------- helpers
def _bindable(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _free_instance(n: int = 1) -> int:
    """The first k with PX4 instances k..k+n-1's ports free (simulator, API, GCS local)."""
    from hitl_bridge.bridge.px4_launch import free_px4_instance

    k = free_px4_instance(n)
    if k is None:
        pytest.skip("no free PX4 instance number (ports 4560+k / 14540+k in use)")
    return k


def _px4_pids(marker: str) -> list[int]:
    """Processes whose command line contains ``marker`` (a PX4 working directory)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if marker in cmd:
                out.append(int(d.name))
    return out


class BridgeProc(BridgeProcess):
    """``hitl-bridge sitl ...`` as a subprocess (the experiments' :class:`BridgeProcess`):
    TMPDIR in ``tmp``, a failed wait shows the stderr tail, a bridge that needs SIGKILL fails."""

    def __init__(self, args: list[str], tmp: Path, env: dict[str, str] | None = None) -> None:
        super().__init__(args, tmp / "bridge.err", dict(os.environ, TMPDIR=str(tmp), **(env or {})),
                         error=AssertionError)

    def failure_detail(self) -> str:
        return "stderr tail:\n" + self.stderr()[-3000:]

    def stop(self, timeout_s: float = 120.0) -> int:
        rc = super().stop(timeout_s)
        assert not self.killed, "the bridge did not stop after SIGTERM"
        return rc


class Gcs(GroundStationClient):
    """A pymavlink ground station on one UDP port PX4 sends to (14540 + k or 14550): the
    experiments' :class:`GroundStationClient`, failing the test on a timeout."""

    def __init__(self, port: int, sysid: int) -> None:
        super().__init__(port, sysid, error=AssertionError, stage_timeout_s=FLIGHT_STAGE_S)


def _read_truth(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    head, data = rows[0], np.array(rows[1:], dtype=float)
    return {h: data[:, i] for i, h in enumerate(head)}


def _no_px4_left(marker: str) -> None:
    deadline = time.monotonic() + 15.0  # the kernel reaps a killed group asynchronously
    while (left := _px4_pids(marker)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not left, f"PX4 processes left running: {left}"


# ---------------------------------------------------------------------- (a) the flight
def fly_vtol_flight(px4: Path, params: Path, tmp_path: Path,
                    px4_env: dict[str, str] | None = None) -> tuple[Path, dict[str, float],
                                                                  dict[str, float]]:
    """Fly arm, take-off to 30 m, forward transition, 30 s FW, back transition, land with
    ``sitl --px4`` and a pymavlink ground station; return the run directory, the events (PX4
    boot time, s) and the figures from the plant's truth.csv. ``px4_env``: extra
    ``PX4_PARAM_<NAME>`` variables (override the .params file; scripts/px4_flight.py uses them
    to try a tuning before writing it into the file)."""
    k = _free_instance()
    out = tmp_path / "run"
    env = {"PX4_PARAM_MIS_TAKEOFF_ALT": f"{TAKEOFF_ALT_M:g}", **(px4_env or {})}
    bridge = BridgeProc(["sitl", "--px4", str(px4), "--px4-params", str(params),
                         "--speed", "max", "--listen", f"tcpin://127.0.0.1:{4560 + k}",
                         "--out", str(out)], tmp_path, env=env)
    gcs = Gcs(14540 + k, k + 1)
    ev: dict[str, float] = {}
    try:
        bridge.wait_line(lambda ln: "booted in" in ln, "PX4 to boot", BOOT_S)
        gcs.wait("PX4's heartbeat", lambda: gcs.hb is not None)
        for mid, us in ((33, 50_000), (245, 100_000)):  # GLOBAL_POSITION_INT, EXT_SYS_STATE
            gcs.stream(mid, us)
        gcs.wait("telemetry", lambda: gcs.vtol is not None and gcs.t_ms > 0)
        gcs.until_accepted("arm", MAV_CMD_COMPONENT_ARM_DISARM, 1)
        ev["arm"] = gcs.t_ms * 1e-3
        gcs.until_accepted("take-off", MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                           math.nan, math.nan, timeout_s=30.0)
        gcs.wait("30 m", lambda: gcs.alt_m > TAKEOFF_ALT_M - 1.0)
        t_alt = gcs.t_ms
        gcs.wait("the climb to settle", lambda: gcs.t_ms > t_alt + 5000)
        ev["fw_cmd"] = gcs.t_ms * 1e-3
        gcs.until_accepted("forward transition", MAV_CMD_DO_VTOL_TRANSITION, VTOL_FW)
        gcs.wait("fixed wing", lambda: gcs.vtol == VTOL_FW)
        ev["fw_done"] = gcs.t_ms * 1e-3
        gcs.wait("the cruise", lambda: gcs.t_ms * 1e-3 > ev["fw_done"] + CRUISE_S)
        ev["mc_cmd"] = gcs.t_ms * 1e-3
        gcs.until_accepted("back transition", MAV_CMD_DO_VTOL_TRANSITION, VTOL_MC)
        gcs.wait("multicopter", lambda: gcs.vtol == VTOL_MC)
        ev["mc_done"] = gcs.t_ms * 1e-3
        t_mc = gcs.t_ms
        gcs.wait("the hover to settle", lambda: gcs.t_ms > t_mc + 5000)
        gcs.until_accepted("land", MAV_CMD_NAV_LAND)
        gcs.wait("landed and disarmed", lambda: gcs.landed == LANDED_ON_GROUND
                 and gcs.armed is False)
        ev["disarmed"] = gcs.t_ms * 1e-3
    finally:
        gcs.close()
        rc = bridge.stop()
    assert rc == 0, bridge.stderr()[-2000:]
    _no_px4_left(f"{tmp_path}/hitl-bridge-px4-")  # this run's PX4 (TMPDIR is tmp_path)
    return out, ev, flight_figures(out, ev)


def flight_figures(out: Path, ev: dict[str, float]) -> dict[str, float]:
    """The figures of one flight from its run directory's truth.csv (plant truth)."""
    tr = _read_truth(out / "truth.csv")
    assert set(tr["epoch"]) == {1.0}
    t, h = tr["time_s"], -tr["d_m"]
    ground = tr["on_ground"] > 0.5
    changes = np.nonzero(np.diff(ground.astype(int)))[0] + 1
    figures: dict[str, float] = {}
    # ground contact only at take-off and landing: one lift-off, one touchdown
    assert len(changes) == 2 and not ground[changes[0]] and ground[changes[1]], \
        f"ground contact changes at {t[changes]}"
    t_off, t_td = t[changes[0]], t[changes[1]]
    assert ev["arm"] - 1.0 < t_off < ev["fw_cmd"] and ev["mc_done"] < t_td <= ev["disarmed"]
    air = (t >= t_off) & (t < t_td)

    def during(t0: float, t1: float) -> np.ndarray:
        return (t >= t0) & (t <= t1)

    figures["climb_m"] = float(h[during(t_off, ev["fw_cmd"])].max())
    w_tr = during(ev["fw_cmd"], ev["fw_done"])
    figures["fw_transition_max_roll_deg"] = float(np.abs(tr["roll_deg"][w_tr]).max())
    w_fw = during(ev["fw_cmd"], ev["fw_done"] + 5.0)
    h_fw0 = float(np.interp(ev["fw_cmd"], t, h))
    figures["fw_transition_loss_m"] = h_fw0 - float(h[w_fw].min())
    figures["fw_transition_climb_m"] = float(h[w_fw].max()) - h_fw0
    figures["fw_transition_5s_max_roll_deg"] = float(np.abs(tr["roll_deg"][w_fw]).max())
    w_cr = during(ev["fw_done"] + 5.0, ev["mc_cmd"])
    figures["cruise_airspeed_mean_m_s"] = float(tr["airspeed_m_s"][w_cr].mean())
    figures["cruise_airspeed_min_m_s"] = float(tr["airspeed_m_s"][w_cr].min())
    figures["cruise_alt_span_m"] = float(np.ptp(h[w_cr]))
    figures["cruise_alt_dev_m"] = float(np.abs(h[w_cr] - h_fw0).max())
    figures["cruise_max_roll_deg"] = float(np.abs(tr["roll_deg"][w_cr]).max())
    w_mc = during(ev["mc_cmd"], ev["mc_done"] + 5.0)
    h_mc0 = float(np.interp(ev["mc_cmd"], t, h))
    figures["mc_transition_climb_m"] = float(h[w_mc].max()) - h_mc0
    figures["mc_transition_loss_m"] = h_mc0 - float(h[w_mc].min())
    figures["max_abs_roll_deg"] = float(np.abs(tr["roll_deg"][air]).max())
    figures["max_abs_pitch_deg"] = float(np.abs(tr["pitch_deg"][air]).max())
    figures["touchdown_vd_m_s"] = float(tr["vd_m_s"][changes[1]])
    figures["transition_fw_s"] = ev["fw_done"] - ev["fw_cmd"]
    figures["transition_mc_s"] = ev["mc_done"] - ev["mc_cmd"]
    summary = json.loads((out / "summary.json").read_text())
    boot = summary["px4"]["boot_wall_s"]
    figures["lockstep_x_real_time"] = summary["sim_time_s"] / (summary["wall_time_s"] - boot)
    return figures


def test_px4_flies_a_vtol_flight_judged_on_the_plant_truth(tmp_path: Path) -> None:
    """One command (``sitl --px4``) starts PX4 with the .params at boot; a pymavlink ground
    station on PX4's API port arms, takes off to 30 m, transitions forward, cruises 30 s in
    FW, transitions back, lands; PX4 disarms by itself. Judged on the plant's truth.csv.

    Measured with configs/px4 tuned for this vehicle (PX4 main 752ecd3; three runs, figures
    within 0.2 m of each other): climb to 30.3 m; the forward transition (5.3 s) loses
    1.5 m and rolls at most 2.7-4.1 deg; FW cruise (a 300 m loiter) at 21.8 m/s true
    airspeed on average, 21.5 m/s at least, never more than 0.4 m from the altitude the
    transition started at; the back transition (20 s, it ends on VT_B_TRANS_DUR at ~8 m/s)
    climbs 1.2 m and loses 0.6 m; max |roll| 35.7 deg (the capture turn into the loiter, at
    FW_R_LIM), max |pitch| 24 deg (the multicopter stopping after the back transition, at
    MPC_TILTMAX_AIR); touchdown at 0.65-0.68 m/s. With 1040's gains (before the tuning) the same
    flight lost 10.5 m in the forward transition, banked to 41 deg right after it, spanned
    12 m in cruise, climbed 6.7 m in the back transition and rolled to 51.5 deg. The
    assertions are issue 9's goals; the forward transition's sink has the least margin.
    """
    assert PX4 is not None
    out, ev, figures = fly_vtol_flight(PX4, PARAMS, tmp_path)
    print("px4 flight figures (plant truth):",
          ", ".join(f"{k_}={v:.2f}" for k_, v in figures.items()))
    (tmp_path / "figures.txt").write_text(repr(figures))

    # issue 9's goals for the tuned configs/px4
    assert figures["fw_transition_loss_m"] <= 2.0
    assert figures["fw_transition_climb_m"] <= 2.0
    assert figures["fw_transition_max_roll_deg"] <= 10.0
    assert figures["cruise_alt_dev_m"] <= 3.0
    assert figures["mc_transition_climb_m"] <= 2.0
    assert figures["mc_transition_loss_m"] <= 2.0
    assert 0.0 < figures["touchdown_vd_m_s"] <= 1.0
    # the rest of the flight, with margin over what is measured
    assert 29.0 <= figures["climb_m"] <= 32.0
    assert 20.0 <= figures["cruise_airspeed_mean_m_s"] <= 24.0  # FW_AIRSPD_TRIM 21 m/s
    assert figures["cruise_airspeed_min_m_s"] >= 18.0  # far from the 12 m/s stall
    assert figures["max_abs_roll_deg"] <= 40.0  # FW_R_LIM 35 deg + overshoot
    assert figures["max_abs_pitch_deg"] <= 30.0  # MPC_TILTMAX_AIR 25 deg + overshoot

    # (issue 9 item 5) PX4's ULog of the run, next to summary.json and link.tlog
    from pyulog import ULog

    ulogs = sorted(out.glob("px4-*.ulg"))
    assert [u.name for u in ulogs] == ["px4-1.ulg"]
    assert (out / "summary.json").exists() and (out / "link.tlog").stat().st_size > 10**6
    ulog = ULog(str(ulogs[0]), ["estimator_status", "actuator_motors", "actuator_servos",
                               "vehicle_status"])
    topics = {d.name for d in ulog.data_list}
    assert {"estimator_status", "actuator_motors", "actuator_servos"} <= topics
    # logged from boot (SDLOG_MODE 2) over the whole flight, with the motors spinning
    assert ulog.last_timestamp * 1e-6 >= ev["disarmed"] - 1.0
    motors = next(d for d in ulog.data_list if d.name == "actuator_motors").data
    assert float(np.nanmax(motors["control[0]"])) > 0.2


# ---------------------------------------------------------------------- (b) + (c)
def test_px4_restarted_mid_run_gets_a_new_epoch_and_ground_stations_see_px4(
        tmp_path: Path) -> None:
    """The two-terminal procedure: ``hitl-bridge sitl`` alone, PX4 started beside it (with the
    .params as PX4_PARAM_ variables). MAVSDK on the API port and a QGroundControl-like
    pymavlink on 14550 see PX4's own heartbeat (autopilot 12, sysid k+1); PX4 arms; PX4 is
    stopped (the bridge keeps stepping, so it shuts down cleanly) and started again: the
    bridge starts epoch 2 and the new PX4 arms too."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.info import Info
    from pymavlink import mavutil

    k = _free_instance()
    bridge = BridgeProc(["sitl", "--listen", f"tcpin://127.0.0.1:{4560 + k}", "--speed",
                         "max", "--summary-json", str(tmp_path / "s.json")], tmp_path)
    bridge.wait_line(lambda ln: "listening on" in ln, "the bridge to listen", BOOT_S)
    assert PX4 is not None
    env = param_env(read_param_file(PARAMS))
    env["PX4_SIM_SPEED_FACTOR"] = "10"
    px4 = Px4Process(find_px4(PX4), k, env=env, log_path=tmp_path / "px4.log",
                     workdir=tmp_path / f"px4-wd-{k}")
    marker = str(tmp_path / f"px4-wd-{k}")
    gcs = Gcs(14540 + k, k + 1)
    ms: Any = None
    try:
        px4.start()
        gcs.wait("PX4's heartbeat", lambda: gcs.hb is not None, BOOT_S)
        assert gcs.hb.autopilot == MAV_AUTOPILOT_PX4

        # (c) QGroundControl's port: PX4 sends its GCS link to UDP 14550
        qgc = mavutil.mavlink_connection("udpin:0.0.0.0:14550", source_system=255,
                                         source_component=190)
        try:
            hb = None
            deadline = time.monotonic() + 30
            while (hb is None or hb.get_srcSystem() != k + 1) and time.monotonic() < deadline:
                hb = qgc.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        finally:
            qgc.close()
        assert hb is not None and hb.get_srcSystem() == k + 1
        assert hb.autopilot == MAV_AUTOPILOT_PX4 and hb.get_srcComponent() == 1
        gcs.close()  # MAVSDK takes the API port now
        # (c) MAVSDK as a PX4 SITL script connects
        ms = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        ms.add_any_connection(f"udpin://0.0.0.0:{14540 + k}")
        system = ms.first_autopilot(30.0)
        assert system is not None
        version = Info(system).get_version()
        assert version is not None  # AUTOPILOT_VERSION answered by PX4 itself
        ms.destroy()
        ms = None
        gcs = Gcs(14540 + k, k + 1)
        gcs.wait("PX4's heartbeat", lambda: gcs.hb is not None)
        gcs.until_accepted("arm (epoch 1)", MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.wait("armed", lambda: gcs.armed is True)

        px4.request_stop()  # the bridge (another process) keeps stepping PX4's clock
        deadline = time.monotonic() + 60
        while px4.poll() is None:
            assert time.monotonic() < deadline, "PX4 did not shut down"
            time.sleep(0.1)
        assert not px4.killed  # it finished its shutdown: the clock kept running
        bridge_err = bridge.stderr()
        assert "epoch 2" not in bridge_err

        gcs.close()
        gcs = Gcs(14540 + k, k + 1)
        px4.start()
        deadline = time.monotonic() + BOOT_S
        while "epoch 2 starts" not in bridge.stderr():
            assert time.monotonic() < deadline, "no epoch 2"
            assert px4.poll() is None, px4.last_line(3)
            time.sleep(0.1)
        gcs.wait("PX4's heartbeat after the restart", lambda: gcs.hb is not None, BOOT_S)
        gcs.until_accepted("arm (epoch 2)", MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.wait("armed again", lambda: gcs.armed is True)
    finally:
        if ms is not None:
            ms.destroy()
        gcs.close()
        px4.request_stop()
        deadline = time.monotonic() + 60
        while px4.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        px4.kill()
        rc = bridge.stop()
    assert rc == 0
    _no_px4_left(marker)
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["epochs"] == 2 and s["bridge"]["disconnects"] >= 1


# ---------------------------------------------------------------------- (d) two instances
def test_two_instances_side_by_side(tmp_path: Path) -> None:
    """``--instances 2``: two plants and two PX4, each with its simulator port, MAV_SYS_ID,
    API port, log, truth and ULog; both stop with the bridge at --duration, cleanly."""
    k = _free_instance(2)
    out = tmp_path / "run"
    bridge = BridgeProc(["sitl", "--px4", str(PX4), "--px4-params", str(PARAMS),
                         "--instances", "2", "--speed", "max", "--duration", "20",
                         "--listen", f"tcpin://127.0.0.1:{4560 + k}", "--out", str(out)],
                        tmp_path)
    gcs = [Gcs(14540 + k + i, k + 1 + i) for i in range(2)]
    try:
        for i in range(2):
            def booted(ln: str, i: int = i) -> bool:
                return f"instance {i}: PX4" in ln and "booted" in ln

            bridge.wait_line(booted, f"PX4 {i} to boot", BOOT_S)
        for g in gcs:
            g.wait(f"sysid {g.sysid}'s heartbeat", lambda g=g: g.hb is not None)  # type: ignore[misc]
            assert g.hb.autopilot == MAV_AUTOPILOT_PX4
        rc = bridge.proc.wait(timeout=FLIGHT_STAGE_S)  # --duration ends it
    finally:
        for g in gcs:
            g.close()
        rc = bridge.stop()
    assert rc == 0, bridge.stderr()[-2000:]
    _no_px4_left(f"{tmp_path}/hitl-bridge-px4-")
    err = bridge.stderr()
    for i in range(2):
        d = out / f"instance-{i}"
        s = json.loads((d / "summary.json").read_text())
        assert s["sim_port"] == 4560 + k + i and s["px4_instance"] == k + i
        assert s["epochs"] == 1 and s["sim_time_s"] >= 20.0
        assert s["px4"]["exit_code"] == 0 and not s["px4"]["killed"]
        assert s["px4"]["ulogs"] == ["px4-1.ulg"] and (d / "px4-1.ulg").stat().st_size > 10**5
        assert f"instance: {k + i}" in (d / "px4.log").read_text()
        assert f"heartbeat sysid {k + 1 + i} compid 1 (autopilot 12" in err
        tr = _read_truth(d / "truth.csv")
        assert tr["time_s"][-1] >= 20.0 and np.all(tr["on_ground"] == 1)  # never armed


# ---------------------------------------------------------------------- (e) bad input
def _bad_run(tmp_path: Path, args: list[str], env: dict[str, str] | None = None,
             timeout_s: float = 240.0) -> str:
    """Run ``sitl`` expecting exit 2 with exactly one ``error:`` line; returns it."""
    full_env = dict(os.environ, TMPDIR=str(tmp_path), **(env or {}))
    p = subprocess.run([PY, "-m", "hitl_bridge", "sitl", *args], cwd=ROOT, env=full_env,
                       capture_output=True, text=True, timeout=timeout_s)
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert p.returncode == 2 and len(errors) == 1, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
    _no_px4_left(f"{tmp_path}/hitl-bridge-px4-")
    assert not list(tmp_path.glob("hitl-bridge-px4-*")), "a PX4 working directory was left"
    return errors[0]


@pytest.mark.parametrize("what", ["missing", "directory", "elf", "script"])
def test_px4_path_that_is_not_px4(tmp_path: Path, what: str) -> None:
    path = {"missing": tmp_path / "nowhere" / "px4", "directory": tmp_path,
            "elf": Path(sys.executable).resolve(), "script": tmp_path / "run.sh"}[what]
    if what == "script":
        path.write_text("#!/bin/sh\necho hello\n")
        path.chmod(0o755)
    k = _free_instance()
    line = _bad_run(tmp_path, ["--px4", str(path), "--listen", f"tcpin://127.0.0.1:{4560 + k}",
                               "--out", str(tmp_path / "run")])
    assert str(path) in line
    assert ("no such file" in line) if what == "missing" else ("not" in line and "PX4" in line)


def test_px4_that_exits_during_boot_shows_its_last_line(tmp_path: Path) -> None:
    k = _free_instance()
    line = _bad_run(tmp_path, ["--px4", str(PX4), "--speed", "max", "--listen",
                               f"tcpin://127.0.0.1:{4560 + k}", "--out", str(tmp_path / "run")],
                    env={"PX4_SYS_AUTOSTART": "99999"})  # no such airframe: rcS exits
    assert "exited during boot" in line and "no autostart file found" in line
    assert (tmp_path / "run" / "px4.log").exists()


def test_simulator_port_in_use(tmp_path: Path) -> None:
    k = _free_instance()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 4560 + k))
        s.listen()
        line = _bad_run(tmp_path, ["--px4", str(PX4), "--listen",
                                   f"tcpin://127.0.0.1:{4560 + k}", "--out", str(tmp_path)])
    assert f"{4560 + k}" in line and "in use" in line


def test_unknown_parameter_name(tmp_path: Path) -> None:
    bad = tmp_path / "bad.params"
    bad.write_text(PARAMS.read_text() + "1\t1\tNO_SUCH_PARAM\t1\t6\n")
    k = _free_instance()
    line = _bad_run(tmp_path, ["--px4", str(PX4), "--px4-params", str(bad), "--listen",
                               f"tcpin://127.0.0.1:{4560 + k}", "--out", str(tmp_path / "run")])
    assert "NO_SUCH_PARAM" in line and str(bad) in line


# ---------------------------------------------------------------------- bench (issue 9 item 6)
def test_bench_reports_lockstep_speed_against_px4_and_a_bare_peer() -> None:
    """``hitl-bridge bench --only px4``'s keys, with short windows: both phases lock and step
    PX4 (the figures themselves depend on the machine's load; README has the measured ones)."""
    from hitl_bridge.bench import px4 as bench_px4

    got = bench_px4.run(settle_s=2.0, window_s=4.0, repeats=1)
    assert set(got) == {"px4_lockstep_steps_per_s", "px4_lockstep_bare_steps_per_s",
                        "px4_lockstep_ratio_to_bare", "px4_lockstep_bridge_cpu_us_per_step",
                        "px4_lockstep_steps_per_s_min", "px4_lockstep_bare_steps_per_s_min",
                        "px4_lockstep_repeats"}
    assert got["px4_lockstep_steps_per_s"] > 50 and got["px4_lockstep_bare_steps_per_s"] > 50
    assert 0 < got["px4_lockstep_ratio_to_bare"] < 10
    # one run of each: the best is the slowest
    assert got["px4_lockstep_repeats"] == 1
    assert got["px4_lockstep_steps_per_s_min"] == got["px4_lockstep_steps_per_s"]
    assert got["px4_lockstep_bare_steps_per_s_min"] == got["px4_lockstep_bare_steps_per_s"]
    _no_px4_left("hitl-bridge-bench-px4-")
