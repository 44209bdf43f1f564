"""Metrics on signals whose answers are known by hand."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hitl_bridge.experiments import metrics as m

DT = 0.004


def test_overshoot_and_settling_of_a_second_order_step() -> None:
    # Underdamped second order: overshoot = exp(-zeta pi / sqrt(1 - zeta^2)).
    zeta, wn, t_step = 0.3, 10.0, 2.0
    t = np.arange(0.0, 10.0, DT)
    tau = np.clip(t - t_step, 0.0, None)
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    y = 3.0 * (1 - np.exp(-zeta * wn * tau) * np.sin(wd * tau + phi) / math.sqrt(1 - zeta**2))
    expected = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)) * 100
    # sampled at 250 Hz the peak is missed by at most a quarter of a sample's curvature
    assert_allclose(m.overshoot_pct(t, y, 0.0, 3.0, t_step), expected, rtol=1e-3)
    ts = m.settling_time_s(t, y, 0.0, 3.0, t_step, band=0.02)
    # the envelope bound 4/(zeta wn) is an upper bound; the true 2 % time lies below it
    assert 0.0 < ts <= 4.0 / (zeta * wn) + DT
    # check it is the last exit from the band
    after = np.abs(y[t >= t_step + ts] - 3.0)
    assert after.max() <= 0.02 * 3.0
    before = np.abs(y[(t >= t_step) & (t < t_step + ts)] - 3.0)
    assert before[-1] > 0.02 * 3.0


def test_first_order_settling_is_ln50_tau() -> None:
    tau_c = 0.1
    t = np.arange(0.0, 5.0, DT)
    y = np.where(t >= 1.0, 1 - np.exp(-(t - 1.0) / tau_c), 0.0)
    assert m.overshoot_pct(t, y, 0.0, 1.0, 1.0) == 0.0
    assert_allclose(m.settling_time_s(t, y, 0.0, 1.0, 1.0), tau_c * math.log(50), atol=DT)


def test_negative_steps_and_never_settling() -> None:
    t = np.arange(0.0, 2.0, DT)
    y = -1.2 * np.ones_like(t)  # goes past -1 by 0.2
    assert_allclose(m.overshoot_pct(t, y, 0.0, -1.0, 0.0), 20.0, rtol=1e-12)
    assert m.settling_time_s(t, y, 0.0, -1.0, 0.0) == math.inf
    with pytest.raises(ValueError):
        m.overshoot_pct(t, y, 1.0, 1.0, 0.0)


def test_rmse_and_ise_of_a_sinusoid() -> None:
    t = np.arange(0.0, 10.0, DT)
    e = 2.0 * np.sin(2 * np.pi * 0.5 * t)  # 5 full periods
    assert_allclose(m.rmse(e), 2.0 / math.sqrt(2), rtol=1e-9)
    assert_allclose(m.ise(e, DT), 4.0 / 2 * 10.0, rtol=1e-9)
    # the paper's relation ISE = RMSE^2 * duration holds exactly for the rectangle rule
    assert_allclose(m.ise(e, DT), m.rmse(e) ** 2 * t.size * DT, rtol=1e-12)


def test_transitions_durations_and_altitude_change() -> None:
    t = np.arange(0.0, 10.0, 0.5)
    state = ["mc"] * 4 + ["tfw"] * 3 + ["fw"] * 6 + ["tmc"] * 7
    h = np.full(t.size, 150.0)
    h[4:7] = [150.0, 150.4, 149.1]
    segs = m.transitions(t, state, "tfw", h)
    assert segs == [{"start_s": 2.0, "duration_s": 1.5, "altitude_change_m": pytest.approx(0.9),
                     "completed": True}]
    open_seg = m.transitions(t, state, "tmc", h)
    assert open_seg[0]["completed"] is False
    assert_allclose(open_seg[0]["duration_s"], 3.5)


def test_saturation_time_effort_and_variation() -> None:
    sat = [True, False, True, True]
    assert_allclose(m.saturation_time_s(sat, 0.01), 0.03)
    u = np.array([[0.0, 1.0], [1.0, 1.0], [0.0, -1.0]])
    assert_allclose(m.control_effort(u, 0.5), 0.5 * (0 + 1 + 1 + 1 + 0 + 1))
    assert_allclose(m.total_variation(u), 1 + 1 + 0 + 2)
