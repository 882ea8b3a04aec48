"""The paper's cases as missions (mission/paper/*.toml, docs/paper.md): each outcome asserted.

Every mission is flown in one process (aerotool.inprocess, the same cores and lockstep sequence as
`aerotool fly`); one of them is also flown as two OS processes to prove the files fly. Each test
asserts what really happens in our plant, which is not always what the paper says: docs/paper.md
gives the reasons, with the numbers these tests check.
"""

import dataclasses
import json
import math
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest

from aerotool.inprocess import fly_in_process
from paper_loop import paper_loop
from aerotool.mission.model import Controller, default_mission_path, load_mission
from aerotool.offboard import internal_dynamics as idyn

PAPER = Path(default_mission_path()).parent / "paper"
CLI = [sys.executable, "-m", "aerotool.cli"]
HYBRID = ("approach", "force", "retreat")
NO_NOISE = dict(force_noise_n=0.0, gyro_noise_rad_s=0.0, accel_noise_m_s2=0.0, torque_noise_nm=0.0)

# What each paper mission changes with respect to wall.toml flown with the paper's laws
# (internal_damping_1_s = 0): the case, and nothing else (docs/paper.md, "The missions"). A change
# of wall.toml fails this on purpose: carry it into mission/paper/ (or not) deliberately.
EXPECTED_DIFF = {       # besides max_tilt_deg = 70, the escape detector every paper mission pins
    "fig2_nu3_action": {"controller.nu3_mode"},
    "fig2_nu3_action_frictionless": {"controller.nu3_mode", "surface.friction_coefficient"},
    "fig3_tool_above": {"tool.tip_offset_frd_m", "controller.force_desired_n",
                        "vehicle.arm_radius_m"},
    "escape_force_step": {"controller.force_ramp_time_s"},
    "stable_force_ramp": set(),
    # the tool below: landing gear longer than d3 (the plant's ground touches the tip too)
    "tool_below": {"tool.tip_offset_frd_m", "vehicle.landing_gear_height_m"},
    "tool_below_nu3_action": {"tool.tip_offset_frd_m", "vehicle.landing_gear_height_m",
                              "controller.nu3_mode", "controller.max_rate_rad_s",
                              "controller.max_nu_rad_s", "run.collision_aborts"},
}


def mission(name: str, **sections):
    """A paper mission, optionally with some fields changed: section={key: value}."""
    m = load_mission(PAPER / f"{name}.toml")
    for sec, kv in sections.items():
        m = m.replace(sec, **kv)
    return m


@lru_cache(maxsize=None)
def _fly_cached(name: str, frozen: tuple, seed):
    sections = {sec: dict(kv) for sec, kv in frozen}
    m = mission(name, **sections)
    return m, fly_in_process(m, seed=seed)


def fly(name: str, seed=None, **sections):
    """(mission, result) of an in-process run; identical requests share one run."""
    frozen = tuple(sorted((sec, tuple(sorted(kv.items()))) for sec, kv in sections.items()))
    return _fly_cached(name, frozen, seed)


def event_time(res, name: str, source: str = "offboard"):
    return next((e[0] for e in res.events if e[1] == source and e[3] == name), None)


def phase_start(res, phase: str):
    return next((e[0] for e in res.events if e[1] == "offboard" and e[3] == "phase"
                 and e[4].startswith(f"{phase} at")), None)


def tilt_deg(truth) -> float:
    w, x, y, z = truth["quaternion_wxyz"]
    r33 = (w * w - x * x - y * y + z * z) / (w * w + x * x + y * y + z * z)
    return math.degrees(math.acos(max(-1.0, min(1.0, r33))))


def force_metrics(m, res):
    """(force RMS error / f_d, tangential RMS m) over the steady part of the force phase."""
    fd = m.controller.force_desired_n
    ferr, qerr = [], []
    for s in res.status:
        if s["phase"] == "force" and s["force_desired_n"] >= fd - 1e-9 and \
                s["force_normal_n"] == s["force_normal_n"]:
            ferr.append(s["force_normal_n"] - fd)
            qerr.append(math.hypot(s["q_l_m"][0] - s["q_d_m"][0], s["q_l_m"][1] - s["q_d_m"][1]))
    rms = lambda v: math.sqrt(sum(x * x for x in v) / len(v))   # noqa: E731
    return rms(ferr) / fd, rms(qerr)


def max_abs_nu3(res, phases=HYBRID) -> float:
    return max(abs(s["nu"][2]) for s in res.status if s["phase"] in phases)


def nu12_end_of_force(res, window_s: float = 2.0) -> float:
    """max |(nu1, nu2)| over the last window_s of the force phase, rad/s."""
    f = [s for s in res.status if s["phase"] == "force"]
    t1 = f[-1]["t_s"]
    return max(math.hypot(s["nu"][0], s["nu"][1]) for s in f if s["t_s"] > t1 - window_s)


# ------------------------------------------------------------------------------------ the files

def test_every_paper_mission_loads_and_changes_only_its_case():
    # the paper's cases fly the paper's rate loop on the 30 N vehicle (tests/paper_loop.py)
    # ... and the paper's laws: no damping injection, (13) with the paper's k, b and no integral,
    # its 1 s force ramp (wall.toml's stiffer (13) with k_i and 2 s ramp: ours, DEVNOTES issue 20)
    paper13 = {f: getattr(Controller(), f) for f in ("tangential_k", "tangential_b",
                                                      "tangential_ki", "force_ramp_time_s",
                                                      "internal_damping_v_crit_rad_s")}
    wall = paper_loop(load_mission(default_mission_path())).replace(
        "controller", internal_damping_1_s=0.0, **paper13)
    names = sorted(p.stem for p in PAPER.glob("*.toml"))
    assert names == sorted(EXPECTED_DIFF)
    for name in names:
        m = load_mission(PAPER / f"{name}.toml")
        assert m.controller.internal_damping_1_s == 0.0, name        # the paper's laws
        assert m.controller.tangential_ki == 0.0, name
        assert m.vehicle.drag_n_s_m == 0.0, name                     # ... and rigid body,
        assert m.vehicle.angular_damping_nm_s_rad == 0.0, name       # no air (docs/drag.md)
        assert m.meta.name.startswith("paper-"), name
        diff = set()
        for sec in ("vehicle", "tool", "surface", "ground", "sensors", "plant", "controller",
                    "task", "link", "run"):       # not [px4]: the paper loop ignores it
            a, b = getattr(m, sec), getattr(wall, sec)
            for f in dataclasses.fields(a):
                if getattr(a, f.name) != getattr(b, f.name):
                    diff.add(f"{sec}.{f.name}")
        if m.controller.nu3_mode == "stabilize":
            diff.discard("controller.nu3_eps")                   # 2.0 = the default, restated
        # every paper mission flies at 250 Hz, the rate docs/paper.md was measured at
        assert diff == EXPECTED_DIFF[name] | {"controller.max_tilt_deg", "vehicle.drag_n_s_m",
                                              "vehicle.angular_damping_nm_s_rad"}, name


# ------------------------------------------------------------------- Fig. 2 / Fig. 4: (26)

def test_fig2_nu3_action_with_friction_is_aborted_by_a_spin_about_the_tool_axis():
    m, res = fly("fig2_nu3_action")
    assert res.outcome.startswith("aborted: internal dynamics")
    assert " in force" in res.outcome
    t_c = event_time(res, "contact")
    assert t_c is not None and res.t_end_s - t_c > 3.0    # not the contact transient: later
    assert max_abs_nu3(res) > 8.0                         # (26) spins the vehicle up
    # the same task with nu3 holding the heading completes, nu3 stays small
    _, yaw = fly("stable_force_ramp")
    assert yaw.outcome == "completed"
    assert max_abs_nu3(yaw) < 3.0
    # not a noise accident: no seed completes it
    for seed in (2, 3):
        _, r = fly("fig2_nu3_action", seed=seed)
        assert r.outcome.startswith("aborted: internal dynamics"), seed


def test_fig2_nu3_action_without_friction_completes_but_so_does_nu3_yaw():
    m, res = fly("fig2_nu3_action_frictionless")
    assert res.outcome == "completed"
    f_rel, q_rms = force_metrics(m, res)
    assert f_rel <= 0.02 and q_rms <= 0.005
    _, yaw = fly("fig2_nu3_action_frictionless", controller={"nu3_mode": "yaw"})
    assert yaw.outcome == "completed"

    def unsafe_fraction(r):   # share of the force phase in the paper's "dangerous" half-plane
        f = [s["nu"][1] for s in r.status if s["phase"] == "force"]
        return sum(1 for v in f if v < 0.0) / len(f)

    # (26) does not pull (nu1, nu2) out of the dangerous half-plane any more than yaw control
    assert abs(unsafe_fraction(res) - unsafe_fraction(yaw)) < 0.05
    assert 0.4 < unsafe_fraction(res) < 0.6                # a swing about the origin


def test_internal_damping_rescues_the_nu3_action_with_friction():
    """wall.toml's addition (internal_damping_1_s = 0.5) on the Fig. 2 case."""
    m, res = fly("fig2_nu3_action", controller={"internal_damping_1_s": 0.5})
    assert res.outcome == "completed"
    f_rel, q_rms = force_metrics(m, res)
    assert f_rel <= 0.02 and q_rms <= 0.005
    assert nu12_end_of_force(res) < 0.5


def test_on_a_planar_task_the_nu3_action_is_inert():
    """THEORY 8 / item 9 E-F: nu1 = psi = 0 is invariant and (26) gives nu3 = 0 on it. Noise-free
    and without tangential motion the step case is exactly planar: (26) changes nothing."""
    planar = dict(sensors=NO_NOISE, task={"trajectory": "hold"})
    _, zero = fly("escape_force_step", controller={"nu3_mode": "zero"}, **planar)
    _, act = fly("escape_force_step", controller={"nu3_mode": "stabilize"}, **planar)
    assert zero.outcome.startswith("aborted: internal dynamics")
    assert act.outcome == zero.outcome and act.t_end_s == zero.t_end_s
    assert max_abs_nu3(act) < 1e-9
    # with sensor noise the tiny nu1 is multiplied by k (1 + nu2^2): (26) spins up and aborts
    # no later than nu3 = 0 does
    _, noisy = fly("escape_force_step", controller={"nu3_mode": "stabilize"})
    _, noisy_yaw = fly("escape_force_step")
    assert max_abs_nu3(noisy) > 5.0
    assert noisy.outcome.startswith("aborted: internal dynamics")
    assert noisy.t_end_s <= noisy_yaw.t_end_s


# ---------------------------------------------------------------------------------- Fig. 3

def _pitch_saturation(m):
    """(result, share of the force phase with |pitch torque| at its limit)."""
    rec = []

    def hook(plant, sample, out):
        rec.append((out.status["phase"], plant.physics.torque_frd_nm[1]))

    res = fly_in_process(m, on_step=hook, keep=False)
    lim = m.vehicle.max_torque_nm[1]
    f = [tq for ph, tq in rec if ph == "force"]
    return res, sum(1 for tq in f if abs(tq) >= lim - 1e-9) / len(f)


@pytest.mark.flight
def test_fig3_tool_above_is_stable_without_the_nu3_action():
    m, res = fly("fig3_tool_above")
    assert res.outcome == "completed"
    assert m.controller.nu3_mode == "yaw"
    assert max(tilt_deg(t) for t in res.truth) < 35.0
    _, q_rms = force_metrics(m, res)
    assert q_rms <= 0.005
    assert not any(e[3] == "collision" for e in res.events)   # the tool reaches past the rotors
    _, sat = _pitch_saturation(m)
    assert sat == 0.0
    # even a step in f_d (THEORY item 9 case A) is stable with this tool (the step's kick makes
    # the body graze the collision sphere, 0.3 mm: in process too that aborts now, as over the
    # wire, so the stability claim is flown with collision_aborts off) ...
    _, step = fly("fig3_tool_above", controller={"force_ramp_time_s": 0.0})
    assert step.outcome.startswith("aborted: collision: body sphere touches the surface")
    _, step = fly("fig3_tool_above", controller={"force_ramp_time_s": 0.0},
                  run={"collision_aborts": False})
    assert step.outcome == "completed"
    # ... while the Fig. 2 tool (|d1/d3| 1.17 instead of 0.375) escapes under the same 4 N step
    _, fig2 = fly("escape_force_step", controller={"force_desired_n": 4.0})
    assert fig2.outcome.startswith("aborted: internal dynamics")


def test_fig3_tool_at_6_n_saturates_the_pitch_torque_and_is_aborted():
    """Why fig3_tool_above.toml pushes 4 N: the contact moment d x R^T f_e (lever |d3| = 0.4 m)."""
    m = mission("fig3_tool_above", controller={"force_desired_n": 6.0})
    res, _ = _pitch_saturation(m)     # the swing grazes the body sphere first (0.1 mm): honest
    assert res.outcome.startswith("aborted: collision: body sphere touches the surface")
    m = mission("fig3_tool_above", controller={"force_desired_n": 6.0},
                run={"collision_aborts": False})
    res, sat = _pitch_saturation(m)
    assert res.outcome.startswith("aborted: internal dynamics")
    assert "(after pitch saturated: " in res.outcome      # the reason names what came first
    assert sat > 0.3
    roomy = mission("fig3_tool_above", controller={"force_desired_n": 6.0},
                    vehicle={"max_torque_nm": (3.0, 3.0, 1.0)}, run={"collision_aborts": False})
    assert fly_in_process(roomy, keep=False).outcome == "completed"


# ------------------------------------------------------- finite-time escape: step vs ramp

def test_step_in_force_escapes_in_finite_time_and_is_aborted():
    m, res = fly("escape_force_step")
    assert res.outcome.startswith("aborted: internal dynamics")
    t_c = event_time(res, "contact")
    assert t_c is not None and 0.0 < res.t_end_s - t_c < 1.0
    d = m.tool.tip_offset_frd_m
    v_crit = idyn.planar_escape_pitch_rate(d)            # 3.19 rad/s (THEORY 8)
    sign = idyn.planar_dangerous_sign(d)                 # nu2 < 0: nose down
    after = [s for s in res.status if s["t_s"] >= t_c]
    crossed = [s["t_s"] for s in after if sign * s["nu"][1] > v_crit]
    assert crossed and crossed[0] < res.t_end_s          # passed the planar threshold first
    assert max(abs(s["nu"][0]) for s in after) < 1.0     # almost planar: a pitch escape


def test_the_same_with_the_force_ramp_is_stable_but_undamped():
    m, res = fly("stable_force_ramp")
    assert res.outcome == "completed"
    f_rel, q_rms = force_metrics(m, res)
    assert f_rel <= 0.02 and q_rms <= 0.005
    assert nu12_end_of_force(res) > 0.8                  # THEORY 7: nothing damps the swing
    _, damped = fly("stable_force_ramp", controller={"internal_damping_1_s": 0.5})
    assert nu12_end_of_force(damped) < 0.5


def test_over_a_long_force_phase_the_undamped_swing_grows_until_the_monitor_aborts():
    """'Stable' holds for the 12 s task only: the discrete-time loop pumps the centre slowly."""
    long = dict(task={"force_duration_s": 48.0}, run={"max_duration_s": 120.0})
    _, res = fly("stable_force_ramp", **long)
    assert res.outcome.startswith("aborted: internal dynamics")
    assert " in force" in res.outcome
    assert res.t_end_s - event_time(res, "contact") > 12.0
    _, damped = fly("stable_force_ramp", controller={"internal_damping_1_s": 0.5}, **long)
    assert damped.outcome == "completed"
    assert nu12_end_of_force(damped) < 0.6


# ------------------------------------------------------------------- Theorem 1: tool below

def test_tool_below_escapes_in_the_approach_before_contact():
    m, res = fly("tool_below")
    assert idyn.theorem1_necessary_condition_met(m.tool.tip_offset_frd_m) is False
    assert res.outcome.startswith("aborted: internal dynamics")
    assert " in approach" in res.outcome
    assert event_time(res, "contact") is None
    assert event_time(res, "contact", source="plant") is None
    t_a = phase_start(res, "approach")
    assert t_a is not None and 0.0 < res.t_end_s - t_a < 2.5
    # free flight before it (centre-of-mass control, no internal dynamics) was calm
    assert max(tilt_deg(t) for t in res.truth if t["t_s"] < t_a) < 10.0


@pytest.mark.parametrize("seed", [None, 2])
def test_nu3_action_with_the_tool_below_flips_over_and_falls_instead_of_hovering_inverted(seed):
    """The paper: (26) makes d = [0.35, 0, 0.3] converge to (theta, psi) = (0, pi). That state
    needs thrust -m g (THEORY 7); lambda >= 0, so the vehicle rolls over and falls. (The tumble
    after the fall is chaotic; only what every seed shares is asserted.)"""
    m, res = fly("tool_below_nu3_action", seed=seed)
    assert res.outcome != "completed"
    tilts = [(t["t_s"], tilt_deg(t)) for t in res.truth]
    t_a = phase_start(res, "approach")
    t90 = next(t for t, a in tilts if a > 90.0)
    assert 0.5 < t90 - t_a < 2.0                          # rolls over soon after the tip law starts
    assert max(a for _, a in tilts) > 150.0
    # upside down, the decoding asks for negative thrust: lambda sits at its clamp 0
    inverted = [s for s, tr in zip(res.status, res.truth) if tilt_deg(tr) > 120.0]
    assert len(inverted) >= 0.1 * m.plant.control_rate_hz
    assert sum(1 for s in inverted if s["thrust_n"] == 0.0) >= 0.9 * len(inverted)
    # ... so it falls: the body reaches the ground (CoM within an arm radius of it) before any
    # contact of the tip with the wall
    hit = min(e[0] for e in res.events if e[1] == "plant" and e[3] in ("hard_landing", "collision"))
    assert max(t["position_ned_m"][2] for t in res.truth if t["t_s"] > t90) > -m.vehicle.arm_radius_m
    wall = event_time(res, "contact", source="plant")
    assert wall is None or wall > hit


# ------------------------------------------------------------------------ two processes

@pytest.mark.flight
def test_a_paper_mission_flies_with_aerotool_fly(tmp_path):
    """The files fly with the reviewer-facing command; the two-process run ends as in process."""
    log = tmp_path / "escape.mcap"
    r = subprocess.run(CLI + ["fly", str(PAPER / "escape_force_step.toml"), "--log", str(log),
                              "--quiet"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert "mission aborted: internal dynamics" in r.stderr
    rv = subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True, text=True,
                        timeout=60)
    assert rv.returncode == 0, rv.stderr
    s = json.loads(rv.stdout)
    _, res = fly("escape_force_step")
    assert s["outcome"].startswith(res.outcome)         # lockstep: the same run
    # issue 22: the escape's Hold crashes into the wall; the outcome names it and its forces
    # (in process the run ends at the outcome: no tail is flown)
    assert "; then collision: body sphere touches the surface" in s["outcome"]
    assert " N on the tip, " in s["outcome"]
    # issue 14: the abort names the saturation that came first; the review gives its share
    assert "(after pitch saturated: " in s["outcome"]
    assert s["saturation"]["force_phase_pct"]["pitch"] > 10.0
    assert s["run"]["mission"] == "paper-escape-force-step"
    assert s["contact"]["first_touch_s"] is not None
    assert s["attitude"]["max_tilt_deg"] > 70.0
    assert s["verdict"] == "FAIL"
