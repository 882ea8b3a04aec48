"""The in-process fast loop: plant core and offboard core steady steps fused in one compiled loop.

`FastLoop.run` does `aerotool.inprocess`'s lockstep sequence for as many steps as it can inside
one numba function (`ff_run`) and stops before anything the compiled code does not do; its
docstring has what runs inside and when it stops. DEVNOTES "The compiled fast paths" has the
contract, PERFORMANCE.md the floor. Frames: world NED, body FRD, quaternion wxyz body -> world.
"""

from __future__ import annotations

import numpy as np
from offboard import kernels as OK
from sitl_plant import autopilot_kernels as AK
from sitl_plant import kernels as PK

from mission import jit
from mission.jit import jitable, layout, njit, stamp_dependencies
from wirelog import wire

__all__ = ["FastLoop", "ff_run"]

jitable(wire.unit, wire.odometry_ok, wire.wrench_ok, wire.is_landed, wire.setpoint_values,
        wire.stream_due)

# ---- L: loop scalars
L_SIZE = layout(globals(), "L_", [
    ("T", 1), ("K", 1), ("J", 1), ("CRATE", 1), ("PRATE", 1), ("NSUB", 1),
    ("MODE", 1),               # the plant's mode as the controller's sample has it (OK.MODES)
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
    """wirelog.wire.f32 compiled (its struct round trip is not numba's; float(np.float32(x))
    there would double its cost in Python)."""
    return np.float64(np.float32(x))


@njit
def ff_run(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, A, A0, CS, CP, WP, L, ROWS, keep, n_max,
           OUT, MS, MP, SPT):
    """Up to n_max lockstep iterations (FastLoop's doc). Returns (iterations done, reason, partial,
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
        q = (_f32(SN[PK.SN_EQUAT]), _f32(SN[PK.SN_EQUAT + 1]), _f32(SN[PK.SN_EQUAT + 2]),
             _f32(SN[PK.SN_EQUAT + 3]))
        wx, wy, wz = _f32(SN[PK.SN_ERATE]), _f32(SN[PK.SN_ERATE + 1]), _f32(SN[PK.SN_ERATE + 2])
        if not wire.odometry_ok(t, (px, py, pz, vx, vy, vz, wx, wy, wz), q):
            return it, R_BAD_ODO, 0, 0
        qw, qx, qy, qz = wire.unit(q)
        wt = SN[PK.SN_WRENCH_T]
        f0, f1, f2 = _f32(SN[PK.SN_FORCE]), _f32(SN[PK.SN_FORCE + 1]), _f32(SN[PK.SN_FORCE + 2])
        g0, g1, g2 = _f32(SN[PK.SN_TORQUE]), _f32(SN[PK.SN_TORQUE + 1]), _f32(SN[PK.SN_TORQUE + 2])
        if not wire.wrench_ok(wt, (f0, f1, f2), (g0, g1, g2)):
            return it, R_BAD_WRENCH, 0, 0       # Python holds the previous wrench
        L[L_WT_OK] = 1.0
        L[L_WT] = wt
        L[L_WF], L[L_WF + 1], L[L_WF + 2] = f0, f1, f2
        L[L_WQ], L[L_WQ + 1], L[L_WQ + 2] = g0, g1, g2
        smp = (t, px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, 1.0, wt, f0, f1, f2, g0,
               g1, g2, 1.0, L[L_MODE], L[L_EXT_LANDED])
        # ---- the controller's steady step (commits its state, or nothing)
        code = OK.ctrl_step(CS, CP, WP, smp, OUT)
        if code:
            return it, R_CTRL + code, 0, 0
        # ---- from here on this iteration's controller step is done: any stop is "partial"
        r0, r1, r2, tn = wire.setpoint_values(OUT[OK.O_R0], OUT[OK.O_R1], OUT[OK.O_R2],
                                              OUT[OK.O_TN])
        r0, r1, r2, tn = _f32(r0), _f32(r1), _f32(r2), _f32(tn)   # the wire
        if not AK.rates_setpoint_ok(r0, r1, r2, tn):
            return it, R_REJECT, 1, 0               # PlantCore.setpoint rejects it: Python
        # ---- PlantCore.setpoint -> Autopilot.on_setpoint, then Autopilot.update at t; what
        # needs the Python supervisor (offboard lost, auto-disarm) puts A back and stops
        A0[:] = A
        AK.rates_setpoint(A, t, r0, r1, r2, tn, 0.0)
        if AK.begin(A, R, t) or AK.land_changed(A, R):
            A[:] = A0
            return it, R_PLANT, 1, 0
        # ---- record the step (truth at t, before the plant moves; the controller's status)
        if keep:
            W = ROWS[it]
            W[W_T] = t
            PK.pack_truth(S, W, W_TRUTH)
            for i in range(OK.OUT_SIZE):
                W[W_ST + i] = OUT[i]
        L[L_ACC] += 1.0
        L[L_TBMS] = float(np.int64(t) // 1000)
        if A[AK.A_MODE] == AK.M_LAND:      # setpoints only prove life; Land's own control
            A[AK.A_PEND_OK] = 0.0
            AK.fly_land(A, R, MS, MP, SPT, t, SN[PK.SN_EPOS], SN[PK.SN_EPOS + 1],
                        SN[PK.SN_EPOS + 2], SN[PK.SN_EVEL], SN[PK.SN_EVEL + 1],
                        SN[PK.SN_EVEL + 2], SN[PK.SN_EQUAT], SN[PK.SN_EQUAT + 1],
                        SN[PK.SN_EQUAT + 2], SN[PK.SN_EQUAT + 3])
        else:
            AK.offboard_rates(A, R, RP)
        # ---- the period
        nev = PK.period(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, np.int64(L[L_J]), n_sub, prate)
        L[L_J] += n_sub
        L[L_K] = np.int64(L[L_K]) + 1
        t = float((np.int64(L[L_J]) * 1_000_000) // prate)      # PlantCore.t_us_at(j)
        L[L_T] = t
        AK.observe(A, R, S)
        # ---- the plant's publish at the new t: EXTENDED_SYS_STATE at its schedule
        due = L[L_EXT_ND] if L[L_EXT_ND_OK] != 0.0 else t
        send, L[L_EXT_ND] = wire.stream_due(t, per, due, L[L_EXT_IV])
        L[L_EXT_ND_OK] = 1.0
        if send:                           # armed, OFFBOARD or LAND
            ls = AK.landed_state(R[PK.R_LANDED] != 0.0, True, A[AK.A_MODE], False, False)
            L[L_EXT_LANDED] = 1.0 if wire.is_landed(ls) else 0.0
        if nev:
            return it + 1, R_EVENTS, 0, nev
    return n_max, R_N, 0, 0


if jit.ENABLED:   # their constants and functions are compiled in
    stamp_dependencies(ff_run, (OK, *OK.SOURCES, PK, *PK.SOURCES, AK, *AK.SOURCES, wire))


# ---------------------------------------------------------------------------------------------
# the Python side

class FastLoop:
    """The fused loop for one (PlantCore, OffboardCore) pair, both accelerated.

    `aerotool.inprocess.fly_in_process` runs the lockstep sequence of the two-process run in one
    process: at each t_k the plant's telemetry becomes the controller's sample (as the offboard
    client builds it from the MAVLink fields), the controller's setpoint goes back (as the plant
    receives it), then the plant integrates to t_{k+1}. Per step in Python that costs tens of us;
    PERFORMANCE.md's floor for one process with numba is ~980x real time. `FastLoop.run` does the
    same sequence for as many steps as it can inside one numba function (`ff_run`): the sample
    (float32 fields, unit quaternion, the 5 Hz landed state), the controller's steady step
    (`offboard.kernels.ctrl_step`), the setpoint (float32), the autopilot's OFFBOARD / LAND period
    (`sitl_plant.autopilot_kernels` on the autopilot's own arrays: the functions
    `Autopilot.on_setpoint` / `update` call), the period (`sitl_plant.kernels.period`), and the
    per-step records; the wire rules are `wirelog.wire`'s, compiled in. It stops, with everything
    written back to the Python objects, before anything the compiled code does not do: a discrete
    event of the controller (it then reports whether the controller step of that iteration is
    already done, `partial`), an autopilot mode / arming / failsafe change, an invalid sample or
    setpoint, physics events (contact, collision: emitted by Python), the time limit. The Python
    loop then does that step with the per-step code (PlantCore, OffboardCore), and tries again.

    Only the top layer may join the two sides; the kernels stay in their packages. numba caches this
    loop on disk keyed on this file only, so the cache stamp also covers the modules compiled into
    it (`mission.jit.stamp_dependencies`): editing one recompiles the loop.

    Frames: world NED, body FRD, quaternion wxyz body -> world. Times: integer microseconds held
    exactly in float64.
    """

    def __init__(self, plant, ctrl, block: int = 4096):
        self.plant, self.ctrl = plant, ctrl
        self.ca = ctrl._accel
        self.A0 = np.zeros(AK.A_SIZE)       # the autopilot's A before a step (put back on a stop)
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
        plant, L = self.plant, self.L
        L[L_T], L[L_K], L[L_J] = plant.t_us, plant.k, plant._j
        L[L_CRATE], L[L_PRATE], L[L_NSUB] = (plant.control_rate_hz, plant.physics_rate_hz,
                                             plant.n_sub)
        L[L_MODE] = OK.MODES[plant.autopilot.mode]
        L[L_EXT_LANDED] = 1.0 if wire.ext_landed else 0.0
        L[L_EXT_ND_OK] = 0.0 if wire.ext_next_us is None else 1.0
        L[L_EXT_ND] = -1.0 if wire.ext_next_us is None else wire.ext_next_us
        L[L_EXT_IV] = wire.ext_interval_us
        L[L_ACC] = 0.0
        L[L_TBMS] = -1.0
        L[L_WT_OK] = 0.0

    def _unpack(self, wire, n: int) -> None:
        plant = self.plant
        lv = self.L.tolist()
        if n:
            plant.k = int(lv[L_K])
            plant.t_us = int(lv[L_T])
            plant._j = int(lv[L_J])
            plant.counters["steps"] += n
            plant.counters["setpoints_accepted"] += int(lv[L_ACC])
            if lv[L_TBMS] >= 0:
                plant.last_setpoint_time_boot_ms = int(lv[L_TBMS])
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
                                         ap.RP, ph.EV, ap.A, self.A0, ca.S, ca.P, ca.WP, self.L,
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
