"""`aerotool fly --autopilot px4`: bad input and a failing PX4 in CI (no PX4 there: fake build
folders whose bin/px4 is tests/px4_stub.py, a test double that is clearly not PX4), and the real
flight when AEROTOOL_PX4 names the user's px4_sitl_default build (skipped otherwise)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aerotool import px4sitl
from aerotool.runlog.log import read_log

CLI = [sys.executable, "-m", "aerotool.cli"]
ROOT = Path(__file__).resolve().parents[2]
STUB = Path(__file__).resolve().parents[1] / "px4_stub.py"
PX4_DIR = os.environ.get("AEROTOOL_PX4")


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k != "AEROTOOL_PX4"}
    env.update(extra)
    return env


def _fly(args, tmp_path, timeout=180, **env):
    return subprocess.run(CLI + ["fly", "--quiet", "--autopilot", "px4", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=timeout, env=_env(**env))


def _fake_build(tmp_path: Path, mode: str | None) -> Path:
    """A folder shaped like a px4_sitl_default build: bin/px4 runs the stub in `mode` (None: no
    bin/px4 at all), etc/init.d-posix/rcS exists (empty)."""
    b = tmp_path / "fake_px4_build"
    (b / "etc" / "init.d-posix").mkdir(parents=True)
    (b / "etc" / "init.d-posix" / "rcS").write_text("# not PX4: a test folder\n")
    (b / "bin").mkdir()
    if mode is not None:
        exe = b / "bin" / "px4"
        exe.write_text(f"#!/bin/sh\nexec {sys.executable} {STUB} {mode} \"$@\"\n")
        exe.chmod(0o755)
    return b


def _one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_no_px4_build_named_is_one_line_exit_2(tmp_path):
    r = _fly([], tmp_path)
    assert r.returncode == 2
    assert "--px4 DIR or AEROTOOL_PX4" in _one_line(r.stderr)


def test_a_px4_folder_that_is_not_a_build_is_one_line_exit_2(tmp_path):
    r = _fly(["--px4", str(tmp_path / "nowhere")], tmp_path)
    assert r.returncode == 2 and "not a folder" in _one_line(r.stderr)
    b = _fake_build(tmp_path, None)
    r = _fly(["--px4", str(b)], tmp_path)
    assert r.returncode == 2 and "no executable bin/px4" in _one_line(r.stderr)
    r = _fly([], tmp_path, AEROTOOL_PX4=str(b))          # the variable is named in the line
    assert r.returncode == 2 and _one_line(r.stderr).startswith("aerotool fly: AEROTOOL_PX4")


def test_px4_options_without_autopilot_px4_are_refused(tmp_path):
    r = subprocess.run(CLI + ["fly", "--quiet", "--px4", str(tmp_path)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60, env=_env())
    assert r.returncode == 2 and "only with --autopilot px4" in _one_line(r.stderr)


def test_px4_that_exits_at_start_is_exit_2_nothing_left_and_the_log_readable(tmp_path):
    b = _fake_build(tmp_path, "exit")
    log = tmp_path / "run.mcap"
    r = _fly(["--px4", str(b), "--log", str(log)], tmp_path)
    assert r.returncode == 2, r.stderr
    assert "exited with code 3 while starting" in r.stderr and "Traceback" not in r.stderr
    px4_dir = tmp_path / "run.px4"
    assert _gone(int((px4_dir / "stub.pid").read_text()))
    assert "px4 stub: exiting with 3" in (px4_dir / "console.log").read_text()
    assert log.exists()
    list(read_log(log))                                # readable (PX4 never connected)


@pytest.mark.flight
def test_px4_that_never_answers_is_exit_2_within_the_stated_time(tmp_path):
    b = _fake_build(tmp_path, "hang")
    log = tmp_path / "run.mcap"
    t0 = time.monotonic()
    r = _fly(["--px4", str(b), "--log", str(log), "--px4-timeout", "3"], tmp_path)
    took = time.monotonic() - t0
    assert r.returncode == 2, r.stderr
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("aerotool fly:")][0]
    assert "sent no HEARTBEAT on UDP" in line and "within 3 s" in line
    assert took < 60
    assert _gone(int((tmp_path / "run.px4" / "stub.pid").read_text()))   # stopped by fly
    assert log.exists()
    list(read_log(log, topics=["/truth"]))                                # readable


@pytest.mark.flight
def test_px4_crashing_mid_flight_stops_everything_exit_1_log_kept(tmp_path):
    b = _fake_build(tmp_path, "crash")
    log = tmp_path / "run.mcap"
    r = _fly(["--px4", str(b), "--log", str(log), "--px4-timeout", "30"], tmp_path,
             AEROTOOL_STUB_CRASH_S="4")
    assert r.returncode == 1, r.stderr
    assert "PX4 exited with code 139 in flight" in r.stderr and "Traceback" not in r.stderr
    assert _gone(int((tmp_path / "run.px4" / "stub.pid").read_text()))
    assert log.exists()
    topics = {rec.topic for rec in read_log(log)}
    assert "/truth" in topics                       # the plant's part is in the run's log


def test_the_px4_parameters_come_from_the_mission():
    from aerotool.mission.model import load_mission

    m = load_mission(ROOT / "mission" / "wall.toml")
    p = px4sitl.px4_params(m)
    assert p["CA_ROTOR_COUNT"] == 4 and p["PWM_MAIN_FUNC1"] == 101
    assert p["MC_ROLLRATE_P"] == m.px4.MC_ROLLRATE_P
    assert p["COM_OBL_RC_ACT"] == 5                # [plant] failsafe_action = "hold"
    assert p["IMU_GYRO_RATEMAX"] >= m.simulator.imu_rate_hz
    assert p["EKF2_EV_CTRL"] == 11 and p["EKF2_GPS_CTRL"] == 0     # mocap on in wall.toml
    env = px4sitl.px4_env(m, environ={"PX4_PARAM_FOO": "1", "PATH": "/bin"})
    assert env["PX4_SYS_AUTOSTART"] == "10016" and "PX4_PARAM_FOO" not in env
    assert env["PX4_PARAM_THR_MDL_FAC"] == repr(m.px4.THR_MDL_FAC)


def test_px4_gets_its_working_folder_absolute_from_a_relative_log(tmp_path, monkeypatch):
    """fly --log logs/x.mcap gives PX4 the folder logs/x.px4; PX4 runs in it, so a relative -w
    would name logs/x.px4/logs/x.px4 (real PX4 exited 255: "Error creating directory")."""
    from aerotool.mission.model import load_mission

    build = _fake_build(tmp_path, "exit")
    monkeypatch.chdir(tmp_path)
    p = px4sitl.start(build, Path("logs") / "x.px4", 5,
                      load_mission(ROOT / "mission" / "wall.toml"))
    assert p.wait(timeout=60) == 3                  # the stub's own exit, not a missing folder
    assert (tmp_path / "logs" / "x.px4" / "stub.pid").exists()
    assert p.args[p.args.index("-w") + 1] == str(tmp_path / "logs" / "x.px4")


@pytest.mark.skipif(not PX4_DIR, reason="AEROTOOL_PX4 is not set (the folder of a "
                                          "px4_sitl_default build with bin/px4 and etc/)")
def test_real_px4_flies_the_default_mission(tmp_path):
    log = tmp_path / "wall.mcap"
    r = _fly(["--px4", PX4_DIR, "--log", str(log)], tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert px4sitl.ulogs(tmp_path / "wall.px4"), "no ULog kept"
    from aerotool.review import load_summary

    s = load_summary(log)
    assert s["completed"]
    # issue 20's bars through real PX4 (8 runs since the estimate-tilt fix: 2.06-2.81 mm,
    # 0.72-0.84 %; docs/px4.md)
    assert s["tangential"]["rms_error_m"] <= 0.005, s["tangential"]
    assert s["force"]["truth_rms_error_pct"] <= 2.0, s["force"]
    est = list(read_log(log, topics=["/offboard/estimate"]))
    assert est, "no PX4 estimate in the log"


@pytest.mark.skipif(not PX4_DIR, reason="AEROTOOL_PX4 is not set (the folder of a "
                                          "px4_sitl_default build with bin/px4 and etc/)")
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_real_px4_a_signal_stops_all_three_and_is_the_outcome(tmp_path, signum):
    log = tmp_path / "wall.mcap"
    p = subprocess.Popen(CLI + ["fly", "--quiet", "--autopilot", "px4", "--px4", PX4_DIR,
                                "--log", str(log)], cwd=tmp_path, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=_env())
    console = tmp_path / "wall.px4" / "console.log"
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:         # PX4 armed by the offboard: in flight
        if console.exists() and "Armed by external command" in console.read_text():
            break
        time.sleep(0.2)
    else:
        p.kill()
        pytest.fail("PX4 never armed")
    p.send_signal(signum)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + signum, err
    assert "PX4 Exiting" in console.read_text()
    assert log.exists() and px4sitl.ulogs(tmp_path / "wall.px4")
    from aerotool.review import load_summary

    assert load_summary(log)["outcome"] == f"interrupted ({signal.Signals(signum).name})"


def test_an_instance_above_9_is_refused_and_leaves_nothing(tmp_path):
    b = _fake_build(tmp_path, "exit")
    log = tmp_path / "run.mcap"
    r = _fly(["--px4", str(b), "--instance", "12", "--log", str(log)], tmp_path)
    assert r.returncode == 2 and "expected 1..9" in _one_line(r.stderr)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fake_px4_build"]


def test_a_px4_failure_before_any_log_part_still_leaves_a_readable_log(tmp_path):
    # PX4 died before the plant opened its part: fly writes the run's log itself
    from aerotool import fly

    out, parts_dir = tmp_path / "run.mcap", tmp_path / "run.parts"
    rc = fly._finish_px4_failure("PX4 exited with code 3 while starting", 2, out, parts_dir,
                                 (parts_dir / "plant.mcap", parts_dir / "offboard.mcap"),
                                 tmp_path / "run.px4")
    assert rc == 2
    events = [m for m in read_log(out) if m.topic == "/events"]
    assert [e.message["name"] for e in events] == ["px4_failed"]
    assert "exited with code 3" in events[0].message["message"]
    assert not parts_dir.exists()
