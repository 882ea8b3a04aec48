"""PX4's gyro filter and rate controller as the plant runs them (sitl_plant/px4.py), and the
offboard's inversion of it (offboard/px4_model.py), on a rigid body with no tool."""

import copy
import math

import numpy as np
import pytest

from aerotool.mission import airframe as AF
from aerotool.mission.model import parse_mission
from aerotool.offboard import px4_model as PM
from aerotool.sitl_plant import px4 as X4

PHYS_HZ = 1000
RATE_DT = 1.0 / 500     # the default IMU_GYRO_RATEMAX's gyro period, s


def _setup(**px4):
    m = parse_mission("", "<t>")
    if px4:
        m = m.replace("px4", **px4)
    return m, X4.setup(m, PHYS_HZ)[0], X4.new_state()[0]


def test_gyro_lowpass_passes_dc_and_halves_power_at_cutoff():
    m, Q, X = _setup()
    X4.gyro_sample(X, Q, 0.7, -0.2, 0.1)
    # reset to the sample, to PX4's float32 rounding of s / (1 + a1 + a2) (1 + a1 + a2 ~ 0.05)
    assert X.rate_f == pytest.approx([0.7, -0.2, 0.1], rel=1e-5)
    fc = m.px4.IMU_GYRO_CUTOFF
    _, Q, X = _setup()
    peak = 0.0
    for j in range(4000):
        s = math.sin(2 * math.pi * fc * j / PHYS_HZ)
        X4.gyro_sample(X, Q, s, 0.0, 0.0)
        if j > 2000:
            peak = max(peak, abs(X.rate_f[0]))
    assert peak == pytest.approx(math.sqrt(0.5), abs=0.01)      # Butterworth: -3 dB at cutoff


def test_angular_acceleration_is_the_filtered_derivative():
    _, Q, X = _setup(IMU_GYRO_CUTOFF=0.0, IMU_DGYRO_CUTOFF=0.0)
    for j in range(10):
        X4.gyro_sample(X, Q, 0.5 * j / PHYS_HZ, 0.0, 0.0)      # a ramp of 0.5 rad/s^2
    assert X.accel_f[0] == pytest.approx(0.5, rel=1e-5)     # PX4's float32


def test_pid_output_and_integrator_follow_px4():
    m, Q, X = _setup(IMU_GYRO_CUTOFF=0.0, IMU_DGYRO_CUTOFF=0.0)
    p = m.px4
    X4.gyro_sample(X, Q, 0.0, 0.0, 0.0)
    e = 0.05
    X.rate_sp[:] = (e, 0.0, 0.0)
    X.thrust_sp = 0.5
    X4.rate_step(X, Q, 0.0, 1.0, RATE_DT)
    assert X.torque_n[0] == pytest.approx(p.MC_ROLLRATE_K * p.MC_ROLLRATE_P * e)
    f = 1.0 - (e / math.radians(400.0)) ** 2                     # PX4's i_factor
    dt = 1.0 / p.IMU_GYRO_RATEMAX
    assert X.integ[0] == pytest.approx(f * p.MC_ROLLRATE_I * e * dt)
    X4.rate_step(X, Q, 0.0, 1.0, RATE_DT)                        # the integral enters next tick
    assert X.torque_n[0] == pytest.approx(p.MC_ROLLRATE_P * e + f * p.MC_ROLLRATE_I * e * dt)
    for _ in range(12000):
        X4.rate_step(X, Q, 0.0, 1.0, RATE_DT)
    assert X.integ[0] == pytest.approx(p.MC_RR_INT_LIM)      # clamped at MC_RR_INT_LIM
    held = X.integ[0]
    X.rate_sp[0] = -e
    X4.rate_step(X, Q, 1.0, 1.0, RATE_DT)                        # landed: frozen, not reset
    assert X.integ[0] == held
    X4.rate_step(X, Q, 0.0, 0.0, RATE_DT)                        # disarmed: reset, motors off
    assert X.integ[0] == 0.0 and all(x == 0.0 for x in X.x)


def test_saturated_motors_stop_the_integrator():
    """The allocator's unallocated torque clips the rate error the integrator sees (PX4's
    saturation feedback): pushing roll into saturated motors does not wind up."""
    _, Q, X = _setup(IMU_GYRO_CUTOFF=0.0, IMU_DGYRO_CUTOFF=0.0)
    X4.gyro_sample(X, Q, 0.0, 0.0, 0.0)
    X.rate_sp[0] = 2.0                  # K P e = 1.8: beyond the motors at thrust 0.5
    X.thrust_sp = 0.5
    for _ in range(100):
        X4.rate_step(X, Q, 0.0, 1.0, RATE_DT)
    assert X.sat_pos[0] == 1.0 and X.unalloc[0] > 0.0
    assert X.integ[0] < 0.01            # one tick's worth, then clipped


def test_lowpass_is_off_at_or_above_half_the_gyro_rate():
    """LowPassFilter2p::set_cutoff_frequency disables the filter (output = input) at a cutoff
    <= 0 or >= half the rate; just below it filters (and stays stable, in float32)."""
    off = (1.0, 0.0, 0.0, 0.0, 0.0)
    for fc in (500.0, 600.0, 1e4, 0.0, -3.0, math.nan, math.inf):
        assert X4.lpf2p_coefficients(1000.0, fc) == off
    assert X4.lpf2p_coefficients(0.0, 40.0) == off
    assert X4.lpf2p_coefficients(1000.0, 499.0) != off
    rng = np.random.default_rng(3)
    for fc, bound in ((600.0, None), (499.0, 50.0)):
        _, Q, X = _setup(IMU_GYRO_CUTOFF=fc)
        for s in rng.uniform(-1.0, 1.0, 2000):
            X4.gyro_sample(X, Q, s, -s, 0.5 * s)
            if bound is None:        # off: the sample itself (the replica reached 1e56 here)
                assert X.rate_f[:] == pytest.approx(
                    [s, -s, 0.5 * s], rel=1e-7, abs=1e-7)
            else:
                assert abs(X.rate_f[0]) < bound


def test_lowpass_cutoff_is_at_least_a_thousandth_of_the_rate():
    assert X4.lpf2p_coefficients(1000.0, 0.5) == X4.lpf2p_coefficients(1000.0, 1.0)
    assert X4.lpf2p_coefficients(1000.0, 0.5) != X4.lpf2p_coefficients(1000.0, 1.5)


def test_dterm_filter_passes_through_where_alphafilter_refuses_the_cutoff():
    for fc in (500.0, 600.0, 0.0, -1.0):
        assert X4.dgyro_alpha(1000.0, fc) == 1.0
    assert X4.dgyro_alpha(1000.0, 20.0) == pytest.approx(
        0.001 / (0.001 + 1.0 / (2.0 * math.pi * 20.0)), rel=1e-6)
    _, Q, X = _setup(IMU_GYRO_CUTOFF=0.0, IMU_DGYRO_CUTOFF=600.0)
    X4.gyro_sample(X, Q, 0.0, 0.0, 0.0)
    X4.gyro_sample(X, Q, 0.3, 0.0, 0.0)                      # a step: the raw derivative
    assert X.accel_f[0] == pytest.approx(0.3 * PHYS_HZ, rel=1e-6)


def test_first_sample_resets_the_filters_as_px4():
    """ResetFilters from the first sample s: delay elements s / (1 + a1 + a2), one apply(s); the
    derivative's previous sample s, its filter state 0; then s filtered as any sample."""
    _, Q, X = _setup()
    b0, b1, b2, a1, a2 = (np.float32(v) for v in Q.lpf)
    s = np.float32(0.7)
    d = s / (np.float32(1.0) + a1 + a2)
    d0 = s - d * a1 - d * a2
    e0 = s - d0 * a1 - d * a2
    y = e0 * b0 + d0 * b1 + d * b2
    X4.gyro_sample(X, Q, 0.7, 0.0, 0.0)
    assert X.rate_f[0] == float(y) and X.lpf_d1[0] == float(e0)
    assert X.lpf_d2[0] == float(d0)
    acc = (y - s) * (np.float32(1.0) / np.float32(1.0 / PHYS_HZ))
    assert X.accel_f[0] == float(np.float32(Q.dgyro_alpha) * acc)
    assert abs(X.accel_f[0]) < 1e-2                        # float32 rounding, not a kick


def test_rate_step_integrates_over_the_dt_it_is_given():
    m, Q, X = _setup(IMU_GYRO_CUTOFF=0.0, IMU_DGYRO_CUTOFF=0.0, MC_YAW_TQ_CUTOFF=2.0)
    X4.gyro_sample(X, Q, 0.0, 0.0, 0.0)
    X.rate_sp[:] = (0.05, 0.0, 0.1)
    X.thrust_sp = 0.5
    Y = copy.deepcopy(X)
    X4.rate_step(X, Q, 0.0, 1.0, 0.001)
    X4.rate_step(Y, Q, 0.0, 1.0, 0.004)
    assert Y.integ[0] == pytest.approx(4.0 * X.integ[0], rel=1e-12) and X.integ[0] > 0
    tau = 1.0 / (2.0 * math.pi * 2.0)                         # MC_YAW_TQ_CUTOFF's low-pass
    for Z, dt in ((X, 0.001), (Y, 0.004)):
        assert Z.yaw_tq_f == pytest.approx(dt / (tau + dt) * Z.torque_n[2])


def test_saturation_flags_reach_the_rate_controller_every_5_ms():
    """control_allocator_status at most every CONTROL_ALLOCATOR_STATUS_PERIOD_S: at 500 Hz on
    ticks 0, 3, 6, ...; the rate controller holds the last flags in between."""
    assert X4.CONTROL_ALLOCATOR_STATUS_PERIOD_S == 0.005
    _, Q, X = _setup(IMU_GYRO_CUTOFF=0.0, IMU_DGYRO_CUTOFF=0.0)
    X4.gyro_sample(X, Q, 0.0, 0.0, 0.0)
    X.thrust_sp = 0.5
    held, now = [], []
    for tick in range(8):
        X.rate_sp[0] = 2.0 if tick in (0, 4) else 0.0      # saturating roll on ticks 0, 4
        X4.rate_step(X, Q, 0.0, 1.0, RATE_DT)
        held.append(X.sat_pos[0])
        now.append(X.ca_pos[0])
    assert now == [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]   # the allocator, every tick
    assert held == [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # published on ticks 0, 3, 6
    Q.ca_period_us = 0.0                                # no period: every tick
    X4.rate_step(X, Q, 0.0, 1.0, RATE_DT)
    X.rate_sp[0] = 2.0
    X4.rate_step(X, Q, 0.0, 1.0, RATE_DT)
    assert X.sat_pos[0] == 1.0


def _step_response(step=0.2, T=0.3, **px4):
    m, Q, X = _setup(**px4)
    J = m.vehicle.inertia_kg_m2
    w = [0.0, 0.0, 0.0]
    X.thrust_sp = 0.49
    X.rate_sp[0] = step
    n_rate = PHYS_HZ // m.px4.IMU_GYRO_RATEMAX
    ys = []
    for j in range(int(T * PHYS_HZ)):
        X4.gyro_sample(X, Q, *w)
        if j % n_rate == 0:
            X4.rate_step(X, Q, 0.0, 1.0, RATE_DT)
        _, tx, ty, tz = X4.motor_wrench(X, Q)
        for k, t in enumerate((tx, ty, tz)):
            w[k] += t / J[k] / PHYS_HZ
        ys.append(w[0])
    ys = np.array(ys)
    rise_ms = float(np.argmax(ys >= 0.9 * step))
    return rise_ms, float(ys.max() / step - 1.0), float(ys[-1] / step)


def test_tuned_airframe_responds_fast_and_flat():
    rise_ms, overshoot, final = _step_response()
    assert rise_ms <= 20.0 and overshoot < 0.05 and final == pytest.approx(1.0, abs=0.03)


def test_stock_gains_are_slow_on_this_airframe():
    rise_ms, _, _ = _step_response(MC_ROLLRATE_P=0.15, MC_ROLLRATE_I=0.2, MC_ROLLRATE_D=0.003)
    assert rise_ms > 100.0


def test_thrust_mapping_through_the_hover_point():
    assert PM.thrust_mapping_factor(0.49, 0.49) == 0.0
    for hover, frac in ((0.6, 0.49), (0.4, 0.49)):
        a = PM.thrust_mapping_factor(hover, frac)
        assert AF.thrust_curve(hover, a) == pytest.approx(frac)
        for lam in (3.0, 14.7, 25.0):
            u = PM.thrust_norm(lam, 30.0, a)
            assert 30.0 * AF.thrust_curve(u, a) == pytest.approx(lam, rel=1e-9)


def _track(compensate: bool, tau_c=(0.0, 1.2, -0.1), T=2.0, rate_hz=100, **px4):
    """Rigid body + PX4 rate loop driven by the offboard's inversion at rate_hz: the offboard
    wants omega_d(t) = 0.5 sin(2 t) on pitch while a constant contact torque acts."""
    m, Q, X = _setup(**px4)
    p = m.px4
    J = m.vehicle.inertia_kg_m2
    kc = PM.inversion_constants(m)
    state = (0.0,) * 6
    w = [0.0, 0.0, 0.0]
    X.thrust_sp = 0.55
    n_rate = PHYS_HZ // p.IMU_GYRO_RATEMAX
    n_ctl = PHYS_HZ // rate_hz
    err = []
    for j in range(int(T * PHYS_HZ)):
        t = j / PHYS_HZ
        if j % n_ctl == 0:
            wd = (0.0, 0.5 * math.sin(2 * t), 0.0)
            wdot = (0.0, 1.0 * math.cos(2 * t), 0.0)
            tc = tau_c if compensate else (0.0, 0.0, 0.0)
            out = PM.rate_inversion(kc, *wd, *wdot, *w, *tc, *state, 1.0 / rate_hz, 1.0 / rate_hz)
            X.rate_sp[:] = out[:3]
            state = out[3:]
            if t > 0.5:
                err.append(abs(w[1] - wd[1]))
        X4.gyro_sample(X, Q, *w)
        if j % n_rate == 0:
            X4.rate_step(X, Q, 0.0, 1.0, RATE_DT)
        _, tx, ty, tz = X4.motor_wrench(X, Q)
        for k, tq in enumerate((tx, ty, tz)):
            w[k] += (tq + tau_c[k]) / J[k] / PHYS_HZ
    return max(err)


def test_inversion_tracks_the_wanted_rate_through_px4_with_a_contact_torque():
    assert _track(True) < 0.02
    assert _track(False) > 0.2            # PX4's integrator (limit 0.3 = 0.9 N m) cannot hold it


def test_inversion_works_with_stock_gains_too():
    stock = dict(MC_ROLLRATE_P=0.15, MC_ROLLRATE_I=0.2, MC_ROLLRATE_D=0.003,
                 MC_PITCHRATE_P=0.15, MC_PITCHRATE_I=0.2, MC_PITCHRATE_D=0.003)
    assert _track(True, **stock) < 0.03
