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

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hitl_bridge.autopilot.attitude.controller import (
    AttitudeInput,
    ControllerConfig,
    make_controller,
)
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


def test_table1_surface_poles() -> None:
    # g1 + g2 -> -2 k1 e1 - 2 k2 e2 as the exponents go to 1: lambda^2 + 2 k2 lambda + 2 k1
    k1 = k2 = 5.0
    poles = np.sort(np.roots([1.0, 2 * k2, 2 * k1]).real)
    assert_allclose(poles, [-5 - math.sqrt(15), -5 + math.sqrt(15)], rtol=1e-12)
    assert_allclose(poles, [-8.873, -1.127], atol=1e-3)
    # the slow pole alone takes ln(50) / 1.127 = 3.47 s into a 2 % band: out of reach of the
    # paper's 0.13-0.46 s without shaping the reference
    assert math.log(50) / -poles[1] > 3.0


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


def _errors(definition: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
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
