"""The paper's control laws and decoding as pure functions of plain floats (docs/THEORY.md 3-9).

Conventions THEORY 0 (NED / FRD, wxyz, R a row-major 9-tuple, f_e on the tool, f_d > 0 pushes);
which function is which equation: docs/DEVNOTES.md "offboard/". Per-step hot path, written so
that numba compiles it unchanged: no numpy, no I/O, no clock.
"""

from __future__ import annotations

import math

__all__ = [
    "quat_to_rot", "rot_to_quat", "euler_zyx", "tilt_rad", "rz", "tip_state", "mat_vec",
    "mat_t_vec", "tangential_u_l", "approach_u_h", "force_u_h", "compose_u", "decode",
    "sigma_consts", "omega_to_nu", "nu_to_omega", "nu3dot_zero", "nu3dot_yaw",
    "nu3dot_stabilize", "internal_damping", "net_force", "free_flight", "wrap_pi", "NU3_MODES",
    "force_components", "body_command", "omega_d_next", "rate_setpoint",
]


# ------------------------------------------------------------------ rotations and helpers
def quat_to_rot(q):
    """R (row-major 9-tuple) of the unit quaternion q = (w, x, y, z), body FRD -> world NED."""
    w, x, y, z = q
    s = w * w + x * x + y * y + z * z
    if abs(s - 1.0) > 1e-12:
        s = 1.0 / math.sqrt(s)
        w, x, y, z = w * s, x * s, y * s, z * s
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
            2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
            2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy))


def rot_to_quat(R):
    """The unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (row-major 9-tuple)."""
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = R
    tr = r11 + r22 + r33
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r32 - r23) / s, (r13 - r31) / s, (r21 - r12) / s)
    elif r11 > r22 and r11 > r33:
        s = 2.0 * math.sqrt(1.0 + r11 - r22 - r33)
        q = ((r32 - r23) / s, 0.25 * s, (r12 + r21) / s, (r13 + r31) / s)
    elif r22 > r33:
        s = 2.0 * math.sqrt(1.0 + r22 - r11 - r33)
        q = ((r13 - r31) / s, (r12 + r21) / s, 0.25 * s, (r23 + r32) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r33 - r11 - r22)
        q = ((r21 - r12) / s, (r13 + r31) / s, (r23 + r32) / s, 0.25 * s)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return q


def rz(yaw_rad: float):
    """Rz(yaw) as a row-major 9-tuple."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)


def euler_zyx(R):
    """(yaw phi, pitch theta, roll psi) of R = Rz(phi) Ry(theta) Rx(psi), rad (THEORY 6 naming)."""
    s = -R[6]
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return math.atan2(R[3], R[0]), math.asin(s), math.atan2(R[7], R[8])


def tilt_rad(R) -> float:
    """Angle between body z (down) and world down, rad."""
    c = R[8]
    return math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))


def wrap_pi(a: float) -> float:
    """a wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def mat_vec(R, v):
    """R v for a row-major 9-tuple R."""
    a, b, c = v
    return (R[0] * a + R[1] * b + R[2] * c, R[3] * a + R[4] * b + R[5] * c,
            R[6] * a + R[7] * b + R[8] * c)


def mat_t_vec(R, v):
    """R^T v for a row-major 9-tuple R."""
    a, b, c = v
    return (R[0] * a + R[3] * b + R[6] * c, R[1] * a + R[4] * b + R[7] * c,
            R[2] * a + R[5] * b + R[8] * c)


def tip_state(pos, vel, R, omega, d):
    """Tool tip y = x + R d and ydot = xdot + R (omega x d), NED (THEORY (3))."""
    d0, d1, d2 = d
    w0, w1, w2 = omega
    c0, c1, c2 = w1 * d2 - w2 * d1, w2 * d0 - w0 * d2, w0 * d1 - w1 * d0
    return ((pos[0] + R[0] * d0 + R[1] * d1 + R[2] * d2,
             pos[1] + R[3] * d0 + R[4] * d1 + R[5] * d2,
             pos[2] + R[6] * d0 + R[7] * d1 + R[8] * d2),
            (vel[0] + R[0] * c0 + R[1] * c1 + R[2] * c2,
             vel[1] + R[3] * c0 + R[4] * c1 + R[5] * c2,
             vel[2] + R[6] * c0 + R[7] * c1 + R[8] * c2))


# ------------------------------------------------------------------ laws (13)-(16)
def tangential_u_l(dec, q_d, qdot_d, qddot_d, f_l, mass_kg: float, k: float, b: float,
                   periodic=(False, False), ki_integral=(0.0, 0.0)):
    """(13): u_l = Q_lh v_h + (m Bdot + Q_l B) qdot_l + B [m qddot_d - b e_dot - k e - k_i I_q]
    - f_l.

    dec: a `mission.surfaces.Decomposition`; q_d, qdot_d, qddot_d the desired surface coordinates;
    f_l = Delta_T^T f_e the measured tangential contact force (friction), N. periodic marks angle
    coordinates whose error is wrapped to [-pi, pi). ki_integral = k_i I_q, I_q = int e dt (per
    coordinate, N; our addition, `[controller] tangential_ki`; (0, 0) is the paper's (13)).
    Closed loop: m e'' + b e' + k e + k_i int e = 0 in q. Returns u_l (2-tuple, N).
    """
    (b11, b12), (b21, b22) = dec.B
    v1, v2 = dec.v_l
    det = b11 * b22 - b12 * b21
    qd1 = (b22 * v1 - b12 * v2) / det          # qdot_l = B^-1 v_l
    qd2 = (-b21 * v1 + b11 * v2) / det
    e1 = dec.q_l[0] - q_d[0]
    e2 = dec.q_l[1] - q_d[1]
    if periodic[0]:
        e1 = wrap_pi(e1)
    if periodic[1]:
        e2 = wrap_pi(e2)
    m = mass_kg
    a1 = m * qddot_d[0] - b * (qd1 - qdot_d[0]) - k * e1 - ki_integral[0]
    a2 = m * qddot_d[1] - b * (qd2 - qdot_d[1]) - k * e2 - ki_integral[1]
    (c11, c12), (c21, c22) = dec.Bdot
    (l11, l12), (l21, l22) = dec.Q_l
    # C = m Bdot + Q_l B
    C11 = m * c11 + l11 * b11 + l12 * b21
    C12 = m * c12 + l11 * b12 + l12 * b22
    C21 = m * c21 + l21 * b11 + l22 * b21
    C22 = m * c22 + l21 * b12 + l22 * b22
    vh = dec.v_h
    qlh = dec.Q_lh
    return (qlh[0] * vh + C11 * qd1 + C12 * qd2 + b11 * a1 + b12 * a2 - f_l[0],
            qlh[1] * vh + C21 * qd1 + C22 * qd2 + b21 * a1 + b22 * a2 - f_l[1])


def approach_u_h(dec, h_ref_m: float, kp: float, kv: float, hdot_ref_m_s: float = 0.0,
                 hddot_ref_m_s2: float = 0.0, mass_kg: float = 0.0) -> float:
    """(14), CORRECTED: u_h = Q_hl v_l - k_v (v_h - hdot_ref) - k_p (h - h_ref) + m hddot_ref.

    With h_ref = h* constant this is the paper's (14): free flight closes to
    m hddot + k_v hdot + k_p (h - h*) = 0. N.
    """
    q = dec.Q_hl
    v = dec.v_l
    return (q[0] * v[0] + q[1] * v[1] - kv * (dec.v_h - hdot_ref_m_s)
            - kp * (dec.h_m - h_ref_m) + mass_kg * hddot_ref_m_s2)


def force_u_h(dec, f_d_n: float, ki_integral_n: float, b: float) -> float:
    """(15), CORRECTED: u_h = Q_hl v_l - f_d + k_i I_f - b v_h (ki_integral_n = k_i I_f). N."""
    q = dec.Q_hl
    v = dec.v_l
    return q[0] * v[0] + q[1] * v[1] - f_d_n + ki_integral_n - b * dec.v_h


def compose_u(dec, u_l, u_h: float):
    """(16): u_d = Delta_T u_l + n u_h (world NED, N)."""
    a, b, n = dec.t1, dec.t2, dec.n
    x, y = u_l
    return (a[0] * x + b[0] * y + n[0] * u_h, a[1] * x + b[1] * y + n[1] * u_h,
            a[2] * x + b[2] * y + n[2] * u_h)


# ------------------------------------------------------------------ decoding (17), nu (19)
def sigma_consts(d):
    """(d1, d3, alpha = sqrt(d1^2 + d3^2)) of a tool offset with d2 = 0."""
    d1, d3 = float(d[0]), float(d[2])
    return d1, d3, math.sqrt(d1 * d1 + d3 * d3)


def omega_to_nu(d1: float, d3: float, alpha: float, w):
    """nu = Sigma omega (19); nu3 = d.omega / alpha is the rate about the tool axis."""
    w1, w2, w3 = w
    return ((-d3 * w1 + d1 * w3) / alpha, w2, (d1 * w1 + d3 * w3) / alpha)


def nu_to_omega(d1: float, d3: float, alpha: float, nu):
    """omega = Sigma nu (Sigma is its own inverse)."""
    n1, n2, n3 = nu
    return ((-d3 * n1 + d1 * n3) / alpha, n2, (d1 * n1 + d3 * n3) / alpha)


def decode(R, omega, u_d, d1: float, d3: float, alpha: float, mass_kg: float, g: float):
    """(17) in closed form (THEORY 4): (nu1dot, nu2dot, lam) that realise u_d.

    R row-major body->world, omega measured body rates (FRD, rad/s), u_d world NED (N), tool
    d = (d1, 0, d3) with d3 != 0. nu3dot is free: omegadot_d = Sigma (nu1dot, nu2dot, nu3dot)
    then gives u = m R[S(wdot)+S(w)^2] d - lam R e3 + m g e3 = u_d exactly. rad/s^2, rad/s^2, N.
    """
    m = mass_kg
    ux, uy, uz = u_d
    # uhat_d = R^T u_d / m ; z = R^T e3 = third row of R ; b = g z - uhat_d
    b1 = g * R[6] - (R[0] * ux + R[3] * uy + R[6] * uz) / m
    b2 = g * R[7] - (R[1] * ux + R[4] * uy + R[7] * uz) / m
    b3 = g * R[8] - (R[2] * ux + R[5] * uy + R[8] * uz) / m
    w1, w2, w3 = omega
    c1 = d1 * (w2 * w2 + w3 * w3) - d3 * w1 * w3
    c2 = -w2 * (d1 * w1 + d3 * w3)
    c3 = d3 * (w1 * w1 + w2 * w2) - d1 * w1 * w3
    wd2 = (c1 - b1) / d3
    return (c2 - b2) / alpha, wd2, m * (b3 - c3 - d1 * wd2)


def net_force(R, omega, omegadot, lam: float, d, mass_kg: float, g: float):
    """(7): u = m R[S(wdot) + S(w)^2] d - lam R e3 + m g e3 (world NED, N); for checks."""
    d0, d1, d2 = d
    a0, a1, a2 = omegadot
    w0, w1, w2 = omega
    s0, s1, s2 = a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0     # wdot x d
    c0, c1, c2 = w1 * d2 - w2 * d1, w2 * d0 - w0 * d2, w0 * d1 - w1 * d0     # w x d
    s0 += w1 * c2 - w2 * c1                                                  # + w x (w x d)
    s1 += w2 * c0 - w0 * c2
    s2 += w0 * c1 - w1 * c0
    m = mass_kg
    r = mat_vec(R, (m * s0, m * s1, m * s2 - lam))
    return (r[0], r[1], r[2] + m * g)


# ------------------------------------------------------------------ the free direction nu3
def nu3dot_zero(nu3: float, kappa: float) -> float:
    """nu3 -> 0: nu3dot = -kappa nu3."""
    return -kappa * nu3


def nu3dot_yaw(R, omega, nu, nu1dot: float, nu2dot: float, yaw_sp_rad: float, d1: float,
               d3: float, alpha: float, kappa: float, yaw_kp: float, nu3_limit: float) -> float:
    """Hold the heading through nu3 (THEORY 6: phidot = (s psi w2 + c psi w3)/c theta).

    nu3_ref makes phidot = -yaw_kp wrap(phi - phi_sp) given nu1, nu2 (w2 = nu2,
    w3 = (d1 nu1 + d3 nu3)/alpha), clamped to +-nu3_limit, and
    nu3dot = d/dt nu3_ref - kappa (nu3 - nu3_ref). The feed-forward d/dt nu3_ref (from the Euler
    rates and nu1dot, nu2dot of the decoding) matters: without it nu3 lags nu3_ref, and because
    nu3 also rolls the vehicle (it turns about the tilted tool axis) the lag feeds nu1 back into the
    roll pendulum with a delay, which is linearly unstable (Re lambda = +0.8 1/s for the default
    tool, kappa = 10, yaw_kp = 2). With it the heading loop decouples from the internal dynamics.
    """
    yaw, pitch, roll = euler_zyx(R)
    ct, st, sr, cr = math.cos(pitch), math.sin(pitch), math.sin(roll), math.cos(roll)
    n1, n2, n3 = nu
    if abs(d3 * cr) < 1e-3 * alpha or abs(ct) < 1e-3:   # roll near 90 deg: no heading control
        return -kappa * n3
    w1, w2, w3 = omega
    # Euler rates (THEORY (21)): phidot, thetadot, psidot
    phid = (sr * w2 + cr * w3) / ct
    thd = cr * w2 - sr * w3
    psd = w1 + (sr * w2 + cr * w3) * st / ct
    pd_des = -yaw_kp * wrap_pi(yaw - yaw_sp_rad)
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


def internal_damping(R, nu, d3: float, alpha: float, c: float, mass_kg: float):
    """Damping injection for the internal dynamics through the output (an addition to the paper).

    du_d = m R (-c d3 nu2, -c alpha nu1, 0) (world, N). Through (22) it adds -c nu2 to nu2dot and
    -c nu1 to nu1dot: the undamped pitch and roll pendulums of THEORY 7 become damped, at the price
    of a small tool-tip force disturbance (m c |d| |nu12|) that the tip loops (13)-(15) reject.
    c = 0 gives the paper's laws exactly. rad -> 1/s.
    """
    k = mass_kg * c
    return mat_vec(R, (-k * d3 * nu[1], -k * alpha * nu[0], 0.0))


def nu3dot_stabilize(nu, nu1dot: float, nu2dot: float, d1: float, d3: float, eps: float,
                     kappa: float) -> float:
    """(26) realised through nu3dot (THEORY 8): nu3_ref = k nu1 (1 + nu2^2), k = -eps d1/d3;
    nu3dot = k [nu1dot (1 + nu2^2) + 2 nu1 nu2 nu2dot] - kappa (nu3 - nu3_ref). eps > 1 needed."""
    n1, n2, n3 = nu
    k = -eps * d1 / d3
    q = 1.0 + n2 * n2
    return k * (nu1dot * q + 2.0 * n1 * n2 * nu2dot) - kappa * (n3 - k * n1 * q)


# ------------------------------------------------------------------ free flight (centre of mass)
def free_flight(pos, vel, R, p_sp, v_sp, a_ff, yaw_sp_rad: float, mass_kg: float, g: float,
                kp: float, kd: float, k_att: float, max_tilt_rad: float = 0.6,
                max_accel_up_m_s2: float = 5.0, max_accel_down_m_s2: float = 5.0):
    """Position PD -> thrust vector -> attitude error -> body rates, heading yaw_sp held.

    a = a_ff + kp (p_sp - p) + kd (v_sp - v) (NED, limited: horizontal tilt <= max_tilt_rad,
    vertical in [-max_accel_up, max_accel_down]); desired body z = (g e3 - a)/|g e3 - a|;
    lam = m (g e3 - a) . (R e3) (projected on the current body z, >= 0); rates = -k_att e_R with
    e_R = vee(R_d^T R - R^T R_d)/2. Returns ((p, q, r) rad/s body FRD, lam N).
    """
    ax = a_ff[0] + kp * (p_sp[0] - pos[0]) + kd * (v_sp[0] - vel[0])
    ay = a_ff[1] + kp * (p_sp[1] - pos[1]) + kd * (v_sp[1] - vel[1])
    az = a_ff[2] + kp * (p_sp[2] - pos[2]) + kd * (v_sp[2] - vel[2])
    if az < -max_accel_up_m_s2:
        az = -max_accel_up_m_s2
    elif az > max_accel_down_m_s2:
        az = max_accel_down_m_s2
    fz = g - az                                   # (g e3 - a) . e3 > 0
    ah = math.sqrt(ax * ax + ay * ay)
    ah_max = fz * math.tan(max_tilt_rad)
    if ah > ah_max:
        s = ah_max / ah
        ax, ay = ax * s, ay * s
    fx, fy = -ax, -ay
    fn = math.sqrt(fx * fx + fy * fy + fz * fz)
    z0, z1, z2 = fx / fn, fy / fn, fz / fn        # desired body z in world
    lam = mass_kg * (fx * R[2] + fy * R[5] + fz * R[8])
    if lam < 0.0:
        lam = 0.0
    # desired body y = z_d x x_c / |.|, x = y x z
    xc0, xc1 = math.cos(yaw_sp_rad), math.sin(yaw_sp_rad)
    y0, y1, y2 = -z2 * xc1, z2 * xc0, z0 * xc1 - z1 * xc0
    yn = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    y0, y1, y2 = y0 / yn, y1 / yn, y2 / yn
    x0, x1, x2 = y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0
    # M = R_d^T R (R_d columns x, y, z); e_R = vee(M - M^T)/2
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = R
    # M_ij = (col i of R_d) . (col j of R)
    m12 = x0 * r12 + x1 * r22 + x2 * r32
    m21 = y0 * r11 + y1 * r21 + y2 * r31
    m13 = x0 * r13 + x1 * r23 + x2 * r33
    m31 = z0 * r11 + z1 * r21 + z2 * r31
    m23 = y0 * r13 + y1 * r23 + y2 * r33
    m32 = z0 * r12 + z1 * r22 + z2 * r32
    e0 = 0.5 * (m32 - m23)
    e1 = 0.5 * (m13 - m31)
    e2 = 0.5 * (m21 - m12)
    return (-k_att * e0, -k_att * e1, -k_att * e2), lam


# ------------------------------------------------------------------ the hybrid step's output
NU3_MODES = ("zero", "yaw", "stabilize")
"""`[controller] nu3_mode` names; `body_command` takes the index."""


def force_components(R, f_frd, n, t1, t2):
    """The measured contact force at the tip: f_e = R f_frd (environment ON the tool, NED),
    f_h = n^T f_e (N, >= 0 in contact), f_l = Delta_T^T f_e (2-tuple, N) (THEORY 3.4)."""
    fe = mat_vec(R, f_frd)
    f_h = n[0] * fe[0] + n[1] * fe[1] + n[2] * fe[2]
    f_l = (t1[0] * fe[0] + t1[1] * fe[1] + t1[2] * fe[2],
           t2[0] * fe[0] + t2[1] * fe[1] + t2[2] * fe[2])
    return f_h, f_l


def tilt_nu(R, omega, d1: float, d3: float, alpha: float):
    """nu = Sigma omega_t of the body rates without their part about the world vertical:
    omega_t = omega - (omega . z) z, z = R^T e3 (the vertical in body FRD; R row-major
    body -> NED). A turn of the heading (rotation about the vertical) has omega_t = 0: what
    `internal_damping` damps, when the push's heading turns, is the tilting of the internal
    dynamics, not the turn the heading is asked to make. rad/s."""
    z0, z1, z2 = R[6], R[7], R[8]
    w0, w1, w2 = omega
    p = w0 * z0 + w1 * z1 + w2 * z2
    return omega_to_nu(d1, d3, alpha, (w0 - p * z0, w1 - p * z1, w2 - p * z2))


def body_command(R, omega, nu, u_d, nu3_mode: int, yaw_sp_rad: float, d1: float, d3: float,
                 alpha: float, mass_kg: float, g: float, damping_1_s: float, kappa: float,
                 yaw_kp: float, eps: float, nu3_limit: float, nu_damped):
    """u_d (16) (+ `internal_damping` of nu_damped when damping_1_s > 0: nu, or `tilt_nu` when
    the heading turns) -> decoding (17) -> nu3dot per nu3_mode (index into NU3_MODES) ->
    omegadot_d = Sigma nudot. Returns (omegadot_d [3] FRD rad/s^2, lam N)."""
    if damping_1_s > 0.0:
        du = internal_damping(R, nu_damped, d3, alpha, damping_1_s, mass_kg)
        u_d = (u_d[0] + du[0], u_d[1] + du[1], u_d[2] + du[2])
    n1d, n2d, lam = decode(R, omega, u_d, d1, d3, alpha, mass_kg, g)
    if nu3_mode == 0:
        n3d = nu3dot_zero(nu[2], kappa)
    elif nu3_mode == 1:
        n3d = nu3dot_yaw(R, omega, nu, n1d, n2d, yaw_sp_rad, d1, d3, alpha, kappa, yaw_kp,
                         nu3_limit)
    else:
        n3d = nu3dot_stabilize(nu, n1d, n2d, d1, d3, eps, kappa)
    return nu_to_omega(d1, d3, alpha, (n1d, n2d, n3d)), lam


def omega_d_next(have_omega_d: bool, omega_d, wdot_prev, omega, dt_us: float, max_gap_us: float):
    """omega_d integrated over the time since the last sample (THEORY 9): omega_d + wdot_prev h,
    restarted from the measured omega when there is none yet or the gap exceeds max_gap_us."""
    if not have_omega_d or dt_us > max_gap_us:
        return (omega[0], omega[1], omega[2])
    h = dt_us * 1e-6
    p = wdot_prev
    return (omega_d[0] + p[0] * h, omega_d[1] + p[1] * h, omega_d[2] + p[2] * h)


def rate_setpoint(omega_d, wdot, period_s: float):
    """The rate contract: the body rate to reach at the end of the period, omega_d + wdot T."""
    return (omega_d[0] + wdot[0] * period_s, omega_d[1] + wdot[1] * period_s,
            omega_d[2] + wdot[2] * period_s)
