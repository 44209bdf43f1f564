"""A stand-in run's link.tlog carries the ground-station telemetry: read back with pymavlink's
mavutil (what MAVExplorer and mavlogdump use), the vehicle it shows is where the plant was,
its stamps are the wall-clock start plus the sim time and never go back, and the run flies
the same with or without it."""

from __future__ import annotations

import collections
import time
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
from numpy.testing import assert_allclose
from pymavlink import mavutil

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments.fly import fly_run
from hitl_bridge.experiments.runner import build
from hitl_bridge.experiments.scenario import load_scenario

SCEN = CONFIG_DIR / "scenarios"
#: what a ground station needs to show a vehicle (identity, attitude, position, HUD, status)
GCS_TYPES = ("HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "VFR_HUD", "SYS_STATUS",
             "LOCAL_POSITION_NED", "GPS_RAW_INT", "EXTENDED_SYS_STATE", "HOME_POSITION")


def _read(path: Path) -> list[Any]:
    m = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (msg := m.recv_match()) is not None:
        out.append(msg)
    return out


def test_gcs_telemetry_shows_the_plant_moving(tmp_path: Path) -> None:
    # FW cruise at ~21 m/s with the ideal estimator: the vehicle flies ~200 m north in 10 s,
    # and what the ground station is shown is the true state, to the wire's resolution
    sc = load_scenario(SCEN / "step_fw_clean.yaml")
    wall0 = time.time_ns() // 1000
    summary, runlog = fly_run(sc, tmp_path / "run", log_format=None, tlog=True)
    wall1 = time.time_ns() // 1000
    d = runlog.as_dict()
    home = build(sc).sim.home
    msgs = _read(tmp_path / "run" / "link.tlog")
    by = collections.Counter(m.get_type() for m in msgs)
    assert all(by[t] > 0 for t in GCS_TYPES), by
    # QGroundControl's link rates over 10 s of sim: HEARTBEAT 1 Hz (and the HIL link's own),
    # ATTITUDE 10 Hz, GLOBAL_POSITION_INT 5 Hz
    # (one less where a float due time falls a hair after its poll)
    assert 99 <= by["ATTITUDE"] <= 100 and 49 <= by["GLOBAL_POSITION_INT"] <= 50
    assert by["HEARTBEAT"] >= 10 and 39 <= by["VFR_HUD"] <= 40
    assert summary["link"]["tlog_gcs_frames"] >= by["ATTITUDE"] + by["GLOBAL_POSITION_INT"]

    # stamps: the wall clock at the run's start plus the sim time, never going back
    epoch = summary["link"]["tlog_epoch_us"]
    assert wall0 <= epoch <= wall1
    stamps = np.array([round(m._timestamp * 1e6) for m in msgs])
    assert np.all(np.diff(stamps) >= 0)
    assert stamps[0] == epoch  # the first HIL_SENSOR, sim time 0
    assert stamps[-1] <= epoch + round(sc.duration_s * 1e6)

    t_ms = d["t_s"] * 1000.0
    pos_err, att_err, north = [], [], []
    for m in msgs:
        if m.get_type() not in ("GLOBAL_POSITION_INT", "ATTITUDE"):
            continue
        # the row of the control step the message reports (time_boot_ms is truncated to ms)
        k = int(np.argmin(np.abs(t_ms - m.time_boot_ms)))
        assert abs(t_ms[k] - m.time_boot_ms) < 1.0
        # written after the next plant step: within a physics tick (4 ms) and the 1 ms
        # truncation of time_boot_ms after the state it shows
        lag_us = round(m._timestamp * 1e6) - epoch - m.time_boot_ms * 1000
        assert 0 <= lag_us <= 5000
        if m.get_type() == "GLOBAL_POSITION_INT":
            ned = pymap3d.geodetic2ned(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
                                       home.lat_deg, home.lon_deg, home.alt_msl_m)
            truth = np.array([d["north_m"][k], d["east_m"][k], d["down_m"][k]])
            pos_err.append(np.asarray(ned) - truth)
            north.append(truth[0])
        else:
            truth = np.array([d["roll_deg"][k], d["pitch_deg"][k], d["yaw_deg"][k]])
            att_err.append(np.degrees([m.roll, m.pitch, m.yaw]) - truth)
    # lat/lon in 1e-7 deg (1.11 cm north, 0.75 cm east here, truncated), alt in mm
    assert_allclose(np.array(pos_err)[:, :2], 0.0, atol=0.012)
    assert_allclose(np.array(pos_err)[:, 2], 0.0, atol=0.0011)
    # the angles go as float32 radians
    assert_allclose(np.array(att_err), 0.0, atol=1e-4)
    assert north[-1] - north[0] > 150.0  # a vehicle moving on the map, not a dot

    # the ground-station server only reads the run: the same run without a tlog flies the
    # same actuator commands and states, bit for bit
    summary2, _ = fly_run(sc, tmp_path / "bare", log_format=None, tlog=False)
    for key in ("actuator_sha256", "state_sha256"):
        assert summary2["link"][key] == summary["link"][key]

