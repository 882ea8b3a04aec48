"""The feasibility rules of issue 22 (mission.feasibility): each stated formula and what `check`
says with it; the derived hover throttle; the odd inputs refused. The envelope suite that
calibrated the margins: mission/sweeps/envelope.toml, docs/envelope.md."""

import math
import subprocess
import sys

import pytest

from aerotool.mission import airframe as AF
from aerotool.mission import feasibility as F
from aerotool.mission.allocation import allocate, mixer
from aerotool.mission.model import (MissionError, default_mission_path, hover_thrust_norm, load_mission,
                           parse_mission)

CLI = [sys.executable, "-m", "aerotool.cli"]
WALL = default_mission_path().read_text()


def _m(extra: str, rc: str = "px4", held: bool = False):
    """wall.toml with some keys changed (TOML appended into the right sections); held: the
    planned heading held along the push ([controller] yaw_follows_contact = false)."""
    import tomllib

    from aerotool.sweep.spec import dumps_toml

    data = tomllib.loads(WALL)
    for sec, body in tomllib.loads(extra).items():
        data.setdefault(sec, {}).update(body)
    data["plant"]["rate_controller"] = rc
    if held:
        data["controller"]["yaw_follows_contact"] = False
    return parse_mission(dumps_toml(data), "m.toml")


def _texts(m, level=None):
    return [f.text for f in F.assess(m) if level is None or f.level == level]


# ---------------------------------------------------------------- the push's wrench
def test_friction_on_the_sliding_tip_is_mu_f_d_against_its_velocity_and_its_yaw_moment():
    """Mid-stroke of the wall's sine the tip slides along -east/+east: friction mu f_d opposes
    it, and its moment about body z is d1 times it (the tool along body x, level heading)."""
    m = _m("[surface]\nfriction_coefficient = 0.5\n")
    s = F.push_path(m, 5, follow=False)[1]          # t = 3 s: the sine at full speed, held
    fr = s.friction_n
    assert math.hypot(*fr) == pytest.approx(0.5 * 6.0, rel=1e-6)
    assert abs(fr[1]) == pytest.approx(3.0, rel=1e-6) and fr[0] == fr[2] == 0.0
    # the rotors must give -d x R^T f_e; about body z: d1 times the friction's body-y part
    fb_y = sum(s.R[i][1] * fr[i] for i in range(3))
    assert abs(s.tau_rotor_nm[2]) == pytest.approx(0.35 * abs(fb_y), rel=1e-6)
    assert abs(s.tau_rotor_nm[2]) > 0.9
    # the heading that follows the contact force (the tool along it) has no moment about body z
    sf = F.push_path(m, 5, follow=True)[1]
    assert abs(sf.tau_rotor_nm[2]) < 1e-9
    assert math.degrees(abs(sf.yaw_rad)) == pytest.approx(math.degrees(math.atan(0.5)), abs=1e-6)
    assert abs(s.tau_rotor_nm[2]) == pytest.approx(0.35 * 3.0, rel=0.03)   # R: a few deg of roll


def test_exact_motor_fractions_give_the_demanded_wrench():
    m = load_mission(default_mission_path())
    mx = mixer(m.vehicle)
    tau, thrust = (0.2, -0.6, 0.3), 17.0
    u = F.exact_motor_fractions(mx, tau, thrust)
    _, eff_n, unit = mx
    got = [sum(eff_n[a][i] * u[i] for i in range(4)) * unit[a] for a in range(4)]
    assert got == pytest.approx([*tau, thrust], abs=1e-9)
    # inside [0, 1] PX4's allocator gives the same motors (nothing to desaturate)
    assert allocate(*mx[:2], tau[0] / unit[0], tau[1] / unit[1], tau[2] / unit[2],
                    thrust / unit[3], 0).u == pytest.approx(u, abs=1e-9)


@pytest.mark.parametrize("extra, refused", [
    ("", False),
    ("[surface]\nfriction_coefficient = 0.5\n", True),    # the friction moment beyond the yaw
    ("[controller]\nforce_desired_n = 10.0\n", True),      # thrust + torque beyond the rotors
    ("[vehicle]\nmax_thrust_n = 30.0\n", True),
    ("[plant]\nstart_yaw_rad = 0.5236\n", False),          # 30 deg off: the go-to turns
    ("[controller]\nforce_desired_n = 4.0\n", False),
])
def test_px4_loop_the_push_is_refused_when_a_motor_leaves_0_1(extra, refused):
    m = _m(extra, held=True)
    assert not F.follows_contact(m)
    bad = _texts(m, F.IMPOSSIBLE)
    assert bool(bad) == refused, bad
    if refused:
        assert "would run at" in bad[0] and "MC_AIRMODE = 0" in bad[0]
        with pytest.raises(MissionError, match="motor . would run at"):
            F.require_feasible(m)


def test_px4_loop_a_motor_within_the_headroom_is_a_warning():
    m = _m("[tool]\ntip_offset_frd_m = [0.5, 0.0, -0.3]\n[vehicle]\nmax_thrust_n = 34.4\n")
    # a motor at 98.5 %
    assert any("leaves less than 2 %" in t for t in _texts(m, F.RISKY))
    # 94 % (a tool of 0.5 m) passed (flown 2.4 mm): no warning since the 2 % bar
    assert not _texts(_m("[tool]\ntip_offset_frd_m = [0.5, 0.0, -0.3]\n"), F.RISKY)
    assert not _texts(load_mission(default_mission_path()))        # the wall: 91 %, none


@pytest.mark.parametrize("extra", ["[surface]\nfriction_coefficient = 0.35\n",
                                   "[controller]\nforce_desired_n = 10.0\n",
                                   "[vehicle]\nmax_thrust_n = 30.0\n",
                                   "[surface]\nkind = \"cylinder\"\ncenter_ned_m = [1.4, 0.0, -1.0]\n"
                                   "radius_m = 0.4\n"])
def test_px4_loop_a_turned_heading_flies_what_holding_cannot(extra):
    """Where holding the planned heading needs a motor outside [0, 1], the controller turns it:
    facing the normal at the tip (the cylinder; flown 2.3 mm tangential) or along the contact
    force (friction, thrust; no moment on yaw): every motor inside [0, 1] along the push, not
    refused; following the force is warned of its swing (flown: completed, tangential 8-27 mm;
    beyond a 40 deg swing, mu 0.5, it is refused: the test below)."""
    from aerotool.mission.heading import HEADING_FORCE, HEADING_NORMAL
    m = _m(extra)
    mode = F.push_heading_mode(m)
    assert mode == (HEADING_NORMAL if "cylinder" in extra else HEADING_FORCE)
    mx = mixer(m.vehicle)
    for s in F.push_path(m, 31):
        u = F.exact_motor_fractions(mx, s.tau_rotor_nm, s.thrust_n)
        assert 0.0 <= min(u) and max(u) <= 1.0, (s.t_s, u)
    assert not _texts(m, F.IMPOSSIBLE)
    swing = [t for t in _texts(m, F.RISKY) if "follows the contact force" in t
             and "tangential bar" in t]
    assert bool(swing) == (mode == HEADING_FORCE)


def test_the_wall_and_a_push_the_rotors_hold_keep_the_planned_heading():
    """The default mission (motors 9 % inside their range) and a push at 94 % hold the planned
    heading as before: following is only for what holding cannot fly."""
    assert not F.follows_contact(load_mission(default_mission_path()))
    m = _m("[tool]\ntip_offset_frd_m = [0.5, 0.0, -0.3]\n")
    assert not F.follows_contact(m)
    assert {s.yaw_rad for s in F.push_path(m, 11)} == {0.0}
    assert not F.follows_contact(_m("[surface]\nfriction_coefficient = 0.5\n", held=True))
    assert not F.follows_contact(_m("[surface]\nfriction_coefficient = 0.5\n"
                                    "[controller]\nnu3_mode = \"stabilize\"\n"))


def test_paper_loop_the_push_is_held_against_its_torque_clamp():
    m = _m("[surface]\nfriction_coefficient = 0.5\n", rc="paper", held=True)   # 1.03 N m > 1.0
    bad = _texts(m, F.IMPOSSIBLE)
    assert bad and "about body z is 1.03" in bad[0] and "max_torque_nm" in bad[0]
    m = _m("[surface]\nfriction_coefficient = 0.35\n", rc="paper")   # 0.73 N m: fine
    assert not _texts(m, F.IMPOSSIBLE) and not _texts(m, F.RISKY)


# ---------------------------------------------------------------- geometry and dynamics
def test_the_planar_escape_threshold_is_the_internal_dynamics_one():
    from aerotool.offboard.internal_dynamics import planar_escape_pitch_rate
    for d in ((0.35, 0.0, -0.3), (0.8, 0.0, -0.15), (0.2, 0.0, -0.5), (0.3, 0.0, 0.2)):
        assert F.planar_escape_rate(d) == pytest.approx(planar_escape_pitch_rate(d), abs=1e-12)
    assert F.planar_escape_rate((0.0, 0.0, -0.3)) is None


def test_a_long_tool_low_above_the_centre_of_mass_is_warned_of_the_escape():
    """With the damping scaled for the well (wall.toml), the well's shape decides (v_crit / w0
    < 0.2, gamma = -d1/d3 > 3.5): d = [0.8, 0, -0.15] (gamma 5.3, 0.132) and [0.6, 0, -0.15]
    (gamma 4, v_crit 1.42) are warned (flown: both abort through both loops); [0.8, 0, -0.25]
    (gamma 3.2, v_crit 1.37, lower than the last) and [0.8, 0, -0.45] (the envelope's tool 0.8
    high, gamma 1.8) are not (both pass through the paper loop: 4.1 and 4.6 mm)."""
    warned = lambda d: [t for t in _texts(_m(f"[tool]\ntip_offset_frd_m = {d}\n", rc="paper"),
                                           F.RISKY) if "escape threshold" in t]
    texts = warned("[0.8, 0.0, -0.15]")
    assert len(texts) == 1 and "v_crit = 1.07 rad/s, only 0.132 of the well's w0" in texts[0], texts
    assert warned("[0.6, 0.0, -0.15]")
    assert not warned("[0.8, 0.0, -0.25]") and not warned("[0.8, 0.0, -0.45]")


def test_the_body_sphere_along_the_push_attitude_is_checked():
    texts = _texts(_m("[tool]\ntip_offset_frd_m = [0.2, 0.0, -0.3]\n"), F.RISKY)
    assert any("at the push attitude (22.8 deg tilt" in t and "clears the surface by" in t
               for t in texts), texts


def test_the_retreat_is_checked_for_the_body():
    """A tool below the body (Theorem 1's case) pushing a wall: the retreat at the push
    attitude moves the body through it; a warning there (those missions show the escape)."""
    m = load_mission(default_mission_path().parent / "paper" / "tool_below.toml")
    assert any("the retreat passes the body sphere" in t for t in _texts(m, F.RISKY))


# ---------------------------------------------------------------- noise, contact, lag, link
def test_the_internal_damping_grows_as_the_tools_escape_threshold_falls():
    """wall.toml: internal_damping_v_crit_rad_s = 3.0 leaves its own tool (v_crit 3.19 rad/s) at
    exactly 0.5 1/s; d = [0.6, 0, -0.2] (v_crit 1.63) gets 0.5 (3.0 / v_crit)^2; 0 turns the
    scaling off; a tool with d1 = 0 (no finite-time escape) keeps the constant."""
    wall = load_mission(default_mission_path())
    assert wall.controller.internal_damping_v_crit_rad_s == 3.0
    assert F.internal_damping_for_tool(wall) == wall.controller.internal_damping_1_s == 0.5
    low = _m("[tool]\ntip_offset_frd_m = [0.6, 0.0, -0.2]\n")
    vc = F.planar_escape_rate((0.6, 0.0, -0.2))
    assert 1.6 < vc < 1.66
    assert F.internal_damping_for_tool(low) == pytest.approx(0.5 * (3.0 / vc) ** 2)
    # with the scaled damping its well's shape (v_crit / w0 = 0.23, gamma 3) holds: no warning
    # (flown: completes through both loops, 2.5 mm through the paper's)
    assert not [t for t in _texts(low, F.RISKY) if "v_crit" in t]
    off = _m("[tool]\ntip_offset_frd_m = [0.6, 0.0, -0.2]\n"
             "[controller]\ninternal_damping_v_crit_rad_s = 0.0\n")
    assert F.internal_damping_for_tool(off) == 0.5
    # without the scaling the depth rule stands: v_crit 1.63 < 2 rad/s is warned
    assert [t for t in _texts(off, F.RISKY) if "v_crit = 1.63 rad/s (< 2" in t]
    down = _m("[tool]\ntip_offset_frd_m = [0.0, 0.0, -0.2]\n")
    assert F.internal_damping_for_tool(down) == 0.5


def test_the_rotors_yaw_capacity_and_the_force_following_warning_name_the_limit():
    """yaw_capacity_nm is the edge of the exact motor fractions: at it a motor sits at 0 or 1,
    2 % beyond it one is outside [0, 1]. mu 1.0 on the wall through PX4's loop: the held heading
    needs d1 mu f_d (about 1.9 N m) of yaw, far above what the rotors give at the push's thrust,
    and the warning says so with both numbers."""
    m = _m("[surface]\nfriction_coefficient = 1.0\n")
    mx = mixer(m.vehicle)
    s = F.push_path(m, F.PUSH_SAMPLES, F.HEADING_HELD)[20]
    cap = F.yaw_capacity_nm(mx, s.tau_rotor_nm, s.thrust_n)
    assert 0.05 < cap < 1.0
    edge = F.exact_motor_fractions(mx, (s.tau_rotor_nm[0], s.tau_rotor_nm[1], cap), s.thrust_n)
    assert min(min(edge), 1.0 - max(edge)) < 1e-6
    out = F.exact_motor_fractions(mx, (s.tau_rotor_nm[0], s.tau_rotor_nm[1], 1.02 * cap),
                                  s.thrust_n)
    assert min(out) < 0.0 or max(out) > 1.0
    # paper loop: the same push is a warning naming the clamp (its loop passes some of them)
    paper = _m("[surface]\nfriction_coefficient = 1.0\n", rc="paper")
    warn = [t for t in _texts(paper, F.RISKY) if "needs up to" in t]
    assert len(warn) == 1 and "max_torque_nm allows 1.00 N m" in warn[0], warn


@pytest.mark.parametrize("mu, airmode", [(0.5, 0), (0.5, 2), (1.0, 0)])
def test_px4_loop_a_force_following_heading_beyond_40_deg_is_refused(mu, airmode):
    """Issue 22 item 2 (the envelope suite's mu 0.5, mu 0.5 + MC_AIRMODE 2, mu 1.0): holding the
    heading needs d1 mu f_d of yaw, far beyond the rotors' drag, and following the contact force
    swings the heading 2 atan(mu) at each reversal (53 / 90 deg > FOLLOW_SWING_IMPOSSIBLE_DEG):
    every such PX4 run failed (85 of 85), so check refuses, in one line naming the friction key
    and the numbers."""
    m = _m(f"[surface]\nfriction_coefficient = {mu}\n[px4]\nMC_AIRMODE = {airmode}\n")
    bad = [f for f in F.assess(m) if f.level == F.IMPOSSIBLE]
    assert len(bad) == 1, bad
    f = bad[0]
    assert f.keys.startswith("[surface] friction_coefficient") and "\n" not in f.text
    need = float(f.text.split("needs ")[1].split(" N m")[0])
    cap = float(f.text.split("give at most ")[1].split(" N m")[0])
    swing = float(f.text.split("swings the heading ")[1].split(" deg")[0])
    assert abs(need - 0.35 * mu * 6.0) < 0.1 * need and cap < need / 3
    assert abs(swing - math.degrees(2.0 * math.atan(mu))) < 3.0 and swing > 40.0
    assert f"MC_AIRMODE = {airmode}" in f.text
    with pytest.raises(MissionError, match="friction_coefficient"):
        F.require_feasible(m)


def test_px4_loop_a_force_following_heading_below_40_deg_is_a_warning():
    """mu 0.35 on the wall (a 39 deg swing) completes through PX4's loop and fails the
    tangential bar (12.5 mm flown): a warning with the moment and the rotors' capacity, no
    refusal; the paper loop holds mu 0.5 and passes (4.7 mm): no refusal either."""
    m = _m("[surface]\nfriction_coefficient = 0.35\n")
    assert not [f for f in F.assess(m) if f.level == F.IMPOSSIBLE]
    warn = [t for t in _texts(m, F.RISKY) if "needs up to" in t]
    assert len(warn) == 1, warn
    need = float(warn[0].split("needs up to ")[1].split(" N m")[0])
    given = float(warn[0].split("give at most ")[1].split(" N m")[0])
    assert need > 0.7 and given < need / 2, warn[0]
    assert not [f for f in F.assess(_m("[surface]\nfriction_coefficient = 0.5\n", rc="paper"))
                if f.level == F.IMPOSSIBLE]


def test_the_noise_gain_is_per_rate_loop_and_grows_with_the_tools_height_and_the_mass():
    """G = NOISE_GAIN_MAX (px4 1.7, paper 1.4 at -d3 0.3 m, 1.5 kg) x max(0.5, (-d3 / 0.3) (m /
    1.5)): sigma 0.045 N at f_d 3.5 N without friction is 2.19 % through PX4's loop (warned) and
    1.80 % through the paper's (not); the same under a tool 0.45 m above the centre of mass
    (x 1.5) is warned through both, and under one 0.1 m above it the factor stops at 0.5."""
    case = ("[controller]\nforce_desired_n = 3.5\n[sensors]\nforce_noise_n = 0.045\n"
            "[surface]\nfriction_coefficient = 0.0\n")
    noise = lambda m: [t for t in _texts(m, F.RISKY) if "force_noise_n" in t]
    px4 = noise(_m(case, "px4"))
    assert len(px4) == 1 and "up to 1.7 x" in px4[0] and "= 2.2 % > the 2 % bar" in px4[0], px4
    assert noise(_m(case, "paper")) == []
    tall = case + "[tool]\ntip_offset_frd_m = [0.35, 0.0, -0.45]\n"
    assert F.noise_gain(_m(tall, "paper")) == pytest.approx(1.4 * 1.5)
    assert noise(_m(tall, "paper"))
    low = case + "[tool]\ntip_offset_frd_m = [0.35, 0.0, -0.1]\n"
    assert F.noise_gain(_m(low, "px4")) == pytest.approx(1.7 * 0.5)
    heavy = "[vehicle]\nmass_kg = 1.8\n"
    assert F.noise_gain(_m(heavy, "px4")) == pytest.approx(1.7 * 1.2)
    assert F.NOISE_GAIN_MAX["px4"] > F.NOISE_GAIN_MAX["paper"]


def test_sensor_noise_and_the_friction_floor_against_the_true_force_bar():
    """The bar is on the true force; the noise reaches it through (15) (noise_gain), and
    friction adds about 0.045 mu m g / f_d even without noise (f_d 2 N, mu 0.2: 0.066 N)."""
    texts = _texts(_m("[controller]\nforce_desired_n = 2.0\n"), F.RISKY)
    assert any("force_noise_n = 0.05 N is 2.50 % of f_d = 2 N" in t for t in texts), texts
    assert not any("force_noise_n" in t for t in _texts(load_mission(default_mission_path())))
    quiet = "[controller]\nforce_desired_n = 2.0\n[sensors]\nforce_noise_n = 0.0\n"
    floor = 0.045 * 0.2 * 1.5 * 9.81 / 2.0
    assert any(f"adds about {floor:.3f} N" in t for t in _texts(_m(quiet), F.RISKY))
    frictionless = quiet + "[surface]\nfriction_coefficient = 0.0\n"
    assert not any("force_noise_n" in t for t in _texts(_m(frictionless)))


def test_a_lightly_damped_contact_mode_enters_the_force_estimate():
    """zeta < 0.18: the noise gain grows by sqrt(0.18 / zeta) and the ringing adds 0.0045 m g
    (CONTACT_DAMPING_RISKY, CONTACT_RING_K); no warning of its own. K_e 1e5 N/m (zeta 0.036)
    with the default 0.05 N noise: about 1.7 x sqrt(5) x 0.05 = 0.19 N of 6 N, warned through
    both loops (the paper loop fails it, 2.18 %); K_e 1e4 (zeta 0.114) without noise passes
    (flown: 1.48 / 1.13 % with noise) and is not warned."""
    m = _m("[surface]\nstiffness_n_m = 100000.0\n")
    z = (8.0 + 20.0) / (2.0 * math.sqrt(1e5 * 1.5))
    t = [t for t in _texts(m, F.RISKY) if "force_noise_n" in t]
    assert len(t) == 1 and f"= {z:.3f} < 0.18 at K_e = 100000 N/m" in t[0], t
    est = math.sqrt((1.7 * math.sqrt(0.18 / z) * 0.05) ** 2 + (0.045 * 0.2 * 1.5 * 9.81 / 6) ** 2
                    + (0.0045 * 1.5 * 9.81) ** 2)
    assert f"reaches about {est:.3f} N" in t[0]
    quiet = _m("[surface]\nstiffness_n_m = 10000.0\n[sensors]\nforce_noise_n = 0.0\n")
    assert not any("zeta" in x for x in _texts(quiet))
    # above zeta 0.18 (the wall's 0.209) the gain is the loop's own
    assert F.assess(_m("")) == []


def test_the_tracking_lag_counts_the_links_latency():
    """Tangential RMS ~ (lag + gain x (latency + jitter)) x RMS speed of q_d (TRACKING_LAG_S,
    LATENCY_LAG_GAIN, measured on mission/sweeps/cal_link.toml): the sine at 6 s (0.206 m/s)
    passes both loops without latency (3.5 / 2.4 mm flown) and is not warned; 10 ms of latency
    fails it through PX4's loop (5.6 mm) and is warned there, not through the paper's (3.7 mm);
    25 ms fails both (8.6 / 5.2 mm)."""
    fast = "[task]\ntrajectory_period_s = 6.0\n"
    lag = lambda m: [t for t in _texts(m, F.RISKY) if "lags about" in t]
    assert lag(_m(fast)) == [] and lag(_m(fast, rc="paper")) == []
    ten = fast + "[link]\nlatency_s = 0.01\n"
    px4 = lag(_m(ten))
    assert len(px4) == 1 and "lags about 15 ms" in px4[0] and "10 ms of latency" in px4[0], px4
    v = F._trajectory_speed_rms(_m(fast))
    assert f"about {1e3 * (0.015 + 0.01) * v:.1f} mm RMS > the 5 mm" in px4[0]
    assert lag(_m(ten, rc="paper")) == []
    both = fast + "[link]\nlatency_s = 0.025\n"
    assert lag(_m(both)) and lag(_m(both, rc="paper"))
    # the wall's slow sine with the envelope suite's 20 + 5 ms passes both loops: no warning
    assert not lag(_m("[link]\nlatency_s = 0.02\njitter_s = 0.005\n"))


def test_link_faults_beyond_the_loops_stability_and_loss():
    """Loss above 10 % is warned; latency + jitter at 70 ms or more is warned whatever the
    trajectory (cal_link.toml: 60 ms completes both loops, 80 ms aborts the paper's and fails
    PX4's force bar); 5 ms on the wall's slow sine is no warning (it passes: 3.3 mm)."""
    assert any("loss_fraction" in f.keys for f in F.assess(_m("[link]\nloss_fraction = 0.2\n")))
    keys = lambda m: [f.keys for f in F.assess(m) if f.level == F.RISKY]
    assert not any("latency" in k for k in keys(_m("[link]\nlatency_s = 0.005\n")))
    for rc in ("px4", "paper"):
        slow = "[task]\ntrajectory_amplitude_q = [0.0, 0.0]\n[link]\n"
        assert any("latency" in k for k in keys(_m(slow + "latency_s = 0.07\n", rc=rc)))
        assert not any("latency" in k for k in keys(_m(slow + "latency_s = 0.06\n", rc=rc)))


# ---------------------------------------------------------------- the hover throttle
def test_the_hover_throttle_formula_through_thr_mdl_fac_and_the_motor_curve():
    for a, fac in ((0.3, 0.3), (0.3, 0.0), (0.0, 0.0), (0.5, 0.2)):
        frac = 1.5 * 9.81 / 36.0
        x = AF.thrust_curve_inverse(frac, a)          # the command the motors hover at
        assert hover_thrust_norm(1.5, 36.0, a, fac) == pytest.approx(AF.thrust_curve(x, fac),
                                                                     abs=1e-12)
    assert hover_thrust_norm(1.5, 36.0, 0.3, 0.3) == pytest.approx(1.5 * 9.81 / 36.0)


def test_the_hover_throttle_is_derived_when_the_file_leaves_it_out():
    m = parse_mission("[vehicle]\nmax_thrust_n = 30.0\n")
    assert m.px4.MPC_THR_HOVER == pytest.approx(1.5 * 9.81 / 30.0)
    assert "px4.MPC_THR_HOVER" in m.derived
    m2 = m.replace("vehicle", mass_kg=2.0)                    # follows the vehicle
    assert m2.px4.MPC_THR_HOVER == pytest.approx(2.0 * 9.81 / 30.0)
    m3 = m2.replace("px4", MPC_THR_HOVER=0.5).replace("vehicle", mass_kg=1.0)   # set: kept
    assert m3.px4.MPC_THR_HOVER == 0.5 and "px4.MPC_THR_HOVER" not in m3.derived
    set_ = parse_mission("[px4]\nMPC_THR_HOVER = 0.45\n")
    assert set_.px4.MPC_THR_HOVER == 0.45 and set_.derived == ()


def test_a_hover_throttle_inconsistent_with_the_vehicle_is_warned_with_its_sag():
    m = parse_mission("[vehicle]\nmax_thrust_n = 30.0\n[px4]\nMPC_THR_HOVER = 0.409\n"
                      "[task]\nphases = [\"takeoff\", \"goto\", \"land\"]\n")
    texts = _texts(m, F.RISKY)
    sag = (30.0 * 0.409 - 1.5 * 9.81) / (1.5 * 3.0)           # dT / (m k_p), m
    assert any(f"sits {abs(sag):.2f} m low" in t and "hovers at 0.4905" in t for t in texts), texts
    assert not _texts(parse_mission("[vehicle]\nmax_thrust_n = 30.0\n[task]\n"
                                    "phases = [\"takeoff\", \"goto\", \"land\"]\n"), F.RISKY)


# ---------------------------------------------------------------- keys without effect
def test_max_torque_under_px4_is_a_note_and_check_stays_ok(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text("[vehicle]\nmax_torque_nm = [0.3, 0.3, 0.1]\n")
    notes = [f for f in F.assess(load_mission(p)) if f.level == F.NOTE]
    assert [f.keys for f in notes] == ["[vehicle] max_torque_nm"]
    r = subprocess.run(CLI + ["check", str(p)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "note: [vehicle] max_torque_nm" in r.stderr and "no effect" in r.stderr
    assert r.stdout.strip().endswith("ok (1 note)")


def test_px4_rate_keys_under_the_paper_loop_are_noted():
    m = _m("", rc="paper")
    notes = [f for f in F.assess(m) if f.level == F.NOTE]
    assert len(notes) == 1 and "have no effect with rate_controller = \"paper\"" in notes[0].text


# ---------------------------------------------------------------- odd inputs
@pytest.mark.parametrize("text, quote", [
    ('[surface]\nkind = "sphere"\nradius_m = 1e-300\n', "[surface] radius_m: expected a value >= 0.01"),
    ("[tool]\ntip_offset_frd_m = [0.35, 0.0, -1e-5]\n", "expected |d3| >= 0.01 m"),
    ("[tool]\ntip_offset_frd_m = [12.0, 0.0, -0.3]\n", "expected |d| <= 10 m"),
])
def test_physically_meaningless_sizes_are_refused_on_load(text, quote):
    with pytest.raises(MissionError, match=None) as e:
        parse_mission(text, "m.toml")
    assert quote in str(e.value)


@pytest.mark.parametrize("argv, quote", [
    (["fly", "--seed", "18446744073709551616"], "--seed: expected an integer 0..2147483647"),
    (["fly", "--seed", "2147483648"], "--seed: expected an integer 0..2147483647"),
    (["fly", "--instance", "99999"], "--instance: expected 0..46965"),
    (["plant", "--instance", "99999"], "--instance: expected 0..46965"),
    (["offboard", "--instance", "46966"], "--instance: expected 0..46965"),
    (["analyze", "--tool", "1e308,0,-0.3"], "--tool: expected numbers with |x| <= 1e+06"),
    (["analyze", "--tool", "0.35,0,-1e-5"], "--tool: expected |d3| >= 0.01 m"),
])
def test_odd_command_line_values_are_one_line_exit_2(tmp_path, argv, quote):
    r = subprocess.run(CLI + argv, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and quote in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "logs").exists()


def test_the_pass_answers_any_valid_mission_without_an_exception():
    """Random valid missions (surfaces of every kind and orientation, floors and ceilings, tools,
    trajectories, loops, phases): assess returns findings, never raises (the hidden missions
    check it too)."""
    import random

    rng = random.Random(2222)
    kinds = ("plane", "sphere", "cylinder")
    trajs = ("hold", "line", "sine", "circle", "waypoints")
    n_ok = 0
    for _ in range(120):
        nx, ny, nz = (rng.uniform(-1, 1) for _ in range(3))
        text = (f"[surface]\nkind = \"{rng.choice(kinds)}\"\nnormal_ned = [{nx}, {ny}, {nz}]\n"
                f"point_ned_m = [{rng.uniform(0.5, 2)}, 0.0, {rng.uniform(-2, 0)}]\n"
                f"center_ned_m = [{rng.uniform(0.5, 3)}, {rng.uniform(-1, 1)}, "
                f"{rng.uniform(-2, -0.5)}]\nradius_m = {rng.uniform(0.01, 2)}\n"
                f"friction_coefficient = {rng.uniform(0, 2)}\n"
                f"stiffness_n_m = {rng.uniform(100, 1e6)}\n"
                f"[tool]\ntip_offset_frd_m = [{rng.uniform(-1, 1)}, {rng.uniform(-0.3, 0.3)}, "
                f"{rng.choice((-1, 1)) * rng.uniform(0.01, 1)}]\n"
                f"[controller]\nforce_desired_n = {rng.uniform(0.3, 40)}\n"
                f"[plant]\nrate_controller = \"{rng.choice(('px4', 'paper', 'pid'))}\"\n"
                f"start_yaw_rad = {rng.uniform(-3.1, 3.1)}\nstart = \"{rng.choice(('ground', 'hover'))}\"\n"
                f"start_position_ned_m = [0.0, 0.0, -1.0]\n"
                f"[vehicle]\nmass_kg = {rng.uniform(0.2, 5)}\nmax_thrust_n = {rng.uniform(5, 100)}\n"
                f"[task]\ntrajectory = \"{rng.choice(trajs)}\"\n"
                f"trajectory_waypoints_q = [[0.1, 0.0], [0.0, 0.1]]\n"
                f"start_tip_ned_m = [{rng.uniform(0, 1.5)}, {rng.uniform(-1, 1)}, "
                f"{rng.uniform(-3, -0.2)}]\ntrajectory_period_s = {rng.uniform(0.5, 30)}\n")
        m = parse_mission(text, "r.toml")
        found = F.assess(m)
        assert all(f.level in (F.IMPOSSIBLE, F.RISKY, F.NOTE) for f in found)
        assert all("\n" not in f.text for f in found)
        n_ok += not found
    assert n_ok < 120


@pytest.mark.parametrize("rc", ["px4", "paper"])
def test_yaw_beyond_reach_is_a_warning_when_the_heading_is_not_held(rc):
    """nu3_mode = zero / stabilize does not hold the heading: the friction moment turns the
    vehicle (flown: mu 0.5 aborts or fails the bars either way) - a warning, not a refusal."""
    held = _m("[surface]\nfriction_coefficient = 0.5\n", rc, held=True)
    free = _m("[surface]\nfriction_coefficient = 0.5\n[controller]\nnu3_mode = \"stabilize\"\n", rc)
    assert _texts(held, F.IMPOSSIBLE)
    assert not _texts(free, F.IMPOSSIBLE)
    assert any("the heading is not held" in t for t in _texts(free, F.RISKY))


def test_a_held_tip_under_friction_is_warned_only_without_the_tangential_integral():
    """trajectory = "hold" with mu > 0: static friction keeps the tip at its touch-down offset,
    which (13)'s spring alone frees only beyond mu f_d / k; the integral (tangential_ki > 0,
    wall.toml's 4) frees it in time (flown: 0.9 / 0.6 mm through PX4's / the paper's loop)."""
    hold = "[task]\ntrajectory = \"hold\"\n"
    stick = lambda m: [t for t in _texts(m, F.RISKY) if "tip sticks" in t]
    assert stick(_m(hold)) == []
    without = stick(_m(hold + "[controller]\ntangential_ki = 0.0\n"))
    assert len(without) == 1 and "mu f_d / k = 0.08 m" in without[0], without


def test_a_ringing_contact_under_a_low_tool_is_warned_on_its_own():
    """zeta < 0.18 with the tip less than RINGING_TOOL_HEIGHT_M (0.25 m) above the centre of mass:
    the ringing swings the internal dynamics (measured: tilt aborts and 8 mm tangential with no
    other finding); the same contact under the wall's tool (0.30 m) only enters the force
    estimate, and a short tool on the wall's contact (zeta 0.209) is no warning."""
    stiff = "[surface]\nstiffness_n_m = 8000.0\n[sensors]\nforce_noise_n = 0.0\n"
    low = "[tool]\ntip_offset_frd_m = [0.35, 0.0, -0.21]\n"
    ring = lambda m: [t for t in _texts(m, F.RISKY) if "the ringing swings" in t]
    z = (8.0 + 20.0) / (2.0 * math.sqrt(8000.0 * 1.5))
    for rc in ("px4", "paper"):
        t = ring(_m(stiff + low, rc=rc))
        assert len(t) == 1 and f"zeta = (force_b + damping) / (2 sqrt(K_e m)) = {z:.3f}" in t[0]
        assert "only 0.210 m above the centre of mass" in t[0]
        assert ring(_m(stiff, rc=rc)) == [] and ring(_m(low, rc=rc)) == []
