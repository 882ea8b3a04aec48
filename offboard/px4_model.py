"""The offboard's model of a stock PX4 below it: rate-loop inversion and thrust mapping.

The paper's laws produce a wanted angular acceleration omegadot_d and a collective thrust lambda
(THEORY 4, 9). Stock PX4 takes a body-rate setpoint, held until the next one, into its rate PID
(normalised torque K P e + I - K D omegadot_f + FF omega_sp), control allocation and motors, and
knows nothing of the tool. docs/px4_control.md derives what this module does about it:

- the rate loop of THEORY 9 moves into the offboard: wanted omegadot
  a = omegadot_d + beta (omega_d - omega) + beta_i int(omega_d - omega);
- the torque that gives it, tau = J a + omega x J omega - tau_c, with the contact torque
  tau_c = d x f + tau_tip measured by the tool's force/torque sensor (body FRD);
- the rate setpoint that makes PX4's PID output that torque over the coming period, inverting
  K P (omega_sp - omega_mid) + I - K D a + FF omega_sp = tau / tau_unit, with PX4's integrator I
  replicated here (the same update, the same limit) and omega_mid the rate half a period ahead;
- the normalised thrust for lambda through the thrust curve that makes MPC_THR_HOVER hover.

Pure: no I/O. Frames body FRD; units SI; normalised torque and thrust as PX4's.
"""

from __future__ import annotations

import math

__all__ = ["RateInversion", "thrust_mapping_factor", "thrust_norm"]

I_FACTOR_RATE_RAD_S = math.radians(400.0)   # PX4 RateControl::updateIntegral


def thrust_mapping_factor(hover_thrust_norm: float, hover_fraction: float) -> float:
    """The factor a of the curve c(u) = a u^2 + (1 - a) u (lambda = lambda_max c(u)) through the
    hover point c(MPC_THR_HOVER) = m g / lambda_max; 0 (linear) when the two agree."""
    u = hover_thrust_norm
    if abs(u * u - u) < 1e-9:
        return 0.0
    a = (hover_fraction - u) / (u * u - u)
    return max(-1.0, min(1.0, a))


def thrust_norm(lam_n: float, lam_max_n: float, a: float) -> float:
    """Normalised thrust u in [0, 1] with lambda_max (a u^2 + (1 - a) u) = lambda."""
    c = max(0.0, min(1.0, lam_n / lam_max_n))
    if abs(a) < 1e-9:
        return c
    b = 1.0 - a
    disc = b * b + 4.0 * a * c
    u = (-b + math.sqrt(max(disc, 0.0))) / (2.0 * a)
    return max(0.0, min(1.0, u))


class RateInversion:
    """The rate setpoint for a wanted angular acceleration through PX4's rate PID (per axis).

    gains: per axis (K P, K I, K D, FF, integrator limit) as PX4 builds them; tau_unit_nm: body
    torque of one unit of normalised torque; inertia: J diagonal kg m^2; period_s: the time the
    setpoint is held (the telemetry period)."""

    def __init__(self, kp, ki, kd, kff, int_lim, tau_unit_nm, inertia, beta_1_s, beta_i_1_s2,
                 period_s):
        self.kp, self.ki, self.kd, self.kff, self.lim = kp, ki, kd, kff, int_lim
        self.tau_unit = tau_unit_nm
        self.J = inertia
        self.beta, self.beta_i = beta_1_s, beta_i_1_s2
        self.T = period_s
        self.reset()

    @classmethod
    def from_mission(cls, mission, period_s: float):
        """From the mission's [px4] (what the autopilot runs), [vehicle] and [controller]."""
        from mission import airframe
        p, c = mission.px4, mission.controller
        axes = (("ROLLRATE", "RR"), ("PITCHRATE", "PR"), ("YAWRATE", "YR"))
        g = lambda name: getattr(p, name)
        kp = tuple(g(f"MC_{a}_K") * g(f"MC_{a}_P") for a, _ in axes)
        ki = tuple(g(f"MC_{a}_K") * g(f"MC_{a}_I") for a, _ in axes)
        kd = tuple(g(f"MC_{a}_K") * g(f"MC_{a}_D") for a, _ in axes)
        kff = tuple(g(f"MC_{a}_FF") for a, _ in axes)
        lim = tuple(g(f"MC_{b}_INT_LIM") for _, b in axes)
        tau_unit = airframe.torque_per_unit_nm(mission.vehicle)[:3]
        return cls(kp, ki, kd, kff, lim, tau_unit, mission.vehicle.inertia_kg_m2,
                   c.rate_beta_1_s, c.rate_integral_1_s2, period_s)

    def reset(self):
        self.integ = [0.0, 0.0, 0.0]       # the replica of PX4's rate integrator
        self.e_int = [0.0, 0.0, 0.0]       # int (omega_d - omega) dt

    def step(self, wdot_d, omega_d, omega, tau_c, dt_s):
        """Rate setpoint (FRD rad/s) for this period; wdot_d, omega_d, omega, tau_c (N m) FRD."""
        J = self.J
        jw = (J[0] * omega[0], J[1] * omega[1], J[2] * omega[2])
        gyro = (omega[1] * jw[2] - omega[2] * jw[1], omega[2] * jw[0] - omega[0] * jw[2],
                omega[0] * jw[1] - omega[1] * jw[0])
        sp = [0.0, 0.0, 0.0]
        acc = [0.0, 0.0, 0.0]
        tau = [0.0, 0.0, 0.0]
        for k in range(3):
            e = omega_d[k] - omega[k]
            self.e_int[k] += e * dt_s
            acc[k] = a = wdot_d[k] + self.beta * e + self.beta_i * self.e_int[k]
            tau[k] = (J[k] * a + gyro[k] - tau_c[k]) / self.tau_unit[k]
        for k in range(3):
            a, tau_n = acc[k], tau[k]
            w_mid = omega[k] + 0.5 * a * self.T
            s = (tau_n - self.integ[k] + self.kd[k] * a + self.kp[k] * w_mid) / \
                (self.kp[k] + self.kff[k])
            sp[k] = s
            ep = s - w_mid
            f = ep / I_FACTOR_RATE_RAD_S
            f = max(0.0, 1.0 - f * f)
            self.integ[k] = max(-self.lim[k], min(self.lim[k],
                                                   self.integ[k] + f * self.ki[k] * ep * self.T))
        return sp[0], sp[1], sp[2]
