"""The autopilot's per-period bookkeeping, written once (numba style, like sitl_plant.kernels).

`autopilot.Autopilot` keeps its commander state in the array A (layout below; `mode`,
`sp_pending`, ... are named views of it) and calls these functions for the arithmetic: the
offboard stream, the land detector's timers, auto-disarm, the body-rate ramp, Land, PX4's
position controller (`sitl_plant.px4_mc.fly`); the supervisor (modes, events, strings, the
navigator) stays Python. aerotool.inprocess.fastloop calls the same functions on the same arrays.
DEVNOTES "sitl_plant/" (`autopilot`). Times integer us in float64; world NED, body FRD, wxyz.
"""

from __future__ import annotations

import math

from aerotool.mission.jit import ENABLED as _JIT, layout, njit, stamp_dependencies

from . import kernels as K
from . import px4_mc as MC

__all__ = ["A_SIZE", "MODE_NAMES", "MODE_CODES", "begin", "disarm_due", "rates_setpoint",
           "rates_setpoint_ok", "proof_of_life", "offboard_rates", "hold_rates", "idle",
           "apply_attitude_output", "fly_trajectory", "spool_down", "fly_land", "landed_state",
           "observe"]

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
"""The plant's modes; A[A_MODE] is the index."""
MODE_CODES = {name: float(i) for i, name in enumerate(MODE_NAMES)}
M_POSCTL, M_TAKEOFF, M_HOLD, M_LAND, M_MISSION, M_RTL, M_OFFBOARD = (
    float(i) for i in range(len(MODE_NAMES)))

# A: the commander's state (*_OK: the Optional beside it is not None) and its parameters
A_SIZE = layout(globals(), "A_", [
    ("T", 1),                  # t_us of the current control period
    ("MODE", 1),               # MODE_NAMES index
    ("LS_OK", 1), ("LS", 1),   # landed since, us
    ("AB_OK", 1), ("AB", 1),   # airborne since (armed), us
    ("TAKEN", 1),              # has flown since arming
    ("TD_OK", 1), ("TD", 1),   # touch-down (Land's spool-down), us
    ("SPF_OK", 1), ("SPF", 1), ("SPL_OK", 1), ("SPL", 1),   # the setpoint stream: first, last
    ("PEND_OK", 1), ("PEND", 4),       # body rates FRD rad/s + thrust, not yet applied
    ("LATEST_OK", 1), ("LATEST", 4),
    ("SUB", 1),                # the physics substep PEND takes effect at (PX4's rate loop)
    ("FRESH", 1),              # the next rate setpoint starts an offboard session (no ramp)
    ("NORM", 1),               # normalised thrust of the setpoint in force
    ("WD_END", 3),             # w_d at the end of the period, FRD rad/s
    ("TGT", 3), ("TYAW", 1),   # position-controller targets (set at mode entry), NED m, rad
    ("QDES", 4),               # desired attitude of the last position / attitude control
    ("PC_ACTIVE", 1), ("PC_WAS", 1),   # the position controller ran this / the last period
    ("H", 1), ("NORMAL", 3),   # tool tip to surface (m) and its normal (NED): the physics'
    ("WAS_LANDED", 1),         # the land detector's state the commander last reported
    # parameters
    ("LOSS_US", 1),            # COM_OF_LOSS_T, us
    ("THRUST_MAX", 1), ("PERIOD_S", 1), ("N_SUB", 1), ("LAND_SPEED", 1),
])


@njit
def land_changed(A, R):
    """Armed and the land detector's state differs from the one the commander last reported:
    the supervisor says "Takeoff detected" / "Landing detected" (Commander.cpp)."""
    landed = 1.0 if R[K.R_LANDED] != 0.0 else 0.0
    return R[K.R_ARMED] != 0.0 and landed != A[A_WAS_LANDED]


@njit
def proof_of_life(A, t):
    """Any valid setpoint at t keeps the offboard stream alive."""
    if A[A_SPL_OK] == 0.0 or t - A[A_SPL] > OFFBOARD_STREAM_MAX_GAP_US:
        A[A_SPF_OK] = 1.0
        A[A_SPF] = t
    A[A_SPL_OK] = 1.0
    A[A_SPL] = t


@njit
def rates_setpoint_ok(wx, wy, wz, thrust_norm):
    """A body-rate setpoint the plant accepts: finite, thrust in [0, 1], |rate| <= 100 rad/s."""
    if not (math.isfinite(wx) and math.isfinite(wy) and math.isfinite(wz)
            and math.isfinite(thrust_norm)):
        return False
    return (0.0 <= thrust_norm <= 1.0
            and max(abs(wx), abs(wy), abs(wz)) <= MAX_SETPOINT_RATE_RAD_S)


@njit
def rates_setpoint(A, t, wx, wy, wz, thrust_norm, sub):
    """A valid body-rate setpoint received at t (Autopilot.on_setpoint): proof of life, pending
    for the next update (from physics substep `sub` with PX4's rate loop), the latest."""
    proof_of_life(A, t)
    A[A_SUB] = sub
    A[A_PEND_OK] = 1.0
    A[A_LATEST_OK] = 1.0
    A[A_PEND] = A[A_LATEST] = wx
    A[A_PEND + 1] = A[A_LATEST + 1] = wy
    A[A_PEND + 2] = A[A_LATEST + 2] = wz
    A[A_PEND + 3] = A[A_LATEST + 3] = thrust_norm


@njit
def disarm_due(A, R, t):
    """Auto-disarm (COM_DISARM_LAND): armed, landed this long, and flown since arming or in Land."""
    return (R[K.R_ARMED] != 0.0 and A[A_LS_OK] != 0.0 and t - A[A_LS] >= COM_DISARM_LAND_US
            and (A[A_TAKEN] != 0.0 or A[A_MODE] == M_LAND))


BEGIN_LOST, BEGIN_DISARM = 1, 2
"""What `begin` leaves to the owner: the offboard failsafe, the auto-disarm."""


@njit
def begin(A, R, t):
    """The start of the control period at t: the land detector's timers (landed since, airborne
    since arming, has flown, touch-down cleared in the air). Returns what the owner must do
    first: BEGIN_LOST (OFFBOARD, no setpoint within COM_OF_LOSS_T: the failsafe; the auto-disarm
    is checked after it, `disarm_due`), BEGIN_DISARM (`disarm_due`), or 0."""
    A[A_T] = t
    A[A_PC_WAS] = A[A_PC_ACTIVE]
    A[A_PC_ACTIVE] = 0.0
    if R[K.R_LANDED] != 0.0:
        if A[A_LS_OK] == 0.0:
            A[A_LS_OK] = 1.0
            A[A_LS] = t
        A[A_AB_OK] = 0.0
    else:
        A[A_LS_OK] = 0.0
        A[A_TD_OK] = 0.0
        if R[K.R_ARMED] != 0.0:
            if A[A_AB_OK] == 0.0:
                A[A_AB_OK] = 1.0
                A[A_AB] = t
            elif t - A[A_AB] >= TAKEN_OFF_AFTER_US:
                A[A_TAKEN] = 1.0
    if A[A_MODE] == M_OFFBOARD and (A[A_SPL_OK] == 0.0 or t - A[A_SPL] > A[A_LOSS_US]):
        return BEGIN_LOST
    return BEGIN_DISARM if disarm_due(A, R, t) else 0


@njit
def hold_rates(A, R, wx, wy, wz):
    """w_d = (wx, wy, wz) over the whole period, no feed-forward."""
    R[K.R_WD0] = wx
    R[K.R_WD0 + 1] = wy
    R[K.R_WD0 + 2] = wz
    for i in range(3):
        R[K.R_DWD + i] = 0.0
        R[K.R_WFF + i] = 0.0
    R[K.R_SW_SUB] = 0.0
    A[A_WD_END] = wx
    A[A_WD_END + 1] = wy
    A[A_WD_END + 2] = wz


@njit
def offboard_rates(A, R, RP):
    """OFFBOARD body rates + thrust for this period (autopilot module doc): the pending setpoint
    is the rate to reach at the end of the period, w_d ramps to it from the last one with
    wdot_ff = delta / T; the first of a session and PX4's rate loop hold it (no ramp); with PX4's
    loop one that arrived inside the period takes over at its substep (kernels.switch_setpoint).
    No new setpoint: the last one is held."""
    if A[A_PEND_OK] == 0.0:
        for i in range(3):
            R[K.R_WD0 + i] = A[A_WD_END + i]
            R[K.R_DWD + i] = 0.0
            R[K.R_WFF + i] = 0.0
        return
    A[A_PEND_OK] = 0.0
    wx, wy, wz, tn = A[A_PEND], A[A_PEND + 1], A[A_PEND + 2], A[A_PEND + 3]
    sub = A[A_SUB]
    A[A_SUB] = 0.0
    A[A_NORM] = tn
    px4 = RP[K.RP_MODE] == K.RATE_PX4
    if px4 and A[A_FRESH] == 0.0 and 0.0 < sub < A[A_N_SUB]:
        R[K.R_SW_SUB] = sub
        R[K.R_SW_WD] = wx
        R[K.R_SW_WD + 1] = wy
        R[K.R_SW_WD + 2] = wz
        R[K.R_SW_THRUST] = tn * A[A_THRUST_MAX]
        A[A_WD_END] = wx
        A[A_WD_END + 1] = wy
        A[A_WD_END + 2] = wz
        return
    R[K.R_THRUST_CMD] = tn * A[A_THRUST_MAX]
    if A[A_FRESH] != 0.0 or px4:
        A[A_FRESH] = 0.0
        hold_rates(A, R, wx, wy, wz)
        return
    inv_t = 1.0 / A[A_PERIOD_S]
    inv_n = 1.0 / A[A_N_SUB]
    for i in range(3):
        sx = A[A_WD_END + i]
        e = A[A_PEND + i] - sx
        R[K.R_WD0 + i] = sx
        R[K.R_DWD + i] = e * inv_n
        R[K.R_WFF + i] = e * inv_t
        A[A_WD_END + i] = A[A_PEND + i]


@njit
def idle(A, R, MS):
    """Motors at zero thrust, no rates, the integrators (rate PID, PX4's velocity) reset."""
    R[K.R_THRUST_CMD] = 0.0
    A[A_NORM] = 0.0
    hold_rates(A, R, 0.0, 0.0, 0.0)
    for i in range(3):
        R[K.R_PID_INT + i] = 0.0
        MS[MC.MS_VEL_INT + i] = 0.0


@njit
def apply_attitude_output(A, R, MS, thrust_norm):
    """PX4's attitude controller output in MS (rate setpoint, q_sp) and a normalised thrust into
    the rate loop."""
    tn = min(max(thrust_norm, 0.0), 1.0)
    R[K.R_THRUST_CMD] = tn * A[A_THRUST_MAX]
    A[A_NORM] = tn
    for i in range(4):
        A[A_QDES + i] = MS[MC.MS_Q_SP + i]
    hold_rates(A, R, MS[MC.MS_RATE_SP], MS[MC.MS_RATE_SP + 1], MS[MC.MS_RATE_SP + 2])


@njit
def fly_trajectory(A, R, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz, offboard):
    """The trajectory setpoint in SPT for this control period: PX4's position controller,
    thrust to attitude and attitude controller (`px4_mc.fly`) -> body-rate setpoint and thrust
    for the rate loop. The plant's own modes skip PX4's take-off state machine (their take-off
    and landing are their own); OFFBOARD runs it (spool-up, want_takeoff, ramp)."""
    armed = R[K.R_ARMED] != 0.0
    landed = R[K.R_LANDED] != 0.0
    if offboard and A[A_PC_WAS] == 0.0:
        # while position control was off PX4 kept the take-off state "skipped" (flight when
        # armed: MulticopterPositionControl::Run's else branch); landed, fly() makes it ready
        MC.takeoff_update(MS, MP, armed, landed, False, t * 1e-6, True)
    A[A_PC_ACTIVE] = 1.0
    recent = offboard and A[A_SPL_OK] != 0.0 and t - A[A_SPL] < WANT_TAKEOFF_AGE_US
    tn = MC.fly(MS, MP, SPT, A[A_PERIOD_S], t * 1e-6, px, py, pz, vx, vy, vz, qw, qx, qy, qz,
                armed, landed, recent, not offboard)
    apply_attitude_output(A, R, MS, tn)


@njit
def spool_down(A, R, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz):
    """Landed and descending (Land, a navigator's landing): the descent setpoint in SPT flown on,
    its thrust ramped to zero over LAND_SPOOLDOWN_S from the touch-down, then idle."""
    if A[A_TD_OK] == 0.0:
        A[A_TD_OK] = 1.0
        A[A_TD] = t
    frac = 1.0 - (t - A[A_TD]) * 1e-6 / LAND_SPOOLDOWN_S
    if frac <= 0.0:
        idle(A, R, MS)
        return
    fly_trajectory(A, R, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz, False)
    R[K.R_THRUST_CMD] *= frac


@njit
def fly_land(A, R, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz):
    """Land (no failsafe retreat running): hold x, y, z on velocity only (the land speed), the
    heading held; landed, the spool-down."""
    for i in range(MC.SP_SIZE):
        SPT[i] = math.nan
    SPT[MC.SP_POS] = A[A_TGT]
    SPT[MC.SP_POS + 1] = A[A_TGT + 1]
    SPT[MC.SP_VEL] = 0.0
    SPT[MC.SP_VEL + 1] = 0.0
    SPT[MC.SP_VEL + 2] = A[A_LAND_SPEED]
    SPT[MC.SP_YAW] = A[A_TYAW]
    if R[K.R_LANDED] != 0.0:
        spool_down(A, R, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz)
    else:
        fly_trajectory(A, R, MS, MP, SPT, t, px, py, pz, vx, vy, vz, qw, qx, qy, qz, False)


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
def observe(A, R, ST):
    """After the physics of a period: the land detector and the contact check from the physics
    state ST (a sitl_plant.kernels BODY table)."""
    S = ST[0]
    R[K.R_LANDED] = 1.0 if S.landed else 0.0
    A[A_H] = S.h_m
    for i in range(3):
        A[A_NORMAL + i] = S.normal_ned[i]


def warm_up(A, R, RP, MS, MP, SPT, S) -> None:
    """Compile (or load) every function above for the owner's argument types, on copies: a
    fresh checkout compiles them before the first lockstep step, not inside it."""
    A, R, MS, SPT = A.copy(), R.copy(), MS.copy(), SPT.copy()
    est = (0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    rates_setpoint_ok(0.0, 0.0, 0.0, 0.5)
    rates_setpoint(A, 0, 0.0, 0.0, 0.0, 0.5, 0.0)
    proof_of_life(A, 0)
    begin(A, R, 0)
    disarm_due(A, R, 0)
    offboard_rates(A, R, RP)
    idle(A, R, MS)
    apply_attitude_output(A, R, MS, 0.5)
    fly_trajectory(A, R, MS, MP, SPT, 0, *est, True)
    spool_down(A, R, MS, MP, SPT, 0, *est)
    fly_land(A, R, MS, MP, SPT, 0, *est)
    observe(A, R, S.copy())


SOURCES = (K, MC, *K.SOURCES)
"""Modules compiled into these functions (their layouts and functions): the on-disk caches
depend on their source too."""
if _JIT:
    for _fn in (proof_of_life, rates_setpoint_ok, rates_setpoint, begin, disarm_due, hold_rates,
                offboard_rates, idle, apply_attitude_output, fly_trajectory, spool_down,
                fly_land, landed_state, observe):
        stamp_dependencies(_fn, SOURCES)
