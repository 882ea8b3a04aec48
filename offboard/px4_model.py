"""The offboard's model of a stock PX4 below it: rate-loop inversion and thrust mapping.

The rate loop of THEORY 9 moved into the offboard, (A1)-(A4), and the thrust through the curve
through MPC_THR_HOVER: docs/px4_control.md 1-2. Pure functions numba compiles unchanged
(offboard.kernels; OffboardCore calls them plain). Body FRD, SI, PX4's normalised torque/thrust.
"""

from __future__ import annotations

import math

__all__ = ["PARAM_NAMES", "inversion_constants", "rate_inversion", "intended_rate",
           "wanted_torque_n", "contact_torque", "thrust_mapping_factor", "thrust_norm",
           "spread_constants", "thrust_norm_spread", "N_CONSTANTS", "rate_at_stamp"]

I_FACTOR_RATE_RAD_S = math.radians(400.0)   # PX4 RateControl::updateIntegral
N_CONSTANTS = 23
"""inversion_constants: K P, K I, K D, FF, integrator limit, torque per unit (3 each, FRD),
J diagonal (3), beta, beta_i."""


PARAM_NAMES = tuple(f"MC_{a}_{g}" for a in ("ROLLRATE", "PITCHRATE", "YAWRATE")
                    for g in ("K", "P", "I", "D", "FF")) + (
    "MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM", "MPC_THR_HOVER")
"""The PX4 parameters this model uses ([px4] keys, all REAL32): the offboard reads them from the
autopilot over PARAM_REQUEST_READ (offboard.client) and uses the autopilot's values."""


def inversion_constants(mission) -> tuple:
    """The constants of (A1)-(A4) from the mission: [px4] (what the autopilot runs; PX4 reports
    the same over PARAM_REQUEST_READ), [vehicle] (J, the rotors) and [controller] (beta)."""
    from aerotool.mission import airframe

    p, c = mission.px4, mission.controller
    axes = (("ROLLRATE", "RR"), ("PITCHRATE", "PR"), ("YAWRATE", "YR"))
    kp = tuple(getattr(p, f"MC_{a}_K") * getattr(p, f"MC_{a}_P") for a, _ in axes)
    ki = tuple(getattr(p, f"MC_{a}_K") * getattr(p, f"MC_{a}_I") for a, _ in axes)
    kd = tuple(getattr(p, f"MC_{a}_K") * getattr(p, f"MC_{a}_D") for a, _ in axes)
    kff = tuple(getattr(p, f"MC_{a}_FF") for a, _ in axes)
    lim = tuple(getattr(p, f"MC_{b}_INT_LIM") for _, b in axes)
    tau_unit = airframe.torque_per_unit_nm(mission.vehicle)[:3]
    out = (*kp, *ki, *kd, *kff, *lim, *tau_unit, *mission.vehicle.inertia_kg_m2,
           c.rate_beta_1_s, c.rate_integral_1_s2)
    return tuple(float(v) for v in out)


def contact_torque(d0, d1, d2, f0, f1, f2, t0, t1, t2):
    """tau_c = d x f + tau_tip: the tool's wrench (the sensor, body FRD, force ON the tool) about
    the centre of mass, N m."""
    return (d1 * f2 - d2 * f1 + t0, d2 * f0 - d0 * f2 + t1, d0 * f1 - d1 * f0 + t2)


def rate_inversion(k, od0, od1, od2, wd0, wd1, wd2, w0, w1, w2, tc0, tc1, tc2,
                   i0, i1, i2, e0, e1, e2, period_s, dt_s):
    """(A1)-(A4) for one period: the rate setpoint (FRD rad/s) and the new state.

    k: inversion_constants; od: omega_d, wd: omegadot_d, w: the measured rate, tc: tau_c N m;
    i: the replica of PX4's integrator, e: int (omega_d - omega) dt; period_s: how long the
    setpoint is held, dt_s: the time since the last sample. Returns (sp0, sp1, sp2, i0, i1, i2,
    e0, e1, e2)."""
    J0, J1, J2 = k[18], k[19], k[20]
    beta, beta_i = k[21], k[22]
    # w x J w
    g0 = w1 * J2 * w2 - w2 * J1 * w1
    g1 = w2 * J0 * w0 - w0 * J2 * w2
    g2 = w0 * J1 * w1 - w1 * J0 * w0
    e0 += (od0 - w0) * dt_s
    e1 += (od1 - w1) * dt_s
    e2 += (od2 - w2) * dt_s
    a0 = wd0 + beta * (od0 - w0) + beta_i * e0
    a1 = wd1 + beta * (od1 - w1) + beta_i * e1
    a2 = wd2 + beta * (od2 - w2) + beta_i * e2
    s0, i0 = _axis(k, 0, J0 * a0 + g0 - tc0, a0, w0, i0, period_s)
    s1, i1 = _axis(k, 1, J1 * a1 + g1 - tc1, a1, w1, i1, period_s)
    s2, i2 = _axis(k, 2, J2 * a2 + g2 - tc2, a2, w2, i2, period_s)
    return s0, s1, s2, i0, i1, i2, e0, e1, e2


def intended_rate(k, od0, od1, od2, wd0, wd1, wd2, w0, w1, w2, e0, e1, e2, period_s):
    """The body rate (FRD rad/s) the setpoint of `rate_inversion` aims at by the end of its hold:
    w + a T with a of (A1) (e: int (omega_d - omega) dt after that call). This, not the sent
    setpoint (a PID input that carries the contact torque and PX4's integrator), is what the
    vehicle's rate does while PX4 holds it: offboard.predictor replays it."""
    beta, beta_i = k[21], k[22]
    return (w0 + (wd0 + beta * (od0 - w0) + beta_i * e0) * period_s,
            w1 + (wd1 + beta * (od1 - w1) + beta_i * e1) * period_s,
            w2 + (wd2 + beta * (od2 - w2) + beta_i * e2) * period_s)


def wanted_torque_n(k, od0, od1, od2, wd0, wd1, wd2, w0, w1, w2, tc0, tc1, tc2, e0, e1, e2):
    """The normalised torque (A2) / tau_unit that the setpoint of `rate_inversion` asks PX4's PID
    for (e: int (omega_d - omega) dt after that call): what the allocator will spread over the
    motors (`thrust_norm_spread`)."""
    J0, J1, J2 = k[18], k[19], k[20]
    beta, beta_i = k[21], k[22]
    a0 = wd0 + beta * (od0 - w0) + beta_i * e0
    a1 = wd1 + beta * (od1 - w1) + beta_i * e1
    a2 = wd2 + beta * (od2 - w2) + beta_i * e2
    return ((J0 * a0 + w1 * J2 * w2 - w2 * J1 * w1 - tc0) / k[15],
            (J1 * a1 + w2 * J0 * w0 - w0 * J2 * w2 - tc1) / k[16],
            (J2 * a2 + w0 * J1 * w1 - w1 * J0 * w0 - tc2) / k[17])


def _axis(k, ax, tau_nm, a, w, integ, period_s):
    """One axis of (A3)-(A4): (the setpoint, PX4's integrator after this period)."""
    kp, ki, kd, kff, lim, unit = k[ax], k[3 + ax], k[6 + ax], k[9 + ax], k[12 + ax], k[15 + ax]
    w_mid = w + 0.5 * a * period_s
    sp = (tau_nm / unit - integ + kd * a + kp * w_mid) / (kp + kff)
    e = sp - w_mid
    f = e / I_FACTOR_RATE_RAD_S
    f = max(0.0, 1.0 - f * f)
    integ = min(max(integ + f * ki * e * period_s, -lim), lim)
    return sp, integ


def thrust_mapping_factor(hover_thrust_norm: float, hover_fraction: float) -> float:
    """The factor a of the curve c(u) = a u^2 + (1 - a) u (lambda = lambda_max c(u)) through the
    hover point c(MPC_THR_HOVER) = m g / lambda_max; 0 (linear) when the two agree."""
    u = hover_thrust_norm
    if abs(u * u - u) < 1e-9:
        return 0.0
    a = (hover_fraction - u) / (u * u - u)
    return max(-1.0, min(1.0, a))


def thrust_norm(lam_n, lam_max_n, a):
    """The normalised thrust u in [0, 1] with lambda_max (a u^2 + (1 - a) u) = lambda."""
    c = max(0.0, min(1.0, lam_n / lam_max_n))
    if abs(a) < 1e-9:
        return c
    b = 1.0 - a
    disc = b * b + 4.0 * a * c
    u = (-b + math.sqrt(max(disc, 0.0))) / (2.0 * a)
    return max(0.0, min(1.0, u))


N_SPREAD = 6
"""spread_constants: G00, G11, G22, G01, G02, G12."""


def spread_constants(mission) -> tuple:
    """G = mean over the motors of m m^T, m a motor's row of PX4's normalised mix restricted to
    roll, pitch, yaw (mission.airframe, the allocator's ActuatorEffectivenessRotors): a normalised
    torque n moves the motors' thrust fractions by delta with mean(delta^2) = n^T G n."""
    from aerotool.mission import airframe

    v = mission.vehicle
    mix, _eff_n, _eff = airframe.allocation_matrices(
        airframe.quad_x_rotors(v.arm_radius_m, v.rotor_km_m), v.max_thrust_n / 4.0)
    m = mix[:, :3]
    g = (m.T @ m) / m.shape[0]
    return tuple(float(x) for x in (g[0, 0], g[1, 1], g[2, 2], g[0, 1], g[0, 2], g[1, 2]))


def thrust_norm_spread(lam_n, lam_max_n, a, G, n0, n1, n2):
    """`thrust_norm` when the allocator spreads the normalised torque n over the motors: with the
    net curve c(u) = a u^2 + (1 - a) u per motor (u = U + delta), the collective is
    lambda_max (a U^2 + (1 - a) U + a mean(delta^2)): a convex curve (a > 0, THR_MDL_FAC below
    the motors' true curve) gives a mean(delta^2) more thrust under a torque, which is taken
    off here (G: spread_constants; nothing changes when a = 0, a linearised curve)."""
    msq = (G[0] * n0 * n0 + G[1] * n1 * n1 + G[2] * n2 * n2
           + 2.0 * (G[3] * n0 * n1 + G[4] * n0 * n2 + G[5] * n1 * n2))
    return thrust_norm(lam_n - a * msq * lam_max_n, lam_max_n, a)


def rate_at_stamp(mean_rad_s, prev_mean_rad_s):
    """The body rate (FRD rad/s) at an ODOMETRY stamp from PX4's rate there, which is not the
    rate at the stamp: EKF2::PublishOdometry sends OutputPredictor::
    getAngularVelocityAndResetAccumulator(), the mean of the bias-corrected IMU delta angles
    since the previous publication (one EKF2_PREDICT_US period; measured 6 ms behind /truth at
    wall.toml's 10 ms). With the previous sample's mean one period earlier, the rate is linear
    over the two windows and the one at the window's end is mean + (mean - prev_mean) / 2."""
    return tuple(1.5 * m - 0.5 * p for m, p in zip(mean_rad_s, prev_mean_rad_s))
