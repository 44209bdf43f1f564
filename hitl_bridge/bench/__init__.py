"""Benchmarks: ``hitl-bridge bench`` prints their figures, ``--json`` one JSON object.

Each entry is ``(name, "module:function")``; the function takes no arguments and returns a
dict of figures (float or int) whose keys are stable contracts for other tools. Add yours to
:data:`BENCHMARKS`. Imports are lazy so that one broken benchmark names itself.
"""

from __future__ import annotations

import importlib
import json
import sys
from collections.abc import Callable

BENCHMARKS: list[tuple[str, str]] = [
    ("codec", "hitl_bridge.bench.codec:run"),
    ("plant", "hitl_bridge.bench.plant:run"),
    ("allocator", "hitl_bridge.bench.allocation:run"),
    ("sensors", "hitl_bridge.bench.sim_io:bench_sensors"),
    ("wind", "hitl_bridge.bench.sim_io:bench_wind"),
    ("estimator", "hitl_bridge.bench.estimator:run"),
    ("attitude", "hitl_bridge.bench.attitude:run"),
    ("autopilot", "hitl_bridge.bench.autopilot:run"),
    ("loopback", "hitl_bridge.bench.loopback:run_loopback_bench"),
    ("realtime", "hitl_bridge.bench.loopback:run_realtime_bench"),
    ("px4", "hitl_bridge.bench.px4:run"),  # needs a PX4 SITL build; else no figures
]


def run(selected: list[str] | None = None, as_json: bool = False) -> int:
    figures: dict[str, float | int] = {}
    for name, target in BENCHMARKS:
        if selected and name not in selected:
            continue
        mod_name, func_name = target.split(":")
        func: Callable[[], dict[str, float | int]] = getattr(
            importlib.import_module(mod_name), func_name
        )
        if not as_json:
            print(f"[{name}] running ...", file=sys.stderr, flush=True)
        result = func()
        figures.update(result)
        if not as_json:
            for key, value in result.items():
                text = f"{value:.4g}" if isinstance(value, float) else str(value)
                print(f"{key:40s} {text}")
    if as_json:
        print(json.dumps(figures, sort_keys=True))
    return 0
