"""Output channel map: PX4 controls[16] <-> plant inputs, scaling, reversal, bad-value policy."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hitl_bridge.core import config
from hitl_bridge.core.measurements import ActuatorInputs
from hitl_bridge.core.outputs import ChannelMap, OutputMapConfig
from hitl_bridge.core.params import VehicleParams

ROOT = Path(__file__).resolve().parents[2]
MAP_FILE = ROOT / "configs/outputs/standard_vtol.yaml"
VEHICLE = config.load(ROOT / "configs/vehicles/dual_system_hybrid.yaml", VehicleParams)
MAX_DEF_RAD = math.radians(VEHICLE.surfaces.aileron.max_deflection_deg)  # all surfaces alike


def channel_map() -> ChannelMap:
    return ChannelMap(config.load(MAP_FILE, OutputMapConfig), VEHICLE)


def test_standard_vtol_map_order_and_scaling() -> None:
    cm = channel_map()
    c = np.zeros(16)
    c[:5] = [0.1, 0.2, 0.3, 0.4, 0.5]
    c[5:8] = [1.0, -0.5, 0.25]
    c[8:] = 0.9  # unmapped channels do not reach the plant
    v = cm.decode_actuators(c, armed=True).values
    # exact up to one multiplication by radians(20); the ruddervators are reversed (PX4 counts
    # trailing edge up as positive, the plant trailing edge down)
    assert_allclose(v, [0.1, 0.2, 0.3, 0.4, 0.5, MAX_DEF_RAD, 0.5 * MAX_DEF_RAD,
                        -0.25 * MAX_DEF_RAD], rtol=1e-15)
    assert cm.counters.clamped == 0 and cm.counters.nonfinite == 0


def test_disarmed_gives_zero_inputs() -> None:
    v = channel_map().decode_actuators(np.full(16, 0.7), armed=False).values
    assert_allclose(v, np.zeros(8), atol=0)


def test_out_of_range_is_clamped_and_counted() -> None:
    cm = channel_map()
    c = np.zeros(16)
    c[0], c[4], c[6] = 1.5, -0.2, -3.0
    v = cm.decode_actuators(c, armed=True).values
    assert (v[0], v[4]) == (1.0, 0.0)
    assert_allclose(v[6], MAX_DEF_RAD, rtol=1e-15)  # reversed channel
    assert cm.counters.clamped == 3
    assert cm.counters.clamped_by_control[0] == cm.counters.clamped_by_control[6] == 1


def test_nan_and_inf_hold_the_last_valid_value() -> None:
    cm = channel_map()
    c = np.zeros(16)
    c[1], c[5] = 0.6, 0.5
    cm.decode_actuators(c, armed=True)
    c[1], c[5] = math.nan, math.inf
    v = cm.decode_actuators(c, armed=True).values
    assert v[1] == 0.6
    assert_allclose(v[5], 0.5 * MAX_DEF_RAD, rtol=1e-15)
    assert np.isfinite(v).all()
    assert cm.counters.nonfinite == 2 and cm.counters.nonfinite_by_control[1] == 1
    # before any valid value the hold is 0
    fresh = channel_map()
    assert fresh.decode_actuators(np.full(16, math.nan), armed=True).values.tolist() == [0.0] * 8
    assert fresh.counters.nonfinite == 8


def test_bad_value_is_logged_once(caplog: pytest.LogCaptureFixture) -> None:
    cm = channel_map()
    c = np.zeros(16)
    c[2] = 2.0
    for _ in range(5):
        cm.decode_actuators(c, armed=True)
    assert cm.counters.clamped == 5
    assert sum("controls[2]" in r.getMessage() for r in caplog.records) == 1


def test_encode_is_the_inverse_of_decode() -> None:
    cm = channel_map()
    inputs = ActuatorInputs(np.array([0.0, 0.25, 0.5, 1.0, 0.75, -0.3, 0.1, 0.2]))
    controls = cm.encode_actuators(inputs)
    assert controls.shape == (16,) and (controls[8:] == 0).all()
    assert_allclose(cm.decode_actuators(controls, armed=True).values, inputs.values, rtol=1e-14)
    with pytest.raises(ValueError, match="aileron"):
        cm.encode_actuators(ActuatorInputs(np.array([0, 0, 0, 0, 0, 1.2 * MAX_DEF_RAD, 0, 0.0])))


def test_reversal_and_explicit_deflection() -> None:
    cfg = config.load(MAP_FILE, OutputMapConfig)
    chans = list(cfg.channels)
    chans[5] = dataclasses.replace(chans[5], reversed=True, max_deflection_deg=30.0)
    cm = ChannelMap(dataclasses.replace(cfg, channels=tuple(chans)), VEHICLE)
    c = np.zeros(16)
    c[5] = 0.5
    assert_allclose(cm.decode_actuators(c, armed=True).values[5], -0.5 * math.radians(30.0),
                    rtol=1e-15)


@pytest.mark.parametrize("edit,key", [
    ({"control": 5, "actuator": "lift_1", "input": "motor"}, "channels"),  # lift_1 twice
    ({"control": 9, "actuator": "aileron", "input": "motor"}, "input"),
    ({"control": 16, "actuator": "aileron", "input": "servo"}, "control"),
])
def test_bad_maps_are_config_errors(edit: dict[str, object], key: str) -> None:
    data = {"name": "x", "channels": [
        {"control": i, "actuator": n, "input": "motor"}
        for i, n in enumerate(["lift_1", "lift_2", "lift_3", "lift_4", "pusher"])
    ] + [{"control": 5, "actuator": "aileron", "input": "servo"},
         {"control": 6, "actuator": "ruddervator_right", "input": "servo"},
         {"control": 7, "actuator": "ruddervator_left", "input": "servo"}]}
    assert isinstance(config.from_dict(OutputMapConfig, data), OutputMapConfig)
    data["channels"][5] = edit  # type: ignore[index]
    with pytest.raises(config.ConfigError, match=key):
        config.from_dict(OutputMapConfig, data)
