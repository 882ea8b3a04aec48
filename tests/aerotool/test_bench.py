"""`aerotool bench`: one run prints the figures of issue 6 (as JSON here), a bad flag is one line."""

from __future__ import annotations
import pytest

import json
import subprocess
import sys

CLI = [sys.executable, "-m", "aerotool.cli"]


@pytest.mark.flight
def test_bench_reports_every_figure(tmp_path):
    mission = tmp_path / "short.toml"
    mission.write_text('[mission]\nname = "short"\n[task]\nforce_duration_s = 1.0\n'
                       'phases = ["takeoff", "goto", "approach", "force", "retreat"]\n')
    r = subprocess.run(CLI + ["bench", str(mission), "--rounds", "1", "--no-cold", "--json"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    f = res["fly"]
    assert f["exit"] == [0] and f["accelerated"] is True
    assert f["rtf"] > 1.0 and f["us_per_step"] > 0.0 and f["simulated_s"] > 10.0
    assert 0.0 < f["startup_s"] < 60.0 and f["plant_ready_s"] <= f["startup_s"]
    assert all(v > 10.0 for v in f["rss_mb"].values())
    assert f["merge_s"] > 0.0 and f["review_s"] > 0.0 and f["log_mb"] > 0.1
    assert set(f["cpu_us_per_step"]) == {"plant", "offboard"}
    parts = res["profile"]["parts_us"]
    for role in ("plant", "offboard"):
        assert {"core", "encode", "decode", "socket", "log"} <= set(parts[role])
        assert all(v >= 0.0 for v in parts[role].values()) and parts[role]["core"] > 0.0
    pa = res["pair"]                        # the floor of issue 13, interleaved
    assert len(res["pair_runs"]) == 1 and pa["steps"] == res["fly_runs"][0]["steps"]
    assert pa["rtf"] > 1.0 and pa["us_per_step"] > 0.0
    assert all(abs(r["final_z_ned_m"] + 1.0) < 0.2 for r in res["pair_runs"])   # it hovers
    for role in ("plant", "offboard"):
        assert set(pa["parts_us"][role]) == {"core", "encode", "decode", "socket"}
        assert all(v > 0.0 for v in pa["parts_us"][role].values())
    ratio = res["ratio"]
    assert ratio["target"] == 2.0
    assert abs(ratio["median_of_rounds"] - f["rtf"] / pa["rtf"]) < 1e-9 * f["rtf"]  # one round
    pair_cpu = sum(sum(v.values()) for v in pa["parts_us"].values())
    assert abs(ratio["cpu_median_of_rounds"] * sum(f["cpu_us_per_step"].values()) - pair_cpu) \
        < 1e-6 * pair_cpu
    ip = res["inprocess"]
    assert ip["no_keep"]["rtf"] > 10.0 and ip["keep"]["rtf"] > 1.0
    assert ip["no_keep"]["outcome"] == "completed"
    from aerotool.bench import format_report

    text = format_report(res)           # what the command prints without --json
    for words in ("real-time factor", "start-up to 1st setpoint", "peak RSS", "CPU per control",
                  "in-process core", "PERFORMANCE.md reference figures", "RotorPy",
                  "bare pymavlink pair", "fly / pair", "CPU pair / fly", "pair plant"):
        assert words in text


def test_bench_bad_rounds_is_one_line_exit_2():
    r = subprocess.run(CLI + ["bench", "--rounds", "0"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "--rounds" in r.stderr
