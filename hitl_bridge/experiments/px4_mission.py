"""PX4's stock controllers on the paper's mission: the PX4 row of Tables 6-7 (issue 9 item 4).

The paper's mission profile (:mod:`hitl_bridge.autopilot.commander.mission`: take-off to 150 m,
forward transition, fixed-wing cruise at 21 m/s, back transition, landing) as a PX4 mission
uploaded over MAVLink and flown by a stock PX4 SITL through ``hitl-bridge sitl --px4`` (a child
process, lockstep, ``--speed max`` by default), with ``configs/px4/dual_system_hybrid.params``:

* ``NAV_VTOL_TAKEOFF`` to the mission altitude (PX4 climbs as a multicopter at the take-off
  point, transitions towards the item's position, :data:`TAKEOFF_NE_M`, and flies there);
* ``NAV_WAYPOINT`` legs (:data:`LEGS_NE_M`: 1 km north, 400 m east, 1 km south, at the mission
  altitude), about the paper's 108 s of cruise at 21 m/s;
* ``NAV_VTOL_LAND`` at :data:`LAND_NE_M` (PX4 flies there in FW, transitions back on the way
  so that it stops over the point, descends and lands; it disarms by itself).

PX4 has no place for the paper's roll program (φ_d = 10 sin(π/10 (t − 78)) deg): its own
guidance makes the attitude setpoint, and the legs' turns give the roll. So the metric is
PX4 tracking its **own** setpoint, as the stand-in's rows are each controller tracking its
own reference: a pymavlink ground station on PX4's API port streams ATTITUDE_TARGET (PX4's
``vehicle_attitude_setpoint``) at 50 Hz of PX4's clock, and the error is the plant's **true**
attitude (``truth.csv``, 50 Hz of sim time, the clock PX4 runs on in lockstep) minus the latest
setpoint (zero-order hold), wrapped to ±180 deg, while airborne; RMSE (deg) and ISE (deg²·s)
of :mod:`hitl_bridge.experiments.metrics`. Transitions: the segments where PX4's
EXTENDED_SYS_STATE says TRANSITION_TO_FW / TRANSITION_TO_MC, with the true altitude's largest
change from the segment's start (:func:`hitl_bridge.experiments.metrics.transitions`), as the
stand-in's.

The run directory holds the bridge's files (``summary.json``, ``truth.csv``, ``link.tlog``,
``px4.log``, ``px4-1.ulg``), ``px4_setpoints.csv`` (the ATTITUDE_TARGET and PX4's own ATTITUDE
estimate as received), ``px4_vtol.csv`` and ``px4_mission.json`` (the figures).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments import metrics
from hitl_bridge.experiments.scripted_flight import BridgeProcess, GroundStationClient

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]

PARAMS = CONFIG_DIR / "px4" / "dual_system_hybrid.params"
REPO_ROOT = CONFIG_DIR.parent
DEFAULT_PX4 = REPO_ROOT.parent / "shared" / "px4-sitl" / "run-px4-sitl"
ALTITUDE_M = 150.0  # PaperMissionParams.altitude_m
TAKEOFF_NE_M = (300.0, 0.0)
LEGS_NE_M = ((1000.0, 0.0), (1000.0, 400.0), (0.0, 400.0))
LAND_NE_M = (-300.0, 400.0)
#: wall-clock ceilings, far above what the events take (boot 5-60 s, the flight 1-4 min)
BOOT_S = 400.0
FLIGHT_S = 1800.0
AXES = ("roll", "pitch", "yaw")

_CMD_VTOL_TAKEOFF, _CMD_WAYPOINT, _CMD_VTOL_LAND = 84, 16, 85
_CMD_ARM, _CMD_SET_MODE = 400, 176
_PX4_MAIN_AUTO, _PX4_SUB_MISSION = 4, 4
_LANDED_ON_GROUND = 1
_VTOL_TRANSITION_FW, _VTOL_TRANSITION_MC = 1, 2


class Px4MissionError(RuntimeError):
    """The PX4 mission could not be flown (one line: what and PX4's last words)."""


def find_px4() -> tuple[Path | None, str]:
    """The PX4 to fly: ``HITL_BRIDGE_PX4``, else ``../shared/px4-sitl/run-px4-sitl`` beside
    the repository; (None, why) when there is neither."""
    env = os.environ.get("HITL_BRIDGE_PX4")
    if env:
        return Path(env), f"HITL_BRIDGE_PX4={env}"
    if DEFAULT_PX4.exists():
        return DEFAULT_PX4, str(DEFAULT_PX4)
    return None, (f"no PX4 SITL build (set HITL_BRIDGE_PX4 to a PX4 build directory, bin/px4 "
                  f"or run-px4-sitl; {DEFAULT_PX4} is absent)")


def _ne_to_lat_lon_e7(lat0_deg: float, lon0_deg: float, n_m: float, e_m: float
                      ) -> tuple[int, int]:
    from hitl_bridge.core.geodesy import ned_to_geodetic

    lat, lon, _ = ned_to_geodetic(n_m, e_m, 0.0, lat0_deg, lon0_deg, 0.0)
    return round(lat * 1e7), round(lon * 1e7)


def mission_items(lat0_deg: float, lon0_deg: float, altitude_m: float = ALTITUDE_M
                  ) -> list[tuple[int, tuple[float, float, float, float], int, int, float]]:
    """The mission (module doc) as (command, param1-4, lat_e7, lon_e7, relative alt m)."""
    nan = math.nan
    items = [(_CMD_VTOL_TAKEOFF, (0.0, 0.0, 0.0, nan), *_ne_to_lat_lon_e7(
        lat0_deg, lon0_deg, *TAKEOFF_NE_M), altitude_m)]
    for n, e in LEGS_NE_M:
        items.append((_CMD_WAYPOINT, (0.0, 0.0, 0.0, nan),
                      *_ne_to_lat_lon_e7(lat0_deg, lon0_deg, n, e), altitude_m))
    items.append((_CMD_VTOL_LAND, (0.0, 0.0, 0.0, nan),
                  *_ne_to_lat_lon_e7(lat0_deg, lon0_deg, *LAND_NE_M), altitude_m))
    return items


def fly(px4: Path, out: str | Path, *, params: Path = PARAMS, speed: str = "max",
        altitude_m: float = ALTITUDE_M) -> dict[str, Any]:
    """Fly the mission (module doc) with the PX4 at ``px4`` into run directory ``out``; return
    the figures (also ``out/px4_mission.json``). Raises :class:`Px4MissionError`."""
    from hitl_bridge.bridge.px4_launch import free_px4_instance

    out = Path(out)
    k = free_px4_instance()
    if k is None:
        raise Px4MissionError("no free PX4 instance (ports 4560+k / 14540+k in use)")
    t0 = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    bridge = BridgeProcess(["sitl", "--px4", str(px4), "--px4-params", str(params), "--speed",
                            speed, "--listen", f"tcpin://127.0.0.1:{4560 + k}", "--out",
                            str(out)], out / "bridge.err", error=Px4MissionError)
    gcs = GroundStationClient(14540 + k, k + 1, error=Px4MissionError)
    try:
        bridge.wait_line(lambda ln: "booted in" in ln, "PX4 to boot", BOOT_S)
        gcs.wait("PX4's heartbeat", lambda: gcs.armed is not None, 120.0)
        for mid, us in ((83, 20_000), (30, 20_000), (245, 20_000), (33, 100_000)):
            gcs.stream(mid, us)  # ATTITUDE_TARGET, ATTITUDE, EXT_SYS_STATE
        gcs.wait("PX4's position", lambda: gcs.lat_lon is not None and gcs.vtol is not None,
                 120.0)
        assert gcs.lat_lon is not None
        gcs.upload(mission_items(*gcs.lat_lon, altitude_m))
        gcs.until_accepted("Mission mode", _CMD_SET_MODE, 1, _PX4_MAIN_AUTO, _PX4_SUB_MISSION,
                           timeout_s=60.0)
        gcs.until_accepted("arm", _CMD_ARM, 1, timeout_s=240.0)  # EKF2 aligning first
        t_arm = gcs.t_ms
        gcs.wait("the lift-off", lambda: gcs.landed not in (None, _LANDED_ON_GROUND), 120.0)
        gcs.wait("landed and disarmed", lambda: gcs.landed == _LANDED_ON_GROUND
                 and gcs.armed is False and gcs.t_ms > t_arm + 10_000, FLIGHT_S)
    finally:
        gcs.close()
        rc = bridge.stop()
    if rc != 0:
        raise Px4MissionError(f"hitl-bridge sitl exited {rc}: {bridge.last_error()}")
    _write_records(out, gcs)
    fig = figures(out)
    fig["wall_s"] = time.monotonic() - t0
    fig["px4"] = str(px4)
    (out / "px4_mission.json").write_text(json.dumps(fig, indent=1, default=str) + "\n")
    return fig


def _write_records(out: Path, gcs: GroundStationClient) -> None:
    with (out / "px4_setpoints.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("kind", "time_s", "a", "b", "c", "d"))
        w.writerows(("target", *r) for r in gcs.targets)
        w.writerows(("attitude", *r, "") for r in gcs.attitude)
    with (out / "px4_vtol.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("time_s", "vtol_state", "landed_state"))
        w.writerows(gcs.vtol_log)


def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open() as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def _euler_deg(q: F64) -> F64:
    """(n, 3) roll, pitch, yaw (deg) of (n, 4) unit quaternions w, x, y, z (ZYX)."""
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.asarray(np.degrees(np.stack([roll, pitch, yaw], axis=1)), dtype=np.float64)


def _wrap(x: F64) -> F64:
    return np.asarray((x + 180.0) % 360.0 - 180.0, dtype=np.float64)


def figures(out: Path) -> dict[str, Any]:
    """Tables 6-7's figures of a PX4 mission run directory (module doc)."""
    head, rows = _read_csv(out / "truth.csv")
    tr = np.array(rows, dtype=float)
    col = {h: tr[:, i] for i, h in enumerate(head)}
    keep = col["epoch"] == 1.0
    t_all = col["time_s"][keep]
    # the 50 Hz grid (truth.csv also has a row at every ground-contact change)
    grid = np.isclose(np.round(t_all * 50.0), t_all * 50.0, atol=1e-3)
    _, first = np.unique(np.round(t_all * 50.0), return_index=True)
    sel = np.zeros(t_all.size, dtype=bool)
    sel[first] = True
    sel &= grid
    t = t_all[sel]
    dt = 0.02
    h = -col["d_m"][keep][sel]
    airborne = col["on_ground"][keep][sel] < 0.5
    truth = np.stack([col[f"{a}_deg"][keep][sel] for a in AXES], axis=1)

    _, srows = _read_csv(out / "px4_setpoints.csv")
    tgt = np.array([[float(v) for v in r[1:6]] for r in srows if r[0] == "target"])
    att = np.array([[float(v) for v in r[1:5]] for r in srows if r[0] == "attitude"])
    _, vrows = _read_csv(out / "px4_vtol.csv")
    if len(tgt) == 0 or len(att) == 0 or not vrows or not airborne.any():
        raise Px4MissionError(f"{out}: no flight to measure ({len(tgt)} ATTITUDE_TARGET, "
                              f"{len(att)} ATTITUDE, {len(vrows)} EXTENDED_SYS_STATE received, "
                              f"{int(airborne.sum())} airborne truth samples)")
    order = np.argsort(tgt[:, 0], kind="stable")
    tgt = tgt[order]
    t_sp, sp = tgt[:, 0], _euler_deg(tgt[:, 1:5])
    i = np.searchsorted(t_sp, t, side="right") - 1
    fresh = (i >= 0) & (t - t_sp[np.maximum(i, 0)] <= 0.1)  # a setpoint at most 100 ms old
    use = airborne & fresh
    err = _wrap(truth[use] - sp[np.maximum(i, 0)][use])
    out_m: dict[str, dict[str, float]] = {}
    for k_, a in enumerate(AXES):
        out_m[a] = {"rmse_deg": metrics.rmse(err[:, k_]), "ise_deg2_s": metrics.ise(err[:, k_],
                                                                                   dt)}
    # PX4's own estimate against the truth at the same instants: the clocks agree
    att = att[np.argsort(att[:, 0], kind="stable")]
    est = np.degrees(att[:, 1:4])
    ja = np.clip(np.searchsorted(t, att[:, 0]), 0, t.size - 1)
    air_a = airborne[ja]
    est_err = _wrap(est[air_a] - truth[ja][air_a])

    vt = np.array(vrows, dtype=float)
    j = np.searchsorted(vt[:, 0], t, side="right") - 1
    vstate = np.where(j >= 0, vt[np.maximum(j, 0), 1], 0).astype(int)
    trans = {"forward": metrics.transitions(t, vstate, _VTOL_TRANSITION_FW, h),
             "backward": metrics.transitions(t, vstate, _VTOL_TRANSITION_MC, h)}
    # RMSE by PX4's VTOL state (MC, FW, either transition): where the error is made
    by_phase: dict[str, dict[str, float]] = {}
    for name, states in (("mc", (3,)), ("fw", (4,)), ("transition", (1, 2))):
        sel_p = np.isin(vstate[use], states)
        by_phase[name] = {"airborne_s": float(sel_p.sum() * dt), **{
            a: metrics.rmse(err[sel_p, k_]) if sel_p.any() else math.nan
            for k_, a in enumerate(AXES)}}
    summary = json.loads((out / "summary.json").read_text())
    boot = summary.get("px4", {}).get("boot_wall_s") or 0.0
    air_t = t[airborne]
    return {
        "metrics": out_m,
        "rmse_deg_by_phase": by_phase,
        "transitions": trans,
        "sim_time_s": summary["sim_time_s"],
        "airborne_s": float(air_t[-1] - air_t[0]) if air_t.size else 0.0,
        "max_altitude_m": float(h.max()),
        "samples": int(use.sum()),
        "airborne_samples": int(airborne.sum()),
        "setpoints": int(t_sp.size),
        "estimate_error_rms_deg": {a: metrics.rmse(est_err[:, k_]) for k_, a in
                                   enumerate(AXES)},
        "lockstep_x_real_time": summary["sim_time_s"] / max(1e-9,
                                                            summary["wall_time_s"] - boot),
    }


# ---------------------------------------------------------------------- tables.md section
def _cell(tr: dict[str, Any], key: str) -> str:
    segs = tr.get(key) or []
    if not segs:
        return "none | —"
    s = segs[0]
    done = "" if s.get("completed", True) else " (not completed)"
    return f"{s['duration_s']:.2f}{done} | {s['altitude_change_m']:.2f}"


def markdown(px4: dict[str, Any] | None, standin: dict[tuple[int, str], dict[str, Any]],
             why_not: str = "") -> str:
    """The tables.md section: the stand-in's controllers in Tables 6 and 7 and PX4, one row
    each, with the Tables' metrics. ``standin[(table, controller)]``: the reproduce worker's
    result (``metrics``, ``transitions``); ``px4``: :func:`fly`'s figures or None (then
    ``why_not`` says why the row is missing)."""
    from hitl_bridge.experiments.paper_tables import CONTROLLER_LABELS, CONTROLLERS

    cols = [f"{a} {m}" for a in ("φ", "θ", "ψ") for m in ("RMSE (deg)", "ISE (deg²·s)")]
    lines = ["## PX4's stock controllers on the paper's mission (Tables 6-7's metrics)", "",
             "RMSE and ISE of the true attitude against each autopilot's own attitude "
             "reference while airborne; transitions: duration (s) and largest altitude change "
             "(m) from the plant's truth. The stand-in flies the paper's mission with its "
             "roll program; PX4 (lockstep, `configs/px4`) flies the same profile as a PX4 "
             "mission (VTOL take-off to 150 m, transition, 1 km / 400 m / 1 km legs, VTOL "
             "landing) tracking its own ATTITUDE_TARGET, so its row is not in the paper's "
             "ordering.", "",
             "| run | controller | " + " | ".join(cols) + " | forward (s) | altitude change "
             "(m) | backward (s) | altitude change (m) | airborne (s) |",
             "|---|---|" + "---|" * (len(cols) + 5)]
    for n, scen in ((6, "full_mission"), (7, "hitl_mission")):
        for c in CONTROLLERS:
            r = standin.get((n, c))
            if r is None or "metrics" not in r:
                continue
            m = r["metrics"]
            vals = [f"{m[a][k]:.4f}" if a in m and k in m[a] else "—"
                    for a in AXES for k in ("rmse_deg", "ise_deg2_s")]
            lines.append(f"| {scen} | {CONTROLLER_LABELS[c]} | " + " | ".join(vals) + " | "
                         f"{_cell(r['transitions'], 'forward')} | "
                         f"{_cell(r['transitions'], 'backward')} | — |")
    if px4 is not None:
        m = px4["metrics"]
        vals = [f"{m[a][k]:.4f}" for a in AXES for k in ("rmse_deg", "ise_deg2_s")]
        lines.append("| px4_mission | PX4 (stock, `configs/px4`) | " + " | ".join(vals) + " | "
                     f"{_cell(px4['transitions'], 'forward')} | "
                     f"{_cell(px4['transitions'], 'backward')} | {px4['airborne_s']:.0f} |")
        lines += ["", f"PX4 run: {px4['sim_time_s']:.0f} s of sim time at "
                      f"{px4['lockstep_x_real_time']:.1f}x real time, {px4['setpoints']} "
                      f"ATTITUDE_TARGET received; PX4's own attitude estimate against the "
                      f"truth (RMS, deg): " + ", ".join(
                          f"{a} {v:.2f}" for a, v in px4["estimate_error_rms_deg"].items())
                  + "."]
        ph = px4["rmse_deg_by_phase"]
        lines.append("PX4's RMSE (deg) by its VTOL state: " + "; ".join(
            f"{name} ({ph[name]['airborne_s']:.0f} s) " + ", ".join(
                f"{a} {ph[name][a]:.2f}" for a in AXES) for name in ("mc", "transition", "fw")
            if name in ph) + ".")
    else:
        lines += ["", f"No PX4 row: {why_not}."]
    lines.append("")
    return "\n".join(lines)
