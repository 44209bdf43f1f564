"""Rotor forces, moments (MODEL.md's sign table via r x F and PX4's KM) and the motor lag."""

import math

import numpy as np
from numpy.testing import assert_allclose
from plant_fixtures import sim, vehicle

from hitl_bridge.model.layout import P_ROTOR, R_CM, R_CT, R_STRIDE, X_ROTOR, pack_params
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
        propulsion_forces(w, p, f, m, t, np.zeros(3))
        thrust = p[P_ROTOR + i * R_STRIDE + R_CT] * 400.0**2
        # 1e-12 relative: exact products of the same numbers
        assert_allclose(t[i], thrust, rtol=1e-12)
        assert_allclose(f, [0.0, 0.0, -thrust], rtol=1e-12)
        assert_allclose(m, [sx[i] * a * thrust, sy[i] * a * thrust, sz[i] * k * thrust],
                        rtol=1e-12, atol=1e-12)


def test_ccw_lift_rotor_yaws_body_positive_and_pusher_pushes_forward() -> None:
    p = _p()
    f, m, t = np.zeros(3), np.zeros(3), np.zeros(5)
    propulsion_forces(np.array([300.0, 0, 0, 0, 0]), p, f, m, t, np.zeros(3))
    assert m[2] > 0.0  # rotor 1 is CCW from above -> +z_b reaction (PX4 KM > 0)
    propulsion_forces(np.array([0, 0, 0, 0, 300.0]), p, f, m, t, np.zeros(3))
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


def test_optional_inflow_model_follows_the_propeller_curve() -> None:
    """With propeller_diameter_m and vtolsim's C_T(J) = 0.09357 - 0.06044 J - 0.1079 J^2
    (VEHICLE.md) the thrust is c_T w^2 C_T(J) / C_T0, J = V / (n D): the pusher in forward
    flight and a lift rotor climbing lose thrust as the curve says, a descending one does not
    gain any; beyond the curve's zero (J = 0.692) the thrust is 0, not negative; off (the
    shipped vehicle, the paper's static model) the airspeed does not matter."""
    import dataclasses

    import pytest

    from hitl_bridge.core.config import Invalid

    v = vehicle()
    prop = v.propulsion
    d, ct = 0.508, (0.09357, -0.06044, -0.1079)

    def curve(j: float) -> float:
        return ct[0] + ct[1] * j + ct[2] * j * j

    motors = {name: dataclasses.replace(getattr(prop, name), propeller_diameter_m=d,
                                        thrust_coefficients_j=ct)
              for name in ("lift_motor", "pusher_motor")}
    p = pack_params(dataclasses.replace(v, propulsion=dataclasses.replace(prop, **motors)),
                    sim(), 0.004)
    w = 600.0  # rad/s
    n = w / (2 * math.pi)
    c_t = p[P_ROTOR + 4 * R_STRIDE + R_CT]
    f, m, t = np.zeros(3), np.zeros(3), np.zeros(5)
    for j in (0.1, 0.3, 0.5, 0.65):
        propulsion_forces(np.array([0, 0, 0, 0, w]), p, f, m, t, np.array([j * n * d, 0, 0]))
        # 1e-12 relative: the same polynomial, expanded
        assert_allclose(t[4], c_t * w**2 * curve(j) / ct[0], rtol=1e-12)
        assert_allclose(f[0], t[4], rtol=1e-12)
    propulsion_forces(np.array([0, 0, 0, 0, w]), p, f, m, t, np.array([0.8 * n * d, 0, 0]))
    assert t[4] == 0.0  # past C_T's zero: no negative thrust
    # lift rotor 1 climbing (air velocity -z_b) at J = 0.2, and descending
    c_l = p[P_ROTOR + R_CT]
    propulsion_forces(np.array([w, 0, 0, 0, 0]), p, f, m, t, np.array([0, 0, -0.2 * n * d]))
    assert_allclose(t[0], c_l * w**2 * curve(0.2) / ct[0], rtol=1e-12)
    propulsion_forces(np.array([w, 0, 0, 0, 0]), p, f, m, t, np.array([0.0, 0.0, 5.0]))
    assert_allclose(t[0], c_l * w**2, rtol=1e-12)  # reverse flow: taken as none
    # off (the shipped vehicle): the airspeed does not matter
    p0 = _p()
    propulsion_forces(np.array([0, 0, 0, 0, w]), p0, f, m, t, np.array([30.0, 0.0, 0.0]))
    assert t[4] == p0[P_ROTOR + 4 * R_STRIDE + R_CT] * w**2
    with pytest.raises(Invalid):
        dataclasses.replace(prop.pusher_motor, propeller_diameter_m=d).validate()
