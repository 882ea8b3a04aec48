"""The wire contract's field rules, once (docs/WIRE.md): pure functions, no I/O.

Plant side "telemetry -> message fields" (`odometry(tel)`, ...; `tel` duck-typed, this module
imports neither side), receiver side "message fields -> sample values" (`f32`, `odometry_ok`,
`unit`, ...) and the setpoint (`setpoint_fields`, `setpoint_usable`, `received_setpoint`). Users:
the plant endpoint, offboard.client, aerotool.inprocess.loop._Wire; aerotool.inprocess.fastloop compiles the
scalar ones in. DEVNOTES "wire/" (`wire.wire`) and "The endpoint rooms and the wire module".
"""

from __future__ import annotations

import math
import struct

from aerotool.mission import geo
from aerotool.wire import px4

__all__ = ["MAX_TIME_US", "LANDED_STATE_ON_GROUND", "EXT_SYS_STATE_INTERVAL_US", "SETPOINT_TYPE_MASK", "f32", "unit",
           "odometry_ok", "wrench_ok", "is_landed", "armed", "setpoint_fields", "setpoint_values",
           "stream_due",
           "setpoint_usable", "received_setpoint", "received_odometry", "received_wrench",
           "heartbeat", "sensor_heartbeat", "sys_status", "extended_sys_state", "tool_wrench",
           "highres_imu",
           "attitude_quaternion", "local_position_ned", "debug_vect", "attitude_target",
           "odometry", "home_position", "autopilot_version", "global_position_int", "gps_raw_int"]

MAX_TIME_US = (2**32 - 1) * 1000
"""Telemetry stamped later than this cannot be answered (SET_ATTITUDE_TARGET time_boot_ms is
uint32 ms): such a sample is invalid."""
LANDED_STATE_ON_GROUND = 1            # MAV_LANDED_STATE_ON_GROUND
EXT_SYS_STATE_INTERVAL_US = 200_000   # the EXTENDED_SYS_STATE interval the offboard client asks
SETPOINT_TYPE_MASK = 128              # ATTITUDE_IGNORE: body rates and thrust are used
ODOMETRY_LIMIT = 1e6                  # |field| above this (or NaN): the sample is unusable

SITL_HOME_LAT_E7, SITL_HOME_LON_E7, SITL_HOME_ALT_MM = 473977420, 85455940, 488000
FLIGHT_SW_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255   # "v1.14.0 official", PX4-style
NAN_COVARIANCE = [math.nan] * 21   # ODOMETRY covariances: unknown (PX4: NaN off the diagonal)

_F1 = struct.Struct("<f")


# ---------------------------------------------------------------- receiver rules
def f32(x: float) -> float:
    """The value a MAVLink float field carries (IEEE float32, round to nearest)."""
    return _F1.unpack(_F1.pack(x))[0]


def unit(q) -> tuple:
    """q / |q| (the float32 wxyz quaternion of ODOMETRY made unit again), as floats."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (float(w) / n, float(x) / n, float(y) / n, float(z) / n)


def odometry_ok(time_usec, values, q) -> bool:
    """A usable ODOMETRY: a representable time, finite position, velocity, body rates
    (`values`) and quaternion within ODOMETRY_LIMIT, a unit quaternion (within 10 %)."""
    if not 0 <= time_usec < MAX_TIME_US:
        return False
    hi = ODOMETRY_LIMIT
    lo = -hi
    for v in values:
        if not lo <= v <= hi:          # False for NaN and infinities too
            return False
    qn2 = 0.0
    for v in q:
        if not lo <= v <= hi:
            return False
        qn2 += v * v                   # 0.0 + w * w is w * w: unit()'s sum, bit for bit
    qn = math.sqrt(qn2)
    return 0.9 < qn < 1.1


def wrench_ok(time_usec, force, torque) -> bool:
    """A usable TOOL_WRENCH: a representable time, finite force and torque."""
    if not 0 <= time_usec < MAX_TIME_US:
        return False
    for v in force:
        if not math.isfinite(v):
            return False
    for v in torque:
        if not math.isfinite(v):
            return False
    return True


def is_landed(landed_state: int) -> bool:
    """EXTENDED_SYS_STATE.landed_state -> the controller's `landed`."""
    return landed_state == LANDED_STATE_ON_GROUND


def armed(base_mode: int) -> bool:
    """HEARTBEAT.base_mode -> armed."""
    return bool(base_mode & px4.BASE_MODE_SAFETY_ARMED)


def received_odometry(fields) -> tuple:
    """`odometry(tel)`'s fields as a receiver decodes them: (time_usec, position NED m,
    velocity NED m/s, q wxyz body FRD -> NED, body rates FRD rad/s), float32 values."""
    f = f32
    return (fields[0], (f(fields[3]), f(fields[4]), f(fields[5])),
            (f(fields[7]), f(fields[8]), f(fields[9])), tuple(f(c) for c in fields[6]),
            (f(fields[10]), f(fields[11]), f(fields[12])))


def received_wrench(fields) -> tuple:
    """`tool_wrench(tel)`'s fields as a receiver decodes them: (time_usec, force FRD N,
    torque FRD N m), float32 values."""
    f = f32
    return fields[0], tuple(f(c) for c in fields[1]), tuple(f(c) for c in fields[2])


def stream_due(t_us, period_us, due_us, interval_us):
    """A telemetry stream's schedule as the plant runs it (PX4's per-stream interval): whether
    the message due at due_us goes out in the bundle of t_us (bundles period_us apart: what is
    due before the next bundle goes in this one), and its next due time."""
    if t_us + period_us > due_us:
        nxt = due_us + interval_us
        return True, (nxt if nxt > t_us else t_us + interval_us)
    return False, due_us


# ---------------------------------------------------------------- the setpoint
def setpoint_values(roll, pitch, yaw, thrust_norm) -> tuple:
    """What the client sends for a controller output (body rates FRD rad/s, thrust
    lambda / lambda_max): the values, or all zeros when one is not finite (never garbage on
    the wire; the controller's monitor aborts)."""
    if not (math.isfinite(roll) and math.isfinite(pitch) and math.isfinite(yaw)
            and math.isfinite(thrust_norm)):
        return 0.0, 0.0, 0.0, 0.0
    return roll, pitch, yaw, thrust_norm


def setpoint_fields(t_us: int, rates_frd_rad_s, thrust_norm: float,
                    sysid: int = px4.PLANT_SYSID) -> tuple:
    """SET_ATTITUDE_TARGET constructor arguments for a controller output answering the sample
    stamped t_us (`setpoint_values`), to the autopilot `sysid`."""
    r = rates_frd_rad_s
    r0, r1, r2, tn = setpoint_values(r[0], r[1], r[2], thrust_norm)
    return (t_us // 1000, sysid, px4.PLANT_COMPID, SETPOINT_TYPE_MASK,
            [1.0, 0.0, 0.0, 0.0], r0, r1, r2, tn)


HANDOVER_TYPE_MASK = 7               # BODY_ROLL/PITCH/YAW_RATE_IGNORE: attitude and thrust used


def handover_fields(t_us: int, q_wxyz, thrust_norm: float,
                    sysid: int = px4.PLANT_SYSID) -> tuple | None:
    """SET_ATTITUDE_TARGET constructor arguments for the hand-over setpoint the offboard sends
    right before it asks the autopilot to leave OFFBOARD for a mode of its own (HOLD, LAND):
    attitude `q_wxyz` (body FRD -> NED, the autopilot's own estimate) and the normalised thrust
    of the step's rate setpoint, body rates ignored (type_mask 7).

    Why (PX4 main 2026-03): mc_att_control flies its attitude setpoint with the thrust of the
    last vehicle_attitude_setpoint it read, and in OFFBOARD with rates only nobody publishes one
    (mavlink_receiver publishes it only for SET_ATTITUDE_TARGET with an attitude), so at the switch
    to AUTO.LAND / AUTO.LOITER it first flies the one left from the ground before take-off:
    zero thrust for the ~8 ms until mc_pos_control's first. The EKF's vertical acceleration over
    those ms (up to 8 m/s^2) then seeds FlightTaskAuto's jerk-limited descent (activate(): the
    smoothing starts from vehicle_local_position.az), which runs to 3-4 m/s down: the hard
    landings of docs/DEVNOTES.md. This message makes the topic hold the attitude and thrust the
    vehicle has. None (send nothing) when the thrust or the quaternion is not finite."""
    q = tuple(float(c) for c in q_wxyz)
    if not (all(math.isfinite(c) for c in q) and math.isfinite(thrust_norm)):
        return None
    return (t_us // 1000, sysid, px4.PLANT_COMPID, HANDOVER_TYPE_MASK, list(q), 0.0, 0.0, 0.0,
            float(thrust_norm))


def setpoint_usable(type_mask: int) -> bool:
    """The plant takes a SET_ATTITUDE_TARGET whose body rates and thrust are used (bits 0-2, 6
    clear) and whose attitude is ignored (bit 7 set)."""
    return not (type_mask & 0x47) and bool(type_mask & 0x80)


def received_setpoint(fields) -> tuple:
    """`setpoint_fields`' values as the plant decodes them: (roll, pitch, yaw rate FRD rad/s,
    thrust), float32 values."""
    f = f32
    return f(fields[5]), f(fields[6]), f(fields[7]), f(fields[8])


# ---------------------------------------------------------------- telemetry -> message fields
def heartbeat(tel) -> tuple:
    """HEARTBEAT: quadrotor, PX4, base / custom mode, system status, MAVLink 2 (version 3)."""
    return (2, 12, tel.base_mode, tel.custom_mode, tel.system_status, 3)


def sensor_heartbeat() -> tuple:
    """HEARTBEAT of the F/T sensor device (sysid 1, compid 158 MAV_COMP_ID_PERIPHERAL):
    MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID (8), no modes, ACTIVE, MAVLink 2 (version 3)."""
    return (0, 8, 0, 0, 4, 3)


# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR) as PX4 fills them from its health report
# (src/modules/mavlink/streams/SYS_STATUS.hpp fillOutComponent): a component's bit is "present"
# when the health report has it, "healthy" unless it has an arming-check or health error or
# warning (also when not present), "enabled" when present or unhealthy; PREARM_CHECK healthy
# when the current mode can arm. PX4 SITL's components: gyro, accel, mag, baro, GPS, the
# attitude estimate (ATTITUDE_STABILIZATION and AHRS), the local position estimate
# (XY_POSITION_CONTROL), logging, battery; no RC, no ESC telemetry, no airspeed, no parachute.
SYS_GYRO, SYS_ACCEL, SYS_MAG, SYS_BARO, SYS_DIFF_PRESSURE, SYS_GPS = 1, 2, 4, 8, 16, 32
SYS_ATTITUDE, SYS_XY_POSITION, SYS_MOTORS, SYS_RC = 2048, 16384, 32768, 65536
SYS_AHRS, SYS_LOGGING, SYS_BATTERY, SYS_PREARM_CHECK = 2097152, 16777216, 33554432, 268435456
SYS_REPORTED = (SYS_GYRO | SYS_ACCEL | SYS_MAG | SYS_BARO | SYS_DIFF_PRESSURE | SYS_GPS
                | SYS_ATTITUDE | SYS_XY_POSITION | SYS_MOTORS | SYS_RC | SYS_AHRS | SYS_LOGGING
                | SYS_BATTERY)
"""Every MAV_SYS_STATUS_SENSOR bit PX4's SYS_STATUS stream reports on."""
SYS_PRESENT = (SYS_GYRO | SYS_ACCEL | SYS_MAG | SYS_BARO | SYS_GPS | SYS_ATTITUDE
               | SYS_XY_POSITION | SYS_AHRS | SYS_LOGGING | SYS_BATTERY)
"""The components PX4 SITL's health report has."""
SYS_NEED_ESTIMATE = SYS_GPS | SYS_ATTITUDE | SYS_XY_POSITION | SYS_AHRS
"""Unhealthy until the estimator has a valid (GPS-fused) estimate."""
SYS_RECOVERY_EXTENDED = 1     # MAV_SYS_STATUS_RECOVERY_SYSTEM (the _extended fields)


def sys_status(tel, comm_errors: int) -> tuple:
    """SYS_STATUS as PX4 SITL sends it (bits above): all reported components healthy and
    pre-arm checks passing once the estimate is valid (then MAVSDK's is_global_position_ok,
    is_local_position_ok and is_armable); 16.2 V, 100 % battery; `comm_errors` (bad
    datagrams, capped at 65535); no recovery system (healthy, not present)."""
    health = SYS_REPORTED
    if not tel.estimate_valid:
        health &= ~SYS_NEED_ESTIMATE
    else:
        health |= SYS_PREARM_CHECK
    enabled = SYS_PRESENT | (SYS_REPORTED & ~health)
    return (SYS_PRESENT, enabled, health, 0, 16200, -1, 100, 0, min(comm_errors, 65535), 0, 0,
            0, 0, 0, 0, SYS_RECOVERY_EXTENDED)


def extended_sys_state(tel) -> tuple:
    return (0, tel.landed_state)


def tool_wrench(tel) -> tuple:
    """TOOL_WRENCH: the F/T sample's own time stamp, force FRD N, torque FRD N m."""
    return (tel.wrench_time_us, tel.force_frd_n, tel.torque_frd_nm)


def highres_imu(tel) -> tuple:
    a, g = tel.accel_frd_m_s2, tel.gyro_frd_rad_s
    alt = -tel.position_ned_m[2]
    return (tel.t_us, a[0], a[1], a[2], g[0], g[1], g[2], 0.0, 0.0, 0.0,
            1013.25 * math.exp(-alt / 8434.0), 0.0, alt, 20.0, 0x3F, 0)


def attitude_quaternion(tel) -> tuple:
    """ATTITUDE_QUATERNION as PX4 sends it (streams/ATTITUDE_QUATERNION.hpp): q body FRD -> NED
    (w, x, y, z), body rates FRD rad/s, repr_offset_q all zero (PX4's "no rotation", sent as
    zeros to save bandwidth: not a tailsitter)."""
    q, w = tel.quaternion_wxyz, tel.body_rates_frd_rad_s
    return (tel.t_us // 1000, q[0], q[1], q[2], q[3], w[0], w[1], w[2], (0.0, 0.0, 0.0, 0.0))


def local_position_ned(tel):
    """LOCAL_POSITION_NED as PX4 sends it (streams/LOCAL_POSITION_NED.hpp): position and
    velocity NED about the EKF origin, sent only while xy and v_xy are valid (None = not
    sent)."""
    if not tel.estimate_valid:
        return None
    p, v = tel.position_ned_m, tel.velocity_ned_m_s
    return (tel.t_us // 1000, p[0], p[1], p[2], v[0], v[1], v[2])


def _wrap_2pi(a: float) -> float:
    a = math.fmod(a, 2.0 * math.pi)
    return a + 2.0 * math.pi if a < 0.0 else a


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _int16(x: float) -> int:
    return max(-32768, min(32767, int(x)))


def _uint16(x: float) -> int:
    return max(0, min(65535, int(x)))


def global_position_int(tel, proj, home):
    """GLOBAL_POSITION_INT as PX4 sends it (streams/GLOBAL_POSITION_INT.hpp): the estimate
    projected about `proj` (mission.geo.MapProjection of the mission's [origin]), lat / lon
    degE7 and alt mm AMSL as C casts (truncated), relative_alt above home (above 0 without a
    valid home), velocity NED cm/s, heading cdeg in [0, 36000). None (not sent) while the
    global position is invalid. `home`: sitl_plant.endpoint.home.HomePosition."""
    if not tel.estimate_valid:
        return None
    p, v = tel.position_ned_m, tel.velocity_ned_m_s
    lat, lon, alt = proj.to_global(p)
    rel = alt - home.alt_amsl_m if home is not None and home.valid else alt
    hdg = _uint16(math.degrees(_wrap_2pi(_yaw(tel.quaternion_wxyz))) * 100.0)
    return (tel.t_us // 1000, geo.e7(lat), geo.e7(lon), int(alt * 1000.0), int(rel * 1000.0),
            _int16(v[0] * 100.0), _int16(v[1] * 100.0), _int16(v[2] * 100.0), hdg)


GPS_FIX_TYPE_3D = 3
GPS_SATELLITES = 10        # the SITL GPS (Gazebo classic's gps plugin through simulator_mavlink)
GPS_EPH_M = GPS_EPV_M = 1.0  # its position standard deviations (HIL_GPS eph / epv 100 cm)


def gps_raw_int(tel, proj):
    """GPS_RAW_INT as PX4 SITL sends it (streams/GPS_RAW_INT.hpp, sensor_gps of the SITL GPS):
    3D fix, 10 satellites, eph / epv = HDOP / VDOP * 100 = 100, h_acc / v_acc 1000 mm, lat / lon
    degE7 and alt mm rounded, ground speed cm/s, course over ground cdeg, alt_ellipsoid = alt
    (no geoid model), no heading (yaw 0: the receiver never gives one)."""
    p, v = tel.position_ned_m, tel.velocity_ned_m_s
    lat, lon, alt = proj.to_global(p)
    alt_mm = geo.e7_round(alt * 1e-4)          # round(alt_m * 1e3), half away from zero
    speed = math.hypot(v[0], v[1])
    cog = _uint16(math.degrees(_wrap_2pi(math.atan2(v[1], v[0]))) * 100.0)
    return (tel.t_us, GPS_FIX_TYPE_3D, geo.e7_round(lat), geo.e7_round(lon), alt_mm,
            int(GPS_EPH_M * 100), int(GPS_EPV_M * 100), _uint16(speed * 100.0), cog,
            GPS_SATELLITES, alt_mm, int(GPS_EPH_M * 1e3), int(GPS_EPV_M * 1e3), 0, 0, 0)


def debug_vect(tel) -> tuple:
    f = tel.force_frd_n
    return (b"TOOL_F", tel.wrench_time_us, f[0], f[1], f[2])


def attitude_target(tel) -> tuple:
    w = tel.rates_sp_frd_rad_s
    mask = 128 if tel.mode == "OFFBOARD" else 0
    return (tel.t_us // 1000, mask, tel.attitude_sp_wxyz, w[0], w[1], w[2], tel.thrust_sp_norm)


def odometry(tel) -> tuple:
    """ODOMETRY as PX4 >= 1.14 sends it (streams/ODOMETRY.hpp on EKF2's vehicle_odometry:
    pose_frame NED, velocity_frame NED): frame_id and child_frame_id MAV_FRAME_LOCAL_NED (1: the
    velocity is NED, not body), position / velocity NED, q body FRD -> NED, body rates FRD,
    covariances NaN (PX4 fills the diagonals with EKF2's variances, the rest NaN; the plant's
    estimate has none), reset_counter 0 (the plant's estimate never resets), estimator_type
    MAV_ESTIMATOR_TYPE_AUTOPILOT (8), quality 100 when the estimate is valid,
    time_usec = t_us."""
    p, v, q, w = (tel.position_ned_m, tel.velocity_ned_m_s, tel.quaternion_wxyz,
                  tel.body_rates_frd_rad_s)
    return (tel.t_us, 1, 1, p[0], p[1], p[2], q, v[0], v[1], v[2], w[0], w[1], w[2],
            NAN_COVARIANCE, NAN_COVARIANCE, 0, 8, 100 if tel.estimate_valid else 0)


def home_position(tel, home=None):
    """HOME_POSITION as PX4 sends it (streams/HOME_POSITION.hpp): only with a valid home (None
    = not sent), lat / lon degE7 and alt mm as C casts, local x, y, z, q the attitude at home,
    approach 0, time_usec = when home was set. `home`: sitl_plant.endpoint.home.HomePosition;
    None: PX4 SITL's default home at tel.home_ned_m (tests)."""
    if home is None:
        h = tel.home_ned_m
        return (SITL_HOME_LAT_E7, SITL_HOME_LON_E7, SITL_HOME_ALT_MM, h[0], h[1], h[2],
                (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, tel.t_us)
    if not home.valid:
        return None
    h = home.ned_m
    return (geo.e7(home.lat_deg), geo.e7(home.lon_deg), int(home.alt_amsl_m * 1e3), h[0], h[1],
            h[2], home.q_wxyz, 0.0, 0.0, 0.0, home.t_us)


# ---------------------------------------------------------------- the rest of PX4's ONBOARD set
def _euler(q) -> tuple:
    """(roll, pitch, yaw) rad of q body FRD -> NED, ZYX as PX4's matrix::Eulerf."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sp = 2.0 * (w * y - z * x)
    pitch = math.asin(max(-1.0, min(1.0, sp)))
    return roll, pitch, math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def attitude(tel) -> tuple:
    """ATTITUDE (streams/ATTITUDE.hpp): Euler angles of the attitude estimate, body rates FRD."""
    r, p, y = _euler(tel.quaternion_wxyz)
    w = tel.body_rates_frd_rad_s
    return (tel.t_us // 1000, r, p, y, w[0], w[1], w[2])


ISA_P0_HPA = 1013.25
ISA_T0_K = 288.15
ISA_LAPSE_K_M = 0.0065


def pressure_hpa(alt_amsl_m: float) -> float:
    """ISA pressure at an altitude AMSL, hPa (troposphere), as PX4 SITL's barometer models it."""
    return ISA_P0_HPA * (1.0 - ISA_LAPSE_K_M * alt_amsl_m / ISA_T0_K) ** 5.2561


def altitude(tel, proj, home):
    """ALTITUDE (streams/ALTITUDE.hpp): monotonic and AMSL altitude of the estimate, local
    (-z), relative to home (NaN without one), terrain and bottom clearance NaN (no distance
    sensor). None without a valid estimate (PX4: no local position)."""
    if not tel.estimate_valid:
        return None
    z = tel.position_ned_m[2]
    amsl = proj.alt0_amsl_m - z
    rel = amsl - home.alt_amsl_m if home is not None and home.valid else math.nan
    return (tel.t_us, amsl, amsl, -z, rel, math.nan, math.nan)


def vfr_hud(tel, proj):
    """VFR_HUD (streams/VFR_HUD.hpp): airspeed = ground speed (no airspeed sensor, no wind),
    heading deg [0, 360), throttle % of the thrust setpoint while armed, AMSL altitude, climb
    rate -v_z. None without a valid estimate."""
    if not tel.estimate_valid:
        return None
    v = tel.velocity_ned_m_s
    gs = math.hypot(v[0], v[1])
    hdg = int(math.degrees(_wrap_2pi(_yaw(tel.quaternion_wxyz)))) % 360
    thr = _uint16(round(100.0 * tel.thrust_sp_norm)) if tel.armed else 0
    return (gs, gs, hdg, thr, proj.alt0_amsl_m - tel.position_ned_m[2], -v[2])


PWM_DISARMED_US, PWM_MIN_US, PWM_MAX_US = 900, 1000, 2000
"""PX4 SITL's PWM_MAIN_DISn / MINn / MAXn: SERVO_OUTPUT_RAW's values, us."""


def servo_output_raw(tel, motors) -> tuple:
    """SERVO_OUTPUT_RAW port 0 (streams/SERVO_OUTPUT_RAW.hpp on actuator_outputs): the four
    motor commands in [0, 1] as PWM (disarmed 900 us, 1000 + 1000 u armed), the rest 0."""
    if tel.armed:
        us = [int(round(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * max(0.0, min(1.0, u))))
              for u in motors]
    else:
        us = [PWM_DISARMED_US] * len(motors)
    us = (us + [0] * 16)[:16]
    return (tel.t_us & 0xFFFFFFFF, 0, *us)


def position_target_local_ned(tel, sp):
    """POSITION_TARGET_LOCAL_NED (streams/POSITION_TARGET_LOCAL_NED.hpp on
    vehicle_local_position_setpoint): the position controller's setpoint (pos, vel, acc NED, yaw,
    yaw rate; NaN = unset -> its POSITION_TARGET_TYPEMASK bit), MAV_FRAME_LOCAL_NED. `sp`: the
    13 numbers, or None while the position controller does not run (not sent)."""
    if sp is None:
        return None
    mask = 0
    for i, bit in enumerate((1, 2, 4, 8, 16, 32, 64, 128, 256)):
        if not math.isfinite(sp[i]):
            mask |= bit
    if not math.isfinite(sp[9]):
        mask |= 1024
    if not math.isfinite(sp[10]):
        mask |= 2048
    return (tel.t_us // 1000, 1, mask, *sp[:11])


ESTIMATOR_FLAGS_OK = 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512
"""ESTIMATOR_ATTITUDE, VELOCITY_HORIZ / _VERT, POS_HORIZ_REL / _ABS, POS_VERT_ABS,
PRED_POS_HORIZ_REL / _ABS: what EKF2 reports with GPS fused."""


def estimator_status(tel) -> tuple:
    """ESTIMATOR_STATUS (streams/ESTIMATOR_STATUS.hpp): the solution flags (none before the
    estimate is valid), test ratios 0 (the plant's estimate has no innovations), accuracies the
    SITL GPS's eph / epv."""
    flags = ESTIMATOR_FLAGS_OK if tel.estimate_valid else 0
    return (tel.t_us, flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, GPS_EPH_M, GPS_EPV_M)


BATTERY_CELLS, BATTERY_CELL_MV = 4, 4050
"""The plant's battery: 4S at 4.05 V a cell (16.2 V, SYS_STATUS's), never draining."""


def battery_status(tel) -> tuple:
    """BATTERY_STATUS (streams/BATTERY_STATUS.hpp): id 0, MAV_BATTERY_FUNCTION_ALL, LiPo,
    temperature unknown (INT16_MAX), the cells, current / consumption unknown (-1), 100 %,
    MAV_BATTERY_CHARGE_STATE_OK."""
    cells = [BATTERY_CELL_MV] * BATTERY_CELLS + [65535] * (10 - BATTERY_CELLS)
    return (0, 0, 1, 32767, cells, -1, -1, -1, 100, 0, 1, [0, 0, 0, 0], 0, 0)


STANDARD_MODES = {"POSCTL": 1, "ALTCTL": 2, "RTL": 3, "MISSION": 4, "LAND": 5, "TAKEOFF": 6}
"""MAV_STANDARD_MODE of PX4's modes (commander/ModeUtil/standard_modes.hpp); others 0."""


def current_mode(tel, intended_custom_mode: int) -> tuple:
    """CURRENT_MODE (streams/CURRENT_MODE.hpp): the standard mode, custom mode and the custom
    mode the user asked for last."""
    return (STANDARD_MODES.get(tel.mode, 0), tel.custom_mode, intended_custom_mode)


SYSTEM_TIME_EPOCH_US = 1_767_225_600_000_000
"""2026-01-01T00:00:00Z: SYSTEM_TIME's Unix time at the plant's boot (deterministic; PX4 sends
its host's clock)."""


def system_time(tel) -> tuple:
    return (SYSTEM_TIME_EPOCH_US + tel.t_us, tel.t_us // 1000)


def scaled_pressure(tel, proj) -> tuple:
    """SCALED_PRESSURE (streams/SCALED_PRESSURE.hpp, the first baro): ISA pressure hPa at the
    estimate's AMSL altitude, temperature cdegC of the ISA there, no differential pressure."""
    amsl = proj.alt0_amsl_m - tel.position_ned_m[2]
    t_c = ISA_T0_K - ISA_LAPSE_K_M * amsl - 273.15
    return (tel.t_us // 1000, pressure_hpa(amsl), 0.0, _int16(round(t_c * 100.0)), 0)


def vibration(tel, accel_noise_m_s2: float) -> tuple:
    """VIBRATION (streams/VIBRATION.hpp, vehicle_imu_status accel_vibration_metric: the mean
    |delta a| between samples): sqrt(2) sigma of the accelerometer noise per axis; no clipping."""
    v = math.sqrt(2.0) * accel_noise_m_s2
    return (tel.t_us, v, v, v, 0, 0, 0)


def gps_global_origin(tel, proj, ref_us: int | None = None):
    """GPS_GLOBAL_ORIGIN (streams/GPS_GLOBAL_ORIGIN.hpp): the estimator's origin, degE7 / mm,
    once the estimate is valid; time_usec = when the origin was set (ref_timestamp; None: now)."""
    if not tel.estimate_valid:
        return None
    return (geo.e7(proj.lat0_deg), geo.e7(proj.lon0_deg), int(proj.alt0_amsl_m * 1000.0),
            tel.t_us if ref_us is None else int(ref_us))


def ping(tel, seq: int) -> tuple:
    """PING (streams/PING.hpp): PX4's own time, a sequence number, to everyone (target 0)."""
    return (tel.t_us, seq & 0xFFFFFFFF, 0, 0)


def timesync_request(tel) -> tuple:
    """TIMESYNC PX4 initiates (Timesync::send_timesync, 10 Hz on ONBOARD): tc1 = 0, ts1 its
    boot time in ns."""
    return (0, tel.t_us * 1000)


CAP_MISSION_FLOAT, CAP_PARAM_FLOAT, CAP_MISSION_INT, CAP_COMMAND_INT = 1, 2, 4, 8
CAP_PARAM_ENCODE_BYTEWISE, CAP_FTP, CAP_SET_ATTITUDE_TARGET = 16, 32, 64
CAP_SET_POSITION_TARGET_LOCAL_NED, CAP_FLIGHT_TERMINATION, CAP_MAVLINK2 = 128, 2048, 8192
CAP_MISSION_FENCE, CAP_MISSION_RALLY = 16384, 32768
PX4_CAPABILITIES = (CAP_MISSION_FLOAT | CAP_MISSION_INT | CAP_PARAM_FLOAT | CAP_COMMAND_INT
                    | CAP_PARAM_ENCODE_BYTEWISE | CAP_FTP | CAP_SET_ATTITUDE_TARGET
                    | CAP_SET_POSITION_TARGET_LOCAL_NED | CAP_FLIGHT_TERMINATION | CAP_MAVLINK2
                    | CAP_MISSION_FENCE | CAP_MISSION_RALLY)
"""Mavlink::send_autopilot_capabilities (mavlink_main.cpp): 59647, what PX4 SITL sends."""
PLANT_CAPABILITIES = PX4_CAPABILITIES & ~(CAP_FTP | CAP_FLIGHT_TERMINATION)
"""PX4's less what the plant does not implement (MAVLink FTP, flight termination): 57567."""
PLANT_UID = 0x4145524F   # "AERO"
SITL_BOARD_VERSION = 1   # px4_board_version() of px4_sitl_default


def os_version() -> int:
    """px4_os_version() on POSIX: the host kernel's release (uname) as major.minor.patch,
    FIRMWARE_VERSION_TYPE_OFFICIAL (0xFF) in the low byte."""
    import platform
    import re
    m = re.match(r"(\d+)(?:\.(\d+))?(?:\.(\d+))?", platform.release())
    a, b, c = ((int(x) if x else 0) for x in m.groups()) if m else (0, 0, 0)
    return ((a & 0xFF) << 24) | ((b & 0xFF) << 16) | ((c & 0xFF) << 8) | 0xFF


def autopilot_version(_tel=None, sysid: int = 1) -> tuple:
    """AUTOPILOT_VERSION as PX4 SITL sends it (send_autopilot_capabilities): PX4's capabilities
    less FTP and flight termination, the version, the host OS version, board 1; uid and uid2
    offset by the system id - 1 as PX4 SITL does (instances differ, the first is unchanged)."""
    k = max(0, int(sysid) - 1)
    uid2 = [k & 0xFF] + [0] * 17
    return (PLANT_CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, os_version(),
            SITL_BOARD_VERSION, [0] * 8, [0] * 8, [0] * 8, 0, 0, PLANT_UID + k, uid2)


def protocol_version() -> tuple:
    """PROTOCOL_VERSION (Mavlink::send_protocol_version): MAVLink 2 (200), 100 .. 203, no
    hashes."""
    return (200, 100, 203, [0] * 8, [0] * 8)


LOG_ONLY_EVENTS = ("failsafe",)
"""The plant's event kinds logged (/events) but not sent as STATUSTEXT: of a failsafe PX4 sends
only "Failsafe activated" (a "commander" event); the plant's "failsafe" events name the cause for
the log."""
LOG_ONLY_TEXT_PREFIXES = ("Mode changed to ",)
"""... and the texts: PX4 sends no "Mode changed to ..." (the mode is in the HEARTBEAT and
CURRENT_MODE); the plant keeps them in /events as kind "mode" (docs/LOG.md)."""


def log_only(name: str, text: str) -> bool:
    """An event the log keeps but no STATUSTEXT carries (LOG_ONLY_EVENTS, LOG_ONLY_TEXT_PREFIXES).
    The endpoint and the in-process link loop both follow it."""
    return name in LOG_ONLY_EVENTS or text.startswith(LOG_ONLY_TEXT_PREFIXES)


COLLISION_TEXT_PREFIXES = ("collision: ", "hard landing: ")
"""How the plant's collision events start their text (sitl_plant.physics: the body sphere or an
arm end on the surface or the ground, a hard landing); STATUSTEXT carries the text, not the
event's name."""


SATURATION_TEXT_PREFIXES = ("roll saturated: ", "pitch saturated: ", "yaw saturated: ",
                            "thrust saturated: ")
"""How the plant's saturation events start their text (the first physics step of each axis at
its limit, sitl_plant.physics); the offboard names them in an abort they came before."""


def is_saturation_text(text: str) -> bool:
    """Whether a whole STATUSTEXT text is the plant's report of an actuator at its limit."""
    return text.startswith(SATURATION_TEXT_PREFIXES)


def collision_reason(text: str):
    """The abort reason ("collision: ...") of a whole STATUSTEXT text that reports a collision,
    else None."""
    if text.startswith(COLLISION_TEXT_PREFIXES[0]):
        return text
    if text.startswith(COLLISION_TEXT_PREFIXES[1]):
        return "collision: " + text
    return None


STATUSTEXT_CHUNK = 50
"""STATUSTEXT's text field, bytes: a longer text goes as chunks of this (MAVLink 2 id/chunk_seq)."""


def statustext_chunks(text: str) -> list[bytes]:
    """The STATUSTEXT texts that carry `text` (UTF-8): one whole one when it fits (id 0), else
    50-byte chunks, the last one shorter (an empty one after an exact multiple ends the text)."""
    raw = text.encode("utf-8", errors="replace")
    if len(raw) <= STATUSTEXT_CHUNK:
        return [raw]
    chunks = [raw[i:i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
    if len(chunks[-1]) == STATUSTEXT_CHUNK:
        chunks.append(b"")
    return chunks

