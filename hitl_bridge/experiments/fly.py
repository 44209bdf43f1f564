"""``hitl-bridge fly``: fly one scenario and write a run directory that explains it.

A run directory holds:

* ``summary.json`` — scenario, controller, seed, sim_time_s, wall_time_s, realtime_factor, link
  counters, per-axis attitude RMSE (deg), transitions, the version; keys are a contract;
* ``log.csv`` — the true state, references, estimates and actuator commands at the control
  rate (columns in :data:`hitl_bridge.experiments.runner.COLUMNS`; pandas and PlotJuggler read
  it);
* ``link.tlog`` — every MAVLink frame between the bridge and the autopilot (pymavlink's
  mavlogdump reads it). In-process loopback runs stamp the frames with the wall-clock time of
  the run's start plus the sim time (``link.tlog_epoch_us`` in the summary), so two runs with
  the same seed differ by a constant, and add the telemetry a ground station connected to the
  stand-in would have received (:mod:`~hitl_bridge.experiments.gcs_tlog`: QGroundControl
  and MAVExplorer replay a vehicle); TCP runs stamp them with the wall clock (Unix time, what
  MAVProxy writes);
* for ``link: {mode: tcp}`` also ``autopilot_log.csv`` (the autopilot process's columns,
  keyed by ``time_us``; merged into log.csv) and ``autopilot.out`` (its console);
* ``config/`` — the resolved configuration (scenario, vehicle, sim, autopilot, controller) as
  loaded, so the run can be explained and repeated.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from hitl_bridge import __version__
from hitl_bridge.core.config import ConfigError
from hitl_bridge.experiments.journal import RunJournal
from hitl_bridge.experiments.runfiles import jsonable
from hitl_bridge.experiments.runner import Run, RunLog, build, record, run_direct
from hitl_bridge.experiments.scenario import Scenario, check_scenario, load_scenario
from hitl_bridge.experiments.summary import summarize, write_config

log = logging.getLogger(__name__)

def fly(scenario: str | Path | Scenario, out_dir: str | Path, *, controller: str | None = None,
        seed: int | None = None, duration_s: float | None = None,
        codec: bool = True, progress: bool = False,
        stop: Callable[[], bool] | None = None, stopped_by: Callable[[], str] | None = None,
        log_format: str | None = "csv", tlog: bool = True,
        ) -> dict[str, Any]:
    """Fly a scenario and write its run directory; returns the summary (:func:`fly_run`
    returns the in-memory log too)."""
    return fly_run(scenario, out_dir, controller=controller, seed=seed, duration_s=duration_s,
                   codec=codec, progress=progress, stop=stop, stopped_by=stopped_by,
                   log_format=log_format, tlog=tlog)[0]


def fly_run(scenario: str | Path | Scenario, out_dir: str | Path, *,
            controller: str | None = None, seed: int | None = None,
            duration_s: float | None = None, codec: bool = True, progress: bool = False,
            stop: Callable[[], bool] | None = None,
            stopped_by: Callable[[], str] | None = None,
            log_format: str | None = "csv", tlog: bool = True,
            ) -> tuple[dict[str, Any], RunLog]:
    """Fly a scenario and write its run directory; returns the summary and the in-memory
    log (metrics are computed from it, not from a file).

    ``log_format``: ``"csv"`` streams log.csv while the run flies (below), ``"parquet"``
    writes log.parquet at the end (:mod:`~hitl_bridge.experiments.runlog_io`), None writes
    no log (summary.json and config/ only). ``tlog``: write link.tlog (loopback and TCP
    links), stamped with the wall-clock time of the run's start plus the sim time
    (``tlog_epoch_us`` in the summary's ``link``).

    ``codec``: the bridge and the stand-in autopilot exchange real MAVLink frames (logged to
    link.tlog): over an in-process pipe (the loopback, ``link.mode: inprocess``) or over real
    TCP to a ``hitl-bridge autopilot`` subprocess (``link.mode: tcp``; paced at 1x wall clock
    with ``link.realtime``; see :mod:`hitl_bridge.experiments.remote`). False calls the
    autopilot directly, whatever the link. Raises :class:`ConfigError` for a bad scenario
    (before anything runs) and ``RuntimeError`` if the TCP autopilot fails.

    In-process runs stream log.csv and a partial summary.json while they fly
    (:mod:`~hitl_bridge.experiments.journal`): a killed run keeps what it flew up to the last
    second. ``stop()`` (checked every few ticks) ends the run early; its summary then has
    ``"complete": false`` and ``"stopped_by": stopped_by()`` (default ``"stop"``); a run that
    flew its duration has ``"complete": true, "stopped_by": "duration"``.
    """
    if log_format is not None and log_format not in ("csv", "parquet"):
        raise ValueError(f"log format: expected csv or parquet, got {log_format!r}")
    if isinstance(scenario, Scenario):
        sc = scenario
        if controller is not None:
            sc = dataclasses.replace(sc, controller=controller)
        if seed is not None:
            sc = dataclasses.replace(sc, seed=seed)
        if duration_s is not None:
            sc = dataclasses.replace(sc, duration_s=duration_s)
        check_scenario(sc, sc.name)
    else:
        sc = load_scenario(scenario, controller=controller, seed=seed, duration_s=duration_s)
    if sc.reference.type == "ground_station":  # interactive, paced in process: until SIGINT
        from hitl_bridge.experiments.ground_station import fly_ground_station

        Path(out_dir).mkdir(parents=True, exist_ok=True)
        gs = fly_ground_station(sc, Path(out_dir),
                                speed_factor=1.0 if sc.link.realtime else None)
        return gs, RunLog.allocate(0)
    if codec and sc.link.realtime and sc.link.mode != "tcp":
        raise ConfigError(sc.name, "link.realtime", "false for an in-process link (real time "
                          "needs link.mode: tcp)", True)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = _build_compiled(sc, in_process=not (codec and sc.link.mode == "tcp"))
    write_config(sc, run, out)
    t0 = time.perf_counter()
    link: dict[str, Any]
    tcp = codec and sc.link.mode == "tcp"
    ticker = _Progress(run, autopilot_here=not tcp) if progress else None
    if tcp:
        from hitl_bridge.experiments.remote import fly_tcp

        try:
            runlog, link = fly_tcp(run, out, out / "config" / "scenario.json",
                                   progress=progress, stop=stop, on_progress=ticker)
        finally:
            if ticker is not None:
                ticker.close(run.plant)
        wall = time.perf_counter() - t0
        if log_format is not None:
            from hitl_bridge.experiments.runlog_io import write_log

            write_log(runlog, out, log_format, _log_metadata(sc))
        summary = summarize(sc, run, runlog, wall, link)
        summary["complete"] = not link.get("stopped_early", False)
        summary["stopped_by"] = ("duration" if summary["complete"] else
                                 stopped_by() if stopped_by is not None else "stop")
        (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2,
                                                     sort_keys=True) + "\n")
        return summary, runlog
    n = int(round(sc.duration_s * run.sim.physics_rate_hz))
    runlog = RunLog.allocate(n)
    link = {"mode": "loopback" if codec else "direct"}
    journal = RunJournal(out, runlog, lambda lg, w: summarize(sc, run, lg, w, link),
                         stop=stop, log_csv=log_format == "csv")
    try:
        if codec:
            link = _fly_loopback(run, out / "link.tlog" if tlog else None, runlog, journal,
                                 ticker)
        else:
            def on_tick(r: Run, t: Any, u: Any) -> None:
                journal.tick()
                if ticker is not None:
                    ticker(r.plant)

            run_direct(run, on_tick=on_tick, log=runlog, stop=journal.stop_requested)
    except BaseException:
        journal.close()  # log.csv holds every row recorded; summary.json the last partial one
        raise
    finally:
        if ticker is not None:
            ticker.close(run.plant)
    summary = summarize(sc, run, runlog, journal.wall_s, link)
    summary["complete"] = runlog.n >= n
    summary["stopped_by"] = ("duration" if summary["complete"] else
                             stopped_by() if stopped_by is not None else "stop")
    if log_format == "parquet":
        from hitl_bridge.experiments.runlog_io import write_log

        tw = time.perf_counter()
        write_log(runlog, out, log_format, _log_metadata(sc))
        journal.write_s += time.perf_counter() - tw
    journal.finish(summary)
    return summary, runlog


def _build_compiled(sc: Scenario, in_process: bool) -> Run:
    """:func:`build`, and on a cold numba cache (the first run of a source tree) the kernels
    compiled on both cores: the plant's in a second process, the autopilot's here
    (:mod:`~hitl_bridge.experiments.precompile`), before the flight's clock starts."""
    from hitl_bridge.experiments import precompile

    helper = precompile.start() if in_process else None
    try:
        run = build(sc)
        if helper is not None:
            from hitl_bridge.standin.autopilot_peer import warm_up

            warm_up(run.autopilot)
    except BaseException:
        precompile.stop(helper)
        raise
    precompile.finish(helper)  # (ends it, too, if the wait is interrupted)
    return run


def _log_metadata(sc: Scenario) -> dict[str, str]:
    """What a Parquet log says about its run (schema metadata)."""
    return {"scenario": sc.name, "controller": sc.controller, "seed": str(sc.seed),
            "hitl_bridge_version": __version__}


class _Progress:
    """The sim time flown as a progress bar with ETA (:mod:`~hitl_bridge.experiments.progress`):
    a tqdm bar on a terminal, a plain line every ``every_s`` of wall time otherwise; the note
    says the flight state (VTOL state, mission phase, altitude, airspeed, battery)."""

    def __init__(self, run: Run, every_s: float = 3.0, autopilot_here: bool = True) -> None:
        from hitl_bridge.experiments.progress import Progress

        self.run = run
        self.autopilot_here = autopilot_here
        self.dt_s = run.plant.dt_s
        self.tick = 0
        self.bar = Progress(run.scenario.duration_s, run.scenario.name, every_s=every_s,
                            unit="s", plain_unit=" s sim", precision=1)

    def __call__(self, plant: Any) -> None:
        # every 250 ticks (1 s at 250 Hz): the bar costs nothing per tick
        if plant.tick < self.tick:  # a new epoch: the sim clock from 0 again
            self.tick = plant.tick
        if plant.tick - self.tick < 250:
            return
        self.bar.update((plant.tick - self.tick) * self.dt_s, lambda: self.note(plant))
        self.tick = plant.tick

    def note(self, plant: Any) -> str:
        truth = plant.truth()
        state = ""
        if self.autopilot_here:  # over TCP the autopilot's state is in the other process
            mission = getattr(self.run.commander, "mission", None)
            phase = f" {mission.phase.value}" if mission is not None else ""
            state = f"{self.run.autopilot.vtol_state.name}{phase}, "
        return (f"{state}alt {-truth.pos_ned_m[2]:.1f} m, airspeed {truth.airspeed_m_s:.1f} "
                f"m/s, battery {100 * plant.battery.remaining:.1f} %")

    def close(self, plant: Any) -> None:
        """The last advance and the bar's end (a stopped run ends short of its total)."""
        def note() -> str:
            return self.note(plant)

        self.bar.update((plant.tick - self.tick) * self.dt_s, note)
        self.tick = plant.tick
        self.bar.close(note)


def _fly_loopback(run: Run, tlog: Path | None, runlog: RunLog, journal: RunJournal,
                  ticker: _Progress | None = None) -> dict[str, Any]:
    """The loopback through the HIL codec (:func:`hitl_bridge.experiments.loopback.run_loopback`),
    recording into ``runlog``; returns the link summary."""
    from hitl_bridge.experiments.loopback import run_loopback

    sc = run.scenario
    n = runlog.data.shape[0]
    plant, ap = run.plant, run.autopilot

    def reset(p: Any) -> None:
        p.reset(**run.plant_reset)

    # on_tick comes after each plant step; the log row of a tick holds the truth the autopilot
    # was sent (before the step) and the command it answered with
    pending: dict[str, Any] = {}

    from hitl_bridge.experiments.gcs_tlog import GcsTelemetryTap
    from hitl_bridge.mavlink.mav import TlogWriter

    # stamps: the wall clock at the run's start plus the sim clock, so that a ground station
    # replays the run on a real date at its own pace, and two runs with the same seed differ
    # only by a constant (their epochs)
    epoch_us = time.time_ns() // 1000

    def clock_us() -> int:
        return epoch_us + plant.time_us

    writer = TlogWriter(tlog, clock_us=clock_us) if tlog is not None else None
    # the telemetry a ground station would have seen, in the same tlog (gcs_tlog's doc)
    tap = GcsTelemetryTap(run, writer, clock_us) if writer is not None else None

    def on_tick(p: Any, a: Any) -> None:
        if runlog.n < n:
            record(runlog, run, pending["truth"], a.last_inputs)
            journal.tick()
        pending["truth"] = p.truth()
        if ticker is not None:
            ticker(p)
        if tap is not None:
            tap(p)

    try:
        result = run_loopback(plant, ap, sc.duration_s, codec=True, tlog_path=writer,
                              on_tick=on_tick, reset=_first(reset, pending),
                              autopilot_reset=run.autopilot_reset,
                              stop=journal.stop_requested)
    finally:
        if tap is not None:
            tap.close()
    summary = dict(result.summary)
    summary["mode"] = "loopback"
    if writer is not None and tap is not None:
        summary["tlog_epoch_us"] = epoch_us
        summary["tlog_gcs_frames"] = tap.frames
    return summary


def _first(reset: Any, pending: dict[str, Any]) -> Any:
    """The epoch reset, which also notes the initial truth for the first log row."""

    def wrapped(p: Any) -> None:
        reset(p)
        pending["truth"] = p.truth()

    return wrapped


def run_fly_command(args: Any) -> int:
    """``hitl-bridge fly``: progress on stderr, a one-line result and the paths on stdout."""
    import sys

    sc = load_scenario(args.scenario, controller=args.controller, seed=args.seed,
                       duration_s=args.duration)
    out = Path(args.out) if args.out else Path("runs") / sc.name
    from hitl_bridge.core.cli_args import output_dir

    output_dir(out, "--out" if args.out else "the run directory")  # before flying, not after
    print(f"flying {sc.name} ({sc.description}) with {sc.controller}, seed {sc.seed}, "
          f"{sc.duration_s:g} s -> {out}/", file=sys.stderr, flush=True)
    if sc.reference.type == "ground_station":  # ends on SIGINT/SIGTERM by design
        summary = fly(sc, out, codec=not args.no_codec, progress=True)
    else:
        with _signals_stop() as (stop, stopped_by):
            summary = fly(sc, out, codec=not args.no_codec, progress=True, stop=stop,
                          stopped_by=stopped_by,
                          log_format=getattr(args, "log_format", "csv"))
        if not summary.get("complete", True):
            print(f"{sc.name}: stopped by {summary['stopped_by']} at sim "
                  f"{summary['sim_time_s']:.1f} s of {sc.duration_s:g} s; the log and the "
                  f"summary of what it flew are in {out}/", file=sys.stderr)
            return 130 if summary["stopped_by"] == "SIGINT" else 143
    if not args.no_figures:
        from hitl_bridge.experiments.figures import run_figures

        for path in run_figures(out):
            print(f"figure: {path}", file=sys.stderr)
    rmse = summary["attitude_rmse_deg"]
    line = (f"{sc.name}: {summary['sim_time_s']:.1f} s sim in {summary['wall_time_s']:.1f} s "
            f"({summary['realtime_factor']:.1f}x real time); attitude RMSE roll "
            f"{rmse['roll']:.3f} pitch {rmse['pitch']:.3f} yaw {rmse['yaw']:.3f} deg")
    tr = summary["transitions"]
    if tr["forward"]:
        f = tr["forward"][0]
        line += (f"; forward transition {f['duration_s']:.3f} s "
                 f"(altitude change {f['altitude_change_m']:.2f} m)")
    if tr["backward"]:
        b = tr["backward"][0]
        line += (f"; backward transition {b['duration_s']:.3f} s "
                 f"(altitude change {b['altitude_change_m']:.2f} m)")
    print(line)
    print(f"report: {out / 'summary.json'}")
    return 0


@contextlib.contextmanager
def _signals_stop() -> Iterator[tuple[Callable[[], bool], Callable[[], str]]]:
    """``(stop, stopped_by)`` for :func:`fly`: SIGINT and SIGTERM end the run at the next tick
    instead of killing the process (a second signal of either kills it as usual)."""
    import signal

    got: list[str] = []

    def handler(signum: int, frame: Any) -> None:
        got.append(signal.Signals(signum).name)
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, old[s])

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield (lambda: bool(got)), (lambda: got[0] if got else "stop")
    finally:
        for s, h in old.items():
            signal.signal(s, h)
