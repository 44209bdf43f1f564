"""Monte-Carlo campaigns: the statistics against hand-computed values and scipy, and a small
campaign whose seeds must (clean scenario) or must not (turbulence) change the result."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from hitl_bridge.cli import main
from hitl_bridge.experiments.campaign import campaign, paired, statistics

ROOT = Path(__file__).resolve().parents[2]


def test_statistics_by_hand() -> None:
    v = [1.0, 2.0, 3.0, 4.0, math.inf]
    st = statistics(v)
    assert st["n"] == 4 and st["n_inf"] == 1
    assert st["mean"] == 2.5 and st["min"] == 1.0 and st["max"] == 4.0
    sd = math.sqrt(((1.5**2) * 2 + 0.5**2 * 2) / 3)  # n - 1
    assert st["std"] == pytest.approx(sd, rel=1e-12)
    # Student's t for 3 degrees of freedom at 97.5 %: 3.182446 (tables)
    assert st["ci95"] == pytest.approx(3.182446 * sd / 2.0, rel=1e-6)
    assert statistics([math.inf]) == {"n": 0, "n_inf": 1}


def test_paired_comparison() -> None:
    base = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    other = [1.5, 1.2, 1.1, 0.9, 1.3, 1.4, 1.0]  # one tie (dropped), five worse, one better
    pc = paired(base, other)
    assert pc["n"] == 7 and pc["base_better"] == 5 and pc["other_better"] == 1
    assert pc["mean_diff"] == pytest.approx(np.mean(np.subtract(other, base)), rel=1e-12)
    nz = [d for d in np.subtract(other, base) if d != 0.0]
    assert pc["wilcoxon_p"] == pytest.approx(stats.wilcoxon(nz).pvalue, rel=1e-12)
    assert paired(base[:5], other[:5])["wilcoxon_p"] is None  # too few to mean anything


def test_small_campaign_seeds_and_outputs(tmp_path: Path) -> None:
    # clean RW step, ideal estimator: nothing random reaches the loop, every seed the same
    clean = campaign(ROOT / "configs/scenarios/step_rw_clean.yaml", tmp_path / "clean",
                     controllers=["fxtdo-fxtismc", "ndi"], seeds=[1, 2, 3], jobs=2,
                     progress=False)
    assert not clean["failed"] and len(clean["runs"]) == 6
    for c in ("fxtdo-fxtismc", "ndi"):
        st = clean["statistics"]["rmse_roll_deg"][c]
        assert st["n"] == 3 and st["std"] == 0.0
    # the run's own summary.json carries the same RMSE the campaign reports
    s = json.loads((tmp_path / "clean/runs/ndi/seed-2/summary.json").read_text())
    assert s["seed"] == 2 and s["controller"] == "ndi"
    r = next(x for x in clean["runs"] if x["controller"] == "ndi" and x["seed"] == 2)
    assert r["metrics"]["rmse_pitch_deg"] == s["attitude_rmse_deg"]["pitch"]
    assert not (tmp_path / "clean/runs/ndi/seed-2/link.tlog").exists()  # not kept
    rows = list(csv.DictReader((tmp_path / "clean/runs.csv").open()))
    assert len(rows) == 6 and {"overshoot_roll_pct", "settling_yaw_s"} <= set(rows[0])
    assert "| rmse_roll_deg |" in (tmp_path / "clean/campaign.md").read_text()
    assert (tmp_path / "clean/campaign.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the disturbed step (Dryden turbulence): seeds differ
    dist = campaign(ROOT / "configs/scenarios/step_rw_disturbed.yaml", tmp_path / "dist",
                    controllers=["fxtdo-fxtismc"], seeds=[1, 2], jobs=2, progress=False,
                    codec=False)
    rm = [x["metrics"]["rmse_roll_deg"] for x in dist["runs"]]
    assert rm[0] != rm[1]


def test_campaign_command_errors_are_one_line(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["campaign", str(ROOT / "configs/scenarios/step_rw_clean.yaml"), "--controllers",
               "no-such-law", "--seeds", "2", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1
