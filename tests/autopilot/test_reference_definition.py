"""``reference: step | shaped`` (issue 11): what e1 is taken against, and the pole argument.

The paper defines e1 = Theta - Theta_d with Theta_d the step itself (its tracking
differentiator supplies only Theta_d-dot and Theta_d-ddot). On the sliding surface s = 0 the
error then follows e1'' = g1(e) + g2(e) (eq. 17); for errors of a few degrees the exponents
(0.905, 0.95, 1.105, 1.05 with upsilon = 0.95) are close to 1 and g1 + g2 ~ -2 k1 e1 - 2 k2 e2:
with Table 1's k1 = k2 = 5 the poles are near -1.13 and -8.87 rad/s, so the tail of a raw step
decays as exp(-1.13 t), and no setting of the reaching law can make it settle in the paper's
0.13-0.46 s. With the shaped reference e1 stays small and the feedforward Theta_d-ddot does
the work, which is what the paper's Table 2 times look like.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hitl_bridge.autopilot.attitude.controller import (
    AttitudeInput,
    ControllerConfig,
    make_controller,
)
from hitl_bridge.autopilot.attitude.fixed_time import fxt_g
from hitl_bridge.autopilot.attitude.fxtismc import FxtismcGains, FxTISMCLaw
from hitl_bridge.core import config
from hitl_bridge.core.paths import controller_config

J = np.diag([0.8244, 1.135, 1.759])
DT = 0.004
STEP = math.radians(3.0)


def _ctrl(name: str, reference: str) -> object:
    cfg = config.load(controller_config(name), ControllerConfig)
    cfg = ControllerConfig(type=cfg.type, gains=dataclasses.replace(cfg.gains,
                                                                    reference=reference))
    return make_controller(cfg, J, DT)


def _first_moment_after_step(name: str, reference: str) -> np.ndarray:
    c = _ctrl(name, reference)
    z = np.zeros(3)
    c.reset(z, z)  # type: ignore[attr-defined]
    for _ in range(10):
        c.step(AttitudeInput(z, z, z, DT))  # type: ignore[attr-defined]
    m: np.ndarray = c.step(AttitudeInput(z, z, np.full(3, STEP), DT))  # type: ignore[attr-defined]
    return m


def _table1_law() -> FxtismcGains:
    gains = config.load(controller_config("fxtdo-fxtismc"), ControllerConfig).gains
    law: FxtismcGains = gains.controller
    return law


def _secant_poles(e_rad: float) -> np.ndarray:
    """Poles of lambda^2 + a2 lambda + a1, with a1, a2 the secant gains -g/e of the implemented
    g1 + g2 (fxt_g) in e1 and e2 at an error of ``e_rad``: the surface's linearisation there."""
    c = _table1_law()
    a1 = -fxt_g(e_rad, 0.0, c.k1, c.k2, c.upsilon) / e_rad
    a2 = -fxt_g(0.0, e_rad, c.k1, c.k2, c.upsilon) / e_rad
    return np.sort(np.roots([1.0, a2, a1]).real)


def test_table1_surface_poles() -> None:
    c = _table1_law()
    assert (c.k1, c.k2, c.upsilon) == (5.0, 5.0, 0.95)  # Table 1, the file flown
    # as the exponents go to 1, g1 + g2 -> -2 k1 e1 - 2 k2 e2: lambda^2 + 2 k2 lambda + 2 k1
    assert_allclose(np.sort(np.roots([1.0, 2 * c.k2, 2 * c.k1]).real),
                    [-5 - math.sqrt(15), -5 + math.sqrt(15)], rtol=1e-12)
    # the implemented field at 3 deg and at 0.06 deg (the 2 % band): the fractional exponents
    # raise the secant gains by 3-15 %, the slow pole stays within -1.1..-1.4 rad/s, the fast
    # one near -8.9
    for e_deg in (3.0, 0.06):
        slow_fast = _secant_poles(math.radians(e_deg))
        assert -1.4 < slow_fast[1] < -1.1, (e_deg, slow_fast)
        assert -9.5 < slow_fast[0] < -8.5, (e_deg, slow_fast)


def test_on_the_surface_a_raw_step_settles_at_the_slow_pole() -> None:
    # The law alone on the ideal plant e1'' = u (no disturbance, Theta_d-ddot = 0: the raw
    # step, nothing shaped). The step puts e1 = -3 deg with e2 = 0 and s = 0: the vehicle is
    # on the surface, the reaching term mu (...) is 0 and stays 0, so no mu can speed it up;
    # the error follows e1'' = g1 + g2, and its 2 % settling time is ln(50) / |slow pole| to
    # within the pole's drift over 3..0.06 deg: 2.8-3.6 s, far from the paper's 0.13-0.46 s.
    law = FxTISMCLaw(_table1_law())
    e1, e2 = np.full(3, -STEP), np.zeros(3)
    law.reset(e2)
    z = np.zeros(3)
    t, settled_at = 0.0, math.nan
    while t < 8.0:
        u, s = law.step(e1, e2, z, z, DT)
        assert np.all(np.abs(s) < 1e-9)  # on the surface throughout
        e2 = e2 + DT * u
        e1 = e1 + DT * e2
        t += DT
        if abs(e1[0]) > 0.02 * STEP:
            settled_at = math.nan
        elif math.isnan(settled_at):
            settled_at = t
    bounds = [math.log(50) / -_secant_poles(math.radians(e))[1] for e in (3.0, 0.06)]
    assert min(bounds) * 0.9 < settled_at < max(bounds) * 1.1, (settled_at, bounds)
    assert settled_at > 2.5


def test_ndi_step_definition_takes_e1_against_the_raw_step() -> None:
    # NDI's u = Theta_d-ddot - kd e2 - kp e1: on the first tick after the step the raw e1 is
    # -3 deg while the shaped one is (almost) 0; the moments differ by J kp (3 deg) per axis
    # (the attitude is level, so W = I and no kinematic term enters)
    m_step = _first_moment_after_step("ndi", "step")
    m_shaped = _first_moment_after_step("ndi", "shaped")
    g = config.load(controller_config("ndi"), ControllerConfig).gains
    kp = g.omega_n_rad_s ** 2
    assert_allclose(m_step - m_shaped, np.diag(J) * kp * STEP, rtol=0.02)


@pytest.mark.parametrize("name", ["fxtdo-fxtismc", "ftdo-ntsmc", "ndi"])
def test_step_definition_pushes_harder_at_the_step(name: str) -> None:
    m_step = _first_moment_after_step(name, "step")
    m_shaped = _first_moment_after_step(name, "shaped")
    assert np.all(m_step > m_shaped)  # towards the new attitude at once
    assert np.all(np.abs(m_step - m_shaped) > 0.05)  # N m: not the TD's first sample


def _errors(definition: Literal["step", "shaped"]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    from hitl_bridge.experiments.reproduce import scenario_path
    from hitl_bridge.experiments.runner import build, run_direct
    from hitl_bridge.experiments.scenario import load_scenario

    sc = load_scenario(scenario_path("step_rw_clean"))
    sc = dataclasses.replace(sc, reference=dataclasses.replace(sc.reference,
                                                               definition=definition))
    d = run_direct(build(sc)).as_dict()
    return d["t_s"], {ax: np.abs(d[f"{ax}_deg"] - d[f"{ax}_ref_deg"])
                      for ax in ("roll", "pitch", "yaw")}


@pytest.mark.slow
def test_raw_step_tail_decays_at_the_slow_pole() -> None:
    # FxTDO-FxTISMC, Table 1 gains, the paper's RW step on the raw reference: from 1 to 3 s
    # after the step the error decays as exp(lambda t) with lambda within [-2.0, -0.9] rad/s
    # on every axis: the slow pole -1.13, made somewhat faster by the fractional exponents
    # (|e|^(0.905 - 1) = 1.4 at 0.03 deg)
    t, e = _errors("step")
    window = (t >= 3.0) & (t <= 5.0)
    for ax, err in e.items():
        rate = np.polyfit(t[window], np.log(err[window]), 1)[0]
        assert -2.0 <= rate <= -0.9, (ax, rate)
        # 1 s after the step the error is still more than 2 % of the step on some axis
    assert max(float(err[np.searchsorted(t, 3.0)]) for err in e.values()) > 0.02 * 3.0
