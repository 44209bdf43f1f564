"""Every file under configs/ loads; each class of mistake is a one-line ConfigError naming the
file and the key path; the CLI prints that line and exits 2 without a traceback."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from hitl_bridge.core import config
from hitl_bridge.core.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = sorted((ROOT / "configs").glob("**/*.yaml"))
VEHICLE = ROOT / "configs/vehicles/dual_system_hybrid.yaml"
SIM = ROOT / "configs/sim/default.yaml"


@pytest.mark.parametrize("path", CONFIGS, ids=[str(p.relative_to(ROOT)) for p in CONFIGS])
def test_every_config_file_loads(path: Path) -> None:
    assert config.load(path) is not None


def _base(path: Path) -> dict[str, Any]:
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


def _set(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    out = copy.deepcopy(data)
    node = out
    keys = dotted.split(".")
    for k in keys[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return out


_DELETE = object()

BAD = [
    # (base file, dotted key to change, new value, key path the error must name)
    (VEHICLE, "inertia.jyy_typo_kg_m2", 1.0, "inertia.jyy_typo_kg_m2"),  # unknown key
    (VEHICLE, "aero.C_L_alpha", _DELETE, "aero.C_L_alpha"),  # missing key
    (VEHICLE, "mass_kg", "eleven", "mass_kg"),  # wrong type
    (VEHICLE, "aero.C_m_q", float("nan"), "aero.C_m_q"),  # NaN
    (VEHICLE, "mass_kg", -11.0, "mass_kg"),  # negative mass
    (VEHICLE, "inertia.jxz_kg_m2", 2.0, "inertia.jxz_kg_m2"),  # non-PD inertia
    (SIM, "sensors.gps.rate_hz", 7, "sensors.gps.rate_hz"),  # rate not dividing 250 Hz
    (SIM, "sensors.barometer.rate_hz", 50.5, "sensors.barometer.rate_hz"),  # int expected
]


@pytest.mark.parametrize("base,key,value,path_named", BAD, ids=[b[1] for b in BAD])
def test_bad_config_is_one_line_error_naming_file_and_key(
    tmp_path: Path, base: Path, key: str, value: Any, path_named: str
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_set(_base(base), key, value)), encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        config.load(bad)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(str(bad))
    assert f": {path_named}:" in msg


def test_cli_check_config_prints_one_line_and_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_set(_base(VEHICLE), "mass_kg", -1.0)), encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, "-m", "hitl_bridge", "check-config", str(bad)],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "mass_kg" in lines[0] and str(bad) in lines[0]


def test_numba_cache_is_keyed_by_the_source_tree(tmp_path: Path) -> None:
    """Compiled kernels live in a directory named after a hash of the package's sources, so
    a changed constant module (hitl_bridge.model.layout) can never meet stale machine code."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = ("import hitl_bridge, numba, os; print(os.environ['NUMBA_CACHE_DIR']); "
            "print(numba.config.CACHE_DIR); print(hitl_bridge._numba_cache_dir())")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out[0] == out[1] == out[2]
    assert Path(out[0]).parent == tmp_path / "hitl-bridge"
    assert Path(out[0]).name.startswith("numba-") and Path(out[0]).is_dir()
    # an explicit NUMBA_CACHE_DIR wins
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out[0] == out[1] == str(tmp_path / "mine")


def _check_config(*files: Path | str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hitl_bridge", "check-config", *map(str, files)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_check_config_on_a_scenario_checks_every_file_it_references(tmp_path: Path) -> None:
    """A scenario naming a bad vehicle, a sim file that is not a sim, an autopilot whose output
    map is bad and a controller that does not exist: one error line per bad file, each naming
    the bad file and key and the referencing chain; exit 2. Before: ``ok`` (the scenario
    itself was the only file checked)."""
    vehicle = tmp_path / "vehicle.yaml"
    vehicle.write_text(yaml.safe_dump(_set(_base(VEHICLE), "mass_kg", -1.0)))
    outputs = tmp_path / "outputs.yaml"
    outputs.write_text("kind: outputs\nname: x\nchannels: []\nbogus_key: 1\n")
    autopilot = tmp_path / "autopilot.yaml"
    autopilot.write_text(yaml.safe_dump(
        {**_base(ROOT / "configs/autopilot/default.yaml"), "outputs": str(outputs)}))
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(yaml.safe_dump({
        **_base(ROOT / "configs/scenarios/step_rw_clean.yaml"),
        "vehicle": str(vehicle), "sim": str(VEHICLE), "autopilot": str(autopilot),
        "controller": "no-such-controller"}))
    proc = _check_config(scenario)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 4, proc.stderr
    assert errors[0] == (f"error: {vehicle}: mass_kg: expected a number > 0, got -1.0 "
                         f"(referenced by {scenario}: vehicle)")
    assert errors[1].startswith(f"error: {VEHICLE}: kind: expected 'sim'")
    assert errors[1].endswith(f"(referenced by {scenario}: sim)")
    assert errors[2].startswith(f"error: {outputs}: bogus_key: ")
    assert errors[2].endswith(f"(referenced by {scenario}: autopilot -> {autopilot}: "
                              "outputs)")
    assert errors[3].startswith(f"error: {scenario}: controller: expected one of ")
    assert errors[3].endswith("got 'no-such-controller'")
    assert "ok:" not in proc.stdout


def test_check_config_passes_the_shipped_scenarios_with_their_references() -> None:
    scenarios = sorted((ROOT / "configs/scenarios").glob("*.yaml"))
    proc = _check_config(*scenarios, ROOT / "configs/autopilot/default.yaml")
    assert proc.returncode == 0, proc.stderr
    oks = proc.stdout.splitlines()
    assert len(oks) == len(scenarios) + 1
    assert all("4 referenced file(s) ok" in ln for ln in oks[:-1])
    assert oks[-1].endswith("(AutopilotParams, 1 referenced file(s) ok)")
