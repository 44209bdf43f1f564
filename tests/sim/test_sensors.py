"""Sensor suite: physics oracles (gravity, Earth field, ISA), noise statistics, PX4 staleness,
saturation, GPS delay and determinism. GroundTruth objects are built by hand."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from numpy.typing import NDArray

from hitl_bridge.core.config import load
from hitl_bridge.core.geodesy import geodetic_to_ned
from hitl_bridge.core.measurements import GroundTruth, SensorFrame
from hitl_bridge.core.params import SimParams
from hitl_bridge.sim.sensors import SensorError, SensorSuite

G = 9.80665
SIM: SimParams = load(Path(__file__).parents[2] / "configs/sim/default.yaml", SimParams)


def _replace_sensor(sim: SimParams, **changes: dict[str, Any]) -> SimParams:
    sensors = sim.sensors
    for name, fields in changes.items():
        sensors = dataclasses.replace(sensors,
                                      **{name: dataclasses.replace(getattr(sensors, name),
                                                                   **fields)})
    return dataclasses.replace(sim, sensors=sensors)


def _all_rates(sim: SimParams, rate: int) -> SimParams:
    return _replace_sensor(sim, **{n: {"rate_hz": rate} for n in (
        "accelerometer", "gyroscope", "magnetometer", "barometer", "airspeed", "gps")})


def _noiseless(sim: SimParams) -> SimParams:
    return _replace_sensor(
        sim,
        accelerometer={"noise_std": 0.0, "bias_random_walk": 0.0, "initial_bias_std": 0.0},
        gyroscope={"noise_std": 0.0, "bias_random_walk": 0.0, "initial_bias_std": 0.0},
        magnetometer={"noise_std_gauss": 0.0, "bias_random_walk_gauss": 0.0},
        barometer={"noise_std_hpa": 0.0, "bias_random_walk_hpa": 0.0,
                   "temperature_noise_std_c": 0.0},
        airspeed={"noise_std_hpa": 0.0, "bias_random_walk_hpa": 0.0},
        gps={"horizontal_noise_std_m": 0.0, "vertical_noise_std_m": 0.0,
             "velocity_noise_std_m_s": 0.0})


def _truth(**kw: Any) -> GroundTruth:
    base: dict[str, Any] = dict(
        time_us=0, pos_ned_m=np.zeros(3), vel_ned_m_s=np.zeros(3),
        q_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), omega_frd_rad_s=np.zeros(3),
        accel_frd_m_s2=np.array([0.0, 0.0, -G]), lat_deg=SIM.home.lat_deg,
        lon_deg=SIM.home.lon_deg, alt_msl_m=SIM.home.alt_msl_m, air_vel_frd_m_s=np.zeros(3),
        airspeed_m_s=0.0, indicated_airspeed_m_s=0.0, alpha_rad=0.0, beta_rad=0.0,
        on_ground=True)
    base.update(kw)
    return GroundTruth(**base)


def _record(sim: SimParams, n: int, seed: int = 0,
            truth: GroundTruth | None = None) -> list[SensorFrame]:
    suite = SensorSuite(sim, np.random.default_rng(seed))
    t = truth if truth is not None else _truth()
    return [suite.sample(t, tick) for tick in range(n)]


def _series(frames: list[SensorFrame], sensor: str, field: str) -> NDArray[np.float64]:
    return np.array([getattr(getattr(f, sensor), field) for f in frames
                     if getattr(f, sensor) is not None], dtype=np.float64)


N = 10_000
# Relative standard error of a sample std over N Gaussian samples is 1/sqrt(2N) = 0.7 %;
# the biases' random walks add < 0.1 % over the record: 3 SE -> 2.2 %.
STD_RTOL = 3 / math.sqrt(2 * N) + 0.001


@pytest.fixture(scope="module")
def rest_frames() -> list[SensorFrame]:
    sim = _replace_sensor(_all_rates(SIM, 250), accelerometer={"initial_bias_std": 0.0},
                          gyroscope={"initial_bias_std": 0.0}, gps={"delay_s": 0.0})
    return _record(sim, N, seed=1)


def test_accelerometer_at_rest_reads_minus_g_with_configured_noise(
        rest_frames: list[SensorFrame]) -> None:
    acc = np.array([f.imu.accel_frd_m_s2 for f in rest_frames if f.imu is not None])
    std = SIM.sensors.accelerometer.noise_std
    # mean: noise std/sqrt(N) = 3.5e-4 plus random-walk bias < 4e-4 * sqrt(40 s) = 2.5e-3
    assert_allclose(acc.mean(axis=0), [0.0, 0.0, -G], rtol=0, atol=3 * std / math.sqrt(N) + 5e-3)
    assert_allclose(acc.std(axis=0), std, rtol=STD_RTOL)


@pytest.mark.parametrize(("sensor", "field", "std", "dims"), [
    ("imu", "gyro_frd_rad_s", SIM.sensors.gyroscope.noise_std, 3),
    ("mag", "mag_frd_gauss", SIM.sensors.magnetometer.noise_std_gauss, 3),
    ("baro", "pressure_hpa", SIM.sensors.barometer.noise_std_hpa, 1),
    ("baro", "temperature_c", SIM.sensors.barometer.temperature_noise_std_c, 1),
    ("airspeed", "diff_pressure_hpa", SIM.sensors.airspeed.noise_std_hpa, 1),
])
def test_noise_std_matches_config(rest_frames: list[SensorFrame], sensor: str, field: str,
                                  std: float, dims: int) -> None:
    x = _series(rest_frames, sensor, field).reshape(-1, dims)
    # detrend: the bias random walk over 40 s (e.g. baro 2e-4 hPa/sqrt(sample) * sqrt(1e4))
    # would otherwise inflate the std; a 1st-degree fit removes most of it.
    t = np.arange(len(x))
    resid = x - np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyfit(t, x, 1)).T
    assert_allclose(resid.std(axis=0), std, rtol=STD_RTOL + 0.02 * (sensor == "baro"))


def test_gps_position_and_velocity_noise_in_metres(rest_frames: list[SensorFrame]) -> None:
    h = SIM.home
    ned = np.array([geodetic_to_ned(f.gps.lat_deg, f.gps.lon_deg, f.gps.alt_msl_m,
                                    h.lat_deg, h.lon_deg, h.alt_msl_m)
                    for f in rest_frames if f.gps is not None])
    c = SIM.sensors.gps
    assert len(ned) == N
    assert_allclose(ned.std(axis=0), [c.horizontal_noise_std_m] * 2 + [c.vertical_noise_std_m],
                    rtol=STD_RTOL)
    assert_allclose(ned.mean(axis=0), 0.0, atol=3 * c.vertical_noise_std_m / math.sqrt(N))
    vel = _series(rest_frames, "gps", "vel_ned_m_s").reshape(-1, 3)
    assert_allclose(vel.std(axis=0), c.velocity_noise_std_m_s, rtol=STD_RTOL)


def test_bias_random_walk_increments() -> None:
    # noise off, random walk on: consecutive samples differ by the walk's increments,
    # N(0, sigma_rw^2 dt)
    sim = _replace_sensor(_noiseless(SIM), gyroscope={"bias_random_walk": 0.01})
    gyr = _series(_record(sim, N), "imu", "gyro_frd_rad_s").reshape(-1, 3)
    assert_allclose(np.diff(gyr, axis=0).std(axis=0), 0.01 * math.sqrt(1 / 250), rtol=STD_RTOL)


def test_no_sensor_goes_stale_for_px4(rest_frames: list[SensorFrame]) -> None:
    # PX4's validator flags a sensor whose value changes by < 1e-6 more than 100 times in a
    # row. Values reach PX4 as float32; we require every vector sensor to change on at least one
    # axis at every sample and no scalar to repeat twice in a row (a noiseless sensor fails both).
    for sensor, field in [("imu", "accel_frd_m_s2"), ("imu", "gyro_frd_rad_s"),
                          ("mag", "mag_frd_gauss"), ("baro", "pressure_hpa"),
                          ("baro", "temperature_c"), ("airspeed", "diff_pressure_hpa")]:
        x = _series(rest_frames, sensor, field).astype(np.float32).astype(np.float64)
        x = x.reshape(len(x), -1)
        same = np.all(np.abs(np.diff(x, axis=0)) < 1e-6, axis=1)
        assert len(x) == N
        assert not np.any(same[1:] & same[:-1]), (sensor, field)
        if x.shape[1] == 3:
            assert not np.any(same), (sensor, field)


def test_imu_saturates_at_16_g_and_2000_deg_s() -> None:
    truth = _truth(accel_frd_m_s2=np.array([300.0, -300.0, 10.0]),
                   omega_frd_rad_s=np.array([50.0, -50.0, 1.0]))
    frames = _record(SIM, 100, truth=truth)
    acc = np.array([f.imu.accel_frd_m_s2 for f in frames if f.imu is not None])
    gyr = np.array([f.imu.gyro_frd_rad_s for f in frames if f.imu is not None])
    assert_allclose(acc[:, :2], np.tile([16 * G, -16 * G], (100, 1)), rtol=2e-4)  # 156.9 cfg
    assert_allclose(gyr[:, :2], np.tile([math.radians(2000), -math.radians(2000)], (100, 1)),
                    rtol=2e-5)  # 34.907 cfg
    assert np.all(np.abs(acc[:, 2] - 10.0) < 0.5)  # unsaturated axis untouched


def test_magnetometer_field_strength_declination_inclination() -> None:
    sim = _noiseless(SIM)
    mf = SIM.magnetic_field
    m = _series(_record(sim, 2), "mag", "mag_frd_gauss").reshape(-1, 3)[0]
    assert_allclose(np.linalg.norm(m), mf.strength_gauss, rtol=1e-12)
    assert_allclose(math.degrees(math.atan2(m[1], m[0])), mf.declination_deg, atol=1e-10)
    assert_allclose(math.degrees(math.atan2(m[2], math.hypot(m[0], m[1]))), mf.inclination_deg,
                    atol=1e-10)
    # Yawed 90 deg right (nose east): body x sees the east component, body y minus north.
    c = math.sqrt(0.5)
    yawed = _truth(q_wxyz=np.array([c, 0.0, 0.0, c]))
    mb = _series(_record(sim, 2, truth=yawed), "mag", "mag_frd_gauss").reshape(-1, 3)[0]
    assert_allclose(mb, [m[1], -m[0], m[2]], rtol=0, atol=1e-12)


# ICAO standard atmosphere (geopotential H m, p hPa, T deg C), 5 significant digits
ISA_TABLE = [(0.0, 1013.25, 15.0), (1000.0, 898.75, 8.5), (5000.0, 540.20, -17.5),
             (11000.0, 226.32, -56.5)]


@pytest.mark.parametrize(("h_m", "p_hpa", "t_c"), ISA_TABLE)
def test_barometer_matches_isa_table(h_m: float, p_hpa: float, t_c: float) -> None:
    z_m = 6356766.0 * h_m / (6356766.0 - h_m)  # geometric altitude of geopotential h
    frames = _record(_noiseless(SIM), 1, truth=_truth(alt_msl_m=z_m))
    baro = frames[0].baro
    assert baro is not None
    assert_allclose(baro.pressure_hpa, p_hpa, rtol=1e-4)  # table rounding
    assert_allclose(baro.temperature_c, t_c, atol=1e-9)
    if h_m <= 11000.0:
        assert_allclose(baro.pressure_alt_m, h_m, atol=1e-6)


def test_differential_pressure_from_body_x_air_velocity() -> None:
    sim = _noiseless(SIM)
    frames = _record(sim, 1, truth=_truth(alt_msl_m=0.0,
                                          air_vel_frd_m_s=np.array([20.0, 3.0, 1.0])))
    assert frames[0].airspeed is not None
    # 0.5 rho V^2 at sea level, rho = 1.225 kg/m^3 (ISA), in hPa
    assert_allclose(frames[0].airspeed.diff_pressure_hpa, 0.5 * 1.225 * 400 / 100, rtol=1e-4)
    frames = _record(sim, 1, truth=_truth(air_vel_frd_m_s=np.array([-20.0, 0.0, 0.0])))
    assert frames[0].airspeed is not None
    assert frames[0].airspeed.diff_pressure_hpa == 0.0  # reverse flow clipped (noise off)


def test_sample_rates_follow_config() -> None:
    frames = _record(SIM, 250)
    counts = {s: sum(getattr(f, s) is not None for f in frames)
              for s in ("imu", "mag", "baro", "airspeed", "gps")}
    # one second: IMU 250, mag 125, baro 50, airspeed 50, GPS 10 minus the 0.1 s delay line
    assert counts == {"imu": 250, "mag": 125, "baro": 50, "airspeed": 50, "gps": 9}


def test_gps_delay_shows_a_step_exactly_delay_later() -> None:
    sim = _noiseless(SIM)
    suite = SensorSuite(sim, np.random.default_rng(0))
    delay_ticks = round(SIM.sensors.gps.delay_s * SIM.physics_rate_hz)  # 25
    step_tick = 500  # the vehicle jumps 10 m north at this tick
    seen = []
    for tick in range(1000):
        pos = np.array([10.0 if tick >= step_tick else 0.0, 0.0, 0.0])
        frame = suite.sample(_truth(pos_ned_m=pos), tick)
        if frame.gps is not None:
            n, _, _ = geodetic_to_ned(frame.gps.lat_deg, frame.gps.lon_deg, frame.gps.alt_msl_m,
                                      SIM.home.lat_deg, SIM.home.lon_deg, SIM.home.alt_msl_m)
            seen.append((tick, frame.gps.time_us, n))
    for tick, time_us, n in seen:
        assert time_us == (tick - delay_ticks) * SIM.dt_us  # stamped with validity time
        assert_allclose(n, 10.0 if tick - delay_ticks >= step_tick else 0.0, atol=1e-6)
    first_new = min(t for t, _, n in seen if n > 5.0)
    assert first_new == step_tick + delay_ticks  # GPS ticks every 25: 525 is one of them


def test_same_seed_identical_frames_different_seed_differs() -> None:
    def flat(frames: list[SensorFrame]) -> list[Any]:
        out: list[Any] = []
        for f in frames:
            for s in (f.imu, f.mag, f.baro, f.airspeed, f.gps):
                out.append(None if s is None else repr(dataclasses.astuple(s)))
        return out

    a, b = flat(_record(SIM, 600, seed=3)), flat(_record(SIM, 600, seed=3))
    assert a == b
    assert a != flat(_record(SIM, 600, seed=4))


def test_bad_truth_raises() -> None:
    suite = SensorSuite(SIM, np.random.default_rng(0))
    with pytest.raises(SensorError, match="IMU"):
        suite.sample(_truth(accel_frd_m_s2=np.array([np.nan, 0.0, 0.0])), 0)
    with pytest.raises(SensorError, match="quaternion"):
        suite.sample(_truth(q_wxyz=np.zeros(4)), 0)
    # tick 0 is the barometer's and the airspeed sensor's too
    with pytest.raises(SensorError, match="altitude"):
        suite.sample(_truth(alt_msl_m=math.inf), 0)
    with pytest.raises(SensorError, match="air velocity"):
        suite.sample(_truth(air_vel_frd_m_s=np.array([np.nan, 0.0, 0.0])), 0)
    # a refused tick leaves the suite usable: the next good truth samples
    frame = suite.sample(_truth(), 5)
    assert frame.baro is not None and frame.airspeed is not None and frame.imu is not None
    with pytest.raises(ValueError, match="whole number"):
        SensorSuite(_replace_sensor(SIM, gps={"delay_s": 0.001}), np.random.default_rng(0))


def test_each_tick_has_its_own_sample_arrays() -> None:
    # one compiled call fills a tick's IMU and magnetometer samples: the arrays a frame holds
    # must still be its own (a consumer keeps frames, e.g. a log or these tests)
    suite = SensorSuite(SIM, np.random.default_rng(0))
    truth = _truth()
    frames = [suite.sample(truth, tick) for tick in range(2 * 1024 + 10)]  # blocks redrawn
    first = frames[0]
    assert first.imu is not None and first.mag is not None
    acc0, mag0 = first.imu.accel_frd_m_s2.copy(), first.mag.mag_frd_gauss.copy()
    later = frames[-2]
    assert later.imu is not None and later.mag is not None
    assert not np.shares_memory(first.imu.accel_frd_m_s2, later.imu.accel_frd_m_s2)
    assert not np.shares_memory(first.mag.mag_frd_gauss, later.mag.mag_frd_gauss)
    assert np.array_equal(first.imu.accel_frd_m_s2, acc0)
    assert np.array_equal(first.mag.mag_frd_gauss, mag0)
    # noise on every IMU sample (no repeated row across a block's end): PX4 marks a
    # repeating value stale
    xs = [f.imu.accel_frd_m_s2[0] for f in frames if f.imu is not None]
    assert len(set(xs)) == len(xs)


def test_the_snapshot_path_samples_what_the_truth_path_samples() -> None:
    """``sample_snapshot`` (the plant's: no GroundTruth built) gives the samples ``sample``
    gives of the same tick's truth, bit for bit, GPS and its delay line included, over a
    moving plant (1300 ticks: every sensor's noise block redrawn at least once)."""
    from hitl_bridge.core.measurements import ActuatorInputs
    from hitl_bridge.experiments.loopback import build_plant

    plant = build_plant(seed=4)
    plant.reset(pos_ned_m=(10.0, -5.0, -80.0), euler_rad=(0.1, -0.05, 1.0),
                vel_b_m_s=(18.0, 0.5, 0.0), omega_frd_rad_s=(0.02, 0.01, -0.03))
    by_truth = SensorSuite(SIM, np.random.default_rng(9))
    by_snapshot = SensorSuite(SIM, np.random.default_rng(9))
    u = ActuatorInputs(np.array([0.3, 0.3, 0.3, 0.3, 0.6, 0.0, 0.0, 0.0]))
    n_gps = 0
    for tick in range(1300):
        a = by_truth.sample(plant.truth(), tick)
        b = by_snapshot.sample_snapshot(plant.truth_snapshot(), tick)
        for s in ("imu", "mag", "baro", "airspeed", "gps"):
            sa, sb = getattr(a, s), getattr(b, s)
            assert (sa is None) == (sb is None), (tick, s)
            if sa is not None:  # every field exact: arrays by their bytes
                assert [v.tobytes() if isinstance(v, np.ndarray) else v
                        for v in dataclasses.astuple(sa)] == \
                    [v.tobytes() if isinstance(v, np.ndarray) else v
                     for v in dataclasses.astuple(sb)], (tick, s)
        n_gps += a.gps is not None
        plant.step(u)
    assert n_gps >= 45  # 10 Hz GPS over 5.2 s, less its delay


def test_a_bad_snapshot_is_named_as_a_bad_truth_is() -> None:
    """The snapshot path refuses what the truth path refuses, with the same one-line cause."""
    from hitl_bridge.experiments.loopback import build_plant
    from hitl_bridge.model.layout import N_RIGID, O_AIR_VEL, O_SPECIFIC, SNAP_ALT, X_Q

    plant = build_plant(seed=0)
    cases = ((slice(N_RIGID + O_SPECIFIC + 1, N_RIGID + O_SPECIFIC + 2), math.nan, "IMU"),
             (slice(X_Q, X_Q + 4), 0.0, "quaternion"),
             (slice(SNAP_ALT, SNAP_ALT + 1), math.inf, "altitude"),
             (slice(N_RIGID + O_AIR_VEL, N_RIGID + O_AIR_VEL + 1), math.nan, "air velocity"))
    for where, value, cause in cases:
        plant._truth = plant._snap = None
        snap = plant.truth_snapshot()
        snap[where] = value  # the truth built from it below is its views
        with pytest.raises(SensorError, match=cause) as by_snapshot:
            SensorSuite(SIM, np.random.default_rng(0)).sample_snapshot(snap, 0)
        with pytest.raises(SensorError, match=cause) as by_truth:
            SensorSuite(SIM, np.random.default_rng(0)).sample(plant.truth(), 0)
        assert str(by_snapshot.value) == str(by_truth.value)
    plant._truth = plant._snap = None
    suite = SensorSuite(SIM, np.random.default_rng(0))
    with pytest.raises(ValueError, match="truth snapshot is float64"):
        suite.sample_snapshot(plant.truth_snapshot()[:-1], 0)
    assert suite.sample_snapshot(plant.truth_snapshot(), 5).imu is not None
