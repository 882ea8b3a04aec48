"""`aerotool review`: numbers on synthetic runs whose true values are known, --json, plots."""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import synthlog  # noqa: E402

from aerotool import review  # noqa: E402
from aerotool.cli import main  # noqa: E402
from aerotool.runlog.log import merge, read_log  # noqa: E402

JSON_KEYS = {"log", "log_complete", "cut_short", "run", "mission_parsed", "surface_kind",
             "duration_s", "start_s", "end_s", "samples", "phases", "contact", "force",
             "tangential", "attitude", "thrust", "events", "failsafes", "outcome", "completed",
             "outcome_source", "verdict", "reasons", "thresholds", "link", "saturation"}


def _review_keys_doc() -> str:
    """The DEVNOTES section that defines review's numbers and JSON keys."""
    text = (Path(__file__).resolve().parents[2] / "docs" / "DEVNOTES.md").read_text()
    start = text.index("### What review's numbers mean")
    end = text.index("\n#", start + 1)
    return text[start:end]


def _review_json(capsys, path, *extra) -> dict:
    assert main(["review", str(path), "--json", *extra]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1          # one JSON object on one line
    return json.loads(out)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    path = tmp_path_factory.mktemp("good") / "run.mcap"
    return path, synthlog.write_run(path)


def test_review_numbers_match_the_construction(good, capsys):
    path, exp = good
    s = _review_json(capsys, path)
    assert s["verdict"] == "PASS" and s["reasons"] == []
    assert s["log_complete"] is True and s["cut_short"] is None
    assert s["run"] == {"mission": "wall", "seed": "1", "mode": "lockstep",
                        "aerotool_version": s["run"]["aerotool_version"],
                        "git_commit": "0123456789abcdef"}
    assert s["mission_parsed"] and s["surface_kind"] == "plane"
    assert s["duration_s"] == pytest.approx(exp["duration_s"], abs=1e-12)
    assert s["samples"]["truth"] == exp["truth_samples"]
    assert [(p["phase"], p["start_s"], p["end_s"]) for p in s["phases"]] == [
        (n, pytest.approx(a, abs=1e-12), pytest.approx(b, abs=1e-12)) for n, a, b in exp["phases"]]
    f = s["force"]
    assert f["desired_n"] == exp["force_desired_n"]
    assert f["samples"] == exp["steady_samples"]
    assert f["steady_start_s"] == pytest.approx(exp["steady_start_s"], abs=1e-12)
    assert f["steady_end_s"] == pytest.approx(exp["steady_end_s"], abs=1e-12)
    assert f["mean_n"] == pytest.approx(exp["force_mean_n"], rel=1e-12)
    assert f["rms_error_n"] == pytest.approx(exp["force_rms_error_n"], rel=1e-9)
    assert f["rms_error_pct"] == pytest.approx(exp["force_rms_error_pct"], rel=1e-9)
    assert f["max_abs_error_n"] == pytest.approx(exp["force_rms_error_n"], rel=1e-9)
    assert f["truth_rms_error_n"] == pytest.approx(exp["truth_rms_error_n"], rel=1e-9)
    assert s["tangential"]["rms_error_m"] == pytest.approx(exp["tangential_rms_m"], rel=1e-6)
    c = s["contact"]
    assert c["first_touch_s"] == pytest.approx(exp["first_touch_s"], abs=1e-12)
    assert c["time_in_contact_s"] == pytest.approx(exp["time_in_contact_s"], abs=1e-9)
    assert c["contact_losses"] == exp["contact_losses"] == 2
    assert c["switches_to_force"] == exp["switches_to_force"] == 2
    assert c["switches_to_approach"] == exp["switches_to_approach"] == 1
    a = s["attitude"]
    assert a["max_tilt_deg"] == pytest.approx(exp["max_tilt_deg"], abs=1e-9)
    assert a["max_rate_rad_s"] == pytest.approx(exp["max_rate_rad_s"], rel=1e-9)
    assert (s["outcome"], s["completed"], s["outcome_source"]) == ("completed", True, "event")
    assert s["failsafes"] == []
    names = [e["name"] for e in s["events"]]
    assert names[:2] == ["arming", "mode"] and names[-1] == "outcome"


def test_text_summary(good, capsys):
    path, exp = good
    assert main(["review", str(path)]) == 0
    out = capsys.readouterr().out
    assert "log         complete" in out
    assert "verdict     PASS" in out
    assert f"RMS error {exp['force_rms_error_n']:.4f} N ({exp['force_rms_error_pct']:.2f} %" in out
    assert "RMS |q_l - q_d| 2.00 mm" in out
    assert "2 contact losses" in out
    for name, *_ in exp["phases"]:
        assert f"{name:<10}" in out


def test_json_keys(good, capsys):
    s = _review_json(capsys, good[0])
    assert set(s) == JSON_KEYS
    assert s["link"] is None                 # a perfect link: nothing to say
    assert set(s["force"]) == {"desired_n", "steady_start_s", "steady_end_s", "samples",
                               "mean_n", "rms_error_n", "rms_error_pct", "max_abs_error_n",
                               "truth_rms_error_n", "truth_rms_error_pct", "sensor_noise_n",
                               "judged"}
    assert set(s["contact"]) == {"first_touch_s", "time_in_contact_s", "contact_losses",
                                 "switches_to_force", "switches_to_approach"}
    assert set(s["attitude"]) == {"max_tilt_deg", "max_tilt_t_s", "max_rate_rad_s",
                                  "max_rate_t_s"}
    assert set(s["events"][0]) == {"t_s", "level", "name", "text", "source"}
    assert s["thresholds"] == {"force_rms_pct": 2.0, "tangential_rms_m": 0.005}
    for k in JSON_KEYS | {"plots"}:       # every key is documented in docs/DEVNOTES.md
        assert k in _review_keys_doc()


@pytest.mark.flight
def test_plots_written(good, tmp_path, capsys):
    out_dir = tmp_path / "plots"
    s = _review_json(capsys, good[0], "--plots", str(out_dir))
    names = sorted(Path(p).name for p in s["plots"])
    assert names == ["attitude.png", "force.png", "nu_phase.png", "thrust.png", "tip.png"]
    for p in s["plots"]:
        data = Path(p).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        w, h = struct.unpack(">II", data[16:24])
        assert w >= 800 and h >= 350 and len(data) > 30_000


@pytest.mark.parametrize("kw, reason", [
    ({"truth_offset_n": 0.15}, "true force RMS error 2.50 % of f_d > 2 %"),
    ({"tangential_offset_m": 0.006}, "tangential RMS error 6.00 mm > 5 mm"),
    ({"outcome": "aborted: tilt 71 deg"}, "not completed: aborted: tilt 71 deg"),
    ({"failsafe": True}, "1 failsafe event(s): failsafe"),
])
def test_verdict_fails_with_the_reason(tmp_path, capsys, kw, reason):
    path = tmp_path / "r.mcap"
    synthlog.write_run(path, extras=False, **kw)
    s = _review_json(capsys, path)
    assert s["verdict"] == "FAIL"
    assert reason in s["reasons"]
    assert len(s["reasons"]) == 1


def test_the_force_bar_judges_the_true_force_not_the_sensor(tmp_path, capsys):
    """issue 14: at f_d = 2 N, 0.05 N of sensor noise alone is 2.5 % of f_d. A sensor RMS of
    2.5 % with the true force 0.33 % off passes; the sensor's numbers and noise are shown."""
    path = tmp_path / "r.mcap"
    synthlog.write_run(path, extras=False, force_offset_n=0.15, truth_offset_n=0.02)
    s = _review_json(capsys, path)
    f = s["force"]
    assert f["rms_error_pct"] == pytest.approx(2.5, rel=1e-9)
    assert f["truth_rms_error_pct"] == pytest.approx(100 * 0.02 / f["desired_n"], rel=1e-9)
    assert f["judged"] == "truth" and f["sensor_noise_n"] == pytest.approx(0.05)
    assert s["verdict"] == "PASS", s["reasons"]
    assert main(["review", str(path)]) == 0
    out = capsys.readouterr().out
    assert "true force RMS error 0.0200 N (0.33 % of f_d) <- the verdict's bar" in out
    assert "sensor noise [sensors] force_noise_n = 0.05 N (0.83 % of f_d)" in out
    assert "verdict     PASS (true force RMS 0.33 % <= 2 %" in out


def test_saturation_is_shown_only_when_the_log_has_it(good, capsys):
    """The plant's saturation counters / events (issue 14): nothing said when absent."""
    from types import SimpleNamespace

    from aerotool.review.metrics import _saturation_summary
    from aerotool.review.text import format_summary

    s = _review_json(capsys, good[0])
    assert s["saturation"] is None
    assert main(["review", str(good[0])]) == 0
    assert "saturation" not in capsys.readouterr().out
    import numpy as np

    # /truth every 10 ms, 1 kHz physics; the force phase 10 -> 12 s (2000 steps), with the pitch
    # torque at its limit for 500 of them (and 100 before the phase, which do not count)
    t = np.arange(0.0, 14.0, 0.01)
    sat = np.zeros((len(t), 4))
    sat[:, 1] = np.clip((t - 9.9) * 1000.0, 0.0, 100.0) + np.clip((t - 11.0) * 1000.0, 0.0, 500.0)
    d = SimpleNamespace(counters={"/plant/counters": {"torque_saturated_y": 412,
                                                      "torque_saturated_x": 0, "steps": 9}},
                        events=[{"name": "saturation", "t_s": 12.5,
                                 "text": "pitch saturated: 2.1 N m commanded, limit 2.0 N m"},
                                {"name": "torque_saturated", "t_s": 13.0, "text": "x"},
                                {"name": "contact", "t_s": 1.0, "text": "y"}],
                        truth={"t": t, "sat": sat}, mission=None)
    phases = [{"phase": "approach", "start_s": 8.0, "end_s": 10.0},
              {"phase": "force", "start_s": 10.0, "end_s": 12.0}]
    got = _saturation_summary(d, phases)
    assert got == {"counters": {"torque_saturated_y": 412},
                   "events": {"saturation": 1, "torque_saturated": 1}, "first_event_s": 12.5,
                   "first_text": "pitch saturated: 2.1 N m commanded, limit 2.0 N m",
                   "force_phase_pct": {"roll": 0.0, "pitch": 25.0, "yaw": 0.0, "thrust": 0.0}}
    s["saturation"] = got
    lines = format_summary(s).splitlines()
    assert ("  saturation  torque_saturated_y 412, saturation x1, torque_saturated x1 (first "
            "event at 12.500 s)") in lines
    assert ("              force phase at the limit: roll 0.0 %, pitch 25.0 %, yaw 0.0 %, "
            "thrust 0.0 %") in lines


def test_no_outcome_event_falls_back_to_the_last_phase(tmp_path, capsys):
    path = tmp_path / "r.mcap"
    synthlog.write_run(path, extras=False, outcome=None)
    s = _review_json(capsys, path)
    assert (s["outcome"], s["completed"], s["outcome_source"]) == (
        "completed (no outcome event; last phase land)", True, "last_phase")
    assert s["verdict"] == "PASS"


def test_truncated_log_says_so(good, tmp_path, capsys):
    data = good[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(len(data) * 0.55)])
    s = _review_json(capsys, cut)
    assert s["log_complete"] is False and "cut short inside" in s["cut_short"]
    assert s["verdict"] == "FAIL"
    assert any("(the log was cut short)" in r for r in s["reasons"])
    assert 5.0 < s["duration_s"] < 20.0
    assert main(["review", str(cut)]) == 0
    assert "log         CUT SHORT: cut short inside" in capsys.readouterr().out
    # --repair writes a complete copy and reviews it: same numbers, and the copy is complete
    fixed = tmp_path / "fixed.mcap"
    r = _review_json(capsys, cut, "--repair", str(fixed))
    assert r["log"] == str(fixed) and r["log_complete"] is False
    assert r["cut_short"].startswith("repaired copy of a log that was cut short: cut short inside")
    assert r["force"] == s["force"] and r["phases"] == s["phases"]
    assert not read_log(fixed).truncated


_KILL = textwrap.dedent("""
    import os, signal, sys
    sys.path.insert(0, sys.argv[2])
    import synthlog
    from aerotool.runlog import log
    orig = log.LogWriter.record
    def record(self, topic, t_ns, message):
        orig(self, topic, t_ns, message)
        if t_ns >= 14_000_000_000:
            os.kill(os.getpid(), signal.SIGKILL)
    log.LogWriter.record = record
    synthlog.write_run(sys.argv[1], extras=False)
""")


def test_review_of_a_killed_run(tmp_path, capsys):
    path = tmp_path / "killed.mcap"
    proc = subprocess.run([sys.executable, "-c", _KILL, str(path),
                           str(Path(__file__).resolve().parents[1])], capture_output=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL
    s = _review_json(capsys, path)
    assert s["log_complete"] is False and "without the MCAP footer" in s["cut_short"]
    assert 13.0 < s["end_s"] <= 14.0          # at most ~1 s lost
    assert s["phases"][-1]["phase"] == "force"
    assert s["completed"] is False and s["verdict"] == "FAIL"
    # the force numbers up to the kill are still right
    assert s["force"]["rms_error_n"] == pytest.approx(0.05, rel=1e-9)


def test_merged_parts_review_like_the_single_file(good, tmp_path, capsys):
    folder = tmp_path / "parts"
    exp = synthlog.write_run(folder, parts=True)
    out = tmp_path / "run.mcap"
    merge(exp["paths"], out)
    single = _review_json(capsys, good[0])
    merged = _review_json(capsys, out)
    for s in (single, merged):
        s.pop("log")
        for e in s["events"] + s["failsafes"]:
            e.pop("source")
        # events at the same time come in part order in the merge, in write order in the single
        s["events"].sort(key=lambda e: (e["t_s"], e["name"], e["text"]))
    assert merged == single
    # and a part cut short is reported
    off = folder / "offboard.mcap"
    data = off.read_bytes()
    off.write_bytes(data[:len(data) * 3 // 4])
    merge(exp["paths"], out)
    s = _review_json(capsys, out)
    assert s["log_complete"] is False
    assert s["cut_short"].startswith("part offboard.mcap: cut short: ")
    assert read_log(out).parts_cut_short == ["offboard.mcap"]


@pytest.mark.parametrize("content, expect", [
    (None, "log file not found"), (b"not an mcap\n", "not an MCAP file")])
def test_bad_log_is_one_line_exit_2(tmp_path, capsys, content, expect):
    p = tmp_path / "x.mcap"
    if content is not None:
        p.write_bytes(content)
    assert main(["review", str(p)]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    assert cap.err == f"aerotool review: {p}: {expect}\n"


def test_plot_dir_that_is_a_file(good, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["review", str(good[0]), "--plots", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("aerotool review: ") and err.count("\n") == 1


def test_tangential_error_in_metres():
    ql = np.array([[1.0, 0.5], [0.3, 0.0]])
    qd = np.array([[1.01, 0.5], [0.3, 0.02]])
    sph = review.tangential_error_m(ql, qd, "sphere", 0.5)
    assert sph == pytest.approx([0.5 * 0.01, 0.5 * np.sin(0.3) * 0.02], rel=1e-9)
    cyl = review.tangential_error_m(np.array([[3.1, 1.0]]), np.array([[-3.1, 1.003]]),
                                    "cylinder", 2.0)
    assert cyl == pytest.approx([np.hypot(2.0 * (2 * np.pi - 6.2), 0.003)], rel=1e-9)
    pl = review.tangential_error_m(np.array([[0.003, 0.004]]), np.zeros((1, 2)))
    assert pl == pytest.approx([0.005])


def test_tilt_and_euler():
    th = np.radians(20.0)
    q = np.array([[np.cos(th / 2), 0.0, np.sin(th / 2), 0.0],          # pitch 20 deg
                  [np.cos(th / 2), np.sin(th / 2), 0.0, 0.0],          # roll 20 deg
                  [np.cos(th / 2), 0.0, 0.0, np.sin(th / 2)]])         # yaw: no tilt
    assert review.tilt_deg(q) == pytest.approx([20.0, 20.0, 0.0], abs=1e-9)
    roll, pitch, yaw = review.euler_zyx_deg(q)
    assert (roll[1], pitch[0], yaw[2]) == pytest.approx((20.0, 20.0, 20.0), abs=1e-9)


def test_load_summary_for_fly(good):
    s = review.load_summary(good[0])
    assert s["outcome"] == "completed" and s["verdict"] == "PASS"
    text = review.format_summary(s)
    assert "outcome     completed" in text and text.count("\n") > 20


def test_review_module_is_light():
    code = ("import sys, aerotool.cli, aerotool.review; "
            "print(sorted(m for m in ('matplotlib', 'numpy', 'mcap') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"


def test_an_abort_then_a_crash_names_the_crash_and_its_forces():
    """issue 22: a tilt abort in the push, then a collision in the Hold: the outcome line says
    both, with the largest forces on the tip and the body and the tilt after the abort."""
    from types import SimpleNamespace

    import numpy as np

    from aerotool.review.metrics import _crash_after

    t = np.array([9.0, 10.0, 11.0, 12.0])
    level = [1.0, 0.0, 0.0, 0.0]
    upside = [0.0, 1.0, 0.0, 0.0]                           # 180 deg about x
    d = SimpleNamespace(
        events=[{"t_s": 10.0, "name": "outcome", "text": "aborted: internal dynamics: tilt"},
                {"t_s": 9.5, "name": "collision", "text": "collision: before the outcome"},
                {"t_s": 11.0, "name": "collision", "text": "collision: body sphere touches"}],
        truth={"t": t, "fe": np.array([[50.0, 0, 0], [0, 0, 0], [165.0, 0, 0], [0, 0, 0]]),
               "fbody": np.array([[999.0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 444.0, 0]]),
               "quat": np.array([level, level, level, upside])})
    tail = _crash_after(d, 10.0, "aborted: internal dynamics: tilt")
    assert tail.startswith("; then collision: body sphere touches at t = 11.000 s")
    assert "165 N on the tip" in tail and "444 N on the body" in tail and "tilt 180 deg" in tail
    assert _crash_after(d, 11.5, "aborted: x") == ""                # nothing after 11.5 s
    # the abort that is itself the collision is not repeated
    assert _crash_after(d, 10.0, "aborted: collision: body sphere touches") == ""
