"""sitl_plant.sensors: seeded noise statistics, determinism, stream independence, the force
sensor's delay buffer and sign convention."""

from __future__ import annotations

import math
import statistics
from types import SimpleNamespace

import pytest

from aerotool.mission.model import G_M_S2, Mission
from aerotool.sitl_plant.physics import Physics
from aerotool.sitl_plant.sensors import Sensors


def mission(**sensors):
    return Mission().replace("sensors", **sensors)


def fake_phys(t=0.0):
    """A stand-in with just the attributes the sensors read (a tumbling, pushed state)."""
    ang = 0.4
    q = (math.cos(ang / 2), math.sin(ang / 2) * 0.6, 0.0, math.sin(ang / 2) * 0.8)
    return SimpleNamespace(
        pos=[1.0, -2.0, -3.0], vel=[0.5, 0.1, -0.2], quat=list(q), omega=[0.3, -0.2, 0.1],
        specific_force_frd_m_s2=[0.1, -0.2, -9.7],
        contact_force_frd_n=[-4.0 + t, 0.5 * t, 2.0], contact_force_ned_n=[0.0, 0.0, 0.0])


def std_ok(samples, truth, sigma, rel=0.03):
    err = [s - truth for s in samples]
    n = len(err)
    assert abs(statistics.fmean(err)) < 5.0 * sigma / math.sqrt(n)
    assert statistics.pstdev(err) == pytest.approx(sigma, rel=rel)


N = 20000


def test_imu_noise_statistics_and_rest_reading():
    m = mission(gyro_noise_rad_s=0.002, accel_noise_m_s2=0.02)
    phys = Physics(m)                      # at rest on the ground
    sens = Sensors(m)
    gyro, accel = zip(*(sens.imu(phys) for _ in range(N)))
    for axis in range(3):
        std_ok([g[axis] for g in gyro], 0.0, 0.002)
        std_ok([a[axis] for a in accel], (0.0, 0.0, -G_M_S2)[axis], 0.02)


def test_estimate_noise_statistics():
    m = mission(position_noise_m=0.05, velocity_noise_m_s=0.02, rate_noise_rad_s=0.01,
                attitude_noise_rad=0.01)
    phys = fake_phys()
    sens = Sensors(m)
    out = [sens.estimate(phys) for _ in range(N)]
    for axis in range(3):
        std_ok([o[0][axis] for o in out], phys.pos[axis], 0.05)
        std_ok([o[1][axis] for o in out], phys.vel[axis], 0.02)
        std_ok([o[3][axis] for o in out], phys.omega[axis], 0.01)
    # attitude: a small rotation with N(0, s) components per axis: E[angle^2] = 3 s^2
    q0 = phys.quat
    angles2 = []
    for o in out:
        q = o[2]
        assert sum(c * c for c in q) == pytest.approx(1.0, abs=1e-12)
        dot = abs(sum(q[i] * q0[i] for i in range(4)))
        angles2.append((2.0 * math.acos(min(1.0, dot))) ** 2)
    assert statistics.fmean(angles2) == pytest.approx(3 * 0.01 ** 2, rel=0.03)


def test_attitude_noise_is_a_small_rotation():
    m = mission(attitude_noise_rad=0.05)
    phys = fake_phys()
    sens = Sensors(m)
    qw, qx, qy, qz = phys.quat
    for _ in range(50):
        q = sens.estimate(phys)[2]
        # dq = q0^-1 (x) q must be a small rotation (w close to 1)
        dw = qw * q[0] + qx * q[1] + qy * q[2] + qz * q[3]
        assert 0.99 < abs(dw) <= 1.0 + 1e-12


def test_zero_noise_returns_the_truth_exactly():
    m = mission(gyro_noise_rad_s=0.0, accel_noise_m_s2=0.0, force_noise_n=0.0,
                torque_noise_nm=0.0)
    phys = fake_phys()
    sens = Sensors(m)
    assert sens.imu(phys) == (tuple(phys.omega), tuple(phys.specific_force_frd_m_s2))
    assert sens.estimate(phys) == (tuple(phys.pos), tuple(phys.vel), tuple(phys.quat),
                                   tuple(phys.omega))
    assert sens.wrench(phys, 123) == (123, tuple(phys.contact_force_frd_n), (0.0, 0.0, 0.0))


def test_wrench_noise_and_bias_statistics():
    m = mission(force_noise_n=0.05, torque_noise_nm=0.005, force_bias_n=(0.3, -0.2, 0.1))
    phys = fake_phys()
    sens = Sensors(m)
    out = [sens.wrench(phys, k) for k in range(N)]
    for axis in range(3):
        std_ok([o[1][axis] for o in out], phys.contact_force_frd_n[axis] + (0.3, -0.2, 0.1)[axis],
               0.05)
        std_ok([o[2][axis] for o in out], 0.0, 0.005)


def _sequence(sens, phys, n=200):
    return [(sens.imu(phys), sens.estimate(phys), sens.wrench(phys, k * 1000)) for k in range(n)]


def test_same_seed_same_numbers_other_seed_other_numbers():
    m = mission(position_noise_m=0.01, attitude_noise_rad=0.01)
    phys = fake_phys()
    a = _sequence(Sensors(m, seed=5), phys)
    b = _sequence(Sensors(m, seed=5), phys)
    c = _sequence(Sensors(m, seed=6), phys)
    assert a == b
    assert all(x[0][0] != y[0][0] for x, y in zip(a, c))
    # the seed defaults to the mission's
    assert _sequence(Sensors(mission(seed=5, position_noise_m=0.01, attitude_noise_rad=0.01)),
                     phys) == a


def test_changing_one_sensor_never_changes_another_stream():
    phys = fake_phys()
    base = Sensors(mission(accel_noise_m_s2=0.02, force_noise_n=0.05))
    other = Sensors(mission(accel_noise_m_s2=0.5, force_noise_n=0.0, position_noise_m=0.1))
    g1, g2, f1, f2 = [], [], [], []
    for k in range(300):
        g1.append(base.imu(phys)[0])
        g2.append(other.imu(phys)[0])
        if k % 3 == 0:                       # the other samples its estimate in between
            other.estimate(phys)
        base_w = base.wrench(phys, k)
        f1.append(base_w[2])
        f2.append(other.wrench(phys, k)[2])
    assert g1 == g2                          # gyro unchanged by accel / position noise
    assert f1 == f2                          # torque channel unchanged by the force noise
    assert base.imu(phys)[1] != other.imu(phys)[1]


def test_delay_returns_the_newest_sample_at_least_that_old():
    delay_s = 0.01
    m_now, m_late = mission(force_delay_s=0.0), mission(force_delay_s=delay_s)
    now, late = Sensors(m_now), Sensors(m_late)
    fresh = []
    for k in range(100):
        t_us = 1000 * k
        phys = fake_phys(t=k * 1e-3)
        fresh.append(now.wrench(phys, t_us))
        got = late.wrench(phys, t_us)
        if k >= 10:
            assert got == fresh[k - 10]      # same stream, same sample: the one 10 ms old
            assert t_us - got[0] == 10000
        else:
            assert got == fresh[0]           # nothing that old yet: the oldest, honestly stamped
    # a delay that is not a multiple of the call period: the newest sample >= 2.5 ms old
    late = Sensors(mission(force_delay_s=0.0025))
    for k in range(20):
        got = late.wrench(fake_phys(t=k * 1e-3), 1000 * k)
        if k >= 3:
            assert got[0] == 1000 * (k - 3)


def test_pushing_into_the_wall_reads_a_positive_normal_force():
    m = Mission().replace("sensors", force_noise_n=0.0, torque_noise_nm=0.0)
    phys = Physics(m)
    sens = Sensors(m)
    phys.reset((1.0 - 0.35 - 0.001, 0.0, -1.5), (1.0, 0.0, 0.0, 0.0))
    phys.external_force_ned_n = [6.0, 0.0, 0.0]               # push the tool into the wall
    mg = m.vehicle.mass_kg * G_M_S2
    for k in range(2000):
        tau = phys.contact_torque_frd_nm
        q, w = phys.quat, phys.omega
        phys.step(mg, [-tau[i] - 4.0 * q[i + 1] - 0.3 * w[i] for i in range(3)], 1e-3)
        t, f_frd, torque = sens.wrench(phys, 1000 * k)
    r = phys.rotation()
    f_world = [sum(r[i][j] * f_frd[j] for j in range(3)) for i in range(3)]
    n = phys.normal_ned
    fh = sum(n[i] * f_world[i] for i in range(3))
    assert fh > 0.0                                            # THEORY 3.4: f_h >= 0 in contact
    assert fh == pytest.approx(6.0, rel=1e-3)
    assert f_world == pytest.approx(phys.contact_force_ned_n, abs=1e-12)
    assert torque == (0.0, 0.0, 0.0)                            # point contact: tau_e = 0


def test_real_plant_accel_at_rest_on_the_ground():
    m = Mission()
    phys = Physics(m)
    sens = Sensors(m)
    acc = [sens.imu(phys)[1] for _ in range(2000)]
    mean = [statistics.fmean(a[i] for a in acc) for i in range(3)]
    assert mean == pytest.approx([0.0, 0.0, -G_M_S2], abs=4 * m.sensors.accel_noise_m_s2 / 44)
