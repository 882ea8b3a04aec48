"""`aerotool fly` under interruption, and lockstep determinism through real processes."""

import pytest
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from polling import wait_for
from aerotool.runlog.log import read_log

CLI = [sys.executable, "-m", "aerotool.cli"]




@pytest.mark.flight
def test_ctrl_c_stops_both_processes_and_leaves_a_readable_log(tmp_path):
    log = tmp_path / "cut.mcap"
    proc = subprocess.Popen(CLI + ["fly", "--log", str(log), "--quiet"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = tmp_path / ".cut.parts" / "plant.mcap"
    # interrupt once the plant's log part holds a few seconds of flight (flushed every 1 s)
    wait_for(lambda: part.exists() and part.stat().st_size > 300_000, 120, "the run to progress")
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert log.exists() and not (tmp_path / ".cut.parts").exists()
    r = read_log(log)
    topics = {m.topic for m in r}
    assert {"/truth", "/offboard/status", "/events"} <= topics
    s = json.loads(subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True,
                                  text=True, timeout=120).stdout)
    assert s["duration_s"] > 2.0 and not s["completed"]


@pytest.mark.flight
def test_two_lockstep_runs_with_the_same_seed_give_identical_truth(tmp_path):
    mission = tmp_path / "short.toml"
    mission.write_text('[mission]\nname = "short"\n[task]\nforce_duration_s = 2.0\n'
                       'phases = ["takeoff", "goto", "approach", "force", "retreat"]\n')

    def fly(k):
        log = tmp_path / f"run{k}.mcap"
        r = subprocess.run(CLI + ["fly", str(mission), "--log", str(log), "--quiet", "--seed", "5"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        return [(m.t_ns, m.message) for m in read_log(log, topics=["/truth"])]
    # the two runs side by side (lockstep: the same /truth whatever the load; half the time)
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(2) as pool:
        truths = list(pool.map(fly, range(2)))
    assert len(truths[0]) > 2000
    assert truths[0] == truths[1]


@pytest.mark.flight
def test_offboard_killed_under_fly_the_failsafe_flies_and_one_line_says_so(tmp_path):
    """SIGKILL to the offboard in the force phase: `aerotool fly` lets the plant fly its
    offboard-loss failsafe (retreat, Hold) into the log, then says in one line what happened."""
    log = tmp_path / "killed.mcap"
    proc = subprocess.Popen(CLI + ["fly", "--log", str(log), "--quiet"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = tmp_path / ".killed.parts" / "offboard.mcap"

    def in_force_phase():          # the offboard's growing part shows 2 s of the force phase
        if not part.exists() or part.stat().st_size == 0:
            return False
        ts = [m.t_ns for m in read_log(part, topics=["/offboard/status"])
              if m.message["phase"] == "force"]
        return bool(ts) and ts[-1] - ts[0] > 2e9
    wait_for(in_force_phase, 120, "the force phase")
    children = (Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split())
    offboard = [int(c) for c in children        # argv: python -m aerotool.cli offboard ...
                if Path(f"/proc/{c}/cmdline").read_bytes().split(b"\0")[3:4] == [b"offboard"]]
    assert len(offboard) == 1
    os.kill(offboard[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "the offboard was killed by SIGKILL" in lines[0]
    assert "failsafe" in lines[0] and "offboard lost" in lines[0]
    ev = [(m.t_ns, m.message["name"], m.message["message"])
          for m in read_log(log, topics=["/events"])]
    t_fs = next(t for t, n, x in ev if n == "failsafe" and "offboard lost" in x)
    assert any(n == "failsafe" and "retreating" in x for _, n, x in ev)   # it was in contact
    t_end = max(m.t_ns for m in read_log(log, topics=["/truth"]))
    assert t_end - t_fs > 3e9                         # the log goes on after the failsafe
    assert not any(n in ("collision", "hard_landing") for _, n, _ in ev)


@pytest.mark.flight
def test_sigterm_is_the_outcome_interrupted_sigterm_not_mode_lost(tmp_path):
    """issue 22: the stop lands the vehicle (OFFBOARD -> Land); the run's outcome is the signal."""
    log = tmp_path / "term.mcap"
    proc = subprocess.Popen(CLI + ["fly", "--log", str(log), "--quiet"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    part = tmp_path / ".term.parts" / "plant.mcap"
    wait_for(lambda: part.exists() and part.stat().st_size > 300_000, 120, "the run to progress")
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    s = json.loads(subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True,
                                  text=True, timeout=120).stdout)
    assert s["outcome"] == "interrupted (SIGTERM)", s["outcome"]
    assert "mode lost" not in out
