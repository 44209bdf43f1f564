"""Loopback and real-time benchmarks.

``loopback_realtime_factor``: sim seconds per wall second of the whole closed loop in one
process (plant, sensors, HIL_SENSOR/HIL_GPS/HIL_STATE_QUATERNION encoded, framed, through a
memory:// pair, parsed and decoded, the stand-in autopilot with its estimator, attitude law
and allocator, HIL_ACTUATOR_CONTROLS back the same way, the channel map), 20 s of the RW hover
(ideal estimator: the truth message every tick, the heaviest link load); the best of five
runs (each run is identical, bit for bit).
``loopback_realtime_factor_nocodec``: the same loop with the objects handed over directly.
``loopback_codec_us_per_step``: the difference per 250 Hz step. The ``*_sensor_estimator``
variants run the default (sensor) estimator: HIL_STATE_QUATERNION at PX4's 5000 us.

``realtime_jitter_us_p50`` / ``_p99`` / ``realtime_missed_deadlines``: 30 s of the HITL
scheduler at 250 Hz over a real pseudo-terminal (a thread drains the far end, as a flight
controller reading its USB port would).
"""

from __future__ import annotations

import os
import select
import threading
import tty

from hitl_bridge.bridge.realtime import RealtimeBridge
from hitl_bridge.experiments.loopback import build_autopilot, build_plant, run_loopback

LOOPBACK_SIM_S = 20.0
LOOPBACK_REPEATS = 5
REALTIME_S = 30.0


def _loopback(estimator: str, codec: bool) -> float:
    """Best of :data:`LOOPBACK_REPEATS` runs (as ``timeit`` reports the minimum: on a shared
    2-core machine a slower run measures the neighbours, not the code)."""
    plant = build_plant(seed=1)
    ap = build_autopilot(hover_alt_m=5.0, estimator=estimator)
    run_loopback(plant, ap, 0.5, codec=codec)  # load the compiled kernels first
    return max(run_loopback(plant, ap, LOOPBACK_SIM_S, codec=codec).realtime_factor
               for _ in range(LOOPBACK_REPEATS))


def run_loopback_bench() -> dict[str, float | int]:
    full = _loopback("ideal", True)
    bare = _loopback("ideal", False)
    full_s = _loopback("sensors", True)
    bare_s = _loopback("sensors", False)
    step_s = 0.004
    return {
        "loopback_realtime_factor": full,
        "loopback_realtime_factor_nocodec": bare,
        "loopback_us_per_step": step_s / full * 1e6,
        "loopback_codec_us_per_step": (step_s / full - step_s / bare) * 1e6,
        "loopback_realtime_factor_sensor_estimator": full_s,
        "loopback_realtime_factor_nocodec_sensor_estimator": bare_s,
    }


def run_realtime_bench(duration_s: float = REALTIME_S) -> dict[str, float | int]:
    master, slave = os.openpty()
    tty.setraw(master)
    done = threading.Event()

    def drain() -> None:
        while not done.is_set():
            if select.select([master], [], [], 0.05)[0]:
                try:
                    os.read(master, 65536)
                except OSError:
                    return

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    plant = build_plant(seed=1)
    bridge = RealtimeBridge(plant, f"serial://{os.ttyname(slave)}?baud=921600",
                            status_interval_s=1e9)
    try:
        stats = bridge.run(duration_s)
    finally:
        done.set()
        reader.join(timeout=2)
        bridge.close()
        os.close(master)
        os.close(slave)
    return {
        "realtime_jitter_us_p50": stats.p50_us,
        "realtime_jitter_us_p99": stats.p99_us,
        "realtime_jitter_us_max": stats.max_us,
        "realtime_missed_deadlines": stats.missed_deadlines,
        "realtime_steps": stats.steps,
    }
