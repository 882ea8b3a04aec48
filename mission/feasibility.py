"""The feasibility pass: can this mission fly at all, and where is it close to the edge? (issue 14)

What the keys mean together, in statics and geometry, before anything flies: `assess(m) ->
[Finding]` ("impossible" / "risky"), `require_feasible(m)` (MissionError on the first impossible
one, returns the risky ones). The checks: docs/DEVNOTES.md "mission/" and "Honest outcomes".
Pure; NED / FRD, SI. Phase timings from mission.timing (offboard.rules' too).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .model import G_M_S2, MissionError
from .surfaces import make_surface
from .timing import (APPROACH_SPEED_M_S, APPROACH_TIME_FRACTION, CREEP_SPEED_M_S,
                     FREE_MAX_SPEED_M_S, FREE_MAX_TILT_RAD,
                     HOLD_AFTER_HYBRID_S, STREAM_BEFORE_REQUEST_S, TAKEOFF_SETTLE_TIMEOUT_S,
                     approach_duration_s, move_duration_s)

__all__ = ["Finding", "assess", "require_feasible", "warning_lines", "push_pose", "plan_duration_s",
           "IMPOSSIBLE", "RISKY"]

IMPOSSIBLE = "impossible"
RISKY = "risky"

HOVER_MARGIN_RISKY = 1.3
"""max_thrust_n / (m g) below this is risky: free flight tilts up to 30 deg (1.15 m g) and needs
room to accelerate."""
THRUST_MARGIN_RISKY = 0.9
"""The push needs more than this fraction of max_thrust_n: risky (no room to control)."""
TILT_MARGIN_RISKY_DEG = 10.0
"""The push's tilt within this of max_tilt_deg: risky (the monitor aborts on the swing)."""
TORQUE_MARGIN_RISKY = 0.5
"""The contact moment needs more than this fraction of the torque available on an axis: risky."""
DRAG_SPEED_FRACTION_RISKY = 0.5
"""The free-flight peak speed above this fraction of the terminal speed at the free-flight tilt
limit ([vehicle] drag_n_s_m): risky."""
BODY_CLEARANCE_RISKY_M = 0.1
"""The body sphere closer than this to the surface while the tip touches it: risky."""
APPROACH_MAX_SPEED_M_S = 1.0
"""The approach reference faster than this (a far surface squeezed into the approach timeout):
impossible; the tip would hit the surface, not touch it."""
MAX_POSITION_M = 1e4
"""Positions beyond this are refused: the plant's watchdog stops at |pos| > 1e5 m and a go-to
that long never ends within a run limit."""
PATH_SAMPLES = 41
"""Points checked along the take-off column and the go-to line."""


class Finding(NamedTuple):
    """One result of the pass: level IMPOSSIBLE or RISKY, the key(s) it is about
    ("[vehicle] max_thrust_n"), and what is wrong with the numbers."""
    level: str
    keys: str
    text: str

    def line(self, source: str) -> str:
        tag = "" if self.level == IMPOSSIBLE else "warning: "
        return f"{source}: {tag}{self.keys}: {self.text}"


# ------------------------------------------------------------------ small vector helpers
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(a, k):
    return (a[0] * k, a[1] * k, a[2] * k)


def _norm(a):
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _rz(yaw, v):
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


# ------------------------------------------------------------------ the statics of the push
def push_pose(m):
    """The static push at the task's contact point: (n, thrust_n, tilt_rad, R, tau_frd_nm).

    n: the surface normal (NED, toward the free side) at the point nearest the start tip;
    thrust lambda = |m g e3 + f_d n| and body z b3 = (m g e3 + f_d n) / lambda (gravity, thrust
    -lambda b3 and the contact force f_d n on the tool balance); heading the start yaw;
    R = [b1 b2 b3] body FRD -> NED; tau = d x (R^T f_d n) the contact moment, body FRD N m."""
    surf = make_surface(m.surface)
    tip = m.task.start_tip_ned_m
    _, n0, n1, n2 = surf.h_n(tip[0], tip[1], tip[2])
    n = (n0, n1, n2)
    f_d = m.controller.force_desired_n
    w = m.vehicle.mass_kg * G_M_S2
    b = (f_d * n[0], f_d * n[1], w + f_d * n[2])
    lam = _norm(b)
    b3 = _scale(b, 1.0 / lam)
    tilt = math.acos(max(-1.0, min(1.0, b3[2])))
    yaw = m.plant.start_yaw_rad
    h1 = (math.cos(yaw), math.sin(yaw), 0.0)
    b2 = _cross(b3, h1)
    nb2 = _norm(b2)
    if nb2 < 1e-9:                       # b3 horizontal along the heading: any b2 will do
        b2 = (-math.sin(yaw), math.cos(yaw), 0.0)
    else:
        b2 = _scale(b2, 1.0 / nb2)
    b1 = _cross(b2, b3)
    R = ((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2]))
    fe = _scale(n, f_d)
    f_body = (_dot(b1, fe), _dot(b2, fe), _dot(b3, fe))      # R^T f_e
    tau = _cross(tuple(m.tool.tip_offset_frd_m), f_body)
    return n, lam, tilt, R, tau


def _mat_vec(R, v):
    return tuple(R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2] for i in range(3))


def torque_available_nm(m):
    """The body torque the rate loop can apply per axis (FRD, N m) and where it comes from."""
    if getattr(m.plant, "rate_controller", "") == "px4":
        try:
            from . import airframe
        except ImportError:                  # no PX4 airframe model in this build
            airframe = None
        if airframe is not None:
            tau = airframe.torque_per_unit_nm(m.vehicle)[:3]
            return tuple(float(x) for x in tau), ("[vehicle] max_thrust_n, arm_radius_m "
                                                  "(PX4 allocation)")
    return tuple(float(x) for x in m.vehicle.max_torque_nm), "[vehicle] max_torque_nm"


# ------------------------------------------------------------------ the phase plan in time
def _move_s(dist_m: float) -> float:
    return move_duration_s(dist_m)


def _approach_s(dist_m: float, timeout_s: float) -> float:
    """offboard.rules.approach_reference's minimum-jerk time for dist_m (then the creep)."""
    if dist_m <= 0.0:
        return 0.0
    return approach_duration_s(dist_m, APPROACH_TIME_FRACTION * timeout_s)


def _goto_target(m):
    """The centre of mass at the start pose (level, start heading), NED m."""
    tip = m.task.start_tip_ned_m
    return _sub(tip, _rz(m.plant.start_yaw_rad, m.tool.tip_offset_frd_m))


def _start_com(m):
    p = m.plant
    s = p.start_position_ned_m
    if p.start == "ground":
        return (s[0], s[1], -m.vehicle.landing_gear_height_m)
    return tuple(s)


def plan_duration_s(m):
    """(nominal, worst) simulated duration of the phase plan, s, and the nominal parts
    [(phase, s)]. Nominal: the references' durations (offboard.rules); worst: every phase on its
    timeout (take-off settle, approach_timeout_s, land_timeout_s)."""
    t, c = m.task, m.controller
    parts = [("preflight", STREAM_BEFORE_REQUEST_S)]
    worst = STREAM_BEFORE_REQUEST_S
    p = _start_com(m)
    if "takeoff" in t.phases:
        p1 = (p[0], p[1], -t.takeoff_altitude_m)
        d = _move_s(_norm(_sub(p1, p)))
        parts.append(("takeoff", d))
        worst += d + TAKEOFF_SETTLE_TIMEOUT_S
        p = p1
    if "goto" in t.phases:
        p1 = _goto_target(m)
        d = _move_s(_norm(_sub(p1, p))) + t.goto_duration_s
        parts.append(("goto", d))
        worst += d
        p = p1
    hybrid = [ph for ph in ("approach", "force", "retreat") if ph in t.phases]
    if "approach" in t.phases or "force" in t.phases:
        surf = make_surface(m.surface)
        tip = _add(p, _rz(m.plant.start_yaw_rad, m.tool.tip_offset_frd_m))
        h = surf.h_n(tip[0], tip[1], tip[2])[0]
        dist = h - c.approach_h_star_m
        creep = c.contact_on_n / c.approach_kp / CREEP_SPEED_M_S
        d = _approach_s(dist, t.approach_timeout_s) + min(creep, t.approach_timeout_s)
        parts.append(("approach", min(d, t.approach_timeout_s)))
        worst += t.approach_timeout_s
    if "force" in t.phases:
        parts.append(("force", t.force_duration_s))
        worst += t.force_duration_s
    if "retreat" in t.phases:
        d = c.force_ramp_time_s + t.retreat_duration_s
        parts.append(("retreat", d))
        worst += d
    if hybrid:
        parts.append(("hold", HOLD_AFTER_HYBRID_S))
        worst += HOLD_AFTER_HYBRID_S
    if "land" in t.phases:
        height = max(0.0, -p[2] - m.vehicle.landing_gear_height_m)
        d = height / m.plant.land_speed_m_s + 1.0
        parts.append(("land", d))
        worst += t.land_timeout_s
    nominal = sum(d for _, d in parts)
    return nominal, max(worst, nominal), parts


# ------------------------------------------------------------------ the pass
def assess(m, scope: str = "mission") -> list[Finding]:
    """Every finding of the pass, impossible ones first (see the module doc).

    scope "mission": everything (check, fly, offboard); "plant": what the plant alone needs
    (`aerotool plant` flown by MAVSDK or QGroundControl follows no phase plan): magnitudes and
    the start state."""
    out: list[Finding] = []
    bad = lambda keys, text: out.append(Finding(IMPOSSIBLE, keys, text))   # noqa: E731
    risky = lambda keys, text: out.append(Finding(RISKY, keys, text))      # noqa: E731
    v, c, t, p = m.vehicle, m.controller, m.task, m.plant
    d = tuple(m.tool.tip_offset_frd_m)
    w = v.mass_kg * G_M_S2
    phases = t.phases if scope == "mission" else ()
    flies = bool(phases)
    pushes = "force" in phases
    touches = pushes or "approach" in phases
    surf = make_surface(m.surface)
    R_ARM = v.arm_radius_m

    def h_at(y):
        return surf.h_n(y[0], y[1], y[2])[0]

    # ---- magnitudes
    for keys, vec in (("[plant] start_position_ned_m", p.start_position_ned_m),
                      ("[task] start_tip_ned_m", t.start_tip_ned_m),
                      ("[surface] point_ned_m", m.surface.point_ned_m),
                      ("[surface] center_ned_m", m.surface.center_ned_m)):
        if max(abs(x) for x in vec) > MAX_POSITION_M:
            bad(keys, f"{_fmt(vec)} m is farther than {MAX_POSITION_M:g} m from the origin "
                      f"(the plant's watchdog bound is 1e5 m)")
    if pushes and c.force_desired_n <= c.contact_off_n:
        bad("[controller] force_desired_n",
            f"f_d = {c.force_desired_n:g} N <= contact_off_n = {c.contact_off_n:g} N: (15) would "
            f"switch itself off at its own target")

    # ---- hover
    if flies or (p.start == "hover" and scope == "mission"):
        ratio = v.max_thrust_n / w
        if v.max_thrust_n <= w:
            bad("[vehicle] max_thrust_n",
                f"{v.max_thrust_n:g} N <= the weight m g = {w:.2f} N (mass_kg = {v.mass_kg:g}): "
                f"the vehicle cannot leave the ground")
        elif ratio < HOVER_MARGIN_RISKY:
            risky("[vehicle] max_thrust_n",
                  f"{v.max_thrust_n:g} N is only {ratio:.2f} x the weight {w:.2f} N "
                  f"(< {HOVER_MARGIN_RISKY:g}: little room to tilt and accelerate)")

    # ---- drag: the free-flight references peak at FREE_MAX_SPEED_M_S; holding a horizontal
    # speed v against -kdv v needs the tilt atan(kdv v / (m g)), climbing at v the thrust
    # m g + kdv v. The horizontal terminal speed at the free-flight tilt limit:
    # v_t = m g tan(FREE_MAX_TILT_RAD) / kdv.
    kdv = v.drag_n_s_m
    if flies and kdv > 0.0:
        v_t = w * math.tan(FREE_MAX_TILT_RAD) / kdv
        climb = w + kdv * FREE_MAX_SPEED_M_S
        if FREE_MAX_SPEED_M_S >= v_t:
            bad("[vehicle] drag_n_s_m",
                f"{kdv:g} N s/m: at the free-flight tilt limit "
                f"{math.degrees(FREE_MAX_TILT_RAD):g} deg the vehicle's terminal speed is "
                f"{v_t:.3f} m/s < the references' peak {FREE_MAX_SPEED_M_S:g} m/s")
        elif climb > v.max_thrust_n:
            bad("[vehicle] drag_n_s_m, max_thrust_n",
                f"climbing at {FREE_MAX_SPEED_M_S:g} m/s against the drag needs "
                f"{climb:.2f} N > max_thrust_n = {v.max_thrust_n:g} N")
        elif FREE_MAX_SPEED_M_S > DRAG_SPEED_FRACTION_RISKY * v_t:
            risky("[vehicle] drag_n_s_m",
                  f"{kdv:g} N s/m: the references' peak {FREE_MAX_SPEED_M_S:g} m/s is "
                  f"{100 * FREE_MAX_SPEED_M_S / v_t:.0f} % of the terminal speed {v_t:.3f} m/s "
                  f"at the free-flight tilt limit (little room to correct)")

    # A tool below the centre of mass (d3 > 0) escapes before it pushes (Theorem 1): such a
    # mission shows the escape (mission/paper/tool_below*.toml), so what the push would need is a
    # warning there, not a refusal.
    theorem1 = d[2] > 0.0
    if theorem1 and touches:
        risky("[tool] tip_offset_frd_m",
              f"d3 = {d[2]:g} m > 0 (tool tip below the centre of mass): by Theorem 1 the "
              f"internal dynamics are unstable in the hybrid phases; expect an escape (abort)")
    push_bad = (lambda keys, text: risky(keys, "cannot push: " + text)) if theorem1 else bad

    # ---- the push: thrust, tilt, contact moment
    if pushes:
        n, lam, tilt, R, tau = push_pose(m)
        tilt_deg = math.degrees(tilt)
        f_d = c.force_desired_n
        if lam > v.max_thrust_n:
            bad("[controller] force_desired_n, [vehicle] max_thrust_n",
                f"pushing f_d = {f_d:g} N needs a thrust of {lam:.2f} N (weight {w:.2f} N) > "
                f"max_thrust_n = {v.max_thrust_n:g} N")
        elif lam > THRUST_MARGIN_RISKY * v.max_thrust_n:
            risky("[controller] force_desired_n, [vehicle] max_thrust_n",
                  f"pushing f_d = {f_d:g} N needs a thrust of {lam:.2f} N, "
                  f"{100 * lam / v.max_thrust_n:.0f} % of max_thrust_n = {v.max_thrust_n:g} N")
        if tilt_deg >= c.max_tilt_deg:
            bad("[controller] force_desired_n, max_tilt_deg",
                f"pushing f_d = {f_d:g} N against the surface normal {_fmt(n)} needs a tilt of "
                f"{tilt_deg:.1f} deg >= max_tilt_deg = {c.max_tilt_deg:g} deg")
        elif tilt_deg > c.max_tilt_deg - TILT_MARGIN_RISKY_DEG:
            risky("[controller] force_desired_n, max_tilt_deg",
                  f"pushing f_d = {f_d:g} N needs a tilt of {tilt_deg:.1f} deg, within "
                  f"{TILT_MARGIN_RISKY_DEG:g} deg of max_tilt_deg = {c.max_tilt_deg:g} deg")
        avail, src = torque_available_nm(m)
        for i, axis in enumerate("xyz"):
            need = abs(tau[i])
            if need > avail[i]:
                push_bad("[tool] tip_offset_frd_m, [controller] force_desired_n",
                    f"the contact moment |d x f_d| about body {axis} is {need:.3f} N m at the "
                    f"push attitude > the {avail[i]:.3f} N m available ({src})")
                break
            if need > TORQUE_MARGIN_RISKY * avail[i]:
                risky("[tool] tip_offset_frd_m, [controller] force_desired_n",
                      f"the contact moment about body {axis} is {need:.3f} N m, "
                      f"{100 * need / avail[i]:.0f} % of the {avail[i]:.3f} N m available ({src})")

    # ---- the start
    com0 = _start_com(m)
    yaw = p.start_yaw_rad
    dw = _rz(yaw, d)
    tip0 = _add(com0, dw)
    where = "[plant] start_position_ned_m" + (", start" if p.start == "ground" else "")
    h_body0 = h_at(com0)
    if h_body0 < R_ARM:
        bad(where, f"the vehicle starts inside or touching the surface: h at the centre of mass "
                   f"{com0[0]:.3f}, {com0[1]:.3f}, {com0[2]:.3f} m is {h_body0:.4f} m < "
                   f"arm_radius_m = {R_ARM:g} m")
    elif h_at(tip0) <= 0.0:
        bad(where + ", [tool] tip_offset_frd_m",
            f"the tool tip starts inside the surface (h = {h_at(tip0):.4f} m at "
            f"{_fmt(tip0)} m NED)")
    if p.start == "ground" and tip0[2] > 0.0:
        bad("[tool] tip_offset_frd_m, [vehicle] landing_gear_height_m",
            f"standing on its gear the tool tip would be {tip0[2]:.3f} m below the ground "
            f"(d3 = {d[2]:g} m > landing_gear_height_m = {v.landing_gear_height_m:g} m): the "
            f"vehicle would stand on its tool; give it landing gear longer than d3 or start = "
            f"\"hover\"")

    # ---- take-off column, go-to line, start pose
    def path(keys, a, b, what):
        for k in range(PATH_SAMPLES):
            x = k / (PATH_SAMPLES - 1)
            q = _add(a, _scale(_sub(b, a), x))
            hb, ht = h_at(q), h_at(_add(q, dw))
            if hb < R_ARM:
                bad(keys, f"{what} passes the body through the surface: h at the centre of "
                          f"mass {_fmt(q)} m is {hb:.4f} m < arm_radius_m = {R_ARM:g} m")
                return
            if ht <= 0.0:
                bad(keys, f"{what} passes the tool tip through the surface (h = {ht:.4f} m with "
                          f"the centre of mass at {_fmt(q)} m)")
                return
    p_now = com0
    if "takeoff" in phases:
        p1 = (com0[0], com0[1], -t.takeoff_altitude_m)
        if t.takeoff_altitude_m <= v.landing_gear_height_m:
            risky("[task] takeoff_altitude_m",
                  f"{t.takeoff_altitude_m:g} m <= landing_gear_height_m = "
                  f"{v.landing_gear_height_m:g} m: the take-off does not leave the ground")
        if h_body0 >= R_ARM:
            path("[task] takeoff_altitude_m, [plant] start_position_ned_m", com0, p1,
                 "the take-off column")
        p_now = p1
    if "goto" in phases:
        g = _goto_target(m)
        tip = t.start_tip_ned_m
        ht = h_at(tip)
        hb = h_at(g)
        if ht <= 0.0:
            bad("[task] start_tip_ned_m",
                f"the start pose puts the tool tip inside the surface: h = {ht:.4f} m at "
                f"{_fmt(tip)} m NED (it must be on the free side, h > 0)")
        elif hb < R_ARM:
            bad("[task] start_tip_ned_m, [tool] tip_offset_frd_m",
                f"the start pose puts the body into the surface: h at the centre of mass "
                f"{_fmt(g)} m is {hb:.4f} m < arm_radius_m = {R_ARM:g} m")
        elif g[2] + v.landing_gear_height_m >= 0.0 or tip[2] >= 0.0:
            bad("[task] start_tip_ned_m",
                f"the start pose is not above the ground: centre of mass z = {g[2]:.3f} m "
                f"(gear {v.landing_gear_height_m:g} m), tip z = {tip[2]:.3f} m (NED, ground z = 0)")
        elif h_body0 >= R_ARM:
            path("[task] start_tip_ned_m", p_now, g, "the go-to line")
        p_now = g

    # ---- reach and the body while the tip touches
    if touches:
        tip = _add(p_now, dw)
        h_tip, n0, n1, n2 = surf.h_n(tip[0], tip[1], tip[2])
        dist = h_tip - c.approach_h_star_m
        if dist > 0.0:
            t_a = _approach_s(dist, t.approach_timeout_s)
            speed = 1.875 * dist / t_a
            if speed > APPROACH_MAX_SPEED_M_S:
                bad("[task] start_tip_ned_m, approach_timeout_s",
                    f"the surface is {h_tip:.3f} m from the start tip: the approach would cover "
                    f"it in {t_a:.2f} s at a peak speed of {speed:.2f} m/s > "
                    f"{APPROACH_MAX_SPEED_M_S:g} m/s (out of reach)")
            elif speed > APPROACH_SPEED_M_S * 1.001:
                risky("[task] start_tip_ned_m, approach_timeout_s",
                      f"the surface is {h_tip:.3f} m from the start tip: the approach runs at "
                      f"{speed:.2f} m/s (> {APPROACH_SPEED_M_S:g} m/s) to make approach_timeout_s "
                      f"= {t.approach_timeout_s:g} s")
        n = (n0, n1, n2)
        contact = _sub(tip, _scale(n, h_tip))            # the tip's foot point on the surface
        hb_level = h_at(_sub(contact, dw))
        if hb_level < R_ARM - 1e-9:
            push_bad("[tool] tip_offset_frd_m, [vehicle] arm_radius_m",
                f"the body sphere reaches the surface before the tip: with the tip on the surface "
                f"(level) h at the centre of mass is {hb_level:.4f} m < arm_radius_m = "
                f"{R_ARM:g} m")
        else:
            if hb_level - R_ARM < BODY_CLEARANCE_RISKY_M:
                risky("[tool] tip_offset_frd_m, [vehicle] arm_radius_m",
                      f"with the tip on the surface (level) the body sphere is only "
                      f"{hb_level - R_ARM:.3f} m from it (< {BODY_CLEARANCE_RISKY_M:g} m): a "
                      f"swing of the internal dynamics collides")
            if pushes:
                _, _, tilt, R, _ = push_pose(m)
                hb_push = h_at(_sub(contact, _mat_vec(R, d)))
                if hb_push - R_ARM < BODY_CLEARANCE_RISKY_M:
                    risky("[tool] tip_offset_frd_m, [controller] force_desired_n",
                          f"at the push attitude ({math.degrees(tilt):.1f} deg tilt) the body "
                          f"sphere clears the surface by {hb_push - R_ARM:.3f} m "
                          f"(< {BODY_CLEARANCE_RISKY_M:g} m; < 0 is a collision)")

    # ---- time
    if flies:
        nominal, worst, parts = plan_duration_s(m)
        limit = m.run.max_duration_s
        detail = ", ".join(f"{ph} {s:.1f}" for ph, s in parts)
        if nominal > limit and m.run.time_limit_ends_run:
            risky("[run] max_duration_s, time_limit_ends_run",
                  f"{limit:g} s < the phase plan's nominal {nominal:.1f} s: the run limit ends "
                  f"it, as asked")
        elif nominal > limit:
            bad("[run] max_duration_s",
                f"{limit:g} s < the phase plan's nominal {nominal:.1f} s ({detail} s): the run "
                f"would be cut off")
        elif worst > limit:
            risky("[run] max_duration_s",
                  f"{limit:g} s < the phase plan's {worst:.1f} s with every timeout used "
                  f"(nominal {nominal:.1f} s)")

    out.sort(key=lambda f: f.level != IMPOSSIBLE)
    return out


def require_feasible(m, source: str | None = None, scope: str = "mission") -> list[Finding]:
    """Raise MissionError (one line: source, key(s), numbers) on the first impossible finding;
    return the risky ones. scope: see `assess`."""
    src = source or m.path or "<mission>"
    found = assess(m, scope)
    for f in found:
        if f.level == IMPOSSIBLE:
            raise MissionError(f.line(src))
    return found


def warning_lines(findings, source: str) -> list[str]:
    """The one-line warnings of risky findings."""
    return [f.line(source) for f in findings if f.level == RISKY]
