"""The Earth's magnetic field at a place as PX4 looks it up (its World Magnetic Model tables).

PX4 checks the magnetometer against src/lib/world_magnetic_model/ (geo_mag_declination.cpp,
geo_magnetic_tables.hpp): WMM-2020 evaluated at the decimal year 2024.41257 on a 10-degree
latitude / longitude grid at sea level, bilinearly interpolated (`get_table_data`). This module
evaluates the same model (NOAA's WMM-2020 coefficients, shipped by the `pygeomag` package) at the
same date on the same grid corners and interpolates them the same way, so the field the plant
feeds PX4 agrees with the declination, inclination and strength PX4 expects at the mission's
[origin]. Measured against PX4's table (main of 2026-03): every grid point from -80 to 80 deg of
latitude within 0.0028 deg (declination), 0.0014 deg (inclination) and 1.05 nT (strength), half
PX4's int16 quantization step. Pure (no I/O besides pygeomag reading its coefficient file once).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

__all__ = ["PX4_WMM_MODEL", "PX4_WMM_DATE_YEAR", "SAMPLING_RES_DEG", "MagField", "px4_wmm_field",
           "field_ned_gauss", "bilinear"]

PX4_WMM_MODEL = "WMM-2020"
"""The model of PX4's generated tables (geo_magnetic_tables.hpp, "Model: WMM-2020")."""
PX4_WMM_DATE_YEAR = 2024.41257
"""The date of PX4's generated tables (decimal year, "Date: 2024.41257")."""
SAMPLING_RES_DEG = 10.0
"""PX4's SAMPLING_RES: grid spacing, deg (latitude -90..90, longitude -180..180)."""
_MIN_LAT, _MAX_LAT, _MIN_LON, _MAX_LON = -90.0, 90.0, -180.0, 180.0


class MagField(NamedTuple):
    """The field at a place: declination deg (+ east of true north), inclination deg (+ downward,
    NED z), strength gauss."""
    declination_deg: float
    inclination_deg: float
    strength_gauss: float


def field_ned_gauss(f: MagField) -> tuple[float, float, float]:
    """The field vector in world NED, gauss: strength (cos I cos D, cos I sin D, sin I), as PX4's
    SensorMagSim builds it (Dcmf(Eulerf(0, -I, D)) * (strength, 0, 0))."""
    d, i = math.radians(f.declination_deg), math.radians(f.inclination_deg)
    s = f.strength_gauss
    return (s * math.cos(i) * math.cos(d), s * math.cos(i) * math.sin(d), s * math.sin(i))


def _lookup_index(val: float, lo: float, hi: float) -> tuple[float, int]:
    """get_lookup_table_index: val clamped to [lo, hi - SAMPLING_RES], its grid index."""
    val = min(max(val, lo), hi - SAMPLING_RES_DEG)
    return val, int((-lo + val) / SAMPLING_RES_DEG)


def bilinear(lat_deg: float, lon_deg: float, corner) -> float:
    """PX4's get_table_data on a function corner(lat_index, lon_index) -> value of the grid
    point (lat -90 + 10 i, lon -180 + 10 j): clamp, wrap, round down, bilinear interpolation."""
    lat = min(max(lat_deg, _MIN_LAT), _MAX_LAT)
    lon = lon_deg
    if lon > _MAX_LON:
        lon -= 360.0
    if lon < _MIN_LON:
        lon += 360.0
    min_lat = math.floor(lat / SAMPLING_RES_DEG) * SAMPLING_RES_DEG
    min_lon = math.floor(lon / SAMPLING_RES_DEG) * SAMPLING_RES_DEG
    min_lat, i = _lookup_index(min_lat, _MIN_LAT, _MAX_LAT)
    min_lon, j = _lookup_index(min_lon, _MIN_LON, _MAX_LON)
    sw = corner(i, j)
    se = corner(i, j + 1)
    ne = corner(i + 1, j + 1)
    nw = corner(i + 1, j)
    lat_scale = min(max((lat - min_lat) / SAMPLING_RES_DEG, 0.0), 1.0)
    lon_scale = min(max((lon - min_lon) / SAMPLING_RES_DEG, 0.0), 1.0)
    lo = lon_scale * (se - sw) + sw
    hi = lon_scale * (ne - nw) + nw
    return lat_scale * (hi - lo) + lo


@lru_cache(maxsize=64)
def _wmm_grid_point(i: int, j: int) -> tuple[float, float, float]:
    """WMM-2020 at PX4's table date on grid point (i, j), sea level: (D deg, I deg, F nT)."""
    r = _geomag().calculate(glat=_MIN_LAT + SAMPLING_RES_DEG * i,
                            glon=_MIN_LON + SAMPLING_RES_DEG * j,
                            alt=0.0, time=PX4_WMM_DATE_YEAR, allow_date_outside_lifespan=True)
    return float(r.d), float(r.i), float(r.f)


@lru_cache(maxsize=1)
def _geomag():
    from pygeomag import GeoMag

    return GeoMag(coefficients_file="wmm/WMM_2020.COF")


def px4_wmm_field(lat_deg: float, lon_deg: float) -> MagField:
    """The field PX4's World Magnetic Model lookup gives at (lat_deg, lon_deg): declination and
    inclination deg, strength gauss (get_mag_declination_degrees, get_mag_inclination_degrees,
    get_mag_strength_gauss)."""
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
        raise ValueError(f"px4_wmm_field: expected a finite latitude and longitude, got "
                         f"{lat_deg!r}, {lon_deg!r}")
    d = bilinear(lat_deg, lon_deg, lambda i, j: _wmm_grid_point(i, j)[0])
    inc = bilinear(lat_deg, lon_deg, lambda i, j: _wmm_grid_point(i, j)[1])
    f_nt = bilinear(lat_deg, lon_deg, lambda i, j: _wmm_grid_point(i, j)[2])
    return MagField(d, inc, f_nt * 1e-5)          # 1 gauss = 1e5 nT
