"""The attitude controllers on their own model, and their step cost.

* :func:`step_response` flies one controller on the attitude model the controllers assume
  (MODEL.md eq. 10 in RW hover, no aerodynamics: Theta_dot = R2 omega,
  J omega-dot = -omega x J omega + M_c + M_d; with the kinematic terms compensated this is
  Theta-ddot = u + R2 J^-1 M_d), integrated with RK4 at ``substeps`` per control step, the
  command held between steps. It is independent of the full plant in ``sim/``.
* :func:`step_metrics`: settling time (2 % band of the step, the MODEL.md choice) and overshoot.
* :func:`run`: the benchmark, ``attitude_step_us_<name>`` = microseconds per controller step
  (the shell with its numba kernel, for a prepared :class:`AttitudeInput`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.autopilot.attitude.controller import (
    AttitudeController,
    AttitudeInput,
    make_controller,
)
from hitl_bridge.core.paths import CONFIG_DIR

F64 = NDArray[np.float64]

CONTROLLER_DIR = CONFIG_DIR / "controllers"
#: YAML files of the built-in controllers, by the name used in benchmark keys.
CONTROLLER_FILES = {
    "fxtdo_fxtismc": CONTROLLER_DIR / "fxtdo_fxtismc.yaml",
    "ndi": CONTROLLER_DIR / "ndi.yaml",
    "ftdo_ntsmc": CONTROLLER_DIR / "ftdo_ntsmc.yaml",
}
#: The vehicle's inertia (configs/vehicles/dual_system_hybrid.yaml), kg m^2 FRD.
J_VEHICLE = np.array([[0.8244, 0.0, -0.1204], [0.0, 1.135, 0.0], [-0.1204, 0.0, 1.759]])


@njit(cache=True)
def _deriv(x: F64, m: F64, J: F64, Jinv: F64, out: F64) -> None:
    phi, th = x[0], x[1]
    p, q, r = x[3], x[4], x[5]
    sphi, cphi, cth, tth = math.sin(phi), math.cos(phi), math.cos(th), math.tan(th)
    out[0] = p + sphi * tth * q + cphi * tth * r
    out[1] = cphi * q - sphi * r
    out[2] = (sphi * q + cphi * r) / cth
    h = J @ x[3:6]
    tau = np.empty(3)
    tau[0] = m[0] - (q * h[2] - r * h[1])
    tau[1] = m[1] - (r * h[0] - p * h[2])
    tau[2] = m[2] - (p * h[1] - q * h[0])
    out[3:6] = Jinv @ tau


@njit(cache=True)
def rigid_attitude_rk4(x: F64, m_c: F64, t0: float, dt: float, n: int, J: F64, Jinv: F64,
                       md_bias: F64, md_amp: F64, md_w: F64) -> None:
    """Advance x = [Theta (rad), omega_frd (rad/s)] over ``dt`` in ``n`` RK4 substeps, in place.

    Moment = m_c (held) + M_d(t), M_d = md_bias + md_amp cos(md_w t) elementwise, N m FRD.
    """
    h = dt / n
    k1, k2, k3, k4 = np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    m = np.empty(3)
    t = t0
    for _ in range(n):
        for i in range(3):
            m[i] = m_c[i] + md_bias[i] + md_amp[i] * math.cos(md_w[i] * t)
        _deriv(x, m, J, Jinv, k1)
        for i in range(3):
            m[i] = m_c[i] + md_bias[i] + md_amp[i] * math.cos(md_w[i] * (t + 0.5 * h))
        _deriv(x + 0.5 * h * k1, m, J, Jinv, k2)
        _deriv(x + 0.5 * h * k2, m, J, Jinv, k3)
        for i in range(3):
            m[i] = m_c[i] + md_bias[i] + md_amp[i] * math.cos(md_w[i] * (t + h))
        _deriv(x + h * k3, m, J, Jinv, k4)
        x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t += h


@dataclass(frozen=True)
class Response:
    """A simulated run: time (N,) s, Euler angles (N, 3) rad, commands (N, 3) N m FRD."""

    t_s: F64
    theta_rad: F64
    moment_n_m: F64


def step_response(ctrl: AttitudeController, J: F64 = J_VEHICLE, dt_s: float = 0.001,
                  t_end_s: float = 10.0, t_step_s: float = 2.0, step_deg: float = 3.0,
                  md_bias_n_m: F64 | None = None, md_amp_n_m: F64 | None = None,
                  md_w_rad_s: F64 | None = None, substeps: int = 2) -> Response:
    """Theta_d = 0 before ``t_step_s``, ``step_deg`` on all three axes after (MODEL.md
    Metrics), starting level at rest; optional disturbance moment M_d (see RK4 doc)."""
    z3 = np.zeros(3)
    bias = z3 if md_bias_n_m is None else np.asarray(md_bias_n_m, float)
    amp = z3 if md_amp_n_m is None else np.asarray(md_amp_n_m, float)
    w = z3 if md_w_rad_s is None else np.asarray(md_w_rad_s, float)
    J = np.ascontiguousarray(J, dtype=np.float64)
    Jinv = np.asarray(np.linalg.inv(J), dtype=np.float64)
    n = int(round(t_end_s / dt_s)) + 1
    x = np.zeros(6)
    ctrl.reset(x[:3].copy(), x[3:].copy())
    t = np.arange(n, dtype=np.float64) * dt_s
    theta = np.empty((n, 3))
    moment = np.empty((n, 3))
    target = np.full(3, math.radians(step_deg))
    for k in range(n):
        th_d = target if t[k] >= t_step_s - 1e-12 else z3
        theta[k] = x[:3]
        m_c = ctrl.step(AttitudeInput(x[:3].copy(), x[3:].copy(), th_d, dt_s))
        moment[k] = m_c
        rigid_attitude_rk4(x, m_c, t[k], dt_s, substeps, J, Jinv, bias, amp, w)
    return Response(t, theta, moment)


def step_metrics(resp: Response, t_step_s: float = 2.0, step_deg: float = 3.0,
                 band: float = 0.02) -> tuple[F64, F64]:
    """(settling time (3,) s after the step, overshoot (3,) % of the step) per axis.

    Settling: the last time |Theta - target| > band * step, measured from ``t_step_s``;
    inf if it never settles before the end of the run.
    """
    target = math.radians(step_deg)
    after = resp.t_s >= t_step_s - 1e-12
    t = resp.t_s[after]
    err = resp.theta_rad[after] - target
    settle = np.empty(3)
    over = np.empty(3)
    for i in range(3):
        out_idx = np.nonzero(np.abs(err[:, i]) > band * target)[0]
        if out_idx.size == 0:
            settle[i] = 0.0
        elif out_idx[-1] == err.shape[0] - 1:
            settle[i] = math.inf
        else:
            settle[i] = t[out_idx[-1] + 1] - t_step_s
        over[i] = max(0.0, float(err[:, i].max())) / target * 100.0
    return settle, over


def run() -> dict[str, float | int]:
    """Microseconds per attitude-controller step, each built from its YAML at 250 Hz."""
    figures: dict[str, float | int] = {}
    rng = np.random.default_rng(0)
    n = 20000
    inputs = [AttitudeInput(rng.normal(0, 0.1, 3), rng.normal(0, 0.3, 3),
                            rng.normal(0, 0.1, 3), 0.004) for _ in range(64)]
    for name, path in CONTROLLER_FILES.items():
        ctrl = make_controller(path, J_VEHICLE, 0.004)
        ctrl.reset(np.zeros(3), np.zeros(3))
        for inp in inputs:  # compile / warm up
            ctrl.step(inp)
        best = math.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for k in range(n):
                ctrl.step(inputs[k & 63])
            best = min(best, (time.perf_counter() - t0) / n)
        figures[f"attitude_step_us_{name}"] = best * 1e6
    return figures
