"""PX4's multicopter rate loop, control allocation and motor output, as stock PX4 runs them.

The plant's default autopilot (`[plant] rate_controller = "px4"`, issue 11), from PX4's source:
docs/DEVNOTES.md "Stock PX4 below the offboard" and "PX4 in the plant", docs/px4.md. Pure, in
the kernels' numba style on arrays X (state) and Q (constants, `setup`). Body FRD. Held to
PX4's own outputs by sitl_plant.px4_conformance (issue 23); the gyro pipeline in PX4's float32.
"""

from __future__ import annotations

import math

import numpy as np

from aerotool.mission import airframe as AF

from aerotool.mission.jit import layout, njit as _jit

__all__ = ["X_SIZE", "Q_SIZE", "setup", "reset", "gyro_sample", "rate_control", "rate_step",
           "allocate", "allocator_status", "publish_status", "motor_commands", "motor_wrench",
           "lpf2p_coefficients", "dgyro_alpha", "yaw_torque_tau", "rotor_torque_bound_nm",
           "CONTROL_ALLOCATOR_STATUS_PERIOD_S"]

# X: the rate loop's state (per vehicle); Q: its constants (from [px4] and [vehicle])
X_SIZE = layout(globals(), "X_", [
    ("LPF_D1", 3), ("LPF_D2", 3),          # the gyro low-pass's delay elements
    ("RATE_F", 3), ("RATE_PREV", 3), ("HAS_PREV", 1),   # filtered rate, FRD rad/s
    ("ACCEL_F", 3),                        # filtered angular acceleration, rad/s^2
    ("INTEG", 3), ("SAT_POS", 3), ("SAT_NEG", 3),        # integrator, the flags it holds
    ("CA_POS", 3), ("CA_NEG", 3),          # the allocator's saturation flags of this tick
    ("CA_PUBLISHED", 1), ("CA_AGE_US", 1), # control_allocator_status published yet; us since
    ("RATE_SP", 3), ("THRUST_SP", 1),      # the held setpoint (rad/s, normalised thrust)
    ("TORQUE_N", 3), ("YAW_TQ_F", 1),      # normalised torque setpoint, filtered yaw torque
    ("U", 4), ("X", 4), ("UNALLOC", 3),    # motor thrust fractions, commands, unallocated torque
])
Q_SIZE = layout(globals(), "Q_", [
    ("KP", 3), ("KI", 3), ("KD", 3), ("KFF", 3), ("INT_LIM", 3),   # K P, K I, K D, FF, limits
    ("LPF", 5),                            # b0, b1, b2, a1, a2 of the gyro low-pass
    ("DGYRO_ALPHA", 1), ("YAW_TQ_TAU", 1), ("RATE_DT", 1), ("RAW_DT", 1), ("CA_PERIOD_US", 1),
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

CONTROL_ALLOCATOR_STATUS_PERIOD_S = 0.005
"""src/modules/control_allocator/ControlAllocator.cpp, Run: `if (now - _last_status_pub >= 5_ms)
publish_control_allocator_status(0)`: the saturation flags reach the rate controller at most
every 5 ms (hrt time, integer microseconds); MulticopterRateControl holds the last ones."""
FLT_EPSILON = 1.1920929e-07
M_PI_F = np.float32(math.pi)
M_TWOPI_F = np.float32(2.0 * math.pi)

ROLL, PITCH, YAW, THRUST = AF.ROLL, AF.PITCH, AF.YAW, AF.THRUST

f32 = np.float32


def _filter_refuses(fs, fc) -> bool:
    """LowPassFilter2p::set_cutoff_frequency and AlphaFilter::setCutoffFreq(sample, cutoff):
    no filter for a rate or cutoff <= 0, a cutoff at or above half the rate, or non-finite."""
    return (not (math.isfinite(fs) and math.isfinite(fc)) or fs <= 0.0 or fc <= 0.0
            or fc >= fs / f32(2.0))


def lpf2p_coefficients(sample_hz: float, cutoff_hz: float):
    """math::LowPassFilter2p::set_cutoff_frequency in PX4's float32 (LowPassFilter2p.hpp):
    (b0, b1, b2, a1, a2). Disabled, (1, 0, 0, 0, 0) = output = input, when PX4 disables it: a
    rate or cutoff <= 0, a cutoff >= half the rate, or non-finite coefficients. The cutoff is at
    least sample_hz / 1000 (`max(cutoff_freq, sample_freq * 0.001f)`)."""
    off = (1.0, 0.0, 0.0, 0.0, 0.0)
    fs, fc = f32(sample_hz), f32(cutoff_hz)
    if _filter_refuses(fs, fc):
        return off
    fc = max(fc, fs * f32(0.001))
    fr = fs / fc
    ohm = f32(math.tan(float(M_PI_F / fr)))           # tanf, cosf: correctly rounded float32
    cq = f32(math.cos(float(M_PI_F / f32(4.0))))
    c = f32(1.0) + f32(2.0) * cq * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a1 = f32(2.0) * (ohm * ohm - f32(1.0)) / c
    a2 = (f32(1.0) - f32(2.0) * cq * ohm + ohm * ohm) / c
    out = (b0, f32(2.0) * b0, b0, a1, a2)
    if not all(math.isfinite(v) for v in out):
        return off
    return tuple(float(v) for v in out)


def dgyro_alpha(sample_hz: float, cutoff_hz: float) -> float:
    """The D-term AlphaFilter's alpha (VehicleAngularVelocity::ResetFilters) in float32:
    setCutoffFreq(sample, cutoff) -> setParameters(1 / fs, 1 / (2 pi fc)), alpha = dt / (tau +
    dt). Where AlphaFilter refuses the cutoff (<= 0, >= half the rate) ResetFilters calls
    setAlpha(1): the derivative passes through unfiltered."""
    fs, fc = f32(sample_hz), f32(cutoff_hz)
    if _filter_refuses(fs, fc):
        return 1.0
    si = f32(1.0) / fs
    tau = f32(1.0) / (M_TWOPI_F * fc)
    den = tau + si
    return float(si / den) if den > FLT_EPSILON else 0.0


def yaw_torque_tau(cutoff_hz: float) -> float:
    """MulticopterRateControl's _output_lpf_yaw.setCutoffFreq(MC_YAW_TQ_CUTOFF): the time
    constant 1 / (2 pi fc), s, 0 (no filtering) at a cutoff <= FLT_EPSILON; each tick then
    update(torque, dt) uses alpha = dt / (tau + dt) (AlphaFilter::setParameters)."""
    if cutoff_hz > FLT_EPSILON:
        return 1.0 / (2.0 * math.pi * cutoff_hz)
    return 0.0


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
    Q[Q_DGYRO_ALPHA] = dgyro_alpha(raw_hz, p.IMU_DGYRO_CUTOFF)
    Q[Q_RATE_DT] = 1.0 / float(p.IMU_GYRO_RATEMAX)     # the rate loop's period (kernels pass
    #                                                    RP_PX4_DIV physics steps, the same)
    Q[Q_YAW_TQ_TAU] = yaw_torque_tau(p.MC_YAW_TQ_CUTOFF)
    Q[Q_CA_PERIOD_US] = round(CONTROL_ALLOCATOR_STATUS_PERIOD_S * 1e6)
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
    """VehicleAngularVelocity for one raw gyro sample (FRD rad/s), in PX4's float32: the LPF2p
    rate (FilterAngularVelocity) and the D-term AlphaFilter on the backward difference of the
    filtered rate (FilterAngularAcceleration). The first sample after `reset` is ResetFilters'
    (from a sample s): LowPassFilter2p::reset(s) sets the delay elements to s / (1 + a1 + a2)
    (s itself where that is not finite or 1 + a1 + a2 <= FLT_EPSILON) and applies s once, the
    derivative's previous sample is s and its AlphaFilter state 0; then s is filtered as any
    sample (its derivative is PX4's float32 (y - s) / dt, not an exact 0)."""
    b0 = f32(Q[Q_LPF])
    b1 = f32(Q[Q_LPF + 1])
    b2 = f32(Q[Q_LPF + 2])
    a1 = f32(Q[Q_LPF + 3])
    a2 = f32(Q[Q_LPF + 4])
    inv_dt = f32(1.0) / f32(Q[Q_RAW_DT])
    al = f32(Q[Q_DGYRO_ALPHA])
    first = X[X_HAS_PREV] == 0.0
    for k in range(3):
        s = f32(gx if k == 0 else (gy if k == 1 else gz))
        if first:
            if not math.isfinite(s):
                s = f32(0.0)
            den = f32(1.0) + a1 + a2
            d = s
            if abs(den) > FLT_EPSILON:
                d = s / den
                if not math.isfinite(d):
                    d = s
            d0 = s - d * a1 - d * a2                    # reset's apply(s)
            d1 = d0
            d2 = d
            prev = s
            acc_f = f32(0.0)
        else:
            d1 = f32(X[X_LPF_D1 + k])
            d2 = f32(X[X_LPF_D2 + k])
            prev = f32(X[X_RATE_PREV + k])
            acc_f = f32(X[X_ACCEL_F + k])
        d0 = s - d1 * a1 - d2 * a2
        y = d0 * b0 + d1 * b1 + d2 * b2
        acc = (y - prev) * inv_dt
        acc_f = acc_f + al * (acc - acc_f)
        X[X_LPF_D2 + k] = float(d1)
        X[X_LPF_D1 + k] = float(d0)
        X[X_ACCEL_F + k] = float(acc_f)
        X[X_RATE_PREV + k] = float(y)
        X[X_RATE_F + k] = float(y)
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
def rate_control(X, Q, landed, dt_s):
    """RateControl::update for one tick of dt_s seconds (MulticopterRateControl::Run's dt), then
    the yaw torque low-pass (_output_lpf_yaw.update(torque, dt)): PID with feed-forward on the
    filtered rate and acceleration against the held setpoint -> X_TORQUE_N (roll, pitch: the
    output; yaw unfiltered) and X_YAW_TQ_F; the integrator, not while landed, with the rate
    error clipped by the saturation flags it holds (X_SAT_POS / X_SAT_NEG)."""
    for k in range(3):
        sp = X[X_RATE_SP + k]
        e = sp - X[X_RATE_F + k]
        tq = Q[Q_KP + k] * e + X[X_INTEG + k] - Q[Q_KD + k] * X[X_ACCEL_F + k] + Q[Q_KFF + k] * sp
        X[X_TORQUE_N + k] = tq
        if landed == 0.0:
            if X[X_SAT_POS + k] != 0.0:
                e = min(e, 0.0)
            if X[X_SAT_NEG + k] != 0.0:
                e = max(e, 0.0)
            f = e / I_FACTOR_RATE_RAD_S
            f = max(0.0, 1.0 - f * f)
            ri = X[X_INTEG + k] + f * Q[Q_KI + k] * e * dt_s
            if math.isfinite(ri):
                lim = Q[Q_INT_LIM + k]
                X[X_INTEG + k] = min(max(ri, -lim), lim)
    den = Q[Q_YAW_TQ_TAU] + dt_s
    if den > FLT_EPSILON:                   # AlphaFilter::setParameters keeps alpha otherwise
        ty = X[X_TORQUE_N + 2]
        X[X_YAW_TQ_F] += dt_s / den * (ty - X[X_YAW_TQ_F])


@_jit
def allocator_status(X):
    """The saturation flags of MulticopterRateControl from the allocator's unallocated torque
    (ControlAllocator::publish_control_allocator_status -> torque_setpoint_achieved =
    |unallocated|^2 < 1e-6; positive / negative beyond +-FLT_EPSILON) into X_CA_POS / X_CA_NEG."""
    un2 = 0.0
    for k in range(3):
        un2 += X[X_UNALLOC + k] * X[X_UNALLOC + k]
    achieved = un2 < TORQUE_ACHIEVED_SQ
    for k in range(3):
        un = X[X_UNALLOC + k]
        X[X_CA_POS + k] = 1.0 if (not achieved and un > SATURATION_EPS) else 0.0
        X[X_CA_NEG + k] = 1.0 if (not achieved and un < -SATURATION_EPS) else 0.0


@_jit
def publish_status(X, Q, dt_s):
    """ControlAllocator's status period: control_allocator_status is published on the first tick
    and then once at least Q_CA_PERIOD_US (CONTROL_ALLOCATOR_STATUS_PERIOD_S) have passed since
    the last one (integer microseconds, as hrt time; dt_s of this tick counted in); the rate
    controller takes the published flags at its next run and holds them in between."""
    if X[X_CA_PUBLISHED] != 0.0:
        X[X_CA_AGE_US] += float(round(dt_s * 1e6))
        if X[X_CA_AGE_US] < Q[Q_CA_PERIOD_US]:
            return
    X[X_CA_PUBLISHED] = 1.0
    X[X_CA_AGE_US] = 0.0
    for k in range(3):
        X[X_SAT_POS + k] = X[X_CA_POS + k]
        X[X_SAT_NEG + k] = X[X_CA_NEG + k]


@_jit
def rate_step(X, Q, gyro_landed, armed, dt_s):
    """One rate-loop tick of dt_s seconds (MulticopterRateControl::Run at IMU_GYRO_RATEMAX; the
    plant passes its gyro period): `rate_control`, allocation of the roll / pitch torque, the
    filtered yaw torque and the held thrust, the allocator's flags (`allocator_status`) published
    at its period (`publish_status`), and the motor commands x (THR_MDL_FAC) into X. Disarmed:
    integrator, flags, outputs to zero (resetIntegral), the status published at the next tick."""
    if armed == 0.0:
        for k in range(3):
            X[X_INTEG + k] = 0.0
            X[X_TORQUE_N + k] = 0.0
            X[X_SAT_POS + k] = 0.0
            X[X_SAT_NEG + k] = 0.0
            X[X_CA_POS + k] = 0.0
            X[X_CA_NEG + k] = 0.0
        X[X_YAW_TQ_F] = 0.0
        X[X_CA_PUBLISHED] = 0.0
        X[X_CA_AGE_US] = 0.0
        for i in range(4):
            X[X_U + i] = 0.0
            X[X_X + i] = 0.0
        return
    rate_control(X, Q, gyro_landed, dt_s)
    allocate(X, Q, X[X_TORQUE_N], X[X_TORQUE_N + 1], X[X_YAW_TQ_F], X[X_THRUST_SP])
    allocator_status(X)
    publish_status(X, Q, dt_s)
    motor_commands(X, Q)


@_jit
def motor_commands(X, Q):
    """FunctionMotors::updateValues: the motor commands x from the thrust fractions u
    (THR_MDL_FAC)."""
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
