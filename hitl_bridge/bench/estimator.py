"""Benchmark of :meth:`Estimator.update` on a synthetic sensor stream at the default rates."""

from __future__ import annotations

import time

import numpy as np

from hitl_bridge.autopilot.estimation.estimator import Estimator, IdealEstimator
from hitl_bridge.core import config
from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.measurements import (
    AirspeedSample,
    BaroSample,
    GpsSample,
    GroundTruth,
    ImuSample,
    MagSample,
    SensorFrame,
)
from hitl_bridge.core.params import SimParams
from hitl_bridge.core.paths import DEFAULT_SIM, resolve_config

_SIM = resolve_config(DEFAULT_SIM)


def _frames(sim: SimParams, n: int) -> list[SensorFrame]:
    """Level vehicle at rest with noise; IMU every tick, mag 125 Hz, baro 50 Hz, GPS 10 Hz."""
    rng = np.random.default_rng(0)
    dt_us = sim.dt_us
    acc = np.array([0.0, 0.0, -G0_M_S2]) + 0.035 * rng.standard_normal((n, 3))
    gyro = 0.0025 * rng.standard_normal((n, 3))
    mag = np.array([0.21, 0.01, 0.43]) + 0.002 * rng.standard_normal((n, 3))
    frames = []
    for k in range(n):
        t = k * dt_us
        fr = SensorFrame(t, imu=ImuSample(t, acc[k], gyro[k]))
        if k % 2 == 0:
            fr.mag = MagSample(t, mag[k])
        if k % 5 == 0:
            fr.baro = BaroSample(t, 955.0, 12.0, sim.home.alt_msl_m + 0.1 * rng.standard_normal())
            fr.airspeed = AirspeedSample(t, 0.003 * abs(rng.standard_normal()))
        if k % 25 == 0 and k >= 25:
            fr.gps = GpsSample(t - 25 * dt_us, sim.home.lat_deg, sim.home.lon_deg,
                               sim.home.alt_msl_m, 0.05 * rng.standard_normal(3), 0.9, 1.5, 3, 12)
        frames.append(fr)
    return frames


def run() -> dict[str, float | int]:
    """estimator_update_us: mean wall time of one update() over 20 s of 250 Hz frames;
    estimator_update_gps_tick_us: mean over the ticks that carry a GPS fix (delayed fusion);
    ideal_estimator_update_us: IdealEstimator.update_truth."""
    sim = config.load(_SIM, SimParams)
    frames = _frames(sim, 5000)
    est = Estimator(sim)
    for fr in frames[:500]:  # JIT compile / warm caches
        est.update(fr)
    best = float("inf")
    gps_times: list[float] = []
    for _ in range(3):
        est.reset()
        t0 = time.perf_counter()
        for fr in frames:
            est.update(fr)
        best = min(best, (time.perf_counter() - t0) / len(frames))
    est.reset()
    for fr in frames:
        if fr.gps is not None:
            t0 = time.perf_counter()
            est.update(fr)
            gps_times.append(time.perf_counter() - t0)
        else:
            est.update(fr)
    z3 = np.zeros(3)
    truth = GroundTruth(0, z3.copy(), z3.copy(), np.array([1.0, 0.0, 0.0, 0.0]), z3.copy(),
                        np.array([0.0, 0.0, -G0_M_S2]), 0.0, 0.0, 0.0, z3.copy(), 0.0, 0.0, 0.0,
                        0.0, True)
    ideal = IdealEstimator(sim)
    ideal.update_truth(truth)
    n_ideal = 20000
    t0 = time.perf_counter()
    for _ in range(n_ideal):
        ideal.update_truth(truth)
    t_ideal = (time.perf_counter() - t0) / n_ideal
    return {
        "estimator_update_us": best * 1e6,
        "estimator_update_gps_tick_us": float(np.mean(gps_times)) * 1e6,
        "ideal_estimator_update_us": t_ideal * 1e6,
    }
