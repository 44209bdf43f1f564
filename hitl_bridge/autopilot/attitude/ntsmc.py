"""FTDO-NTSMC baseline (paper Section 4, ref. [16]), YAML ``type: ftdo-ntsmc``.

Nonsingular terminal sliding mode (Feng, Yu & Man 2002) on each Euler axis,

    s = e1 + (1/beta) sig^(p/q)(e2),            1 < p/q < 2,
    u = Theta_d-ddot - d_hat - beta (q/p) sig^(2 - p/q)(e2) + v,
    v = -k_s s - k_p sig^rho(s)      (reaching law: exponential + power rate, continuous),

so that s-dot = (p / (q beta)) |e2|^(p/q - 1) (v + d - d_hat). The exponent 2 - p/q is positive:
no negative power of e2 appears (the "nonsingular" part). d_hat comes from a first-order Levant
(super-twisting) finite-time observer of Theta-ddot = u + d
(:class:`~hitl_bridge.autopilot.attitude.observer.LevantObserver`). The reference triple comes
from the same Han TD as the other controllers; M_c from u as in the FxTISMC (same
``compensate_kinematics`` choice).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.autopilot.attitude.controller import (
    STATUS_OK,
    AttitudeInput,
    add_moment_shortfall,
    check_inputs,
    euler_rates,
    moment_from_euler_accel,
    raise_status,
    register_controller,
)
from hitl_bridge.autopilot.attitude.differentiator import (
    TD_ACC,
    TD_X1,
    TD_X2,
    check_td_params,
    td_reset,
    td_step,
)
from hitl_bridge.autopilot.attitude.fixed_time import sig_scalar
from hitl_bridge.autopilot.attitude.observer import (
    LEV_Z1,
    LevantGains,
    TdGains,
    levant_reset,
    levant_step,
)
from hitl_bridge.core.config import Invalid, num
from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.rotations import wrap_pi_nb

F64 = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class NtsmcGains:
    """``gains:`` of ``type: ftdo-ntsmc``. p, q positive integers with 1 < p/q < 2."""

    beta: float = num(gt=0)
    p: int = num(gt=0)
    q: int = num(gt=0)
    k_s: float = num(ge=0)
    k_p: float = num(gt=0)
    rho: float = num(gt=0, lt=1)
    observer: LevantGains
    reference_td: TdGains
    compensate_kinematics: bool = True
    #: what e1 is taken against: "shaped" (the default), the tracking differentiator's
    #: smoothed Theta_d; "step", Theta_d as commanded, the paper's e1 = Theta - Theta_d (the
    #: differentiator then supplies Theta_d-dot and Theta_d-ddot only, paper Remark 3)
    reference: Literal["shaped", "step"] = "shaped"

    def validate(self) -> None:
        if not 1.0 < self.p / self.q < 2.0:
            raise Invalid("p", "p and q with 1 < p/q < 2", f"p/q = {self.p}/{self.q}")


ROWS = PackedLayout("FTDO-NTSMC state rows", [
    ("ref", 3, "reference tracking differentiator (x1, x2, acc)"),
    ("lev", 3, "Levant differentiator (z0, z1, v)"),
    ("flag", 1, "flags"),
    ("u", 1, "last command u, rad/s^2"),
    ("s", 1, "sliding variable s"),
])
R_REF = ROWS.offset("ref")
R_LEV = ROWS.offset("lev")
R_FLAG = ROWS.offset("flag")
R_U = ROWS.offset("u")
R_S = ROWS.offset("s")
N_ROWS = ROWS.size
PARAMS = PackedLayout("FTDO-NTSMC parameters", [
    ("beta", 1, "beta"), ("pq", 1, "p / q"), ("ks", 1, "k_s"), ("kp", 1, "k_p"), ("rho", 1, "rho"),
    ("l", 1, "Lipschitz constant L"), ("lam0", 1, "lambda_0"), ("lam1", 1, "lambda_1"),
    ("rref", 1, "reference differentiator r"), ("h0ref", 1, "reference differentiator h_0"),
    ("comp", 1, "shortfall compensation on / off"), ("ryaw", 1, "yaw reference differentiator r"),
    ("step", 1, "e1 against the raw step Theta_d (1) or the shaped reference (0)"),
])
Q_BETA = PARAMS.offset("beta")
Q_PQ = PARAMS.offset("pq")
Q_KS = PARAMS.offset("ks")
Q_KP = PARAMS.offset("kp")
Q_RHO = PARAMS.offset("rho")
Q_L = PARAMS.offset("l")
Q_LAM0 = PARAMS.offset("lam0")
Q_LAM1 = PARAMS.offset("lam1")
Q_RREF = PARAMS.offset("rref")
Q_H0REF = PARAMS.offset("h0ref")
Q_COMP = PARAMS.offset("comp")
Q_RYAW = PARAMS.offset("ryaw")
Q_STEP = PARAMS.offset("step")


@njit(cache=True)
def ntsmc_step(st: F64, theta: F64, omega: F64, theta_d: F64, dt: float, P: F64, J: F64,
               out: F64) -> int:
    """One FTDO-NTSMC step; moment command (3,) N m FRD into ``out``; returns a status."""
    status = check_inputs(theta, omega, theta_d, theta_d, dt)
    if status != STATUS_OK:
        return status
    thd = np.empty(3)
    euler_rates(theta, omega, thd)
    ref = st[R_REF:R_REF + 3]
    lev = st[R_LEV:R_LEV + 3]
    if st[R_FLAG, 0] == 0.0:
        td_reset(ref, theta_d)
        levant_reset(lev, thd)
        st[R_FLAG, 0] = 1.0
    else:
        levant_step(lev, thd, st[R_U], dt, P[Q_L], P[Q_LAM0], P[Q_LAM1])
    td_step(ref, theta_d, P[Q_RREF], P[Q_H0REF], dt, True, P[Q_RYAW])
    beta, pq = P[Q_BETA], P[Q_PQ]
    u = st[R_U]
    raw = P[Q_STEP] != 0.0
    for i in range(3):
        d1 = theta[i] - (theta_d[i] if raw else ref[TD_X1, i])
        e1 = wrap_pi_nb(d1) if i == 2 else d1
        e2 = thd[i] - ref[TD_X2, i]
        s = e1 + sig_scalar(e2, pq) / beta
        v = -P[Q_KS] * s - P[Q_KP] * sig_scalar(s, P[Q_RHO])
        u[i] = ref[TD_ACC, i] - lev[LEV_Z1, i] - beta / pq * sig_scalar(e2, 2.0 - pq) + v
        st[R_S, i] = s
    moment_from_euler_accel(theta, thd, omega, u, J, P[Q_COMP] != 0.0, out)
    return STATUS_OK


@register_controller("ftdo-ntsmc")
class FtdoNtsmc:
    """FTDO-NTSMC. ``inertia_J`` (3, 3) kg m^2 FRD; ``dt_s`` the nominal step."""

    Gains = NtsmcGains
    name = "ftdo-ntsmc"

    def __init__(self, gains: NtsmcGains, inertia_J: F64, dt_s: float) -> None:
        check_td_params(gains.reference_td.r, gains.reference_td.h0_s, dt_s)
        self.gains = gains
        self._P = self._params(gains)
        self._J = np.ascontiguousarray(inertia_J, dtype=np.float64)
        self._J_inv: F64 = np.ascontiguousarray(np.linalg.inv(self._J), dtype=np.float64)
        self._st = np.zeros((N_ROWS, 3))
        self._out = np.zeros(3)

    @staticmethod
    def _params(gains: NtsmcGains) -> F64:
        g, o, td = gains, gains.observer, gains.reference_td
        return np.array([g.beta, g.p / g.q, g.k_s, g.k_p, g.rho, o.lipschitz, o.lambda0,
                         o.lambda1, td.r, td.h0_s, 1.0 if g.compensate_kinematics else 0.0,
                         td.r_yaw or -1.0, 1.0 if g.reference == "step" else 0.0])

    def set_gains(self, gains: NtsmcGains) -> None:
        """Use ``gains`` from the next step on (in flight: the state is kept; the flat
        parameter array is rewritten in place)."""
        self._P[:] = self._params(gains)
        self.gains = gains

    def reset(self, theta_rad: F64, omega_frd_rad_s: F64) -> None:
        """Forget everything; the next step starts the TD and the observer afresh."""
        del theta_rad, omega_frd_rad_s
        self._st[:] = 0.0

    def step(self, inp: AttitudeInput) -> F64:
        """(3,) moment command, N m, FRD. Raises AttitudeInputError (state untouched)."""
        if inp.moment_shortfall_frd_n_m is not None and self._st[R_FLAG, 0] != 0.0:
            # the Levant observer integrates the input actually applied (see AttitudeInput)
            add_moment_shortfall(inp.theta_rad, inp.moment_shortfall_frd_n_m, self._J_inv,
                                 self._st[R_U])
        status = ntsmc_step(self._st, inp.theta_rad, inp.omega_frd_rad_s, inp.theta_d_rad,
                            inp.dt_s, self._P, self._J, self._out)
        if status:
            raise_status(self.name, status)
        return self._out.copy()

    @property
    def s_rad(self) -> F64:
        """Sliding variable (3,) rad of the last step."""
        return np.array(self._st[R_S], dtype=np.float64)

    @property
    def d_hat_rad_s2(self) -> F64:
        """Disturbance estimate (3,) rad/s^2."""
        return np.array(self._st[R_LEV + LEV_Z1], dtype=np.float64)

    @property
    def u_rad_s2(self) -> F64:
        """Converted input u (3,) rad/s^2 of the last step."""
        return np.array(self._st[R_U], dtype=np.float64)
