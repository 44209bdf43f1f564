"""What a run directory says about its run: ``summary.json``'s content (tracking, transitions,
allocator, link, faults) and the ``config/`` folder (the files flown and the values resolved)."""

from __future__ import annotations

import json
import math
import platform
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from hitl_bridge import __version__
from hitl_bridge.autopilot.guidance import VtolState
from hitl_bridge.core.paths import controller_config, resolve_config
from hitl_bridge.experiments import metrics
from hitl_bridge.experiments.runfiles import jsonable
from hitl_bridge.experiments.runner import Run, RunLog
from hitl_bridge.experiments.scenario import Scenario

__all__ = ["AXES", "summarize", "write_config"]

AXES = ("roll", "pitch", "yaw")


def summarize(sc: Scenario, run: Run, runlog: RunLog, wall_s: float,
              link: dict[str, Any]) -> dict[str, Any]:
    """The summary.json content (see module doc)."""
    t = runlog.column("t_s")
    sim_s = runlog.n * run.plant.dt_s
    dt = run.plant.dt_s
    rmse: dict[str, float] = {}
    ise: dict[str, float] = {}
    # tracking is measured while airborne (on the ground the attitude is the ground's), the
    # rule of hitl_bridge.experiments.reproduce's tables
    airborne = runlog.column("on_ground") < 0.5
    for ax in AXES:
        e = runlog.column(f"{ax}_deg") - runlog.column(f"{ax}_ref_deg")
        e = (e + 180.0) % 360.0 - 180.0
        e = e[np.isfinite(e) & airborne]
        rmse[ax] = metrics.rmse(e) if e.size else math.nan
        ise[ax] = metrics.ise(e, dt) if e.size else math.nan
    state = runlog.column("vtol_state")
    alt = runlog.column("altitude_m")
    transitions = {
        "forward": metrics.transitions(t, state, int(VtolState.TRANSITION_FW), alt),
        "backward": metrics.transitions(t, state, int(VtolState.TRANSITION_MC), alt),
    }
    mission = getattr(run.commander, "mission", None)
    out = {
        "scenario": sc.name,
        "controller": sc.controller,
        "estimator": sc.estimator,
        "seed": sc.seed,
        "sim_time_s": sim_s,
        "wall_time_s": wall_s,
        "realtime_factor": sim_s / wall_s if wall_s > 0 else math.inf,
        "attitude_rmse_deg": rmse,
        "attitude_ise_deg2_s": ise,
        "attitude_metrics_window": "airborne",
        "transitions": transitions,
        "allocator_saturation_time_s": metrics.saturation_time_s(
            runlog.column("allocator_saturated") > 0.5, dt),
        "allocator_iteration_limit_hits": run.autopilot.allocator.iteration_limit_hits,
        "autopilot_invalid_steps": run.autopilot.invalid_steps,
        "mission_phase": mission.phase.value if mission is not None else None,
        "landed": bool(run.autopilot.landed),
        "link": link,
        "version": __version__,
        "python": platform.python_version(),
    }
    from hitl_bridge.experiments.fault_report import fault_section

    faults = fault_section(run.plant, run.autopilot, runlog.as_dict())
    if faults is not None:  # only in runs with a fault or a failsafe
        out["faults"] = faults
    return out


def write_config(sc: Scenario, run: Run, out: Path) -> None:
    cdir = out / "config"
    cdir.mkdir(parents=True, exist_ok=True)
    for name, path in (("vehicle.yaml", sc.vehicle), ("sim.yaml", sc.sim),
                       ("autopilot.yaml", sc.autopilot)):
        shutil.copyfile(resolve_config(path), cdir / name)
    shutil.copyfile(controller_config(sc.controller), cdir / "controller.yaml")
    resolved = {
        "scenario": jsonable(sc),
        "sim_as_flown": jsonable(run.sim),
        "autopilot_as_flown": jsonable(run.autopilot_params),
        "controller_as_flown": jsonable(run.autopilot.controller_config),
    }
    (cdir / "resolved.json").write_text(json.dumps(resolved, indent=2, sort_keys=True) + "\n")
    # the scenario as flown (overrides applied), loadable as a scenario file (JSON is YAML)
    (cdir / "scenario.json").write_text(json.dumps({"kind": "scenario", **jsonable(sc)},
                                                   indent=2) + "\n")
