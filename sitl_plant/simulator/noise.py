"""Seeded noise and bias models of the sensors the plant sends PX4 (pure; no clock, no I/O).

Each channel has its own random.Random stream seeded from (seed, channel name) by Python's
SHA-512 string seeding, as sitl_plant.sensors does: one channel's draws never move another's.
White noise: N(0, sigma) per sample and axis. Bias random walk: b <- b + walk sqrt(dt) N(0, 1)
per sample and axis, starting at 0, added to the sample. With `[simulator] noise = false` every
method returns the truth exactly and draws nothing. Values from `[simulator]` (mission.model).
"""

from __future__ import annotations

import math
import random

__all__ = ["CHANNELS", "SensorNoise"]

CHANNELS = ("gyro", "gyro_bias", "accel", "accel_bias", "mag", "baro", "gps_position",
            "gps_velocity", "mocap_position", "mocap_attitude")


def _stream(seed: int, name: str) -> random.Random:
    return random.Random(f"aerotool-simulator:{seed}:{name}")


class SensorNoise:
    """The noise of one plant's simulated sensors; `cfg` is mission.simulator."""

    def __init__(self, cfg, seed: int):
        self.on = bool(cfg.noise)
        self.cfg = cfg
        self.rng = {name: _stream(int(seed), name) for name in CHANNELS}
        self.gyro_bias = [0.0, 0.0, 0.0]
        self.accel_bias = [0.0, 0.0, 0.0]

    def _white3(self, name: str, x, sigma: float):
        if sigma <= 0.0:
            return tuple(float(c) for c in x)
        g = self.rng[name].gauss
        return tuple(float(c) + sigma * g(0.0, 1.0) for c in x)

    def _walk(self, name: str, bias: list, walk: float, dt_s: float) -> None:
        if walk <= 0.0:
            return
        s = walk * math.sqrt(dt_s)
        g = self.rng[name].gauss
        for k in range(3):
            bias[k] += s * g(0.0, 1.0)

    def gyro(self, rates_frd_rad_s, dt_s: float):
        """A gyroscope sample, rad/s: truth + bias + white noise (the bias walks dt_s first)."""
        if not self.on:
            return tuple(float(c) for c in rates_frd_rad_s)
        c = self.cfg
        self._walk("gyro_bias", self.gyro_bias, c.gyro_bias_walk_rad_s, dt_s)
        w = self._white3("gyro", rates_frd_rad_s, c.gyro_noise_rad_s)
        b = self.gyro_bias
        return (w[0] + b[0], w[1] + b[1], w[2] + b[2])

    def accel(self, specific_force_frd_m_s2, dt_s: float):
        """An accelerometer sample, m/s^2: truth + bias + white noise."""
        if not self.on:
            return tuple(float(c) for c in specific_force_frd_m_s2)
        c = self.cfg
        self._walk("accel_bias", self.accel_bias, c.accel_bias_walk_m_s2, dt_s)
        a = self._white3("accel", specific_force_frd_m_s2, c.accel_noise_m_s2)
        b = self.accel_bias
        return (a[0] + b[0], a[1] + b[1], a[2] + b[2])

    def mag(self, field_frd_gauss):
        """A magnetometer sample, gauss: truth + white noise."""
        if not self.on:
            return tuple(float(c) for c in field_frd_gauss)
        return self._white3("mag", field_frd_gauss, self.cfg.mag_noise_gauss)

    def baro(self, pressure_pa: float) -> float:
        """A barometer sample, Pa: truth + white noise."""
        if not self.on or self.cfg.baro_noise_pa <= 0.0:
            return float(pressure_pa)
        return float(pressure_pa) + self.cfg.baro_noise_pa * self.rng["baro"].gauss(0.0, 1.0)

    def gps(self, pos_ned_m, vel_ned_m_s):
        """A GPS fix in the local frame: (position NED m, velocity NED m/s) + white noise
        (gps_position_noise_m north / east, gps_altitude_noise_m down, gps_velocity_noise_m_s)."""
        if not self.on:
            return tuple(float(c) for c in pos_ned_m), tuple(float(c) for c in vel_ned_m_s)
        c = self.cfg
        g = self.rng["gps_position"].gauss
        p = (pos_ned_m[0] + c.gps_position_noise_m * g(0.0, 1.0),
             pos_ned_m[1] + c.gps_position_noise_m * g(0.0, 1.0),
             pos_ned_m[2] + c.gps_altitude_noise_m * g(0.0, 1.0))
        v = self._white3("gps_velocity", vel_ned_m_s, c.gps_velocity_noise_m_s)
        return p, v

    def mocap(self, pos_ned_m, quat_wxyz):
        """A motion-capture pose: (position NED m + white noise, attitude quaternion body FRD ->
        NED rotated by a small random rotation of mocap_attitude_noise_rad per axis)."""
        if not self.on:
            return tuple(float(c) for c in pos_ned_m), tuple(float(c) for c in quat_wxyz)
        c = self.cfg
        p = self._white3("mocap_position", pos_ned_m, c.mocap_position_noise_m)
        if c.mocap_attitude_noise_rad <= 0.0:
            return p, tuple(float(v) for v in quat_wxyz)
        g = self.rng["mocap_attitude"].gauss
        s = c.mocap_attitude_noise_rad
        e = (0.5 * s * g(0.0, 1.0), 0.5 * s * g(0.0, 1.0), 0.5 * s * g(0.0, 1.0))
        w0, x0, y0, z0 = (float(v) for v in quat_wxyz)
        w1, x1, y1, z1 = 1.0, e[0], e[1], e[2]          # q * dq (body-frame perturbation)
        q = (w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
             w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
             w0 * y1 - x0 * z1 + y0 * w1 + z0 * x1,
             w0 * z1 + x0 * y1 - y0 * x1 + z0 * w1)
        n = math.sqrt(sum(v * v for v in q))
        return p, tuple(v / n for v in q)
