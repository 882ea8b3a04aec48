"""Replica vs real PX4 SITL on the same missions: `aerotool fly` and `aerotool fly --autopilot px4`.

    .venv/bin/python benchmarks/px4_table.py --px4 ~/PX4-Autopilot/build/px4_sitl_default
    .venv/bin/python benchmarks/px4_table.py --px4 DIR --only wall --repeat 3 --json out.json

For each mission: one run through the in-plant replica and one (or --repeat) through the user's
PX4 SITL build, one at a time (a lockstep PX4 run takes a core). Prints a markdown table: true
force RMS (% of f_d, /truth), tangential RMS (mm), max tilt, time from the mission's start
(arming + OFFBOARD) to the first touch, PX4's estimate against /truth (RMS position error from
take-off to the start of the landing, /offboard/estimate), wall-clock time, and the real-time factor (simulated time of the
log / wall time of the whole fly command, PX4's boot and estimator wait included; "flight RTF":
simulated time from the offboard's first sample to the end / wall time from the offboard's start,
seen as its log part appearing, to fly's exit). Honest numbers: whatever the machine gives (load
average printed). PX4 itself is never part of this repository: --px4 or AEROTOOL_PX4 names the
user's own build.

Missions: the default (mission/wall.toml) and three variants written to a temporary folder:
`wall_hold` (push and hold, no sliding: [task] trajectory_amplitude_q = [0, 0]),
`wall_f4` (f_d = 4 N), `wall_slow` (the slide over 25 s, trajectory_period_s = 25).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable


def variants(tmp: Path, imu_hz: int | None = None) -> dict[str, Path]:
    """The missions, each a file; with imu_hz, every one with `[simulator] imu_rate_hz` = imu_hz
    (the replica ignores it: only the PX4 runs change)."""
    base = (ROOT / "mission" / "wall.toml").read_text()
    out = {"wall": ROOT / "mission" / "wall.toml"}
    if imu_hz is not None:
        base, n = re.subn(r"(?m)^imu_rate_hz = \d+", f"imu_rate_hz = {imu_hz}", base)
        assert n == 1, "wall.toml: no [simulator] imu_rate_hz line"
        out["wall"] = tmp / "wall.toml"
        out["wall"].write_text(base)
    edits = {
        "wall_hold": [(r"trajectory_amplitude_q = \[0\.3, 0\.0\]", "trajectory_amplitude_q = [0.0, 0.0]")],
        "wall_f4": [(r"force_desired_n = 6\.0", "force_desired_n = 4.0")],
        "wall_slow": [(r"trajectory_period_s = 15\.7", "trajectory_period_s = 25.0")],
    }
    for name, subs in edits.items():
        text = base.replace('name = "wall"', f'name = "{name}"')
        for pat, rep in subs:
            text, n = re.subn(pat, rep, text)
            assert n == 1, (name, pat)
        p = tmp / f"{name}.toml"
        p.write_text(text)
        out[name] = p
    return out


def estimate_error_mm(log: Path, t0_s: float | None = None, t1_s: float | None = None):
    """RMS |p_estimate - p_true| over the offboard's samples between t0_s and t1_s (mm; the
    flight: take-off to the landing's start), None without /offboard/estimate."""
    from aerotool.runlog.log import read_log
    import numpy as np

    tr = []
    for rec in read_log(log, topics=["/truth"]):
        m = rec.message
        tr.append((m["t_s"], *m["position_ned_m"]))
    est = [(r.message["t_s"], *r.message["position_ned_m"])
           for r in read_log(log, topics=["/offboard/estimate"])]
    if not est or not tr:
        return None
    tr = np.array(tr)
    est = np.array(est)
    if t0_s is not None:
        est = est[est[:, 0] >= t0_s]
    if t1_s is not None:
        est = est[est[:, 0] < t1_s]
    if not len(est):
        return None
    err = np.stack([est[:, k] - np.interp(est[:, 0], tr[:, 0], tr[:, k]) for k in (1, 2, 3)], 1)
    return float(np.sqrt((err ** 2).sum(1).mean()) * 1000.0)


def fly(mission: Path, log: Path, px4: str | None) -> dict:
    cmd = [PY, "-m", "aerotool.cli", "fly", str(mission), "--log", str(log), "--quiet"]
    if px4:
        cmd += ["--autopilot", "px4", "--px4", px4]
    t0 = time.monotonic()
    part = log.parent / f".{log.stem}.parts" / "offboard.mcap"
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    t_ob = None                  # the offboard's log part appears: it has started (wall)
    while p.poll() is None:
        if t_ob is None and part.exists():
            t_ob = time.monotonic()
        time.sleep(0.02)
    _, err = p.communicate()
    t_end = time.monotonic()
    wall = t_end - t0
    row = {"exit": p.returncode, "wall_s": wall,
           "flight_wall_s": (t_end - t_ob) if t_ob is not None else None}
    if not log.exists():
        row["error"] = (err.strip().splitlines() or ["no log"])[-1]
        return row
    r = subprocess.run([PY, "-m", "aerotool.cli", "review", str(log), "--json"], cwd=ROOT,
                       capture_output=True, text=True)
    d = json.loads(r.stdout)
    f, tg, at = d.get("force") or {}, d.get("tangential") or {}, d.get("attitude") or {}
    start = next((ph["start_s"] for ph in d.get("phases", []) if ph.get("phase") == "takeoff"),
                 None)
    first = (d.get("contact") or {}).get("first_touch_s")
    sim_s = d.get("duration_s") or 0.0
    pre = next((ph["start_s"] for ph in d.get("phases", []) if ph.get("phase") == "preflight"),
               0.0)
    row.update(completed=bool(d.get("completed")), verdict=d.get("verdict"),
               force_pct=f.get("truth_rms_error_pct"), tangential_mm=(
                   tg["rms_error_m"] * 1000 if tg.get("rms_error_m") is not None else None),
               max_tilt_deg=at.get("max_tilt_deg"),
               contact_after_start_s=(first - start if first is not None and start is not None
                                      else None),
               estimate_error_mm=estimate_error_mm(log, start, next(
                   (ph["start_s"] for ph in d.get("phases", []) if ph.get("phase") == "land"),
                   None)), sim_s=sim_s,
               rtf=sim_s / wall if wall > 0 else None, preflight_start_s=pre,
               flight_rtf=((d.get("end_s") or sim_s) - pre) / row["flight_wall_s"]
               if row.get("flight_wall_s") else None)
    return row


def fmt(v, spec=".2f"):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(v, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4", default=os.environ.get("AEROTOOL_PX4"),
                    help="PX4 SITL build folder (default: AEROTOOL_PX4)")
    ap.add_argument("--only", default=None, help="comma-separated mission names")
    ap.add_argument("--repeat", type=int, default=1, help="PX4 runs per mission")
    ap.add_argument("--no-replica", action="store_true")
    ap.add_argument("--json", default=None, help="write the rows here")
    ap.add_argument("--keep", default=None, help="copy the logs (and PX4's folders) here")
    ap.add_argument("--imu", type=int, default=None, metavar="HZ",
                    help="fly every mission with [simulator] imu_rate_hz = HZ (PX4 runs only)")
    args = ap.parse_args()
    if not args.px4:
        print("px4_table: give --px4 DIR or set AEROTOOL_PX4 (a px4_sitl_default build)",
              file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="px4_table_") as td:
        tmp = Path(td)
        ms = variants(tmp, args.imu)
        names = args.only.split(",") if args.only else list(ms)
        for name in names:
            if not args.no_replica:
                r = fly(ms[name], tmp / f"{name}-replica.mcap", None)
                rows.append({"mission": name, "autopilot": "replica", **r})
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
            for k in range(args.repeat):
                r = fly(ms[name], tmp / f"{name}-px4-{k}.mcap", args.px4)
                rows.append({"mission": name, "autopilot": "px4", **r})
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
        if args.keep:
            import shutil
            keep = Path(args.keep)
            keep.mkdir(parents=True, exist_ok=True)
            for f in tmp.iterdir():
                if f.suffix in (".mcap", ".px4"):
                    (shutil.copytree if f.is_dir() else shutil.copy2)(f, keep / f.name)
    print(f"cpus {len(os.sched_getaffinity(0))}, load average {os.getloadavg()}")
    print("| mission | autopilot | completed | force RMS % f_d | tangential RMS mm | max tilt deg "
          "| start -> contact s | estimate err mm | wall s | RTF | flight RTF |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['mission']} | {r['autopilot']} | {r.get('completed', False)} "
              f"| {fmt(r.get('force_pct'))} | {fmt(r.get('tangential_mm'))} "
              f"| {fmt(r.get('max_tilt_deg'), '.1f')} | {fmt(r.get('contact_after_start_s'))} "
              f"| {fmt(r.get('estimate_error_mm'))} | {fmt(r.get('wall_s'), '.1f')} "
              f"| {fmt(r.get('rtf'), '.2f')} | {fmt(r.get('flight_rtf'), '.2f')} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
