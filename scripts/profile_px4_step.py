"""Where a locked step goes against the real PX4 (issue 9 item 6): timers around the bridge.

    .venv/bin/python scripts/profile_px4_step.py [--settle S] [--window S]

Runs :func:`hitl_bridge.bench.px4.bridge_phase` (a fresh PX4, on the ground, disarmed,
``--speed max``) with wall-clock timers around the plant step, the send of a tick (sensor
sampling, packing, framing and the socket write) and the socket write alone, and the wait
for PX4's answer; prints steps/s and the median, mean and p90 of each per step (the first
third of the window dropped). The bench's docstring reads the figures.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hitl_bridge.bench import px4 as bench_px4
from hitl_bridge.bridge import lockstep
from hitl_bridge.mavlink import transport


def _timed(cls: Any, name: str, into: list[float]) -> None:
    orig: Callable[..., Any] = getattr(cls, name)
    pc = time.perf_counter

    def wrapper(*a: Any, **k: Any) -> Any:
        t0 = pc()
        try:
            return orig(*a, **k)
        finally:
            into.append(pc() - t0)

    setattr(cls, name, wrapper)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settle", type=float, default=3.0)
    ap.add_argument("--window", type=float, default=10.0)
    a = ap.parse_args()
    px4 = bench_px4.find_default_px4()
    if px4 is None:
        print("error: no PX4 SITL build found (set HITL_BRIDGE_PX4)")
        return 2
    times: dict[str, list[float]] = {"plant step": [], "send a tick": [],
                                     "  socket write": [], "wait for PX4": []}
    _timed(lockstep.SimBridge, "_step", times["plant step"])
    _timed(lockstep.SimBridge, "_send", times["send a tick"])
    _timed(transport.TcpServerTransport, "send", times["  socket write"])
    _timed(transport.TcpServerTransport, "recv", times["wait for PX4"])
    work = Path(tempfile.mkdtemp(prefix="hitl-bridge-bench-px4-"))
    try:
        sps, cpu = bench_px4.bridge_phase(px4, bench_px4._free_instance(), work, a.settle,
                                          a.window)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"{sps:.0f} locked steps/s, {cpu:.0f} us of this process's CPU per step")
    for name, v in times.items():
        us = np.array(v[len(v) // 3:]) * 1e6
        print(f"{name:16s} median {np.median(us):7.1f} us  mean {us.mean():7.1f} us  "
              f"p90 {np.percentile(us, 90):7.1f} us  (n {us.size})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
