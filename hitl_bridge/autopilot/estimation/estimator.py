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

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.estimation import layout
from hitl_bridge.autopilot.estimation.kernels import (
    estimator_step,
    ideal_step,
)

# the outputs read every tick by name (a module attribute costs ~8 ns a read, measured); the
# rest of the layout through ``layout.``
from hitl_bridge.autopilot.estimation.layout import (
    COUNTER_NAMES,
    O_AIRSPEED,
    O_ALT,
    O_ATT_OK,
    O_HEAD_OK,
    O_POS_OK,
    OUTPUTS,
    PARAMS,
    STATE,
    WORK,
    EstimatorParams,
)
from hitl_bridge.core.atmosphere import isa
from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.geodesy import geodetic_to_ecef
from hitl_bridge.core.measurements import GroundTruth, SensorFrame
from hitl_bridge.core.params import SimParams

F64 = NDArray[np.float64]


#: the public names; the parameters and layouts live in :mod:`.layout`, the kernels in
#: :mod:`.kernels`
__all__ = ["COUNTER_NAMES", "OUTPUTS", "PARAMS", "STATE", "WORK", "Estimator",
           "EstimatorParams", "IdealEstimator", "StateEstimate"]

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
        0, o[layout.O_Q:layout.O_Q + 4], o[layout.O_EULER:layout.O_EULER + 3],
        o[layout.O_OMEGA:layout.O_OMEGA + 3], o[layout.O_POS:layout.O_POS + 3],
        o[layout.O_VEL:layout.O_VEL + 3], o[layout.O_ACC:layout.O_ACC + 3],
    )


def _param_vector(sim: SimParams, prm: EstimatorParams, imu_rate_hz: float) -> F64:
    p = np.zeros(layout.N_P)
    p[layout.P_KP] = prm.attitude_kp_rad_s
    p[layout.P_KI] = prm.attitude_ki_per_s2
    p[layout.P_KP_INIT] = prm.attitude_kp_init_rad_s
    p[layout.P_INIT_S] = prm.attitude_init_duration_s
    p[layout.P_KP_MAG] = prm.heading_kp_rad_s
    p[layout.P_KI_MAG] = prm.heading_ki_per_s2
    p[layout.P_NORM_TOL] = prm.accel_norm_tolerance
    p[layout.P_BIAS_MAX] = prm.gyro_bias_max_rad_s
    p[layout.P_COMP_ON] = 1.0 if prm.accel_compensation else 0.0
    p[layout.P_COMP_TAU] = prm.accel_compensation_tau_s
    p[layout.P_MAG_TIMEOUT] = prm.mag_timeout_s
    p[layout.P_GPS_TIMEOUT] = prm.gps_timeout_s
    p[layout.P_Q_ACC] = prm.accel_noise_m_s2_sqrt_hz
    p[layout.P_Q_BIAS] = prm.accel_bias_random_walk
    p[layout.P_GPS_POS] = prm.gps_pos_noise_min_m
    p[layout.P_GPS_VEL] = prm.gps_vel_noise_m_s
    p[layout.P_GPS_ALT] = prm.gps_alt_noise_min_m
    p[layout.P_BARO] = prm.baro_noise_m
    p[layout.P_MAX_DT] = prm.max_imu_dt_s
    p[layout.P_DT_NOM] = 1.0 / imu_rate_hz
    p[layout.P_DECL] = math.radians(sim.magnetic_field.declination_deg)
    p[layout.P_HOME_ALT] = sim.home.alt_msl_m
    p[layout.P_G] = G0_M_S2
    p[layout.P_STD_POS] = prm.initial_pos_std_m
    p[layout.P_STD_VEL] = prm.initial_vel_std_m_s
    p[layout.P_STD_BIAS] = prm.initial_accel_bias_std_m_s2
    _, _, rho0 = isa(sim.home.alt_msl_m, sim.isa_temperature_offset_k)
    p[layout.P_RHO0] = rho0
    p[layout.P_BIAS_FREEZE] = prm.gyro_bias_freeze_error_rad
    lat = math.radians(sim.home.lat_deg)
    lon = math.radians(sim.home.lon_deg)
    h = sim.home.alt_msl_m
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    p[layout.P_HOME_ECEF:layout.P_HOME_ECEF + 3] = geodetic_to_ecef(sim.home.lat_deg,
                                                                    sim.home.lon_deg, h)
    p[layout.P_R_NED_ECEF:layout.P_R_NED_ECEF + 9] = [-sl * co, -sl * so, cl, -so, co, 0.0,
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
        self._s = np.zeros(layout.N_S)
        self._ring_t = np.zeros(n_ring)
        self._ring_x = np.zeros((n_ring, 3, 3))
        self._ring_p = np.zeros((n_ring, 3, 3, 3))
        # a_ned (3), dt, baro flag, baro down position, centripetal integral (3)
        self._ring_u = np.zeros((n_ring, 9))
        self._work = np.zeros(layout.N_WORK)
        self._o = np.zeros(layout.N_O)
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
        s[layout.S_Q] = 1.0
        s[layout.S_T_MAG] = -1.0
        s[layout.S_T_GPS_RX] = -1.0
        s[layout.S_RHO] = self._p[layout.P_RHO0]
        if q_wxyz is not None:
            q = np.asarray(q_wxyz, dtype=np.float64)
            if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
                raise ValueError(f"q_wxyz must be a finite nonzero (4,) quaternion, got {q!r}")
            s[layout.S_Q:layout.S_Q + 4] = q / np.linalg.norm(q)
            s[layout.S_ALIGNED] = 1.0
            s[layout.S_HEADING_ALIGNED] = 1.0
            s[layout.S_T_ALIGN] = -1e18  # a given attitude: no raised-gain phase
        if gyro_bias_frd_rad_s is not None:
            b = np.asarray(gyro_bias_frd_rad_s, dtype=np.float64)
            if b.shape != (3,) or not np.all(np.isfinite(b)):
                raise ValueError(f"gyro_bias_frd_rad_s must be a finite (3,) array, got {b!r}")
            s[layout.S_BIAS:layout.S_BIAS + 3] = b
        # An in-air start (the simulation's, never a real boot): the position and velocity the
        # filter starts from; the baro height reference is then taken there, not at home.
        for slot, name, v in ((layout.S_INIT_POS, "pos_ned_m", pos_ned_m),
                              (layout.S_INIT_VEL, "vel_ned_m_s", vel_ned_m_s)):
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
        self._o[layout.O_Q] = 1.0
        self.counters[:] = 0
        self._est.time_us = 0

    @property
    def rejected_samples(self) -> int:
        """Samples rejected for a NaN/inf field, all sensors."""
        return int(sum(self.counters[i] for i in layout.NONFINITE_COUNTERS))

    def counter(self, name: str) -> int:
        """One counter by its name in :data:`COUNTER_NAMES`."""
        return int(self.counters[COUNTER_NAMES.index(name)])

    @property
    def gyro_bias_frd_rad_s(self) -> F64:
        """Current gyro bias estimate (3,), rad/s (a copy)."""
        return self._s[layout.S_BIAS:layout.S_BIAS + 3].copy()

    @property
    def accel_bias_ned_m_s2(self) -> F64:
        """Accelerometer bias estimate of the Kalman filter, NED (3,), m/s^2 (a copy)."""
        return self._ring_x[int(self._s[layout.S_HEAD]), :, 2].copy()

    @property
    def accel_correction_weight(self) -> float:
        """Weight (0..1) of the last accelerometer tilt correction (0: fully distrusted)."""
        return float(self._s[layout.S_ACC_WEIGHT])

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
        estimator_step(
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
        self._o = np.zeros(layout.N_O)
        self._est = _estimate_view(self._o)

    def reset(self) -> None:
        self._o[:] = 0.0
        self._o[layout.O_Q] = 1.0

    def update_truth(self, truth: GroundTruth) -> StateEstimate:
        """Copy ``truth`` into the estimate. Raises ValueError if the truth is not finite."""
        if not ideal_step(truth.q_wxyz, truth.accel_frd_m_s2, truth.omega_frd_rad_s,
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
