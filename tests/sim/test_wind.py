"""Wind model: Dryden statistics against the MIL-F-8785C transfer functions, gust and the paper's
disturbance formulas point by point."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from numpy.testing import assert_allclose
from numpy.typing import NDArray
from scipy.integrate import quad
from scipy.signal import welch

from hitl_bridge.core.params import (
    CoefficientUncertainty,
    DisturbanceMoment,
    Dryden,
    Gust,
    Wind,
)
from hitl_bridge.sim.wind import WindModel, low_altitude_scales

RATE_HZ = 250
DT_US = 1_000_000 // RATE_HZ
W20 = 15.0 * 0.5144  # "moderate" 15 kt at 20 ft
SPAN = 2.8956
# Fast flight close to the ground keeps every correlation time short (tau_u = L_u/V = 0.23 s,
# tau_w = 0.03 s), so that a 1600 s record pins the variances to ~1-2 %.
V_TEST = 100.0
H_TEST = 3.048
N_TEST = 400_000


def _spectra(v: float, h: float, b: float = SPAN) -> list[Callable[[float], float]]:
    """|H(j omega)|^2 of u, v, w, p, q, r in the MIL-F-8785C form (wind.py's module doc)."""
    l_u, l_v, l_w, s_u, s_v, s_w = low_altitude_scales(h, W20)
    pi = math.pi

    def lat(om: float, length: float, sigma: float) -> float:
        x = (length / v * om) ** 2
        return sigma**2 * length / (pi * v) * (1 + 3 * x) / (1 + x) ** 2

    t_p, t_r = 4 * b / (pi * v), 3 * b / (pi * v)
    return [
        lambda om: s_u**2 * 2 * l_u / (pi * v) / (1 + (l_u / v * om) ** 2),
        lambda om: lat(om, l_v, s_v),
        lambda om: lat(om, l_w, s_w),
        lambda om: s_w**2 * 0.8 / v * (pi / (4 * b)) ** (1 / 3) / l_w ** (2 / 3)
        / (1 + (t_p * om) ** 2),
        lambda om: (om / v) ** 2 / (1 + (t_p * om) ** 2) * lat(om, l_w, s_w),
        lambda om: (om / v) ** 2 / (1 + (t_r * om) ** 2) * lat(om, l_v, s_v),
    ]


def _run(wind: Wind, n: int, seed: int, v: float, h: float, gs: float) -> NDArray[np.float64]:
    model = WindModel(wind, RATE_HZ, np.random.default_rng(seed))
    out = np.empty((n, 13))
    for k in range(n):
        out[k] = model.step(k * DT_US, v, h, gs)
    return out


@pytest.fixture(scope="module")
def dryden_record() -> NDArray[np.float64]:
    return _run(Wind(dryden=Dryden(enabled=True)), N_TEST, 11, V_TEST, H_TEST, V_TEST)[:, 3:9]


def test_low_altitude_scales_meet_medium_altitude_at_1000_ft() -> None:
    # MIL-F-8785C: at 1000 ft the low-altitude model joins the isotropic one (L = 1000 ft).
    l_u, l_v, l_w, s_u, s_v, s_w = low_altitude_scales(304.8, W20)
    assert_allclose([l_u, l_v, l_w], [304.8] * 3, rtol=1e-12)
    assert_allclose([s_u, s_v, s_w], [0.1 * W20] * 3, rtol=1e-12)
    # 100 ft by hand: L_u = 100 / 0.2593^1.2 ft, sigma_u = sigma_w / 0.2593^0.4, L_w = h
    l_u, _, l_w, s_u, _, s_w = low_altitude_scales(30.48, W20)
    assert_allclose(l_u, 100 / 0.2593**1.2 * 0.3048, rtol=1e-12)
    assert_allclose(l_w, 30.48, rtol=1e-12)
    assert_allclose(s_u / s_w, 0.2593**-0.4, rtol=1e-12)


def test_dryden_variance_matches_sigma_squared(dryden_record: NDArray[np.float64]) -> None:
    t_record_s = N_TEST / RATE_HZ
    measured = dryden_record.var(axis=0)
    for axis, h2 in enumerate(_spectra(V_TEST, H_TEST)):
        sigma2 = quad(h2, 0, np.inf, limit=500)[0]  # MIL form: int_0^inf |H|^2 = sigma^2
        # Standard error of a sample variance of a Gaussian process: var(s^2)/sigma^4 =
        # (2/T) int R(t)^2 dt / sigma^4 = (2/T) pi int_0^inf |H|^4 d omega / sigma^4 (Parseval).
        h4 = quad(lambda om, f=h2: f(om) ** 2, 0, np.inf, limit=500)[0]
        rel_se = math.sqrt(2 * math.pi * h4 / t_record_s) / sigma2
        # u, v, w, p are discretised exactly: 3 SE. q, r use Tustin on the sampled w, v; at
        # Ts/tau_q = 0.11 their warping bias stays below 1 % (seen at several V, h), allowed.
        tol = 3 * rel_se + (0.01 if axis >= 4 else 0.0)
        assert_allclose(measured[axis], sigma2, rtol=tol, err_msg=f"axis {'uvwpqr'[axis]}")


def test_dryden_psd_matches_transfer_function(dryden_record: NDArray[np.float64]) -> None:
    nperseg = 2048
    f_hz, psd = welch(dryden_record, fs=RATE_HZ, nperseg=nperseg, axis=0)
    n_seg = 2 * N_TEST // nperseg - 1
    spectra = _spectra(V_TEST, H_TEST)
    for f0 in (0.6, 2.0, 8.0, 25.0):
        band = (f_hz > f0 / 1.25) & (f_hz < f0 * 1.25)
        n_bins = int(band.sum())
        # Welch/Hann at 50 % overlap: per-bin relative std ~ sqrt(1.06/n_seg); neighbouring
        # Hann bins are correlated, so count every other bin; 4 standard errors.
        tol = 4 * math.sqrt(1.06 / n_seg / max(n_bins // 2, 1))
        for axis in range(6):
            # One-sided density per Hz of a process whose int_0^inf |H|^2 d omega is sigma^2,
            # folded as sampling at fs does (the u spectrum at 25 Hz gains ~3 % from 225 and
            # 275 Hz): the exactly discretised filters reproduce the sampled process.
            # q and r are Tustin derivative filters of the *sampled* w and v: their density is
            # |H_tustin(e^{j omega Ts})|^2 / V^2 times the folded w (v) density.
            src, tau = {4: (2, 4 * SPAN / (math.pi * V_TEST)),
                        5: (1, 3 * SPAN / (math.pi * V_TEST))}.get(axis, (axis, 0.0))
            theory = np.array([
                sum(2 * math.pi * spectra[src](2 * math.pi * abs(f + k * RATE_HZ))
                    for k in range(-40, 41))
                for f in f_hz[band]])
            if axis >= 4:
                z = np.exp(1j * 2 * math.pi * f_hz[band] / RATE_HZ)
                c = 2.0 * RATE_HZ
                theory *= np.abs(c * (1 - 1 / z) / ((1 + c * tau) + (1 - c * tau) / z)) ** 2
                theory /= V_TEST**2
            ratio = float(np.mean(psd[band, axis] / theory))
            assert abs(ratio - 1) < tol, (f0, "uvwpqr"[axis], ratio)


def test_gust_profile_equals_formula() -> None:
    gust = Gust(enabled=True, start_s=4.0, length_m=(80.0, 40.0, 120.0),
                amplitude_m_s=(5.0, -3.0, 2.0), min_speed_m_s=5.0)
    n = 60 * RATE_HZ
    rng = np.random.default_rng(3)
    ground_speed = np.where(np.arange(n) < 30 * RATE_HZ, 0.5, rng.uniform(0, 25, n))  # hover, fly
    model = WindModel(Wind(steady_ned_m_s=(1.0, -2.0, 0.5), gust=gust), RATE_HZ,
                      np.random.default_rng(0))
    t_s = np.arange(n) * DT_US * 1e-6
    out = np.array([model.step(k * DT_US, 0.0, 10.0, float(ground_speed[k])).copy()
                    for k in range(n)])
    # distance flown: backward rectangle of max(ground speed, floor) from start_s
    dt = np.diff(np.concatenate([[t_s[0]], t_s]))
    dt_after = np.where(t_s >= 4.0, np.minimum(dt, t_s - 4.0), 0.0)
    x = np.cumsum(np.maximum(ground_speed, 5.0) * dt_after)
    for i in range(3):
        d, a = gust.length_m[i], gust.amplitude_m_s[i]
        expect = np.where(x > d, a, 0.5 * a * (1 - np.cos(np.pi * x / d)))
        expect = np.where(t_s >= 4.0, expect, 0.0) + (1.0, -2.0, 0.5)[i]
        assert_allclose(out[:, i], expect, rtol=0, atol=1e-12)
    # it really ramps and holds: zero before 4 s, full amplitude after the ramp
    assert out[int(3.9 * RATE_HZ), 0] == 1.0
    assert_allclose(out[-1, :3], (6.0, -5.0, 2.5), rtol=0, atol=1e-12)
    assert np.all(out[:, 3:9] == 0.0)


def test_disturbance_moment_and_coefficient_scale_equal_paper_formulas() -> None:
    wind = Wind(disturbance_moment=DisturbanceMoment(enabled=True),
                coefficient_uncertainty=CoefficientUncertainty(enabled=True))
    model = WindModel(wind, RATE_HZ, np.random.default_rng(0))
    for k in range(0, 20 * RATE_HZ, 7):
        t = k * DT_US * 1e-6
        out = model.step(k * DT_US, 20.0, 50.0, 20.0)
        md = [0.2 + 0.5 * math.cos(0.5 * math.pi * t), 0.1 + math.cos(0.4 * math.pi * t),
              0.2 + 0.5 * math.cos(0.5 * math.pi * t)]  # MODEL.md, Section 4.1
        assert_allclose(out[9:12], md, rtol=0, atol=1e-12)
        assert_allclose(out[12], 1 + 0.2 * math.sin(0.2 * math.pi * t), rtol=0, atol=1e-12)


def test_disabled_disturbances_are_neutral() -> None:
    model = WindModel(Wind(steady_ned_m_s=(3.0, 0.0, 0.0)), RATE_HZ, np.random.default_rng(0))
    for k in range(100):
        out = model.step(k * DT_US, 20.0, 50.0, 20.0)
        assert_allclose(out, [3.0] + [0.0] * 11 + [1.0], rtol=0, atol=0)


def test_same_seed_same_output_and_reset_repeats() -> None:
    wind = Wind(dryden=Dryden(enabled=True), gust=Gust(enabled=True))
    a = _run(wind, 3000, 5, 15.0, 30.0, 15.0)
    b = _run(wind, 3000, 5, 15.0, 30.0, 15.0)
    assert np.array_equal(a, b)
    c = _run(wind, 3000, 6, 15.0, 30.0, 15.0)
    assert not np.array_equal(a[:, 3:9], c[:, 3:9])


def test_bad_input_raises() -> None:
    model = WindModel(Wind(dryden=Dryden(enabled=True)), RATE_HZ, np.random.default_rng(0))
    model.step(8000, 10.0, 10.0, 10.0)
    with pytest.raises(ValueError, match="non-finite"):
        model.step(12000, float("nan"), 10.0, 10.0)
    with pytest.raises(ValueError, match="backwards"):
        model.step(4000, 10.0, 10.0, 10.0)
    model.reset()
    assert np.all(np.isfinite(model.step(4000, 0.0, -5.0, 0.0)))  # hover, below ground: floored
