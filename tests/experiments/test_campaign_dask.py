"""Campaigns on Dask: a worker killed mid-campaign (real ``dask scheduler`` and ``dask worker``
processes on loopback), an interrupted campaign resumed with nothing flown twice, the Parquet
log read by pandas with its types and units, metrics from memory equal to metrics from the
file, direct against loopback on one seed, and bad input (an unreachable scheduler, a full
disk, an unknown controller), each one line."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from net_helpers import reap, wait_for

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments.campaign import campaign, run_metrics
from hitl_bridge.experiments.columns import COLUMNS
from hitl_bridge.experiments.runlog_io import UNITS, read_log, units_of

ROOT = CONFIG_DIR.parent
SCEN = CONFIG_DIR / "scenarios"
STEP = SCEN / "step_fw_disturbed.yaml"
BIN = Path(sys.executable).parent
#: a cold worker imports numpy, numba, scipy and loads the compiled kernels: minutes on a
#: loaded 2-core machine; the waits end on events, these are only ceilings
START_S = 600.0
CAMPAIGN_S = 1800.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _lines(path: Path) -> list[dict[str, object]]:
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


class Cluster:
    """``dask scheduler`` and ``dask worker`` processes on loopback (no nanny: a killed
    worker stays dead)."""

    def __init__(self, tmp: Path, n_workers: int) -> None:
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.tmp = tmp
        self.procs: list[subprocess.Popen[bytes]] = []
        self.scheduler = self._start([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1",
                                      "--port", str(self.port), "--no-dashboard"], "scheduler")
        self.workers = [self._start([str(BIN / "dask"), "worker", self.address, "--nthreads",
                                     "1", "--no-nanny", "--no-dashboard", "--name", f"w{i}"],
                                    f"worker-{i}") for i in range(n_workers)]
        from distributed import Client

        with Client(self.address, timeout=START_S) as c:
            c.wait_for_workers(n_workers, timeout=START_S)
            self.worker_pids = c.run(os.getpid)  # address -> pid

    def _start(self, argv: list[str], name: str) -> subprocess.Popen[bytes]:
        log = (self.tmp / f"{name}.log").open("wb")
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
        self.procs.append(p)
        return p

    def close(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def cluster2(tmp_path: Path) -> Iterator[Cluster]:
    c = Cluster(tmp_path, 2)
    try:
        yield c
    finally:
        c.close()


@pytest.mark.network
def test_a_worker_killed_mid_campaign_loses_no_run_and_duplicates_none(
        tmp_path: Path, cluster2: Cluster) -> None:
    out = tmp_path / "c"
    seeds = list(range(1, 9))
    killed: list[int] = []

    def killer() -> None:
        # as soon as the first result is stored, SIGKILL the worker that is not idle
        wait_for("a first result", lambda: len(_lines(out / "results.jsonl")) >= 1,
                 CAMPAIGN_S, poll_s=0.05)
        pid = cluster2.worker_pids[sorted(cluster2.worker_pids)[0]]
        os.kill(pid, signal.SIGKILL)
        killed.append(len(_lines(out / "results.jsonl")))

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    report = campaign(STEP, out, controllers=["fxtdo-fxtismc"], seeds=seeds,
                      scheduler=cluster2.address, link="direct", progress=False,
                      figures=False)
    t.join(timeout=60)
    assert killed and killed[0] < len(seeds)  # killed while runs were left
    assert sum(p.poll() is not None for p in cluster2.workers) == 1  # one worker is gone
    assert report["complete"] and not report["failed"]
    lines = _lines(out / "results.jsonl")
    assert sorted(int(str(r["seed"])) for r in lines) == seeds  # every run exactly once
    assert len({r["key"] for r in lines}) == len(seeds)
    assert sorted(r["seed"] for r in report["runs"]) == seeds
    assert report["engine"]["scheduler"] == cluster2.address
    assert report["link"] == "direct"


@pytest.mark.network
def test_an_interrupted_campaign_resumes_without_flying_a_run_twice(
        tmp_path: Path, cluster2: Cluster) -> None:
    out = tmp_path / "c"
    seeds = list(range(1, 9))
    argv = [str(BIN / "hitl-bridge"), "campaign", str(STEP), "--controllers", "fxtdo-fxtismc",
            "--seeds", str(len(seeds)), "--link", "direct", "--scheduler", cluster2.address,
            "--out", str(out), "--no-figures"]
    # SIGINT as from a terminal's Ctrl-C (a shell's background job would ignore it)
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        wait_for("two results", lambda: len(_lines(out / "results.jsonl")) >= 2 or
                 p.poll() is not None, CAMPAIGN_S, poll_s=0.05)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        reap(p)
    before = (out / "results.jsonl").read_bytes()
    stored = _lines(out / "results.jsonl")
    if p.returncode == 0:
        pytest.skip("the campaign finished before it could be interrupted")
    assert p.returncode == 130 and err.decode().strip().splitlines()[-1] == "interrupted"
    assert not (out / "campaign.json").exists()  # nothing reported as complete
    assert 2 <= len(stored) < len(seeds)
    report = campaign(STEP, out, controllers=["fxtdo-fxtismc"], seeds=seeds,
                      scheduler=cluster2.address, link="direct", progress=False,
                      figures=False)
    assert report["resumed"] == len(stored)
    assert report["computed"] == len(seeds) - len(stored)
    after = (out / "results.jsonl").read_bytes()
    assert after.startswith(before)  # the stored results are kept as they were
    lines = _lines(out / "results.jsonl")
    assert sorted(int(str(r["seed"])) for r in lines) == seeds
    # a third run flies nothing
    again = campaign(STEP, out, controllers=["fxtdo-fxtismc"], seeds=seeds,
                     scheduler=cluster2.address, link="direct", progress=False,
                     figures=False)
    assert again["computed"] == 0 and again["resumed"] == len(seeds)
    assert (out / "results.jsonl").read_bytes() == after
    assert again["statistics"] == report["statistics"]


def test_parquet_log_types_units_and_metrics_from_memory(tmp_path: Path) -> None:
    import pandas as pd

    from hitl_bridge.experiments.fly import fly_run

    summary, runlog = fly_run(STEP, tmp_path / "p", seed=3, duration_s=3.0,
                              log_format="parquet")
    fly_run(STEP, tmp_path / "c", seed=3, duration_s=3.0, log_format="csv", tlog=False)
    assert not (tmp_path / "p/log.csv").exists() and not (tmp_path / "c/link.tlog").exists()
    df = pd.read_parquet(tmp_path / "p/log.parquet")
    assert list(df.columns) == list(COLUMNS) and len(df) == runlog.n == 750
    assert df["t_s"].dtype == np.float64 and df["roll_deg"].dtype == np.float64
    for name in ("armed", "landed", "on_ground", "allocator_saturated"):
        assert df[name].dtype == np.bool_
    assert df["vtol_state"].dtype == np.int8 and df["mission_phase"].dtype == np.int8
    units = units_of(tmp_path / "p/log.parquet")
    assert units == UNITS
    assert units["roll_deg"] == "deg" and units["p_deg_s"] == "deg/s"
    assert units["moment_cmd_x_n_m"] == "N.m" and units["vn_m_s"] == "m/s"
    # the values are the in-memory log's, exactly (float64 both ways)
    np.testing.assert_array_equal(df["roll_deg"].to_numpy(), runlog.column("roll_deg"))
    assert (df["armed"].to_numpy() == (runlog.column("armed") > 0.5)).all()
    # the metrics from memory are those from either file (CSV: 9 significant digits, i.e.
    # 1e-8 deg on a 3-deg attitude: 3e-7 % of overshoot)
    step = (2.0, [3.0, 3.0, 3.0])
    mem = run_metrics(runlog.as_dict(), summary, step)
    pq_m = run_metrics(read_log(tmp_path / "p"), summary, step)
    csv_m = run_metrics(read_log(tmp_path / "c/log.csv"), summary, step)
    assert pq_m == mem
    for k, v in mem.items():
        assert csv_m[k] == pytest.approx(v, rel=1e-6, abs=1e-6), k


def test_direct_and_loopback_agree_on_one_seed(tmp_path: Path) -> None:
    """The HIL codec carries float32 values (HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS);
    the direct link passes float64. On the FW disturbed step, seed 1, FxTDO-FxTISMC:
    measured |difference| 0.0007 / 0.0006 / 0.006 deg of RMSE roll / pitch / yaw (of 0.35 /
    0.50 / 0.27) and 8 ms of roll settling time. The bound: 0.02 deg and 0.05 s."""
    rep = {}
    for link in ("loopback", "direct"):
        rep[link] = campaign(STEP, tmp_path / link, controllers=["fxtdo-fxtismc"], seeds=[1],
                             link=link, jobs=1, progress=False, figures=False)
        assert rep[link]["link"] == link
    a = rep["loopback"]["runs"][0]["metrics"]
    b = rep["direct"]["runs"][0]["metrics"]
    assert a != b  # two links, not one twice
    for ax in ("roll", "pitch", "yaw"):
        assert abs(a[f"rmse_{ax}_deg"] - b[f"rmse_{ax}_deg"]) <= 0.02, ax
    assert abs(a["settling_roll_s"] - b["settling_roll_s"]) <= 0.05
    assert "direct calls (link: direct)" in (tmp_path / "direct/campaign.md").read_text()


def _one_line(p: subprocess.CompletedProcess[str], after_progress: bool = False) -> str:
    """The one ``error:`` line, exit 2, no traceback; ``after_progress``: the campaign's
    progress lines may come before it (a failure mid-campaign), else it is all of stderr."""
    lines = p.stderr.strip().splitlines()
    errors = [x for x in lines if x.startswith("error: ")]
    assert p.returncode == 2 and len(errors) == 1 and lines[-1] == errors[0], p.stderr
    assert after_progress or len(lines) == 1, p.stderr
    assert all(x.startswith("campaign") for x in lines[:-1]), p.stderr
    assert "Traceback" not in p.stderr + p.stdout
    return errors[0]


def _cli(*argv: str, timeout: float = CAMPAIGN_S) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "hitl-bridge"), *argv], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


@pytest.mark.network
def test_unreachable_scheduler_is_one_line(tmp_path: Path) -> None:
    port = _free_port()  # nothing listens there
    p = _cli("campaign", str(STEP), "--scheduler", f"tcp://127.0.0.1:{port}", "--seeds", "2",
             "--out", str(tmp_path / "c"), "--no-figures")
    line = _one_line(p)
    assert f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler answered" in line
    assert not (tmp_path / "c/campaign.json").exists()


def test_unknown_controller_is_one_line(tmp_path: Path) -> None:
    p = _cli("campaign", str(STEP), "--controllers", "fxtdo-fxtismc", "no-such-law",
             "--seeds", "2", "--out", str(tmp_path / "c"))
    assert "no-such-law" in _one_line(p)
    assert not (tmp_path / "c").exists()


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs (root may mount one); skipped where mounting is not allowed."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if shutil.which("mount") is None or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
            capture_output=True).returncode != 0:
        pytest.skip("cannot mount a 1 MiB tmpfs here (not root?)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_full_disk_stops_the_campaign_with_one_line(full_disk: Path) -> None:
    out = full_disk / "c"
    # each run keeps its Parquet log (about 0.5 MB): the second or third fills the disk
    p = _cli("campaign", str(STEP), "--controllers", "fxtdo-fxtismc", "--seeds", "6",
             "--link", "direct", "--keep-logs", "--jobs", "1", "--out", str(out),
             "--no-figures")
    line = _one_line(p, after_progress=True)
    assert "No space left on device" in line and "a rerun resumes" in line
    assert not (out / "campaign.json").exists()  # nothing reported as complete
    stored = _lines(out / "results.jsonl")
    assert len(stored) < 6
