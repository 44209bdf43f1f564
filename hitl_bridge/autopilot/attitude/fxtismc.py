"""FxTDO-FxTISMC: the paper's fixed-time integral sliding-mode attitude law (eqs. 13-15, 45)
with the fixed-time disturbance observer (eqs. 31-40), YAML ``type: fxtdo-fxtismc``.

Per step (all in one numba kernel, state in one (16, 3) array):

1. Theta_dot = R2(Theta) omega.
2. Han's TD on Theta_d -> (Theta_d, Theta_d-dot, Theta_d-ddot) = (x1, x2, fhan) (one
   second-order TD; see :mod:`hitl_bridge.autopilot.attitude.differentiator`).
3. FxTDO: auxiliary system advanced with the u applied over the last step, TD on y, d_hat.
4. e1 = Theta - Theta_d (yaw wrapped), e2 = Theta_dot - Theta_d-dot,
   s = e2 - I,  I-dot = g1(e) + g2(e)  (eq. 13; I(0) = e2(0) so that s(0) = 0),
   u = -mu (sig^(1-sigma)(s) + sig^(1+sigma)(s)) - d_hat + Theta_d-ddot + g1 + g2  (eq. 45).
5. M_c from u (:func:`~hitl_bridge.autopilot.attitude.controller.moment_from_euler_accel`); with
   ``compensate_kinematics`` (default) R2-dot omega and omega x J omega are cancelled from the
   measured state rather than left to the observer (the paper's choice is ``false``).

Anti-windup **(choice)**: while the allocator reports ``saturated`` the integral I is frozen
(conditional integration). Integrating g(e) then would build up a sliding-variable offset the
vehicle cannot follow and release it as overshoot when the actuators come back; freezing is the
simplest scheme that leaves the unsaturated law (and its fixed-time proof) untouched.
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
from hitl_bridge.autopilot.attitude.fixed_time import fxt_g, sig_scalar
from hitl_bridge.autopilot.attitude.observer import (
    OBS_D_HAT,
    OBS_NPAR,
    OBS_ROWS,
    FxtdoGains,
    TdGains,
    fxtdo_advance,
    fxtdo_params,
    fxtdo_reset,
    fxtdo_update,
)
from hitl_bridge.core.config import num
from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.rotations import wrap_pi_nb

F64 = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class FxtismcGains:
    """Sliding-mode gains (Table 1, controller column). k1, k2 > 0 (k1 lambda + k2 Hurwitz)."""

    k1: float = num(gt=0)
    k2: float = num(gt=0)
    mu: float = num(gt=0)
    sigma: float = num(gt=0, lt=1)
    upsilon: float = num(gt=0, lt=1)


@dataclass(frozen=True, kw_only=True)
class FxtdoFxtismcGains:
    """``gains:`` of ``type: fxtdo-fxtismc``."""

    controller: FxtismcGains
    observer: FxtdoGains
    reference_td: TdGains
    y_td: TdGains
    compensate_kinematics: bool = True
    #: what e1 is taken against: "shaped" (the default), the tracking differentiator's
    #: smoothed Theta_d; "step", Theta_d as commanded, the paper's e1 = Theta - Theta_d (the
    #: differentiator then supplies Theta_d-dot and Theta_d-ddot only, paper Remark 3)
    reference: Literal["shaped", "step"] = "shaped"


def reaching_time_bound_s(mu: float, sigma: float) -> float:
    """Eq. 51: s reaches 0 within (2^(sigma/2) + 2^(-sigma/2)) / (mu sigma) s, any s(0)."""
    return float((2.0 ** (sigma / 2) + 2.0 ** (-sigma / 2)) / (mu * sigma))


@njit(cache=True)
def fxtismc_law(e1: F64, e2: F64, integ: F64, d_hat: F64, theta_dd_d: F64, k1: float,
                k2: float, mu: float, sigma: float, upsilon: float, dt: float,
                saturated: bool, u_out: F64, s_out: F64) -> None:
    """Eqs. 13 and 45 for the 3 axes; advances the integral ``integ`` (3,) in place.

    e1 (rad), e2 (rad/s), d_hat and theta_dd_d (rad/s^2) are (3,); u_out (rad/s^2) and s_out
    (rad/s) are written. The integral is a left rectangle: with u held over the step, the
    sampled s then follows exactly s+ = s + dt (-mu(...) + d - d_hat), the Euler image of
    eq. 46, whatever g(e) does inside the step.
    """
    for i in range(3):
        s = e2[i] - integ[i]  # eq. 13
        g = fxt_g(e1[i], e2[i], k1, k2, upsilon)  # eqs. 14-15
        reach = sig_scalar(s, 1.0 - sigma) + sig_scalar(s, 1.0 + sigma)
        u_out[i] = -mu * reach - d_hat[i] + theta_dd_d[i] + g  # eq. 45
        s_out[i] = s
        if not saturated:  # anti-windup: conditional integration
            integ[i] += dt * g


class FxTISMCLaw:
    """The sliding-mode law alone (no observer, no TD): for tests and other compositions."""

    def __init__(self, gains: FxtismcGains) -> None:
        self.gains = gains
        self.integral = np.zeros(3)
        self._u = np.zeros(3)
        self._s = np.zeros(3)

    def reset(self, e2_rad_s: F64, s0_rad_s: F64 | float = 0.0) -> None:
        """Start with sliding variable ``s0`` (default 0, the paper's s(0) = 0), e2 (3,) rad/s."""
        self.integral[:] = np.asarray(e2_rad_s, float) - s0_rad_s

    def step(self, e1_rad: F64, e2_rad_s: F64, d_hat: F64, theta_dd_d: F64, dt_s: float,
             saturated: bool = False) -> tuple[F64, F64]:
        """(u (3,) rad/s^2, s (3,) rad/s) for errors e1 (3,) rad, e2 (3,) rad/s."""
        g = self.gains
        fxtismc_law(np.asarray(e1_rad, float), np.asarray(e2_rad_s, float), self.integral,
                    np.asarray(d_hat, float), np.asarray(theta_dd_d, float), g.k1, g.k2, g.mu,
                    g.sigma, g.upsilon, dt_s, saturated, self._u, self._s)
        return self._u.copy(), self._s.copy()


# ---- controller state rows and flat parameters
ROWS = PackedLayout("FxTISMC state rows", [
    ("ref", 3, "reference tracking differentiator (x1, x2, acc)"),
    ("obs", OBS_ROWS, "the FxTDO's rows"),
    ("int", 1, "integral of the sliding variable's power term"),
    ("uprev", 1, "previous command u, rad/s^2"),
    ("flag", 1, "flags"),
    ("s", 1, "sliding variable s, rad/s"),
])
R_REF = ROWS.offset("ref")
R_OBS = ROWS.offset("obs")
R_INT = ROWS.offset("int")
R_UPREV = ROWS.offset("uprev")
R_FLAG = ROWS.offset("flag")
R_S = ROWS.offset("s")
N_ROWS = ROWS.size
#: the law's parameters, after the observer's
PARAMS = PackedLayout("FxTISMC parameters", [
    ("k1", 1, "gain k_1"), ("k2", 1, "gain k_2"), ("mu", 1, "gain mu"), ("sig", 1, "power sigma"),
    ("ups", 1, "power upsilon"), ("rref", 1, "reference differentiator r"),
    ("h0ref", 1, "reference differentiator h_0"), ("comp", 1, "shortfall compensation on / off"),
    ("ryaw", 1, "yaw reference differentiator r"),
    ("step", 1, "e1 against the raw step Theta_d (1) or the shaped reference (0)"),
], start=OBS_NPAR)
Q_K1 = PARAMS.offset("k1")
Q_K2 = PARAMS.offset("k2")
Q_MU = PARAMS.offset("mu")
Q_SIG = PARAMS.offset("sig")
Q_UPS = PARAMS.offset("ups")
Q_RREF = PARAMS.offset("rref")
Q_H0REF = PARAMS.offset("h0ref")
Q_COMP = PARAMS.offset("comp")
Q_RYAW = PARAMS.offset("ryaw")
Q_STEP = PARAMS.offset("step")
N_PAR = PARAMS.end


@njit(cache=True)
def fxtdo_fxtismc_step(st: F64, theta: F64, omega: F64, theta_d: F64, dt: float,
                       saturated: bool, P: F64, J: F64, out: F64) -> int:
    """One full step; writes the moment command (3,) N m FRD to ``out``; returns a status.

    Nothing in ``st`` changes unless the status is STATUS_OK.
    """
    status = check_inputs(theta, omega, theta_d, theta_d, dt)
    if status != STATUS_OK:
        return status
    thd = np.empty(3)
    euler_rates(theta, omega, thd)
    ref = st[R_REF:R_REF + 3]
    obs = st[R_OBS:R_OBS + 8]
    pobs = P[0:OBS_NPAR]
    first = st[R_FLAG, 0] == 0.0
    if first:
        td_reset(ref, theta_d)
        fxtdo_reset(obs, theta, thd)
    else:
        fxtdo_advance(obs, st[R_UPREV], dt, pobs)
    td_step(ref, theta_d, P[Q_RREF], P[Q_H0REF], dt, True, P[Q_RYAW])
    fxtdo_update(obs, theta, thd, dt, pobs, thd, True)
    e1 = np.empty(3)
    e2 = np.empty(3)
    raw = P[Q_STEP] != 0.0
    for i in range(3):
        d1 = theta[i] - (theta_d[i] if raw else ref[TD_X1, i])
        e1[i] = wrap_pi_nb(d1) if i == 2 else d1
        e2[i] = thd[i] - ref[TD_X2, i]
    if first:
        for i in range(3):
            st[R_INT, i] = e2[i]  # s(0) = 0
        st[R_FLAG, 0] = 1.0
    u = st[R_UPREV]
    fxtismc_law(e1, e2, st[R_INT], obs[OBS_D_HAT], ref[TD_ACC], P[Q_K1], P[Q_K2], P[Q_MU],
                P[Q_SIG], P[Q_UPS], dt, saturated, u, st[R_S])
    moment_from_euler_accel(theta, thd, omega, u, J, P[Q_COMP] != 0.0, out)
    return STATUS_OK


@register_controller("fxtdo-fxtismc")
class FxtdoFxtismc:
    """The paper's controller. ``inertia_J`` (3, 3) kg m^2 FRD; ``dt_s`` the nominal step.

    Diagnostics after a step: :attr:`s_rad_s`, :attr:`d_hat_rad_s2`, :attr:`u_rad_s2`.
    """

    Gains = FxtdoFxtismcGains
    name = "fxtdo-fxtismc"

    def __init__(self, gains: FxtdoFxtismcGains, inertia_J: F64, dt_s: float) -> None:
        check_td_params(gains.reference_td.r, gains.reference_td.h0_s, dt_s)
        check_td_params(gains.y_td.r, gains.y_td.h0_s, dt_s)
        self.gains = gains
        self._P = self._params(gains)
        assert self._P.shape == (N_PAR,)
        self._J = np.ascontiguousarray(inertia_J, dtype=np.float64)
        self._J_inv: F64 = np.ascontiguousarray(np.linalg.inv(self._J), dtype=np.float64)
        self._st = np.zeros((N_ROWS, 3))
        self._out = np.zeros(3)

    @staticmethod
    def _params(gains: FxtdoFxtismcGains) -> F64:
        c = gains.controller
        return np.concatenate([
            fxtdo_params(gains.observer, gains.y_td),
            [c.k1, c.k2, c.mu, c.sigma, c.upsilon, gains.reference_td.r,
             gains.reference_td.h0_s, 1.0 if gains.compensate_kinematics else 0.0,
             gains.reference_td.r_yaw or -1.0, 1.0 if gains.reference == "step" else 0.0],
        ])

    def set_gains(self, gains: FxtdoFxtismcGains) -> None:
        """Use ``gains`` from the next step on (in flight: the state is kept; the flat
        parameter array is rewritten in place). The TDs' h0 must stay >= dt (not checked)."""
        self._P[:] = self._params(gains)
        self.gains = gains

    def reset(self, theta_rad: F64, omega_frd_rad_s: F64) -> None:
        """Forget everything; the next step starts the TDs, observer and s(0) = 0 afresh."""
        del theta_rad, omega_frd_rad_s  # the first step initializes from its own measurement
        self._st[:] = 0.0

    def step(self, inp: AttitudeInput) -> F64:
        """(3,) moment command, N m, FRD. Raises AttitudeInputError (state untouched)."""
        if inp.moment_shortfall_frd_n_m is not None and self._st[R_FLAG, 0] != 0.0:
            # the observer's auxiliary system integrates the input actually applied
            add_moment_shortfall(inp.theta_rad, inp.moment_shortfall_frd_n_m, self._J_inv,
                                 self._st[R_UPREV])
        status = fxtdo_fxtismc_step(self._st, inp.theta_rad, inp.omega_frd_rad_s,
                                    inp.theta_d_rad, inp.dt_s, inp.saturated, self._P, self._J,
                                    self._out)
        if status:
            raise_status(self.name, status)
        return self._out.copy()

    @property
    def s_rad_s(self) -> F64:
        """Sliding variable (3,) rad/s of the last step."""
        return np.array(self._st[R_S], dtype=np.float64)

    @property
    def d_hat_rad_s2(self) -> F64:
        """Disturbance estimate (3,) rad/s^2 of the last step."""
        return np.array(self._st[R_OBS + OBS_D_HAT], dtype=np.float64)

    @property
    def u_rad_s2(self) -> F64:
        """Converted input u (3,) rad/s^2 of the last step."""
        return np.array(self._st[R_UPREV], dtype=np.float64)
