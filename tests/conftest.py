"""Shared fixtures of the test suite (one folder per package of hitl_bridge).

This file's folder is put on ``sys.path`` by pytest, so the helper modules beside it
(``plant_fixtures``, ``net_helpers``, ``gcs_session``, ``point_mass_double``) import by name
from every test folder.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hitl_bridge.core import config
from hitl_bridge.core.params import SimParams, VehicleParams
from hitl_bridge.core.paths import DEFAULT_SIM, DEFAULT_VEHICLE, REPO_ROOT, resolve_config


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root (configs/, scripts/, docs/)."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def vehicle() -> VehicleParams:
    """The shipped vehicle (frozen: one load serves every test)."""
    return config.load(resolve_config(DEFAULT_VEHICLE), VehicleParams)


@pytest.fixture(scope="session")
def sim() -> SimParams:
    """The shipped simulation settings (frozen)."""
    return config.load(resolve_config(DEFAULT_SIM), SimParams)
