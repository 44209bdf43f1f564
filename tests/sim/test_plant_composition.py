"""The plant composed with the real WindModel and SensorSuite (hitl_bridge.sim.wind/sensors)."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from plant_fixtures import sim, vehicle

from hitl_bridge.core import config
from hitl_bridge.core.constants import G0_M_S2 as G_M_S2
from hitl_bridge.core.measurements import ActuatorInputError, ActuatorInputs
from hitl_bridge.model.layout import N_OUT, N_STATE, P_J, W_MOMENT, X_OMEGA, X_ROTOR
from hitl_bridge.sim.plant import Plant, air_density, derivatives
from hitl_bridge.sim.trim import hover_trim
from hitl_bridge.sim.wind import WindModel


def _turbulent_hover(seed: int) -> np.ndarray:
    s = config.replace_path(sim(), "wind.dryden.enabled", True)
    pl = Plant(vehicle(), s, np.random.default_rng(seed))
    trim = hover_trim(pl.p, altitude_m=20.0)
    pl.reset(pos_ned_m=trim.x[:3], rotor_rad_s=trim.x[X_ROTOR:X_ROTOR + 5])
    u = ActuatorInputs(trim.inputs.copy())
    for _ in range(500):
        pl.sample_sensors()
        pl.step(u)
    return pl.x.copy()


def test_same_seed_same_run_bit_for_bit_and_turbulence_moves_the_vehicle() -> None:
    a, b, c = _turbulent_hover(7), _turbulent_hover(7), _turbulent_hover(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.linalg.norm(a[X_OMEGA:X_OMEGA + 3]) > 0.0  # the Dryden rates reached the body


def test_imu_at_rest_reads_minus_g_within_noise() -> None:
    pl = Plant(vehicle(), sim(), np.random.default_rng(1))
    pl.reset(on_ground=True)
    acc = []
    u = ActuatorInputs.zeros()
    for _ in range(500):
        frame = pl.sample_sensors()
        if frame.imu is not None:
            acc.append(frame.imu.accel_frd_m_s2)
        pl.step(u)
    mean = np.mean(acc, axis=0)
    # noise 0.035 m/s^2 over 500 samples -> 0.0016 standard error; the initial bias has std
    # 0.02 m/s^2 per axis: 0.1 m/s^2 is 5 sigma of both together
    assert_allclose(mean, [0.0, 0.0, -G_M_S2], atol=0.1)


def test_disturbance_moment_enters_the_angular_dynamics() -> None:
    s = config.replace_path(sim(), "wind.disturbance_moment.enabled", True)
    pl = Plant(vehicle(), s, np.random.default_rng(2))
    trim = hover_trim(pl.p, altitude_m=20.0)
    pl.reset(pos_ned_m=trim.x[:3], rotor_rad_s=trim.x[X_ROTOR:X_ROTOR + 5])
    pl.step(ActuatorInputs(trim.inputs.copy()))
    md = pl.wind_vector[W_MOMENT:W_MOMENT + 3]
    assert np.linalg.norm(md) > 0.1  # the paper's M_d(0) = [0.7, 1.1, 0.7] N m
    out, xdot = np.zeros(N_OUT), np.zeros(N_STATE)
    derivatives(trim.x, pl.wind_vector, air_density(trim.x, pl.p, out), pl.p, xdot, out)
    j = pl.p[P_J:P_J + 9].reshape(3, 3)
    # at the hover trim all other moments vanish: J omega_dot = M_d (1e-9: trim residual)
    assert_allclose(j @ xdot[X_OMEGA:X_OMEGA + 3], md, atol=1e-9)


class _ShellWind(WindModel):
    """The default wind model under another type: the plant steps it through its Python
    shell (:meth:`WindModel.step`) instead of the fused compiled tick."""


def test_the_fused_compiled_tick_equals_the_python_shell_bit_for_bit() -> None:
    """Plant.step runs as one compiled call (plant_tick) for the default wind model and no
    faults; the Python shell (wind step, voltage scale, physics, battery as four calls) is the
    reference. 3,000 ticks (noise blocks of 1,024 redrawn twice) of a turbulent, gusty hover
    with moving inputs and a sagging battery must agree to the last bit in every state,
    output, wind and battery value."""
    s = config.replace_path(sim(), "wind.dryden.enabled", True)
    s = config.replace_path(s, "wind.gust.enabled", True)
    # a pack at 30 % below the voltage k_m was measured at: the rotors' top speed scales
    v = config.replace_path(vehicle(), "powertrain.speed_reference_voltage_v", 50.4)
    v = config.replace_path(v, "battery.initial_state_of_charge", 0.3)
    fast = Plant(v, s, np.random.default_rng(11))
    wind_rng = np.random.default_rng(11).spawn(2)[0]  # the child the plant gives its wind
    shell = Plant(v, s, np.random.default_rng(11),
                  wind_model=_ShellWind(s.wind, s.physics_rate_hz, wind_rng))
    trim = hover_trim(fast.p, altitude_m=20.0)
    for pl in (fast, shell):
        pl.reset(pos_ned_m=trim.x[:3], rotor_rad_s=trim.x[X_ROTOR:X_ROTOR + 5])
    for k in range(3000):
        vals = trim.inputs.copy()
        vals[0:4] = np.clip(vals[0:4] + 0.05 * np.sin(0.01 * k + np.arange(4)), 0.0, 1.0)
        vals[5:8] = 0.05 * np.sin(0.02 * k)
        for pl in (fast, shell):
            pl.step(ActuatorInputs(vals))
    assert fast.x.tobytes() == shell.x.tobytes()
    assert fast.outputs.tobytes() == shell.outputs.tobytes()
    assert fast.wind_vector.tobytes() == shell.wind_vector.tobytes()
    assert fast.battery.voltage_v == shell.battery.voltage_v < 50.4  # the scale was < 1
    assert fast.battery.consumed_mah == shell.battery.consumed_mah > 0.0
    assert np.linalg.norm(fast.wind_vector[0:3]) > 0.0  # the wind did act


def test_the_fused_tick_refuses_a_bad_input_before_any_state_changes() -> None:
    pl = Plant(vehicle(), sim(), np.random.default_rng(3))
    trim = hover_trim(pl.p, altitude_m=20.0)
    pl.reset(pos_ned_m=trim.x[:3], rotor_rad_s=trim.x[X_ROTOR:X_ROTOR + 5])
    pl.step(ActuatorInputs(trim.inputs.copy()))
    before = (pl.x.tobytes(), pl.outputs.tobytes(), pl.tick, pl.battery.consumed_mah)
    bad = trim.inputs.copy()
    bad[6] = math.nan
    with pytest.raises(ActuatorInputError):
        pl.step(ActuatorInputs(bad))
    assert (pl.x.tobytes(), pl.outputs.tobytes(), pl.tick, pl.battery.consumed_mah) == before
