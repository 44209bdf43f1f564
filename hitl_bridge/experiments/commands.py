"""Bodies of ``hitl-bridge sitl``, ``hitl-bridge hitl`` and ``hitl-bridge autopilot``.

Each prints where it listens or connects and what connected (INFO logging, stderr), a status
line every few seconds, and at the end one summary line on stdout. Ctrl-C and SIGTERM end the
loop cleanly (the tlog is flushed and closed); a bad argument ends with one line on stderr and
exit code 2 (:class:`UsageError`, turned into that by the CLI).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from hitl_bridge.core.cli_args import (
    OneLineParser,
    UsageError,
    integer,
    number,
    open_or_usage_error,
    output_file,
    positive,
    seed,
    stop_on_signals,
)
from hitl_bridge.mavlink.transport import DEFAULT_GCS_URLS

if TYPE_CHECKING:
    from hitl_bridge.bridge.link_faults import LinkFaultParams
    from hitl_bridge.bridge.px4_params import Px4Param
    from hitl_bridge.sim.plant import Plant

__all__ = ["UsageError", "add_parsers", "cmd_autopilot", "cmd_hitl", "cmd_sitl"]

log = logging.getLogger(__name__)

#: The largest --baud: the kernel's termios2 speed field is a C int.
BAUD_MAX = 2**31 - 1


def _check_outputs(args: argparse.Namespace) -> None:
    """Files written during or at the end of a run, checked before it starts."""
    for flag in ("tlog", "summary_json", "log"):
        path = getattr(args, flag, None)
        if path:
            output_file(path, "--" + flag.replace("_", "-"))


def _write_summary(path: str | None, summary: dict[str, object]) -> None:
    if path:
        Path(path).write_text(json.dumps(summary, indent=1, sort_keys=True, default=str))


#: ``--speed`` value for "as fast as the autopilot answers" (CI, campaigns)
SPEED_MAX = "max"


def sitl_speed(arg: str | None, environ: dict[str, str] | None = None) -> float | None:
    """The real-time factor of ``hitl-bridge sitl``: ``--speed X`` (> 0) or ``max`` (None: as
    fast as possible); without ``--speed`` PX4's ``PX4_SIM_SPEED_FACTOR`` if set, else 1 (real
    time, as PX4's other simulators). Raises :class:`UsageError` for anything else."""
    import os

    env = os.environ if environ is None else environ
    source, text = "--speed", arg
    if text is None:
        source, text = "PX4_SIM_SPEED_FACTOR", env.get("PX4_SIM_SPEED_FACTOR") or None
        if text is None:
            return 1.0
    if text.strip().lower() == SPEED_MAX:
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value < float("inf"):
        raise UsageError(f"{source} must be a real-time factor > 0 or '{SPEED_MAX}', "
                         f"got {text!r}")
    return value


def _fault_file(args: argparse.Namespace, plant: Plant, *,
                link_ok: bool) -> LinkFaultParams | None:
    """``--faults FILE``: schedule its plant faults on ``plant``; return its link faults (None
    without). A bad file is a one-line UsageError naming file and key."""
    path = getattr(args, "faults", None)
    if not path:
        return None
    from hitl_bridge.bridge.link_faults import FaultFile
    from hitl_bridge.core import config
    from hitl_bridge.core.config import ConfigError
    from hitl_bridge.experiments.scenario import check_faults

    try:
        ff = config.load(path, FaultFile)
        check_faults(ff.faults, plant.vehicle, str(path))
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    if ff.link is not None and not link_ok:
        raise UsageError(f"{path}: link: link faults apply to the real-time hitl link only "
                         "(a lockstep link that loses a frame stalls)")
    plant.schedule_faults(ff.faults)
    log.info("faults from %s: %s", path, "; ".join(f.describe() for f in ff.faults) or "none")
    return ff.link


def cmd_sitl(args: argparse.Namespace) -> int:
    """Wait for PX4 SITL (or the stand-in) on ``--listen`` and fly the plant in lockstep; with
    ``--px4`` start PX4 too (:mod:`hitl_bridge.bridge.sitl_run`)."""
    from hitl_bridge.bridge import px4_params
    from hitl_bridge.bridge.lockstep import SimBridge
    from hitl_bridge.experiments.loopback import build_plant

    speed = sitl_speed(args.speed)
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0, got {args.duration}")
    if args.instances is not None and args.px4 is None:
        raise UsageError("--instances needs --px4 (the bridge starts the PX4 instances)")
    _check_outputs(args)
    params: list[px4_params.Px4Param] = []
    if args.px4_params:
        try:
            params = px4_params.read_param_file(args.px4_params)
        except (px4_params.ParamFileError, OSError) as exc:
            raise UsageError(str(exc)) from None
    if args.px4 is not None:
        return _sitl_px4(args, speed, params)
    plant = build_plant(args.vehicle, args.sim, args.seed)
    _fault_file(args, plant, link_ok=False)
    threads: list[threading.Thread] = []

    def apply_in_background(bridge: SimBridge) -> None:
        if not params or threads:
            return

        def work() -> None:
            # its own socket and thread: the lockstep loop must not wait for PARAM_VALUEs
            result = px4_params.apply_params(args.px4_params_url, params, timeout_s=1.0)
            log.info("px4 params: %s", result.summary())

        t = threading.Thread(target=work, name="px4-params", daemon=True)
        threads.append(t)
        t.start()

    gcs = args.gcs if args.gcs is not None else []
    bridge = open_or_usage_error("sitl", lambda: SimBridge(
        plant, args.listen, speed_factor=speed, prelock_speed=args.prelock_speed,
        timeout_s=args.timeout, tlog=args.tlog, gcs=gcs, on_lock=apply_in_background))
    assert isinstance(bridge, SimBridge)
    port = getattr(bridge.transport, "port", None)
    print(f"sitl: listening on {args.listen}" + (f" (port {port})" if port is not None else "")
          + "; start PX4 SITL or `hitl-bridge autopilot`", flush=True)
    try:
        with stop_on_signals() as stopped:
            summary = bridge.run(args.duration, stop=stopped)
    finally:
        line = bridge.summary_line()
        bridge.close()
    _write_summary(args.summary_json, summary)
    print(line, flush=True)
    if summary["epochs"]:
        print("sitl: the bridge closed the simulator link: restart PX4 before the next run",
              file=sys.stderr)
    return 0


def _sitl_px4(args: argparse.Namespace, speed: float | None,
              params: list[Px4Param]) -> int:
    """``hitl-bridge sitl --px4 PATH``: plants and PX4 instances together."""
    from hitl_bridge.bridge.px4_launch import Px4LaunchError, find_px4
    from hitl_bridge.bridge.sitl_run import SitlPx4Options, parse_listen, run_sitl_px4
    from hitl_bridge.experiments.loopback import build_plant

    n = 1 if args.instances is None else args.instances
    if n < 1:
        raise UsageError(f"--instances must be >= 1, got {n}")
    if args.tlog or args.summary_json or args.gcs:
        raise UsageError("--tlog/--summary-json/--gcs: with --px4 the run directory (--out) "
                         "has link.tlog and summary.json, and PX4 serves ground stations")
    if not args.prelock_speed > 0:
        raise UsageError("--prelock-speed must be > 0 with --px4: PX4 boots on sensors paced "
                         "in real time and cannot be held at tick 0")
    if not args.boot_timeout > 0:
        raise UsageError(f"--px4-boot-timeout must be > 0, got {args.boot_timeout}")
    try:
        build = find_px4(args.px4)
        host, port = parse_listen(args.listen)
        plant0 = build_plant(args.vehicle, args.sim, args.seed)
        _fault_file(args, plant0, link_ok=False)  # checked before PX4 starts
        plants = {0: plant0}

        def make_plant(i: int) -> Plant:
            if i in plants:
                return plants[i]
            plant = build_plant(args.vehicle, args.sim, args.seed + i)
            _fault_file(args, plant, link_ok=False)  # every instance gets the schedule
            return plant

        opts = SitlPx4Options(
            build=build, instances=n, host=host, port=port, out=Path(args.out),
            params=params, params_source=args.px4_params, speed_factor=speed,
            prelock_speed=args.prelock_speed, timeout_s=args.timeout,
            duration_s=args.duration, boot_timeout_s=args.boot_timeout,
            stop_grace_s=args.stop_grace, make_plant=make_plant)
        with stop_on_signals() as stopped:
            return run_sitl_px4(opts, stopped)
    except Px4LaunchError as exc:
        raise UsageError(str(exc)) from None


def cmd_hitl(args: argparse.Namespace) -> int:
    """Real-time HIL against a flight controller on a serial port, forwarding to GCS."""
    from hitl_bridge.bridge.realtime import RealtimeBridge
    from hitl_bridge.experiments.loopback import build_plant

    if args.baud <= 0:
        raise UsageError(f"--baud must be > 0, got {args.baud}")
    _check_outputs(args)
    url = args.device if "://" in args.device else f"serial://{args.device}?baud={args.baud}"
    plant = build_plant(args.vehicle, args.sim, args.seed)
    link_faults = _fault_file(args, plant, link_ok=True)
    gcs = args.gcs if args.gcs is not None else list(DEFAULT_GCS_URLS)

    def make_bridge() -> RealtimeBridge:
        if link_faults is None:
            return RealtimeBridge(plant, url, gcs=gcs, tlog=args.tlog)
        from hitl_bridge.bridge.link_faults import FaultyTransport
        from hitl_bridge.mavlink.transport import open_transport

        return RealtimeBridge(plant, FaultyTransport(open_transport(url), link_faults), gcs=gcs,
                              tlog=args.tlog)

    bridge = open_or_usage_error("hitl", make_bridge)
    assert isinstance(bridge, RealtimeBridge)
    print(f"hitl: {url} open, forwarding to {', '.join(gcs) or 'no ground station'}",
          flush=True)
    try:
        with stop_on_signals() as stopped:
            bridge.run(args.duration, stop=stopped)  # None: until SIGINT/SIGTERM
    finally:
        line = bridge.summary_line()
        summary = bridge.summary()
        bridge.close()
    _write_summary(args.summary_json, summary)
    print(line, flush=True)
    return 0


def cmd_autopilot(args: argparse.Namespace) -> int:
    """The stand-in autopilot as PX4's side of the SITL link."""
    from hitl_bridge.core.config import ConfigError
    from hitl_bridge.experiments.loopback import DEFAULT_CONTROLLER, build_autopilot
    from hitl_bridge.mavlink.transport import Transport, open_transport
    from hitl_bridge.standin.autopilot_peer import AutopilotPeer, warm_up
    from hitl_bridge.standin.standin_gcs import PX4_GCS_URLS, StandInGcs, serve_peer

    _check_outputs(args)
    if getattr(args, "scenario", None):
        # the scenario's autopilot and commander (hitl_bridge.experiments.runner.build)
        from hitl_bridge.experiments.remote import run_autopilot

        return run_autopilot(args)
    if getattr(args, "log", None):
        raise UsageError("--log needs --scenario")
    # the URL first: a typo should not wait for the control stack to load
    transport = open_or_usage_error("autopilot", lambda: open_transport(args.connect))
    assert isinstance(transport, Transport)
    try:
        ap = build_autopilot(args.vehicle, args.sim, args.autopilot,
                             args.controller or DEFAULT_CONTROLLER,
                             hover_alt_m=args.hover, estimator=args.estimator)
    except (OSError, ValueError) as exc:
        transport.close()
        if isinstance(exc, ConfigError):
            raise
        raise UsageError(str(exc)) from None
    warm_up(ap)
    peer = AutopilotPeer(ap, transport, tlog=args.tlog)
    # commanded by ground stations (a Commander) unless --hover holds a fixed point
    gcs: StandInGcs | None = None
    if args.hover is None and not args.no_gcs:
        urls = list(args.gcs or PX4_GCS_URLS)
        made = open_or_usage_error("autopilot --gcs", lambda: StandInGcs(ap, urls, peer=peer,
                                                           signing_key=args.signing_key))
        assert isinstance(made, StandInGcs)
        gcs = made
    who = (f"a hover at {args.hover:g} m" if args.hover is not None else
           "ground stations on " + ", ".join(gcs.links) if gcs is not None else
           "the paper's mission (--no-gcs: no ground station)")
    print(f"autopilot: connecting to {args.connect} ({ap.controller_name}, estimator "
          f"{ap.params.estimator}); commanded by {who}", flush=True)
    try:
        with stop_on_signals() as stopped:
            counters = serve_peer(peer, gcs, stop=stopped)
    finally:
        peer.close()
        if gcs is not None:
            gcs.close()
    links = [peer.transport.counters] + ([gcs.server.link_counters(i)
                                          for i in range(len(gcs.links))] if gcs else [])
    bad = peer.guard.bad + (gcs.server.guard.bad if gcs is not None else 0)
    print(f"autopilot: {counters['connections']} connection(s), {counters['sensors_in']} "
          f"sensor steps, {counters['actuators_out']} actuator msgs, bad fields {bad}, bad "
          f"frames {sum(c.bad_crc + c.unknown_ids for c in links)}", flush=True)
    return 0


def add_parsers(sub: argparse._SubParsersAction[OneLineParser],
                wrap: Callable[[Callable[[argparse.Namespace], int]],
                               Callable[[argparse.Namespace], int]]) -> None:
    """Register the three sub-commands on the CLI's sub-parser set."""
    from hitl_bridge.core.paths import DEFAULT_AUTOPILOT, DEFAULT_SIM, DEFAULT_VEHICLE
    from hitl_bridge.experiments.loopback import DEFAULT_CONTROLLER

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--vehicle", default=DEFAULT_VEHICLE)
        p.add_argument("--sim", default=DEFAULT_SIM)
        p.add_argument("--seed", type=seed, default=0)
        p.add_argument("--tlog", metavar="PATH", help="write every frame of the link")
        p.add_argument("--summary-json", metavar="PATH", help="write the final counters")
        p.add_argument("--faults", metavar="FILE",
                       help="a kind: faults file: plant faults on the sim clock (the scenario "
                            "syntax), and link faults (hitl)")

    p = sub.add_parser("sitl", help="lockstep simulator for PX4 SITL (or the stand-in)")
    p.add_argument("--listen", default="tcpin://127.0.0.1:4560", metavar="URL")
    common(p)
    p.add_argument("--duration", type=positive, metavar="S",
                   help="sim seconds (default: forever)")
    p.add_argument("--speed", metavar="X|max",
                   help="real-time factor once locked; 'max': as fast as PX4 answers (CI, "
                        "campaigns). Default: $PX4_SIM_SPEED_FACTOR if set, else 1 (real "
                        "time, as PX4's other simulators)")
    p.add_argument("--prelock-speed", type=number(ge=0), default=1.0, metavar="X",
                   help="pacing before the first actuator message, x real time (default 1, "
                        "PX4's need); 0 holds tick 0 until the autopilot answers it (the "
                        "stand-in: the lock tick is then 0 whatever its start-up time)")
    p.add_argument("--timeout", type=positive, default=1.0, metavar="S",
                   help="warn when an actuator message takes longer (s)")
    p.add_argument("--px4-params", metavar="FILE",
                   help="PX4 .params file: with --px4 given to PX4 at boot; else pushed over "
                        "--px4-params-url once PX4 answers (then restart PX4 once)")
    p.add_argument("--px4-params-url", default="udpout://127.0.0.1:14580", metavar="URL")
    p.add_argument("--gcs", action="append", metavar="URL",
                   help="forward non-HIL traffic to this endpoint (repeatable)")
    p.add_argument("--px4", metavar="PATH",
                   help="start PX4 SITL too: a build directory (bin/px4 + etc/), its bin/px4, "
                        "or a launcher such as run-px4-sitl; --px4-params are given to it at "
                        "boot (PX4_PARAM_<NAME>), it stops with the bridge")
    p.add_argument("--instances", type=int, metavar="N",
                   help="with --px4: N plants and N PX4 (simulator port +i, MAV_SYS_ID i+1, "
                        "API port 14540+i; default 1)")
    p.add_argument("--out", default="runs/sitl", metavar="DIR",
                   help="with --px4: run directory (summary.json, truth.csv, link.tlog, "
                        "px4.log, px4-N.ulg; instance-i/ for each of several); default "
                        "%(default)s")
    p.add_argument("--px4-boot-timeout", dest="boot_timeout", type=float, default=120.0,
                   metavar="S", help="with --px4: wall seconds for PX4 to connect and answer "
                                     "(default %(default)s)")
    p.add_argument("--px4-stop-grace", dest="stop_grace", type=float, default=10.0,
                   metavar="S", help="with --px4: wall seconds PX4 may take to shut down "
                                     "before SIGKILL (default %(default)s)")
    p.set_defaults(func=wrap(cmd_sitl))

    p = sub.add_parser("hitl", help="real-time HIL with a flight controller on a serial port")
    p.add_argument("--device", default="/dev/ttyACM0")
    p.add_argument("--baud", type=integer(ge=1, le=BAUD_MAX), default=921600)
    common(p)
    p.add_argument("--duration", type=positive, metavar="S", help="seconds (default: forever)")
    p.add_argument("--gcs", action="append", metavar="URL",
                   help="ground-station endpoint (repeatable; default udpout 14550 and 14540)")
    p.set_defaults(func=wrap(cmd_hitl))

    p = sub.add_parser("autopilot", help="the stand-in autopilot as a PX4-like SITL peer")
    p.add_argument("--connect", default="tcp://127.0.0.1:4560", metavar="URL")
    p.add_argument("--vehicle", default=DEFAULT_VEHICLE)
    p.add_argument("--sim", default=DEFAULT_SIM)
    p.add_argument("--autopilot", default=DEFAULT_AUTOPILOT, metavar="FILE")
    p.add_argument("--controller", metavar="NAME",
                   help=f"attitude controller (default: the scenario's, else "
                        f"{DEFAULT_CONTROLLER})")
    p.add_argument("--scenario", metavar="FILE",
                   help="build the autopilot and its commander from this scenario (as "
                        "`hitl-bridge fly` does); --vehicle/--sim/--autopilot/--estimator/"
                        "--hover are then the scenario's")
    p.add_argument("--seed", type=seed, metavar="N", help="with --scenario: its seed")
    p.add_argument("--log", metavar="PATH",
                   help="with --scenario: per control tick time_us, references, estimates, "
                        "moments and commands (CSV)")
    p.add_argument("--estimator", choices=("sensors", "ideal"))
    # the range of a scenario's initial.altitude_m
    p.add_argument("--hover", type=number(ge=0, le=5000), metavar="M",
                   help="hold a hover at M metres instead of taking ground-station commands "
                        "(with --no-gcs and no --hover: the paper's full mission)")
    p.add_argument("--gcs", action="append", metavar="URL",
                   help="ground-station link (repeatable; default udpout://127.0.0.1:14550 "
                        "and udpout://127.0.0.1:14540, as PX4 SITL)")
    p.add_argument("--no-gcs", action="store_true", help="no ground-station links")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing on the ground-station links (32 bytes or 64 hex)")
    p.add_argument("--tlog", metavar="PATH")
    p.set_defaults(func=wrap(cmd_autopilot))
