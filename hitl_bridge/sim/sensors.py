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

F64 = NDArray[np.float64]
log = logging.getLogger(__name__)

BLOCK = 1024
KELVIN_C = 273.15


@njit(cache=True)
def imu_kernel(accel_frd_m_s2: F64, omega_frd_rad_s: F64, bias: F64, noise: F64, k: int,
               p: F64) -> F64:
    """Measured (6,): accel [0:3] m/s^2, gyro [3:6] rad/s; walks ``bias`` (6,) in place.

    ``noise`` (BLOCK, 12): row k = 6 white, 6 random-walk draws. ``p`` (8,) = [accel std,
    accel rw sqrt(dt), accel sat, gyro std, gyro rw sqrt(dt), gyro sat]. Non-finite truth gives
    NaN in [0], which the caller rejects."""
    meas = np.empty(6)
    acc = meas[0:3]
    gyr = meas[3:6]
    for i in range(3):
        a = accel_frd_m_s2[i] + bias[i] + p[0] * noise[k, i]
        acc[i] = min(max(a, -p[2]), p[2])
        g = omega_frd_rad_s[i] + bias[3 + i] + p[3] * noise[k, 3 + i]
        gyr[i] = min(max(g, -p[5]), p[5])
        bias[i] += p[1] * noise[k, 6 + i]
        bias[3 + i] += p[4] * noise[k, 9 + i]
    if not (math.isfinite(accel_frd_m_s2[0] + accel_frd_m_s2[1] + accel_frd_m_s2[2])
            and math.isfinite(omega_frd_rad_s[0] + omega_frd_rad_s[1] + omega_frd_rad_s[2])):
        acc[0] = math.nan
    return meas


@njit(cache=True)
def mag_kernel(q_wxyz: F64, field_ned_gauss: F64, bias: F64, noise: F64, k: int,
               p: F64) -> F64:
    """Measured field (3,) gauss FRD: R(q)^T field + bias + noise, clipped; walks ``bias``.

    ``q_wxyz`` (4,) body FRD -> NED, normalised here; ``p`` = [std, rw sqrt(dt), saturation].
    A zero or non-finite quaternion gives NaN, which the caller rejects."""
    w, x, y, z = q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]
    n2 = w * w + x * x + y * y + z * z
    out = np.empty(3)
    if not (n2 > 1e-12 and math.isfinite(n2)):
        out[:] = math.nan
        return out
    s = 2.0 / n2
    # R_ned_frd columns; the body vector is R^T m, i.e. the dot products with each column
    r00, r01, r02 = 1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)
    r10, r11, r12 = s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)
    r20, r21, r22 = s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)
    mn, me, md = field_ned_gauss[0], field_ned_gauss[1], field_ned_gauss[2]
    b0 = r00 * mn + r10 * me + r20 * md
    b1 = r01 * mn + r11 * me + r21 * md
    b2 = r02 * mn + r12 * me + r22 * md
    for i, bi in enumerate((b0, b1, b2)):
        m = bi + bias[i] + p[0] * noise[k, i]
        out[i] = min(max(m, -p[2]), p[2])
        bias[i] += p[1] * noise[k, 3 + i]
    return out


class SensorError(ValueError):
    """The ground truth handed to :meth:`SensorSuite.sample` is not usable (non-finite)."""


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
        self._div_imu = rate // s.accelerometer.rate_hz
        self._div_mag = rate // s.magnetometer.rate_hz
        self._div_baro = rate // s.barometer.rate_hz
        self._div_air = rate // s.airspeed.rate_hz
        self._div_gps = rate // s.gps.rate_hz
        delay = s.gps.delay_s * rate
        self._gps_delay_ticks = round(delay)
        if abs(delay - self._gps_delay_ticks) > 1e-6:
            raise ValueError(f"sensors.gps.delay_s = {s.gps.delay_s} is not a whole number of "
                             f"physics ticks (1/{rate} s)")

        a, g = s.accelerometer, s.gyroscope
        dt_imu = 1.0 / a.rate_hz
        self._p_imu = np.array([a.noise_std, a.bias_random_walk * math.sqrt(dt_imu),
                                a.saturation, g.noise_std,
                                g.bias_random_walk * math.sqrt(dt_imu), g.saturation])
        m = s.magnetometer
        self._p_mag = np.array([m.noise_std_gauss,
                                m.bias_random_walk_gauss * math.sqrt(1.0 / m.rate_hz),
                                m.saturation_gauss])
        mf = sim.magnetic_field
        dec, inc = math.radians(mf.declination_deg), math.radians(mf.inclination_deg)
        self.field_ned_gauss = mf.strength_gauss * np.array(
            [math.cos(inc) * math.cos(dec), math.cos(inc) * math.sin(dec), math.sin(inc)])
        self._baro_rw = s.barometer.bias_random_walk_hpa * math.sqrt(1.0 / s.barometer.rate_hz)
        self._air_rw = s.airspeed.bias_random_walk_hpa * math.sqrt(1.0 / s.airspeed.rate_hz)

        #: white-noise multipliers (a sensor-noise fault, :mod:`hitl_bridge.sim.faults`);
        #: 1.0 multiplies exactly, so the default changes no sample
        self._nf_baro = 1.0
        self._nf_air = 1.0
        self._nf_gps = 1.0
        self._imu_bias = np.zeros(6)
        self._mag_bias = np.zeros(3)
        self._baro_bias_hpa = 0.0
        self._air_bias_hpa = 0.0
        self._gps_pending: dict[int, tuple[F64, F64]] = {}
        self._noise: dict[str, F64] = {}
        self._k: dict[str, int] = {}
        self._widths = {"imu": 12, "mag": 6, "baro": 3, "air": 2, "gps": 6}
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Fresh biases (IMU initial biases drawn now), empty noise blocks and GPS delay line."""
        a, g = self.sim.sensors.accelerometer, self.sim.sensors.gyroscope
        n = self._rng.standard_normal(6)
        self._imu_bias[:3] = a.initial_bias_std * n[:3]
        self._imu_bias[3:] = g.initial_bias_std * n[3:]
        self._mag_bias[:] = 0.0
        self._baro_bias_hpa = 0.0
        self._air_bias_hpa = 0.0
        self._gps_pending.clear()
        for name, width in self._widths.items():
            self._noise[name] = np.empty((BLOCK, width))
            self._k[name] = BLOCK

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
        elif sensor == "airspeed":
            self._nf_air = factor
        elif sensor == "gps":
            self._nf_gps = factor
        else:
            raise ValueError(f"unknown sensor {sensor!r}")

    def _row(self, name: str) -> int:
        k = self._k[name]
        if k == BLOCK:
            self._noise[name] = self._rng.standard_normal((BLOCK, self._widths[name]))
            k = 0
        self._k[name] = k + 1
        return k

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
        time_us = tick * self.dt_us
        frame = SensorFrame(time_us)
        if tick % self._div_imu == 0:
            k = self._row("imu")
            meas = imu_kernel(truth.accel_frd_m_s2, truth.omega_frd_rad_s, self._imu_bias,
                              self._noise["imu"], k, self._p_imu)
            acc, gyr = meas[0:3], meas[3:6]
            if math.isnan(acc[0]):
                raise SensorError(f"non-finite IMU truth at tick {tick}: accel "
                                  f"{truth.accel_frd_m_s2}, omega {truth.omega_frd_rad_s}")
            frame.imu = ImuSample(time_us, acc, gyr)
        if tick % self._div_mag == 0:
            k = self._row("mag")
            mag = mag_kernel(truth.q_wxyz, self.field_ned_gauss, self._mag_bias,
                             self._noise["mag"], k, self._p_mag)
            if math.isnan(mag[0]):
                raise SensorError(f"unusable attitude quaternion at tick {tick}: {truth.q_wxyz}")
            frame.mag = MagSample(time_us, mag)
        if tick % self._div_baro == 0 or tick % self._div_air == 0:
            if not math.isfinite(truth.alt_msl_m):
                raise SensorError(f"non-finite altitude at tick {tick}: {truth.alt_msl_m}")
            t_k, p_pa, rho = isa(truth.alt_msl_m, self.sim.isa_temperature_offset_k)
            if tick % self._div_baro == 0:
                frame.baro = self._baro(time_us, t_k, p_pa)
            if tick % self._div_air == 0:
                frame.airspeed = self._airspeed(time_us, rho, truth, tick)
        self._gps(frame, truth, tick)
        return frame

    def _baro(self, time_us: int, t_k: float, p_pa: float) -> BaroSample:
        c = self.sim.sensors.barometer
        k = self._row("baro")  # first: it may draw a new block
        nz = self._noise["baro"][k]
        p_hpa = p_pa * 0.01 + self._baro_bias_hpa + (c.noise_std_hpa * self._nf_baro) * nz[0]
        self._baro_bias_hpa += self._baro_rw * nz[1]
        temp_c = t_k - KELVIN_C + c.temperature_noise_std_c * nz[2]
        return BaroSample(time_us, float(p_hpa), float(temp_c),
                          float(pressure_altitude_m(p_hpa * 100.0)))

    def _airspeed(self, time_us: int, rho: float, truth: GroundTruth, tick: int) -> AirspeedSample:
        c = self.sim.sensors.airspeed
        u = float(truth.air_vel_frd_m_s[0])
        if not math.isfinite(u):
            raise SensorError(f"non-finite air velocity at tick {tick}: {truth.air_vel_frd_m_s}")
        k = self._row("air")  # first: it may draw a new block
        nz = self._noise["air"][k]
        u_fwd = max(u, 0.0)
        dp_hpa = (0.5 * rho * u_fwd * u_fwd * 0.01 + self._air_bias_hpa
                  + (c.noise_std_hpa * self._nf_air) * nz[0])
        self._air_bias_hpa += self._air_rw * nz[1]
        return AirspeedSample(time_us, float(dp_hpa))

    def _gps(self, frame: SensorFrame, truth: GroundTruth, tick: int) -> None:
        delay = self._gps_delay_ticks
        if (tick + delay) % self._div_gps == 0:
            # this tick's true fix is the one sent `delay` ticks from now
            pos = np.array(truth.pos_ned_m, dtype=np.float64)
            vel = np.array(truth.vel_ned_m_s, dtype=np.float64)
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
        k = self._row("gps")  # first: it may draw a new block
        nz = self._noise["gps"][k]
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
