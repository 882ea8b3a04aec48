"""The rigid body: the actuators, RK4 with the substep rule, the derived quantities and events.

THEORY (1)-(2) plus drag: m xddot = -lambda R e3 + m g e3 + f_contact + f_ext - k_v xdot (NED),
J omegadot + omega x J omega = tau + tau_contact - k_w omega (FRD), qdot = 1/2 q (x) (0, omega);
the contact wrench is sitl_plant.kernels.contact's. `physics_step` is one physics step (clamp
and motor lag, RK4 with substeps, `derive`); DEVNOTES "The physics model" has the rule.
"""

from __future__ import annotations

import math

from aerotool.mission.jit import njit

from . import contact as C
from .state import *  # noqa: F403  (the records, codes and constants)

__all__ = ["physics_step", "step", "derive", "derive_at"]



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
    inv_m = P.inv_mass_1_kg
    lm = lam * inv_m
    k = (inv_m, ex * inv_m, ey * inv_m, ez * inv_m + P.g_m_s2 - lm, lm + lm, tx, ty, tz,
         P.gyro_c[0], P.gyro_c[1], P.gyro_c[2],
         P.inv_inertia[0], P.inv_inertia[1], P.inv_inertia[2], P.drag_n_s_m * inv_m,
         P.angular_damping_nm_s_rad)
    hh = 0.5 * h
    F = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)          # no contact in the stages unless near
    d1 = _rates(k, F0, s)
    y2 = _stage(s, hh, d1, (vx, vy, vz))
    if near:
        F = C.wrench6(P, y2, S)
    d2 = _rates(k, F, y2)
    v2x, v2y, v2z = y2[3], y2[4], y2[5]
    y3 = _stage(s, hh, d2, (v2x, v2y, v2z))
    if near:
        F = C.wrench6(P, y3, S)
    d3 = _rates(k, F, y3)
    v3x, v3y, v3z = y3[3], y3[4], y3[5]
    y4 = _stage(s, h, d3, (v3x, v3y, v3z))
    if near:
        F = C.wrench6(P, y4, S)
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
    """Derived quantities at the state in S: contact forces, flags, events (appended to EV at
    step j), specific force and the substep bounds. Returns the new event count."""
    px = S.pos[0]
    py = S.pos[1]
    pz = S.pos[2]
    vx = S.vel[0]
    vy = S.vel[1]
    vz = S.vel[2]
    wx = S.omega[0]
    wy = S.omega[1]
    wz = S.omega[2]
    r = C.wrench(P, px, py, pz, vx, vy, vz, S.quat[0], S.quat[1], S.quat[2],
                 S.quat[3], wx, wy, wz, S, True)
    Fx, Fy, Fz, Tx, Ty, Tz = r[0], r[1], r[2], r[3], r[4], r[5]
    r20, r21, r22, r00, r01, r02, r10, r11, r12 = r[6], r[7], r[8], r[9], r[10], r[11], \
        r[12], r[13], r[14]
    S.wrench[0] = Fx
    S.wrench[1] = Fy
    S.wrench[2] = Fz
    S.wrench[3] = Tx
    S.wrench[4] = Ty
    S.wrench[5] = Tz
    N = S.ground_force_ned_n[0]                # the tool's N and slip (wrench's scratch)
    slip = S.ground_force_ned_n[1]
    S.ground_force_ned_n[0] = Fx - S.contact_force_ned_n[0] - S.body_contact_force_ned_n[0]
    S.ground_force_ned_n[1] = Fy - S.contact_force_ned_n[1] - S.body_contact_force_ned_n[1]
    S.ground_force_ned_n[2] = Fz - S.contact_force_ned_n[2] - S.body_contact_force_ned_n[2]
    in_contact = S.h_m < 0.0
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    rate = math.sqrt(wx * wx + wy * wy + wz * wz)
    feet, arm_or_body_on_ground, hc = C.substep_bounds(S, P, horizon_s, N, slip, r[15], r[16],
                                                       speed, rate, r20, r21, r22)
    on_ground = feet > 0
    S.feet_in_contact = feet
    S.on_ground = on_ground
    S.in_contact = in_contact
    S.landed = feet >= 3 and speed < LANDED_SPEED_M_S and rate < LANDED_RATE_RAD_S
    body_hits_surface = hc < P.arm_radius_m
    collision = body_hits_surface or arm_or_body_on_ground
    S.collision = collision

    ex = S.external_force_ned_n[0]
    ey = S.external_force_ned_n[1]
    ez = S.external_force_ned_n[2]
    kdv = P.drag_n_s_m                       # the drag is felt by the accelerometer too
    Fx += ex - kdv * vx
    Fy += ey - kdv * vy
    Fz += ez - kdv * vz
    im = 1.0 / P.mass_kg
    S.specific_force_frd_m_s2[0] = (r00 * Fx + r10 * Fy + r20 * Fz) * im
    S.specific_force_frd_m_s2[1] = (r01 * Fx + r11 * Fy + r21 * Fz) * im
    S.specific_force_frd_m_s2[2] = (r02 * Fx + r12 * Fy + r22 * Fz - S.thrust_n) * im
    if events:
        nev = _edges(S, P, EV, nev, j, collision, body_hits_surface, hc, on_ground, vz_before,
                     vz, in_contact)
    S.collision_prev = collision
    S.on_ground_prev = on_ground
    S.in_contact_prev = in_contact
    return nev


@njit
def _edges(S, P, EV, nev, j, collision, body_hits_surface, hc, on_ground, vz_before, vz,
           in_contact):
    """The events of the flags' rising (and the tool contact's falling) edges at step j."""
    if collision and not S.collision_prev:
        if body_hits_surface:
            nev = _event(EV, nev, j, EV_COLL_BODY, hc, 0.0, 0.0)
        else:
            nev = _event(EV, nev, j, EV_COLL_GROUND, 0.0, 0.0, 0.0)
    if on_ground and not S.on_ground_prev:
        vtd = vz_before if vz_before > vz else vz
        if vtd > P.hard_landing_m_s:
            nev = _event(EV, nev, j, EV_HARD, vtd, 0.0, 0.0)
    if in_contact and not S.in_contact_prev:
        nev = _event(EV, nev, j, EV_CONTACT, S.tip_ned_m[0], S.tip_ned_m[1], S.tip_ned_m[2])
    elif S.in_contact_prev and not in_contact:
        nev = _event(EV, nev, j, EV_LOST, 0.0, 0.0, 0.0)
    return nev


@njit
def _event(EV, nev, j, code, a, b, c):
    if nev < len(EV):
        e = EV[nev]
        e.j = j
        e.code = code
        e.values[0] = a
        e.values[1] = b
        e.values[2] = c
    return nev + 1


@njit
def _saturated(S, EV, nev, j, axis, wanted, limit):
    """Count one physics step of `axis` (SAT_AXES) at its limit; the first one is an event
    (wanted, limit: the command and the bound, N m or N; PX4: normalised unallocated, 0)."""
    if S.saturated_steps[axis] == 0:
        nev = _event(EV, nev, j, EV_SATURATED, float(axis), wanted, limit)
    S.saturated_steps[axis] += 1
    return nev


@njit
def step(S, P, thrust_cmd, t0, t1, t2, dt_s, EV, nev, j):
    """One physics step of dt_s: clamp the commands (thrust N, torque FRD N m), the exact
    first-order motor lag, RK4 with automatic substeps, then `derive` (events at step index j).
    Returns the new event count."""
    lam = thrust_cmd
    lmax = P.max_thrust_n
    lam = 0.0 if lam < 0.0 else (lmax if lam > lmax else lam)
    m0 = P.max_torque_nm[0]
    m1 = P.max_torque_nm[1]
    m2 = P.max_torque_nm[2]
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
    tc = P.motor_tau_s
    if tc > 0.0:
        if dt_s != S.lag_dt_s:
            S.lag_dt_s = dt_s
            S.lag_a = math.exp(-dt_s / tc)
        a = S.lag_a
        lam += (S.thrust_n - lam) * a
        t0 += (S.torque_frd_nm[0] - t0) * a
        t1 += (S.torque_frd_nm[1] - t1) * a
        t2 += (S.torque_frd_nm[2] - t2) * a
    S.thrust_n = lam
    S.torque_frd_nm[0] = t0
    S.torque_frd_nm[1] = t1
    S.torque_frd_nm[2] = t2
    ex = S.external_force_ned_n[0]
    ey = S.external_force_ned_n[1]
    ez = S.external_force_ned_n[2]
    s = (S.pos[0], S.pos[1], S.pos[2], S.vel[0], S.vel[1], S.vel[2],
         S.quat[0], S.quat[1], S.quat[2], S.quat[3], S.omega[0], S.omega[1], S.omega[2])
    n = 1
    near = S.near or dt_s > S.horizon_s * 1.000001
    if near:
        need = dt_s * S.gamma_bound / GAMMA_H_MAX
        need2 = dt_s * math.sqrt(S.omega2_bound) / OMEGA_H_MAX
        if need2 > need:
            need = need2
        if need > 1.0:
            n = MAX_SUBSTEPS if need >= MAX_SUBSTEPS else int(math.ceil(need))
    F0 = (S.wrench[0], S.wrench[1], S.wrench[2], S.wrench[3], S.wrench[4], S.wrench[5])
    if n == 1:
        s = _rk4(P, S, s, dt_s, lam, t0, t1, t2, ex, ey, ez, F0, near)
    else:
        h = dt_s / n
        for k in range(n):
            if k:
                F0 = C.wrench6(P, s, S)
            s = _rk4(P, S, s, h, lam, t0, t1, t2, ex, ey, ez, F0, near)
    S.substeps = n
    vz_before = S.vel[2]
    S.pos[0], S.pos[1], S.pos[2] = s[0], s[1], s[2]
    S.vel[0], S.vel[1], S.vel[2] = s[3], s[4], s[5]
    S.quat[0], S.quat[1], S.quat[2], S.quat[3] = s[6], s[7], s[8], s[9]
    S.omega[0], S.omega[1], S.omega[2] = s[10], s[11], s[12]
    return derive(S, P, dt_s, True, vz_before, EV, nev, j)


@njit
def physics_step(ST, PT, thrust_cmd, t0, t1, t2, dt_s, EV, nev, j):
    """`step` on the rows of the tables ST (BODY) and PT (BODY_PARAMS), for Python callers
    (sitl_plant.physics, the simulator)."""
    return step(ST[0], PT[0], thrust_cmd, t0, t1, t2, dt_s, EV, nev, j)


@njit
def derive_at(ST, PT, horizon_s, EV):
    """`derive` on the rows of the tables ST, PT without events (Physics.reset)."""
    derive(ST[0], PT[0], horizon_s, False, 0.0, EV, 0, 0)



