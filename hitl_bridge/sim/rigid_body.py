"""Rigid-body dynamics of MODEL.md eq. 1: position NED, velocity FRD, quaternion, body rates.

Pure numba kernel; forces and moments of the subsystems are summed by the caller.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.model.layout import P_G, P_J, P_JINV, P_MASS, X_OMEGA, X_POS, X_Q, X_VEL

F64 = NDArray[np.float64]


@njit(cache=True)
def rigid_body_derivatives(x: F64, r_ned_frd: F64, force_frd_n: F64, moment_frd_n_m: F64,
                           p: F64, xdot: F64) -> None:
    """Write d/dt of x[0:13] into ``xdot[0:13]``.

    x: state (see :mod:`hitl_bridge.model.layout`); r_ned_frd (3, 3) = R1(q) of ``x``;
    force_frd_n (3,) = F_a + F_p + F_ground (+ F_d), N, body FRD, gravity excluded;
    moment_frd_n_m (3,) = M_a + M_δ + M_p + M_d + M_ground about the centre of mass, FRD.
    """
    m = p[P_MASS]
    g = p[P_G]
    u, v, w = x[X_VEL], x[X_VEL + 1], x[X_VEL + 2]
    pp, qq, rr = x[X_OMEGA], x[X_OMEGA + 1], x[X_OMEGA + 2]
    # eq. 1: p_dot = R1 v_b
    for i in range(3):
        xdot[X_POS + i] = r_ned_frd[i, 0] * u + r_ned_frd[i, 1] * v + r_ned_frd[i, 2] * w
    # eq. 1: v_dot = -omega x v + R1^T g + F / m   (g = [0, 0, g] NED, so R1^T g = g * row 2)
    xdot[X_VEL] = -(qq * w - rr * v) + r_ned_frd[2, 0] * g + force_frd_n[0] / m
    xdot[X_VEL + 1] = -(rr * u - pp * w) + r_ned_frd[2, 1] * g + force_frd_n[1] / m
    xdot[X_VEL + 2] = -(pp * v - qq * u) + r_ned_frd[2, 2] * g + force_frd_n[2] / m
    # eq. 1: q_dot = 1/2 q (x) [0, omega]
    qw, qx, qy, qz = x[X_Q], x[X_Q + 1], x[X_Q + 2], x[X_Q + 3]
    xdot[X_Q] = 0.5 * (-qx * pp - qy * qq - qz * rr)
    xdot[X_Q + 1] = 0.5 * (qw * pp + qy * rr - qz * qq)
    xdot[X_Q + 2] = 0.5 * (qw * qq - qx * rr + qz * pp)
    xdot[X_Q + 3] = 0.5 * (qw * rr + qx * qq - qy * pp)
    # eq. 1: J omega_dot = -omega x (J omega) + M
    jw0 = p[P_J] * pp + p[P_J + 1] * qq + p[P_J + 2] * rr
    jw1 = p[P_J + 3] * pp + p[P_J + 4] * qq + p[P_J + 5] * rr
    jw2 = p[P_J + 6] * pp + p[P_J + 7] * qq + p[P_J + 8] * rr
    t0 = moment_frd_n_m[0] - (qq * jw2 - rr * jw1)
    t1 = moment_frd_n_m[1] - (rr * jw0 - pp * jw2)
    t2 = moment_frd_n_m[2] - (pp * jw1 - qq * jw0)
    for i in range(3):
        xdot[X_OMEGA + i] = (p[P_JINV + 3 * i] * t0 + p[P_JINV + 3 * i + 1] * t1
                             + p[P_JINV + 3 * i + 2] * t2)


@njit(cache=True)
def mechanical_energy_j(x: F64, p: F64) -> float:
    """Kinetic (translational + rotational) plus potential energy, J (height = -pos_d)."""
    ke = 0.5 * p[P_MASS] * (x[X_VEL] ** 2 + x[X_VEL + 1] ** 2 + x[X_VEL + 2] ** 2)
    rot = 0.0
    for i in range(3):
        for k in range(3):
            rot += x[X_OMEGA + i] * p[P_J + 3 * i + k] * x[X_OMEGA + k]
    return float(ke + 0.5 * rot - p[P_MASS] * p[P_G] * x[X_POS + 2])
