"""The feasibility pass: can this mission fly at all, and where is it close to the edge? (issues
14, 22)

What the keys mean together, in statics and geometry, before anything flies: `assess(m) ->
[Finding]` ("impossible" / "risky" / "note"), `require_feasible(m)` (MissionError on the first
impossible one, returns the others). A model of the flight: "ok" should mean it completes and
passes review's bars. The checks: docs/DEVNOTES.md "mission/", "Honest outcomes" and "The
envelope"; the rules as formulas with their sources: docs/envelope.md. Pure; NED / FRD, SI.
Phase timings from mission.timing (offboard.rules' too).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .model import G_M_S2, MissionError
from .heading import (HEADING_FORCE, HEADING_HELD, HEADING_MODE_NAMES, HEADING_NORMAL,
                      planned_yaw_rad, push_heading_rad, wrap_pi)
from .surfaces import make_surface
from .timing import (APPROACH_SPEED_M_S, APPROACH_TIME_FRACTION, CREEP_SPEED_M_S,
                     FREE_MAX_SPEED_M_S, FREE_MAX_TILT_RAD,
                     HOLD_AFTER_HYBRID_S, STREAM_BEFORE_REQUEST_S, TAKEOFF_SETTLE_TIMEOUT_S,
                     approach_duration_s, goto_duration_s, move_duration_s)

__all__ = ["Finding", "PushSample", "push_path", "contact_point", "assess", "require_feasible", "warning_lines", "push_pose", "plan_duration_s",
           "IMPOSSIBLE", "RISKY"]

IMPOSSIBLE = "impossible"
RISKY = "risky"
NOTE = "note"
"""A key that has no effect in this mission (e.g. [vehicle] max_torque_nm under PX4's loop): said,
but no prediction of failure (check's "ok" stands)."""

HOVER_MARGIN_RISKY = 1.3
"""max_thrust_n / (m g) below this is risky: free flight tilts up to 30 deg (1.15 m g) and needs
room to accelerate."""
THRUST_MARGIN_RISKY = 0.9
"""The push needs more than this fraction of max_thrust_n: risky (no room to control)."""
TILT_MARGIN_RISKY_DEG = 10.0
"""The push's tilt within this of max_tilt_deg: risky (the monitor aborts on the swing)."""
TILT_SWING_DEG = {"px4": 10.0, "paper": 12.0, "pid": 16.0}
"""... per rate loop (issue 22): the internal dynamics' first swing after the force ramp goes
this far beyond the static push tilt (the largest along push_path). Measured on the envelope
suites with wall.toml's controller of 2026-12-25, completed runs on a contact with zeta >= 0.18
(CONTACT_DAMPING_RISKY): PX4's loop up to 7.1 deg (96 runs), the paper's up to 11.5 deg (101
runs). pid keeps the old 16 (not measured)."""
TILT_SWING_RINGING_DEG = {"px4": 15.0, "paper": 22.0, "pid": 22.0}
"""... on a contact that rings (zeta < CONTACT_DAMPING_RISKY): the force loop's ringing drives the
internal dynamics. Measured, completed runs: PX4's loop up to 14.9 deg (87 runs), the paper's up
to 21.3 deg (94 runs); the seed-7777 draw, flown as the held-out figure of the first
recalibration, aborted two paper runs with no other finding this way (zeta 0.139 and 0.164: a
static 23.3 deg that swung 22.5 deg, and 33.6 deg), which set the paper's 22."""
DRAG_SPEED_FRACTION_RISKY = 0.5
"""The free-flight peak speed above this fraction of the terminal speed at the free-flight tilt
limit ([vehicle] drag_n_s_m): risky."""
BODY_CLEARANCE_RISKY_M = 0.1
"""The body sphere closer than this to the surface at the push attitude along the force phase:
risky."""
BODY_CLEARANCE_LEVEL_RISKY_M = 0.04
"""The body sphere closer than this to the surface with the tip on it at level attitude (the
touch-down): risky. Measured on the envelope suites: the 74 runs with 0.050-0.099 m (the old
bar, 0.1 m) passed unless another finding failed them; fig3_tool_above's 0.030 m stays
warned."""
BODY_CLEARANCE_LEVEL_FAST_RAMP_RISKY_M = 0.1
"""The same bar when `[controller] force_ramp_time_s` is shorter than CLEARANCE_RAMP_MEASURED_S:
the 0.04 m above was measured only with wall.toml's 2 s ramp. A faster ramp swings the body
further: issue 14's tool [0.25, 0, -0.35] (0.05 m level clearance) with the paper's 1 s ramp
touches the wall (0.0473 mm deep, aborted) and with 2 s completes, the tangential gains either
way (tests/system/test_honest_outcomes.py). The old bar, 0.1 m, foretold it."""
CLEARANCE_RAMP_MEASURED_S = 2.0
"""The shortest force ramp BODY_CLEARANCE_LEVEL_RISKY_M was measured with, s."""
APPROACH_MAX_SPEED_M_S = 1.0
"""The approach reference faster than this (a far surface squeezed into the approach timeout):
impossible; the tip would hit the surface, not touch it."""
MAX_POSITION_M = 1e4
"""Positions beyond this are refused: the plant's watchdog stops at |pos| > 1e5 m and a go-to
that long never ends within a run limit."""
PATH_SAMPLES = 41
"""Points checked along the take-off column and the go-to line."""
PUSH_SAMPLES = 61
"""Instants of the force phase at which the push's wrench is checked (push_path)."""
MOTOR_HEADROOM = 0.02
"""The PX4 loop: a motor's thrust fraction in the static push above 1 - this or below this is
risky: the hybrid laws' transients (the force ramp, tracking, internal damping, the force
sensor's noise through (15)) need room around the static point. Measured on the envelope suites
with wall.toml's controller of 2026-12-25: of the 26 PX4 runs with a motor within 6 % of an end
(the old bar, set with the softer (13)) 19 passed and the 7 that failed were all warned of the
force noise too; within 2 %: 5 passed, 3 failed."""
FOLLOW_SWING_IMPOSSIBLE_DEG = 40.0
"""PX4's loop: a push whose heading must follow the contact force (holding it needs more yaw
than the rotors' drag gives) and swings by more than this at a reversal of the friction
(2 atan(mu f_d / |f_h|) on a wall, 44 deg at mu 0.4) is refused. Measured (the envelope suites
and mission/sweeps/cal_friction*.toml, 137 such PX4 runs): above 40 deg 85 of 85 failed, 66 of
them aborted (a collision or the tilt), MC_AIRMODE 2 alike; the passes reached 38 deg. The
paper loop (a 1 N m clamp, no rotors) passes some of them (mu 0.5 on the wall): a warning."""
FOLLOW_SWING_RISKY_DEG = 2.0
"""A push heading that follows the contact force (push_heading_mode HEADING_FORCE) and turns
through more than this along the push is warned (measured: every such run on the suite had
tangential RMS 7.7-65 mm, the vehicle turning about the tip at the friction's reversals)."""

BOX_TORQUE_RISKY = 0.92
"""The paper / pid loops (torque clamped per axis at [vehicle] max_torque_nm): the push's roll or
pitch torque above this fraction of the clamp is risky (above 1: refused). Measured on the
envelope suites: pitch at 90-91 % passed (4 runs), at 100 % aborted on the tilt, and
fig3_tool_above at 6 N (94 %) aborts (tests/system/test_paper_missions.py). The yaw axis
is not warned below the clamp: every push held at 96-100 % of it passed (sphere, cylinder, long
tools: 8 runs; beyond it the heading turns, push_heading_mode). Was 0.9 on every axis."""
V_CRIT_RISKY_RAD_S = 2.0
"""The planar escape threshold v_crit of (27) (THEORY 8) below this is risky: the push's
transients kick the pitch rate by about 1 rad/s (max |omega| 1.05 rad/s on the default mission),
and a rate beyond v_crit escapes (tilt abort).
With the internal damping scaled for the tool's well ([controller] internal_damping_v_crit_rad_s
> 0, internal_damping_for_tool) this rule gives way to V_CRIT_RATIO_RISKY."""
V_CRIT_RATIO_RISKY = 0.2
"""With the internal damping scaled for the well's depth (c ~ 1 / v_crit^2), the escape follows
the well's shape: (27)'s v_crit / w0 = sqrt(2 (1 + e^(-2 pi |gamma|)) / (1 + 4 gamma^2)), w0 =
sqrt(g / |d3|), a function of gamma = -d1 / d3 alone. Below this it is risky. Measured on
mission/sweeps/cal_tool.toml (d1 0.6-0.8, d3 -0.15..-0.45, both loops, mu 0.05 and 0.2): every
tool with v_crit / w0 <= 0.175 (gamma >= 4: d3 = -0.15) aborted on the tilt through both loops,
every one with >= 0.218 (gamma <= 3.2) completed, passing through both unless the yaw was beyond
the rotors; v_crit itself did not order them (1.37 rad/s passed, 1.42 aborted)."""
FORCE_BAR_PCT = 2.0
"""review's force bar: the true normal force's RMS error <= 2 % of f_d (aerotool.review)."""
TANGENTIAL_BAR_M = 0.005
"""review's tangential bar: RMS |q_l - q_d| <= 5 mm."""
NOISE_GAIN_MAX = {"px4": 1.7, "paper": 1.4, "pid": 1.7}
"""The true force's RMS error that the force sensor's noise alone causes, per unit of its
standard deviation, per rate loop, for the wall's tool height (-d3 = NOISE_REF_HEIGHT_M) and
mass (NOISE_REF_MASS_KG); scaled by max(0.5, (-d3 / 0.3 m) (m / 1.5 kg)) (noise_gain). The force
law (15) acts on f_h = f + noise, and the loops feed the measured force into the contact moment
d x f they compensate (offboard.kernels.rate_command), so the noise shakes the attitude by ~ |d3|
sigma and the thrust ~ m g turns that into a force on the surface ~ m g |d3| sigma. Measured
with wall.toml's controller of 2026-12-25 (the noise part of the true force's error over
force_noise_n): a regression on the random draws gave exponents 1.2 / 1.5 on -d3 and 0.6 / 1.2
on m (px4 / paper); with the factor, the gains that leave no failed force bar unwarned on the
tuning suites (envelope.toml, the draws 22, 2022, 4242, 7777, 9191, cal_friction, cal_tool) are
1.6 (px4) and 1.4 (paper) (1.7: a margin of 1.08 on the least-warned failure); a gain without
the factor (the old 2.3 / 1.8) warned 39 / 38 runs that passed there, with it 19 / 22."""
NOISE_REF_HEIGHT_M = 0.3
"""The tool height -d3 at which NOISE_GAIN_MAX holds (wall.toml's tool)."""
NOISE_REF_MASS_KG = 1.5
"""The mass at which NOISE_GAIN_MAX holds (wall.toml's vehicle)."""


TRACKING_LAG_S = {"px4": 0.015, "paper": 0.008, "pid": 0.015}
"""The rate loop's own lag behind the moving reference, s: the tangential RMS error is estimated
as (TRACKING_LAG_S + LATENCY_LAG_GAIN x (latency + jitter)) x the RMS speed of q_d, against the
5 mm bar. Measured with wall.toml's controller of 2026-12-25 (tangential (13) k 16 / b 8 / k_i 4)
on mission/sweeps/cal_link.toml (the wall, latency 0-80 ms, the sine at 15.7 / 6 / 4 s): PX4's
loop 1.7 / 3.5 / 3.9 mm at 0.083 / 0.206 / 0.315 m/s RMS without latency, 5.6 / 5.9 mm at 10 ms
for the two fast sines, 6.8 mm at 60 ms for the wall's; the paper's 1.2 / 2.4 / 3.0 mm, 5.2 /
6.0 mm at 25 ms for the fast sines. The pair (lag, gain) per loop is the one that puts every
point of that grid on the right side of the bar (px4 15 ms with gain 1.0, paper 8 ms with 0.7;
the old 30 / 25 ms were measured with the softer (13) k 4 / b 4 / k_i 0)."""
LATENCY_LAG_GAIN = {"px4": 1.0, "paper": 0.7, "pid": 1.0}
"""How much of the link's latency + jitter adds to the tracking lag, per rate loop (see
TRACKING_LAG_S): PX4's loop acts on a tip position that is the latency old, so the whole delay
adds (1.0); the paper's ideal rate loop lets 0.7 of it through (the grid's slopes: 0.31-0.5 mm
per ms per m/s against PX4's 0.7-1.0)."""
LINK_LATENCY_UNSTABLE_S = 0.07
"""[link] latency + jitter at or beyond this (s) is risky whatever the trajectory: the force and
attitude loops lose their phase margin (cal_link.toml: 60 ms completes through both loops with
the force within 1.8 %; 80 ms aborts the paper loop on the tilt and fails PX4's force bar at
3.5-28.6 %)."""
LINK_LOSS_RISKY = 0.1
"""[link] loss_fraction above this is risky (the suite: 5 % passes, 20 % fails both)."""
CONTACT_DAMPING_RISKY = 0.18
"""The contact mode's damping ratio zeta = (force_b + contact damping) / (2 sqrt(K_e m)) below
which the force loop (15) rings on the surface. It enters the force estimate (no warning of its
own) twice: the sensor noise through (15) reaches the true force through that resonance, and
white noise through a mode of damping zeta comes out with an RMS ~ 1 / sqrt(zeta), so the noise
gain is NOISE_GAIN_MAX x sqrt(CONTACT_DAMPING_RISKY / zeta) below it; and the ringing adds an
error of its own, CONTACT_RING_K m g, in quadrature. Measured on the envelope suites (completed
runs, the friction floor removed): the noise gain stays within NOISE_GAIN_MAX above zeta 0.18
and grows to 3.4-3.5 (px4) / 3.1 (paper) below 0.16; without noise the true force keeps an
excess of up to 0.006 m g below 0.18 and none above. As a warning of its own (the old rule,
zeta < 0.18) it passed 44-49 of the 62-65 runs it warned per random draw."""
RINGING_TOOL_HEIGHT_M = 0.25
"""A ringing contact (zeta < CONTACT_DAMPING_RISKY) with the tool tip less than this above the
centre of mass (-d3) is risky on its own: measured, the runs of the random draws that failed
with no other finding (seeds 7777 and 9191, each the held-out draw of a rule set here: two
paper-loop tilt aborts after swings of 22-27 deg, one PX4 run at 8.2 mm tangential, one
paper abort at a static 33.6 deg) all had -d3 = 0.205-0.236 m; with -d3 >= 0.25 m no ringing
run failed without another finding in the six draws. The old rule warned every zeta < 0.18:
44-49 of its 62-65 warnings per draw passed."""
CONTACT_RING_K = 0.0045
"""The ringing contact's own true-force RMS error, a fraction of m g (see CONTACT_DAMPING_RISKY).
Single runs reached an excess of 0.006 m g and passed. 0.003, the smallest that left no failed
force bar unwarned on the tuning suites, let one through on the seed-6161 draw (the held-out
draw of that rule set: paper loop, 2.02 % against an estimate of 1.61 %, the ringing's part
0.047 N); 0.0045 leaves none on the eight draws flown (envelope.toml, seeds 22, 2022, 4242, 7777,
9191, 5151, 6161), at 3-7 points of the warnings' precision."""
FORCE_FLOOR_K = 0.045
"""The true force's RMS error without sensor noise: about FORCE_FLOOR_K mu m g / f_d (N): the
tip's stick and slip under friction shake the normal force, more so the more weight each newton
of push carries (measured on the envelope suites without noise: 0.019 N at f_d 6 N, mu 0.2;
0.05-0.07 N at f_d 2-3.4 N, mu 0.2-0.32). Added to the noise's part in quadrature."""
HOVER_SAG_RISKY_M = 0.1
"""A hover throttle that leaves the free flight this far low (or high) is risky (the go-to and
the approach start off their points)."""


def noise_gain(m) -> float:
    """The sensor noise's gain onto the true force (NOISE_GAIN_MAX, its tool-height and mass
    factor, and sqrt(CONTACT_DAMPING_RISKY / zeta) on a ringing contact), dimensionless."""
    c, v = m.controller, m.vehicle
    g = NOISE_GAIN_MAX.get(m.plant.rate_controller, NOISE_GAIN_MAX["px4"])
    h = abs(m.tool.tip_offset_frd_m[2])
    g *= max(0.5, (h / NOISE_REF_HEIGHT_M) * (v.mass_kg / NOISE_REF_MASS_KG))
    zeta = (c.force_b_n_s_m + m.surface.damping_n_s_m) / (
        2.0 * math.sqrt(m.surface.stiffness_n_m * v.mass_kg))
    return g * (math.sqrt(CONTACT_DAMPING_RISKY / zeta) if zeta < CONTACT_DAMPING_RISKY else 1.0)


class Finding(NamedTuple):
    """One result of the pass: level IMPOSSIBLE or RISKY, the key(s) it is about
    ("[vehicle] max_thrust_n"), and what is wrong with the numbers."""
    level: str
    keys: str
    text: str

    def line(self, source: str) -> str:
        tag = {IMPOSSIBLE: "", RISKY: "warning: "}.get(self.level, "note: ")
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
    -lambda b3 and the contact force f_d n on the tool balance); heading the planned one
    (mission.heading.planned_yaw_rad);
    R = [b1 b2 b3] body FRD -> NED; tau = d x (R^T f_d n) the contact moment, body FRD N m."""
    surf = make_surface(m.surface)
    tip = m.task.start_tip_ned_m
    _, n0, n1, n2 = surf.h_n(tip[0], tip[1], tip[2])
    n = (n0, n1, n2)
    f_d = m.controller.force_desired_n
    w = m.vehicle.mass_kg * G_M_S2
    b = (f_d * n[0], f_d * n[1], w + f_d * n[2])
    lam, tilt, R = _body_from(b, planned_yaw_rad(m))
    b1 = (R[0][0], R[1][0], R[2][0])
    b2 = (R[0][1], R[1][1], R[2][1])
    b3 = (R[0][2], R[1][2], R[2][2])
    fe = _scale(n, f_d)
    f_body = (_dot(b1, fe), _dot(b2, fe), _dot(b3, fe))      # R^T f_e
    tau = _cross(tuple(m.tool.tip_offset_frd_m), f_body)
    return n, lam, tilt, R, tau


def _mat_vec(R, v):
    return tuple(R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2] for i in range(3))


class PushSample(NamedTuple):
    """The static push at one instant of the force phase (`push_path`)."""
    t_s: float
    tip: tuple              # the contact point q_d(t) on the surface, NED m
    n: tuple                # the surface normal there (toward the free side), NED
    friction_n: tuple       # Coulomb friction on the tip, NED N (against the tip's sliding)
    thrust_n: float         # lambda = |m g e3 + f_d n + friction + m a|, N
    tilt_rad: float
    R: tuple                # body FRD -> NED at the held heading
    tau_rotor_nm: tuple     # the torque the rotors must give: -d x R^T (f_d n + friction), FRD
    yaw_rad: float = 0.0    # the heading flown there (held, or following the contact force)


def _body_from(b, yaw):
    """(lambda, tilt, R) with body z along b / |b| and the heading yaw (push_pose's rule)."""
    lam = _norm(b)
    b3 = _scale(b, 1.0 / lam) if lam > 1e-9 else (0.0, 0.0, 1.0)   # no thrust: say level
    tilt = math.acos(max(-1.0, min(1.0, b3[2])))
    h1 = (math.cos(yaw), math.sin(yaw), 0.0)
    b2 = _cross(b3, h1)
    nb2 = _norm(b2)
    b2 = (-math.sin(yaw), math.cos(yaw), 0.0) if nb2 < 1e-9 else _scale(b2, 1.0 / nb2)
    b1 = _cross(b2, b3)
    R = ((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2]))
    return lam, tilt, R


def contact_point(m):
    """Where the approach puts the tip on the surface: the foot, along the normal, of the start
    tip of the go-to's pose (the start pose at the planned heading), NED m."""
    surf = make_surface(m.surface)
    tip = m.task.start_tip_ned_m
    h, n0, n1, n2 = surf.h_n(tip[0], tip[1], tip[2])
    return _sub(tip, _scale((n0, n1, n2), h))


def push_heading_mode(m) -> int:
    """The push's heading the controller flies (mission.heading.HEADING_*; [controller]
    yaw_follows_contact, nu3_mode = "yaw"; offboard.core sets it, check uses the same): held at
    the planned one unless holding it along the push (push_path) asks more than the rate loop's
    actuators give at all (px4: an exact motor fraction outside [0, 1], what check refuses for a
    held heading; paper / pid: the yaw moment above [vehicle] max_torque_nm); then facing the
    surface normal at the tip if that fits (a curved surface: a smooth turn), else following the
    contact force if that asks less (friction: the tool along the force, no moment on yaw)."""
    c = m.controller
    if not (c.yaw_follows_contact and c.nu3_mode == "yaw" and "force" in m.task.phases):
        return HEADING_HELD
    if m.plant.rate_controller == "px4":
        from . import allocation

        mx = allocation.mixer(m.vehicle)

        def need(path):                  # > 0: a motor outside [0, 1]
            return max(max(max(u) - 1.0, -min(u)) for u in (
                exact_motor_fractions(mx, s.tau_rotor_nm, s.thrust_n) for s in path))
    else:
        lim = m.vehicle.max_torque_nm[2]

        def need(path):                  # > 0: the yaw moment beyond the clamp
            return max(abs(s.tau_rotor_nm[2]) for s in path) / lim - 1.0
    held = need(push_path(m, PUSH_SAMPLES, HEADING_HELD))
    if held <= 0.0:
        return HEADING_HELD
    if need(push_path(m, PUSH_SAMPLES, HEADING_NORMAL)) <= 0.0:
        return HEADING_NORMAL
    return HEADING_FORCE if need(push_path(m, PUSH_SAMPLES, HEADING_FORCE)) < held \
        else HEADING_HELD


def follows_contact(m) -> bool:
    """The push's heading is not held at the planned one (push_heading_mode)."""
    return push_heading_mode(m) != HEADING_HELD


def push_path(m, samples: int = 61, follow: int | None = None):
    """The static push along the force phase's trajectory (THEORY 3: the tip on the surface at
    q_d(t), the force f_d along -n, the heading held at the planned one,
    mission.heading.planned_yaw_rad, as the controller turns to it in the go-to and nu3_mode =
    yaw holds it): at each sample, Coulomb friction mu f_d against the tip's sliding velocity
    (regularised below stick_velocity_m_s as the plant's contact), the thrust and attitude that
    balance gravity, the contact force and the trajectory's acceleration (m g e3 + f_e + m a =
    lambda b3), and the torque -d x R^T f_e the rotors must give to hold that attitude.
    follow: the heading's mode (mission.heading.HEADING_*: held, facing the normal at q_d(t),
    along f_e; False / True: held / along f_e); None: as the controller flies it
    (push_heading_mode).
    [PushSample]."""
    from .trajectories import make_trajectory

    surf = make_surface(m.surface)
    c0 = contact_point(m)
    q0 = surf.q_l(c0)
    traj = make_trajectory(m.task, q0)
    f_d = m.controller.force_desired_n
    mu = m.surface.friction_coefficient
    v_stick = m.surface.stick_velocity_m_s
    mass = m.vehicle.mass_kg
    d = tuple(m.tool.tip_offset_frd_m)
    yaw0 = planned_yaw_rad(m)
    mode = (push_heading_mode(m) if follow is None else
            HEADING_FORCE if follow is True else int(follow))
    out = []
    dur = m.task.force_duration_s
    eps = 1e-3
    for k in range(samples):
        t = dur * k / (samples - 1)
        q, qd, qdd = traj.at(t)
        p = surf.point(q)
        p1 = surf.point((q[0] + eps * qd[0], q[1] + eps * qd[1]))
        v = _scale(_sub(p1, p), 1.0 / eps)                      # tip velocity, NED m/s
        pa = surf.point((q[0] + eps * qdd[0], q[1] + eps * qdd[1]))
        a = _scale(_sub(pa, p), 1.0 / eps)                      # tangential acceleration
        n, _, _ = surf.frame(q)
        sp = _norm(v)
        fr = (0.0, 0.0, 0.0) if sp < 1e-12 else _scale(v, -mu * f_d * min(1.0, sp / v_stick) / sp)
        fe = _add(_scale(n, f_d), fr)                            # the surface's force on the tip
        b = _add((0.0, 0.0, mass * G_M_S2), _sub(fe, _scale(a, mass)))
        yaw = push_heading_rad(mode, d[0], d[1], fe[0], fe[1], n[0], n[1], yaw0)
        lam, tilt, R = _body_from(b, yaw)
        fb = tuple(R[0][i] * fe[0] + R[1][i] * fe[1] + R[2][i] * fe[2] for i in range(3))
        tau = _cross(d, fb)
        out.append(PushSample(t, p, n, fr, lam, tilt, R, _scale(tau, -1.0), yaw))
    return out


def planar_escape_rate(d, g: float = G_M_S2):
    """v_crit (rad/s) of the planar internal dynamics (27) from level attitude: THEORY 8,
    v_crit^2 = 2 w0^2 (1 + e^{-2 pi |gamma|}) / (1 + 4 gamma^2), w0^2 = g / |d3|, gamma = -d1/d3
    (offboard.internal_dynamics.planar_escape_pitch_rate has the derivation; mission/ may not
    import offboard/, tests/mission/test_feasibility.py holds the two equal). None for d1 = 0 (no
    finite-time escape), 0 for d3 > 0 (Theorem 1: level is a saddle)."""
    d1, d3 = d[0], d[2]
    if d1 == 0.0:
        return None
    if d3 > 0.0:
        return 0.0
    gm = -d1 / d3
    w0sq = g / abs(d3)
    return math.sqrt(2.0 * w0sq * (1.0 + math.exp(-2.0 * math.pi * abs(gm))) / (1.0 + 4.0 * gm * gm))


def internal_damping_for_tool(m) -> float:
    """The internal damping the controller flies, 1/s: [controller] internal_damping_1_s, scaled
    by (V / v_crit)^2 when [controller] internal_damping_v_crit_rad_s = V > 0 and the tool's
    planar escape threshold v_crit (planar_escape_rate, (27)) is below V. The escape happens
    when the internal dynamics' kinetic energy ~ nu^2 / 2 from the push's transients exceeds the
    well's depth ~ v_crit^2 / 2; the injected damping removes that energy at a rate
    proportional to it, so keeping the same margin against the escape needs the damping to
    grow as the well's depth shrinks: c ~ 1 / v_crit^2. V is the v_crit of the tool the
    constant was chosen for (wall.toml: 3.2 rad/s, its tool's 3.19): that tool and every tool
    with a deeper well keep the constant."""
    c = m.controller
    base = c.internal_damping_1_s
    ref = c.internal_damping_v_crit_rad_s
    if ref <= 0.0 or base <= 0.0:
        return base
    vc = planar_escape_rate(tuple(m.tool.tip_offset_frd_m))
    if vc is None or vc <= 0.0 or vc >= ref:
        return base
    return base * (ref / vc) ** 2


def exact_motor_fractions(mixer, tau_nm, thrust_n):
    """The motor thrust fractions u* that give exactly the body torque tau_nm (FRD N m) and the
    collective thrust thrust_n (N): u* = M c, M PX4's normalised mix and c the demand in PX4's
    normalised units (mission.allocation.mixer). For a quad the four numbers are the only ones
    that do; any outside [0, 1] means the rotors cannot give that wrench at all."""
    mix, _eff_n, unit = mixer
    c = (tau_nm[0] / unit[0], tau_nm[1] / unit[1], tau_nm[2] / unit[2], thrust_n / unit[3])
    return tuple(sum(mix[i][a] * c[a] for a in range(4)) for i in range(len(mix)))


def yaw_capacity_nm(mixer, tau_nm, thrust_n, iterations: int = 40) -> float:
    """The largest |tau_z| (N m, FRD) the rotors give both ways with the roll and pitch torque of
    tau_nm and the collective thrust thrust_n kept exactly, every motor fraction u* = M c in
    [0, 1] (exact_motor_fractions; PX4's allocation gives up yaw beyond it). 0 if the roll,
    pitch and thrust alone do not fit. Bisection on |tau_z| (u* is linear in it)."""
    def fits(tz):
        return all(all(-1e-9 <= x <= 1.0 + 1e-9 for x in exact_motor_fractions(
            mixer, (tau_nm[0], tau_nm[1], sg * tz), thrust_n)) for sg in (1.0, -1.0))
    if not fits(0.0):
        return 0.0
    lo, hi = 0.0, 1.0
    while fits(hi) and hi < 1e6:
        lo, hi = hi, 2.0 * hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def _trajectory_speed_rms(m, samples: int = 201) -> float:
    """RMS speed of the tip's reference q_d(t) on the surface over the force phase, m/s."""
    from .trajectories import make_trajectory

    surf = make_surface(m.surface)
    q0 = surf.q_l(contact_point(m))
    traj = make_trajectory(m.task, q0)
    eps = 1e-4
    acc = 0.0
    for k in range(samples):
        q, qd, _ = traj.at(m.task.force_duration_s * k / (samples - 1))
        a = surf.point(q)
        b = surf.point((q[0] + eps * qd[0], q[1] + eps * qd[1]))
        acc += (_norm(_sub(b, a)) / eps) ** 2
    return math.sqrt(acc / samples)


def set_in_file(m):
    """{section: {key, ...}} the mission's own text sets (empty for a mission built in code)."""
    import tomllib

    try:
        data = tomllib.loads(m.text) if m.text else {}
    except tomllib.TOMLDecodeError:
        return {}
    return {k: set(v) for k, v in data.items() if isinstance(v, dict)}


def _push_rules(m, risky, push_bad, theorem1) -> None:
    """The push along the force phase (issue 22): the wrench through the rate loop's actuators,
    the body's clearance, the escape threshold, the force sensor's noise, the tracking lag."""
    from . import allocation

    v, c, p = m.vehicle, m.controller, m.plant
    rc = p.rate_controller
    d = tuple(m.tool.tip_offset_frd_m)
    follow = push_heading_mode(m)
    path = push_path(m, PUSH_SAMPLES, follow)
    surf = make_surface(m.surface)
    mu, f_d = m.surface.friction_coefficient, c.force_desired_n
    keys = ("[controller] force_desired_n, [tool] tip_offset_frd_m, [surface] "
            "friction_coefficient, [plant] start_yaw_rad")

    def where(s):
        fr = _norm(s.friction_n)
        held = (HEADING_MODE_NAMES[follow] + ", at" if follow else
                "held at" if c.nu3_mode == "yaw" else "from")
        return (f"at t = {s.t_s:.1f} s of the force phase (tip {_fmt(s.tip)} m, heading {held} "
                f"{math.degrees(s.yaw_rad):.0f} deg{f', friction {fr:.2f} N' if fr else ''})"
                f" the push needs a torque {_fmt(s.tau_rotor_nm)} N m (FRD) and a thrust "
                f"{s.thrust_n:.2f} N")

    if rc == "px4":
        mx = allocation.mixer(v)
        worst, worst_s, worst_u = 0.0, None, None
        for s in path:
            u = exact_motor_fractions(mx, s.tau_rotor_nm, s.thrust_n)
            over = max(max(u) - 1.0, -min(u))          # > 0: outside [0, 1]
            if worst_s is None or over > worst:
                worst, worst_s, worst_u = over, s, u
        s, u = worst_s, worst_u
        k = max(range(4), key=lambda i: max(u[i] - 1.0, -u[i]))
        # only the yaw out of reach, and the controller does not hold the heading
        # (nu3_mode zero / stabilize): the vehicle turns about the tool instead; a warning
        yaw_only = c.nu3_mode != "yaw" and all(
            -1e-6 <= x <= 1.0 + 1e-6 for s_ in path for x in exact_motor_fractions(
                mx, (s_.tau_rotor_nm[0], s_.tau_rotor_nm[1], 0.0), s_.thrust_n))
        if worst > 1e-6 and yaw_only:
            risky(keys + ", [controller] nu3_mode",
                  f"motor {k + 1} would run at {100 * u[k]:.0f} % for the yaw alone ({where(s)}): "
                  f"with nu3_mode = \"{c.nu3_mode}\" the heading is not held, so the vehicle "
                  f"will turn; expect the tip to slide and the bars to fail")
        elif worst > 1e-6:
            a, tau, thr = allocation.allocate_wrench(v, m.px4.MC_AIRMODE, s.tau_rotor_nm,
                                                     s.thrust_n, mx)
            push_bad(keys + ", [vehicle] max_thrust_n",
                     f"motor {k + 1} would run at {100 * u[k]:.0f} %: {where(s)}, which the "
                     f"rotors cannot give (PX4's allocation with MC_AIRMODE = "
                     f"{m.px4.MC_AIRMODE} gives {_fmt(tau)} N m and {thr:.2f} N)")
        elif worst > -MOTOR_HEADROOM:
            risky(keys + ", [vehicle] max_thrust_n",
                  f"motor {k + 1} at {100 * u[k]:.0f} % leaves less than "
                  f"{100 * MOTOR_HEADROOM:.0f} % of its range to the controller ({where(s)}): "
                  f"expect saturation (PX4 gives up yaw, then thrust) and a tilt abort or a "
                  f"failed bar")
    else:
        lim = tuple(v.max_torque_nm)
        worst, worst_s, worst_i = 0.0, None, 0
        for s in path:
            for i in range(3):
                r = abs(s.tau_rotor_nm[i]) / lim[i]
                if worst_s is None or r > worst:
                    worst, worst_s, worst_i = r, s, i
        s, i = worst_s, worst_i
        need = abs(s.tau_rotor_nm[i])
        rp = max(abs(s_.tau_rotor_nm[j]) / lim[j] for s_ in path for j in (0, 1))
        if worst > 1.0 and c.nu3_mode != "yaw" and rp <= 1.0:
            risky("[tool] tip_offset_frd_m, [controller] force_desired_n, nu3_mode",
                  f"the contact moment about body z is {need:.3f} N m > the {lim[i]:.3f} N m "
                  f"available ([vehicle] max_torque_nm; {where(s)}): with nu3_mode = "
                  f"\"{c.nu3_mode}\" the heading is not held, so the vehicle will turn; expect "
                  f"the tip to slide and the bars to fail")
        elif worst > 1.0:
            push_bad("[tool] tip_offset_frd_m, [controller] force_desired_n",
                     f"the contact moment |d x f_e| about body {'xyz'[i]} is {need:.3f} N m > "
                     f"the {lim[i]:.3f} N m available ([vehicle] max_torque_nm): {where(s)}")
        elif rp > BOX_TORQUE_RISKY:
            s, i = max(((s_, j) for s_ in path for j in (0, 1)),
                       key=lambda x: abs(x[0].tau_rotor_nm[x[1]]) / lim[x[1]])
            need, worst = abs(s.tau_rotor_nm[i]), rp
            risky("[tool] tip_offset_frd_m, [controller] force_desired_n",
                  f"the contact moment about body {'xyz'[i]} is {need:.3f} N m, "
                  f"{100 * worst:.0f} % of the {lim[i]:.3f} N m available ([vehicle] "
                  f"max_torque_nm; {where(s)})")

    # the heading following the contact force: each reversal of the friction (and a turning
    # normal) swings it, and the tip slides while the vehicle turns about it
    if follow != HEADING_HELD:
        yaws = [s_.yaw_rad for s_ in path]
        swing = max(abs(wrap_pi(b - a)) for a in yaws for b in yaws)
        if follow == HEADING_FORCE and swing > math.radians(FOLLOW_SWING_RISKY_DEG):
            held_path = push_path(m, PUSH_SAMPLES, HEADING_HELD)
            need = max(abs(s_.tau_rotor_nm[2]) for s_ in held_path)
            if rc == "px4":
                mx = allocation.mixer(v)
                cap = min(yaw_capacity_nm(mx, s_.tau_rotor_nm, s_.thrust_n) for s_ in held_path)
                src = "the rotors give at most"
                why = "a physical limit of the rotors' drag, not the controller's"
            else:
                cap = v.max_torque_nm[2]
                src = "[vehicle] max_torque_nm allows"
                why = "the plant's clamp"
            izz = v.inertia_kg_m2[2]
            t_turn = 2.0 * math.sqrt(swing * izz / cap) if cap > 0.0 else math.inf
            if rc == "px4" and math.degrees(swing) > FOLLOW_SWING_IMPOSSIBLE_DEG:
                push_bad("[surface] friction_coefficient, [controller] force_desired_n, [tool] "
                         "tip_offset_frd_m",
                         f"mu = {mu:g} at f_d = {f_d:g} N: holding the heading needs {need:.2f} N "
                         f"m of yaw and the rotors give at most {cap:.2f} N m (PX4's allocation, "
                         f"MC_AIRMODE = {m.px4.MC_AIRMODE}), and following the contact force "
                         f"swings the heading {math.degrees(swing):.0f} deg at the friction's "
                         f"reversals (> {FOLLOW_SWING_IMPOSSIBLE_DEG:g} deg: every such push "
                         f"through PX4's loop failed, most aborted)")
            else:
                risky(keys + ", [controller] yaw_follows_contact",
                      f"holding the planned heading needs up to {need:.2f} N m of yaw (the contact "
                      f"moment, friction mu f_d at the tool's lever) and {src} {cap:.2f} N m along "
                      f"the push ({why}), so "
                      f"the push's heading follows the contact force (the tool along it: no moment "
                      f"on yaw), turning through {math.degrees(swing):.0f} deg along the push (the "
                      f"friction's reversals swing it at once; at {cap:.2f} N m the turn takes at "
                      f"least 2 sqrt(swing I_zz / tau) = {t_turn:.2f} s); the tip slides while the "
                      f"vehicle turns (the suites: 4.7-254 mm tangential RMS through both loops, "
                      f"aborts through PX4's): expect the tangential bar to fail or an abort")


    # the body sphere along the push (the attitude follows the normal and the friction)
    R_ARM = v.arm_radius_m
    low = min(path, key=lambda s: surf.h_n(*_sub(s.tip, _mat_vec(s.R, d)))[0])
    hb = surf.h_n(*_sub(low.tip, _mat_vec(low.R, d)))[0] - R_ARM
    if hb < 0.0:
        push_bad("[tool] tip_offset_frd_m, [vehicle] arm_radius_m, [task] trajectory",
                 f"at t = {low.t_s:.1f} s of the force phase (tip {_fmt(low.tip)} m) the body "
                 f"sphere is {-hb:.3f} m inside the surface at the push attitude "
                 f"({math.degrees(low.tilt_rad):.1f} deg tilt)")
    elif hb < BODY_CLEARANCE_RISKY_M:
        risky("[tool] tip_offset_frd_m, [controller] force_desired_n",
              f"at the push attitude ({math.degrees(low.tilt_rad):.1f} deg tilt, t = "
              f"{low.t_s:.1f} s) the body sphere clears the surface by {hb:.3f} m "
              f"(< {BODY_CLEARANCE_RISKY_M:g} m; < 0 is a collision)")

    # the approach (level, the planned heading, the tip along -n onto the contact point) and the
    # retreat (the tip out along n by retreat_distance_m while the attitude returns to level)
    yaw = planned_yaw_rad(m)
    lev = _body_from((0.0, 0.0, 1.0), yaw)[2]
    start_tip, c0 = tuple(m.task.start_tip_ned_m), contact_point(m)
    last = path[-1]
    yaw = last.yaw_rad                   # the retreat keeps the push's last heading
    for k in range(PATH_SAMPLES):
        x = k / (PATH_SAMPLES - 1)
        for what, tip, R in (
                ("the approach", _add(c0, _scale(_sub(start_tip, c0), x)), lev),
                ("the retreat", _add(last.tip, _scale(last.n, x * m.task.retreat_distance_m)),
                 _body_from(_add(_scale((0.0, 0.0, 1.0), x), _scale(
                     tuple(last.R[i][2] for i in range(3)), 1.0 - x)), yaw)[2])):
            hb = surf.h_n(*_sub(tip, _mat_vec(R, d)))[0] - R_ARM
            if hb < -1e-9 and not (what == "the approach" and x == 0.0):
                push_bad("[tool] tip_offset_frd_m, [vehicle] arm_radius_m, [task] "
                         "retreat_distance_m",
                         f"{what} passes the body sphere {-hb:.3f} m into the surface (tip at "
                         f"{_fmt(tip)} m)")
                break
        else:
            continue
        break

    # the escape threshold of the planar internal dynamics (the tool's length against its height)
    vc = planar_escape_rate(d)
    scaled = c.internal_damping_v_crit_rad_s > 0.0 and c.internal_damping_1_s > 0.0
    if not theorem1 and vc is not None and scaled and d[2] < 0.0:
        # with the damping scaled for the well's depth, the well's shape decides: v_crit / w0
        ratio = vc / math.sqrt(G_M_S2 / abs(d[2]))
        if ratio < V_CRIT_RATIO_RISKY:
            risky("[tool] tip_offset_frd_m",
                  f"d = {_fmt(d)} m: the internal dynamics' escape threshold (27) is v_crit = "
                  f"{vc:.2f} rad/s, only {ratio:.3f} of the well's w0 = sqrt(g / |d3|) (< "
                  f"{V_CRIT_RATIO_RISKY:g}: gamma = -d1 / d3 = {-d[0] / d[2]:.2f}, a tool long "
                  f"for its height), which the internal damping scaled for the well "
                  f"({internal_damping_for_tool(m):.2f} 1/s) does not hold: expect an escape "
                  f"(tilt abort)")
    elif not theorem1 and vc is not None and vc < V_CRIT_RISKY_RAD_S:
        risky("[tool] tip_offset_frd_m",
              f"d = {_fmt(d)} m: the planar escape threshold of the internal dynamics (27) is "
              f"v_crit = {vc:.2f} rad/s (< {V_CRIT_RISKY_RAD_S:g}: a long tool low above the "
              f"centre of mass); the push's transients reach about 1 rad/s: expect an escape "
              f"(tilt abort)")

    # the contact mode: the vehicle's mass on the surface's spring, damped by (15)'s b and the
    # contact's damping; below CONTACT_DAMPING_RISKY it rings and adds to the force error
    ke, ce = m.surface.stiffness_n_m, m.surface.damping_n_s_m
    zeta = (c.force_b_n_s_m + ce) / (2.0 * math.sqrt(ke * v.mass_kg))
    ringing = zeta < CONTACT_DAMPING_RISKY
    ring = CONTACT_RING_K * v.mass_kg * G_M_S2 if ringing else 0.0
    if ringing and -d[2] < RINGING_TOOL_HEIGHT_M:
        risky("[surface] stiffness_n_m, damping_n_s_m, [controller] force_b_n_s_m, [tool] "
              "tip_offset_frd_m",
              f"the contact mode (mass {v.mass_kg:g} kg on K_e = {ke:g} N/m, "
              f"{math.sqrt(ke / v.mass_kg) / (2 * math.pi):.1f} Hz) is damped only by zeta = "
              f"(force_b + damping) / (2 sqrt(K_e m)) = {zeta:.3f} (< "
              f"{CONTACT_DAMPING_RISKY:g}) and the tool sits only {-d[2]:.3f} m above the centre "
              f"of mass (< {RINGING_TOOL_HEIGHT_M:g} m): the ringing swings the internal "
              f"dynamics up to 27 deg past the push tilt (the suites: tilt aborts, 8 mm "
              f"tangential)")

    # the force sensor's noise and the friction's floor against the force bar (the bar is on
    # the TRUE force: the noise enters only through (15))
    sig = m.sensors.force_noise_n
    bar = FORCE_BAR_PCT / 100.0 * f_d
    floor = FORCE_FLOOR_K * mu * v.mass_kg * G_M_S2 / f_d
    gain = noise_gain(m)
    est = math.sqrt((gain * sig) ** 2 + floor ** 2 + ring ** 2)
    if est > bar:
        risky("[sensors] force_noise_n, [controller] force_desired_n, [surface] "
              "friction_coefficient" + (", stiffness_n_m" if ringing else ""),
              f"force_noise_n = {sig:g} N is {100 * sig / f_d:.2f} % of f_d = {f_d:g} N: (15) "
              f"pushes with the noise it measures (up to {gain:.3g} x it on the true force: "
              f"{NOISE_GAIN_MAX.get(p.rate_controller, NOISE_GAIN_MAX['px4']):g} x max(0.5, "
              f"(-d3 / {NOISE_REF_HEIGHT_M:g} m) (m / {NOISE_REF_MASS_KG:g} kg))"
              + (f" x sqrt({CONTACT_DAMPING_RISKY:g} / zeta) on the ringing contact" if ringing
                 else "")
              + f"), friction mu = {mu:g} adds about {floor:.3f} N ({FORCE_FLOOR_K:g} mu m g / "
              f"f_d)"
              + (f", the contact's ringing (zeta = (force_b + damping) / (2 sqrt(K_e m)) = "
                 f"{zeta:.3f} < {CONTACT_DAMPING_RISKY:g} at K_e = {ke:g} N/m) about {ring:.3f} "
                 f"N ({CONTACT_RING_K:g} m g)" if ringing else "")
              + f": the true force's RMS error reaches about {est:.3f} N = {100 * est / f_d:.1f} "
              f"% > the {FORCE_BAR_PCT:g} % bar (review's bar is on the true force)")

    # a tip that never slides: static friction keeps it where it touched down
    if m.task.trajectory == "hold" and mu > 0.0 and c.tangential_ki <= 0.0:
        stick = mu * f_d / c.tangential_k
        risky("[task] trajectory, [surface] friction_coefficient",
              f"trajectory = \"hold\" with mu = {mu:g}: the tip sticks where it touched down, and "
              f"(13)'s spring k e frees it only beyond mu f_d / k = {stick:.2f} m; the tangential "
              f"error is the touch-down offset (measured with k 4 and no integral: 12.3 mm "
              f"through PX4's loop, 1.7 mm through the paper's)")

    # the tangential tracking lag (the rate loop's and the link's delay) against the 5 mm bar
    lag = TRACKING_LAG_S.get(rc, 0.015)
    delay = m.link.latency_s + m.link.jitter_s
    k_lat = LATENCY_LAG_GAIN.get(rc, 1.0)
    vr = _trajectory_speed_rms(m)
    t_est = (lag + k_lat * delay) * vr
    if t_est > TANGENTIAL_BAR_M:
        risky("[task] trajectory_amplitude_q, trajectory_period_s" + (
                  ", [link] latency_s, jitter_s" if delay else ""),
              f"q_d moves at {vr:.3f} m/s RMS: the {rc} rate loop lags about {1e3 * lag:.0f} ms "
              f"behind it" + (f" and the link's {1e3 * delay:g} ms of latency + jitter add "
                              f"{k_lat:g} x that" if delay else "")
              + f", about {1e3 * t_est:.1f} mm RMS > the {1e3 * TANGENTIAL_BAR_M:g} mm "
              f"tangential bar")


def _real_thrust_n(m, u: float) -> float:
    """The collective thrust the motors give at PX4's normalised thrust u (no torque spread):
    max_thrust_n c_a(x), x = FunctionMotors' command for u (THR_MDL_FAC), c_a the motors' curve."""
    from .airframe import thrust_curve, thrust_curve_inverse

    x = thrust_curve_inverse(u, m.px4.THR_MDL_FAC)
    return m.vehicle.max_thrust_n * thrust_curve(x, m.vehicle.motor_thrust_curve)


def _offboard_thrust_u(lam_n: float, lam_max_n: float, hover_u: float, hover_frac: float) -> float:
    """The normalised thrust the offboard sends for lam_n: it fits c(u) = a u^2 + (1 - a) u
    through (MPC_THR_HOVER, m g / max_thrust_n) and inverts it (offboard.px4_model
    thrust_mapping_factor and thrust_norm; restated here, mission/ may not import offboard/)."""
    u = hover_u
    a = 0.0 if abs(u * u - u) < 1e-9 else max(-1.0, min(1.0, (hover_frac - u) / (u * u - u)))
    c = max(0.0, min(1.0, lam_n / lam_max_n))
    if abs(a) < 1e-9:
        return c
    b = 1.0 - a
    return max(0.0, min(1.0, (-b + math.sqrt(max(b * b + 4.0 * a * c, 0.0))) / (2.0 * a)))


def _hover_throttle_rule(m, risky, pushes) -> None:
    """MPC_THR_HOVER against the vehicle (PX4's loop): the offboard maps lambda through it; a
    wrong one makes every thrust wrong by the same curve. Free flight sags dT / (m k_p) (the
    position law has no integral); in the push the error along the surface, dT |b3 - (b3.n) n|,
    meets only the tangential law's spring k of (13) (the force law (15) takes the normal part)."""
    from .model import hover_thrust_norm

    v, c, px = m.vehicle, m.controller, m.px4
    w = v.mass_kg * G_M_S2
    h_star = hover_thrust_norm(v.mass_kg, v.max_thrust_n, v.motor_thrust_curve, px.THR_MDL_FAC)
    h = px.MPC_THR_HOVER
    frac = w / v.max_thrust_n
    dt_hover = _real_thrust_n(m, _offboard_thrust_u(w, v.max_thrust_n, h, frac)) - w
    sag = dt_hover / (v.mass_kg * c.position_kp_1_s2)
    shift = 0.0
    if pushes:
        n, lam, _tilt, R, _tau = push_pose(m)
        dt_push = _real_thrust_n(m, _offboard_thrust_u(lam, v.max_thrust_n, h, frac)) - lam
        b3 = (R[0][2], R[1][2], R[2][2])
        bt = _sub(b3, _scale(n, _dot(b3, n)))
        shift = abs(dt_push) * _norm(bt) / c.tangential_k
    if abs(sag) > HOVER_SAG_RISKY_M or shift > 0.5 * TANGENTIAL_BAR_M:
        risky("[px4] MPC_THR_HOVER, [vehicle] mass_kg, max_thrust_n",
              f"MPC_THR_HOVER = {h:g} but this vehicle hovers at {h_star:.4f} (m g / max_thrust_n "
              f"= {frac:.4f} through THR_MDL_FAC and the motors' curve; leave the key out to "
              f"derive it): the thrust is off by {dt_hover:+.2f} N at hover, the free flight sits "
              f"{abs(sag):.2f} m {'high' if sag > 0 else 'low'}"
              + (f", and the push {1e3 * shift:.0f} mm off along the surface (tangential bar "
                 f"{1e3 * TANGENTIAL_BAR_M:g} mm)" if pushes else ""))


def _link_rules(m, risky) -> None:
    """[link] faults: latency + jitter beyond the loops' stability (LINK_LATENCY_UNSTABLE_S; its
    effect on the tracking lag is in _push_rules), datagram loss (LINK_LOSS_RISKY)."""
    lk, rc = m.link, m.plant.rate_controller
    lat = lk.latency_s + lk.jitter_s
    if lat >= LINK_LATENCY_UNSTABLE_S:
        risky("[link] latency_s, jitter_s",
              f"{1e3 * lat:g} ms of latency + jitter (>= {1e3 * LINK_LATENCY_UNSTABLE_S:g} ms): "
              f"the {rc} loop's force and attitude loops act on samples too old to stay damped "
              f"(measured: 80 ms aborts on the tilt or fails the force bar); expect an abort or "
              f"a failed bar")
    if lk.loss_fraction > LINK_LOSS_RISKY:
        risky("[link] loss_fraction",
              f"{100 * lk.loss_fraction:g} % of the datagrams lost (> {100 * LINK_LOSS_RISKY:g} "
              f"%): held setpoints and missing samples; expect the bars to fail")


_PX4_RATE_LOOP_KEYS = ("MC_ROLLRATE_", "MC_PITCHRATE_", "MC_YAWRATE_", "MC_RR_INT_LIM",
                       "MC_PR_INT_LIM", "MC_YR_INT_LIM", "MC_YAW_TQ_CUTOFF", "MC_AIRMODE",
                       "IMU_GYRO_CUTOFF", "IMU_DGYRO_CUTOFF", "IMU_GYRO_RATEMAX", "THR_MDL_FAC",
                       "MPC_THR_HOVER")


def _no_effect_notes(m, note) -> None:
    """Keys the file sets that the chosen rate loop ignores ([plant] rate_controller)."""
    rc = m.plant.rate_controller
    own = set_in_file(m)
    if rc == "px4":
        if "max_torque_nm" in own.get("vehicle", ()):
            note("[vehicle] max_torque_nm",
                 f"{_fmt(m.vehicle.max_torque_nm)} N m has no effect with rate_controller = "
                 f"\"px4\": the rotors bound the torque (max_thrust_n, arm_radius_m, rotor_km_m "
                 f"through PX4's allocation)")
        for k in ("rate_beta_1_s", "rate_pid_p", "rate_pid_i", "rate_pid_d"):
            if k in own.get("plant", ()):
                note(f"[plant] {k}", f"has no effect with rate_controller = \"px4\" (it is the "
                                     f"paper / pid loop's)")
    else:
        ks = sorted(k for k in own.get("px4", ()) if k.startswith(_PX4_RATE_LOOP_KEYS))
        if ks:
            note("[px4] " + ", ".join(ks[:3]) + (", ..." if len(ks) > 3 else ""),
                 f"{len(ks)} key{'s' if len(ks) > 1 else ''} of PX4's rate loop, allocation and "
                 f"motor output have no effect with rate_controller = \"{rc}\"")
        for k in ("rate_beta_1_s", "rate_integral_1_s2"):
            if k in own.get("controller", ()):
                note(f"[controller] {k}", f"has no effect with rate_controller = \"{rc}\" "
                                          f"(the offboard's model of PX4's rate loop)")


# ------------------------------------------------------------------ the phase plan in time
def _move_s(dist_m: float) -> float:
    return move_duration_s(dist_m)


def _approach_s(dist_m: float, timeout_s: float) -> float:
    """offboard.rules.approach_reference's minimum-jerk time for dist_m (then the creep)."""
    if dist_m <= 0.0:
        return 0.0
    return approach_duration_s(dist_m, APPROACH_TIME_FRACTION * timeout_s)


def _goto_target(m):
    """The centre of mass at the start pose (level, the planned heading), NED m."""
    tip = m.task.start_tip_ned_m
    return _sub(tip, _rz(planned_yaw_rad(m), m.tool.tip_offset_frd_m))


def goto_turn_rad(m) -> float:
    """The go-to's heading turn, start heading -> planned heading (wrapped), rad."""
    return wrap_pi(planned_yaw_rad(m) - m.plant.start_yaw_rad)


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
        d = goto_duration_s(_norm(_sub(p1, p)), goto_turn_rad(m)) + t.goto_duration_s
        parts.append(("goto", d))
        worst += d
        p = p1
    hybrid = [ph for ph in ("approach", "force", "retreat") if ph in t.phases]
    if "approach" in t.phases or "force" in t.phases:
        surf = make_surface(m.surface)
        tip = _add(p, _rz(planned_yaw_rad(m), m.tool.tip_offset_frd_m))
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

    if flies and p.rate_controller == "px4":
        _hover_throttle_rule(m, risky, pushes)
    if flies:
        _link_rules(m, risky)
        _no_effect_notes(m, lambda keys, text: out.append(Finding(NOTE, keys, text)))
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
        else:
            zeta = (c.force_b_n_s_m + m.surface.damping_n_s_m) / (
                2.0 * math.sqrt(m.surface.stiffness_n_m * m.vehicle.mass_kg))
            ringing = zeta < CONTACT_DAMPING_RISKY
            swing = (TILT_SWING_RINGING_DEG if ringing else TILT_SWING_DEG).get(
                p.rate_controller, TILT_MARGIN_RISKY_DEG)
            path_tilt = max([tilt_deg] + [math.degrees(s.tilt_rad) for s in push_path(m, 21)])
            if path_tilt > c.max_tilt_deg - swing:
                risky("[controller] force_desired_n, max_tilt_deg"
                      + (", [surface] stiffness_n_m" if ringing else ""),
                      f"pushing f_d = {f_d:g} N needs a tilt of {path_tilt:.1f} deg, within "
                      f"{swing:g} deg of max_tilt_deg = {c.max_tilt_deg:g} deg (the internal "
                      f"dynamics swing that far beyond it after the ramp through the "
                      f"{p.rate_controller} loop"
                      + (f", on a contact that rings: zeta = (force_b + damping) / (2 sqrt(K_e "
                         f"m)) = {zeta:.3f} < {CONTACT_DAMPING_RISKY:g}" if ringing else "")
                      + ")")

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
    def path(keys, a, b, what, turn=0.0):
        # the heading turns from the start heading by turn with the line's progress (the go-to)
        for k in range(PATH_SAMPLES):
            x = k / (PATH_SAMPLES - 1)
            q = _add(a, _scale(_sub(b, a), x))
            hb, ht = h_at(q), h_at(_add(q, _rz(yaw + turn * x, d)))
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
            path("[task] start_tip_ned_m", p_now, g, "the go-to line", goto_turn_rad(m))
        p_now = g

    # ---- reach and the body while the tip touches
    if touches:
        dw = _rz(planned_yaw_rad(m), d)          # the heading from the go-to on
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
            fast_ramp = m.controller.force_ramp_time_s < CLEARANCE_RAMP_MEASURED_S
            bar = BODY_CLEARANCE_LEVEL_FAST_RAMP_RISKY_M if fast_ramp else \
                BODY_CLEARANCE_LEVEL_RISKY_M
            if hb_level - R_ARM < bar:
                risky("[tool] tip_offset_frd_m, [vehicle] arm_radius_m"
                      + (", [controller] force_ramp_time_s" if fast_ramp else ""),
                      f"with the tip on the surface (level) the body sphere is only "
                      f"{hb_level - R_ARM:.3f} m from it (< {bar:g} m"
                      + (f" with a force ramp under {CLEARANCE_RAMP_MEASURED_S:g} s" if fast_ramp
                         else "") + "): a swing of the internal dynamics collides")

    # ---- the push along the force phase: actuators, clearance, escape, noise, lag
    if pushes:
        _push_rules(m, risky, push_bad, theorem1)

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

    out.sort(key=lambda f: (IMPOSSIBLE, RISKY, NOTE).index(f.level))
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
    """The one-line warnings of risky findings, then the notes."""
    return ([f.line(source) for f in findings if f.level == RISKY]
            + [f.line(source) for f in findings if f.level == NOTE])
