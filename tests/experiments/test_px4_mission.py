"""PX4's row of Tables 6-7 (issue 9 item 4): the paper's mission as a PX4 mission, flown by PX4.

The flight (marker ``px4``) runs when a PX4 SITL build is found (``HITL_BRIDGE_PX4``, else
``../shared/px4-sitl/run-px4-sitl``), lockstep as fast as PX4 answers; every wait ends on an
event with a wall-clock ceiling (:mod:`hitl_bridge.experiments.px4_mission`). The rest checks,
without PX4, what ``reproduce`` says and writes when PX4 is missing.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from hitl_bridge.experiments import px4_mission as pm
from hitl_bridge.experiments import reproduce as rp
from hitl_bridge.experiments.paper_tables import CONTROLLERS

PX4, WHY = pm.find_px4()
needs_px4 = [pytest.mark.px4, pytest.mark.network, pytest.mark.skipif(PX4 is None, reason=WHY)]


@pytest.fixture(scope="module")
def px4_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    assert PX4 is not None
    out = tmp_path_factory.mktemp("px4") / "px4_mission"
    return out, pm.fly(PX4, out)


@pytest.mark.px4
@pytest.mark.network
@pytest.mark.skipif(PX4 is None, reason=WHY)
def test_px4_flies_the_paper_mission_and_gets_the_tables_metrics(
        px4_run: tuple[Path, dict[str, Any]]) -> None:
    """Take-off to 150 m, forward transition, the legs, back transition, landing: PX4 flies
    it all (the mission ends landed and disarmed), and the figures are those of a real
    flight, computed against PX4's own setpoint on the plant's truth."""
    out, fig = px4_run
    print("px4 mission figures:", fig)
    assert 148.0 <= fig["max_altitude_m"] <= 156.0
    fw, mc = fig["transitions"]["forward"], fig["transitions"]["backward"]
    assert len(fw) == 1 and len(mc) == 1, fig["transitions"]
    assert fw[0]["completed"] and mc[0]["completed"]
    assert 1.0 <= fw[0]["duration_s"] <= 30.0 and 1.0 <= mc[0]["duration_s"] <= 40.0
    # configs/px4 is tuned for small transition altitude changes (tests/bridge/test_px4_sitl.py)
    assert fw[0]["altitude_change_m"] <= 5.0 and mc[0]["altitude_change_m"] <= 5.0
    assert fig["airborne_s"] >= 200.0  # climb, ~2.7 km of FW, descent
    # the ATTITUDE_TARGET stream covered the flight (at most 100 ms old at 95 % of the
    # airborne truth samples)
    assert fig["samples"] >= 0.95 * fig["airborne_samples"]
    # PX4's own estimate matches the truth at the same instants: the clocks agree (an offset
    # of 0.1 s would show as degrees in the turns)
    for ax in ("roll", "pitch"):
        assert fig["estimate_error_rms_deg"][ax] < 1.0
    for ax in ("roll", "pitch", "yaw"):
        m = fig["metrics"][ax]
        assert math.isfinite(m["rmse_deg"]) and 0.0 < m["rmse_deg"] < 10.0
        # ISE = RMSE^2 x the time it was taken over (the rectangle rule of the tables)
        assert m["ise_deg2_s"] == pytest.approx(m["rmse_deg"] ** 2 * fig["samples"] * 0.02,
                                                rel=1e-9)
    for name in ("summary.json", "truth.csv", "px4-1.ulg", "px4_setpoints.csv", "px4_vtol.csv",
                 "px4_mission.json"):
        assert (out / name).exists(), name
    md = pm.markdown(fig, {})
    assert "| px4_mission | PX4 (stock" in md


def test_reproduce_says_in_one_line_when_there_is_no_px4(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HITL_BRIDGE_PX4", raising=False)
    monkeypatch.setattr(pm, "DEFAULT_PX4", tmp_path / "no-px4" / "run-px4-sitl")
    said: list[str] = []
    specs = [rp.RunSpec(6, "full_mission", c, str(tmp_path / c)) for c in CONTROLLERS]
    row, md = rp._px4_row(tmp_path, specs, {}, True, said.append)
    assert len(said) == 1 and "PX4 row is left out" in said[0] and "HITL_BRIDGE_PX4" in said[0]
    assert row is not None and "skipped" in row
    assert "No PX4 row: no PX4 SITL build" in md
    # --no-px4, or no Table 6 / 7 in the run: nothing is said, nothing is added
    said.clear()
    assert rp._px4_row(tmp_path, specs, {}, False, said.append) == (None, "")
    two = [rp.RunSpec(2, "step_rw_clean", "ndi", str(tmp_path / "x"))]
    assert rp._px4_row(tmp_path, two, {}, True, said.append) == (None, "") and not said


def test_the_stand_in_rows_of_the_section() -> None:
    m = {a: {"rmse_deg": 0.5, "ise_deg2_s": 60.0} for a in ("roll", "pitch", "yaw")}
    tr = {"forward": [{"duration_s": 2.5, "altitude_change_m": 0.2, "completed": True}],
          "backward": []}
    md = pm.markdown(None, {(6, "ndi"): {"metrics": m, "transitions": tr}}, "skipped")
    row = next(ln for ln in md.splitlines() if ln.startswith("| full_mission | NDI"))
    assert row.count("0.5000") == 3 and row.count("60.0000") == 3
    assert "| 2.50 | 0.20 | none | — |" in row
