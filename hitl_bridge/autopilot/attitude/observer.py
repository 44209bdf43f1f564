"""Disturbance observers of the attitude model Theta-ddot = u + d (MODEL.md eqs. 11, 31-44).

* :class:`FxTDO` - the paper's fixed-time disturbance observer (eqs. 31-40): an auxiliary
  system Theta_a-ddot = -l1 Theta_a-dot + u, zeta = Theta - Theta_a, y = l2 zeta2, y-dot from
  Han's TD, the fixed-time error field g1 + g2 on the estimate of zeta, and
  d_hat = l1 zeta_hat2 + y_dot/l2 - l1 Theta_dot.
* :class:`LevantObserver` - a first-order Levant (super-twisting) finite-time observer for the
  FTDO-NTSMC baseline.

Both take the converted input ``u`` (rad/s^2) that was APPLIED during the last interval, so
that the auxiliary model runs in lockstep with the plant. Arrays are (3,), Euler axes
[roll, pitch, yaw]; d_hat in rad/s^2.

A property of the paper's design worth knowing: with an exact y-dot the estimation error is
d - d_hat = l1 zeta_tilde2 (eq. 44), so the fixed-time part only contributes l1 * zeta_tilde2
(l1 = 0.001 in Table 1); in practice d_hat ~ y_dot / l2 = Theta-ddot - Theta_a-ddot, i.e. the
estimate is as good (and as fast, and as noisy) as the tracking differentiator on y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.autopilot.attitude.differentiator import (
    TD_X2,
    check_td_params,
    td_reset,
    td_step,
)
from hitl_bridge.autopilot.attitude.fixed_time import fxt_g, sig_scalar
from hitl_bridge.core.config import num
from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.rotations import wrap_pi, wrap_pi_nb


@dataclass(frozen=True, kw_only=True)
class TdGains:
    """Han's TD: acceleration bound ``r`` (signal unit / s^2) and filter factor ``h0_s`` >= dt."""

    r: float = num(gt=0)
    h0_s: float = num(gt=0)
    #: a different bound for the yaw axis (None: ``r``). A hovering quadplane yaws only by the
    #: rotors' drag torque (~3 N m, 1.7 rad/s^2 here): a yaw reference as fast as roll's
    #: would demand what no controller can deliver.
    r_yaw: float | None = num(None, gt=0)


@dataclass(frozen=True, kw_only=True)
class FxtdoGains:
    """FxTDO gains (Table 1, observer column); ``k1 lambda + k2`` Hurwitz means k1, k2 > 0."""

    l1: float = num(gt=0)
    l2: float = num(gt=0)
    k1: float = num(gt=0)
    k2: float = num(gt=0)
    upsilon: float = num(gt=0, lt=1)


@dataclass(frozen=True, kw_only=True)
class LevantGains:
    """Super-twisting observer: ``lipschitz`` L >= |d-dot| (rad/s^3); Levant's 1.1 / 1.5."""

    lipschitz: float = num(gt=0)
    lambda0: float = num(1.1, gt=0)
    lambda1: float = num(1.5, gt=0)


# ---- FxTDO state: an (8, 3) array, rows below; params: flat [l1, l2, k1, k2, upsilon, r, h0]
OBS_STATE = PackedLayout("FxTDO state rows", [
    ("th_a", 1, "auxiliary system Theta_a, rad"),
    ("thd_a", 1, "Theta_a-dot, rad/s"),
    ("z1_hat", 1, "estimate of zeta_1"),
    ("z2_hat", 1, "estimate of zeta_2"),
    ("td_y", 3, "tracking differentiator of the input (x1, x2, acc)"),
    ("d_hat", 1, "disturbance estimate, rad/s^2"),
])
OBS_TH_A = OBS_STATE.offset("th_a")
OBS_THD_A = OBS_STATE.offset("thd_a")
OBS_Z1_HAT = OBS_STATE.offset("z1_hat")
OBS_Z2_HAT = OBS_STATE.offset("z2_hat")
OBS_TD_Y = OBS_STATE.offset("td_y")
OBS_D_HAT = OBS_STATE.offset("d_hat")
OBS_ROWS = OBS_STATE.size
OBS_PARAMS = PackedLayout("FxTDO parameters", [
    ("l1", 1, "gain l_1"), ("l2", 1, "gain l_2"), ("k1", 1, "gain k_1"), ("k2", 1, "gain k_2"),
    ("ups", 1, "power upsilon"), ("tdr", 1, "differentiator r, rad/s^2"),
    ("tdh0", 1, "differentiator h_0, s"),
])
P_L1 = OBS_PARAMS.offset("l1")
P_L2 = OBS_PARAMS.offset("l2")
P_K1 = OBS_PARAMS.offset("k1")
P_K2 = OBS_PARAMS.offset("k2")
P_UPS = OBS_PARAMS.offset("ups")
P_TDR = OBS_PARAMS.offset("tdr")
P_TDH0 = OBS_PARAMS.offset("tdh0")
OBS_NPAR = OBS_PARAMS.size


def fxtdo_params(g: FxtdoGains, td_y: TdGains) -> NDArray[np.float64]:
    """Flat parameter array of the FxTDO kernels."""
    return np.array([g.l1, g.l2, g.k1, g.k2, g.upsilon, td_y.r, td_y.h0_s])


@njit(cache=True)
def fxtdo_reset(st: NDArray[np.float64], theta: NDArray[np.float64],
                theta_dot: NDArray[np.float64]) -> None:
    """Auxiliary system on the vehicle (zeta = 0), estimates 0, TD on y at rest at 0."""
    for i in range(3):
        st[OBS_TH_A, i] = theta[i]
        st[OBS_THD_A, i] = theta_dot[i]
        st[OBS_Z1_HAT, i] = 0.0
        st[OBS_Z2_HAT, i] = 0.0
        st[OBS_D_HAT, i] = 0.0
    td_reset(st[OBS_TD_Y:OBS_TD_Y + 3], np.zeros(3))


@njit(cache=True)
def fxtdo_advance(st: NDArray[np.float64], u: NDArray[np.float64], dt: float,
                  p: NDArray[np.float64]) -> None:
    """Advance the auxiliary system (eq. 33) over ``dt`` with ``u`` held (exact ZOH)."""
    l1 = p[P_L1]
    x = l1 * dt
    decay = math.exp(-x)
    one_minus = -math.expm1(-x) / l1  # (1 - e^{-l1 dt}) / l1, ~dt
    # (dt - one_minus) / l1, ~dt^2/2: series for tiny l1 dt avoids the cancellation
    two = dt * dt * (0.5 - x / 6.0 + x * x / 24.0) if x < 1e-3 else (dt - one_minus) / l1
    for i in range(3):
        w0 = st[OBS_THD_A, i]
        st[OBS_TH_A, i] += one_minus * w0 + two * u[i]
        st[OBS_THD_A, i] = decay * w0 + one_minus * u[i]


@njit(cache=True)
def fxtdo_update(st: NDArray[np.float64], theta: NDArray[np.float64],
                 theta_dot: NDArray[np.float64], dt: float, p: NDArray[np.float64],
                 y_dot_in: NDArray[np.float64], use_td: bool) -> None:
    """Measurement update at t_k (after :func:`fxtdo_advance`); d_hat lands in row OBS_D_HAT.

    ``y_dot_in`` (3,) is used only when ``use_td`` is False (tests with an exact y-dot).
    """
    l1, l2 = p[P_L1], p[P_L2]
    z1 = np.empty(3)
    z2 = np.empty(3)
    y = np.empty(3)
    for i in range(3):
        d1 = theta[i] - st[OBS_TH_A, i]
        if i == 2:
            d1 = wrap_pi_nb(d1)  # yaw is reported wrapped, Theta_a is not
        z1[i] = d1  # eq. 35
        z2[i] = theta_dot[i] - st[OBS_THD_A, i]
        y[i] = l2 * z2[i]  # eq. 34
    td = st[OBS_TD_Y:OBS_TD_Y + 3]
    if use_td:
        td_step(td, y, p[P_TDR], p[P_TDH0], dt, False)
    for i in range(3):
        y_dot = td[TD_X2, i] if use_td else y_dot_in[i]
        zt1 = z1[i] - st[OBS_Z1_HAT, i]
        zt2 = z2[i] - st[OBS_Z2_HAT, i]
        z2h = st[OBS_Z2_HAT, i]
        st[OBS_D_HAT, i] = l1 * z2h + y_dot / l2 - l1 * theta_dot[i]  # eqs. 39-40
        g = fxt_g(zt1, zt2, p[P_K1], p[P_K2], p[P_UPS])
        z2h_dot = y_dot / l2 - g  # eq. 36
        # Second-order (constant-acceleration) step for zeta_hat1: the plain Euler step leaves
        # a bias zeta_tilde2 ~ -dt/2 zeta2-dot whenever the disturbance is non-zero.
        z1h = st[OBS_Z1_HAT, i] + dt * z2h + 0.5 * dt * dt * z2h_dot  # eq. 36
        st[OBS_Z2_HAT, i] = z2h + dt * z2h_dot  # eq. 36
        # zeta_hat1 enters only through zeta1 - zeta_hat1 and Theta_a only through zeta1, so
        # moving zeta_hat1 into Theta_a is exact and keeps both bounded over a long flight.
        th_a = st[OBS_TH_A, i] + z1h
        st[OBS_TH_A, i] = wrap_pi_nb(th_a) if i == 2 else th_a
        st[OBS_Z1_HAT, i] = 0.0


class FxTDO:
    """Stateful shell of the FxTDO kernels (the controllers call the kernels directly).

    Use :meth:`step` (= :meth:`advance` then :meth:`update`). ``dt_s`` fixes the TD step for
    the h0 >= h check; each call gets its own ``dt_s``.
    """

    def __init__(self, gains: FxtdoGains, td_y: TdGains, dt_s: float) -> None:
        check_td_params(td_y.r, td_y.h0_s, dt_s)
        self.params = fxtdo_params(gains, td_y)
        self.state = np.zeros((OBS_ROWS, 3))
        self._nan3 = np.full(3, np.nan)

    def reset(self, theta_rad: NDArray[np.float64], theta_dot_rad_s: NDArray[np.float64]) -> None:
        """Restart at Euler angles ``theta_rad`` (3,) and their rates (3,) rad/s."""
        fxtdo_reset(self.state, np.asarray(theta_rad, float), np.asarray(theta_dot_rad_s, float))

    def advance(self, u_applied: NDArray[np.float64], dt_s: float) -> None:
        """Propagate the auxiliary system with the converted input (3,) rad/s^2 held ``dt_s``."""
        fxtdo_advance(self.state, np.asarray(u_applied, float), dt_s, self.params)

    def update(self, theta_rad: NDArray[np.float64], theta_dot_rad_s: NDArray[np.float64],
               dt_s: float, y_dot: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Measurement update; returns d_hat (3,) rad/s^2. ``y_dot`` (3,) overrides the TD."""
        use_td = y_dot is None
        yd = self._nan3 if y_dot is None else np.asarray(y_dot, float)
        fxtdo_update(self.state, np.asarray(theta_rad, float),
                     np.asarray(theta_dot_rad_s, float), dt_s, self.params, yd, use_td)
        return np.array(self.state[OBS_D_HAT], dtype=np.float64)

    def step(self, theta_rad: NDArray[np.float64], theta_dot_rad_s: NDArray[np.float64],
             u_applied: NDArray[np.float64], dt_s: float) -> NDArray[np.float64]:
        """Advance with ``u_applied`` over ``dt_s`` then update; returns d_hat (3,) rad/s^2."""
        self.advance(u_applied, dt_s)
        return self.update(theta_rad, theta_dot_rad_s, dt_s)

    @property
    def theta_dot_aux_rad_s(self) -> NDArray[np.float64]:
        """Theta_a-dot (3,) rad/s of the auxiliary system."""
        return np.array(self.state[OBS_THD_A], dtype=np.float64)

    def zeta_hat(self, theta_rad: NDArray[np.float64],
                 theta_dot_rad_s: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                NDArray[np.float64]]:
        """(zeta_tilde1, zeta_tilde2) (3,) each: the observer's estimation errors now."""
        z1 = np.asarray(theta_rad, float) - self.state[OBS_TH_A] - self.state[OBS_Z1_HAT]
        z1[2] = wrap_pi(z1[2])
        z2 = np.asarray(theta_dot_rad_s, float) - self.state[OBS_THD_A] - self.state[OBS_Z2_HAT]
        return z1, z2


# ---- Levant observer state: a (3, 3) array, rows z0 (Theta_dot estimate), z1 (d_hat), v
LEV_Z0, LEV_Z1, LEV_V = 0, 1, 2


@njit(cache=True)
def levant_reset(st: NDArray[np.float64], theta_dot: NDArray[np.float64]) -> None:
    """z0 on the measured rate, d_hat = 0."""
    for i in range(3):
        st[LEV_Z0, i] = theta_dot[i]
        st[LEV_Z1, i] = 0.0
        st[LEV_V, i] = 0.0


@njit(cache=True)
def levant_step(st: NDArray[np.float64], theta_dot: NDArray[np.float64],
                u: NDArray[np.float64], dt: float, lipschitz: float, lambda0: float,
                lambda1: float) -> None:
    """One explicit-Euler step of the super-twisting observer of Theta-ddot = u + d:

    z0-dot = u + z1 - lambda1 L^(1/2) sig^(1/2)(z0 - Theta_dot),
    z1-dot = -lambda0 L sign(z0 - Theta_dot),       d_hat = z1.

    The prediction of z0 to t_k uses the input ``u`` applied over the last ``dt`` and the
    previous correction; then the error at t_k corrects z1.
    """
    sq = math.sqrt(lipschitz)
    for i in range(3):
        z0 = st[LEV_Z0, i] + dt * (u[i] + st[LEV_Z1, i] + st[LEV_V, i])
        e0 = z0 - theta_dot[i]
        st[LEV_Z0, i] = z0
        st[LEV_V, i] = -lambda1 * sq * sig_scalar(e0, 0.5)
        st[LEV_Z1, i] += -dt * lambda0 * lipschitz * np.sign(e0)


class LevantObserver:
    """Stateful shell of :func:`levant_step`; ``step`` returns d_hat (3,) rad/s^2."""

    def __init__(self, gains: LevantGains) -> None:
        self.gains = gains
        self.state = np.zeros((3, 3))

    def reset(self, theta_dot_rad_s: NDArray[np.float64]) -> None:
        """Restart on the measured Euler rates (3,) rad/s."""
        levant_reset(self.state, np.asarray(theta_dot_rad_s, float))

    def step(self, theta_dot_rad_s: NDArray[np.float64], u_applied: NDArray[np.float64],
             dt_s: float) -> NDArray[np.float64]:
        """Measured Euler rates (3,) rad/s, input applied over the last ``dt_s`` (3,) rad/s^2."""
        g = self.gains
        levant_step(self.state, np.asarray(theta_dot_rad_s, float), np.asarray(u_applied, float),
                    dt_s, g.lipschitz, g.lambda0, g.lambda1)
        return np.array(self.state[LEV_Z1], dtype=np.float64)
