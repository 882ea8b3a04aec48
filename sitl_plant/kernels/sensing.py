"""The sensors' kernels: the IMU, the tool's force/torque sensor (bias, noise, delay ring) and
the state estimate (truth plus noise), each channel on its own random stream (kernels.rng).

The truth is passed in as numbers, so the sensors sample any physics-like state
(sitl_plant.sensors.Sensors is the named view). Body FRD, world NED, N, N m, rad/s, m/s^2, us.
"""

from __future__ import annotations

import math

from mission.jit import njit

from .rng import normal3
from .state import *  # noqa: F403  (the layouts, codes and constants)

__all__ = ["imu", "wrench_sensor", "estimate"]


@njit
def _noisy3(SN, at, SP, RNG, ch, x0, x1, x2):
    """SN[at:at + 3] = x + sigma * N(0, 1) draws of channel ch's stream (x itself at sigma 0:
    no draw)."""
    s = SP[SP_SIGMA + ch]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[ch])
        SN[at] = x0 + s * n0
        SN[at + 1] = x1 + s * n1
        SN[at + 2] = x2 + s * n2
    else:
        SN[at] = x0
        SN[at + 1] = x1
        SN[at + 2] = x2


@njit
def imu(SN, SP, RNG, w0, w1, w2, a0, a1, a2):
    """Gyro = omega + noise, accel = specific force + noise (FRD) into SN."""
    _noisy3(SN, SN_GYRO, SP, RNG, CH_GYRO, w0, w1, w2)
    _noisy3(SN, SN_ACCEL, SP, RNG, CH_ACCEL, a0, a1, a2)


@njit
def wrench_sensor(SN, SP, RNG, BUF, BI, f0, f1, f2, t_us):
    """One tool force/torque sample (R^T f_e = (f0, f1, f2) FRD N + bias + noise; torque noise)
    stamped t_us into the delay ring; SN gets the newest sample at least SP_DELAY old (the oldest
    held until one is), with its own time stamp. The ring drops its oldest sample when full."""
    f0 = f0 + SP[SP_BIAS]
    f1 = f1 + SP[SP_BIAS + 1]
    f2 = f2 + SP[SP_BIAS + 2]
    s = SP[SP_SIGMA + CH_FORCE]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[CH_FORCE])
        f0 = f0 + s * n0
        f1 = f1 + s * n1
        f2 = f2 + s * n2
    s = SP[SP_SIGMA + CH_TORQUE]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[CH_TORQUE])
        g0 = s * n0
        g1 = s * n1
        g2 = s * n2
    else:
        g0 = g1 = g2 = 0.0
    delay = SP[SP_DELAY]
    if delay <= 0.0:
        SN[SN_WRENCH_T] = t_us
        SN[SN_FORCE] = f0
        SN[SN_FORCE + 1] = f1
        SN[SN_FORCE + 2] = f2
        SN[SN_TORQUE] = g0
        SN[SN_TORQUE + 1] = g1
        SN[SN_TORQUE + 2] = g2
        return
    cap = BUF.shape[0]
    head = BI[0]
    cnt = BI[1]
    if cnt == cap:
        head = (head + 1) % cap
        cnt -= 1
    k = (head + cnt) % cap
    BUF[k, BUF_T] = t_us
    BUF[k, BUF_FORCE] = f0
    BUF[k, BUF_FORCE + 1] = f1
    BUF[k, BUF_FORCE + 2] = f2
    BUF[k, BUF_TORQUE] = g0
    BUF[k, BUF_TORQUE + 1] = g1
    BUF[k, BUF_TORQUE + 2] = g2
    cnt += 1
    cutoff = t_us - delay
    while cnt > 1 and BUF[(head + 1) % cap, BUF_T] <= cutoff:
        head = (head + 1) % cap
        cnt -= 1
    BI[0] = head
    BI[1] = cnt
    SN[SN_WRENCH_T] = BUF[head, BUF_T]
    for i in range(3):
        SN[SN_FORCE + i] = BUF[head, BUF_FORCE + i]
        SN[SN_TORQUE + i] = BUF[head, BUF_TORQUE + i]


@njit
def estimate(SN, SP, RNG, p0, p1, p2, v0, v1, v2, qw, qx, qy, qz, w0, w1, w2):
    """The state estimate into SN: truth + noise; the attitude noise a small body rotation
    (rotation vector with i.i.d. N(0, sigma) components), q (x) dq renormalised."""
    _noisy3(SN, SN_EPOS, SP, RNG, CH_POS, p0, p1, p2)
    _noisy3(SN, SN_EVEL, SP, RNG, CH_VEL, v0, v1, v2)
    SN[SN_EQUAT] = qw
    SN[SN_EQUAT + 1] = qx
    SN[SN_EQUAT + 2] = qy
    SN[SN_EQUAT + 3] = qz
    s = SP[SP_SIGMA + CH_ATT]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[CH_ATT])
        e0 = s * n0
        e1 = s * n1
        e2 = s * n2
        ang = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if ang > 0.0:
            k = math.sin(0.5 * ang) / ang
            dw = math.cos(0.5 * ang)
            dx = e0 * k
            dy = e1 * k
            dz = e2 * k
            rw = qw * dw - qx * dx - qy * dy - qz * dz
            rx = qw * dx + qx * dw + qy * dz - qz * dy
            ry = qw * dy - qx * dz + qy * dw + qz * dx
            rz = qw * dz + qx * dy - qy * dx + qz * dw
            inv = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
            SN[SN_EQUAT] = rw * inv
            SN[SN_EQUAT + 1] = rx * inv
            SN[SN_EQUAT + 2] = ry * inv
            SN[SN_EQUAT + 3] = rz * inv
    _noisy3(SN, SN_ERATE, SP, RNG, CH_RATE, w0, w1, w2)


