"""The plant's commander as PX4's (issue 21 item 3), from PX4's source: the boot mode
(UserModeIntention's AUTO_LOITER), DO_SET_MODE while disarmed as an intention
(UserModeIntention::change), arming refused while the intended mode cannot run
(HealthAndArmingChecks::canArm -> "Arming denied: Resolve system health failures first"), no
offboard-loss failsafe while disarmed, COM_OBL_RC_ACT's default Position falling back to Return
without RC ("Failsafe activated"), the land detector's texts and the mode after "Disarmed by
landing" (UserModeIntention::onDisarm)."""

from __future__ import annotations

from aerotool.sitl_plant.autopilot import (ARMING_DENIED_HEALTH, MAV_RESULT_ACCEPTED,
                                  MAV_RESULT_TEMPORARILY_REJECTED)
from aerotool.sitl_plant.core import PlantCore
from test_autopilot import ARM, BASE, HOVER_NORM, T_S, enter_offboard, hover_core, mode_cmd, steps
from aerotool.wire import px4

HOVER_SP = (0.0, 0.0, 0.0, HOVER_NORM)


def test_it_boots_in_hold_as_px4_sitl_does():
    core = PlantCore(BASE)
    core.step()
    tel = core.telemetry()
    assert core.autopilot.mode == "HOLD" and tel.custom_mode == px4.custom_mode("HOLD")
    assert tel.base_mode == 29       # CUSTOM | AUTO | GUIDED | STABILIZE, disarmed (PX4 SITL)


def test_offboard_while_disarmed_is_an_intention_and_arming_waits_for_setpoints():
    core = PlantCore(BASE)
    steps(core, 1.1)                                          # past the estimator's start
    assert mode_cmd(core, "OFFBOARD")[0] == MAV_RESULT_ACCEPTED
    # shown as Offboard at once (PX4 SIH: disarmed, no mode fallback), the stream not there yet
    assert core.autopilot.mode == "OFFBOARD" and core.autopilot.user_mode == "OFFBOARD"
    assert core.telemetry().custom_mode == px4.custom_mode("OFFBOARD")
    core.drain_events()
    result, text = core.command(ARM, (1.0,))
    assert result == MAV_RESULT_TEMPORARILY_REJECTED and text == ARMING_DENIED_HEALTH
    assert not core.autopilot.armed
    # the setpoints come: the mode can run now, arming is accepted
    steps(core, 0.3, sp=HOVER_SP)
    assert core.autopilot.mode == "OFFBOARD"
    assert core.command(ARM, (1.0,))[0] == MAV_RESULT_ACCEPTED


def test_no_offboard_loss_failsafe_while_disarmed():
    core = PlantCore(BASE)
    steps(core, 1.5, sp=HOVER_SP)
    assert mode_cmd(core, "OFFBOARD")[0] == MAV_RESULT_ACCEPTED
    assert core.autopilot.mode == "OFFBOARD"
    core.drain_events()
    steps(core, 3.0)                                          # the stream stops, 3 x COM_OF_LOSS_T
    ap = core.autopilot
    assert ap.mode == "OFFBOARD" and not ap.failsafe
    assert not [e for e in core.drain_events() if e.name.startswith("failsafe")]
    # ... and arming is refused until setpoints come again
    assert core.command(ARM, (1.0,))[0] == MAV_RESULT_TEMPORARILY_REJECTED


def test_offboard_loss_with_px4_s_default_action_returns_home():
    core = hover_core(failsafe_action="position")               # COM_OBL_RC_ACT 0, no RC
    enter_offboard(core)
    steps(core, 0.5, sp=HOVER_SP)
    core.drain_events()
    t_last = core.t_us
    core.setpoint(*HOVER_SP)
    while core.autopilot.mode == "OFFBOARD" and core.t_us < t_last + 3_000_000:
        core.step()
    ap = core.autopilot
    assert ap.mode == "RTL" and ap.failsafe
    assert core.telemetry().custom_mode == px4.custom_mode("RTL")
    ev = core.drain_events()
    assert [e.text for e in ev if e.name == "commander"] == ["Failsafe activated"]
    fs = [e for e in ev if e.name == "failsafe"]
    assert len(fs) == 1 and "Return" in fs[0].text
    assert 1.0 < (fs[0].t_us - t_last) * 1e-6 <= 1.0 + T_S + 1e-9      # COM_OF_LOSS_T
    assert ap.user_mode == "OFFBOARD"              # the user's intention is kept


def test_after_disarmed_by_landing_the_user_s_mode_comes_back():
    core = hover_core(z=-1.0)
    assert mode_cmd(core, "POSCTL")[0] == MAV_RESULT_ACCEPTED
    steps(core, 0.5)
    assert mode_cmd(core, "LAND")[0] == MAV_RESULT_ACCEPTED
    core.drain_events()
    for _ in range(int(8.0 / T_S)):
        core.step()
        if not core.autopilot.armed:
            break
    ev = core.drain_events()
    texts = [e.text for e in ev]
    assert "Landing detected" in texts and "Disarmed by landing" in texts
    assert core.autopilot.mode == "POSCTL"          # Land prevents arming: not remembered
    assert core.telemetry().custom_mode == px4.custom_mode("POSCTL")


def test_arming_in_a_mode_that_prevents_it_is_refused():
    core = PlantCore(BASE)
    steps(core, 1.1)
    assert mode_cmd(core, "LAND")[0] == MAV_RESULT_ACCEPTED
    result, text = core.command(ARM, (1.0,))
    assert result == MAV_RESULT_TEMPORARILY_REJECTED and text == ARMING_DENIED_HEALTH
