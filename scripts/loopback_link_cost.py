"""The link's own cost per loopback step (issue 13, item 1): the RW hover loopback of
``hitl-bridge bench --only loopback`` with the plant's physics and sensors and the autopilot's
control step replaced by recorded results, with the MAVLink codec and without.

What is left with the codec is the simulator's and the stand-in's side of the link: the truth
snapshot (both loops build it), packing, framing, the memory transport, parsing, the
schedulers and counters; without it, the truth and the channel map. The difference is the
codec's own cost per step, free of the plant's and the autopilot's time and of their noise.
Each figure is the best of ``--repeats`` runs of ``--seconds`` of sim time (each run replays
the same recorded second, so every run does the same work).

    .venv/bin/python scripts/loopback_link_cost.py [--seconds 20] [--repeats 7]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from time import perf_counter_ns
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hitl_bridge.bridge.lockstep import SimBridge  # noqa: E402
from hitl_bridge.core.measurements import ActuatorInputs, SensorFrame  # noqa: E402
from hitl_bridge.experiments.loopback import (  # noqa: E402
    build_autopilot,
    build_plant,
    run_loopback,
)
from hitl_bridge.standin.autopilot_peer import AutopilotPeer  # noqa: E402


def main() -> None:
    ap_ = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap_.add_argument("--seconds", type=float, default=20.0)
    ap_.add_argument("--repeats", type=int, default=7)
    args = ap_.parse_args()
    plant = build_plant(seed=1)
    autopilot = build_autopilot(hover_alt_m=5.0, estimator="ideal")
    run_loopback(plant, autopilot, 2.0)  # compiled kernels loaded, the hover reached
    ticks = round(1e6 / plant.dt_us)
    frames: list[SensorFrame] = []
    for tick in range(ticks):  # one second of the sensors' output, GPS at its rate
        plant.tick = tick
        plant._truth = plant._snap = None
        frames.append(plant.sample_sensors())
    controls = autopilot.controls()

    def replayed_sample() -> SensorFrame:
        f = frames[plant.tick % ticks]
        f.time_us = plant.tick * plant.dt_us
        return f

    def no_physics(u: ActuatorInputs) -> None:
        plant.tick += 1
        plant._truth = plant._snap = None

    # instance attributes: the recorded results stand in for these objects only
    plant.sample_sensors = replayed_sample  # type: ignore[method-assign]
    plant.step = no_physics  # type: ignore[method-assign]
    autopilot.step = lambda *a, **k: None  # type: ignore[method-assign, assignment]
    autopilot.controls = lambda: controls  # type: ignore[method-assign]

    spent = {"bridge": 0, "peer": 0}
    serve_b, serve_p = SimBridge.service, AutopilotPeer.service

    def timed(key: str, serve: Any) -> Any:
        def wrapper(self: Any, timeout_s: float) -> int:
            t0 = perf_counter_ns()
            n: int = serve(self, timeout_s)
            spent[key] += perf_counter_ns() - t0
            return n
        return wrapper

    best: dict[str, float] = {}
    for _ in range(args.repeats):
        for codec in (True, False):
            r = run_loopback(plant, autopilot, args.seconds, codec=codec)
            us = r.wall_time_s / r.steps * 1e6
            key = "codec" if codec else "nocodec"
            best[key] = min(best.get(key, float("inf")), us)
    SimBridge.service = timed("bridge", serve_b)  # type: ignore[method-assign]
    AutopilotPeer.service = timed("peer", serve_p)  # type: ignore[method-assign]
    try:
        for _ in range(args.repeats):
            spent["bridge"] = spent["peer"] = 0
            r = run_loopback(plant, autopilot, args.seconds, codec=True)
            for key in ("bridge", "peer"):
                best[key] = min(best.get(key, float("inf")), spent[key] / r.steps / 1e3)
    finally:
        SimBridge.service, AutopilotPeer.service = serve_b, serve_p  # type: ignore[method-assign]
    print(f"loopback with recorded plant and autopilot, {args.seconds:g} s of sim, best of "
          f"{args.repeats}, us per step:")
    print(f"  with the codec      {best['codec']:6.2f}")
    print(f"  without it          {best['nocodec']:6.2f}")
    print(f"  the codec's own     {best['codec'] - best['nocodec']:6.2f}")
    print(f"  of which the simulator's service {best['bridge']:.2f} and the stand-in's "
          f"{best['peer']:.2f} (timed apart, about 0.1 us of timer each)")


if __name__ == "__main__":
    main()
