"""The in-process fast loop: plant core and offboard core steady steps fused in one compiled loop.

`FastLoop.run` does `aerotool.inprocess`'s lockstep sequence for as many steps as it can inside
one numba function (`ff_run`) and stops before anything the compiled code does not do; its
docstring has what runs inside and when it stops. DEVNOTES "The compiled fast paths" has the
contract, docs/PERFORMANCE.md the floor. Frames: world NED, body FRD, quaternion wxyz body -> world.
"""

from __future__ import annotations

import numpy as np
from aerotool.offboard import kernels as OK
from aerotool.offboard import status as OS
from aerotool.sitl_plant import autopilot_kernels as AK
from aerotool.sitl_plant import kernels as PK

from aerotool.mission import jit
from aerotool.mission.jit import Record, f8, jitable, njit, stamp_dependencies
from aerotool.wire import wire

__all__ = ["FastLoop", "ff_run", "LOOP", "ROW"]

jitable(wire.unit, wire.odometry_ok, wire.wrench_ok, wire.is_landed, wire.setpoint_values,
        wire.stream_due)

# ---- the loop's own state (one row; the plant's and the controller's tables are their own)
LOOP = Record("FusedLoop", (
    f8("t_us", "us", "the plant's time (PlantCore.t_us)"),
    f8("k", "", "the plant's control period count (PlantCore.k)"),
    f8("j", "", "the plant's physics step count (PlantCore.j)"),
    f8("control_rate_hz", "Hz", "the plant's control rate"),
    f8("physics_rate_hz", "Hz", "the plant's physics rate"),
    f8("n_sub", "", "physics steps per control period"),
    f8("mode", "", "the plant's mode as the controller's sample has it (offboard MODE_*)"),
    f8("ext_landed", "", "the landed state EXTENDED_SYS_STATE last showed (1.0 landed)"),
    f8("ext_next_ok", "", "ext_next_us is set"),
    f8("ext_next_us", "us", "when EXTENDED_SYS_STATE is due next"),
    f8("ext_interval_us", "us", "its interval"),
    f8("limit_us", "us", "stop once the time passes this"),
    f8("accepted", "", "setpoints accepted in this segment"),
    f8("last_sp_ms", "ms", "the last setpoint's time_boot_ms (-1: none)"),
    f8("wrench_ok", "", "a usable TOOL_WRENCH was read in this segment"),
    f8("wrench_us", "us", "its time stamp"),
    f8("wrench_f", "N", "its force (float32 values), FRD", 3),
    f8("wrench_tq", "N m", "its torque (float32 values), FRD", 3),
), "The fused loop's scalars (every field f8: Python reads a row as floats).")

# ---- a record row (keep): t, truth (sitl_plant.kernels.TRUTH), the controller's step outputs
ROW = np.dtype((np.record, [("t_us", "f8"), ("truth", PK.TRUTH.dtype),
                            ("status", OK.OUTPUT.dtype)]))
_ROW_TRUTH = ROW.fields["truth"][1] // 8
_ROW_STATUS = ROW.fields["status"][1] // 8
_ROW_FLOATS = ROW.itemsize // 8

# stop reasons
R_N, R_LIMIT, R_BAD_ODO, R_BAD_WRENCH, R_EVENTS, R_PLANT, R_REJECT = 0, 1, 2, 3, 4, 5, 6
R_CTRL = 100                   # + the controller kernel's reason code


@njit
def _f32(x):
    """wire.wire.f32 compiled (its struct round trip is not numba's; float(np.float32(x))
    there would double its cost in Python)."""
    return np.float64(np.float32(x))


@njit
def ff_run(plant, ap, A0, ctrl, LT, ROWS, keep, n_max):
    """Up to n_max lockstep iterations (FastLoop's doc). The plant's tables `plant` =
    PlantCore.tables() (physics BODY, BODY_PARAMS, EVENT; sensors SENSED, SENSOR_PARAMS, the
    noise streams, the delay ring: sitl_plant.kernels' records), the autopilot's arrays `ap` =
    Autopilot.arrays() (R RP XT QT A MS MP SPT; A0 a scratch copy of A), the controller's tables
    `ctrl` = OffboardCore.tables() (state, parameters, waypoints, outputs: offboard.kernels'
    records), the loop's LT (LOOP), ROWS (ROW). Returns (iterations done, reason, partial,
    number of physics events in EV of the last iteration)."""
    S, P, EV, SNT, SP, RNG, BUF = plant
    R, RP, XT, QT, A, MS, MP, SPT = ap
    SN = SNT[0]
    ST, PT, WP, OT = ctrl
    L = LT[0]
    O = OT[0]
    n_sub = int(L.n_sub)
    prate = np.int64(L.physics_rate_hz)
    per = float((np.int64(n_sub) * 1_000_000) // prate)   # the control period, us
    for it in range(n_max):
        t = L.t_us
        if t > L.limit_us:
            return it, R_LIMIT, 0, 0
        # ---- the sample, as the offboard client builds it from ODOMETRY / TOOL_WRENCH
        ep, ev, eq, er = SN.est_pos_ned_m, SN.est_vel_ned_m_s, SN.est_quat, SN.est_rate_frd_rad_s
        px, py, pz = _f32(ep[0]), _f32(ep[1]), _f32(ep[2])
        vx, vy, vz = _f32(ev[0]), _f32(ev[1]), _f32(ev[2])
        q = (_f32(eq[0]), _f32(eq[1]), _f32(eq[2]), _f32(eq[3]))
        wx, wy, wz = _f32(er[0]), _f32(er[1]), _f32(er[2])
        if not wire.odometry_ok(t, (px, py, pz, vx, vy, vz, wx, wy, wz), q):
            return it, R_BAD_ODO, 0, 0
        qw, qx, qy, qz = wire.unit(q)
        wt = SN.wrench_t_us
        sf, st = SN.force_frd_n, SN.torque_frd_nm
        f0, f1, f2 = _f32(sf[0]), _f32(sf[1]), _f32(sf[2])
        g0, g1, g2 = _f32(st[0]), _f32(st[1]), _f32(st[2])
        if not wire.wrench_ok(wt, (f0, f1, f2), (g0, g1, g2)):
            return it, R_BAD_WRENCH, 0, 0       # Python holds the previous wrench
        L.wrench_ok = 1.0
        L.wrench_us = wt
        L.wrench_f[0], L.wrench_f[1], L.wrench_f[2] = f0, f1, f2
        L.wrench_tq[0], L.wrench_tq[1], L.wrench_tq[2] = g0, g1, g2
        smp = (t, (px, py, pz), (vx, vy, vz), (qw, qx, qy, qz), (wx, wy, wz), True, wt,
               (f0, f1, f2), (g0, g1, g2), True, int(L.mode), L.ext_landed != 0.0)
        # ---- the controller's steady step (commits its state, or nothing)
        code = OK.ctrl_step(ST, PT, WP, smp, OT)
        if code:
            return it, R_CTRL + code, 0, 0
        # ---- from here on this iteration's controller step is done: any stop is "partial"
        rs = O.rates_sp_frd_rad_s
        r0, r1, r2, tn = wire.setpoint_values(rs[0], rs[1], rs[2], O.thrust_norm)
        r0, r1, r2, tn = _f32(r0), _f32(r1), _f32(r2), _f32(tn)   # the wire
        if not AK.rates_setpoint_ok(r0, r1, r2, tn):
            return it, R_REJECT, 1, 0               # PlantCore.setpoint rejects it: Python
        # ---- PlantCore.setpoint -> Autopilot.on_setpoint, then Autopilot.update at t; what
        # needs the Python supervisor (offboard lost, auto-disarm) puts A back and stops
        AK.save_commander(A0, A)
        AK.rates_setpoint(A, t, r0, r1, r2, tn, 0.0)
        if AK.begin(A, R, t):                       # (its BEGIN_LAND_CHANGED bit included)
            AK.save_commander(A, A0)
            return it, R_PLANT, 1, 0
        # ---- record the step (truth at t, before the plant moves; the controller's status)
        if keep:
            W = ROWS[it]
            W.t_us = t
            PK.truth_into(S[0], W.truth)
            OK.assign_output(W.status, O)
        L.accepted += 1.0
        L.last_sp_ms = float(np.int64(t) // 1000)
        if A[0].mode == AK.M_LAND:      # setpoints only prove life; Land's own control
            A[0].sp_pending_ok = False
            AK.fly_land(A, R, MS, MP, SPT, t, ep[0], ep[1], ep[2], ev[0], ev[1], ev[2], eq[0],
                        eq[1], eq[2], eq[3])
        else:
            AK.offboard_rates(A, R, RP)
        # ---- the period
        nev = PK.period(S, P, SNT, SP, RNG, BUF, R, RP, XT, QT, EV, np.int64(L.j), n_sub, prate)
        L.j += n_sub
        L.k = np.int64(L.k) + 1
        t = float((np.int64(L.j) * 1_000_000) // prate)      # PlantCore.t_us_at(j)
        L.t_us = t
        AK.observe(A, R, S)
        # ---- the plant's publish at the new t: EXTENDED_SYS_STATE at its schedule
        due = L.ext_next_us if L.ext_next_ok != 0.0 else t
        send, L.ext_next_us = wire.stream_due(t, per, due, L.ext_interval_us)
        L.ext_next_ok = 1.0
        if send:                           # armed, OFFBOARD or LAND
            ls = AK.landed_state(R[0].landed, True, A[0].mode, False, False)
            L.ext_landed = 1.0 if wire.is_landed(ls) else 0.0
        if nev:
            return it + 1, R_EVENTS, 0, nev
    return n_max, R_N, 0, 0


if jit.ENABLED:   # their constants and functions are compiled in
    stamp_dependencies(ff_run, (OK, *OK.SOURCES, PK, *PK.SOURCES, AK, *AK.SOURCES, wire, jit))


# ---------------------------------------------------------------------------------------------
# the Python side

class FastLoop:
    """The fused loop for one (PlantCore, OffboardCore) pair, both accelerated.

    `aerotool.inprocess.fly_in_process` runs the lockstep sequence of the two-process run in one
    process: at each t_k the plant's telemetry becomes the controller's sample (as the offboard
    client builds it from the MAVLink fields), the controller's setpoint goes back (as the plant
    receives it), then the plant integrates to t_{k+1}. Per step in Python that costs tens of us;
    docs/PERFORMANCE.md's floor for one process with numba is ~980x real time. `FastLoop.run` does the
    same sequence for as many steps as it can inside one numba function (`ff_run`): the sample
    (float32 fields, unit quaternion, the 5 Hz landed state), the controller's steady step
    (`offboard.kernels.ctrl_step`), the setpoint (float32), the autopilot's OFFBOARD / LAND period
    (`sitl_plant.autopilot_kernels` on the autopilot's own arrays: the functions
    `Autopilot.on_setpoint` / `update` call), the period (`sitl_plant.kernels.period`), and the
    per-step records; the wire rules are `wire.wire`'s, compiled in. It stops, with everything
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
        self.A0 = AK.COMMANDER.table(1, True)   # the autopilot's A before a step (put back)
        self.LT = LOOP.table(1, True)
        self.L = LOOP.view(self.LT)         # its fields by name, from Python
        self.OT = OK.OUTPUT.table(1, True)  # the loop's outputs (the core's: its last answer)
        self.block = block
        self.rows = np.zeros(block, ROW)
        self.stats = {"segments": 0, "steps": 0, "reasons": {}}

    def ready(self) -> bool:
        """Whether the plant is in a state the loop handles (armed, OFFBOARD, no failsafe, no mode
        entry pending) and the controller in a phase it may step."""
        return (self.plant.autopilot.steady() and self.ctrl.phase in OK.PHASES
                and not self.ctrl.done)

    def _pack(self, wire, limit_us: int) -> None:
        """The loop's row from the plant's clock and the wire's EXTENDED_SYS_STATE schedule."""
        plant, L = self.plant, self.L
        nd = wire.ext_next_us
        L.t_us, L.k, L.j = plant.t_us, plant.k, plant.j
        L.control_rate_hz, L.physics_rate_hz = plant.control_rate_hz, plant.physics_rate_hz
        L.n_sub = plant.n_sub
        L.mode = OK.MODES[plant.autopilot.mode]
        L.ext_landed = 1.0 if wire.ext_landed else 0.0
        L.ext_next_ok = 0.0 if nd is None else 1.0
        L.ext_next_us = -1.0 if nd is None else nd
        L.ext_interval_us, L.limit_us = wire.ext_interval_us, limit_us
        L.accepted, L.last_sp_ms, L.wrench_ok = 0.0, -1.0, 0.0

    def _unpack(self, wire, n: int) -> None:
        """The plant's clock, counters and the wire's state back from the loop's row."""
        plant, L = self.plant, self.L
        if n:
            plant.advance_to(int(L.t_us), int(L.k), int(L.j), n, int(L.accepted))
            if L.last_sp_ms >= 0:
                plant.last_setpoint_time_boot_ms = int(L.last_sp_ms)
            wire.ext_landed = bool(L.ext_landed)
            wire.ext_next_us = int(L.ext_next_us) if L.ext_next_ok else None
        if L.wrench_ok:
            wire.wrench = (int(L.wrench_us), tuple(L.wrench_f.tolist()),
                           tuple(L.wrench_tq.tolist()))

    def run(self, wire, limit_us: int, keep: bool, max_steps: int):
        """Run a segment; returns (steps completed, partial Output or None, rows or None,
        events of the last step). The Python objects are up to date afterwards."""
        self._pack(wire, limit_us)
        ctrl = self.ctrl
        ST, PT, WP, _ = ctrl.tables()
        n_max = min(self.block, max_steps)
        n, reason, partial, nev = ff_run(self.plant.tables(), self.plant.autopilot.arrays(),
                                         self.A0, (ST, PT, WP, self.OT), self.LT, self.rows, keep,
                                         n_max)
        st = self.stats
        st["segments"] += 1
        st["steps"] += n
        st["reasons"][reason] = st["reasons"].get(reason, 0) + 1
        self._unpack(wire, n)
        out = None
        if partial:
            out = ctrl.output(self.plant.t_us, o=self.OT.view(np.float64).tolist())
        elif reason >= R_CTRL:
            ctrl.bails[reason - R_CTRL] = ctrl.bails.get(reason - R_CTRL, 0) + 1
        if n and not partial:
            # the last completed step's Output (the core's duplicate-sample answer); the
            # loop's outputs still hold it
            ctrl.output(self.plant.t_us_at(self.plant.j - self.plant.n_sub),
                        o=self.OT.view(np.float64).tolist())
        if n or partial:
            ctrl.OT[:] = self.OT                     # the core's outputs: its last answer's
        events = self.plant.physics.decode_events(nev) if nev else ()
        return n, out, (self.rows[:n] if keep and n else None), events

    def records(self, rows):
        """(times us, truth dicts, status dicts) of the rows of a segment (PlantCore.truth() and
        the controller's status: the same values). The cyclic garbage collector is paused while
        they are built: thousands of small dicts and lists (no cycles) would otherwise trigger
        it every few rows (measured: 18 us a row with it, 5 us without)."""
        import gc

        enabled = gc.isenabled()
        gc.disable()
        try:
            return self._records(rows)
        finally:
            if enabled:
                gc.enable()

    def _records(self, rows):
        times, truth, status = [], [], []
        record, truth_record = OS.record, PK.truth_record
        for r in rows.view(np.float64).reshape(len(rows), _ROW_FLOATS).tolist():
            t = int(r[0])
            times.append(t)
            truth.append(truth_record(t, r, _ROW_TRUTH))
            status.append(record(t, r, _ROW_STATUS))
        return times, truth, status
