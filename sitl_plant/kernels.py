"""The plant's per-step arithmetic, written once: physics, sensors, rate loop, control period.

Numba-compilable functions (`mission.jit.njit`; interpreted with AEROTOOL_NUMBA=0, bit for bit
the same) on flat float64 arrays whose layouts are generated from the field lists below;
`physics.Physics`, `sensors.Sensors` and the autopilot's rate loop are named views over them and
`core.PlantCore` runs `period` on them. The arrays, the functions and how to add a rate
controller: DEVNOTES "sitl_plant/" (`kernels.py`); the model: DEVNOTES "The physics model",
THEORY 0-1. Frames: world NED, body FRD, quaternion wxyz body -> NED; SI units, times in us.
"""

from __future__ import annotations

import math

import numpy as np

from mission import airframe as AF

from . import px4 as X4
from mission.jit import layout, njit, stamp_dependencies

__all__ = ["period", "physics_step", "derive", "imu", "wrench_sensor", "estimate",
           "rate_torque", "mt_random", "normal3", "CHANNELS"]

# ---------------------------------------------------------------------------------------------
# named constants (the physics', the rate loop's; physics.py and autopilot.py re-export them)

LANDED_SPEED_M_S = 0.1
"""`landed` needs |xdot| below this, m/s."""
LANDED_RATE_RAD_S = 0.3
"""`landed` needs |omega| below this, rad/s."""
PID_I_LIMIT_FRACTION = 0.3
"""Rate PID integrator limit, fraction of max torque."""
_GAMMA_H_MAX = 2.5       # h * (damping-rate bound) per substep
_OMEGA_H_MAX = 0.5       # h * (stiffness bound)^(1/2) per substep
_MAX_SUBSTEPS = 256
_NEAR_MARGIN_M = 2e-3    # contact is evaluated in the stages when closer than travel + this
_TWO_PI = 2.0 * math.pi

CHANNELS = ("gyro", "accel", "position", "velocity", "attitude", "rate", "force", "torque")
"""Names of the independent random streams (rows of RNG, in this order)."""
CH_GYRO, CH_ACCEL, CH_POS, CH_VEL, CH_ATT, CH_RATE, CH_FORCE, CH_TORQUE = range(len(CHANNELS))

# event codes (physics.EVENT_KINDS names them)
EV_COLL_BODY, EV_COLL_GROUND, EV_HARD, EV_CONTACT, EV_LOST, EV_SATURATED = 1, 2, 3, 4, 5, 6
SAT_AXES = ("roll", "pitch", "yaw", "thrust")
"""S_SAT_STEPS / EV_SATURATED axis order: roll, pitch, yaw torque, collective thrust."""
EV_MAX = 16

# ---------------------------------------------------------------------------------------------
# layouts

S_SIZE = layout(globals(), "S_", [
    ("POS", 3), ("VEL", 3), ("QUAT", 4), ("OMEGA", 3),   # contiguous: the RK4 state, 13
    ("THRUST", 1),             # actual thrust after clamp and lag, N
    ("TORQUE", 3),             # actual torque, FRD N m
    ("WRENCH", 6),             # contact wrench at the state (F world N, T body N m)
    ("NEAR", 1), ("GAMMA_BOUND", 1), ("OMEGA2_BOUND", 1), ("HORIZON", 1),   # substep rule
    ("COLLISION_PREV", 1), ("ON_GROUND_PREV", 1), ("IN_CONTACT_PREV", 1),   # event edges
    ("LAG_DT", 1), ("LAG_A", 1),                         # motor lag factor for dt
    ("SUBSTEPS", 1),
    ("TIP", 3), ("TIP_VEL", 3), ("H", 1), ("NORMAL", 3),
    ("F_NED", 3),              # contact force on the tool, NED N
    ("F_FRD", 3),              # ... in body FRD
    ("TAU_C", 3),              # its torque about the CoM, FRD N m
    ("F_GROUND", 3),           # ground force on the feet and arm ends, NED N
    ("F_BODY", 3),             # work-surface force on the body's contact points, NED N
    ("BODY_N", 1), ("BODY_SLIP", 1),   # their largest normal force, N, and least slip, m/s
    ("IN_CONTACT", 1), ("ON_GROUND", 1), ("FEET", 1), ("LANDED", 1), ("COLLISION", 1),
    ("SPECIFIC_FORCE", 3),     # FRD m/s^2
    ("F_EXT", 3),              # external force, NED N (an input)
    ("SAT_STEPS", 4),          # physics steps with roll, pitch, yaw torque / thrust at a limit
])
P_SIZE = layout(globals(), "P_", [
    ("MASS", 1), ("INV_MASS", 1), ("G", 1), ("J", 3), ("INV_J", 3),
    ("GYRO_C", 3),             # (Jz - Jy, Jx - Jz, Jy - Jx)
    ("TIP_OFFSET", 3),         # d, FRD m
    ("SURF_KIND", 1),          # 0 plane, 1 sphere, 2 cylinder
    ("SURF", 4),               # plane n[3], c | centre[3], r
    ("TOOL", 4),               # K, c, mu, v_stick of the work surface
    ("GROUND", 4),             # ... of each ground point
    ("PTS", 24),               # [8 x 3] feet 0-3, arm ends 4-7, body FRD m
    ("SXY", 1),                # |x| = |y| of the feet and arm ends, m
    ("LG", 1),                 # landing gear height, m
    ("GROUND_REACH", 1),       # |foot| from the CoM, m
    ("MOB_TOOL", 1), ("LEVER_FEET", 1), ("LEVER_ALL", 1),   # contact mobility bounds
    ("TIP_REACH", 1), ("ARM_RADIUS", 1), ("HARD_LANDING", 1),
    ("THRUST_MAX", 1), ("TORQUE_MAX", 3), ("MOTOR_TAU", 1),
    ("KDV", 1),                # linear drag on the CoM velocity (still air), N s/m
    ("KDW", 1),                # angular damping on the body rate, N m s/rad
])
EV_SIZE = layout(globals(), "EV_", [("J", 1), ("CODE", 1), ("VALUES", 3)])
SN_SIZE = layout(globals(), "SN_", [
    ("GYRO", 3), ("ACCEL", 3),                           # latest IMU sample
    ("WRENCH_T", 1), ("FORCE", 3), ("TORQUE", 3),        # latest tool sensor sample (us, N, N m)
    ("EPOS", 3), ("EVEL", 3), ("EQUAT", 4), ("ERATE", 3),   # latest estimate
])
SP_SIZE = layout(globals(), "SP_", [
    ("SIGMA", len(CHANNELS)),  # noise std per channel (CHANNELS order)
    ("BIAS", 3),               # force bias, N
    ("DELAY", 1),              # force delay, us
])
BUF_SIZE = layout(globals(), "BUF_", [("T", 1), ("FORCE", 3), ("TORQUE", 3)])
R_SIZE = layout(globals(), "R_", [
    ("ARMED", 1), ("LANDED", 1),
    ("THRUST_CMD", 1),         # collective thrust command, N
    ("WD0", 3), ("DWD", 3),    # w_d(i) = wd0 + i dwd over the substeps, FRD rad/s
    ("WFF", 3),                # wdot feed-forward, rad/s^2
    ("PID_INT", 3), ("PREV_GYRO", 3), ("HAS_PREV", 1),   # PID state
    ("PX4", X4.X_SIZE),        # PX4's rate loop (sitl_plant.px4 X layout)
    # a setpoint arriving inside the period (PX4 loop): WD0 and THRUST_CMD are held for the
    # substeps before SW_SUB, then SW_WD / SW_THRUST (N) from substep SW_SUB on; SW_SUB 0: none
    ("SW_SUB", 1), ("SW_WD", 3), ("SW_THRUST", 1),
])
RP_SIZE = layout(globals(), "RP_", [
    ("MODE", 1),               # RATE_PID, RATE_PAPER or RATE_PX4
    ("BETA", 1), ("J", 3), ("TIP_OFFSET", 3),
    ("PID_P", 3), ("PID_I", 3), ("PID_D", 3), ("TORQUE_MAX", 3),
    ("DT", 1),                 # physics step, s
    ("PX4", X4.Q_SIZE),        # PX4's rate-loop constants (sitl_plant.px4 Q layout)
    ("PX4_DIV", 1),            # physics steps per PX4 rate-loop tick
])
TRUTH_SIZE = layout(globals(), "TR_", [
    ("POS", 3), ("VEL", 3), ("QUAT", 4), ("OMEGA", 3), ("TIP", 3), ("TIP_VEL", 3),
    ("F_NED", 3), ("H", 1), ("NORMAL", 3), ("IN_CONTACT", 1), ("COLLISION", 1),
    ("F_BODY", 3), ("F_GROUND", 3),
    ("SAT", 4),                # S_SAT_STEPS: physics steps so far at each actuator limit
])
"""A /truth record packed as numbers (`pack_truth`; `truth_record` names them as docs/LOG.md does)."""
RATE_PID, RATE_PAPER, RATE_PX4 = 0.0, 1.0, 2.0
"""RP_MODE: [plant] rate_controller pid | paper | px4."""


# ---------------------------------------------------------------------------------------------
# Python's random.Random (MT19937, genrand_res53), number for number

@njit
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


@njit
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


@njit
def mt_random(st):
    """random.Random.random() on the state st (uint32[625]: 624 words + index)."""
    a = _mt_u32(st) >> np.uint32(5)
    b = _mt_u32(st) >> np.uint32(6)
    return (float(a) * 67108864.0 + float(b)) * (1.0 / 9007199254740992.0)


@njit
def normal3(st):
    """Three N(0, 1) from four uniforms (Box-Muller, the fourth cosine)."""
    a = math.sqrt(-2.0 * math.log(1.0 - mt_random(st)))
    t = _TWO_PI * mt_random(st)
    b = math.sqrt(-2.0 * math.log(1.0 - mt_random(st)))
    return a * math.cos(t), a * math.sin(t), b * math.cos(_TWO_PI * mt_random(st))


# ---------------------------------------------------------------------------------------------
# physics (the model: physics.py's module docstring)

@njit
def _h_n(P, y0, y1, y2):
    kind = P[P_SURF_KIND]
    if kind == 0.0:
        n0 = P[P_SURF]
        n1 = P[P_SURF + 1]
        n2 = P[P_SURF + 2]
        return n0 * y0 + n1 * y1 + n2 * y2 - P[P_SURF + 3], n0, n1, n2
    if kind == 1.0:
        p0 = y0 - P[P_SURF]
        p1 = y1 - P[P_SURF + 1]
        p2 = y2 - P[P_SURF + 2]
        rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        if rho < 1e-12:
            return -P[P_SURF + 3], 0.0, 0.0, -1.0
        return rho - P[P_SURF + 3], p0 / rho, p1 / rho, p2 / rho
    p0 = y0 - P[P_SURF]
    p1 = y1 - P[P_SURF + 1]
    rho = math.sqrt(p0 * p0 + p1 * p1)
    if rho < 1e-12:
        return -P[P_SURF + 3], 1.0, 0.0, 0.0
    return rho - P[P_SURF + 3], p0 / rho, p1 / rho, 0.0


@njit
def _wrench(P, px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, S, info):
    """The contact wrench on the body at a state: tool tip against the surface (spring-damper,
    regularised Coulomb friction) + the ground points: (Fx, Fy, Fz) world NED N, (Tx, Ty, Tz)
    about the CoM, body FRD N m. With info True it also stores the tool quantities (tip, h, n, forces)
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
    d0 = P[P_TIP_OFFSET]
    d1 = P[P_TIP_OFFSET + 1]
    d2 = P[P_TIP_OFFSET + 2]
    Fx = Fy = Fz = Tx = Ty = Tz = 0.0
    tipx = px + r00 * d0 + r01 * d1 + r02 * d2
    tipy = py + r10 * d0 + r11 * d1 + r12 * d2
    tipz = pz + r20 * d0 + r21 * d1 + r22 * d2
    hh, n0, n1, n2 = _h_n(P, tipx, tipy, tipz)
    ydx = ydy = ydz = 0.0
    if hh < 0.0 or info or tipz > 0.0:       # the tip's velocity ydot = xdot + R (omega x d)
        ox = wy * d2 - wz * d1
        oy = wz * d0 - wx * d2
        oz = wx * d1 - wy * d0
        ydx = vx + r00 * ox + r01 * oy + r02 * oz
        ydy = vy + r10 * ox + r11 * oy + r12 * oz
        ydz = vz + r20 * ox + r21 * oy + r22 * oz
    if hh < 0.0 or info:
        N = fx = fy = fz = bx = by = bz = slip = 0.0
        if hh < 0.0:
            vn = n0 * ydx + n1 * ydy + n2 * ydz
            N = -P[P_TOOL] * hh - P[P_TOOL + 1] * vn
            if N > 0.0:
                fx = N * n0
                fy = N * n1
                fz = N * n2
                MU = P[P_TOOL + 2]
                if MU > 0.0:
                    sx = ydx - vn * n0
                    sy = ydy - vn * n1
                    sz = ydz - vn * n2
                    slip = math.sqrt(sx * sx + sy * sy + sz * sz)
                    VST = P[P_TOOL + 3]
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
            S[S_TIP] = tipx
            S[S_TIP + 1] = tipy
            S[S_TIP + 2] = tipz
            S[S_TIP_VEL] = ydx
            S[S_TIP_VEL + 1] = ydy
            S[S_TIP_VEL + 2] = ydz
            S[S_H] = hh
            S[S_NORMAL] = n0
            S[S_NORMAL + 1] = n1
            S[S_NORMAL + 2] = n2
            S[S_F_NED] = fx
            S[S_F_NED + 1] = fy
            S[S_F_NED + 2] = fz
            S[S_F_FRD] = bx
            S[S_F_FRD + 1] = by
            S[S_F_FRD + 2] = bz
            S[S_TAU_C] = Tx
            S[S_TAU_C + 1] = Ty
            S[S_TAU_C + 2] = Tz
            S[S_F_GROUND] = N        # scratch: tool N and slip (read by _derive)
            S[S_F_GROUND + 1] = slip
    if tipz > 0.0:
        # the tool tip against the ground (z = 0): a ground point like the feet; its force is
        # part of the tool's contact force (the F/T sensor feels it)
        N = P[P_GROUND] * tipz + P[P_GROUND + 1] * ydz
        if N > 0.0:
            gx = gy = 0.0
            MUG = P[P_GROUND + 2]
            if MUG > 0.0:
                slip = math.sqrt(ydx * ydx + ydy * ydy)
                VSTG = P[P_GROUND + 3]
                kf = MUG * N / (slip if slip > VSTG else VSTG)
                gx = -kf * ydx
                gy = -kf * ydy
            gz = -N
            bx = r00 * gx + r10 * gy + r20 * gz
            by = r01 * gx + r11 * gy + r21 * gz
            bz = r02 * gx + r12 * gy + r22 * gz
            Fx += gx
            Fy += gy
            Fz += gz
            Tx += d1 * bz - d2 * by
            Ty += d2 * bx - d0 * bz
            Tz += d0 * by - d1 * bx
            if info:
                S[S_F_NED] += gx
                S[S_F_NED + 1] += gy
                S[S_F_NED + 2] += gz
                S[S_F_FRD] += bx
                S[S_F_FRD + 1] += by
                S[S_F_FRD + 2] += bz
                S[S_TAU_C] = Tx
                S[S_TAU_C + 1] = Ty
                S[S_TAU_C + 2] = Tz
    if info:
        S[S_F_BODY] = S[S_F_BODY + 1] = S[S_F_BODY + 2] = 0.0
        S[S_BODY_N] = 0.0
        S[S_BODY_SLIP] = math.inf
    ARM = P[P_ARM_RADIUS]
    if hh < P[P_TIP_REACH] + ARM and _h_n(P, px, py, pz)[0] < ARM:
        # the body against the work surface: the four arm ends and the centre of mass, each a
        # point contact with the surface's constants (every body point lies within arm_radius of
        # the centre of mass, and h is 1-Lipschitz, so nothing can touch when h there >= ARM)
        owx = r00 * wx + r01 * wy + r02 * wz
        owy = r10 * wx + r11 * wy + r12 * wz
        owz = r20 * wx + r21 * wy + r22 * wz
        KS = P[P_TOOL]
        CS = P[P_TOOL + 1]
        MUS = P[P_TOOL + 2]
        VSTS = P[P_TOOL + 3]
        FBx = FBy = FBz = TWx = TWy = TWz = 0.0
        nb_max = 0.0
        slip_b = math.inf
        for i in range(5):
            if i < 4:
                bx = P[P_PTS + 12 + 3 * i]
                by = P[P_PTS + 13 + 3 * i]
                bz = P[P_PTS + 14 + 3 * i]
            else:
                bx = by = bz = 0.0
            ax = r00 * bx + r01 * by + r02 * bz
            ay = r10 * bx + r11 * by + r12 * bz
            az = r20 * bx + r21 * by + r22 * bz
            hp, m0, m1, m2 = _h_n(P, px + ax, py + ay, pz + az)
            if hp < 0.0:
                pvx = vx + owy * az - owz * ay
                pvy = vy + owz * ax - owx * az
                pvz = vz + owx * ay - owy * ax
                vn = m0 * pvx + m1 * pvy + m2 * pvz
                N = -KS * hp - CS * vn
                if N > 0.0:
                    gx = N * m0
                    gy = N * m1
                    gz = N * m2
                    slip = 0.0
                    if MUS > 0.0:
                        sx = pvx - vn * m0
                        sy = pvy - vn * m1
                        sz = pvz - vn * m2
                        slip = math.sqrt(sx * sx + sy * sy + sz * sz)
                        kf = MUS * N / (slip if slip > VSTS else VSTS)
                        gx -= kf * sx
                        gy -= kf * sy
                        gz -= kf * sz
                    FBx += gx
                    FBy += gy
                    FBz += gz
                    TWx += ay * gz - az * gy
                    TWy += az * gx - ax * gz
                    TWz += ax * gy - ay * gx
                    if N > nb_max:
                        nb_max = N
                    if slip < slip_b:
                        slip_b = slip
        Fx += FBx
        Fy += FBy
        Fz += FBz
        Tx += r00 * TWx + r10 * TWy + r20 * TWz
        Ty += r01 * TWx + r11 * TWy + r21 * TWz
        Tz += r02 * TWx + r12 * TWy + r22 * TWz
        if info:
            S[S_F_BODY] = FBx
            S[S_F_BODY + 1] = FBy
            S[S_F_BODY + 2] = FBz
            S[S_BODY_N] = nb_max
            S[S_BODY_SLIP] = slip_b
    n_max = 0.0
    slip_min = math.sqrt(vx * vx + vy * vy) if info else 0.0
    SXY = P[P_SXY]
    if pz > -P[P_GROUND_REACH]:
        e = SXY * ((r20 if r20 > 0.0 else -r20) + (r21 if r21 > 0.0 else -r21))
        arm_low = pz + e > 0.0
        if arm_low or pz + P[P_LG] * r22 + e > 0.0:
            owx = r00 * wx + r01 * wy + r02 * wz
            owy = r10 * wx + r11 * wy + r12 * wz
            owz = r20 * wx + r21 * wy + r22 * wz
            TWx = TWy = TWz = 0.0
            KG = P[P_GROUND]
            CG = P[P_GROUND + 1]
            MUG = P[P_GROUND + 2]
            VSTG = P[P_GROUND + 3]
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


@njit
def _wrench6(P, y, S):
    """The contact wrench (world force, body torque) at the RK4 state y (13 values)."""
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = y
    r = _wrench(P, px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, S, False)
    return r[0], r[1], r[2], r[3], r[4], r[5]


@njit(inline="always")
def _rates(k, F, y):
    """The rigid body's derivative at one RK4 stage: (vdot NED, omegadot FRD, qdot wxyz) under
    the contact wrench F (world force, body torque) at the state y (velocity v, attitude q,
    body rate w); k holds the stage-independent terms (see _rk4). Drag (SIH's first-order
    model): -kdv v (NED, still air) on the CoM, -kdw w (FRD) about it."""
    inv_m, ex, ey, ez, c, tx, ty, tz, cx_, cy_, cz_, ijx, ijy, ijz, dv, kdw = k
    Fx, Fy, Fz, Tx, Ty, Tz = F
    vx, vy, vz = y[3], y[4], y[5]
    qw, qx, qy, qz, wx, wy, wz = y[6], y[7], y[8], y[9], y[10], y[11], y[12]
    return (Fx * inv_m + ex - dv * vx - c * (qx * qz + qw * qy),
            Fy * inv_m + ey - dv * vy - c * (qy * qz - qw * qx),
            Fz * inv_m + ez - dv * vz + c * (qx * qx + qy * qy),
            (tx + Tx - kdw * wx - cx_ * wy * wz) * ijx,
            (ty + Ty - kdw * wy - cy_ * wz * wx) * ijy,
            (tz + Tz - kdw * wz - cz_ * wx * wy) * ijz,
            -0.5 * (qx * wx + qy * wy + qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy + qz * wx - qx * wz),
            0.5 * (qw * wz + qx * wy - qy * wx))


@njit(inline="always")
def _stage(s, h, d, v):
    """The next RK4 stage's point from the state s along the derivative d (_rates) over h:
    position (along the velocity v), velocity, attitude, body rate."""
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s
    ax, ay, az, bx, by, bz, dqw, dqx, dqy, dqz = d
    return (px + h * v[0], py + h * v[1], pz + h * v[2], vx + h * ax, vy + h * ay, vz + h * az,
            qw + h * dqw, qx + h * dqx, qy + h * dqy, qz + h * dqz,
            wx + h * bx, wy + h * by, wz + h * bz)


@njit
def _rk4(P, S, s, h, lam, tx, ty, tz, ex, ey, ez, F0, near):
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s
    inv_m = P[P_INV_MASS]
    lm = lam * inv_m
    k = (inv_m, ex * inv_m, ey * inv_m, ez * inv_m + P[P_G] - lm, lm + lm, tx, ty, tz,
         P[P_GYRO_C], P[P_GYRO_C + 1], P[P_GYRO_C + 2],
         P[P_INV_J], P[P_INV_J + 1], P[P_INV_J + 2], P[P_KDV] * inv_m, P[P_KDW])
    hh = 0.5 * h
    F = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)          # no contact in the stages unless near
    d1 = _rates(k, F0, s)
    y2 = _stage(s, hh, d1, (vx, vy, vz))
    if near:
        F = _wrench6(P, y2, S)
    d2 = _rates(k, F, y2)
    v2x, v2y, v2z = y2[3], y2[4], y2[5]
    y3 = _stage(s, hh, d2, (v2x, v2y, v2z))
    if near:
        F = _wrench6(P, y3, S)
    d3 = _rates(k, F, y3)
    v3x, v3y, v3z = y3[3], y3[4], y3[5]
    y4 = _stage(s, h, d3, (v3x, v3y, v3z))
    if near:
        F = _wrench6(P, y4, S)
    d4 = _rates(k, F, y4)
    v4x, v4y, v4z = y4[3], y4[4], y4[5]
    a1x, a1y, a1z, b1x, b1y, b1z, q1w, q1x, q1y, q1z = d1
    a2x, a2y, a2z, b2x, b2y, b2z, q2w, q2x, q2y, q2z = d2
    a3x, a3y, a3z, b3x, b3y, b3z, q3w, q3x, q3y, q3z = d3
    a4x, a4y, a4z, b4x, b4y, b4z, q4w, q4x, q4y, q4z = d4
    h6 = h / 6.0
    qw += h6 * (q1w + 2.0 * (q2w + q3w) + q4w)
    qx += h6 * (q1x + 2.0 * (q2x + q3x) + q4x)
    qy += h6 * (q1y + 2.0 * (q2y + q3y) + q4y)
    qz += h6 * (q1z + 2.0 * (q2z + q3z) + q4z)
    n2 = qw * qw + qx * qx + qy * qy + qz * qz
    # a diverged rotation (|q| overflowed and cancelled to 0): NaN, which the divergence
    # watchdog reports, instead of a ZeroDivisionError out of the kernel
    inv = 1.0 / math.sqrt(n2) if n2 > 0.0 else math.nan
    return (px + h6 * (vx + 2.0 * (v2x + v3x) + v4x),
            py + h6 * (vy + 2.0 * (v2y + v3y) + v4y),
            pz + h6 * (vz + 2.0 * (v2z + v3z) + v4z),
            vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x),
            vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y),
            vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z),
            qw * inv, qx * inv, qy * inv, qz * inv,
            wx + h6 * (b1x + 2.0 * (b2x + b3x) + b4x),
            wy + h6 * (b1y + 2.0 * (b2y + b3y) + b4y),
            wz + h6 * (b1z + 2.0 * (b2z + b3z) + b4z))


@njit
def derive(S, P, horizon_s, events, vz_before, EV, nev, j):
    """Derived quantities at the state in S: contact forces, flags, events (appended to EV at step j), specific force
    and the substep bounds at the state in S. Returns the new event count."""
    px = S[S_POS]
    py = S[S_POS + 1]
    pz = S[S_POS + 2]
    vx = S[S_VEL]
    vy = S[S_VEL + 1]
    vz = S[S_VEL + 2]
    wx = S[S_OMEGA]
    wy = S[S_OMEGA + 1]
    wz = S[S_OMEGA + 2]
    r = _wrench(P, px, py, pz, vx, vy, vz, S[S_QUAT], S[S_QUAT + 1], S[S_QUAT + 2], S[S_QUAT + 3], wx, wy, wz, S, True)
    Fx, Fy, Fz, Tx, Ty, Tz = r[0], r[1], r[2], r[3], r[4], r[5]
    r20, r21, r22, r00, r01, r02, r10, r11, r12 = r[6], r[7], r[8], r[9], r[10], r[11], \
        r[12], r[13], r[14]
    n_max_g = r[15]
    slip_min_g = r[16]
    S[S_WRENCH] = Fx
    S[S_WRENCH + 1] = Fy
    S[S_WRENCH + 2] = Fz
    S[S_WRENCH + 3] = Tx
    S[S_WRENCH + 4] = Ty
    S[S_WRENCH + 5] = Tz
    N = S[S_F_GROUND]
    slip = S[S_F_GROUND + 1]
    fx = S[S_F_NED]
    fy = S[S_F_NED + 1]
    fz = S[S_F_NED + 2]
    S[S_F_GROUND] = Fx - fx - S[S_F_BODY]
    S[S_F_GROUND + 1] = Fy - fy - S[S_F_BODY + 1]
    S[S_F_GROUND + 2] = Fz - fz - S[S_F_BODY + 2]
    h = S[S_H]
    n0 = S[S_NORMAL]
    n1 = S[S_NORMAL + 1]
    n2 = S[S_NORMAL + 2]
    ydx = S[S_TIP_VEL]
    ydy = S[S_TIP_VEL + 1]
    ydz = S[S_TIP_VEL + 2]
    in_contact = h < 0.0

    gam = om2 = 0.0
    near = False
    tip_speed = math.sqrt(ydx * ydx + ydy * ydy + ydz * ydz)
    if h < 2.0 * tip_speed * horizon_s + _NEAR_MARGIN_M:
        near = True
        kt = P[P_TOOL]
        ct = P[P_TOOL + 1]
        mut = P[P_TOOL + 2]
        vst = P[P_TOOL + 3]
        vn = n0 * ydx + n1 * ydy + n2 * ydz
        app = -vn if vn < 0.0 else 0.0
        n_est = kt * ((-h if h < 0.0 else 0.0) + app * horizon_s) + ct * app
        if N > n_est:
            n_est = N
        mob = P[P_MOB_TOOL]
        vs = slip - mut * n_est * horizon_s * mob
        cf = mut * n_est / (vs if vs > vst else vst)
        gam = ((cf if cf > ct else ct) + mut * ct) * mob
        om2 = kt * mob
    feet = 0
    arm_or_body_on_ground = pz > 0.0
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    tipz = S[S_TIP + 2]
    if tipz > -(2.0 * tip_speed * horizon_s + _NEAR_MARGIN_M):
        # the tool tip near the ground (a ground point with the tool's mobility)
        near = True
        kg = P[P_GROUND]
        cg = P[P_GROUND + 1]
        mug = P[P_GROUND + 2]
        vstg = P[P_GROUND + 3]
        down = ydz if ydz > 0.0 else 0.0
        n_est = kg * ((tipz if tipz > 0.0 else 0.0) + down * horizon_s) + cg * down
        mob = P[P_MOB_TOOL]
        vs = math.sqrt(ydx * ydx + ydy * ydy) - mug * n_est * horizon_s * mob
        cf = mug * n_est / (vs if vs > vstg else vstg)
        gam += ((cf if cf > cg else cg) + mug * cg) * mob
        om2 += kg * mob
    arm = P[P_ARM_RADIUS]
    body_margin = 2.0 * (speed + rate * arm) * horizon_s + _NEAR_MARGIN_M
    hc = h - P[P_TIP_REACH]          # a lower bound of h at the centre of mass
    if hc < arm + body_margin:
        hc, b0, b1, b2 = _h_n(P, px, py, pz)
        if hc < arm + body_margin:
            # the body's contact points (arm ends, centre of mass) near the work surface
            near = True
            kt = P[P_TOOL]
            ct = P[P_TOOL + 1]
            mut = P[P_TOOL + 2]
            vst = P[P_TOOL + 3]
            vnb = b0 * vx + b1 * vy + b2 * vz
            app = (-vnb if vnb < 0.0 else 0.0) + rate * arm
            n_est = kt * ((arm - hc if hc < arm else 0.0) + app * horizon_s) + ct * app
            if S[S_BODY_N] > n_est:
                n_est = S[S_BODY_N]
            mob = 5.0 / P[P_MASS] + P[P_LEVER_ALL]
            slip_b = S[S_BODY_SLIP]
            vs = (slip_b if slip_b < speed else speed) - mut * n_est * horizon_s * mob
            cf = mut * n_est / (vs if vs > vst else vst)
            gam += ((cf if cf > ct else ct) + mut * ct) * mob
            om2 += kt * mob
    reach = P[P_GROUND_REACH]
    if pz > -(reach + 2.0 * (speed + rate * reach) * horizon_s + _NEAR_MARGIN_M):
        near = True
        kg = P[P_GROUND]
        cg = P[P_GROUND + 1]
        mug = P[P_GROUND + 2]
        vstg = P[P_GROUND + 3]
        sxy = P[P_SXY]
        B = sxy * r20
        C = sxy * r21
        A = pz + P[P_LG] * r22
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
            mob = count / P[P_MASS] + (P[P_LEVER_ALL] if arms else P[P_LEVER_FEET])
            vs = slip_min - mug * n_est * horizon_s * mob
            cf = mug * n_est / (vs if vs > vstg else vstg)
            gam += ((cf if cf > cg else cg) + mug * cg) * mob
            om2 += kg * mob
    S[S_NEAR] = 1.0 if near else 0.0
    S[S_GAMMA_BOUND] = gam
    S[S_OMEGA2_BOUND] = om2
    S[S_HORIZON] = horizon_s

    on_ground = feet > 0
    S[S_FEET] = feet
    S[S_ON_GROUND] = 1.0 if on_ground else 0.0
    S[S_IN_CONTACT] = 1.0 if in_contact else 0.0
    S[S_LANDED] = 1.0 if (feet >= 3 and speed < LANDED_SPEED_M_S and rate < LANDED_RATE_RAD_S) \
        else 0.0
    body_hits_surface = hc < arm
    collision = body_hits_surface or arm_or_body_on_ground
    S[S_COLLISION] = 1.0 if collision else 0.0

    ex = S[S_F_EXT]
    ey = S[S_F_EXT + 1]
    ez = S[S_F_EXT + 2]
    kdv = P[P_KDV]                       # the drag is felt by the accelerometer too
    Fx += ex - kdv * vx
    Fy += ey - kdv * vy
    Fz += ez - kdv * vz
    im = 1.0 / P[P_MASS]
    S[S_SPECIFIC_FORCE] = (r00 * Fx + r10 * Fy + r20 * Fz) * im
    S[S_SPECIFIC_FORCE + 1] = (r01 * Fx + r11 * Fy + r21 * Fz) * im
    S[S_SPECIFIC_FORCE + 2] = (r02 * Fx + r12 * Fy + r22 * Fz - S[S_THRUST]) * im

    if events:
        if collision and S[S_COLLISION_PREV] == 0.0:
            if body_hits_surface:
                nev = _event(EV, nev, j, EV_COLL_BODY, hc, 0.0, 0.0)
            else:
                nev = _event(EV, nev, j, EV_COLL_GROUND, 0.0, 0.0, 0.0)
        if on_ground and S[S_ON_GROUND_PREV] == 0.0:
            vtd = vz_before if vz_before > vz else vz
            if vtd > P[P_HARD_LANDING]:
                nev = _event(EV, nev, j, EV_HARD, vtd, 0.0, 0.0)
        if in_contact and S[S_IN_CONTACT_PREV] == 0.0:
            nev = _event(EV, nev, j, EV_CONTACT, S[S_TIP], S[S_TIP + 1], S[S_TIP + 2])
        elif S[S_IN_CONTACT_PREV] != 0.0 and not in_contact:
            nev = _event(EV, nev, j, EV_LOST, 0.0, 0.0, 0.0)
    S[S_COLLISION_PREV] = 1.0 if collision else 0.0
    S[S_ON_GROUND_PREV] = 1.0 if on_ground else 0.0
    S[S_IN_CONTACT_PREV] = 1.0 if in_contact else 0.0
    return nev


@njit
def _event(EV, nev, j, code, a, b, c):
    if nev < EV.shape[0]:
        EV[nev, EV_J] = j
        EV[nev, EV_CODE] = code
        EV[nev, EV_VALUES] = a
        EV[nev, EV_VALUES + 1] = b
        EV[nev, EV_VALUES + 2] = c
    return nev + 1


@njit
def _saturated(S, EV, nev, j, axis, wanted, limit):
    """Count one physics step of `axis` (SAT_AXES) at its limit; the first one is an event
    (wanted, limit: the command and the bound, N m or N; PX4: normalised unallocated, 0)."""
    if S[S_SAT_STEPS + axis] == 0.0:
        nev = _event(EV, nev, j, EV_SATURATED, float(axis), wanted, limit)
    S[S_SAT_STEPS + axis] += 1.0
    return nev


@njit
def physics_step(S, P, thrust_cmd, t0, t1, t2, dt_s, EV, nev, j):
    """One physics step of dt_s: clamp the commands (thrust N, torque FRD N m), the exact
    first-order motor lag, RK4 with automatic substeps, then `derive` (events at step index j).
    Returns the new event count."""
    lam = thrust_cmd
    lmax = P[P_THRUST_MAX]
    lam = 0.0 if lam < 0.0 else (lmax if lam > lmax else lam)
    m0 = P[P_TORQUE_MAX]
    m1 = P[P_TORQUE_MAX + 1]
    m2 = P[P_TORQUE_MAX + 2]
    if thrust_cmd > lmax:
        nev = _saturated(S, EV, nev, j, 3, thrust_cmd, lmax)
    if t0 < -m0 or t0 > m0:
        nev = _saturated(S, EV, nev, j, 0, t0, m0)
    if t1 < -m1 or t1 > m1:
        nev = _saturated(S, EV, nev, j, 1, t1, m1)
    if t2 < -m2 or t2 > m2:
        nev = _saturated(S, EV, nev, j, 2, t2, m2)
    t0 = -m0 if t0 < -m0 else (m0 if t0 > m0 else t0)
    t1 = -m1 if t1 < -m1 else (m1 if t1 > m1 else t1)
    t2 = -m2 if t2 < -m2 else (m2 if t2 > m2 else t2)
    tc = P[P_MOTOR_TAU]
    if tc > 0.0:
        if dt_s != S[S_LAG_DT]:
            S[S_LAG_DT] = dt_s
            S[S_LAG_A] = math.exp(-dt_s / tc)
        a = S[S_LAG_A]
        lam += (S[S_THRUST] - lam) * a
        t0 += (S[S_TORQUE] - t0) * a
        t1 += (S[S_TORQUE + 1] - t1) * a
        t2 += (S[S_TORQUE + 2] - t2) * a
    S[S_THRUST] = lam
    S[S_TORQUE] = t0
    S[S_TORQUE + 1] = t1
    S[S_TORQUE + 2] = t2
    ex = S[S_F_EXT]
    ey = S[S_F_EXT + 1]
    ez = S[S_F_EXT + 2]
    s = (S[S_POS], S[S_POS + 1], S[S_POS + 2], S[S_VEL], S[S_VEL + 1], S[S_VEL + 2], S[S_QUAT], S[S_QUAT + 1], S[S_QUAT + 2], S[S_QUAT + 3], S[S_OMEGA], S[S_OMEGA + 1],
         S[S_OMEGA + 2])
    n = 1
    near = S[S_NEAR] != 0.0 or dt_s > S[S_HORIZON] * 1.000001
    if near:
        need = dt_s * S[S_GAMMA_BOUND] / _GAMMA_H_MAX
        need2 = dt_s * math.sqrt(S[S_OMEGA2_BOUND]) / _OMEGA_H_MAX
        if need2 > need:
            need = need2
        if need > 1.0:
            n = _MAX_SUBSTEPS if need >= _MAX_SUBSTEPS else int(math.ceil(need))
    F0 = (S[S_WRENCH], S[S_WRENCH + 1], S[S_WRENCH + 2], S[S_WRENCH + 3], S[S_WRENCH + 4], S[S_WRENCH + 5])
    if n == 1:
        s = _rk4(P, S, s, dt_s, lam, t0, t1, t2, ex, ey, ez, F0, near)
    else:
        h = dt_s / n
        for k in range(n):
            if k:
                F0 = _wrench6(P, s, S)
            s = _rk4(P, S, s, h, lam, t0, t1, t2, ex, ey, ez, F0, near)
    S[S_SUBSTEPS] = n
    vz_before = S[S_VEL + 2]
    for i in range(13):
        S[S_POS + i] = s[i]
    return derive(S, P, dt_s, True, vz_before, EV, nev, j)



# ---------------------------------------------------------------------------------------------
# sensors (the truth is passed in as numbers, so the sensors sample any physics-like state)

@njit
def _noisy3(SN, at, SP, RNG, ch, x0, x1, x2):
    """SN[at:at + 3] = x + sigma * N(0, 1) draws of channel ch's stream (x itself at sigma 0:
    no draw)."""
    s = SP[SP_SIGMA + ch]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[ch])
        SN[at] = x0 + s * n0
        SN[at + 1] = x1 + s * n1
        SN[at + 2] = x2 + s * n2
    else:
        SN[at] = x0
        SN[at + 1] = x1
        SN[at + 2] = x2


@njit
def imu(SN, SP, RNG, w0, w1, w2, a0, a1, a2):
    """Gyro = omega + noise, accel = specific force + noise (FRD) into SN."""
    _noisy3(SN, SN_GYRO, SP, RNG, CH_GYRO, w0, w1, w2)
    _noisy3(SN, SN_ACCEL, SP, RNG, CH_ACCEL, a0, a1, a2)


@njit
def wrench_sensor(SN, SP, RNG, BUF, BI, f0, f1, f2, t_us):
    """One tool force/torque sample (R^T f_e = (f0, f1, f2) FRD N + bias + noise; torque noise)
    stamped t_us into the delay ring; SN gets the newest sample at least SP_DELAY old (the oldest
    held until one is), with its own time stamp. The ring drops its oldest sample when full."""
    f0 = f0 + SP[SP_BIAS]
    f1 = f1 + SP[SP_BIAS + 1]
    f2 = f2 + SP[SP_BIAS + 2]
    s = SP[SP_SIGMA + CH_FORCE]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[CH_FORCE])
        f0 = f0 + s * n0
        f1 = f1 + s * n1
        f2 = f2 + s * n2
    s = SP[SP_SIGMA + CH_TORQUE]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[CH_TORQUE])
        g0 = s * n0
        g1 = s * n1
        g2 = s * n2
    else:
        g0 = g1 = g2 = 0.0
    delay = SP[SP_DELAY]
    if delay <= 0.0:
        SN[SN_WRENCH_T] = t_us
        SN[SN_FORCE] = f0
        SN[SN_FORCE + 1] = f1
        SN[SN_FORCE + 2] = f2
        SN[SN_TORQUE] = g0
        SN[SN_TORQUE + 1] = g1
        SN[SN_TORQUE + 2] = g2
        return
    cap = BUF.shape[0]
    head = BI[0]
    cnt = BI[1]
    if cnt == cap:
        head = (head + 1) % cap
        cnt -= 1
    k = (head + cnt) % cap
    BUF[k, BUF_T] = t_us
    BUF[k, BUF_FORCE] = f0
    BUF[k, BUF_FORCE + 1] = f1
    BUF[k, BUF_FORCE + 2] = f2
    BUF[k, BUF_TORQUE] = g0
    BUF[k, BUF_TORQUE + 1] = g1
    BUF[k, BUF_TORQUE + 2] = g2
    cnt += 1
    cutoff = t_us - delay
    while cnt > 1 and BUF[(head + 1) % cap, BUF_T] <= cutoff:
        head = (head + 1) % cap
        cnt -= 1
    BI[0] = head
    BI[1] = cnt
    SN[SN_WRENCH_T] = BUF[head, BUF_T]
    for i in range(3):
        SN[SN_FORCE + i] = BUF[head, BUF_FORCE + i]
        SN[SN_TORQUE + i] = BUF[head, BUF_TORQUE + i]


@njit
def estimate(SN, SP, RNG, p0, p1, p2, v0, v1, v2, qw, qx, qy, qz, w0, w1, w2):
    """The state estimate into SN: truth + noise; the attitude noise a small body rotation
    (rotation vector with i.i.d. N(0, sigma) components), q (x) dq renormalised."""
    _noisy3(SN, SN_EPOS, SP, RNG, CH_POS, p0, p1, p2)
    _noisy3(SN, SN_EVEL, SP, RNG, CH_VEL, v0, v1, v2)
    SN[SN_EQUAT] = qw
    SN[SN_EQUAT + 1] = qx
    SN[SN_EQUAT + 2] = qy
    SN[SN_EQUAT + 3] = qz
    s = SP[SP_SIGMA + CH_ATT]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[CH_ATT])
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
            SN[SN_EQUAT] = rw * inv
            SN[SN_EQUAT + 1] = rx * inv
            SN[SN_EQUAT + 2] = ry * inv
            SN[SN_EQUAT + 3] = rz * inv
    _noisy3(SN, SN_ERATE, SP, RNG, CH_RATE, w0, w1, w2)


# ---------------------------------------------------------------------------------------------
# the rate loop

@njit
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@njit
def rate_torque(R, RP, i, gx, gy, gz, fx, fy, fz, mx, my, mz):
    """Body torque command (FRD N m) for physics substep i of the period.

    (gx, gy, gz): measured body rates (FRD rad/s); (fx, fy, fz), (mx, my, mz): the tool sensor's
    latest sample (environment on the tool, body FRD, N and N m at the tip).
    paper (THEORY 9, corrected (18)): tau = w x J w + J (wdot_ff - beta (w - w_d)) - tau_c with
    tau_c = d x f + tau_tip; pid: PX4-style rate PID (P, I with anti-windup at
    PID_I_LIMIT_FRACTION of the max torque, frozen while landed, D on the measured rate) + w x J w.
    Disarmed: zero."""
    if R[R_ARMED] == 0.0:
        return 0.0, 0.0, 0.0
    wdx = R[R_WD0] + i * R[R_DWD]
    wdy = R[R_WD0 + 1] + i * R[R_DWD + 1]
    wdz = R[R_WD0 + 2] + i * R[R_DWD + 2]
    jx = RP[RP_J]
    jy = RP[RP_J + 1]
    jz = RP[RP_J + 2]
    # w x J w (diagonal J)
    cx = (jz - jy) * gy * gz
    cy = (jx - jz) * gz * gx
    cz = (jy - jx) * gx * gy
    if RP[RP_MODE] == RATE_PAPER:
        d1 = RP[RP_TIP_OFFSET]
        d2 = RP[RP_TIP_OFFSET + 1]
        d3 = RP[RP_TIP_OFFSET + 2]
        # tau_c = d x f + tau_tip (torque of the contact about the centre of mass)
        tcx = d2 * fz - d3 * fy + mx
        tcy = d3 * fx - d1 * fz + my
        tcz = d1 * fy - d2 * fx + mz
        b = RP[RP_BETA]
        return (cx + jx * (R[R_WFF] - b * (gx - wdx)) - tcx,
                cy + jy * (R[R_WFF + 1] - b * (gy - wdy)) - tcy,
                cz + jz * (R[R_WFF + 2] - b * (gz - wdz)) - tcz)
    dt = RP[RP_DT]
    ex = wdx - gx
    ey = wdy - gy
    ez = wdz - gz
    if R[R_LANDED] == 0.0:
        for k in range(3):
            e = ex if k == 0 else (ey if k == 1 else ez)
            lim = PID_I_LIMIT_FRACTION * RP[RP_TORQUE_MAX + k]
            R[R_PID_INT + k] = _clamp(R[R_PID_INT + k] + RP[RP_PID_I + k] * e * dt, -lim, lim)
    if R[R_HAS_PREV] == 0.0:
        ddx = ddy = ddz = 0.0
    else:
        inv = 1.0 / dt
        ddx = (gx - R[R_PREV_GYRO]) * inv
        ddy = (gy - R[R_PREV_GYRO + 1]) * inv
        ddz = (gz - R[R_PREV_GYRO + 2]) * inv
    R[R_PREV_GYRO] = gx
    R[R_PREV_GYRO + 1] = gy
    R[R_PREV_GYRO + 2] = gz
    R[R_HAS_PREV] = 1.0
    return (cx + RP[RP_PID_P] * ex + R[R_PID_INT] - RP[RP_PID_D] * ddx,
            cy + RP[RP_PID_P + 1] * ey + R[R_PID_INT + 1] - RP[RP_PID_D + 1] * ddy,
            cz + RP[RP_PID_P + 2] * ez + R[R_PID_INT + 2] - RP[RP_PID_D + 2] * ddz)


# ---------------------------------------------------------------------------------------------
# one control period

@njit
def period(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, j0, n_sub, rate_hz):
    """One control period of n_sub physics steps from physics step count j0 at rate_hz: for each
    step the rate loop (`rate_torque`, on the latest gyro and tool-sensor sample), the actuator
    clamp and lag, RK4 with automatic substeps, the derived quantities and events, the IMU and the
    force/torque sensor (with its delay ring); then the state estimate. Returns the number of
    events written to EV (each with its step index j)."""
    nev = 0
    dt = RP[RP_DT]
    rate = np.int64(rate_hz)
    thrust = R[R_THRUST_CMD]
    j = j0
    if RP[RP_MODE] == RATE_PX4:
        return _period_px4(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, j0, n_sub, rate)
    for i in range(n_sub):
        t0, t1, t2 = rate_torque(R, RP, i, SN[SN_GYRO], SN[SN_GYRO + 1], SN[SN_GYRO + 2],
                                 SN[SN_FORCE], SN[SN_FORCE + 1], SN[SN_FORCE + 2],
                                 SN[SN_TORQUE], SN[SN_TORQUE + 1], SN[SN_TORQUE + 2])
        j += 1
        nev = physics_step(S, P, thrust, t0, t1, t2, dt, EV, nev, j)
        _sense(S, SN, SP, RNG, BUF, BI, j, rate)
    _estimate(S, SN, SP, RNG)
    return nev


@njit
def _sense(S, SN, SP, RNG, BUF, BI, j, rate):
    """The IMU and the force/torque sensor after physics step j (of `rate` per second)."""
    imu(SN, SP, RNG, S[S_OMEGA], S[S_OMEGA + 1], S[S_OMEGA + 2], S[S_SPECIFIC_FORCE],
        S[S_SPECIFIC_FORCE + 1], S[S_SPECIFIC_FORCE + 2])
    wrench_sensor(SN, SP, RNG, BUF, BI, S[S_F_FRD], S[S_F_FRD + 1], S[S_F_FRD + 2],
                  float((j * 1_000_000) // rate))


@njit
def _estimate(S, SN, SP, RNG):
    estimate(SN, SP, RNG, S[S_POS], S[S_POS + 1], S[S_POS + 2], S[S_VEL], S[S_VEL + 1],
             S[S_VEL + 2], S[S_QUAT], S[S_QUAT + 1], S[S_QUAT + 2], S[S_QUAT + 3], S[S_OMEGA],
             S[S_OMEGA + 1], S[S_OMEGA + 2])


@njit
def _period_px4(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, j0, n_sub, rate):
    """`period` with PX4's rate loop (sitl_plant.px4): every physics step the raw gyro sample
    into its filters and the rotors' wrench into the physics; every PX4_DIV steps the rate
    controller and allocation, on the setpoint the autopilot holds (R_WD0, no ramp) and its
    normalised thrust (R_THRUST_CMD / max thrust). A setpoint that arrives inside the period
    (R_SW_SUB > 0) replaces them from that substep on, as PX4's rate controller takes the newest
    vehicle_rates_setpoint at its next run (`switch_setpoint`)."""
    nev = 0
    dt = RP[RP_DT]
    X = R[R_PX4:R_PX4 + X4.X_SIZE]
    Q = RP[RP_PX4:RP_PX4 + X4.Q_SIZE]
    div = np.int64(RP[RP_PX4_DIV])
    rate_dt = div * dt                      # the rate loop's gyro period (1 / IMU_GYRO_RATEMAX)
    for k in range(3):
        X[X4.X_RATE_SP + k] = R[R_WD0 + k]
    X[X4.X_THRUST_SP] = R[R_THRUST_CMD] / P[P_THRUST_MAX]
    armed = R[R_ARMED]
    landed = R[R_LANDED]
    j = j0
    sw = np.int64(R[R_SW_SUB])
    for i in range(n_sub):
        if i == sw and sw > 0:
            switch_setpoint(R, X, P)
        X4.gyro_sample(X, Q, SN[SN_GYRO], SN[SN_GYRO + 1], SN[SN_GYRO + 2])
        if j % div == 0:
            X4.rate_step(X, Q, landed, armed, rate_dt)
        thrust, t0, t1, t2 = X4.motor_wrench(X, Q)
        j += 1
        if armed != 0.0 and landed == 0.0:   # the allocator's report in flight: torque not
            #                                    achieved, thrust cut (idle on the ground is not)
            for k in range(3):
                if X[X4.X_CA_POS + k] != 0.0 or X[X4.X_CA_NEG + k] != 0.0:
                    nev = _saturated(S, EV, nev, j, k, X[X4.X_UNALLOC + k], 0.0)
            got = X4.allocated_thrust(X, Q)
            if got < X[X4.X_THRUST_SP] - X4.THRUST_CUT_EPS:
                nev = _saturated(S, EV, nev, j, 3, X[X4.X_THRUST_SP], got)
        nev = physics_step(S, P, thrust, t0, t1, t2, dt, EV, nev, j)
        _sense(S, SN, SP, RNG, BUF, BI, j, rate)
    _estimate(S, SN, SP, RNG)
    return nev


@njit
def switch_setpoint(R, X, P):
    """The setpoint that arrived in this period takes over (R_SW_*): it becomes the held one
    (R_WD0, R_THRUST_CMD) and PX4's rate-loop input; the switch is consumed (R_SW_SUB = 0)."""
    for k in range(3):
        R[R_WD0 + k] = R[R_SW_WD + k]
        X[X4.X_RATE_SP + k] = R[R_SW_WD + k]
    R[R_THRUST_CMD] = R[R_SW_THRUST]
    X[X4.X_THRUST_SP] = R[R_SW_THRUST] / P[P_THRUST_MAX]
    R[R_SW_SUB] = 0.0


SOURCES = (X4, AF)
"""Other modules compiled into these kernels (sitl_plant.px4 and what it compiles in): the
kernels' on-disk caches depend on their source too (mission.jit.stamp_dependencies)."""
for _fn in (period, physics_step, rate_torque):
    stamp_dependencies(_fn, SOURCES)


# ---------------------------------------------------------------------------------------------
# the /truth record (docs/LOG.md), packed once for the plant core and the fused in-process loop

@njit
def pack_truth(S, W, o):
    """Write the /truth quantities of the state S into W[o:o + TRUTH_SIZE] (TR_ layout)."""
    for i in range(13):                       # position, velocity, quaternion, body rates
        W[o + TR_POS + i] = S[S_POS + i]
    for i in range(3):
        W[o + TR_TIP + i] = S[S_TIP + i]
        W[o + TR_TIP_VEL + i] = S[S_TIP_VEL + i]
        W[o + TR_F_NED + i] = S[S_F_NED + i]
        W[o + TR_NORMAL + i] = S[S_NORMAL + i]
        W[o + TR_F_BODY + i] = S[S_F_BODY + i]
        W[o + TR_F_GROUND + i] = S[S_F_GROUND + i]
    for i in range(4):
        W[o + TR_SAT + i] = S[S_SAT_STEPS + i]
    W[o + TR_H] = S[S_H]
    W[o + TR_IN_CONTACT] = S[S_IN_CONTACT]
    W[o + TR_COLLISION] = S[S_COLLISION]


def truth_record(t_us: int, v) -> dict:
    """The /truth record of docs/LOG.md at t_us from a packed row v (a list, TR_ layout)."""
    return {
        "t_s": t_us * 1e-6,
        "position_ned_m": v[TR_POS:TR_POS + 3],
        "velocity_ned_m_s": v[TR_VEL:TR_VEL + 3],
        "quaternion_wxyz": v[TR_QUAT:TR_QUAT + 4],
        "body_rates_frd_rad_s": v[TR_OMEGA:TR_OMEGA + 3],
        "tool_tip_ned_m": v[TR_TIP:TR_TIP + 3],
        "tool_tip_velocity_ned_m_s": v[TR_TIP_VEL:TR_TIP_VEL + 3],
        "contact_force_ned_n": v[TR_F_NED:TR_F_NED + 3],
        "h_m": v[TR_H],
        "surface_normal_ned": v[TR_NORMAL:TR_NORMAL + 3],
        "in_contact": v[TR_IN_CONTACT] != 0.0,
        "collision": v[TR_COLLISION] != 0.0,
        "body_contact_force_ned_n": v[TR_F_BODY:TR_F_BODY + 3],
        "ground_force_ned_n": v[TR_F_GROUND:TR_F_GROUND + 3],
        "saturated_steps": [int(x) for x in v[TR_SAT:TR_SAT + 4]],
    }
