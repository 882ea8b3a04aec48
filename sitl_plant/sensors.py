"""Seeded sensor models of the plant: IMU, state estimate, tool force/torque sensor.

Pure core: reads a `physics.Physics` state, returns plain tuples. Deterministic: every sensor
channel has its own `random.Random` stream, seeded from (seed, channel name) through Python's
SHA-512 string seeding (independent of PYTHONHASHSEED and of the other channels), so changing one
sensor's noise, or how often it is sampled, never changes another sensor's numbers. A channel with
zero noise draws nothing and returns the truth exactly. Noise values are per-sample standard
deviations from the mission's [sensors] section; Gaussian draws are an inline Box-Muller on the
channel's `random()` (three normals from four uniforms per 3-vector: about half the cost of
three `Random.gauss` calls, which matters at 1 kHz).

Frames: world NED, body FRD, quaternion (w, x, y, z) body -> NED.
"""

from __future__ import annotations

import math
import random
from collections import deque

__all__ = ["Sensors", "CHANNELS"]

CHANNELS = ("gyro", "accel", "position", "velocity", "attitude", "rate", "force", "torque")
"""Names of the independent random streams."""


def _stream(seed: int, name: str) -> random.Random:
    return random.Random(f"aerotool-sensors:{seed}:{name}")


def _normal3(rng: random.Random):
    """A function returning three independent N(0, 1) draws from `rng` (Box-Muller on two pairs,
    the fourth value discarded: four uniforms per call, no state besides the stream)."""
    rnd = rng.random
    log = math.log
    sqrt = math.sqrt
    cos = math.cos
    sin = math.sin
    two_pi = 2.0 * math.pi

    def normal3():
        a = sqrt(-2.0 * log(1.0 - rnd()))
        t = two_pi * rnd()
        b = sqrt(-2.0 * log(1.0 - rnd()))
        return a * cos(t), a * sin(t), b * cos(two_pi * rnd())

    return normal3


class Sensors:
    """The plant's sensors. `seed` defaults to mission.sensors.seed.

    imu(phys) -> (gyro_frd_rad_s, accel_frd_m_s2)
        omega + noise; specific force R^T (xddot - g e3) + noise (at rest on the ground it is
        about (0, 0, -g)).
    estimate(phys) -> (pos_ned_m, vel_ned_m_s, quat_wxyz, rates_frd_rad_s)
        truth plus the configured noise; the attitude noise is a small random body-frame
        rotation (rotation vector with i.i.d. N(0, attitude_noise_rad) components), q (x) dq,
        renormalised.
    wrench(phys, t_us) -> (sample_time_us, force_frd_n, torque_frd_nm)
        the tool force/torque sensor in the sensor frame (body FRD): R^T f_e + force_bias_n +
        noise, where f_e is the force of the ENVIRONMENT on the tool (THEORY.md 3.4: pushing into
        a surface gives n . (R force) > 0); torque about the tip, zero for the point contact, +
        noise. Call it every physics step: each call takes one sample stamped t_us (simulated time
        in microseconds) into a ring buffer and returns the newest sample at least force_delay_s
        old, with that sample's own time stamp. Until the first such sample exists (the first
        force_delay_s of a run) it returns the oldest sample held, honestly stamped.
    """

    def __init__(self, mission, seed: int | None = None):
        s = mission.sensors
        self.seed = int(s.seed if seed is None else seed)
        self.gyro_noise_rad_s = float(s.gyro_noise_rad_s)
        self.accel_noise_m_s2 = float(s.accel_noise_m_s2)
        self.position_noise_m = float(s.position_noise_m)
        self.velocity_noise_m_s = float(s.velocity_noise_m_s)
        self.attitude_noise_rad = float(s.attitude_noise_rad)
        self.rate_noise_rad_s = float(s.rate_noise_rad_s)
        self.force_noise_n = float(s.force_noise_n)
        self.torque_noise_nm = float(s.torque_noise_nm)
        self.force_bias_n = tuple(float(c) for c in s.force_bias_n)
        self.force_delay_us = int(round(float(s.force_delay_s) * 1e6))
        self._rng = {name: _stream(self.seed, name) for name in CHANNELS}
        self._n3 = {name: _normal3(r) for name, r in self._rng.items()}
        for name in CHANNELS:
            setattr(self, "_n3_" + name, self._n3[name])
        self._buf = deque()

    def reset(self) -> None:
        """Forget the force sensor's buffered samples (the random streams continue)."""
        self._buf.clear()

    # ------------------------------------------------------------------ IMU
    def imu(self, phys):
        w0, w1, w2 = phys.omega
        a0, a1, a2 = phys.specific_force_frd_m_s2
        sg = self.gyro_noise_rad_s
        if sg > 0.0:
            n0, n1, n2 = self._n3_gyro()
            gyro = (w0 + sg * n0, w1 + sg * n1, w2 + sg * n2)
        else:
            gyro = (w0, w1, w2)
        sa = self.accel_noise_m_s2
        if sa > 0.0:
            n0, n1, n2 = self._n3_accel()
            accel = (a0 + sa * n0, a1 + sa * n1, a2 + sa * n2)
        else:
            accel = (a0, a1, a2)
        return gyro, accel

    # ------------------------------------------------------------------ state estimate
    def estimate(self, phys):
        p0, p1, p2 = phys.pos
        v0, v1, v2 = phys.vel
        qw, qx, qy, qz = phys.quat
        w0, w1, w2 = phys.omega
        s = self.position_noise_m
        if s > 0.0:
            n0, n1, n2 = self._n3_position()
            pos = (p0 + s * n0, p1 + s * n1, p2 + s * n2)
        else:
            pos = (p0, p1, p2)
        s = self.velocity_noise_m_s
        if s > 0.0:
            n0, n1, n2 = self._n3_velocity()
            vel = (v0 + s * n0, v1 + s * n1, v2 + s * n2)
        else:
            vel = (v0, v1, v2)
        s = self.attitude_noise_rad
        if s > 0.0:
            n0, n1, n2 = self._n3_attitude()
            e0, e1, e2 = s * n0, s * n1, s * n2
            ang = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if ang > 0.0:
                k = math.sin(0.5 * ang) / ang
                dw, dx, dy, dz = math.cos(0.5 * ang), e0 * k, e1 * k, e2 * k
                # q (x) dq: a rotation about the body axes
                rw = qw * dw - qx * dx - qy * dy - qz * dz
                rx = qw * dx + qx * dw + qy * dz - qz * dy
                ry = qw * dy - qx * dz + qy * dw + qz * dx
                rz = qw * dz + qx * dy - qy * dx + qz * dw
                inv = 1.0 / math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
                quat = (rw * inv, rx * inv, ry * inv, rz * inv)
            else:
                quat = (qw, qx, qy, qz)
        else:
            quat = (qw, qx, qy, qz)
        s = self.rate_noise_rad_s
        if s > 0.0:
            n0, n1, n2 = self._n3_rate()
            rates = (w0 + s * n0, w1 + s * n1, w2 + s * n2)
        else:
            rates = (w0, w1, w2)
        return pos, vel, quat, rates

    # ------------------------------------------------------------------ force/torque sensor
    def wrench(self, phys, t_us: int):
        f0, f1, f2 = phys.contact_force_frd_n        # R^T f_e (sensor frame = body FRD)
        b0, b1, b2 = self.force_bias_n
        f0 += b0
        f1 += b1
        f2 += b2
        s = self.force_noise_n
        if s > 0.0:
            n0, n1, n2 = self._n3_force()
            force = (f0 + s * n0, f1 + s * n1, f2 + s * n2)
        else:
            force = (f0, f1, f2)
        s = self.torque_noise_nm
        if s > 0.0:
            n0, n1, n2 = self._n3_torque()
            torque = (s * n0, s * n1, s * n2)
        else:
            torque = (0.0, 0.0, 0.0)
        sample = (int(t_us), force, torque)
        delay = self.force_delay_us
        if delay <= 0:
            return sample
        buf = self._buf
        buf.append(sample)
        cutoff = sample[0] - delay
        while len(buf) > 1 and buf[1][0] <= cutoff:
            buf.popleft()
        return buf[0]
