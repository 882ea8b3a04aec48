"""mission.geo: PX4's azimuthal equidistant projection (src/lib/geo/geo.cpp MapProjection)
against hand values and an independent formula (the great-circle destination point: a point
at distance d and bearing b from the centre of an azimuthal equidistant projection is exactly
that destination)."""

import math

import pytest

from aerotool.mission import geo
from aerotool.mission.model import Mission, MissionError, parse_mission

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


# ---------------------------------------------------------------------------------- home
from types import SimpleNamespace as _NS  # noqa: E402

from aerotool.sitl_plant.endpoint.home import HomePosition  # noqa: E402


def _tel(t_us, pos, armed=False, landed=True, valid=True, q=(1.0, 0.0, 0.0, 0.0)):
    return _NS(t_us=t_us, position_ned_m=pos, quaternion_wxyz=q, armed=armed, landed=landed,
               estimate_valid=valid)


def test_home_is_set_as_commander_sets_it():
    h = HomePosition(geo.sitl_home())
    assert not h.update(_tel(0, (0.0, 0.0, -0.1), valid=False)) and not h.valid
    assert h.update(_tel(1000, (0.0, 0.0, -0.1)))                 # the first valid position
    assert h.valid and h.ned_m == (0.0, 0.0, -0.1) and h.t_us == 1000
    assert (h.lat_deg, h.lon_deg) == (LAT0, LON0) and h.alt_amsl_m == pytest.approx(488.1)
    assert not h.update(_tel(2000, (0.9, 0.0, -0.1)))             # within 1 m: kept
    assert h.update(_tel(3000, (1.2, 0.0, -0.1)))                 # moved while landed
    assert not h.update(_tel(4000, (1.2, 0.0, -1.5)))             # 1.4 m up: within 1.5 m
    assert h.update(_tel(5000, (1.3, 0.2, -0.1), armed=True))     # arming sets it
    assert h.ned_m == (1.3, 0.2, -0.1)
    lat, lon, _ = geo.sitl_home().to_global((1.3, 0.2, -0.1))
    assert (h.lat_deg, h.lon_deg) == (lat, lon)
    assert not h.update(_tel(6000, (9.0, 9.0, -5.0), armed=True, landed=False))   # flying: kept
    assert h.update(_tel(7000, (9.0, 9.0, -0.1), armed=False, landed=True))   # landed away


def test_home_in_the_air_without_one_is_where_the_vehicle_is():
    h = HomePosition(geo.sitl_home())
    assert h.update(_tel(0, (2.0, 3.0, -4.0), armed=True, landed=False))
    assert h.ned_m == (2.0, 3.0, -4.0)


# ---------------------------------------------------------------------------------- streams
from plant_link import BASE, mav_mod, serve  # noqa: E402
from aerotool.wire import wire  # noqa: E402


def test_global_position_gps_home_and_sys_status_on_the_wire():
    m = BASE.replace("origin", lat_deg=-33.9, lon_deg=151.2, alt_amsl_m=5.0)
    proj = geo.of_origin(m.origin)
    with serve(m) as (srv, cl, n):
        # before the estimate is valid: no global position, no home; GPS has its fix
        ack, seen = cl.command(mav_mod.MAV_CMD_GET_HOME_POSITION)
        assert ack.result == mav_mod.MAV_RESULT_DENIED
        sys0, seen = cl.until(lambda m: m.get_type() == "SYS_STATUS")
        assert not sys0.onboard_control_sensors_health & wire.SYS_GPS
        assert sys0.onboard_control_sensors_enabled & wire.SYS_GPS           # unhealthy: enabled
        assert not sys0.onboard_control_sensors_health & wire.SYS_PREARM_CHECK
        gps, _ = cl.until(lambda m: m.get_type() == "GPS_RAW_INT")
        assert (gps.fix_type, gps.satellites_visible, gps.eph, gps.epv) == (3, 10, 100, 100)
        assert gps.lat == geo.e7_round(-33.9) and gps.lon == geo.e7_round(151.2)
        # once valid: GLOBAL_POSITION_INT is the LOCAL_POSITION_NED through the projection
        # (50 Hz and 30 Hz streams, PX4's rates: compare a pair of the same estimate time)
        lps: dict = {}

        def same_time_pair(x):
            if x.get_type() == "LOCAL_POSITION_NED":
                lps[x.time_boot_ms] = x
            return x.get_type() == "GLOBAL_POSITION_INT" and x.time_boot_ms in lps

        gp, seen = cl.until(same_time_pair, 5.0)
        assert gp is not None
        lp = lps[gp.time_boot_ms]
        lat, lon, alt = proj.to_global((lp.x, lp.y, lp.z))
        assert gp.lat == pytest.approx(geo.e7(lat), abs=1) and gp.lon == pytest.approx(
            geo.e7(lon), abs=1)
        assert gp.alt == pytest.approx(alt * 1000, abs=2) and abs(gp.relative_alt) <= 2
        assert gp.time_boot_ms == lp.time_boot_ms
        sys1, _ = cl.until(lambda m: m.get_type() == "SYS_STATUS")
        h = sys1.onboard_control_sensors_health
        assert h & wire.SYS_GPS and h & wire.SYS_PREARM_CHECK and h & wire.SYS_XY_POSITION
        assert sys1.onboard_control_sensors_present & wire.SYS_GPS
        assert not sys1.onboard_control_sensors_present & wire.SYS_RC       # no RC in SITL
        # home: answered to GET_HOME_POSITION and REQUEST_MESSAGE, and streamed
        ack, seen = cl.command(mav_mod.MAV_CMD_GET_HOME_POSITION)
        assert ack.result == mav_mod.MAV_RESULT_ACCEPTED
        home, _ = cl.until(lambda m: m.get_type() == "HOME_POSITION")
        assert home.latitude == geo.e7(-33.9) and home.longitude == geo.e7(151.2)
        assert home.z == pytest.approx(srv.core.home_ned_m[2], abs=1e-3)
        assert abs(home.altitude - (5.0 - home.z) * 1000) <= 1        # mm AMSL
        ack, _ = cl.command(mav_mod.MAV_CMD_REQUEST_MESSAGE, 242.0)
        assert ack.result == mav_mod.MAV_RESULT_ACCEPTED
        ack, _ = cl.command(mav_mod.MAV_CMD_REQUEST_MESSAGE, 12345.0)        # no such stream
        assert ack.result == mav_mod.MAV_RESULT_DENIED


def test_frames_as_px4_sends_them():
    with serve() as (srv, cl, n):
        odo, seen = cl.until(lambda m: m.get_type() == "ODOMETRY"
                             and m.time_usec > 1_100_000, 10.0)
        assert (odo.frame_id, odo.child_frame_id) == (mav_mod.MAV_FRAME_LOCAL_NED,
                                                     mav_mod.MAV_FRAME_LOCAL_NED)
        assert odo.estimator_type == mav_mod.MAV_ESTIMATOR_TYPE_AUTOPILOT
        assert odo.reset_counter == 0 and odo.quality == 100
        assert all(math.isnan(c) for c in odo.pose_covariance)
        aq = [m for m in seen if m.get_type() == "ATTITUDE_QUATERNION"][-1]
        assert list(aq.repr_offset_q) == [0.0, 0.0, 0.0, 0.0]
        assert [aq.q1, aq.q2, aq.q3, aq.q4] == pytest.approx(list(odo.q), abs=1e-3)
