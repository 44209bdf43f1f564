"""``hitl-bridge fly`` killed or interrupted mid-run keeps a readable log and a summary of what
it flew: SIGKILL loses at most the rows of the last flush interval (1 s of wall time), SIGINT
and SIGTERM stop at the next tick and write both in full, marked incomplete."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments.columns import COLUMNS
from hitl_bridge.experiments.journal import CHECK_EVERY_TICKS

ROOT = CONFIG_DIR.parent
CONTROL_HZ = 250  # log rows per sim second (the physics and control rate)


def _start(out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "hitl_bridge", "fly", "configs/scenarios/full_mission.yaml",
         "--out", str(out), "--no-figures"], cwd=ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)


def _wait_partial_summary(out: Path, proc: subprocess.Popen[str], min_sim_s: float,
                          timeout_s: float = 600.0) -> dict[str, object]:
    """The first partial summary.json showing at least ``min_sim_s`` of flight (an event of
    the run, not a sleep: a cold numba cache or a slow machine only make it come later)."""
    deadline = time.monotonic() + timeout_s
    path = out / "summary.json"
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        if path.exists():
            s = json.loads(path.read_text())  # atomic replace: never half a file
            if s["sim_time_s"] >= min_sim_s:
                return s  # type: ignore[no-any-return]
        time.sleep(0.05)
    raise AssertionError(f"no partial summary with {min_sim_s} s of flight")


def _csv_rows(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    assert lines[0].split(",") == list(COLUMNS)
    body = lines[1:]
    # a SIGKILL mid-write can cut the last line short; every other line is whole
    if body and len(body[-1].split(",")) != len(COLUMNS):
        body = body[:-1]
    return np.array([[float(v) for v in ln.split(",")] for ln in body])


def test_sigkill_keeps_the_log_and_a_partial_summary(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    p = _start(out)
    try:
        partial = _wait_partial_summary(out, p, 20.0)
        assert partial["complete"] is False and partial["stopped_by"] is None
        p.kill()
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["sim_time_s"] >= 20.0
    rows = _csv_rows(out / "log.csv")
    # the log is flushed before each summary: it holds at least the summary's rows, and its
    # time column is the control clock from 0 without a gap
    assert rows.shape[0] >= round(summary["sim_time_s"] * CONTROL_HZ)  # type: ignore[operator]
    t = rows[:, COLUMNS.index("t_s")]
    np.testing.assert_allclose(np.diff(t), 1.0 / CONTROL_HZ, atol=1e-6)
    assert (out / "config" / "resolved.json").exists()


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_sigint_and_sigterm_stop_with_the_whole_log(tmp_path: Path, sig: signal.Signals,
                                                    code: int) -> None:
    out = tmp_path / sig.name
    p = _start(out)
    try:
        _wait_partial_summary(out, p, 10.0)
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == code, err[-2000:]
    assert "Traceback" not in err
    assert sum(f"stopped by {sig.name}" in ln for ln in err.splitlines()) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["stopped_by"] == sig.name
    sim_s = summary["sim_time_s"]
    assert 10.0 <= sim_s < 300.0
    rows = _csv_rows(out / "log.csv")
    # every row the run flew, none lost: the summary's duration is the log's
    assert rows.shape[0] == round(sim_s * CONTROL_HZ)
    assert np.isfinite(summary["attitude_rmse_deg"]["roll"])
    # the tlog ends on whole frames: pymavlink reads it to the end
    from pymavlink import mavutil

    tl = mavutil.mavlink_connection(str(out / "link.tlog"))
    n = 0
    while tl.recv_match(type="HIL_SENSOR") is not None:
        n += 1
    tl.close()
    assert abs(n - rows.shape[0]) <= CHECK_EVERY_TICKS + 2
