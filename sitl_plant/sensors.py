"""Seeded sensor models of the plant: IMU, state estimate, tool force/torque sensor.

Pure core: reads a `physics.Physics` state (or anything with its attributes), returns plain
tuples; `Sensors` is the named view over the kernels' arrays (`imu`, `wrench_sensor`,
`estimate`). Per-channel seeding and the noise draws: docs/DEVNOTES.md "Sensors". NED / FRD.
"""

from __future__ import annotations

import random

import numpy as np

from . import kernels as K
from .kernels import CHANNELS

__all__ = ["Sensors", "CHANNELS"]


def _stream(seed: int, name: str) -> random.Random:
    return random.Random(f"aerotool-sensors:{seed}:{name}")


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
        noise, where f_e is the force of the ENVIRONMENT on the tool (docs/THEORY.md 3.4: pushing into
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
        self.SP = SP = np.zeros(K.SP_SIZE)
        SP[K.SP_SIGMA:K.SP_SIGMA + len(CHANNELS)] = (
            self.gyro_noise_rad_s, self.accel_noise_m_s2, self.position_noise_m,
            self.velocity_noise_m_s, self.attitude_noise_rad, self.rate_noise_rad_s,
            self.force_noise_n, self.torque_noise_nm)
        SP[K.SP_BIAS:K.SP_BIAS + 3] = self.force_bias_n
        SP[K.SP_DELAY] = self.force_delay_us
        self.SN = np.zeros(K.SN_SIZE)
        self.SN[K.SN_EQUAT] = 1.0
        self.RNG = np.zeros((len(CHANNELS), 625), dtype=np.uint32)
        for k, name in enumerate(CHANNELS):
            self.RNG[k, :] = _stream(self.seed, name).getstate()[1]
        # the delay ring: the samples of one delay at the physics rate, with room to spare
        held = self.force_delay_us * mission.plant.physics_rate_hz // 1_000_000
        self.BUF = np.zeros((2 * held + 8, K.BUF_SIZE))
        self.BI = np.zeros(2, dtype=np.int64)

    def reset(self) -> None:
        """Forget the force sensor's buffered samples (the random streams continue)."""
        self.BI[:] = 0

    def stream(self, name: str) -> random.Random:
        """A random.Random in the state the channel `name` has now (a copy, for tests)."""
        r = random.Random()
        r.setstate((3, tuple(int(x) for x in self.RNG[CHANNELS.index(name)]), None))
        return r

    # ------------------------------------------------------------------ IMU
    def imu(self, phys):
        w0, w1, w2 = phys.omega
        a0, a1, a2 = phys.specific_force_frd_m_s2
        K.imu(self.SN, self.SP, self.RNG, float(w0), float(w1), float(w2), float(a0), float(a1),
              float(a2))
        v = self.SN.tolist()
        return (tuple(v[K.SN_GYRO:K.SN_GYRO + 3]), tuple(v[K.SN_ACCEL:K.SN_ACCEL + 3]))

    # ------------------------------------------------------------------ state estimate
    def estimate(self, phys):
        p0, p1, p2 = phys.pos
        v0, v1, v2 = phys.vel
        qw, qx, qy, qz = phys.quat
        w0, w1, w2 = phys.omega
        K.estimate(self.SN, self.SP, self.RNG, float(p0), float(p1), float(p2), float(v0),
                   float(v1), float(v2), float(qw), float(qx), float(qy), float(qz), float(w0),
                   float(w1), float(w2))
        return self.latest_estimate()

    def latest_estimate(self):
        """The last `estimate` (pos, vel, quat, rates) without drawing again."""
        v = self.SN.tolist()
        return (tuple(v[K.SN_EPOS:K.SN_EPOS + 3]), tuple(v[K.SN_EVEL:K.SN_EVEL + 3]),
                tuple(v[K.SN_EQUAT:K.SN_EQUAT + 4]), tuple(v[K.SN_ERATE:K.SN_ERATE + 3]))

    # ------------------------------------------------------------------ force/torque sensor
    def wrench(self, phys, t_us: int):
        f0, f1, f2 = phys.contact_force_frd_n        # R^T f_e (sensor frame = body FRD)
        K.wrench_sensor(self.SN, self.SP, self.RNG, self.BUF, self.BI, float(f0), float(f1),
                        float(f2), float(int(t_us)))
        return self.latest_wrench()

    def latest_wrench(self):
        """The last `wrench` sample (sample_time_us, force_frd_n, torque_frd_nm)."""
        v = self.SN.tolist()
        return (int(v[K.SN_WRENCH_T]), tuple(v[K.SN_FORCE:K.SN_FORCE + 3]),
                tuple(v[K.SN_TORQUE:K.SN_TORQUE + 3]))
