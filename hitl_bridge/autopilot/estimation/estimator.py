"""The stand-in autopilot's state estimator: attitude, position, velocity from the sensors alone.

Two estimators share one output type, :class:`StateEstimate`:

* :class:`Estimator` works from :class:`~hitl_bridge.core.measurements.SensorFrame` only, so that a
  loop closed through it sees sensor noise, biases, rates and GPS delay as a HITL autopilot does.
* :class:`IdealEstimator` copies :class:`~hitl_bridge.core.measurements.GroundTruth`, as the
  paper's numerical simulations (Section 4) feed the controller the true state.

Choices (what a reader would ask first):

* **Attitude** is a Mahony complementary filter on the quaternion ``q_wxyz`` (body FRD -> NED):
  gyro integration (exact exponential of the corrected rate over the tick), accelerometer tilt
  correction, magnetometer heading correction, integral gyro bias estimation.
* **Accelerated flight.** In a turn the accelerometer measures ``R^T (a_ned - g)``, not
  ``-R^T g``, so the tilt reference is the *predicted* specific force. The kinematic
  acceleration is split as ``a_b = omega x v_b + dv_b/dt`` (in NED: ``a_ned = omega_ned x v_ned
  + R dv_b/dt``) and the two parts come from different sources:

  - ``omega_ned x v_ned`` (centripetal) is *instantaneous*: the bias-corrected gyro rotated to
    NED, crossed with the Kalman filter's velocity. That velocity is GPS-anchored and is used,
    not differentiated, so there is no circularity; a tilt error delta changes the term by
    ``(delta x omega_ned) x v``, a product of two small quantities. This term alone
    compensates a coordinated turn, steady or changing, with no lag.
  - the remainder ``R dv_b/dt`` (along-track acceleration, slow changes of the body-axis
    velocity) comes from the GPS: the finite difference of consecutive GPS velocities (the
    ArduPilot DCM approach, independent of the attitude estimate) *minus the integral of the
    centripetal term over the same interval* (a running integral, stored per ring entry and
    read at each fix's validity time), low-passed (``accel_compensation_tau_s``). Subtracting
    the integral over exactly the GPS interval is what keeps the turn from being counted twice:
    in a coordinated turn the remainder is ~0 whatever the lag. The difference describes the
    interval's middle, ~0.15 s ago; it is turned forward by the yaw rate over that lag and
    keeps turning at the yaw rate every IMU tick. A change of along-track acceleration still
    lags ~0.45 s (see the tests).

  The reference is ``omega x v + remainder`` while a GPS fix is recent; without GPS both parts
  are zero (the velocity is then unanchored) and only the weighting acts: the correction is
  weighted down, to zero, as ``|f|`` departs from ``|a_ned - g|`` (``accel_norm_tolerance``).
* **Heading.** The magnetometer is rotated to NED, only its horizontal direction is compared
  with the declination, and the correction is applied as a rotation about the NED down axis
  (``R^T [0, 0, e_psi]`` in body axes), so a disturbed or inclined field never tilts the estimate.
* **Alignment.** The first valid accelerometer sample gives roll and pitch, the latest
  magnetometer sample gives yaw (if none yet, yaw starts at 0 and snaps to the magnetometer when
  its first sample arrives). For ``attitude_init_duration_s`` after alignment the proportional
  gains are raised to ``attitude_kp_init_rad_s`` and the bias integrators are frozen.
* **Position/velocity** is a linear Kalman filter, one 3-state ``[pos, vel, accel bias]`` filter
  per NED axis, driven at the IMU rate by the rotated accelerometer plus gravity. GPS position and
  velocity (N, E; velocity only on D) are fused at the fix's *validity time*: the filter keeps a
  ring (``history_s``) of its past states, covariances, IMU inputs and baro measurements; the
  fix updates the stored entry at its validity time and the entries after it are re-propagated
  and their baro updates re-applied, which is exactly the filter that had the fix in time.
* **Height** is the baro altitude relative to its value at the first baro sample (the filter's
  down position at that moment, 0 at home): PX4's default baro height reference. GPS altitude is
  used only when no baro sample was ever accepted.
* **Airspeed** is ``sqrt(2 dp / rho)`` with rho from the baro pressure and temperature (ISA at
  home altitude until the first baro sample): true airspeed for an incompressible pitot.
* **Bad samples.** A sample with a NaN/inf field, or an IMU sample whose time does not advance,
  is rejected and counted in :attr:`Estimator.counters`; a GPS sample without a 3D fix is
  skipped and counted. No NaN reaches the estimate.

All per-tick work is one numba kernel call over flat float64 arrays; the shell owns the arrays
and returns the *same* :class:`StateEstimate` object every tick, overwritten in place (its
arrays are views into the kernel's output buffer). Call :meth:`StateEstimate.copy` to keep one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.core.atmosphere import R_AIR_J_KG_K, isa
from hitl_bridge.core.config import num
from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.geodesy import geodetic_to_ecef
from hitl_bridge.core.measurements import GroundTruth, SensorFrame
from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.params import SimParams
from hitl_bridge.core.rotations import quat_to_rotmat_into, wrap_pi_nb

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

# WGS-84


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True, kw_only=True)
class EstimatorParams:
    """Gains and noise figures of :class:`Estimator` (embedded in the autopilot config).

    Attitude gains are in rad/s per unit vector error (Mahony's k_P) and 1/s^2 (k_I).
    Kalman filter figures are standard deviations in SI units.
    """

    #: Mahony proportional gain on the accelerometer tilt error, rad/s
    attitude_kp_rad_s: float = num(1.0, gt=0, le=50)
    #: Mahony integral gain (gyro bias) on the tilt error, 1/s^2
    attitude_ki_per_s2: float = num(0.1, ge=0, le=10)
    #: raised proportional gain (tilt and heading) right after alignment, rad/s
    attitude_kp_init_rad_s: float = num(5.0, gt=0, le=100)
    #: how long the raised gain lasts after alignment (bias integrators frozen meanwhile), s
    attitude_init_duration_s: float = num(2.0, ge=0, le=60)
    #: proportional gain on the magnetometer heading error, rad/s
    heading_kp_rad_s: float = num(0.5, gt=0, le=50)
    #: integral gain (yaw gyro bias) on the heading error, 1/s^2
    heading_ki_per_s2: float = num(0.05, ge=0, le=10)
    #: tilt correction weight falls linearly to 0 as | |f| - |a - g| | reaches this fraction of g
    accel_norm_tolerance: float = num(0.25, gt=0, le=2)
    #: compensate the tilt reference with omega x v plus the GPS-derived remainder
    accel_compensation: bool = True
    #: low-pass time constant on the GPS-derived remainder (GPS acceleration minus the
    #: centripetal term over the same interval), s
    accel_compensation_tau_s: float = num(0.3, ge=0, le=10)
    #: the bias integrators pause while the attitude error exceeds this, rad
    gyro_bias_freeze_error_rad: float = num(0.05, gt=0, le=3.2)
    #: clamp on each gyro bias component, rad/s
    gyro_bias_max_rad_s: float = num(0.2, gt=0, le=2)
    #: a magnetometer sample older than this is not used, s
    mag_timeout_s: float = num(0.5, gt=0, le=10)
    #: position/velocity are reported valid this long after the last fused GPS fix, s
    gps_timeout_s: float = num(1.0, gt=0, le=30)
    #: state history kept for delayed GPS fusion (at least the GPS delay plus margin), s
    history_s: float = num(0.3, gt=0, le=3)
    #: accelerometer white noise driving the velocity (includes tilt errors), (m/s^2)/sqrt(Hz)
    accel_noise_m_s2_sqrt_hz: float = num(0.25, gt=0, le=100)
    #: random walk of the NED accelerometer bias state, (m/s^2)/sqrt(s)
    accel_bias_random_walk: float = num(0.01, ge=0, le=10)
    #: floor on the GPS horizontal position std (the fix's eph is used when larger), m
    gps_pos_noise_min_m: float = num(0.5, gt=0, le=1000)
    #: floor on the GPS vertical position std (epv used when larger; only without baro), m
    gps_alt_noise_min_m: float = num(1.0, gt=0, le=1000)
    #: GPS velocity std, m/s
    gps_vel_noise_m_s: float = num(0.15, gt=0, le=100)
    #: baro altitude std, m
    baro_noise_m: float = num(0.3, gt=0, le=100)
    #: initial standard deviations of the position, velocity and accel-bias states
    initial_pos_std_m: float = num(100.0, gt=0)
    initial_vel_std_m_s: float = num(10.0, gt=0)
    initial_accel_bias_std_m_s2: float = num(0.2, ge=0)
    #: an IMU gap longer than this is integrated as this long (and counted), s
    max_imu_dt_s: float = num(0.05, gt=0, le=1)


# --------------------------------------------------------------------------- flat layouts
#: the parameter vector ``p`` (packed by :func:`_param_vector`)
PARAMS = PackedLayout("estimator parameters p", [
    ("kp", 1, "attitude filter k_P"),
    ("ki", 1, "attitude filter k_I"),
    ("kp_init", 1, "k_P during the initial phase"),
    ("init_s", 1, "initial phase length, s"),
    ("kp_mag", 1, "heading k_P"),
    ("ki_mag", 1, "heading k_I"),
    ("norm_tol", 1, "accelerometer norm tolerance"),
    ("bias_max", 1, "gyro bias limit, rad/s"),
    ("comp_on", 1, "centripetal compensation on / off"),
    ("comp_tau", 1, "compensation low-pass, s"),
    ("mag_timeout", 1, "magnetometer timeout, s"),
    ("gps_timeout", 1, "GPS timeout, s"),
    ("q_acc", 1, "accelerometer noise, m/s^2/sqrt(Hz)"),
    ("q_bias", 1, "accelerometer bias random walk"),
    ("gps_pos", 1, "GPS position noise floor, m"),
    ("gps_vel", 1, "GPS velocity noise, m/s"),
    ("gps_alt", 1, "GPS altitude noise floor, m"),
    ("baro", 1, "baro noise, m"),
    ("max_dt", 1, "longest IMU gap integrated, s"),
    ("dt_nom", 1, "nominal IMU period, s"),
    ("decl", 1, "magnetic declination, rad"),
    ("home_alt", 1, "home altitude, m MSL"),
    ("g", 1, "gravity, m/s^2"),
    ("std_pos", 1, "initial position sd, m"),
    ("std_vel", 1, "initial velocity sd, m/s"),
    ("std_bias", 1, "initial accelerometer bias sd, m/s^2"),
    ("rho0", 1, "air density at home, kg/m^3"),
    ("bias_freeze", 1, "gyro bias freeze error, rad"),
    ("home_ecef", 3, "home in ECEF, m"),
    ("r_ned_ecef", 9, "rotation ECEF -> NED at home, row-major"),
])
P_KP: Final = PARAMS.offset("kp")
P_KI: Final = PARAMS.offset("ki")
P_KP_INIT: Final = PARAMS.offset("kp_init")
P_INIT_S: Final = PARAMS.offset("init_s")
P_KP_MAG: Final = PARAMS.offset("kp_mag")
P_KI_MAG: Final = PARAMS.offset("ki_mag")
P_NORM_TOL: Final = PARAMS.offset("norm_tol")
P_BIAS_MAX: Final = PARAMS.offset("bias_max")
P_COMP_ON: Final = PARAMS.offset("comp_on")
P_COMP_TAU: Final = PARAMS.offset("comp_tau")
P_MAG_TIMEOUT: Final = PARAMS.offset("mag_timeout")
P_GPS_TIMEOUT: Final = PARAMS.offset("gps_timeout")
P_Q_ACC: Final = PARAMS.offset("q_acc")
P_Q_BIAS: Final = PARAMS.offset("q_bias")
P_GPS_POS: Final = PARAMS.offset("gps_pos")
P_GPS_VEL: Final = PARAMS.offset("gps_vel")
P_GPS_ALT: Final = PARAMS.offset("gps_alt")
P_BARO: Final = PARAMS.offset("baro")
P_MAX_DT: Final = PARAMS.offset("max_dt")
P_DT_NOM: Final = PARAMS.offset("dt_nom")
P_DECL: Final = PARAMS.offset("decl")
P_HOME_ALT: Final = PARAMS.offset("home_alt")
P_G: Final = PARAMS.offset("g")
P_STD_POS: Final = PARAMS.offset("std_pos")
P_STD_VEL: Final = PARAMS.offset("std_vel")
P_STD_BIAS: Final = PARAMS.offset("std_bias")
P_RHO0: Final = PARAMS.offset("rho0")
P_BIAS_FREEZE: Final = PARAMS.offset("bias_freeze")
P_HOME_ECEF: Final = PARAMS.offset("home_ecef")
P_R_NED_ECEF: Final = PARAMS.offset("r_ned_ecef")
N_P: Final = PARAMS.size

#: the state vector ``s`` (attitude, bookkeeping)
STATE = PackedLayout("estimator state s", [
    ("q", 4, "attitude quaternion (w, x, y, z), FRD -> NED"),
    ("bias", 3, "gyro bias, FRD rad/s"),
    ("mag", 3, "latest magnetometer sample, body FRD, gauss"),
    ("t_mag", 1, "its time, us"),
    ("t_imu", 1, "last IMU time, us"),
    ("aligned", 1, "tilt aligned"),
    ("heading_aligned", 1, "heading aligned"),
    ("t_align", 1, "time of alignment, us"),
    ("acomp", 3, "GPS-derived remainder (acceleration minus omega x v), NED m/s^2"),
    ("gps_vel_prev", 3, "previous GPS velocity, NED m/s"),
    ("t_gps_prev", 1, "previous fix time, us"),
    ("t_gps_fused", 1, "last fused fix time, us"),
    ("baro_ref", 1, "baro reference, m"),
    ("baro_ref_set", 1, "baro reference set"),
    ("airspeed", 1, "airspeed, m/s"),
    ("head", 1, "ring head index"),
    ("count", 1, "ring entries"),
    ("omega", 3, "bias-corrected rates, FRD rad/s"),
    ("acc_ned", 3, "acceleration, NED m/s^2"),
    ("kf_on", 1, "Kalman filter started"),
    ("rho", 1, "air density, kg/m^3"),
    ("acc_weight", 1, "accelerometer weight"),
    ("have_gps_prev", 1, "a previous fix exists"),
    ("t_gps_rx", 1, "time the last fused fix arrived (for the timeout), us"),
    ("yaw_rate", 1, "rotation rate about NED down, rad/s"),
    ("init_pos", 3, "the filter's initial position, NED m from home"),
    ("init_vel", 3, "its initial velocity, NED m/s"),
    ("cent_int", 3, "running integral of omega_ned x v_ned, NED m/s"),
    ("cent_int_prev", 3, "that integral at the previous fix's validity time, m/s"),
])
S_Q: Final = STATE.offset("q")
S_BIAS: Final = STATE.offset("bias")
S_MAG: Final = STATE.offset("mag")
S_T_MAG: Final = STATE.offset("t_mag")
S_T_IMU: Final = STATE.offset("t_imu")
S_ALIGNED: Final = STATE.offset("aligned")
S_HEADING_ALIGNED: Final = STATE.offset("heading_aligned")
S_T_ALIGN: Final = STATE.offset("t_align")
S_ACOMP: Final = STATE.offset("acomp")
S_GPS_VEL_PREV: Final = STATE.offset("gps_vel_prev")
S_T_GPS_PREV: Final = STATE.offset("t_gps_prev")
S_T_GPS_FUSED: Final = STATE.offset("t_gps_fused")
S_BARO_REF: Final = STATE.offset("baro_ref")
S_BARO_REF_SET: Final = STATE.offset("baro_ref_set")
S_AIRSPEED: Final = STATE.offset("airspeed")
S_HEAD: Final = STATE.offset("head")
S_COUNT: Final = STATE.offset("count")
S_OMEGA: Final = STATE.offset("omega")
S_ACC_NED: Final = STATE.offset("acc_ned")
S_KF_ON: Final = STATE.offset("kf_on")
S_RHO: Final = STATE.offset("rho")
S_ACC_WEIGHT: Final = STATE.offset("acc_weight")
S_HAVE_GPS_PREV: Final = STATE.offset("have_gps_prev")
S_T_GPS_RX: Final = STATE.offset("t_gps_rx")
S_YAW_RATE: Final = STATE.offset("yaw_rate")
S_INIT_POS: Final = STATE.offset("init_pos")
S_INIT_VEL: Final = STATE.offset("init_vel")
S_CENT_INT: Final = STATE.offset("cent_int")
S_CENT_INT_PREV: Final = STATE.offset("cent_int_prev")
N_S: Final = STATE.size

#: the output vector ``o`` (views of it are the StateEstimate arrays)
OUTPUTS = PackedLayout("estimator outputs o", [
    ("q", 4, "attitude quaternion (w, x, y, z)"),
    ("euler", 3, "roll, pitch, yaw, rad"),
    ("omega", 3, "rates, FRD rad/s"),
    ("pos", 3, "position, NED m from home"),
    ("vel", 3, "velocity, NED m/s"),
    ("acc", 3, "acceleration, NED m/s^2"),
    ("airspeed", 1, "airspeed, m/s"),
    ("alt", 1, "altitude, m"),
    ("att_ok", 1, "attitude valid"),
    ("head_ok", 1, "heading valid"),
    ("pos_ok", 1, "position valid"),
])
O_Q: Final = OUTPUTS.offset("q")
O_EULER: Final = OUTPUTS.offset("euler")
O_OMEGA: Final = OUTPUTS.offset("omega")
O_POS: Final = OUTPUTS.offset("pos")
O_VEL: Final = OUTPUTS.offset("vel")
O_ACC: Final = OUTPUTS.offset("acc")
O_AIRSPEED: Final = OUTPUTS.offset("airspeed")
O_ALT: Final = OUTPUTS.offset("alt")
O_ATT_OK: Final = OUTPUTS.offset("att_ok")
O_HEAD_OK: Final = OUTPUTS.offset("head_ok")
O_POS_OK: Final = OUTPUTS.offset("pos_ok")
N_O: Final = OUTPUTS.size

#: the kernels' scratch buffer
WORK = PackedLayout("estimator work buffer", [
    ("spare", 20, "unused"),
    ("r", 9, "rotation matrix FRD -> NED, row-major"),
    ("a_ned", 3, "acceleration, NED m/s^2"),
    ("ned", 3, "a GPS fix, NED m from home"),
    ("spare_end", 5, "unused"),
])
W_R: Final = WORK.offset("r")
W_A_NED: Final = WORK.offset("a_ned")
W_NED: Final = WORK.offset("ned")
N_WORK: Final = WORK.size

#: Index of each counter in :attr:`Estimator.counters`.
COUNTER_NAMES = (
    "imu_nonfinite", "mag_nonfinite", "baro_nonfinite", "airspeed_nonfinite", "gps_nonfinite",
    "gps_no_fix", "gps_too_old", "imu_time_not_advancing", "imu_gap",
)
(C_IMU_NAN, C_MAG_NAN, C_BARO_NAN, C_AS_NAN, C_GPS_NAN, C_GPS_NOFIX, C_GPS_OLD, C_IMU_DT,
 C_IMU_GAP) = range(9)
_NONFINITE_COUNTERS = (C_IMU_NAN, C_MAG_NAN, C_BARO_NAN, C_AS_NAN, C_GPS_NAN)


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
def _step(s: F64, p: F64, ring_t: F64, ring_x: F64, ring_p: F64, ring_u: F64, counts: I64,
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
def _ideal(q: F64, f_frd: F64, omega_frd: F64, pos_ned: F64, vel_ned: F64, g: float,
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


# --------------------------------------------------------------------------- shells
@dataclass(slots=True)
class StateEstimate:
    """What the autopilot knows of the vehicle at ``time_us``.

    Arrays are float64: ``q_wxyz`` (4,) body FRD -> NED; ``euler_rad`` (3,) ZYX [phi, theta, psi];
    ``omega_frd_rad_s`` (3,) bias-corrected body rate; ``pos_ned_m`` (3,) relative to home;
    ``vel_ned_m_s`` (3,); ``accel_ned_m_s2`` (3,) kinematic acceleration (gravity removed).
    ``airspeed_m_s`` true airspeed from the pitot; ``alt_msl_m`` = home altitude - pos_ned_m[2].
    Flags: ``attitude_aligned`` (roll/pitch initialized), ``heading_aligned`` (yaw from the
    magnetometer), ``position_valid`` (a GPS fix was fused within the timeout).
    """

    time_us: int
    q_wxyz: F64
    euler_rad: F64
    omega_frd_rad_s: F64
    pos_ned_m: F64
    vel_ned_m_s: F64
    accel_ned_m_s2: F64
    airspeed_m_s: float = 0.0
    alt_msl_m: float = 0.0
    attitude_aligned: bool = False
    heading_aligned: bool = False
    position_valid: bool = False

    def copy(self) -> StateEstimate:
        """A deep copy (the estimators overwrite their returned object every tick)."""
        return StateEstimate(
            self.time_us, self.q_wxyz.copy(), self.euler_rad.copy(), self.omega_frd_rad_s.copy(),
            self.pos_ned_m.copy(), self.vel_ned_m_s.copy(), self.accel_ned_m_s2.copy(),
            self.airspeed_m_s, self.alt_msl_m, self.attitude_aligned, self.heading_aligned,
            self.position_valid,
        )


def _estimate_view(o: F64) -> StateEstimate:
    return StateEstimate(
        0, o[O_Q:O_Q + 4], o[O_EULER:O_EULER + 3], o[O_OMEGA:O_OMEGA + 3], o[O_POS:O_POS + 3],
        o[O_VEL:O_VEL + 3], o[O_ACC:O_ACC + 3],
    )


def _param_vector(sim: SimParams, prm: EstimatorParams, imu_rate_hz: float) -> F64:
    p = np.zeros(N_P)
    p[P_KP] = prm.attitude_kp_rad_s
    p[P_KI] = prm.attitude_ki_per_s2
    p[P_KP_INIT] = prm.attitude_kp_init_rad_s
    p[P_INIT_S] = prm.attitude_init_duration_s
    p[P_KP_MAG] = prm.heading_kp_rad_s
    p[P_KI_MAG] = prm.heading_ki_per_s2
    p[P_NORM_TOL] = prm.accel_norm_tolerance
    p[P_BIAS_MAX] = prm.gyro_bias_max_rad_s
    p[P_COMP_ON] = 1.0 if prm.accel_compensation else 0.0
    p[P_COMP_TAU] = prm.accel_compensation_tau_s
    p[P_MAG_TIMEOUT] = prm.mag_timeout_s
    p[P_GPS_TIMEOUT] = prm.gps_timeout_s
    p[P_Q_ACC] = prm.accel_noise_m_s2_sqrt_hz
    p[P_Q_BIAS] = prm.accel_bias_random_walk
    p[P_GPS_POS] = prm.gps_pos_noise_min_m
    p[P_GPS_VEL] = prm.gps_vel_noise_m_s
    p[P_GPS_ALT] = prm.gps_alt_noise_min_m
    p[P_BARO] = prm.baro_noise_m
    p[P_MAX_DT] = prm.max_imu_dt_s
    p[P_DT_NOM] = 1.0 / imu_rate_hz
    p[P_DECL] = math.radians(sim.magnetic_field.declination_deg)
    p[P_HOME_ALT] = sim.home.alt_msl_m
    p[P_G] = G0_M_S2
    p[P_STD_POS] = prm.initial_pos_std_m
    p[P_STD_VEL] = prm.initial_vel_std_m_s
    p[P_STD_BIAS] = prm.initial_accel_bias_std_m_s2
    _, _, rho0 = isa(sim.home.alt_msl_m, sim.isa_temperature_offset_k)
    p[P_RHO0] = rho0
    p[P_BIAS_FREEZE] = prm.gyro_bias_freeze_error_rad
    lat = math.radians(sim.home.lat_deg)
    lon = math.radians(sim.home.lon_deg)
    h = sim.home.alt_msl_m
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    p[P_HOME_ECEF:P_HOME_ECEF + 3] = geodetic_to_ecef(sim.home.lat_deg, sim.home.lon_deg, h)
    p[P_R_NED_ECEF:P_R_NED_ECEF + 9] = [-sl * co, -sl * so, cl, -so, co, 0.0,
                                        -cl * co, -cl * so, -sl]
    return p


class Estimator:
    """Sensor-only estimator (see the module docstring for the filters and choices).

    ``update(frame)`` is called once per physics tick; sensors absent from the frame are None.
    Rejected samples are counted in :attr:`counters` (names in :data:`COUNTER_NAMES`).
    """

    def __init__(self, sim: SimParams, params: EstimatorParams | None = None):
        self.sim = sim
        self.params = params if params is not None else EstimatorParams()
        imu_rate = float(max(sim.sensors.accelerometer.rate_hz, sim.sensors.gyroscope.rate_hz))
        self._p = _param_vector(sim, self.params, imu_rate)
        history_s = max(self.params.history_s, sim.sensors.gps.delay_s + 0.1)
        n_ring = int(math.ceil(history_s * imu_rate)) + 2
        self._s = np.zeros(N_S)
        self._ring_t = np.zeros(n_ring)
        self._ring_x = np.zeros((n_ring, 3, 3))
        self._ring_p = np.zeros((n_ring, 3, 3, 3))
        # a_ned (3), dt, baro flag, baro down position, centripetal integral (3)
        self._ring_u = np.zeros((n_ring, 9))
        self._work = np.zeros(N_WORK)
        self._o = np.zeros(N_O)
        self._baro = np.zeros(4)
        self._air = np.zeros(2)
        self._gps = np.zeros(7)
        self._zero3 = np.zeros(3)
        self.counters = np.zeros(len(COUNTER_NAMES), dtype=np.int64)
        self._est = _estimate_view(self._o)
        self.reset()

    def reset(self, q_wxyz: F64 | None = None, gyro_bias_frd_rad_s: F64 | None = None,
              pos_ned_m: F64 | None = None, vel_ned_m_s: F64 | None = None) -> None:
        """Forget everything. With ``q_wxyz`` (4,) the attitude starts there: no alignment from
        the first samples and no raised-gain phase (the heading is taken as aligned);
        ``gyro_bias_frd_rad_s`` (3,) seeds the bias estimate. Raises ValueError on a
        non-finite or wrongly shaped argument."""
        s = self._s
        s[:] = 0.0
        s[S_Q] = 1.0
        s[S_T_MAG] = -1.0
        s[S_T_GPS_RX] = -1.0
        s[S_RHO] = self._p[P_RHO0]
        if q_wxyz is not None:
            q = np.asarray(q_wxyz, dtype=np.float64)
            if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
                raise ValueError(f"q_wxyz must be a finite nonzero (4,) quaternion, got {q!r}")
            s[S_Q:S_Q + 4] = q / np.linalg.norm(q)
            s[S_ALIGNED] = 1.0
            s[S_HEADING_ALIGNED] = 1.0
            s[S_T_ALIGN] = -1e18  # a given attitude: no raised-gain phase
        if gyro_bias_frd_rad_s is not None:
            b = np.asarray(gyro_bias_frd_rad_s, dtype=np.float64)
            if b.shape != (3,) or not np.all(np.isfinite(b)):
                raise ValueError(f"gyro_bias_frd_rad_s must be a finite (3,) array, got {b!r}")
            s[S_BIAS:S_BIAS + 3] = b
        # An in-air start (the simulation's, never a real boot): the position and velocity the
        # filter starts from; the baro height reference is then taken there, not at home.
        for slot, name, v in ((S_INIT_POS, "pos_ned_m", pos_ned_m),
                              (S_INIT_VEL, "vel_ned_m_s", vel_ned_m_s)):
            if v is not None:
                a = np.asarray(v, dtype=np.float64)
                if a.shape != (3,) or not np.all(np.isfinite(a)):
                    raise ValueError(f"{name} must be a finite (3,) array, got {a!r}")
                s[slot:slot + 3] = a
        self._ring_t[:] = 0.0
        self._ring_x[:] = 0.0
        self._ring_p[:] = 0.0
        self._ring_u[:] = 0.0
        self._o[:] = 0.0
        self._o[O_Q] = 1.0
        self.counters[:] = 0
        self._est.time_us = 0

    @property
    def rejected_samples(self) -> int:
        """Samples rejected for a NaN/inf field, all sensors."""
        return int(sum(self.counters[i] for i in _NONFINITE_COUNTERS))

    def counter(self, name: str) -> int:
        """One counter by its name in :data:`COUNTER_NAMES`."""
        return int(self.counters[COUNTER_NAMES.index(name)])

    @property
    def gyro_bias_frd_rad_s(self) -> F64:
        """Current gyro bias estimate (3,), rad/s (a copy)."""
        return self._s[S_BIAS:S_BIAS + 3].copy()

    @property
    def accel_bias_ned_m_s2(self) -> F64:
        """Accelerometer bias estimate of the Kalman filter, NED (3,), m/s^2 (a copy)."""
        return self._ring_x[int(self._s[S_HEAD]), :, 2].copy()

    @property
    def accel_correction_weight(self) -> float:
        """Weight (0..1) of the last accelerometer tilt correction (0: fully distrusted)."""
        return float(self._s[S_ACC_WEIGHT])

    def update(self, frame: SensorFrame) -> StateEstimate:
        """Fuse one physics tick's samples; return the (reused, overwritten) estimate."""
        imu, mag, baro, air, gps = frame.imu, frame.mag, frame.baro, frame.airspeed, frame.gps
        z3 = self._zero3
        b = self._baro
        if baro is not None:
            b[0] = 1.0
            b[1] = baro.pressure_hpa
            b[2] = baro.temperature_c
            b[3] = baro.pressure_alt_m
        else:
            b[0] = 0.0
        a = self._air
        if air is not None:
            a[0] = 1.0
            a[1] = air.diff_pressure_hpa
        else:
            a[0] = 0.0
        g = self._gps
        if gps is not None:
            g[0] = gps.time_us
            g[1] = gps.lat_deg
            g[2] = gps.lon_deg
            g[3] = gps.alt_msl_m
            g[4] = gps.eph_m
            g[5] = gps.epv_m
            g[6] = gps.fix_type
        _step(
            self._s, self._p, self._ring_t, self._ring_x, self._ring_p, self._ring_u, self.counters,
            self._work, self._o, float(frame.time_us),
            imu is not None, z3 if imu is None else imu.accel_frd_m_s2,
            z3 if imu is None else imu.gyro_frd_rad_s,
            mag is not None, z3 if mag is None else mag.mag_frd_gauss,
            b, a, gps is not None, g, z3 if gps is None else gps.vel_ned_m_s,
        )
        est = self._est
        o = self._o
        est.time_us = frame.time_us
        est.airspeed_m_s = float(o[O_AIRSPEED])
        est.alt_msl_m = float(o[O_ALT])
        est.attitude_aligned = bool(o[O_ATT_OK])
        est.heading_aligned = bool(o[O_HEAD_OK])
        est.position_valid = bool(o[O_POS_OK])
        return est


class IdealEstimator:
    """The paper's numerical-simulation 'estimator': the ground truth, unchanged.

    ``update_truth`` returns the same (overwritten) :class:`StateEstimate` every call; its
    arrays equal the truth's exactly (Euler angles and NED acceleration derived from it).
    """

    def __init__(self, sim: SimParams | None = None):
        self.sim = sim
        self._o = np.zeros(N_O)
        self._est = _estimate_view(self._o)

    def reset(self) -> None:
        self._o[:] = 0.0
        self._o[O_Q] = 1.0

    def update_truth(self, truth: GroundTruth) -> StateEstimate:
        """Copy ``truth`` into the estimate. Raises ValueError if the truth is not finite."""
        if not _ideal(truth.q_wxyz, truth.accel_frd_m_s2, truth.omega_frd_rad_s,
                      truth.pos_ned_m, truth.vel_ned_m_s, G0_M_S2, self._o):
            raise ValueError(f"ground truth at {truth.time_us} us is not finite")
        est = self._est
        est.time_us = truth.time_us
        est.airspeed_m_s = truth.airspeed_m_s
        est.alt_msl_m = truth.alt_msl_m
        est.attitude_aligned = True
        est.heading_aligned = True
        est.position_valid = True
        return est


__doc__ = "\n\n".join([__doc__ or "", *(lay.table() for lay in (PARAMS, STATE, OUTPUTS,
                                                                WORK))]) + "\n"
