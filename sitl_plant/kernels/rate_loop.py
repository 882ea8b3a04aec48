"""The plant's own rate loops: the paper's (THEORY 9) and a PX4-style PID, at every physics step.

PX4's rate loop (RateControl + the allocator at IMU_GYRO_RATEMAX) is sitl_plant.px4, run by
the tick (kernels.tick) when [plant] rate_controller = "px4"; these two are the other choices
("paper", "pid"), one torque command per physics substep from the latest gyro and tool-sensor
samples. Body FRD, rad/s, N m.
"""

from __future__ import annotations

from aerotool.mission.jit import njit

from .state import *  # noqa: F403  (the records, codes and constants)

__all__ = ["rate_torque", "rate_torque_of", "paper_torque", "pid_torque"]


@njit
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@njit
def rate_torque(R, RP, i, gx, gy, gz, fx, fy, fz, mx, my, mz):
    """Body torque command (FRD N m) for physics substep i of the period: the rate loop of RP.mode
    on w_d(i) = wd0 + i dwd. (gx, gy, gz): measured body rates (FRD rad/s); (fx, fy, fz),
    (mx, my, mz): the tool sensor's latest sample (environment on the tool, body FRD, N and N m
    at the tip). Disarmed: zero."""
    if not R.armed:
        return 0.0, 0.0, 0.0
    wdx = R.wd0[0] + i * R.dwd[0]
    wdy = R.wd0[1] + i * R.dwd[1]
    wdz = R.wd0[2] + i * R.dwd[2]
    jx = RP.j[0]
    jy = RP.j[1]
    jz = RP.j[2]
    # w x J w (diagonal J)
    cx = (jz - jy) * gy * gz
    cy = (jx - jz) * gz * gx
    cz = (jy - jx) * gx * gy
    if RP.mode == RATE_PAPER:
        return paper_torque(R, RP, wdx, wdy, wdz, gx, gy, gz, cx, cy, cz, fx, fy, fz, mx, my, mz)
    return pid_torque(R, RP, wdx, wdy, wdz, gx, gy, gz, cx, cy, cz)


@njit
def rate_torque_of(RT, RPT, i, gx, gy, gz, fx, fy, fz, mx, my, mz):
    """`rate_torque` on the rows of the RATE_STATE and RATE_PARAMS tables, for Python callers (a
    table's dispatch costs a fraction of a numpy record's)."""
    return rate_torque(RT[0], RPT[0], i, gx, gy, gz, fx, fy, fz, mx, my, mz)


@njit
def paper_torque(R, RP, wdx, wdy, wdz, gx, gy, gz, cx, cy, cz, fx, fy, fz, mx, my, mz):
    """The paper's rate loop (THEORY 9, corrected (18)): tau = w x J w + J (wdot_ff - beta (w -
    w_d)) - tau_c with tau_c = d x f + tau_tip (c = w x J w)."""
    jx = RP.j[0]
    jy = RP.j[1]
    jz = RP.j[2]
    d1 = RP.tip_offset[0]
    d2 = RP.tip_offset[1]
    d3 = RP.tip_offset[2]
    # tau_c = d x f + tau_tip (torque of the contact about the centre of mass)
    tcx = d2 * fz - d3 * fy + mx
    tcy = d3 * fx - d1 * fz + my
    tcz = d1 * fy - d2 * fx + mz
    b = RP.beta
    return (cx + jx * (R.wff[0] - b * (gx - wdx)) - tcx,
            cy + jy * (R.wff[1] - b * (gy - wdy)) - tcy,
            cz + jz * (R.wff[2] - b * (gz - wdz)) - tcz)


@njit
def pid_torque(R, RP, wdx, wdy, wdz, gx, gy, gz, cx, cy, cz):
    """A PX4-style rate PID plus w x J w (c): P, I with anti-windup at PID_I_LIMIT_FRACTION of
    the max torque (frozen while landed), D on the measured rate (its state in R)."""
    dt = RP.dt
    ex = wdx - gx
    ey = wdy - gy
    ez = wdz - gz
    if not R.landed:
        for k in range(3):
            e = ex if k == 0 else (ey if k == 1 else ez)
            lim = PID_I_LIMIT_FRACTION * RP.torque_max[k]
            R.pid_int[k] = _clamp(R.pid_int[k] + RP.pid_i[k] * e * dt, -lim, lim)
    if not R.has_prev:
        ddx = ddy = ddz = 0.0
    else:
        inv = 1.0 / dt
        ddx = (gx - R.prev_gyro[0]) * inv
        ddy = (gy - R.prev_gyro[1]) * inv
        ddz = (gz - R.prev_gyro[2]) * inv
    R.prev_gyro[0] = gx
    R.prev_gyro[1] = gy
    R.prev_gyro[2] = gz
    R.has_prev = True
    return (cx + RP.pid_p[0] * ex + R.pid_int[0] - RP.pid_d[0] * ddx,
            cy + RP.pid_p[1] * ey + R.pid_int[1] - RP.pid_d[1] * ddy,
            cz + RP.pid_p[2] * ez + R.pid_int[2] - RP.pid_d[2] * ddz)
