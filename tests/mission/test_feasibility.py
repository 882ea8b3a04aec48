"""The feasibility pass (mission.feasibility): impossible missions refused with one line (exit 2,
nothing flown), risky ones warned, every shipped mission accepted (issue 14)."""

import glob
import math
import subprocess
import sys
from pathlib import Path

import pytest

from aerotool.mission.heading import HEADING_NORMAL

from aerotool.mission import feasibility as F
from aerotool.mission.model import MissionError, load_mission, parse_mission

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "aerotool.cli"]
SHIPPED = [ROOT / "mission" / "wall.toml"] + sorted(Path(p) for p in
                                                    glob.glob(str(ROOT / "mission/paper/*.toml")))

# Each impossible case of issue 14: (mission TOML, the key the line must name, a number it quotes)
IMPOSSIBLE = {
    "thrust_below_weight": ("[vehicle]\nmax_thrust_n = 12.0\n", "[vehicle] max_thrust_n",
                            "14.71"),
    "f_d_needs_more_thrust": ("[vehicle]\nmax_thrust_n = 16.0\n[controller]\n"
                              "force_desired_n = 8.0\nforce_integral_limit_n = 12.0\n",
                              "[controller] force_desired_n, [vehicle] max_thrust_n", "16.75"),
    "start_tip_inside_the_wall": ("[task]\nstart_tip_ned_m = [1.05, 0.0, -1.3]\n",
                                  "[task] start_tip_ned_m", "-0.0500"),
    "starts_inside_a_sphere": ('[surface]\nkind = "sphere"\ncenter_ned_m = [0.3, 0.0, -0.3]\n'
                               "radius_m = 0.5\n", "[plant] start_position_ned_m", "arm_radius_m"),
    "surface_29_m_away": ("[surface]\npoint_ned_m = [30.0, 0.0, 0.0]\n",
                          "[task] start_tip_ned_m, approach_timeout_s", "29.300"),
    "plan_longer_than_the_run_limit": ("[run]\nmax_duration_s = 25.0\n", "[run] max_duration_s",
                                       "25 s"),
    "tilt_beyond_the_limit": ("[controller]\nmax_tilt_deg = 20.0\n",
                              "[controller] force_desired_n, max_tilt_deg", "22.2 deg"),
    # drag (issue 21): the terminal speed at the free-flight tilt limit below the references'
    # peak, and the climb against the drag beyond the thrust
    "drag_slower_than_the_references": ("[vehicle]\ndrag_n_s_m = 20.0\n",
                                        "[vehicle] drag_n_s_m", "0.425 m/s"),
    "drag_climb_beyond_the_thrust": ("[vehicle]\ndrag_n_s_m = 5.0\nmax_thrust_n = 18.0\n",
                                     "[vehicle] drag_n_s_m, max_thrust_n", "18.46 N"),
    # the paper's loop clamps each axis at [vehicle] max_torque_nm (PX4's rotors reach further)
    "contact_moment_beyond_the_torque": ("[vehicle]\nmax_torque_nm = [2.0, 0.5, 1.0]\n"
                                         "[plant]\nrate_controller = \"paper\"\n",
                                         "[tool] tip_offset_frd_m", "0.874 N m"),
}


LOW_THRUST = '[vehicle]\nmax_thrust_n = 18.0\n[task]\nphases = ["takeoff", "land"]\n'


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_mission_is_feasible(path):
    m = load_mission(path)
    found = F.require_feasible(m)
    assert all(f.level == F.RISKY for f in found)


def test_the_default_mission_has_no_warning():
    assert F.assess(load_mission(ROOT / "mission" / "wall.toml")) == []


def test_the_warnings_of_the_paper_missions_are_the_justified_ones():
    """fig3: its short tool (d1 = 0.15 m) near the rotors, by design, and f_d = 4 N against the
    default sensor noise 0.05 N (1.25 % of f_d: up to 2.2 % on the true force);
    tool_below*: Theorem 1 (d3 > 0, the escape these missions show); their landing gear reaches
    below the tip (the plant's ground touches the tip: a tip under the feet is impossible)."""
    keys = {p.stem: {f.keys + " " + f.text.split(":")[0] for f in F.assess(load_mission(p))}
            for p in SHIPPED}
    for name in ("wall", "escape_force_step", "fig2_nu3_action", "fig2_nu3_action_frictionless",
                 "stable_force_ramp"):
        assert keys[name] == set(), name
    fig3 = [f.text for f in F.assess(load_mission(ROOT / "mission/paper/fig3_tool_above.toml"))]
    assert len(fig3) == 2
    assert "body sphere is only" in fig3[0] and "force_noise_n = 0.05 N is 1.25 % of f_d" in fig3[1]
    for name in ("tool_below", "tool_below_nu3_action"):
        texts = [f.text for f in F.assess(load_mission(ROOT / f"mission/paper/{name}.toml"))]
        assert any("Theorem 1" in t for t in texts)
        assert not any("below the ground" in t for t in texts)   # their gear is long enough


@pytest.mark.parametrize("case", sorted(IMPOSSIBLE))
def test_each_impossible_case_is_one_line_naming_the_key_and_its_numbers(case):
    text, key, number = IMPOSSIBLE[case]
    m = parse_mission(text, f"{case}.toml")
    with pytest.raises(MissionError) as e:
        F.require_feasible(m)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{case}.toml: {key}"), msg
    assert number in msg, msg


def test_the_plant_alone_checks_only_what_it_flies():
    """`aerotool plant` (MAVSDK, QGroundControl) follows no phase plan: the task's checks are
    not its business, the start state is."""
    short = parse_mission("[run]\nmax_duration_s = 0.5\n[surface]\npoint_ned_m = [30.0, 0, 0]\n")
    assert F.require_feasible(short, scope="plant") == []
    with pytest.raises(MissionError):
        F.require_feasible(short)
    with pytest.raises(MissionError, match="starts inside or touching"):
        F.require_feasible(parse_mission(IMPOSSIBLE["starts_inside_a_sphere"][0]), scope="plant")


def test_a_run_meant_to_end_on_its_time_limit_is_warned_not_refused():
    """benchmarks/soak.py's short smoke run ends on the limit on purpose."""
    text = IMPOSSIBLE["plan_longer_than_the_run_limit"][0] + "time_limit_ends_run = true\n"
    found = F.require_feasible(parse_mission(text))
    assert [f.keys for f in found] == ["[run] max_duration_s, time_limit_ends_run"]


def test_drag_near_the_terminal_speed_is_risky():
    m = parse_mission("[vehicle]\ndrag_n_s_m = 10.0\n", "drag.toml")
    found = F.require_feasible(m)
    assert [f.keys for f in found] == ["[vehicle] drag_n_s_m"]
    assert "88 % of the terminal speed 0.850 m/s" in found[0].text


def test_risky_is_a_warning_not_a_refusal():
    # 1.22 x the weight: a take-off and landing only (pushing with it is refused: the rotors)
    m = parse_mission(LOW_THRUST, "low.toml")
    found = F.require_feasible(m)
    assert [f.keys for f in found] == ["[vehicle] max_thrust_n"]
    assert F.warning_lines(found, "low.toml")[0].startswith("low.toml: warning: [vehicle]")


def test_the_push_statics():
    """Wall (n = -e1), f_d = 6 N, m g = 14.715 N: lambda = hypot, tilt = atan(f_d / m g), and the
    contact moment is the pitch torque d3 f1 - d1 f3 at that attitude."""
    m = load_mission(ROOT / "mission" / "wall.toml")
    n, lam, tilt, R, tau = F.push_pose(m)
    assert lam == pytest.approx(math.hypot(6.0, 1.5 * 9.81))
    assert tilt == pytest.approx(math.atan2(6.0, 1.5 * 9.81))
    c, s = math.cos(tilt), math.sin(tilt)
    f_body = (-6.0 * c, 0.0, 6.0 * s)       # R^T (-6, 0, 0) with the nose pitched down by tilt
    assert tau[1] == pytest.approx(-0.3 * f_body[0] - 0.35 * f_body[2])
    assert tau[0] == pytest.approx(0.0, abs=1e-12) and tau[2] == pytest.approx(0.0, abs=1e-12)


def test_the_fig3_tool_at_6_n_is_warned_about_its_pitch_torque():
    """tests/system/test_paper_missions.py flies it: the pitch torque saturates and it aborts. Statically
    the moment is 1.88 N m of 2 N m (94 %): a warning before flying; with 1.5 N m, a refusal."""
    m = load_mission(ROOT / "mission/paper/fig3_tool_above.toml").replace("controller",
                                                                           force_desired_n=6.0)
    texts = [f.text for f in F.require_feasible(m)]
    assert any("contact moment about body y is 1.883 N m, 94 %" in t for t in texts), texts
    with pytest.raises(MissionError, match="about body y is 1.883 N m > the 1.500 N m "
                                           "available"):
        F.require_feasible(m.replace("vehicle", max_torque_nm=(2.0, 1.5, 1.0)))


def test_the_nominal_plan_matches_the_flown_default_mission():
    """README: the default mission's phases end at 34.92 s; the nominal estimate is close."""
    nominal, worst, parts = F.plan_duration_s(load_mission(ROOT / "mission" / "wall.toml"))
    assert 30.0 < nominal < 38.0
    assert worst > nominal
    assert [p for p, _ in parts] == ["preflight", "takeoff", "goto", "approach", "force",
                                     "retreat", "hold", "land"]


def _write(tmp_path, name, text):
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


def test_check_refuses_an_impossible_mission_with_one_line_and_exit_2(tmp_path):
    p = _write(tmp_path, "heavy", IMPOSSIBLE["thrust_below_weight"][0])
    r = subprocess.run(CLI + ["check", str(p)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "max_thrust_n" in lines[0] and "cannot leave the ground" in lines[0]


def test_check_warns_on_a_risky_mission_and_accepts_it(tmp_path):
    p = _write(tmp_path, "low", LOW_THRUST)
    r = subprocess.run(CLI + ["check", str(p)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0
    assert "warning: [vehicle] max_thrust_n" in r.stderr
    assert r.stdout.strip().endswith("ok (1 warning)")


@pytest.mark.parametrize("command, case, quote", [
    ("fly", "surface_29_m_away", "29.300 m from the start tip"),
    ("offboard", "surface_29_m_away", "29.300 m from the start tip"),
    ("plant", "starts_inside_a_sphere", "the vehicle starts inside or touching the surface"),
])
def test_fly_plant_and_offboard_refuse_it_before_anything_starts(tmp_path, command, case, quote):
    p = _write(tmp_path, case, IMPOSSIBLE[case][0])
    log = tmp_path / "run.mcap"
    r = subprocess.run(CLI + [command, str(p), "--log", str(log), "--quiet"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert quote in r.stderr
    assert "Traceback" not in r.stderr
    assert not log.exists()
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def _wall(extra: str):
    """wall.toml with the keys of `extra` (TOML) changed in their sections."""
    import tomllib

    from aerotool.sweep.spec import dumps_toml

    data = tomllib.loads((ROOT / "mission" / "wall.toml").read_text())
    for sec, body in tomllib.loads(extra).items():
        data.setdefault(sec, {}).update(body)
    return parse_mission(dumps_toml(data), "m.toml")


@pytest.mark.parametrize("rc", ["px4", "paper"])
def test_a_heading_offset_the_goto_turns_away_is_not_refused(rc):
    """Yaw planning: the go-to turns the vehicle to face the wall, so the push of a vehicle
    starting 30 deg off is the push of one starting square (before: motor 4 at 151 % through
    PX4's allocation, refused); the go-to takes the turn's time."""
    yawed = _wall(f'[plant]\nstart_yaw_rad = 0.5236\nrate_controller = "{rc}"\n')
    square = _wall(f'[plant]\nrate_controller = "{rc}"\n')
    assert [f for f in F.assess(yawed) if f.level == F.IMPOSSIBLE] == []
    assert F.push_path(yawed, 7) == F.push_path(square, 7)
    far = _wall('[plant]\nstart_yaw_rad = 3.0\n')
    goto = dict(F.plan_duration_s(far)[2])["goto"]
    from aerotool.mission.timing import FREE_MAX_YAW_RATE_RAD_S
    assert goto == pytest.approx(1.875 * 3.0 / FREE_MAX_YAW_RATE_RAD_S + far.task.goto_duration_s)


def test_a_heading_offset_without_a_goto_is_refused_when_held_and_warned_when_followed():
    """Without a go-to the start pose (and its heading) is not planned: holding the start heading
    30 deg off the wall, the yaw moment is beyond the rotors (refused); the default controller
    turns the heading to face the surface normal from the first contact on instead (flown:
    completed, 1.0 % force, 3.8 mm tangential through PX4's loop)."""
    text = ('[plant]\nstart_yaw_rad = 0.5236\n[task]\n'
            'phases = ["takeoff", "approach", "force", "retreat", "land"]\n')
    m = _wall(text + '[controller]\nyaw_follows_contact = false\n')
    bad = [f.text for f in F.assess(m) if f.level == F.IMPOSSIBLE]
    assert bad and "heading held at 30 deg" in bad[0] and "would run at" in bad[0]
    m = _wall(text)
    assert F.push_heading_mode(m) == HEADING_NORMAL
    assert not [f for f in F.assess(m) if f.level == F.IMPOSSIBLE]
    assert {round(s.yaw_rad, 12) for s in F.push_path(m, 5)} == {0.0}     # facing the wall
