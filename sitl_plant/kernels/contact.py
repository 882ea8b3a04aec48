"""Contact: the tool tip against the work surface and the ground, the body against both.

Each contact point is a spring-damper along the surface normal with regularised Coulomb
friction (DEVNOTES "The physics model", "Body and tool contact points"): the tool tip against
the work surface (`_tool_surface`) and the ground (`_tool_ground`), the four arm ends and the
centre of mass against the work surface (`_body_surface`), the four feet and arm ends against
the ground (`_ground_points`); `wrench` sums them at a state, `wrench6` at an RK4 stage. The
substep rule's bounds (how stiff and how damped the contacts present or reachable within the
step are) are `substep_bounds`. World NED, body FRD, N, N m, m, m/s.
"""

from __future__ import annotations

import math

from mission.jit import njit

from .state import (NEAR_MARGIN_M, P_ARM_RADIUS, P_GROUND, P_GROUND_REACH, P_LEVER_ALL,
                    P_LEVER_FEET, P_LG, P_MASS, P_MOB_TOOL, P_PTS, P_SURF, P_SURF_KIND, P_SXY,
                    P_TIP_OFFSET, P_TIP_REACH, P_TOOL, S_BODY_N, S_BODY_SLIP, S_F_BODY,
                    S_F_FRD, S_F_GROUND, S_F_NED, S_GAMMA_BOUND, S_H, S_HORIZON, S_NEAR,
                    S_NORMAL, S_OMEGA2_BOUND, S_POS, S_TAU_C, S_TIP, S_TIP_VEL, S_VEL)

__all__ = ["surface_h_n", "rotation", "wrench", "wrench6", "substep_bounds"]


@njit
def surface_h_n(P, y0, y1, y2):
    """The signed distance h (m, > 0 on the free side) of the point y (NED m) to the work surface
    and the surface normal there (grad h): plane, sphere or cylinder (P_SURF_KIND)."""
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
def rotation(qw, qx, qy, qz):
    """R (body FRD -> NED) of the unit quaternion (w, x, y, z), row by row (r00, r01, ... r22)."""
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
    return (1.0 - (yy + zz), xy - wzq, xz + wyq,
            xy + wzq, 1.0 - (xx + zz), yz - wxq,
            xz - wyq, yz + wxq, 1.0 - (xx + yy))


@njit
def _tool_surface(P, hh, n0, n1, n2, ydx, ydy, ydz, r, d0, d1, d2):
    """The work surface on the tool tip at penetration -hh along n with tip velocity ydot:
    (N, slip, f NED N, R^T f FRD N, d x R^T f FRD N m); zeros out of contact (N <= 0)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    N = fx = fy = fz = bx = by = bz = slip = 0.0
    Tx = Ty = Tz = 0.0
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
            Tx = d1 * bz - d2 * by
            Ty = d2 * bx - d0 * bz
            Tz = d0 * by - d1 * bx
        else:
            N = 0.0
    return N, slip, fx, fy, fz, bx, by, bz, Tx, Ty, Tz


@njit
def _tool_ground(P, S, info, tipz, ydx, ydy, ydz, r, d0, d1, d2, F):
    """The ground (z = 0) on the tool tip at depth tipz > 0, a ground point like the feet; its
    force is part of the tool's contact force (the F/T sensor feels it): F (the wrench so far)
    plus it; with info also added to S's tool force, and S_TAU_C set to the torque so far."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    Fx, Fy, Fz, Tx, Ty, Tz = F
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
    return Fx, Fy, Fz, Tx, Ty, Tz


@njit
def _body_surface(P, S, info, px, py, pz, vx, vy, vz, wx, wy, wz, r, F):
    """The work surface on the body: the four arm ends and the centre of mass, each a point
    contact with the surface's constants; F plus their wrench (with info: S_F_BODY, and their
    largest normal force and least slip for the substep rule)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    Fx, Fy, Fz, Tx, Ty, Tz = F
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
        hp, m0, m1, m2 = surface_h_n(P, px + ax, py + ay, pz + az)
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
    return Fx, Fy, Fz, Tx, Ty, Tz


@njit
def _ground_points(P, info, px, py, pz, vx, vy, vz, wx, wy, wz, r, F):
    """The ground (z = 0) on the four feet (and the four arm ends when one is low enough to
    touch): F plus their wrench, their largest normal force and their least slip (with info:
    at most the horizontal speed)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    Fx, Fy, Fz, Tx, Ty, Tz = F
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
    return Fx, Fy, Fz, Tx, Ty, Tz, n_max, slip_min


@njit
def wrench(P, px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, S, info):
    """The contact wrench on the body at a state: tool tip against the surface (spring-damper,
    regularised Coulomb friction) + the ground points: (Fx, Fy, Fz) world NED N, (Tx, Ty, Tz)
    about the CoM, body FRD N m. With info True it also stores the tool quantities (tip, h, n,
    forces) in S and returns, besides the wrench, the rotation and the ground-point maxima:
    (Fx, Fy, Fz, Tx, Ty, Tz, r20, r21, r22, r00, r01, r02, r10, r11, r12, n_max, slip_min)."""
    r = rotation(qw, qx, qy, qz)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    d0 = P[P_TIP_OFFSET]
    d1 = P[P_TIP_OFFSET + 1]
    d2 = P[P_TIP_OFFSET + 2]
    Fx = Fy = Fz = Tx = Ty = Tz = 0.0
    tipx = px + r00 * d0 + r01 * d1 + r02 * d2
    tipy = py + r10 * d0 + r11 * d1 + r12 * d2
    tipz = pz + r20 * d0 + r21 * d1 + r22 * d2
    hh, n0, n1, n2 = surface_h_n(P, tipx, tipy, tipz)
    ydx = ydy = ydz = 0.0
    if hh < 0.0 or info or tipz > 0.0:       # the tip's velocity ydot = xdot + R (omega x d)
        ox = wy * d2 - wz * d1
        oy = wz * d0 - wx * d2
        oz = wx * d1 - wy * d0
        ydx = vx + r00 * ox + r01 * oy + r02 * oz
        ydy = vy + r10 * ox + r11 * oy + r12 * oz
        ydz = vz + r20 * ox + r21 * oy + r22 * oz
    if hh < 0.0 or info:
        N, slip, fx, fy, fz, bx, by, bz, Tx, Ty, Tz = _tool_surface(
            P, hh, n0, n1, n2, ydx, ydy, ydz, r, d0, d1, d2)
        if N > 0.0:
            Fx = fx
            Fy = fy
            Fz = fz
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
            S[S_F_GROUND] = N        # scratch: tool N and slip (read by derive)
            S[S_F_GROUND + 1] = slip
    F = (Fx, Fy, Fz, Tx, Ty, Tz)
    if tipz > 0.0:
        F = _tool_ground(P, S, info, tipz, ydx, ydy, ydz, r, d0, d1, d2, F)
    if info:
        S[S_F_BODY] = S[S_F_BODY + 1] = S[S_F_BODY + 2] = 0.0
        S[S_BODY_N] = 0.0
        S[S_BODY_SLIP] = math.inf
    ARM = P[P_ARM_RADIUS]
    # every body point lies within arm_radius of the centre of mass, and h is 1-Lipschitz, so
    # nothing of the body can touch the surface when h there >= ARM
    if hh < P[P_TIP_REACH] + ARM and surface_h_n(P, px, py, pz)[0] < ARM:
        F = _body_surface(P, S, info, px, py, pz, vx, vy, vz, wx, wy, wz, r, F)
    Fx, Fy, Fz, Tx, Ty, Tz, n_max, slip_min = _ground_points(P, info, px, py, pz, vx, vy, vz,
                                                             wx, wy, wz, r, F)
    return (Fx, Fy, Fz, Tx, Ty, Tz, r20, r21, r22, r00, r01, r02, r10, r11, r12, n_max,
            slip_min)


@njit
def wrench6(P, y, S):
    """The contact wrench (world force, body torque) at the RK4 state y (13 values)."""
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = y
    r = wrench(P, px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, S, False)
    return r[0], r[1], r[2], r[3], r[4], r[5]


# ---------------------------------------------------------------------------------------------
# the substep rule's bounds: for each contact present or reachable within the coming step, its
# damping rate gamma and stiffness omega_n^2 over the point's mobility (DEVNOTES "The physics
# model", Integration); the normal force predicted for an impact within the step included

@njit
def _tool_bound(P, h, n0, n1, n2, ydx, ydy, ydz, tip_speed, N, slip, horizon_s):
    """The tool tip near the work surface: (near, gamma, omega_n^2); (False, 0, 0) when it
    cannot reach it within horizon_s."""
    gam = om2 = 0.0
    near = False
    if h < 2.0 * tip_speed * horizon_s + NEAR_MARGIN_M:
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
    return near, gam, om2


@njit
def _tip_ground_bound(P, tipz, ydx, ydy, ydz, tip_speed, horizon_s, near, gam, om2):
    """The tool tip near the ground (a ground point with the tool's mobility): the bounds so far
    plus its."""
    if tipz > -(2.0 * tip_speed * horizon_s + NEAR_MARGIN_M):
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
    return near, gam, om2


@njit
def _body_bound(P, S, h, px, py, pz, vx, vy, vz, speed, rate, horizon_s, near, gam, om2):
    """The body's contact points (arm ends, centre of mass) near the work surface: the bounds so
    far plus theirs, and hc, h at the centre of mass (or a lower bound of it, h at the tip minus
    the tip's reach, when that is clear of the body's reach)."""
    arm = P[P_ARM_RADIUS]
    body_margin = 2.0 * (speed + rate * arm) * horizon_s + NEAR_MARGIN_M
    hc = h - P[P_TIP_REACH]          # a lower bound of h at the centre of mass
    if hc < arm + body_margin:
        hc, b0, b1, b2 = surface_h_n(P, px, py, pz)
        if hc < arm + body_margin:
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
    return near, gam, om2, hc


@njit
def _ground_bound(P, pz, vz, speed, rate, r20, r21, r22, n_max, slip_min, horizon_s, near, gam,
                  om2):
    """The feet and arm ends near the ground: the bounds so far plus theirs, the number of feet
    on the ground and whether an arm end or the centre of mass touches it (n_max, slip_min: the
    ground points' largest normal force and least slip at the state)."""
    feet = 0
    arm_or_body_on_ground = pz > 0.0
    reach = P[P_GROUND_REACH]
    if pz > -(reach + 2.0 * (speed + rate * reach) * horizon_s + NEAR_MARGIN_M):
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
        thr = -(travel + NEAR_MARGIN_M)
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
            n_est = kg * ((zmax if zmax > 0.0 else 0.0) + travel) + cg * down
            if n_max > n_est:
                n_est = n_max
            mob = count / P[P_MASS] + (P[P_LEVER_ALL] if arms else P[P_LEVER_FEET])
            vs = slip_min - mug * n_est * horizon_s * mob
            cf = mug * n_est / (vs if vs > vstg else vstg)
            gam += ((cf if cf > cg else cg) + mug * cg) * mob
            om2 += kg * mob
    return near, gam, om2, feet, arm_or_body_on_ground


@njit
def substep_bounds(S, P, horizon_s, N, slip, n_max, slip_min, speed, rate, r20, r21, r22):
    """The substep rule's bounds at the state in S (its tip, h, n and body quantities as
    `wrench` left them; N, slip: the tool's normal force and slip; n_max, slip_min: the ground
    points'; speed, rate: |xdot|, |omega|) into S_NEAR, S_GAMMA_BOUND, S_OMEGA2_BOUND and
    S_HORIZON. Returns (feet on the ground, an arm end or the CoM on the ground, hc: h at the
    centre of mass or a lower bound of it)."""
    h = S[S_H]
    ydx = S[S_TIP_VEL]
    ydy = S[S_TIP_VEL + 1]
    ydz = S[S_TIP_VEL + 2]
    tip_speed = math.sqrt(ydx * ydx + ydy * ydy + ydz * ydz)
    near, gam, om2 = _tool_bound(P, h, S[S_NORMAL], S[S_NORMAL + 1], S[S_NORMAL + 2], ydx, ydy,
                                 ydz, tip_speed, N, slip, horizon_s)
    near, gam, om2 = _tip_ground_bound(P, S[S_TIP + 2], ydx, ydy, ydz, tip_speed, horizon_s,
                                       near, gam, om2)
    near, gam, om2, hc = _body_bound(P, S, h, S[S_POS], S[S_POS + 1], S[S_POS + 2], S[S_VEL],
                                     S[S_VEL + 1], S[S_VEL + 2], speed, rate, horizon_s, near,
                                     gam, om2)
    near, gam, om2, feet, arm_or_body_on_ground = _ground_bound(
        P, S[S_POS + 2], S[S_VEL + 2], speed, rate, r20, r21, r22, n_max, slip_min, horizon_s,
        near, gam, om2)
    S[S_NEAR] = 1.0 if near else 0.0
    S[S_GAMMA_BOUND] = gam
    S[S_OMEGA2_BOUND] = om2
    S[S_HORIZON] = horizon_s
    return feet, arm_or_body_on_ground, hc
