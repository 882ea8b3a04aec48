"""The plant's PX4 parameters: the table (sitl_plant.endpoint.parameters) read from and written into
the mission with the mission's validation and an effect on the running core, and the protocol of
PX4's mavlink_parameters.cpp over real UDP (list with the hash first, read by name and index,
set with the echo, PARAM_ERROR for unknown names and type mismatches), and PX4 main's RTL_*, EKF2_*, CA_*
and MPC_* families as PX4 SITL reads them back (the navigator's acting on it)."""

from __future__ import annotations

import dataclasses
import struct

import pytest

from aerotool.mission import model as M
from aerotool.mission.model import default_mission_path, load_mission
from aerotool.sitl_plant.core import PlantCore
from aerotool.sitl_plant.endpoint.parameters import (INT32, REAL32, TABLE, ParamTable, float_field,
                                            from_float_field)
from plant_link import mav_mod, serve

MISSION = load_mission(default_mission_path())


@pytest.fixture()
def core():
    return PlantCore(MISSION, seed=1, accel=False)


def test_every_px4_key_and_the_modelled_parameters_are_in_the_table():
    names = {p.name for p in TABLE}
    px4_keys = {f.name for f in dataclasses.fields(M.Px4)}
    assert px4_keys <= names
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MIS_TAKEOFF_ALT", "MPC_LAND_SPEED",
            "COM_DISARM_LAND", "NAV_RCL_ACT", "MC_ROLLRATE_P", "THR_MDL_FAC"} <= names
    assert len(names) == len(TABLE)                      # no name twice
    assert all(len(p.name) <= 16 and p.type in (INT32, REAL32) for p in TABLE)
    types = {p.name: p.type for p in TABLE}
    assert types["MC_AIRMODE"] == INT32 and types["IMU_GYRO_RATEMAX"] == INT32   # ints: INT32
    assert types["MC_ROLLRATE_P"] == REAL32 and types["COM_OF_LOSS_T"] == REAL32


def test_values_are_the_missions(core):
    t = ParamTable(MISSION, core)
    assert t.get("MC_ROLLRATE_P") == MISSION.px4.MC_ROLLRATE_P
    assert t.get("COM_OF_LOSS_T") == MISSION.plant.offboard_loss_timeout_s
    assert t.get("MIS_TAKEOFF_ALT") == MISSION.task.takeoff_altitude_m
    assert t.get("COM_OBL_RC_ACT") == {"hold": 5, "land": 4, "return": 3, "position": 0}[
        MISSION.plant.failsafe_action]
    assert isinstance(t.get("IMU_GYRO_RATEMAX"), int)


def test_setting_a_rate_gain_changes_the_running_rate_loop(core):
    t = ParamTable(MISSION, core)
    q = core.autopilot.QT[0]             # PX4's rate loop constants (sitl_plant.px4 PARAMS)
    assert q.kp[0] == pytest.approx(MISSION.px4.MC_ROLLRATE_K * MISSION.px4.MC_ROLLRATE_P)
    ok, err = t.set("MC_ROLLRATE_P", 0.42)
    assert ok and err is None
    assert q.kp[0] == pytest.approx(MISSION.px4.MC_ROLLRATE_K * 0.42)  # in place: the kernel's
    assert t.get("MC_ROLLRATE_P") == pytest.approx(0.42)
    assert t.mission.px4.MC_ROLLRATE_P == pytest.approx(0.42)
    ok, _ = t.set("MC_ROLLRATE_K", 2.0)
    assert ok and q.kp[0] == pytest.approx(2.0 * 0.42)
    core.step()                                               # the kernel runs on it


def test_setting_a_position_gain_changes_the_running_position_controller(core):
    """MPC_* / MC_* (sitl_plant.px4_mc): rebuilt in place in the autopilot's MP table (PARAMS),
    which the fused in-process loop reads by reference."""
    t = ParamTable(MISSION, core)
    mp = core.autopilot.MP
    assert mp[0].pos_p[0] == pytest.approx(MISSION.px4.MPC_XY_P)
    ok, err = t.set("MPC_XY_P", 0.5)
    assert ok and err is None
    assert core.autopilot.MP is mp and mp[0].pos_p[0] == pytest.approx(0.5)
    assert mp[0].pos_p[2] == pytest.approx(MISSION.px4.MPC_Z_P)   # the others unchanged
    ok, _ = t.set("MPC_XY_VEL_MAX", 3.0)
    assert ok and mp[0].xy_vel_max == pytest.approx(3.0)


def _hold(core, periods):
    """`periods` control periods in Hold from a hover start (PX4's position, attitude and rate
    loops fly; the sensors' noise excites them): the attitude and body rates after them."""
    for _ in range(periods):
        core.step()
    return list(core.physics.quat) + list(core.physics.omega)


def test_the_autopilot_applies_parameters_itself_in_place():
    """Autopilot.parameters_updated (PX4's parameters_updated()): the tables keep their identity
    (the fused loop holds them) and take the new values; a core whose gains were set while it
    ran flies bit for bit as one built with them, and not as one without."""
    hover = MISSION.replace("plant", start="hover", start_position_ned_m=(0.0, 0.0, -1.5))
    new = (hover.replace("px4", MC_ROLLRATE_P=0.3, MPC_XY_P=0.5)
           .replace("plant", offboard_loss_timeout_s=0.5))
    core = PlantCore(hover, seed=1, accel=False)
    ap = core.autopilot
    qt, mp, rp = ap.QT, ap.MP, ap.RP
    ap.parameters_updated(new)
    assert ap.QT is qt and ap.MP is mp and ap.RP is rp
    assert qt[0].kp[0] == pytest.approx(new.px4.MC_ROLLRATE_K * 0.3)
    assert mp[0].pos_p[0] == 0.5 and ap.loss_timeout_us == 500_000
    flown = _hold(core, 200)
    assert flown == _hold(PlantCore(new, seed=1, accel=False), 200)
    assert flown != _hold(PlantCore(hover, seed=1, accel=False), 200)


def test_other_effects_reach_the_autopilot(core):
    t = ParamTable(MISSION, core)
    ap = core.autopilot
    assert t.set("COM_OF_LOSS_T", 0.5)[0] and ap.loss_timeout_us == 500_000
    assert t.set("MIS_TAKEOFF_ALT", 2.5)[0] and ap.takeoff_z_ned_m == -2.5
    assert t.set("MPC_LAND_SPEED", 0.4)[0] and ap.land_speed == 0.4
    assert t.set("COM_OBL_RC_ACT", 4)[0] and ap.failsafe_mode == "LAND"
    assert t.set("COM_OBL_RC_ACT", 5)[0] and ap.failsafe_mode == "HOLD"
    assert t.set("NAV_RCL_ACT", 3)[0] and t.get("NAV_RCL_ACT") == 3     # stored only


@pytest.mark.parametrize("name, value, needle", [
    ("MC_ROLLRATE_P", -1.0, ">= 0"),
    ("MC_AIRMODE", 3, "<= 2"),
    ("MC_AIRMODE", 1.5, "integer"),
    ("COM_OBL_RC_ACT", 2, "expected one of"),          # Manual: the plant has no RC
    ("IMU_GYRO_RATEMAX", 400, "divisor"),              # 400 does not divide 1 kHz
    ("MIS_TAKEOFF_ALT", float("nan"), "finite"),
])
def test_values_the_mission_refuses_are_refused_and_nothing_changes(core, name, value, needle):
    t = ParamTable(MISSION, core)
    before = t.get(name)
    ap = core.autopilot
    rp, qt, mp = ap.RP.copy(), ap.QT.copy(), ap.MP.copy()
    ok, err = t.set(name, value)
    assert not ok and needle in err and name in err
    assert t.get(name) == before and (ap.RP == rp).all()
    assert (ap.QT == qt).all() and (ap.MP == mp).all()


def test_int32_travels_bytewise_in_the_float_field():
    f = float_field(INT32, 500)
    assert struct.pack("<f", f) == struct.pack("<i", 500)
    assert from_float_field(INT32, f) == 500 and from_float_field(REAL32, 0.25) == 0.25


# ---------------------------------------------------------------------------------- protocol
def _pv(cl, name, timeout=2.0):
    return cl.until(lambda m: m.get_type() in ("PARAM_VALUE", "PARAM_ERROR")
                    and m.param_id == name, timeout)


def test_list_read_set_over_the_wire():
    with serve(MISSION) as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "HEARTBEAT")
        cl.send(mav_mod.MAVLink_param_request_list_message(cl.sysid, 1))
        last, seen = cl.until(lambda m: m.get_type() == "PARAM_VALUE"
                              and m.param_index == m.param_count - 1)
        assert last is not None
        pvs = [m for m in seen if m.get_type() == "PARAM_VALUE"]
        assert pvs[0].param_id == "_HASH_CHECK" and pvs[0].param_index == 65535   # PX4: first
        by_index = {m.param_index: m for m in pvs[1:]}
        assert sorted(by_index) == list(range(len(TABLE))) and last.param_count == len(TABLE)
        rate = next(m for m in pvs if m.param_id == "IMU_GYRO_RATEMAX")
        assert rate.param_type == INT32 and from_float_field(INT32, rate.param_value) == 500
        # read by index and by name
        i = next(m.param_index for m in pvs if m.param_id == "MC_ROLLRATE_P")
        cl.send(mav_mod.MAVLink_param_request_read_message(cl.sysid, 1, b"", i))
        pv, _ = _pv(cl, "MC_ROLLRATE_P")
        assert pv.param_value == pytest.approx(MISSION.px4.MC_ROLLRATE_P)
        # set: the echo, the effect, the event
        cl.send(mav_mod.MAVLink_param_set_message(cl.sysid, 1, b"MC_ROLLRATE_P", 0.5, REAL32))
        pv, _ = _pv(cl, "MC_ROLLRATE_P")
        assert pv.get_type() == "PARAM_VALUE" and pv.param_value == pytest.approx(0.5)
        assert srv.core.autopilot.QT[0].kp[0] == pytest.approx(
            MISSION.px4.MC_ROLLRATE_K * 0.5)
        cl.send(mav_mod.MAVLink_param_request_read_message(cl.sysid, 1, b"MC_ROLLRATE_P", -1))
        pv, _ = _pv(cl, "MC_ROLLRATE_P")
        assert pv.param_value == pytest.approx(0.5)
        # an INT32 set byte-wise
        cl.send(mav_mod.MAVLink_param_set_message(cl.sysid, 1, b"MC_AIRMODE", float_field(INT32, 1),
                                                  INT32))
        pv, _ = _pv(cl, "MC_AIRMODE")
        assert from_float_field(INT32, pv.param_value) == 1 and srv.params.get("MC_AIRMODE") == 1


def test_unknown_mismatched_and_refused_as_px4_answers():
    with serve(MISSION) as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "HEARTBEAT")
        cl.send(mav_mod.MAVLink_param_request_read_message(cl.sysid, 1, b"NO_SUCH_PARAM", -1))
        err, _ = _pv(cl, "NO_SUCH_PARAM")
        assert err.get_type() == "PARAM_ERROR"
        assert err.error == mav_mod.MAV_PARAM_ERROR_DOES_NOT_EXIST
        assert (err.target_system, err.target_component) == (255, 190)
        cl.send(mav_mod.MAVLink_param_set_message(cl.sysid, 1, b"NO_SUCH_PARAM", 1.0, REAL32))
        err, _ = _pv(cl, "NO_SUCH_PARAM")
        assert err.get_type() == "PARAM_ERROR"
        assert err.error == mav_mod.MAV_PARAM_ERROR_DOES_NOT_EXIST and err.param_index == -1
        # the wrong type: PX4 main answers MAV_PARAM_ERROR_TYPE_MISMATCH (7) with the name
        cl.send(mav_mod.MAVLink_param_set_message(cl.sysid, 1, b"MC_AIRMODE", 2.0, REAL32))
        err, _ = _pv(cl, "MC_AIRMODE")
        assert err.get_type() == "PARAM_ERROR" and err.error == 7 and err.param_index == -1
        assert srv.params.get("MC_AIRMODE") == 0
        # a type PX4 does not store (UINT8): MAV_PARAM_ERROR_TYPE_UNSUPPORTED (6)
        cl.send(mav_mod.MAVLink_param_set_message(cl.sysid, 1, b"MC_AIRMODE", 2.0, 1))
        err, _ = _pv(cl, "MC_AIRMODE")
        assert err.get_type() == "PARAM_ERROR" and err.error == 6
        # _HASH_CHECK is read-only (MAV_PARAM_ERROR_READ_ONLY, 5)
        cl.send(mav_mod.MAVLink_param_set_message(cl.sysid, 1, b"_HASH_CHECK", 0.0, 5))
        err, _ = _pv(cl, "_HASH_CHECK")
        assert err.get_type() == "PARAM_ERROR" and err.error == 5
        # out of range: PARAM_ERROR and the value kept
        cl.send(mav_mod.MAVLink_param_set_message(cl.sysid, 1, b"MC_ROLLRATE_P", -3.0, REAL32))
        err, seen = _pv(cl, "MC_ROLLRATE_P")
        assert err.get_type() == "PARAM_ERROR"
        assert err.error == mav_mod.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        pv, _ = _pv(cl, "MC_ROLLRATE_P")
        assert pv.get_type() == "PARAM_VALUE"
        assert pv.param_value == pytest.approx(MISSION.px4.MC_ROLLRATE_P)
        # another vehicle's parameters are not ours
        cl.send(mav_mod.MAVLink_param_request_read_message(2, 1, b"MC_ROLLRATE_P", -1))
        nothing, _ = _pv(cl, "MC_ROLLRATE_P", timeout=0.5)
        assert nothing is None


def test_each_change_is_an_event():
    class Rec:
        def __init__(self):
            self.events = []

        def record(self, *a):
            pass

        def event(self, t_ns, level, name, text):
            self.events.append((level, name, text))

    rec = Rec()
    with serve(MISSION, recorder=rec) as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "HEARTBEAT")
        cl.send(mav_mod.MAVLink_param_set_message(cl.sysid, 1, b"MIS_TAKEOFF_ALT", 2.0, REAL32))
        pv, _ = _pv(cl, "MIS_TAKEOFF_ALT")
        assert pv.param_value == 2.0
    params = [e for e in rec.events if e[1] == "param"]
    assert params and params[0][0] == "info" and "MIS_TAKEOFF_ALT" in params[0][2]
    assert "-> 2" in params[0][2]


# ---------------------------------------------------------------------------------- offboard
def _offboard_fed(values: dict):
    """An OffboardClient that asked for the PX4 parameters and got `values` (name -> float)."""
    from offboard_link import client_and_packer
    from aerotool.offboard import px4_model as PM
    from aerotool.wire import wire

    c, m, plant = client_and_packer()
    hb = m.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(plant)     # the autopilot's id
    c._handle(m.MAVLink(None).parse_buffer(hb)[0])
    c._request_px4_parameters()
    asked = [msg for raw in c.outbox for msg in (m.MAVLink(None).parse_buffer(raw) or [])]
    # the rate loop's parameters, and COM_OBL_RC_ACT (what a lost stream does: checked)
    assert sorted(msg.param_id for msg in asked) == sorted(("COM_OBL_RC_ACT", *PM.PARAM_NAMES))
    assert all(msg.param_index == -1 and msg.target_system == 1 for msg in asked)
    c.outbox.clear()
    events = []
    c.recorder = type("R", (), {"event": lambda self, t, lv, name, text: events.append(
        (lv, name, text)), "record": lambda self, *a: None})()
    for i, name in enumerate(PM.PARAM_NAMES):
        v = values.get(name, wire.f32(getattr(MISSION.px4, name)))
        raw = m.MAVLink_param_value_message(name.encode(), v, REAL32, 40, i).pack(plant)
        c._handle(m.MAVLink(None).parse_buffer(raw)[0])
    return c, events


def test_the_offboard_uses_the_autopilots_rate_gains_when_they_differ():
    c, events = _offboard_fed({"MC_ROLLRATE_P": 0.9, "MPC_THR_HOVER": 0.45})
    try:
        from aerotool.offboard import px4_model as PM
        want = PM.inversion_constants(MISSION.replace("px4", MC_ROLLRATE_P=0.9))
        assert c.core.rinv_k[0] == pytest.approx(want[0])
        assert c.core.rinv_k[0] == pytest.approx(MISSION.px4.MC_ROLLRATE_K * 0.9)
        assert c.core.rinv_k[1:] == pytest.approx(want[1:])
        assert [e[1] for e in events] == ["px4_parameters"] and events[0][0] == "warning"
        assert "MC_ROLLRATE_P 0.9 (mission 0.75)" in events[0][2]
        assert "MPC_THR_HOVER" in events[0][2]
    finally:
        c.close()


def test_the_offboard_keeps_the_missions_gains_when_the_autopilot_agrees():
    c, events = _offboard_fed({})
    try:
        from aerotool.offboard import px4_model as PM
        assert c.core.rinv_k == PM.inversion_constants(MISSION) and events == []
    finally:
        c.close()


# ------------------------------------------------------------------ PX4 main's families
def test_px4_s_families_read_back_as_px4_sitl_does():
    from aerotool.mission.airframe import px4_airframe_params
    from aerotool.sitl_plant.endpoint.px4_defaults import DEFAULTS
    t = ParamTable(MISSION)
    names = {p.name for p in TABLE}
    for fam, n in (("RTL_", 11), ("EKF2_", 135), ("CA_", 122), ("MPC_", 59)):
        assert len([k for k in names if k.startswith(fam)]) == n, fam   # PX4 SITL's counts
    assert set(DEFAULTS) <= names
    own = px4_airframe_params(MISSION)
    px4_keys = {f.name for f in dataclasses.fields(M.Px4)}
    for name, (kind, value) in DEFAULTS.items():
        assert t.entries[t.by_name[name]].type == kind, name
        if name in own:                           # the plant's airframe, not SIH's
            assert t.get(name) == pytest.approx(own[name]), name
        elif name in px4_keys:                    # the mission's [px4] value
            assert t.get(name) == pytest.approx(getattr(MISSION.px4, name)), name
        elif name == "MPC_LAND_SPEED":
            assert t.get(name) == MISSION.plant.land_speed_m_s
        else:
            assert t.get(name) == pytest.approx(value), name
    # the multicopter values of rc.mc_defaults, not rtl_params.c's 60 / 30
    assert (t.get("RTL_RETURN_ALT"), t.get("RTL_DESCEND_ALT"), t.get("NAV_ACC_RAD")) == (
        30.0, 10.0, 2.0)
    assert t.get("EKF2_PREDICT_US") == 10000 and isinstance(t.get("EKF2_PREDICT_US"), int)
    assert t.get("CA_ROTOR_COUNT") == 4 and t.get("CA_ROTOR0_PX") == pytest.approx(
        own["CA_ROTOR0_PX"]) and own["CA_ROTOR0_PX"] != DEFAULTS["CA_ROTOR0_PX"][1]


def test_the_navigator_s_defaults_are_the_tables():
    from aerotool.sitl_plant.navigator import NavParams
    t = ParamTable(MISSION)
    nav = NavParams()
    for f in dataclasses.fields(NavParams):
        if f.name in ("MIS_TAKEOFF_ALT", "MPC_LAND_SPEED", "MPC_XY_VEL_MAX"):
            continue                              # the mission's ([task], [plant], [px4])
        assert getattr(nav, f.name) == pytest.approx(t.get(f.name)), f.name


def test_rtl_parameters_act_on_the_running_navigator(core):
    from aerotool.sitl_plant.navigator import rtl_altitudes
    t = ParamTable(MISSION, core)
    nav = core.navigator
    far = (20.0, 0.0, -1.0)                       # beyond RTL_MIN_DIST: RTL_RETURN_ALT
    assert rtl_altitudes((0.0, 0.0, 0.0), far, nav.params)[0] == pytest.approx(-30.0)
    assert t.set("RTL_RETURN_ALT", 15.0) == (True, None)
    assert t.set("RTL_DESCEND_ALT", 5.0) == (True, None)
    assert rtl_altitudes((0.0, 0.0, 0.0), far, nav.params) == pytest.approx((-15.0, -5.0))
    assert t.get("RTL_RETURN_ALT") == 15.0
    assert t.set("MPC_XY_CRUISE", 2.0) == (True, None)
    assert nav.traj.cruise_m_s == 2.0 and nav.params.MPC_XY_CRUISE == 2.0


def test_parameters_without_an_effect_read_back_what_was_set(core):
    t = ParamTable(MISSION, core)
    before = t.hash()
    assert t.set("EKF2_GPS_DELAY", 50.0) == (True, None)
    assert t.get("EKF2_GPS_DELAY") == 50.0 and t.hash() != before
    assert t.set("EKF2_PREDICT_US", 5000.5)[0] is False      # INT32: an integer
    assert t.set("EKF2_PREDICT_US", 5000) == (True, None) and t.get("EKF2_PREDICT_US") == 5000
