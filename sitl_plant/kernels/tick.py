"""The tick: one control period of the plant, in order, and the /truth record it leaves.

`period` runs n_sub physics steps: for each the rate loop (kernels.rate_loop's, or PX4's in
sitl_plant.px4 with its own tick divider), the actuators and the rigid body
(kernels.rigid_body.physics_step), the IMU and the force/torque sensor (kernels.sensing); then
the state estimate. `pack_truth` / `truth_record`: the /truth record of docs/LOG.md.
"""

from __future__ import annotations

import numpy as np

from aerotool.mission.jit import ENABLED, njit

from .. import px4 as X4
from .rate_loop import rate_torque
from .rigid_body import _saturated, step
from .sensing import sense_estimate, sense_imu, sense_wrench
from .state import *  # noqa: F403  (the records, codes and constants)

__all__ = ["period", "switch_setpoint", "pack_truth", "truth_into", "truth_record",
           "truth_of", "truth_dict", "truth_table"]


@njit
def period(ST, PT, SNT, SPT, RNG, BUF, RT, RPT, XT, QT, EV, j0, n_sub, rate_hz):
    """One control period of n_sub physics steps from physics step count j0 at rate_hz: for each
    step the rate loop (`rate_torque`, on the latest gyro and tool-sensor sample), the actuator
    clamp and lag, RK4 with automatic substeps, the derived quantities and events, the IMU and the
    force/torque sensor (with its delay ring); then the state estimate. Returns the number of
    events written to EV (each with its step index j). ST, PT: the BODY and BODY_PARAMS tables
    (sitl_plant.physics.Physics.S, .P), EV the EVENT table; SNT, SPT the SENSED and
    SENSOR_PARAMS tables, BUF the RING table, RNG the noise streams (sitl_plant.sensors); RT, RPT
    the rate loop's RATE_STATE and RATE_PARAMS tables, XT, QT PX4's rate loop's state and
    constants (sitl_plant.px4 STATE, PARAMS tables; all four the autopilot's)."""
    S = ST[0]
    P = PT[0]
    SN = SNT[0]
    SP = SPT[0]
    R = RT[0]
    RP = RPT[0]
    nev = 0
    dt = RP.dt
    rate = np.int64(rate_hz)
    thrust = R.thrust_cmd
    j = j0
    if RP.mode == RATE_PX4:
        return _period_px4(S, P, SN, SP, RNG, BUF, R, RP, XT[0], QT[0], EV, j0, n_sub, rate)
    for i in range(n_sub):
        g, f, m = SN.gyro_frd_rad_s, SN.force_frd_n, SN.torque_frd_nm
        t0, t1, t2 = rate_torque(R, RP, i, g[0], g[1], g[2], f[0], f[1], f[2], m[0], m[1], m[2])
        j += 1
        nev = step(S, P, thrust, t0, t1, t2, dt, EV, nev, j)
        _sense(S, SN, SP, RNG, BUF, j, rate)
    _estimate(S, SN, SP, RNG)
    return nev


@njit
def _sense(S, SN, SP, RNG, BUF, j, rate):
    """The IMU and the force/torque sensor after physics step j (of `rate` per second)."""
    sense_imu(SN, SP, RNG, S.omega[0], S.omega[1], S.omega[2], S.specific_force_frd_m_s2[0],
        S.specific_force_frd_m_s2[1], S.specific_force_frd_m_s2[2])
    f = S.contact_force_frd_n
    sense_wrench(SN, SP, RNG, BUF, f[0], f[1], f[2], float((j * 1_000_000) // rate))


@njit
def _estimate(S, SN, SP, RNG):
    sense_estimate(SN, SP, RNG, S.pos[0], S.pos[1], S.pos[2], S.vel[0], S.vel[1], S.vel[2],
             S.quat[0], S.quat[1], S.quat[2], S.quat[3], S.omega[0], S.omega[1], S.omega[2])


@njit
def _period_px4(S, P, SN, SP, RNG, BUF, R, RP, X, Q, EV, j0, n_sub, rate):
    """`period` with PX4's rate loop (sitl_plant.px4): every physics step the raw gyro sample
    into its filters and the rotors' wrench into the physics; every PX4_DIV steps the rate
    controller and allocation, on the setpoint the autopilot holds (R.wd0, no ramp) and its
    normalised thrust (R.thrust_cmd / max thrust). A setpoint that arrives inside the period
    (R.sw_sub > 0) replaces them from that substep on, as PX4's rate controller takes the newest
    vehicle_rates_setpoint at its next run (`switch_setpoint`)."""
    nev = 0
    dt = RP.dt
    div = np.int64(RP.px4_div)
    rate_dt = div * dt                      # the rate loop's gyro period (1 / IMU_GYRO_RATEMAX)
    for k in range(3):
        X.rate_sp[k] = R.wd0[k]
    X.thrust_sp = R.thrust_cmd / P.max_thrust_n
    armed = R.armed
    landed = R.landed
    j = j0
    sw = np.int64(R.sw_sub)
    for i in range(n_sub):
        if i == sw and sw > 0:
            switch_setpoint(R, X, P)
        g = SN.gyro_frd_rad_s
        X4.gyro_sample(X, Q, g[0], g[1], g[2])
        if j % div == 0:
            X4.rate_step(X, Q, landed, armed, rate_dt)
        thrust, t0, t1, t2 = X4.motor_wrench(X, Q)
        j += 1
        if armed and not landed:   # the allocator's report in flight: torque not
            #                                    achieved, thrust cut (idle on the ground is not)
            for k in range(3):
                if X.ca_pos[k] != 0.0 or X.ca_neg[k] != 0.0:
                    nev = _saturated(S, EV, nev, j, k, X.unalloc[k], 0.0)
            got = X4.allocated_thrust(X, Q)
            if got < X.thrust_sp - X4.THRUST_CUT_EPS:
                nev = _saturated(S, EV, nev, j, 3, X.thrust_sp, got)
        nev = step(S, P, thrust, t0, t1, t2, dt, EV, nev, j)
        _sense(S, SN, SP, RNG, BUF, j, rate)
    _estimate(S, SN, SP, RNG)
    return nev


@njit
def switch_setpoint(R, X, P):
    """The setpoint that arrived in this period takes over (R.sw_*, rows of RATE_STATE, PX4's
    STATE, BODY_PARAMS): it becomes the held one (R.wd0, R.thrust_cmd) and PX4's rate-loop
    input; the switch is consumed (R.sw_sub = 0)."""
    for k in range(3):
        R.wd0[k] = R.sw_wd[k]
        X.rate_sp[k] = R.sw_wd[k]
    R.thrust_cmd = R.sw_thrust_n
    X.thrust_sp = R.sw_thrust_n / P.max_thrust_n
    R.sw_sub = 0.0


# ---------------------------------------------------------------------------------------------
# the /truth record (docs/LOG.md), packed once for the plant core and the fused in-process loop

@njit
def truth_into(S, W):
    """Write the /truth quantities of the BODY row S into the TRUTH row W."""
    for i in range(3):
        W.position_ned_m[i] = S.pos[i]
        W.velocity_ned_m_s[i] = S.vel[i]
        W.body_rates_frd_rad_s[i] = S.omega[i]
        W.tool_tip_ned_m[i] = S.tip_ned_m[i]
        W.tool_tip_velocity_ned_m_s[i] = S.tip_vel_ned_m_s[i]
        W.contact_force_ned_n[i] = S.contact_force_ned_n[i]
        W.surface_normal_ned[i] = S.normal_ned[i]
        W.body_contact_force_ned_n[i] = S.body_contact_force_ned_n[i]
        W.ground_force_ned_n[i] = S.ground_force_ned_n[i]
    for i in range(4):
        W.quaternion_wxyz[i] = S.quat[i]
        W.saturated_steps[i] = S.saturated_steps[i]
    W.h_m = S.h_m
    W.in_contact = 1.0 if S.in_contact else 0.0
    W.collision = 1.0 if S.collision else 0.0


@njit
def pack_truth(ST, WT):
    """`truth_into` on the rows of the tables ST (BODY) and WT (TRUTH), for Python callers."""
    truth_into(ST[0], WT[0])


_VEC = tuple((f.name, TRUTH.offset(f.name), f.n) for f in TRUTH.fields if f.n)
_FLAGS = ("in_contact", "collision")


def _truth_source(rows: bool) -> str:
    """truth_record (rows: a TRUTH row as floats from index at) or truth_of (a TRUTH row object,
    its fields by name), generated from the TRUTH declaration: docs/LOG.md's /truth dict."""
    if rows:
        lines = ["def truth_record(t_us, v, at=0):"]
    else:
        lines = ["def truth_of(t_us, W):"]
    items = ['"t_s": t_us * 1e-6']
    for f in TRUTH.fields:
        i = TRUTH.offset(f.name)
        if f.n:
            if rows:
                val = f"v[at + {i}:at + {i + f.n}]"
            else:
                val = f"[float(x) for x in W.{f.name}]"
            if f.name == "saturated_steps":
                val = f"[int(x) for x in {val}]"
        else:
            val = f"v[at + {i}]" if rows else f"float(W.{f.name})"
            if f.name in _FLAGS:
                val = f"{val} != 0.0"
        items.append(f'"{f.name}": {val}')
    lines.append("    return {" + ", ".join(items) + "}")
    return "\n".join(lines)


_ns: dict = {}
exec(compile(_truth_source(True), "<kernels.tick.truth_record>", "exec"), _ns)   # noqa: S102
exec(compile(_truth_source(False), "<kernels.tick.truth_of>", "exec"), _ns)   # noqa: S102
truth_record, truth_of = _ns["truth_record"], _ns["truth_of"]
truth_record.__doc__ = ("The /truth record of docs/LOG.md at t_us from a TRUTH row as floats (v[at:], "
                        "a list).")
truth_of.__doc__ = "The /truth record of docs/LOG.md at t_us from a TRUTH row object W."


def truth_table():
    """A one-row TRUTH table for `pack_truth` (numpy when the kernels are compiled)."""
    return TRUTH.table(1, ENABLED)


def truth_dict(t_us: int, WT) -> dict:
    """The /truth record of docs/LOG.md at t_us from a TRUTH table WT (numpy: its floats; else its
    row object)."""
    if isinstance(WT, np.ndarray):
        return truth_record(t_us, WT.view(np.float64).tolist())
    return truth_of(t_us, WT[0])
