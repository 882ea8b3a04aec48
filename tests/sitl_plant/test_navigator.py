"""The navigator (sitl_plant/navigator.py) and the mission protocol state machine
(sitl_plant/endpoint/missions.py MissionManager), pure: PX4's ACK codes and transfer rules, the
jerk- and speed-limited trajectory, mission items reached, RTL altitudes, and the commands that
start the AUTO modes on a PlantCore."""

from __future__ import annotations

import math

import pytest

from aerotool.mission.model import default_mission_path, load_mission
from aerotool.sitl_plant.core import PlantCore
from aerotool.sitl_plant.endpoint import missions as MM
from aerotool.sitl_plant.navigator import (
    MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR, MAV_MISSION_NO_SPACE, MAV_MISSION_UNSUPPORTED,
    MAV_MISSION_UNSUPPORTED_FRAME, MissionItem, NavParams, Navigator, PositionSmoothing,
    default_projection, max_speed_from_distance, mission_crc32, rtl_altitudes,
)
from aerotool.wire import dialect

MISSION = load_mission(default_mission_path())
PROJ = default_projection(MISSION)
GCS = (255, 190)
OTHER = (245, 1)
NAN = math.nan


def nav_of(home=(0.0, 0.0, -0.1), **params):
    return Navigator(NavParams(**params), PROJ, home)


def wp_fields(seq, n, e, up, cmd=16, frame=6, current=0, p1=0.0, p2=0.0, mission_type=0):
    lat, lon, _ = PROJ.to_global((n, e, 0.0))
    return dict(target_system=1, target_component=1, seq=seq, frame=frame, command=cmd,
                current=current, autocontinue=1, param1=p1, param2=p2, param3=0.0, param4=NAN,
                x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=up, mission_type=mission_type)


def count(n, mission_type=0):
    return dict(target_system=1, target_component=1, count=n, mission_type=mission_type)


def upload(mm, items, t_us=0, src=GCS):
    """Drive an upload; returns the replies to every message."""
    replies = [mm.handle(t_us, "MISSION_COUNT", count(len(items)), src)]
    for f in items:
        replies.append(mm.handle(t_us, "MISSION_ITEM_INT", f, src))
    return replies


def acks(out):
    return [m[2]["type"] for m in out if m[1] == "mission_ack"]


# ------------------------------------------------------------------------ protocol
def test_mission_result_codes_are_the_dialects():
    m = dialect.module()
    assert (MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR, MAV_MISSION_UNSUPPORTED_FRAME,
            MAV_MISSION_UNSUPPORTED, MAV_MISSION_NO_SPACE) == (
        m.MAV_MISSION_ACCEPTED, m.MAV_MISSION_ERROR, m.MAV_MISSION_UNSUPPORTED_FRAME,
        m.MAV_MISSION_UNSUPPORTED, m.MAV_MISSION_NO_SPACE)
    for mid, name in MM.MISSION_MESSAGES.items():
        assert getattr(m, f"MAVLink_{name}_message").id == mid


def test_upload_requests_each_item_in_turn_and_acks_accepted():
    nav = nav_of()
    mm = MM.MissionManager(nav)
    items = [wp_fields(0, -2, 0, 2), wp_fields(1, -2, -2, 2.5, current=1), wp_fields(2, 0, -2, 2)]
    r = upload(mm, items)
    assert [m[1:3] for m in r[0]] == [("mission_request_int", dict(
        target_system=255, target_component=190, seq=0, mission_type=0))]
    assert [m[2]["seq"] for m in r[1] + r[2]] == [1, 2]
    assert acks(r[3]) == [MAV_MISSION_ACCEPTED]
    assert mm.state == MM.STATE_IDLE and not mm.transfer_in_progress
    assert len(nav.items) == 3 and nav.seq_current == 1          # the item marked current
    assert nav.items[0].x == pytest.approx(items[0]["x"] * 1e-7)
    assert nav.mission_crc == mission_crc32(nav.items) != 0


def test_download_gives_back_what_was_uploaded_in_int_frames():
    nav = nav_of()
    mm = MM.MissionManager(nav)
    items = [wp_fields(0, -2, 0, 2), wp_fields(1, -2, -2, 2.5)]
    upload(mm, items)
    out = mm.handle(0, "MISSION_REQUEST_LIST", dict(target_system=1, target_component=1,
                                                   mission_type=0), GCS)
    assert out[0][1] == "mission_count" and out[0][2]["count"] == 2
    got = []
    for seq in (0, 1):
        out = mm.handle(0, "MISSION_REQUEST_INT", dict(target_system=1, target_component=1,
                                                      seq=seq, mission_type=0), GCS)
        got.append(out[0][2])
    for a, b in zip(got, items):
        assert (a["frame"], a["command"], a["x"], a["y"], a["z"]) == (
            b["frame"], b["command"], b["x"], b["y"], b["z"])
    assert got[0]["current"] == 1 and got[1]["current"] == 0
    # a request out of turn aborts the download with an ERROR ack
    mm.handle(0, "MISSION_REQUEST_LIST", dict(target_system=1, target_component=1,
                                             mission_type=0), GCS)
    out = mm.handle(0, "MISSION_REQUEST_INT", dict(target_system=1, target_component=1, seq=1,
                                                  mission_type=0), GCS)
    assert acks(out) == [MAV_MISSION_ERROR] and mm.state == MM.STATE_IDLE


def test_count_above_capacity_is_no_space_and_zero_clears():
    nav = nav_of()
    mm = MM.MissionManager(nav)
    assert acks(mm.handle(0, "MISSION_COUNT", count(501), GCS)) == [MAV_MISSION_NO_SPACE]
    assert acks(mm.handle(0, "MISSION_COUNT", count(64, 1), GCS)) == [MAV_MISSION_NO_SPACE]
    upload(mm, [wp_fields(0, -2, 0, 2)])
    assert len(nav.items) == 1
    assert acks(mm.handle(0, "MISSION_COUNT", count(0), GCS)) == [MAV_MISSION_ACCEPTED]
    assert nav.items == [] and mm.state == MM.STATE_IDLE


def test_a_second_upload_during_a_transfer_is_refused():
    mm = MM.MissionManager(nav_of())
    mm.handle(0, "MISSION_COUNT", count(2), GCS)
    assert acks(mm.handle(0, "MISSION_COUNT", count(2), OTHER)) == [MAV_MISSION_ERROR]
    # the partner's COUNT again before any item: our request was lost, ask again
    out = mm.handle(0, "MISSION_COUNT", count(2), GCS)
    assert out[0][1] == "mission_request_int" and out[0][2]["seq"] == 0
    mm.handle(0, "MISSION_ITEM_INT", wp_fields(0, -1, 0, 2), GCS)
    assert acks(mm.handle(0, "MISSION_COUNT", count(2), GCS)) == [MAV_MISSION_ERROR]


@pytest.mark.parametrize("change, code", [
    (dict(frame=1), MAV_MISSION_UNSUPPORTED_FRAME),          # MAV_FRAME_LOCAL_NED
    (dict(command=31000), MAV_MISSION_UNSUPPORTED),           # not a PX4 mission command
    (dict(command=5100), MAV_MISSION_ERROR),                  # a rally point in a mission
    (dict(frame=2, command=43000), MAV_MISSION_UNSUPPORTED),  # MAV_FRAME_MISSION, unknown
])
def test_invalid_items_end_the_transfer_with_pxs_code(change, code):
    nav = nav_of()
    mm = MM.MissionManager(nav)
    mm.handle(0, "MISSION_COUNT", count(2), GCS)
    f = dict(wp_fields(0, -1, 0, 2), **change)
    assert acks(mm.handle(0, "MISSION_ITEM_INT", f, GCS)) == [code]
    assert mm.state == MM.STATE_IDLE and not mm.transfer_in_progress and nav.items == []


def test_lost_request_is_resent_and_a_silent_partner_times_out():
    mm = MM.MissionManager(nav_of())
    mm.handle(0, "MISSION_COUNT", count(3), GCS)
    assert mm.handle(1000, "MISSION_ITEM_INT", wp_fields(1, -1, 0, 2), GCS) == []  # out of turn
    assert [m for m in mm.tick(400_000, "HOLD") if m[1] == "mission_request_int"] == []
    resent = [m for m in mm.tick(600_000, "HOLD") if m[1] == "mission_request_int"]
    assert resent and resent[0][0] == "partner" and resent[0][2]["seq"] == 0
    for t in range(600_000, 5_000_000, 100_000):
        mm.tick(t, "HOLD")
        assert mm.state == MM.STATE_GETLIST
    mm.tick(5_100_000, "HOLD")
    assert mm.state == MM.STATE_IDLE and not mm.transfer_in_progress
    assert ("Operation timeout" in [t for _s, t in mm.texts])


def test_the_last_item_again_after_completion_is_acked_again():
    mm = MM.MissionManager(nav_of())
    items = [wp_fields(0, -1, 0, 2)]
    upload(mm, items)
    assert acks(mm.handle(0, "MISSION_ITEM_INT", items[0], GCS)) == [MAV_MISSION_ACCEPTED]


def test_clear_all_and_set_current_and_the_mission_current_stream():
    nav = nav_of()
    mm = MM.MissionManager(nav)
    upload(mm, [wp_fields(i, -i, 0, 2) for i in range(3)])
    mm.tick(0, "HOLD")                       # the upload's result: current unchanged, nothing
    cur = [m for m in mm.tick(10_000, "HOLD") if m[1] == "mission_current"]
    assert cur and cur[0][2]["total"] == 3 and cur[0][2]["seq"] == 0
    mm.handle(0, "MISSION_SET_CURRENT", dict(target_system=1, target_component=1, seq=2), GCS)
    out = mm.tick(100_000, "HOLD")
    assert [m[2]["seq"] for m in out if m[1] == "mission_current"] == [2]   # at once
    mm.tick(1_010_000, "HOLD")
    mm.handle(0, "MISSION_SET_CURRENT", dict(target_system=1, target_component=1, seq=7), GCS)
    assert nav.seq_current == 2 and any("Not in list" in t for _s, t in mm.texts)
    # 1 Hz when nothing changes
    n = sum(1 for t in range(1_020_000, 4_100_000, 20_000) for m in mm.tick(t, "HOLD")
            if m[1] == "mission_current")
    assert n == 3
    out = mm.handle(0, "MISSION_CLEAR_ALL", dict(target_system=1, target_component=1,
                                                mission_type=0), GCS)
    assert acks(out) == [MAV_MISSION_ACCEPTED] and nav.items == []
    cur = [m for t in range(4_100_000, 5_600_000, 100_000) for m in mm.tick(t, "HOLD")
           if m[1] == "mission_current"]
    assert cur[-1][2]["total"] == 65535                     # PX4: UINT16_MAX without a mission


def test_item_reached_is_sent_once_and_repeated_ten_times_at_1_hz():
    nav = nav_of()
    mm = MM.MissionManager(nav)
    upload(mm, [wp_fields(i, -i, 0, 2) for i in range(3)])
    mm.tick(0, "MISSION")
    nav._reached(0)
    nav.seq_current = 1
    out = mm.tick(10_000, "MISSION")
    assert ("all", "mission_item_reached", {"seq": 0}) in out
    assert any(m[1] == "mission_current" and m[2]["seq"] == 1 for m in out)
    repeats = sum(1 for t in range(20_000, 20_000_000, 50_000) for m in mm.tick(t, "MISSION")
                  if m[1] == "mission_item_reached")
    assert repeats == 10


def test_mission_crc_is_pxs_crc32part():
    def crc32part(data, crc):          # PX4 lib/crc, bit by bit
        for b in data:
            crc ^= b
            for _ in range(8):
                crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
        return crc

    it = MissionItem(0, 3, 16, 0, 1, 0.0, 0.5, 0.0, NAN, 47.3977, 8.5455, 2.0)
    import struct
    raw = (struct.pack("<BHB", 3, 16, 1) + struct.pack("<ffff", 0.0, 0.5, 0.0, NAN)
           + struct.pack("<ii", 473977000, 85455000) + struct.pack("<f", 2.0))
    assert mission_crc32([it]) == crc32part(raw, 0)
    assert mission_crc32([it, it._replace(z=3.0)]) != mission_crc32([it, it])


# ------------------------------------------------------------------------ trajectory
def fly_smoother(target, steps=3000, dt=0.01, start=(0.0, 0.0, -2.0), pos_fn=None, **params):
    pr = NavParams(**params)
    sm = PositionSmoothing(pr)
    sm.reset(start)
    hist = []
    for k in range(steps):
        pos = sm.p if pos_fn is None else pos_fn(k)
        v_sp = sm.velocity_setpoint(target)
        p, v, a = sm.update(dt, pos, v_sp)
        hist.append((p, v, a))
    return pr, hist


def test_trajectory_respects_cruise_acceleration_and_jerk_and_stops_at_the_target():
    pr, hist = fly_smoother((-20.0, 0.0, -2.0))
    vmax = max(math.hypot(v[0], v[1]) for _p, v, _a in hist)
    amax = max(math.hypot(a[0], a[1]) for _p, _v, a in hist)
    jmax = max(math.hypot(hist[k + 1][2][0] - hist[k][2][0], hist[k + 1][2][1] - hist[k][2][1])
               / 0.01 for k in range(len(hist) - 1))
    assert pr.MPC_XY_CRUISE * 0.98 < vmax <= pr.MPC_XY_CRUISE * 1.001   # per-period rule
    assert pr.MPC_ACC_HOR * 0.9 < amax <= pr.MPC_ACC_HOR + 1e-6
    assert jmax <= pr.MPC_JERK_AUTO + 1e-6
    p, v, _a = hist[-1]
    assert p[0] == pytest.approx(-20.0, abs=0.05) and abs(v[0]) < 0.05
    assert min(p[0] for p, _v, _a in hist) > -20.0 - 0.05      # no overshoot
    assert max(abs(p[1]) for p, _v, _a in hist) < 1e-9       # straight along the leg


def test_vertical_speeds_are_mpc_z_v_auto_up_and_dn():
    pr, up = fly_smoother((0.0, 0.0, -30.0), start=(0.0, 0.0, -2.0))
    assert min(v[2] for _p, v, _a in up) == pytest.approx(-pr.MPC_Z_V_AUTO_UP, abs=0.05)
    pr, dn = fly_smoother((0.0, 0.0, -2.0), start=(0.0, 0.0, -30.0))
    assert max(v[2] for _p, v, _a in dn) == pytest.approx(pr.MPC_Z_V_AUTO_DN, abs=0.02)


def test_trajectory_waits_for_a_vehicle_lagging_by_mpc_xy_err_max():
    pr, hist = fly_smoother((-20.0, 0.0, -2.0), pos_fn=lambda k: (0.0, 0.0, -2.0))
    lead = max(-p[0] for p, _v, _a in hist)
    assert lead < pr.MPC_XY_ERR_MAX + 0.05                   # the time stretch stops it there


def test_max_speed_from_distance_brakes_within_the_distance():
    for d in (0.1, 1.0, 5.0, 30.0):
        v = max_speed_from_distance(4.0, 3.0, d, 0.0)
        # the braking distance at that speed with the acceleration ramp (TrajMath): v^2/2a +
        # v a/j ... never longer than d
        assert v * v / (2 * 3.0) + v * 3.0 / 4.0 <= d + 1e-9
    assert max_speed_from_distance(4.0, 3.0, 0.0, 1.5) == 1.5


# ------------------------------------------------------------------------ mission items
def tracking_run(nav, steps, dt_us=10_000, landed_below=None):
    """Fly the navigator with a vehicle that follows its trajectory exactly."""
    t = 0
    log = []
    pos, vel = list(nav.traj.p), [0.0, 0.0, 0.0]
    for _ in range(steps):
        est = (tuple(pos), tuple(vel), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        landed = landed_below is not None and pos[2] >= landed_below
        sp = nav.update(t, est, landed)
        if math.isfinite(sp.position_ned_m[2]):
            pos, vel = list(sp.position_ned_m), list(sp.velocity_ned_m_s)
        else:
            pos = [sp.position_ned_m[0], sp.position_ned_m[1],
                   min(pos[2] + sp.velocity_ned_m_s[2] * dt_us * 1e-6, landed_below)]
        log.append((t, tuple(pos), nav.seq_current, nav.seq_reached, nav.finished))
        t += dt_us
    return log


def items_of(*specs):
    out = []
    for seq, (n, e, up, cmd, p1, p2) in enumerate(specs):
        lat, lon, _ = PROJ.to_global((n, e, 0.0))
        frame = 2 if cmd in (178, 20) else 3
        out.append(MissionItem(seq, frame, cmd, 0, 1, p1, p2, 0.0, NAN,
                               lat if frame == 3 else 0.0, lon if frame == 3 else 0.0, up))
    return out


def test_waypoint_is_reached_inside_its_acceptance_radius_after_its_hold_time():
    nav = nav_of()
    nav.set_mission(items_of((-6, 0, 2.1, 16, 1.0, 0.5), (-6, -6, 2.1, 16, 0.0, 0.0)))
    start = (0.0, 0.0, -2.2)
    nav.activate("MISSION", 0, (start, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)), False)
    log = tracking_run(nav, 6000)
    first = next(r for r in log if r[3] == 0)
    arrive = next(r for r in log if math.hypot(r[1][0] + 6, r[1][1]) <= 0.5)
    assert (first[0] - arrive[0]) * 1e-6 == pytest.approx(1.0, abs=0.02)   # param1 hold 1 s
    second = next(r for r in log if r[3] == 1)
    # NAV_ACC_RAD (2 m) when param2 is 0
    assert math.hypot(second[1][0] + 6, second[1][1] + 6) == pytest.approx(2.0, abs=0.05)
    assert second[4] and log[-1][4]                          # the last one: finished
    assert math.hypot(log[-1][1][0] + 6, log[-1][1][1] + 6) < 0.05   # and holds there


def test_do_change_speed_and_rtl_item():
    nav = nav_of()
    nav.set_mission(items_of((0, 0, 0, 178, 1.0, 1.0), (-8, 0, 2.1, 16, 0.0, 0.5),
                             (0, 0, 0, 20, 0.0, 0.0)))
    start = (0.0, 0.0, -2.2)
    nav.activate("MISSION", 0, (start, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)), False)
    log = tracking_run(nav, 3000)
    speeds = [math.hypot(log[k + 1][1][0] - log[k][1][0], log[k + 1][1][1] - log[k][1][1]) / 0.01
              for k in range(len(log) - 1)]
    assert max(speeds) == pytest.approx(1.0, abs=0.02)          # DO_CHANGE_SPEED 1 m/s
    assert nav.seq_reached == 1 and nav.request_mode == "RTL"   # the RTL item asks for RTL


def test_mission_on_the_ground_takes_off_vertically_first():
    nav = nav_of(MIS_TAKEOFF_ALT=1.0)
    nav.set_mission(items_of((-4, 0, 3.0, 16, 0.0, 0.5)))
    start = (0.0, 0.0, -0.1)
    nav.activate("MISSION", 0, (start, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)), True)
    log = tracking_run(nav, 3000)
    climbed = next(r for r in log if r[1][2] < -3.1 + 0.8)        # NAV_MC_ALT_RAD
    assert math.hypot(climbed[1][0], climbed[1][1]) < 0.05        # straight up first
    assert log[-1][4]


def test_rtl_altitudes_follow_pxs_cone_rule():
    pr = NavParams()
    home = (0.0, 0.0, 0.0)
    assert rtl_altitudes(home, (1.0, 0.0, -1.0), pr)[0] == pytest.approx(-2.0)   # 2 x dist
    assert rtl_altitudes(home, (3.0, 0.0, -1.0), pr)[0] == pytest.approx(-4.0)   # 2 NAV_ACC_RAD
    assert rtl_altitudes(home, (6.0, 0.0, -1.0), pr)[0] == pytest.approx(-6.0)   # cone 45 deg
    # RTL_RETURN_ALT 30 m, RTL_DESCEND_ALT 10 m: a multicopter's (rc.mc_defaults)
    assert rtl_altitudes(home, (20.0, 0.0, -1.0), pr) == pytest.approx((-30.0, -10.0))
    assert rtl_altitudes(home, (20.0, 0.0, -70.0), pr) == pytest.approx((-70.0, -10.0))


# ------------------------------------------------------------------------ commands (core)
def steps(core, s):
    for _ in range(int(round(s * core.control_rate_hz))):
        core.step()


def test_mission_mode_and_start_need_a_mission_and_start_arms():
    core = PlantCore(MISSION)
    steps(core, 1.1)
    r, text = core.command(176, (1.0, 4.0, 4.0))
    assert r == 1 and "no valid mission" in text                 # TEMPORARILY_REJECTED
    assert core.command(300, (0.0, 0.0))[0] == 2                 # MISSION_START: DENIED
    core.navigator.set_mission(items_of((-1, 0, 1.5, 16, 0.0, 0.5)))
    assert core.command(300, (5.0, 0.0))[0] == 2                 # first item out of range
    assert core.command(300, (0.0, 0.0))[0] == 0
    assert core.autopilot.armed and core.autopilot.mode == "MISSION"
    steps(core, 8.0)
    assert core.navigator.finished
    p = core.physics.pos
    assert math.hypot(p[0] + 1, p[1]) < 0.5 and p[2] == pytest.approx(-0.1 - 1.5, abs=0.3)


def test_reposition_needs_the_change_mode_flag_and_flies_there():
    core = PlantCore(MISSION)
    steps(core, 1.1)
    core.command(400, (1.0,))
    core.command(22, (0.0,) * 7)
    steps(core, 5.0)
    assert core.autopilot.mode == "HOLD"
    lat, lon, _ = PROJ.to_global((-2.0, -1.0, 0.0))
    assert core.command(192, (-1.0, 0.0, 0.0, NAN, lat, lon, NAN))[0] == 3   # UNSUPPORTED
    assert core.command(192, (-1.0, 1.0, 0.0, NAN, lat, lon, 490.0))[0] == 0
    steps(core, 10.0)
    p = core.physics.pos
    assert math.hypot(p[0] + 2.0, p[1] + 1.0) < 0.1
    assert p[2] == pytest.approx(PROJ.to_ned(lat, lon, 490.0)[2], abs=0.1)


def test_takeoff_altitude_param7_amsl_with_the_minimum():
    core = PlantCore(MISSION)
    steps(core, 1.1)
    core.command(400, (1.0,))
    alt0 = PROJ.to_global((0.0, 0.0, 0.0))[2]
    assert core.command(22, (0.0, 0.0, 0.0, NAN, NAN, NAN, alt0 + 2.0))[0] == 0
    steps(core, 6.0)
    assert core.autopilot.mode == "HOLD"
    assert core.physics.pos[2] == pytest.approx(-2.0, abs=0.05)
    # below MIS_TAKEOFF_ALT: raised to it, with PX4's warning
    core2 = PlantCore(MISSION)
    steps(core2, 1.1)
    core2.command(400, (1.0,))
    core2.command(22, (0.0, 0.0, 0.0, NAN, NAN, NAN, alt0 + 0.2))
    steps(core2, 5.0)
    assert core2.physics.pos[2] == pytest.approx(-MISSION.task.takeoff_altitude_m, abs=0.05)
    assert any("minimum takeoff altitude" in e.text for e in core2.drain_events())


def test_rtl_command_returns_home_and_lands_and_disarms():
    core = PlantCore(MISSION)
    steps(core, 1.1)
    core.command(400, (1.0,))
    lat, lon, _ = PROJ.to_global((-3.0, -2.0, 0.0))
    core.command(22, (0.0,) * 7)
    steps(core, 4.0)
    core.command(192, (-1.0, 1.0, 0.0, NAN, lat, lon, NAN))
    steps(core, 8.0)
    assert core.command(20, ())[0] == 0 and core.autopilot.mode == "RTL"
    steps(core, 25.0)
    p = core.physics.pos
    assert not core.autopilot.armed and core.physics.landed
    assert math.hypot(p[0], p[1]) < 0.2


def test_force_arm_still_runs_the_preflight_checks():
    # PX4 Commander: arm(reason, cmd.from_external || !forced): a MAVLink force-arm is checked
    core = PlantCore(MISSION)
    steps(core, 0.5)                                            # estimate not converged yet
    r, text = core.command(400, (1.0, 21196.0))
    assert r == 1 and "estimate" in text and not core.autopilot.armed
    steps(core, 0.7)
    assert core.command(400, (1.0, 21196.0))[0] == 0 and core.autopilot.armed


def test_the_protocol_survives_any_field_values():
    import random
    rng = random.Random(7)
    nav = nav_of()
    mm = MM.MissionManager(nav)
    names = ["MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_INT",
             "MISSION_REQUEST", "MISSION_REQUEST_LIST", "MISSION_ACK", "MISSION_CLEAR_ALL",
             "MISSION_SET_CURRENT"]
    odd = [0, 1, 2, 3, 5, 6, 255, 65535, -1, 2 ** 31 - 1, -2 ** 31, NAN, math.inf, 1e30, 0.5]
    t = 0
    for _ in range(3000):
        f = {k: rng.choice(odd) for k in ("seq", "frame", "command", "current", "autocontinue",
                                         "param1", "param2", "param3", "param4", "x", "y", "z",
                                         "count", "type")}
        f.update(target_system=1, target_component=rng.choice([0, 1, 190]),
                 mission_type=rng.choice([0, 1, 2, 255, 7]))
        for k in ("seq", "frame", "command", "current", "autocontinue", "count", "type"):
            v = f[k]
            f[k] = int(v) if isinstance(v, int) or (math.isfinite(v) and abs(v) < 2 ** 31) else 0
        t += rng.choice([1000, 100_000, 2_000_000])
        out = mm.handle(t, rng.choice(names), f, rng.choice([GCS, OTHER]))
        for where, name, fields in out + mm.tick(t, "MISSION"):
            getattr(dialect.module(), f"MAVLink_{name}_message")(**fields).pack(
                dialect.module().MAVLink(None, 1, 1))


def test_rtl_says_what_px4_s_rtl_direct_says():
    """RtlDirect: "RTL: start return at <AMSL> m (<above> m above destination)" on activation
    (rounded up), "RTL: land at destination" when the landing starts."""
    home = (0.0, 0.0, 0.0)
    nav = nav_of(home=home)
    start = (1.0, 0.0, -5.0)               # within NAV_ACC_RAD: return at the current 5 m
    nav.activate("RTL", 0, (start, (0, 0, 0), (1, 0, 0, 0), (0, 0, 0)), False)
    texts = [t for _, t in nav.events]
    alt0 = PROJ.alt0_amsl_m
    assert texts == [f"RTL: start return at {math.ceil(alt0 + 5.0 - 1e-6):d} m "
                     f"(5 m above destination)"]
    nav.events.clear()
    tracking_run(nav, 2000, landed_below=0.0)
    assert [t for _, t in nav.events].count("RTL: land at destination") == 1
