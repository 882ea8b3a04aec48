"""mission.geo: PX4's azimuthal equidistant projection (src/lib/geo/geo.cpp MapProjection)
against hand values and an independent formula (the great-circle destination point: a point
at distance d and bearing b from the centre of an azimuthal equidistant projection is exactly
that destination)."""

import math

import pytest

from mission import geo
from mission.model import Mission, MissionError, parse_mission

R = 6371000.0
LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0


def destination(lat0_deg, lon0_deg, bearing_rad, dist_m):
    """Great-circle destination point (spherical trigonometry, written out here)."""
    p1, l1 = math.radians(lat0_deg), math.radians(lon0_deg)
    d = dist_m / R
    p2 = math.asin(math.sin(p1) * math.cos(d) + math.cos(p1) * math.sin(d) * math.cos(bearing_rad))
    l2 = l1 + math.atan2(math.sin(bearing_rad) * math.sin(d) * math.cos(p1),
                         math.cos(d) - math.sin(p1) * math.sin(p2))
    return math.degrees(p2), math.degrees(l2)


def test_default_origin_is_px4_sitl_home():
    o = Mission().origin
    assert (o.lat_deg, o.lon_deg, o.alt_amsl_m) == (LAT0, LON0, ALT0)
    p = geo.of_origin(o)
    assert p.to_global((0.0, 0.0, 0.0)) == (LAT0, LON0, ALT0)
    assert geo.e7(p.lat0_deg) == 473977420 and geo.e7(p.lon0_deg) == 85455940


def test_north_1km_is_d_over_r_of_latitude():
    p = geo.sitl_home()
    lat, lon, alt = p.to_global((1000.0, 0.0, -10.0))
    # hand value: 1000 / 6371000 rad = 0.0089932161 deg along the meridian
    assert lat == pytest.approx(LAT0 + 0.008993216059187306, abs=1e-12)
    assert lon == pytest.approx(LON0, abs=1e-12)
    assert alt == 498.0           # up 10 m: z = -10


def test_east_1km_hand_value():
    p = geo.sitl_home()
    lat, lon, _ = p.to_global((0.0, 1000.0, 0.0))
    # small-angle hand value: dlon = d / (R cos lat0) = 0.0089932161 / cos(47.397742 deg)
    assert lon - LON0 == pytest.approx(0.008993216059 / math.cos(math.radians(LAT0)), rel=1e-6)
    # the great circle heading east bends toward the equator: lat0 - d^2 tan(lat0) / (2 R^2)
    dlat = -math.degrees((1000.0 / R) ** 2 * math.tan(math.radians(LAT0)) / 2)
    assert lat - LAT0 == pytest.approx(dlat, rel=1e-3)


@pytest.mark.parametrize("bearing_deg", [0, 30, 90, 135, 180, 225, 270, 333])
@pytest.mark.parametrize("dist_m", [0.5, 120.0, 5000.0, 80000.0])
def test_reproject_is_the_great_circle_destination(bearing_deg, dist_m):
    p = geo.sitl_home()
    b = math.radians(bearing_deg)
    lat, lon, _ = p.to_global((dist_m * math.cos(b), dist_m * math.sin(b), 0.0))
    lat_d, lon_d = destination(LAT0, LON0, b, dist_m)
    assert lat == pytest.approx(lat_d, abs=1e-11)
    assert lon == pytest.approx(lon_d, abs=1e-11)


@pytest.mark.parametrize("ned", [(0.0, 0.0, 0.0), (3.2, -7.5, -1.5), (-250.0, 410.0, 12.0),
                                 (12345.0, -6789.0, -300.0)])
@pytest.mark.parametrize("origin", [(LAT0, LON0, ALT0), (-33.9, 151.2, 5.0), (0.0, 179.999, 0.0)])
def test_round_trip(ned, origin):
    p = geo.MapProjection.at(*origin)
    back = p.to_ned(*p.to_global(ned))
    assert back == pytest.approx(ned, abs=1e-6)


def test_project_of_reference_is_zero_and_functions_agree():
    p = geo.sitl_home()
    assert p.project(LAT0, LON0) == (0.0, 0.0)
    assert geo.global_to_ned(p, *geo.ned_to_global(p, (5.0, 6.0, -7.0))) == pytest.approx(
        (5.0, 6.0, -7.0), abs=1e-7)


def test_e7_truncates_and_e7_round_rounds():
    assert geo.e7(47.39774209) == 473977420          # GLOBAL_POSITION_INT: C cast
    assert geo.e7_round(47.39774209) == 473977421    # GPS_RAW_INT: round()
    assert geo.e7(-8.54559409) == -85455940
    assert geo.e7_round(-8.54559409) == -85455941
    assert geo.from_e7(473977420) == pytest.approx(47.397742, abs=1e-12)


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 0.0), (91.0, 0.0, 0.0), (0.0, 181.0, 0.0),
                                 (0.0, 0.0, math.inf)])
def test_bad_reference_is_refused(bad):
    with pytest.raises(ValueError):
        geo.MapProjection.at(*bad)


def test_origin_section_parses_and_validates():
    m = parse_mission("[origin]\nlat_deg = -33.9\nlon_deg = 151.2\nalt_amsl_m = 5\n", "x.toml")
    assert (m.origin.lat_deg, m.origin.lon_deg, m.origin.alt_amsl_m) == (-33.9, 151.2, 5.0)
    with pytest.raises(MissionError, match=r"\[origin\] lat_deg"):
        parse_mission("[origin]\nlat_deg = 95\n", "x.toml")
