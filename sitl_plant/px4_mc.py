"""PX4's multicopter position and attitude controllers, as stock PX4 (v1.14) runs them.

PositionControl, ControlMath, MulticopterPositionControl, Takeoff and AttitudeControl in our own
Python; what was read where, and what is not modelled: docs/DEVNOTES.md "PX4 in the plant".
AttitudeControl runs in PX4's float32 (its golden vectors: sitl_plant.px4_conformance).
Kernels' numba style on the rows MS (STATE: state, outputs), MP (PARAMS: parameters, `setup`),
SP (SETPOINT, NaN = unset): `mission.jit.Record`s, numpy structured rows when compiled,
`__slots__` rows interpreted; a caller passes a table's row (`T[0]`).
"""

from __future__ import annotations

import math

import numpy as np

from aerotool.mission.model import G_M_S2

from aerotool.mission.jit import ENABLED, Record, b1, f8, i8, njit as _jit

__all__ = ["SETPOINT", "STATE", "PARAMS", "new_state", "new_setpoint", "setup", "reset",
           "reset_armed", "set_setpoint", "write_setpoint", "setpoint_tuple", "unset",
           "constrain_xy",
           "limit_tilt", "bodyz_to_attitude", "quat_from_matrix", "position_control",
           "attitude_control", "attitude_rates", "ATT_ROUNDING_VARIANTS",
           "ATT_ROUNDING_ULPS", "takeoff_update", "fly", "TKO_DISARMED", "TKO_SPOOLUP",
           "TKO_READY", "TKO_RAMPUP", "TKO_FLIGHT"]

ONE_G = G_M_S2
FLT_EPSILON = 1.1920929e-07
TILT_SLEW_RAD_S = 0.2            # MulticopterPositionControl: _tilt_limit_slew_rate.setSlewRate(.2f)
WANT_TAKEOFF_SETPOINT_AGE_S = 1.0  # offboard: want_takeoff needs a setpoint younger than 1 s
DT_MIN_S, DT_MAX_S = 0.002, 0.04   # MulticopterPositionControl::Run's dt clamp

# takeoff states (TakeoffState in Takeoff.hpp; STATE.tko_state)
TKO_DISARMED, TKO_SPOOLUP, TKO_READY, TKO_RAMPUP, TKO_FLIGHT = 0, 1, 2, 3, 4

SETPOINT = Record("Px4TrajectorySetpoint", (
    f8("position_ned_m", "m", "position, NED (NaN: unset)", 3),
    f8("velocity_ned_m_s", "m/s", "velocity, NED (NaN: unset)", 3),
    f8("acceleration_ned_m_s2", "m/s^2", "acceleration, NED (NaN: unset)", 3),
    f8("yaw_rad", "rad", "heading (NaN: unset)"),
    f8("yawspeed_rad_s", "rad/s", "yaw rate (NaN: unset)"),
), "A trajectory_setpoint (sitl_plant.setpoint.TrajectorySetpoint; one row), NaN = unset.")

STATE = Record("Px4McState", (
    f8("vel_int", "m/s^2", "velocity integral (PositionControl::_vel_int), NED", 3),
    f8("vel_prev", "m/s", "the previous velocity (the derivative's difference), NED", 3),
    b1("has_prev", "vel_prev holds a sample"),
    f8("vel_dot", "m/s^2", "filtered velocity derivative (MPC_VELD_LP), NED", 3),
    f8("tilt_lim", "rad", "the slewed tilt limit"),
    i8("tko_state", "Takeoff's state: TKO_DISARMED ... TKO_FLIGHT"),
    f8("tko_progress", "", "Takeoff's ramp progress in [0, 1]"),
    f8("armed_since", "s", "arming time (COM_SPOOLUP_TIME counts from it)"),
    f8("vel_sp", "m/s", "PositionControl's velocity setpoint, NED", 3),
    f8("acc_sp", "m/s^2", "its acceleration setpoint, NED", 3),
    f8("thr_sp", "", "its normalised thrust vector, NED", 3),
    f8("yaw_sp", "rad", "its heading setpoint"),
    f8("yawspeed_sp", "rad/s", "its yaw-rate feed-forward"),
    f8("q_sp", "", "attitude setpoint (w, x, y, z), body FRD -> NED", 4),
    f8("thrust", "", "collective normalised thrust"),
    f8("rate_sp", "rad/s", "AttitudeControl's body-rate setpoint, FRD", 3),
    b1("valid", "the last PositionControl update was valid"),
), "PX4's position and attitude controllers' state and their outputs of the last update "
   "(one row).")

PARAMS = Record("Px4McParams", (
    f8("pos_p", "1/s", "MPC_XY_P, MPC_XY_P, MPC_Z_P", 3),
    f8("vel_p", "1/s", "MPC_{XY,Z}_VEL_P_ACC (x, y, z)", 3),
    f8("vel_i", "1/s^2", "MPC_{XY,Z}_VEL_I_ACC", 3),
    f8("vel_d", "", "MPC_{XY,Z}_VEL_D_ACC", 3),
    f8("xy_vel_max", "m/s", "MPC_XY_VEL_MAX"),
    f8("z_vel_max_up", "m/s", "MPC_Z_VEL_MAX_UP"),
    f8("z_vel_max_dn", "m/s", "MPC_Z_VEL_MAX_DN"),
    f8("tilt_air", "rad", "MPC_TILTMAX_AIR"),
    f8("tilt_lnd", "rad", "MPC_TILTMAX_LND (at most MPC_TILTMAX_AIR)"),
    f8("thr_min", "", "MPC_THR_MIN"),
    f8("thr_max", "", "MPC_THR_MAX"),
    f8("thr_hover", "", "MPC_THR_HOVER (or the plant's own, `setup`)"),
    f8("thr_xy_marg", "", "MPC_THR_XY_MARG"),
    b1("acc_decouple", "MPC_ACC_DECOUPLE"),
    f8("veld_lp", "Hz", "MPC_VELD_LP"),
    f8("tko_ramp_t", "s", "MPC_TKO_RAMP_T"),
    f8("spoolup_t", "s", "COM_SPOOLUP_TIME"),
    f8("att_p", "1/s", "MC_ROLL_P, MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT", 3),
    f8("yaw_w", "", "MC_YAW_WEIGHT, clamped to [0, 1]"),
    f8("rate_max", "rad/s", "MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX", 3),
), "PX4's position and attitude controllers' parameters in SI units (one row; `setup`).")

_clear_state = STATE.clear


def new_state(params):
    """A fresh controller: a one-row STATE table (numpy when compiled), `reset` on params (a
    PARAMS row)."""
    T = STATE.table(1, ENABLED)
    reset(T[0], params)
    return T


def new_setpoint():
    """A one-row SETPOINT table, every field unset (NaN)."""
    T = SETPOINT.table(1, ENABLED)
    unset(T[0])
    return T


def setup(px4, hover_thrust: float | None = None, compiled: bool = ENABLED):
    """A one-row PARAMS table (numpy when `compiled`) from a mission's [px4] section;
    `hover_thrust` overrides MPC_THR_HOVER (see above)."""
    T = PARAMS.table(1, compiled)
    P = T[0]
    P.pos_p[:] = _floats(px4.MPC_XY_P, px4.MPC_XY_P, px4.MPC_Z_P)
    P.vel_p[:] = _floats(px4.MPC_XY_VEL_P_ACC, px4.MPC_XY_VEL_P_ACC, px4.MPC_Z_VEL_P_ACC)
    P.vel_i[:] = _floats(px4.MPC_XY_VEL_I_ACC, px4.MPC_XY_VEL_I_ACC, px4.MPC_Z_VEL_I_ACC)
    P.vel_d[:] = _floats(px4.MPC_XY_VEL_D_ACC, px4.MPC_XY_VEL_D_ACC, px4.MPC_Z_VEL_D_ACC)
    P.xy_vel_max = float(px4.MPC_XY_VEL_MAX)
    P.z_vel_max_up = float(px4.MPC_Z_VEL_MAX_UP)
    P.z_vel_max_dn = float(px4.MPC_Z_VEL_MAX_DN)
    P.tilt_air = math.radians(px4.MPC_TILTMAX_AIR)
    P.tilt_lnd = math.radians(min(px4.MPC_TILTMAX_LND, px4.MPC_TILTMAX_AIR))
    P.thr_min = float(px4.MPC_THR_MIN)
    P.thr_max = float(px4.MPC_THR_MAX)
    hover = px4.MPC_THR_HOVER if hover_thrust is None else hover_thrust
    P.thr_hover = float(min(max(hover, px4.MPC_THR_MIN), px4.MPC_THR_MAX))
    P.thr_xy_marg = float(px4.MPC_THR_XY_MARG)
    P.acc_decouple = bool(px4.MPC_ACC_DECOUPLE)
    P.veld_lp = float(px4.MPC_VELD_LP)
    P.tko_ramp_t = float(px4.MPC_TKO_RAMP_T)
    P.spoolup_t = float(px4.COM_SPOOLUP_TIME)
    # AttitudeControl::setProportionalGain: the yaw gain compensated for the yaw weight
    # (float32, as PX4 divides)
    w = min(max(np.float32(px4.MC_YAW_WEIGHT), np.float32(0.0)), np.float32(1.0))
    yaw_p = float(np.float32(px4.MC_YAW_P) / w) if w > np.float32(1e-4) else px4.MC_YAW_P
    w = float(w)
    P.att_p[:] = _floats(px4.MC_ROLL_P, px4.MC_PITCH_P, yaw_p)
    P.yaw_w = w
    P.rate_max[:] = _floats(math.radians(px4.MC_ROLLRATE_MAX), math.radians(px4.MC_PITCHRATE_MAX),
                            math.radians(px4.MC_YAWRATE_MAX))
    return T


def _floats(*xs) -> list:
    return [float(x) for x in xs]


@_jit
def reset(MS, MP):
    """A fresh controller (rows of STATE, PARAMS): no integral, no derivative history, disarmed,
    level tilt limit."""
    _clear_state(MS)
    MS.tilt_lim = MP.tilt_lnd
    MS.tko_state = TKO_DISARMED
    MS.q_sp[0] = 1.0


@_jit
def reset_armed(MST, MPT, t_s):
    """At arming (tables of STATE, PARAMS): `reset`, then Takeoff's spool-up counted from t_s."""
    MS = MST[0]
    reset(MS, MPT[0])
    MS.tko_state = TKO_SPOOLUP
    MS.armed_since = t_s


@_jit
def write_setpoint(SPT, px, py, pz, vx, vy, vz, ax, ay, az, yaw, yawspeed):
    """The SETPOINT table's row from its 11 numbers (NED m, m/s, m/s^2; rad, rad/s; NaN unset)."""
    SP = SPT[0]
    SP.position_ned_m[0] = px
    SP.position_ned_m[1] = py
    SP.position_ned_m[2] = pz
    SP.velocity_ned_m_s[0] = vx
    SP.velocity_ned_m_s[1] = vy
    SP.velocity_ned_m_s[2] = vz
    SP.acceleration_ned_m_s2[0] = ax
    SP.acceleration_ned_m_s2[1] = ay
    SP.acceleration_ned_m_s2[2] = az
    SP.yaw_rad = yaw
    SP.yawspeed_rad_s = yawspeed


def set_setpoint(SPT, sp) -> None:
    """Write a TrajectorySetpoint into the SETPOINT table SPT (one compiled call: a numpy
    record's fields cost microseconds each from CPython)."""
    p, v, a = sp.position_ned_m, sp.velocity_ned_m_s, sp.acceleration_ned_m_s2
    write_setpoint(SPT, float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]),
                   float(v[2]), float(a[0]), float(a[1]), float(a[2]), float(sp.yaw_rad),
                   float(sp.yawspeed_rad_s))


def setpoint_tuple(SPT) -> tuple:
    """The SETPOINT table's row as 11 floats: position, velocity, acceleration (NED), yaw, yaw
    rate (every field f8: a numpy row reads as floats in this order)."""
    if isinstance(SPT, np.ndarray):
        return tuple(SPT.view(np.float64).tolist())
    SP = SPT[0]
    return (*[float(c) for c in SP.position_ned_m], *[float(c) for c in SP.velocity_ned_m_s],
            *[float(c) for c in SP.acceleration_ned_m_s2], float(SP.yaw_rad),
            float(SP.yawspeed_rad_s))


@_jit
def unset(SP):
    """Every field of the SETPOINT row SP NaN (unset)."""
    for i in range(3):
        SP.position_ned_m[i] = math.nan
        SP.velocity_ned_m_s[i] = math.nan
        SP.acceleration_ned_m_s2[i] = math.nan
    SP.yaw_rad = math.nan
    SP.yawspeed_rad_s = math.nan


# ---------------------------------------------------------------- ControlMath
@_jit
def _fin(x):
    return not (math.isnan(x) or math.isinf(x))


@_jit
def _add_if_not_nan(sp, add):
    """ControlMath::addIfNotNan: sp + add where both are set, add where only it is set."""
    if _fin(sp) and _fin(add):
        return sp + add
    if not _fin(sp):
        return add
    return sp


@_jit
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@_jit
def constrain_xy(v0x, v0y, v1x, v1y, vmax):
    """ControlMath::constrainXY: v0 + v1 limited to |.| <= vmax, v0 (the position part) first."""
    sx, sy = v0x + v1x, v0y + v1y
    if math.hypot(sx, sy) <= vmax:
        return sx, sy
    n0 = math.hypot(v0x, v0y)
    if n0 >= vmax:
        return v0x / n0 * vmax, v0y / n0 * vmax
    if math.hypot(v1x - v0x, v1y - v0y) < 0.001:
        return v0x / n0 * vmax, v0y / n0 * vmax
    n1 = math.hypot(v1x, v1y)
    if n0 < 0.001:
        return v1x / n1 * vmax, v1y / n1 * vmax
    ux, uy = v1x / n1, v1y / n1
    m = ux * v0x + uy * v0y
    c = v0x * v0x + v0y * v0y - vmax * vmax
    s = -m + math.sqrt(m * m - c)
    return v0x + ux * s, v0y + uy * s


@_jit
def limit_tilt(bx, by, bz, max_angle):
    """ControlMath::limitTilt of the unit vector b against world (0, 0, 1): at most max_angle."""
    dot = _clamp(bz, -1.0, 1.0)
    angle = min(math.acos(dot), max_angle)
    rx, ry, rz = bx, by, bz - dot
    n2 = rx * rx + ry * ry + rz * rz
    if n2 < FLT_EPSILON:
        rx, ry, rz = 1.0, ry, rz
        n2 = rx * rx + ry * ry + rz * rz
    n = math.sqrt(n2)
    c, s = math.cos(angle), math.sin(angle)
    return s * rx / n, s * ry / n, c + s * rz / n


@_jit
def quat_from_matrix(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """wxyz quaternion of a rotation matrix (matrix::Quaternion(Dcm), Shepperd's method)."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        t = math.sqrt(1.0 + tr)
        h = 0.5 / t
        return 0.5 * t, (r21 - r12) * h, (r02 - r20) * h, (r10 - r01) * h
    if r00 > r11 and r00 > r22:
        t = math.sqrt(1.0 + r00 - r11 - r22)
        h = 0.5 / t
        return (r21 - r12) * h, 0.5 * t, (r10 + r01) * h, (r02 + r20) * h
    if r11 > r22:
        t = math.sqrt(1.0 - r00 + r11 - r22)
        h = 0.5 / t
        return (r02 - r20) * h, (r10 + r01) * h, 0.5 * t, (r21 + r12) * h
    t = math.sqrt(1.0 - r00 - r11 + r22)
    h = 0.5 / t
    return (r10 - r01) * h, (r02 + r20) * h, (r21 + r12) * h, 0.5 * t


@_jit
def bodyz_to_attitude(zx, zy, zz, yaw):
    """ControlMath::bodyzToAttitude: the attitude whose body z (FRD, down) is along z, heading yaw."""
    n2 = zx * zx + zy * zy + zz * zz
    if n2 < FLT_EPSILON:               # no direction: PX4 sets z to 1 and keeps x, y
        zz = 1.0
        n2 = zx * zx + zy * zy + 1.0
    n = math.sqrt(n2)
    zx, zy, zz = zx / n, zy / n, zz / n
    # y_C: the desired yaw direction in the xy plane rotated by pi/2; body x = y_C x body z
    cx, cy = -math.sin(yaw), math.cos(yaw)
    xx, xy, xz = cy * zz, -cx * zz, cx * zy - cy * zx
    if zz < 0.0:                       # keep the nose to the front while inverted
        xx, xy, xz = -xx, -xy, -xz
    if abs(zz) < 0.000001:             # thrust in the xy plane: x down (yaw not used)
        xx, xy, xz = 0.0, 0.0, 1.0
    m = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / m, xy / m, xz / m
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return quat_from_matrix(xx, yx, zx, xy, yy, zy, xz, yz, zz)


# ---------------------------------------------------------------- PositionControl
@_jit
def position_control(MS, MP, SP, dt, px, py, pz, vx, vy, vz, yaw, lim_up, lim_down, thr_min,
                     tilt):
    """PositionControl::update for one step: SP and the state -> MS's VEL_SP, ACC_SP, THR_SP
    (normalised thrust vector, NED), YAW_SP, YAWSPEED_SP; the integral updated. Returns whether
    the update is valid (PositionControl::_updateSuccessful and x/y set in pairs)."""
    # x and y come in pairs
    valid = ((_fin(SP.position_ned_m[0]) == _fin(SP.position_ned_m[1]))
             and (_fin(SP.velocity_ned_m_s[0]) == _fin(SP.velocity_ned_m_s[1]))
             and (_fin(SP.acceleration_ned_m_s2[0]) == _fin(SP.acceleration_ned_m_s2[1])))
    pos = (px, py, pz)
    vel = (vx, vy, vz)
    hover = MP.thr_hover
    lim_thr_min = max(thr_min, -10e-4)
    lim_thr_max = MP.thr_max
    # _positionControl
    vsp = np.empty(3)
    vpos = np.empty(3)
    for i in range(3):
        vpos[i] = (SP.position_ned_m[i] - pos[i]) * MP.pos_p[i]
        vsp[i] = _add_if_not_nan(SP.velocity_ned_m_s[i], vpos[i])
        if not _fin(vpos[i]):
            vpos[i] = 0.0
    vsp[0], vsp[1] = constrain_xy(vpos[0], vpos[1], vsp[0] - vpos[0], vsp[1] - vpos[1],
                                  MP.xy_vel_max)
    vsp[2] = _clamp(vsp[2], -lim_up, lim_down)
    # _velocityControl
    err = np.empty(3)
    acc = np.empty(3)
    for i in range(3):
        err[i] = vsp[i] - vel[i]
        a_vel = (err[i] * MP.vel_p[i] + MS.vel_int[i]
                 - MS.vel_dot[i] * MP.vel_d[i])
        acc[i] = _add_if_not_nan(SP.acceleration_ned_m_s2[i], a_vel)
    # _accelerationControl
    z_specific_force = -ONE_G
    if not MP.acc_decouple:
        z_specific_force += acc[2]
    bx, by, bz = -acc[0], -acc[1], -z_specific_force
    bn = math.sqrt(bx * bx + by * by + bz * bz)
    bx, by, bz = limit_tilt(bx / bn, by / bn, bz / bn, tilt)
    thrust_ned_z = acc[2] * (hover / ONE_G) - hover
    collective = min(thrust_ned_z / bz, -lim_thr_min)
    tx, ty, tz = bx * collective, by * collective, bz * collective
    # vertical anti-windup
    if (tz >= -lim_thr_min and err[2] >= 0.0) or (tz <= -lim_thr_max and err[2] <= 0.0):
        err[2] = 0.0
    # vertical priority, keeping a horizontal margin
    txy = math.hypot(tx, ty)
    tmax2 = lim_thr_max * lim_thr_max
    alloc_h = min(txy, MP.thr_xy_marg)
    tz = max(tz, -math.sqrt(max(tmax2 - alloc_h * alloc_h, 0.0)))
    txy_max2 = tmax2 - tz * tz
    txy_max = math.sqrt(txy_max2) if txy_max2 > 0.0 else 0.0
    if txy > txy_max:
        tx, ty = tx / txy * txy_max, ty / txy * txy_max
    # tracking anti-windup horizontally, only while the produced acceleration falls short of the
    # setpoint (PositionControl::_velocityControl: "The ARW loop needs to run if the signal is
    # saturated only")
    scale = ONE_G / hover
    ax_p, ay_p = tx * scale, ty * scale
    if acc[0] * acc[0] + acc[1] * acc[1] > ax_p * ax_p + ay_p * ay_p:
        arw = 2.0 / MP.vel_p[0]
        err[0] = err[0] - arw * (acc[0] - ax_p)
        err[1] = err[1] - arw * (acc[1] - ay_p)
    for i in range(3):
        e = err[i] if _fin(err[i]) else 0.0
        MS.vel_int[i] += e * MP.vel_i[i] * dt
    vi = MS.vel_int[2]
    MS.vel_int[2] = min(abs(vi), ONE_G) * (1.0 if vi > 0.0 else (-1.0 if vi < 0.0 else 0.0))
    for i in range(3):
        MS.vel_sp[i] = vsp[i]
        MS.acc_sp[i] = acc[i]
    MS.thr_sp[0] = tx
    MS.thr_sp[1] = ty
    MS.thr_sp[2] = tz
    ys = SP.yawspeed_rad_s
    MS.yawspeed_sp = ys if _fin(ys) else 0.0
    y = SP.yaw_rad
    MS.yaw_sp = y if _fin(y) else yaw
    # _updateSuccessful: every controlled state known, a finite acceleration and thrust
    for i in range(3):
        if _fin(SP.position_ned_m[i]) and not _fin(pos[i]):
            valid = False
        if _fin(vsp[i]) and not (_fin(vel[i]) and _fin(MS.vel_dot[i])):
            valid = False
        if not (_fin(acc[i]) and _fin(MS.thr_sp[i])):
            valid = False
    MS.valid = valid
    return valid


# ---------------------------------------------------------------- AttitudeControl
# In PX4's float32 (matrix::Quatf / Vector3f), each operation rounded to float32 in the order
# PX4's matrix library evaluates it: the sign decisions of near-180 degree errors (canonical(),
# the opposite-vector corner of Quatf(src, dst)) then come out as PX4's.
f32 = np.float32
_EPS32 = f32(FLT_EPSILON)


@_jit
def _qmul32(q0, q1, q2, q3, p0, p1, p2, p3):
    """matrix::Quaternion::operator*(p) in float32, PX4's term order."""
    return (q0 * p0 - q1 * p1 - q2 * p2 - q3 * p3,
            q1 * p0 + q0 * p1 - q3 * p2 + q2 * p3,
            q2 * p0 + q3 * p1 + q0 * p2 - q1 * p3,
            q3 * p0 - q2 * p1 + q1 * p2 + q0 * p3)


@_jit
def _qinv32(q0, q1, q2, q3):
    """matrix::Quaternion::inversed: q* / (q . q)."""
    n = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    return q0 / n, -q1 / n, -q2 / n, -q3 / n


@_jit
def _sign32(x):
    return f32(1.0) if x > f32(0.0) else (f32(-1.0) if x < f32(0.0) else f32(0.0))


@_jit
def _canonical32(q0, q1, q2, q3):
    """matrix::Quaternion::canonical: times the sign of the first component above FLT_EPSILON."""
    if abs(q0) > _EPS32:
        s = _sign32(q0)
    elif abs(q1) > _EPS32:
        s = _sign32(q1)
    elif abs(q2) > _EPS32:
        s = _sign32(q2)
    elif abs(q3) > _EPS32:
        s = _sign32(q3)
    else:
        s = f32(1.0)
    return q0 * s, q1 * s, q2 * s, q3 * s


@_jit
def _dcm_z32(a, b, c, d):
    """matrix::Quaternion::dcm_z: the third column of the rotation matrix (body z in world)."""
    two = f32(2.0)
    return two * (a * c + b * d), two * (c * d - a * b), a * a - b * b - c * c + d * d


@_jit
def _normalize32(q0, q1, q2, q3):
    """matrix::Vector::normalize: times 1 / sqrt(q . q)."""
    r = f32(1.0) / f32(math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3))
    return q0 * r, q1 * r, q2 * r, q3 * r


@_jit
def _quat_between32(a0, a1, a2, b0, b1, b2):
    """matrix::Quaternion(src, dst): the shortest rotation from src onto dst (eps 1e-5)."""
    c0 = a1 * b2 - a2 * b1
    c1 = -a0 * b2 + a2 * b0
    c2 = a0 * b1 - a1 * b0
    dt = a0 * b0 + a1 * b1 + a2 * b2
    if f32(math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)) < f32(1e-5) and dt < f32(0.0):
        x0, x1, x2 = abs(a0), abs(a1), abs(a2)   # opposite vectors: any perpendicular axis
        one, zero = f32(1.0), f32(0.0)
        if x0 < x1:
            p0, p1, p2 = (one, zero, zero) if x0 < x2 else (zero, zero, one)
        else:
            p0, p1, p2 = (zero, one, zero) if x1 < x2 else (zero, zero, one)
        w = zero
        c0 = a1 * p2 - a2 * p1
        c1 = -a0 * p2 + a2 * p0
        c2 = a0 * p1 - a1 * p0
    else:
        na = a0 * a0 + a1 * a1 + a2 * a2
        nb = b0 * b0 + b1 * b1 + b2 * b2
        w = dt + f32(math.sqrt(na * nb))
    return _normalize32(w, c0, c1, c2)


@_jit
def _clamp32(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


ATT_ROUNDING_ULPS = 4
ATT_ROUNDING_VARIANTS = 4 * ATT_ROUNDING_ULPS + 2
"""`attitude_rates` variants 1..ATT_ROUNDING_VARIANTS: one float32 quantity at a near-180 degree
decision point of AttitudeControl::update taken another way (sitl_plant.px4_conformance's class
"near_180_float32"): the delta-yaw cosine qd_dyaw(0) (variants 1..2U) or sine qd_dyaw(3)
(2U+1..4U) moved by n = 1..U ulps (U = ATT_ROUNDING_ULPS) up or down before acosf / asinf
(ill-conditioned at +-1: a few ulps there move the yaw angle by ~1e-4 rad); 4U+1 the sign
canonicalize() gives qd_dyaw, 4U+2 the sign canonical() gives the error qe. 0 = PX4's own
arithmetic (what the plant flies)."""


@_jit
def _ulp_step(x, n, up):
    for _ in range(n):
        x = np.nextafter(x, f32(2.0) if up else f32(-2.0))
    return x


@_jit
def attitude_rates(MP, qw, qx, qy, qz, dw, dx, dy, dz, yawspeed, variant):
    """AttitudeControl::update in PX4's float32 (see above): attitude q, setpoint q_d (wxyz,
    Hamilton, body FRD -> world NED) and the yaw-rate feed-forward (rad/s about world z, NaN =
    none) -> the body-rate setpoint (FRD rad/s). `variant`: ATT_ROUNDING_VARIANTS (0 = PX4's)."""
    q0, q1, q2, q3 = f32(qw), f32(qx), f32(qy), f32(qz)
    # setAttitudeSetpoint normalises q_d
    d0, d1, d2, d3 = _normalize32(f32(dw), f32(dx), f32(dy), f32(dz))
    # reduced desired attitude: the shortest rotation of the current thrust axis onto the desired
    ez0, ez1, ez2 = _dcm_z32(q0, q1, q2, q3)
    fz0, fz1, fz2 = _dcm_z32(d0, d1, d2, d3)
    r0, r1, r2, r3 = _quat_between32(ez0, ez1, ez2, fz0, fz1, fz2)
    lim = f32(1.0) - f32(1e-5)
    if abs(r1) > lim or abs(r2) > lim:
        r0, r1, r2, r3 = d0, d1, d2, d3
    else:
        r0, r1, r2, r3 = _qmul32(r0, r1, r2, r3, q0, q1, q2, q3)
    # mix full and reduced desired attitude by the yaw weight
    i0, i1, i2, i3 = _qinv32(r0, r1, r2, r3)
    m0, m1, m2, m3 = _qmul32(i0, i1, i2, i3, d0, d1, d2, d3)
    m0, m1, m2, m3 = _canonical32(m0, m1, m2, m3)
    if variant == 4 * ATT_ROUNDING_ULPS + 1:
        m0, m1, m2, m3 = -m0, -m1, -m2, -m3
    elif 1 <= variant <= 4 * ATT_ROUNDING_ULPS:
        n = (variant - 1) % (2 * ATT_ROUNDING_ULPS) // 2 + 1
        if variant <= 2 * ATT_ROUNDING_ULPS:
            m0 = _ulp_step(m0, n, variant % 2 == 1)
        else:
            m3 = _ulp_step(m3, n, variant % 2 == 1)
    one = f32(1.0)
    m0 = _clamp32(m0, -one, one)
    m3 = _clamp32(m3, -one, one)
    w = f32(MP.yaw_w)
    t0 = f32(math.cos(float(w * f32(math.acos(float(m0))))))   # cosf, acosf: correctly rounded
    t3 = f32(math.sin(float(w * f32(math.asin(float(m3))))))
    zero = f32(0.0)
    s0, s1, s2, s3 = _qmul32(r0, r1, r2, r3, t0, zero, zero, t3)
    # quaternion error qe = q^-1 q_d, canonical; e = 2 imag(qe)
    i0, i1, i2, i3 = _qinv32(q0, q1, q2, q3)
    e0, e1, e2, e3 = _qmul32(i0, i1, i2, i3, s0, s1, s2, s3)
    e0, e1, e2, e3 = _canonical32(e0, e1, e2, e3)
    if variant == 4 * ATT_ROUNDING_ULPS + 2:
        e0, e1, e2, e3 = -e0, -e1, -e2, -e3
    two = f32(2.0)
    o0 = two * e1 * f32(MP.att_p[0])
    o1 = two * e2 * f32(MP.att_p[1])
    o2 = two * e3 * f32(MP.att_p[2])
    if _fin(yawspeed):
        # world z in body: dcm_z of q^-1
        y = f32(yawspeed)
        w0, w1, w2 = _dcm_z32(i0, i1, i2, i3)
        o0 = o0 + w0 * y
        o1 = o1 + w1 * y
        o2 = o2 + w2 * y
    return (float(_clamp32(o0, -f32(MP.rate_max[0]), f32(MP.rate_max[0]))),
            float(_clamp32(o1, -f32(MP.rate_max[1]), f32(MP.rate_max[1]))),
            float(_clamp32(o2, -f32(MP.rate_max[2]), f32(MP.rate_max[2]))))


@_jit
def attitude_control(MS, MP, qw, qx, qy, qz, dw, dx, dy, dz, yawspeed):
    """AttitudeControl::update (`attitude_rates` as PX4 computes it) -> MS's RATE_SP (FRD rad/s)."""
    r0, r1, r2 = attitude_rates(MP, qw, qx, qy, qz, dw, dx, dy, dz, yawspeed, 0)
    MS.rate_sp[0] = r0
    MS.rate_sp[1] = r1
    MS.rate_sp[2] = r2


# ---------------------------------------------------------------- Takeoff
@_jit
def takeoff_update(MS, MP, armed, landed, want_takeoff, t_s, skip):
    """Takeoff::updateTakeoffState (COM_SPOOLUP_TIME counted from arming, in MS.armed_since)."""
    st = MS.tko_state
    if st == TKO_DISARMED and armed:
        st = TKO_SPOOLUP
        MS.armed_since = t_s
    if st == TKO_SPOOLUP and t_s - MS.armed_since >= MP.spoolup_t:
        st = TKO_READY
    if st == TKO_READY and want_takeoff:
        st = TKO_RAMPUP
        MS.tko_progress = 0.0
    if st == TKO_RAMPUP and MS.tko_progress >= 1.0:
        st = TKO_FLIGHT
    if st == TKO_FLIGHT and landed:
        st = TKO_READY
    if armed and skip:
        st = TKO_FLIGHT
    if not armed:
        st = TKO_DISARMED
    MS.tko_state = st


@_jit
def _takeoff_ramp(MS, MP, dt, desired_vz):
    """Takeoff::updateRamp: the upward velocity limit during the ramp."""
    init = -ONE_G / max(MP.vel_p[2], 0.01)
    st = MS.tko_state
    if st < TKO_RAMPUP:
        return init
    if st == TKO_RAMPUP:
        T = MP.tko_ramp_t
        if T > dt:
            MS.tko_progress += dt / T
        else:
            MS.tko_progress = 1.0
        p = MS.tko_progress
        if p < 1.0:
            return init + p * (desired_vz - init)
    return desired_vz


# ---------------------------------------------------------------- one control period
@_jit
def fly(MS, MP, SP, dt, t_s, px, py, pz, vx, vy, vz, qw, qx, qy, qz, armed, landed,
        offboard_recent, skip_takeoff):
    """MulticopterPositionControl::Run then mc_att_control for one control period.

    SP is the trajectory_setpoint in force (modified here as PX4 does: not taken off -> no
    thrust). `offboard_recent`: OFFBOARD with a setpoint younger than 1 s (want_takeoff); the
    plant's own modes pass skip_takeoff (their take-off is theirs). Leaves MS's RATE_SP and
    THRUST (normalised collective thrust) for the rate loop; returns THRUST."""
    dt = _clamp(dt, DT_MIN_S, DT_MAX_S)
    # the velocity derivative (AlphaFilter at MPC_VELD_LP on the backward difference)
    vel = (vx, vy, vz)
    if MS.has_prev:
        f = MP.veld_lp
        alpha = dt / (dt + 1.0 / (2.0 * math.pi * f)) if f > 0.0 else 1.0
        for i in range(3):
            d = (vel[i] - MS.vel_prev[i]) / dt
            MS.vel_dot[i] += alpha * (d - MS.vel_dot[i])
    for i in range(3):
        MS.vel_prev[i] = vel[i]
    MS.has_prev = True
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    # offboard: want_takeoff from the setpoint
    want = False
    if offboard_recent:
        if _fin(SP.position_ned_m[2]) and SP.position_ned_m[2] < pz:
            want = True
        elif _fin(SP.velocity_ned_m_s[2]) and SP.velocity_ned_m_s[2] < 0.0:
            want = True
        elif _fin(SP.acceleration_ned_m_s2[2]) and SP.acceleration_ned_m_s2[2] < 0.0:
            want = True
    takeoff_update(MS, MP, armed, landed, want, t_s, skip_takeoff)
    st = MS.tko_state
    not_taken_off = st < TKO_RAMPUP
    flying = st >= TKO_FLIGHT
    if st == TKO_RAMPUP and _fin(SP.velocity_ned_m_s[2]):
        SP.acceleration_ned_m_s2[2] = math.nan
    if not_taken_off:
        unset(SP)
        SP.acceleration_ned_m_s2[0] = 0.0
        SP.acceleration_ned_m_s2[1] = 0.0
        SP.acceleration_ned_m_s2[2] = 100.0
        for i in range(3):
            MS.vel_int[i] = 0.0
    # the tilt limit, slewed (the plant's own modes skip the take-off: MPC_TILTMAX_AIR at once)
    target = MP.tilt_air if flying else MP.tilt_lnd
    if skip_takeoff:
        MS.tilt_lim = target
    else:
        tl = MS.tilt_lim
        step = TILT_SLEW_RAD_S * dt
        MS.tilt_lim = tl + _clamp(target - tl, -step, step)
    speed_up = _takeoff_ramp(MS, MP, dt, MP.z_vel_max_up)
    thr_min = MP.thr_min if flying else 0.0
    lim_up = min(speed_up, MP.z_vel_max_up)
    lim_down = max(MP.z_vel_max_dn, 0.0)
    # xy not controlled: reset the horizontal integral
    if ((not _fin(SP.velocity_ned_m_s[0]) or not _fin(SP.velocity_ned_m_s[1]))
            and (not _fin(SP.position_ned_m[0]) or not _fin(SP.position_ned_m[1]))):
        MS.vel_int[0] = 0.0
        MS.vel_int[1] = 0.0
    if not position_control(MS, MP, SP, dt, px, py, pz, vx, vy, vz, yaw, lim_up, lim_down,
                            thr_min, MS.tilt_lim):
        # generateFailsafeSetpoint: stop and wait (velocity 0)
        unset(SP)
        for i in range(3):
            SP.velocity_ned_m_s[i] = 0.0
        position_control(MS, MP, SP, dt, px, py, pz, vx, vy, vz, yaw, MP.z_vel_max_up,
                         MP.z_vel_max_dn, thr_min, MS.tilt_lim)
    # thrustToAttitude: body z along -thrust, heading yaw_sp
    tx, ty, tz = MS.thr_sp[0], MS.thr_sp[1], MS.thr_sp[2]
    dw, dx, dy, dz = bodyz_to_attitude(-tx, -ty, -tz, MS.yaw_sp)
    MS.q_sp[0] = dw
    MS.q_sp[1] = dx
    MS.q_sp[2] = dy
    MS.q_sp[3] = dz
    thrust = math.sqrt(tx * tx + ty * ty + tz * tz)
    MS.thrust = thrust
    attitude_control(MS, MP, qw, qx, qy, qz, dw, dx, dy, dz, MS.yawspeed_sp)
    return thrust
