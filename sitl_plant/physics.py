"""The plant's physics: quadrotor rigid body + rigid tool + surface contact + ground + actuators.

Pure core (no I/O, no clock, no randomness): state in, state out. This is the plant's hot path, so
everything per step is plain Python floats in locals and tuples (PERFORMANCE.md rule 1); the
integrator and the contact model are closures over the mission's constants.

Conventions (THEORY.md 0): world NED (e3 = down, gravity +m g e3), body FRD, quaternion
q = (w, x, y, z) rotating body -> world (R = R(q)), thrust force -lambda R e3 (lambda >= 0 pushes
up when level), Rdot = R S(omega), omega the body rates (FRD, rad/s).

Equations of motion (THEORY.md eqs (1)-(2)):

    m xddot = -lambda R e3 + m g e3 + f_e + f_ground + f_ext          (world NED, N)
    J omegadot + omega x J omega = tau + tau_c + tau_ground            (body FRD, N m), J = diag
    qdot = 1/2 q (x) (0, omega)

Tool tip y = x + R d (d = tool.tip_offset_frd_m), ydot = xdot + R (omega x d).

Contact of the tool tip with the work surface (signed distance h, unit normal n = grad h toward the
free side, from `mission.surfaces`): penetration delta = -h when h < 0; normal force
N = max(0, K delta - c (n . ydot)) (it never pulls); regularised Coulomb friction with slip
v_t = ydot - (n . ydot) n, f_t = -mu N v_t / max(|v_t|, v_stick) (so |f_t| <= mu N always);
f_e = N n + f_t acts on the rigid body at the tip: tau_c = d x R^T f_e (point contact, tau_e = 0).

Ground plane D = 0 (NED z = 0, free side z < 0): eight contact points, the four landing-gear feet
at body (+-a/sqrt2, +-a/sqrt2, +landing_gear_height_m) and the four arm ends at body
(+-a/sqrt2, +-a/sqrt2, 0) (a = arm_radius_m; the arm ends only touch when the vehicle is tipped or
upside down, which is a collision). Each point is a spring-damper along -e3 with regularised
Coulomb friction ([ground] section), like the tool contact.

Actuators: the commanded thrust is clamped to [0, max_thrust_n] and each torque component to
+-max_torque_nm; a first-order lag (motor_time_constant_s, 0 = ideal) is applied exactly per step
(x <- c + (x - c) exp(-dt/tau)) and the lagged value is held over the step.

Integration: classical RK4 on (x, xdot, q, omega), the quaternion renormalised after each substep.
Substepping (automatic, for stiff contact): each step is split into n equal substeps, n chosen
from the contacts present or imminent (reachable within the step) at its start, so that every
substep h has h * gamma <= 2.5 and h * omega_n <= 0.5. gamma bounds the contact damping rates,
c_i * mobility, with c_i = max(c, mu N / max(v_slip, v_stick)) + mu c bounding the slope of the
contact force in the point's velocity (N includes the force predicted for an impact within the
step) and the mobility the largest eigenvalue of the point's inverse mass, bounded by
count / m + lambda_max(J^-1/2 sum_i (|r_i|^2 I - r_i r_i^T) J^-1/2) for points r_i in the body;
omega_n^2 = K * mobility. RK4 is stable to 2.78 on the negative real axis, so every contact mode
stays stable and non-oscillating. Defaults (wall 3000 N/m, 20 N s/m, mu 0.2; ground 4 x 3000 N/m,
60 N s/m, mu 0.8): one substep per 1 ms step while pushing the wall with up to about 15 N and while
sitting on the ground; an impact or touch-down takes more for the few milliseconds its predicted
force is large (capped at 256). Far from any contact the stages skip the contact model entirely
(the free-flight fast path); `substeps` reports what the last step used.
"""

from __future__ import annotations

import math

from mission.model import G_M_S2
from mission.surfaces import make_surface

__all__ = ["Physics", "LANDED_SPEED_M_S", "LANDED_RATE_RAD_S"]

LANDED_SPEED_M_S = 0.1
"""`landed` needs |xdot| below this, m/s."""
LANDED_RATE_RAD_S = 0.3
"""`landed` needs |omega| below this, rad/s."""

_GAMMA_H_MAX = 2.5       # h * (damping-rate bound) per substep
_OMEGA_H_MAX = 0.5       # h * (stiffness bound)^(1/2) per substep
_MAX_SUBSTEPS = 256
_NEAR_MARGIN_M = 2e-3    # contact is evaluated in the stages when closer than travel + this


def _sym3_max_eig(a):
    """Largest eigenvalue of a symmetric 3x3 matrix (nested lists), by cyclic Jacobi (init only)."""
    a = [list(map(float, row)) for row in a]
    for _ in range(50):
        off = a[0][1] ** 2 + a[0][2] ** 2 + a[1][2] ** 2
        if off < 1e-30:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            if abs(a[p][q]) < 1e-300:
                continue
            theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q])
            t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
            c = 1.0 / math.sqrt(t * t + 1.0)
            sn = t * c
            for k in range(3):          # columns p, q
                akp, akq = a[k][p], a[k][q]
                a[k][p], a[k][q] = c * akp - sn * akq, sn * akp + c * akq
            for k in range(3):          # rows p, q
                apk, aqk = a[p][k], a[q][k]
                a[p][k], a[q][k] = c * apk - sn * aqk, sn * apk + c * aqk
    return max(a[0][0], a[1][1], a[2][2])


def _lever_bound(points, inertia):
    """lambda_max(J^-1/2 sum_i (|b_i|^2 I - b_i b_i^T) J^-1/2): the angular part of the contact
    mobility of a set of body points b_i (FRD m), 1/(kg m^2) * m^2."""
    s = [[0.0] * 3 for _ in range(3)]
    for b in points:
        bb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2]
        for i in range(3):
            for j in range(3):
                s[i][j] += (bb if i == j else 0.0) - b[i] * b[j]
    r = [1.0 / math.sqrt(j) for j in inertia]
    return _sym3_max_eig([[s[i][j] * r[i] * r[j] for j in range(3)] for i in range(3)])


def _make_kernels(mass_kg, inertia, d, surface_h_n, tool, ground, feet, arms):
    """Closures for the contact wrench and one RK4 substep, every constant bound as a cell.

    tool = (K, c, mu, v_stick) of the work surface; ground = (K, c, mu, v_stick) per ground point;
    feet, arms: body FRD offsets (m) of the four feet and the four arm ends.

    `wrench(px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, info=None)`
        -> (Fx, Fy, Fz, Tx, Ty, Tz): the total contact force on the body (tool tip + ground),
        world NED N, and its torque about the centre of mass, body FRD N m. With `info` a list, it
        also appends: the tool tuple (tip[3], tip_vel[3], h, n[3], N, f_e[3], R^T f_e[3],
        tau_c[3], slip), the rotation tuple (r00 .. r22, row-major), then (i, z, N, slip) for
        every ground point i (0-3 feet, 4-7 arm ends) below z = 0.
    `rk4(state, h, lam, tx, ty, tz, ex, ey, ez, F0, near)` -> the state after one RK4 substep of
        h s, quaternion renormalised; state = (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz);
        lam thrust N, (tx, ty, tz) body torque N m, (ex, ey, ez) external force world N, F0 the
        contact wrench at `state`; with near False the later stages assume no contact.
    """
    inv_m = 1.0 / float(mass_kg)
    g = G_M_S2
    jx, jy, jz = (float(c) for c in inertia)
    ijx, ijy, ijz = 1.0 / jx, 1.0 / jy, 1.0 / jz
    cx_ = jz - jy   # (omega x J omega)_x = (Jz - Jy) wy wz, and cyclic
    cy_ = jx - jz
    cz_ = jy - jx
    d0, d1, d2 = (float(c) for c in d)
    h_n = surface_h_n
    # a plane's h is inlined (n . y - c, the same formula as mission.surfaces.Plane.h_n)
    plane = getattr(h_n, "__self__", None)
    pn0 = pn1 = pn2 = pc = 0.0
    if type(plane).__name__ == "Plane" and getattr(plane, "kind", "") == "plane":
        pn0, pn1, pn2 = (float(c) for c in plane.n)
        pc = float(plane.c)
        for y in ((0.0, 0.0, 0.0), (1.3, -2.1, -0.7), (-4.0, 0.5, 3.0)):   # same as h_n?
            want = h_n(*y)
            got = (pn0 * y[0] + pn1 * y[1] + pn2 * y[2] - pc, pn0, pn1, pn2)
            if any(abs(a - b) > 1e-12 * (1.0 + abs(a)) for a, b in zip(want, got)):
                plane = None
                break
    else:
        plane = None
    K, C, MU, VST = (float(c) for c in tool)
    KG, CG, MUG, VSTG = (float(c) for c in ground)
    pts_feet = tuple((i, float(b[0]), float(b[1]), float(b[2])) for i, b in enumerate(feet))
    pts_all = pts_feet + tuple((i + 4, float(b[0]), float(b[1]), float(b[2]))
                               for i, b in enumerate(arms))
    SXY = max(abs(float(b[0])) for b in feet)      # feet and arm ends at (+-SXY, +-SXY, .)
    LG = max(float(b[2]) for b in feet)
    reach = math.sqrt(2.0 * SXY * SXY + LG * LG)
    sqrt = math.sqrt

    def wrench(px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, info=None):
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
        Fx = Fy = Fz = Tx = Ty = Tz = 0.0
        # ---- tool tip against the work surface
        tipx = px + r00 * d0 + r01 * d1 + r02 * d2
        tipy = py + r10 * d0 + r11 * d1 + r12 * d2
        tipz = pz + r20 * d0 + r21 * d1 + r22 * d2
        if plane is None:
            hh, n0, n1, n2 = h_n(tipx, tipy, tipz)
        else:
            hh = pn0 * tipx + pn1 * tipy + pn2 * tipz - pc
            n0 = pn0
            n1 = pn1
            n2 = pn2
        if hh < 0.0 or info is not None:
            ox = wy * d2 - wz * d1          # omega x d, body
            oy = wz * d0 - wx * d2
            oz = wx * d1 - wy * d0
            ydx = vx + r00 * ox + r01 * oy + r02 * oz
            ydy = vy + r10 * ox + r11 * oy + r12 * oz
            ydz = vz + r20 * ox + r21 * oy + r22 * oz
            N = fx = fy = fz = bx = by = bz = slip = 0.0
            if hh < 0.0:
                vn = n0 * ydx + n1 * ydy + n2 * ydz
                N = -K * hh - C * vn
                if N > 0.0:
                    fx = N * n0
                    fy = N * n1
                    fz = N * n2
                    if MU > 0.0:
                        sx = ydx - vn * n0
                        sy = ydy - vn * n1
                        sz = ydz - vn * n2
                        slip = sqrt(sx * sx + sy * sy + sz * sz)
                        kf = MU * N / (slip if slip > VST else VST)
                        fx -= kf * sx
                        fy -= kf * sy
                        fz -= kf * sz
                    bx = r00 * fx + r10 * fy + r20 * fz   # R^T f_e
                    by = r01 * fx + r11 * fy + r21 * fz
                    bz = r02 * fx + r12 * fy + r22 * fz
                    Fx = fx
                    Fy = fy
                    Fz = fz
                    Tx = d1 * bz - d2 * by               # tau_c = d x R^T f_e
                    Ty = d2 * bx - d0 * bz
                    Tz = d0 * by - d1 * bx
                else:
                    N = 0.0
            if info is not None:
                info.append((tipx, tipy, tipz, ydx, ydy, ydz, hh, n0, n1, n2, N, fx, fy, fz,
                             bx, by, bz, Tx, Ty, Tz, slip))
                info.append((r00, r01, r02, r10, r11, r12, r20, r21, r22))
        # ---- ground contact points, only when one can be below z = 0; torque summed in world
        if pz > -reach:
            e = SXY * ((r20 if r20 > 0.0 else -r20) + (r21 if r21 > 0.0 else -r21))
            arm_low = pz + e > 0.0
            if arm_low or pz + LG * r22 + e > 0.0:
                owx = r00 * wx + r01 * wy + r02 * wz     # omega in world
                owy = r10 * wx + r11 * wy + r12 * wz
                owz = r20 * wx + r21 * wy + r22 * wz
                TWx = TWy = TWz = 0.0
                for i, bx, by, bz in (pts_all if arm_low else pts_feet):
                    az = r20 * bx + r21 * by + r22 * bz      # (R b)_z
                    z = pz + az
                    if z > 0.0:
                        ax = r00 * bx + r01 * by + r02 * bz  # (R b)_x, _y
                        ay = r10 * bx + r11 * by + r12 * bz
                        N = KG * z + CG * (vz + owx * ay - owy * ax)   # along -e3, never pulls
                        if N > 0.0:
                            fx = fy = slip = 0.0
                            if MUG > 0.0:
                                pvx = vx + owy * az - owz * ay
                                pvy = vy + owz * ax - owx * az
                                slip = sqrt(pvx * pvx + pvy * pvy)
                                kf = MUG * N / (slip if slip > VSTG else VSTG)
                                fx = -kf * pvx
                                fy = -kf * pvy
                            Fx += fx
                            Fy += fy
                            Fz -= N
                            TWx -= ay * N + az * fy              # (R b) x (fx, fy, -N)
                            TWy += az * fx + ax * N
                            TWz += ax * fy - ay * fx
                        else:
                            N = slip = 0.0
                        if info is not None:
                            info.append((i, z, N, slip))
                Tx += r00 * TWx + r10 * TWy + r20 * TWz
                Ty += r01 * TWx + r11 * TWy + r21 * TWz
                Tz += r02 * TWx + r12 * TWy + r22 * TWz
        return Fx, Fy, Fz, Tx, Ty, Tz

    def rk4(s, h, lam, tx, ty, tz, ex, ey, ez, F0, near):
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s
        lm = lam * inv_m
        c = lm + lm
        hh = 0.5 * h
        ex *= inv_m
        ey *= inv_m
        ez = ez * inv_m + g - lm
        # -- k1 (contact wrench given)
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
        # -- k2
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
            Fx, Fy, Fz, Tx, Ty, Tz = wrench(px + hh * vx, py + hh * vy, pz + hh * vz,
                                            v2x, v2y, v2z, Qw, Qx, Qy, Qz, Wx, Wy, Wz)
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
        # -- k3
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
            Fx, Fy, Fz, Tx, Ty, Tz = wrench(px + hh * v2x, py + hh * v2y, pz + hh * v2z,
                                            v3x, v3y, v3z, Qw, Qx, Qy, Qz, Wx, Wy, Wz)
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
        # -- k4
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
            Fx, Fy, Fz, Tx, Ty, Tz = wrench(px + h * v3x, py + h * v3y, pz + h * v3z,
                                            v4x, v4y, v4z, Qw, Qx, Qy, Qz, Wx, Wy, Wz)
        a4x = Fx * inv_m + ex - c * (Qx * Qz + Qw * Qy)
        a4y = Fy * inv_m + ey - c * (Qy * Qz - Qw * Qx)
        a4z = Fz * inv_m + ez + c * (Qx * Qx + Qy * Qy)
        # -- combine (the quaternion's k4 inline), renormalise
        h6 = h / 6.0
        qw += h6 * (q1w + 2.0 * (q2w + q3w) - 0.5 * (Qx * Wx + Qy * Wy + Qz * Wz))
        qx += h6 * (q1x + 2.0 * (q2x + q3x) + 0.5 * (Qw * Wx + Qy * Wz - Qz * Wy))
        qy += h6 * (q1y + 2.0 * (q2y + q3y) + 0.5 * (Qw * Wy + Qz * Wx - Qx * Wz))
        qz += h6 * (q1z + 2.0 * (q2z + q3z) + 0.5 * (Qw * Wz + Qx * Wy - Qy * Wx))
        inv = 1.0 / sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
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

    return wrench, rk4


class Physics:
    """Rigid quadrotor + tool + contact + ground + actuators (the module docstring has the model).

    State, plain floats, replaced (not mutated) by every `step`; read them after the step and set
    them with `reset`:
      pos [3] centre of mass, world NED m;  vel [3] NED m/s;
      quat [4] (w, x, y, z) body FRD -> NED, normalised;  omega [3] body FRD rad/s;
      thrust_n: actual collective thrust after clamp and motor lag, N, in [0, max_thrust_n];
      torque_frd_nm [3]: actual control torque after clamp and lag, body FRD N m;
      external_force_ned_n [3]: extra force on the centre of mass (disturbance, wind), world NED
        N; set it (or assign a new list) before `step`; default 0.
    Derived after every step and after `reset` (consistent with the state at that instant):
      tip_ned_m [3], tip_vel_ned_m_s [3]: y = x + R d, ydot = xdot + R (omega x d);
      contact_force_ned_n [3]: f_e, force of the environment ON the tool tip, world NED N;
      contact_force_frd_n [3]: R^T f_e, the same in body FRD (the force sensor's frame), N;
      contact_torque_frd_nm [3]: tau_c = d x R^T f_e, body FRD N m;
      h_m: signed distance of the tip to the surface (> 0 free side), m; normal_ned [3]: grad h;
      in_contact: h_m < 0 (the tip penetrates the compliant surface);
      on_ground: any landing-gear foot touches the ground (z > 0); feet_in_contact: how many;
      landed: >= 3 feet touch and |xdot| < LANDED_SPEED_M_S and |omega| < LANDED_RATE_RAD_S;
      collision: the body sphere (radius arm_radius_m about the CoM) touches the work surface
        (h at the CoM < arm_radius_m), or an arm end or the CoM touches the ground;
      ground_force_ned_n [3]: total force of the ground on the vehicle, world NED N;
      specific_force_frd_m_s2 [3]: R^T (xddot - g e3), what an accelerometer measures (at rest
        on the ground (0, 0, -g));
      substeps: how many RK4 substeps the last step used.
    events: list of (kind, text), appended once when each starts; the owner drains it. Kinds:
      "collision", "hard_landing" (touch-down with vertical speed > hard_landing_speed_m_s),
      "contact" (tool tip touches the surface), "contact_lost".
    """

    def __init__(self, mission):
        self.mission = mission
        v = mission.vehicle
        s = mission.surface
        gr = mission.ground
        self.mass_kg = m = float(v.mass_kg)
        self.inertia_kg_m2 = tuple(float(c) for c in v.inertia_kg_m2)
        self.tip_offset_frd_m = d = tuple(float(c) for c in mission.tool.tip_offset_frd_m)
        self.max_thrust_n = float(v.max_thrust_n)
        self.max_torque_nm = tuple(float(c) for c in v.max_torque_nm)
        self.motor_time_constant_s = float(v.motor_time_constant_s)
        self.arm_radius_m = float(v.arm_radius_m)
        self.landing_gear_height_m = lg = float(v.landing_gear_height_m)
        self.hard_landing_speed_m_s = float(gr.hard_landing_speed_m_s)
        self.dt_s = 1.0 / mission.plant.physics_rate_hz
        self.surface = make_surface(s)
        self._h_n = self.surface.h_n
        a = self.arm_radius_m / math.sqrt(2.0)
        corners = ((a, a), (a, -a), (-a, -a), (-a, a))
        self.feet_frd_m = tuple((cx, cy, lg) for cx, cy in corners)
        self.arm_ends_frd_m = tuple((cx, cy, 0.0) for cx, cy in corners)
        self._sxy = a
        self._ground_reach = math.sqrt(2.0 * a * a + lg * lg)
        self._tool = (float(s.stiffness_n_m), float(s.damping_n_s_m),
                      float(s.friction_coefficient), float(s.stick_velocity_m_s))
        self._ground = (float(gr.stiffness_n_m), float(gr.damping_n_s_m),
                        float(gr.friction_coefficient), float(gr.stick_velocity_m_s))
        # contact mobility bounds (1/kg) for the substep rule (module docstring)
        self._mob_tool = 1.0 / m + _lever_bound([d], self.inertia_kg_m2)
        self._lever_feet = _lever_bound(self.feet_frd_m, self.inertia_kg_m2)
        self._lever_all = _lever_bound(self.feet_frd_m + self.arm_ends_frd_m, self.inertia_kg_m2)
        self._tip_reach = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        self._wrench, self._rk4 = _make_kernels(m, self.inertia_kg_m2, d, self._h_n, self._tool,
                                                self._ground, self.feet_frd_m,
                                                self.arm_ends_frd_m)
        self.ground_rest_z_m = -lg + m * G_M_S2 / (4.0 * self._ground[0])
        """CoM z (NED m) of the vehicle resting level on its four feet with zero thrust."""
        self.external_force_ned_n = [0.0, 0.0, 0.0]
        self.events = []
        p = mission.plant
        half = 0.5 * p.start_yaw_rad
        q0 = (math.cos(half), 0.0, 0.0, math.sin(half))
        if p.start == "ground":
            pos0 = (p.start_position_ned_m[0], p.start_position_ned_m[1], self.ground_rest_z_m)
        else:
            pos0 = p.start_position_ned_m
        self.reset(pos0, q0)

    # ------------------------------------------------------------------ state
    def reset(self, pos, quat, vel=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0)) -> None:
        """Set the state (NED m, wxyz body -> NED, NED m/s, FRD rad/s); actuators to zero.

        The quaternion is normalised, `events` emptied and the derived quantities recomputed;
        the contacts present at the reset state produce no events.
        """
        qw, qx, qy, qz = (float(c) for c in quat)
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not nq > 0.0:
            raise ValueError("reset: the quaternion must be non-zero")
        self.pos = [float(c) for c in pos]
        self.vel = [float(c) for c in vel]
        self.quat = [qw / nq, qx / nq, qy / nq, qz / nq]
        self.omega = [float(c) for c in omega]
        self.thrust_n = 0.0
        self.torque_frd_nm = [0.0, 0.0, 0.0]
        self.events = []
        self.substeps = 1
        self._lag_dt = -1.0
        self._lag_a = 0.0
        self._in_contact = self._on_ground = self._collision = False
        self._derive(self.dt_s, False, 0.0)

    # ------------------------------------------------------------------ step
    def step(self, thrust_cmd_n: float, tau_cmd_frd_nm, dt_s: float) -> None:
        """Advance the state by dt_s seconds (normally 1 / physics_rate_hz).

        thrust_cmd_n: commanded collective thrust lambda, N (clamped to [0, max_thrust_n]);
        tau_cmd_frd_nm: commanded body torque, FRD N m (each clamped to +-max_torque_nm[i]).
        The lagged actuator values are held over the step; RK4 with automatic substeps.
        """
        # ---- actuators: clamp, then the exact first-order lag over dt
        lam = float(thrust_cmd_n)
        lmax = self.max_thrust_n
        lam = 0.0 if lam < 0.0 else (lmax if lam > lmax else lam)
        t0, t1, t2 = tau_cmd_frd_nm
        m0, m1, m2 = self.max_torque_nm
        t0 = -m0 if t0 < -m0 else (m0 if t0 > m0 else float(t0))
        t1 = -m1 if t1 < -m1 else (m1 if t1 > m1 else float(t1))
        t2 = -m2 if t2 < -m2 else (m2 if t2 > m2 else float(t2))
        tc = self.motor_time_constant_s
        if tc > 0.0:
            if dt_s != self._lag_dt:
                self._lag_dt = dt_s
                self._lag_a = math.exp(-dt_s / tc)
            a = self._lag_a
            lam += (self.thrust_n - lam) * a
            tq = self.torque_frd_nm
            t0 += (tq[0] - t0) * a
            t1 += (tq[1] - t1) * a
            t2 += (tq[2] - t2) * a
        self.thrust_n = lam
        self.torque_frd_nm = [t0, t1, t2]
        ex, ey, ez = self.external_force_ned_n
        # ---- integrate
        p, v, q, w = self.pos, self.vel, self.quat, self.omega
        s = (p[0], p[1], p[2], v[0], v[1], v[2], q[0], q[1], q[2], q[3], w[0], w[1], w[2])
        n = 1
        near = self._near or dt_s > self._horizon_s * 1.000001
        if near:
            need = dt_s * self._gamma_bound / _GAMMA_H_MAX
            need2 = dt_s * math.sqrt(self._omega2_bound) / _OMEGA_H_MAX
            if need2 > need:
                need = need2
            if need > 1.0:
                n = _MAX_SUBSTEPS if need >= _MAX_SUBSTEPS else int(math.ceil(need))
        if n == 1:
            s = self._rk4(s, dt_s, lam, t0, t1, t2, ex, ey, ez, self._wrench_now, near)
        else:
            h = dt_s / n
            rk4, wrench = self._rk4, self._wrench
            F0 = self._wrench_now
            for k in range(n):
                if k:
                    F0 = wrench(*s)
                s = rk4(s, h, lam, t0, t1, t2, ex, ey, ez, F0, near)
        self.substeps = n
        vz_before = v[2]
        self.pos = [s[0], s[1], s[2]]
        self.vel = [s[3], s[4], s[5]]
        self.quat = [s[6], s[7], s[8], s[9]]
        self.omega = [s[10], s[11], s[12]]
        self._derive(dt_s, True, vz_before)

    # ------------------------------------------------------------------ derived quantities
    def _derive(self, horizon_s: float, events: bool, vz_before: float) -> None:
        """Contact forces, flags, events, specific force and the substep bounds at the state."""
        px, py, pz = self.pos
        vx, vy, vz = self.vel
        qw, qx, qy, qz = self.quat
        wx, wy, wz = self.omega
        info = []
        Fx, Fy, Fz, Tx, Ty, Tz = self._wrench_now = self._wrench(
            px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, info)
        (tipx, tipy, tipz, ydx, ydy, ydz, h, n0, n1, n2, N, fx, fy, fz, bx, by, bz,
         tcx, tcy, tcz, slip) = info[0]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = info[1]
        self.tip_ned_m = [tipx, tipy, tipz]
        self.tip_vel_ned_m_s = [ydx, ydy, ydz]
        self.h_m = h
        self.normal_ned = [n0, n1, n2]
        self.contact_force_ned_n = [fx, fy, fz]
        self.contact_force_frd_n = [bx, by, bz]
        self.contact_torque_frd_nm = [tcx, tcy, tcz]
        self.ground_force_ned_n = [Fx - fx, Fy - fy, Fz - fz]
        in_contact = h < 0.0

        # ---- the substep bounds and the near flag for the next step
        gam = om2 = 0.0
        near = False
        tip_speed = math.sqrt(ydx * ydx + ydy * ydy + ydz * ydz)
        if h < 2.0 * tip_speed * horizon_s + _NEAR_MARGIN_M:
            # tool: one contact; rate bound c_i * mobility with c_i >= |d f_e / d ydot|
            near = True
            kt, ct, mut, vst = self._tool
            vn = n0 * ydx + n1 * ydy + n2 * ydz
            app = -vn if vn < 0.0 else 0.0
            n_est = kt * ((-h if h < 0.0 else 0.0) + app * horizon_s) + ct * app
            if N > n_est:
                n_est = N
            mob = self._mob_tool
            vs = slip - mut * n_est * horizon_s * mob
            cf = mut * n_est / (vs if vs > vst else vst)
            gam = ((cf if cf > ct else ct) + mut * ct) * mob
            om2 = kt * mob
        feet = 0
        arm_or_body_on_ground = pz > 0.0
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        rate = math.sqrt(wx * wx + wy * wy + wz * wz)
        reach = self._ground_reach
        if pz > -(reach + 2.0 * (speed + rate * reach) * horizon_s + _NEAR_MARGIN_M):
            # ground: the candidate points (below z = 0 or reaching it this step) in parallel
            near = True
            kg, cg, mug, vstg = self._ground
            sxy = self._sxy
            B = sxy * r20
            C = sxy * r21
            A = pz + self.landing_gear_height_m * r22
            e = abs(B) + abs(C)
            down = (vz if vz > 0.0 else 0.0) + rate * reach
            travel = down * horizon_s
            thr = -(travel + _NEAR_MARGIN_M)
            count = 0
            for z in (A + B + C, A + B - C, A - B - C, A - B + C):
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
                n_max = 0.0
                slip_min = math.sqrt(vx * vx + vy * vy)
                for item in info[2:]:
                    if item[2] > n_max:
                        n_max = item[2]
                    if item[3] < slip_min:
                        slip_min = item[3]
                n_est = kg * ((zmax if zmax > 0.0 else 0.0) + travel) + cg * down
                if n_max > n_est:
                    n_est = n_max
                mob = count / self.mass_kg + (self._lever_all if arms else self._lever_feet)
                vs = slip_min - mug * n_est * horizon_s * mob
                cf = mug * n_est / (vs if vs > vstg else vstg)
                gam += ((cf if cf > cg else cg) + mug * cg) * mob
                om2 += kg * mob
        self._near = near
        self._gamma_bound = gam
        self._omega2_bound = om2
        self._horizon_s = horizon_s

        # ---- flags
        on_ground = feet > 0
        self.feet_in_contact = feet
        self.on_ground = on_ground
        self.in_contact = in_contact
        self.landed = feet >= 3 and speed < LANDED_SPEED_M_S and rate < LANDED_RATE_RAD_S
        # the body sphere: h is 1-Lipschitz, so h(CoM) >= h(tip) - |d|
        hc = h - self._tip_reach
        if hc < self.arm_radius_m:
            hc = self._h_n(px, py, pz)[0]
        body_hits_surface = hc < self.arm_radius_m
        collision = body_hits_surface or arm_or_body_on_ground
        self.collision = collision

        # ---- specific force R^T (xddot - g e3) = (-lambda e3 + R^T (f_e + f_ground + f_ext)) / m
        ex, ey, ez = self.external_force_ned_n
        Fx += ex
        Fy += ey
        Fz += ez
        im = 1.0 / self.mass_kg
        self.specific_force_frd_m_s2 = [
            (r00 * Fx + r10 * Fy + r20 * Fz) * im,
            (r01 * Fx + r11 * Fy + r21 * Fz) * im,
            (r02 * Fx + r12 * Fy + r22 * Fz - self.thrust_n) * im]

        # ---- events, once when each condition starts
        if events:
            ev = self.events
            if collision and not self._collision:
                if body_hits_surface:
                    ev.append(("collision", f"body sphere touches the surface: h at the centre "
                                            f"of mass {hc:.3f} m < arm radius "
                                            f"{self.arm_radius_m:g} m"))
                else:
                    ev.append(("collision", "arm or body touches the ground"))
            if on_ground and not self._on_ground:
                vtd = vz_before if vz_before > vz else vz
                if vtd > self.hard_landing_speed_m_s:
                    ev.append(("hard_landing", f"touch-down at {vtd:.2f} m/s > "
                                               f"{self.hard_landing_speed_m_s:g} m/s"))
            if in_contact and not self._in_contact:
                ev.append(("contact", f"tool tip touches the surface at "
                                      f"({tipx:.3f}, {tipy:.3f}, {tipz:.3f}) m NED"))
            elif self._in_contact and not in_contact:
                ev.append(("contact_lost", "tool tip left the surface"))
        self._collision = collision
        self._on_ground = on_ground
        self._in_contact = in_contact

    # ------------------------------------------------------------------ helpers (not per step)
    def mechanical_energy_j(self) -> float:
        """Kinetic + gravitational (z = 0 reference) + contact-spring energy, J (for tests)."""
        m = self.mass_kg
        vx, vy, vz = self.vel
        wx, wy, wz = self.omega
        jx, jy, jz = self.inertia_kg_m2
        e = (0.5 * m * (vx * vx + vy * vy + vz * vz)
             + 0.5 * (jx * wx * wx + jy * wy * wy + jz * wz * wz) - m * G_M_S2 * self.pos[2])
        if self.h_m < 0.0:
            e += 0.5 * self._tool[0] * self.h_m * self.h_m
        pz = self.pos[2]
        r = self.rotation()
        for b in self.feet_frd_m + self.arm_ends_frd_m:
            z = pz + r[2][0] * b[0] + r[2][1] * b[1] + r[2][2] * b[2]
            if z > 0.0:
                e += 0.5 * self._ground[0] * z * z
        return e

    def rotation(self):
        """R (body FRD -> NED) as three row tuples (not for the hot path)."""
        qw, qx, qy, qz = self.quat
        return ((1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz),
                 2.0 * (qx * qz + qw * qy)),
                (2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz),
                 2.0 * (qy * qz - qw * qx)),
                (2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx),
                 1.0 - 2.0 * (qx * qx + qy * qy)))
