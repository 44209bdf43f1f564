"""Non-finite measurements never produce a non-finite command (issue 3): the estimator rejects
and counts bad samples; whatever still gets through is held at the last valid command, counted
and reported once."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from hitl_bridge.experiments.runner import build
from hitl_bridge.experiments.scenario import load_scenario


def _hover(estimator: str):  # type: ignore[no-untyped-def]
    sc = load_scenario("configs/scenarios/step_rw_clean.yaml")
    return build(dataclasses.replace(sc, estimator=estimator))  # type: ignore[arg-type]


def test_nan_sensor_samples_are_rejected_and_the_vehicle_keeps_hovering() -> None:
    run = _hover("sensors")
    plant, ap = run.plant, run.autopilot
    rng = np.random.default_rng(3)
    n_bad = 0
    for k in range(250 * 6):
        frame = plant.sample_sensors()
        if k >= 250 and rng.random() < 0.1 and frame.imu is not None:
            frame.imu.gyro_frd_rad_s[int(rng.integers(3))] = np.nan
            n_bad += 1
        if k >= 250 and frame.baro is not None and rng.random() < 0.3:
            frame.baro.pressure_hpa = np.inf
            n_bad += 1
        u = ap.step(plant.time_us, frame, None)
        assert np.all(np.isfinite(u.values))
        plant.step(u)
    # every poisoned sample was refused by the estimator, none reached the command
    assert ap.estimator is not None and ap.estimator.rejected_samples == n_bad
    # still hovering upright at 150 m (10 % of the IMU samples lost over 5 s)
    truth = plant.truth()
    assert abs(-truth.pos_ned_m[2] - 150.0) < 2.0
    assert np.all(np.abs(np.degrees(plant.euler_rad()[:2])) < 5.0)


def test_a_refused_state_holds_the_last_command_counts_and_says_so_once(
        caplog: pytest.LogCaptureFixture) -> None:
    run = _hover("ideal")
    plant, ap = run.plant, run.autopilot
    for _ in range(50):
        frame = plant.sample_sensors()
        plant.step(ap.step(plant.time_us, frame, plant.truth()))
    last = ap.last_inputs.values.copy()
    caplog.set_level(logging.WARNING)
    for _ in range(5):
        frame = plant.sample_sensors()
        omega = plant.truth().omega_frd_rad_s.copy()
        omega[0] = np.nan  # the ideal estimator passes the state through unchecked
        truth = dataclasses.replace(plant.truth(), omega_frd_rad_s=omega)
        u = ap.step(plant.time_us, frame, truth)
        np.testing.assert_array_equal(u.values, last)
    assert ap.invalid_steps == 5
    assert sum("holding the last valid command" in r.getMessage() for r in caplog.records) == 1
