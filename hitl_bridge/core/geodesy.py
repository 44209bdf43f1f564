"""WGS-84 conversions between a local NED frame at home and geodetic coordinates, through ECEF.

Why hand-written: ``pymap3d.ned2geodetic`` costs about 130 µs a call here (Python-level
ellipsoid objects and argument checks), and ground truth and GPS fixes are needed at
200-250 Hz inside the physics loop. These numba kernels are exact closed forms (no
linearisation, no flat-earth approximation) and take well under a microsecond; pymap3d is their
reference in ``tests/core/test_geodesy.py`` (agreement to 1e-9 deg and 1 mm).

* geodetic -> ECEF: the standard closed form with the prime-vertical radius N(lat).
* ECEF -> geodetic: Heikkinen's closed form (Zhu 1993 / Heikkinen 1982, as written in
  "Geographic coordinate conversion"), exact in exact arithmetic, with ``atan2`` so that it
  stays regular at the poles (p -> 0) and guards against tiny negative square-root arguments.
* ECEF offsets <-> NED by the rotation of the home point's geodetic latitude and longitude.

Altitudes are heights above the WGS-84 ellipsoid; the project treats home ``alt_msl_m`` as such
(no geoid model), so "MSL" here means "ellipsoidal" - consistent in both directions.
"""

from __future__ import annotations

import math

from numba import njit

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
WGS84_EP2 = (WGS84_A_M**2 - WGS84_B_M**2) / WGS84_B_M**2  # second eccentricity squared

_DEG = math.pi / 180.0


@njit(cache=True)
def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """ECEF (x, y, z) in metres of a WGS-84 geodetic point (degrees, ellipsoidal height m)."""
    lat = lat_deg * _DEG
    lon = lon_deg * _DEG
    s = math.sin(lat)
    c = math.cos(lat)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
    return ((n + alt_m) * c * math.cos(lon), (n + alt_m) * c * math.sin(lon),
            (n * (1.0 - WGS84_E2) + alt_m) * s)


@njit(cache=True)
def ecef_to_geodetic(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """WGS-84 (lat deg, lon deg in (-180, 180], ellipsoidal height m) of an ECEF point (m).

    Heikkinen's exact closed form. Valid for points not within ~40 km of the Earth's centre
    (where the closed form has its known singularity); everything a vehicle reaches is fine.
    """
    a = WGS84_A_M
    b = WGS84_B_M
    e2 = WGS84_E2
    z2 = z_m * z_m
    p2 = x_m * x_m + y_m * y_m
    p = math.sqrt(p2)
    f = 54.0 * b * b * z2
    g = p2 + (1.0 - e2) * z2 - e2 * (a * a - b * b)
    c = e2 * e2 * f * p2 / (g * g * g)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** (1.0 / 3.0)
    k = s + 1.0 + 1.0 / s
    pp = f / (3.0 * k * k * g * g)
    q = math.sqrt(1.0 + 2.0 * e2 * e2 * pp)
    arg = 0.5 * a * a * (1.0 + 1.0 / q) - pp * (1.0 - e2) * z2 / (q * (1.0 + q)) - 0.5 * pp * p2
    r0 = -(pp * e2 * p) / (1.0 + q) + math.sqrt(max(arg, 0.0))
    t = p - e2 * r0
    u = math.sqrt(t * t + z2)
    v = math.sqrt(t * t + (1.0 - e2) * z2)
    z0 = b * b * z_m / (a * v)
    alt = u * (1.0 - b * b / (a * v))
    lat = math.atan2(z_m + WGS84_EP2 * z0, p)
    lon = math.atan2(y_m, x_m)
    return lat / _DEG, lon / _DEG, alt


@njit(cache=True)
def _ned_basis(lat0_deg: float, lon0_deg: float) -> tuple[float, float, float, float]:
    """(sin lat0, cos lat0, sin lon0, cos lon0): the NED frame's orientation in ECEF."""
    lat0 = lat0_deg * _DEG
    lon0 = lon0_deg * _DEG
    return math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)


@njit(cache=True)
def ned_to_geodetic(
    n_m: float, e_m: float, d_m: float, lat0_deg: float, lon0_deg: float, alt0_m: float
) -> tuple[float, float, float]:
    """(lat deg, lon deg, ellipsoidal alt m) of a point ``(n, e, d)`` metres in the NED frame
    whose origin is the geodetic point (lat0_deg, lon0_deg, alt0_m)."""
    x0, y0, z0 = geodetic_to_ecef(lat0_deg, lon0_deg, alt0_m)
    sl, cl, so, co = _ned_basis(lat0_deg, lon0_deg)
    # R_ecef_ned columns: north, east, down unit vectors in ECEF
    dx = -sl * co * n_m - so * e_m - cl * co * d_m
    dy = -sl * so * n_m + co * e_m - cl * so * d_m
    dz = cl * n_m - sl * d_m
    return ecef_to_geodetic(x0 + dx, y0 + dy, z0 + dz)


@njit(cache=True)
def geodetic_to_ned(
    lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float, lon0_deg: float, alt0_m: float
) -> tuple[float, float, float]:
    """(n, e, d) metres of a geodetic point in the NED frame at (lat0_deg, lon0_deg, alt0_m)."""
    x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
    x0, y0, z0 = geodetic_to_ecef(lat0_deg, lon0_deg, alt0_m)
    dx = x - x0
    dy = y - y0
    dz = z - z0
    sl, cl, so, co = _ned_basis(lat0_deg, lon0_deg)
    n = -sl * co * dx - sl * so * dy + cl * dz
    e = -so * dx + co * dy
    d = -cl * co * dx - cl * so * dy - sl * dz
    return n, e, d
