"""The mission model: defaults, strict validation, one-line errors from the command line."""

import subprocess
import sys

import pytest

from aerotool.mission.model import (Mission, MissionError, default_mission_path, load_mission,
                           parse_mission)


def test_default_mission_loads_with_paper_tool():
    m = load_mission(default_mission_path())
    assert m.meta.name == "wall"
    assert m.tool.tip_offset_frd_m == (0.35, 0.0, -0.3)
    assert m.surface.kind == "plane"
    assert m.text.startswith("#")


def test_empty_file_is_all_defaults():
    assert parse_mission("", "x.toml").vehicle == Mission().vehicle


@pytest.mark.parametrize("text, key, expected", [
    ("[vehicle]\nmass_kgg = 2\n", "[vehicle] mass_kgg", "unknown key"),
    ("[vehicle]\nmass_kg = -2\n", "[vehicle] mass_kg", "> 0"),
    ("[vehicle]\nmass_kg = \"heavy\"\n", "[vehicle] mass_kg", "expected a number"),
    ("[tool]\ntip_offset_frd_m = [0.1, 0.2]\n", "[tool] tip_offset_frd_m", "list of 3"),
    ("[surface]\nkind = \"torus\"\n", "[surface] kind", "plane, sphere, cylinder"),
    ("[bogus]\nx = 1\n", "[bogus]", "unknown section"),
    ("[plant]\nphysics_rate_hz = 1000.5\n", "[plant] physics_rate_hz", "integer"),
    ("[plant]\ncontrol_rate_hz = 300\n", "[plant] control_rate_hz", "divisor"),
    ("[controller]\nforce_ki_1_s = 3.0\nforce_b_n_s_m = 4.0\n", "[controller] force_b_n_s_m",
     "mass_kg * force_ki_1_s"),
    ("[tool]\ntip_offset_frd_m = [0.3, 0, 0]\n", "[tool] tip_offset_frd_m", "d3 != 0"),
    ("[task]\nphases = [\"land\", \"takeoff\"]\n", "[task] phases", "order"),
    ("[vehicle\n", "", "not valid TOML"),
])
def test_bad_values_name_file_key_and_expectation(text, key, expected):
    with pytest.raises(MissionError) as e:
        parse_mission(text, "m.toml")
    msg = str(e.value)
    assert msg.startswith("m.toml: ")
    assert key in msg and expected in msg
    assert "\n" not in msg


def test_normal_is_normalised_and_immutable():
    m = parse_mission("[surface]\nnormal_ned = [-2.0, 0.0, 0.0]\n")
    assert m.surface.normal_ned == (-1.0, 0.0, 0.0)
    with pytest.raises(Exception):
        m.surface.radius_m = 3.0  # frozen


def test_replace_revalidates():
    m = parse_mission("")
    assert m.replace("controller", force_desired_n=3.0).controller.force_desired_n == 3.0
    with pytest.raises(MissionError):
        m.replace("controller", force_ki_1_s=100.0)


def test_cli_bad_mission_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nmass_kgg = 2\n")
    r = subprocess.run([sys.executable, "-m", "aerotool.cli", "check", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "mass_kgg" in lines[0] and str(bad) in lines[0]
    assert "Traceback" not in r.stderr


def test_cli_missing_mission_file(tmp_path):
    r = subprocess.run([sys.executable, "-m", "aerotool.cli", "check", str(tmp_path / "no.toml")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "not found" in r.stderr and "Traceback" not in r.stderr


def test_check_prints_a_mission_file_that_loads_back_the_same(tmp_path):
    """`aerotool check` lists every resolved value as TOML: pasted into a file it loads back
    to the same mission (bools as true/false, strings quoted, arrays)."""
    import dataclasses

    r = subprocess.run([sys.executable, "-m", "aerotool.cli", "check"], capture_output=True,
                       text=True)
    assert r.returncode == 0
    text = r.stdout.rsplit("\n", 2)[0]              # without the final "<path>: ok"
    again = parse_mission(text, str(tmp_path / "resolved.toml"))
    m = load_mission(default_mission_path())
    for f in dataclasses.fields(m):
        if f.name not in ("text", "path", "derived"):
            assert getattr(again, f.name) == getattr(m, f.name), f.name


def test_the_field_is_the_default_mission_in_an_open_world():
    """mission/field.toml (`aerotool plant mission/field.toml`, README: other people's clients):
    the default vehicle, airframe, sensors and controller; only the wall far away, PX4's
    take-off altitude, a take-off-and-land plan, an hour's run limit and PX4's offboard-loss
    action."""
    import dataclasses
    from pathlib import Path

    field = load_mission(Path(__file__).resolve().parents[2] / "mission" / "field.toml")
    wall = load_mission(default_mission_path())
    diff = set()
    for sec in ("vehicle", "tool", "surface", "ground", "sensors", "plant", "controller", "task",
                "link", "run", "px4", "origin"):
        a, b = getattr(field, sec), getattr(wall, sec)
        for f in dataclasses.fields(a):
            if getattr(a, f.name) != getattr(b, f.name):
                diff.add(f"{sec}.{f.name}")
    assert diff == {"surface.point_ned_m", "task.phases", "task.takeoff_altitude_m",
                    "run.max_duration_s", "plant.failsafe_action"}
    assert field.plant.failsafe_action == "position"      # PX4's COM_OBL_RC_ACT default
    assert field.surface.point_ned_m[0] >= 1000.0 and field.task.takeoff_altitude_m == 2.5
