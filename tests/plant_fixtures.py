"""Shared loaders for the plant tests (not a test module)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hitl_bridge.core import config
from hitl_bridge.core.params import SimParams, VehicleParams
from hitl_bridge.sim.plant import NoSensors, Plant, StillAir

ROOT = Path(__file__).resolve().parents[1]


def vehicle() -> VehicleParams:
    return config.load(ROOT / "configs/vehicles/dual_system_hybrid.yaml", VehicleParams)


def sim() -> SimParams:
    return config.load(ROOT / "configs/sim/default.yaml", SimParams)


def plant(seed: int = 0, substeps: int = 1) -> Plant:
    """A plant in calm air without sensors: the dynamics alone."""
    return Plant(vehicle(), sim(), np.random.default_rng(seed), substeps=substeps,
                 wind_model=StillAir(), sensor_suite=NoSensors())
