"""The plant's own rate loops: the paper's (THEORY 9) and a PX4-style PID, at every physics step.

PX4's rate loop (RateControl + the allocator at IMU_GYRO_RATEMAX) is sitl_plant.px4, run by
the tick (kernels.tick) when [plant] rate_controller = "px4"; these two are the other choices
("paper", "pid"), one torque command per physics substep from the latest gyro and tool-sensor
samples. Body FRD, rad/s, N m.
"""

from __future__ import annotations

from aerotool.mission.jit import njit

from .state import *  # noqa: F403  (the layouts, codes and constants)

__all__ = ["rate_torque", "paper_torque", "pid_torque"]


@njit
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@njit
def rate_torque(R, RP, i, gx, gy, gz, fx, fy, fz, mx, my, mz):
    """Body torque command (FRD N m) for physics substep i of the period: the rate loop of RP_MODE
    on w_d(i) = wd0 + i dwd. (gx, gy, gz): measured body rates (FRD rad/s); (fx, fy, fz),
    (mx, my, mz): the tool sensor's latest sample (environment on the tool, body FRD, N and N m
    at the tip). Disarmed: zero."""
    if R[R_ARMED] == 0.0:
        return 0.0, 0.0, 0.0
    wdx = R[R_WD0] + i * R[R_DWD]
    wdy = R[R_WD0 + 1] + i * R[R_DWD + 1]
    wdz = R[R_WD0 + 2] + i * R[R_DWD + 2]
    jx = RP[RP_J]
    jy = RP[RP_J + 1]
    jz = RP[RP_J + 2]
    # w x J w (diagonal J)
    cx = (jz - jy) * gy * gz
    cy = (jx - jz) * gz * gx
    cz = (jy - jx) * gx * gy
    if RP[RP_MODE] == RATE_PAPER:
        return paper_torque(R, RP, wdx, wdy, wdz, gx, gy, gz, cx, cy, cz, fx, fy, fz, mx, my, mz)
    return pid_torque(R, RP, wdx, wdy, wdz, gx, gy, gz, cx, cy, cz)


@njit
def paper_torque(R, RP, wdx, wdy, wdz, gx, gy, gz, cx, cy, cz, fx, fy, fz, mx, my, mz):
    """The paper's rate loop (THEORY 9, corrected (18)): tau = w x J w + J (wdot_ff - beta (w -
    w_d)) - tau_c with tau_c = d x f + tau_tip (c = w x J w)."""
    jx = RP[RP_J]
    jy = RP[RP_J + 1]
    jz = RP[RP_J + 2]
    d1 = RP[RP_TIP_OFFSET]
    d2 = RP[RP_TIP_OFFSET + 1]
    d3 = RP[RP_TIP_OFFSET + 2]
    # tau_c = d x f + tau_tip (torque of the contact about the centre of mass)
    tcx = d2 * fz - d3 * fy + mx
    tcy = d3 * fx - d1 * fz + my
    tcz = d1 * fy - d2 * fx + mz
    b = RP[RP_BETA]
    return (cx + jx * (R[R_WFF] - b * (gx - wdx)) - tcx,
            cy + jy * (R[R_WFF + 1] - b * (gy - wdy)) - tcy,
            cz + jz * (R[R_WFF + 2] - b * (gz - wdz)) - tcz)


@njit
def pid_torque(R, RP, wdx, wdy, wdz, gx, gy, gz, cx, cy, cz):
    """A PX4-style rate PID plus w x J w (c): P, I with anti-windup at PID_I_LIMIT_FRACTION of
    the max torque (frozen while landed), D on the measured rate (its state in R)."""
    dt = RP[RP_DT]
    ex = wdx - gx
    ey = wdy - gy
    ez = wdz - gz
    if R[R_LANDED] == 0.0:
        for k in range(3):
            e = ex if k == 0 else (ey if k == 1 else ez)
            lim = PID_I_LIMIT_FRACTION * RP[RP_TORQUE_MAX + k]
            R[R_PID_INT + k] = _clamp(R[R_PID_INT + k] + RP[RP_PID_I + k] * e * dt, -lim, lim)
    if R[R_HAS_PREV] == 0.0:
        ddx = ddy = ddz = 0.0
    else:
        inv = 1.0 / dt
        ddx = (gx - R[R_PREV_GYRO]) * inv
        ddy = (gy - R[R_PREV_GYRO + 1]) * inv
        ddz = (gz - R[R_PREV_GYRO + 2]) * inv
    R[R_PREV_GYRO] = gx
    R[R_PREV_GYRO + 1] = gy
    R[R_PREV_GYRO + 2] = gz
    R[R_HAS_PREV] = 1.0
    return (cx + RP[RP_PID_P] * ex + R[R_PID_INT] - RP[RP_PID_D] * ddx,
            cy + RP[RP_PID_P + 1] * ey + R[R_PID_INT + 1] - RP[RP_PID_D + 1] * ddy,
            cz + RP[RP_PID_P + 2] * ez + R[R_PID_INT + 2] - RP[RP_PID_D + 2] * ddz)
