"""``hitl-bridge tune``: every controller's gains swept on a declared grid, under one declared
criterion, and the "fair" and "best" gains of each (issue 11).

The rule was written (here and in docs/tuning.md) before any of its results, and is the same
for the three controllers:

* **Runs.** Each grid point flies the paper's four 3 deg steps (``step_{rw,fw}_{clean,
  disturbed}.yaml``: the plant of the paper's model, ideal state, seed 1), with the reference
  definition being tuned for (``step`` or ``shaped``), the autopilot called directly (the
  loopback's MAVLink codec would only round the state to float32, at 2.5 times the cost).
* **Criterion C** (what a tuning may not trade for accuracy): (1) the mean 2 % settling time
  over roll, pitch and yaw of the clean RW step is no longer than FxTDO-FxTISMC's with the
  paper's Table 1 gains, flown in the same sweep; (2) the allocator is saturated in at most
  :data:`SATURATION_MAX` of the control ticks of each clean step (RW and FW).
* **Fair** (today's rule, kept): the fixed parameters of :data:`FAIR_FIXED` and the smallest
  gain of the grid (NDI omega_n, FTDO-NTSMC k) that meets C. FxTDO-FxTISMC's fair gains are
  Table 1's. If no grid gain meets C, the fair gain is the one with the shortest settling time
  (reported as such).
* **Best**: among all the grid points that meet C, per mode the one with the lowest mean of the
  three axes' RMSE in that mode's disturbed step (RW -> Tables 2 and 4, FW -> Tables 3 and 5);
  for the missions (Tables 6-7, both modes) the lowest mean of the six. If none meets C, the
  fair gains (reported as such).

The grid (:data:`GRIDS`) brackets each baseline's fair gain and the gains the issue names
(NDI omega_n 8, FTDO-NTSMC k 7, L 20); FxTDO-FxTISMC's grid scales Table 1's sliding-surface
gains k1, k2 together and its reaching gain mu. Runs are independent tasks of the campaign's
engine (:mod:`~hitl_bridge.experiments.engine`: a Dask LocalCluster of ``jobs`` workers, one per
core by default, or an existing cluster at ``scheduler``); the cost (runs, wall and CPU
seconds, workers) is in the report.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hitl_bridge.experiments import engine
from hitl_bridge.experiments.paper_tables import CONTROLLER_LABELS, CONTROLLERS
from hitl_bridge.experiments.progress import Progress
from hitl_bridge.experiments.variants import apply_variant, write_controller_yaml

#: the share of control ticks a clean step may spend with the allocator saturated
SATURATION_MAX = 0.10
#: the declared grids: controller -> parameter -> values
GRIDS: dict[str, dict[str, tuple[float, ...]]] = {
    "ndi": {"omega_n_rad_s": (2.0, 3.0, 4.0, 4.5, 5.0, 6.0, 7.0, 8.0, 10.0),
            "zeta": (0.7, 1.0)},
    "ftdo-ntsmc": {"k": (1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 7.0, 10.0), "beta": (0.5, 1.0, 2.0),
                   "lipschitz": (5.0, 20.0)},
    "fxtdo-fxtismc": {"k_scale": (0.5, 1.0, 2.0), "mu": (10.0, 20.0, 40.0)},
}
#: the fair rule's fixed parameters; the remaining one (the first of GRIDS) is the gain
FAIR_FIXED: dict[str, dict[str, float]] = {
    "ndi": {"zeta": 1.0},
    "ftdo-ntsmc": {"beta": 1.0, "lipschitz": 5.0},
    "fxtdo-fxtismc": {"k_scale": 1.0, "mu": 20.0},
}
#: the swept scenarios and the table whose rows each gives
SCENARIOS: dict[str, int] = {"step_rw_clean": 2, "step_fw_clean": 3,
                             "step_rw_disturbed": 4, "step_fw_disturbed": 5}
DEFINITIONS = ("step", "shaped")
AXES = ("roll", "pitch", "yaw")


def grid_points(controller: str) -> list[dict[str, float]]:
    """Every point of a controller's grid, in a fixed order."""
    g = GRIDS[controller]
    return [dict(zip(g, vals, strict=True)) for vals in itertools.product(*g.values())]


def run_metrics(d: dict[str, np.ndarray], table: int) -> dict[str, Any]:
    """The table's metrics, every axis' RMSE and the saturated share of one run's log."""
    from hitl_bridge.experiments import metrics
    from hitl_bridge.experiments.reproduce import _wrap_deg, table_metrics

    out: dict[str, Any] = {"table": table_metrics(d, table)}
    rmse = {}
    for ax in AXES:
        e = _wrap_deg(d[f"{ax}_deg"] - d[f"{ax}_ref_deg"])
        rmse[ax] = metrics.rmse(e[np.isfinite(e)])
    out["rmse_deg"] = rmse
    if table == 2:
        ts = [metrics.settling_time_s(d["t_s"], d[f"{ax}_deg"], float(d[f"{ax}_ref_deg"][0]),
                                      float(d[f"{ax}_ref_deg"][-1]), 2.0) for ax in AXES]
        out["settling_mean_s"] = float(np.mean(ts))
    sat = d["allocator_saturated"]
    out["saturated_share"] = float(np.mean(sat[np.isfinite(sat)] > 0.5))
    return out


def _evaluate(job: tuple[str, int, str, str, str]) -> dict[str, Any]:
    """Worker: fly one grid point in one scenario; return its metrics."""
    import logging

    logging.basicConfig(level=logging.WARNING)
    from hitl_bridge.experiments.reproduce import scenario_path
    from hitl_bridge.experiments.runner import build, run_direct
    from hitl_bridge.experiments.scenario import load_scenario

    controller, index, definition, scenario, yaml_path = job
    sc = apply_variant(load_scenario(scenario_path(scenario), controller=yaml_path),
                       definition, None)
    t0 = time.perf_counter()
    c0 = time.process_time()
    # the autopilot called directly (no MAVLink codec): 2.5 times cheaper than the loopback
    # reproduce flies; the two differ by the float32 rounding of HIL_STATE_QUATERNION only
    d = run_direct(build(sc)).as_dict()
    m = run_metrics(d, SCENARIOS[scenario])
    m.update(controller=controller, index=index, definition=definition, scenario=scenario,
             wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)
    return m


def _mean(v: dict[str, float]) -> float:
    return float(np.mean([v[a] for a in AXES]))


def select(points: list[dict[str, Any]], controller: str, reference_settling_s: float
           ) -> dict[str, Any]:
    """Apply criterion C and the fair and best rules (module doc) to one controller's
    evaluated grid points (each: ``point``, ``runs`` scenario -> metrics). Points without
    disturbed runs (a fair-only sweep) take no part in the best choice."""
    for p in points:
        r = p["runs"]
        p["settling_mean_s"] = r["step_rw_clean"]["settling_mean_s"]
        p["saturated_clean"] = max(r["step_rw_clean"]["saturated_share"],
                                   r["step_fw_clean"]["saturated_share"])
        p["meets"] = bool(p["settling_mean_s"] <= reference_settling_s
                          and p["saturated_clean"] <= SATURATION_MAX)
        if "step_rw_disturbed" in r and "step_fw_disturbed" in r:
            p["rmse_rw"] = _mean(r["step_rw_disturbed"]["rmse_deg"])
            p["rmse_fw"] = _mean(r["step_fw_disturbed"]["rmse_deg"])
            p["rmse_mission"] = 0.5 * (p["rmse_rw"] + p["rmse_fw"])
    fixed = FAIR_FIXED[controller]
    gain = next(iter(GRIDS[controller]))
    family = [p for p in points if all(p["point"][k] == v for k, v in fixed.items())]
    if controller == "fxtdo-fxtismc":
        fair, fair_note = family[0], "Table 1"
    else:
        ok = [p for p in family if p["meets"]]
        if ok:
            fair = min(ok, key=lambda p: p["point"][gain])
            fair_note = f"smallest {gain} meeting C"
        else:
            fair = min(family, key=lambda p: p["settling_mean_s"])
            fair_note = f"no {gain} meets C: the fastest settling"
    best: dict[str, Any] = {}
    qualified = [p for p in points if p["meets"] and "rmse_rw" in p]
    if not any("rmse_rw" in p for p in points):  # fair only: no best
        return {"fair": {"index": fair["index"], "point": fair["point"], "note": fair_note},
                "best": {}, "qualified": sum(p["meets"] for p in points), "points": points}
    for mode in ("rw", "fw", "mission"):
        if qualified:
            b = min(qualified, key=lambda p: p[f"rmse_{mode}"])
            best[mode] = {"index": b["index"], "point": b["point"],
                          "note": f"lowest {mode} disturbed RMSE meeting C"}
        else:
            best[mode] = {"index": fair["index"], "point": fair["point"],
                          "note": "nothing meets C: the fair gains"}
    return {"fair": {"index": fair["index"], "point": fair["point"], "note": fair_note},
            "best": best, "qualified": len(qualified), "points": points}


def tune(out: str | Path, definitions: Sequence[str] = DEFINITIONS, jobs: int | None = None,
         progress: bool = True, fair_only: bool = False,
         scheduler: str | None = None) -> dict[str, Any]:
    """Sweep, select and write ``tune.json``, ``tune.md`` and the chosen controllers' YAML
    files (``controllers/<definition>/<controller>_<fair|best_mode>.yaml``) into ``out``.

    ``fair_only``: the fair rule's grid points and clean steps only (about a ninth of the
    runs): the fair gains, no best. An existing ``out/tune.json`` keeps the definitions this
    call does not sweep."""
    if jobs is not None and jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    for d in definitions:
        if d not in DEFINITIONS:
            raise ValueError(f"no reference definition {d!r} (step or shaped)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs_list: list[tuple[str, int, str, str, str]] = []
    scenarios = [s for s in SCENARIOS if not fair_only or "clean" in s]
    for definition in definitions:
        for ctrl in CONTROLLERS:
            for i, point in enumerate(grid_points(ctrl)):
                if fair_only and not all(point[k] == v for k, v in FAIR_FIXED[ctrl].items()):
                    continue
                y = write_controller_yaml(ctrl, point, definition,
                                          out / "grid" / definition / f"{ctrl}_{i:02d}.yaml",
                                          f"tune grid point {i}: {point}")
                for scen in scenarios:
                    jobs_list.append((ctrl, i, definition, scen, str(y.resolve())))
    t0 = time.perf_counter()
    done: dict[tuple[str, int, str, str, str], dict[str, Any]] = {}
    failed: list[str] = []
    # the campaign's engine: a Dask LocalCluster (one worker per core, or --jobs) or an
    # existing cluster (--scheduler); results in the order they finish, kept by job
    with engine.client(scheduler, jobs) as cl:
        cluster = engine.describe(cl)
        if progress:
            print(f"tune: {len(jobs_list)} runs on {cluster['workers']} Dask worker(s) at "
                  f"{cluster['scheduler']} -> {out}/", file=sys.stderr, flush=True)
        with Progress(len(jobs_list), "tune", enabled=progress) as bar:

            def on_done(job: tuple[str, int, str, str, str], r: dict[str, Any] | None,
                        exc: BaseException | None) -> None:
                if r is None:
                    failed.append(f"{job[0]} grid point {job[1]} ({job[2]}) in {job[3]}: "
                                  f"{type(exc).__name__}: {exc}")
                    bar.write(f"tune: FAILED {failed[-1]}")
                else:
                    done[job] = r
                bar.update(1, f"{job[0]} point {job[1]} {job[3]}")

            engine.run_tasks(cl, _evaluate, jobs_list,
                             [f"tune-{d}-{c}-{i:02d}-{sc}" for c, i, d, sc, _ in jobs_list],
                             on_done)
    if failed:
        raise RuntimeError(f"{len(failed)} of {len(jobs_list)} tune runs failed, the first: "
                           f"{failed[0]}")
    results = [done[j] for j in jobs_list]  # the sweep's order, whatever the finishing order
    wall = time.perf_counter() - t0
    cost = {"runs": len(results), "jobs": cluster["workers"], "wall_s": wall,
            "cpu_s": float(sum(r["cpu_s"] for r in results)), "fair_only": fair_only,
            "scheduler": scheduler or "local"}
    previous: dict[str, Any] = {}
    if (out / "tune.json").exists():
        previous = json.loads((out / "tune.json").read_text())
    report: dict[str, Any] = {
        "rule": __doc__, "saturation_max": SATURATION_MAX,
        "grids": {c: {k: list(v) for k, v in g.items()} for c, g in GRIDS.items()},
        "fair_fixed": FAIR_FIXED, "definitions": dict(previous.get("definitions", {}))}
    for definition in definitions:
        by: dict[tuple[str, int], dict[str, Any]] = {}
        for r in results:
            if r["definition"] != definition:
                continue
            key = (r["controller"], r["index"])
            by.setdefault(key, {"index": r["index"], "point": grid_points(r["controller"])
                                [r["index"]], "runs": {}})["runs"][r["scenario"]] = {
                k: r[k] for k in ("table", "rmse_deg", "saturated_share", "settling_mean_s")
                if k in r}
        ref_idx = grid_points("fxtdo-fxtismc").index(FAIR_FIXED["fxtdo-fxtismc"])
        ref_s = by[("fxtdo-fxtismc", ref_idx)]["runs"]["step_rw_clean"]["settling_mean_s"]
        dd: dict[str, Any] = {"fxtismc_table1_settling_mean_s": ref_s, "controllers": {},
                              "cost": cost}
        for ctrl in CONTROLLERS:
            pts = sorted((v for (c, _), v in by.items() if c == ctrl), key=lambda p: p["index"])
            sel = select(pts, ctrl, ref_s)
            choice = {"fair": sel["fair"],
                      **{f"best_{m}": b for m, b in sel["best"].items()}}
            for name, ch in choice.items():
                ch["file"] = str(write_controller_yaml(
                    ctrl, ch["point"], definition,
                    out / "controllers" / definition / f"{ctrl}_{name}.yaml",
                    f"hitl-bridge tune: {CONTROLLER_LABELS[ctrl]} {name} ({ch['note']}), "
                    f"reference {definition}").relative_to(out))
            dd["controllers"][ctrl] = sel
        report["definitions"][definition] = dd
    (out / "tune.json").write_text(json.dumps(_finite(report), indent=1) + "\n")
    (out / "tune.md").write_text(tune_markdown(report))
    if progress:
        print(f"tune: {len(results)} runs in {wall:.0f} s wall, "
              f"{cost['cpu_s']:.0f} s CPU in the workers; {out / 'tune.md'}",
              file=sys.stderr, flush=True)
    return report


def _finite(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def _num(v: Any) -> float:
    if v == "inf":
        return math.inf
    if v is None:
        return math.nan
    return float(v)


def _point_text(point: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:g}" for k, v in point.items())


def tune_markdown(report: dict[str, Any]) -> str:
    """tune.md: the rule, the cost, per definition and controller the fair and best gains,
    and per disturbed cell (RMSE, deg) the fair value, the best value and the range over the
    grid points that meet C."""
    lines = ["# Baseline sensitivity: `hitl-bridge tune`", "",
             "The rule (declared before the results, the same for the three controllers) is "
             "in docs/tuning.md and hitl_bridge/experiments/tune.py.", ""]
    for definition, dd in report["definitions"].items():
        c = dd["cost"]
        lines += [f"## Reference `{definition}`", "",
                  f"Cost: {c['runs']} runs of 10 s in {c['wall_s']:.0f} s wall with "
                  f"{c['jobs']} job(s) ({c['cpu_s']:.0f} s CPU in the workers)"
                  + (", the fair rule's points and clean steps only (no best)."
                     if c["fair_only"] else "."), "",
                  f"FxTDO-FxTISMC (Table 1) clean RW mean settling time: "
                  f"{_num(dd['fxtismc_table1_settling_mean_s']):.3f} s (criterion C(1)).", "",
                  "| controller | grid points meeting C | fair | best RW | best FW | "
                  "best missions |", "|---|---|---|---|---|---|"]
        for ctrl, sel in dd["controllers"].items():
            cells = [f"{_point_text(sel['fair']['point'])} ({sel['fair']['note']})"]
            cells += [_point_text(sel["best"][m]["point"]) if m in sel["best"] else "not swept"
                      for m in ("rw", "fw", "mission")]
            lines.append(f"| {CONTROLLER_LABELS[ctrl]} | {sel['qualified']} of "
                         f"{len(sel['points'])} | " + " | ".join(cells) + " |")
        if c["fair_only"]:
            lines.append("")
            continue
        lines += ["", "RMSE (deg) of the disturbed steps: fair / best / [min, max] over the "
                  "grid points meeting C.", "",
                  "| controller | " + " | ".join(f"{m} {a}" for m in ("RW", "FW")
                                                  for a in AXES) + " |",
                  "|---|" + "---|" * 6]
        for ctrl, sel in dd["controllers"].items():
            pts = {p["index"]: p for p in sel["points"]}
            fair = pts[sel["fair"]["index"]]
            cells = []
            for mode, scen in (("rw", "step_rw_disturbed"), ("fw", "step_fw_disturbed")):
                best = pts[sel["best"][mode]["index"]]
                for a in AXES:
                    vals = [_num(p["runs"][scen]["rmse_deg"][a]) for p in sel["points"]
                            if p["meets"]]
                    rng = f"[{min(vals):.3g}, {max(vals):.3g}]" if vals else "—"
                    cells.append(f"{_num(fair['runs'][scen]['rmse_deg'][a]):.3g} / "
                                 f"{_num(best['runs'][scen]['rmse_deg'][a]):.3g} / {rng}")
            lines.append(f"| {CONTROLLER_LABELS[ctrl]} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def run_tune_command(args: Any) -> int:
    """``hitl-bridge tune``."""
    try:
        tune(args.out, args.definition or DEFINITIONS, jobs=args.jobs,
             fair_only=args.fair_only, scheduler=args.scheduler)
    except (ValueError, engine.SchedulerUnreachable) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # runs that failed: named, nothing reported as complete
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"tune: {Path(args.out) / 'tune.md'}")
    return 0
