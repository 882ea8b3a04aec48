"""`aerotool plant --autopilot px4` against a scripted stand-in for PX4's simulator_mavlink
(tests/px4_standin.py, a TCP client speaking pymavlink): the message set and rates by time_usec,
units and frames, fields_updated, lockstep (one plant step per HIL_ACTUATOR_CONTROLS, PX4's clock
in HIL_SENSOR), motors off without commands, thrust from the commands, and a silent PX4 ending
the plant with exit 1 and one line, the log readable. No PX4 build needed."""

import math
import socket
import subprocess
import sys
import threading
import time

import pytest

from aerotool.mission import airframe as AF
from aerotool.mission.model import G_M_S2, parse_mission
from px4_standin import StandIn
from aerotool.sitl_plant.simulator import PX4Silent, SimulatorServer
from aerotool.sitl_plant.simulator import fields as FL
from aerotool.wire import px4

CLI = [sys.executable, "-m", "aerotool.cli"]
QUIET = "[simulator]\nnoise = false\n"


def _free_instance(start: int) -> int:
    for n in range(start, start + 200):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind(("127.0.0.1", px4.SIMULATOR_TCP_PORT + n))
        except OSError:
            continue
        finally:
            s.close()
        if px4.ports_free(n):
            return n
    raise RuntimeError("no free instance")


class Recorder:
    def __init__(self):
        self.records, self.events = [], []

    def record(self, topic, t_ns, msg):
        self.records.append((topic, t_ns, msg))

    def event(self, t_ns, level, name, text):
        self.events.append((t_ns, level, name, text))


class Served:
    """A SimulatorServer in a thread and a stand-in PX4 connected to it."""

    def __init__(self, text: str = QUIET, *, lockstep: bool = True, boot_sensors: int = 3,
                 standin_lockstep: bool = True, start: int = 60):
        self.mission = parse_mission(text, "test.toml")
        self.rec = Recorder()
        self.instance = _free_instance(start)
        self.server = SimulatorServer(self.mission, instance=self.instance, lockstep=lockstep,
                                      recorder=self.rec)
        self.error = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        self.px4 = StandIn(px4.SIMULATOR_TCP_PORT + self.instance, lockstep=standin_lockstep,
                           boot_sensors=boot_sensors)

    def _run(self):
        try:
            self.server.run()
        except PX4Silent as e:
            self.error = str(e)

    def close(self):
        self.server.stop()
        self.px4.close()
        self.thread.join(5)
        self.server.close()


@pytest.fixture
def served():
    made = []

    def make(*a, **k):
        s = Served(*a, **k)
        made.append(s)
        return s
    yield make
    for s in made:
        s.close()


def _hover_x(mission):
    u = AF.hover_thrust(mission.vehicle, mission.px4.THR_MDL_FAC)
    return AF.thrust_curve_inverse(u, mission.px4.THR_MDL_FAC)


def test_message_set_rates_units_and_frames_at_rest(served):
    s = served()
    s.px4.fly(lambda t: (False, (0.0,) * 4), 2_000_000)
    hs = s.px4.of_type("HIL_SENSOR")
    # PX4's clock: HIL_SENSOR time_usec advances by exactly one IMU period (250 Hz)
    ts = [m.time_usec for m in hs]
    assert ts[0] == 4000 and all(b - a == 4000 for a, b in zip(ts, ts[1:]))
    assert all(m.id == 0 for m in hs)
    # fields_updated: IMU every sample, mag and baro on every 5th (50 Hz), never diff pressure
    bits = [m.fields_updated for m in hs]
    full = FL.fields_updated(True, True)
    assert [i for i, b in enumerate(bits) if b == full] == list(range(0, len(bits), 5))
    assert all(b in (63, full) for b in bits)
    # at rest on the ground: the specific force is -g along body z (FRD), no rotation
    last = hs[-1]
    assert (last.xacc, last.yacc) == pytest.approx((0.0, 0.0), abs=1e-3)
    assert last.zacc == pytest.approx(-G_M_S2, abs=1e-3)
    assert (last.xgyro, last.ygyro, last.zgyro) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    # the mag is PX4's field at [origin] (Zurich): 0.482 gauss, inclination 63.2 deg, decl 3.4
    strength = math.sqrt(last.xmag ** 2 + last.ymag ** 2 + last.zmag ** 2)
    assert strength == pytest.approx(0.4824, abs=1e-3)
    assert math.degrees(math.atan2(last.ymag, last.xmag)) == pytest.approx(3.405, abs=0.01)
    assert math.degrees(math.asin(last.zmag / strength)) == pytest.approx(63.157, abs=0.01)
    # the baro: hPa at the vehicle's altitude (origin 488 m, the CoM a few cm above ground)
    z = s.server.phys.pos[2]
    assert last.abs_pressure == pytest.approx(FL.isa_pressure_pa(488.0 - z) / 100.0, rel=1e-6)
    assert last.pressure_alt == pytest.approx(488.0 - z, abs=0.01)
    assert last.temperature == pytest.approx(15.0 - 6.5e-3 * (488.0 - z), abs=1e-3)
    # HIL_GPS at 10 Hz, fix 3, >= 10 satellites, at the origin
    gps = s.px4.of_type("HIL_GPS")
    gt = [m.time_usec for m in gps]
    assert gt[0] == 4000 and all(b - a == 100_000 for a, b in zip(gt, gt[1:]))
    assert all(m.fix_type == 3 and m.satellites_visible >= 10 for m in gps)
    assert gps[-1].lat == 473977420 and gps[-1].lon == 85455940
    assert (gps[-1].eph, gps[-1].epv) == (90, 178)
    assert gps[-1].alt == pytest.approx((488.0 - z) * 1000, abs=1)
    # HIL_STATE_QUATERNION: PX4 asked for 5000 us: every 2nd IMU period (8000 us, 125 Hz)
    st = s.px4.of_type("HIL_STATE_QUATERNION")
    sts = [m.time_usec for m in st]
    assert all(b - a == 8000 for a, b in zip(sts, sts[1:])) and len(st) > 200
    assert st[-1].attitude_quaternion == pytest.approx([1, 0, 0, 0])
    assert any(e[2] == "state_interval" for e in s.rec.events)
    # HEARTBEAT 1 Hz
    hb = s.px4.of_type("HEARTBEAT")
    assert 2 <= len(hb) <= 3
    # the log: /truth each IMU period, the HIL traffic both ways
    topics = {r[0] for r in s.rec.records}
    assert {"/truth", "/plant/motors", "/mavlink/out/HIL_SENSOR", "/mavlink/out/HIL_GPS",
            "/mavlink/out/HIL_STATE_QUATERNION", "/mavlink/in/HIL_ACTUATOR_CONTROLS",
            "/mavlink/in/COMMAND_LONG", "/mavlink/in/HEARTBEAT"} <= topics


def test_lockstep_one_step_per_hil_actuator_controls(served):
    s = served(QUIET + "lockstep_resync_s = 60.0\nreply_timeout_s = 60.0\n")
    s.px4.fly(lambda t: (False, (0.0,) * 4), 400_000)
    srv = s.server
    # let everything in flight land, then hold the answer back: the plant must not move on
    time.sleep(0.1)
    s.px4.read(0.2)
    steps0, sent0 = srv.steps, len(s.px4.of_type("HIL_SENSOR"))
    time.sleep(0.5)
    s.px4.read(0.2)
    assert srv.steps == steps0 and len(s.px4.of_type("HIL_SENSOR")) == sent0
    last = s.px4.of_type("HIL_SENSOR")[-1]
    # one answer -> exactly one step and one HIL_SENSOR one IMU period later
    for n in range(1, 6):
        s.px4.answer(last.time_usec, False, (0.0,) * 4)
        deadline = time.monotonic() + 5
        while len(s.px4.of_type("HIL_SENSOR")) < sent0 + n and time.monotonic() < deadline:
            s.px4.read(0.2)
        hs = s.px4.of_type("HIL_SENSOR")
        assert len(hs) == sent0 + n and srv.steps == steps0 + n
        assert hs[-1].time_usec == last.time_usec + 4000
        last = hs[-1]
    assert srv.lockstep_steps + srv.counters["stale_controls"] == \
        srv.counters["hil_actuator_controls"]
    # an answer to an older HIL_SENSOR (PX4's clock behind the plant's) steps nothing
    s.px4.answer(last.time_usec - 4000, False, (0.0,) * 4)
    s.px4.read(0.3)
    assert srv.steps == steps0 + 5 and srv.counters["stale_controls"] >= 1
    assert len(s.px4.of_type("HIL_SENSOR")) == sent0 + 5
    # /truth: one record per step, 4 ms apart
    tr = [r[1] for r in s.rec.records if r[0] == "/truth"]
    assert all(b - a == 4_000_000 for a, b in zip(tr[-5:], tr[-4:]))


def test_lockstep_resync_steps_once_when_px4_skips_a_cycle(served):
    s = served(QUIET + "lockstep_resync_s = 0.2\nreply_timeout_s = 30.0\n")
    s.px4.fly(lambda t: (False, (0.0,) * 4), 400_000)
    srv = s.server
    time.sleep(0.05)
    s.px4.read(0.05)
    steps0, n0 = srv.steps, len(s.px4.of_type("HIL_SENSOR"))
    # no answer: after 0.2 s (wall) one step without it, then again after 0.2 s
    deadline = time.monotonic() + 5
    while len(s.px4.of_type("HIL_SENSOR")) < n0 + 2 and time.monotonic() < deadline:
        s.px4.read(0.05)
    hs = s.px4.of_type("HIL_SENSOR")
    # (a third resync may come while this checks, on a slow machine)
    assert len(hs) == n0 + 2 and srv.counters["lockstep_resyncs"] in (2, 3)
    assert srv.steps - steps0 in (2, 3) and hs[-1].time_usec - hs[-3].time_usec == 8000
    assert [e[2] for e in s.rec.events].count("lockstep_resync") in (2, 3)
    # the late answer to the older HIL_SENSOR is stale; the answer to the newest steps
    s.px4.answer(hs[-2].time_usec, False, (0.0,) * 4)
    s.px4.answer(hs[-1].time_usec, False, (0.0,) * 4)
    deadline = time.monotonic() + 5
    while len(s.px4.of_type("HIL_SENSOR")) < n0 + 3 and time.monotonic() < deadline:
        s.px4.read(0.05)
    assert srv.counters["stale_controls"] >= 1 and srv.lockstep_steps >= 1
    assert s.px4.of_type("HIL_SENSOR")[n0 + 2].time_usec == hs[-1].time_usec + 4000


def test_motors_off_without_commands_and_disarmed(served):
    s = served()
    # PX4 disarmed sends its outputs as zeros; here a disarmed message with full commands:
    # the plant keeps the motors off (armed comes from `mode`)
    s.px4.fly(lambda t: (False, (1.0,) * 4), 1_000_000)
    phys = s.server.phys
    assert phys.thrust_n == 0.0 and phys.landed
    assert all(r[2]["armed"] is False for r in s.rec.records if r[0] == "/plant/motors")


def test_thrust_from_controls_hover_and_climb(served):
    # the thrust model alone: no drag (with it the vertical speed decays, tests/sitl_plant/test_drag.py)
    s = served(QUIET + "[plant]\nstart = \"hover\"\nstart_position_ned_m = [0.0, 0.0, -2.0]\n"
               "[vehicle]\ndrag_n_s_m = 0.0\nangular_damping_nm_s_rad = 0.0\n")
    x = _hover_x(s.mission)
    s.px4.fly(lambda t: (True, (x,) * 4), 1_000_000)
    phys = s.server.phys
    assert phys.thrust_n == pytest.approx(s.mission.vehicle.mass_kg * G_M_S2, rel=1e-6)
    # before the first answer (the stand-in's boot: a few IMU periods) it fell freely; from
    # then on the hover command holds the vertical speed
    vz1 = phys.vel[2]
    assert 0.0 < vz1 < 0.3
    s.px4.fly(lambda t: (True, (x,) * 4), 2_000_000)
    assert phys.vel[2] == pytest.approx(vz1, abs=1e-6)
    hs = s.px4.of_type("HIL_SENSOR")[-1]
    assert hs.zacc == pytest.approx(-G_M_S2, abs=1e-3)     # thrust / m along -z body
    s.px4.fly(lambda t: (True, (x + 0.05,) * 4), 3_000_000)
    assert phys.vel[2] < vz1 - 0.5                          # climbing (NED z decreasing)
    assert s.px4.of_type("HIL_SENSOR")[-1].zacc < -G_M_S2 - 0.5


def test_a_known_tilt_in_the_mag_and_the_gps_course(served):
    h = math.sqrt(0.5)
    s = served(QUIET + "[plant]\nstart_yaw_rad = 1.5707963267948966\n")
    s.px4.fly(lambda t: (False, (0.0,) * 4), 200_000)
    m = s.px4.of_type("HIL_SENSOR")[-1]
    f = s.server.world.mag_ned_gauss
    # nose east: body x sees east, body y sees -north
    assert (m.xmag, m.ymag, m.zmag) == pytest.approx((f[1], -f[0], f[2]), abs=1e-5)
    assert s.server.phys.quat == pytest.approx([h, 0, 0, h], abs=1e-4)


def test_realtime_keeps_wall_pace_and_flies_latest_commands(served):
    s = served(lockstep=False, standin_lockstep=False)
    t0 = time.monotonic()
    s.px4.fly(lambda t: (False, (0.0,) * 4), 500_000)
    wall = time.monotonic() - t0
    assert wall > 0.4                   # 0.5 s of simulated time takes about 0.5 s of wall time
    assert s.server.lockstep_steps == 0 and s.server.steps >= 125


def _run_plant(tmp_path, mission_text: str, instance: int, standin):
    path = tmp_path / "m.toml"
    path.write_text(mission_text)
    log = tmp_path / "plant.mcap"
    proc = subprocess.Popen(CLI + ["plant", str(path), "--autopilot", "px4", "--instance",
                                   str(instance), "--log", str(log), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        if standin is not None:
            standin(px4.SIMULATOR_TCP_PORT + instance)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, err, log


def _events(log):
    from aerotool.runlog.log import read_log

    return [m.message for m in read_log(log, topics=["/events"])]


@pytest.mark.flight
def test_silent_px4_ends_the_plant_exit_1_one_line_log_readable(tmp_path):
    n = _free_instance(90)

    def standin(port):
        p = StandIn(port)
        p.fly(lambda t: (False, (0.0,) * 4), 200_000)     # answers, then falls silent
        time.sleep(3.0)
        p.close()

    code, err, log = _run_plant(tmp_path, QUIET + "reply_timeout_s = 0.5\n", n, standin)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "did not answer HIL_SENSOR" in lines[0] and "0.5 s (wall, lockstep)" in lines[0]
    ev = _events(log)
    assert any(e["name"] == "px4_silent" for e in ev)
    assert any(e["name"] == "px4_connected" for e in ev)


def test_px4_that_never_connects_is_exit_1_one_line(tmp_path):
    n = _free_instance(120)
    code, err, log = _run_plant(tmp_path, QUIET + "connect_timeout_s = 0.3\n", n, None)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "did not connect to TCP" in lines[0] and "0.3 s" in lines[0]
    assert any(e["name"] == "px4_silent" for e in _events(log))


def test_px4_closing_the_connection_is_exit_1_one_line(tmp_path):
    n = _free_instance(150)

    def standin(port):
        p = StandIn(port)
        p.fly(lambda t: (False, (0.0,) * 4), 100_000)
        p.close()

    code, err, log = _run_plant(tmp_path, QUIET, n, standin)
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "PX4 closed the simulator connection" in lines[0], err


def test_px4_that_connects_but_never_answers_is_exit_1(tmp_path):
    n = _free_instance(180)

    def standin(port):
        p = StandIn(port, boot_sensors=10**9)          # reads, never answers
        try:
            p.fly(lambda t: (False, (0.0,) * 4), 10**12, timeout_s=5.0)
        except (TimeoutError, ConnectionError, OSError):
            pass
        p.close()

    code, err, _ = _run_plant(tmp_path, QUIET + "connect_timeout_s = 0.5\n", n, standin)
    assert code == 1
    assert "sent no HIL_ACTUATOR_CONTROLS within 0.5 s" in err.strip().splitlines()[0]


def test_taken_simulator_port_is_exit_75(tmp_path):
    n = _free_instance(210)
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", px4.SIMULATOR_TCP_PORT + n))
    s.listen(1)
    try:
        r = subprocess.run(CLI + ["plant", "--autopilot", "px4", "--instance", str(n), "--quiet"],
                           capture_output=True, text=True, timeout=120)
    finally:
        s.close()
    assert r.returncode == px4.EXIT_PORTS_BUSY
    assert len(r.stderr.strip().splitlines()) == 1 and "cannot listen on TCP" in r.stderr


def test_accel_carries_the_tool_contact_force(served):
    # hovering with the tool tip 2 mm into the wall (x = 1 m, normal -x; tip 0.35 m ahead)
    s = served(QUIET + "[plant]\nstart = \"hover\"\nstart_position_ned_m = [0.652, 0.0, -2.0]\n")
    x = _hover_x(s.mission)
    s.px4.fly(lambda t: (True, (x,) * 4), 40_000)
    hs = {m.time_usec: m for m in s.px4.of_type("HIL_SENSOR")}
    truth = {r[1] // 1000: r[2] for r in s.rec.records if r[0] == "/truth"}
    mass = s.mission.vehicle.mass_kg
    checked, strongest = 0, 0.0
    for t, m in hs.items():
        tr = truth.get(t)
        if tr is None:                # the last one: sent before its /truth was recorded
            continue
        q = tr["quaternion_wxyz"]
        fx = tr["contact_force_ned_n"][0] + tr["body_contact_force_ned_n"][0]
        if fx != 0.0 and abs(q[0]) > 0.9999:               # still level: body x = north
            assert fx < 0.0                                # the wall pushes the tool back
            assert m.xacc == pytest.approx(fx / mass, abs=0.02)
            checked += 1
            strongest = min(strongest, fx)
    assert checked >= 2 and strongest < -3.0


@pytest.mark.flight
def test_garbage_from_px4_is_counted_not_fatal(served):
    import random

    s = served()
    rnd = random.Random(4)
    x = (0.0,) * 4

    def controls(t):
        s.px4.sock.sendall(bytes(rnd.randrange(256) for _ in range(40)))   # noise on the link
        return False, x
    s.px4.fly(controls, 400_000)
    srv = s.server
    assert srv.counters["garbage"] > 0
    assert s.error is None and srv.steps >= 100
    hs = s.px4.of_type("HIL_SENSOR")
    assert all(b.time_usec - a.time_usec == 4000 for a, b in zip(hs, hs[1:]))


def test_sigterm_while_waiting_for_px4_is_exit_0_log_kept(tmp_path):
    import signal

    n = _free_instance(240)
    log = tmp_path / "plant.mcap"
    proc = subprocess.Popen(CLI + ["plant", "--autopilot", "px4", "--instance", str(n), "--log",
                                   str(log), "--quiet"], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        listening = False
        while time.monotonic() < deadline and not listening and proc.poll() is None:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                s.bind(("127.0.0.1", px4.SIMULATOR_TCP_PORT + n))
            except OSError:
                listening = True                  # the plant holds its simulator port
            finally:
                s.close()
            if not listening:
                time.sleep(0.05)
        assert listening
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0 and err.strip() == ""
    from aerotool.runlog.log import read_log

    assert any(m.topic == "/plant/counters" for m in read_log(log))
