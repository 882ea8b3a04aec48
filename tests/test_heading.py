"""mission.heading: the planned heading (the tool facing the surface), shared by the controller
and mission.feasibility."""

import math

import pytest

from mission import feasibility as F
from mission.heading import MIN_HORIZONTAL, facing_yaw_rad, planned_yaw_rad, wrap_pi
from mission.model import default_mission_path, load_mission


def _rz(psi, v):
    c, s = math.cos(psi), math.sin(psi)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


@pytest.mark.parametrize("d", [(0.35, 0.0, -0.3), (-0.4, 0.0, -0.1), (0.2, 0.3, 0.1),
                               (0.0, -0.5, -0.2)])
@pytest.mark.parametrize("n", [(-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.6, -0.8, 0.0),
                               (-0.5, 0.5, 0.7071067811865476)])
def test_the_tool_horizontal_axis_points_along_the_inward_normal(d, n):
    psi = facing_yaw_rad(d, n, 1.234)
    t = _rz(psi, (d[0], d[1], 0.0))
    inward = (-n[0], -n[1])
    # parallel and in the same sense (not away from the surface)
    cross = t[0] * inward[1] - t[1] * inward[0]
    dot = t[0] * inward[0] + t[1] * inward[1]
    assert cross == pytest.approx(0.0, abs=1e-12)
    assert dot == pytest.approx(math.hypot(*d[:2]) * math.hypot(*inward), rel=1e-12)
    assert -math.pi <= psi < math.pi


@pytest.mark.parametrize("d, n", [((0.35, 0.0, -0.3), (0.0, 0.0, -1.0)),    # a floor
                                  ((0.35, 0.0, -0.3), (0.0, 0.0, 1.0)),     # a ceiling
                                  ((0.35, 0.0, -0.3), (0.6 * MIN_HORIZONTAL, 0.0, -0.9999)),
                                  ((0.0, 0.0, 0.4), (-1.0, 0.0, 0.0))])     # a tool straight down
def test_no_facing_heading_keeps_the_start_heading(d, n):
    assert facing_yaw_rad(d, n, 0.7) == pytest.approx(0.7)
    assert facing_yaw_rad(d, n, 4.0) == pytest.approx(wrap_pi(4.0))


def _m(extra: str = ""):
    """wall.toml with some keys changed (TOML merged into the right sections)."""
    import tomllib

    from aerotool.sweep.spec import dumps_toml
    from mission.model import parse_mission

    data = tomllib.loads(default_mission_path().read_text())
    for sec, body in tomllib.loads(extra).items():
        data.setdefault(sec, {}).update(body)
    return parse_mission(dumps_toml(data), "m.toml")


def test_the_wall_plans_the_facing_heading_from_any_start_heading_and_feasibility_agrees():
    m = _m("[plant]\nstart_yaw_rad = 0.5236\n")
    assert planned_yaw_rad(m) == pytest.approx(0.0, abs=1e-12)
    assert F.goto_turn_rad(m) == pytest.approx(-0.5236, abs=1e-12)
    # the start pose is planned at that heading: the tip at start_tip_ned_m
    g = F._goto_target(m)
    tip = tuple(a + b for a, b in zip(g, m.tool.tip_offset_frd_m))
    assert tip == pytest.approx(tuple(m.task.start_tip_ned_m), abs=1e-12)
    # the push is evaluated at it: body y is perpendicular to the heading's direction (north,
    # the wall's inward normal), as _body_from builds the attitude from (b3, heading)
    path = F.push_path(m, 5)
    for s in path:
        assert s.R[0][1] == pytest.approx(0.0, abs=1e-12)
    # and equals the push of a vehicle that starts facing the wall
    path0 = F.push_path(_m(), 5)
    for s, s0 in zip(path, path0):
        assert s.tau_rotor_nm == pytest.approx(s0.tau_rotor_nm, abs=1e-12)


def test_a_wall_facing_east_turns_the_vehicle_east():
    m = _m("[surface]\npoint_ned_m = [0.0, 1.0, 0.0]\nnormal_ned = [0.0, -1.0, 0.0]\n"
           "[task]\nstart_tip_ned_m = [0.0, 0.7, -1.3]\n")
    assert planned_yaw_rad(m) == pytest.approx(math.pi / 2, abs=1e-12)


def test_without_a_goto_the_start_heading_is_kept():
    m = _m("[plant]\nstart_yaw_rad = 0.5236\n[task]\nphases = [\"takeoff\", \"land\"]\n")
    assert planned_yaw_rad(m) == pytest.approx(0.5236)
