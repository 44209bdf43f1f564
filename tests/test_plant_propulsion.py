"""Rotor forces, moments (MODEL.md's sign table via r x F and PX4's KM) and the motor lag."""

import math

import numpy as np
from numpy.testing import assert_allclose
from plant_fixtures import sim, vehicle

from hitl_bridge.sim.layout import P_ROTOR, R_CM, R_CT, R_STRIDE, X_ROTOR, pack_params
from hitl_bridge.sim.propulsion import motor_update, propulsion_forces


def _p() -> np.ndarray:
    return pack_params(vehicle(), sim(), 0.004)


def test_each_rotor_moment_matches_model_sign_table() -> None:
    p = _p()
    a = 0.5  # rotors at (+-0.5, +-0.5, 0) m
    k = p[P_ROTOR + R_CM] / p[P_ROTOR + R_CT]
    # MODEL.md: M_x = a(-T1 + T2 + T3 - T4), M_y = a(T1 - T2 + T3 - T4), M_z = k(T1 + T2 - T3 - T4)
    sx, sy, sz = (-1, 1, 1, -1), (1, -1, 1, -1), (1, 1, -1, -1)
    for i in range(4):
        w = np.zeros(5)
        w[i] = 400.0
        f, m, t = np.zeros(3), np.zeros(3), np.zeros(5)
        propulsion_forces(w, p, f, m, t)
        thrust = p[P_ROTOR + i * R_STRIDE + R_CT] * 400.0**2
        # 1e-12 relative: exact products of the same numbers
        assert_allclose(t[i], thrust, rtol=1e-12)
        assert_allclose(f, [0.0, 0.0, -thrust], rtol=1e-12)
        assert_allclose(m, [sx[i] * a * thrust, sy[i] * a * thrust, sz[i] * k * thrust],
                        rtol=1e-12, atol=1e-12)


def test_ccw_lift_rotor_yaws_body_positive_and_pusher_pushes_forward() -> None:
    p = _p()
    f, m, t = np.zeros(3), np.zeros(3), np.zeros(5)
    propulsion_forces(np.array([300.0, 0, 0, 0, 0]), p, f, m, t)
    assert m[2] > 0.0  # rotor 1 is CCW from above -> +z_b reaction (PX4 KM > 0)
    propulsion_forces(np.array([0, 0, 0, 0, 300.0]), p, f, m, t)
    thrust = p[P_ROTOR + 4 * R_STRIDE + R_CT] * 300.0**2
    q = p[P_ROTOR + 4 * R_STRIDE + R_CM] * 300.0**2
    # pusher on the x axis: no r x F moment; CW seen from behind spins about +x_b, body gets -Q x_b
    assert_allclose(f, [thrust, 0.0, 0.0], rtol=1e-12)
    assert_allclose(m, [-q, 0.0, 0.0], rtol=1e-12, atol=1e-12)


def test_motor_lag_is_the_exact_first_order_response() -> None:
    v = vehicle()
    p = pack_params(v, sim(), 0.004)
    x = np.zeros(21)
    thr = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0, 0, 0])
    for _ in range(5):
        motor_update(x, thr, p)
    lm = v.propulsion.lift_motor
    expect_up = lm.k_m_rad_s * (1.0 - math.exp(-5 * 0.004 / lm.tau_up_s))
    # 1e-12 relative: the discretization is exact, only rounding differs
    assert_allclose(x[X_ROTOR:X_ROTOR + 5], expect_up, rtol=1e-12)
    w0 = x[X_ROTOR]
    for _ in range(3):
        motor_update(x, np.zeros(8), p)
    assert_allclose(x[X_ROTOR], w0 * math.exp(-3 * 0.004 / lm.tau_down_s), rtol=1e-12)
