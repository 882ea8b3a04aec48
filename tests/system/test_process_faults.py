"""Process crashes through real processes and UDP (issue: faults).

- The offboard killed with SIGKILL in the middle of the force phase: the plant leaves OFFBOARD
  within COM_OF_LOSS_T (1.0 s simulated; the lockstep wall-clock fallback included), the failsafe
  takes the tool out of contact (retreat along the surface normal, then Hold) instead of pushing
  on, and the logs are readable up to the kill.
- The plant killed: the offboard says so within 3 s and exits non-zero with one line.
"""

import pytest
import signal
import subprocess
import sys
import time

from aerotool.mission.model import default_mission_path
from polling import wait_for
from aerotool.wire import px4
from aerotool.runlog.log import read_log

CLI = [sys.executable, "-m", "aerotool.cli"]
WALL = str(default_mission_path())
"""The offboard's default mission; `aerotool plant` without one flies PX4 SITL's open field."""




def _phase_reached(part, phase: str, extra_s: float):
    """True once the offboard's (growing) log part shows `phase` for at least extra_s."""
    def check():
        if not part.exists() or part.stat().st_size == 0:   # created, header not written yet
            return False
        t0 = None
        for m in read_log(part, topics=["/offboard/status"]):
            if m.message["phase"] == phase:
                t0 = m.t_ns if t0 is None else t0
                if m.t_ns - t0 >= extra_s * 1e9:
                    return True
        return False
    return check


def _events(path):
    return [(m.t_ns * 1e-9, m.message["name"], m.message["message"])
            for m in read_log(path, topics=["/events"])]


@pytest.mark.flight
def test_offboard_killed_in_contact_plant_fails_safe_and_retreats(tmp_path):
    inst = str(px4.free_instance(7, 400, 11))   # free ports: other runs may share the machine
    plant_log, off_log = tmp_path / "plant.mcap", tmp_path / "offboard.mcap"
    plant = subprocess.Popen(CLI + ["plant", WALL, "--lockstep", "--instance", inst, "--log",
                                    str(plant_log), "--quiet"], stderr=subprocess.PIPE, text=True)
    off = subprocess.Popen(CLI + ["offboard", "--instance", inst, "--log", str(off_log),
                                  "--quiet"], stderr=subprocess.PIPE, text=True)
    try:
        wait_for(_phase_reached(off_log, "force", 2.5), 120, "the force phase")
        off.send_signal(signal.SIGKILL)
        off.wait(timeout=10)
        # the plant: lockstep fallback (1 s wall), then the offboard-loss failsafe (1 s simulated),
        # then a 1 s retreat; wait until its log shows the failsafe and 3 s of flight after it
        def failsafe_and_after():
            if not plant_log.exists() or plant_log.stat().st_size == 0:
                return False
            ev = _events(plant_log)
            t_f = [t for t, name, _ in ev if name == "failsafe"]
            if not t_f:
                return False
            last = 0.0
            for m in read_log(plant_log, topics=["/truth"]):
                last = m.message["t_s"]
            return last > t_f[0] + 8.0
        wait_for(failsafe_and_after, 120, "the failsafe and 8 s after it")
    finally:
        plant.send_signal(signal.SIGTERM)
        plant.wait(timeout=20)
        if off.poll() is None:
            off.kill()
    assert plant.returncode == 0

    # what the offboard logged is readable up to the kill (its last chunk at most ~1 s old)
    status = [m.message for m in read_log(off_log, topics=["/offboard/status"])]
    assert status and status[-1]["phase"] == "force"
    t_kill = status[-1]["t_s"]

    ev = _events(plant_log)
    names = [name for _, name, _ in ev]
    assert "failsafe" in names
    t_fail = next(t for t, name, _ in ev if name == "failsafe")
    last_sp = max(m.t_ns * 1e-9 for m in read_log(plant_log, topics=["/mavlink/in/SET_ATTITUDE_TARGET"]))
    assert t_kill - 1.0 <= last_sp <= t_fail
    # COM_OF_LOSS_T: the failsafe comes 1.0 s (simulated) after the last setpoint, not later
    assert 0.95 <= t_fail - last_sp <= 1.0 + 0.02
    assert any(name == "lockstep" or "lockstep" in text for _, name, text in ev)

    truth = [m.message for m in read_log(plant_log, topics=["/truth"])]
    # In the 1 s between the last setpoint and the failsafe the plant keeps flying the last
    # setpoint, as PX4 does; then Hold (with a retreat along the normal if the tip is still near
    # the surface) takes the tool away from the wall and keeps it away, without a collision.
    at_fail = [t for t in truth if t["t_s"] <= t_fail]
    near = at_fail[-1]["h_m"] < 0.05
    assert any("retreat" in text for _, name, text in ev if name == "failsafe") == near
    # (under PX4's position gains the vehicle, released from leaning into the wall, drifts
    # back and may touch it once more within ~0.7 s while the retreat pulls it away)
    after = [t for t in truth if t["t_s"] >= t_fail + 1.0]
    assert after and not any(t["in_contact"] for t in after)
    # the 1 s retreat (0.3 m) less the drift back in Hold keeps the tool off the wall: measured
    # 0.043 .. 0.097 m at worst with SIH's drag, depending on where in the push the offboard
    # dies (> 0.1 m without drag); the vehicle released from leaning 22 deg into the wall swings
    # back before Hold settles
    assert min(t["h_m"] for t in truth if t["t_s"] >= t_fail + 1.5) > 0.02
    assert not any(t["collision"] for t in truth)
    settled = [t for t in truth if t["t_s"] >= t_fail + 7.0]
    assert settled and max(sum(v * v for v in t["velocity_ned_m_s"]) ** 0.5 for t in settled) < 0.5
    modes = [m.message["custom_mode"] for m in read_log(plant_log, topics=["/mavlink/out/HEARTBEAT"])
             if m.t_ns * 1e-9 > t_fail + 2.0]
    assert modes and all(c == 0x03040000 for c in modes)   # AUTO.LOITER (Hold)


@pytest.mark.flight
def test_plant_killed_offboard_reports_within_3_s(tmp_path):
    inst = str(px4.free_instance(8, 400, 11))
    off_log = tmp_path / "offboard.mcap"
    plant = subprocess.Popen(CLI + ["plant", WALL, "--lockstep", "--instance", inst, "--quiet"],
                             stderr=subprocess.DEVNULL)
    off = subprocess.Popen(CLI + ["offboard", "--instance", inst, "--log", str(off_log), "--quiet"],
                           stderr=subprocess.PIPE, text=True)
    try:
        wait_for(_phase_reached(off_log, "takeoff", 1.0), 120, "the take-off")
        plant.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        _, err = off.communicate(timeout=30)
        waited = time.monotonic() - t_kill
    finally:
        if plant.poll() is None:
            plant.kill()
        if off.poll() is None:
            off.kill()
    assert off.returncode == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "autopilot lost" in lines[0] and "Traceback" not in err
    assert 2.5 <= waited <= 4.5                          # 3 s without HEARTBEAT, then exit
    ev = _events(off_log)
    assert any(name == "outcome" and "autopilot lost" in text for _, name, text in ev)
