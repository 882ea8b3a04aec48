"""Local NED <-> geodetic (WGS-84 latitude / longitude, altitude AMSL), the way PX4 does it.

PX4's MapProjection (azimuthal equidistant on a 6371 km sphere) about the mission's `[origin]`
(NED (0, 0, 0)), in double precision; PX4 source and defaults: docs/DEVNOTES.md "The plant as
PX4 SITL". Pure. Degrees where the name says `_deg`, radians otherwise; metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["EARTH_RADIUS_M", "SITL_HOME_LAT_DEG", "SITL_HOME_LON_DEG", "SITL_HOME_ALT_AMSL_M",
           "MapProjection", "of_origin", "sitl_home", "ned_to_global", "global_to_ned", "e7", "e7_round", "from_e7"]

EARTH_RADIUS_M = 6371000.0
"""PX4's CONSTANTS_RADIUS_OF_EARTH (src/lib/geo/geo.h), m."""

SITL_HOME_LAT_DEG = 47.397742
SITL_HOME_LON_DEG = 8.545594
SITL_HOME_ALT_AMSL_M = 488.0
"""PX4 SITL's default home (PX4_HOME_LAT / PX4_HOME_LON / PX4_HOME_ALT, Zurich Irchel)."""


@dataclass(frozen=True)
class MapProjection:
    """PX4's MapProjection about (lat0_deg, lon0_deg), plus the altitude of the local origin
    (alt0_amsl_m: NED z = 0). Build with `MapProjection.at(lat, lon, alt)`."""
    lat0_deg: float
    lon0_deg: float
    alt0_amsl_m: float
    lat0_rad: float
    lon0_rad: float
    sin_lat0: float
    cos_lat0: float

    @classmethod
    def at(cls, lat0_deg: float, lon0_deg: float, alt0_amsl_m: float = 0.0) -> "MapProjection":
        """MapProjection::initReference (geo.cpp): the reference point, its sine and cosine."""
        for name, v in (("lat0_deg", lat0_deg), ("lon0_deg", lon0_deg),
                        ("alt0_amsl_m", alt0_amsl_m)):
            if not math.isfinite(v):
                raise ValueError(f"{name}: expected a finite number, got {v!r}")
        if not -90.0 <= lat0_deg <= 90.0:
            raise ValueError(f"lat0_deg: expected -90..90, got {lat0_deg!r}")
        if not -180.0 <= lon0_deg <= 180.0:
            raise ValueError(f"lon0_deg: expected -180..180, got {lon0_deg!r}")
        la, lo = math.radians(lat0_deg), math.radians(lon0_deg)
        return cls(float(lat0_deg), float(lon0_deg), float(alt0_amsl_m), la, lo,
                   math.sin(la), math.cos(la))

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """MapProjection::project (geo.cpp): latitude / longitude -> local (north, east), m."""
        la, lo = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(la), math.cos(la)
        cos_d_lon = math.cos(lo - self.lon0_rad)
        arg = self.sin_lat0 * sin_lat + self.cos_lat0 * cos_lat * cos_d_lon
        c = math.acos(min(1.0, max(-1.0, arg)))
        k = c / math.sin(c) if abs(c) > 0.0 else 1.0
        north = k * (self.cos_lat0 * sin_lat - self.sin_lat0 * cos_lat * cos_d_lon) * EARTH_RADIUS_M
        east = k * cos_lat * math.sin(lo - self.lon0_rad) * EARTH_RADIUS_M
        return north, east

    def reproject(self, north_m: float, east_m: float) -> tuple[float, float]:
        """MapProjection::reproject (geo.cpp): local (north, east) m -> (lat_deg, lon_deg)."""
        x = north_m / EARTH_RADIUS_M
        y = east_m / EARTH_RADIUS_M
        c = math.sqrt(x * x + y * y)
        if not abs(c) > 0.0:
            return self.lat0_deg, self.lon0_deg
        sin_c, cos_c = math.sin(c), math.cos(c)
        arg = cos_c * self.sin_lat0 + (x * sin_c * self.cos_lat0) / c
        lat = math.asin(min(1.0, max(-1.0, arg)))
        lon = self.lon0_rad + math.atan2(y * sin_c,
                                         c * self.cos_lat0 * cos_c - x * self.sin_lat0 * sin_c)
        return math.degrees(lat), math.degrees(lon)

    def to_global(self, ned_m) -> tuple[float, float, float]:
        """Local NED (m) -> (lat_deg, lon_deg, alt_amsl_m); altitude = origin altitude - z."""
        lat, lon = self.reproject(ned_m[0], ned_m[1])
        return lat, lon, self.alt0_amsl_m - ned_m[2]

    def to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) -> local NED (m)."""
        n, e = self.project(lat_deg, lon_deg)
        return n, e, self.alt0_amsl_m - alt_amsl_m


def of_origin(origin) -> MapProjection:
    """The projection about a mission's `[origin]` (mission.model.Origin, or anything with
    lat_deg, lon_deg, alt_amsl_m)."""
    return MapProjection.at(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)


def sitl_home() -> MapProjection:
    """The projection about PX4 SITL's default home."""
    return MapProjection.at(SITL_HOME_LAT_DEG, SITL_HOME_LON_DEG, SITL_HOME_ALT_AMSL_M)


def ned_to_global(origin: MapProjection, ned_m) -> tuple[float, float, float]:
    """Local NED (m) about `origin` -> (lat_deg, lon_deg, alt_amsl_m)."""
    return origin.to_global(ned_m)


def global_to_ned(origin: MapProjection, lat_deg: float, lon_deg: float,
                  alt_amsl_m: float) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_amsl_m) -> local NED (m) about `origin`."""
    return origin.to_ned(lat_deg, lon_deg, alt_amsl_m)


def e7(deg: float) -> int:
    """Degrees -> MAVLink's int32 degE7 as GLOBAL_POSITION_INT and HOME_POSITION carry it: PX4
    assigns `lat * 1e7` to the int32 field (streams/GLOBAL_POSITION_INT.hpp, HOME_POSITION.hpp),
    which truncates toward zero."""
    return int(deg * 1e7)


def e7_round(deg: float) -> int:
    """Degrees -> int32 degE7 rounded half away from zero, as GPS_RAW_INT carries it
    (streams/GPS_RAW_INT.hpp: round(latitude_deg * 1e7))."""
    x = deg * 1e7
    return int(math.floor(x + 0.5)) if x >= 0 else -int(math.floor(-x + 0.5))


def from_e7(v: int) -> float:
    """MAVLink's int32 degE7 -> degrees."""
    return v * 1e-7
