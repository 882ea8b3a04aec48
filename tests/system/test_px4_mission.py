"""Issue 11's reach in CI: the default mission flown through stock PX4 behaviour (the plant's PX4
rate loop, allocation and motors; the offboard's rate-loop inversion), in process (the same
/truth as over the wire: tests/aerotool/test_inprocess_equivalence.py). benchmarks/px4_reach.py flies the
two-process and real-time versions and prints the numbers."""

import math

import pytest

from aerotool.inprocess import fly_in_process
from aerotool.mission.model import default_mission_path, load_mission


def _rms(v):
    return math.sqrt(sum(x * x for x in v) / len(v))


def _fly(mission):
    res = fly_in_process(mission)
    force = [s for s in res.status if s["phase"] == "force" and s["law"] == "force"]
    t0 = force[0]["t_s"] + mission.controller.force_ramp_time_s + 0.5   # after the ramp
    t1 = force[-1]["t_s"]
    f_d = mission.controller.force_desired_n
    true = [sum(n * f for n, f in zip(tr["surface_normal_ned"], tr["contact_force_ned_n"])) - f_d
            for tr in res.truth if t0 <= tr["t_s"] <= t1]
    tan = [math.hypot(s["q_l_m"][0] - s["q_d_m"][0], s["q_l_m"][1] - s["q_d_m"][1])
           for s in force if s["t_s"] >= t0]
    return res.outcome, 100 * _rms(true) / f_d, 1e3 * _rms(tan)


def test_default_mission_flies_stock_px4_within_the_bars():
    m = load_mission(default_mission_path())
    assert m.plant.rate_controller == "px4" and m.controller.telemetry_rate_hz == 100
    assert m.px4.THR_MDL_FAC == 0.3
    outcome, force_pct, tan_mm = _fly(m)
    assert outcome == "completed"
    assert force_pct <= 2.0 and tan_mm <= 5.0


def test_at_50_hz_it_still_completes():
    m = load_mission(default_mission_path()).replace("controller", telemetry_rate_hz=50.0)
    outcome, force_pct, tan_mm = _fly(m)
    assert outcome == "completed"
    assert force_pct <= 2.0 and tan_mm <= 8.0


def test_with_a_thrust_model_mismatch_the_hover_thrust_maps_it():
    """PX4's default THR_MDL_FAC = 0 on motors whose true curve is 0.3: the thrust is no longer
    linear in the setpoint. With MPC_THR_HOVER measured for it the offboard maps lambda right and
    completes; with the linear airframe's value it aborts or misses the bars by far. The convex motors give about 1 N more
    collective thrust under the differential the contact moment needs (a 0.15 m offset up the
    wall when ignored); the offboard takes the torque's spread over the motors off the thrust
    (offboard.px4_model.thrust_norm_spread): docs/px4_control.md."""
    from aerotool.mission import airframe as AF
    from aerotool.offboard.px4_model import thrust_mapping_factor
    base = load_mission(default_mission_path())
    v = base.vehicle
    frac = v.mass_kg * 9.81 / v.max_thrust_n
    # the command that hovers: PX4 passes u through (fac 0), the motors give c(u) = frac
    hover = AF.thrust_curve_inverse(frac, v.motor_thrust_curve)
    assert thrust_mapping_factor(hover, frac) == pytest.approx(v.motor_thrust_curve, abs=1e-6)
    m = base.replace("px4", THR_MDL_FAC=0.0, MPC_THR_HOVER=round(hover, 4))
    outcome, force_pct, tan_mm = _fly(m)
    assert outcome == "completed" and force_pct <= 2.0 and tan_mm <= 10.0
    # the derived default follows THR_MDL_FAC (issue 22): leaving MPC_THR_HOVER out gives it
    assert base.replace("px4", THR_MDL_FAC=0.0).px4.MPC_THR_HOVER == pytest.approx(hover)
    wrong = base.replace("px4", THR_MDL_FAC=0.0, MPC_THR_HOVER=frac)   # the linear airframe's
    outcome, force_pct, tan_mm = _fly(wrong)
    # without drag it aborts (tilt past the limit); with SIH's drag and (13)'s integral it limps
    # through far off a bar (measured: 1.60 % of f_d but 85.6 mm, against 0.92 % / 1.64 mm with
    # the measured hover thrust)
    assert outcome.startswith("aborted") or force_pct > 2 * 2.0 or tan_mm > 4 * 5.0
