"""aerotool sweep (issue 15): the sweep file, the points, the runs and their rows, the table,
resuming, the rows of runs that fail, Ctrl-C, and the same sweep through a real Dask cluster
(a scheduler and two worker processes on loopback, one of them killed mid-sweep)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest

from aerotool.cli import main
from aerotool.sweep import sweep as run_sweep
from aerotool.sweep import table
from aerotool.sweep.pool import LocalPool
from aerotool.sweep.runner import run_task
from aerotool.sweep.spec import SweepError, load_sweep
from polling import wait_for

ROOT = Path(__file__).resolve().parents[2]
SMALL = """
base = "wall.toml"
seeds = [1, 2]
[axes]
"controller.force_desired_n" = [4.0, 6.0]
"tool.tip_offset_frd_m.0" = { from = 0.3, to = 0.4, steps = 2 }
[set]
"task.force_duration_s" = 2.0
"""
RESULT_COLS = ("outcome", "reason", "force_rms_pct", "true_force_rms_pct", "tangential_rms_mm",
               "max_tilt_deg", "max_nu_rad_s", "max_rate_rad_s", "sat_roll_share",
               "sat_pitch_share", "sat_yaw_share", "sat_thrust_share", "t_end_s")


def _args(path, out, **kw):
    a = dict(sweep=str(path), dir=None, out=str(out), workers=2, scheduler=None, wire=False,
             keep_logs=False, retry_errors=False, time_limit=None, quiet=True, plots=None,
             metric=None)
    a.update(kw)
    return SimpleNamespace(**a)


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _by_id(rows):
    return {r["run_id"]: {k: r[k] for k in ("seed", "point", *RESULT_COLS)} for r in rows}


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The small sweep flown locally on 2 workers: (sweep file, out dir, rows)."""
    d = tmp_path_factory.mktemp("sweep")
    path = _write(d, SMALL)
    assert run_sweep(_args(path, d / "out")) == 0
    rows, definition, version, cols = table.read(d / "out" / table.RESULTS)
    return path, d / "out", rows, definition, version, cols


# ---------------------------------------------------------------------------------------------
# the sweep file

def test_grid_points_vector_components_and_resolved_missions(tmp_path):
    from aerotool.mission.model import parse_mission

    p = _write(tmp_path, SMALL)
    sw = load_sweep(p)
    assert sw.keys == ("controller.force_desired_n", "tool.tip_offset_frd_m.0")
    pts = sw.points()
    assert pts == [{"controller.force_desired_n": 4.0, "tool.tip_offset_frd_m.0": 0.3},
                   {"controller.force_desired_n": 4.0, "tool.tip_offset_frd_m.0": 0.4},
                   {"controller.force_desired_n": 6.0, "tool.tip_offset_frd_m.0": 0.3},
                   {"controller.force_desired_n": 6.0, "tool.tip_offset_frd_m.0": 0.4}]
    tasks = sw.tasks()
    assert [(t.index, t.seed) for t in tasks] == [(i, s) for i in range(4) for s in (1, 2)]
    assert len({t.run_id for t in tasks}) == 8
    m = parse_mission(tasks[3].mission_text)
    assert m.tool.tip_offset_frd_m == (0.4, 0.0, -0.3)        # d2, d3 from wall.toml
    assert m.controller.force_desired_n == 4.0
    assert m.task.force_duration_s == 2.0                      # [set]
    assert m.vehicle.max_thrust_n == 36.0                      # the rest of the base
    # the run id is the resolved mission's: the same values written differently, same id
    p2 = _write(tmp_path, "# the same sweep\n" + SMALL.replace("4.0, 6.0", "4, 6.0")
                .replace("= 2.0\n", "= 2.00\n"), "s2.toml")
    assert [t.run_id for t in load_sweep(p2).tasks()] == [t.run_id for t in tasks]
    p3 = _write(tmp_path, SMALL.replace("= 2.0\n", "= 2.5\n"), "s3.toml")
    assert not {t.run_id for t in load_sweep(p3).tasks()} & {t.run_id for t in tasks}
    assert [t.run_id for t in load_sweep(p).tasks("wire")] != [t.run_id for t in tasks]


CASES = """
base = "wall.toml"
runs = "cases"
seeds = [1]
[axes]
"plant.rate_controller" = ["px4", "paper"]
[[cases]]
name = "wall"
[[cases]]
name = "slippery"
"surface.friction_coefficient" = 0.5
[[cases]]
name = "heavy, hovering"
"vehicle.mass_kg" = 2.0
"px4.MPC_THR_HOVER" = 0.55
"""


def test_cases_are_named_changes_crossed_with_the_axes(tmp_path):
    """runs = "cases" (issue 22's envelope suite): each case's keys, the rest the base's; the
    table's columns are the case, every key a case sets and the axes; check's verdict per run."""
    from aerotool.mission.model import parse_mission

    sw = load_sweep(_write(tmp_path, CASES))
    assert sw.keys == ("case", "surface.friction_coefficient", "vehicle.mass_kg",
                       "px4.MPC_THR_HOVER", "plant.rate_controller")
    pts = sw.points()
    assert [(p["case"], p["plant.rate_controller"]) for p in pts] == [
        (c, rc) for c in ("wall", "slippery", "heavy, hovering") for rc in ("px4", "paper")]
    assert pts[0]["surface.friction_coefficient"] is None            # left at the base's
    tasks = sw.tasks()
    ms = [parse_mission(t.mission_text) for t in tasks]
    assert ms[0].surface.friction_coefficient == 0.2 and ms[2].surface.friction_coefficient == 0.5
    assert ms[4].vehicle.mass_kg == 2.0 and ms[4].px4.MPC_THR_HOVER == 0.55
    assert ms[1].plant.rate_controller == "paper"
    assert tasks[0].feasibility == "ok"
    # mu 0.5 through PX4's loop: the held heading is beyond the rotors' yaw and following the
    # contact force swings it 53 deg: refused with the numbers (mission.feasibility); the same
    # case through the paper loop is a warning
    assert tasks[2].feasibility.startswith("impossible: ") and "the rotors give at most" in \
        tasks[2].feasibility
    assert tasks[3].feasibility.startswith("risky: ")
    for bad, word in (('[[cases]]\n"surface.friction_coefficient" = 0.1\n', "unique non-empty name"),
                      ('[[cases]]\nname = "x"\n"surface.bogus" = 1\n', "no key 'bogus'"),
                      ('[[cases]]\nname = "y"\n"plant.rate_controller" = "pid"\n',
                       "also set by a case")):
        with pytest.raises(SweepError, match=word):
            load_sweep(_write(tmp_path, CASES + bad, "bad.toml"))


def test_the_envelope_table_counts_ok_but_not_passed_and_paper_but_not_px4():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "envelope", Path(__file__).resolve().parents[2] / "benchmarks" / "envelope.py")
    env = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(env)
    good = {"outcome": "completed", "true_force_rms_pct": 1.0, "tangential_rms_mm": 3.0}
    bad_tan = dict(good, tangential_rms_mm=6.0)
    aborted = {"outcome": "aborted", "reason": "aborted: x"}
    entries = [("a", "px4", "ok", good), ("a", "paper", "ok", good),
               ("b", "px4", "ok", bad_tan), ("b", "paper", "risky: k: t", good),
               ("c", "px4", "impossible: k: t", aborted), ("c", "paper", "ok", good)]
    ok_np, paper_np = env.figures(entries)
    assert ok_np == [("b", "px4")] and paper_np == ["c"]
    assert "check said ok and the flight did not pass: 1**" in env.markdown(entries)


def test_latin_hypercube_is_stratified_and_seeded(tmp_path):
    text = """
base = "wall.toml"
runs = "random"
samples = 16
seed = 5
[axes]
"controller.force_desired_n" = { from = 2.0, to = 8.0 }
"tool.tip_offset_frd_m.2" = { from = -0.4, to = -0.2 }
"controller.nu3_mode" = ["yaw", "stabilize"]
"""
    sw = load_sweep(_write(tmp_path, text))
    pts = sw.points()
    assert len(pts) == 16
    for key, lo, hi in (("controller.force_desired_n", 2.0, 8.0),
                        ("tool.tip_offset_frd_m.2", -0.4, -0.2)):
        strata = sorted(int((p[key] - lo) / (hi - lo) * 16) for p in pts)
        assert strata == list(range(16))          # one sample per stratum: a Latin hypercube
    assert sorted(p["controller.nu3_mode"] for p in pts).count("yaw") == 8
    assert load_sweep(_write(tmp_path, text, "again.toml")).points() == pts
    other = load_sweep(_write(tmp_path, text.replace("seed = 5", "seed = 6"), "o.toml"))
    assert other.points() != pts
    assert len(sw.tasks()) == 16                  # the base's seed: one per point


@pytest.mark.parametrize("body, words", [
    ('"controller.force_desird_n" = [1.0]', ["controller.force_desird_n", "force_desired_n"]),
    ('"controller.force_desired_n" = [4.0, -1.0]', ["force_desired_n", "-1"]),
    ('"tool.tip_offset_frd_m.3" = [0.1]', ["tip_offset_frd_m", "3 components"]),
    ('"controller.force_desired_n.0" = [1.0]', ["force_desired_n", "not a vector"]),
    ('"rotor.count" = [4]', ["rotor.count", "unknown section"]),
    ('"tool.tip_offset_frd_m.2" = { from = -0.3, to = 0.3, steps = 3 }', ["tip_offset_frd_m",
                                                                          "d3"]),
    ('"controller.force_desired_n" = { from = 1.0, to = 2.0 }', ["force_desired_n", "steps"]),
])
def test_a_bad_axis_is_one_line_naming_the_file_and_key_exit_2(tmp_path, capsys, body, words):
    p = _write(tmp_path, f'base = "wall.toml"\n[axes]\n{body}\n')
    out = tmp_path / "out"
    assert main(["sweep", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(p) in err, err
    for w in words:
        assert w in err, err
    assert not out.exists()                       # nothing flown, nothing written


@pytest.mark.parametrize("text, word", [
    ('[axes]\n"controller.force_desired_n" = [1.0]\n', "base"),
    ('base = "nowhere.toml"\n[axes]\n"controller.force_desired_n" = [1.0]\n', "not found"),
    ('base = "wall.toml"\n', "[axes]"),
    ('base = "wall.toml"\nruns = "random"\n[axes]\n"controller.force_desired_n" = [1.0]\n',
     "samples"),
    ('base = "wall.toml"\nseeds = [1, 1]\n[axes]\n"controller.force_desired_n" = [1.0]\n',
     "seeds"),
    ('base = "wall.toml"\nworkers = 3\n[axes]\n"controller.force_desired_n" = [1.0]\n',
     "workers"),
])
def test_a_bad_sweep_file_is_one_line_exit_2(tmp_path, capsys, text, word):
    p = _write(tmp_path, text)
    assert main(["sweep", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(p) in err and word in err, err


# ---------------------------------------------------------------------------------------------
# runs and rows

def _task(tmp_path, text=SMALL, i=0, **kw):
    t = load_sweep(_write(tmp_path, text)).tasks()[i].as_dict()
    t.update(kw)
    return t


def test_a_run_gives_the_same_row_for_the_same_seed_and_review_s_numbers(tmp_path):
    """Metrics while flying = review's numbers from the records of the same run."""
    import numpy as np

    from aerotool.inprocess import fly_in_process
    from aerotool.review.metrics import RunData, summarize
    from aerotool.mission.model import parse_mission

    t = _task(tmp_path)
    a, b = run_task(t), run_task(t)
    assert a["outcome"] == "completed" and a["reason"] == ""
    assert {k: a[k] for k in RESULT_COLS} == {k: b[k] for k in RESULT_COLS}
    other = run_task(dict(t, seed=t["seed"] + 7))
    assert other["force_rms_pct"] != a["force_rms_pct"]
    # the records of the same run, through review's summary
    m = parse_mission(t["mission_text"])
    res = fly_in_process(m, seed=t["seed"])
    T, S = res.truth, res.status
    d = RunData()
    d.mission = m
    arr = np.array
    d.truth = {"t": arr([x["t_s"] for x in T]), "quat": arr([x["quaternion_wxyz"] for x in T]),
               "omega": arr([x["body_rates_frd_rad_s"] for x in T]),
               "fe": arr([x["contact_force_ned_n"] for x in T]),
               "n": arr([x["surface_normal_ned"] for x in T]),
               "contact": arr([x["in_contact"] for x in T]),
               "collision": arr([x["collision"] for x in T])}
    d.status = {"t": arr([x["t_s"] for x in S], float), "phase": [x["phase"] for x in S],
                "law": [x["law"] for x in S],
                **{k: arr([x[f] for x in S], float) for k, f in (
                    ("f_d", "force_desired_n"), ("f_h", "force_normal_n"), ("q_l", "q_l_m"),
                    ("q_d", "q_d_m"), ("nu", "nu"), ("thrust", "thrust_n"))}}
    s = summarize(d)
    close = lambda x, y: math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12)   # noqa: E731
    assert close(a["force_rms_pct"], s["force"]["rms_error_pct"])
    assert close(a["true_force_rms_pct"], s["force"]["truth_rms_error_pct"])
    assert close(a["tangential_rms_mm"], s["tangential"]["rms_error_m"] * 1e3)
    assert close(a["max_tilt_deg"], s["attitude"]["max_tilt_deg"])
    assert close(a["max_rate_rad_s"], s["attitude"]["max_rate_rad_s"])
    assert close(a["max_nu_rad_s"], float(np.nanmax(np.linalg.norm(d.status["nu"], axis=1))))


def test_a_link_fault_axis_sweeps_in_process(tmp_path):
    """[link] faults fly in process too (aerotool.inprocess.linkloop): seeded, so the same row twice; a
    lossier link is another run."""
    text = SMALL.replace('"controller.force_desired_n" = [4.0, 6.0]',
                         '"link.loss_fraction" = [0.1, 0.3]') + '"link.latency_s" = 0.01\n'
    tasks = [t.as_dict() for t in load_sweep(_write(tmp_path, text)).tasks("inprocess")]
    first = tasks[0]
    lossier = next(t for t in tasks if t["seed"] == first["seed"]
                   and t["point"] == dict(first["point"], **{"link.loss_fraction": 0.3}))
    a, b = run_task(first), run_task(first)
    assert a["outcome"] == "completed", a["reason"]
    assert {k: a[k] for k in RESULT_COLS} == {k: b[k] for k in RESULT_COLS}
    assert run_task(lossier)["tangential_rms_mm"] != a["tangential_rms_mm"]


WIRE_PAIR = """
base = "wall.toml"
seeds = [1]
[axes]
"controller.force_desired_n" = [4.0, 6.0]
[set]
"task.force_duration_s" = 2.0
"""


@pytest.mark.flight
def test_a_wire_sweep_gives_the_in_process_rows(tmp_path):
    """`--wire` (each run `aerotool fly`, two processes over MAVLink, its metrics from the log)
    and the in-process sweep of the same file: the same rows (the in-process runner reproduces
    the two-process run bit for bit, and the log's metrics are review's)."""
    path = _write(tmp_path, WIRE_PAIR)
    assert run_sweep(_args(path, tmp_path / "wire", wire=True)) == 0
    wire, *_ = table.read(tmp_path / "wire" / table.RESULTS)
    inproc = []
    for t in load_sweep(path).tasks():
        inproc.append(dict(run_task(t.as_dict()), point=t.index, seed=t.seed))
    assert len(wire) == 2 and all(r["outcome"] == "completed" for r in wire)
    # the same flights: every metric equal but for the order of the sums (review sums the
    # log's arrays, the in-process metrics accumulate while flying: the last digit may differ);
    # the end one control period later over the wire: the plant logs /truth after each step
    # (t_1 .. t_end + T), the in-process run before it (t_0 .. t_end), as
    # tests/aerotool/test_inprocess_equivalence.py says
    from aerotool.mission.model import load_mission
    period_s = 1.0 / load_mission(ROOT / "mission" / "wall.toml").controller.telemetry_rate_hz
    w, p = (sorted(rows, key=lambda r: str(r["point"])) for rows in (wire, inproc))
    for a, b in zip(w, p):
        assert (a["point"], a["seed"], a["outcome"], a["reason"]) == \
            (b["point"], b["seed"], b["outcome"], b["reason"])
        for k in RESULT_COLS[2:]:
            want = b[k] + period_s if k == "t_end_s" else b[k]
            assert a[k] == pytest.approx(want, rel=1e-12, abs=1e-12), k


def test_a_run_that_raises_or_passes_its_time_limit_is_an_error_row(tmp_path):
    t = _task(tmp_path, SMALL + '"sensors.force_sensor" = false\n')
    row = run_task(t)
    assert row["outcome"] == "error" and "ValueError" in row["reason"]
    assert "force_sensor" in row["reason"] and "\n" not in row["reason"]
    row = run_task(_task(tmp_path, time_limit_s=1e-3))
    assert row["outcome"] == "error" and "time limit" in row["reason"]


def _faulty(task):
    """A stand-in run for the pool (spawned workers import this module): seed 2 kills its
    worker, seed 3 hangs, others return a row."""
    if task["seed"] == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    if task["seed"] == 3:
        threading.Event().wait()
    return {"run_id": task["run_id"], "outcome": "completed", "reason": "", "wall_s": 0.0}


def test_a_dying_or_hanging_worker_is_an_error_row_and_the_sweep_goes_on():
    tasks = [{"run_id": f"r{s}", "seed": s, "time_limit_s": 1.0} for s in (1, 2, 3, 4, 5)]
    rows = []
    LocalPool(2, func="test_sweep:_faulty", warm=False, kill_grace_s=0.5).run(tasks,
                                                                              rows.append)
    got = {r["run_id"]: r for r in rows}
    assert sorted(got) == ["r1", "r2", "r3", "r4", "r5"]
    assert got["r2"]["outcome"] == "error" and "worker died (killed by SIGKILL)" in \
        got["r2"]["reason"]
    assert got["r3"]["outcome"] == "error" and "time limit of 1 s" in got["r3"]["reason"]
    assert all(got[k]["outcome"] == "completed" for k in ("r1", "r4", "r5"))


# ---------------------------------------------------------------------------------------------
# the table, resuming, review

@pytest.mark.flight
def test_the_table_has_its_columns_the_definition_and_the_version(local):
    path, out, rows, definition, version, cols = local
    assert cols[:4] == ["run_id", "point", "controller.force_desired_n",
                        "tool.tip_offset_frd_m.0"]
    for c in ("seed", *RESULT_COLS, "wall_s", "cpu_s", "feasibility"):
        assert c in cols
    assert len(rows) == 8 and all(r["outcome"] == "completed" for r in rows)
    assert definition["text"] == path.read_text() and definition["seeds"] == [1, 2]
    from aerotool.runlog.writer import aerotool_version
    assert version == aerotool_version()
    assert all(0 < r["force_rms_pct"] < 10 and r["max_tilt_deg"] > 1 for r in rows)


def test_the_same_command_flies_only_the_missing_rows(local, tmp_path):
    path, out, rows, definition, version, cols = local
    import pyarrow.parquet as pq

    work = tmp_path / "out"
    work.mkdir()
    t = pq.read_table(out / table.RESULTS)
    keep = [r["run_id"] for r in rows[::2]]
    import pyarrow.compute as pc
    sub = t.filter(pc.is_in(t["run_id"], value_set=__import__("pyarrow").array(keep)))
    pq.write_table(sub, work / table.RESULTS)
    flown = []
    assert run_sweep(_args(path, work, workers=1), on_row=flown.append) == 0
    assert sorted(r["run_id"] for r in flown) == sorted(r["run_id"] for r in rows[1::2])
    again, *_ = table.read(work / table.RESULTS)
    assert _by_id(again) == _by_id(rows)          # deterministic: the same numbers
    flown.clear()
    assert run_sweep(_args(path, work), on_row=flown.append) == 0
    assert flown == []


def test_review_prints_the_summary_and_draws_the_maps(local, tmp_path, capsys):
    path, out, *_ = local
    assert main(["sweep", "review", str(out), "--plots", str(tmp_path / "plots")]) == 0
    text = capsys.readouterr().out
    assert "completed 8 (100.0 %)" in text and "force_rms_pct" in text
    assert (tmp_path / "plots" / "outcome.png").stat().st_size > 5000
    assert (tmp_path / "plots" / "max_nu_rad_s.png").stat().st_size > 5000
    assert main(["sweep", "review", str(tmp_path)]) == 2


def test_ctrl_c_leaves_a_valid_partial_table(tmp_path):
    text = SMALL.replace("seeds = [1, 2]", "seeds = 6")
    p = _write(tmp_path, text)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "aerotool.cli", "sweep", str(p), "--out",
                             str(out), "--workers", "1", "--quiet"], cwd=tmp_path,
                            stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: (out / table.RESULTS).exists(), 60, "the first rows written")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err
    rows, definition, *_ = table.read(out / table.RESULTS)
    assert 1 <= len(rows) < 24 and all(r["outcome"] == "completed" for r in rows)


# ---------------------------------------------------------------------------------------------
# a real Dask cluster on loopback

@pytest.mark.flight
def test_dask_cluster_gives_the_local_rows_and_survives_a_killed_worker(local, tmp_path):
    pytest.importorskip("distributed")          # the cluster extra (in the test extra too)
    path, out, rows, *_ = local
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    common = ["--no-dashboard"]
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--scheduler-file", str(sched_file), *common],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)]
    try:
        wait_for(lambda: sched_file.exists() and sched_file.stat().st_size > 0, 60,
                 "the scheduler file")
        workers = [subprocess.Popen([sys.executable, "-m", "dask", "worker", "--scheduler-file",
                                     str(sched_file), "--nthreads", "1", "--no-nanny",
                                     "--host", "127.0.0.1", *common],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    env=env, cwd=ROOT)
                   for _ in range(2)]
        procs += workers
        import json

        from distributed import Client
        address = json.loads(sched_file.read_text())["address"]
        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        killed = []

        def on_row(row):
            if not killed:              # after the first row: one worker dies mid-sweep
                workers[0].kill()
                workers[0].wait()
                killed.append(len(got))
            got.append(row)

        got: list = []
        assert run_sweep(_args(path, tmp_path / "dask", workers=None, scheduler=address),
                         on_row=on_row) == 0
        assert killed == [0] and len(got) == 8       # rows kept coming after the kill
        dask_rows, *_ = table.read(tmp_path / "dask" / table.RESULTS)
        assert _by_id(dask_rows) == _by_id(rows)
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_kept_logs_of_in_process_runs_are_complete_reviewable_logs(tmp_path, capsys):
    """--keep-logs in process: each run writes DIR/logs/<run id>.mcap with the run metadata
    (mission, seed, mode inprocess, run id) and the mission attachment; the row is the run's
    outcome, not an error (the runner once called a LogWriter method that does not exist)."""
    import json

    p = _write(tmp_path, 'base = "wall.toml"\nseeds = [3]\n[axes]\n"controller.force_desired_n" = [6.0]\n'
                         '[set]\n"task.force_duration_s" = 2.0\n')
    assert run_sweep(_args(p, tmp_path / "out", workers=1, keep_logs=True)) == 0
    rows = table.read(tmp_path / "out" / table.RESULTS)[0]
    assert len(rows) == 1 and rows[0]["outcome"] == "completed", rows[0]["reason"]
    log = tmp_path / "out" / "logs" / f"{rows[0]['run_id']}.mcap"
    capsys.readouterr()
    assert main(["review", "--json", str(log)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["log_complete"] and summary["mission_parsed"]
    assert summary["run"]["mission"] == "wall" and summary["run"]["seed"] == "3"
    assert summary["run"]["mode"] == "inprocess"
