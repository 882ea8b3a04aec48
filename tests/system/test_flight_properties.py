"""Issue 14's reach: generated missions (random vehicles, tools, surfaces, f_d), flown for a short
time with `aerotool fly` as a user would. Whatever happens, the run ends, no process is left, the
exit code agrees with the outcome and with the review, and no message contradicts /truth.
"""

from __future__ import annotations
import pytest

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aerotool.runlog.reader import read_log

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "aerotool.cli"]

SURFACES = {
    "wall": None,                                      # wall.toml's own
    "sphere": 'kind = "sphere"\ncenter_ned_m = [2.0, 0.0, -1.3]\nradius_m = 1.0\n',
    "cylinder": 'kind = "cylinder"\ncenter_ned_m = [1.8, 0.0, -1.3]\nradius_m = 0.8\n',
}


def _mission_text(mass_kg, d1, d3, surface, force_n, friction):
    text = (ROOT / "mission" / "wall.toml").read_text()
    text = text.replace('name = "wall"', 'name = "generated"')
    text = text.replace("mass_kg = 1.5", f"mass_kg = {mass_kg!r}")
    text = text.replace("tip_offset_frd_m = [0.35, 0.0, -0.3]",
                        f"tip_offset_frd_m = [{d1!r}, 0.0, {d3!r}]")
    text = text.replace("force_desired_n = 6.0", f"force_desired_n = {force_n!r}")
    text = text.replace("friction_coefficient = 0.2", f"friction_coefficient = {friction!r}")
    text = text.replace("force_duration_s = 12.0", "force_duration_s = 2.0")
    if SURFACES[surface] is not None:
        text = re.sub(r'kind = "plane"\npoint_ned_m = .*\nnormal_ned = .*\n', SURFACES[surface],
                      text)
    return text


def _left_behind(marker: str) -> list[str]:
    """Command lines of live processes that mention `marker` (the example's own folder)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if marker in cmd:
            found.append(cmd)
    return found


def _tilt_deg(q) -> float:
    w, x, y, z = q
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))


@settings(max_examples=4, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(mass_kg=st.sampled_from([1.0, 1.5, 2.2]),
       d1=st.sampled_from([0.2, 0.35, 0.5]),
       d3=st.sampled_from([-0.4, -0.3, -0.15]),
       surface=st.sampled_from(sorted(SURFACES)),
       force_n=st.sampled_from([2.0, 6.0, 12.0]),
       friction=st.sampled_from([0.0, 0.2, 0.6]))
@pytest.mark.flight
def test_generated_missions_end_honestly(tmp_path_factory, mass_kg, d1, d3, surface, force_n,
                                         friction):
    tmp = tmp_path_factory.mktemp("gen")
    path = tmp / "generated.toml"
    path.write_text(_mission_text(mass_kg, d1, d3, surface, force_n, friction))
    log = tmp / "run.mcap"
    r = subprocess.run(CLI + ["fly", str(path), "--log", str(log), "--quiet"], cwd=tmp,
                       capture_output=True, text=True, timeout=240)
    assert "Traceback" not in r.stderr, r.stderr
    assert _left_behind(str(tmp)) == []                       # no process outlives fly
    lines = r.stderr.strip().splitlines()
    if r.returncode == 2:                                     # refused before flying: one line
        assert not log.exists()
        assert len([x for x in lines if x.startswith("aerotool")]) == 1, r.stderr
        return
    assert r.returncode in (0, 1), r.stderr
    rv = subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True, text=True,
                        timeout=120)
    assert rv.returncode == 0, rv.stderr
    review = json.loads(rv.stdout)
    outcome = review["outcome"]
    assert (r.returncode == 0) == (outcome == "completed"), (r.returncode, outcome)
    if r.returncode == 1:
        assert lines[-1] == f"aerotool fly: mission {outcome}", (lines[-1], outcome)
    truth = [m.message for m in read_log(log, ["/truth"]) if m.topic == "/truth"]
    assert truth
    collided = any(t["collision"] for t in truth)
    if outcome == "completed":
        assert not collided                                  # collision_aborts is on
    if "collision" in outcome:
        assert collided
    m = re.search(r"tilt = ([0-9.]+) deg", outcome)
    if m:
        assert max(_tilt_deg(t["quaternion_wxyz"]) for t in truth) >= float(m.group(1)) - 1.0
    if review.get("force_phase_s") and outcome == "completed":
        assert any(t["in_contact"] for t in truth)
