"""Plant dynamics: trim points, accelerometer truth, energy, quaternion norm, input checks."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from plant_fixtures import plant

from hitl_bridge.core.constants import G0_M_S2 as G_M_S2
from hitl_bridge.core.measurements import ActuatorInputError, ActuatorInputs
from hitl_bridge.core.rotations import quat_to_rotmat
from hitl_bridge.model.layout import (
    N_OUT,
    N_STATE,
    P_AERO_ON,
    P_GROUND_ON,
    P_J,
    P_PROP_ON,
    X_OMEGA,
    X_POS,
    X_Q,
    X_VEL,
    zero_wind,
)
from hitl_bridge.sim.plant import air_density, derivatives
from hitl_bridge.sim.rigid_body import mechanical_energy_j
from hitl_bridge.sim.trim import cruise_trim, hover_trim


def _xdot(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    out, xdot = np.zeros(N_OUT), np.zeros(N_STATE)
    derivatives(x, zero_wind(), air_density(x, p, out), p, xdot, out)
    return xdot


def test_hover_trim_gives_zero_acceleration_and_thrust_equals_weight() -> None:
    pl = plant()
    trim = hover_trim(pl.p)
    xdot = _xdot(trim.x, pl.p)
    # 1e-9: the solver's tolerance is 1e-12; anything larger is a modelling error
    assert np.all(np.abs(xdot[X_VEL:X_VEL + 3]) < 1e-9)
    assert np.all(np.abs(xdot[X_OMEGA:X_OMEGA + 3]) < 1e-9)
    assert_allclose(trim.inputs[:4], trim.inputs[0], rtol=1e-9)  # symmetric vehicle
    pl.reset(pos_ned_m=trim.x[:3], rotor_rad_s=trim.x[13:18])
    assert_allclose(pl.thrusts_n[:4].sum(), pl.vehicle.mass_kg * G_M_S2, rtol=1e-9)
    # held at trim for 2 s it stays put (the motor lag is already at steady state)
    u = ActuatorInputs(trim.inputs.copy())
    for _ in range(500):
        pl.step(u)
    assert_allclose(pl.x[X_POS:X_POS + 3], trim.x[:3], atol=1e-6)


def test_accelerometer_truth_at_rest_and_in_free_fall() -> None:
    pl = plant()
    pl.reset(on_ground=True)
    u = ActuatorInputs.zeros()
    for _ in range(250):
        pl.step(u)
    # at rest the ground carries the weight: specific force = -g along z_b
    assert_allclose(pl.specific_force_frd_m_s2, [0.0, 0.0, -G_M_S2], atol=1e-9)
    assert_allclose(pl.truth().accel_frd_m_s2, [0.0, 0.0, -G_M_S2], atol=1e-9)
    assert pl.truth().on_ground
    pl.reset(pos_ned_m=[0.0, 0.0, -100.0], euler_rad=[0.3, -0.2, 1.0])
    pl.step(u)
    # after 4 ms of free fall only the drag of ~0.04 m/s acts: ~1e-4 m/s^2
    assert np.linalg.norm(pl.specific_force_frd_m_s2) < 1e-3
    pl.p[P_AERO_ON] = 0.0
    for _ in range(100):
        pl.step(u)
    assert_allclose(pl.specific_force_frd_m_s2, 0.0, atol=1e-12)
    assert not pl.truth().on_ground


def test_energy_conserved_and_quaternion_unit_while_tumbling() -> None:
    pl = plant()
    pl.p[P_AERO_ON] = pl.p[P_PROP_ON] = pl.p[P_GROUND_ON] = 0.0
    # tumbling about all axes: the Jxz coupling moves energy between roll and yaw
    pl.reset(pos_ned_m=[0.0, 0.0, -1000.0], euler_rad=[0.2, 0.1, 0.0],
             vel_b_m_s=[10.0, -2.0, 3.0], omega_frd_rad_s=[2.0, -1.5, 3.0])
    e0 = mechanical_energy_j(pl.x, pl.p)
    h0 = _angular_momentum_ned(pl.x, pl.p)
    u = ActuatorInputs.zeros()
    worst_norm = 0.0
    for _ in range(2500):  # 10 s
        pl.step(u)
        worst_norm = max(worst_norm, abs(float(np.linalg.norm(pl.x[X_Q:X_Q + 4])) - 1.0))
    # RK4 at 4 ms with |omega| ~ 4 rad/s: local error ~ (omega dt)^5 ~ 1e-11 per step
    assert_allclose(mechanical_energy_j(pl.x, pl.p), e0, rtol=1e-6)
    assert worst_norm < 1e-12
    # no moments: the angular momentum R J omega in NED is conserved (same RK4 error budget)
    assert_allclose(_angular_momentum_ned(pl.x, pl.p), h0, rtol=1e-6)


def _angular_momentum_ned(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    j = p[P_J:P_J + 9].reshape(3, 3)
    return np.asarray(quat_to_rotmat(x[X_Q:X_Q + 4]) @ j @ x[X_OMEGA:X_OMEGA + 3])


def test_cruise_trim_holds_level_flight_open_loop() -> None:
    pl = plant()
    trim = cruise_trim(pl.p, 21.0)
    assert np.all(np.abs(trim.residual) < 1e-9)
    assert trim.inputs[:4].max() == 0.0  # lift rotors off
    pl.reset(pos_ned_m=trim.x[:3], euler_rad=[0.0, trim.alpha_rad, 0.0],
             vel_b_m_s=trim.x[3:6], rotor_rad_s=trim.x[13:18], surfaces_rad=trim.x[18:21])
    u = ActuatorInputs(trim.inputs.copy())
    for _ in range(750):  # 3 s
        pl.step(u)
    t = pl.truth()
    # The trim is exact to 1e-10 m/s^2; open loop, only integration error and the slow
    # altitude dependence of density (lapse rate) excite the phugoid. 1 m / 0.5 m/s are
    # what an altitude / airspeed hold would call "holding"; 3 s is a fifth of the phugoid.
    assert abs(t.pos_ned_m[2] - trim.x[X_POS + 2]) < 1.0
    assert abs(t.airspeed_m_s - 21.0) < 0.5
    assert_allclose(t.pos_ned_m[0], 63.0, atol=1.5)  # 21 m/s for 3 s


def test_invalid_input_raises_and_leaves_state_unchanged() -> None:
    pl = plant()
    pl.reset(pos_ned_m=[0.0, 0.0, -10.0], vel_b_m_s=[5.0, 0.0, 0.0])
    pl.step(ActuatorInputs(np.array([0.5, 0.5, 0.5, 0.5, 0.2, 0.0, 0.0, 0.0])))
    x0, out0, tick0 = pl.x.copy(), pl.outputs.copy(), pl.tick
    lim = np.radians(pl.vehicle.surfaces.aileron.max_deflection_deg)
    bad_cases = [(0, np.nan), (2, 1.0001), (4, -1e-9), (3, np.inf), (5, lim * 1.001),
                 (6, -np.inf), (7, np.nan)]
    for index, value in bad_cases:
        vals = np.array([0.5, 0.5, 0.5, 0.5, 0.2, 0.0, 0.0, 0.0])
        vals[index] = value
        with pytest.raises(ActuatorInputError) as err:
            pl.step(ActuatorInputs(vals))
        assert err.value.index == index
        np.testing.assert_array_equal(pl.x, x0)
        np.testing.assert_array_equal(pl.outputs, out0)
        assert pl.tick == tick0
    ok = np.array([1.0, 0.0, 1.0, 0.0, 1.0, lim, -lim, lim])  # the limits themselves are valid
    pl.step(ActuatorInputs(ok))
    assert pl.tick == tick0 + 1


def test_surfaces_are_rate_and_position_limited() -> None:
    pl = plant()
    pl.reset(pos_ned_m=[0.0, 0.0, -10.0])
    lim = np.radians(20.0)
    rate = np.radians(300.0)
    u = ActuatorInputs(np.array([0, 0, 0, 0, 0, lim, -lim, lim]))
    pl.step(u)
    # one step moves by at most rate * dt
    assert_allclose(pl.surfaces_rad, [rate * 0.004, -rate * 0.004, rate * 0.004], rtol=1e-12)
    for _ in range(100):
        pl.step(u)
    assert_allclose(pl.surfaces_rad, [lim, -lim, lim], rtol=1e-12)


def test_substeps_agree_with_single_step() -> None:
    a, b = plant(), plant(substeps=4)
    for pl in (a, b):
        pl.reset(pos_ned_m=[0, 0, -50.0], vel_b_m_s=[20.0, 0, 1.0], omega_frd_rad_s=[0.5, 0.2, 0])
        u = ActuatorInputs(np.array([0.3, 0.3, 0.3, 0.3, 0.4, 0.05, 0.02, -0.03]))
        for _ in range(250):
            pl.step(u)
    # both are 4th order; 1e-6 m after 1 s says the 250 Hz step is converged for this motion
    assert_allclose(a.x[X_POS:X_POS + 3], b.x[X_POS:X_POS + 3], atol=1e-6)
