"""Aerodynamics of the fixed-wing part (MODEL.md eqs. 6-9), Beard & McLain coefficient form.

Choices, each argued where it is coded:

* A-tail: δ_e = (δ_tr + δ_tl)/2, δ_r = (δ_tr − δ_tl)/2 (:func:`atail_mix`, inverse
  :func:`atail_unmix`); the physical surfaces carry the servo limits.
* Air-relative motion: v_r = v_b − R1ᵀ w_ned − v_turb,frd; ω_r = ω − ω_turb,frd.
* Lift beyond stall: Beard & McLain's sigmoid σ(α; M, α0) blends the linear C_L with the flat
  plate 2 sign(α) sin²α cos α.
* Pitching moment beyond stall: the same σ blends C_m0 + C_mα α with C_mα sin α (equal slope
  at α = 0, bounded, continuous through α = ±π where the linear form jumps by 2π C_mα; the
  vehicle backs into that jump whenever it drifts backwards in hover).
* Drag beyond stall: the same σ blends the parabolic polar C_D0 + C_Dα α + C_Dα2 α² with the
  flat plate C_D0 + 2 sin²α.  The polar is a small-α expansion that grows as α² without bound
  (≈7.4 at α = π, flying backwards, 3.7 times a flat plate's maximum); a hybrid UAV in hover,
  descent and transition sees every α in (−π, π], so the bounded flat plate is the better model
  there, and the two agree within 3 % at α = 90°.
* Rate terms (∝ 1/V_a) are dropped below ``rate_terms_min_airspeed_m_s``.
* The coefficient scale (the paper's C_i (1 + 0.2 sin 0.2πt), i ∈ {L, D, Y, l, m, n}) multiplies
  the whole coefficients, control terms included.
* Forces scale with q̄ = ½ρV_a², so they vanish smoothly at V_a → 0; α = atan2(0, 0) = 0 and
  β = 0 there, so nothing is NaN at V_a = 0 exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.model.layout import (
    O_AIR_VEL,
    O_ALPHA,
    O_BETA,
    O_VA,
    P_B,
    P_C,
    P_CD0,
    P_CDA,
    P_CDA2,
    P_CDDE,
    P_CDQ,
    P_CL0,
    P_CL_0,
    P_CL_B,
    P_CL_DA,
    P_CL_DR,
    P_CL_P,
    P_CL_R,
    P_CLA,
    P_CLDE,
    P_CLQ,
    P_CM0,
    P_CMA,
    P_CMDE,
    P_CMQ,
    P_CN0,
    P_CNB,
    P_CNDA,
    P_CNDR,
    P_CNP,
    P_CNR,
    P_CY0,
    P_CYB,
    P_CYDA,
    P_CYDR,
    P_CYP,
    P_CYR,
    P_S,
    P_STALL_A0,
    P_STALL_M,
    P_VRATE_MIN,
    W_NED,
    W_SCALE,
    W_TURB,
    W_TURB_RATE,
)

F64 = NDArray[np.float64]


@njit(cache=True)
def atail_mix(delta_tr_rad: float, delta_tl_rad: float) -> tuple[float, float]:
    """(δ_e, δ_r) rad of the right/left ruddervator deflections (positive trailing edge down)."""
    return 0.5 * (delta_tr_rad + delta_tl_rad), 0.5 * (delta_tr_rad - delta_tl_rad)


@njit(cache=True)
def atail_unmix(delta_e_rad: float, delta_r_rad: float) -> tuple[float, float]:
    """(δ_tr, δ_tl) rad of elevator and rudder commands; inverse of :func:`atail_mix`."""
    return delta_e_rad + delta_r_rad, delta_e_rad - delta_r_rad


@njit(cache=True)
def _logistic(z: float) -> float:
    """1 / (1 + e^z) without overflow."""
    if z > 0.0:
        ez = math.exp(-z)
        return ez / (1.0 + ez)
    return 1.0 / (1.0 + math.exp(z))


@njit(cache=True)
def stall_sigma(alpha_rad: float, m: float, alpha0_rad: float) -> float:
    """Beard & McLain's blending σ(α) ∈ [0, 1]: ~0 in the linear range |α| < α0, ~1 beyond.

    σ = (1 + e^{−M(α−α0)} + e^{M(α+α0)}) / ((1 + e^{−M(α−α0)})(1 + e^{M(α+α0)}))
      = 1 − [1/(1 + e^{M(α−α0)})]·[1/(1 + e^{−M(α+α0)})], evaluated without overflow.
    """
    return 1.0 - _logistic(m * (alpha_rad - alpha0_rad)) * _logistic(-m * (alpha_rad + alpha0_rad))


@njit(cache=True)
def aero_forces(x_vel: F64, x_omega: F64, r_ned_frd: F64, surf_rad: F64, wind: F64, rho: float,
                p: F64, force_frd_n: F64, moment_frd_n_m: F64, out: F64) -> None:
    """F_a and M_a + M_δ (eqs. 6-9), body FRD, into ``force_frd_n`` / ``moment_frd_n_m``.

    x_vel (3,) v_b m/s FRD; x_omega (3,) ω rad/s FRD; r_ned_frd (3, 3) R1; surf_rad (3,) aileron,
    right, left ruddervator rad; wind (13,) the wind model's vector (layout W_*); rho kg/m³.
    ``out`` receives the air-relative velocity (FRD), V_a, α, β at the O_* indices.
    """
    # v_r = v_b - R1^T w_ned - v_turb
    wn, we, wd = wind[W_NED], wind[W_NED + 1], wind[W_NED + 2]
    ur = x_vel[0] - (r_ned_frd[0, 0] * wn + r_ned_frd[1, 0] * we + r_ned_frd[2, 0] * wd) \
        - wind[W_TURB]
    vr = x_vel[1] - (r_ned_frd[0, 1] * wn + r_ned_frd[1, 1] * we + r_ned_frd[2, 1] * wd) \
        - wind[W_TURB + 1]
    wr = x_vel[2] - (r_ned_frd[0, 2] * wn + r_ned_frd[1, 2] * we + r_ned_frd[2, 2] * wd) \
        - wind[W_TURB + 2]
    va = math.sqrt(ur * ur + vr * vr + wr * wr)
    alpha = math.atan2(wr, ur)
    beta = math.asin(min(1.0, max(-1.0, vr / va))) if va > 1e-12 else 0.0
    out[O_AIR_VEL] = ur
    out[O_AIR_VEL + 1] = vr
    out[O_AIR_VEL + 2] = wr
    out[O_VA] = va
    out[O_ALPHA] = alpha
    out[O_BETA] = beta

    pr = x_omega[0] - wind[W_TURB_RATE]
    qr = x_omega[1] - wind[W_TURB_RATE + 1]
    rr = x_omega[2] - wind[W_TURB_RATE + 2]
    b, c = p[P_B], p[P_C]
    if va >= p[P_VRATE_MIN]:
        pn, qn, rn = pr * b / (2.0 * va), qr * c / (2.0 * va), rr * b / (2.0 * va)
    else:  # choice: drop the rate terms rather than divide by ~0
        pn = qn = rn = 0.0
    d_a = surf_rad[0]
    d_e = 0.5 * (surf_rad[1] + surf_rad[2])  # A-tail mix
    d_r = 0.5 * (surf_rad[1] - surf_rad[2])

    sig = stall_sigma(alpha, p[P_STALL_M], p[P_STALL_A0])
    sa, ca = math.sin(alpha), math.cos(alpha)
    flat_cl = 2.0 * math.copysign(1.0, alpha) * sa * sa * ca
    c_l = ((1.0 - sig) * (p[P_CL0] + p[P_CLA] * alpha) + sig * flat_cl
           + p[P_CLQ] * qn + p[P_CLDE] * d_e)  # eq. 8
    polar = p[P_CD0] + p[P_CDA] * alpha + p[P_CDA2] * alpha * alpha
    c_d = ((1.0 - sig) * polar + sig * (p[P_CD0] + 2.0 * sa * sa)
           + p[P_CDQ] * qn + p[P_CDDE] * abs(d_e))
    c_y = (p[P_CY0] + p[P_CYB] * beta + p[P_CYP] * pn + p[P_CYR] * rn + p[P_CYDA] * d_a
           + p[P_CYDR] * d_r)
    c_ell = (p[P_CL_0] + p[P_CL_B] * beta + p[P_CL_P] * pn + p[P_CL_R] * rn
             + p[P_CL_DA] * d_a + p[P_CL_DR] * d_r)  # eq. 9 with M_δ
    # static pitching moment blended by the same sigma: linear below stall, C_ma sin(a) above
    # (bounded, and continuous through a = +-pi, where a linear C_ma a jumps by 2 pi C_ma and
    # flipped hovering vehicles that drifted backwards)
    c_m = ((1.0 - sig) * (p[P_CM0] + p[P_CMA] * alpha) + sig * p[P_CMA] * sa
           + p[P_CMQ] * qn + p[P_CMDE] * d_e)
    c_n = (p[P_CN0] + p[P_CNB] * beta + p[P_CNP] * pn + p[P_CNR] * rn
           + p[P_CNDA] * d_a + p[P_CNDR] * d_r)

    qs = 0.5 * rho * va * va * p[P_S] * wind[W_SCALE]
    # eq. 6: F_a = q S R3(alpha, beta) [-C_D, C_Y, -C_L], R3 = wind -> body
    fd, fy, fl = -qs * c_d, qs * c_y, -qs * c_l
    sb, cb = math.sin(beta), math.cos(beta)
    force_frd_n[0] = ca * cb * fd - ca * sb * fy - sa * fl
    force_frd_n[1] = sb * fd + cb * fy
    force_frd_n[2] = sa * cb * fd - sa * sb * fy + ca * fl
    # eqs. 7 and 9: M_a + M_delta
    moment_frd_n_m[0] = qs * b * c_ell
    moment_frd_n_m[1] = qs * c * c_m
    moment_frd_n_m[2] = qs * b * c_n
