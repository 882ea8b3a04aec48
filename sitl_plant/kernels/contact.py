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

from aerotool.mission.jit import njit

from .state import NEAR_MARGIN_M, SURFACE_PLANE, SURFACE_SPHERE

__all__ = ["surface_h_n", "rotation", "wrench", "wrench6", "substep_bounds"]


@njit
def surface_h_n(P, y0, y1, y2):
    """The signed distance h (m, > 0 on the free side) of the point y (NED m) to the work surface
    and the surface normal there (grad h): plane, sphere or cylinder (P.surface_kind)."""
    kind = P.surface_kind
    if kind == SURFACE_PLANE:
        n0 = P.surface[0]
        n1 = P.surface[1]
        n2 = P.surface[2]
        return n0 * y0 + n1 * y1 + n2 * y2 - P.surface[3], n0, n1, n2
    if kind == SURFACE_SPHERE:
        p0 = y0 - P.surface[0]
        p1 = y1 - P.surface[1]
        p2 = y2 - P.surface[2]
        rho = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
        if rho < 1e-12:
            return -P.surface[3], 0.0, 0.0, -1.0
        return rho - P.surface[3], p0 / rho, p1 / rho, p2 / rho
    p0 = y0 - P.surface[0]
    p1 = y1 - P.surface[1]
    rho = math.sqrt(p0 * p0 + p1 * p1)
    if rho < 1e-12:
        return -P.surface[3], 1.0, 0.0, 0.0
    return rho - P.surface[3], p0 / rho, p1 / rho, 0.0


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
        N = -P.tool_contact[0] * hh - P.tool_contact[1] * vn
        if N > 0.0:
            fx = N * n0
            fy = N * n1
            fz = N * n2
            MU = P.tool_contact[2]
            if MU > 0.0:
                sx = ydx - vn * n0
                sy = ydy - vn * n1
                sz = ydz - vn * n2
                slip = math.sqrt(sx * sx + sy * sy + sz * sz)
                VST = P.tool_contact[3]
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
    plus it; with info also added to S's tool force, and S.contact_torque_frd_nm set to the
    torque so far."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    Fx, Fy, Fz, Tx, Ty, Tz = F
    N = P.ground_contact[0] * tipz + P.ground_contact[1] * ydz
    if N > 0.0:
        gx = gy = 0.0
        MUG = P.ground_contact[2]
        if MUG > 0.0:
            slip = math.sqrt(ydx * ydx + ydy * ydy)
            VSTG = P.ground_contact[3]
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
            S.contact_force_ned_n[0] += gx
            S.contact_force_ned_n[1] += gy
            S.contact_force_ned_n[2] += gz
            S.contact_force_frd_n[0] += bx
            S.contact_force_frd_n[1] += by
            S.contact_force_frd_n[2] += bz
            S.contact_torque_frd_nm[0] = Tx
            S.contact_torque_frd_nm[1] = Ty
            S.contact_torque_frd_nm[2] = Tz
    return Fx, Fy, Fz, Tx, Ty, Tz


@njit
def _body_surface(P, S, info, px, py, pz, vx, vy, vz, wx, wy, wz, r, F):
    """The work surface on the body: the four arm ends and the centre of mass, each a point
    contact with the surface's constants; F plus their wrench (with info:
    S.body_contact_force_ned_n, and their largest normal force and least slip for the substep
    rule)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    Fx, Fy, Fz, Tx, Ty, Tz = F
    owx = r00 * wx + r01 * wy + r02 * wz
    owy = r10 * wx + r11 * wy + r12 * wz
    owz = r20 * wx + r21 * wy + r22 * wz
    KS = P.tool_contact[0]
    CS = P.tool_contact[1]
    MUS = P.tool_contact[2]
    VSTS = P.tool_contact[3]
    FBx = FBy = FBz = TWx = TWy = TWz = 0.0
    nb_max = 0.0
    slip_b = math.inf
    for i in range(5):
        if i < 4:
            bx = P.points_frd_m[12 + 3 * i]
            by = P.points_frd_m[13 + 3 * i]
            bz = P.points_frd_m[14 + 3 * i]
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
        S.body_contact_force_ned_n[0] = FBx
        S.body_contact_force_ned_n[1] = FBy
        S.body_contact_force_ned_n[2] = FBz
        S.body_n_max_n = nb_max
        S.body_slip_min_m_s = slip_b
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
    SXY = P.sxy_m
    if pz > -P.ground_reach_m:
        e = SXY * ((r20 if r20 > 0.0 else -r20) + (r21 if r21 > 0.0 else -r21))
        arm_low = pz + e > 0.0
        if arm_low or pz + P.landing_gear_m * r22 + e > 0.0:
            owx = r00 * wx + r01 * wy + r02 * wz
            owy = r10 * wx + r11 * wy + r12 * wz
            owz = r20 * wx + r21 * wy + r22 * wz
            TWx = TWy = TWz = 0.0
            KG = P.ground_contact[0]
            CG = P.ground_contact[1]
            MUG = P.ground_contact[2]
            VSTG = P.ground_contact[3]
            npts = 8 if arm_low else 4
            for i in range(npts):
                bx = P.points_frd_m[3 * i]
                by = P.points_frd_m[3 * i + 1]
                bz = P.points_frd_m[3 * i + 2]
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
    d0 = P.tip_offset_frd_m[0]
    d1 = P.tip_offset_frd_m[1]
    d2 = P.tip_offset_frd_m[2]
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
            S.tip_ned_m[0] = tipx
            S.tip_ned_m[1] = tipy
            S.tip_ned_m[2] = tipz
            S.tip_vel_ned_m_s[0] = ydx
            S.tip_vel_ned_m_s[1] = ydy
            S.tip_vel_ned_m_s[2] = ydz
            S.h_m = hh
            S.normal_ned[0] = n0
            S.normal_ned[1] = n1
            S.normal_ned[2] = n2
            S.contact_force_ned_n[0] = fx
            S.contact_force_ned_n[1] = fy
            S.contact_force_ned_n[2] = fz
            S.contact_force_frd_n[0] = bx
            S.contact_force_frd_n[1] = by
            S.contact_force_frd_n[2] = bz
            S.contact_torque_frd_nm[0] = Tx
            S.contact_torque_frd_nm[1] = Ty
            S.contact_torque_frd_nm[2] = Tz
            S.ground_force_ned_n[0] = N        # scratch: tool N and slip (read by derive)
            S.ground_force_ned_n[1] = slip
    F = (Fx, Fy, Fz, Tx, Ty, Tz)
    if tipz > 0.0:
        F = _tool_ground(P, S, info, tipz, ydx, ydy, ydz, r, d0, d1, d2, F)
    if info:
        fb = S.body_contact_force_ned_n
        fb[0] = fb[1] = fb[2] = 0.0
        S.body_n_max_n = 0.0
        S.body_slip_min_m_s = math.inf
    ARM = P.arm_radius_m
    # every body point lies within arm_radius of the centre of mass, and h is 1-Lipschitz, so
    # nothing of the body can touch the surface when h there >= ARM
    if hh < P.tip_reach_m + ARM and surface_h_n(P, px, py, pz)[0] < ARM:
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
        kt = P.tool_contact[0]
        ct = P.tool_contact[1]
        mut = P.tool_contact[2]
        vst = P.tool_contact[3]
        vn = n0 * ydx + n1 * ydy + n2 * ydz
        app = -vn if vn < 0.0 else 0.0
        n_est = kt * ((-h if h < 0.0 else 0.0) + app * horizon_s) + ct * app
        if N > n_est:
            n_est = N
        mob = P.mobility_tool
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
        kg = P.ground_contact[0]
        cg = P.ground_contact[1]
        mug = P.ground_contact[2]
        vstg = P.ground_contact[3]
        down = ydz if ydz > 0.0 else 0.0
        n_est = kg * ((tipz if tipz > 0.0 else 0.0) + down * horizon_s) + cg * down
        mob = P.mobility_tool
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
    arm = P.arm_radius_m
    body_margin = 2.0 * (speed + rate * arm) * horizon_s + NEAR_MARGIN_M
    hc = h - P.tip_reach_m          # a lower bound of h at the centre of mass
    if hc < arm + body_margin:
        hc, b0, b1, b2 = surface_h_n(P, px, py, pz)
        if hc < arm + body_margin:
            near = True
            kt = P.tool_contact[0]
            ct = P.tool_contact[1]
            mut = P.tool_contact[2]
            vst = P.tool_contact[3]
            vnb = b0 * vx + b1 * vy + b2 * vz
            app = (-vnb if vnb < 0.0 else 0.0) + rate * arm
            n_est = kt * ((arm - hc if hc < arm else 0.0) + app * horizon_s) + ct * app
            if S.body_n_max_n > n_est:
                n_est = S.body_n_max_n
            mob = 5.0 / P.mass_kg + P.lever_all
            slip_b = S.body_slip_min_m_s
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
    reach = P.ground_reach_m
    if pz > -(reach + 2.0 * (speed + rate * reach) * horizon_s + NEAR_MARGIN_M):
        near = True
        kg = P.ground_contact[0]
        cg = P.ground_contact[1]
        mug = P.ground_contact[2]
        vstg = P.ground_contact[3]
        sxy = P.sxy_m
        B = sxy * r20
        C = sxy * r21
        A = pz + P.landing_gear_m * r22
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
            mob = count / P.mass_kg + (P.lever_all if arms else P.lever_feet)
            vs = slip_min - mug * n_est * horizon_s * mob
            cf = mug * n_est / (vs if vs > vstg else vstg)
            gam += ((cf if cf > cg else cg) + mug * cg) * mob
            om2 += kg * mob
    return near, gam, om2, feet, arm_or_body_on_ground


@njit
def substep_bounds(S, P, horizon_s, N, slip, n_max, slip_min, speed, rate, r20, r21, r22):
    """The substep rule's bounds at the state in S (its tip, h, n and body quantities as
    `wrench` left them; N, slip: the tool's normal force and slip; n_max, slip_min: the ground
    points'; speed, rate: |xdot|, |omega|) into S.near, S.gamma_bound, S.omega2_bound and
    S.horizon_s. Returns (feet on the ground, an arm end or the CoM on the ground, hc: h at the
    centre of mass or a lower bound of it)."""
    h = S.h_m
    ydx = S.tip_vel_ned_m_s[0]
    ydy = S.tip_vel_ned_m_s[1]
    ydz = S.tip_vel_ned_m_s[2]
    tip_speed = math.sqrt(ydx * ydx + ydy * ydy + ydz * ydz)
    near, gam, om2 = _tool_bound(P, h, S.normal_ned[0], S.normal_ned[1], S.normal_ned[2], ydx, ydy,
                                 ydz, tip_speed, N, slip, horizon_s)
    near, gam, om2 = _tip_ground_bound(P, S.tip_ned_m[2], ydx, ydy, ydz, tip_speed, horizon_s,
                                       near, gam, om2)
    near, gam, om2, hc = _body_bound(P, S, h, S.pos[0], S.pos[1], S.pos[2], S.vel[0],
                                     S.vel[1], S.vel[2], speed, rate, horizon_s, near,
                                     gam, om2)
    near, gam, om2, feet, arm_or_body_on_ground = _ground_bound(
        P, S.pos[2], S.vel[2], speed, rate, r20, r21, r22, n_max, slip_min, horizon_s,
        near, gam, om2)
    S.near = near
    S.gamma_bound = gam
    S.omega2_bound = om2
    S.horizon_s = horizon_s
    return feet, arm_or_body_on_ground, hc
