"""Units at the edges. SI inside; these factors convert to and from what the crew saw.

Every conversion in lemsim goes through this module: multiply a value in the named unit by
the factor to get SI (``altitude_m = altitude_ft * FT``), divide to go back.
"""

from __future__ import annotations

import math

FT = 0.3048                     # m per international foot
NMI = 1852.0                    # m per nautical mile
LB = 0.45359237                 # kg per pound mass
G0 = 9.80665                    # m/s^2, standard gravity (Isp in seconds -> exhaust velocity)
LBF = LB * G0                   # N per pound force
DEG = math.pi / 180.0           # rad per degree
ARCSEC = DEG / 3600.0           # rad per arcsecond
HOUR = 3600.0                   # s per hour
MERU = 1.0e-3 * 15.0 * DEG / HOUR   # rad/s per milli-earth-rate-unit (0.015 deg/hr)
MICRO_G = 1.0e-6 * G0           # m/s^2 per micro-g



#: The unit each name suffix spells (``altitude_rate_mps`` -> m/s), longest suffix first, written
#: as the telemetry registry writes units. Summary fields, parameter paths and channels share it.
NAME_SUFFIX_UNITS = (
    ("_vrms_per_radps", "V rms s/rad"), ("_mps2_per_degf", "m/s^2/degF"), ("_per_mps2", "s^2/m"),
    ("_m_per_rad", "m/rad"), ("_per_rad", "1/rad"), ("_per_km2", "1/km^2"), ("_degf_per_s", "degF/s"),
    ("_per_s2", "1/s^2"), ("_per_s", "1/s"), ("_mps_per_rts", "m/s/sqrt(s)"),
    ("_rad_per_rts", "rad/sqrt(s)"), ("_meru_per_g2", "meru/g^2"), ("_meru_per_g", "meru/g"),
    ("_meru_per_degf", "meru/degF"), ("_m3ps2", "m^3/s^2"), ("_mps2", "m/s^2"), ("_mps", "m/s"),
    ("_radps2", "rad/s^2"), ("_radps", "rad/s"), ("_degps", "deg/s"), ("_rad", "rad"), ("_deg", "deg"),
    ("_arcsec", "arcsec"), ("_meru", "meru"), ("_degf", "degF"), ("_kgm2", "kg m^2"), ("_kg", "kg"),
    ("_km", "km"), ("_nmi", "nmi"), ("_ft", "ft"), ("_fps", "ft/s"), ("_m", "m"), ("_s", "s"), ("_hz", "Hz"),
    ("_nm", "N m"), ("_n", "N"), ("_vrms", "V rms"), ("_counts", "count"),
)


def unit_of_name(name: str) -> str:
    """The unit a name's suffix spells (empty when it carries none: numbers, switches)."""
    for suffix, unit in NAME_SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return ""
