"""The ``hitl-bridge`` command line.

User mistakes (a bad config, a bad argument) end with one line on stderr and exit code 2;
tracebacks are for bugs only.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from hitl_bridge import __version__
from hitl_bridge.core import paths
from hitl_bridge.core.cli_args import OneLineParser, UsageError, integer, output_dir, positive, seed
from hitl_bridge.core.config import ConfigError


def _cmd_check_config(args: argparse.Namespace) -> int:
    """Each file, and every file it references (a scenario's vehicle, sim, autopilot,
    controller; an autopilot's output map): one ``error:`` line per bad file."""
    from hitl_bridge.core import config
    from hitl_bridge.experiments.scenario import Scenario, scenario_errors

    failed = 0
    for path in args.files:
        try:
            obj: object = config.load(path)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            failed += 1
            continue
        errors = (scenario_errors(obj, path) if isinstance(obj, Scenario) else
                  config.check_references(obj, path))
        for err in errors:
            print(f"error: {err}", file=sys.stderr)
        failed += bool(errors)
        if not errors:
            refs = len(getattr(obj, "config_references", list)())
            print(f"ok: {path} ({type(obj).__name__}" +
                  (f", {refs} referenced file(s) ok)" if refs else ")"))
    return 2 if failed else 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from hitl_bridge import bench

    return bench.run(args.only or None, as_json=args.json)


def _cmd_plant_demo(args: argparse.Namespace) -> int:
    from hitl_bridge.sim import demo

    for line in demo.run(args.vehicle, args.sim, seed=args.seed):
        print(line)
    return 0


def _cmd_fly(args: argparse.Namespace) -> int:
    from hitl_bridge.experiments.fly import run_fly_command

    return run_fly_command(args)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from hitl_bridge.experiments.reproduce_variants import run_reproduce_command

    output_dir(args.out, "--out", keep=False)
    return run_reproduce_command(args)


def _cmd_tune(args: argparse.Namespace) -> int:
    from hitl_bridge.experiments.tune import run_tune_command

    return run_tune_command(args)


def _cmd_campaign(args: argparse.Namespace) -> int:
    from hitl_bridge.core.cli_args import SEED_MAX
    from hitl_bridge.experiments.campaign import run_campaign_command

    if not args.seed_list and args.first_seed + args.seeds - 1 > SEED_MAX:
        raise UsageError(f"--first-seed {args.first_seed} --seeds {args.seeds}: expected "
                         f"seeds of 64 bits (the last would be {args.first_seed + args.seeds - 1}"
                         f" > 2**63 - 1)")
    if args.out:
        output_dir(args.out, "--out", keep=False)
    return run_campaign_command(args)


def _cmd_export_ulog(args: argparse.Namespace) -> int:
    from hitl_bridge.experiments.ulog_export import run_export_ulog_command

    return run_export_ulog_command(args)


def _cmd_px4_params(args: argparse.Namespace) -> int:
    from hitl_bridge.bridge import px4_params

    params: list[px4_params.Px4Param] = []
    for path in args.files:
        try:
            got = px4_params.read_param_file(path)
        except (px4_params.ParamFileError, OSError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"ok: {path} ({len(got)} parameters)")
        params.extend(got)
    if not args.apply:
        return 0
    result = px4_params.apply_params(args.apply, params, timeout_s=args.timeout)
    print(result.summary())
    return 0 if result.ok else 1


def _link_command(func: Callable[[argparse.Namespace], int]
                  ) -> Callable[[argparse.Namespace], int]:
    """sitl / hitl / autopilot (hitl_bridge.experiments.commands): a UsageError is one line, exit 2
    (main() does that for every command; kept as the sub-parsers' hook)."""
    return func


def _add_dask_args(p: argparse.ArgumentParser) -> None:
    """``--jobs`` and ``--scheduler`` of the commands that fly on a Dask cluster (tune,
    campaign; reproduce words them for its two kinds of runs)."""
    p.add_argument("--jobs", type=integer(ge=1), default=None, metavar="J",
                   help="worker processes of the local Dask cluster (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing Dask cluster (e.g. tcp://10.0.0.5:8786) instead "
                        "of a local one")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="hitl-bridge",
        description="PX4-compatible HIL/SITL bridge and plant for a dual-system hybrid UAV.",
    )
    parser.add_argument("--version", action="version", version=f"hitl-bridge {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("check-config", help="validate configuration files")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.set_defaults(func=_cmd_check_config)

    p = sub.add_parser("bench", help="run the benchmarks and print their figures")
    p.add_argument("--json", action="store_true", help="print one JSON object of figures")
    p.add_argument("--only", action="append", metavar="NAME", help="run only this benchmark")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("plant-demo", help="drop, hover and cruise the plant open loop; report")
    p.add_argument("--vehicle", default=paths.DEFAULT_VEHICLE)
    p.add_argument("--sim", default=paths.DEFAULT_SIM)
    p.add_argument("--seed", type=seed, default=0)
    p.set_defaults(func=_cmd_plant_demo)

    p = sub.add_parser("px4-params", help="validate PX4 .params files; --apply sends them")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--apply", metavar="URL",
                   help="send PARAM_SET over this link, e.g. udpout://127.0.0.1:14580")
    p.add_argument("--timeout", type=positive, default=1.0, metavar="S",
                   help="wait per attempt for the PARAM_VALUE echo (s)")
    p.set_defaults(func=_cmd_px4_params)

    from hitl_bridge.experiments import commands as link_commands

    link_commands.add_parsers(sub, _link_command)

    p = sub.add_parser(
        "fly", help="fly a scenario in loopback (the main job) and write its run directory",
        description="Fly a scenario (default: the paper's full mission) with the stand-in "
                    "autopilot over the HIL link in loopback; write summary.json, log.csv, "
                    "link.tlog, config/ and the figures into --out.")
    p.add_argument("scenario", nargs="?", default=paths.DEFAULT_SCENARIO,
                   metavar="SCENARIO", help="scenario YAML (default: %(default)s)")
    p.add_argument("--controller", metavar="NAME",
                   help="attitude controller: fxtdo-fxtismc, ndi, ftdo-ntsmc or a YAML path")
    p.add_argument("--out", metavar="DIR", help="run directory (default: runs/SCENARIO)")
    p.add_argument("--seed", type=seed, metavar="N", help="random seed (default: scenario's)")
    p.add_argument("--duration", type=positive, metavar="S", help="sim seconds (default: "
                   "scenario's; at most what the in-memory log leaves room for)")
    p.add_argument("--no-codec", action="store_true",
                   help="call the autopilot directly instead of over MAVLink (no link.tlog)")
    p.add_argument("--log-format", choices=("csv", "parquet"), default="csv",
                   help="run log: log.csv, streamed while it flies (default), or "
                        "log.parquet, written at the end (units in its column metadata)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=_cmd_fly)

    p = sub.add_parser(
        "reproduce", help="rerun the paper's Tables 2-7 with the three controllers",
        description="Fly every experiment of the paper's Tables 2-7 with the three "
                    "controllers; write DIR/tables.md, tables.json, reproduce.json, the "
                    "figures (DIR/figures) and each run's directory (DIR/runs); a rerun in "
                    "the same DIR flies only the runs not stored in DIR/results.jsonl.")
    p.add_argument("--out", default="runs/reproduce", metavar="DIR",
                   help="output directory (default: %(default)s)")
    p.add_argument("--only", type=int, nargs="+", choices=range(2, 8), metavar="N",
                   help="only these tables (2-7)")
    p.add_argument("--jobs", type=integer(ge=1), default=None, metavar="J",
                   help="worker processes of the local Dask cluster for the "
                        "as-fast-as-possible runs (default: one per core; real-time runs "
                        "run all at once besides, on workers of their own)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="fly the as-fast-as-possible runs on an existing Dask cluster (e.g. "
                        "tcp://10.0.0.5:8786); the real-time runs stay on this machine")
    p.add_argument("--no-px4", action="store_true",
                   help="leave out PX4's row of Tables 6-7 (flown by default when a PX4 SITL "
                        "build is found: HITL_BRIDGE_PX4, else ../shared/px4-sitl)")
    p.add_argument("--reference", choices=("step", "shaped"),
                   help="what the controllers track: step (the paper's e1 = Theta - "
                        "Theta_d) or shaped (e1 against the smoothed reference); default: "
                        "the scenarios' (step)")
    p.add_argument("--model", choices=("paper", "extended"),
                   help="the vehicle model (default: the scenarios', paper)")
    p.add_argument("--baselines", choices=("fair", "best"), default="fair",
                   help="every controller's gains from the tune file: fair (the baselines' "
                        "smallest gain as fast as FxTDO-FxTISMC, Table 1 for it) or best "
                        "(lowest disturbed RMSE under the same criterion); default fair")
    p.add_argument("--tune", metavar="FILE",
                   help="tune.json of hitl-bridge tune (default: docs/tune.json)")
    p.add_argument("--no-second-set", action="store_true",
                   help="fly the chosen reference definition only (by default Tables 2-5 "
                        "are flown again with the other one, into DIR/second_<definition>, "
                        "and tables.md compares the two)")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser(
        "tune", help="sweep every controller's gains on a declared grid; fair and best gains",
        description="Fly the paper's four 3 deg steps for every point of each controller's "
                    "declared gain grid (hitl_bridge/experiments/tune.py, docs/tuning.md); "
                    "write DIR/tune.md, tune.json and the chosen controllers' YAML files.")
    p.add_argument("--out", default="runs/tune", metavar="DIR")
    p.add_argument("--definition", action="append", choices=("step", "shaped"),
                   help="reference definition to tune for (repeatable; default both)")
    p.add_argument("--fair-only", action="store_true",
                   help="only the fair rule's grid points and clean steps (no best gains)")
    _add_dask_args(p)
    p.set_defaults(func=_cmd_tune)

    p = sub.add_parser(
        "campaign", help="fly a scenario over many seeds with several controllers; statistics",
        description="Monte-Carlo campaign: fly SCENARIO for every controller and seed; write "
                    "DIR/campaign.md (mean, 95 %% CI, paired comparisons with the first "
                    "controller), campaign.json, runs.csv and each run's summary (DIR/runs).")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML (as fast as possible)")
    p.add_argument("--controllers", nargs="+", metavar="NAME",
                   default=["fxtdo-fxtismc", "ndi", "ftdo-ntsmc"],
                   help="controllers, the first is the paired baseline (default: %(default)s)")
    p.add_argument("--seeds", type=integer(ge=1), default=10, metavar="N",
                   help="number of seeds (default: %(default)s)")
    p.add_argument("--first-seed", type=seed, default=1, metavar="S",
                   help="first seed (default: %(default)s)")
    p.add_argument("--seed-list", type=seed, nargs="+", metavar="S",
                   help="explicit seeds instead of --seeds/--first-seed")
    _add_dask_args(p)
    p.add_argument("--out", metavar="DIR", help="output directory (default: "
                   "runs/campaign-SCENARIO); a rerun in it skips the runs already done")
    p.add_argument("--link", choices=("loopback", "direct"), default=None,
                   help="loopback: the MAVLink HIL codec in process (default); direct: the "
                        "stand-in called directly, no codec (the fast path)")
    p.add_argument("--no-codec", action="store_true", help="the same as --link direct")
    p.add_argument("--keep-logs", action="store_true",
                   help="keep each run's log (log.parquet, or log.csv with --log-format "
                        "csv) and link.tlog")
    p.add_argument("--log-format", choices=("parquet", "csv"), default="parquet",
                   help="format of the kept logs (default: %(default)s)")
    p.add_argument("--no-figures", action="store_true", help="skip campaign.png")
    p.set_defaults(func=_cmd_campaign)

    p = sub.add_parser(
        "export-ulog", help="write a run directory's log as a ULog with PX4's topic names",
        description="Write RUN_DIR's log (log.parquet or log.csv) as a ULog with PX4's topic "
                    "names (vehicle_attitude, vehicle_local_position, actuator_outputs, ...) "
                    "for Flight Review, PlotJuggler and pyulog.")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (hitl-bridge fly)")
    p.add_argument("--out", metavar="FILE", help="the ULog (default: RUN_DIR/log.ulg)")
    p.set_defaults(func=_cmd_export_ulog)

    # Further commands: add a sub-parser here and a _cmd_* function above.
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args))
    except (ConfigError, UsageError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
