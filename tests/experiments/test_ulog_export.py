"""``export-ulog``: a run directory as a ULog with PX4's topic names, read back by pyulog (the
library Flight Review and PlotJuggler's ULog plugin build on) with the run log's values."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from pyulog import ULog

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments.fly import fly
from hitl_bridge.experiments.runlog_io import read_log
from hitl_bridge.experiments.ulog_export import SLOW, TOPICS, export_ulog

ROOT = CONFIG_DIR.parent
SCEN = CONFIG_DIR / "scenarios"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # FW cruise with an attitude step: the vehicle moves, the surfaces deflect
    out = tmp_path_factory.mktemp("ulog") / "run"
    fly(SCEN / "step_fw_clean.yaml", out, log_format="parquet", tlog=False)
    return out


def _euler_deg(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    out: np.ndarray = np.degrees(np.stack([np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
                                np.arcsin(np.clip(2 * (w * y - x * z), -1, 1)),
                                np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))],
                               axis=1))
    return out


def test_pyulog_reads_px4_topics_with_the_run_logs_values(run_dir: Path) -> None:
    path = export_ulog(run_dir)
    assert path == run_dir / "log.ulg"
    u = ULog(str(path))
    assert not u.file_corruption
    assert {d.name for d in u.data_list} == {t.name for t in TOPICS}
    assert u.msg_info_dict["sys_name"] == "hitl-bridge stand-in"
    assert u.msg_info_dict["scenario"] == "step_fw_clean"
    d = read_log(run_dir)
    t_us = np.round(d["t_s"] * 1e6).astype(np.uint64)
    assert u.start_timestamp == t_us[0]

    def topic(name: str) -> dict[str, np.ndarray]:
        return dict(u.get_dataset(name).data)

    # timestamps: every log row (the control rate), the slow topics every SLOW-th row
    assert_array_equal(topic("vehicle_attitude")["timestamp"], t_us)
    assert_array_equal(topic("battery_status")["timestamp"], t_us[::SLOW])

    # positions and velocities: the log's, as float32 (what the format holds)
    lp = topic("vehicle_local_position")
    for f, col in (("x", "north_m"), ("y", "east_m"), ("z", "down_m"), ("vx", "vn_m_s"),
                   ("vy", "ve_m_s"), ("vz", "vd_m_s")):
        assert_array_equal(lp[f], d[col].astype(np.float32))
    assert lp["x"][-1] - lp["x"][0] > 150.0  # flying, not hovering

    # the attitude quaternion gives back the estimate's angles (float32 q: < 1e-4 deg)
    att = topic("vehicle_attitude")
    q = np.stack([att[f"q[{i}]"] for i in range(4)], axis=1).astype(np.float64)
    assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    est = np.stack([d["roll_est_deg"], d["pitch_est_deg"], d["yaw_est_deg"]], axis=1)
    ok = np.all(np.isfinite(est), axis=1)
    err = _euler_deg(q[ok]) - est[ok]
    err[:, 2] = (err[:, 2] + 180.0) % 360.0 - 180.0
    assert_allclose(err, 0.0, atol=1e-4)

    # body rates in rad/s
    rates = topic("vehicle_angular_velocity")
    assert_allclose(rates["xyz[0]"], np.radians(d["p_deg_s"]), rtol=1e-6, atol=1e-9)

    # actuator outputs: rotors and pusher 0..1, surfaces over their +-30 deg
    ao = topic("actuator_outputs")
    assert np.all(ao["noutputs"] == 8)
    assert_array_equal(ao["output[4]"], d["throttle_pusher"].astype(np.float32))
    assert_allclose(ao["output[5]"] * 30.0, d["aileron_deg"], rtol=1e-6, atol=1e-6)
    assert np.abs(ao["output[5]"]).max() > 0.01  # the step deflects the ailerons

    # the global position is the local one about the home (1 mm)
    gp = topic("vehicle_global_position")
    n, e, dd = pymap3d.geodetic2ned(gp["lat"], gp["lon"], gp["alt"], lp["ref_lat"][0],
                                    lp["ref_lon"][0], lp["ref_alt"][0])
    assert_allclose(n, d["north_m"][::SLOW], atol=1e-3)
    assert_allclose(e, d["east_m"][::SLOW], atol=1e-3)
    assert_allclose(dd, d["down_m"][::SLOW], atol=1e-3)

    st = topic("vehicle_status")
    assert np.all(st["vehicle_type"] == 2)  # FW cruise: fixed wing
    assert np.all(st["arming_state"] == 2) and np.all(st["is_vtol"] == 1)


def test_export_ulog_command_and_bad_input(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.ulg"
    p = subprocess.run([sys.executable, "-m", "hitl_bridge", "export-ulog", str(run_dir),
                        "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == f"ulog: {out}" and ULog(str(out)).data_list
    for argv, why in (([str(tmp_path / "none")], "no log.parquet or log.csv"),
                      ([str(run_dir), "--out", str(tmp_path / "no" / "x.ulg")],
                       "cannot write the ULog")):
        p = subprocess.run([sys.executable, "-m", "hitl_bridge", "export-ulog", *argv],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert p.returncode == 2
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and why in lines[0], p.stderr
