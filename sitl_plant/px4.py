"""PX4's multicopter rate loop, control allocation and motor output, as stock PX4 runs them.

The plant's default autopilot (`[plant] rate_controller = "px4"`, issue 11), from PX4's source:
docs/DEVNOTES.md "Stock PX4 below the offboard" and "PX4 in the plant", docs/px4.md. Pure, in
the kernels' numba style on arrays X (state) and Q (constants, `setup`). Body FRD.
"""

from __future__ import annotations

import math

import numpy as np

from mission import airframe as AF

from mission.jit import layout, njit as _jit

__all__ = ["X_SIZE", "Q_SIZE", "setup", "reset", "gyro_sample", "rate_step", "motor_wrench",
           "lpf2p_coefficients", "rotor_torque_bound_nm"]

# X: the rate loop's state (per vehicle); Q: its constants (from [px4] and [vehicle])
X_SIZE = layout(globals(), "X_", [
    ("LPF_D1", 3), ("LPF_D2", 3),          # the gyro low-pass's delay elements
    ("RATE_F", 3), ("RATE_PREV", 3), ("HAS_PREV", 1),   # filtered rate, FRD rad/s
    ("ACCEL_F", 3),                        # filtered angular acceleration, rad/s^2
    ("INTEG", 3), ("SAT_POS", 3), ("SAT_NEG", 3),        # integrator, saturation flags
    ("RATE_SP", 3), ("THRUST_SP", 1),      # the held setpoint (rad/s, normalised thrust)
    ("TORQUE_N", 3), ("YAW_TQ_F", 1),      # normalised torque setpoint, filtered yaw torque
    ("U", 4), ("X", 4), ("UNALLOC", 3),    # motor thrust fractions, commands, unallocated torque
])
Q_SIZE = layout(globals(), "Q_", [
    ("KP", 3), ("KI", 3), ("KD", 3), ("KFF", 3), ("INT_LIM", 3),   # K P, K I, K D, FF, limits
    ("LPF", 5),                            # b0, b1, b2, a1, a2 of the gyro low-pass
    ("DGYRO_ALPHA", 1), ("YAW_TQ_ALPHA", 1), ("RATE_DT", 1), ("RAW_DT", 1),
    ("AIRMODE", 1), ("THR_MDL_FAC", 1), ("MOTOR_CURVE", 1), ("CT", 1),
    ("MIX", 16), ("EFF_N", 16), ("EFF", 16),  # mission.airframe.allocation_matrices, row-major
])

I_FACTOR_RATE_RAD_S = math.radians(400.0)
"""RateControl::updateIntegral: i_factor = max(0, 1 - (e / radians(400))^2)."""
MINIMUM_YAW_MARGIN = 0.15
"""ControlAllocationSequentialDesaturation::mixYaw: the motors' upper limit raised by 15 %."""
WEAK_EFFECTIVENESS = 0.2
"""computeDesaturationGain skips actuators whose desaturation-vector entry is below this."""
SATURATION_EPS = 1.1920929e-07
"""FLT_EPSILON: mc_rate_control's threshold on the unallocated torque for the saturation flags."""
THRUST_CUT_EPS = 1e-6
"""A thrust setpoint the allocator lowered by more than this (normalised) counts as saturated."""
TORQUE_ACHIEVED_SQ = 1e-6
"""ControlAllocator: torque_setpoint_achieved = |unallocated torque|^2 < 1e-6."""

ROLL, PITCH, YAW, THRUST = AF.ROLL, AF.PITCH, AF.YAW, AF.THRUST


def lpf2p_coefficients(sample_hz: float, cutoff_hz: float):
    """math::LowPassFilter2p::set_cutoff_frequency: (b0, b1, b2, a1, a2); cutoff 0 = pass-through."""
    if cutoff_hz <= 0.0 or sample_hz <= 0.0:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    fr = sample_hz / cutoff_hz
    ohm = math.tan(math.pi / fr)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return (b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c,
            (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c)


def _alpha(dt_s: float, cutoff_hz: float) -> float:
    """AlphaFilter::setCutoffFreq: alpha = dt / (dt + 1 / (2 pi fc)); cutoff 0 = pass-through."""
    if cutoff_hz <= 0.0:
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


def rotor_torque_bound_nm(mission):
    """The largest body torque (FRD N m) the four rotors can give on each axis (u in [0, 1])."""
    v = mission.vehicle
    _, _, eff = AF.allocation_matrices(AF.quad_x_rotors(v.arm_radius_m, v.rotor_km_m),
                                       v.max_thrust_n / 4.0)
    return tuple(float(np.sum(np.maximum(eff[a], 0.0))) for a in (ROLL, PITCH, YAW))


def setup(mission, physics_rate_hz: int) -> np.ndarray:
    """The constants Q of one plant: [px4] gains and filters, [vehicle] rotors (quad X at the arm
    ends, arm_radius_m from the centre, rotor 0 front right, PX4's CA_ROTOR order and spin)."""
    p = mission.px4
    v = mission.vehicle
    Q = np.zeros(Q_SIZE)
    ks = (p.MC_ROLLRATE_K, p.MC_PITCHRATE_K, p.MC_YAWRATE_K)
    for i, (k, P, I, D, FF, lim) in enumerate((
            (ks[0], p.MC_ROLLRATE_P, p.MC_ROLLRATE_I, p.MC_ROLLRATE_D, p.MC_ROLLRATE_FF,
             p.MC_RR_INT_LIM),
            (ks[1], p.MC_PITCHRATE_P, p.MC_PITCHRATE_I, p.MC_PITCHRATE_D, p.MC_PITCHRATE_FF,
             p.MC_PR_INT_LIM),
            (ks[2], p.MC_YAWRATE_P, p.MC_YAWRATE_I, p.MC_YAWRATE_D, p.MC_YAWRATE_FF,
             p.MC_YR_INT_LIM))):
        Q[Q_KP + i], Q[Q_KI + i], Q[Q_KD + i] = k * P, k * I, k * D
        Q[Q_KFF + i], Q[Q_INT_LIM + i] = FF, lim
    raw_hz = float(physics_rate_hz)
    Q[Q_LPF:Q_LPF + 5] = lpf2p_coefficients(raw_hz, p.IMU_GYRO_CUTOFF)
    Q[Q_RAW_DT] = 1.0 / raw_hz
    Q[Q_DGYRO_ALPHA] = _alpha(1.0 / raw_hz, p.IMU_DGYRO_CUTOFF)
    rate_dt = 1.0 / float(p.IMU_GYRO_RATEMAX)
    Q[Q_RATE_DT] = rate_dt
    Q[Q_YAW_TQ_ALPHA] = _alpha(rate_dt, p.MC_YAW_TQ_CUTOFF)
    Q[Q_AIRMODE] = float(p.MC_AIRMODE)
    Q[Q_THR_MDL_FAC] = p.THR_MDL_FAC
    Q[Q_MOTOR_CURVE] = v.motor_thrust_curve
    ct = v.max_thrust_n / 4.0
    Q[Q_CT] = ct
    mix, eff_n, eff = AF.allocation_matrices(AF.quad_x_rotors(v.arm_radius_m, v.rotor_km_m),
                                             ct)
    Q[Q_MIX:Q_MIX + 16] = mix.ravel()
    Q[Q_EFF_N:Q_EFF_N + 16] = eff_n.ravel()
    Q[Q_EFF:Q_EFF + 16] = eff.ravel()
    return Q


@_jit
def reset(X):
    """Disarmed: filters, integrator, setpoints and outputs to zero (resetIntegral when disarmed)."""
    for k in range(X.shape[0]):
        X[k] = 0.0


@_jit
def gyro_sample(X, Q, gx, gy, gz):
    """VehicleAngularVelocity for one raw gyro sample (FRD rad/s): the filtered rate and the
    filtered angular acceleration (backward difference of the filtered rate)."""
    b0 = Q[Q_LPF]
    b1 = Q[Q_LPF + 1]
    b2 = Q[Q_LPF + 2]
    a1 = Q[Q_LPF + 3]
    a2 = Q[Q_LPF + 4]
    inv_dt = 1.0 / Q[Q_RAW_DT]
    al = Q[Q_DGYRO_ALPHA]
    for k in range(3):
        s = gx if k == 0 else (gy if k == 1 else gz)
        if X[X_HAS_PREV] == 0.0:
            # LowPassFilter2p::reset(sample): the delay elements at sample / (b0 + b1 + b2)
            dval = s / (b0 + b1 + b2)
            X[X_LPF_D1 + k] = dval
            X[X_LPF_D2 + k] = dval
        d0 = s - X[X_LPF_D1 + k] * a1 - X[X_LPF_D2 + k] * a2
        y = d0 * b0 + X[X_LPF_D1 + k] * b1 + X[X_LPF_D2 + k] * b2
        X[X_LPF_D2 + k] = X[X_LPF_D1 + k]
        X[X_LPF_D1 + k] = d0
        if X[X_HAS_PREV] == 0.0:
            acc = 0.0
            X[X_ACCEL_F + k] = 0.0
        else:
            acc = (y - X[X_RATE_PREV + k]) * inv_dt
        X[X_ACCEL_F + k] += al * (acc - X[X_ACCEL_F + k])
        X[X_RATE_PREV + k] = y
        X[X_RATE_F + k] = y
    X[X_HAS_PREV] = 1.0


@_jit
def _desat_gain(u, v, umin, umax):
    k_min = 0.0
    k_max = 0.0
    for i in range(4):
        if abs(v[i]) < WEAK_EFFECTIVENESS:
            continue
        if u[i] < umin:
            k = (umin - u[i]) / v[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
        if u[i] > umax:
            k = (umax - u[i]) / v[i]
            k_min = min(k_min, k)
            k_max = max(k_max, k)
    return k_min + k_max


@_jit
def _desaturate(u, v, umin, umax, increase_only):
    """desaturateActuators; v is the mix column of one axis in PX4's sign (thrust: -1 entries)."""
    g = _desat_gain(u, v, umin, umax)
    if increase_only and g < 0.0:
        return
    for i in range(4):
        u[i] += g * v[i]
    g = 0.5 * _desat_gain(u, v, umin, umax)
    for i in range(4):
        u[i] += g * v[i]


@_jit
def allocate(X, Q, tr, tp, ty, thrust):
    """ControlAllocationSequentialDesaturation::allocate (quad, motors in [0, 1]): the motors'
    thrust fractions u into X, and the unallocated normalised torque (setpoint - achieved)."""
    u = X[X_U:X_U + 4]
    vr = np.empty(4)
    vp = np.empty(4)
    vy = np.empty(4)
    vt = np.empty(4)
    for i in range(4):
        m = Q_MIX + 4 * i
        vr[i] = Q[m + ROLL]
        vp[i] = Q[m + PITCH]
        vy[i] = Q[m + YAW]
        vt[i] = -Q[m + THRUST]          # PX4's THRUST_Z column: thrust_body z = -thrust
    mode = Q[Q_AIRMODE]
    for i in range(4):
        u[i] = vr[i] * tr + vp[i] * tp - vt[i] * thrust
        if mode == 2.0:
            u[i] += vy[i] * ty
    if mode == 2.0:
        _desaturate(u, vt, 0.0, 1.0, False)
        _desaturate(u, vy, 0.0, 1.0, False)
    else:
        if mode == 1.0:
            _desaturate(u, vt, 0.0, 1.0, False)
        else:
            _desaturate(u, vt, 0.0, 1.0, True)      # only reduce thrust
            _desaturate(u, vr, 0.0, 1.0, False)
            _desaturate(u, vp, 0.0, 1.0, False)
        for i in range(4):                          # mixYaw
            u[i] += vy[i] * ty
        _desaturate(u, vy, 0.0, 1.0 + MINIMUM_YAW_MARGIN, False)
        _desaturate(u, vt, 0.0, 1.0, True)
    for i in range(4):                              # clipActuatorSetpoint
        u[i] = min(max(u[i], 0.0), 1.0)
    for a in range(3):
        ach = 0.0
        for i in range(4):
            ach += Q[Q_EFF_N + 4 * a + i] * u[i]
        X[X_UNALLOC + a] = (tr if a == 0 else (tp if a == 1 else ty)) - ach


thrust_curve = _jit(AF.thrust_curve)
thrust_curve_inverse = _jit(AF.thrust_curve_inverse)


@_jit
def rate_step(X, Q, gyro_landed, armed):
    """One rate-loop tick (MulticopterRateControl::Run at IMU_GYRO_RATEMAX): PID on the filtered
    rate and acceleration against the held setpoint, the saturation-clipped integrator, the yaw
    torque low-pass, allocation, and the motor commands x (THR_MDL_FAC) into X."""
    if armed == 0.0:
        for k in range(3):
            X[X_INTEG + k] = 0.0
            X[X_TORQUE_N + k] = 0.0
            X[X_SAT_POS + k] = 0.0
            X[X_SAT_NEG + k] = 0.0
        X[X_YAW_TQ_F] = 0.0
        for i in range(4):
            X[X_U + i] = 0.0
            X[X_X + i] = 0.0
        return
    dt = Q[Q_RATE_DT]
    for k in range(3):
        sp = X[X_RATE_SP + k]
        e = sp - X[X_RATE_F + k]
        tq = Q[Q_KP + k] * e + X[X_INTEG + k] - Q[Q_KD + k] * X[X_ACCEL_F + k] + Q[Q_KFF + k] * sp
        X[X_TORQUE_N + k] = tq
        if gyro_landed == 0.0:
            if X[X_SAT_POS + k] != 0.0:
                e = min(e, 0.0)
            if X[X_SAT_NEG + k] != 0.0:
                e = max(e, 0.0)
            f = e / I_FACTOR_RATE_RAD_S
            f = max(0.0, 1.0 - f * f)
            ri = X[X_INTEG + k] + f * Q[Q_KI + k] * e * dt
            lim = Q[Q_INT_LIM + k]
            X[X_INTEG + k] = min(max(ri, -lim), lim)
    ty = X[X_TORQUE_N + 2]
    X[X_YAW_TQ_F] += Q[Q_YAW_TQ_ALPHA] * (ty - X[X_YAW_TQ_F])
    allocate(X, Q, X[X_TORQUE_N], X[X_TORQUE_N + 1], X[X_YAW_TQ_F], X[X_THRUST_SP])
    un2 = 0.0
    for k in range(3):
        un2 += X[X_UNALLOC + k] * X[X_UNALLOC + k]
    achieved = un2 < TORQUE_ACHIEVED_SQ
    for k in range(3):
        un = X[X_UNALLOC + k]
        X[X_SAT_POS + k] = 1.0 if (not achieved and un > SATURATION_EPS) else 0.0
        X[X_SAT_NEG + k] = 1.0 if (not achieved and un < -SATURATION_EPS) else 0.0
    fac = Q[Q_THR_MDL_FAC]
    for i in range(4):
        X[X_X + i] = thrust_curve_inverse(X[X_U + i], fac)


@_jit
def allocated_thrust(X, Q):
    """The normalised collective thrust the motors' thrust fractions u give (the allocator's
    model): lower than the setpoint when desaturation cut it."""
    t = 0.0
    for i in range(4):
        t += Q[Q_EFF_N + 4 * THRUST + i] * X[X_U + i]
    return t


@_jit
def motor_wrench(X, Q):
    """The rotors' physical output at the motor commands x: (thrust N up, roll, pitch, yaw N m,
    body FRD), each rotor at CT c(x), c the motors' true curve."""
    a = Q[Q_MOTOR_CURVE]
    out0 = 0.0
    out1 = 0.0
    out2 = 0.0
    out3 = 0.0
    for i in range(4):
        c = thrust_curve(X[X_X + i], a)
        out0 += Q[Q_EFF + 4 * THRUST + i] * c
        out1 += Q[Q_EFF + 4 * ROLL + i] * c
        out2 += Q[Q_EFF + 4 * PITCH + i] * c
        out3 += Q[Q_EFF + 4 * YAW + i] * c
    return out0, out1, out2, out3
