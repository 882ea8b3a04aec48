"""wire.wire: the wire rules held against pymavlink's own packing and decoding, and the
receiver's validity rules."""

import math
import subprocess
import sys

import pytest

from aerotool.wire import dialect, px4, wire


@pytest.fixture(scope="module")
def mod():
    return dialect.module()


def _telemetry():
    from aerotool.mission.model import default_mission_path, load_mission
    from aerotool.sitl_plant.core import PlantCore

    core = PlantCore(load_mission(default_mission_path()), seed=3, accel=False)
    for _ in range(30):
        core.step()
    return core.telemetry()


def _roundtrip(mod, cls, args):
    """Pack `args` with pymavlink, decode the bytes again: the receiver's message."""
    src = mod.MAVLink(None, srcSystem=1, srcComponent=1)
    dst = mod.MAVLink(None)
    msgs = dst.parse_buffer(cls(*args).pack(src))
    assert len(msgs) == 1
    return msgs[0]


def test_received_odometry_and_wrench_are_what_pymavlink_decodes(mod):
    tel = _telemetry()
    fields = wire.odometry(tel)
    msg = _roundtrip(mod, mod.MAVLink_odometry_message, fields)
    t, p, v, q, w = wire.received_odometry(fields)
    assert t == msg.time_usec == tel.t_us
    assert p == (msg.x, msg.y, msg.z) and v == (msg.vx, msg.vy, msg.vz)
    assert q == tuple(msg.q) and w == (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    assert msg.frame_id == 1 and msg.child_frame_id == 1          # LOCAL_NED, velocity NED (PX4)
    assert p != tuple(tel.position_ned_m)                        # the float32 rounding is real
    assert wire.odometry_ok(t, (*p, *v, *w), q)
    fields = wire.tool_wrench(tel)
    msg = _roundtrip(mod, mod.MAVLink_tool_wrench_message, fields)
    assert wire.received_wrench(fields) == (msg.time_usec, tuple(msg.force), tuple(msg.torque))


def test_received_setpoint_is_what_pymavlink_decodes(mod):
    fields = wire.setpoint_fields(12_345_678, (0.1, -0.2, 1 / 3), 0.55)
    msg = _roundtrip(mod, mod.MAVLink_set_attitude_target_message, fields)
    assert msg.time_boot_ms == 12_345 and msg.type_mask == wire.SETPOINT_TYPE_MASK
    assert (msg.target_system, msg.target_component) == (px4.PLANT_SYSID, px4.PLANT_COMPID)
    assert wire.received_setpoint(fields) == (msg.body_roll_rate, msg.body_pitch_rate,
                                              msg.body_yaw_rate, msg.thrust)
    assert wire.received_setpoint(fields)[2] != 1 / 3
    assert wire.setpoint_usable(msg.type_mask)


def test_non_finite_setpoints_go_out_as_zeros():
    f = wire.setpoint_fields(4000, (math.nan, 0.1, 0.2), 0.5)
    assert f[5:] == (0.0, 0.0, 0.0, 0.0)
    f = wire.setpoint_fields(4000, (0.0, 0.1, 0.2), math.inf)
    assert f[5:] == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("mask,ok", [(128, True), (128 | 8 | 16 | 32, True), (0, False),
                                     (128 | 1, False), (128 | 4, False), (128 | 64, False)])
def test_setpoint_type_mask(mask, ok):
    assert wire.setpoint_usable(mask) is ok


def test_odometry_validity():
    ok = (0.0,) * 9
    q = (1.0, 0.0, 0.0, 0.0)
    assert wire.odometry_ok(0, ok, q)
    assert not wire.odometry_ok(-1, ok, q)
    assert not wire.odometry_ok(wire.MAX_TIME_US, ok, q)
    assert not wire.odometry_ok(0, (math.nan,) + ok[1:], q)
    assert not wire.odometry_ok(0, ok[:-1] + (2e6,), q)
    assert not wire.odometry_ok(0, ok, (1.2, 0.0, 0.0, 0.0))        # not unit within 10 %
    assert not wire.odometry_ok(0, ok, (math.inf, 0.0, 0.0, 0.0))
    assert wire.odometry_ok(0, ok, (1.05, 0.0, 0.0, 0.0))


def test_unit_quaternion_repair():
    q = wire.unit((wire.f32(0.9), wire.f32(0.1), wire.f32(-0.3), wire.f32(0.3)))
    assert abs(math.fsum(c * c for c in q) - 1.0) < 1e-15
    assert wire.unit((2.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)


def test_wrench_validity_landed_and_armed():
    assert wire.wrench_ok(10, (0.0, 1.0, 2.0), (0.0, 0.0, 0.0))
    assert not wire.wrench_ok(10, (0.0, math.nan, 2.0), (0.0, 0.0, 0.0))
    assert not wire.wrench_ok(-1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert wire.is_landed(1) and not wire.is_landed(2) and not wire.is_landed(0)
    assert wire.armed(px4.BASE_MODE_SAFETY_ARMED | 1) and not wire.armed(1)


def test_every_builder_makes_a_message_pymavlink_packs(mod):
    tel = _telemetry()._replace(estimate_valid=True)   # LOCAL_POSITION_NED: only when valid
    for name, builder in (("heartbeat", wire.heartbeat), ("extended_sys_state",
                          wire.extended_sys_state), ("highres_imu", wire.highres_imu),
                          ("attitude_quaternion", wire.attitude_quaternion),
                          ("local_position_ned", wire.local_position_ned),
                          ("debug_vect", wire.debug_vect), ("attitude_target", wire.attitude_target),
                          ("home_position", wire.home_position),
                          ("autopilot_version", wire.autopilot_version)):
        cls = getattr(mod, f"MAVLink_{name}_message")
        assert _roundtrip(mod, cls, builder(tel)).get_type() == name.upper()
    msg = _roundtrip(mod, mod.MAVLink_sys_status_message, wire.sys_status(tel, 70_000))
    assert msg.errors_comm == 65535
    from aerotool.mission import geo
    proj = geo.sitl_home()
    msg = _roundtrip(mod, mod.MAVLink_gps_raw_int_message, wire.gps_raw_int(tel, proj))
    assert msg.get_type() == "GPS_RAW_INT" and msg.fix_type == 3
    msg = _roundtrip(mod, mod.MAVLink_global_position_int_message,
                     wire.global_position_int(tel, proj, None))
    assert msg.get_type() == "GLOBAL_POSITION_INT"


def test_wire_imports_neither_side():
    """Importing the wire loads no module of either side nor of the top layer (at run time, not
    only in the source: tests/test_imports.py reads the source)."""
    code = ("import sys, aerotool.wire.wire; "
            "print(sorted(m for m in sys.modules if m.startswith('aerotool')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    loaded = eval(r.stdout)
    assert "aerotool.wire.wire" in loaded
    assert [m for m in loaded if m != "aerotool" and m.split(".")[1] not in
            ("wire", "mission")] == []


def test_statustext_chunks_split_as_the_endpoint_sends_and_the_client_joins():
    from aerotool.wire.wire import statustext_chunks
    for n, count in ((10, 1), (50, 1), (51, 2), (100, 3), (149, 3)):
        text = "x" * n
        chunks = statustext_chunks(text)
        assert len(chunks) == count and b"".join(chunks) == text.encode()
        assert all(len(c) == 50 for c in chunks[:-1]) and len(chunks[-1]) < 50 or count == 1
