"""The sensors' kernels: the IMU, the tool's force/torque sensor (bias, noise, delay ring) and
the state estimate (truth plus noise), each channel on its own random stream (kernels.rng).

The truth is passed in as numbers, so the sensors sample any physics-like state
(sitl_plant.sensors.Sensors is the named view). Body FRD, world NED, N, N m, rad/s, m/s^2, us.
"""

from __future__ import annotations

import math

from aerotool.mission.jit import njit

from .rng import normal3
from .state import *  # noqa: F403  (the records, codes and constants)

__all__ = ["imu", "wrench_sensor", "estimate", "sense_imu", "sense_wrench", "sense_estimate"]


@njit
def _noisy3(v, SP, RNG, ch, x0, x1, x2):
    """v[0:3] = x + sigma * N(0, 1) draws of channel ch's stream (x itself at sigma 0: no
    draw)."""
    s = SP.sigma[ch]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[ch])
        v[0] = x0 + s * n0
        v[1] = x1 + s * n1
        v[2] = x2 + s * n2
    else:
        v[0] = x0
        v[1] = x1
        v[2] = x2


@njit
def sense_imu(SN, SP, RNG, w0, w1, w2, a0, a1, a2):
    """Gyro = omega + noise, accel = specific force + noise (FRD) into the SENSED row SN."""
    _noisy3(SN.gyro_frd_rad_s, SP, RNG, CH_GYRO, w0, w1, w2)
    _noisy3(SN.accel_frd_m_s2, SP, RNG, CH_ACCEL, a0, a1, a2)


@njit
def sense_wrench(SN, SP, RNG, BUF, f0, f1, f2, t_us):
    """One tool force/torque sample (R^T f_e = (f0, f1, f2) FRD N + bias + noise; torque noise)
    stamped t_us into the delay ring BUF (a RING table; its indices in SN); SN gets the newest
    sample at least SP.force_delay_us old (the oldest held until one is), with its own time
    stamp. The ring drops its oldest sample when full."""
    f0 = f0 + SP.force_bias_n[0]
    f1 = f1 + SP.force_bias_n[1]
    f2 = f2 + SP.force_bias_n[2]
    s = SP.sigma[CH_FORCE]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[CH_FORCE])
        f0 = f0 + s * n0
        f1 = f1 + s * n1
        f2 = f2 + s * n2
    s = SP.sigma[CH_TORQUE]
    if s > 0.0:
        n0, n1, n2 = normal3(RNG[CH_TORQUE])
        g0 = s * n0
        g1 = s * n1
        g2 = s * n2
    else:
        g0 = g1 = g2 = 0.0
    delay = SP.force_delay_us
    if delay <= 0.0:
        SN.wrench_t_us = t_us
        SN.force_frd_n[0] = f0
        SN.force_frd_n[1] = f1
        SN.force_frd_n[2] = f2
        SN.torque_frd_nm[0] = g0
        SN.torque_frd_nm[1] = g1
        SN.torque_frd_nm[2] = g2
        return
    cap = len(BUF)
    head = SN.ring_head
    cnt = SN.ring_count
    if cnt == cap:
        head = (head + 1) % cap
        cnt -= 1
    b = BUF[(head + cnt) % cap]
    b.t_us = t_us
    b.force_frd_n[0] = f0
    b.force_frd_n[1] = f1
    b.force_frd_n[2] = f2
    b.torque_frd_nm[0] = g0
    b.torque_frd_nm[1] = g1
    b.torque_frd_nm[2] = g2
    cnt += 1
    cutoff = t_us - delay
    while cnt > 1 and BUF[(head + 1) % cap].t_us <= cutoff:
        head = (head + 1) % cap
        cnt -= 1
    SN.ring_head = head
    SN.ring_count = cnt
    b = BUF[head]
    SN.wrench_t_us = b.t_us
    for i in range(3):
        SN.force_frd_n[i] = b.force_frd_n[i]
        SN.torque_frd_nm[i] = b.torque_frd_nm[i]


@njit
def sense_estimate(SN, SP, RNG, p0, p1, p2, v0, v1, v2, qw, qx, qy, qz, w0, w1, w2):
    """The state estimate into the SENSED row SN: truth + noise; the attitude noise a small body
    rotation (rotation vector with i.i.d. N(0, sigma) components), q (x) dq renormalised."""
    _noisy3(SN.est_pos_ned_m, SP, RNG, CH_POS, p0, p1, p2)
    _noisy3(SN.est_vel_ned_m_s, SP, RNG, CH_VEL, v0, v1, v2)
    q = SN.est_quat
    q[0] = qw
    q[1] = qx
    q[2] = qy
    q[3] = qz
    s = SP.sigma[CH_ATT]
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
            q[0] = rw * inv
            q[1] = rx * inv
            q[2] = ry * inv
            q[3] = rz * inv
    _noisy3(SN.est_rate_frd_rad_s, SP, RNG, CH_RATE, w0, w1, w2)


# ---- the entries Python calls (sitl_plant.sensors): the same on the tables' rows

@njit
def imu(SNT, SPT, RNG, w0, w1, w2, a0, a1, a2):
    """`sense_imu` on the rows of the SENSED and SENSOR_PARAMS tables."""
    sense_imu(SNT[0], SPT[0], RNG, w0, w1, w2, a0, a1, a2)


@njit
def wrench_sensor(SNT, SPT, RNG, BUF, f0, f1, f2, t_us):
    """`sense_wrench` on the rows of the SENSED and SENSOR_PARAMS tables."""
    sense_wrench(SNT[0], SPT[0], RNG, BUF, f0, f1, f2, t_us)


@njit
def estimate(SNT, SPT, RNG, p0, p1, p2, v0, v1, v2, qw, qx, qy, qz, w0, w1, w2):
    """`sense_estimate` on the rows of the SENSED and SENSOR_PARAMS tables."""
    sense_estimate(SNT[0], SPT[0], RNG, p0, p1, p2, v0, v1, v2, qw, qx, qy, qz, w0, w1, w2)
