"""PX4's ONBOARD / NORMAL stream sets on the plant (issue 21 item 2): the tables against
mavlink_main.cpp's configure_streams_to_default, the tick rule that lets every stream run at its
rate while ODOMETRY stays periodic, and the fields of the messages added (pure: wire.wire)."""

from __future__ import annotations

import math

import pytest

from aerotool.mission import geo
from aerotool.sitl_plant.endpoint.streams import (API_INTERVALS_US, GCS_INTERVALS_US, NORMAL_RATES_HZ,
                                         ONBOARD_RATES_HZ, STREAM_ORDER, tick_steps)
from aerotool.wire import wire

# mavlink_main.cpp, MAVLINK_MODE_ONBOARD, the streams the plant has data for (Hz)
PX4_ONBOARD = {"TIMESYNC": 10, "HIGHRES_IMU": 50, "LOCAL_POSITION_NED": 30, "ATTITUDE": 100,
               "ALTITUDE": 10, "ODOMETRY": 30, "ATTITUDE_QUATERNION": 50, "ATTITUDE_TARGET": 10,
               "BATTERY_STATUS": 0.5, "CURRENT_MODE": 0.5, "ESTIMATOR_STATUS": 1,
               "EXTENDED_SYS_STATE": 5, "GLOBAL_POSITION_INT": 50, "GPS_GLOBAL_ORIGIN": 1,
               "HOME_POSITION": 0.5, "PING": 1, "POSITION_TARGET_LOCAL_NED": 10,
               "SCALED_PRESSURE": 1, "SERVO_OUTPUT_RAW": 10, "SYS_STATUS": 5, "SYSTEM_TIME": 1,
               "VFR_HUD": 10, "VIBRATION": 0.5}
PX4_NORMAL = {"ALTITUDE": 1, "ATTITUDE": 15, "ATTITUDE_QUATERNION": 10, "ATTITUDE_TARGET": 2,
              "BATTERY_STATUS": 0.5, "CURRENT_MODE": 0.5, "ESTIMATOR_STATUS": 0.5,
              "EXTENDED_SYS_STATE": 1, "GLOBAL_POSITION_INT": 5, "GPS_GLOBAL_ORIGIN": 1,
              "GPS_RAW_INT": 5, "HOME_POSITION": 0.5, "LOCAL_POSITION_NED": 1, "PING": 0.1,
              "POSITION_TARGET_LOCAL_NED": 1.5, "SCALED_PRESSURE": 1, "SERVO_OUTPUT_RAW": 1,
              "SYS_STATUS": 1, "VFR_HUD": 4, "VIBRATION": 0.1}


def _ids():
    from aerotool.wire import dialect
    m = dialect.module()
    return {name: getattr(m, f"MAVLINK_MSG_ID_{name}") for name in
            set(PX4_ONBOARD) | set(PX4_NORMAL) | {"HEARTBEAT", "GPS_RAW_INT", "DEBUG_VECT"}}


def test_the_onboard_and_normal_tables_are_px4_s():
    ids = _ids()
    for name, hz in PX4_ONBOARD.items():
        assert ONBOARD_RATES_HZ[ids[name]] == hz, name
    for name, hz in PX4_NORMAL.items():
        assert NORMAL_RATES_HZ[ids[name]] == hz, name
    assert ONBOARD_RATES_HZ[ids["HEARTBEAT"]] == NORMAL_RATES_HZ[ids["HEARTBEAT"]] == 1.0
    # every streamed id has a place in the bundle, ODOMETRY last
    assert set(API_INTERVALS_US) <= set(STREAM_ORDER) and set(GCS_INTERVALS_US) <= set(
        STREAM_ORDER)
    assert STREAM_ORDER[-1] == ids["ODOMETRY"]
    assert ids["DEBUG_VECT"] not in API_INTERVALS_US              # the GCS link's mirror only


def test_the_tick_divides_the_odometry_period_and_keeps_up_with_the_fastest_stream():
    assert tick_steps(33, 10_000, 1000) == 3      # ONBOARD default: ATTITUDE 100 Hz, ODOM 30 Hz
    assert tick_steps(10, 10_000, 1000) == 10     # the offboard's 100 Hz: one tick per period
    assert tick_steps(20, 10_000, 1000) == 10     # ODOMETRY 50 Hz beside ATTITUDE 100 Hz
    assert tick_steps(10, 4_000, 1000) == 2       # a stream at 250 Hz
    assert tick_steps(4, 10_000, 1000) == 4       # ODOMETRY faster than everything
    assert tick_steps(7, 3_000, 1000) == 1        # a prime period: every physics step


class Tel:
    t_us = 2_500_000
    position_ned_m = (1.0, 2.0, -10.0)
    velocity_ned_m_s = (3.0, 4.0, -0.5)
    quaternion_wxyz = (math.cos(0.15), math.sin(0.15), 0.0, 0.0)    # roll 0.3 rad
    body_rates_frd_rad_s = (0.1, -0.2, 0.3)
    estimate_valid = True
    armed = True
    thrust_sp_norm = 0.456
    mode = "RTL"
    custom_mode = 0x05040000


def test_the_added_messages_carry_the_estimate_as_px4_s_streams_do():
    proj = geo.MapProjection.at(47.397742, 8.545594, 488.0)
    r, p, y, wx, wy, wz = wire.attitude(Tel)[1:]
    assert (r, p, y) == pytest.approx((0.3, 0.0, 0.0), abs=1e-12)
    assert (wx, wy, wz) == (0.1, -0.2, 0.3)
    gs, air, hdg, thr, alt, climb = wire.vfr_hud(Tel, proj)
    assert gs == air == 5.0 and hdg == 0 and thr == 46 and alt == 498.0 and climb == 0.5
    _t, mono, amsl, local, rel, terr, clear = wire.altitude(Tel, proj, None)
    assert mono == amsl == 498.0 and local == 10.0
    assert math.isnan(rel) and math.isnan(terr) and math.isnan(clear)
    # ISA at 498 m AMSL: 954.83 hPa, 11.76 degC
    _ms, press, _d, temp_cdeg, _tdiff = wire.scaled_pressure(Tel, proj)
    assert press == pytest.approx(954.83, abs=0.01) and temp_cdeg == 1176
    assert wire.current_mode(Tel, 0x03040000) == (3, 0x05040000, 0x03040000)   # RTL: SAFE_RECOVERY
    lat, lon, alt_mm, _ = wire.gps_global_origin(Tel, proj)
    assert (lat, lon, alt_mm) == (473977420, 85455940, 488000)
    assert wire.timesync_request(Tel) == (0, 2_500_000_000)


def test_servo_outputs_and_the_position_target_mask():
    out = wire.servo_output_raw(Tel, (0.0, 0.5, 1.0, 1.2))
    assert out[1] == 0 and out[2:6] == (1000, 1500, 2000, 2000) and out[6:] == (0,) * 12

    class Off(Tel):
        armed = False
    assert wire.servo_output_raw(Off, (0.5,) * 4)[2:6] == (900,) * 4
    nan = math.nan
    sp = (nan, nan, -5.0, 1.0, 0.0, nan, nan, nan, nan, 0.2, nan)
    ms, frame, mask, *vals = wire.position_target_local_ned(Tel, sp)
    assert frame == 1 and mask == 1 | 2 | 32 | 64 | 128 | 256 | 2048
    assert vals[2] == -5.0 and vals[9] == 0.2
    assert wire.position_target_local_ned(Tel, None) is None


@pytest.mark.flight
def test_gps_global_origin_is_sent_once_and_on_request_as_px4_does():
    """streams/GPS_GLOBAL_ORIGIN.hpp: once the origin is valid, then only when it changes (PX4
    SIH sent none in 5 s of the side-by-side probe), and on MAV_CMD_REQUEST_MESSAGE."""
    from plant_link import mav_mod, serve
    with serve() as (srv, cl, n):
        _, seen = cl.until(lambda m: False, timeout=6.0)   # boot and 5 s of default streams
        sent = [m for m in seen if m.get_type() == "GPS_GLOBAL_ORIGIN"]
        assert len(sent) == 1                               # once, when it became valid
        t_valid = sent[0].time_usec
        cl.send(mav_mod.MAVLink_command_long_message(cl.sysid, 1, 512, 0, 49, 0, 0, 0, 0, 0, 0))
        got, _ = cl.until(lambda m: m.get_type() == "GPS_GLOBAL_ORIGIN", timeout=2.0)
        assert got is not None and got.latitude == geo.e7(47.397742)
        assert got.time_usec == t_valid                     # when the origin was set, not now
