"""The plant's telemetry as PX4's onboard link (issue 11): SET_MESSAGE_INTERVAL answered as PX4
answers it, the ONBOARD default stream rates measured with pymavlink's own common dialect on a
raw socket, the control period following the ODOMETRY interval (lockstep at 100 and 50 Hz), the
force/torque sensor as its own MAVLink device, the offboard's measured period, and the offboard
refusing to fly without its sensor (one line, Hold, exit 1)."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import threading
import time

import pytest

from aerotool.mission.model import default_mission_path, load_mission
from aerotool.offboard.period import SETTLE_US, PeriodMeter, WINDOW
from aerotool.sitl_plant.endpoint import PlantServer
from aerotool.sitl_plant.endpoint.streams import ONBOARD_RATES_HZ, odometry_steps
from plant_link import Client, mav_mod, serve
from aerotool.wire import px4

BASE = load_mission(default_mission_path())
ODOMETRY, TOOL_WRENCH, HEARTBEAT, DEBUG_VECT = 331, 60150, 0, 250
ACCEPTED, FAILED = 0, 4


def _stamps(cl, seconds, msg="ODOMETRY"):
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        out += [m.time_usec for m in cl.datagram(0.2) or [] if m.get_type() == msg]
    return out


def _diffs(s):
    return {b - a for a, b in zip(s, s[1:])}


def test_odometry_steps_round_to_physics_steps_and_cap_at_the_ekf():
    assert odometry_steps(10_000, 1000, 100.0) == 10
    assert odometry_steps(1_000, 1000, 100.0) == 10          # 1 kHz asked: the EKF's 100 Hz
    assert odometry_steps(33_333, 1000, 100.0) == 33          # PX4's ONBOARD 30 Hz
    assert odometry_steps(4_000, 1000, 250.0) == 4            # today's 250 Hz, EKF at 250 Hz
    assert odometry_steps(20_000, 1000, 100.0) == 20


def test_set_message_interval_is_answered_as_px4_answers_it():
    with serve(BASE, speed=2.0) as (srv, cl, n):
        def ack(mid, interval):
            a, _ = cl.command(511, float(mid), float(interval))
            assert a is not None
            return a.result

        assert ack(ODOMETRY, 10_000) == ACCEPTED                       # 100 Hz
        cl.datagram(0.1)
        s = _stamps(cl, 0.5)
        assert len(s) > 15 and _diffs(s) == {10_000}
        assert srv.core.n_sub == 10                                    # the period followed
        assert ack(ODOMETRY, 1_000) == ACCEPTED                        # 1 kHz: capped at 100
        cl.datagram(0.1)
        s = _stamps(cl, 0.3)
        assert len(s) > 10 and _diffs(s) == {10_000}
        assert ack(TOOL_WRENCH, 10_000) == FAILED       # the autopilot has no such stream
        assert ack(DEBUG_VECT, 100_000) == FAILED       # not on the ONBOARD link either
        assert ack(HEARTBEAT, 1_000_000) == FAILED
        assert ack(HEARTBEAT, -1) == FAILED
        assert ack(12345, 10_000) == FAILED             # an unknown id
        assert ack(ODOMETRY, -1) == ACCEPTED            # removes the stream
        cl.datagram(0.1)
        assert _stamps(cl, 0.3) == []
        assert ack(ODOMETRY, 0) == ACCEPTED             # the mode's default: 30 Hz
        cl.datagram(0.1)
        s = _stamps(cl, 0.8)
        assert len(s) > 10 and _diffs(s) == {33_000}
        # the GCS link keeps its own rates (PX4: per link) and answers alike
        assert srv.gcs.intervals[ODOMETRY] == 0
        assert srv.gcs.set_interval(ODOMETRY, 10_000) and not srv.gcs.set_interval(TOOL_WRENCH, 0)


def test_the_onboard_default_rates_measured_with_pymavlink_on_a_raw_socket():
    """pymavlink's bundled common dialect (not our client, not our dialect) on a plain socket."""
    from pymavlink.dialects.v20 import common

    n = px4.free_instance(80, 480, 7)
    srv = PlantServer(BASE, instance=n, speed=4.0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", px4.CLIENT_API_PORT + n))
    sock.settimeout(0.5)
    mav = common.MAVLink(None)
    mav.robust_parsing = True
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    seen = []
    try:
        end = time.monotonic() + 1.6                   # ~6 s of simulated time at speed 4
        while time.monotonic() < end:
            try:
                data, _ = sock.recvfrom(65535)
            except socket.timeout:
                continue
            seen += mav.parse_buffer(data) or []
    finally:
        srv.stop()
        th.join(5.0)
        srv.close()
        sock.close()
    odo = [m.time_usec for m in seen if m.get_type() == "ODOMETRY"]
    span_s = (odo[-1] - odo[0]) * 1e-6
    assert span_s > 3.0 and _diffs(odo) == {33_000}
    names = {"HEARTBEAT": 0, "SYS_STATUS": 1, "EXTENDED_SYS_STATE": 245, "HIGHRES_IMU": 105,
             "ATTITUDE_QUATERNION": 31, "LOCAL_POSITION_NED": 32, "ATTITUDE_TARGET": 83,
             "HOME_POSITION": 242, "ODOMETRY": 331, "GLOBAL_POSITION_INT": 33,
             "GPS_RAW_INT": 24, "ATTITUDE": 30, "TIMESYNC": 111, "ALTITUDE": 141,
             "VFR_HUD": 74, "SERVO_OUTPUT_RAW": 36, "ESTIMATOR_STATUS": 230,
             "BATTERY_STATUS": 147, "SYSTEM_TIME": 2, "PING": 4, "SCALED_PRESSURE": 29,
             "VIBRATION": 241, "POSITION_TARGET_LOCAL_NED": 85}
    # the local / global position and home exist once the estimate is valid (PX4 sends none
    # before): their span starts there
    from aerotool.sitl_plant.autopilot import ESTIMATE_VALID_AFTER_US
    valid_s = (odo[-1] - max(odo[0], ESTIMATE_VALID_AFTER_US)) * 1e-6
    gated = ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "HOME_POSITION", "ALTITUDE", "VFR_HUD",
             "GPS_GLOBAL_ORIGIN", "POSITION_TARGET_LOCAL_NED")
    for name, mid in names.items():
        # every stream at PX4's ONBOARD rate, also above ODOMETRY's 30 Hz (ATTITUDE 100,
        # HIGHRES_IMU / ATTITUDE_QUATERNION / GLOBAL_POSITION_INT 50): the plant ticks at 3 ms
        hz = ONBOARD_RATES_HZ[mid]
        count = sum(1 for m in seen if m.get_type() == name)
        span = valid_s if name in gated else span_s
        assert count == pytest.approx(hz * span + 1, abs=max(2.0, 0.02 * hz * span)), name
    # GPS_GLOBAL_ORIGIN: once, when the origin became valid (streams/GPS_GLOBAL_ORIGIN.hpp)
    assert sum(1 for m in seen if m.get_type() == "GPS_GLOBAL_ORIGIN") == 1
    att = [m.time_boot_ms for m in seen if m.get_type() == "ATTITUDE"]
    assert max(b - a for a, b in zip(att, att[1:])) <= 12          # 10 ms on 3 ms ticks
    # disarmed in Hold, mc_pos_control's pre-take-off setpoint (PX4 SIH on the ground: only
    # the acceleration, 100 m/s^2 down, and the yaw)
    ptl = [m for m in seen if m.get_type() == "POSITION_TARGET_LOCAL_NED"][-1]
    assert ptl.type_mask == 63 and math.isnan(ptl.x) and math.isnan(ptl.vz)
    assert (ptl.afx, ptl.afy, ptl.afz, ptl.yaw_rate) == (0.0, 0.0, 100.0, 0.0)
    # CURRENT_MODE is not in pymavlink's bundled common.xml (it arrives as UNKNOWN_436)
    assert "UNKNOWN_436" in {m.get_type() for m in seen}
    kinds = {m.get_type() for m in seen}
    assert not kinds & {"DEBUG_VECT", "UNKNOWN_60150", "BAD_DATA"}       # no force sensor here


def _sensor_socket(n):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", px4.FT_CLIENT_PORT + n))
    s.settimeout(1.0)
    return s


def _sensor_messages(sock, seconds):
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            data, addr = sock.recvfrom(65535)
        except socket.timeout:
            continue
        out += [(m, addr) for m in mav_mod.MAVLink(None).parse_buffer(data) or []]
    return out


@pytest.mark.flight
def test_the_force_sensor_is_its_own_device():
    m = BASE.replace("sensors", force_sensor_rate_hz=10.0)
    for mission, rate in ((BASE, 1e6 / 33_000), (m, 10.0)):
        with serve(mission, speed=2.0) as (srv, cl, n):
            ss = _sensor_socket(n)
            try:
                got = _sensor_messages(ss, 1.2)
            finally:
                ss.close()
            api = [x for x in _stamps(cl, 0.05, "TOOL_WRENCH")]
            assert api == []                                   # never on the autopilot's link
            assert {addr for _, addr in got} == {("127.0.0.1", px4.FT_SENSOR_PORT + n)}
            # the vehicle's system (PX4 SITL instance N: N + 1), component 158
            ids = {(x.get_srcSystem(), x.get_srcComponent()) for x, _ in got}
            assert ids == {(px4.sitl_sysid(n), 158)}
            hb = [x for x, _ in got if x.get_type() == "HEARTBEAT"]
            assert hb and all((h.type, h.autopilot) == (mav_mod.MAV_TYPE_GENERIC,
                                                         mav_mod.MAV_AUTOPILOT_INVALID) for h in hb)
            w = [x.time_usec for x, _ in got if x.get_type() == "TOOL_WRENCH"]
            span_s = (w[-1] - w[0]) * 1e-6
            assert span_s > 1.0
            assert len(w) == pytest.approx(rate * span_s, abs=2)
            assert len(hb) == pytest.approx(span_s, abs=1.5)              # 1 Hz
    off = BASE.replace("sensors", force_sensor=False)
    with serve(off) as (srv, cl, n):
        ss = _sensor_socket(n)
        try:
            assert _sensor_messages(ss, 0.5) == []
        finally:
            ss.close()
        assert srv.sensor is None


@pytest.mark.parametrize("interval_us", [10_000, 20_000], ids=["100Hz", "50Hz"])
def test_lockstep_at_the_requested_odometry_rate_wrench_first(interval_us):
    with serve(BASE, lockstep=True) as (srv, cl, n):
        ss = _sensor_socket(n)
        try:
            boot, _ = cl.until(lambda x: x.get_type() == "ODOMETRY", 2.0)
            assert boot.time_usec == 0
            ss.settimeout(0.0)
            try:                                       # the boot bundles' sensor datagrams
                while True:
                    ss.recvfrom(65535)
            except (BlockingIOError, socket.timeout):
                pass
            ss.settimeout(1.0)
            cl.pending = []
            # the offboard's request travels with its first setpoint: the first step is 1 interval
            cl.send(mav_mod.MAVLink_command_long_message(cl.sysid, 1, 511, 0, float(ODOMETRY),
                                                         float(interval_us), 0, 0, 0, 0, 0),
                    cl.setpoint(0))
            t = 0
            for k in range(30):
                msgs, odo = [], []
                while not odo:                 # (a boot resend may still be on its way)
                    msgs = cl.datagram(1.0)
                    odo = [x for x in msgs if x.get_type() == "ODOMETRY" and x.time_usec > 0]
                assert len(odo) == 1 and odo[0].time_usec == t + interval_us
                t = odo[0].time_usec
                # this period's F/T sample is already in: sent before the autopilot's bundle
                w = []
                while not w:                   # (skipping a late boot resend's, t = 0)
                    data, _ = ss.recvfrom(65535)
                    w = [x for x in mav_mod.MAVLink(None).parse_buffer(data) or []
                         if x.get_type() == "TOOL_WRENCH" and x.time_usec > 0]
                assert [x.time_usec for x in w] == [t]
                cl.send(cl.setpoint(t // 1000))
            # ODOMETRY's period is the interval asked for; the plant ticks at ATTITUDE's 10 ms
            # (PX4's ONBOARD 100 Hz, still on): at 50 Hz every other tick sends ODOMETRY and
            # waits for the answer, the one between steps on
            assert srv.odometry_us == interval_us
            assert srv.core.n_sub == 10
        finally:
            ss.close()


def test_the_period_meter_measures_and_warns_once():
    m = PeriodMeter(250.0)
    m.add(-33_000)                                         # the default rate before asking:
    assert m.add(0) is not None and m.warning() is None    # never "capped"
    m.request()
    assert m.period_s == 33_000 / 1e6
    assert m.add(10_000) == 0.01                           # capped at 100 Hz: T follows
    for k in range(2, WINDOW + 1):
        m.add(k * 10_000)
        if k < WINDOW:
            assert m.warning() is None                     # not before WINDOW differences
    assert m.warning() is None          # nor before SETTLE_US (a PX4 SITL in lockstep runs
    k = WINDOW                          # ahead of the request on its own clock)
    while m.last_t_us < SETTLE_US + WINDOW * 10_000:   # judged on WINDOW differences
        assert m.warning() is None                            # after the settling
        k += 1
        m.add(k * 10_000)
    w = m.warning()
    assert w is not None and "asked for 250 Hz" in w and "streams 100 Hz" in w
    assert m.warning() is None                             # once
    late = PeriodMeter(100.0)           # the old rate for a while after the request (and a
    late.request()                      # stall), then the rate asked for: no warning
    t = 0
    for _ in range(12):
        late.add(t)
        t += 32_000
    t += 600_000
    for _ in range(3):
        late.add(t)
        t += 32_000
    while t < 2 * SETTLE_US:
        late.add(t)
        t += 10_000
        assert late.warning() is None
    lossy = PeriodMeter(100.0)
    for t in (0, 10_000, 30_000, 40_000, 70_000):          # lost samples never lengthen T
        lossy.add(t)
    assert lossy.period_s == 0.01
    ok = PeriodMeter(100.0)
    ok.request()
    for k in range(WINDOW + 2):
        ok.add(k * 10_000)
    assert ok.warning() is None
    refused = PeriodMeter(100.0)
    refused.request()
    refused.refused = True
    for k in range(WINDOW + 2):
        refused.add(k * 33_000)
    w = refused.warning()
    assert "FAILED" in w and "30.3 Hz" in w


def test_a_capped_request_is_one_warning_and_the_controller_flies_the_rate_it_gets():
    from aerotool.inprocess import fly_in_process

    m = BASE.replace("controller", telemetry_rate_hz=250.0).replace(
        "task", phases=("takeoff", "land"))
    res = fly_in_process(m, keep=True)
    assert res.outcome == "completed"
    warn = [e for e in res.events if e[3] == "telemetry_rate"]
    assert len(warn) == 1 and "ODOMETRY" in warn[0][4] and "100 Hz" in warn[0][4]
    stamps = [round(s["t_s"] * 1e6) for s in res.status]
    assert _diffs(stamps) == {10_000}


@pytest.mark.flight
def test_offboard_without_a_force_sensor_is_one_line_hold_and_exit_1(tmp_path):
    mp = tmp_path / "nosensor.toml"
    text = BASE.text
    if "[sensors]" in text:
        text = text.replace("[sensors]", "[sensors]\nforce_sensor = false", 1)
    else:
        text += "\n[sensors]\nforce_sensor = false\n"
    mp.write_text(text)
    mission = load_mission(mp)
    n = px4.free_instance(120, 520, 7)
    srv = PlantServer(mission, instance=n, lockstep=True)
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    try:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "aerotool.cli", "offboard", str(mp),
                            "--instance", str(n), "--quiet"], capture_output=True, text=True,
                           timeout=60)
        wall = time.monotonic() - t0
        assert r.returncode == 1, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "no force sensor" in lines[0] and "HOLD" in lines[0], lines
        assert "Traceback" not in r.stderr and wall < 30
        assert srv.core.autopilot.mode == "HOLD" and srv.core.t_us == 0    # nothing flown
        assert not srv.core.autopilot.armed
    finally:
        srv.stop()
        th.join(5.0)
        srv.close()
