"""q_d(t): derivatives against finite differences, continuity, rest at both ends, end points."""

import math

import pytest

from aerotool.mission.model import Task
from aerotool.mission.trajectories import Trajectory, make_trajectory

Q0 = (0.3, -1.2)
D = 12.0


def _all():
    return [
        Trajectory("hold", Q0, duration_s=D),
        Trajectory("line", Q0, (0.3, -0.1), 5.0, duration_s=D),
        Trajectory("line", Q0, (0.3, -0.1), 20.0, duration_s=D),       # period > duration
        Trajectory("sine", Q0, (0.3, 0.1), 15.7, duration_s=D),
        Trajectory("sine", Q0, (0.3, 0.0), 2.0, duration_s=D, blend_s=0.5),
        Trajectory("circle", Q0, (0.2, 0.0), 6.0, duration_s=D),
        Trajectory("waypoints", Q0, waypoints_q=((0.2, 0.0), (0.2, 0.1), (0.0, 0.0)),
                   duration_s=D),
    ]


def _id(tr):
    return f"{tr.kind}-{tr.period_s:g}"


@pytest.mark.parametrize("tr", _all(), ids=_id)
def test_derivatives_match_finite_differences(tr):
    h = 1e-5
    for i in range(1, 240):
        t = i * (D + 1.0) / 240 - 0.5
        q, qd, qdd = tr.at(t)
        qp, qdp, _ = tr.at(t + h)
        qm, qdm, _ = tr.at(t - h)
        for k in range(2):
            assert qd[k] == pytest.approx((qp[k] - qm[k]) / (2 * h), abs=1e-6)
            assert qdd[k] == pytest.approx((qdp[k] - qdm[k]) / (2 * h), abs=1e-5)


@pytest.mark.parametrize("tr", _all(), ids=_id)
def test_continuous_and_at_rest_at_both_ends(tr):
    # no jumps in q, qdot, qddot on a fine grid (steps bounded by a Lipschitz-like bound)
    dt = 1e-3
    prev = tr.at(-dt)
    for i in range(int((D + 1.0) / dt)):
        cur = tr.at(i * dt)
        for k in range(2):
            assert abs(cur[0][k] - prev[0][k]) < 1e-2 * dt * 100     # |qdot| < 1 unit/s here
            assert abs(cur[1][k] - prev[1][k]) < 5.0 * dt            # |qddot| bounded
            assert abs(cur[2][k] - prev[2][k]) < 50.0 * dt           # |jerk| bounded
        prev = cur
    q, qd, qdd = tr.at(0.0)
    assert q == pytest.approx(Q0, abs=1e-12)
    assert qd == pytest.approx((0.0, 0.0), abs=1e-12)
    assert qdd == pytest.approx((0.0, 0.0), abs=1e-12)
    q, qd, qdd = tr.at(D)
    assert qd == pytest.approx((0.0, 0.0), abs=1e-9) and qdd == pytest.approx((0.0, 0.0), abs=1e-9)
    assert tr.at(D + 5.0)[0] == pytest.approx(q, abs=1e-12) == tr.final()


def test_end_points():
    line = Trajectory("line", Q0, (0.3, -0.1), 5.0, duration_s=D)
    assert line.at(5.0)[0] == pytest.approx((0.6, -1.3))
    assert line.at(2.5)[0] == pytest.approx((0.45, -1.25))             # minimum-jerk midpoint
    # peak speed of a minimum-jerk line: 1.875 A / L at the middle
    assert line.at(2.5)[1][0] == pytest.approx(1.875 * 0.3 / 5.0)
    wp = Trajectory("waypoints", Q0, waypoints_q=((0.2, 0.0), (0.2, 0.1), (0.0, 0.0)),
                    duration_s=D)
    assert wp.at(4.0)[0] == pytest.approx((0.5, -1.2))
    assert wp.at(8.0)[0] == pytest.approx((0.5, -1.1))
    assert wp.at(12.0)[0] == pytest.approx(Q0)
    assert wp.at(4.0)[1] == pytest.approx((0.0, 0.0))                 # stops at each waypoint
    circle = Trajectory("circle", Q0, (0.2, 0.0), 6.0, duration_s=D)
    for t in (0.3, 2.0, 7.7, 11.9):                                   # stays on the circle
        q = circle.at(t)[0]
        assert math.hypot(q[0] - (Q0[0] - 0.2), q[1] - Q0[1]) == pytest.approx(0.2, abs=1e-12)


def test_sine_is_the_mission_sine_after_the_blend():
    """Past the blend, q_d = q0 + A sin(2 pi (t - blend/2) / T): the warped time lags t by tb/2."""
    tr = Trajectory("sine", Q0, (0.3, 0.0), 15.7, duration_s=D, blend_s=1.0)
    for t in (1.0, 3.0, 7.0, 10.9):
        q, qd, _ = tr.at(t)
        w = 2 * math.pi / 15.7
        assert q[0] == pytest.approx(Q0[0] + 0.3 * math.sin(w * (t - 0.5)), abs=1e-12)
        assert qd[0] == pytest.approx(0.3 * w * math.cos(w * (t - 0.5)), abs=1e-12)
        assert q[1] == Q0[1]


def test_make_trajectory_from_the_task_section():
    tr = make_trajectory(Task(), (0.0, 1.3))
    assert tr.kind == "sine" and tr.duration_s == Task().force_duration_s
    assert tr.amplitude == (0.3, 0.0) and tr.period_s == pytest.approx(15.7)
    with pytest.raises(ValueError):
        Trajectory("spiral", Q0)
    with pytest.raises(ValueError):
        Trajectory("waypoints", Q0, waypoints_q=())
