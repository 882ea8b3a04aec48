"""The in-process path against the two-process run (docs/ARCHITECTURE.md "The pure cores can also be
wired directly"): `aerotool fly` (two OS processes, MAVLink over UDP, lockstep) and
`fly_in_process` give the same /truth, bit for bit, and the same controller status, over a perfect
link and over a faulty one ([link]: loss, latency, jitter, duplicates, reordering); and the fused
compiled loop gives the plain-Python reference's numbers."""

from __future__ import annotations

import subprocess
import sys

import orjson
import pytest

from aerotool.inprocess import fly_in_process
from aerotool.mission.model import default_mission_path, load_mission
from aerotool.runlog.log import read_log

CLI = [sys.executable, "-m", "aerotool.cli"]


@pytest.fixture(scope="module")
def wall():
    return load_mission(default_mission_path())


@pytest.fixture(scope="module")
def two_process(tmp_path_factory):
    d = tmp_path_factory.mktemp("equiv")
    log = d / "wall.mcap"
    r = subprocess.run(CLI + ["fly", "--log", str(log), "--quiet"], cwd=d, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return log


@pytest.mark.flight
def test_fly_and_fly_in_process_give_the_same_truth_and_status(wall, two_process):
    truth2 = {m.t_ns // 1000: m.message for m in read_log(two_process, topics=["/truth"])}
    status2 = {m.t_ns // 1000: m.message
               for m in read_log(two_process, topics=["/offboard/status"])}
    res = fly_in_process(wall)
    assert res.outcome == "completed"
    truth1 = {round(t["t_s"] * 1e6): t for t in res.truth}
    status1 = {round(s["t_s"] * 1e6): s for s in res.status}
    # the plant logs /truth after each step (t_1 .. t_end + T), the in-process run before each
    # (t_0 .. t_end): they share every step but the first and the last
    common = sorted(set(truth1) & set(truth2))
    assert len(common) == len(truth1) - 1 == len(truth2) - 1 > 3000     # 34 s at 100 Hz
    assert [truth1[t] for t in common] == [truth2[t] for t in common]
    # the controller answered the same samples with the same numbers (JSON: NaN as null)
    assert set(status1) == set(status2)
    assert all(orjson.loads(orjson.dumps(status1[t])) == status2[t] for t in status1)
    # the same controller events at the same times
    ev2 = [(m.t_ns // 1000, m.message["name"], m.message["message"])
           for m in read_log(two_process, topics=["/events"]) if m.message["file"] == "offboard"]
    ev1 = [(round(t * 1e6), name, text) for t, src, _l, name, text in res.events
           if src == "offboard"]
    assert ev1 == [e for e in ev2 if e[1] != "outcome"]


ALL_FAULTS = ("\n[link]\nloss_fraction = 0.1\nlatency_s = 0.01\njitter_s = 0.01\n"
              "duplicate_fraction = 0.05\nreorder_fraction = 0.05\nseed = 11\n")


@pytest.mark.flight
def test_a_faulty_link_gives_the_same_truth_status_and_events_in_process(tmp_path):
    """Every fault kind on the default mission (PX4's rate loop: setpoints act inside the
    period, TIMESYNC measures the latency, the predictor compensates it): the in-process run
    (aerotool.inprocess.linkloop over wire.faults.LinkShell) is the wire run, bit for bit."""
    text = default_mission_path().read_text().replace("force_duration_s = 12.0",
                                                      "force_duration_s = 3.0")
    path = tmp_path / "faulty.toml"
    path.write_text(text + ALL_FAULTS)
    log = tmp_path / "faulty.mcap"
    r = subprocess.run(CLI + ["fly", str(path), "--log", str(log), "--quiet"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    truth2 = {m.t_ns // 1000: m.message for m in read_log(log, topics=["/truth"])}
    status2 = [(m.t_ns // 1000, m.message) for m in read_log(log, topics=["/offboard/status"])]
    c = [m.message for m in read_log(log, topics=["/plant/counters"])][-1]
    for kind in ("lost", "duplicated", "reordered"):            # every fault really acted
        assert c[f"link_up_{kind}"] > 10 and c[f"link_down_{kind}"] > 10, c
    res = fly_in_process(load_mission(path))
    assert res.outcome == "completed" and res.stats["fused_steps"] == 0
    truth1 = {round(t["t_s"] * 1e6): t for t in res.truth}
    common = sorted(set(truth1) & set(truth2))
    # every step but t_0 (the wire's plant logs after each step, and flies on while the
    # offboard stops at its outcome)
    assert len(common) == len(truth1) - 1 > 2000 and len(truth2) >= len(common)
    assert [truth1[t] for t in common] == [truth2[t] for t in common]
    # the samples answered (fewer than the steps: lost and late ones), with the same numbers;
    # the controller ran ahead of them (the latency it measured, compensated)
    assert 0.7 * len(common) < len(res.status) == len(status2) < 0.95 * len(common)
    assert [orjson.loads(orjson.dumps(s)) for s in res.status] == [s for _t, s in status2]
    assert sorted(round(s["t_s"] * 1e6) - t for t, s in status2)[len(status2) // 2] > 10_000
    ev2 = [(m.t_ns // 1000, m.message["file"], m.message["name"], m.message["message"])
           for m in read_log(log, topics=["/events"]) if m.message["name"] != "outcome"]
    ev1 = [(round(t * 1e6), "offboard" if src == "offboard" else "plant", name, text)
           for t, src, _l, name, text in res.events]
    t_end = round(res.t_end_s * 1e6)     # (the wire's plant flies on after the offboard ends)
    assert ev1 == [e for e in ev2 if e[1] == "offboard" or e[0] <= t_end]


@pytest.mark.parametrize("changes", [
    {"task": {"force_duration_s": 3.0}},
    {"plant": {"rate_controller": "pid"}, "task": {"force_duration_s": 3.0}},
    {"sensors": {"force_delay_s": 0.03, "position_noise_m": 0.002, "attitude_noise_rad": 0.002},
     "task": {"force_duration_s": 3.0}},
    {"controller": {"force_ramp_time_s": 0.0, "internal_damping_1_s": 0.0}},
], ids=["wall", "pid", "delay-noise", "escape"])
def test_fused_loop_gives_the_reference_numbers(wall, changes):
    m = wall
    for section, kw in changes.items():
        m = m.replace(section, **kw)
    ref = fly_in_process(m, accel=False)
    fast = fly_in_process(m, accel=True)
    assert fast.stats["fused_steps"] > 0.7 * fast.stats["steps"]
    assert (fast.outcome, fast.t_end_s, fast.events) == (ref.outcome, ref.t_end_s, ref.events)
    assert fast.truth == ref.truth
    assert len(fast.status) == len(ref.status)
    assert all(orjson.dumps(a) == orjson.dumps(b) for a, b in zip(fast.status, ref.status))


def test_keep_false_and_a_recorder_change_nothing(wall, tmp_path):
    from aerotool.runlog.log import LogWriter

    m = wall.replace("task", force_duration_s=2.0)
    a = fly_in_process(m)
    b = fly_in_process(m, keep=False)
    assert (b.outcome, b.t_end_s, b.events) == (a.outcome, a.t_end_s, a.events)
    assert b.truth == [] and b.status == []
    with LogWriter(tmp_path / "ip.mcap") as w:
        c = fly_in_process(m, recorder=w, keep=False)
    assert c.t_end_s == a.t_end_s
    logged = [m_.message for m_ in read_log(tmp_path / "ip.mcap", topics=["/truth"])]
    assert logged == a.truth
