"""Seeded sensor models of the plant: IMU, state estimate, tool force/torque sensor.

Pure core: reads a `physics.Physics` state (or anything with its attributes), returns plain
tuples; `Sensors` is the named view over the kernels' arrays (`imu`, `wrench_sensor`,
`estimate`). Per-channel seeding and the noise draws: docs/DEVNOTES.md "Sensors". NED / FRD.
"""

from __future__ import annotations

import copy
import random

import numpy as np

from aerotool.mission import jit

from . import kernels as K
from .kernels import CHANNELS

__all__ = ["Sensors", "CHANNELS"]

_READ = tuple((K.SENSED.offset(f.name), f.n) for f in K.SENSED.fields[:9])
"""(float index, size) of SENSED's sample fields in a row seen as float64 (`readings`)."""
assert [f.name for f in K.SENSED.fields[:9]] == [
    "gyro_frd_rad_s", "accel_frd_m_s2", "wrench_t_us", "force_frd_n", "torque_frd_nm",
    "est_pos_ned_m", "est_vel_ned_m_s", "est_quat", "est_rate_frd_rad_s"]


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
        self._np = jit.ENABLED              # numpy record tables (compiled) or __slots__ rows
        self.SP = K.SENSOR_PARAMS.table(1, self._np)
        """The constants: a one-row table of sitl_plant.kernels.SENSOR_PARAMS."""
        sp = K.SENSOR_PARAMS.view(self.SP) if self._np else self.SP[0]
        sp.sigma[:] = (
            self.gyro_noise_rad_s, self.accel_noise_m_s2, self.position_noise_m,
            self.velocity_noise_m_s, self.attitude_noise_rad, self.rate_noise_rad_s,
            self.force_noise_n, self.torque_noise_nm)
        sp.force_bias_n[:] = self.force_bias_n
        sp.force_delay_us = float(self.force_delay_us)
        self.SN = K.SENSED.table(1, self._np)
        """The latest samples: a one-row table of sitl_plant.kernels.SENSED."""
        self._sn = sn = K.SENSED.view(self.SN) if self._np else self.SN[0]
        sn.est_quat[0] = 1.0
        self._snf = self.SN.view(np.float64) if self._np else None   # the row as floats
        self.RNG = np.zeros((len(CHANNELS), 625), dtype=np.uint32)
        for k, name in enumerate(CHANNELS):
            self.RNG[k, :] = _stream(self.seed, name).getstate()[1]
        # the delay ring: the samples of one delay at the physics rate, with room to spare
        held = self.force_delay_us * mission.plant.physics_rate_hz // 1_000_000
        self.BUF = K.RING.table(2 * held + 8, self._np)
        """The force/torque delay ring: a table of sitl_plant.kernels.RING rows."""

    def __deepcopy__(self, memo):
        """A copy with its own tables (the float view `_snf` made again over the copied SN)."""
        new = object.__new__(Sensors)
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            if k != "_snf":
                setattr(new, k, copy.deepcopy(v, memo))
        new._snf = new.SN.view(np.float64) if new._np else None
        return new

    def reset(self) -> None:
        """Forget the force sensor's buffered samples (the random streams continue)."""
        self._sn.ring_head = 0
        self._sn.ring_count = 0

    def readings(self):
        """The latest samples: (gyro_frd_rad_s, accel_frd_m_s2, wrench_t_us, force_frd_n,
        torque_frd_nm, est_pos_ned_m, est_vel_ned_m_s, est_quat, est_rate_frd_rad_s), tuples of
        floats (the time an int), in SENSED's order: one read of the row."""
        if self._np:
            v = self._snf.tolist()
            return tuple(int(v[o]) if n == 0 else tuple(v[o:o + n]) for o, n in _READ)
        sn = self._sn
        return (tuple([float(c) for c in sn.gyro_frd_rad_s]),
                tuple([float(c) for c in sn.accel_frd_m_s2]), int(sn.wrench_t_us),
                tuple([float(c) for c in sn.force_frd_n]),
                tuple([float(c) for c in sn.torque_frd_nm]),
                tuple([float(c) for c in sn.est_pos_ned_m]),
                tuple([float(c) for c in sn.est_vel_ned_m_s]),
                tuple([float(c) for c in sn.est_quat]),
                tuple([float(c) for c in sn.est_rate_frd_rad_s]))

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
        r = self.readings()
        return r[0], r[1]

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
        return self.readings()[5:9]

    # ------------------------------------------------------------------ force/torque sensor
    def wrench(self, phys, t_us: int):
        f0, f1, f2 = phys.contact_force_frd_n        # R^T f_e (sensor frame = body FRD)
        K.wrench_sensor(self.SN, self.SP, self.RNG, self.BUF, float(f0), float(f1), float(f2),
                        float(int(t_us)))
        return self.latest_wrench()

    def latest_wrench(self):
        """The last `wrench` sample (sample_time_us, force_frd_n, torque_frd_nm)."""
        return self.readings()[2:5]
