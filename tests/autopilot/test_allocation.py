"""WLS control allocation: effectiveness signs from r x F, the weighted pseudo-inverse where
nothing saturates, a reference bounded least-squares solver (scipy bvls) where it does, the
per-step bounds, modes and the iteration limit."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import lsq_linear

from hitl_bridge.autopilot.allocation import (
    AllocationMode,
    AllocatorParams,
    WlsAllocator,
    max_thrust_n,
    throttle_to_thrust,
    thrust_to_throttle,
)
from hitl_bridge.core.config import ConfigError, from_dict
from hitl_bridge.core.params import VehicleParams

ROOT = Path(__file__).resolve().parents[2]
G_M_S2 = 9.80665


def _static_limits(vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    surf = vehicle.surfaces
    t_max = vehicle.propulsion.lift_motor.c_t_n_per_rad_s2 * (
        vehicle.propulsion.lift_motor.k_m_rad_s + vehicle.propulsion.lift_motor.k_b_rad_s) ** 2
    defl = [math.radians(s.max_deflection_deg)
            for s in (surf.aileron, surf.ruddervator_right, surf.ruddervator_left)]
    umax = np.array(defl + [t_max] * 4)
    umin = np.array([-d for d in defl] + [0.0] * 4)
    return umin, umax


def _expected_bounds(vehicle: VehicleParams, u_prev: np.ndarray, dt_s: float,
                     mode: AllocationMode) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 55 written out independently of the module."""
    umin, umax = _static_limits(vehicle)
    t_max = umax[3]
    if mode is AllocationMode.FW:
        umax[3:] = 0.0
    lm = vehicle.propulsion.lift_motor
    surf = vehicle.surfaces
    rates = [math.radians(s.max_rate_deg_s)
             for s in (surf.aileron, surf.ruddervator_right, surf.ruddervator_left)]
    up = np.array(rates + [t_max / (2 * lm.tau_up_s)] * 4)
    down = np.array(rates + [t_max / (2 * lm.tau_down_s)] * 4)
    lo = np.maximum(umin, u_prev - down * dt_s)
    hi = np.minimum(umax, u_prev + up * dt_s)
    collapsed = lo > hi
    lo[collapsed] = np.where(u_prev[collapsed] > umax[collapsed], umax[collapsed],
                             umin[collapsed])
    hi[collapsed] = lo[collapsed]
    return lo, hi


def _stacked(vehicle: VehicleParams, b_eff: np.ndarray, v: np.ndarray, u_d: np.ndarray,
             gamma: float = 1e6) -> tuple[np.ndarray, np.ndarray]:
    """A = [sqrt(gamma) B; W_u], b = [sqrt(gamma) v; W_u u_d] with W_u = diag(1/range)."""
    umin, umax = _static_limits(vehicle)
    w_u = 1.0 / (umax - umin)
    a = np.vstack([math.sqrt(gamma) * b_eff, np.diag(w_u)])
    b = np.concatenate([math.sqrt(gamma) * v, w_u * u_d])
    return a, b


# --------------------------------------------------------------------------- effectiveness
def test_rotor_columns_are_r_cross_f(vehicle: VehicleParams) -> None:
    alloc = WlsAllocator(vehicle, AllocatorParams(), 0.004)
    b_eff = alloc.effectiveness(0.0)
    motor = vehicle.propulsion.lift_motor
    k = motor.c_m_nm_per_rad_s2 / motor.c_t_n_per_rad_s2
    for i, rotor in enumerate(vehicle.propulsion.lift_rotors):
        # Unit thrust along -z_b; a CCW-from-above rotor's drag reaction yaws the body
        # clockwise seen from above, +z_FRD (PX4: CCW rotors have positive KM).
        moment = np.cross(np.array(rotor.position_frd_m), [0.0, 0.0, -1.0])
        moment[2] += k if rotor.spin == "ccw" else -k
        assert_allclose(b_eff[:3, 3 + i], moment, rtol=0, atol=1e-15)  # exact arithmetic
        assert b_eff[3, 3 + i] == 1.0
    assert np.all(b_eff[:, :3] == 0.0)  # surfaces do nothing without airspeed
    # MODEL.md's table with a = 0.5 m: M_x = a(-T1 + T2 + T3 - T4), etc.
    a = 0.5
    assert_allclose(b_eff[0, 3:], [-a, a, a, -a], atol=1e-15)
    assert_allclose(b_eff[1, 3:], [a, -a, a, -a], atol=1e-15)
    assert_allclose(b_eff[2, 3:], [k, k, -k, -k], atol=1e-15)


def test_surface_columns_through_the_a_tail_mix(vehicle: VehicleParams) -> None:
    alloc = WlsAllocator(vehicle, AllocatorParams(), 0.004)
    q = 250.0
    b_eff = alloc.effectiveness(q) - alloc.effectiveness(0.0)
    ae = vehicle.aero
    sb, sc = q * ae.wing_area_m2 * ae.span_m, q * ae.wing_area_m2 * ae.chord_m
    # delta_tr = delta_e + delta_r, delta_tl = delta_e - delta_r (MODEL.md, A-tail)
    de, dr = 0.05, -0.02
    u = np.array([0.03, de + dr, de - dr, 0, 0, 0, 0])
    expected = [sb * (ae.C_ell_delta_a * 0.03 + ae.C_ell_delta_r * dr),
                sc * ae.C_m_delta_e * de,
                sb * (ae.C_n_delta_a * 0.03 + ae.C_n_delta_r * dr),
                0.0]
    assert_allclose(b_eff @ u, expected, rtol=1e-13, atol=1e-13)  # round-off only


def test_roll_pitch_yaw_at_hover_move_the_right_rotors(vehicle: VehicleParams) -> None:
    # dt = 1 s: rate windows wider than the ranges, so only physics decides.
    alloc = WlsAllocator(vehicle, AllocatorParams(), 1.0)
    weight_n = vehicle.mass_kg * G_M_S2
    hover = alloc.solve(np.array([0.0, 0.0, 0.0, weight_n]), 0.0, AllocationMode.RW)
    assert_allclose(hover[3:], weight_n / 4, rtol=1e-9)  # symmetric quad: equal share
    d = 1.0  # N m
    for axis, up in ((0, [1, 2]), (1, [0, 2]), (2, [0, 1])):
        # roll right (+M_x): left rotors 2, 3 up; pitch up (+M_y): front rotors 1, 3 up;
        # yaw right (+M_z): CCW rotors 1, 2 up
        v = np.array([0.0, 0.0, 0.0, weight_n])
        v[axis] = d
        alloc.reset()
        u = alloc.solve(v, 0.0, AllocationMode.RW)
        dthrust = u[3:] - hover[3:]
        down = [i for i in range(4) if i not in up]
        assert np.all(dthrust[up] > 0) and np.all(dthrust[down] < 0), (axis, dthrust)
        # met up to the O(1/gamma) trade against W_u (4e-8 N m on the weak yaw axis)
        assert_allclose(alloc.effectiveness(0.0) @ u, v, rtol=1e-6, atol=1e-6)


def test_surface_signs_in_fixed_wing(vehicle: VehicleParams) -> None:
    alloc = WlsAllocator(vehicle, AllocatorParams(), 1.0)
    q = 250.0
    # C_l_da = 0.17 > 0: right roll wants +delta_a; C_m_de = -0.99: nose up wants
    # delta_e < 0 (both ruddervators up); C_n_dr = -0.069: right yaw wants delta_r < 0.
    u = alloc.solve(np.array([5.0, 0.0, 0.0, 0.0]), q, AllocationMode.FW)
    assert u[0] > 0 and np.all(u[3:] == 0.0)
    alloc.reset()
    u = alloc.solve(np.array([0.0, 5.0, 0.0, 0.0]), q, AllocationMode.FW)
    assert u[1] < 0 and u[2] < 0
    assert_allclose(u[1], u[2], rtol=1e-9)  # pure elevator: delta_r = 0
    alloc.reset()
    u = alloc.solve(np.array([0.0, 0.0, 2.0, 0.0]), q, AllocationMode.FW)
    assert (u[1] - u[2]) / 2 < 0


# --------------------------------------------------------------------------- optimality
def test_equals_weighted_pseudo_inverse_when_nothing_saturates(vehicle: VehicleParams) -> None:
    rng = np.random.default_rng(7)
    alloc = WlsAllocator(vehicle, AllocatorParams(), 1.0)
    umin, umax = _static_limits(vehicle)
    w_inv = np.diag(umax - umin)
    weight_n = vehicle.mass_kg * G_M_S2
    for _ in range(200):
        q = rng.uniform(0.0, 400.0)
        mode = AllocationMode.RW if rng.random() < 0.5 else AllocationMode.TRANSITION
        v = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-1, 1), weight_n * rng.uniform(0.7, 1.2)])
        u_d = np.zeros(7)
        alloc.reset()
        u = alloc.solve(v, q, mode, u_d)
        assert not alloc.saturated
        assert np.all(u > alloc.lower_bound) and np.all(u < alloc.upper_bound)
        b_eff = alloc.effectiveness(q)
        # Exact unconstrained minimizer of the same objective: QR-level agreement (the
        # condition number of A is ~1e5, so 1e-9 relative leaves a margin over 1e5 eps).
        a, b = _stacked(vehicle, b_eff, v, u_d)
        u_ls = np.linalg.lstsq(a, b, rcond=None)[0]
        assert_allclose(u, u_ls, rtol=1e-9, atol=1e-9 * np.abs(u_ls).max())
        # gamma -> inf limit, the weighted pseudo-inverse u = W^-1 (B W^-1)^+ v: differs by
        # O(1 / (gamma sigma_min(B W^-1)^2)) relative; 100x that as tolerance.
        bw = b_eff @ w_inv
        u_pinv = w_inv @ np.linalg.pinv(bw) @ v
        sigma_min = np.linalg.svd(bw, compute_uv=False).min()
        tol = 100.0 / (1e6 * sigma_min**2)
        assert_allclose(u, u_pinv, rtol=tol, atol=tol * np.abs(u_pinv).max())
        assert_allclose(b_eff @ u, v, rtol=1e-6, atol=1e-6)  # the effort is met


def _reference_cost(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """min ||A u - b||^2 on lo <= u <= hi by scipy's BVLS; collapsed bounds (lo == hi, which
    lsq_linear rejects) are substituted first."""
    fixed = lo == hi
    free = ~fixed
    if not np.any(free):
        return float(np.sum((a @ lo - b) ** 2))
    b_red = b - a[:, fixed] @ lo[fixed]
    res = lsq_linear(a[:, free], b_red, bounds=(lo[free], hi[free]), method="bvls",
                     tol=1e-12, max_iter=1000)  # default max_iter (= n) can stop early
    assert res.status > 0
    u = lo.copy()
    u[free] = res.x
    return float(np.sum((a @ u - b) ** 2))


def test_matches_bvls_on_random_problems(vehicle: VehicleParams) -> None:
    rng = np.random.default_rng(20020101)
    umin, umax = _static_limits(vehicle)
    n_per_dt = 5000
    worst_rel = 0.0
    n_saturated = 0
    for dt_s in (0.004, 0.02):
        alloc = WlsAllocator(vehicle, AllocatorParams(), dt_s)
        for n in range(n_per_dt):
            if n % 10 == 0:
                alloc.reset(rng.uniform(umin, umax))  # a random previous u: rate limits bind
            mode = AllocationMode(int(rng.integers(3)))
            q = 0.0 if rng.random() < 0.05 else rng.uniform(0.0, 400.0)
            b_eff = alloc.effectiveness(q)
            kind = rng.random()
            if kind < 0.45:  # attainable by the position limits of the mode
                u_true = rng.uniform(umin, umax)
                if mode is AllocationMode.FW:
                    u_true[3:] = 0.0
                v = b_eff @ u_true
            elif kind < 0.9:  # mostly unattainable
                v = rng.normal(0.0, 1.0, 4) * np.array([30.0, 30.0, 10.0, 150.0])
            else:
                v = np.zeros(4)
            u_d = np.zeros(7) if rng.random() < 0.5 else rng.uniform(umin, umax)
            u_prev = alloc.u_prev
            u = alloc.solve(v, q, mode, u_d)
            lo, hi = _expected_bounds(vehicle, u_prev, dt_s, mode)
            assert_allclose(alloc.lower_bound, lo, rtol=1e-15, atol=1e-15)
            assert_allclose(alloc.upper_bound, hi, rtol=1e-15, atol=1e-15)
            # the bounds hold exactly, no tolerance
            assert np.all(u >= alloc.lower_bound) and np.all(u <= alloc.upper_bound)
            assert alloc.iteration_limit_hits == 0
            n_saturated += alloc.saturated
            a, b = _stacked(vehicle, b_eff, v, u_d)
            cost = float(np.sum((a @ u - b) ** 2))
            cost_ref = _reference_cost(a, b, lo, hi)
            # 1e-9 relative. Absolute floor for the problems whose optimum is ~0 (v = 0 with
            # u_d attainable): the residual b - A u cancels terms of size up to
            # s = ||b|| + ||A|| max|bound|, so its round-off costs (eps s)^2 ~ 5e-32 s^2;
            # 1e-24 s^2 (~1e-13 here) leaves a margin of 2e7.
            s_scale = float(np.linalg.norm(b)) + float(np.linalg.norm(a, 2)) * float(
                np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi))))
            floor = 1e-24 * s_scale**2
            assert abs(cost - cost_ref) <= 1e-9 * cost_ref + floor, (cost, cost_ref, n, dt_s)
            if cost_ref > floor:
                worst_rel = max(worst_rel, abs(cost - cost_ref) / cost_ref)
    assert n_saturated > 1000  # the sample really exercises the bounds
    assert worst_rel < 1e-9


# --------------------------------------------------------------------------- bounds and modes
def test_bounds_follow_rates_and_derived_thrust_rate(vehicle: VehicleParams) -> None:
    dt_s = 0.004
    alloc = WlsAllocator(vehicle, AllocatorParams(), dt_s)
    t_max = max_thrust_n(vehicle.propulsion.lift_motor)
    u0 = np.array([0.1, -0.2, 0.0, 27.0, 27.0, 27.0, 27.0])
    alloc.reset(u0)
    alloc.solve(np.array([50.0, -50.0, 20.0, 400.0]), 300.0, AllocationMode.TRANSITION)
    step_rad = math.radians(300.0) * dt_s  # 300 deg/s servo
    assert_allclose(alloc.lower_bound[:3], u0[:3] - step_rad, rtol=1e-15)
    assert_allclose(alloc.upper_bound[:3], u0[:3] + step_rad, rtol=1e-15)
    # T_max / (2 tau): 84.5 N / 0.025 s = 3380 N/s up, 1690 N/s down (tau 12.5 / 25 ms)
    assert_allclose(alloc.upper_bound[3:], 27.0 + t_max / (2 * 0.0125) * dt_s, rtol=1e-15)
    assert_allclose(alloc.lower_bound[3:], 27.0 - t_max / (2 * 0.025) * dt_s, rtol=1e-15)
    configured = WlsAllocator(
        vehicle, AllocatorParams(lift_thrust_rate_up_n_s=100.0, lift_thrust_rate_down_n_s=50.0),
        dt_s)
    configured.reset(u0)
    configured.solve(np.zeros(4), 0.0, AllocationMode.RW)
    assert_allclose(configured.upper_bound[3:], 27.0 + 0.4, rtol=1e-14)
    assert_allclose(configured.lower_bound[3:], 27.0 - 0.2, rtol=1e-14)


def test_fixed_wing_mode_turns_lift_rotors_off(vehicle: VehicleParams) -> None:
    alloc = WlsAllocator(vehicle, AllocatorParams(), 0.004)
    weight_n = vehicle.mass_kg * G_M_S2
    alloc.reset(np.array([0, 0, 0, 27.0, 27.0, 27.0, 27.0]))
    v = np.array([1.0, 1.0, 0.5, weight_n])
    u = alloc.solve(v, 300.0, AllocationMode.FW)
    # the range [0, 0] lies below the rate window: the command goes to 0 at once
    assert np.all(u[3:] == 0.0)
    assert np.all(alloc.upper_bound[3:] == 0.0)
    # the rotors' collapsed range is no "saturation"
    assert not alloc.saturated_mask[3:].any()
    for _ in range(20):  # the servos need a few 1.2 deg steps to get there
        u = alloc.solve(v, 300.0, AllocationMode.FW)
    assert np.all(u[3:] == 0.0) and not alloc.saturated
    assert_allclose(alloc.effectiveness(300.0)[:3] @ u, v[:3], rtol=1e-6)
    # back to transition: the rotors ramp up at the derived rate
    u = alloc.solve(v, 300.0, AllocationMode.TRANSITION)
    t_max = max_thrust_n(vehicle.propulsion.lift_motor)
    assert_allclose(u[3:], t_max / (2 * 0.0125) * 0.004, rtol=1e-12)
    assert alloc.saturated


def test_saturation_flag_when_the_effort_is_unattainable(vehicle: VehicleParams) -> None:
    alloc = WlsAllocator(vehicle, AllocatorParams(), 1.0)
    u = alloc.solve(np.array([0.0, 0.0, 0.0, 500.0]), 0.0, AllocationMode.RW)
    t_max = max_thrust_n(vehicle.propulsion.lift_motor)
    assert np.all(u[3:] == t_max) and alloc.saturated
    assert list(alloc.saturated_mask) == [False] * 3 + [True] * 4


def test_iteration_limit_returns_a_feasible_point_and_is_counted(vehicle: VehicleParams) -> None:
    v = np.array([40.0, -30.0, 15.0, 300.0])  # far outside the attainable set
    full = WlsAllocator(vehicle, AllocatorParams(), 0.02)
    full.solve(v, 150.0, AllocationMode.TRANSITION)
    assert full.iterations > 1 and full.iteration_limit_hits == 0
    limited = WlsAllocator(vehicle, AllocatorParams(max_iterations=1), 0.02)
    u = limited.solve(v, 150.0, AllocationMode.TRANSITION)
    assert limited.iterations == 1 and limited.iteration_limit_hits == 1
    assert np.all(u >= limited.lower_bound) and np.all(u <= limited.upper_bound)
    b_eff = limited.effectiveness(150.0)
    a, b = _stacked(vehicle, b_eff, v, np.zeros(7))
    # a feasible but not optimal point: its cost exceeds the converged one
    assert np.sum((a @ u - b) ** 2) > np.sum((a @ full.u_prev - b) ** 2)


def test_warm_start_converges_in_one_iteration_on_a_repeated_problem(
    vehicle: VehicleParams,
) -> None:
    alloc = WlsAllocator(vehicle, AllocatorParams(), 1.0)
    v = np.array([40.0, -30.0, 15.0, 300.0])
    u1 = alloc.solve(v, 150.0, AllocationMode.TRANSITION)
    assert alloc.iterations > 1
    u2 = alloc.solve(v, 150.0, AllocationMode.TRANSITION)
    assert alloc.iterations == 1  # the working set is already the optimal one
    assert_allclose(u2, u1, rtol=1e-12, atol=1e-12)


def test_bad_inputs_raise_and_leave_the_state(vehicle: VehicleParams) -> None:
    alloc = WlsAllocator(vehicle, AllocatorParams(), 0.004)
    alloc.solve(np.array([0.0, 0.0, 0.0, 100.0]), 0.0, AllocationMode.RW)
    before = alloc.u_prev
    with pytest.raises(ValueError, match="finite"):
        alloc.solve(np.array([np.nan, 0.0, 0.0, 100.0]), 0.0, AllocationMode.RW)
    with pytest.raises(ValueError, match="q_bar"):
        alloc.solve(np.zeros(4), -1.0, AllocationMode.RW)
    with pytest.raises(ValueError, match="finite"):
        alloc.solve(np.zeros(4), 0.0, AllocationMode.RW, np.full(7, np.inf))
    with pytest.raises(ValueError, match="shape"):
        alloc.solve(np.zeros(3), 0.0, AllocationMode.RW)
    with pytest.raises(ValueError, match="shape"):
        alloc.solve(np.zeros(4), 0.0, AllocationMode.RW, np.zeros(6))
    assert np.array_equal(alloc.u_prev, before)
    # lists and ints are accepted
    u = alloc.solve([0, 0, 0, 100], 0, AllocationMode.RW)
    assert_allclose(u[3:], 25.0, rtol=1e-6)  # 100 N shared by a symmetric quad
    with pytest.raises(ValueError, match="position limits"):
        alloc.reset(np.array([0, 0, 0, -1.0, 0, 0, 0]))
    with pytest.raises(ValueError, match="dt_s"):
        WlsAllocator(vehicle, AllocatorParams(), 0.0)


# --------------------------------------------------------------------------- throttle helpers
def test_thrust_throttle_round_trip(vehicle: VehicleParams) -> None:
    motor = vehicle.propulsion.lift_motor
    # hover share of 11 kg: 27 N -> w = sqrt(27 / 2e-4) = 367 rad/s of 650 -> 0.565
    assert_allclose(thrust_to_throttle(27.0, motor), math.sqrt(27.0 / 2.0e-4) / 650.0,
                    rtol=1e-12)
    assert thrust_to_throttle(max_thrust_n(motor), motor) == 1.0
    assert thrust_to_throttle(-3.0, motor) == 0.0
    offset = dataclasses.replace(motor, k_b_rad_s=50.0)
    for t in np.linspace(offset.c_t_n_per_rad_s2 * 50.0**2, max_thrust_n(offset), 11):
        assert_allclose(throttle_to_thrust(thrust_to_throttle(t, offset), offset), t, rtol=1e-12)
    assert thrust_to_throttle(0.1, offset) == 0.0  # below the zero-throttle thrust
    with pytest.raises(ValueError):
        thrust_to_throttle(math.nan, motor)


def test_pusher_is_not_allocated_and_off_in_rotary_wing(vehicle: VehicleParams) -> None:
    alloc = WlsAllocator(vehicle, AllocatorParams(), 0.004)
    assert alloc.pusher_throttle(30.0, AllocationMode.RW) == 0.0
    expected = thrust_to_throttle(30.0, vehicle.propulsion.pusher_motor)
    assert alloc.pusher_throttle(30.0, AllocationMode.FW) == expected
    assert alloc.pusher_throttle(30.0, AllocationMode.TRANSITION) == expected


def test_params_load_with_ranges() -> None:
    p = from_dict(AllocatorParams, {"gamma": 1e6, "max_iterations": 50})
    assert p.max_iterations == 50 and p.lift_thrust_rate_up_n_s is None
    with pytest.raises(ConfigError, match="max_iterations"):
        from_dict(AllocatorParams, {"max_iterations": 0})
    with pytest.raises(ConfigError, match="gamma"):
        from_dict(AllocatorParams, {"gamma": 1e13})
