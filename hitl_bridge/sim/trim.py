"""Trim points of the plant, solved with scipy on the kernel's own derivatives.

* :func:`hover_trim`: level hover at rest — throttles of the four lift rotors that zero the
  linear and angular accelerations (pusher off, surfaces neutral).
* :func:`cruise_trim`: wings-level, straight, level flight at a given airspeed, lift rotors off:
  α, δ_e and pusher throttle balance the longitudinal axes with θ = α (flight path γ = 0).
  The pusher's reaction torque rolls the vehicle, so the lateral axes are trimmed too (β, δ_a,
  δ_r); with a symmetric airframe they come out small.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.core.rotations import euler_to_quat
from hitl_bridge.model.layout import (
    N_OUT,
    N_ROTORS,
    N_STATE,
    P_ROTOR,
    P_SURF_MAX,
    R_KB,
    R_KM,
    R_STRIDE,
    X_OMEGA,
    X_POS,
    X_Q,
    X_ROTOR,
    X_SURF,
    X_VEL,
    zero_wind,
)
from hitl_bridge.sim.plant import air_density, derivatives

F64 = NDArray[np.float64]


class TrimError(RuntimeError):
    """The trim solver did not find a point within the actuator limits and tolerance."""


@dataclass(frozen=True)
class TrimPoint:
    """A trimmed state and the inputs that hold it.

    x (21,) plant state with rotor speeds and surfaces at their steady values; inputs (8,)
    ActuatorInputs values; residual (6,) [v̇_b m/s², ω̇ rad/s²] at the solution.
    """

    x: F64
    inputs: F64
    residual: F64
    alpha_rad: float = 0.0
    beta_rad: float = 0.0
    delta_e_rad: float = 0.0
    delta_a_rad: float = 0.0
    delta_r_rad: float = 0.0


def _rotor_speed(p: F64, i: int, throttle: float) -> float:
    base = P_ROTOR + i * R_STRIDE
    return float(p[base + R_KM] * throttle + p[base + R_KB])


def _residual(x: F64, p: F64) -> F64:
    out = np.zeros(N_OUT)
    xdot = np.zeros(N_STATE)
    rho = air_density(x, p, out)
    derivatives(x, zero_wind(), rho, p, xdot, out)
    return np.concatenate((xdot[X_VEL:X_VEL + 3], xdot[X_OMEGA:X_OMEGA + 3]))


def hover_trim(p: F64, altitude_m: float = 10.0, tol: float = 1e-12) -> TrimPoint:
    """Hover at rest, level, ``altitude_m`` above home: lift throttles (4,) solved by least
    squares on the kernel derivatives (p: packed parameters). Raises :class:`TrimError`."""
    x = np.zeros(N_STATE)
    x[X_POS + 2] = -altitude_m
    x[X_Q] = 1.0

    def state(th: F64) -> F64:
        xs = x.copy()
        for i in range(4):
            xs[X_ROTOR + i] = _rotor_speed(p, i, float(th[i]))
        return xs

    def fun(th: F64) -> F64:
        return _residual(state(th), p)

    from scipy.optimize import least_squares  # 1.3 s to import: only when a trim is solved

    sol = least_squares(fun, np.full(4, 0.5), bounds=(0.0, 1.0), xtol=1e-15, ftol=1e-15,
                        gtol=1e-15, method="trf")
    res = fun(sol.x)
    if not np.all(np.abs(res) < tol):
        raise TrimError(f"hover trim failed: residual {res}")
    inputs = np.zeros(8)
    inputs[:4] = sol.x
    return TrimPoint(x=state(sol.x), inputs=inputs, residual=res)


def cruise_trim(p: F64, airspeed_m_s: float, altitude_m: float = 50.0,
                tol: float = 1e-10) -> TrimPoint:
    """Straight and level flight at ``airspeed_m_s`` (calm air), lift rotors off.

    Unknowns α, β, δ_e, δ_a, δ_r, pusher throttle; attitude θ = α, φ = ψ = 0; ω = 0.
    Raises :class:`TrimError` when no point within the limits zeroes the residual to ``tol``.
    """
    if not airspeed_m_s > 0.0:
        raise ValueError(f"airspeed_m_s must be > 0, got {airspeed_m_s}")

    def state(z: F64) -> tuple[F64, F64]:
        alpha, beta, d_e, d_a, d_r, thr = (float(v) for v in z)
        xs = np.zeros(N_STATE)
        xs[X_POS + 2] = -altitude_m
        xs[X_VEL:X_VEL + 3] = airspeed_m_s * np.array(
            [np.cos(alpha) * np.cos(beta), np.sin(beta), np.sin(alpha) * np.cos(beta)])
        xs[X_Q:X_Q + 4] = euler_to_quat(0.0, alpha, 0.0)
        xs[X_ROTOR + N_ROTORS - 1] = _rotor_speed(p, N_ROTORS - 1, thr)
        xs[X_SURF:X_SURF + 3] = (d_a, d_e + d_r, d_e - d_r)  # A-tail unmix
        u = np.zeros(8)
        u[4] = thr
        u[5:8] = xs[X_SURF:X_SURF + 3]
        return xs, u

    def fun(z: F64) -> F64:
        return _residual(state(z)[0], p)

    lim = float(min(p[P_SURF_MAX:P_SURF_MAX + 3]))
    lo = np.array([-0.4, -0.3, -lim, -lim, -lim, 0.0])
    hi = np.array([0.4, 0.3, lim, lim, lim, 1.0])
    from scipy.optimize import least_squares

    sol = least_squares(fun, np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.3]), bounds=(lo, hi),
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, method="trf", x_scale="jac")
    xs, u = state(sol.x)
    res = fun(sol.x)
    if not np.all(np.abs(res) < tol) or np.any(np.abs(u[5:8]) > p[P_SURF_MAX:P_SURF_MAX + 3]):
        raise TrimError(f"cruise trim at {airspeed_m_s} m/s failed: residual {res}")
    alpha, beta, d_e, d_a, d_r, _ = (float(v) for v in sol.x)
    return TrimPoint(x=xs, inputs=u, residual=res, alpha_rad=alpha, beta_rad=beta,
                     delta_e_rad=d_e, delta_a_rad=d_a, delta_r_rad=d_r)
