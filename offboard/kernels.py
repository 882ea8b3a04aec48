"""The offboard controller's step, the one implementation: `ctrl_step(CS, CP, WP, smp, OUT)`.

Everything the controller computes per sample, in every phase (monitor, free flight, the hybrid
laws, debounce, ramps, integrals, timers, thrust clamp, status numbers), built from
offboard.control / rules / px4_model compiled in (`mission.jit`). It commits a step or returns a
reason code (Y_*) for the supervisor (`offboard.core.OffboardCore._handle`), which acts and runs
it again on the same sample: DEVNOTES "The compiled fast paths" has the contract and the marks.
Layouts from the field lists below; times integer us in float64; world NED, body FRD, wxyz.
"""

from __future__ import annotations

import math

from mission import surfaces as SF
from mission import timing as TM
from mission import trajectories as TJ
from mission.jit import jitable, layout, njit, stamp_dependencies

from . import control as C
from . import px4_model as PM
from . import rules as RU

__all__ = ["ctrl_step", "PHASES", "MODES", "LAW_NAMES", "OUT_SIZE", "SOURCES"]

_NAN = float("nan")


PHASES = {"takeoff": 1, "goto": 2, "approach": 3, "force": 4, "retreat": 5, "hold": 6,
          "land": 7}
"""The phases the fused loop (aerotool.fastloop) may step; PHASE_CODES adds the others."""
PHASE_CODES = {"preflight": 0, **PHASES, "abort": 8, "done": 9}
LAWS = {None: 0, "approach": 1, "force": 2}
LAW_NAMES = {0: None, 1: "approach", 2: "force"}
MODES = {"OFFBOARD": 1, "HOLD": 2, "LAND": 3, "POSCTL": 4, "TAKEOFF": 5}
REQUESTS = ("offboard", "arm", "hold", "land", "disarm")
"""The requests whose last time CS holds (C_REQ + index; NaN: never sent)."""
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
SOURCES = (C, RU, SF, TJ, PM, TM)
"""The modules whose functions are compiled into `ctrl_step` (its cache depends on them)."""
jitable(C.quat_to_rot, C.euler_zyx, C.tilt_rad, C.wrap_pi, C.mat_vec, C.tip_state,
        C.tangential_u_l, C.approach_u_h, C.force_u_h, C.compose_u, C.decode, C.omega_to_nu,
        C.nu_to_omega, C.nu3dot_zero, C.nu3dot_yaw, C.nu3dot_stabilize, C.internal_damping,
        C.free_flight, C.force_components, C.body_command, C.omega_d_next, C.rate_setpoint,
        RU.s_curve, RU.minjerk_progress, RU.minjerk_at, RU.debounce, RU.approach_reference,
        RU.force_ramp, RU.unload_progress, RU.unload_f_d, RU.force_integral, RU.carry_blend,
        RU.request_due, RU.distance_m,
        SF.plane_decompose, SF.sphere_decompose, SF.cylinder_decompose, SF.decompose_at,
        SF.q_l_at, TJ._mj, TJ._mj_int, TJ._warp, TJ.shape_at, PM.contact_torque,
        PM.rate_inversion, PM._axis, PM.intended_rate, PM.wanted_torque_n, PM.thrust_norm,
        PM.thrust_norm_spread, TM.approach_duration_s)


# ---- CS: controller state (times us; *_OK flags 1.0 = the Python attribute is not None)
CS_SIZE = layout(globals(), "C_", (
    "PHASE", "LAW", "T", "TPH", "YAW0", ("HOLDP", 3), "HOLDP_OK",
    "REF_OK", ("REF_P0", 3), ("REF_D", 3), "REF_T0", "REF_DUR",      # free-flight _MinJerk3
    "SETTLE", "LS_OK", "LS",                                         # landed_since_us
    ("REQ", len(REQUESTS)),                                          # last request, NaN never
    "SATW", "OD_OK", ("OD", 3), ("WDP", 3),                          # omega_d, wdot_prev
    "IF", "ON_OK", "ON", "OFF_OK", "OFF", "RAMPT0", "STALEW", "CONTACTED",
    "TRAJ_OK", "TRAJ_T0", "TRAJ_KIND", ("TQ0", 2), ("TA", 2), "TDUR", "TBLEND", "TLINE",
    "TOM", "TTAUEND", "TNWP",                                        # trajectories.Shape
    ("QHOLD", 2),
    "HREF_OK", "HREF_P0", "HREF_D", "HREF_T0", "HREF_DUR",           # retreat h reference
    "UNLOAD_FROM", "UNLOAD_T0", "H0", "HT0", "FD", "FD0", "UHL",
    "CARRY_FROM_OK", "CARRY_FROM", "CARRY_U", "CARRY_T0", "DONE", "ENDKIND", "T_OK",
    "TS0_OK", "TS0", "COLL",                                         # stream start, collision
    ("RINV", 6),                                                     # core.rinv_state
    # this step's marks, set by the supervisor between a reason code and the step again:
    "ENTRY_T",           # the hybrid law starts at this sample (dt = 0)
    "SUP_T",             # supervision already done for this sample
    "STASH_T", ("STASH", 4)))   # a free-flight phase ended at this sample: its rates, lambda

# ---- CP: the mission's parameters
CP_SIZE = layout(globals(), "P_", (
    "M", "G", "LMAX", "T", ("D", 3), "SD1", "SD3", "AL", "SKIND", ("SURF", 12),
    "PER0", "PER1", "TK", "TB", "AKP", "AKV", "HSTAR", "KI", "FB", "IFLIM", "F", "TRAMP",
    "CON", "COFF", "ONUS", "OFFUS", "STALEUS", "NU3", "EPS", "KAPPA", "YAWKP", "CDAMP",
    "PKP", "PKD", "ATT", "MAXRATE", "MAXTILT", "MAXNU", "APPTO_US", "APPTO_S", "FDUR_US",
    "RDUR_US", "RDUR_S", "RDIST", "LANDTO_US", ("TIP0", 3),
    "PX4LOOP", ("RINV", PM.N_CONSTANTS), "THRA", ("SPREAD", PM.N_SPREAD),
    "KDV"))             # the vehicle's linear drag, N s/m ([vehicle] drag_n_s_m; 0 = none)

# ---- OUT: the step's outputs (the /offboard/status numbers); X: the numbers a reason code's
# supervisor action uses (its event text, the switch's q_l, a free-flight phase's last output)
OUT_SIZE = layout(globals(), "O_", ("R0", "R1", "R2", "LAM", "TN", "LAW", "FD", "FH", ("QL", 2),
                                    ("QD", 2), ("NU", 3), ("RI", 3),   # RI: rates_intended
                                    ("X", 4), ("XP", 3)))

# ---- the sample tuple (all float64)
SAMPLE_SIZE = layout(globals(), "S_", ("T", ("POS", 3), ("VEL", 3), ("Q", 4), ("W", 3),
                                       "WT_OK", "WT", ("F", 3), ("TQ", 3), "ARMED", "MODE",
                                       "LANDED"))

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
# the step

@njit
def ctrl_step(CS, CP, WP, smp, OUT):
    """One controller step for the sample `smp` (DEVNOTES "The compiled fast paths"): 0 = done
    (CS updated, OUT filled), else a reason code (Y_*), CS untouched and OUT[O_X..] holding the
    numbers it concerns."""
    t = smp[S_T]
    if CS[C_T_OK] != 0.0 and not t > CS[C_T]:
        return Y_DUPLICATE
    if CS[C_TS0_OK] == 0.0:
        return Y_STREAM
    X = CS.copy()
    dt_us = 0.0 if X[C_T_OK] == 0.0 else t - X[C_T]
    X[C_T] = t
    X[C_T_OK] = 1.0
    pos = (smp[S_POS], smp[S_POS + 1], smp[S_POS + 2])
    vel = (smp[S_VEL], smp[S_VEL + 1], smp[S_VEL + 2])
    R = C.quat_to_rot((smp[S_Q], smp[S_Q + 1], smp[S_Q + 2], smp[S_Q + 3]))
    w = (smp[S_W], smp[S_W + 1], smp[S_W + 2])
    d = (CP[P_D], CP[P_D + 1], CP[P_D + 2])
    d1, d3, al = CP[P_SD1], CP[P_SD3], CP[P_AL]
    nu = C.omega_to_nu(d1, d3, al, w)
    m = CP[P_M]
    g = CP[P_G]
    mode = smp[S_MODE]
    armed = smp[S_ARMED] != 0.0
    landed = smp[S_LANDED] != 0.0
    kind = int(CP[P_SKIND])
    geom = CP[P_SURF:P_SURF + 12]
    done = X[C_DONE] != 0.0
    ph = X[C_PHASE]
    if not done and X[C_COLL] != 0.0:
        return Y_COLLISION
    # ---- mode loss and the internal-dynamics monitor (not in preflight, land, the final wait)
    if not done:
        if ph != 0.0 and ph != 7.0 and X[C_ENDKIND] == 0.0 and X[C_SUP_T] != t:
            if mode != 1.0:
                return Y_MODE_LOST
            if not armed:
                return Y_DISARMED
            wn = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            if wn > CP[P_MAXRATE]:
                OUT[O_X] = wn
                return Y_RATE
            tilt = C.tilt_rad(R)
            if tilt > CP[P_MAXTILT]:
                OUT[O_X] = tilt
                return Y_TILT
            n12 = math.sqrt(nu[0] * nu[0] + nu[1] * nu[1])
            if n12 > CP[P_MAXNU]:
                OUT[O_X] = n12
                return Y_NU
    elif ph == 8.0 and mode == 1.0 and armed and RU.request_due(X[C_REQ + 2], t):
        return Y_RESEND_HOLD
    law = X[C_LAW]
    st_fd = 0.0
    f_h = _NAN
    have_q = False
    q_l = (_NAN, _NAN)
    q_d = (_NAN, _NAN)
    intended = (0.0, 0.0, 0.0)                     # the inversion's aim (PX4's loop)
    has_intended = False
    torque_n = (0.0, 0.0, 0.0)                     # ... and the normalised torque it asks for
    hold = False                                   # the free-flight hold (done, waits, land)
    rates = (0.0, 0.0, 0.0)
    lam = 0.0
    if done:
        hold = True
    elif ph == 0.0:
        # ---------------------------------------------------------------- preflight
        elapsed = t - X[C_TS0]
        if armed and mode == 1.0:
            OUT[O_X] = C.euler_zyx(R)[0]
            return Y_START
        if elapsed >= STREAM_US:
            if mode != 1.0 and RU.request_due(X[C_REQ], t):
                return Y_REQ_OFFBOARD
            if not armed and RU.request_due(X[C_REQ + 1], t):
                return Y_REQ_ARM
        if elapsed > PREFLIGHT_US:
            return Y_PREFLIGHT_TIMEOUT
        if landed:
            X[C_HOLDP_OK] = 0.0                    # on the ground: zero thrust
        else:
            if X[C_HOLDP_OK] == 0.0:               # airborne (start = hover): hold here
                X[C_HOLDP_OK] = 1.0
                X[C_HOLDP], X[C_HOLDP + 1], X[C_HOLDP + 2] = pos
                X[C_YAW0] = C.euler_zyx(R)[0]
            hold = True
    elif ph == 3.0 or ph == 4.0 or ph == 5.0:
        # ---------------------------------------------------------------- hybrid phases
        if X[C_ENTRY_T] == t:
            dt_us = 0.0                            # the hybrid law starts at this sample
        y, yd = C.tip_state(pos, vel, R, w, d)
        dec = SF.decompose_at(kind, geom, y, yd, m)
        OUT[O_X + 1] = dec.h_m
        OUT[O_XP], OUT[O_XP + 1] = dec.q_l
        fresh = smp[S_WT_OK] != 0.0 and t - smp[S_WT] <= CP[P_STALEUS]
        if fresh:
            f_h, f_l = C.force_components(R, (smp[S_F], smp[S_F + 1], smp[S_F + 2]), dec.n,
                                          dec.t1, dec.t2)
        else:
            f_l = (0.0, 0.0)
        OUT[O_X] = f_h
        # the contact switch (force sensor only)
        if not fresh:
            X[C_ON_OK] = 0.0
            X[C_OFF_OK] = 0.0
            if X[C_STALEW] == 0.0:
                return Y_STALE
            if law == 2.0:
                return Y_STALE_FALLBACK
        else:
            X[C_STALEW] = 0.0
            if law == 1.0 and (ph == 3.0 or ph == 4.0):
                ok, X[C_ON], fire = RU.debounce(X[C_ON_OK] != 0.0, X[C_ON], f_h > CP[P_CON], t,
                                                CP[P_ONUS])
                X[C_ON_OK] = 1.0 if ok else 0.0
                if fire:
                    return Y_CONTACT               # (14) -> (15)
            elif law == 2.0:
                ok, X[C_OFF], fire = RU.debounce(X[C_OFF_OK] != 0.0, X[C_OFF],
                                                 f_h < CP[P_COFF], t, CP[P_OFFUS])
                X[C_OFF_OK] = 1.0 if ok else 0.0
                if fire:
                    return Y_CONTACT_LOST          # (15) -> (14)
        # phase timing
        contacted = X[C_CONTACTED] != 0.0
        if ph == 3.0 and not contacted and t - X[C_TPH] > CP[P_APPTO_US]:
            return Y_APPROACH_TIMEOUT
        if ph == 4.0:
            if not contacted and t - X[C_TPH] > CP[P_APPTO_US]:
                return Y_FORCE_NO_CONTACT
            if contacted and t - X[C_TRAJ_T0] >= CP[P_FDUR_US]:
                return Y_FORCE_END
        # references
        if X[C_TRAJ_OK] != 0.0:
            shape = TJ.Shape(int(X[C_TRAJ_KIND]), (X[C_TQ0], X[C_TQ0 + 1]),
                             (X[C_TA], X[C_TA + 1]), X[C_TDUR], X[C_TBLEND], X[C_TLINE],
                             X[C_TOM], X[C_TTAUEND])
            q_d, qd_d, qdd_d = TJ.shape_at(shape, WP, int(X[C_TNWP]),
                                           (t - X[C_TRAJ_T0]) * 1e-6)
        else:
            q_d, qd_d, qdd_d = (X[C_QHOLD], X[C_QHOLD + 1]), (0.0, 0.0), (0.0, 0.0)
        # (13)
        u_l = C.tangential_u_l(dec, q_d, qd_d, qdd_d, f_l, m, CP[P_TK], CP[P_TB],
                               (CP[P_PER0] != 0.0, CP[P_PER1] != 0.0))
        # (14) / (15)
        if ph == 5.0 and law == 2.0:
            # the retreat unloads (15) with f_d -> 0 ...
            x = RU.unload_progress(t, X[C_UNLOAD_T0], CP[P_TRAMP], X[C_UNLOAD_FROM])
            if not x < 1.0:
                return Y_UNLOADED
            X[C_FD] = RU.unload_f_d(x, X[C_UNLOAD_FROM])
            X[C_IF] = RU.force_integral(X[C_IF], f_h, X[C_FD], dt_us, CP[P_IFLIM])
            u_h = C.force_u_h(dec, X[C_FD], CP[P_KI] * X[C_IF], CP[P_FB])
        elif law == 2.0:
            X[C_FD] = RU.force_ramp(t, X[C_RAMPT0], CP[P_TRAMP], X[C_FD0], CP[P_F])
            X[C_IF] = RU.force_integral(X[C_IF], f_h, X[C_FD], dt_us, CP[P_IFLIM])
            u_h = C.force_u_h(dec, X[C_FD], CP[P_KI] * X[C_IF], CP[P_FB])
        else:
            if ph == 5.0:
                # ... then (14) on a minimum-jerk h_ref to +retreat_distance_m
                if X[C_HREF_OK] == 0.0:
                    X[C_HREF_OK] = 1.0
                    X[C_HREF_P0] = dec.h_m
                    X[C_HREF_D] = CP[P_RDIST] - dec.h_m
                    X[C_HREF_T0] = t
                    X[C_HREF_DUR] = CP[P_RDUR_S]
                if t - X[C_HREF_T0] >= CP[P_RDUR_US]:
                    return Y_RETREAT_END
                (h_r, _, _), (hd_r, _, _), (hdd_r, _, _) = RU.minjerk_at(
                    (X[C_HREF_P0], 0.0, 0.0), (X[C_HREF_D], 0.0, 0.0), X[C_HREF_T0],
                    X[C_HREF_DUR], t)
            else:
                if X[C_H0] != X[C_H0]:             # (re)start of the approach reference
                    X[C_H0] = dec.h_m
                    X[C_HT0] = t
                h_r, hd_r, hdd_r = RU.approach_reference(
                    X[C_H0], CP[P_HSTAR], (t - X[C_HT0]) * 1e-6, CP[P_AKP], CP[P_CON],
                    APPROACH_TIME_FRACTION * CP[P_APPTO_S])
            u_h = C.approach_u_h(dec, h_r, CP[P_AKP], CP[P_AKV], hd_r, hdd_r, m)
            # after a stale-stream fallback: the last (15) output blended out on top of (14)
            if X[C_CARRY_FROM_OK] != 0.0:          # the first (14) step after the fallback
                X[C_CARRY_U] = X[C_CARRY_FROM] - u_h
                X[C_CARRY_T0] = t
                X[C_CARRY_FROM_OK] = 0.0
            du, X[C_CARRY_U] = RU.carry_blend(X[C_CARRY_U], t, X[C_CARRY_T0], CP[P_TRAMP])
            u_h = u_h + du
        X[C_UHL] = u_h
        # (16), damping, (17), nu3, Sigma; omega_d and the rate contract
        u_d = C.compose_u(dec, u_l, u_h)
        kdv = CP[P_KDV]
        if kdv != 0.0:         # the CoM's drag -kdv v cancelled like the friction f_l in (13)
            u_d = (u_d[0] + kdv * vel[0], u_d[1] + kdv * vel[1], u_d[2] + kdv * vel[2])
        wdot, lam = C.body_command(R, w, nu, u_d, int(CP[P_NU3]), X[C_YAW0], d1, d3, al, m, g,
                                   CP[P_CDAMP], CP[P_KAPPA], CP[P_YAWKP], CP[P_EPS],
                                   NU3_LIMIT_RAD_S)
        restart = X[C_OD_OK] == 0.0 or dt_us > OMEGA_D_GAP_US
        od = C.omega_d_next(X[C_OD_OK] != 0.0, (X[C_OD], X[C_OD + 1], X[C_OD + 2]),
                            (X[C_WDP], X[C_WDP + 1], X[C_WDP + 2]), w, dt_us, OMEGA_D_GAP_US)
        X[C_OD_OK] = 1.0
        X[C_OD], X[C_OD + 1], X[C_OD + 2] = od
        X[C_WDP], X[C_WDP + 1], X[C_WDP + 2] = wdot
        if CP[P_PX4LOOP] != 0.0:             # (A1)-(A4): the setpoint PX4's PID turns into tau
            if restart:
                for k in range(6):
                    X[C_RINV + k] = 0.0
            if fresh:
                tc = PM.contact_torque(d[0], d[1], d[2], smp[S_F], smp[S_F + 1], smp[S_F + 2],
                                       smp[S_TQ], smp[S_TQ + 1], smp[S_TQ + 2])
            else:
                tc = (0.0, 0.0, 0.0)
            ri = X[C_RINV:C_RINV + 6]
            k_inv = CP[P_RINV:P_RINV + PM.N_CONSTANTS]
            r = PM.rate_inversion(k_inv, od[0], od[1], od[2], wdot[0], wdot[1], wdot[2], w[0],
                                  w[1], w[2], tc[0], tc[1], tc[2], ri[0], ri[1], ri[2], ri[3],
                                  ri[4], ri[5], CP[P_T], dt_us * 1e-6)
            rates = (r[0], r[1], r[2])
            for k in range(6):
                X[C_RINV + k] = r[3 + k]
            intended = PM.intended_rate(k_inv, od[0], od[1], od[2], wdot[0], wdot[1], wdot[2],
                                        w[0], w[1], w[2], r[6], r[7], r[8], CP[P_T])
            has_intended = True
            torque_n = PM.wanted_torque_n(k_inv, od[0], od[1], od[2], wdot[0], wdot[1],
                                          wdot[2], w[0], w[1], w[2], tc[0], tc[1], tc[2], r[6],
                                          r[7], r[8])
        else:
            rates = C.rate_setpoint(od, wdot, CP[P_T])
        st_fd = X[C_FD]
        q_l = dec.q_l
        have_q = True
    else:
        # ---------------------------------------------------------------- free-flight phases
        endkind = X[C_ENDKIND]
        if X[C_STASH_T] == t:
            # a free-flight phase ended at this sample (the supervisor moved on): its output
            rates = (X[C_STASH], X[C_STASH + 1], X[C_STASH + 2])
            lam = X[C_STASH + 3]
        elif endkind != 0.0:
            # waiting for HOLD / disarm after the plan
            if (mode == 2.0) if endkind == 1.0 else (not armed):
                return Y_END_DONE
            if RU.request_due(X[C_REQ + (2 if endkind == 1.0 else 4)], t):
                return Y_END_REQUEST
            if t - X[C_TPH] > END_CONFIRM_US:
                return Y_END_TIMEOUT
            hold = True
        elif ph == 7.0:
            # the land phase (AUTO.LAND lands and disarms)
            if landed and not armed:
                return Y_LANDED
            if mode != 3.0 and not landed and RU.request_due(X[C_REQ + 3], t):
                return Y_REQ_LAND
            if landed and armed:
                if X[C_LS_OK] == 0.0:
                    X[C_LS_OK] = 1.0
                    X[C_LS] = t
                elif t - X[C_LS] >= DISARM_US and RU.request_due(X[C_REQ + 4], t):
                    return Y_REQ_DISARM
            else:
                X[C_LS_OK] = 0.0
            if t - X[C_TPH] > CP[P_LANDTO_US]:
                return Y_LAND_TIMEOUT
            hold = True
        else:
            # takeoff / goto / hold: the minimum-jerk reference
            p_sp, v_sp, a_ff = RU.minjerk_at((X[C_REF_P0], X[C_REF_P0 + 1], X[C_REF_P0 + 2]),
                                             (X[C_REF_D], X[C_REF_D + 1], X[C_REF_D + 2]),
                                             X[C_REF_T0], X[C_REF_DUR], t)
            kdm = CP[P_KDV] / m        # drag feed-forward: the thrust also overcomes -kdv v
            a_ff = (a_ff[0] + kdm * vel[0], a_ff[1] + kdm * vel[1], a_ff[2] + kdm * vel[2])
            rates, lam = C.free_flight(pos, vel, R, p_sp, v_sp, a_ff, X[C_YAW0], m, g,
                                       CP[P_PKP], CP[P_PKD], CP[P_ATT], FREE_MAX_TILT_RAD)
            X[C_HOLDP_OK] = 1.0
            X[C_HOLDP], X[C_HOLDP + 1], X[C_HOLDP + 2] = p_sp
            # a phase ending here: the supervisor gets this output, the reference point
            OUT[O_R0], OUT[O_R1], OUT[O_R2] = rates
            OUT[O_LAM] = lam
            OUT[O_XP], OUT[O_XP + 1], OUT[O_XP + 2] = p_sp
            ref_end = X[C_REF_T0] + float(int(X[C_REF_DUR] * 1e6))
            if ph == 1.0 and t >= ref_end:
                err = RU.distance_m(pos, p_sp)
                spd = math.sqrt(0 + vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2])
                OUT[O_X], OUT[O_X + 1] = err, spd
                if err < 0.15 and spd < 0.3:
                    return Y_TAKEOFF_DONE
                if t - ref_end > SETTLE_TIMEOUT_US:
                    return Y_TAKEOFF_TIMEOUT
            elif ph == 2.0 and t >= X[C_SETTLE]:
                y, _yd = C.tip_state(pos, vel, R, w, d)
                OUT[O_X] = RU.distance_m(y, (CP[P_TIP0], CP[P_TIP0 + 1], CP[P_TIP0 + 2]))
                return Y_GOTO_END
            elif ph == 6.0 and t - X[C_TPH] >= HOLD_US:
                return Y_HOLD_END
        X[C_LAW] = 0.0
        X[C_OD_OK] = 0.0                           # law None: omega_d = None
        law = 0.0
    if hold:
        # the free-flight hold at hold_p (or where the vehicle is)
        if X[C_HOLDP_OK] != 0.0:
            p_h = (X[C_HOLDP], X[C_HOLDP + 1], X[C_HOLDP + 2])
        else:
            p_h = pos
        kdm = CP[P_KDV] / m
        rates, lam = C.free_flight(pos, vel, R, p_h, (0.0, 0.0, 0.0),
                                   (kdm * vel[0], kdm * vel[1], kdm * vel[2]), X[C_YAW0], m, g, CP[P_PKP], CP[P_PKD], CP[P_ATT],
                                   FREE_MAX_TILT_RAD)
    if law == 0.0:
        X[C_OD_OK] = 0.0
    # ---- thrust clamp and status
    lmax = CP[P_LMAX]
    if lam > lmax:
        if X[C_SATW] == 0.0 and ph != 0.0:
            OUT[O_X] = lam
            return Y_SATURATED                     # the first saturation warning
        lam = lmax
    elif lam < 0.0:
        lam = 0.0
    if not have_q:
        y, _yd = C.tip_state(pos, vel, R, w, d)
        q_l = SF.q_l_at(kind, geom, y)
    OUT[O_R0], OUT[O_R1], OUT[O_R2] = rates
    if not has_intended:
        intended = rates
    OUT[O_RI], OUT[O_RI + 1], OUT[O_RI + 2] = intended
    OUT[O_LAM] = lam
    if CP[P_PX4LOOP] != 0.0:
        OUT[O_TN] = PM.thrust_norm_spread(lam, lmax, CP[P_THRA], CP[P_SPREAD:P_SPREAD + 6],
                                          torque_n[0], torque_n[1], torque_n[2])
    else:
        OUT[O_TN] = lam / lmax
    OUT[O_LAW] = law
    OUT[O_FD] = st_fd if law == 2.0 else 0.0
    OUT[O_FH] = f_h
    OUT[O_QL], OUT[O_QL + 1] = q_l
    OUT[O_QD], OUT[O_QD + 1] = q_d
    OUT[O_NU], OUT[O_NU + 1], OUT[O_NU + 2] = nu
    CS[:] = X
    return 0


stamp_dependencies(ctrl_step, SOURCES)
