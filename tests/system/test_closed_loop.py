"""Closed loop in one process (plant core + offboard core wired directly, no sockets).

The offboard issue's cases: the default wall mission reaches contact, regulates f_d and tracks
q_d; a tool below the quadrotor (d3 > 0) escapes and is aborted by the monitor; the paper's tool
d = [0.35, 0, -0.3] with a step in f_d escapes while the ramped f_d does not (THEORY item 9).
"""

import math

import pytest

from aerotool.inprocess import fly_in_process
from aerotool.mission.model import default_mission_path, load_mission
from paper_loop import paper_loop


@pytest.fixture(scope="module")
def wall():
    return paper_loop(load_mission(default_mission_path()))


def _at_250_hz(m):
    """Today's-behaviour rate (the paper's laws alone were tuned at 250 Hz: at 100 Hz the
    undamped wall mission tilts to 45.2 deg in the force phase and the monitor aborts it)."""
    return m.replace("plant", ekf_rate_hz=250.0).replace("controller", telemetry_rate_hz=250.0)


def _force_metrics(m, res):
    fd = m.controller.force_desired_n
    ferr, qerr, contact = [], [], []
    for s, t in zip(res.status, res.truth):
        if s["phase"] != "force":
            continue
        contact.append(t["in_contact"])
        if s["force_desired_n"] >= fd - 1e-9:
            ferr.append(s["force_normal_n"] - fd)
            qerr.append(math.hypot(s["q_l_m"][0] - s["q_d_m"][0], s["q_l_m"][1] - s["q_d_m"][1]))
    rms = lambda v: math.sqrt(sum(x * x for x in v) / len(v))
    losses = sum(1 for a, b in zip(contact, contact[1:]) if a and not b)
    return rms(ferr), rms(qerr), losses, len(ferr)


@pytest.mark.parametrize("damping", [None, 0.0])
def test_default_wall_mission_regulates_force_and_tracks(wall, damping):
    """As shipped (internal damping 0.5), and with the paper's laws alone."""
    m = wall if damping is None else _at_250_hz(wall.replace("controller",
                                                             internal_damping_1_s=damping))
    res = fly_in_process(m)
    assert res.outcome == "completed"
    f_rms, q_rms, losses, n = _force_metrics(m, res)
    assert n > 800                                        # > 8 s of steady force regulation (100 Hz)
    assert f_rms <= 0.02 * wall.controller.force_desired_n
    assert q_rms <= 0.005
    assert losses == 0
    # the tangential task really moved: the sine's full amplitude was followed
    q1 = [s["q_l_m"][0] for s in res.status if s["phase"] == "force"]
    assert max(q1) - min(q1) > 0.5


@pytest.mark.parametrize("damping", [0.0, 0.5])
def test_tool_below_the_quadrotor_escapes_and_is_aborted(wall, damping):
    m = wall.replace("tool", tip_offset_frd_m=(0.2, 0.0, 0.35)).replace(
        "controller", internal_damping_1_s=damping).replace(
        "vehicle", landing_gear_height_m=0.4)     # it stands over its tool (the ground stops the tip)
    res = fly_in_process(m, keep=False)
    assert res.outcome.startswith("aborted: internal dynamics")
    assert not any(e[3] == "contact" and e[1] == "offboard" for e in res.events)  # before contact


def test_step_in_force_escapes_but_the_ramp_does_not(wall):
    """With the paper's laws alone (no internal damping), as THEORY item 9 cases B and D."""
    paper = _at_250_hz(wall.replace("controller", internal_damping_1_s=0.0))
    step = fly_in_process(paper.replace("controller", force_ramp_time_s=0.0), keep=False)
    assert step.outcome.startswith("aborted: internal dynamics")
    t_switch = next(e[0] for e in step.events if e[1] == "offboard" and e[3] == "contact")
    assert step.t_end_s - t_switch < 2.0          # escapes within ~0.5 s of the push, as item 9
    ramp = fly_in_process(paper, keep=False)      # wall.toml's 2 s force ramp (the paper: 1 s)
    assert ramp.outcome == "completed"


def test_in_process_runs_are_deterministic(wall):
    m = wall.replace("task", force_duration_s=2.0)
    a = fly_in_process(m)
    b = fly_in_process(m)
    assert a.truth == b.truth and a.status == b.status


def _yaw_deg(q):
    w, x, y, z = q
    return math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


@pytest.mark.parametrize("rc", ["px4", "paper"])
def test_a_vehicle_starting_30_deg_off_the_wall_turns_to_face_it(rc):
    """Yaw planning (issue 22 item 2): the go-to turns the vehicle from 30 deg to the heading
    that puts the tool along the wall's inward normal (0 deg here: mission.heading); it touches
    the wall facing it, holds the heading in the push, and the mission completes."""
    m = load_mission(default_mission_path()).replace("plant", start_yaw_rad=math.radians(30.0),
                                                     rate_controller=rc)
    m = m.replace("task", force_duration_s=4.0)
    res = fly_in_process(m)
    assert res.outcome == "completed"
    goto = [t for s, t in zip(res.status, res.truth) if s["phase"] == "goto"]
    assert _yaw_deg(goto[0]["quaternion_wxyz"]) == pytest.approx(30.0, abs=1.0)  # turned then
    first = next(t for t in res.truth if t["in_contact"])
    assert _yaw_deg(first["quaternion_wxyz"]) == pytest.approx(0.0, abs=1.0)
    push = [_yaw_deg(t["quaternion_wxyz"]) for s, t in zip(res.status, res.truth)
            if s["phase"] == "force"]
    assert max(abs(y) for y in push) < 2.0
    # the tip touched where the start pose is planned: straight ahead of start_tip_ned_m
    tip = first["tool_tip_ned_m"]
    assert tip[1] == pytest.approx(m.task.start_tip_ned_m[1], abs=0.02)
    assert tip[2] == pytest.approx(m.task.start_tip_ned_m[2], abs=0.05)
    assert not any(t["collision"] for t in res.truth)
