"""The in-process fast loop: plant core and offboard core steady steps fused in one compiled loop.

`aerotool.inprocess.fly_in_process` runs the lockstep sequence of the two-process run in one
process: at each t_k the plant's telemetry becomes the controller's sample (as the offboard
client builds it from the MAVLink fields), the controller's setpoint goes back (as the plant
receives it), then the plant integrates to t_{k+1}. Per step in Python that costs tens of us;
PERFORMANCE.md's floor for one process with numba is ~980x real time. `FastLoop.run` does the
same sequence for as many steps as it can inside one numba function (`ff_run`): the sample
(float32 fields, unit quaternion, the 5 Hz landed state), the controller's steady step
(`offboard.kernels.ctrl_step`), the setpoint (float32), the autopilot's OFFBOARD bookkeeping
(`Autopilot.on_setpoint`, `update`, `_offboard`: rate ramp, landed / airborne timers), the
period (`sitl_plant.kernels.period`), and the per-step records. It stops, with everything
written back to the Python objects, before anything the compiled code does not do: a discrete
event of the controller (it then reports whether the controller step of that iteration is
already done, `partial`), an autopilot mode / arming / failsafe change, an invalid sample or
setpoint, physics events (contact, collision: emitted by Python), the time limit. The Python
loop then does that step with the per-step code (PlantCore, OffboardCore), and tries again.

Only the top layer may join the two sides; the kernels stay in their packages. numba caches this
loop on disk keyed on this file only, so the cache stamp also covers the two kernel modules
(`mission.jit.stamp_dependencies`): editing either recompiles the loop.

Frames: world NED, body FRD, quaternion wxyz body -> world. Times: integer microseconds held
exactly in float64.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from offboard import kernels as OK
from sitl_plant import autopilot as AP
from sitl_plant import core as PC
from sitl_plant import kernels as PK
from sitl_plant import px4_mc as MC

from mission.jit import layout, njit, stamp_dependencies

__all__ = ["FastLoop", "ff_run"]

MAX_TIME_US = float((2**32 - 1) * 1000)     # offboard.client's time-stamp bound (us)
ODOMETRY_BOUND = 1e6                        # offboard.client's |field| bound of an ODOMETRY

# ---- A: the autopilot's OFFBOARD bookkeeping (*_OK: the Optional beside it is not None)
A_SIZE = layout(globals(), "A_", [
    ("T", 1), ("LANDED", 1), ("LS_OK", 1), ("LS", 1), ("AB_OK", 1), ("AB", 1), ("TAKEN", 1),
    ("TD_OK", 1), ("SPF_OK", 1), ("SPF", 1), ("SPL_OK", 1), ("SPL", 1),
    ("PEND_OK", 1), ("PEND", 4), ("LATEST_OK", 1), ("LATEST", 4),
    ("FRESH", 1), ("NORM", 1), ("THR", 1),
    ("WD0", 3), ("DWD", 3), ("WDEND", 3), ("WFF", 3),
    ("LOSS_US", 1), ("TMAX", 1), ("TPER", 1), ("NSUB", 1), ("ARMED", 1), ("HM", 1),
    ("NRM", 3),
    ("MODE", 1),               # 1 OFFBOARD, 3 LAND (offboard.kernels.MODES codes)
    ("TGT", 3),                # target_pos (LAND)
    ("TYAW", 1), ("TD", 1),    # target_yaw, touchdown_us (A_TD_OK)
    ("QDES", 4),               # q_des
    ("LSPD", 1), ("SPOOL", 1),
    ("PID", 1),                # 1: the PID rate loop (its integrator is reset by _idle)
])

# ---- L: loop scalars
L_SIZE = layout(globals(), "L_", [
    ("T", 1), ("K", 1), ("J", 1), ("CRATE", 1), ("PRATE", 1), ("NSUB", 1),
    ("EXT_LANDED", 1), ("EXT_ND_OK", 1), ("EXT_ND", 1), ("EXT_IV", 1),
    ("LIMIT", 1), ("ACC", 1), ("REJ", 1), ("TBMS", 1), ("WT_OK", 1), ("WT", 1),
    ("WF", 3),                 # the last usable TOOL_WRENCH force (float32 values)
    ("WQ", 3),                 # ... torque
])

# ---- a record row (keep): t, truth, the controller kernel's OUT (its status)
ROW = layout(globals(), "W_", [("T", 1), ("TRUTH", PK.TRUTH_SIZE), ("ST", OK.OUT_SIZE)])

# stop reasons
R_N, R_LIMIT, R_BAD_ODO, R_BAD_WRENCH, R_EVENTS, R_PLANT, R_REJECT = 0, 1, 2, 3, 4, 5, 6
R_CTRL = 100                   # + the controller kernel's reason code


@njit
def _f32(x):
    return np.float64(np.float32(x))


@njit
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@njit
def _hold_rates(A, wx, wy, wz):
    A[A_WD0], A[A_WD0 + 1], A[A_WD0 + 2] = wx, wy, wz
    A[A_WDEND], A[A_WDEND + 1], A[A_WDEND + 2] = wx, wy, wz
    for i in range(3):
        A[A_DWD + i] = 0.0
        A[A_WFF + i] = 0.0


@njit
def _land_position_control(A, SN, MS, MP, SPT):
    """Autopilot._fly_trajectory(t, est, Autopilot._land_setpoint()) on the plant's estimate in
    SN (the descent of Land: x, y held, z on velocity only, heading held): `px4_mc.fly`, the one
    definition, then Autopilot._apply_attitude_output."""
    for i in range(MC.SP_SIZE):
        SPT[i] = math.nan
    SPT[MC.SP_POS] = A[A_TGT]
    SPT[MC.SP_POS + 1] = A[A_TGT + 1]
    SPT[MC.SP_VEL] = 0.0
    SPT[MC.SP_VEL + 1] = 0.0
    SPT[MC.SP_VEL + 2] = A[A_LSPD]
    SPT[MC.SP_YAW] = A[A_TYAW]
    tn = MC.fly(MS, MP, SPT, A[A_TPER], A[A_T] * 1e-6,
                SN[PK.SN_EPOS], SN[PK.SN_EPOS + 1], SN[PK.SN_EPOS + 2],
                SN[PK.SN_EVEL], SN[PK.SN_EVEL + 1], SN[PK.SN_EVEL + 2],
                SN[PK.SN_EQUAT], SN[PK.SN_EQUAT + 1], SN[PK.SN_EQUAT + 2], SN[PK.SN_EQUAT + 3],
                True, A[A_LANDED] != 0.0, False, True)
    tn = min(max(tn, 0.0), 1.0)
    A[A_THR] = tn * A[A_TMAX]
    A[A_NORM] = tn
    for i in range(4):
        A[A_QDES + i] = MS[MC.MS_Q_SP + i]
    _hold_rates(A, MS[MC.MS_RATE_SP], MS[MC.MS_RATE_SP + 1], MS[MC.MS_RATE_SP + 2])


@njit
def ff_run(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, A, CS, CP, WP, L, ROWS, keep, n_max,
           OUT, MS, MP, SPT):
    """Up to n_max lockstep iterations (module doc). Returns (iterations done, reason, partial,
    number of physics events in EV of the last iteration)."""
    n_sub = int(L[L_NSUB])
    prate = np.int64(L[L_PRATE])
    per = float((np.int64(n_sub) * 1_000_000) // prate)   # the control period, us
    for it in range(n_max):
        t = L[L_T]
        if t > L[L_LIMIT]:
            return it, R_LIMIT, 0, 0
        # ---- the sample, as the offboard client builds it from ODOMETRY / TOOL_WRENCH
        px, py, pz = _f32(SN[PK.SN_EPOS]), _f32(SN[PK.SN_EPOS + 1]), _f32(SN[PK.SN_EPOS + 2])
        vx, vy, vz = _f32(SN[PK.SN_EVEL]), _f32(SN[PK.SN_EVEL + 1]), _f32(SN[PK.SN_EVEL + 2])
        qw, qx, qy, qz = (_f32(SN[PK.SN_EQUAT]), _f32(SN[PK.SN_EQUAT + 1]), _f32(SN[PK.SN_EQUAT + 2]),
                          _f32(SN[PK.SN_EQUAT + 3]))
        wx, wy, wz = _f32(SN[PK.SN_ERATE]), _f32(SN[PK.SN_ERATE + 1]), _f32(SN[PK.SN_ERATE + 2])
        if not (0.0 <= t < MAX_TIME_US):
            return it, R_BAD_ODO, 0, 0
        for v in (px, py, pz, vx, vy, vz, wx, wy, wz, qw, qx, qy, qz):
            if not -ODOMETRY_BOUND <= v <= ODOMETRY_BOUND:
                return it, R_BAD_ODO, 0, 0
        qn = math.sqrt(0 + qw * qw + qx * qx + qy * qy + qz * qz)
        if not 0.9 < qn < 1.1:
            return it, R_BAD_ODO, 0, 0
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
        wt = SN[PK.SN_WRENCH_T]
        f0, f1, f2 = _f32(SN[PK.SN_FORCE]), _f32(SN[PK.SN_FORCE + 1]), _f32(SN[PK.SN_FORCE + 2])
        g0, g1, g2 = _f32(SN[PK.SN_TORQUE]), _f32(SN[PK.SN_TORQUE + 1]), _f32(SN[PK.SN_TORQUE + 2])
        if not (0.0 <= wt < MAX_TIME_US):
            return it, R_BAD_WRENCH, 0, 0
        for v in (f0, f1, f2, g0, g1, g2):
            if not math.isfinite(v):
                return it, R_BAD_WRENCH, 0, 0
        L[L_WT_OK] = 1.0
        L[L_WT] = wt
        L[L_WF], L[L_WF + 1], L[L_WF + 2] = f0, f1, f2
        L[L_WQ], L[L_WQ + 1], L[L_WQ + 2] = g0, g1, g2
        mode = A[A_MODE]
        smp = (t, px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, 1.0, wt, f0, f1, f2, g0,
               g1, g2, 1.0, mode, L[L_EXT_LANDED])
        # ---- the controller's steady step (commits its state, or nothing)
        code = OK.ctrl_step(CS, CP, WP, smp, OUT)
        if code:
            return it, R_CTRL + code, 0, 0
        # ---- from here on this iteration's controller step is done: any stop is "partial"
        r0, r1, r2, tn = OUT[OK.O_R0], OUT[OK.O_R1], OUT[OK.O_R2], OUT[OK.O_TN]
        if not (math.isfinite(r0) and math.isfinite(r1) and math.isfinite(r2)
                and math.isfinite(tn)):
            r0 = r1 = r2 = tn = 0.0                 # the client never sends garbage
        r0, r1, r2, tn = _f32(r0), _f32(r1), _f32(r2), _f32(tn)   # the wire
        if not (0.0 <= tn <= 1.0) or max(abs(r0), abs(r1), abs(r2)) > PC.MAX_SETPOINT_RATE_RAD_S:
            return it, R_REJECT, 1, 0               # PlantCore.setpoint rejects it: Python
        # ---- the autopilot's update at t (before the setpoint changes sp_last): the checks
        landed = A[A_LANDED] != 0.0
        ls_ok, ls = A[A_LS_OK], A[A_LS]
        ab_ok, ab = A[A_AB_OK], A[A_AB]
        taken = A[A_TAKEN]
        td_ok = A[A_TD_OK]
        if landed:
            if ls_ok == 0.0:
                ls_ok, ls = 1.0, t
            ab_ok = 0.0
        else:
            ls_ok = 0.0
            td_ok = 0.0
            if ab_ok == 0.0:
                ab_ok, ab = 1.0, t
            elif t - ab >= AP.TAKEN_OFF_AFTER_US:
                taken = 1.0
        if ls_ok != 0.0 and t - ls >= AP.COM_DISARM_LAND_US and (taken != 0.0 or mode == 3.0):
            return it, R_PLANT, 1, 0                # auto-disarm: Python
        # ---- record the step (truth at t, before the plant moves; the controller's status)
        if keep:
            W = ROWS[it]
            W[W_T] = t
            PK.pack_truth(S, W, W_TRUTH)
            for i in range(OK.OUT_SIZE):
                W[W_ST + i] = OUT[i]
        # ---- PlantCore.setpoint -> Autopilot.on_setpoint (accepted)
        L[L_ACC] += 1.0
        L[L_TBMS] = float(np.int64(t) // 1000)
        if A[A_SPL_OK] == 0.0 or t - A[A_SPL] > AP.OFFBOARD_STREAM_MAX_GAP_US:
            A[A_SPF_OK] = 1.0
            A[A_SPF] = t
        A[A_SPL_OK] = 1.0
        A[A_SPL] = t
        A[A_PEND_OK] = 1.0
        A[A_LATEST_OK] = 1.0
        A[A_PEND], A[A_PEND + 1], A[A_PEND + 2], A[A_PEND + 3] = r0, r1, r2, tn
        A[A_LATEST], A[A_LATEST + 1], A[A_LATEST + 2], A[A_LATEST + 3] = r0, r1, r2, tn
        # ---- Autopilot.update at t: the bookkeeping above, then _offboard
        A[A_T] = t
        A[A_LS_OK], A[A_LS], A[A_AB_OK], A[A_AB] = ls_ok, ls, ab_ok, ab
        A[A_TAKEN], A[A_TD_OK] = taken, td_ok
        A[A_PEND_OK] = 0.0
        if mode == 3.0:
            # Land: setpoints only prove life; _fly_land on the plant's own controller
            if landed:
                if A[A_TD_OK] == 0.0:
                    A[A_TD_OK] = 1.0
                    A[A_TD] = t
                frac = 1.0 - (t - A[A_TD]) * 1e-6 / A[A_SPOOL]
                if frac <= 0.0:
                    A[A_THR] = 0.0                  # _idle
                    A[A_NORM] = 0.0
                    _hold_rates(A, 0.0, 0.0, 0.0)
                    if A[A_PID] != 0.0:
                        for i in range(3):
                            R[PK.R_PID_INT + i] = 0.0
                else:
                    _land_position_control(A, SN, MS, MP, SPT)
                    A[A_THR] *= frac
            else:
                _land_position_control(A, SN, MS, MP, SPT)
        elif A[A_FRESH] != 0.0 or RP[PK.RP_MODE] == PK.RATE_PX4:   # PX4 holds, no ramp
            A[A_NORM] = tn
            A[A_THR] = tn * A[A_TMAX]
            A[A_FRESH] = 0.0
            for i in range(3):
                A[A_WD0 + i] = A[A_PEND + i]
                A[A_WDEND + i] = A[A_PEND + i]
                A[A_DWD + i] = 0.0
                A[A_WFF + i] = 0.0
        else:
            A[A_NORM] = tn
            A[A_THR] = tn * A[A_TMAX]
            inv_t = 1.0 / A[A_TPER]
            inv_n = 1.0 / A[A_NSUB]
            for i in range(3):
                sx = A[A_WDEND + i]
                e = A[A_PEND + i] - sx
                A[A_WD0 + i] = sx
                A[A_DWD + i] = e * inv_n
                A[A_WFF + i] = e * inv_t
                A[A_WDEND + i] = A[A_PEND + i]
        # ---- the period
        R[PK.R_ARMED] = 1.0
        R[PK.R_THRUST_CMD] = A[A_THR]
        R[PK.R_LANDED] = A[A_LANDED]
        for i in range(3):
            R[PK.R_WD0 + i] = A[A_WD0 + i]
            R[PK.R_DWD + i] = A[A_DWD + i]
            R[PK.R_WFF + i] = A[A_WFF + i]
        nev = PK.period(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, np.int64(L[L_J]), n_sub, prate)
        L[L_J] += n_sub
        L[L_K] = np.int64(L[L_K]) + 1
        t = float((np.int64(L[L_J]) * 1_000_000) // prate)      # PlantCore.t_us_at(j)
        L[L_T] = t
        A[A_LANDED] = S[PK.S_LANDED]
        A[A_HM] = S[PK.S_H]
        for i in range(3):
            A[A_NRM + i] = S[PK.S_NORMAL + i]
        # ---- the plant's publish at the new t: EXTENDED_SYS_STATE at its 5 Hz schedule
        due = L[L_EXT_ND] if L[L_EXT_ND_OK] != 0.0 else t
        if t + per > due:                           # due before the next bundle: in this one
            L[L_EXT_LANDED] = A[A_LANDED]           # OFFBOARD, armed: ON_GROUND iff landed
            nxt = due + L[L_EXT_IV]
            L[L_EXT_ND] = nxt if nxt > t else t + L[L_EXT_IV]
            L[L_EXT_ND_OK] = 1.0
        if nev:
            return it + 1, R_EVENTS, 0, nev
    return n_max, R_N, 0, 0


# AP, PC: their constants and functions are compiled in; _land_position_control has its own
# cache and compiles px4_mc in (unstamped, it kept a stale px4_mc after an edit there)
for _fn in (ff_run, _land_position_control):
    stamp_dependencies(_fn, (OK, *OK.SOURCES, PK, *PK.SOURCES, MC, AP, PC))


# ---------------------------------------------------------------------------------------------
# the Python side

class FastLoop:
    """The fused loop for one (PlantCore, OffboardCore) pair, both accelerated (module doc)."""

    def __init__(self, plant, ctrl, block: int = 4096):
        self.plant, self.ctrl = plant, ctrl
        self.ca = ctrl._accel
        self.A = np.zeros(A_SIZE)
        self.L = np.zeros(L_SIZE)
        self.OUT = np.zeros(OK.OUT_SIZE)
        self.block = block
        self.rows = np.zeros((block, ROW))
        self.stats = {"segments": 0, "steps": 0, "reasons": {}}

    def ready(self) -> bool:
        """Whether the plant is in a state the loop handles (armed, OFFBOARD, no failsafe, no mode
        entry pending) and the controller in a phase it may step."""
        ap = self.plant.autopilot
        return (ap.armed and ap.mode in ("OFFBOARD", "LAND") and not ap.failsafe
                and (ap.mode == "LAND" or ap.sp_kind == "rates")
                and not ap._entry_pending and ap.retreat is None and ap.takeoff is None
                and self.ctrl.phase in OK.PHASES and not self.ctrl.done)

    def _pack(self, wire) -> None:
        plant, ap = self.plant, self.plant.autopilot
        A, L = self.A, self.L
        A[:] = 0.0
        A[A_T] = ap.t_us
        A[A_LANDED] = 1.0 if ap.landed else 0.0
        if ap.landed_since_us is not None:
            A[A_LS_OK], A[A_LS] = 1.0, ap.landed_since_us
        if ap.airborne_since_us is not None:
            A[A_AB_OK], A[A_AB] = 1.0, ap.airborne_since_us
        A[A_TAKEN] = 1.0 if ap.taken_off else 0.0
        A[A_TD_OK] = 0.0 if ap.touchdown_us is None else 1.0
        if ap.sp_first_us is not None:
            A[A_SPF_OK], A[A_SPF] = 1.0, ap.sp_first_us
        if ap.sp_last_us is not None:
            A[A_SPL_OK], A[A_SPL] = 1.0, ap.sp_last_us
        if ap.sp_pending is not None:
            A[A_PEND_OK] = 1.0
            A[A_PEND:A_PEND + 4] = ap.sp_pending
        if ap.sp_latest is not None:
            A[A_LATEST_OK] = 1.0
            A[A_LATEST:A_LATEST + 4] = ap.sp_latest
        A[A_FRESH] = 1.0 if ap.offboard_fresh else 0.0
        A[A_NORM], A[A_THR] = ap.setpoint_norm, ap.thrust_n
        A[A_WD0:A_WD0 + 3] = ap.wd0
        A[A_DWD:A_DWD + 3] = ap.dwd
        A[A_WDEND:A_WDEND + 3] = ap.wd_end
        A[A_WFF:A_WFF + 3] = ap.wdot_ff
        A[A_LOSS_US], A[A_TMAX] = ap.loss_timeout_us, ap.max_thrust_n
        A[A_TPER], A[A_NSUB] = ap.control_period_s, ap.n_sub
        A[A_ARMED] = 1.0
        A[A_HM] = ap.h_m
        A[A_NRM:A_NRM + 3] = ap.normal_ned
        A[A_MODE] = OK.MODES[ap.mode]
        A[A_TGT:A_TGT + 3] = ap.target_pos
        A[A_TYAW] = ap.target_yaw
        A[A_TD] = -1.0 if ap.touchdown_us is None else ap.touchdown_us
        A[A_QDES:A_QDES + 4] = ap.q_des
        A[A_LSPD] = ap.land_speed
        A[A_SPOOL] = AP.LAND_SPOOLDOWN_S
        A[A_PID] = 0.0 if ap.controller == "paper" else 1.0
        L[L_T], L[L_K], L[L_J] = plant.t_us, plant.k, plant._j
        L[L_CRATE], L[L_PRATE], L[L_NSUB] = (plant.control_rate_hz, plant.physics_rate_hz,
                                             plant.n_sub)
        L[L_EXT_LANDED] = 1.0 if wire.ext_landed else 0.0
        L[L_EXT_ND_OK] = 0.0 if wire.ext_next_us is None else 1.0
        L[L_EXT_ND] = -1.0 if wire.ext_next_us is None else wire.ext_next_us
        L[L_EXT_IV] = wire.ext_interval_us
        L[L_ACC] = 0.0
        L[L_TBMS] = -1.0
        L[L_WT_OK] = 0.0
        ap.R[PK.R_ARMED] = 1.0     # ready() holds; the rest of the rate loop's R is live

    def _unpack(self, wire, n: int) -> None:
        plant, ap = self.plant, self.plant.autopilot
        a = self.A.tolist()
        lv = self.L.tolist()
        if n:
            ap.t_us = int(a[A_T])
            ap.landed_since_us = int(a[A_LS]) if a[A_LS_OK] else None
            ap.airborne_since_us = int(a[A_AB]) if a[A_AB_OK] else None
            ap.taken_off = bool(a[A_TAKEN])
            ap.touchdown_us = int(a[A_TD]) if a[A_TD_OK] else None
            if a[A_MODE] == 3.0:
                ap.q_des = tuple(a[A_QDES:A_QDES + 4])
            ap.sp_first_us = int(a[A_SPF]) if a[A_SPF_OK] else None
            ap.sp_last_us = int(a[A_SPL]) if a[A_SPL_OK] else None
            ap.sp_pending = tuple(a[A_PEND:A_PEND + 4]) if a[A_PEND_OK] else None
            ap.sp_latest = tuple(a[A_LATEST:A_LATEST + 4]) if a[A_LATEST_OK] else None
            ap.offboard_fresh = bool(a[A_FRESH])
            ap.setpoint_norm = a[A_NORM]
            ap.thrust_n = a[A_THR]
            ap.wd0 = tuple(a[A_WD0:A_WD0 + 3])
            ap.dwd = tuple(a[A_DWD:A_DWD + 3])
            ap.wd_end = tuple(a[A_WDEND:A_WDEND + 3])
            ap.wdot_ff = tuple(a[A_WFF:A_WFF + 3])
            plant.k = int(lv[L_K])
            plant.t_us = int(lv[L_T])
            plant._j = int(lv[L_J])
            plant.counters["steps"] += n
            acc = int(lv[L_ACC])
            plant.counters["setpoints_accepted"] += acc
            if lv[L_TBMS] >= 0:
                plant.last_setpoint_time_boot_ms = int(lv[L_TBMS])
            ph = plant.physics
            ap.landed = ph.landed
            ap.h_m = ph.h_m
            ap.normal_ned = ph.normal_ned
            wire.ext_landed = bool(lv[L_EXT_LANDED])
            wire.ext_next_us = int(lv[L_EXT_ND]) if lv[L_EXT_ND_OK] else None
            self.ca.dirty = True
        if lv[L_WT_OK]:
            wire.wrench = (int(lv[L_WT]), tuple(lv[L_WF:L_WF + 3]), tuple(lv[L_WQ:L_WQ + 3]))

    def run(self, wire, limit_us: int, keep: bool, max_steps: int):
        """Run a segment; returns (steps completed, partial Output or None, rows or None,
        events of the last step). The Python objects are up to date afterwards."""
        self._pack(wire)
        self.L[L_LIMIT] = limit_us
        ca = self.ca
        if not ca.owned:
            ca.pack(self.ctrl)
        n_max = min(self.block, max_steps)
        ph, se, ap = self.plant.physics, self.plant.sensors, self.plant.autopilot
        n, reason, partial, nev = ff_run(ph.S, ph.P, se.SN, se.SP, se.RNG, se.BUF, se.BI, ap.R,
                                         ap.RP, ph.EV, self.A, ca.S, ca.P, ca.WP, self.L,
                                         self.rows, keep, n_max, self.OUT, ap.MS, ap.MP,
                                         ap.SP)
        st = self.stats
        st["segments"] += 1
        st["steps"] += n
        st["reasons"][reason] = st["reasons"].get(reason, 0) + 1
        self._unpack(wire, n)
        out = None
        if partial:
            ca.dirty = True
            ca.OUT[:] = self.OUT
            out = ca.output(self.ctrl, self.plant.t_us)
        elif reason >= R_CTRL:
            ca.bails[reason - R_CTRL] = ca.bails.get(reason - R_CTRL, 0) + 1
            if n:
                ca.dirty = True
            ca.sync(self.ctrl)                       # the reference does the next step
        elif n:
            ca.dirty = True
        if n and not partial:
            # the last completed step's Output (the core's duplicate-sample answer); the
            # kernel's OUT still holds it
            ca.OUT[:] = self.OUT
            ca.output(self.ctrl, self.plant.t_us_at(self.plant._j - self.plant.n_sub))
        events = ph.decode_events(nev) if nev else ()
        return n, out, (self.rows[:n] if keep and n else None), events

    def records(self, rows, phase: str):
        """(times us, truth dicts, status dicts) of the rows of a segment (PlantCore.truth() and
        the controller's status: the same values). The cyclic garbage collector is paused while
        they are built: thousands of small dicts and lists (no cycles) would otherwise trigger
        it every few rows (measured: 18 us a row with it, 5 us without)."""
        import gc

        enabled = gc.isenabled()
        gc.disable()
        try:
            return self._records(rows, phase)
        finally:
            if enabled:
                gc.enable()

    def _records(self, rows, phase: str):
        from offboard.core import _NAN as nan    # the reference's NaN object (see output())

        times, truth, status = [], [], []
        lname = OK.LAW_NAMES
        for r in rows.tolist():
            t = int(r[W_T])
            times.append(t)
            truth.append(PK.truth_record(t, r[W_TRUTH:W_TRUTH + PK.TRUTH_SIZE]))
            o = r[W_ST:]
            f_h, qd0, qd1 = o[OK.O_FH], o[OK.O_QD], o[OK.O_QD + 1]
            status.append({
                "t_s": t * 1e-6,
                "phase": phase,
                "law": lname[int(o[OK.O_LAW])],
                "force_desired_n": o[OK.O_FD],
                "force_normal_n": f_h if f_h == f_h else nan,
                "q_l_m": o[OK.O_QL:OK.O_QL + 2],
                "q_d_m": [qd0 if qd0 == qd0 else nan, qd1 if qd1 == qd1 else nan],
                "nu": o[OK.O_NU:OK.O_NU + 3],
                "thrust_n": o[OK.O_LAM],
                "rates_sp_frd_rad_s": o[OK.O_R0:OK.O_R2 + 1],
            })
        return times, truth, status
