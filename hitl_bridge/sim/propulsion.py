"""Propulsion (MODEL.md eqs. 2-5): four lift rotors in PX4 quad-X order and one pusher.

T_i = c_T ϖ_i², Q_i = c_M ϖ_i², commanded speed ϖ_cmd = k_m δ + k_b, first-order motor lag
(τ_up / τ_down) discretized exactly over one physics step.  Forces and moments come from each
rotor's position and thrust axis (r × F) plus its reaction torque, whose direction
:func:`hitl_bridge.model.layout.pack_params` derives from the spin (CCW-from-above lift rotor ->
+z_b, PX4's positive KM).  Parameter and state indices: :mod:`hitl_bridge.model.layout`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.model.layout import (
    N_ROTORS,
    P_ROTOR,
    R_AXIS,
    R_CM,
    R_CT,
    R_KB,
    R_KM,
    R_KV1,
    R_KV2,
    R_LAG_DOWN,
    R_LAG_UP,
    R_POS,
    R_REACT,
    R_STRIDE,
    X_ROTOR,
)

F64 = NDArray[np.float64]


@njit(cache=True)
def motor_update(x: F64, throttle: F64, p: F64, voltage_scale: float = 1.0) -> None:
    """Advance the rotor speeds x[13:18] (rad/s) over one physics step, in place.

    throttle (>= 5,): δ_1..δ_5 in [0, 1]. Exact discretization of the first-order lag with
    the step's held command: ϖ += (ϖ_cmd − ϖ)(1 − exp(−dt/τ)), τ_up when speeding up.
    ``voltage_scale``: min(V / V_ref, 1) of the optional voltage limit (1: off, eq. 3 as is).
    """
    for i in range(N_ROTORS):
        base = P_ROTOR + i * R_STRIDE
        w_cmd = (p[base + R_KM] * throttle[i] + p[base + R_KB]) * voltage_scale  # eq. 3
        w = x[X_ROTOR + i]
        lag = p[base + R_LAG_UP] if w_cmd > w else p[base + R_LAG_DOWN]
        x[X_ROTOR + i] = w + (w_cmd - w) * lag


@njit(cache=True)
def propulsion_forces(rotor_rad_s: F64, p: F64, force_frd_n: F64, moment_frd_n_m: F64,
                      thrust_n: F64, air_vel_frd_m_s: F64) -> None:
    """F_p and M_p of the five rotors, body FRD, written into the output arrays.

    rotor_rad_s (5,): rotor speeds; thrust_n (5,) receives T_i (N); air_vel_frd_m_s (3,) the
    vehicle's velocity relative to the air (for the optional inflow loss, ``R_KV``).
    """
    for k in range(3):
        force_frd_n[k] = 0.0
        moment_frd_n_m[k] = 0.0
    for i in range(N_ROTORS):
        base = P_ROTOR + i * R_STRIDE
        w2 = rotor_rad_s[i] * rotor_rad_s[i]
        t = p[base + R_CT] * w2  # eq. 2
        kv1, kv2 = p[base + R_KV1], p[base + R_KV2]
        if kv1 != 0.0 or kv2 != 0.0:
            # axial inflow: the air speed along the thrust axis (climb for a lift rotor,
            # forward flight for the pusher); reverse flow is taken as none.
            # c_T w^2 C_T(J) / C_T0 with J = 2 pi V / (w D): c_T w^2 + kv1 w V + kv2 V^2
            v_in = max(air_vel_frd_m_s[0] * p[base + R_AXIS] + air_vel_frd_m_s[1]
                       * p[base + R_AXIS + 1] + air_vel_frd_m_s[2] * p[base + R_AXIS + 2], 0.0)
            t = max(t + kv1 * rotor_rad_s[i] * v_in + kv2 * v_in * v_in, 0.0)
        q = p[base + R_CM] * w2
        thrust_n[i] = t
        fx = t * p[base + R_AXIS]
        fy = t * p[base + R_AXIS + 1]
        fz = t * p[base + R_AXIS + 2]
        rx, ry, rz = p[base + R_POS], p[base + R_POS + 1], p[base + R_POS + 2]
        force_frd_n[0] += fx
        force_frd_n[1] += fy
        force_frd_n[2] += fz
        # eq. 4-5 generalised: r x F + reaction torque Q along the spin's reaction axis
        moment_frd_n_m[0] += ry * fz - rz * fy + q * p[base + R_REACT]
        moment_frd_n_m[1] += rz * fx - rx * fz + q * p[base + R_REACT + 1]
        moment_frd_n_m[2] += rx * fy - ry * fx + q * p[base + R_REACT + 2]
