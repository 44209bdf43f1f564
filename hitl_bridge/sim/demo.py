"""``hitl-bridge plant-demo``: three short open-loop runs of the plant and a readable report.

1. Drop from 20 m, unpowered, onto the ground; rest 3 s.  Aerodynamics are off in this phase:
   the statically stable airframe, dropped flat, pitches nose-down into a vertical dive within
   ~1.5 s (C_mα α at α = 90°) and would hit nose-first, and the contact model knows only the
   landing gear.  The phase shows the gear: impact, peak compression, resting compression.
2. Hover at the hover trim for 5 s at 10 m.
3. Cruise open loop at the 21 m/s cruise trim for 5 s at 50 m.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from hitl_bridge.core import config, paths
from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.measurements import ActuatorInputs
from hitl_bridge.core.params import SimParams, VehicleParams
from hitl_bridge.core.paths import resolve_config
from hitl_bridge.model.layout import P_AERO_ON, X_POS, X_ROTOR, X_SURF, X_VEL
from hitl_bridge.sim.plant import Plant
from hitl_bridge.sim.trim import cruise_trim, hover_trim

DEFAULT_VEHICLE = resolve_config(paths.DEFAULT_VEHICLE)
DEFAULT_SIM = resolve_config(paths.DEFAULT_SIM)


def _drop(plant: Plant) -> list[str]:
    v = plant.vehicle
    gear_z = max(p[2] for p in v.ground.contact_points_frd_m)
    plant.p[P_AERO_ON] = 0.0
    plant.reset(pos_ned_m=(0.0, 0.0, -20.0 - gear_z))
    u = ActuatorInputs.zeros()
    impact_t = impact_v = peak_a = peak_pen = 0.0
    touched = False
    n = int(5.0 * plant.sim.physics_rate_hz)
    for _ in range(n):
        before = float(plant.truth().vel_ned_m_s[2])  # last airborne speed, before the gear acts
        plant.sample_sensors()  # Figure 2 order: sample this tick, then step
        plant.step(u)
        if plant.on_ground and not touched:
            touched = True
            impact_t = plant.time_us * 1e-6
            impact_v = before
        if touched:
            peak_a = max(peak_a, float(np.linalg.norm(plant.specific_force_frd_m_s2)))
            peak_pen = max(peak_pen, plant.ground_penetration_m)
    plant.p[P_AERO_ON] = 1.0
    static = v.mass_kg * G0_M_S2 / (len(v.ground.contact_points_frd_m)
                                    * v.ground.stiffness_n_per_m)
    acc = plant.specific_force_frd_m_s2
    return [
        "1. drop from 20 m, unpowered (aerodynamics off: gear-first)",
        f"   impact at t = {impact_t:.3f} s, {impact_v:.2f} m/s down "
        f"(vacuum: {math.sqrt(2 * G0_M_S2 * 20.0):.2f} m/s)",
        f"   peak specific force {peak_a:.0f} m/s^2 ({peak_a / G0_M_S2:.0f} g), "
        f"peak gear compression {peak_pen * 1000:.0f} mm (gear length {gear_z * 1000:.0f} mm)",
        f"   at rest after {5.0 - impact_t:.1f} s: compression "
        f"{plant.ground_penetration_m * 1000:.3f} mm (m g / (n k) = {static * 1000:.3f} mm), speed "
        f"{np.linalg.norm(plant.x[X_VEL:X_VEL + 3]):.1e} m/s, "
        f"accel [{acc[0]:.3f}, {acc[1]:.3f}, {acc[2]:.3f}] m/s^2",
    ]


def _hover(plant: Plant) -> list[str]:
    trim = hover_trim(plant.p, altitude_m=10.0)
    plant.reset(pos_ned_m=trim.x[:3], rotor_rad_s=trim.x[X_ROTOR:X_ROTOR + 5])
    u = ActuatorInputs(trim.inputs.copy())
    max_speed = max_acc_err = 0.0
    for _ in range(int(5.0 * plant.sim.physics_rate_hz)):
        plant.sample_sensors()  # Figure 2 order: sample this tick, then step
        plant.step(u)
        max_speed = max(max_speed, float(np.linalg.norm(plant.x[X_VEL:X_VEL + 3])))
        err = plant.specific_force_frd_m_s2 - np.array([0.0, 0.0, -G0_M_S2])
        max_acc_err = max(max_acc_err, float(np.linalg.norm(err)))
    return [
        f"2. hover trim for 5 s at 10 m: throttle {trim.inputs[0]:.4f} on each lift rotor "
        f"({plant.rotor_speeds_rad_s[0]:.1f} rad/s, {plant.thrusts_n[0]:.2f} N each)",
        f"   altitude {-plant.x[X_POS + 2]:.6f} m, max speed {max_speed:.1e} m/s, "
        f"max |accel - [0, 0, -g]| {max_acc_err:.1e} m/s^2",
    ]


def _cruise(plant: Plant) -> list[str]:
    trim = cruise_trim(plant.p, 21.0, altitude_m=50.0)
    plant.reset(pos_ned_m=trim.x[:3], euler_rad=(0.0, trim.alpha_rad, 0.0),
                vel_b_m_s=trim.x[X_VEL:X_VEL + 3], rotor_rad_s=trim.x[X_ROTOR:X_ROTOR + 5],
                surfaces_rad=trim.x[X_SURF:X_SURF + 3])
    u = ActuatorInputs(trim.inputs.copy())
    va_min, va_max, h_min, h_max = math.inf, -math.inf, math.inf, -math.inf
    for _ in range(int(5.0 * plant.sim.physics_rate_hz)):
        plant.sample_sensors()  # Figure 2 order: sample this tick, then step
        plant.step(u)
        t = plant.truth()
        va_min, va_max = min(va_min, t.airspeed_m_s), max(va_max, t.airspeed_m_s)
        h = -float(t.pos_ned_m[2])
        h_min, h_max = min(h_min, h), max(h_max, h)
    t = plant.truth()
    eul = np.degrees(plant.euler_rad())
    return [
        f"3. cruise trim at 21 m/s for 5 s (open loop): alpha = pitch "
        f"{math.degrees(trim.alpha_rad):.2f} deg, delta_e "
        f"{math.degrees(trim.delta_e_rad):.2f} deg, delta_a "
        f"{math.degrees(trim.delta_a_rad):.3f} deg, pusher throttle {trim.inputs[4]:.3f} "
        f"({plant.thrusts_n[4]:.2f} N)",
        f"   flew {t.pos_ned_m[0]:.1f} m north; altitude {h_min:.3f}..{h_max:.3f} m (start 50), "
        f"airspeed {va_min:.3f}..{va_max:.3f} m/s, final roll/pitch/yaw "
        f"{eul[0]:.2f}/{eul[1]:.2f}/{eul[2]:.2f} deg",
    ]


def run(vehicle_path: str | Path = DEFAULT_VEHICLE, sim_path: str | Path = DEFAULT_SIM,
        seed: int = 0) -> list[str]:
    """Run the three phases; return the report's lines. Raises ConfigError for bad files."""
    vehicle = config.load(vehicle_path, VehicleParams)
    sim = config.load(sim_path, SimParams)
    t0 = time.perf_counter()
    plant = Plant(vehicle, sim, np.random.default_rng(seed))
    lines = [f"plant-demo: {vehicle.name}, {vehicle.mass_kg:g} kg, physics "
             f"{sim.physics_rate_hz} Hz"]
    t1 = time.perf_counter()
    lines += _drop(plant)
    lines += _hover(plant)
    lines += _cruise(plant)
    t2 = time.perf_counter()
    steps = 15 * sim.physics_rate_hz
    lines.append(f"{steps} steps (15 s simulated) in {t2 - t1:.2f} s wall "
                 f"({(t2 - t1) / steps * 1e6:.1f} us/step incl. trim solves), setup "
                 f"{t1 - t0:.2f} s")
    return lines
