"""An ideal plant for the offboard tests: rigid body + tool + compliant surface + a fake autopilot.

Not the project's SITL plant (tests of `offboard/` must not depend on `sitl_plant/`): a small,
independent model that honours the same rate contract. Each control period the commanded body
rate is ramped linearly from the previous setpoint to the new one; with rate_mode = "perfect" the
body follows it exactly (omega = omega_d, omegadot = (sp_k - sp_{k-1}) / T: the "perfect rate
tracking" of the tests), with rate_mode = "beta" it follows the corrected (18) closed loop
omegadot = omegadot_ff - beta (omega - omega_d). Translation: m xddot = -lam R e3 + m g e3 + f_e
(+ the ground). Contact: f_h = max(0, -K h - c hdot) along n, regularised Coulomb friction mu.
The fake autopilot arms after 1 s, enters OFFBOARD after a 1 s stream, holds / lands with the
free-flight controller and disarms once landed. RK4, physics_rate_hz substeps. Plain floats.
"""

from __future__ import annotations

import math
import random

from aerotool.mission.model import G_M_S2
from aerotool.mission.surfaces import make_surface
from aerotool.offboard import control as C
from aerotool.offboard.core import Sample


def _qmul_omega(q, w):
    """qdot = 0.5 q (x) (0, w)."""
    a, b, c, d = q
    x, y, z = w
    return (0.5 * (-b * x - c * y - d * z), 0.5 * (a * x + c * z - d * y),
            0.5 * (a * y - b * z + d * x), 0.5 * (a * z + b * y - c * x))


class IdealPlant:
    def __init__(self, mission, *, rate_mode="perfect", beta=40.0, start="ground",
                 position=(0.0, 0.0, 0.0), yaw=0.0, force_noise_n=0.0, seed=1,
                 stiffness_n_m=None, damping_n_s_m=None, friction=None):
        self.mission = mission
        self.m = mission.vehicle.mass_kg
        self.g = G_M_S2
        self.d = tuple(mission.tool.tip_offset_frd_m)
        self.surface = make_surface(mission.surface)
        sf = mission.surface
        self.K = sf.stiffness_n_m if stiffness_n_m is None else stiffness_n_m
        self.cd = sf.damping_n_s_m if damping_n_s_m is None else damping_n_s_m
        self.mu = sf.friction_coefficient if friction is None else friction
        self.v_stick = sf.stick_velocity_m_s
        self.gear = mission.vehicle.landing_gear_height_m
        self.lam_max = mission.vehicle.max_thrust_n
        self.kdv = mission.vehicle.drag_n_s_m     # linear drag -kdv v (the plant's, SIH's model)
        self.T_us = 1_000_000 // mission.plant.control_rate_hz
        self.T = self.T_us * 1e-6
        self.n_sub = mission.plant.physics_rate_hz // mission.plant.control_rate_hz
        self.rate_mode = rate_mode
        self.beta = beta
        self.rng = random.Random(seed)
        self.force_noise = force_noise_n
        z = -self.gear if start == "ground" else position[2]
        self.x = (position[0], position[1], z)
        self.v = (0.0, 0.0, 0.0)
        self.q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        self.w = (0.0, 0.0, 0.0)
        self.t_us = 0
        self.sp_prev = (0.0, 0.0, 0.0)
        self.sp = (0.0, 0.0, 0.0)
        self.lam = 0.0
        self.armed = start != "ground"
        self.mode = "POSCTL" if start == "ground" else "HOLD"
        self.hold_target = self.x
        self.stream_since = None
        self.fe = (0.0, 0.0, 0.0)
        self.wrench_ok = True         # tests switch the force stream off
        self.wrench_time_us = None
        self.max_pen = 0.0

    # ------------------------------------------------------------------ telemetry
    def landed(self):
        return self.x[2] + self.gear > -0.01 and abs(self.v[2]) < 0.2

    def sample(self) -> Sample:
        R = C.quat_to_rot(self.q)
        f = C.mat_t_vec(R, self.fe)
        if self.force_noise:
            f = tuple(c + self.rng.gauss(0.0, self.force_noise) for c in f)
        if self.wrench_ok:
            self.wrench_time_us = self.t_us
        return Sample(self.t_us, self.x, self.v, self.q, self.w, self.wrench_time_us, f,
                      (0.0, 0.0, 0.0), self.armed, self.mode, self.landed())

    # ------------------------------------------------------------------ the autopilot
    def apply(self, out):
        t = self.t_us
        if self.stream_since is None:
            self.stream_since = t
        for r in out.requests:
            if r == "arm" and t >= 1_000_000:
                self.armed = True
            elif r == "offboard" and t - self.stream_since >= 1_000_000:
                self.mode = "OFFBOARD"
            elif r == "hold":
                self.mode = "HOLD"
                self.hold_target = self.x
            elif r == "land":
                self.mode = "LAND"
                self.hold_target = self.x
            elif r == "disarm":
                self.armed = False
        if not self.armed:
            new_sp, lam = (0.0, 0.0, 0.0), 0.0
        elif self.mode == "OFFBOARD":
            new_sp, lam = out.rates_sp_frd_rad_s, out.thrust_norm * self.lam_max
        else:
            tgt = self.hold_target
            vz = 0.0
            if self.mode == "LAND":
                tgt = (tgt[0], tgt[1], min(self.x[2] + 0.3, 0.5))
                vz = 0.7
            R = C.quat_to_rot(self.q)
            new_sp, lam = C.free_flight(self.x, self.v, R, tgt, (0.0, 0.0, vz), (0.0, 0.0, 0.0),
                                        0.0, self.m, self.g, 4.0, 3.0, 6.0)
            if self.mode == "LAND" and self.landed():
                self.armed = False
        self.sp_prev = self.sp
        self.sp = tuple(new_sp)
        self.lam = min(max(lam, 0.0), self.lam_max)

    # ------------------------------------------------------------------ physics
    def _omega_ref(self, tau):
        a, b = self.sp_prev, self.sp
        s = tau / self.T
        return (a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, a[2] + (b[2] - a[2]) * s)

    def _deriv(self, tau, x, v, q, w):
        R = C.quat_to_rot(q)
        wr = self._omega_ref(tau)
        wff = tuple((b - a) / self.T for a, b in zip(self.sp_prev, self.sp))
        if self.rate_mode == "perfect":
            w = wr
            wdot = wff
        else:
            wdot = tuple(f - self.beta * (a - r) for f, a, r in zip(wff, w, wr))
        y, yd = C.tip_state(x, v, R, w, self.d)
        h, n0, n1, n2 = self.surface.h_n(*y)
        fe = (0.0, 0.0, 0.0)
        if h < 0.0:
            vn = n0 * yd[0] + n1 * yd[1] + n2 * yd[2]
            fn = max(0.0, -self.K * h - self.cd * vn)
            vt = (yd[0] - n0 * vn, yd[1] - n1 * vn, yd[2] - n2 * vn)
            sp = math.sqrt(vt[0] ** 2 + vt[1] ** 2 + vt[2] ** 2)
            k = self.mu * fn / max(sp, self.v_stick)
            fe = (fn * n0 - k * vt[0], fn * n1 - k * vt[1], fn * n2 - k * vt[2])
        self._fe_stage = fe
        fg = [0.0, 0.0, 0.0]
        pz = x[2] + self.gear
        if pz > 0.0:
            fz = -(4 * 3000.0 * pz + 4 * 60.0 * v[2])
            if fz < 0.0:
                fg[2] = fz
                sp = math.hypot(v[0], v[1])
                k = 0.8 * -fz / max(sp, 0.05)
                fg[0], fg[1] = -k * v[0], -k * v[1]
        lam = self.lam
        m = self.m
        a = tuple((-lam * R[i * 3 + 2] + fe[i] + fg[i] - self.kdv * v[i]) / m for i in range(3))
        a = (a[0], a[1], a[2] + self.g)
        return v, a, _qmul_omega(q, w), wdot

    def advance(self):
        h = self.T / self.n_sub
        x, v, q, w = self.x, self.v, self.q, self.w
        for i in range(self.n_sub):
            tau = i * h

            def add(s, k, c):
                return tuple(a + c * b for a, b in zip(s, k))
            k1 = self._deriv(tau, x, v, q, w)
            s2 = (add(x, k1[0], h / 2), add(v, k1[1], h / 2), add(q, k1[2], h / 2),
                  add(w, k1[3], h / 2))
            k2 = self._deriv(tau + h / 2, *s2)
            s3 = (add(x, k2[0], h / 2), add(v, k2[1], h / 2), add(q, k2[2], h / 2),
                  add(w, k2[3], h / 2))
            k3 = self._deriv(tau + h / 2, *s3)
            s4 = (add(x, k3[0], h), add(v, k3[1], h), add(q, k3[2], h), add(w, k3[3], h))
            k4 = self._deriv(tau + h, *s4)

            def comb(s, j):
                return tuple(a + h / 6 * (b + 2 * c + 2 * d + e)
                             for a, b, c, d, e in zip(s, k1[j], k2[j], k3[j], k4[j]))
            x, v, q, w = comb(x, 0), comb(v, 1), comb(q, 2), comb(w, 3)
            qn = math.sqrt(sum(c * c for c in q))
            q = tuple(c / qn for c in q)
        self.x, self.v, self.q = x, v, q
        self.w = self.sp if self.rate_mode == "perfect" else w
        self.t_us += self.T_us
        # the contact force at the new state (what the sensor reports)
        self._deriv(self.T, self.x, self.v, self.q, self.w)
        self.fe = self._fe_stage
        R = C.quat_to_rot(self.q)
        y, _ = C.tip_state(self.x, self.v, R, self.w, self.d)
        hh = self.surface.h_n(*y)[0]
        self.max_pen = max(self.max_pen, -hh)


def fly(core, plant, t_end_s, *, on_step=None, stop_when_done=True):
    """Run core and plant in lockstep; returns the list of Outputs."""
    outs = []
    while plant.t_us * 1e-6 < t_end_s:
        s = plant.sample()
        o = core.step(s)
        outs.append(o)
        if on_step is not None:
            on_step(s, o, plant)
        if o.done and stop_when_done and (o.outcome != "completed" or not plant.armed):
            break
        plant.apply(o)
        plant.advance()
    return outs
