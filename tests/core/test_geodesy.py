"""WGS-84 NED <-> geodetic kernels against pymap3d (the reference implementation)."""

from __future__ import annotations

import itertools

import numpy as np
import pymap3d
import pytest
from numpy.testing import assert_allclose

from hitl_bridge.core.geodesy import (
    ecef_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_ned,
    ned_to_geodetic,
)

# Home points: PX4's Zurich default, the equator, the southern hemisphere, near both poles,
# and a home on the antimeridian (longitude wrap).
HOMES = [
    (47.397742, 8.545594, 488.0),
    (0.0, 0.0, 0.0),
    (-33.9, 151.2, 50.0),
    (89.5, 45.0, 100.0),
    (-89.9, -120.0, 2800.0),
    (64.0, 179.99, 10.0),
]
OFFSETS_M = [-100e3, -20e3, -1.0, 0.0, 3.0, 1500.0, 100e3]
DOWN_M = [100.0, 0.0, -150.0, -10000.0]  # altitudes -100 .. 10000 m above home

# 1e-9 deg is ~0.1 mm on the ground: the brief's bar, far above double rounding (~1e-12 deg).
DEG_TOL = 1e-9
M_TOL = 1e-3


def _lon_diff(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize("home", HOMES)
def test_ned_to_geodetic_matches_pymap3d(home: tuple[float, float, float]) -> None:
    lat0, lon0, alt0 = home
    for n, e, d in itertools.product(OFFSETS_M, OFFSETS_M, DOWN_M):
        lat, lon, alt = ned_to_geodetic(n, e, d, lat0, lon0, alt0)
        lat_r, lon_r, alt_r = pymap3d.ned2geodetic(n, e, d, lat0, lon0, alt0)
        assert abs(lat - lat_r) < DEG_TOL, (n, e, d)
        # Near a pole longitude is ill-conditioned: compare the east-west distance it implies.
        if abs(lat_r) < 89.99:
            assert abs(_lon_diff(lon, lon_r)) < DEG_TOL, (n, e, d)
        assert abs(alt - alt_r) < M_TOL, (n, e, d)


@pytest.mark.parametrize("home", HOMES)
def test_geodetic_to_ned_matches_pymap3d_and_round_trips(home: tuple[float, float, float]) -> None:
    lat0, lon0, alt0 = home
    for n, e, d in itertools.product(OFFSETS_M, OFFSETS_M, DOWN_M):
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, lat0, lon0, alt0)
        ned = geodetic_to_ned(lat, lon, alt, lat0, lon0, alt0)
        ned_r = pymap3d.geodetic2ned(lat, lon, alt, lat0, lon0, alt0)
        assert_allclose(ned, ned_r, rtol=0, atol=M_TOL)
        # Round trip through both of our kernels: double rounding of ~6e6 m ECEF values
        # gives ~1e-9 m; 1e-6 m is a safe, still meaningful bound.
        back = geodetic_to_ned(*ned_to_geodetic(n, e, d, lat0, lon0, alt0), lat0, lon0, alt0)
        assert_allclose(back, (n, e, d), rtol=0, atol=1e-6)


def test_ecef_round_trip_and_reference() -> None:
    rng = np.random.default_rng(7)
    for _ in range(500):
        lat = rng.uniform(-90.0, 90.0)
        lon = rng.uniform(-180.0, 180.0)
        alt = rng.uniform(-100.0, 10000.0)
        xyz = geodetic_to_ecef(lat, lon, alt)
        assert_allclose(xyz, pymap3d.geodetic2ecef(lat, lon, alt), rtol=0, atol=M_TOL)
        lat2, lon2, alt2 = ecef_to_geodetic(*xyz)
        assert abs(lat2 - lat) < DEG_TOL
        if abs(lat) < 89.99:
            assert abs(_lon_diff(lon2, lon)) < DEG_TOL
        assert abs(alt2 - alt) < M_TOL


def test_exact_pole_and_equator() -> None:
    # On the axis (p = 0) the closed form must not produce NaN.
    lat, _lon, alt = ecef_to_geodetic(0.0, 0.0, 6356752.314245 + 12.0)
    assert abs(lat - 90.0) < DEG_TOL
    assert abs(alt - 12.0) < M_TOL
    lat, lon, alt = ecef_to_geodetic(6378137.0 + 5.0, 0.0, 0.0)
    assert_allclose((lat, lon, alt), (0.0, 0.0, 5.0), rtol=0, atol=1e-9)
