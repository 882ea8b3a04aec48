"""Latency at sub-period resolution (issue 11): a setpoint acts from the physics step it arrives
at under PX4's rate loop (sitl_plant.kernels.switch_setpoint), the link-fault model delivers at
its own simulated time (wire.faults.due_timed / defer), and the offboard's predictor replays
what PX4 does with a held setpoint, by the measured latency (offboard.predictor.predict_us).
"""

from __future__ import annotations

import copy
import math
from types import SimpleNamespace

import numpy as np
import pytest

from aerotool.mission.model import G_M_S2, default_mission_path, load_mission
from aerotool.offboard.core import Sample
from aerotool.offboard.predictor import Predictor
from aerotool.sitl_plant import kernels as K
from aerotool.sitl_plant.core import PlantCore, arrival_substep
from aerotool.wire.faults import LinkFaults

BASE = load_mission(default_mission_path())
QUIET = dict(gyro_noise_rad_s=0.0, accel_noise_m_s2=0.0, force_noise_n=0.0, torque_noise_nm=0.0)


def test_arrival_substep_is_the_first_physics_step_at_or_after_the_arrival():
    assert arrival_substep(-5, 1000, 10) == 0
    assert arrival_substep(0, 1000, 10) == 0
    assert arrival_substep(1, 1000, 10) == 1          # 1 us late: the next 1 ms step
    assert arrival_substep(3000, 1000, 10) == 3
    assert arrival_substep(3001, 1000, 10) == 4
    assert arrival_substep(25_000, 1000, 10) == 9     # late: the period's last step


def _offboard_core():
    m = BASE.replace("plant", start="hover", start_position_ned_m=(0.0, 0.0, -1.5),
                     control_rate_hz=100).replace("sensors", **QUIET)
    core = PlantCore(m)
    hover = m.vehicle.mass_kg * G_M_S2 / m.vehicle.max_thrust_n
    for k in range(130):
        core.setpoint(0.0, 0.0, 0.0, hover, core.t_us // 1000)
        if k == 110:                                     # a 1 s stream first, then OFFBOARD
            core.command(176, (1.0, 6.0, 0.0))
        core.step()
    assert core.autopilot.mode == "OFFBOARD"
    return core, hover


def _same_rows(a, b, rec) -> bool:
    """Two tables of record `rec` hold the same numbers (numpy: byte for byte; rows: by field)."""
    if isinstance(a, np.ndarray):
        return a.tobytes() == b.tobytes()
    return all(getattr(x, n) == getattr(y, n) for x, y in zip(a, b) for n in rec.names)


def test_a_setpoint_inside_the_period_equals_the_period_split_where_it_arrives():
    core, hover = _offboard_core()
    a = (0.0, 0.0, 0.0, hover)
    b = (0.4, -0.3, 0.1, hover * 1.2)
    ref = copy.deepcopy(core)
    t0, n = core.t_us, core.n_sub
    assert n == 10
    core.setpoint(*b[:3], b[3], t0 // 1000, at_us=t0 + 2500)     # acts from substep 3
    core.step()
    # the reference: the same period as 3 substeps holding a, then 7 with b from the start
    ap, ph, se = ref.autopilot, ref.physics, ref.sensors
    ap.update(ref.t_us, ref.estimate)
    assert tuple(ap.R[0].wd0) == a[:3]
    K.period(ph.S, ph.P, se.SN, se.SP, se.RNG, se.BUF, ap.R, ap.RP, ap.XT, ap.QT, ph.EV, ref._j,
             3, ref.physics_rate_hz)
    ap.R[0].wd0[:] = b[:3]
    ap.R[0].thrust_cmd = b[3] * ref.mission.vehicle.max_thrust_n
    K.period(ph.S, ph.P, se.SN, se.SP, se.RNG, se.BUF, ap.R, ap.RP, ap.XT, ap.QT, ph.EV,
             ref._j + 3, n - 3, ref.physics_rate_hz)
    assert _same_rows(core.physics.S, ph.S, K.BODY)
    R = core.autopilot.R
    assert R[0].sw_sub == 0.0                          # consumed
    assert tuple(R[0].wd0) == b[:3]                    # and held from now on
    assert core.autopilot.wd_end == b[:3]


def test_a_setpoint_arriving_at_the_period_start_is_held_from_its_first_substep():
    core, hover = _offboard_core()
    twin = copy.deepcopy(core)
    core.setpoint(0.4, -0.3, 0.1, hover, core.t_us // 1000, at_us=core.t_us)
    twin.setpoint(0.4, -0.3, 0.1, hover, twin.t_us // 1000)
    core.step()
    twin.step()
    assert _same_rows(core.physics.S, twin.physics.S, K.BODY)


def test_the_paper_loop_ignores_the_arrival_substep():
    m = BASE.replace("plant", rate_controller="paper", start="hover",
                     start_position_ned_m=(0.0, 0.0, -1.5), control_rate_hz=100)
    core = PlantCore(m)
    hover = m.vehicle.mass_kg * G_M_S2 / m.vehicle.max_thrust_n
    for k in range(130):
        core.setpoint(0.0, 0.0, 0.0, hover, core.t_us // 1000)
        if k == 110:
            core.command(176, (1.0, 6.0, 0.0))
        core.step()
    assert core.autopilot.mode == "OFFBOARD"
    twin = copy.deepcopy(core)
    core.setpoint(0.4, 0.0, 0.0, hover, core.t_us // 1000, at_us=core.t_us + 4000)
    twin.setpoint(0.4, 0.0, 0.0, hover, twin.t_us // 1000)
    core.step()
    twin.step()
    assert _same_rows(core.physics.S, twin.physics.S, K.BODY)


def _cfg(**kw):
    c = dict(loss_fraction=0.0, latency_s=0.002, jitter_s=0.0, duplicate_fraction=0.0,
             reorder_fraction=0.0, seed=3)
    c.update(kw)
    return SimpleNamespace(**c)


def test_due_timed_gives_each_datagram_its_delivery_time_and_defer_puts_it_back():
    lf = LinkFaults(_cfg(jitter_s=0.001))
    lf.send(10_000, b"a")
    lf.send(11_000, b"b")
    assert lf.due_timed(11_999) == []
    got = lf.due_timed(14_000)
    assert [d for _t, d in got] == [b"a", b"b"]
    for (t, _d), sent in zip(got, (10_000, 11_000)):
        assert sent + 2000 <= t <= sent + 3000
    assert lf.stats["delivered"] == 2
    lf.defer(20_000, b"rest")
    assert lf.stats["delivered"] == 1 and lf.next_due_us() == 20_000
    assert lf.due_timed(20_000) == [(20_000, b"rest")]
    assert lf.stats["delivered"] == 2


PERIOD_US = 10_000


def _sample(t_us=1_000_000, w=(0.0, 0.0, 0.0)):
    return Sample(t_us=t_us, position_ned_m=(0.0, 0.0, -1.0), velocity_ned_m_s=(0.0, 0.0, 0.0),
                  quaternion_wxyz=(1.0, 0.0, 0.0, 0.0), body_rates_frd_rad_s=w,
                  wrench_time_us=None, force_frd_n=(0.0, 0.0, 0.0), torque_frd_nm=(0.0, 0.0, 0.0),
                  armed=True, mode="OFFBOARD", landed=False)


def test_whole_periods_predict_as_before_and_fractions_interpolate():
    m = BASE.vehicle
    pr = Predictor(m.mass_kg, G_M_S2, m.max_thrust_n, PERIOD_US)
    s = _sample()
    hover = m.mass_kg * G_M_S2 / m.max_thrust_n
    for k in range(5):
        pr.record(s.t_us - (5 - k) * PERIOD_US, (0.0, 0.0, 0.2 * k), hover)
    assert pr.predict(s, 2) == pr.predict_us(s, 2 * PERIOD_US)
    # 4 ms: the answer to t - 10 ms acts from t - 6 ms and aims at 0.8 rad/s by t + 4 ms
    p = pr.predict_us(s, 4000)
    assert p.t_us == s.t_us + 4000
    assert p.body_rates_frd_rad_s[2] == pytest.approx(0.8)


def test_under_px4_the_intended_rate_is_replayed_not_the_sent_setpoint():
    m = BASE.vehicle
    pr = Predictor(m.mass_kg, G_M_S2, m.max_thrust_n, PERIOD_US)
    s = _sample(w=(0.0, 0.5, 0.0))
    hover = m.mass_kg * G_M_S2 / m.max_thrust_n
    # the inversion sent 3 rad/s (a PID input) aiming at 0.6 rad/s by the end of its hold
    pr.record(s.t_us - PERIOD_US, (0.0, 3.0, 0.0), hover, (0.0, 0.6, 0.0))
    p = pr.predict_us(s, 5000)
    # it acts over [t - 5 ms, t + 5 ms]: half of that is left, the rate goes 0.5 -> 0.6
    assert p.body_rates_frd_rad_s[1] == pytest.approx(0.6)
    short = pr.predict_us(s, 2500)    # acting since t - 7.5 ms: 0.5 -> 0.6 in the 2.5 ms left
    assert short.body_rates_frd_rad_s[1] == pytest.approx(0.6)
    assert 2.0 * math.asin(short.quaternion_wxyz[2]) == pytest.approx(0.55 * 0.0025, rel=1e-6)
    # the pitch the attitude picked up: the mean rate over 5 ms
    pitch = 2.0 * math.asin(p.quaternion_wxyz[2])
    assert pitch == pytest.approx(0.55 * 0.005, rel=1e-6)


def test_the_thrust_mapping_takes_the_torque_spread_off_a_convex_curve():
    """PX4's default THR_MDL_FAC = 0 on motors of curve 0.3 (issue 11's 0.13 m offset): the
    thrust the mapping asks for, spread over the motors by PX4's mix with the torque, is the
    lambda wanted."""
    import numpy as np

    from aerotool.mission import airframe as AF
    from aerotool.offboard import px4_model as PM

    v = BASE.vehicle
    mix, _en, _e = AF.allocation_matrices(AF.quad_x_rotors(v.arm_radius_m, v.rotor_km_m),
                                          v.max_thrust_n / 4.0)
    G = PM.spread_constants(BASE)
    a, lam_max, lam = 0.3, v.max_thrust_n, 16.0
    n = (0.1, 0.5, -0.05)                        # normalised roll, pitch, yaw torque
    U = PM.thrust_norm_spread(lam, lam_max, a, G, *n)
    u = mix[:, :3] @ np.array(n) + U * mix[:, 3]
    got = lam_max * float(np.mean(a * u * u + (1 - a) * u))
    assert got == pytest.approx(lam, rel=1e-9)
    assert PM.thrust_norm(lam, lam_max, a) > U            # the plain curve would give more
    assert PM.thrust_norm_spread(lam, lam_max, 0.0, G, *n) == PM.thrust_norm(lam, lam_max, 0.0)


@pytest.mark.flight
def test_lockstep_with_2_ms_each_way_delivers_inside_the_period_and_completes(tmp_path):
    """The default mission (PX4's rate loop, 100 Hz) over a link of 2 +- 1 ms each way, lockstep,
    a shorter force phase: the setpoint latency the offboard measures (TIMESYNC, the arrival
    time) is the link's round trip, inside the 10 ms period, not whole periods, and it
    completes."""
    import subprocess
    import sys

    from aerotool.runlog.log import read_log

    text = default_mission_path().read_text().replace("force_duration_s = 12.0",
                                                      "force_duration_s = 4.0")
    assert "force_duration_s = 4.0" in text
    m = tmp_path / "wall_2ms.toml"
    m.write_text(text + "\n[link]\nlatency_s = 0.001\njitter_s = 0.002\nseed = 7\n")
    log = tmp_path / "wall_2ms.mcap"
    r = subprocess.run([sys.executable, "-m", "aerotool.cli", "fly", str(m), "--log", str(log),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    # the plant's answers (tc1 != 0); its own requests (PX4 initiates TIMESYNC too) have tc1 0
    taus = [(x.message["tc1"] - x.message["ts1"]) // 1000
            for x in read_log(log, topics=["/mavlink/out/TIMESYNC"]) if x.message["tc1"] != 0]
    assert len(taus) > 20
    # a boot handshake before the link's faults act is perfect (0); every other answer is late
    taus = [t for t in taus if t != 0]
    assert len(taus) > 20
    assert all(2000 <= t <= 6000 for t in taus), taus
    assert len(set(taus)) > 5                          # jittered, not resolved to a grid
    events = [x.message for x in read_log(log, topics=["/events"])]
    assert any(e["name"] == "outcome" and e["message"] == "completed" for e in events)
