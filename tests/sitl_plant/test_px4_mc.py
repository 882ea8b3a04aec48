"""PX4's multicopter position / attitude controllers (sitl_plant.px4_mc) against hand-computed
values, PX4's offboard setpoint reading (sitl_plant.offboard_setpoints), and the autopilot flying
offboard trajectory and attitude setpoints in process."""

from __future__ import annotations

import math

import pytest

from aerotool.mission.model import G_M_S2, Mission, default_mission_path, load_mission
from aerotool.sitl_plant import offboard_setpoints as OS
from aerotool.sitl_plant import px4_mc as MC
from aerotool.sitl_plant.core import PlantCore
from aerotool.sitl_plant.setpoint import NAN, TrajectorySetpoint

PX4 = Mission().px4
HOVER = PX4.MPC_THR_HOVER


def fresh():
    """A fresh controller's STATE and PARAMS rows."""
    MP = MC.setup(PX4)[0]
    return MC.new_state(MP)[0], MP


def sp_array(sp: TrajectorySetpoint):
    """sp as a SETPOINT row."""
    SP = MC.new_setpoint()
    MC.set_setpoint(SP, sp)
    return SP[0]


def control(MS, MP, sp, pos=(0.0, 0.0, -2.0), vel=(0.0, 0.0, 0.0), tilt=math.radians(45.0),
            dt=0.01, up=3.0, down=1.5):
    return MC.position_control(MS, MP, sp_array(sp), dt, *pos, *vel, 0.0, up, down,
                               PX4.MPC_THR_MIN, tilt)


# ---------------------------------------------------------------------------- ControlMath
def test_limit_tilt_clips_60_deg_to_30_and_leaves_20_alone():
    s60, c60 = math.sin(math.radians(60)), math.cos(math.radians(60))
    assert MC.limit_tilt(s60, 0.0, c60, math.radians(30)) == pytest.approx((0.5, 0.0, 0.75**0.5))
    s20, c20 = math.sin(math.radians(20)), math.cos(math.radians(20))
    assert MC.limit_tilt(0.0, s20, c20, math.radians(30)) == pytest.approx((0.0, s20, c20))


def test_bodyz_to_attitude_level_heading_east_and_tilted():
    h = math.sqrt(0.5)
    assert MC.bodyz_to_attitude(0.0, 0.0, 1.0, math.pi / 2) == pytest.approx((h, 0.0, 0.0, h))
    # body z (down) tilted toward north by 30 deg, heading north: nose up 30 deg
    # (thrust, along -z body, then points up and south: decelerating a northbound vehicle)
    w, x, y, z = MC.bodyz_to_attitude(math.sin(math.radians(30)), 0.0, math.cos(math.radians(30)),
                                      0.0)
    assert (w, x, y, z) == pytest.approx((math.cos(math.radians(15)), 0.0,
                                          math.sin(math.radians(15)), 0.0))


def test_constrain_xy_keeps_the_position_part_first():
    assert MC.constrain_xy(3.0, 0.0, 0.0, 1.0, 5.0) == pytest.approx((3.0, 1.0))   # within
    assert MC.constrain_xy(3.0, 0.0, 0.0, 10.0, 5.0) == pytest.approx((3.0, 4.0))  # v1 cut
    assert MC.constrain_xy(6.0, 0.0, 0.0, 10.0, 5.0) == pytest.approx((5.0, 0.0))  # v0 alone


# ---------------------------------------------------------------------------- PositionControl
def test_hover_thrust_at_rest_on_the_setpoint():
    MS, MP = fresh()
    assert control(MS, MP, TrajectorySetpoint.hold((0.0, 0.0, -2.0), 0.0))
    assert MS.thr_sp == pytest.approx((0.0, 0.0, -HOVER))


def test_acceleration_setpoint_tilts_the_thrust_and_projects_it():
    """a = g tan 30 north: body z tilted 30 deg, collective = hover / cos 30 (_accelerationControl)."""
    MS, MP = fresh()
    a = G_M_S2 * math.tan(math.radians(30))
    control(MS, MP, TrajectorySetpoint(acceleration_ned_m_s2=(a, 0.0, 0.0)))
    c = HOVER / math.cos(math.radians(30))
    assert MS.thr_sp == pytest.approx(
        (c * math.sin(math.radians(30)), 0.0, -c * math.cos(math.radians(30))))
    # the tilt limit: a = g (45 deg) with a 30 deg limit stays at 30 deg
    control(MS, MP, TrajectorySetpoint(acceleration_ned_m_s2=(G_M_S2, 0.0, 0.0)),
            tilt=math.radians(30))
    tx, _, tz = MS.thr_sp
    assert math.degrees(math.atan2(tx, -tz)) == pytest.approx(30.0)


def test_velocity_limits_horizontal_and_vertical():
    MS, MP = fresh()
    control(MS, MP, TrajectorySetpoint.hold((100.0, 100.0, -50.0), 0.0), up=2.0)
    vx, vy, vz = MS.vel_sp
    assert math.hypot(vx, vy) == pytest.approx(PX4.MPC_XY_VEL_MAX)
    assert vx == pytest.approx(vy)
    assert vz == pytest.approx(-2.0)                                    # the climb limit
    control(MS, MP, TrajectorySetpoint.hold((0.0, 0.0, 50.0), 0.0))
    assert MS.vel_sp[2] == pytest.approx(1.5)                   # the descent limit
    # a velocity setpoint is limited the same way
    control(MS, MP, TrajectorySetpoint(velocity_ned_m_s=(30.0, 0.0, 0.0)))
    assert MS.vel_sp[0] == pytest.approx(PX4.MPC_XY_VEL_MAX)


def test_velocity_integral_grows_by_error_times_gain_and_stops_at_g():
    MS, MP = fresh()
    sp = TrajectorySetpoint(velocity_ned_m_s=(0.0, 0.0, -0.5))         # 0.5 m/s up wanted
    for _ in range(100):                                                # 1 s at 100 Hz
        control(MS, MP, sp)
    assert MS.vel_int[2] == pytest.approx(-0.5 * PX4.MPC_Z_VEL_I_ACC * 1.0)
    assert MS.vel_int[0] == 0.0 and MS.vel_int[1] == 0.0
    for _ in range(3000):
        control(MS, MP, TrajectorySetpoint(velocity_ned_m_s=(0.0, 0.0, -3.0)))
    assert MS.vel_int[2] >= -G_M_S2 - 1e-9                       # |integral| <= g


def test_setpoints_without_a_pair_or_without_anything_are_invalid():
    MS, MP = fresh()
    assert not control(MS, MP, TrajectorySetpoint((1.0, NAN, NAN)))
    assert not control(MS, MP, TrajectorySetpoint())


# ---------------------------------------------------------------------------- AttitudeControl
def test_attitude_error_to_rate_and_the_rate_limit():
    MS, MP = fresh()
    r = 0.1
    MC.attitude_control(MS, MP, 1.0, 0.0, 0.0, 0.0, math.cos(r / 2), math.sin(r / 2), 0.0, 0.0,
                        NAN)
    assert MS.rate_sp == pytest.approx(
        (2 * math.sin(r / 2) * PX4.MC_ROLL_P, 0.0, 0.0))
    MC.attitude_control(MS, MP, 1.0, 0.0, 0.0, 0.0, math.cos(0.6), 0.0, math.sin(0.6), 0.0, NAN)
    assert MS.rate_sp[1] == pytest.approx(math.radians(PX4.MC_PITCHRATE_MAX))


def test_yaw_error_is_weighted_and_yaw_rate_fed_forward():
    MS, MP = fresh()
    y = 0.2                                   # pure yaw error: weight w, gain MC_YAW_P / w
    MC.attitude_control(MS, MP, 1.0, 0.0, 0.0, 0.0, math.cos(y / 2), 0.0, 0.0, math.sin(y / 2),
                        0.5)
    w = PX4.MC_YAW_WEIGHT
    expected = 2 * math.sin(w * y / 2) * PX4.MC_YAW_P / w + 0.5
    assert MS.rate_sp == pytest.approx((0.0, 0.0, expected))


# ---------------------------------------------------------------------------- Takeoff
def test_takeoff_spoolup_ready_rampup_flight():
    MS, MP = fresh()
    MC.takeoff_update(MS, MP, True, True, True, 10.0, False)
    assert MS.tko_state == MC.TKO_SPOOLUP                       # just armed
    MC.takeoff_update(MS, MP, True, True, False, 10.0 + PX4.COM_SPOOLUP_TIME, False)
    assert MS.tko_state == MC.TKO_READY
    MC.takeoff_update(MS, MP, True, True, True, 11.5, False)
    assert MS.tko_state == MC.TKO_RAMPUP
    MS.tko_progress = 1.0
    MC.takeoff_update(MS, MP, True, False, True, 15.0, False)
    assert MS.tko_state == MC.TKO_FLIGHT
    MC.takeoff_update(MS, MP, True, True, False, 20.0, False)
    assert MS.tko_state == MC.TKO_READY                         # landed again
    MC.takeoff_update(MS, MP, False, True, False, 21.0, False)
    assert MS.tko_state == MC.TKO_DISARMED


def test_not_taken_off_means_no_thrust():
    MS, MP = fresh()
    MS.tko_state = MC.TKO_READY
    SP = sp_array(TrajectorySetpoint(velocity_ned_m_s=(0.0, 0.0, 0.0)))   # no wish to climb
    tn = MC.fly(MS, MP, SP, 0.01, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0,
                True, True, True, False)
    assert tn == pytest.approx(0.0, abs=1e-3) and MS.tko_state == MC.TKO_READY


# ---------------------------------------------------------------------------- the wire
def test_local_ned_setpoints_as_px4_reads_them():
    pos_only = 0b100111111000            # MAVSDK set_position_ned: position + yaw
    sp, why = OS.local_ned_setpoint(pos_only, OS.MAV_FRAME_LOCAL_NED, (1, 2, -3), (9, 9, 9),
                                    (9, 9, 9), 0.5, 9.0, 0.0)
    assert why is None and sp.position_ned_m == (1.0, 2.0, -3.0) and sp.yaw_rad == 0.5
    assert all(math.isnan(v) for v in (*sp.velocity_ned_m_s, *sp.acceleration_ned_m_s2,
                                       sp.yawspeed_rad_s))
    body_vel = 0b010111000111            # MAVSDK set_velocity_body: velocity + yaw rate
    sp, why = OS.local_ned_setpoint(body_vel, OS.MAV_FRAME_BODY_NED, (0, 0, 0), (2.0, 0.0, -1.0),
                                    (0, 0, 0), 0.0, 0.3, math.pi / 2)       # heading east
    assert sp.velocity_ned_m_s == pytest.approx((0.0, 2.0, -1.0)) and sp.yawspeed_rad_s == 0.3
    assert math.isnan(sp.yaw_rad)
    accel = 0b110000111111
    assert OS.local_ned_setpoint(accel | OS.FORCE_SET, 1, (0,) * 3, (0,) * 3, (1, 0, 0), 0, 0,
                                 0)[0] is None                               # force: dropped
    assert OS.local_ned_setpoint(pos_only, 7, (0,) * 3, (0,) * 3, (0,) * 3, 0, 0, 0)[1] \
        == "coordinate frame 7 unsupported"
    assert OS.local_ned_setpoint(0b111111111111, 1, (0,) * 3, (0,) * 3, (0,) * 3, 0, 0,
                                 0)[0] is None                               # nothing set


def test_attitude_target_kinds():
    assert OS.attitude_target_kind(7) == "attitude"          # MAVSDK set_attitude
    assert OS.attitude_target_kind(128) == "rates"           # MAVSDK set_attitude_rate
    assert OS.attitude_target_kind(128 | 1 | 2) is None
    assert OS.attitude_thrust(7 | OS.THRUST_BODY_SET, 0.9, (0.0, 0.0, -0.4)) == 0.4


# ---------------------------------------------------------------------------- in process
def _core():
    m = load_mission(default_mission_path()).replace("surface", point_ned_m=(50.0, 0.0, 0.0))
    return PlantCore(m.replace("plant", control_rate_hz=50), seed=1)


def _run(core, s, sp=None, att=None):
    for _ in range(int(round(s * 50))):
        if sp is not None:
            core.trajectory_setpoint(sp)
        if att is not None:
            core.attitude_setpoint(*att)
        core.step()


def test_offboard_position_from_the_ground_reaches_the_setpoint():
    core = _core()
    _run(core, 1.2)
    assert core.command(400, (1.0, 0, 0, 0, 0, 0, 0))[0] == 0
    sp = TrajectorySetpoint((0.0, 0.0, 0.0), yaw_rad=0.0)
    core.trajectory_setpoint(sp)
    _run(core, 0.02, sp)
    assert core.command(176, (1.0, 6.0, 0.0))[0] == 0                      # one setpoint: enough
    _run(core, 1.0, sp)
    assert core.autopilot.thrust_n == 0.0                                  # asks for no climb
    target = TrajectorySetpoint((2.0, -1.0, -3.0), yaw_rad=math.radians(90))
    _run(core, 14.0, target)
    ph = core.physics
    assert math.dist(ph.pos, (2.0, -1.0, -3.0)) < 0.15
    assert math.hypot(*ph.vel) < 0.1


def test_offboard_attitude_setpoint_is_flown():
    core = _core()
    core.reset_state((0.0, 0.0, -5.0), (1.0, 0.0, 0.0, 0.0))
    _run(core, 1.2)
    core.command(400, (1.0, 21196, 0, 0, 0, 0, 0))
    r = math.radians(20)
    att = ((math.cos(r / 2), math.sin(r / 2), 0.0, 0.0), HOVER / math.cos(r))
    core.attitude_setpoint(*att)
    assert core.command(176, (1.0, 6.0, 0.0))[0] == 0
    _run(core, 1.0, att=att)
    w, x, y, z = core.truth()["quaternion_wxyz"]
    assert math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))) \
        == pytest.approx(20.0, abs=1.0)


def test_global_int_setpoint_through_the_mission_origin():
    from aerotool.mission import geo
    proj = geo.of_origin(Mission().origin)
    lat, lon, alt = proj.to_global((10.0, -4.0, -3.0))
    mask = 0b100111111000                                     # position + yaw
    sp, why = OS.global_int_setpoint(mask, OS.MAV_FRAME_GLOBAL_INT, geo.e7(lat), geo.e7(lon), alt,
                                     (0,) * 3, (0,) * 3, 0.0, 0.0, proj.to_ned, proj.alt0_amsl_m)
    assert why is None and sp.position_ned_m == pytest.approx((10.0, -4.0, -3.0), abs=0.02)
    sp, _ = OS.global_int_setpoint(mask, OS.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, geo.e7(lat),
                                   geo.e7(lon), 3.0, (0,) * 3, (0,) * 3, 0.0, 0.0, proj.to_ned,
                                   proj.alt0_amsl_m)
    assert sp.position_ned_m[2] == pytest.approx(-3.0)      # 3 m above home (home at z = 0)
    assert OS.global_int_setpoint(mask, 11, 0, 0, 0.0, (0,) * 3, (0,) * 3, 0.0, 0.0, proj.to_ned,
                                  0.0)[1] == "coordinate frame 11 unsupported"
