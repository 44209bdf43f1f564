"""``reproduce``: the metrics of a table from a log, the ordering verdicts and the writers on
synthetic results, and ``hitl-bridge reproduce --only 2`` end to end."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments import reproduce as rp
from hitl_bridge.experiments.paper_tables import CONTROLLERS, TABLES
from hitl_bridge.experiments.results_store import ResultStore, RunKey
from hitl_bridge.experiments.scenario import load_scenario

ROOT = CONFIG_DIR.parent
DT = 0.004


def _log(y: dict[str, np.ndarray], r: dict[str, np.ndarray], t: np.ndarray
         ) -> dict[str, np.ndarray]:
    d = {"t_s": t}
    for ax in ("roll", "pitch", "yaw"):
        d[f"{ax}_deg"] = y[ax]
        d[f"{ax}_ref_deg"] = r[ax]
    return d


def test_step_metrics_of_a_first_order_response() -> None:
    # y = 3 (1 - exp(-(t - 2)/tau)) after a 3 deg step at 2 s: no overshoot, 2 % settling
    # time tau ln 50 (to one sample)
    tau = 0.1
    t = np.arange(0.0, 10.0, DT)
    step = np.where(t >= 2.0, 3.0, 0.0)
    y = np.where(t >= 2.0, 3.0 * (1 - np.exp(-(t - 2.0) / tau)), 0.0)
    d = _log({"roll": y, "pitch": y + 5.0, "yaw": y}, {"roll": step, "pitch": step + 5.0,
                                                        "yaw": step}, t)
    m = rp.table_metrics(d, 2)
    for ax in ("roll", "pitch", "yaw"):
        assert m[ax]["overshoot_pct"] == 0.0
        # the trim offset (pitch about 5 deg) must not matter: the step is 3 deg either way
        assert_allclose(m[ax]["settling_time_s"], tau * math.log(50), atol=DT)


def test_rmse_ise_with_yaw_wrapped() -> None:
    # a constant 1 deg error, and a yaw that crosses +-180 with the same 2 deg error:
    # RMSE 1 and 2 deg, ISE e^2 * 10 s (wrapping the yaw error, not 358 deg)
    t = np.arange(0.0, 10.0, DT)
    ref = np.zeros_like(t)
    yaw_ref = np.where(t < 5.0, 179.0, -179.0)
    yaw = yaw_ref + 2.0
    yaw = (yaw + 180.0) % 360.0 - 180.0  # a logged yaw is within +-180
    d = _log({"roll": ref + 1.0, "pitch": ref - 1.0, "yaw": yaw},
             {"roll": ref, "pitch": ref, "yaw": yaw_ref}, t)
    m = rp.table_metrics(d, 4)
    assert_allclose(m["roll"]["rmse_deg"], 1.0, rtol=1e-12)
    assert_allclose(m["pitch"]["ise_deg2_s"], 10.0, rtol=1e-9)  # 2500 samples * 4 ms
    assert_allclose(m["yaw"]["rmse_deg"], 2.0, rtol=1e-9)
    assert_allclose(m["yaw"]["ise_deg2_s"], 40.0, rtol=1e-9)


def _results(table: int, values: dict[tuple[str, str], dict[str, float]]
             ) -> dict[tuple[int, str], dict[str, Any]]:
    out: dict[tuple[int, str], dict[str, Any]] = {}
    for c in CONTROLLERS:
        m: dict[str, dict[str, float]] = {}
        for (state, metric), row in values.items():
            m.setdefault(state, {})[metric] = row[c]
        out[(table, c)] = {"metrics": m, "transitions": {}}
    return out


def test_verdicts_and_writers_on_synthetic_results() -> None:
    rows = TABLES[4].rows
    # ours = the paper's values (ordering holds) except roll RMSE, where NDI is made the best
    values = {k: dict(v) for k, v in rows.items()}
    values[("roll", "rmse_deg")] = {"ndi": 0.1, "ftdo-ntsmc": 0.5, "fxtdo-fxtismc": 0.3}
    values[("yaw", "ise_deg2_s")] = {"ndi": 1.0, "ftdo-ntsmc": 1.0, "fxtdo-fxtismc": 0.5}
    ver = rp.verdicts(_results(4, values))
    assert list(ver) == ["4"]
    by = {(r["state"], r["metric"]): r for r in ver["4"]["rows"]}
    assert by[("roll", "rmse_deg")]["ordering_holds"] is False
    assert by[("roll", "rmse_deg")]["our_order"] == ["ndi", "fxtdo-fxtismc", "ftdo-ntsmc"]
    assert by[("roll", "rmse_deg")]["proposed_best"] is False
    assert by[("pitch", "rmse_deg")]["ordering_holds"] is True
    assert by[("pitch", "rmse_deg")]["paper_order"] == ["fxtdo-fxtismc", "ftdo-ntsmc", "ndi"]
    # a tie is no ordering (but the proposed controller may still be the best)
    assert by[("yaw", "ise_deg2_s")]["our_order"] is None
    assert by[("yaw", "ise_deg2_s")]["ordering_holds"] is False

    js = rp.tables_json(ver)
    assert set(js) == {"4"}
    assert set(js["4"]) == {"roll", "pitch", "yaw"}
    assert set(js["4"]["roll"]) == {"rmse_deg", "ise_deg2_s"}
    assert js["4"]["roll"]["rmse_deg"]["ndi"] == {"paper": 0.7232, "ours": 0.1}
    json.dumps(js)  # plain data

    md = rp.tables_markdown(ver, {("full_mission", "ndi"): {
        "forward": [{"duration_s": 3.5, "altitude_change_m": 0.4, "completed": True}],
        "backward": []}})
    lines = md.splitlines()
    roll = next(ln for ln in lines if ln.startswith("| φ | RMSE"))
    assert "0.7232 / 0.1000" in roll and "**NO**" in roll
    assert "NDI < FxT < FTDO" in roll  # ours; the paper's is FxT < FTDO < NDI
    assert "FxT < FTDO < NDI" in roll
    pitch = next(ln for ln in lines if ln.startswith("| θ | RMSE"))
    assert "| yes |" in pitch
    assert "Ordering holds in 4 of 6 rows" in md
    assert "| full_mission | NDI | 3.500 | 0.40 | none | — |" in md
    assert "3.456 s" in md and "35.044 s" in md


def test_a_run_whose_autopilot_fell_behind_is_flagged() -> None:
    """A two-process run whose merged log lacks the autopilot's rows for some ticks (it was
    stopped where it stood, behind real time) says so in the Runs table; a whole one does not."""
    ver = rp.verdicts(_results(4, {k: dict(v) for k, v in TABLES[4].rows.items()}))
    link = {"mode": "tcp", "bridge": {"steps": 75_000, "timeouts": 0}}
    behind = {"name": "7_hitl_mission_ndi", "sim_time_s": 300.0, "wall_s": 310.0,
              "link": {**link, "rows_without_autopilot": 14_280}}
    whole = {"name": "7_hitl_mission_fxtdo-fxtismc", "sim_time_s": 300.0, "wall_s": 305.0,
             "link": {**link, "rows_without_autopilot": 0}}
    assert rp.autopilot_behind(whole) is None and rp.autopilot_behind({"name": "x"}) is None
    lines = rp.tables_markdown(ver, runs=[behind, whole]).splitlines()
    row_b = next(ln for ln in lines if ln.startswith("| 7_hitl_mission_ndi |"))
    row_w = next(ln for ln in lines if ln.startswith("| 7_hitl_mission_fxtdo-fxtismc |"))
    assert "no row for 14280 of 75000 ticks" in row_b and "not comparable" in row_b
    assert "| ok |" in row_w


def test_missing_run_gives_nan_not_a_verdict() -> None:
    res = _results(2, {k: dict(v) for k, v in TABLES[2].rows.items()})
    del res[(2, "ndi")]
    ver = rp.verdicts(res)
    row = ver["2"]["rows"][0]
    assert math.isnan(row["ours"]["ndi"]) and row["our_order"] is None
    assert rp.tables_json(ver)["2"]["roll"]["overshoot_pct"]["ndi"]["ours"] is None


def test_plan_refuses_unknown_tables(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="table 8"):
        rp.plan(tmp_path, [8])
    specs = rp.plan(tmp_path, [7, 2])
    assert [s.table for s in specs] == [7, 7, 7, 2, 2, 2]  # real-time runs first
    assert all(s.realtime for s in specs[:3]) and not any(s.realtime for s in specs[3:])


def test_run_keys_name_table_scenario_controller_and_seed(tmp_path: Path) -> None:
    specs = rp.plan(tmp_path, [2, 4])
    keys = [rp.run_key(s).key for s in specs]
    assert len(set(keys)) == len(specs) == 6  # a key per table and controller
    assert keys == [rp.run_key(s).key for s in specs]  # the same on every rerun
    for s, k in zip(specs, keys, strict=True):
        rk = rp.run_key(s)
        assert k.startswith(f"table{s.table}-") and rk.controller == s.controller
        assert rk.seed == load_scenario(rp.scenario_path(s.scenario)).seed


def test_a_replaced_result_wins_on_reload(tmp_path: Path) -> None:
    # reproduce flies a stored run again when its log.csv is gone: the new result counts
    rk = RunKey("table2-0123456789abcdef", "ndi", "ndi#00000000", 3)
    store = ResultStore(tmp_path)
    assert store.add(rk, "scenario", {"metrics": {"roll": {"rmse_deg": 1.0}}})
    assert not store.add(rk, "scenario", {"metrics": {"roll": {"rmse_deg": 9.0}}})
    assert store.add(rk, "scenario", {"metrics": {"roll": {"rmse_deg": 2.0}}}, replace=True)
    store.close()
    again = ResultStore(tmp_path)
    assert again.get(rk.key)["metrics"]["roll"]["rmse_deg"] == 2.0
    assert len((tmp_path / "results.jsonl").read_text().splitlines()) == 2


def _run_group(cmd: list[str], timeout_s: float = 1800.0) -> subprocess.CompletedProcess[str]:
    """``cmd`` in its own process group; on the (generous: a loaded machine) ceiling the whole
    group is killed, so no ``reproduce`` worker is left orphaned, and the test fails."""
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise AssertionError(f"{cmd[3:]} still running after {timeout_s:g} s") from None
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


@pytest.mark.slow
def test_reproduce_only_2_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    p = _run_group([sys.executable, "-m", "hitl_bridge", "reproduce", "--only", "2",
                    "--out", str(out), "--jobs", "2"])
    assert p.returncode == 0, p.stderr
    progress = [ln for ln in p.stderr.splitlines() if ln.startswith("[")]
    # the main set (the paper's raw step) and the second set (the shaped reference)
    assert len(progress) == 2 * 3 and all("s wall" in ln for ln in progress)
    # off a terminal the bar is plain lines; the last says all three of a set are done
    bar = [ln for ln in p.stderr.splitlines() if ln.startswith("reproduce: ") and " %)" in ln]
    assert bar and bar[-1].startswith("reproduce: 3/3 (100 %) in ")
    js = json.loads((out / "tables.json").read_text())
    assert set(js) == {"2"}
    for state in ("roll", "pitch", "yaw"):
        for metric in ("overshoot_pct", "settling_time_s"):
            cell = js["2"][state][metric]
            assert set(cell) == set(CONTROLLERS)
            for c in CONTROLLERS:
                assert cell[c]["paper"] == TABLES[2].rows[(state, metric)][c]
                assert cell[c]["ours"] is not None
    md, second_md = (out / "tables.md").read_text().split("## Second set: Tables 2 with the "
                                                          "shaped reference")
    assert md.count("| φ |") == 2 and "Table 2" in md
    assert "### Table 2" in second_md
    assert (out / "figures" / "figure3_clean.png").stat().st_size > 10_000  # the paper's
    assert (out / "figures" / "steps_rw_clean.png").stat().st_size > 10_000  # ours
    rep = json.loads((out / "reproduce.json").read_text())
    assert rep["variant"]["reference"] == "step" and rep["variant"]["model"] == "paper"
    second = rep["second_set"]
    assert second["reference"] == "shaped" and second["rows"] == 6 and not second["failed"]
    js2 = json.loads((out / "second_shaped" / "tables.json").read_text())
    # against the raw step, the baselines' e1 is the whole 3 deg at the step: NDI's kp e1 and
    # FTDO-NTSMC's surface push towards it while the feedforward already follows the
    # differentiator's profile, and roll and pitch overshoot by 15-30 %; against the shaped
    # reference e1 starts at 0 and the overshoot stays under 1 %
    for c in ("ndi", "ftdo-ntsmc"):
        for state in ("roll", "pitch"):
            step_pct = js["2"][state]["overshoot_pct"][c]["ours"]
            shaped_pct = js2["2"][state]["overshoot_pct"][c]["ours"]
            assert step_pct > 10.0 and shaped_pct < 1.0, (c, state, step_pct, shaped_pct)
    # a run in a worker process equals the same run flown here, byte for byte (with the
    # gains reproduce chose: the tune file's fair ones, else the shipped file)
    from hitl_bridge.experiments.fly import fly

    fly(rp.scenario_path("step_rw_clean"), tmp_path / "here",
        controller=rep["variant"]["controller_files"]["2/ndi"] or "ndi")
    assert ((tmp_path / "here" / "log.csv").read_bytes()
            == (out / "runs" / "2_step_rw_clean_ndi" / "log.csv").read_bytes())

    # a rerun in the same directory resumes: nothing flown again, the same tables
    stored = (out / "results.jsonl").read_bytes()
    assert len(stored.splitlines()) == 3
    tables = (out / "tables.json").read_bytes()
    logs = {c: (out / "runs" / f"2_step_rw_clean_{c}" / "log.csv").stat().st_mtime_ns
            for c in CONTROLLERS}
    p = _run_group([sys.executable, "-m", "hitl_bridge", "reproduce", "--only", "2",
                    "--out", str(out)])
    assert p.returncode == 0, p.stderr
    assert "3 already done" in p.stderr and not any(ln.startswith("[")
                                                    for ln in p.stderr.splitlines())
    assert (out / "results.jsonl").read_bytes() == stored
    assert (out / "tables.json").read_bytes() == tables
    assert {c: (out / "runs" / f"2_step_rw_clean_{c}" / "log.csv").stat().st_mtime_ns
            for c in CONTROLLERS} == logs


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.network
def test_unreachable_scheduler_is_one_line(tmp_path: Path) -> None:
    port = _free_port()  # nothing listens there
    p = _run_group([sys.executable, "-m", "hitl_bridge", "reproduce", "--only", "2",
                    "--no-px4", "--out", str(tmp_path / "r"), "--scheduler",
                    f"tcp://127.0.0.1:{port}"], timeout_s=300.0)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert lines[-1].startswith(f"error: --scheduler tcp://127.0.0.1:{port}: no Dask "
                                "scheduler answered within 10 s"), p.stderr
    assert not any(ln.startswith(("Traceback", "[")) for ln in lines)
    assert not (tmp_path / "r" / "tables.json").exists()


@pytest.mark.slow
@pytest.mark.network
def test_reproduce_on_an_existing_scheduler(tmp_path: Path) -> None:
    from distributed import LocalCluster

    out = tmp_path / "rep"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:  # any free port, not a busy 8787
        address = cluster.scheduler_address
        p = _run_group([sys.executable, "-m", "hitl_bridge", "reproduce", "--only", "3",
                        "--no-px4", "--out", str(out), "--scheduler", address])
    assert p.returncode == 0, p.stderr
    report = json.loads((out / "reproduce.json").read_text())
    assert report["engine"]["local_cluster"] is False
    assert report["engine"]["scheduler"] == address and report["engine"]["workers"] == 1
    js = json.loads((out / "tables.json").read_text())
    assert all(js["3"][st][m][c]["ours"] is not None for st in js["3"] for m in js["3"][st]
               for c in CONTROLLERS)
