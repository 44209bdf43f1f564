"""Physical constants used on both sides of the wire, defined once (SI units, in the names)."""

from __future__ import annotations

from typing import Final

#: standard gravity, m/s^2 (ISO 80000-3; the value ISA, PX4's CONSTANTS_ONE_G and MAVLink's
#: milli-g fields use)
G0_M_S2: Final = 9.80665

#: ISA sea-level air density, kg/m^3: indicated airspeed = true airspeed * sqrt(rho / RHO0)
RHO0_KG_M3: Final = 1.225
