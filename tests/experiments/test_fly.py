"""``fly``: same seed, same files; bad scenarios refused before anything runs; the TCP
real-time link gives a merged log with the columns of an in-process run."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments.columns import COLUMNS
from hitl_bridge.experiments.fly import fly
from hitl_bridge.experiments.remote import AUTOPILOT_COLUMNS, read_autopilot_log
from hitl_bridge.experiments.runfiles import read_csv

ROOT = CONFIG_DIR.parent
SCEN = CONFIG_DIR / "scenarios"


def _frames(path: Path) -> list[tuple[int, bytes]]:
    """(timestamp_us, frame bytes) of a tlog: an 8-byte big-endian stamp, then one unsigned
    MAVLink 2 frame (0xFD, payload length, ..., 10-byte header + payload + 2-byte CRC)."""
    data = path.read_bytes()
    out = []
    i = 0
    while i < len(data):
        stamp = int.from_bytes(data[i:i + 8], "big")
        assert data[i + 8] == 0xFD and data[i + 10] == 0  # MAVLink 2, not signed
        n = 10 + data[i + 9] + 2
        out.append((stamp, data[i + 8:i + 8 + n]))
        i += 8 + n
    return out


def test_same_seed_same_log_and_tlog_bytes(tmp_path: Path) -> None:
    # disturbed: Dryden and coefficient draws use the seeded generators, so this checks that
    # every random draw comes from the scenario's seed. The loopback tlog is stamped with the
    # wall clock of the run's start plus the sim clock: the frames must be equal byte for
    # byte and the stamps equal but for each run's epoch.
    runs = []
    epochs = []
    before_us = time.time_ns() // 1000
    for k in (1, 2):
        out = tmp_path / f"r{k}"
        s = fly(SCEN / "step_fw_disturbed.yaml", out, duration_s=2.0, seed=7)
        runs.append(out)
        epochs.append(int(s["link"]["tlog_epoch_us"]))
    after_us = time.time_ns() // 1000
    a, b = runs
    assert (a / "log.csv").read_bytes() == (b / "log.csv").read_bytes()
    fa, fb = _frames(a / "link.tlog"), _frames(b / "link.tlog")
    assert [f for _, f in fa] == [f for _, f in fb]
    stamps = np.array([s for s, _ in fa]) - epochs[0]
    assert np.array_equal(stamps, np.array([s for s, _ in fb]) - epochs[1])
    # the epochs are Unix time at the runs' starts; the rest is the sim clock:
    # non-decreasing, within the 2 s flown, on the 4 ms grid
    assert before_us <= epochs[0] <= epochs[1] <= after_us
    assert np.all(np.diff(stamps) >= 0)
    assert 0 <= stamps[0] and stamps[-1] <= 2_000_000
    assert np.all(stamps % 4000 == 0)
    # another seed gives another run (the disturbances are random)
    fly(SCEN / "step_fw_disturbed.yaml", tmp_path / "r3", duration_s=2.0, seed=8)
    assert (tmp_path / "r3" / "log.csv").read_bytes() != (a / "log.csv").read_bytes()


BAD = {
    "missing_controller": ("controller: no-such-controller\n", "controller"),
    "impossible_reference": ("", "after_deg"),
    "duration_not_multiple": ("", "duration_s"),
}


def _bad_scenario(kind: str, path: Path) -> Path:
    text = (SCEN / "step_rw_clean.yaml").read_text()
    if kind == "missing_controller":
        text = text.replace("controller: fxtdo-fxtismc", "controller: no-such-controller")
    elif kind == "impossible_reference":
        text = text.replace("after_deg: [3.0, 3.0, 3.0]", "after_deg: [3.0, 95.0, 3.0]")
    else:
        text = text.replace("duration_s: 10.0", "duration_s: 10.001")  # 2500.25 steps
    assert text != (SCEN / "step_rw_clean.yaml").read_text()
    path.write_text(text)
    return path


@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_scenario_is_one_line_before_anything_runs(tmp_path: Path, kind: str) -> None:
    bad = _bad_scenario(kind, tmp_path / "bad.yaml")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "hitl_bridge", "fly", str(bad), "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr
    assert BAD[kind][1] in lines[0]
    assert not out.exists()  # refused before the run directory was made


@pytest.mark.network
def test_tcp_realtime_merged_log(tmp_path: Path) -> None:
    out = tmp_path / "hitl"
    summary = fly(SCEN / "hitl_mission.yaml", out, duration_s=3.0, controller="ndi")
    link = summary["link"]
    assert link["mode"] == "tcp" and link["realtime"] is True
    assert link["bridge"]["steps"] == 750 and link["bridge"]["disconnects"] == 0
    assert link["pacing"]["ticks"] >= 700  # every locked tick's lateness was measured
    d = read_csv(out / "log.csv")
    assert list(d) == list(COLUMNS)
    t = d["t_s"]
    assert t.size == 750
    # integer tick time: exactly the 4 ms grid from 0 (float64 of k * 4000 us)
    assert_array_equal(np.round(t * 1e6).astype(np.int64), np.arange(750) * 4000)
    # the autopilot answered every tick (no pre-lock step): references and truth finite
    for col in ("roll_ref_deg", "pitch_ref_deg", "yaw_ref_deg", "roll_deg", "pitch_deg",
                "yaw_deg", "altitude_m", "vtol_state", "throttle_1"):
        assert np.all(np.isfinite(d[col])), col
    # the merged autopilot columns are the autopilot process's rows, by time_us
    ap_t, ap = read_autopilot_log(out / "autopilot_log.csv")
    k = np.searchsorted(ap_t, np.round(t * 1e6).astype(np.int64))
    for j, col in enumerate(AUTOPILOT_COLUMNS):
        assert_array_equal(d[col], ap[k, j], err_msg=col)
    # on the ground at home before take-off: the truth is the scenario's initial state
    assert d["on_ground"][0] == 1.0
    for col in ("north_m", "east_m", "vn_m_s", "ve_m_s", "vd_m_s"):
        assert d[col][0] == 0.0, col  # at rest at home, exactly (the reset's state)
    js = json.loads((out / "summary.json").read_text())
    assert js["link"]["rows_without_autopilot"] == 0
