"""PX4's multicopter rate loop, control allocation and motor output, as stock PX4 runs them.

The plant's default autopilot (`[plant] rate_controller = "px4"`, issue 11), from PX4's source:
docs/DEVNOTES.md "Stock PX4 below the offboard" and "PX4 in the plant", docs/px4.md. Pure, in
the kernels' numba style on the rows X (state, the STATE record) and Q (constants, PARAMS,
`setup`): `mission.jit.Record`s, numpy structured rows when compiled, `__slots__` rows
interpreted; a caller passes a table's row (`T[0]`). Body FRD. Held to
PX4's own outputs by sitl_plant.px4_conformance (issue 23); the gyro pipeline in PX4's float32.
"""

from __future__ import annotations

import math

import numpy as np

from aerotool.mission import airframe as AF

from aerotool.mission.jit import ENABLED, Record, b1, f8, i8, njit as _jit

__all__ = ["STATE", "PARAMS", "new_state", "setup", "reset", "gyro_sample", "rate_control",
           "rate_step", "allocate", "allocator_status", "publish_status", "motor_commands",
           "motor_wrench",
           "lpf2p_coefficients", "dgyro_alpha", "yaw_torque_tau", "rotor_torque_bound_nm",
           "CONTROL_ALLOCATOR_STATUS_PERIOD_S"]

# X: the rate loop's state (per vehicle); Q: its constants (from [px4] and [vehicle])
STATE = Record("Px4RateState", (
    f8("lpf_d1", "rad/s", "the gyro low-pass's first delay element, FRD", 3),
    f8("lpf_d2", "rad/s", "its second delay element, FRD", 3),
    f8("rate_f", "rad/s", "filtered body rate, FRD", 3),
    f8("rate_prev", "rad/s", "the previous filtered rate (the D-term's difference), FRD", 3),
    b1("has_prev", "a gyro sample came since `reset` (else the next one resets the filters)"),
    f8("accel_f", "rad/s^2", "filtered angular acceleration, FRD", 3),
    f8("integ", "", "the rate integrator (normalised torque), FRD", 3),
    f8("sat_pos", "", "1.0: the allocator's positive saturation flag the controller holds", 3),
    f8("sat_neg", "", "1.0: ... negative", 3),
    f8("ca_pos", "", "1.0: the allocator's positive saturation flag of this tick", 3),
    f8("ca_neg", "", "1.0: ... negative", 3),
    b1("ca_published", "control_allocator_status published since arming"),
    f8("ca_age_us", "us", "time since it was published last"),
    f8("rate_sp", "rad/s", "the held body-rate setpoint, FRD", 3),
    f8("thrust_sp", "", "the held normalised collective thrust"),
    f8("torque_n", "", "normalised torque setpoint (roll, pitch: the output; yaw unfiltered)",
       3),
    f8("yaw_tq_f", "", "filtered normalised yaw torque"),
    f8("u", "", "the motors' thrust fractions (the allocator's output)", 4),
    f8("x", "", "the motor commands in [0, 1] (THR_MDL_FAC)", 4),
    f8("unalloc", "", "unallocated normalised torque (setpoint - achieved), FRD", 3),
), "PX4's rate loop state (one row per vehicle): the gyro filters, RateControl, the allocator.")

PARAMS = Record("Px4RateParams", (
    f8("kp", "", "MC_*RATE_K * MC_*RATE_P (roll, pitch, yaw)", 3),
    f8("ki", "", "MC_*RATE_K * MC_*RATE_I", 3),
    f8("kd", "", "MC_*RATE_K * MC_*RATE_D", 3),
    f8("kff", "", "MC_*RATE_FF", 3),
    f8("int_lim", "", "MC_*R_INT_LIM", 3),
    f8("lpf", "", "b0, b1, b2, a1, a2 of the gyro low-pass (IMU_GYRO_CUTOFF)", 5),
    f8("dgyro_alpha", "", "the D-term AlphaFilter's alpha (IMU_DGYRO_CUTOFF)"),
    f8("yaw_tq_tau", "s", "the yaw torque low-pass's time constant (MC_YAW_TQ_CUTOFF)"),
    f8("rate_dt", "s", "the rate loop's period, 1 / IMU_GYRO_RATEMAX"),
    f8("raw_dt", "s", "the raw gyro period (the physics step)"),
    f8("ca_period_us", "us", "control_allocator_status period"),
    i8("airmode", "MC_AIRMODE (AIRMODE_DISABLED, AIRMODE_ROLL_PITCH, AIRMODE_YAW)"),
    f8("thr_mdl_fac", "", "THR_MDL_FAC"),
    f8("motor_curve", "", "[vehicle] motor_thrust_curve (the motors' true curve)"),
    f8("ct", "N", "one rotor's maximum thrust"),
    f8("mix", "", "mission.airframe.allocation_matrices mix, 4 x 4 row-major", 16),
    f8("eff_n", "", "normalised effectiveness, 4 x 4 row-major", 16),
    f8("eff", "", "effectiveness, N and N m, 4 x 4 row-major", 16),
), "PX4's rate loop constants (one row; `setup`, from [px4] and [vehicle]).")

AIRMODE_DISABLED, AIRMODE_ROLL_PITCH, AIRMODE_YAW = 0, 1, 2
"""MC_AIRMODE values (PARAMS.airmode)."""

_clear_state = STATE.clear


def new_state():
    """A zeroed one-row STATE table (numpy when compiled; kernels take its row, `T[0]`)."""
    return STATE.table(1, ENABLED)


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


def setup(mission, physics_rate_hz: int, compiled: bool = ENABLED):
    """The constants of one plant, a one-row PARAMS table (numpy when `compiled`; the kernels
    take its row, `T[0]`): [px4] gains and filters, [vehicle] rotors (quad X at the arm ends,
    arm_radius_m from the centre, rotor 0 front right, PX4's CA_ROTOR order and spin)."""
    p = mission.px4
    v = mission.vehicle
    QT = PARAMS.table(1, compiled)
    Q = QT[0]
    ks = (p.MC_ROLLRATE_K, p.MC_PITCHRATE_K, p.MC_YAWRATE_K)
    for i, (k, P, I, D, FF, lim) in enumerate((
            (ks[0], p.MC_ROLLRATE_P, p.MC_ROLLRATE_I, p.MC_ROLLRATE_D, p.MC_ROLLRATE_FF,
             p.MC_RR_INT_LIM),
            (ks[1], p.MC_PITCHRATE_P, p.MC_PITCHRATE_I, p.MC_PITCHRATE_D, p.MC_PITCHRATE_FF,
             p.MC_PR_INT_LIM),
            (ks[2], p.MC_YAWRATE_P, p.MC_YAWRATE_I, p.MC_YAWRATE_D, p.MC_YAWRATE_FF,
             p.MC_YR_INT_LIM))):
        Q.kp[i], Q.ki[i], Q.kd[i] = float(k * P), float(k * I), float(k * D)
        Q.kff[i], Q.int_lim[i] = float(FF), float(lim)
    raw_hz = float(physics_rate_hz)
    Q.lpf[:] = lpf2p_coefficients(raw_hz, p.IMU_GYRO_CUTOFF)
    Q.raw_dt = 1.0 / raw_hz
    Q.dgyro_alpha = float(dgyro_alpha(raw_hz, p.IMU_DGYRO_CUTOFF))
    Q.rate_dt = 1.0 / float(p.IMU_GYRO_RATEMAX)     # the rate loop's period (kernels pass
    #                                                    the tick's divider, the same)
    Q.yaw_tq_tau = float(yaw_torque_tau(p.MC_YAW_TQ_CUTOFF))
    Q.ca_period_us = float(round(CONTROL_ALLOCATOR_STATUS_PERIOD_S * 1e6))
    Q.airmode = int(p.MC_AIRMODE)
    Q.thr_mdl_fac = float(p.THR_MDL_FAC)
    Q.motor_curve = float(v.motor_thrust_curve)
    ct = v.max_thrust_n / 4.0
    Q.ct = float(ct)
    mix, eff_n, eff = AF.allocation_matrices(AF.quad_x_rotors(v.arm_radius_m, v.rotor_km_m),
                                             ct)
    Q.mix[:] = mix.ravel().tolist()
    Q.eff_n[:] = eff_n.ravel().tolist()
    Q.eff[:] = eff.ravel().tolist()
    return QT


@_jit
def reset(X):
    """Disarmed: filters, integrator, setpoints and outputs to zero (resetIntegral when disarmed)."""
    _clear_state(X)


@_jit
def gyro_sample(X, Q, gx, gy, gz):
    """VehicleAngularVelocity for one raw gyro sample (FRD rad/s), in PX4's float32: the LPF2p
    rate (FilterAngularVelocity) and the D-term AlphaFilter on the backward difference of the
    filtered rate (FilterAngularAcceleration). The first sample after `reset` is ResetFilters'
    (from a sample s): LowPassFilter2p::reset(s) sets the delay elements to s / (1 + a1 + a2)
    (s itself where that is not finite or 1 + a1 + a2 <= FLT_EPSILON) and applies s once, the
    derivative's previous sample is s and its AlphaFilter state 0; then s is filtered as any
    sample (its derivative is PX4's float32 (y - s) / dt, not an exact 0)."""
    b0 = f32(Q.lpf[0])
    b1 = f32(Q.lpf[1])
    b2 = f32(Q.lpf[2])
    a1 = f32(Q.lpf[3])
    a2 = f32(Q.lpf[4])
    inv_dt = f32(1.0) / f32(Q.raw_dt)
    al = f32(Q.dgyro_alpha)
    first = not X.has_prev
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
            d1 = f32(X.lpf_d1[k])
            d2 = f32(X.lpf_d2[k])
            prev = f32(X.rate_prev[k])
            acc_f = f32(X.accel_f[k])
        d0 = s - d1 * a1 - d2 * a2
        y = d0 * b0 + d1 * b1 + d2 * b2
        acc = (y - prev) * inv_dt
        acc_f = acc_f + al * (acc - acc_f)
        X.lpf_d2[k] = float(d1)
        X.lpf_d1[k] = float(d0)
        X.accel_f[k] = float(acc_f)
        X.rate_prev[k] = float(y)
        X.rate_f[k] = float(y)
    X.has_prev = True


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
    u = X.u
    vr = np.empty(4)
    vp = np.empty(4)
    vy = np.empty(4)
    vt = np.empty(4)
    for i in range(4):
        m = 4 * i
        vr[i] = Q.mix[m + ROLL]
        vp[i] = Q.mix[m + PITCH]
        vy[i] = Q.mix[m + YAW]
        vt[i] = -Q.mix[m + THRUST]          # PX4's THRUST_Z column: thrust_body z = -thrust
    mode = Q.airmode
    for i in range(4):
        u[i] = vr[i] * tr + vp[i] * tp - vt[i] * thrust
        if mode == AIRMODE_YAW:
            u[i] += vy[i] * ty
    if mode == AIRMODE_YAW:
        _desaturate(u, vt, 0.0, 1.0, False)
        _desaturate(u, vy, 0.0, 1.0, False)
    else:
        if mode == AIRMODE_ROLL_PITCH:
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
            ach += Q.eff_n[4 * a + i] * u[i]
        X.unalloc[a] = (tr if a == 0 else (tp if a == 1 else ty)) - ach


thrust_curve = _jit(AF.thrust_curve)
thrust_curve_inverse = _jit(AF.thrust_curve_inverse)


@_jit
def rate_control(X, Q, landed, dt_s):
    """RateControl::update for one tick of dt_s seconds (MulticopterRateControl::Run's dt), then
    the yaw torque low-pass (_output_lpf_yaw.update(torque, dt)): PID with feed-forward on the
    filtered rate and acceleration against the held setpoint -> X.torque_n (roll, pitch: the
    output; yaw unfiltered) and X.yaw_tq_f; the integrator, not while landed, with the rate
    error clipped by the saturation flags it holds (X.sat_pos / X.sat_neg)."""
    for k in range(3):
        sp = X.rate_sp[k]
        e = sp - X.rate_f[k]
        tq = Q.kp[k] * e + X.integ[k] - Q.kd[k] * X.accel_f[k] + Q.kff[k] * sp
        X.torque_n[k] = tq
        if not landed:
            if X.sat_pos[k] != 0.0:
                e = min(e, 0.0)
            if X.sat_neg[k] != 0.0:
                e = max(e, 0.0)
            f = e / I_FACTOR_RATE_RAD_S
            f = max(0.0, 1.0 - f * f)
            ri = X.integ[k] + f * Q.ki[k] * e * dt_s
            if math.isfinite(ri):
                lim = Q.int_lim[k]
                X.integ[k] = min(max(ri, -lim), lim)
    den = Q.yaw_tq_tau + dt_s
    if den > FLT_EPSILON:                   # AlphaFilter::setParameters keeps alpha otherwise
        ty = X.torque_n[2]
        X.yaw_tq_f += dt_s / den * (ty - X.yaw_tq_f)


@_jit
def allocator_status(X):
    """The saturation flags of MulticopterRateControl from the allocator's unallocated torque
    (ControlAllocator::publish_control_allocator_status -> torque_setpoint_achieved =
    |unallocated|^2 < 1e-6; positive / negative beyond +-FLT_EPSILON) into X.ca_pos / X.ca_neg."""
    un2 = 0.0
    for k in range(3):
        un2 += X.unalloc[k] * X.unalloc[k]
    achieved = un2 < TORQUE_ACHIEVED_SQ
    for k in range(3):
        un = X.unalloc[k]
        X.ca_pos[k] = 1.0 if (not achieved and un > SATURATION_EPS) else 0.0
        X.ca_neg[k] = 1.0 if (not achieved and un < -SATURATION_EPS) else 0.0


@_jit
def publish_status(X, Q, dt_s):
    """ControlAllocator's status period: control_allocator_status is published on the first tick
    and then once at least Q.ca_period_us (CONTROL_ALLOCATOR_STATUS_PERIOD_S) have passed since
    the last one (integer microseconds, as hrt time; dt_s of this tick counted in); the rate
    controller takes the published flags at its next run and holds them in between."""
    if X.ca_published:
        X.ca_age_us += float(round(dt_s * 1e6))
        if X.ca_age_us < Q.ca_period_us:
            return
    X.ca_published = True
    X.ca_age_us = 0.0
    for k in range(3):
        X.sat_pos[k] = X.ca_pos[k]
        X.sat_neg[k] = X.ca_neg[k]


@_jit
def rate_step(X, Q, gyro_landed, armed, dt_s):
    """One rate-loop tick of dt_s seconds (MulticopterRateControl::Run at IMU_GYRO_RATEMAX; the
    plant passes its gyro period): `rate_control`, allocation of the roll / pitch torque, the
    filtered yaw torque and the held thrust, the allocator's flags (`allocator_status`) published
    at its period (`publish_status`), and the motor commands x (THR_MDL_FAC) into X. Disarmed:
    integrator, flags, outputs to zero (resetIntegral), the status published at the next tick."""
    if not armed:
        for k in range(3):
            X.integ[k] = 0.0
            X.torque_n[k] = 0.0
            X.sat_pos[k] = 0.0
            X.sat_neg[k] = 0.0
            X.ca_pos[k] = 0.0
            X.ca_neg[k] = 0.0
        X.yaw_tq_f = 0.0
        X.ca_published = False
        X.ca_age_us = 0.0
        for i in range(4):
            X.u[i] = 0.0
            X.x[i] = 0.0
        return
    rate_control(X, Q, gyro_landed, dt_s)
    allocate(X, Q, X.torque_n[0], X.torque_n[1], X.yaw_tq_f, X.thrust_sp)
    allocator_status(X)
    publish_status(X, Q, dt_s)
    motor_commands(X, Q)


@_jit
def motor_commands(X, Q):
    """FunctionMotors::updateValues: the motor commands x from the thrust fractions u
    (THR_MDL_FAC)."""
    fac = Q.thr_mdl_fac
    for i in range(4):
        X.x[i] = thrust_curve_inverse(X.u[i], fac)


@_jit
def allocated_thrust(X, Q):
    """The normalised collective thrust the motors' thrust fractions u give (the allocator's
    model): lower than the setpoint when desaturation cut it."""
    t = 0.0
    for i in range(4):
        t += Q.eff_n[4 * THRUST + i] * X.u[i]
    return t


@_jit
def motor_wrench(X, Q):
    """The rotors' physical output at the motor commands x: (thrust N up, roll, pitch, yaw N m,
    body FRD), each rotor at CT c(x), c the motors' true curve."""
    a = Q.motor_curve
    out0 = 0.0
    out1 = 0.0
    out2 = 0.0
    out3 = 0.0
    for i in range(4):
        c = thrust_curve(X.x[i], a)
        out0 += Q.eff[4 * THRUST + i] * c
        out1 += Q.eff[4 * ROLL + i] * c
        out2 += Q.eff[4 * PITCH + i] * c
        out3 += Q.eff[4 * YAW + i] * c
    return out0, out1, out2, out3
