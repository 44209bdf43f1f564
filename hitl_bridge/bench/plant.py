"""Benchmark ``plant_step_us``: median wall time of one full 250 Hz physics step — wind model
(Dryden on), RK4 of rigid body + propulsion + aerodynamics + ground, ground truth and sensor
sampling — in a hover at trim.

``plant_kernel_us`` is :meth:`Plant.step` alone (wind, physics, battery; no sensors),
``plant_physics_kernel_us`` the compiled physics kernel :func:`step_kernel` alone, called
with the plant's own arrays (its dispatch included), ``plant_wrapper_ratio`` the first over
the second: what the Python shell around the compiled physics costs, and what the wind and
battery models compute beside it, which are in :meth:`Plant.step`'s compiled call too.
``plant_tick_kernel_us`` is that call alone, :func:`~hitl_bridge.sim.plant.plant_tick` (wind,
physics, battery) with the plant's own arrays (its dispatch of 17 arguments included), and
``plant_wrapper_ratio_tick`` = ``plant_kernel_us`` / ``plant_tick_kernel_us``: the Python shell
alone. ``plant_sensors_us``:
``plant_step_us`` - ``plant_kernel_us``, what :meth:`Plant.sample_sensors` adds per tick (truth
snapshot, IMU, magnetometer, barometer, airspeed, GPS at their rates).
"""

from __future__ import annotations

import time

import numpy as np

from hitl_bridge.core import config
from hitl_bridge.core.measurements import ActuatorInputs
from hitl_bridge.core.params import SimParams, VehicleParams
from hitl_bridge.model.layout import X_ROTOR
from hitl_bridge.sim.demo import DEFAULT_SIM, DEFAULT_VEHICLE
from hitl_bridge.sim.plant import Plant, plant_tick, step_kernel
from hitl_bridge.sim.trim import hover_trim
from hitl_bridge.sim.wind import WindModel


def run(batches: int = 21, steps_per_batch: int = 1000) -> dict[str, float | int]:
    """Figures: plant_step_us (median over batches of the mean per step), plant_step_us_min,
    plant_kernel_us (plant.step alone, no sensors), plant_physics_kernel_us,
    plant_wrapper_ratio, plant_tick_kernel_us, plant_wrapper_ratio_tick, plant_sensors_us
    (see the module doc)."""
    vehicle = config.load(DEFAULT_VEHICLE, VehicleParams)
    sim = config.replace_path(config.load(DEFAULT_SIM, SimParams), "wind.dryden.enabled", True)
    plant = Plant(vehicle, sim, np.random.default_rng(0))
    trim = hover_trim(plant.p, altitude_m=20.0)
    u = ActuatorInputs(trim.inputs.copy())

    def reset() -> None:
        plant.reset(pos_ned_m=trim.x[:3], rotor_rad_s=trim.x[X_ROTOR:X_ROTOR + 5])

    reset()
    for _ in range(200):  # warm up (JIT caches, block noise buffers)
        plant.sample_sensors()  # Figure 2 order: sample this tick, then step
        plant.step(u)
    full = []
    for _ in range(batches):
        reset()
        t0 = time.perf_counter()
        for _ in range(steps_per_batch):
            plant.sample_sensors()
            plant.step(u)
        full.append((time.perf_counter() - t0) / steps_per_batch * 1e6)
    kernel = []
    for _ in range(batches):
        reset()
        t0 = time.perf_counter()
        for _ in range(steps_per_batch):
            plant.step(u)
        kernel.append((time.perf_counter() - t0) / steps_per_batch * 1e6)
    physics = []
    for _ in range(batches):
        reset()
        x, vals, wind, p = plant.x, u.values, plant.wind_vector.copy(), plant.p
        ws, out, dt_s, n_sub = plant._ws, plant.outputs, plant.dt_s, plant.substeps
        t0 = time.perf_counter()
        for _ in range(steps_per_batch):
            step_kernel(x, vals, wind, p, dt_s, n_sub, ws, out, 1.0)
        physics.append((time.perf_counter() - t0) / steps_per_batch * 1e6)
    tick = []
    for _ in range(batches):
        reset()
        wind_model = plant._wind
        assert isinstance(wind_model, WindModel)  # the default: what Plant.step compiles
        w_state, w_p, w_noise, w_k, w_out = wind_model.kernel_step_args()
        b_pb, b_st = plant.battery.arrays()
        x, vals, p, dt_s, n_sub = plant.x, u.values, plant.p, plant.dt_s, plant.substeps
        ws_flat, c_m, v_ref = plant._ws_flat, plant._c_m, plant._speed_reference_v
        out = plant.outputs
        t0 = time.perf_counter()
        for k in range(steps_per_batch):
            # the noise row stays the first of its block: the wind model is not advanced
            plant_tick(x, vals, p, dt_s, n_sub, ws_flat, out, w_state, w_p, w_noise, w_k, 4000 * k,
                       w_out, b_pb, b_st, c_m, v_ref)
        tick.append((time.perf_counter() - t0) / steps_per_batch * 1e6)
    step_us = float(np.median(kernel))
    physics_us = float(np.median(physics))
    tick_us = float(np.median(tick))
    return {
        "plant_step_us": float(np.median(full)),
        "plant_step_us_min": float(np.min(full)),
        "plant_kernel_us": step_us,
        "plant_physics_kernel_us": physics_us,
        "plant_wrapper_ratio": step_us / physics_us,
        "plant_tick_kernel_us": tick_us,
        "plant_wrapper_ratio_tick": step_us / tick_us,
        "plant_sensors_us": float(np.median(full)) - step_us,
    }
