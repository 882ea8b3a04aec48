"""Hard edges (issue 14): no orphan, no hang, sane command lines, log paths and mission values.

Each case of the report is reproduced here and shows the right behaviour now. Processes are
checked gone through /proc (a zombie counts as gone: it runs nothing); waits poll with a deadline
(tests/polling.py), never a blind sleep. Missions are short (a few simulated seconds).
"""

import ast
import io
import math
import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

from polling import wait_for
from aerotool.wire import px4
from aerotool.runlog.log import read_log

CLI = [sys.executable, "-m", "aerotool.cli"]
ROOT = Path(__file__).resolve().parents[2]
SHORT = ('[mission]\nname = "short"\n[task]\nforce_duration_s = 1.0\n'
         'phases = ["takeoff", "goto", "approach", "force", "retreat"]\n')


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in
                Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except FileNotFoundError:
        return []


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _start_fly(tmp_path, *extra, mission_text=SHORT, name="run"):
    mission = tmp_path / "m.toml"
    mission.write_text(mission_text)
    log = tmp_path / f"{name}.mcap"
    proc = subprocess.Popen(CLI + ["fly", str(mission), "--log", str(log), "--quiet", *extra],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    part = tmp_path / f".{name}.parts" / "plant.mcap"
    return proc, log, part


# ------------------------------------------------------------------ signals, orphans
@pytest.mark.flight
@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_fly_stops_both_children_on_sigterm_and_sighup_and_writes_the_log(tmp_path, signum, code):
    """Reported: SIGTERM to fly left the plant and the offboard running, the part growing."""
    proc, log, part = _start_fly(tmp_path)
    try:
        wait_for(lambda: len(_children(proc.pid)) == 2 and part.exists()
                 and part.stat().st_size > 100_000, 120, "the run to be under way")
        kids = _children(proc.pid)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    assert "Traceback" not in err and "interrupted" in err
    assert not any(_alive(k) for k in kids)
    assert log.exists() and not (tmp_path / ".run.parts").exists()
    r = read_log(log)
    assert not r.truncated and {"/truth", "/events"} <= {m.topic for m in r}


@pytest.mark.flight
def test_children_die_with_fly_even_on_sigkill_and_keep_their_log_parts(tmp_path):
    """SIGKILL to fly: no handler runs in fly, yet both children end (PR_SET_PDEATHSIG, and
    the getppid watch) and close their log parts: nothing already written is lost."""
    proc, log, part = _start_fly(tmp_path)
    kids = []
    try:
        wait_for(lambda: len(_children(proc.pid)) == 2 and part.exists()
                 and part.stat().st_size > 100_000, 120, "the run to be under way")
        kids = _children(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        wait_for(lambda: not any(_alive(k) for k in kids), 15, "the children to end")
    finally:
        if proc.poll() is None:
            proc.kill()
        for k in kids:
            if _alive(k):
                os.kill(k, signal.SIGKILL)
    plant = read_log(part)
    assert not plant.truncated                 # closed, not cut short
    assert max(m.t_ns for m in read_log(part, topics=["/truth"])) > 1e9
    assert not read_log(tmp_path / ".run.parts" / "offboard.mcap").truncated


def test_the_children_watch_their_parent_without_prctl_too(tmp_path):
    """wire.lifeline.watch_parent alone (no PDEATHSIG): a child whose parent is gone is told."""
    code = ("import os, sys, threading; from aerotool.wire.lifeline import watch_parent; "
            "e = threading.Event(); watch_parent(e.set); "
            "print('ready', flush=True); sys.exit(0 if e.wait(20) else 3)")
    # a middle process starts the child with AEROTOOL_PARENT_PID = its own pid, then exits
    middle = ("import os, subprocess, sys; env = dict(os.environ, AEROTOOL_PARENT_PID="
              "str(os.getpid())); p = subprocess.Popen([sys.executable, '-c', sys.argv[1]], "
              "env=env, stdout=subprocess.PIPE, text=True); "
              "print(p.pid, flush=True); assert p.stdout.readline() == 'ready\\n'")
    r = subprocess.run([sys.executable, "-c", middle, code], capture_output=True, text=True,
                       timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    child = int(r.stdout.split()[0])
    wait_for(lambda: not _alive(child), 15, "the orphan to notice and exit")


# ------------------------------------------------------------------ watchdogs
def test_plant_watchdog_pure_check():
    from aerotool.sitl_plant import watchdog as w

    limit = 5_000_000
    assert w.check(1_000_000, (1.0, 2.0, -3.0), (5.0, 0.0, 0.0), (1.0, 0.0, 0.0), limit) is None
    name, text = w.check(1_000_000, (0.0, 0.0, 0.0), (w.MAX_SPEED_M_S * 1.01, 0.0, 0.0),
                         (0.0, 0.0, 0.0), limit)
    assert name == "watchdog" and "diverged" in text and "|vel|" in text and "t = 1.000" in text
    assert "|omega|" in w.check(0, (0, 0, 0), (0, 0, 0), (0, 0, 2 * w.MAX_RATE_RAD_S), limit)[1]
    assert "|pos|" in w.check(0, (0, 0, -2 * w.MAX_POSITION_M), (0, 0, 0), (0, 0, 0), limit)[1]
    assert "diverged" in w.check(0, (math.nan, 0, 0), (0, 0, 0), (0, 0, 0), limit)[1]
    assert "diverged" in w.check(0, (0, 0, 0), (0, math.inf, 0), (0, 0, 0), limit)[1]
    assert w.check(limit, (0, 0, 0), (0, 0, 0), (0, 0, 0), limit) is None
    assert "run limit" in w.check(limit + 1, (0, 0, 0), (0, 0, 0), (0, 0, 0), limit)[1]

    from aerotool.mission.model import parse_mission
    m = parse_mission("[run]\nmax_duration_s = 30.0\n")
    assert w.run_limit_us(m) == int((30.0 + w.RUN_LIMIT_TAIL_S) * 1e6)


@pytest.mark.flight
def test_a_diverging_mission_stops_within_seconds_with_one_line(tmp_path):
    """Reported: mass_kg = 1e-9 diverged (|v| 1.5e6 m/s at 1.9 s), the offboard went silent,
    the plant ran on and fly waited forever. Now the plant's divergence check stops the run.
    (mass_kg = 1e-9 is refused by the feasibility pass now, tests/mission/test_feasibility.py; an
    inertia of 1e-7 kg m^2 passes it and diverges at t = 1 s.)"""
    text = SHORT + "[vehicle]\ninertia_kg_m2 = [1e-7, 1e-7, 1e-7]\n"
    proc, log, _ = _start_fly(tmp_path, mission_text=text)
    try:
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    line = _one_line(err)
    assert "watchdog" in line and "diverged" in line
    ev = [(m.t_ns, m.message["name"]) for m in read_log(log, topics=["/events"])]
    t_wd = next(t for t, n in ev if n == "watchdog")
    assert t_wd < 5e9                                        # a few simulated seconds
    assert max(m.t_ns for m in read_log(log, topics=["/truth"])) <= t_wd


def test_the_plant_alone_stops_at_its_own_run_limit(tmp_path):
    """No offboard at all: the plant's simulated-time limit ([run] + tail) ends it (exit 1)."""
    from aerotool.mission.model import parse_mission
    from aerotool.sitl_plant.watchdog import RUN_LIMIT_TAIL_S
    from aerotool.wire import px4

    mission = tmp_path / "m.toml"
    mission.write_text("[run]\nmax_duration_s = 0.5\n")
    n = px4.free_instance(401, 900, 7)
    speed = 40.0
    r = subprocess.run(CLI + ["plant", str(mission), "--instance", str(n), "--speed", str(speed),
                              "--log", str(tmp_path / "p.mcap"), "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert "run limit" in _one_line(r.stderr)
    t_end = max(m.t_ns for m in read_log(tmp_path / "p.mcap", topics=["/truth"])) * 1e-9
    # within one control period (alone, the plant streams PX4's ONBOARD ODOMETRY: 33 ms)
    assert 0.5 + RUN_LIMIT_TAIL_S < t_end < 0.5 + RUN_LIMIT_TAIL_S + 0.034


@pytest.mark.flight
def test_the_offboard_aborts_when_telemetry_stays_invalid():
    """A HEARTBEAT keeps the link alive but every ODOMETRY is garbage (non-finite): the offboard
    says so in one line and exits 1 instead of going silent forever."""
    from aerotool.offboard.client import TELEMETRY_INVALID_S
    from aerotool.wire import dialect, px4

    n = px4.free_instance(21, 40)     # < 40: the offboard announces itself on port + 40
    off = subprocess.Popen(CLI + ["offboard", "--instance", str(n), "--quiet"],
                           stderr=subprocess.PIPE, text=True)
    m = dialect.module()
    mav = m.MAVLink(None, srcSystem=px4.PLANT_SYSID, srcComponent=px4.PLANT_COMPID)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", px4.PLANT_API_PORT + n))
    sock.settimeout(60)
    t_us, first_sent = 0, None
    try:
        sock.recvfrom(65535)      # the offboard's start-up HEARTBEAT: it is listening now
        deadline = time.monotonic() + 60
        while off.poll() is None and time.monotonic() < deadline:
            t_us += 4000
            hb = m.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
            odo = m.MAVLink_odometry_message(t_us, 1, 12, math.nan, 0.0, -1.0,
                                             [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                             [math.nan] * 21, [math.nan] * 21, 0, 8, 100)
            sock.sendto(hb.pack(mav) + odo.pack(mav), ("127.0.0.1", px4.CLIENT_API_PORT + n))
            first_sent = first_sent or time.monotonic()
            time.sleep(0.02)      # pacing of the fake autopilot's stream, not a wait
        _, err = off.communicate(timeout=30)
        waited = time.monotonic() - first_sent
    finally:
        sock.close()
        if off.poll() is None:
            off.kill()
    assert off.returncode == 1
    assert "telemetry invalid" in _one_line(err)
    assert TELEMETRY_INVALID_S <= waited < TELEMETRY_INVALID_S + 3


@pytest.mark.flight
def test_fly_has_a_wall_clock_watchdog_and_leaves_no_process(tmp_path):
    """A run that would go on (a 30 s mission in real time) is stopped by fly's own limit."""
    proc, log, part = _start_fly(tmp_path, "--realtime", "--timeout", "4",
                                 mission_text='[mission]\nname = "long"\n')
    kids = []
    try:
        wait_for(lambda: len(_children(proc.pid)) == 2, 60, "both children")
        kids = _children(proc.pid)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    line = _one_line(err)
    assert "watchdog" in line and "4 s" in line
    assert kids and not any(_alive(k) for k in kids)
    assert log.exists() and not read_log(log).truncated


def test_fly_watchdog_is_derived_from_the_run_limit_and_lockstep_timeout():
    from aerotool.fly import WATCHDOG_SLACK_S, WATCHDOG_STARTUP_S, watchdog_s
    from aerotool.mission.model import parse_mission
    from aerotool.sitl_plant.watchdog import RUN_LIMIT_TAIL_S

    m = parse_mission("[run]\nmax_duration_s = 20.0\n[plant]\nlockstep_timeout_s = 2.0\n")
    base = watchdog_s(m)
    assert base > 20.0 + RUN_LIMIT_TAIL_S + 2.0 + WATCHDOG_STARTUP_S
    assert base < 20.0 + RUN_LIMIT_TAIL_S + 2.0 + WATCHDOG_STARTUP_S + WATCHDOG_SLACK_S + 10.0
    assert watchdog_s(m, speed=2.0) < base                 # faster real time: sooner
    assert watchdog_s(m.replace("run", max_duration_s=40.0)) == pytest.approx(base + 20.0)


# ------------------------------------------------------------------ command lines
def _cli(argv):
    from aerotool.cli import main

    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("argv", [
    ["analyze", "--tool", "-0.2,0,-0.3", "--json"],
    ["analyze", "--tool", "0.35,0,-0.3", "--simulate", "-0.1,0,0,-1e-2", "--duration", "0.1",
     "--json"],
])
def test_negative_numbers_work_in_vector_options(argv):
    """Reported: `--tool -0.2,0,-0.3` was refused by argparse (only --tool=-0.2,... worked)."""
    import json

    code, out, err = _cli(argv)
    assert code == 0, err
    assert json.loads(out)


def test_a_negative_scalar_is_still_checked_by_its_command():
    code, out, err = _cli(["fly", "--speed", "-2", "--log", "/nonexistent/x.mcap"])
    assert code == 2 and "--speed" in _one_line(err)


@pytest.mark.parametrize("case", ["directory", "unwritable", "missing parent", "parent is a file"])
def test_fly_log_problems_are_found_before_flying(tmp_path, case):
    """Reported: `--log EXISTING_DIR` flew the whole mission, then a traceback, and left
    `.EXISTING_DIR.parts/`; an unwritable --log: a traceback."""
    (tmp_path / "m.toml").write_text(SHORT)
    (tmp_path / "a_file").write_text("")
    target = {"directory": tmp_path / "existing", "unwritable": Path("/sys/aerotool.mcap"),
              "missing parent": tmp_path / "no" / "such" / "x.mcap",
              "parent is a file": tmp_path / "a_file" / "x.mcap"}[case]
    if case == "directory":
        target.mkdir()
    before = set(tmp_path.iterdir())
    t0 = time.monotonic()
    r = subprocess.run(CLI + ["fly", str(tmp_path / "m.toml"), "--log", str(target), "--quiet"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    line = _one_line(r.stderr)
    assert "--log" in line and str(target) in line
    assert set(tmp_path.iterdir()) == before                  # no .parts, no log, no logs/
    assert time.monotonic() - t0 < 30                         # nothing was flown


# ------------------------------------------------------------------ mission values
@pytest.mark.parametrize("text, key", [
    ('[mission]\nname = "../escaped"\n', "name"),
    ('[mission]\nname = "sub/dir"\n', "name"),
    ('[mission]\nname = ".."\n', "name"),
    ('[mission]\ndescription = "' + "x" * 5000 + '"\n', "description"),
    ("[surface]\npoint_ned_m = [1e308, 0.0, 0.0]\n", "point_ned_m"),
    ("[task]\ntrajectory = \"waypoints\"\ntrajectory_waypoints_q = [[1e308, 0.0]]\n",
     "trajectory_waypoints_q"),
    ("[vehicle]\nmass_kg = 1e300\n", "mass_kg"),
    ("[sensors]\nseed = 100000000000000000000\n", "seed"),
])
def test_fly_refuses_insane_mission_values_with_one_line_naming_the_key(tmp_path, text, key):
    """Reported: a name of "../escaped" wrote the log outside logs/; a 60 MB description was
    accepted; a point at 1e308 made the offboard die with an OverflowError traceback."""
    (tmp_path / "m.toml").write_text(text)
    r = subprocess.run(CLI + ["fly", "m.toml", "--quiet"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2
    line = _one_line(r.stderr)
    assert key in line and "m.toml" in line and "expected" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.toml"]     # nothing written


def test_a_huge_mission_file_is_refused_before_it_is_parsed(tmp_path):
    from aerotool.mission.model import MAX_MISSION_FILE_BYTES

    p = tmp_path / "big.toml"
    p.write_text('[mission]\ndescription = "' + "x" * (MAX_MISSION_FILE_BYTES + 10) + '"\n')
    code, out, err = _cli(["check", str(p)])
    assert code == 2 and "bytes" in _one_line(err)


def test_each_side_has_its_own_usage_error_mapped_to_exit_2(tmp_path):
    from aerotool.offboard.errors import UsageError as OffboardUsageError
    from aerotool.sitl_plant.errors import UsageError as PlantUsageError

    assert PlantUsageError is not OffboardUsageError
    code, out, err = _cli(["plant", "--speed", "-1"])
    assert code == 2 and "--speed" in _one_line(err)
    code, out, err = _cli(["offboard", "--log", str(tmp_path / "no" / "x.mcap"), "--quiet"])
    assert code == 2 and "--log" in _one_line(err)
    code, out, err = _cli(["offboard", "--connect", "nonsense", "--quiet"])
    assert code == 2 and "--connect" in _one_line(err)


# ------------------------------------------------------------------ parallel runs, taken ports
def _hold_ports(n: int):
    """Bind instance n's plant API port as another plant would (the socket is the holder)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", px4.PLANT_API_PORT + n))
    return s


def test_a_plant_on_taken_ports_says_so_and_exits_ports_busy(tmp_path):
    n = px4.free_instance(140, 540, 17)
    holder = _hold_ports(n)
    try:
        r = subprocess.run(CLI + ["plant", "--instance", str(n), "--quiet"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=120)
    finally:
        holder.close()
    assert r.returncode == px4.EXIT_PORTS_BUSY, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot bind UDP" in lines[0] and "Traceback" not in r.stderr


@pytest.mark.flight
def test_fly_relaunches_on_another_instance_when_its_ports_are_taken(tmp_path, monkeypatch,
                                                                      capsys):
    """Parallel runs (a sweep, parallel tests) can pick the same free instance between the check
    and the bind: the run must not fail for it. fly sees the child's EXIT_PORTS_BUSY and starts
    both again on the next free instance."""
    from aerotool import fly
    from aerotool.cli import main

    taken = next(k for k in range(1, fly.MAX_INSTANCE) if px4.ports_free(k))
    holder = _hold_ports(taken)
    real = fly.pick_instance
    picks = []

    def racy_pick(start=None):        # the first pick lands on the taken instance, as in a race
        n = taken if not picks else real(start)
        picks.append(n)
        return n

    monkeypatch.setattr(fly, "pick_instance", racy_pick)
    text = (ROOT / "mission" / "wall.toml").read_text().replace(
        'phases = ["takeoff", "goto", "approach", "force", "retreat", "land"]',
        'phases = ["takeoff", "land"]')
    mission = tmp_path / "short.toml"
    mission.write_text(text)
    log = tmp_path / "run.mcap"
    try:
        code = main(["fly", str(mission), "--log", str(log), "--quiet"])
    finally:
        holder.close()
    err = capsys.readouterr().err
    assert code == 0, err
    assert len(picks) == 2 and picks[0] == taken and picks[1] != taken
    r = read_log(log)
    assert not r.truncated and "/truth" in {m.topic for m in r}
