"""The tick: one control period of the plant, in order, and the /truth record it leaves.

`period` runs n_sub physics steps: for each the rate loop (kernels.rate_loop's, or PX4's in
sitl_plant.px4 with its own tick divider), the actuators and the rigid body
(kernels.rigid_body.physics_step), the IMU and the force/torque sensor (kernels.sensing); then
the state estimate. `pack_truth` / `truth_record`: the /truth record of LOG.md.
"""

from __future__ import annotations

import numpy as np

from mission.jit import njit

from .. import px4 as X4
from .rate_loop import rate_torque
from .rigid_body import _saturated, physics_step
from .sensing import estimate, imu, wrench_sensor
from .state import *  # noqa: F403  (the layouts, codes and constants)

__all__ = ["period", "switch_setpoint", "pack_truth", "truth_record"]


@njit
def period(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, j0, n_sub, rate_hz):
    """One control period of n_sub physics steps from physics step count j0 at rate_hz: for each
    step the rate loop (`rate_torque`, on the latest gyro and tool-sensor sample), the actuator
    clamp and lag, RK4 with automatic substeps, the derived quantities and events, the IMU and the
    force/torque sensor (with its delay ring); then the state estimate. Returns the number of
    events written to EV (each with its step index j)."""
    nev = 0
    dt = RP[RP_DT]
    rate = np.int64(rate_hz)
    thrust = R[R_THRUST_CMD]
    j = j0
    if RP[RP_MODE] == RATE_PX4:
        return _period_px4(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, j0, n_sub, rate)
    for i in range(n_sub):
        t0, t1, t2 = rate_torque(R, RP, i, SN[SN_GYRO], SN[SN_GYRO + 1], SN[SN_GYRO + 2],
                                 SN[SN_FORCE], SN[SN_FORCE + 1], SN[SN_FORCE + 2],
                                 SN[SN_TORQUE], SN[SN_TORQUE + 1], SN[SN_TORQUE + 2])
        j += 1
        nev = physics_step(S, P, thrust, t0, t1, t2, dt, EV, nev, j)
        _sense(S, SN, SP, RNG, BUF, BI, j, rate)
    _estimate(S, SN, SP, RNG)
    return nev


@njit
def _sense(S, SN, SP, RNG, BUF, BI, j, rate):
    """The IMU and the force/torque sensor after physics step j (of `rate` per second)."""
    imu(SN, SP, RNG, S[S_OMEGA], S[S_OMEGA + 1], S[S_OMEGA + 2], S[S_SPECIFIC_FORCE],
        S[S_SPECIFIC_FORCE + 1], S[S_SPECIFIC_FORCE + 2])
    wrench_sensor(SN, SP, RNG, BUF, BI, S[S_F_FRD], S[S_F_FRD + 1], S[S_F_FRD + 2],
                  float((j * 1_000_000) // rate))


@njit
def _estimate(S, SN, SP, RNG):
    estimate(SN, SP, RNG, S[S_POS], S[S_POS + 1], S[S_POS + 2], S[S_VEL], S[S_VEL + 1],
             S[S_VEL + 2], S[S_QUAT], S[S_QUAT + 1], S[S_QUAT + 2], S[S_QUAT + 3], S[S_OMEGA],
             S[S_OMEGA + 1], S[S_OMEGA + 2])


@njit
def _period_px4(S, P, SN, SP, RNG, BUF, BI, R, RP, EV, j0, n_sub, rate):
    """`period` with PX4's rate loop (sitl_plant.px4): every physics step the raw gyro sample
    into its filters and the rotors' wrench into the physics; every PX4_DIV steps the rate
    controller and allocation, on the setpoint the autopilot holds (R_WD0, no ramp) and its
    normalised thrust (R_THRUST_CMD / max thrust). A setpoint that arrives inside the period
    (R_SW_SUB > 0) replaces them from that substep on, as PX4's rate controller takes the newest
    vehicle_rates_setpoint at its next run (`switch_setpoint`)."""
    nev = 0
    dt = RP[RP_DT]
    X = R[R_PX4:R_PX4 + X4.X_SIZE]
    Q = RP[RP_PX4:RP_PX4 + X4.Q_SIZE]
    div = np.int64(RP[RP_PX4_DIV])
    rate_dt = div * dt                      # the rate loop's gyro period (1 / IMU_GYRO_RATEMAX)
    for k in range(3):
        X[X4.X_RATE_SP + k] = R[R_WD0 + k]
    X[X4.X_THRUST_SP] = R[R_THRUST_CMD] / P[P_THRUST_MAX]
    armed = R[R_ARMED]
    landed = R[R_LANDED]
    j = j0
    sw = np.int64(R[R_SW_SUB])
    for i in range(n_sub):
        if i == sw and sw > 0:
            switch_setpoint(R, X, P)
        X4.gyro_sample(X, Q, SN[SN_GYRO], SN[SN_GYRO + 1], SN[SN_GYRO + 2])
        if j % div == 0:
            X4.rate_step(X, Q, landed, armed, rate_dt)
        thrust, t0, t1, t2 = X4.motor_wrench(X, Q)
        j += 1
        if armed != 0.0 and landed == 0.0:   # the allocator's report in flight: torque not
            #                                    achieved, thrust cut (idle on the ground is not)
            for k in range(3):
                if X[X4.X_CA_POS + k] != 0.0 or X[X4.X_CA_NEG + k] != 0.0:
                    nev = _saturated(S, EV, nev, j, k, X[X4.X_UNALLOC + k], 0.0)
            got = X4.allocated_thrust(X, Q)
            if got < X[X4.X_THRUST_SP] - X4.THRUST_CUT_EPS:
                nev = _saturated(S, EV, nev, j, 3, X[X4.X_THRUST_SP], got)
        nev = physics_step(S, P, thrust, t0, t1, t2, dt, EV, nev, j)
        _sense(S, SN, SP, RNG, BUF, BI, j, rate)
    _estimate(S, SN, SP, RNG)
    return nev


@njit
def switch_setpoint(R, X, P):
    """The setpoint that arrived in this period takes over (R_SW_*): it becomes the held one
    (R_WD0, R_THRUST_CMD) and PX4's rate-loop input; the switch is consumed (R_SW_SUB = 0)."""
    for k in range(3):
        R[R_WD0 + k] = R[R_SW_WD + k]
        X[X4.X_RATE_SP + k] = R[R_SW_WD + k]
    R[R_THRUST_CMD] = R[R_SW_THRUST]
    X[X4.X_THRUST_SP] = R[R_SW_THRUST] / P[P_THRUST_MAX]
    R[R_SW_SUB] = 0.0


# ---------------------------------------------------------------------------------------------
# the /truth record (LOG.md), packed once for the plant core and the fused in-process loop

@njit
def pack_truth(S, W, o):
    """Write the /truth quantities of the state S into W[o:o + TRUTH_SIZE] (TR_ layout)."""
    for i in range(13):                       # position, velocity, quaternion, body rates
        W[o + TR_POS + i] = S[S_POS + i]
    for i in range(3):
        W[o + TR_TIP + i] = S[S_TIP + i]
        W[o + TR_TIP_VEL + i] = S[S_TIP_VEL + i]
        W[o + TR_F_NED + i] = S[S_F_NED + i]
        W[o + TR_NORMAL + i] = S[S_NORMAL + i]
        W[o + TR_F_BODY + i] = S[S_F_BODY + i]
        W[o + TR_F_GROUND + i] = S[S_F_GROUND + i]
    for i in range(4):
        W[o + TR_SAT + i] = S[S_SAT_STEPS + i]
    W[o + TR_H] = S[S_H]
    W[o + TR_IN_CONTACT] = S[S_IN_CONTACT]
    W[o + TR_COLLISION] = S[S_COLLISION]


def truth_record(t_us: int, v) -> dict:
    """The /truth record of LOG.md at t_us from a packed row v (a list, TR_ layout)."""
    return {
        "t_s": t_us * 1e-6,
        "position_ned_m": v[TR_POS:TR_POS + 3],
        "velocity_ned_m_s": v[TR_VEL:TR_VEL + 3],
        "quaternion_wxyz": v[TR_QUAT:TR_QUAT + 4],
        "body_rates_frd_rad_s": v[TR_OMEGA:TR_OMEGA + 3],
        "tool_tip_ned_m": v[TR_TIP:TR_TIP + 3],
        "tool_tip_velocity_ned_m_s": v[TR_TIP_VEL:TR_TIP_VEL + 3],
        "contact_force_ned_n": v[TR_F_NED:TR_F_NED + 3],
        "h_m": v[TR_H],
        "surface_normal_ned": v[TR_NORMAL:TR_NORMAL + 3],
        "in_contact": v[TR_IN_CONTACT] != 0.0,
        "collision": v[TR_COLLISION] != 0.0,
        "body_contact_force_ned_n": v[TR_F_BODY:TR_F_BODY + 3],
        "ground_force_ned_n": v[TR_F_GROUND:TR_F_GROUND + 3],
        "saturated_steps": [int(x) for x in v[TR_SAT:TR_SAT + 4]],
    }

