"""PX4's own failsafes against the plant's faults (marker ``px4``): with ``SYS_FAILURE_EN`` 1,
MAV_CMD_INJECT_FAILURE sent to PX4 as MAVSDK's ``failure.inject`` sends it, judged on the
plant's truth (``truth.csv``), on what PX4 sends to the simulator (``link.tlog``) and on what
PX4 reports: HEARTBEAT custom_mode on its API link, and its messages (the texts it sends a
ground station as STATUSTEXT; the API link, MAVLink's onboard mode, carries none of them) and
topics from its ULog of the run.

Where PX4 acts (PX4 main 752ecd3, the build in ../shared/px4-sitl): simulator_mavlink handles
the sensor units itself ("CMD_INJECT_FAILURE, airspeed off" / "GPS off": it stops publishing
what the simulator sends, so the bridge's HIL_GPS and HIL_SENSOR keep flowing and PX4 ignores
them). A motor OFF it accepts and does nothing with in this build (the vehicle held 30 m for
165 s after it), so the motor is lost on the plant instead (``sitl --faults``, the bridge's
scenario faults). Two flights, the fewest that are honest: the sensor faults share one (the
airspeed in FW, then back in MC, GPS in the hover), the motor loss needs its own (the vehicle
is not flyable after it).

Every wait is an event with a wall-clock ceiling (see tests/bridge/test_px4_sitl.py).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_px4_sitl import (  # type: ignore[import-not-found]  # the sibling test module
    _WHY,
    BOOT_S,
    LANDED_ON_GROUND,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_VTOL_TRANSITION,
    MAV_CMD_NAV_TAKEOFF,
    PARAMS,
    PX4,
    VTOL_FW,
    VTOL_MC,
    BridgeProc,
    Gcs,
    _free_instance,
    _no_px4_left,
    _read_truth,
)

pytestmark = [pytest.mark.px4, pytest.mark.network,
              pytest.mark.skipif(PX4 is None, reason=_WHY)]

MAV_CMD_INJECT_FAILURE = 420
UNIT_GPS, UNIT_AIRSPEED = 4, 8
TYPE_OK, TYPE_OFF = 0, 1
ALT_M = 30.0
#: PX4 reaches 30 m and settles about 24 s of sim time after boot on a quiet machine; on one
#: running two test suites at once, 45.7 s (the arm and take-off commands go out on the
#: ground station's wall clock while the sim runs at full speed): the fault comes at 70 s,
#: whatever the machine, and the hover holds until then
MOTOR_AT_S = 70.0
NAV_DESCEND = 12  # vehicle_status NAVIGATION_STATE_DESCEND
NAV_LOITER = 4  # NAVIGATION_STATE_AUTO_LOITER (Hold)


class FaultGcs(Gcs):  # type: ignore[misc]  # Gcs: from the sibling test module
    """The ground station of tests/bridge/test_px4_sitl.py that also keeps PX4's mode changes and
    STATUSTEXTs with the vehicle time (s) they came at."""

    def __init__(self, port: int, sysid: int) -> None:
        super().__init__(port, sysid)
        self.modes: list[tuple[float, int, int]] = []
        self.timed_texts: list[tuple[float, str]] = []

    def pump(self, timeout_s: float = 0.2) -> None:
        n_texts = len(self.texts)
        hb = self.hb
        super().pump(timeout_s)
        t = self.t_ms * 1e-3
        self.timed_texts += [(t, x) for x in self.texts[n_texts:]]
        new = self.hb
        if new is not None and new is not hb:
            mode = ((new.custom_mode >> 16) & 0xFF, (new.custom_mode >> 24) & 0xFF)
            if not self.modes or self.modes[-1][1:] != mode:
                self.modes.append((t, *mode))

    def texts_after(self, t_s: float) -> list[str]:
        return [x for t, x in self.timed_texts if t >= t_s]

    def modes_after(self, t_s: float) -> list[tuple[int, int]]:
        return [(main, sub) for t, main, sub in self.modes if t >= t_s]


def _start(tmp_path: Path, extra: list[str] | None = None
           ) -> tuple[BridgeProc, FaultGcs, Path]:
    k = _free_instance()
    out = tmp_path / "run"
    env = {"PX4_PARAM_MIS_TAKEOFF_ALT": f"{ALT_M:g}", "PX4_PARAM_SYS_FAILURE_EN": "1"}
    bridge = BridgeProc(["sitl", "--px4", str(PX4), "--px4-params", str(PARAMS),
                         "--speed", "max", "--listen", f"tcpin://127.0.0.1:{4560 + k}",
                         "--out", str(out), *(extra or [])], tmp_path, env=env)
    gcs = FaultGcs(14540 + k, k + 1)
    bridge.wait_line(lambda ln: "booted in" in ln, "PX4 to boot", BOOT_S)
    gcs.wait("PX4's heartbeat", lambda: gcs.hb is not None)
    for mid, us in ((33, 50_000), (245, 100_000)):  # GLOBAL_POSITION_INT, EXT_SYS_STATE
        gcs.stream(mid, us)
    gcs.wait("telemetry", lambda: gcs.vtol is not None and gcs.t_ms > 0)
    return bridge, gcs, out


def _take_off(gcs: FaultGcs) -> None:
    gcs.until_accepted("arm", MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.until_accepted("take-off", MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                       math.nan, math.nan, timeout_s=30.0)
    gcs.wait(f"{ALT_M:g} m", lambda: gcs.alt_m > ALT_M - 1.0)
    t = gcs.t_ms
    gcs.wait("the climb to settle", lambda: gcs.t_ms > t + 5000)


def _after(gcs: FaultGcs, seconds: float, what: str) -> None:
    t = gcs.t_ms
    gcs.wait(what, lambda: gcs.t_ms > t + 1000.0 * seconds)


def _finish(bridge: BridgeProc, gcs: FaultGcs, tmp_path: Path) -> None:
    gcs.close()
    rc = bridge.stop()
    assert rc == 0, bridge.stderr()[-2000:]
    # our PX4 only (its working directory is under TMPDIR = tmp_path): others may share the
    # machine
    _no_px4_left(f"{tmp_path}/hitl-bridge-px4-")


def _mode_name(main: int, sub: int) -> str:
    names = {(2, 0): "ALTCTL", (3, 0): "POSCTL", (4, 2): "TAKEOFF", (4, 3): "HOLD",
             (4, 4): "MISSION", (4, 5): "RTL", (4, 6): "LAND", (4, 10): "VTOL_TAKEOFF"}
    return names.get((main, sub), f"{main}/{sub}")


def _reaction(tr: dict[str, np.ndarray], t0: float, t1: float) -> dict[str, Any]:
    """Plant truth between t0 and t1 (s): altitude lost, largest |roll|, |pitch|, and the
    first touchdown after t0 (time, vertical speed)."""
    t, h = tr["time_s"], -tr["d_m"]
    w = (t >= t0) & (t <= t1)
    h0 = float(np.interp(t0, t, h))
    ground = tr["on_ground"] > 0.5
    td = np.nonzero(ground & (t > t0))[0]
    out: dict[str, Any] = {
        "altitude_at_fault_m": h0, "altitude_lost_m": h0 - float(h[w].min()),
        "max_roll_deg": float(np.abs(tr["roll_deg"][w]).max()),
        "max_pitch_deg": float(np.abs(tr["pitch_deg"][w]).max()),
        "touchdown_after_s": None, "touchdown_vd_m_s": None,
    }
    if len(td):
        i = int(td[0])
        out["touchdown_after_s"] = float(t[i] - t0)
        out["touchdown_vd_m_s"] = float(tr["vd_m_s"][max(i - 1, 0)])
    return out


def test_px4_reacts_to_an_airspeed_failure_in_fw_and_a_gps_loss_in_hover(
        tmp_path: Path) -> None:
    """One flight: 30 m, forward transition, airspeed OFF in FW cruise (PX4's airspeed
    selector: a failure warning, the vehicle flies on without it), back transition, GPS OFF
    in the hover (PX4's position-loss failsafe: a mode change, a descent to the ground)."""
    assert PX4 is not None
    bridge, gcs, out = _start(tmp_path)
    ev: dict[str, float] = {}
    try:
        _take_off(gcs)
        gcs.until_accepted("forward transition", MAV_CMD_DO_VTOL_TRANSITION, VTOL_FW)
        gcs.wait("fixed wing", lambda: gcs.vtol == VTOL_FW)
        _after(gcs, 10.0, "FW cruise")
        ev["airspeed"] = gcs.t_ms * 1e-3
        assert gcs.command(MAV_CMD_INJECT_FAILURE, UNIT_AIRSPEED, TYPE_OFF, 0) == 0
        _after(gcs, 20.0, "20 s of FW without airspeed")
        ev["airspeed_end"] = gcs.t_ms * 1e-3
        texts_air = gcs.texts_after(ev["airspeed"])
        modes_air = gcs.modes_after(ev["airspeed"])
        gcs.until_accepted("back transition", MAV_CMD_DO_VTOL_TRANSITION, VTOL_MC)
        gcs.wait("multicopter", lambda: gcs.vtol == VTOL_MC)
        # after the back transition PX4's Hold flies back to its hold point at about 5 m/s:
        # the loss is a loss in the hover only once it got there (on 2026-12-22, cut 8 s after
        # the transition at 5 m/s, the dead-reckoned estimate pitched it to 10.9 deg before
        # the failsafe)
        gcs.wait("the hover to settle (ground speed under 0.5 m/s)",
                 lambda: gcs.ground_speed_m_s < 0.5, 600.0)
        _after(gcs, 3.0, "3 s of the settled hover")
        ev["gps"] = gcs.t_ms * 1e-3
        assert gcs.command(MAV_CMD_INJECT_FAILURE, UNIT_GPS, TYPE_OFF, 0) == 0
        gcs.wait("landed", lambda: gcs.landed == LANDED_ON_GROUND, 400.0)
        ev["landed"] = gcs.t_ms * 1e-3
        _after(gcs, 3.0, "the disarm after landing")
    finally:
        texts, modes = list(gcs.timed_texts), list(gcs.modes)
        _finish(bridge, gcs, tmp_path)
    tr = _read_truth(out / "truth.csv")
    air = _reaction(tr, ev["airspeed"], ev["airspeed_end"])
    gps = _reaction(tr, ev["gps"], ev["landed"] + 3.0)
    print("PX4 texts:", texts)
    print("PX4 modes:", [(round(t, 1), _mode_name(a, b)) for t, a, b in modes])
    print("airspeed OFF in FW:", air, "texts", texts_air, "modes", modes_air)
    print("GPS OFF in hover:", gps, "modes", [_mode_name(*m) for m in gcs.modes_after(ev["gps"])])
    t = tr["time_s"]
    w = (t >= ev["airspeed"] + 5.0) & (t <= ev["airspeed_end"])
    print("FW without airspeed: true airspeed", float(tr["airspeed_m_s"][w].min()), "-",
          float(tr["airspeed_m_s"][w].max()))
    said = _ulog_messages(out)
    print("PX4 said (ULog) after the airspeed fault:",
          [x for t_, x in said if t_ >= ev["airspeed"]])
    ulog = _ulog(out, ["airspeed_validated", "vehicle_status"])
    # airspeed: simulator_mavlink blocks the sensor, the airspeed selector declares it failed
    # within ASPD_FS_T_STOP and drops it (airspeed_source DISABLED: the FW controller flies
    # on pitch and throttle alone); PX4 stays in its mode, as the stand-in does
    t_air = _first(said, "Airspeed sensor failure detected", ev["airspeed"])
    assert t_air is not None and t_air - ev["airspeed"] < 5.0, said
    src = ulog["airspeed_validated"]
    after = src["timestamp"] * 1e-6 > t_air + 0.5
    assert np.all(src["airspeed_source"][after & (src["timestamp"] * 1e-6 < ev["airspeed_end"])]
                  == -1)
    assert not modes_air  # no mode change
    assert float(tr["airspeed_m_s"][w].min()) > 14.0  # far from the stall, on the truth
    assert air["altitude_lost_m"] < 10.0
    # GPS: the position becomes invalid after the EKF's GPS timeout, PX4's failsafe makes it
    # Descend ("blind land", nav_state DESCEND, shown to the ground station as AUTO_LAND) and
    # it comes down level to the ground and disarms
    t_gps = _first(said, "Failsafe", ev["gps"])
    assert t_gps is not None, said
    vs = ulog["vehicle_status"]
    nav_after = vs["nav_state"][vs["timestamp"] * 1e-6 >= t_gps - 0.5]
    assert NAV_DESCEND in set(int(x) for x in nav_after)
    after_gps = [_mode_name(*m) for m in gcs.modes_after(ev["gps"])]
    assert after_gps[:1] == ["LAND"], after_gps
    assert gps["touchdown_after_s"] is not None
    assert gps["touchdown_vd_m_s"] < 1.5
    assert gps["max_roll_deg"] < 10.0 and gps["max_pitch_deg"] < 10.0
    (tmp_path / "figures.txt").write_text(repr({
        "airspeed": {**air, "detected_after_s": t_air - ev["airspeed"]},
        "gps": {**gps, "failsafe_after_s": t_gps - ev["gps"]}}))
    print("figures:", (tmp_path / "figures.txt").read_text())


def _ulog(out: Path, topics: list[str]) -> dict[str, Any]:
    from pyulog import ULog

    (path,) = sorted(out.glob("px4-*.ulg"))
    u = ULog(str(path), topics)
    return {d.name: d.data for d in u.data_list if d.multi_id == 0}


def _ulog_messages(out: Path) -> list[tuple[float, str]]:
    """PX4's log messages (the texts it sends as STATUSTEXT) with PX4's boot time, s."""
    from pyulog import ULog

    (path,) = sorted(out.glob("px4-*.ulg"))
    u = ULog(str(path), [])
    return [(m.timestamp * 1e-6, m.message.strip()) for m in u.logged_messages]


def _first(said: list[tuple[float, str]], text: str, t0: float) -> float | None:
    return next((t for t, x in said if t >= t0 and text in x), None)


def test_px4_reacts_to_a_lift_motor_failure_in_hover(tmp_path: Path) -> None:
    """A second flight: a 30 m hover, lift_1 lost on the plant (``sitl --faults``, sim time
    MOTOR_AT_S, when PX4 has held the hover for several seconds). PX4's own motor injection
    (MAV_CMD_INJECT_FAILURE 101/OFF) is no help here: this build accepts it and flies on with
    all four rotors (tried: 30 m held for 165 s after it), so the motor is lost where a real
    one is, in the plant. The truth says what became of the vehicle; PX4's messages and
    vehicle_status what it made of it."""
    assert PX4 is not None
    faults = tmp_path / "faults.yaml"
    faults.write_text("kind: faults\nfaults:\n"
                      f"  - {{target: lift_1, type: lost, start_s: {MOTOR_AT_S}}}\n")
    bridge, gcs, out = _start(tmp_path, ["--faults", str(faults)])
    ev: dict[str, float] = {}
    try:
        _take_off(gcs)
        assert gcs.t_ms * 1e-3 < MOTOR_AT_S - 3.0, "the hover came too late"
        gcs.wait("the fault", lambda: gcs.t_ms * 1e-3 > MOTOR_AT_S)
        gcs.wait("on the ground or 60 s", lambda: gcs.landed == LANDED_ON_GROUND
                 or gcs.alt_m < 0.5 or gcs.t_ms * 1e-3 > MOTOR_AT_S + 60.0, 400.0)
        ev["down"] = gcs.t_ms * 1e-3
        _after(gcs, 3.0, "what PX4 says after it")
    finally:
        modes = list(gcs.modes)
        _finish(bridge, gcs, tmp_path)
    tr = _read_truth(out / "truth.csv")
    r = _reaction(tr, MOTOR_AT_S, ev["down"] + 3.0)
    said = [(t, x) for t, x in _ulog_messages(out) if t >= MOTOR_AT_S - 0.5]
    vs = _ulog(out, ["vehicle_status"])["vehicle_status"]
    nav = [int(x) for x in vs["nav_state"][vs["timestamp"] * 1e-6 >= MOTOR_AT_S]]
    print("lift_1 lost in a PX4 hover:", r)
    print("PX4 said:", said)
    print("PX4 modes:", [(round(t, 1), _mode_name(a, b)) for t, a, b in modes])
    print("PX4 nav_state after:", sorted(set(nav)))
    (tmp_path / "figures.txt").write_text(repr({"motor": r, "said": said}))
    # Measured: within 1 s roll 40 deg, pitch -43 deg, yaw -43 deg; the ground 4.2 s after the
    # loss at 9.1 m/s, still armed, PX4 silent and in its mode. Without ESC telemetry PX4's
    # failure detector has no motor check (FD_ACT_EN needs esc_status), and the attitude
    # check (FD_FAIL_R / FD_FAIL_P, 60 deg) is not reached before the ground is.
    assert r["altitude_lost_m"] > 20.0
    assert r["touchdown_after_s"] is not None and r["touchdown_vd_m_s"] > 5.0
    assert max(r["max_roll_deg"], r["max_pitch_deg"]) > 30.0
    t_down = MOTOR_AT_S + r["touchdown_after_s"]
    assert not [x for t, x in said if t < t_down and "ailsafe" in x], said
    assert set(nav) == {NAV_LOITER}, nav  # no failsafe mode before or after the crash
