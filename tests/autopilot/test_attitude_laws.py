"""FxTISMC reaching time (eq. 51), FxTDO error convergence, Han TD, sig(), kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad

from hitl_bridge.autopilot.attitude.controller import euler_rates, moment_from_euler_accel
from hitl_bridge.autopilot.attitude.differentiator import TrackingDifferentiator
from hitl_bridge.autopilot.attitude.fixed_time import sig, sig_scalar
from hitl_bridge.autopilot.attitude.fxtismc import FxtismcGains, FxTISMCLaw, reaching_time_bound_s
from hitl_bridge.autopilot.attitude.observer import (
    OBS_Z2_HAT,
    FxTDO,
    FxtdoGains,
    LevantGains,
    LevantObserver,
    TdGains,
)

LAW = FxtismcGains(k1=5.0, k2=5.0, mu=20.0, sigma=0.1, upsilon=0.95)  # Table 1
OBS = FxtdoGains(l1=0.001, l2=0.1, k1=10.0, k2=5.0, upsilon=0.95)  # Table 1
DT = 0.001


def test_sig_negative_and_zero() -> None:
    x = np.array([-8.0, -1.0, 0.0, 1.0, 8.0])
    assert_allclose(sig(x, 1 / 3), [-2.0, -1.0, 0.0, 1.0, 2.0], rtol=1e-12)
    assert_allclose([sig_scalar(v, 1 / 3) for v in x], [-2.0, -1.0, 0.0, 1.0, 2.0], rtol=1e-12)
    assert np.all(np.isfinite(sig(-np.logspace(-6, 6, 13), 0.905)))


def _reach_time(s0: np.ndarray, threshold: float, d: np.ndarray) -> np.ndarray:
    """Fly Theta-ddot = u + d (d constant, d_hat = d exact) at 1 kHz; time |s| <= threshold."""
    law = FxTISMCLaw(LAW)
    e1 = np.array([0.3, -0.2, 0.1])
    e2 = np.array([0.5, 0.0, -1.0])
    law.reset(e2, s0)
    t_hit = np.full(3, np.nan)
    for k in range(int(3.0 / DT)):
        u, s = law.step(e1, e2, d, np.zeros(3), DT)
        for i in range(3):
            if np.isnan(t_hit[i]) and abs(s[i]) <= threshold:
                t_hit[i] = k * DT
        acc = u + d  # exact integration of the double integrator with u held
        e1 = e1 + DT * e2 + 0.5 * DT * DT * acc
        e2 = e2 + DT * acc
    return t_hit


def test_fxtismc_reaching_time_meets_eq51_for_any_s0() -> None:
    bound = reaching_time_bound_s(LAW.mu, LAW.sigma)
    assert_allclose(bound, 1.0006, atol=1e-4)  # MODEL.md: "about 1.0 s"
    threshold = 1e-8  # rad/s: "s ~ 0"; the ODE needs 0.5 * 1e-8**0.1 = 0.08 s more to reach 0
    d = np.array([0.7, -1.0, 0.2])
    times = []
    for mag in np.logspace(-2, 4, 7):  # six orders of magnitude, both signs
        t = _reach_time(np.array([mag, -mag, mag]), threshold, d)
        # The continuous-time reaching time of s-dot = -mu(sig^0.9 + sig^1.1)(s) from |s0|:
        exact = quad(lambda x: 1.0 / (LAW.mu * (x**0.9 + x**1.1)), threshold, mag)[0]
        # Explicit Euler at 1 kHz of a finite-time ODE arrives early (measured <= 2.5 %): below
        # ~1e-6 rad/s a decade of s lasts only a few steps (s^0.1 / mu)
        assert_allclose(t, exact, rtol=0.03, atol=10 * DT)
        assert np.all(t <= bound)
        times.append(t.max())
    print("FxTISMC |s|<=1e-8 rad/s reaching time vs s0=1e-2..1e4:", np.round(times, 3),
          f"bound {bound:.4f} s")
    # bounded whatever s0: the reaching time from s0 -> infinity is finite (the fixed-time
    # property), and every measured time is below it
    # (split at 1: the x^-0.9 end near the threshold and the x^-1.1 tail each converge on
    # their own; over the whole range QUADPACK ran out of subdivisions and warned)
    f = lambda x: 1.0 / (LAW.mu * (x**0.9 + x**1.1))  # noqa: E731
    t_inf = quad(f, threshold, 1.0, limit=200)[0] + quad(f, 1.0, np.inf)[0]
    # closed form (x = e^u: the integrand is sech(0.1 u) / (2 mu)):
    # 5 / mu (pi/2 - atan(sinh(0.1 ln threshold))); pi / (0.2 mu) from s = 0
    closed = 5.0 / LAW.mu * (math.pi / 2 - math.atan(math.sinh(0.1 * math.log(threshold))))
    assert_allclose(t_inf, closed, rtol=1e-8)
    assert t_inf < bound
    assert max(times) <= t_inf
    print(f"  sup over s0 of the reaching time (continuous): {t_inf:.3f} s")


def _fxtdo_times(z0: float, threshold: float, amp: float, t_end: float = 10.0) -> np.ndarray:
    """FxTDO with the exact y-dot on Theta-ddot = d(t) (u = 0); time all |zeta_tilde| <= thr."""
    obs = FxTDO(OBS, TdGains(r=1e4, h0_s=0.004), DT)
    th, thd, u = np.zeros(3), np.zeros(3), np.zeros(3)
    obs.reset(th, thd)
    obs.state[OBS_Z2_HAT] = -np.array([z0, -z0, z0])  # zeta = 0: zeta_tilde2(0) = +-z0
    t_last = np.zeros(3)
    n_sub = 10
    for k in range(int(t_end / DT)):
        t = k * DT
        d = np.array([0.5, -1.0, 0.2]) + amp * np.sin(2.0 * t)
        if k:
            obs.advance(u, DT)
        zt1, zt2 = obs.zeta_hat(th, thd)
        big = np.maximum(np.abs(zt1), np.abs(zt2)) > threshold
        t_last[big] = t
        # exact y-dot: y = l2 zeta2, zeta2-dot = Theta-ddot - Theta_a-ddot = d + l1 Theta_a-dot
        obs.update(th, thd, DT, OBS.l2 * (d + OBS.l1 * obs.theta_dot_aux_rad_s))
        h = DT / n_sub
        for j in range(n_sub):
            dd = np.array([0.5, -1.0, 0.2]) + amp * np.sin(2.0 * (t + (j + 0.5) * h))
            th = th + h * thd + 0.5 * h * h * dd
            thd = thd + h * dd
    return t_last


@pytest.mark.parametrize("amp, threshold", [(0.0, 1e-6), (1.0, 1e-4)])
def test_fxtdo_error_converges_in_bounded_time(amp: float, threshold: float) -> None:
    # Empirical bound (no closed form: Theorem 1's c is not given): 6 s for |zeta_tilde(0)| up
    # to 1e2. With upsilon = 0.95 the field is nearly linear; the time grows ~0.8 s per decade
    # through 1e-2..1e2 (the linearized observer: ln 10 / 2.76 = 0.83 s) and slower above, the
    # degree > 0 part taking over. Thresholds: 1e-6 (constant d), 1e-4 (sinusoid, whose
    # between-sample change the exact-at-samples y-dot does not see).
    mags = [1e-2, 1e-1, 1.0, 1e1, 1e2, 1e3, 1e4]
    times = np.array([_fxtdo_times(z, threshold, amp).max() for z in mags])
    print(f"FxTDO amp={amp}: time |zeta_tilde|<={threshold:g} vs 1e-2..1e4:", times.round(3))
    assert np.all(times[:5] <= 6.0)
    assert np.all(times <= 7.5)
    assert np.all(np.diff(times) >= 0.0)
    # NOT flat: with upsilon = 0.95 the growth per decade stays ~0.7 s up to 1e4 (see report).
    # The disturbance error is l1 zeta_tilde2 (eq. 44): below l1 * threshold once converged.


def test_fxtdo_with_td_tracks_constant_and_sine() -> None:
    obs = FxTDO(OBS, TdGains(r=1e4, h0_s=0.004), DT)
    th, thd, u = np.zeros(3), np.zeros(3), np.array([0.3, -0.2, 1.0])
    obs.reset(th, thd)
    errs = []
    w = 2 * math.pi * 0.5
    for k in range(int(4.0 / DT)):
        t = k * DT
        d = np.array([0.5, -1.0, 0.0]) + np.array([0.0, 0.0, 1.0]) * np.sin(w * t)
        if k:
            obs.advance(u, DT)
        d_hat = obs.update(th, thd, DT)
        errs.append(d - d_hat)
        n_sub = 10
        h = DT / n_sub
        for j in range(n_sub):
            dd = d.copy()
            dd[2] = math.sin(w * (t + (j + 0.5) * h))
            th = th + h * thd + 0.5 * h * h * (u + dd)
            thd = thd + h * (u + dd)
    err = np.abs(np.array(errs)[1000:])
    # constant d: y-ddot = l2 l1 u is not zero, the TD's ramp lag 2 h0 leaves 2 h0 l1 |u| ~ 1e-5
    # at most; sine (1 rad/s^2, 0.5 Hz): the TD's lag ~ 2 h0 plus the one-sample delay of y-dot
    # gives |d_tilde| ~ w (2 h0 + 1.5 dt) = 0.030 rad/s^2
    assert_allclose(err[:, :2], 0.0, atol=1e-5)
    assert err[:, 2].max() < 1.25 * w * (2 * 0.004 + 1.5 * DT)
    print("FxTDO+TD sine |d_tilde| max:", err[:, 2].max())


def test_levant_observer_converges_to_band() -> None:
    lev = LevantObserver(LevantGains(lipschitz=5.0))
    thd, u = np.zeros(3), np.zeros(3)
    lev.reset(thd)
    errs = []
    for k in range(int(4.0 / DT)):
        t = k * DT
        d = np.array([0.5, -1.0, 0.0]) + np.array([0.0, 0.0, 1.0]) * np.sin(2.0 * t)
        errs.append(d - lev.step(thd, u, DT))
        thd = thd + DT * d  # rates integrated with d held (the observer's own model)
    err = np.abs(np.array(errs)[2000:])
    # finite-time to a band O(lambda0 L dt) (discrete sign) - a few steps' worth
    assert err.max() < 10 * 1.1 * 5.0 * DT


def test_td_tracks_sine_derivative() -> None:
    a, w = 0.1, 2 * math.pi  # 0.1 rad at 1 Hz, |v-ddot| = 3.9 < r
    # r of the y-TD: the linear region |e| < r h0^2 = 0.16 covers the tracking error
    td = TrackingDifferentiator(r=1e4, h0_s=0.004, h_s=DT)
    td.reset(np.zeros(3))
    err = []
    for k in range(2000):
        t = (k + 1) * DT
        _, x2, _ = td.step(np.full(3, a * math.sin(w * t)))
        err.append(x2[0] - a * w * math.cos(w * t))
    # linear TD = critically damped filter, pole -1/h0: lag error ~ 2 w h0 * a w = 0.032 rad/s
    tol = 1.3 * 2 * w * 0.004 * a * w
    assert np.abs(err[1000:]).max() < tol
    print("TD sine derivative error max:", np.abs(err[1000:]).max(), "tol", tol)


def test_moment_conversion_gives_commanded_euler_accel() -> None:
    rng = np.random.default_rng(3)
    J = np.array([[0.8244, 0.0, -0.1204], [0.0, 1.135, 0.0], [-0.1204, 0.0, 1.759]])
    for _ in range(20):
        theta = rng.uniform(-1.0, 1.0, 3)
        omega = rng.normal(0, 1.0, 3)
        u = rng.normal(0, 5.0, 3)
        thd = np.empty(3)
        euler_rates(theta, omega, thd)
        m = np.empty(3)
        moment_from_euler_accel(theta, thd, omega, u, J, True, m)
        omega_dot = np.linalg.solve(J, m - np.cross(omega, J @ omega))
        eps = 1e-6  # central difference of Theta-dot(Theta, omega) along the motion
        rp, rm = np.empty(3), np.empty(3)
        euler_rates(theta + eps * thd, omega + eps * omega_dot, rp)
        euler_rates(theta - eps * thd, omega - eps * omega_dot, rm)
        assert_allclose((rp - rm) / (2 * eps), u, atol=1e-6)  # central-difference error
        # the paper's form: M = J R2^-1 u
        moment_from_euler_accel(theta, thd, omega, u, J, False, m)
        R2 = np.empty((3, 3))
        for i in range(3):
            e = np.zeros(3)
            e[i] = 1.0
            euler_rates(theta, e, R2[:, i])
        assert_allclose(R2 @ np.linalg.solve(J, m), u, rtol=1e-10, atol=1e-10)
