"""Compiled (numba) kernels of the plant's control period: physics, sensors, rate loop.

The plain-Python modules stay the readable reference (`physics.Physics`, `sensors.Sensors`,
`autopilot.Autopilot.rate_torque`); this module is the same arithmetic, written operation for
operation in the same order, compiled with `numba.njit(cache=True)` (no fastmath: IEEE results
identical to CPython's, the tests compare the two paths). PERFORMANCE.md rule 1: the plant step in
plain Python floats costs ~60-140 us per 4 ms period, the kernel a few us.

`period(S, P, RNG, BUF, BI, EV, t_j0, n_sub)` runs one control period: for each of the n_sub
physics steps the rate loop (on the latest gyro and tool-sensor sample), the actuator clamp and
lag, RK4 with automatic substeps, the derived quantities and events, the IMU and the force/torque
sensor (with its delay buffer); then the state estimate. Everything lives in flat arrays whose
layouts are the module constants below:
  S   float64 state (physics state + derived + sensor outputs + estimate + rate-loop state),
  P   float64 constants (mission values, precomputed bounds),
  RNG uint32 (8, 625): the Mersenne Twister state (624 words + index) of each sensor channel,
      exactly Python's `random.Random` (getstate/setstate round-trip), so the noise is the
      reference's number for number,
  BUF float64 (cap, 7), BI int64 [2]: the force sensor's delay ring (t_us, f[3], tau[3]),
  EV  float64 (16, 5): events of the period (step index j, kind code, three values for the text).
Returns the number of events. `PlantAccel` (below) packs the Python objects into these arrays and
writes the results back after every period (the physics' public attributes, the sensor samples,
the estimate, the PID state), so `Physics`, `Sensors` and `Autopilot` stay the objects everyone
reads; the physics' private step state, the random streams and the force sensor's buffer go back
only on `store()` (PlantCore.sync_sensors). The arrays also serve `aerotool.fastloop`, which runs
many periods (and the autopilot's OFFBOARD bookkeeping) in one compiled loop.

Frames: world NED, body FRD, quaternion wxyz body -> NED. Units SI.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mission.model import G_M_S2

__all__ = ["PlantAccel", "period", "mt_random", "warm_up"]

# ---------------------------------------------------------------------------------------------
# layouts (module constants: numba freezes them into the compiled code; they live in this file so
# that any change invalidates the cache)

# S: state
PX, PY, PZ, VX, VY, VZ, QW, QX, QY, QZ, WX, WY, WZ = range(13)
THR = 13                       # actual thrust after clamp and lag, N
TQ = 14                        # [3] actual torque, FRD N m
WN = 17                        # [6] contact wrench at the state (F world, T body)
NEAR = 23
GAM = 24
OM2 = 25
HOR = 26
COLL_PREV = 27
GND_PREV = 28
INC_PREV = 29
LAG_DT = 30
LAG_A = 31
NSUB = 32
TIP = 33                       # [3]
TIPV = 36                      # [3]
H = 39
NRM = 40                       # [3]
FE = 43                        # [3] contact force NED
FB = 46                        # [3] contact force FRD
TC = 49                        # [3] contact torque FRD
GF = 52                        # [3] ground force NED
INC = 55
ONG = 56
FEET = 57
LANDED = 58
COLL = 59
SF = 60                        # [3] specific force FRD
EXT = 63                       # [3] external force NED
GYRO = 66
ACC = 69
FORCE = 72
TORQ = 75
WTS = 78                       # wrench sample time, us
EPOS = 79
EVEL = 82
EQ = 85                        # [4]
ERATE = 89
WD0 = 92
DWD = 95
WFF = 98
PIDI = 101
PREVG = 104
HASPREV = 107
ARMED = 108
APLANDED = 109
THRCMD = 110
S_SIZE = 111

# P: constants
P_MASS, P_INVM, P_G, P_JX, P_JY, P_JZ, P_IJX, P_IJY, P_IJZ, P_CX, P_CY, P_CZ = range(12)
P_D0, P_D1, P_D2 = 12, 13, 14
P_SKIND = 15                   # 0 plane, 1 sphere, 2 cylinder
P_S0, P_S1, P_S2, P_S3 = 16, 17, 18, 19   # plane n, c | centre, r
P_K, P_C, P_MU, P_VST = 20, 21, 22, 23
P_KG, P_CG, P_MUG, P_VSTG = 24, 25, 26, 27
P_PTS = 28                     # [8 x 3] feet 0-3, arm ends 4-7, body FRD m
P_SXY = 52
P_LG = 53
P_REACH = 54                   # wrench's reach (feet and arm ends)
P_MOBT = 55
P_LEVF = 56
P_LEVA = 57
P_TIPR = 58
P_ARMR = 59
P_HARD = 60
P_GREACH = 61
P_SXY2 = 62                    # physics._sxy
P_LGH = 63                     # landing_gear_height_m
P_TMAX = 64
P_TQMAX = 65                   # [3]
P_TAU = 68                     # motor time constant
P_DT = 69
P_PAPER = 70                   # 1 paper rate loop, 0 PID
P_BETA = 71
P_AJ = 72                      # [3] autopilot's J
P_AD = 75                      # [3] autopilot's tool offset
P_PIDP = 78
P_PIDI = 81
P_PIDD = 84
P_APMT = 87                    # [3] autopilot's torque limits
P_APDT = 90
P_SIG = 91                     # [8] noise std per channel (CHANNELS order)
P_BIAS = 99                    # [3]
P_DELAY = 102                  # force delay, us
P_RATE = 103                   # physics rate, Hz
P_SIZE = 104

# RNG channel rows (sensors.CHANNELS order)
CH_GYRO, CH_ACCEL, CH_POS, CH_VEL, CH_ATT, CH_RATE, CH_FORCE, CH_TORQUE = range(8)

# event codes
EV_COLL_BODY, EV_COLL_GROUND, EV_HARD, EV_CONTACT, EV_LOST = 1, 2, 3, 4, 5
EV_MAX = 16

_GAMMA_H_MAX = 2.5
_OMEGA_H_MAX = 0.5
_MAX_SUBSTEPS = 256
_NEAR_MARGIN_M = 2e-3
LANDED_SPEED_M_S = 0.1
LANDED_RATE_RAD_S = 0.3
_TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------------------------
# Python's random.Random (MT19937, genrand_res53), number for number

@njit(cache=True)
def _mt_twist(st):
    U = np.uint32(0x80000000)
    L = np.uint32(0x7fffffff)
    A = np.uint32(0x9908b0df)
    one = np.uint32(1)
    for kk in range(227):
        y = (st[kk] & U) | (st[kk + 1] & L)
        st[kk] = st[kk + 397] ^ (y >> one) ^ (A * (y & one))
    for kk in range(227, 623):
        y = (st[kk] & U) | (st[kk + 1] & L)
        st[kk] = st[kk - 227] ^ (y >> one) ^ (A * (y & one))
    y = (st[623] & U) | (st[0] & L)
    st[623] = st[396] ^ (y >> one) ^ (A * (y & one))


@njit(cache=True)
def _mt_u32(st):
    idx = np.int64(st[624])
    if idx >= 624:
        _mt_twist(st)
        idx = 0
    y = st[idx]
    st[624] = np.uint32(idx + 1)
    y ^= (y >> np.uint32(11))
    y ^= (y << np.uint32(7)) & np.uint32(0x9d2c5680)
    y ^= (y << np.uint32(15)) & np.uint32(0xefc60000)
    y ^= (y >> np.uint32(18))
    return y


@njit(cache=True)
def mt_random(st):
    """random.Random.random() on the state st (uint32[625]: 624 words + index)."""
    a = _mt_u32(st) >> np.uint32(5)
    b = _mt_u32(st) >> np.uint32(6)
    return (float(a) * 67108864.0 + float(b)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _normal3(st):
    """sensors._normal3: three N(0, 1) from four uniforms (Box-Muller, the fourth cosine)."""
    a = math.sqrt(-2.0 * math.log(1.0 - mt_random(st)))
    t = _TWO_PI * mt_random(st)
    b = math.sqrt(-2.0 * math.log(1.0 - mt_random(st)))
    return a * math.cos(t), a * math.sin(t), b * math.cos(_TWO_PI * mt_random(st))


# ---------------------------------------------------------------------------------------------
# physics (physics._make_kernels, Physics.step, Physics._derive)

@njit(cache=True)
def _h_n(P, y0, y1, y2):
    kind = P[P_SKIND]
    if kind == 0.0:
        n0 = P[P_S0]
        n1 = P[P_S1]
        n2 = P[P_S2]
        return n0 * y0 + n1 * y1 + n2 * y2 - P[P_S3], n0, n1, n2
    if kind == 1.0:
        p0 = y0 - P[P_S0]
        p1 = y1 - P[P_S1]
        p2 = y2 - P[P_S2]
        rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        if rho < 1e-12:
            return -P[P_S3], 0.0, 0.0, -1.0
        return rho - P[P_S3], p0 / rho, p1 / rho, p2 / rho
    p0 = y0 - P[P_S0]
    p1 = y1 - P[P_S1]
    rho = math.sqrt(p0 * p0 + p1 * p1)
    if rho < 1e-12:
        return -P[P_S3], 1.0, 0.0, 0.0
    return rho - P[P_S3], p0 / rho, p1 / rho, 0.0


@njit(cache=True)
def _wrench(P, px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, S, info):
    """physics wrench(); with info True it also stores the tool quantities (tip, h, n, forces)
    in S and returns, besides the wrench, the rotation and the ground-point maxima:
    (Fx, Fy, Fz, Tx, Ty, Tz, r20, r21, r22, r00, r01, r02, r10, r11, r12, n_max, slip_min)."""
    x2 = qx + qx
    y2 = qy + qy
    z2 = qz + qz
    xx = qx * x2
    yy = qy * y2
    zz = qz * z2
    xy = qx * y2
    xz = qx * z2
    yz = qy * z2
    wxq = qw * x2
    wyq = qw * y2
    wzq = qw * z2
    r00 = 1.0 - (yy + zz)
    r01 = xy - wzq
    r02 = xz + wyq
    r10 = xy + wzq
    r11 = 1.0 - (xx + zz)
    r12 = yz - wxq
    r20 = xz - wyq
    r21 = yz + wxq
    r22 = 1.0 - (xx + yy)
    d0 = P[P_D0]
    d1 = P[P_D1]
    d2 = P[P_D2]
    Fx = Fy = Fz = Tx = Ty = Tz = 0.0
    tipx = px + r00 * d0 + r01 * d1 + r02 * d2
    tipy = py + r10 * d0 + r11 * d1 + r12 * d2
    tipz = pz + r20 * d0 + r21 * d1 + r22 * d2
    hh, n0, n1, n2 = _h_n(P, tipx, tipy, tipz)
    if hh < 0.0 or info:
        ox = wy * d2 - wz * d1
        oy = wz * d0 - wx * d2
        oz = wx * d1 - wy * d0
        ydx = vx + r00 * ox + r01 * oy + r02 * oz
        ydy = vy + r10 * ox + r11 * oy + r12 * oz
        ydz = vz + r20 * ox + r21 * oy + r22 * oz
        N = fx = fy = fz = bx = by = bz = slip = 0.0
        if hh < 0.0:
            vn = n0 * ydx + n1 * ydy + n2 * ydz
            N = -P[P_K] * hh - P[P_C] * vn
            if N > 0.0:
                fx = N * n0
                fy = N * n1
                fz = N * n2
                MU = P[P_MU]
                if MU > 0.0:
                    sx = ydx - vn * n0
                    sy = ydy - vn * n1
                    sz = ydz - vn * n2
                    slip = math.sqrt(sx * sx + sy * sy + sz * sz)
                    VST = P[P_VST]
                    kf = MU * N / (slip if slip > VST else VST)
                    fx -= kf * sx
                    fy -= kf * sy
                    fz -= kf * sz
                bx = r00 * fx + r10 * fy + r20 * fz
                by = r01 * fx + r11 * fy + r21 * fz
                bz = r02 * fx + r12 * fy + r22 * fz
                Fx = fx
                Fy = fy
                Fz = fz
                Tx = d1 * bz - d2 * by
                Ty = d2 * bx - d0 * bz
                Tz = d0 * by - d1 * bx
            else:
                N = 0.0
        if info:
            S[TIP] = tipx
            S[TIP + 1] = tipy
            S[TIP + 2] = tipz
            S[TIPV] = ydx
            S[TIPV + 1] = ydy
            S[TIPV + 2] = ydz
            S[H] = hh
            S[NRM] = n0
            S[NRM + 1] = n1
            S[NRM + 2] = n2
            S[FE] = fx
            S[FE + 1] = fy
            S[FE + 2] = fz
            S[FB] = bx
            S[FB + 1] = by
            S[FB + 2] = bz
            S[TC] = Tx
            S[TC + 1] = Ty
            S[TC + 2] = Tz
            S[GF] = N        # scratch: tool N and slip (read by _derive)
            S[GF + 1] = slip
    n_max = 0.0
    slip_min = math.sqrt(vx * vx + vy * vy) if info else 0.0
    SXY = P[P_SXY]
    if pz > -P[P_REACH]:
        e = SXY * ((r20 if r20 > 0.0 else -r20) + (r21 if r21 > 0.0 else -r21))
        arm_low = pz + e > 0.0
        if arm_low or pz + P[P_LG] * r22 + e > 0.0:
            owx = r00 * wx + r01 * wy + r02 * wz
            owy = r10 * wx + r11 * wy + r12 * wz
            owz = r20 * wx + r21 * wy + r22 * wz
            TWx = TWy = TWz = 0.0
            KG = P[P_KG]
            CG = P[P_CG]
            MUG = P[P_MUG]
            VSTG = P[P_VSTG]
            npts = 8 if arm_low else 4
            for i in range(npts):
                bx = P[P_PTS + 3 * i]
                by = P[P_PTS + 3 * i + 1]
                bz = P[P_PTS + 3 * i + 2]
                az = r20 * bx + r21 * by + r22 * bz
                z = pz + az
                if z > 0.0:
                    ax = r00 * bx + r01 * by + r02 * bz
                    ay = r10 * bx + r11 * by + r12 * bz
                    N = KG * z + CG * (vz + owx * ay - owy * ax)
                    if N > 0.0:
                        fx = fy = slip = 0.0
                        if MUG > 0.0:
                            pvx = vx + owy * az - owz * ay
                            pvy = vy + owz * ax - owx * az
                            slip = math.sqrt(pvx * pvx + pvy * pvy)
                            kf = MUG * N / (slip if slip > VSTG else VSTG)
                            fx = -kf * pvx
                            fy = -kf * pvy
                        Fx += fx
                        Fy += fy
                        Fz -= N
                        TWx -= ay * N + az * fy
                        TWy += az * fx + ax * N
                        TWz += ax * fy - ay * fx
                    else:
                        N = slip = 0.0
                    if N > n_max:
                        n_max = N
                    if slip < slip_min:
                        slip_min = slip
            Tx += r00 * TWx + r10 * TWy + r20 * TWz
            Ty += r01 * TWx + r11 * TWy + r21 * TWz
            Tz += r02 * TWx + r12 * TWy + r22 * TWz
    return (Fx, Fy, Fz, Tx, Ty, Tz, r20, r21, r22, r00, r01, r02, r10, r11, r12, n_max,
            slip_min)


@njit(cache=True)
def _wrench6(P, px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, S):
    r = _wrench(P, px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, S, False)
    return r[0], r[1], r[2], r[3], r[4], r[5]


@njit(cache=True)
def _rk4(P, S, s, h, lam, tx, ty, tz, ex, ey, ez, F0, near):
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s
    inv_m = P[P_INVM]
    g = P[P_G]
    cx_ = P[P_CX]
    cy_ = P[P_CY]
    cz_ = P[P_CZ]
    ijx = P[P_IJX]
    ijy = P[P_IJY]
    ijz = P[P_IJZ]
    lm = lam * inv_m
    c = lm + lm
    hh = 0.5 * h
    ex *= inv_m
    ey *= inv_m
    ez = ez * inv_m + g - lm
    Fx, Fy, Fz, Tx, Ty, Tz = F0
    a1x = Fx * inv_m + ex - c * (qx * qz + qw * qy)
    a1y = Fy * inv_m + ey - c * (qy * qz - qw * qx)
    a1z = Fz * inv_m + ez + c * (qx * qx + qy * qy)
    b1x = (tx + Tx - cx_ * wy * wz) * ijx
    b1y = (ty + Ty - cy_ * wz * wx) * ijy
    b1z = (tz + Tz - cz_ * wx * wy) * ijz
    q1w = -0.5 * (qx * wx + qy * wy + qz * wz)
    q1x = 0.5 * (qw * wx + qy * wz - qz * wy)
    q1y = 0.5 * (qw * wy + qz * wx - qx * wz)
    q1z = 0.5 * (qw * wz + qx * wy - qy * wx)
    v2x = vx + hh * a1x
    v2y = vy + hh * a1y
    v2z = vz + hh * a1z
    Qw = qw + hh * q1w
    Qx = qx + hh * q1x
    Qy = qy + hh * q1y
    Qz = qz + hh * q1z
    Wx = wx + hh * b1x
    Wy = wy + hh * b1y
    Wz = wz + hh * b1z
    if near:
        Fx, Fy, Fz, Tx, Ty, Tz = _wrench6(P, px + hh * vx, py + hh * vy, pz + hh * vz,
                                          v2x, v2y, v2z, Qw, Qx, Qy, Qz, Wx, Wy, Wz, S)
    else:
        Fx = Fy = Fz = Tx = Ty = Tz = 0.0
    a2x = Fx * inv_m + ex - c * (Qx * Qz + Qw * Qy)
    a2y = Fy * inv_m + ey - c * (Qy * Qz - Qw * Qx)
    a2z = Fz * inv_m + ez + c * (Qx * Qx + Qy * Qy)
    b2x = (tx + Tx - cx_ * Wy * Wz) * ijx
    b2y = (ty + Ty - cy_ * Wz * Wx) * ijy
    b2z = (tz + Tz - cz_ * Wx * Wy) * ijz
    q2w = -0.5 * (Qx * Wx + Qy * Wy + Qz * Wz)
    q2x = 0.5 * (Qw * Wx + Qy * Wz - Qz * Wy)
    q2y = 0.5 * (Qw * Wy + Qz * Wx - Qx * Wz)
    q2z = 0.5 * (Qw * Wz + Qx * Wy - Qy * Wx)
    v3x = vx + hh * a2x
    v3y = vy + hh * a2y
    v3z = vz + hh * a2z
    Qw = qw + hh * q2w
    Qx = qx + hh * q2x
    Qy = qy + hh * q2y
    Qz = qz + hh * q2z
    Wx = wx + hh * b2x
    Wy = wy + hh * b2y
    Wz = wz + hh * b2z
    if near:
        Fx, Fy, Fz, Tx, Ty, Tz = _wrench6(P, px + hh * v2x, py + hh * v2y, pz + hh * v2z,
                                          v3x, v3y, v3z, Qw, Qx, Qy, Qz, Wx, Wy, Wz, S)
    a3x = Fx * inv_m + ex - c * (Qx * Qz + Qw * Qy)
    a3y = Fy * inv_m + ey - c * (Qy * Qz - Qw * Qx)
    a3z = Fz * inv_m + ez + c * (Qx * Qx + Qy * Qy)
    b3x = (tx + Tx - cx_ * Wy * Wz) * ijx
    b3y = (ty + Ty - cy_ * Wz * Wx) * ijy
    b3z = (tz + Tz - cz_ * Wx * Wy) * ijz
    q3w = -0.5 * (Qx * Wx + Qy * Wy + Qz * Wz)
    q3x = 0.5 * (Qw * Wx + Qy * Wz - Qz * Wy)
    q3y = 0.5 * (Qw * Wy + Qz * Wx - Qx * Wz)
    q3z = 0.5 * (Qw * Wz + Qx * Wy - Qy * Wx)
    v4x = vx + h * a3x
    v4y = vy + h * a3y
    v4z = vz + h * a3z
    Qw = qw + h * q3w
    Qx = qx + h * q3x
    Qy = qy + h * q3y
    Qz = qz + h * q3z
    Wx = wx + h * b3x
    Wy = wy + h * b3y
    Wz = wz + h * b3z
    if near:
        Fx, Fy, Fz, Tx, Ty, Tz = _wrench6(P, px + h * v3x, py + h * v3y, pz + h * v3z,
                                          v4x, v4y, v4z, Qw, Qx, Qy, Qz, Wx, Wy, Wz, S)
    a4x = Fx * inv_m + ex - c * (Qx * Qz + Qw * Qy)
    a4y = Fy * inv_m + ey - c * (Qy * Qz - Qw * Qx)
    a4z = Fz * inv_m + ez + c * (Qx * Qx + Qy * Qy)
    h6 = h / 6.0
    qw += h6 * (q1w + 2.0 * (q2w + q3w) - 0.5 * (Qx * Wx + Qy * Wy + Qz * Wz))
    qx += h6 * (q1x + 2.0 * (q2x + q3x) + 0.5 * (Qw * Wx + Qy * Wz - Qz * Wy))
    qy += h6 * (q1y + 2.0 * (q2y + q3y) + 0.5 * (Qw * Wy + Qz * Wx - Qx * Wz))
    qz += h6 * (q1z + 2.0 * (q2z + q3z) + 0.5 * (Qw * Wz + Qx * Wy - Qy * Wx))
    inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return (px + h6 * (vx + 2.0 * (v2x + v3x) + v4x),
            py + h6 * (vy + 2.0 * (v2y + v3y) + v4y),
            pz + h6 * (vz + 2.0 * (v2z + v3z) + v4z),
            vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x),
            vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y),
            vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z),
            qw * inv, qx * inv, qy * inv, qz * inv,
            wx + h6 * (b1x + 2.0 * (b2x + b3x) + (tx + Tx - cx_ * Wy * Wz) * ijx),
            wy + h6 * (b1y + 2.0 * (b2y + b3y) + (ty + Ty - cy_ * Wz * Wx) * ijy),
            wz + h6 * (b1z + 2.0 * (b2z + b3z) + (tz + Tz - cz_ * Wx * Wy) * ijz))


@njit(cache=True)
def derive(S, P, horizon_s, events, vz_before, EV, nev, j):
    """Physics._derive: contact forces, flags, events (appended to EV at step j), specific force
    and the substep bounds at the state in S. Returns the new event count."""
    px = S[PX]
    py = S[PY]
    pz = S[PZ]
    vx = S[VX]
    vy = S[VY]
    vz = S[VZ]
    wx = S[WX]
    wy = S[WY]
    wz = S[WZ]
    r = _wrench(P, px, py, pz, vx, vy, vz, S[QW], S[QX], S[QY], S[QZ], wx, wy, wz, S, True)
    Fx, Fy, Fz, Tx, Ty, Tz = r[0], r[1], r[2], r[3], r[4], r[5]
    r20, r21, r22, r00, r01, r02, r10, r11, r12 = r[6], r[7], r[8], r[9], r[10], r[11], \
        r[12], r[13], r[14]
    n_max_g = r[15]
    slip_min_g = r[16]
    S[WN] = Fx
    S[WN + 1] = Fy
    S[WN + 2] = Fz
    S[WN + 3] = Tx
    S[WN + 4] = Ty
    S[WN + 5] = Tz
    N = S[GF]
    slip = S[GF + 1]
    fx = S[FE]
    fy = S[FE + 1]
    fz = S[FE + 2]
    S[GF] = Fx - fx
    S[GF + 1] = Fy - fy
    S[GF + 2] = Fz - fz
    h = S[H]
    n0 = S[NRM]
    n1 = S[NRM + 1]
    n2 = S[NRM + 2]
    ydx = S[TIPV]
    ydy = S[TIPV + 1]
    ydz = S[TIPV + 2]
    in_contact = h < 0.0

    gam = om2 = 0.0
    near = False
    tip_speed = math.sqrt(ydx * ydx + ydy * ydy + ydz * ydz)
    if h < 2.0 * tip_speed * horizon_s + _NEAR_MARGIN_M:
        near = True
        kt = P[P_K]
        ct = P[P_C]
        mut = P[P_MU]
        vst = P[P_VST]
        vn = n0 * ydx + n1 * ydy + n2 * ydz
        app = -vn if vn < 0.0 else 0.0
        n_est = kt * ((-h if h < 0.0 else 0.0) + app * horizon_s) + ct * app
        if N > n_est:
            n_est = N
        mob = P[P_MOBT]
        vs = slip - mut * n_est * horizon_s * mob
        cf = mut * n_est / (vs if vs > vst else vst)
        gam = ((cf if cf > ct else ct) + mut * ct) * mob
        om2 = kt * mob
    feet = 0
    arm_or_body_on_ground = pz > 0.0
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    reach = P[P_GREACH]
    if pz > -(reach + 2.0 * (speed + rate * reach) * horizon_s + _NEAR_MARGIN_M):
        near = True
        kg = P[P_KG]
        cg = P[P_CG]
        mug = P[P_MUG]
        vstg = P[P_VSTG]
        sxy = P[P_SXY2]
        B = sxy * r20
        C = sxy * r21
        A = pz + P[P_LGH] * r22
        e = abs(B) + abs(C)
        down = (vz if vz > 0.0 else 0.0) + rate * reach
        travel = down * horizon_s
        thr = -(travel + _NEAR_MARGIN_M)
        count = 0
        for k in range(4):
            if k == 0:
                z = A + B + C
            elif k == 1:
                z = A + B - C
            elif k == 2:
                z = A - B - C
            else:
                z = A - B + C
            if z > 0.0:
                feet += 1
            if z > thr:
                count += 1
        zmax = A + e
        arms = pz + e > thr
        if pz + e > 0.0:
            arm_or_body_on_ground = True
            if pz + e > zmax:
                zmax = pz + e
        if arms:
            count += 4
        if count:
            n_max = n_max_g
            slip_min = slip_min_g
            n_est = kg * ((zmax if zmax > 0.0 else 0.0) + travel) + cg * down
            if n_max > n_est:
                n_est = n_max
            mob = count / P[P_MASS] + (P[P_LEVA] if arms else P[P_LEVF])
            vs = slip_min - mug * n_est * horizon_s * mob
            cf = mug * n_est / (vs if vs > vstg else vstg)
            gam += ((cf if cf > cg else cg) + mug * cg) * mob
            om2 += kg * mob
    S[NEAR] = 1.0 if near else 0.0
    S[GAM] = gam
    S[OM2] = om2
    S[HOR] = horizon_s

    on_ground = feet > 0
    S[FEET] = feet
    S[ONG] = 1.0 if on_ground else 0.0
    S[INC] = 1.0 if in_contact else 0.0
    S[LANDED] = 1.0 if (feet >= 3 and speed < LANDED_SPEED_M_S and rate < LANDED_RATE_RAD_S) \
        else 0.0
    hc = h - P[P_TIPR]
    if hc < P[P_ARMR]:
        hc = _h_n(P, px, py, pz)[0]
    body_hits_surface = hc < P[P_ARMR]
    collision = body_hits_surface or arm_or_body_on_ground
    S[COLL] = 1.0 if collision else 0.0

    ex = S[EXT]
    ey = S[EXT + 1]
    ez = S[EXT + 2]
    Fx += ex
    Fy += ey
    Fz += ez
    im = 1.0 / P[P_MASS]
    S[SF] = (r00 * Fx + r10 * Fy + r20 * Fz) * im
    S[SF + 1] = (r01 * Fx + r11 * Fy + r21 * Fz) * im
    S[SF + 2] = (r02 * Fx + r12 * Fy + r22 * Fz - S[THR]) * im

    if events:
        if collision and S[COLL_PREV] == 0.0:
            if body_hits_surface:
                nev = _event(EV, nev, j, EV_COLL_BODY, hc, 0.0, 0.0)
            else:
                nev = _event(EV, nev, j, EV_COLL_GROUND, 0.0, 0.0, 0.0)
        if on_ground and S[GND_PREV] == 0.0:
            vtd = vz_before if vz_before > vz else vz
            if vtd > P[P_HARD]:
                nev = _event(EV, nev, j, EV_HARD, vtd, 0.0, 0.0)
        if in_contact and S[INC_PREV] == 0.0:
            nev = _event(EV, nev, j, EV_CONTACT, S[TIP], S[TIP + 1], S[TIP + 2])
        elif S[INC_PREV] != 0.0 and not in_contact:
            nev = _event(EV, nev, j, EV_LOST, 0.0, 0.0, 0.0)
    S[COLL_PREV] = 1.0 if collision else 0.0
    S[GND_PREV] = 1.0 if on_ground else 0.0
    S[INC_PREV] = 1.0 if in_contact else 0.0
    return nev


@njit(cache=True)
def _event(EV, nev, j, code, a, b, c):
    if nev < EV.shape[0]:
        EV[nev, 0] = j
        EV[nev, 1] = code
        EV[nev, 2] = a
        EV[nev, 3] = b
        EV[nev, 4] = c
    return nev + 1


@njit(cache=True)
def physics_step(S, P, thrust_cmd, t0, t1, t2, dt_s, EV, nev, j):
    """Physics.step with the derived quantities and events (at step index j)."""
    lam = thrust_cmd
    lmax = P[P_TMAX]
    lam = 0.0 if lam < 0.0 else (lmax if lam > lmax else lam)
    m0 = P[P_TQMAX]
    m1 = P[P_TQMAX + 1]
    m2 = P[P_TQMAX + 2]
    t0 = -m0 if t0 < -m0 else (m0 if t0 > m0 else t0)
    t1 = -m1 if t1 < -m1 else (m1 if t1 > m1 else t1)
    t2 = -m2 if t2 < -m2 else (m2 if t2 > m2 else t2)
    tc = P[P_TAU]
    if tc > 0.0:
        if dt_s != S[LAG_DT]:
            S[LAG_DT] = dt_s
            S[LAG_A] = math.exp(-dt_s / tc)
        a = S[LAG_A]
        lam += (S[THR] - lam) * a
        t0 += (S[TQ] - t0) * a
        t1 += (S[TQ + 1] - t1) * a
        t2 += (S[TQ + 2] - t2) * a
    S[THR] = lam
    S[TQ] = t0
    S[TQ + 1] = t1
    S[TQ + 2] = t2
    ex = S[EXT]
    ey = S[EXT + 1]
    ez = S[EXT + 2]
    s = (S[PX], S[PY], S[PZ], S[VX], S[VY], S[VZ], S[QW], S[QX], S[QY], S[QZ], S[WX], S[WY],
         S[WZ])
    n = 1
    near = S[NEAR] != 0.0 or dt_s > S[HOR] * 1.000001
    if near:
        need = dt_s * S[GAM] / _GAMMA_H_MAX
        need2 = dt_s * math.sqrt(S[OM2]) / _OMEGA_H_MAX
        if need2 > need:
            need = need2
        if need > 1.0:
            n = _MAX_SUBSTEPS if need >= _MAX_SUBSTEPS else int(math.ceil(need))
    F0 = (S[WN], S[WN + 1], S[WN + 2], S[WN + 3], S[WN + 4], S[WN + 5])
    if n == 1:
        s = _rk4(P, S, s, dt_s, lam, t0, t1, t2, ex, ey, ez, F0, near)
    else:
        h = dt_s / n
        for k in range(n):
            if k:
                F0 = _wrench6(P, s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9],
                              s[10], s[11], s[12], S)
            s = _rk4(P, S, s, h, lam, t0, t1, t2, ex, ey, ez, F0, near)
    S[NSUB] = n
    vz_before = S[VZ]
    for i in range(13):
        S[i] = s[i]
    return derive(S, P, dt_s, True, vz_before, EV, nev, j)


# ---------------------------------------------------------------------------------------------
# sensors and the rate loop

@njit(cache=True)
def _imu(S, P, RNG):
    sg = P[P_SIG + CH_GYRO]
    if sg > 0.0:
        n0, n1, n2 = _normal3(RNG[CH_GYRO])
        S[GYRO] = S[WX] + sg * n0
        S[GYRO + 1] = S[WY] + sg * n1
        S[GYRO + 2] = S[WZ] + sg * n2
    else:
        S[GYRO] = S[WX]
        S[GYRO + 1] = S[WY]
        S[GYRO + 2] = S[WZ]
    sa = P[P_SIG + CH_ACCEL]
    if sa > 0.0:
        n0, n1, n2 = _normal3(RNG[CH_ACCEL])
        S[ACC] = S[SF] + sa * n0
        S[ACC + 1] = S[SF + 1] + sa * n1
        S[ACC + 2] = S[SF + 2] + sa * n2
    else:
        S[ACC] = S[SF]
        S[ACC + 1] = S[SF + 1]
        S[ACC + 2] = S[SF + 2]


@njit(cache=True)
def _wrench_sensor(S, P, RNG, BUF, BI, t_us):
    f0 = S[FB] + P[P_BIAS]
    f1 = S[FB + 1] + P[P_BIAS + 1]
    f2 = S[FB + 2] + P[P_BIAS + 2]
    s = P[P_SIG + CH_FORCE]
    if s > 0.0:
        n0, n1, n2 = _normal3(RNG[CH_FORCE])
        f0 = f0 + s * n0
        f1 = f1 + s * n1
        f2 = f2 + s * n2
    s = P[P_SIG + CH_TORQUE]
    if s > 0.0:
        n0, n1, n2 = _normal3(RNG[CH_TORQUE])
        g0 = s * n0
        g1 = s * n1
        g2 = s * n2
    else:
        g0 = g1 = g2 = 0.0
    delay = P[P_DELAY]
    if delay <= 0.0:
        S[WTS] = t_us
        S[FORCE] = f0
        S[FORCE + 1] = f1
        S[FORCE + 2] = f2
        S[TORQ] = g0
        S[TORQ + 1] = g1
        S[TORQ + 2] = g2
        return
    cap = BUF.shape[0]
    head = BI[0]
    cnt = BI[1]
    k = (head + cnt) % cap
    BUF[k, 0] = t_us
    BUF[k, 1] = f0
    BUF[k, 2] = f1
    BUF[k, 3] = f2
    BUF[k, 4] = g0
    BUF[k, 5] = g1
    BUF[k, 6] = g2
    cnt += 1
    cutoff = t_us - delay
    while cnt > 1 and BUF[(head + 1) % cap, 0] <= cutoff:
        head = (head + 1) % cap
        cnt -= 1
    BI[0] = head
    BI[1] = cnt
    S[WTS] = BUF[head, 0]
    for i in range(3):
        S[FORCE + i] = BUF[head, 1 + i]
        S[TORQ + i] = BUF[head, 4 + i]


@njit(cache=True)
def estimate(S, P, RNG):
    """Sensors.estimate into S[EPOS..ERATE]."""
    s = P[P_SIG + CH_POS]
    if s > 0.0:
        n0, n1, n2 = _normal3(RNG[CH_POS])
        S[EPOS] = S[PX] + s * n0
        S[EPOS + 1] = S[PY] + s * n1
        S[EPOS + 2] = S[PZ] + s * n2
    else:
        S[EPOS] = S[PX]
        S[EPOS + 1] = S[PY]
        S[EPOS + 2] = S[PZ]
    s = P[P_SIG + CH_VEL]
    if s > 0.0:
        n0, n1, n2 = _normal3(RNG[CH_VEL])
        S[EVEL] = S[VX] + s * n0
        S[EVEL + 1] = S[VY] + s * n1
        S[EVEL + 2] = S[VZ] + s * n2
    else:
        S[EVEL] = S[VX]
        S[EVEL + 1] = S[VY]
        S[EVEL + 2] = S[VZ]
    qw = S[QW]
    qx = S[QX]
    qy = S[QY]
    qz = S[QZ]
    S[EQ] = qw
    S[EQ + 1] = qx
    S[EQ + 2] = qy
    S[EQ + 3] = qz
    s = P[P_SIG + CH_ATT]
    if s > 0.0:
        n0, n1, n2 = _normal3(RNG[CH_ATT])
        e0 = s * n0
        e1 = s * n1
        e2 = s * n2
        ang = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if ang > 0.0:
            k = math.sin(0.5 * ang) / ang
            dw = math.cos(0.5 * ang)
            dx = e0 * k
            dy = e1 * k
            dz = e2 * k
            rw = qw * dw - qx * dx - qy * dy - qz * dz
            rx = qw * dx + qx * dw + qy * dz - qz * dy
            ry = qw * dy - qx * dz + qy * dw + qz * dx
            rz = qw * dz + qx * dy - qy * dx + qz * dw
            inv = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
            S[EQ] = rw * inv
            S[EQ + 1] = rx * inv
            S[EQ + 2] = ry * inv
            S[EQ + 3] = rz * inv
    s = P[P_SIG + CH_RATE]
    if s > 0.0:
        n0, n1, n2 = _normal3(RNG[CH_RATE])
        S[ERATE] = S[WX] + s * n0
        S[ERATE + 1] = S[WY] + s * n1
        S[ERATE + 2] = S[WZ] + s * n2
    else:
        S[ERATE] = S[WX]
        S[ERATE + 1] = S[WY]
        S[ERATE + 2] = S[WZ]


@njit(cache=True)
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True)
def rate_torque(S, P, i):
    """Autopilot.rate_torque for physics substep i (gyro, force and torque: the latest samples
    in S)."""
    if S[ARMED] == 0.0:
        return 0.0, 0.0, 0.0
    gx = S[GYRO]
    gy = S[GYRO + 1]
    gz = S[GYRO + 2]
    wdx = S[WD0] + i * S[DWD]
    wdy = S[WD0 + 1] + i * S[DWD + 1]
    wdz = S[WD0 + 2] + i * S[DWD + 2]
    jx = P[P_AJ]
    jy = P[P_AJ + 1]
    jz = P[P_AJ + 2]
    cx = (jz - jy) * gy * gz
    cy = (jx - jz) * gz * gx
    cz = (jy - jx) * gx * gy
    if P[P_PAPER] != 0.0:
        fx = S[FORCE]
        fy = S[FORCE + 1]
        fz = S[FORCE + 2]
        d1 = P[P_AD]
        d2 = P[P_AD + 1]
        d3 = P[P_AD + 2]
        tcx = d2 * fz - d3 * fy + S[TORQ]
        tcy = d3 * fx - d1 * fz + S[TORQ + 1]
        tcz = d1 * fy - d2 * fx + S[TORQ + 2]
        b = P[P_BETA]
        return (cx + jx * (S[WFF] - b * (gx - wdx)) - tcx,
                cy + jy * (S[WFF + 1] - b * (gy - wdy)) - tcy,
                cz + jz * (S[WFF + 2] - b * (gz - wdz)) - tcz)
    dt = P[P_APDT]
    ex = wdx - gx
    ey = wdy - gy
    ez = wdz - gz
    if S[APLANDED] == 0.0:
        for k in range(3):
            e = ex if k == 0 else (ey if k == 1 else ez)
            lim = 0.3 * P[P_APMT + k]
            S[PIDI + k] = _clamp(S[PIDI + k] + P[P_PIDI + k] * e * dt, -lim, lim)
    if S[HASPREV] == 0.0:
        ddx = ddy = ddz = 0.0
    else:
        inv = 1.0 / dt
        ddx = (gx - S[PREVG]) * inv
        ddy = (gy - S[PREVG + 1]) * inv
        ddz = (gz - S[PREVG + 2]) * inv
    S[PREVG] = gx
    S[PREVG + 1] = gy
    S[PREVG + 2] = gz
    S[HASPREV] = 1.0
    return (cx + P[P_PIDP] * ex + S[PIDI] - P[P_PIDD] * ddx,
            cy + P[P_PIDP + 1] * ey + S[PIDI + 1] - P[P_PIDD + 1] * ddy,
            cz + P[P_PIDP + 2] * ez + S[PIDI + 2] - P[P_PIDD + 2] * ddz)


@njit(cache=True)
def period(S, P, RNG, BUF, BI, EV, j0, n_sub):
    """One control period of n_sub physics steps from physics step count j0 (see module doc).
    Returns the number of events written to EV (each with its step index j)."""
    nev = 0
    dt = P[P_DT]
    rate = np.int64(P[P_RATE])
    thrust = S[THRCMD]
    j = j0
    for i in range(n_sub):
        t0, t1, t2 = rate_torque(S, P, i)
        j += 1
        nev = physics_step(S, P, thrust, t0, t1, t2, dt, EV, nev, j)
        _imu(S, P, RNG)
        _wrench_sensor(S, P, RNG, BUF, BI, float((j * 1_000_000) // rate))
    estimate(S, P, RNG)
    return nev


@njit(cache=True)
def period_io(S, P, RNG, BUF, BI, EV, j0, n_sub, ctl):
    """`period` with the autopilot's inputs of the period as one tuple (cheaper to pass than
    array writes from Python): ctl = (armed, thrust_n, wd0[3], dwd[3], wdot_ff[3], ext[3])."""
    S[ARMED] = ctl[0]
    S[THRCMD] = ctl[1]
    for k in range(3):
        S[WD0 + k] = ctl[2 + k]
        S[DWD + k] = ctl[5 + k]
        S[WFF + k] = ctl[8 + k]
        S[EXT + k] = ctl[11 + k]
    return period(S, P, RNG, BUF, BI, EV, j0, n_sub)


# ---------------------------------------------------------------------------------------------
# the Python side: pack the reference objects into arrays, run, write back

_CHANNELS = ("gyro", "accel", "position", "velocity", "attitude", "rate", "force", "torque")
_EVENT_KIND = {EV_COLL_BODY: "collision", EV_COLL_GROUND: "collision", EV_HARD: "hard_landing",
               EV_CONTACT: "contact", EV_LOST: "contact_lost"}


def _params(ph, se, ap, rate_hz: int) -> np.ndarray:
    P = np.zeros(P_SIZE)
    m = ph.mass_kg
    jx, jy, jz = ph.inertia_kg_m2
    P[P_MASS] = m
    P[P_INVM] = 1.0 / float(m)
    P[P_G] = G_M_S2
    P[P_JX:P_JX + 3] = (jx, jy, jz)
    P[P_IJX:P_IJX + 3] = (1.0 / jx, 1.0 / jy, 1.0 / jz)
    P[P_CX:P_CX + 3] = (jz - jy, jx - jz, jy - jx)
    P[P_D0:P_D0 + 3] = ph.tip_offset_frd_m
    surf = ph.surface
    if surf.kind == "plane":
        P[P_SKIND] = 0.0
        P[P_S0:P_S0 + 3] = surf.n
        P[P_S3] = surf.c
    else:
        P[P_SKIND] = 1.0 if surf.kind == "sphere" else 2.0
        P[P_S0:P_S0 + 3] = surf.center
        P[P_S3] = surf.r
    P[P_K:P_K + 4] = ph._tool
    P[P_KG:P_KG + 4] = ph._ground
    pts = tuple(ph.feet_frd_m) + tuple(ph.arm_ends_frd_m)
    for i, b in enumerate(pts):
        P[P_PTS + 3 * i:P_PTS + 3 * i + 3] = b
    feet = ph.feet_frd_m
    sxy = max(abs(float(b[0])) for b in feet)
    lg = max(float(b[2]) for b in feet)
    P[P_SXY] = sxy
    P[P_LG] = lg
    P[P_REACH] = math.sqrt(2.0 * sxy * sxy + lg * lg)
    P[P_MOBT] = ph._mob_tool
    P[P_LEVF] = ph._lever_feet
    P[P_LEVA] = ph._lever_all
    P[P_TIPR] = ph._tip_reach
    P[P_ARMR] = ph.arm_radius_m
    P[P_HARD] = ph.hard_landing_speed_m_s
    P[P_GREACH] = ph._ground_reach
    P[P_SXY2] = ph._sxy
    P[P_LGH] = ph.landing_gear_height_m
    P[P_TMAX] = ph.max_thrust_n
    P[P_TQMAX:P_TQMAX + 3] = ph.max_torque_nm
    P[P_TAU] = ph.motor_time_constant_s
    P[P_DT] = ap.dt_s
    P[P_PAPER] = 1.0 if ap.controller == "paper" else 0.0
    P[P_BETA] = ap.beta
    P[P_AJ:P_AJ + 3] = (ap.jx, ap.jy, ap.jz)
    P[P_AD:P_AD + 3] = (ap.d1, ap.d2, ap.d3)
    P[P_PIDP:P_PIDP + 3] = ap.pid_p
    P[P_PIDI:P_PIDI + 3] = ap.pid_i
    P[P_PIDD:P_PIDD + 3] = ap.pid_d
    P[P_APMT:P_APMT + 3] = ap.max_torque_nm
    P[P_APDT] = ap.dt_s
    P[P_SIG:P_SIG + 8] = (se.gyro_noise_rad_s, se.accel_noise_m_s2, se.position_noise_m,
                          se.velocity_noise_m_s, se.attitude_noise_rad, se.rate_noise_rad_s,
                          se.force_noise_n, se.torque_noise_nm)
    P[P_BIAS:P_BIAS + 3] = se.force_bias_n
    P[P_DELAY] = se.force_delay_us
    P[P_RATE] = rate_hz
    return P


def supported(ph, se, ap) -> bool:
    """Whether the kernel reproduces these objects (the stock classes, nothing patched)."""
    from .autopilot import Autopilot
    from .physics import Physics
    from .sensors import Sensors

    return (type(ph) is Physics and type(se) is Sensors and type(ap) is Autopilot
            and getattr(ph.surface, "kind", None) in ("plane", "sphere", "cylinder")
            and ap.controller in ("paper", "pid"))


class PlantAccel:
    """The compiled control period for one PlantCore (its Physics, Sensors, Autopilot).

    `load()` copies the Python objects' state into the arrays (after anything changed them in
    Python), `run(core)` runs one period and writes everything back (physics attributes, sensor
    samples, estimate, rate-loop state) and returns the events as (j, kind, text) tuples,
    `store()` gives the random streams and the delay buffer back to the `Sensors` object (before
    Python code samples the sensors again)."""

    def __init__(self, core):
        ph, se, ap = core.physics, core.sensors, core.autopilot
        self.ph, self.se, self.ap = ph, se, ap
        self.P = _params(ph, se, ap, core.physics_rate_hz)
        self.S = np.zeros(S_SIZE)
        self.RNG = np.zeros((8, 625), dtype=np.uint32)
        cap = int(se.force_delay_us * core.physics_rate_hz // 1_000_000) + 4
        self.BUF = np.zeros((cap, 7))
        self.BI = np.zeros(2, dtype=np.int64)
        self.EV = np.zeros((EV_MAX, 5))
        self.n_sub = core.n_sub
        self.pid = ap.controller != "paper"
        self.load(core)
        # compile (first use in this process; cached on disk) before anything waits on a step
        period_io(self.S.copy(), self.P, self.RNG.copy(), self.BUF.copy(), self.BI.copy(),
                  np.zeros((EV_MAX, 5)), 0, self.n_sub, (0.0,) * 14)

    # ---------------------------------------------------------------- state transfer
    def load(self, core) -> None:
        """Python objects -> arrays (the whole state)."""
        ph, se = self.ph, self.se
        S = self.S
        S[0:13] = (*ph.pos, *ph.vel, *ph.quat, *ph.omega)
        S[THR] = ph.thrust_n
        S[TQ:TQ + 3] = ph.torque_frd_nm
        S[WN:WN + 6] = ph._wrench_now
        S[NEAR] = 1.0 if ph._near else 0.0
        S[GAM] = ph._gamma_bound
        S[OM2] = ph._omega2_bound
        S[HOR] = ph._horizon_s
        S[COLL_PREV] = 1.0 if ph._collision else 0.0
        S[GND_PREV] = 1.0 if ph._on_ground else 0.0
        S[INC_PREV] = 1.0 if ph._in_contact else 0.0
        S[LAG_DT] = ph._lag_dt
        S[LAG_A] = ph._lag_a
        S[NSUB] = ph.substeps
        S[TIP:TIP + 3] = ph.tip_ned_m
        S[TIPV:TIPV + 3] = ph.tip_vel_ned_m_s
        S[H] = ph.h_m
        S[NRM:NRM + 3] = ph.normal_ned
        S[FE:FE + 3] = ph.contact_force_ned_n
        S[FB:FB + 3] = ph.contact_force_frd_n
        S[TC:TC + 3] = ph.contact_torque_frd_nm
        S[GF:GF + 3] = ph.ground_force_ned_n
        S[INC] = ph.in_contact
        S[ONG] = ph.on_ground
        S[FEET] = ph.feet_in_contact
        S[LANDED] = ph.landed
        S[COLL] = ph.collision
        S[SF:SF + 3] = ph.specific_force_frd_m_s2
        S[GYRO:GYRO + 3] = core.gyro
        S[ACC:ACC + 3] = core.accel
        S[FORCE:FORCE + 3] = core.force
        S[TORQ:TORQ + 3] = core.torque
        S[WTS] = core.wrench_time_us
        for k, name in enumerate(_CHANNELS):
            st = se._rng[name].getstate()[1]
            self.RNG[k, :] = st
        buf = list(se._buf)
        cap = self.BUF.shape[0]
        if len(buf) > cap:
            raise RuntimeError("force sensor buffer larger than the kernel's ring")
        self.BI[0] = 0
        self.BI[1] = len(buf)
        for i, (t, f, tq) in enumerate(buf):
            self.BUF[i, 0] = t
            self.BUF[i, 1:4] = f
            self.BUF[i, 4:7] = tq

    def store(self) -> None:
        """Everything the per-period write-back leaves out, back into the Python objects: the
        physics' private step state (contact wrench, substep bounds, event flags, lag), the
        random streams and the force sensor's delay buffer (call before Python code steps the
        physics or samples the sensors again)."""
        ph = self.ph
        v = self.S.tolist()
        ph._wrench_now = tuple(v[WN:WN + 6])
        ph._near = v[NEAR] != 0.0
        ph._gamma_bound = v[GAM]
        ph._omega2_bound = v[OM2]
        ph._horizon_s = v[HOR]
        ph._collision = v[COLL_PREV] != 0.0
        ph._on_ground = v[GND_PREV] != 0.0
        ph._in_contact = v[INC_PREV] != 0.0
        ph._lag_dt = v[LAG_DT]
        ph._lag_a = v[LAG_A]
        se = self.se
        for k, name in enumerate(_CHANNELS):
            se._rng[name].setstate((3, tuple(int(x) for x in self.RNG[k]), None))
        se._buf.clear()
        cap = self.BUF.shape[0]
        head, cnt = int(self.BI[0]), int(self.BI[1])
        for i in range(cnt):
            row = self.BUF[(head + i) % cap].tolist()
            se._buf.append((int(row[0]), (row[1], row[2], row[3]), (row[4], row[5], row[6])))

    # ---------------------------------------------------------------- one period
    def run(self, core) -> list:
        ap, ph = self.ap, self.ph
        S = self.S
        w0, dw, ff = ap.wd0, ap.dwd, ap.wdot_ff
        ex, ey, ez = ph.external_force_ned_n
        ctl = (1.0 if ap.armed else 0.0, float(ap.thrust_n), float(w0[0]), float(w0[1]),
               float(w0[2]), float(dw[0]), float(dw[1]), float(dw[2]), float(ff[0]),
               float(ff[1]), float(ff[2]), float(ex), float(ey), float(ez))
        pid = self.pid
        if pid:
            S[APLANDED] = 1.0 if ap.landed else 0.0
            S[PIDI:PIDI + 3] = ap.pid_int
            pg = ap.prev_gyro
            if pg is None:
                S[HASPREV] = 0.0
            else:
                S[HASPREV] = 1.0
                S[PREVG:PREVG + 3] = pg
        nev = period_io(S, self.P, self.RNG, self.BUF, self.BI, self.EV, core._j, self.n_sub,
                        ctl)
        self.write_back(core)
        if not nev:
            return ()
        return self._events(nev)

    def load_rate_loop(self, core) -> None:
        """The autopilot's PID state into S (the fast loop runs the rate loop itself)."""
        ap = self.ap
        S = self.S
        if self.pid:
            S[APLANDED] = 1.0 if ap.landed else 0.0
            S[PIDI:PIDI + 3] = ap.pid_int
            pg = ap.prev_gyro
            if pg is None:
                S[HASPREV] = 0.0
            else:
                S[HASPREV] = 1.0
                S[PREVG:PREVG + 3] = pg
        S[EXT:EXT + 3] = [float(c) for c in self.ph.external_force_ned_n]

    def write_back(self, core) -> None:
        """S -> the Physics attributes, the core's sensor samples and estimate, the PID state."""
        ap, ph = self.ap, self.ph
        pid = self.pid
        v = self.S.tolist()
        ph.pos = v[0:3]
        ph.vel = v[3:6]
        ph.quat = v[6:10]
        ph.omega = v[10:13]
        ph.thrust_n = v[THR]
        ph.torque_frd_nm = v[TQ:TQ + 3]
        ph.substeps = int(v[NSUB])
        ph.tip_ned_m = v[TIP:TIP + 3]
        ph.tip_vel_ned_m_s = v[TIPV:TIPV + 3]
        ph.h_m = v[H]
        ph.normal_ned = v[NRM:NRM + 3]
        ph.contact_force_ned_n = v[FE:FE + 3]
        ph.contact_force_frd_n = v[FB:FB + 3]
        ph.contact_torque_frd_nm = v[TC:TC + 3]
        ph.ground_force_ned_n = v[GF:GF + 3]
        ph.in_contact = v[INC] != 0.0
        ph.on_ground = v[ONG] != 0.0
        ph.feet_in_contact = int(v[FEET])
        ph.landed = v[LANDED] != 0.0
        ph.collision = v[COLL] != 0.0
        ph.specific_force_frd_m_s2 = v[SF:SF + 3]
        core.gyro = (v[GYRO], v[GYRO + 1], v[GYRO + 2])
        core.accel = (v[ACC], v[ACC + 1], v[ACC + 2])
        core.force = (v[FORCE], v[FORCE + 1], v[FORCE + 2])
        core.torque = (v[TORQ], v[TORQ + 1], v[TORQ + 2])
        core.wrench_time_us = int(v[WTS])
        core.estimate = ((v[EPOS], v[EPOS + 1], v[EPOS + 2]), (v[EVEL], v[EVEL + 1], v[EVEL + 2]),
                         (v[EQ], v[EQ + 1], v[EQ + 2], v[EQ + 3]),
                         (v[ERATE], v[ERATE + 1], v[ERATE + 2]))
        if pid:
            ap.pid_int = v[PIDI:PIDI + 3]
            if v[HASPREV] != 0.0:
                ap.prev_gyro = (v[PREVG], v[PREVG + 1], v[PREVG + 2])

    def _events(self, nev: int) -> list:
        """(j, kind, text) of the period's events, texts as Physics._derive writes them."""
        ph = self.ph
        out = []
        if nev > EV_MAX:
            raise RuntimeError("more physics events in one period than the kernel holds")
        for j, code, a, b, c in self.EV[:nev].tolist():
            code = int(code)
            if code == EV_COLL_BODY:
                text = (f"body sphere touches the surface: h at the centre of mass {a:.3f} m < "
                        f"arm radius {ph.arm_radius_m:g} m")
            elif code == EV_COLL_GROUND:
                text = "arm or body touches the ground"
            elif code == EV_HARD:
                text = f"touch-down at {a:.2f} m/s > {ph.hard_landing_speed_m_s:g} m/s"
            elif code == EV_CONTACT:
                text = f"tool tip touches the surface at ({a:.3f}, {b:.3f}, {c:.3f}) m NED"
            else:
                text = "tool tip left the surface"
            out.append((int(j), _EVENT_KIND[code], text))
        return out


def warm_up() -> None:
    """Compile (or load from the cache) the period kernel now, on a throw-away state."""
    from mission.model import Mission

    from .core import PlantCore

    core = PlantCore(Mission(), accel=True)
    core.step()
