"""The laws (13)-(16), decoding (17), Sigma (19), the nu3 choices and the free-flight controller.

Algebra first (round trips, closed loops by substitution at random states), then a closed-loop
sanity run of the laws on an ideal model: the rigid body driven by the decoded (omegadot_d, lam)
with perfect rate tracking against a compliant wall f_h = -K h.
"""

import math
import random

import numpy as np
import pytest

from aerotool.mission.model import G_M_S2, load_mission, default_mission_path
from aerotool.mission.surfaces import Cylinder, Plane, Sphere, make_surface
from aerotool.mission.trajectories import Trajectory
from aerotool.offboard import control as C

from ideal_plant import IdealPlant
from paper_loop import paper_loop

G = G_M_S2


def _rand_R(rng):
    return C.quat_to_rot([rng.gauss(0, 1) for _ in range(4)])


# ------------------------------------------------------------------ rotations
def test_rotation_helpers():
    rng = random.Random(0)
    for _ in range(50):
        R = _rand_R(rng)
        A = np.array(R).reshape(3, 3)
        assert np.allclose(A @ A.T, np.eye(3), atol=1e-12) and np.linalg.det(A) == pytest.approx(1)
        assert np.allclose(C.quat_to_rot(C.rot_to_quat(R)), R, atol=1e-12)
        yaw, pitch, roll = C.euler_zyx(R)
        cz, sz, cy, sy, cx, sx = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch),
                                  math.cos(roll), math.sin(roll))
        Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        assert np.allclose(Rz @ Ry @ Rx, A, atol=1e-12)
        assert C.tilt_rad(R) == pytest.approx(math.acos(A[2, 2]))
    assert C.quat_to_rot((1, 0, 0, 0)) == (1, 0, 0, 0, 1, 0, 0, 0, 1)
    v = (0.1, -2.0, 3.0)
    R = _rand_R(rng)
    assert np.allclose(C.mat_t_vec(R, C.mat_vec(R, v)), v, atol=1e-12)


# ------------------------------------------------------------------ decoding and Sigma
def test_decoding_round_trip_through_7():
    """u = m R[S(wdot)+S(w)^2] d - lam R e3 + m g e3 equals u_d for any nu3dot (THEORY 4)."""
    rng = random.Random(1)
    worst = 0.0
    for _ in range(500):
        R = _rand_R(rng)
        w = tuple(rng.uniform(-5, 5) for _ in range(3))
        u_d = tuple(rng.uniform(-40, 40) for _ in range(3))
        d1 = rng.uniform(-0.5, 0.5)
        d3 = rng.choice((-1, 1)) * rng.uniform(0.05, 0.6)
        m = rng.uniform(0.5, 3.0)
        d = (d1, 0.0, d3)
        dd1, dd3, al = C.sigma_consts(d)
        n1d, n2d, lam = C.decode(R, w, u_d, dd1, dd3, al, m, G)
        for n3d in (0.0, rng.uniform(-50, 50)):
            wdot = C.nu_to_omega(dd1, dd3, al, (n1d, n2d, n3d))
            u = C.net_force(R, w, wdot, lam, d, m, G)
            err = max(abs(a - b) for a, b in zip(u, u_d))
            worst = max(worst, err)
    assert worst < 1e-9


def test_sigma_properties():
    d1, d3, al = C.sigma_consts((0.35, 0.0, -0.3))
    S = np.array([C.nu_to_omega(d1, d3, al, e) for e in np.eye(3)]).T
    assert np.allclose(S, S.T) and np.allclose(S @ S, np.eye(3))
    assert np.linalg.det(S) == pytest.approx(-1.0)                    # a reflection (THEORY 5)
    assert np.allclose(S[:, 2], np.array([d1, 0, d3]) / al)           # null(S(d))
    rng = random.Random(2)
    for _ in range(20):
        w = tuple(rng.uniform(-3, 3) for _ in range(3))
        nu = C.omega_to_nu(d1, d3, al, w)
        assert np.allclose(C.nu_to_omega(d1, d3, al, nu), w, atol=1e-12)
        assert nu[2] == pytest.approx((d1 * w[0] + d3 * w[2]) / al)
        assert np.linalg.norm(nu) == pytest.approx(np.linalg.norm(w))


def test_decoding_matches_the_paper_nu_form_20():
    """(20): the nu-form rows with the decoded nu1dot, nu2dot, lam reproduce -uhat_d."""
    rng = random.Random(5)
    d1, d3 = 0.35, -0.3
    al = math.hypot(d1, d3)
    for _ in range(50):
        R = _rand_R(rng)
        w = tuple(rng.uniform(-3, 3) for _ in range(3))
        u_d = tuple(rng.uniform(-20, 20) for _ in range(3))
        n1d, n2d, lam = C.decode(R, w, u_d, d1, d3, al, 1.5, G)
        n1, n2, n3 = C.omega_to_nu(d1, d3, al, w)
        z = (R[6], R[7], R[8])
        uh = C.mat_t_vec(R, tuple(c / 1.5 for c in u_d))
        rows = (-d3 * n2d + d1 * (n1 ** 2 + n2 ** 2) + d3 * n1 * n3,
                -al * n1d - al * n2 * n3,
                d1 * n2d + d3 * (n1 ** 2 + n2 ** 2) - d1 * n1 * n3 + lam / 1.5)
        for k in range(3):
            assert rows[k] - G * z[k] == pytest.approx(-uh[k], abs=1e-9)


def test_internal_damping_adds_minus_c_nu_to_nu1dot_nu2dot():
    rng = random.Random(6)
    d1, d3 = 0.35, -0.3
    al = math.hypot(d1, d3)
    for _ in range(30):
        R = _rand_R(rng)
        w = tuple(rng.uniform(-3, 3) for _ in range(3))
        u_d = tuple(rng.uniform(-20, 20) for _ in range(3))
        nu = C.omega_to_nu(d1, d3, al, w)
        a = C.decode(R, w, u_d, d1, d3, al, 1.5, G)
        du = C.internal_damping(R, nu, d3, al, 2.5, 1.5)
        b = C.decode(R, w, tuple(x + y for x, y in zip(u_d, du)), d1, d3, al, 1.5, G)
        assert b[0] - a[0] == pytest.approx(-2.5 * nu[0], abs=1e-9)
        assert b[1] - a[1] == pytest.approx(-2.5 * nu[1], abs=1e-9)


def test_nu3_stabilize_tracks_26():
    """On nu3 = nu3_ref, nu3dot equals d/dt nu3_ref = k d/dt[nu1 (1 + nu2^2)]."""
    d1, d3, eps = 0.35, -0.3, 2.0
    k = -eps * d1 / d3
    nu1, nu2, n1d, n2d = 0.4, -0.7, 1.3, -0.2
    ref = k * nu1 * (1 + nu2 ** 2)
    got = C.nu3dot_stabilize((nu1, nu2, ref), n1d, n2d, d1, d3, eps, 10.0)
    h = 1e-6
    fd = (k * (nu1 + h * n1d) * (1 + (nu2 + h * n2d) ** 2)
          - k * (nu1 - h * n1d) * (1 + (nu2 - h * n2d) ** 2)) / (2 * h)
    assert got == pytest.approx(fd, rel=1e-8)
    assert C.nu3dot_stabilize((nu1, nu2, ref + 1.0), n1d, n2d, d1, d3, eps, 10.0) == \
        pytest.approx(got - 10.0)
    assert C.nu3dot_zero(0.5, 10.0) == -5.0


# ------------------------------------------------------------------ laws by substitution
def _surfaces():
    return [Plane((1.0, 0.0, 0.0), (-1.0, 0.2, 0.1)), Sphere((2.0, 0.0, -1.0), 0.6),
            Cylinder((1.5, 0.0, 0.0), 0.5)]


@pytest.mark.parametrize("surf", _surfaces(), ids=lambda s: s.kind)
def test_13_closes_the_tangential_loop(surf):
    """With (13), the locked system (11) gives m e'' + b e' + k e = 0 in q (THEORY 3.2)."""
    rng = random.Random(8)
    m, k, b = 1.5, 4.0, 4.0
    for _ in range(30):
        y = surf.point((rng.uniform(0.6, 1.4), rng.uniform(-1, 1)), rng.uniform(0, 0.2))
        yd = tuple(rng.uniform(-1, 1) for _ in range(3))
        dec = surf.decompose(y, yd, m)
        q_d = tuple(a + rng.uniform(-0.1, 0.1) for a in dec.q_l)
        qd_d = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
        qdd_d = (rng.uniform(-1, 1), rng.uniform(-1, 1))
        f_l = (rng.uniform(-2, 2), rng.uniform(-2, 2))
        u_l = np.array(C.tangential_u_l(dec, q_d, qd_d, qdd_d, f_l, m, k, b))
        B, Bd = np.array(dec.B), np.array(dec.Bdot)
        vl = np.array(dec.v_l)
        # (11): m vdot_l = u_l + f_l - Q_l v_l - Q_lh v_h ; vdot_l = B qddot + Bdot qdot
        vdot = (u_l + np.array(f_l) - np.array(dec.Q_l) @ vl - np.array(dec.Q_lh) * dec.v_h) / m
        qdot = np.linalg.solve(B, vl)
        qdd = np.linalg.solve(B, vdot - Bd @ qdot)
        e = np.array(dec.q_l) - np.array(q_d)
        res = m * (qdd - np.array(qdd_d)) + b * (qdot - np.array(qd_d)) + k * e
        assert np.allclose(res, 0.0, atol=1e-9)


@pytest.mark.parametrize("surf", _surfaces(), ids=lambda s: s.kind)
def test_14_and_15_close_the_normal_loop(surf):
    """(14): m hddot + k_v hdot + k_p (h - h*) = 0 in free flight; (15): m vdot_h =
    f_h - f_d + k_i I_f - b v_h. Both need Q_hl v_l (THEORY 3.3, 3.4), checked via (12)."""
    rng = random.Random(9)
    m = 1.5
    for _ in range(30):
        y = surf.point((rng.uniform(0.6, 1.4), rng.uniform(-1, 1)), rng.uniform(0, 0.3))
        yd = tuple(rng.uniform(-1, 1) for _ in range(3))
        dec = surf.decompose(y, yd, m)
        qv = dec.Q_hl[0] * dec.v_l[0] + dec.Q_hl[1] * dec.v_l[1]
        u_h = C.approach_u_h(dec, -0.01, 6.0, 5.0)
        hdd = (u_h + 0.0 - qv) / m                      # (12) with f_h = 0
        assert m * hdd + 5.0 * dec.v_h + 6.0 * (dec.h_m + 0.01) == pytest.approx(0, abs=1e-12)
        f_h, f_d, kiI = rng.uniform(0, 8), 6.0, rng.uniform(-3, 3)
        u_h = C.force_u_h(dec, f_d, kiI, 8.0)
        vhd = (u_h + f_h - qv) / m
        assert m * vhd == pytest.approx(f_h - f_d + kiI - 8.0 * dec.v_h, abs=1e-12)
        # the map back (16) and its split (10) are inverse
        u_l = (rng.uniform(-5, 5), rng.uniform(-5, 5))
        u = C.compose_u(dec, u_l, u_h)
        assert np.dot(u, dec.n) == pytest.approx(u_h, abs=1e-12)
        assert (np.dot(u, dec.t1), np.dot(u, dec.t2)) == pytest.approx(u_l, abs=1e-12)


# ------------------------------------------------------------------ closed loop on the ideal model
class _Out:
    def __init__(self, rates, thrust_norm):
        self.rates_sp_frd_rad_s, self.thrust_norm, self.requests = rates, thrust_norm, []


def _closed_loop(surface_cfg, q_amp, t_end, *, tool=(0.15, 0.0, -0.4), friction=0.0):
    """Laws (13)/(14)/(15) + (16) + (17) + omega_d integration, on the ideal plant (perfect rate
    tracking, compliant surface K = 3000 N/m). Returns per-step records."""
    base = paper_loop(load_mission(default_mission_path()))
    # the paper's rigid body (THEORY): no drag, which these hand-written laws do not cancel
    ms = (base.replace("tool", tip_offset_frd_m=tool).replace("surface", **surface_cfg)
          .replace("vehicle", drag_n_s_m=0.0, angular_damping_nm_s_rad=0.0))
    m, d = ms.vehicle.mass_kg, ms.tool.tip_offset_frd_m
    d1, d3, al = C.sigma_consts(d)
    surf_tip = (0.7, 0.0, -1.3)
    plant = IdealPlant(ms, start="hover", position=tuple(a - b for a, b in zip(surf_tip, d)),
                       friction=friction)
    plant.mode, plant.armed = "OFFBOARD", True
    surf = make_surface(ms.surface)
    T = plant.T
    q0 = surf.q_l(surf_tip)
    traj = Trajectory("sine", q0, q_amp, 8.0, duration_s=t_end)
    law, I_f, t_c = "approach", 0.0, None
    od, wdot_prev = None, None
    recs = []
    while plant.t_us * 1e-6 < t_end:
        t = plant.t_us * 1e-6
        R = C.quat_to_rot(plant.q)
        w = plant.w
        y, yd = C.tip_state(plant.x, plant.v, R, w, d)
        dec = surf.decompose(y, yd, m)
        fe = plant.fe                                   # f_e on the tool (ideal sensor)
        f_h = sum(a * b for a, b in zip(dec.n, fe))
        f_l = (sum(a * b for a, b in zip(dec.t1, fe)), sum(a * b for a, b in zip(dec.t2, fe)))
        if law == "approach" and f_h > 0.5:
            law, I_f, t_c = "force", 0.0, t
        if t_c is None:
            q_d, qd_d, qdd_d, f_d = q0, (0.0, 0.0), (0.0, 0.0), 0.0
        else:
            tau = t - t_c
            f_d = 4.0 * min(1.0, tau / 1.0)            # 1 s force ramp, then the sine starts
            q_d, qd_d, qdd_d = traj.at(tau - 1.0)
        u_l = C.tangential_u_l(dec, q_d, qd_d, qdd_d, f_l, m, 4.0, 4.0,
                               (False, surf.kind == "sphere"))
        if law == "approach":
            u_h = C.approach_u_h(dec, -0.01 - 0.05 * max(0.0, t - 4.0), 6.0, 5.0)
        else:
            I_f = max(-10 / 1.5, min(10 / 1.5, I_f + (f_h - f_d) * T))
            u_h = C.force_u_h(dec, f_d, 1.5 * I_f, 8.0)
        u_d = C.compose_u(dec, u_l, u_h)
        nu = C.omega_to_nu(d1, d3, al, w)
        n1d, n2d, lam = C.decode(R, w, u_d, d1, d3, al, m, G)
        wdot = C.nu_to_omega(d1, d3, al, (n1d, n2d, C.nu3dot_zero(nu[2], 10.0)))
        od = tuple(w) if od is None else tuple(a + b * T for a, b in zip(od, wdot_prev))
        wdot_prev = wdot
        sp = tuple(a + b * T for a, b in zip(od, wdot))
        recs.append((t, law, f_h, f_d, dec.q_l, q_d, dec.h_m, u_d, yd,
                     math.degrees(C.tilt_rad(R)), fe))
        plant.apply(_Out(sp, lam / plant.lam_max))
        assert 0.0 < lam < plant.lam_max
        plant.advance()
    return recs, m


@pytest.mark.parametrize("surface_cfg, amp", [
    (dict(kind="plane"), (0.2, 0.1)),
    (dict(kind="sphere", center_ned_m=(1.5, 0.0, -1.3), radius_m=0.5), (0.0, 0.3)),
], ids=["plane", "sphere"])
@pytest.mark.flight
def test_laws_reach_contact_regulate_force_and_track(surface_cfg, amp):
    recs, m = _closed_loop(surface_cfg, amp, 16.0)
    t_contact = next(r[0] for r in recs if r[1] == "force")
    assert 1.0 < t_contact < 10.0                                      # (14) reached contact
    assert all(r[1] == "force" for r in recs if r[0] >= t_contact)      # and kept it
    late = [r for r in recs if r[0] > t_contact + 5.0]
    f_err = [r[2] - r[3] for r in late]
    assert abs(sum(f_err) / len(f_err)) < 0.01                         # f_h -> f_d = 4 N
    assert max(abs(e) for e in f_err) < 0.15
    q_err = [max(abs(C.wrap_pi(a - b)) for a, b in zip(r[4], r[5])) for r in late]
    assert max(q_err) < 2e-3                                           # tracks q_d
    assert max(r[9] for r in recs) < 40.0                              # bounded internal dynamics
    # the decoding realises u_d: the tip obeys m yddot = u_d + f_e (finite differences of ydot
    # over one period against u_d and the mean contact force of the period)
    worst_free = worst_contact = 0.0
    for r0, r1 in zip(recs[:-1], recs[1:]):
        T = r1[0] - r0[0]
        resid = max(abs(m * (b - a) / T - u - 0.5 * (f0 + f1))
                    for a, b, u, f0, f1 in zip(r0[8], r1[8], r0[7], r0[10], r1[10]))
        if r0[1] == "approach" and r0[6] > 0.005:
            worst_free = max(worst_free, resid)
        elif r0[0] > t_contact + 1.0:
            worst_contact = max(worst_contact, resid)
    assert worst_free < 0.05          # N; O(T) from u drifting within the period
    assert worst_contact < 0.2        # N; plus the contact force varying within the period


def test_free_flight_controller_signs_and_hover():
    R = C.quat_to_rot((1, 0, 0, 0))
    rates, lam = C.free_flight((0, 0, -1), (0, 0, 0), R, (0, 0, -1), (0, 0, 0), (0, 0, 0), 0.0,
                               1.5, G, 3.0, 3.0, 8.0)
    assert rates == pytest.approx((0, 0, 0), abs=1e-12) and lam == pytest.approx(1.5 * G)
    # target north: nose down (negative pitch rate in FRD); target east: roll right (positive)
    rates, _ = C.free_flight((0, 0, -1), (0, 0, 0), R, (1, 0, -1), (0, 0, 0), (0, 0, 0), 0.0,
                             1.5, G, 3.0, 3.0, 8.0)
    assert rates[1] < -0.5 and abs(rates[0]) < 1e-12
    rates, _ = C.free_flight((0, 0, -1), (0, 0, 0), R, (0, 1, -1), (0, 0, 0), (0, 0, 0), 0.0,
                             1.5, G, 3.0, 3.0, 8.0)
    assert rates[0] > 0.5 and abs(rates[1]) < 1e-12
    rates, lam = C.free_flight((0, 0, -1), (0, 0, 0), R, (0, 0, -2), (0, 0, 0), (0, 0, 0), 0.3,
                               1.5, G, 3.0, 3.0, 8.0)
    assert lam > 1.5 * G and rates[2] == pytest.approx(8.0 * math.sin(0.3), rel=1e-9)
    # the tilt is limited
    rates, lam = C.free_flight((0, 0, -1), (0, 0, 0), R, (100, 0, -1), (0, 0, 0), (0, 0, 0), 0.0,
                               1.5, G, 3.0, 3.0, 8.0, max_tilt_rad=math.radians(30))
    assert rates[1] == pytest.approx(-8.0 * math.sin(math.radians(30)), rel=1e-9)


def test_tilt_nu_leaves_out_the_turn_about_the_vertical_only():
    """control.tilt_nu: a rotation about the world vertical (a heading turn) has no tilt rates,
    a rotation about a horizontal axis keeps all of its nu (Sigma of the same omega)."""
    import math as _m
    d1, d3, al = C.sigma_consts((0.35, 0.0, -0.3))
    q = (_m.cos(0.2), _m.sin(0.2) * 0.6, _m.sin(0.2) * 0.8, 0.0)      # tilted 23 deg
    R = C.quat_to_rot(q)
    z = (R[6], R[7], R[8])                                           # the vertical, body FRD
    turn = tuple(0.7 * c for c in z)
    assert C.tilt_nu(R, turn, d1, d3, al) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    h = (z[1], -z[0], 0.0)                                           # orthogonal to z
    assert C.tilt_nu(R, h, d1, d3, al) == pytest.approx(C.omega_to_nu(d1, d3, al, h), abs=1e-12)
    both = tuple(a + b for a, b in zip(turn, h))
    assert C.tilt_nu(R, both, d1, d3, al) == pytest.approx(C.omega_to_nu(d1, d3, al, h),
                                                           abs=1e-12)
