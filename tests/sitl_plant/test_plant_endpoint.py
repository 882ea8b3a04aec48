"""The plant's MAVLink endpoint over real UDP, with pymavlink (the aerotool dialect) as the client:
identity and HEARTBEAT, COMMAND_ACKs, mode changes in the next HEARTBEAT, garbage, lockstep,
message intervals, the GCS link, the recorder hook, and `aerotool plant` as a process."""

from __future__ import annotations

import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from polling import wait_for

import pytest

from aerotool.wire import dialect, px4

from plant_link import BASE, HOVER_NORM, PERIOD_US, REPO, Client, mav_mod, serve  # noqa: F401


def types(msgs):
    return [m.get_type() for m in msgs]


def text_of(m) -> str:
    t = m.text
    return t.decode() if isinstance(t, (bytes, bytearray)) else t


def statustexts(msgs) -> list[str]:
    """STATUSTEXT texts, chunks (same id, chunk_seq 0, 1, ...) joined."""
    out, parts = [], {}
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            out.append(text_of(m))
            continue
        parts.setdefault(m.id, []).append(text_of(m))
        if len(text_of(m)) < 50:
            out.append("".join(parts.pop(m.id)))
    return out


# ---------------------------------------------------------------------------------- identity
def test_heartbeat_looks_like_px4_sitl():
    with serve() as (srv, cl, n):
        hb, _ = cl.until(lambda m: m.get_type() == "HEARTBEAT")
        assert hb is not None
        # PX4 SITL instance N is system N + 1 (rcS: MAV_SYS_ID = px4_instance + 1)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (px4.sitl_sysid(n), 1)
        assert srv.sysid == px4.sitl_sysid(n) == n % 255 + 1
        assert hb.type == mav_mod.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mav_mod.MAV_AUTOPILOT_PX4
        assert hb.base_mode & px4.BASE_MODE_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & px4.BASE_MODE_SAFETY_ARMED
        # PX4 SITL boots in Hold (AUTO.LOITER, base_mode 29: custom, auto, guided, stabilize)
        assert hb.custom_mode == px4.custom_mode("HOLD") == 0x03040000 and hb.base_mode == 29
        assert hb.system_status == px4.MAV_STATE_STANDBY
        assert hb._header.incompat_flags == 0 and hb._msgbuf[0] == 0xFD   # MAVLink 2
        # about 1 Hz of simulated time: the next one 1 s of ODOMETRY later
        nxt, seen = cl.until(lambda m: m.get_type() == "HEARTBEAT", timeout=2.5)
        odo = [m.time_usec for m in seen if m.get_type() == "ODOMETRY"]
        assert nxt is not None and len(odo) > 25
        assert odo[-1] - odo[0] == pytest.approx(1_000_000, abs=2 * PERIOD_US)


def test_telemetry_is_stamped_in_simulated_time_at_the_wire_rates():
    with serve() as (srv, cl, n):
        seen = []
        end = time.monotonic() + 1.2
        while time.monotonic() < end:
            seen += cl.datagram(0.5) or []
        odo = [m for m in seen if m.get_type() == "ODOMETRY"]
        stamps = [m.time_usec for m in odo]
        assert all(b - a == PERIOD_US for a, b in zip(stamps, stamps[1:]))
        span_s = (stamps[-1] - stamps[0]) * 1e-6
        per_hz = 1e6 / PERIOD_US
        for name, hz in (("HIGHRES_IMU", 50), ("ATTITUDE_QUATERNION", 50), ("ATTITUDE", 100),
                         ("SYS_STATUS", 5),
                         ("EXTENDED_SYS_STATE", 5), ("ATTITUDE_TARGET", 10),
                         ("TOOL_WRENCH", 0), ("DEBUG_VECT", 0)):     # PX4's ONBOARD set
            count = sum(1 for m in seen if m.get_type() == name)
            # (the span is ODOMETRY's: a faster stream has up to one period more each side)
            assert count == pytest.approx(hz * span_s, abs=2 + 2 * hz * PERIOD_US * 1e-6), name
        # LOCAL_POSITION_NED (30 Hz) and GLOBAL_POSITION_INT (50 Hz, PX4's ONBOARD rates, not
        # capped by the ODOMETRY period) only once the estimate is valid (PX4: xy_valid and
        # v_xy_valid)
        from aerotool.sitl_plant.autopilot import ESTIMATE_VALID_AFTER_US
        valid_s = max(0.0, (stamps[-1] - max(stamps[0], ESTIMATE_VALID_AFTER_US)) * 1e-6)
        for name, hz in (("LOCAL_POSITION_NED", 30), ("GLOBAL_POSITION_INT", 50)):
            count = sum(1 for m in seen if m.get_type() == name)
            assert count == pytest.approx(hz * valid_s, abs=2), name
        o = odo[-1]
        assert (o.frame_id, o.child_frame_id) == (mav_mod.MAV_FRAME_LOCAL_NED,
                                                  mav_mod.MAV_FRAME_LOCAL_NED)   # PX4 >= 1.14
        assert o.z == pytest.approx(srv.core.home_ned_m[2], abs=1e-3)
        assert list(o.q) == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-3)
        es = [m for m in seen if m.get_type() == "EXTENDED_SYS_STATE"][-1]
        assert es.landed_state == mav_mod.MAV_LANDED_STATE_ON_GROUND


# ---------------------------------------------------------------------------------- commands
def _past_estimate_valid(cl):
    """Wait for > 1 s of SIMULATED time (arming needs it): a loaded machine may run the plant
    behind the wall clock, so waiting a wall-clock second is not enough."""
    odo, _ = cl.until(lambda m: m.get_type() == "ODOMETRY" and m.time_usec > 1_050_000, 20.0)
    assert odo is not None


def test_commands_are_acknowledged():
    with serve() as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "HEARTBEAT")
        # arming before the estimate is valid (1 s after boot): rejected, with the reason
        t0 = time.monotonic()
        ack, seen = cl.command(400, 1.0)
        assert time.monotonic() - t0 < 0.5
        assert ack.result == mav_mod.MAV_RESULT_TEMPORARILY_REJECTED
        assert (ack.target_system, ack.target_component) == (255, 190)
        assert any(m.get_type() == "STATUSTEXT" and "estimate" in text_of(m) for m in seen)
        _past_estimate_valid(cl)
        ack, _ = cl.command(400, 1.0)
        assert ack.result == mav_mod.MAV_RESULT_ACCEPTED
        ack, _ = cl.command(176, 1.0, 4.0, 3.0)                       # Hold
        assert ack.result == mav_mod.MAV_RESULT_ACCEPTED
        ack, _ = cl.command(511, float(mav_mod.MAVLINK_MSG_ID_ODOMETRY), 20000.0)
        assert ack.result == mav_mod.MAV_RESULT_ACCEPTED
        for cmd, params in ((512, (148.0,)), (520, (1.0,))):
            ack, seen = cl.command(cmd, *params)
            assert ack.result == mav_mod.MAV_RESULT_ACCEPTED
            av, _ = cl.until(lambda m: m.get_type() == "AUTOPILOT_VERSION", 1.0)
            assert av is not None
            caps = av.capabilities
            for flag in ("MAVLINK2", "SET_ATTITUDE_TARGET", "COMMAND_INT"):
                assert caps & getattr(mav_mod, f"MAV_PROTOCOL_CAPABILITY_{flag}"), flag
        ack, seen = cl.command(512, 242.0)
        assert ack.result == mav_mod.MAV_RESULT_ACCEPTED
        home, _ = cl.until(lambda m: m.get_type() == "HOME_POSITION", 1.0)
        assert home is not None and home.z == pytest.approx(srv.core.home_ned_m[2], abs=1e-6)
        ack, _ = cl.command(31000, 1.0)
        assert ack.result == mav_mod.MAV_RESULT_UNSUPPORTED
        # COMMAND_INT works too
        cl.send(mav_mod.MAVLink_command_int_message(cl.sysid, 1, 0, 176, 0, 0, 1.0, 4.0, 6.0, 0.0,
                                                    0, 0, 0.0))
        ack, _ = cl.until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176)
        assert ack.result == mav_mod.MAV_RESULT_ACCEPTED and srv.core.autopilot.mode == "LAND"
        # a command for another system is not ours
        ack, _ = cl.command(400, 0.0, target=(7, 1), timeout=0.3)
        assert ack is None


@pytest.mark.flight
def test_each_mode_shows_in_the_next_heartbeat():
    with serve() as (srv, cl, n):
        _past_estimate_valid(cl)
        ack, _ = cl.command(400, 1.0)
        assert ack.result == 0
        for name in ("TAKEOFF", "HOLD", "LAND", "POSCTL", "HOLD"):
            main, sub = px4.MODES[name]
            cl.send(mav_mod.MAVLink_command_long_message(cl.sysid, 1, 176, 0, 1.0, main, sub, 0, 0, 0,
                                                         0))
            hb, seen = cl.until(lambda m: m.get_type() == "HEARTBEAT", 0.5)
            assert hb is not None, name
            assert hb.custom_mode == px4.custom_mode(name), name
            assert px4.mode_name(hb.custom_mode) == name
        # OFFBOARD after a 1 s stream of setpoints
        for i in range(30):
            cl.send(cl.setpoint(0))
            cl.drain(0.05)
        cl.send(mav_mod.MAVLink_command_long_message(cl.sysid, 1, 176, 0, 1.0, 6, 0, 0, 0, 0, 0))
        hb, _ = cl.until(lambda m: m.get_type() == "HEARTBEAT", 0.5)
        assert hb.custom_mode == px4.custom_mode("OFFBOARD")
        assert hb.base_mode & px4.BASE_MODE_SAFETY_ARMED and hb.system_status == 4


def test_garbage_is_counted_and_ignored_and_the_heartbeat_goes_on():
    rng = random.Random(5)
    with serve() as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "HEARTBEAT")
        good = cl.pack(mav_mod.MAVLink_command_long_message(cl.sysid, 1, 176, 0, 1.0, 4, 3, 0, 0, 0, 0))
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0x5A
        unknown = bytearray(cl.pack(mav_mod.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
        unknown[7:10] = (59999).to_bytes(3, "little")          # msgid nobody knows
        for _ in range(20):
            cl.send_raw(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        cl.send_raw(good[: len(good) // 2])                     # truncated
        cl.send_raw(bytes(bad_crc))
        cl.send_raw(bytes(unknown))
        cl.send_raw(b"\xfd" + bytes(rng.randrange(256) for _ in range(40)))
        ack, _ = cl.command(512, 148.0)         # in order after the garbage: all of it is counted
        assert ack is not None
        c = srv.all_counters
        assert c["garbage"] >= 20 and c["truncated"] >= 1 and c["unknown_messages"] >= 1
        assert srv.core.autopilot.mode == "HOLD"                # none of it acted (boot mode)
        # the plant is alive: heartbeats continue and the next good command works
        hb, _ = cl.until(lambda m: m.get_type() == "HEARTBEAT", 1.5)
        assert hb is not None
        cl.send_raw(good[: len(good) - 3])                      # truncated, then a good datagram
        cl.send_raw(good)
        ack, _ = cl.until(lambda m: m.get_type() == "COMMAND_ACK", 1.0)
        assert ack is not None and ack.result == 0 and srv.core.autopilot.mode == "HOLD"


def test_invalid_setpoints_on_the_wire_are_rejected_and_counted():
    with serve() as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "HEARTBEAT")
        cl.send(cl.setpoint(0, thrust=math.nan), cl.setpoint(0, thrust=2.0),
                cl.setpoint(0, rates=(500.0, 0.0, 0.0)),
                cl.setpoint(0, mask=0x83))   # neither attitude nor roll/pitch rates: PX4 ignores it
        # (mask 0, an attitude with thrust, is PX4's attitude setpoint: tests/sitl_plant/test_px4_mc.py)
        assert cl.command(512, 148.0)[0] is not None                      # processed after them
        c = srv.all_counters
        assert c["setpoints_rejected"] == 4 and c["setpoints_accepted"] == 0


@pytest.mark.flight
def test_set_message_interval_changes_a_rate_per_link():
    with serve() as (srv, cl, n):
        def odometry_stamps(seconds):
            out, end = [], time.monotonic() + seconds
            while time.monotonic() < end:
                out += [m.time_usec for m in cl.datagram(0.2) or [] if m.get_type() == "ODOMETRY"]
            return out

        ack, _ = cl.command(511, float(mav_mod.MAVLINK_MSG_ID_ODOMETRY), 100_000.0)
        assert ack.result == 0
        cl.datagram(0.1)
        s = odometry_stamps(0.8)
        assert len(s) >= 5 and all(b - a == 100_000 for a, b in zip(s, s[1:]))
        assert cl.command(511, float(mav_mod.MAVLINK_MSG_ID_ODOMETRY), -1.0)[0].result == 0
        cl.datagram(0.1)
        assert odometry_stamps(0.4) == []
        assert cl.command(511, float(mav_mod.MAVLINK_MSG_ID_ODOMETRY), 0.0)[0].result == 0
        s = odometry_stamps(1.0)
        assert len(s) > 20 and all(b - a == PERIOD_US for a, b in zip(s, s[1:]))
        # the GCS link's rates are its own
        assert srv.gcs.intervals[mav_mod.MAVLINK_MSG_ID_ODOMETRY] == 0
        # 510 reports the interval
        ack, _ = cl.command(510, float(mav_mod.MAVLINK_MSG_ID_HIGHRES_IMU))
        mi, _ = cl.until(lambda m: m.get_type() == "MESSAGE_INTERVAL")
        assert ack.result == 0 and mi.interval_us == 20_000           # ONBOARD: 50 Hz


def test_gcs_link_streams_to_14550_and_replies_to_the_peer():
    with serve() as (srv, cl, n):
        gcs = Client(px4.GCS_PORT + n, px4.PLANT_GCS_PORT + n, sysid=255, compid=190)
        try:
            hb, _ = gcs.until(lambda m: m.get_type() == "HEARTBEAT", 2.0)
            assert hb is not None and hb.autopilot == mav_mod.MAV_AUTOPILOT_PX4
        finally:
            gcs.close()
        # a GCS on another port: once it has sent, the replies come to it
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        other.bind(("127.0.0.1", 0))
        peer = Client.__new__(Client)
        peer.sock, peer.plant = other, ("127.0.0.1", px4.PLANT_GCS_PORT + n)
        peer.mav = mav_mod.MAVLink(None, srcSystem=255, srcComponent=190)
        peer.mav.robust_parsing = True
        peer.pending = []
        peer.sysid = srv.sysid
        try:
            peer.send(mav_mod.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            ack, _ = peer.command(512, 148.0)
            assert ack is not None and ack.result == 0
            hb, _ = peer.until(lambda m: m.get_type() == "HEARTBEAT", 2.0)
            assert hb is not None
        finally:
            other.close()


def test_timesync_ping_params_and_mission_requests_are_answered():
    with serve() as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "HEARTBEAT")
        cl.send(mav_mod.MAVLink_timesync_message(0, 123456789))
        # the answer (our ts1), not the plant's own 10 Hz request (PX4's ONBOARD TIMESYNC)
        ts, _ = cl.until(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 123456789)
        assert ts.ts1 == 123456789
        assert abs(ts.tc1 - srv.core.t_us * 1000) < 0.2e9            # plant time in ns
        cl.send(mav_mod.MAVLink_mission_request_list_message(cl.sysid, 1, 0))
        mc, _ = cl.until(lambda m: m.get_type() == "MISSION_COUNT")
        assert mc.count == 0 and (mc.target_system, mc.target_component) == (255, 190)
        cl.send(mav_mod.MAVLink_param_request_list_message(cl.sysid, 1))
        pv, seen = cl.until(lambda m: m.get_type() == "PARAM_VALUE"
                            and m.param_index == m.param_count - 1)
        values = {m.param_id: m for m in seen if m.get_type() == "PARAM_VALUE"}
        assert values["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
        cl.send(mav_mod.MAVLink_param_request_read_message(cl.sysid, 1, b"COM_OF_LOSS_T", -1))
        pv, _ = cl.until(lambda m: m.get_type() == "PARAM_VALUE")
        assert pv.param_id == "COM_OF_LOSS_T"
        cl.send(mav_mod.MAVLink_ping_message(42, 7, 0, 0))
        ping, _ = cl.until(lambda m: m.get_type() == "PING" and m.target_system != 0)
        assert (ping.time_usec, ping.seq, ping.target_system) == (42, 7, 255)


# ---------------------------------------------------------------------------------- lockstep
def test_lockstep_steps_exactly_one_period_per_matching_setpoint():
    with serve(lockstep=True) as (srv, cl, n):
        boot, _ = cl.until(lambda m: m.get_type() == "ODOMETRY", 2.0)
        assert boot.time_usec == 0
        # at boot it waits: the t_0 bundle again after ~0.5 s, heartbeat included, time 0
        again = cl.datagram(1.0)
        assert "HEARTBEAT" in types(again)
        assert [m.time_usec for m in again if m.get_type() == "ODOMETRY"] == [0]
        t = 0
        for k in range(50):
            cl.send(cl.setpoint(t // 1000))
            # one datagram per tick (3 ms: ATTITUDE's 100 Hz on the 33 ms ODOMETRY period); the
            # ticks between steps on, the one with ODOMETRY waits: one sample per setpoint
            ticks = []
            while not ticks or "ODOMETRY" not in types(ticks[-1]):
                ticks.append(cl.datagram(1.0))
            assert 3 <= len(ticks) <= PERIOD_US // 3000     # (a tick with nothing due: none)
            assert sum(1 for d in ticks for m in d if m.get_type() == "ATTITUDE") in (3, 4)
            odo = [m for d in ticks for m in d if m.get_type() == "ODOMETRY"]
            assert len(odo) == 1 and odo[0].time_usec == t + PERIOD_US
            t = odo[0].time_usec
        assert srv.core.t_us == t == 50 * PERIOD_US
        # a stale or future stamp does not step
        cl.send(cl.setpoint(t // 1000 - 4), cl.setpoint(t // 1000 + 4))
        ack, _ = cl.command(512, 148.0)          # commands are served while it waits
        assert ack is not None and ack.result == 0
        assert cl.until(lambda m: m.get_type() == "AUTOPILOT_VERSION")[0] is not None
        assert srv.core.t_us == t and srv.all_counters["setpoints_stale"] == 2
        # a command sent with the setpoint is answered in the same datagram as the next sample
        cl.send(cl.setpoint(t // 1000),
                mav_mod.MAVLink_command_long_message(cl.sysid, 1, 176, 0, 1.0, 4, 3, 0, 0, 0, 0))
        msgs = cl.datagram(1.0)
        assert "COMMAND_ACK" in types(msgs)     # answered at once, in the next tick's datagram
        while "ODOMETRY" not in types(msgs):
            msgs = cl.datagram(1.0)
        assert srv.core.t_us == t + PERIOD_US


def test_lockstep_an_attitude_setpoint_alone_steps_one_with_a_rate_setpoint_does_not():
    """An attitude SET_ATTITUDE_TARGET (type_mask 7) stamped at the sample answers it (an offboard
    flying attitude steps: benchmarks/px4_steps.py); sent ahead of the sample's rate setpoint in
    one datagram (the offboard's hand-over before HOLD / LAND) it is counted and not flown (PX4's
    control mode stays rates), the rate setpoint answers and flies, one step, nothing stale.
    `log_motors`: /plant/motors with each /truth."""
    rec = Recorder()
    with serve(lockstep=True, recorder=rec, log_motors=True) as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "ODOMETRY", 2.0)
        one_tick_per_period(cl)

        def step(*msgs):
            t = srv.core.t_us
            cl.send(*msgs)
            odo, _ = cl.until(lambda m: m.get_type() == "ODOMETRY" and m.time_usec > t, 2.0)
            assert odo is not None and odo.time_usec == t + PERIOD_US, "one period"
            return odo

        for _ in range(3):
            step(cl.setpoint(srv.core.t_us // 1000))
        stale = srv.all_counters["setpoints_stale"]
        step(cl.setpoint(srv.core.t_us // 1000, mask=7))                    # attitude alone
        assert srv.core.autopilot.sp_kind == "attitude"
        t = srv.core.t_us
        step(cl.setpoint(t // 1000, mask=7), cl.setpoint(t // 1000, rates=(0.3, 0.0, 0.0)))
        assert srv.core.autopilot.sp_kind == "rates"          # PX4 stays in rate control
        assert srv.all_counters["setpoints_stale"] == stale
        assert srv.all_counters["attitude_superseded"] == 1
        t = srv.core.t_us
        cl.send(cl.setpoint(t // 1000 - 4, mask=7))                       # not the sample's
        cl.drain(0.3)
        assert srv.core.t_us == t
        step(cl.setpoint(t // 1000))
    truth = [r for r in rec.records if r[0] == "/truth"]
    motors = [r for r in rec.records if r[0] == "/plant/motors"]
    assert [r[1] for r in motors] == [r[1] for r in truth] and len(truth) == 6
    assert all(len(r[2]["commands"]) == 4 and all(0.0 <= u <= 1.0 for u in r[2]["commands"])
               and isinstance(r[2]["armed"], bool) for r in motors)


def test_lockstep_falls_back_to_real_time_and_comes_back():
    m = BASE.replace("plant", lockstep_timeout_s=0.3)
    with serve(m, lockstep=True) as (srv, cl, n):
        cl.until(lambda x: x.get_type() == "ODOMETRY", 2.0)
        t = 0
        for k in range(10):
            cl.send(cl.setpoint(t // 1000))
            odo, _ = cl.until(lambda x: x.get_type() == "ODOMETRY", 1.0)   # the next sample
            t = odo.time_usec
        t_stop = srv.core.t_us
        assert t_stop == 10 * PERIOD_US
        texts = []

        def fell_back(x):
            texts.append(x)
            return any(t.startswith("lockstep: no setpoint") and t.endswith("falling back to "
                                                                              "real time")
                       for t in statustexts(texts))

        msg, seen = cl.until(fell_back, 2.0)
        assert msg is not None and msg.get_type() == "STATUSTEXT"
        assert srv.all_counters["lockstep_fallbacks"] == 1
        cl.drain(0.4)
        assert srv.core.t_us > t_stop + 5 * PERIOD_US           # time runs on without setpoints
        # answering the latest sample brings lockstep back
        for _ in range(20):
            odo, _ = cl.until(lambda x: x.get_type() == "ODOMETRY", 1.0)
            cl.send(cl.setpoint(odo.time_usec // 1000))
            if srv.in_lockstep:
                break
        assert srv.in_lockstep
        # the answered sample is stepped once; its successor's bundle then waits for an answer
        nxt, _ = cl.until(lambda x: x.get_type() == "ODOMETRY"
                          and x.time_usec > odo.time_usec, 1.0)
        t_back = nxt.time_usec
        cl.drain(0.15)                                           # < the 0.3 s timeout
        assert srv.core.t_us == t_back


def test_offboard_loss_is_met_even_when_the_lockstep_offboard_dies():
    m = BASE.replace("plant", lockstep_timeout_s=0.2, start="hover",
                     start_position_ned_m=(0.0, 0.0, -1.5))
    with serve(m, lockstep=True) as (srv, cl, n):
        odo, _ = cl.until(lambda x: x.get_type() == "ODOMETRY", 2.0)
        t = odo.time_usec
        for k in range(int(1.2e6 / PERIOD_US)):
            extra = []
            if k == int(1.04e6 / PERIOD_US):
                extra = [mav_mod.MAVLink_command_long_message(cl.sysid, 1, 176, 0, 1.0, 6, 0, 0, 0, 0, 0)]
            cl.send(cl.setpoint(t // 1000), *extra)
            odo, _ = cl.until(lambda x: x.get_type() == "ODOMETRY", 1.0)
            t = odo.time_usec
        assert srv.core.autopilot.mode == "OFFBOARD"
        hb, seen = cl.until(lambda x: x.get_type() == "HEARTBEAT"
                            and x.custom_mode == px4.custom_mode("HOLD"), 4.0)
        assert hb is not None and hb.system_status == px4.MAV_STATE_CRITICAL
        texts = [text_of(x) for x in seen if x.get_type() == "STATUSTEXT"]
        assert any("lockstep" in x for x in texts) and any("Failsafe" in x for x in texts)


# ---------------------------------------------------------------------------------- recorder
class Recorder:
    def __init__(self):
        self.records, self.events = [], []

    def record(self, topic, t_ns, message):
        self.records.append((topic, t_ns, message))

    def event(self, t_ns, level, name, text):
        self.events.append((t_ns, level, name, text))


FASTER_THAN_ODOMETRY = (30, 31, 105, 33)
"""ATTITUDE 100 Hz, ATTITUDE_QUATERNION, HIGHRES_IMU, GLOBAL_POSITION_INT 50 Hz: PX4's ONBOARD
streams faster than its 30 Hz ODOMETRY."""


def one_tick_per_period(cl):
    """Turn off the streams faster than ODOMETRY (as the offboard does): the plant then ticks
    once per ODOMETRY period, one step per setpoint (the tick rule: test_px4_streams)."""
    for mid in FASTER_THAN_ODOMETRY:
        ack, _ = cl.command(511, float(mid), -1.0)
        assert ack is not None and ack.result == 0


def test_recorder_gets_truth_mavlink_both_ways_and_events():
    jsonschema = pytest.importorskip("jsonschema")
    from aerotool.runlog.schemas import LOG_LEVELS, TRUTH, mavlink_schema

    rec = Recorder()
    with serve(lockstep=True, recorder=rec) as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "ODOMETRY", 2.0)
        one_tick_per_period(cl)
        for k in range(300):                                    # 1.2 s
            cl.send(cl.setpoint(srv.core.t_us // 1000))
            cl.datagram(1.0)
        cl.send(cl.setpoint(srv.core.t_us // 1000),
                mav_mod.MAVLink_command_long_message(cl.sysid, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0))

        def stepped():          # the ACK may come in its own datagram before the step's bundle
            cl.datagram(0.1)
            return sum(1 for r in rec.records if r[0] == "/truth") >= 301
        wait_for(stepped, 5.0, "the last step")
    truth = [r for r in rec.records if r[0] == "/truth"]
    assert len(truth) == 301
    assert [r[1] for r in truth] == [(k + 1) * PERIOD_US * 1000 for k in range(301)]
    jsonschema.validate(truth[-1][2], TRUTH)
    odo = [r for r in rec.records if r[0] == "/mavlink/out/ODOMETRY"]
    assert len(odo) >= 302 and "mavpackettype" not in odo[-1][2]
    jsonschema.validate(odo[-1][2], mavlink_schema("ODOMETRY"))
    sp = [r for r in rec.records if r[0] == "/mavlink/in/SET_ATTITUDE_TARGET"]
    assert len(sp) == 301
    av = [r for r in rec.records if r[0] == "/mavlink/out/STATUSTEXT"]
    assert av and isinstance(av[0][2]["text"], str)
    assert any(e[2] == "arming" and "Armed" in e[3] for e in rec.events)
    assert all(e[1] in LOG_LEVELS for e in rec.events)


def test_no_recorder_no_logging_and_counters_add_up():
    with serve(lockstep=True) as (srv, cl, n):
        cl.until(lambda m: m.get_type() == "ODOMETRY", 2.0)
        one_tick_per_period(cl)
        for k in range(20):
            cl.send(cl.setpoint(srv.core.t_us // 1000))
            cl.datagram(1.0)
        c = srv.all_counters
        nc = len(FASTER_THAN_ODOMETRY)
        assert c["steps"] == 20 and c["setpoints_accepted"] == 20
        assert c["packets_in"] == 20 + nc and c["datagrams_in"] == 20 + nc
        assert c["packets_out"] > 60
        # API and the F/T sensor: one per step (+ boot); GCS: when due
        assert 2 * 21 <= c["datagrams_out"] <= 3 * 21


def test_signing_drops_unsigned_packets_except_heartbeat():
    key = bytes(range(32))
    with serve(signing_key=key) as (srv, cl, n):
        hb, _ = cl.until(lambda m: m.get_type() == "HEARTBEAT")
        assert hb._header.incompat_flags & 1                      # the plant signs
        _past_estimate_valid(cl)
        ack, seen = cl.command(400, 1.0)                              # signed: accepted
        assert ack is not None and ack.result == 0
        plain = mav_mod.MAVLink(None, srcSystem=255, srcComponent=190)
        data = mav_mod.MAVLink_command_long_message(cl.sysid, 1, 400, 0, 0.0, 0, 0, 0, 0, 0,
                                                    0).pack(plain)
        cl.send_raw(data)
        ack, _ = cl.command(512, 148.0)                            # signed, after the unsigned
        assert ack is not None
        assert srv.core.autopilot.armed and srv.all_counters["unsigned_dropped"] == 1


# ---------------------------------------------------------------------------------- the process
def _plant_cmd(*args):
    return [sys.executable, "-m", "aerotool.cli", "plant", *args]


def test_aerotool_plant_bad_mission_or_flag_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nmass_kgg = 1\n")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for args, needle in (((str(bad),), "mass_kgg"), (("--speed", "0"), "--speed"),
                         ((str(tmp_path / "missing.toml"),), "not found")):
        r = subprocess.run(_plant_cmd(*args), capture_output=True, text=True, timeout=30,
                           cwd=REPO, env=env)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr


def test_aerotool_plant_runs_until_sigterm_and_exits_0():
    n = px4.free_instance(90, 490, 7)
    cl = Client(px4.CLIENT_API_PORT + n, px4.PLANT_API_PORT + n)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen(_plant_cmd("--instance", str(n), "--speed", "2"), cwd=REPO, env=env,
                         stderr=subprocess.PIPE, text=True)
    try:
        hb, seen = cl.until(lambda m: m.get_type() == "HEARTBEAT", 15.0)
        assert hb is not None and hb.autopilot == mav_mod.MAV_AUTOPILOT_PX4
        odo, _ = cl.until(lambda m: m.get_type() == "ODOMETRY" and m.time_usec > 400_000, 5.0)
        assert odo is not None
    finally:
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=10)
        cl.close()
    assert p.returncode == 0, err
    assert "Traceback" not in err
