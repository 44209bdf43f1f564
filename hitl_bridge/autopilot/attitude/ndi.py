"""NDI baseline (paper Section 4, ref. [58]), YAML ``type: ndi``.

M_c = J nu + omega x J omega - M_a_hat, with nu the body angular acceleration that produces the
Euler acceleration of a linear (PD) error law

    Theta-ddot_cmd = Theta_d-ddot - 2 zeta omega_n e2 - omega_n^2 e1,
    nu = W Theta-ddot_cmd + W-dot Theta_dot          (W = R2^-1; see attitude.py)

and (Theta_d, Theta_d-dot, Theta_d-ddot) from the same Han TD as the other two controllers.
No disturbance estimate beyond the aerodynamic-moment estimate M_a_hat of the input (None -> 0).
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
from hitl_bridge.autopilot.attitude.observer import TdGains
from hitl_bridge.core.config import num
from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.rotations import wrap_pi_nb

F64 = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class NdiGains:
    """``gains:`` of ``type: ndi``: the PD's natural frequency (rad/s) and damping ratio."""

    omega_n_rad_s: float = num(gt=0)
    zeta: float = num(gt=0)
    reference_td: TdGains
    #: what e1 is taken against: "shaped" (the default), the tracking differentiator's
    #: smoothed Theta_d; "step", Theta_d as commanded, the paper's e1 = Theta - Theta_d (the
    #: differentiator then supplies Theta_d-dot and Theta_d-ddot only, paper Remark 3)
    reference: Literal["shaped", "step"] = "shaped"


ROWS = PackedLayout("NDI state rows", [
    ("ref", 3, "reference tracking differentiator (x1, x2, acc)"),
    ("flag", 1, "flags"),
    ("u", 1, "last command u, rad/s^2"),
])
R_REF = ROWS.offset("ref")
R_FLAG = ROWS.offset("flag")
R_U = ROWS.offset("u")
N_ROWS = ROWS.size


@njit(cache=True)
def ndi_step(st: F64, theta: F64, omega: F64, theta_d: F64, m_a_hat: F64, dt: float,
             kp: float, kd: float, r_ref: float, h0_ref: float, J: F64, out: F64,
             r_yaw: float = -1.0, raw: bool = False) -> int:
    """One NDI step; moment command (3,) N m FRD into ``out``; returns a status."""
    status = check_inputs(theta, omega, theta_d, m_a_hat, dt)
    if status != STATUS_OK:
        return status
    thd = np.empty(3)
    euler_rates(theta, omega, thd)
    ref = st[R_REF:R_REF + 3]
    if st[R_FLAG, 0] == 0.0:
        td_reset(ref, theta_d)
        st[R_FLAG, 0] = 1.0
    td_step(ref, theta_d, r_ref, h0_ref, dt, True, r_yaw)
    u = st[R_U]
    for i in range(3):
        d1 = theta[i] - (theta_d[i] if raw else ref[TD_X1, i])
        e1 = wrap_pi_nb(d1) if i == 2 else d1
        e2 = thd[i] - ref[TD_X2, i]
        u[i] = ref[TD_ACC, i] - kd * e2 - kp * e1
    moment_from_euler_accel(theta, thd, omega, u, J, True, out)
    for i in range(3):
        out[i] -= m_a_hat[i]
    return STATUS_OK


@register_controller("ndi")
class Ndi:
    """NDI with a PD outer law. ``inertia_J`` (3, 3) kg m^2 FRD; ``dt_s`` the nominal step."""

    Gains = NdiGains
    name = "ndi"

    def __init__(self, gains: NdiGains, inertia_J: F64, dt_s: float) -> None:
        check_td_params(gains.reference_td.r, gains.reference_td.h0_s, dt_s)
        self.gains = gains
        self._kp = gains.omega_n_rad_s**2
        self._kd = 2.0 * gains.zeta * gains.omega_n_rad_s
        self._J = np.ascontiguousarray(inertia_J, dtype=np.float64)
        self._st = np.zeros((N_ROWS, 3))
        self._out = np.zeros(3)
        self._zero3 = np.zeros(3)

    def set_gains(self, gains: NdiGains) -> None:
        """Use ``gains`` from the next step on (in flight; the TD state is kept)."""
        self._kp = gains.omega_n_rad_s**2
        self._kd = 2.0 * gains.zeta * gains.omega_n_rad_s
        self.gains = gains

    def reset(self, theta_rad: F64, omega_frd_rad_s: F64) -> None:
        """Forget the reference TD; the next step starts it at rest on its Theta_d."""
        del theta_rad, omega_frd_rad_s
        self._st[:] = 0.0

    def step(self, inp: AttitudeInput) -> F64:
        """(3,) moment command, N m, FRD. Raises AttitudeInputError (state untouched)."""
        m_a = self._zero3 if inp.moment_aero_hat_frd_n_m is None else inp.moment_aero_hat_frd_n_m
        td = self.gains.reference_td
        status = ndi_step(self._st, inp.theta_rad, inp.omega_frd_rad_s, inp.theta_d_rad, m_a,
                          inp.dt_s, self._kp, self._kd, td.r, td.h0_s, self._J, self._out,
                          td.r_yaw or -1.0, self.gains.reference == "step")
        if status:
            raise_status(self.name, status)
        return self._out.copy()

    @property
    def u_rad_s2(self) -> F64:
        """Commanded Euler acceleration (3,) rad/s^2 of the last step."""
        return np.array(self._st[R_U], dtype=np.float64)
