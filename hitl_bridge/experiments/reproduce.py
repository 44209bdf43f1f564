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

They are the floor of the command's time (300 s of sim at 1x), so they start first, and
everything else is done while they wait (:func:`reproduce_sets`): the other runs of every set
(``hitl-bridge reproduce`` flies its second set on the same engine, at the same time), PX4's
row (a thread of this process: ``hitl-bridge sitl --px4`` and PX4 are its children) and the
comparison figures of every table without a real-time run (tasks of the engine, one per
figure). All of that runs at niceness :data:`BACKGROUND_NICE` while real-time runs fly (the
threads of this process and the workers of its own LocalCluster; never a worker of an
existing cluster): a real-time run that waits for a core sends its tick late. What is left
after the real-time runs is their own figures and the reports.

Each run's result is stored as it arrives in ``DIR/results.jsonl``
(:mod:`hitl_bridge.experiments.results_store`), keyed by its table, resolved scenario,
controller and seed: a rerun in the same ``DIR`` flies only what is missing (a stored run
whose ``log.csv`` is gone is flown again: the figures need it) and writes the same tables.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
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


def _run_one(spec: RunSpec, background: bool = False) -> dict[str, Any]:
    """Worker: fly one run, draw its own figures, compute its table's metrics; with
    ``background``, at niceness :data:`BACKGROUND_NICE` (real-time runs fly beside it)."""
    import logging

    logging.basicConfig(level=logging.WARNING)
    if background:
        _renice()
    from hitl_bridge.core import config

    config.cache_parsed_files()  # a worker flies several runs of the same files
    from hitl_bridge.experiments.figures import run_figures
    from hitl_bridge.experiments.fly import fly
    from hitl_bridge.experiments.runfiles import read_csv

    t0 = time.perf_counter()
    summary = fly(spec.load(), spec.out_dir)
    fly_s = time.perf_counter() - t0
    d = read_csv(Path(spec.out_dir) / "log.csv")
    run_figures(spec.out_dir, d)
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


def autopilot_behind(run: dict[str, Any]) -> str | None:
    """For a two-process run whose merged log has ticks with no autopilot row (its log ends
    where the autopilot stood when the bridge stopped it: on a machine too busy for real time
    it falls behind the clock), one line saying so; None for a whole log. The run's metrics
    then cover only the ticks it answered, which makes its row not comparable."""
    link = run.get("link") or {}
    missing = int(link.get("rows_without_autopilot") or 0)
    if missing <= 0:
        return None
    ticks = int((link.get("bridge") or {}).get("steps") or 0)
    of = f" of {ticks}" if ticks else ""
    return (f"the autopilot answered no row for {missing}{of} ticks (it fell behind real "
            "time): its metrics cover only the rest, not comparable")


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
            behind = autopilot_behind(r)
            if behind and not r.get("error"):
                status = f"**{behind}**"
            lines.append(f"| {r['name']} | {r.get('sim_time_s', math.nan):.1f} | "
                         f"{r.get('wall_s', math.nan):.1f} | {status} | {ltxt} |")
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------- driver
#: the niceness of the CPU-bound work (the other runs, PX4's row, the figures) while the
#: real-time runs fly: they share the cores, and a real-time run that waits for a core is
#: late (module doc)
BACKGROUND_NICE = 10


@dataclass(frozen=True)
class SetRequest:
    """One set of tables to reproduce into ``out``: the main set, or a second set
    (:mod:`hitl_bridge.experiments.reproduce_variants`). ``px4``: fly PX4's row with it
    (when Table 6 or 7 is chosen and a PX4 SITL build is found); ``label``: what its
    progress lines say after ``reproduce`` ("" for the main set)."""

    out: Path
    only: tuple[int, ...] | None = None
    variant: Variant = dataclasses.field(default_factory=Variant)
    px4: bool = False
    label: str = ""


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
    (:mod:`hitl_bridge.experiments.px4_mission`) when a PX4 SITL build is found, while the
    stand-in's runs fly; one line says when it is not. ``variant``: the reference
    definition, vehicle model and baselines' gains (:class:`Variant`; default the scenarios'
    own).
    """
    req = SetRequest(Path(out), tuple(only) if only else None, variant or Variant(), px4)
    return reproduce_sets([req], jobs=jobs, progress=progress, scheduler=scheduler)[0]


@dataclass
class _SetState:
    """A set's runs while they fly: what is stored, what came back, its progress."""

    req: SetRequest
    specs: list[RunSpec]
    keys: dict[str, RunKey]
    store: Any
    results: dict[tuple[int, str], dict[str, Any]] = dataclasses.field(default_factory=dict)
    runs: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    todo: list[RunSpec] = dataclasses.field(default_factory=list)
    bar: Any = None
    left: int = 0  #: runs still flying
    fast_left: int = 0  #: of which not in real time
    fly_wall_s: float = math.nan
    #: the figures drawn, by (late, place in the report's order)
    figures: dict[tuple[int, int], Path] = dataclasses.field(default_factory=dict)

    @property
    def out(self) -> Path:
        return self.req.out

    @property
    def resumed(self) -> int:
        return len(self.specs) - len(self.todo)


def reproduce_sets(requests: Sequence[SetRequest], jobs: int | None = None,
                   progress: bool = True, scheduler: str | None = None
                   ) -> list[dict[str, Any]]:
    """Fly several sets' runs on one engine, all at once, and write each set's reports into
    its ``out``; returns their reproduce.json contents (:func:`reproduce` for the errors).

    The order follows the critical path: the real-time runs (they wait on the wall clock,
    300 s each) start first, on a LocalCluster of their own; every other run of every set
    (the longest first), PX4's row and the figures of the tables without a real-time run are
    done while they wait, at niceness :data:`BACKGROUND_NICE` (the threads of this process
    and the workers of its own LocalCluster; a worker of an existing cluster is left as it
    is). What is left after the real-time runs is their tables' figures and the reports."""
    from concurrent.futures import ThreadPoolExecutor

    from hitl_bridge.experiments import engine
    from hitl_bridge.experiments.progress import Progress
    from hitl_bridge.experiments.results_store import ResultStore

    if jobs is not None and jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    from hitl_bridge.core import config

    # the 30 runs of two sets load 7 scenarios' files some 600 times before the first run
    # starts: parsed once, the plan took 5.9 s of CPU instead of 22 (loaded machine)
    config.cache_parsed_files()
    reqs = [dataclasses.replace(r, out=Path(r.out).resolve()) for r in requests]
    plans = [plan(r.out, r.only, r.variant) for r in reqs]  # every set checked first
    t0 = time.perf_counter()

    def say(text: str) -> None:
        if progress:
            print(text, file=sys.stderr, flush=True)

    sets: list[_SetState] = []
    threads = ThreadPoolExecutor(max_workers=1, thread_name_prefix="reproduce-px4")
    try:
        for r, specs in zip(reqs, plans, strict=True):
            r.out.mkdir(parents=True, exist_ok=True)
            sets.append(_open_set(r, specs, ResultStore(r.out)))
        rt = [(st, s) for st in sets for s in st.todo if s.realtime]
        fast = [(st, s) for st in sets for s in st.todo if not s.realtime]
        fast.sort(key=lambda p: p[1].table not in (6, 7))  # the 300-s missions first
        background = bool(rt)
        info: dict[str, Any] = {"kind": "dask", "local_cluster": scheduler is None}
        cl: Any = None
        pool = engine.TaskPool()

        def figures(st: _SetState, late: bool) -> None:
            # the figures of the tables whose runs are all in (late: those of the tables
            # with a real-time run), as tasks while other runs fly; here without a cluster
            lt = _late_tables(st.specs)
            jobs = figure_jobs(st.out, [s for s in st.specs if (s.table in lt) == late])
            for i, job in enumerate(jobs):
                k = (int(late), i)
                if cl is None:
                    st.figures[k] = job.draw()
                    continue

                def done(_: Any, path: Any, exc: BaseException | None,
                         k: tuple[int, int] = k, job: FigureJob = job) -> None:
                    if exc is None:
                        st.figures[k] = path
                    else:  # the tables are written without it
                        say(f"reproduce: figure {job.path.name} FAILED: "
                            f"{type(exc).__name__}: {exc}")

                pool.submit(cl, _draw, job, f"{_set_tag(st)}-figure-{job.path.stem}", done,
                            background and scheduler is None)

        with contextlib.ExitStack() as stack:
            try:
                for st in sets:
                    st.bar = Progress(len(st.specs), f"reproduce{st.req.label}",
                                      enabled=progress, initial=st.resumed)
                    st.left = len(st.todo)
                    st.fast_left = sum(not s.realtime for s in st.todo)
                if rt:  # first: they are the floor of the whole command's time
                    rcl = stack.enter_context(engine.client(None, len(rt)))
                    info["realtime"] = engine.describe(rcl)
                    for st, s in rt:
                        pool.submit(rcl, _run_one, s, _task_key(st, s), _on_run(st, t0, figures))
                px4_job = _px4_start(reqs, plans, say, threads, background)
                if fast:
                    cl = stack.enter_context(engine.client(scheduler, jobs))
                    info.update(engine.describe(cl))
                    # renice only the workers of this command's own cluster
                    for st, s in fast:
                        pool.submit(cl, _run_one, s, _task_key(st, s), _on_run(st, t0, figures),
                                    background and scheduler is None)
                for st in sets:
                    w = (f"{info['workers']} Dask worker(s) at {info['scheduler']}"
                         if st.fast_left else "")
                    n_rt = st.left - st.fast_left
                    if n_rt:
                        w += (" and " if w else "") + f"{n_rt} real-time worker(s) of their own"
                    st.bar.write(f"reproduce{st.req.label}: {len(st.specs)} runs "
                                 f"({sum(s.realtime for s in st.specs)} in real time, "
                                 f"{st.resumed} already done) on {w or 'no worker'} -> {st.out}/")
                    if st.fast_left == 0:
                        figures(st, late=False)
                    if st.left == 0:
                        figures(st, late=True)
                pool.run()
            finally:
                pool.cancel()  # before the clients close: nothing left queued
        for st in sets:
            st.bar.close()
            st.bar = None
        reports = []
        for k, st in enumerate(sets):
            px4 = (_px4_finish(px4_job[1], st.results, say)
                   if px4_job is not None and px4_job[0] == k else (None, ""))
            figs = [st.figures[i] for i in sorted(st.figures)]
            reports.append(_write_reports(st, info, jobs, figs, t0, px4, say))
        return reports
    finally:
        threads.shutdown(wait=True, cancel_futures=True)
        for st in sets:
            if st.bar is not None:
                st.bar.close()
            st.store.close()


def _open_set(req: SetRequest, specs: list[RunSpec], store: Any) -> _SetState:
    """A set's state: the runs results.jsonl holds already (with their log.csv: the figures
    need it) are taken from it, the others are to fly."""
    keys = {s.name: run_key(s) for s in specs}
    st = _SetState(req, specs, keys, store)
    for s in specs:
        if keys[s.name].key in store and (Path(s.out_dir) / "log.csv").exists():
            r = _decoded(store.get(keys[s.name].key))
            st.results[(s.table, s.controller)] = r
            st.runs.append({"name": s.name, "table": s.table, "controller": s.controller, **r})
        else:
            st.todo.append(s)
    return st


def _late_tables(specs: Sequence[RunSpec]) -> set[int]:
    """The tables whose figures wait for the real-time runs: those with one, and the other
    table of a figure drawn from both (:data:`PAPER_STEP_FIGURES`)."""
    late = {s.table for s in specs if s.realtime}
    for _, rw, fw in PAPER_STEP_FIGURES:
        if rw in late or fw in late:
            late |= {rw, fw}
    return late


def _set_tag(st: _SetState) -> str:
    # a task's key names its output directory too: two reproduces on one cluster are apart
    return f"reproduce-{hashlib.sha256(str(st.out).encode()).hexdigest()[:8]}"


def _task_key(st: _SetState, s: RunSpec) -> str:
    return f"{_set_tag(st)}-{st.keys[s.name].key}"


def _on_run(st: _SetState, t0: float, figures: Callable[[_SetState, bool], None]
            ) -> Callable[[RunSpec, dict[str, Any] | None, BaseException | None], None]:
    """What happens as one of the set's runs comes back: stored, reported, counted; the last
    of its runs not in real time starts the figures of its other tables
    (``figures(st, late=False)``), the last of all the rest (``late=True``)."""
    n = len(st.specs)
    label = f" {st.req.label.strip(' ()')}:" if st.req.label else ""

    def on_done(s: RunSpec, r: dict[str, Any] | None, exc: BaseException | None) -> None:
        head = f"[{int(st.bar.done) + 1}/{n}]{label} table {s.table} {s.scenario} {s.controller}"
        if r is None:  # a failed run is reported, the others go on
            r = {"error": f"{type(exc).__name__}: {exc}"}
            st.bar.write(f"{head}: FAILED {r['error']}")
        else:
            st.store.add(st.keys[s.name], "scenario", r, replace=True)
            st.results[(s.table, s.controller)] = r
            m = r["metrics"]
            first = ", ".join(f"{stt} {mt} {v:.4g}" for stt, mm in m.items()
                              for mt, v in list(mm.items())[:1])
            st.bar.write(f"{head}: {r['wall_s']:.1f} s wall ({first})")
        st.runs.append({"name": s.name, "table": s.table, "controller": s.controller, **r})
        st.bar.update(1, f"table {s.table} {s.controller}")
        st.left -= 1
        if not s.realtime:
            st.fast_left -= 1
            if st.fast_left == 0:
                figures(st, False)
        if st.left == 0:
            st.fly_wall_s = time.perf_counter() - t0
            figures(st, True)

    return on_done


def _write_reports(st: _SetState, info: dict[str, Any], jobs: int | None, figs: list[Path],
                   t0: float, px4: tuple[dict[str, Any] | None, str],
                   say: Callable[[str], None]) -> dict[str, Any]:
    """A set's tables.md, tables.json and reproduce.json; returns the last's content."""
    out, specs, results, runs, variant = st.out, st.specs, st.results, st.runs, st.req.variant
    ver = verdicts(results)
    transitions = {(TABLES[n].scenario, c): results[(n, c)]["transitions"]
                   for n in (6, 7) for c in CONTROLLERS if (n, c) in results}
    px4_row, px4_md = px4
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
        "fly_wall_time_s": st.fly_wall_s if math.isfinite(st.fly_wall_s) else 0.0,
        "jobs": info.get("workers", jobs),
        "engine": info,
        "resumed": st.resumed,
        "tables": ver,
        "transitions": {f"{sc}/{c}": tr for (sc, c), tr in transitions.items()},
        "paper_transitions": PAPER_TRANSITIONS,
        "runs": runs,
        "figures": [str(p) for p in figs],
        "failed": [r["name"] for r in runs if "error" in r],
        "px4": px4_row,
    }
    (out / "reproduce.json").write_text(json.dumps(jsonable(report), indent=2) + "\n")
    say(f"reproduce{st.req.label}: {len(runs)} runs in {total:.1f} s wall; tables: "
        f"{out / 'tables.md'}")
    return report


def _background_call(background: bool, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, at niceness :data:`BACKGROUND_NICE` with ``background``."""
    if background:
        _renice()
    return fn(*args)


def _renice() -> None:
    """Lower the calling thread's CPU priority to :data:`BACKGROUND_NICE` (on Linux the
    niceness is the thread's, and the processes it starts inherit it; elsewhere the
    process's). Never raised back: the threads and workers that call this do background
    work only."""
    try:
        if os.getpriority(os.PRIO_PROCESS, 0) < BACKGROUND_NICE:
            os.setpriority(os.PRIO_PROCESS, 0, BACKGROUND_NICE)
    except (AttributeError, OSError):  # not on POSIX, or not allowed: as it was
        pass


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


def _px4_row(out: Path, specs: Sequence[RunSpec], results: dict[tuple[int, str], Any],
             wanted: bool, say: Callable[[str], None]) -> tuple[dict[str, Any] | None, str]:
    """PX4's row of Tables 6-7 (issue 9), flown here and now: (its figures or
    {"skipped": why} / {"error": ...}, the tables.md section); (None, "") when not asked for
    or neither table was flown."""
    from concurrent.futures import Future

    from hitl_bridge.experiments import px4_mission

    if not wanted or not any(s.table in (6, 7) for s in specs):
        return None, ""
    path, why = px4_mission.find_px4()
    if path is None:
        return _px4_finish(_px4_skipped(why, say), results, say)
    say(f"reproduce: PX4's row: the paper's mission flown by PX4 ({path}) in lockstep")
    fut: Future[dict[str, Any]] = Future()
    try:
        fut.set_result(px4_mission.fly(path, out / "runs" / "px4_mission"))
    except Exception as exc:  # the stand-in's tables are written whatever PX4 did
        fut.set_exception(exc)
    return _px4_finish(fut, results, say)


def _px4_skipped(why: str, say: Callable[[str], None]) -> str:
    say(f"reproduce: the PX4 row is left out: {why} (--no-px4 skips it)")
    return why


def _px4_start(reqs: Sequence[SetRequest], plans: Sequence[Sequence[RunSpec]],
               say: Callable[[str], None], threads: Any, background: bool
               ) -> tuple[int, Any] | None:
    """PX4's row of the first set that asks for it and has Table 6 or 7, started in one of
    ``threads``: (the set's index, the future of :func:`px4_mission.fly
    <hitl_bridge.experiments.px4_mission.fly>` or why it is left out); None if no set asks."""
    from hitl_bridge.experiments import px4_mission

    k = next((i for i, (r, specs) in enumerate(zip(reqs, plans, strict=True))
              if r.px4 and any(s.table in (6, 7) for s in specs)), None)
    if k is None:
        return None
    path, why = px4_mission.find_px4()
    if path is None:
        return k, _px4_skipped(why, say)
    say(f"reproduce: PX4's row: the paper's mission flown by PX4 ({path}) in lockstep, while "
        "the stand-in's runs fly")
    return k, threads.submit(_background_call, background, px4_mission.fly, path,
                             reqs[k].out / "runs" / "px4_mission")


def _px4_finish(job: Any, results: dict[tuple[int, str], Any], say: Callable[[str], None]
                ) -> tuple[dict[str, Any], str]:
    """PX4's row from its future (or the reason it was left out, a str): (its figures or
    {"skipped": why} / {"error": ...}, the tables.md section)."""
    from hitl_bridge.bridge.px4_launch import Px4LaunchError
    from hitl_bridge.experiments import px4_mission

    if isinstance(job, str):
        return {"skipped": job}, "\n" + px4_mission.markdown(None, results, job)
    try:
        fig: dict[str, Any] = job.result()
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


@dataclass(frozen=True)
class FigureJob:
    """One comparison figure of a reproduce directory: ``compare_figures.<fn>(*args,
    path, title)`` (picklable: a task of the engine)."""

    fn: str
    args: tuple[dict[str, Path], ...]
    path: Path
    title: str

    def draw(self) -> Path:
        from hitl_bridge.experiments import compare_figures as cf

        result: Path = getattr(cf, self.fn)(*self.args, self.path, self.title)
        return result


def _draw(job: FigureJob, background: bool = False) -> Path:
    """Worker: draw one figure (at niceness :data:`BACKGROUND_NICE` with ``background``)."""
    if background:
        _renice()
    return job.draw()


def figure_jobs(out: Path, specs: Sequence[RunSpec]) -> list[FigureJob]:
    """The comparison figures of ``specs``' tables whose runs have a log.csv, in the order of
    the report."""
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    by_table: dict[int, dict[str, Path]] = {}
    for s in specs:
        if (Path(s.out_dir) / "log.csv").exists():
            by_table.setdefault(s.table, {})[s.controller] = Path(s.out_dir)
    jobs = []
    for stem, rw, fw in PAPER_STEP_FIGURES:
        if rw in by_table or fw in by_table:
            jobs.append(FigureJob("paper_step_figure", (by_table.get(rw, {}),
                                                        by_table.get(fw, {})),
                                  fig_dir / f"{stem}.png", f"Tables {rw} and {fw}"))
    for stem, n in STEP_FIGURES:
        if n in by_table:
            jobs.append(FigureJob("step_figure", (by_table[n],), fig_dir / f"{stem}.png",
                                  f"Table {n}: {TABLES[n].caption}"))
    for stem, n in (("figure5_full_mission", 6), ("figure7_hitl_mission", 7)):
        if n in by_table:
            jobs.append(FigureJob("paper_mission_figure", (by_table[n],),
                                  fig_dir / f"{stem}.png", f"Table {n}: {TABLES[n].caption}"))
            jobs.append(FigureJob("mission_figure", (by_table[n],),
                                  fig_dir / f"{stem}_overview.png",
                                  f"Table {n}: {TABLES[n].caption}"))
    return jobs


def _figures(out: Path, specs: Sequence[RunSpec]) -> list[Path]:
    """Draw the comparison figures of ``specs``' tables here, one after the other."""
    return [job.draw() for job in figure_jobs(out, specs)]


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


def main_request(args: Any) -> SetRequest:
    """The main set of ``hitl-bridge reproduce``'s arguments (the tune file: ``--tune``, else
    docs/tune.json when it exists)."""
    tune_file = args.tune or (str(DEFAULT_TUNE_FILE) if DEFAULT_TUNE_FILE.exists() else None)
    variant = Variant(reference=args.reference, model=args.model, baselines=args.baselines,
                      tune_file=tune_file)
    return SetRequest(Path(args.out), tuple(args.only) if args.only else None, variant,
                      px4=not getattr(args, "no_px4", False))


def run_sets_command(args: Any, requests: Sequence[SetRequest]
                     ) -> tuple[int, list[dict[str, Any]]]:
    """``hitl-bridge reproduce`` of ``requests`` (the first the main set) with the
    arguments' engine: (exit code, the sets' reports). Exit 0 if every run of the main set
    flew, 1 if one failed, 2 (no reports) for bad input or results that cannot be written,
    each said in one ``error:`` line."""
    from hitl_bridge.core.config import ConfigError
    from hitl_bridge.experiments.engine import SchedulerUnreachable

    try:
        reports = reproduce_sets(requests, jobs=args.jobs,
                                 scheduler=getattr(args, "scheduler", None))
    except ConfigError:
        raise  # the CLI's, one line
    except (ValueError, SchedulerUnreachable) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2, []
    except OSError as exc:  # a full or read-only disk: the stored results are kept
        print(f"error: {args.out}: cannot write the results ({exc.strerror or exc}); the "
              f"runs stored before are kept in {Path(args.out) / 'results.jsonl'} and a "
              "rerun resumes from them", file=sys.stderr)
        return 2, []
    report = reports[0]
    print(f"tables: {Path(args.out) / 'tables.md'} ({report['wall_time_s']:.1f} s)")
    for rep in reports:
        for r in rep.get("runs", ()):
            behind = autopilot_behind(r)
            if behind:
                print(f"warning: {r['name']}: {behind}", file=sys.stderr)
    px4_failed = isinstance(report.get("px4"), dict) and "error" in report["px4"]
    return (1 if report["failed"] or px4_failed else 0), reports


def run_reproduce_command(args: Any) -> int:
    """``hitl-bridge reproduce`` of the main set alone: exit 0 if every run flew, 1 if one
    failed, 2 for bad input."""
    return run_sets_command(args, [main_request(args)])[0]
