"""Fault injection: each plant fault does what it says, the scenario entries are checked like
every config, MAV_CMD_INJECT_FAILURE acts on the plant only with SYS_FAILURE_EN, and the
stand-in's failsafes react to a lift-motor loss in hover, an airspeed-sensor failure in FW and
GPS loss (figures measured on the plant's truth)."""

from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from plant_fixtures import ROOT, plant, sim, vehicle

from hitl_bridge.autopilot.commander.failsafe import Failsafe
from hitl_bridge.autopilot.guidance import VtolState
from hitl_bridge.core import config
from hitl_bridge.core.config import ConfigError
from hitl_bridge.core.measurements import ActuatorInputs
from hitl_bridge.experiments.fault_report import fault_section
from hitl_bridge.experiments.runner import Run, RunLog, build, run_direct
from hitl_bridge.experiments.scenario import Scenario, load_scenario
from hitl_bridge.mavlink.hil import HilSensorEncoder
from hitl_bridge.model.layout import N_ROTORS
from hitl_bridge.sim.faults import FaultSpec, FaultTarget, FaultType
from hitl_bridge.sim.plant import Plant, StillAir
from hitl_bridge.sim.sensors import SensorSuite
from hitl_bridge.sim.trim import hover_trim
from hitl_bridge.standin.failure_injection import FailureInjection, FailureType, FailureUnit

MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED = 0, 2, 3


def _spec(target: str, type: str, **kw: Any) -> FaultSpec:
    return FaultSpec(target=FaultTarget(target), type=FaultType(type), **kw)


def _hover_plant(faults: tuple[FaultSpec, ...] = ()) -> tuple[Plant, np.ndarray]:
    p = plant()
    tp = hover_trim(p.p, altitude_m=100.0)
    p.schedule_faults(faults)
    p.reset(pos_ned_m=(0.0, 0.0, -100.0), rotor_rad_s=tp.x[13:18])
    return p, tp.inputs


def _sensor_plant(seed: int = 3, faults: tuple[FaultSpec, ...] = ()) -> Plant:
    """On the ground at rest, with the default sensor suite, calm air."""
    p = Plant(vehicle(), sim(), np.random.default_rng(seed), wind_model=StillAir())
    p.schedule_faults(faults)
    p.reset(on_ground=True)
    return p


# --------------------------------------------------------------------------- plant faults
def test_degraded_rotor_thrust_is_the_factor_times_nominal() -> None:
    nominal, u = _hover_plant()
    faulty, _ = _hover_plant((_spec("lift_2", "degraded", thrust_factor=0.6),
                              _spec("pusher", "degraded", thrust_factor=0.25)))
    cmd = ActuatorInputs(u.copy())
    cmd.values[4] = 0.7
    for _ in range(5):
        nominal.step(cmd)
        faulty.step(cmd)
        # the same rotor speeds (the rotors' lag is not the fault), thrust x factor, exactly
        assert_allclose(faulty.rotor_speeds_rad_s, nominal.rotor_speeds_rad_s, rtol=0, atol=0)
        assert_allclose(faulty.thrusts_n[1], 0.6 * nominal.thrusts_n[1], rtol=1e-12)
        assert_allclose(faulty.thrusts_n[4], 0.25 * nominal.thrusts_n[4], rtol=1e-12)
        assert_allclose(faulty.thrusts_n[[0, 2, 3]], nominal.thrusts_n[[0, 2, 3]], rtol=1e-12)


def test_lost_rotor_gives_no_thrust_and_spins_down() -> None:
    p, u = _hover_plant((_spec("lift_3", "lost", start_s=0.02),))
    w0 = p.rotor_speeds_rad_s[2]
    cmd = ActuatorInputs(u.copy())
    for _ in range(5):  # 20 ms: not yet
        p.step(cmd)
    assert p.thrusts_n[2] > 20.0
    for _ in range(250):  # 1 s: the dead motor has spun down (tau_down 25 ms), no thrust
        p.step(cmd)
    assert p.thrusts_n[2] == 0.0
    assert p.rotor_speeds_rad_s[2] < 1e-6 * w0
    ev = p.faults.events if p.faults is not None else []
    assert [(e["event"], e["t_s"]) for e in ev] == [("start", 0.02)]


def test_fault_ends_at_its_end_time_and_restores_the_nominal_rotor_bit_for_bit() -> None:
    nominal, u = _hover_plant()
    faulty, _ = _hover_plant((_spec("lift_1", "degraded", thrust_factor=0.5, start_s=0.1,
                                    end_s=0.2),))
    assert faulty.faults is not None
    assert_allclose(faulty.p, nominal.p, rtol=0, atol=0)
    cmd = ActuatorInputs(u.copy())
    for _ in range(100):
        faulty.step(cmd)
    assert faulty.p.tobytes() == nominal.p.tobytes()  # coefficients restored exactly
    assert [(e["event"], round(e["t_s"], 6)) for e in faulty.faults.events] == [
        ("start", 0.1), ("end", 0.2)]


def test_a_fault_scheduled_after_the_run_changes_nothing() -> None:
    # the fault hooks with no fault active: the same state, bit for bit
    nominal, u = _hover_plant()
    faulty, _ = _hover_plant((_spec("lift_1", "lost", start_s=100.0),
                              _spec("gps", "dropout", start_s=100.0)))
    cmd = ActuatorInputs(u.copy())
    for _ in range(250):
        nominal.step(cmd)
        faulty.step(cmd)
    assert faulty.x.tobytes() == nominal.x.tobytes()


def test_stuck_and_floating_surfaces_ignore_their_commands() -> None:
    p, u = _hover_plant((_spec("aileron", "stuck", deflection_deg=7.0),
                         _spec("ruddervator_left", "floating"),
                         _spec("ruddervator_right", "stuck")))
    cmd = ActuatorInputs(u.copy())
    cmd.values[5:8] = np.radians([-20.0, 15.0, 15.0])
    for _ in range(50):
        p.step(cmd)
    # jammed at 7 deg; floating at 0 (no authority); jammed where it was (trim: 0 in hover)
    assert_allclose(np.degrees(p.surfaces_rad), [7.0, 0.0, 0.0], atol=1e-12)


def test_frozen_sensor_repeats_its_reading() -> None:
    p = _sensor_plant(faults=(_spec("barometer", "freeze", start_s=0.1),
                              _spec("gyroscope", "freeze", start_s=0.1)))
    baro, gyro = [], []
    for _ in range(100):
        f = p.sample_sensors()
        if f.baro is not None:
            baro.append(f.baro.pressure_hpa)
        if f.imu is not None:
            gyro.append(f.imu.gyro_frd_rad_s.copy())
        p.step(ActuatorInputs.zeros())
    baro_a, gyro_a = np.array(baro), np.array(gyro)
    n_before_baro = 5  # baro at 50 Hz: samples at 0, 20, 40, 60, 80 ms before 0.1 s
    assert np.ptp(baro_a[:n_before_baro]) > 0  # noisy before
    assert np.all(baro_a[n_before_baro:] == baro_a[n_before_baro])  # the same value after
    assert np.ptp(gyro_a[:25], axis=0).min() > 0
    assert np.all(gyro_a[25:] == gyro_a[25])


def test_drift_grows_at_the_stated_rate() -> None:
    rate_gyro = (0.01, -0.02, 0.005)  # rad/s per s
    rate_air = 0.3  # hPa/s
    nominal = _sensor_plant(seed=5)
    faulty = _sensor_plant(seed=5, faults=(
        _spec("gyroscope", "drift", drift_rad_s_per_s=rate_gyro, start_s=0.2),
        _spec("airspeed", "drift", drift_hpa_per_s=rate_air, start_s=0.2),
        _spec("gps", "drift", drift_ned_m_per_s=(1.0, -2.0, 0.5), start_s=0.2)))
    checked = {"imu": 0, "air": 0, "gps": 0}
    for _ in range(500):
        a, b = nominal.sample_sensors(), faulty.sample_sensors()
        t = a.time_us * 1e-6
        if a.imu is not None and b.imu is not None:
            expect = np.asarray(rate_gyro) * max(t - 0.2, 0.0) if t >= 0.2 else np.zeros(3)
            assert_allclose(b.imu.gyro_frd_rad_s - a.imu.gyro_frd_rad_s, expect, atol=1e-12)
            checked["imu"] += 1
        if a.airspeed is not None and b.airspeed is not None:
            expect_dp = rate_air * (t - 0.2) if t >= 0.2 else 0.0
            assert_allclose(b.airspeed.diff_pressure_hpa - a.airspeed.diff_pressure_hpa,
                            expect_dp, atol=1e-12)
            checked["air"] += 1
        if a.gps is not None and b.gps is not None and a.gps.time_us * 1e-6 >= 0.2:
            from hitl_bridge.core.geodesy import geodetic_to_ned

            h = nominal.sim.home
            na = np.array(geodetic_to_ned(a.gps.lat_deg, a.gps.lon_deg, a.gps.alt_msl_m,
                                          h.lat_deg, h.lon_deg, h.alt_msl_m))
            nb = np.array(geodetic_to_ned(b.gps.lat_deg, b.gps.lon_deg, b.gps.alt_msl_m,
                                          h.lat_deg, h.lon_deg, h.alt_msl_m))
            dt = b.gps.time_us * 1e-6 - 0.2
            assert_allclose(nb - na, np.array([1.0, -2.0, 0.5]) * dt, atol=1e-6)  # mm
            checked["gps"] += 1
        nominal.step(ActuatorInputs.zeros())
        faulty.step(ActuatorInputs.zeros())
    assert min(checked.values()) > 5


def test_noise_factor_scales_the_standard_deviation() -> None:
    # the same draws, scaled: (measured - truth - bias) is k times the nominal one, exactly
    k = 4.0
    nominal = _sensor_plant(seed=9)
    faulty = _sensor_plant(seed=9, faults=(_spec("accelerometer", "noise", noise_factor=k),
                                           _spec("barometer", "noise", noise_factor=k)))
    suite_n, suite_f = nominal.sensor_suite, faulty.sensor_suite
    assert isinstance(suite_n, SensorSuite) and isinstance(suite_f, SensorSuite)
    e_nom, e_flt, b_nom, b_flt = [], [], [], []
    for _ in range(1000):
        truth = nominal.truth().accel_frd_m_s2.copy()
        bias_n = suite_n.imu_bias[:3]
        bias_f = suite_f.imu_bias[:3]
        a, b = nominal.sample_sensors(), faulty.sample_sensors()
        if a.imu is not None and b.imu is not None:
            e_nom.append(a.imu.accel_frd_m_s2 - truth - bias_n)
            e_flt.append(b.imu.accel_frd_m_s2 - truth - bias_f)
        if a.baro is not None and b.baro is not None:
            b_nom.append(a.baro.pressure_hpa)
            b_flt.append(b.baro.pressure_hpa)
        nominal.step(ActuatorInputs.zeros())
        faulty.step(ActuatorInputs.zeros())
    assert_allclose(np.array(e_flt), k * np.array(e_nom), rtol=1e-9, atol=1e-12)
    sd_n, sd_f = np.std(e_nom), np.std(e_flt)
    assert_allclose(sd_f / sd_n, k, rtol=1e-9)
    # the baro's bias walk is the same; its white noise is k times: the spread about the
    # nominal reading is (k - 1) sigma
    sigma = nominal.sim.sensors.barometer.noise_std_hpa
    d = np.array(b_flt) - np.array(b_nom)
    assert_allclose(np.std(d), (k - 1.0) * sigma, rtol=0.15)  # 250 samples: +-9 % (1 sd)


def test_dropout_sends_no_samples_and_clears_the_hil_bits() -> None:
    p = _sensor_plant(faults=(_spec("barometer", "dropout"), _spec("gps", "dropout"),
                              _spec("airspeed", "dropout", start_s=0.0, end_s=0.5)))
    enc = HilSensorEncoder()
    flags_seen = 0
    air_after = 0
    for _ in range(250):
        f = p.sample_sensors()
        assert f.baro is None and f.gps is None
        if f.time_us < 500_000:
            assert f.airspeed is None
        elif f.airspeed is not None:
            air_after += 1
        flags_seen |= enc.wire(f)[-2]  # fields_updated
        p.step(ActuatorInputs.zeros())
    assert flags_seen & ((1 << 9) | (1 << 11) | (1 << 12)) == 0  # no baro bits ever
    assert flags_seen & 0x3F == 0x3F  # the IMU still reports
    assert air_after == 25  # 0.5 s of airspeed at 50 Hz once the dropout ended


def test_slow_and_intermittent_sensors_drop_the_stated_share_of_samples() -> None:
    # airspeed at 50 Hz: slow (1 in 5) -> 10 Hz; barometer intermittent, out for the first
    # 0.3 s of every 0.5 s from its start at 1 s; the magnetometer as a control
    p = _sensor_plant(faults=(_spec("airspeed", "slow"),
                              _spec("barometer", "intermittent", start_s=1.0, period_s=0.5,
                                    duty=0.6)))
    air, baro_t, mag = 0, [], 0
    for _ in range(750):  # 3 s at 250 Hz
        f = p.sample_sensors()
        air += f.airspeed is not None
        mag += f.mag is not None
        if f.baro is not None:
            baro_t.append(f.time_us * 1e-6)
        p.step(ActuatorInputs.zeros())
    assert air == 150 // 5  # 3 s x 50 Hz / 5
    bt = np.array(baro_t)
    late = bt[bt >= 1.0]
    phase = np.mod(late - 1.0, 0.5)
    assert np.all(phase >= 0.3 - 1e-9)  # never inside an outage
    assert len(bt[bt < 1.0]) > 0 and len(late) > 0
    # the baro's share of samples after the start is the working 40 %
    n_before = len(bt[bt < 1.0])
    assert_allclose(len(late) / (2.0 * n_before), 0.4, atol=0.03)
    assert mag > 0


def test_inject_failure_types_slow_intermittent_delayed() -> None:
    p, _ = _hover_plant()
    fi = FailureInjection(p, enabled=1)
    gyro, motor = float(FailureUnit.SENSOR_GYRO), float(FailureUnit.SYSTEM_MOTOR)
    slow, delayed = float(FailureType.SLOW), float(FailureType.DELAYED)
    intermittent = float(FailureType.INTERMITTENT)
    assert fi.command(gyro, slow, 0.0) == (MAV_RESULT_ACCEPTED, "")
    assert fi.command(float(FailureUnit.SENSOR_GPS), intermittent, 1.0) == (
        MAV_RESULT_ACCEPTED, "")
    assert p.faults is not None
    assert [s.describe() for s in p.faults.active] == [
        "gyroscope slow (rate_divisor 5)", "gps intermittent (period_s 1.0, duty 0.5)"]
    refused = {
        (gyro, delayed, 0.0): "Inject failure: DELAYED not simulated (link)",
        (motor, slow, 1.0): "Inject failure: SLOW motor not simulated",
        (motor, intermittent, 0.0): "Inject failure: INTERMITTENT motor not simulated",
        (float(FailureUnit.SYSTEM_BATTERY), intermittent, 0.0):
            "Inject failure: INTERMITTENT battery not simulated",
        (motor, float(FailureType.OFF), 6.0): "Inject failure: no motor 6",
        (float(FailureUnit.SENSOR_VIO), 1.0, 0.0): "Inject failure: no vio simulated",
        (gyro, 9.0, 0.0): "Inject failure: unknown type 9",
    }
    for (unit, ftype, inst), text in refused.items():
        assert fi.command(unit, ftype, inst) == (MAV_RESULT_UNSUPPORTED, text)
        assert len(text) <= 50  # one STATUSTEXT
    assert len(p.faults.active) == 2  # a refusal changes nothing


def test_gps_no_fix_reports_fix_type_0() -> None:
    p = _sensor_plant(faults=(_spec("gps", "no_fix", start_s=0.5),))
    fixes = []
    for _ in range(300):
        f = p.sample_sensors()
        if f.gps is not None:
            fixes.append((f.time_us, f.gps.fix_type, f.gps.satellites_visible))
        p.step(ActuatorInputs.zeros())
    assert all(ft == 3 for t, ft, _ in fixes if t < 400_000)
    assert all(ft == 0 and sat == 0 for t, ft, sat in fixes if t >= 500_000)


def test_cell_failure_drops_the_pack_voltage_by_one_cell() -> None:
    nominal = _sensor_plant()
    faulty = _sensor_plant(faults=(_spec("battery", "cell_failure", start_s=0.1),))
    cells = nominal.vehicle.battery.cells
    for _ in range(50):
        nominal.step(ActuatorInputs.zeros())
        faulty.step(ActuatorInputs.zeros())
    # at rest (base load only) the terminal voltage is exactly (cells - 1) / cells of nominal
    assert_allclose(faulty.battery.voltage_v, nominal.battery.voltage_v * (cells - 1) / cells,
                    rtol=1e-12)
    assert_allclose(nominal.battery.voltage_v - faulty.battery.voltage_v,
                    nominal.battery.voltage_v / 12.0, rtol=1e-12)


# --------------------------------------------------------------------------- scenario entries
def _write(tmp_path: Path, faults_yaml: str) -> Path:
    path = tmp_path / "sc.yaml"
    base = (ROOT / "configs/scenarios/step_rw_clean.yaml").read_text()
    path.write_text(base + "faults:\n" + faults_yaml)
    return path


@pytest.mark.parametrize(("entry", "key", "expected"), [
    ("  - {target: lift_1, type: degraded, thrus_factor: 0.5}\n", "faults[0].thrus_factor",
     "one of the keys"),
    ("  - {target: lift_1, type: degraded, thrust_factor: 1.5}\n", "faults[0].thrust_factor",
     "<= 1"),
    ("  - {target: lift_1, type: degraded}\n", "faults[0].thrust_factor", "this key"),
    ("  - {target: lift_1, type: lost, thrust_factor: 0.5}\n", "faults[0].thrust_factor",
     "no thrust_factor"),
    ("  - {target: rotor_9, type: lost}\n", "faults[0].target", "one of 'lift_1'"),
    ("  - {target: gps, type: stuck}\n", "faults[0].type", "one of freeze"),
    ("  - {target: gyroscope, type: drift, drift_hpa_per_s: 1.0}\n",
     "faults[0].drift_rad_s_per_s", "this key"),
    ("  - {target: baro, type: freeze}\n", "faults[0].target", "one of"),
    ("  - {target: barometer, type: freeze, start_s: 5, end_s: 2}\n", "faults[0].end_s",
     "after start_s"),
    ("  - {target: airspeed, type: noise, noise_factor: .nan}\n", "faults[0].noise_factor",
     "finite"),
    ("  - {target: battery, type: cell_failure}\n  - {target: aileron, type: stuck, "
     "deflection_deg: 45}\n", "faults[1].deflection_deg", "servo limit"),
    ("  - {target: battery, type: cell_failure, cells_lost: 12}\n", "faults[0].cells_lost",
     "fewer than"),
    ("  - [lift_1, lost]\n", "faults[0]", "a mapping"),
])
def test_scenario_fault_errors_are_one_line_naming_file_and_key(
        tmp_path: Path, entry: str, key: str, expected: str) -> None:
    path = _write(tmp_path, entry)
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {key}: "), msg
    assert expected in msg, msg


def test_scenario_faults_load() -> None:
    sc = config.load(ROOT / "configs/scenarios/fault_motor_hover.yaml", Scenario)
    assert sc.faults == (_spec("lift_1", "lost", start_s=2.0),)


# --------------------------------------------------------------------------- MAVLink command
def test_inject_failure_needs_sys_failure_en_and_acts_on_the_plant() -> None:
    p, u = _hover_plant()
    fi = FailureInjection(p)
    motor = float(FailureUnit.SYSTEM_MOTOR)
    off, ok = float(FailureType.OFF), float(FailureType.OK)
    assert fi.command(motor, off, 1.0)[0] == MAV_RESULT_DENIED  # SYS_FAILURE_EN 0: PX4's default
    assert p.faults is None  # nothing was created
    fi.enabled = 1
    assert fi.command(motor, off, 2.0)[0] == MAV_RESULT_ACCEPTED
    assert fi.command(motor, float(FailureType.SLOW), 2.0)[0] == MAV_RESULT_UNSUPPORTED
    assert fi.command(float(FailureUnit.SENSOR_VIO), off, 0.0)[0] == MAV_RESULT_UNSUPPORTED
    assert fi.command(math.nan, off, 0.0)[0] == MAV_RESULT_DENIED
    cmd = ActuatorInputs(u.copy())
    for _ in range(250):
        p.step(cmd)
    assert p.thrusts_n[1] == 0.0 and p.thrusts_n[0] > 20.0  # instance 2 = lift_2
    assert fi.command(motor, ok, 0.0)[0] == MAV_RESULT_ACCEPTED  # instance 0: all motors ok
    for _ in range(250):
        p.step(cmd)
    assert p.thrusts_n[1] > 20.0
    assert fi.command(float(FailureUnit.SENSOR_GPS), off, 0.0)[0] == MAV_RESULT_ACCEPTED
    assert p.faults is not None
    assert [s.describe() for s in p.faults.active] == ["gps dropout"]
    events = [(e["event"], e["fault"]) for e in p.faults.events]
    assert events == [("start", "lift_2 lost"), ("end", "lift_2 lost"), ("start", "gps dropout")]


def test_inject_failure_over_mavlink_through_the_ground_station_server() -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    from hitl_bridge.autopilot.commander.commander import Commander, CommanderParams
    from hitl_bridge.mavlink.param_store import ParamStore
    from hitl_bridge.mavlink.transport import open_transport
    from hitl_bridge.standin.gcs import GcsServer, VehicleView

    p, _ = _hover_plant()
    store = ParamStore()
    fi = FailureInjection(p)
    fi.register(store)
    server = GcsServer(["memory://fi-test"], VehicleView(), Commander(CommanderParams()), store)
    server.failure_injection = fi
    gcs_end = open_transport("memory://fi-test")
    mav = mavlink2.MAVLink(None, 255, 190)
    mav.robust_parsing = True

    def ask(msg: Any, want: str) -> Any:
        gcs_end.send(msg.pack(mav))
        for _ in range(50):
            server.poll(0.0)
            data = gcs_end.recv(0.01)
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == want:
                    return m
        raise AssertionError(f"no {want}")

    def inject() -> int:
        msg = mavlink2.MAVLink_command_long_message(1, 1, 420, 0, 101.0, 1.0, 1.0, 0, 0, 0, 0)
        return int(ask(msg, "COMMAND_ACK").result)

    try:
        assert inject() == mavlink2.MAV_RESULT_DENIED
        one = struct.unpack("<f", struct.pack("<i", 1))[0]  # INT32 sent bytewise, as PX4
        ack = ask(mavlink2.MAVLink_param_set_message(1, 1, b"SYS_FAILURE_EN", one,
                                                     mavlink2.MAV_PARAM_TYPE_INT32),
                  "PARAM_VALUE")
        assert struct.unpack("<i", struct.pack("<f", ack.param_value))[0] == 1
        assert fi.enabled == 1
        assert inject() == mavlink2.MAV_RESULT_ACCEPTED
        assert p.faults is not None and [s.describe() for s in p.faults.active] == ["lift_1 lost"]
    finally:
        server.close()
        gcs_end.close()


# --------------------------------------------------------------------------- failsafes
def _scenario(name: str, **changes: Any) -> Scenario:
    sc = load_scenario(ROOT / f"configs/scenarios/{name}.yaml")
    step = dataclasses.replace(sc.reference.step, after_deg=sc.reference.step.before_deg)
    return dataclasses.replace(sc, reference=dataclasses.replace(sc.reference, step=step),
                               **changes)


def _fly(sc: Scenario, tweak: Any = None) -> tuple[Run, RunLog, dict[str, Any]]:
    run = build(sc)
    if tweak is not None:
        tweak(run)
    log = run_direct(run)
    section = fault_section(run.plant, run.autopilot, log.as_dict())
    assert section is not None
    return run, log, section


def test_lift_motor_loss_in_hover_gives_an_emergency_transition_to_fw() -> None:
    sc = config.load(ROOT / "configs/scenarios/fault_motor_hover.yaml", Scenario)
    run, log, section = _fly(sc)
    fs = run.autopilot.failsafe
    r = section["faults"][0]["reaction"]
    print("motor loss in hover:", r)
    # detected within 0.5 s: lift_1 (index 0) at full throttle while the allocator zeroes its
    # diagonal partner
    assert fs.failed_motor == 0
    assert [e["failsafe"] for e in fs.events] == [Failsafe.MOTOR_TRANSITION.value]
    assert fs.events[0]["mode"] == "HOLD"  # the FW loiter, shown as PX4's Hold
    assert run.autopilot.allocator.failed_rotors == set()  # motor_reallocate_in_transition
    delay = r["failsafes"][0]["delay_s"]
    assert 0.25 <= delay <= 0.5
    states = [c["state"] for c in r["vtol_state_changes"]]
    assert states[:2] == ["TRANSITION_FW", "FW"]
    assert r["touchdown_s"] is None  # it flies on, as a plane
    alt = log.column("altitude_m")
    t = log.column("t_s")
    assert r["altitude_lost_m"] < 25.0
    assert r["max_roll_deg"] < 45.0 and r["max_pitch_deg"] < 30.0
    # in FW the loiter holds altitude within a few metres and flies above the stall speed
    late = t > t[-1] - 5.0
    assert np.ptp(alt[late]) < 3.0
    assert np.min(log.column("airspeed_m_s")[late]) > 15.0


def test_lift_motor_loss_without_the_failsafe_sinks() -> None:
    # the figure to compare with: the allocator alone holds the attitude on three rotors but
    # not the altitude (two same-spin rotors cannot cancel their yaw torque)
    sc = config.load(ROOT / "configs/scenarios/fault_motor_hover.yaml", Scenario)
    sc = dataclasses.replace(sc, duration_s=10.0)

    def no_check(run: Run) -> None:
        fs = run.autopilot.failsafe
        fs.p = dataclasses.replace(fs.p, motor_checks=False)

    run, log, section = _fly(sc, no_check)
    r = section["faults"][0]["reaction"]
    print("motor loss in hover, no failsafe:", r)
    vd = log.column("vd_m_s")
    assert r["altitude_lost_m"] > 30.0
    assert np.mean(vd[-250:]) > 5.0  # sinking at more than 5 m/s


def test_a_failed_rotor_leaves_the_allocation_and_comes_back_bit_for_bit() -> None:
    from hitl_bridge.autopilot.allocation import T1, AllocationMode, AllocatorParams, WlsAllocator

    alloc = WlsAllocator(vehicle(), AllocatorParams(), 0.004)
    nominal = alloc.packed_params.copy()
    b_nominal = alloc.effectiveness(0.0)
    alloc.reset(np.array([0, 0, 0, 30.0, 10, 10, 10]))  # lift_1 was at full thrust
    alloc.set_failed_rotors({0})
    b = alloc.effectiveness(0.0)
    assert np.all(b[:, T1] == 0.0) and np.array_equal(b[:, T1 + 1:], b_nominal[:, T1 + 1:])
    assert alloc.u_max[T1] == 0.0
    # a hover's effort: the dead rotor gets nothing, even from a previous full-thrust command
    weight = vehicle().mass_kg * 9.80665
    for _ in range(200):
        u = alloc.solve(np.array([0.0, 0.0, 0.0, weight]), 0.0, AllocationMode.RW)
    assert u[T1] == 0.0
    # roll and pitch balance on three quad-X rotors zeroes the dead rotor's diagonal partner
    # (lift_2) and leaves the two others carrying the thrust, the yaw torque unbalanced
    assert u[T1 + 1] < 0.05 * weight
    assert_allclose(u[T1 + 2], u[T1 + 3], rtol=0.05)
    alloc.set_failed_rotors(())
    assert np.array_equal(alloc.packed_params, nominal)
    with pytest.raises(ValueError, match="0..3"):
        alloc.set_failed_rotors({4})


def _low_motor_loss(reallocate: bool) -> tuple[Run, RunLog, dict[str, Any]]:
    sc = config.load(ROOT / "configs/scenarios/fault_motor_hover.yaml", Scenario)
    sc = dataclasses.replace(sc, initial=dataclasses.replace(sc.initial, altitude_m=10.0),
                             duration_s=22.0)

    def tweak(run: Run) -> None:
        if not reallocate:  # the allocator is not told: it asks the dead rotor for more
            run.autopilot.allocator.set_failed_rotors = lambda rotors: None  # type: ignore[method-assign]

    return _fly(sc, tweak)


def test_lift_motor_loss_low_lands_on_three_rotors_with_the_rotor_out_of_the_allocation(
) -> None:
    run, log, section = _low_motor_loss(True)
    r = section["faults"][0]["reaction"]
    _, _, section_off = _low_motor_loss(False)
    r_off = section_off["faults"][0]["reaction"]
    print("motor loss at 10 m, rotor out of the allocation:", r)
    print("motor loss at 10 m, allocator not told:", r_off)
    fs = run.autopilot.failsafe
    assert [e["failsafe"] for e in fs.events] == [Failsafe.MOTOR_LAND.value]
    assert fs.events[0]["mode"] == "LAND"
    assert run.autopilot.allocator.failed_rotors == {0}
    assert np.all(log.column("throttle_1")[log.column("t_s") > fs.events[0]["t_s"] + 0.01] == 0)
    # a controlled descent instead of a fall: touchdown at about 1 m/s, not above 5
    assert r["touchdown_s"] is not None and r_off["touchdown_s"] is not None
    assert r["touchdown_vertical_speed_m_s"] < 2.0
    assert r_off["touchdown_vertical_speed_m_s"] > 4.0
    assert r["time_to_touchdown_s"] > 3.0 * r_off["time_to_touchdown_s"]


def _airspeed_fault_run(checks: bool) -> tuple[Run, RunLog, dict[str, Any]]:
    sc = config.load(ROOT / "configs/scenarios/fault_airspeed_fw.yaml", Scenario)

    def tweak(run: Run) -> None:
        fs = run.autopilot.failsafe
        fs.p = dataclasses.replace(fs.p, airspeed_checks=checks)

    return _fly(sc, tweak)


def test_airspeed_sensor_failure_in_fw_is_detected_and_flown_on_synthetic_airspeed() -> None:
    run, log, section = _airspeed_fault_run(checks=True)
    run_off, log_off, section_off = _airspeed_fault_run(checks=False)
    r, r_off = section["faults"][0]["reaction"], section_off["faults"][0]["reaction"]
    print("airspeed drift in FW:", r)
    print("airspeed drift in FW, no checks:", r_off)
    fs = run.autopilot.failsafe
    assert [e["failsafe"] for e in fs.events] == [Failsafe.AIRSPEED_INVALID.value]
    # the innovation integral: |V_a - V_g| - 5 m/s integrated past 10 m (a slow drift takes
    # seconds to exceed the 5 m/s gate, then 10 m more)
    assert r["failsafes"][0]["delay_s"] < 10.0
    assert not fs.airspeed_valid
    # without the check the pusher is throttled back on a reading that climbs: the vehicle
    # slows and, its pitch held, sinks; with it the synthetic airspeed (ground speed, calm
    # air) brings it back to cruise
    assert run_off.autopilot.failsafe.events == []
    assert r["altitude_lost_m"] < 15.0 and r_off["altitude_lost_m"] > 30.0
    t = log.column("t_s")
    late = t > t[-1] - 5.0
    assert_allclose(np.mean(log.column("airspeed_m_s")[late]), 21.0, atol=1.0)
    assert np.mean(log_off.column("airspeed_m_s")[late]) < 19.0


def test_gps_loss_in_hover_descends_and_lands_level() -> None:
    sc = config.load(ROOT / "configs/scenarios/fault_gps_hover.yaml", Scenario)
    run, log, section = _fly(sc)
    r = section["faults"][0]["reaction"]
    print("GPS loss in hover:", r)
    fs = run.autopilot.failsafe
    assert [e["failsafe"] for e in fs.events] == [Failsafe.POSITION_DESCEND.value]
    # the estimator's GPS timeout (1 s) plus COM_POS_FS_DELAY (1 s), within one GPS period
    assert_allclose(r["failsafes"][0]["delay_s"], 2.0, atol=0.15)
    assert r["touchdown_s"] is not None
    assert abs(r["touchdown_vertical_speed_m_s"]) < 1.0
    assert r["max_roll_deg"] < 5.0 and r["max_pitch_deg"] < 5.0
    north, east = log.column("north_m"), log.column("east_m")
    # calm air; without a position reference the tilt-estimate error (tenths of a degree)
    # makes it drift
    drift = math.hypot(north[-1], east[-1])
    print(f"GPS loss in hover: horizontal drift {drift:.1f} m")
    assert drift < 60.0


def test_gps_loss_in_fw_flies_on_wings_level_at_altitude() -> None:
    sc = config.load(ROOT / "configs/scenarios/fault_airspeed_fw.yaml", Scenario)
    sc = dataclasses.replace(sc, faults=(_spec("gps", "no_fix", start_s=5.0),))
    run, log, section = _fly(sc)
    r = section["faults"][0]["reaction"]
    print("GPS loss in FW:", r)
    assert [e["failsafe"] for e in run.autopilot.failsafe.events] == [
        Failsafe.POSITION_LOITER.value]
    t, alt = log.column("t_s"), log.column("altitude_m")
    after = t > r["failsafes"][0]["t_s"] + 5.0
    assert np.max(np.abs(alt[after] - r["altitude_at_start_m"])) < 5.0
    # wings level by the estimate; the true roll wanders with the tilt-estimate error
    assert np.max(np.abs(log.column("roll_deg")[after])) < 12.0
    assert run.autopilot.vtol_state == VtolState.FW
    assert N_ROTORS == 5


# --------------------------------------------------------------------------- link faults
class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _faulty_pair(**kw: Any) -> tuple[Any, Any, _Clock]:
    from hitl_bridge.bridge.link_faults import FaultyTransport, LinkFaultParams
    from hitl_bridge.mavlink.transport import memory_pair

    a, b = memory_pair(f"lf-{id(kw)}")
    clock = _Clock()
    return FaultyTransport(a, LinkFaultParams(**kw), clock=clock), b, clock


def test_link_delay_and_jitter_hold_frames_back_in_order() -> None:
    fa, b, clock = _faulty_pair(delay_ms=20.0, jitter_ms=10.0, seed=4)
    for i in range(50):
        fa.send(bytes([i]))
        clock.t += 0.001
    fa.recv(0.0)
    first = b.recv(0.0)
    # by 49 ms only the frames sent 20-30 ms earlier are out, in order
    assert list(first) == list(range(len(first))) and 10 <= len(first) <= 30
    clock.t += 0.1
    fa.recv(0.0)
    got = first + b.recv(0.0)
    assert list(got) == list(range(50))  # all of them, none reordered
    # received bytes are held back likewise
    b.send(b"xyz")
    assert fa.recv(0.0) == b""
    clock.t += 0.031
    assert fa.recv(0.0) == b"xyz"


def test_link_frame_loss_rate_and_count() -> None:
    fa, b, clock = _faulty_pair(loss=0.3, seed=7)
    for _ in range(2000):
        fa.send(b"\xfd" * 10)
    received = len(b.recv(0.0)) // 10
    assert fa.lost + received == 2000
    assert fa.counters.dropped == fa.lost
    assert abs(fa.lost - 600) < 4 * math.sqrt(2000 * 0.3 * 0.7)  # binomial, 4 sd


def test_link_faults_only_in_their_window() -> None:
    fa, b, clock = _faulty_pair(loss=1.0, start_s=1.0, end_s=2.0)
    fa.send(b"a")
    clock.t += 1.5
    fa.send(b"b")
    clock.t += 1.0
    fa.send(b"c")
    assert b.recv(0.0) == b"ac"


def test_sitl_faults_file_refuses_link_faults(tmp_path: Path) -> None:
    import argparse

    from hitl_bridge.experiments.commands import UsageError, _fault_file

    path = tmp_path / "f.yaml"
    path.write_text("kind: faults\nfaults:\n  - {target: pusher, type: lost, start_s: 3}\n"
                    "link: {delay_ms: 20}\n")
    p, _ = _hover_plant()
    with pytest.raises(UsageError, match="link faults apply to the real-time hitl link"):
        _fault_file(argparse.Namespace(faults=str(path)), p, link_ok=False)
    link = _fault_file(argparse.Namespace(faults=str(path)), p, link_ok=True)
    assert link is not None and link.delay_ms == 20.0
    assert p.faults is not None and p.faults.faults[0].spec.describe() == "pusher lost"
    path.write_text("kind: faults\nfaults:\n  - {target: pusher, type: lost, strat_s: 3}\n")
    with pytest.raises(UsageError, match=r"f.yaml: faults\[0\].strat_s"):
        _fault_file(argparse.Namespace(faults=str(path)), p, link_ok=True)


def test_fly_writes_the_faults_section(tmp_path: Path) -> None:
    import json

    from hitl_bridge.experiments.fly import fly

    sc = config.load(ROOT / "configs/scenarios/fault_motor_hover.yaml", Scenario)
    summary = fly(dataclasses.replace(sc, duration_s=6.0), tmp_path)  # through the HIL codec
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["faults"]["faults"][0]["target"] == "lift_1"
    assert written["faults"]["faults"][0]["started_s"] == 2.0
    assert written["faults"]["log"] == [{"t_s": 2.0, "event": "start", "fault": "lift_1 lost",
                                         "source": "scenario"}]
    fs = written["faults"]["failsafes"]
    assert [e["failsafe"] for e in fs] == [Failsafe.MOTOR_TRANSITION.value]
    assert summary["faults"]["faults"][0]["reaction"]["vtol_state_changes"][0]["state"] == \
        "TRANSITION_FW"
    # a run without faults has no section
    assert "faults" not in fly(dataclasses.replace(sc, duration_s=0.2, faults=()),
                               tmp_path / "none")


def _monitor_est(airspeed: float = 21.0) -> Any:
    from types import SimpleNamespace

    return SimpleNamespace(airspeed_m_s=airspeed, vel_ned_m_s=np.array([21.0, 0.0, 0.0]),
                           position_valid=True, pos_ned_m=np.array([0.0, 0.0, -150.0]),
                           euler_rad=np.zeros(3))


@pytest.mark.parametrize("case", ["stuck", "missing"])
def test_airspeed_check_detects_a_frozen_or_missing_pitot_in_fw(case: str) -> None:
    from hitl_bridge.autopilot.commander.failsafe import FailsafeMonitor, FailsafeParams
    from hitl_bridge.autopilot.guidance import NavCommand
    from hitl_bridge.core.measurements import AirspeedSample, SensorFrame

    dt = 0.004
    mon = FailsafeMonitor(FailsafeParams(), dt)
    cmd = NavCommand(vtol=VtolState.FW)
    rng = np.random.default_rng(1)
    fired_at = None
    for k in range(750):  # 3 s; the fault from 1 s
        t = k * dt
        frame = SensorFrame(round(t * 1e6))
        if k % 5 == 0:  # 50 Hz
            if t < 1.0:
                frame.airspeed = AirspeedSample(frame.time_us, 2.7 + 0.01 * rng.standard_normal())
            elif case == "stuck":
                frame.airspeed = AirspeedSample(frame.time_us, 2.75)
        est = _monitor_est()
        out = mon.step(t, est, frame, cmd, VtolState.FW, False, ActuatorInputs.zeros(), True)
        assert out is cmd  # the airspeed check changes the airspeed, not the command
        if not mon.airspeed_valid and fired_at is None:
            fired_at = t
            assert est.airspeed_m_s == 21.0  # synthetic: the ground speed
    assert fired_at is not None
    # stuck: the 50th repeat of the reading (1 s at 50 Hz); missing: more than 1 s without one
    assert_allclose(fired_at, 1.0 + (0.98 if case == "stuck" else 0.984), atol=0.025)
    assert [e["failsafe"] for e in mon.events] == [Failsafe.AIRSPEED_INVALID.value]


def test_airspeed_check_is_quiet_in_mc_and_on_a_good_sensor() -> None:
    from hitl_bridge.autopilot.commander.failsafe import FailsafeMonitor, FailsafeParams
    from hitl_bridge.autopilot.guidance import NavCommand
    from hitl_bridge.core.measurements import SensorFrame

    mon = FailsafeMonitor(FailsafeParams(), 0.004)
    cmd = NavCommand()
    for k in range(1000):  # 4 s hovering with no pitot reading at all: not checked in MC
        assert mon.step(k * 0.004, _monitor_est(0.0), SensorFrame(k * 4000), cmd, VtolState.MC,
                        False, ActuatorInputs.zeros(), True) is cmd
    assert mon.events == [] and mon.airspeed_valid
