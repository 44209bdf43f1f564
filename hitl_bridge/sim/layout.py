"""Index layout of the plant's flat arrays: state ``x``, parameters ``p``, outputs ``out``.

The numba kernels read these module-level integers as compile-time constants. The parameter
array is packed once from the frozen dataclasses by :func:`pack_params`; kernels never see a
dataclass.

State ``x`` (float64, shape (N_STATE,) = (21,)):

=========  =======================================================  ==========
slice      quantity                                                 frame/unit
=========  =======================================================  ==========
0:3        position of the centre of mass from home                  NED, m
3:6        velocity                                                  body FRD, m/s
6:10       attitude quaternion (w, x, y, z), body FRD -> NED         unit
10:13      angular velocity                                          FRD, rad/s
13:18      rotor speeds: lift 1-4 (PX4 quad-X order), pusher         rad/s
18:21      surface positions: aileron, right, left ruddervator       rad
=========  =======================================================  ==========

Only 0:13 are integrated by RK4; rotor speeds and surfaces are advanced once per physics step
(exact first-order lag, rate limit) and held within it.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.sim.params import SimParams, VehicleParams

F64 = NDArray[np.float64]

G_M_S2: Final = 9.80665

# --------------------------------------------------------------------------- state
X_POS: Final = 0
X_VEL: Final = 3
X_Q: Final = 6
X_OMEGA: Final = 10
X_ROTOR: Final = 13
X_SURF: Final = 18
N_RIGID: Final = 13
N_ROTORS: Final = 5
N_STATE: Final = 21

# --------------------------------------------------------------------------- wind vector (13,)
W_NED: Final = 0  # steady + gust wind, NED m/s
W_TURB: Final = 3  # Dryden linear turbulence, FRD m/s
W_TURB_RATE: Final = 6  # Dryden angular turbulence, FRD rad/s
W_MOMENT: Final = 9  # disturbance moment M_d, FRD N m
W_SCALE: Final = 12  # aerodynamic coefficient scale
N_WIND: Final = 13

# --------------------------------------------------------------------------- parameters
P_MASS: Final = 0
P_J: Final = 1  # 9 entries, row major, J = [[Jxx,0,-Jxz],[0,Jyy,0],[-Jxz,0,Jzz]]
P_JINV: Final = 10  # 9 entries
P_G: Final = 19
P_AERO_ON: Final = 20  # 1.0 / 0.0 switches, for tests and trim
P_PROP_ON: Final = 21
P_GROUND_ON: Final = 22
P_HOME_ALT: Final = 23
P_ISA_DT: Final = 24
# aerodynamics
P_S: Final = 25
P_B: Final = 26
P_C: Final = 27
P_STALL_M: Final = 28
P_STALL_A0: Final = 29
P_VRATE_MIN: Final = 30
P_CL0: Final = 31
P_CLA: Final = 32
P_CLQ: Final = 33
P_CLDE: Final = 34
P_CD0: Final = 35
P_CDA: Final = 36
P_CDA2: Final = 37
P_CDQ: Final = 38
P_CDDE: Final = 39
P_CM0: Final = 40
P_CMA: Final = 41
P_CMQ: Final = 42
P_CMDE: Final = 43
P_CY0: Final = 44
P_CYB: Final = 45
P_CYP: Final = 46
P_CYR: Final = 47
P_CYDA: Final = 48
P_CYDR: Final = 49
P_CL_0: Final = 50  # rolling moment C_ell
P_CL_B: Final = 51
P_CL_P: Final = 52
P_CL_R: Final = 53
P_CL_DA: Final = 54
P_CL_DR: Final = 55
P_CN0: Final = 56
P_CNB: Final = 57
P_CNP: Final = 58
P_CNR: Final = 59
P_CNDA: Final = 60
P_CNDR: Final = 61
# propulsion: per rotor i (0..4) a block of R_STRIDE entries from P_ROTOR + i * R_STRIDE
P_ROTOR: Final = 62
R_CT: Final = 0  # N/(rad/s)^2
R_CM: Final = 1  # N m/(rad/s)^2
R_KM: Final = 2  # rad/s per unit throttle
R_KB: Final = 3  # rad/s
R_LAG_UP: Final = 4  # 1 - exp(-dt / tau_up), per physics step
R_LAG_DOWN: Final = 5
R_POS: Final = 6  # 3 entries, FRD m
R_AXIS: Final = 9  # 3 entries, unit thrust direction, FRD
R_REACT: Final = 12  # 3 entries, unit direction of the body's reaction torque, FRD
R_KV1: Final = 15  # N per (rad/s x m/s): the inflow model's J term, 0 = static model
R_KV2: Final = 16  # N per (m/s)^2: its J^2 term
R_STRIDE: Final = 17
# surfaces
P_SURF_MAX: Final = P_ROTOR + N_ROTORS * R_STRIDE  # 3 entries, rad
P_SURF_RATE: Final = P_SURF_MAX + 3  # 3 entries, rad/s
# ground
P_GK: Final = P_SURF_RATE + 3
P_GC: Final = P_GK + 1
P_GMU: Final = P_GK + 2
P_GCT: Final = P_GK + 3
P_GN: Final = P_GK + 4  # number of contact points
P_GPTS: Final = P_GK + 5  # 3 * n entries, FRD m
N_PARAM_FIXED: Final = P_GPTS

# --------------------------------------------------------------------------- outputs
O_SPECIFIC: Final = 0  # (F_aero + F_prop + F_ground) / m, FRD m/s^2
O_F_AERO: Final = 3
O_F_PROP: Final = 6
O_F_GROUND: Final = 9
O_M_AERO: Final = 12  # M_a + M_delta
O_M_PROP: Final = 15
O_M_GROUND: Final = 18
O_THRUST: Final = 21  # 5 entries, N
O_AIR_VEL: Final = 26  # velocity relative to the air, FRD m/s
O_VA: Final = 29
O_ALPHA: Final = 30
O_BETA: Final = 31
O_RHO: Final = 32
O_N_CONTACT: Final = 33  # number of contact points touching
O_MAX_PEN: Final = 34  # deepest penetration, m (<= 0 when airborne)
O_VEL_NED: Final = 35
O_TEMP_K: Final = 38
O_PRESS_PA: Final = 39
N_OUT: Final = 40


def _reaction_direction(spin: str, viewed_along: F64) -> F64:
    """Unit direction of the reaction torque the body feels from a rotor.

    A rotor that turns counter-clockwise for an observer looking along ``viewed_along`` spins
    about ``-viewed_along``; the drag torque the motor fights is passed to the body with the
    opposite sign of the rotor's spin vector.  Lift rotors are viewed from above (looking along
    +z_b): CCW -> body torque +z_b, PX4's positive KM.  The pusher is viewed from behind
    (looking along +x_b): CW -> spin +x_b -> body torque -x_b.
    """
    spin_vec = -viewed_along if spin == "ccw" else viewed_along
    return np.asarray(-spin_vec, dtype=np.float64)


def pack_params(vehicle: VehicleParams, sim: SimParams, dt_s: float) -> F64:
    """Flat float64 parameter array for the kernels; ``dt_s`` is the physics step (motor lag).

    ``vehicle.model == "paper"`` packs the paper's equations only: every term of
    :data:`hitl_bridge.sim.params.PAPER_MODEL_OMITS` is zeroed (or its lag made instant, its
    stall blending pushed out of reach) here, so the kernels run the same code either way."""
    a = vehicle.aero
    paper = vehicle.model == "paper"
    gpts = vehicle.ground.contact_points_frd_m
    p = np.zeros(N_PARAM_FIXED + 3 * len(gpts))
    p[P_MASS] = vehicle.mass_kg
    j = vehicle.inertia.matrix()
    p[P_J:P_J + 9] = j.ravel()
    p[P_JINV:P_JINV + 9] = np.linalg.inv(j).ravel()
    p[P_G] = G_M_S2
    p[P_AERO_ON] = p[P_PROP_ON] = p[P_GROUND_ON] = 1.0
    p[P_HOME_ALT] = sim.home.alt_msl_m
    p[P_ISA_DT] = sim.isa_temperature_offset_k
    for idx, val in (
        (P_S, a.wing_area_m2), (P_B, a.span_m), (P_C, a.chord_m), (P_STALL_M, a.stall_blend_m),
        (P_STALL_A0, a.stall_alpha0_rad), (P_VRATE_MIN, a.rate_terms_min_airspeed_m_s),
        (P_CL0, a.C_L_0), (P_CLA, a.C_L_alpha), (P_CLQ, a.C_L_q), (P_CLDE, a.C_L_delta_e),
        (P_CD0, a.C_D_0), (P_CDA, a.C_D_alpha), (P_CDA2, a.C_D_alpha2), (P_CDQ, a.C_D_q),
        (P_CDDE, a.C_D_delta_e), (P_CM0, a.C_m_0), (P_CMA, a.C_m_alpha), (P_CMQ, a.C_m_q),
        (P_CMDE, a.C_m_delta_e), (P_CY0, a.C_Y_0), (P_CYB, a.C_Y_beta), (P_CYP, a.C_Y_p),
        (P_CYR, a.C_Y_r), (P_CYDA, a.C_Y_delta_a), (P_CYDR, a.C_Y_delta_r),
        (P_CL_0, a.C_ell_0), (P_CL_B, a.C_ell_beta), (P_CL_P, a.C_ell_p), (P_CL_R, a.C_ell_r),
        (P_CL_DA, a.C_ell_delta_a), (P_CL_DR, a.C_ell_delta_r), (P_CN0, a.C_n_0),
        (P_CNB, a.C_n_beta), (P_CNP, a.C_n_p), (P_CNR, a.C_n_r), (P_CNDA, a.C_n_delta_a),
        (P_CNDR, a.C_n_delta_r),
    ):
        p[idx] = val
    if paper:
        # sigma(alpha) = 0 for |alpha| < alpha0: the linear/quadratic forms at every alpha
        p[P_STALL_A0] = 1e6
        p[P_CDDE] = p[P_CDQ] = p[P_CYR] = 0.0
    prop = vehicle.propulsion
    down = np.array([0.0, 0.0, 1.0])
    fwd = np.array([1.0, 0.0, 0.0])
    rotors = [(prop.lift_motor, r, -down, down) for r in prop.lift_rotors]
    rotors.append((prop.pusher_motor, prop.pusher, fwd, fwd))
    for i, (motor, rotor, axis, viewed) in enumerate(rotors):
        base = P_ROTOR + i * R_STRIDE
        p[base + R_CT] = motor.c_t_n_per_rad_s2
        p[base + R_CM] = motor.c_m_nm_per_rad_s2
        p[base + R_KM] = motor.k_m_rad_s
        p[base + R_KB] = motor.k_b_rad_s
        # a lag of 1: the rotor reaches its commanded speed within the step (eq. 3 as written)
        p[base + R_LAG_UP] = 1.0 if paper else -math.expm1(-dt_s / motor.tau_up_s)
        p[base + R_LAG_DOWN] = 1.0 if paper else -math.expm1(-dt_s / motor.tau_down_s)
        p[base + R_POS:base + R_POS + 3] = rotor.position_frd_m
        p[base + R_AXIS:base + R_AXIS + 3] = axis
        p[base + R_REACT:base + R_REACT + 3] = _reaction_direction(rotor.spin, viewed)
        if paper and i == N_ROTORS - 1:
            p[base + R_REACT:base + R_REACT + 3] = 0.0  # eq. 5: no pusher torque
        if motor.propeller_diameter_m > 0 and not paper:
            ct0, ct1, ct2 = motor.thrust_coefficients_j
            k = 2.0 * math.pi / motor.propeller_diameter_m  # J = k V / w
            p[base + R_KV1] = motor.c_t_n_per_rad_s2 * ct1 / ct0 * k
            p[base + R_KV2] = motor.c_t_n_per_rad_s2 * ct2 / ct0 * k * k
    s = vehicle.surfaces
    for k, surf in enumerate((s.aileron, s.ruddervator_right, s.ruddervator_left)):
        p[P_SURF_MAX + k] = math.radians(surf.max_deflection_deg)
        p[P_SURF_RATE + k] = math.radians(surf.max_rate_deg_s)
    g = vehicle.ground
    p[P_GK] = g.stiffness_n_per_m
    p[P_GC] = g.damping_n_s_per_m
    p[P_GMU] = g.friction_coefficient
    p[P_GCT] = g.tangential_damping_n_s_per_m
    p[P_GN] = len(gpts)
    p[P_GPTS:] = np.asarray(gpts, dtype=np.float64).ravel()
    return p
