"""Where a loopback step's time goes, with the MAVLink codec and without (issue 13, item 1).

Runs the RW hover loopback (``run_loopback``, as ``hitl-bridge bench --only loopback``) with a
timer around each layer of the step and prints microseconds per step in each, then the
codec's own share: what the bridge's and the peer's service calls spend outside the plant,
the sensors and the autopilot. Each timer costs about 0.2 us of the time it measures (printed
at the end, measured the same way), so the layers read a little high; compare the two columns
of one run, not figures from another machine.

    .venv/bin/python scripts/loopback_breakdown.py [--estimator ideal|sensors] [--seconds 20]
"""

from __future__ import annotations

import argparse
import collections
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from time import perf_counter_ns
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import hitl_bridge.autopilot.autopilot as autopilot_module  # noqa: E402
import hitl_bridge.bridge.lockstep as lockstep  # noqa: E402
import hitl_bridge.sim.plant as plant_module  # noqa: E402
import hitl_bridge.standin.autopilot_peer as peer_module  # noqa: E402
from hitl_bridge.experiments.loopback import (  # noqa: E402
    build_autopilot,
    build_plant,
    run_loopback,
)

ACC: collections.Counter[str] = collections.Counter()
CALLS: collections.Counter[str] = collections.Counter()


def timed(label: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = perf_counter_ns()
        try:
            return fn(*args, **kwargs)
        finally:
            ACC[label] += perf_counter_ns() - t0
            CALLS[label] += 1
    return wrapper


def timer_cost_us() -> tuple[float, float]:
    """(a timed call's whole cost, the part of it inside its own span), us: what a timer
    adds to the layer around it, and to its own layer."""

    class Probe:
        def f(self) -> int:
            return 1
    Probe.f = timed("probe", Probe.f)  # type: ignore[method-assign]
    p = Probe()
    best = (float("inf"), 0.0)
    for _ in range(5):
        ACC["probe"] = 0
        t0 = perf_counter_ns()
        for _ in range(100_000):
            p.f()
        whole = (perf_counter_ns() - t0) / 1e8
        if whole < best[0]:
            best = (whole, ACC["probe"] / 1e8)
    return best


CHANNEL_MAP = "  channel map (decode_checked)"
LAYERS = (
    (lockstep.SimBridge, "service", "bridge service (all of it)"),
    (lockstep.HilSender, "send_tick", "  sensors sampled, packed, sent"),
    (plant_module.Plant, "sample_sensors", "    sensor sampling (Plant.sample_sensors)"),
    (plant_module.Plant, "step", "  Plant.step"),
    (lockstep, "decode_checked", CHANNEL_MAP),
    (peer_module.AutopilotPeer, "service", "peer service (all of it)"),
    (autopilot_module.StandInAutopilot, "step", "  StandInAutopilot.step"),
    (autopilot_module.StandInAutopilot, "controls", "  StandInAutopilot.controls"),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--estimator", choices=("ideal", "sensors"), default="ideal")
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    logging.disable(logging.INFO)
    whole_us, inside_us = timer_cost_us()
    for owner, name, label in LAYERS:
        setattr(owner, name, timed(label, getattr(owner, name)))
    rows: dict[bool, tuple[float, dict[str, float]]] = {}
    calls: dict[bool, dict[str, float]] = {}
    for codec in (True, False):
        plant = build_plant(seed=1)
        autopilot = build_autopilot(hover_alt_m=5.0, estimator=args.estimator)
        run_loopback(plant, autopilot, 0.5, codec=codec)  # load the compiled kernels
        ACC.clear()
        CALLS.clear()
        r = run_loopback(plant, autopilot, args.seconds, codec=codec)
        rows[codec] = (r.wall_time_s / r.steps * 1e6,
                       {k: v / r.steps * 1e-3 for k, v in ACC.items()})
        calls[codec] = {k: v / r.steps for k, v in CALLS.items()}
    print(f"loopback, {args.estimator} estimator, {args.seconds:g} s of sim, us per step:")
    print(f"{'':46s} {'codec':>8s} {'no codec':>9s}")
    print(f"{'whole step':46s} {rows[True][0]:8.1f} {rows[False][0]:9.1f}")
    for _, _, label in LAYERS:
        a = rows[True][1].get(label)
        b = rows[False][1].get(label)
        print(f"{label:46s} {'' if a is None else f'{a:8.1f}':>8s} "
              f"{'' if b is None else f'{b:9.1f}':>9s}")
    c, n = rows[True][1], calls[True]
    outside = whole_us - inside_us  # what an inner timer adds to the layer around it

    def own(outer: str, *inner: str) -> float:
        """``outer``'s time less its inner layers' and their timers' (per step)."""
        return c[outer] - sum(c[i] + n[i] * outside for i in inner)

    bridge_own = own("bridge service (all of it)", "  sensors sampled, packed, sent",
                     "  Plant.step", CHANNEL_MAP)
    send_own = own("  sensors sampled, packed, sent",
                   "    sensor sampling (Plant.sample_sensors)")
    peer_own = own("peer service (all of it)", "  StandInAutopilot.step",
                   "  StandInAutopilot.controls")
    print(f"the codec's own layers, the inner timers taken out: bridge service "
          f"{bridge_own:.1f} (receive, schedule, hash), packing and sending {send_own:.1f}, "
          f"peer service {peer_own:.1f} (receive, parse, answer); in all "
          f"{bridge_own + send_own + peer_own:.1f}")
    print(f"one timer: {whole_us:.2f} us per call in all, {inside_us:.2f} us of it inside "
          f"its own span (each layer above reads that much high)")


if __name__ == "__main__":
    main()
