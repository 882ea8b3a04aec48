"""mission.heading: the planned heading (the tool facing the surface), shared by the controller
and mission.feasibility."""

import math

import pytest

from aerotool.mission import feasibility as F
from aerotool.mission.heading import MIN_HORIZONTAL, facing_yaw_rad, planned_yaw_rad, wrap_pi
from aerotool.mission.model import default_mission_path, load_mission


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
    from aerotool.mission.model import parse_mission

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


def test_the_contact_facing_heading_puts_the_tool_along_the_contact_force():
    """contact_facing_yaw_rad: the tool's horizontal axis along -f_h (no moment about the
    vertical: d_h x f_h = 0), the turn from facing the normal limited to MAX_CONTACT_OFFSET_RAD,
    the fallback where nothing faces; without friction it is facing_yaw_rad."""
    from aerotool.mission.heading import MAX_CONTACT_OFFSET_RAD, contact_facing_yaw_rad
    d = (0.35, 0.1, -0.3)
    n = (-0.8, 0.6, 0.0)
    for ft in (0.0, 0.5, -1.2, 2.0):
        t = (-n[1], n[0])                                   # horizontal tangent
        f = (6.0 * n[0] + ft * t[0], 6.0 * n[1] + ft * t[1])
        psi = contact_facing_yaw_rad(d[0], d[1], f[0], f[1], n[0], n[1], 0.3)
        r = _rz(psi, (d[0], d[1], 0.0))
        assert r[0] * f[1] - r[1] * f[0] == pytest.approx(0.0, abs=1e-12)    # no yaw moment
        assert r[0] * f[0] + r[1] * f[1] < 0.0                               # into the surface
    assert contact_facing_yaw_rad(d[0], d[1], 6 * n[0], 6 * n[1], n[0], n[1], 0.3) == \
        pytest.approx(facing_yaw_rad(d, n + (0.0,), 0.3), abs=1e-12)
    # friction 10 x the normal force: the turn stops at the limit
    t = (-n[1], n[0])
    psi = contact_facing_yaw_rad(d[0], d[1], 1.0 * n[0] + 10 * t[0], 1.0 * n[1] + 10 * t[1],
                                 n[0], n[1], 0.3)
    assert abs(wrap_pi(psi - facing_yaw_rad(d, n + (0.0,), 0.3))) == \
        pytest.approx(MAX_CONTACT_OFFSET_RAD, abs=1e-12)
    assert contact_facing_yaw_rad(d[0], d[1], 1.0, 2.0, 0.0, 0.01, 0.3) == pytest.approx(0.3)


def test_push_heading_modes():
    """push_heading_rad: held, facing the normal at the tip, along the contact force."""
    from aerotool.mission.heading import (HEADING_FORCE, HEADING_HELD, HEADING_NORMAL,
                                 contact_facing_yaw_rad, push_heading_rad)
    args = (0.35, 0.0, -5.0, 1.5, -1.0, 0.0)
    assert push_heading_rad(HEADING_HELD, *args, 0.4) == 0.4
    assert push_heading_rad(HEADING_NORMAL, *args, 0.4) == pytest.approx(0.0, abs=1e-15)
    assert push_heading_rad(HEADING_FORCE, *args, 0.4) == \
        contact_facing_yaw_rad(*args, 0.4) == pytest.approx(math.atan2(-1.5, 5.0))   # along -f
