"""The estimator's compiled kernels: quaternion helpers, the Mahony attitude filter with the
centripetal compensation, the per-axis Kalman filters with their delayed-fix ring, and one
tick (:func:`estimator_step`) and the ideal estimator's copy (:func:`ideal_step`); the
algorithm is described in :mod:`hitl_bridge.autopilot.estimation.estimator`."""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.autopilot.estimation.layout import (
    C_AS_NAN,
    C_BARO_NAN,
    C_GPS_NAN,
    C_GPS_NOFIX,
    C_GPS_OLD,
    C_IMU_DT,
    C_IMU_GAP,
    C_IMU_NAN,
    C_MAG_NAN,
    O_ACC,
    O_AIRSPEED,
    O_ALT,
    O_ATT_OK,
    O_EULER,
    O_HEAD_OK,
    O_OMEGA,
    O_POS,
    O_POS_OK,
    O_Q,
    O_VEL,
    P_BARO,
    P_BIAS_FREEZE,
    P_BIAS_MAX,
    P_COMP_ON,
    P_COMP_TAU,
    P_DECL,
    P_G,
    P_GPS_ALT,
    P_GPS_POS,
    P_GPS_TIMEOUT,
    P_GPS_VEL,
    P_HOME_ALT,
    P_HOME_ECEF,
    P_INIT_S,
    P_KI,
    P_KI_MAG,
    P_KP,
    P_KP_INIT,
    P_KP_MAG,
    P_MAG_TIMEOUT,
    P_MAX_DT,
    P_NORM_TOL,
    P_Q_ACC,
    P_Q_BIAS,
    P_R_NED_ECEF,
    P_STD_BIAS,
    P_STD_POS,
    P_STD_VEL,
    S_ACC_NED,
    S_ACC_WEIGHT,
    S_ACOMP,
    S_AIRSPEED,
    S_ALIGNED,
    S_BARO_REF,
    S_BARO_REF_SET,
    S_BIAS,
    S_CENT_INT,
    S_CENT_INT_PREV,
    S_COUNT,
    S_GPS_VEL_PREV,
    S_HAVE_GPS_PREV,
    S_HEAD,
    S_HEADING_ALIGNED,
    S_INIT_POS,
    S_INIT_VEL,
    S_KF_ON,
    S_MAG,
    S_OMEGA,
    S_Q,
    S_RHO,
    S_T_ALIGN,
    S_T_GPS_FUSED,
    S_T_GPS_PREV,
    S_T_GPS_RX,
    S_T_IMU,
    S_T_MAG,
    S_YAW_RATE,
    W_A_NED,
    W_NED,
    W_R,
)
from hitl_bridge.core.atmosphere import R_AIR_J_KG_K
from hitl_bridge.core.geodesy import geodetic_to_ecef
from hitl_bridge.core.rotations import quat_to_rotmat_into, wrap_pi_nb

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


# --------------------------------------------------------------------------- kernels
@njit(cache=True)
def _qmul_left(a0: float, a1: float, a2: float, a3: float, q: F64) -> None:
    """q <- a (x) q in place (Hamilton product), then normalize."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    q[0] = a0 * w - a1 * x - a2 * y - a3 * z
    q[1] = a0 * x + a1 * w + a2 * z - a3 * y
    q[2] = a0 * y - a1 * z + a2 * w + a3 * x
    q[3] = a0 * z + a1 * y - a2 * x + a3 * w
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] /= n


@njit(cache=True)
def _qmul_right(q: F64, b0: float, b1: float, b2: float, b3: float) -> None:
    """q <- q (x) b in place (Hamilton product), then normalize."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    q[0] = w * b0 - x * b1 - y * b2 - z * b3
    q[1] = w * b1 + x * b0 + y * b3 - z * b2
    q[2] = w * b2 - x * b3 + y * b0 + z * b1
    q[3] = w * b3 + x * b2 - y * b1 + z * b0
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:  # keep w >= 0: one representative per attitude
        n = -n
    for i in range(4):
        q[i] /= n


@njit(cache=True)
def _euler_to_q(phi: float, theta: float, psi: float, q: F64) -> None:
    """ZYX Euler angles (rad) -> q_wxyz (body FRD -> NED)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy


@njit(cache=True)
def _q_to_euler(q: F64, e: F64) -> None:
    """q_wxyz -> ZYX Euler [phi, theta, psi] (rad) into e (3,)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    e[0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    e[1] = math.asin(min(1.0, max(-1.0, s)))
    e[2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@njit(cache=True)
def _heading_error(s: F64, p: F64, r: F64) -> float:
    """Declination minus the heading of the horizontal magnetometer field in NED, rad."""
    mx, my, mz = s[S_MAG], s[S_MAG + 1], s[S_MAG + 2]
    mn = r[0, 0] * mx + r[0, 1] * my + r[0, 2] * mz
    me = r[1, 0] * mx + r[1, 1] * my + r[1, 2] * mz
    if mn * mn + me * me < 1e-12:
        return 0.0
    return wrap_pi_nb(p[P_DECL] - math.atan2(me, mn))


@njit(cache=True)
def _align(s: F64, p: F64, f: F64, have_mag: bool) -> None:
    """Roll and pitch from the specific force f (3,) FRD; yaw from the held magnetometer."""
    phi = math.atan2(-f[1], -f[2])
    theta = math.atan2(f[0], math.sqrt(f[1] * f[1] + f[2] * f[2]))
    psi = 0.0
    if have_mag:
        # Level the field: m_l = Ry(theta) Rx(phi) m_b, then psi = decl - heading(m_l).
        mx, my, mz = s[S_MAG], s[S_MAG + 1], s[S_MAG + 2]
        cph, sph, cth, sth = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        y1 = cph * my - sph * mz
        z1 = sph * my + cph * mz
        x2 = cth * mx + sth * z1
        psi = p[P_DECL] - math.atan2(y1, x2)
    _euler_to_q(phi, theta, psi, s[S_Q:S_Q + 4])
    if s[S_Q] < 0.0:
        for i in range(4):
            s[S_Q + i] = -s[S_Q + i]
    s[S_ALIGNED] = 1.0
    s[S_HEADING_ALIGNED] = 1.0 if have_mag else 0.0


@njit(cache=True)
def _phi(tau: float, m: F64) -> None:
    """Transition matrix F(tau) (3, 3) of [pos, vel, accel bias]: p' = p + v tau - b tau^2 / 2."""
    m[0, 0] = 1.0
    m[0, 1] = tau
    m[0, 2] = -0.5 * tau * tau
    m[1, 0] = 0.0
    m[1, 1] = 1.0
    m[1, 2] = -tau
    m[2, 0] = 0.0
    m[2, 1] = 0.0
    m[2, 2] = 1.0


@njit(cache=True)
def _kf_init(s: F64, p: F64, ring_t: F64, ring_x: F64, ring_p: F64, t_us: float) -> None:
    s[S_HEAD] = 0.0
    s[S_COUNT] = 1.0
    ring_t[0] = t_us
    ring_x[0, :, :] = 0.0
    ring_p[0, :, :, :] = 0.0
    for ax in range(3):
        ring_x[0, ax, 0] = s[S_INIT_POS + ax]
        ring_x[0, ax, 1] = s[S_INIT_VEL + ax]
        ring_p[0, ax, 0, 0] = p[P_STD_POS] ** 2
        ring_p[0, ax, 1, 1] = p[P_STD_VEL] ** 2
        ring_p[0, ax, 2, 2] = p[P_STD_BIAS] ** 2
    s[S_KF_ON] = 1.0


@njit(cache=True)
def _kf_propagate(p: F64, ring_x: F64, ring_p: F64, ring_u: F64, i: int, j: int) -> None:
    """Entry j = entry i propagated by ring_u[j] = [a_ned (3), dt, ...]: x' = F x + G a,
    P' = F P F^T + Q."""
    dt = ring_u[j, 3]
    qa = p[P_Q_ACC] ** 2
    qb = p[P_Q_BIAS] ** 2 * dt
    dt2 = dt * dt
    f01, f02, f12 = dt, -0.5 * dt2, -dt
    for ax in range(3):
        x0, v0, b0 = ring_x[i, ax, 0], ring_x[i, ax, 1], ring_x[i, ax, 2]
        a = ring_u[j, ax] - b0
        ring_x[j, ax, 0] = x0 + v0 * dt + 0.5 * a * dt2
        ring_x[j, ax, 1] = v0 + a * dt
        ring_x[j, ax, 2] = b0
        P = ring_p[i, ax]
        # A = F P (upper triangle of F P F^T only; P stays symmetric)
        a00 = P[0, 0] + f01 * P[1, 0] + f02 * P[2, 0]
        a01 = P[0, 1] + f01 * P[1, 1] + f02 * P[2, 1]
        a02 = P[0, 2] + f01 * P[1, 2] + f02 * P[2, 2]
        a11 = P[1, 1] + f12 * P[2, 1]
        a12 = P[1, 2] + f12 * P[2, 2]
        a22 = P[2, 2]
        Q = ring_p[j, ax]
        # continuous white acceleration (PSD qa) on [pos, vel], random walk on the bias
        Q[0, 0] = a00 + a01 * f01 + a02 * f02 + qa * dt2 * dt / 3.0
        Q[0, 1] = a01 + a02 * f12 + qa * dt2 / 2.0
        Q[0, 2] = a02
        Q[1, 1] = a11 + a12 * f12 + qa * dt
        Q[1, 2] = a12
        Q[2, 2] = a22 + qb
        Q[1, 0] = Q[0, 1]
        Q[2, 0] = Q[0, 2]
        Q[2, 1] = Q[1, 2]


@njit(cache=True)
def _kf_predict(s: F64, p: F64, ring_t: F64, ring_x: F64, ring_p: F64, ring_u: F64,
                t_us: float, a_ned: F64, dt: float) -> None:
    """Push a new ring entry: the head propagated by dt with input a_ned (3,) NED, m/s^2."""
    n = ring_t.shape[0]
    h = int(s[S_HEAD])
    j = (h + 1) % n
    ring_u[j, 0] = a_ned[0]
    ring_u[j, 1] = a_ned[1]
    ring_u[j, 2] = a_ned[2]
    ring_u[j, 3] = dt
    ring_u[j, 4] = 0.0
    _kf_propagate(p, ring_x, ring_p, ring_u, h, j)
    ring_t[j] = t_us
    s[S_HEAD] = j
    s[S_COUNT] = min(s[S_COUNT] + 1.0, float(n))


@njit(cache=True)
def _kf_scalar(ring_x: F64, ring_p: F64, k: int, ax: int, h0: float, h1: float, h2: float,
               z: float, r_var: float) -> None:
    """Scalar measurement z = [h0 h1 h2] x + noise (variance r_var) on axis ax of entry k."""
    P = ring_p[k, ax]
    x = ring_x[k, ax]
    ph0 = P[0, 0] * h0 + P[0, 1] * h1 + P[0, 2] * h2
    ph1 = P[1, 0] * h0 + P[1, 1] * h1 + P[1, 2] * h2
    ph2 = P[2, 0] * h0 + P[2, 1] * h1 + P[2, 2] * h2
    sv = h0 * ph0 + h1 * ph1 + h2 * ph2 + r_var
    y = z - (h0 * x[0] + h1 * x[1] + h2 * x[2])
    k0, k1, k2 = ph0 / sv, ph1 / sv, ph2 / sv
    x[0] += k0 * y
    x[1] += k1 * y
    x[2] += k2 * y
    # P <- P - K (P h)^T, written symmetric
    P[0, 0] -= k0 * ph0
    P[0, 1] -= k0 * ph1
    P[0, 2] -= k0 * ph2
    P[1, 1] -= k1 * ph1
    P[1, 2] -= k1 * ph2
    P[2, 2] -= k2 * ph2
    P[1, 0] = P[0, 1]
    P[2, 0] = P[0, 2]
    P[2, 1] = P[1, 2]
    for i in range(3):
        if P[i, i] < 1e-12:
            P[i, i] = 1e-12


@njit(cache=True)
def _kf_replay(p: F64, ring_x: F64, ring_p: F64, ring_u: F64, k: int, head: int) -> None:
    """Re-propagate entries k+1..head from corrected entry k with their stored inputs and baro
    measurements: a delayed (out-of-sequence) measurement fused exactly."""
    n = ring_x.shape[0]
    j = k
    baro_var = p[P_BARO] ** 2
    while j != head:
        i = j
        j = (j + 1) % n
        _kf_propagate(p, ring_x, ring_p, ring_u, i, j)
        if ring_u[j, 4] != 0.0:
            _kf_scalar(ring_x, ring_p, j, 2, 1.0, 0.0, 0.0, ring_u[j, 5], baro_var)


@njit(cache=True)
def _all_finite3(v: F64) -> bool:
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


@njit(cache=True)
def _geodetic_to_ned(p: F64, lat_deg: float, lon_deg: float, alt_m: float, out: F64) -> None:
    """WGS-84 geodetic -> NED (3,) of the home tangent plane (exact, via ECEF), m."""
    x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
    dx = x - p[P_HOME_ECEF]
    dy = y - p[P_HOME_ECEF + 1]
    dz = z - p[P_HOME_ECEF + 2]
    for i in range(3):
        out[i] = (p[P_R_NED_ECEF + 3 * i] * dx + p[P_R_NED_ECEF + 3 * i + 1] * dy
                  + p[P_R_NED_ECEF + 3 * i + 2] * dz)


@njit(cache=True)
def _imu_step(s: F64, p: F64, ring_t: F64, ring_x: F64, ring_p: F64, ring_u: F64, counts: I64,
              work: F64, t_us: float, f: F64, gyro: F64) -> None:
    r = work[W_R:W_R + 9].reshape(3, 3)
    a_ned = work[W_A_NED:W_A_NED + 3]
    g = p[P_G]
    if s[S_ALIGNED] == 0.0:
        have_mag = s[S_T_MAG] >= 0.0 and (t_us - s[S_T_MAG]) * 1e-6 <= p[P_MAG_TIMEOUT]
        _align(s, p, f, have_mag)
    if s[S_KF_ON] == 0.0:
        _kf_init(s, p, ring_t, ring_x, ring_p, t_us)
        if s[S_T_ALIGN] == 0.0:  # aligned from this sample: start the raised-gain phase
            s[S_T_ALIGN] = t_us
        dt = 0.0
    else:
        dt = (t_us - s[S_T_IMU]) * 1e-6
        if dt <= 0.0:
            counts[C_IMU_DT] += 1
            return
        if dt > p[P_MAX_DT]:
            counts[C_IMU_GAP] += 1
            dt = p[P_MAX_DT]
    s[S_T_IMU] = t_us
    q = s[S_Q:S_Q + 4]
    quat_to_rotmat_into(q, r)
    init_phase = (t_us - s[S_T_ALIGN]) * 1e-6 < p[P_INIT_S]

    # Centripetal term omega_ned x v_ned = R (omega_b x v_b): bias-corrected gyro rotated to
    # NED, crossed with the Kalman filter's velocity (head entry). Instantaneous: no lag.
    h = int(s[S_HEAD])
    wb0 = gyro[0] - s[S_BIAS]
    wb1 = gyro[1] - s[S_BIAS + 1]
    wb2 = gyro[2] - s[S_BIAS + 2]
    wn0 = r[0, 0] * wb0 + r[0, 1] * wb1 + r[0, 2] * wb2
    wn1 = r[1, 0] * wb0 + r[1, 1] * wb1 + r[1, 2] * wb2
    wn2 = r[2, 0] * wb0 + r[2, 1] * wb1 + r[2, 2] * wb2
    vn0, vn1, vn2 = ring_x[h, 0, 1], ring_x[h, 1, 1], ring_x[h, 2, 1]
    cn0 = wn1 * vn2 - wn2 * vn1
    cn1 = wn2 * vn0 - wn0 * vn2
    cn2 = wn0 * vn1 - wn1 * vn0
    s[S_CENT_INT] += cn0 * dt
    s[S_CENT_INT + 1] += cn1 * dt
    s[S_CENT_INT + 2] += cn2 * dt

    # Tilt: measured specific force vs the one predicted from omega x v plus the GPS remainder.
    gps_recent = (s[S_T_GPS_RX] >= 0.0
                  and (t_us - s[S_T_GPS_RX]) * 1e-6 <= p[P_GPS_TIMEOUT])
    ac0, ac1, ac2 = 0.0, 0.0, 0.0
    if p[P_COMP_ON] != 0.0 and gps_recent:
        ac0 = cn0 + s[S_ACOMP]
        ac1 = cn1 + s[S_ACOMP + 1]
        ac2 = cn2 + s[S_ACOMP + 2]
    fn0, fn1, fn2 = ac0, ac1, ac2 - g  # predicted specific force, NED
    fb0 = r[0, 0] * fn0 + r[1, 0] * fn1 + r[2, 0] * fn2  # R^T f_ned
    fb1 = r[0, 1] * fn0 + r[1, 1] * fn1 + r[2, 1] * fn2
    fb2 = r[0, 2] * fn0 + r[1, 2] * fn1 + r[2, 2] * fn2
    n_pred = math.sqrt(fb0 * fb0 + fb1 * fb1 + fb2 * fb2)
    n_meas = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    ea0, ea1, ea2 = 0.0, 0.0, 0.0
    w = 0.0
    if n_meas > 1e-3 * g and n_pred > 1e-3 * g:
        w = max(0.0, 1.0 - abs(n_meas - n_pred) / (p[P_NORM_TOL] * g))
        u0, u1, u2 = f[0] / n_meas, f[1] / n_meas, f[2] / n_meas
        v0, v1, v2 = fb0 / n_pred, fb1 / n_pred, fb2 / n_pred
        # Mahony's omega_mes = v_measured x v_estimated
        ea0 = w * (u1 * v2 - u2 * v1)
        ea1 = w * (u2 * v0 - u0 * v2)
        ea2 = w * (u0 * v1 - u1 * v0)
    s[S_ACC_WEIGHT] = w

    # Heading: rotation about NED down, expressed in body axes (R^T [0, 0, e_psi]).
    em0, em1, em2 = 0.0, 0.0, 0.0
    if (s[S_HEADING_ALIGNED] != 0.0 and s[S_T_MAG] >= 0.0
            and (t_us - s[S_T_MAG]) * 1e-6 <= p[P_MAG_TIMEOUT]):
        e_psi = _heading_error(s, p, r)
        em0, em1, em2 = r[2, 0] * e_psi, r[2, 1] * e_psi, r[2, 2] * e_psi

    kp, kpm = p[P_KP], p[P_KP_MAG]
    if init_phase:
        kp = max(kp, p[P_KP_INIT])
        kpm = max(kpm, p[P_KP_INIT])
    elif dt > 0.0 and (ea0 * ea0 + ea1 * ea1 + ea2 * ea2 + em0 * em0 + em1 * em1
                       + em2 * em2) < p[P_BIAS_FREEZE] ** 2:
        # Integrate the bias only on small errors: a large error is a transient (alignment,
        # a disturbed field), and integrating it winds the bias up.
        bmax = p[P_BIAS_MAX]
        b0 = s[S_BIAS] - dt * (p[P_KI] * ea0 + p[P_KI_MAG] * em0)
        b1 = s[S_BIAS + 1] - dt * (p[P_KI] * ea1 + p[P_KI_MAG] * em1)
        b2 = s[S_BIAS + 2] - dt * (p[P_KI] * ea2 + p[P_KI_MAG] * em2)
        s[S_BIAS] = min(bmax, max(-bmax, b0))
        s[S_BIAS + 1] = min(bmax, max(-bmax, b1))
        s[S_BIAS + 2] = min(bmax, max(-bmax, b2))
    for i in range(3):
        s[S_OMEGA + i] = gyro[i] - s[S_BIAS + i]
    wc0 = s[S_OMEGA] + kp * ea0 + kpm * em0
    wc1 = s[S_OMEGA + 1] + kp * ea1 + kpm * em1
    wc2 = s[S_OMEGA + 2] + kp * ea2 + kpm * em2
    if dt > 0.0:
        # q <- q (x) exp(omega dt / 2): exact for a rate constant over the tick
        wn = math.sqrt(wc0 * wc0 + wc1 * wc1 + wc2 * wc2)
        half = 0.5 * wn * dt
        if wn > 1e-12:
            sk = math.sin(half) / wn
        else:
            sk = 0.5 * dt
        _qmul_right(q, math.cos(half), wc0 * sk, wc1 * sk, wc2 * sk)
        quat_to_rotmat_into(q, r)

    # Yaw rate about NED down; turns the GPS-derived acceleration with the flight path.
    yr = r[2, 0] * s[S_OMEGA] + r[2, 1] * s[S_OMEGA + 1] + r[2, 2] * s[S_OMEGA + 2]
    s[S_YAW_RATE] = yr
    if dt > 0.0 and yr != 0.0:
        ca, sa = math.cos(yr * dt), math.sin(yr * dt)
        an, ae = s[S_ACOMP], s[S_ACOMP + 1]
        s[S_ACOMP] = ca * an - sa * ae
        s[S_ACOMP + 1] = sa * an + ca * ae

    # Kinematic acceleration a = R f + g (NED), drives the Kalman filter.
    for i in range(3):
        a_ned[i] = r[i, 0] * f[0] + r[i, 1] * f[1] + r[i, 2] * f[2]
    a_ned[2] += g
    if dt > 0.0:
        _kf_predict(s, p, ring_t, ring_x, ring_p, ring_u, t_us, a_ned, dt)
    h = int(s[S_HEAD])
    for i in range(3):
        ring_u[h, 6 + i] = s[S_CENT_INT + i]
    for i in range(3):
        s[S_ACC_NED + i] = a_ned[i] - ring_x[h, i, 2]


@njit(cache=True)
def _gps_step(s: F64, p: F64, ring_t: F64, ring_x: F64, ring_p: F64, ring_u: F64, counts: I64,
              work: F64, t_now_us: float, t_fix_us: float, lat_deg: float, lon_deg: float,
              alt_m: float, vel: F64, eph_m: float, epv_m: float) -> None:
    n = ring_t.shape[0]
    head = int(s[S_HEAD])
    cnt = int(s[S_COUNT])
    # Ring entry k: the latest with t_k <= t_fix (or the head, extrapolated forward).
    k = head
    found = False
    for _ in range(cnt):
        if ring_t[k] <= t_fix_us:
            found = True
            break
        k = (k - 1) % n
    if not found:
        counts[C_GPS_OLD] += 1
        return
    tau = (t_fix_us - ring_t[k]) * 1e-6
    ned = work[W_NED:W_NED + 3]
    _geodetic_to_ned(p, lat_deg, lon_deg, alt_m, ned)
    r_pos = max(p[P_GPS_POS], eph_m) ** 2
    r_vel = p[P_GPS_VEL] ** 2
    # Measurement rows at t_fix: H F(tau) with H = [1 0 0] (pos) or [0 1 0] (vel).
    h2 = -0.5 * tau * tau
    for ax in range(2):
        _kf_scalar(ring_x, ring_p, k, ax, 1.0, tau, h2, ned[ax], r_pos)
    if s[S_BARO_REF_SET] == 0.0:
        _kf_scalar(ring_x, ring_p, k, 2, 1.0, tau, h2, ned[2], max(p[P_GPS_ALT], epv_m) ** 2)
    for ax in range(3):
        _kf_scalar(ring_x, ring_p, k, ax, 0.0, 1.0, -tau, vel[ax], r_vel)
    _kf_replay(p, ring_x, ring_p, ring_u, k, head)

    # GPS-derived remainder for the tilt reference (low-passed finite difference): the
    # GPS velocity difference minus the part the instantaneous centripetal term omega x v
    # already supplies over the same interval (its running integral at the ring entry of the
    # fix's validity time, less its value at the previous fix), so nothing is counted twice.
    cent_k0, cent_k1, cent_k2 = ring_u[k, 6], ring_u[k, 7], ring_u[k, 8]
    if s[S_HAVE_GPS_PREV] != 0.0:
        dtg = (t_fix_us - s[S_T_GPS_PREV]) * 1e-6
        if 0.0 < dtg <= 0.5:
            alpha = dtg / (p[P_COMP_TAU] + dtg)
            a_n = (vel[0] - s[S_GPS_VEL_PREV] - (cent_k0 - s[S_CENT_INT_PREV])) / dtg
            a_e = (vel[1] - s[S_GPS_VEL_PREV + 1] - (cent_k1 - s[S_CENT_INT_PREV + 1])) / dtg
            a_d = (vel[2] - s[S_GPS_VEL_PREV + 2] - (cent_k2 - s[S_CENT_INT_PREV + 2])) / dtg
            # The difference is the remainder at the interval's middle, lag seconds ago; an
            # along-track part turns with the velocity: rotate it forward by the yaw rate over
            # the lag (and the filter state turns at the yaw rate every IMU tick).
            lag = (t_now_us - t_fix_us) * 1e-6 + 0.5 * dtg
            ang = s[S_YAW_RATE] * lag
            ca, sa = math.cos(ang), math.sin(ang)
            a_n, a_e = ca * a_n - sa * a_e, sa * a_n + ca * a_e
            s[S_ACOMP] += alpha * (a_n - s[S_ACOMP])
            s[S_ACOMP + 1] += alpha * (a_e - s[S_ACOMP + 1])
            s[S_ACOMP + 2] += alpha * (a_d - s[S_ACOMP + 2])
        elif dtg > 0.5:  # a GPS outage: restart from the next difference
            s[S_ACOMP:S_ACOMP + 3] = 0.0
    for i in range(3):
        s[S_GPS_VEL_PREV + i] = vel[i]
    s[S_CENT_INT_PREV] = cent_k0
    s[S_CENT_INT_PREV + 1] = cent_k1
    s[S_CENT_INT_PREV + 2] = cent_k2
    s[S_T_GPS_PREV] = t_fix_us
    s[S_HAVE_GPS_PREV] = 1.0
    s[S_T_GPS_FUSED] = t_fix_us
    s[S_T_GPS_RX] = t_now_us


@njit(cache=True)
def estimator_step(s: F64, p: F64, ring_t: F64, ring_x: F64, ring_p: F64, ring_u: F64, counts: I64,
          work: F64, o: F64, t_us: float, imu_on: bool, accel: F64, gyro: F64, mag_on: bool,
          mag: F64, baro: F64, air: F64, gps_on: bool, gps: F64, gps_vel: F64) -> None:
    """One physics tick. baro = [on, pressure_hpa, temperature_c, pressure_alt_m],
    air = [on, diff_pressure_hpa], gps = [time_us, lat, lon, alt, eph, epv, fix_type]."""
    if mag_on:
        if _all_finite3(mag):
            for i in range(3):
                s[S_MAG + i] = mag[i]
            s[S_T_MAG] = t_us
            if s[S_ALIGNED] != 0.0 and s[S_HEADING_ALIGNED] == 0.0:
                r = work[W_R:W_R + 9].reshape(3, 3)
                quat_to_rotmat_into(s[S_Q:S_Q + 4], r)
                e = _heading_error(s, p, r)
                _qmul_left(math.cos(0.5 * e), 0.0, 0.0, math.sin(0.5 * e), s[S_Q:S_Q + 4])
                s[S_HEADING_ALIGNED] = 1.0
        else:
            counts[C_MAG_NAN] += 1
    if imu_on:
        if _all_finite3(accel) and _all_finite3(gyro):
            _imu_step(s, p, ring_t, ring_x, ring_p, ring_u, counts, work, t_us, accel, gyro)
        else:
            counts[C_IMU_NAN] += 1
    kf_on = s[S_KF_ON] != 0.0
    if baro[0] != 0.0:
        if math.isfinite(baro[1]) and math.isfinite(baro[2]) and math.isfinite(baro[3]):
            tk = baro[2] + 273.15
            if baro[1] > 0.0 and tk > 0.0:
                s[S_RHO] = baro[1] * 100.0 / (R_AIR_J_KG_K * tk)
            if kf_on:
                head = int(s[S_HEAD])
                if s[S_BARO_REF_SET] == 0.0:
                    s[S_BARO_REF] = baro[3] + ring_x[head, 2, 0]
                    s[S_BARO_REF_SET] = 1.0
                z = s[S_BARO_REF] - baro[3]
                ring_u[head, 4] = 1.0
                ring_u[head, 5] = z
                _kf_scalar(ring_x, ring_p, head, 2, 1.0, 0.0, 0.0, z, p[P_BARO] ** 2)
        else:
            counts[C_BARO_NAN] += 1
    if air[0] != 0.0:
        if math.isfinite(air[1]):
            s[S_AIRSPEED] = math.sqrt(2.0 * max(air[1], 0.0) * 100.0 / s[S_RHO])
        else:
            counts[C_AS_NAN] += 1
    if gps_on:
        ok = math.isfinite(gps[0]) and _all_finite3(gps_vel)
        for i in range(1, 7):
            ok = ok and math.isfinite(gps[i])
        if not ok:
            counts[C_GPS_NAN] += 1
        elif gps[6] < 3.0:
            counts[C_GPS_NOFIX] += 1
        elif kf_on:
            _gps_step(s, p, ring_t, ring_x, ring_p, ring_u, counts, work, t_us, gps[0], gps[1],
                      gps[2], gps[3], gps_vel, gps[4], gps[5])

    # Output
    for i in range(4):
        o[O_Q + i] = s[S_Q + i]
    _q_to_euler(s[S_Q:S_Q + 4], o[O_EULER:O_EULER + 3])
    head = int(s[S_HEAD])
    for i in range(3):
        o[O_OMEGA + i] = s[S_OMEGA + i]
        o[O_POS + i] = ring_x[head, i, 0]
        o[O_VEL + i] = ring_x[head, i, 1]
        o[O_ACC + i] = s[S_ACC_NED + i]
    o[O_AIRSPEED] = s[S_AIRSPEED]
    o[O_ALT] = p[P_HOME_ALT] - ring_x[head, 2, 0]
    o[O_ATT_OK] = s[S_ALIGNED]
    o[O_HEAD_OK] = s[S_HEADING_ALIGNED]
    o[O_POS_OK] = 1.0 if (kf_on and s[S_T_GPS_RX] >= 0.0
                          and (t_us - s[S_T_GPS_RX]) * 1e-6 <= p[P_GPS_TIMEOUT]) else 0.0


@njit(cache=True)
def ideal_step(q: F64, f_frd: F64, omega_frd: F64, pos_ned: F64, vel_ned: F64, g: float,
           o: F64) -> bool:
    """The truth into o: q, omega, position, velocity copied, Euler angles and
    a_ned = R f + g derived. Returns whether every value of ``o`` is finite."""
    for i in range(4):
        o[O_Q + i] = q[i]
    for i in range(3):
        o[O_OMEGA + i] = omega_frd[i]
        o[O_POS + i] = pos_ned[i]
        o[O_VEL + i] = vel_ned[i]
    _q_to_euler(q, o[O_EULER:O_EULER + 3])
    w, x, y, z = q[0], q[1], q[2], q[3]
    o[O_ACC] = ((1 - 2 * (y * y + z * z)) * f_frd[0] + 2 * (x * y - w * z) * f_frd[1]
                + 2 * (x * z + w * y) * f_frd[2])
    o[O_ACC + 1] = (2 * (x * y + w * z) * f_frd[0] + (1 - 2 * (x * x + z * z)) * f_frd[1]
                    + 2 * (y * z - w * x) * f_frd[2])
    o[O_ACC + 2] = (2 * (x * z - w * y) * f_frd[0] + 2 * (y * z + w * x) * f_frd[1]
                    + (1 - 2 * (x * x + y * y)) * f_frd[2]) + g
    total = 0.0
    for i in range(o.shape[0]):
        total += o[i] * 0.0  # 0 for a finite value, NaN for NaN or inf
    return total == 0.0
