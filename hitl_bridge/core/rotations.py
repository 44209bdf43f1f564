"""Attitude helpers: unit quaternions (w, x, y, z) mapping body FRD to NED, ZYX Euler angles.

All functions are numba kernels over float64 arrays so that the plant kernel can inline them.
``q_wxyz`` rotates a body vector into NED: ``v_ned = R(q) v_frd``. scipy's (x, y, z, w) order
appears only in :func:`q_wxyz_from_scipy_xyzw` / :func:`q_wxyz_to_scipy_xyzw` (used by tests
against ``scipy.spatial.transform.Rotation``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

F64 = NDArray[np.float64]



def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi) rad."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


#: :func:`wrap_pi` compiled, for numba kernels (the same formula, the same results)
wrap_pi_nb = njit(cache=True)(wrap_pi)

@njit(cache=True)
def quat_to_rotmat(q_wxyz: F64) -> F64:
    """R_ned_frd (3, 3) of a unit quaternion (4,) (w, x, y, z): v_ned = R v_frd."""
    r = np.empty((3, 3))
    quat_to_rotmat_into(q_wxyz, r)
    return r


@njit(cache=True)
def quat_to_rotmat_into(q_wxyz: F64, r: F64) -> None:
    """:func:`quat_to_rotmat` into a preallocated (3, 3) ``r`` (no allocation per tick)."""
    w, x, y, z = q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]
    r[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[0, 1] = 2.0 * (x * y - w * z)
    r[0, 2] = 2.0 * (x * z + w * y)
    r[1, 0] = 2.0 * (x * y + w * z)
    r[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[1, 2] = 2.0 * (y * z - w * x)
    r[2, 0] = 2.0 * (x * z - w * y)
    r[2, 1] = 2.0 * (y * z + w * x)
    r[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def quat_multiply(p_wxyz: F64, q_wxyz: F64) -> F64:
    """Hamilton product p ⊗ q (4,): rotation q first, then p."""
    pw, px, py, pz = p_wxyz[0], p_wxyz[1], p_wxyz[2], p_wxyz[3]
    qw, qx, qy, qz = q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]
    out = np.empty(4)
    out[0] = pw * qw - px * qx - py * qy - pz * qz
    out[1] = pw * qx + px * qw + py * qz - pz * qy
    out[2] = pw * qy - px * qz + py * qw + pz * qx
    out[3] = pw * qz + px * qy - py * qx + pz * qw
    return out


@njit(cache=True)
def quat_normalize(q_wxyz: F64) -> F64:
    """Unit quaternion (4,) with a non-negative scalar part (q and -q are the same rotation).

    Raises ``ValueError`` for a zero or non-finite quaternion.
    """
    n = math.sqrt(q_wxyz[0] ** 2 + q_wxyz[1] ** 2 + q_wxyz[2] ** 2 + q_wxyz[3] ** 2)
    if not (n > 0.0 and math.isfinite(n)):
        raise ValueError("quaternion must be finite and non-zero")
    s = 1.0 / n if q_wxyz[0] >= 0.0 else -1.0 / n
    out = np.empty(4)
    for i in range(4):
        out[i] = q_wxyz[i] * s
    return out


@njit(cache=True)
def euler_to_quat(phi_rad: float, theta_rad: float, psi_rad: float) -> F64:
    """q_wxyz (4,) of ZYX Euler angles (roll φ, pitch θ, yaw ψ), body FRD -> NED."""
    cr, sr = math.cos(0.5 * phi_rad), math.sin(0.5 * phi_rad)
    cp, sp = math.cos(0.5 * theta_rad), math.sin(0.5 * theta_rad)
    cy, sy = math.cos(0.5 * psi_rad), math.sin(0.5 * psi_rad)
    q = np.empty(4)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy
    return q


@njit(cache=True)
def quat_to_euler(q_wxyz: F64) -> F64:
    """ZYX Euler angles [φ, θ, ψ] (3,) rad of a unit quaternion; θ in [-π/2, π/2]."""
    w, x, y, z = q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]
    out = np.empty(3)
    out[0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - x * z)
    out[1] = math.asin(min(1.0, max(-1.0, s)))
    out[2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


@njit(cache=True)
def euler_rate_matrix(euler_rad: F64) -> F64:
    """R2(Θ) (3, 3) of MODEL.md: Θ̇ = R2 ω_frd. Singular at θ = ±90 deg (caller's concern)."""
    sphi, cphi = math.sin(euler_rad[0]), math.cos(euler_rad[0])
    ttheta, ctheta = math.tan(euler_rad[1]), math.cos(euler_rad[1])
    r = np.zeros((3, 3))
    r[0, 0] = 1.0
    r[0, 1] = sphi * ttheta
    r[0, 2] = cphi * ttheta
    r[1, 1] = cphi
    r[1, 2] = -sphi
    r[2, 1] = sphi / ctheta
    r[2, 2] = cphi / ctheta
    return r


def q_wxyz_from_scipy_xyzw(q_xyzw: F64) -> F64:
    """The one place scipy's (x, y, z, w) order is converted to ours (w, x, y, z)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    return np.array([q[3], q[0], q[1], q[2]])


def q_wxyz_to_scipy_xyzw(q_wxyz: F64) -> F64:
    """Our (w, x, y, z) to scipy's (x, y, z, w)."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    return np.array([q[1], q[2], q[3], q[0]])
