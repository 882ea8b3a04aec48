"""The offboard controller's step, the one implementation: `ctrl_step(ST, PT, WP, reading, OT)`.

Everything the controller computes per sample, in every phase (monitor, free flight, the hybrid
laws, debounce, ramps, integrals, timers, thrust clamp, status numbers), built from
offboard.control / rules / px4_model compiled in (`mission.jit`). It commits a step or returns a
reason code (Y_*) for the supervisor (`offboard.core.OffboardCore._handle`), which acts and runs
it again on the same sample: DEVNOTES "The compiled fast paths" has the contract and the marks.
Its state, parameters and outputs are declared once below (STATE, PARAMS, OUTPUT: name, shape,
unit, meaning; `mission.jit.Record`); times integer us in float64; world NED, body FRD, wxyz.
"""

from __future__ import annotations

import math
from collections import namedtuple

from aerotool.mission import heading as HD
from aerotool.mission import surfaces as SF
from aerotool.mission import timing as TM
from aerotool.mission import jit as JIT
from aerotool.mission import trajectories as TJ
from aerotool.mission.jit import Record, b1, f8, i8, jitable, njit, stamp_dependencies

from . import control as C
from . import px4_model as PM
from . import rules as RU

__all__ = ["ctrl_step", "STATE", "PARAMS", "OUTPUT", "Reading", "PHASES", "PHASE_NAMES", "MODES",
           "LAW_NAMES", "SOURCES"]

_NAN = float("nan")


PHASE_NAMES = ("preflight", "takeoff", "goto", "approach", "force", "retreat", "hold", "land",
               "abort", "done")
"""The phase codes' names (PREFLIGHT = 0 .. DONE = 9, below)."""
PHASE_CODES = {name: code for code, name in enumerate(PHASE_NAMES)}
PHASES = {name: PHASE_CODES[name] for name in PHASE_NAMES[1:8]}
"""The phases the fused loop (aerotool.inprocess.fastloop) may step."""
LAW_NAMES = (None, "approach", "force")
LAWS = {name: code for code, name in enumerate(LAW_NAMES)}
MODES = {"OFFBOARD": 1, "HOLD": 2, "LAND": 3, "POSCTL": 4, "TAKEOFF": 5}
"""The autopilot's mode names as the sample carries them (MODE_*, below; other: MODE_NONE)."""
REQUESTS = ("offboard", "arm", "hold", "land", "disarm")
"""The requests whose last time the state holds (requested_us[REQ_*])."""
END_KINDS = {None: 0, "hold": 1, "disarm": 2}
MAX_WAYPOINTS = 64

# ---- the supervisor's constants, from their named source (offboard.rules), in microseconds
HOLD_US = float(int(RU.HOLD_AFTER_HYBRID_S * 1e6))
SETTLE_TIMEOUT_US = float(int(RU.TAKEOFF_SETTLE_TIMEOUT_S * 1e6))
DISARM_US = float(int(RU.DISARM_AFTER_LANDED_S * 1e6))
OMEGA_D_GAP_US = float(int(RU.OMEGA_D_MAX_GAP_S * 1e6))
STREAM_US = float(int(RU.STREAM_BEFORE_REQUEST_S * 1e6))
PREFLIGHT_US = float(int(RU.PREFLIGHT_TIMEOUT_S * 1e6))
END_CONFIRM_US = float(int(RU.END_CONFIRM_TIMEOUT_S * 1e6))
FREE_MAX_TILT_RAD = RU.FREE_MAX_TILT_RAD
NU3_LIMIT_RAD_S = RU.NU3_LIMIT_RAD_S
APPROACH_TIME_FRACTION = RU.APPROACH_TIME_FRACTION

# the functions the step is made of (one implementation each), callable from compiled code
SOURCES = (C, RU, SF, TJ, PM, TM, JIT, HD)
"""The modules whose functions are compiled into `ctrl_step` (its cache depends on them)."""
jitable(C.quat_to_rot, C.euler_zyx, C.tilt_rad, C.wrap_pi, C.mat_vec, C.tip_state,
        C.tangential_u_l, C.approach_u_h, C.force_u_h, C.compose_u, C.decode, C.omega_to_nu,
        C.nu_to_omega, C.nu3dot_zero, C.nu3dot_yaw, C.nu3dot_stabilize, C.internal_damping,
        C.tilt_nu,
        C.free_flight, C.force_components, C.body_command, C.omega_d_next, C.rate_setpoint,
        RU.s_curve, RU.minjerk_progress, RU.minjerk_at, RU.debounce, RU.approach_reference,
        RU.force_ramp, RU.unload_progress, RU.unload_f_d, RU.force_integral,
        RU.tangential_integral, RU.carry_blend, RU.request_due, RU.distance_m,
        SF.plane_decompose, SF.sphere_decompose, SF.cylinder_decompose, SF.decompose_at,
        SF.q_l_at, TJ._mj, TJ._mj_int, TJ._warp, TJ.shape_at, PM.contact_torque,
        PM.rate_inversion, PM._axis, PM.intended_rate, PM.wanted_torque_n, PM.thrust_norm,
        PM.thrust_norm_spread, TM.approach_duration_s, HD.wrap_pi, HD.contact_facing_yaw_rad,
        HD.push_heading_rad)


# ---- the phases, laws, modes and end kinds: named integer codes (the record fields hold them)
PREFLIGHT, TAKEOFF, GOTO, APPROACH, FORCE, RETREAT, HOLD, LAND, ABORT, DONE = range(10)
LAW_NONE, LAW_APPROACH, LAW_FORCE = 0, 1, 2
MODE_NONE, MODE_OFFBOARD, MODE_HOLD, MODE_LAND, MODE_POSCTL, MODE_TAKEOFF = range(6)
END_NONE, END_HOLD, END_DISARM = 0, 1, 2
REQ_OFFBOARD, REQ_ARM, REQ_HOLD, REQ_LAND, REQ_DISARM = range(5)

# ---- the controller's state (times: integer us held in float64; world NED, body FRD)
STATE = Record("CtrlState", (
    i8("phase", "the task phase (PREFLIGHT .. DONE)"),
    i8("law", "the normal-direction law in force (LAW_NONE, LAW_APPROACH (14), LAW_FORCE (15))"),
    b1("t_ok", "a sample has been answered (t_us valid)"),
    f8("t_us", "us", "time of the last sample answered"),
    f8("t_phase_us", "us", "when the current phase began"),
    f8("yaw0_rad", "rad", "the heading held: the start heading, from the go-to on the planned "
                          "one (mission.heading; the hybrid phases and the hold hold it; "
                          "in the push, push_heading_mode's)"),
    b1("hold_p_ok", "hold_p is set (else the free-flight hold holds where the vehicle is)"),
    f8("hold_p", "m", "free-flight hold target of the centre of mass, NED", 3),
    b1("ref_ok", "a free-flight minimum-jerk reference is set"),
    f8("ref_p0", "m", "its start point, NED", 3),
    f8("ref_d", "m", "its displacement, NED", 3),
    f8("ref_t0_us", "us", "its start time"),
    f8("ref_dur_s", "s", "its duration"),
    f8("ref_yaw0_rad", "rad", "the free-flight heading reference's start (its turn has the "
                              "position reference's progress)"),
    f8("ref_yaw_d_rad", "rad", "its turn (wrapped, 0: the heading held)"),
    f8("settle_until_us", "us", "goto: the end of its settle time"),
    b1("landed_ok", "landed_since_us is set"),
    f8("landed_since_us", "us", "land: landed (and armed) since"),
    f8("requested_us", "us", "when each request (REQ_*) was last sent; NaN: never", 5),
    b1("sat_warned", "the thrust saturation warning was given"),
    b1("omega_d_ok", "omega_d is set (the hybrid law integrates it)"),
    f8("omega_d", "rad/s", "the integrated body-rate reference, FRD", 3),
    f8("wdot_prev", "rad/s^2", "the previous commanded angular acceleration, FRD", 3),
    f8("i_f", "N s", "the force law's integral I_f"),
    f8("i_q", "m s", "(13)'s integral I_q = int (q_l - q_d) dt per surface coordinate (unit of "
                     "q times s; tangential_ki)", 2),
    b1("on_ok", "the contact-on debounce runs"),
    f8("on_since_us", "us", "f_h > contact_on_n since"),
    b1("off_ok", "the contact-off debounce runs"),
    f8("off_since_us", "us", "f_h < contact_off_n since"),
    f8("ramp_t0_us", "us", "start of the force ramp (the switch into (15))"),
    b1("stale_warned", "the stale-force warning of this episode was given"),
    b1("contacted", "the first switch into (15) happened"),
    b1("traj_ok", "a force-phase trajectory is set (its shape below, waypoints in WP)"),
    f8("traj_t0_us", "us", "its start"),
    i8("traj_kind", "its shape (mission.trajectories.KINDS index)"),
    f8("traj_q0", "m", "its start point, surface coordinates", 2),
    f8("traj_amplitude", "m", "its amplitude, surface coordinates", 2),
    f8("traj_duration_s", "s", "its duration"),
    f8("traj_blend_s", "s", "its time-warp ramp"),
    f8("traj_line_s", "s", "line: min(period, duration)"),
    f8("traj_omega", "rad/s", "2 pi / period"),
    f8("traj_tau_end", "s", "total warped time"),
    i8("traj_n_waypoints", "waypoints in WP"),
    f8("q_hold", "m", "the surface point (13) holds without a trajectory", 2),
    b1("h_ref_ok", "the retreat's minimum-jerk h reference is set"),
    f8("h_ref_p0", "m", "its start height"),
    f8("h_ref_d", "m", "its height change"),
    f8("h_ref_t0_us", "us", "its start"),
    f8("h_ref_dur_s", "s", "its duration"),
    f8("unload_from_n", "N", "f_d when the retreat's unloading began"),
    f8("unload_t0_us", "us", "when it began (NaN: no unloading)"),
    f8("h0_m", "m", "approach reference start height (NaN: restart at the next step)"),
    f8("h_t0_us", "us", "approach reference start time"),
    f8("f_d", "N", "the desired normal force f_d"),
    f8("f_d0", "N", "f_d at the start of the ramp"),
    f8("u_h_last", "N", "the last u_h sent"),
    b1("carry_from_ok", "a stale stream forced (14): carry_from is set"),
    f8("carry_from", "N", "u_h of (15) when it did"),
    f8("carry_u", "N", "its remaining blend amplitude"),
    f8("carry_t0_us", "us", "the blend's start"),
    b1("done", "the mission is over (completed or aborted): free-flight hold"),
    i8("end_kind", "what the final wait is for (END_NONE, END_HOLD, END_DISARM)"),
    b1("t_stream0_ok", "the stream started"),
    f8("t_stream0_us", "us", "when the stream started"),
    b1("collision", "the plant reported a collision that aborts"),
    f8("rinv_state", "", "the replica of PX4's rate integrator (px4_model.rate_inversion)", 6),
    # this step's marks, set by the supervisor between a reason code and the step again:
    f8("entry_t_us", "us", "the hybrid law starts at this sample (dt = 0)"),
    f8("sup_t_us", "us", "supervision already done for this sample"),
    f8("stash_t_us", "us", "a free-flight phase ended at this sample: its output (stash) stays"),
    f8("stash", "", "that output: rates rad/s (3), lambda N", 4),
), "The controller's state: row 0 committed, row 1 the step's work copy (commit or nothing).")

# ---- the mission's parameters (OffboardCore sets them from the mission; world NED, body FRD)
PARAMS = Record("CtrlParams", (
    f8("mass_kg", "kg", "vehicle mass m"),
    f8("g_m_s2", "m/s^2", "gravity"),
    f8("max_thrust_n", "N", "lambda_max"),
    f8("period_s", "s", "the control period T (the rate contract's)"),
    f8("tip_offset_frd_m", "m", "tool tip d, body FRD", 3),
    f8("sigma_d1_m", "m", "Sigma's d1"),
    f8("sigma_d3_m", "m", "Sigma's d3"),
    f8("sigma_alpha", "", "Sigma's alpha"),
    i8("surface_kind", "mission.surfaces kind code"),
    f8("surface_geometry", "", "the surface's 12 numbers (Surface.geometry())", 12),
    b1("periodic_q1", "surface coordinate q1 periodic (cylinder)"),
    b1("periodic_q2", "surface coordinate q2 periodic (sphere)"),
    f8("tangential_k", "1/s^2", "(13) stiffness"),
    f8("tangential_b", "1/s", "(13) damping"),
    f8("tangential_ki", "N/(m s)", "(13) integral gain k_i (0 = the paper's (13))"),
    f8("tangential_i_limit", "m s", "|I_q| limit (tangential_integral_limit_n / k_i)"),
    f8("approach_kp", "1/s^2", "(14) k_p"),
    f8("approach_kv", "1/s", "(14) k_v"),
    f8("approach_h_star_m", "m", "(14) target height h*"),
    f8("force_ki_1_s", "1/s", "(15) k_i"),
    f8("force_b_n_s_m", "N s/m", "(15) b"),
    f8("i_f_limit", "N s", "|I_f| limit (force_integral_limit_n / k_i)"),
    f8("force_desired_n", "N", "f_d of the force phase"),
    f8("force_ramp_time_s", "s", "f_d ramp time"),
    f8("contact_on_n", "N", "switch into (15) above"),
    f8("contact_off_n", "N", "switch out of (15) below"),
    f8("contact_on_us", "us", "contact-on debounce"),
    f8("contact_off_us", "us", "contact-off debounce"),
    f8("force_stale_us", "us", "a force sample older than this is stale"),
    i8("nu3_mode", "control.NU3_MODES index"),
    f8("nu3_eps", "", "(26) eps"),
    f8("nu3_kappa_1_s", "1/s", "(26) kappa"),
    f8("yaw_kp_1_s", "1/s", "nu3 yaw gain"),
    i8("push_heading_mode", "the push's heading: held, facing the normal at the tip, along the "
       "measured contact force (mission.heading.HEADING_*, push_heading_rad; "
       "mission.feasibility.push_heading_mode decides)"),
    f8("internal_damping_1_s", "1/s", "damping injection"),
    f8("drag_n_s_m", "N s/m", "the vehicle's linear drag -k_v v on the CoM, cancelled like the "
       "friction in (13) ([vehicle] drag_n_s_m; 0 = none)"),
    f8("position_kp_1_s2", "1/s^2", "free-flight position gain"),
    f8("position_kd_1_s", "1/s", "free-flight velocity gain"),
    f8("attitude_gain_1_s", "1/s", "free-flight attitude gain"),
    f8("max_rate_rad_s", "rad/s", "monitor: |omega| limit"),
    f8("max_tilt_rad", "rad", "monitor: tilt limit"),
    f8("max_nu_rad_s", "rad/s", "monitor: |(nu1, nu2)| limit"),
    f8("approach_timeout_us", "us", "no contact within this: abort"),
    f8("approach_timeout_s", "s", "the same, s"),
    f8("force_duration_us", "us", "force phase duration"),
    f8("retreat_duration_us", "us", "retreat duration"),
    f8("retreat_duration_s", "s", "the same, s"),
    f8("retreat_distance_m", "m", "retreat target height"),
    f8("land_timeout_us", "us", "landing must finish within this"),
    f8("start_tip_ned_m", "m", "goto's tool-tip target, NED", 3),
    b1("px4_loop", "the autopilot runs stock PX4's rate loop (else the paper's (18))"),
    f8("rinv_k", "", "PX4 rate-loop inversion constants (px4_model)", PM.N_CONSTANTS),
    f8("thrust_a", "", "PX4 thrust mapping factor"),
    f8("spread_g", "", "the torque's spread over the motors (px4_model)", PM.N_SPREAD),
), "The controller's parameters, from the mission (offboard.core.OffboardCore).")

# ---- the step's outputs (every field f8: the status is built from a row read as floats)
OUTPUT = Record("CtrlOutput", (
    f8("rates_sp_frd_rad_s", "rad/s", "body-rate setpoint, FRD", 3),
    f8("thrust_n", "N", "lambda sent (clamped to [0, max_thrust_n])"),
    f8("thrust_norm", "", "the normalised thrust sent"),
    f8("phase", "", "the phase code the step ran in"),
    f8("law", "", "the law code in force (LAW_*)"),
    f8("force_desired_n", "N", "f_d while (15) is in force, else 0"),
    f8("force_normal_n", "N", "f_h from the force sensor (NaN: none fresh / free flight)"),
    f8("q_l_m", "m", "surface coordinates of the tool tip", 2),
    f8("q_d_m", "m", "desired surface coordinates (NaN outside the hybrid phases)", 2),
    f8("nu", "rad/s", "nu = Sigma omega", 3),
    f8("rates_intended_frd_rad_s", "rad/s", "the rate the setpoint aims at (predictor)", 3),
    f8("x", "", "the numbers a reason code concerns (its event text)", 4),
    f8("xp", "m", "a point a reason code concerns (q_l at a switch, a phase's reference)", 3),
), "The step's outputs: the /offboard/status numbers and a reason code's numbers.")

# ---- the sample the step answers (what the client builds from ODOMETRY, TOOL_WRENCH, ...)
READING = (
    f8("t_us", "us", "ODOMETRY time stamp"),
    f8("pos", "m", "centre of mass, NED (3-tuple)"),
    f8("vel", "m/s", "velocity, NED (3-tuple)"),
    f8("q", "", "attitude quaternion wxyz, body FRD -> NED (4-tuple)"),
    f8("w", "rad/s", "body rates, FRD (3-tuple)"),
    b1("wt_ok", "a force sample exists"),
    f8("wt_us", "us", "its time stamp"),
    f8("f", "N", "force of the environment on the tool, FRD (3-tuple)"),
    f8("tq", "N m", "its torque, FRD (3-tuple)"),
    b1("armed", "armed"),
    i8("mode", "the autopilot's mode (MODE_*)"),
    b1("landed", "EXTENDED_SYS_STATE landed"),
)
Reading = namedtuple("Reading", [f.name for f in READING])
"""The sample as the step reads it (ctrl_step names the plain tuple its callers pass)."""

assign_state = STATE.assign
assign_output = OUTPUT.assign

# ---- reason codes: what the supervisor (offboard.core.OffboardCore._handle) does
Y_DUPLICATE = 2        # a sample not newer than the last: the previous answer again
Y_STREAM = 3           # the first sample: the stream starts
Y_COLLISION = 4        # the plant reported a collision: abort
Y_MODE_LOST, Y_DISARMED, Y_RATE, Y_TILT, Y_NU = 10, 11, 12, 13, 14   # monitor: abort
Y_RESEND_HOLD = 15     # aborted, still in OFFBOARD: "hold" again
Y_START, Y_REQ_OFFBOARD, Y_REQ_ARM, Y_PREFLIGHT_TIMEOUT = 20, 21, 22, 23
Y_END_DONE, Y_END_REQUEST, Y_END_TIMEOUT = 30, 31, 32     # the final HOLD / disarm wait
Y_LANDED, Y_REQ_LAND, Y_REQ_DISARM, Y_LAND_TIMEOUT = 40, 41, 42, 43
Y_TAKEOFF_DONE, Y_TAKEOFF_TIMEOUT, Y_GOTO_END, Y_HOLD_END = 45, 46, 47, 48
Y_STALE, Y_STALE_FALLBACK, Y_CONTACT, Y_CONTACT_LOST = 50, 51, 52, 53
Y_APPROACH_TIMEOUT, Y_FORCE_NO_CONTACT, Y_FORCE_END = 54, 55, 56
Y_UNLOADED, Y_RETREAT_END = 57, 58
Y_SATURATED = 60       # the first thrust saturation


# ---------------------------------------------------------------------------------------------
# the step, by law: each part returns 0 (go on) or a reason code (Y_*) with the state of the
# step's work copy X uncommitted; ctrl_step runs them in order and commits

def monitor(X, P, O, t, mode, armed, w, R, nu):
    """Mode loss and the internal-dynamics monitor (not in preflight, land, the final wait):
    a reason code with its number in O.x[0], or 0."""
    ph = X.phase
    if ph == PREFLIGHT or ph == LAND or X.end_kind != END_NONE or X.sup_t_us == t:
        return 0
    if mode != MODE_OFFBOARD:
        return Y_MODE_LOST
    if not armed:
        return Y_DISARMED
    wn = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if wn > P.max_rate_rad_s:
        O.x[0] = wn
        return Y_RATE
    tilt = C.tilt_rad(R)
    if tilt > P.max_tilt_rad:
        O.x[0] = tilt
        return Y_TILT
    n12 = math.sqrt(nu[0] * nu[0] + nu[1] * nu[1])
    if n12 > P.max_nu_rad_s:
        O.x[0] = n12
        return Y_NU
    return 0


def preflight(X, O, t, mode, armed, landed, pos, R):
    """The pre-flight phase: (reason code or 0, hold): the start, the requests, the timeout;
    zero thrust on the ground, else the free-flight hold where the vehicle is."""
    elapsed = t - X.t_stream0_us
    if armed and mode == MODE_OFFBOARD:
        O.x[0] = C.euler_zyx(R)[0]
        return Y_START, False
    if elapsed >= STREAM_US:
        if mode != MODE_OFFBOARD and RU.request_due(X.requested_us[REQ_OFFBOARD], t):
            return Y_REQ_OFFBOARD, False
        if not armed and RU.request_due(X.requested_us[REQ_ARM], t):
            return Y_REQ_ARM, False
    if elapsed > PREFLIGHT_US:
        return Y_PREFLIGHT_TIMEOUT, False
    if landed:
        X.hold_p_ok = False                  # on the ground: zero thrust
        return 0, False
    if not X.hold_p_ok:                      # airborne (start = hover): hold here
        X.hold_p_ok = True
        X.hold_p[0], X.hold_p[1], X.hold_p[2] = pos
        X.yaw0_rad = C.euler_zyx(R)[0]
    return 0, True


def contact_switch(X, P, t, fresh, f_h):
    """The contact switch (force sensor only): a stale stream's warning / fallback, (14) -> (15)
    and (15) -> (14) after their debounce; a reason code or 0."""
    law, ph = X.law, X.phase
    if not fresh:
        X.on_ok = False
        X.off_ok = False
        if not X.stale_warned:
            return Y_STALE
        if law == LAW_FORCE:
            return Y_STALE_FALLBACK
        return 0
    X.stale_warned = False
    if law == LAW_APPROACH and (ph == APPROACH or ph == FORCE):
        ok, X.on_since_us, fire = RU.debounce(X.on_ok, X.on_since_us, f_h > P.contact_on_n, t,
                                              P.contact_on_us)
        X.on_ok = ok
        if fire:
            return Y_CONTACT                 # (14) -> (15)
    elif law == LAW_FORCE:
        ok, X.off_since_us, fire = RU.debounce(X.off_ok, X.off_since_us, f_h < P.contact_off_n,
                                               t, P.contact_off_us)
        X.off_ok = ok
        if fire:
            return Y_CONTACT_LOST            # (15) -> (14)
    return 0


def hybrid_timing(X, P, t):
    """The hybrid phases' timers: no contact within approach_timeout_s, the force phase's end."""
    ph = X.phase
    contacted = X.contacted
    if ph == APPROACH and not contacted and t - X.t_phase_us > P.approach_timeout_us:
        return Y_APPROACH_TIMEOUT
    if ph == FORCE:
        if not contacted and t - X.t_phase_us > P.approach_timeout_us:
            return Y_FORCE_NO_CONTACT
        if contacted and t - X.traj_t0_us >= P.force_duration_us:
            return Y_FORCE_END
    return 0


def tangential_reference(X, WP, t):
    """(q_d, q_d', q_d'') of (13): the force phase's trajectory, else q_hold at rest."""
    if X.traj_ok:
        shape = TJ.Shape(X.traj_kind, (X.traj_q0[0], X.traj_q0[1]),
                         (X.traj_amplitude[0], X.traj_amplitude[1]), X.traj_duration_s,
                         X.traj_blend_s, X.traj_line_s, X.traj_omega, X.traj_tau_end)
        return TJ.shape_at(shape, WP, X.traj_n_waypoints, (t - X.traj_t0_us) * 1e-6)
    return (X.q_hold[0], X.q_hold[1]), (0.0, 0.0), (0.0, 0.0)


def normal_law(X, P, dec, t, dt_us, f_h, m):
    """(reason code or 0, u_h): (15) with the ramped f_d (the retreat unloads it to 0), else (14)
    on the approach reference or the retreat's h reference, with the carry-over blend after a
    stale-stream fallback."""
    law, ph = X.law, X.phase
    if ph == RETREAT and law == LAW_FORCE:
        # the retreat unloads (15) with f_d -> 0 ...
        x = RU.unload_progress(t, X.unload_t0_us, P.force_ramp_time_s, X.unload_from_n)
        if not x < 1.0:
            return Y_UNLOADED, 0.0
        X.f_d = RU.unload_f_d(x, X.unload_from_n)
        X.i_f = RU.force_integral(X.i_f, f_h, X.f_d, dt_us, P.i_f_limit)
        return 0, C.force_u_h(dec, X.f_d, P.force_ki_1_s * X.i_f, P.force_b_n_s_m)
    if law == LAW_FORCE:
        X.f_d = RU.force_ramp(t, X.ramp_t0_us, P.force_ramp_time_s, X.f_d0, P.force_desired_n)
        X.i_f = RU.force_integral(X.i_f, f_h, X.f_d, dt_us, P.i_f_limit)
        return 0, C.force_u_h(dec, X.f_d, P.force_ki_1_s * X.i_f, P.force_b_n_s_m)
    if ph == RETREAT:
        # ... then (14) on a minimum-jerk h_ref to +retreat_distance_m
        if not X.h_ref_ok:
            X.h_ref_ok = True
            X.h_ref_p0 = dec.h_m
            X.h_ref_d = P.retreat_distance_m - dec.h_m
            X.h_ref_t0_us = t
            X.h_ref_dur_s = P.retreat_duration_s
        if t - X.h_ref_t0_us >= P.retreat_duration_us:
            return Y_RETREAT_END, 0.0
        (h_r, _, _), (hd_r, _, _), (hdd_r, _, _) = RU.minjerk_at(
            (X.h_ref_p0, 0.0, 0.0), (X.h_ref_d, 0.0, 0.0), X.h_ref_t0_us, X.h_ref_dur_s, t)
    else:
        if X.h0_m != X.h0_m:                 # (re)start of the approach reference
            X.h0_m = dec.h_m
            X.h_t0_us = t
        h_r, hd_r, hdd_r = RU.approach_reference(
            X.h0_m, P.approach_h_star_m, (t - X.h_t0_us) * 1e-6, P.approach_kp, P.contact_on_n,
            APPROACH_TIME_FRACTION * P.approach_timeout_s)
    u_h = C.approach_u_h(dec, h_r, P.approach_kp, P.approach_kv, hd_r, hdd_r, m)
    # after a stale-stream fallback: the last (15) output blended out on top of (14)
    if X.carry_from_ok:                      # the first (14) step after the fallback
        X.carry_u = X.carry_from - u_h
        X.carry_t0_us = t
        X.carry_from_ok = False
    du, X.carry_u = RU.carry_blend(X.carry_u, t, X.carry_t0_us, P.force_ramp_time_s)
    return 0, u_h + du


def rate_command(X, P, smp, R, w, nu, u_d, dt_us, fresh):
    """Damping, (17), nu3, Sigma; omega_d and the rate contract (or PX4's loop inverted,
    (A1)-(A4)): (rates, lambda, intended rates, has intended, the normalised torque)."""
    d1, d3, al, m, g = P.sigma_d1_m, P.sigma_d3_m, P.sigma_alpha, P.mass_kg, P.g_m_s2
    # the heading turning with a curved surface (HEADING_NORMAL) is not damped as internal
    # dynamics (the friction-driven swings of HEADING_FORCE are: measured, it flies better)
    nu_damped = C.tilt_nu(R, w, d1, d3, al) if P.push_heading_mode == 1 else nu
    wdot, lam = C.body_command(R, w, nu, u_d, P.nu3_mode, X.yaw0_rad, d1, d3, al, m, g,
                               P.internal_damping_1_s, P.nu3_kappa_1_s, P.yaw_kp_1_s, P.nu3_eps,
                               NU3_LIMIT_RAD_S, nu_damped)
    restart = not X.omega_d_ok or dt_us > OMEGA_D_GAP_US
    od = C.omega_d_next(X.omega_d_ok, (X.omega_d[0], X.omega_d[1], X.omega_d[2]),
                        (X.wdot_prev[0], X.wdot_prev[1], X.wdot_prev[2]), w, dt_us,
                        OMEGA_D_GAP_US)
    X.omega_d_ok = True
    X.omega_d[0], X.omega_d[1], X.omega_d[2] = od
    X.wdot_prev[0], X.wdot_prev[1], X.wdot_prev[2] = wdot
    if not P.px4_loop:
        return C.rate_setpoint(od, wdot, P.period_s), lam, (0.0, 0.0, 0.0), False, \
            (0.0, 0.0, 0.0)
    # (A1)-(A4): the setpoint PX4's PID turns into tau
    if restart:
        for k in range(6):
            X.rinv_state[k] = 0.0
    d = P.tip_offset_frd_m
    if fresh:
        tc = PM.contact_torque(d[0], d[1], d[2], smp.f[0], smp.f[1], smp.f[2], smp.tq[0],
                               smp.tq[1], smp.tq[2])
    else:
        tc = (0.0, 0.0, 0.0)
    ri = X.rinv_state
    k_inv = P.rinv_k
    r = PM.rate_inversion(k_inv, od[0], od[1], od[2], wdot[0], wdot[1], wdot[2], w[0], w[1],
                          w[2], tc[0], tc[1], tc[2], ri[0], ri[1], ri[2], ri[3], ri[4], ri[5],
                          P.period_s, dt_us * 1e-6)
    for k in range(6):
        X.rinv_state[k] = r[3 + k]
    intended = PM.intended_rate(k_inv, od[0], od[1], od[2], wdot[0], wdot[1], wdot[2], w[0],
                                w[1], w[2], r[6], r[7], r[8], P.period_s)
    torque_n = PM.wanted_torque_n(k_inv, od[0], od[1], od[2], wdot[0], wdot[1], wdot[2], w[0],
                                  w[1], w[2], tc[0], tc[1], tc[2], r[6], r[7], r[8])
    return (r[0], r[1], r[2]), lam, intended, True, torque_n


def hybrid(X, P, WP, O, smp, t, dt_us, pos, vel, R, w, nu):
    """The hybrid phases (approach, force, retreat), THEORY 10: decomposition at the tip, the
    contact switch, the timers, (13), (14) / (15), (16) and the rate command. (reason code or 0,
    rates, lambda, intended, has intended, torque_n, f_h, q_l, q_d)."""
    if X.entry_t_us == t:
        dt_us = 0.0                          # the hybrid law starts at this sample
    m = P.mass_kg
    d = (P.tip_offset_frd_m[0], P.tip_offset_frd_m[1], P.tip_offset_frd_m[2])
    y, yd = C.tip_state(pos, vel, R, w, d)
    dec = SF.decompose_at(P.surface_kind, P.surface_geometry, y, yd, m)
    O.x[1] = dec.h_m
    O.xp[0], O.xp[1] = dec.q_l
    fresh = smp.wt_ok and t - smp.wt_us <= P.force_stale_us
    f_h = _NAN
    if fresh:
        f_h, f_l = C.force_components(R, (smp.f[0], smp.f[1], smp.f[2]), dec.n, dec.t1, dec.t2)
    else:
        f_l = (0.0, 0.0)
    O.x[0] = f_h
    z3 = (0.0, 0.0, 0.0)
    nan2 = (_NAN, _NAN)
    code = contact_switch(X, P, t, fresh, f_h)
    if code == 0:
        code = hybrid_timing(X, P, t)
    if code:
        return code, z3, 0.0, z3, False, z3, f_h, nan2, nan2
    q_d, qd_d, qdd_d = tangential_reference(X, WP, t)
    # (13), with its integral (our addition; k_i = 0: the paper's)
    ki = P.tangential_ki
    if ki != 0.0:
        e1 = dec.q_l[0] - q_d[0]
        e2 = dec.q_l[1] - q_d[1]
        if P.periodic_q1:
            e1 = C.wrap_pi(e1)
        if P.periodic_q2:
            e2 = C.wrap_pi(e2)
        X.i_q[0] = RU.tangential_integral(X.i_q[0], e1, dt_us, P.tangential_i_limit)
        X.i_q[1] = RU.tangential_integral(X.i_q[1], e2, dt_us, P.tangential_i_limit)
    u_l = C.tangential_u_l(dec, q_d, qd_d, qdd_d, f_l, m, P.tangential_k, P.tangential_b,
                           (P.periodic_q1, P.periodic_q2), (ki * X.i_q[0], ki * X.i_q[1]))
    # (14) / (15)
    code, u_h = normal_law(X, P, dec, t, dt_us, f_h, m)
    if code:
        return code, z3, 0.0, z3, False, z3, f_h, nan2, nan2
    X.u_h_last = u_h
    if P.push_heading_mode != 0 and X.law == LAW_FORCE and fresh and f_h >= P.contact_on_n:
        # the held heading turns with the normal at the tip or along the contact force
        d_t = P.tip_offset_frd_m
        fe = C.mat_vec(R, (smp.f[0], smp.f[1], smp.f[2]))
        X.yaw0_rad = HD.push_heading_rad(P.push_heading_mode, d_t[0], d_t[1], fe[0], fe[1],
                                         dec.n[0], dec.n[1], X.yaw0_rad)
    # (16), then the rate command
    u_d = C.compose_u(dec, u_l, u_h)
    kdv = P.drag_n_s_m
    if kdv != 0.0:         # the CoM's drag -kdv v cancelled like the friction f_l in (13)
        u_d = (u_d[0] + kdv * vel[0], u_d[1] + kdv * vel[1], u_d[2] + kdv * vel[2])
    rates, lam, intended, has_intended, torque_n = rate_command(X, P, smp, R, w, nu, u_d, dt_us,
                                                                fresh)
    return 0, rates, lam, intended, has_intended, torque_n, f_h, dec.q_l, q_d


def free_flight_phases(X, P, O, t, mode, armed, landed, pos, vel, R, w):
    """The free-flight phases (takeoff, goto, hold, land, the final wait): (reason code or 0,
    hold, rates, lambda). hold: the free-flight hold does the step (rates, lambda unused)."""
    z3 = (0.0, 0.0, 0.0)
    ph = X.phase
    endkind = X.end_kind
    if X.stash_t_us == t:
        # a free-flight phase ended at this sample (the supervisor moved on): its output
        return 0, False, (X.stash[0], X.stash[1], X.stash[2]), X.stash[3]
    if endkind != END_NONE:
        # waiting for HOLD / disarm after the plan
        if (mode == MODE_HOLD) if endkind == END_HOLD else (not armed):
            return Y_END_DONE, False, z3, 0.0
        if RU.request_due(X.requested_us[REQ_HOLD if endkind == END_HOLD else REQ_DISARM], t):
            return Y_END_REQUEST, False, z3, 0.0
        if t - X.t_phase_us > END_CONFIRM_US:
            return Y_END_TIMEOUT, False, z3, 0.0
        return 0, True, z3, 0.0
    if ph == LAND:
        # the land phase (AUTO.LAND lands and disarms)
        if landed and not armed:
            return Y_LANDED, False, z3, 0.0
        if mode != MODE_LAND and not landed and RU.request_due(X.requested_us[REQ_LAND], t):
            return Y_REQ_LAND, False, z3, 0.0
        if landed and armed:
            if not X.landed_ok:
                X.landed_ok = True
                X.landed_since_us = t
            elif t - X.landed_since_us >= DISARM_US and \
                    RU.request_due(X.requested_us[REQ_DISARM], t):
                return Y_REQ_DISARM, False, z3, 0.0
        else:
            X.landed_ok = False
        if t - X.t_phase_us > P.land_timeout_us:
            return Y_LAND_TIMEOUT, False, z3, 0.0
        return 0, True, z3, 0.0
    # takeoff / goto / hold: the minimum-jerk reference
    p_sp, v_sp, a_ff = RU.minjerk_at((X.ref_p0[0], X.ref_p0[1], X.ref_p0[2]),
                                     (X.ref_d[0], X.ref_d[1], X.ref_d[2]),
                                     X.ref_t0_us, X.ref_dur_s, t)
    kdm = P.drag_n_s_m / P.mass_kg     # drag feed-forward: the thrust also overcomes -kdv v
    a_ff = (a_ff[0] + kdm * vel[0], a_ff[1] + kdm * vel[1], a_ff[2] + kdm * vel[2])
    # the heading: the minimum-jerk turn along with the position (the go-to's; else held)
    yaw_sp = X.ref_yaw0_rad
    if X.ref_yaw_d_rad != 0.0:
        yaw_sp += X.ref_yaw_d_rad * RU.minjerk_progress(t, X.ref_t0_us, X.ref_dur_s)[0]
    rates, lam = C.free_flight(pos, vel, R, p_sp, v_sp, a_ff, yaw_sp, P.mass_kg, P.g_m_s2,
                               P.position_kp_1_s2, P.position_kd_1_s, P.attitude_gain_1_s,
                               FREE_MAX_TILT_RAD)
    X.hold_p_ok = True
    X.hold_p[0], X.hold_p[1], X.hold_p[2] = p_sp
    # a phase ending here: the supervisor gets this output, the reference point
    O.rates_sp_frd_rad_s[0], O.rates_sp_frd_rad_s[1], O.rates_sp_frd_rad_s[2] = rates
    O.thrust_n = lam
    O.xp[0], O.xp[1], O.xp[2] = p_sp
    ref_end = X.ref_t0_us + float(int(X.ref_dur_s * 1e6))
    if ph == TAKEOFF and t >= ref_end:
        err = RU.distance_m(pos, p_sp)
        spd = math.sqrt(0 + vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2])
        O.x[0], O.x[1] = err, spd
        if err < 0.15 and spd < 0.3:
            return Y_TAKEOFF_DONE, False, rates, lam
        if t - ref_end > SETTLE_TIMEOUT_US:
            return Y_TAKEOFF_TIMEOUT, False, rates, lam
    elif ph == GOTO and t >= X.settle_until_us:
        d = (P.tip_offset_frd_m[0], P.tip_offset_frd_m[1], P.tip_offset_frd_m[2])
        y, _yd = C.tip_state(pos, vel, R, w, d)
        O.x[0] = RU.distance_m(y, (P.start_tip_ned_m[0], P.start_tip_ned_m[1],
                                   P.start_tip_ned_m[2]))
        return Y_GOTO_END, False, rates, lam
    elif ph == HOLD and t - X.t_phase_us >= HOLD_US:
        return Y_HOLD_END, False, rates, lam
    return 0, False, rates, lam


def hold_here(X, P, pos, vel, R):
    """The free-flight hold at hold_p (or where the vehicle is): (rates, lambda)."""
    if X.hold_p_ok:
        p_h = (X.hold_p[0], X.hold_p[1], X.hold_p[2])
    else:
        p_h = pos
    kdm = P.drag_n_s_m / P.mass_kg
    return C.free_flight(pos, vel, R, p_h, (0.0, 0.0, 0.0),
                         (kdm * vel[0], kdm * vel[1], kdm * vel[2]), X.yaw0_rad,
                         P.mass_kg, P.g_m_s2, P.position_kp_1_s2, P.position_kd_1_s,
                         P.attitude_gain_1_s, FREE_MAX_TILT_RAD)


def clamp_thrust(X, P, O, lam, ph):
    """(reason code or 0, lambda clamped to [0, max_thrust_n]): the first saturation outside
    pre-flight is the supervisor's warning (lambda in O.x[0])."""
    lmax = P.max_thrust_n
    if lam > lmax:
        if not X.sat_warned and ph != PREFLIGHT:
            O.x[0] = lam
            return Y_SATURATED, lam
        return 0, lmax
    if lam < 0.0:
        return 0, 0.0
    return 0, lam


def tip_q_l(P, pos, vel, R, w):
    """q_l of the tool tip (the status outside the hybrid phases)."""
    d = (P.tip_offset_frd_m[0], P.tip_offset_frd_m[1], P.tip_offset_frd_m[2])
    y, _yd = C.tip_state(pos, vel, R, w, d)
    return SF.q_l_at(P.surface_kind, P.surface_geometry, y)


def write_outputs(P, O, ph, law, st_fd, f_h, q_l, q_d, nu, rates, lam, intended, torque_n):
    """The step's outputs (OUTPUT): the setpoint, its normalised thrust, the status numbers."""
    O.rates_sp_frd_rad_s[0], O.rates_sp_frd_rad_s[1], O.rates_sp_frd_rad_s[2] = rates
    ri = O.rates_intended_frd_rad_s
    ri[0], ri[1], ri[2] = intended
    O.thrust_n = lam
    if P.px4_loop:
        O.thrust_norm = PM.thrust_norm_spread(lam, P.max_thrust_n, P.thrust_a, P.spread_g,
                                              torque_n[0], torque_n[1], torque_n[2])
    else:
        O.thrust_norm = lam / P.max_thrust_n
    O.law = float(law)
    O.phase = float(ph)
    O.force_desired_n = st_fd if law == LAW_FORCE else 0.0
    O.force_normal_n = f_h
    O.q_l_m[0], O.q_l_m[1] = q_l
    O.q_d_m[0], O.q_d_m[1] = q_d
    O.nu[0], O.nu[1], O.nu[2] = nu


jitable(monitor, preflight, contact_switch, hybrid_timing, tangential_reference, normal_law,
        rate_command, hybrid, free_flight_phases, hold_here, clamp_thrust, tip_q_l, write_outputs)


def step(X, P, WP, smp, O):
    """The step on the state X (changed in place; ctrl_step puts it back at a reason code), the
    parameters P, the waypoints WP, the sample smp (a Reading) and the outputs O: 0 or a reason
    code. The order of the parts above and the thrust clamp."""
    t = smp.t_us
    dt_us = 0.0 if not X.t_ok else t - X.t_us
    X.t_us = t
    X.t_ok = True
    pos = (smp.pos[0], smp.pos[1], smp.pos[2])
    vel = (smp.vel[0], smp.vel[1], smp.vel[2])
    R = C.quat_to_rot((smp.q[0], smp.q[1], smp.q[2], smp.q[3]))
    w = (smp.w[0], smp.w[1], smp.w[2])
    nu = C.omega_to_nu(P.sigma_d1_m, P.sigma_d3_m, P.sigma_alpha, w)
    mode, armed, landed = smp.mode, smp.armed, smp.landed
    done = X.done
    ph = X.phase
    if not done and X.collision:
        return Y_COLLISION
    if not done:
        code = monitor(X, P, O, t, mode, armed, w, R, nu)
        if code:
            return code
    elif ph == ABORT and mode == MODE_OFFBOARD and armed and \
            RU.request_due(X.requested_us[REQ_HOLD], t):
        return Y_RESEND_HOLD
    law = X.law
    st_fd = 0.0                              # f_d for the status: (15)'s only
    f_h = _NAN
    have_q = False
    q_l = (_NAN, _NAN)
    q_d = (_NAN, _NAN)
    intended = (0.0, 0.0, 0.0)               # the inversion's aim (PX4's loop)
    has_intended = False
    torque_n = (0.0, 0.0, 0.0)               # ... and the normalised torque it asks for
    hold = False                             # the free-flight hold (done, waits, land)
    rates = (0.0, 0.0, 0.0)
    lam = 0.0
    if done:
        hold = True
    elif ph == PREFLIGHT:
        code, hold = preflight(X, O, t, mode, armed, landed, pos, R)
        if code:
            return code
    elif ph == APPROACH or ph == FORCE or ph == RETREAT:
        code, rates, lam, intended, has_intended, torque_n, f_h, q_l, q_d = hybrid(
            X, P, WP, O, smp, t, dt_us, pos, vel, R, w, nu)
        if code:
            return code
        law = X.law
        st_fd = X.f_d
        have_q = True
    else:
        code, hold, rates, lam = free_flight_phases(X, P, O, t, mode, armed, landed, pos, vel,
                                                    R, w)
        if code:
            return code
        X.law = LAW_NONE
        X.omega_d_ok = False                 # law None: omega_d = None
        law = LAW_NONE
    if hold:
        rates, lam = hold_here(X, P, pos, vel, R)
    if law == LAW_NONE:
        X.omega_d_ok = False
    # ---- thrust clamp and status
    code, lam = clamp_thrust(X, P, O, lam, ph)
    if code:
        return code
    if not have_q:
        q_l = tip_q_l(P, pos, vel, R, w)
    if not has_intended:
        intended = rates
    write_outputs(P, O, ph, law, st_fd, f_h, q_l, q_d, nu, rates, lam, intended, torque_n)
    return 0


jitable(step)


@njit
def ctrl_step(ST, PT, WP, reading, OT):
    """One controller step for the sample `reading` (a Reading's fields as a plain tuple: numba
    dispatches a named tuple argument ~1.5 us slower): 0 = done (ST[0] updated, OT[0] filled),
    else a reason code (Y_*), ST[0] as it was and OT[0].x / .xp holding the numbers it concerns.
    ST: the state table (STATE; row 1 keeps row 0 while the step runs), PT: the parameters'
    (PARAMS), OT: the outputs' (OUTPUT), WP: the trajectory's waypoints (DEVNOTES "offboard/")."""
    smp = Reading(*reading)
    X, B = ST[0], ST[1]
    t = smp.t_us
    if X.t_ok and not t > X.t_us:
        return Y_DUPLICATE
    if not X.t_stream0_ok:
        return Y_STREAM
    assign_state(B, X)
    code = step(X, PT[0], WP, smp, OT[0])
    if code:
        assign_state(X, B)                   # a reason code changes nothing
    return code


stamp_dependencies(ctrl_step, SOURCES)
