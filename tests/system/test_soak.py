"""benchmarks/soak.py: its analysis on synthetic stamps with known answers, the soak mission it
writes, the plant's --timing hook, and a 6 s smoke run of the real thing (two processes, real
time)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from paper_loop import paper_loop, paper_loop_text
from aerotool.mission.model import default_mission_path, load_mission, parse_mission
from aerotool.wire import px4

REPO = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("soak", REPO / "benchmarks" / "soak.py")
soak = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(soak)

MS = 1_000_000           # ns
T_NS = 4 * MS            # the control period at 250 Hz
T0 = 10_000 * MS         # an arbitrary monotonic origin


def _stamps(n_steps=1000, late_ns=100_000):
    """n steps, each `late_ns` after its deadline, 0.2 ms long (0.15 ms CPU); no link traffic."""
    deadline = T0 + (np.arange(n_steps, dtype=np.int64) + 1) * T_NS
    start = deadline + late_ns
    return {"period_us": 4000, "speed": 1.0, "step_deadline_ns": deadline,
            "step_start_ns": start, "step_end_ns": start + 200_000,
            "step_cpu_ns": np.full(n_steps, 150_000, dtype=np.int64),
            "between_cpu_ns": np.full(n_steps, 50_000, dtype=np.int64)}


def _with_link(t, answer_delay_ns=500_000, lost=(), slow=None, unknown_ms=None, first=0):
    """One ODOMETRY bundle per step (sent 0.1 ms into the step, stamped t_{k+1}), answered
    `answer_delay_ns` after the send; `lost` steps unanswered, `slow` = (step, delay), bundles of
    steps before `first` unanswered (the offboard not up yet), plus a HEARTBEAT-only datagram."""
    start = t["step_start_ns"]
    n = start.size
    sent = start + 100_000
    odo_us = (np.arange(n, dtype=np.int64) + 1) * 4000
    arr, ms = [], []
    for k in range(first, n):
        if k in lost:
            continue
        delay = slow[1] if slow is not None and k == slow[0] else answer_delay_ns
        arr.append(sent[k] + delay)
        ms.append(odo_us[k] // 1000)
    if unknown_ms is not None:
        arr.append(arr[-1] + 1000)
        ms.append(unknown_ms)
    order = np.argsort(arr, kind="stable")
    t = dict(t)
    t["bundle_wall_ns"] = np.concatenate((sent, [sent[-1] + 50_000]))
    t["bundle_t_us"] = np.concatenate((odo_us, [odo_us[-1]]))
    t["bundle_odometry_us"] = np.concatenate((odo_us, [-1]))
    t["setpoint_arrival_ns"] = np.asarray(arr, dtype=np.int64)[order]
    t["setpoint_time_boot_ms"] = np.asarray(ms, dtype=np.int64)[order]
    return t


def test_one_late_step_is_a_missed_deadline_and_its_cause_is_found():
    t = _stamps()
    start, end, cpu = t["step_start_ns"], t["step_end_ns"], t["step_cpu_ns"]
    # step 499 runs 5 ms of wall (0.15 ms CPU: preempted) -> step 500 begins 5 ms late
    end[499] = start[499] + 5 * MS
    start[500] = t["step_deadline_ns"][500] + 5 * MS
    end[500] = start[500] + 200_000
    # step 700 wakes 1.5 ms late on its own (late, but less than a period)
    start[700] = t["step_deadline_ns"][700] + 1_500_000
    end[700] = start[700] + 200_000
    r = soak.analyze(t)
    assert r["steps"] == 1000 and r["period_ms"] == 4.0
    assert r["missed_deadlines"] == 1 and r["missed_deadlines_1ms"] == 2
    assert r["step_lateness_ms"] == pytest.approx({"p50": 0.1, "p99": 0.1, "max": 5.0})
    assert r["late_catching_up"] == 1 and r["late_os"] == 1 and r["late_loop_work"] == 0
    assert r["steps_preempted_1ms"] == 1
    assert r["step_wall_ms"]["max"] == pytest.approx(5.0)
    assert r["step_cpu_ms"] == pytest.approx({"p50": 0.15, "p99": 0.15, "max": 0.15})
    assert r["wall_duration_s"] == pytest.approx(999 * 0.004)
    assert r["realtime_factor"] == pytest.approx(1.0)
    # no link traffic: counts 0, percentiles None
    assert r["setpoints"] == 0 and r["answered_bundles"] == 0 and r["unanswered_bundles"] == 0
    assert r["round_trip_ms"] == {"p50": None, "p99": None, "max": None}
    assert r["realtime_overruns"] == 0 and cpu.size == 1000
    # the same lateness of step 700 with 1.2 ms of the loop's CPU before it: the loop's own work
    t["between_cpu_ns"][700] = 1_200_000
    r = soak.analyze(t)
    assert r["late_catching_up"] == 1 and r["late_loop_work"] == 1 and r["late_os"] == 0
    assert r["between_steps_cpu_ms"]["max"] == pytest.approx(1.2)


def test_constant_4_ms_setpoints_with_one_12_ms_gap():
    iv = np.full(999, T_NS, dtype=np.int64)
    iv[500] = 12 * MS
    arrivals = T0 + np.concatenate(([0], np.cumsum(iv)))
    t = dict(_stamps(), setpoint_arrival_ns=arrivals,
             setpoint_time_boot_ms=np.arange(1000, dtype=np.int64) * 4)
    r = soak.analyze(t)
    assert r["setpoints"] == 1000
    assert r["setpoint_interval_ms"] == pytest.approx({"p50": 4.0, "p99": 4.0, "max": 12.0})
    assert r["setpoint_jitter_ms"] == pytest.approx({"p50": 0.0, "p99": 0.0, "max": 8.0})


def test_round_trip_lost_and_late_setpoints():
    # offboard up from step 10; the answer to step 200 is lost; the one to step 600 takes 4.5 ms
    # (after step 601 began at +4 ms: late); one setpoint answers no bundle
    t = _with_link(_stamps(late_ns=0), lost={200}, slow=(600, 4_500_000), unknown_ms=123_457,
                   first=10)
    r = soak.analyze(t)
    assert r["bundles_in_window"] == 990          # steps 10..999
    assert r["answered_bundles"] == 989
    assert r["unanswered_bundles"] == 1
    assert r["late_setpoints"] == 1
    assert r["setpoints_unmatched"] == 1
    assert r["setpoints"] == 990
    assert r["round_trip_ms"] == pytest.approx({"p50": 0.5, "p99": 0.5, "max": 4.5})


def test_reanchors_count_overruns_and_skipped_periods():
    t = dict(_stamps(), reanchor_wall_ns=np.array([T0 + 2000 * MS]),
             reanchor_k=np.array([500]), reanchor_lag_ns=np.array([300 * MS]),
             realtime_overruns=np.asarray(1))
    r = soak.analyze(t)
    assert r["realtime_overruns"] == 1 and r["periods_skipped"] == 75
    assert r["reanchor_lag_ms"]["max"] == pytest.approx(300.0)
    assert "realtime overruns" in soak.format_report(r)


def test_soak_mission_stretches_the_force_phase_or_ends_on_the_time_limit():
    base = paper_loop_text(default_mission_path().read_text())
    text, expect = soak.soak_mission_text(base, 600.0)
    m = parse_mission(text)
    assert expect == "completed"
    assert m.task.force_duration_s == pytest.approx(600.0 - soak.NON_FORCE_S)
    assert m.run.max_duration_s == pytest.approx(600.0 + soak.RUN_GUARD_S)
    assert m.meta.name == "wall-soak"
    # everything else is the default mission's
    b = parse_mission(base)
    assert m.controller == b.controller and m.surface == b.surface and m.vehicle == b.vehicle
    text, expect = soak.soak_mission_text(base, 6.0)
    m = parse_mission(text)
    assert expect == "time limit" and m.task.force_duration_s == b.task.force_duration_s
    assert m.run.max_duration_s == pytest.approx(4.0)


def test_set_key_replaces_inserts_or_appends():
    text = "[a]\nx = 1  # note\n\n[b]\ny = 2\n"
    assert soak._set_key(text, "a", "x", "5") == "[a]\nx = 5\n\n[b]\ny = 2\n"
    assert soak._set_key(text, "b", "z", "3") == "[a]\nx = 1  # note\n\n[b]\nz = 3\ny = 2\n"
    assert soak._set_key(text, "c", "w", "4").endswith("y = 2\n\n[c]\nw = 4\n")
    assert soak._set_key("[a]\nx = 1\n[b]\nx = 2\n", "b", "x", "9") == "[a]\nx = 1\n[b]\nx = 9\n"


def test_plant_timing_hook_records_steps_and_bundles(tmp_path):
    from aerotool.mission.model import load_mission
    from aerotool.sitl_plant.endpoint import PlantServer

    srv = PlantServer(paper_loop(load_mission(default_mission_path())),
                      instance=px4.free_instance(140, 540, 13), speed=20.0, timing=True)
    try:
        srv.run(max_steps=40)
    finally:
        srv.close()
    path = tmp_path / "timing"            # no .npz suffix: written under the name as given
    srv.timing.write(str(path), period_us=srv.period_us, speed=srv.speed,
                     realtime_overruns=srv.counters["realtime_overruns"])
    with np.load(path) as z:
        t = {k: z[k] for k in z.files}
    assert t["step_start_ns"].size == t["step_deadline_ns"].size == 40
    assert t["step_end_ns"].size == t["step_cpu_ns"].size == t["between_cpu_ns"].size == 40
    assert np.all(t["step_cpu_ns"] > 0) and np.all(t["between_cpu_ns"] >= 0)
    assert np.all(t["step_start_ns"] >= t["step_deadline_ns"])
    # PX4's ONBOARD set: ODOMETRY 30 Hz (33 ms) beside ATTITUDE 100 Hz: the plant ticks at the
    # largest divisor of 33 ms no longer than 10 ms, 3 ms, and ODOMETRY goes every 11th tick
    per = srv.period_us
    assert per == 3_000
    assert np.all(np.diff(t["step_deadline_ns"]) == pytest.approx(per * 1000 / 20, abs=2))
    odo = t["bundle_odometry_us"][t["bundle_odometry_us"] >= 0]
    assert list(odo) == [0, 33_000, 66_000, 99_000]   # the boot bundle, then every 11th tick
    assert t["setpoint_arrival_ns"].size == 0
    r = soak.analyze(t)
    assert r["steps"] == 40 and r["period_ms"] == pytest.approx(3 / 20)


def test_plant_timing_off_records_nothing():
    from aerotool.mission.model import load_mission
    from aerotool.sitl_plant.endpoint import PlantServer

    srv = PlantServer(paper_loop(load_mission(default_mission_path())),
                      instance=px4.free_instance(140, 540, 13), speed=20.0)
    try:
        srv.run(max_steps=5)
    finally:
        srv.close()
    assert srv.timing is None
    assert "_on_setpoint_values" not in vars(srv)     # the plain method, not the timed one


def test_plant_timing_to_an_unwritable_place_is_one_line_exit_2(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "aerotool.cli", "plant", "--timing",
                        str(tmp_path / "missing" / "t.npz")], capture_output=True, text=True,
                       timeout=30, cwd=REPO, env=env)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--timing" in lines[0] and "Traceback" not in r.stderr


@pytest.mark.flight
def test_soak_smoke_6_s_real_time(tmp_path):
    out = tmp_path / "soak.json"
    n = px4.free_instance(140, 540, 13)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "soak.py"), "--minutes", "0.1",
                        "--json", str(out), "--instance", str(n)], capture_output=True,
                       text=True, timeout=60, cwd=REPO, env=env)
    assert p.returncode == 0, p.stderr
    assert "missed deadlines" in p.stdout and "round trip" in p.stdout
    r = json.loads(out.read_text())
    assert 480 <= r["steps"] <= 720                   # 6 s at 100 Hz, +- 20 %
    assert 4.8 <= r["wall_duration_s"] <= 7.2
    assert r["realtime_factor"] == pytest.approx(1.0, abs=0.05)
    assert r["expected_outcome"] == "time limit" and r["outcome"]
    assert "time limit" in r["outcome"] and r["offboard_exit"] == 1
    assert not r["plant_exited_early"] and r["plant_exit"] == 0
    assert r["setpoints"] >= 0.7 * r["steps"]         # the offboard answered nearly every bundle
    assert r["answered_bundles"] >= 0.7 * r["steps"]
    assert r["unanswered_bundles"] <= 0.01 * r["bundles_in_window"]
    assert r["setpoint_interval_ms"]["p50"] == pytest.approx(10.0, abs=0.5)    # 100 Hz
    assert 0.0 <= r["step_lateness_ms"]["p50"] < 10.0
    assert 0.0 < r["round_trip_ms"]["p50"] < 10.0
    assert r["plant_cpu_s"] > 0 and r["offboard_cpu_s"] > 0
