"""The autopilot's per-period bookkeeping, written once (numba style, like sitl_plant.kernels).

`autopilot.Autopilot` keeps its commander state in the one-row table A of the COMMANDER record
(`mission.jit.Record`; its `mode`, `sp_pending`, ... are named views of it; the kernels take the
table and work on its row) and calls these functions for the arithmetic: the
offboard stream, the land detector's timers, auto-disarm, the body-rate ramp, Land, PX4's
position controller (`sitl_plant.px4_mc.fly`); the supervisor (modes, events, strings, the
navigator) stays Python. aerotool.inprocess.fastloop calls the same functions on the same
tables.
DEVNOTES "sitl_plant/" (`autopilot`). Times integer us in float64; world NED, body FRD, wxyz.
"""

from __future__ import annotations

import math

from aerotool.mission.jit import ENABLED as _JIT, Record, b1, f8, i8, njit, stamp_dependencies

from . import kernels as K
from . import px4_mc as MC

__all__ = ["COMMANDER", "MODE_NAMES", "MODE_CODES", "begin", "disarm_due", "rates_setpoint",
           "rates_setpoint_ok", "proof_of_life", "offboard_rates", "hold_rates", "idle",
           "apply_attitude_output", "fly_attitude", "fly_trajectory", "spool_down", "fly_land",
           "landed_state", "observe", "save_commander"]

COM_DISARM_LAND_US = 2_000_000           # auto-disarm this long after landing
TAKEN_OFF_AFTER_US = 1_000_000           # airborne this long since arming = "has flown"
OFFBOARD_STREAM_MAX_GAP_US = 500_000     # a gap longer than this starts a new stream (bookkeeping)
LAND_SPOOLDOWN_S = 0.5                   # thrust ramps to zero this fast after touch-down, s
WANT_TAKEOFF_AGE_US = 1_000_000          # offboard want_takeoff: a setpoint younger than this
MAX_SETPOINT_RATE_RAD_S = 100.0
"""A SET_ATTITUDE_TARGET body rate above this is absurd and the setpoint is rejected."""

# MAV_LANDED_STATE
LANDED_STATE_UNDEFINED = 0
LANDED_STATE_ON_GROUND = 1
LANDED_STATE_IN_AIR = 2
LANDED_STATE_TAKEOFF = 3
LANDED_STATE_LANDING = 4

MODE_NAMES = ("POSCTL", "TAKEOFF", "HOLD", "LAND", "MISSION", "RTL", "OFFBOARD")
"""The plant's modes; COMMANDER.mode is the index (an int code)."""
MODE_CODES = {name: i for i, name in enumerate(MODE_NAMES)}
M_POSCTL, M_TAKEOFF, M_HOLD, M_LAND, M_MISSION, M_RTL, M_OFFBOARD = range(len(MODE_NAMES))

COMMANDER = Record("CommanderState", (
    f8("t_us", "us", "start of the current control period"),
    i8("mode", "the flight mode: a MODE_NAMES index (M_POSCTL ... M_OFFBOARD)"),
    b1("landed_since_ok", "landed_since_us is set"),
    f8("landed_since_us", "us", "landed since (the land detector)"),
    b1("airborne_since_ok", "airborne_since_us is set"),
    f8("airborne_since_us", "us", "airborne since, armed"),
    b1("taken_off", "has flown since arming"),
    b1("touchdown_ok", "touchdown_us is set"),
    f8("touchdown_us", "us", "Land's touch-down (its spool-down counts from it)"),
    b1("sp_first_ok", "sp_first_us is set"),
    f8("sp_first_us", "us", "the offboard setpoint stream's start"),
    b1("sp_last_ok", "sp_last_us is set"),
    f8("sp_last_us", "us", "the latest valid setpoint (proof of life)"),
    b1("sp_pending_ok", "a rate setpoint is pending"),
    f8("sp_pending", "rad/s, 1", "body rates FRD + normalised thrust, not yet applied", 4),
    b1("sp_latest_ok", "sp_latest is set"),
    f8("sp_latest", "rad/s, 1", "the latest rate setpoint: body rates FRD + thrust", 4),
    f8("sp_sub", "", "the physics substep sp_pending takes effect at (PX4's rate loop)"),
    b1("offboard_fresh", "the next rate setpoint starts an offboard session (held, no ramp)"),
    f8("setpoint_norm", "", "normalised thrust of the setpoint in force"),
    f8("wd_end", "rad/s", "w_d at the end of the period, FRD", 3),
    f8("target_pos", "m", "the position controller's target (set at mode entry), NED", 3),
    f8("target_yaw", "rad", "its heading"),
    f8("q_des", "", "desired attitude of the last position / attitude control, wxyz", 4),
    b1("pc_active", "the position controller ran this period"),
    b1("pc_was_active", "... and in the last one"),
    f8("h_m", "m", "tool tip to the surface (the physics', for the failsafe's retreat)"),
    f8("normal_ned", "", "the surface normal there, NED", 3),
    b1("was_landed", "the land detector's state the commander last reported"),
    f8("loss_timeout_us", "us", "COM_OF_LOSS_T (a parameter)"),
    f8("max_thrust_n", "N", "max collective thrust (a parameter)"),
    f8("control_period_s", "s", "the control period (a parameter)"),
    i8("n_sub", "physics steps per control period (a parameter)"),
    f8("land_speed_m_s", "m/s", "Land's descent speed, MPC_LAND_SPEED (a parameter)"),
), "The commander's state and parameters (one row; `autopilot.Autopilot` views it by name).")

save_commander_row = COMMANDER.assign


@njit
def save_commander(dst, src):
    """Copy the COMMANDER table src's row into dst's (the fused loop's undo)."""
    save_commander_row(dst[0], src[0])


@njit
def land_changed(AT, RT):
    """Armed and the land detector's state differs from the one the commander last reported:
    the supervisor says "Takeoff detected" / "Landing detected" (Commander.cpp)."""
    A = AT[0]
    R = RT[0]
    landed = R.landed
    return R.armed and landed != A.was_landed


@njit
def proof_of_life(AT, t):
    """Any valid setpoint at t keeps the offboard stream alive."""
    A = AT[0]
    if not A.sp_last_ok or t - A.sp_last_us > OFFBOARD_STREAM_MAX_GAP_US:
        A.sp_first_ok = True
        A.sp_first_us = t
    A.sp_last_ok = True
    A.sp_last_us = t


@njit
def rates_setpoint_ok(wx, wy, wz, thrust_norm):
    """A body-rate setpoint the plant accepts: finite, thrust in [0, 1], |rate| <= 100 rad/s."""
    if not (math.isfinite(wx) and math.isfinite(wy) and math.isfinite(wz)
            and math.isfinite(thrust_norm)):
        return False
    return (0.0 <= thrust_norm <= 1.0
            and max(abs(wx), abs(wy), abs(wz)) <= MAX_SETPOINT_RATE_RAD_S)


@njit
def rates_setpoint(AT, t, wx, wy, wz, thrust_norm, sub):
    """A valid body-rate setpoint received at t (Autopilot.on_setpoint): proof of life, pending
    for the next update (from physics substep `sub` with PX4's rate loop), the latest."""
    A = AT[0]
    proof_of_life(AT, t)
    A.sp_sub = sub
    A.sp_pending_ok = True
    A.sp_latest_ok = True
    A.sp_pending[0] = A.sp_latest[0] = wx
    A.sp_pending[1] = A.sp_latest[1] = wy
    A.sp_pending[2] = A.sp_latest[2] = wz
    A.sp_pending[3] = A.sp_latest[3] = thrust_norm


@njit
def disarm_due(AT, RT, t):
    """Auto-disarm (COM_DISARM_LAND): armed, landed this long, and flown since arming or in Land."""
    A = AT[0]
    R = RT[0]
    return (R.armed and A.landed_since_ok
            and t - A.landed_since_us >= COM_DISARM_LAND_US
            and (A.taken_off or A.mode == M_LAND))


BEGIN_LOST, BEGIN_DISARM, BEGIN_LAND_CHANGED = 1, 2, 4
"""What `begin` leaves to the owner: the offboard failsafe or the auto-disarm (one of them), and
(a bit beside it) the land detector's change to report."""


@njit
def begin(AT, RT, t):
    """The start of the control period at t: the land detector's timers (landed since, airborne
    since arming, has flown, touch-down cleared in the air). Returns what the owner must do
    first: BEGIN_LOST (OFFBOARD, no setpoint within COM_OF_LOSS_T: the failsafe; the auto-disarm
    is checked after it, `disarm_due`), BEGIN_DISARM (`disarm_due`), or 0; plus
    BEGIN_LAND_CHANGED when `land_changed` (the land detector's state is then taken as reported:
    one call instead of two, a table's dispatch costs ~1 us)."""
    A = AT[0]
    R = RT[0]
    changed = BEGIN_LAND_CHANGED if land_changed(AT, RT) else 0
    A.was_landed = R.landed
    A.t_us = t
    A.pc_was_active = A.pc_active
    A.pc_active = False
    if R.landed:
        if not A.landed_since_ok:
            A.landed_since_ok = True
            A.landed_since_us = t
        A.airborne_since_ok = False
    else:
        A.landed_since_ok = False
        A.touchdown_ok = False
        if R.armed:
            if not A.airborne_since_ok:
                A.airborne_since_ok = True
                A.airborne_since_us = t
            elif t - A.airborne_since_us >= TAKEN_OFF_AFTER_US:
                A.taken_off = True
    if A.mode == M_OFFBOARD and (not A.sp_last_ok or t - A.sp_last_us > A.loss_timeout_us):
        return BEGIN_LOST | changed
    return (BEGIN_DISARM if disarm_due(AT, RT, t) else 0) | changed


@njit
def hold_rates(AT, RT, wx, wy, wz):
    """w_d = (wx, wy, wz) over the whole period, no feed-forward."""
    A = AT[0]
    R = RT[0]
    R.wd0[0] = wx
    R.wd0[1] = wy
    R.wd0[2] = wz
    for i in range(3):
        R.dwd[i] = 0.0
        R.wff[i] = 0.0
    R.sw_sub = 0.0
    A.wd_end[0] = wx
    A.wd_end[1] = wy
    A.wd_end[2] = wz


@njit
def offboard_rates(AT, RT, RPT):
    """OFFBOARD body rates + thrust for this period (autopilot module doc): the pending setpoint
    is the rate to reach at the end of the period, w_d ramps to it from the last one with
    wdot_ff = delta / T; the first of a session and PX4's rate loop hold it (no ramp); with PX4's
    loop one that arrived inside the period takes over at its substep (kernels.switch_setpoint).
    No new setpoint: the last one is held."""
    A = AT[0]
    R = RT[0]
    RP = RPT[0]
    if not A.sp_pending_ok:
        for i in range(3):
            R.wd0[i] = A.wd_end[i]
            R.dwd[i] = 0.0
            R.wff[i] = 0.0
        return
    A.sp_pending_ok = False
    wx, wy, wz, tn = A.sp_pending[0], A.sp_pending[1], A.sp_pending[2], A.sp_pending[3]
    sub = A.sp_sub
    A.sp_sub = 0.0
    A.setpoint_norm = tn
    px4 = RP.mode == K.RATE_PX4
    if px4 and not A.offboard_fresh and 0.0 < sub < A.n_sub:
        R.sw_sub = sub
        R.sw_wd[0] = wx
        R.sw_wd[1] = wy
        R.sw_wd[2] = wz
        R.sw_thrust_n = tn * A.max_thrust_n
        A.wd_end[0] = wx
        A.wd_end[1] = wy
        A.wd_end[2] = wz
        return
    R.thrust_cmd = tn * A.max_thrust_n
    if A.offboard_fresh or px4:
        A.offboard_fresh = False
        hold_rates(AT, RT, wx, wy, wz)
        return
    inv_t = 1.0 / A.control_period_s
    inv_n = 1.0 / A.n_sub
    for i in range(3):
        sx = A.wd_end[i]
        e = A.sp_pending[i] - sx
        R.wd0[i] = sx
        R.dwd[i] = e * inv_n
        R.wff[i] = e * inv_t
        A.wd_end[i] = A.sp_pending[i]


@njit
def idle(AT, RT, MS):
    """Motors at zero thrust, no rates, the integrators (rate PID, PX4's velocity) reset."""
    A = AT[0]
    R = RT[0]
    R.thrust_cmd = 0.0
    A.setpoint_norm = 0.0
    hold_rates(AT, RT, 0.0, 0.0, 0.0)
    for i in range(3):
        R.pid_int[i] = 0.0
        MS[0].vel_int[i] = 0.0


@njit
def apply_attitude_output(AT, RT, MS, thrust_norm):
    """PX4's attitude controller output in MS (a px4_mc STATE table: rate setpoint, q_sp) and a
    normalised thrust into the rate loop."""
    A = AT[0]
    R = RT[0]
    tn = min(max(thrust_norm, 0.0), 1.0)
    R.thrust_cmd = tn * A.max_thrust_n
    A.setpoint_norm = tn
    for i in range(4):
        A.q_des[i] = MS[0].q_sp[i]
    rs = MS[0].rate_sp
    hold_rates(AT, RT, rs[0], rs[1], rs[2])


@njit
def fly_attitude(AT, RT, MS, MP, qw, qx, qy, qz, dw, dx, dy, dz, yawspeed, thrust_norm):
    """OFFBOARD attitude + thrust: PX4's attitude controller (`px4_mc.attitude_control`) from the
    attitude q to the held setpoint q_d (wxyz, body FRD -> NED; yaw-rate feed-forward rad/s, NaN
    none), position control not running (its velocity integral reset) -> body-rate setpoint and
    the normalised thrust for the rate loop."""
    ms = MS[0]
    for i in range(3):
        ms.vel_int[i] = 0.0
    ms.q_sp[0] = dw
    ms.q_sp[1] = dx
    ms.q_sp[2] = dy
    ms.q_sp[3] = dz
    MC.attitude_control(ms, MP[0], qw, qx, qy, qz, dw, dx, dy, dz, yawspeed)
    apply_attitude_output(AT, RT, MS, thrust_norm)


@njit
def fly_trajectory(AT, RT, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz, offboard):
    """The trajectory setpoint in SPT (px4_mc tables: MS STATE, MP PARAMS, SPT SETPOINT) for this
    control period: PX4's position controller, thrust to attitude and attitude controller
    (`px4_mc.fly`) -> body-rate setpoint and thrust for the rate loop. The plant's own modes
    skip PX4's take-off state machine (their take-off and landing are their own); OFFBOARD runs
    it (spool-up, want_takeoff, ramp)."""
    A = AT[0]
    R = RT[0]
    armed = R.armed
    landed = R.landed
    if offboard and not A.pc_was_active:
        # while position control was off PX4 kept the take-off state "skipped" (flight when
        # armed: MulticopterPositionControl::Run's else branch); landed, fly() makes it ready
        MC.takeoff_update(MS[0], MP[0], armed, landed, False, t * 1e-6, True)
    A.pc_active = True
    recent = offboard and A.sp_last_ok and t - A.sp_last_us < WANT_TAKEOFF_AGE_US
    tn = MC.fly(MS[0], MP[0], SPT[0], A.control_period_s, t * 1e-6, px, py, pz, vx, vy, vz, qw,
                qx, qy, qz, armed, landed, recent, not offboard)
    apply_attitude_output(AT, RT, MS, tn)


@njit
def spool_down(AT, RT, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz):
    """Landed and descending (Land, a navigator's landing): the descent setpoint in SPT flown on,
    its thrust ramped to zero over LAND_SPOOLDOWN_S from the touch-down, then idle."""
    A = AT[0]
    R = RT[0]
    if not A.touchdown_ok:
        A.touchdown_ok = True
        A.touchdown_us = t
    frac = 1.0 - (t - A.touchdown_us) * 1e-6 / LAND_SPOOLDOWN_S
    if frac <= 0.0:
        idle(AT, RT, MS)
        return
    fly_trajectory(AT, RT, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz, False)
    R.thrust_cmd *= frac


@njit
def fly_land(AT, RT, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz):
    """Land (no failsafe retreat running): hold x, y, z on velocity only (the land speed), the
    heading held; landed, the spool-down."""
    A = AT[0]
    R = RT[0]
    sp = SPT[0]
    MC.unset(sp)
    sp.position_ned_m[0] = A.target_pos[0]
    sp.position_ned_m[1] = A.target_pos[1]
    sp.velocity_ned_m_s[0] = 0.0
    sp.velocity_ned_m_s[1] = 0.0
    sp.velocity_ned_m_s[2] = A.land_speed_m_s
    sp.yaw_rad = A.target_yaw
    if R.landed:
        spool_down(AT, RT, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz)
    else:
        fly_trajectory(AT, RT, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz, False)


@njit
def landed_state(landed, armed, mode, takeoff_running, nav_landing):
    """MAV_LANDED_STATE for EXTENDED_SYS_STATE (mode: a MODE_NAMES index; takeoff_running: the
    plant's AUTO.TAKEOFF climb is under way; nav_landing: the navigator is landing)."""
    if landed:
        if armed and mode == M_TAKEOFF and takeoff_running:
            return LANDED_STATE_TAKEOFF
        return LANDED_STATE_ON_GROUND
    if mode == M_LAND and armed:
        return LANDED_STATE_LANDING
    if (mode == M_MISSION or mode == M_RTL) and armed and nav_landing:
        return LANDED_STATE_LANDING
    if mode == M_TAKEOFF and armed:
        return LANDED_STATE_TAKEOFF
    return LANDED_STATE_IN_AIR


@njit
def observe(AT, RT, ST):
    """After the physics of a period: the land detector and the contact check from the physics
    state ST (a sitl_plant.kernels BODY table)."""
    A = AT[0]
    R = RT[0]
    S = ST[0]
    R.landed = S.landed
    A.h_m = S.h_m
    for i in range(3):
        A.normal_ned[i] = S.normal_ned[i]


def warm_up(A, R, RP, MS, MP, SPT, S) -> None:
    """Compile (or load) every function above for the owner's argument types, on copies: a
    fresh checkout compiles them before the first lockstep step, not inside it."""
    A, R, MS, SPT = A.copy(), R.copy(), MS.copy(), SPT.copy()   # numpy tables (compiled)
    est = (0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    rates_setpoint_ok(0.0, 0.0, 0.0, 0.5)
    rates_setpoint(A, 0, 0.0, 0.0, 0.0, 0.5, 0.0)
    proof_of_life(A, 0)
    begin(A, R, 0)
    disarm_due(A, R, 0)
    offboard_rates(A, R, RP)
    idle(A, R, MS)
    apply_attitude_output(A, R, MS, 0.5)
    fly_attitude(A, R, MS, MP, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, math.nan, 0.5)
    fly_trajectory(A, R, MS, MP, SPT, 0, *est, True)
    spool_down(A, R, MS, MP, SPT, 0, *est)
    fly_land(A, R, MS, MP, SPT, 0, *est)
    observe(A, R, S.copy())


SOURCES = (K, MC, *K.SOURCES)
"""Modules compiled into these functions (their records and functions): the on-disk caches
depend on their source too."""
if _JIT:
    for _fn in (proof_of_life, rates_setpoint_ok, rates_setpoint, begin, disarm_due, hold_rates,
                offboard_rates, idle, apply_attitude_output, fly_attitude, fly_trajectory,
                spool_down, fly_land, landed_state, observe, save_commander):
        stamp_dependencies(_fn, SOURCES)
