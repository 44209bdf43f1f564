"""The three attitude controllers on their own model: fair step, chattering, bad input, config."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hitl_bridge.autopilot.attitude.controller import (
    AttitudeInput,
    AttitudeInputError,
    ControllerConfig,
    make_controller,
)
from hitl_bridge.bench.attitude import (
    CONTROLLER_FILES,
    J_VEHICLE,
    step_metrics,
    step_response,
)
from hitl_bridge.core import config
from hitl_bridge.core.config import ConfigError

DT = 0.001


@pytest.fixture(scope="module")
def steps() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for name, path in CONTROLLER_FILES.items():
        ctrl = make_controller(path, J_VEHICLE, DT)
        resp = step_response(ctrl, dt_s=DT, t_end_s=8.0, t_step_s=0.0)
        out[name] = step_metrics(resp, t_step_s=0.0)
    return out


def test_unshaped_step_follows_the_sliding_manifold(
        steps: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    # A step at reset (no reference TD) shows each law's own error dynamics. The fair tuning of
    # the baselines is made on the full plant (tests/experiments/test_closed_loop.py, the YAML
    # comments).
    for name, (settle, over) in steps.items():
        print(f"{name:14s} 3 deg step (2 % band) settling {settle.round(3)} s, "
              f"overshoot {over.round(3)} %")
    ref = steps["fxtdo_fxtismc"][0].max()
    assert 2.5 < ref < 4.5  # Table 1 gains: sliding dynamics ~ lambda^2 + 10 lambda + 10
    for _name, (_settle, over) in steps.items():
        assert np.all(over < 1.0)  # % of the step


def test_shaped_step_follows_reference_profile() -> None:
    # With the reference TD (r = 2 rad/s^2) the same nominal step is flown along the TD's
    # profile by all three: time-optimal 2 sqrt(step / r) = 0.32 s, then within the band.
    for name, path in CONTROLLER_FILES.items():
        ctrl = make_controller(path, J_VEHICLE, DT)
        settle, over = step_metrics(step_response(ctrl, dt_s=DT, t_end_s=4.0, t_step_s=1.0),
                                    t_step_s=1.0)
        print(f"{name:14s} shaped step: settling {settle.round(3)} s, overshoot {over.round(2)} %")
        assert np.all(settle < 2 * math.sqrt(math.radians(3) / 2.0) * 1.2)
        assert np.all(over < 2.0)


@pytest.mark.parametrize("name", list(CONTROLLER_FILES))
def test_no_chattering_under_constant_disturbance(name: str) -> None:
    ctrl = make_controller(CONTROLLER_FILES[name], J_VEHICLE, DT)
    resp = step_response(ctrl, dt_s=DT, t_end_s=6.0, t_step_s=0.5,
                         md_bias_n_m=np.array([0.2, 0.1, 0.2]))
    tail = resp.moment_n_m[-2000:]  # the last 2 s, long after convergence
    tv = np.abs(np.diff(tail, axis=0)).sum(axis=0)
    print(f"{name:14s} command total variation over the last 2 s: {tv.round(5)} N m")
    if name == "ftdo_ntsmc":
        # Discrete chattering, inherent to the baseline: per step the Levant observer's sign
        # term moves d_hat by lambda0 L dt, and the reaching term k_p sig^0.5(s) sits in a
        # discrete limit cycle |s| ~ (k_p dt)^2 that moves u by ~2 k_p^2 dt; the law's
        # sig^(1/3)(e2) term adds one of the same order. Bound: twice the sum, times J_max,
        # every step for the 2 s (measured: 38-89 N m against a bound of 165 N m).
        g = config.load(CONTROLLER_FILES[name], ControllerConfig).gains
        per_step = (g.observer.lambda0 * g.observer.lipschitz + 2.0 * g.k_p**2) * DT
        assert np.all(tv < 2.0 * 2000 * 1.76 * per_step)
    else:
        # continuous laws: no limit cycle once converged; what is left is the monotone tail of
        # the convergence (NDI's slow PD under a constant disturbance): < 0.01 N m in 2 s
        assert np.all(tv < 1e-2)
    # and the disturbance is rejected except by NDI (no estimate of M_d): attitude held
    err = np.degrees(resp.theta_rad[-1]) - 3.0
    if name == "fxtdo_fxtismc":
        assert_allclose(err, 0.0, atol=1e-3)  # deg
    elif name == "ftdo_ntsmc":
        assert_allclose(err, 0.0, atol=0.05)  # deg: still in its slow creep (see its YAML)


@pytest.mark.parametrize("name", list(CONTROLLER_FILES))
def test_bad_input_refused_and_state_kept(name: str) -> None:
    a = make_controller(CONTROLLER_FILES[name], J_VEHICLE, DT)
    b = make_controller(CONTROLLER_FILES[name], J_VEHICLE, DT)
    z = np.zeros(3)
    for c in (a, b):
        c.reset(z, z)
    good = AttitudeInput(np.array([0.01, 0.02, 0.03]), np.array([0.1, 0.0, -0.1]),
                         np.full(3, 0.05), DT)
    a.step(good)
    b.step(good)
    bad = [
        AttitudeInput(np.array([np.nan, 0.0, 0.0]), z, z, DT),
        AttitudeInput(z, np.array([0.0, np.inf, 0.0]), z, DT),
        AttitudeInput(z, z, np.array([0.0, 0.0, np.nan]), DT),
        AttitudeInput(z, z, z, float("nan")),
        AttitudeInput(z, z, z, -DT),
        AttitudeInput(np.zeros(2), z, z, DT),
        AttitudeInput(np.array([0.0, math.pi / 2, 0.0]), z, z, DT),
    ]
    for inp in bad:
        with pytest.raises(AttitudeInputError):
            a.step(inp)
    # the refused steps left no trace: a and b give the same command, bit for bit
    assert np.array_equal(a.step(good), b.step(good))


def test_configs_load_and_gains_are_strict(tmp_path: Path) -> None:
    for path in CONTROLLER_FILES.values():
        cfg: ControllerConfig = config.load(path, ControllerConfig)
        assert isinstance(cfg, ControllerConfig)
        assert type(cfg.gains).__name__.endswith("Gains")
    text = Path(CONTROLLER_FILES["fxtdo_fxtismc"]).read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("    mu: 20.0", "    mu: 20.0\n    nu: 1.0"))
    with pytest.raises(ConfigError, match=r"gains\.controller\.nu"):
        config.load(bad)
    bad.write_text(text.replace("    sigma: 0.1", "    sigma: 1.5"))
    with pytest.raises(ConfigError, match=r"gains\.controller\.sigma"):
        config.load(bad)
    bad.write_text(text.replace("type: fxtdo-fxtismc", "type: pid"))
    with pytest.raises(ConfigError, match="type"):
        config.load(bad)
    nt = Path(CONTROLLER_FILES["ftdo_ntsmc"]).read_text()
    bad.write_text(nt.replace("  p: 5", "  p: 7"))  # p/q = 7/3 > 2
    with pytest.raises(ConfigError, match=r"gains\.p"):
        config.load(bad)
    with pytest.raises(ValueError, match="h0"):
        make_controller(CONTROLLER_FILES["ndi"], J_VEHICLE, 0.05)  # h0 = 20 ms < h = 50 ms


def test_anti_windup_freezes_the_integral() -> None:
    ctrl = make_controller(CONTROLLER_FILES["fxtdo_fxtismc"], J_VEHICLE, DT)
    z = np.zeros(3)
    ctrl.reset(z, z)
    th_d = np.full(3, 0.05)
    ctrl.step(AttitudeInput(z, z, th_d, DT))
    integ = cast(Any, ctrl)._st[11].copy()  # noqa: SLF001 - white-box check of the frozen integral
    for _ in range(50):
        ctrl.step(AttitudeInput(z, z, th_d, DT, saturated=True))
    assert np.array_equal(cast(Any, ctrl)._st[11], integ)
    ctrl.step(AttitudeInput(z, z, th_d, DT))
    assert not np.array_equal(cast(Any, ctrl)._st[11], integ)
