"""The plant's autopilot and core (pure: no sockets, no clock): arming, modes, offboard entry and
loss, Hold / Land / Takeoff with the plant's own controller, the failsafe retreat, the rate loop."""

from __future__ import annotations

import math

import pytest

from aerotool.mission.model import G_M_S2, default_mission_path, load_mission
from aerotool.sitl_plant.autopilot import (
    HOLD_BRAKE_ACC_M_S2, LANDED_STATE_ON_GROUND, MAV_RESULT_ACCEPTED,
    MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_UNSUPPORTED, SEV_CRITICAL, SEV_INFO, SEV_WARNING,
    Autopilot,
)
from aerotool.sitl_plant.core import PlantCore
from aerotool.wire import px4
from paper_loop import paper_loop

BASE = paper_loop(load_mission(default_mission_path()))
RATE = BASE.plant.control_rate_hz
T_S = 1.0 / RATE
HOVER_NORM = BASE.vehicle.mass_kg * G_M_S2 / BASE.vehicle.max_thrust_n
ARM = 400
SET_MODE = 176


def hover_core(z=-1.5, x=0.0, seed=None, **plant):
    m = BASE.replace("plant", start="hover", start_position_ned_m=(x, 0.0, z), **plant)
    return PlantCore(m, seed=seed)


def steps(core, seconds, sp=None, each=None):
    """Run `seconds` of simulated time; sp = (wx, wy, wz, thrust) sent before every step."""
    for _ in range(int(round(seconds * RATE))):
        if sp is not None:
            core.setpoint(*sp, time_boot_ms=core.t_us // 1000)
        if each is not None:
            each(core)
        core.step()


def mode_cmd(core, name):
    main, sub = px4.MODES[name]
    return core.command(SET_MODE, (1.0, float(main), float(sub)))


def enter_offboard(core, sp=(0.0, 0.0, 0.0, HOVER_NORM)):
    steps(core, 1.0, sp)
    result, text = mode_cmd(core, "OFFBOARD")
    assert result == MAV_RESULT_ACCEPTED, text
    assert core.autopilot.mode == "OFFBOARD"


def names(events):
    return [(e.name, e.text) for e in events]


# ---------------------------------------------------------------------------------- arming
def test_arm_denied_until_the_estimate_is_valid_then_accepted():
    core = PlantCore(BASE)
    steps(core, 0.5)
    result, text = core.command(ARM, (1.0,))
    assert result == MAV_RESULT_TEMPORARILY_REJECTED
    assert "estimate" in text
    assert not core.autopilot.armed
    assert ("arming", text) in names(core.drain_events())     # the STATUSTEXT that says why
    steps(core, 0.6)                                            # t = 1.1 s > 1.0 s
    assert core.command(ARM, (1.0,)) == (MAV_RESULT_ACCEPTED, None)
    tel = core.telemetry()
    assert tel.armed and tel.system_status == px4.MAV_STATE_ACTIVE
    assert tel.base_mode & px4.BASE_MODE_SAFETY_ARMED
    assert tel.landed and tel.landed_state == LANDED_STATE_ON_GROUND


def test_arm_denied_when_not_landed_and_disarm_in_the_air_needs_force():
    core = hover_core()
    steps(core, 1.2)
    result, text = core.command(ARM, (0.0,))                  # disarm in the air
    assert result == MAV_RESULT_TEMPORARILY_REJECTED and "not landed" in text
    assert core.autopilot.armed
    assert core.command(ARM, (0.0, 21196.0))[0] == MAV_RESULT_ACCEPTED
    assert not core.autopilot.armed
    steps(core, 0.2)                                            # falling, motors off
    assert core.physics.vel[2] > 1.0
    result, text = core.command(ARM, (1.0,))
    assert result == MAV_RESULT_TEMPORARILY_REJECTED and "not landed" in text
    assert core.command(ARM, (1.0, 21196.0))[0] == MAV_RESULT_ACCEPTED
    assert core.autopilot.armed


def test_disarmed_means_motors_off():
    core = PlantCore(BASE)
    steps(core, 1.5, sp=(1.0, 1.0, 1.0, 1.0))
    ap = core.autopilot
    assert ap.thrust_n == 0.0
    assert ap.rate_torque(0, (0.3, 0.2, 0.1), (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)
    assert abs(core.physics.pos[2] - core.home_ned_m[2]) < 1e-3


# ---------------------------------------------------------------------------------- offboard
def test_offboard_rejected_without_a_setpoint_and_accepted_after_one():
    """PX4's OffboardChecks: a setpoint within COM_OF_LOSS_T is enough (MAVSDK starts offboard
    about 10 ms after its first setpoint)."""
    core = hover_core()
    result, text = mode_cmd(core, "OFFBOARD")
    assert result == MAV_RESULT_TEMPORARILY_REJECTED and "COM_OF_LOSS_T" in text
    core.setpoint(0.0, 0.0, 0.0, HOVER_NORM)
    steps(core, 0.01)
    assert mode_cmd(core, "OFFBOARD") == (MAV_RESULT_ACCEPTED, None)
    assert core.telemetry().custom_mode == px4.custom_mode("OFFBOARD")


def test_offboard_entry_needs_a_setpoint_within_com_of_loss_t():
    loss_s = BASE.plant.offboard_loss_timeout_s
    recent, stale = hover_core(), hover_core()
    for core, age_s in ((recent, loss_s - 0.1), (stale, loss_s + 0.1)):
        core.setpoint(0.0, 0.0, 0.0, HOVER_NORM)
        steps(core, age_s)
    assert mode_cmd(stale, "OFFBOARD")[0] == MAV_RESULT_TEMPORARILY_REJECTED
    assert mode_cmd(recent, "OFFBOARD")[0] == MAV_RESULT_ACCEPTED


def test_setpoints_are_honoured_only_in_offboard():
    core = hover_core(z=-1.5)
    steps(core, 2.0, sp=(0.0, 0.0, 0.0, 1.0))                   # full thrust, but in Hold
    assert abs(core.physics.pos[2] + 1.5) < 0.02
    mode_cmd(core, "OFFBOARD")
    steps(core, 0.5, sp=(0.0, 0.0, 0.0, 1.0))
    assert core.physics.pos[2] < -1.9                           # now it climbs
    assert core.autopilot.thrust_n == pytest.approx(BASE.vehicle.max_thrust_n)


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 0.0, 0.5), (0.0, math.inf, 0.0, 0.5),
                                 (0.0, 0.0, 0.0, 1.5), (0.0, 0.0, 0.0, -0.1),
                                 (150.0, 0.0, 0.0, 0.5), (0.0, 0.0, 0.0, math.nan)])
def test_invalid_setpoints_are_rejected_counted_and_never_prove_life(bad):
    core = hover_core()
    for _ in range(300):
        assert core.setpoint(*bad) is False
        core.step()
    assert core.counters["setpoints_rejected"] == 300
    assert core.counters["setpoints_accepted"] == 0
    assert mode_cmd(core, "OFFBOARD")[0] == MAV_RESULT_TEMPORARILY_REJECTED


@pytest.mark.parametrize("action, mode", [("hold", "HOLD"), ("land", "LAND")])
def test_offboard_loss_failsafe_about_one_second_after_the_stream_stops(action, mode):
    core = hover_core(failsafe_action=action)
    enter_offboard(core)
    steps(core, 0.5, sp=(0.0, 0.0, 0.0, HOVER_NORM))
    core.drain_events()
    t_last_us = core.t_us                          # the last setpoint arrives now
    core.setpoint(0.0, 0.0, 0.0, HOVER_NORM)
    while core.autopilot.mode == "OFFBOARD" and core.t_us < t_last_us + 3_000_000:
        core.step()
    ap = core.autopilot
    assert ap.mode == mode and ap.failsafe
    fs = [e for e in core.drain_events() if e.name == "failsafe"]
    assert len(fs) == 1 and "offboard lost" in fs[0].text
    delay_s = (fs[0].t_us - t_last_us) * 1e-6
    timeout = BASE.plant.offboard_loss_timeout_s
    assert timeout < delay_s <= timeout + T_S + 1e-9
    tel = core.telemetry()
    assert tel.system_status == px4.MAV_STATE_CRITICAL
    assert tel.custom_mode == px4.custom_mode(mode)
    # a user mode change ends the failsafe state
    assert mode_cmd(core, "HOLD")[0] == MAV_RESULT_ACCEPTED
    assert core.telemetry().system_status == px4.MAV_STATE_ACTIVE


def test_steady_is_offboard_rates_after_the_entry_and_never_in_a_failsafe():
    """Autopilot.steady(), the periods the fused loop may run: not in Hold, not while the mode
    entry is pending, yes once OFFBOARD flies rate setpoints, not on an attitude setpoint, not
    after the offboard-loss failsafe."""
    core = hover_core()
    ap = core.autopilot
    assert ap.armed and ap.mode == "HOLD" and not ap.steady()
    enter_offboard(core)
    assert ap.mode == "OFFBOARD" and not ap.steady()       # the entry runs at the next update
    steps(core, 0.1, sp=(0.0, 0.0, 0.0, HOVER_NORM))
    assert ap.steady()
    core.attitude_setpoint((1.0, 0.0, 0.0, 0.0), HOVER_NORM)
    assert not ap.steady()
    steps(core, 0.1, sp=(0.0, 0.0, 0.0, HOVER_NORM))
    assert ap.steady()
    while ap.mode == "OFFBOARD":
        core.step()
    assert ap.failsafe and not ap.steady()


def test_physics_event_severity_by_kind_at_the_time_of_its_physics_step():
    core = hover_core()
    j = core.j + 3
    ev = core.physics_event(j, "collision", "Collision: arm 1")
    assert ev == (core.t_us_at(j), SEV_CRITICAL, "Collision: arm 1", "collision")
    assert core.physics_event(j, "contact", "c").severity == SEV_INFO
    assert core.physics_event(j, "something_new", "s").severity == SEV_WARNING


# ---------------------------------------------------------------------------------- Hold / Land
def test_hold_holds_position_after_a_push():
    core = hover_core(z=-1.5)
    start = (0.0, 0.0, -1.5)
    core.reset_state(start, (1.0, 0.0, 0.0, 0.0), vel=(0.8, -0.5, 0.4), omega=(0.3, -0.2, 0.1))
    # the state reset re-enters Hold moving: it holds where braking from 0.94 m/s stops
    k = math.hypot(0.8, 0.5) / (2 * HOLD_BRAKE_ACC_M_S2)
    target = (0.8 * k, -0.5 * k, -1.5)
    worst = 0.0
    for _ in range(int(8.0 * RATE)):
        core.step()
        worst = max(worst, math.dist(core.physics.pos, target))
    assert worst > 0.1                                          # it was pushed away ...
    err = math.dist(core.physics.pos, target)
    assert err < 0.05                                           # ... and came back
    assert math.hypot(*core.physics.vel) < 0.05


def test_land_descends_lands_and_disarms_two_seconds_later():
    core = hover_core(z=-1.5)
    steps(core, 0.5)
    assert mode_cmd(core, "LAND")[0] == MAV_RESULT_ACCEPTED
    vz, touchdown_us, disarm_us = [], None, None
    for _ in range(int(8.0 * RATE)):
        core.step()
        ph = core.physics
        if -1.2 < ph.pos[2] < -0.5:
            vz.append(ph.vel[2])
        if not ph.landed and disarm_us is None:
            touchdown_us = None          # (a gear rebound of a few ms restarts the land timer)
        if touchdown_us is None and ph.landed:
            touchdown_us = core.t_us
        if disarm_us is None and not core.autopilot.armed:
            disarm_us = core.t_us
    speed = BASE.plant.land_speed_m_s
    assert sum(vz) / len(vz) == pytest.approx(speed, abs=0.05)
    assert touchdown_us is not None and disarm_us is not None
    assert (disarm_us - touchdown_us) * 1e-6 == pytest.approx(2.0, abs=2 * T_S)
    ev = core.drain_events()
    # PX4's texts (Commander: the land detector, "Disarmed by %s" auto_disarm_land)
    assert [e.text for e in ev if e.name == "land_detector"][-1] == "Landing detected"
    assert any(e.name == "arming" and e.text == "Disarmed by landing" for e in ev)
    assert not any(e.name in ("collision", "hard_landing") for e in ev)
    tel = core.telemetry()
    assert tel.landed_state == LANDED_STATE_ON_GROUND and not tel.armed
    assert tel.system_status == px4.MAV_STATE_STANDBY
    # UserModeIntention::onDisarm: Land prevents arming, so back to the mode before it (the
    # boot's Hold)
    assert core.autopilot.mode == "HOLD" and tel.custom_mode == px4.custom_mode("HOLD")


def test_takeoff_climbs_to_the_takeoff_altitude_and_holds():
    core = PlantCore(BASE)
    steps(core, 1.1)
    assert core.command(ARM, (1.0,))[0] == MAV_RESULT_ACCEPTED
    assert mode_cmd(core, "TAKEOFF")[0] == MAV_RESULT_ACCEPTED
    steps(core, 8.0)
    assert core.autopilot.mode == "HOLD"
    goal = -BASE.task.takeoff_altitude_m
    assert core.physics.pos[2] == pytest.approx(goal, abs=0.05)
    assert any("Takeoff complete" in e.text for e in core.drain_events())


def test_armed_on_the_ground_in_position_mode_stays_landed():
    core = PlantCore(BASE)
    steps(core, 1.1)
    core.command(ARM, (1.0,))
    steps(core, 3.0)
    assert core.autopilot.armed and core.physics.landed
    assert core.autopilot.thrust_n == 0.0                       # idle: no take-off without one


def test_failsafe_in_contact_retreats_along_the_normal_before_holding():
    # wall at north = 1 m, normal (-1, 0, 0); the tool tip is 0.35 m ahead of the centre of mass
    core = hover_core(z=-1.3, x=0.64)                          # tip 1 cm from the wall
    enter_offboard(core)
    core.physics.external_force_ned_n[:] = [3.0, 0.0, 0.0]     # something pushes it to the wall
    steps(core, 1.5, sp=(0.0, 0.0, 0.0, HOVER_NORM))
    assert core.physics.in_contact and core.physics.h_m < 0.0
    f_push = math.hypot(*core.physics.contact_force_ned_n)
    assert f_push > 2.0
    x0 = core.physics.pos[0]
    # the offboard dies; the push goes with it
    t_last = core.t_us
    while core.autopilot.mode == "OFFBOARD":
        core.step()
    core.physics.external_force_ned_n[:] = [0.0, 0.0, 0.0]
    assert core.t_us - t_last <= 1_000_000 + core.control_period_us
    ev = core.drain_events()
    assert any(e.name == "failsafe" and "retreat" in e.text for e in ev)
    forces, xs = [], []
    for _ in range(int(5.0 * RATE)):
        core.step()
        forces.append(math.hypot(*core.physics.contact_force_ned_n))
        xs.append(core.physics.pos[0])
    # never pushes harder than at the failsafe, and is out of contact within 1 s
    assert max(forces) <= f_push + 0.5
    assert max(forces[int(1.0 * RATE):]) == 0.0
    assert xs[-1] == pytest.approx(x0 - 0.3, abs=0.05)          # 0.3 m along the normal
    assert core.physics.h_m > 0.2
    assert core.autopilot.mode == "HOLD"
    assert abs(core.physics.pos[1]) < 0.05 and abs(core.physics.pos[2] + 1.3) < 0.05


def test_pid_rate_controller_holds_too():
    core = hover_core(z=-1.5, rate_controller="pid")
    core.reset_state((0.0, 0.0, -1.5), (1.0, 0.0, 0.0, 0.0), vel=(0.3, 0.0, 0.0))
    steps(core, 8.0)
    stop = 0.3 ** 2 / (2 * HOLD_BRAKE_ACC_M_S2)          # Hold's braking stop (see above)
    assert math.dist(core.physics.pos, (stop, 0.0, -1.5)) < 0.05


# ---------------------------------------------------------------------------------- rate loop
def _armed_offboard_autopilot(mission):
    ap = Autopilot(mission)
    ap.armed = True
    ap.landed = False
    ap.h_m = 10.0
    ap.mode = "OFFBOARD"
    return ap


def test_rate_setpoint_ramp_is_the_offboard_contract():
    ap = _armed_offboard_autopilot(BASE)
    est = ((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    n = ap.n_sub
    sp0, sp1 = (0.2, -0.1, 0.05), (0.6, 0.3, -0.35)
    ap.on_setpoint(0, *sp0, 0.5)
    ap.update(0, est)                                  # first setpoint: w_d = sp, no feed-forward
    assert ap.wd0 == sp0 and ap.dwd == (0.0, 0.0, 0.0) and ap.wdot_ff == (0.0, 0.0, 0.0)
    t1 = 4000
    ap.on_setpoint(t1, *sp1, 0.5)
    ap.update(t1, est)
    for i in range(n + 1):                              # linear from sp0 (i = 0) to sp1 (i = n)
        wd = tuple(ap.wd0[k] + i * ap.dwd[k] for k in range(3))
        expect = tuple(sp0[k] + (sp1[k] - sp0[k]) * i / n for k in range(3))
        assert wd == pytest.approx(expect, abs=1e-12)
    assert ap.wdot_ff == pytest.approx([(sp1[k] - sp0[k]) / T_S for k in range(3)], rel=1e-12)
    ap.update(2 * t1, est)                              # no new setpoint: hold sp1, no ramp
    assert ap.wd0 == pytest.approx(sp1) and ap.wdot_ff == (0.0, 0.0, 0.0)


def test_paper_rate_loop_compensates_the_contact_torque():
    ap = _armed_offboard_autopilot(BASE)
    est = ((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    ap.on_setpoint(0, 0.0, 0.0, 0.0, 0.5)
    ap.update(0, est)
    d = BASE.tool.tip_offset_frd_m
    f, tip_torque = (-3.0, 0.5, 1.2), (0.01, -0.02, 0.03)
    tau = ap.rate_torque(0, (0.0, 0.0, 0.0), f, tip_torque)
    d_x_f = (d[1] * f[2] - d[2] * f[1], d[2] * f[0] - d[0] * f[2], d[0] * f[1] - d[1] * f[0])
    assert tau == pytest.approx([-(d_x_f[k] + tip_torque[k]) for k in range(3)], abs=1e-12)


def _integrate_rotation(w, tau, inertia, dt, n=20):
    """Exact-enough rigid-body rotation: J wdot = tau - w x J w, RK4 with n substeps."""
    jx, jy, jz = inertia

    def f(v):
        cx = (jz - jy) * v[1] * v[2]
        cy = (jx - jz) * v[2] * v[0]
        cz = (jy - jx) * v[0] * v[1]
        return ((tau[0] - cx) / jx, (tau[1] - cy) / jy, (tau[2] - cz) / jz)

    h = dt / n
    for _ in range(n):
        k1 = f(w)
        k2 = f([w[i] + 0.5 * h * k1[i] for i in range(3)])
        k3 = f([w[i] + 0.5 * h * k2[i] for i in range(3)])
        k4 = f([w[i] + h * k3[i] for i in range(3)])
        w = [w[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(3)]
    return w


def test_paper_rate_loop_error_decays_at_rate_beta_on_a_ramped_setpoint():
    ap = _armed_offboard_autopilot(BASE)
    beta, dt, n = ap.beta, ap.dt_s, ap.n_sub
    inertia = BASE.vehicle.inertia_kg_m2
    est = ((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    w = [0.9, -0.6, 0.5]                               # far from the first setpoint
    zero = (0.0, 0.0, 0.0)
    errs = []                                          # (t_s, |e|) at every physics step
    for k in range(100):                                # 0.4 s
        t_end = (k + 1) * T_S
        sp = (0.5 * math.sin(2 * math.pi * 0.8 * t_end), 0.8 * t_end, -0.3 * math.cos(3 * t_end))
        ap.on_setpoint(k * 4000, *sp, 0.5)
        ap.update(k * 4000, est)
        for i in range(n):
            wd = [ap.wd0[j] + i * ap.dwd[j] for j in range(3)]
            errs.append((k * T_S + i * dt, math.dist(w, wd)))
            tau = ap.rate_torque(i, tuple(w), zero, zero)
            w = _integrate_rotation(w, tau, inertia, dt)
    e0 = errs[0][1]
    assert e0 > 0.5
    for t, e in errs:
        # e' = -beta e: discrete (1 - beta dt)^i, i.e. exp(-beta t) to within 3 % ...
        steps_i = round(t / dt)
        expected = e0 * (1.0 - beta * dt) ** steps_i
        assert e == pytest.approx(expected, rel=0.03, abs=2e-4)
    # ... so after 10 time constants the ramp is tracked (e -> 0) while w_d keeps moving
    assert errs[-1][1] < 1e-3
    t1, e1 = errs[int(0.1 / dt)]
    assert -math.log(e1 / e0) / t1 == pytest.approx(beta, rel=0.05)   # the decay rate is beta


def test_core_tracks_ramped_rates_with_the_real_physics():
    core = hover_core(z=-2.0)
    enter_offboard(core)
    errs = []
    for k in range(int(0.6 * RATE)):
        t_end = (core.t_us + core.control_period_us) * 1e-6
        sp = (0.4 * math.sin(2 * math.pi * 1.0 * t_end), -0.3 * math.sin(2 * math.pi * 0.7 * t_end),
              0.2, HOVER_NORM)
        core.setpoint(*sp)
        core.step()
        if k > 25:                                      # after ~4 time constants
            errs.append(math.dist(core.physics.omega, sp[:3]))
    # the body reaches each setpoint at the end of its period (gyro noise 0.002 rad/s)
    assert max(errs) < 0.02


# ---------------------------------------------------------------------------------- core
def test_unknown_command_and_mode_are_unsupported():
    core = hover_core()
    assert core.command(31000, (0.0,)) == (MAV_RESULT_UNSUPPORTED, None)
    assert core.command(SET_MODE, (1.0, 4.0, 8.0))[0] == MAV_RESULT_UNSUPPORTED   # AUTO.FOLLOW
    assert core.command(SET_MODE, (1.0, 5.0, 0.0))[0] == MAV_RESULT_UNSUPPORTED   # ACRO
    assert core.command(SET_MODE, (0.0, 4.0, 3.0))[0] == MAV_RESULT_UNSUPPORTED   # no custom bit


def test_same_seed_same_run_other_seed_other_noise():
    def run(seed):
        core = hover_core(seed=seed)
        enter_offboard(core)
        steps(core, 0.5, sp=(0.1, -0.1, 0.05, HOVER_NORM + 0.02))
        return core.truth(), core.telemetry().gyro_frd_rad_s

    a, b, c = run(3), run(3), run(4)
    assert a == b
    assert a[1] != c[1]


def test_truth_has_exactly_the_log_fields():
    jsonschema = pytest.importorskip("jsonschema")
    from aerotool.runlog.schemas import TRUTH

    core = hover_core(x=0.62, z=-1.3)
    steps(core, 0.1)
    rec = core.truth()
    jsonschema.validate(rec, TRUTH)
    assert rec["t_s"] == pytest.approx(0.1)
    tip = [core.physics.pos[i] + BASE.tool.tip_offset_frd_m[i] * (1 if i != 1 else 0)
           for i in range(3)]
    assert rec["tool_tip_ned_m"] == pytest.approx(tip, abs=5e-3)   # level: y = x + d
    assert rec["h_m"] == pytest.approx(1.0 - rec["tool_tip_ned_m"][0], abs=1e-9)


def test_hold_brakes_to_a_stop_instead_of_flying_back():
    """PX4 Loiter places the hold point where a braking multirotor stops (horizontal, at the
    current altitude). Hold entered at 3 m/s: the vehicle settles ahead of the entry point and
    does not fly back to it (holding the entry point overshot it by 1.9 m and returned)."""
    m = paper_loop(load_mission(default_mission_path())).replace(
        "plant", start="hover", start_position_ned_m=(-10.0, 0.0, -3.0))   # far from the wall
    core = PlantCore(m, seed=1)
    hover = 1.5 * G_M_S2 / 30.0
    for _ in range(500):
        core.setpoint(0.0, 0.0, 0.0, hover, core.t_us // 1000)
        core.step()
    assert core.command(176, (1.0, 6.0, 0.0))[0] == 0                       # OFFBOARD
    while core.telemetry().velocity_ned_m_s[0] < 3.0:                       # pitch 20 deg down
        tel = core.telemetry()
        w, x, y, z = tel.quaternion_wxyz
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        core.setpoint(0.0, 4.0 * (-math.radians(20) - pitch), 0.0, hover / math.cos(pitch),
                      tel.t_us // 1000)
        core.step()
    tel = core.telemetry()
    p0, v0 = tel.position_ned_m, tel.velocity_ned_m_s[0]
    assert core.command(176, (1.0, 4.0, 3.0))[0] == 0                       # AUTO.LOITER
    stop = p0[0] + v0 * v0 / (2 * HOLD_BRAKE_ACC_M_S2)
    north = []
    for _ in range(2500):
        core.step()
        north.append(core.telemetry().position_ned_m[0])
    assert core.telemetry().mode == "HOLD"
    assert abs(north[-1] - stop) < 0.05                   # it holds at the braking stop ...
    # ... without a long way back (PX4's position controller on a constant-deceleration braking
    # setpoint: the flip from 20 deg nose-down costs ~0.6 m past the stop, PX4's velocity P 1.8)
    assert max(north) - north[-1] < 0.8
    assert abs(core.telemetry().position_ned_m[2] - p0[2]) < 0.1      # at the same altitude


def test_a_take_off_completes_into_hold_without_a_kick():
    """Found flying MAVSDK's takeoff_and_land.py: at "Takeoff complete, holding" Hold's braking
    trajectory for the ~1 mm/s left of the climb was shorter than one control period, so its
    full deceleration acted for a whole period: a 17 deg pitch setpoint, every torque axis
    saturated. Below one period's worth of braking, Hold holds where it is."""
    import math as _m
    from aerotool.mission.model import load_mission
    from aerotool.sitl_plant.core import PlantCore

    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    c = PlantCore(load_mission(root / "mission" / "field.toml"), seed=1, accel=False)
    while c.t_us < 1_100_000:
        c.step()
    assert c.command(400, (1, 0, 0, 0, 0, 0, 0))[0] == 0                        # arm
    nan = float("nan")
    assert c.command(22, (0, 0, 0, 0, nan, nan, nan))[0] == 0                  # take off
    events, tilt = [], []
    while c.t_us < 7_000_000:
        c.step()
        events += c.drain_events()
        w, x, y, z = c.physics.quat
        tilt.append(_m.degrees(_m.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))))
    names = [e.name for e in events]
    assert any("Takeoff complete" in e.text for e in events)
    assert "saturation" not in names, [e.text for e in events]
    assert max(tilt) < 2.0
    assert c.autopilot.mode == "HOLD" and abs(c.physics.pos[2] + 2.5) < 0.1
