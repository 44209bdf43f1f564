"""International Standard Atmosphere (ISO 2533 / ICAO), troposphere and lower stratosphere.

Pure functions of altitude, compiled with numba so the plant kernel can call them.
"""

from __future__ import annotations

import math

from numba import njit

from hitl_bridge.core.constants import G0_M_S2

R_AIR_J_KG_K = 287.05287
T0_K = 288.15
P0_PA = 101325.0
LAPSE_K_M = -0.0065  # troposphere, up to 11 km geopotential
TROPOPAUSE_M = 11000.0
EARTH_RADIUS_M = 6356766.0  # ISA's radius for geopotential altitude


@njit(cache=True)
def isa(alt_msl_m: float, temperature_offset_k: float = 0.0) -> tuple[float, float, float]:
    """(temperature K, pressure Pa, density kg/m^3) at geometric altitude ``alt_msl_m``.

    ``temperature_offset_k`` shifts the temperature profile (hot/cold day) while pressure
    follows the standard profile, as aviation's "ISA+dT" does.
    """
    h = EARTH_RADIUS_M * alt_msl_m / (EARTH_RADIUS_M + alt_msl_m)  # geopotential
    if h <= TROPOPAUSE_M:
        t_std = T0_K + LAPSE_K_M * h
        p = P0_PA * (t_std / T0_K) ** (-G0_M_S2 / (LAPSE_K_M * R_AIR_J_KG_K))
    else:
        t11 = T0_K + LAPSE_K_M * TROPOPAUSE_M
        p11 = P0_PA * (t11 / T0_K) ** (-G0_M_S2 / (LAPSE_K_M * R_AIR_J_KG_K))
        t_std = t11
        p = p11 * math.exp(-G0_M_S2 * (h - TROPOPAUSE_M) / (R_AIR_J_KG_K * t11))
    t = t_std + temperature_offset_k
    rho = p / (R_AIR_J_KG_K * t)
    return t, p, rho


@njit(cache=True)
def pressure_altitude_m(pressure_pa: float) -> float:
    """ISA (troposphere) geopotential altitude of a static pressure, the baro altimeter."""
    ratio: float = (pressure_pa / P0_PA) ** (-LAPSE_K_M * R_AIR_J_KG_K / G0_M_S2)
    return (T0_K / LAPSE_K_M) * (ratio - 1.0)
