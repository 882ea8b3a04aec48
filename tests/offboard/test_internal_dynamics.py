"""The internal dynamics (22), its equilibria, Theorem 1, the planar escape and THEORY 8.1."""

import cmath
import math
import random

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from aerotool.offboard import internal_dynamics as idyn
from aerotool.offboard.internal_dynamics import (InternalDynamicsError, analyze_equilibria, check_tool,
                                        euler_field, euler_field_k, euler_jacobian_k, nu3_gain,
                                        planar_escape_pitch_rate, simulate, z_field, z_field_k)

G = 9.81
PAPER_TOOLS = ([0.15, 0.0, -0.4], [0.35, 0.0, -0.3])
# a range of tool offsets with d3 of both signs, d1 of both signs and zero
OFFSETS = [(d1, 0.0, d3) for d1 in (-0.5, -0.1, 0.0, 0.15, 0.35, 0.9)
           for d3 in (-0.8, -0.4, -0.3, -0.05, 0.05, 0.3, 0.35, 0.8)]


def _match_closed_form(eigs, lam_sq):
    """Largest distance from a numeric eigenvalue to the closed-form roots +-sqrt(lambda^2),
    using each root once (the roots come in +- pairs)."""
    roots = [s * cmath.sqrt(complex(l)) for l in lam_sq for s in (1, -1)]
    worst = 0.0
    for e in eigs:
        j = min(range(len(roots)), key=lambda i: abs(roots[i] - e))
        worst = max(worst, abs(roots.pop(j) - e))
    return worst


def _fd_jacobian(f, x, h=1e-6):
    x = list(x)
    cols = []
    for j in range(len(x)):
        xp, xm = list(x), list(x)
        xp[j] += h
        xm[j] -= h
        fp, fm = f(xp), f(xm)
        cols.append([(a - b) / (2 * h) for a, b in zip(fp, fm)])
    return np.array(cols).T


# ------------------------------------------------------------------------------------------
# equilibria, closed forms, Theorem 1

@pytest.mark.parametrize("d", OFFSETS)
def test_eigenvalues_match_closed_forms_and_verdicts_follow_theorem1(d):
    reps = analyze_equilibria(d, 1.5)
    d1, _, d3 = d
    a2 = d1 * d1 + d3 * d3
    origin, inverted = reps
    # closed forms of (23)/(24), computed here independently of the module
    assert origin.closed_form_lambda_sq == pytest.approx((G / d3, G * d3 / a2), rel=1e-14)
    assert inverted.closed_form_lambda_sq == pytest.approx((-G / d3, -G * d3 / a2), rel=1e-14)
    for r in reps:
        assert len(r.eigenvalues) == 4
        assert _match_closed_form(r.eigenvalues, r.closed_form_lambda_sq) < 1e-9
    # Theorem 1: d3 > 0 -> a real positive eigenvalue at the origin; d3 < 0 -> linear center,
    # and then (0, pi) is the unstable one
    if d3 < 0:
        assert idyn.theorem1_necessary_condition_met(d)
        assert (origin.verdict, inverted.verdict) == ("center", "unstable")
        assert max(abs(e.real) for e in origin.eigenvalues) < 1e-9
    else:
        assert not idyn.theorem1_necessary_condition_met(d)
        assert (origin.verdict, inverted.verdict) == ("unstable", "center")
        assert max(e.real for e in origin.eigenvalues) == pytest.approx(
            math.sqrt(max(G / d3, G * d3 / a2)), rel=1e-12)
    assert origin.thrust_n == pytest.approx(1.5 * G, abs=1e-12)
    assert inverted.thrust_n == pytest.approx(-1.5 * G, abs=1e-12)


@pytest.mark.parametrize("d", [(0.35, 0, -0.3), (0.15, 0, -0.4), (0.2, 0, 0.35), (-0.3, 0, -0.2)])
@pytest.mark.parametrize("eps", [0.5, 1.0, 2.0, 5.0])
def test_linearisation_with_nu3_action_26(d, eps):
    d1, _, d3 = d
    a2 = d1 * d1 + d3 * d3
    origin, inverted = analyze_equilibria(d, 1.0, eps)
    want = (G / d3, G * (d3 * d3 + eps * d1 * d1) / (d3 * a2))
    assert origin.closed_form_lambda_sq == pytest.approx(want, rel=1e-14)
    assert inverted.closed_form_lambda_sq == pytest.approx((-want[0], -want[1]), rel=1e-14)
    for r in (origin, inverted):
        assert _match_closed_form(r.eigenvalues, r.closed_form_lambda_sq) < 1e-9
    # (26) adds no damping: still a center for d3 < 0
    assert origin.verdict == ("center" if d3 < 0 else "unstable")


def test_characteristic_polynomial_constant_term_is_g2_over_alpha2():
    d = (0.35, 0.0, -0.3)
    a2 = 0.35 ** 2 + 0.3 ** 2
    c = idyn.characteristic_polynomial(d)
    jac = np.array(euler_jacobian_k(idyn.EQUILIBRIA[0], d), dtype=float)
    assert np.allclose(np.poly(jac), c, rtol=1e-12, atol=1e-10)
    assert c[4] == pytest.approx(G * G / a2, rel=1e-14)
    assert c[2] == pytest.approx(-G * (a2 + 0.09) / (-0.3 * a2), rel=1e-14)


def test_jacobians_at_equilibria_are_23_and_24():
    d = (0.35, 0.0, -0.3)
    a = math.hypot(0.35, 0.3)
    j23 = np.array(euler_jacobian_k(idyn.EQUILIBRIA[0], d))
    j24 = np.array(euler_jacobian_k(idyn.EQUILIBRIA[1], d))
    assert np.allclose(j23, [[0, 0, 0, 1], [0, 0, 0.3 / a, 0], [0, -G / a, 0, 0],
                             [G / -0.3, 0, 0, 0]], atol=1e-14)
    assert np.allclose(j24, [[0, 0, 0, -1], [0, 0, 0.3 / a, 0], [0, G / a, 0, 0],
                             [G / -0.3, 0, 0, 0]], atol=1e-14)


@pytest.mark.parametrize("k", [0.0, 1.3, -2.0])
def test_analytic_jacobian_is_that_of_the_nonlinear_field(k):
    rng = random.Random(7)
    for _ in range(25):
        d = (rng.uniform(-0.6, 0.6), 0.0, rng.choice((-1, 1)) * rng.uniform(0.1, 0.6))
        x = (rng.uniform(-1.2, 1.2), rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3))
        jac = np.array(euler_jacobian_k(x, d, k))
        fd = _fd_jacobian(lambda s: euler_field_k(s, d, k), x)
        assert np.allclose(jac, fd, rtol=1e-6, atol=1e-6), (d, x)


def test_equilibria_are_equilibria():
    for d in OFFSETS[::5]:
        for x in idyn.EQUILIBRIA:
            for k in (0.0, 2.0):
                assert max(abs(v) for v in euler_field_k(x, d, k)) < 1e-12   # sin(pi) ~ 1e-16


def test_classify():
    assert idyn.classify([1j, -1j, 2j, -2j]) == "center"
    assert idyn.classify([1e-3 + 1j, -1e-3 - 1j]) == "unstable"
    assert idyn.classify([-1, -2]) == "stable"


def test_check_tool_rejects_d2_and_d3_zero():
    assert check_tool([0.35, 0, -0.3]) == (0.35, 0.0, -0.3)
    with pytest.raises(InternalDynamicsError, match="d2 = 0"):
        check_tool([0.35, 0.1, -0.3])
    with pytest.raises(InternalDynamicsError, match="d3 != 0"):
        check_tool([0.35, 0.0, 0.0])
    with pytest.raises(InternalDynamicsError):
        check_tool([0.35, float("nan"), -0.3])
    with pytest.raises(InternalDynamicsError):
        check_tool([0.35, -0.3])


# ------------------------------------------------------------------------------------------
# Euler form == z-form; both == the decoding (17)

def _euler_via_z(theta, psi, nu1, nu2, nu3, d, uhat):
    """The Euler-form field mapped to z: dz/dt = dz/d(theta, psi) (thetadot, psidot)."""
    f = euler_field((theta, psi, nu1, nu2), d, nu3, uhat)
    st, ct, sp, cp = math.sin(theta), math.cos(theta), math.sin(psi), math.cos(psi)
    dz = (-ct * f[0],
          -st * sp * f[0] + ct * cp * f[1],
          -st * cp * f[0] - ct * sp * f[1])
    return dz + (f[2], f[3])


def test_euler_form_equals_z_form_at_random_states():
    rng = random.Random(11)
    for _ in range(300):
        d = (rng.uniform(-0.8, 0.8), 0.0, rng.choice((-1, 1)) * rng.uniform(0.02, 0.8))
        theta, psi = rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)
        nu1, nu2, nu3 = (rng.uniform(-10, 10) for _ in range(3))
        uhat = tuple(rng.uniform(-5, 5) for _ in range(3))
        z = idyn.z_from_euler(theta, psi)
        want = z_field(z + (nu1, nu2), d, nu3, uhat)
        got = _euler_via_z(theta, psi, nu1, nu2, nu3, d, uhat)
        scale = 1.0 + max(abs(v) for v in want)
        assert max(abs(a - b) for a, b in zip(got, want)) < 1e-12 * scale


def test_euler_and_z_trajectories_agree_with_26():
    d = (0.35, 0.0, -0.3)
    k = nu3_gain(d, 2.0)
    x0 = (0.1, 0.1, 0.2, -0.5)
    t_s = 2.0
    te = solve_ivp(lambda t, x: euler_field_k(tuple(x), d, k), (0, t_s), x0, method="DOP853",
                   rtol=1e-11, atol=1e-12)
    z0 = idyn.z_from_euler(x0[0], x0[1]) + x0[2:]
    tz = solve_ivp(lambda t, x: z_field_k(tuple(x), d, k), (0, t_s), z0, method="DOP853",
                   rtol=1e-11, atol=1e-12)
    th, ps, n1, n2 = te.y[:, -1]
    zz = tz.y[:, -1]
    assert abs(th) < 1.2            # stayed away from the Euler singularity
    assert np.allclose(idyn.z_from_euler(th, ps), zz[:3], atol=1e-8)
    assert np.allclose((n1, n2), zz[3:], atol=1e-8)
    assert idyn.euler_from_z(zz[:3]) == pytest.approx((th, ps), abs=1e-8)


def test_z_form_and_thrust_satisfy_the_decoding_17():
    """S(d) wdot + w x (d x w) + (lam/m) e3 - g z = -uhat_d, with wdot = Sigma nudot for any
    nudot3: checks the nu-dynamics and required_thrust_n against (17) itself."""
    rng = random.Random(3)
    for _ in range(200):
        d = (rng.uniform(-0.8, 0.8), 0.0, rng.choice((-1, 1)) * rng.uniform(0.05, 0.8))
        m = rng.uniform(0.5, 3.0)
        v = np.array([rng.gauss(0, 1) for _ in range(3)])
        z = tuple(v / np.linalg.norm(v))
        nu = [rng.uniform(-5, 5) for _ in range(3)]
        uhat = tuple(rng.uniform(-5, 5) for _ in range(3))
        f = z_field(z + (nu[0], nu[1]), d, nu[2], uhat)
        nudot = (f[3], f[4], rng.uniform(-50, 50))
        lam = idyn.required_thrust_n(z[2], nu[0], nu[1], nu[2], f[4], d, m, uhat[2])
        w = np.array(idyn.omega_from_nu(d, *nu))
        wdot = np.array(idyn.omega_from_nu(d, *nudot))
        dv = np.array(d, dtype=float)
        res = (np.cross(dv, wdot) + np.cross(w, np.cross(dv, w)) + np.array([0, 0, lam / m])
               - G * np.array(z) + np.array(uhat))
        assert np.max(np.abs(res)) < 1e-9
        # zdot is z x omega = d/dt (R^T e3)
        assert np.allclose(f[:3], np.cross(z, w), atol=1e-12)


def test_sigma_is_an_involution_and_preserves_norm():
    d = (0.35, 0.0, -0.3)
    nu = (0.3, -1.2, 2.5)
    w = idyn.omega_from_nu(d, *nu)
    assert idyn.nu_from_omega(d, *w) == pytest.approx(nu, abs=1e-15)
    assert math.hypot(*w) == pytest.approx(math.hypot(*nu), rel=1e-15)
    # nu3 = d . w / alpha
    assert (0.35 * w[0] - 0.3 * w[2]) / math.hypot(0.35, 0.3) == pytest.approx(nu[2], abs=1e-15)


def test_time_reversal_nu_to_minus_nu():
    """With uhat_d = 0 the dynamics are reversible under nu -> -nu (also with (26)): forward T,
    flip nu, forward T returns to the flipped initial state."""
    d = (0.15, 0.0, -0.4)
    k = nu3_gain(d, 2.0)
    x0 = np.array(idyn.z_from_euler(0.0, 0.0) + (0.5, -2.0))   # IC B
    fwd = solve_ivp(lambda t, x: z_field_k(tuple(x), d, k), (0, 1.5), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12).y[:, -1]
    fwd[3:] *= -1
    back = solve_ivp(lambda t, x: z_field_k(tuple(x), d, k), (0, 1.5), fwd, method="DOP853",
                     rtol=1e-12, atol=1e-12).y[:, -1]
    back[3:] *= -1
    assert np.max(np.abs(back - x0)) < 1e-9
    assert np.max(np.abs(fwd[3:] + x0[3:])) > 0.5     # it did move


# ------------------------------------------------------------------------------------------
# planar pitch motion (27), first integral, escape threshold

def test_planar_set_is_invariant_and_reduces_to_27():
    d = (0.35, 0.0, -0.3)
    k = nu3_gain(d, 2.0)
    for theta in (-2.5, -0.7, 0.0, 0.4, 3.0):
        for td in (-7.0, -1.0, 2.0):
            z = (-math.sin(theta), 0.0, math.cos(theta))
            f = z_field_k(z + (0.0, td), d, k)
            assert f[1] == 0.0 and f[3] == 0.0        # z2, nu1 stay 0 and nu3 = 0
            assert f[4] == pytest.approx(idyn.planar_field(theta, td, d), abs=1e-12)
            # thetadot = nu2: d/dt(-sin theta) = -cos theta * thetadot
            assert f[0] == pytest.approx(-math.cos(theta) * td, abs=1e-12)


@pytest.mark.parametrize("d", [(0.15, 0, -0.4), (0.35, 0, -0.3), (-0.2, 0, -0.3), (0.3, 0, 0.2)])
def test_planar_first_integral_is_conserved(d):
    sol = solve_ivp(lambda t, x: (x[1], idyn.planar_field(x[0], x[1], d)), (0, 3.0),
                    (0.3, -1.0), method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    vals = [idyn.planar_first_integral(*sol.sol(t), d) for t in np.linspace(0, sol.t[-1], 200)]
    assert max(vals) - min(vals) < 1e-8 * max(1.0, abs(vals[0]))
    assert max(abs(v) for v in sol.y[1]) > 0.5         # non-trivial motion


def test_planar_escape_rate_values_and_closed_form():
    assert planar_escape_pitch_rate(PAPER_TOOLS[0]) == pytest.approx(5.86, abs=0.005)
    assert planar_escape_pitch_rate(PAPER_TOOLS[1]) == pytest.approx(3.19, abs=0.005)
    for d in [(0.15, 0, -0.4), (0.35, 0, -0.3), (-0.35, 0, -0.3), (1.0, 0, -0.1)]:
        gm = -d[0] / d[2]
        w0sq = G / abs(d[2])
        want = math.sqrt(2 * w0sq * (1 + math.exp(-2 * math.pi * abs(gm))) / (1 + 4 * gm * gm))
        assert planar_escape_pitch_rate(d) == pytest.approx(want, rel=1e-13)
    assert idyn.planar_dangerous_sign((0.35, 0, -0.3)) == -1
    assert idyn.planar_dangerous_sign((-0.35, 0, -0.3)) == 1
    assert planar_escape_pitch_rate((0.0, 0, -0.3)) is None       # gamma = 0: no escape
    assert planar_escape_pitch_rate((0.2, 0, 0.35)) == 0.0        # d3 > 0: level is a saddle


@pytest.mark.parametrize("d", PAPER_TOOLS)
def test_planar_escape_threshold_confirmed_by_simulation(d):
    v = planar_escape_pitch_rate(d)
    s = idyn.planar_dangerous_sign(d)
    below = simulate(d, (0, 0, 0, s * 0.98 * v))
    above = simulate(d, (0, 0, 0, s * 1.02 * v))
    assert not below.escaped and below.t_end_s == pytest.approx(10.0)
    assert below.max_nu_rad_s < 2 * v
    assert above.escaped and 0 < above.escape_time_s < 10.0
    # the other sign swings back through level with the opposite rate and escapes later
    other = simulate(d, (0, 0, 0, -s * 1.02 * v))
    assert other.escaped and other.escape_time_s > above.escape_time_s
    assert not simulate(d, (0, 0, 0, -s * 0.98 * v)).escaped


# ------------------------------------------------------------------------------------------
# THEORY 8.1 table entries

A = (0.1, 0.1, 0.0, 0.0)
B = (0.0, 0.0, 0.5, -2.0)
C = (0.2, 0.2, 1.0, -4.0)
D = (0.0, 0.0, 0.05, -6.0)
E = (0.0, 0.0, 0.0, -6.0)


def _run(d, ic, eps=None):
    return simulate(d, ic, 0.0 if eps is None else nu3_gain(d, eps))


def test_81_d035_ic_d_escapes_without_action_bounded_with_eps1():
    d = PAPER_TOOLS[1]
    r = _run(d, D)
    assert r.escaped and r.escape_time_s == pytest.approx(0.15, abs=0.005)
    r1 = _run(d, D, 1.0)
    assert not r1.escaped and r1.max_tilt_deg == pytest.approx(150, abs=1.0)
    r2 = _run(d, D, 2.0)
    assert not r2.escaped and r2.max_tilt_deg == pytest.approx(124, abs=1.0)
    assert r2.max_abs_nu3_rad_s == pytest.approx(238, abs=2.0)


def test_81_d015_ic_a_bounded_8_5_deg():
    r = _run(PAPER_TOOLS[0], A)
    assert not r.escaped and r.t_end_s == pytest.approx(10.0)
    assert r.max_tilt_deg == pytest.approx(8.5, abs=0.05)
    assert r.max_abs_nu3_rad_s == 0.0


def test_81_d015_ic_d_escape_and_b_c_bounded():
    d = PAPER_TOOLS[0]
    r = _run(d, D)
    assert r.escaped and r.escape_time_s == pytest.approx(1.02, abs=0.005)
    rb = _run(d, B)
    assert not rb.escaped and rb.max_tilt_deg == pytest.approx(27, abs=0.5)
    rc = _run(d, C)
    assert not rc.escaped and rc.max_tilt_deg == pytest.approx(78, abs=0.5)
    assert rc.min_thrust_n < 0.0                     # "lam < 0 briefly"


@pytest.mark.parametrize("d", PAPER_TOOLS)
def test_81_planar_ic_e_identical_with_and_without_26(d):
    base = _run(d, E)
    assert base.escaped
    assert base.escape_time_s == pytest.approx(1.02 if d[2] == -0.4 else 0.15, abs=0.005)
    for eps in (0.5, 1.0, 2.0):
        r = _run(d, E, eps)
        assert r.escape_time_s == base.escape_time_s
        assert r.max_abs_nu3_rad_s == 0.0
        assert r.max_tilt_deg == base.max_tilt_deg


@pytest.mark.flight
def test_81_d035_ic_c_eps05_escapes_late_and_b_eps2_tilts_111():
    d = PAPER_TOOLS[1]
    assert _run(d, C).escape_time_s == pytest.approx(0.22, abs=0.005)
    r = _run(d, C, 0.5)
    assert r.escaped and r.escape_time_s == pytest.approx(3.28, abs=0.01)
    rb = _run(d, B, 2.0)
    assert not rb.escaped and rb.max_tilt_deg == pytest.approx(111, abs=1.0)
    assert rb.max_abs_nu3_rad_s == pytest.approx(155, abs=1.0)


def test_81_d3_positive_escapes_from_tiny_perturbations():
    r = _run((0.2, 0, 0.35), A)
    assert r.escaped and r.escape_time_s == pytest.approx(0.73, abs=0.01)
    r2 = _run((0.35, 0, 0.3), B)
    assert r2.escaped and r2.escape_time_s == pytest.approx(1.04, abs=0.01)
    # (26) eps = 2 keeps it bounded but flipped over, needing reversed thrust (>= -3.3 m g)
    r3 = simulate((0.2, 0, 0.35), A, nu3_gain((0.2, 0, 0.35), 2.0), mass_kg=1.0)
    assert not r3.escaped and r3.max_tilt_deg > 150
    assert r3.min_thrust_n / G == pytest.approx(-3.3, abs=0.05)


def test_simulate_keeps_unit_z_and_is_deterministic():
    r1 = _run(PAPER_TOOLS[0], C, 2.0)
    r2 = _run(PAPER_TOOLS[0], C, 2.0)
    assert r1 == r2
    assert r1.max_unit_z_error < 1e-7
