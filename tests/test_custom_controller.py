"""A fourth controller is one class and one YAML file (the README's example, flown here)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.attitude import AttitudeInput, register_controller
from hitl_bridge.core.config import num
from hitl_bridge.experiments import metrics
from hitl_bridge.experiments.runner import build, run_direct
from hitl_bridge.experiments.scenario import load_scenario


@dataclass(frozen=True, kw_only=True)
class PdGains:
    kp: float = num(gt=0)  # 1/s^2
    kd: float = num(gt=0)  # 1/s


@register_controller("pd-example")
class PdExample:
    """Euler-angle PD with gyroscopic compensation: M = J (kp e + kd e_dot) + w x J w."""

    Gains = PdGains

    def __init__(self, gains: PdGains, inertia_J: NDArray[np.float64], dt_s: float) -> None:
        self.g, self.J = gains, np.asarray(inertia_J)

    def reset(self, theta_rad: NDArray[np.float64], omega_frd_rad_s: NDArray[np.float64]) -> None:
        pass

    def step(self, inp: AttitudeInput) -> NDArray[np.float64]:
        e = inp.theta_d_rad - inp.theta_rad
        e[2] = (e[2] + np.pi) % (2 * np.pi) - np.pi
        w = inp.omega_frd_rad_s
        acc = self.g.kp * e - self.g.kd * w
        return np.asarray(self.J @ acc + np.cross(w, self.J @ w), dtype=np.float64)


def test_a_user_controller_flies_the_rw_step(tmp_path: Path) -> None:
    yaml_file = tmp_path / "pd_example.yaml"
    yaml_file.write_text("kind: controller\ntype: pd-example\ngains: {kp: 100.0, kd: 20.0}\n")
    sc = load_scenario("configs/scenarios/step_rw_clean.yaml", controller=str(yaml_file))
    run = build(sc)
    assert type(run.autopilot.attitude).__name__ == "PdExample"
    log = run_direct(run)
    for ax in ("roll", "pitch", "yaw"):
        y, ref = log.column(f"{ax}_deg"), log.column(f"{ax}_ref_deg")
        rmse = metrics.rmse(y - ref)
        print(f"pd-example {ax}: RMSE {rmse:.3f} deg")
        # a critically damped 10 rad/s PD without integral action: it follows the 3 deg step
        # but keeps an offset against the hover drift's aerodynamic moments (~1 deg)
        assert np.all(np.isfinite(y))
        assert rmse < 1.0
        assert abs(y[-1] - ref[-1]) < 1.5
