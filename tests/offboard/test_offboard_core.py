"""OffboardCore: phases, requests, the force-sensor contact switch, the monitor, whole missions.

Scripted samples drive the state machine exactly (times in us, 250 Hz); whole missions fly on the
ideal plant of tests/ideal_plant.py (perfect rate tracking, compliant wall, fake autopilot).
"""

import json
import math

import pytest

from aerotool.mission.model import MissionError, default_mission_path, load_mission
from aerotool.offboard import control as C
from aerotool.offboard.core import STATUS_FIELDS, OffboardCore, Output, Sample

from ideal_plant import IdealPlant, fly
from paper_loop import paper_loop

TIP = (0.7, 0.0, -1.3)
D = (0.35, 0.0, -0.3)
COM = tuple(a - b for a, b in zip(TIP, D))           # level, yaw 0: tip = x + d
DT = 4000                                             # us, 250 Hz


def _mission(**changes):
    m = paper_loop(load_mission(default_mission_path()))
    for section, kw in changes.items():
        m = m.replace(section, **kw)
    return m


def _hybrid_core(**ctl):
    """A core that starts directly in the approach (airborne, armed, OFFBOARD at t = 0), with the
    paper's 1 s force ramp the scripted samples below are timed for (wall.toml's is 2 s)."""
    ctl.setdefault("force_ramp_time_s", 1.0)
    m = _mission(task=dict(phases=("approach", "force", "retreat")), controller=ctl)
    return OffboardCore(m)


def S(t_us, *, f_h=0.0, wrench_age_us=0, wrench=True, w=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0),
      armed=True, mode="OFFBOARD", landed=False, pos=COM):
    """A sample at level attitude, yaw 0, against the default wall (n = -e1: f_h = -f_x)."""
    return Sample(t_us, pos, (0.0, 0.0, 0.0), q, w,
                  (t_us - wrench_age_us) if wrench else None, (-f_h, 0.0, 0.0), (0.0, 0.0, 0.0),
                  armed, mode, landed)


def _names(out):
    return [e[1] for e in out.events]


# ------------------------------------------------------------------ pre-flight
def test_preflight_streams_zero_thrust_then_requests_offboard_and_arm_with_retries():
    core = OffboardCore(_mission())
    t = 0
    reqs = {}
    while t <= 3_200_000:
        mode = "OFFBOARD" if t >= 2_200_000 else "POSCTL"
        o = core.step(S(t, armed=False, mode=mode, landed=True, pos=(0, 0, -0.1)))
        assert o.rates_sp_frd_rad_s == (0.0, 0.0, 0.0) and o.thrust_norm == 0.0
        assert o.status["phase"] == "preflight" and not o.done
        if o.requests:
            reqs[t] = o.requests
        t += DT
    # nothing before a 1 s stream; then both; re-sent after 1 s; only "arm" once OFFBOARD shows
    assert reqs == {1_000_000: ["offboard", "arm"], 2_000_000: ["offboard", "arm"],
                    3_000_000: ["arm"]}
    o = core.step(S(t, armed=True, mode="OFFBOARD", landed=True, pos=(0, 0, -0.1)))
    assert o.status["phase"] == "takeoff" and "start" in _names(o)
    assert o.thrust_norm > 0.0 and not o.requests


def test_preflight_airborne_holds_position_instead_of_zero_thrust():
    core = OffboardCore(_mission())
    o = core.step(S(0, armed=True, mode="HOLD", landed=False, pos=(0, 0, -2.0)))
    assert o.thrust_norm * 30.0 == pytest.approx(1.5 * 9.81, rel=1e-9)   # hover thrust


def test_preflight_gives_up():
    core = OffboardCore(_mission())
    t = 0
    while True:
        o = core.step(S(t, armed=False, mode="POSCTL", landed=True))
        if o.done:
            break
        t += DT
    assert t == 20_004_000 and o.outcome.startswith("aborted: not armed and in OFFBOARD")


# ------------------------------------------------------------------ the contact switch
def _run(core, t0, n, **kw):
    outs = [core.step(S(t0 + i * DT, **kw)) for i in range(n)]
    return outs, t0 + n * DT


def test_debounce_and_hysteresis_of_the_contact_switch():
    core = _hybrid_core()                      # on 0.5 N for 0.02 s, off 0.2 N for 0.05 s
    outs, t = _run(core, 0, 10, f_h=0.0)
    assert outs[0].status["phase"] == "approach" and outs[-1].status["law"] == "approach"
    # above the threshold for 16 ms, one sample below (resets), then 20 ms above
    outs, t = _run(core, t, 5, f_h=0.6)
    assert all(o.status["law"] == "approach" for o in outs)
    outs, t = _run(core, t, 1, f_h=0.45)
    t_on = t
    outs, t = _run(core, t, 6, f_h=0.6)
    laws = [o.status["law"] for o in outs]
    assert laws == ["approach"] * 5 + ["force"]        # switches at t_on + 20 ms exactly
    assert outs[-1].status["t_s"] == pytest.approx((t_on + 20_000) * 1e-6)
    ev = [e for e in outs[-1].events if e[1] == "contact"]
    assert len(ev) == 1 and "f_h = 0.600 N" in ev[0][2] and "first contact" in ev[0][2]
    assert outs[-1].status["phase"] == "force"
    # f_d starts at the measured f_h of the switch and ramps to 6 N over force_ramp_time_s
    assert outs[-1].status["force_desired_n"] == pytest.approx(0.6)
    # between the thresholds: stays in (15) (hysteresis)
    outs, t = _run(core, t, 250, f_h=0.3)
    assert all(o.status["law"] == "force" for o in outs)
    assert outs[-1].status["force_desired_n"] == pytest.approx(6.0)    # ramp done after 1 s
    # below off for 44 ms: stays; one sample back above off resets; then back to (14) at the
    # first sample >= 50 ms after the first one below (4 ms samples: +52 ms)
    outs, t = _run(core, t, 12, f_h=0.1)
    assert all(o.status["law"] == "force" for o in outs)
    outs, t = _run(core, t, 1, f_h=0.25)
    outs, t = _run(core, t, 15, f_h=0.1)
    laws = [o.status["law"] for o in outs]
    assert laws == ["force"] * 13 + ["approach"] * 2
    assert "contact_lost" in _names(outs[13])
    # (14) again: 0.4 N (between) never switches; re-contact is not "first contact"
    outs, t = _run(core, t, 100, f_h=0.4)
    assert all(o.status["law"] == "approach" for o in outs)
    outs, t = _run(core, t, 6, f_h=0.7)
    assert outs[-1].status["law"] == "force"
    assert "first contact" not in [e for e in outs[-1].events if e[1] == "contact"][0][2]


def test_stale_force_means_no_contact_information():
    core = _hybrid_core()
    # no force sample at all, then an old one: no switch however large, one warning per episode
    outs, t = _run(core, 0, 50, f_h=3.0, wrench=False)
    outs2, t = _run(core, t, 50, f_h=3.0, wrench_age_us=150_000)
    allo = outs + outs2
    assert all(o.status["law"] == "approach" for o in allo)
    warns = [e for o in allo for e in o.events if e[1] == "force_stale"]
    assert len(warns) == 1 and "no force sample yet" in warns[0][2]
    assert all(math.isnan(o.status["force_normal_n"]) for o in allo)
    # a fresh sample at exactly the staleness limit counts; the next stale episode warns again
    outs, t = _run(core, t, 2, f_h=0.0, wrench_age_us=100_000)
    assert not any("force_stale" in _names(o) for o in outs)
    assert outs[-1].status["force_normal_n"] == pytest.approx(0.0)
    outs, t = _run(core, t, 20, f_h=3.0, wrench_age_us=100_004)
    assert sum("force_stale" in _names(o) for o in outs) == 1
    assert all(o.status["law"] == "approach" for o in outs)
    # in contact, a stale stream drops (15) at once
    outs, t = _run(core, t, 6, f_h=1.0)
    assert outs[-1].status["law"] == "force"
    outs, t = _run(core, t, 1, f_h=1.0, wrench_age_us=200_000)
    assert outs[0].status["law"] == "approach"
    assert {"force_stale", "contact_lost"} <= set(_names(outs[0]))


def _loaded_core():
    core = _hybrid_core()
    _, t = _run(core, 0, 6, f_h=0.6)                    # switch into (15)
    for _ in range(400):                                # f_h follows the f_d ramp to 6 N
        core.step(S(t, f_h=core.f_d))
        t += DT
    assert core.law == "force" and core.u_h_last == pytest.approx(-6.0, abs=0.05)
    return core, t


def test_stale_fallback_blends_the_push_out_but_a_real_loss_drops_it():
    core, t = _loaded_core()
    u = []
    for i in range(300):                                # stale for 1.2 s
        core.step(S(t + i * DT, f_h=6.0, wrench_age_us=500_000))
        u.append(core.u_h_last)
    assert core.law == "approach"
    jumps = [abs(b - a) for a, b in zip([-6.0] + u, u)]
    assert max(jumps) < 0.1                             # N per step: continuous
    assert u[0] == pytest.approx(-6.0, abs=0.05)
    assert u[125] == pytest.approx(-3.0, abs=0.5)       # half way through the 1 s S-curve
    assert core.carry_u == 0.0                          # blend over after force_ramp_time_s
    core, t = _loaded_core()
    outs, t = _run(core, t, 14, f_h=0.05)               # contact really lost: no blend
    assert core.law == "approach" and core.u_h_last == pytest.approx(0.0, abs=0.05)


def test_approach_times_out_without_contact():
    core = _hybrid_core()
    outs, t = _run(core, 0, 2002, f_h=0.0)               # approach_timeout_s = 8
    done = [i for i, o in enumerate(outs) if o.done]
    assert done and done[0] == 2001                      # first sample past 8 s
    o = outs[done[0]]
    assert o.outcome.startswith("aborted: no contact within approach_timeout_s = 8")
    assert o.requests == ["hold"] and o.status["phase"] == "abort"


# ------------------------------------------------------------------ monitor and mode loss
@pytest.mark.parametrize("kw, ctl, reason", [
    (dict(w=(0.0, 0.0, 15.5)), {}, "|omega| = 15.50 rad/s > max_rate_rad_s = 15"),
    (dict(q=(math.cos(math.radians(23.5)), 0.0, math.sin(math.radians(23.5)), 0.0)), {},
     "tilt = 47.0 deg > max_tilt_deg = 45"),
    (dict(w=(0.0, 6.0, 0.0)), dict(max_nu_rad_s=5.0), "|(nu1, nu2)| = 6.00 rad/s > max_nu_rad_s"),
    (dict(mode="HOLD"), {}, "mode lost: the autopilot left OFFBOARD for HOLD"),
    (dict(armed=False), {}, "disarmed during the mission"),
])
def test_monitor_and_mode_loss_abort(kw, ctl, reason):
    core = _hybrid_core(**ctl)
    outs, t = _run(core, 0, 20)
    assert not outs[-1].done
    o = core.step(S(t, **kw))
    assert o.done and o.outcome.startswith("aborted: ") and reason in o.outcome
    assert o.requests == ["hold"] and ("error", "abort") == o.events[-1][:2]
    assert o.status["phase"] == "abort"
    # the "hold" request is re-sent after 1 s while the autopilot still shows OFFBOARD
    if kw.get("mode", "OFFBOARD") == "OFFBOARD" and kw.get("armed", True):
        outs, t = _run(core, t + DT, 250)
        assert [i for i, x in enumerate(outs) if x.requests] == [249]
        assert all(x.done and x.outcome == o.outcome for x in outs)


def test_monitor_quiet_just_below_the_limits():
    core = _hybrid_core()
    _run(core, 0, 5)
    o = core.step(S(5 * DT, w=(0.0, 0.0, 14.9),
                    q=(math.cos(math.radians(22.0)), 0.0, math.sin(math.radians(22.0)), 0.0)))
    assert not o.done


# ------------------------------------------------------------------ the step contract
def test_status_fields_and_duplicate_samples():
    core = _hybrid_core()
    o1 = core.step(S(0))
    assert tuple(o1.status) == STATUS_FIELDS
    assert set(STATUS_FIELDS) == {"t_s", "phase", "law", "force_desired_n", "force_normal_n",
                                  "q_l_m", "q_d_m", "nu", "thrust_n", "rates_sp_frd_rad_s"}
    json.dumps(o1.status)                                   # plain JSON types
    assert o1.status["q_l_m"] == pytest.approx([0.0, 1.3])  # tip at start_tip on the wall's q
    assert o1.status["q_d_m"] == pytest.approx([0.0, 1.3])
    o2 = core.step(S(DT, f_h=0.1))
    again = core.step(S(DT, f_h=5.0))                      # same time stamp: same answer
    assert again.rates_sp_frd_rad_s == o2.rates_sp_frd_rad_s and again.thrust_norm == o2.thrust_norm
    assert again.requests == [] and again.events == [] and again.status == o2.status
    older = core.step(S(0))
    assert older.rates_sp_frd_rad_s == o2.rates_sp_frd_rad_s
    assert isinstance(o2, Output) and 0.0 <= o2.thrust_norm <= 1.0


def test_rate_contract_end_of_period_setpoint():
    """sp_k = omega_d(t_k) + omegadot_d,k T with omega_d(t_0) = omega measured (THEORY 9)."""
    core = _hybrid_core(nu3_mode="zero")
    w0 = (0.05, -0.02, 0.01)
    o0 = core.step(S(0, w=w0))
    wd0 = core.wdot_prev
    assert o0.rates_sp_frd_rad_s == pytest.approx(tuple(a + b * 0.004 for a, b in zip(w0, wd0)))
    o1 = core.step(S(DT, w=(0.3, 0.3, 0.3)))               # omega_d integrates omegadot_d, not w
    assert core.omega_d == pytest.approx(o0.rates_sp_frd_rad_s)
    assert o1.rates_sp_frd_rad_s == pytest.approx(
        tuple(a + b * 0.004 for a, b in zip(o0.rates_sp_frd_rad_s, core.wdot_prev)))


def test_tool_offset_must_lie_in_the_body_x_z_plane():
    with pytest.raises(MissionError, match=r"d2 = 0"):
        OffboardCore(_mission(tool=dict(tip_offset_frd_m=(0.3, 0.1, -0.3))))


def test_nu3_eps_warning():
    core = _hybrid_core(nu3_mode="stabilize", nu3_eps=0.8)
    outs, _ = _run(core, 0, 10)
    warns = [e for o in outs for e in o.events if e[1] == "nu3_eps"]
    assert len(warns) == 1 and warns[0][0] == "warning"
    core = _hybrid_core(nu3_mode="stabilize", nu3_eps=2.0)
    outs, _ = _run(core, 0, 10)
    assert not [e for o in outs for e in o.events if e[1] == "nu3_eps"]


# ------------------------------------------------------------------ whole missions, ideal plant
def _fly_default(**changes):
    m = _mission(**changes)
    core = OffboardCore(m)
    plant = IdealPlant(m, force_noise_n=0.05, seed=3)
    rec = []

    def on(s, o, p):
        st = o.status
        R = C.quat_to_rot(s.quaternion_wxyz)
        rec.append((st["t_s"], st["phase"], st["law"], st["force_normal_n"],
                    st["force_desired_n"], st["q_l_m"], st["q_d_m"],
                    math.degrees(C.tilt_rad(R)), [e for e in o.events], s, o))
    outs = fly(core, plant, 60.0, on_step=on)
    return outs, rec, plant, core


@pytest.mark.flight
def test_default_mission_completes_on_the_ideal_plant():
    outs, rec, plant, core = _fly_default()
    assert outs[-1].done and outs[-1].outcome == "completed"
    assert not plant.armed and plant.landed()
    phases = [e[2].split(" at ")[0] for r in rec for e in r[8] if e[1] == "phase"]
    assert phases == ["takeoff", "goto", "approach", "force", "retreat", "hold", "land", "done"]
    force = [r for r in rec if r[1] == "force"]
    t_contact = force[0][0]
    assert 10.0 < t_contact < 16.0
    assert all(r[2] == "force" for r in force)                  # no contact loss
    late = [r for r in force if r[0] > t_contact + 2.0]
    ferr = [r[3] - r[4] for r in late]
    assert all(r[4] == 6.0 for r in late)
    assert abs(sum(ferr) / len(ferr)) < 0.02                      # mean force error, N
    assert max(abs(e) for e in ferr) < 0.4                        # noise sigma 0.05 N
    qerr = max(max(abs(a - b) for a, b in zip(r[5], r[6])) for r in late)
    assert qerr < 0.01                                            # m, with friction 0.2
    assert max(r[5][0] for r in late) > 0.25                      # really slid sideways
    assert max(r[7] for r in rec) < 45.0                          # tilt, deg
    assert plant.max_pen < 0.005
    # the retreat ends 0.3 m off the wall
    end_retreat = [r for r in rec if r[1] == "retreat"][-1]
    s = end_retreat[9]
    y, _ = C.tip_state(s.position_ned_m, s.velocity_ned_m_s, C.quat_to_rot(s.quaternion_wxyz),
                       s.body_rates_frd_rad_s, D)
    assert core.surface.h_n(*y)[0] == pytest.approx(0.3, abs=0.03)
    assert len(outs) < 60 * 250


@pytest.mark.flight
def test_status_matches_the_log_schema_over_a_whole_run():
    jsonschema = pytest.importorskip("jsonschema")
    from aerotool.runlog.log import encode
    from aerotool.runlog.schemas import OFFBOARD_STATUS
    outs, rec, plant, core = _fly_default(task=dict(force_duration_s=3.0))
    v = jsonschema.Draft202012Validator(OFFBOARD_STATUS)
    seen = set()
    for o in outs[::5] + outs[-3:]:
        v.validate(json.loads(encode(o.status)))                   # NaN -> null, as logged
        seen.add((o.status["phase"], o.status["law"]))
    assert {("preflight", None), ("takeoff", None), ("approach", "approach"),
            ("force", "force"), ("retreat", "approach"), ("hold", None),
            ("land", None)} <= seen


@pytest.mark.flight
def test_runs_are_deterministic():
    a = _fly_default(task=dict(force_duration_s=3.0))
    b = _fly_default(task=dict(force_duration_s=3.0))
    assert len(a[0]) == len(b[0])
    assert all(x.rates_sp_frd_rad_s == y.rates_sp_frd_rad_s and x.thrust_norm == y.thrust_norm
               for x, y in zip(a[0], b[0]))


def test_stale_force_during_contact_falls_back_and_recovers():
    m = _mission(task=dict(force_duration_s=6.0))
    core = OffboardCore(m)
    plant = IdealPlant(m, force_noise_n=0.05, seed=4)
    names = []
    state = {"t_contact": None}

    def on(s, o, p):
        for e in o.events:
            names.append((s.t_us, e[1]))
            if e[1] == "contact" and state["t_contact"] is None:
                state["t_contact"] = s.t_us
        tc = state["t_contact"]
        p.wrench_ok = not (tc is not None and tc + 3_000_000 <= p.t_us < tc + 3_300_000)
    outs = fly(core, plant, 60.0, on_step=on)
    assert outs[-1].outcome == "completed"
    tc = state["t_contact"]
    after = [(t, n) for t, n in names if t > tc + 3_000_000]
    kinds = [n for t, n in after if n in ("force_stale", "contact_lost", "contact")]
    assert kinds[:3] == ["force_stale", "contact_lost", "contact"]
    t_stale = next(t for t, n in after if n == "force_stale")
    assert t_stale == tc + 3_000_000 + 100_000 + 4_000          # first sample past force_stale_s


@pytest.mark.parametrize("surface, amp", [
    (dict(kind="sphere", center_ned_m=(1.5, 0.0, -1.3), radius_m=0.5), (0.0, 0.4)),
    (dict(kind="cylinder", center_ned_m=(1.5, 0.0, -1.3), radius_m=0.5), (0.4, 0.05)),
], ids=["sphere", "cylinder"])
@pytest.mark.flight
def test_curved_surfaces_complete(surface, amp):
    # the paper's laws (no internal damping): this holds (13) on curved surfaces to < 10 mrad
    outs, rec, plant, core = _fly_default(surface=surface,
                                          task=dict(trajectory_amplitude_q=amp,
                                                    force_duration_s=6.0),
                                          controller=dict(internal_damping_1_s=0.0))
    assert outs[-1].outcome == "completed"
    force = [r for r in rec if r[1] == "force"]
    late = [r for r in force if r[0] > force[0][0] + 2.0]
    assert max(abs(r[3] - r[4]) for r in late) < 0.4
    qerr = max(max(abs(C.wrap_pi(a - b)) for a, b in zip(r[5], r[6])) for r in late)
    assert qerr < 0.01                                            # rad (and m)
    span = max(max(r[6][k] for r in force) - min(r[6][k] for r in force) for k in (0, 1))
    assert span > 0.35                                            # the target really moved


def test_heading_hold_through_nu3_converges_without_exciting_roll():
    """nu3_mode = yaw: a 0.3 rad heading error closes through nu3 alone (tip held in free air)."""
    m = _mission(task=dict(phases=("approach",), start_tip_ned_m=(0.35, 0.0, -1.7),
                           approach_timeout_s=30.0),
                 plant=dict(start="hover", start_position_ned_m=(0.0, 0.0, -2.0)),
                 surface=dict(point_ned_m=(5.0, 0.0, 0.0)))
    core = OffboardCore(m)
    plant = IdealPlant(m, start="hover", position=(0.0, 0.0, -2.0))
    rec = []

    def on(s, o, p):
        if o.status["phase"] == "approach" and not rec:
            core.yaw0 = 0.3                      # the heading to hold, from the next step on
        if rec or o.status["phase"] == "approach":
            rec.append((s.t_us * 1e-6, C.euler_zyx(C.quat_to_rot(s.quaternion_wxyz))))
    fly(core, plant, 9.0, on_step=on)
    t0 = rec[0][0]
    assert abs(rec[0][1][0]) < 1e-9
    late = [r for r in rec if r[0] > t0 + 4.0]
    assert max(abs(r[1][0] - 0.3) for r in late) < 0.01
    assert max(abs(r[1][2]) for r in rec) < 0.15                  # roll stays small (bounded)


@pytest.mark.flight
@pytest.mark.parametrize("accel", [False, True])
def test_lost_samples_do_not_drift_the_rate_integrator(accel):
    """omega_d integrates over the real time between samples: the autopilot catches up a missed
    setpoint with the next one. 20 % of the force-phase samples never reach the controller (a
    lossy down-link; the plant holds its setpoint): the tangential error stays near the lossless
    one (capping the step at one period, as before, gave 8.6 mm against 2.7 mm)."""
    import random

    from aerotool.inprocess.loop import _Wire, request_command
    from aerotool.mission.model import default_mission_path, load_mission
    from aerotool.offboard.core import OffboardCore, Sample
    from aerotool.sitl_plant.core import PlantCore

    m = paper_loop(load_mission(default_mission_path())).replace("task", force_duration_s=6.0)

    def fly(p_loss):
        plant, ctrl = PlantCore(m, seed=1, accel=accel), OffboardCore(m, accel=accel)
        wire, rng, errs = _Wire(plant, True), random.Random(3), []
        while True:
            tel = plant.telemetry()
            s = wire.sample(tel, Sample)
            if s is not None and not (ctrl.phase == "force" and rng.random() < p_loss):
                out = ctrl.step(s)
                st = out.status
                if st["phase"] == "force":
                    errs.append(math.dist(st["q_l_m"], st["q_d_m"]))
                if out.done:
                    assert out.outcome == "completed"
                    return math.sqrt(sum(e * e for e in errs) / len(errs))
                plant.setpoint(*wire.setpoint(out), tel.t_us // 1000)
                if not wire.rates_requested:
                    wire.request_rates()
                for req in out.requests:
                    plant.command(*request_command(req))
            plant.drain_events()
            plant.step()
            wire.publish(plant.telemetry())

    clean, lossy = fly(0.0), fly(0.2)
    assert lossy < 1.25 * clean + 0.5e-3, (clean, lossy)
