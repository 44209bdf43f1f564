"""``hitl-bridge reproduce``: rerun the paper's experiments and put our numbers next to its.

Every table of :data:`hitl_bridge.experiments.paper_tables.TABLES` is flown with the three
controllers through :func:`hitl_bridge.experiments.fly.fly` (one run directory each under
``DIR/runs/<table>_<scenario>_<controller>/``), then the metrics are computed from each run's
``log.csv`` and written as

* ``tables.md`` — per table and row: the paper's value and ours per controller, the paper's
  ordering of the controllers, ours, and whether it holds; the transitions of the full mission
  next to the paper's 3.456 s, 35.044 s and < 1 m; the wall time of every run;
* ``tables.json`` — table -> state -> metric -> controller -> {"paper", "ours"};
* ``reproduce.json`` — the verdicts, transitions, wall times and link pacing as data;
* ``figures/`` — the paper's Figures 3-4 (reference and actual attitude of the three
  controllers, one figure per mode and condition with a panel per axis) and Figure 5 (the
  full mission of the three controllers), plus the HITL-like mission in the same layout.

Metric definitions (:mod:`hitl_bridge.experiments.metrics`): Tables 2-3 overshoot (% of the
step) and 2 %-band settling time from the step; Table 3's yaw row RMSE and ISE (the FW yaw
reference is the coordinated turn's, not a step); Tables 4-7 RMSE (deg) and ISE (deg²·s) of
Θ − Θ_d over every control tick that has a reference (the whole run), the yaw error wrapped
to ±180 deg.

Runs are independent and deterministic given their seed, so they are tasks of the campaign
engine (:mod:`hitl_bridge.experiments.engine`): a Dask LocalCluster of ``jobs`` worker
processes (one per core by default), or an existing cluster with ``scheduler``. The
real-time runs (link.realtime, Table 7: 300 s of sim each over TCP to an autopilot process)
go to a LocalCluster of their own on this machine, one worker per run, all at once: they wait
on the wall clock, not on the CPU, and what they measure (the pacing) is this machine's.

Each run's result is stored as it arrives in ``DIR/results.jsonl``
(:mod:`hitl_bridge.experiments.results_store`), keyed by its table, resolved scenario,
controller and seed: a rerun in the same ``DIR`` flies only what is missing (a stored run
whose ``log.csv`` is gone is flown again: the figures need it) and writes the same tables.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments import metrics
from hitl_bridge.experiments.paper_tables import (
    CONTROLLER_LABELS,
    CONTROLLERS,
    METRIC_LABELS,
    PAPER_TRANSITIONS,
    STATE_LABELS,
    TABLES,
)
from hitl_bridge.experiments.results_store import RunKey
from hitl_bridge.experiments.runfiles import jsonable
from hitl_bridge.experiments.variants import (
    DEFAULT_TUNE_FILE,
    TUNE_CHOICE,
    Variant,
    apply_variant,
    load_choice,
)

F64 = NDArray[np.float64]
AXES = ("roll", "pitch", "yaw")
#: the paper's Figures 3-4: (file stem, RW table, FW table): Figure 3 without disturbance,
#: Figure 4 with, each RW (a)-(c) and FW (d)-(f)
PAPER_STEP_FIGURES = (("figure3_clean", 2, 3), ("figure4_disturbed", 4, 5))
#: ours: one figure per mode and condition, the three axes stacked
STEP_FIGURES = (("steps_rw_clean", 2), ("steps_rw_disturbed", 4),
                ("steps_fw_clean", 3), ("steps_fw_disturbed", 5))
SHORT = {"ndi": "NDI", "ftdo-ntsmc": "FTDO", "fxtdo-fxtismc": "FxT"}


@dataclass(frozen=True)
class RunSpec:
    table: int
    scenario: str
    controller: str
    out_dir: str
    realtime: bool = False
    #: the controller YAML flown (None: the controller's shipped file)
    controller_file: str | None = None
    reference: str | None = None
    model: str | None = None

    def load(self) -> Any:
        """The run's scenario with the variant applied."""
        from hitl_bridge.experiments.scenario import load_scenario

        sc = load_scenario(scenario_path(self.scenario),
                           controller=self.controller_file or self.controller)
        return apply_variant(sc, self.reference, self.model)

    @property
    def name(self) -> str:
        return Path(self.out_dir).name


def scenario_path(name: str) -> Path:
    return CONFIG_DIR / "scenarios" / f"{name}.yaml"


def plan(out: Path, only: Iterable[int] | None = None, variant: Variant | None = None
         ) -> list[RunSpec]:
    """The runs of the chosen tables (all of 2-7 by default), real-time runs first. With a
    tune file (``variant``), each controller flies the gains it chose for that table, written
    to ``out/controllers/``. Raises ValueError for a table outside 2-7 or a tune file without
    the gains asked for."""
    from hitl_bridge.experiments.scenario import load_scenario

    variant = variant or Variant()
    tables = sorted(set(only)) if only else sorted(TABLES)
    specs: list[RunSpec] = []
    for n in tables:
        if n not in TABLES:
            raise ValueError(f"no table {n} (the paper's tables are 2-7)")
        tab = TABLES[n]
        sc = load_scenario(scenario_path(tab.scenario))  # checked before anything runs
        definition = variant.reference or sc.reference.definition or "shaped"
        for ctrl in CONTROLLERS:
            cfile = None
            if variant.tune_file is not None:
                which = "fair" if variant.baselines == "fair" else f"best_{TUNE_CHOICE[n]}"
                cfile = str(load_choice(variant.tune_file, definition, ctrl, which,
                                        out / "controllers" / definition))
            elif variant.baselines == "best":
                raise ValueError("--baselines best needs a tune file (hitl-bridge tune)")
            spec = RunSpec(n, tab.scenario, ctrl,
                           str(out / "runs" / f"{n}_{tab.scenario}_{ctrl}"),
                           realtime=sc.link.realtime, controller_file=cfile,
                           reference=variant.reference, model=variant.model)
            spec.load()
            specs.append(spec)
    return sorted(specs, key=lambda s: not s.realtime)


def _wrap_deg(x: F64) -> F64:
    return np.asarray((x + 180.0) % 360.0 - 180.0, dtype=np.float64)


def table_metrics(d: dict[str, F64], table: int, t_step_s: float = 2.0
                  ) -> dict[str, dict[str, float]]:
    """Our values of a table's rows from a run's log columns: state -> metric -> value.

    ``d``: columns of log.csv (:func:`hitl_bridge.experiments.fly.read_csv`), uniform time
    ``t_s`` at the control rate; angles in degrees."""
    t = d["t_s"]
    dt = float(t[1] - t[0])
    out: dict[str, dict[str, float]] = {}
    for (state, metric) in TABLES[table].rows:
        y, r = d[f"{state}_deg"], d[f"{state}_ref_deg"]
        ok = np.isfinite(y) & np.isfinite(r)
        if "on_ground" in d and metric in ("rmse_deg", "ise_deg2_s"):
            # tracking is measured in flight: on the ground (before take-off, after landing,
            # disarmed) the attitude is the ground's, whatever the controller (the same rule
            # for all three; the step tests are airborne throughout)
            ok &= d["on_ground"] < 0.5
        if metric in ("overshoot_pct", "settling_time_s"):
            before = r[ok & (t < t_step_s)]
            after = r[ok & (t >= t_step_s)]
            y0, r1 = float(before[-1]), float(after[-1])
            fn = metrics.overshoot_pct if metric == "overshoot_pct" else metrics.settling_time_s
            value = fn(t[ok], y[ok], y0, r1, t_step_s)
        else:
            e = _wrap_deg(y[ok] - r[ok])
            value = metrics.rmse(e) if metric == "rmse_deg" else metrics.ise(e, dt)
        out.setdefault(state, {})[metric] = value
    return out


def _run_one(spec: RunSpec) -> dict[str, Any]:
    """Worker: fly one run, draw its own figures, compute its table's metrics."""
    import logging

    logging.basicConfig(level=logging.WARNING)
    from hitl_bridge.experiments.figures import run_figures
    from hitl_bridge.experiments.fly import fly
    from hitl_bridge.experiments.runfiles import read_csv

    t0 = time.perf_counter()
    summary = fly(spec.load(), spec.out_dir)
    fly_s = time.perf_counter() - t0
    run_figures(spec.out_dir)
    d = read_csv(Path(spec.out_dir) / "log.csv")
    link = summary.get("link", {})
    return {
        "metrics": table_metrics(d, spec.table),
        "transitions": summary["transitions"],
        "fly_wall_s": fly_s,
        "wall_s": time.perf_counter() - t0,
        "sim_time_s": summary["sim_time_s"],
        "mission_phase": summary.get("mission_phase"),
        "landed": summary.get("landed"),
        "link": {k: link[k] for k in ("mode", "realtime", "pacing", "bridge",
                                      "rows_without_autopilot") if k in link},
    }


# ---------------------------------------------------------------------- verdicts
def ranking(values: dict[str, float]) -> list[str] | None:
    """Controllers from best (smallest) to worst; None if two are tied or one is NaN
    (inf counts as worst: a response that never settled)."""
    vals = [values.get(c, math.nan) for c in CONTROLLERS]
    if any(math.isnan(v) for v in vals) or len(set(vals)) < len(vals):
        return None
    return sorted(CONTROLLERS, key=lambda c: values[c])


def _order_str(order: list[str] | None) -> str:
    return "tie/NaN" if order is None else " < ".join(SHORT[c] for c in order)


def verdicts(results: dict[tuple[int, str], dict[str, Any]]) -> dict[str, Any]:
    """Per table and row: paper and our values, orderings and whether the ordering holds and
    whether the proposed controller is the best. ``results[(table, controller)]`` as
    returned by the worker (missing or failed runs give NaN)."""
    out: dict[str, Any] = {}
    for n, tab in TABLES.items():
        if not any((n, c) in results for c in CONTROLLERS):
            continue
        rows = []
        for (state, metric), paper in tab.rows.items():
            ours = {}
            for c in CONTROLLERS:
                r = results.get((n, c))
                ours[c] = (float(r["metrics"][state][metric])
                           if r is not None and "metrics" in r else math.nan)
            po, oo = ranking(paper), ranking(ours)
            best = oo[0] == "fxtdo-fxtismc" if oo is not None else False
            rows.append({"state": state, "metric": metric, "paper": paper, "ours": ours,
                         "paper_order": po, "our_order": oo,
                         "ordering_holds": po is not None and po == oo,
                         "proposed_best": best})
        out[str(n)] = {"caption": tab.caption, "scenario": tab.scenario, "rows": rows}
    return out


def tables_json(ver: dict[str, Any]) -> dict[str, Any]:
    """table -> state -> metric -> controller -> {paper, ours}."""
    out: dict[str, Any] = {}
    for n, tab in ver.items():
        t: dict[str, Any] = {}
        for row in tab["rows"]:
            t.setdefault(row["state"], {})[row["metric"]] = {
                c: {"paper": row["paper"][c], "ours": _num(row["ours"][c])}
                for c in CONTROLLERS}
        out[n] = t
    return out


def _num(v: float) -> float | str | None:
    if math.isnan(v):
        return None
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return v


def _fmt(v: float, metric: str) -> str:
    if math.isnan(v):
        return "—"
    if math.isinf(v):
        return "not settled"
    if metric == "overshoot_pct":
        return f"{v:.2f}%"
    return f"{v:.4f}"


def tables_markdown(ver: dict[str, Any],
                    transitions: dict[tuple[str, str], Any] | None = None,
                    runs: Sequence[dict[str, Any]] = (), total_wall_s: float | None = None,
                    variant: str | None = None) -> str:
    """The tables.md text (module doc)."""
    lines = ["# The paper's Tables 2-7 reproduced", ""]
    if variant:
        lines += [f"Variant: {variant}.", ""]
    lines += [
             "Each cell: paper / ours. Order: the three controllers from best (smallest) to "
             "worst. **NO** marks a row where the paper's ordering does not hold in our run.",
             "Nothing was tuned against the paper's numbers. RMSE and ISE are taken while the "
             "vehicle is airborne (the missions' time on the ground, disarmed, is left out).",
             ""]
    if total_wall_s is not None and math.isfinite(total_wall_s):
        lines += [f"Total wall time: {total_wall_s:.1f} s.", ""]
    held_all = total_all = 0
    for n, tab in ver.items():
        lines += [f"## Table {n}: {tab['caption']} (`{tab['scenario']}`)", "",
                  "| state | metric | " + " | ".join(CONTROLLER_LABELS[c] + " paper / ours"
                                                  for c in CONTROLLERS)
                  + " | paper order | our order | holds | FxT best |",
                  "|---|---|" + "---|" * len(CONTROLLERS) + "---|---|---|---|"]
        held = best = 0
        for row in tab["rows"]:
            m = row["metric"]
            cells = [f"{_fmt(row['paper'][c], m)} / {_fmt(row['ours'][c], m)}"
                     for c in CONTROLLERS]
            holds = row["ordering_holds"]
            held += holds
            best += row["proposed_best"]
            lines.append(f"| {STATE_LABELS[row['state']]} | {METRIC_LABELS[m]} | "
                         + " | ".join(cells) + f" | {_order_str(row['paper_order'])} | "
                         f"{_order_str(row['our_order'])} | {'yes' if holds else '**NO**'} | "
                         f"{'yes' if row['proposed_best'] else 'no'} |")
        k = len(tab["rows"])
        held_all += held
        total_all += k
        lines += ["", f"Ordering holds in {held} of {k} rows; FxTDO-FxTISMC is the best in "
                      f"{best} of {k}.", ""]
    if total_all:
        best_all = sum(r["proposed_best"] for tab in ver.values() for r in tab["rows"])
        lines += [f"**Overall: the paper's ordering holds in {held_all} of {total_all} rows; "
                  f"FxTDO-FxTISMC is the best in {best_all} of {total_all}.**", ""]
    if transitions:
        lines += ["## Transitions (full mission)", "",
                  f"Paper: forward {PAPER_TRANSITIONS['forward_duration_s']} s, backward "
                  f"{PAPER_TRANSITIONS['backward_duration_s']} s, altitude change "
                  f"< {PAPER_TRANSITIONS['altitude_change_max_m']:g} m.", "",
                  "| run | controller | forward (s) | altitude change (m) | backward (s) | "
                  "altitude change (m) |", "|---|---|---|---|---|---|"]
        for (scen, ctrl), tr in transitions.items():
            cells = []
            for key in ("forward", "backward"):
                segs = tr.get(key) or []
                if segs:
                    s = segs[0]
                    done = "" if s.get("completed", True) else " (not completed)"
                    cells += [f"{s['duration_s']:.3f}{done}", f"{s['altitude_change_m']:.2f}"]
                else:
                    cells += ["none", "—"]
            lines.append(f"| {scen} | {CONTROLLER_LABELS[ctrl]} | " + " | ".join(cells) + " |")
        lines.append("")
    if runs:
        lines += ["## Runs", "", "| run | sim (s) | wall (s) | status | link |",
                  "|---|---|---|---|---|"]
        for r in runs:
            link = r.get("link") or {}
            pacing = link.get("pacing")
            ltxt = link.get("mode", "")
            if pacing and pacing.get("ticks"):
                b = link.get("bridge", {})
                ltxt += (f", real time: {pacing['late_steps']} of {pacing['ticks']} ticks sent "
                         f"> 1 step late (p50 {pacing['late_p50_ms']:.2f} ms, p99 "
                         f"{pacing['late_p99_ms']:.2f} ms, max {pacing['late_max_ms']:.1f} ms),"
                         f" actuator timeouts {b.get('timeouts', 0)}")
            status = r.get("error") or "ok"
            lines.append(f"| {r['name']} | {r.get('sim_time_s', math.nan):.1f} | "
                         f"{r.get('wall_s', math.nan):.1f} | {status} | {ltxt} |")
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------- driver
def reproduce(out: str | Path, only: Iterable[int] | None = None, jobs: int | None = None,
              progress: bool = True, px4: bool = True, scheduler: str | None = None,
              variant: Variant | None = None) -> dict[str, Any]:
    """Fly the chosen tables' runs (module doc) and write the reports into ``out``. Returns
    the reproduce.json content. Raises ``ConfigError`` before anything runs if a scenario
    is bad, ``ValueError`` for a table number outside 2-7, ``jobs < 1`` or a tune file
    without the gains asked for,
    :class:`~hitl_bridge.experiments.engine.SchedulerUnreachable` for a scheduler that does
    not answer and ``OSError`` when results.jsonl cannot be written. ``jobs``: worker
    processes of the LocalCluster (default one per core; ignored with ``scheduler``).
    ``px4``: with Table 6 or 7 chosen, also fly PX4's row
    (:mod:`hitl_bridge.experiments.px4_mission`) when a PX4 SITL build is found, after the
    stand-in's runs; one line says when it is not. ``variant``: the reference definition,
    vehicle model and baselines' gains (:class:`Variant`; default the scenarios' own).
    """
    if jobs is not None and jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    out = Path(out).resolve()  # workers may run elsewhere: absolute paths
    variant = variant or Variant()
    specs = plan(out, only, variant)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def say(text: str) -> None:
        if progress:
            print(text, file=sys.stderr, flush=True)

    results, runs, engine_info, resumed = _fly_all(out, specs, jobs, scheduler, progress, say)
    fly_wall = time.perf_counter() - t0
    ver = verdicts(results)
    transitions = {(TABLES[n].scenario, c): results[(n, c)]["transitions"]
                   for n in (6, 7) for c in CONTROLLERS if (n, c) in results}
    figs = _figures(out, specs)
    px4_row, px4_md = _px4_row(out, specs, results, px4, say)
    total = time.perf_counter() - t0
    runs.sort(key=lambda r: (r["table"], CONTROLLERS.index(r["controller"])))
    (out / "tables.md").write_text(tables_markdown(ver, transitions, runs, total,
                                                   variant=variant.label()) + px4_md)
    (out / "tables.json").write_text(json.dumps(tables_json(ver), indent=2) + "\n")
    report = {
        "variant": {"reference": variant.reference or "step", "model": variant.model or "paper",
                    "baselines": variant.baselines, "tune_file": variant.tune_file,
                    "controller_files": {f"{s.table}/{s.controller}": s.controller_file
                                         for s in specs}},
        "wall_time_s": total,
        "fly_wall_time_s": fly_wall,
        "jobs": engine_info.get("workers", jobs),
        "engine": engine_info,
        "resumed": resumed,
        "tables": ver,
        "transitions": {f"{sc}/{c}": tr for (sc, c), tr in transitions.items()},
        "paper_transitions": PAPER_TRANSITIONS,
        "runs": runs,
        "figures": [str(p) for p in figs],
        "failed": [r["name"] for r in runs if "error" in r],
        "px4": px4_row,
    }
    (out / "reproduce.json").write_text(json.dumps(jsonable(report), indent=2) + "\n")
    say(f"reproduce: {len(runs)} runs in {total:.1f} s wall; tables: {out / 'tables.md'}")
    return report


def run_key(spec: RunSpec) -> RunKey:
    """The key of a run's stored result: its table (the definition of its rows and the code
    of its metrics), resolved scenario, controller and seed
    (:mod:`~hitl_bridge.experiments.results_store`). Like a campaign's, it does not see a
    change of the code that flies the run: after one, use a fresh ``DIR``."""
    import inspect

    from hitl_bridge.experiments.results_store import controller_id, scenario_hash

    sc = spec.load()  # the variant's reference definition, model and controller file
    tab = TABLES[spec.table]
    table = json.dumps([tab.number, tab.scenario, sorted(f"{st}/{m}" for st, m in tab.rows),
                        inspect.getsource(table_metrics), inspect.getsource(metrics)])
    h = hashlib.sha256((scenario_hash(sc, "scenario") + table).encode()).hexdigest()[:16]
    return RunKey(f"table{spec.table}-{h}", spec.controller,
                  controller_id(spec.controller_file or spec.controller), sc.seed)


def _decoded(result: dict[str, Any]) -> dict[str, Any]:
    """A stored result with its metrics' numbers back (JSON has null for NaN, "inf")."""
    out = dict(result)
    out["metrics"] = {st: {m: math.nan if v is None else float(v) for m, v in mm.items()}
                      for st, mm in result["metrics"].items()}
    return out


def _fly_all(out: Path, specs: Sequence[RunSpec], jobs: int | None, scheduler: str | None,
             progress: bool, say: Callable[[str], None]
             ) -> tuple[dict[tuple[int, str], dict[str, Any]], list[dict[str, Any]],
                        dict[str, Any], int]:
    """Fly the runs not stored yet on the engine (module doc), storing each result as it
    arrives; returns (results by (table, controller), the runs' rows, the engine's
    description, how many runs were taken from results.jsonl)."""
    from hitl_bridge.experiments import engine
    from hitl_bridge.experiments.progress import Progress
    from hitl_bridge.experiments.results_store import ResultStore

    store = ResultStore(out)
    keys = {s.name: run_key(s) for s in specs}

    def stored(s: RunSpec) -> bool:
        return keys[s.name].key in store and (Path(s.out_dir) / "log.csv").exists()

    results: dict[tuple[int, str], dict[str, Any]] = {}
    runs: list[dict[str, Any]] = []
    for s in specs:
        if stored(s):
            r = _decoded(store.get(keys[s.name].key))
            results[(s.table, s.controller)] = r
            runs.append({"name": s.name, "table": s.table, "controller": s.controller, **r})
    todo = [s for s in specs if not stored(s)]
    rt = [s for s in todo if s.realtime]
    fast = [s for s in todo if not s.realtime]
    # a task's key names its output directory too: two reproduces on one cluster are apart
    tag = hashlib.sha256(str(out).encode()).hexdigest()[:8]

    def task_keys(group: Sequence[RunSpec]) -> list[str]:
        return [f"reproduce-{tag}-{keys[s.name].key}" for s in group]

    info: dict[str, Any] = {"kind": "dask", "local_cluster": scheduler is None}
    bar: Progress | None = None
    try:
        with contextlib.ExitStack() as stack:
            groups = []
            if fast:
                cl = stack.enter_context(engine.client(scheduler, jobs))
                info.update(engine.describe(cl))
                groups.append(engine.TaskGroup(cl, _run_one, fast, task_keys(fast)))
            if rt:
                rcl = stack.enter_context(engine.client(None, len(rt)))
                info["realtime"] = engine.describe(rcl)
                groups.append(engine.TaskGroup(rcl, _run_one, rt, task_keys(rt)))
            workers = (f"{info['workers']} Dask worker(s) at {info['scheduler']}"
                       if fast else "")
            if rt:
                workers += (" and " if fast else "") + (f"{len(rt)} real-time worker(s) "
                                                        "of their own")
            say(f"reproduce: {len(specs)} runs ({len(rt)} in real time, {len(specs) - len(todo)}"
                f" already done) on {workers or 'no worker'} -> {out}/")
            bar = Progress(len(specs), "reproduce", enabled=progress,
                           initial=len(specs) - len(todo))

            def on_done(s: RunSpec, r: dict[str, Any] | None,
                        exc: BaseException | None) -> None:
                assert bar is not None
                k = int(bar.done) + 1
                if r is None:  # a failed run is reported, the others go on
                    r = {"error": f"{type(exc).__name__}: {exc}"}
                    bar.write(f"[{k}/{len(specs)}] table {s.table} {s.scenario} "
                              f"{s.controller}: FAILED {r['error']}")
                else:
                    store.add(keys[s.name], "scenario", r, replace=True)
                    results[(s.table, s.controller)] = r
                    m = r["metrics"]
                    first = ", ".join(f"{st} {mt} {v:.4g}" for st, mm in m.items()
                                      for mt, v in list(mm.items())[:1])
                    bar.write(f"[{k}/{len(specs)}] table {s.table} {s.scenario} "
                              f"{s.controller}: {r['wall_s']:.1f} s wall ({first})")
                runs.append({"name": s.name, "table": s.table, "controller": s.controller,
                             **r})
                bar.update(1, f"table {s.table} {s.controller}")

            engine.run_task_groups(groups, on_done)
    finally:
        if bar is not None:
            bar.close()
        store.close()
    return results, runs, info, len(specs) - len(todo)


def _px4_row(out: Path, specs: Sequence[RunSpec], results: dict[tuple[int, str], Any],
             wanted: bool, say: Callable[[str], None]) -> tuple[dict[str, Any] | None, str]:
    """PX4's row of Tables 6-7 (issue 9): (its figures or {"skipped": why} / {"error": ...},
    the tables.md section); (None, "") when not asked for or neither table was flown."""
    from hitl_bridge.bridge.px4_launch import Px4LaunchError
    from hitl_bridge.experiments import px4_mission

    if not wanted or not any(s.table in (6, 7) for s in specs):
        return None, ""
    path, why = px4_mission.find_px4()
    if path is None:
        say(f"reproduce: the PX4 row is left out: {why} (--no-px4 skips it)")
        return {"skipped": why}, "\n" + px4_mission.markdown(None, results, why)
    say(f"reproduce: PX4's row: the paper's mission flown by PX4 ({path}) in lockstep")
    try:
        fig = px4_mission.fly(path, out / "runs" / "px4_mission")
    except Exception as exc:  # the stand-in's tables are written whatever PX4 did
        if not isinstance(exc, px4_mission.Px4MissionError | Px4LaunchError | OSError):
            exc = RuntimeError(f"{type(exc).__name__}: {exc}")
        say(f"reproduce: the PX4 row FAILED: {exc}")
        return {"error": str(exc)}, "\n" + px4_mission.markdown(None, results, f"the PX4 "
                                                                f"run failed: {exc}")
    m = fig["metrics"]
    say(f"reproduce: PX4: roll RMSE {m['roll']['rmse_deg']:.3f} deg, {fig['wall_s']:.0f} s "
        "wall")
    return fig, "\n" + px4_mission.markdown(fig, results)


def _figures(out: Path, specs: Sequence[RunSpec]) -> list[Path]:
    from hitl_bridge.experiments import compare_figures as cf

    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    by_table: dict[int, dict[str, Path]] = {}
    for s in specs:
        if (Path(s.out_dir) / "log.csv").exists():
            by_table.setdefault(s.table, {})[s.controller] = Path(s.out_dir)
    paths = []
    for stem, rw, fw in PAPER_STEP_FIGURES:
        if rw in by_table or fw in by_table:
            paths.append(cf.paper_step_figure(by_table.get(rw, {}), by_table.get(fw, {}),
                                              fig_dir / f"{stem}.png",
                                              f"Tables {rw} and {fw}"))
    for stem, n in STEP_FIGURES:
        if n in by_table:
            paths.append(cf.step_figure(by_table[n], fig_dir / f"{stem}.png",
                                        f"Table {n}: {TABLES[n].caption}"))
    for stem, n in (("figure5_full_mission", 6), ("figure7_hitl_mission", 7)):
        if n in by_table:
            paths.append(cf.paper_mission_figure(by_table[n], fig_dir / f"{stem}.png",
                                                 f"Table {n}: {TABLES[n].caption}"))
            paths.append(cf.mission_figure(by_table[n], fig_dir / f"{stem}_overview.png",
                                           f"Table {n}: {TABLES[n].caption}"))
    return paths


def redraw_figures(out: str | Path) -> list[Path]:
    """Draw a reproduce directory's figures again from its run directories."""
    out = Path(out)
    specs = []
    for n, tab in TABLES.items():
        for c in CONTROLLERS:
            d = out / "runs" / f"{n}_{tab.scenario}_{c}"
            if d.is_dir():
                specs.append(RunSpec(n, tab.scenario, c, str(d)))
    return _figures(out, specs)


def run_reproduce_command(args: Any) -> int:
    """``hitl-bridge reproduce``: exit 0 if every run flew, 1 if one failed."""
    from hitl_bridge.core.config import ConfigError
    from hitl_bridge.experiments.engine import SchedulerUnreachable

    tune_file = args.tune or (str(DEFAULT_TUNE_FILE) if DEFAULT_TUNE_FILE.exists() else None)
    variant = Variant(reference=args.reference, model=args.model, baselines=args.baselines,
                      tune_file=tune_file)
    try:
        report = reproduce(args.out, args.only, jobs=args.jobs,
                           px4=not getattr(args, "no_px4", False),
                           scheduler=getattr(args, "scheduler", None), variant=variant)
    except ConfigError:
        raise  # the CLI's, one line
    except (ValueError, SchedulerUnreachable) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full or read-only disk: the stored results are kept
        print(f"error: {args.out}: cannot write the results ({exc.strerror or exc}); the "
              f"runs stored before are kept in {Path(args.out) / 'results.jsonl'} and a "
              "rerun resumes from them", file=sys.stderr)
        return 2
    print(f"tables: {Path(args.out) / 'tables.md'} ({report['wall_time_s']:.1f} s)")
    px4_failed = isinstance(report.get("px4"), dict) and "error" in report["px4"]
    return 1 if report["failed"] or px4_failed else 0
