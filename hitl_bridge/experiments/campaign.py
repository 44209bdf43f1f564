"""Monte-Carlo campaigns: one scenario flown over many seeds with several controllers, and
the statistics a comparison needs (``hitl-bridge campaign``).

The paper compares the three controllers on one run each. A seed changes every random
input of a run (sensor noise and bias walk, Dryden turbulence; the deterministic M_d(t),
gust and coefficient uncertainty stay), so a campaign shows how much of a difference between
controllers is the controller and how much is the particular sample of noise.

For each controller and seed the run is :func:`hitl_bridge.experiments.fly.fly` (the full
MAVLink loopback unless ``codec=False``), its metrics taken from its control-rate log:

* ``rmse_{roll,pitch,yaw}_deg``, ``ise_{roll,pitch,yaw}_deg2_s``: airborne tracking, as in
  summary.json;
* ``overshoot_{axis}_pct`` and ``settling_{axis}_s`` (2 % band) for an attitude-step scenario;
* ``transition_{forward,backward}_s`` and ``transition_{...}_alt_change_m`` (the first of
  each) for a mission;
* ``allocator_saturation_s``.

Statistics per controller and metric: n, mean, standard deviation (n - 1), min, max and the
95 % confidence half-width of the mean (Student's t). Each other controller is compared with
the first on the same seeds (paired: a seed is the same noise for both): the mean
difference, how many seeds the first was better on, and the two-sided Wilcoxon signed-rank
p-value (scipy) when there are at least 6 seeds with a non-zero difference. Lower is better
for every metric here.

The runs are Dask tasks (:mod:`hitl_bridge.experiments.engine`): a LocalCluster of one
worker process per core by default, an existing cluster with ``scheduler``. Each task flies
its run, computes its metrics from the in-memory log and returns them; writing the log is
optional (``keep_logs``: ``log.parquet`` by default, ``log.csv`` with ``log_format="csv"``,
and ``link.tlog``). Results are stored as they arrive in ``results.jsonl``
(:mod:`hitl_bridge.experiments.results_store`), keyed by the resolved scenario's hash, the
controller and the seed: a rerun in the same directory skips what is done, and a killed
campaign loses at most the runs in flight.

``link``: ``loopback`` (the default: the full MAVLink HIL codec in process) or ``direct``
(the stand-in called directly, no codec: the fast path for Monte Carlo); the report says
which.

Outputs in ``out``: ``campaign.json`` (everything), ``runs.csv`` (one row per run),
``campaign.md`` (the tables), ``campaign.png`` (box plots of the RMSE over the seeds),
``results.jsonl`` and ``runs/<controller>/seed-<n>/`` (each run's summary.json and config;
its log and link.tlog only with ``keep_logs``).
"""

from __future__ import annotations

import csv
import errno
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from hitl_bridge.experiments import metrics
from hitl_bridge.experiments.results_store import (
    ResultStore,
    RunKey,
    controller_id,
    scenario_hash,
)
from hitl_bridge.experiments.runfiles import jsonable
from hitl_bridge.experiments.scenario import load_scenario

AXES = ("roll", "pitch", "yaw")
#: fewest non-zero paired differences for a Wilcoxon p-value (below, the test cannot reach
#: 5 % two-sided significance at all)
MIN_WILCOXON_N = 6
#: the links a campaign can fly over
LINKS = ("loopback", "direct")
#: a run failing with one of these stops the campaign (the disk is full or read-only)
DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS})


class CampaignAborted(RuntimeError):
    """The campaign cannot go on (e.g. its directory's disk is full); nothing is reported as
    complete, and the results stored so far are kept for a rerun."""


@dataclass(frozen=True)
class CampaignRun:
    scenario: str
    controller: str
    seed: int
    out_dir: Path
    codec: bool
    keep_logs: bool
    log_format: str = "parquet"


def run_metrics(d: dict[str, np.ndarray], summary: dict[str, Any],
                step: tuple[float, Sequence[float]] | None) -> dict[str, float]:
    """The campaign's metrics (module doc) of one run: ``d`` its log.csv columns, ``summary``
    its summary.json, ``step`` (t_step_s, after_deg) for an attitude-step scenario."""
    out: dict[str, float] = {}
    for ax in AXES:
        out[f"rmse_{ax}_deg"] = float(summary["attitude_rmse_deg"][ax])
        out[f"ise_{ax}_deg2_s"] = float(summary["attitude_ise_deg2_s"][ax])
    out["allocator_saturation_s"] = float(summary["allocator_saturation_time_s"])
    t = d["t_s"]
    if step is not None:
        t_step, _ = step
        for ax in AXES:
            y, r = d[f"{ax}_deg"], d[f"{ax}_ref_deg"]
            ok = np.isfinite(y) & np.isfinite(r)
            before, after = r[ok & (t < t_step)], r[ok & (t >= t_step)]
            if before.size == 0 or after.size == 0 or float(after[-1]) == float(before[-1]):
                continue
            y0, r1 = float(before[-1]), float(after[-1])
            out[f"overshoot_{ax}_pct"] = metrics.overshoot_pct(t[ok], y[ok], y0, r1, t_step)
            out[f"settling_{ax}_s"] = metrics.settling_time_s(t[ok], y[ok], y0, r1, t_step)
    for name, segs in summary.get("transitions", {}).items():
        if segs:
            out[f"transition_{name}_s"] = float(segs[0]["duration_s"])
            out[f"transition_{name}_alt_change_m"] = float(segs[0]["altitude_change_m"])
    return out


def _run_one(spec: CampaignRun) -> dict[str, Any]:
    """Task: fly one run, compute its metrics from the in-memory log; the log and link.tlog
    are written only if kept."""
    import logging

    logging.getLogger("hitl_bridge").setLevel(logging.WARNING)
    from hitl_bridge.core import config
    from hitl_bridge.experiments.fly import fly_run

    config.cache_parsed_files()

    t0 = time.perf_counter()
    c0 = time.process_time()
    sc = load_scenario(spec.scenario, controller=spec.controller, seed=spec.seed)
    summary, runlog = fly_run(sc, spec.out_dir, codec=spec.codec,
                              log_format=spec.log_format if spec.keep_logs else None,
                              tlog=spec.keep_logs)
    step = None
    if sc.reference.type == "attitude_step" and sc.reference.step is not None:
        step = (float(sc.reference.step.t_step_s), list(sc.reference.step.after_deg))
    m = run_metrics(runlog.as_dict(), summary, step)
    return {"controller": spec.controller, "seed": spec.seed, "metrics": m,
            "wall_s": time.perf_counter() - t0,
            # the task's CPU time: on a shared machine the wall time says more of the others
            "cpu_s": time.process_time() - c0,
            "realtime_factor": float(summary["realtime_factor"])}


def _decoded(result: dict[str, Any]) -> dict[str, Any]:
    """A stored result with its numbers back (JSON has null for NaN, "inf" for inf)."""
    def num(v: Any) -> float:
        return math.nan if v is None else float(v)

    out = dict(result)
    out["metrics"] = {k: num(v) for k, v in result["metrics"].items()}
    out["realtime_factor"] = num(result.get("realtime_factor"))
    return out


def statistics(values: Sequence[float]) -> dict[str, float | int]:
    """n, mean, std (n - 1), min, max, ci95 (half-width of the mean's 95 % interval) of the
    finite values (inf, e.g. a settling time that never settled, is counted in ``n_inf``)."""
    v = np.asarray(values, dtype=float)
    finite = v[np.isfinite(v)]
    n = int(finite.size)
    out: dict[str, float | int] = {"n": n, "n_inf": int(np.isinf(v).sum())}
    if n == 0:
        return out
    mean = float(finite.mean())
    # identical values: exactly 0 (the mean's rounding would leave ~1e-17)
    std = float(finite.std(ddof=1)) if n > 1 and np.any(finite != finite[0]) else 0.0
    ci = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else math.nan
    out.update(mean=mean, std=std, min=float(finite.min()), max=float(finite.max()), ci95=ci)
    return out


def paired(base: Sequence[float], other: Sequence[float]) -> dict[str, Any]:
    """``other`` against ``base`` on the same seeds (both lists in seed order): mean of
    other - base over the pairs where both are finite, the number of seeds on which base was
    lower (better), and the Wilcoxon signed-rank p-value (None with fewer than
    :data:`MIN_WILCOXON_N` non-zero differences)."""
    b, o = np.asarray(base, dtype=float), np.asarray(other, dtype=float)
    ok = np.isfinite(b) & np.isfinite(o)
    diff = o[ok] - b[ok]
    out: dict[str, Any] = {"n": int(ok.sum()), "base_better": int((diff > 0).sum()),
                           "other_better": int((diff < 0).sum())}
    if diff.size == 0:
        return out
    out["mean_diff"] = float(diff.mean())
    nz = diff[diff != 0.0]
    out["wilcoxon_p"] = (float(stats.wilcoxon(nz).pvalue) if nz.size >= MIN_WILCOXON_N
                         else None)
    return out


def campaign(scenario: str | Path, out: str | Path, *, controllers: Sequence[str],
             seeds: Sequence[int], jobs: int | None = None, codec: bool = True,
             keep_logs: bool = False, progress: bool = True, figures: bool = True,
             scheduler: str | None = None, log_format: str = "parquet",
             link: str | None = None) -> dict[str, Any]:
    """Fly ``scenario`` for every controller and seed (module doc); returns campaign.json's
    content. ``link`` (``loopback`` or ``direct``) overrides ``codec``; ``jobs``: worker
    processes of the LocalCluster (default one per core; ignored with ``scheduler``).
    Raises ``ConfigError`` before anything runs for a bad scenario or controller,
    ``ValueError`` for no seeds, duplicate seeds or ``jobs < 1``,
    :class:`~hitl_bridge.experiments.engine.SchedulerUnreachable` for a scheduler that does
    not answer, ``OSError`` when the results cannot be written (e.g. a full disk): the
    campaign then stops, and what was stored before is kept for a rerun."""
    from hitl_bridge.experiments import engine
    from hitl_bridge.experiments.progress import Progress

    if jobs is not None and jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    if link is not None:
        if link not in LINKS:
            raise ValueError(f"--link: expected one of {', '.join(LINKS)}, got {link!r}")
        codec = link == "loopback"
    link_name = "loopback" if codec else "direct"
    if log_format not in ("parquet", "csv"):
        raise ValueError(f"--log-format: expected parquet or csv, got {log_format!r}")
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct and at least one, got {list(seeds)}")
    if not controllers or len(set(controllers)) != len(controllers):
        raise ValueError(f"controllers must be distinct, got {list(controllers)}")
    scenario = Path(scenario).resolve() if Path(scenario).exists() else scenario
    sc = load_scenario(scenario)  # checked once, before any process starts
    for c in controllers:
        load_scenario(scenario, controller=c)
    if sc.reference.type == "ground_station" or sc.link.realtime:
        raise ValueError(f"{sc.name}: a campaign needs an as-fast-as-possible scenario "
                         "(not ground_station, not link.realtime)")
    out = Path(out).resolve()  # workers may run elsewhere: absolute paths
    out.mkdir(parents=True, exist_ok=True)
    s_hash = scenario_hash(sc, link_name)
    ids = {c: controller_id(c) for c in controllers}
    specs = [CampaignRun(str(scenario), c, s, out / "runs" / c / f"seed-{s}", codec,
                         keep_logs, log_format)
             for c in controllers for s in seeds]
    keys = {(sp.controller, sp.seed): RunKey(s_hash, sp.controller, ids[sp.controller],
                                             sp.seed) for sp in specs}
    store = ResultStore(out)
    todo = [sp for sp in specs if keys[(sp.controller, sp.seed)].key not in store]
    done_before = len(specs) - len(todo)

    def say(text: str) -> None:
        if progress:
            print(text, file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    failed: list[dict[str, Any]] = []
    computed = 0
    cluster: dict[str, Any] = {}
    bar: Progress | None = None
    try:
        with engine.client(scheduler, jobs) as cl:
            cluster = engine.describe(cl)
            say(f"campaign {sc.name}: {len(controllers)} controller(s) x {len(seeds)} "
                f"seed(s) = {len(specs)} runs ({done_before} already done), link "
                f"{link_name}, {cluster['workers']} Dask worker(s) at "
                f"{cluster['scheduler']} -> {out}/")
            bar = Progress(len(specs), "campaign", enabled=progress, initial=done_before)

            def on_done(sp: CampaignRun, r: dict[str, Any] | None,
                        exc: BaseException | None) -> None:
                nonlocal computed
                assert bar is not None
                if isinstance(exc, OSError) and exc.errno in DISK_ERRNOS:
                    # every other run would fail the same way: stop, keep what is stored
                    raise CampaignAborted(
                        f"{sp.out_dir}: {exc.strerror} while {sp.controller} seed {sp.seed} "
                        f"wrote its run directory; {len(store.results)} run(s) stored in "
                        f"{store.path} are kept, a rerun resumes from them") from None
                if r is None:  # one failed run is reported, the campaign goes on
                    failed.append({"controller": sp.controller, "seed": sp.seed,
                                   "error": f"{type(exc).__name__}: {exc}"})
                    bar.write(f"{sp.controller} seed {sp.seed}: FAILED {exc}")
                    bar.update(1)
                    return
                if store.add(keys[(sp.controller, sp.seed)], link_name, r):
                    computed += 1
                m = r["metrics"]
                bar.update(1, f"{sp.controller} seed {sp.seed} roll RMSE "
                              f"{m['rmse_roll_deg']:.3f} deg")

            engine.run_tasks(cl, _run_one, todo,
                             [f"run-{keys[(sp.controller, sp.seed)].key}" for sp in todo],
                             on_done)
    finally:
        if bar is not None:
            bar.close()
        try:
            store.close()
        except OSError as exc:  # full disk: the lines flushed before are on it
            raise CampaignAborted(f"{store.path}: {exc.strerror}; the results flushed "
                                  "before are kept, a rerun resumes from them") from None
    results = [_decoded(store.get(keys[(sp.controller, sp.seed)].key)) for sp in specs
               if keys[(sp.controller, sp.seed)].key in store]
    results.sort(key=lambda r: (controllers.index(r["controller"]), r["seed"]))
    names = sorted({k for r in results for k in r["metrics"]}, key=_metric_order)
    by: dict[str, dict[int, dict[str, float]]] = {c: {} for c in controllers}
    for r in results:
        by[r["controller"]][r["seed"]] = r["metrics"]

    def series(c: str, name: str) -> list[float]:
        return [by[c].get(s, {}).get(name, math.nan) for s in seeds]

    table = {name: {c: statistics(series(c, name)) for c in controllers} for name in names}
    base = controllers[0]
    comparisons = {c: {name: paired(series(base, name), series(c, name)) for name in names}
                   for c in controllers[1:]}
    report = {
        "scenario": sc.name, "controllers": list(controllers), "seeds": list(seeds),
        "codec": codec, "link": link_name, "jobs": cluster.get("workers", jobs),
        "engine": {"kind": "dask", **cluster,
                   "local_cluster": scheduler is None},
        "scenario_hash": s_hash,
        "wall_time_s": time.perf_counter() - t0,
        "computed": computed, "resumed": done_before,
        "complete": len(results) == len(specs),
        "statistics": table, "paired_vs": base, "comparisons": comparisons,
        "runs": results, "failed": failed,
    }
    (out / "campaign.json").write_text(json.dumps(jsonable(report), indent=2) + "\n")
    with (out / "runs.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["controller", "seed", *names])
        for r in results:
            w.writerow([r["controller"], r["seed"],
                        *(f"{r['metrics'].get(n, math.nan):.9g}" for n in names)])
    (out / "campaign.md").write_text(markdown(report))
    if figures:
        from hitl_bridge.experiments.figures import campaign_figure

        campaign_figure(report, out / "campaign.png")
    say(f"campaign: {len(results)} of {len(specs)} runs ({computed} flown now, "
        f"{done_before} from {out / 'results.jsonl'}, {len(failed)} failed) in "
        f"{report['wall_time_s']:.1f} s wall; {out / 'campaign.md'}")
    return report


def _metric_order(name: str) -> tuple[int, int, str]:
    """Metrics by kind, then roll, pitch, yaw."""
    axis = next((i for i, ax in enumerate(AXES) if f"_{ax}_" in name), 0)
    for i, prefix in enumerate(("rmse_", "ise_", "overshoot_", "settling_", "transition_",
                                "allocator_")):
        if name.startswith(prefix):
            return i, axis, name
    return 99, axis, name


def _fmt(st: dict[str, Any]) -> str:
    if st.get("n", 0) == 0:
        return "inf" if st.get("n_inf") else "-"
    inf = f" (+{st['n_inf']} inf)" if st.get("n_inf") else ""
    ci = st.get("ci95")
    ci_s = f" ±{ci:.3g}" if isinstance(ci, float) and math.isfinite(ci) else ""
    return f"{st['mean']:.4g}{ci_s} (sd {st['std']:.3g}){inf}"


def markdown(report: dict[str, Any]) -> str:
    """campaign.md: the statistics table and the paired comparisons."""
    cs = report["controllers"]
    lines = [f"# Campaign: {report['scenario']}", "",
             f"{len(cs)} controller(s) x {len(report['seeds'])} seed(s) "
             f"({report['seeds'][0]}..{report['seeds'][-1]}), "
             f"{'MAVLink loopback' if report['codec'] else 'direct calls (link: direct)'}, "
             f"{report['wall_time_s']:.0f} s wall. Mean ±95 % CI half-width (sd); lower is "
             "better.", "",
             "| metric | " + " | ".join(cs) + " |", "|---|" + "---|" * len(cs)]
    for name, per in report["statistics"].items():
        lines.append(f"| {name} | " + " | ".join(_fmt(per[c]) for c in cs) + " |")
    if all(st.get("std", 0.0) == 0.0 for per in report["statistics"].values()
           for st in per.values()) and len(report["seeds"]) > 1:
        lines += ["", "Every seed gave the same run: this scenario has no random input that "
                  "reaches the loop (ideal estimator, no turbulence); the spread is zero by "
                  "construction."]
    if report["comparisons"]:
        base = report["paired_vs"]
        lines += ["", f"## Paired against {base} (same seeds)", "",
                  "mean difference (other - base), seeds on which the base was better / "
                  "worse, Wilcoxon signed-rank p (two-sided; - below "
                  f"{MIN_WILCOXON_N} non-zero differences).", "",
                  "| metric | " + " | ".join(report["comparisons"]) + " |",
                  "|---|" + "---|" * len(report["comparisons"])]
        for name in report["statistics"]:
            cells = []
            for comp in report["comparisons"].values():
                pc = comp[name]
                if "mean_diff" not in pc:
                    cells.append("-")
                    continue
                p = pc.get("wilcoxon_p")
                p_s = "-" if p is None else f"{p:.3g}"
                cells.append(f"{pc['mean_diff']:+.3g}, {pc['base_better']}/"
                             f"{pc['other_better']}, p {p_s}")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if report["failed"]:
        lines += ["", "## Failed runs", ""]
        lines += [f"- {f['controller']} seed {f['seed']}: {f['error']}"
                  for f in report["failed"]]
    return "\n".join(lines) + "\n"


def run_campaign_command(args: Any) -> int:
    from hitl_bridge.experiments.engine import SchedulerUnreachable

    seeds = list(args.seed_list) if args.seed_list else list(
        range(args.first_seed, args.first_seed + args.seeds))
    out = Path(args.out or f"runs/campaign-{Path(args.scenario).stem}")
    link = getattr(args, "link", None)
    if args.no_codec:
        if link == "loopback":
            print("error: --no-codec and --link loopback contradict each other",
                  file=sys.stderr)
            return 2
        link = "direct"
    try:
        report = campaign(args.scenario, out, controllers=args.controllers, seeds=seeds,
                          jobs=args.jobs, link=link, keep_logs=args.keep_logs,
                          figures=not args.no_figures,
                          scheduler=getattr(args, "scheduler", None),
                          log_format=getattr(args, "log_format", "parquet"))
    except (SchedulerUnreachable, CampaignAborted) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full or read-only disk: the stored results are kept
        print(f"error: {out}: cannot write the campaign's results ({exc.strerror or exc}); "
              f"the runs stored before are kept in {out / 'results.jsonl'} and a rerun "
              "resumes from them", file=sys.stderr)
        return 2
    except ValueError as exc:  # ConfigError (a ValueError too) is the CLI's, one line
        from hitl_bridge.core.config import ConfigError

        if isinstance(exc, ConfigError):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print((out / "campaign.md").read_text())
    return 1 if report["failed"] else 0
