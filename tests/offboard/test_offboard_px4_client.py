"""The offboard as a client of a real PX4 (issue 20 item 4): the autopilot's system id from its
first HEARTBEAT, PX4's local frame shifted by GPS_GLOBAL_ORIGIN, COM_OBL_RC_ACT checked, the F/T
sensor required only by missions that push. On OffboardClient's handlers, no autopilot running."""

from __future__ import annotations

import socket
import struct

import pytest

from aerotool.mission import geo
from aerotool.mission.model import parse_mission
from aerotool.offboard.client import OffboardClient, _Odometry
from aerotool.wire import dialect

MOD = dialect.module()


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


@pytest.fixture
def client():
    m = parse_mission("")
    c = OffboardClient(m, connect=f"udpin:127.0.0.1:{_free_port()}",
                       sensor_connect=f"udpin:127.0.0.1:{_free_port()}")
    yield c
    c.close()


def _msg(sysid, compid, msg):
    mav = MOD.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return MOD.MAVLink(None).parse_buffer(msg.pack(mav))[0]


def _heartbeat(sysid, compid=1, autopilot=12, base_mode=0):
    return _msg(sysid, compid, MOD.MAVLink_heartbeat_message(2, autopilot, base_mode, 0, 3, 3))


def test_the_autopilot_system_id_is_taken_from_its_first_heartbeat(client):
    assert client._target() == 1                              # before: our replica's id
    client._handle(_heartbeat(7, compid=158, autopilot=8))    # a sensor: not the autopilot
    assert client.autopilot_sysid is None
    client._handle(_heartbeat(7))                             # PX4 SITL instance 6
    assert client.autopilot_sysid == 7 and client._target() == 7
    client._handle(_heartbeat(9, base_mode=128))              # another vehicle: ignored
    assert client.autopilot_sysid == 7 and not client.link.armed
    client._handle(_heartbeat(7, base_mode=128))
    assert client.link.armed


def test_px4_local_frame_is_shifted_by_its_gps_global_origin(client):
    o = client.mission.origin
    client._handle(_heartbeat(1))
    same = MOD.MAVLink_gps_global_origin_message(geo.e7_round(o.lat_deg),
                                                 geo.e7_round(o.lon_deg),
                                                 int(round(o.alt_amsl_m * 1000)), 0)
    client._handle(_msg(1, 1, same))
    assert client.origin_offset_ned_m == (0.0, 0.0, 0.0)     # the mission's own origin: exact
    lat, lon, alt = geo.of_origin(o).to_global((1.0, -2.0, -0.5))   # 1 m N, 2 m W, 0.5 m up
    moved = MOD.MAVLink_gps_global_origin_message(geo.e7_round(lat), geo.e7_round(lon),
                                                  int(round(alt * 1000)), 0)
    client._handle(_msg(1, 1, moved))
    n, e, d = client.origin_offset_ned_m
    assert abs(n - 1.0) < 0.01 and abs(e + 2.0) < 0.01 and abs(d + 0.5) < 0.001
    client._odometry(_Odometry(1000, 0.1, 0.2, -1.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0,
                               0.0, 0.0, 0.0))
    od = client.link.odometry
    assert abs(od.x - 1.1) < 0.01 and abs(od.y + 1.8) < 0.01 and abs(od.z + 1.5) < 0.001


def _param(name, value, ptype):
    raw = (struct.unpack("<f", struct.pack("<i", value))[0]
           if ptype == MOD.MAV_PARAM_TYPE_INT32 else float(value))
    return _msg(1, 1, MOD.MAVLink_param_value_message(name.encode(), raw, ptype, 1, 0))


def test_a_lost_stream_action_other_than_the_missions_is_said_once(client, capsys):
    # the default mission's failsafe_action is "position" (PX4's COM_OBL_RC_ACT 0); an
    # autopilot set to Hold (5) is said once
    assert client.mission.plant.failsafe_action == "position"
    client._handle(_heartbeat(1))
    client._handle(_param("COM_OBL_RC_ACT", 5, MOD.MAV_PARAM_TYPE_INT32))
    err = capsys.readouterr().err
    assert "COM_OBL_RC_ACT is 5 (Hold)" in err and "set COM_OBL_RC_ACT 0" in err
    client._handle(_param("COM_OBL_RC_ACT", 5, MOD.MAV_PARAM_TYPE_INT32))
    assert capsys.readouterr().err == ""                       # once


def test_the_action_the_mission_says_is_silent(capsys):
    for action, value in (("position", 0), ("return", 3), ("land", 4), ("hold", 5)):
        m = parse_mission(f'[plant]\nfailsafe_action = "{action}"\n')
        c = OffboardClient(m, connect=f"udpin:127.0.0.1:{_free_port()}",
                           sensor_connect=f"udpin:127.0.0.1:{_free_port()}")
        try:
            c._handle(_heartbeat(1))
            c._handle(_param("COM_OBL_RC_ACT", value, MOD.MAV_PARAM_TYPE_INT32))
            assert capsys.readouterr().err == "", action
        finally:
            c.close()


def test_only_missions_that_push_need_the_force_sensor():
    free = parse_mission('[task]\nphases = ["takeoff", "land"]\n')
    push = parse_mission("")
    for m, need in ((free, False), (push, True)):
        c = OffboardClient(m, connect=f"udpin:127.0.0.1:{_free_port()}",
                           sensor_connect=f"udpin:127.0.0.1:{_free_port()}")
        try:
            assert c.needs_sensor is need
        finally:
            c.close()


def test_px4s_window_mean_rate_gives_the_rate_at_the_stamp():
    from aerotool.offboard.px4_model import rate_at_stamp
    # a rate linear in time, w(t) = 0.3 + 20 t (rad/s): PX4's ODOMETRY sends its mean over the
    # 10 ms period ending at each stamp (EKF2::PublishOdometry's accumulated delta angle)
    def mean(t_end):
        return 0.3 + 20.0 * (t_end - 0.005)
    got = rate_at_stamp((mean(0.02), 1.0, 0.0), (mean(0.01), 1.0, 0.0))
    assert got[0] == pytest.approx(0.3 + 20.0 * 0.02, abs=1e-12)   # the rate at 20 ms
    assert got[1:] == (1.0, 0.0)                                   # a steady rate unchanged
    assert rate_at_stamp((mean(0.02),), (mean(0.01),))[0] != pytest.approx(mean(0.02))


def test_the_offboard_takes_odometry_rates_as_real_px4_sends_them_only_when_told():
    m = parse_mission("")

    def rates_seen(mode):
        c = OffboardClient(m, connect=f"udpin:127.0.0.1:{_free_port()}",
                           sensor_connect=f"udpin:127.0.0.1:{_free_port()}",
                           odometry_rates=mode)
        try:
            out = []
            for t_us, w in ((10_000, 0.1), (20_000, 0.3), (20_000, 0.3), (30_000, 0.3)):
                c._odometry(_Odometry(t_us, 0.0, 0.0, -1.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0,
                                      0.0, w, 0.0, 0.0))
                out.append(c._sample().body_rates_frd_rad_s[0])
            return out
        finally:
            c.close()

    assert rates_seen("instant") == pytest.approx([0.1, 0.3, 0.3, 0.3])
    # the first as sent, then mean + (mean - previous mean) / 2 once per new stamp
    assert rates_seen("mean") == pytest.approx([0.1, 0.4, 0.4, 0.3])
    with pytest.raises(ValueError, match="odometry_rates"):
        OffboardClient(m, connect=f"udpin:127.0.0.1:{_free_port()}", odometry_rates="median")


def _sent(client):
    """The messages in the client's outbox, in order (then emptied)."""
    out = MOD.MAVLink(None).parse_buffer(b"".join(client.outbox)) or []
    client.outbox.clear()
    return out


def test_leaving_offboard_for_land_or_hold_is_preceded_by_an_attitude_setpoint(client):
    # PX4's mc_att_control flies the thrust of the last vehicle_attitude_setpoint; in OFFBOARD
    # with rates only that is the ground's zero from before take-off (wire.wire.handover_fields)
    q = (0.9990482, 0.0087262, -0.0174524, 0.0392598)          # a small tilt and yaw
    client._handle(_heartbeat(3, base_mode=128 | 1))
    client.link.mode = "OFFBOARD"
    client._odometry(_Odometry(2_000_000, 0.0, 0.0, -1.0, q, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    client.link.last_step_t_us = 2_000_000
    client.last_thrust_norm = 0.41
    client.outbox.clear()
    client._request("land")
    att, cmd = _sent(client)
    assert att.get_type() == "SET_ATTITUDE_TARGET" and att.type_mask == 7   # rates ignored
    assert att.target_system == 3 and att.time_boot_ms == 2000
    assert att.q == pytest.approx(q, abs=1e-6) and att.thrust == pytest.approx(0.41)
    assert cmd.get_type() == "COMMAND_LONG" and cmd.command == 176 and cmd.param3 == 6
    client._request("land")                         # again in the same control step: once
    assert [m.get_type() for m in _sent(client)] == ["COMMAND_LONG"]
    client.link.last_step_t_us = 2_010_000          # the next step's re-request: again
    client._request("hold")
    att, cmd = _sent(client)
    assert att.type_mask == 7 and (cmd.param2, cmd.param3) == (4, 3)
    assert client.counters["handover_setpoints"] == 2


def test_no_attitude_setpoint_outside_offboard_or_for_other_requests(client):
    client._handle(_heartbeat(1, base_mode=128 | 1))
    client._odometry(_Odometry(1_000_000, 0.0, 0.0, -1.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0,
                               0.0, 0.0, 0.0, 0.0))
    client.last_thrust_norm = 0.4
    for mode, what in (("HOLD", "land"), ("LAND", "hold"), ("OFFBOARD", "offboard"),
                       ("OFFBOARD", "disarm")):
        client.link.mode = mode
        client.link.last_step_t_us += 10_000
        client.outbox.clear()
        client._request(what)
        assert [m.get_type() for m in _sent(client)] == ["COMMAND_LONG"], (mode, what)
    client.link.mode = "OFFBOARD"
    client.last_thrust_norm = float("nan")        # a diverged controller: nothing, not thrust 0
    client.link.last_step_t_us += 10_000
    client._request("land")
    assert [m.get_type() for m in _sent(client)] == ["COMMAND_LONG"]
    client.link.armed = False                      # disarmed: nothing to hand over
    client.last_thrust_norm = 0.4
    client.link.last_step_t_us += 10_000
    client._request("land")
    assert [m.get_type() for m in _sent(client)] == ["COMMAND_LONG"]


def _estimator_status(sysid, flags):
    return _msg(sysid, 1, MOD.MAVLink_estimator_status_message(
        0, flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.01))


def test_estimator_status_is_asked_for_at_10_hz(client):
    client._handle(_heartbeat(1))
    client.outbox.clear()
    client._request_rates()
    sent = [MOD.MAVLink(None).parse_buffer(b)[0] for b in client.outbox]
    asks = {round(m.param1): m.param2 for m in sent
            if m.get_type() == "COMMAND_LONG" and m.command == 511}
    assert asks[230] == 100_000                         # ESTIMATOR_STATUS, no longer turned off
    assert asks[32] == -1                               # LOCAL_POSITION_NED still is


def test_losing_the_estimators_position_aiding_in_flight_aborts_with_hold(client):
    """PX4's EKF2 stopping external vision mid-push (ULog: solution flags 0x13f -> 0x1f, then
    dead reckoning): the offboard stops flying that estimate and says why."""
    client._handle(_heartbeat(1, base_mode=128 | 1))
    client.link.mode = "OFFBOARD"
    client.link.last_step_t_us = 34_570_000
    client._handle(_estimator_status(1, 0))             # before EKF2 is aligned: nothing
    client._handle(_estimator_status(1, 0x13f))
    assert client.outcome is None
    client.outbox.clear()
    client._handle(_estimator_status(1, 0x1f))          # POS_VERT_ABS gone
    assert client.outcome.startswith("aborted: the autopilot's estimator lost its position")
    assert "0x13f -> 0x1f" in client.outcome and "POS_VERT_ABS" in client.outcome
    assert "POS_HORIZ_REL" not in client.outcome and "t = 34.570 s" in client.outcome
    cmds = [m for m in _sent(client) if m.get_type() == "COMMAND_LONG"]
    assert [(c.command, c.param2, c.param3) for c in cmds] == [(176, 4, 3)]    # AUTO.LOITER
    assert client._exit_code() == 1
    first = client.outcome
    client._handle(_estimator_status(1, 0x7))           # later losses: the first reason stays
    assert client.outcome == first


def test_estimator_flags_on_the_ground_or_from_another_system_do_not_abort(client):
    client._handle(_heartbeat(1))                       # disarmed
    client._handle(_estimator_status(1, 0x13f))
    client._handle(_estimator_status(1, 0x1f))
    assert client.outcome is None
    client._handle(_heartbeat(1, base_mode=128 | 1))
    client._handle(_estimator_status(5, 0x1))           # not our autopilot
    assert client.outcome is None
