"""`aerotool analyze --tool D1,D2,D3`: the internal dynamics (22) of a tool offset.

Equilibria (0,0,0,0) and (0,pi,0,0) with Jacobian eigenvalues, the closed forms beside them, the
thrust each needs and a verdict; Theorem 1's necessary condition; the planar pitch-rate escape
threshold (27); optionally a simulation of the 4-D internal dynamics with nu3 = 0 or the
nu3-action (26). docs/THEORY.md sections 5-8. The math is in offboard.internal_dynamics.
"""

from __future__ import annotations

import json
import math
import sys

from aerotool.mission.model import G_M_S2, Controller, Vehicle

_DEFAULT_MASS_KG = Vehicle().mass_kg
_DEFAULT_EPS = Controller().nu3_eps
_DEFAULT_DURATION_S = 10.0


class _Usage(Exception):
    """A user mistake: one line, exit 2."""


def add_arguments(p) -> None:
    p.add_argument("--tool", metavar="D1,D2,D3",
                   help="tool-tip offset d in body FRD, m, e.g. 0.35,0,-0.3 (d2 must be 0, "
                        "d3 != 0; negative values as they are: --tool -0.2,0,-0.3)")
    p.add_argument("--mass", metavar="M", default=None,
                   help=f"vehicle mass, kg, for the thrust (default {_DEFAULT_MASS_KG:g})")
    p.add_argument("--simulate", metavar="THETA,PSI,NU1,NU2", default=None,
                   help="integrate the 4-D internal dynamics (z-form, uhat_d = 0) from this state "
                        "(rad, rad, rad/s, rad/s; e.g. --simulate -0.1,0,0,0)")
    p.add_argument("--nu3", metavar="none|stabilize", default="none",
                   help="nu3 = 0 (none, default) or the nu3-action (26) nu3 = k nu1 (1 + nu2^2), "
                        "k = eps * gamma (stabilize)")
    p.add_argument("--eps", metavar="E", default=None,
                   help=f"epsilon of (26), > 0 (default {_DEFAULT_EPS:g}; THEORY 8: eps > 1 "
                        f"is needed)")
    p.add_argument("--duration", metavar="S", default=None,
                   help=f"simulated time, s (default {_DEFAULT_DURATION_S:g}; escape is "
                        f"|omega| > 500 rad/s)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def _numbers(text: str, n: int, flag: str, what: str) -> tuple[float, ...]:
    s = text.strip().strip("[]()")
    parts = [x.strip() for x in s.split(",")] if s else []
    try:
        vals = tuple(float(x) for x in parts)
    except ValueError:
        raise _Usage(f"{flag}: expected {n} comma-separated numbers {what}, got {text!r}")
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise _Usage(f"{flag}: expected {n} comma-separated finite numbers {what}, got {text!r}")
    from aerotool.mission.model import MAX_ABS_NUMBER
    if any(abs(v) > MAX_ABS_NUMBER for v in vals):
        raise _Usage(f"{flag}: expected numbers with |x| <= {MAX_ABS_NUMBER:g} (as in a mission "
                     f"file) {what}, got {text!r}")
    return vals


def _positive(text, flag: str, what: str, default: float) -> float:
    if text is None:
        return default
    try:
        v = float(text)
    except ValueError:
        raise _Usage(f"{flag}: expected a number ({what}), got {text!r}")
    if not (math.isfinite(v) and v > 0.0):
        raise _Usage(f"{flag}: expected a finite number > 0 ({what}), got {text!r}")
    return v


def _parse(args):
    from aerotool.offboard.internal_dynamics import InternalDynamicsError, check_tool

    if args.tool is None:
        raise _Usage("--tool D1,D2,D3 is required (tool-tip offset in body FRD, m)")
    d = _numbers(args.tool, 3, "--tool", "d1,d2,d3 in m")
    from aerotool.mission.model import MAX_ABS_NUMBER, tool_offset_error
    err = tool_offset_error(d)
    if err:
        raise _Usage(f"--tool: {err}")          # the mission file's rule ([tool] tip_offset_frd_m)
    try:
        d = check_tool(d)
    except InternalDynamicsError as e:
        raise _Usage(f"--tool: {e}")
    mass = _positive(args.mass, "--mass", "kg", _DEFAULT_MASS_KG)
    if mass > MAX_ABS_NUMBER:
        raise _Usage(f"--mass: expected at most {MAX_ABS_NUMBER:g} kg, got {args.mass!r}")
    if args.nu3 not in ("none", "stabilize"):
        raise _Usage(f"--nu3: expected none or stabilize, got {args.nu3!r}")
    eps = _positive(args.eps, "--eps", "epsilon of (26)", _DEFAULT_EPS)
    if eps > MAX_ABS_NUMBER:
        raise _Usage(f"--eps: expected at most {MAX_ABS_NUMBER:g}, got {args.eps!r}")
    duration = _positive(args.duration, "--duration", "s", _DEFAULT_DURATION_S)
    if duration > 1e4:
        raise _Usage(f"--duration: expected at most 10000 s, got {args.duration!r}")
    x0 = None
    if args.simulate is not None:
        x0 = _numbers(args.simulate, 4, "--simulate", "theta,psi,nu1,nu2 (rad, rad, rad/s, rad/s)")
    return d, mass, eps, duration, x0


def _eq_json(reports) -> list[dict]:
    return [{"state": list(r.state),
             "eigenvalues": [[e.real, e.imag] for e in r.eigenvalues],
             "closed_form_lambda_sq": list(r.closed_form_lambda_sq),
             "thrust_n": r.thrust_n,
             "verdict": r.verdict} for r in reports]


def _sim_json(res, nu3_mode: str, eps: float, eq26, escape_rate_rad_s: float) -> dict:
    out = {"initial_state": list(res.initial_state),
           "nu3": nu3_mode,
           "eps": eps if nu3_mode == "stabilize" else None,
           "k": res.k,
           "duration_s": res.duration_s,
           "escape_rate_rad_s": escape_rate_rad_s,
           "escaped": res.escaped,
           "escape_time_s": res.escape_time_s,
           "t_end_s": res.t_end_s,
           "max_tilt_deg": res.max_tilt_deg,
           "max_nu_rad_s": res.max_nu_rad_s,
           "max_nu12_rad_s": res.max_nu12_rad_s,
           "max_abs_nu3_rad_s": res.max_abs_nu3_rad_s,
           "min_thrust_n": res.min_thrust_n}
    if eq26 is not None:
        out["equilibria_with_nu3_action"] = _eq_json(eq26)
    return out


def _fmt_eig(e: complex) -> str:
    if abs(e.real) <= 1e-9 * max(1.0, abs(e)):
        return f"{e.imag:+.6g}i"
    if abs(e.imag) <= 1e-9 * max(1.0, abs(e)):
        return f"{e.real:+.6g}"
    return f"{e.real:+.6g}{e.imag:+.6g}i"


def _print_equilibria(reports, mass: float, label: str) -> None:
    names = ("(theta, psi, nu1, nu2) = (0, 0, 0, 0): level",
             "(theta, psi, nu1, nu2) = (0, pi, 0, 0): upside down")
    for name, r in zip(names, reports):
        l1, l2 = r.closed_form_lambda_sq
        print(f"equilibrium {name}  [{label}]")
        print(f"  eigenvalues (Jacobian of (22)): {', '.join(_fmt_eig(e) for e in r.eigenvalues)}")
        print(f"  closed form: lambda1^2 = {l1:.6g} 1/s^2, lambda2^2 = {l2:.6g} 1/s^2")
        print(f"  thrust needed: {r.thrust_n:.6g} N ({r.thrust_n / (mass * G_M_S2):+.3g} m g)")
        extra = ("real eigenvalue > 0" if r.verdict == "unstable" else
                 "all on the imaginary axis: a linear center, undamped; the linearisation does "
                 "not decide Lyapunov stability" if r.verdict == "center" else "")
        print(f"  verdict: {r.verdict}" + (f" ({extra})" if extra else ""))


def run(args) -> int:
    try:
        d, mass, eps, duration, x0 = _parse(args)
    except _Usage as e:
        print(f"aerotool analyze: {e}", file=sys.stderr)
        return 2

    from aerotool.offboard import internal_dynamics as idyn

    eq = idyn.analyze_equilibria(d, mass, 0.0)
    stabilize = args.nu3 == "stabilize"
    eq26 = idyn.analyze_equilibria(d, mass, eps) if stabilize else None
    th1 = idyn.theorem1_necessary_condition_met(d)
    v_crit = idyn.planar_escape_pitch_rate(d)
    sign = idyn.planar_dangerous_sign(d)
    k = idyn.nu3_gain(d, eps) if stabilize else 0.0
    res = idyn.simulate(d, x0, k, duration, mass_kg=mass) if x0 is not None else None

    if args.json:
        out = {"tool": list(d), "alpha": idyn.alpha(d), "equilibria": _eq_json(eq),
               "theorem1_necessary_condition_met": th1,
               "planar_escape_pitch_rate_rad_s": v_crit}
        if res is not None:
            out["simulation"] = _sim_json(res, args.nu3, eps, eq26, idyn.ESCAPE_RATE_RAD_S)
        print(json.dumps(out))
        return 0

    d1, _, d3 = d
    print(f"internal dynamics (22) for the tool offset d = [{d1:g}, 0, {d3:g}] m (body FRD)")
    print(f"  alpha = {idyn.alpha(d):.6g} m, gamma = -d1/d3 = {idyn.gamma(d):.6g}, "
          f"mass {mass:g} kg, g = {G_M_S2:g} m/s^2")
    print()
    _print_equilibria(eq, mass, "nu3 = 0")
    if eq26 is not None:
        print()
        _print_equilibria(eq26, mass, f"with (26), eps = {eps:g}, k = {k:.6g}")
    print()
    where = "tip above" if d3 < 0 else "tip below"
    print(f"Theorem 1 (d3 < 0 is necessary for stability of the origin): "
          f"{'met' if th1 else 'NOT met'} (d3 = {d3:g} m: {where} the centre of mass)"
          + ("; necessary, not sufficient" if th1 else ""))
    if v_crit is None:
        print("planar pitch motion (27) (nu1 = psi = 0, from level): no finite-time escape "
              "(d1 = 0: gamma = 0)")
    elif v_crit == 0.0:
        dirn = "nu2 < 0 (nose down)" if sign < 0 else "nu2 > 0 (nose up)"
        print(f"planar pitch motion (27) (nu1 = psi = 0, from level): level attitude is a "
              f"saddle (d3 > 0); any pitch rate escapes in finite time, directly in the "
              f"dangerous direction {dirn}")
    else:
        dirn = "nu2 < 0 (nose down)" if sign < 0 else "nu2 > 0 (nose up)"
        print(f"planar pitch motion (27) (nu1 = psi = 0, from level): escapes in finite time "
              f"iff |nu2(0)| > {v_crit:.4g} rad/s; dangerous direction {dirn} escapes directly, "
              f"the other sign after one swing back through level")
    if res is not None:
        print()
        law = (f"(26) eps = {eps:g}, k = {k:.6g}" if stabilize else "nu3 = 0")
        th, ps, n1, n2 = res.initial_state
        print(f"simulation (z-form, uhat_d = 0, {law}) from (theta, psi, nu1, nu2) = "
              f"({th:g}, {ps:g}, {n1:g}, {n2:g}), {res.duration_s:g} s, escape at |omega| > 500 rad/s")
        if res.escaped:
            print(f"  ESCAPES at t = {res.escape_time_s:.4g} s (max tilt before: "
                  f"{res.max_tilt_deg:.1f} deg)")
        else:
            print(f"  bounded: max tilt {res.max_tilt_deg:.1f} deg, max |nu| "
                  f"{res.max_nu_rad_s:.4g} rad/s, max |nu3| {res.max_abs_nu3_rad_s:.4g} rad/s, "
                  f"min thrust {res.min_thrust_n:.4g} N "
                  f"({res.min_thrust_n / (mass * G_M_S2):+.3g} m g)")
    return 0
