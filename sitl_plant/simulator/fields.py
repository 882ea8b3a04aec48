"""The field rules of the simulator link as PX4's simulator_mavlink module reads them (pure).

PX4 source (main of 2026-03): src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp
(`update_sensors`, `handle_message_hil_gps`, `handle_message_hil_state_quaternion`,
`actuator_controls_from_outputs`), src/lib/atmosphere/atmosphere.cpp. Each builder returns the
constructor arguments of the pymavlink message in its fieldnames order. Units: SI in, MAVLink's
units out (the docstrings say which); frames body FRD and world NED.
"""

from __future__ import annotations

import math

__all__ = ["mocap_odometry", "ACCEL_BITS", "GYRO_BITS", "MAG_BITS", "BARO_BITS", "DIFF_PRESS_BITS", "ONE_G",
           "MODE_FLAG_SAFETY_ARMED", "FLAG_LOCKSTEP", "fields_updated", "isa_pressure_pa",
           "pressure_altitude_m", "isa_temperature_c", "hil_sensor", "hil_gps",
           "hil_state_quaternion", "actuator_command", "COG_UNKNOWN", "SENSOR_ID_PRIMARY"]

# SimulatorMavlink.hpp `enum class SensorSource`: PX4 takes a sensor's fields only when all of
# its bits are set ((fields_updated & X) == X)
ACCEL_BITS = 0b111                 # xacc, yacc, zacc (bits 0-2)
GYRO_BITS = 0b111000               # xgyro, ygyro, zgyro (bits 3-5)
MAG_BITS = 0b111000000             # xmag, ymag, zmag (bits 6-8)
BARO_BITS = 0b1101000000000        # abs_pressure (9), pressure_alt (11), temperature (12)
DIFF_PRESS_BITS = 0b10000000000    # diff_pressure (bit 10)

SENSOR_ID_PRIMARY = 0
"""HIL_SENSOR id: PX4 sets its lockstep clock from the HIL_SENSOR with id 0 only (accel 0 and
gyro 0 are its simulated FIFO devices)."""
MODE_FLAG_SAFETY_ARMED = 128
"""HIL_ACTUATOR_CONTROLS mode: MAV_MODE_FLAG_SAFETY_ARMED (PX4: mode_flag_armed)."""
FLAG_LOCKSTEP = 1
"""HIL_ACTUATOR_CONTROLS flags bit 0: PX4 was built with its lockstep scheduler."""
COG_UNKNOWN = 65535
"""HIL_GPS cog when the course is unknown (PX4 maps it to NaN)."""
COG_MIN_SPEED_M_S = 0.01
"""Below this ground speed the course is sent as unknown, m/s."""

ONE_G = 9.80665
"""PX4's CONSTANTS_ONE_G (src/lib/geo/geo.h), m/s^2: atmosphere.cpp uses it."""
_R_AIR = 287.1          # kAirGasConstant, J/(kg K)
_T0_K = 288.15          # kTempRefKelvin = 15 - (-273.15)
_LAPSE = -6.5 / 1000.0  # kTempGradient, K/m
_P0_PA = 101325.0       # kPressRefSeaLevelPa


def isa_pressure_pa(alt_amsl_m: float) -> float:
    """atmosphere::getPressureFromAltitude: the ISA troposphere's pressure at an altitude above
    mean sea level, Pa."""
    return _P0_PA * ((alt_amsl_m * _LAPSE + _T0_K) / _T0_K) ** (-ONE_G / (_LAPSE * _R_AIR))


def pressure_altitude_m(pressure_pa: float, sea_level_pa: float = _P0_PA) -> float:
    """atmosphere::getAltitudeFromPressure (the inverse, as PX4's vehicle_air_data uses it with
    SENS_BARO_QNH 1013.25 hPa), m."""
    ratio = pressure_pa / sea_level_pa
    return ((ratio ** (-(_LAPSE * _R_AIR) / ONE_G)) * _T0_K - _T0_K) / _LAPSE


def isa_temperature_c(alt_amsl_m: float) -> float:
    """atmosphere::getStandardTemperatureAtAltitude, deg C."""
    return 15.0 + _LAPSE * alt_amsl_m


def fields_updated(mag: bool, baro: bool) -> int:
    """HIL_SENSOR fields_updated: accelerometer and gyroscope always, the magnetometer and the
    barometer (pressure, pressure altitude, temperature) when they have a new sample. The
    differential-pressure bit is never set: a multicopter has no airspeed sensor (PX4 publishes
    differential_pressure only with bit 10)."""
    b = ACCEL_BITS | GYRO_BITS
    if mag:
        b |= MAG_BITS
    if baro:
        b |= BARO_BITS
    return b


ACCEL_RANGE_M_S2 = 32767 * ONE_G / 2048.0
"""PX4's simulated accelerometer 0 is an int16 FIFO at ONE_G / 2048 per count (16 g range,
SimulatorMavlink::update_sensors): the plant saturates the sample there, as the sensor would."""
GYRO_RANGE_RAD_S = 32767 * math.radians(2000.0 / 32768.0)
"""PX4's simulated gyroscope 0: int16 FIFO at 2000/32768 deg/s per count (2000 deg/s range)."""


def _sat(x: float, r: float) -> float:
    return -r if x < -r else (r if x > r else x)


def hil_sensor(t_us: int, accel_frd_m_s2, gyro_frd_rad_s, mag_frd_gauss, pressure_pa: float,
               temperature_c: float, bits: int, sensor_id: int = SENSOR_ID_PRIMARY) -> tuple:
    """HIL_SENSOR: time_usec (PX4's clock), specific force body FRD m/s^2 (saturated at
    ACCEL_RANGE_M_S2), body rates FRD rad/s (at GYRO_RANGE_RAD_S), magnetic field body FRD gauss,
    abs_pressure hPa (PX4 multiplies by 100), diff_pressure 0 hPa, pressure_alt m (from the
    pressure, as PX4 would compute it), temperature deg C, fields_updated, id."""
    ra, rg = ACCEL_RANGE_M_S2, GYRO_RANGE_RAD_S
    a = (_sat(accel_frd_m_s2[0], ra), _sat(accel_frd_m_s2[1], ra), _sat(accel_frd_m_s2[2], ra))
    g = (_sat(gyro_frd_rad_s[0], rg), _sat(gyro_frd_rad_s[1], rg), _sat(gyro_frd_rad_s[2], rg))
    m = mag_frd_gauss
    return (int(t_us), a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
            pressure_pa * 0.01, 0.0, pressure_altitude_m(pressure_pa), temperature_c,
            int(bits), int(sensor_id))


def _round_e7(deg: float) -> int:
    x = deg * 1e7
    return int(math.floor(x + 0.5)) if x >= 0 else -int(math.floor(-x + 0.5))


def _i16(x: float) -> int:
    v = int(round(x))
    return -32768 if v < -32768 else (32767 if v > 32767 else v)


def _u16(x: float, top: int = 65535) -> int:
    v = int(round(x))
    return 0 if v < 0 else (top if v > top else v)


def hil_gps(t_us: int, lat_deg: float, lon_deg: float, alt_amsl_m: float, vel_ned_m_s,
            eph_m: float, epv_m: float, satellites: int, fix_type: int = 3) -> tuple:
    """HIL_GPS: time_usec, fix_type (3 = 3D), lat / lon degE7, alt mm AMSL, eph / epv cm (PX4
    multiplies by 1e-2 into m), vel (ground speed) cm/s, vn / ve / vd cm/s, cog cdeg in
    [0, 36000) from the NED velocity (COG_UNKNOWN below COG_MIN_SPEED_M_S), satellites_visible
    (PX4's satellites_used), id 0, yaw 0 (not available)."""
    vn, ve, vd = vel_ned_m_s
    speed = math.hypot(vn, ve)
    if speed >= COG_MIN_SPEED_M_S:
        cog = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000
    else:
        cog = COG_UNKNOWN
    return (int(t_us), int(fix_type), _round_e7(lat_deg), _round_e7(lon_deg),
            int(round(alt_amsl_m * 1000.0)), _u16(eph_m * 100.0, 65534),
            _u16(epv_m * 100.0, 65534), _u16(speed * 100.0, 65534), _i16(vn * 100.0),
            _i16(ve * 100.0), _i16(vd * 100.0), cog, int(satellites), 0, 0)


def hil_state_quaternion(t_us: int, quat_wxyz, rates_frd_rad_s, lat_deg: float, lon_deg: float,
                         alt_amsl_m: float, vel_ned_m_s, accel_ned_m_s2) -> tuple:
    """HIL_STATE_QUATERNION (ground truth; PX4 publishes it as its *_groundtruth topics):
    attitude body FRD -> NED (w, x, y, z), body rates FRD rad/s, lat / lon degE7, alt mm AMSL,
    velocity NED cm/s, airspeeds cm/s (|v|: no wind), acceleration NED in mG as MAVLink
    defines it (PX4 reads it / 1000 into its ground-truth ax / ay / az)."""
    q, w, v, acc = quat_wxyz, rates_frd_rad_s, vel_ned_m_s, accel_ned_m_s2
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    mg = 1000.0 / ONE_G
    return (int(t_us), (q[0], q[1], q[2], q[3]), w[0], w[1], w[2], _round_e7(lat_deg),
            _round_e7(lon_deg), int(round(alt_amsl_m * 1000.0)), _i16(v[0] * 100.0),
            _i16(v[1] * 100.0), _i16(v[2] * 100.0), _u16(speed * 100.0), _u16(speed * 100.0),
            _i16(acc[0] * mg), _i16(acc[1] * mg), _i16(acc[2] * mg))


MAV_FRAME_LOCAL_NED = 1
MAV_ESTIMATOR_TYPE_VISION = 2
NAN = float("nan")


def mocap_odometry(t_us: int, pos_ned_m, quat_wxyz, pos_sigma_m: float, att_sigma_rad: float):
    """ODOMETRY constructor arguments of a motion-capture pose for PX4's simulator_mavlink
    (SimulatorMavlink::handle_message_odometry -> vehicle_visual_odometry, EKF2's external
    vision): frame_id MAV_FRAME_LOCAL_NED (PX4: POSE_FRAME_NED), position NED m, q body FRD ->
    NED (w, x, y, z), velocity and rates NaN (pose only; PX4 skips non-finite ones), the pose
    covariance's diagonal the stated variances (PX4 reads entries 0, 6, 11 and 15, 18, 20 when
    estimator_type is not NAIVE), estimator_type MAV_ESTIMATOR_TYPE_VISION (PX4 publishes
    VISION / VIO / NAIVE / UNKNOWN as vehicle_visual_odometry, the one EKF2 fuses, and MOCAP as
    vehicle_mocap_odometry, which EKF2 never reads), quality 100.
    PX4 stamps the sample with its own clock on arrival (timestamp_sample = now)."""
    pv = max(pos_sigma_m, 1e-4) ** 2
    av = max(att_sigma_rad, 1e-4) ** 2
    cov = [NAN] * 21
    cov[0] = cov[6] = cov[11] = pv
    cov[15] = cov[18] = cov[20] = av
    return (int(t_us), MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_NED,
            float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2]),
            [float(v) for v in quat_wxyz], NAN, NAN, NAN, NAN, NAN, NAN, cov, [NAN] * 21,
            0, MAV_ESTIMATOR_TYPE_VISION, 100)


def actuator_command(controls, mode: int, flags: int, n_motors: int = 4):
    """HIL_ACTUATOR_CONTROLS -> (armed, lockstep, motor commands x[0..n-1] in [0, 1]).

    PX4 (actuator_controls_from_outputs) fills controls[i] with actuator_outputs_sim only while
    armed (PWMSim scales non-reversible motors to [0, 1]; MotorN is output N = PWM_MAIN_FUNCn
    101 + i); disarmed it sends zeros. Here: not armed -> all motors off; a command that is not
    finite is off (0); the rest clamped to [0, 1]."""
    armed = bool(int(mode) & MODE_FLAG_SAFETY_ARMED)
    lockstep = bool(int(flags) & FLAG_LOCKSTEP)
    if not armed:
        return False, lockstep, (0.0,) * n_motors
    out = []
    for i in range(n_motors):
        c = float(controls[i])
        out.append(0.0 if not math.isfinite(c) else (0.0 if c < 0.0 else (1.0 if c > 1.0 else c)))
    return True, lockstep, tuple(out)
