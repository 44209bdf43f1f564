"""``hitl-bridge tune``: the declared grids, the criterion and the fair/best rules on synthetic
points (the sweep itself is minutes of CPU: docs/tune.md reports it), and the variants'
summary of ``reproduce``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from hitl_bridge.autopilot.attitude.controller import ControllerConfig
from hitl_bridge.core import config
from hitl_bridge.experiments import tune as tn
from hitl_bridge.experiments import variants as vr
from hitl_bridge.experiments.paper_tables import CONTROLLERS
from hitl_bridge.experiments.reproduce_variants import variants_markdown

ROOT = Path(__file__).resolve().parents[2]


def _runs(settling: float, sat: float, rw: float, fw: float) -> dict[str, Any]:
    r = {"rmse_deg": {a: rw for a in tn.AXES}, "saturated_share": 0.0}
    f = {"rmse_deg": {a: fw for a in tn.AXES}, "saturated_share": 0.0}
    return {"step_rw_clean": {"settling_mean_s": settling, "saturated_share": sat,
                              "rmse_deg": r["rmse_deg"]},
            "step_fw_clean": {"saturated_share": 0.0, "rmse_deg": f["rmse_deg"]},
            "step_rw_disturbed": r, "step_fw_disturbed": f}


def test_grids_contain_the_fair_family_and_table1() -> None:
    for c in CONTROLLERS:
        pts = tn.grid_points(c)
        family = [p for p in pts if all(p[k] == v for k, v in tn.FAIR_FIXED[c].items())]
        assert family, c
    assert {"k_scale": 1.0, "mu": 20.0} in tn.grid_points("fxtdo-fxtismc")


def test_fair_is_the_smallest_gain_meeting_c_and_best_the_lowest_rmse() -> None:
    # NDI: omega_n 2 too slow, 3 saturates, 4 meets (fair), 8 with zeta 0.7 has the lowest
    # disturbed RMSE and meets C (best); 10 would be better still but is too slow (no)
    pts = []
    for i, p in enumerate(tn.grid_points("ndi")):
        w, z = p["omega_n_rad_s"], p["zeta"]
        settling = 2.0 if w == 2.0 or w == 10.0 else 0.8
        sat = 0.5 if w == 3.0 else 0.0
        rmse = 1.0 / w + (0.0 if z == 0.7 else 0.01)
        pts.append({"index": i, "point": p, "runs": _runs(settling, sat, rmse, 2 * rmse)})
    sel = tn.select(pts, "ndi", reference_settling_s=0.9)
    assert sel["fair"]["point"] == {"omega_n_rad_s": 4.0, "zeta": 1.0}
    for mode in ("rw", "fw", "mission"):
        assert sel["best"][mode]["point"] == {"omega_n_rad_s": 8.0, "zeta": 0.7}
    assert sel["qualified"] == 2 * 6  # omega_n 4-8 (6 values) x 2 zetas


def test_nothing_meets_c_falls_back_as_declared() -> None:
    pts = [{"index": i, "point": p,
            "runs": _runs(5.0 - p["omega_n_rad_s"] / 10, 0.0, 1.0, 1.0)}
           for i, p in enumerate(tn.grid_points("ndi"))]
    sel = tn.select(pts, "ndi", reference_settling_s=0.1)
    assert sel["fair"]["point"]["omega_n_rad_s"] == 10.0  # the fastest settling
    assert "no omega_n_rad_s meets C" in sel["fair"]["note"]
    assert sel["best"]["rw"]["point"] == sel["fair"]["point"]


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_written_controller_files_load(controller: str, tmp_path: Path) -> None:
    point = tn.grid_points(controller)[-1]
    path = vr.write_controller_yaml(controller, point, "step", tmp_path / "c.yaml", "x")
    cfg = config.load(path, ControllerConfig)
    assert cfg.type == controller and cfg.gains.reference == "step"


def test_load_choice_without_the_gains_is_one_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "tune.json"
    bad.write_text('{"definitions": {}}')
    with pytest.raises(ValueError, match="no best_rw gains of ndi for the step reference"):
        vr.load_choice(bad, "step", "ndi", "best_rw", tmp_path)


def _report(held_rows: set[int]) -> dict[str, Any]:
    rows = [{"state": "roll", "metric": "rmse_deg", "ordering_holds": k in held_rows,
             "proposed_best": True, "our_order": list(CONTROLLERS),
             "paper": {c: 1.0 for c in CONTROLLERS}, "ours": {c: 1.0 for c in CONTROLLERS},
             "paper_order": list(CONTROLLERS)} for k in range(2)]
    return {"tables": {"4": {"caption": "c", "scenario": "s", "rows": rows}},
            "wall_time_s": 1.0, "transitions": {}}


def test_variants_markdown_counts_and_changed_rows() -> None:
    md = variants_markdown([("A", _report({0, 1})), ("B", _report({0}))])
    assert "| A | 2 of 2 | 2 of 2 |" in md and "| B | 1 of 2 | 2 of 2 |" in md
    assert "1 rows (of the tables flown in every variant) have the same verdicts" in md
    assert md.count("## Variant: ") == 2


@pytest.mark.slow
def test_the_fair_sweep_on_the_dask_engine_finds_the_shipped_fair_gains(tmp_path: Path) -> None:
    """The fair rule's sweep for the paper's reference definition (36 runs of the clean
    10 s steps) as tasks of a two-worker LocalCluster: every run reported once, and the
    fair gains chosen are docs/tune.json's (the sweep that file came from ran on a process
    pool; the runs are deterministic, so the engine must not change a choice)."""
    import json

    rep = tn.tune(tmp_path, ["step"], jobs=2, progress=False, fair_only=True)
    cost = rep["definitions"]["step"]["cost"]
    assert cost["runs"] == 36 and cost["jobs"] == 2 and cost["scheduler"] == "local"
    shipped = json.loads((ROOT / "docs/tune.json").read_text())["definitions"]["step"]
    for ctrl in CONTROLLERS:
        got = rep["definitions"]["step"]["controllers"][ctrl]["fair"]["point"]
        assert got == shipped["controllers"][ctrl]["fair"]["point"], ctrl
    assert json.loads((tmp_path / "tune.json").read_text())["definitions"]["step"]["cost"][
        "runs"] == 36


@pytest.mark.network  # a TCP connect to a Dask scheduler, as test_campaign_dask's
def test_an_unreachable_scheduler_is_one_line(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from hitl_bridge.cli.main import main

    code = main(["tune", "--fair-only", "--definition", "step", "--out", str(tmp_path),
                 "--scheduler", "tcp://127.0.0.1:9"])  # the discard port: nobody answers
    assert code == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln.startswith("error")]
    assert len(err) == 1
    assert err[0].startswith("error: --scheduler tcp://127.0.0.1:9: no Dask scheduler answered")
    assert not (tmp_path / "tune.json").exists()
