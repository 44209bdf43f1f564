"""Aerodynamics: A-tail mix, behaviour at zero airspeed, stall blending, wind, uncertainty."""

import math

import numpy as np
from numpy.testing import assert_allclose
from plant_fixtures import sim, vehicle

from hitl_bridge.core.rotations import euler_to_quat, quat_to_rotmat
from hitl_bridge.model.aerodynamics import aero_forces, atail_mix, atail_unmix, stall_sigma
from hitl_bridge.model.layout import (
    N_OUT,
    O_ALPHA,
    O_BETA,
    O_VA,
    P_STALL_A0,
    P_STALL_M,
    W_NED,
    W_SCALE,
    W_TURB,
    pack_params,
    zero_wind,
)

P = pack_params(vehicle(), sim(), 0.004)
RHO = 1.15


def _aero(vel: np.ndarray, omega: np.ndarray, r: np.ndarray, surf: np.ndarray,
          wind: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f, m, out = np.zeros(3), np.zeros(3), np.zeros(N_OUT)
    aero_forces(vel, omega, r, surf, wind, RHO, P, f, m, out)
    return f, m, out


def test_atail_mix_round_trip() -> None:
    rng = np.random.default_rng(3)
    for tr, tl in rng.uniform(-0.35, 0.35, (100, 2)):
        de, dr = atail_mix(tr, tl)
        # 1e-15: two additions and halvings
        assert_allclose(atail_unmix(de, dr), (tr, tl), atol=1e-15)
    assert_allclose(atail_mix(0.2, 0.2), (0.2, 0.0))  # both down: pure elevator
    assert_allclose(atail_mix(0.1, -0.1), (0.0, 0.1))  # opposite: pure rudder


def test_zero_airspeed_gives_zero_finite_forces_and_vanishes_smoothly() -> None:
    r = np.eye(3)
    surf = np.array([0.1, -0.2, 0.15])
    f, m, out = _aero(np.zeros(3), np.array([0.5, -0.3, 0.2]), r, surf, zero_wind())
    assert np.all(np.isfinite(f)) and np.all(np.isfinite(m))
    assert_allclose(np.concatenate((f, m)), 0.0, atol=0.0)
    assert out[O_VA] == 0.0 and out[O_BETA] == 0.0
    # |F| <= C V^2 as V -> 0 (q-bar scaling): halving V quarters the force, any direction
    for d in np.random.default_rng(4).normal(size=(10, 3)):
        d /= np.linalg.norm(d)
        f1 = np.linalg.norm(_aero(1e-3 * d, np.zeros(3), r, surf, zero_wind())[0])
        f2 = np.linalg.norm(_aero(0.5e-3 * d, np.zeros(3), r, surf, zero_wind())[0])
        assert_allclose(f2, f1 / 4.0, rtol=1e-9)


def test_stall_sigma_limits() -> None:
    m, a0 = P[P_STALL_M], P[P_STALL_A0]
    # sigma(0) = 1 - (1 + e^-(M a0))^-2 ~ 2 e^-23.5 = 1.2e-10
    # (1e-4: the 1 - (1 - eps) form cancels to ~1e-16 absolute)
    assert_allclose(stall_sigma(0.0, m, a0), 2.0 * math.exp(-m * a0), rtol=1e-4)
    assert_allclose(stall_sigma(1.2, m, a0), 1.0, atol=1e-10)
    assert_allclose(stall_sigma(-1.2, m, a0), 1.0, atol=1e-10)
    assert_allclose(stall_sigma(a0, m, a0), 0.5, atol=1e-9)
    assert math.isfinite(stall_sigma(math.pi, 1e4, a0))  # no overflow for steep sigmoids


def test_level_flight_lift_and_flat_plate_drag() -> None:
    r = np.eye(3)
    v = 20.0
    qs = 0.5 * RHO * v * v * vehicle().aero.wing_area_m2
    a = vehicle().aero
    # alpha = 0: F = q S [-C_D0, 0, -C_L0]
    f, m, out = _aero(np.array([v, 0, 0]), np.zeros(3), r, np.zeros(3), zero_wind())
    assert_allclose(f, [-qs * a.C_D_0, 0.0, -qs * a.C_L_0], rtol=1e-9)
    assert_allclose(m[1], qs * a.chord_m * a.C_m_0, rtol=1e-9)
    # falling flat (alpha = 90 deg): drag along -z_b relative motion, flat plate C_D0 + 2, no lift
    f, m, out = _aero(np.array([0, 0, v]), np.zeros(3), r, np.zeros(3), zero_wind())
    assert_allclose(out[O_ALPHA], math.pi / 2)
    # 1e-9: sigma(pi/2) = 1 - 3e-26; the lift and the linear polar vanish to that level
    assert_allclose(f, [0.0, 0.0, -qs * (a.C_D_0 + 2.0)], rtol=1e-9, atol=1e-9)


def test_wind_and_turbulence_enter_as_relative_air_velocity() -> None:
    r = quat_to_rotmat(euler_to_quat(0.1, 0.05, 0.7))
    vel_b = np.array([18.0, 1.0, 2.0])
    w = zero_wind()
    w[W_NED:W_NED + 3] = r @ vel_b  # the air moves with the vehicle: no airspeed
    f, m, out = _aero(vel_b, np.zeros(3), r, np.zeros(3), w)
    assert_allclose(out[O_VA], 0.0, atol=1e-12)
    w = zero_wind()
    w[W_TURB:W_TURB + 3] = [3.0, -1.0, 0.5]
    f_t, _, out_t = _aero(vel_b, np.zeros(3), r, np.zeros(3), w)
    f_ref, _, out_ref = _aero(vel_b - np.array([3.0, -1.0, 0.5]), np.zeros(3), r, np.zeros(3),
                              zero_wind())
    assert_allclose(f_t, f_ref, rtol=1e-12)


def test_coefficient_scale_scales_forces_and_moments() -> None:
    r = np.eye(3)
    vel = np.array([20.0, 1.0, 1.5])
    omega = np.array([0.3, 0.2, -0.1])
    surf = np.array([0.05, 0.1, -0.02])
    f1, m1, _ = _aero(vel, omega, r, surf, zero_wind())
    w = zero_wind()
    w[W_SCALE] = 1.2
    f2, m2, _ = _aero(vel, omega, r, surf, w)
    assert_allclose(f2, 1.2 * f1, rtol=1e-12)
    assert_allclose(m2, 1.2 * m1, rtol=1e-12)
