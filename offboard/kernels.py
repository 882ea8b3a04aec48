"""Compiled (numba) steady-state step of the offboard controller (`OffboardCore.step`).

The plain-Python modules stay the reference (`offboard.control`, `offboard.core`,
`mission.surfaces`, `mission.trajectories`); this module is the same arithmetic, operation for
operation, compiled with `numba.njit(cache=True)` (no fastmath), and the tests compare the two.

What is compiled is a *steady* step: the continuous part of a phase between its discrete events
(free flight on the minimum-jerk reference in takeoff / goto / hold, the hybrid laws (13)-(17)
in approach / force / retreat, the land phase's hold). `ctrl_step(CS, CP, WP, smp, OUT)` works
on a copy of the state and either commits the step (returns 0, outputs in OUT) or changes
nothing and returns a reason code > 0 when the step would do anything discrete (a phase or law
switch, a request, an event, an abort, a first-time warning, ...): the Python reference then
does that step. So the compiled path and the reference give the same outputs step for step.

`CtrlAccel(core)` is the Python side: it packs the core's attributes into CS (when the kernel
takes over after a Python step), runs the kernel, builds the `Output`, and unpacks CS into the
attributes before the reference runs again (`sync()`), so between steps the core's attributes
are those of the reference only after `sync()`; see OffboardCore(accel=...).

Layouts: CS / CP / OUT slots are the module constants below (in this file, so a change
recompiles). Times are integer microseconds held exactly in float64. Frames: world NED, body FRD,
quaternion wxyz body -> world.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["CtrlAccel", "ctrl_step", "PHASES", "MODES"]

_NAN = float("nan")
_PI = math.pi

PHASES = {"takeoff": 1, "goto": 2, "approach": 3, "force": 4, "retreat": 5, "hold": 6,
          "land": 7}
LAWS = {None: 0, "approach": 1, "force": 2}
LAW_NAMES = {0: None, 1: "approach", 2: "force"}
MODES = {"OFFBOARD": 1, "HOLD": 2, "LAND": 3, "POSCTL": 4, "TAKEOFF": 5}
TRAJ = {"hold": 0, "line": 1, "sine": 2, "circle": 3, "waypoints": 4}
MAX_WAYPOINTS = 64

# ---- CS: controller state
C_PHASE, C_LAW, C_T, C_TPH, C_YAW0 = 0, 1, 2, 3, 4
C_HOLDP, C_HOLDP_OK = 5, 8                     # [3], flag
C_REF_OK, C_REF_P0, C_REF_D, C_REF_T0, C_REF_DUR = 9, 10, 13, 16, 17
C_SETTLE = 18
C_LS_OK, C_LS = 19, 20                         # landed_since_us
C_REQ_LAND, C_REQ_DISARM = 21, 22              # last request time, NaN = never
C_SATW = 23
C_OD_OK, C_OD, C_WDP = 24, 25, 28              # omega_d [3], wdot_prev [3]
C_IF = 31
C_ON_OK, C_ON, C_OFF_OK, C_OFF = 32, 33, 34, 35
C_RAMPT0, C_STALEW, C_CONTACTED = 36, 37, 38
C_TRAJ_OK, C_TRAJ_T0, C_TRAJ_KIND = 39, 40, 41
C_TQ0, C_TA, C_TPER, C_TDUR, C_TBLEND, C_TLINE, C_TOM, C_TTAUEND, C_TNWP = \
    42, 44, 46, 47, 48, 49, 50, 51, 52
C_QHOLD = 53                                   # [2]
C_HREF_OK, C_HREF_P0, C_HREF_D, C_HREF_T0, C_HREF_DUR = 55, 56, 57, 58, 59
C_UNLOAD_FROM, C_UNLOAD_T0 = 60, 61
C_H0, C_HT0 = 62, 63
C_FD, C_FD0, C_UHL = 64, 65, 66
C_CARRY_FROM_OK, C_CARRY_U, C_CARRY_T0 = 67, 68, 69
C_DONE, C_ENDKIND, C_T_OK = 70, 71, 72
CS_SIZE = 73

# ---- CP: constants
(P_M, P_G, P_LMAX, P_T, P_D0, P_D1, P_D2, P_SD1, P_SD3, P_AL, P_SKIND) = range(11)
P_SURF = 11                                    # [12]: plane n, t1, t2, p | centre [3], r
P_PER0, P_PER1 = 23, 24
(P_TK, P_TB, P_AKP, P_AKV, P_HSTAR, P_KI, P_FB, P_IFLIM, P_F, P_TRAMP, P_CON, P_COFF,
 P_ONUS, P_OFFUS, P_STALEUS, P_NU3, P_EPS, P_KAPPA, P_YAWKP, P_CDAMP, P_PKP, P_PKD, P_ATT,
 P_MAXRATE, P_MAXTILT, P_MAXNU, P_APPTO_US, P_APPTO_S, P_FDUR_US, P_RDUR_US, P_LANDTO_US,
 P_HOLD_US, P_RETRY_US, P_SETTLETO_US, P_FREETILT, P_NU3LIM, P_SMOOTH, P_DISARM_US,
 P_APPSPD, P_CREEP, P_APPFRAC, P_CREEPF, P_ODGAP_US) = range(25, 68)
CP_SIZE = 68

# ---- OUT
O_R0, O_R1, O_R2, O_LAM, O_TN, O_LAW, O_FD, O_FH, O_QL, O_QD, O_NU = \
    0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 12
OUT_SIZE = 15

# ---- sample tuple (all float64)
S_T = 0
S_POS, S_VEL, S_Q, S_W = 1, 4, 7, 11
S_WT_OK, S_WT, S_F, S_TQ = 14, 15, 16, 19
S_ARMED, S_MODE, S_LANDED = 22, 23, 24
SAMPLE_SIZE = 25


# ---------------------------------------------------------------------------------------------
# offboard.control, number for number

@njit(cache=True)
def quat_to_rot(w, x, y, z):
    s = w * w + x * x + y * y + z * z
    if abs(s - 1.0) > 1e-12:
        s = 1.0 / math.sqrt(s)
        w, x, y, z = w * s, x * s, y * s, z * s
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
            2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
            2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy))


@njit(cache=True)
def euler_zyx(R):
    s = -R[6]
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return math.atan2(R[3], R[0]), math.asin(s), math.atan2(R[7], R[8])


@njit(cache=True)
def tilt_rad(R):
    c = R[8]
    return math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))


@njit(cache=True)
def wrap_pi(a):
    return (a + _PI) % (2.0 * _PI) - _PI


@njit(cache=True)
def mat_vec(R, a, b, c):
    return (R[0] * a + R[1] * b + R[2] * c, R[3] * a + R[4] * b + R[5] * c,
            R[6] * a + R[7] * b + R[8] * c)


@njit(cache=True)
def tip_state(px, py, pz, vx, vy, vz, R, w0, w1, w2, d0, d1, d2):
    c0, c1, c2 = w1 * d2 - w2 * d1, w2 * d0 - w0 * d2, w0 * d1 - w1 * d0
    return ((px + R[0] * d0 + R[1] * d1 + R[2] * d2,
             py + R[3] * d0 + R[4] * d1 + R[5] * d2,
             pz + R[6] * d0 + R[7] * d1 + R[8] * d2),
            (vx + R[0] * c0 + R[1] * c1 + R[2] * c2,
             vy + R[3] * c0 + R[4] * c1 + R[5] * c2,
             vz + R[6] * c0 + R[7] * c1 + R[8] * c2))


@njit(cache=True)
def omega_to_nu(d1, d3, alpha, w1, w2, w3):
    return ((-d3 * w1 + d1 * w3) / alpha, w2, (d1 * w1 + d3 * w3) / alpha)


@njit(cache=True)
def nu_to_omega(d1, d3, alpha, n1, n2, n3):
    return ((-d3 * n1 + d1 * n3) / alpha, n2, (d1 * n1 + d3 * n3) / alpha)


@njit(cache=True)
def decode(R, w1, w2, w3, ux, uy, uz, d1, d3, alpha, m, g):
    b1 = g * R[6] - (R[0] * ux + R[3] * uy + R[6] * uz) / m
    b2 = g * R[7] - (R[1] * ux + R[4] * uy + R[7] * uz) / m
    b3 = g * R[8] - (R[2] * ux + R[5] * uy + R[8] * uz) / m
    c1 = d1 * (w2 * w2 + w3 * w3) - d3 * w1 * w3
    c2 = -w2 * (d1 * w1 + d3 * w3)
    c3 = d3 * (w1 * w1 + w2 * w2) - d1 * w1 * w3
    wd2 = (c1 - b1) / d3
    return (c2 - b2) / alpha, wd2, m * (b3 - c3 - d1 * wd2)


@njit(cache=True)
def nu3dot_yaw(R, w1, w2, w3, n1, n2, n3, nu1dot, nu2dot, yaw_sp, d1, d3, alpha, kappa,
               yaw_kp, nu3_limit):
    yaw, pitch, roll = euler_zyx(R)
    ct, st, sr, cr = math.cos(pitch), math.sin(pitch), math.sin(roll), math.cos(roll)
    if abs(d3 * cr) < 1e-3 * alpha or abs(ct) < 1e-3:
        return -kappa * n3
    phid = (sr * w2 + cr * w3) / ct
    thd = cr * w2 - sr * w3
    psd = w1 + (sr * w2 + cr * w3) * st / ct
    pd_des = -yaw_kp * wrap_pi(yaw - yaw_sp)
    pd_des_dot = -yaw_kp * phid
    num = ct * pd_des - sr * n2
    w3_des = num / cr
    ref = (alpha * w3_des - d1 * n1) / d3
    if ref > nu3_limit:
        return -kappa * (n3 - nu3_limit)
    if ref < -nu3_limit:
        return -kappa * (n3 + nu3_limit)
    num_dot = -st * thd * pd_des + ct * pd_des_dot - cr * psd * n2 - sr * nu2dot
    w3_des_dot = num_dot / cr + num * sr * psd / (cr * cr)
    ref_dot = (alpha * w3_des_dot - d1 * nu1dot) / d3
    return ref_dot - kappa * (n3 - ref)


@njit(cache=True)
def nu3dot_stabilize(n1, n2, n3, nu1dot, nu2dot, d1, d3, eps, kappa):
    k = -eps * d1 / d3
    q = 1.0 + n2 * n2
    return k * (nu1dot * q + 2.0 * n1 * n2 * nu2dot) - kappa * (n3 - k * n1 * q)


@njit(cache=True)
def free_flight(px, py, pz, vx, vy, vz, R, sx, sy, sz, svx, svy, svz, ax_ff, ay_ff, az_ff,
                yaw_sp, mass, g, kp, kd, k_att, max_tilt, max_up, max_down):
    ax = ax_ff + kp * (sx - px) + kd * (svx - vx)
    ay = ay_ff + kp * (sy - py) + kd * (svy - vy)
    az = az_ff + kp * (sz - pz) + kd * (svz - vz)
    if az < -max_up:
        az = -max_up
    elif az > max_down:
        az = max_down
    fz = g - az
    ah = math.sqrt(ax * ax + ay * ay)
    ah_max = fz * math.tan(max_tilt)
    if ah > ah_max:
        s = ah_max / ah
        ax, ay = ax * s, ay * s
    fx, fy = -ax, -ay
    fn = math.sqrt(fx * fx + fy * fy + fz * fz)
    z0, z1, z2 = fx / fn, fy / fn, fz / fn
    lam = mass * (fx * R[2] + fy * R[5] + fz * R[8])
    if lam < 0.0:
        lam = 0.0
    xc0, xc1 = math.cos(yaw_sp), math.sin(yaw_sp)
    y0, y1, y2 = -z2 * xc1, z2 * xc0, z0 * xc1 - z1 * xc0
    yn = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    y0, y1, y2 = y0 / yn, y1 / yn, y2 / yn
    x0, x1, x2 = y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = R
    m12 = x0 * r12 + x1 * r22 + x2 * r32
    m21 = y0 * r11 + y1 * r21 + y2 * r31
    m13 = x0 * r13 + x1 * r23 + x2 * r33
    m31 = z0 * r11 + z1 * r21 + z2 * r31
    m23 = y0 * r13 + y1 * r23 + y2 * r33
    m32 = z0 * r12 + z1 * r22 + z2 * r32
    e0 = 0.5 * (m32 - m23)
    e1 = 0.5 * (m13 - m31)
    e2 = 0.5 * (m21 - m12)
    return -k_att * e0, -k_att * e1, -k_att * e2, lam


@njit(cache=True)
def _mj(x):
    """mission.trajectories._mj."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    x2 = x * x
    return (x2 * x * (10.0 + x * (-15.0 + 6.0 * x)),
            30.0 * x2 * (1.0 - x) * (1.0 - x),
            60.0 * x * (1.0 + x * (-3.0 + 2.0 * x)))


@njit(cache=True)
def _mj_int(x):
    x4 = x * x * x * x
    return x4 * (2.5 + x * (-3.0 + x))


@njit(cache=True)
def minjerk_at(t_us, t0_us, dur_s):
    """core._MinJerk3.at's progress (s, s', s'')."""
    x = (t_us - t0_us) * 1e-6 / dur_s
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    s = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    ds = 30.0 * x * x * (1.0 - x) * (1.0 - x) / dur_s
    dds = 60.0 * x * (1.0 + x * (-3.0 + 2.0 * x)) / (dur_s * dur_s)
    return s, ds, dds


@njit(cache=True)
def approach_reference(h0_m, h_star_m, t_s, kp, contact_on_n, max_duration_s, spd, creep,
                       creep_factor):
    """core.approach_reference (its module constants passed in)."""
    dist = h0_m - h_star_m
    if dist <= 0.0:
        t_a = 0.0
        dist = 0.0
        h_star_m = h0_m
    else:
        t_a = max(1.0, min(1.875 * dist / spd, max_duration_s))
    if t_s < t_a:
        x = t_s / t_a
        s = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
        ds = 30.0 * x * x * (1.0 - x) * (1.0 - x) / t_a
        dds = 60.0 * x * (1.0 + x * (-3.0 + 2.0 * x)) / (t_a * t_a)
        return h0_m - dist * s, -dist * ds, -dist * dds
    h_floor = h_star_m - creep_factor * contact_on_n / kp
    h = h_star_m - creep * (t_s - t_a)
    if h <= h_floor:
        return h_floor, 0.0, 0.0
    return h, -creep, 0.0


# ---------------------------------------------------------------------------------------------
# mission.surfaces: decomposition (flat tuple) and q_l

@njit(cache=True)
def decompose(CP, y0, y1, y2, u0, u1, u2, m):
    """Surface.decompose as a flat tuple: (h, n[3], t1[3], t2[3], v_l[2], v_h, q_l[2],
    B[4], Bdot[4], Q_l[4], Q_lh[2], Q_hl[2]) (matrices row by row)."""
    kind = CP[P_SKIND]
    S = P_SURF
    if kind == 0.0:
        n0, n1, n2 = CP[S], CP[S + 1], CP[S + 2]
        a0, a1, a2 = CP[S + 3], CP[S + 4], CP[S + 5]
        b0, b1, b2 = CP[S + 6], CP[S + 7], CP[S + 8]
        p0, p1, p2 = y0 - CP[S + 9], y1 - CP[S + 10], y2 - CP[S + 11]
        return (n0 * p0 + n1 * p1 + n2 * p2, n0, n1, n2, a0, a1, a2, b0, b1, b2,
                a0 * u0 + a1 * u1 + a2 * u2, b0 * u0 + b1 * u1 + b2 * u2,
                n0 * u0 + n1 * u1 + n2 * u2,
                a0 * p0 + a1 * p1 + a2 * p2, b0 * p0 + b1 * p1 + b2 * p2,
                1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if kind == 1.0:
        p0, p1, p2 = y0 - CP[S], y1 - CP[S + 1], y2 - CP[S + 2]
        rxy = math.sqrt(p0 * p0 + p1 * p1)
        rho = math.sqrt(rxy * rxy + p2 * p2)
        if rho < 1e-12:
            rho = 1e-12
        vt = math.atan2(rxy, p2)
        vp = math.atan2(p1, p0)
        st, ct = rxy / rho, p2 / rho
        if rxy > 1e-12:
            sp, cp = p1 / rxy, p0 / rxy
        else:
            sp, cp = math.sin(vp), math.cos(vp)
        n0, n1, n2 = st * cp, st * sp, ct
        e0, e1, e2 = ct * cp, ct * sp, -st
        f0, f1, f2 = -sp, cp, 0.0
        vl1 = e0 * u0 + e1 * u1 + e2 * u2
        vl2 = f0 * u0 + f1 * u1
        vh = n0 * u0 + n1 * u1 + n2 * u2
        sts = st if st > 1e-9 else 1e-9
        vt_dot = vl1 / rho
        vp_dot = vl2 / (rho * sts)
        ql = m * ct * vp_dot
        return (rho - CP[S + 3], n0, n1, n2, e0, e1, e2, f0, f1, f2, vl1, vl2, vh, vt, vp,
                rho, 0.0, 0.0, rho * st,
                vh, 0.0, 0.0, vh * st + rho * ct * vt_dot,
                0.0, -ql, ql, 0.0,
                m * vt_dot, m * st * vp_dot,
                -m * vt_dot, -m * st * vp_dot)
    p0, p1 = y0 - CP[S], y1 - CP[S + 1]
    rho = math.sqrt(p0 * p0 + p1 * p1)
    if rho < 1e-12:
        c, s, rho = 1.0, 0.0, 1e-12
    else:
        c, s = p0 / rho, p1 / rho
    vl1 = -s * u0 + c * u1
    vh = c * u0 + s * u1
    vp_dot = vl1 / rho
    return (rho - CP[S + 3], c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0, vl1, u2, vh,
            math.atan2(p1, p0), y2,
            rho, 0.0, 0.0, 1.0, vh, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            m * vp_dot, 0.0, -m * vp_dot, 0.0)


@njit(cache=True)
def q_l(CP, y0, y1, y2):
    """Surface.q_l."""
    kind = CP[P_SKIND]
    S = P_SURF
    if kind == 0.0:
        p0, p1, p2 = y0 - CP[S + 9], y1 - CP[S + 10], y2 - CP[S + 11]
        return (CP[S + 3] * p0 + CP[S + 4] * p1 + CP[S + 5] * p2,
                CP[S + 6] * p0 + CP[S + 7] * p1 + CP[S + 8] * p2)
    if kind == 1.0:
        p0, p1, p2 = y0 - CP[S], y1 - CP[S + 1], y2 - CP[S + 2]
        return (math.atan2(math.sqrt(p0 * p0 + p1 * p1), p2), math.atan2(p1, p0))
    return (math.atan2(y1 - CP[S + 1], y0 - CP[S]), y2)


# ---------------------------------------------------------------------------------------------
# mission.trajectories.Trajectory.at

@njit(cache=True)
def _warp(CS, t):
    D, tb = CS[C_TDUR], CS[C_TBLEND]
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= D:
        return CS[C_TTAUEND], 0.0, 0.0
    if tb <= 0.0:
        return t, 1.0, 0.0
    if t < tb:
        x = t / tb
        s, ds, _ = _mj(x)
        return tb * _mj_int(x), s, ds / tb
    if t > D - tb:
        x = (D - t) / tb
        s, ds, _ = _mj(x)
        return CS[C_TTAUEND] - tb * _mj_int(x), s, -ds / tb
    return t - 0.5 * tb, 1.0, 0.0


@njit(cache=True)
def traj_at(CS, WP, t_s):
    q0a, q0b = CS[C_TQ0], CS[C_TQ0 + 1]
    kind = CS[C_TRAJ_KIND]
    if kind == 0.0:
        return q0a, q0b, 0.0, 0.0, 0.0, 0.0
    if kind == 1.0:
        L = CS[C_TLINE]
        s, ds, dds = _mj(t_s / L)
        A0, A1 = CS[C_TA], CS[C_TA + 1]
        return (q0a + A0 * s, q0b + A1 * s, A0 * ds / L, A1 * ds / L,
                A0 * dds / (L * L), A1 * dds / (L * L))
    if kind == 4.0:
        N = int(CS[C_TNWP])
        seg = CS[C_TDUR] / N
        if t_s <= 0.0:
            return q0a, q0b, 0.0, 0.0, 0.0, 0.0
        i = min(int(t_s / seg), N - 1)
        if i > 0:
            a0, a1 = WP[i - 1, 0], WP[i - 1, 1]
        else:
            a0, a1 = 0.0, 0.0
        b0, b1 = WP[i, 0], WP[i, 1]
        s, ds, dds = _mj((t_s - i * seg) / seg)
        d0, d1 = b0 - a0, b1 - a1
        return (q0a + a0 + d0 * s, q0b + a1 + d1 * s, d0 * ds / seg, d1 * ds / seg,
                d0 * dds / (seg * seg), d1 * dds / (seg * seg))
    tau, w1, w2 = _warp(CS, t_s)
    om = CS[C_TOM]
    sn, cs = math.sin(om * tau), math.cos(om * tau)
    if kind == 2.0:
        A0, A1 = CS[C_TA], CS[C_TA + 1]
        f0, f1 = A0 * sn, A1 * sn
        g0, g1 = A0 * om * cs, A1 * om * cs
        h0, h1 = -A0 * om * om * sn, -A1 * om * om * sn
    else:
        r = CS[C_TA]
        f0, f1 = r * (cs - 1.0), r * sn
        g0, g1 = -r * om * sn, r * om * cs
        h0, h1 = -r * om * om * cs, -r * om * om * sn
    return (q0a + f0, q0b + f1, g0 * w1, g1 * w1, h0 * w1 * w1 + g0 * w2, h1 * w1 * w1 + g1 * w2)


# ---------------------------------------------------------------------------------------------
# the steady step

@njit(cache=True)
def _carry(X, CP, t, u_h14):
    """core._carry with carry_from None (the first step after a fallback is Python's)."""
    if X[C_CARRY_U] == 0.0:
        return 0.0
    tr = CP[P_TRAMP]
    x = 1.0 if tr <= 0.0 else (t - X[C_CARRY_T0]) * 1e-6 / tr
    if x >= 1.0:
        X[C_CARRY_U] = 0.0
        return 0.0
    return X[C_CARRY_U] * (1.0 - x * x * x * (10.0 + x * (-15.0 + 6.0 * x)))


@njit(cache=True)
def _u15(X, CP, dvl1, dvl2, dvh, qhl1, qhl2, f_h, dt_us):
    """core._integrate_and_u15 + control.force_u_h."""
    if dt_us > 0 and f_h == f_h:
        X[C_IF] += (f_h - X[C_FD]) * dt_us * 1e-6
        lim = CP[P_IFLIM]
        if X[C_IF] > lim:
            X[C_IF] = lim
        elif X[C_IF] < -lim:
            X[C_IF] = -lim
    return qhl1 * dvl1 + qhl2 * dvl2 - X[C_FD] + CP[P_KI] * X[C_IF] - CP[P_FB] * dvh


@njit(cache=True)
def ctrl_step(CS, CP, WP, smp, OUT):
    """One steady controller step for the sample `smp` (module doc): 0 = done (CS updated, OUT
    filled), else a reason code and CS untouched."""
    t = smp[S_T]
    if CS[C_T_OK] == 0.0 or CS[C_DONE] != 0.0 or CS[C_ENDKIND] != 0.0:
        return 1
    if not t > CS[C_T]:
        return 2                                   # duplicate sample: Python's
    ph = CS[C_PHASE]
    if ph == 0.0:
        return 3
    X = CS.copy()
    dt_us = t - X[C_T]
    X[C_T] = t
    px, py, pz = smp[S_POS], smp[S_POS + 1], smp[S_POS + 2]
    vx, vy, vz = smp[S_VEL], smp[S_VEL + 1], smp[S_VEL + 2]
    R = quat_to_rot(smp[S_Q], smp[S_Q + 1], smp[S_Q + 2], smp[S_Q + 3])
    w0, w1, w2 = smp[S_W], smp[S_W + 1], smp[S_W + 2]
    d1, d3, al = CP[P_SD1], CP[P_SD3], CP[P_AL]
    nu0, nu1, nu2 = omega_to_nu(d1, d3, al, w0, w1, w2)
    m = CP[P_M]
    g = CP[P_G]
    mode = smp[S_MODE]
    armed = smp[S_ARMED] != 0.0
    landed = smp[S_LANDED] != 0.0
    # ---- supervision (not in land)
    if ph != 7.0:
        if mode != 1.0 or not armed:
            return 10
        wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if wn > CP[P_MAXRATE]:
            return 11
        if tilt_rad(R) > CP[P_MAXTILT]:
            return 12
        if math.sqrt(nu0 * nu0 + nu1 * nu1) > CP[P_MAXNU]:
            return 13
    law = X[C_LAW]
    st_fd = 0.0
    f_h = _NAN
    have_q = False
    ql0 = ql1 = qd0 = qd1 = _NAN
    if ph == 3.0 or ph == 4.0 or ph == 5.0:
        # ---------------------------------------------------------------- hybrid
        (y0, y1, y2), (yd0, yd1, yd2) = tip_state(px, py, pz, vx, vy, vz, R, w0, w1, w2,
                                                  CP[P_D0], CP[P_D1], CP[P_D2])
        dec = decompose(CP, y0, y1, y2, yd0, yd1, yd2, m)
        h = dec[0]
        n0, n1, n2 = dec[1], dec[2], dec[3]
        a0, a1, a2 = dec[4], dec[5], dec[6]
        b0, b1, b2 = dec[7], dec[8], dec[9]
        vl1, vl2, vh = dec[10], dec[11], dec[12]
        fresh = smp[S_WT_OK] != 0.0 and t - smp[S_WT] <= CP[P_STALEUS]
        if fresh:
            fe0, fe1, fe2 = mat_vec(R, smp[S_F], smp[S_F + 1], smp[S_F + 2])
            f_h = n0 * fe0 + n1 * fe1 + n2 * fe2
            fl0 = a0 * fe0 + a1 * fe1 + a2 * fe2
            fl1 = b0 * fe0 + b1 * fe1 + b2 * fe2
        else:
            fl0 = fl1 = 0.0
        if not fresh:
            X[C_ON_OK] = 0.0
            X[C_OFF_OK] = 0.0
            if X[C_STALEW] == 0.0:
                return 20
            if law == 2.0:
                return 21
        else:
            X[C_STALEW] = 0.0
            if law == 1.0 and (ph == 3.0 or ph == 4.0):
                if f_h > CP[P_CON]:
                    if X[C_ON_OK] == 0.0:
                        X[C_ON_OK] = 1.0
                        X[C_ON] = t
                    if t - X[C_ON] >= CP[P_ONUS]:
                        return 22
                else:
                    X[C_ON_OK] = 0.0
            elif law == 2.0:
                if f_h < CP[P_COFF]:
                    if X[C_OFF_OK] == 0.0:
                        X[C_OFF_OK] = 1.0
                        X[C_OFF] = t
                    if t - X[C_OFF] >= CP[P_OFFUS]:
                        return 23
                else:
                    X[C_OFF_OK] = 0.0
        contacted = X[C_CONTACTED] != 0.0
        if ph == 3.0 and not contacted and t - X[C_TPH] > CP[P_APPTO_US]:
            return 24
        if ph == 4.0:
            if not contacted and t - X[C_TPH] > CP[P_APPTO_US]:
                return 25
            if contacted and t - X[C_TRAJ_T0] >= CP[P_FDUR_US]:
                return 26
        if X[C_TRAJ_OK] != 0.0:
            qd0, qd1, qdd0, qdd1, qddd0, qddd1 = traj_at(CS, WP, (t - X[C_TRAJ_T0]) * 1e-6)
        else:
            qd0, qd1 = X[C_QHOLD], X[C_QHOLD + 1]
            qdd0 = qdd1 = qddd0 = qddd1 = 0.0
        # (13) tangential_u_l
        bb11, bb12, bb21, bb22 = dec[15], dec[16], dec[17], dec[18]
        det = bb11 * bb22 - bb12 * bb21
        qv1 = (bb22 * vl1 - bb12 * vl2) / det
        qv2 = (-bb21 * vl1 + bb11 * vl2) / det
        ql0, ql1 = dec[13], dec[14]
        e1 = ql0 - qd0
        e2 = ql1 - qd1
        if CP[P_PER0] != 0.0:
            e1 = wrap_pi(e1)
        if CP[P_PER1] != 0.0:
            e2 = wrap_pi(e2)
        k = CP[P_TK]
        bt = CP[P_TB]
        aa1 = m * qddd0 - bt * (qv1 - qdd0) - k * e1
        aa2 = m * qddd1 - bt * (qv2 - qdd1) - k * e2
        c11, c12, c21, c22 = dec[19], dec[20], dec[21], dec[22]
        l11, l12, l21, l22 = dec[23], dec[24], dec[25], dec[26]
        CC11 = m * c11 + l11 * bb11 + l12 * bb21
        CC12 = m * c12 + l11 * bb12 + l12 * bb22
        CC21 = m * c21 + l21 * bb11 + l22 * bb21
        CC22 = m * c22 + l21 * bb12 + l22 * bb22
        qlh1, qlh2 = dec[27], dec[28]
        qhl1, qhl2 = dec[29], dec[30]
        ul0 = qlh1 * vh + CC11 * qv1 + CC12 * qv2 + bb11 * aa1 + bb12 * aa2 - fl0
        ul1 = qlh2 * vh + CC21 * qv1 + CC22 * qv2 + bb21 * aa1 + bb22 * aa2 - fl1
        if ph == 5.0:
            # core._retreat_u_h
            if law == 2.0:
                tr = CP[P_TRAMP]
                if tr <= 0.0 or X[C_UNLOAD_FROM] <= 0.0:
                    x = 1.0
                else:
                    x = (t - X[C_UNLOAD_T0]) * 1e-6 / tr
                if not x < 1.0:
                    return 30                      # unloaded: law switch + event
                if CP[P_SMOOTH] != 0.0:
                    x = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
                X[C_FD] = X[C_UNLOAD_FROM] * (1.0 - x)
                u_h = _u15(X, CP, vl1, vl2, vh, qhl1, qhl2, f_h, dt_us)
            else:
                if X[C_HREF_OK] == 0.0:
                    return 31
                if t - X[C_HREF_T0] >= CP[P_RDUR_US]:
                    return 32
                s, ds, dds = minjerk_at(t, X[C_HREF_T0], X[C_HREF_DUR])
                d_ = X[C_HREF_D]
                h_r, hd_r, hdd_r = X[C_HREF_P0] + d_ * s, d_ * ds, d_ * dds
                u_h = (qhl1 * vl1 + qhl2 * vl2 - CP[P_AKV] * (vh - hd_r)
                       - CP[P_AKP] * (h - h_r) + m * hdd_r)
                if X[C_CARRY_FROM_OK] != 0.0:
                    return 33
                u_h = u_h + _carry(X, CP, t, u_h)
        elif law == 2.0:
            tr = CP[P_TRAMP]
            x = 1.0 if tr <= 0.0 else min(1.0, (t - X[C_RAMPT0]) * 1e-6 / tr)
            if CP[P_SMOOTH] != 0.0:
                x = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
            X[C_FD] = X[C_FD0] + (CP[P_F] - X[C_FD0]) * x
            u_h = _u15(X, CP, vl1, vl2, vh, qhl1, qhl2, f_h, dt_us)
        else:
            if X[C_H0] != X[C_H0]:
                X[C_H0] = h
                X[C_HT0] = t
            h_r, hd_r, hdd_r = approach_reference(
                X[C_H0], CP[P_HSTAR], (t - X[C_HT0]) * 1e-6, CP[P_AKP], CP[P_CON],
                CP[P_APPFRAC] * CP[P_APPTO_S], CP[P_APPSPD], CP[P_CREEP], CP[P_CREEPF])
            u_h = (qhl1 * vl1 + qhl2 * vl2 - CP[P_AKV] * (vh - hd_r) - CP[P_AKP] * (h - h_r)
                   + m * hdd_r)
            if X[C_CARRY_FROM_OK] != 0.0:
                return 34
            u_h += _carry(X, CP, t, u_h)
        X[C_UHL] = u_h
        # (16)
        ux = a0 * ul0 + b0 * ul1 + n0 * u_h
        uy = a1 * ul0 + b1 * ul1 + n1 * u_h
        uz = a2 * ul0 + b2 * ul1 + n2 * u_h
        cd = CP[P_CDAMP]
        if cd > 0.0:
            kk = m * cd
            du0, du1, du2 = mat_vec(R, -kk * d3 * nu1, -kk * al * nu0, 0.0)
            ux, uy, uz = ux + du0, uy + du1, uz + du2
        n1d, n2d, lam = decode(R, w0, w1, w2, ux, uy, uz, d1, d3, al, m, g)
        nm = CP[P_NU3]
        if nm == 0.0:
            n3d = -CP[P_KAPPA] * nu2
        elif nm == 1.0:
            n3d = nu3dot_yaw(R, w0, w1, w2, nu0, nu1, nu2, n1d, n2d, X[C_YAW0], d1, d3, al,
                             CP[P_KAPPA], CP[P_YAWKP], CP[P_NU3LIM])
        else:
            n3d = nu3dot_stabilize(nu0, nu1, nu2, n1d, n2d, d1, d3, CP[P_EPS], CP[P_KAPPA])
        wd0, wd1, wd2 = nu_to_omega(d1, d3, al, n1d, n2d, n3d)
        if X[C_OD_OK] == 0.0 or dt_us > CP[P_ODGAP_US]:
            od0, od1, od2 = w0, w1, w2
        else:
            hh = dt_us * 1e-6
            od0 = X[C_OD] + X[C_WDP] * hh
            od1 = X[C_OD + 1] + X[C_WDP + 1] * hh
            od2 = X[C_OD + 2] + X[C_WDP + 2] * hh
        X[C_OD_OK] = 1.0
        X[C_OD] = od0
        X[C_OD + 1] = od1
        X[C_OD + 2] = od2
        X[C_WDP] = wd0
        X[C_WDP + 1] = wd1
        X[C_WDP + 2] = wd2
        T = CP[P_T]
        r0, r1, r2 = od0 + wd0 * T, od1 + wd1 * T, od2 + wd2 * T
        st_fd = X[C_FD]
        have_q = True
    else:
        # ---------------------------------------------------------------- free flight
        if ph == 7.0:
            # core._free, the land phase
            if landed and not armed:
                return 40                          # finished
            if mode != 3.0 and not landed:
                last = X[C_REQ_LAND]
                if last != last or t - last >= CP[P_RETRY_US]:
                    return 41                      # a "land" request
            if landed and armed:
                if X[C_LS_OK] == 0.0:
                    X[C_LS_OK] = 1.0
                    X[C_LS] = t
                elif t - X[C_LS] >= CP[P_DISARM_US]:
                    last = X[C_REQ_DISARM]
                    if last != last or t - last >= CP[P_RETRY_US]:
                        return 42
            else:
                X[C_LS_OK] = 0.0
            if t - X[C_TPH] > CP[P_LANDTO_US]:
                return 43
            if X[C_HOLDP_OK] != 0.0:
                sx, sy, sz = X[C_HOLDP], X[C_HOLDP + 1], X[C_HOLDP + 2]
            else:
                sx, sy, sz = px, py, pz
            r0, r1, r2, lam = free_flight(px, py, pz, vx, vy, vz, R, sx, sy, sz, 0.0, 0.0, 0.0,
                                          0.0, 0.0, 0.0, X[C_YAW0], m, g, CP[P_PKP], CP[P_PKD],
                                          CP[P_ATT], CP[P_FREETILT], 5.0, 5.0)
        else:
            if X[C_REF_OK] == 0.0:
                return 44
            s, ds, dds = minjerk_at(t, X[C_REF_T0], X[C_REF_DUR])
            sx = X[C_REF_P0] + X[C_REF_D] * s
            sy = X[C_REF_P0 + 1] + X[C_REF_D + 1] * s
            sz = X[C_REF_P0 + 2] + X[C_REF_D + 2] * s
            r0, r1, r2, lam = free_flight(
                px, py, pz, vx, vy, vz, R, sx, sy, sz, X[C_REF_D] * ds, X[C_REF_D + 1] * ds,
                X[C_REF_D + 2] * ds, X[C_REF_D] * dds, X[C_REF_D + 1] * dds,
                X[C_REF_D + 2] * dds, X[C_YAW0], m, g, CP[P_PKP], CP[P_PKD], CP[P_ATT],
                CP[P_FREETILT], 5.0, 5.0)
            X[C_HOLDP_OK] = 1.0
            X[C_HOLDP] = sx
            X[C_HOLDP + 1] = sy
            X[C_HOLDP + 2] = sz
            ref_end = X[C_REF_T0] + float(int(X[C_REF_DUR] * 1e6))
            if ph == 1.0 and t >= ref_end:
                ex, ey, ez = px - sx, py - sy, pz - sz
                err = math.sqrt(0 + math.pow(ex, 2.0) + math.pow(ey, 2.0) + math.pow(ez, 2.0))
                spd = math.sqrt(0 + vx * vx + vy * vy + vz * vz)
                if abs(err - 0.15) < 1e-12:
                    return 49                      # (x ** 2 vs x * x: let Python decide)
                if err < 0.15 and spd < 0.3:
                    return 45
                if t - ref_end > CP[P_SETTLETO_US]:
                    return 46
            elif ph == 2.0 and t >= X[C_SETTLE]:
                return 47
            elif ph == 6.0 and t - X[C_TPH] >= CP[P_HOLD_US]:
                return 48
        X[C_LAW] = 0.0
        X[C_OD_OK] = 0.0                           # law None: omega_d = None
        law = 0.0
    # ---- thrust clamp and status
    lmax = CP[P_LMAX]
    if lam > lmax:
        if X[C_SATW] == 0.0:
            return 50                              # the first saturation warning
        lam = lmax
    elif lam < 0.0:
        lam = 0.0
    if not have_q:
        (y0, y1, y2), _v = tip_state(px, py, pz, vx, vy, vz, R, w0, w1, w2, CP[P_D0], CP[P_D1],
                                     CP[P_D2])
        ql0, ql1 = q_l(CP, y0, y1, y2)
    OUT[O_R0] = r0
    OUT[O_R1] = r1
    OUT[O_R2] = r2
    OUT[O_LAM] = lam
    OUT[O_TN] = lam / lmax
    OUT[O_LAW] = law
    OUT[O_FD] = st_fd if law == 2.0 else 0.0
    OUT[O_FH] = f_h
    OUT[O_QL] = ql0
    OUT[O_QL + 1] = ql1
    OUT[O_QD] = qd0
    OUT[O_QD + 1] = qd1
    OUT[O_NU] = nu0
    OUT[O_NU + 1] = nu1
    OUT[O_NU + 2] = nu2
    CS[:] = X
    return 0


# ---------------------------------------------------------------------------------------------
# the Python side

def _f(x) -> float:
    return _NAN if x is None else float(x)


def supported(core) -> bool:
    """Whether the kernel can take this core's steady steps (the stock classes)."""
    from mission.surfaces import Cylinder, Plane, Sphere
    from mission.trajectories import Trajectory

    from .core import OffboardCore, _MinJerk3

    return (isinstance(core, OffboardCore) and type(core.surface) in (Plane, Sphere, Cylinder)
            and _MinJerk3 is not None and Trajectory is not None
            and core.c.nu3_mode in ("zero", "yaw", "stabilize")
            and len(core.task.trajectory_waypoints_q) <= MAX_WAYPOINTS)


class CtrlAccel:
    """The compiled steady step for one OffboardCore (see the module doc)."""

    def __init__(self, core):
        from . import core as K

        self.K = K
        c, t = core.c, core.task
        P = np.zeros(CP_SIZE)
        P[P_M], P[P_G], P[P_LMAX], P[P_T] = core.m, core.g, core.lam_max, core.T
        P[P_D0], P[P_D1], P[P_D2] = core.d
        P[P_SD1], P[P_SD3], P[P_AL] = core.d1, core.d3, core.alpha
        s = core.surface
        if s.kind == "plane":
            P[P_SKIND] = 0.0
            P[P_SURF:P_SURF + 12] = (*s.n, *s.t1, *s.t2, *s.p)
        else:
            P[P_SKIND] = 1.0 if s.kind == "sphere" else 2.0
            P[P_SURF:P_SURF + 4] = (*s.center, s.r)
        P[P_PER0], P[P_PER1] = (1.0 if v else 0.0 for v in core.periodic)
        P[P_TK], P[P_TB] = c.tangential_k, c.tangential_b
        P[P_AKP], P[P_AKV], P[P_HSTAR] = c.approach_kp, c.approach_kv, c.approach_h_star_m
        P[P_KI], P[P_FB], P[P_IFLIM] = c.force_ki_1_s, c.force_b_n_s_m, core.if_limit
        P[P_F], P[P_TRAMP] = c.force_desired_n, c.force_ramp_time_s
        P[P_CON], P[P_COFF] = c.contact_on_n, c.contact_off_n
        P[P_ONUS], P[P_OFFUS], P[P_STALEUS] = core.on_us, core.off_us, core.stale_us
        P[P_NU3] = {"zero": 0.0, "yaw": 1.0, "stabilize": 2.0}[c.nu3_mode]
        P[P_EPS], P[P_KAPPA], P[P_YAWKP] = c.nu3_eps, c.nu3_kappa_1_s, c.yaw_kp_1_s
        P[P_CDAMP] = c.internal_damping_1_s
        P[P_PKP], P[P_PKD], P[P_ATT] = c.position_kp_1_s2, c.position_kd_1_s, c.attitude_gain_1_s
        P[P_MAXRATE], P[P_MAXTILT], P[P_MAXNU] = c.max_rate_rad_s, core.max_tilt, c.max_nu_rad_s
        P[P_APPTO_US] = int(t.approach_timeout_s * 1e6)
        P[P_APPTO_S] = t.approach_timeout_s
        P[P_FDUR_US] = int(t.force_duration_s * 1e6)
        P[P_RDUR_US] = int(t.retreat_duration_s * 1e6)
        P[P_LANDTO_US] = int(t.land_timeout_s * 1e6)
        P[P_HOLD_US] = int(K.HOLD_AFTER_HYBRID_S * 1e6)
        P[P_RETRY_US] = int(K.REQUEST_RETRY_S * 1e6)
        P[P_SETTLETO_US] = int(K.TAKEOFF_SETTLE_TIMEOUT_S * 1e6)
        P[P_FREETILT] = K.FREE_MAX_TILT_RAD
        P[P_NU3LIM] = K.NU3_LIMIT_RAD_S
        P[P_SMOOTH] = 1.0 if K.SMOOTH_RAMP else 0.0
        P[P_DISARM_US] = int(K.DISARM_AFTER_LANDED_S * 1e6)
        P[P_APPSPD], P[P_CREEP] = K.APPROACH_SPEED_M_S, K.CREEP_SPEED_M_S
        P[P_APPFRAC], P[P_CREEPF] = K.APPROACH_TIME_FRACTION, K.CREEP_FORCE_FACTOR
        P[P_ODGAP_US] = int(K.OMEGA_D_MAX_GAP_S * 1e6)
        self.P = P
        self.S = np.zeros(CS_SIZE)
        self.WP = np.zeros((MAX_WAYPOINTS, 2))
        self.OUT = np.zeros(OUT_SIZE)
        self.owned = False             # True: CS holds the state, the attributes are stale
        self.dirty = False             # a compiled step changed CS since the pack
        self.bails: dict[int, int] = {}  # reason code -> steps handed to the reference
        # compile (first use; cached on disk) now
        ctrl_step(self.S.copy(), P, self.WP, (0.0,) * SAMPLE_SIZE, self.OUT)

    # ---------------------------------------------------------------- state transfer
    def pack(self, core) -> None:
        """The core's attributes -> CS."""
        S = self.S
        S[:] = 0.0
        S[C_PHASE] = PHASES.get(core.phase, 0)
        S[C_LAW] = LAWS[core.law]
        S[C_T_OK] = 0.0 if core.t_us is None else 1.0
        S[C_T] = _f(core.t_us)
        S[C_TPH] = core.t_phase_us
        S[C_YAW0] = core.yaw0
        if core.hold_p is not None:
            S[C_HOLDP_OK] = 1.0
            S[C_HOLDP:C_HOLDP + 3] = core.hold_p
        ref = core.ref
        if ref is not None:
            S[C_REF_OK] = 1.0
            S[C_REF_P0:C_REF_P0 + 3] = ref.p0
            S[C_REF_D:C_REF_D + 3] = ref.d
            S[C_REF_T0] = ref.t0_us
            S[C_REF_DUR] = ref.dur_s
        S[C_SETTLE] = core.settle_until_us
        if core.landed_since_us is not None:
            S[C_LS_OK] = 1.0
            S[C_LS] = core.landed_since_us
        S[C_REQ_LAND] = _f(core.requested.get("land"))
        S[C_REQ_DISARM] = _f(core.requested.get("disarm"))
        S[C_SATW] = 1.0 if core.sat_warned else 0.0
        if core.omega_d is not None:
            S[C_OD_OK] = 1.0
            S[C_OD:C_OD + 3] = core.omega_d
        S[C_WDP:C_WDP + 3] = core.wdot_prev
        S[C_IF] = core.I_f
        if core.on_since is not None:
            S[C_ON_OK] = 1.0
            S[C_ON] = core.on_since
        if core.off_since is not None:
            S[C_OFF_OK] = 1.0
            S[C_OFF] = core.off_since
        S[C_RAMPT0] = core.ramp_t0_us
        S[C_STALEW] = 1.0 if core.stale_warned else 0.0
        S[C_CONTACTED] = 1.0 if core.contacted else 0.0
        tr = core.traj
        if tr is not None:
            S[C_TRAJ_OK] = 1.0
            S[C_TRAJ_T0] = core.traj_t0_us
            S[C_TRAJ_KIND] = TRAJ[tr.kind]
            S[C_TQ0:C_TQ0 + 2] = tr.q0
            S[C_TA:C_TA + 2] = tr.amplitude
            S[C_TPER], S[C_TDUR], S[C_TBLEND] = tr.period_s, tr.duration_s, tr.blend_s
            S[C_TLINE], S[C_TOM], S[C_TTAUEND] = tr.line_s, tr.omega, tr.tau_end
            S[C_TNWP] = len(tr.waypoints)
            self.WP[:] = 0.0
            for i, w in enumerate(tr.waypoints):
                self.WP[i] = w
        S[C_QHOLD:C_QHOLD + 2] = core.q_hold
        hr = core.h_ref
        if hr is not None:
            S[C_HREF_OK] = 1.0
            S[C_HREF_P0] = hr.p0[0]
            S[C_HREF_D] = hr.d[0]
            S[C_HREF_T0] = hr.t0_us
            S[C_HREF_DUR] = hr.dur_s
        S[C_UNLOAD_FROM] = core.unload_from
        S[C_UNLOAD_T0] = _f(core.unload_t0_us)
        S[C_H0] = core.h0
        S[C_HT0] = core.h_t0_us
        S[C_FD], S[C_FD0], S[C_UHL] = core.f_d, core.f_d0, core.u_h_last
        S[C_CARRY_FROM_OK] = 0.0 if core.carry_from is None else 1.0
        S[C_CARRY_U] = core.carry_u
        S[C_CARRY_T0] = core.carry_t0_us
        S[C_DONE] = 1.0 if core.done else 0.0
        S[C_ENDKIND] = 0.0 if core.end_kind is None else 1.0
        self.owned = True

    def sync(self, core) -> None:
        """CS -> the core's attributes the steady step changes (before Python steps again)."""
        if not self.owned:
            return
        self.owned = False
        if not self.dirty:
            return                      # no compiled step since the pack: nothing changed
        self.dirty = False
        v = self.S.tolist()
        core.t_us = int(v[C_T])
        if v[C_HOLDP_OK]:
            core.hold_p = (v[C_HOLDP], v[C_HOLDP + 1], v[C_HOLDP + 2])
        core.landed_since_us = int(v[C_LS]) if v[C_LS_OK] else None
        if not v[C_LAW]:
            core.law = None
        core.omega_d = (v[C_OD], v[C_OD + 1], v[C_OD + 2]) if v[C_OD_OK] else None
        core.wdot_prev = (v[C_WDP], v[C_WDP + 1], v[C_WDP + 2])
        core.I_f = v[C_IF]
        core.on_since = int(v[C_ON]) if v[C_ON_OK] else None
        core.off_since = int(v[C_OFF]) if v[C_OFF_OK] else None
        core.stale_warned = bool(v[C_STALEW])
        h0 = v[C_H0]
        core.h0 = h0
        if h0 == h0:
            core.h_t0_us = int(v[C_HT0])
        core.f_d = v[C_FD]
        core.u_h_last = v[C_UHL]
        core.carry_u = v[C_CARRY_U]

    # ---------------------------------------------------------------- one step
    def step(self, core, s):
        """The Output of a steady step for Sample s, or None (then the reference must run, and
        the attributes are in sync for it)."""
        if not self.owned:
            self.pack(core)
        wt = s.wrench_time_us
        f, tq = s.force_frd_n, s.torque_frd_nm
        p, v, q, w = s.position_ned_m, s.velocity_ned_m_s, s.quaternion_wxyz, \
            s.body_rates_frd_rad_s
        smp = (float(s.t_us), float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]),
               float(v[2]), float(q[0]), float(q[1]), float(q[2]), float(q[3]), float(w[0]),
               float(w[1]), float(w[2]), 0.0 if wt is None else 1.0,
               0.0 if wt is None else float(wt), float(f[0]), float(f[1]), float(f[2]),
               float(tq[0]), float(tq[1]), float(tq[2]), 1.0 if s.armed else 0.0,
               float(MODES.get(s.mode, 0)), 1.0 if s.landed else 0.0)
        code = ctrl_step(self.S, self.P, self.WP, smp, self.OUT)
        if code:
            self.bails[code] = self.bails.get(code, 0) + 1
            self.sync(core)
            return None
        self.dirty = True
        return self.output(core, s.t_us)

    def output(self, core, t_us: int):
        o = self.OUT.tolist()
        rates = (o[O_R0], o[O_R1], o[O_R2])
        law = LAW_NAMES[int(o[O_LAW])]
        out = self.K.Output(rates, o[O_TN])
        nan = self.K._NAN       # the reference's NaN object (dict == compares it by identity)
        f_h, qd0, qd1 = o[O_FH], o[O_QD], o[O_QD + 1]
        out.status = {
            "t_s": t_us * 1e-6,
            "phase": core.phase,
            "law": law,
            "force_desired_n": o[O_FD],
            "force_normal_n": f_h if f_h == f_h else nan,
            "q_l_m": [o[O_QL], o[O_QL + 1]],
            "q_d_m": [qd0 if qd0 == qd0 else nan, qd1 if qd1 == qd1 else nan],
            "nu": [o[O_NU], o[O_NU + 1], o[O_NU + 2]],
            "thrust_n": o[O_LAM],
            "rates_sp_frd_rad_s": [rates[0], rates[1], rates[2]],
        }
        core.last_out = out
        return out
