"""Estimator tests on synthetic sensor streams generated here from known trajectories.

The sensor model is written out in this file (not the plant's): specific force R^T (a - g),
gyro = omega + bias, magnetometer = R^T m_ned, baro = ISA altitude, GPS geodetic via pymap3d
(an independent WGS-84 implementation) valid ``delay`` before the frame that carries it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from numpy.testing import assert_allclose
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from hitl_bridge.autopilot.estimation.estimator import (
    Estimator,
    EstimatorParams,
    IdealEstimator,
    StateEstimate,
)
from hitl_bridge.core.atmosphere import isa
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
G = 9.80665
ROOT = Path(__file__).resolve().parents[2]
DT_US = 4000  # 250 Hz physics = IMU rate


# --------------------------------------------------------------------------- trajectories
@dataclass
class Trajectory:
    """Truth at the physics rate: N ticks of DT_US."""

    euler: F64  # (N, 3) ZYX [phi, theta, psi], rad
    omega_frd: F64  # (N, 3) rad/s
    pos_ned: F64  # (N, 3) m
    vel_ned: F64  # (N, 3) m/s
    acc_ned: F64  # (N, 3) m/s^2

    @property
    def n(self) -> int:
        return int(self.euler.shape[0])

    def rot(self) -> Rotation:
        return Rotation.from_euler("ZYX", self.euler[:, ::-1])

    def q_wxyz(self) -> F64:
        xyzw = self.rot().as_quat()
        return np.column_stack([xyzw[:, 3], xyzw[:, :3]])


def _times(duration_s: float) -> F64:
    return np.arange(int(round(duration_s * 1e6 / DT_US)), dtype=np.float64) * DT_US * 1e-6


def static(duration_s: float, euler: tuple[float, float, float]) -> Trajectory:
    t = _times(duration_s)
    z = np.zeros((t.size, 3))
    return Trajectory(np.tile(euler, (t.size, 1)), z, z.copy(), z.copy(), z.copy())


def yaw_spin(duration_s: float, rate_rad_s: float) -> Trajectory:
    t = _times(duration_s)
    z = np.zeros((t.size, 3))
    euler = np.column_stack([0 * t, 0 * t, rate_rad_s * t])
    omega = np.column_stack([0 * t, 0 * t, 0 * t + rate_rad_s])
    return Trajectory(euler, omega, z, z.copy(), z.copy())


def coordinated_turn(duration_s: float, speed_m_s: float, bank_rad: float) -> Trajectory:
    """Level turn at constant speed and bank: psi_dot = g tan(phi) / V."""
    t = _times(duration_s)
    rate = G * math.tan(bank_rad) / speed_m_s
    psi = rate * t
    euler = np.column_stack([0 * t + bank_rad, 0 * t, psi])
    # p = phi_dot - psi_dot s(theta), q = psi_dot s(phi) c(theta), r = psi_dot c(phi) c(theta)
    omega = np.column_stack([0 * t, 0 * t + rate * math.sin(bank_rad),
                             0 * t + rate * math.cos(bank_rad)])
    radius = speed_m_s / rate
    pos = np.column_stack([radius * np.sin(psi), radius * (1 - np.cos(psi)), 0 * t])
    vel = speed_m_s * np.column_stack([np.cos(psi), np.sin(psi), 0 * t])
    acc = speed_m_s * rate * np.column_stack([-np.sin(psi), np.cos(psi), 0 * t])
    return Trajectory(euler, omega, pos, vel, acc)


def varying_turn(duration_s: float, speed_m_s: float, bank_amplitude_rad: float,
                 half_period_s: float) -> Trajectory:
    """Level coordinated turn at constant speed with bank phi = A sin(pi t / T_half):
    psi_dot = g tan(phi) / V, heading and position integrated (trapezoid) from it."""
    t = _times(duration_s)
    dt = DT_US * 1e-6
    w = math.pi / half_period_s
    phi = bank_amplitude_rad * np.sin(w * t)
    phi_dot = bank_amplitude_rad * w * np.cos(w * t)
    psi_dot = G * np.tan(phi) / speed_m_s
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (psi_dot[1:] + psi_dot[:-1]) * dt)])
    euler = np.column_stack([phi, 0 * t, psi])
    # p = phi_dot - psi_dot s(theta), q = psi_dot s(phi) c(theta), r = psi_dot c(phi) c(theta)
    omega = np.column_stack([phi_dot, psi_dot * np.sin(phi), psi_dot * np.cos(phi)])
    vel = speed_m_s * np.column_stack([np.cos(psi), np.sin(psi), 0 * t])
    pos = np.concatenate([np.zeros((1, 3)),
                          np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt, axis=0)])
    acc = speed_m_s * psi_dot[:, None] * np.column_stack([-np.sin(psi), np.cos(psi), 0 * t])
    return Trajectory(euler, omega, pos, vel, acc)


def straight(duration_s: float, vel_ned: tuple[float, float, float],
             acc_ned: tuple[float, float, float] = (0.0, 0.0, 0.0),
             euler: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Trajectory:
    t = _times(duration_s)[:, None]
    v0, a = np.asarray(vel_ned), np.asarray(acc_ned)
    return Trajectory(np.tile(euler, (t.size, 1)), np.zeros((t.size, 3)),
                      v0 * t + 0.5 * a * t**2, v0 + a * t, np.tile(a, (t.size, 1)))


# --------------------------------------------------------------------------- sensor streams
@dataclass
class Noise:
    accel: float = 0.035
    gyro: float = 0.0025
    mag: float = 0.002
    baro_m: float = 0.1
    gps_h_m: float = 0.3
    gps_v_m: float = 0.5
    gps_vel: float = 0.05
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)


def make_frames(sim: SimParams, tr: Trajectory, rng: np.random.Generator, noise: Noise,
                gps_delay_s: float = 0.1) -> list[SensorFrame]:
    n = tr.n
    rot = tr.rot()
    g_ned = np.array([0.0, 0.0, G])
    accel = rot.inv().apply(tr.acc_ned - g_ned) + noise.accel * rng.standard_normal((n, 3))
    gyro = tr.omega_frd + np.asarray(noise.gyro_bias) + noise.gyro * rng.standard_normal((n, 3))
    mf = sim.magnetic_field
    dec, inc = math.radians(mf.declination_deg), math.radians(mf.inclination_deg)
    m_ned = mf.strength_gauss * np.array([math.cos(inc) * math.cos(dec),
                                          math.cos(inc) * math.sin(dec), math.sin(inc)])
    mag = rot.inv().apply(m_ned) + noise.mag * rng.standard_normal((n, 3))
    home = sim.home
    alt = home.alt_msl_m - tr.pos_ned[:, 2]
    baro_alt = alt + noise.baro_m * rng.standard_normal(n)
    delay_ticks = int(round(gps_delay_s * 1e6 / DT_US))
    gps_pos = tr.pos_ned + rng.standard_normal((n, 3)) * [noise.gps_h_m, noise.gps_h_m,
                                                          noise.gps_v_m]
    lat, lon, gps_alt = pymap3d.ned2geodetic(gps_pos[:, 0], gps_pos[:, 1], gps_pos[:, 2],
                                             home.lat_deg, home.lon_deg, home.alt_msl_m)
    gps_vel = tr.vel_ned + noise.gps_vel * rng.standard_normal((n, 3))
    frames = []
    for k in range(n):
        t_us = k * DT_US
        fr = SensorFrame(t_us, imu=ImuSample(t_us, accel[k], gyro[k]))
        if k % 2 == 0:  # 125 Hz
            fr.mag = MagSample(t_us, mag[k])
        if k % 5 == 0:  # 50 Hz
            temp_k, p_pa, rho = isa(alt[k])
            fr.baro = BaroSample(t_us, p_pa / 100.0, temp_k - 273.15, float(baro_alt[k]))
            v_air = float(np.linalg.norm(tr.vel_ned[k]))
            fr.airspeed = AirspeedSample(t_us, 0.5 * rho * v_air**2 / 100.0)
        if k % 25 == 0 and k >= delay_ticks:  # 10 Hz, valid delay_ticks ago
            j = k - delay_ticks
            fr.gps = GpsSample(j * DT_US, float(lat[j]), float(lon[j]), float(gps_alt[j]),
                               gps_vel[j], 0.9, 1.5, 3, 12)
        frames.append(fr)
    return frames


@dataclass
class Run:
    euler: F64
    pos: F64
    vel: F64
    q: F64
    airspeed: F64
    t_s: F64


def run(est: Estimator, frames: list[SensorFrame]) -> Run:
    n = len(frames)
    out = Run(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 4)),
              np.zeros(n), np.arange(n, dtype=np.float64) * DT_US * 1e-6)
    for k, fr in enumerate(frames):
        e = est.update(fr)
        out.euler[k] = e.euler_rad
        out.pos[k] = e.pos_ned_m
        out.vel[k] = e.vel_ned_m_s
        out.q[k] = e.q_wxyz
        out.airspeed[k] = e.airspeed_m_s
    return out


def tilt_error_deg(est_q: F64, tr: Trajectory) -> F64:
    """Angle between the estimated and true body z axes, per tick, deg."""
    r_est = Rotation.from_quat(np.column_stack([est_q[:, 1:], est_q[:, 0]]))
    z_est = r_est.apply([0.0, 0.0, 1.0])
    z_true = tr.rot().apply([0.0, 0.0, 1.0])
    c = np.clip(np.sum(z_est * z_true, axis=1), -1, 1)
    return np.asarray(np.degrees(np.arccos(c)), dtype=np.float64)


def heading_error_deg(euler: F64, tr: Trajectory) -> F64:
    d = (euler[:, 2] - tr.euler[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return np.degrees(np.abs(d))


def _q_of(euler: tuple[float, float, float]) -> F64:
    xyzw = Rotation.from_euler("ZYX", euler[::-1]).as_quat()
    return np.array([xyzw[3], *xyzw[:3]])


SMALL_BIAS = (0.001, -0.001, 0.001)  # the default sim's initial_bias_std, rad/s


# --------------------------------------------------------------------------- attitude
@pytest.mark.parametrize("euler_deg",
                         [(0.0, 0.0, 0.0), (20.0, -10.0, 120.0), (-35.0, 25.0, -150.0)])
def test_static_alignment_converges(sim: SimParams, euler_deg: tuple[float, float, float]) -> None:
    euler = tuple(math.radians(a) for a in euler_deg)
    tr = static(15.0, euler)  # type: ignore[arg-type]
    est = Estimator(sim)
    r = run(est, make_frames(sim, tr, np.random.default_rng(3), Noise(gyro_bias=SMALL_BIAS)))
    k = 3 * 250
    # aligned from the first accel/mag samples: tilt within a few accel-noise sigmas at once
    assert tilt_error_deg(r.q, tr)[0] < 1.0
    # 0.5 deg tilt / 2 deg heading: what an attitude estimator of a Pixhawk-class IMU reaches
    assert tilt_error_deg(r.q, tr)[k:].max() < 0.5
    assert heading_error_deg(r.euler, tr)[k:].max() < 2.0
    assert est.counter("imu_nonfinite") == 0


def test_converges_from_wrong_initial_guess(sim: SimParams) -> None:
    euler = (math.radians(20.0), math.radians(-10.0), math.radians(120.0))
    tr = static(20.0, euler)
    est = Estimator(sim)
    est.reset(q_wxyz=np.array([1.0, 0.0, 0.0, 0.0]))  # 22 deg tilt and 120 deg heading off
    r = run(est, make_frames(sim, tr, np.random.default_rng(4), Noise(gyro_bias=SMALL_BIAS)))
    assert tilt_error_deg(r.q, tr)[0] > 20.0
    # A given attitude runs at the in-flight gains (kp 1 rad/s tilt, 0.5 rad/s heading): the
    # 120 deg heading error needs ln(120 / 2) / 0.5 = 8 s to fall below 2 deg.
    k = 10 * 250
    assert tilt_error_deg(r.q, tr)[k:].max() < 0.5
    assert heading_error_deg(r.euler, tr)[k:].max() < 2.0
    # the bias integrators were frozen during the large error: no wind-up
    assert np.abs(est.gyro_bias_frd_rad_s - SMALL_BIAS).max() < 2e-3


def test_gyro_bias_estimated(sim: SimParams) -> None:
    bias = (0.01, -0.02, 0.015)  # 10-20 times the sim's initial bias std
    tr = static(60.0, (math.radians(10.0), math.radians(5.0), math.radians(40.0)))
    est = Estimator(sim)
    r = run(est, make_frames(sim, tr, np.random.default_rng(5), Noise(gyro_bias=bias)))
    # Bias loop time constant ~ kp/ki = 10 s (tilt), 10 s (heading); after 60 s within 1 mrad/s
    assert_allclose(est.gyro_bias_frd_rad_s, bias, atol=1e-3)
    assert tilt_error_deg(r.q, tr)[-250:].max() < 0.3
    # the reported rate is bias-corrected: the body is at rest
    assert_allclose(est.update(SensorFrame(60_000_000, imu=ImuSample(
        60_000_000, np.array([0.0, 0.0, -G]), np.asarray(bias)))).omega_frd_rad_s,
        0.0, atol=1e-3)


def test_constant_yaw_rate_tracked(sim: SimParams) -> None:
    tr = yaw_spin(20.0, math.radians(30.0))
    est = Estimator(sim)
    r = run(est, make_frames(sim, tr, np.random.default_rng(6), Noise(gyro_bias=SMALL_BIAS)))
    k = 3 * 250
    assert heading_error_deg(r.euler, tr)[k:].max() < 1.0
    assert tilt_error_deg(r.q, tr)[k:].max() < 0.5


@pytest.mark.parametrize("compensation", [True, False])
def test_coordinated_turn_does_not_tilt_estimate(sim: SimParams, compensation: bool) -> None:
    bank = math.radians(30.0)
    tr = coordinated_turn(40.0, 21.0, bank)  # 0.27 rad/s, 5.7 m/s^2 centripetal
    est = Estimator(sim, EstimatorParams(accel_compensation=compensation))
    est.reset(q_wxyz=tr.q_wxyz()[0])
    r = run(est, make_frames(sim, tr, np.random.default_rng(7), Noise(gyro_bias=SMALL_BIAS)))
    tilt = tilt_error_deg(r.q, tr)[5 * 250:]
    if compensation:
        # omega x v (gyro, filter velocity) plus the GPS-derived remainder: < 1 deg tilt error
        assert tilt.max() < 1.0
        # Started in the turn with no velocity given, the compensation needs the first fixes
        # (velocity, then the remainder's low-pass) to build up: the tilt transient then,
        # seen through the 63.6 deg field inclination, costs a few degrees of heading that the
        # 0.5 rad/s heading loop removes.
        assert heading_error_deg(r.euler, tr).max() < 5.0
        assert heading_error_deg(r.euler, tr)[15 * 250:].max() < 1.5
    else:
        # the failure the compensation exists for: the estimate leans towards apparent gravity
        assert tilt.mean() > 10.0


def test_varying_turn_does_not_tilt_estimate(sim: SimParams) -> None:
    # The paper's fixed-wing roll program: phi = 10 sin(pi t / 10) deg at 21 m/s, a turn whose
    # rate keeps changing (centripetal acceleration up to 21 * 0.083 = 1.7 m/s^2).
    tr = varying_turn(40.0, 21.0, math.radians(10.0), 10.0)
    est = Estimator(sim)
    est.reset(q_wxyz=tr.q_wxyz()[0], vel_ned_m_s=tr.vel_ned[0])
    r = run(est, make_frames(sim, tr, np.random.default_rng(15), Noise(gyro_bias=SMALL_BIAS)))
    tilt = tilt_error_deg(r.q, tr)[5 * 250:]
    # omega x v from the gyro and the filter's velocity is lag-free: measured max 0.32 deg
    # (seeds 15-17: 0.28-0.34). The GPS-derived acceleration alone (the previous compensation)
    # lagged ~0.45 s behind the changing turn: max 1.80 deg (1.76-1.86), rms 1.10 deg.
    assert tilt.max() < 0.6
    # Through the 63.6 deg field inclination a tilt error becomes ~2x as much heading error:
    # measured max 0.30 deg here (0.25-0.30), 3.2 deg with the previous compensation.
    assert heading_error_deg(r.euler, tr)[5 * 250:].max() < 0.6


def test_constant_acceleration_does_not_tilt_estimate(sim: SimParams) -> None:
    # a forward transition: 3 s at rest, 0 -> 20 m/s in 10 s at 2 m/s^2, then 7 s cruise
    segs = [static(3.0, (0.0, 0.0, 0.0)), straight(10.0, (0.0, 0.0, 0.0), acc_ned=(2.0, 0.0, 0.0)),
            straight(7.0, (20.0, 0.0, 0.0))]
    for prev, seg in zip(segs, segs[1:], strict=False):
        seg.pos_ned += prev.pos_ned[-1] + prev.vel_ned[-1] * DT_US * 1e-6
    full = Trajectory(*(np.concatenate([getattr(s, f) for s in segs])
                        for f in ("euler", "omega_frd", "pos_ned", "vel_ned", "acc_ned")))
    est = Estimator(sim)
    r = run(est, make_frames(sim, full, np.random.default_rng(8), Noise(gyro_bias=SMALL_BIAS)))
    tilt = tilt_error_deg(r.q, full)
    # Uncompensated, 2 m/s^2 would pitch the estimate by atan(2 / g) = 11.5 deg. The GPS
    # acceleration lags ~0.45 s (delay 0.1 s + half a fix interval + 0.3 s low-pass) behind
    # the (instantaneous) steps at 3 s and 13 s: < 4 deg there, 1 deg once it has caught up.
    assert tilt.max() < 4.0
    for t0, t1 in ((2.0, 3.0), (6.0, 13.0), (16.0, 20.0)):
        assert tilt[int(t0 * 250):int(t1 * 250)].max() < 1.0


# --------------------------------------------------------------------------- position
def test_position_velocity_with_gps_delay(sim: SimParams) -> None:
    tr = straight(30.0, (20.0, 0.0, 0.0))
    frames = make_frames(sim, tr, np.random.default_rng(9), Noise(), gps_delay_s=0.1)
    est = Estimator(sim)
    r = run(est, frames)
    k = 5 * 250
    pos_err = np.linalg.norm(r.pos - tr.pos_ned, axis=1)[k:]
    vel_err = np.linalg.norm(r.vel - tr.vel_ned, axis=1)[k:]
    # GPS noise 0.3 m (h) / 0.05 m/s; delay 0.1 s at 20 m/s would be 2 m if ignored
    assert pos_err.max() < 0.5
    assert vel_err.max() < 0.2
    assert est.update(frames[-1]).position_valid
    # the same fixes stamped with their arrival time instead of their validity time
    late = [fr if fr.gps is None else SensorFrame(fr.time_us, fr.imu, fr.mag, fr.baro,
                                                  fr.airspeed, replace(fr.gps, time_us=fr.time_us))
            for fr in frames]
    est.reset()
    r_late = run(est, late)
    assert np.linalg.norm(r_late.pos - tr.pos_ned, axis=1)[k:].mean() > 1.5


def test_first_fix_away_from_home(sim: SimParams) -> None:
    tr = straight(10.0, (3.0, -4.0, 0.0))
    tr.pos_ned += np.array([250.0, -130.0, 0.0])
    est = Estimator(sim)
    r = run(est, make_frames(sim, tr, np.random.default_rng(10), Noise()))
    # initial position std 100 m: the first fixes pull the estimate there within a second
    assert np.linalg.norm(r.pos - tr.pos_ned, axis=1)[250:].max() < 1.0


def test_baro_altitude_without_gps(sim: SimParams) -> None:
    tr = straight(20.0, (0.0, 0.0, -3.0))  # climb at 3 m/s
    frames = make_frames(sim, tr, np.random.default_rng(11), Noise())
    for fr in frames:
        fr.gps = None
    est = Estimator(sim)
    r = run(est, frames)
    # baro noise 0.1 m at 50 Hz, relative to its first sample (= home)
    assert np.abs(r.pos[:, 2] - tr.pos_ned[:, 2])[2 * 250:].max() < 0.3
    assert np.abs(r.vel[:, 2] - tr.vel_ned[:, 2])[4 * 250:].max() < 0.3
    last = est.update(frames[-1])
    assert_allclose(last.alt_msl_m, sim.home.alt_msl_m - last.pos_ned_m[2], rtol=1e-12)
    assert_allclose(last.alt_msl_m, sim.home.alt_msl_m + 60.0, atol=0.3)
    assert not last.position_valid


def test_airspeed_from_differential_pressure(sim: SimParams) -> None:
    tr = straight(2.0, (21.0, 0.0, -1.0))
    est = Estimator(sim)
    r = run(est, make_frames(sim, tr, np.random.default_rng(12), Noise()))
    # noise-free dp and rho = p / (R T) from the baro: V = sqrt(2 dp / rho) is exact
    assert_allclose(r.airspeed[5:], np.linalg.norm(tr.vel_ned[5:], axis=1).max(), rtol=1e-3)


# --------------------------------------------------------------------------- bad input
def test_nonfinite_samples_rejected_and_counted(sim: SimParams) -> None:
    tr = straight(10.0, (10.0, 0.0, 0.0), euler=(0.1, 0.05, 0.3))
    frames = make_frames(sim, tr, np.random.default_rng(13), Noise())
    clean = run(Estimator(sim), frames)
    bad = [replace(fr) for fr in frames]
    n_imu = n_mag = n_baro = n_gps = 0
    for k in range(100, len(bad), 97):
        fr = bad[k]
        assert fr.imu is not None
        fr.imu = ImuSample(fr.time_us, np.array([np.nan, 0.0, -G]), fr.imu.gyro_frd_rad_s)
        n_imu += 1
        if fr.mag is not None:
            fr.mag = MagSample(fr.time_us, np.array([0.2, np.inf, 0.4]))
            n_mag += 1
        if fr.baro is not None:
            fr.baro = replace(fr.baro, pressure_alt_m=float("nan"))
            n_baro += 1
    for fr in bad[200::250]:
        if fr.gps is not None:
            fr.gps = replace(fr.gps, lat_deg=float("nan"))
            n_gps += 1
    est = Estimator(sim)
    r = run(est, bad)
    assert min(n_imu, n_mag, n_baro, n_gps) > 0
    assert est.counter("imu_nonfinite") == n_imu
    assert est.counter("mag_nonfinite") == n_mag
    assert est.counter("baro_nonfinite") == n_baro
    assert est.counter("gps_nonfinite") == n_gps
    assert est.rejected_samples == n_imu + n_mag + n_baro + n_gps
    assert np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.pos)) and np.all(np.isfinite(r.vel))
    # dropping ~1 % of the samples changes the estimate by a fraction of its own error
    assert np.abs(r.pos - clean.pos).max() < 0.2
    assert tilt_error_deg(r.q, tr)[3 * 250:].max() < 0.5


def test_time_not_advancing_and_no_fix_counted(sim: SimParams) -> None:
    tr = static(1.0, (0.0, 0.0, 0.0))
    frames = make_frames(sim, tr, np.random.default_rng(14), Noise())
    est = Estimator(sim)
    run(est, frames)
    last = frames[-1]
    assert last.imu is not None
    est.update(SensorFrame(last.time_us, imu=last.imu))  # same time again
    assert est.counter("imu_time_not_advancing") == 1
    gps = next(fr.gps for fr in frames if fr.gps is not None)
    est.update(SensorFrame(last.time_us + DT_US, gps=replace(gps, fix_type=2)))
    assert est.counter("gps_no_fix") == 1
    est.update(SensorFrame(last.time_us + 2 * DT_US, gps=replace(gps, time_us=0)))
    assert est.counter("gps_too_old") == 1  # 1 s old, beyond the 0.3 s history


def test_reset_rejects_bad_quaternion(sim: SimParams) -> None:
    est = Estimator(sim)
    with pytest.raises(ValueError, match="q_wxyz"):
        est.reset(q_wxyz=np.array([np.nan, 0.0, 0.0, 1.0]))


# --------------------------------------------------------------------------- ideal
def test_ideal_estimator_returns_truth(sim: SimParams) -> None:
    euler = (0.3, -0.2, 2.5)
    q = _q_of(euler)
    r_ned_frd = Rotation.from_euler("ZYX", euler[::-1]).as_matrix()
    a_ned = np.array([1.0, -2.0, 0.5])
    truth = GroundTruth(
        time_us=123_456, pos_ned_m=np.array([10.0, -5.0, -30.0]),
        vel_ned_m_s=np.array([20.0, 1.0, -0.5]), q_wxyz=q,
        omega_frd_rad_s=np.array([0.1, -0.2, 0.3]),
        accel_frd_m_s2=r_ned_frd.T @ (a_ned - [0.0, 0.0, G]), lat_deg=47.0, lon_deg=8.0,
        alt_msl_m=518.0, air_vel_frd_m_s=np.array([20.0, 0.0, 1.0]), airspeed_m_s=20.03,
        indicated_airspeed_m_s=19.2, alpha_rad=0.05, beta_rad=0.0, on_ground=False,
    )
    e = IdealEstimator(sim).update_truth(truth)
    assert isinstance(e, StateEstimate)
    assert e.time_us == truth.time_us
    assert np.array_equal(e.q_wxyz, q)
    assert np.array_equal(e.pos_ned_m, truth.pos_ned_m)
    assert np.array_equal(e.vel_ned_m_s, truth.vel_ned_m_s)
    assert np.array_equal(e.omega_frd_rad_s, truth.omega_frd_rad_s)
    assert e.airspeed_m_s == truth.airspeed_m_s and e.alt_msl_m == truth.alt_msl_m
    assert_allclose(e.euler_rad, euler, rtol=1e-12)  # round trip through q: rounding only
    assert_allclose(e.accel_ned_m_s2, a_ned, atol=1e-12)
    kept = e.copy()
    truth.pos_ned_m = truth.pos_ned_m + 1.0
    IdealEstimator(sim).update_truth(truth)
    assert np.array_equal(kept.pos_ned_m, [10.0, -5.0, -30.0])
