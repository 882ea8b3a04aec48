"""PX4's multicopter position and attitude controllers, as stock PX4 (v1.14) runs them.

PositionControl, ControlMath, MulticopterPositionControl, Takeoff and AttitudeControl in our own
Python; what was read where, and what is not modelled: docs/DEVNOTES.md "PX4 in the plant".
Kernels' numba style on arrays MS (state, outputs), MP (parameters, `setup`), SP (NaN = unset).
"""

from __future__ import annotations

import math

import numpy as np

from mission.model import G_M_S2

from mission.jit import layout, njit as _jit

__all__ = ["MS_SIZE", "MP_SIZE", "SP_SIZE", "setup", "reset", "set_setpoint", "constrain_xy",
           "limit_tilt", "bodyz_to_attitude", "quat_from_matrix", "position_control",
           "attitude_control", "takeoff_update", "fly", "TKO_DISARMED", "TKO_SPOOLUP",
           "TKO_READY", "TKO_RAMPUP", "TKO_FLIGHT"]

ONE_G = G_M_S2
FLT_EPSILON = 1.1920929e-07
TILT_SLEW_RAD_S = 0.2            # MulticopterPositionControl: _tilt_limit_slew_rate.setSlewRate(.2f)
WANT_TAKEOFF_SETPOINT_AGE_S = 1.0  # offboard: want_takeoff needs a setpoint younger than 1 s
DT_MIN_S, DT_MAX_S = 0.002, 0.04   # MulticopterPositionControl::Run's dt clamp

# takeoff states (TakeoffState in Takeoff.hpp)
TKO_DISARMED, TKO_SPOOLUP, TKO_READY, TKO_RAMPUP, TKO_FLIGHT = 0.0, 1.0, 2.0, 3.0, 4.0

# SP: a trajectory_setpoint (sitl_plant.setpoint.TrajectorySetpoint), NaN = unset
SP_SIZE = layout(globals(), "SP_", [("POS", 3), ("VEL", 3), ("ACC", 3), ("YAW", 1),
                                    ("YAWSPEED", 1)])

# MS: the controllers' state, and their outputs of the last update
MS_SIZE = layout(globals(), "MS_", [
    ("VEL_INT", 3),                 # velocity integral, m/s^2 (PositionControl::_vel_int)
    ("VEL_PREV", 3), ("HAS_PREV", 1), ("VEL_DOT", 3),   # velocity derivative and its filter
    ("TILT_LIM", 1),                # the slewed tilt limit, rad
    ("TKO_STATE", 1), ("TKO_PROGRESS", 1), ("ARMED_SINCE", 1),   # Takeoff; arming time, s
    ("VEL_SP", 3), ("ACC_SP", 3), ("THR_SP", 3),        # outputs of PositionControl
    ("YAW_SP", 1), ("YAWSPEED_SP", 1),
    ("Q_SP", 4), ("THRUST", 1),     # attitude setpoint and collective normalised thrust
    ("RATE_SP", 3),                 # AttitudeControl's body-rate setpoint, FRD rad/s
    ("VALID", 1),                   # the last PositionControl update was valid
])

# MP: parameters (PX4's, in SI units: angles rad, rates rad/s)
MP_SIZE = layout(globals(), "MP_", [
    ("POS_P", 3),                   # MPC_XY_P, MPC_XY_P, MPC_Z_P, 1/s
    ("VEL_P", 3), ("VEL_I", 3), ("VEL_D", 3),   # MPC_{XY,Z}_VEL_{P,I,D}_ACC
    ("XY_VEL_MAX", 1), ("Z_VEL_MAX_UP", 1), ("Z_VEL_MAX_DN", 1),
    ("TILT_AIR", 1), ("TILT_LND", 1),           # MPC_TILTMAX_AIR / _LND, rad
    ("THR_MIN", 1), ("THR_MAX", 1), ("THR_HOVER", 1), ("THR_XY_MARG", 1), ("ACC_DECOUPLE", 1),
    ("VELD_LP", 1),                 # MPC_VELD_LP, Hz
    ("TKO_RAMP_T", 1), ("SPOOLUP_T", 1),        # MPC_TKO_RAMP_T, COM_SPOOLUP_TIME, s
    ("ATT_P", 3), ("YAW_W", 1),     # MC_ROLL_P, MC_PITCH_P, MC_YAW_P / MC_YAW_WEIGHT; weight
    ("RATE_MAX", 3),                # MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX, rad/s
])


def setup(px4, hover_thrust: float | None = None) -> np.ndarray:
    """MP from a mission's [px4] section; `hover_thrust` overrides MPC_THR_HOVER (see above)."""
    P = np.zeros(MP_SIZE)
    P[MP_POS_P:MP_POS_P + 3] = (px4.MPC_XY_P, px4.MPC_XY_P, px4.MPC_Z_P)
    P[MP_VEL_P:MP_VEL_P + 3] = (px4.MPC_XY_VEL_P_ACC, px4.MPC_XY_VEL_P_ACC, px4.MPC_Z_VEL_P_ACC)
    P[MP_VEL_I:MP_VEL_I + 3] = (px4.MPC_XY_VEL_I_ACC, px4.MPC_XY_VEL_I_ACC, px4.MPC_Z_VEL_I_ACC)
    P[MP_VEL_D:MP_VEL_D + 3] = (px4.MPC_XY_VEL_D_ACC, px4.MPC_XY_VEL_D_ACC, px4.MPC_Z_VEL_D_ACC)
    P[MP_XY_VEL_MAX] = px4.MPC_XY_VEL_MAX
    P[MP_Z_VEL_MAX_UP] = px4.MPC_Z_VEL_MAX_UP
    P[MP_Z_VEL_MAX_DN] = px4.MPC_Z_VEL_MAX_DN
    P[MP_TILT_AIR] = math.radians(px4.MPC_TILTMAX_AIR)
    P[MP_TILT_LND] = math.radians(min(px4.MPC_TILTMAX_LND, px4.MPC_TILTMAX_AIR))
    P[MP_THR_MIN] = px4.MPC_THR_MIN
    P[MP_THR_MAX] = px4.MPC_THR_MAX
    hover = px4.MPC_THR_HOVER if hover_thrust is None else hover_thrust
    P[MP_THR_HOVER] = min(max(hover, px4.MPC_THR_MIN), px4.MPC_THR_MAX)
    P[MP_THR_XY_MARG] = px4.MPC_THR_XY_MARG
    P[MP_ACC_DECOUPLE] = 1.0 if px4.MPC_ACC_DECOUPLE else 0.0
    P[MP_VELD_LP] = px4.MPC_VELD_LP
    P[MP_TKO_RAMP_T] = px4.MPC_TKO_RAMP_T
    P[MP_SPOOLUP_T] = px4.COM_SPOOLUP_TIME
    # AttitudeControl::setProportionalGain: the yaw gain compensated for the yaw weight
    w = min(max(px4.MC_YAW_WEIGHT, 0.0), 1.0)
    yaw_p = px4.MC_YAW_P / w if w > 1e-4 else px4.MC_YAW_P
    P[MP_ATT_P:MP_ATT_P + 3] = (px4.MC_ROLL_P, px4.MC_PITCH_P, yaw_p)
    P[MP_YAW_W] = w
    P[MP_RATE_MAX:MP_RATE_MAX + 3] = (math.radians(px4.MC_ROLLRATE_MAX),
                                      math.radians(px4.MC_PITCHRATE_MAX),
                                      math.radians(px4.MC_YAWRATE_MAX))
    return P


def reset(MS: np.ndarray, MP: np.ndarray) -> None:
    """A fresh controller: no integral, no derivative history, disarmed, level tilt limit."""
    MS[:] = 0.0
    MS[MS_TILT_LIM] = MP[MP_TILT_LND]
    MS[MS_TKO_STATE] = TKO_DISARMED
    MS[MS_Q_SP] = 1.0


def set_setpoint(SP: np.ndarray, sp) -> None:
    """Write a TrajectorySetpoint into the flat SP array."""
    SP[SP_POS:SP_POS + 3] = sp.position_ned_m
    SP[SP_VEL:SP_VEL + 3] = sp.velocity_ned_m_s
    SP[SP_ACC:SP_ACC + 3] = sp.acceleration_ned_m_s2
    SP[SP_YAW] = sp.yaw_rad
    SP[SP_YAWSPEED] = sp.yawspeed_rad_s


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
    valid = ((_fin(SP[SP_POS]) == _fin(SP[SP_POS + 1]))
             and (_fin(SP[SP_VEL]) == _fin(SP[SP_VEL + 1]))
             and (_fin(SP[SP_ACC]) == _fin(SP[SP_ACC + 1])))
    pos = (px, py, pz)
    vel = (vx, vy, vz)
    hover = MP[MP_THR_HOVER]
    lim_thr_min = max(thr_min, -10e-4)
    lim_thr_max = MP[MP_THR_MAX]
    # _positionControl
    vsp = np.empty(3)
    vpos = np.empty(3)
    for i in range(3):
        vpos[i] = (SP[SP_POS + i] - pos[i]) * MP[MP_POS_P + i]
        vsp[i] = _add_if_not_nan(SP[SP_VEL + i], vpos[i])
        if not _fin(vpos[i]):
            vpos[i] = 0.0
    vsp[0], vsp[1] = constrain_xy(vpos[0], vpos[1], vsp[0] - vpos[0], vsp[1] - vpos[1],
                                  MP[MP_XY_VEL_MAX])
    vsp[2] = _clamp(vsp[2], -lim_up, lim_down)
    # _velocityControl
    err = np.empty(3)
    acc = np.empty(3)
    for i in range(3):
        err[i] = vsp[i] - vel[i]
        a_vel = (err[i] * MP[MP_VEL_P + i] + MS[MS_VEL_INT + i]
                 - MS[MS_VEL_DOT + i] * MP[MP_VEL_D + i])
        acc[i] = _add_if_not_nan(SP[SP_ACC + i], a_vel)
    # _accelerationControl
    z_specific_force = -ONE_G
    if MP[MP_ACC_DECOUPLE] == 0.0:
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
    alloc_h = min(txy, MP[MP_THR_XY_MARG])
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
        arw = 2.0 / MP[MP_VEL_P]
        err[0] = err[0] - arw * (acc[0] - ax_p)
        err[1] = err[1] - arw * (acc[1] - ay_p)
    for i in range(3):
        e = err[i] if _fin(err[i]) else 0.0
        MS[MS_VEL_INT + i] += e * MP[MP_VEL_I + i] * dt
    vi = MS[MS_VEL_INT + 2]
    MS[MS_VEL_INT + 2] = min(abs(vi), ONE_G) * (1.0 if vi > 0.0 else (-1.0 if vi < 0.0 else 0.0))
    for i in range(3):
        MS[MS_VEL_SP + i] = vsp[i]
        MS[MS_ACC_SP + i] = acc[i]
    MS[MS_THR_SP] = tx
    MS[MS_THR_SP + 1] = ty
    MS[MS_THR_SP + 2] = tz
    ys = SP[SP_YAWSPEED]
    MS[MS_YAWSPEED_SP] = ys if _fin(ys) else 0.0
    y = SP[SP_YAW]
    MS[MS_YAW_SP] = y if _fin(y) else yaw
    # _updateSuccessful: every controlled state known, a finite acceleration and thrust
    for i in range(3):
        if _fin(SP[SP_POS + i]) and not _fin(pos[i]):
            valid = False
        if _fin(vsp[i]) and not (_fin(vel[i]) and _fin(MS[MS_VEL_DOT + i])):
            valid = False
        if not (_fin(acc[i]) and _fin(MS[MS_THR_SP + i])):
            valid = False
    MS[MS_VALID] = 1.0 if valid else 0.0
    return valid


# ---------------------------------------------------------------- AttitudeControl
@_jit
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


@_jit
def _canonical(w, x, y, z):
    """matrix::Quaternion::canonical: the sign making the first non-negligible component > 0."""
    c = w
    if abs(c) <= FLT_EPSILON:
        c = x
        if abs(c) <= FLT_EPSILON:
            c = y
            if abs(c) <= FLT_EPSILON:
                c = z
    if c < 0.0 and abs(c) > FLT_EPSILON:
        return -w, -x, -y, -z
    return w, x, y, z


@_jit
def _dcm_z(w, x, y, z):
    """Third column of the rotation matrix of q (body z in world)."""
    return 2.0 * (w * y + x * z), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z


@_jit
def attitude_control(MS, MP, qw, qx, qy, qz, dw, dx, dy, dz, yawspeed):
    """AttitudeControl::update: attitude q, setpoint q_d (wxyz) and the yaw-rate feed-forward
    (rad/s about world z, NaN = none) -> MS's RATE_SP (FRD rad/s)."""
    # reduced desired attitude: the shortest rotation of the current thrust axis onto the desired
    ex, ey, ez = _dcm_z(qw, qx, qy, qz)
    fx, fy, fz = _dcm_z(dw, dx, dy, dz)
    cx, cy, cz = ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx
    dot = ex * fx + ey * fy + ez * fz
    if math.sqrt(cx * cx + cy * cy + cz * cz) < 1e-5 and dot < 0.0:
        ax, ay, az = abs(ex), abs(ey), abs(ez)     # opposite vectors: any perpendicular axis
        if ax < ay:
            px_, py_, pz_ = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
        else:
            px_, py_, pz_ = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
        rw = 0.0
        rx, ry, rz = ey * pz_ - ez * py_, ez * px_ - ex * pz_, ex * py_ - ey * px_
    else:
        rw = dot + math.sqrt((ex * ex + ey * ey + ez * ez) * (fx * fx + fy * fy + fz * fz))
        rx, ry, rz = cx, cy, cz
    n = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    rw, rx, ry, rz = rw / n, rx / n, ry / n, rz / n
    if abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5:
        rw, rx, ry, rz = dw, dx, dy, dz
    else:
        rw, rx, ry, rz = _qmul(rw, rx, ry, rz, qw, qx, qy, qz)
    # mix full and reduced desired attitude by the yaw weight
    mw, mx, my, mz = _qmul(rw, -rx, -ry, -rz, dw, dx, dy, dz)
    mw, mx, my, mz = _canonical(mw, mx, my, mz)
    mw = _clamp(mw, -1.0, 1.0)
    mz = _clamp(mz, -1.0, 1.0)
    w = MP[MP_YAW_W]
    tw, tz = math.cos(w * math.acos(mw)), math.sin(w * math.asin(mz))
    sw, sx, sy, sz = _qmul(rw, rx, ry, rz, tw, 0.0, 0.0, tz)
    # quaternion error qe = q^-1 q_d, canonical; e = 2 imag(qe)
    ew, ex_, ey_, ez_ = _qmul(qw, -qx, -qy, -qz, sw, sx, sy, sz)
    ew, ex_, ey_, ez_ = _canonical(ew, ex_, ey_, ez_)
    r0 = 2.0 * ex_ * MP[MP_ATT_P]
    r1 = 2.0 * ey_ * MP[MP_ATT_P + 1]
    r2 = 2.0 * ez_ * MP[MP_ATT_P + 2]
    if _fin(yawspeed):
        # world z in body = the last row of R (R^T e3)
        r0 += 2.0 * (qx * qz - qw * qy) * yawspeed
        r1 += 2.0 * (qy * qz + qw * qx) * yawspeed
        r2 += (qw * qw - qx * qx - qy * qy + qz * qz) * yawspeed
    MS[MS_RATE_SP] = _clamp(r0, -MP[MP_RATE_MAX], MP[MP_RATE_MAX])
    MS[MS_RATE_SP + 1] = _clamp(r1, -MP[MP_RATE_MAX + 1], MP[MP_RATE_MAX + 1])
    MS[MS_RATE_SP + 2] = _clamp(r2, -MP[MP_RATE_MAX + 2], MP[MP_RATE_MAX + 2])


# ---------------------------------------------------------------- Takeoff
@_jit
def takeoff_update(MS, MP, armed, landed, want_takeoff, t_s, skip):
    """Takeoff::updateTakeoffState (COM_SPOOLUP_TIME counted from arming, in MS_ARMED_SINCE)."""
    st = MS[MS_TKO_STATE]
    if st == TKO_DISARMED and armed:
        st = TKO_SPOOLUP
        MS[MS_ARMED_SINCE] = t_s
    if st == TKO_SPOOLUP and t_s - MS[MS_ARMED_SINCE] >= MP[MP_SPOOLUP_T]:
        st = TKO_READY
    if st == TKO_READY and want_takeoff:
        st = TKO_RAMPUP
        MS[MS_TKO_PROGRESS] = 0.0
    if st == TKO_RAMPUP and MS[MS_TKO_PROGRESS] >= 1.0:
        st = TKO_FLIGHT
    if st == TKO_FLIGHT and landed:
        st = TKO_READY
    if armed and skip:
        st = TKO_FLIGHT
    if not armed:
        st = TKO_DISARMED
    MS[MS_TKO_STATE] = st


@_jit
def _takeoff_ramp(MS, MP, dt, desired_vz):
    """Takeoff::updateRamp: the upward velocity limit during the ramp."""
    init = -ONE_G / max(MP[MP_VEL_P + 2], 0.01)
    st = MS[MS_TKO_STATE]
    if st < TKO_RAMPUP:
        return init
    if st == TKO_RAMPUP:
        T = MP[MP_TKO_RAMP_T]
        if T > dt:
            MS[MS_TKO_PROGRESS] += dt / T
        else:
            MS[MS_TKO_PROGRESS] = 1.0
        p = MS[MS_TKO_PROGRESS]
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
    if MS[MS_HAS_PREV] != 0.0:
        f = MP[MP_VELD_LP]
        alpha = dt / (dt + 1.0 / (2.0 * math.pi * f)) if f > 0.0 else 1.0
        for i in range(3):
            d = (vel[i] - MS[MS_VEL_PREV + i]) / dt
            MS[MS_VEL_DOT + i] += alpha * (d - MS[MS_VEL_DOT + i])
    for i in range(3):
        MS[MS_VEL_PREV + i] = vel[i]
    MS[MS_HAS_PREV] = 1.0
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    # offboard: want_takeoff from the setpoint
    want = False
    if offboard_recent:
        if _fin(SP[SP_POS + 2]) and SP[SP_POS + 2] < pz:
            want = True
        elif _fin(SP[SP_VEL + 2]) and SP[SP_VEL + 2] < 0.0:
            want = True
        elif _fin(SP[SP_ACC + 2]) and SP[SP_ACC + 2] < 0.0:
            want = True
    takeoff_update(MS, MP, armed, landed, want, t_s, skip_takeoff)
    st = MS[MS_TKO_STATE]
    not_taken_off = st < TKO_RAMPUP
    flying = st >= TKO_FLIGHT
    if st == TKO_RAMPUP and _fin(SP[SP_VEL + 2]):
        SP[SP_ACC + 2] = math.nan
    if not_taken_off:
        for i in range(SP_SIZE):
            SP[i] = math.nan
        SP[SP_ACC] = 0.0
        SP[SP_ACC + 1] = 0.0
        SP[SP_ACC + 2] = 100.0
        for i in range(3):
            MS[MS_VEL_INT + i] = 0.0
    # the tilt limit, slewed (the plant's own modes skip the take-off: MPC_TILTMAX_AIR at once)
    target = MP[MP_TILT_AIR] if flying else MP[MP_TILT_LND]
    if skip_takeoff:
        MS[MS_TILT_LIM] = target
    else:
        tl = MS[MS_TILT_LIM]
        step = TILT_SLEW_RAD_S * dt
        MS[MS_TILT_LIM] = tl + _clamp(target - tl, -step, step)
    speed_up = _takeoff_ramp(MS, MP, dt, MP[MP_Z_VEL_MAX_UP])
    thr_min = MP[MP_THR_MIN] if flying else 0.0
    lim_up = min(speed_up, MP[MP_Z_VEL_MAX_UP])
    lim_down = max(MP[MP_Z_VEL_MAX_DN], 0.0)
    # xy not controlled: reset the horizontal integral
    if ((not _fin(SP[SP_VEL]) or not _fin(SP[SP_VEL + 1]))
            and (not _fin(SP[SP_POS]) or not _fin(SP[SP_POS + 1]))):
        MS[MS_VEL_INT] = 0.0
        MS[MS_VEL_INT + 1] = 0.0
    if not position_control(MS, MP, SP, dt, px, py, pz, vx, vy, vz, yaw, lim_up, lim_down,
                            thr_min, MS[MS_TILT_LIM]):
        # generateFailsafeSetpoint: stop and wait (velocity 0)
        for i in range(SP_SIZE):
            SP[i] = math.nan
        for i in range(3):
            SP[SP_VEL + i] = 0.0
        position_control(MS, MP, SP, dt, px, py, pz, vx, vy, vz, yaw, MP[MP_Z_VEL_MAX_UP],
                         MP[MP_Z_VEL_MAX_DN], thr_min, MS[MS_TILT_LIM])
    # thrustToAttitude: body z along -thrust, heading yaw_sp
    tx, ty, tz = MS[MS_THR_SP], MS[MS_THR_SP + 1], MS[MS_THR_SP + 2]
    dw, dx, dy, dz = bodyz_to_attitude(-tx, -ty, -tz, MS[MS_YAW_SP])
    MS[MS_Q_SP] = dw
    MS[MS_Q_SP + 1] = dx
    MS[MS_Q_SP + 2] = dy
    MS[MS_Q_SP + 3] = dz
    thrust = math.sqrt(tx * tx + ty * ty + tz * tz)
    MS[MS_THRUST] = thrust
    attitude_control(MS, MP, qw, qx, qy, qz, dw, dx, dy, dz, MS[MS_YAWSPEED_SP])
    return thrust
