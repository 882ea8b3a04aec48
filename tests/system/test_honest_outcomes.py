"""Honest outcomes (issue 14): a collision aborts (exit 1, "aborted: collision: ..."), with the
real numbers; phases that end on their timer say how far short they ended."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from aerotool.mission.model import default_mission_path, load_mission
from aerotool.offboard.core import OffboardCore, Sample
from aerotool.wire import wire

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "aerotool.cli"]
TIP = (0.7, 0.0, -1.3)
D = (0.35, 0.0, -0.3)
COM = tuple(a - b for a, b in zip(TIP, D))
DT = 4000


def _mission(**changes):
    m = load_mission(default_mission_path())
    for section, kw in changes.items():
        m = m.replace(section, **kw)
    return m


def S(t_us, *, pos=COM, armed=True, mode="OFFBOARD", landed=False):
    return Sample(t_us, pos, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                  t_us, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), armed, mode, landed)


# ------------------------------------------------------------------ the wire rule
@pytest.mark.parametrize("text, reason", [
    ("collision: arm or body touches the ground", "collision: arm or body touches the ground"),
    ("hard landing: touch-down at 5.09 m/s > 2 m/s",
     "collision: hard landing: touch-down at 5.09 m/s > 2 m/s"),
    ("tool tip touches the surface at (1.000, 0.000, -1.300) m NED", None),
    ("Mode changed to Hold", None),
])
def test_collision_reason_of_a_statustext(text, reason):
    assert wire.collision_reason(text) == reason


def test_the_plant_texts_carry_the_prefix_and_enough_digits():
    """The issue's "0.200 m < arm radius 0.2 m": the numbers must disagree in print."""
    from aerotool.sitl_plant import kernels as K
    from aerotool.sitl_plant.physics import Physics

    ph = Physics(_mission())
    e0, e1 = ph.EV[0], ph.EV[1]
    e0.j, e0.code, e0.values[0] = 0, K.EV_COLL_BODY, 0.2 - 3e-6
    e1.j, e1.code, e1.values[0] = 0, K.EV_HARD, 2.5
    (_, k0, t0), (_, k1, t1) = ph.decode_events(2)
    assert k0 == "collision" and wire.collision_reason(t0) == t0
    h = float(re.search(r"centre of mass ([0-9.]+) m", t0).group(1))
    assert h < 0.2 and "0.003 mm deep" in t0
    assert k1 == "hard_landing" and wire.collision_reason(t1).startswith("collision: hard landing")


# ------------------------------------------------------------------ the core
def _airborne_core(accel=False, **run):
    m = _mission(task=dict(phases=("approach", "force", "retreat")), run=run)
    core = OffboardCore(m, accel=accel)
    t = 0
    for _ in range(20):
        out = core.step(S(t))
        t += DT
    assert not out.done and core.phase == "approach"
    return core, t


@pytest.mark.parametrize("accel", [False, True])
def test_a_reported_collision_aborts_at_the_next_sample(accel):
    core, t = _airborne_core(accel)
    core.note_collision("collision: body sphere touches the surface: h 0.199 m < 0.2 m")
    o = core.step(S(t))
    assert o.done and o.outcome == ("aborted: collision: body sphere touches the surface: "
                                    "h 0.199 m < 0.2 m")
    assert o.requests == ["hold"] and o.status["phase"] == "abort"
    core.note_collision("collision: another one")                # the first one is the reason
    assert core.step(S(t + DT)).outcome.endswith("h 0.199 m < 0.2 m")


def test_collision_aborts_false_flies_on():
    core, t = _airborne_core(collision_aborts=False)
    core.note_collision("collision: arm or body touches the ground")
    o = core.step(S(t))
    assert not o.done and core.phase == "approach"


def test_goto_that_ends_on_its_timer_says_how_far_short():
    m = _mission(task=dict(phases=("goto",)))
    core = OffboardCore(m)
    start = (0.0, 0.0, -1.0)
    t, events = 0, []
    while not core.done and t < 30_000_000:
        out = core.step(S(t, pos=start))                    # the vehicle never moves
        events += out.events
        t += DT
    texts = [e[2] for e in events if e[1] == "phase"]
    short = 0.7 - 0.35 - 0.0                                 # tip (0.35, 0, -1.3) vs (0.7, 0, -1.3)
    assert any(f"(goto timed out {short:.3f} m short)" in x for x in texts), texts
    assert not any("start pose reached" in x for x in texts)
    assert any(e[0] == "warning" and e[1] == "goto" for e in events)


def test_goto_that_arrives_says_reached():
    m = _mission(task=dict(phases=("goto",)))
    core = OffboardCore(m)
    t, events = 0, []
    while not core.done and t < 30_000_000:
        events += core.step(S(t)).events                    # already at the start pose
        t += DT
    texts = [e[2] for e in events if e[1] == "phase"]
    assert any("(start pose reached, tip 0.000 m off)" in x for x in texts), texts


# ------------------------------------------------------------------ end to end
def _collide(tmp_path, extra=""):
    text = (ROOT / "mission" / "wall.toml").read_text()
    text = text.replace("tip_offset_frd_m = [0.35, 0.0, -0.3]", "tip_offset_frd_m = [0.25, 0.0, -0.35]")
    # the controller of issue 14's wall.toml: the paper's 1 s ramp and (13) (since issue 20
    # wall.toml ramps over 2 s with a stiffer (13) and its integral: this tool no longer collides)
    text = re.sub(r"^force_ramp_time_s = 2\.0.*$", "force_ramp_time_s = 1.0", text, flags=re.M)
    text = re.sub(r"^tangential_(k|b|ki) = .*\n", "", text, flags=re.M)
    text = text.replace('name = "wall"', 'name = "collide"') + extra
    p = tmp_path / "collide.toml"
    p.write_text(text)
    return p


def _fly_and_review(tmp_path, mission):
    log = tmp_path / "run.mcap"
    r = subprocess.run(CLI + ["fly", str(mission), "--log", str(log), "--quiet"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    rv = subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True, text=True,
                        timeout=120)
    return r, json.loads(rv.stdout)


@pytest.mark.flight
def test_the_issues_collision_aborts_fly_with_exit_1_and_the_real_distance(tmp_path):
    """issue 14: tip_offset_frd_m = [0.25, 0, -0.35]: the body touches the wall in the retreat;
    fly said "completed" (exit 0) while the review said FAIL."""
    r, s = _fly_and_review(tmp_path, _collide(tmp_path))
    assert r.returncode == 1, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("aerotool fly: mission aborted: collision: body sphere touches the "
                           "surface"), last
    assert s["outcome"].startswith("aborted: collision: body sphere") and not s["completed"]
    h = float(re.search(r"centre of mass ([0-9.]+) m < arm radius 0.2 m", last).group(1))
    assert h < 0.2
    assert "warning: [tool] tip_offset_frd_m, [vehicle] arm_radius_m" in r.stderr   # foretold


@pytest.mark.flight
def test_with_collision_aborts_false_the_exit_code_agrees_with_the_outcome(tmp_path):
    r, s = _fly_and_review(tmp_path, _collide(tmp_path, "\n[run]\ncollision_aborts = false\n"))
    assert s["completed"] is True and r.returncode == 0, r.stderr
    assert s["verdict"] == "FAIL" and any(e["name"] == "collision" for e in s["failsafes"])


def test_the_body_never_sits_inside_the_wall(tmp_path):
    """issue 14: with tip_offset_frd_m = [0.1, 0, -0.5] the body sat inside the wall for 4.7 s:
    the surface stopped only the tool tip. Now the arm ends and the centre of mass are contact
    points: flown on past the collision, no body point is ever more than a spring's give inside
    the wall, and the wall's push on the body is in /truth."""
    from aerotool.inprocess import fly_in_process
    from aerotool.mission.surfaces import make_surface

    m = _mission(tool={"tip_offset_frd_m": (0.1, 0.0, -0.5)}, run={"collision_aborts": False})
    res = fly_in_process(m)
    surf = make_surface(m.surface)
    a = m.vehicle.arm_radius_m / 2 ** 0.5
    points = [(a, a, 0.0), (a, -a, 0.0), (-a, -a, 0.0), (-a, a, 0.0), (0.0, 0.0, 0.0)]

    def deepest(t):
        w, x, y, z = t["quaternion_wxyz"]
        r = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
             (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
             (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
        p = t["position_ned_m"]
        return min(surf.h_n(*(p[i] + sum(r[i][k] * b[k] for k in range(3)) for i in range(3)))[0]
                   for b in points)

    touching = [t for t in res.truth if deepest(t) < 0.0]
    assert any(t["collision"] for t in res.truth)
    assert touching, "the body never reached the wall: the case does not test anything"
    assert min(deepest(t) for t in res.truth) > -0.02          # K = 3000 N/m: a few N, a few mm
    pushes = [t["body_contact_force_ned_n"] for t in touching]
    assert max(abs(f[0]) for f in pushes) > 0.5                # the wall pushes the body back


def test_in_process_a_collision_aborts_as_over_the_wire(tmp_path):
    """The in-process runner hands the plant's collision events to its offboard core, as the
    client hands it the STATUSTEXT: the same abort, at the same sample, as `aerotool fly`."""
    from aerotool.inprocess import fly_in_process

    m = load_mission(_collide(tmp_path))
    res = fly_in_process(m)
    assert res.outcome.startswith("aborted: collision: body sphere touches the surface"), \
        res.outcome
    hit = next(e[0] for e in res.events if e[1] == "plant" and e[3] == "collision")
    abort = next(e[0] for e in res.events if e[1] == "offboard" and e[3] == "abort")
    assert 0.0 < abort - hit <= 2.0 / m.controller.telemetry_rate_hz + 1e-9
    off = load_mission(_collide(tmp_path, "\n[run]\ncollision_aborts = false\n"))
    assert fly_in_process(off).outcome == "completed"
