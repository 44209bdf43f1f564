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


def timed(label: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = perf_counter_ns()
        try:
            return fn(*args, **kwargs)
        finally:
            ACC[label] += perf_counter_ns() - t0
    return wrapper


LAYERS = (
    (lockstep.SimBridge, "service", "bridge service (all of it)"),
    (lockstep.HilSender, "send_tick", "  sensors sampled, packed, sent"),
    (plant_module.Plant, "sample_sensors", "    sensor sampling (Plant.sample_sensors)"),
    (plant_module.Plant, "step", "  Plant.step"),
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
    for cls, name, label in LAYERS:
        setattr(cls, name, timed(label, getattr(cls, name)))
    lockstep.decode_checked = timed("  channel map (decode_checked)", lockstep.decode_checked)
    rows: dict[bool, tuple[float, dict[str, float]]] = {}
    for codec in (True, False):
        plant = build_plant(seed=1)
        autopilot = build_autopilot(hover_alt_m=5.0, estimator=args.estimator)
        run_loopback(plant, autopilot, 0.5, codec=codec)  # load the compiled kernels
        ACC.clear()
        r = run_loopback(plant, autopilot, args.seconds, codec=codec)
        rows[codec] = (r.wall_time_s / r.steps * 1e6,
                       {k: v / r.steps * 1e-3 for k, v in ACC.items()})
    print(f"loopback, {args.estimator} estimator, {args.seconds:g} s of sim, us per step:")
    print(f"{'':46s} {'codec':>8s} {'no codec':>9s}")
    print(f"{'whole step':46s} {rows[True][0]:8.1f} {rows[False][0]:9.1f}")
    labels = [label for _, _, label in LAYERS] + ["  channel map (decode_checked)"]
    for label in labels:
        a = rows[True][1].get(label)
        b = rows[False][1].get(label)
        print(f"{label:46s} {'' if a is None else f'{a:8.1f}':>8s} "
              f"{'' if b is None else f'{b:9.1f}':>9s}")
    c = rows[True][1]
    bridge_own = (c["bridge service (all of it)"] - c["  sensors sampled, packed, sent"]
                  - c["  Plant.step"] - c["  channel map (decode_checked)"])
    send_own = (c["  sensors sampled, packed, sent"]
                - c["    sensor sampling (Plant.sample_sensors)"])
    peer_own = (c["peer service (all of it)"] - c["  StandInAutopilot.step"]
                - c["  StandInAutopilot.controls"])
    print(f"the codec's own layers: bridge service {bridge_own:.1f} (receive, schedule, "
          f"hash), packing and sending {send_own:.1f}, peer service {peer_own:.1f} (receive, "
          f"parse, answer)")

    class Probe:
        def f(self) -> int:
            return 1
    Probe.f = timed("probe", Probe.f)  # type: ignore[method-assign]
    p = Probe()
    ACC.clear()
    t0 = perf_counter_ns()
    for _ in range(100_000):
        p.f()
    print(f"one timer: {(perf_counter_ns() - t0) / 1e8:.2f} us per call in all, "
          f"{ACC['probe'] / 1e8:.2f} us of it inside the measured span")


if __name__ == "__main__":
    main()
