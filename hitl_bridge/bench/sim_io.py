"""Benchmarks of the wind model and the sensor suite (registered in :mod:`hitl_bridge.bench`)."""

from __future__ import annotations

import time

import numpy as np

from hitl_bridge.core import paths
from hitl_bridge.core.config import load
from hitl_bridge.core.measurements import GroundTruth
from hitl_bridge.core.params import (
    CoefficientUncertainty,
    DisturbanceMoment,
    Dryden,
    Gust,
    SimParams,
    Wind,
)
from hitl_bridge.core.paths import resolve_config
from hitl_bridge.sim.sensors import SensorSuite
from hitl_bridge.sim.wind import WindModel

DEFAULT_SIM = resolve_config(paths.DEFAULT_SIM)


def _truth(sim: SimParams) -> GroundTruth:
    return GroundTruth(
        time_us=0, pos_ned_m=np.array([10.0, -5.0, -30.0]), vel_ned_m_s=np.array([15.0, 1.0, 0.0]),
        q_wxyz=np.array([0.99, 0.01, 0.05, 0.1]) / np.linalg.norm([0.99, 0.01, 0.05, 0.1]),
        omega_frd_rad_s=np.array([0.01, -0.02, 0.03]), accel_frd_m_s2=np.array([0.1, 0.0, -9.8]),
        lat_deg=sim.home.lat_deg, lon_deg=sim.home.lon_deg, alt_msl_m=sim.home.alt_msl_m + 30.0,
        air_vel_frd_m_s=np.array([15.0, 0.5, 0.2]), airspeed_m_s=15.0, indicated_airspeed_m_s=15.0,
        alpha_rad=0.01, beta_rad=0.03, on_ground=False)


def bench_sensors(n_ticks: int = 100_000) -> dict[str, float | int]:
    """Average µs per physics tick of ``SensorSuite.sample`` with the default config."""
    sim = load(DEFAULT_SIM, SimParams)
    suite = SensorSuite(sim, np.random.default_rng(0))
    truth = _truth(sim)
    for tick in range(2000):  # JIT warm-up
        suite.sample(truth, tick)
    t0 = time.perf_counter()
    for tick in range(2000, 2000 + n_ticks):
        suite.sample(truth, tick)
    per_tick = (time.perf_counter() - t0) / n_ticks * 1e6
    return {"sensors_sample_us_per_tick": per_tick,
            "sensors_physics_rate_hz": sim.physics_rate_hz}


def bench_wind(n_steps: int = 100_000) -> dict[str, float | int]:
    """µs per ``WindModel.step`` with Dryden, gust, M_d and coefficient scale all enabled."""
    wind = Wind(dryden=Dryden(enabled=True), gust=Gust(enabled=True),
                disturbance_moment=DisturbanceMoment(enabled=True),
                coefficient_uncertainty=CoefficientUncertainty(enabled=True))
    model = WindModel(wind, 250, np.random.default_rng(0))
    for k in range(2000):
        model.step(k * 4000, 20.0, 50.0, 20.0)
    t0 = time.perf_counter()
    for k in range(2000, 2000 + n_steps):
        model.step(k * 4000, 20.0, 50.0, 20.0)
    return {"wind_step_us": (time.perf_counter() - t0) / n_steps * 1e6}
