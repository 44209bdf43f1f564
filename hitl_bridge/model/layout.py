"""Index layout of the plant's flat arrays: state ``x``, parameters ``p``, outputs ``out``.

The numba kernels read these module-level integers as compile-time constants. The parameter
array is packed once from the frozen dataclasses by :func:`pack_params`; kernels never see a
dataclass.

The layouts are declared below with :class:`~hitl_bridge.core.packed.PackedLayout`; their
tables follow.

Only 0:13 are integrated by RK4; rotor speeds and surfaces are advanced once per physics step
(exact first-order lag, rate limit) and held within it.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.params import SimParams, VehicleParams

F64 = NDArray[np.float64]

# --------------------------------------------------------------------------- state
#: the plant's state ``x``; only 0:N_RIGID are integrated by RK4
STATE = PackedLayout("state x", [
    ("pos", 3, "position of the centre of mass from home, NED m"),
    ("vel", 3, "velocity, body FRD m/s"),
    ("q", 4, "attitude quaternion (w, x, y, z), body FRD -> NED"),
    ("omega", 3, "angular velocity, FRD rad/s"),
    ("rotor", 5, "rotor speeds: lift 1-4 (PX4 quad-X order), pusher, rad/s"),
    ("surf", 3, "surface positions: aileron, right, left ruddervator, rad"),
])
X_POS: Final = STATE.offset("pos")
X_VEL: Final = STATE.offset("vel")
X_Q: Final = STATE.offset("q")
X_OMEGA: Final = STATE.offset("omega")
X_ROTOR: Final = STATE.offset("rotor")
X_SURF: Final = STATE.offset("surf")
N_RIGID: Final = STATE.offset("rotor")
N_ROTORS: Final = STATE.size_of("rotor")
N_STATE: Final = STATE.size

# --------------------------------------------------------------------------- wind vector
#: the wind and disturbance vector the wind model writes and the kernels read
WIND = PackedLayout("wind vector", [
    ("ned", 3, "steady + gust wind, NED m/s"),
    ("turb", 3, "Dryden linear turbulence, FRD m/s"),
    ("turb_rate", 3, "Dryden angular turbulence, FRD rad/s"),
    ("moment", 3, "disturbance moment M_d, FRD N m"),
    ("scale", 1, "aerodynamic coefficient scale"),
])
W_NED: Final = WIND.offset("ned")
W_TURB: Final = WIND.offset("turb")
W_TURB_RATE: Final = WIND.offset("turb_rate")
W_MOMENT: Final = WIND.offset("moment")
W_SCALE: Final = WIND.offset("scale")
N_WIND: Final = WIND.size

# --------------------------------------------------------------------------- parameters
#: one rotor's block of the parameter array, from P_ROTOR + i * R_STRIDE (i = 0..4)
ROTOR = PackedLayout("rotor block", [
    ("ct", 1, "thrust coefficient, N/(rad/s)^2"),
    ("cm", 1, "torque coefficient, N m/(rad/s)^2"),
    ("km", 1, "rad/s per unit throttle"),
    ("kb", 1, "rad/s at zero throttle"),
    ("lag_up", 1, "1 - exp(-dt / tau_up), per physics step"),
    ("lag_down", 1, "1 - exp(-dt / tau_down)"),
    ("pos", 3, "rotor position, FRD m"),
    ("axis", 3, "unit thrust direction, FRD"),
    ("react", 3, "unit direction of the body's reaction torque, FRD"),
    ("kv1", 1, "inflow model's J term, N per (rad/s x m/s); 0 = static model"),
    ("kv2", 1, "inflow model's J^2 term, N per (m/s)^2"),
])
R_CT: Final = ROTOR.offset("ct")
R_CM: Final = ROTOR.offset("cm")
R_KM: Final = ROTOR.offset("km")
R_KB: Final = ROTOR.offset("kb")
R_LAG_UP: Final = ROTOR.offset("lag_up")
R_LAG_DOWN: Final = ROTOR.offset("lag_down")
R_POS: Final = ROTOR.offset("pos")
R_AXIS: Final = ROTOR.offset("axis")
R_REACT: Final = ROTOR.offset("react")
R_KV1: Final = ROTOR.offset("kv1")
R_KV2: Final = ROTOR.offset("kv2")
R_STRIDE: Final = ROTOR.size

#: the parameter array ``p`` (its last field, the contact points, has 3 entries per point)
PARAMS = PackedLayout("parameters p", [
    ("mass", 1, "mass, kg"),
    ("J", 9, "inertia, row major, J = [[Jxx,0,-Jxz],[0,Jyy,0],[-Jxz,0,Jzz]], kg m^2"),
    ("Jinv", 9, "inverse inertia, row major"),
    ("g", 1, "gravity, m/s^2"),
    ("aero_on", 1, "aerodynamics on (1) / off (0), for tests and trim"),
    ("prop_on", 1, "propulsion on / off"),
    ("ground_on", 1, "ground contact on / off"),
    ("home_alt", 1, "home altitude, m MSL"),
    ("isa_dt", 1, "ISA temperature offset, K"),
    ("wing_area", 1, "wing area S, m^2"),
    ("span", 1, "span b, m"),
    ("chord", 1, "mean chord c, m"),
    ("stall_m", 1, "stall blend sharpness M"),
    ("stall_a0", 1, "stall angle alpha_0, rad"),
    ("vrate_min", 1, "airspeed below which rate terms are dropped, m/s"),
    ("C_L_0", 1, "aerodynamic coefficient C_L_0"),
    ("C_L_alpha", 1, "aerodynamic coefficient C_L_alpha"),
    ("C_L_q", 1, "aerodynamic coefficient C_L_q"),
    ("C_L_delta_e", 1, "aerodynamic coefficient C_L_delta_e"),
    ("C_D_0", 1, "aerodynamic coefficient C_D_0"),
    ("C_D_alpha", 1, "aerodynamic coefficient C_D_alpha"),
    ("C_D_alpha2", 1, "aerodynamic coefficient C_D_alpha2"),
    ("C_D_q", 1, "aerodynamic coefficient C_D_q"),
    ("C_D_delta_e", 1, "aerodynamic coefficient C_D_delta_e"),
    ("C_m_0", 1, "aerodynamic coefficient C_m_0"),
    ("C_m_alpha", 1, "aerodynamic coefficient C_m_alpha"),
    ("C_m_q", 1, "aerodynamic coefficient C_m_q"),
    ("C_m_delta_e", 1, "aerodynamic coefficient C_m_delta_e"),
    ("C_Y_0", 1, "aerodynamic coefficient C_Y_0"),
    ("C_Y_beta", 1, "aerodynamic coefficient C_Y_beta"),
    ("C_Y_p", 1, "aerodynamic coefficient C_Y_p"),
    ("C_Y_r", 1, "aerodynamic coefficient C_Y_r"),
    ("C_Y_delta_a", 1, "aerodynamic coefficient C_Y_delta_a"),
    ("C_Y_delta_r", 1, "aerodynamic coefficient C_Y_delta_r"),
    ("C_ell_0", 1, "aerodynamic coefficient C_ell_0"),
    ("C_ell_beta", 1, "aerodynamic coefficient C_ell_beta"),
    ("C_ell_p", 1, "aerodynamic coefficient C_ell_p"),
    ("C_ell_r", 1, "aerodynamic coefficient C_ell_r"),
    ("C_ell_delta_a", 1, "aerodynamic coefficient C_ell_delta_a"),
    ("C_ell_delta_r", 1, "aerodynamic coefficient C_ell_delta_r"),
    ("C_n_0", 1, "aerodynamic coefficient C_n_0"),
    ("C_n_beta", 1, "aerodynamic coefficient C_n_beta"),
    ("C_n_p", 1, "aerodynamic coefficient C_n_p"),
    ("C_n_r", 1, "aerodynamic coefficient C_n_r"),
    ("C_n_delta_a", 1, "aerodynamic coefficient C_n_delta_a"),
    ("C_n_delta_r", 1, "aerodynamic coefficient C_n_delta_r"),
    ("rotors", 5 * ROTOR.size, "lift rotors 1-4 and the pusher, one rotor block each"),
    ("surf_max", 3, "surface deflection limits, rad"),
    ("surf_rate", 3, "surface rate limits, rad/s"),
    ("gk", 1, "ground stiffness, N/m"),
    ("gc", 1, "ground damping, N s/m"),
    ("gmu", 1, "ground friction coefficient"),
    ("gct", 1, "ground tangential damping, N s/m"),
    ("gn", 1, "number of contact points"),
    ("gpts", 0, "contact points, 3 per point, FRD m (sized when packed)"),
])
P_MASS: Final = PARAMS.offset("mass")
P_J: Final = PARAMS.offset("J")
P_JINV: Final = PARAMS.offset("Jinv")
P_G: Final = PARAMS.offset("g")
P_AERO_ON: Final = PARAMS.offset("aero_on")
P_PROP_ON: Final = PARAMS.offset("prop_on")
P_GROUND_ON: Final = PARAMS.offset("ground_on")
P_HOME_ALT: Final = PARAMS.offset("home_alt")
P_ISA_DT: Final = PARAMS.offset("isa_dt")
P_S: Final = PARAMS.offset("wing_area")
P_B: Final = PARAMS.offset("span")
P_C: Final = PARAMS.offset("chord")
P_STALL_M: Final = PARAMS.offset("stall_m")
P_STALL_A0: Final = PARAMS.offset("stall_a0")
P_VRATE_MIN: Final = PARAMS.offset("vrate_min")
P_CL0: Final = PARAMS.offset("C_L_0")
P_CLA: Final = PARAMS.offset("C_L_alpha")
P_CLQ: Final = PARAMS.offset("C_L_q")
P_CLDE: Final = PARAMS.offset("C_L_delta_e")
P_CD0: Final = PARAMS.offset("C_D_0")
P_CDA: Final = PARAMS.offset("C_D_alpha")
P_CDA2: Final = PARAMS.offset("C_D_alpha2")
P_CDQ: Final = PARAMS.offset("C_D_q")
P_CDDE: Final = PARAMS.offset("C_D_delta_e")
P_CM0: Final = PARAMS.offset("C_m_0")
P_CMA: Final = PARAMS.offset("C_m_alpha")
P_CMQ: Final = PARAMS.offset("C_m_q")
P_CMDE: Final = PARAMS.offset("C_m_delta_e")
P_CY0: Final = PARAMS.offset("C_Y_0")
P_CYB: Final = PARAMS.offset("C_Y_beta")
P_CYP: Final = PARAMS.offset("C_Y_p")
P_CYR: Final = PARAMS.offset("C_Y_r")
P_CYDA: Final = PARAMS.offset("C_Y_delta_a")
P_CYDR: Final = PARAMS.offset("C_Y_delta_r")
P_CL_0: Final = PARAMS.offset("C_ell_0")
P_CL_B: Final = PARAMS.offset("C_ell_beta")
P_CL_P: Final = PARAMS.offset("C_ell_p")
P_CL_R: Final = PARAMS.offset("C_ell_r")
P_CL_DA: Final = PARAMS.offset("C_ell_delta_a")
P_CL_DR: Final = PARAMS.offset("C_ell_delta_r")
P_CN0: Final = PARAMS.offset("C_n_0")
P_CNB: Final = PARAMS.offset("C_n_beta")
P_CNP: Final = PARAMS.offset("C_n_p")
P_CNR: Final = PARAMS.offset("C_n_r")
P_CNDA: Final = PARAMS.offset("C_n_delta_a")
P_CNDR: Final = PARAMS.offset("C_n_delta_r")
P_ROTOR: Final = PARAMS.offset("rotors")
P_SURF_MAX: Final = PARAMS.offset("surf_max")
P_SURF_RATE: Final = PARAMS.offset("surf_rate")
P_GK: Final = PARAMS.offset("gk")
P_GC: Final = PARAMS.offset("gc")
P_GMU: Final = PARAMS.offset("gmu")
P_GCT: Final = PARAMS.offset("gct")
P_GN: Final = PARAMS.offset("gn")
P_GPTS: Final = PARAMS.offset("gpts")
N_PARAM_FIXED: Final = PARAMS.size

# --------------------------------------------------------------------------- outputs
#: the kernel's outputs ``out`` of the last step
OUTPUTS = PackedLayout("outputs out", [
    ("specific", 3, "(F_aero + F_prop + F_ground) / m, FRD m/s^2"),
    ("f_aero", 3, "aerodynamic force, FRD N"),
    ("f_prop", 3, "propulsion force, FRD N"),
    ("f_ground", 3, "ground force, FRD N"),
    ("m_aero", 3, "aerodynamic moment M_a + M_delta, FRD N m"),
    ("m_prop", 3, "propulsion moment, FRD N m"),
    ("m_ground", 3, "ground moment, FRD N m"),
    ("thrust", 5, "rotor thrusts, N"),
    ("air_vel", 3, "velocity relative to the air, FRD m/s"),
    ("va", 1, "airspeed, m/s"),
    ("alpha", 1, "angle of attack, rad"),
    ("beta", 1, "sideslip, rad"),
    ("rho", 1, "air density, kg/m^3"),
    ("n_contact", 1, "number of contact points touching"),
    ("max_pen", 1, "deepest penetration, m (<= 0 when airborne)"),
    ("vel_ned", 3, "velocity, NED m/s"),
    ("temp_k", 1, "air temperature, K"),
    ("press_pa", 1, "static pressure, Pa"),
])
O_SPECIFIC: Final = OUTPUTS.offset("specific")
O_F_AERO: Final = OUTPUTS.offset("f_aero")
O_F_PROP: Final = OUTPUTS.offset("f_prop")
O_F_GROUND: Final = OUTPUTS.offset("f_ground")
O_M_AERO: Final = OUTPUTS.offset("m_aero")
O_M_PROP: Final = OUTPUTS.offset("m_prop")
O_M_GROUND: Final = OUTPUTS.offset("m_ground")
O_THRUST: Final = OUTPUTS.offset("thrust")
O_AIR_VEL: Final = OUTPUTS.offset("air_vel")
O_VA: Final = OUTPUTS.offset("va")
O_ALPHA: Final = OUTPUTS.offset("alpha")
O_BETA: Final = OUTPUTS.offset("beta")
O_RHO: Final = OUTPUTS.offset("rho")
O_N_CONTACT: Final = OUTPUTS.offset("n_contact")
O_MAX_PEN: Final = OUTPUTS.offset("max_pen")
O_VEL_NED: Final = OUTPUTS.offset("vel_ned")
O_TEMP_K: Final = OUTPUTS.offset("temp_k")
O_PRESS_PA: Final = OUTPUTS.offset("press_pa")
N_OUT: Final = OUTPUTS.size

#: the plant's truth snapshot (``Plant.truth_snapshot``): x[0:N_RIGID], the outputs at
#: ``SNAP_OUT + O_*``, then the geodetic position at :data:`SNAP_LAT`, ``SNAP_LON``,
#: ``SNAP_ALT`` (deg, deg, m); :class:`~hitl_bridge.core.measurements.GroundTruth`'s arrays are
#: views of it
SNAP_OUT: Final = N_RIGID
SNAP_LAT: Final = N_RIGID + N_OUT
SNAP_LON: Final = SNAP_LAT + 1
SNAP_ALT: Final = SNAP_LAT + 2
N_SNAP: Final = SNAP_LAT + 3


def zero_wind() -> F64:
    """Calm-air wind vector (13,): no wind, turbulence or disturbance, coefficient scale 1."""
    w = np.zeros(N_WIND)
    w[W_SCALE] = 1.0
    return w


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
    :data:`hitl_bridge.core.params.PAPER_MODEL_OMITS` is zeroed (or its lag made instant, its
    stall blending pushed out of reach) here, so the kernels run the same code either way."""
    a = vehicle.aero
    paper = vehicle.model == "paper"
    gpts = vehicle.ground.contact_points_frd_m
    p = np.zeros(N_PARAM_FIXED + 3 * len(gpts))
    p[P_MASS] = vehicle.mass_kg
    j = vehicle.inertia.matrix()
    p[P_J:P_J + 9] = j.ravel()
    p[P_JINV:P_JINV + 9] = np.linalg.inv(j).ravel()
    p[P_G] = G0_M_S2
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


__doc__ = "\n\n".join([__doc__ or "", *(lay.table() for lay in (STATE, WIND, PARAMS, ROTOR,
                                                                OUTPUTS))]) + "\n"
