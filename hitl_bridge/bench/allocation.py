"""Benchmark of the WLS allocator: microseconds per warm-started solve through the shell.

The problems follow a mission-like profile at a 250 Hz allocation rate: hover (RW), forward
transition (q_bar rising to ~270 Pa), fixed-wing cruise, back transition and hover again, with
moment commands of a few N m (sinusoids plus seeded noise) and occasional large steps that
saturate the rotors or the servos. Each call is timed alone with ``time.perf_counter_ns``.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.allocation import (
    AllocationMode,
    AllocatorParams,
    WlsAllocator,
    wls_allocate,
)
from hitl_bridge.core.config import load
from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.params import VehicleParams
from hitl_bridge.core.paths import DEFAULT_VEHICLE, resolve_config

log = logging.getLogger(__name__)

_VEHICLE = resolve_config(DEFAULT_VEHICLE)


def mission_problems(
    n: int, dt_s: float, weight_n: float, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64], list[AllocationMode]]:
    """Successive allocation problems: efforts (n, 4) [N m x3, N], q_bar (n,) Pa, modes."""
    t_s = np.arange(n) * dt_s
    phase = np.arange(n) / n  # 0..1 over the run
    q_cruise_pa = 0.5 * 1.225 * 21.0**2  # 270 Pa at 21 m/s
    # RW 0-0.2, transition 0.2-0.3, FW 0.3-0.7, transition 0.7-0.8, RW 0.8-1
    ramp = np.clip((phase - 0.2) / 0.1, 0, 1) * np.clip((0.8 - phase) / 0.1, 0, 1)
    q_bar = q_cruise_pa * ramp
    modes = [AllocationMode.RW if r == 0.0 else AllocationMode.FW if r == 1.0
             else AllocationMode.TRANSITION for r in ramp]
    v = np.empty((n, 4))
    v[:, 0] = 2.0 * np.sin(2 * np.pi * 0.5 * t_s) + 0.3 * rng.standard_normal(n)
    v[:, 1] = 1.5 * np.sin(2 * np.pi * 0.3 * t_s + 1.0) + 0.3 * rng.standard_normal(n)
    v[:, 2] = 0.5 * np.sin(2 * np.pi * 0.2 * t_s + 2.0) + 0.1 * rng.standard_normal(n)
    v[:, 3] = weight_n * (1.0 - ramp) + 5.0 * rng.standard_normal(n) * (1.0 - ramp)
    # every ~2 s a 0.2 s burst of an unattainable command (saturation, anti-windup case)
    burst = (np.arange(n) % 500) < 50
    v[burst, :3] *= 15.0
    return v, q_bar, modes


def run(n: int = 20_000, dt_s: float = 0.004, seed: int = 1) -> dict[str, float | int]:
    """Figures: median/p99 us per solve (shell and kernel alone), iterations, limit hits."""
    vehicle = load(_VEHICLE, VehicleParams)
    rng = np.random.default_rng(seed)
    v, q_bar, modes = mission_problems(n, dt_s, vehicle.mass_kg * G0_M_S2, rng)
    alloc = WlsAllocator(vehicle, AllocatorParams(), dt_s)
    alloc.solve(v[0], float(q_bar[0]), modes[0])  # compile / load the numba cache
    alloc.reset()
    solve_ns = np.empty(n, dtype=np.int64)
    iterations = np.empty(n, dtype=np.int64)
    saturated = 0
    clock = time.perf_counter_ns
    for i in range(n):
        vi = v[i]
        qi = float(q_bar[i])
        mi = modes[i]
        t0 = clock()
        alloc.solve(vi, qi, mi)
        solve_ns[i] = clock() - t0
        iterations[i] = alloc.iterations
        saturated += alloc.saturated

    # The kernel alone on the same sequence (shows the shell's share).
    p = alloc._p
    u = np.zeros(7)
    ws = np.zeros(7, dtype=np.int64)
    w = np.zeros_like(alloc._w)
    u_d = np.zeros(7)
    kernel_ns = np.empty(n, dtype=np.int64)
    for i in range(n):
        vi = v[i]
        qi = float(q_bar[i])
        mv = modes[i].value
        t0 = clock()
        wls_allocate(p, qi, mv, vi, u_d, 100, u, ws, w)
        kernel_ns[i] = clock() - t0

    figures: dict[str, float | int] = {
        "allocator_solve_us_median": float(np.median(solve_ns)) / 1e3,
        "allocator_solve_us_p99": float(np.percentile(solve_ns, 99)) / 1e3,
        "allocator_kernel_us_median": float(np.median(kernel_ns)) / 1e3,
        "allocator_iterations_mean": float(iterations.mean()),
        "allocator_iterations_max": int(iterations.max()),
        "allocator_iteration_limit_hits": int(alloc.iteration_limit_hits),
        "allocator_saturated_fraction": saturated / n,
    }
    log.debug("allocator benchmark: %s", figures)
    return figures
