"""The sensor suite: ground truth in, noisy PX4-unit samples out (PROTOCOL.md, HIL_SENSOR/HIL_GPS).

Every sensor has white noise, a bias random walk (discrete: ``bias += sigma_rw sqrt(dt) N(0,1)``
after each sample, dt the sensor's own period) and saturation where the part has one. PX4 marks
a sensor stale when its value repeats, so noise is never optional in practice.

* accelerometer: specific force FRD m/s^2 (``truth.accel_frd_m_s2``), initial bias
  N(0, initial_bias_std), clipped at +-saturation (16 g in the default config);
* gyroscope: rad/s FRD, likewise (+-2000 deg/s);
* magnetometer: gauss FRD, the configured Earth field (declination, inclination, strength ->
  NED vector [F cos I cos D, F cos I sin D, F sin I]) rotated into the body by ``truth.q_wxyz``;
* barometer: absolute pressure hPa of ISA(+dT) at ``truth.alt_msl_m``, temperature deg C,
  ``pressure_alt_m`` the ISA altitude of the *measured* pressure;
* airspeed: differential pressure hPa = 0.5 rho max(u_x, 0)^2 with u_x the x component of
  ``truth.air_vel_frd_m_s`` (choice: a pitot tube along body x; reverse flow reads 0, then
  noise and bias are added, as a real differential sensor near zero does);
* GPS: lat/lon/alt from ``truth.pos_ned_m`` through :mod:`hitl_bridge.core.geodesy` (WGS-84; the
  noise is added in NED metres *before* the conversion, which converts metres to degrees
  exactly), NED velocity + noise; eph/epv/fix/satellites from the config. White noise only (no
  Gauss-Markov wander yet). The fix is delayed by ``delay_s``: at an output tick T the fix of
  tick T - delay is sent, and its ``time_us`` is that validity time.

Scheduling: sensor ``s`` samples when ``tick % (physics_rate_hz // s.rate_hz) == 0``; the others
are None in the frame. The accelerometer and gyroscope share one :class:`ImuSample`, so their
rates must be equal. Noise is drawn from the injected generator in blocks of 1024 samples per
sensor: the same seed and the same calls give the same frames bit for bit.

Speed: one compiled call per tick (:func:`sample_kernel`) samples the IMU, magnetometer,
barometer and airspeed sensor (those due) and walks their biases; the GPS and its delay line
stay in Python (10 Hz). It replaced one call per sensor and the barometer's and airspeed
sensor's Python arithmetic with the same operations in the same order: the same samples bit
for bit (``scripts/run_hashes.py``: 7 of 7 runs equal), ``sensors_sample_us_per_tick`` 5.5 ->
4.5 us on the development machine (machine reference 4.5 us).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.core.atmosphere import isa, pressure_altitude_m
from hitl_bridge.core.geodesy import ned_to_geodetic
from hitl_bridge.core.measurements import (
    AirspeedSample,
    BaroSample,
    GpsSample,
    GroundTruth,
    ImuSample,
    MagSample,
    SensorFrame,
)
from hitl_bridge.core.params import SimParams
from hitl_bridge.model.layout import (
    N_SNAP,
    O_AIR_VEL,
    O_SPECIFIC,
    O_VEL_NED,
    SNAP_ALT,
    SNAP_OUT,
    X_OMEGA,
    X_POS,
    X_Q,
)

F64 = NDArray[np.float64]
log = logging.getLogger(__name__)

BLOCK = 1024
KELVIN_C = 273.15


#: :func:`sample_kernel`'s state vector ``st``: the IMU's parameters (as :func:`imu_kernel`
#: reads them), the magnetometer's 3 (as :func:`mag_kernel`), the barometer's white-noise
#: std (hPa, noise factor applied), bias random walk sqrt(dt) and temperature std, the
#: airspeed sensor's white-noise std and bias random walk, the ISA temperature offset (K), the
#: NED field (gauss); then the walking biases: IMU (6), magnetometer (3), barometer and
#: airspeed sensor (hPa)
P_IMU, P_MAG, P_BARO_STD, P_BARO_RW, P_TEMP_STD, P_AIR_STD, P_AIR_RW, P_ISA_DT, P_FIELD = (
    0, 6, 9, 10, 11, 12, 13, 14, 15)
S_IMU_BIAS, S_MAG_BIAS, S_BARO_BIAS, S_AIR_BIAS = 18, 24, 27, 28
N_ST = 29
#: :func:`sample_kernel`'s ``ints``: the next noise row of each sensor's block (``R_*``; GPS's
#: is drawn in Python), then each sensor's rate divisor (``D_*``: it samples at the ticks it
#: divides)
R_IMU, R_MAG, R_BARO, R_AIR, R_GPS = range(5)
D_IMU, D_MAG, D_BARO, D_AIR = 5, 6, 7, 8
N_INTS = 9
#: the columns of each sensor's block in :func:`sample_kernel`'s ``noise`` (BLOCK, 23)
C_IMU, C_MAG, C_BARO, C_AIR, N_COLS = 0, 12, 18, 21, 23
#: :func:`sample_kernel`'s output: accel, gyro, mag, then pressure hPa, temperature degC,
#: pressure altitude m, differential pressure hPa, the status (``O_STATUS``): 0, a ``BAD_*``
#: code, or -(r + 1): sensor r's block is used up (nothing was sampled), and the ``DUE_*``
#: bits of the sensors that sampled (``O_DUE``)
O_ACC, O_GYRO, O_MAG, O_P_HPA, O_TEMP_C, O_PALT_M, O_DP_HPA, O_STATUS, O_DUE = (
    0, 3, 6, 9, 10, 11, 12, 13, 14)
N_SAMPLE = 15
DUE_IMU, DUE_MAG, DUE_BARO, DUE_AIR = 1, 2, 4, 8
#: the truth a due sensor could not use
BAD_IMU, BAD_QUATERNION, BAD_ALTITUDE, BAD_AIR_VELOCITY = 1, 2, 3, 4


@njit(cache=True)
def imu_kernel(accel_frd_m_s2: F64, omega_frd_rad_s: F64, st: F64, noise: F64, k: int,
               out: F64) -> bool:
    """The IMU's sample into ``out[O_ACC:O_ACC + 6]``: accel m/s^2, then gyro rad/s, each
    truth + bias + std z, clipped at the saturation; walks the biases ``st[S_IMU_BIAS:+6]``
    (bias += rw sqrt(dt) z). ``noise[k, C_IMU:C_IMU + 12]``: 6 white, 6 random-walk draws;
    the parameters are ``st[P_IMU:P_IMU + 6]`` = [accel std, accel rw sqrt(dt), accel sat,
    gyro std, gyro rw sqrt(dt), gyro sat]. False for non-finite truth."""
    p, b, c = P_IMU, S_IMU_BIAS, C_IMU
    for i in range(3):
        a = accel_frd_m_s2[i] + st[b + i] + st[p] * noise[k, c + i]
        out[O_ACC + i] = min(max(a, -st[p + 2]), st[p + 2])
        g = omega_frd_rad_s[i] + st[b + 3 + i] + st[p + 3] * noise[k, c + 3 + i]
        out[O_GYRO + i] = min(max(g, -st[p + 5]), st[p + 5])
        st[b + i] += st[p + 1] * noise[k, c + 6 + i]
        st[b + 3 + i] += st[p + 4] * noise[k, c + 9 + i]
    return (math.isfinite(accel_frd_m_s2[0] + accel_frd_m_s2[1] + accel_frd_m_s2[2])
            and math.isfinite(omega_frd_rad_s[0] + omega_frd_rad_s[1] + omega_frd_rad_s[2]))


@njit(cache=True)
def mag_kernel(q_wxyz: F64, st: F64, noise: F64, k: int, out: F64) -> bool:
    """The magnetometer's sample into ``out[O_MAG:O_MAG + 3]``, gauss FRD: R(q)^T field +
    bias + std z, clipped; walks the biases ``st[S_MAG_BIAS:+3]``. ``q_wxyz`` (4,) body FRD ->
    NED, normalised here; the field is ``st[P_FIELD:+3]`` (NED), the parameters
    ``st[P_MAG:+3]`` = [std, rw sqrt(dt), saturation], the draws ``noise[k, C_MAG:+6]``.
    False (nothing written) for a zero or non-finite quaternion."""
    w, x, y, z = q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]
    n2 = w * w + x * x + y * y + z * z
    if not (n2 > 1e-12 and math.isfinite(n2)):
        return False
    s = 2.0 / n2
    # R_ned_frd columns; the body vector is R^T m, i.e. the dot products with each column
    r00, r01, r02 = 1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)
    r10, r11, r12 = s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)
    r20, r21, r22 = s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)
    mn, me, md = st[P_FIELD], st[P_FIELD + 1], st[P_FIELD + 2]
    body = (r00 * mn + r10 * me + r20 * md, r01 * mn + r11 * me + r21 * md,
            r02 * mn + r12 * me + r22 * md)
    p, b, c = P_MAG, S_MAG_BIAS, C_MAG
    for i in range(3):
        m = body[i] + st[b + i] + st[p] * noise[k, c + i]
        out[O_MAG + i] = min(max(m, -st[p + 2]), st[p + 2])
        st[b + i] += st[p + 1] * noise[k, c + 3 + i]
    return True


@njit(cache=True)
def sample_kernel(tick: int, accel: F64, omega: F64, q_wxyz: F64, alt_msl_m: float,
                  air_u_m_s: float, noise: F64, ints: NDArray[np.int64], st: F64) -> F64:
    """The IMU, magnetometer, barometer and airspeed samples due at ``tick``, in one call: a
    fresh (:data:`N_SAMPLE`,) array (``O_*``), its status in ``O_STATUS``.

    The same operations in the same order as the per-sensor code it replaced, so the same
    samples bit for bit: the IMU and magnetometer by :func:`imu_kernel` and
    :func:`mag_kernel`; the barometer p = ISA(alt) hPa + bias + std z0, bias += rw z1,
    temperature = T - 273.15 + std z2, altitude of p; the airspeed sensor
    0.5 rho max(u, 0)^2 hPa + bias + std z0, bias += rw z1. Each due sensor takes the next
    row of its block (``ints[R_*]``) and advances it; the biases in ``st`` walk in place. A
    due sensor whose block is used up stops the call first, with nothing changed: the
    caller draws that block and calls again (the blocks are drawn in the sensors' order). A
    sensor after a bad truth is not sampled. One difference from the per-sensor code: on a
    tick whose truth is refused (a ``BAD_*`` code: :class:`SensorError`, which ends the run),
    the blocks of every sensor due that tick have been drawn, where the per-sensor code drew
    those up to the refused one only."""
    out = np.zeros(N_SAMPLE)
    imu = tick % ints[D_IMU] == 0
    mag = tick % ints[D_MAG] == 0
    baro = tick % ints[D_BARO] == 0
    air = tick % ints[D_AIR] == 0
    out[O_DUE] = DUE_IMU * imu + DUE_MAG * mag + DUE_BARO * baro + DUE_AIR * air
    # a used-up block stops the call before anything changes, in the sensors' order
    used_up = (-1 - R_IMU if imu and ints[R_IMU] == BLOCK else
               -1 - R_MAG if mag and ints[R_MAG] == BLOCK else
               -1 - R_BARO if baro and ints[R_BARO] == BLOCK else
               -1 - R_AIR if air and ints[R_AIR] == BLOCK else 0)
    if used_up:
        out[O_STATUS] = used_up
        return out
    if imu:
        k = ints[R_IMU]
        ints[R_IMU] = k + 1
        if not imu_kernel(accel, omega, st, noise, k, out):
            out[O_STATUS] = BAD_IMU
            return out
    if mag:
        k = ints[R_MAG]
        ints[R_MAG] = k + 1
        if not mag_kernel(q_wxyz, st, noise, k, out):
            out[O_STATUS] = BAD_QUATERNION
            return out
    if baro or air:
        if not math.isfinite(alt_msl_m):
            out[O_STATUS] = BAD_ALTITUDE
            return out
        t_k, p_pa, rho = isa(alt_msl_m, st[P_ISA_DT])
        if baro:
            k = ints[R_BARO]
            ints[R_BARO] = k + 1
            z = noise[k, C_BARO:C_BARO + 3]
            p_hpa = p_pa * 0.01 + st[S_BARO_BIAS] + st[P_BARO_STD] * z[0]
            st[S_BARO_BIAS] += st[P_BARO_RW] * z[1]
            out[O_P_HPA] = p_hpa
            out[O_TEMP_C] = t_k - KELVIN_C + st[P_TEMP_STD] * z[2]
            out[O_PALT_M] = pressure_altitude_m(p_hpa * 100.0)
        if air:
            if not math.isfinite(air_u_m_s):
                out[O_STATUS] = BAD_AIR_VELOCITY
                return out
            k = ints[R_AIR]
            ints[R_AIR] = k + 1
            z = noise[k, C_AIR:C_AIR + 2]
            u_fwd = air_u_m_s if air_u_m_s > 0.0 else 0.0
            out[O_DP_HPA] = (0.5 * rho * u_fwd * u_fwd * 0.01 + st[S_AIR_BIAS]
                             + st[P_AIR_STD] * z[0])
            st[S_AIR_BIAS] += st[P_AIR_RW] * z[1]
    return out


@njit(cache=True)
def sample_snapshot_kernel(tick: int, snap: F64, noise: F64, ints: NDArray[np.int64],
                           st: F64) -> F64:
    """:func:`sample_kernel` of the truth in a plant's truth snapshot (``Plant.truth_snapshot``:
    the state, the outputs, then lat, lon, alt), read where :class:`GroundTruth`'s fields are
    views of it: the same samples, without the GroundTruth (and half the arguments)."""
    b = SNAP_OUT
    return sample_kernel(tick, snap[b + O_SPECIFIC:b + O_SPECIFIC + 3],
                         snap[X_OMEGA:X_OMEGA + 3], snap[X_Q:X_Q + 4], snap[SNAP_ALT],
                         snap[b + O_AIR_VEL], noise, ints, st)


_COLUMNS = {R_IMU: (C_IMU, C_MAG), R_MAG: (C_MAG, C_BARO), R_BARO: (C_BARO, C_AIR),
            R_AIR: (C_AIR, N_COLS)}


class SensorError(ValueError):
    """The ground truth handed to :meth:`SensorSuite.sample` is not usable (non-finite)."""


def _truth_fields(truth: GroundTruth) -> tuple[F64, F64, F64, float, F64]:
    """What the sensors read of ``truth``: accel, omega, q, altitude, air velocity."""
    return (truth.accel_frd_m_s2, truth.omega_frd_rad_s, truth.q_wxyz, truth.alt_msl_m,
            truth.air_vel_frd_m_s)


def _snapshot_fields(snap: F64 | None) -> tuple[F64, F64, F64, float, F64]:
    """:func:`_truth_fields` of a plant's truth snapshot."""
    assert snap is not None
    b = SNAP_OUT
    return (snap[b + O_SPECIFIC:b + O_SPECIFIC + 3], snap[X_OMEGA:X_OMEGA + 3],
            snap[X_Q:X_Q + 4], float(snap[SNAP_ALT]), snap[b + O_AIR_VEL:b + O_AIR_VEL + 3])


class SensorSuite:
    """IMU, magnetometer, barometer, airspeed and GPS over one injected generator.

    Lifecycle: ``reset()`` (draws the initial IMU biases, empties the GPS delay line), then
    ``sample(truth, tick)`` for every consecutive physics tick.

    Raises ValueError at construction for rates that do not divide the physics rate, accel and
    gyro rates that differ, or a GPS delay that is not a whole number of physics ticks.
    """

    def __init__(self, sim: SimParams, rng: np.random.Generator):
        self.sim = sim
        self._rng = rng
        s = sim.sensors
        rate = sim.physics_rate_hz
        self.dt_us = sim.dt_us
        for name in ("accelerometer", "gyroscope", "magnetometer", "barometer", "airspeed",
                     "gps"):
            r = getattr(s, name).rate_hz
            if rate % r != 0:
                raise ValueError(f"sensors.{name}.rate_hz = {r} does not divide "
                                 f"physics_rate_hz = {rate}")
        if s.accelerometer.rate_hz != s.gyroscope.rate_hz:
            raise ValueError("accelerometer and gyroscope rates must be equal (one ImuSample), "
                             f"got {s.accelerometer.rate_hz} and {s.gyroscope.rate_hz}")
        self._ints = np.zeros(N_INTS, dtype=np.int64)  # R_* set by reset()
        self._ints[D_IMU:D_AIR + 1] = [rate // getattr(s, name).rate_hz for name in (
            "accelerometer", "magnetometer", "barometer", "airspeed")]
        self._div_gps = rate // s.gps.rate_hz
        delay = s.gps.delay_s * rate
        self._gps_delay_ticks = round(delay)
        if abs(delay - self._gps_delay_ticks) > 1e-6:
            raise ValueError(f"sensors.gps.delay_s = {s.gps.delay_s} is not a whole number of "
                             f"physics ticks (1/{rate} s)")

        a, g = s.accelerometer, s.gyroscope
        dt_imu = 1.0 / a.rate_hz
        m = s.magnetometer
        mf = sim.magnetic_field
        dec, inc = math.radians(mf.declination_deg), math.radians(mf.inclination_deg)
        #: the parameters and walking biases :func:`sample_kernel` takes (``P_*``, ``S_*``);
        #: the IMU's, the magnetometer's and the field are the views below
        st = self._st = np.zeros(N_ST)
        self.field_ned_gauss = st[P_FIELD:P_FIELD + 3]
        self.field_ned_gauss[:] = mf.strength_gauss * np.array(
            [math.cos(inc) * math.cos(dec), math.cos(inc) * math.sin(dec), math.sin(inc)])
        self._p_imu = st[P_IMU:P_IMU + 6]
        self._p_imu[:] = [a.noise_std, a.bias_random_walk * math.sqrt(dt_imu), a.saturation,
                          g.noise_std, g.bias_random_walk * math.sqrt(dt_imu), g.saturation]
        self._p_mag = st[P_MAG:P_MAG + 3]
        self._p_mag[:] = [m.noise_std_gauss,
                          m.bias_random_walk_gauss * math.sqrt(1.0 / m.rate_hz),
                          m.saturation_gauss]
        st[P_BARO_RW] = s.barometer.bias_random_walk_hpa * math.sqrt(1.0 / s.barometer.rate_hz)
        st[P_TEMP_STD] = s.barometer.temperature_noise_std_c
        st[P_AIR_RW] = s.airspeed.bias_random_walk_hpa * math.sqrt(1.0 / s.airspeed.rate_hz)
        st[P_ISA_DT] = sim.isa_temperature_offset_k
        self._imu_bias = st[S_IMU_BIAS:S_IMU_BIAS + 6]
        self._mag_bias = st[S_MAG_BIAS:S_MAG_BIAS + 3]

        #: white-noise multipliers (a sensor-noise fault, :mod:`hitl_bridge.sim.faults`);
        #: 1.0 multiplies exactly, so the default changes no sample
        self._nf_baro = 1.0
        self._nf_air = 1.0
        self._nf_gps = 1.0
        self._set_scalar_noise()
        self._gps_pending: dict[int, tuple[F64, F64]] = {}
        #: one noise block per sensor, side by side (``C_*``), and the GPS's
        self._noise = np.empty((BLOCK, N_COLS))
        self._gps_noise = np.empty((BLOCK, 6))
        self.reset()

    def _set_scalar_noise(self) -> None:
        s = self.sim.sensors
        self._st[P_BARO_STD] = s.barometer.noise_std_hpa * self._nf_baro
        self._st[P_AIR_STD] = s.airspeed.noise_std_hpa * self._nf_air

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Fresh biases (IMU initial biases drawn now), empty noise blocks and GPS delay line."""
        a, g = self.sim.sensors.accelerometer, self.sim.sensors.gyroscope
        n = self._rng.standard_normal(6)
        self._imu_bias[:3] = a.initial_bias_std * n[:3]
        self._imu_bias[3:] = g.initial_bias_std * n[3:]
        self._mag_bias[:] = 0.0
        self._st[S_BARO_BIAS] = self._st[S_AIR_BIAS] = 0.0
        self._gps_pending.clear()
        self._ints[R_IMU:R_GPS + 1] = BLOCK  # each block drawn at its first use

    def set_noise_factor(self, sensor: str, factor: float) -> None:
        """Scale the white-noise standard deviation of ``sensor`` (accelerometer, gyroscope,
        magnetometer, barometer, airspeed, gps) to ``factor`` times its configured value."""
        s = self.sim.sensors
        if not (math.isfinite(factor) and factor >= 0.0):
            raise ValueError(f"noise factor must be finite and >= 0, got {factor}")
        if sensor == "accelerometer":
            self._p_imu[0] = s.accelerometer.noise_std * factor
        elif sensor == "gyroscope":
            self._p_imu[3] = s.gyroscope.noise_std * factor
        elif sensor == "magnetometer":
            self._p_mag[0] = s.magnetometer.noise_std_gauss * factor
        elif sensor == "barometer":
            self._nf_baro = factor
            self._set_scalar_noise()
        elif sensor == "airspeed":
            self._nf_air = factor
            self._set_scalar_noise()
        elif sensor == "gps":
            self._nf_gps = factor
        else:
            raise ValueError(f"unknown sensor {sensor!r}")

    def _fresh_block(self, r: int) -> None:
        """Sensor ``r``'s (``R_*``) next noise block, drawn now, its first row next."""
        if r == R_GPS:
            self._gps_noise = self._rng.standard_normal((BLOCK, 6))
        else:
            c0, c1 = _COLUMNS[r]
            self._noise[:, c0:c1] = self._rng.standard_normal((BLOCK, c1 - c0))
        self._ints[r] = 0

    @property
    def imu_bias(self) -> F64:
        """Current accelerometer (0:3, m/s^2) and gyroscope (3:6, rad/s) biases, a copy."""
        return self._imu_bias.copy()

    # ------------------------------------------------------------------ sampling
    def sample(self, truth: GroundTruth, tick: int) -> SensorFrame:
        """Sensor samples due at physics tick ``tick`` (time ``tick * dt_us``).

        Call it for every consecutive tick: the GPS delay line records the true fixes the
        delayed output will need. Raises :class:`SensorError` on non-finite truth.
        """
        return self._sample(tick, truth, None)

    def sample_snapshot(self, snap: F64, tick: int) -> SensorFrame:
        """:meth:`sample` of the truth a plant's truth snapshot holds (``snap``:
        ``Plant.truth_snapshot()``, whose views :meth:`Plant.truth` is built of): the same
        samples bit for bit, without building the :class:`GroundTruth`."""
        if snap.shape != (N_SNAP,) or snap.dtype != np.float64:
            raise ValueError(f"a truth snapshot is float64 ({N_SNAP},), got {snap.dtype} "
                             f"{snap.shape}")
        return self._sample(tick, None, snap)

    def _sample(self, tick: int, truth: GroundTruth | None, snap: F64 | None) -> SensorFrame:
        time_us = tick * self.dt_us
        frame = SensorFrame(time_us)
        while True:
            if snap is not None:
                out = sample_snapshot_kernel(tick, snap, self._noise, self._ints, self._st)
            else:
                assert truth is not None
                out = sample_kernel(tick, truth.accel_frd_m_s2, truth.omega_frd_rad_s,
                                    truth.q_wxyz, truth.alt_msl_m, truth.air_vel_frd_m_s[0],
                                    self._noise, self._ints, self._st)
            o = out.tolist()  # the scalars as Python floats, one call
            status = o[O_STATUS]
            if status == 0.0:
                break
            if status > 0.0:
                raise SensorError(self._bad_truth(int(status), tick, *(
                    _truth_fields(truth) if truth is not None else _snapshot_fields(snap))))
            self._fresh_block(-int(status) - 1)  # then sample again
        due = int(o[O_DUE])  # the kernel's schedule: one place decides who samples
        if due & DUE_IMU:
            frame.imu = ImuSample(time_us, out[O_ACC:O_ACC + 3], out[O_GYRO:O_GYRO + 3])
        if due & DUE_MAG:
            frame.mag = MagSample(time_us, out[O_MAG:O_MAG + 3])
        if due & DUE_BARO:
            frame.baro = BaroSample(time_us, o[O_P_HPA], o[O_TEMP_C], o[O_PALT_M])
        if due & DUE_AIR:
            frame.airspeed = AirspeedSample(time_us, o[O_DP_HPA])
        self._gps(frame, tick, truth, snap)
        return frame

    @staticmethod
    def _bad_truth(bad: int, tick: int, accel: F64, omega: F64, q_wxyz: F64, alt_msl_m: float,
                   air_vel: F64) -> str:
        if bad == BAD_IMU:
            return f"non-finite IMU truth at tick {tick}: accel {accel}, omega {omega}"
        if bad == BAD_QUATERNION:
            return f"unusable attitude quaternion at tick {tick}: {q_wxyz}"
        if bad == BAD_ALTITUDE:
            return f"non-finite altitude at tick {tick}: {alt_msl_m}"
        return f"non-finite air velocity at tick {tick}: {air_vel}"

    def _gps(self, frame: SensorFrame, tick: int, truth: GroundTruth | None,
             snap: F64 | None) -> None:
        delay = self._gps_delay_ticks
        if (tick + delay) % self._div_gps == 0:
            # this tick's true fix is the one sent `delay` ticks from now
            if truth is not None:
                pos = np.array(truth.pos_ned_m, dtype=np.float64)
                vel = np.array(truth.vel_ned_m_s, dtype=np.float64)
            else:
                assert snap is not None
                pos = snap[X_POS:X_POS + 3].copy()
                vel = snap[SNAP_OUT + O_VEL_NED:SNAP_OUT + O_VEL_NED + 3].copy()
            if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
                raise SensorError(f"non-finite GPS truth at tick {tick}: {pos}, {vel}")
            self._gps_pending[tick] = (pos, vel)
        if tick % self._div_gps != 0:
            return
        valid_tick = tick - delay
        fix = self._gps_pending.pop(valid_tick, None)
        for old in [t for t in self._gps_pending if t < valid_tick]:
            del self._gps_pending[old]  # ticks were skipped: drop what can never be sent
        if fix is None:
            if valid_tick >= 0:
                log.warning("no GPS fix recorded for tick %d (sample() skipped ticks?)",
                            valid_tick)
            return
        c = self.sim.sensors.gps
        home = self.sim.home
        k = int(self._ints[R_GPS])
        if k == BLOCK:
            self._fresh_block(R_GPS)
            k = 0
        self._ints[R_GPS] = k + 1
        nz = self._gps_noise[k]
        pos, vel = fix
        h_std = c.horizontal_noise_std_m * self._nf_gps
        lat, lon, alt = ned_to_geodetic(
            pos[0] + h_std * nz[0], pos[1] + h_std * nz[1],
            pos[2] + (c.vertical_noise_std_m * self._nf_gps) * nz[2], home.lat_deg,
            home.lon_deg, home.alt_msl_m)
        frame.gps = GpsSample(
            time_us=valid_tick * self.dt_us, lat_deg=lat, lon_deg=lon, alt_msl_m=alt,
            vel_ned_m_s=vel + (c.velocity_noise_std_m_s * self._nf_gps) * nz[3:6],
            eph_m=c.eph_m, epv_m=c.epv_m,
            fix_type=c.fix_type, satellites_visible=c.satellites_visible)
