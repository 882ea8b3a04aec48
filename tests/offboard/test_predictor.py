"""Latency compensation (offboard.predictor): the TIMESYNC latency estimate and the forward model,
held against the plant's own physics and rate loop."""

import math

import pytest

from aerotool.mission.model import G_M_S2, load_mission, default_mission_path
from aerotool.offboard.core import Sample
from aerotool.offboard.predictor import LatencyEstimate, Predictor
from aerotool.sitl_plant.core import PlantCore
from paper_loop import paper_loop

PERIOD_US = 4000


def _sample(t_us=1_000_000, p=(0.0, 0.0, -1.0), v=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0),
            w=(0.0, 0.0, 0.0), f=(0.0, 0.0, 0.0), landed=False, armed=True):
    return Sample(t_us=t_us, position_ned_m=p, velocity_ned_m_s=v, quaternion_wxyz=q,
                  body_rates_frd_rad_s=w, wrench_time_us=t_us - 8000, force_frd_n=f,
                  torque_frd_nm=(0.0, 0.0, 0.0), armed=armed, mode="OFFBOARD", landed=landed)


def test_latency_estimate_is_the_median_in_control_periods_and_rejects_nonsense():
    le = LatencyEstimate(PERIOD_US, window=5)
    assert le.tau_us == 0 and le.steps == 0
    for tau_us in (40_000, 40_000, 44_000, 40_000, 120_000):     # one outlier
        assert le.add(10**9 + tau_us * 1000, 10**9)
    assert le.tau_us == 40_000 and le.steps == 10
    assert not le.add(10**9, 10**9 + 1000)          # an answer from before the request
    assert not le.add(3 * 10**9, 10**9)             # 2 s: not a latency
    assert le.tau_us == 40_000


def test_nothing_is_predicted_without_latency_history_or_airborne_state():
    pr = Predictor(1.5, G_M_S2, 30.0, PERIOD_US)
    s = _sample()
    assert pr.predict(s, 10) is s                    # no setpoint sent yet
    pr.record(s.t_us - 40_000, (0.0, 0.0, 0.0), 0.5)
    assert pr.predict(s, 0) is s
    assert pr.predict(_sample(landed=True), 10).t_us == 1_000_000
    assert pr.predict(_sample(armed=False), 10).t_us == 1_000_000


def test_hover_stays_put_and_free_fall_falls():
    m, lam_max = 1.5, 30.0
    pr = Predictor(m, G_M_S2, lam_max, PERIOD_US)
    s = _sample()
    for k in range(20):
        pr.record(s.t_us - (20 - k) * PERIOD_US, (0.0, 0.0, 0.0), m * G_M_S2 / lam_max)
    h = pr.predict(s, 10)
    assert h.t_us == s.t_us + 40_000
    assert max(abs(a - b) for a, b in zip(h.position_ned_m, s.position_ned_m)) < 1e-12
    pr2 = Predictor(m, G_M_S2, lam_max, PERIOD_US)
    for k in range(20):
        pr2.record(s.t_us - (20 - k) * PERIOD_US, (0.0, 0.0, 0.0), 0.0)
    ff = pr2.predict(s, 10)
    assert ff.position_ned_m[2] - s.position_ned_m[2] == pytest.approx(0.5 * G_M_S2 * 0.04 ** 2)
    assert ff.velocity_ned_m_s[2] == pytest.approx(G_M_S2 * 0.04)


def test_drag_brakes_a_coasting_vehicle_exactly():
    """Hover thrust, moving at 2 m/s north: dv/dt = -(k / m) v, v = v0 exp(-k t / m)."""
    m, lam_max, k = 1.5, 30.0, 1.0
    pr = Predictor(m, G_M_S2, lam_max, PERIOD_US, drag_n_s_m=k)
    s = _sample(v=(2.0, 0.0, 0.0))
    for j in range(20):
        pr.record(s.t_us - (20 - j) * PERIOD_US, (0.0, 0.0, 0.0), m * G_M_S2 / lam_max)
    out = pr.predict(s, 10)
    c = k / m
    assert out.velocity_ned_m_s[0] == pytest.approx(2.0 * math.exp(-c * 0.04), rel=1e-12)
    assert out.position_ned_m[0] == pytest.approx(2.0 * (1 - math.exp(-c * 0.04)) / c,
                                                  rel=1e-12)
    assert out.position_ned_m[2] == pytest.approx(-1.0, abs=1e-12)
    bare = Predictor(m, G_M_S2, lam_max, PERIOD_US)
    for rec in pr.sent:
        bare.sent.append(rec)
    assert bare.predict(s, 10).position_ned_m[0] == pytest.approx(0.08, rel=1e-12)


def test_the_setpoint_the_autopilot_holds_is_used_when_one_is_missing():
    pr = Predictor(1.5, G_M_S2, 30.0, PERIOD_US)
    s = _sample()
    pr.record(s.t_us - 10 * PERIOD_US, (0.0, 0.0, 1.0), 0.5)     # yaw 1 rad/s, then nothing
    y = pr.predict(s, 10)
    yaw = 2 * math.atan2(y.quaternion_wxyz[3], y.quaternion_wxyz[0])
    # first period ramps 0 -> 1 rad/s (half a period's worth), then nine at 1 rad/s
    assert yaw == pytest.approx(0.5 * 0.004 + 9 * 0.004, rel=1e-9)
    assert y.body_rates_frd_rad_s == (0.0, 0.0, 1.0)


def test_prediction_matches_the_plant_over_40_ms_of_aggressive_setpoints():
    """The model against sitl_plant: rate loop (18), RK4 physics, thrust along -z body."""
    mission = paper_loop(load_mission(default_mission_path()))
    mission = mission.replace("plant", start="hover", start_position_ned_m=(0.0, 0.0, -2.0))
    mission = mission.replace("sensors", gyro_noise_rad_s=0.0, accel_noise_m_s2=0.0)
    # with the vehicle's drag (SIH's 1 N s/m, 0.025 N m s by default): the predictor models
    # the linear drag (without it 0.27 mm off over these 40 ms); the angular damping not
    assert mission.vehicle.drag_n_s_m > 0.0 and mission.vehicle.angular_damping_nm_s_rad > 0.0
    core = PlantCore(mission, seed=1)
    hover = 1.5 * G_M_S2 / 30.0
    for _ in range(500):        # 2 s: the estimate has converged; >= 1 s of setpoints: OFFBOARD
        core.setpoint(0.0, 0.0, 0.0, hover, core.t_us // 1000)
        core.step()
    result, _ = core.command(176, (1.0, 6.0, 0.0))
    assert result == 0 and core.telemetry().mode == "OFFBOARD"

    def sp(j):        # a wiggle from rest: rates up to 1.5 rad/s, within the torque limits
        return ((1.5 * math.sin(0.05 * j), 1.0 * math.sin(0.07 * j), 0.5 * math.sin(0.03 * j)),
                hover * (1.0 + 0.3 * math.sin(0.1 * j)))

    n, steps = 10, 150
    t0 = core.t_us
    pr = Predictor(1.5, G_M_S2, 30.0, PERIOD_US, history=steps + n,
                   drag_n_s_m=mission.vehicle.drag_n_s_m)
    for j in range(steps + n):       # sp(j) acts in period j: it answered the sample n periods ago
        pr.record(t0 + (j - n) * PERIOD_US, *sp(j))
    predicted, flown = {}, {}
    for j in range(steps):
        tel = core.telemetry()
        flown[j] = tel
        if j >= 2:
            s = Sample(t_us=tel.t_us, position_ned_m=tuple(tel.position_ned_m),
                       velocity_ned_m_s=tuple(tel.velocity_ned_m_s),
                       quaternion_wxyz=tuple(tel.quaternion_wxyz),
                       body_rates_frd_rad_s=tuple(tel.body_rates_frd_rad_s),
                       wrench_time_us=None, force_frd_n=(0.0, 0.0, 0.0),
                       torque_frd_nm=(0.0, 0.0, 0.0), armed=True, mode="OFFBOARD", landed=False)
            predicted[j + n] = pr.predict(s, n)
        rates, thrust = sp(j)
        core.setpoint(*rates, thrust, tel.t_us // 1000)
        core.step()
    worst_p = worst_ang = turned = 0.0
    for j, pred in predicted.items():
        if j not in flown:
            continue
        act, before = flown[j], flown[j - n]
        assert pred.t_us == act.t_us
        worst_p = max(worst_p, max(abs(a - b) for a, b in zip(pred.position_ned_m,
                                                              act.position_ned_m)))
        worst_ang = max(worst_ang, _angle(pred.quaternion_wxyz, act.quaternion_wxyz))
        turned = max(turned, _angle(before.quaternion_wxyz, act.quaternion_wxyz))
    assert turned > math.radians(3.0)        # the vehicle really turns over the 40 ms
    assert worst_p < 1e-4, worst_p           # m
    assert worst_ang < math.radians(0.1), math.degrees(worst_ang)


def _angle(q1, q2) -> float:
    dot = abs(sum(a * b for a, b in zip(q1, q2)))
    return 2 * math.acos(min(1.0, dot))
