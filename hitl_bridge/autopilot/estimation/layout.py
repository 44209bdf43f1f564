"""The estimator's parameters and packed arrays: :class:`EstimatorParams`, the layouts of its
parameter vector, state, outputs and work buffer (:data:`PARAMS`, :data:`STATE`, :data:`OUTPUTS`,
:data:`WORK`) and its counters; the kernels (:mod:`.kernels`) index them by these names."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.core.config import num
from hitl_bridge.core.packed import PackedLayout

F64 = NDArray[np.float64]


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
NONFINITE_COUNTERS = (C_IMU_NAN, C_MAG_NAN, C_BARO_NAN, C_AS_NAN, C_GPS_NAN)
