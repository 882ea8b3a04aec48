"""The 4-D internal dynamics (22) of a quadrotor carrying a tool: equilibria, Theorem 1, escape.

Spec and conventions: docs/THEORY.md 0 and 5-8 (it wins over the paper); the states,
nu3 as an input and the `k`-versions: docs/DEVNOTES.md "offboard/". Pure math, no I/O; numpy /
scipy only inside the analysis functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from aerotool.mission.model import G_M_S2

__all__ = [
    "InternalDynamicsError",
    "check_tool",
    "alpha",
    "gamma",
    "nu3_gain",
    "nu3_action",
    "omega_from_nu",
    "nu_from_omega",
    "z_from_euler",
    "euler_from_z",
    "tilt_deg",
    "euler_field",
    "z_field",
    "euler_field_k",
    "z_field_k",
    "euler_jacobian_k",
    "required_thrust_n",
    "EQUILIBRIA",
    "linearized_lambda_sq",
    "characteristic_polynomial",
    "classify",
    "EquilibriumReport",
    "analyze_equilibria",
    "theorem1_necessary_condition_met",
    "planar_field",
    "planar_particular_rate_sq",
    "planar_first_integral",
    "planar_escape_pitch_rate",
    "planar_dangerous_sign",
    "SimulationResult",
    "simulate",
    "ESCAPE_RATE_RAD_S",
]

ESCAPE_RATE_RAD_S = 500.0
"""Default escape threshold on |omega| = |nu| used by `simulate` (THEORY 8.1), rad/s."""

ZERO3 = (0.0, 0.0, 0.0)

_D3_MIN_M = 1e-6   # same threshold as mission.model's d3 != 0 rule
_D2_MAX_M = 1e-12


class InternalDynamicsError(ValueError):
    """A tool offset the analysis does not cover. `str(err)` is a one-line message."""


# --------------------------------------------------------------------------------------------
# geometry: d, alpha, gamma, Sigma (THEORY 5)

def check_tool(d) -> tuple[float, float, float]:
    """Validate a tool offset d (body FRD, m) and return it as three floats.

    Raises InternalDynamicsError if it is not three finite numbers, if d2 != 0 (the analysis of
    THEORY 5-8 is for d = (d1, 0, d3), as in the paper) or if d3 = 0 ((17) cannot be decoded).
    """
    try:
        vals = [float(x) for x in d]
    except (TypeError, ValueError):
        raise InternalDynamicsError(f"tool offset: expected three numbers d1,d2,d3 in m, got {d!r}")
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise InternalDynamicsError(f"tool offset: expected three finite numbers d1,d2,d3 in m, "
                                    f"got {vals}")
    d1, d2, d3 = vals
    if abs(d2) > _D2_MAX_M:
        raise InternalDynamicsError(f"tool offset: expected d2 = 0 (the internal dynamics (22) are "
                                    f"derived for d = [d1, 0, d3]), got d2 = {d2:g}")
    if abs(d3) < _D3_MIN_M:
        raise InternalDynamicsError(f"tool offset: expected d3 != 0 (decoding (17) needs it), "
                                    f"got d3 = {d3:g}")
    return (d1, 0.0, d3)


def alpha(d) -> float:
    """alpha = sqrt(d1^2 + d3^2), m."""
    return math.hypot(d[0], d[2])


def gamma(d) -> float:
    """gamma = -d1/d3 (dimensionless)."""
    return -d[0] / d[2]


def nu3_gain(d, eps: float) -> float:
    """k of (26): k = -eps d1/d3 = eps * gamma (THEORY 8)."""
    return eps * gamma(d)


def nu3_action(nu1: float, nu2: float, k: float) -> float:
    """(26): nu3 = k nu1 (1 + nu2^2), rad/s (k = 0: nu3 = 0)."""
    return k * nu1 * (1.0 + nu2 * nu2)


def omega_from_nu(d, nu1: float, nu2: float, nu3: float) -> tuple[float, float, float]:
    """omega = Sigma nu (19): body FRD angular rate, rad/s."""
    a = alpha(d)
    d1, d3 = d[0], d[2]
    return ((-d3 * nu1 + d1 * nu3) / a, nu2, (d1 * nu1 + d3 * nu3) / a)


def nu_from_omega(d, w1: float, w2: float, w3: float) -> tuple[float, float, float]:
    """nu = Sigma omega (Sigma is its own inverse), rad/s."""
    return omega_from_nu(d, w1, w2, w3)


def z_from_euler(theta: float, psi: float) -> tuple[float, float, float]:
    """z = R^T e3 = (-s theta, c theta s psi, c theta c psi) (independent of yaw)."""
    ct = math.cos(theta)
    return (-math.sin(theta), ct * math.sin(psi), ct * math.cos(psi))


def euler_from_z(z) -> tuple[float, float]:
    """(theta, psi), rad, from z = R^T e3 (theta in [-pi/2, pi/2], psi in (-pi, pi])."""
    z1 = max(-1.0, min(1.0, z[0] / math.sqrt(z[0] ** 2 + z[1] ** 2 + z[2] ** 2)))
    return (-math.asin(z1), math.atan2(z[1], z[2]))


def tilt_deg(z) -> float:
    """Tilt: the angle between body z (down) and world down, deg; z3 = cos(tilt)."""
    n = math.sqrt(z[0] ** 2 + z[1] ** 2 + z[2] ** 2)
    return math.degrees(math.acos(max(-1.0, min(1.0, z[2] / n))))


# --------------------------------------------------------------------------------------------
# the vector fields (22) and the z-form (THEORY 6)

def euler_field(state, d, nu3: float = 0.0, uhat_d=ZERO3, g: float = G_M_S2):
    """(22): d/dt (theta, psi, nu1, nu2) for a given nu3 (rad/s) and input uhat_d (m/s^2, FRD).

    F2 is THEORY's corrected form (the printed last term "nu1 nu" is nu3). Singular at
    cos(theta) = 0; use `z_field` away from level attitude.
    """
    theta, psi, nu1, nu2 = state
    d1, d3 = d[0], d[2]
    a = math.hypot(d1, d3)
    a1, a3 = d1 / a, d3 / a
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    tt = st / ct
    f1 = -a1 * nu1 * sp + nu2 * cp - a3 * nu3 * sp
    f2 = -a3 * nu1 + a1 * nu1 * tt * cp + nu2 * tt * sp + a1 * nu3 + a3 * tt * cp * nu3
    f3 = -nu2 * nu3 - (g / a) * ct * sp + uhat_d[1] / a
    f4 = (d1 / d3) * (nu1 * nu1 + nu2 * nu2) + nu1 * nu3 + (g / d3) * st + uhat_d[0] / d3
    return (f1, f2, f3, f4)


def z_field(zstate, d, nu3: float = 0.0, uhat_d=ZERO3, g: float = G_M_S2):
    """z-form: d/dt (z1, z2, z3, nu1, nu2) with zdot = z x (Sigma nu), for a given nu3 (rad/s)."""
    z1, z2, z3, nu1, nu2 = zstate
    d1, d3 = d[0], d[2]
    a = math.hypot(d1, d3)
    w1 = (-d3 * nu1 + d1 * nu3) / a
    w2 = nu2
    w3 = (d1 * nu1 + d3 * nu3) / a
    return (z2 * w3 - z3 * w2,
            z3 * w1 - z1 * w3,
            z1 * w2 - z2 * w1,
            -nu2 * nu3 - (g / a) * z2 + uhat_d[1] / a,
            (d1 / d3) * (nu1 * nu1 + nu2 * nu2) + nu1 * nu3 - (g / d3) * z1 + uhat_d[0] / d3)


def euler_field_k(state, d, k: float = 0.0, uhat_d=ZERO3, g: float = G_M_S2):
    """(22) closed with (26): nu3 = k nu1 (1 + nu2^2) (k = 0: nu3 = 0)."""
    return euler_field(state, d, nu3_action(state[2], state[3], k), uhat_d, g)


def z_field_k(zstate, d, k: float = 0.0, uhat_d=ZERO3, g: float = G_M_S2):
    """z-form closed with (26): nu3 = k nu1 (1 + nu2^2) (k = 0: nu3 = 0)."""
    return z_field(zstate, d, nu3_action(zstate[3], zstate[4], k), uhat_d, g)


def euler_jacobian_k(state, d, k: float = 0.0, g: float = G_M_S2):
    """Analytic Jacobian d(euler_field_k)/d(theta, psi, nu1, nu2) at any state (4x4 nested tuples).

    This is the Jacobian of the nonlinear vector field (chain rule through nu3(nu1, nu2) of (26)),
    not the closed forms (23)/(24); uhat_d is constant so it does not enter.
    """
    theta, psi, nu1, nu2 = state
    d1, d3 = d[0], d[2]
    a = math.hypot(d1, d3)
    a1, a3 = d1 / a, d3 / a
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    tt = st / ct
    sec2 = 1.0 / (ct * ct)
    n3 = k * nu1 * (1.0 + nu2 * nu2)
    n3_1 = k * (1.0 + nu2 * nu2)          # d nu3 / d nu1
    n3_2 = 2.0 * k * nu1 * nu2            # d nu3 / d nu2
    ga = d1 / d3                          # = -gamma
    j1 = (0.0,
          -a1 * nu1 * cp - nu2 * sp - a3 * n3 * cp,
          -a1 * sp - a3 * sp * n3_1,
          cp - a3 * sp * n3_2)
    c2 = a1 + a3 * tt * cp                # coefficient of nu3 in F2
    j2 = (sec2 * (a1 * nu1 * cp + nu2 * sp + a3 * cp * n3),
          tt * (-a1 * nu1 * sp + nu2 * cp - a3 * sp * n3),
          -a3 + a1 * tt * cp + c2 * n3_1,
          tt * sp + c2 * n3_2)
    j3 = ((g / a) * st * sp,
          -(g / a) * ct * cp,
          -nu2 * n3_1,
          -n3 - nu2 * n3_2)
    j4 = ((g / d3) * ct,
          0.0,
          2.0 * ga * nu1 + n3 + nu1 * n3_1,
          2.0 * ga * nu2 + nu1 * n3_2)
    return (j1, j2, j3, j4)


def required_thrust_n(z3: float, nu1: float, nu2: float, nu3: float, nu2dot: float, d,
                      mass_kg: float, uhat_d3: float = 0.0, g: float = G_M_S2) -> float:
    """The thrust lambda (N) the decoding (17) asks for (THEORY 4/6):

    lam = m [g z3 - uhat_d3 - d3 (nu1^2 + nu2^2) + d1 nu1 nu3 - d1 nu2dot], z3 = c theta c psi.
    """
    d1, d3 = d[0], d[2]
    return mass_kg * (g * z3 - uhat_d3 - d3 * (nu1 * nu1 + nu2 * nu2) + d1 * nu1 * nu3
                      - d1 * nu2dot)


# --------------------------------------------------------------------------------------------
# equilibria and Theorem 1 (THEORY 7)

EQUILIBRIA = ((0.0, 0.0, 0.0, 0.0), (0.0, math.pi, 0.0, 0.0))
"""The two equilibria (theta, psi, nu1, nu2) of (22) with uhat_d = 0 (also with (26))."""


def linearized_lambda_sq(d, eps: float = 0.0, equilibrium: int = 0,
                         g: float = G_M_S2) -> tuple[float, float]:
    """Closed-form squared eigenvalues (1/s^2) of the linearisation at EQUILIBRIA[equilibrium].

    Origin (23), with (26) of gain eps (eps = 0: nu3 = 0), THEORY 7 note:
        (s^2 - g/d3)(s^2 - g (d3^2 + eps d1^2)/(d3 alpha^2))
    (0, pi) (24): the same with both signs flipped: (s^2 + g/d3)(s^2 + g (d3^2 + eps d1^2)/(d3 alpha^2)).
    eps = 0 gives lambda1^2 = g/d3, lambda2^2 = g d3/alpha^2 (and their negatives at (0, pi)).
    """
    d1, d3 = d[0], d[2]
    a2 = d1 * d1 + d3 * d3
    l1 = g / d3
    l2 = g * (d3 * d3 + eps * d1 * d1) / (d3 * a2)
    if equilibrium == 0:
        return (l1, l2)
    if equilibrium == 1:
        return (-l1, -l2)
    raise ValueError(f"equilibrium: expected 0 or 1, got {equilibrium!r}")


def characteristic_polynomial(d, eps: float = 0.0, equilibrium: int = 0,
                              g: float = G_M_S2) -> tuple[float, float, float, float, float]:
    """Coefficients (s^4, s^3, s^2, s, 1) of the closed-form characteristic polynomial.

    With eps = 0 at the origin: s^4 - g (alpha^2 + d3^2)/(d3 alpha^2) s^2 + g^2/alpha^2
    (THEORY 7: the paper's printed constant term is wrong).
    """
    l1, l2 = linearized_lambda_sq(d, eps, equilibrium, g)
    return (1.0, 0.0, -(l1 + l2), 0.0, l1 * l2)


def classify(eigenvalues, rel_tol: float = 1e-7) -> str:
    """"unstable" if an eigenvalue has real part > tol, "center" if all lie on the imaginary
    axis (|Re| <= tol), else "stable"; tol = rel_tol * max(1, max |lambda|)."""
    eigs = [complex(e) for e in eigenvalues]
    tol = rel_tol * max([1.0] + [abs(e) for e in eigs])
    if any(e.real > tol for e in eigs):
        return "unstable"
    if all(abs(e.real) <= tol for e in eigs):
        return "center"
    return "stable"


@dataclass(frozen=True)
class EquilibriumReport:
    """One equilibrium of (22): state (theta, psi, nu1, nu2), eigenvalues of the Jacobian of the
    nonlinear field (sorted), closed-form lambda^2 (1/s^2), the thrust it needs (N), verdict."""
    state: tuple[float, float, float, float]
    eigenvalues: tuple[complex, ...]
    closed_form_lambda_sq: tuple[float, float]
    thrust_n: float
    verdict: str
    jacobian: tuple = field(repr=False, default=())


def _sorted_eigs(eigs) -> tuple[complex, ...]:
    return tuple(sorted((complex(e) for e in eigs), key=lambda e: (round(e.real, 9), e.imag)))


def analyze_equilibria(d, mass_kg: float, eps: float = 0.0,
                       g: float = G_M_S2) -> list[EquilibriumReport]:
    """Both equilibria of (22) with uhat_d = 0, nu3 = 0 (eps = 0) or (26) with gain eps.

    Eigenvalues come from numpy's eig of `euler_jacobian_k` evaluated at the equilibrium; the
    thrust from `required_thrust_n` (m g at the origin, -m g at (0, pi): reversed thrust).
    """
    import numpy as np

    d = check_tool(d)
    k = nu3_gain(d, eps)
    out = []
    for i, x in enumerate(EQUILIBRIA):
        jac = euler_jacobian_k(x, d, k, g)
        eigs = _sorted_eigs(np.linalg.eigvals(np.array(jac, dtype=float)))
        theta, psi, nu1, nu2 = x
        nu3 = nu3_action(nu1, nu2, k)
        nu2dot = euler_field(x, d, nu3, ZERO3, g)[3]
        lam = required_thrust_n(math.cos(theta) * math.cos(psi), nu1, nu2, nu3, nu2dot, d,
                                mass_kg, 0.0, g)
        out.append(EquilibriumReport(state=x, eigenvalues=eigs,
                                     closed_form_lambda_sq=linearized_lambda_sq(d, eps, i, g),
                                     thrust_n=lam, verdict=classify(eigs), jacobian=jac))
    return out


def theorem1_necessary_condition_met(d) -> bool:
    """Theorem 1: d3 < 0 (tool tip above the centre of mass) is necessary for stability of the
    origin of (22). Necessary, not sufficient (THEORY 7-8)."""
    return d[2] < 0.0


# --------------------------------------------------------------------------------------------
# the planar pitch motion (27) and its first integral (THEORY 8)

def planar_field(theta: float, theta_dot: float, d, g: float = G_M_S2) -> float:
    """(27): thetaddot = -gamma thetadot^2 + (g/d3) sin theta, rad/s^2 (the invariant set
    nu1 = 0, psi = 0, where nu2 = thetadot and (26) gives nu3 = 0)."""
    return -gamma(d) * theta_dot * theta_dot + (g / d[2]) * math.sin(theta)


def planar_particular_rate_sq(theta: float, d, g: float = G_M_S2) -> float:
    """w_p(theta) = -2 (g/d3)(cos theta - 2 gamma sin theta)/(1 + 4 gamma^2), rad^2/s^2.

    For d3 < 0 this is THEORY's 2 w0^2 (cos theta - 2 gamma sin theta)/(1 + 4 gamma^2),
    w0^2 = g/|d3|; the sign form here also holds for d3 > 0.
    """
    gm = gamma(d)
    return -2.0 * (g / d[2]) * (math.cos(theta) - 2.0 * gm * math.sin(theta)) / (1.0 + 4.0 * gm * gm)


def planar_first_integral(theta: float, theta_dot: float, d, g: float = G_M_S2) -> float:
    """First integral of (27): C = (thetadot^2 - w_p(theta)) e^{2 gamma theta}, rad^2/s^2.

    Along (27), thetadot^2 = w_p(theta) + C e^{-2 gamma theta}.
    """
    return (theta_dot * theta_dot - planar_particular_rate_sq(theta, d, g)) \
        * math.exp(2.0 * gamma(d) * theta)


def planar_dangerous_sign(d) -> int:
    """The sign of nu2 = thetadot that escapes directly: -sign(gamma) = sign(d1/d3) (for the
    paper's d1 > 0, d3 < 0: nu2 < 0, nose down). 0 if d1 = 0 (no finite-time escape)."""
    gm = gamma(d)
    return 0 if gm == 0.0 else (-1 if gm > 0.0 else 1)


def planar_escape_pitch_rate(d, g: float = G_M_S2) -> float | None:
    """v_crit, rad/s: from level attitude (theta = 0) with nu1 = psi = 0, pure pitch motion with
    thetadot(0) = sign * v0, sign = `planar_dangerous_sign(d)`, escapes in finite time iff
    v0 > v_crit.

    From the first integral: thetadot^2 = w_p(theta) + C e^{-2 gamma theta}; the motion toward
    the dangerous side (theta -> -sign(gamma) inf) never turns back iff C exceeds its value on
    the separatrix through the nearest saddle of (27) on that side, theta_s = -pi sign(gamma)
    for d3 < 0 (the inverted attitude). So v_crit^2 = w_p(0) - w_p(theta_s) e^{2 gamma theta_s}
    = 2 w0^2 (1 + e^{-2 pi |gamma|})/(1 + 4 gamma^2). For d3 > 0 level attitude is itself the
    saddle: v_crit = 0. None if d1 = 0 (gamma = 0: the pendulum rotates over the top, no escape).

    (By the same integral, a rate > v_crit in the other direction first swings back through level
    with the opposite rate and then escapes too, one swing later.)
    """
    gm = gamma(d)
    if gm == 0.0:
        return None
    if d[2] > 0.0:
        return 0.0
    theta_s = -math.pi if gm > 0.0 else math.pi
    c_s = -planar_particular_rate_sq(theta_s, d, g) * math.exp(2.0 * gm * theta_s)
    return math.sqrt(planar_particular_rate_sq(0.0, d, g) + c_s)


# --------------------------------------------------------------------------------------------
# simulation of the 4-D internal dynamics (z-form)

@dataclass(frozen=True)
class SimulationResult:
    """Outcome of `simulate`. Angles deg, rates rad/s, times s, thrust N."""
    initial_state: tuple[float, float, float, float]
    k: float
    duration_s: float
    escaped: bool
    escape_time_s: float | None
    t_end_s: float
    max_tilt_deg: float
    max_nu_rad_s: float          # max |nu| = max |omega|
    max_nu12_rad_s: float        # max |(nu1, nu2)|
    max_abs_nu3_rad_s: float
    min_thrust_n: float          # min of lambda along the run (negative: reversed thrust)
    max_unit_z_error: float      # max ||z| - 1|: integration accuracy
    n_steps: int


def simulate(d, initial_state, k: float = 0.0, duration_s: float = 10.0, *,
             uhat_d=ZERO3, mass_kg: float = 1.0, escape_rate_rad_s: float = ESCAPE_RATE_RAD_S,
             rtol: float = 1e-10, atol: float = 1e-10, sample_dt_s: float = 1e-3,
             g: float = G_M_S2) -> SimulationResult:
    """Integrate the z-form from (theta, psi, nu1, nu2) with nu3 = k nu1 (1 + nu2^2) (k = 0:
    nu3 = 0) and constant uhat_d, until duration_s or |nu| > escape_rate_rad_s (terminal event).

    scipy's DOP853 with tight tolerances; the maxima are taken over every solver step and a dense
    sampling every sample_dt_s. Deterministic (no randomness, no clock).
    """
    import numpy as np
    from scipy.integrate import solve_ivp

    d = check_tool(d)
    theta0, psi0, n10, n20 = (float(v) for v in initial_state)
    z0 = z_from_euler(theta0, psi0)
    x0 = [z0[0], z0[1], z0[2], n10, n20]
    uhat = tuple(float(u) for u in uhat_d)
    esc2 = escape_rate_rad_s * escape_rate_rad_s

    def rhs(_t, x):
        return z_field_k((float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4])),
                         d, k, uhat, g)

    def escape(_t, x):
        n1, n2 = float(x[3]), float(x[4])
        n3 = nu3_action(n1, n2, k)
        return n1 * n1 + n2 * n2 + n3 * n3 - esc2

    escape.terminal = True
    escape.direction = 1.0

    sol = solve_ivp(rhs, (0.0, float(duration_s)), x0, method="DOP853", rtol=rtol, atol=atol,
                    events=escape, dense_output=True)
    if sol.status == -1:
        raise RuntimeError(f"integration failed: {sol.message}")
    t_end = float(sol.t[-1])
    escaped = sol.status == 1 and len(sol.t_events[0]) > 0
    n_s = max(2, int(math.ceil(t_end / sample_dt_s)) + 1)
    ts = np.linspace(0.0, t_end, n_s)
    y = np.concatenate([sol.y, sol.sol(ts)], axis=1)
    z1, z2, z3, n1, n2 = y
    n3 = k * n1 * (1.0 + n2 * n2)
    zn = np.sqrt(z1 * z1 + z2 * z2 + z3 * z3)
    tilt = np.degrees(np.arccos(np.clip(z3 / zn, -1.0, 1.0)))
    nu12 = np.hypot(n1, n2)
    nu = np.sqrt(nu12 * nu12 + n3 * n3)
    # thrust (17): needs nu2dot from the field
    d1, d3 = d[0], d[2]
    nu2dot = (d1 / d3) * (n1 * n1 + n2 * n2) + n1 * n3 - (g / d3) * z1 + uhat[0] / d3
    lam = mass_kg * (g * z3 - uhat[2] - d3 * (n1 * n1 + n2 * n2) + d1 * n1 * n3 - d1 * nu2dot)
    return SimulationResult(
        initial_state=(theta0, psi0, n10, n20), k=k, duration_s=float(duration_s),
        escaped=bool(escaped), escape_time_s=float(sol.t_events[0][0]) if escaped else None,
        t_end_s=t_end, max_tilt_deg=float(tilt.max()), max_nu_rad_s=float(nu.max()),
        max_nu12_rad_s=float(nu12.max()), max_abs_nu3_rad_s=float(np.abs(n3).max()),
        min_thrust_n=float(lam.min()), max_unit_z_error=float(np.abs(zn - 1.0).max()),
        n_steps=int(sol.t.size - 1))
