"""Battery and powertrain: power balance and charge counting against hand-computed values."""

import math

import numpy as np
from numpy.testing import assert_allclose

from hitl_bridge.core import config
from hitl_bridge.core.params import VehicleParams
from hitl_bridge.sim.battery import (
    _LIPO_OCV_V,
    Battery,
    motor_electrical_power_w,
    open_circuit_voltage,
)

VEHICLE = config.load("configs/vehicles/dual_system_hybrid.yaml", VehicleParams)


def test_motor_power_matches_dc_motor_equations() -> None:
    # KV 145 rpm/V -> 15.184 rad/s/V; hover rotor 367 rad/s carries Q = c_M w^2.
    kv = 145 * 2 * math.pi / 60
    w = 367.0
    q = 5.68e-6 * w**2
    current = q * kv + 1.5
    voltage = w / kv + current * 0.042
    assert_allclose(motor_electrical_power_w(w, q, kv, 0.042, 1.5), voltage * current, rtol=1e-12)
    # a stopped rotor draws nothing
    assert motor_electrical_power_w(0.0, 0.0, kv, 0.042, 1.5) == 0.0


def test_open_circuit_voltage_interpolates_the_table() -> None:
    table = _LIPO_OCV_V
    assert_allclose(open_circuit_voltage(1.0, table), 4.20, rtol=1e-12)
    assert_allclose(open_circuit_voltage(0.0, table), 3.27, rtol=1e-12)
    assert_allclose(open_circuit_voltage(0.525, table), 0.5 * (3.84 + 3.85), rtol=1e-12)


def test_hover_drain_sag_and_coulomb_count() -> None:
    bat = Battery(VEHICLE.battery, VEHICLE.powertrain)
    v_rest = bat.voltage_v
    assert_allclose(v_rest, 12 * 4.20 - 0.5 * 0.036, rtol=1e-9)
    w = np.array([367.0] * 4 + [0.0])
    q = 5.68e-6 * w**2
    dt = 0.004
    for _ in range(250 * 60):  # one minute of hover
        bat.step(w, q, dt)
    # power drawn = four motors / ESC efficiency; current = P / V + base load
    p_expected = 4 * motor_electrical_power_w(367.0, q[0], 145 * 2 * math.pi / 60, 0.042, 1.5)
    assert_allclose(bat.power_w, p_expected / 0.95, rtol=1e-12)
    # the terminal voltage sags by I R below the open-circuit voltage (fixed-point lag < 0.1 %)
    ocv = 12 * open_circuit_voltage(bat.state_of_charge, _LIPO_OCV_V)
    assert_allclose(bat.voltage_v, ocv - bat.current_a * 0.036, rtol=1e-3)
    # charge used: the integral of the current (constant within 0.5 % over the minute)
    assert_allclose(bat.consumed_mah, bat.current_a * 60 / 3.6, rtol=5e-3)
    # a 1.4 kW hover from a 16 Ah 12S pack: 25-35 min endurance
    endurance_min = VEHICLE.battery.capacity_mah / 1000 / bat.current_a * 60
    assert 25 < endurance_min < 35


def test_plant_drains_the_battery_with_its_rotors() -> None:
    from hitl_bridge.core.params import SimParams
    from hitl_bridge.sim.plant import NoSensors, Plant, StillAir
    from hitl_bridge.sim.trim import hover_trim

    sim = config.load("configs/sim/default.yaml", SimParams)
    plant = Plant(VEHICLE, sim, np.random.default_rng(0), wind_model=StillAir(),
                  sensor_suite=NoSensors())
    tp = hover_trim(plant.p, altitude_m=20.0)
    plant.reset(pos_ned_m=(0.0, 0.0, -20.0), rotor_rad_s=tp.x[13:18])
    from hitl_bridge.core.measurements import ActuatorInputs

    for _ in range(250 * 10):
        plant.step(ActuatorInputs(tp.inputs.copy()))
    w = plant.rotor_speeds_rad_s
    kv = 145 * 2 * math.pi / 60
    p_expected = sum(motor_electrical_power_w(float(wi), 5.68e-6 * wi**2, kv, 0.042, 1.5)
                     for wi in w) / 0.95
    # the hover draws what four motors at the trim speed need (~1.37 kW), for 10 s
    assert_allclose(plant.battery.power_w, p_expected, rtol=1e-9)
    assert_allclose(plant.battery.consumed_mah, plant.battery.current_a * 10 / 3.6, rtol=2e-3)
    # a reset recharges it
    plant.reset()
    assert plant.battery.consumed_mah == 0.0


def test_optional_voltage_limit_scales_the_rotor_top_speed() -> None:
    """powertrain.speed_reference_voltage_v: the commanded rotor speed scales with the pack's
    terminal voltage, capped at 1 (a full pack above the reference gains nothing). Off (the
    default, the paper's model): full throttle is k_m whatever the voltage."""
    import dataclasses

    from plant_fixtures import sim, vehicle

    from hitl_bridge.core.measurements import ActuatorInputs
    from hitl_bridge.model.layout import X_ROTOR
    from hitl_bridge.sim.plant import Plant

    v = vehicle()
    k_m = v.propulsion.lift_motor.k_m_rad_s
    full = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0])

    def top_speed(v_ref: float) -> tuple[float, float]:
        veh = dataclasses.replace(v, powertrain=dataclasses.replace(
            v.powertrain, speed_reference_voltage_v=v_ref))
        p = Plant(veh, sim(), np.random.default_rng(0))
        p.reset(pos_ned_m=(0.0, 0.0, -100.0))
        for _ in range(250):  # 1 s: 80 motor time constants
            p.step(ActuatorInputs(full))  # (the body climbs away: only the rotors matter)
        return float(p.x[X_ROTOR]), p.battery.voltage_v

    w_off, volts = top_speed(0.0)
    np.testing.assert_allclose(w_off, k_m, rtol=1e-9)  # settled to the command
    w_half, volts2 = top_speed(2.0 * volts)
    # the voltage sags a little differently with the slower rotors: compare with the ratio
    np.testing.assert_allclose(w_half, k_m * volts2 / (2.0 * volts), rtol=0.01)
    assert w_half < 0.6 * k_m  # about half: the pack sags less at the lower speed
    w_cap, _ = top_speed(0.5 * volts)  # the pack is above the reference: capped at k_m
    np.testing.assert_allclose(w_cap, k_m, rtol=1e-9)
