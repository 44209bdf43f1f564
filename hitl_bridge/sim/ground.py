"""Ground contact (MODEL.md's choice): stiff, damped contact points on a flat ground plane.

The plane lies at the home (take-off) altitude, NED down = 0. Each contact point (landing gear,
FRD from the centre of mass) that penetrates the plane by ``pen`` > 0 gets a normal force
N = max(0, k pen + c pen_rate) — never pulling — and a viscous tangential force −c_t v_t limited
to the Coulomb cone |F_t| ≤ μ N.  With the configured k and c the vertical mode is critically
damped, so the vehicle neither sinks nor bounces.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.model.layout import O_MAX_PEN, O_N_CONTACT, P_GC, P_GCT, P_GK, P_GMU, P_GN, P_GPTS

F64 = NDArray[np.float64]


@njit(cache=True)
def ground_forces(pos_ned_m: F64, vel_frd_m_s: F64, omega_frd_rad_s: F64, r_ned_frd: F64,
                  p: F64, force_frd_n: F64, moment_frd_n_m: F64, out: F64) -> None:
    """Contact force and moment about the centre of mass, body FRD.

    pos_ned_m (3,), vel_frd_m_s (3,), omega_frd_rad_s (3,), r_ned_frd (3, 3). ``out`` receives
    the number of touching points and the deepest penetration (m; negative: height of the
    lowest point above the ground).
    """
    for k in range(3):
        force_frd_n[k] = 0.0
        moment_frd_n_m[k] = 0.0
    n_pts = int(p[P_GN])
    kk, cc, mu, ct = p[P_GK], p[P_GC], p[P_GMU], p[P_GCT]
    n_touch = 0
    max_pen = -math.inf
    for i in range(n_pts):
        rx, ry, rz = p[P_GPTS + 3 * i], p[P_GPTS + 3 * i + 1], p[P_GPTS + 3 * i + 2]
        pen = pos_ned_m[2] + r_ned_frd[2, 0] * rx + r_ned_frd[2, 1] * ry + r_ned_frd[2, 2] * rz
        max_pen = max(max_pen, pen)
        if pen <= 0.0:
            continue
        # velocity of the contact point: R1 (v + omega x r)
        vbx = vel_frd_m_s[0] + omega_frd_rad_s[1] * rz - omega_frd_rad_s[2] * ry
        vby = vel_frd_m_s[1] + omega_frd_rad_s[2] * rx - omega_frd_rad_s[0] * rz
        vbz = vel_frd_m_s[2] + omega_frd_rad_s[0] * ry - omega_frd_rad_s[1] * rx
        vn = r_ned_frd[0, 0] * vbx + r_ned_frd[0, 1] * vby + r_ned_frd[0, 2] * vbz
        ve = r_ned_frd[1, 0] * vbx + r_ned_frd[1, 1] * vby + r_ned_frd[1, 2] * vbz
        vd = r_ned_frd[2, 0] * vbx + r_ned_frd[2, 1] * vby + r_ned_frd[2, 2] * vbz
        normal = kk * pen + cc * vd
        if normal <= 0.0:  # the ground never pulls
            continue
        n_touch += 1
        ftn, fte = -ct * vn, -ct * ve
        ft = math.sqrt(ftn * ftn + fte * fte)
        if ft > mu * normal:  # Coulomb limit
            s = mu * normal / ft
            ftn *= s
            fte *= s
        fd = -normal
        # NED -> FRD: R1^T f
        fx = r_ned_frd[0, 0] * ftn + r_ned_frd[1, 0] * fte + r_ned_frd[2, 0] * fd
        fy = r_ned_frd[0, 1] * ftn + r_ned_frd[1, 1] * fte + r_ned_frd[2, 1] * fd
        fz = r_ned_frd[0, 2] * ftn + r_ned_frd[1, 2] * fte + r_ned_frd[2, 2] * fd
        force_frd_n[0] += fx
        force_frd_n[1] += fy
        force_frd_n[2] += fz
        moment_frd_n_m[0] += ry * fz - rz * fy
        moment_frd_n_m[1] += rz * fx - rx * fz
        moment_frd_n_m[2] += rx * fy - ry * fx
    out[O_N_CONTACT] = n_touch
    out[O_MAX_PEN] = max_pen
